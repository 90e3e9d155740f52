"""The simulation engine: fixed-step RK4 over the closed loop, compiled with Numba, batched.

For each run (one fleet of followers with its scheme) and each RK4 stage the
engine evaluates, per vessel, the whole loop at the stage's state and time::

    leader (path) -> formation eta_d -> measurement -> observer theta_hat
    -> controller tau_c -> actuator clip tau (Eq. 38) -> plant nu_dot (Eq. 2, plant
    parameters) -> observer dz/dt (nominal model, applied tau)

so plant, observer and controller are integrated together with classical
4th-order Runge-Kutta at step ``dt`` (continuous control), or the measurement,
observer and controller run every ``control_period`` with the command held in between
(sampled-data control; see :mod:`shoal.engine.kernel`). Runs are independent and are
spread over all cores (``numba.prange``); each scheme (observer and controller kernels)
has its own compiled kernel (:mod:`shoal.engine.codegen`), cached on disk. Runs of the
built-in schemes (ESO, HGO or no observer with backstepping, without conditions or a
network) go through the lane kernel instead (:mod:`shoal.engine.lanes`): four vessels at
once in SIMD lanes, with the same numbers bit for bit.

At every step the engine accumulates metrics (trapezoidal rule over the steps,
see :mod:`shoal.report.metrics`) and, every ``record_interval``, records eta, nu,
eta_d, eta_e, v_e, tau_c, tau, theta and theta_hat. It stops a run whose state
becomes non-finite or runs away (speed, yaw rate, position error or observer
state beyond :class:`DivergenceCriteria`) and reports time, vessel and state.
The batch advances a chunk of steps per kernel call, so that progress can be reported
and signals handled between calls.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from shoal.control.controllers import (
    CONTROL_SIGNATURE,
    COUPLED_CONTROL_SIGNATURE,
    Controller,
)
from shoal.control.observers import (
    DERIVATIVE_SIGNATURE,
    ESTIMATE_SIGNATURE,
    INIT_SIGNATURE,
    UPDATE_SIGNATURE,
    Observer,
    ObserverKernels,
)
from shoal.engine.codegen import is_ready, scheme_kernel
from shoal.engine.lanes import lane_reason, lanes_ready, simulate_lanes
from shoal.engine.network import network_totals_table, pack_network
from shoal.engine.options import (
    _STEP_SECONDS,
    CHANNELS,
    HELD_SIZE,
    N_CHANNELS,
    N_CHANNELS_NETWORK,
    N_CHANNELS_WORLD,
    N_METRICS,
    NETWORK_CHANNELS,
    NETWORK_METRIC_FIELDS,
    STATUS_NONFINITE,
    STATUS_OK,
    WORLD_CHANNELS,
    Run,
    SimulationDiverged,
    SimulationOptions,
)
from shoal.engine.world import WORLD_HELD_SIZE, WORLD_NX, pack_world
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
    "kernels_to_compile",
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
        records: shape (n_runs, n_records, n_vessels, n_channels): see :data:`CHANNELS`
            (27 values), and :data:`WORLD_CHANNELS` after them (45 in all) when a run has
            conditions. NaN after a divergence, and in the conditions' channels of runs
            without conditions. Runs with fewer vessels are padded with NaN.
        accumulators: shape (n_runs, n_vessels, len(METRIC_FIELDS)).
        network: shape (n_runs, n_vessels, len(NETWORK_METRIC_FIELDS)): messages sent,
            received and lost, least obstacle clearance, time below the safety radius,
            collisions, oldest message; NaN for runs that are not cooperative
            (:attr:`Run.cooperative`) and where there is no obstacle.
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
    network: np.ndarray | None = None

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

    @property
    def channels(self) -> dict[str, tuple[int, str, str]]:
        """The recorded channels: name -> (offset, meaning, units)."""
        n = self.records.shape[-1]
        out = dict(CHANNELS)
        if n in (N_CHANNELS_WORLD, N_CHANNELS_WORLD + N_CHANNELS_NETWORK):
            out.update(WORLD_CHANNELS)
        if n in (N_CHANNELS + N_CHANNELS_NETWORK, N_CHANNELS_WORLD + N_CHANNELS_NETWORK):
            base = n - N_CHANNELS_NETWORK
            out.update({k: (base + o, m, u) for k, (o, m, u) in NETWORK_CHANNELS.items()})
        return out

    def network_total(self, name: str) -> np.ndarray:
        """One of NETWORK_METRIC_FIELDS per run and vessel, shape (n_runs, n_vessels)."""
        if name not in NETWORK_METRIC_FIELDS:
            raise KeyError(f"no network total {name!r}; expected one of {NETWORK_METRIC_FIELDS}")
        return self.network[..., NETWORK_METRIC_FIELDS.index(name)]

    def channel(self, name: str) -> np.ndarray:
        """Records of one channel, shape (n_runs, n_records, n_vessels, 3)."""
        channels = self.channels
        if name not in channels:
            raise KeyError(
                f"no channel {name!r}; recorded: {', '.join(channels)}"
                + ("" if name not in WORLD_CHANNELS else " (it needs a run with conditions)")
                + (
                    ""
                    if name not in NETWORK_CHANNELS
                    else " (it needs a cooperative run: a formation law over a network, or "
                    "collision avoidance)"
                )
            )
        off = channels[name][0]
        return self.records[..., off : off + 3]


def _scheme_fns(observer: Observer, controller: Controller) -> tuple[tuple, bool, bool]:
    """(init, estimate, derivative, update or None, control), discrete, coupled."""
    ok = observer.kernels()
    update = ok.update if isinstance(ok, ObserverKernels) else None
    coupled = bool(getattr(controller, "coupled", False))
    return (ok[0], ok[1], ok[2], update, controller.kernel()), update is not None, coupled


def kernels_to_compile(runs: Sequence[Run], options: SimulationOptions) -> int:
    """How many of the runs' scheme kernels :func:`simulate` would compile (none loaded in
    this process or cached on disk); the runs the lane kernel covers count it once."""
    todo = set()
    for r in runs:
        if not lane_reason(r, options):
            if not lanes_ready():
                todo.add("lanes")
            continue
        fns, discrete, coupled = _scheme_fns(r.observer, r.controller)
        world = r.conditions is not None
        if not is_ready(fns, discrete, coupled, options.control_every > 0, world, r.cooperative):
            todo.add((tuple(id(f) for f in fns), world, r.cooperative))
    return len(todo)


def _scheme(
    observer: Observer,
    controller: Controller,
    sampled: bool = False,
    world: bool = False,
    network: bool = False,
):
    """The compiled kernel module of a scheme, after checking its parts."""
    for part, n in ((observer, observer.n_parameters), (controller, controller.n_parameters)):
        got = len(part.parameters())
        if n is not None and got != n:
            raise ValueError(
                f"{type(part).__name__}.parameters() has {got} values, its kernels read {n}"
            )
    fns, discrete, coupled = _scheme_fns(observer, controller)
    sigs = (INIT_SIGNATURE, ESTIMATE_SIGNATURE, DERIVATIVE_SIGNATURE, UPDATE_SIGNATURE,
            COUPLED_CONTROL_SIGNATURE if coupled else CONTROL_SIGNATURE)  # fmt: skip
    for fn, sig in zip(fns, sigs, strict=True):
        if fn is None:
            continue
        if not isinstance(fn, numba.core.registry.CPUDispatcher):
            raise TypeError(
                f"{type(observer).__name__}/{type(controller).__name__}: kernel {fn!r} must be "
                "a numba.njit function"
            )
        fn.compile(sig.args)
    module = scheme_kernel(
        fns, discrete=discrete, coupled=coupled, sampled=sampled, world=world, network=network
    )
    return module, discrete


def _scheme_key(run: Run) -> tuple:
    ok = run.observer.kernels()
    return (tuple(id(f) for f in ok), id(run.controller.kernel()),
            bool(getattr(run.controller, "coupled", False)), run.observer.n_states,
            run.n_vessels, len(run.observer.parameters()),
            len(run.controller.parameters()), run.conditions is not None,
            run.cooperative)  # fmt: skip


_CHUNK_SECONDS = 0.1
"""Engine time (estimated) of one kernel call: between calls the engine reports progress
and Python handles signals (Ctrl-C), so this bounds how long both wait."""


def _chunk_steps(n_runs: int, n_vessels: int, threads: int) -> int:
    per_step = _STEP_SECONDS * n_vessels * -(-n_runs // threads)
    return max(1, int(_CHUNK_SECONDS / per_step))


def simulate(
    runs: Run | Sequence[Run],
    options: SimulationOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    lanes: bool | None = None,
) -> BatchResult:
    """Simulate runs in one call, in parallel over all cores.

    Runs are grouped by scheme (observer and controller kernels) and vessel count; each
    group runs in one compiled kernel, a chunk of steps per call. The result is
    deterministic: runs do not share state, so a batch gives exactly the numbers of the
    same runs made one by one, on any number of threads.

    Args:
        runs: the runs.
        options: integration, recording and control-rate settings.
        progress: called as ``progress(done, total)`` after each chunk of steps, in
            run-steps (a run of n steps counts n + 1: the evaluation at t = 0 too).
        lanes: whether a group of runs the lane kernel covers (:mod:`shoal.engine.lanes`:
            the built-in ESO and backstepping, continuous control, no conditions, a
            virtual leader) goes through it, several vessels at once in SIMD lanes. It
            gives the general engine's numbers bit for bit, faster. None (default): where
            it covers the runs; False: never; True: always (ValueError, naming the run and
            the reason, where it does not cover one).
    """
    if isinstance(runs, Run):
        runs = [runs]
    runs = list(runs)
    if not runs:
        raise ValueError("simulate needs at least one run")
    options = options or SimulationOptions()
    n_rec = options.n_records
    v_max = max(r.n_vessels for r in runs)
    any_world = any(r.conditions is not None for r in runs)
    any_net = any(r.cooperative for r in runs)
    n_ch = (N_CHANNELS_WORLD if any_world else N_CHANNELS) + (N_CHANNELS_NETWORK if any_net else 0)
    records = np.full((len(runs), n_rec, v_max, n_ch), np.nan)
    acc = np.full((len(runs), v_max, N_METRICS), np.nan)
    status = np.zeros(len(runs), dtype=np.int64)
    failure = np.full((len(runs), 9), np.nan)
    net_totals = np.full((len(runs), v_max, len(NETWORK_METRIC_FIELDS)), np.nan)
    settings = options.settings_vector()
    n_eval = options.n_steps + 1
    out = (records, acc, status, failure)

    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        groups.setdefault(_scheme_key(r), []).append(i)

    old_threads = numba.get_num_threads()
    threads = min(options.threads or numba.config.NUMBA_NUM_THREADS, numba.config.NUMBA_NUM_THREADS)
    total = len(runs) * n_eval
    done = 0
    wall = 0.0
    if lanes:
        for i, r in enumerate(runs):
            why = lane_reason(r, options)
            if why:
                raise ValueError(f"run {i} ({r.label}): the lane kernel does not cover it: {why}")
    try:
        for idx in groups.values():
            grp = [runs[i] for i in idx]
            first = grp[0]
            n_v = first.n_vessels
            n_thr = max(1, min(threads, len(grp)))
            world = first.conditions is not None
            coop = first.cooperative
            if lanes is not False and not any(lane_reason(r, options) for r in grp):
                whole = len(idx) == len(runs) and n_v == v_max and n_ch == N_CHANNELS
                g_out = _group_outputs(out, len(grp), n_v, N_CHANNELS, whole)

                def on_chunk(steps):
                    nonlocal done
                    done += steps
                    if progress is not None:
                        progress(done, total)

                wall += simulate_lanes(grp, options, *g_out, threads, on_chunk, _CHUNK_SECONDS)
                if not whole:
                    _scatter_group(out, idx, g_out)
                continue
            module, discrete = _scheme(
                first.observer, first.controller, options.control_every > 0, world, coop
            )
            if discrete and not options.control_every:
                raise ValueError(
                    f"{type(first.observer).__name__} is a discrete-time observer (it has an "
                    "update kernel): set the simulation's control_period"
                )
            packed = _pack(grp)
            model_nom, x0, obs_p = packed[0], packed[3], packed[9]
            g_ch = (N_CHANNELS_WORLD if world else N_CHANNELS) + (N_CHANNELS_NETWORK if coop else 0)
            whole = len(idx) == len(runs) and n_v == v_max and g_ch == n_ch
            g_out = _group_outputs(out, len(grp), n_v, g_ch, whole)
            g_rec, g_acc, g_status, g_fail = g_out
            xo = np.empty((len(grp), n_v, first.observer.n_states))
            g_settings = settings
            if world:
                wv, series, comps, hist_len = pack_world(grp, options)
                xp = np.empty((len(grp), n_v, WORLD_NX))
                held = np.zeros((len(grp), n_v, WORLD_HELD_SIZE))
                hist = np.zeros((len(grp), n_v, hist_len, WORLD_NX))
            else:
                wv = np.zeros((len(grp), n_v, 1))
                series = np.zeros((len(grp), 2, 4))
                comps = np.zeros((len(grp), n_v, 1, 1))
                xp = np.empty((len(grp), n_v, 6))
                held = np.zeros((len(grp), n_v, HELD_SIZE))
                hist = np.zeros((len(grp), n_v, 1, 6))
            net = pack_network(grp, options) if coop else np.zeros((len(grp), n_v, 1))
            step = _chunk_steps(len(grp), n_v, n_thr)
            # no more threads than runs: an idle pool costs a single run ~50% here
            numba.set_num_threads(n_thr)
            t0 = _time.perf_counter()
            try:
                module.start_batch(model_nom, x0, obs_p, xp, xo, g_acc, wv, held, hist)
                # runs differ in cost (saturation, divergence): hand them out one at a time
                with numba.parallel_chunksize(1):
                    n1 = 0
                    while n1 < n_eval:
                        n0, n1 = n1, min(n1 + step, n_eval)
                        module.advance_batch(
                            n0, n1, model_nom, *packed[1:3], *packed[4:], g_settings, xp, xo,
                            held, g_rec, g_acc, g_status, g_fail, wv, series, comps, hist, net,
                        )  # fmt: skip
                        done += len(grp) * (n1 - n0)
                        if n1 < n_eval and not (g_status[: len(grp)] == STATUS_OK).any():
                            done += len(grp) * (n_eval - n1)  # every run has stopped
                            n1 = n_eval
                        if progress is not None:
                            wall += _time.perf_counter() - t0
                            progress(done, total)
                            t0 = _time.perf_counter()
            except SystemError as exc:  # an exception raised inside a compiled plugin
                raise RuntimeError(
                    f"the kernels of {type(first.observer).__name__}/"
                    f"{type(first.controller).__name__} raised inside the engine ({exc}); "
                    "compile observer and controller kernels with @shoal.kernel, whose NumPy "
                    "error model turns a division by zero into inf/nan (reported as divergence)"
                ) from exc
            wall += _time.perf_counter() - t0
            if coop:
                totals = network_totals_table(net)
                for k, i in enumerate(idx):
                    net_totals[i, :n_v] = totals[k]
            if not whole:
                _scatter_group(out, idx, g_out)
    finally:
        numba.set_num_threads(old_threads)
    acc[status != STATUS_OK] = np.nan
    net_totals[status != STATUS_OK] = np.nan
    time = np.arange(n_rec) * options.record_every * options.dt
    return BatchResult(runs, options, time, records, acc, status, failure, wall, net_totals)


def _group_outputs(out, n_runs: int, n_v: int, n_ch: int, whole: bool) -> tuple:
    """A group's (records, accumulators, status, failure): the batch's own arrays when the
    group is the whole batch, else arrays of the group's shape (see :func:`_scatter_group`)."""
    if whole:
        return out
    n_rec = out[0].shape[1]
    return (np.empty((n_runs, n_rec, n_v, n_ch)), np.empty((n_runs, n_v, N_METRICS)),
            np.zeros(n_runs, dtype=np.int64), np.full((n_runs, 9), np.nan))  # fmt: skip


def _scatter_group(out, idx: list[int], group: tuple) -> None:
    """Copy a group's outputs into the batch's arrays at its runs' places ``idx``."""
    records, acc, status, failure = out
    g_rec, g_acc, g_status, g_fail = group
    n_v, n_ch = g_rec.shape[2], g_rec.shape[3]
    for k, i in enumerate(idx):
        records[i, :, :n_v, :n_ch] = g_rec[k]
        acc[i, :n_v] = g_acc[k]
        status[i] = g_status[k]
        failure[i] = g_fail[k]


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
        eps[k] = r.reference_links().slots if r.cooperative else r.offsets
        limits[k, :, :3] = r.tau_min
        limits[k, :, 3:] = r.tau_max
        table = r.path.table()
        paths[k, : len(table)] = table
        n_seg[k] = len(table)
        speed[k] = r.path.speed
    return (model_nom, model_plant, dist, x0, eps, limits, paths, n_seg, speed,
            np.ascontiguousarray(obs_p), np.ascontiguousarray(ctrl_p))  # fmt: skip
