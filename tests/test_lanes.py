"""The lane kernel (shoal.engine.lanes) gives the general engine's numbers bit for bit.

Every test simulates the same runs twice, through the lanes (several vessels in lock-step,
SIMD) and through the general engine (``lanes=False``), and requires identical records,
accumulators, statuses and failure rows: on the paper's schemes, on perturbed batches whose
lane count is not a multiple of the block width, on every saturation kind, both Cbar
readings, other paths and disturbances, one to five vessels, diverging runs (whose failure
time, vessel and state must match), any thread count and any chunking; and the runs it does
not cover are named with the reason.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shoal
from shoal.control.controllers import Backstepping
from shoal.control.observers import ESO, HGO, NoObserver, ObserverKernels
from shoal.control.saturation import SaturationKind
from shoal.engine import lanes
from shoal.engine.options import DivergenceCriteria, SimulationOptions
from shoal.engine.simulation import simulate
from shoal.guidance.path import circle, straight_line
from shoal.model.disturbances import NO_DISTURBANCE, PAPER_DISTURBANCE, DisturbanceModel
from shoal.model.vessel import CbarReading

REPO = Path(__file__).resolve().parents[1]


def _perturbed(n: int, seed: int) -> list:
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        from bench_engine import perturbed_runs
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    return perturbed_runs(n, seed=seed)


@pytest.fixture(scope="module")
def paper():
    return shoal.paper_scenario()


@pytest.fixture(scope="module")
def sc_eso(paper):
    return paper.run_for(paper.schemes[0])


def assert_same(runs, opts, **kw):
    """Simulate through the lanes and through the general engine; every output identical."""
    for r in runs:
        assert lanes.lane_reason(r, opts) == "", r.label
    a = simulate(runs, opts, lanes=True, **kw)
    b = simulate(runs, opts, lanes=False, **kw)
    assert np.array_equal(a.status, b.status), (a.status, b.status)
    assert np.array_equal(a.failure, b.failure, equal_nan=True), (a.failure, b.failure)
    assert np.array_equal(a.accumulators, b.accumulators, equal_nan=True)
    assert np.array_equal(a.records, b.records, equal_nan=True)
    assert a.records.shape == b.records.shape
    return a


def test_the_paper_schemes_with_records(paper):
    opts = SimulationOptions(record_interval=0.5, t_end=30.0)
    runs = [paper.run_for(s) for s in paper.schemes]
    covered = [r for r in runs if not lanes.lane_reason(r, opts)]
    assert [r.label for r in covered] == ["SC-ESO", "ESO", "HGO", "none"]
    a = simulate(runs, opts)  # default: the lanes where they cover the runs
    b = simulate(runs, opts, lanes=False)
    assert np.array_equal(a.accumulators, b.accumulators, equal_nan=True)
    assert np.array_equal(a.records, b.records, equal_nan=True)
    assert np.isfinite(a.accumulators).all() and (a.accumulators[..., 0] > 0).all()
    assert np.isfinite(a.records).all()


def test_a_perturbed_batch_padded_blocks_and_threads(sc_eso):
    runs = [sc_eso, *_perturbed(4, seed=5)]  # 15 lanes: 4 blocks, the last padded
    opts = SimulationOptions(record_interval=1.0, t_end=20.0, threads=2)
    a = assert_same(runs, opts)
    one = simulate(runs, replace(opts, threads=1))
    assert np.array_equal(a.accumulators, one.accumulators, equal_nan=True)
    assert np.array_equal(a.records, one.records, equal_nan=True)
    single = simulate(runs[3], opts)  # a run alone gives its numbers in the batch
    assert np.array_equal(single.accumulators[0], a.accumulators[3])
    assert np.array_equal(single.records[0], a.records[3])
    assert not np.array_equal(a.accumulators[0], a.accumulators[1])


@pytest.mark.parametrize("kind", list(SaturationKind))
@pytest.mark.parametrize("cbar", list(CbarReading))
def test_every_saturation_kind_and_cbar_reading(sc_eso, kind, cbar):
    ctrl = replace(sc_eso.controller, saturation=kind)
    run = replace(sc_eso, controller=ctrl, cbar=cbar, label=f"{kind.name}/{cbar.name}")
    assert_same([run], SimulationOptions(record_interval=0.25, t_end=15.0))


def test_vessel_counts_paths_disturbances_and_deltas(sc_eso):
    one = replace(sc_eso, nominal=sc_eso.nominal[:1], plant=sc_eso.plant[:1],
                  eta0=sc_eso.eta0[:1], nu0=sc_eso.nu0[:1], offsets=sc_eso.offsets[:1],
                  tau_max=sc_eso.tau_max[0], tau_min=None,
                  disturbance=sc_eso.disturbance[0], label="one")  # fmt: skip
    five = replace(
        sc_eso, nominal=[sc_eso.nominal[0]] * 5, plant=[sc_eso.plant[0]] * 5,
        eta0=np.array([[-10.0 - 4 * k, 40.0 + 3 * k, 0.1 * k] for k in range(5)]),
        nu0=np.zeros((5, 3)), offsets=np.array([[-3.0 * k, 2.0 * k, 0.0] for k in range(5)]),
        tau_max=sc_eso.tau_max[0], tau_min=None, disturbance=sc_eso.disturbance[0], label="five",
    )  # fmt: skip
    slow = DisturbanceModel(
        PAPER_DISTURBANCE.g, PAPER_DISTURBANCE.d, PAPER_DISTURBANCE.sine_amplitude,
        np.array([[0.2, 0.7], [0.3, 0.0], [0.5, 0.5]]), PAPER_DISTURBANCE.sine_phase,
    )  # fmt: skip
    runs = [
        one,
        five,
        replace(sc_eso, path=straight_line(length=200.0, speed=0.8), label="line"),
        replace(sc_eso, path=circle(radius=25.0), label="circle"),
        replace(sc_eso, disturbance=NO_DISTURBANCE, label="calm"),
        replace(sc_eso, disturbance=slow, label="other frequencies"),
        replace(
            sc_eso, observer=ESO(sc_eso.observer.gains, 0.5, (0.05, 0.2, 0.1)), label="three deltas"
        ),  # fmt: skip
        replace(
            sc_eso,
            controller=Backstepping(kp=(4.0, 6.0, 8.0), k=(0.3, 0.5, 2.0)),
            label="other gains",
        ),  # fmt: skip
    ]
    opts = SimulationOptions(record_interval=0.5, t_end=15.0)
    a = assert_same(runs, opts)
    assert np.isinf(a.accumulators[0, 0, 25])  # one vessel: no least distance
    assert np.isfinite(a.accumulators[1, :5, 25]).all()


@pytest.mark.parametrize("observer", [ESO(), HGO(2.0), HGO(7.5), NoObserver()])
def test_every_observer_it_covers(sc_eso, observer):
    runs = [replace(r, observer=observer) for r in [sc_eso, *_perturbed(1, seed=8)]]
    runs[1] = replace(runs[1], nu0=np.array([[0.3, -0.1, 0.02]] * 3))  # HGO's init reads nu0
    a = assert_same(runs, SimulationOptions(record_interval=0.25, t_end=20.0))
    assert np.isfinite(a.accumulators).all()


@pytest.mark.parametrize("period", [0.01, 0.05, 0.2])
@pytest.mark.parametrize("observer", [ESO(), HGO(3.0), NoObserver()])
def test_sampled_data_control(sc_eso, period, observer):
    runs = [replace(r, observer=observer) for r in [sc_eso, *_perturbed(2, seed=6)]]
    opts = SimulationOptions(record_interval=0.1, t_end=20.0, control_period=period)
    a = assert_same(runs, opts)
    assert np.isfinite(a.accumulators).all()
    cont = simulate(runs, replace(opts, control_period=None))
    assert not np.array_equal(a.accumulators, cont.accumulators)  # the hold is in effect


@pytest.mark.parametrize(
    "criteria",
    [{"max_speed": 0.8}, {"max_yaw_rate": 0.03}, {"max_position_error": 8.0},
     {"max_observer_state": 55.0}],
)  # fmt: skip
def test_divergence_time_vessel_and_state(sc_eso, criteria):
    runs = [sc_eso, *_perturbed(2, seed=9)]
    opts = SimulationOptions(record_interval=0.5, t_end=25.0,
                             divergence=DivergenceCriteria(**criteria))  # fmt: skip
    a = assert_same(runs, opts)
    assert a.diverged.all()
    assert np.isnan(a.accumulators).all()


def test_a_non_finite_state_and_a_batch_where_some_diverge(sc_eso):
    wild = replace(sc_eso, nu0=np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1e200, 0.0, 0.0]]),
                   label="wild")  # fmt: skip
    fast = replace(sc_eso, eta0=sc_eso.eta0 + [[0.0, 0.0, 0.0], [40.0, 0.0, 0.0], [0.0] * 3],
                   label="far")  # fmt: skip
    runs = [sc_eso, wild, *_perturbed(2, seed=2), fast]
    opts = SimulationOptions(record_interval=0.2, t_end=10.0,
                             divergence=DivergenceCriteria(max_position_error=45.0))  # fmt: skip
    a = assert_same(runs, opts)
    assert a.diverged[1] and a.status[1] != a.status[4] or a.diverged[4]
    assert not a.diverged[0]


def test_progress_is_reported_per_chunk_and_adds_up(sc_eso):
    runs = [sc_eso, *_perturbed(3, seed=4)]
    opts = SimulationOptions(record_interval=0, t_end=1500.0)  # about 0.1 s a chunk
    seen = []
    simulate(runs, opts, progress=lambda done, total: seen.append((done, total)), lanes=True)
    assert len(seen) >= 2
    assert seen[-1][0] == seen[-1][1] == len(runs) * (opts.n_steps + 1)
    assert all(b[0] > a[0] for a, b in zip(seen, seen[1:], strict=False))


@shoal.kernel
def _zero_estimate(p, m, z, meas, theta_hat):
    for j in range(3):
        theta_hat[j] = 0.0


@dataclass(frozen=True)
class _OwnObserver(NoObserver):
    """NoObserver's arithmetic with a kernel of its own: not one the lane kernel knows."""

    def kernels(self):
        k = NoObserver().kernels()
        return ObserverKernels(k.init, _zero_estimate, k.derivative)


def test_runs_it_does_not_cover_are_named(sc_eso):
    opts = SimulationOptions(t_end=1.0, record_interval=0)
    beta = replace(sc_eso, observer=ESO(sc_eso.observer.gains, 0.7, (0.1, 0.1, 0.1)),
                   label="beta 0.7")  # fmt: skip
    with pytest.raises(ValueError, match=r"run 1 \(beta 0.7\).*not cover.*beta = 0.7"):
        simulate([sc_eso, beta], opts, lanes=True)
    hgo = replace(sc_eso, observer=HGO(3.0), label="with HGO")
    other = replace(sc_eso, observer=_OwnObserver(), label="own observer")
    assert "_OwnObserver, not the built-in" in lanes.lane_reason(other, opts)
    # where it does not cover a run, the default takes the general engine: same numbers
    mixed = [sc_eso, hgo, beta]
    a = simulate(mixed, opts)
    b = simulate(mixed, opts, lanes=False)
    assert np.array_equal(a.accumulators, b.accumulators, equal_nan=True)


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    kp=st.floats(0.5, 30.0),
    k=st.floats(0.1, 3.0),
    omega0=st.floats(0.5, 6.0),
    dx=st.floats(-30.0, 30.0),
    psi0=st.floats(-math.pi, math.pi),
    kind=st.sampled_from(list(SaturationKind)),
)
def test_any_gains_and_start_give_the_engines_numbers(sc_eso, kp, k, omega0, dx, psi0, kind):
    from shoal.control.observers import bandwidth_gains

    run = replace(
        sc_eso,
        controller=Backstepping(kp=(kp,) * 3, kq=(kp,) * 3, k=(k, k, k), saturation=kind),
        observer=ESO(bandwidth_gains(omega0, 0.5, 0.1), 0.5, (0.1, 0.1, 0.1)),
        eta0=sc_eso.eta0 + [[dx, 0.0, psi0], [0.0, dx, 0.0], [0.0, 0.0, -psi0]],
    )
    assert_same([run], SimulationOptions(record_interval=0.5, t_end=5.0))
