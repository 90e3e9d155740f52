"""Tests away from the paper's defaults: each observer and controller against its equation at
random parameters (hypothesis), the engine against the independent NumPy baseline far from
the defaults, and every divergence criterion on its own.

The rest of the suite runs at beta = 0.5, equal deltas, nu0 = 0 and heading errors within
+-pi; a bug that shows only away from those (an exponent that agrees at beta = 0.5, a fal
term with another term's delta, an observer start that is wrong only for a moving vessel, an
unwrapped heading error, a runaway check of the surge speed alone) passes there.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shoal
from shoal import (
    ESO,
    HGO,
    Backstepping,
    CbarReading,
    SaturationKind,
    SimulationOptions,
    VesselParameters,
    simulate,
)
from shoal.control.controllers import wrap_angle
from shoal.engine.options import DivergenceCriteria
from shoal.model.vessel import (
    earth_coriolis_matrix,
    earth_mass_matrix,
    earth_mass_matrix_dot,
    model_vector,
    rotation_matrix,
)
from shoal.scenario.definition import PAPER_TAU_MAX

# ---------------------------------------------------------------------------
# strategies
# ---------------------------------------------------------------------------

finite = st.floats(-5.0, 5.0)
vec3 = st.tuples(finite, finite, finite).map(np.array)
readings = st.sampled_from(list(CbarReading))


@st.composite
def nominal_models(draw):
    """A symmetric positive-definite nominal model, far from Table 1."""
    m23 = draw(st.floats(-2.0, 2.0))
    return VesselParameters(
        m11=draw(st.floats(5.0, 60.0)),
        m22=draw(st.floats(5.0, 60.0)),
        m33=draw(st.floats(1.0, 6.0)),
        m23=m23,
        m32=m23,
        d11=draw(st.floats(0.1, 5.0)),
        d22=draw(st.floats(0.1, 5.0)),
        d33=draw(st.floats(0.1, 5.0)),
        d23=draw(st.floats(-8.0, 8.0)),
        d32=draw(st.floats(-1.0, 1.0)),
    )


@st.composite
def measurements(draw):
    """(eta, eta_dot, meas): a pose with any heading (rad) and a moving vessel."""
    eta = np.array([draw(finite) * 20, draw(finite) * 20, draw(st.floats(-20.0, 20.0))])
    eta_dot = draw(vec3)
    meas = np.concatenate([eta, eta_dot, [math.cos(eta[2]), math.sin(eta[2])]])
    return eta, eta_dot, meas


def _fal(e, beta, delta):
    """fal of Eq. 9, elementwise, written from the equation."""
    return np.where(np.abs(e) > delta, np.sign(e) * np.abs(e) ** beta, e * delta ** (beta - 1.0))


# ---------------------------------------------------------------------------
# the ESO (Eq. 9) at random beta, deltas and gains
# ---------------------------------------------------------------------------


@st.composite
def esos(draw):
    beta = draw(st.floats(0.05, 0.95).filter(lambda b: abs(b - 0.5) > 1e-3))
    delta = tuple(draw(st.floats(0.01, 1.0)) for _ in range(3))
    gains = tuple(draw(st.floats(0.1, 50.0)) for _ in range(3))
    return ESO(gains, beta, delta)


@settings(max_examples=150)
@given(esos(), nominal_models(), readings, measurements(), st.data())
def test_eso_derivative_is_eq9(eso, params, reading, m, data):
    eta, eta_dot, meas = m
    # |e1| spread over the three linear zones and beyond, on each axis
    e1 = np.array([data.draw(st.floats(-1.5, 1.5)) for _ in range(3)])
    z2, z3, tau = data.draw(vec3), data.draw(vec3), data.draw(vec3)
    z = np.concatenate([eta + e1, z2, z3])
    dz = np.empty(9)
    ESO_kernels = eso.kernels()
    ESO_kernels.derivative(eso.parameters(), model_vector(params, reading), 0.0, z, meas, tau, dz)
    Mbar = earth_mass_matrix(params, eta[2])
    Cbar = earth_coriolis_matrix(params, eta[2], eta_dot, reading)
    g_b = np.linalg.solve(Mbar, rotation_matrix(eta[2]) @ tau - Cbar @ eta_dot)
    l1, l2, l3 = eso.gains
    d1, d2, d3 = eso.delta
    e1 = z[:3] - eta  # as the kernel sees it (rounding of eta + e1)
    expected = np.concatenate(
        [
            z2 - l1 * _fal(e1, eso.beta, d1),
            z3 + g_b - l2 * _fal(e1, eso.beta, d2),
            -l3 * _fal(e1, eso.beta, d3),
        ]
    )
    np.testing.assert_allclose(dz, expected, rtol=1e-9, atol=1e-9)


@given(esos(), nominal_models(), readings, measurements())
def test_eso_starts_at_the_measured_pose_for_a_moving_vessel(eso, params, reading, m):
    eta, eta_dot, meas = m
    z = np.full(9, np.nan)
    eso.kernels().init(eso.parameters(), model_vector(params, reading), meas, z)
    # z1(0) = eta(0), z2(0) = z3(0) = 0, whatever the vessel's speed
    np.testing.assert_array_equal(z, np.concatenate([eta, np.zeros(6)]))


@given(esos(), nominal_models(), readings, measurements(), vec3)
def test_eso_estimate_is_minus_mbar_z3(eso, params, reading, m, z3):
    eta, _, meas = m
    z = np.concatenate([np.zeros(6), z3])
    theta_hat = np.empty(3)
    eso.kernels().estimate(eso.parameters(), model_vector(params, reading), z, meas, theta_hat)
    np.testing.assert_allclose(theta_hat, -earth_mass_matrix(params, eta[2]) @ z3, atol=1e-10)


@given(st.floats(0.05, 0.95), st.floats(0.01, 2.0), st.floats(0.1, 10.0))
def test_eso_linear_zone_poles_at_any_beta(beta, delta, w0):
    eso = ESO.bandwidth(w0, beta, delta)
    np.testing.assert_allclose(eso.linear_zone_poles(), -w0, rtol=1e-4)
    assert eso.parameters()[7:] == pytest.approx([delta ** (beta - 1.0)] * 3, rel=1e-12)


# ---------------------------------------------------------------------------
# the HGO (Eq. 42) at random gains
# ---------------------------------------------------------------------------


@given(st.floats(0.1, 20.0), nominal_models(), readings, measurements(), vec3, vec3)
def test_hgo_kernels_are_their_equations(gain, params, reading, m, xi, tau):
    eta, eta_dot, meas = m
    hgo = HGO(gain)
    k, p, mv = hgo.kernels(), hgo.parameters(), model_vector(params, reading)
    psi, r = eta[2], eta_dot[2]
    Mbar = earth_mass_matrix(params, psi)
    z0 = np.full(3, np.nan)
    k.init(p, mv, meas, z0)
    np.testing.assert_allclose(z0, gain * Mbar @ eta_dot, rtol=1e-12, atol=1e-12)
    theta_hat = np.empty(3)
    k.estimate(p, mv, xi, meas, theta_hat)
    np.testing.assert_allclose(theta_hat, xi - gain * Mbar @ eta_dot, rtol=1e-12, atol=1e-10)
    dz = np.empty(3)
    k.derivative(p, mv, 0.0, xi, meas, tau, dz)
    inner = (
        rotation_matrix(psi) @ tau
        - earth_coriolis_matrix(params, psi, eta_dot, reading) @ eta_dot
        + earth_mass_matrix_dot(params, psi, r) @ eta_dot
    )
    expected = -gain * (xi - gain * Mbar @ eta_dot) + gain * inner
    np.testing.assert_allclose(dz, expected, rtol=1e-9, atol=1e-8)


# ---------------------------------------------------------------------------
# the backstepping law (Eq. 13-17) at random gains, bands and heading errors past +-pi
# ---------------------------------------------------------------------------


def _shape(kind, e, w, p):
    """(S(e), S'(e)) per axis, from Eq. 12 and the clip."""
    e = np.asarray(e, dtype=float)
    if kind == SaturationKind.SC:
        a = np.abs(e)
        x = a - w
        s = np.where(a <= w, e, np.sign(e) * (w + x / np.sqrt(1.0 + (x / (p - w)) ** 2)))
        ds = np.where(a <= w, 1.0, (1.0 + (x / (p - w)) ** 2) ** -1.5)
        return s, ds
    if kind == SaturationKind.CLIP:
        return np.clip(e, -p, p), np.where(np.abs(e) <= p, 1.0, 0.0)
    return e, np.ones_like(e)


@st.composite
def controllers(draw):
    gains = st.tuples(*[st.floats(0.1, 30.0)] * 3)
    w = np.array([draw(st.floats(0.05, 2.0)) for _ in range(3)])
    p = w + np.array([draw(st.floats(0.01, 2.0)) for _ in range(3)])
    return Backstepping(
        kp=draw(gains),
        kq=draw(gains),
        k=draw(st.tuples(*[st.floats(0.1, 3.0)] * 3)),
        saturation=draw(st.sampled_from(list(SaturationKind))),
        w=tuple(w),
        p=tuple(p),
    )


@settings(max_examples=150)
@given(controllers(), nominal_models(), readings, measurements(), st.data())
def test_backstepping_is_eq17(ctrl, params, reading, m, data):
    eta, eta_dot, meas = m
    # the desired heading 0-3 turns away from psi: the law must see the wrapped error
    heading_error = data.draw(st.floats(-math.pi + 1e-6, math.pi - 1e-6))
    turns = data.draw(st.integers(-3, 3))
    eta_d = np.array([eta[0] - data.draw(finite), eta[1] - data.draw(finite), 0.0])
    eta_d[2] = eta[2] - heading_error - 2 * math.pi * turns
    eta_d_dot, eta_d_ddot, theta_hat = data.draw(vec3), data.draw(vec3), data.draw(vec3)
    ref = np.concatenate([eta_d, eta_d_dot, eta_d_ddot])
    out = np.empty(6)
    ctrl.kernel()(ctrl.parameters(), model_vector(params, reading), 0.0, meas, ref, theta_hat, out)

    kind, w, p = ctrl.saturation, np.array(ctrl.w), np.array(ctrl.p)
    kp, kq, k = np.array(ctrl.kp), np.array(ctrl.kq), np.array(ctrl.k)
    eta_e = eta - eta_d
    eta_e[2] = heading_error
    s, ds = _shape(kind, eta_e, w, p)
    v_d = eta_d_dot - k * s
    v_e = eta_dot - v_d
    v_d_dot = eta_d_ddot - k * ds * (eta_dot - eta_d_dot)
    psi = eta[2]
    g = (
        earth_coriolis_matrix(params, psi, v_d, reading) @ v_d
        + theta_hat
        - _shape(kind, kp * eta_e, w, p)[0]
        - _shape(kind, kq * v_e, w, p)[0]
        + earth_mass_matrix(params, psi) @ v_d_dot
    )
    tau_c = rotation_matrix(psi).T @ g
    scale = max(1.0, np.abs(g).max())
    np.testing.assert_allclose(out[:3], tau_c, rtol=1e-7, atol=1e-7 * scale)
    np.testing.assert_allclose(out[3:], v_e, rtol=1e-9, atol=1e-9)


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_lands_in_one_turn(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    turns = (a - w) / (2 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-9)


# ---------------------------------------------------------------------------
# the engine against the NumPy baseline, far from the defaults
# ---------------------------------------------------------------------------

# fal exponent and three different linear zones, a moving start and headings 1-2 turns off
_BETA = 0.3
_DELTA = (0.05, 0.2, 0.6)
_ETA0 = np.array(
    [
        [-10.0, 46.0, math.radians(1.0) + 2 * math.pi],
        [-15.0, 40.0, math.radians(-20.0) - 4 * math.pi],
        [-20.0, 60.0, math.radians(30.0) + 2 * math.pi],
    ]
)
_NU0 = np.array([[0.8, 0.3, 0.1], [-0.4, -0.25, -0.15], [0.5, 0.4, 0.2]])
_W0 = 2.5


def _gains():
    """lambda_i = delta_i^(1 - beta) (3 w0, 3 w0^2, w0^3): the bandwidth poles per equation."""
    base = (3 * _W0, 3 * _W0**2, _W0**3)
    return tuple(d ** (1.0 - _BETA) * b for d, b in zip(_DELTA, base, strict=True))


_FAR_CASES = [("literal", "kinematic", "SC-ESO"), ("hard-clip", "full", "HGO")]
_FAR_CASES += [("literal", "kinematic", "ESO")]


@pytest.fixture(scope="module")
def far_engine():
    opts = SimulationOptions(dt=0.01, t_end=8.0, record_interval=0.01)
    out = {}
    for baseline, cbar, scheme in _FAR_CASES:
        scen = shoal.paper_scenario(baseline=baseline, cbar=cbar, options=opts)
        (run,) = [r for r in scen.runs() if r.label == scheme]
        if isinstance(run.observer, ESO):
            run = replace(run, observer=ESO(_gains(), _BETA, _DELTA))
        run = replace(run, eta0=_ETA0, nu0=_NU0)
        out[baseline, cbar, scheme] = (run, simulate(run, opts))
    return out


@pytest.mark.parametrize(("baseline", "cbar", "scheme"), _FAR_CASES)
def test_matches_numpy_baseline_far_from_defaults(
    numpy_baseline, far_engine, baseline, cbar, scheme
):
    run, res = far_engine[baseline, cbar, scheme]
    assert not res.diverged.any()
    ref = numpy_baseline.simulate_paper_numpy(
        {"SC-ESO": "sc-eso", "ESO": "eso", "HGO": "hgo"}[scheme],
        dt=0.01,
        t_end=8.0,
        limits=PAPER_TAU_MAX,
        baseline=baseline,
        cbar=cbar,
        eso_gains=_gains(),
        eso_beta=_BETA,
        eso_delta=_DELTA,
        eta0=_ETA0,
        nu0=_NU0,
    )
    for name in numpy_baseline.RECORD_KEYS:
        ours = res.channel(name)[0]
        theirs = ref[name]
        err = np.abs(ours - theirs).max() / max(1.0, np.abs(theirs).max())
        assert err < 1e-9, name
    # far from the defaults indeed: headings off by turns, errors in fal's three zones
    assert np.abs(res.channel("eta")[0, :, :, 2]).max() > 2 * math.pi
    assert np.abs(ref["eta_e"][:, :, 2]).max() <= math.pi
    assert np.abs(res.channel("nu")[0, 0]).min() > 0.05


# ---------------------------------------------------------------------------
# every divergence criterion on its own, through the public engine
# ---------------------------------------------------------------------------


def _one_vessel(eta0, nu0, observer=None):
    scen = shoal.paper_scenario(options=SimulationOptions(dt=0.01, t_end=1.0))
    run = scen.runs()[0]
    run = replace(
        run,
        nominal=run.nominal[:1],
        plant=run.plant[:1],
        eta0=np.array([eta0], dtype=float),
        nu0=np.array([nu0], dtype=float),
        offsets=run.offsets[:1],
        disturbance=run.disturbance[:1],
        tau_max=run.tau_max[:1],
        tau_min=run.tau_min[:1],
    )
    return run if observer is None else replace(run, observer=observer)


# each: (initial pose, initial velocity, criteria); the first is healthy, each other one
# trips exactly one criterion with its own quantity (the others are far off)
_LOOSE = {"max_speed": 50.0, "max_yaw_rate": 20.0, "max_position_error": 1e4}
_TRIPS = {
    "surge": ([-10.0, 46.0, 0.0], [1.0, 0.0, 0.0], {"max_speed": 0.9}),
    "sway": ([-10.0, 46.0, 0.0], [0.0, 1.0, 0.0], {"max_speed": 0.9}),
    "yaw rate": ([-10.0, 46.0, 0.0], [0.0, 0.0, 0.5], {"max_yaw_rate": 0.4}),
    "x error": ([-70.0, 50.0, 0.0], [0.0, 0.0, 0.0], {"max_position_error": 60.0}),
    "y error": ([0.0, -20.0, 0.0], [0.0, 0.0, 0.0], {"max_position_error": 60.0}),
    "observer": ([-10.0, 46.0, 0.0], [0.0, 0.0, 0.0], {"max_observer_state": 45.0}),
}


@pytest.mark.parametrize("what", list(_TRIPS))
def test_each_runaway_criterion_trips_on_its_own(what):
    eta0, nu0, tight = _TRIPS[what]
    run = _one_vessel(eta0, nu0)
    healthy = simulate(
        run, SimulationOptions(dt=0.01, t_end=1.0, divergence=DivergenceCriteria(**_LOOSE))
    )
    assert healthy.status.tolist() == [0], what
    crit = DivergenceCriteria(**{**_LOOSE, **tight})
    res = simulate(run, SimulationOptions(dt=0.01, t_end=1.0, divergence=crit))
    assert res.status.tolist() == [2], what  # runaway
    assert res.failure.shape == (1, 9)  # t, vessel, eta, nu, status
    f = res.failure[0]
    assert f[0] == 0.0 and f[1] == 0 and f[8] == 2  # at the start, vessel 1, runaway
    np.testing.assert_array_equal(f[2:5], eta0)
    np.testing.assert_array_equal(f[5:8], nu0)
    eta = ", ".join(f"{x:.4g}" for x in eta0)
    nu = ", ".join(f"{x:.4g}" for x in nu0)
    assert res.failure_message(0) == (
        f"run 0 (SC-ESO) diverged at t = 0.00 s: runaway state in vessel 1, "
        f"eta = [{eta}], nu = [{nu}]"
    )
    assert np.all(np.isnan(res.records[0]))


def test_runaway_later_in_the_run_by_sway_alone():
    # a start moving sideways at 0.6 m/s, the surge below 0.3 m/s throughout: only a
    # check of |v| can trip at 0.5 m/s, and it does so before the sway has decayed
    run = _one_vessel([-10.0, 46.0, 0.0], [0.0, 0.6, 0.0])
    opts = SimulationOptions(dt=0.01, t_end=3.0, record_interval=0.01)
    free = simulate(run, opts)
    nu = free.channel("nu")[0, :, 0]
    assert np.abs(nu[:, 0]).max() < 0.5 and np.abs(nu[:, 1]).max() > 0.55
    crit = DivergenceCriteria(max_speed=0.59)
    res = simulate(run, replace(opts, divergence=crit))
    assert res.status.tolist() == [2]
    first = np.flatnonzero(np.abs(nu[:, 1]) > 0.59)
    t_expected = free.time[first[0]] if first.size else None
    assert t_expected is not None and res.failure[0, 0] == pytest.approx(t_expected, abs=1e-9)


def test_non_finite_state_is_reported_as_such():
    # an ESO with absurd gains overflows; no runaway criterion can trip first
    run = _one_vessel([-10.0, 46.0, 0.0], [0.0, 0.0, 0.0], observer=ESO((1e300,) * 3))
    never = DivergenceCriteria(*[math.inf] * 4)
    res = simulate(run, SimulationOptions(dt=0.01, t_end=1.0, divergence=never))
    assert res.status.tolist() == [1]
    assert "non-finite state in vessel 1" in res.failure_message(0)


def test_two_vessels_least_distance_and_wall_time():
    import time

    from shoal.report.metrics import metrics_table

    run = _one_vessel([-10.0, 46.0, 0.0], [0.0, 0.0, 0.0])
    scen = shoal.paper_scenario()
    two = scen.runs()[0]
    run = replace(
        run,
        nominal=two.nominal[:2],
        plant=two.plant[:2],
        eta0=two.eta0[:2],
        nu0=two.nu0[:2],
        offsets=two.offsets[:2],
        disturbance=two.disturbance[:2],
        tau_max=two.tau_max[:2],
        tau_min=two.tau_min[:2],
    )
    opts = SimulationOptions(dt=0.01, t_end=5.0, record_interval=0.01)
    t0 = time.perf_counter()
    res = simulate(run, opts)
    elapsed = time.perf_counter() - t0
    assert 0 < res.wall_time <= elapsed
    xy = res.channel("eta")[0, :, :, 0:2]
    least = np.hypot(*(xy[:, 1] - xy[:, 0]).T).min()
    table = metrics_table(res)
    assert table["min_distance"].tolist() == pytest.approx([least, least], rel=1e-12)
