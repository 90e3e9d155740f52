"""What the engine is asked to do: the simulation options (dt, t_end, record interval, threads;
exact step counts bounded by MAX_STEPS with the cost in the message), the divergence criteria
and one run (vessels, scheme, path) packed as plain arrays for the kernel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from shoal.control.controllers import Controller
from shoal.control.observers import (
    Observer,
)
from shoal.guidance.avoidance import Avoidance
from shoal.guidance.formation import (
    Consensus,
    FormationLaw,
    LeaderFollower,
    ReferenceLinks,
    VirtualLeader,
)
from shoal.guidance.path import Path
from shoal.model.conditions import Conditions
from shoal.model.disturbances import (
    PAPER_DISTURBANCE,
    DisturbanceModel,
)
from shoal.model.network import Network
from shoal.model.vessel import (
    CbarReading,
    VesselParameters,
)

__all__ = [
    "Run",
    "SimulationOptions",
    "DivergenceCriteria",
    "SimulationDiverged",
    "CHANNELS",
    "WORLD_CHANNELS",
    "NETWORK_CHANNELS",
    "NETWORK_METRIC_FIELDS",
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
WORLD_CHANNELS: dict[str, tuple[int, str, str]] = {
    "tau_current": (27, "the current's equivalent load (body frame)", "N, N, N m"),
    "tau_wind": (30, "wind load (body frame)", "N, N, N m"),
    "tau_wave": (33, "first-order wave load (body frame)", "N, N, N m"),
    "tau_drift": (36, "second-order wave drift load (body frame)", "N, N, N m"),
    "eta_m": (39, "measured pose [x, y, psi] as the observer sees it", "m, m, rad"),
    "eta_dot_m": (42, "measured [x_dot, y_dot, r] as the observer sees it", "m/s, m/s, rad/s"),
}
"""The channels recorded besides :data:`CHANNELS` for runs with conditions."""
N_CHANNELS_WORLD = 45
NETWORK_CHANNELS: dict[str, tuple[int, str, str]] = {
    "eta_r": (0, "the reference the controller tracked, from the formation law", "m, m, rad"),
    "tau_avoid": (3, "collision-avoidance force added to tau_c (body frame)", "N, N, N m"),
    "messages": (6, "messages sent, received and lost on the way in (cumulative)", "1, 1, 1"),
    "clearance": (9, "distance to the nearest vessel, to the nearest obstacle's edge, and the "
                  "age of the oldest message held", "m, m, s"),
}  # fmt: skip
"""The channels recorded after the others (offsets relative to the first of them: after
:data:`CHANNELS`, or after :data:`WORLD_CHANNELS` with conditions) for runs with a formation
law that communicates, a network or collision avoidance."""
N_CHANNELS_NETWORK = 12
NETWORK_METRIC_FIELDS: tuple[str, ...] = (
    "messages_sent", "messages_received", "messages_lost", "min_obstacle_clearance",
    "time_below_safety", "collisions", "max_message_age",
)  # fmt: skip
"""Per-vessel network and avoidance totals (:attr:`BatchResult.network`): broadcasts sent,
messages received and lost on the links into the vessel, the least distance to an
obstacle's edge (m), the time (s) closer than the safety radius to a vessel or obstacle,
the number of times it came within the collision distance, and the oldest message it used
(s)."""
HELD_SIZE = 20
"""Values a vessel holds between control samples: meas (8), theta_hat (3), the
controller's output (6) and the applied tau (3)."""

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
_S_CTRL = 11  # control period in steps (0: continuous control)
_N_SETTINGS = 12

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
            counts as having lost the formation (:func:`shoal.report.metrics.metrics_table`).
        control_period: T_c (s), a whole multiple of dt: measurement, observer and
            controller run every T_c and the command is held in between (zero-order
            hold). None (the default): continuous control, the whole loop evaluated in
            every RK4 stage.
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
    control_period: float | None = None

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
        if self.control_period is not None:
            tc = self.control_period
            if not (isinstance(tc, int | float) and math.isfinite(tc) and tc > 0):
                raise ValueError(
                    f"control_period must be a positive time in seconds (or None for "
                    f"continuous control), got {tc!r}"
                )
            if _record_ratio_problem(tc, self.dt):
                raise ValueError(
                    f"control_period ({tc} s) must be a whole multiple of dt ({self.dt} s)"
                )
            if step_count(tc, self.dt) > n:
                raise ValueError(
                    f"control_period ({tc} s) must not exceed t_end ({self.t_end:g} s)"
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
    def control_every(self) -> int:
        """Steps per control period (0: continuous control)."""
        return step_count(self.control_period, self.dt) if self.control_period else 0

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
                self.control_every,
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
        conditions: the sea, sensors and actuators (:class:`shoal.model.conditions.Conditions`),
            or None for the paper's idealised world (exact measurements, the clip only).
        formation: where each vessel's reference comes from
            (:mod:`shoal.guidance.formation`: VirtualLeader, LeaderFollower, Consensus);
            None: the paper's virtual leader.
        network: the links between the vessels (:class:`shoal.model.network.Network`);
            None: every message at every step, at once, intact. Needs a formation law that
            communicates.
        avoidance: repulsion between the vessels and from obstacles
            (:class:`shoal.guidance.avoidance.Avoidance`), or None.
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
    conditions: Conditions | None = None
    formation: FormationLaw | None = None
    network: Network | None = None
    avoidance: Avoidance | None = None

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
        if self.conditions is not None:
            if not isinstance(self.conditions, Conditions):
                raise TypeError(
                    f"conditions must be a shoal.Conditions or None, got "
                    f"{type(self.conditions).__name__}"
                )
            self.conditions.hulls(n)  # one hull per vessel, or one for all
        if self.formation is not None:
            if not isinstance(self.formation, VirtualLeader | LeaderFollower | Consensus):
                raise TypeError(
                    "formation must be a shoal.VirtualLeader, LeaderFollower or Consensus, or "
                    f"None, got {type(self.formation).__name__}"
                )
            self.formation.links(self.offsets)  # checks indices and reachability
        if self.network is not None:
            if not isinstance(self.network, Network):
                raise TypeError(
                    f"network must be a shoal.Network or None, got {type(self.network).__name__}"
                )
            if self.formation is None or not self.formation.communicates:
                raise ValueError(
                    "network: this run's formation law sends no messages (the virtual leader); "
                    "use a LeaderFollower or Consensus formation, or drop the network"
                )
            links = self.formation.links(self.offsets)
            edges = {(j, i) for i, s in enumerate(links.senders) for j, _, _ in s}
            for k, link in enumerate(self.network.links):
                if (link.sender, link.receiver) not in edges:
                    raise ValueError(
                        f"network.links[{k}]: vessel {link.receiver} does not hear vessel "
                        f"{link.sender} in this formation's graph (its links: "
                        f"{', '.join(f'{j} -> {i}' for j, i in sorted(edges))})"
                    )
        if self.avoidance is not None and not isinstance(self.avoidance, Avoidance):
            raise TypeError(
                f"avoidance must be a shoal.Avoidance or None, got {type(self.avoidance).__name__}"
            )

    @property
    def n_vessels(self) -> int:
        return len(self.nominal)

    @property
    def cooperative(self) -> bool:
        """Whether the run needs the network kernel: a formation law other than the
        virtual leader's, a network, or collision avoidance."""
        law = self.formation
        return (law is not None and not isinstance(law, VirtualLeader)) or (
            self.network is not None or self.avoidance is not None
        )

    def reference_links(self) -> ReferenceLinks:
        """Where each vessel's reference comes from (:class:`ReferenceLinks`)."""
        return (self.formation or VirtualLeader()).links(self.offsets)
