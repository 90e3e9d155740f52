"""Observers: fal, the ESO gains and poles (Eq. 9), the ESO on a known constant disturbance,
and the HGO's error dynamics of Eq. 42.

See docs/reading-of-the-paper.md#eso-gains and docs/reading-of-the-paper.md#hgo.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import shoal
from shoal import (
    CYBERSHIP2_FU2021,
    ESO,
    HGO,
    Backstepping,
    CbarReading,
    DisturbanceModel,
    NoObserver,
    Run,
    SimulationOptions,
    simulate,
    straight_line,
)
from shoal.control.observers import PRINTED_ESO_GAINS, bandwidth_gains, fal
from shoal.model.vessel import coriolis_matrix, damping_matrix, rotation_matrix

betas = st.floats(0.05, 0.95)
deltas = st.floats(1e-3, 10.0)


# ---------------------------------------------------------------------------
# fal
# ---------------------------------------------------------------------------


@given(betas, deltas)
def test_fal_continuous_at_delta(beta, delta):
    for w in (delta, -delta):
        inside = fal(w, beta, delta)  # |w| > delta is false: linear branch
        outside = fal(w * (1 + 1e-12), beta, delta)
        assert inside == pytest.approx(math.copysign(delta**beta, w), rel=1e-12)
        assert outside == pytest.approx(inside, rel=1e-10)


@given(st.floats(-100.0, 100.0), betas, deltas)
def test_fal_odd_and_formula(w, beta, delta):
    assert fal(-w, beta, delta) == -fal(w, beta, delta)
    expected = math.copysign(abs(w) ** beta, w) if abs(w) > delta else w / delta ** (1 - beta)
    assert fal(w, beta, delta) == pytest.approx(expected, rel=1e-14, abs=1e-300)


# ---------------------------------------------------------------------------
# gains and linear-zone poles
# ---------------------------------------------------------------------------


@given(st.floats(0.1, 50.0), betas, st.floats(1e-2, 1.0))
def test_bandwidth_gains_place_triple_pole(w0, beta, delta):
    eso = ESO.bandwidth(w0, beta, delta)
    assert eso.gains == pytest.approx(bandwidth_gains(w0, beta, delta), rel=1e-15)
    # in the linear zone the error polynomial is s^3 + L1 s^2 + L2 s + L3, L = l / d^(1-b)
    L = [g / delta ** (1 - beta) for g in eso.gains]
    np.testing.assert_allclose(L, [3 * w0, 3 * w0**2, w0**3], rtol=1e-12)
    poles = eso.linear_zone_poles()
    assert len(poles) == 3
    # a triple root is found to about eps^(1/3) relative accuracy
    np.testing.assert_allclose(poles, -w0, atol=1e-4 * w0)


def test_printed_gains_not_hurwitz():
    eso = ESO.printed()
    assert eso.gains == PRINTED_ESO_GAINS == (0.9, 3.0, 8.9)
    poles = eso.linear_zone_poles()
    unstable = poles[poles.real > 0]
    assert len(unstable) == 2  # a complex pair
    assert unstable.real == pytest.approx([0.03, 0.03], abs=0.01)
    assert np.abs(unstable.imag) == pytest.approx([3.11, 3.11], abs=0.01)
    # Routh-Hurwitz for a cubic: a2 a1 > a0 fails
    a2, a1, a0 = (g / 0.1**0.5 for g in PRINTED_ESO_GAINS)
    assert a2 * a1 < a0


def test_default_eso_is_bandwidth_three():
    assert ESO().gains == pytest.approx(ESO.bandwidth(3.0).gains)
    assert ESO().gains == pytest.approx((2.846, 8.538, 8.538), abs=1e-3)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"gains": (1.0, -1.0, 1.0)},
        {"gains": (1.0, 1.0)},
        {"beta": 1.0},
        {"beta": 0.0},
        {"delta": (0.1, 0.0, 0.1)},
    ],
)
def test_eso_validation(kwargs):
    with pytest.raises(ValueError, match="ESO"):
        ESO(**kwargs)


@pytest.mark.parametrize("gain", [0.0, -1.0, math.inf, math.nan])
def test_hgo_validation(gain):
    with pytest.raises(ValueError, match="HGO"):
        HGO(gain)


# ---------------------------------------------------------------------------
# ESO on a known constant disturbance
# ---------------------------------------------------------------------------

A = np.array([0.3, -0.2, 0.1])  # constant body-frame force (N, N, N m)
CONSTANT = DisturbanceModel.from_terms(sines={j: [(A[j], 0.0, math.pi / 2)] for j in range(3)})


def _constant_force_run(observer, cbar):
    p = CYBERSHIP2_FU2021
    return Run(
        nominal=[p],
        plant=[p],  # plant = nominal: the compound disturbance is known in closed form
        eta0=np.array([[0.0, 0.5, 0.02]]),
        nu0=np.array([[1.0, 0.0, 0.0]]),
        offsets=np.zeros((1, 3)),
        path=straight_line(),  # east at 1 m/s from the origin
        tau_max=np.array([10.0, 10.0, 5.0]),
        observer=observer,
        controller=Backstepping(),
        disturbance=CONSTANT,
        cbar=cbar,
    )


@pytest.fixture(scope="module", params=list(CbarReading), ids=lambda c: c.name.lower())
def constant_force_result(request):
    run = _constant_force_run(ESO(), request.param)
    return request.param, simulate(run, SimulationOptions(dt=0.01, t_end=80.0))


def _theta_closed_form(eta, nu, cbar):
    """theta = R (C(nu) nu + D nu - A) (kinematic) or R (D nu - A) (full), for plant = nominal.

    From M nu_dot + C nu + D nu = tau + A and R (M nu_dot [+ C nu]) = Mbar eta_ddot +
    Cbar eta_dot (see test_vessel.test_earth_frame_form_of_eq3).
    """
    p = CYBERSHIP2_FU2021
    D = damping_matrix(p)
    out = np.empty_like(eta)
    for k in range(len(eta)):
        f = D @ nu[k] - A
        if cbar is CbarReading.KINEMATIC:
            f = f + coriolis_matrix(p, nu[k]) @ nu[k]
        out[k] = rotation_matrix(eta[k, 2]) @ f
    return out


def test_recorded_theta_is_closed_form(constant_force_result):
    cbar, res = constant_force_result
    assert not res.diverged[0]
    eta = res.channel("eta")[0, :, 0]
    nu = res.channel("nu")[0, :, 0]
    theta = res.channel("theta")[0, :, 0]
    np.testing.assert_allclose(theta, _theta_closed_form(eta, nu, cbar), atol=1e-12)


def test_eso_converges_to_constant_disturbance(constant_force_result):
    cbar, res = constant_force_result
    t = res.time
    theta = res.channel("theta")[0, :, 0]
    theta_hat = res.channel("theta_hat")[0, :, 0]
    late = t >= 60.0
    # observed ~5e-8 at 60 s and ~1e-10 at 75 s: the loop settles and the ESO, driven by
    # a constant F = -Mbar^-1 theta, has zero steady-state error
    assert np.abs(theta_hat[late] - theta[late]).max() < 1e-6
    # in steady state on the line (psi = 0, nu = (1, 0, 0)): theta = (d11 - A_u, -A_v, -A_r)
    np.testing.assert_allclose(theta[-1], [0.72 - 0.3, 0.2, -0.1], atol=1e-7)
    np.testing.assert_allclose(theta_hat[-1], [0.72 - 0.3, 0.2, -0.1], atol=1e-7)
    # early on the estimate is visibly wrong (the test has teeth)
    assert np.abs(theta_hat[t < 5] - theta[t < 5]).max() > 1e-2


def test_no_observer_estimates_zero():
    run = _constant_force_run(NoObserver(), CbarReading.KINEMATIC)
    res = simulate(run, SimulationOptions(dt=0.01, t_end=5.0))
    np.testing.assert_array_equal(res.channel("theta_hat"), 0.0)


# ---------------------------------------------------------------------------
# HGO: d(theta_hat)/dt = Y (theta - theta_hat) on the paper scenario
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hgo_records():
    opts = SimulationOptions(dt=0.001, t_end=5.0, record_interval=0.001)
    scenario = shoal.paper_scenario(options=opts)
    (run,) = [r for r in scenario.runs() if r.label == "HGO"]
    res = simulate(run, opts)
    assert not res.diverged[0]
    return run, res


def test_hgo_error_dynamics_pointwise(hgo_records):
    run, res = hgo_records
    Y = run.observer.gain
    h = res.options.dt
    th = res.channel("theta")[0]
    thh = res.channel("theta_hat")[0]
    fd = (thh[2:] - thh[:-2]) / (2 * h)
    rhs = Y * (th[1:-1] - thh[1:-1])
    err = np.abs(fd - rhs)
    # Samples next to a change of the actuator clip's state are left out: there tau, and
    # so theta, has a kink, and the central difference is only first-order accurate.
    tau_c = res.channel("tau_c")[0]
    clipped = (tau_c >= run.tau_max) | (tau_c <= run.tau_min)
    switch = np.flatnonzero(np.any(clipped[1:] != clipped[:-1], axis=(1, 2)))
    smooth = np.ones(len(res.time), dtype=bool)
    for i in switch:
        smooth[max(i - 2, 0) : i + 4] = False
    ok = smooth[1:-1]
    assert ok.sum() > 0.9 * ok.size
    # Elsewhere the central difference errs by h^2/6 |theta_hat'''|; |theta_hat'''| is
    # estimated from third differences of the same records, and RK4's own error (~1e-10)
    # and rounding (eps |theta_hat| / h ~ 1e-11) are negligible. Factor 2 of margin.
    d3 = np.abs(thh[3:] - 3 * thh[2:-1] + 3 * thh[1:-2] - thh[:-3]) / h**3
    ok3 = smooth[:-3] & smooth[1:-2] & smooth[2:-1] & smooth[3:]
    bound = 2 * h**2 / 6 * d3[ok3].max() + 1e-8
    print(f"HGO pointwise: max err {err[ok].max():.3g} N/s, bound {bound:.3g} N/s")
    assert err[ok].max() <= bound
    # the bound is tight enough to matter: a 1% error in Y would be ~100x larger
    assert bound < 1e-3 * np.abs(rhs).max()


def test_hgo_error_dynamics_integrated(hgo_records):
    # theta_hat(t) - theta_hat(0) = integral_0^t Y (theta - theta_hat): a check with no
    # sample left out. The trapezoid rule errs by O(h^2) per unit time, kinks included
    # (observed 4e-6 N against 24 N of change).
    from scipy.integrate import cumulative_trapezoid

    run, res = hgo_records
    Y = run.observer.gain
    th = res.channel("theta")[0]
    thh = res.channel("theta_hat")[0]
    integral = cumulative_trapezoid(Y * (th - thh), res.time, axis=0, initial=0.0)
    change = thh - thh[0]
    assert np.abs(change).max() > 1.0
    np.testing.assert_allclose(change, integral, atol=1e-6 * np.abs(change).max())


def test_hgo_starts_at_zero_estimate(hgo_records):
    # xi(0) = Y Mbar eta_dot(0) gives theta_hat(0) = 0
    _, res = hgo_records
    np.testing.assert_array_equal(res.channel("theta_hat")[0, 0], 0.0)
