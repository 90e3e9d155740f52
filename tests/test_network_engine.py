"""The network kernel's plumbing: what a receiver holds is the sender's measurement sent
``delay`` earlier; messages are conserved over the links; a graph of leader edges only is
the virtual leader bit for bit. (The formation laws' dynamics are verified against analytic
results in test_network_verification.py.)"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import shoal
from shoal.control.controllers import Controller
from shoal.control.observers import NoObserver
from shoal.engine.options import Run, SimulationOptions
from shoal.engine.simulation import simulate
from shoal.guidance.formation import Consensus
from shoal.guidance.graph import LEADER, Graph
from shoal.guidance.path import straight_line
from shoal.model.disturbances import DisturbanceModel
from shoal.model.network import BernoulliLoss, Network
from shoal.model.vessel import VesselParameters

_UNIT = VesselParameters(m11=1.0, m22=1.0, m23=0.0, m32=0.0, m33=1.0,
                         d11=0.0, d22=0.0, d23=0.0, d32=0.0, d33=0.0)  # fmt: skip


@shoal.kernel
def _echo_control(p, m, t, meas, ref, theta_hat, fleet, i, out):
    # tau_x: 1e-3 times the other vessel's x as this vessel holds it; tau_y: 1e-9 before
    # its first message (NaN), else 0
    j = 1 - i
    x = fleet[j, 0]
    heard = not math.isnan(x)
    out[0] = 1e-3 * x if heard else 0.0
    out[1] = 0.0 if heard else 1e-9
    out[2] = 0.0
    out[3] = 0.0
    out[4] = 0.0
    out[5] = 0.0


@dataclasses.dataclass(frozen=True)
class Echo(Controller):
    name: str = "echo"
    coupled = True
    n_parameters = 0

    def parameters(self):
        return np.zeros(0)

    def kernel(self):
        return _echo_control


def _two(network=None, graph=None):
    graph = graph or Graph(2, ((LEADER, 0, 1.0), (LEADER, 1, 1.0), (0, 1, 1.0), (1, 0, 1.0)))
    return Run(
        nominal=[_UNIT, _UNIT], plant=[_UNIT, _UNIT],
        eta0=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        nu0=np.array([[0.01, 0.0, 0.0], [-0.02, 0.0, 0.0]]),
        offsets=np.zeros((2, 3)), path=straight_line(length=1000.0),
        tau_max=np.full(3, 1e9), observer=NoObserver(), controller=Echo(),
        disturbance=DisturbanceModel(), formation=Consensus(graph), network=network,
    )  # fmt: skip


def test_a_receiver_holds_the_senders_measurement_from_delay_ago():
    """With a message every step and a delay of m steps, the force vessel i applies at
    t_n (recorded tau_c) is vessel j's x at t_n - m dt, bit for bit; before the first
    message arrives it has heard nothing (NaN: -999)."""
    dt, m = 0.01, 7
    opts = SimulationOptions(dt=dt, t_end=1.0, record_interval=dt, transient=0.0)
    res = simulate(_two(Network(delay=m * dt)), opts)
    assert not res.diverged.any()
    tau_c = res.channel("tau_c")[0]
    x = res.channel("eta")[0][:, :, 0]
    np.testing.assert_array_equal(tau_c[:m, :, 1], 1e-9)
    np.testing.assert_array_equal(tau_c[m:, :, 1], 0.0)
    np.testing.assert_array_equal(tau_c[m:, 0, 0], 1e-3 * x[:-m, 1])
    np.testing.assert_array_equal(tau_c[m:, 1, 0], 1e-3 * x[:-m, 0])
    msgs = res.channel("messages")[0]
    assert msgs[-1, 0, 0] == len(res.time)  # one broadcast per step
    assert msgs[-1, 0, 1] == len(res.time) - m  # the last m are still on the way
    age = res.channel("clearance")[0][:, 0, 2]
    np.testing.assert_allclose(age[m:], m * dt, rtol=0, atol=1e-12)


def test_a_message_rate_holds_each_message_until_the_next():
    """At 20 Hz with dt 0.01 (a message every 5 steps), no delay: at t_n the receiver holds
    the x sent at the last tick 5 floor(n / 5) dt."""
    dt = 0.01
    opts = SimulationOptions(dt=dt, t_end=0.5, record_interval=dt, transient=0.0)
    res = simulate(_two(Network(rate=20.0)), opts)
    tau_c = res.channel("tau_c")[0][:, 0, 0]
    x = res.channel("eta")[0][:, 1, 0]
    tick = 5 * (np.arange(len(res.time)) // 5)
    np.testing.assert_array_equal(tau_c, 1e-3 * x[tick])


@pytest.mark.parametrize("p", [0.0, 0.3])
def test_every_message_is_received_lost_or_still_on_the_way(p):
    """Over each link a message sent is lost or arrives, once: received + lost = sent per
    link, less those in flight at the end (at most delay / period + 1 per link)."""
    dt, delay = 0.01, 0.05
    opts = SimulationOptions(dt=dt, t_end=2.0, record_interval=0.0, transient=0.0)
    net = Network(rate=50.0, delay=delay, jitter=0.03, loss=BernoulliLoss(p) if p else None,
                  seed=3)  # fmt: skip
    res = simulate(_two(net), opts)
    sent = res.network_total("messages_sent")[0]
    got = res.network_total("messages_received")[0]
    lost = res.network_total("messages_lost")[0]
    in_flight = math.ceil((delay + 0.03) * 50.0) + 1
    for i, j in ((0, 1), (1, 0)):  # vessel i receives what j sends
        assert sent[j] - in_flight <= got[i] + lost[i] <= sent[j]
    if p:
        assert 0 < lost.sum() < sent.sum()
    else:
        assert lost.sum() == 0


def test_leader_edges_only_is_the_virtual_leader_bit_for_bit():
    """Every vessel pinned, no links: the network kernel gives the paper kernel's numbers."""
    run = shoal.paper_scenario().runs()[0]
    opts = SimulationOptions(t_end=20.0)
    pinned = Consensus(Graph(3, tuple((LEADER, i, 1.0) for i in range(3))))
    a = simulate(run, opts)
    b = simulate(dataclasses.replace(run, formation=pinned), opts)
    np.testing.assert_array_equal(b.records[..., : a.records.shape[-1]], a.records)
    np.testing.assert_array_equal(b.accumulators, a.accumulators)
    np.testing.assert_array_equal(b.channel("eta_r"), a.channel("eta_d"))


def test_a_links_own_delay_and_loss_apply_to_that_link_only():
    """Link(0 -> 1) with its own delay (3 steps) and total loss of the other way round
    (Bernoulli 0.999...): vessel 1 holds vessel 0's x from 3 steps ago, bit for bit, while
    the network's delay (7 steps) stays on the link 1 -> 0, which loses nearly every
    message."""
    from shoal.model.network import Link

    dt = 0.01
    opts = SimulationOptions(dt=dt, t_end=1.0, record_interval=dt, transient=0.0)
    net = Network(
        delay=7 * dt, links=(Link(0, 1, delay=3 * dt), Link(1, 0, loss=BernoulliLoss(0.999)))
    )
    res = simulate(_two(net), opts)
    tau_c = res.channel("tau_c")[0]
    x = res.channel("eta")[0][:, :, 0]
    np.testing.assert_array_equal(tau_c[3:, 1, 0], 1e-3 * x[:-3, 0])
    lost = res.network_total("messages_lost")[0]
    got = res.network_total("messages_received")[0]
    assert lost[1] == 0 and got[1] == len(res.time) - 3
    assert lost[0] >= 0.99 * (len(res.time) - 7) and got[0] <= 3
    # a link the graph does not have is refused, naming the links it has
    lonely = Graph(2, ((LEADER, 0, 1.0), (LEADER, 1, 1.0), (0, 1, 1.0)))
    with pytest.raises(ValueError, match="does not hear vessel 1"):
        _two(Network(links=(Link(1, 0, delay=0.1),)), graph=lonely)


# ---------------------------------------------------------------------------
# Any valid fleet that communicates runs finite or reports its divergence
# ---------------------------------------------------------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from shoal.guidance.avoidance import Avoidance, Obstacle  # noqa: E402
from shoal.guidance.formation import Follower, LeaderFollower  # noqa: E402
from shoal.model.network import EventTrigger, GilbertElliottLoss, Link  # noqa: E402


@st.composite
def _any_cooperation(draw):
    n = 3
    f = st.floats
    kind = draw(st.sampled_from(["chain", "ring", "star", "complete", "edges", "lf"]))
    if kind == "lf":
        # vessel 0 pinned, 1 and 2 follow 0 or each other without a cycle
        lead2 = draw(st.sampled_from([0, 1]))
        law = LeaderFollower((Follower(1, 0, draw(f(1, 10)), draw(f(-4, 4))),
                              Follower(2, lead2, draw(f(1, 10)), draw(f(-4, 4)))))  # fmt: skip
        edges = {(0, 1), (lead2, 2)}
    else:
        if kind == "edges":
            pairs = draw(st.sets(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))
                                 .filter(lambda p: p[0] != p[1]), max_size=6))  # fmt: skip
            pins = draw(st.sets(st.integers(0, n - 1), min_size=1))
            graph = Graph(n, tuple((LEADER, p, draw(f(0.1, 3))) for p in sorted(pins))
                          + tuple((j, i, draw(f(0.1, 3))) for j, i in sorted(pairs)))  # fmt: skip
            if graph.unreachable():
                graph = Graph(n, graph.edges + tuple((LEADER, i, 1.0) for i in graph.unreachable()))
        else:
            graph = Graph.named(kind, n)
        law = Consensus(graph, share=draw(st.sampled_from(["state", "reference"])))
        edges = {(j, i) for j, i, _ in graph.edges if j != LEADER}
    loss = draw(st.sampled_from([None, "b", "ge"]))
    loss = (None if loss is None else BernoulliLoss(draw(f(0, 0.9))) if loss == "b"
            else GilbertElliottLoss(draw(f(0, 1)), draw(f(0.01, 1)), draw(f(0, 0.5)),
                                    draw(f(0, 1))))  # fmt: skip
    trigger = draw(
        st.sampled_from(
            [
                None,
                EventTrigger(position=draw(f(0, 2))),
                EventTrigger(heading=draw(f(0, 1)), velocity=draw(f(0, 1))),
            ]
        )
    )
    links = ()
    if edges and draw(st.booleans()):
        j, i = sorted(edges)[0]
        links = (Link(j, i, delay=draw(f(0, 0.5)), loss=BernoulliLoss(draw(f(0, 0.99)))),)
    net = None
    if law.communicates:
        net = Network(rate=draw(st.sampled_from([None, 50.0, 20.0, 10.0, 1.0])),
                      delay=draw(f(0, 0.5)), jitter=draw(f(0, 0.3)), loss=loss, trigger=trigger,
                      seed=draw(st.integers(0, 2**40)), predict=draw(st.booleans()),
                      links=links)  # fmt: skip
    avoid = None
    if draw(st.booleans()):
        r = draw(f(0.2, 3))
        obstacles = tuple(Obstacle(draw(f(-20, 40)), draw(f(30, 70)), draw(f(0.1, 3)))
                          for _ in range(draw(st.integers(0, 3))))  # fmt: skip
        avoid = Avoidance(r, r + draw(f(0.1, 5)), draw(f(0, 50)), obstacles=obstacles,
                          vessels=draw(st.booleans()), damping=draw(f(0, 20)))  # fmt: skip
    return law, net, avoid


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(coop=_any_cooperation())
def test_any_valid_fleet_that_communicates_runs_or_reports_its_divergence(coop):
    """Whatever valid law, graph, network (loss, trigger, per-link settings, prediction) and
    avoidance (obstacles anywhere, even on a vessel's start): the run ends finite, or its
    divergence is reported with time, vessel and state; the counts add up; never an
    exception from inside the engine; the same input gives the same numbers."""
    law, net, avoid = coop
    run = dataclasses.replace(shoal.paper_scenario().runs()[0], formation=law, network=net,
                              avoidance=avoid)  # fmt: skip
    opts = SimulationOptions(t_end=3.0)
    res = simulate(run, opts)
    if res.diverged[0]:
        assert "diverged at t =" in res.failure_message(0)
        return
    assert np.isfinite(res.records[..., :27]).all()
    sent, got, lost = (res.network_total(k)[0] for k in
                       ("messages_sent", "messages_received", "messages_lost"))  # fmt: skip
    assert (sent >= 0).all() and (got >= 0).all() and (lost >= 0).all()
    assert got.sum() + lost.sum() <= sum(
        sent[j] * sum(1 for s in run.reference_links().senders for jj, _, _ in s if jj == j)
        for j in range(3)
    )
    again = simulate(run, opts)
    np.testing.assert_array_equal(again.records, res.records)
