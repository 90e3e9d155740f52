"""The lane kernel's step loop: checks, metrics and records per step, the time-only terms
once per chunk, and the blocks in parallel.

See :mod:`shoal.engine.lanes` for what the lane kernel is and covers; the stage itself is in
:mod:`shoal.engine.lane_stage`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange, types

from shoal.engine.jit import kernel
from shoal.engine.lane_stage import (
    N_TIME,
    NX,
    O_C,
    O_E,
    O_REF,
    O_S,
    O_TAU,
    O_TC,
    O_TH,
    O_VE,
    P_CBAR,
    P_HI,
    P_LO,
    P_MN11,
    P_MN22,
    P_MN23,
    P_MN32,
    P_MN33,
    R_ACC,
    R_DEAD,
    R_FAIL,
    R_K1,
    R_K2,
    R_K3,
    R_K4,
    R_OUT,
    R_PRM,
    R_X,
    R_ZERO,
    S_LEAD,
    S_TSIN,
    W,
    _cbar_self,
    _mbar_mul,
    _sample,
    _stage,
    _stage_held,
)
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
    STATUS_NONFINITE,
    STATUS_RUNAWAY,
)
from shoal.guidance.path import (
    LEADER_SIZE,
    leader_state,
)
from shoal.model.disturbances import (
    N_SINE,
)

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


@kernel(inline="always")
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
    mb0, mb1, mb2 = _mbar_mul(m11, m22, m23, m32, m33, c, s, e0, e1, a2)
    cb0, cb1, cb2 = _cbar_self(m11, m22, m32, full, c, s, ed0, ed1, r)
    t0 = wk[(o + O_TAU) * W + j]
    t1 = wk[(o + O_TAU + 1) * W + j]
    t2 = wk[(o + O_TAU + 2) * W + j]
    return (c * t0 - s * t1 - mb0 - cb0, s * t0 + c * t1 - mb1 - cb1, t2 - mb2 - cb2)


@kernel(inline="always")
def _add(wk, row, j, x, cond):
    """wk[row, j] += x where cond (a select, so that the lane loop stays branch-free)."""
    old = wk[row * W + j]
    wk[row * W + j] = old + x if cond else old


@kernel(inline="always")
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
        _put(
            wk,
            a + 30,
            j,
            t,
            live & (formed >= 0.0) & (wk[(a + 30) * W + j] < 0.0) & (pos > lost),
        )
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
