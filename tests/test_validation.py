"""Validation: hostile numbers, physical validity, exact step counts, capped echoes, BOMs.

Every rule has a case that must fail, with the field it names. Hypothesis puts
hostile values (nan, inf, -0, 1e308, 5e-324, huge and negative integers, ...)
into every numeric field of the paper's scenario and of a sweep file: each
must either load or be rejected with a ScenarioFileError naming that field,
nothing else. And ``shoal sweep --check`` of a million-sample sweep resolves a
bounded number of cases (counted, not timed).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from typer.testing import CliRunner

import shoal.study.check as check
import shoal.study.sampling as sampling
from shoal.cli.main import app
from shoal.engine.options import MAX_STEPS, SimulationOptions, step_count
from shoal.engine.simulation import simulate
from shoal.guidance.path import Arc, Line
from shoal.guidance.path import Path as LeaderPath
from shoal.model.vessel import CYBERSHIP2_FU2021, mass_matrix_problem
from shoal.scenario.bundled import bundled_path, bundled_scenarios
from shoal.scenario.files import load_scenario, parse_scenario, read_spec, resolve
from shoal.scenario.schema import ScenarioFile, ScenarioFileError, _problems_from, clip_text
from shoal.study.check import _cases_to_check
from shoal.study.execution import run_chunk
from shoal.study.sampling import _pcg64_uniforms, _uniforms, sample_seed, sample_seeds
from shoal.study.spec import SweepCaseError, SweepFileError
from shoal.study.sweep import load_sweep

PAPER = bundled_path("paper").read_text(encoding="utf-8")
INDEFINITE = (
    "parameters = { m11 = 25.8, m22 = 33.8, m33 = 2.76, m23 = 40, m32 = 0, d11 = 0.72, "
    "d22 = 0.8896, d33 = 1.9, d23 = 7.25, d32 = 0.0313 }"
)
ASYMMETRIC = INDEFINITE.replace("m23 = 40, m32 = 0", "m23 = 1.2, m32 = 0.8")


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _problems(text: str, overrides=None) -> list[tuple[str, str]]:
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(text, "t.toml", overrides=overrides)
    return info.value.problems


# ---------------------------------------------------------------------------
# One failing case per rule
# ---------------------------------------------------------------------------

P = PAPER
RULES = [
    # (rule, file text, overrides, field named, words in the message)
    ("dt that overflows t_end / dt", _edit(P, "dt = 0.01 ", "dt = 5e-324 "), None,
     "simulation.dt", "6.35e+325 steps"),
    ("t_end of 1e9 s: the true count and its cost", P, {"simulation.t_end": 1e9},
     "simulation.dt", "100,000,000,000 steps"),
    ("too many steps from the path's duration", _edit(P, "t_end = \"100 pi\"", ""),
     {"path.speed": 1e-6}, "simulation.dt", "from path (its duration)"),
    ("dt above t_end", P, {"simulation.dt": 1000.0, "simulation.record_interval": 0},
     "simulation.dt", "must not exceed t_end"),
    ("arc angle 1e308", _edit(P, 'angle = "-pi"', "angle = 1e308"), None,
     "path.segments.2.angle", "<= 1000000"),
    ("arc radius 5e-324 (infinite curvature)", _edit(P, "radius = 20.0", "radius = 5e-324"), None,
     "path.segments.2.radius", ">= 0.001"),
    ("line of 1e308 m", _edit(P, 'length = "40 pi"', "length = 1e308"), None,
     "path.segments.1.length", "<= 1000000000"),
    ("a path longer than 1e9 m from bounded segments",
     _edit(_edit(P, 'length = "40 pi"', "length = 9e8"), 'length = "40 pi"', "length = 9e8"),
     {"simulation.t_end": 5.0}, "path.segments", "m long; expected at most"),
    ("leader speed 5e-324 (infinite duration)", P, {"path.speed": 5e-324}, "path.speed", ">="),
    ("start 1e308 m away", _edit(P, "start = [0.0, 50.0, 0.0]", "start = [1e308, 50.0, 0.0]"),
     None, "path.start.1", "<="),
    ("indefinite inertia matrix (positive determinant)",
     _edit(P, 'parameters = "cybership2-fu2021"', INDEFINITE), None, "fleet.parameters",
     "not positive definite"),
    ("asymmetric nominal inertia matrix",
     _edit(P, 'parameters = "cybership2-fu2021"', ASYMMETRIC), None, "fleet.parameters",
     "not symmetric"),
    ("plant scale that underflows M", P, {"fleet.plant_scale": 1e-300}, "fleet.plant_scale",
     "not a vessel"),
    ("a number that overflows", _edit(P, "radius = 20.0", 'radius = "1e400 pi"'), None,
     "path.segments.2.radius", "overflows"),
    ("a number past 1e15", P, {"hgo.gain": 1e16}, "hgo.gain", "<= 1000000000000000"),
    ("duplicate vessel names",
     _edit(_edit(P, "[[vessels]]", '[[vessels]]\nname = "a"'), "[[vessels]]\neta0",
           '[[vessels]]\nname = "a"\neta0'),
     None, "vessels.2.name", "duplicate vessel name"),
    ("a 100,000-character name, echoed capped",
     _edit(P, 'name = "paper"', f'name = "{"x" * 10**5}"'), None, "name",
     "... (100,002 characters)"),
]  # fmt: skip


@pytest.mark.parametrize(
    "text, overrides, field, words", [r[1:] for r in RULES], ids=[r[0] for r in RULES]
)
def test_rule_rejects_by_field(text, overrides, field, words):
    problems = _problems(text, overrides)
    assert len(problems) == 1, problems
    (got_field, message), *_ = problems
    assert got_field == field, problems
    assert words in message, message
    assert len(message) < 600  # a line or two, never the echoed input whole


def test_step_count_message_gives_time_and_memory():
    (_, message), *_ = _problems(PAPER, {"simulation.t_end": 1e9})
    assert "t_end = 1e+09 s" in message and "days of engine time" in message
    assert "TiB of records" in message and "4 runs of 3 vessels" in message


def test_every_bundled_scenario_still_validates():
    # the physical-validity rules must not reject any shipped or test scenario
    for name in bundled_scenarios():
        load_scenario(name)


def test_asymmetric_plant_is_accepted():
    text = _edit(PAPER, "plant_scale = 1.05", ASYMMETRIC.replace("parameters", "plant"))
    scenario = parse_scenario(text)
    assert scenario.vessels[0].plant.m23 == 1.2 and scenario.vessels[0].nominal.m23 == 1.0115


def test_bom_is_stripped(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + PAPER.encode())
    assert load_scenario(path) == load_scenario("paper")
    assert parse_scenario("\ufeff" + PAPER) == parse_scenario(PAPER)


def test_clip_text():
    assert clip_text("abc") == "abc"
    assert clip_text("x" * 81) == "x" * 80 + "... (81 characters)"
    long = ScenarioFileError("f" * 10**5, [("k" * 10**5, "m" * 10**5)])
    assert len(str(long)) < 3000
    again = pickle.loads(pickle.dumps(long))
    assert (again.source, again.problems, str(again)) == (long.source, long.problems, str(long))


def test_python_api_rules():
    with pytest.raises(ValueError, match="6.35e\\+325 steps"):
        SimulationOptions(dt=5e-324)
    with pytest.raises(ValueError, match="100,000,000,000 steps"):
        SimulationOptions(t_end=1e9)
    with pytest.raises(ValueError, match="must not exceed t_end"):
        SimulationOptions(dt=1.0, t_end=0.4)
    with pytest.raises(ValueError, match="arc angle"):
        LeaderPath((0.0, 0.0, 0.0), (Arc(20.0, 1e308),))
    with pytest.raises(ValueError, match="m long"):
        LeaderPath((0.0, 0.0, 0.0), (Line(9e8), Line(9e8)))
    with pytest.raises(ValueError, match="not positive definite"):
        dataclasses.replace(CYBERSHIP2_FU2021, m23=40.0, m32=0.0)
    assert mass_matrix_problem(CYBERSHIP2_FU2021, symmetric=True) is None
    asym = dataclasses.replace(CYBERSHIP2_FU2021, m23=1.2, m32=0.8)
    assert mass_matrix_problem(asym) is None and "symmetric" in mass_matrix_problem(asym, True)


@given(st.floats(1e-9, 1e3), st.floats(1e-9, 1e3))
def test_step_count_is_the_engine_count_where_it_was_defined(t_end, dt):
    assert step_count(t_end, dt) == int(round(t_end / dt))


def test_step_count_exact_beyond_floats():
    assert step_count(1.0, 5e-324) == round(1 / __import__("fractions").Fraction(5e-324))
    assert step_count(1e9, 0.01) == 100_000_000_000
    assert MAX_STEPS == 100_000_000


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "paper", "--dt", "5e-324"], "simulation.dt"),
        (["run", "paper", "--t-end", "1e9"], "100,000,000,000 steps"),
        (["run", "BAD", "--t-end", "5"], "path.segments.1.length"),
        (["run", "ARC"], "path.segments.2.angle"),
        (["run", "INDEFINITE"], "not positive definite"),
        (["validate", "BOM"], "valid"),
    ],
    ids=["dt", "t_end", "infinite path", "arc angle", "indefinite M", "BOM"],
)
def test_cli_one_clear_line_exit_2_nothing_run(tmp_path, monkeypatch, args, words):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    files = {
        "BAD": _edit(PAPER, 'length = "40 pi"', "length = 1e308"),
        "ARC": _edit(PAPER, 'angle = "-pi"', "angle = 1e308"),
        "INDEFINITE": _edit(PAPER, 'parameters = "cybership2-fu2021"', INDEFINITE),
    }
    for name, text in files.items():
        (tmp_path / f"{name}.toml").write_text(text, encoding="utf-8")
    (tmp_path / "BOM.toml").write_bytes(b"\xef\xbb\xbf" + PAPER.encode())
    args = [f"{a}.toml" if a in (*files, "BOM") else a for a in args]
    res = CliRunner().invoke(app, args, catch_exceptions=False)
    assert words in res.output, res.output
    if args[0] == "validate":
        assert res.exit_code == 0
        return
    assert res.exit_code == 2, res.output
    assert "1 problem" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "shoal-results").exists()  # nothing ran, nothing written


# ---------------------------------------------------------------------------
# Hostile numbers in every numeric field of a scenario
# ---------------------------------------------------------------------------

HOSTILE = [
    math.nan, math.inf, -math.inf, -0.0, 0.0, 1e308, -1e308, 5e-324, -5e-324, 1e15, 1e16,
    2**63 - 1, -(2**63), 10**30, -1, 0, 1, "1e400", "nan", "-pi", "", True, None,
]  # fmt: skip


def _numeric_leaves(node, trail=()):
    if isinstance(node, bool):
        return []
    if isinstance(node, int | float):
        return [trail]
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _numeric_leaves(v, trail + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _numeric_leaves(v, trail + (i,))
    return out


def _full_paper_data() -> dict:
    """The paper scenario with every default written out, and an explicit parameter table."""
    data = read_spec(bundled_path("paper")).model_dump(mode="json", exclude_none=True)
    data["fleet"]["parameters"] = {
        k: v for k, v in CYBERSHIP2_FU2021.coefficients().items()
    }  # the table's fields too
    data["fleet"]["disturbance"] = {
        "tau_g": {"surge": {"u": 0.1}},
        "sines": {"surge": [{"amplitude": 0.5, "omega": 0.5, "phase": 0.1}]},
    }
    data["simulation"]["t_end"] = 20.0
    data["vessels"][0]["plant_scale"] = 1.05
    data["vessels"][0]["tau_max"] = [10.0, 10.0, 5.0]
    data["vessels"][0]["nu0"] = [0.0, 0.0, 0.0]
    data["eso"]["gains"] = [2.0, 3.0, 4.0]
    data["path"]["segments"][1]["start"] = [125.6637, 50.0]
    return data


FULL = _full_paper_data()
FIELDS = _numeric_leaves(FULL)


def _dotted(trail) -> str:
    return ".".join(str(p + 1) if isinstance(p, int) else p for p in trail)


def _load_data(data: dict):
    try:
        spec = ScenarioFile.model_validate(data)
    except ValidationError as exc:
        raise ScenarioFileError("<data>", _problems_from(exc)) from None
    return resolve(spec, "<data>")


def test_hostile_fields_cover_the_schema():
    names = {_dotted(t) for t in FIELDS}
    assert len(FIELDS) > 70
    expected = (
        "simulation.dt", "path.segments.2.angle", "fleet.parameters.m23", "vessels.1.plant_scale",
        "eso.beta", "sc.p.3", "formation.min_separation", "fleet.disturbance.sines.surge.1.omega",
        "simulation.divergence.max_speed",
    )  # fmt: skip
    assert set(expected) <= names


@settings(max_examples=300)
@given(st.sampled_from(FIELDS), st.sampled_from(HOSTILE))
def test_hostile_number_loads_or_names_its_field(trail, value):
    data = copy.deepcopy(FULL)
    node = data
    for part in trail[:-1]:
        node = node[part]
    node[trail[-1]] = value
    field = _dotted(trail)
    try:
        scenario = _load_data(data)
    except ScenarioFileError as exc:
        # a changed pose shows where it breaks a check of two fields: a later segment's
        # start (a gap), or another vessel's spot
        linked = [("path.",), ("vessels.", "formation.")]
        related = [
            f for f, m in exc.problems
            if f == field or field.startswith(f + ".") or f.startswith(field + ".") or field in m
            or any(field.startswith(g) and f.startswith(g) for g in linked)
        ]  # fmt: skip
        assert related, (field, value, exc.problems)
        return
    # what loads must also run: two steps through the engine, which may report a
    # divergence (a 1e15 gain) but must not raise
    assert 1 <= scenario.options.n_steps <= MAX_STEPS
    opts = dataclasses.replace(
        scenario.options, t_end=2 * scenario.options.dt, record_interval=0.0, threads=1
    )
    result = simulate(scenario.runs(), opts)
    assert result.status.shape == (len(scenario.schemes),)


# ---------------------------------------------------------------------------
# Sweeps: seeds bit for bit, bounded checking, bad cases found as chunks run
# ---------------------------------------------------------------------------


def _reference_uniforms(seed: int, samples, d: int) -> np.ndarray:
    """The draws as shoal made them before vectorising: one Generator per sample."""
    return np.stack([np.random.default_rng(sample_seed(seed, s)).random(d) for s in samples])


@given(
    st.one_of(st.integers(0, 2**32 + 5), st.integers(0, 2**63 - 1)),
    st.integers(0, 2**32 - 40),
    st.integers(1, 9),
)
@settings(max_examples=60)
def test_vectorised_draws_are_numpy_bit_for_bit(seed, first, d):
    samples = np.arange(first, first + 7)
    got = sample_seeds(seed, samples)
    assert [int(x) for x in got] == [sample_seed(seed, int(s)) for s in samples]
    assert np.array_equal(_pcg64_uniforms(got, d).T, _reference_uniforms(seed, samples, d))


def test_uniforms_match_reference_across_blocks():
    n = sampling._BLOCK + 3  # two blocks
    u = _uniforms(20210772, n, 4, "independent")
    idx = [0, 1, sampling._BLOCK - 1, sampling._BLOCK, n - 1]
    assert np.array_equal(u[idx], _reference_uniforms(20210772, idx, 4))
    small = np.array([0, 1, 5, 2**32 - 1, 2**32, 2**62], dtype=np.uint64)  # 1- and 2-word seeds
    ref = np.stack([np.random.default_rng(int(x)).random(3) for x in small])
    assert np.array_equal(_pcg64_uniforms(small, 3).T, ref)


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


MILLION = (
    'name = "million"\nscenario = "paper"\nschemes = ["SC-ESO"]\nsamples = 1000000\nseed = 7\n'
    '[[parameters]]\npath = "controller.kp"\nvalues = [5, 10, 20]\n'
    '[[parameters]]\npath = "eso.bandwidth"\ndistribution = "uniform"\nlow = 2\nhigh = 4\n'
    '[[parameters]]\npath = "hgo.gain"\ndistribution = "normal"\nmean = 3\nstd = 1\nlow = 1\n'
)


def test_check_of_a_million_samples_resolves_a_bounded_set(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    calls = []
    real = check.resolve_data
    monkeypatch.setattr(check, "resolve_data", lambda *a: calls.append(1) or real(*a))
    path = _write(tmp_path, "million.toml", MILLION)
    res = CliRunner().invoke(app, ["sweep", str(path), "--check"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    out = " ".join(res.output.split())
    assert "3,000,000 runs" in out
    # every list value, 2 extremes per random parameter, an even spread of 64; plus the
    # base scenario's own resolutions
    assert len(calls) <= 3 + 2 * 2 + 64 + 8, len(calls)
    assert "checked: " in out and "of 3,000,000 cases" in out
    assert "the others are checked as their chunk runs" in out


def test_bounded_checking_still_finds_a_bad_extreme(tmp_path):
    text = MILLION.replace("low = 2\nhigh = 4", "low = -1\nhigh = 4")
    with pytest.raises(SweepFileError) as info:
        load_sweep(_write(tmp_path, "bad.toml", text), samples=10**5)
    assert info.value.fields[0] == "parameters.2"
    assert set(info.value.fields) == {"parameters.2", "parameters"}  # and "... N bad in all"
    assert "eso.bandwidth = -" in info.value.problems[0][1]


def test_a_bad_case_outside_the_checked_set_is_named_as_its_chunk_runs(tmp_path):
    values = [10.0] * 300
    head = 'name = "late"\nscenario = "paper"\nschemes = ["SC-ESO"]\nchunk_size = 1\n'
    path = _write(tmp_path, "late.toml", head + f'[[parameters]]\npath = "controller.kp"\n'
                  f"values = {values}\n")  # fmt: skip
    checked = set(_cases_to_check(load_sweep(path, check_cases=False)))
    bad = next(i for i in range(300) if i not in checked)
    values[bad] = -1.0
    _write(tmp_path, "late.toml", head + f'[[parameters]]\npath = "controller.kp"\n'
           f"values = {values}\n")  # fmt: skip
    sw = load_sweep(path)  # passes: the bad case is not among those resolved
    assert 0 < sw.checked_cases < sw.n_cases
    with pytest.raises(SweepCaseError) as info:
        run_chunk(sw.chunk_task(bad))
    (field, message), *_ = info.value.problems
    assert field == "controller.kp"
    assert f"case {bad} " in message and f"grid point {bad}, sample 0" in message
    assert "controller.kp = -1.0" in message and "expected a number > 0" in message
    again = pickle.loads(pickle.dumps(info.value))  # a Dask worker sends it back
    assert again.problems == info.value.problems and type(again) is SweepCaseError


def test_sweep_bom_and_capped_echo(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + b'name = "b"\nscenario = "paper"\n')
    assert load_sweep(path).n_runs == 4
    long = _write(tmp_path, "long.toml", f'name = "{"n" * 10**5}"\nscenario = "paper"\n')
    with pytest.raises(SweepFileError) as info:
        load_sweep(long)
    assert len(str(info.value)) < 1000 and "(100,002 characters)" in str(info.value)


SWEEP_FIELDS = {
    "samples": 'samples = {v}\n[[parameters]]\npath = "controller.kp"\ndistribution = "uniform"\n'
    "low = 5\nhigh = 6\n",
    "seed": "seed = {v}\n",
    "chunk_size": "chunk_size = {v}\n",
    "parameters.1.grid.start": '[[parameters]]\npath = "controller.kp"\n'
    "grid = {{ start = {v}, stop = 10, num = 3 }}\n",
    "parameters.1.grid.stop": '[[parameters]]\npath = "controller.kp"\n'
    "grid = {{ start = 5, stop = {v}, num = 3, scale = 'log' }}\n",
    "parameters.1.high": 'samples = 3\n[[parameters]]\npath = "controller.kp"\n'
    'distribution = "uniform"\nlow = 1\nhigh = {v}\n',
    "parameters.1.mean": 'samples = 3\n[[parameters]]\npath = "controller.kp"\n'
    'distribution = "normal"\nmean = {v}\nstd = 1\nlow = 1\n',
    "parameters.1.grid.num": '[[parameters]]\npath = "controller.kp"\n'
    "grid = {{ start = 5, stop = 10, num = {v} }}\n",
    "parameters.1.low": 'samples = 3\n[[parameters]]\npath = "controller.kp"\n'
    'distribution = "uniform"\nlow = {v}\nhigh = 1e15\n',
    "parameters.1.std": 'samples = 3\n[[parameters]]\npath = "controller.kp"\n'
    'distribution = "normal"\nmean = 5\nstd = {v}\n',
    "parameters.1": '[[parameters]]\npath = "controller.kp"\nvalues = [{v}]\n',
    "set.simulation.dt": '[set]\n"simulation.dt" = {v}\n',
}
TOML_HOSTILE = ["nan", "inf", "-inf", "-0.0", "0", "1e308", "-1e308", "5e-324", "-1",
                "9223372036854775807", "-9223372036854775808", "1e15", "[]", '"x"']  # fmt: skip


@settings(max_examples=100)
@given(st.sampled_from(sorted(SWEEP_FIELDS)), st.sampled_from(TOML_HOSTILE))
def test_sweep_hostile_number_loads_or_names_its_field(field, value):
    text = 'name = "h"\nscenario = "paper"\nschemes = ["SC-ESO"]\n' + SWEEP_FIELDS[field].format(
        v=value
    )
    try:
        sw = load_sweep("h.toml", text=text)
    except SweepFileError as exc:
        named = [f for f in exc.fields if f.startswith(field.split(".")[0])]
        assert named, (field, value, exc.problems)
        return
    assert sw.n_runs >= 1 and np.isfinite(sw.random_values).all()


def test_latin_hypercube_too_large_to_hold_is_named(tmp_path):
    # independent samples are drawn on demand; a Latin hypercube is one design, held whole
    text = (
        MILLION.replace(
            "samples = 1000000", 'samples = 50000000\nsampling = "latin-hypercube"'
        ).replace("values = [5, 10, 20]", "values = [5]")
        + '[[parameters]]\npath = "hgo.gain"\ndistribution = "uniform"\nlow = 1\nhigh = 2\n'
    )
    text = text.replace(
        'path = "hgo.gain"\ndistribution = "normal"', 'path = "sc.p"\ndistribution = "normal"'
    )
    with pytest.raises(SweepFileError) as info:
        load_sweep(_write(tmp_path, "huge.toml", text))
    assert info.value.fields == ["samples"] and "GiB for the draws" in str(info.value)


def test_cli_stops_at_a_late_bad_case_with_exit_2(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    values = [10.0] * 300
    head = (
        'name = "late"\nscenario = "paper"\nschemes = ["SC-ESO"]\nchunk_size = 1\n'
        '[set]\n"simulation.t_end" = 0.5\n[[parameters]]\npath = "controller.kp"\n'
    )
    path = _write(tmp_path, "late.toml", head + f"values = {values}\n")
    checked = set(_cases_to_check(load_sweep(path, check_cases=False)))
    bad = next(i for i in range(300) if i not in checked)
    values[bad] = -1.0
    _write(tmp_path, "late.toml", head + f"values = {values}\n")
    res = CliRunner().invoke(app, ["sweep", str(path), "--no-progress"], catch_exceptions=False)
    out = " ".join(res.output.split())
    assert res.exit_code == 2, res.output
    assert "bad sweep case" in out and f"grid point {bad}, sample 0" in out
    assert "Traceback" not in out
    done = sorted(p.name for p in (tmp_path / "shoal-results" / "sweeps" / "late").glob("chunk-*"))
    assert done == [f"chunk-{i:06d}.parquet" for i in range(bad)]  # the chunks before it kept


def test_on_demand_draws_are_the_held_ones():
    sw = load_sweep(Path(__file__).parents[1] / "sweeps" / "paper-monte-carlo.toml", samples=50)
    randoms = sw.random_parameters
    u = _reference_uniforms(sw.seed, range(50), len(randoms))
    ref = np.column_stack([p.from_uniform(u[:, j]) for j, p in enumerate(randoms)])
    assert np.array_equal(sw.sample_draws([7, 3, 49]), ref[[7, 3, 49]])
    assert np.array_equal(sw.random_values, ref)
    assert set(sw.draw_extremes) == {*np.argmin(ref, axis=0), *np.argmax(ref, axis=0)}


def test_cli_echoes_are_capped(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["run", "paper", "--tau-max", "5" * 1000])
    assert res.exit_code == 2 and "(1,002 characters)" in " ".join(res.output.split())
    assert len(res.output) < 2000
    res = CliRunner().invoke(app, ["run", "k" * 100_000])
    assert res.exit_code == 2 and "(100,000 characters)" in " ".join(res.output.split())
    assert len(res.output) < 2000


def test_vessel_counts_follow_a_list_of_fleets(tmp_path):
    two = (
        "[{ eta0 = [-10, 46, 0], offset = [0, 0, 0] }, "
        "{ eta0 = [-15, 40, 0], offset = [0, -5, 0] }]"
    )
    three = two[:-1] + ", { eta0 = [-20, 60, 0], offset = [0, 5, 0] }]"
    text = (
        'name = "fleets"\nscenario = "paper"\nschemes = ["SC-ESO", "ESO"]\nchunk_size = 3\n'
        f'[[parameters]]\npath = "vessels"\nvalues = [{two}, {three}, {two}]\n'
    )
    sw = load_sweep(_write(tmp_path, "fleets.toml", text))
    assert list(sw.vessels_per_case) == [2, 3, 2]
    assert [sw.chunk_rows(i) for i in range(sw.n_chunks)] == [2 + 2 + 3, 3 + 2 + 2]
    assert [len(sw.scenario(c).vessels) for c in range(3)] == [2, 3, 2]
