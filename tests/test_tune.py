"""``shoal tune`` (issue 12, part 1): tune files, the analytic optimum, SIGKILL resume, the
Pareto front, the tuned scenario.

The test problem has an analytic answer: a controller plug-in commands the constant forces
tau_c = [(g - A)^2, (g - B)^2, 0], so ``peak_tau_c_u`` is exactly (g - A)^2 and
``peak_tau_c_v`` exactly (g - B)^2, whatever the draws. Minimizing the first puts g at A;
the two together have the Pareto front g in [A, B].
"""

from __future__ import annotations

import math
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from shoal.tune.spec import HELD_OUT_OFFSET, TunedParameter, TuneFileError, load_tune

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
A, B = 3.7, 6.2

PLUGIN = f'''
"""tau_c = [(g - a)^2, (g - b)^2, 0]: peak_tau_c_u = (g - a)^2, peak_tau_c_v = (g - b)^2."""
from dataclasses import dataclass

import numpy as np

import shoal


@shoal.kernel
def analytic_control(p, model, t, meas, ref, theta_hat, out):
    out[0] = (p[0] - p[1]) ** 2
    out[1] = (p[0] - p[2]) ** 2
    out[2] = 0.0
    out[3] = meas[3] - ref[3]
    out[4] = meas[4] - ref[4]
    out[5] = meas[5] - ref[5]


@dataclass(frozen=True)
class Analytic(shoal.Controller):
    g: float = 0.0
    a: float = {A}
    b: float = {B}
    name: str = "analytic"
    n_parameters = 3

    def parameters(self):
        return np.array([self.g, self.a, self.b], dtype=np.float64)

    def kernel(self):
        return analytic_control
'''

SCENARIO = """
name = "analytic"
[[schemes]]
name = "A"
observer = "none"
controller = { class = "./analytic.py:Analytic", g = 1.0 }

[[schemes]]
name = "SC-ESO"
observer = "eso"
saturation = "sc"

[simulation]
dt = 0.05
t_end = 1.0

[path]
start = [0.0, 0.0, 0.0]
speed = 1.0
[[path.segments]]
type = "line"
length = 100

[fleet]
parameters = "cybership2-fu2021"
tau_max = [100.0, 100.0, 50.0]
disturbance = "none"

[[vessels]]
eta0 = [0.0, 0.0, 0.0]
offset = [0.0, 0.0, 0.0]
"""

HEAD = """
name = "analytic"
scenario = "scen.toml"
scheme = "A"
trials = {trials}
samples = 3
held_out = 6
seed = 3
sampler = "{sampler}"
"""

G = """
[[parameters]]
path = "schemes.1.controller.g"
name = "g"
low = 0
high = 10
"""

DRAW = """
[[draws]]
path = "vessels.*.plant_scale"
distribution = "uniform"
low = 0.95
high = 1.05
"""

OBJ_U = """
[[objectives]]
metric = "peak_tau_c_u"
statistic = "max"
"""

OBJ_V = """
[[objectives]]
metric = "peak_tau_c_v"
statistic = "max"
"""


def tune_text(trials=25, sampler="tpe", extra="", objectives=OBJ_U, top="") -> str:
    return HEAD.format(trials=trials, sampler=sampler) + top + G + DRAW + objectives + extra


@pytest.fixture(scope="module")
def problem(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("tune-problem")
    (d / "analytic.py").write_text(PLUGIN)
    (d / "scen.toml").write_text(SCENARIO)
    return d


def _write(folder: Path, text: str, name: str = "tune.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _run(tune, out):
    from shoal.tune.outputs import summarize_tune, write_outputs
    from shoal.tune.study import open_study, run_tune

    outcome = run_tune(tune, out)
    study = open_study(tune, out)
    res = summarize_tune(study, tune)
    write_outputs(study, tune, out, res)
    return outcome, study, res


def _complete(study):
    from optuna.trial import TrialState

    return sorted(
        (t for t in study.get_trials() if t.state == TrialState.COMPLETE), key=lambda t: t.number
    )


# ---------------------------------------------------------------------------
# Validation: every rule has a failing case
# ---------------------------------------------------------------------------

GOOD = tune_text()
BAD = {
    "unknown key": (tune_text(top="trails = 3\n"), "trails", "did you mean 'trials'"),
    "no trials": (GOOD.replace("trials = 25\n", ""), "trials", "required"),
    "no objective": (HEAD.format(trials=5, sampler="tpe") + G + DRAW, "objectives", "required"),
    "range without high": (GOOD.replace("high = 10\n", "", 1), "parameters.1", "low and high"),
    "low >= high": (GOOD.replace("low = 0\n", "low = 10\n", 1), "parameters.1", "low < high"),
    "log from 0": (
        GOOD.replace("high = 10\n", "high = 10\nlog = true\n", 1),
        "parameters.1",
        "log = true needs low > 0",
    ),
    "log with step": (
        GOOD.replace("low = 0\n", "low = 1\nlog = true\nstep = 1\n", 1),
        "parameters.1",
        "takes no step",
    ),
    "integer not whole": (
        GOOD.replace("high = 10\n", "high = 10.5\ninteger = true\n", 1),
        "parameters.1",
        "whole low and high",
    ),
    "step over range": (
        GOOD.replace("high = 10\n", "high = 10\nstep = 20\n", 1),
        "parameters.1",
        "larger than the range",
    ),
    "choices with a range": (
        GOOD.replace("high = 10\n", "high = 10\nchoices = [1, 2]\n", 1),
        "parameters.1",
        "takes no low, high",
    ),  # low = 0 too
    "choices mixed": (
        GOOD.replace("low = 0\nhigh = 10\n", 'choices = [1, "x"]\n', 1),
        "parameters.1",
        "one kind",
    ),
    "choices repeated": (
        GOOD.replace("low = 0\nhigh = 10\n", "choices = [1, 1]\n", 1),
        "parameters.1",
        "each choice once",
    ),
    "bad path": (GOOD.replace("controller.g", "controler.g"), "parameters.1.path", "controler"),
    "path past the list": (
        GOOD.replace("schemes.1.", "schemes.9."),
        "parameters.1.path",
        "no item 9",
    ),
    "range end the loader rejects": (
        GOOD.replace("schemes.1.controller.g", "fleet.tau_max").replace("low = 0\n", "low = -5\n"),
        "parameters.1",
        "fleet.tau_max",
    ),
    "draw not random": (
        GOOD.replace('distribution = "uniform"\nlow = 0.95\nhigh = 1.05', "values = [1.0, 1.1]"),
        "draws",
        "a draw is random",
    ),
    "draw path": (
        GOOD.replace("vessels.*.plant_scale", "vessels.*.plant_scal"),
        "draws.1",
        "unknown key (did you mean 'plant_scale'?)",
    ),
    "draw the loader rejects": (
        GOOD.replace("low = 0.95\nhigh = 1.05", "low = -3\nhigh = -2"),
        "draws.1",
        "plant_scale",
    ),
    "draws with one sample": (GOOD.replace("samples = 3", "samples = 1"), "(file)", "at least 2"),
    "samples without draws": (
        GOOD.replace(DRAW, "").replace("held_out = 6\n", ""),
        "(file)",
        "would repeat identical runs",
    ),
    "held out without draws": (
        GOOD.replace(DRAW, "").replace("samples = 3\n", ""),
        "(file)",
        "held_out draws need [[draws]]",
    ),
    "cmaes with two objectives": (
        tune_text(sampler="cmaes", objectives=OBJ_U + OBJ_V),
        "(file)",
        "cmaes optimizes one objective",
    ),
    "cmaes with choices": (
        GOOD.replace("low = 0\nhigh = 10\n", "choices = [1, 2]\n", 1).replace('"tpe"', '"cmaes"'),
        "(file)",
        "cmaes samples numbers",
    ),
    "population without nsga2": (
        tune_text(top="population = 4\n"),
        "(file)",
        "population goes with",
    ),
    "startup_trials without tpe": (
        tune_text(sampler="random", top="startup_trials = 2\n"),
        "(file)",
        "startup_trials goes with",
    ),
    "unknown sampler": (GOOD.replace('"tpe"', '"bayes"'), "sampler", "tpe"),
    "quantile missing": (
        GOOD.replace('statistic = "max"', 'statistic = "quantile"'),
        "objectives.1",
        "needs quantile",
    ),
    "quantile without quantile statistic": (
        GOOD.replace('statistic = "max"', 'statistic = "max"\nquantile = 0.9'),
        "objectives.1",
        "quantile goes with",
    ),
    "quantile over 1": (
        GOOD.replace('statistic = "max"', 'statistic = "quantile"\nquantile = 2'),
        "objectives.1.quantile",
        "less than or equal",
    ),
    "unknown metric": (
        GOOD.replace("peak_tau_c_u", "peak_tau_cu"),
        "objectives.1.metric",
        "did you mean 'peak_tau_c_u'",
    ),
    "same objective twice": (
        tune_text(sampler="nsga2", objectives=OBJ_U + OBJ_U),
        "objectives.2",
        "the same as objectives.1",
    ),
    "constraint without bounds": (
        GOOD + '\n[[constraints]]\nmetric = "lost"\n',
        "constraints.1",
        "max = X and/or min = Y",
    ),
    "constraint min > max": (
        GOOD + '\n[[constraints]]\nmetric = "lost"\nmin = 1\nmax = 0\n',
        "constraints.1",
        "min <= max",
    ),
    "constraint metric": (
        GOOD + '\n[[constraints]]\nmetric = "lots"\nmax = 0\n',
        "constraints.1.metric",
        "did you mean 'lost'",
    ),
    "names twice": (GOOD + G, "parameters.2.name", "expected unique"),
    "name of a history column": (
        GOOD.replace('name = "g"', 'name = "state"'),
        "parameters.1.name",
        "a column of the trials' history",
    ),
    "unknown scheme": (
        GOOD.replace('scheme = "A"', 'scheme = "B"'),
        "scheme",
        "not a scheme of the scenario",
    ),
    "grid too large": (
        GOOD.replace('"tpe"', '"grid"').replace("high = 10\n", "high = 10\ngrid_points = 1000\n", 1)
        + G.replace('"g"', '"kp"')
        .replace("schemes.1.controller.g", "schemes.2.gains.kp")
        .replace("low = 0", "low = 1")
        .replace("high = 10\n", "high = 10\ngrid_points = 1000\n"),
        "parameters",
        "expected at most",
    ),
    "missing scenario": (GOOD.replace("scen.toml", "nowhere.toml"), "scenario", "nowhere"),
    "not TOML": ("name = \n", "(toml)", "not valid TOML"),
    "objective on metric and parameter": (
        GOOD.replace('metric = "peak_tau_c_u"', 'metric = "peak_tau_c_u"\nparameter = "g"'),
        "objectives.1",
        "not both or neither",
    ),
    "objective on an untuned value": (
        GOOD.replace('metric = "peak_tau_c_u"\nstatistic = "max"', 'parameter = "h"'),
        "objectives.1.parameter",
        "not a tuned value",
    ),
    "objective on a value with a statistic": (
        GOOD.replace('metric = "peak_tau_c_u"', 'parameter = "g"'),
        "objectives.1",
        "takes no vessels, statistic",
    ),
    "constraint without metric": (
        GOOD + "\n[[constraints]]\nmax = 0\n",
        "constraints.1",
        "needs metric",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_tune_files_name_the_field_and_the_fix(problem, tmp_path, case):
    text, where, fragment = BAD[case]
    path = _write(problem, text, f"bad-{abs(hash(case))}.toml")
    try:
        with pytest.raises(TuneFileError) as info:
            load_tune(path)
    finally:
        path.unlink()
    assert str(path) in str(info.value)
    hits = [(f, m) for f, m in info.value.problems if f == where or f.startswith(where + ".")]
    assert hits, f"{case}: no problem at {where}: {info.value.problems}"
    assert any(fragment in m or fragment in f for f, m in hits), (case, info.value.problems)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(TuneFileError, match="no such file"):
        load_tune(tmp_path / "none.toml")
    with pytest.raises(TuneFileError, match="is a folder"):
        load_tune(tmp_path)


@settings(max_examples=150)
@given(
    low=st.floats(-1e3, 1e3),
    width=st.floats(1e-6, 1e3),
    log=st.booleans(),
    integer=st.booleans(),
    step=st.none() | st.floats(1e-3, 1e3),
    points=st.none() | st.integers(2, 20),
)
def test_a_valid_range_builds_its_distribution_and_grid(low, width, log, integer, step, points):
    """Whatever validates builds an Optuna distribution, and its grid lies in the range."""
    raw = {"path": "controller.kp", "low": low, "high": low + width, "log": log,
           "integer": integer, "step": step, "grid_points": points}  # fmt: skip
    try:
        p = TunedParameter.model_validate({k: v for k, v in raw.items() if v is not None})
    except ValidationError:
        return
    dist = p.distribution()
    grid = p.grid_values()
    assert grid
    for v in grid:
        assert p.low - 1e-9 * max(1, abs(p.low)) <= v <= p.high + 1e-9 * max(1, abs(p.high))
        assert dist._contains(dist.to_internal_repr(v))


# ---------------------------------------------------------------------------
# The analytic optimum, the tuned scenario, resume without SIGKILL, refusals
# ---------------------------------------------------------------------------


def test_tpe_finds_the_analytic_optimum_and_writes_a_runnable_tuned_scenario(problem, work):
    from shoal.scenario.files import load_scenario

    tune = load_tune(_write(problem, tune_text(trials=25)))
    assert tune.baseline == {"g": 1.0}
    out = work / "tuned"
    outcome, study, res = _run(tune, out)
    done = _complete(study)
    assert outcome.complete == len(done) == 25
    for t in done:  # every score is the analytic function of its gain
        assert t.values[0] == pytest.approx((t.params["g"] - A) ** 2, rel=1e-12, abs=1e-12)
    (number, params, values), = res.best  # fmt: skip
    # stated tolerance: 25 TPE trials put g within 0.2 of the optimum A
    assert abs(params["g"] - A) < 0.2, params
    assert values[0] == min(t.values[0] for t in done)
    # held out: fresh draws (another seed stream) give the same value, the draws do not matter
    (h_number, held), = res.held_out  # fmt: skip
    assert h_number == number and held.draws == 6
    assert held.values[0] == pytest.approx(values[0], rel=1e-12)
    assert res.baseline_held_out.values[0] == pytest.approx((1.0 - A) ** 2)
    assert tune.samples_of("held_out")[0] == HELD_OUT_OFFSET
    assert not set(tune.samples_of("train")) & set(tune.samples_of("held_out"))

    files = {p.name for p in (out / "outputs").iterdir()}
    assert {"history.csv", "best.json", "importances.csv", "tuned.toml", "history.png"} <= files
    from shoal.safety import verify_files

    assert verify_files(out / "outputs", sorted(files - {".shoal-folder.json"})) is None
    # the tuned scenario loads with shoal run's loader and carries the tuned gain
    scenario = load_scenario(out / "outputs" / "tuned.toml")
    assert scenario.schemes[0].controller.g == params["g"]
    assert scenario.schemes[0].controller.a == A

    # the same command again: nothing to do, the same best
    again, study2, res2 = _run(tune, out)
    assert again.run == 0 and again.complete_before == 25
    assert res2.best[0][0] == number
    # a larger budget goes on from there
    more = load_tune(problem / "tune.toml", trials=27)
    outcome3, study3, _ = _run(more, out)
    assert outcome3.run == 2 and len(_complete(study3)) == 27
    assert [t.params for t in _complete(study3)[:25]] == [t.params for t in done]


def test_another_tune_in_the_same_folder_is_refused(problem, work):
    from shoal.tune.study import TuneResultsError, open_study

    tune = load_tune(_write(problem, tune_text(trials=2), "t1.toml"))
    out = work / "mixed"
    _run(tune, out)
    other = load_tune(
        _write(problem, tune_text(trials=2).replace("seed = 3", "seed = 4"), "t2.toml")
    )
    with pytest.raises(TuneResultsError, match="another tune.*seed"):
        open_study(other, out)
    user = work / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    with pytest.raises(TuneResultsError, match="not written by shoal"):
        open_study(tune, user)
    assert (user / "notes.txt").read_text() == "mine"


def test_constraint_moves_the_optimum_to_its_bound(problem, work):
    # peak_tau_c_v = (g - B)^2 <= 1.5^2 means g >= B - 1.5 = 4.7: the constrained optimum
    extra = '\n[[constraints]]\nmetric = "peak_tau_c_v"\nstatistic = "max"\nmax = 2.25\n'
    tune = load_tune(_write(problem, tune_text(trials=30, extra=extra), "c.toml"))
    _, study, res = _run(tune, work / "c")
    (number, params, _), = res.best  # fmt: skip
    assert res.feasible
    assert B - 1.5 <= params["g"] < B - 1.5 + 0.3, params
    for t in _complete(study):
        assert t.user_attrs["feasible"] == ((t.params["g"] - B) ** 2 <= 2.25)


@pytest.mark.parametrize("sampler", ["cmaes", "random", "grid"])
def test_the_other_samplers(problem, work, sampler):
    extra = ""
    text = tune_text(trials=12, sampler=sampler)
    if sampler == "grid":
        text = text.replace("high = 10\n", "high = 10\ngrid_points = 11\n", 1)
    if sampler == "cmaes":  # CMA-ES needs two values: tune the optimum A too (f = (g - a)^2)
        text += G.replace('"g"', '"a"').replace("controller.g", "controller.a")
    tune = load_tune(_write(problem, text + extra, f"{sampler}.toml"))
    outcome, study, res = _run(tune, work / sampler)
    done = _complete(study)
    gs = [t.params["g"] for t in done]
    if sampler == "grid":  # every grid point once, the budget cut to the grid
        assert outcome.trials == 11 and sorted(gs) == [float(x) for x in range(11)]
        assert res.best[0][1]["g"] == 4.0
    else:
        assert len(done) == 12 and len(set(gs)) == 12
    if sampler == "cmaes":  # sampled by CMA-ES itself (after its first, independent trial)
        assert any(k.startswith("cma") for k in done[-1].system_attrs), done[-1].system_attrs
        for t in done:
            assert t.values[0] == pytest.approx((t.params["g"] - t.params["a"]) ** 2)
        return
    assert all(0 <= g <= 10 for g in gs)
    best = min(done, key=lambda t: t.values[0])
    assert res.best[0][0] == best.number


def test_nsga2_pareto_front_of_two_analytic_objectives(problem, work):
    text = tune_text(trials=40, sampler="nsga2", objectives=OBJ_U + OBJ_V, top="population = 10\n")
    tune = load_tune(_write(problem, text, "pareto.toml"))
    _, study, res = _run(tune, work / "pareto")
    done = _complete(study)
    front = {n for n, _, _ in res.best}
    for t in done:  # non-dominated among all trials, checked against every other one
        fa, fb = t.values
        dominated = any(
            o.values[0] <= fa and o.values[1] <= fb and (o.values[0] < fa or o.values[1] < fb)
            for o in done
        )
        assert (t.number in front) == (not dominated)
    gs = sorted(p["g"] for _, p, _ in res.best)
    # the true front is g in [A, B]; 40 trials of NSGA-II (4 generations of 10) find points
    # within 0.3 of it only and reach both of its ends within 0.5
    assert all(A - 0.3 <= g <= B + 0.3 for g in gs), gs
    assert gs[0] <= A + 0.5 and gs[-1] >= B - 0.5, gs
    assert (work / "pareto" / "outputs" / "pareto.csv").is_file()
    assert (work / "pareto" / "outputs" / "pareto.png").is_file()
    assert len(res.held_out) == min(len(res.best), 20)


# ---------------------------------------------------------------------------
# SIGKILL at a random moment: no trial lost or repeated, the same trials as without
# ---------------------------------------------------------------------------


def _env(home: Path) -> dict:
    env = dict(os.environ, HOME=str(home), PYTHONPATH=str(SRC), COLUMNS="200")
    env.pop("NUMBA_CACHE_DIR", None)
    if "SHOAL_CACHE_DIR" not in env:  # keep the compiled kernels of the real cache
        env["SHOAL_CACHE_DIR"] = str(Path.home() / ".cache" / "shoal" / "numba")
    return env


def _db_trials(out: Path) -> list[tuple]:
    """(number, state) of every trial, read straight from the SQLite file."""
    if not (out / "study.sqlite3").exists():
        return []
    con = sqlite3.connect(f"file:{out / 'study.sqlite3'}?mode=ro", uri=True, timeout=30)
    try:
        return con.execute("SELECT number, state FROM trials ORDER BY number").fetchall()
    except sqlite3.OperationalError:
        return []
    finally:
        con.close()


def test_sigkill_at_a_random_moment_loses_and_repeats_no_trial(problem, work):
    from optuna.trial import TrialState

    budget = 9
    path = _write(problem, tune_text(trials=budget), "kill.toml")
    tune = load_tune(path)
    reference = work / "reference"
    _run(tune, reference)
    from shoal.tune.study import open_study

    want = [t.params["g"] for t in _complete(open_study(tune, reference))]

    seed = int.from_bytes(os.urandom(4), "little")
    rng = random.Random(seed)
    seed_note = f"(random moments from random.Random({seed}))"
    out = work / "killed"
    cmd = [sys.executable, "-m", "shoal", "tune", str(path), "--output", str(out), "--no-held-out"]
    kills = 0
    for sig in (signal.SIGKILL, signal.SIGINT):
        # interrupt once this process has completed 1 to 3 trials (after its start-up)
        target = sum(s == "COMPLETE" for _, s in _db_trials(out)) + rng.randint(1, 3)
        proc = subprocess.Popen(
            cmd,
            cwd=work,
            env=_env(work.parent / "home"),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        deadline = time.monotonic() + 240
        while proc.poll() is None and time.monotonic() < deadline:
            n_done = sum(s == "COMPLETE" for _, s in _db_trials(out))
            if n_done >= target:
                time.sleep(rng.uniform(0, 0.4))  # somewhere in the next trial
                break
            time.sleep(0.02)
        if proc.poll() is None:
            os.kill(proc.pid, sig)
            kills += 1
        text = proc.communicate(timeout=120)[0]
        if sig == signal.SIGINT and kills == 2:
            # Ctrl-C: exit 130 and the trial in progress put back at once (none left running)
            assert proc.returncode == 130, text
            assert "interrupted" in text, text
            assert all(s != "RUNNING" for _, s in _db_trials(out)), (_db_trials(out), text)
    assert kills, f"the run ended before any kill {seed_note}"
    before = {n: s for n, s in _db_trials(out)}
    done = subprocess.run(cmd, cwd=work, env=_env(work.parent / "home"), capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    study = open_study(tune, out)
    trials = sorted(study.get_trials(), key=lambda t: t.number)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    # the budget, each trial once: the same gains, in the same order, as the run never killed
    assert [t.params["g"] for t in complete] == want, seed_note
    # every trial running at a kill was marked failed and put back once with its values
    for t in trials:
        if t.state == TrialState.FAIL:
            assert "interrupted" in t.user_attrs["shoal.failed"]
            copies = [c for c in trials if c.user_attrs.get("shoal.requeue_of") == t.number]
            if set(t.params) == {"g"}:
                assert len(copies) == 1 and copies[0].params == t.params, seed_note
                assert copies[0].state == TrialState.COMPLETE
        else:
            assert t.state == TrialState.COMPLETE
    # trials complete before the last rerun were not run again
    for n, s in before.items():
        if s == "COMPLETE":
            assert trials[n].state == TrialState.COMPLETE
    assert "put back in the queue" in done.stdout or all(s != "RUNNING" for s in before.values())
    for t in complete:
        assert t.values[0] == pytest.approx((t.params["g"] - A) ** 2, rel=1e-12, abs=1e-12)


def test_cli_bad_file_exits_2_and_writes_nothing(problem, work):
    from typer.testing import CliRunner

    from shoal.cli.main import app

    path = _write(problem, BAD["low >= high"][0], "cli-bad.toml")
    result = CliRunner().invoke(app, ["tune", str(path), "--output", str(work / "o")])
    assert result.exit_code == 2, result.output
    assert "parameters.1" in result.output and "low < high" in result.output
    assert not (work / "o").exists()


def test_draw_values_count_a_diverged_draw_as_the_worst():
    import pandas as pd

    from shoal.tune.objective import _statistic, draw_values

    df = pd.DataFrame(
        {"draw": [0, 0, 1, 1, 2, 2], "vessel": [1, 2] * 3,
         "diverged": [False, False, True, True, False, False],
         "iae_position": [1.0, 2.0, math.nan, math.nan, 3.0, 0.5],
         "lost": [0.0, 0.0, 0.0, 0.0, 1.0, 0.0]}
    )  # fmt: skip
    x = draw_values(df, "iae_position", "max", math.inf)
    assert list(x) == [2.0, math.inf, 3.0]
    assert list(draw_values(df, "lost", "max", 1.0)) == [0.0, 1.0, 1.0]
    assert list(draw_values(df, "diverged", "max", 1.0)) == [0.0, 1.0, 0.0]
    assert _statistic(x, "quantile", 0.5) == 3.0
    assert _statistic(np.array([1.0, 2.0]), "mean", None) == 1.5


def test_objective_on_the_tuned_value_finds_the_least_value_meeting_a_constraint(problem, work):
    # minimize g subject to peak_tau_c_u = (g - A)^2 <= 1: the least feasible g is A - 1 = 2.7
    text = tune_text(trials=21, sampler="grid", objectives='\n[[objectives]]\nparameter = "g"\n')
    text = text.replace("high = 10\n", "high = 10\ngrid_points = 101\n", 1)
    text += '\n[[constraints]]\nmetric = "peak_tau_c_u"\nstatistic = "max"\nmax = 1.0001\n'
    text = text.replace(
        "low = 0\nhigh = 10\ngrid_points = 101", "low = 2\nhigh = 4\ngrid_points = 21"
    )
    tune = load_tune(_write(problem, text, "least.toml"))
    _, study, res = _run(tune, work / "least")
    (number, params, values), = res.best  # fmt: skip
    assert res.feasible and params["g"] == pytest.approx(A - 1.0) and values == [params["g"]]


def test_trials_spread_over_a_local_dask_cluster(problem, work):
    from shoal.tune.study import open_study, run_tune

    tune = load_tune(_write(problem, tune_text(trials=6), "dask.toml"))
    outcome = run_tune(tune, work / "dask", workers=2)
    assert outcome.executor == "local-cluster (2 workers)" and outcome.complete == 6
    done = _complete(open_study(tune, work / "dask"))
    assert len(done) == 6 and len({t.params["g"] for t in done}) == 6  # no trial twice
    for t in done:  # scored on the workers: still the analytic function of the gain
        assert t.values[0] == pytest.approx((t.params["g"] - A) ** 2, rel=1e-12, abs=1e-12)


def test_two_processes_share_one_study(problem, work):
    from optuna.trial import TrialState

    from shoal.tune.study import open_study

    path = _write(problem, tune_text(trials=8), "shared.toml")
    out = work / "shared"
    cmd = [sys.executable, "-m", "shoal", "tune", str(path), "--output", str(out), "--no-held-out"]
    env = _env(work.parent / "home")
    procs = [
        subprocess.Popen(cmd, cwd=work, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
        for _ in range(2)
    ]  # fmt: skip
    texts = [p.communicate(timeout=300)[0] for p in procs]
    for p, text in zip(procs, texts, strict=True):
        # both end well (one of them may find the outputs folder busy while the other writes)
        assert p.returncode == 0 or "in use by another shoal process" in text, text
    trials = open_study(load_tune(path), out).get_trials()
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(done) == 8 and len(trials) == 8, [(t.number, t.state) for t in trials]
    assert len({t.params["g"] for t in done}) == 8  # no trial asked twice
    ran = [
        sum(line.startswith("trial ") and "->" in line for line in t.splitlines()) for t in texts
    ]
    assert sum(ran) == 8, texts


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_a_damaged_database_is_refused_and_left_as_it_is(problem, work, damage):
    from shoal.tune.study import TuneResultsError, open_study, run_tune

    tune = load_tune(_write(problem, tune_text(trials=2), "dmg.toml"))
    out = work / "dmg"
    run_tune(tune, out)
    db = out / "study.sqlite3"
    data = db.read_bytes()
    db.write_bytes(b"not a database " * 100 if damage == "garbage" else data[:1000])
    before = db.read_bytes()
    with pytest.raises(TuneResultsError, match="study.sqlite3.*left as it is"):
        open_study(tune, out)
    assert db.read_bytes() == before


def test_the_shipped_tune_files_load():
    robust = load_tune(REPO / "tunes" / "paper-robust.toml")
    assert robust.scheme_name == "SC-ESO" and robust.labels == ("controller.kp", "eso.bandwidth")
    assert robust.baseline == {"controller.kp": 10.0, "eso.bandwidth": 3.0}  # the paper's
    assert robust.spec.samples == 50 and robust.held_out == 200 and len(robust.random) == 42
    eso = load_tune(REPO / "tunes" / "eso-bandwidth.toml")
    assert eso.spec.sampler == "grid" and eso.spec.grid_size() == 17 and eso.held_out == 0
