"""Verification of the fleets that communicate (issue 11), against independent analytic
results (tests/network_analysis.py: NumPy and SciPy only).

First the analytic side itself, checked against other methods (solve_ivp, the method of
steps, Monte Carlo); then the engine on a linear double-integrator fleet, where the
formation error obeys a linear system whose modes the graph's Laplacian gives.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import replace
from pathlib import Path

import network_analysis as na
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shoal import (
    LEADER,
    NO_DISTURBANCE,
    BernoulliLoss,
    CbarReading,
    Consensus,
    EventTrigger,
    Follower,
    GilbertElliottLoss,
    Graph,
    LeaderFollower,
    Network,
    NoObserver,
    Run,
    SimulationOptions,
    VesselParameters,
    circle,
    simulate,
    straight_line,
)
from shoal.engine.options import CHANNELS, METRIC_FIELDS, NETWORK_METRIC_FIELDS

REPO = Path(__file__).resolve().parents[1]

KP, KD = 1.0, 1.2  # 1/s^2, 1/s: the double-integrator fleet's PD gains (convergence tests)
DELAY_KP, DELAY_KD = 1.0, 0.2  # resonant (damping 0.1), so the delay margin is finite

GRAPHS = {
    "chain3": Graph.named("chain", 3),
    "ring6": Graph.named("ring", 6, pinned=[1]),
    "star4": Graph.named("star", 4),
    "random5": na.random_rooted_graph(5, seed=11),
}

# ---------------------------------------------------------------------------
# the analytic side, against other methods
# ---------------------------------------------------------------------------


def test_random_graph_is_rooted_and_not_a_tree():
    g = GRAPHS["random5"]
    assert g.unreachable() == []
    assert len(g.edges) > g.n + 1  # beyond the spanning tree and one extra pin
    assert g.lambda2() > 0


@pytest.mark.parametrize("name", sorted(GRAPHS))
def test_modal_solution_matches_solve_ivp(name):
    """expm of the 2n x 2n system against an adaptive integration of the per-vessel ODE
    written from the fused reference directly (not from I - W)."""
    g = GRAPHS[name]
    rng = np.random.default_rng(3)
    xi0, v0 = rng.normal(size=g.n), rng.normal(size=g.n)
    a, b = g.adjacency(), g.pinning()

    def rhs(_t, z):
        xi, v = z[: g.n], z[g.n :]
        # e_i = xi_i - sum_j a_ij xi_j / (b_i + d_i): the reference fused from the leader's
        # slot (error 0) and the neighbours' implied slots (their errors)
        e = xi - (a @ xi) / (a.sum(1) + b)
        ed = v - (a @ v) / (a.sum(1) + b)
        return np.concatenate([v, -KP * e - KD * ed])

    t = np.linspace(0, 15, 31)
    ref = solve_ivp(rhs, (0, 15), np.concatenate([xi0, v0]), t_eval=t, rtol=1e-11, atol=1e-12)
    got = na.modal_solution(g, KP, KD, xi0, v0, t)
    assert np.abs(got - ref.y[: g.n].T).max() < 1e-8


def test_slowest_rate_is_the_normalised_lambda2_where_degrees_are_equal():
    """Complete graph of 3, all pinned: b_i + d_i = 3 for every vessel, so the eigenvalues
    of I - W are those of L + B over 3: mu_min = lambda2 / 3 = 1/3 (L + B = 4 I - 1 1^T,
    eigenvalues 1 and 4, 4)."""
    g = Graph.named("complete", 3)
    assert g.lambda2() == pytest.approx(1.0)
    mus = np.sort(np.linalg.eigvals(na.normalised_laplacian(g)).real)
    assert mus == pytest.approx([1 / 3, 4 / 3, 4 / 3])
    # s^2 + Kd mu s + Kp mu at mu = 1/3, Kd^2 mu^2 < 4 Kp mu: Re s = -Kd mu / 2
    assert na.slowest_rate(g, KP, KD) == pytest.approx(-KD / 6)


def test_sampled_solution_converges_to_the_continuous_one_at_first_order():
    g = GRAPHS["ring6"]
    rng = np.random.default_rng(5)
    xi0, v0 = rng.normal(size=6), np.zeros(6)
    errs = []
    for dt in (0.02, 0.01, 0.005):
        n = round(10 / dt)
        s = na.sampled_solution(g, KP, KD, xi0, v0, dt, n)
        c = na.modal_solution(g, KP, KD, xi0, v0, [10.0])[0]
        errs.append(np.abs(s[-1] - c).max())
    # the hold delays the neighbours by dt / 2 on average: error proportional to dt
    assert 1.8 < errs[0] / errs[1] < 2.2 and 1.8 < errs[1] / errs[2] < 2.2
    assert 1e-4 < errs[1] < 1e-1


def test_sampled_solution_without_neighbours_is_the_pd_solution():
    """A graph with leader edges only: every vessel tracks its slot, xi'' + Kd xi' + Kp xi
    = 0, whose closed form (damping Kd / 2 < sqrt(Kp)) is independent of expm."""
    g = Graph(2, ((-1, 0, 1.0), (-1, 1, 1.0)))
    s = na.sampled_solution(g, KP, KD, [1.0, -2.0], [0.0, 0.0], 0.01, 500)
    sigma, w = -KD / 2, math.sqrt(KP - KD**2 / 4)
    t = 5.0
    x = math.exp(sigma * t) * (math.cos(w * t) - sigma / w * math.sin(w * t))
    assert s[-1] == pytest.approx([x, -2 * x], abs=1e-12)


def test_held_slowest_rate_tends_to_the_continuous_one():
    """The held one-step map's slowest rate: its shift from max Re(s) halves with dt, and
    it is the decay rate that sampled_solution shows (ring6: slow mode lightly damped)."""
    g = GRAPHS["ring6"]
    cont = na.slowest_rate(g, KP, KD)
    shifts = [na.held_slowest_rate(g, KP, KD, dt) - cont for dt in (0.02, 0.01, 0.005)]
    assert shifts[0] < 0  # the hold damps: the slow mode decays faster
    for coarse, fine in zip(shifts, shifts[1:], strict=False):
        assert 1.8 < coarse / fine < 2.2
    xi0, v0 = _initial(6)
    xi = na.sampled_solution(g, KP, KD, xi0[:, 1], v0[:, 1], 0.01, 10000)
    t = np.arange(10001) * 0.01
    fit = na.envelope_rate(t, np.linalg.norm(xi, axis=1), 30.0, 100.0)
    assert fit == pytest.approx(na.held_slowest_rate(g, KP, KD, 0.01), rel=2e-3)


def test_delay_margin_puts_a_root_on_the_imaginary_axis():
    lams = [0.5, -0.5]
    tau, w = na.delay_margin(DELAY_KP, DELAY_KD, lams)
    assert 0.3 < tau < 2.0 and w > 0
    for lam_w in (0.5, -0.5):
        for wc in na.crossing_frequencies(DELAY_KP, DELAY_KD, abs(lam_w)):
            s = 1j * wc
            g = (DELAY_KD * s + DELAY_KP) / (s * s + DELAY_KD * s + DELAY_KP)
            assert abs(abs(lam_w * g) - 1) < 1e-12
    s = 1j * w
    residual = [
        abs(s * s + DELAY_KD * s + DELAY_KP - lam * np.exp(-s * tau) * (DELAY_KD * s + DELAY_KP))
        for lam in lams
    ]
    assert min(residual) < 1e-12


@pytest.mark.parametrize(("factor", "sign"), [(0.9, -1), (1.1, 1)])
def test_delay_margin_against_the_method_of_steps(factor, sign):
    """The DDE integrated by the method of steps, both modes of W (lambda = +-1/2): below
    tau* every mode decays, above it one grows."""
    tau, _ = na.delay_margin(DELAY_KP, DELAY_KD, [0.5, -0.5])
    rates = []
    for lam in (0.5, -0.5):
        t, x = na.dde_solution(DELAY_KP, DELAY_KD, lam, factor * tau, 1.0, 200.0)
        rates.append(na.envelope_rate(t, x, 100.0, 200.0))
    assert sign * max(rates) > 0.005  # clearly decaying / growing, not at the margin


def test_sampled_delay_model_agrees_with_the_margin():
    """The engine's delay semantics (held messages, the delay rounded up to a step) in
    :func:`sampled_solution` put the margin within a few dt of the continuous tau*."""
    tau, _ = na.delay_margin(DELAY_KP, DELAY_KD, [0.5, -0.5])
    g = Graph(2, ((-1, 0, 1.0), (-1, 1, 1.0), (1, 0, 1.0), (0, 1, 1.0)))
    dt = 0.005
    for factor, sign in ((0.97, -1), (1.03, 1)):
        d = math.ceil(factor * tau / dt)
        xi = na.sampled_solution(g, DELAY_KP, DELAY_KD, [1.0, 0.0], [0, 0], dt, 40000, d)
        t = np.arange(40001) * dt
        assert sign * na.envelope_rate(t, xi[:, 0] - xi[:, 1], 100, 200) > 0


def test_envelope_rate_of_a_damped_cosine():
    t = np.linspace(0, 60, 6001)
    assert na.envelope_rate(t, np.exp(-0.1 * t) * np.cos(2 * t + 0.3), 10, 60) == pytest.approx(
        -0.1, abs=2e-3
    )


@pytest.mark.parametrize(
    "loss",
    [GilbertElliottLoss(0.05, 0.2), GilbertElliottLoss(0.1, 0.3, 0.02, 0.7)],
    ids=["burst", "soft"],
)
def test_markov_loss_std_against_monte_carlo(loss):
    rng = np.random.default_rng(7)
    links, n = 4000, 200
    bad = rng.random(links) < loss.bad_fraction  # stationary start
    lost = np.zeros(links)
    for _ in range(n):
        lost += rng.random(links) < np.where(bad, loss.loss_bad, loss.loss_good)
        u = rng.random(links)
        bad = np.where(bad, u >= loss.p_bad_good, u < loss.p_good_bad)
    frac = lost / n
    assert frac.mean() == pytest.approx(loss.mean_loss, abs=5 * frac.std() / math.sqrt(links))
    # the sample std of 4000 links is within ~5% of the true one
    assert frac.std() == pytest.approx(na.markov_loss_std(loss, n), rel=0.08)
    # and far from the independent (binomial) one: bursts widen the band
    m = loss.mean_loss
    assert na.markov_loss_std(loss, n) > 1.5 * math.sqrt(m * (1 - m) / n)


def test_markov_loss_std_of_independent_losses_is_binomial():
    loss = GilbertElliottLoss(0.3, 0.7, 0.1, 0.1)  # rho = 0 and equal losses: Bernoulli
    assert na.markov_loss_std(loss, 500) == pytest.approx(math.sqrt(0.1 * 0.9 / 500))
    assert BernoulliLoss(0.1).mean_loss == pytest.approx(loss.mean_loss)


def test_sampled_solution_with_a_moving_leader_against_absolute_coordinates():
    """The ramp term (a held message is a pose of the past while the slot moves on) and
    the station held before the first message against a brute-force integration of the
    positions themselves: leader p_t = v t, each vessel's reference fused from its slot
    and the held (p_j + eps_i - eps_j) (before any: its slot if pinned, else its initial
    position at rest), RK4 with 20 substeps per hold step."""
    g = GRAPHS["random5"]
    n, dt, v, steps = g.n, 0.05, 0.7, 200
    rng = np.random.default_rng(9)
    eps, xi0, v0 = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    a, b = g.adjacency(), g.pinning()
    total = a.sum(1) + b

    for delay in (0, 3):
        p, pd = eps + xi0, v + v0  # absolute positions and velocities at t = 0
        hist = [(p.copy(), pd.copy())]
        out = [p - eps]
        for k in range(steps):
            m = k - delay
            held = hist[m] if m >= 0 else None

            def acc(t, p, pd, held=held):
                if held is None:  # no message yet: the slot, or the station held
                    pinned = b > 0
                    ref = np.where(pinned, v * t + eps, eps + xi0)
                    ref_d = np.where(pinned, v, 0.0)
                else:
                    implied = held[0][None, :] + eps[:, None] - eps[None, :]  # [i, j]
                    ref = (b * (v * t + eps) + (a * implied).sum(1)) / total
                    ref_d = (b * v + a @ held[1]) / total
                return -KP * (p - ref) - KD * (pd - ref_d)

            h = dt / 20
            for s in range(20):
                t = k * dt + s * h
                k1 = pd, acc(t, p, pd)
                k2 = pd + h / 2 * k1[1], acc(t + h / 2, p + h / 2 * k1[0], pd + h / 2 * k1[1])
                k3 = pd + h / 2 * k2[1], acc(t + h / 2, p + h / 2 * k2[0], pd + h / 2 * k2[1])
                k4 = pd + h * k3[1], acc(t + h, p + h * k3[0], pd + h * k3[1])
                p = p + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                pd = pd + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            hist.append((p.copy(), pd.copy()))
            out.append(p - v * (k + 1) * dt - eps)
        model = na.sampled_solution(g, KP, KD, xi0, v0, dt, steps, delay, lead_speed=v)
        assert np.abs(np.array(out) - model).max() < 1e-8
        # and the ramp matters: without it the model is off by far more
        plain = na.sampled_solution(g, KP, KD, xi0, v0, dt, steps, delay)
        assert np.abs(np.array(out) - plain).max() > 1e-3


# ---------------------------------------------------------------------------
# the double-integrator fleet through the engine
# ---------------------------------------------------------------------------

DOUBLE_INTEGRATOR = VesselParameters(
    m11=20.0, m22=20.0, m33=5.0, m23=0.0, m32=0.0,
    d11=0.0, d22=0.0, d33=0.0, d23=0.0, d32=0.0,
    source="a double integrator: m11 = m22 (no Munk moment), no damping",
)  # fmt: skip
LEAD_SPEED = 0.5  # m/s, along x


def _pd_controller():
    """examples/pd_controller.py's PDController, imported by file path."""
    name = "shoal_examples_pd_controller"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, REPO / "examples" / "pd_controller.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name].PDController


def di_run(xi0, xi_dot0, formation=None, network=None, kp=KP, kd=KD, speed=LEAD_SPEED):
    """A fleet of double integrators behind a leader on the x axis at ``speed`` (m/s),
    starting at xi0 (n, 2) m off its slots with xi' = xi_dot0 (n, 2) m/s, heading 0 (it
    stays 0: r = 0, so R = I and Cbar = 0), actuators that never saturate. Slots eps_i =
    (-4 i, 3 (-1)^i, 0) m."""
    xi0, xi_dot0 = np.asarray(xi0, float), np.asarray(xi_dot0, float)
    n = len(xi0)
    eps = np.array([[-4.0 * i, 3.0 * (-1) ** i, 0.0] for i in range(n)])
    eta0 = eps + np.column_stack([xi0, np.zeros(n)])  # the leader starts at the origin
    nu0 = np.column_stack([speed + xi_dot0[:, 0], xi_dot0[:, 1], np.zeros(n)])
    pd = _pd_controller()(kp=kp, kd=kd)
    return Run(
        nominal=[DOUBLE_INTEGRATOR] * n,
        plant=[DOUBLE_INTEGRATOR] * n,
        eta0=eta0,
        nu0=nu0,
        offsets=eps,
        path=straight_line(length=1000.0, speed=speed),
        tau_max=np.full(3, 1e9),
        observer=NoObserver(),
        controller=pd,
        disturbance=NO_DISTURBANCE,
        label="double integrators",
        formation=formation,
        network=network,
    )


def test_the_fleet_is_a_double_integrator_under_pd():
    """With the virtual leader (no messages) each vessel's slot error obeys xi'' + Kd xi'
    + Kp xi = 0 on both axes: the held model with no neighbours (no hold to speak of),
    to RK4's error."""
    rng = np.random.default_rng(1)
    xi0, v0 = rng.uniform(-2, 2, (3, 2)), rng.uniform(-0.3, 0.3, (3, 2))
    dt, t_end = 0.01, 10.0
    res = simulate(di_run(xi0, v0), SimulationOptions(dt=dt, t_end=t_end, record_interval=dt))
    assert not res.diverged[0]
    xi = res.channel("eta_e")[0]
    alone = Graph(3, tuple((-1, i, 1.0) for i in range(3)))
    for axis in (0, 1):
        want = na.sampled_solution(alone, KP, KD, xi0[:, axis], v0[:, axis], dt, 1000)
        err = np.abs(xi[:, :, axis] - want).max()
        print(f"axis {axis}: engine - closed form {err:.2e} m")
        assert err < 1e-8
    assert np.all(xi[:, :, 2] == 0)  # the heading never moves


def _totals(res, run=0):
    """BatchResult.network of one run as {field: per-vessel array}."""
    return {f: res.network[run, :, k] for k, f in enumerate(NETWORK_METRIC_FIELDS)}


def _initial(n, seed=2):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2, 2, (n, 2)), rng.uniform(-0.3, 0.3, (n, 2))


CONSENSUS_T_END = {"chain3": 20.0, "star4": 20.0, "ring6": 100.0, "random5": 60.0}


@pytest.mark.parametrize("name", sorted(GRAPHS))
def test_consensus_follows_the_modal_solution(name):
    """1. Consensus with messages at every step: the engine's slot errors (eta_e) equal
    the held-message model (exact for the zero-order hold of one step) to RK4's error on
    both axes (x with the leader's ramp), and the continuous modal solution expm(F t) z0
    within the hold's O(dt) effect."""
    g = GRAPHS[name]
    xi0, v0 = _initial(g.n)
    dt, every, t_end = 0.01, 5, CONSENSUS_T_END[name]
    opts = SimulationOptions(dt=dt, t_end=t_end, record_interval=every * dt)
    res = simulate(di_run(xi0, v0, Consensus(g)), opts)
    assert not res.diverged[0]
    xi = res.channel("eta_e")[0]
    n_steps = opts.n_steps
    for axis, speed in ((0, LEAD_SPEED), (1, 0.0)):
        held = na.sampled_solution(g, KP, KD, xi0[:, axis], v0[:, axis], dt, n_steps,
                                   lead_speed=speed)[::every]  # fmt: skip
        err = np.abs(xi[:, :, axis] - held).max()
        print(f"{name} axis {axis}: engine - held model {err:.2e} m")
        assert err < 1e-6
    cont = na.modal_solution(g, KP, KD, xi0[:, 1], v0[:, 1], res.time)
    err = np.abs(xi[:, :, 1] - cont).max()
    print(f"{name} y: engine - continuous modal solution {err:.2e} m")
    # the hold delays the neighbours' terms by dt / 2 on average: measured 2e-3 to 2.3e-2
    # m at dt = 0.01 s from initial errors of 2 m (ring6 largest, its slow mode lightly
    # damped); first order in dt (test_sampled_solution_converges_...)
    assert err < 0.03
    assert np.all(xi[:, :, 2] == 0)


@pytest.mark.parametrize(("rate", "delay"), [(4.0, 0.0), (10.0, 0.13)])
def test_message_rate_holds_each_message_through_the_dynamics(rate, delay):
    """1'. Messages at a rate (4 Hz: every 25 steps of 0.01 s; 10 Hz with a 0.13 s delay):
    the engine's slot errors equal the held model with each message held until the next
    one arrives, on both axes (x with the leader's ramp, which now grows over a tick)."""
    g = GRAPHS["random5"]
    xi0, v0 = _initial(g.n)
    dt, t_end = 0.01, 30.0
    opts = SimulationOptions(dt=dt, t_end=t_end, record_interval=dt)
    res = simulate(di_run(xi0, v0, Consensus(g), Network(rate=rate, delay=delay)), opts)
    xi = res.channel("eta_e")[0]
    every, d = round(1 / (rate * dt)), math.ceil(delay / dt - 1e-9)
    for axis, speed in ((0, LEAD_SPEED), (1, 0.0)):
        model = na.sampled_solution(g, KP, KD, xi0[:, axis], v0[:, axis], dt, opts.n_steps,
                                    delay_steps=d, lead_speed=speed, every=every)  # fmt: skip
        err = np.abs(xi[:, :, axis] - model).max()
        print(f"{rate} Hz, delay {delay}: axis {axis}: engine - held model {err:.2e} m")
        assert err < 1e-6
    sent = _totals(res)["messages_sent"]
    heard = g.adjacency().any(axis=0)  # a vessel that no one hears sends nothing
    assert heard.any()
    assert np.all(sent[heard] == opts.n_steps // every + 1)  # one at every tick, t = 0 too
    assert np.all(sent[~heard] == 0)


@pytest.mark.parametrize("name", ["ring6", "random5"])
def test_consensus_decays_at_the_slowest_mode(name):
    """1. The envelope of ||xi_y(t)|| decays at max Re(s) of s^2 + Kd mu s + Kp mu over
    the eigenvalues mu of (B + D)^-1 (L + B) (graphs whose slowest mode is separated and
    has a real eigenvector, so the envelope is a clean exponential; chain and star have
    mu = 1 only, a Jordan block, whose t^k factor biases a log-linear fit)."""
    g = GRAPHS[name]
    xi0, v0 = _initial(g.n)
    t_end = CONSENSUS_T_END[name]
    opts = SimulationOptions(dt=0.01, t_end=t_end, record_interval=0.05)
    res = simulate(di_run(xi0, v0, Consensus(g)), opts)
    norm = np.linalg.norm(res.channel("eta_e")[0, :, :, 1], axis=1)
    t0 = {"ring6": 30.0, "random5": 20.0}[name]  # the faster modes are e^-6 down by then
    rate = na.envelope_rate(res.time, norm, t0, t_end)
    analytic = na.slowest_rate(g, KP, KD)
    held = na.held_slowest_rate(g, KP, KD, 0.01)
    print(f"{name}: fitted {rate:.5f}, held-model {held:.5f}, continuous {analytic:.5f} 1/s")
    assert rate == pytest.approx(held, rel=0.01)
    # the hold's extra damping (~Kp lambda(W) dt / 2) moves ring6's slow mode by 7%
    assert rate == pytest.approx(analytic, rel=0.10)
    assert rate < 0


PAIR = Graph(2, ((-1, 0, 1.0), (-1, 1, 1.0), (1, 0, 1.0), (0, 1, 1.0)))
"""Two vessels, both pinned, each hearing the other: W = [[0, 1/2], [1/2, 0]], alpha = 1/2."""


@pytest.mark.parametrize(("factor", "grows"), [(0.9, False), (1.1, True)])
def test_delay_margin_through_the_engine(factor, grows):
    """2. Delay 10% below the analytic margin tau*: the formation error decays; 10% above:
    it grows. dt = 0.005 s: the delay is rounded up to a step (<= dt) and the hold adds
    ~dt / 2, 0.0075 s together, far inside the 0.06 s margin of tau* = 0.60 s. On the y
    axis (the leader moves along x, so no ramp); the antisymmetric mode (lambda = -1/2)
    is the one that crosses, the symmetric one decays at both delays."""
    tau, _ = na.delay_margin(DELAY_KP, DELAY_KD, np.linalg.eigvals(na.coupling(PAIR)))
    assert tau == pytest.approx(0.601, abs=1e-3)
    dt, t_end, every = 0.005, 200.0, 10
    xi0 = np.array([[0.0, 1.0], [0.0, -0.5]])
    run = di_run(xi0, np.zeros((2, 2)), Consensus(PAIR), Network(delay=factor * tau),
                 kp=DELAY_KP, kd=DELAY_KD)  # fmt: skip
    opts = SimulationOptions(dt=dt, t_end=t_end, record_interval=every * dt)
    res = simulate(run, opts)
    assert not res.diverged[0]
    y = res.channel("eta_e")[0, :, :, 1]
    t = res.time
    anti, sym = y[:, 0] - y[:, 1], y[:, 0] + y[:, 1]

    def peak(sig, a, b):
        return np.abs(sig[(t >= a) & (t <= b)]).max()

    ratio = peak(anti, 150, 200) / peak(anti, 50, 100)
    print(f"delay {factor} tau* = {factor * tau:.4f} s: late/early envelope {ratio:.3f}")
    assert (ratio > 2.0) if grows else (ratio < 0.5)
    assert peak(sym, 150, 200) < 1e-3 * peak(sym, 0, 10)
    # and the engine is the held model with the delay in whole steps, on both axes (on x
    # the delayed poses lag the moving slots: a steady error of about -v tau)
    d = math.ceil(factor * tau / dt - 1e-9)
    for axis, speed in ((0, LEAD_SPEED), (1, 0.0)):
        model = na.sampled_solution(PAIR, DELAY_KP, DELAY_KD, xi0[:, axis], [0, 0], dt,
                                    opts.n_steps, delay_steps=d, lead_speed=speed)  # fmt: skip
        err = np.abs(res.channel("eta_e")[0, :, :, axis] - model[::every]).max()
        print(f"axis {axis}: engine - held model with {d} steps of delay: {err:.2e} m")
        assert err < 1e-6


@pytest.mark.parametrize("factor", [1.1, 3.0])
def test_sharing_references_has_no_delay_margin(factor):
    """2'. With Consensus(share="reference") the pair passes references around, not its
    errors: r_i = (slot_i + r_j(t - tau) + delta) / 2 is a contraction (spectral radius
    of W = 1/2), so beyond the state-sharing margin tau* the error still decays at the
    PD's own rate (y axis: xi'' + Kd xi' + Kp xi = 0, decay rate Kd / 2 = 0.1 1/s), and
    along the path the fleet settles a constant lag behind: r - slot = -v tau W (I - W)^-1
    1 = -v tau (tau rounded up to a step, plus up to a step of hold)."""
    tau, _ = na.delay_margin(DELAY_KP, DELAY_KD, [0.5, -0.5])
    dt, delay = 0.005, factor * tau
    law = Consensus(PAIR, share="reference")
    xi0 = np.array([[0.0, 1.0], [0.0, -0.5]])
    run = di_run(xi0, np.zeros((2, 2)), law, Network(delay=delay), kp=DELAY_KP, kd=DELAY_KD)
    res = simulate(run, SimulationOptions(dt=dt, t_end=120.0, record_interval=0.05))
    xi = res.channel("eta_e")[0]
    t = res.time
    rate = na.envelope_rate(t, xi[:, 0, 1] - xi[:, 1, 1], 20.0, 100.0)
    print(f"delay {factor} tau*: y decays at {rate:.4f} 1/s; x settles at {xi[-1, :, 0]} m")
    assert rate == pytest.approx(-DELAY_KD / 2, rel=0.02)
    steps = math.ceil(delay / dt - 1e-9)
    lag = -LEAD_SPEED * steps * dt
    assert np.all(np.abs(xi[-1, :, 0] - lag) <= LEAD_SPEED * dt + 1e-6)


COLUMN = LeaderFollower(tuple(Follower(i, i - 1, 4.0, math.pi) for i in (1, 2, 3)))
"""A column behind vessel 0 (which tracks its slot): each follower 4 m behind the one
before, on its heading (the l-psi law)."""


@pytest.mark.parametrize(
    ("name", "delay", "predict"),
    [("ring4", 0, False), ("complete4", 0, False), ("column", 0, False),
     ("ring4", 0.25, False), ("column", 0.25, False), ("ring4", 0.25, True)],
)  # fmt: skip
def test_turning_fleet_against_an_independent_replica(name, delay, predict):
    """The whole fused reference (the offsets rotated by each sender's reference heading,
    its yaw rate and feed-forward in the velocity and acceleration references, headings
    averaged, the l-psi law's tree, delayed messages and the station held before the first
    one, a held message moved on by its age where the network predicts) on a circle,
    vessels starting off their slots in pose, heading and yaw rate: the engine's poses and
    tracked references (eta_r) equal network_analysis.replica_fleet, a NumPy
    re-implementation from formation.py's and network.py's words, to RK4's rounding. The
    double integrators are exact with the full Cbar reading (m11 = m22: C(nu) nu = M S(r)
    nu cancels)."""
    law = COLUMN if name == "column" else Consensus(Graph.named(name[:-1], 4))
    xi0, v0 = _initial(4)
    run = di_run(xi0, v0, law, Network(delay=delay, predict=predict) if delay else None)
    eta0 = run.eta0.copy()
    eta0[:, 2] = [0.1, -0.2, 0.3, 0.05]  # rad, off the leader's heading 0
    run = replace(run, path=circle(center=(0.0, 30.0), radius=30.0), eta0=eta0,
                  nu0=run.nu0 + [0.0, 0.0, 0.05], cbar=CbarReading.FULL)  # fmt: skip
    dt, t_end = 0.01, 20.0
    res = simulate(run, SimulationOptions(dt=dt, t_end=t_end, record_interval=dt))
    d = round(delay / dt)
    eta, ref = na.replica_fleet(run, dt, round(t_end / dt), KP, KD, delay_steps=d)
    err_eta = np.abs(res.channel("eta")[0] - eta).max()
    err_ref = np.abs(res.channel("eta_r")[0] - ref).max()
    print(f"{name}, delay {delay}, predict {predict}: engine - replica: eta {err_eta:.2e}, "
          f"eta_r {err_ref:.2e}")  # fmt: skip
    assert err_eta < 1e-8 and err_ref < 1e-8
    slots = res.channel("eta_d")[0]
    assert np.ptp(slots[:, 0, 2]) > 0.5  # the leader turned (rad)
    assert np.abs(ref[:, :, :2] - slots[:, :, :2]).max() > 0.5  # the messages mattered (m)


def test_leader_only_graph_is_the_virtual_leader_bit_for_bit(paper_scenario):
    """3. On the paper scenario (SC-ESO, 100 pi s), a graph with leader edges only (every
    vessel pinned, no links) runs in the network kernel and gives the virtual leader's
    records and accumulators bit for bit."""
    base = paper_scenario.run_for(paper_scenario.schemes[0])
    assert base.label == "SC-ESO"
    alone = Consensus(Graph(3, tuple((LEADER, i, 1.0) for i in range(3))))
    runs = [base, replace(base, formation=alone)]
    assert runs[1].cooperative and not runs[0].cooperative
    res = simulate(runs, paper_scenario.options)
    assert not res.diverged.any()
    n_ch = len(CHANNELS) * 3  # the paper's records; the network's come after
    assert np.array_equal(res.records[0, ..., :n_ch], res.records[1, ..., :n_ch])
    assert np.array_equal(res.accumulators[0], res.accumulators[1])


def _paper_di_runs(paper_scenario):
    """The paper's fleet geometry (U path, initial poses, offsets) with double
    integrators under PD (Kp 1, Kd 1.2), exact model, no disturbance, no clip: the
    virtual leader, then the complete graph."""
    base = paper_scenario.run_for(paper_scenario.schemes[0])
    di = replace(base, nominal=[DOUBLE_INTEGRATOR] * 3, plant=[DOUBLE_INTEGRATOR] * 3,
                 observer=NoObserver(), controller=_pd_controller()(kp=KP, kd=KD),
                 disturbance=NO_DISTURBANCE, cbar=CbarReading.FULL,
                 tau_max=np.full(3, 1e9), tau_min=None)  # fmt: skip
    return [di, replace(di, formation=Consensus(Graph.named("complete", 3)))]


def test_complete_graph_keeps_the_virtual_leader_formation(paper_scenario):
    """3. The complete graph, every vessel pinned, no delay, has the virtual leader's
    formation as its equilibrium: on the paper's geometry with double integrators both
    end in their slots (on the last straight, after the arc's transient) within the
    hold's lag, and the consensus transient is slower (its common mode has mu = 1/3, so
    s^2 + Kd/3 s + Kp/3: IAE measured 3.0, 2.3 and 2.0 x the virtual leader's)."""
    res = simulate(_paper_di_runs(paper_scenario), paper_scenario.options)
    assert not res.diverged.any()
    err = res.channel("eta_e")[:, :, :, :2]
    last = res.time >= 250.0  # the last straight began at 60 pi = 188.5 s
    vl, cons = np.abs(err[0, last]).max(), np.abs(err[1, last]).max()
    # the hold's lag behind a 1 m/s leader: xi = -(I - W)^-1 w v dt / 2 = 0.01 m along x
    complete = Graph.named("complete", 3)
    w = na.coupling(complete).sum(axis=1)
    lag = np.linalg.solve(na.normalised_laplacian(complete), w)[0] * 1.0 * 0.01 / 2
    print(f"after 250 s: virtual leader {vl:.2e} m, complete graph {cons:.2e} m (lag {lag:.3f})")
    assert vl < 1e-3 and abs(cons - lag) < 2e-3
    iae = res.accumulators[:, :, METRIC_FIELDS.index("iae_pos")]
    ratio = iae[1] / iae[0]
    print(f"IAE ratio complete / virtual leader: {np.round(ratio, 2)}")
    assert np.all((ratio > 1.0) & (ratio < 4.0))


def test_complete_graph_sharing_references_reproduces_the_virtual_leader(paper_scenario):
    """3. On the paper scenario (SC-ESO, 100 pi s), the complete graph (every vessel
    pinned, no delay) sharing references (Consensus(share="reference"): each message is
    the sender's fused reference, so the fleet passes the leader's trajectory around)
    reproduces the virtual leader: formation errors within 0.03 m of it over the whole run
    (measured 0.021 m: each message is a step old while the slot moves on, a lag of
    (I - W)^-1 w v dt / 2 = 0.01 m on the straights, more in the turn) and IAE within
    0.5% (measured 0.15-0.30%)."""
    base = paper_scenario.run_for(paper_scenario.schemes[0])
    complete = Consensus(Graph.named("complete", 3), share="reference")
    res = simulate([base, replace(base, formation=complete)], paper_scenario.options)
    assert not res.diverged.any()
    err = res.channel("eta_e")[:, :, :, :2]
    diff = np.abs(err[1] - err[0]).max()
    iae = res.accumulators[:, :, METRIC_FIELDS.index("iae_pos")]
    rel = np.abs(iae[1] - iae[0]) / iae[0]
    size = np.abs(err[0]).max()
    print(f"complete (references) vs virtual leader: eta_e within {diff:.4f} m of it "
          f"(errors up to {size:.1f} m), IAE relative {np.round(rel, 4)}")  # fmt: skip
    assert 1e-4 < diff < 0.03  # not the same numbers, but the same formation
    assert rel.max() < 0.005


@pytest.mark.xfail(
    strict=True,
    reason="with share='state' (the default) the complete graph loses the formation on the "
    "paper scenario (CyberShip II, SC-ESO, clipped actuators): eta_e ~1.3 km after 150 s, "
    "IAE 40-170 x the virtual leader's. The reference is computed as specified "
    "(test_turning_fleet_against_an_independent_replica), double integrators keep the "
    "formation (test_complete_graph_keeps_the_virtual_leader_formation) and so does the "
    "example PD + ESO on the same scenario (1.5 m late, IAE 1.2-1.5 x): SC-ESO's "
    "tracking dynamics inside the consensus loop, as Consensus's docstring warns; "
    "share='reference' reproduces the virtual leader there (the test below)",
)
def test_complete_graph_sharing_states_matches_the_virtual_leader(paper_scenario):
    """3. As first asked: the complete graph with the default share="state" on the paper
    scenario (SC-ESO) keeps the virtual leader's formation (after 50 s within 0.05 m; IAE
    within 20%)."""
    base = paper_scenario.run_for(paper_scenario.schemes[0])
    runs = [base, replace(base, formation=Consensus(Graph.named("complete", 3)))]
    res = simulate(runs, paper_scenario.options)
    assert not res.diverged.any()
    err = res.channel("eta_e")[:, :, :, :2]
    late = res.time >= 50.0
    diff = np.abs(err[1, late] - err[0, late]).max()
    iae = res.accumulators[:, :, METRIC_FIELDS.index("iae_pos")]
    rel = np.abs(iae[1] - iae[0]) / iae[0]
    print(f"complete (states) vs virtual leader after 50 s: {diff:.3e} m; IAE relative {rel}")
    assert diff < 0.05 and rel.max() < 0.2


CHAIN = Graph.named("chain", 3)
"""leader -> 0 -> 1 -> 2: vessels 1 and 2 hear one sender each and are not pinned, so
their reference is that sender's last message plus the offset, nothing else."""
THRESHOLDS = (0.01, 0.05, 0.2, 1.0)  # m


def test_event_triggering_sends_less_and_keeps_its_bound():
    """4. Event-triggered messages (position threshold th) on the chain behind a moving
    leader, no delay or loss, records at every step. Checked: the messages sent fall as
    th grows and stay below the periodic count; every vessel receives exactly what its
    sender sent; and for vessels 1 and 2, whose reference is their sender's last message
    plus the offset delta (heading 0), the receiver's copy p_copy = eta_r - delta is (a)
    within th of the sender's measured position at every step, (b) unchanged between
    deliveries (zero-order hold), (c) equal to the sender's position at a delivery."""
    xi0, v0 = _initial(3, seed=4)
    dt, t_end = 0.01, 30.0
    opts = SimulationOptions(dt=dt, t_end=t_end, record_interval=dt)
    nets = [Network()] + [Network(trigger=EventTrigger(position=th)) for th in THRESHOLDS]
    res = simulate([di_run(xi0, v0, Consensus(CHAIN), net) for net in nets], opts)
    assert not res.diverged.any()
    sent = [int(_totals(res, k)["messages_sent"].sum()) for k in range(len(nets))]
    print(f"messages sent: periodic {sent[0]:.0f}, thresholds {THRESHOLDS}: {sent[1:]}")
    # vessels 0 and 1 at every step (vessel 2, the end of the chain, has no one to tell)
    assert sent[0] == 2 * (opts.n_steps + 1)
    assert all(a >= b for a, b in zip(sent[1:], sent[2:], strict=False))
    assert sent[1] < sent[0] and sent[-1] < sent[1] / 10
    eps = res.runs[0].offsets
    eta, eta_r = res.channel("eta")[:, :, :, :2], res.channel("eta_r")[:, :, :, :2]
    msgs = res.channel("messages")  # [sent, received, lost], cumulative
    for k, th in enumerate(THRESHOLDS, start=1):
        tot = _totals(res, k)
        for rx, tx in ((1, 0), (2, 1)):
            assert tot["messages_received"][rx] == tot["messages_sent"][tx]
            copy = eta_r[k, :, rx] - (eps[rx, :2] - eps[tx, :2])
            gap = np.linalg.norm(copy - eta[k, :, tx], axis=1)
            fresh = np.diff(msgs[k, :, rx, 1]) > 0  # a delivery at step i + 1
            held = np.abs(np.diff(copy, axis=0)).max(axis=1)
            print(f"th {th}: vessel {rx} copy within {gap.max():.4f} m of vessel {tx}")
            assert gap.max() <= th * (1 + 1e-9)
            assert gap.max() > 0.5 * th  # the copy did go stale: the trigger was used
            assert np.all(held[~fresh] == 0)
            assert np.all(gap[1:][fresh] < 1e-9)


def test_bernoulli_loss_rate():
    """5. BernoulliLoss(p): the fraction of the ring's messages lost is p within a
    binomial 5-sigma band; every message on a link is either received or lost (no delay,
    none in flight at the end)."""
    g = GRAPHS["ring6"]
    xi0, v0 = _initial(6)
    p = 0.1
    opts = SimulationOptions(dt=0.01, t_end=20.0, record_interval=0.1)
    res = simulate(di_run(xi0, v0, Consensus(g), Network(loss=BernoulliLoss(p), seed=5)), opts)
    tot = _totals(res)
    for i in range(6):
        heard = sum(tot["messages_sent"][j] for j, _ in g.senders(i))
        assert tot["messages_received"][i] + tot["messages_lost"][i] == heard
    lost, got = tot["messages_lost"].sum(), tot["messages_received"].sum()
    n = lost + got
    frac = lost / n
    band = 5 * math.sqrt(p * (1 - p) / n)
    print(f"Bernoulli {p}: lost {frac:.4f} of {n:.0f} messages (band +-{band:.4f})")
    assert abs(frac - p) < band
    assert n >= 12 * opts.n_steps  # 12 links, a message per step


def test_gilbert_elliott_loss_rate_and_bursts():
    """5. GilbertElliottLoss: the long-run loss equals mean_loss within 5 sigma of the
    chain's own spread (Var of a stationary two-state chain's loss count,
    :func:`network_analysis.markov_loss_std`, ~2.5 x the binomial sigma here); and the
    losses come in bursts: the oldest message a vessel had to use is far older than with
    independent losses of the same rate."""
    g = GRAPHS["ring6"]
    xi0, v0 = _initial(6)
    ge = GilbertElliottLoss(p_good_bad=0.02, p_bad_good=0.2)
    opts = SimulationOptions(dt=0.01, t_end=20.0, record_interval=0.1)
    runs = [
        di_run(xi0, v0, Consensus(g), Network(loss=ge, seed=5)),
        di_run(xi0, v0, Consensus(g), Network(loss=BernoulliLoss(ge.mean_loss), seed=5)),
    ]
    res = simulate(runs, opts)
    tot = _totals(res, 0)
    per_link = tot["messages_sent"][0]
    lost, got = tot["messages_lost"].sum(), tot["messages_received"].sum()
    frac = lost / (lost + got)
    links = np.count_nonzero(g.adjacency())  # 12, independent chains
    band = 5 * na.markov_loss_std(ge, per_link) / math.sqrt(links)
    print(f"Gilbert-Elliott: lost {frac:.4f}, mean_loss {ge.mean_loss:.4f} (band +-{band:.4f})")
    assert abs(frac - ge.mean_loss) < band
    age_ge = _totals(res, 0)["max_message_age"].max()
    age_b = _totals(res, 1)["max_message_age"].max()
    print(f"oldest message used: Gilbert-Elliott {age_ge:.3f} s, Bernoulli {age_b:.3f} s")
    assert age_ge > 2 * age_b


def _jittery(seed):
    xi0, v0 = _initial(6)
    net = Network(delay=0.05, jitter=0.05, loss=BernoulliLoss(0.2), seed=seed)
    return di_run(xi0, v0, Consensus(GRAPHS["ring6"]), net)


def test_network_is_deterministic():
    """6. The same seed gives bit-identical records and totals; another seed other losses;
    a batch gives its runs' single results, on one thread or two."""
    opts1 = SimulationOptions(dt=0.01, t_end=10.0, record_interval=0.05, threads=1)
    opts2 = replace(opts1, threads=2)
    a1, a2 = simulate(_jittery(3), opts1), simulate(_jittery(3), opts1)
    c = simulate(_jittery(4), opts1)
    batch = simulate([_jittery(3), _jittery(4)], opts2)

    def same(x, y):
        return x.shape == y.shape and np.array_equal(x, y, equal_nan=True)

    assert same(a1.records, a2.records) and same(a1.network, a2.network)
    assert not np.array_equal(a1.network, c.network)  # other losses
    assert not same(a1.records, c.records)
    assert same(batch.records[0], a1.records[0]) and same(batch.records[1], c.records[0])
    assert same(batch.network[0], a1.network[0]) and same(batch.network[1], c.network[0])
    assert same(batch.accumulators[0], a1.accumulators[0])


def test_batch_equals_single_runs_on_a_turning_path():
    """6. On a circle (the feed-forward in the messages is not 0) a batch of eight copies
    on one thread gives the single run's records bit for bit, although the engine splits
    the batch's steps into chunks and the single run's not (a regression test: the fused
    reference once lived in per-call scratch, so the first message of each chunk carried
    a zero feed-forward and the numbers depended on the batch, by 1 cm and 0.5 N here)."""
    from shoal.engine.simulation import _chunk_steps

    xi0, v0 = _initial(4)
    run = replace(di_run(xi0, v0, Consensus(Graph.named("ring", 4))),
                  path=circle(center=(0.0, 30.0), radius=30.0), cbar=CbarReading.FULL)  # fmt: skip
    opts = SimulationOptions(dt=0.01, t_end=100.0, record_interval=0.05, threads=1)
    assert _chunk_steps(8, 4, 1) < opts.n_steps < _chunk_steps(1, 4, 1)  # the premise
    one = simulate(run, opts)
    batch = simulate([run] * 8, opts)
    diff = np.abs(one.records[0] - batch.records[0])
    print(f"single vs batch of 8: records differ by up to {np.nanmax(diff):.3g}")
    assert np.array_equal(one.records[0], batch.records[0], equal_nan=True)


def test_message_age_stays_within_delay_and_jitter():
    """Delay 0.1 s plus jitter up to 0.2 s, messages every step, no loss: the oldest
    message a vessel holds (the clearance channel's third value, after the first
    arrivals) is never younger than the delay and never older than delay + jitter + dt
    (every message sent before that has arrived, and the newest of them is held); the
    jitter spreads it over that band."""
    g = GRAPHS["ring6"]
    xi0, v0 = _initial(6)
    dt, delay, jitter = 0.01, 0.1, 0.2
    opts = SimulationOptions(dt=dt, t_end=20.0, record_interval=dt)
    res = simulate(di_run(xi0, v0, Consensus(g), Network(delay=delay, jitter=jitter, seed=2)),
                   opts)  # fmt: skip
    age = res.channel("clearance")[0, :, :, 2]
    settled = age[res.time >= 1.0]
    print(f"message age {settled.min():.3f} to {settled.max():.3f} s")
    assert settled.min() >= delay - 1e-9
    assert settled.max() <= delay + jitter + dt + 1e-9
    assert settled.max() - settled.min() > 0.5 * jitter
    assert _totals(res)["max_message_age"].max() <= delay + jitter + dt + 1e-9


def test_shipped_obstacle_scenario_keeps_clear():
    """Avoidance in the shipped scenarios/paper-obstacles.toml (four schemes, 100 pi s):
    from the recorded positions (independent of the engine's own clearance totals) every
    vessel stays more than the safety radius (1 m) from each obstacle's edge and from
    every other vessel; the engine's totals agree (no time below the safety radius, no
    collision, its least obstacle clearance, taken at every step, at most the recorded
    one and within a record's travel of it); and the file's own claim holds (at least
    2.26 m from an obstacle's edge, 3.1 m from the others)."""
    from shoal import run_scenario
    from shoal.scenario.bundled import bundled_path
    from shoal.scenario.files import load_scenario

    scen = load_scenario(bundled_path("paper-obstacles"))
    res = run_scenario(scen)
    assert not res.diverged.any()
    av = res.runs[0].avoidance
    xy = res.channel("eta")[..., :2]  # (runs, records, vessels, 2)
    edge = np.min(
        [np.linalg.norm(xy - [o.x, o.y], axis=-1) - o.radius for o in av.obstacles], axis=0
    )  # (runs, records, vessels)
    n = xy.shape[2]
    apart = np.min(
        [np.linalg.norm(xy[:, :, i] - xy[:, :, j], axis=-1) for i in range(n)
         for j in range(i + 1, n)], axis=0,
    )  # fmt: skip
    print(f"least obstacle-edge clearance per scheme {edge.min(axis=(1, 2)).round(3)} m, "
          f"least distance between vessels {apart.min(axis=1).round(3)} m")  # fmt: skip
    assert edge.min() > av.safety_radius and apart.min() > av.safety_radius
    assert edge.min() >= 2.26 - 5e-3 and apart.min() >= 3.1 - 5e-2  # the file's words
    tot = {f: res.network[:, :, k] for k, f in enumerate(NETWORK_METRIC_FIELDS)}
    assert np.all(tot["time_below_safety"] == 0) and np.all(tot["collisions"] == 0)
    recorded = edge.min(axis=1)  # (runs, vessels)
    step = res.options.record_interval * 2.0  # the most a vessel moves between records (m)
    assert np.all(tot["min_obstacle_clearance"] <= recorded + 1e-9)
    assert np.all(tot["min_obstacle_clearance"] > recorded - step)
