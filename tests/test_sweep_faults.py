"""Fault injection into the sweep store (issue 7, section 4).

Every case ends with the same check: the folder, after the final rerun,
holds exactly the rows of the local truth, bit for bit (0 rows lost, 0
duplicated, 0 different), and every failure on the way was a clear message.
The faults: SIGKILL of a worker (also during warm-up), of the client and of
the scheduler; no worker alive; SIGINT; truncated, garbage, bit-flipped
(hypothesis over byte positions) and swapped chunk files; interrupted index
writes (a row missing, a kill inside a transaction, a torn WAL, a damaged
index file); two clients; ``--overwrite`` during a live sweep; a change of
shoal's version or of the engine. Every subprocess runs with a timeout, HOME
and the working folder in a temporary folder. The exhaustive variants (every
bit of a chunk file) are ``benchmarks/fault_injection.py``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shoal
from shoal.study import store as sweep_store
from shoal.study.execution import SweepClusterError, run_sweep
from shoal.study.results import load_results
from shoal.study.spec import SweepResultsError
from shoal.study.sweep import load_sweep

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"

SWEEP = """
name = "fault"
scenario = "paper"
schemes = ["SC-ESO", "ESO"]
samples = 4
seed = 5
metrics = ["iae_x", "iae_y"]

[set]
"simulation.t_end" = 10

[[parameters]]
path = "controller.kp"
values = [8.0, 12.0]

[[parameters]]
path = "vessels.*.plant_scale"
distribution = "uniform"
low = 0.95
high = 1.05
"""
N_RUNS = 16
CHUNK = 2
N_CHUNKS = N_RUNS // CHUNK
TIMEOUT = 120  # seconds: no subprocess here may take longer (no hang)


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("faults") / "fault.toml"
    path.write_text(SWEEP, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def truth(sweep_file, tmp_path_factory) -> pd.DataFrame:
    """The sweep run here, in one process, one chunk for everything."""
    out = tmp_path_factory.mktemp("truth") / "truth"
    run_sweep(load_sweep(sweep_file, chunk_size=N_RUNS), out)
    df = load_results(out)
    assert len(df) == N_RUNS * 3
    return df


@pytest.fixture(scope="module")
def slow_file(tmp_path_factory) -> Path:
    """The same sweep with runs 20 times longer: time to kill things mid-sweep."""
    path = tmp_path_factory.mktemp("faults-slow") / "slow.toml"
    path.write_text(SWEEP.replace('"simulation.t_end" = 10', '"simulation.t_end" = 200'))
    return path


@pytest.fixture(scope="module")
def slow_truth(slow_file, tmp_path_factory) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("slow-truth") / "truth"
    run_sweep(load_sweep(slow_file, chunk_size=N_RUNS), out)
    return load_results(out)


@pytest.fixture(scope="module")
def finished(sweep_file, tmp_path_factory) -> Path:
    """A finished folder in chunks of 2 (copied by the tests that damage it)."""
    out = tmp_path_factory.mktemp("finished") / "done"
    run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out)
    return out


def _exact(df: pd.DataFrame, truth: pd.DataFrame) -> None:
    """0 rows lost, 0 duplicated, 0 different."""
    assert not df.duplicated(["run", "vessel"]).any()
    assert len(df) == len(truth)
    pd.testing.assert_frame_equal(df, truth, check_exact=True)


def _index_rows(folder: Path, table: str = "chunks") -> list[tuple]:
    con = sqlite3.connect(folder / sweep_store.INDEX)
    try:
        return con.execute(f"SELECT * FROM {table}").fetchall()  # noqa: S608
    finally:
        con.close()


def _env(home: Path) -> dict:
    env = dict(os.environ, HOME=str(home), PYTHONPATH=str(SRC), COLUMNS="200")
    env.pop("NUMBA_CACHE_DIR", None)
    if "SHOAL_CACHE_DIR" not in env:  # keep the compiled kernels of the real cache
        env["SHOAL_CACHE_DIR"] = str(Path.home() / ".cache" / "shoal" / "numba")
    return env


def _shoal(args, cwd: Path, timeout: float = TIMEOUT, **kw) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "shoal", *map(str, args)]
    return subprocess.run(
        cmd, cwd=cwd, env=_env(cwd), capture_output=True, text=True, timeout=timeout, **kw
    )


def _start(args, cwd: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "shoal", *map(str, args)]
    return subprocess.Popen(
        cmd, cwd=cwd, env=_env(cwd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _wait_for(cond, proc=None, timeout: float = 60, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the process ended before {what}: {proc.stdout.read()}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def _n_leases(folder: Path) -> int:
    try:
        return len(_index_rows(folder, "leases"))
    except sqlite3.Error:
        return 0


def _n_indexed(folder: Path) -> int:
    try:
        return len(_index_rows(folder))
    except sqlite3.Error:
        return 0


# ---------------------------------------------------------------------------
# Damaged chunk files: never served, recomputed at resume
# ---------------------------------------------------------------------------


def _damage_and_recover(finished: Path, sweep_file: Path, truth, damage) -> tuple[str, list]:
    """Copy the finished folder, damage it, check refusal and recovery; the refusal text."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "copy"
        shutil.copytree(finished, out)
        chunk = damage(out)
        with pytest.raises(SweepResultsError, match=f"chunk {chunk} ") as refused:
            load_results(out)
        assert "run the same `shoal sweep` command again" in str(refused.value)
        told = []
        outcome = run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out, notify=told.append)
        assert [i for i, _ in outcome.recomputed] == [chunk]
        assert outcome.chunks_run == 1 and outcome.complete
        assert any(t.startswith(f"recomputing chunk {chunk}: ") for t in told)
        _exact(load_results(out), truth)
        # stray files never end in .parquet: pandas reads exactly the rows too
        assert len(pd.read_parquet(out)) == len(truth)
        return str(refused.value), told


def _flip(position: int, bit: int, chunk: int = 3):
    def damage(out: Path) -> int:
        path = out / f"chunk-{chunk:06d}.parquet"
        data = bytearray(path.read_bytes())
        data[position % len(data)] ^= 1 << bit
        path.write_bytes(bytes(data))
        return chunk

    return damage


@settings(max_examples=12)
@given(position=st.integers(0, 10**6), bit=st.integers(0, 7))
def test_single_bit_flip_is_never_served(finished, sweep_file, truth, position, bit):
    text, _ = _damage_and_recover(finished, sweep_file, truth, _flip(position, bit))
    assert "SHA-256" in text


def test_truncated_garbage_and_swapped_chunks(finished, sweep_file, truth):
    def truncate(out):
        p = out / "chunk-000001.parquet"
        p.write_bytes(p.read_bytes()[:-100])
        return 1

    def garbage(out):
        (out / "chunk-000002.parquet").write_bytes(os.urandom(4000))
        return 2

    def empty(out):
        (out / "chunk-000006.parquet").write_bytes(b"")
        return 6

    def removed(out):
        (out / "chunk-000005.parquet").unlink()
        return 5

    for damage, says in ((truncate, "SHA-256"), (garbage, "SHA-256"), (empty, "SHA-256"),
                         (removed, "missing")):  # fmt: skip
        text, _ = _damage_and_recover(finished, sweep_file, truth, damage)
        assert says in text

    # a chunk file copied over another: its rows would be lost and duplicated
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "copy"
        shutil.copytree(finished, out)
        shutil.copyfile(out / "chunk-000004.parquet", out / "chunk-000007.parquet")
        with pytest.raises(SweepResultsError, match="chunk 7 "):
            load_results(out)
        r = _shoal(["summarize", out, "--no-figures"], cwd=Path(tmp))
        assert r.returncode == 2 and "chunk 7" in r.stdout, r.stdout
        told = []
        outcome = run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out, notify=told.append)
        assert [i for i, _ in outcome.recomputed] == [7]
        _exact(load_results(out), truth)


def test_file_not_in_the_index_and_beyond_the_last_chunk(finished, sweep_file, truth, tmp_path):
    """A kill between the rename of a chunk file and its index commit; a stray chunk."""

    def unrecorded(out):
        con = sqlite3.connect(out / sweep_store.INDEX)
        with con:
            con.execute("DELETE FROM chunks WHERE idx = 4")
        con.close()
        return 4

    text, told = _damage_and_recover(finished, sweep_file, truth, unrecorded)
    assert "not in the index" in text and "not in the index" in told[0]

    # a chunk file that is no chunk of this sweep: refused, then set aside (kept) at resume
    out = tmp_path / "stray"
    shutil.copytree(finished, out)
    shutil.copyfile(out / "chunk-000000.parquet", out / "chunk-000099.parquet")
    with pytest.raises(SweepResultsError, match="chunk 99 .*not in the index"):
        load_results(out)
    told = []
    outcome = run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out, notify=told.append)
    assert outcome.chunks_run == 0 and outcome.recomputed[0][0] == 99
    assert "beyond this sweep's last chunk" in told[0] and ".chunk-000099.rejected-" in told[0]
    _exact(load_results(out), truth)
    assert len(pd.read_parquet(out)) == len(truth)


def test_old_format_folder_is_refused(tmp_path, sweep_file):
    out = tmp_path / "old"
    out.mkdir()
    (out / "_sweep.json").write_text("{}")
    (out / "chunk-000000.parquet").write_bytes(b"PAR1")
    for call in (lambda: load_results(out), lambda: run_sweep(load_sweep(sweep_file), out),
                 lambda: run_sweep(load_sweep(sweep_file), out, overwrite=True)):  # fmt: skip
        with pytest.raises(SweepResultsError, match="older shoal.*--output"):
            call()
    assert sorted(p.name for p in out.iterdir()) == ["_sweep.json", "chunk-000000.parquet"]


# ---------------------------------------------------------------------------
# The index: interrupted writes, damage
# ---------------------------------------------------------------------------

_KILL_IN_TRANSACTION = """
import os, signal, sqlite3, sys
con = sqlite3.connect(sys.argv[1], isolation_level=None)
con.execute("BEGIN IMMEDIATE")
con.execute("DELETE FROM chunks")
con.execute("INSERT INTO chunks VALUES (0, 0, 2, 6, 1, 'bad', 'x', 'now')")
con.execute("UPDATE meta SET value = '\\"other\\"' WHERE key = 'fingerprint'")
print("in transaction", flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_interrupted_and_damaged_index(finished, sweep_file, truth, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(finished, out)
    before = _index_rows(out)
    # a client killed inside an index transaction: nothing of it stays
    r = subprocess.run([sys.executable, "-c", _KILL_IN_TRANSACTION, out / sweep_store.INDEX],
                       capture_output=True, text=True, timeout=TIMEOUT)  # fmt: skip
    assert r.returncode == -signal.SIGKILL and "in transaction" in r.stdout
    assert _index_rows(out) == before
    _exact(load_results(out), truth)
    outcome = run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out)
    assert outcome.chunks_run == 0 and outcome.complete
    # a torn write-ahead log (garbage frames after a crash): SQLite ignores them
    (out / (sweep_store.INDEX + "-wal")).write_bytes(os.urandom(5000))
    _exact(load_results(out), truth)
    # a damaged index file: a clear error and how to recover, never a traceback or rows
    (out / (sweep_store.INDEX + "-wal")).unlink(missing_ok=True)
    data = bytearray((out / sweep_store.INDEX).read_bytes())
    data[:100] = os.urandom(100)
    (out / sweep_store.INDEX).write_bytes(bytes(data))
    with pytest.raises(SweepResultsError, match="index is damaged.*--overwrite"):
        load_results(out)
    r = _shoal(["summarize", out], cwd=tmp_path)
    assert r.returncode == 2 and "index is damaged" in r.stdout
    r = _shoal(["sweep", sweep_file, "--output", out, "--chunk-size", CHUNK], cwd=tmp_path)
    assert r.returncode == 2 and "--overwrite" in r.stdout
    r = _shoal(["sweep", sweep_file, "--output", out, "--chunk-size", CHUNK, "--overwrite",
                "--no-progress"], cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stdout
    _exact(load_results(out), truth)


def test_index_without_its_first_transaction_is_resumable(sweep_file, truth, tmp_path):
    """A client killed after creating the index file, before its first commit."""
    out = tmp_path / "new"
    out.mkdir()
    from shoal.safety import write_marker

    write_marker(out, "sweep", "shoal sweep")
    sqlite3.connect(out / sweep_store.INDEX).close()  # an empty database file
    with pytest.raises(SweepResultsError):
        load_results(out)
    run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out)
    _exact(load_results(out), truth)


# ---------------------------------------------------------------------------
# Versions, engines, scenario values
# ---------------------------------------------------------------------------


def test_version_engine_or_parameter_values_change_is_refused(
    finished, sweep_file, tmp_path, monkeypatch
):
    out = tmp_path / "copy"
    shutil.copytree(finished, out)
    monkeypatch.setattr(shoal, "__version__", "99.0")
    with pytest.raises(SweepResultsError, match=r"shoal's version \(0\.1\.0 there, 99\.0 now\)"):
        run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out)
    monkeypatch.undo()
    from shoal.engine import jit as _jit

    monkeypatch.setattr(_jit, "_source_hash", lambda: "0123456789abcdef")
    with pytest.raises(SweepResultsError, match="engine's source .hash.*--overwrite.*--output"):
        run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out)
    monkeypatch.undo()
    # a named parameter set whose values changed between releases (same name in the file)
    import dataclasses

    from shoal.model import vessel

    ps = vessel.PARAMETER_SETS["cybership2-fu2021"]
    changed = dataclasses.replace(ps, m11=ps.m11 * 1.01)
    monkeypatch.setitem(vessel.PARAMETER_SETS, "cybership2-fu2021", changed)
    with pytest.raises(SweepResultsError, match="base scenario's resolved values changed"):
        run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out)
    monkeypatch.undo()
    assert len(load_results(out)) == N_RUNS * 3  # nothing was touched


# ---------------------------------------------------------------------------
# Clients: killed, interrupted, two at once, --overwrite during a live sweep
# ---------------------------------------------------------------------------


def _sweep_args(sweep_file, out, *extra):
    return ["sweep", sweep_file, "--output", out, "--chunk-size", 1, "--no-progress", *extra]


def test_client_killed_interrupted_and_two_clients(sweep_file, truth, tmp_path):
    out = tmp_path / "out"
    # SIGKILL of the client at a few moments, then SIGINT, then the rerun finishes
    for n in (2, 5):
        proc = _start(_sweep_args(sweep_file, out), tmp_path)
        _wait_for(lambda n=n: _n_indexed(out) >= n, proc, what=f"{n} chunks")
        proc.kill()
        proc.wait(timeout=TIMEOUT)
        proc.stdout.close()
    n = _n_indexed(out)
    proc = _start(_sweep_args(sweep_file, out), tmp_path)
    _wait_for(lambda: _n_indexed(out) > n, proc, what="one more chunk")
    proc.send_signal(signal.SIGINT)
    text, _ = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130, text
    assert "interrupted: " in text and f"of {N_RUNS} chunks done; run the same command" in text
    assert "Traceback" not in text
    assert _index_rows(out, "leases") == []  # the lease was released
    # two clients at once: both finish, each chunk once, exactly the truth
    procs = [_start(_sweep_args(sweep_file, out), tmp_path) for _ in range(2)]
    texts = [p.communicate(timeout=TIMEOUT)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], texts
    _exact(load_results(out), truth)
    assert len(_index_rows(out)) == N_RUNS
    assert _index_rows(out, "leases") == [] and _index_rows(out, "claims") == []
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]


def test_overwrite_is_refused_while_a_client_is_live(sweep_file, truth, tmp_path):
    """A live client (this test process: lease, heartbeat, claims) holds the folder."""
    from shoal.study.execution import run_chunk

    out = tmp_path / "live"
    sw = load_sweep(sweep_file, chunk_size=1)
    store = sweep_store.SweepStore.open(sw, out, expiry=5)
    try:
        got, _ = store.claim(set(range(sw.n_chunks)), 4)
        for i in got[:3]:
            store.write_chunk(i, run_chunk(sw.chunk_task(i)))
        time.sleep(1.5)  # a few heartbeats
        r = _shoal(_sweep_args(sweep_file, out, "--overwrite"), cwd=tmp_path)
        assert r.returncode == 2 and "refusing --overwrite" in r.stdout, r.stdout
        assert f"pid {os.getpid()}" in r.stdout
        assert len(_index_rows(out)) == 3  # nothing of the live sweep was touched
        # a second client joins: it claims only what no live client holds, and leaves
        # the live client's temporary file alone
        tmp_file = out / f".chunk-{got[3]:06d}.{store.client}.tmp"
        tmp_file.write_bytes(b"being written")
        second = sweep_store.SweepStore.open(sw, out)
        try:
            assert second.done_chunks() == set(got[:3])
            mine, held = second.claim(set(range(sw.n_chunks)), None)
            assert got[3] not in mine and held == 1
            assert sorted(mine) == sorted(set(range(sw.n_chunks)) - set(got))
        finally:
            second.close()
        assert tmp_file.read_bytes() == b"being written"
    finally:
        store.close()
    r = _shoal(_sweep_args(sweep_file, out), cwd=tmp_path)
    assert r.returncode == 0 and "resumed: 3 chunks" in r.stdout, r.stdout
    _exact(load_results(out), truth)
    # the sweep done, --overwrite starts again and removes only what shoal wrote
    (out / "notes.txt").write_text("mine")
    r = _shoal(_sweep_args(sweep_file, out, "--overwrite"), cwd=tmp_path)
    assert r.returncode == 0, r.stdout
    assert (out / "notes.txt").read_text() == "mine"
    _exact(load_results(out), truth)


def test_stale_leases_are_taken_over(finished, sweep_file, truth, tmp_path):
    """The lease of a dead client (pid gone on this host) and of a silent one (no heartbeat)."""
    out = tmp_path / "copy"
    shutil.copytree(finished, out)
    con = sqlite3.connect(out / sweep_store.INDEX)
    import socket

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    with con:
        con.execute("DELETE FROM chunks WHERE idx IN (1, 2)")
        now = time.time()
        con.execute("INSERT INTO leases VALUES ('1-a', ?, ?, ?, ?, 30)",
                    (dead.pid, socket.gethostname(), now, now))  # fmt: skip
        con.execute("INSERT INTO leases VALUES ('2-b', 1, 'elsewhere', ?, ?, 30)",
                    (now - 100, now - 100))  # fmt: skip
        con.execute("INSERT INTO claims VALUES (1, '1-a')")
        con.execute("INSERT INTO claims VALUES (2, '2-b')")
    con.close()
    (out / ".chunk-000001.1-a.tmp").write_bytes(b"half")
    told = []
    outcome = run_sweep(load_sweep(sweep_file, chunk_size=CHUNK), out, notify=told.append)
    assert outcome.chunks_run == 2 and outcome.complete
    assert sum("took over from a stale client" in t for t in told) == 2, told
    assert not (out / ".chunk-000001.1-a.tmp").exists()
    _exact(load_results(out), truth)


# ---------------------------------------------------------------------------
# Dask: workers, scheduler and client killed; no worker alive
# ---------------------------------------------------------------------------


@contextlib.contextmanager
def cluster(folder: Path, n_workers: int = 2):
    """A scheduler and workers (1 thread, no nanny) on loopback, each its own process."""
    sched_file = folder / "scheduler.json"
    logs = open(folder / "cluster.log", "w")  # noqa: SIM115
    procs = []
    cmd = [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
           "--port", "0", "--no-dashboard", "--scheduler-file", sched_file,
           "--idle-timeout", "300"]  # fmt: skip
    env = _env(folder)
    try:
        procs.append(subprocess.Popen(list(map(str, cmd)), stdout=logs, stderr=logs, env=env))
        _wait_for(sched_file.exists, what="the scheduler")
        address = None
        while address is None:
            with contextlib.suppress(json.JSONDecodeError, KeyError):
                address = json.loads(sched_file.read_text())["address"]
        for i in range(n_workers):
            procs.append(_worker(address, i, logs, env))
        yield address, procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.kill()
            p.wait(timeout=TIMEOUT)
        logs.close()


def _worker(address: str, i: int, logs, env) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
           "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}-{time.time()}",
           "--death-timeout", "30"]  # fmt: skip
    return subprocess.Popen(cmd, stdout=logs, stderr=logs, env=env)


def _n_workers(address: str) -> int:
    from distributed import Client

    with Client(address, timeout="20s") as c:
        return len(c.nthreads())


def test_dask_workers_killed_at_warm_up_and_mid_sweep(slow_file, slow_truth, tmp_path):
    out = tmp_path / "dask"
    with cluster(tmp_path, n_workers=2) as (address, procs):
        _wait_for(lambda: _n_workers(address) == 2, timeout=60, what="two workers")
        # a worker killed during the warm-up, then the other one mid-sweep; a fresh one joins
        proc = _start(_sweep_args(slow_file, out, "--scheduler", address), tmp_path)
        # the client holds its lease and has no chunk done: it is connecting to the
        # scheduler or warming the workers up (loading the compiled kernels)
        _wait_for(lambda: _n_leases(out) == 1, proc, timeout=60, what="the lease")
        time.sleep(0.3)
        assert _n_indexed(out) == 0
        procs[1].kill()
        _wait_for(lambda: _n_indexed(out) >= 3, proc, timeout=90, what="3 chunks")
        procs.append(_worker(address, 9, open(os.devnull, "w"), _env(tmp_path)))
        procs[2].kill()
        text, _ = proc.communicate(timeout=TIMEOUT)
        assert proc.returncode == 0, text
        assert "Traceback" not in text
    _exact(load_results(out), slow_truth)


def _dask_args(slow_file, out, address):
    return _sweep_args(slow_file, out, "--scheduler", address, "--worker-timeout", 3)


def test_dask_no_worker_scheduler_and_client_killed(slow_file, slow_truth, tmp_path):
    out = tmp_path / "dask"
    with cluster(tmp_path, n_workers=1) as (address, procs):
        _wait_for(lambda: _n_workers(address) == 1, timeout=60, what="a worker")
        # the client killed mid-sweep
        proc = _start(_dask_args(slow_file, out, address), tmp_path)
        _wait_for(lambda: _n_indexed(out) >= 2, proc, timeout=90, what="2 chunks")
        proc.kill()
        proc.wait(timeout=TIMEOUT)
        proc.stdout.close()
        # the only worker killed mid-sweep: a clear error within the timeout, not a hang
        proc = _start(_dask_args(slow_file, out, address), tmp_path)
        n = _n_indexed(out)
        _wait_for(lambda: _n_indexed(out) > n, proc, timeout=90, what="one more chunk")
        procs[1].kill()
        t0 = time.monotonic()
        text, _ = proc.communicate(timeout=TIMEOUT)
        assert proc.returncode == 1 and "no Dask worker is alive" in text, text
        assert "--worker-timeout" in text and "Traceback" not in text
        assert time.monotonic() - t0 < 30
        # no worker at the start: the same, at once
        r = _shoal(_dask_args(slow_file, out, address), cwd=tmp_path)
        assert r.returncode == 1 and "no Dask worker is alive" in r.stdout, r.stdout
        # the scheduler killed mid-sweep
        procs.append(_worker(address, 1, open(os.devnull, "w"), _env(tmp_path)))
        proc = _start(_dask_args(slow_file, out, address), tmp_path)
        n = _n_indexed(out)
        _wait_for(lambda: _n_indexed(out) > n, proc, timeout=90, what="one more chunk")
        procs[0].kill()
        text, _ = proc.communicate(timeout=TIMEOUT)
        assert proc.returncode == 1 and "Dask scheduler" in text, text
        assert "Traceback" not in text
        assert _n_indexed(out) < N_RUNS
    with pytest.raises(SweepClusterError, match="cannot reach the Dask scheduler"):
        run_sweep(load_sweep(slow_file, chunk_size=1), out, scheduler=address, worker_timeout=2)
    run_sweep(load_sweep(slow_file, chunk_size=1), out)  # the final rerun, here
    _exact(load_results(out), slow_truth)


# ---------------------------------------------------------------------------
# --output targets of `shoal sweep` (HOME and the working folder are temporary)
# ---------------------------------------------------------------------------


def test_sweep_output_targets_are_checked_before_any_work(sweep_file, tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from shoal.cli.main import app
    from shoal.safety import write_marker

    home, work = tmp_path / "home", tmp_path / "work"
    home.mkdir()
    work.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(work)
    (work / "mine").mkdir()
    (work / "mine" / "notes.txt").write_text("mine")
    (work / "file.txt").write_text("mine")
    (work / "run-results").mkdir()
    write_marker(work / "run-results", "results", "shoal run")
    (work / "run-results" / "metrics.csv").write_text("x")
    cases = {
        ".": "current folder",
        str(home): "home folder",
        str(work / "mine"): "was not written by shoal",
        str(work / "file.txt"): "not a folder",
        str(work / "run-results"): "`shoal run` results",
    }
    runner = CliRunner()
    for target, says in cases.items():
        for extra in ([], ["--overwrite"]):
            args = ["sweep", str(sweep_file), "--output", target, "--no-progress", *extra]
            r = runner.invoke(app, args)
            assert r.exit_code == 2 and says in " ".join(r.output.split()), (target, r.output)
            assert "runs in" not in r.output  # refused before any work
    assert (work / "mine" / "notes.txt").read_text() == "mine"
    assert (work / "file.txt").read_text() == "mine"
    assert sorted(p.name for p in (work / "run-results").iterdir()) == [
        ".shoal-folder.json",
        "metrics.csv",
    ]
    assert sorted(p.name for p in home.iterdir()) == []
