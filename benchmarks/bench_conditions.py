"""Benchmark: the cost of each condition (current, wind, waves, sensors, actuators) relative
to the paper run, measured in one run (``python benchmarks/bench_conditions.py``).

Every case is the SC-ESO paper run (3 vessels, 100 pi s, dt 0.01, records every 0.05 s) with
one element of :class:`shoal.model.conditions.Conditions` added; each is timed best of
``--repeat`` after its kernel is compiled (compilation is reported apart), and printed with
its ratio to the plain paper run timed in the same process. ``--json FILE`` writes the
figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import shoal
from shoal.engine.simulation import simulate
from shoal.environment.current import Current
from shoal.environment.waves import Waves
from shoal.environment.wind import Wind
from shoal.model.actuators import Actuators
from shoal.model.conditions import Conditions
from shoal.model.sensors import SensorChannel, Sensors

SENSORS = Sensors(
    position=SensorChannel(noise_std=0.02, bias_walk=0.001, rate=10.0, latency=0.1),
    heading=SensorChannel(noise_std=0.005, rate=10.0),
    velocity=SensorChannel(noise_std=0.01, rate=10.0),
    yaw_rate=SensorChannel(noise_std=0.002),
)
WAVES = Waves(spectrum="jonswap", hs=0.04, tp=1.1, direction=0.5)


def cases() -> dict[str, Conditions | None]:
    return {
        "paper (no conditions)": None,
        "empty conditions (the sea kernel)": Conditions(),
        "current, constant": Conditions(current=Current(0.2, 0.5)),
        "current, Gauss-Markov": Conditions(
            current=Current(0.2, 0.5, speed_std=0.03, direction_std=0.1)
        ),
        "wind, Isherwood + Harris gusts": Conditions(wind=Wind(8.0, 1.0, gust="harris")),
        "wind, Blendermann": Conditions(wind=Wind(8.0, 1.0, coefficients="blendermann")),
        f"waves, {WAVES.n_frequencies} components": Conditions(waves=WAVES),
        f"waves, {WAVES.n_frequencies} x 5 (spreading)": Conditions(
            waves=dataclasses.replace(WAVES, spreading=2.0, n_directions=5)
        ),
        "sensors (GNSS-like, 10 Hz, 0.1 s latency)": Conditions(sensors=SENSORS),
        "actuators (0.1 s lag, rate limit)": Conditions(
            actuators=Actuators(time_constant=0.1, rate_limit=50.0)
        ),
        "all of them": Conditions(
            current=Current(0.2, 0.5, speed_std=0.03, direction_std=0.1),
            wind=Wind(8.0, 1.0, gust="harris"),
            waves=WAVES,
            sensors=SENSORS,
            actuators=Actuators(time_constant=0.1, rate_limit=50.0),
        ),
    }


def time_run(run, opts, repeat: int):
    """(result, seconds of the first call (compiling or loading the kernel), best of
    ``repeat`` later calls)."""
    t0 = time.perf_counter()
    simulate(run, opts)
    first = time.perf_counter() - t0
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = simulate(run, opts)
        best = min(best, time.perf_counter() - t0)
    return res, first, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    sc = shoal.paper_scenario()
    base = sc.runs()[0]
    opts = dataclasses.replace(sc.options, threads=1)
    rows = []
    ref = None
    for name, cond in cases().items():
        run = dataclasses.replace(base, conditions=cond)
        res, first, best = time_run(run, opts, args.repeat)
        ok = not res.diverged.any()
        if ref is None:
            ref = best
        rows.append({"case": name, "ms": 1e3 * best, "ratio": best / ref, "first_s": first,
                     "diverged": not ok})  # fmt: skip
        note = "" if ok else "  [diverged]"
        print(f"{name:44s} {1e3 * best:8.1f} ms  {best / ref:6.2f}x the paper run"
              f"  (first call {first:5.1f} s){note}", flush=True)  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
