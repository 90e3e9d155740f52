"""The lane kernel's work buffer, and one RK4 stage of the closed loop for W lanes.

See :mod:`shoal.engine.lanes` for what the lane kernel is and covers. This module holds the
layout of a block's work buffer (rows of :data:`W` lanes) and the closed loop's derivative
at one RK4 stage, for continuous control (:func:`_stage`), sampled-data control
(:func:`_sample` at a sample time, :func:`_stage_held` in between), each the general
engine's arithmetic (:mod:`shoal.engine.kernel`) operation for operation.
"""

from __future__ import annotations

import math

from shoal.engine.jit import kernel
from shoal.engine.options import N_METRICS
from shoal.model.disturbances import N_MONO, N_SINE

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
O_REF, O_E, O_VE, O_TC, O_TAU, O_TH = (
    0,
    3,
    6,
    9,
    12,
    15,
)  # eta_d, eta_e, v_e, tau_c, tau, theta_hat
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
S_LEAD, S_TSIN = (
    0,
    12,
)  # the time-only terms (time_table): the leader (11), sin and cos (12)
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
def _cbar_self(m11, m22, m32, full, c, s, y0, y1, y2):
    """Cbar(psi, y) y (vessel.cbar_mul with x = y): kinematic -R M S(y_3) R^T y, or with
    ``full`` the vessel's own C(R^T y) too."""
    yb0 = c * y0 + s * y1
    yb1 = -s * y0 + c * y1
    sy0 = -y2 * yb1
    sy1 = y2 * yb0
    f0 = -m11 * sy0
    f1 = -m22 * sy1
    f2 = -m32 * sy1
    f0 = f0 + -m22 * yb1 * y2 if full else f0
    f1 = f1 + m11 * yb0 * y2 if full else f1
    f2 = f2 + (m22 * yb1 * yb0 - m11 * yb0 * yb1) if full else f2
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
    a0, a1, a2 = _mbar_mul(m11, m22, m23, m32, m33, c, s, z30, z31, z32)
    th0 = -a0
    th1 = -a1
    th2 = -a2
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
    cb0, cb1, cb2 = _cbar_self(m11, m22, m32, full, c, s, vd0, vd1, vd2)  # Cbar(v_d) v_d
    mb0, mb1, mb2 = _mbar_mul(m11, m22, m23, m32, m33, c, s, vdd0, vdd1, vdd2)  # Mbar v_d_dot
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
    cc0, cc1, cc2 = _cbar_self(m11, m22, m32, full, c, s, ed0, ed1, r)  # Cbar(eta_dot) eta_dot
    rt0 = c * ta0 - s * ta1
    rt1 = s * ta0 + c * ta1
    gb0, gb1, gb2 = _mbar_mul(  # Mbar^-1 (R tau - Cbar eta_dot), M^-1's entries in place of M's
        wk[(R_PRM + P_IN11) * W + j], wk[(R_PRM + P_IN22) * W + j],
        wk[(R_PRM + P_IN23) * W + j], wk[(R_PRM + P_IN32) * W + j],
        wk[(R_PRM + P_IN33) * W + j], c, s, rt0 - cc0, rt1 - cc1, ta2 - cc2,
    )  # fmt: skip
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
    eb0 = c * ed0 + s * ed1
    eb1 = -s * ed0 + c * ed1
    sy0 = -r * eb1
    sy1 = r * eb0
    mb0 = m11 * eb0
    mb1 = m22 * eb1 + m23 * r
    t0 = -r * mb1 - m11 * sy0
    t1 = r * mb0 - m22 * sy1
    md0 = c * t0 - s * t1
    md1 = s * t0 + c * t1
    md2 = -m32 * sy1
    x0 = -yg * (z10 - yg * h0) + yg * (rt0 - cc0 + md0)
    x1 = -yg * (z11 - yg * h1) + yg * (rt1 - cc1 + md1)
    x2 = -yg * (z12 - yg * h2) + yg * (ta2 - cc2 + md2)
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
        (
            rf0,
            rf1,
            rf2,
            e0,
            e1,
            e2,
            ve0,
            ve1,
            ve2,
            tc0,
            tc1,
            tc2,
            ta0,
            ta1,
            ta2,
            th0,
            th1,
            th2,
        ) = _command(wk, j, ld, x, y, psi, r, c, s, ed0, ed1, z10, z11, z12, z30, z31, z32)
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
