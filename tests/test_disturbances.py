"""Model uncertainty tau_g and disturbance tau_d (Eq. 36-37).

See docs/reading-of-the-paper.md#plant-scale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shoal.model.disturbances import (
    DIST_SIZE,
    MONOMIALS,
    NO_DISTURBANCE,
    PAPER_DISTURBANCE,
    DisturbanceModel,
    net_disturbance,
)

speeds = st.floats(-3.0, 3.0)
times = st.floats(0.0, 1000.0)


def tau_g_eq36(u, v, r):
    return np.array([v**3 + 0.01 * u, u * r + 0.02 * u, u * r + 0.2 * r**2])


def tau_d_eq37(u, v, r, t):
    return np.array(
        [
            v**3 + 0.51 * u + 0.09 * math.cos(0.5 * t) + 0.06 * math.sin(0.5 * t),
            u * r + 0.62 * u + 0.09 * math.sin(0.5 * t),
            0.4 * u * r + 0.15 * v**2 + 0.04 * math.sin(0.5 * t),
        ]
    )


@given(speeds, speeds, speeds, times)
def test_paper_tau_g_is_eq36(u, v, r, t):
    np.testing.assert_allclose(
        PAPER_DISTURBANCE.tau_g(np.array([u, v, r])), tau_g_eq36(u, v, r), rtol=1e-14, atol=1e-14
    )


@given(speeds, speeds, speeds, times)
def test_paper_tau_d_is_eq37(u, v, r, t):
    np.testing.assert_allclose(
        PAPER_DISTURBANCE.tau_d(np.array([u, v, r]), t),
        tau_d_eq37(u, v, r, t),
        rtol=1e-13,
        atol=1e-13,
    )


@given(speeds, speeds, speeds, times)
def test_net_disturbance_kernel_paper(u, v, r, t):
    vec = PAPER_DISTURBANCE.vector()
    assert vec.shape == (DIST_SIZE,)
    got = np.array(net_disturbance(vec, u, v, r, t))
    np.testing.assert_allclose(got, tau_d_eq37(u, v, r, t) - tau_g_eq36(u, v, r), atol=1e-12)


@st.composite
def disturbance_models(draw):
    coef = st.floats(-2.0, 2.0)
    g = np.array([[draw(coef) for _ in MONOMIALS] for _ in range(3)])
    d = np.array([[draw(coef) for _ in MONOMIALS] for _ in range(3)])
    # a few distinct frequencies, shared between channels in random order, to exercise the
    # kernel's reuse of sin/cos between terms of equal frequency
    freqs = [0.0, 0.5, 0.5, 1.3, 2.0]
    amp = np.array([[draw(coef) for _ in range(2)] for _ in range(3)])
    om = np.array([[draw(st.sampled_from(freqs)) for _ in range(2)] for _ in range(3)])
    ph = np.array([[draw(st.floats(-math.pi, math.pi)) for _ in range(2)] for _ in range(3)])
    return DisturbanceModel(g, d, amp, om, ph)


@given(disturbance_models(), speeds, speeds, speeds, times)
def test_net_disturbance_kernel_general(model, u, v, r, t):
    nu = np.array([u, v, r])
    phi = [u, v, r, u * u, v * v, r * r, u * v, u * r, v * r, u**3, v**3, r**3]
    expected = np.zeros(3)
    for j in range(3):
        expected[j] = sum((model.d[j, k] - model.g[j, k]) * phi[k] for k in range(12))
        for l_ in range(2):
            expected[j] += model.sine_amplitude[j, l_] * math.sin(
                model.sine_omega[j, l_] * t + model.sine_phase[j, l_]
            )
    np.testing.assert_allclose(model.tau_d(nu, t) - model.tau_g(nu), expected, atol=1e-11)
    got = np.array(net_disturbance(model.vector(), u, v, r, t))
    np.testing.assert_allclose(got, expected, atol=1e-11)


def test_constant_force_via_zero_frequency_sine():
    # A sin(0 t + pi/2) = A: the way the ESO test builds a constant body-frame force
    model = DisturbanceModel.from_terms(sines={0: [(0.3, 0.0, math.pi / 2)]})
    for t in (0.0, 7.5, 1e3):
        np.testing.assert_allclose(
            net_disturbance(model.vector(), 0.4, -0.2, 0.1, t), (0.3, 0.0, 0.0), atol=1e-16
        )


def test_no_disturbance_is_zero():
    assert net_disturbance(NO_DISTURBANCE.vector(), 1.0, -2.0, 0.5, 3.0) == (0.0, 0.0, 0.0)


def test_from_terms_validation():
    with pytest.raises(ValueError, match="unknown monomial"):
        DisturbanceModel.from_terms(g={(0, "w^2"): 1.0})
    with pytest.raises(ValueError, match="at most"):
        DisturbanceModel.from_terms(sines={0: [(1, 1, 0)] * 3})
    with pytest.raises(ValueError, match="shape"):
        DisturbanceModel(g=np.zeros((3, 11)))
    with pytest.raises(ValueError, match="finite"):
        DisturbanceModel(sine_phase=np.full((3, 2), np.nan))


def test_model_arrays_are_read_only():
    with pytest.raises(ValueError):
        PAPER_DISTURBANCE.g[0, 0] = 5.0


@given(disturbance_models(), speeds, speeds, speeds, times)
def test_velocity_and_time_parts_sum_to_net(model, u, v, r, t):
    # the engine splits tau_d - tau_g into a velocity part and a time part
    from shoal.model.disturbances import time_disturbance, velocity_disturbance

    nu = np.array([u, v, r])
    vec = model.vector()
    vel = np.array(velocity_disturbance(vec, u, v, r))
    tim = np.empty(3)
    time_disturbance(vec, t, tim)
    np.testing.assert_allclose(
        vel,
        (model.d - model.g)
        @ np.array([u, v, r, u * u, v * v, r * r, u * v, u * r, v * r, u**3, v**3, r**3]),
        atol=1e-11,
    )
    np.testing.assert_allclose(vel + tim, model.tau_d(nu, t) - model.tau_g(nu), atol=1e-11)
