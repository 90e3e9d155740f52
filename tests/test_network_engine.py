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
