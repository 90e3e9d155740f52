"""The user's own observers and controllers named in scenario files (issue 8, section 4).

Plug-ins from a file (relative to the scenario file), from an installed distribution's
entry point, per-scheme gains, `shoal run --set/--schemes`, `shoal --version`, a sweep
that varies a plug-in's argument, and one test per kind of plug-in error: each names
the class and its file, exits 2 and prints no traceback.
"""

from __future__ import annotations

import shutil
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import shoal
from shoal.cli.main import app
from shoal.scenario.files import load_scenario, read_spec
from shoal.scenario.schema import ScenarioFileError
from shoal.study.execution import run_sweep
from shoal.study.results import load_results
from shoal.study.sweep import load_sweep

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples"
runner = CliRunner()

# A short version of the paper's fleet, with the schemes given by each test.
SCENARIO = """
name = "plug"
{schemes}

[simulation]
t_end = 6.0

[path]
start = [0.0, 50.0, 0.0]
speed = 1.0
[[path.segments]]
type = "line"
length = 100.0

[[vessels]]
eta0 = [-10.0, 46.0, 0.0]
offset = [0.0, 0.0, 0.0]
[[vessels]]
eta0 = [-15.0, 40.0, 0.0]
offset = [0.0, -5.0, 0.0]
"""


@pytest.fixture(autouse=True)
def _home(tmp_path, monkeypatch):
    """Every test in its own folder, with HOME there too (relative outputs land here)."""
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def _scenario(folder: Path, schemes: str, name: str = "plug.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(SCENARIO.format(schemes=textwrap.dedent(schemes)), encoding="utf-8")
    return path


def _copy_examples(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("linear_eso.py", "pd_controller.py"):
        shutil.copy(EXAMPLES / name, folder / name)


# ---------------------------------------------------------------------------
# The examples
# ---------------------------------------------------------------------------


def test_example_scenario_runs_from_the_command_line(tmp_path):
    """examples/custom_schemes.toml: the file's own observer, controller and gains."""
    out = tmp_path / "out"
    res = invoke(
        "run", EXAMPLES / "custom_schemes.toml", "--set", "simulation.t_end=30",
        "--output", out,
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    metrics = pd.read_csv(out / "metrics.csv")
    assert list(dict.fromkeys(metrics["scheme"])) == ["SC-ESO", "SC-LESO", "PD-LESO", "SC-ESO-fast"]
    assert not metrics["diverged"].any()
    scenario = load_scenario(EXAMPLES / "custom_schemes.toml")
    parts = {s.name: s for s in scenario.schemes}
    assert type(parts["SC-LESO"].observer).__name__ == "LinearESO"
    assert parts["SC-LESO"].observer.w0 == 4.0
    assert type(parts["PD-LESO"].controller).__name__ == "PDController"
    assert parts["PD-LESO"].controller.kd == (0.6, 0.6, 0.6)
    # the scheme's own gains replace the file's (kp 12 here, 10 in [controller])
    assert parts["SC-ESO-fast"].controller.kp == (12.0, 12.0, 12.0)
    assert parts["SC-ESO"].controller.kp == (10.0, 10.0, 10.0)
    assert parts["SC-ESO-fast"].observer.gains != parts["SC-ESO"].observer.gains
    # the PD's actuator demand differs from the SC law's: a different controller ran
    by = metrics.groupby("scheme")["iae_x"].sum()
    assert abs(by["PD-LESO"] - by["SC-LESO"]) > 1.0


def test_run_set_and_schemes(tmp_path):
    """--set reaches a plug-in's argument by dotted path; --schemes picks and orders schemes."""
    out = tmp_path / "out"
    res = invoke(
        "run", EXAMPLES / "custom_schemes.toml", "--schemes", "PD-LESO,SC-LESO",
        "--set", "simulation.t_end=5", "--set", "schemes.2.observer.w0=5.5",
        "--set", "schemes.3.controller.kp=[0.1, 0.2, 0.3]", "--output", out,
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    metrics = pd.read_csv(out / "metrics.csv")
    assert list(dict.fromkeys(metrics["scheme"])) == ["PD-LESO", "SC-LESO"]
    prov = (out / "provenance.json").read_text()
    assert '"w0_rad_s": 5.5' in prov and "[\n" in prov or "5.5" in prov
    spec = read_spec(
        EXAMPLES / "custom_schemes.toml",
        overrides={"schemes.2.observer.w0": 5.5, "schemes.3.controller.kp": [0.1, 0.2, 0.3]},
    )
    assert spec.schemes[1].observer["w0"] == 5.5
    assert spec.schemes[2].controller["kp"] == [0.1, 0.2, 0.3]


def test_run_unknown_scheme_exits_2_listing_the_known(tmp_path):
    res = invoke("run", EXAMPLES / "custom_schemes.toml", "--schemes", "SC-ESO,Nope",
                 "--output", tmp_path / "o")  # fmt: skip
    assert res.exit_code == 2
    text = " ".join(res.output.split())
    assert "'Nope'" in text and "SC-ESO, SC-LESO, PD-LESO, SC-ESO-fast" in text
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("bad", ["schemes.9.observer.w0=1", "schemes.1.observer.w0=1"])
def test_run_set_bad_path_exits_2(tmp_path, bad):
    res = invoke("run", EXAMPLES / "custom_schemes.toml", "--set", bad, "--output", tmp_path / "o")
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output


def test_version():
    from importlib.metadata import version

    res = invoke("--version")
    assert res.exit_code == 0
    assert res.output.strip() == f"shoal {version('shoal')}"


# ---------------------------------------------------------------------------
# Files, entry points, sweeps
# ---------------------------------------------------------------------------


def test_two_files_of_one_name_do_not_clash(tmp_path):
    """a/linear_eso.py and b/linear_eso.py (different code) load as two modules."""
    _copy_examples(tmp_path / "a")
    _copy_examples(tmp_path / "b")
    b = tmp_path / "b" / "linear_eso.py"
    b.write_text(b.read_text().replace('name: str = "LESO"', 'name: str = "LESO-b"'))
    path = _scenario(
        tmp_path / "s",
        """
        [[schemes]]
        name = "A"
        observer = { class = "../a/linear_eso.py:LinearESO", w0 = 3.0 }
        [[schemes]]
        name = "B"
        observer = "../b/linear_eso.py:LinearESO"
        """,
    )
    scenario = load_scenario(path)
    a, b = (s.observer for s in scenario.schemes)
    assert (a.name, b.name) == ("LESO", "LESO-b")
    assert type(a).__module__ != type(b).__module__
    result = shoal.run_scenario(scenario)
    assert not result.diverged.any()


@pytest.fixture
def entry_point(tmp_path, monkeypatch):
    """An installed distribution in tmp_path (a dist-info folder on sys.path, no pip)."""
    site = tmp_path / "site"
    info = site / "shoal_test_plugins-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: shoal-test-plugins\nVersion: 1.0\n"
    )
    (info / "entry_points.txt").write_text(
        "[shoal.observers]\ntest-leso = shoal_test_leso:LinearESO\n\n"
        "[shoal.controllers]\ntest-pd = shoal_test_pd:PDController\n"
    )
    shutil.copy(EXAMPLES / "linear_eso.py", site / "shoal_test_leso.py")
    shutil.copy(EXAMPLES / "pd_controller.py", site / "shoal_test_pd.py")
    monkeypatch.syspath_prepend(str(site))
    yield site
    for name in ("shoal_test_leso", "shoal_test_pd"):
        sys.modules.pop(name, None)


def test_entry_point_plugins_run_from_toml(entry_point, tmp_path):
    path = _scenario(
        tmp_path / "s",
        """
        [[schemes]]
        name = "EP"
        observer = { class = "test-leso", w0 = 4.0 }
        controller = "test-pd"
        """,
    )
    res = invoke("run", path, "--output", tmp_path / "out")
    assert res.exit_code == 0, res.output
    scenario = load_scenario(path)
    assert type(scenario.schemes[0].observer).__module__ == "shoal_test_leso"
    assert type(scenario.schemes[0].controller).__module__ == "shoal_test_pd"
    metrics = pd.read_csv(tmp_path / "out" / "metrics.csv")
    assert set(metrics["scheme"]) == {"EP"} and not metrics["diverged"].any()


def test_unknown_plugin_name_lists_builtins_and_installed(entry_point, tmp_path):
    path = _scenario(tmp_path / "s", '[[schemes]]\nname = "X"\nobserver = "test-les"\n')
    res = invoke("validate", path)
    assert res.exit_code == 2
    text = " ".join(res.output.split())
    assert "schemes.1.observer" in text and "'test-les'" in text
    assert "eso, hgo, none, test-leso" in text


def test_sweep_varies_a_plugin_argument(entry_point, tmp_path):
    """A sweep over a file plug-in's and an entry-point plug-in's arguments (local executor)."""
    _copy_examples(tmp_path / "s")
    _scenario(
        tmp_path / "s",
        """
        [[schemes]]
        name = "FILE"
        observer = "./linear_eso.py:LinearESO"
        controller = { class = "./pd_controller.py:PDController" }
        [[schemes]]
        name = "EP"
        observer = { class = "test-leso", w0 = 3.0 }
        """,
    )
    sweep = tmp_path / "sw" / "sweep.toml"
    sweep.parent.mkdir()
    sweep.write_text(
        textwrap.dedent(
            """
            name = "plug-sweep"
            scenario = "../s/plug.toml"
            metrics = ["iae_x", "iae_y"]
            [[parameters]]
            path = "schemes.1.observer.w0"
            values = [2.0, 6.0]
            [[parameters]]
            path = "schemes.2.observer.w0"
            name = "ep_w0"
            values = [2.5, 5.0]
            [[parameters]]
            path = "schemes.1.controller.kd"
            values = [0.5]
            """
        )
    )
    out = tmp_path / "results"
    outcome = run_sweep(load_sweep(sweep), out)
    assert outcome.complete and outcome.runs_run == 2 * 2 * 2
    df = load_results(out)
    assert len(df) == 8 * 2
    # each plug-in's argument changes its own scheme's numbers and not the other's
    file_rows = df[df["scheme"] == "FILE"].groupby("schemes.1.observer.w0")["iae_x"].sum()
    ep_rows = df[df["scheme"] == "EP"].groupby("ep_w0")["iae_x"].sum()
    assert file_rows[2.0] != file_rows[6.0] and ep_rows[2.5] != ep_rows[5.0]
    ep_by_file = df[df["scheme"] == "EP"].groupby("schemes.1.observer.w0")["iae_x"].sum()
    np.testing.assert_allclose(ep_by_file[2.0], ep_by_file[6.0], rtol=1e-12)
    # one case equals the same scenario run alone
    alone = load_scenario(
        tmp_path / "s" / "plug.toml",
        overrides={"schemes.1.observer.w0": 6.0, "schemes.1.controller.kd": 0.5},
    )
    ref = shoal.metrics_table(shoal.run_scenario(alone))
    ref = ref[ref["scheme"] == "FILE"]["iae_x"].to_numpy()
    got = df[(df["scheme"] == "FILE") & (df["schemes.1.observer.w0"] == 6.0)]
    got = got[got["ep_w0"] == 2.5].sort_values("vessel")["iae_x"].to_numpy()
    np.testing.assert_allclose(got, ref, rtol=1e-12)


# ---------------------------------------------------------------------------
# Errors: each names the class and its file, exit 2, no traceback
# ---------------------------------------------------------------------------

PLUGIN = """
from dataclasses import dataclass

import numpy as np

import shoal


@shoal.kernel
def init(p, model, meas, z):
    for j in range(9):
        z[j] = meas[j % 3]


@shoal.kernel
def estimate({estimate_args}):
    for j in range(3):
        theta_hat[j] = {estimate_value}


@shoal.kernel
def derivative(p, model, t, z, meas, tau, dz):
    for j in range(9):
        dz[j] = 0.0


@dataclass(frozen=True)
class Probe(shoal.Observer):
    gain: float = 1.0
    n_parameters = 2
    n_states = 9

    def parameters(self):
        return np.array([self.gain, 2.0])

    def kernels(self):
        return shoal.ObserverKernels(init, estimate, derivative)


class NotAnObserver:
    pass
"""

GOOD = {"estimate_args": "p, model, z, meas, theta_hat", "estimate_value": "p[0] * z[j]"}
CASES = {
    "missing-file": ({}, '"./nowhere.py:Probe"', ["nowhere.py", "no such file"]),
    "missing-class": ({}, '"./probe.py:Prob"', ["probe.py", "no class 'Prob'", "Probe"]),
    "not-a-subclass": (
        {},
        '"./probe.py:NotAnObserver"',
        ["NotAnObserver", "probe.py", "shoal.Observer"],
    ),
    "bad-kwarg": (
        {},
        '{ class = "./probe.py:Probe", gian = 2.0 }',
        ["Probe", "probe.py", "'gian'", "gain"],
    ),
    "bad-kwarg-type": (
        {},
        '{ class = "./probe.py:Probe", gain = 1.0, w0 = [1, 2] }',
        ["Probe", "'w0'"],
    ),
    "wrong-signature": (
        {"estimate_args": "p, model, z, theta_hat"},
        '"./probe.py:Probe"',
        ["Probe", "probe.py", "estimate", "estimate(p, model, z, meas, theta_hat)"],
    ),
    "reads-past-parameters": (
        {"estimate_value": "p[2] * z[j]"},
        '"./probe.py:Probe"',
        ["Probe", "probe.py", "estimate kernel", "n_parameters = 2", "past the parameter vector"],
    ),
    "compile-error": (
        {"estimate_value": "undefined_helper(p)"},
        '"./probe.py:Probe"',
        [
            "Probe",
            "probe.py",
            "undefined_helper",
            "does not compile",
            "line 18: theta_hat[j] = undefined_helper(p)",
        ],
    ),
    "import-error": (
        {"estimate_value": "p[0]\nraise RuntimeError('broken at import')"},
        '"./probe.py:Probe"',
        ["probe.py", "RuntimeError: broken at import"],
    ),
    "module-missing": ({}, '"no_such_pkg.mod:Probe"', ["no_such_pkg", "no module"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_plugin_errors_name_class_and_file(tmp_path, case):
    changes, ref, expected = CASES[case]
    folder = tmp_path / "s"
    folder.mkdir()
    (folder / "probe.py").write_text(PLUGIN.format(**{**GOOD, **changes}))
    path = _scenario(folder, f'[[schemes]]\nname = "P"\nobserver = {ref}\n')
    res = invoke("validate", path)
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert "schemes.1.observer" in text and "plug.toml" in text
    for part in expected:
        assert part in text, (part, text)
    for noise in ("Traceback", "numba.core", "Failed in nopython"):
        assert noise not in res.output
    with pytest.raises(ScenarioFileError) as err:
        load_scenario(path)
    assert err.value.problems[0][0] == "schemes.1.observer"


def test_the_good_probe_plugin_loads(tmp_path):
    """The template of the error cases is itself a working observer (the errors are its edits)."""
    folder = tmp_path / "s"
    folder.mkdir()
    (folder / "probe.py").write_text(PLUGIN.format(**GOOD))
    path = _scenario(folder, '[[schemes]]\nname = "P"\nobserver = { class = "./probe.py:Probe" }\n')
    assert invoke("validate", path).exit_code == 0
    assert type(load_scenario(path).schemes[0].observer).__name__ == "Probe"


def test_controller_errors_name_class_and_file(tmp_path):
    _copy_examples(tmp_path / "s")
    pd_file = tmp_path / "s" / "pd_controller.py"
    pd_file.write_text(pd_file.read_text().replace("n_parameters = 6", "n_parameters = 5"))
    path = _scenario(
        tmp_path / "s",
        '[[schemes]]\nname = "P"\nobserver = "eso"\n'
        'controller = "./linear_eso.py:LinearESO"\n'
        '[[schemes]]\nname = "Q"\nobserver = "eso"\n'
        'controller = { class = "./pd_controller.py:PDController", kp = -1 }\n',
    )
    res = invoke("validate", path)
    assert res.exit_code == 2
    text = " ".join(res.output.split())
    assert "schemes.1.controller" in text and "LinearESO" in text and "shoal.Controller" in text
    assert "schemes.2.controller" in text and "PDController" in text
    assert "pd_controller.py" in text and "kp" in text


def test_gains_that_do_not_belong_to_the_scheme(tmp_path):
    _copy_examples(tmp_path / "s")
    path = _scenario(
        tmp_path / "s",
        '[[schemes]]\nname = "P"\nobserver = "hgo"\neso = { bandwidth = 2 }\n'
        '[[schemes]]\nname = "Q"\nobserver = "eso"\n'
        'controller = "./pd_controller.py:PDController"\ngains = { kp = 3 }\n'
        '[[schemes]]\nname = "R"\nobserver = "eso"\nsc = { w = 0.7, p = 0.6 }\n',
    )
    with pytest.raises(ScenarioFileError) as err:
        load_scenario(path)
    assert [f for f, _ in err.value.problems] == [
        "schemes.1.eso",
        "schemes.2.gains",
        "schemes.3.sc.w",
    ]
    # tables that are not a class with arguments: found by the schema, before anything loads
    path = _scenario(
        tmp_path / "s",
        '[[schemes]]\nname = "S"\nobserver = { w0 = 3 }\n'
        '[[schemes]]\nname = "T"\nobserver = { class = "./linear_eso.py:LinearESO", w0 = 1e300 }\n'
        '[[schemes]]\nname = "U"\nobserver = 3\n',
    )
    with pytest.raises(ScenarioFileError) as err:
        load_scenario(path)
    problems = dict(err.value.problems)
    assert list(problems) == ["schemes.1.observer", "schemes.2.observer", "schemes.3.observer"]
    assert "class" in problems["schemes.1.observer"]
    assert "w0 = 1e+300" in problems["schemes.2.observer"]
    assert "'./file.py:Class'" in problems["schemes.3.observer"]


def test_show_writes_plugins_back_readable(tmp_path):
    """`shoal show` of a file with plug-ins reads back to the same schemes."""
    res = invoke("show", EXAMPLES / "custom_schemes.toml")
    assert res.exit_code == 0, res.output
    copy = tmp_path / "elsewhere" / "shown.toml"
    copy.parent.mkdir()
    copy.write_text(res.output)
    # the plug-in files are absolute in the shown file: it loads from any folder
    again = load_scenario(copy)
    first = load_scenario(EXAMPLES / "custom_schemes.toml")
    assert [s.name for s in again.schemes] == [s.name for s in first.schemes]
    assert [s.observer for s in again.schemes] == [s.observer for s in first.schemes]
    assert [s.controller for s in again.schemes] == [s.controller for s in first.schemes]


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.text(max_size=8),
    st.booleans(),
    st.lists(st.floats(-10, 10), max_size=3),
)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    kwargs=st.dictionaries(
        st.sampled_from(["w0", "name", "w1", "gains", "class_"]), _values, max_size=3
    )
)
def test_generated_plugin_arguments_load_or_fail_cleanly(tmp_path, kwargs):
    """Any keyword arguments: a scenario, or a ScenarioFileError on schemes.1.observer."""
    from shoal.scenario.files import parse_scenario
    from shoal.scenario.toml import to_toml

    shutil.copy(EXAMPLES / "linear_eso.py", tmp_path / "linear_eso.py")
    table = {"class": str(tmp_path / "linear_eso.py") + ":LinearESO", **kwargs}
    text = (
        SCENARIO.format(schemes="")
        + "\n"
        + to_toml({"schemes": [{"name": "G", "observer": table}]})
    )
    try:
        scenario = parse_scenario(text, "<generated>")
    except ScenarioFileError as exc:
        assert exc.problems and all(f.startswith("schemes.1.observer") for f, _ in exc.problems)
        assert all("Traceback" not in m for _, m in exc.problems)
        return
    observer = scenario.schemes[0].observer
    assert observer.w0 == float(kwargs.get("w0", 3.0)) and observer.w0 > 0


def test_a_file_plugin_leaves_no_cache_entry_another_import_trips_on(tmp_path):
    """Numba finds cache entries by file; an entry records the module that compiled it.

    shoal imports a file under its own module name, so it compiles such kernels in
    memory: a second process that imports the same file another way (here by its
    own name, as `python file.py` or a test's loader would) must still compile and run.
    """
    import subprocess

    _copy_examples(tmp_path / "s")
    path = _scenario(
        tmp_path / "s", '[[schemes]]\nname = "L"\nobserver = "./linear_eso.py:LinearESO"\n'
    )
    import numba

    # shoal's own cache (the engine compiled already); the plug-in's folder is new to it
    env = {**__import__("os").environ, "NUMBA_CACHE_DIR": numba.config.CACHE_DIR}
    env["PYTHONPATH"] = str(REPO / "src")
    example = tmp_path / "s" / "linear_eso.py"
    first = (
        "from shoal.scenario.files import load_scenario; "
        f"load_scenario({str(path)!r})"  # compiles (and probes) the plug-in's kernels
    )
    second = (
        "import importlib.util, sys, numpy as np, shoal\n"
        f"spec = importlib.util.spec_from_file_location('other_name', {str(example)!r})\n"
        "m = importlib.util.module_from_spec(spec); sys.modules['other_name'] = m\n"
        "spec.loader.exec_module(m)\n"
        "z = np.zeros(9); m.leso_init(np.ones(3), np.ones(40), np.arange(8.0), z)\n"
        "assert z[2] == 2.0\n"
    )
    for code in (first, second):
        done = subprocess.run(
            [sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
            timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]


def test_a_sweeps_own_schemes_find_plugin_files_from_the_sweep_file(tmp_path):
    _copy_examples(tmp_path / "sw")
    _scenario(tmp_path / "s", '[[schemes]]\nname = "E"\nobserver = "eso"\n')
    sweep = tmp_path / "sw" / "sweep.toml"
    sweep.write_text(
        'name = "own"\nscenario = "../s/plug.toml"\n'
        'schemes = [{ name = "L", observer = { class = "./linear_eso.py:LinearESO", w0 = 2.0 } }]\n'
        '[[parameters]]\npath = "schemes.1.observer.w0"\nvalues = [2.0, 4.0]\n'
    )
    sw = load_sweep(sweep)
    assert list(sw.scheme_names) == ["L"]
    # the file is absolute in the data that chunks carry to workers
    assert sw.case_data(0)["schemes"][0]["observer"]["class"].startswith(str(tmp_path))
    for case, w0 in enumerate((2.0, 4.0)):
        observer = sw.scenario(case).schemes[0].observer
        assert type(observer).__name__ == "LinearESO" and observer.w0 == w0
