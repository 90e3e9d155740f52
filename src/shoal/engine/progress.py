"""Running a batch in chunks, to report progress without touching the compiled engine.

:func:`simulate_chunked` splits the runs into chunks, each a single
:func:`shoal.simulate` call over runs that share a compiled kernel (at most one
run per worker thread, so every chunk still uses all cores), calls
``on_chunk(done, total)`` after each, and merges the results into one
:class:`~shoal.engine.simulation.BatchResult`. Runs are independent in the engine, so
the merged result holds exactly the numbers of one ``simulate`` call.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numba
import numpy as np

from shoal.engine.options import Run, SimulationOptions
from shoal.engine.simulation import BatchResult, simulate

__all__ = ["simulate_chunked", "chunks", "merge_results"]


def _kernel_key(run: Run) -> tuple:
    ok = run.observer.kernels()
    return (id(ok.init), id(ok.estimate), id(ok.derivative), id(run.controller.kernel()),
            run.observer.n_states, run.n_vessels)  # fmt: skip


def chunks(runs: Sequence[Run], size: int) -> list[list[int]]:
    """Indices of ``runs`` in chunks of at most ``size`` runs sharing a kernel."""
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        groups.setdefault(_kernel_key(r), []).append(i)
    out = []
    for idx in groups.values():
        out.extend(idx[k : k + size] for k in range(0, len(idx), size))
    return out


def merge_results(runs: list[Run], options: SimulationOptions, parts) -> BatchResult:
    """One :class:`BatchResult` from ``(indices, BatchResult)`` pairs covering ``runs``."""
    v_max = max(r.n_vessels for r in runs)
    first = parts[0][1]
    n_rec = first.records.shape[1]
    records = np.full((len(runs), n_rec, v_max, first.records.shape[3]), np.nan)
    acc = np.full((len(runs), v_max, first.accumulators.shape[2]), np.nan)
    status = np.zeros(len(runs), dtype=first.status.dtype)
    failure = np.full((len(runs), first.failure.shape[1]), np.nan)
    wall = 0.0
    for idx, res in parts:
        nv = res.records.shape[2]
        records[idx, :, :nv] = res.records
        acc[idx, : res.accumulators.shape[1]] = res.accumulators
        status[idx] = res.status
        failure[idx] = res.failure
        wall += res.wall_time
    return BatchResult(list(runs), options, first.time, records, acc, status, failure, wall)


def simulate_chunked(
    runs: Sequence[Run],
    options: SimulationOptions | None = None,
    on_chunk: Callable[[int, int], None] | None = None,
    chunk_size: int | None = None,
) -> BatchResult:
    """:func:`shoal.simulate` in chunks, calling ``on_chunk(runs_done, runs_total)`` after each.

    ``chunk_size`` defaults to the number of worker threads.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("simulate needs at least one run")
    options = options or SimulationOptions()
    threads = options.threads or numba.get_num_threads()
    size = max(1, chunk_size or threads)
    parts, done = [], 0
    for idx in chunks(runs, size):
        res = simulate([runs[i] for i in idx], options)
        parts.append((idx, res))
        done += len(idx)
        if on_chunk is not None:
            on_chunk(done, len(runs))
    return merge_results(runs, options, parts)
