"""Benchmark of the simulation engine (run on demand: ``python benchmarks/bench_engine.py``).

Measures, in one run, on this machine:

1. one SC-ESO paper run (3 vessels, 100 pi s, dt 0.01) with the compiled
   engine (best of several, after compilation) against the plain NumPy
   step-by-step implementation of the same closed loop
   (``benchmarks/numpy_baseline.py``), and checks they agree;
2. a batch of perturbed paper runs (plant coefficients +/-5% per vessel,
   disturbance phases uniform) on one thread and on all cores: runs per second;
3. the on-disk compile cache: a fresh process that imports shoal and runs the
   paper scenario must load the kernel from the cache (no compilation).

Figures are reported as absolute times and as ratios to the NumPy baseline
measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import shoal  # noqa: E402
from shoal.engine.options import SimulationOptions  # noqa: E402
from shoal.engine.simulation import simulate  # noqa: E402
from shoal.model.disturbances import PAPER_DISTURBANCE, DisturbanceModel  # noqa: E402


def perturbed_runs(n: int, seed: int = 0) -> list:
    """n SC-ESO paper runs with +/-5% uniform plant error per coefficient and vessel and
    uniformly random disturbance phases."""
    rng = np.random.default_rng(seed)
    sc = shoal.paper_scenario()
    base = sc.run_for(sc.schemes[0])
    runs = []
    for _ in range(n):
        plant = [
            replace(p, **{k: v * rng.uniform(0.95, 1.05) for k, v in p.coefficients().items()})
            for p in base.nominal
        ]
        dist = [
            DisturbanceModel(
                PAPER_DISTURBANCE.g,
                PAPER_DISTURBANCE.d,
                PAPER_DISTURBANCE.sine_amplitude,
                PAPER_DISTURBANCE.sine_omega,
                PAPER_DISTURBANCE.sine_phase + rng.uniform(0, 2 * math.pi, (3, 2)),
            )  # fmt: skip
            for _ in plant
        ]
        runs.append(replace(base, plant=plant, disturbance=dist))
    return runs


def time_best(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


CHILD = r"""
import time, json
t0 = time.perf_counter()
import shoal
from shoal.engine.kernel import _simulate_batch
t1 = time.perf_counter()
sc = shoal.paper_scenario()
res = shoal.run_scenario(sc.with_options(record_interval=0))
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_run_s": t2 - t1,
                  "cache_hits": sum(_simulate_batch.stats.cache_hits.values()),
                  "cache_misses": sum(_simulate_batch.stats.cache_misses.values())}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batch", type=int, default=1000, help="perturbed runs in the batch")
    ap.add_argument("--skip-numpy", action="store_true", help="skip the ~40-90 s NumPy baseline")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = ap.parse_args()
    figures: dict = {"cpu_count": os.cpu_count()}

    sc = shoal.paper_scenario()
    run = sc.run_for(sc.schemes[0])
    opts = SimulationOptions(record_interval=0)
    simulate(run, opts)  # compile or load from cache
    t_one = time_best(lambda: simulate(run, opts), 7)
    t_one_1 = time_best(lambda: simulate(run, replace(opts, threads=1)), 7)
    figures["numba_one_run_s"] = t_one
    figures["numba_one_run_1thread_s"] = t_one_1
    print(f"compiled engine, one SC-ESO paper run: {1e3 * t_one:.1f} ms "
          f"({1e3 * t_one_1:.1f} ms on one thread)")  # fmt: skip

    if not args.skip_numpy:
        from numpy_baseline import simulate_paper_numpy

        t0 = time.perf_counter()
        ref = simulate_paper_numpy("sc-eso", limits=tuple(sc.vessels[0].tau_max))
        t_np = time.perf_counter() - t0
        res = simulate(run, SimulationOptions(record_interval=0.01))
        diff = float(np.nanmax(np.abs(res.channel("eta")[0] - ref["eta"])))
        figures.update(numpy_one_run_s=t_np, speedup_vs_numpy=t_np / t_one, max_eta_diff=diff)
        print(f"NumPy step-by-step baseline, same run: {t_np:.1f} s -> compiled engine is "
              f"{t_np / t_one:.0f}x faster; max |eta difference| {diff:.2e} m")  # fmt: skip

    runs = perturbed_runs(args.batch)
    simulate(runs[:2], opts)
    t0 = time.perf_counter()
    res_all = simulate(runs, opts)
    t_all = time.perf_counter() - t0
    n1 = max(args.batch // 5, 1)
    t0 = time.perf_counter()
    res_1 = simulate(runs[:n1], replace(opts, threads=1))
    t_1 = (time.perf_counter() - t0) * args.batch / n1
    same = np.array_equal(res_all.accumulators[:n1], res_1.accumulators, equal_nan=True)
    figures.update(
        batch_runs=args.batch, batch_all_cores_s=t_all, batch_runs_per_s=args.batch / t_all,
        batch_one_thread_runs_per_s=args.batch / t_1, parallel_speedup=t_1 / t_all,
        batch_diverged=int(res_all.diverged.sum()), batch_equal_across_threads=bool(same),
    )  # fmt: skip
    print(f"batch of {args.batch} perturbed runs: {t_all:.1f} s on all cores = "
          f"{args.batch / t_all:.1f} runs/s; one thread {args.batch / t_1:.1f} runs/s "
          f"(speed-up {t_1 / t_all:.2f}x); diverged {int(res_all.diverged.sum())}; "
          f"identical numbers across thread counts: {same}")  # fmt: skip

    out = [json.loads(subprocess.check_output([sys.executable, "-c", CHILD], text=True))
           for _ in range(2)]  # fmt: skip
    figures["fresh_process"] = out
    parts = [
        f"import {o['import_s']:.1f} s, run {o['first_run_s']:.2f} s, "
        f"cache hits {o['cache_hits']}, misses {o['cache_misses']}"
        for o in out
    ]
    print("fresh process, import + first paper run (4 schemes): " + "; ".join(parts))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
