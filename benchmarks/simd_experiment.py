"""SIMD across runs: the SC-ESO paper loop in structure-of-arrays form (an experiment).

Run on demand: ``python benchmarks/simd_experiment.py [--c-yardstick PATH]``.

shoal's engine integrates one follower at a time with scalar code. Followers are
independent given the leader (they couple only through it), so the batch is
embarrassingly parallel over (run, follower) pairs. This module integrates W of them
in lock-step: a *lane* is one follower of one run, and a *block* is W lanes that share
the time grid and therefore the leader's state. The whole closed loop of one RK4
stage (plant, ESO, backstepping with the SC function, actuator clip) is one loop over
the W lanes of a block, written so that LLVM vectorises it:

- every per-lane quantity lives in one flat work buffer of the block, row-major
  (quantity, lane), with W a compile-time constant, so that all accesses have constant
  distances and the vectoriser needs no run-time alias checks;
- the SC function, fal and the clip are branch-free: abs, min, max, copysign and
  selects (``a if c else b`` becomes a blend); no lane exits early: a lane that
  diverges is flagged with its step and the block goes on;
- sin and cos of each lane's heading are computed by an inlined polynomial
  (the fdlibm kernels after a two-part Cody-Waite reduction, within about an ulp of
  libm); with ``libm_trig`` LLVM calls libm's sincos once per lane inside the
  vectorised loop instead, and the results are bit-identical to the engine's;
- the time-only terms (leader on the path, sin and cos of the disturbance frequency)
  are scalars per block, computed once per distinct stage time, with shoal's own
  ``leader_state``.

The blocks are spread over the threads with ``prange``. ``fastmath`` is off by default
(no reassociation, no FMA contraction), as in the engine; ``--fastmath`` builds a variant
with the flags afn, arcp, contract, reassoc and nsz (never nnan/ninf, which would let
the compiler delete the divergence checks) and reports its speed and its deviation.

The equations are those of :mod:`shoal.control.observers` (ESO, Eq. 9),
:mod:`shoal.control.controllers` (Eq. 13-17), :mod:`shoal.control.saturation` (SC,
Eq. 12; clip, Eq. 38), :mod:`shoal.model.vessel` (Eq. 1-3, kinematic Cbar),
:mod:`shoal.model.disturbances` (Eq. 36-37) and :mod:`shoal.guidance` (path, Eq. 4),
written in the same order of operations, so that the per-run metrics agree with the
engine's to rounding (``compare``). It covers the engine's default scheme only:
ESO with beta = 0.5 and one delta, SC backstepping, kinematic Cbar, one path and one
nominal model for the whole batch, and disturbances with the monomials of Eq. 36-37
and one sine frequency; :func:`pack_lanes` refuses anything else, naming it.

The benchmark (``main``) measures in one run, on the same batch of perturbed paper
runs and the same number of threads: the C yardstick (when given, a script printing
``c_single_ms=... c_batch_runs_per_s=...``), shoal's general engine (``simulate`` with
records off and ``lanes=False``), shoal's lane kernel (:mod:`shoal.engine.lanes`, which
grew out of this experiment: the same structure with libm's sin and cos, every metric and
the general disturbance, saturation kinds and observers), and this kernel at each W;
three rounds, best and median.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from shoal.control.controllers import Backstepping  # noqa: E402
from shoal.control.observers import ESO  # noqa: E402
from shoal.control.saturation import SaturationKind  # noqa: E402
from shoal.engine.options import METRIC_FIELDS, SimulationOptions  # noqa: E402
from shoal.guidance.path import leader_state  # noqa: E402
from shoal.model.disturbances import MONOMIALS  # noqa: E402
from shoal.model.vessel import CbarReading, model_vector  # noqa: E402

__all__ = ["pack_lanes", "simd_simulate", "compare", "build_kernel", "vector_report", "METRICS"]

# ---------------------------------------------------------------------------
# Layout of a block's work buffer: rows of W lanes
# ---------------------------------------------------------------------------

NX = 15  # per lane: eta (3), nu (3), z1, z2, z3 (ESO, 3 each)
R_X = 0  # state
R_K1, R_K2, R_K3, R_K4 = 15, 30, 45, 60  # RK4 stage derivatives
R_ZERO = 75  # 15 rows of zeros: the "previous stage" of stage 1
R_OUT = 90  # outputs of stage 1: eta_e (3), v_e (3), tau_c (3), tau (3)
N_OUT = 12
R_ACC = R_OUT + N_OUT  # accumulators (METRICS)
METRICS = (
    "iae_x", "iae_y", "iae_psi", "iae_ve", "ise_x", "ise_y", "ise_psi", "ise_ve",
    "peak_tau_u", "peak_tau_v", "peak_tau_r", "peak_tau_c_u", "peak_tau_c_v", "peak_tau_c_r",
)  # fmt: skip
"""The per-lane accumulators, named as in :data:`shoal.engine.options.METRIC_FIELDS`."""
N_ACC = len(METRICS)
R_FAIL = R_ACC + N_ACC  # step of the first failed check (-1: none), as a float
R_PRM = R_FAIL + 1  # per-lane parameters, below
# per-lane parameters (rows of prm)
P_EPS = 0  # offset eps (3)
P_MP11, P_MP22, P_DP11, P_DP22, P_DP23, P_DP32, P_DP33 = range(3, 10)  # plant M, D
P_IP11, P_IP22, P_IP23, P_IP32, P_IP33 = range(10, 15)  # plant M^-1
P_N0U, P_N0V3, P_N1U, P_N1UR, P_N2V2, P_N2R2, P_N2UR = range(15, 22)  # tau_d - tau_g
P_SINE = 22  # per channel j, term k: A cos(phase) at 22 + 4j + 2k, A sin(phase) next
P_LO = 34  # tau_min (3)
P_HI = 37  # tau_max (3)
N_PRM = 40
N_ROWS = R_PRM + N_PRM

# the monomials of Eq. 36-37 this kernel evaluates, per channel: (channel, name, prm row)
_NET_TERMS = (
    (0, "u", P_N0U), (0, "v^3", P_N0V3), (1, "u", P_N1U), (1, "u*r", P_N1UR),
    (2, "v^2", P_N2V2), (2, "r^2", P_N2R2), (2, "u*r", P_N2UR),
)  # fmt: skip

# block-level scalars (the vector g): nominal model, ESO, controller, settings
G_M11, G_M22, G_M23, G_M32, G_M33, G_I11, G_I22, G_I23, G_I32, G_I33 = range(10)
G_L1, G_L2, G_L3, G_DELTA, G_FALS = range(10, 15)  # ESO gains, delta, delta^(beta - 1)
G_W, G_P, G_KP, G_KQ, G_K, G_IPW = 15, 18, 21, 24, 27, 30  # 3 each (per axis)
G_OMEGA, G_DT, G_NSTEPS = 33, 34, 35
G_MAXSPEED, G_MAXYAW, G_MAXPOS, G_MAXOBS = 36, 37, 38, 39
N_G = 40

# ---------------------------------------------------------------------------
# Vectorisable sin and cos (fdlibm's kernels, two-part Cody-Waite reduction)
# ---------------------------------------------------------------------------

_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2: fn * _PIO2_1 is exact
_PIO2_1T = 6.07710050650619224932e-11  # pi/2 - _PIO2_1
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@njit(error_model="numpy")
def sincos(x):
    """(sin x, cos x) for |x| up to about 1e5 rad, within about an ulp of libm, branch-free.

    Reduction x = n pi/2 + y with n = round(2x/pi), then fdlibm's polynomials on
    |y| <= pi/4 and the quadrant n mod 4 applied by exact 0/1 arithmetic and selects.
    """
    fn = math.floor(x * _INVPIO2 + 0.5)
    y = (x - fn * _PIO2_1) - fn * _PIO2_1T
    z = y * y
    sy = y + (z * y) * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    rc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    ay = abs(y)
    # fdlibm: for |y| > 0.3 split 1 - z/2 as (1 - qx) - (z/2 - qx), qx ~ |y|/4 with few bits
    qx = 0.28125 if ay > 0.78125 else float(np.float32(0.25 * ay))
    cy_small = 1.0 - (0.5 * z - z * rc)
    cy_big = (1.0 - qx) - ((0.5 * z - qx) - z * rc)
    cy = cy_small if ay < 0.3 else cy_big
    q = fn - 4.0 * math.floor(0.25 * fn)  # n mod 4, in {0, 1, 2, 3}
    half = math.floor(0.5 * q)  # 1 for quadrants 2 and 3
    odd = q - 2.0 * half  # 1 for quadrants 1 and 3
    sign = 1.0 - 2.0 * half
    s = (cy if odd > 0.5 else sy) * sign
    c = (-sy if odd > 0.5 else cy) * sign
    return s, c


# ---------------------------------------------------------------------------
# The kernel, built for one lane count W
# ---------------------------------------------------------------------------

_FAST_FLAGS = {"afn", "arcp", "contract", "reassoc", "nsz"}


@functools.cache
def sc_functions(fastmath: bool = False):
    """The branch-free SC function: ``(sat_fast, sat_value)``, compiled functions of
    (e, w, p, 1 / (p - w)) giving (S(e), S'(e)) and S(e), with the operations of
    :func:`shoal.control.saturation.saturate_fast` and ``saturate_value`` (SC kind)."""
    opts = {"error_model": "numpy", "fastmath": _FAST_FLAGS if fastmath else False}

    @njit(**opts)
    def sat_fast(e, w, p, ipw):
        a = abs(e)
        q = (a - w) * ipw
        root = math.sqrt(1.0 + q * q) if q < 1e150 else q  # saturation._root
        rs = 1.0 / root
        out = math.copysign(min(w + (p - w) * (q * rs), p), e)
        inside = a <= w
        return (e if inside else out), (1.0 if inside else rs * rs * rs)

    @njit(**opts)
    def sat_value(e, w, p, ipw):
        a = abs(e)
        q = (a - w) * ipw
        root = math.sqrt(1.0 + q * q) if q < 1e150 else q
        out = math.copysign(min(w + (p - w) * (q / root), p), e)
        return e if a <= w else out

    return sat_fast, sat_value


def build_kernel(W: int, fastmath: bool = False, libm_trig: bool = False):
    """Compile the block integrator and the batch driver for W lanes per block.

    Returns ``(block, batch)``: ``block(wk, g, path, n_seg, speed)`` integrates one
    block's work buffer in place; ``batch(work, g, path, n_seg, speed)`` does every
    block of ``work`` (n_blocks, N_ROWS * W) in parallel. W is baked in as a constant
    (so the lane loops have a known trip count); the functions are compiled on first
    call, not cached on disk. ``libm_trig`` calls libm's sin and cos instead of
    :func:`sincos` (which keeps LLVM from vectorising the lane loop: a check of how much
    of a difference from the engine comes from the polynomial).
    """
    if W < 1:
        raise ValueError(f"W (lanes per block) must be at least 1, got {W}")
    fm = _FAST_FLAGS if fastmath else False
    opts = {"error_model": "numpy", "fastmath": fm}

    sat_fast, sat_value = sc_functions(fastmath)

    @njit(**opts)
    def stage(wk, g, lead, sw, cw, kin, h, kout):
        """One RK4 stage for the W lanes: state X + h K_in -> K_out and (rows R_OUT) the
        outputs, at the time whose leader state is ``lead`` and sin/cos(omega t) sw, cw."""
        m11 = g[G_M11]
        m22 = g[G_M22]
        m23 = g[G_M23]
        m32 = g[G_M32]
        m33 = g[G_M33]
        i11 = g[G_I11]
        i22 = g[G_I22]
        i23 = g[G_I23]
        i32 = g[G_I32]
        i33 = g[G_I33]
        l1 = g[G_L1]
        l2 = g[G_L2]
        l3 = g[G_L3]
        delta = g[G_DELTA]
        fals = g[G_FALS]
        w0 = g[G_W]
        w1 = g[G_W + 1]
        w2 = g[G_W + 2]
        p0 = g[G_P]
        p1 = g[G_P + 1]
        p2 = g[G_P + 2]
        kp0 = g[G_KP]
        kp1 = g[G_KP + 1]
        kp2 = g[G_KP + 2]
        kq0 = g[G_KQ]
        kq1 = g[G_KQ + 1]
        kq2 = g[G_KQ + 2]
        K0 = g[G_K]
        K1 = g[G_K + 1]
        K2 = g[G_K + 2]
        ip0 = g[G_IPW]
        ip1 = g[G_IPW + 1]
        ip2 = g[G_IPW + 2]
        lx = lead[0]
        ly = lead[1]
        lpsi = lead[2]
        lxd = lead[3]
        lyd = lead[4]
        lr = lead[5]
        lxdd = lead[6]
        lydd = lead[7]
        lrd = lead[8]
        lc = lead[9]
        ls = lead[10]
        two_pi = 2.0 * math.pi
        for j in range(W):  # the lane loop: vectorised
            x = wk[(R_X + 0) * W + j] + h * wk[(kin + 0) * W + j]
            y = wk[(R_X + 1) * W + j] + h * wk[(kin + 1) * W + j]
            psi = wk[(R_X + 2) * W + j] + h * wk[(kin + 2) * W + j]
            u = wk[(R_X + 3) * W + j] + h * wk[(kin + 3) * W + j]
            v = wk[(R_X + 4) * W + j] + h * wk[(kin + 4) * W + j]
            r = wk[(R_X + 5) * W + j] + h * wk[(kin + 5) * W + j]
            z10 = wk[(R_X + 6) * W + j] + h * wk[(kin + 6) * W + j]
            z11 = wk[(R_X + 7) * W + j] + h * wk[(kin + 7) * W + j]
            z12 = wk[(R_X + 8) * W + j] + h * wk[(kin + 8) * W + j]
            z20 = wk[(R_X + 9) * W + j] + h * wk[(kin + 9) * W + j]
            z21 = wk[(R_X + 10) * W + j] + h * wk[(kin + 10) * W + j]
            z22 = wk[(R_X + 11) * W + j] + h * wk[(kin + 11) * W + j]
            z30 = wk[(R_X + 12) * W + j] + h * wk[(kin + 12) * W + j]
            z31 = wk[(R_X + 13) * W + j] + h * wk[(kin + 13) * W + j]
            z32 = wk[(R_X + 14) * W + j] + h * wk[(kin + 14) * W + j]
            if libm_trig:
                s = math.sin(psi)
                c = math.cos(psi)
            else:
                s, c = sincos(psi)
            ed0 = c * u - s * v  # eta_dot = R nu
            ed1 = s * u + c * v
            # desired state (formation.desired_state) with this lane's offset
            ex = wk[(R_PRM + P_EPS) * W + j]
            ey = wk[(R_PRM + P_EPS + 1) * W + j]
            rf0 = lx + lc * ex - ls * ey
            rf1 = ly + ls * ex + lc * ey
            rf2 = lpsi + wk[(R_PRM + P_EPS + 2) * W + j]
            a0 = -lr * ey
            a1 = lr * ex
            rf3 = lxd + lc * a0 - ls * a1
            rf4 = lyd + ls * a0 + lc * a1
            rf5 = lr
            b0 = -lr * lr * ex - lrd * ey
            b1 = -lr * lr * ey + lrd * ex
            rf6 = lxdd + lc * b0 - ls * b1
            rf7 = lydd + ls * b0 + lc * b1
            rf8 = lrd
            # theta_hat = -Mbar z3 (observers._eso_estimate)
            yb0 = c * z30 + s * z31
            yb1 = -s * z30 + c * z31
            f0 = m11 * yb0
            f1 = m22 * yb1 + m23 * z32
            th2 = -(m32 * yb1 + m33 * z32)
            th0 = -(c * f0 - s * f1)
            th1 = -(s * f0 + c * f1)
            # backstepping (controllers._backstepping)
            e0 = x - rf0
            e1 = y - rf1
            d = psi - rf2
            e2 = d - two_pi * math.floor((d + math.pi) / two_pi)
            s0, ds0 = sat_fast(e0, w0, p0, ip0)
            s1, ds1 = sat_fast(e1, w1, p1, ip1)
            s2, ds2 = sat_fast(e2, w2, p2, ip2)
            vd0 = rf3 - K0 * s0
            vd1 = rf4 - K1 * s1
            vd2 = rf5 - K2 * s2
            ve0 = ed0 - vd0
            ve1 = ed1 - vd1
            ve2 = r - vd2
            vdd0 = rf6 - K0 * ds0 * (ed0 - rf3)
            vdd1 = rf7 - K1 * ds1 * (ed1 - rf4)
            vdd2 = rf8 - K2 * ds2 * (r - rf5)
            # Cbar(v_d) v_d, kinematic: -R M S(v_d3) R^T v_d
            yb0 = c * vd0 + s * vd1
            yb1 = -s * vd0 + c * vd1
            sy0 = -vd2 * yb1
            sy1 = vd2 * yb0
            f0 = -m11 * sy0
            f1 = -m22 * sy1
            cb2 = -m32 * sy1
            cb0 = c * f0 - s * f1
            cb1 = s * f0 + c * f1
            # Mbar v_d_dot
            yb0 = c * vdd0 + s * vdd1
            yb1 = -s * vdd0 + c * vdd1
            f0 = m11 * yb0
            f1 = m22 * yb1 + m23 * vdd2
            mb2 = m32 * yb1 + m33 * vdd2
            mb0 = c * f0 - s * f1
            mb1 = s * f0 + c * f1
            g0 = cb0 + th0 - sat_value(kp0 * e0, w0, p0, ip0) - sat_value(kq0 * ve0, w0, p0, ip0)
            g0 = g0 + mb0
            g1 = cb1 + th1 - sat_value(kp1 * e1, w1, p1, ip1) - sat_value(kq1 * ve1, w1, p1, ip1)
            g1 = g1 + mb1
            g2 = cb2 + th2 - sat_value(kp2 * e2, w2, p2, ip2) - sat_value(kq2 * ve2, w2, p2, ip2)
            g2 = g2 + mb2
            tc0 = c * g0 + s * g1
            tc1 = -s * g0 + c * g1
            tc2 = g2
            # actuator clip (Eq. 38)
            ta0 = min(max(tc0, wk[(R_PRM + P_LO) * W + j]), wk[(R_PRM + P_HI) * W + j])
            ta1 = min(max(tc1, wk[(R_PRM + P_LO + 1) * W + j]), wk[(R_PRM + P_HI + 1) * W + j])
            ta2 = min(max(tc2, wk[(R_PRM + P_LO + 2) * W + j]), wk[(R_PRM + P_HI + 2) * W + j])
            # plant: M_p nu_dot = tau + tau_d - tau_g - C(nu) nu - D nu
            dd0 = wk[(R_PRM + P_N0U) * W + j] * u + wk[(R_PRM + P_N0V3) * W + j] * (v * v * v)
            dd1 = wk[(R_PRM + P_N1U) * W + j] * u + wk[(R_PRM + P_N1UR) * W + j] * (u * r)
            dd2 = wk[(R_PRM + P_N2V2) * W + j] * (v * v) + wk[(R_PRM + P_N2R2) * W + j] * (r * r)
            dd2 = dd2 + wk[(R_PRM + P_N2UR) * W + j] * (u * r)
            td0 = wk[(R_PRM + P_SINE + 0) * W + j] * sw + wk[(R_PRM + P_SINE + 1) * W + j] * cw
            td0 = td0 + (
                wk[(R_PRM + P_SINE + 2) * W + j] * sw + wk[(R_PRM + P_SINE + 3) * W + j] * cw
            )
            td1 = wk[(R_PRM + P_SINE + 4) * W + j] * sw + wk[(R_PRM + P_SINE + 5) * W + j] * cw
            td1 = td1 + (
                wk[(R_PRM + P_SINE + 6) * W + j] * sw + wk[(R_PRM + P_SINE + 7) * W + j] * cw
            )
            td2 = wk[(R_PRM + P_SINE + 8) * W + j] * sw + wk[(R_PRM + P_SINE + 9) * W + j] * cw
            td2 = td2 + (
                wk[(R_PRM + P_SINE + 10) * W + j] * sw + wk[(R_PRM + P_SINE + 11) * W + j] * cw
            )
            mp11 = wk[(R_PRM + P_MP11) * W + j]
            mp22 = wk[(R_PRM + P_MP22) * W + j]
            cd0 = -mp22 * v * r + wk[(R_PRM + P_DP11) * W + j] * u
            cd1 = mp11 * u * r + wk[(R_PRM + P_DP22) * W + j] * v + wk[(R_PRM + P_DP23) * W + j] * r
            cd2 = (mp22 - mp11) * u * v + wk[(R_PRM + P_DP32) * W + j] * v
            cd2 = cd2 + wk[(R_PRM + P_DP33) * W + j] * r
            F0 = ta0 + dd0 + td0 - cd0
            F1 = ta1 + dd1 + td1 - cd1
            F2 = ta2 + dd2 + td2 - cd2
            wk[(kout + 0) * W + j] = ed0
            wk[(kout + 1) * W + j] = ed1
            wk[(kout + 2) * W + j] = r
            wk[(kout + 3) * W + j] = wk[(R_PRM + P_IP11) * W + j] * F0
            wk[(kout + 4) * W + j] = (
                wk[(R_PRM + P_IP22) * W + j] * F1 + wk[(R_PRM + P_IP23) * W + j] * F2
            )
            wk[(kout + 5) * W + j] = (
                wk[(R_PRM + P_IP32) * W + j] * F1 + wk[(R_PRM + P_IP33) * W + j] * F2
            )
            # ESO (observers._eso_derivative): G + B tau = Mbar^-1 (R tau - Cbar(eta_dot) eta_dot)
            yb0 = c * ed0 + s * ed1
            yb1 = -s * ed0 + c * ed1
            sy0 = -r * yb1
            sy1 = r * yb0
            f0 = -m11 * sy0
            f1 = -m22 * sy1
            cc2 = -m32 * sy1
            cc0 = c * f0 - s * f1
            cc1 = s * f0 + c * f1
            rt0 = c * ta0 - s * ta1
            rt1 = s * ta0 + c * ta1
            q0 = rt0 - cc0
            q1 = rt1 - cc1
            q2 = ta2 - cc2
            yb0 = c * q0 + s * q1
            yb1 = -s * q0 + c * q1
            f0 = i11 * yb0
            f1 = i22 * yb1 + i23 * q2
            gb2 = i32 * yb1 + i33 * q2
            gb0 = c * f0 - s * f1
            gb1 = s * f0 + c * f1
            # fal(z1 - eta), one delta for the three gains, beta = 0.5
            o0 = z10 - x
            o1 = z11 - y
            o2 = z12 - psi
            a0 = abs(o0)
            a1 = abs(o1)
            a2 = abs(o2)
            fa0 = math.copysign(math.sqrt(a0), o0) if a0 > delta else o0 * fals
            fa1 = math.copysign(math.sqrt(a1), o1) if a1 > delta else o1 * fals
            fa2 = math.copysign(math.sqrt(a2), o2) if a2 > delta else o2 * fals
            wk[(kout + 6) * W + j] = z20 - l1 * fa0
            wk[(kout + 7) * W + j] = z21 - l1 * fa1
            wk[(kout + 8) * W + j] = z22 - l1 * fa2
            wk[(kout + 9) * W + j] = z30 + gb0 - l2 * fa0
            wk[(kout + 10) * W + j] = z31 + gb1 - l2 * fa1
            wk[(kout + 11) * W + j] = z32 + gb2 - l2 * fa2
            wk[(kout + 12) * W + j] = -l3 * fa0
            wk[(kout + 13) * W + j] = -l3 * fa1
            wk[(kout + 14) * W + j] = -l3 * fa2
            wk[(R_OUT + 0) * W + j] = e0
            wk[(R_OUT + 1) * W + j] = e1
            wk[(R_OUT + 2) * W + j] = e2
            wk[(R_OUT + 3) * W + j] = ve0
            wk[(R_OUT + 4) * W + j] = ve1
            wk[(R_OUT + 5) * W + j] = ve2
            wk[(R_OUT + 6) * W + j] = tc0
            wk[(R_OUT + 7) * W + j] = tc1
            wk[(R_OUT + 8) * W + j] = tc2
            wk[(R_OUT + 9) * W + j] = ta0
            wk[(R_OUT + 10) * W + j] = ta1
            wk[(R_OUT + 11) * W + j] = ta2

    @njit(**opts)
    def check_accumulate(wk, g, n, weight):
        """The engine's divergence check (flag the first failing step, no exit) and the
        trapezoid accumulators, on the state and the stage-1 outputs."""
        maxspeed = g[G_MAXSPEED]
        maxyaw = g[G_MAXYAW]
        maxpos = g[G_MAXPOS]
        maxobs = g[G_MAXOBS]
        fn = float(n)
        for j in range(W):
            ex = wk[(R_OUT + 0) * W + j]
            ey = wk[(R_OUT + 1) * W + j]
            ep = wk[(R_OUT + 2) * W + j]
            # every comparison is False for NaN, so a non-finite value fails too
            ok = abs(wk[(R_X + 2) * W + j]) < math.inf
            ok = ok & (abs(wk[(R_X + 3) * W + j]) <= maxspeed)
            ok = ok & (abs(wk[(R_X + 4) * W + j]) <= maxspeed)
            ok = ok & (abs(wk[(R_X + 5) * W + j]) <= maxyaw)
            ok = ok & (abs(ex) <= maxpos) & (abs(ey) <= maxpos)
            for k in range(6, NX):
                ok = ok & (abs(wk[(R_X + k) * W + j]) <= maxobs)
            old = wk[R_FAIL * W + j]
            wk[R_FAIL * W + j] = fn if ((not ok) & (old < 0.0)) else old
            v0 = wk[(R_OUT + 3) * W + j]
            v1 = wk[(R_OUT + 4) * W + j]
            v2 = wk[(R_OUT + 5) * W + j]
            ve = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            wk[(R_ACC + 0) * W + j] += weight * abs(ex)
            wk[(R_ACC + 1) * W + j] += weight * abs(ey)
            wk[(R_ACC + 2) * W + j] += weight * abs(ep)
            wk[(R_ACC + 3) * W + j] += weight * ve
            wk[(R_ACC + 4) * W + j] += weight * ex * ex
            wk[(R_ACC + 5) * W + j] += weight * ey * ey
            wk[(R_ACC + 6) * W + j] += weight * ep * ep
            wk[(R_ACC + 7) * W + j] += weight * ve * ve
            for a in range(3):
                wk[(R_ACC + 8 + a) * W + j] = max(
                    wk[(R_ACC + 8 + a) * W + j], abs(wk[(R_OUT + 9 + a) * W + j])
                )
                wk[(R_ACC + 11 + a) * W + j] = max(
                    wk[(R_ACC + 11 + a) * W + j], abs(wk[(R_OUT + 6 + a) * W + j])
                )

    @njit(**opts)
    def combine(wk, h6):
        for k in range(NX):
            for j in range(W):
                i = k * W + j
                wk[(R_X * W) + i] += h6 * (
                    wk[R_K1 * W + i]
                    + 2.0 * (wk[R_K2 * W + i] + wk[R_K3 * W + i])
                    + wk[R_K4 * W + i]
                )

    @njit(**opts)
    def time_terms(path, n_seg, speed, omega, t, lead):
        leader_state(path, n_seg, speed, t, lead)
        return math.sin(omega * t), math.cos(omega * t)

    @njit(**opts)
    def block(wk, g, path, n_seg, speed):
        """Integrate one block over the horizon (the engine's step loop, for W lanes)."""
        dt = g[G_DT]
        n_steps = int(g[G_NSTEPS])
        omega = g[G_OMEGA]
        h2 = 0.5 * dt
        h6 = dt / 6.0
        lead = np.empty(11)
        for n in range(n_steps + 1):
            t = n * dt
            sw, cw = time_terms(path, n_seg, speed, omega, t, lead)
            stage(wk, g, lead, sw, cw, R_ZERO, 0.0, R_K1)
            weight = dt if (0 < n < n_steps) else h2
            check_accumulate(wk, g, n, weight)
            if n == n_steps:
                break
            sw, cw = time_terms(path, n_seg, speed, omega, t + h2, lead)
            stage(wk, g, lead, sw, cw, R_K1, h2, R_K2)
            stage(wk, g, lead, sw, cw, R_K2, h2, R_K3)
            sw, cw = time_terms(path, n_seg, speed, omega, t + dt, lead)
            stage(wk, g, lead, sw, cw, R_K3, dt, R_K4)
            combine(wk, h6)

    @njit(parallel=True, **opts)
    def batch(work, g, path, n_seg, speed):
        for b in prange(work.shape[0]):
            block(work[b], g, path, n_seg, speed)

    return block, batch


_KERNELS: dict[tuple[int, bool, bool], tuple] = {}


def kernels(W: int, fastmath: bool = False, libm_trig: bool = False):
    """The compiled ``(block, batch)`` for W lanes, built once per process."""
    key = (W, fastmath, libm_trig)
    if key not in _KERNELS:
        _KERNELS[key] = build_kernel(W, fastmath, libm_trig)
    return _KERNELS[key]


# ---------------------------------------------------------------------------
# Packing the runs into lanes
# ---------------------------------------------------------------------------


class Packed:
    """A batch of runs as lanes: per-lane state and parameters, block-level scalars."""

    def __init__(self, x0, prm, g, path, n_seg, speed, n_vessels):
        self.x0 = x0  # (NX, lanes)
        self.prm = prm  # (N_PRM, lanes)
        self.g = g  # (N_G,)
        self.path = path
        self.n_seg = n_seg
        self.speed = speed
        self.n_vessels = n_vessels  # per run

    @property
    def lanes(self) -> int:
        return self.x0.shape[1]


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def pack_lanes(runs, options: SimulationOptions) -> Packed:
    """One lane per follower of each run, in order (run 0's vessels first).

    Raises ValueError, naming the run and the field, for anything outside the
    experiment's scope (see the module docstring).
    """
    runs = list(runs)
    if not runs:
        raise ValueError("the SIMD experiment needs at least one run")
    first = runs[0]
    table = first.path.table()
    nominal = first.nominal[0]
    for i, run in enumerate(runs):
        obs, ctrl = run.observer, run.controller
        if not isinstance(obs, ESO) or obs.beta != 0.5 or len(set(obs.delta)) != 1:
            raise ValueError(
                f"run {i} ({run.label}): observer {obs!r}; the SIMD kernel needs the ESO with "
                "beta = 0.5 and one delta for the three gains"
            )
        if not isinstance(ctrl, Backstepping) or ctrl.saturation != SaturationKind.SC:
            raise ValueError(
                f"run {i} ({run.label}): controller {ctrl!r}; the SIMD kernel needs "
                "backstepping with the SC function"
            )
        if run.cbar != CbarReading.KINEMATIC:
            raise ValueError(f"run {i} ({run.label}): cbar {run.cbar.name}; expected KINEMATIC")
        if not (_same(obs.parameters(), first.observer.parameters())
                and _same(ctrl.parameters(), first.controller.parameters())):  # fmt: skip
            raise ValueError(
                f"run {i} ({run.label}): observer or controller gains differ from run 0's; "
                "the SIMD kernel shares them across the batch"
            )
        if not (_same(run.path.table(), table) and run.path.speed == first.path.speed):
            raise ValueError(
                f"run {i} ({run.label}): its path differs from run 0's; the lanes of a block "
                "share the leader"
            )
        for v, nom in enumerate(run.nominal):
            if not _same(model_vector(nom), model_vector(nominal)):
                raise ValueError(
                    f"run {i} ({run.label}) vessel {v + 1}: nominal parameters differ from "
                    "run 0 vessel 1's; the SIMD kernel shares the nominal model"
                )
    omega = None
    lanes = sum(r.n_vessels for r in runs)
    x0 = np.zeros((NX, lanes))
    prm = np.zeros((N_PRM, lanes))
    lane = 0
    for i, run in enumerate(runs):
        for v in range(run.n_vessels):
            where = f"run {i} ({run.label}) vessel {v + 1}"
            dist = run.disturbance[v]
            net = dist.d - dist.g
            used = np.zeros_like(net, dtype=bool)
            for ch, name, row in _NET_TERMS:
                k = MONOMIALS.index(name)
                prm[row, lane] = net[ch, k]
                used[ch, k] = True
            extra = np.argwhere((net != 0) & ~used)
            if extra.size:
                ch, k = extra[0]
                raise ValueError(
                    f"{where}: disturbance term {MONOMIALS[k]!r} in channel {ch} "
                    f"(tau_d - tau_g = {net[ch, k]:g}) is outside Eq. 36-37's monomials; "
                    "the SIMD kernel evaluates only those"
                )
            amp = dist.sine_amplitude
            ph = dist.sine_phase
            for ch in range(3):
                for k in range(2):
                    ac, as_ = amp[ch, k] * math.cos(ph[ch, k]), amp[ch, k] * math.sin(ph[ch, k])
                    if ac == 0.0 and as_ == 0.0:
                        continue
                    om = float(dist.sine_omega[ch, k])
                    if omega is None:
                        omega = om
                    elif om != omega:
                        raise ValueError(
                            f"{where}: disturbance sine frequency {om:g} rad/s in channel {ch}; "
                            f"the SIMD kernel needs one frequency for the batch ({omega:g})"
                        )
                    prm[P_SINE + 4 * ch + 2 * k, lane] = ac
                    prm[P_SINE + 4 * ch + 2 * k + 1, lane] = as_
            mp = model_vector(run.plant[v])
            prm[P_MP11, lane], prm[P_MP22, lane] = mp[0], mp[1]
            prm[P_DP11 : P_DP33 + 1, lane] = [mp[5], mp[6], mp[8], mp[9], mp[7]]
            prm[P_IP11 : P_IP33 + 1, lane] = mp[10:15]
            prm[P_EPS : P_EPS + 3, lane] = run.offsets[v]
            prm[P_LO : P_LO + 3, lane] = run.tau_min[v]
            prm[P_HI : P_HI + 3, lane] = run.tau_max[v]
            x0[0:3, lane] = run.eta0[v]
            x0[3:6, lane] = run.nu0[v]
            x0[6:9, lane] = run.eta0[v]  # z1(0) = eta(0), z2(0) = z3(0) = 0
            lane += 1
    mn = model_vector(nominal)
    op = first.observer.parameters()
    ctrl = first.controller
    g = np.zeros(N_G)
    g[G_M11], g[G_M22], g[G_M33], g[G_M23], g[G_M32] = mn[0], mn[1], mn[2], mn[3], mn[4]
    g[G_I11 : G_I33 + 1] = mn[10:15]  # I11, I22, I23, I32, I33
    g[G_L1], g[G_L2], g[G_L3], g[G_DELTA], g[G_FALS] = op[0], op[1], op[2], op[4], op[7]
    g[G_W : G_W + 3] = ctrl.w
    g[G_P : G_P + 3] = ctrl.p
    g[G_KP : G_KP + 3] = ctrl.kp
    g[G_KQ : G_KQ + 3] = ctrl.kq
    g[G_K : G_K + 3] = ctrl.k
    g[G_IPW : G_IPW + 3] = ctrl.parameters()[16:19]
    g[G_OMEGA] = 0.0 if omega is None else omega
    g[G_DT] = options.dt
    g[G_NSTEPS] = options.n_steps
    d = options.divergence
    g[G_MAXSPEED], g[G_MAXYAW] = d.max_speed, d.max_yaw_rate
    g[G_MAXPOS], g[G_MAXOBS] = d.max_position_error, d.max_observer_state
    return Packed(x0, prm, g, np.ascontiguousarray(table), len(table), first.path.speed,
                  [r.n_vessels for r in runs])  # fmt: skip


def work_buffers(packed: Packed, W: int) -> np.ndarray:
    """The blocks' work buffers (n_blocks, N_ROWS * W); the last block is padded with
    copies of lane 0 (computed and discarded)."""
    n_blocks = -(-packed.lanes // W)
    idx = np.arange(n_blocks * W)
    idx[idx >= packed.lanes] = 0
    work = np.zeros((n_blocks, N_ROWS, W))
    x0 = packed.x0[:, idx].reshape(NX, n_blocks, W)
    prm = packed.prm[:, idx].reshape(N_PRM, n_blocks, W)
    work[:, R_X : R_X + NX] = x0.transpose(1, 0, 2)
    work[:, R_PRM : R_PRM + N_PRM] = prm.transpose(1, 0, 2)
    work[:, R_FAIL] = -1.0
    return work.reshape(n_blocks, N_ROWS * W)


def simd_simulate(runs, options: SimulationOptions, W: int = 4, threads: int | None = None,
                  fastmath: bool = False, libm_trig: bool = False):  # fmt: skip
    """Integrate the runs with the SIMD kernel.

    Returns ``(acc, fail_step, seconds)``: ``acc`` (n_runs, max vessels, len(METRICS)),
    NaN for diverged runs and padding; ``fail_step`` per run, the first step at which
    one of its vessels failed the divergence check (-1: none; the engine stops there);
    ``seconds`` the time in the kernel (s).
    """
    packed = runs if isinstance(runs, Packed) else pack_lanes(runs, options)
    _, batch = kernels(W, fastmath, libm_trig)
    work = work_buffers(packed, W)
    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads or numba.config.NUMBA_NUM_THREADS,
                                     numba.config.NUMBA_NUM_THREADS, work.shape[0])))  # fmt: skip
    try:
        t0 = time.perf_counter()
        with numba.parallel_chunksize(1):  # hand out blocks one at a time (a shared machine)
            batch(work, packed.g, packed.path, packed.n_seg, packed.speed)
        seconds = time.perf_counter() - t0
    finally:
        numba.set_num_threads(old)
    rows = work.reshape(-1, N_ROWS, W).transpose(1, 0, 2).reshape(N_ROWS, -1)[:, : packed.lanes]
    n_runs, v_max = len(packed.n_vessels), max(packed.n_vessels)
    acc = np.full((n_runs, v_max, N_ACC), np.nan)
    fail_step = np.full(n_runs, -1, dtype=np.int64)
    lane = 0
    for i, nv in enumerate(packed.n_vessels):
        fail = rows[R_FAIL, lane : lane + nv]
        if np.any(fail >= 0):
            fail_step[i] = int(fail[fail >= 0].min())
        else:
            acc[i, :nv] = rows[R_ACC : R_ACC + N_ACC, lane : lane + nv].T
        lane += nv
    return acc, fail_step, seconds


def engine_metrics(result) -> np.ndarray:
    """The engine's accumulators for :data:`METRICS`, shape (n_runs, vessels, len(METRICS))."""
    idx = [METRIC_FIELDS.index(name) for name in METRICS]
    return result.accumulators[..., idx]


def compare(acc_simd: np.ndarray, acc_engine: np.ndarray) -> dict[str, float]:
    """Largest relative difference per metric (|a - b| / |b|; 0 where both are 0)."""
    out = {}
    for k, name in enumerate(METRICS):
        a, b = acc_simd[..., k], acc_engine[..., k]
        scale = np.maximum(np.abs(b), 1e-300)
        both_nan = np.isnan(a) & np.isnan(b)  # a run diverged in both
        rel = np.where((a == b) | both_nan, 0.0, np.abs(a - b) / scale)
        out[name] = float(np.max(rel))  # NaN where only one of them diverged
    return out


# ---------------------------------------------------------------------------
# Is it vectorised?
# ---------------------------------------------------------------------------

_ARITH = ("vmul", "vadd", "vsub", "vdiv", "vsqrt", "vmax", "vmin", "vfmadd", "vfmsub", "vfnmadd",
          "vround", "vrndscale", "vand", "vxor", "vcmp", "vblendv")  # fmt: skip


def vector_report(W: int, packed: Packed, fastmath: bool = False, libm_trig: bool = False) -> dict:
    """Compile the block for W lanes and count what its machine code does in vectors.

    Counts, in the assembly of the block function, the arithmetic instructions on packed
    doubles in xmm (2 lanes), ymm (4) and zmm (8) registers, those on scalar doubles
    (``sd``), the square roots and divisions of each kind, the calls, and the LLVM IR's
    ``<N x double>`` vector types.
    """
    block, _ = kernels(W, fastmath, libm_trig)
    wk = work_buffers(packed, W)[0].copy()
    g = packed.g.copy()
    g[G_NSTEPS] = 1
    block(wk, g, packed.path, packed.n_seg, packed.speed)
    sig = block.signatures[0]
    asm = block.inspect_asm(sig)
    ir = block.inspect_llvm(sig)
    lines = [ln.strip() for ln in asm.splitlines()]
    ops = [ln for ln in lines if ln.startswith(_ARITH)]
    count = {"xmm_pd": 0, "ymm_pd": 0, "zmm_pd": 0, "scalar_sd": 0}
    for ln in ops:
        mnem = ln.split()[0]
        if mnem.endswith("sd"):
            count["scalar_sd"] += 1
        elif mnem.endswith("pd"):
            reg = "zmm" if "%zmm" in ln else "ymm" if "%ymm" in ln else "xmm"
            count[f"{reg}_pd"] += 1
    for name in ("vsqrtpd", "vdivpd", "vsqrtsd", "vdivsd"):
        count[name] = sum(1 for ln in ops if ln.split()[0] == name)
    count["calls"] = sum(1 for ln in lines if ln.startswith("call"))  # leader, sin/cos, NRT
    for n in (2, 4, 8, 16):
        count[f"ir_<{n} x double>"] = ir.count(f"<{n} x double>")
    return count


# ---------------------------------------------------------------------------
# The benchmark
# ---------------------------------------------------------------------------


def _c_yardstick(path: str, batch: int) -> dict:
    """Run the C yardstick script (it prints c_single_ms=... c_batch_runs_per_s=...)."""
    cmd = ["bash", path, str(batch)] if path.endswith(".sh") else [path, str(batch)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"the C yardstick {path} failed ({out.returncode}): {out.stderr[-500:]}")
    found = dict(re.findall(r"(c_single_ms|c_batch_runs_per_s)=([0-9.]+)", out.stdout))
    if len(found) != 2:
        raise SystemExit(f"the C yardstick {path} printed no figures: {out.stdout[-500:]}")
    return {k: float(v) for k, v in found.items()}


def _name(w: int, fastmath: bool, libm: bool) -> str:
    return f"W={w}" + (" fastmath" if fastmath else "") + (" libm" if libm else "")


def _fmt(values) -> str:
    return f"best {max(values):.1f}, median {statistics.median(values):.1f} runs/s"


def main(argv=None) -> None:
    from bench_engine import perturbed_runs

    import shoal
    from shoal.engine.simulation import simulate

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batch", type=int, default=1000, help="perturbed runs in the batch")
    ap.add_argument("--widths", default="1,2,4,8", help="lanes per block to try")
    ap.add_argument("--threads", type=int, default=2, help="threads for every contender")
    ap.add_argument("--repeat", type=int, default=3, help="rounds (best and median reported)")
    ap.add_argument("--check-runs", type=int, default=4, help="perturbed runs in the check")
    ap.add_argument("--fastmath", action="store_true", help="also time the fastmath variant")
    ap.add_argument(
        "--libm",
        action="store_true",
        help="also time W=4 with libm's sin/cos (bit-identical to the engine)",
    )
    ap.add_argument("--libm-check", action="store_true",
                    help="also run the batch at W=1 with libm's sin/cos and count the runs "
                         "bit-identical to the engine's")  # fmt: skip
    ap.add_argument("--c-yardstick", default=os.environ.get("SHOAL_C_YARDSTICK"),
                    help="script that prints c_single_ms=... c_batch_runs_per_s=... for a "
                         "batch size (default: $SHOAL_C_YARDSTICK)")  # fmt: skip
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    widths = [int(w) for w in args.widths.split(",")]
    variants = [(w, False, False) for w in widths]
    if args.libm:
        variants.append((4 if 4 in widths else max(widths), False, True))
    if args.fastmath:
        variants.append((max(widths), True, False))
    figures: dict = {"cpu": numba.config.CPU_NAME or "host", "threads": args.threads,
                     "batch": args.batch}  # fmt: skip

    sc = shoal.paper_scenario()
    paper = sc.run_for(sc.schemes[0])
    opts = SimulationOptions(record_interval=0, threads=args.threads)

    # correctness: the unperturbed paper run and a few perturbed ones, against the engine
    check = [paper] + perturbed_runs(args.check_runs, seed=1)
    ref = simulate(check, opts)
    ref_acc = engine_metrics(ref)
    packed_check = pack_lanes(check, opts)
    figures["check"] = {}
    for w, fm, lm in variants:
        t0 = time.perf_counter()
        kernels(w, fm, lm)
        acc, fail, _ = simd_simulate(packed_check, opts, w, args.threads, fm, lm)
        div = fail >= 0
        diff = compare(acc, ref_acc)
        name = _name(w, fm, lm)
        worst = max(diff, key=diff.get)
        iae = max(diff[k] for k in ("iae_x", "iae_y", "iae_ve"))
        figures["check"][name] = {
            "max_rel_diff": diff,
            "diverged_same": bool(np.array_equal(div, ref.diverged)),
            "compile_and_check_s": time.perf_counter() - t0,
        }
        print(f"check {name}: {len(check)} runs (paper + {args.check_runs} perturbed) against the "
              f"engine: max relative difference of IAE x_e, y_e, |v_e| {iae:.2e}; of all "
              f"{len(METRICS)} metrics {diff[worst]:.2e} ({worst}); divergence flags equal: "
              f"{np.array_equal(div, ref.diverged)}")  # fmt: skip
    figures["vectorised"] = {}
    for w, fm, lm in variants:
        rep = vector_report(w, packed_check, fm, lm)
        name = _name(w, fm, lm)
        figures["vectorised"][name] = rep
        print(f"machine code {name}: packed double ops xmm {rep['xmm_pd']}, ymm {rep['ymm_pd']}, "
              f"zmm {rep['zmm_pd']}; scalar sd {rep['scalar_sd']}; vsqrtpd {rep['vsqrtpd']}, "
              f"vdivpd {rep['vdivpd']}, vsqrtsd {rep['vsqrtsd']}, vdivsd {rep['vdivsd']}; IR "
              f"<2 x double> {rep['ir_<2 x double>']}, <4 x> {rep['ir_<4 x double>']}, "
              f"<8 x> {rep['ir_<8 x double>']}; calls {rep['calls']}")  # fmt: skip

    runs = perturbed_runs(args.batch)
    packed = pack_lanes(runs, opts)
    simulate(runs[:2], opts, lanes=False)  # load the engine's kernels
    simulate(runs[:2], opts)
    rates: dict[str, list[float]] = {}
    c_single = []
    last_acc = {}
    for rnd in range(args.repeat):
        if args.c_yardstick:
            c = _c_yardstick(args.c_yardstick, args.batch)
            rates.setdefault("C", []).append(c["c_batch_runs_per_s"])
            c_single.append(c["c_single_ms"])
        t0 = time.perf_counter()
        res = simulate(runs, opts, lanes=False)
        rates.setdefault("engine", []).append(args.batch / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        simulate(runs, opts)
        rates.setdefault("lanes", []).append(args.batch / (time.perf_counter() - t0))
        eng = engine_metrics(res)
        for w, fm, lm in variants:
            name = _name(w, fm, lm)
            acc, fail, sec = simd_simulate(packed, opts, w, args.threads, fm, lm)
            div = fail >= 0
            rates.setdefault(name, []).append(args.batch / sec)
            last_acc[name] = (acc, div)
        print(f"round {rnd + 1}: " + ", ".join(f"{k} {v[-1]:.1f}" for k, v in rates.items())
              + " runs/s")  # fmt: skip
    figures["runs_per_s"] = rates
    figures["diverged"] = {"engine": int(res.diverged.sum())}
    print(f"\nbatch of {args.batch} perturbed paper runs, {args.threads} threads, "
          f"{args.repeat} rounds:")  # fmt: skip
    if c_single:
        figures["c_single_ms"] = c_single
        print(f"  C yardstick ({args.c_yardstick}): {_fmt(rates['C'])}; one run best "
              f"{min(c_single):.1f} ms")  # fmt: skip
    print(f"  shoal's general engine (simulate, lanes=False, records off): "
          f"{_fmt(rates['engine'])}")  # fmt: skip
    print(f"  shoal's lane kernel (simulate, records off; bit-identical to the general engine): "
          f"{_fmt(rates['lanes'])}")  # fmt: skip
    best_name = max((k for k in rates if k.startswith("W=")), key=lambda k: max(rates[k]))
    for name in [k for k in rates if k.startswith("W=")]:
        r = rates[name]
        acc, div = last_acc[name]
        same = compare(np.where(res.diverged[:, None, None], np.nan, acc), eng)
        ratio = f"{max(r) / max(rates['engine']):.2f}x the engine"
        if "C" in rates:
            ratio += f", {max(r) / max(rates['C']):.2f}x C (median {statistics.median(r) / statistics.median(rates['C']):.2f}x)"  # noqa: E501
        figures.setdefault("batch_max_rel_diff_iae", {})[name] = max(
            same[k] for k in ("iae_x", "iae_y", "iae_ve")
        )
        figures["diverged"][name] = int(div.sum())
        print(f"  SIMD {name}{' (best)' if name == best_name else ''}: {_fmt(r)}; {ratio}; "
              f"diverged {int(div.sum())} (engine {int(res.diverged.sum())}); IAE against the "
              f"engine on all {args.batch} runs: max rel. diff "
              f"{figures['batch_max_rel_diff_iae'][name]:.1e}")  # fmt: skip
    figures["best"] = best_name
    if args.libm_check:
        simd_simulate(packed_check, opts, 1, args.threads, libm_trig=True)  # compile
        acc, fail, sec = simd_simulate(packed, opts, 1, args.threads, libm_trig=True)
        same = int(np.sum(np.all(acc == eng, axis=(1, 2))))
        figures["libm_check"] = {"bit_identical_runs": same, "runs_per_s": args.batch / sec}
        print(
            f"  SIMD W=1 with libm's sin/cos: {args.batch / sec:.1f} runs/s; runs whose "
            f"{len(METRICS)} metrics are bit-identical to the engine's: {same} of {args.batch}"
        )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
