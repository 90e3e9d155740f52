"""Virtual-leader paths (Eq. 35) and the formation reference (Eq. 4, 13-14).

See docs/reading-of-the-paper.md#leader-heading.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from shoal.guidance.formation import desired_trajectory
from shoal.guidance.path import Arc, Line, Path, circle, paper_u_path, straight_line
from shoal.model.vessel import rotation_matrix, yaw_skew

PI = math.pi
U_PATH = paper_u_path()
ZIGZAG = Path(
    start=(2.0, -3.0, 0.4),
    segments=(
        Line(10.0),
        Arc(5.0, PI / 2),
        Line(7.0),
        Arc(3.0, -PI),
        Arc(8.0, PI / 3),
        Line(4.0),
    ),
    speed=1.7,
)
PATHS = {
    "straight": straight_line(start=(5.0, -2.0, 0.7), length=100.0, speed=1.3),
    "circle": circle(center=(3.0, 4.0), radius=12.0, turns=1.5, speed=0.8),
    "u": U_PATH,
    "zigzag": ZIGZAG,
}


def joint_times(path):
    s = np.cumsum([0.0] + [seg.length for seg in path.segments])
    return s / path.speed


def eq35(t):
    """Eq. 35 typed out, with the continuous heading.

    See docs/reading-of-the-paper.md#leader-heading.
    """
    if t < 40 * PI:
        return (t, 50.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    if t < 60 * PI:
        s, c = math.sin(0.05 * t), math.cos(0.05 * t)
        return (
            (40 * PI + 20 * s, 30 + 20 * c, -0.05 * (t - 40 * PI)),
            (c, -s, -0.05),
            (-0.05 * s, -0.05 * c, 0.0),
        )
    return (100 * PI - t, 10.0, -PI), (-1.0, 0.0, 0.0), (0.0, 0.0, 0.0)


@given(st.floats(0.0, 100 * PI))
def test_u_path_is_eq35(t):
    eta, eta_dot, eta_ddot = U_PATH.evaluate(t)
    e, ed, edd = eq35(t)
    np.testing.assert_allclose(eta, e, atol=1e-9)
    np.testing.assert_allclose(eta_dot, ed, atol=1e-12)
    np.testing.assert_allclose(eta_ddot, edd, atol=1e-12)


def test_u_path_landmarks():
    assert U_PATH.duration == pytest.approx(100 * PI)
    for t, (x, y, psi) in {
        0.0: (0.0, 50.0, 0.0),
        40 * PI: (40 * PI, 50.0, 0.0),
        50 * PI: (40 * PI + 20.0, 30.0, -PI / 2),
        60 * PI: (40 * PI, 10.0, -PI),
        100 * PI: (0.0, 10.0, -PI),
    }.items():
        np.testing.assert_allclose(U_PATH.evaluate(t)[0], (x, y, psi), atol=1e-9)
    # continuous heading: never a jump of pi mid-turn (docs/reading-of-the-paper.md#leader-heading)
    t = np.linspace(0, 100 * PI, 20001)
    psi = U_PATH.evaluate(t)[0][:, 2]
    assert np.abs(np.diff(psi)).max() < 0.05 * (t[1] - t[0]) * 1.001
    assert psi.max() <= 1e-12 and psi.min() >= -PI - 1e-12


def test_u_path_extends_last_segments():
    # past the end the last line continues west; before 0 the first line extends
    eta, eta_dot, _ = U_PATH.evaluate(100 * PI + 10)
    np.testing.assert_allclose(eta, (-10.0, 10.0, -PI), atol=1e-9)
    np.testing.assert_allclose(eta_dot, (-1.0, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(U_PATH.evaluate(-5.0)[0], (-5.0, 50.0, 0.0), atol=1e-12)


def test_evaluate_shapes():
    eta, eta_dot, eta_ddot = U_PATH.evaluate(3.0)
    assert eta.shape == eta_dot.shape == eta_ddot.shape == (3,)
    eta, _, _ = U_PATH.evaluate(np.zeros((4, 2)))
    assert eta.shape == (4, 2, 3)


@pytest.mark.parametrize("name", list(PATHS))
@given(frac=st.floats(0.0, 1.0))
def test_derivatives_match_finite_differences(name, frac):
    path = PATHS[name]
    t = frac * path.duration
    h = 1e-4
    assume(np.abs(joint_times(path) - t).min() > 3 * h)
    eta, eta_dot, eta_ddot = path.evaluate(t)
    e_p, d_p, _ = path.evaluate(t + h)
    e_m, d_m, _ = path.evaluate(t - h)
    # central differences: error h^2/6 |f'''| (|f'''| <= U^3 kappa^2 ~ 0.5) plus rounding
    # eps |f| / h (|f| ~ 300 m): both far below 1e-6
    np.testing.assert_allclose((e_p - e_m) / (2 * h), eta_dot, atol=1e-6)
    np.testing.assert_allclose((d_p - d_m) / (2 * h), eta_ddot, atol=1e-6)
    # the leader moves at constant speed along its heading; r_t = U kappa, r_t_dot = 0
    U = path.speed
    np.testing.assert_allclose(
        eta_dot[:2], U * np.array([math.cos(eta[2]), math.sin(eta[2])]), atol=1e-12
    )
    assert eta_ddot[2] == 0.0


@pytest.mark.parametrize("name", list(PATHS))
def test_continuity_at_joints(name):
    path = PATHS[name]
    for tj in joint_times(path)[1:-1]:
        before = path.evaluate(tj - 1e-9)
        after = path.evaluate(tj + 1e-9)
        at = path.evaluate(tj)
        np.testing.assert_allclose(before[0], after[0], atol=1e-7)
        np.testing.assert_allclose(before[0], at[0], atol=1e-7)
        # heading continuous => velocity continuous
        np.testing.assert_allclose(before[1][:2], after[1][:2], atol=1e-7)


def test_zigzag_positions_integrate_velocity():
    # position = start + integral of the velocity (trapezoid on a fine grid)
    t = np.linspace(0.0, ZIGZAG.duration, 200001)
    eta, eta_dot, _ = ZIGZAG.evaluate(t)
    dt = t[1] - t[0]
    pos = np.array(ZIGZAG.start[:2]) + np.vstack(
        [np.zeros(2), np.cumsum(0.5 * (eta_dot[1:, :2] + eta_dot[:-1, :2]) * dt, axis=0)]
    )
    np.testing.assert_allclose(eta[:, :2], pos, atol=1e-6)
    # final heading is the sum of the turns
    assert eta[-1, 2] == pytest.approx(0.4 + PI / 2 - PI + PI / 3, abs=1e-12)


def test_circle_geometry():
    c = circle(center=(3.0, 4.0), radius=12.0, turns=1.0, speed=0.8)
    t = np.linspace(0.0, c.duration, 101)
    eta, _, eta_ddot = c.evaluate(t)
    np.testing.assert_allclose(np.hypot(eta[:, 0] - 3.0, eta[:, 1] - 4.0), 12.0, atol=1e-9)
    np.testing.assert_allclose(eta[0], (3.0, -8.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(eta[-1, :2], (3.0, -8.0), atol=1e-9)
    # centripetal acceleration U^2 / R towards the centre
    np.testing.assert_allclose(np.hypot(eta_ddot[:, 0], eta_ddot[:, 1]), 0.64 / 12.0, rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"start": (0, 0, 0), "segments": ()}, "at least one segment"),
        ({"start": (0, 0), "segments": (Line(1.0),)}, "three finite"),
        ({"start": (0, math.nan, 0), "segments": (Line(1.0),)}, "three finite"),
        ({"start": (0, 0, 0), "segments": (Line(0.0),)}, "length"),
        ({"start": (0, 0, 0), "segments": (Line(-2.0),)}, "length"),
        ({"start": (0, 0, 0), "segments": (Arc(0.0, 1.0),)}, "radius"),
        ({"start": (0, 0, 0), "segments": (Arc(-3.0, 1.0),)}, "radius"),
        ({"start": (0, 0, 0), "segments": (Arc(3.0, 0.0),)}, "angle"),
        ({"start": (0, 0, 0), "segments": (Arc(3.0, math.inf),)}, "angle"),
        ({"start": (0, 0, 0), "segments": (Line(1.0),), "speed": 0.0}, "speed"),
        ({"start": (0, 0, 0), "segments": (Line(1.0),), "speed": -1.0}, "speed"),
    ],
)
def test_path_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Path(**kwargs)


def test_path_rejects_unknown_segment():
    with pytest.raises(TypeError, match=r"segments\[1\]"):
        Path(start=(0, 0, 0), segments=(Line(1.0), (1.0, 2.0)))


# ---------------------------------------------------------------------------
# Formation reference
# ---------------------------------------------------------------------------

EPS_OFFSET = np.array([1.5, -4.0, 0.2])


@pytest.mark.parametrize("name", ["circle", "zigzag"])
@given(frac=st.floats(0.0, 1.0))
def test_desired_trajectory_derivatives(name, frac):
    path = PATHS[name]
    t = frac * path.duration
    h = 1e-4
    assume(np.abs(joint_times(path) - t).min() > 3 * h)
    d, d_dot, d_ddot = desired_trajectory(path, EPS_OFFSET, [t - h, t, t + h])
    np.testing.assert_allclose((d[2] - d[0]) / (2 * h), d_dot[1], atol=1e-6)
    np.testing.assert_allclose((d_dot[2] - d_dot[0]) / (2 * h), d_ddot[1], atol=1e-6)


@given(st.floats(0.0, 100 * PI))
def test_desired_pose_is_leader_plus_rotated_offset(t):
    eta_t, eta_t_dot, eta_t_ddot = U_PATH.evaluate(t)
    d, d_dot, d_ddot = desired_trajectory(U_PATH, EPS_OFFSET, t)
    R = rotation_matrix(eta_t[2])
    S = yaw_skew(eta_t_dot[2])
    np.testing.assert_allclose(d[0], eta_t + R @ EPS_OFFSET, atol=1e-10)
    np.testing.assert_allclose(d_dot[0], eta_t_dot + R @ S @ EPS_OFFSET, atol=1e-12)
    np.testing.assert_allclose(
        d_ddot[0], eta_t_ddot + R @ (S @ S + yaw_skew(eta_t_ddot[2])) @ EPS_OFFSET, atol=1e-12
    )


def test_zero_offset_follows_leader():
    t = np.linspace(0, 100 * PI, 50)
    for a, b in zip(desired_trajectory(U_PATH, np.zeros(3), t), U_PATH.evaluate(t), strict=True):
        np.testing.assert_array_equal(a, b)


@given(
    st.lists(st.floats(-50.0, 50.0), min_size=9, max_size=9),
    st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3),
)
def test_desired_state_kernel_with_turn_acceleration(leader, eps):
    # paths have r_t_dot = 0; the kernel's S(r_t_dot) term is checked on a synthetic leader
    # state laid out as leader_state writes it (eta_t, eta_t_dot, eta_t_ddot, then any
    # extra slots, which must be cos psi_t and sin psi_t when present)
    from shoal.guidance.formation import desired_state
    from shoal.guidance.path import LEADER_SIZE

    lead = np.zeros(LEADER_SIZE)
    lead[:9] = leader
    if LEADER_SIZE >= 11:
        lead[9], lead[10] = math.cos(leader[2]), math.sin(leader[2])
    eps = np.array(eps)
    out = np.empty(9)
    desired_state(lead, eps, out)
    R = rotation_matrix(leader[2])
    S = yaw_skew(leader[5])
    np.testing.assert_allclose(out[0:3], lead[0:3] + R @ eps, atol=1e-12)
    np.testing.assert_allclose(out[3:6], lead[3:6] + R @ S @ eps, atol=1e-10)
    np.testing.assert_allclose(
        out[6:9], lead[6:9] + R @ (S @ S + yaw_skew(leader[8])) @ eps, atol=1e-8
    )


def test_leader_state_layout():
    # the kernel writes eta_t, eta_t_dot, eta_t_ddot (and cos/sin psi_t) at time t
    from shoal.guidance.path import LEADER_SIZE, leader_state

    table = ZIGZAG.table()
    out = np.full(LEADER_SIZE, np.nan)
    leader_state(table, table.shape[0], ZIGZAG.speed, 3.0, out)
    eta, eta_dot, eta_ddot = ZIGZAG.evaluate(3.0)
    np.testing.assert_array_equal(out[:9], np.concatenate([eta, eta_dot, eta_ddot]))
    if LEADER_SIZE >= 11:
        np.testing.assert_allclose(out[9:11], [math.cos(eta[2]), math.sin(eta[2])], atol=1e-15)
