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

Three modules: :mod:`shoal.engine.lane_stage` (the work buffer's layout and one RK4 stage),
:mod:`shoal.engine.lane_step` (checks, metrics and records per step, the time-only terms per
chunk, the blocks in parallel) and this one (what it covers, runs packed into blocks, the
chunks driven and the results unpacked).
"""

from __future__ import annotations

import math

import numpy as np

from shoal.control.controllers import Backstepping, _backstepping
from shoal.control.observers import (
    _ESO_KERNELS,
    _HGO_KERNELS,
    _NONE_KERNELS,
    ESO,
    HGO,
    NoObserver,
)
from shoal.engine.lane_stage import (
    N_CTRL,
    N_FAIL,
    N_PRM,
    N_ROWS,
    N_TIME,
    NX,
    OBS_ESO,
    OBS_HGO,
    OBS_NONE,
    P_CBAR,
    P_CTRL,
    P_DP33,
    P_EPS,
    P_HI,
    P_IN11,
    P_IN33,
    P_IP11,
    P_IP33,
    P_LO,
    P_MN11,
    P_MN33,
    P_MP11,
    P_NET,
    P_OBS,
    P_OKIND,
    P_SINE,
    R_ACC,
    R_DEAD,
    R_FAIL,
    R_PRM,
    R_X,
    R_ZERO,
    W,
)
from shoal.engine.lane_step import (
    advance_lanes,
    fold_distances,
    time_table,
)
from shoal.engine.options import (
    N_METRICS,
    STATUS_OK,
)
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
    return (
        table.tobytes(),
        table.shape,
        float(run.path.speed),
        frequencies(run).tobytes(),
    )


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
            prm[P_IP11 : P_IP33 + 1, lane] = [
                mp[I11],
                mp[I22],
                mp[I23],
                mp[I32],
                mp[I33],
            ]
            prm[P_MN11 : P_MN33 + 1, lane] = [
                mn[M11],
                mn[M22],
                mn[M23],
                mn[M32],
                mn[M33],
            ]
            prm[P_IN11 : P_IN33 + 1, lane] = [
                mn[I11],
                mn[I22],
                mn[I23],
                mn[I32],
                mn[I33],
            ]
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
        return any(jit.cache_dir().rglob("lane_step.advance_lanes-*.nbi"))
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
            time_table(
                n0,
                n1,
                settings,
                pack.omega,
                pack.table,
                len(pack.table),
                pack.speed,
                tt,
            )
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
