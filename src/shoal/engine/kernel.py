"""The compiled closed loop: per vessel, fixed-step RK4 over plant, observer and controller (all
evaluated in every stage), the actuator clip, recording at an interval, the online metric
accumulators (trapezoidal rule at every step) and the divergence check; runs in parallel over
the batch (prange).
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange, types

from shoal.control.controllers import CONTROL_SIGNATURE, wrap_angle
from shoal.control.observers import (
    DERIVATIVE_SIGNATURE,
    ESTIMATE_SIGNATURE,
    INIT_SIGNATURE,
)
from shoal.engine.jit import kernel
from shoal.engine.options import (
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
    N_CHANNELS,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_RUNAWAY,
)
from shoal.guidance.formation import desired_state
from shoal.guidance.path import LEADER_SIZE, leader_state
from shoal.model.disturbances import (
    time_disturbance,
    velocity_disturbance,
)
from shoal.model.vessel import (
    cbar_mul,
    m_inv_mul,
    mbar_mul,
    rigid_body_forces,
)

# ---------------------------------------------------------------------------
# Compiled kernel
# ---------------------------------------------------------------------------

_ARR1 = types.float64[::1]
_ARR2 = types.float64[:, ::1]
_ARR3 = types.float64[:, :, ::1]
_ARR4 = types.float64[:, :, :, ::1]
_KERNEL_SIGNATURE = types.void(
    types.FunctionType(INIT_SIGNATURE),
    types.FunctionType(ESTIMATE_SIGNATURE),
    types.FunctionType(DERIVATIVE_SIGNATURE),
    types.FunctionType(CONTROL_SIGNATURE),
    types.int64,  # n_obs
    _ARR3,  # model_nom (R, V, MODEL_SIZE)
    _ARR3,  # model_plant
    _ARR3,  # dist (R, V, DIST_SIZE)
    _ARR3,  # x0 (R, V, 6)
    _ARR3,  # eps (R, V, 3)
    _ARR3,  # limits (R, V, 6): tau_min, tau_max
    _ARR3,  # paths (R, S, SEG_SIZE)
    types.int64[::1],  # n_seg (R,)
    _ARR1,  # speed (R,)
    _ARR2,  # obs_p (R, Po)
    _ARR2,  # ctrl_p (R, Pc)
    _ARR1,  # settings
    _ARR4,  # records (R, n_rec, V, N_CHANNELS)
    _ARR3,  # metrics (R, V, N_METRICS)
    types.int64[::1],  # status (R,)
    _ARR2,  # fail (R, 9): t, vessel, eta, nu, status
)


@kernel
def _vessel_rhs(fns, vd, scr, t, xp, xo, dxp, dxo, want_out, out):
    """State derivative of one vessel at time t; its outputs (N_CHANNELS) if want_out."""
    obs_init, obs_est, obs_der, control = fns
    m, mp, dist, eps, lim, path, n_seg, speed, obs_p, ctrl_p = vd
    lead, ref, meas, th, cout, tau, tdist = scr
    if lead[LEADER_SIZE] != t:
        # time-only terms, shared by consecutive RK4 stages at the same time
        leader_state(path, n_seg, speed, t, lead)
        lead[LEADER_SIZE] = t
        desired_state(lead, eps, ref)
        time_disturbance(dist, t, tdist)
    psi = xp[2]
    u = xp[3]
    vv = xp[4]
    r = xp[5]
    c = math.cos(psi)
    s = math.sin(psi)
    meas[0] = xp[0]
    meas[1] = xp[1]
    meas[2] = psi
    meas[3] = c * u - s * vv
    meas[4] = s * u + c * vv
    meas[5] = r
    meas[6] = c
    meas[7] = s
    obs_est(obs_p, m, xo, meas, th)
    control(ctrl_p, m, t, meas, ref, th, cout)
    for j in range(3):
        tau[j] = min(max(cout[j], lim[j]), lim[3 + j])
    # plant: M_p nu_dot = tau + tau_d - tau_g - C(nu) nu - D nu
    dd0, dd1, dd2 = velocity_disturbance(dist, u, vv, r)
    cd0, cd1, cd2 = rigid_body_forces(mp, u, vv, r)
    a0, a1, a2 = m_inv_mul(
        mp,
        tau[0] + dd0 + tdist[0] - cd0,
        tau[1] + dd1 + tdist[1] - cd1,
        tau[2] + dd2 + tdist[2] - cd2,
    )
    dxp[0] = meas[3]
    dxp[1] = meas[4]
    dxp[2] = r
    dxp[3] = a0
    dxp[4] = a1
    dxp[5] = a2
    obs_der(obs_p, m, t, xo, meas, tau, dxo)
    if want_out:
        for j in range(3):
            out[0 + j] = xp[j]
            out[3 + j] = xp[3 + j]
            out[6 + j] = ref[j]
            out[12 + j] = cout[3 + j]
            out[15 + j] = cout[j]
            out[18 + j] = tau[j]
            out[24 + j] = th[j]
        out[9] = xp[0] - ref[0]
        out[10] = xp[1] - ref[1]
        out[11] = wrap_angle(psi - ref[2])
        # theta = R tau - Mbar eta_ddot - Cbar(eta_dot) eta_dot, eta_ddot = R (S(r) nu + nu_dot)
        b0 = -r * vv + a0
        b1 = r * u + a1
        e0 = c * b0 - s * b1
        e1 = s * b0 + c * b1
        mb0, mb1, mb2 = mbar_mul(m, c, s, e0, e1, a2)
        cb0, cb1, cb2 = cbar_mul(m, c, s, meas[3], meas[4], r, meas[3], meas[4], r)
        out[21] = c * tau[0] - s * tau[1] - mb0 - cb0
        out[22] = s * tau[0] + c * tau[1] - mb1 - cb1
        out[23] = tau[2] - mb2 - cb2


@kernel
def _accumulate(o, a, lim, t, weight, settings):
    """Add one sample (time t, quadrature weight) of a vessel's outputs to its accumulators."""
    ex = o[9]
    ey = o[10]
    ep = o[11]
    ve = math.sqrt(o[12] * o[12] + o[13] * o[13] + o[14] * o[14])
    a[0] += weight * abs(ex)
    a[1] += weight * abs(ey)
    a[2] += weight * abs(ep)
    a[3] += weight * ve
    a[4] += weight * ex * ex
    a[5] += weight * ey * ey
    a[6] += weight * ep * ep
    a[7] += weight * ve * ve
    pos = math.sqrt(ex * ex + ey * ey)
    a[26] += weight * pos
    if pos > settings[_S_FORM]:
        a[17] = t
    # time_formed: first time within the formation threshold; time_left: first time
    # after that beyond the lost threshold (-1 until it happens; see metrics.metrics_table)
    if a[29] < 0.0:
        if pos <= settings[_S_FORM]:
            a[29] = t
    elif a[30] < 0.0 and pos > settings[_S_LOST]:
        a[30] = t
    for j in range(3):
        tj = o[18 + j]
        a[8 + j] = max(a[8 + j], abs(tj))
        a[11 + j] += weight * abs(tj)
        tc = o[15 + j]
        if tc <= lim[j] or tc >= lim[3 + j]:
            a[14 + j] += weight
        a[22 + j] = max(a[22 + j], abs(tc))
    d0 = o[24] - o[21]
    d1 = o[25] - o[22]
    d2 = o[26] - o[23]
    est = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    a[18] += weight * est
    a[19] += weight * est * est
    trans = settings[_S_TRANS]
    if t >= trans:
        # trapezoid over [transient, T]: the first sample in it has half weight
        wa = 0.5 * settings[_S_DT] if t - settings[_S_DT] < trans else weight
        a[20] = max(a[20], est)
        a[21] += wa * est
        a[28] += wa
        if est < settings[_S_EST]:
            a[27] += wa


@kernel
def _check(xp, xo, out, settings):
    """Status of a vessel's state after a step: 0 healthy, else non-finite or runaway."""
    for j in range(6):
        if not math.isfinite(xp[j]):
            return STATUS_NONFINITE
    for j in range(xo.shape[0]):
        if not math.isfinite(xo[j]):
            return STATUS_NONFINITE
    if abs(xp[3]) > settings[_S_MAXSPEED] or abs(xp[4]) > settings[_S_MAXSPEED]:
        return STATUS_RUNAWAY
    if abs(xp[5]) > settings[_S_MAXYAW]:
        return STATUS_RUNAWAY
    if abs(out[9]) > settings[_S_MAXPOS] or abs(out[10]) > settings[_S_MAXPOS]:
        return STATUS_RUNAWAY
    for j in range(xo.shape[0]):
        if abs(xo[j]) > settings[_S_MAXOBS]:
            return STATUS_RUNAWAY
    return STATUS_OK


@kernel(_nrt=True)
def _simulate_vessel(fns, n_obs, vd, x0, settings, rec, acc, xy, fail_row):
    """Integrate one follower over the whole horizon; returns (status, failure step).

    The followers of a run interact only through the shared leader, so each is
    integrated on its own; ``xy`` keeps its position at every step for the
    run's inter-vessel distances.
    """
    obs_init, obs_est, obs_der, control = fns
    m = vd[0]
    lim = vd[4]
    dt = settings[_S_DT]
    n_steps = int(settings[_S_NSTEPS])
    rec_every = int(settings[_S_REC])
    lead = np.full(LEADER_SIZE + 1, np.nan)  # last slot: time of the cached values
    scr = (lead, np.empty(9), np.empty(8), np.empty(3), np.empty(6), np.empty(3), np.empty(3))
    meas = scr[2]
    xp = x0.copy()
    xo = np.zeros(n_obs)
    c = math.cos(xp[2])
    s = math.sin(xp[2])
    for j in range(3):
        meas[j] = xp[j]
    meas[3] = c * xp[3] - s * xp[4]
    meas[4] = s * xp[3] + c * xp[4]
    meas[5] = xp[5]
    meas[6] = c
    meas[7] = s
    obs_init(vd[8], m, meas, xo)
    kp1 = np.empty(6)
    kp2 = np.empty(6)
    kp3 = np.empty(6)
    kp4 = np.empty(6)
    ko1 = np.empty(n_obs)
    ko2 = np.empty(n_obs)
    ko3 = np.empty(n_obs)
    ko4 = np.empty(n_obs)
    sp = np.empty(6)
    so = np.empty(n_obs)
    out = np.empty(N_CHANNELS)
    for k in range(acc.shape[0]):
        acc[k] = 0.0
    acc[29] = -1.0  # time_formed, time_left: not yet
    acc[30] = -1.0
    h2 = 0.5 * dt
    h6 = dt / 6.0
    r_i = 0
    for n in range(n_steps + 1):
        t = n * dt
        _vessel_rhs(fns, vd, scr, t, xp, xo, kp1, ko1, True, out)
        code = _check(xp, xo, out, settings)
        if code != STATUS_OK:
            fail_row[0] = t
            for j in range(6):
                fail_row[2 + j] = xp[j]
            fail_row[8] = code
            return code, n
        xy[n, 0] = xp[0]
        xy[n, 1] = xp[1]
        weight = dt if (0 < n < n_steps) else h2
        _accumulate(out, acc, lim, t, weight, settings)
        if rec_every > 0 and n % rec_every == 0:
            for k in range(N_CHANNELS):
                rec[r_i, k] = out[k]
            r_i += 1
        if n == n_steps:
            break
        for j in range(6):
            sp[j] = xp[j] + h2 * kp1[j]
        for j in range(n_obs):
            so[j] = xo[j] + h2 * ko1[j]
        _vessel_rhs(fns, vd, scr, t + h2, sp, so, kp2, ko2, False, out)
        for j in range(6):
            sp[j] = xp[j] + h2 * kp2[j]
        for j in range(n_obs):
            so[j] = xo[j] + h2 * ko2[j]
        _vessel_rhs(fns, vd, scr, t + h2, sp, so, kp3, ko3, False, out)
        for j in range(6):
            sp[j] = xp[j] + dt * kp3[j]
        for j in range(n_obs):
            so[j] = xo[j] + dt * ko3[j]
        _vessel_rhs(fns, vd, scr, t + dt, sp, so, kp4, ko4, False, out)
        for j in range(6):
            xp[j] += h6 * (kp1[j] + 2.0 * (kp2[j] + kp3[j]) + kp4[j])
        for j in range(n_obs):
            xo[j] += h6 * (ko1[j] + 2.0 * (ko2[j] + ko3[j]) + ko4[j])
    return STATUS_OK, n_steps + 1


@kernel(_nrt=True)
def _simulate_run(fns, n_obs, run, x0, settings, records, metrics, fail_row):
    """Integrate every follower of one run; returns the run's status."""
    m_nom, m_pl, dist, eps, lim, path, n_seg, speed, obs_p, ctrl_p = run
    n_v = x0.shape[0]
    n_steps = int(settings[_S_NSTEPS])
    rec_every = int(settings[_S_REC])
    xy = np.empty((n_v, n_steps + 1, 2))
    status = STATUS_OK
    first_bad = n_steps + 1
    tmp_fail = np.empty(9)
    for v in range(n_v):
        vd = (m_nom[v], m_pl[v], dist[v], eps[v], lim[v], path, n_seg, speed, obs_p, ctrl_p)
        code, n_bad = _simulate_vessel(
            fns, n_obs, vd, x0[v], settings, records[:, v, :], metrics[v], xy[v], tmp_fail
        )
        if code != STATUS_OK and n_bad < first_bad:
            status = code
            first_bad = n_bad
            for k in range(9):
                fail_row[k] = tmp_fail[k]
            fail_row[1] = v
    if status != STATUS_OK:
        first_rec = (first_bad + rec_every - 1) // rec_every if rec_every > 0 else 0
        for k in range(first_rec, records.shape[0]):
            records[k] = np.nan
        return status
    for v in range(n_v):
        metrics[v, 25] = np.inf
    for n in range(n_steps + 1):
        for v in range(n_v):
            for w in range(v + 1, n_v):
                dx = xy[w, n, 0] - xy[v, n, 0]
                dy = xy[w, n, 1] - xy[v, n, 1]
                d = math.sqrt(dx * dx + dy * dy)
                if d < metrics[v, 25]:
                    metrics[v, 25] = d
                if d < metrics[w, 25]:
                    metrics[w, 25] = d
    return status


@kernel(_KERNEL_SIGNATURE, parallel=True, _nrt=True)
def _simulate_batch(
    obs_init, obs_est, obs_der, control, n_obs, model_nom, model_plant, dist, x0, eps,
    limits, paths, n_seg, speed, obs_p, ctrl_p, settings, records, metrics, status, fail,
):  # fmt: skip
    fns = (obs_init, obs_est, obs_der, control)
    for i in prange(x0.shape[0]):
        run = (
            model_nom[i], model_plant[i], dist[i], eps[i], limits[i], paths[i], n_seg[i],
            speed[i], obs_p[i], ctrl_p[i],
        )  # fmt: skip
        status[i] = _simulate_run(fns, n_obs, run, x0[i], settings, records[i], metrics[i], fail[i])
