"""Sweep summaries that do not mislead (issue 8, section 6).

Statistics per grid point (checked against pandas on the same rows), diverged
runs and lost vessels masked and counted, heatmaps only where two grid
parameters vary (facets, refusals), line plots with quantile bands, and
formatted values in ``shoal summarize``. Frames are made by hand; one tiny
sweep (2 s, 2 runs) serves the command line.
"""

from __future__ import annotations

import matplotlib.patches
import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.collections import PolyCollection, QuadMesh
from typer.testing import CliRunner

import shoal.cli.sweep
from shoal.cli.main import app
from shoal.report.sweep_figures import heatmap_figure, line_figure, plan_figures, write_figures
from shoal.study.summary import (
    SummaryChoiceError,
    choose_heatmap,
    format_value,
    grid_columns,
    parse_at,
    summarize,
)

QS = {"p5": 0.05, "p25": 0.25, "median": 0.5, "p75": 0.75, "p95": 0.95}


def _frame(seed: int, lost_kind: str | None, samples: int = 4, vessels: int = 3) -> pd.DataFrame:
    """Rows of a grid x Monte-Carlo sweep: kp (3) x w (2) x samples, two schemes."""
    rng = np.random.default_rng(seed)
    rows = []
    run = 0
    for scheme in ("SC-ESO", "HGO"):
        point = 0
        for kp in (5.0, 10.0, 15.0):
            for w in (2.5, 3.1498026247371826):
                for sample in range(samples):
                    diverged = bool(rng.random() < 0.2)
                    r = rng.uniform(0.9, 1.1)  # a random parameter: varies within a point
                    for vessel in range(1, vessels + 1):
                        m = np.nan if diverged else rng.lognormal(np.log(kp), 0.5)
                        if not diverged and rng.random() < 0.1:
                            m = rng.choice([np.nan, np.inf])  # e.g. never in formation
                        rows.append(dict(run=run, point=point, sample=sample, scheme=scheme,
                                         vessel=vessel, diverged=diverged, kp=kp, w=w, r=r,
                                         m=m, q=rng.normal()))  # fmt: skip
                    run += 1
                point += 1
    df = pd.DataFrame(rows)
    if lost_kind is not None:
        lost = rng.random(len(df)) < 0.15
        df["lost"] = lost if lost_kind == "bool" else lost.astype(float)
    return df


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 2**32 - 1), st.sampled_from([None, "bool", "float"]), st.booleans())
def test_grid_summary_per_point_equals_pandas(seed, lost_kind, pool):
    df = _frame(seed, lost_kind)
    got = summarize(df, ["m", "q"], grid=["kp", "w"], pool=pool)
    keys = ["scheme"] if pool else ["scheme", "kp", "w"]
    lost = df["lost"].astype(bool) if lost_kind else pd.Series(False, index=df.index)
    ok = df[~df["diverged"] & ~lost]
    for m in ("m", "q"):
        x = ok[np.isfinite(ok[m])]
        g = x.groupby(keys)[m]
        want = pd.DataFrame({"n": g.size(), "mean": g.mean(), "std": g.std()})
        for name, q in QS.items():
            want[name] = g.quantile(q)
        runs = df.groupby(keys)["run"].nunique()
        want["runs"] = runs
        want["n_diverged"] = df[df["diverged"]].groupby(keys)["run"].nunique()
        want["n_diverged"] = want["n_diverged"].fillna(0)
        mine = got[got["metric"] == m].set_index(keys)
        assert len(mine) == (2 if pool else 12)  # per scheme and grid point, not pooled
        want = want.reindex(mine.index)
        for col in want.columns:
            np.testing.assert_allclose(mine[col].to_numpy(float), want[col].to_numpy(float),
                                       rtol=1e-12, err_msg=col)  # fmt: skip
        np.testing.assert_allclose(mine["divergence_rate"], want["n_diverged"] / want["runs"])
        if lost_kind:
            kept = df[~df["diverged"]]
            n_lost = kept.groupby(keys)["lost"].apply(lambda s: int(s.astype(bool).sum()))
            rows = kept.groupby(keys).size()
            np.testing.assert_array_equal(mine["n_lost"].to_numpy(int), n_lost.reindex(mine.index))
            np.testing.assert_allclose(mine["lost_rate"], (n_lost / rows).reindex(mine.index))
        else:
            assert mine["n_lost"].isna().all() and mine["lost_rate"].isna().all()
    # without a manifest the grid is what is constant within each point: kp and w, not r
    assert grid_columns(df, ["m", "q"]) == ["kp", "w"]
    assert summarize(df, ["m"], pool=pool).equals(got[got["metric"] == "m"].reset_index(drop=True))


def test_masking_and_counts_on_a_hand_made_frame():
    df = pd.DataFrame(
        {
            "run": [0, 0, 1, 1, 2, 2, 3, 3],
            "point": [0, 0, 0, 0, 1, 1, 1, 1],
            "scheme": ["A"] * 8,
            "vessel": [1, 2] * 4,
            "kp": [1.0] * 4 + [2.0] * 4,
            "diverged": [False, False, True, True, False, False, False, False],
            # a diverged run's values and a lost vessel's value must not count
            "m": [1.0, 3.0, 1e9, 1e9, 10.0, 1e6, 30.0, 50.0],
            "lost": [False, False, True, False, False, True, False, False],
        }
    )
    s = summarize(df, ["m"], grid=["kp"]).set_index("kp")
    assert s.loc[1.0, "n"] == 2 and s.loc[1.0, "mean"] == 2.0
    assert s.loc[1.0, "runs"] == 2 and s.loc[1.0, "n_diverged"] == 1
    assert s.loc[1.0, "divergence_rate"] == 0.5
    assert s.loc[1.0, "n_lost"] == 0  # the lost flag of a diverged run is not counted again
    assert s.loc[2.0, "n"] == 3 and s.loc[2.0, "mean"] == 30.0 and s.loc[2.0, "median"] == 30.0
    assert s.loc[2.0, "n_diverged"] == 0 and s.loc[2.0, "n_lost"] == 1
    assert s.loc[2.0, "lost_rate"] == 0.25
    pooled = summarize(df, ["m"], grid=["kp"], pool=True).iloc[0]
    assert pooled["n"] == 5 and pooled["n_diverged"] == 1 and pooled["n_lost"] == 1
    assert pooled["lost_rate"] == pytest.approx(1 / 6)


def test_format_value():
    assert format_value(3.1498026247371826) == "3.15"
    assert format_value(1234567.0) == "1.235e+06"
    assert format_value(np.int64(12)) == "12" and format_value(np.nan) == "-"
    assert format_value("[/x]") == "[/x]" and format_value(np.True_) == "True"


# ---------------------------------------------------------------------------
# Which heatmap
# ---------------------------------------------------------------------------


def _three(n_c: int) -> pd.DataFrame:
    rows = [
        dict(run=i, scheme="A", vessel=1, diverged=False, a=a, b=b, c=c, m=a + b + c)
        for i, (a, b, c) in enumerate(
            (a, b, c) for a in range(5) for b in range(6) for c in range(n_c)
        )
    ]
    return pd.DataFrame(rows)


def test_heatmap_refused_with_three_varying_parameters():
    df = _three(7)
    with pytest.raises(SummaryChoiceError) as err:
        choose_heatmap(df, ["a", "b", "c"])
    text = str(err.value)
    assert "3 grid parameters vary (a, b, c)" in text
    assert "--heatmap a,b --at c=VALUE" in text
    with pytest.raises(SummaryChoiceError, match="c also varies; fix it with --at c=VALUE"):
        choose_heatmap(df, ["a", "b", "c"], "a,b")
    assert choose_heatmap(df, ["a", "b", "c"], "b,c", {"a": 2}).facet is None
    with pytest.raises(SummaryChoiceError, match="x is not a grid parameter that varies"):
        choose_heatmap(df, ["a", "b", "c"], "a,x")
    with pytest.raises(SummaryChoiceError, match="expects two parameters"):
        choose_heatmap(df, ["a", "b", "c"], "a")
    # the plan of a folder's figures says so and draws none
    plan = plan_figures(df, {"grid": ["a", "b", "c"]})
    assert plan.heatmap is None and plan.line is None and "--heatmap a,b" in plan.note
    with pytest.raises(SummaryChoiceError):
        plan_figures(df, {"grid": ["a", "b", "c"]}, "a,b")
    # --at values: parsed as TOML, matched to the values the results hold
    assert parse_at(["c=3"], ["a", "b", "c"], df) == {"c": 3}
    with pytest.raises(SummaryChoiceError, match="c=9: no result has this value; c takes 0, 1"):
        parse_at(["c=9"], ["a", "b", "c"], df)
    with pytest.raises(SummaryChoiceError, match="--at m: not a grid parameter"):
        parse_at(["m=1"], ["a", "b", "c"], df)
    plan = plan_figures(df, {"grid": ["a", "b", "c"]}, at={"c": 3, "a": 1})
    assert plan.line == "b"  # one parameter left: a line plot


def test_faceted_heatmap_shares_its_colour_scale_and_boxes_only_clean_cells():
    df = _three(3)
    choice = choose_heatmap(df, ["a", "b", "c"])
    assert (choice.x, choice.y, choice.facet) == ("a", "b", "c")
    # the lowest cell of every facet (a=0, b=0) has a diverged run: it is not the best
    bad = (df["a"] == 0) & (df["b"] == 0)
    df = pd.concat([df, df[bad].assign(run=df["run"].max() + 1 + np.arange(bad.sum()),
                                       diverged=True, m=np.nan)])  # fmt: skip
    fig = heatmap_figure(df, "a", "b", "m", ["A"], facet="c")
    axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert [ax.get_title() for ax in axes] == ["A, c = 0", "A, c = 1", "A, c = 2"]
    meshes = [ax.collections[0] for ax in axes]
    assert all(isinstance(q, QuadMesh) for q in meshes)
    assert len({(q.norm.vmin, q.norm.vmax) for q in meshes}) == 1  # one colour scale
    for ax in axes:
        boxes = [p for p in ax.patches if isinstance(p, matplotlib.patches.Rectangle)]
        assert len(boxes) == 1
        assert boxes[0].get_xy() in ((1, 0), (0, 1))  # a clean neighbour, not (0, 0)
        crosses = [ln for ln in ax.lines if ln.get_marker() == "x"]
        assert [(ln.get_xdata()[0], ln.get_ydata()[0]) for ln in crosses] == [(0.5, 0.5)]


# ---------------------------------------------------------------------------
# One parameter: the line plot
# ---------------------------------------------------------------------------


def test_one_parameter_sweep_gives_a_line_plot_with_bands(tmp_path):
    df = _frame(3, "bool")
    df = df[df["w"] == 2.5]
    plan = plan_figures(df, {"grid": ["kp", "w"], "schemes": ["SC-ESO", "HGO"]})
    assert plan.line == "kp" and plan.heatmap is None
    fig = line_figure(df, "kp", "m", ["SC-ESO", "HGO"])
    ax = fig.axes[0]
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 4  # p5-p95 and p25-p75 per scheme
    lines = [ln for ln in ax.lines if ln.get_label() in ("SC-ESO", "HGO")]
    assert len({ln.get_linestyle() for ln in lines}) == 2  # distinct line styles
    stats = summarize(df, ["m"], grid=["kp"])
    sc = stats[stats["scheme"] == "SC-ESO"]
    np.testing.assert_allclose(lines[0].get_ydata(), sc["median"])
    # the outer band of SC-ESO spans its p5 to p95
    verts = bands[0].get_paths()[0].vertices
    assert verts[:, 1].min() == pytest.approx(sc["p5"].min())
    assert verts[:, 1].max() == pytest.approx(sc["p95"].max())
    paths = write_figures(df, {"grid": ["kp", "w"], "schemes": ["SC-ESO"]}, tmp_path, ["m"])
    assert [p.name for p in paths] == ["distributions.png", "line-m.png"]
    assert paths[1].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------

SWEEP = """
name = "one"
scenario = "paper"
schemes = ["SC-ESO"]
metrics = ["iae_y", "iae_x"]

[set]
simulation.t_end = 2

[[parameters]]
path = "eso.bandwidth"
values = [2.5, 3.1498026247371826]
"""


@pytest.fixture
def at_home(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(shoal.cli.sweep.console, "width", 100_000)
    return tmp_path


def test_summarize_command_formats_values_and_draws_lines(at_home):
    runner = CliRunner()
    (at_home / "one.toml").write_text(SWEEP, encoding="utf-8")
    res = runner.invoke(app, ["sweep", "one.toml", "--output", "out", "--no-progress"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["summarize", "out", "--by", "vessel"])
    assert res.exit_code == 0, res.output
    assert "3.1498026247371826" not in res.output
    rows = [[c.strip() for c in line.split("│")[1:5]] for line in res.output.splitlines()
            if line.startswith("│")]  # fmt: skip
    assert ["SC-ESO", "3.15", "1", "iae_y"] in rows and ["SC-ESO", "2.5", "3", "iae_x"] in rows
    assert len(rows) == 2 * 3 * 2  # per grid point, vessel (3 followers) and metric
    assert "lost: n/a" in res.output and "diverged runs: SC-ESO 0/2" in res.output
    for name in ("line-iae_y.png", "line-iae_x.png"):
        assert (at_home / "out" / "_summary" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv = pd.read_csv(at_home / "out" / "_summary" / "summary.csv")
    assert {"n_diverged", "divergence_rate", "n_lost", "lost_rate", "p25", "p75"} <= set(csv)
    assert sorted(set(csv["eso.bandwidth"])) == [2.5, 3.1498026247371826]  # full precision
    res = runner.invoke(app, ["summarize", "out", "--pool", "--no-figures"])
    assert res.exit_code == 0, res.output
    rows = [line for line in res.output.splitlines() if line.startswith("│")]
    assert len(rows) == 2 and "2.5" not in "".join(rows)
    res = runner.invoke(app, ["summarize", "out", "--pool", "--by", "eso.bandwidth"])
    assert res.exit_code == 0, res.output
    rows = [[c.strip() for c in line.split("│")[1:4]] for line in res.output.splitlines()
            if line.startswith("│")]  # fmt: skip
    assert rows[2:] == [["SC-ESO", "3.15", "iae_y"], ["SC-ESO", "3.15", "iae_x"]]
    res = runner.invoke(app, ["summarize", "out", "--heatmap", "eso.bandwidth,vessel"])
    assert res.exit_code == 2 and "vessel is not a grid parameter" in res.output
    res = runner.invoke(app, ["summarize", "out", "--at", "eso.bandwidth=3", "--no-figures"])
    assert res.exit_code == 2 and "eso.bandwidth takes 2.5, 3.15" in res.output
    # --output: a folder of the user's is never written into, and a rerun replaces
    # only its own summary (a figure it no longer draws goes, the folder is whole)
    mine = at_home / "mine"
    mine.mkdir()
    (mine / "summary.csv").write_text("the user's own\n")
    res = runner.invoke(app, ["summarize", "out", "--output", "mine"])
    assert res.exit_code == 2 and "not written by shoal" in " ".join(res.output.split())
    assert (mine / "summary.csv").read_text() == "the user's own\n"
    assert sorted(p.name for p in mine.iterdir()) == ["summary.csv"]
    res = runner.invoke(app, ["summarize", "out", "--no-figures"])
    assert res.exit_code == 0, res.output
    assert not list((at_home / "out" / "_summary").glob("*.png"))
    left = [p.name for p in at_home.rglob("*") if ".partial-" in p.name or p.suffix == ".lock"]
    assert left == []  # no temporary folder or lock left beside the summary
