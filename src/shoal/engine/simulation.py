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
see :mod:`shoal.report.metrics`) and, every ``record_interval``, records eta, nu,
eta_d, eta_e, v_e, tau_c, tau, theta and theta_hat. It stops a run whose state
becomes non-finite or runs away (speed, yaw rate, position error or observer
state beyond :class:`DivergenceCriteria`) and reports time, vessel and state.
"""

from __future__ import annotations

import time as _time
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from shoal.control.controllers import CONTROL_SIGNATURE, Controller
from shoal.control.observers import (
    DERIVATIVE_SIGNATURE,
    ESTIMATE_SIGNATURE,
    INIT_SIGNATURE,
    Observer,
)
from shoal.engine.kernel import _simulate_batch
from shoal.engine.options import (
    CHANNELS,
    N_CHANNELS,
    N_METRICS,
    STATUS_NONFINITE,
    STATUS_OK,
    Run,
    SimulationDiverged,
    SimulationOptions,
)
from shoal.guidance.path import SEG_SIZE
from shoal.model.disturbances import (
    DIST_SIZE,
)
from shoal.model.vessel import (
    MODEL_SIZE,
    model_vector,
)

__all__ = [
    "BatchResult",
    "simulate",
]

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
