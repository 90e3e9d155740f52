"""The scenario file's fleet that communicates: the formation law (``[formation]`` law,
topology or edges, pinned, followers), the links between the vessels (``[network]``) and
collision avoidance (``[avoidance]``), their sections and how they resolve to
:mod:`shoal.guidance.formation`, :class:`shoal.model.network.Network` and
:class:`shoal.guidance.avoidance.Avoidance`, every problem named at its dotted field.

Vessels are numbered from 1 in the file, as everywhere in it ("leader" names the virtual
leader); the objects it resolves to number them from 0. The sections::

    [formation]
    law = "consensus"              # "virtual-leader" (the default, the paper's),
                                   # "leader-follower" or "consensus"
    topology = "ring"              # consensus: chain, ring, star or complete ...
    pinned = [1]                   # ... with these vessels hearing the leader (optional)
    # edges = [["leader", 1], [1, 2], [2, 3, 0.5]]  # ... or the graph itself: sender
                                   # ("leader" or a vessel), receiver, weight (default 1)
    # followers = [{ vessel = 2, leader = 1, distance = "4 m", bearing = "-135 deg" }]
                                   # leader-follower: a follower's offset may be left out
                                   # (it is its slot behind its leader)

    [network]                      # needs a law that sends messages
    rate = "10 Hz"                 # messages per second (omitted: every step); 1 / rate a
                                   # whole multiple of simulation.dt
    delay = "0.2 s"                # constant delay, and up to jitter more (uniform)
    jitter = "0.05 s"
    loss = 0.1                     # Bernoulli p, or { model = "gilbert-elliott",
                                   # p_good_bad, p_bad_good, loss_good = 0, loss_bad = 1 }
    trigger = { position = "0.1 m", heading = "2 deg", velocity = "0.05 m/s" }
    seed = 0                       # the losses' and jitter's draws ("sample" in a sweep)

    [avoidance]
    safety_radius = "1 m"          # r: the distance to keep (centre to centre, or to an
    detection_radius = "3 m"       # obstacle's edge); R > r: nothing repels beyond it
    gain = 5.0                     # k (N m)
    vessels = true                 # whether the vessels repel each other
    collision_distance = "0.5 m"   # omitted: r / 2
    obstacles = [{ x = 60, y = 45, radius = "3 m" }]

Lengths, times, rates and speeds may be written with their units ("200 ms", "2 kn";
:data:`shoal.scenario.quantities.UNITS`), angles with deg or pi; a bare number is in SI
units.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BeforeValidator, Field, PlainValidator

from shoal.guidance.avoidance import Avoidance, Obstacle
from shoal.guidance.formation import SHARES, Consensus, Follower, LeaderFollower
from shoal.guidance.graph import LEADER, TOPOLOGIES, Graph
from shoal.guidance.path import MAX_LENGTH, MAX_TURN
from shoal.model.network import BernoulliLoss, EventTrigger, GilbertElliottLoss, Link, Network
from shoal.scenario.conditions import SEED_FROM_SAMPLE, _default, _make, _whole_steps
from shoal.scenario.quantities import (
    _M,
    MAX_MAGNITUDE,
    NonNegative,
    Pose,
    _bounded,
    _either,
    _in_units,
    _Model,
    _number_in,
    clip_text,
)

if TYPE_CHECKING:
    from shoal.scenario.definition import Scenario
    from shoal.scenario.files import _Problems
    from shoal.scenario.schema import ScenarioFile

__all__ = [
    "LAWS",
    "FormationSpec",
    "NetworkSpec",
    "AvoidanceSpec",
    "resolve_cooperation",
    "followed",
    "follower_offsets",
    "check_runs",
    "cooperation_summary",
]

LAWS = ("virtual-leader", "leader-follower", "consensus")
"""The formation laws a scenario file may name (``[formation] law``)."""
LEADER_WORD = "leader"
"""How the file names the virtual leader in ``formation.edges``."""
_MAX_VESSEL = 10_000
_SLOT_TOLERANCE = (0.01, 0.001)  # m, rad: a follower's written offset agrees with its slot

# ---------------------------------------------------------------------------
# [formation]
# ---------------------------------------------------------------------------

_EDGE_HELP = (
    'expected [sender, receiver] or [sender, receiver, weight]: the sender "leader" or a '
    "vessel number (from 1), the receiver a vessel number, the weight a number > 0"
)


def _is_vessel_number(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= _MAX_VESSEL


def _edge_in(value: Any) -> tuple:
    """One edge of ``formation.edges``: (sender, receiver, weight), sender "leader" or a
    vessel number from 1."""
    if isinstance(value, tuple):
        value = list(value)
    if not isinstance(value, list) or len(value) not in (2, 3):
        raise ValueError(f"{_EDGE_HELP}; got {clip_text(repr(value))}")
    sender, receiver = value[0], value[1]
    if sender != LEADER_WORD and not _is_vessel_number(sender):
        raise ValueError(
            f'the sender must be "leader" or a vessel number from 1 (to {_MAX_VESSEL:,}); got '
            f"{clip_text(repr(sender))}"
        )
    if receiver == LEADER_WORD:
        raise ValueError(
            "the leader receives no messages: the receiver must be a vessel number from 1 "
            '(an edge from the leader is ["leader", vessel])'
        )
    if not _is_vessel_number(receiver):
        raise ValueError(
            f"the receiver must be a vessel number from 1 (to {_MAX_VESSEL:,}); got "
            f"{clip_text(repr(receiver))}"
        )
    weight = 1.0
    if len(value) == 3:
        w = _number_in(value[2])
        if not (isinstance(w, int | float) and math.isfinite(w) and 0 < w <= MAX_MAGNITUDE):
            raise ValueError(
                f"the weight (a_ij, or b_i from the leader) must be a number > 0 (at most "
                f"{MAX_MAGNITUDE:g}); got {clip_text(repr(value[2]))}"
            )
        weight = float(w)
    return (sender, receiver, weight)


# (sender, receiver, weight); Any: serialised as it is (a tuple, a list in JSON)
Edge = Annotated[Any, PlainValidator(_edge_in)]
VesselNumber = Annotated[int, Field(strict=True, ge=1, le=_MAX_VESSEL)]


def _leader_vessel_in(value: Any) -> Any:
    if value == LEADER_WORD:
        raise ValueError(
            "a follower's leader is another vessel (a number from 1); a vessel that follows "
            "the virtual leader is left out of followers: it keeps its offset behind it"
        )
    return value


Length = _in_units("m", ge=0, le=_M)
PositiveLength = _in_units("m", gt=0, le=_M)
Coordinate = _in_units("m", ge=-MAX_LENGTH, le=MAX_LENGTH)
Bearing = _bounded(ge=-MAX_TURN, le=MAX_TURN)


class FollowerSpec(_Model):
    """One follower of a leader-follower formation (:class:`shoal.Follower`): ``vessel``
    keeps ``distance`` (m) at ``bearing`` (rad from the leader's heading, > 0 to port)
    from vessel ``leader`` (vessels numbered from 1)."""

    vessel: VesselNumber = Field(description="the follower's number (from 1)")
    leader: Annotated[VesselNumber, BeforeValidator(_leader_vessel_in)] = Field(
        description="the number of the vessel it follows (from 1)"
    )
    distance: PositiveLength = Field(description="l, the distance to keep (m)")
    bearing: Bearing = Field(description="beta (rad, e.g. '-135 deg'), from the leader's heading")


class FormationSpec(_Model):
    """[formation]: the followers' offsets in the leader's frame (m, m, rad), their least
    spacing (m), and where each vessel's reference comes from: ``law`` ("virtual-leader",
    the paper's; "leader-follower" with ``followers``; "consensus" over a ``topology`` (with
    optional ``pinned``) or explicit ``edges``)."""

    offsets: list[Pose] | None = None
    min_separation: NonNegative = 1.0
    # omitted: the virtual leader's (and left out of the sweep's base data, so that the
    # fingerprints of the sweeps made before laws existed stay as they were)
    law: Literal[LAWS] | None = None  # type: ignore[valid-type]
    topology: Literal[TOPOLOGIES] | None = None  # type: ignore[valid-type]
    edges: Annotated[list[Edge], Field(min_length=1)] | None = None
    pinned: list[VesselNumber] | None = None
    followers: list[FollowerSpec] | None = None
    # consensus: what a message carries (shoal.guidance.formation.Consensus.share)
    share: Literal[SHARES] | None = None  # type: ignore[valid-type]

    @property
    def law_name(self) -> str:
        """The law, the virtual leader's where none is given."""
        return self.law or LAWS[0]


# ---------------------------------------------------------------------------
# [network]
# ---------------------------------------------------------------------------

Probability = _bounded(ge=0, le=1)


class BernoulliSpec(_Model):
    """Each message on each link lost with probability ``p`` (0 <= p < 1)."""

    model: Literal["bernoulli"]
    p: _bounded(ge=0, lt=1) = Field(description="the loss probability, 0 <= p < 1")


class GilbertElliottSpec(_Model):
    """Bursty loss (:class:`shoal.model.network.GilbertElliottLoss`): per message, good ->
    bad with ``p_good_bad``, bad -> good with ``p_bad_good``; lost with ``loss_good`` or
    ``loss_bad`` in each state."""

    model: Literal["gilbert-elliott"]
    p_good_bad: Probability = Field(description="good -> bad per message")
    p_bad_good: Probability = Field(description="bad -> good per message, > 0")
    loss_good: _bounded(ge=0, lt=1) = _default(GilbertElliottLoss, "loss_good")
    loss_bad: Probability = _default(GilbertElliottLoss, "loss_bad")


def _loss_tag(value: Any) -> str | None:
    if isinstance(value, int | float | str) and not isinstance(value, bool):
        return "~p"
    if isinstance(value, BernoulliSpec | GilbertElliottSpec):
        return "~" + value.model
    if isinstance(value, dict):
        model = value.get("model")
        return {"bernoulli": "~bernoulli", "gilbert-elliott": "~gilbert-elliott"}.get(model)
    return None


LossRef = _either(
    ("~p", _bounded(ge=0, lt=1)),
    ("~bernoulli", BernoulliSpec),
    ("~gilbert-elliott", GilbertElliottSpec),
    test=_loss_tag,
    message=(
        "expected a loss probability 0 <= p < 1 (Bernoulli), or a table { model = "
        '"gilbert-elliott", p_good_bad, p_bad_good, loss_good, loss_bad } (or { model = '
        '"bernoulli", p })'
    ),
)


class TriggerSpec(_Model):
    """Event-triggered sending (:class:`shoal.model.network.EventTrigger`): a vessel sends at
    a tick only if it moved from its last message by more than ``position`` (m), ``heading``
    (rad) or ``velocity`` (m/s); at least one."""

    position: Length | None = None
    heading: _bounded(ge=0, le=MAX_TURN) | None = None
    velocity: _in_units("m/s", ge=0, le=_M) | None = None


class LinkSpec(_Model):
    """One link's own settings ([[network.links]], :class:`shoal.model.network.Link`): the
    link from vessel ``sender`` to vessel ``receiver`` (numbers from 1, an edge of the
    formation's graph) and any of its ``delay``, ``jitter`` (s) and ``loss`` (as
    network.loss); what it leaves out is the network's."""

    sender: VesselNumber = Field(description="the sending vessel's number (from 1)")
    receiver: VesselNumber = Field(description="the receiving vessel's number (from 1)")
    delay: _in_units("s", ge=0, le=3600) | None = None
    jitter: _in_units("s", ge=0, le=3600) | None = None
    loss: LossRef | None = None


def _network_seed_in(value: Any) -> Any:
    if value == SEED_FROM_SAMPLE:
        raise ValueError(
            "'sample' takes each Monte-Carlo sample's own losses and delays, in a sweep file's "
            '[set] only ("network.seed" = "sample"); in a scenario file give a whole number '
            ">= 0"
        )
    return value


class NetworkSpec(_Model):
    """[network]: the links (:class:`shoal.model.network.Network`): ``rate`` (Hz; omitted:
    every step), ``delay`` and ``jitter`` (s), ``loss``, ``trigger`` and the ``seed`` of
    their draws."""

    rate: _in_units("Hz", gt=0, le=_M) | None = _default(Network, "rate")
    delay: _in_units("s", ge=0, le=3600) = _default(Network, "delay")
    jitter: _in_units("s", ge=0, le=3600) = _default(Network, "jitter")
    loss: LossRef | None = None
    trigger: TriggerSpec | None = None
    seed: Annotated[int, BeforeValidator(_network_seed_in), Field(strict=True, ge=0, lt=2**63)] = (
        _default(Network, "seed")
    )
    predict: bool = _default(Network, "predict")
    links: list[LinkSpec] | None = None


# ---------------------------------------------------------------------------
# [avoidance]
# ---------------------------------------------------------------------------


class ObstacleSpec(_Model):
    """A static circular obstacle: centre ``x``, ``y`` (m, earth frame), ``radius`` (m)."""

    x: Coordinate = Field(description="the centre's x (m)")
    y: Coordinate = Field(description="the centre's y (m)")
    radius: PositiveLength = Field(description="the radius (m)")


class AvoidanceSpec(_Model):
    """[avoidance]: the repulsive field (:class:`shoal.guidance.avoidance.Avoidance`):
    ``safety_radius`` r and ``detection_radius`` R > r (m), ``gain`` k (N m), whether the
    ``vessels`` repel each other, the ``collision_distance`` (m; omitted: r / 2), the
    ``damping`` c of the closing speed (N s/m) and the ``obstacles``."""

    safety_radius: PositiveLength = Field(description="r, the distance to keep (m)")
    detection_radius: PositiveLength = Field(description="R > r: nothing repels beyond it (m)")
    gain: _bounded(ge=0, le=_M) = Field(description="k, the field's gain (N m)")
    vessels: Annotated[bool, Field(strict=True)] = _default(Avoidance, "vessels")
    collision_distance: PositiveLength | None = _default(Avoidance, "collision_distance")
    damping: _bounded(ge=0, le=_M) = Field(
        default=_default(Avoidance, "damping"),
        description="c, the brake on the closing speed (N s/m)",
    )
    obstacles: list[ObstacleSpec] = []


# ---------------------------------------------------------------------------
# Resolution
# ---------------------------------------------------------------------------


def _names(vessels) -> str:
    return ", ".join(str(v) for v in vessels)


def _consensus(f: FormationSpec, n: int, problems: _Problems) -> Consensus | None:
    if f.topology is not None and f.edges is not None:
        problems.add(
            "formation.edges",
            "give topology or edges, not both: edges are the whole graph (the leader's edges "
            'included, ["leader", vessel]), topology names one',
        )
        return None
    if f.topology is None and f.edges is None:
        problems.add(
            "formation.topology",
            f"law = 'consensus' needs a communication graph: topology = one of "
            f'{", ".join(map(repr, TOPOLOGIES))}, or edges = [["leader", 1], [1, 2], ...]',
        )
        return None
    if f.topology is not None:
        pins = None
        if f.pinned is not None:
            bad = [k for k, p in enumerate(f.pinned) if p > n]
            for k in bad:
                problems.add(
                    f"formation.pinned.{k + 1}",
                    f"vessel {f.pinned[k]} is not in this fleet of {n}; expected a vessel "
                    f"number from 1 to {n}",
                )
            if len(set(f.pinned)) != len(f.pinned):
                twice = sorted({p for p in f.pinned if f.pinned.count(p) > 1})
                problems.add(
                    "formation.pinned",
                    f"vessel{'s' * (len(twice) > 1)} {_names(twice)} named twice; expected "
                    "each once",
                )
                return None
            if bad:
                return None
            pins = [p - 1 for p in f.pinned]
        graph = Graph.named(f.topology, n, pins)
        field = "formation.pinned" if f.pinned is not None else "formation.topology"
    else:
        if f.pinned is not None:
            problems.add(
                "formation.pinned",
                "pinned goes with a named topology; with edges, the leader's edges are "
                '["leader", vessel]',
            )
        seen: dict[tuple, int] = {}
        edges = []
        for k, (sender, receiver, weight) in enumerate(f.edges):
            at = f"formation.edges.{k + 1}"
            outside = [v for v in (sender, receiver) if v != LEADER_WORD and v > n]
            if outside:
                problems.add(
                    at,
                    f"vessel {outside[0]} is not in this fleet of {n}; expected vessel numbers "
                    f'from 1 to {n} (and "leader" as a sender)',
                )
                continue
            if sender == receiver:
                problems.add(at, f"vessel {receiver} cannot receive from itself")
                continue
            if (sender, receiver) in seen:
                problems.add(
                    at,
                    f"the edge {sender} -> {receiver} is also formation.edges."
                    f"{seen[(sender, receiver)] + 1}; expected each edge once",
                )
                continue
            seen[(sender, receiver)] = k
            j = LEADER if sender == LEADER_WORD else sender - 1
            edges.append((j, receiver - 1, weight))
        if len(seen) != len(f.edges):
            return None
        graph = Graph(n, tuple(edges))
        field = "formation.edges"
    try:
        graph.check_reachable(numbering=1)
    except ValueError as exc:
        problems.add(field, str(exc))
        return None
    return Consensus(graph, share=f.share or "state")


def _leader_follower(f: FormationSpec, n: int, problems: _Problems) -> LeaderFollower | None:
    if not f.followers:
        problems.add(
            "formation.followers",
            "law = 'leader-follower' needs followers = [{ vessel = 2, leader = 1, distance = "
            '"4 m", bearing = "-135 deg" }, ...]',
        )
        return None
    ok = True
    first: dict[int, int] = {}
    for k, fs in enumerate(f.followers):
        at = f"formation.followers.{k + 1}"
        for key in ("vessel", "leader"):
            v = getattr(fs, key)
            if v > n:
                problems.add(
                    f"{at}.{key}",
                    f"vessel {v} is not in this fleet of {n}; expected a vessel number from 1 "
                    f"to {n}",
                )
                ok = False
        if fs.vessel == fs.leader:
            problems.add(f"{at}.leader", f"vessel {fs.vessel} cannot follow itself")
            ok = False
        if fs.vessel in first:
            problems.add(
                f"{at}.vessel",
                f"vessel {fs.vessel} already follows vessel "
                f"{f.followers[first[fs.vessel]].leader} (formation.followers."
                f"{first[fs.vessel] + 1}); expected one leader per vessel",
            )
            ok = False
        first.setdefault(fs.vessel, k)
    if not ok:
        return None
    followed = {fs.vessel - 1 for fs in f.followers}
    edges = [(LEADER, i, 1.0) for i in range(n) if i not in followed]
    edges += [(fs.leader - 1, fs.vessel - 1, 1.0) for fs in f.followers]
    try:  # a cycle of leaders is cut off from the virtual leader
        Graph(n, tuple(edges)).check_reachable(numbering=1)
    except ValueError as exc:
        problems.add("formation.followers", f"{exc} (the leaders form a cycle)")
        return None
    return LeaderFollower(
        tuple(Follower(fs.vessel - 1, fs.leader - 1, fs.distance, fs.bearing) for fs in f.followers)
    )


def _formation(spec: ScenarioFile, problems: _Problems):
    f = spec.formation
    n = len(spec.vessels)
    for key in ("topology", "edges", "pinned", "share"):
        if getattr(f, key) is not None and f.law_name != "consensus":
            problems.add(
                f"formation.{key}",
                f"applies to law = 'consensus'; this formation's law is {f.law_name!r}: expected "
                f"formation.law = 'consensus', or no {key}",
            )
    if f.followers is not None and f.law_name != "leader-follower":
        problems.add(
            "formation.followers",
            f"applies to law = 'leader-follower'; this formation's law is {f.law_name!r}: expected "
            "formation.law = 'leader-follower', or no followers",
        )
    if f.law_name == "consensus":
        return _consensus(f, n, problems)
    if f.law_name == "leader-follower":
        return _leader_follower(f, n, problems)
    return None  # the virtual leader: the paper's runs, as they were


def followed(spec: ScenarioFile) -> set[int]:
    """The vessels (0-based) a leader-follower formation lists as followers: their offsets
    may be left out (each is its slot behind its leader, :func:`follower_offsets`)."""
    f = spec.formation
    if f.law_name != "leader-follower" or not f.followers:
        return set()
    return {fs.vessel - 1 for fs in f.followers}


def follower_offsets(spec: ScenarioFile, offsets: list) -> dict[int, tuple[str, tuple | None]]:
    """A leader-follower formation's slots: {vessel index: (its follower's field, its slot
    [x, y, psi] in the virtual leader's frame, or None where its leader's is unknown)}, down
    the trees from the vessels that follow no one (their ``offsets``, 0-based, None where not
    given). Empty for the other laws. Malformed followers (checked by
    :func:`resolve_cooperation`) are left out."""
    f = spec.formation
    if f.law_name != "leader-follower" or not f.followers:
        return {}
    n = len(offsets)
    of: dict[int, tuple[int, FollowerSpec]] = {}
    twice = {fs.vessel for fs in f.followers if sum(g.vessel == fs.vessel for g in f.followers) > 1}
    for k, fs in enumerate(f.followers):
        if fs.vessel <= n and fs.leader <= n and fs.vessel != fs.leader:
            of[fs.vessel - 1] = (k, fs)
    for v in twice:  # which leader it has is unknown (reported), and so is its slot
        of.pop(v - 1, None)
    slots = {i: tuple(offsets[i]) for i in range(n) if i not in of and offsets[i] is not None}
    grew = True
    while grew:
        grew = False
        for i, (_, fs) in of.items():
            lead = slots.get(fs.leader - 1)
            if i in slots or lead is None:
                continue
            c, s = math.cos(lead[2]), math.sin(lead[2])
            dx, dy = fs.distance * math.cos(fs.bearing), fs.distance * math.sin(fs.bearing)
            slots[i] = (lead[0] + c * dx - s * dy, lead[1] + s * dx + c * dy, lead[2])
            grew = True
    return {i: (f"formation.followers.{k + 1}", slots.get(i)) for i, (k, _) in of.items()}


def check_follower_offset(
    given, slot: tuple, at: str, follower_at: str, problems: _Problems
) -> None:
    """A follower's written offset must be its slot behind its leader (else the formation
    error would be measured against a place the law never steers to)."""
    gap = math.hypot(given[0] - slot[0], given[1] - slot[1])
    turn = abs(math.remainder(given[2] - slot[2], 2 * math.pi))
    if gap > _SLOT_TOLERANCE[0] or turn > _SLOT_TOLERANCE[1]:
        problems.add(
            at,
            f"this vessel follows its leader ({follower_at}), whose slot puts it at "
            f"[{slot[0]:.6g}, {slot[1]:.6g}, {slot[2]:.6g}] in the virtual leader's frame; got "
            f"[{given[0]:.6g}, {given[1]:.6g}, {given[2]:.6g}]: expected that offset (within "
            f"{_SLOT_TOLERANCE[0]:g} m, {_SLOT_TOLERANCE[1]:g} rad) or none",
        )


def _network(spec: ScenarioFile, law, t_end: float, problems: _Problems) -> Network | None:
    net = spec.network
    if net is None:
        return None
    if law is None and spec.formation.law_name != "virtual-leader":
        return None  # the law's own problems are reported; the network waits for it
    if law is None or not law.communicates:
        what = ("the virtual leader's: every vessel knows the leader, none sends"
                if law is None else f"{spec.formation.law_name!r} over a graph without links "
                "between vessels")  # fmt: skip
        problems.add(
            "network",
            f"this formation's law sends no messages ({what}); expected formation.law = "
            "'leader-follower' or 'consensus' with links between vessels, or no [network]",
        )
        return None
    dt = spec.simulation.dt
    ok = True
    if net.rate is not None:
        period = 1.0 / net.rate
        if _whole_steps(period, dt) is None:
            k = max(1, round(period / dt)) if math.isfinite(period / dt) else 1
            problems.add(
                "network.rate",
                f"{net.rate:g} Hz is a message every {period:.6g} s, {period / dt:.6g} steps of "
                f"simulation.dt ({dt:g} s); expected a rate whose period is a whole number of "
                f"steps (1 / rate a whole multiple of dt), e.g. {1.0 / (k * dt):.6g} Hz",
            )
            ok = False
        elif period > t_end:
            problems.add(
                "network.rate",
                f"{net.rate:g} Hz is one message every {period:g} s, longer than t_end "
                f"({t_end:g} s); expected at least 1 / t_end",
            )
            ok = False
    if net.delay >= t_end:
        problems.add(
            "network.delay",
            f"{net.delay:g} s: no message would arrive before t_end ({t_end:g} s); expected a "
            "delay below t_end",
        )
        ok = False
    loss = _loss(net.loss, "network.loss", problems)
    ok = ok and (net.loss is None or loss is not None)
    links = []
    graph = law.links([[0.0, 0.0, 0.0]] * len(spec.vessels)).graph()
    edges = {(j, i) for j, i, _ in graph.edges if j != LEADER}
    for k, ls in enumerate(net.links or []):
        at = f"network.links.{k + 1}"
        if (ls.sender - 1, ls.receiver - 1) not in edges:
            heard = ", ".join(f"{j + 1} -> {i + 1}" for j, i in sorted(edges))
            problems.add(
                at,
                f"vessel {ls.receiver} does not hear vessel {ls.sender} in this formation's "
                f"graph; expected one of its links: {heard}",
            )
            ok = False
            continue
        if ls.delay is not None and ls.delay >= t_end:
            problems.add(f"{at}.delay", f"{ls.delay:g} s: expected a delay below t_end "
                                         f"({t_end:g} s)")  # fmt: skip
            ok = False
        link_loss = _loss(ls.loss, f"{at}.loss", problems)
        if ls.loss is not None and link_loss is None:
            ok = False
            continue
        link = _make(Link, at, problems, sender=ls.sender - 1, receiver=ls.receiver - 1,
                     delay=ls.delay, jitter=ls.jitter, loss=link_loss)  # fmt: skip
        ok = ok and link is not None
        links.append(link)
    trigger = None
    if net.trigger is not None:
        trigger = _make(EventTrigger, "network.trigger", problems, **net.trigger.model_dump())
        ok = ok and trigger is not None
    if not ok:
        return None
    return _make(
        Network,
        "network",
        problems,
        rate=net.rate,
        delay=net.delay,
        jitter=net.jitter,
        loss=loss,
        trigger=trigger,
        seed=net.seed,
        predict=net.predict,
        links=tuple(links),
    )


def _loss(ref, at: str, problems: _Problems):
    """A loss model from the file's form of it (None where none is given)."""
    if ref is None:
        return None
    if isinstance(ref, float | int):
        return _make(BernoulliLoss, at, problems, p=ref)
    if isinstance(ref, BernoulliSpec):
        return _make(BernoulliLoss, at, problems, p=ref.p)
    values = ref.model_dump(exclude={"model"})
    return _make(GilbertElliottLoss, at, problems, **values)


def _avoidance(spec: ScenarioFile, problems: _Problems) -> Avoidance | None:
    a = spec.avoidance
    if a is None:
        return None
    if not a.vessels and not a.obstacles:
        problems.add(
            "avoidance.vessels",
            "with vessels = false and no obstacles nothing repels; expected obstacles = "
            "[{ x, y, radius }, ...], or vessels = true, or no [avoidance]",
        )
    obstacles = tuple(Obstacle(o.x, o.y, o.radius) for o in a.obstacles)
    for k, o in enumerate(obstacles):
        for i, v in enumerate(spec.vessels):
            d = math.hypot(v.eta0[0] - o.x, v.eta0[1] - o.y)
            if d <= o.radius:
                problems.add(
                    f"avoidance.obstacles.{k + 1}",
                    f"vessel {i + 1} starts inside this obstacle (eta0 at ({v.eta0[0]:g}, "
                    f"{v.eta0[1]:g}), {d:.3g} m from its centre ({o.x:g}, {o.y:g}), radius "
                    f"{o.radius:g} m); expected every vessel to start outside it",
                )
    return _make(
        Avoidance,
        "avoidance",
        problems,
        safety_radius=a.safety_radius,
        detection_radius=a.detection_radius,
        gain=a.gain,
        obstacles=obstacles,
        vessels=a.vessels,
        collision_distance=a.collision_distance,
        damping=a.damping,
    )


def resolve_cooperation(spec: ScenarioFile, t_end: float, problems: _Problems) -> tuple:
    """(formation law, network, avoidance) of the scenario, each None where the file has
    none (the virtual leader's law resolves to None: the paper's runs, unchanged); every
    problem added to ``problems`` at its dotted field."""
    law = _formation(spec, problems)
    return law, _network(spec, law, t_end, problems), _avoidance(spec, problems)


def check_runs(scenario: Scenario, source: str) -> None:
    """Build the first scheme's :class:`~shoal.engine.options.Run` to let it check what only
    it checks (the formation law against the offsets, the network against the law); its
    refusal becomes a :class:`ScenarioFileError` at the section it concerns."""
    from shoal.scenario.schema import ScenarioFileError

    if scenario.formation is None and scenario.network is None and scenario.avoidance is None:
        return
    try:
        scenario.run_for(scenario.schemes[0])
    except (ValueError, TypeError) as exc:
        text = str(exc)
        field = next((k for k in ("network", "avoidance") if text.startswith(k)), "formation")
        raise ScenarioFileError(source, [(field, text)]) from None


def cooperation_summary(scenario: Scenario) -> list[str]:
    """The formation law, the network and the avoidance in words, a line each where the
    scenario has them, vessels numbered from 1 (for ``shoal run``)."""
    lines = []
    if scenario.formation is not None:
        lines.append(f"formation: {scenario.formation.summary(numbering=1)}")
    if scenario.network is not None:
        lines.append(f"network: {scenario.network.summary()}")
    if scenario.avoidance is not None:
        lines.append(f"avoidance: {scenario.avoidance.summary()}")
    return lines
