"""The communication graph of a fleet, with the virtual leader as its root.

Nodes are the vessels (0-based indices here; the scenario file numbers them from 1) and
the leader, :data:`LEADER` (-1). A directed edge (j, i) with weight a_ij > 0 means vessel i
receives vessel j's messages; an edge (LEADER, i) with weight b_i means vessel i knows the
virtual leader's state (it is *pinned*). The graph must contain a spanning tree rooted at
the leader: every vessel must be reachable from it along the edges, or its reference would
be set by nothing the mission knows (:meth:`Graph.unreachable` names those that are not).

The Laplacian of the fleet with the leader as node 0 (Ren and Beard 2008, "Distributed
Consensus in Multi-vehicle Cooperative Control", Ch. 2) is::

    L_aug = [[0, 0], [-b, L + B]],   L = D - A,  D = diag(sum_j a_ij),  B = diag(b)

whose eigenvalues are 0 and those of L + B; with a spanning tree from the leader every
eigenvalue of L + B has a positive real part, and the smallest one (the second smallest of
L_aug, :meth:`Graph.lambda2`) sets the slowest rate at which a consensus converges.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["LEADER", "TOPOLOGIES", "Graph"]

LEADER = -1
"""The virtual leader's node in a :class:`Graph`'s edges."""

TOPOLOGIES = ("chain", "ring", "star", "complete")
"""The named topologies of :meth:`Graph.named`."""


@dataclass(frozen=True)
class Graph:
    """A directed communication graph over ``n`` vessels rooted at the leader.

    Attributes:
        n: number of vessels.
        edges: (sender, receiver, weight) triples; sender :data:`LEADER` pins the
            receiver to the virtual leader. One edge per ordered pair; no self loops.
    """

    n: int
    edges: tuple[tuple[int, int, float], ...]

    def __post_init__(self) -> None:
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"Graph.n must be a whole number of vessels >= 1, got {self.n!r}")
        clean = []
        seen = set()
        for k, e in enumerate(self.edges):
            if len(e) == 2:
                e = (e[0], e[1], 1.0)
            if len(e) != 3:
                raise ValueError(
                    f"Graph.edges[{k}] must be (sender, receiver) or (sender, receiver, "
                    f"weight), got {e!r}"
                )
            j, i, w = e
            for name, node, low in (("sender", j, LEADER), ("receiver", i, 0)):
                if isinstance(node, bool) or not isinstance(node, int | np.integer):
                    raise ValueError(
                        f"Graph.edges[{k}] {name} must be a vessel index, got {node!r}"
                    )
                if not low <= int(node) < self.n:
                    raise ValueError(
                        f"Graph.edges[{k}] {name} {node} is not a vessel of this fleet "
                        f"(0..{self.n - 1}" + (", or LEADER = -1)" if low < 0 else ")")
                    )
            if int(j) == int(i):
                raise ValueError(f"Graph.edges[{k}]: vessel {i} cannot receive from itself")
            if (
                isinstance(w, bool)
                or not isinstance(w, int | float)
                or not (math.isfinite(w) and w > 0)
            ):
                raise ValueError(f"Graph.edges[{k}] weight must be a positive number, got {w!r}")
            if (int(j), int(i)) in seen:
                raise ValueError(f"Graph.edges[{k}]: edge {j} -> {i} is given twice")
            seen.add((int(j), int(i)))
            clean.append((int(j), int(i), float(w)))
        object.__setattr__(self, "edges", tuple(clean))

    # -- named topologies ------------------------------------------------------------

    @classmethod
    def named(cls, topology: str, n: int, pinned: Sequence[int] | None = None) -> Graph:
        """A named topology over n vessels, unit weights.

        - ``chain``: leader -> 0 -> 1 -> ... -> n-1 (each receives from the one before);
        - ``ring``: each vessel receives from both neighbours on a cycle (i-1, i+1 mod n);
          the leader pins vessel 0;
        - ``star``: vessel 0 is the hub: it is pinned and every other vessel receives from
          it;
        - ``complete``: every vessel receives from every other, and every vessel is pinned.

        ``pinned`` replaces the topology's pinned vessels (the receivers of the leader).
        """
        if topology not in TOPOLOGIES:
            raise ValueError(
                f"unknown topology {topology!r}; expected one of: {', '.join(TOPOLOGIES)}"
            )
        pairs: list[tuple[int, int]] = []
        pins: list[int] = [0]
        if topology == "chain":
            pairs = [(i - 1, i) for i in range(1, n)]
        elif topology == "ring":
            if n == 2:
                pairs = [(1, 0), (0, 1)]
            elif n > 2:
                pairs = [(j, i) for i in range(n) for j in ((i - 1) % n, (i + 1) % n)]
        elif topology == "star":
            pairs = [(0, i) for i in range(1, n)]
        else:
            pairs = [(j, i) for i in range(n) for j in range(n) if j != i]
            pins = list(range(n))
        if pinned is not None:
            pins = [int(p) for p in pinned]
        edges = [(LEADER, p, 1.0) for p in pins] + [(j, i, 1.0) for j, i in pairs]
        return cls(n, tuple(edges))

    # -- structure -------------------------------------------------------------------

    def senders(self, i: int) -> list[tuple[int, float]]:
        """(sender, weight) of the vessels that vessel i receives from (not the leader)."""
        return [(j, w) for j, r, w in self.edges if r == i and j != LEADER]

    def pin(self, i: int) -> float:
        """b_i: the weight of vessel i's edge from the leader (0: not pinned)."""
        return sum(w for j, r, w in self.edges if r == i and j == LEADER)

    def unreachable(self) -> list[int]:
        """The vessels with no directed path from the leader (sorted)."""
        out: dict[int, list[int]] = {}
        for j, i, _ in self.edges:
            out.setdefault(j, []).append(i)
        seen = {LEADER}
        todo = [LEADER]
        while todo:
            for i in out.get(todo.pop(), []):
                if i not in seen:
                    seen.add(i)
                    todo.append(i)
        return [i for i in range(self.n) if i not in seen]

    def check_reachable(self, numbering: int = 0) -> None:
        """Raise ValueError naming the vessels the leader does not reach (numbered from
        ``numbering``: 1 in the scenario file's words)."""
        bad = self.unreachable()
        if bad:
            names = ", ".join(str(i + numbering) for i in bad)
            raise ValueError(
                f"the communication graph does not reach vessel{'s' * (len(bad) > 1)} "
                f"{names} from the leader: add an edge to "
                f"{'each' if len(bad) > 1 else 'it'} from the leader or from a vessel the "
                "leader reaches"
            )

    def adjacency(self) -> np.ndarray:
        """A, shape (n, n): A[i, j] = a_ij, the weight with which vessel i hears vessel j."""
        a = np.zeros((self.n, self.n))
        for j, i, w in self.edges:
            if j != LEADER:
                a[i, j] = w
        return a

    def pinning(self) -> np.ndarray:
        """b, shape (n,): the weights of the edges from the leader."""
        return np.array([self.pin(i) for i in range(self.n)])

    def laplacian(self) -> np.ndarray:
        """L = D - A of the vessels (n, n)."""
        a = self.adjacency()
        return np.diag(a.sum(axis=1)) - a

    def grounded_laplacian(self) -> np.ndarray:
        """L + B: the Laplacian with the leader's edges (its eigenvalues are L_aug's but 0)."""
        return self.laplacian() + np.diag(self.pinning())

    def lambda2(self) -> float:
        """The smallest real part among the eigenvalues of L + B (the second smallest
        eigenvalue of the Laplacian with the leader as a node); > 0 iff the leader
        reaches every vessel."""
        return float(np.min(np.linalg.eigvals(self.grounded_laplacian()).real))
