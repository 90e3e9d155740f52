"""The lane kernel: the backstepping closed loop for several vessels in lock-step (SIMD).

The general engine (:mod:`shoal.engine.kernel`) advances one vessel at a time with scalar
code. Vessels of an uncoupled scheme are independent given the leader, so a batch is
embarrassingly parallel over (run, vessel) pairs. This kernel advances :data:`W` of them in
lock-step: a *lane* is one vessel of one run, and a *block* is W lanes that share the time
grid and therefore the leader's state and the disturbance's sines of time. One RK4 stage of
the whole loop (leader -> formation -> measurement -> observer estimate -> backstepping with
the saturation function -> actuator clip -> plant -> observer derivative) is one loop over
the W lanes of a block, written so that LLVM vectorises it:

- every per-lane value lives in one flat work buffer per block, row-major (quantity, lane),
  W a compile-time constant, so that all accesses are at constant distances;
- the saturation kinds, fal, the clip, the observer kind and the divergence check are
  branch-free (abs, min, max, copysign and selects: each lane computes every variant and
  keeps its own); no lane leaves early: a lane that fails the check is flagged with its
  step and state and its block goes on;
- the sine and cosine of each lane's heading are libm's, as in the engine.

It is the same arithmetic as the engine's, operation for operation and in the same order
(:mod:`shoal.control.observers` ``_eso_*``, ``_hgo_*``, ``_none_*``,
:mod:`shoal.control.controllers` ``_backstepping``, :mod:`shoal.control.saturation`,
:mod:`shoal.model.vessel`, :mod:`shoal.model.disturbances`, :mod:`shoal.guidance.formation`,
:mod:`shoal.engine.kernel`), with no fast-math, so it gives the engine's numbers bit for
bit: metrics, records, divergence (time, vessel, state). ``tests/test_lanes.py`` checks that
on the paper's four schemes, perturbed batches, every saturation kind and observer, both
Cbar readings, sampled-data control and diverging runs.

What it covers (:func:`lane_reason` says why a run is not covered, and
:func:`shoal.engine.simulation.simulate` then takes the general engine): the built-in
:class:`~shoal.control.observers.ESO` (beta = 0.5), :class:`~shoal.control.observers.HGO`
and :class:`~shoal.control.observers.NoObserver` with the built-in
:class:`~shoal.control.controllers.Backstepping` (any saturation kind, gains, Cbar reading),
continuous or sampled-data control, the paper's world (no conditions), a virtual-leader
formation (not cooperative), and plants with the paper's C(nu) and linear damping. Blocks
hold lanes of runs with the same leader path and the same disturbance frequencies.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange, types

from shoal.control.controllers import Backstepping, _backstepping
from shoal.control.observers import (
    _ESO_KERNELS,
    _HGO_KERNELS,
    _NONE_KERNELS,
    ESO,
    HGO,
    NoObserver,
)
from shoal.engine.jit import kernel
from shoal.engine.options import (
    _S_CTRL,
    _S_DT,
    _S_EST,
    _S_FORM,
    _S_LOST,
    _S_MAXOBS,
    _S_MAXPOS,
    _S_MAXSPEED,
    _S_MAXYAW,
    _S_NSTEPS,
    _S_REC,
    _S_TRANS,
    N_METRICS,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_RUNAWAY,
)
from shoal.guidance.path import LEADER_SIZE, leader_state
from shoal.model.disturbances import DIST_NET, DIST_SINE, N_MONO, N_SINE
from shoal.model.vessel import (
    CBAR,
    D11,
    D22,
    D23,
    D32,
    D33,
    EXTENDED,
    I11,
    I22,
    I23,
    I32,
    I33,
    M11,
    M22,
    M23,
    M32,
    M33,
)

__all__ = [
    "W", "lane_reason", "LanePack", "pack_lanes", "advance_lanes", "simulate_lanes", "lanes_ready",
]  # fmt: skip

W = 4
"""Lanes per block: four doubles fill a 256-bit (AVX2) vector register."""

# ---------------------------------------------------------------------------
# A block's work buffer: rows of W lanes
# ---------------------------------------------------------------------------

NX = 15  # per lane: eta (3), nu (3), z1, z2, z3 (the ESO's, 3 each)
R_X = 0  # the state
R_K1, R_K2, R_K3, R_K4 = 15, 30, 45, 60  # the RK4 stages' derivatives
R_ZERO = 75  # 15 rows of zeros: the "previous stage" of the first stage
R_OUT = 90  # the first stage's values (O_* below)
O_REF, O_E, O_VE, O_TC, O_TAU, O_TH = 0, 3, 6, 9, 12, 15  # eta_d, eta_e, v_e, tau_c, tau, theta_hat
O_C, O_S = 18, 19  # cos psi, sin psi
N_OUT = 20
R_ACC = R_OUT + N_OUT  # the accumulators (METRIC_FIELDS), min_distance (25) unused here
R_FAIL = R_ACC + N_METRICS  # step of the first failed check (-1: none), status, eta, nu
N_FAIL = 8
R_DEAD = R_FAIL + N_FAIL  # 1.0 once the lane (or its run) has stopped
R_HELD = R_DEAD + 1  # sampled control: the values held between samples (H_* below)
H_MEAS, H_TH, H_COUT, H_TAU = 0, 8, 11, 17  # meas (8), theta_hat, output (6), tau
N_HELD = 20
R_PRM = R_HELD + N_HELD  # the lane's parameters (P_* below)
S_LEAD, S_TSIN = 0, 12  # the time-only terms (time_table): the leader (11), sin and cos (12)
N_TIME = 24
P_EPS = 0  # formation offset (3)
P_MP11, P_MP22, P_DP11, P_DP22, P_DP23, P_DP32, P_DP33 = range(3, 10)  # plant M, D
P_IP11, P_IP22, P_IP23, P_IP32, P_IP33 = range(10, 15)  # plant M^-1
P_MN11, P_MN22, P_MN23, P_MN32, P_MN33 = range(15, 20)  # nominal M
P_IN11, P_IN22, P_IN23, P_IN32, P_IN33 = range(20, 25)  # nominal M^-1
P_CBAR = 25  # 1.0: the full Cbar reading
P_NET = 26  # Dc - G, per channel, per monomial (36)
P_SINE = P_NET + 3 * N_MONO  # A cos(phase), A sin(phase) per channel and term (12)
P_LO = P_SINE + 3 * N_SINE * 2  # tau_min (3)
P_HI = P_LO + 3  # tau_max (3)
P_OKIND = P_HI + 3  # the observer: 0 the ESO, 1 the HGO, 2 none (OBS_* below)
P_OBS = P_OKIND + 1  # ESO: l1, l2, l3, d1, d2, d3, d1^(beta-1), d2^(beta-1), d3^(beta-1); HGO: Y
P_CTRL = P_OBS + 9  # backstepping's parameter vector (kind, w, p, Kp, Kq, K, 1/(p-w))
N_CTRL = 19
N_PRM = P_CTRL + N_CTRL
N_ROWS = R_PRM + N_PRM

OBS_ESO, OBS_HGO, OBS_NONE = 0.0, 1.0, 2.0
_TWO_PI = 2.0 * math.pi
if N_SINE != 2:  # _time_terms_of reads two terms per channel
    raise ImportError(f"the lane kernel is written for 2 sine terms per channel, not {N_SINE}")

_BLOCKS = types.float64[:, ::1]
ADVANCE_SIGNATURE = types.void(
    types.int64,  # n0: first step of this call
    types.int64,  # n1: one past the last
    _BLOCKS,  # work (n_blocks, N_ROWS * W)
    types.float64[::1],  # settings (SimulationOptions.settings_vector)
    types.float64[:, :, ::1],  # tt (n1 - n0, 3, N_TIME): the time-only terms (time_table)
    types.int64[::1],  # lane_run: each lane's run (-1: padding)
    types.int64[::1],  # lane_vessel
    types.float64[:, :, :, ::1],  # records (R, n_rec, V, 27)
    types.float64[:, :, ::1],  # xy (lanes, steps of the call, 2): positions
)


# ---------------------------------------------------------------------------
# Which runs it covers
# ---------------------------------------------------------------------------


def observer_kind(obs) -> float | None:
    """OBS_ESO, OBS_HGO or OBS_NONE for the built-in observers (their own kernels), else None."""
    ok = tuple(obs.kernels())
    if len(ok) > 3 and ok[3] is not None:  # a discrete update
        return None
    for cls, kernels, kind in ((ESO, _ESO_KERNELS, OBS_ESO), (HGO, _HGO_KERNELS, OBS_HGO),
                               (NoObserver, _NONE_KERNELS, OBS_NONE)):  # fmt: skip
        if isinstance(obs, cls) and ok[:3] == tuple(kernels)[:3]:
            return kind
    return None


def lane_reason(run, options) -> str:
    """Why the lane kernel does not cover ``run`` under ``options`` ('' if it does)."""
    obs, ctrl = run.observer, run.controller
    kind = observer_kind(obs)
    if kind is None:
        return f"its observer is {type(obs).__name__}, not the built-in ESO, HGO or none"
    if kind == OBS_ESO and obs.beta != 0.5:
        return f"its ESO has beta = {obs.beta:g} (the lane kernel has fal for beta = 0.5)"
    if not (isinstance(ctrl, Backstepping) and ctrl.kernel() is _backstepping):
        return f"its controller is {type(ctrl).__name__}, not the built-in Backstepping"
    if getattr(ctrl, "coupled", False):
        return "its controller is coupled"
    if run.conditions is not None:
        return "it has conditions (sea, sensors or actuators)"
    if run.cooperative:
        return "it is cooperative (a formation law over a network, or avoidance)"
    from shoal.model.vessel import model_vector

    for v, p in enumerate(run.plant):
        if model_vector(p, run.cbar)[EXTENDED] != 0.0:
            return f"vessel {v + 1}'s plant has the full C(nu) or nonlinear damping"
    if frequencies(run) is None:
        return "its vessels' disturbances have one sine term at different frequencies"
    return ""


# ---------------------------------------------------------------------------
# The closed loop for W lanes
# ---------------------------------------------------------------------------


@kernel
def _sat_fast(kind, e, w, p, ipw):
    """(S(e), S'(e)) of saturation.saturate_fast, branch-free over the kinds."""
    a = abs(e)
    q = (a - w) * ipw
    root = math.sqrt(1.0 + q * q) if q < 1e150 else q
    rs = 1.0 / root
    sc = math.copysign(min(w + (p - w) * (q * rs), p), e)
    inside = a <= w
    s_sc = e if inside else sc
    d_sc = 1.0 if inside else rs * rs * rs
    s_cl = p if e > p else (-p if e < -p else e)
    d_cl = 0.0 if (e > p or e < -p) else 1.0
    s = s_sc if kind == 1.0 else (s_cl if kind == 2.0 else e)
    d = d_sc if kind == 1.0 else (d_cl if kind == 2.0 else 1.0)
    return s, d


@kernel
def _sat_value(kind, e, w, p, ipw):
    """S(e) of saturation.saturate_value, branch-free over the kinds."""
    a = abs(e)
    q = (a - w) * ipw
    root = math.sqrt(1.0 + q * q) if q < 1e150 else q
    sc = math.copysign(min(w + (p - w) * (q / root), p), e)
    s_sc = e if a <= w else sc
    s_cl = min(max(e, -p), p)
    return s_sc if kind == 1.0 else (s_cl if kind == 2.0 else e)


@kernel
def _velocity_terms(wk, j, ch, ph0, ph1, ph2, ph3, ph4, ph5, ph6, ph7, ph8, ph9, ph10, ph11):
    """Channel ch of the velocity part of tau_d - tau_g (disturbances.velocity_disturbance):
    the 12 monomials in order."""
    q = R_PRM + P_NET + ch * N_MONO
    acc = 0.0
    acc += wk[(q + 0) * W + j] * ph0
    acc += wk[(q + 1) * W + j] * ph1
    acc += wk[(q + 2) * W + j] * ph2
    acc += wk[(q + 3) * W + j] * ph3
    acc += wk[(q + 4) * W + j] * ph4
    acc += wk[(q + 5) * W + j] * ph5
    acc += wk[(q + 6) * W + j] * ph6
    acc += wk[(q + 7) * W + j] * ph7
    acc += wk[(q + 8) * W + j] * ph8
    acc += wk[(q + 9) * W + j] * ph9
    acc += wk[(q + 10) * W + j] * ph10
    acc += wk[(q + 11) * W + j] * ph11
    return acc


@kernel
def _time_terms_of(wk, j, ch, sw0, cw0, sw1, cw1):
    """Channel ch of the sinusoids of tau_d (disturbances.time_disturbance), its two terms'
    sin and cos of omega t given."""
    q = R_PRM + P_SINE + ch * N_SINE * 2
    acc = 0.0
    acc += wk[q * W + j] * sw0 + wk[(q + 1) * W + j] * cw0
    acc += wk[(q + 2) * W + j] * sw1 + wk[(q + 3) * W + j] * cw1
    return acc


@kernel
def _hoist(lead, tsin):
    """The leader's state (11) and the sines of time (12) as tuples: read once per stage,
    outside the lane loop (loads from an array the loop writes would keep LLVM from
    vectorising it)."""
    ld = (lead[0], lead[1], lead[2], lead[3], lead[4], lead[5], lead[6], lead[7], lead[8],
          lead[9], lead[10])  # fmt: skip
    ts = (tsin[0], tsin[1], tsin[2], tsin[3], tsin[4], tsin[5], tsin[6], tsin[7], tsin[8],
          tsin[9], tsin[10], tsin[11])  # fmt: skip
    return ld, ts


@kernel
def _mbar_mul(m11, m22, m23, m32, m33, c, s, y0, y1, y2):
    """Mbar(psi) y = R M R^T y (vessel.mbar_mul)."""
    b0 = c * y0 + s * y1
    b1 = -s * y0 + c * y1
    f0 = m11 * b0
    f1 = m22 * b1 + m23 * y2
    f2 = m32 * b1 + m33 * y2
    return c * f0 - s * f1, s * f0 + c * f1, f2


@kernel
def _reference(wk, j, lead):
    """eta_d, eta_d_dot, eta_d_ddot of lane j (formation.desired_state) from the leader."""
    lr = lead[5]
    lrd = lead[8]
    lc = lead[9]
    ls = lead[10]
    ex = wk[(R_PRM + P_EPS) * W + j]
    ey = wk[(R_PRM + P_EPS + 1) * W + j]
    rf0 = lead[0] + lc * ex - ls * ey
    rf1 = lead[1] + ls * ex + lc * ey
    rf2 = lead[2] + wk[(R_PRM + P_EPS + 2) * W + j]
    a0 = -lr * ey
    a1 = lr * ex
    rf3 = lead[3] + lc * a0 - ls * a1
    rf4 = lead[4] + ls * a0 + lc * a1
    b0 = -lr * lr * ex - lrd * ey
    b1 = -lr * lr * ey + lrd * ex
    rf6 = lead[6] + lc * b0 - ls * b1
    rf7 = lead[7] + ls * b0 + lc * b1
    return rf0, rf1, rf2, rf3, rf4, lr, rf6, rf7, lrd


@kernel
def _wrap(d):
    """d wrapped to [-pi, pi) (controllers.wrap_angle)."""
    return d - _TWO_PI * math.floor((d + math.pi) / _TWO_PI)


@kernel(inline="always")
def _command(wk, j, ld, x, y, psi, r, c, s, ed0, ed1, z10, z11, z12, z30, z31, z32):
    """The loop from the measurement to the actuator for lane j: theta_hat (observers.
    _eso_estimate, _hgo_estimate, _none_estimate), the backstepping command (controllers.
    _backstepping) and the clip (Eq. 38). Returns eta_d (3), eta_e (3), v_e (3), tau_c (3),
    tau (3), theta_hat (3)."""
    m11 = wk[(R_PRM + P_MN11) * W + j]
    m22 = wk[(R_PRM + P_MN22) * W + j]
    m23 = wk[(R_PRM + P_MN23) * W + j]
    m32 = wk[(R_PRM + P_MN32) * W + j]
    m33 = wk[(R_PRM + P_MN33) * W + j]
    full = wk[(R_PRM + P_CBAR) * W + j] > 0.5
    rf0, rf1, rf2, rf3, rf4, rf5, rf6, rf7, rf8 = _reference(wk, j, ld)
    # theta_hat = -Mbar z3 (vessel.mbar_mul)
    yb0 = c * z30 + s * z31
    yb1 = -s * z30 + c * z31
    f0 = m11 * yb0
    f1 = m22 * yb1 + m23 * z32
    f2 = m32 * yb1 + m33 * z32
    th0 = -(c * f0 - s * f1)
    th1 = -(s * f0 + c * f1)
    th2 = -f2
    okind = wk[(R_PRM + P_OKIND) * W + j]
    if okind != OBS_ESO:  # a select: theta_hat = xi - Y Mbar eta_dot (HGO), or 0
        yg = wk[(R_PRM + P_OBS) * W + j]
        a0, a1, a2 = _mbar_mul(m11, m22, m23, m32, m33, c, s, ed0, ed1, r)
        hgo = okind == OBS_HGO
        th0 = z10 - yg * a0 if hgo else 0.0
        th1 = z11 - yg * a1 if hgo else 0.0
        th2 = z12 - yg * a2 if hgo else 0.0
    q = R_PRM + P_CTRL  # kind, w (3), p (3), Kp (3), Kq (3), K (3), 1 / (p - w) (3)
    kind = wk[q * W + j]
    w0 = wk[(q + 1) * W + j]
    w1 = wk[(q + 2) * W + j]
    w2 = wk[(q + 3) * W + j]
    p0 = wk[(q + 4) * W + j]
    p1 = wk[(q + 5) * W + j]
    p2 = wk[(q + 6) * W + j]
    K0 = wk[(q + 13) * W + j]
    K1 = wk[(q + 14) * W + j]
    K2 = wk[(q + 15) * W + j]
    ip0 = wk[(q + 16) * W + j]
    ip1 = wk[(q + 17) * W + j]
    ip2 = wk[(q + 18) * W + j]
    e0 = x - rf0
    e1 = y - rf1
    e2 = _wrap(psi - rf2)
    s0, ds0 = _sat_fast(kind, e0, w0, p0, ip0)
    s1, ds1 = _sat_fast(kind, e1, w1, p1, ip1)
    s2, ds2 = _sat_fast(kind, e2, w2, p2, ip2)
    vd0 = rf3 - K0 * s0
    vd1 = rf4 - K1 * s1
    vd2 = rf5 - K2 * s2
    ve0 = ed0 - vd0
    ve1 = ed1 - vd1
    ve2 = r - vd2
    vdd0 = rf6 - K0 * ds0 * (ed0 - rf3)
    vdd1 = rf7 - K1 * ds1 * (ed1 - rf4)
    vdd2 = rf8 - K2 * ds2 * (r - rf5)
    # Cbar(v_d) v_d (vessel.cbar_mul)
    yb0 = c * vd0 + s * vd1
    yb1 = -s * vd0 + c * vd1
    sy0 = -vd2 * yb1
    sy1 = vd2 * yb0
    f0 = -m11 * sy0
    f1 = -m22 * sy1
    f2 = -m32 * sy1
    f0 = f0 + -m22 * yb1 * vd2 if full else f0
    f1 = f1 + m11 * yb0 * vd2 if full else f1
    f2 = f2 + (m22 * yb1 * yb0 - m11 * yb0 * yb1) if full else f2
    cb0 = c * f0 - s * f1
    cb1 = s * f0 + c * f1
    cb2 = f2
    # Mbar v_d_dot
    yb0 = c * vdd0 + s * vdd1
    yb1 = -s * vdd0 + c * vdd1
    f0 = m11 * yb0
    f1 = m22 * yb1 + m23 * vdd2
    mb2 = m32 * yb1 + m33 * vdd2
    mb0 = c * f0 - s * f1
    mb1 = s * f0 + c * f1
    g0 = cb0 + th0 - _sat_value(kind, wk[(q + 7) * W + j] * e0, w0, p0, ip0)
    g0 = g0 - _sat_value(kind, wk[(q + 10) * W + j] * ve0, w0, p0, ip0) + mb0
    g1 = cb1 + th1 - _sat_value(kind, wk[(q + 8) * W + j] * e1, w1, p1, ip1)
    g1 = g1 - _sat_value(kind, wk[(q + 11) * W + j] * ve1, w1, p1, ip1) + mb1
    g2 = cb2 + th2 - _sat_value(kind, wk[(q + 9) * W + j] * e2, w2, p2, ip2)
    g2 = g2 - _sat_value(kind, wk[(q + 12) * W + j] * ve2, w2, p2, ip2) + mb2
    tc0 = c * g0 + s * g1
    tc1 = -s * g0 + c * g1
    tc2 = g2
    ta0 = min(max(tc0, wk[(R_PRM + P_LO) * W + j]), wk[(R_PRM + P_HI) * W + j])
    ta1 = min(max(tc1, wk[(R_PRM + P_LO + 1) * W + j]), wk[(R_PRM + P_HI + 1) * W + j])
    ta2 = min(max(tc2, wk[(R_PRM + P_LO + 2) * W + j]), wk[(R_PRM + P_HI + 2) * W + j])
    return (rf0, rf1, rf2, e0, e1, e2, ve0, ve1, ve2, tc0, tc1, tc2, ta0, ta1, ta2,
            th0, th1, th2)  # fmt: skip


@kernel(inline="always")
def _plant_rates(wk, j, u, v, r, ta0, ta1, ta2, ts):
    """nu_dot of lane j's plant (kernel._plant): M_p nu_dot = tau + tau_d - tau_g - C(nu) nu
    - D nu, with the velocity and time terms of tau_d - tau_g."""
    ph3 = u * u
    ph4 = v * v
    ph5 = r * r
    ph6 = u * v
    ph7 = u * r
    ph8 = v * r
    ph9 = u * u * u
    ph10 = v * v * v
    ph11 = r * r * r
    dd0 = _velocity_terms(wk, j, 0, u, v, r, ph3, ph4, ph5, ph6, ph7, ph8, ph9, ph10, ph11)
    dd1 = _velocity_terms(wk, j, 1, u, v, r, ph3, ph4, ph5, ph6, ph7, ph8, ph9, ph10, ph11)
    dd2 = _velocity_terms(wk, j, 2, u, v, r, ph3, ph4, ph5, ph6, ph7, ph8, ph9, ph10, ph11)
    td0 = _time_terms_of(wk, j, 0, ts[0], ts[1], ts[2], ts[3])
    td1 = _time_terms_of(wk, j, 1, ts[4], ts[5], ts[6], ts[7])
    td2 = _time_terms_of(wk, j, 2, ts[8], ts[9], ts[10], ts[11])
    mp11 = wk[(R_PRM + P_MP11) * W + j]
    mp22 = wk[(R_PRM + P_MP22) * W + j]
    cd0 = -mp22 * v * r + wk[(R_PRM + P_DP11) * W + j] * u
    cd1 = mp11 * u * r + wk[(R_PRM + P_DP22) * W + j] * v + wk[(R_PRM + P_DP23) * W + j] * r
    cd2 = (mp22 - mp11) * u * v + wk[(R_PRM + P_DP32) * W + j] * v
    cd2 = cd2 + wk[(R_PRM + P_DP33) * W + j] * r
    F0 = ta0 + dd0 + td0 - cd0
    F1 = ta1 + dd1 + td1 - cd1
    F2 = ta2 + dd2 + td2 - cd2
    a0 = wk[(R_PRM + P_IP11) * W + j] * F0
    a1 = wk[(R_PRM + P_IP22) * W + j] * F1 + wk[(R_PRM + P_IP23) * W + j] * F2
    a2 = wk[(R_PRM + P_IP32) * W + j] * F1 + wk[(R_PRM + P_IP33) * W + j] * F2
    return a0, a1, a2


@kernel(inline="always")
def _observer_rates(wk, j, kout, z10, z11, z12, z20, z21, z22, z30, z31, z32, m0, m1, m2, c,
                    s, ed0, ed1, r, ta0, ta1, ta2):  # fmt: skip
    """The observer's state derivative for lane j into rows kout + 6 .. kout + 14, for the
    measurement (m0, m1, m2, eta_dot = (ed0, ed1, r), c, s) and the force ta: the ESO's
    (observers._eso_derivative: G + B tau = Mbar^-1 (R tau - Cbar(eta_dot) eta_dot), fal
    for the three deltas), the HGO's (three states) or none; both are computed and the lane's
    observer selects (the loop stays branch-free)."""
    m11 = wk[(R_PRM + P_MN11) * W + j]
    m22 = wk[(R_PRM + P_MN22) * W + j]
    m32 = wk[(R_PRM + P_MN32) * W + j]
    full = wk[(R_PRM + P_CBAR) * W + j] > 0.5
    eb0 = c * ed0 + s * ed1
    eb1 = -s * ed0 + c * ed1
    sy0 = -r * eb1
    sy1 = r * eb0
    f0 = -m11 * sy0
    f1 = -m22 * sy1
    f2 = -m32 * sy1
    f0 = f0 + -m22 * eb1 * r if full else f0
    f1 = f1 + m11 * eb0 * r if full else f1
    f2 = f2 + (m22 * eb1 * eb0 - m11 * eb0 * eb1) if full else f2
    cc0 = c * f0 - s * f1
    cc1 = s * f0 + c * f1
    rt0 = c * ta0 - s * ta1
    rt1 = s * ta0 + c * ta1
    q0 = rt0 - cc0
    q1 = rt1 - cc1
    q2 = ta2 - f2
    yb0 = c * q0 + s * q1
    yb1 = -s * q0 + c * q1
    f0 = wk[(R_PRM + P_IN11) * W + j] * yb0
    f1 = wk[(R_PRM + P_IN22) * W + j] * yb1 + wk[(R_PRM + P_IN23) * W + j] * q2
    gb2 = wk[(R_PRM + P_IN32) * W + j] * yb1 + wk[(R_PRM + P_IN33) * W + j] * q2
    gb0 = c * f0 - s * f1
    gb1 = s * f0 + c * f1
    q = R_PRM + P_OBS  # l1, l2, l3, d1, d2, d3, d1^(beta-1), d2^(beta-1), d3^(beta-1)
    l1 = wk[q * W + j]
    l2 = wk[(q + 1) * W + j]
    l3 = wk[(q + 2) * W + j]
    dl1 = wk[(q + 3) * W + j]
    dl2 = wk[(q + 4) * W + j]
    dl3 = wk[(q + 5) * W + j]
    fl1 = wk[(q + 6) * W + j]
    fl2 = wk[(q + 7) * W + j]
    fl3 = wk[(q + 8) * W + j]
    dmin = min(dl1, min(dl2, dl3))
    # fal(z1 - eta) for the three deltas, sharing |e|^(1/2)
    o0 = z10 - m0
    o1 = z11 - m1
    o2 = z12 - m2
    a0 = abs(o0)
    a1 = abs(o1)
    a2 = abs(o2)
    big0 = math.copysign(math.sqrt(a0), o0) if a0 > dmin else 0.0
    big1 = math.copysign(math.sqrt(a1), o1) if a1 > dmin else 0.0
    big2 = math.copysign(math.sqrt(a2), o2) if a2 > dmin else 0.0
    # the HGO (observers._hgo_derivative), xi in rows 6..8: a = Mbar eta_dot, md = Mbar_dot
    # eta_dot (vessel.mbar_dot_mul), xi_dot = -Y (xi - Y a) + Y (R tau - Cbar eta_dot + md)
    m23 = wk[(R_PRM + P_MN23) * W + j]
    m33 = wk[(R_PRM + P_MN33) * W + j]
    yg = wk[q * W + j]
    h0, h1, h2 = _mbar_mul(m11, m22, m23, m32, m33, c, s, ed0, ed1, r)
    mb0 = m11 * eb0
    mb1 = m22 * eb1 + m23 * r
    t0 = -r * mb1 - m11 * sy0
    t1 = r * mb0 - m22 * sy1
    md0 = c * t0 - s * t1
    md1 = s * t0 + c * t1
    md2 = -m32 * sy1
    x0 = -yg * (z10 - yg * h0) + yg * (rt0 - cc0 + md0)
    x1 = -yg * (z11 - yg * h1) + yg * (rt1 - cc1 + md1)
    x2 = -yg * (z12 - yg * h2) + yg * (ta2 - f2 + md2)
    okind = wk[(R_PRM + P_OKIND) * W + j]
    eso = okind == OBS_ESO
    hgo = okind == OBS_HGO
    wk[(kout + 6) * W + j] = (z20 - l1 * (big0 if a0 > dl1 else o0 * fl1)) if eso else (
        x0 if hgo else 0.0)  # fmt: skip
    wk[(kout + 7) * W + j] = (z21 - l1 * (big1 if a1 > dl1 else o1 * fl1)) if eso else (
        x1 if hgo else 0.0)  # fmt: skip
    wk[(kout + 8) * W + j] = (z22 - l1 * (big2 if a2 > dl1 else o2 * fl1)) if eso else (
        x2 if hgo else 0.0)  # fmt: skip
    wk[(kout + 9) * W + j] = (z30 + gb0 - l2 * (big0 if a0 > dl2 else o0 * fl2)) if eso else 0.0
    wk[(kout + 10) * W + j] = (z31 + gb1 - l2 * (big1 if a1 > dl2 else o1 * fl2)) if eso else 0.0
    wk[(kout + 11) * W + j] = (z32 + gb2 - l2 * (big2 if a2 > dl2 else o2 * fl2)) if eso else 0.0
    wk[(kout + 12) * W + j] = (-l3 * (big0 if a0 > dl3 else o0 * fl3)) if eso else 0.0
    wk[(kout + 13) * W + j] = (-l3 * (big1 if a1 > dl3 else o1 * fl3)) if eso else 0.0
    wk[(kout + 14) * W + j] = (-l3 * (big2 if a2 > dl3 else o2 * fl3)) if eso else 0.0


@kernel(inline="always")
def _write_out(wk, j, rf0, rf1, rf2, e0, e1, e2, ve0, ve1, ve2, tc0, tc1, tc2, ta0, ta1, ta2,
               th0, th1, th2, c, s):  # fmt: skip
    """The loop's values of lane j at a stage (rows R_OUT)."""
    o = R_OUT
    wk[(o + O_REF) * W + j] = rf0
    wk[(o + O_REF + 1) * W + j] = rf1
    wk[(o + O_REF + 2) * W + j] = rf2
    wk[(o + O_E) * W + j] = e0
    wk[(o + O_E + 1) * W + j] = e1
    wk[(o + O_E + 2) * W + j] = e2
    wk[(o + O_VE) * W + j] = ve0
    wk[(o + O_VE + 1) * W + j] = ve1
    wk[(o + O_VE + 2) * W + j] = ve2
    wk[(o + O_TC) * W + j] = tc0
    wk[(o + O_TC + 1) * W + j] = tc1
    wk[(o + O_TC + 2) * W + j] = tc2
    wk[(o + O_TAU) * W + j] = ta0
    wk[(o + O_TAU + 1) * W + j] = ta1
    wk[(o + O_TAU + 2) * W + j] = ta2
    wk[(o + O_TH) * W + j] = th0
    wk[(o + O_TH + 1) * W + j] = th1
    wk[(o + O_TH + 2) * W + j] = th2
    wk[(o + O_C) * W + j] = c
    wk[(o + O_S) * W + j] = s


@kernel
def _stage(wk, lead, tsin, kin, h, kout):
    """One RK4 stage of continuous control for the block's W lanes (kernel._vessel_rhs): the
    derivative at X + h K_in into K_out, and the loop's values (rows R_OUT) at that state,
    at the time of ``lead`` (the leader's state) and ``tsin`` (sin and cos of omega t per
    disturbance term)."""
    ld, ts = _hoist(lead, tsin)
    for j in range(W):  # the lane loop (vectorised)
        x = wk[(R_X + 0) * W + j] + h * wk[(kin + 0) * W + j]
        y = wk[(R_X + 1) * W + j] + h * wk[(kin + 1) * W + j]
        psi = wk[(R_X + 2) * W + j] + h * wk[(kin + 2) * W + j]
        u = wk[(R_X + 3) * W + j] + h * wk[(kin + 3) * W + j]
        v = wk[(R_X + 4) * W + j] + h * wk[(kin + 4) * W + j]
        r = wk[(R_X + 5) * W + j] + h * wk[(kin + 5) * W + j]
        z10 = wk[(R_X + 6) * W + j] + h * wk[(kin + 6) * W + j]
        z11 = wk[(R_X + 7) * W + j] + h * wk[(kin + 7) * W + j]
        z12 = wk[(R_X + 8) * W + j] + h * wk[(kin + 8) * W + j]
        z30 = wk[(R_X + 12) * W + j] + h * wk[(kin + 12) * W + j]
        z31 = wk[(R_X + 13) * W + j] + h * wk[(kin + 13) * W + j]
        z32 = wk[(R_X + 14) * W + j] + h * wk[(kin + 14) * W + j]
        # the measurement (kernel._sense): eta_dot = R(psi) nu
        c = math.cos(psi)
        s = math.sin(psi)
        ed0 = c * u - s * v
        ed1 = s * u + c * v
        rf0, rf1, rf2, e0, e1, e2, ve0, ve1, ve2, tc0, tc1, tc2, ta0, ta1, ta2, th0, th1, th2 = (
            _command(wk, j, ld, x, y, psi, r, c, s, ed0, ed1, z10, z11, z12, z30, z31, z32)
        )
        a0, a1, a2 = _plant_rates(wk, j, u, v, r, ta0, ta1, ta2, ts)
        wk[(kout + 0) * W + j] = ed0
        wk[(kout + 1) * W + j] = ed1
        wk[(kout + 2) * W + j] = r
        wk[(kout + 3) * W + j] = a0
        wk[(kout + 4) * W + j] = a1
        wk[(kout + 5) * W + j] = a2
        _observer_rates(wk, j, kout, z10, z11, z12,
                   wk[(R_X + 9) * W + j] + h * wk[(kin + 9) * W + j],
                   wk[(R_X + 10) * W + j] + h * wk[(kin + 10) * W + j],
                   wk[(R_X + 11) * W + j] + h * wk[(kin + 11) * W + j],
                   z30, z31, z32, x, y, psi, c, s, ed0, ed1, r, ta0, ta1, ta2)  # fmt: skip
        _write_out(wk, j, rf0, rf1, rf2, e0, e1, e2, ve0, ve1, ve2, tc0, tc1, tc2, ta0, ta1, ta2,
                   th0, th1, th2, c, s)  # fmt: skip


@kernel
def _sample(wk, lead, tsin):
    """Sampled control at a sample time (kernel._sample): at the step's state, the estimate,
    the command and the clip of each lane, held (rows R_HELD: meas, theta_hat, the
    controller's output, tau) until the next sample."""
    ld, _ = _hoist(lead, tsin)
    for j in range(W):
        x = wk[(R_X + 0) * W + j]
        y = wk[(R_X + 1) * W + j]
        psi = wk[(R_X + 2) * W + j]
        u = wk[(R_X + 3) * W + j]
        v = wk[(R_X + 4) * W + j]
        r = wk[(R_X + 5) * W + j]
        c = math.cos(psi)
        s = math.sin(psi)
        ed0 = c * u - s * v
        ed1 = s * u + c * v
        _, _, _, _, _, _, ve0, ve1, ve2, tc0, tc1, tc2, ta0, ta1, ta2, th0, th1, th2 = _command(
            wk, j, ld, x, y, psi, r, c, s, ed0, ed1, wk[(R_X + 6) * W + j],
            wk[(R_X + 7) * W + j], wk[(R_X + 8) * W + j], wk[(R_X + 12) * W + j],
            wk[(R_X + 13) * W + j], wk[(R_X + 14) * W + j],
        )  # fmt: skip
        hd = R_HELD
        wk[(hd + H_MEAS) * W + j] = x
        wk[(hd + H_MEAS + 1) * W + j] = y
        wk[(hd + H_MEAS + 2) * W + j] = psi
        wk[(hd + H_MEAS + 3) * W + j] = ed0
        wk[(hd + H_MEAS + 4) * W + j] = ed1
        wk[(hd + H_MEAS + 5) * W + j] = r
        wk[(hd + H_MEAS + 6) * W + j] = c
        wk[(hd + H_MEAS + 7) * W + j] = s
        wk[(hd + H_TH) * W + j] = th0
        wk[(hd + H_TH + 1) * W + j] = th1
        wk[(hd + H_TH + 2) * W + j] = th2
        wk[(hd + H_COUT) * W + j] = tc0
        wk[(hd + H_COUT + 1) * W + j] = tc1
        wk[(hd + H_COUT + 2) * W + j] = tc2
        wk[(hd + H_COUT + 3) * W + j] = ve0
        wk[(hd + H_COUT + 4) * W + j] = ve1
        wk[(hd + H_COUT + 5) * W + j] = ve2
        wk[(hd + H_TAU) * W + j] = ta0
        wk[(hd + H_TAU + 1) * W + j] = ta1
        wk[(hd + H_TAU + 2) * W + j] = ta2


@kernel
def _stage_held(wk, lead, tsin, kin, h, kout):
    """One RK4 stage of sampled control (kernel._vessel_rhs_held): the plant under the held
    force, the ESO under the held measurement and force; the loop's values (rows R_OUT) are
    the reference and error at this state and the held command, force and estimate."""
    hd = R_HELD
    ld, ts = _hoist(lead, tsin)
    for j in range(W):
        x = wk[(R_X + 0) * W + j] + h * wk[(kin + 0) * W + j]
        y = wk[(R_X + 1) * W + j] + h * wk[(kin + 1) * W + j]
        psi = wk[(R_X + 2) * W + j] + h * wk[(kin + 2) * W + j]
        u = wk[(R_X + 3) * W + j] + h * wk[(kin + 3) * W + j]
        v = wk[(R_X + 4) * W + j] + h * wk[(kin + 4) * W + j]
        r = wk[(R_X + 5) * W + j] + h * wk[(kin + 5) * W + j]
        c = math.cos(psi)
        s = math.sin(psi)
        ta0 = wk[(hd + H_TAU) * W + j]
        ta1 = wk[(hd + H_TAU + 1) * W + j]
        ta2 = wk[(hd + H_TAU + 2) * W + j]
        a0, a1, a2 = _plant_rates(wk, j, u, v, r, ta0, ta1, ta2, ts)
        wk[(kout + 0) * W + j] = c * u - s * v
        wk[(kout + 1) * W + j] = s * u + c * v
        wk[(kout + 2) * W + j] = r
        wk[(kout + 3) * W + j] = a0
        wk[(kout + 4) * W + j] = a1
        wk[(kout + 5) * W + j] = a2
        _observer_rates(wk, j, kout,
                   wk[(R_X + 6) * W + j] + h * wk[(kin + 6) * W + j],
                   wk[(R_X + 7) * W + j] + h * wk[(kin + 7) * W + j],
                   wk[(R_X + 8) * W + j] + h * wk[(kin + 8) * W + j],
                   wk[(R_X + 9) * W + j] + h * wk[(kin + 9) * W + j],
                   wk[(R_X + 10) * W + j] + h * wk[(kin + 10) * W + j],
                   wk[(R_X + 11) * W + j] + h * wk[(kin + 11) * W + j],
                   wk[(R_X + 12) * W + j] + h * wk[(kin + 12) * W + j],
                   wk[(R_X + 13) * W + j] + h * wk[(kin + 13) * W + j],
                   wk[(R_X + 14) * W + j] + h * wk[(kin + 14) * W + j],
                   wk[(hd + H_MEAS) * W + j], wk[(hd + H_MEAS + 1) * W + j],
                   wk[(hd + H_MEAS + 2) * W + j], wk[(hd + H_MEAS + 6) * W + j],
                   wk[(hd + H_MEAS + 7) * W + j], wk[(hd + H_MEAS + 3) * W + j],
                   wk[(hd + H_MEAS + 4) * W + j], wk[(hd + H_MEAS + 5) * W + j],
                   ta0, ta1, ta2)  # fmt: skip
        rf0, rf1, rf2, _, _, _, _, _, _ = _reference(wk, j, ld)
        _write_out(wk, j, rf0, rf1, rf2, x - rf0, y - rf1, _wrap(psi - rf2),
                   wk[(hd + H_COUT + 3) * W + j], wk[(hd + H_COUT + 4) * W + j],
                   wk[(hd + H_COUT + 5) * W + j], wk[(hd + H_COUT) * W + j],
                   wk[(hd + H_COUT + 1) * W + j], wk[(hd + H_COUT + 2) * W + j], ta0, ta1, ta2,
                   wk[(hd + H_TH) * W + j], wk[(hd + H_TH + 1) * W + j],
                   wk[(hd + H_TH + 2) * W + j], c, s)  # fmt: skip


@kernel
def _theta(wk, j):
    """theta = R tau - Mbar eta_ddot - Cbar(eta_dot) eta_dot at the first stage (kernel._outputs),
    eta_ddot = R (S(r) nu + nu_dot)."""
    o = R_OUT
    c = wk[(o + O_C) * W + j]
    s = wk[(o + O_S) * W + j]
    u = wk[(R_X + 3) * W + j]
    vv = wk[(R_X + 4) * W + j]
    r = wk[(R_X + 5) * W + j]
    a0 = wk[(R_K1 + 3) * W + j]
    a1 = wk[(R_K1 + 4) * W + j]
    a2 = wk[(R_K1 + 5) * W + j]
    ed0 = wk[(R_K1 + 0) * W + j]
    ed1 = wk[(R_K1 + 1) * W + j]
    m11 = wk[(R_PRM + P_MN11) * W + j]
    m22 = wk[(R_PRM + P_MN22) * W + j]
    m23 = wk[(R_PRM + P_MN23) * W + j]
    m32 = wk[(R_PRM + P_MN32) * W + j]
    m33 = wk[(R_PRM + P_MN33) * W + j]
    full = wk[(R_PRM + P_CBAR) * W + j] > 0.5
    b0 = -r * vv + a0
    b1 = r * u + a1
    e0 = c * b0 - s * b1
    e1 = s * b0 + c * b1
    yb0 = c * e0 + s * e1
    yb1 = -s * e0 + c * e1
    f0 = m11 * yb0
    f1 = m22 * yb1 + m23 * a2
    mb2 = m32 * yb1 + m33 * a2
    mb0 = c * f0 - s * f1
    mb1 = s * f0 + c * f1
    yb0 = c * ed0 + s * ed1
    yb1 = -s * ed0 + c * ed1
    sy0 = -r * yb1
    sy1 = r * yb0
    f0 = -m11 * sy0
    f1 = -m22 * sy1
    f2 = -m32 * sy1
    f0 = f0 + -m22 * yb1 * r if full else f0
    f1 = f1 + m11 * yb0 * r if full else f1
    f2 = f2 + (m22 * yb1 * yb0 - m11 * yb0 * yb1) if full else f2
    cb0 = c * f0 - s * f1
    cb1 = s * f0 + c * f1
    t0 = wk[(o + O_TAU) * W + j]
    t1 = wk[(o + O_TAU + 1) * W + j]
    t2 = wk[(o + O_TAU + 2) * W + j]
    return (c * t0 - s * t1 - mb0 - cb0, s * t0 + c * t1 - mb1 - cb1, t2 - mb2 - f2)


@kernel
def _add(wk, row, j, x, cond):
    """wk[row, j] += x where cond (a select, so that the lane loop stays branch-free)."""
    old = wk[row * W + j]
    wk[row * W + j] = old + x if cond else old


@kernel
def _put(wk, row, j, x, cond):
    """wk[row, j] = x where cond."""
    old = wk[row * W + j]
    wk[row * W + j] = x if cond else old


@kernel
def _check_accumulate(wk, settings, n, t, weight, lane0, lane_run, xy, n0):
    """At step n (time t): the engine's divergence check (kernel._check) of every live lane,
    its failure recorded (step, status, eta, nu) and the lane stopped; then the position for
    the fleet's distances and the accumulators (kernel._accumulate) of the live lanes."""
    maxspeed = settings[_S_MAXSPEED]
    maxyaw = settings[_S_MAXYAW]
    maxpos = settings[_S_MAXPOS]
    maxobs = settings[_S_MAXOBS]
    form = settings[_S_FORM]
    lost = settings[_S_LOST]
    trans = settings[_S_TRANS]
    dt = settings[_S_DT]
    after = t >= trans
    wa = (0.5 * dt if t - dt < trans else weight) if after else 0.0
    est_lim = settings[_S_EST]
    fn = float(n)
    for j in range(W):
        o = R_OUT
        ex = wk[(o + O_E) * W + j]
        ey = wk[(o + O_E + 1) * W + j]
        ep = wk[(o + O_E + 2) * W + j]
        finite = True
        for k in range(NX):
            finite = finite & (abs(wk[(R_X + k) * W + j]) < math.inf)
        runaway = (abs(wk[(R_X + 3) * W + j]) > maxspeed) | (abs(wk[(R_X + 4) * W + j]) > maxspeed)
        runaway = runaway | (abs(wk[(R_X + 5) * W + j]) > maxyaw)
        runaway = runaway | (abs(ex) > maxpos) | (abs(ey) > maxpos)
        for k in range(6, NX):
            runaway = runaway | (abs(wk[(R_X + k) * W + j]) > maxobs)
        live = wk[R_DEAD * W + j] < 0.5
        fails = live & ((not finite) | runaway)
        code = float(STATUS_NONFINITE) if not finite else float(STATUS_RUNAWAY)
        wk[R_FAIL * W + j] = fn if fails else wk[R_FAIL * W + j]
        wk[(R_FAIL + 1) * W + j] = code if fails else wk[(R_FAIL + 1) * W + j]
        for k in range(6):
            wk[(R_FAIL + 2 + k) * W + j] = (
                wk[(R_X + k) * W + j] if fails else wk[(R_FAIL + 2 + k) * W + j]
            )
        wk[R_DEAD * W + j] = 1.0 if fails else wk[R_DEAD * W + j]
    for j in range(W):  # the positions, for the fleet's distances (a scatter: its own loop)
        xy[lane0 + j, n - n0, 0] = wk[(R_X + 0) * W + j]
        xy[lane0 + j, n - n0, 1] = wk[(R_X + 1) * W + j]
    for j in range(W):  # branch-free: the values of a stopped lane are kept
        live = wk[R_DEAD * W + j] < 0.5
        o = R_OUT
        a = R_ACC
        ex = wk[(o + O_E) * W + j]
        ey = wk[(o + O_E + 1) * W + j]
        ep = wk[(o + O_E + 2) * W + j]
        v0 = wk[(o + O_VE) * W + j]
        v1 = wk[(o + O_VE + 1) * W + j]
        v2 = wk[(o + O_VE + 2) * W + j]
        ve = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        pos = math.sqrt(ex * ex + ey * ey)
        _add(wk, a + 0, j, weight * abs(ex), live)
        _add(wk, a + 1, j, weight * abs(ey), live)
        _add(wk, a + 2, j, weight * abs(ep), live)
        _add(wk, a + 3, j, weight * ve, live)
        _add(wk, a + 4, j, weight * ex * ex, live)
        _add(wk, a + 5, j, weight * ey * ey, live)
        _add(wk, a + 6, j, weight * ep * ep, live)
        _add(wk, a + 7, j, weight * ve * ve, live)
        _add(wk, a + 26, j, weight * pos, live)
        _put(wk, a + 17, j, t, live & (pos > form))
        formed = wk[(a + 29) * W + j]
        _put(wk, a + 29, j, t, live & (formed < 0.0) & (pos <= form))
        _put(wk, a + 30, j, t, live & (formed >= 0.0) & (wk[(a + 30) * W + j] < 0.0) & (pos > lost))
        for k in range(3):
            tj = wk[(o + O_TAU + k) * W + j]
            _put(wk, a + 8 + k, j, max(wk[(a + 8 + k) * W + j], abs(tj)), live)
            _add(wk, a + 11 + k, j, weight * abs(tj), live)
            tc = wk[(o + O_TC + k) * W + j]
            sat = (tc <= wk[(R_PRM + P_LO + k) * W + j]) | (tc >= wk[(R_PRM + P_HI + k) * W + j])
            _add(wk, a + 14 + k, j, weight, live & sat)
            _put(wk, a + 22 + k, j, max(wk[(a + 22 + k) * W + j], abs(tc)), live)
        th0, th1, th2 = _theta(wk, j)
        d0 = wk[(o + O_TH) * W + j] - th0
        d1 = wk[(o + O_TH + 1) * W + j] - th1
        d2 = wk[(o + O_TH + 2) * W + j] - th2
        est = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        _add(wk, a + 18, j, weight * est, live)
        _add(wk, a + 19, j, weight * est * est, live)
        late = live & after
        _put(wk, a + 20, j, max(wk[(a + 20) * W + j], est), late)
        _add(wk, a + 21, j, wa * est, late)
        _add(wk, a + 28, j, wa, late)
        _add(wk, a + 27, j, wa, late & (est < est_lim))


@kernel
def _record(wk, r_i, lane0, lane_run, lane_vessel, records):
    """The 27 recorded channels of every live lane (see shoal.engine.options.CHANNELS)."""
    for j in range(W):
        i = lane_run[lane0 + j]
        if i < 0 or wk[R_DEAD * W + j] > 0.5:
            continue
        rec = records[i, r_i, lane_vessel[lane0 + j]]
        o = R_OUT
        for k in range(6):
            rec[k] = wk[(R_X + k) * W + j]
        for k in range(3):
            rec[6 + k] = wk[(o + O_REF + k) * W + j]
            rec[9 + k] = wk[(o + O_E + k) * W + j]
            rec[12 + k] = wk[(o + O_VE + k) * W + j]
            rec[15 + k] = wk[(o + O_TC + k) * W + j]
            rec[18 + k] = wk[(o + O_TAU + k) * W + j]
            rec[24 + k] = wk[(o + O_TH + k) * W + j]
        th0, th1, th2 = _theta(wk, j)
        rec[21] = th0
        rec[22] = th1
        rec[23] = th2


@kernel
def _time_terms(table, n_seg, speed, omega, t, out):
    """The time-only terms at t into out (24): the leader's state (11, at S_LEAD) and sin,
    cos of omega t per disturbance term (12, at S_TSIN)."""
    leader_state(table, n_seg, speed, t, out[S_LEAD : S_LEAD + LEADER_SIZE])
    last = np.nan
    sw = 0.0
    cw = 1.0
    for k in range(3 * N_SINE):
        if omega[k] != last:  # usually one frequency for all terms
            sw = math.sin(omega[k] * t)
            cw = math.cos(omega[k] * t)
            last = omega[k]
        out[S_TSIN + 2 * k] = sw
        out[S_TSIN + 2 * k + 1] = cw


@kernel
def time_table(n0, n1, settings, omega, table, n_seg, speed, tt):
    """The time-only terms of steps n0 .. n1 - 1 at their three stage times (t, t + dt/2,
    t + dt), shape (n1 - n0, 3, N_TIME): computed once per chunk for every block (they
    share the time grid). A step's end is often the next step's start (same float): then
    the values are copied."""
    dt = settings[_S_DT]
    h2 = 0.5 * dt
    for n in range(n0, n1):
        t = n * dt
        k = n - n0
        if k > 0 and (n - 1) * dt + dt == t:
            for i in range(N_TIME):
                tt[k, 0, i] = tt[k - 1, 2, i]
        else:
            _time_terms(table, n_seg, speed, omega, t, tt[k, 0])
        _time_terms(table, n_seg, speed, omega, t + h2, tt[k, 1])
        _time_terms(table, n_seg, speed, omega, t + dt, tt[k, 2])


@kernel
def _stage_of(every, wk, lead, tsin, kin, h, kout):
    """A stage of continuous (every = 0) or sampled control."""
    if every > 0:
        _stage_held(wk, lead, tsin, kin, h, kout)
    else:
        _stage(wk, lead, tsin, kin, h, kout)


@kernel
def _advance_block(n0, n1, wk, settings, tt, lane0, lane_run, lane_vessel, records,
                   xy):  # fmt: skip
    """Advance one block from step n0 to n1 (exclusive): the engine's step loop for W lanes,
    with the time-only terms from :func:`time_table`."""
    dt = settings[_S_DT]
    n_steps = int(settings[_S_NSTEPS])
    rec_every = int(settings[_S_REC])
    h2 = 0.5 * dt
    every = int(settings[_S_CTRL])
    for n in range(n0, n1):
        t = n * dt
        row = tt[n - n0]
        lead = row[0, S_LEAD : S_LEAD + LEADER_SIZE]
        tsin = row[0, S_TSIN : S_TSIN + 6 * N_SINE]
        if every > 0 and n % every == 0:
            _sample(wk, lead, tsin)
        _stage_of(every, wk, lead, tsin, R_ZERO, 0.0, R_K1)
        weight = dt if (0 < n < n_steps) else h2
        _check_accumulate(wk, settings, n, t, weight, lane0, lane_run, xy, n0)
        if rec_every > 0 and n % rec_every == 0:
            _record(wk, n // rec_every, lane0, lane_run, lane_vessel, records)
        if n == n_steps:
            break
        lead = row[1, S_LEAD : S_LEAD + LEADER_SIZE]
        tsin = row[1, S_TSIN : S_TSIN + 6 * N_SINE]
        _stage_of(every, wk, lead, tsin, R_K1, h2, R_K2)
        _stage_of(every, wk, lead, tsin, R_K2, h2, R_K3)
        lead = row[2, S_LEAD : S_LEAD + LEADER_SIZE]
        tsin = row[2, S_TSIN : S_TSIN + 6 * N_SINE]
        _stage_of(every, wk, lead, tsin, R_K3, dt, R_K4)
        h6 = dt / 6.0
        for k in range(NX):
            for j in range(W):
                i = (R_X + k) * W + j
                wk[i] += h6 * (
                    wk[(R_K1 + k) * W + j]
                    + 2.0 * (wk[(R_K2 + k) * W + j] + wk[(R_K3 + k) * W + j])
                    + wk[(R_K4 + k) * W + j]
                )


@kernel(parallel=True, _nrt=True)
def advance_lanes(n0, n1, work, settings, tt, lane_run, lane_vessel, records, xy):
    """Advance every block that has a live lane from step n0 to n1 (exclusive); arguments:
    :data:`ADVANCE_SIGNATURE` (compiled at the first call, not at import: importing the
    engine stays cheap)."""
    for b in prange(work.shape[0]):
        wk = work[b]
        live = False
        for j in range(W):
            live = live | (wk[R_DEAD * W + j] < 0.5)
        if live:
            _advance_block(n0, n1, wk, settings, tt, b * W, lane_run, lane_vessel, records, xy)


@kernel
def fold_distances(n_steps, xy, run_lane0, n_vessels, dead, min_dist):
    """Fold the fleet's pairwise distances over the call's steps into each vessel's least
    distance (kernel._min_distance), for the runs still healthy."""
    for i in range(run_lane0.shape[0]):
        if dead[i]:
            continue
        l0 = run_lane0[i]
        for k in range(n_steps):
            for v in range(n_vessels):
                for w in range(v + 1, n_vessels):
                    dx = xy[l0 + w, k, 0] - xy[l0 + v, k, 0]
                    dy = xy[l0 + w, k, 1] - xy[l0 + v, k, 1]
                    d = math.sqrt(dx * dx + dy * dy)
                    if d < min_dist[i, v]:
                        min_dist[i, v] = d
                    if d < min_dist[i, w]:
                        min_dist[i, w] = d


# ---------------------------------------------------------------------------
# Packing runs into blocks
# ---------------------------------------------------------------------------


class LanePack:
    """Runs (of one vessel count, one leader path and one set of disturbance frequencies)
    as blocks of lanes: the work buffers and the maps between lanes and (run, vessel)."""

    def __init__(self, work, omega, table, speed, lane_run, lane_vessel, n_runs, n_vessels):
        self.work = work  # (n_blocks, N_ROWS * W)
        self.omega = omega
        self.table = table
        self.speed = speed
        self.lane_run = lane_run
        self.lane_vessel = lane_vessel
        self.n_runs = n_runs
        self.n_vessels = n_vessels

    def rows(self, first: int, count: int) -> np.ndarray:
        """Rows first .. first + count of every lane, shape (count, lanes)."""
        w = self.work.reshape(self.work.shape[0], N_ROWS, W)[:, first : first + count]
        return w.transpose(1, 0, 2).reshape(count, -1)


def frequencies(run) -> np.ndarray | None:
    """The disturbance's frequency per channel and term (0 where no vessel has the term),
    shape (3, N_SINE); None if two vessels of the run have one term at different frequencies
    (a block shares sin and cos of omega t)."""
    om = np.zeros((3, N_SINE))
    seen = np.zeros((3, N_SINE), dtype=bool)
    for dist in run.disturbance:
        active = dist.sine_amplitude != 0.0
        if np.any(seen & active & (dist.sine_omega != om)):
            return None
        om = np.where(active, dist.sine_omega, om)
        seen |= active
    return om


def leader_key(run) -> tuple:
    """What the lanes of a block share: the leader's path and speed, and the disturbance's
    frequencies (:func:`frequencies`)."""
    table = np.ascontiguousarray(run.path.table(), dtype=float)
    return (table.tobytes(), table.shape, float(run.path.speed), frequencies(run).tobytes())


def pack_lanes(runs, options) -> LanePack:
    """The blocks of ``runs`` (all covered: :func:`lane_reason`, one vessel count, one
    :func:`leader_key`): one lane per vessel, run 0's vessels first; the last block is
    padded with copies of lane 0 (integrated and discarded)."""
    from shoal.model.vessel import model_vector

    n_r, n_v = len(runs), runs[0].n_vessels
    lanes = n_r * n_v
    n_blocks = -(-lanes // W)
    prm = np.zeros((N_PRM, n_blocks * W))
    x0 = np.zeros((NX, n_blocks * W))
    lane = 0
    for run in runs:
        obs_p = np.asarray(run.observer.parameters(), dtype=float)
        ctrl_p = np.asarray(run.controller.parameters(), dtype=float)
        for v in range(n_v):
            mp = model_vector(run.plant[v], run.cbar)
            mn = model_vector(run.nominal[v], run.cbar)
            dv = run.disturbance[v].vector()
            prm[P_EPS : P_EPS + 3, lane] = run.offsets[v]
            prm[P_MP11 : P_DP33 + 1, lane] = [mp[M11], mp[M22], mp[D11], mp[D22], mp[D23],
                                               mp[D32], mp[D33]]  # fmt: skip
            prm[P_IP11 : P_IP33 + 1, lane] = [mp[I11], mp[I22], mp[I23], mp[I32], mp[I33]]
            prm[P_MN11 : P_MN33 + 1, lane] = [mn[M11], mn[M22], mn[M23], mn[M32], mn[M33]]
            prm[P_IN11 : P_IN33 + 1, lane] = [mn[I11], mn[I22], mn[I23], mn[I32], mn[I33]]
            prm[P_CBAR, lane] = mn[CBAR]
            prm[P_NET : P_NET + 3 * N_MONO, lane] = dv[DIST_NET : DIST_NET + 3 * N_MONO]
            for k in range(3 * N_SINE):
                _, ac, as_ = dv[DIST_SINE + 3 * k : DIST_SINE + 3 * k + 3]
                prm[P_SINE + 2 * k, lane] = ac
                prm[P_SINE + 2 * k + 1, lane] = as_
            prm[P_LO : P_LO + 3, lane] = run.tau_min[v]
            prm[P_HI : P_HI + 3, lane] = run.tau_max[v]
            okind = observer_kind(run.observer)
            prm[P_OKIND, lane] = okind
            if okind == OBS_ESO:
                prm[P_OBS : P_OBS + 3, lane] = obs_p[0:3]
                prm[P_OBS + 3 : P_OBS + 9, lane] = obs_p[4:10]
            elif okind == OBS_HGO:
                prm[P_OBS, lane] = obs_p[0]
            # the observer's own init (kernel.start_batch), at the measurement of x0
            psi, u, vv = run.eta0[v][2], run.nu0[v][0], run.nu0[v][1]
            c, s_ = math.cos(psi), math.sin(psi)
            meas = np.array([*run.eta0[v], c * u - s_ * vv, s_ * u + c * vv, run.nu0[v][2], c, s_])
            z = np.zeros(run.observer.n_states)
            run.observer.kernels()[0](obs_p, mn, meas, z)
            x0[6 : 6 + z.size, lane] = z
            prm[P_CTRL : P_CTRL + N_CTRL, lane] = ctrl_p
            x0[0:3, lane] = run.eta0[v]
            x0[3:6, lane] = run.nu0[v]
            lane += 1
    pad = np.arange(lanes, n_blocks * W)
    prm[:, pad] = prm[:, [0]]
    x0[:, pad] = x0[:, [0]]
    work = np.zeros((n_blocks, N_ROWS, W))
    work[:, R_PRM:] = prm.reshape(N_PRM, n_blocks, W).transpose(1, 0, 2)
    work[:, R_X : R_X + NX] = x0.reshape(NX, n_blocks, W).transpose(1, 0, 2)
    lane_run = np.full(n_blocks * W, -1, dtype=np.int64)
    lane_vessel = np.zeros(n_blocks * W, dtype=np.int64)
    lane_run[:lanes] = np.repeat(np.arange(n_r), n_v)
    lane_vessel[:lanes] = np.tile(np.arange(n_v), n_r)
    omega = np.ascontiguousarray(frequencies(runs[0]).ravel())
    table = np.ascontiguousarray(runs[0].path.table(), dtype=float)
    pack = LanePack(work.reshape(n_blocks, N_ROWS * W), omega, table, float(runs[0].path.speed),
                    lane_run, lane_vessel, n_r, n_v)  # fmt: skip
    start_lanes(pack)
    return pack


def start_lanes(pack: LanePack) -> None:
    """Initial state (kernel.start_batch; the observer's, from its init, is in place): empty
    accumulators (time_formed and time_left -1), no failure."""
    w = pack.work.reshape(pack.work.shape[0], N_ROWS, W)
    w[:, R_ZERO : R_ZERO + NX] = 0.0
    w[:, R_ACC : R_ACC + N_METRICS] = 0.0
    w[:, R_ACC + 29] = -1.0
    w[:, R_ACC + 30] = -1.0
    w[:, R_FAIL] = -1.0
    w[:, R_FAIL + 1 : R_FAIL + N_FAIL] = np.nan
    w[:, R_DEAD] = 0.0
    # padding lanes are stopped from the start: they only keep their block's loop uniform
    dead = w[:, R_DEAD].reshape(-1)
    dead[pack.lane_run < 0] = 1.0
    w[:, R_DEAD] = dead.reshape(-1, W)


def stop_runs(pack: LanePack, runs_idx: np.ndarray) -> None:
    """Mark every lane of the given runs stopped (they diverged)."""
    w = pack.work.reshape(pack.work.shape[0], N_ROWS, W)
    dead = w[:, R_DEAD].reshape(-1).copy()
    dead[np.isin(pack.lane_run, runs_idx)] = 1.0
    w[:, R_DEAD] = dead.reshape(-1, W)


def lanes_ready() -> bool:
    """Whether the lane kernel is loaded in this process or compiled on disk (False: its
    first call compiles it, about 15 s)."""
    from shoal.engine import jit

    if advance_lanes.signatures:
        return True
    try:
        return any(jit.cache_dir().rglob("lanes.advance_lanes-*.nbi"))
    except OSError:
        return False


_BLOCK_STEP_SECONDS = 0.6e-6
"""Kernel time of one block's RK4 step on one core (the paper's run: about 25 ms for 31,416
steps); only for the chunk sizes."""


def simulate_lanes(runs, options, records, acc, status, failure, threads, on_chunk=None,
                   chunk_seconds=0.1):  # fmt: skip
    """Simulate ``runs`` (all covered, one vessel count) with the lane kernel, writing the
    engine's outputs in place: ``records`` (R, n_rec, V, 27), ``acc`` (R, V, N_METRICS),
    ``status`` (R,), ``failure`` (R, 9). The runs go to blocks by :func:`leader_key`; each
    pack advances a chunk of steps per call, about ``chunk_seconds`` of kernel time
    (``on_chunk(run_steps)`` after each, for progress and signals). Returns the seconds
    spent in the kernels."""
    import time as _time

    import numba

    settings = options.settings_vector()
    n_eval = options.n_steps + 1
    rec_every = options.record_every
    packs: dict[tuple, list[int]] = {}
    for i, run in enumerate(runs):
        packs.setdefault(leader_key(run), []).append(i)
    seconds = 0.0
    for idx in packs.values():
        idx = np.asarray(idx)
        pack = pack_lanes([runs[i] for i in idx], options)
        n_r, n_v = pack.n_runs, pack.n_vessels
        n_blocks = pack.work.shape[0]
        lanes = n_blocks * W
        p_rec = np.empty((n_r, records.shape[1], n_v, records.shape[3]))
        p_status = np.zeros(n_r, dtype=np.int64)
        p_fail = np.full((n_r, 9), np.nan)
        min_dist = np.full((n_r, n_v), np.inf)
        run_lane0 = np.arange(n_r, dtype=np.int64) * n_v
        # about chunk_seconds of work per call, at most 2^20 positions and time terms held
        per_step = _BLOCK_STEP_SECONDS * -(-n_blocks // max(threads, 1))
        step = max(1, min(int(chunk_seconds / per_step), (1 << 20) // lanes))
        step = max(1, min(step, (1 << 20) // (3 * N_TIME)))
        xy = np.empty((lanes, min(step, n_eval), 2))
        tt = np.empty((min(step, n_eval), 3, N_TIME))
        numba.set_num_threads(max(1, min(threads, n_blocks)))
        n1 = 0
        while n1 < n_eval:
            n0, n1 = n1, min(n1 + step, n_eval)
            t0 = _time.perf_counter()
            time_table(n0, n1, settings, pack.omega, pack.table, len(pack.table), pack.speed, tt)
            with numba.parallel_chunksize(1):
                advance_lanes(n0, n1, pack.work, settings, tt, pack.lane_run, pack.lane_vessel,
                              p_rec, xy)  # fmt: skip
            fail = pack.rows(R_FAIL, N_FAIL)
            new = (fail[0, : n_r * n_v] >= n0).reshape(n_r, n_v)
            for k in np.flatnonzero(new.any(axis=1)):
                steps = fail[0, k * n_v : (k + 1) * n_v]
                v = int(np.flatnonzero(new[k])[np.argmin(steps[new[k]])])
                n_bad = int(steps[v])
                lane = k * n_v + v
                p_status[k] = int(fail[1, lane])
                p_fail[k] = [n_bad * options.dt, v, *fail[2:8, lane], fail[1, lane]]
                first_rec = (n_bad + rec_every - 1) // rec_every if rec_every > 0 else 0
                p_rec[k, first_rec:] = np.nan
            stopped = p_status != STATUS_OK
            if new.any():
                stop_runs(pack, np.flatnonzero(new.any(axis=1)))
            fold_distances(n1 - n0, xy, run_lane0, n_v, stopped, min_dist)
            seconds += _time.perf_counter() - t0
            done = n_r * (n1 - n0)
            if n1 < n_eval and stopped.all():
                done += n_r * (n_eval - n1)
                n1 = n_eval
            if on_chunk is not None:
                on_chunk(done)
        a = pack.rows(R_ACC, N_METRICS)[:, : n_r * n_v].T.reshape(n_r, n_v, N_METRICS)
        a = a.copy()
        a[:, :, 25] = min_dist
        acc[idx] = a
        status[idx] = p_status
        failure[idx] = p_fail
        records[idx] = p_rec
    return seconds
