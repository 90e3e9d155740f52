"""Benchmark: the cost of fleets that communicate (formation laws over a network, collision
avoidance) relative to the paper run, measured in one run (``python
benchmarks/bench_network.py``).

Every case is the SC-ESO paper run (3 vessels, 100 pi s, dt 0.01, records every 0.05 s) with
a formation law, a network or avoidance added, and a ring of 6 and 10 vessels on the same
path (cost per vessel-step compared with the paper's); each is timed best of ``--repeat``
after its kernel is compiled (compilation is reported apart) and printed with its ratio to
the plain paper run timed in the same process. ``--json FILE`` writes the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
from bench_conditions import time_run

import shoal
from shoal.guidance.avoidance import Avoidance, Obstacle
from shoal.guidance.formation import Consensus, Follower, LeaderFollower
from shoal.guidance.graph import LEADER, Graph
from shoal.model.network import BernoulliLoss, EventTrigger, Network


def _fleet(base, n: int):
    """The paper's first vessel repeated n times in two columns (5 m apart)."""
    offsets = np.array([[-5.0 * (i // 2), 5.0 * (1 if i % 2 else -1) * 0.5, 0.0]
                        for i in range(n)])  # fmt: skip
    eta0 = offsets + np.array([-5.0, 50.0, 0.0])
    return dataclasses.replace(
        base, nominal=base.nominal[:1] * n, plant=base.plant[:1] * n, eta0=eta0,
        nu0=np.zeros((n, 3)), offsets=offsets, tau_max=base.tau_max[0],
        tau_min=base.tau_min[0], disturbance=base.disturbance[:1] * n,
    )  # fmt: skip


def cases(base) -> dict[str, object]:
    n = base.n_vessels
    net = Network(rate=10.0, delay=0.2, jitter=0.05, loss=BernoulliLoss(0.1))
    six, ten = _fleet(base, 6), _fleet(base, 10)
    return {
        "paper (virtual leader)": base,
        "pinned only (the network kernel, no links)": dataclasses.replace(
            base, formation=Consensus(Graph(n, tuple((LEADER, i, 1.0) for i in range(n))))
        ),
        "leader-follower, ideal links": dataclasses.replace(
            base, formation=LeaderFollower((Follower(1, 0, 5.0, -1.6), Follower(2, 0, 5.0, 1.6)))
        ),
        "consensus complete, ideal links": dataclasses.replace(
            base, formation=Consensus(Graph.named("complete", n))
        ),
        "consensus ring, 10 Hz, 0.2 s + jitter, 10% loss": dataclasses.replace(
            base, formation=Consensus(Graph.named("ring", n)), network=net
        ),
        "  + event trigger (0.1 m)": dataclasses.replace(
            base,
            formation=Consensus(Graph.named("ring", n)),
            network=dataclasses.replace(net, trigger=EventTrigger(position=0.1)),
        ),  # fmt: skip
        "avoidance, 2 obstacles": dataclasses.replace(
            base,
            avoidance=Avoidance(
                1.0, 4.0, 5.0, obstacles=(Obstacle(45, 44, 2), Obstacle(90, 56.5, 2))
            ),
        ),  # fmt: skip
        "6 vessels, virtual leader": six,
        "6 vessels, ring, lossy network": dataclasses.replace(
            six, formation=Consensus(Graph.named("ring", 6)), network=net
        ),
        "10 vessels, virtual leader": ten,
        "10 vessels, ring, lossy network": dataclasses.replace(
            ten, formation=Consensus(Graph.named("ring", 10)), network=net
        ),
    }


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
    for name, run in cases(base).items():
        res, first, best = time_run(run, opts, args.repeat)
        per_vessel = best / run.n_vessels
        if ref is None:
            ref = per_vessel
        ok = not res.diverged.any()
        rows.append({"case": name, "ms": 1e3 * best, "vessels": run.n_vessels,
                     "ratio_per_vessel": per_vessel / ref, "first_s": first,
                     "diverged": not ok})  # fmt: skip
        note = "" if ok else "  [diverged]"
        print(f"{name:50s} {1e3 * best:8.1f} ms  {per_vessel / ref:6.2f}x the paper run's "
              f"cost per vessel-step  (first call {first:5.1f} s){note}", flush=True)  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
