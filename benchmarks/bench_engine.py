"""Benchmark of the simulation engine (run on demand: ``python benchmarks/bench_engine.py``).

Measures, in one run, on this machine, and prints each figure with its ratio:

1. the C yardstick (``--c-yardstick PATH`` to its ``bench_limit.sh``, or the environment
   variable ``SHOAL_C_YARDSTICK``): a scalar C implementation of the same SC-ESO loop,
   built and timed in this run (single run, and a batch on 2 threads);
2. one SC-ESO paper run (3 vessels, 100 pi s, dt 0.01) with the compiled engine (best of
   several, after compilation; the lane kernel, :mod:`shoal.engine.lanes`, takes it), against
   C, against the general engine (``lanes=False``) and, unless ``--skip-numpy``, against the
   plain NumPy step-by-step implementation (``benchmarks/numpy_baseline.py``);
3. a batch of perturbed paper runs (plant coefficients +/-5% per vessel, disturbance
   phases uniform) on all cores and on one thread: runs per second, against C and against
   the general engine on a fifth of them (and whether their numbers are bit-identical);
4. a coupled fleet of 10 vessels (the fleet step, every vessel's controller handed the
   fleet's measurements): cost per vessel-step against the uncoupled paper run's;
5. sampled-data control at T_c = 0.05 s against continuous control (same run);
6. a batch of 10,000 runs without records in a fresh process: its peak memory, against a
   batch of 1,000 (``--skip-10k`` to leave it out);
7. the on-disk compile cache: a fresh process that imports shoal and runs the paper
   scenario must load every scheme's kernel from the cache (no compilation).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import shoal  # noqa: E402
from shoal.control.controllers import _backstepping  # noqa: E402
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
import time, json, sys
t0 = time.perf_counter()
import shoal
from shoal.engine import codegen
t1 = time.perf_counter()
sc = shoal.paper_scenario()
res = shoal.run_scenario(sc.with_options(record_interval=0))
t2 = time.perf_counter()
from shoal.engine import lanes
fns = [m.advance_batch for m in codegen._LOADED.values()] + [lanes.advance_lanes]
print(json.dumps({"import_s": t1 - t0, "first_run_s": t2 - t1, "schemes": len(fns),
                  "cache_hits": sum(sum(f.stats.cache_hits.values()) for f in fns),
                  "cache_misses": sum(sum(f.stats.cache_misses.values()) for f in fns)}))
"""

MEMORY_CHILD = r"""
import json, resource, sys

def peak_mib():
    # VmHWM: this process's own peak (ru_maxrss can carry the parent's from before the exec)
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

sys.path.insert(0, sys.argv[2])
from bench_engine import perturbed_runs
from shoal.engine.options import SimulationOptions
from shoal.engine.simulation import simulate
n = int(sys.argv[1])
runs = perturbed_runs(n)
opts = SimulationOptions(record_interval=0, t_end=10.0)
simulate(runs[:2], opts)
before = peak_mib()
res = simulate(runs, opts)
after = peak_mib()
print(json.dumps({"runs": n, "peak_rss_mib": after, "rss_before_mib": before,
                  "diverged": int(res.diverged.sum())}))
"""


@dataclasses.dataclass(frozen=True)
class FleetBackstepping(shoal.Backstepping):
    """The paper's controller on the fleet path (declared coupled; it reads its own row)."""

    coupled = True

    def kernel(self):
        return _fleet_backstepping


@shoal.kernel
def _fleet_backstepping(p, m, t, meas, ref, theta_hat, fleet, i, out):
    _backstepping(p, m, t, fleet[i], ref, theta_hat, out)


def fleet_run(n_vessels: int) -> shoal.Run:
    """The SC-ESO paper run with n_vessels followers in a column, on the fleet path."""
    sc = shoal.paper_scenario()
    base = sc.run_for(sc.schemes[0])
    ctrl = base.controller
    fields = {f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl)}
    offsets = np.array([[-5.0 * k, 5.0 * ((k % 3) - 1), 0.0] for k in range(n_vessels)])
    eta0 = np.array([[-10.0 - 5.0 * k, 46.0 + 5.0 * ((k % 3) - 1), 0.0] for k in range(n_vessels)])
    return replace(
        base, nominal=[base.nominal[0]] * n_vessels, plant=[base.plant[0]] * n_vessels,
        eta0=eta0, nu0=np.zeros((n_vessels, 3)), offsets=offsets,
        tau_max=base.tau_max[0], tau_min=None, disturbance=base.disturbance[0],
        controller=FleetBackstepping(**fields),
    )  # fmt: skip


def c_yardstick(path: str | None, batch: int) -> dict:
    """Run the C yardstick's script; {} when none is given."""
    if not path:
        return {}
    out = subprocess.run(["bash", path, str(batch)], capture_output=True, text=True, check=True)
    m = re.search(r"c_single_ms=([\d.]+) c_batch_runs_per_s=([\d.]+)", out.stdout)
    if not m:
        raise SystemExit(f"the C yardstick printed no figures: {out.stdout!r} {out.stderr!r}")
    return {"c_single_ms": float(m.group(1)), "c_batch_runs_per_s": float(m.group(2))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batch", type=int, default=1000, help="perturbed runs in the batch")
    ap.add_argument(
        "--c-yardstick",
        default=os.environ.get("SHOAL_C_YARDSTICK"),
        help="the C yardstick's bench_limit.sh (default: $SHOAL_C_YARDSTICK)",
    )
    ap.add_argument("--skip-numpy", action="store_true", help="skip the ~40-90 s NumPy baseline")
    ap.add_argument("--skip-10k", action="store_true", help="skip the 10,000-run memory check")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = ap.parse_args()  # fmt: skip
    figures: dict = {"cpu_count": os.cpu_count()}

    sc = shoal.paper_scenario()
    run = sc.run_for(sc.schemes[0])
    opts = SimulationOptions(record_interval=0)
    simulate(run, opts)  # compile or load from cache
    c = c_yardstick(args.c_yardstick, args.batch)
    figures.update(c)
    t_one = time_best(lambda: simulate(run, opts), 9)
    figures["one_run_s"] = t_one
    line = f"one SC-ESO paper run: {1e3 * t_one:.1f} ms"
    if c:
        figures["one_run_vs_c"] = 1e3 * t_one / c["c_single_ms"]
        line += f"; C {c['c_single_ms']:.1f} ms: {figures['one_run_vs_c']:.2f}x C's time"
    print(line)
    simulate(run, opts, lanes=False)
    t_general = time_best(lambda: simulate(run, opts, lanes=False), 9)
    figures.update(one_run_general_s=t_general, lanes_speedup=t_general / t_one)
    line = (f"  the same run on the general engine (lanes=False): {1e3 * t_general:.1f} ms; "
            f"the lane kernel is {t_general / t_one:.2f}x faster")  # fmt: skip
    if c:
        figures["one_run_general_vs_c"] = 1e3 * t_general / c["c_single_ms"]
        line += f"; {figures['one_run_general_vs_c']:.2f}x C's time"
    print(line)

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
    line = (f"batch of {args.batch} perturbed runs: {t_all:.1f} s on all cores = "
            f"{args.batch / t_all:.1f} runs/s; one thread {args.batch / t_1:.1f} runs/s "
            f"(speed-up {t_1 / t_all:.2f}x); diverged {int(res_all.diverged.sum())}; "
            f"identical numbers across thread counts: {same}")  # fmt: skip
    if c:
        figures["batch_vs_c"] = figures["batch_runs_per_s"] / c["c_batch_runs_per_s"]
        line += (f"; C {c['c_batch_runs_per_s']:.1f} runs/s: {figures['batch_vs_c']:.2f}x "
                 "C's runs/s")  # fmt: skip
    print(line)
    simulate(runs[:2], opts, lanes=False)
    t0 = time.perf_counter()
    res_g = simulate(runs[:n1], opts, lanes=False)
    rate_g = n1 / (time.perf_counter() - t0)
    same_g = np.array_equal(res_g.accumulators, res_all.accumulators[:n1], equal_nan=True)
    figures.update(batch_general_runs_per_s=rate_g, batch_lanes_equal_general=bool(same_g))
    line = (f"  the general engine (lanes=False) on {n1} of them: {rate_g:.1f} runs/s; the lane "
            f"kernel {args.batch / t_all / rate_g:.2f}x that; bit-identical: {same_g}")  # fmt: skip
    if c:
        figures["batch_general_vs_c"] = rate_g / c["c_batch_runs_per_s"]
        line += f"; {figures['batch_general_vs_c']:.2f}x C's runs/s"
    print(line)

    n_steps = opts.n_steps
    fleet = fleet_run(10)
    simulate(fleet, opts)
    t_fleet = time_best(lambda: simulate(fleet, opts), 5)
    per_fleet = t_fleet / (10 * n_steps)
    per_paper = t_one / (3 * n_steps)
    per_general = t_general / (3 * n_steps)
    figures.update(fleet10_run_s=t_fleet, fleet10_per_vessel_step_ns=1e9 * per_fleet,
                   paper_per_vessel_step_ns=1e9 * per_paper,
                   fleet_vs_uncoupled=per_fleet / per_paper,
                   fleet_vs_uncoupled_general=per_fleet / per_general)  # fmt: skip
    print(f"coupled fleet of 10 vessels: {1e3 * t_fleet:.1f} ms a run = "
          f"{1e9 * per_fleet:.0f} ns per vessel-step against the uncoupled paper run's "
          f"{1e9 * per_paper:.0f} ns (lanes): {per_fleet / per_paper:.2f}x; against the "
          f"general engine's {1e9 * per_general:.0f} ns: "
          f"{per_fleet / per_general:.2f}x")  # fmt: skip

    sampled = replace(opts, control_period=0.05)
    simulate(run, sampled)
    t_sampled = time_best(lambda: simulate(run, sampled), 9)
    simulate(run, sampled, lanes=False)
    t_sampled_g = time_best(lambda: simulate(run, sampled, lanes=False), 9)
    figures.update(sampled_run_s=t_sampled, sampled_vs_continuous=t_sampled / t_one,
                   sampled_general_run_s=t_sampled_g,
                   sampled_vs_continuous_general=t_sampled_g / t_general)  # fmt: skip
    print(f"sampled-data control at T_c = 0.05 s: {1e3 * t_sampled:.1f} ms a paper run, "
          f"{t_sampled / t_one:.2f}x continuous control's time (lanes); on the general engine "
          f"{1e3 * t_sampled_g:.1f} ms, {t_sampled_g / t_general:.2f}x")  # fmt: skip

    if not args.skip_10k:
        mem = []
        for n in (1000, 10_000):
            out = subprocess.check_output(
                [sys.executable, "-c", MEMORY_CHILD, str(n), str(HERE)], text=True
            )
            mem.append(json.loads(out.strip().splitlines()[-1]))
        figures["memory"] = mem
        print(f"batch without records (t_end 10 s), peak memory: {mem[0]['peak_rss_mib']:.0f} "
              f"MiB for 1,000 runs, {mem[1]['peak_rss_mib']:.0f} MiB for 10,000 runs "
              f"({mem[1]['peak_rss_mib'] / mem[0]['peak_rss_mib']:.2f}x)")  # fmt: skip

    out = [json.loads(subprocess.check_output([sys.executable, "-c", CHILD], text=True))
           for _ in range(2)]  # fmt: skip
    figures["fresh_process"] = out
    parts = [
        f"import {o['import_s']:.1f} s, run {o['first_run_s']:.2f} s, "
        f"{o['schemes']} scheme kernels, cache hits {o['cache_hits']}, misses {o['cache_misses']}"
        for o in out
    ]
    print("fresh process, import + first paper run (4 schemes): " + "; ".join(parts))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
