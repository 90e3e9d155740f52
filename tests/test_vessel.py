"""The vessel model (Eq. 1-3): rotation, earth-frame matrices, property (b), compiled kernels.

References: docs/reading-of-the-paper.md#vessel and #cbar, the identity dR/dt = R S(r), and the
kinematic relation eta_dot = R nu, from which the earth-frame form of Eq. 3
follows. The compiled scalar kernels are checked against the NumPy matrices.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shoal.model.vessel import (
    CYBERSHIP2_FU2021,
    MODEL_SIZE,
    CbarReading,
    VesselParameters,
    cbar_mul,
    coriolis_matrix,
    damping_matrix,
    earth_coriolis_matrix,
    earth_mass_matrix,
    earth_mass_matrix_dot,
    m_inv_mul,
    mass_matrix,
    mbar_dot_mul,
    mbar_inv_mul,
    mbar_mul,
    model_vector,
    rigid_body_forces,
    rotation_matrix,
    yaw_skew,
)

angles = st.floats(-4 * math.pi, 4 * math.pi)
rates = st.floats(-3.0, 3.0)
vec3 = st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3).map(np.array)
READINGS = [CbarReading.KINEMATIC, CbarReading.FULL]


@st.composite
def vessel_params(draw, symmetric=False):
    """Random physically valid parameters; m23 != m32 unless ``symmetric``."""
    m11, m22, m33 = (draw(st.floats(0.5, 100.0)) for _ in range(3))
    m23 = draw(st.floats(-0.9, 0.9)) * math.sqrt(m22 * m33)
    m32 = m23 if symmetric else draw(st.floats(-0.9, 0.9)) * math.sqrt(m22 * m33)
    d = [draw(st.floats(-10.0, 10.0)) for _ in range(5)]
    return VesselParameters(m11, m22, m33, m23, m32, *d)


def rel_close(a, b, scale, rtol=1e-12):
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * max(scale, 1.0))


# ---------------------------------------------------------------------------
# Rotation and skew
# ---------------------------------------------------------------------------


@given(angles)
def test_rotation_orthogonal_det_one(psi):
    R = rotation_matrix(psi)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    # body x axis points along the heading (north-east-down: x north, y east)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [math.cos(psi), math.sin(psi), 0.0])


@given(angles, rates)
def test_rotation_derivative_is_R_S(psi, r):
    h = 1e-6
    dR = (rotation_matrix(psi + r * h) - rotation_matrix(psi - r * h)) / (2 * h)
    np.testing.assert_allclose(dR, rotation_matrix(psi) @ yaw_skew(r), atol=1e-8)


@given(rates)
def test_yaw_skew_is_skew(r):
    S = yaw_skew(r)
    np.testing.assert_array_equal(S, -S.T)
    np.testing.assert_array_equal(S @ [1.0, 2.0, 3.0], [-2 * r, r, 0.0])


# ---------------------------------------------------------------------------
# Earth-frame matrices
# ---------------------------------------------------------------------------


@given(angles)
def test_mbar_symmetric_positive_definite(psi):
    Mbar = earth_mass_matrix(CYBERSHIP2_FU2021, psi)
    np.testing.assert_allclose(Mbar, Mbar.T, atol=1e-13)
    eig = np.linalg.eigvalsh(Mbar)
    assert eig.min() > 0
    # the spectrum is that of M (a similarity transform)
    np.testing.assert_allclose(
        np.sort(eig), np.sort(np.linalg.eigvalsh(mass_matrix(CYBERSHIP2_FU2021))), rtol=1e-12
    )


@given(vessel_params(symmetric=True), angles)
def test_mbar_spd_random_symmetric_vessels(p, psi):
    Mbar = earth_mass_matrix(p, psi)
    np.testing.assert_allclose(Mbar, Mbar.T, atol=1e-12 * np.abs(Mbar).max())
    assert np.linalg.eigvalsh(Mbar).min() > 0


@given(vessel_params(), angles, rates)
def test_mbar_dot_is_time_derivative(p, psi, r):
    # d/dt Mbar(psi(t)) with psi_dot = r, by central difference
    h = 1e-6
    fd = (earth_mass_matrix(p, psi + r * h) - earth_mass_matrix(p, psi - r * h)) / (2 * h)
    scale = np.abs(mass_matrix(p)).max() * max(abs(r), 1.0)
    np.testing.assert_allclose(earth_mass_matrix_dot(p, psi, r), fd, atol=1e-7 * scale)


@pytest.mark.parametrize("reading", READINGS)
@given(p=vessel_params(symmetric=True), psi=angles, eta_dot=vec3, x=vec3)
def test_property_b_skew_symmetry(reading, p, psi, eta_dot, x):
    """x^T (Mbar_dot - 2 Cbar(psi, eta_dot)) x = 0, Mbar_dot at r = eta_dot[2] (M symmetric)."""
    r = eta_dot[2]
    A = earth_mass_matrix_dot(p, psi, r) - 2 * earth_coriolis_matrix(p, psi, eta_dot, reading)
    scale = np.abs(mass_matrix(p)).max() * (np.abs(eta_dot).max() + 1.0)
    np.testing.assert_allclose(A + A.T, 0.0, atol=1e-12 * scale)
    assert abs(x @ A @ x) <= 1e-12 * scale * (x @ x + 1.0)


@pytest.mark.parametrize("reading", READINGS)
@given(p=vessel_params(), psi=angles, nu=vec3, nu_dot=vec3)
def test_earth_frame_form_of_eq3(reading, p, psi, nu, nu_dot):
    """R (M nu_dot [+ C(nu) nu]) = Mbar eta_ddot + Cbar(psi, eta_dot) eta_dot.

    With eta_dot = R nu and eta_ddot = R S(r) nu + R nu_dot (from dR/dt = R S(r)); the
    bracket is present in the FULL reading only (docs/reading-of-the-paper.md#cbar).
    """
    R = rotation_matrix(psi)
    M = mass_matrix(p)
    eta_dot = R @ nu
    eta_ddot = R @ yaw_skew(nu[2]) @ nu + R @ nu_dot
    lhs = R @ (M @ nu_dot)
    if reading is CbarReading.FULL:
        lhs = lhs + R @ (coriolis_matrix(p, nu) @ nu)
    rhs = (
        earth_mass_matrix(p, psi) @ eta_ddot
        + earth_coriolis_matrix(p, psi, eta_dot, reading) @ eta_dot
    )
    rel_close(lhs, rhs, np.abs(M).max() * 200)


def test_coriolis_and_damping_as_printed():
    p = CYBERSHIP2_FU2021
    u, v = 0.7, -0.3
    np.testing.assert_array_equal(
        coriolis_matrix(p, np.array([u, v, 0.1])),
        [[0, 0, -33.8 * v], [0, 0, 25.8 * u], [33.8 * v, -25.8 * u, 0]],
    )
    np.testing.assert_array_equal(
        damping_matrix(p), [[0.72, 0, 0], [0, 0.8896, 7.25], [0, 0.0313, 1.9]]
    )
    np.testing.assert_array_equal(
        mass_matrix(p), [[25.8, 0, 0], [0, 33.8, 1.0115], [0, 1.0115, 2.76]]
    )


# ---------------------------------------------------------------------------
# Compiled scalar kernels vs the matrix forms
# ---------------------------------------------------------------------------


def _cs(psi):
    return math.cos(psi), math.sin(psi)


@pytest.mark.parametrize("reading", READINGS)
@given(p=vessel_params(), psi=angles, x=vec3, y=vec3)
def test_kernels_match_matrices(reading, p, psi, x, y):
    m = model_vector(p, reading)
    assert m.shape == (MODEL_SIZE,)
    c, s = _cs(psi)
    M = mass_matrix(p)
    scale = np.abs(M).max() * 100
    Mbar = earth_mass_matrix(p, psi)
    rel_close(mbar_mul(m, c, s, *y), Mbar @ y, scale)
    inv_scale = np.abs(np.linalg.inv(M)).max() * 100
    rel_close(mbar_inv_mul(m, c, s, *y), np.linalg.solve(Mbar, y), inv_scale, rtol=1e-10)
    rel_close(cbar_mul(m, c, s, *x, *y), earth_coriolis_matrix(p, psi, x, reading) @ y, scale * 10)
    r = x[2]
    rel_close(mbar_dot_mul(m, c, s, r, *y), earth_mass_matrix_dot(p, psi, r) @ y, scale * 10)
    D = damping_matrix(p)
    rel_close(
        rigid_body_forces(m, *y), coriolis_matrix(p, y) @ y + D @ y, (scale + np.abs(D).max()) * 10
    )
    rel_close(m_inv_mul(m, *y), np.linalg.solve(M, y), inv_scale, rtol=1e-10)


def test_model_vector_layout():
    p = CYBERSHIP2_FU2021
    m = model_vector(p, CbarReading.FULL)
    np.testing.assert_array_equal(
        m[:10], [25.8, 33.8, 2.76, 1.0115, 1.0115, 0.72, 0.8896, 1.9, 7.25, 0.0313]
    )
    Minv = np.linalg.inv(mass_matrix(p))
    np.testing.assert_allclose(
        m[10:15], [Minv[0, 0], Minv[1, 1], Minv[1, 2], Minv[2, 1], Minv[2, 2]], rtol=1e-14
    )
    assert m[15] == 1.0
    assert model_vector(p)[15] == 0.0


# ---------------------------------------------------------------------------
# VesselParameters
# ---------------------------------------------------------------------------

_GOOD = CYBERSHIP2_FU2021.coefficients()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("m11", -25.8),
        ("m22", 0.0),
        ("m33", -1.0),
        ("m11", math.nan),
        ("m22", math.inf),
        ("d11", math.nan),
        ("d23", math.inf),
        ("m23", math.nan),
        ("d32", -math.inf),
    ],
)
def test_parameter_validation_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        VesselParameters(**{**_GOOD, field: value})


def test_parameter_validation_singular_mass_matrix():
    with pytest.raises(ValueError, match="m23"):
        VesselParameters(**{**_GOOD, "m23": 10.0, "m32": 10.0})


def test_parameters_coefficients_round_trip():
    p = VesselParameters(**_GOOD, source="x")
    assert p.coefficients() == _GOOD
    assert p == VesselParameters(**p.coefficients(), source="x")


@given(st.floats(0.01, 100.0))
def test_scaled(factor):
    p = CYBERSHIP2_FU2021.scaled(factor)
    assert isinstance(p, VesselParameters)
    for name, value in _GOOD.items():
        assert getattr(p, name) == pytest.approx(value * factor, rel=1e-15)
    assert CYBERSHIP2_FU2021.source in p.source
    # the original is untouched
    assert CYBERSHIP2_FU2021.coefficients() == _GOOD


def test_scaled_paper_plant():
    p = CYBERSHIP2_FU2021.scaled(1.05)
    assert p.m11 == pytest.approx(27.09)
    assert p.d23 == pytest.approx(7.6125)


@pytest.mark.parametrize("factor", [0.0, -1.0, math.nan])
def test_scaled_rejects_invalid_factor(factor):
    with pytest.raises(ValueError, match="m11"):
        CYBERSHIP2_FU2021.scaled(factor)
