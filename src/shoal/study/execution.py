"""Running a sweep: a chunk of runs is one engine call with plain-data inputs (a ChunkTask,
picklable to Dask workers); chunks run locally or on a Dask cluster, each written to the
checksummed store (shoal.study.store) as soon as it is done.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shoal.scenario.schema import ScenarioFileError
from shoal.study.check import _case_problem
from shoal.study.design import Parameter, Sweep, _case_data
from shoal.study.paths import _PathError, resolve_data
from shoal.study.spec import _CHUNK_RE, _METADATA_KEY, IDENTITY_COLUMNS, SweepCaseError

__all__ = [
    "ChunkTask",
    "SweepOutcome",
    "run_chunk",
    "run_sweep",
    "read_manifest",
]

# ---------------------------------------------------------------------------
# Running one chunk (anywhere: here, or on a Dask worker)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ChunkTask:
    """The work of one chunk, in plain data (pickled to Dask workers).

    Attributes:
        index: the chunk's number (its file name).
        start, stop: its runs, ``range(start, stop)``.
        base: the sweep's base scenario data.
        source: the base scenario file (for messages).
        assignments: per parameter ``(name, leaves, operation)``.
        cases: per case ``(case, point, sample, seed, values)``, values in parameter order.
        n_schemes: schemes per case.
        metrics: metric columns to keep.
        columns: ``(name, type)`` of the parameter columns.
        threads: engine threads (None: all cores).
        fingerprint: the sweep's fingerprint (stored in the file).
    """

    index: int
    start: int
    stop: int
    base: dict
    source: str
    assignments: tuple
    cases: tuple
    n_schemes: int
    metrics: tuple[str, ...]
    columns: tuple[tuple[str, str], ...]
    threads: int | None
    fingerprint: str


def _bad_case(task: ChunkTask, case, point, sample, values, exc) -> SweepCaseError:
    """The error :func:`run_chunk` raises for a case the scenario loader rejects."""
    owners = [
        Parameter(name=n, path=".".join(leaves[0]), leaves=leaves, kind="", operation=op, field=n)
        for n, leaves, op in task.assignments
    ]
    problems = _case_problem(owners, exc, values, point, sample)
    problems = [(f, f"case {case} (chunk {task.index}): {m}") for f, m in problems]
    return SweepCaseError(task.source, problems)


def _arrow_type(kind: str):
    import pyarrow as pa

    return {
        "bool": pa.bool_(),
        "int64": pa.int64(),
        "float64": pa.float64(),
        "string": pa.string(),
        "json": pa.string(),
    }[kind]


def result_schema(columns: Sequence[tuple[str, str]], metrics: Sequence[str], meta: dict | None):
    """The Arrow schema of a sweep's result rows."""
    import pyarrow as pa

    fields = [
        pa.field("run", pa.int64()),
        pa.field("point", pa.int64()),
        pa.field("sample", pa.int64()),
        pa.field("seed", pa.int64()),
        pa.field("scheme", pa.string()),
        pa.field("vessel", pa.int64()),
        pa.field("diverged", pa.bool_()),
        pa.field("diverged_at", pa.float64()),
    ]
    fields += [pa.field(name, _arrow_type(kind)) for name, kind in columns]
    fields += [pa.field(m, pa.float64()) for m in metrics]
    metadata = {_METADATA_KEY: json.dumps(meta).encode()} if meta else None
    return pa.schema(fields, metadata=metadata)


def run_chunk(task: ChunkTask):
    """Simulate one chunk and return its rows as a :class:`pyarrow.Table`.

    A pure function of the task: the same task gives the same table on any
    machine, with any number of engine threads.
    """
    import pyarrow as pa

    from shoal.engine.simulation import simulate
    from shoal.report.metrics import metrics_table

    names = [name for name, _, _ in task.assignments]
    by_case = {}
    for case, point, sample, seed, values in task.cases:
        vals = dict(zip(names, values, strict=True))
        try:  # load_sweep resolved only some cases: this one may be bad
            data = _case_data(task.base, task.assignments, vals, sample_seed=seed)
            scenario = resolve_data(data, task.source)
        except (ScenarioFileError, _PathError) as exc:
            raise _bad_case(task, case, point, sample, vals, exc) from None
        by_case[case] = (point, sample, seed, vals, scenario)

    # group the runs by simulation options (a sweep may vary dt or t_end)
    groups: dict[Any, list[tuple[int, Any]]] = {}
    for r in range(task.start, task.stop):
        case, k = divmod(r, task.n_schemes)
        scenario = by_case[case][4]
        opts = dataclasses.replace(scenario.options, record_interval=0.0, threads=task.threads)
        groups.setdefault(opts, []).append((r, scenario.run_for(scenario.schemes[k])))

    parts = {}
    for opts, items in groups.items():
        result = simulate([run for _, run in items], opts)
        mt = metrics_table(result)
        for j, (r, _) in enumerate(items):
            parts[r] = (mt[mt["run"] == j], float(result.failure[j, 0]))

    cols: dict[str, list] = {c: [] for c in IDENTITY_COLUMNS}
    kinds = dict(task.columns)
    for name in kinds:
        cols[name] = []
    for m in task.metrics:
        cols[m] = []
    for r in range(task.start, task.stop):
        case = r // task.n_schemes
        point, sample, seed, vals, _ = by_case[case]
        rows, t_fail = parts[r]
        n = len(rows)
        cols["run"] += [r] * n
        cols["point"] += [point] * n
        cols["sample"] += [sample] * n
        cols["seed"] += [seed] * n
        cols["scheme"] += rows["scheme"].tolist()
        cols["vessel"] += rows["vessel"].astype(int).tolist()
        diverged = rows["diverged"].astype(bool).tolist()
        cols["diverged"] += diverged
        cols["diverged_at"] += [t_fail if d else math.nan for d in diverged]
        for name, kind in kinds.items():
            v = vals[name]
            cols[name] += [json.dumps(v) if kind == "json" else v] * n
        for m in task.metrics:
            cols[m] += rows[m].astype(float).tolist()
    meta = {"fingerprint": task.fingerprint, "chunk": task.index, "runs": [task.start, task.stop]}
    schema = result_schema(task.columns, task.metrics, meta)
    return pa.Table.from_pydict(cols, schema=schema)


def warm_worker() -> int:
    """Import shoal and load its compiled kernels (run on each Dask worker first)."""
    from shoal.engine.simulation import simulate
    from shoal.scenario.definition import paper_scenario

    sc = paper_scenario()
    simulate(sc.runs(), dataclasses.replace(sc.options, t_end=0.05, record_interval=0, threads=1))
    return os.getpid()


# ---------------------------------------------------------------------------
# The results folder (the store itself is shoal.study.store)
# ---------------------------------------------------------------------------


class SweepClusterError(RuntimeError):
    """The Dask cluster cannot run the sweep (no scheduler, no live worker); says how to fix."""


def _chunk_path(folder: Path, index: int) -> Path:
    return folder / f"chunk-{index:06d}.parquet"


def read_manifest(folder: str | Path) -> dict:
    """The description of the sweep in a results folder, from its index.

    Raises:
        SweepResultsError: not a results folder, an older shoal's folder, a damaged index.
    """
    from shoal.study.store import read_index

    return read_index(folder)


def chunk_files(folder: str | Path) -> list[Path]:
    """The ``chunk-*.parquet`` files of a results folder, in chunk order (not verified)."""
    folder = Path(folder)
    files = [p for p in folder.iterdir() if _CHUNK_RE.match(p.name)]
    return sorted(files, key=lambda p: int(_CHUNK_RE.match(p.name).group(1)))


# ---------------------------------------------------------------------------
# Running a sweep
# ---------------------------------------------------------------------------

_WAIT_POLL_S = 0.5  # how often a client waiting on another client's chunks looks again
_MAX_RESUBMITS = 3  # times a chunk lost with its worker is submitted again


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes:
        folder: the results folder.
        n_runs, n_chunks: the sweep's size.
        chunks_before: chunks already done (verified) when it started.
        chunks_run: chunks run by this call.
        runs_run: runs simulated by this call.
        wall_time: seconds from the first chunk started to the last one written (not
            counting a cluster's start or shutdown).
        startup_time: seconds spent starting or connecting to a cluster and loading the
            compiled kernels on its workers.
        executor: ``local``, ``local-cluster (N workers)`` or the scheduler address.
        chunks_done: chunks done in the folder at the end (this and other clients).
        recomputed: ``(chunk, reason)`` of each chunk found bad and run again.
        resubmitted: chunks submitted again after their Dask worker was lost.
    """

    folder: Path
    n_runs: int
    n_chunks: int
    chunks_before: int
    chunks_run: int
    runs_run: int
    wall_time: float
    startup_time: float
    executor: str
    chunks_done: int = -1
    recomputed: list = field(default_factory=list)
    resubmitted: int = 0

    @property
    def complete(self) -> bool:
        if self.chunks_done >= 0:
            return self.chunks_done == self.n_chunks
        return self.chunks_before + self.chunks_run == self.n_chunks

    @property
    def runs_per_second(self) -> float:
        return self.runs_run / self.wall_time if self.wall_time > 0 else math.nan


def run_sweep(
    sweep: Sweep,
    folder: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    client=None,
    engine_threads: int | None = None,
    overwrite: bool = False,
    progress: bool = False,
    console=None,
    on_chunk: Callable[[int, int, int], None] | None = None,
    worker_timeout: float = 60.0,
    lease_expiry: float | None = None,
    notify: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run every chunk of ``sweep`` that is not done (verified) into ``folder``.

    Args:
        sweep: from :func:`load_sweep`.
        folder: the results folder (created; resumed if it holds this sweep; joined
            if another client is running this sweep there).
        scheduler: address of a Dask scheduler; the chunks run on its workers.
        workers: start a local Dask cluster of this many worker processes.
        client: a connected :class:`distributed.Client` to run on (left open); use it
            rather than ``scheduler`` where the process already has a client.
        engine_threads: engine threads per chunk (default: all cores here, 1 on Dask
            workers, so that workers do not oversubscribe the cores).
        overwrite: start again in a folder that holds another (or this) sweep
            (refused while another client is writing there).
        progress: show a Rich progress bar (chunks done, runs/s, time left).
        console: the Rich console of the progress bar.
        on_chunk: called as ``on_chunk(index, chunks_done, n_chunks)`` after each chunk
            is written and recorded.
        worker_timeout: seconds (on a Dask cluster) to wait for the scheduler to answer
            and for at least one live worker before failing with
            :class:`SweepClusterError`.
        lease_expiry: seconds without a heartbeat after which this client's lease is
            stale (default :data:`shoal.study.store.DEFAULT_LEASE_EXPIRY`).
        notify: called with each line worth telling the user (chunks recomputed and
            why, a stale client taken over, chunks retried after a lost worker).

    Raises:
        SweepResultsError: ``folder`` may not be written, holds something else, or
            another client is writing it while ``overwrite`` is asked.
        SweepClusterError: no scheduler or no live worker within ``worker_timeout``.
    """
    from shoal.study.store import DEFAULT_LEASE_EXPIRY, SweepStore

    folder = Path(folder)
    if sum(x is not None for x in (scheduler, workers, client)) > 1:
        raise ValueError("give one of scheduler, workers or client")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if not worker_timeout > 0:
        raise ValueError(f"worker_timeout must be > 0 s, got {worker_timeout}")
    tell = notify or (lambda text: None)
    with SweepStore.open(
        sweep,
        folder,
        overwrite=overwrite,
        expiry=lease_expiry or DEFAULT_LEASE_EXPIRY,
        notify=tell,
    ) as store:
        done = store.done_chunks()
        todo = set(range(sweep.n_chunks)) - done
        before = len(done)
        state = {"chunks": 0, "runs": 0, "t0": None, "t1": None, "resubmitted": 0}
        bar = _ProgressBar(sweep, before, progress, console)

        def finished(index: int, table) -> None:
            store.write_chunk(index, table)
            todo.discard(index)
            state["chunks"] += 1
            state["runs"] += len(sweep.chunk_runs(index))
            bar.advance(state["runs"])
            if on_chunk is not None:
                on_chunk(index, before + state["chunks"], sweep.n_chunks)

        t_start = time.perf_counter()
        startup = 0.0
        if scheduler is None and workers is None and client is None:
            executor = "local"
            with bar:
                state["t0"] = bar.start()
                while True:
                    got, waiting = store.claim(todo, 1)
                    if not got:
                        if not waiting:
                            break
                        time.sleep(_WAIT_POLL_S)
                        continue
                    finished(got[0], run_chunk(sweep.chunk_task(got[0], engine_threads)))
                state["t1"] = time.perf_counter()
        else:
            executor, startup = _run_on_dask(
                sweep, store, todo, finished, bar, state, tell,
                scheduler=scheduler, workers=workers, client=client,
                engine_threads=engine_threads, worker_timeout=worker_timeout,
            )  # fmt: skip
        chunks_done = store.n_done()
        recomputed = list(store.recomputed)
    t0 = state["t0"] if state["t0"] is not None else t_start
    t1 = state["t1"] if state["t1"] is not None else time.perf_counter()
    return SweepOutcome(
        folder=folder,
        n_runs=sweep.n_runs,
        n_chunks=sweep.n_chunks,
        chunks_before=before,
        chunks_run=state["chunks"],
        runs_run=state["runs"],
        wall_time=t1 - t0,
        startup_time=startup,
        executor=executor,
        chunks_done=chunks_done,
        recomputed=recomputed,
        resubmitted=state["resubmitted"],
    )


def _run_on_dask(
    sweep, store, todo, finished, bar, state, tell, *, scheduler, workers, client,
    engine_threads, worker_timeout,
) -> tuple[str, float]:  # fmt: skip
    """The chunks of ``todo`` on a Dask cluster; returns ``(executor, startup seconds)``."""
    import concurrent.futures

    from distributed import Client
    from distributed import wait as dask_wait

    t_start = time.perf_counter()
    cluster = None
    own_client = client is None
    where = scheduler
    # Dask logs every reconnection attempt with a traceback; shoal says what failed instead
    quiet = contextlib.ExitStack()
    quiet.enter_context(_quiet_logger("distributed"))
    try:
        if client is not None:
            executor = where = str(client.scheduler.address)
        elif workers is not None:
            cluster, client, executor = local_cluster(workers)
            where = executor
        else:
            executor = scheduler
            try:
                client = Client(scheduler, timeout=f"{worker_timeout}s")
            except OSError as exc:
                raise SweepClusterError(
                    f"cannot reach the Dask scheduler at {scheduler} within {worker_timeout:g} "
                    f"s ({exc}); check the address and that the scheduler runs, or wait "
                    "longer with --worker-timeout SECONDS"
                ) from None
        if todo:
            _wait_for_a_worker(client, where, worker_timeout)
            _warm(client)
        startup = time.perf_counter() - t_start
        threads = engine_threads or 1
        token = uuid.uuid4().hex[:8]
        attempts: dict[int, int] = {}
        pending: dict = {}

        def submit(i: int) -> None:
            n = attempts.get(i, 0)
            key = f"shoal-sweep-{sweep.fingerprint[:12]}-{token}-chunk-{i:06d}-{n}"
            fut = client.submit(
                run_chunk, sweep.chunk_task(i, threads), key=key, pure=False, retries=2
            )
            pending[fut] = i

        with bar:
            state["t0"] = bar.start()
            try:
                no_worker_since = None
                while True:
                    if not pending:
                        got, waiting = store.claim(todo, None)
                        if not got:
                            if not waiting:
                                break
                            time.sleep(_WAIT_POLL_S)
                            continue
                        for i in got:
                            submit(i)
                    try:
                        ready, _ = dask_wait(
                            list(pending), timeout=1.0, return_when="FIRST_COMPLETED"
                        )
                    except TimeoutError:
                        ready = ()
                    if not ready:
                        no_worker_since = _check_workers(
                            client, where, worker_timeout, no_worker_since
                        )
                        continue
                    no_worker_since = None
                    for fut in ready:
                        i = pending.pop(fut)
                        if fut.status == "finished":
                            finished(i, fut.result())
                            fut.release()
                            continue
                        exc = _lost_worker(fut)
                        if exc is None or attempts.get(i, 0) >= _MAX_RESUBMITS:
                            fut.result()  # raises the chunk's own error
                        attempts[i] = attempts.get(i, 0) + 1
                        state["resubmitted"] += 1
                        tell(f"retrying chunk {i}: {exc}")
                        fut.release()
                        submit(i)
                state["t1"] = time.perf_counter()
            except (OSError, concurrent.futures.CancelledError) as exc:
                # CommClosedError, FuturesCancelledError: the scheduler went away
                raise SweepClusterError(
                    f"lost the connection to the Dask scheduler at {where} "
                    f"({type(exc).__name__}: {exc}): restart it and its workers and run the "
                    "same command again (the chunks done are kept)"
                ) from None
            except BaseException:
                with contextlib.suppress(Exception):
                    client.cancel(list(pending))
                raise
    finally:
        if own_client and client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=10)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close(timeout=10)
        quiet.close()
    return executor, startup


def local_cluster(workers: int):
    """(cluster, client, label) of a local Dask cluster of ``workers`` processes, one thread
    each, on 127.0.0.1 only, without a dashboard."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=40,
    )
    return cluster, Client(cluster), f"local-cluster ({workers} worker{'s' * (workers != 1)})"


@contextlib.contextmanager
def _quiet_logger(name: str):
    """Only critical messages from the logger ``name`` and its children, for a while."""
    import logging

    names = [name] + [n for n in logging.root.manager.loggerDict if n.startswith(name + ".")]
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _no_worker_error(where: str, timeout: float) -> SweepClusterError:
    return SweepClusterError(
        f"no Dask worker is alive at {where} (waited {timeout:g} s): start workers "
        f"(`dask worker {where}`) and run the same command again (the chunks done are "
        "kept), or wait longer with --worker-timeout SECONDS"
    )


def _wait_for_a_worker(client, where: str, timeout: float) -> None:
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        raise _no_worker_error(where, timeout) from None


def _warm(client) -> None:
    """Load the compiled kernels on every worker, best effort: a worker that dies or
    fails here costs nothing (its chunks are simply run elsewhere)."""
    with contextlib.suppress(Exception):
        client.run(warm_worker, on_error="ignore")


def _check_workers(client, where: str, timeout: float, since: float | None) -> float | None:
    """Fail when no worker (or no scheduler) has been alive for ``timeout`` seconds."""
    try:
        alive = len(client.nthreads()) > 0
        why = None
    except Exception as exc:  # noqa: BLE001 (the scheduler went away)
        alive, why = False, exc
    if alive:
        return None
    now = time.monotonic()
    if since is None:
        return now
    if now - since > timeout:
        if why is not None:
            raise SweepClusterError(
                f"lost the Dask scheduler at {where} ({type(why).__name__}: {why}) for "
                f"{timeout:g} s: restart it and its workers and run the same command again "
                "(the chunks done are kept), or wait longer with --worker-timeout SECONDS"
            )
        raise _no_worker_error(where, timeout)
    return since


def _lost_worker(fut) -> str | None:
    """Why ``fut`` failed when its worker (or the scheduler) was lost, else None."""
    from distributed.scheduler import KilledWorker

    if fut.status == "cancelled":
        return "the cluster cancelled it (a scheduler restart or lost connection)"
    try:
        exc = fut.exception(timeout=10)
    except Exception as e:  # noqa: BLE001
        return f"its result could not be fetched ({type(e).__name__})"
    if isinstance(exc, KilledWorker):
        return "the workers running it were lost"
    if isinstance(exc, OSError):
        return f"the connection to its worker failed ({type(exc).__name__})"
    return None


class _ProgressBar:
    """Rich progress: chunks done, runs per second, time left (a no-op when disabled)."""

    def __init__(self, sweep: Sweep, done: int, enabled: bool, console):
        self.sweep = sweep
        self.done = done
        self.enabled = enabled
        self.console = console
        self.progress = None
        self.task = None
        self.t0 = 0.0

    def __enter__(self):
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("chunks"),
                TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(),
                TextColumn("left"),
                TimeRemainingColumn(),
                console=self.console,
            )
            self.progress.__enter__()
            from shoal.usertext import plain

            self.task = self.progress.add_task(  # the description is markup: the name is text
                plain(self.sweep.name), total=self.sweep.n_chunks, completed=self.done,
                rate="- runs/s",
            )  # fmt: skip
        return self

    def start(self) -> float:
        self.t0 = time.perf_counter()
        return self.t0

    def advance(self, runs: int) -> None:
        if self.progress is not None:
            rate = runs / max(time.perf_counter() - self.t0, 1e-9)
            self.progress.update(self.task, advance=1, rate=f"{rate:.1f} runs/s")

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)
        return False
