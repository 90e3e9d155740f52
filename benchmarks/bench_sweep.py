"""Benchmark of sweeps (run on demand: ``python benchmarks/bench_sweep.py``).

Measures, in one run, on this machine, the shipped Monte Carlo
``sweeps/paper-monte-carlo.toml`` (the paper's scenario, four schemes, 1000
draws of +/-5% plant error and disturbance phase, 100 pi s each):

1. the whole sweep (4000 simulations) the default way, in this process on all
   cores: seconds and runs per second (target: under 150 s);
2. the same draws on a local Dask cluster of one worker process and of two
   (one engine thread each), timed after the cluster has started and loaded the
   compiled kernels: the speed-up from one worker to two (target: 1.7 or more).
   By default on the first ``--speedup-samples`` draws (250: 1000 simulations
   each); ``--full-speedup`` uses all of them. The two are run alternately
   ``--repeat`` times (1, 2, 1, 2, ...) and the median speed-up is reported,
   so that a passing disturbance of the machine does not decide it.

It checks that every way gives the same numbers (the draws of a sample depend
only on the seed and its index, so the first N draws are the same in every
run), and prints the load average before and after, since the figures mean
little on a machine that is busy with something else.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

import numba  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import shoal  # noqa: E402
from shoal.study.execution import run_sweep  # noqa: E402
from shoal.study.results import load_results  # noqa: E402
from shoal.study.sweep import load_sweep  # noqa: E402

SWEEP = REPO / "sweeps" / "paper-monte-carlo.toml"


def _warm() -> None:
    sc = shoal.paper_scenario()
    shoal.simulate(sc.runs(), replace(sc.options, t_end=0.05, record_interval=0))


def _timed(sweep, folder: Path, **kw):
    t0 = time.perf_counter()
    outcome = run_sweep(sweep, folder, **kw)
    total = time.perf_counter() - t0
    assert outcome.complete and outcome.runs_run == sweep.n_runs
    return outcome, total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=1000, help="draws of the whole sweep")
    ap.add_argument("--speedup-samples", type=int, default=250, help="draws for 1 vs 2 workers")
    ap.add_argument("--full-speedup", action="store_true", help="1 vs 2 workers on all draws")
    ap.add_argument("--repeat", type=int, default=2, help="1 vs 2 worker pairs to run")
    ap.add_argument("--skip-local", action="store_true", help="only the 1 vs 2 workers part")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    n_speed = args.samples if args.full_speedup else min(args.speedup_samples, args.samples)

    load0 = os.getloadavg()
    print(
        f"shoal {shoal.__version__}, numba {numba.__version__}, Python {platform.python_version()}"
        f", {os.cpu_count()} cores, {numba.get_num_threads()} engine threads; load average "
        f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}"
        + ("  (busy machine: figures will be low)" if load0[0] > 0.5 else "")
    )
    _warm()
    tmp = Path(tempfile.mkdtemp(prefix="shoal-bench-sweep-"))
    figures: dict = {"samples": args.samples, "speedup_samples": n_speed}
    try:
        full = load_sweep(SWEEP, samples=args.samples)
        ref = None
        if not args.skip_local:
            out, total = _timed(full, tmp / "local")
            ref = load_results(tmp / "local")
            figures["local"] = {
                "runs": full.n_runs,
                "seconds": out.wall_time,
                "runs_per_second": out.runs_per_second,
                "seconds_incl_setup": total,
            }
            t4000 = out.wall_time * 4000 / full.n_runs
            figures["local"]["seconds_per_4000"] = t4000
            target = "meets" if t4000 < 150 else "misses"
            print(
                f"1. {full.n_runs} simulations (all cores, this process): {out.wall_time:.1f} s, "
                f"{out.runs_per_second:.1f} runs/s, {1e3 * out.wall_time / full.n_runs:.1f} ms "
                f"per run"
                + (f" (4000 at this rate: {t4000:.0f} s)" if full.n_runs != 4000 else "")
                + f"; {target} the target of 150 s for 4000"
            )
        part = load_sweep(SWEEP, samples=n_speed)
        times: dict[int, list[float]] = {1: [], 2: []}
        frames = {}
        for rep in range(args.repeat):
            for n in (1, 2):
                folder = tmp / f"workers-{n}-{rep}"
                out, total = _timed(part, folder, workers=n)
                times[n].append(out.wall_time)
                frames[n] = load_results(folder)
                shutil.rmtree(folder)
                figures.setdefault(f"workers_{n}", []).append(
                    {
                        "runs": part.n_runs,
                        "seconds": out.wall_time,
                        "runs_per_second": out.runs_per_second,
                        "cluster_start_seconds": out.startup_time,
                    }
                )
                print(
                    f"2. {part.n_runs} simulations on {n} local worker{'s' * (n > 1)}: "
                    f"{out.wall_time:.1f} s, {out.runs_per_second:.1f} runs/s "
                    f"(+ {out.startup_time:.1f} s to start the cluster and load the kernels)"
                )
        ratios = [a / b for a, b in zip(times[1], times[2], strict=True)]
        speedup = float(np.median(ratios))
        figures["speedup_2_over_1"] = speedup
        figures["speedup_each_pair"] = ratios
        target = "meets" if speedup >= 1.7 else "misses"
        print(
            f"   speed-up from one worker to two: {speedup:.2f}x, median of "
            + ", ".join(f"{r:.2f}" for r in ratios)
            + f" ({target} the target of 1.7x)"
        )

        pd.testing.assert_frame_equal(frames[1], frames[2], check_exact=True)
        if ref is not None:
            sub = ref[ref["run"] < part.n_runs].reset_index(drop=True)
            pd.testing.assert_frame_equal(sub, frames[1], check_exact=True)
        print("   the numbers are identical in every way of running")
        if ref is not None:
            div = ref.drop_duplicates("run").groupby("scheme", sort=False)["diverged"].sum()
            print("   diverged runs: " + ", ".join(f"{s} {int(v)}" for s, v in div.items()))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load1 = os.getloadavg()
    figures["load_average_before_after"] = [load0[0], load1[0]]
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
