"""The engine with conditions, against independent truth: the closed-form drift of an
uncontrolled vessel in a current, a free vessel carried by the current while it turns (the
current-acceleration term), Gauss-Markov statistics, sensor noise, bias walk, rate and latency,
the actuators' analytic step responses, the ZOH staircase, reproducibility and validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import shoal
from shoal.control.controllers import Backstepping, Controller, _backstepping
from shoal.control.observers import NoObserver
from shoal.engine.options import Run, SimulationOptions
from shoal.engine.simulation import simulate
from shoal.environment.current import Current
from shoal.environment.processes import gauss_markov
from shoal.guidance.path import straight_line
from shoal.model.actuators import Actuators
from shoal.model.conditions import Conditions
from shoal.model.disturbances import NO_DISTURBANCE
from shoal.model.sensors import SensorChannel, Sensors
from shoal.model.vessel import CYBERSHIP2_FU2021, VesselParameters

_DIAG = VesselParameters(2.0, 3.0, 1.0, 0.0, 0.0, 0.5, 0.8, 0.3, 0.0, 0.0, source="diagonal")


@shoal.kernel
def _constant_control(p, m, t, meas, ref, theta_hat, out):
    # a step of p[0] in surge at t = 0 (p[1] = 1: a ramp p[0] t instead)
    out[0] = p[0] * t if p[1] > 0.5 else p[0]
    out[1] = 0.0
    out[2] = 0.0
    out[3] = 0.0
    out[4] = 0.0
    out[5] = 0.0


@dataclasses.dataclass(frozen=True)
class Constant(Controller):
    """A constant (or ramp) surge command: the actuators' input."""

    value: float = 1.0
    ramp: bool = False
    name: str = "constant"
    n_parameters = 2

    def parameters(self):
        return np.array([self.value, 1.0 if self.ramp else 0.0])

    def kernel(self):
        return _constant_control


def _run(conditions, params=CYBERSHIP2_FU2021, eta0=(0.0, 0.0, 0.0), nu0=(0.0, 0.0, 0.0),
         controller=None, tau_max=1e-9, label="r"):  # fmt: skip
    return Run(
        nominal=[params], plant=[params], eta0=np.array([eta0]), nu0=np.array([nu0]),
        offsets=np.zeros((1, 3)), path=straight_line(), tau_max=np.full(3, tau_max),
        observer=NoObserver(), controller=controller or Backstepping(),
        disturbance=NO_DISTURBANCE, label=label, conditions=conditions,
    )  # fmt: skip


_OPT = SimulationOptions(dt=0.01, t_end=20.0, record_interval=0.05, transient=0.0)


# ---------------------------------------------------------------------------
# Current
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("direction", [0.0, math.pi / 2, math.pi])
def test_constant_current_gives_the_closed_form_drift(direction):
    """Uncontrolled, at rest, in a current V_c along a principal axis: nu_r = -nu_c decays as
    exp(-d t / m), so the position is V_c t - V_c (m/d)(1 - exp(-d t / m)) along the current."""
    vc = 0.3
    res = simulate(_run(Conditions(current=Current(vc, direction)), params=_DIAG), _OPT)
    assert not res.diverged.any()
    t = res.time
    axis = 1 if direction == math.pi / 2 else 0
    m, d = (_DIAG.m22, _DIAG.d22) if axis == 1 else (_DIAG.m11, _DIAG.d11)
    along = vc * t - vc * m / d * (1 - np.exp(-d * t / m))
    eta = res.channel("eta")[0, :, 0]
    sign = -1.0 if direction == math.pi else 1.0
    np.testing.assert_allclose(eta[:, axis], sign * along, atol=1e-7)
    np.testing.assert_allclose(eta[:, 1 - axis], 0.0, atol=1e-7)
    np.testing.assert_allclose(eta[:, 2], 0.0, atol=1e-9)  # cos(pi/2) is 6e-17, not 0
    # the current's equivalent load at rest: D nu_c
    tc = res.channel("tau_current")[0, 0, 0]
    assert tc[axis] == pytest.approx(sign * d * vc, rel=1e-12)


def test_a_turning_free_vessel_is_carried_by_the_current():
    """A vessel turning at a constant rate, with no force, ends up moving with the current
    over ground (nu_r -> 0): true only with the current-acceleration term nu_c_dot."""
    p = VesselParameters(2.0, 2.0, 1.0, 0.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0, source="turning")
    res = simulate(_run(Conditions(current=Current(0.4, 0.7)), params=p, nu0=(0.0, 0.0, 0.5)),
                   dataclasses.replace(_OPT, record_interval=0.01))  # fmt: skip
    eta = res.channel("eta")[0, :, 0]
    nu = res.channel("nu")[0, :, 0]
    np.testing.assert_allclose(nu[:, 2], 0.5, atol=1e-12)  # r constant (no yaw damping)
    late = res.time > 18.0  # the transient decays as exp(-t)
    psi = eta[late, 2]
    ground_n = np.cos(psi) * nu[late, 0] - np.sin(psi) * nu[late, 1]
    ground_e = np.sin(psi) * nu[late, 0] + np.cos(psi) * nu[late, 1]
    np.testing.assert_allclose(ground_n, 0.4 * math.cos(0.7), atol=1e-6)
    np.testing.assert_allclose(ground_e, 0.4 * math.sin(0.7), atol=1e-6)


def test_gauss_markov_has_its_variance_and_correlation_time():
    h, tc, sigma = 0.1, 5.0, 0.3
    x = gauss_markov(400_000, h, tc, sigma, np.random.default_rng(7))
    assert x.var() == pytest.approx(sigma**2, rel=0.03)
    lag = int(tc / h)
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.02)
    rho1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert rho1 == pytest.approx(math.exp(-h / tc), abs=0.002)
    # saturated: never beyond the limit
    y = gauss_markov(10_000, h, tc, sigma, np.random.default_rng(7), limit=0.2)
    assert np.abs(y).max() <= 0.2


def test_varying_current_is_seeded_and_varies():
    cur = Current(0.2, 0.5, speed_std=0.05, direction_std=0.1, speed_time_constant=20.0)
    t = np.arange(0, 200, 0.1)
    a = cur.series(t, np.random.default_rng([3, 1]))
    b = cur.series(t, np.random.default_rng([3, 1]))
    c = cur.series(t, np.random.default_rng([4, 1]))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    speed = np.hypot(a[:, 0], a[:, 1])
    assert speed.std() > 0.005 and np.all(speed >= 0)


# ---------------------------------------------------------------------------
# Sensors
# ---------------------------------------------------------------------------


def test_sensor_noise_rate_and_latency():
    """Position at 10 Hz with 0.2 s latency and 0.1 m noise: each measurement held at t is
    the true position at the last sample time t_k <= t - 0.2 plus noise of std 0.1."""
    sens = Sensors(position=SensorChannel(noise_std=0.1, rate=10.0, latency=0.2),
                   heading=SensorChannel(noise_std=0.02))  # fmt: skip
    opt = dataclasses.replace(_OPT, t_end=60.0, record_interval=0.01)
    res = simulate(_run(Conditions(sensors=sens, seed=5), nu0=(0.5, 0.0, 0.05)), opt)
    eta = res.channel("eta")[0, :, 0]
    em = res.channel("eta_m")[0, :, 0]
    t = res.time
    k = np.floor((t - 0.2) / 0.1 + 1e-9).astype(int)
    ok = k >= 1
    src = k[ok] * 10  # record index of t_k (records every step)
    err = em[ok, 0] - eta[src, 0]
    assert err.std() == pytest.approx(0.1, rel=0.05)
    assert abs(err.mean()) < 0.01
    # held between samples: 10 distinct values per second
    assert len(np.unique(em[ok, 0])) == pytest.approx(len(np.unique(k[ok])), abs=1)
    # before the first delayed sample: the first sample, of the state at t = 0
    assert np.all(em[t < 0.2, 0] == em[0, 0])
    # heading every step, no latency
    he = em[:, 2] - eta[:, 2]
    assert he.std() == pytest.approx(0.02, rel=0.05)
    # exact channels stay exact: velocity and yaw rate
    psi = eta[:, 2]
    nu = res.channel("nu")[0, :, 0]
    edm = res.channel("eta_dot_m")[0, :, 0]
    np.testing.assert_allclose(edm[:, 0], np.cos(psi) * nu[:, 0] - np.sin(psi) * nu[:, 1],
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(edm[:, 2], nu[:, 2], atol=1e-12)


def test_bias_walk_variance_grows_as_its_intensity_squared_times_time():
    walk = 0.01  # rad / sqrt(s)
    sens = Sensors(heading=SensorChannel(bias_walk=walk, rate=5.0))
    opt = dataclasses.replace(_OPT, t_end=40.0, record_interval=10.0)
    runs = [_run(Conditions(sensors=sens, seed=s), label=f"s{s}") for s in range(400)]
    res = simulate(runs, opt)
    bias = res.channel("eta_m")[:, -1, 0, 2] - res.channel("eta")[:, -1, 0, 2]
    # at t = 40 s the last sample is at 40 s: b = walk sqrt(T_s) * (sum of 200 normals)
    assert bias.var() == pytest.approx(walk**2 * 40.0, rel=0.2)
    assert abs(bias.mean()) < 3 * walk * math.sqrt(40.0 / 400)


def test_sensors_reproducible_by_seed_and_thread_count():
    sens = Sensors(position=SensorChannel(noise_std=0.05, bias_walk=0.01, rate=20.0),
                   velocity=SensorChannel(noise_std=0.02, latency=0.05))  # fmt: skip
    runs = [_run(Conditions(sensors=sens, current=Current(0.1, 1.0), seed=s), tau_max=5.0,
                 label=f"s{s}") for s in (1, 1, 2)]  # fmt: skip
    a = simulate(runs, dataclasses.replace(_OPT, threads=1))
    b = simulate(runs, dataclasses.replace(_OPT, threads=2))
    assert np.array_equal(a.records, b.records, equal_nan=True)
    assert np.array_equal(a.records[0], a.records[1], equal_nan=True)
    assert not np.array_equal(a.records[0], a.records[2], equal_nan=True)


# ---------------------------------------------------------------------------
# Actuators
# ---------------------------------------------------------------------------


def test_lag_has_its_analytic_step_response():
    cond = Conditions(actuators=Actuators(time_constant=(0.5, 0.0, 0.0)))
    res = simulate(_run(cond, controller=Constant(2.0), tau_max=10.0), _OPT)
    t = res.time
    tau = res.channel("tau")[0, :, 0, 0]
    np.testing.assert_allclose(tau, 2.0 * (1 - np.exp(-t / 0.5)), atol=1e-8)


def test_rate_limited_lag_ramps_then_converges():
    a, tc, rate = 4.0, 0.5, 2.0
    cond = Conditions(actuators=Actuators(time_constant=tc, rate_limit=rate))
    res = simulate(_run(cond, controller=Constant(a), tau_max=10.0),
                   dataclasses.replace(_OPT, record_interval=0.01))  # fmt: skip
    t = res.time
    tau = res.channel("tau")[0, :, 0, 0]
    t1 = (a - rate * tc) / rate  # the ramp ends where (a - tau) / T = rate
    expect = np.where(t < t1, rate * t, a - rate * tc * np.exp(-(t - t1) / tc))
    # RK4 over the kink at t1: a step's error is O(dt^2) there
    np.testing.assert_allclose(tau, expect, atol=2e-4)
    assert np.abs(np.diff(tau)).max() <= rate * 0.01 * (1 + 1e-9)


def test_dead_band_and_clip():
    cond = Conditions(actuators=Actuators(dead_band=(0.5, 0.0, 0.0)))
    small = simulate(_run(cond, controller=Constant(0.4), tau_max=10.0), _OPT)
    assert np.all(small.channel("tau")[0, :, 0, 0] == 0.0)
    big = simulate(_run(cond, controller=Constant(20.0), tau_max=3.0), _OPT)
    assert np.all(big.channel("tau")[0, :, 0, 0] == 3.0)  # clipped
    assert np.all(big.channel("tau_c")[0, :, 0, 0] == 20.0)


def test_zero_order_hold_gives_the_staircase_of_a_ramp_command():
    opt = dataclasses.replace(_OPT, control_period=0.05, record_interval=0.01)
    res = simulate(_run(Conditions(), controller=Constant(1.0, ramp=True), tau_max=1e3), opt)
    t = res.time
    tau = res.channel("tau")[0, :, 0, 0]
    np.testing.assert_allclose(tau, 0.05 * np.floor(t / 0.05 + 1e-9), atol=1e-12)


# ---------------------------------------------------------------------------
# Batches, records and validation
# ---------------------------------------------------------------------------


def test_a_mixed_batch_keeps_the_paper_run_unchanged():
    plain = _run(None, tau_max=5.0, label="plain")
    sea = _run(Conditions(current=Current(0.2, 1.0)), tau_max=5.0, label="sea")
    alone = simulate(plain, _OPT)
    both = simulate([plain, sea], _OPT)
    assert alone.records.shape[-1] == 27 and both.records.shape[-1] == 45
    assert np.array_equal(both.records[0, ..., :27], alone.records[0], equal_nan=True)
    assert np.isnan(both.records[0, ..., 27:]).all()
    assert np.array_equal(both.accumulators[0], alone.accumulators[0], equal_nan=True)
    with pytest.raises(KeyError, match="conditions"):
        alone.channel("tau_wind")


def test_validation_names_the_field():
    with pytest.raises(ValueError, match="sensors.position.rate"):
        bad = Sensors(position=SensorChannel(noise_std=0.1, rate=3.0))
        simulate(_run(Conditions(sensors=bad)), _OPT)
    with pytest.raises(ValueError, match="latency"):
        simulate(_run(Conditions(sensors=Sensors(heading=SensorChannel(latency=0.015)))), _OPT)
    with pytest.raises(TypeError, match="conditions"):
        _run("sea")
    with pytest.raises(ValueError, match="rate_limit"):
        Actuators(rate_limit=1.0)
    with pytest.raises(ValueError, match="hull"):
        _run(Conditions(hull=()))


def test_results_folder_and_figures_hold_the_conditions(tmp_path):
    """The conditions' channels reach timeseries.nc with units, and the sea figures are made."""
    from shoal.report.figures import make_figures
    from shoal.report.results import load_results, write_results

    sens = Sensors(position=SensorChannel(noise_std=0.05, rate=10.0))
    cond = Conditions(current=Current(0.2, 1.0), seed=3, sensors=sens)
    res = simulate([_run(cond, tau_max=5.0, label="sea")],
                   dataclasses.replace(_OPT, t_end=5.0, record_interval=0.1))  # fmt: skip
    folder = write_results(res, tmp_path / "out")
    loaded = load_results(folder)
    ds = loaded.dataset
    assert ds["tau_current"].attrs["units"] == "N, N, N m"
    np.testing.assert_array_equal(ds["eta_m"].values, res.channel("eta_m"))
    stems = []
    for fo in make_figures(loaded):
        stems.append(fo.stem)
        import matplotlib.pyplot as plt

        plt.close(fo.figure)
    assert "fig17_environment_loads" in stems and "fig18_measurements" in stems
    assert loaded.provenance["seed"] == 3 and "seed" in loaded.provenance["randomness"]


@shoal.kernel
def _coupled_backstepping(p, m, t, meas, ref, theta_hat, fleet, i, out):
    _backstepping(p, m, t, meas, ref, theta_hat, out)


@dataclasses.dataclass(frozen=True)
class _CoupledBackstepping(Backstepping):
    """The paper's controller declared as coupled (it ignores the fleet): the fleet path."""

    coupled = True

    def kernel(self):
        return _coupled_backstepping


def test_fleet_path_at_sea_gives_the_vessel_paths_numbers():
    """With conditions too, the fleet path (a coupled controller that ignores the fleet) and
    the per-vessel path give the same numbers bit for bit (sampled control, which runs every
    part of the loop: the sample, the held stages, sensors and actuators; two kernels fewer
    to compile in CI than also checking continuous control)."""
    period = 0.05
    sc = shoal.paper_scenario()
    sens = Sensors(position=SensorChannel(noise_std=0.02, rate=10.0, latency=0.1),
                   heading=SensorChannel(noise_std=0.005, bias_walk=0.001))  # fmt: skip
    act = Actuators(time_constant=(0.05, 0.05, 0.0), dead_band=0.01)
    current = Current(0.1, 2.0, speed_std=0.02)
    cond = Conditions(current=current, sensors=sens, seed=9, actuators=act)
    run = dataclasses.replace(sc.runs()[0], conditions=cond)
    gains = {f.name: getattr(run.controller, f.name) for f in dataclasses.fields(run.controller)}
    fleet_run = dataclasses.replace(run, controller=_CoupledBackstepping(**gains))
    opts = dataclasses.replace(sc.options, t_end=20.0, control_period=period)
    a = simulate(run, opts)
    b = simulate(fleet_run, opts)
    assert a.records.shape[-1] == 45
    assert np.array_equal(a.records, b.records, equal_nan=True)
    assert np.array_equal(a.accumulators, b.accumulators, equal_nan=True)


def test_runs_with_different_series_intervals_batch_as_alone():
    """A batch may mix series intervals (a sweep over environment.series_interval): each
    run's numbers are those it has alone."""
    cur = Current(0.2, 0.5, speed_std=0.05, direction_std=0.2, speed_time_constant=5.0)
    runs = [_run(Conditions(current=cur, series_interval=h, seed=2), tau_max=5.0, label=f"{h}")
            for h in (0.1, 0.25, 0.05)]  # fmt: skip
    both = simulate(runs, _OPT)
    for i, r in enumerate(runs):
        alone = simulate(r, _OPT)
        assert np.array_equal(both.records[i], alone.records[0], equal_nan=True)
    assert not np.array_equal(both.records[0], both.records[1], equal_nan=True)
    with pytest.raises(ValueError, match="series_interval"):
        simulate(_run(Conditions(current=cur, series_interval=1e-6)), _OPT)


def test_wind_from_starboard_pushes_the_vessel_to_port():
    """Heading north, the air moving towards the west (a wind from the east, on the
    starboard beam): the uncontrolled vessel drifts west (y < 0), and the recorded load at
    t = 0 is Isherwood's for a beam wind."""
    from shoal.environment.wind import Wind, isherwood72
    from shoal.model.geometry import CYBERSHIP2_HULL

    cond = Conditions(wind=Wind(6.0, -math.pi / 2))
    res = simulate(_run(cond), dataclasses.replace(_OPT, t_end=10.0))
    eta = res.channel("eta")[0, :, 0]
    assert eta[-1, 1] < -0.05 and abs(eta[-1, 0]) < abs(eta[-1, 1])
    tau, *_ = isherwood72(-math.pi / 2, 6.0, CYBERSHIP2_HULL)
    np.testing.assert_allclose(res.channel("tau_wind")[0, 0, 0], tau, rtol=1e-12, atol=1e-15)
    assert tau[1] < 0


def test_wave_loads_in_the_loop_are_the_closed_form_at_the_vessels_pose():
    """The engine's recorded first-order and drift loads equal the NumPy Froude-Krylov and
    drift references at the recorded pose and time, for the run's seeded components; the
    sea is the same for every run with the same seed."""
    from shoal.environment.waves import Waves, froude_krylov_box, mean_drift
    from shoal.model.geometry import CYBERSHIP2_HULL as H

    waves = Waves(hs=0.03, tp=1.0, direction=0.4, n_frequencies=12)
    cond = Conditions(waves=waves, seed=11)
    res = simulate(_run(cond, tau_max=3.0), dataclasses.replace(_OPT, t_end=6.0))
    comps = waves.components(np.random.default_rng([11, 3]))  # the engine's stream
    eta = res.channel("eta")[0, :, 0]
    rho_g = waves.water_density * waves.gravity
    for k in (0, 17, 60, len(res.time) - 1):
        x1 = froude_krylov_box(comps, H.length, H.beam, H.draft, res.time[k], eta[k, 0],
                               eta[k, 1], eta[k, 2], rho_g)  # fmt: skip
        d = mean_drift(comps, H.length, H.beam, H.draft, eta[k, 2], rho_g)
        np.testing.assert_allclose(res.channel("tau_wave")[0, k, 0], np.ravel(x1), rtol=1e-9,
                                   atol=1e-12)  # fmt: skip
        np.testing.assert_allclose(res.channel("tau_drift")[0, k, 0], np.ravel(d), rtol=1e-5,
                                   atol=1e-9)  # fmt: skip
    assert np.abs(res.channel("tau_wave")[0, :, 0]).max() > 0.1


def test_conditions_summary_names_every_element():
    from shoal.environment.waves import Waves
    from shoal.environment.wind import Wind

    cond = Conditions(
        current=Current(0.2, math.radians(60)),
        wind=Wind(8.0, math.radians(135), gust="harris"),
        waves=Waves(hs=0.03, tp=1.0),
        sensors=Sensors(position=SensorChannel(noise_std=0.01, rate=20.0, latency=0.02)),
        actuators=Actuators(time_constant=0.1),
        seed=7,
    )
    text = cond.summary()
    for words in ("current 0.2 m/s towards 60 deg", "wind 8 m/s towards 135 deg",
                  "harris gusts", "Hs 0.03 m", "position noise 0.01 m", "20 Hz",
                  "latency 0.02 s", "lag 0.1/0.1/0.1 s", "seed 7"):  # fmt: skip
        assert words in text, (words, text)
    assert Conditions().summary() == "seed 0"


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@st.composite
def _any_conditions(draw):
    from shoal.environment.waves import Waves
    from shoal.environment.wind import Wind

    f = st.floats
    cur = Current(draw(f(0, 2)), draw(f(-7, 7)), speed_std=draw(f(0, 0.3)),
                  direction_std=draw(f(0, 1)), speed_time_constant=draw(f(1, 200)))  # fmt: skip
    gust = draw(st.sampled_from([None, "harris", "norsok"]))
    coefficients = draw(st.sampled_from(["isherwood", "blendermann"]))
    wind = Wind(draw(f(0, 30)), draw(f(-7, 7)), gust=gust, coefficients=coefficients)
    try:
        waves = Waves(hs=draw(f(0.005, 0.08)), tp=draw(f(0.6, 3.0)), direction=draw(f(-7, 7)),
                      n_frequencies=draw(st.integers(1, 12)))  # fmt: skip
    except ValueError:  # too steep a sea: refused with its own message
        waves = None
    rate = st.sampled_from([None, 100.0, 50.0, 20.0, 10.0, 1.0])
    latency = st.sampled_from([0.0, 0.01, 0.05, 0.3])
    sens = Sensors(*[SensorChannel(draw(f(0, 0.1)), draw(f(0, 0.05)), draw(rate), draw(latency))
                     for _ in range(4)])  # fmt: skip
    lag = draw(f(0.0, 0.5))
    act = Actuators(time_constant=lag, rate_limit=draw(f(1, 100)) if lag > 0 else math.inf,
                    dead_band=draw(f(0, 0.5)))  # fmt: skip
    pick = draw(st.lists(st.booleans(), min_size=5, max_size=5))
    seed = draw(st.integers(0, 2**40))
    return Conditions(current=cur if pick[0] else None, wind=wind if pick[1] else None,
                      waves=waves if pick[2] else None, sensors=sens if pick[3] else None,
                      actuators=act if pick[4] else None, seed=seed)  # fmt: skip


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cond=_any_conditions())
def test_any_valid_conditions_run_or_report_their_divergence(cond):
    """Whatever valid sea, sensors and actuators: the run ends finite, or its divergence is
    reported with time, vessel and state; never an exception from inside the engine."""
    res = simulate(_run(cond, tau_max=5.0), dataclasses.replace(_OPT, t_end=2.0))
    if res.diverged[0]:
        assert "diverged at t =" in res.failure_message(0)
    else:
        assert np.isfinite(res.records).all()
        from shoal.engine.options import METRIC_FIELDS

        acc = np.delete(res.accumulators, METRIC_FIELDS.index("min_distance"), axis=-1)
        assert np.isfinite(acc).all()  # (one vessel has no least distance: inf)
