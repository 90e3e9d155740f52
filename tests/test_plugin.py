"""A user-written observer (examples/linear_eso.py) through shoal's engine, metrics and output.

The example defines a linear ESO outside shoal; these tests load it from the
examples folder and check that it runs in a mixed batch with shoal's own ESO,
that its estimate converges, and that in the linear zone of fal shoal's
nonlinear ESO is exactly the same observer (an independent check of both the
ESO's linear zone and the plugin path).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import shoal

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "linear_eso.py"
W0 = 3.0  # rad/s


@pytest.fixture(scope="module")
def example():
    """The example module, imported from its file (it is not part of the package)."""
    spec = importlib.util.spec_from_file_location("linear_eso_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolves annotations through sys.modules
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


@pytest.fixture(scope="module")
def paper():
    return shoal.paper_scenario()


@pytest.fixture(scope="module")
def sc_controller(paper):
    return next(s for s in paper.schemes if s.name == "SC-ESO").controller


@pytest.fixture(scope="module")
def mixed(example, paper, sc_controller):
    """Paper scenario (100 pi s): shoal's ESO and two LESOs in one simulate call."""
    schemes = [
        next(s for s in paper.schemes if s.name == "SC-ESO"),
        shoal.Scheme("SC-LESO", example.LinearESO(w0=W0), sc_controller),
        shoal.Scheme("SC-LESO-4", example.LinearESO(w0=4.0), sc_controller),
    ]
    scenario = dataclasses.replace(paper, schemes=schemes)
    return shoal.simulate(scenario.runs(), scenario.options)


def test_leso_interface(example):
    obs = example.LinearESO(w0=W0)
    assert isinstance(obs, shoal.Observer)
    assert obs.n_states == 9
    np.testing.assert_array_equal(obs.parameters(), [3 * W0, 3 * W0**2, W0**3])
    assert isinstance(obs.kernels(), shoal.ObserverKernels)
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs.w0 = 1.0
    with pytest.raises(ValueError, match="w0"):
        example.LinearESO(w0=0.0)


def test_mixed_batch_runs_without_divergence(mixed, example, paper):
    """(a) A user observer and shoal's ESO in one batch: both complete."""
    assert [r.label for r in mixed.runs] == ["SC-ESO", "SC-LESO", "SC-LESO-4"]
    assert not mixed.diverged.any(), [mixed.failure_message(i) for i in range(3)]
    assert np.all(np.isfinite(mixed.records))
    table = shoal.metrics_table(mixed)
    assert set(table["scheme"]) == {"SC-ESO", "SC-LESO", "SC-LESO-4"}
    assert not table["diverged"].any()
    # every vessel reaches formation (the paper's ESO: 69-89 s)
    assert table["time_to_formation"].between(0.0, 150.0).all()
    # the two LESOs share one compiled kernel but keep their own parameters
    assert np.max(np.abs(mixed.records[1] - mixed.records[2])) > 1e-3
    # batched runs give exactly the numbers of the same run made alone
    alone = shoal.simulate(mixed.runs[1], mixed.options)
    np.testing.assert_array_equal(alone.records[0], mixed.records[1])
    np.testing.assert_array_equal(alone.accumulators[0], mixed.accumulators[1])


def test_leso_estimate_converges(mixed):
    """(b) After t = 100 s, mean |theta_hat - theta| per vessel is small.

    Measured (paper scenario, w0 = 3 rad/s): 0.085, 0.075, 0.097 N for the
    three vessels, against a mean |theta| of 1.16, 1.01, 1.30 N (about 7.5%
    of it; the residual is the lag behind theta_dot, peaks of ~2 N at the
    leader's line/arc switches). Bound: 0.2 N, twice the worst vessel, and
    15% of the disturbance itself.
    """
    i = 1  # SC-LESO
    after = mixed.time > 100.0
    theta = mixed.channel("theta")[i, after]
    theta_hat = mixed.channel("theta_hat")[i, after]
    err = np.linalg.norm(theta_hat - theta, axis=-1).mean(axis=0)  # (n_vessels,)
    size = np.linalg.norm(theta, axis=-1).mean(axis=0)
    assert err.shape == (3,)
    assert np.all(err < 0.2), err
    assert np.all(err < 0.15 * size), (err, size)
    # the engine's own accumulator (every RK4 step, trapezoidal) agrees with the records
    table = shoal.metrics_table(mixed)
    acc = table[table["scheme"] == "SC-LESO"]["est_mean_after"].to_numpy()
    np.testing.assert_allclose(acc, err, rtol=0.05)


def test_eso_linear_zone_equals_leso(example, paper, sc_controller):
    """(c) With delta huge, fal(e) = e / delta^(1 - beta) throughout: shoal's ESO
    with lambda = delta^(1 - beta) (3 w0, 3 w0^2, w0^3) is the LESO exactly.

    Measured: the records agree to 3e-12 over 30 s (values up to 60). A small
    delta with the same linear-zone gains leaves the linear zone and must differ,
    so the equality is not the engine running one kernel twice.
    """
    beta, delta = 0.5, 1.0e3
    k = delta ** (1.0 - beta)
    eso = shoal.ESO(gains=(k * 3 * W0, k * 3 * W0**2, k * W0**3), beta=beta, delta=(delta,) * 3)
    np.testing.assert_allclose(np.sort_complex(eso.linear_zone_poles()).real, -W0, atol=1e-3)
    small = shoal.ESO.bandwidth(W0, beta, 1.0e-3)  # same linear-zone gains, tiny linear zone
    schemes = [
        shoal.Scheme("ESO-linear", eso, sc_controller),
        shoal.Scheme("LESO", example.LinearESO(w0=W0), sc_controller),
        shoal.Scheme("ESO-small-delta", small, sc_controller),
    ]
    scenario = dataclasses.replace(paper, schemes=schemes).with_options(t_end=30.0)
    result = shoal.run_scenario(scenario)
    assert not result.diverged[:2].any()
    np.testing.assert_allclose(result.records[0], result.records[1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(result.accumulators[0], result.accumulators[1], rtol=1e-9, atol=1e-9)
    assert np.nanmax(np.abs(result.records[2] - result.records[1])) > 1e-3


def test_main_writes_results(example, tmp_path, capsys):
    """The example's main(): paper scenario with SC-ESO and SC-LESO, shoal's output files."""
    folder = tmp_path / "linear-eso"
    assert example.main([str(folder)]) == 0
    printed = capsys.readouterr().out
    assert "SC-LESO" in printed and "iae_x" in printed
    for name in ("timeseries.nc", "metrics.csv", "metrics.json", "provenance.json"):
        assert (folder / name).is_file(), name
    metrics = pd.read_csv(folder / "metrics.csv")
    assert sorted(set(metrics["scheme"])) == ["SC-ESO", "SC-LESO"]
    assert len(metrics) == 6 and not metrics["diverged"].any()
    provenance = json.loads((folder / "provenance.json").read_text())
    leso = next(s for s in provenance["scenario"]["schemes"] if s["name"] == "SC-LESO")
    assert leso["observer"] == "LESO" and leso["w0_rad_s"] == W0
