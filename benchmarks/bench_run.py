"""Benchmark of the whole ``shoal run`` command (run on demand: ``python benchmarks/bench_run.py``).

Measures, in one run, on this machine, each in a fresh process:

1. the import-only baseline ``python -c "import shoal"`` (the interpreter's
   start and shoal's lazy package), median of N;
2. ``shoal run`` of a scenario (default: the paper's) into a new folder under
   a temporary directory, with the compile cache warm (one run first, not
   counted): median, least and most of N wall times, and the median CPU time
   (user + system of the process and its threads; on a shared machine the
   wall time varies with the load, the CPU time much less);
3. the phases ``shoal run`` records in ``provenance.json`` (load and validate,
   simulate, kernel, baseline readings), medians;
4. with ``--importtime``: one more run under ``python -X importtime``, and the
   packages whose imports cost most (self time, summed per top-level package).

Each figure is also given as a ratio to the import-only baseline of the same
run. The runs alternate with the baseline, so that a change of load on the
machine affects both alike. Nothing is written outside the temporary directory
(the compile cache is the usual one, read).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _timed(cmd: list[str], cwd: Path) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, CPU s of the child, the finished process) of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode not in (0, 1):  # 1: a run diverged (still a full run)
        sys.exit(f"failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stdout[-2000:]}{proc.stderr}")
    return wall, cpu, proc


def _import_costs(stderr: str, top: int) -> list[tuple[str, float]]:
    """Self import time (s) summed per top-level package, largest first."""
    costs: dict[str, float] = {}
    for line in stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+\d+ \| (\s*)(\S+)", line)
        if m:
            name = m.group(3).split(".")[0]
            costs[name] = costs.get(name, 0.0) + int(m.group(1)) * 1e-6
    return sorted(costs.items(), key=lambda kv: -kv[1])[:top]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", "--runs", type=int, default=5, help="timed runs (default 5)")
    ap.add_argument("--scenario", default=None, help="scenario name or file (default: paper)")
    ap.add_argument("--importtime", action="store_true", help="also list the costliest imports")
    args, extra = ap.parse_known_args()  # anything else goes to `shoal run`
    py = sys.executable
    scenario = [args.scenario] if args.scenario else []
    with tempfile.TemporaryDirectory(prefix="shoal-bench-run-") as tmp:
        tmp = Path(tmp)
        run = [py, "-m", "shoal", "run", *scenario, *extra, "--output"]
        _timed([*run, str(tmp / "warm")], tmp)  # the compile cache is warm from here on
        base, walls, cpus, phases = [], [], [], []
        for i in range(args.runs):
            base.append(_timed([py, "-c", "import shoal"], tmp)[0])
            wall, cpu, _ = _timed([*run, str(tmp / f"out{i}")], tmp)
            walls.append(wall)
            cpus.append(cpu)
            prov = json.loads((tmp / f"out{i}" / "provenance.json").read_text())
            phases.append(prov.get("timings_s") or {})
        costs = None
        if args.importtime:
            proc = _timed([py, "-X", "importtime", *run[1:], str(tmp / "imports")], tmp)[2]
            costs = _import_costs(proc.stderr, 12)

    b = statistics.median(base)
    med = statistics.median(walls)
    print(f"shoal run{' ' + ' '.join(scenario + extra) if scenario or extra else ''}: "
          f"{args.runs} runs in fresh processes, warm compile cache")  # fmt: skip
    print(f"  import-only baseline (python -c 'import shoal'): median {b:.3f} s")
    print(
        f"  shoal run wall: median {med:.3f} s (least {min(walls):.3f}, most {max(walls):.3f}); "
        f"{med / b:.1f}x the baseline"
    )
    print(f"  shoal run CPU (user + system): median {statistics.median(cpus):.3f} s")
    print("  all wall times: " + ", ".join(f"{w:.3f}" for w in walls))
    keys = list(dict.fromkeys(k for p in phases for k in p))
    notes = {
        "load_and_validate": " (includes importing the engine: numba, the cached kernels)",
        "simulate_wall": " (the scenario's runs)",
        "kernel": " (of those, inside the compiled kernel)",
    }
    for k in keys:
        vals = [p[k] for p in phases if isinstance(p.get(k), int | float)]
        if vals:
            m = statistics.median(vals)
            print(f"  phase {k}: median {m:.3f} s ({m / b:.1f}x the baseline){notes.get(k, '')}")
    rest = med - sum(statistics.median([p.get(k, 0.0) for p in phases]) for k in
                     ("load_and_validate", "simulate_wall", "baseline_readings"))  # fmt: skip
    print(f"  the rest (start, imports, tables, writing): {rest:.3f} s")
    if costs:
        print("  costliest imports (self time per top-level package, under -X importtime):")
        for name, s in costs:
            print(f"    {name:24s} {s:.3f} s")
    print(f"  load average now: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if os.environ.get("PYTHONDONTWRITEBYTECODE"):
        print("  (PYTHONDONTWRITEBYTECODE is set: shoal's modules are compiled at every start)")


if __name__ == "__main__":
    main()
