"""The scenario file's fleet that communicates: [formation] law / topology / edges / pinned /
followers, [network] and [avoidance], how they resolve to the formation laws, Network and
Avoidance of every Run, how bad values are reported (field and fix), how sweeps reach them,
and how `shoal run` and `shoal show` speak of them.

Nothing here simulates a cooperative run (the engine's part is written beside this): the
objects are checked field by field against values written out from the file's text
(degrees and bearings converted by hand), and reachability against a closure computed
here, not by Graph.
"""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from shoal.guidance.avoidance import Avoidance, Obstacle
from shoal.guidance.formation import Consensus, Follower, LeaderFollower
from shoal.guidance.graph import LEADER, Graph
from shoal.model.network import BernoulliLoss, EventTrigger, GilbertElliottLoss, Network
from shoal.scenario.cooperation import cooperation_summary
from shoal.scenario.definition import describe_scenario
from shoal.scenario.files import load_scenario, parse_scenario, read_spec
from shoal.scenario.quantities import parse_quantity
from shoal.scenario.schema import ScenarioFileError
from shoal.scenario.toml import dump_spec, to_toml
from shoal.study.sampling import network_seed, sample_seed, sea_seed
from shoal.study.sweep import load_sweep

DEG = math.pi / 180

BASE = {
    "name": "fleet",
    "schemes": ["SC-ESO", "ESO"],
    "simulation": {"dt": 0.01, "t_end": 20.0},
    "path": {"start": [0.0, 50.0, 0.0], "segments": [{"type": "line", "length": 20.0}]},
    "vessels": [
        {"eta0": [-5.0, 50.0, 0.0], "offset": [0.0, 0.0, 0.0]},
        {"eta0": [-5.0, 44.0, 0.0], "offset": [0.0, -5.0, 0.0]},
        {"eta0": [-5.0, 56.0, 0.0], "offset": [0.0, 5.0, 0.0]},
    ],
}
RING = {"law": "consensus", "topology": "ring"}
NETWORK = {
    "rate": "10 Hz",
    "delay": "0.2 s",
    "jitter": "50 ms",
    "loss": 0.1,
    "trigger": {"position": "0.1 m", "heading": "2 deg", "velocity": "0.05 m/s"},
    "seed": 3,
}
AVOID = {
    "safety_radius": "1 m",
    "detection_radius": "3 m",
    "gain": 5.0,
    "collision_distance": "0.5 m",
    "obstacles": [{"x": 60, "y": 45, "radius": "3 m"}, {"x": 100, "y": 55, "radius": 2}],
}


def _with(**sections) -> dict:
    data = copy.deepcopy(BASE)
    for key, value in sections.items():
        if key == "formation":
            data["formation"] = dict(value)
        else:
            data[key] = value
    return data


def _load(data: dict, overrides=None):
    return parse_scenario(to_toml(data), "fleet.toml", overrides=overrides)


def _problems(data: dict) -> list[tuple[str, str]]:
    with pytest.raises(ScenarioFileError) as info:
        _load(data)
    return info.value.problems


# ---------------------------------------------------------------------------
# Good files resolve to the objects the file says
# ---------------------------------------------------------------------------


def test_a_consensus_ring_with_network_and_avoidance():
    scenario = _load(_with(formation=RING | {"pinned": [1]}, network=NETWORK, avoidance=AVOID))
    law = scenario.formation
    assert isinstance(law, Consensus)
    # the ring of 3, written out: each vessel hears both neighbours; the leader pins vessel 1
    assert set(law.graph.edges) == {
        (LEADER, 0, 1.0), (1, 0, 1.0), (2, 0, 1.0), (0, 1, 1.0), (2, 1, 1.0),
        (0, 2, 1.0), (1, 2, 1.0),
    }  # fmt: skip
    assert scenario.network == Network(
        rate=10.0,
        delay=0.2,
        jitter=0.05,
        loss=BernoulliLoss(0.1),
        trigger=EventTrigger(position=0.1, heading=2 * DEG, velocity=0.05),
        seed=3,
    )
    assert scenario.avoidance == Avoidance(
        safety_radius=1.0,
        detection_radius=3.0,
        gain=5.0,
        obstacles=(Obstacle(60.0, 45.0, 3.0), Obstacle(100.0, 55.0, 2.0)),
        vessels=True,
        collision_distance=0.5,
    )
    runs = scenario.runs()
    assert len(runs) == 2
    for run in runs:
        assert run.formation is law and run.network is scenario.network
        assert run.avoidance is scenario.avoidance and run.cooperative
        # the slots stay the file's offsets (what eta_e is measured against)
        np.testing.assert_array_equal(
            run.reference_links().slots, [[0, 0, 0], [0, -5, 0], [0, 5, 0]]
        )


def test_explicit_edges_numbered_from_one():
    edges = [["leader", 1], [1, 2], [2, 3, 0.5], ["leader", 3, 2]]
    law = _load(_with(formation={"law": "consensus", "edges": edges})).formation
    assert law.graph == Graph(3, ((LEADER, 0, 1.0), (0, 1, 1.0), (1, 2, 0.5), (LEADER, 2, 2.0)))


@pytest.mark.parametrize(
    "topology, pinned, edges",
    [
        ("chain", None, {(LEADER, 0), (0, 1), (1, 2)}),
        ("star", None, {(LEADER, 0), (0, 1), (0, 2)}),
        ("star", [1, 2], {(LEADER, 0), (LEADER, 1), (0, 1), (0, 2)}),
        ("complete", None, {(LEADER, 0), (LEADER, 1), (LEADER, 2), (0, 1), (0, 2), (1, 0),
                            (1, 2), (2, 0), (2, 1)}),
    ],
)  # fmt: skip
def test_named_topologies(topology, pinned, edges):
    formation = {"law": "consensus", "topology": topology}
    if pinned is not None:
        formation["pinned"] = pinned
    graph = _load(_with(formation=formation)).formation.graph
    assert {(j, i) for j, i, _ in graph.edges} == edges


def test_leader_follower_fills_a_followers_offset_with_its_slot():
    data = _with(
        formation={
            "law": "leader-follower",
            "followers": [
                {"vessel": 2, "leader": 1, "distance": "4 m", "bearing": "-135 deg"},
                {"vessel": 3, "leader": 2, "distance": 400, "bearing": "90 deg"},
            ],
        }
    )
    data["vessels"][0]["offset"] = [1.0, 2.0, "30 deg"]
    del data["vessels"][1]["offset"], data["vessels"][2]["offset"]
    data["vessels"][2]["eta0"] = [-5.0, 400.0, 0.0]
    scenario = _load(data)
    assert scenario.formation == LeaderFollower(
        (Follower(1, 0, 4.0, -135 * DEG), Follower(2, 1, 400.0, 90 * DEG))
    )
    # vessel 2: 4 m at -135 deg from vessel 1's heading (30 deg): at 30 - 135 = -105 deg
    # in the leader's frame; vessel 3: 400 m at 30 + 90 = 120 deg from vessel 2
    c, s = math.cos(-105 * DEG), math.sin(-105 * DEG)
    v2 = (1.0 + 4 * c, 2.0 + 4 * s, 30 * DEG)
    v3 = (v2[0] + 400 * math.cos(120 * DEG), v2[1] + 400 * math.sin(120 * DEG), 30 * DEG)
    offsets = [v.offset for v in scenario.vessels]
    assert offsets[0] == (1.0, 2.0, 30 * DEG)
    assert offsets[1] == pytest.approx(v2, abs=1e-12)
    assert offsets[2] == pytest.approx(v3, abs=1e-9)
    run = scenario.runs()[0]
    np.testing.assert_allclose(run.reference_links().slots, np.array(offsets), atol=1e-9)
    assert cooperation_summary(scenario) == [
        "formation: leader-follower, 2 follows 1 at 4 m, -135 deg; 3 follows 2 at 400 m, 90 deg"
    ]


def test_a_followers_written_offset_must_be_its_slot():
    follower = {"vessel": 2, "leader": 1, "distance": 5, "bearing": "-90 deg"}
    data = _with(formation={"law": "leader-follower", "followers": [follower]})
    # [0, -5, 0] is 5 m at -90 deg from vessel 1 at [0, 0, 0]: it agrees (to rounding)
    assert _load(data).vessels[1].offset == pytest.approx((0.0, -5.0, 0.0), abs=1e-12)
    data["vessels"][1]["offset"] = [0.0, -4.9, 0.0]
    ((field, msg),) = _problems(data)
    assert field == "vessels.2.offset" and "formation.followers.1" in msg
    assert "[3.06162e-16, -5, 0]" in msg or "[0, -5, 0]" in msg


def test_gilbert_elliott_loss_and_units():
    network = {
        "rate": 20,
        "delay": "100 ms",
        "loss": {"model": "gilbert-elliott", "p_good_bad": 0.05, "p_bad_good": 0.5},
        "trigger": {"velocity": "2 kn"},
    }
    net = _load(_with(formation=RING, network=network)).network
    assert net.loss == GilbertElliottLoss(p_good_bad=0.05, p_bad_good=0.5, loss_good=0.0,
                                          loss_bad=1.0)  # fmt: skip
    assert net.delay == pytest.approx(0.1) and net.jitter == 0.0 and net.seed == 0
    assert net.trigger.velocity == pytest.approx(2 * 1852 / 3600, rel=1e-15)
    assert net.trigger.position is net.trigger.heading is None
    bernoulli = {"model": "bernoulli", "p": 0.25}
    assert _load(_with(formation=RING, network={"loss": bernoulli})).network.loss == (
        BernoulliLoss(0.25)
    )


def test_the_virtual_leader_stays_the_papers_runs():
    plain = _load(_with())
    said = _load(_with(formation={"law": "virtual-leader"}))
    for scenario in (plain, said):
        assert scenario.formation is scenario.network is scenario.avoidance is None
        assert not any(run.cooperative for run in scenario.runs())
        assert "cooperation" not in describe_scenario(scenario)
        assert cooperation_summary(scenario) == []
    # avoidance alone (the virtual leader's law) is a cooperative run without messages
    scenario = _load(_with(avoidance=AVOID))
    assert scenario.formation is None and scenario.avoidance.gain == 5.0
    assert all(run.cooperative for run in scenario.runs())


@pytest.mark.parametrize(
    "text, unit, value",
    [
        ("0.2 s", "s", 0.2), ("200 ms", "s", 0.2), ("2 min", "s", 120.0), ("10 Hz", "Hz", 10.0),
        ("4 m", "m", 4.0), ("40 pi m", "m", 40 * math.pi), ("1.5 km", "m", 1500.0),
        ("0.05 m/s", "m/s", 0.05), ("3", "s", 3.0), ("-pi/2", "m", -math.pi / 2),
    ],
)  # fmt: skip
def test_quantities_with_units(text, unit, value):
    assert parse_quantity(text, unit) == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize(
    "text, unit, words",
    [
        ("0.2 m", "s", "(a length)"), ("1 deg", "s", "degrees are for angles"),
        ("4 m/s", "m", "(a speed)"), ("3 parsec", "m", "expected a length in m"),
        ("s", "s", "expected a time in s"),
    ],
)  # fmt: skip
def test_quantities_with_the_wrong_unit(text, unit, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        parse_quantity(text, unit)


# ---------------------------------------------------------------------------
# Bad input: the field and the fix
# ---------------------------------------------------------------------------

_LF = {"law": "leader-follower"}
_F2 = {"vessel": 2, "leader": 1, "distance": 4, "bearing": 0}

BAD = [
    ({"formation": {"law": "swarm"}}, "formation.law",
     "'virtual-leader', 'leader-follower' or 'consensus'"),
    ({"formation": RING | {"topology": "mesh"}}, "formation.topology",
     "'chain', 'ring', 'star' or 'complete'"),
    ({"formation": RING | {"edges": [["leader", 1]]}}, "formation.edges", "not both"),
    ({"formation": {"law": "consensus"}}, "formation.topology", "needs a communication graph"),
    ({"formation": {"law": "consensus", "edges": [["leader", 1], [1, 4]]}},
     "formation.edges.2", "not in this fleet of 3"),
    ({"formation": {"law": "consensus", "edges": [[1, "leader"]]}}, "formation.edges.1",
     "receives no messages"),
    ({"formation": {"law": "consensus", "edges": [["leader", 1], [2, 2]]}},
     "formation.edges.2", "cannot receive from itself"),
    ({"formation": {"law": "consensus", "edges": [[1, 2], [1, 2]]}}, "formation.edges.2",
     "also formation.edges.1"),
    ({"formation": {"law": "consensus", "edges": [["leader", 1, 0]]}}, "formation.edges.1",
     "must be a number > 0"),
    ({"formation": {"law": "consensus", "edges": [[1]]}}, "formation.edges.1",
     "expected [sender, receiver]"),
    ({"formation": {"law": "consensus", "edges": [[0, 1]]}}, "formation.edges.1",
     'the sender must be "leader" or a vessel number from 1'),
    ({"formation": {"law": "consensus", "edges": [["leader", 1], [2, 3], [3, 2]]}},
     "formation.edges", "does not reach vessels 2, 3 from the leader: add an edge"),
    ({"formation": {"law": "consensus", "edges": [["leader", 1], [1, 2], [1, 3]],
                    "pinned": [1]}}, "formation.pinned", "goes with a named topology"),
    ({"formation": RING | {"pinned": []}}, "formation.pinned", "does not reach vessels 1, 2, 3"),
    ({"formation": RING | {"pinned": [1, 4]}}, "formation.pinned.2", "not in this fleet of 3"),
    ({"formation": RING | {"pinned": [1, 1]}}, "formation.pinned", "vessel 1 named twice"),
    ({"formation": RING | {"followers": [_F2]}}, "formation.followers",
     "applies to law = 'leader-follower'"),
    ({"formation": {"topology": "ring"}}, "formation.topology", "applies to law = 'consensus'"),
    ({"formation": _LF}, "formation.followers", "needs followers"),
    ({"formation": _LF | {"followers": [_F2 | {"leader": "leader"}]}},
     "formation.followers.1.leader", "left out of followers"),
    ({"formation": _LF | {"followers": [_F2 | {"vessel": 5}]}}, "formation.followers.1.vessel",
     "not in this fleet of 3"),
    ({"formation": _LF | {"followers": [_F2 | {"leader": 2}]}}, "formation.followers.1.leader",
     "cannot follow itself"),
    ({"formation": _LF | {"followers": [_F2, _F2 | {"leader": 3}]}},
     "formation.followers.2.vessel", "already follows vessel 1"),
    ({"formation": _LF | {"followers": [_F2 | {"leader": 3}, _F2 | {"vessel": 3, "leader": 2}]}},
     "formation.followers", "does not reach vessels 2, 3 from the leader"),
    ({"formation": _LF | {"followers": [_F2 | {"distance": "-1 m"}]}},
     "formation.followers.1.distance", "expected a number > 0"),
    ({"formation": _LF | {"followers": [_F2 | {"distance": "4 s"}]}},
     "formation.followers.1.distance", "expected a length in m"),
    ({"formation": _LF | {"followers": [_F2 | {"heading": 1}]}}, "formation.followers.1.heading",
     "unknown key"),
    ({"network": {"delay": 0.1}}, "network", "sends no messages"),
    ({"formation": {"law": "consensus", "edges": [["leader", 1], ["leader", 2], ["leader", 3]]},
      "network": {}}, "network", "without links between vessels"),
    ({"formation": RING, "network": {"rate": 30}}, "network.rate", "3.33333 steps"),
    ({"formation": RING, "network": {"rate": "0.01 Hz"}}, "network.rate", "longer than t_end"),
    ({"formation": RING, "network": {"delay": -0.1}}, "network.delay", ">= 0"),
    ({"formation": RING, "network": {"jitter": "-1 ms"}}, "network.jitter", ">= 0"),
    ({"formation": RING, "network": {"delay": "0.2 m"}}, "network.delay", "(a length)"),
    ({"formation": RING, "network": {"delay": 25}}, "network.delay", "before t_end"),
    ({"formation": RING, "network": {"delay": 20}}, "network.delay", "before t_end"),
    ({"formation": RING, "network": {"loss": 1.0}}, "network.loss", "expected a number < 1"),
    ({"formation": RING, "network": {"loss": {"model": "gilbert-elliott", "p_good_bad": 0.1,
                                              "p_bad_good": 0}}},
     "network.loss.p_bad_good", "never recovers"),
    ({"formation": RING, "network": {"loss": {"model": "bursty"}}}, "network.loss",
     "gilbert-elliott"),
    ({"formation": RING, "network": {"trigger": {}}}, "network.trigger",
     "at least one threshold"),
    ({"formation": RING, "network": {"seed": "sample"}}, "network.seed", "sweep"),
    ({"formation": RING, "network": {"rates": 10}}, "network.rates", "did you mean 'rate'"),
    ({"avoidance": AVOID | {"detection_radius": 1}}, "avoidance.detection_radius",
     "must exceed safety_radius"),
    ({"avoidance": {"safety_radius": 1, "detection_radius": 3}}, "avoidance.gain",
     "required field is missing"),
    ({"avoidance": AVOID | {"collision_distance": 2}}, "avoidance.collision_distance",
     "(0, safety_radius = 1]"),
    ({"avoidance": AVOID | {"obstacles": [{"x": 1, "y": 1, "radius": 0}]}},
     "avoidance.obstacles.1.radius", "expected a number > 0"),
    ({"avoidance": AVOID | {"obstacles": [{"x": -4, "y": 45, "radius": 2}]}},
     "avoidance.obstacles.1", "vessel 2 starts inside this obstacle"),
    ({"avoidance": AVOID | {"vessels": False, "obstacles": []}}, "avoidance.vessels",
     "nothing repels"),
    ({"formation": {"law": "consensus", "topology": "chain"},
      "network": NETWORK | {"links": [{"sender": 1, "receiver": 3, "delay": "1 s"}]}},
     "network.links.1", "vessel 3 does not hear vessel 1"),
    ({"formation": RING, "network": NETWORK | {"links": [{"sender": 1, "receiver": 2,
                                                          "loss": 1.5}]}},
     "network.links.1.loss", "expected a number < 1"),
    ({"formation": RING, "network": NETWORK | {"links": [{"sender": 1, "receiver": 2,
                                                          "delay": "30 s"}]}},
     "network.links.1.delay", "below t_end"),
    ({"formation": RING | {"share": "everything"}}, "formation.share", "'state' or 'reference'"),
    ({"formation": {"law": "leader-follower", "share": "reference", "followers": [
        {"vessel": 2, "leader": 1, "distance": "5 m", "bearing": "-90 deg"},
        {"vessel": 3, "leader": 1, "distance": "5 m", "bearing": "90 deg"}]}},
     "formation.share", "applies to law = 'consensus'"),
]  # fmt: skip


def test_a_links_own_settings_resolve_and_the_others_keep_the_networks():
    ge = {"model": "gilbert-elliott", "p_good_bad": 0.1, "p_bad_good": 0.5}
    links = [{"sender": 2, "receiver": 1, "delay": "1 s", "loss": ge},
             {"sender": 3, "receiver": 2, "jitter": "0.1 s"}]  # fmt: skip
    sc = _load(_with(formation=RING, network=NETWORK | {"links": links}))
    net = sc.network
    assert net.links[0].sender == 1 and net.links[0].receiver == 0
    assert net.link(1, 0) == (1.0, 0.05, GilbertElliottLoss(0.1, 0.5))
    assert net.link(2, 1) == (0.2, 0.1, BernoulliLoss(0.1))
    assert net.link(0, 1) == (0.2, 0.05, BernoulliLoss(0.1))
    assert math.isclose(net.longest_delay, 1.05)


@pytest.mark.parametrize("sections, field, words", BAD, ids=[b[1] for b in BAD])
def test_each_bad_input_names_its_field_and_the_fix(sections, field, words):
    problems = _problems(_with(**sections))
    assert [f for f, _ in problems] == [field], problems
    assert words in problems[0][1], problems


def test_every_problem_at_once():
    data = _with(
        formation=RING,
        network={"rate": 30, "delay": 25, "trigger": {}},
        avoidance=AVOID | {"detection_radius": 0.5},
    )
    fields = sorted(f for f, _ in _problems(data))
    assert fields == [
        "avoidance.detection_radius", "network.delay", "network.rate", "network.trigger",
    ]  # fmt: skip
    # the network waits for the law it serves (here the pinned vessel is not in the fleet)
    data["formation"] = RING | {"pinned": [7]}
    fields = sorted(f for f, _ in _problems(data))
    assert fields == ["avoidance.detection_radius", "formation.pinned.1"]
    # and the schema's problems come all at once too, before any of these
    data["network"] = {"rate": -1, "delay": "1 m", "jitter": "x"}
    data["avoidance"] = {"gain": -1}
    assert sorted(f for f, _ in _problems(data)) == [
        "avoidance.detection_radius", "avoidance.gain", "avoidance.safety_radius",
        "network.delay", "network.jitter", "network.rate",
    ]  # fmt: skip


def _closure_unreachable(n: int, edges: list[tuple[int, int]]) -> list[int]:
    """Vessels (0-based) with no path from the leader: a boolean transitive closure over
    the nodes leader = n, vessels 0..n-1 (Warshall), independent of Graph's search."""
    reach = np.eye(n + 1, dtype=bool)
    for j, i in edges:
        reach[n if j == LEADER else j, i] = True
    for k in range(n + 1):
        reach |= reach[:, [k]] & reach[[k], :]
    return [i for i in range(n) if not reach[n, i]]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_the_unreachable_vessels_are_named_exactly(data):
    n = data.draw(st.integers(2, 6), label="n")
    pairs = [(j, i) for j in [LEADER, *range(n)] for i in range(n) if j != i]
    chosen = data.draw(st.lists(st.sampled_from(pairs), min_size=1, max_size=12, unique=True))
    weights = data.draw(st.lists(st.sampled_from([1, 0.5, 2.0]), min_size=len(chosen),
                                 max_size=len(chosen)))  # fmt: skip
    file_edges = [
        ["leader" if j == LEADER else j + 1, i + 1, w]
        for (j, i), w in zip(chosen, weights, strict=True)
    ]
    scenario = copy.deepcopy(BASE)
    scenario["vessels"] = [
        {"eta0": [-5.0, 10.0 * k, 0.0], "offset": [0.0, 5.0 * k, 0.0]} for k in range(n)
    ]
    scenario["formation"] = {"law": "consensus", "edges": file_edges}
    expected = _closure_unreachable(n, chosen)
    assert expected == Graph(n, tuple((j, i, float(w)) for (j, i), w in
                                      zip(chosen, weights, strict=True))).unreachable()  # fmt: skip
    if not expected:
        graph = _load(scenario).formation.graph
        assert set(graph.edges) == {(j, i, float(w)) for (j, i), w in
                                    zip(chosen, weights, strict=True)}  # fmt: skip
        return
    ((field, msg),) = _problems(scenario)
    assert field == "formation.edges"
    named = re.search(r"does not reach vessels? ([\d, ]+) from the leader", msg)
    assert named is not None, msg
    assert [int(x) for x in named[1].split(", ")] == [i + 1 for i in expected]


# ---------------------------------------------------------------------------
# Descriptions (provenance), summaries (shoal run), shoal show
# ---------------------------------------------------------------------------


def _digest(scenario) -> str:
    from shoal.report.results import _jsonable

    return json.dumps(_jsonable(describe_scenario(scenario)), sort_keys=True, allow_nan=False)


def test_the_description_holds_the_law_network_and_avoidance():
    scenario = _load(_with(formation=RING, network=NETWORK, avoidance=AVOID))
    described = describe_scenario(scenario)["cooperation"]
    assert described["formation"]["law"] == "consensus"
    assert [-1, 0, 1.0] in described["formation"]["graph"]["edges"]
    assert described["network"]["loss"] == {"model": "bernoulli", "p": 0.1, "mean_loss": 0.1}
    assert described["network"]["delay"] == 0.2
    assert described["avoidance"]["collision"] == 0.5
    assert len(described["avoidance"]["obstacles"]) == 2


@pytest.mark.parametrize(
    "path, value",
    [
        ("network.delay", 0.3),
        ("network.loss", 0.2),
        ("network.seed", 4),
        ("formation.topology", "complete"),
        ("avoidance.gain", 6.0),
        ("avoidance.obstacles.1.radius", 2.5),
    ],
)
def test_two_fleets_that_differ_describe_differently(path, value):
    data = _with(formation=RING, network=NETWORK, avoidance=AVOID)
    base = _load(data)
    other = _load(data, overrides={path: value})
    assert _digest(other) != _digest(base)


def test_summary_lines():
    data = copy.deepcopy(BASE)
    data["vessels"] = [
        {"eta0": [-5.0, 10.0 * k, 0.0], "offset": [0.0, 5.0 * k, 0.0]} for k in range(6)
    ]
    data.update(formation=RING, network=NETWORK | {"trigger": {"position": 0.1}}, avoidance=AVOID)
    lines = cooperation_summary(_load(data))
    # lambda2 of L + B of a ring of 6 pinned at vessel 1, written out here
    ring = 2 * np.eye(6) - np.roll(np.eye(6), 1, axis=1) - np.roll(np.eye(6), -1, axis=1)
    ring[0, 0] += 1
    lam = min(np.linalg.eigvalsh(ring))
    assert lines == [
        f"formation: consensus on a ring of 6, vessel 1 pinned, lambda2 {lam:.3g}",
        "network: 10 Hz, delay 0.2 s + up to 0.05 s, loss 10% (Bernoulli), event-triggered "
        "(position 0.1)",
        "avoidance: safety 1 m, detection 3 m, gain 5 N m, 2 obstacles",
    ]
    assert f"{lam:.3g}" == "0.109"


def test_shoal_run_says_the_law_network_and_avoidance(tmp_path, monkeypatch):
    from shoal.cli import main

    def stop(*args, **kwargs):
        raise RuntimeError("not simulated here")

    monkeypatch.setattr(main, "_simulate", stop)
    path = tmp_path / "fleet.toml"
    path.write_text(to_toml(_with(formation=RING | {"pinned": [2]}, network=NETWORK,
                                  avoidance=AVOID)))  # fmt: skip
    res = CliRunner().invoke(main.app, ["run", str(path), "--output", str(tmp_path / "out")])
    assert "formation: consensus on a ring of 3, vessel 2 pinned" in res.output
    assert "network: 10 Hz, delay 0.2 s + up to 0.05 s, loss 10% (Bernoulli)" in res.output
    assert "avoidance: safety 1 m, detection 3 m, gain 5 N m, 2 obstacles" in res.output
    assert "not simulated here" in res.output


def test_shoal_show_writes_the_sections_with_defaults(tmp_path):
    from shoal.cli.main import app

    data = _with(formation=RING, network={"rate": "10 Hz"},
                 avoidance=AVOID | {"obstacles": [AVOID["obstacles"][0]]})  # fmt: skip
    path = tmp_path / "fleet.toml"
    path.write_text(to_toml(data))
    res = CliRunner().invoke(app, ["show", str(path)])
    assert res.exit_code == 0, res.output
    text = res.output
    for line in ('law = "consensus"', 'topology = "ring"', "[network]", "rate = 10.0",
                 "delay = 0.0", "jitter = 0.0", "seed = 0", "[avoidance]", "vessels = true",
                 "[[avoidance.obstacles]]", "radius = 3.0"):  # fmt: skip
        assert line in text, line
    again = parse_scenario(dump_spec(read_spec(path)))
    original = _load(data)
    assert (again.formation, again.network, again.avoidance) == (
        original.formation, original.network, original.avoidance,
    )  # fmt: skip


def test_shoal_show_writes_edges_and_followers_back():
    edges = {"law": "consensus", "edges": [["leader", 1], [1, 2, 0.5], [2, 3]]}
    followers = {"law": "leader-follower", "followers": [_F2 | {"bearing": "-135 deg"}]}
    for formation in (edges, followers):
        data = _with(formation=formation)
        if formation is followers:
            del data["vessels"][1]["offset"]
        spec = read_spec("fleet.toml", text=to_toml(data))
        again = parse_scenario(dump_spec(spec))
        assert again.formation == _load(data).formation


# ---------------------------------------------------------------------------
# Sweeps by dotted path
# ---------------------------------------------------------------------------


def _sweep(tmp_path: Path, body: str, scenario: dict | None = None):
    data = scenario or _with(formation=RING, network=NETWORK, avoidance=AVOID)
    (tmp_path / "fleet.toml").write_text(to_toml(data))
    (tmp_path / "sweep.toml").write_text('name = "s"\nscenario = "fleet.toml"\n' + body)
    return load_sweep(tmp_path / "sweep.toml")


def test_a_sweep_over_the_delay_builds_runs_with_that_delay(tmp_path):
    sweep = _sweep(
        tmp_path, '[[parameters]]\npath = "network.delay"\nvalues = [0.0, 0.1, "300 ms"]\n'
    )
    delays = []
    for case in range(sweep.n_cases):
        scenario = sweep.scenario(case)
        runs = [scenario.run_for(s) for s in scenario.schemes]
        assert len({id(r.network) for r in runs}) == 1
        delays.append(runs[0].network.delay)
        assert runs[0].network.loss == BernoulliLoss(0.1)  # the rest as the file says
    assert delays == pytest.approx([0.0, 0.1, 0.3])


@pytest.mark.parametrize(
    "path, operation, values, get, expected",
    [
        ("network.loss", "set", "[0.0, 0.25]", "network.loss.p", [0.0, 0.25]),
        ("network.jitter", "set", "[0.01, 0.02]", "network.jitter", [0.01, 0.02]),
        ("avoidance.gain", "scale", "[2, 3]", "avoidance.gain", [10.0, 15.0]),
        ("avoidance.safety_radius", "set", "[0.5, 1.5]", "avoidance.safety_radius", [0.5, 1.5]),
        ("formation.topology", "set", '["chain", "star"]', "formation.graph",
         [Graph.named("chain", 3), Graph.named("star", 3)]),
    ],
)  # fmt: skip
def test_sweepable_by_dotted_path(tmp_path, path, operation, values, get, expected):
    sweep = _sweep(
        tmp_path,
        f'[[parameters]]\npath = "{path}"\noperation = "{operation}"\nvalues = {values}\n',
    )
    got = []
    for case in range(sweep.n_cases):
        value = sweep.scenario(case)
        for part in get.split("."):
            value = getattr(value, part)
        got.append(value)
    assert got == expected


def test_a_network_per_sample(tmp_path):
    body = (
        'samples = 3\nseed = 5\n[set]\n"network.seed" = "sample"\n"environment.seed" = "sample"\n'
        '"environment.current.speed" = 0.1\n'
    )
    sweep = _sweep(tmp_path, body)
    nets = [sweep.scenario(c).network.seed for c in range(3)]
    seas = [sweep.scenario(c).conditions.seed for c in range(3)]
    assert nets == [network_seed(sample_seed(5, s)) for s in range(3)]
    assert seas == [sea_seed(sample_seed(5, s)) for s in range(3)]
    assert len(set(nets)) == 3 and not set(nets) & set(seas)
    assert not set(nets) & {sample_seed(5, s) for s in range(3)}


def test_a_network_per_sample_needs_samples(tmp_path):
    from shoal.study.spec import SweepFileError

    with pytest.raises(SweepFileError) as info:
        _sweep(tmp_path, '[set]\n"network.seed" = "sample"\n')
    ((field, msg),) = info.value.problems
    assert field == "samples" and "losses and delays" in msg


def test_the_papers_data_and_show_keep_their_form():
    """No law given: the sweep's base data (its fingerprint) is as before laws existed, and
    `shoal show` writes the default law out."""
    spec = read_spec("fleet.toml", text=to_toml(_with()))
    data = spec.model_dump(mode="json", exclude_none=True)
    assert data["formation"] == {"min_separation": 1.0}
    assert "network" not in data and "avoidance" not in data
    assert '[formation]\nmin_separation = 1.0\nlaw = "virtual-leader"\n' in dump_spec(spec)


def test_the_readme_example_loads():
    import tomllib

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    section = readme.split("### Formation laws, network and collision avoidance", 1)[1]
    block = section.split("```toml\n", 1)[1].split("```", 1)[0]
    example = tomllib.loads(block)
    scenario = _load(_with(**example))
    assert scenario.formation.graph == Graph.named("ring", 3, [0])
    assert (scenario.network.rate, scenario.network.delay, scenario.network.jitter) == (
        10.0, 0.2, 0.05,
    )  # fmt: skip
    assert scenario.network.trigger == EventTrigger(position=0.1, heading=2 * DEG)
    assert [o.radius for o in scenario.avoidance.obstacles] == [3.0, 2.0]


def test_a_followers_slot_keeps_the_least_spacing():
    close = {"vessel": 3, "leader": 1, "distance": "50 cm", "bearing": 0}
    data = _with(formation={"law": "leader-follower", "followers": [close]})
    del data["vessels"][2]["offset"]
    ((field, msg),) = _problems(data)
    assert field == "formation.followers.1"
    assert "vessel 3 on the same spot as vessel 1 (0.5 m apart)" in msg


def test_what_only_the_run_checks_is_reported_at_its_section():
    import dataclasses

    from shoal.scenario.cooperation import check_runs

    scenario = _load(_with())
    with pytest.raises(ScenarioFileError) as info:
        check_runs(dataclasses.replace(scenario, network=Network()), "fleet.toml")
    ((field, msg),) = info.value.problems
    assert field == "network" and "sends no messages" in msg
    lf = LeaderFollower((Follower(1, 0, 4.0, 0.0), Follower(0, 1, 4.0, 0.0)))
    with pytest.raises(ScenarioFileError) as info:
        check_runs(dataclasses.replace(scenario, formation=lf), "fleet.toml")
    assert info.value.fields == ["formation"]


def test_the_shipped_fleets_that_communicate_load_as_their_headers_say():
    """The shipped files resolve to the laws, networks and avoidance their headers describe
    (the obstacle file's clearances are simulated in test_network_verification.py)."""
    root = Path(__file__).resolve().parent.parent
    column = load_scenario(root / "scenarios" / "paper-column.toml")
    assert isinstance(column.formation, LeaderFollower)
    assert [(f.vessel, f.leader, f.distance) for f in column.formation.followers] == [
        (1, 0, 5.0), (2, 1, 5.0)]  # fmt: skip
    ring = load_scenario(root / "scenarios" / "ring6-consensus.toml")
    assert ring.formation.graph == Graph.named("ring", 6)
    assert (ring.network.rate, ring.network.delay, ring.network.loss) == (
        10.0, 0.2, BernoulliLoss(0.1))  # fmt: skip
    obstacles = load_scenario(root / "scenarios" / "paper-obstacles.toml")
    assert obstacles.avoidance.safety_radius == 1.0 and len(obstacles.avoidance.obstacles) == 2
    sweep = load_sweep(root / "sweeps" / "ring6-delay-loss.toml", check_cases=False)
    assert len(sweep.grid_values) == 6 * 4 and sweep.scheme_names == ("SC-ESO", "ESO", "HGO",
                                                                       "none")  # fmt: skip
    assert {"messages_sent", "messages_lost", "lost"} <= set(sweep.metrics)
