"""The RK4 engine: order of convergence, agreement with solve_ivp and with the independent
NumPy implementation, batching, divergence reporting, metric accumulators, reproducibility."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import shoal
from shoal import (
    CYBERSHIP2_FU2021,
    HGO,
    Backstepping,
    NoObserver,
    Run,
    SaturationKind,
    SimulationDiverged,
    SimulationOptions,
    circle,
    simulate,
    straight_line,
)
from shoal.report import metrics
from shoal.scenario.definition import PAPER_TAU_MAX

STATE = slice(0, 6)  # eta and nu in the record layout (see shoal.engine.options.CHANNELS)


def _same(a, b):
    """Bit-identical arrays, NaN equal to NaN."""
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


# ---------------------------------------------------------------------------
# (a) fourth-order convergence on a smooth configuration
# ---------------------------------------------------------------------------


def _smooth_run(observer, path, eta0):
    p = CYBERSHIP2_FU2021
    return Run(
        nominal=[p],
        plant=[p.scaled(1.05)],
        eta0=np.array([eta0]),
        nu0=np.zeros((1, 3)),
        offsets=np.array([[0.0, 2.0, 0.0]]),
        path=path,
        tau_max=np.full(3, 1e9),  # never clipped
        observer=observer,
        controller=Backstepping(saturation=SaturationKind.IDENTITY),  # no SC knee
    )


@pytest.mark.parametrize(
    ("observer", "path", "eta0"),
    [
        (HGO(3.0), circle(radius=30.0), (-5.0, -35.0, 0.3)),
        (NoObserver(), straight_line(), (-5.0, -4.0, 0.3)),
    ],
    ids=["hgo-circle", "none-line"],
)
def test_rk4_fourth_order(observer, path, eta0):
    run = _smooth_run(observer, path, eta0)
    dt = 0.04
    states = {}
    for k in (1, 2, 4, 8):
        res = simulate(run, SimulationOptions(dt=dt / k, t_end=10.0, record_interval=dt))
        assert not res.diverged[0]
        states[k] = res.records[0, :, 0, STATE]
    errs = [np.abs(states[k] - states[8]).max() for k in (1, 2, 4)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    print(f"RK4 {observer.name}: errors {errs}, observed orders {orders}")
    assert errs[-1] > 1e-11  # well above rounding, so the orders mean something
    for q in orders:
        assert 3.6 <= q <= 4.4


# ---------------------------------------------------------------------------
# (b) agreement with scipy's DOP853 on the paper's SC-ESO scheme
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dop853_sc_eso_60s(numpy_baseline):
    """Final state at t = 60 s of the SC-ESO closed loop integrated by solve_ivp.

    The right-hand side is benchmarks/numpy_baseline.py's, which shares no code with the
    engine; the configuration is the paper preset's (bandwidth ESO, tau_max (10, 10, 5),
    plant 1.05 x Table 1, kinematic Cbar).
    """
    from scipy.integrate import solve_ivp

    nb = numpy_baseline
    cfg = nb._Config("sc-eso", PAPER_TAU_MAX, None, 3.0, 1.05, "literal", "kinematic")
    y0 = np.zeros((3, 6 + cfg.n_obs))
    y0[:, 0:3] = nb.ETA0
    y0[:, 6:9] = nb.ETA0  # z1(0) = eta(0), z2 = z3 = 0

    def rhs(t, y):
        return nb._closed_loop_rhs(t, y.reshape(y0.shape), cfg).ravel()

    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, 60.0), y0.ravel(), method="DOP853", rtol=1e-12, atol=1e-12)
    print(f"solve_ivp DOP853 60 s: {time.perf_counter() - t0:.1f} s, {sol.t.size} steps")
    assert sol.success
    return sol.y[:, -1].reshape(y0.shape)


def _engine_final_state(dt):
    scenario = shoal.paper_scenario()
    run = scenario.runs()[0]
    assert run.label == "SC-ESO"
    res = simulate(run, SimulationOptions(dt=dt, t_end=60.0, record_interval=60.0))
    assert res.time[-1] == 60.0
    return res.records[0, -1, :, STATE]


@pytest.mark.slow
@pytest.mark.parametrize(("dt", "tol"), [(0.01, 1e-4), (0.001, 1e-6)])
def test_matches_solve_ivp(dop853_sc_eso_60s, dt, tol):
    # RK4 converges only at second order here: the clip, the SC knee and fal's linear zone
    # make the right-hand side C0/C1 at a few instants. Observed: 5.4e-5 m at dt = 0.01,
    # 5.4e-7 m at dt = 0.001 (solve_ivp's own error, rtol 1e-12 vs 1e-13: 3.5e-9).
    state = _engine_final_state(dt)
    eta_err = np.abs(state[:, 0:3] - dop853_sc_eso_60s[:, 0:3]).max()
    nu_err = np.abs(state[:, 3:6] - dop853_sc_eso_60s[:, 3:6]).max()
    print(f"engine dt={dt}: |eta - eta_DOP853| = {eta_err:.3g}, |nu - nu_DOP853| = {nu_err:.3g}")
    assert eta_err < tol
    assert nu_err < tol


# ---------------------------------------------------------------------------
# (c) batching and threads
# ---------------------------------------------------------------------------


def _mixed_runs():
    short = SimulationOptions(dt=0.01, t_end=15.0, record_interval=0.05)
    base = shoal.paper_scenario(options=short)
    runs = base.runs()  # SC-ESO, ESO, HGO, none
    runs += shoal.paper_scenario(tau_max=(5.0, 5.0, 2.5), hgo_gain=1.5).runs()[::2]
    runs += shoal.paper_scenario(baseline="hard-clip", cbar="full").runs()[1:3]
    p = CYBERSHIP2_FU2021
    single = Run(
        nominal=[p],
        plant=[p.scaled(0.95)],
        eta0=np.array([[1.0, -31.0, 0.1]]),
        nu0=np.zeros((1, 3)),
        offsets=np.zeros((1, 3)),
        path=circle(radius=30.0),  # one segment, grouped with nothing else
        tau_max=np.array([10.0, 10.0, 5.0]),
        observer=runs[0].observer,
        controller=runs[0].controller,
        label="single",
    )
    runs.append(single)
    return runs, short


@pytest.fixture(scope="module")
def mixed_batch():
    runs, opts = _mixed_runs()
    return runs, opts, simulate(runs, opts)


def test_batch_equals_one_by_one(mixed_batch):
    runs, opts, batch = mixed_batch
    assert batch.records.shape[:3] == (len(runs), opts.n_records, 3)
    for i, run in enumerate(runs):
        alone = simulate(run, opts)
        n_v = run.n_vessels
        assert _same(batch.records[i, :, :n_v], alone.records[0]), run.label
        assert _same(batch.accumulators[i, :n_v], alone.accumulators[0]), run.label
        assert batch.status[i] == alone.status[0]
        # padding for the one-vessel run
        assert np.all(np.isnan(batch.records[i, :, n_v:]))
    # runs that differ only in a parameter really differ (HGO gain 3 vs 1.5)
    assert runs[2].label == runs[5].label == "HGO"
    assert not _same(batch.records[2], batch.records[5])


def test_threads_do_not_change_numbers(mixed_batch):
    runs, opts, batch = mixed_batch
    from dataclasses import replace

    one = simulate(runs, replace(opts, threads=1))
    assert _same(one.records, batch.records)
    assert _same(one.accumulators, batch.accumulators)
    assert np.array_equal(one.status, batch.status)


# ---------------------------------------------------------------------------
# (d) agreement with the independent NumPy implementation
# ---------------------------------------------------------------------------

_NB_NAME = {"SC-ESO": "sc-eso", "ESO": "eso", "HGO": "hgo", "none": "none"}
_NB_CASES = [("literal", "kinematic", "SC-ESO"), ("literal", "full", "SC-ESO")]
_NB_CASES += [("literal", "full", "HGO")]
_NB_CASES += [
    (b, "kinematic", s)
    for b in ("literal", "hard-clip", "observer-only")
    for s in ("ESO", "HGO", "none")
    if (b, s) != ("observer-only", "ESO")  # the same closed loop as SC-ESO
]


@pytest.fixture(scope="module")
def engine_20s():
    cache = {}

    def get(baseline, cbar):
        if (baseline, cbar) not in cache:
            opts = SimulationOptions(dt=0.01, t_end=20.0, record_interval=0.01)
            cache[baseline, cbar] = shoal.run_scenario(
                shoal.paper_scenario(baseline=baseline, cbar=cbar, options=opts)
            )
        return cache[baseline, cbar]

    return get


@pytest.mark.parametrize(("baseline", "cbar", "scheme"), _NB_CASES)
def test_matches_numpy_baseline(numpy_baseline, engine_20s, baseline, cbar, scheme):
    res = engine_20s(baseline, cbar)
    (i,) = [k for k, r in enumerate(res.runs) if r.label == scheme]
    ref = numpy_baseline.simulate_paper_numpy(
        _NB_NAME[scheme],
        dt=0.01,
        t_end=20.0,
        limits=PAPER_TAU_MAX,
        baseline=baseline,
        cbar=cbar,
    )
    np.testing.assert_allclose(res.time, ref["t"], atol=1e-12)
    worst = 0.0
    for name in numpy_baseline.RECORD_KEYS:
        ours = res.channel(name)[i]
        theirs = ref[name]
        err = np.abs(ours - theirs).max() / max(1.0, np.abs(theirs).max())
        worst = max(worst, err)
        assert err < 1e-9, name
    print(f"numpy baseline {baseline}/{cbar}/{scheme}: worst scaled difference {worst:.2g}")


# ---------------------------------------------------------------------------
# (e) divergence
# ---------------------------------------------------------------------------


def test_printed_gains_diverge(printed_result):
    res = printed_result
    labels = [r.label for r in res.runs]
    eso_runs = [i for i, lab in enumerate(labels) if lab in ("SC-ESO", "ESO")]
    assert all(res.diverged[i] for i in eso_runs)
    # HGO and no observer do not use the ESO gains
    assert not any(res.diverged[i] for i, lab in enumerate(labels) if lab in ("HGO", "none"))
    for i in eso_runs:
        t_fail, vessel = res.failure[i, 0], int(res.failure[i, 1])
        assert res.status[i] in (1, 2)
        assert 0 < t_fail < res.options.t_end
        msg = res.failure_message(i)
        assert f"t = {t_fail:.2f} s" in msg
        assert f"vessel {vessel + 1}" in msg
        assert labels[i] in msg
        # records: finite before the failure, NaN from it on
        before = res.time < t_fail
        assert np.all(np.isfinite(res.records[i, before]))
        assert np.all(np.isnan(res.records[i, ~before]))
        assert (~before).any()
        assert np.all(np.isnan(res.accumulators[i]))
    assert res.failure_message(labels.index("HGO")) == ""
    with pytest.raises(SimulationDiverged) as info:
        res.raise_on_divergence()
    for i in eso_runs:
        assert res.failure_message(i) in str(info.value)


def test_no_divergence_no_raise(paper_result):
    assert not paper_result.diverged.any()
    paper_result.raise_on_divergence()


def test_runaway_criteria_are_applied():
    # an absurdly tight speed limit makes a healthy run count as diverged
    from shoal.engine.options import DivergenceCriteria

    opts = SimulationOptions(dt=0.01, t_end=20.0, divergence=DivergenceCriteria(max_speed=0.2))
    res = shoal.run_scenario(shoal.paper_scenario(options=opts))
    assert res.status.tolist() == [2, 2, 2, 2]
    assert np.all(np.abs(res.failure[:, 5:7]).max(axis=1) > 0.2)


# ---------------------------------------------------------------------------
# (f) accumulators vs metrics computed from the records
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def every_step():
    opts = SimulationOptions(
        dt=0.01, t_end=100.0, record_interval=0.01, formation_threshold=0.5, transient=50.0
    )
    return shoal.run_scenario(shoal.paper_scenario(options=opts))


def test_accumulators_match_record_metrics(every_step):
    res = every_step
    t = res.time
    T = t[-1]
    table = metrics.metrics_table(res)
    eta_e = res.channel("eta_e")
    v_e = res.channel("v_e")
    for i, run in enumerate(res.runs):
        for v in range(run.n_vessels):
            row = table[(table["run"] == i) & (table["vessel"] == v + 1)].iloc[0]
            signals = {
                "x": eta_e[i, :, v, 0],
                "y": eta_e[i, :, v, 1],
                "psi": eta_e[i, :, v, 2],
                "ve": np.linalg.norm(v_e[i, :, v], axis=-1),
            }
            for name, e in signals.items():
                assert row[f"iae_{name}"] == pytest.approx(metrics.iae(t, e), rel=1e-9)
                assert row[f"ise_{name}"] == pytest.approx(metrics.ise(t, e), rel=1e-9)
                assert row[f"rmse_mean_{name}"] == pytest.approx(metrics.rmse_mean(t, e), rel=1e-9)
                assert row[f"rmse_integral_{name}"] == pytest.approx(
                    metrics.rmse_integral(t, e), rel=1e-9
                )
            pos = np.hypot(eta_e[i, :, v, 0], eta_e[i, :, v, 1])
            assert row["iae_position"] == pytest.approx(metrics.iae(t, pos), rel=1e-9)
            ttf = metrics.time_to_formation(t, pos, res.options.formation_threshold)
            assert row["time_to_formation"] == pytest.approx(ttf, rel=1e-9, nan_ok=True)
            tau = res.channel("tau")[i, :, v]
            tau_c = res.channel("tau_c")[i, :, v]
            frac = metrics.saturated_fraction(t, tau_c, run.tau_min[v], run.tau_max[v])
            est = np.linalg.norm(
                res.channel("theta_hat")[i, :, v] - res.channel("theta")[i, :, v], axis=-1
            )
            for j, ch in enumerate("uvr"):
                assert row[f"saturated_fraction_{ch}"] == pytest.approx(frac[j], abs=1e-12)
                assert row[f"peak_tau_{ch}"] == np.abs(tau[:, j]).max()
                assert row[f"peak_tau_c_{ch}"] == np.abs(tau_c[:, j]).max()
                assert row[f"mean_abs_tau_{ch}"] == pytest.approx(
                    metrics.iae(t, tau[:, j]) / T, rel=1e-9
                )
            assert row["est_mean"] == pytest.approx(metrics.iae(t, est) / T, rel=1e-9, abs=1e-15)
            assert row["est_rms"] == pytest.approx(
                math.sqrt(metrics.ise(t, est) / T), rel=1e-9, abs=1e-15
            )
            after = t >= res.options.transient
            assert row["est_max_after"] == est[after].max()
        xy = res.channel("eta")[i, :, :, 0:2]
        mind = metrics.min_pairwise_distance(xy)
        got = table[table["run"] == i]["min_distance"].to_numpy()
        np.testing.assert_allclose(got, mind, rtol=1e-12)
    # both outcomes of time_to_formation occur, and saturation occurs, so all are tested
    assert table["time_to_formation"].notna().any()
    assert table["time_to_formation"].isna().any()
    assert (table["saturated_fraction_u"] > 0).any()


def test_after_transient_statistics_are_trapezoidal(every_step):
    res = every_step
    t = res.time
    after = t >= res.options.transient
    table = metrics.metrics_table(res)
    row = table.iloc[0]
    est = np.linalg.norm(res.channel("theta_hat")[0, :, 0] - res.channel("theta")[0, :, 0], axis=-1)
    duration = t[-1] - t[after][0]
    expected = metrics.iae(t[after], est[after]) / duration
    assert row["est_mean_after"] == pytest.approx(expected, rel=1e-9)


# ---------------------------------------------------------------------------
# (g) reproducibility
# ---------------------------------------------------------------------------


def test_same_call_same_numbers():
    opts = SimulationOptions(dt=0.01, t_end=10.0)
    a = shoal.run_scenario(shoal.paper_scenario(options=opts))
    b = shoal.run_scenario(shoal.paper_scenario(options=opts))
    assert _same(a.records, b.records)
    assert _same(a.accumulators, b.accumulators)
    assert np.array_equal(a.time, b.time)


# ---------------------------------------------------------------------------
# options
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": math.nan}, "dt"),
        ({"t_end": -1.0}, "t_end"),
        ({"record_interval": -0.1}, "record_interval"),
        ({"dt": 0.01, "record_interval": 0.015}, "multiple"),
        ({"dt": 0.01, "record_interval": 0.005}, "multiple"),
        ({"threads": 0}, "threads"),
    ],
)
def test_options_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimulationOptions(**kwargs)


def test_record_times():
    opts = SimulationOptions(dt=0.01, t_end=2.0, record_interval=0.25)
    assert opts.n_steps == 200 and opts.n_records == 9
    res = shoal.run_scenario(shoal.paper_scenario(options=opts))
    np.testing.assert_allclose(res.time, np.arange(9) * 0.25, atol=1e-12)
    # the first record is the initial state
    np.testing.assert_allclose(
        res.channel("eta")[0, 0],
        [[-10.0, 46.0, math.radians(1)], [-15.0, 40.0, math.radians(1)],
         [-20.0, 60.0, math.radians(1)]],
    )  # fmt: skip
    np.testing.assert_array_equal(res.channel("nu")[0, 0], 0.0)
