"""The simulation engine: fixed-step RK4 over the closed loop, compiled with Numba, batched.

For each run (one fleet of followers with its scheme) and each RK4 stage the
engine evaluates, per vessel, the whole loop at the stage's state and time::

    leader (path) -> formation eta_d -> observer theta_hat -> controller tau_c
    -> actuator clip tau (Eq. 38) -> plant nu_dot (Eq. 2, plant parameters)
    -> observer dz/dt (nominal model, applied tau)

so plant, observer and controller are integrated together with classical
4th-order Runge-Kutta at step ``dt``. Runs are independent and are spread over
all cores (``numba.prange``); runs with the same observer and controller
functions share one compiled kernel, which Numba caches on disk.

At every step the engine accumulates metrics (trapezoidal rule over the steps,
see :mod:`shoal.metrics`) and, every ``record_interval``, records eta, nu,
eta_d, eta_e, v_e, tau_c, tau, theta and theta_hat. It stops a run whose state
becomes non-finite or runs away (speed, yaw rate, position error or observer
state beyond :class:`DivergenceCriteria`) and reports time, vessel and state.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction

import numba
import numpy as np
from numba import prange, types

from ._jit import kernel
from .controllers import CONTROL_SIGNATURE, Controller, wrap_angle
from .disturbances import (
    DIST_SIZE,
    PAPER_DISTURBANCE,
    DisturbanceModel,
    time_disturbance,
    velocity_disturbance,
)
from .formation import desired_state
from .observers import DERIVATIVE_SIGNATURE, ESTIMATE_SIGNATURE, INIT_SIGNATURE, Observer
from .path import LEADER_SIZE, SEG_SIZE, Path, leader_state
from .vessel import (
    MODEL_SIZE,
    CbarReading,
    VesselParameters,
    cbar_mul,
    m_inv_mul,
    mbar_mul,
    model_vector,
    rigid_body_forces,
)

__all__ = [
    "Run",
    "SimulationOptions",
    "DivergenceCriteria",
    "BatchResult",
    "SimulationDiverged",
    "simulate",
    "CHANNELS",
    "METRIC_FIELDS",
    "MAX_STEPS",
    "step_count",
    "run_cost",
    "count_text",
]

CHANNELS: dict[str, tuple[int, str, str]] = {
    "eta": (0, "earth-frame pose [x, y, psi]", "m, m, rad"),
    "nu": (3, "body velocity [u, v, r]", "m/s, m/s, rad/s"),
    "eta_d": (6, "desired pose (Eq. 4)", "m, m, rad"),
    "eta_e": (9, "pose error eta - eta_d, heading wrapped (Eq. 13)", "m, m, rad"),
    "v_e": (12, "velocity error eta_dot - v_d (Eq. 15)", "m/s, m/s, rad/s"),
    "tau_c": (15, "commanded force and torque (Eq. 17)", "N, N, N m"),
    "tau": (18, "applied force and torque after the actuator clip (Eq. 38)", "N, N, N m"),
    "theta": (21, "true compound disturbance (Eq. 3, nominal model)", "N, N, N m"),
    "theta_hat": (24, "observer estimate of theta", "N, N, N m"),
}
"""Recorded channels: name -> (offset, meaning, units); each has 3 components."""
N_CHANNELS = 27

METRIC_FIELDS: tuple[str, ...] = (
    "iae_x", "iae_y", "iae_psi", "iae_ve",
    "ise_x", "ise_y", "ise_psi", "ise_ve",
    "peak_tau_u", "peak_tau_v", "peak_tau_r",
    "int_abs_tau_u", "int_abs_tau_v", "int_abs_tau_r",
    "sat_time_u", "sat_time_v", "sat_time_r",
    "last_time_outside",
    "iae_est", "ise_est", "max_est_after", "int_est_after",
    "peak_tau_c_u", "peak_tau_c_v", "peak_tau_c_r",
    "min_distance", "iae_pos", "time_est_below", "time_after",
    "time_formed", "time_left",
)  # fmt: skip
"""Per-vessel accumulators of the kernel (raw integrals, peaks and times; see metrics)."""
N_METRICS = len(METRIC_FIELDS)
_MI = {name: i for i, name in enumerate(METRIC_FIELDS)}

# settings vector layout
_S_DT, _S_NSTEPS, _S_REC, _S_FORM, _S_TRANS, _S_EST = range(6)
_S_MAXSPEED, _S_MAXYAW, _S_MAXPOS, _S_MAXOBS = range(6, 10)
_S_LOST = 10
_N_SETTINGS = 11

MAX_STEPS = 100_000_000
"""Most RK4 steps a run may take (t_end / dt): about a minute of engine time per vessel."""
_STEP_SECONDS = 0.55e-6
# engine time per vessel and RK4 step on one core: the paper's run (3 vessels, 31416
# steps) takes about 50 ms (README, Speed); only for the estimates in messages
RECORD_BYTES = N_CHANNELS * 8
"""Bytes of one record of one vessel (27 float64 channels)."""


def step_count(t_end: float, dt: float) -> int:
    """round(t_end / dt): the number of RK4 steps, exact for any positive floats.

    Below 2^53 this is the engine's historical count, the float quotient rounded
    (it differs from the exact quotient's rounding only within an ulp of a
    half-integer, and changing it would change results). Above, or where the
    float quotient overflows (dt = 5e-324), the quotient of the two floats is
    taken exactly as a fraction, so the count is the true one, never inf.
    """
    ratio = t_end / dt
    if math.isfinite(ratio) and ratio < 2**53:
        return int(round(ratio))
    return round(Fraction(t_end) / Fraction(dt))


def count_text(n: int | Fraction) -> str:
    """An exact count or amount in words: ``1,234,567``, or ``6.18e+325`` past 1e15.

    Works for integers and fractions too large for a float (dt = 5e-324).
    """
    if n < 10**15:
        return f"{int(n):,}" if n == int(n) else f"{float(n):.3g}"
    digits = str(int(n))
    return f"{digits[0]}.{digits[1:3]}e+{len(digits) - 1}"


def _duration(seconds: Fraction) -> str:
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            value = seconds / Fraction(size)
            return f"{float(value):.3g} {unit}" if value < 10**15 else f"{count_text(value)} {unit}"
    return f"{float(seconds):.2g} s"


def _size(n_bytes: int) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20)):
        if n_bytes >= size:
            value = Fraction(n_bytes, size)
            return f"{float(value):.3g} {unit}" if value < 10**15 else f"{count_text(value)} {unit}"
    return f"{n_bytes} bytes"


def run_cost(n_steps: int, record_every: int, n_vessels: int = 1, n_runs: int = 1) -> str:
    """Words estimating a batch's engine time (one core) and its records' memory.

    Exact integer arithmetic: ``n_steps`` may be far beyond a float (dt = 5e-324).
    """
    work = n_steps * n_vessels * n_runs
    cost = f"about {_duration(work * Fraction(_STEP_SECONDS))} of engine time"
    if record_every:
        size = (n_steps // record_every + 1) * n_vessels * n_runs * RECORD_BYTES
        cost += f" and {_size(size)} of records"
    what = f"{n_runs} run{'s' * (n_runs != 1)} of {n_vessels} vessel{'s' * (n_vessels != 1)}"
    return f"{cost} for {what}"


def _record_ratio_problem(record_interval: float, dt: float) -> str | None:
    """Why record_interval is not a whole multiple of dt (>= 1), or None."""
    ratio = record_interval / dt
    if math.isfinite(ratio):
        bad = abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1
    else:  # dt = 5e-324: compare exactly
        exact = Fraction(record_interval) / Fraction(dt)
        bad = abs(exact - round(exact)) > Fraction(1, 10**6)
    return "must be a whole multiple of dt" if bad else None


STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_RUNAWAY = 2


class SimulationDiverged(RuntimeError):  # noqa: N818 (the field's word)
    """A run's state became non-finite or ran away; the message says when, where, what."""


@dataclass(frozen=True)
class DivergenceCriteria:
    """When a run counts as diverged (besides any non-finite value).

    Attributes:
        max_speed: |u| or |v| above this (m/s).
        max_yaw_rate: |r| above this (rad/s).
        max_position_error: |x - x_d| or |y - y_d| above this (m).
        max_observer_state: any observer state above this in magnitude.
    """

    max_speed: float = 50.0
    max_yaw_rate: float = 20.0
    max_position_error: float = 1.0e4
    max_observer_state: float = 1.0e6


@dataclass(frozen=True)
class SimulationOptions:
    """Integration and recording settings.

    Attributes:
        dt: RK4 step (s). The SC knee (p - w = 0.01) needs 0.02 s or less.
        t_end: final time (s).
        record_interval: time between records (s), a multiple of dt; 0 records nothing.
        formation_threshold: position-error norm (m) under which a vessel counts as
            in formation; time to formation is the last time it was above.
        transient: time (s) after which observer-error statistics are taken.
        estimation_threshold: |theta_hat - theta| (N) counted as a good estimate.
        divergence: :class:`DivergenceCriteria`.
        threads: worker threads (None: all cores).
        lost_threshold: position-error norm (m) beyond which a vessel that had formed
            counts as having lost the formation (:func:`shoal.metrics.metrics_table`).
    """

    dt: float = 0.01
    t_end: float = 100 * math.pi
    record_interval: float = 0.05
    formation_threshold: float = 0.5
    transient: float = 100.0
    estimation_threshold: float = 0.02
    divergence: DivergenceCriteria = field(default_factory=DivergenceCriteria)
    threads: int | None = None
    lost_threshold: float = 5.0

    def __post_init__(self) -> None:
        if not (self.lost_threshold > 0):
            raise ValueError(f"lost_threshold must be positive (m), got {self.lost_threshold}")
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"dt must be a positive step in seconds, got {self.dt}")
        if not (self.t_end > 0 and math.isfinite(self.t_end)):
            raise ValueError(f"t_end must be positive (s), got {self.t_end}")
        if not (self.record_interval >= 0 and math.isfinite(self.record_interval)):
            raise ValueError(f"record_interval must be >= 0 s, got {self.record_interval}")
        n = step_count(self.t_end, self.dt)
        if n < 1:
            raise ValueError(f"dt ({self.dt:g} s) must not exceed t_end ({self.t_end:g} s)")
        if self.record_interval > 0 and _record_ratio_problem(self.record_interval, self.dt):
            raise ValueError(
                f"record_interval ({self.record_interval} s) must be a whole multiple of "
                f"dt ({self.dt} s)"
            )
        if n > MAX_STEPS:
            raise ValueError(
                f"t_end / dt = {count_text(n)} steps (t_end = {self.t_end:g} s, dt = "
                f"{self.dt:g} s); expected at most {MAX_STEPS:,}: "
                f"{run_cost(n, self.record_every)}; a larger dt or a shorter t_end"
            )
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")

    @property
    def n_steps(self) -> int:
        return step_count(self.t_end, self.dt)

    @property
    def record_every(self) -> int:
        return step_count(self.record_interval, self.dt) if self.record_interval > 0 else 0

    @property
    def n_records(self) -> int:
        return self.n_steps // self.record_every + 1 if self.record_every else 0

    def settings_vector(self) -> np.ndarray:
        d = self.divergence
        return np.array(
            [
                self.dt, self.n_steps, self.record_every, self.formation_threshold,
                self.transient, self.estimation_threshold, d.max_speed, d.max_yaw_rate,
                d.max_position_error, d.max_observer_state, self.lost_threshold,
            ]
        )  # fmt: skip


@dataclass(frozen=True)
class Run:
    """One simulation: a fleet of followers, its leader path and its scheme.

    Attributes:
        nominal: per-vessel nominal parameters (used by observer and controller).
        plant: per-vessel true parameters (used by the plant).
        eta0, nu0: initial pose and velocity, shape (n_vessels, 3).
        offsets: formation offsets eps_i, shape (n_vessels, 3).
        path: the virtual leader's path.
        tau_max: actuator limits (N, N, N m), shape (3,) or (n_vessels, 3);
            tau_min defaults to -tau_max.
        observer, controller: the scheme.
        disturbance: a DisturbanceModel, or one per vessel.
        cbar: the Cbar reading of the nominal model.
        label: name of the scheme (for tables and plots).
        tau_min: lower actuator limits; None means -tau_max.
    """

    nominal: Sequence[VesselParameters]
    plant: Sequence[VesselParameters]
    eta0: np.ndarray
    nu0: np.ndarray
    offsets: np.ndarray
    path: Path
    tau_max: np.ndarray
    observer: Observer
    controller: Controller
    disturbance: DisturbanceModel | Sequence[DisturbanceModel] = PAPER_DISTURBANCE
    cbar: CbarReading = CbarReading.KINEMATIC
    label: str = "run"
    tau_min: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.nominal)
        if n < 1:
            raise ValueError("a run needs at least one vessel")
        if len(self.plant) != n:
            raise ValueError(f"plant has {len(self.plant)} vessels, nominal has {n}")
        for name in ("eta0", "nu0", "offsets"):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite")
            object.__setattr__(self, name, arr)
        tmax = np.broadcast_to(np.array(self.tau_max, dtype=float), (n, 3)).copy()
        tmin = (
            -tmax
            if self.tau_min is None
            else np.broadcast_to(np.array(self.tau_min, dtype=float), (n, 3)).copy()
        )
        if not np.all(tmax > tmin):
            raise ValueError(f"tau_max must exceed tau_min on every channel, got {tmax}, {tmin}")
        object.__setattr__(self, "tau_max", tmax)
        object.__setattr__(self, "tau_min", tmin)
        dist = self.disturbance
        if isinstance(dist, DisturbanceModel):
            dist = (dist,) * n
        if len(dist) != n:
            raise ValueError(f"disturbance must be one model or {n}, got {len(dist)}")
        object.__setattr__(self, "disturbance", tuple(dist))
        object.__setattr__(self, "nominal", tuple(self.nominal))
        object.__setattr__(self, "plant", tuple(self.plant))
        object.__setattr__(self, "cbar", CbarReading(self.cbar))

    @property
    def n_vessels(self) -> int:
        return len(self.nominal)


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


# ---------------------------------------------------------------------------
# Python front end
# ---------------------------------------------------------------------------


@dataclass
class BatchResult:
    """What :func:`simulate` returns, for runs in input order.

    Attributes:
        runs: the runs.
        options: the options used.
        time: record times (s), shape (n_records,).
        records: shape (n_runs, n_records, n_vessels, 27): see :data:`CHANNELS`.
            NaN after a divergence. Runs with fewer vessels are padded with NaN.
        accumulators: shape (n_runs, n_vessels, len(METRIC_FIELDS)).
        status: 0 ok, 1 non-finite, 2 runaway, per run.
        failure: per run (time, vessel, eta, nu, status) at the failure (NaN if none).
        wall_time: seconds spent in the kernels.
    """

    runs: list[Run]
    options: SimulationOptions
    time: np.ndarray
    records: np.ndarray
    accumulators: np.ndarray
    status: np.ndarray
    failure: np.ndarray
    wall_time: float

    @property
    def diverged(self) -> np.ndarray:
        """Boolean per run."""
        return self.status != STATUS_OK

    def failure_message(self, i: int) -> str:
        """Human-readable description of run i's divergence ('' if it did not diverge)."""
        if not self.diverged[i]:
            return ""
        f = self.failure[i]
        kind = "non-finite state" if int(f[8]) == STATUS_NONFINITE else "runaway state"
        v = int(f[1])
        eta = ", ".join(f"{x:.4g}" for x in f[2:5])
        nu = ", ".join(f"{x:.4g}" for x in f[5:8])
        return (
            f"run {i} ({self.runs[i].label}) diverged at t = {f[0]:.2f} s: {kind} in "
            f"vessel {v + 1}, eta = [{eta}], nu = [{nu}]"
        )

    def raise_on_divergence(self) -> None:
        """Raise :class:`SimulationDiverged` naming every diverged run."""
        msgs = [self.failure_message(i) for i in np.flatnonzero(self.diverged)]
        if msgs:
            raise SimulationDiverged("; ".join(msgs))

    def channel(self, name: str) -> np.ndarray:
        """Records of one channel, shape (n_runs, n_records, n_vessels, 3)."""
        off = CHANNELS[name][0]
        return self.records[..., off : off + 3]


def _kernel_args(observer: Observer, controller: Controller):
    for part, n in ((observer, observer.n_parameters), (controller, controller.n_parameters)):
        got = len(part.parameters())
        if n is not None and got != n:
            raise ValueError(
                f"{type(part).__name__}.parameters() has {got} values, its kernels read {n}"
            )
    ok = observer.kernels()
    fns = (ok.init, ok.estimate, ok.derivative, controller.kernel())
    sigs = (INIT_SIGNATURE, ESTIMATE_SIGNATURE, DERIVATIVE_SIGNATURE, CONTROL_SIGNATURE)
    for fn, sig in zip(fns, sigs, strict=True):
        if not isinstance(fn, numba.core.registry.CPUDispatcher):
            raise TypeError(
                f"{type(observer).__name__}/{type(controller).__name__}: kernel {fn!r} must be "
                "a numba.njit function"
            )
        fn.compile(sig.args)
    return fns


def simulate(runs: Run | Sequence[Run], options: SimulationOptions | None = None) -> BatchResult:
    """Simulate runs in one call, in parallel over all cores.

    Runs are grouped by (observer, controller) kernels and vessel count; each
    group is one call of the compiled kernel. The result is deterministic:
    runs do not share state, so a batch gives exactly the numbers of the same
    runs made one by one.
    """
    if isinstance(runs, Run):
        runs = [runs]
    runs = list(runs)
    if not runs:
        raise ValueError("simulate needs at least one run")
    options = options or SimulationOptions()
    n_rec = options.n_records
    v_max = max(r.n_vessels for r in runs)
    records = np.full((len(runs), n_rec, v_max, N_CHANNELS), np.nan)
    acc = np.full((len(runs), v_max, N_METRICS), np.nan)
    status = np.zeros(len(runs), dtype=np.int64)
    failure = np.full((len(runs), 9), np.nan)
    settings = options.settings_vector()

    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        ok = r.observer.kernels()
        key = (id(ok.init), id(ok.estimate), id(ok.derivative), id(r.controller.kernel()),
               r.observer.n_states, r.n_vessels, len(r.observer.parameters()),
               len(r.controller.parameters()))  # fmt: skip
        groups.setdefault(key, []).append(i)

    old_threads = numba.get_num_threads()
    threads = min(options.threads or numba.config.NUMBA_NUM_THREADS, numba.config.NUMBA_NUM_THREADS)
    wall = 0.0
    try:
        for idx in groups.values():
            grp = [runs[i] for i in idx]
            first = grp[0]
            # no more threads than runs: an idle pool costs a single run ~50% here
            numba.set_num_threads(max(1, min(threads, len(grp))))
            fns = _kernel_args(first.observer, first.controller)
            packed = _pack(grp)
            g_rec = np.empty((len(grp), n_rec, first.n_vessels, N_CHANNELS))
            g_acc = np.empty((len(grp), first.n_vessels, N_METRICS))
            g_status = np.zeros(len(grp), dtype=np.int64)
            g_fail = np.full((len(grp), 9), np.nan)
            t0 = _time.perf_counter()
            try:
                # runs differ in cost (saturation, divergence): hand them out one at a time
                with numba.parallel_chunksize(1):
                    _simulate_batch(*fns, first.observer.n_states, *packed, settings, g_rec,
                                    g_acc, g_status, g_fail)  # fmt: skip
            except SystemError as exc:  # an exception raised inside a compiled plugin
                raise RuntimeError(
                    f"the kernels of {type(first.observer).__name__}/"
                    f"{type(first.controller).__name__} raised inside the engine ({exc}); "
                    "compile observer and controller kernels with @shoal.kernel, whose NumPy "
                    "error model turns a division by zero into inf/nan (reported as divergence)"
                ) from exc
            wall += _time.perf_counter() - t0
            for k, i in enumerate(idx):
                records[i, :, : first.n_vessels] = g_rec[k]
                acc[i, : first.n_vessels] = g_acc[k]
                status[i] = g_status[k]
                failure[i] = g_fail[k]
    finally:
        numba.set_num_threads(old_threads)
    acc[status != STATUS_OK] = np.nan
    time = np.arange(n_rec) * options.record_every * options.dt
    return BatchResult(runs, options, time, records, acc, status, failure, wall)


def _pack(grp: list[Run]):
    """Stack a group's runs into the kernel's arrays."""
    n_r, n_v = len(grp), grp[0].n_vessels
    model_nom = np.empty((n_r, n_v, MODEL_SIZE))
    model_plant = np.empty((n_r, n_v, MODEL_SIZE))
    dist = np.empty((n_r, n_v, DIST_SIZE))
    x0 = np.empty((n_r, n_v, 6))
    eps = np.empty((n_r, n_v, 3))
    limits = np.empty((n_r, n_v, 6))
    s_max = max(len(r.path.segments) for r in grp)
    paths = np.zeros((n_r, s_max, SEG_SIZE))
    n_seg = np.empty(n_r, dtype=np.int64)
    speed = np.empty(n_r)
    obs_p = np.stack([np.asarray(r.observer.parameters(), dtype=float) for r in grp])
    ctrl_p = np.stack([np.asarray(r.controller.parameters(), dtype=float) for r in grp])
    for k, r in enumerate(grp):
        for v in range(n_v):
            model_nom[k, v] = model_vector(r.nominal[v], r.cbar)
            model_plant[k, v] = model_vector(r.plant[v], r.cbar)
            dist[k, v] = r.disturbance[v].vector()
        x0[k, :, :3] = r.eta0
        x0[k, :, 3:] = r.nu0
        eps[k] = r.offsets
        limits[k, :, :3] = r.tau_min
        limits[k, :, 3:] = r.tau_max
        table = r.path.table()
        paths[k, : len(table)] = table
        n_seg[k] = len(table)
        speed[k] = r.path.speed
    return (model_nom, model_plant, dist, x0, eps, limits, paths, n_seg, speed,
            np.ascontiguousarray(obs_p), np.ascontiguousarray(ctrl_p))  # fmt: skip
