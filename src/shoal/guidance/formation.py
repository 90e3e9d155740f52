"""Formation: the desired pose of each follower behind the virtual leader (Fu et al. 2021,
Eq. 4, 13-14), and the formation laws that say where each vessel's reference comes from
(:class:`VirtualLeader`, :class:`LeaderFollower`, :class:`Consensus`, resolved to one
mechanism, :class:`ReferenceLinks`).

Each follower i keeps an offset eps_i = [x_eps, y_eps, psi_eps] (m, m, rad) in
the leader's frame::

    eta_d      = eta_t + R(psi_t) eps
    eta_d_dot  = eta_t_dot + R(psi_t) S(r_t) eps
    eta_d_ddot = eta_t_ddot + R(psi_t) (S(r_t)^2 + S(r_t_dot)) eps

with S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]] (S(r)^2 = -r^2 diag(1, 1, 0)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shoal.engine.jit import kernel

__all__ = [
    "desired_state",
    "desired_trajectory",
    "ReferenceLinks",
    "VirtualLeader",
    "Follower",
    "LeaderFollower",
    "Consensus",
    "FormationLaw",
]


@kernel
def desired_state(leader, eps, out):
    """Write [eta_d, eta_d_dot, eta_d_ddot] (9 values) from the leader state and eps.

    ``leader`` is :func:`shoal.guidance.path.leader_state`'s output (its cos and sin of
    psi_t included).
    """
    psi = leader[2]
    r = leader[5]
    r_dot = leader[8]
    c = leader[9]
    s = leader[10]
    ex = eps[0]
    ey = eps[1]
    # R eps
    out[0] = leader[0] + c * ex - s * ey
    out[1] = leader[1] + s * ex + c * ey
    out[2] = psi + eps[2]
    # R S(r) eps, S(r) eps = [-r ey, r ex, 0]
    a0 = -r * ey
    a1 = r * ex
    out[3] = leader[3] + c * a0 - s * a1
    out[4] = leader[4] + s * a0 + c * a1
    out[5] = r
    # R (S(r)^2 + S(r_dot)) eps = R [-r^2 ex - r_dot ey, -r^2 ey + r_dot ex, 0]
    b0 = -r * r * ex - r_dot * ey
    b1 = -r * r * ey + r_dot * ex
    out[6] = leader[6] + c * b0 - s * b1
    out[7] = leader[7] + s * b0 + c * b1
    out[8] = r_dot


def desired_trajectory(path, eps, t):
    """eta_d, eta_d_dot, eta_d_ddot (each (len(t), 3)) of a follower with offset ``eps``."""
    from shoal.guidance.path import LEADER_SIZE, leader_state

    table = path.table()
    eps = np.asarray(eps, dtype=float)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.empty((t.size, 9))
    lead = np.empty(LEADER_SIZE)
    for k, tk in enumerate(t):
        leader_state(table, table.shape[0], path.speed, tk, lead)
        desired_state(lead, eps, out[k])
    return out[:, 0:3], out[:, 3:6], out[:, 6:9]


# ---------------------------------------------------------------------------
# Formation laws: where each vessel's reference comes from
# ---------------------------------------------------------------------------
#
# Every law is one mechanism, a reference fused from the vessel's sources (Ren and Beard
# 2008, Ch. 7; the graph-based formation of AFCS): vessel i with pinning weight b_i and
# in-neighbours j (weights a_ij) tracks the weighted mean
#
#     eta_r,i = (b_i eta_d,i(leader) + sum_j a_ij eta_d(m_j, delta_ij)) / (b_i + sum_j a_ij)
#
# (and the same for its first and second derivatives), where eta_d(m, delta) is
# :func:`desired_state` applied to the last message m_j received from j, as if j were a
# leader and delta_ij the offset of i in j's frame. Headings are averaged as angles.


@dataclass(frozen=True)
class ReferenceLinks:
    """A formation law resolved for a fleet: where each vessel's reference comes from.

    Attributes:
        pin: b_i per vessel (0: it does not know the virtual leader).
        senders: per receiver, (sender j, weight a_ij, delta_ij (3,)) triples: delta_ij is
            the receiver's offset in the sender's frame (m, m, rad).
        slots: the ideal formation, eps_i per vessel (n, 3) in the virtual leader's frame:
            what the formation error (eta_e) and the metrics are measured against.
    """

    pin: np.ndarray
    senders: tuple[tuple[tuple[int, float, np.ndarray], ...], ...]
    slots: np.ndarray

    @property
    def n_links(self) -> int:
        return sum(len(s) for s in self.senders)

    def graph(self):
        """The communication graph these links use (:class:`shoal.guidance.graph.Graph`)."""
        from shoal.guidance.graph import LEADER, Graph

        n = len(self.pin)
        edges = [(LEADER, i, float(b)) for i, b in enumerate(self.pin) if b > 0]
        edges += [(j, i, a) for i, s in enumerate(self.senders) for j, a, _ in s]
        return Graph(n, tuple(edges))


def _relative_offset(eps_i, eps_j) -> np.ndarray:
    """delta_ij: i's slot in j's frame, from the two slots in the leader's frame."""
    c, s = math.cos(eps_j[2]), math.sin(eps_j[2])
    dx, dy = eps_i[0] - eps_j[0], eps_i[1] - eps_j[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, eps_i[2] - eps_j[2]])


@dataclass(frozen=True)
class VirtualLeader:
    """Every vessel tracks its slot eta_t + R(psi_t) eps_i behind the virtual leader
    (Fu et al. 2021, Eq. 4): no messages between vessels (the paper's law)."""

    def links(self, offsets) -> ReferenceLinks:
        eps = np.asarray(offsets, dtype=float)
        n = len(eps)
        return ReferenceLinks(np.ones(n), tuple(() for _ in range(n)), eps.copy())

    @property
    def communicates(self) -> bool:
        return False

    def summary(self, numbering: int = 0) -> str:
        """The law in words (for the command line)."""
        return "virtual leader: every vessel in its slot behind it, no messages"


@dataclass(frozen=True)
class Follower:
    """Vessel ``vessel`` keeps distance ``distance`` (m) at bearing ``bearing`` (rad, from
    the leader's heading, positive to port) from vessel ``leader``, on the leader's
    heading: the l-psi law (Desai, Ostrowski, Kumar 1998; AFCS leaderFollower.m)::

        p_r = p_L + l R(psi_L) [cos(beta), sin(beta)],    psi_r = psi_L

    with p_L, psi_L as last received from the leader vessel (0-based indices).
    """

    vessel: int
    leader: int
    distance: float
    bearing: float

    def __post_init__(self) -> None:
        for name in ("vessel", "leader"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
                raise ValueError(f"Follower.{name} must be a vessel index >= 0, got {v!r}")
        if self.vessel == self.leader:
            raise ValueError(f"Follower: vessel {self.vessel} cannot follow itself")
        for name in ("distance", "bearing"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"Follower.{name} must be a finite number, got {v!r}")
        if not self.distance > 0:
            raise ValueError(f"Follower.distance must be positive (m), got {self.distance!r}")

    @property
    def delta(self) -> np.ndarray:
        return np.array(
            [self.distance * math.cos(self.bearing), self.distance * math.sin(self.bearing), 0.0]
        )


@dataclass(frozen=True)
class LeaderFollower:
    """Leader-follower formation: each follower tracks a named leader vessel by distance
    and bearing (:class:`Follower`); a vessel that follows no one tracks its own slot
    behind the virtual leader (eps_i), as in :class:`VirtualLeader`. The leaders must form
    trees rooted at such vessels (no cycles)."""

    followers: tuple[Follower, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "followers", tuple(self.followers))
        seen = set()
        for f in self.followers:
            if not isinstance(f, Follower):
                raise TypeError(f"LeaderFollower.followers must be Follower, got {f!r}")
            if f.vessel in seen:
                raise ValueError(f"LeaderFollower: vessel {f.vessel} has two leaders")
            seen.add(f.vessel)

    @property
    def communicates(self) -> bool:
        return bool(self.followers)

    def summary(self, numbering: int = 0) -> str:
        """The law in words, vessels numbered from ``numbering`` (1 in the scenario file's
        words): "leader-follower, 2 follows 1 at 4 m, -135 deg"."""
        parts = [
            f"{f.vessel + numbering} follows {f.leader + numbering} at {f.distance:.4g} m, "
            f"{math.degrees(f.bearing):.4g} deg"
            for f in self.followers
        ]
        return "leader-follower, " + ("; ".join(parts) if parts else "no followers")

    def links(self, offsets) -> ReferenceLinks:
        eps = np.asarray(offsets, dtype=float)
        n = len(eps)
        of = {}
        for f in self.followers:
            for name in ("vessel", "leader"):
                if getattr(f, name) >= n:
                    raise ValueError(
                        f"LeaderFollower: {name} {getattr(f, name)} is not a vessel of this "
                        f"fleet (0..{n - 1})"
                    )
            of[f.vessel] = f
        pin = np.array([0.0 if i in of else 1.0 for i in range(n)])
        senders = tuple(((of[i].leader, 1.0, of[i].delta),) if i in of else () for i in range(n))
        links = ReferenceLinks(pin, senders, eps.copy())
        links.graph().check_reachable()
        slots = eps.copy()
        done = {i for i in range(n) if i not in of}
        while len(done) < n:  # ideal slots down the trees (reachable: no cycles)
            for i, f in of.items():
                if i not in done and f.leader in done:
                    lj = slots[f.leader]
                    c, s = math.cos(lj[2]), math.sin(lj[2])
                    d = f.delta
                    slots[i] = [lj[0] + c * d[0] - s * d[1], lj[1] + s * d[0] + c * d[1], lj[2]]
                    done.add(i)
        return ReferenceLinks(pin, senders, slots)


SHARES = ("state", "reference")
"""What a consensus message carries (:class:`Consensus`)."""


@dataclass(frozen=True)
class Consensus:
    """Consensus over a directed communication graph rooted at the leader: vessel i fuses
    the references implied by the leader (if pinned) and by each neighbour it hears, with
    the offsets delta_ij taken from the absolute geometry (the slots eps): at consensus
    every vessel is in its slot. See :class:`shoal.guidance.graph.Graph`.

    Attributes:
        graph: the communication graph.
        share: what a message carries: ``"state"`` (the default), the sender's measured
            pose and velocity (with its reference acceleration as feed-forward), so that the
            vessels keep their places relative to where their neighbours are (formation
            keeping; the tracking dynamics are inside the consensus loop, which can make
            it string-unstable); or ``"reference"``, the sender's own fused reference and
            its derivatives, so that the fleet estimates the leader's trajectory over the
            network (a distributed observer of the leader; delays and losses only make the
            estimate late, the vessels do not react to each other's errors).
    """

    graph: object  # shoal.guidance.graph.Graph
    share: str = "state"

    def __post_init__(self) -> None:
        if self.share not in SHARES:
            raise ValueError(
                f"Consensus.share must be one of {', '.join(SHARES)}, got {self.share!r}"
            )

    @property
    def communicates(self) -> bool:
        return bool(self.graph.adjacency().any())

    def summary(self, numbering: int = 0) -> str:
        """The law in words, vessels numbered from ``numbering`` (1 in the scenario file's
        words): "consensus on a ring of 6, vessel 1 pinned, lambda2 0.109" (a named
        topology is recognised from its edges; lambda2: :meth:`Graph.lambda2`)."""
        from shoal.guidance.graph import TOPOLOGIES, Graph

        g = self.graph
        pins = [i for i in range(g.n) if g.pin(i) > 0]
        edges = set(g.edges)
        name = next((t for t in TOPOLOGIES if set(Graph.named(t, g.n, pins).edges) == edges),
                    None)  # fmt: skip
        if name is not None:
            text = f"consensus on a {name}{' graph' * (name == 'complete')} of {g.n}"
        else:
            links = sum(1 for j, _, _ in g.edges if j >= 0)
            weighted = any(w != 1.0 for _, _, w in g.edges)
            text = (f"consensus over {links} link{'s' * (links != 1)}"
                    f"{' (weighted)' if weighted else ''} among {g.n} vessels")  # fmt: skip
        if len(pins) == g.n and g.n > 1:
            text += ", every vessel pinned"
        else:
            names = ", ".join(str(i + numbering) for i in pins)
            text += f", vessel{'s' * (len(pins) != 1)} {names} pinned"
        return text + f", lambda2 {g.lambda2():.3g}"

    def links(self, offsets) -> ReferenceLinks:
        eps = np.asarray(offsets, dtype=float)
        n = len(eps)
        g = self.graph
        if g.n != n:
            raise ValueError(f"Consensus: the graph has {g.n} vessels, the fleet has {n}")
        g.check_reachable()
        senders = tuple(
            tuple((j, a, _relative_offset(eps[i], eps[j])) for j, a in g.senders(i))
            for i in range(n)
        )
        return ReferenceLinks(g.pinning(), senders, eps.copy())


FormationLaw = VirtualLeader | LeaderFollower | Consensus
"""The formation laws a run may use."""
