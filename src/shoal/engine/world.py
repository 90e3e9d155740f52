"""The conditions of a batch (:class:`shoal.model.conditions.Conditions`) packed as the
compiled loop's arrays, and the compiled parts of the loop that read them: the series
interpolation, the sensors and the actuators.

Arrays (per batch of R runs of V vessels):

- ``world`` (R, V, WORLD_SIZE): per vessel, flags, the sensors' schedule and noise, the
  noise key, the actuators' constants, the wind's and the waves' vectors;
- ``series`` (R, G, 4): the current (north, east, m/s) and the wind (speed m/s, direction
  rad) on a uniform grid of ``series_interval`` from t = 0, interpolated linearly;
- ``comps`` (R, V, C, VESSEL_COMPONENT_SIZE): the sea's wave components with each vessel's
  own factors (:func:`shoal.environment.waves.vessel_components`; zero rows pad);
- ``hist`` (R, V, L, NX): the last L true states (sensor latency), a ring buffer.

The sensor part of ``held`` (after the HELD_SIZE sampled-control values) holds each
vessel's current measurement, its biases and the index of each instrument's last sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from shoal.engine.jit import kernel
from shoal.engine.options import HELD_SIZE, Run, SimulationOptions, step_count
from shoal.engine.rng import key_parts, normal, stream_keys
from shoal.environment.waves import (
    VESSEL_COMPONENT_SIZE,
    WAVE_VESSEL_SIZE,
    vessel_components,
    wave_load,
    wave_vector,
)
from shoal.environment.wind import WIND_SIZE, wind_load, wind_vector
from shoal.model.conditions import MAX_SERIES_POINTS
from shoal.model.sensors import Sensors

__all__ = ["pack_world", "WORLD_HELD_SIZE", "WORLD_NX"]

WORLD_NX = 9
"""Plant state of a vessel with conditions: eta, nu and the applied force tau."""

# the world vector's layout
W_CURRENT, W_WIND, W_WAVES, W_SENSORS, W_ACT = range(5)  # flags (1.0 = on)
W_KEY = 5  # noise key: low and high 32-bit halves
W_H = 7  # the series' grid interval (s)
W_NG = 8  # the number of grid points of the run's series
W_SENS = 9  # per instrument (4): every (steps), latency (steps), noise std, walk per sample
W_TC = W_SENS + 16  # actuator time constants (3), rate limits (3), dead bands (3)
W_RATE = W_TC + 3
W_DEAD = W_RATE + 3
W_WINDV = W_DEAD + 3
W_WAVEV = W_WINDV + WIND_SIZE
WORLD_SIZE = W_WAVEV + WAVE_VESSEL_SIZE

# the sensor part of held
H_SMEAS = HELD_SIZE  # the measurement (8) as the observer sees it
H_SBIAS = H_SMEAS + 8  # biases: x, y, psi, x_dot, y_dot, r
H_SLAST = H_SBIAS + 6  # index of the last sample of each instrument (4)
WORLD_HELD_SIZE = H_SLAST + 4

# which state components each instrument measures: (first meas index, count)
_INSTRUMENTS = Sensors.CHANNELS  # instrument g of the world vector and of held


def _grid(options: SimulationOptions, interval: float) -> np.ndarray:
    n = math.ceil(options.t_end / interval) + 2
    if n > MAX_SERIES_POINTS:
        raise ValueError(
            f"conditions.series_interval ({interval:g} s) gives {n:,} points over t_end = "
            f"{options.t_end:g} s; expected at most {MAX_SERIES_POINTS:,}: a larger interval "
            "(the current and the wind vary slowly: 0.1 s is the default)"
        )
    return np.arange(n) * interval


def pack_world(grp: Sequence[Run], options: SimulationOptions):
    """(world, series, comps, hist_len) for a group of runs with conditions.

    Each run's random parts are seeded from its conditions' seed: the current and wind
    series and the wave components per run, the sensor noise per vessel. Runs may have
    different series intervals (each run's grid fills the start of its row of ``series``).
    """
    n_r, n_v = len(grp), grp[0].n_vessels
    dt = options.dt
    world = np.zeros((n_r, n_v, WORLD_SIZE))
    grids = [_grid(options, r.conditions.series_interval) for r in grp]
    series = np.zeros((n_r, max(len(g) for g in grids), 4))
    comp_list = []
    hist_len = 1
    for k, run in enumerate(grp):
        c = run.conditions
        hulls = c.hulls(n_v)
        t_grid = grids[k]
        # one generator per purpose, so that adding wind does not change the waves' phases
        if c.current is not None:
            series[k, : len(t_grid), 0:2] = c.current.series(
                t_grid, np.random.default_rng([c.seed, 1])
            )
            world[k, :, W_CURRENT] = 1.0
        if c.wind is not None:
            series[k, : len(t_grid), 2:4] = c.wind.series(
                t_grid, np.random.default_rng([c.seed, 2])
            )
            world[k, :, W_WIND] = 1.0
            for v in range(n_v):
                world[k, v, W_WINDV : W_WINDV + WIND_SIZE] = wind_vector(c.wind, hulls[v])
        if c.waves is not None:
            sea = c.waves.components(np.random.default_rng([c.seed, 3]))
            world[k, :, W_WAVES] = 1.0
            own = []
            for v in range(n_v):
                wv = wave_vector(c.waves, hulls[v])
                world[k, v, W_WAVEV : W_WAVEV + WAVE_VESSEL_SIZE] = wv
                own.append(vessel_components(sea, wv))
            comp_list.append(np.stack(own))
        else:
            comp_list.append(np.zeros((n_v, 0, VESSEL_COMPONENT_SIZE)))
        world[k, :, W_H] = c.series_interval
        world[k, :, W_NG] = len(t_grid)
        keys = stream_keys(c.seed, 4, n=n_v)
        for v in range(n_v):
            world[k, v, W_KEY : W_KEY + 2] = key_parts(keys[v])
        s = c.sensors
        if s is not None and not s.exact:
            world[k, :, W_SENSORS] = 1.0
            for g, name in enumerate(_INSTRUMENTS):
                ch = getattr(s, name)
                every = 1 if ch.rate is None else step_count(1.0 / ch.rate, dt)
                lag = step_count(ch.latency, dt) if ch.latency > 0 else 0
                for label, value, steps in (("rate", 1.0 / ch.rate if ch.rate else dt, every),
                                            ("latency", ch.latency, lag)):  # fmt: skip
                    if abs(steps * dt - value) > 1e-6 * max(dt, value):
                        raise ValueError(
                            f"sensors.{name}.{label} gives {value:g} s, which must be a whole "
                            f"number of steps dt = {dt:g} s"
                        )
                if every < 1:
                    raise ValueError(
                        f"sensors.{name}.rate ({ch.rate:g} Hz) is faster than the plant step "
                        f"(1/dt = {1 / dt:g} Hz); expected at most 1/dt"
                    )
                base = W_SENS + 4 * g
                world[k, :, base] = every
                world[k, :, base + 1] = lag
                world[k, :, base + 2] = ch.noise_std
                world[k, :, base + 3] = ch.bias_walk * math.sqrt(every * dt)
                hist_len = max(hist_len, lag + 1)
        a = c.actuators
        if a is not None:
            world[k, :, W_ACT] = 1.0 if a.dynamic else 0.0
            world[k, :, W_TC : W_TC + 3] = a.time_constant
            world[k, :, W_RATE : W_RATE + 3] = a.rate_limit
            world[k, :, W_DEAD : W_DEAD + 3] = a.dead_band
        else:
            world[k, :, W_RATE : W_RATE + 3] = np.inf
    n_c = max(1, max(cl.shape[1] for cl in comp_list))
    comps = np.zeros((n_r, n_v, n_c, VESSEL_COMPONENT_SIZE))
    for k, cl in enumerate(comp_list):
        comps[k, :, : cl.shape[1]] = cl
    return world, series, comps, hist_len


# ---------------------------------------------------------------------------
# Compiled parts
# ---------------------------------------------------------------------------


@kernel(inline="always")
def series_at(series, h, n_grid, t):
    """The current (north, east), its time derivative (north, east), the wind speed and its
    direction at time t: linear interpolation of the run's series (grid interval h, n_grid
    points)."""
    x = t / h
    k = int(x)
    last = n_grid - 2
    if k > last:
        k = last
    f = x - k
    a = series[k]
    b = series[k + 1]
    vn = a[0] + f * (b[0] - a[0])
    ve = a[1] + f * (b[1] - a[1])
    an = (b[0] - a[0]) / h
    ae = (b[1] - a[1]) / h
    ws = a[2] + f * (b[2] - a[2])
    wd = a[3] + f * (b[3] - a[3])
    return vn, ve, an, ae, ws, wd


@kernel(inline="always")
def environment_loads(w, series, comps, t, x, y, psi, c, s, u, v, r, loads):
    """Body-frame current velocity and acceleration and the wind and wave loads of one vessel
    at time t, written into ``loads``: [u_c, v_c, du_c, dv_c, X_w, Y_w, N_w, X_1, Y_1, N_1,
    X_d, Y_d, N_d] (m/s, m/s^2, N, N m). du_c, dv_c is nu_c_dot = -S(r) nu_c + R^T a_c."""
    for j in range(13):  # [13:16] is the applied force, set by the plant
        loads[j] = 0.0
    if w[W_CURRENT] > 0.5 or w[W_WIND] > 0.5:
        vn, ve, an, ae, ws, wd = series_at(series, w[W_H], int(w[W_NG]), t)
        if w[W_CURRENT] > 0.5:
            uc = c * vn + s * ve
            vc = -s * vn + c * ve
            loads[0] = uc
            loads[1] = vc
            loads[2] = r * vc + (c * an + s * ae)
            loads[3] = -r * uc + (-s * an + c * ae)
        if w[W_WIND] > 0.5:
            xw, yw, nw = wind_load(w[W_WINDV : W_WINDV + WIND_SIZE], ws, wd, psi, u, v)
            loads[4] = xw
            loads[5] = yw
            loads[6] = nw
    if w[W_WAVES] > 0.5:
        x1, y1, n1, xd, yd, nd = wave_load(w[W_WAVEV : W_WAVEV + WAVE_VESSEL_SIZE], comps, t,
                                           x, y, psi)  # fmt: skip
        loads[7] = x1
        loads[8] = y1
        loads[9] = n1
        loads[10] = xd
        loads[11] = yd
        loads[12] = nd


@kernel(inline="always")
def actuator_command(w, cout, lim, tau_s):
    """The command after the dead band and the clip [tau_min, tau_max] (Eq. 38)."""
    for j in range(3):
        x = cout[j]
        if abs(x) < w[W_DEAD + j]:
            x = 0.0
        tau_s[j] = min(max(x, lim[j]), lim[3 + j])


@kernel(inline="always")
def actuator_rate(w, tau_s, tau, j):
    """d tau_j / dt = clip((tau_s - tau) / T, -rate, rate) (0 for a channel without lag)."""
    tc = w[W_TC + j]
    if tc <= 0.0:
        return 0.0
    d = (tau_s[j] - tau[j]) / tc
    rate = w[W_RATE + j]
    return min(max(d, -rate), rate)


@kernel(inline="always")
def _sample_value(w, held, g, comp, k, true_value):
    """Sample k of component ``comp`` (0..5: x, y, psi, x_dot, y_dot, r) of instrument g:
    the true value plus the bias (walked up to sample k) plus white noise."""
    base = W_SENS + 4 * g
    walk = w[base + 3]
    if walk > 0.0 and k > 0:
        held[H_SBIAS + comp] += walk * normal(w[W_KEY], w[W_KEY + 1], 6 + comp, k - 1)
    noise = w[base + 2]
    value = true_value + held[H_SBIAS + comp]
    if noise > 0.0:
        value += noise * normal(w[W_KEY], w[W_KEY + 1], comp, k)
    return value


@kernel(inline="always")
def _take_sample(w, held, g, k, xs):
    """Instrument g's sample k of the true state xs into the held measurement."""
    if g == 0:
        held[H_SMEAS + 0] = _sample_value(w, held, 0, 0, k, xs[0])
        held[H_SMEAS + 1] = _sample_value(w, held, 0, 1, k, xs[1])
    elif g == 1:
        psi = _sample_value(w, held, 1, 2, k, xs[2])
        held[H_SMEAS + 2] = psi
        held[H_SMEAS + 6] = math.cos(psi)
        held[H_SMEAS + 7] = math.sin(psi)
    elif g == 2:
        c = math.cos(xs[2])
        s = math.sin(xs[2])
        held[H_SMEAS + 3] = _sample_value(w, held, 2, 3, k, c * xs[3] - s * xs[4])
        held[H_SMEAS + 4] = _sample_value(w, held, 2, 4, k, s * xs[3] + c * xs[4])
    else:
        held[H_SMEAS + 5] = _sample_value(w, held, 3, 5, k, xs[5])
    held[H_SLAST + g] = k


@kernel
def sensors_start(w, held, hist, xp):
    """At t = 0: every instrument's first sample of the initial state (biases zero)."""
    for j in range(hist.shape[1]):
        for m in range(hist.shape[0]):
            hist[m, j] = xp[j]
    for j in range(6):
        held[H_SBIAS + j] = 0.0
    for g in range(4):
        _take_sample(w, held, g, 0, xp)


@kernel
def sensors_step(w, held, hist, n, xp):
    """At step n (before the step's loop evaluation): store the true state, deliver every
    instrument's sample due now (taken ``latency`` steps ago)."""
    ring = hist.shape[0]
    slot = hist[n % ring]
    for j in range(xp.shape[0]):
        slot[j] = xp[j]
    for g in range(4):
        base = W_SENS + 4 * g
        every = int(w[base])
        lag = int(w[base + 1])
        m = n - lag
        if m > 0 and m % every == 0:
            k = m // every
            if k > held[H_SLAST + g]:
                _take_sample(w, held, g, k, hist[m % ring])
