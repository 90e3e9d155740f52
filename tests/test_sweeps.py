"""Sweeps and Monte-Carlo studies (issue 4): files, seeds, chunks, Parquet, resume, Dask.

The sweeps here are short (t_end 30 s) so that the whole module stays well
under a minute; the Dask clusters run on loopback only.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.scenario.files import load_scenario
from shoal.study.execution import chunk_files, read_manifest, run_sweep
from shoal.study.results import load_results, summarize
from shoal.study.sampling import sample_seed
from shoal.study.spec import SweepFileError, SweepResultsError
from shoal.study.sweep import load_sweep

REPO = Path(__file__).resolve().parents[1]

MC_SWEEP = """
name = "test-mc"
scenario = "paper"
samples = 6
seed = 11
metrics = ["iae_x", "iae_y", "iae_ve", "peak_tau_c_v", "time_to_formation", "min_distance"]

[set]
"simulation.t_end" = 30
"fleet.plant_scale" = 1.0

[[parameters]]
path = "controller.kp"
values = [8.0, 12.0]

[[parameters]]
path = "vessels.*.plant_scale"
independent = true
distribution = "uniform"
low = 0.95
high = 1.05

[[parameters]]
path = "fleet.disturbance.sines.*.*.phase"
name = "phase_shift"
operation = "add"
distribution = "uniform"
low = 0
high = "2 pi"
"""
MC_RUNS = 2 * 6 * 4

GRID_SWEEP = """
name = "test-grid"
scenario = "paper"
schemes = ["SC-ESO", "HGO"]
metrics = ["iae_y", "iae_x", "time_to_formation"]

[set]
simulation.t_end = 30

[[parameters]]
path = "controller.kp"
grid = { start = 5, stop = 15, num = 3 }

[[parameters]]
path = "eso.bandwidth"
values = [2.5, 3.0]
"""


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("sweep-files")
    return {"mc": _write(d, "mc.toml", MC_SWEEP), "grid": _write(d, "grid.toml", GRID_SWEEP)}


@pytest.fixture(scope="module")
def reference(files, tmp_path_factory) -> pd.DataFrame:
    """The MC sweep run here, in one process on all cores, chunks of 7."""
    out = tmp_path_factory.mktemp("reference") / "mc"
    outcome = run_sweep(load_sweep(files["mc"], chunk_size=7), out)
    assert outcome.complete and outcome.runs_run == MC_RUNS
    return load_results(out)


def _indexed(folder: Path) -> set[int]:
    """The chunks a results folder's index records."""
    import sqlite3

    con = sqlite3.connect(folder / "_sweep.sqlite")
    try:
        return {i for (i,) in con.execute("SELECT idx FROM chunks")}
    finally:
        con.close()


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def _each_run_once(df: pd.DataFrame, n_runs: int, n_vessels: int = 3) -> None:
    assert sorted(df["run"].unique()) == list(range(n_runs))
    assert (df.groupby("run").size() == n_vessels).all()
    assert not df.duplicated(["run", "vessel"]).any()


# ---------------------------------------------------------------------------
# Expansion, seeds, design
# ---------------------------------------------------------------------------


def test_design_layout_and_seeds(files):
    sw = load_sweep(files["mc"])
    assert (sw.n_points, sw.samples, sw.n_schemes, sw.n_runs) == (2, 6, 4, MC_RUNS)
    names = [p.name for p in sw.parameters]
    assert names == [
        "controller.kp", "vessels.1.plant_scale", "vessels.2.plant_scale",
        "vessels.3.plant_scale", "phase_shift",
    ]  # fmt: skip
    # grid point slowest, then sample; the draws of a sample are the same at every point
    a, b = sw.design_values(1), sw.design_values(6 + 1)
    assert (a["controller.kp"], b["controller.kp"]) == (8.0, 12.0)
    assert {k: v for k, v in a.items() if k != "controller.kp"} == {
        k: v for k, v in b.items() if k != "controller.kp"
    }
    # a sample's draws depend on the seed and its index only, not on the sample count
    more = load_sweep(files["mc"], samples=9)
    for s in range(6):
        assert more.design_values(s) == sw.design_values(s)
    rng = np.random.default_rng(sample_seed(11, 4))
    u = rng.random(4)
    v = sw.design_values(4)
    assert v["vessels.1.plant_scale"] == pytest.approx(0.95 + 0.1 * u[0], rel=0, abs=1e-15)
    assert v["phase_shift"] == pytest.approx(2 * math.pi * u[3], rel=0, abs=1e-14)
    assert len({sample_seed(11, s) for s in range(1000)}) == 1000
    assert sample_seed(11, 3) == sample_seed(11, 3) != sample_seed(12, 3)


def test_case_scenarios_apply_the_values(files):
    sw = load_sweep(files["mc"])
    v = sw.design_values(3)
    sc = sw.scenario(3)
    paper = load_scenario("paper")
    for i, vessel in enumerate(sc.vessels):
        factor = v[f"vessels.{i + 1}.plant_scale"]
        assert vessel.plant.m11 == pytest.approx(factor * paper.vessels[i].nominal.m11)
        # the shift is added to every sinusoid's phase (Eq. 37's phases kept apart)
        expected = np.where(
            paper.vessels[i].disturbance.sine_amplitude != 0,
            paper.vessels[i].disturbance.sine_phase + v["phase_shift"],
            0.0,
        )
        np.testing.assert_allclose(vessel.disturbance.sine_phase, expected, atol=1e-15)
    assert sc.schemes[0].controller.kp == (8.0, 8.0, 8.0)
    assert sc.options.t_end == 30 and sc.options.record_interval == 0


def test_named_values_expand_to_the_same_scenario(tmp_path):
    """Going into "paper" or a parameter set expands it to the table it stands for."""
    path = _write(
        tmp_path,
        "x.toml",
        'name = "x"\nscenario = "paper"\n[[parameters]]\npath = "vessels.*.plant.m11"\n'
        'operation = "scale"\nvalues = [1.0]\n'
        '[[parameters]]\npath = "fleet.disturbance.sines.surge.1.amplitude"\n'
        'operation = "scale"\nvalues = [1.0]\n',
    )
    sw = load_sweep(path)
    assert isinstance(sw.base["fleet"]["disturbance"], dict)
    assert "plant_scale" not in sw.base["vessels"][0]
    ours, paper = sw.scenario(0), load_scenario("paper")
    for a, b in zip(ours.vessels, paper.vessels, strict=True):
        np.testing.assert_array_equal(a.disturbance.vector(), b.disturbance.vector())
        assert a.plant.coefficients() == pytest.approx(b.plant.coefficients(), rel=1e-15)


def test_latin_hypercube_and_truncated_normal(tmp_path):
    path = _write(
        tmp_path,
        "lhs.toml",
        'name = "lhs"\nscenario = "paper"\nsamples = 50\nsampling = "latin-hypercube"\n'
        "seed = 3\n"
        '[[parameters]]\npath = "controller.kp"\ndistribution = "uniform"\nlow = 5\nhigh = 15\n'
        '[[parameters]]\npath = "eso.bandwidth"\ndistribution = "normal"\nmean = 3\nstd = 2\n'
        "low = 2\nhigh = 4.5\n",
    )
    sw = load_sweep(path, check_cases=False)
    kp = sw.random_values[:, 0]
    strata = np.floor((kp - 5) / 10 * 50).astype(int)
    assert sorted(strata) == list(range(50))  # one draw in each of the 50 strata
    bw = sw.random_values[:, 1]
    assert bw.min() >= 2 and bw.max() <= 4.5
    assert np.array_equal(load_sweep(path, check_cases=False).random_values, sw.random_values)


def test_shipped_sweeps_load():
    mc = load_sweep(REPO / "sweeps" / "paper-monte-carlo.toml")
    assert (mc.n_runs, mc.samples, mc.scheme_names) == (
        4000,
        1000,
        ("SC-ESO", "ESO", "HGO", "none"),
    )
    assert len(mc.random_parameters) == 3 * 10 + 3 * 4  # coefficients and sinusoids per vessel
    assert mc.scenario(0).options.t_end == pytest.approx(100 * math.pi)
    gain = load_sweep(REPO / "sweeps" / "sc-eso-gain-map.toml")
    assert gain.scheme_names == ("SC-ESO",) and gain.n_runs == 225
    assert [p.name for p in gain.grid_parameters] == ["controller.kp", "eso.bandwidth"]


# ---------------------------------------------------------------------------
# Bad sweep files
# ---------------------------------------------------------------------------

_HEAD = 'name = "bad"\nscenario = "paper"\n'
BAD = {
    "unknown key": (_HEAD + "sample = 3\n", "sample", "did you mean 'samples'"),
    "two kinds": (
        _HEAD + '[[parameters]]\npath = "controller.kp"\nvalues = [1]\ndistribution = "uniform"\n'
        "low = 1\nhigh = 2\n",
        "parameters.1",
        "expected exactly one of",
    ),
    "low >= high": (
        _HEAD + 'samples = 2\n[[parameters]]\npath = "controller.kp"\ndistribution = "uniform"\n'
        "low = 2\nhigh = 1\n",
        "parameters.1",
        "needs low < high",
    ),
    "normal without std": (
        _HEAD + 'samples = 2\n[[parameters]]\npath = "controller.kp"\ndistribution = "normal"\n'
        "mean = 1\n",
        "parameters.1",
        "needs mean and std",
    ),
    "no scenario": (
        'name = "bad"\nscenario = "no-such-scenario"\n',
        "scenario",
        "no such file, and no bundled scenario",
    ),
    "typo in path": (
        _HEAD + '[[parameters]]\npath = "controler.kp"\nvalues = [1, 2]\n',
        "parameters.1.path",
        "controler: unknown key (did you mean 'controller'?)",
    ),
    "value the loader rejects": (
        _HEAD + '[[parameters]]\npath = "eso.bandwidth"\nvalues = [3, -1]\n',
        "parameters.1",
        "eso.bandwidth = -1 (grid point 1, sample 0) gives eso.bandwidth: expected a number > 0",
    ),
    "draw the loader rejects": (
        _HEAD + 'samples = 40\n[[parameters]]\npath = "controller.kp"\ndistribution = "normal"\n'
        "mean = 1\nstd = 3\n",
        "parameters.1",
        "gives controller.kp.1: expected a number > 0",
    ),
    "item beyond the list": (
        _HEAD + '[[parameters]]\npath = "vessels.4.offset"\nvalues = [[0, 1, 0]]\n',
        "parameters.1.path",
        "vessels has 3 items; there is no item 4",
    ),
    "into a number": (
        _HEAD + '[[parameters]]\npath = "simulation.dt.x"\nvalues = [1]\n',
        "parameters.1.path",
        "simulation.dt is the number 0.01; it has no 'x' inside",
    ),
    "scale text": (
        _HEAD + '[[parameters]]\npath = "eso.gains"\noperation = "scale"\nvalues = [1.1]\n',
        "parameters.1.path",
        "eso.gains is the text 'bandwidth'; add and scale need a number",
    ),
    "unknown metric": (_HEAD + 'metrics = ["iae_z"]\n', "metrics.1", "unknown metric 'iae_z'"),
    "random without samples": (
        _HEAD + '[[parameters]]\npath = "controller.kp"\ndistribution = "uniform"\nlow = 1\n'
        "high = 2\n",
        "samples",
        "required: parameters.1 is random",
    ),
    "samples without randomness": (
        _HEAD + 'samples = 5\n[[parameters]]\npath = "controller.kp"\nvalues = [1, 2]\n',
        "samples",
        "would repeat identical runs",
    ),
    "independent without wildcard": (
        _HEAD + 'samples = 2\n[[parameters]]\npath = "controller.kp"\nindependent = true\n'
        'distribution = "uniform"\nlow = 1\nhigh = 2\n',
        "parameters.1",
        "the path has no *",
    ),
    "overlapping parameters": (
        _HEAD + '[[parameters]]\npath = "controller.kp"\nvalues = [1, 2]\n'
        '[[parameters]]\npath = "controller.kp.2"\nvalues = [3]\n',
        "parameters.2.path",
        "controller.kp.2 is also varied by parameters.1",
    ),
    "schemes varied": (
        _HEAD + '[[parameters]]\npath = "schemes"\nvalues = [["SC-ESO"]]\n',
        "parameters.1.path",
        "cannot be varied",
    ),
    "bad set": (_HEAD + '[set]\n"fleet.tau_max" = [1, 2]\n', "set.fleet.tau_max", "expected 3"),
    "bad scheme": (_HEAD + 'schemes = ["SC-ESO", "PID"]\n', "schemes", "schemes.2"),
    "log grid through zero": (
        _HEAD + '[[parameters]]\npath = "controller.kp"\n'
        'grid = { start = 0, stop = 10, num = 3, scale = "log" }\n',
        "parameters.1.grid",
        "a log grid needs start and stop > 0",
    ),
    "chunk size zero": (_HEAD + "chunk_size = 0\n", "chunk_size", "greater than or equal to 1"),
    "not TOML": ("name = \n", "(toml)", "not valid TOML"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_sweep_files_are_rejected_with_file_and_field(tmp_path, case):
    text, field, fragment = BAD[case]
    path = _write(tmp_path, "bad.toml", text)
    with pytest.raises(SweepFileError) as info:
        load_sweep(path)
    err = info.value
    assert str(err).startswith(f"{path}: ")
    matching = [m for f, m in err.problems if f == field]
    assert matching, f"no problem at {field}: {err}"
    assert any(fragment in m for m in matching), str(err)


def test_bad_sweep_file_exits_2_on_the_command_line(tmp_path):
    path = _write(tmp_path, "bad.toml", BAD["typo in path"][0])
    result = CliRunner().invoke(app, ["sweep", str(path), "--output", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "parameters.1.path" in result.output and "controler" in result.output
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------
# Execution: chunk sizes, workers, a real cluster
# ---------------------------------------------------------------------------


def test_chunk_size_does_not_change_the_numbers(files, reference, tmp_path):
    for size in (1, 5, 48):
        out = tmp_path / f"c{size}"
        sw = load_sweep(files["mc"], chunk_size=size)
        run_sweep(sw, out, engine_threads=1 if size == 5 else None)
        assert len(chunk_files(out)) == sw.n_chunks == math.ceil(MC_RUNS / size)
        _same(load_results(out), reference)
    _each_run_once(reference, MC_RUNS)
    assert not reference["diverged"].any()
    assert np.isfinite(reference["iae_y"]).all()


def test_one_and_two_local_workers_match(files, reference, tmp_path):
    sw = load_sweep(files["mc"], chunk_size=4)
    for n in (1, 2):
        out = tmp_path / f"w{n}"
        outcome = run_sweep(sw, out, workers=n)
        assert outcome.complete and outcome.executor.startswith(f"local-cluster ({n} worker")
        _same(load_results(out), reference)


@contextlib.contextmanager
def dask_cluster(folder: Path, n_workers: int = 2):
    """A scheduler and ``n_workers`` workers (1 thread, no nanny), each its own process."""
    from distributed import Client

    sched_file = folder / "scheduler.json"
    logs = open(folder / "cluster.log", "w")  # noqa: SIM115
    procs = []
    scheduler = [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1"]
    scheduler += ["--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)]
    scheduler += ["--idle-timeout", "300"]  # an orphan (pytest killed) goes away by itself
    try:
        procs.append(subprocess.Popen(scheduler, stdout=logs, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 60
        address = None
        while address is None:
            assert time.monotonic() < deadline, "the scheduler did not start"
            assert procs[0].poll() is None, "the scheduler exited"
            try:
                address = json.loads(sched_file.read_text())["address"]
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                time.sleep(0.1)
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(n_workers):
            worker = [sys.executable, "-m", "distributed.cli.dask_worker", address]
            worker += ["--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"]
            worker += ["--name", f"test-worker-{i}", "--death-timeout", "30"]
            procs.append(subprocess.Popen(worker, stdout=logs, stderr=subprocess.STDOUT))
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(n_workers, timeout=60)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)  # a worker may hang saying goodbye to a closing scheduler
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        logs.close()


def test_real_dask_cluster_matches_the_local_run(files, reference, tmp_path):
    with dask_cluster(tmp_path) as (address, _):
        out = tmp_path / "cluster"
        outcome = run_sweep(load_sweep(files["mc"], chunk_size=3), out, scheduler=address)
        assert outcome.complete and outcome.executor == address
    _same(load_results(out), reference)


def test_killed_worker_loses_no_chunk_and_duplicates_no_row(files, reference, tmp_path):
    from distributed import Client

    sw = load_sweep(files["mc"], chunk_size=2)
    with dask_cluster(tmp_path) as (address, workers), Client(address) as client:
        pids = client.run(os.getpid)  # worker address -> process id
        assert sorted(pids.values()) == sorted(p.pid for p in workers)
        killed = {}

        def on_chunk(index, done, total):
            if killed:
                return
            busy = [a for a, keys in client.processing().items() if keys and a in pids]
            if busy:
                killed["pid"] = pids[busy[0]]
                killed["tasks"] = list(client.processing()[busy[0]])
                killed["done"] = done
                os.kill(killed["pid"], signal.SIGKILL)

        out = tmp_path / "killed"
        # the sweep on this test's client: one client per process (a second synchronous
        # client in the same process trips over Dask's event loops)
        outcome = run_sweep(sw, out, client=client, on_chunk=on_chunk)
        assert killed, "no worker was busy to be killed"
        assert killed["done"] < sw.n_chunks and killed["tasks"]
        victim = next(p for p in workers if p.pid == killed["pid"])
        assert victim.wait(timeout=10) == -signal.SIGKILL
    assert outcome.complete and outcome.chunks_run == sw.n_chunks
    df = load_results(out)
    _each_run_once(df, MC_RUNS)
    _same(df, reference)


# ---------------------------------------------------------------------------
# Results that survive failure
# ---------------------------------------------------------------------------


def test_killed_sweep_resumes_to_the_same_dataset(files, reference, tmp_path):
    """``shoal sweep`` killed (SIGKILL) mid-way, then run again: only the missing chunks run."""
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "shoal", "sweep", str(files["mc"]), "--output", str(out),
           "--chunk-size", "1", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while not out.exists() or len(chunk_files(out)) < 4:
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended before it was killed: {proc.stdout.read().decode()}")
        assert time.monotonic() < deadline
        time.sleep(0.002)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    sw = load_sweep(files["mc"], chunk_size=1)
    done = _indexed(out)  # a file renamed into place but not yet recorded is not done
    assert 3 <= len(done) < sw.n_chunks
    # what a process killed while writing leaves (a temp file), and a torn chunk file
    # (which an atomic writer never leaves, but must not be taken for a finished one)
    missing = sorted(set(range(sw.n_chunks)) - done)
    (out / f".chunk-{missing[0]:06d}.parquet.1234.deadbeef.tmp").write_bytes(b"PAR1 partial")
    (out / f"chunk-{missing[1]:06d}.parquet").write_bytes(b"PAR1 torn")
    ran = []
    outcome = run_sweep(sw, out, on_chunk=lambda i, d, t: ran.append(i))
    assert outcome.chunks_before == len(done)
    assert sorted(ran) == missing and outcome.complete
    assert not list(out.glob(".*tmp"))
    df = load_results(out)
    _each_run_once(df, MC_RUNS)
    _same(df, reference)
    # a finished sweep run again does nothing
    again = run_sweep(sw, out)
    assert (again.chunks_before, again.chunks_run) == (sw.n_chunks, 0)


def test_interrupt_and_resume_in_process(files, reference, tmp_path):
    sw = load_sweep(files["mc"], chunk_size=5)
    out = tmp_path / "ctrl-c"

    def stop(index, done, total):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(sw, out, on_chunk=stop)
    assert len(chunk_files(out)) == 3
    outcome = run_sweep(sw, out)
    assert (outcome.chunks_before, outcome.chunks_run) == (3, sw.n_chunks - 3)
    _same(load_results(out), reference)


def test_folder_of_another_sweep_is_refused(files, tmp_path):
    out = tmp_path / "mc"
    run_sweep(load_sweep(files["grid"]), out)
    with pytest.raises(SweepResultsError, match="holds another sweep"):
        run_sweep(load_sweep(files["mc"]), out)
    with pytest.raises(SweepResultsError, match="chunk_size 128, not 5"):
        run_sweep(load_sweep(files["grid"], chunk_size=5), out)
    other = tmp_path / "not-a-sweep"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(SweepResultsError, match="was not written by shoal"):
        run_sweep(load_sweep(files["grid"]), other)
    assert (other / "notes.txt").read_text() == "mine"
    outcome = run_sweep(load_sweep(files["mc"]), out, overwrite=True)
    assert outcome.chunks_before == 0 and outcome.complete
    assert read_manifest(out)["name"] == "test-mc"


# ---------------------------------------------------------------------------
# Summaries and the command line
# ---------------------------------------------------------------------------


def test_summary_statistics():
    df = pd.DataFrame(
        {
            "run": [0, 0, 1, 1, 2, 2, 3, 3],
            "scheme": ["A"] * 4 + ["B"] * 4,
            "vessel": [1, 2] * 4,
            "diverged": [False, False, True, True, False, False, False, False],
            "m": [1.0, 2.0, np.nan, np.nan, 10.0, 20.0, 30.0, 40.0],
        }
    )
    s = summarize(df, ["m"]).set_index("scheme")
    assert s.loc["A", "n"] == 2 and s.loc["A", "mean"] == 1.5
    assert s.loc["A", "divergence_rate"] == 0.5  # runs, not rows
    b = np.array([10.0, 20.0, 30.0, 40.0])
    assert s.loc["B", "std"] == pytest.approx(b.std(ddof=1))
    assert s.loc["B", "median"] == 25 and s.loc["B", "p5"] == pytest.approx(np.percentile(b, 5))
    assert s.loc["B", "p95"] == pytest.approx(np.percentile(b, 95))
    by = summarize(df, ["m"], by=["vessel"])
    assert len(by) == 4


def test_sweep_and_summarize_commands(files, tmp_path):
    runner = CliRunner()
    out = tmp_path / "grid"
    args = ["sweep", str(files["grid"]), "--output", str(out), "--no-progress"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "12 runs = 6 grid points x 1 sample x 2 schemes" in result.output
    assert "diverged runs: SC-ESO 0/6, HGO 0/6" in result.output
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and "resumed: 1 chunks were already done, ran 0" in again.output
    check = runner.invoke(app, ["sweep", str(files["grid"]), "--check"])
    assert check.exit_code == 0 and "eso.bandwidth" in check.output

    result = runner.invoke(app, ["summarize", str(out)])
    assert result.exit_code == 0, result.output
    summary = pd.read_csv(out / "_summary" / "summary.csv")
    assert set(summary["metric"]) == {"iae_y", "iae_x", "time_to_formation"}
    assert set(summary["scheme"]) == {"SC-ESO", "HGO"}
    for name in ("distributions.png", "heatmap-iae_y.png", "heatmap-iae_x.png"):
        png = (out / "_summary" / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    # pandas reads the dataset straight from the folder (_sweep.json, _summary are skipped)
    assert len(pd.read_parquet(out)) == 12 * 3
    bad = runner.invoke(app, ["summarize", str(out), "--metric", "iae_q"])
    assert bad.exit_code == 2 and "iae_q" in bad.output
