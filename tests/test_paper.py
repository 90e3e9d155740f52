"""The paper's claims on the default paper run, and the results files.

See docs/reading-of-the-paper.md#claims.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import shoal
from shoal import BaselineReading, metrics_table, table3, write_results
from shoal.control.saturation import actuator_clip
from shoal.engine.options import CHANNELS
from shoal.report.metrics import PAPER_TABLE3
from shoal.safety import MARKER, write_marker

SCHEMES = ["SC-ESO", "ESO", "HGO", "none"]


def _index(result, label):
    return [r.label for r in result.runs].index(label)


def test_paper_run_has_the_four_schemes(paper_result):
    assert [r.label for r in paper_result.runs] == SCHEMES
    assert not paper_result.diverged.any()
    assert paper_result.time[-1] == pytest.approx(100 * np.pi, abs=0.05)


def test_applied_forces_within_limits(paper_result):
    res = paper_result
    tau = res.channel("tau")
    tau_c = res.channel("tau_c")
    table = metrics_table(res)
    for i, run in enumerate(res.runs):
        lo, hi = run.tau_min, run.tau_max  # (vessel, 3)
        assert np.all(tau[i] <= hi) and np.all(tau[i] >= lo)
        # the applied force is the commanded one clipped (Eq. 38)
        np.testing.assert_array_equal(tau[i], actuator_clip(tau_c[i], lo, hi))
        rows = table[table["run"] == i]
        for j, ch in enumerate("uvr"):
            assert np.all(rows[f"peak_tau_{ch}"].to_numpy() <= hi[:, j])
    # the limits are really hit by the literal baselines (the test is not vacuous)
    assert table[table["scheme"] == "none"]["saturated_fraction_u"].min() > 0.5


def test_sc_eso_forms_up(paper_result):
    table = metrics_table(paper_result)
    ttf = table[table["scheme"] == "SC-ESO"]["time_to_formation"].to_numpy()
    print("SC-ESO time to formation (s):", ttf)
    assert np.all(np.isfinite(ttf))
    assert np.all(ttf < 120.0)  # the paper: about 75 s


def test_sc_eso_best_in_most_rows(paper_result):
    t3 = table3(paper_result)
    assert len(t3) == len(PAPER_TABLE3) == 18
    n_best = int(t3["SC-ESO best"].sum())
    print(f"SC-ESO best in {n_best} of 18 Table 3 rows")
    # the paper's own table has SC-ESO best in 16 of 18 rows (|v_e3|: ESO lower)
    assert n_best >= 16


def test_paper_table_orders():
    # the paper's ordering columns come from the paper's numbers
    rows = [k for k, v in PAPER_TABLE3.items() if min(v) != v[0]]
    assert rows == [("|v_e3|", "IAE"), ("|v_e3|", "RMSE")]


@pytest.mark.parametrize(("vessel", "paper"), [(1, 43.52), (2, 68.71), (3, 70.31)])
def test_sc_eso_y_iae_close_to_paper(paper_result, vessel, paper):
    table = metrics_table(paper_result)
    row = table[(table["scheme"] == "SC-ESO") & (table["vessel"] == vessel)].iloc[0]
    print(f"SC-ESO IAE(y_e{vessel}) = {row['iae_y']:.2f} (paper {paper})")
    assert row["iae_y"] == pytest.approx(paper, rel=0.15)


def test_table3_reports_ours_beside_paper(paper_result):
    t3 = table3(paper_result)
    row = t3[(t3["error"] == "y_e1") & (t3["method"] == "IAE")].iloc[0]
    table = metrics_table(paper_result)
    ours = table[(table["scheme"] == "SC-ESO") & (table["vessel"] == 1)]["iae_y"].iloc[0]
    assert row["SC-ESO"] == ours
    assert row["paper SC-ESO"] == 43.5229
    assert row["SC-ESO vs paper"] == pytest.approx(ours / 43.5229 - 1)
    rmse = t3[(t3["error"] == "x_e2") & (t3["method"] == "RMSE (integral)")].iloc[0]
    x2 = table[(table["scheme"] == "ESO") & (table["vessel"] == 2)]["ise_x"].iloc[0]
    assert rmse["ESO"] == pytest.approx(np.sqrt(x2))


def test_printed_gains_reported_divergent(printed_result):
    res = printed_result
    for label in ("SC-ESO", "ESO"):
        i = _index(res, label)
        assert res.diverged[i]
        assert "diverged at t =" in res.failure_message(i)
    t3 = table3(res)
    # a diverged scheme has no numbers in the table
    assert t3["SC-ESO"].isna().all()


@pytest.mark.parametrize("baseline", list(BaselineReading))
def test_every_baseline_reading_gives_finite_table3(paper_result, baseline):
    if baseline is BaselineReading.LITERAL:
        res = paper_result  # the default
    else:
        res = shoal.run_scenario(shoal.paper_scenario(baseline=baseline))
    assert not res.diverged.any()
    t3 = table3(res)
    values = t3[SCHEMES].to_numpy(dtype=float)
    assert values.shape == (18, 4)
    assert np.all(np.isfinite(values))
    # SC-ESO is the same closed loop whatever the baselines
    sc = metrics_table(res)
    sc_ref = metrics_table(paper_result)
    np.testing.assert_array_equal(
        sc[sc["scheme"] == "SC-ESO"]["iae_y"], sc_ref[sc_ref["scheme"] == "SC-ESO"]["iae_y"]
    )
    if baseline is BaselineReading.OBSERVER_ONLY:
        np.testing.assert_array_equal(t3["ESO"], t3["SC-ESO"])


# ---------------------------------------------------------------------------
# Results files
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def written(paper_result, paper_scenario, tmp_path_factory):
    folder = tmp_path_factory.mktemp("results") / "paper"
    out = write_results(paper_result, folder, scenario=paper_scenario)
    return paper_result, out


def test_write_results_files(written):
    res, folder = written
    names = {p.name for p in folder.iterdir()}
    assert names >= {
        "timeseries.nc",
        "metrics.csv",
        "metrics.json",
        "table3.md",
        "table3.csv",
        "provenance.json",
    }
    mt = pd.read_csv(folder / "metrics.csv")
    assert len(mt) == 12
    np.testing.assert_allclose(mt["iae_y"], metrics_table(res)["iae_y"], rtol=1e-14)
    assert len(json.loads((folder / "metrics.json").read_text())) == 12
    assert "y_e1" in (folder / "table3.md").read_text()
    prov = json.loads((folder / "provenance.json").read_text())
    assert prov["scenario"]["choices"]["baseline_reading"] == "literal"
    assert len(prov["scenario_sha256"]) == 64
    assert prov["diverged"] == {}


def test_timeseries_opens_with_plain_xarray(written):
    res, folder = written
    with xr.open_dataset(folder / "timeseries.nc") as ds:
        assert list(ds["scheme"].values) == SCHEMES
        assert ds["time"].attrs["units"] == "s"
        for name, (_, _, units) in CHANNELS.items():
            assert ds[name].attrs["units"] == units
            assert ds[name].dims[:3] == ("scheme", "time", "vessel")
        np.testing.assert_array_equal(ds["eta"].values, res.channel("eta"))
        np.testing.assert_array_equal(ds["tau"].values, res.channel("tau"))
        np.testing.assert_array_equal(ds["time"].values, res.time)
        assert ds["tau_max"].attrs["units"] == "N, N, N m"


def test_failing_write_leaves_no_folder(paper_result, tmp_path, monkeypatch):
    import shoal.report.results as output

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(output, "provenance", boom)  # the last file to be written
    target = tmp_path / "out"
    with pytest.raises(RuntimeError, match="disk full"):
        write_results(paper_result, target)
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []  # no partial temporary folder either

    # an existing results folder (shoal's marker) survives a failed rewrite untouched
    target.mkdir()
    write_marker(target, "results", "test")
    (target / "old.txt").write_text("keep")
    with pytest.raises(RuntimeError, match="disk full"):
        write_results(paper_result, target)
    assert sorted(p.name for p in target.iterdir()) == [MARKER, "old.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
