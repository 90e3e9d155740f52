"""The SIMD-across-runs experiment (benchmarks/simd_experiment.py) agrees with the engine.

So that the benchmark cannot drift silently: its per-run metrics on the paper run and
on perturbed runs (short horizon, lanes not a multiple of the block width, so the
padding is exercised) must match ``simulate``'s to 1e-9 relative; a diverging run is
flagged at the engine's step; its branch-free SC function and its sin/cos match
shoal's and libm's; runs outside its scope are refused with the run named.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import shoal
from shoal.control.observers import ESO, HGO
from shoal.control.saturation import saturate_fast, saturate_value
from shoal.engine.options import DivergenceCriteria, SimulationOptions
from shoal.engine.simulation import simulate
from shoal.guidance.path import straight_line

REPO = Path(__file__).resolve().parents[1]
W = 4  # lanes per block in these tests


def _load(name: str):
    key = f"shoal_bench_{name}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, REPO / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def simd():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        return _load("simd_experiment")
    finally:
        sys.path.remove(str(REPO / "benchmarks"))


@pytest.fixture(scope="module")
def runs():
    sc = shoal.paper_scenario()
    paper = sc.run_for(sc.schemes[0])
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        bench = _load("bench_engine")
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    return [paper, *bench.perturbed_runs(2, seed=3)]  # 9 lanes: 3 blocks of 4, one padded


def test_metrics_match_the_engine(simd, runs):
    opts = SimulationOptions(record_interval=0, t_end=25.0, threads=2)
    ref = simulate(runs, opts)
    acc, fail, _ = simd.simd_simulate(runs, opts, W, threads=2)
    assert not ref.diverged.any() and (fail < 0).all()
    eng = simd.engine_metrics(ref)
    assert np.isfinite(eng).all() and (eng[..., :4] > 0).all()  # something was integrated
    diff = simd.compare(acc, eng)
    assert max(diff.values()) <= 1e-9, diff
    # the perturbed runs differ from the paper run (the lanes carry their own plant)
    assert not np.allclose(acc[0], acc[1], rtol=1e-6)


@pytest.mark.parametrize(
    "criteria",
    [{"max_speed": 0.8}, {"max_yaw_rate": 0.03}, {"max_position_error": 8.0},
     {"max_observer_state": 55.0}],
)  # fmt: skip
def test_divergence_is_flagged_at_the_engines_step(simd, runs, criteria):
    opts = SimulationOptions(
        record_interval=0, t_end=25.0, divergence=DivergenceCriteria(**criteria)
    )
    ref = simulate(runs, opts)
    assert ref.diverged.all()
    acc, fail, _ = simd.simd_simulate(runs, opts, W, threads=2)
    want = np.round(ref.failure[:, 0] / opts.dt).astype(int)
    assert np.array_equal(fail, want), (fail, want)
    assert np.isnan(acc).all()


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_sincos_is_within_an_ulp_of_libm(simd, x):
    s, c = simd.sincos(x)
    assert abs(s - math.sin(x)) <= 2.3e-16 and abs(c - math.cos(x)) <= 2.3e-16


def test_sincos_on_a_grid_of_headings(simd):
    xs = np.linspace(-20.0, 20.0, 20001)
    got = np.array([simd.sincos(x) for x in xs])
    assert np.max(np.abs(got[:, 0] - np.sin(xs))) <= 2.3e-16
    assert np.max(np.abs(got[:, 1] - np.cos(xs))) <= 2.3e-16


@given(
    st.floats(allow_nan=False),
    st.floats(1e-3, 10.0),
    st.floats(1e-4, 1.0),
)
def test_branch_free_sc_is_bitwise_the_engines(simd, e, w, gap):
    sat_fast, sat_value = simd.sc_functions()
    p = w + gap
    ipw = 1.0 / (p - w)
    got = np.array([*sat_fast(e, w, p, ipw), sat_value(e, w, p, ipw)])
    want = np.array([*saturate_fast(1, e, w, p, ipw), saturate_value(1, e, w, p, ipw)])
    assert np.array_equal(got, want, equal_nan=True), (got, want)


def test_runs_outside_the_scope_are_refused_by_name(simd, runs):
    opts = SimulationOptions(record_interval=0, t_end=1.0)
    hgo = replace(runs[1], observer=HGO(3.0), label="with HGO")
    with pytest.raises(ValueError, match=r"run 1 \(with HGO\).*ESO"):
        simd.pack_lanes([runs[0], hgo], opts)
    other = replace(runs[1], path=straight_line(), label="line")
    with pytest.raises(ValueError, match=r"run 1 \(line\).*path"):
        simd.pack_lanes([runs[0], other], opts)
    odd = replace(runs[1], observer=ESO(runs[1].observer.gains, 0.5, (0.1, 0.2, 0.1)))
    with pytest.raises(ValueError, match=r"run 0 .*one delta"):
        simd.pack_lanes([odd], opts)
    d = runs[0].disturbance[1]
    g = d.g.copy()
    g[2, 8] = 0.3  # a v*r term in yaw: not a monomial of Eq. 36-37
    dist = list(runs[0].disturbance)
    dist[1] = replace(d, g=g)
    with pytest.raises(ValueError, match=r"run 0 \(SC-ESO\) vessel 2: .*'v\*r' in channel 2"):
        simd.pack_lanes([replace(runs[0], disturbance=dist)], opts)
    with pytest.raises(ValueError, match="at least 1"):
        simd.build_kernel(0)
