"""The engine's fleet step and rates: a coupled fleet against an analytic solution, sampled-data
control (zero-order hold) against continuous control, discrete-time observers, chunked
advancement and progress, and the per-scheme generated kernels."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import shoal
from shoal import (
    ESO,
    Backstepping,
    NoObserver,
    Observer,
    Run,
    SimulationOptions,
    VesselParameters,
    simulate,
    straight_line,
)
from shoal.control.controllers import Controller, _backstepping
from shoal.control.observers import ObserverKernels
from shoal.engine import codegen
from shoal.engine import simulation as engine_simulation
from shoal.model.disturbances import DisturbanceModel


def _same(a, b):
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


# ---------------------------------------------------------------------------
# A coupled fleet: two unit masses joined by a spring, through a coupled controller
# ---------------------------------------------------------------------------


@shoal.kernel
def _spring_control(p, m, t, meas, ref, theta_hat, fleet, i, out):
    # tau_x = -k (x_i - x_j) toward the other vessel (vessel i's own row is fleet[i])
    j = 1 - i
    out[0] = -p[0] * (fleet[i, 0] - fleet[j, 0])
    out[1] = 0.0
    out[2] = 0.0
    out[3] = meas[3] - ref[3]
    out[4] = meas[4] - ref[4]
    out[5] = meas[5] - ref[5]


@dataclasses.dataclass(frozen=True)
class Spring(Controller):
    """A spring of stiffness k (N/m) between vessel 0 and vessel 1, along x."""

    k: float = 2.0
    name: str = "spring"
    coupled = True
    n_parameters = 1

    def parameters(self):
        return np.array([self.k])

    def kernel(self):
        return _spring_control


@dataclasses.dataclass(frozen=True)
class CoupledBackstepping(Backstepping):
    """The paper's controller declared as coupled (it ignores the fleet): the fleet path."""

    coupled = True

    def kernel(self):
        return _coupled_backstepping


@shoal.kernel
def _coupled_backstepping(p, m, t, meas, ref, theta_hat, fleet, i, out):
    _backstepping(p, m, t, meas, ref, theta_hat, out)


_UNIT = VesselParameters(1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, source="unit mass")


def _spring_run(k, x1, x2, u1, u2):
    return Run(
        nominal=[_UNIT, _UNIT],
        plant=[_UNIT, _UNIT],
        eta0=np.array([[x1, 0.0, 0.0], [x2, 0.0, 0.0]]),
        nu0=np.array([[u1, 0.0, 0.0], [u2, 0.0, 0.0]]),
        offsets=np.zeros((2, 3)),
        path=straight_line(length=1000.0),
        tau_max=np.full(3, 1e9),
        observer=NoObserver(),
        controller=Spring(k),
        disturbance=DisturbanceModel(),
    )


def test_coupled_spring_matches_the_analytic_solution():
    """x1'' = -k (x1 - x2), x2'' = -k (x2 - x1): the centre of mass moves uniformly and the
    separation q = x1 - x2 oscillates at omega = sqrt(2 k)."""
    k, x1, x2, u1, u2 = 2.0, 3.0, -1.0, 0.4, -0.1
    opts = SimulationOptions(dt=0.01, t_end=20.0, record_interval=0.1, transient=0.0)
    res = simulate(_spring_run(k, x1, x2, u1, u2), opts)
    assert not res.diverged.any()
    t = res.time
    w = math.sqrt(2 * k)
    q = (x1 - x2) * np.cos(w * t) + (u1 - u2) / w * np.sin(w * t)
    c = (x1 + x2) / 2 + (u1 + u2) / 2 * t
    eta = res.channel("eta")[0]
    np.testing.assert_allclose(eta[:, 0, 0], c + q / 2, atol=1e-7)  # RK4 error, 1e-8 here
    np.testing.assert_allclose(eta[:, 1, 0], c - q / 2, atol=1e-7)
    np.testing.assert_allclose(eta[:, :, 1:], 0.0, atol=1e-12)  # no motion in y or yaw
    # fourth order: halving dt divides the error by about 16
    errs = []
    for dt in (0.05, 0.025):
        r = simulate(_spring_run(k, x1, x2, u1, u2), dataclasses.replace(opts, dt=dt))
        errs.append(np.abs(r.channel("eta")[0][:, 0, 0] - (c + q / 2)).max())
    assert 12 < errs[0] / errs[1] < 20, errs


def test_fleet_path_gives_the_vessel_paths_numbers():
    """An uncoupled scheme gives bit for bit the same numbers on the fleet path (a coupled
    controller that ignores the fleet) as on the faster per-vessel path."""
    sc = shoal.paper_scenario()
    opts = dataclasses.replace(sc.options, t_end=30.0)
    run = sc.runs()[0]
    fleet_run = dataclasses.replace(run, controller=CoupledBackstepping(**_fields(run.controller)))
    a = simulate(run, opts)
    b = simulate(fleet_run, opts)
    assert _same(a.records, b.records)
    assert _same(a.accumulators, b.accumulators)


def _fields(ctrl):
    return {f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl)}


# ---------------------------------------------------------------------------
# Sampled-data control
# ---------------------------------------------------------------------------


def _paper(t_end=20.0, **kw):
    sc = shoal.paper_scenario()
    return sc.runs()[0], dataclasses.replace(sc.options, t_end=t_end, **kw)


def test_zoh_at_dt_converges_to_continuous_control_at_first_order():
    """A command held over one step differs from continuous control by O(dt): halving dt
    halves the difference (the hold, not RK4, is the error). A smooth configuration (no SC
    knee, no actuator clip), so that only the hold is in the error."""
    p = shoal.CYBERSHIP2_FU2021
    run = Run(
        nominal=[p],
        plant=[p.scaled(1.05)],
        eta0=np.array([[-5.0, -35.0, 0.3]]),
        nu0=np.zeros((1, 3)),
        offsets=np.array([[0.0, 2.0, 0.0]]),
        path=shoal.circle(radius=30.0),
        tau_max=np.full(3, 1e9),
        observer=ESO(),
        controller=Backstepping(saturation=shoal.SaturationKind.IDENTITY),
    )
    diffs = []
    for dt in (0.01, 0.005):
        opts = SimulationOptions(dt=dt, t_end=10.0, record_interval=0.05, transient=0.0)
        cont = simulate(run, opts)
        held = simulate(run, dataclasses.replace(opts, control_period=dt))
        assert not (held.diverged.any() or cont.diverged.any())
        diffs.append(np.abs(held.channel("eta")[0] - cont.channel("eta")[0]).max())
    assert 1.7 < diffs[0] / diffs[1] < 2.3, diffs


def test_sampled_control_holds_the_command_between_samples():
    run, opts = _paper(t_end=5.0, record_interval=0.01, control_period=0.05)
    res = simulate(run, opts)
    tau_c = res.channel("tau_c")[0]  # (n_rec, V, 3), one record per step
    # constant within each control period of 5 steps, changing from one period to the next
    blocks = tau_c[:500].reshape(100, 5, 3, 3)
    assert np.all(blocks == blocks[:, :1])
    assert np.any(blocks[1:, 0] != blocks[:-1, 0])


def test_sampled_control_approaches_continuous_control():
    """The paper's run under sampled control: at 100 and 50 Hz its position IAE is within 1%
    and 3% of continuous control's and no actuator runs into its limit more; at 20 Hz
    (T_c = 0.05 s) the third vessel's surge force runs into its limit (10 N)."""
    run, opts = _paper(t_end=60.0)
    cont = simulate(run, opts)
    iae_c = cont.accumulators[0, :, :2]
    for period, rtol in ((0.01, 0.01), (0.02, 0.03)):
        held = simulate(run, dataclasses.replace(opts, control_period=period))
        assert not held.diverged.any()
        np.testing.assert_allclose(held.accumulators[0, :, :2], iae_c, rtol=rtol)
        assert not np.array_equal(held.accumulators[0, :, :2], iae_c)
    slow = simulate(run, dataclasses.replace(opts, control_period=0.05))
    assert slow.accumulators[0, 2, 8] == 10.0 > cont.accumulators[0, 2, 8]


@pytest.mark.parametrize(
    ("period", "match"),
    [(0.015, "whole multiple of dt"), (-1.0, "positive"), (1e6, "must not exceed t_end")],
)
def test_control_period_is_validated(period, match):
    with pytest.raises(ValueError, match=match):
        SimulationOptions(dt=0.01, t_end=10.0, control_period=period)


# ---------------------------------------------------------------------------
# A discrete-time observer: an update kernel, once per sample
# ---------------------------------------------------------------------------


@shoal.kernel
def _count_init(p, m, meas, z):
    z[0] = 0.0


@shoal.kernel
def _count_estimate(p, m, z, meas, theta_hat):
    theta_hat[0] = p[0] * z[0]
    theta_hat[1] = 0.0
    theta_hat[2] = 0.0


@shoal.kernel
def _count_derivative(p, m, t, z, meas, tau, dz):
    dz[0] = 1e9  # a discrete-time observer's derivative is never used


@shoal.kernel
def _count_update(p, m, t, period, z, meas, tau):
    z[0] += 1.0


@dataclasses.dataclass(frozen=True)
class SampleCounter(Observer):
    """theta_hat_x = scale times the number of updates so far."""

    scale: float = 1e-3
    name: str = "counter"
    n_parameters = 1

    @property
    def n_states(self):
        return 1

    def parameters(self):
        return np.array([self.scale])

    def kernels(self):
        return ObserverKernels(_count_init, _count_estimate, _count_derivative, _count_update)


def test_discrete_observer_updates_once_per_sample():
    run, opts = _paper(t_end=2.0, record_interval=0.05, control_period=0.05)
    run = dataclasses.replace(run, observer=SampleCounter())
    res = simulate(run, opts)
    th = res.channel("theta_hat")[0][:, :, 0]
    # the estimate used at sample j is taken before that sample's update: j updates so far
    expected = 1e-3 * np.arange(len(res.time))
    np.testing.assert_allclose(th, np.repeat(expected[:, None], 3, axis=1), rtol=0, atol=1e-15)


def test_discrete_observer_needs_a_control_period():
    run, opts = _paper(t_end=1.0)
    run = dataclasses.replace(run, observer=SampleCounter())
    with pytest.raises(ValueError, match="control_period"):
        simulate(run, opts)


# ---------------------------------------------------------------------------
# Chunks of steps: progress, and the same numbers in any chunking and thread count
# ---------------------------------------------------------------------------


def _mixed():
    sc = shoal.paper_scenario()
    runs = sc.runs()
    # printed ESO gains diverge: a failure in the middle of a chunk
    runs.append(dataclasses.replace(runs[0], observer=ESO.printed(), label="printed"))
    # (they run away at t = 75.6 s)
    return runs, dataclasses.replace(sc.options, t_end=80.0, record_interval=0.1)


@pytest.mark.parametrize("sampled", [False, True])
def test_chunking_and_threads_do_not_change_numbers(monkeypatch, sampled):
    runs, opts = _mixed()
    if sampled:
        opts = dataclasses.replace(opts, control_period=0.05)
    whole = simulate(runs, opts)
    monkeypatch.setattr(engine_simulation, "_CHUNK_SECONDS", 1e-5)  # a few steps a call
    calls = []
    chunked = simulate(runs, dataclasses.replace(opts, threads=1), lambda d, n: calls.append(d))
    assert len(calls) > 100
    assert calls == sorted(calls) and calls[-1] == len(runs) * (opts.n_steps + 1)
    for name in ("records", "accumulators", "status", "failure"):
        assert _same(getattr(whole, name), getattr(chunked, name)), name
    one = [simulate(r, opts) for r in runs]
    for k, r in enumerate(one):
        assert _same(r.records[0], whole.records[k])
        assert _same(r.failure[0], whole.failure[k])
    if not sampled:
        assert whole.diverged[-1] and not whole.diverged[:-1].any()


# ---------------------------------------------------------------------------
# Generated kernels: keyed by the plug-ins' sources, cached on disk
# ---------------------------------------------------------------------------


_PLUGIN = """
import numpy as np
import shoal

@shoal.kernel
def _zero(p, m, t, meas, ref, theta_hat, out):
    for j in range(3):
        out[j] = 0.0
        out[3 + j] = meas[3 + j] - ref[3 + j]

class Idle(shoal.Controller):
    name = "idle"
    n_parameters = 1
    def parameters(self):
        return np.zeros(1)
    def kernel(self):
        return _zero
"""


def test_scheme_key_follows_the_plugin_source(tmp_path):
    from shoal.control.plugins import build

    obs = NoObserver().kernels()
    path = tmp_path / "idle.py"
    path.write_text(_PLUGIN)
    first = build(f"{path}:Idle", "controller")
    key1, cacheable = codegen.scheme_key((*obs, None, first.kernel()), False, False)
    assert cacheable
    again = codegen.scheme_key((*obs, None, first.kernel()), False, False)
    assert again == (key1, True)
    other = tmp_path / "idle2.py"
    other.write_text(_PLUGIN + "\n# edited\n")
    second = build(f"{other}:Idle", "controller")
    key2, _ = codegen.scheme_key((*obs, None, second.kernel()), False, False)
    assert key2 != key1
    # the built-in scheme depends on its observer: another one gives another key
    eso = ESO().kernels()
    key3, _ = codegen.scheme_key((*eso, None, first.kernel()), False, False)
    assert key3 not in (key1, key2)
    # and the plug-in runs
    run = dataclasses.replace(_paper(t_end=1.0)[0], controller=second)
    res = simulate(run, SimulationOptions(t_end=1.0))
    assert not res.diverged.any()
    assert np.all(res.channel("tau")[0] == 0.0)


def test_a_closure_gets_a_kernel_compiled_in_memory():
    def make(gain):
        @shoal.kernel
        def control(p, m, t, meas, ref, theta_hat, out):
            for j in range(3):
                out[j] = -gain * (meas[j] - ref[j])
                out[3 + j] = meas[3 + j] - ref[3 + j]

        return control

    fn = make(0.5)
    obs = NoObserver().kernels()
    _, cacheable = codegen.scheme_key((*obs, None, fn), False, False)
    assert not cacheable


def test_scheme_key_follows_an_imported_constant(tmp_path, monkeypatch):
    """A constant the plug-in imports from another file is part of the key."""
    from shoal.control.plugins import build

    (tmp_path / "gains_mod.py").write_text("GAIN = 1.0\n")
    (tmp_path / "uses.py").write_text(
        _PLUGIN.replace("import shoal\n", "import shoal\nfrom gains_mod import GAIN\n").replace(
            "out[j] = 0.0", "out[j] = GAIN"
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    obs = NoObserver().kernels()
    ctrl = build(f"{tmp_path / 'uses.py'}:Idle", "controller")
    key1, _ = codegen.scheme_key((*obs, None, ctrl.kernel()), False, False)
    ctrl.kernel().py_func.__globals__["GAIN"] = 2.0  # as if gains_mod.py had been edited
    key2, _ = codegen.scheme_key((*obs, None, ctrl.kernel()), False, False)
    assert key1 != key2


def test_a_cache_folder_that_cannot_be_written_compiles_in_memory(monkeypatch):
    """The scheme's source cannot be written to the cache: the kernel still runs."""
    run, opts = _paper(t_end=1.0)
    run = dataclasses.replace(run, controller=Spring(1.0), nominal=[_UNIT] * 3, plant=[_UNIT] * 3)

    def refuse(path, text):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(codegen, "_write_once", refuse)
    monkeypatch.setattr(codegen, "_LOADED", {})
    res = simulate(run, SimulationOptions(t_end=0.5))
    assert res.status.shape == (1,)


@pytest.mark.parametrize(
    ("value", "match"),
    [("0.015", "whole multiple of simulation.dt"), ("1e6", "must not exceed t_end")],
)
def test_control_period_in_a_file_is_validated(value, match):
    from pathlib import Path

    from shoal.scenario.files import load_scenario
    from shoal.scenario.schema import ScenarioFileError

    paper = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
    with pytest.raises(ScenarioFileError, match=match) as err:
        load_scenario(paper, {"simulation.control_period": float(value)})
    assert "simulation.control_period" in str(err.value)
    ok = load_scenario(paper, {"simulation.control_period": 0.05})
    assert ok.options.control_every == 5
