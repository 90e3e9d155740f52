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
from pathlib import Path

import network_analysis as na
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shoal import (
    NO_DISTURBANCE,
    BernoulliLoss,
    GilbertElliottLoss,
    Graph,
    NoObserver,
    Run,
    SimulationOptions,
    VesselParameters,
    simulate,
    straight_line,
)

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
    """The ramp term (a held message is a pose of the past while the slot moves on)
    against a brute-force integration of the positions themselves: leader p_t = v t, each
    vessel's reference fused from its slot and the held (p_j + eps_i - eps_j), RK4 with
    20 substeps per hold step."""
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
                if held is None:  # no message yet: the slot alone
                    ref, ref_d = v * t + eps, np.full(n, v)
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
