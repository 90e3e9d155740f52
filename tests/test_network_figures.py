"""The outputs of a fleet that communicates: Figs. 19-21, obstacles on the trajectory
figures, the network's columns in the metrics table and its channels in timeseries.nc.

The records are synthetic (a BatchResult made here, its channels written by hand), so that
each figure can be checked against numbers known independently of the engine: the arrows
against the graph's edges, the lines against the channels, the columns against the runs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from matplotlib.patches import Circle, FancyArrowPatch

import shoal
from shoal.engine.options import (
    CHANNELS,
    N_CHANNELS,
    N_CHANNELS_NETWORK,
    N_METRICS,
    NETWORK_CHANNELS,
    NETWORK_METRIC_FIELDS,
    SimulationOptions,
)
from shoal.engine.simulation import BatchResult
from shoal.guidance.avoidance import Avoidance, Obstacle
from shoal.guidance.formation import Consensus, desired_trajectory
from shoal.guidance.graph import Graph
from shoal.model.network import BernoulliLoss, Network
from shoal.report.figures import make_figures
from shoal.report.metrics import metrics_records
from shoal.report.results import load_results, to_dataset, write_results

T_END = 40.0
RECORD = 0.5
RATE = 10.0


def _runs(avoidance: Avoidance | None):
    base = shoal.paper_scenario().runs()[0]
    coop = dataclasses.replace(
        base,
        label="ring",
        formation=Consensus(Graph.named("ring", 3)),
        network=Network(rate=RATE, delay=0.2, loss=BernoulliLoss(0.1)),
        avoidance=avoidance,
    )
    return [coop, dataclasses.replace(base, label="paper")]


def _synthetic(runs, t_end: float = T_END) -> BatchResult:
    """Records of runs[0]'s cooperation: vessels on their slots along the paper's path
    with a decaying error, messages at RATE with every tenth lost, distances computed from
    the poses; runs[1] (the virtual leader) has NaN network channels."""
    opts = SimulationOptions(dt=0.01, t_end=t_end, record_interval=RECORD)
    t = np.arange(opts.n_records) * RECORD
    n_r, n_v = len(runs), runs[0].n_vessels
    rec = np.full((n_r, t.size, n_v, N_CHANNELS + N_CHANNELS_NETWORK), np.nan)
    for k, run in enumerate(runs):
        for v in range(n_v):
            eta_d, _, _ = desired_trajectory(run.path, run.offsets[v], t)
            err = np.stack([2.0 * np.exp(-t / 8), (v - 1) * 1.5 * np.exp(-t / 5), 0 * t], -1)
            rec[k, :, v, 0:3] = eta_d + err
            rec[k, :, v, 6:9] = eta_d
            rec[k, :, v, 9:12] = err
            rec[k, :, v, 3:6] = 0.0
            rec[k, :, v, 12:27] = 0.0
    xy = rec[0, :, :, 0:2]
    gap = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
    gap[:, range(n_v), range(n_v)] = np.inf
    obs = runs[0].avoidance.obstacles if runs[0].avoidance else ()
    edge = np.full((t.size, n_v), np.inf)
    for o in obs:
        edge = np.minimum(edge, np.hypot(xy[..., 0] - o.x, xy[..., 1] - o.y) - o.radius)
    sent = np.floor(RATE * t)[:, None] * np.ones(n_v)
    heard = 2 * sent  # a ring: two senders per receiver
    lost = np.floor(heard / 10)
    net = N_CHANNELS
    rec[0, :, :, net + 6] = sent
    rec[0, :, :, net + 7] = heard - lost
    rec[0, :, :, net + 8] = lost
    rec[0, :, :, net + 9] = gap.min(axis=2)
    rec[0, :, :, net + 10] = edge
    rec[0, :, :, net + 11] = 0.2
    rec[0, :, :, net : net + 3] = rec[0, :, :, 6:9]
    rec[0, :, :, net + 3 : net + 6] = 0.0
    totals = np.full((n_r, n_v, len(NETWORK_METRIC_FIELDS)), np.nan)
    totals[0] = np.stack(
        [sent[-1], heard[-1] - lost[-1], lost[-1], edge.min(axis=0), 0 * sent[-1],
         0 * sent[-1], 0.2 + 0 * sent[-1]], -1,
    )  # fmt: skip
    return BatchResult(
        runs=list(runs),
        options=opts,
        time=t,
        records=rec,
        accumulators=np.zeros((n_r, n_v, N_METRICS)),
        status=np.zeros(n_r, dtype=np.int64),
        failure=np.full((n_r, 9), np.nan),
        wall_time=0.0,
        network=totals,
    )


def _virtual_leader_only() -> BatchResult:
    """The paper's law alone, as the engine records it: the 27 channels, no totals."""
    result = _synthetic(_runs(None)[1:])
    plain = {f.name: getattr(result, f.name) for f in dataclasses.fields(BatchResult)}
    plain["records"] = result.records[..., :N_CHANNELS]
    return BatchResult(**plain)


OBSTACLE = Obstacle(20.0, 58.5, 1.5)  # 2 m beside vessel 3 on the first leg (y = 55)
AVOID = Avoidance(1.0, 3.0, 5.0, obstacles=(OBSTACLE,))


@pytest.fixture(scope="module")
def coop(tmp_path_factory):
    result = _synthetic(_runs(AVOID))
    folder = write_results(result, tmp_path_factory.mktemp("coop") / "res", shoal.paper_scenario())
    return result, load_results(folder)


@pytest.fixture(scope="module")
def figures(coop):
    out = {}
    for fo in make_figures(coop[1]):
        out[fo.stem] = fo
    yield out
    import matplotlib.pyplot as plt

    for fo in out.values():
        plt.close(fo.figure)


def _stems(res) -> set[str]:
    """The stems of the figures of ``res`` (each closed once made)."""
    import matplotlib.pyplot as plt

    stems = set()
    for fo in make_figures(res):
        stems.add(fo.stem)
        plt.close(fo.figure)
    return stems


def test_the_cooperation_figures_are_made_for_a_cooperative_run(figures):
    assert {"fig19_communication_graph", "fig20_messages", "fig21_least_distance"} <= set(figures)
    lam = Graph.named("ring", 3).lambda2()  # of L + B: 2 - sqrt(3) = 0.268
    assert figures["fig19_communication_graph"].title == (
        f"Communication graph: consensus on a ring of 3, vessel 1 pinned, lambda2 {lam:.3g}"
    )


def test_the_graph_draws_one_arrow_per_edge(figures):
    ax = figures["fig19_communication_graph"].figure.axes[0]
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    graph = Graph.named("ring", 3)
    # sender -> receiver, 1-based, the leader by name: the graph's own edges, no more
    want = {f"{'leader' if j < 0 else j + 1}->{i + 1}" for j, i, _ in graph.edges}
    assert len(arrows) == len(graph.edges) == 7
    assert {a.get_gid().removeprefix("edge:") for a in arrows} == want
    # the slots drawn are the run's offsets (east = starboard y, up = forward x)
    nodes = [p for p in ax.patches if isinstance(p, Circle) and p.get_fill() and p.get_lw() > 0]
    centres = {tuple(np.round(c.center, 9)) for c in nodes}
    assert centres == {(0.0, 0.0), (-5.0, 0.0), (5.0, 0.0)}


def test_the_messages_figure_draws_the_channel(coop, figures):
    result, _ = coop
    ax_sent, ax_lost = figures["fig20_messages"].figure.axes[:2]
    m = result.records[0, :, :, N_CHANNELS + 6 : N_CHANNELS + 9]
    for v in range(3):
        (line,) = [ln for ln in ax_sent.lines if ln.get_gid() == f"ring:{v + 1}:sent"]
        np.testing.assert_array_equal(line.get_ydata(), m[:, v, 0])
        (line,) = [ln for ln in ax_lost.lines if ln.get_gid().startswith(f"ring:{v + 1}:lost")]
        np.testing.assert_array_equal(line.get_ydata(), m[:, v, 2])
    box = " ".join(t.get_text() for t in ax_sent.texts)
    assert "nominal: 10 messages/s per vessel" in box
    # every tenth of 2 x 10 messages/s is lost: the share the box states
    lost, heard = m[-1, :, 2].sum(), m[-1, :, 1:3].sum()
    assert f"({100 * lost / heard:.1f}%)" in box and abs(lost / heard - 0.1) < 0.01


def test_the_least_distance_lines_equal_the_channel(coop, figures):
    result, _ = coop
    fig = figures["fig21_least_distance"].figure
    ax_v, ax_o = fig.axes[:2]
    clear = result.records[0, :, :, N_CHANNELS + 9 : N_CHANNELS + 12]
    for v in range(3):
        (lv,) = [ln for ln in ax_v.lines if ln.get_gid() == f"ring:{v + 1}:nearest vessel"]
        np.testing.assert_array_equal(lv.get_ydata(), clear[:, v, 0])
        (lo,) = [ln for ln in ax_o.lines if ln.get_gid() == f"ring:{v + 1}:nearest obstacle edge"]
        np.testing.assert_array_equal(lo.get_ydata(), clear[:, v, 1])
    # the safety radius and the collision distance as horizontal lines
    levels = {ln.get_ydata()[0] for ln in ax_v.lines if ln.get_gid() is None}
    assert {AVOID.safety_radius, AVOID.collision} <= levels


def test_the_least_distance_shades_the_time_below_the_safety_radius(tmp_path):
    # vessels 1 and 2 squeezed to 0.6 m apart between 10 s and 15 s
    result = _synthetic(_runs(AVOID))
    t = result.time
    squeeze = (t >= 10) & (t < 15)
    result.records[0, squeeze, :2, N_CHANNELS + 9] = 0.6
    res = load_results(write_results(result, tmp_path / "r"))
    import matplotlib.pyplot as plt

    fo = None
    for f in make_figures(res):  # one open at a time, but the one looked at
        if f.stem == "fig21_least_distance":
            fo = f
        else:
            plt.close(f.figure)
    ax = fo.figure.axes[0]
    (shade,) = [p for p in ax.patches if p.get_gid() == "below safety"]
    # the shaded band's extent in time is the squeeze's (data x, axes y)
    xs = shade.get_path().transformed(shade.get_patch_transform()).vertices[:, 0]
    assert math.isclose(xs.min(), 10.0) and math.isclose(xs.max(), 15.0)
    assert "below 1 m: 5 s" in " ".join(x.get_text() for x in ax.texts)


def test_obstacles_are_drawn_on_the_trajectory_figures(figures):
    for stem in ("fig04_formation", "fig05_schemes"):
        ax = figures[stem].figure.axes[0]
        body = [p for p in ax.patches if p.get_gid() == "obstacle 1"]
        ring = [p for p in ax.patches if p.get_gid() == "obstacle 1 safety"]
        assert len(body) == len(ring) == 1, stem
        # east right, north up: the centre drawn at (y, x)
        assert body[0].center == (OBSTACLE.y, OBSTACLE.x) and body[0].radius == OBSTACLE.radius
        assert ring[0].radius == OBSTACLE.radius + AVOID.safety_radius


def test_no_cooperation_figure_for_the_paper_scenario(tmp_path):
    res = load_results(write_results(_virtual_leader_only(), tmp_path / "paper"))
    stems = set()
    for fo in make_figures(res):
        stems.add(fo.stem)
        ax = fo.figure.axes[0]
        assert not [p for p in ax.patches if str(p.get_gid()).startswith("obstacle")]
        import matplotlib.pyplot as plt

        plt.close(fo.figure)
    assert "fig04_formation" in stems
    assert not stems & {"fig19_communication_graph", "fig20_messages", "fig21_least_distance"}
    assert "formation_law" not in res.dataset and "messages" not in res.dataset


def test_without_avoidance_the_distance_figure_only_when_vessels_come_close(tmp_path):
    result = _synthetic(_runs(None))
    res = load_results(write_results(result, tmp_path / "far"))
    stems = _stems(res)
    assert "fig19_communication_graph" in stems and "fig21_least_distance" not in stems
    result.records[0, 20:30, :2, N_CHANNELS + 9] = 2.0  # below half the 5 m spacing
    res = load_results(write_results(result, tmp_path / "near"))
    assert "fig21_least_distance" in _stems(res)


def test_network_columns_only_with_a_cooperative_run(coop):
    result, res = coop
    rows = metrics_records(result)
    for name in NETWORK_METRIC_FIELDS:
        assert name in rows[0]
    ring = [r for r in rows if r["scheme"] == "ring"]
    paper = [r for r in rows if r["scheme"] == "paper"]
    assert [r["messages_sent"] for r in ring] == [int(RATE * T_END)] * 3
    assert all(math.isnan(r["messages_sent"]) for r in paper)
    assert list(res.metrics["messages_lost"][:3]) == [80, 80, 80]
    alone = BatchResult(**{f.name: getattr(result, f.name) for f in
                           dataclasses.fields(BatchResult)})  # fmt: skip
    alone.runs = [result.runs[1]]
    alone.accumulators = result.accumulators[1:]
    alone.status, alone.failure = result.status[1:], result.failure[1:]
    assert not set(NETWORK_METRIC_FIELDS) & set(metrics_records(alone)[0])


def test_timeseries_holds_the_network_channels_and_graph(coop):
    result, res = coop
    ds = to_dataset(result)
    for name, (_, _, units) in NETWORK_CHANNELS.items():
        assert ds[name].attrs["units"] == units
    assert list(ds["messages"].dof_messages.values) == ["sent", "received", "lost"]
    np.testing.assert_array_equal(
        ds["clearance"].values, result.records[..., N_CHANNELS + 9 : N_CHANNELS + 12]
    )
    # the file read back holds the same, and the graph: a_ij of a ring of 3
    np.testing.assert_array_equal(res.dataset["messages"].values, ds["messages"].values)
    w = res.dataset["link_weight"].sel(scheme="ring").values
    np.testing.assert_array_equal(w, Graph.named("ring", 3).adjacency())
    assert list(res.dataset["formation_law"].values) == ["consensus", "virtual leader"]
    assert list(res.dataset["topology"].values) == ["ring", ""]
    np.testing.assert_array_equal(
        res.dataset["obstacles"].sel(scheme="ring").values, [[20.0, 58.5, 1.5]]
    )
    assert np.isnan(res.dataset["safety_radius"].sel(scheme="paper").item())


def test_the_report_shows_the_network_totals_only_for_cooperative_runs(coop, tmp_path):
    from shoal.report.html import build_report

    _, res = coop
    page = build_report(res, dpi=40)
    for head in ("messages sent", "messages lost", "time below safety radius (s)", "collisions"):
        assert f"<th>{head}</th>" in page
    # 3 vessels x 400 broadcasts; 3 x 80 of 3 x 800 deliveries lost
    assert "messages: 1200 sent, 240 lost (10.0% of the deliveries); collisions: 0" in page
    for stem in ("fig19_communication_graph", "fig20_messages", "fig21_least_distance"):
        assert f'id="{stem}"' in page
    paper = load_results(write_results(_virtual_leader_only(), tmp_path / "paper"))
    page = build_report(paper, dpi=40)
    assert "messages sent" not in page and "collisions" not in page


def test_the_formation_as_sailed_is_in_the_leaders_frame(tmp_path):
    # to 150 s: the leader is turning (heading -1.22 rad), so a wrong rotation shows
    import matplotlib.pyplot as plt

    result = _synthetic(_runs(None), t_end=150.0)
    res = load_results(write_results(result, tmp_path / "turn"))
    fo = None
    for f in make_figures(res):
        if f.stem == "fig19_communication_graph":
            fo = f
        else:
            plt.close(f.figure)
    ax = fo.figure.axes[1]
    lead, _, _ = result.runs[0].path.evaluate(result.time)
    eta = result.records[0, :, :, 0:2]
    c, s = np.cos(lead[-1, 2]), np.sin(lead[-1, 2])
    assert abs(lead[-1, 2] + 1.22) < 0.01
    for v in range(3):
        d = eta[-1, v] - lead[-1, :2]  # earth frame, from the leader
        forward, starboard = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        (end,) = [ln for ln in ax.lines if ln.get_gid() == f"end {v + 1}"]
        np.testing.assert_allclose(
            [end.get_xdata()[0], end.get_ydata()[0]], [starboard, forward], atol=1e-9
        )
    plt.close(fo.figure)


def test_the_files_of_a_cooperative_run_are_what_xarray_and_pandas_write(coop, tmp_path):
    # write_results writes without xarray and pandas, the same bytes (tests/test_run_speed.py
    # for the paper); here with the network's channels, text variables and NaN totals
    import pandas as pd

    from shoal.report import results as rs

    result, _ = coop
    rs.write_netcdf(result, tmp_path / "a.nc")
    enc = {n: {"zlib": True, "complevel": 4} for n in [*CHANNELS, *NETWORK_CHANNELS]}
    to_dataset(result).to_netcdf(tmp_path / "b.nc", engine="netcdf4", encoding=enc)
    assert (tmp_path / "a.nc").read_bytes() == (tmp_path / "b.nc").read_bytes()
    rs.write_csv(tmp_path / "a.csv", metrics_records(result))
    pd.DataFrame(metrics_records(result)).to_csv(tmp_path / "b.csv", index=False)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_avoidance_alone_draws_distances_but_no_graph_or_messages(tmp_path):
    # the virtual leader's law with avoidance: cooperative, but no vessel hears another;
    # even with broadcasts counted in the records, nothing to draw of the network
    base = shoal.paper_scenario().runs()[0]
    run = dataclasses.replace(base, label="VL avoid", avoidance=AVOID)
    result = _synthetic([run, dataclasses.replace(base, label="paper")])
    assert result.records[0, -1, 0, N_CHANNELS + 6] > 0
    stems = _stems(load_results(write_results(result, tmp_path / "vl")))
    assert "fig21_least_distance" in stems
    assert not stems & {"fig19_communication_graph", "fig20_messages"}


def test_a_real_cooperative_run_gets_its_figures_and_columns(tmp_path):
    # the engine's records, not synthetic ones: the contract between engine and report
    import matplotlib.pyplot as plt

    run = _runs(AVOID)[0]
    result = shoal.simulate([run], SimulationOptions(t_end=20.0, record_interval=0.1))
    assert result.network is not None and "clearance" in result.channels
    res = load_results(write_results(result, tmp_path / "real", shoal.paper_scenario()))
    figs = {}
    for fo in make_figures(res):
        if fo.stem.startswith(("fig19", "fig20", "fig21")):
            figs[fo.stem] = fo
        else:
            plt.close(fo.figure)
    assert set(figs) == {"fig19_communication_graph", "fig20_messages", "fig21_least_distance"}
    ax = figs["fig21_least_distance"].figure.axes[0]
    clear = result.channel("clearance")[0]
    for v in range(3):
        (line,) = [ln for ln in ax.lines if ln.get_gid() == f"ring:{v + 1}:nearest vessel"]
        np.testing.assert_array_equal(line.get_ydata(), clear[:, v, 0])
    ax = figs["fig20_messages"].figure.axes[0]
    sent = result.channel("messages")[0, :, :, 0]
    (line,) = [ln for ln in ax.lines if ln.get_gid() == "ring:1:sent"]
    np.testing.assert_array_equal(line.get_ydata(), sent[:, 0])
    # the table's totals are the engine's
    want = result.network[0, :, NETWORK_METRIC_FIELDS.index("messages_sent")]
    np.testing.assert_array_equal(res.metrics["messages_sent"], want)
    for fo in figs.values():
        plt.close(fo.figure)


def test_with_conditions_the_network_channels_come_after_the_worlds(tmp_path):
    from shoal.engine.options import N_CHANNELS_WORLD, WORLD_CHANNELS

    result = _synthetic(_runs(AVOID))
    n = N_CHANNELS_WORLD - N_CHANNELS
    world = np.zeros(result.records.shape[:3] + (n,))
    rec = result.records
    result.records = np.concatenate([rec[..., :N_CHANNELS], world, rec[..., N_CHANNELS:]], -1)
    ds = to_dataset(result)
    assert set(WORLD_CHANNELS) <= set(ds) and set(NETWORK_CHANNELS) <= set(ds)
    np.testing.assert_array_equal(ds["messages"].values, rec[..., N_CHANNELS + 6 : N_CHANNELS + 9])
    assert "fig21_least_distance" in _stems(load_results(write_results(result, tmp_path / "w")))
