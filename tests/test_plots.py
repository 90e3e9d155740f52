"""Figures 4-15 and the animation from a results folder; diverged runs are left out."""

from __future__ import annotations

import dataclasses
import itertools
import re

import matplotlib
import matplotlib.colors as mcolors
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

import shoal
from shoal.report.animation import animate_results, hull_outline
from shoal.report.figures import (
    SCHEME_COLOURS,
    ZOOM_RATIO,
    _small_schemes,
    make_figures,
    plot_results,
    scheme_colours,
    scheme_styles,
)
from shoal.report.results import load_results, write_results
from shoal.scenario.files import load_scenario

matplotlib.rcParams["figure.max_open_warning"] = 0  # the module keeps one set of figures open

STEMS = [
    "fig04_formation", "fig05_schemes", "fig06_y_errors", "fig07_x_errors",
    "fig08_speed_errors", "fig08_yaw_rate_errors", "fig09_surge_sway_forces", "fig10_yaw_torque",
    "fig11_disturbance_vessel1", "fig12_disturbance_vessel2", "fig13_disturbance_vessel3",
    "fig14_disturbance_norms", "fig15_estimation_errors",
]  # fmt: skip
COMPARE = ["fig05_schemes", "fig06_y_errors", "fig07_x_errors", "fig08_speed_errors",
           "fig08_yaw_rate_errors"]  # fmt: skip
"""The figures that compare the schemes."""


def _results(folder, name="paper", **over):
    scenario = load_scenario(name, {"simulation.record_interval": 0.1, **over})
    result = shoal.run_scenario(scenario)
    return load_results(write_results(result, folder, scenario))


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    return _results(tmp_path_factory.mktemp("plots") / "paper", **{"simulation.t_end": 130.0})


@pytest.fixture(scope="module")
def diverged(tmp_path_factory):
    """The printed ESO gains: SC-ESO and ESO diverge (docs/reading-of-the-paper.md#eso-gains)."""
    return _results(tmp_path_factory.mktemp("plots") / "printed",
                    **{"simulation.t_end": 80.0, "eso.gains": "printed"})  # fmt: skip


@pytest.fixture(scope="module")
def figures(paper):
    import matplotlib.pyplot as plt

    figs = list(make_figures(paper))
    yield figs
    for fo in figs:
        plt.close(fo.figure)


def test_every_figure_is_written_as_png(paper):
    files = plot_results(paper)
    assert [f.stem for f in files] == STEMS
    for f in files:
        with Image.open(f) as im:
            assert im.format == "PNG" and im.size[0] > 400 and im.size[1] > 300


def test_svg_and_pdf_on_request(paper, tmp_path):
    files = plot_results(paper, tmp_path / "vector", formats=["svg", "pdf"])
    assert {f.suffix for f in files} == {".svg", ".pdf"}
    assert len(files) == 2 * len(STEMS)
    assert (tmp_path / "vector" / "fig04_formation.svg").read_text().lstrip().startswith("<?xml")
    assert (tmp_path / "vector" / "fig04_formation.pdf").read_bytes()[:4] == b"%PDF"


def test_unknown_format_is_refused(paper, tmp_path):
    with pytest.raises(ValueError, match="format"):
        plot_results(paper, tmp_path / "x", formats=["bmp"])
    assert not (tmp_path / "x").exists()


def test_axes_have_labels_with_units_and_one_colour_per_scheme(paper, figures):
    colours = scheme_colours(paper.schemes)
    assert colours == {k: SCHEME_COLOURS[k] for k in ("SC-ESO", "ESO", "HGO", "none")}
    for fo in figures:
        for ax in fo.figure.axes:
            if not ax.get_visible():
                continue
            assert "(" in ax.get_ylabel() and ")" in ax.get_ylabel(), (fo.stem, ax.get_ylabel())
            if ax.get_xlabel():
                assert "(s)" in ax.get_xlabel() or "(m)" in ax.get_xlabel()
        if fo.stem in COMPARE[1:]:
            for ax in fo.figure.axes:
                for line in ax.get_lines():
                    if line.get_label() in colours:
                        got = mcolors.to_hex(line.get_color())
                        assert got == colours[line.get_label()]
        assert fo.figure.legends or any(ax.get_legend() for ax in fo.figure.axes)


def test_force_figures_draw_the_limits(figures):
    fo = next(f for f in figures if f.stem == "fig09_surge_sway_forces")
    for ax in fo.figure.axes:
        flat = [ln.get_ydata() for ln in ax.get_lines() if len(ln.get_ydata()) == 2]
        ys = {round(y[0], 6) for y in flat if y[0] == y[1]}
        assert {10.0, -10.0} <= ys


def test_diverged_runs_are_named_not_plotted(diverged):
    import matplotlib.pyplot as plt

    div = diverged.diverged()
    assert div, "the printed gains should diverge"
    figs = list(make_figures(diverged))
    try:
        stems = [f.stem for f in figs]
        assert "fig05_schemes" in stems
        for fo in figs:
            labels = {ln.get_label() for ax in fo.figure.axes for ln in ax.get_lines()}
            assert not (labels & set(div)), fo.stem
        compare = next(f for f in figs if f.stem == "fig05_schemes")
        texts = " ".join(t.get_text() for ax in compare.figure.axes for t in ax.texts)
        texts += " ".join(t.get_text() for t in compare.figure.texts)
        assert "diverged" in texts
    finally:
        for fo in figs:
            plt.close(fo.figure)


def test_animation_gif(paper, tmp_path):
    files = animate_results(paper, tmp_path, fmt="gif", frames=6, dpi=50)
    assert [f.name for f in files] == ["animation.gif"]
    with Image.open(files[0]) as im:
        assert im.n_frames == 6


def test_hull_points_along_heading():
    import numpy as np

    pts = hull_outline(1.0, 2.0, np.pi / 2, 2.0)
    bow = pts[0]
    assert np.allclose(bow, [1.0, 3.0])


# --- figures a reviewer would accept (issue 8, section 5) ---------------------


def _fig(figures, stem):
    return next(f for f in figures if f.stem == stem).figure


def _scheme_lines(fig):
    """{scheme: [Line2D, ...]} of the lines drawn for each scheme (gid "scheme:NAME")."""
    out = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            gid = line.get_gid() or ""
            if gid.startswith("scheme:"):
                out.setdefault(gid[len("scheme:") :], []).append(line)
    return out


def _look(line):
    return (
        mcolors.to_hex(line.get_color()),
        str(line.get_linestyle()),
        line.get_marker(),
    )


@pytest.mark.parametrize("stem", COMPARE)
def test_schemes_differ_in_colour_line_style_and_marker(paper, figures, stem):
    lines = _scheme_lines(_fig(figures, stem))
    assert set(lines) == set(paper.schemes), stem
    looks = {}
    for name, group in lines.items():
        assert len({_look(ln) for ln in group}) == 1, (stem, name)  # one look per scheme
        looks[name] = _look(group[0])
        for ln in group:  # markers spaced out, so the line stays readable
            every = ln.get_markevery()
            assert isinstance(every, tuple) and every[1] > 1, (stem, name, every)
            assert len(ln.get_xdata()) // every[1] <= 2 * 12
    for a, b in itertools.combinations(looks, 2):
        ca, la, ma = looks[a]
        cb, lb, mb = looks[b]
        # greyscale: the paper's four differ in line style AND marker, not only in colour
        assert ca != cb and la != lb and ma != mb, (stem, a, looks[a], b, looks[b])


_OTHERS = st.lists(
    st.text(min_size=1, max_size=8).filter(lambda n: n not in SCHEME_COLOURS),
    max_size=12,
    unique=True,
)
_NAMES = st.tuples(_OTHERS, st.lists(st.sampled_from(list(SCHEME_COLOURS)), unique=True))


@given(_NAMES.flatmap(lambda p: st.permutations(p[0] + p[1])))
def test_any_schemes_get_pairwise_distinct_markers(names):
    """Up to 12 schemes of the user's besides the paper's four, in any order."""
    styles = scheme_styles(names)
    assert list(styles) == names
    markers = [s["marker"] for s in styles.values()]
    assert len(set(markers)) == len(markers)
    for a, b in itertools.combinations(names, 2):
        assert styles[a]["color"] != styles[b]["color"]
    assert scheme_colours(names) == {n: s["color"] for n, s in styles.items()}


def test_trajectory_panels_share_limits_and_scale(figures):
    axes = [ax for ax in _fig(figures, "fig05_schemes").axes if ax.get_visible()]
    assert len(axes) == 4
    assert len({ax.get_xlim() for ax in axes}) == 1
    assert len({ax.get_ylim() for ax in axes}) == 1
    for ax in axes:
        assert ax.get_aspect() == 1.0  # one metre is as long east as north
        assert ax.get_xlabel() == "east y (m)" and ax.get_ylabel() == "north x (m)"


@pytest.mark.parametrize(
    "stem", COMPARE[1:] + ["fig09_surge_sway_forces", "fig14_disturbance_norms"]
)
def test_vessel_panels_share_the_y_range(figures, stem):
    fig = _fig(figures, stem)
    grid = fig.axes[0].get_gridspec()
    rows, cols = grid.nrows, grid.ncols
    for c in range(cols):
        column = [ax for ax in fig.axes if ax.get_subplotspec().colspan.start == c]
        assert len(column) == rows == 3
        assert len({ax.get_ylim() for ax in column}) == 1, (stem, c)
    assert len({ax.get_xlim() for ax in fig.axes}) == 1


def test_no_symlog_axis_anywhere(figures):
    for fo in figures:
        for ax in fo.figure.axes:
            assert ax.get_xscale() == "linear", fo.stem
            want = "log" if fo.stem == "fig15_estimation_errors" else "linear"
            assert ax.get_yscale() == want, (fo.stem, ax.get_yscale())


def _columns(fig, c):
    return [ax for ax in fig.axes if ax.get_subplotspec().colspan.start == c]


def test_a_zoom_column_only_where_one_scheme_dwarfs_the_rest(paper, figures):
    import matplotlib.pyplot as plt

    # Over 130 s the schemes' peak y errors are 5 m (SC-ESO) to 83 m: under 20 times, one column
    fig = _fig(figures, "fig06_y_errors")
    peaks = {s: float(np.nanmax(np.abs(paper.dataset["eta_e"].sel(scheme=s)[..., 1])))
             for s in paper.schemes}  # fmt: skip
    assert max(peaks.values()) < ZOOM_RATIO * min(peaks.values())
    assert fig.axes[0].get_gridspec().ncols == 1
    # "none" made 10 times larger: its 685 m dwarfs SC-ESO's 5 m (but not ESO's 83 m)
    ds = paper.dataset.copy(deep=True)
    ds["eta_e"].loc[{"scheme": "none"}] = ds["eta_e"].sel(scheme="none") * 10
    wide = dataclasses.replace(paper, dataset=ds)
    figs = list(make_figures(wide))
    try:
        fig = _fig(figs, "fig06_y_errors")
        assert fig.axes[0].get_gridspec().ncols == 2
        zoom = _columns(fig, 1)
        assert len(zoom) == 3 and len({ax.get_ylim() for ax in zoom}) == 1
        for v, ax in enumerate(zoom):
            shown = {(ln.get_gid() or "")[len("scheme:") :] for ln in ax.get_lines()}
            assert shown - {""} == {"SC-ESO"}
            lo, hi = ax.get_ylim()
            sc = ds["eta_e"].sel(scheme="SC-ESO").values[:, v, 1]
            assert lo <= sc.min() and sc.max() <= hi  # the zoom shows all of SC-ESO
            assert hi - lo < 0.02 * np.subtract(*_columns(fig, 0)[v].get_ylim()[::-1])
        for ax in _columns(fig, 0):  # the main column still shows every scheme
            shown = {(ln.get_gid() or "")[len("scheme:") :] for ln in ax.get_lines()}
            assert shown - {""} == set(paper.schemes)
    finally:
        for fo in figs:
            plt.close(fo.figure)


@given(st.dictionaries(st.text(max_size=4), st.floats(0, 1e6), max_size=6))
def test_small_schemes_are_those_dwarfed(peaks):
    small = _small_schemes(peaks)
    top = max(peaks.values(), default=0.0)
    assert set(small) == {s for s, p in peaks.items() if p * ZOOM_RATIO < top}
    assert len(small) < max(len(peaks), 1)  # the largest is never in the zoom


def test_axis_labels_carry_one_unit(figures):
    unit = re.compile(r"\(([^()]*)\)\s*$")
    for fo in figures:
        texts = [fo.figure.get_suptitle() if hasattr(fo.figure, "get_suptitle") else ""]
        for ax in fo.figure.axes:
            texts += [ax.get_title(loc) for loc in ("left", "center", "right")]
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                if label:
                    m = unit.search(label)
                    assert m and "," not in m.group(1), (fo.stem, label)
                texts.append(label)
        assert not any("rad/s" in t and "m/s" in t for t in texts), fo.stem
        assert "(N, N m)" not in " ".join(texts) + fo.caption, fo.stem


def test_velocity_error_figures_are_speed_in_m_s_and_yaw_rate_in_rad_s(paper, figures):
    ve = paper.dataset["v_e"].sel(scheme="SC-ESO").values
    for stem, unit, want in (
        ("fig08_speed_errors", "(m/s)", np.hypot(ve[:, :, 0], ve[:, :, 1])),
        ("fig08_yaw_rate_errors", "(rad/s)", np.abs(ve[:, :, 2])),
    ):
        fig = _fig(figures, stem)
        main = [ax for ax in fig.axes if ax.get_subplotspec().colspan.start == 0]
        for v, ax in enumerate(main):
            assert ax.get_ylabel().endswith(unit)
            (line,) = [ln for ln in ax.get_lines() if ln.get_gid() == "scheme:SC-ESO"]
            np.testing.assert_allclose(line.get_ydata(), want[:, v])


def test_north_is_up_and_a_turn_to_port_goes_left(paper, figures):
    """The paper's leader heads north (psi = 0) from (x, y) = (0, 50) until 40 pi s, then
    turns to port (psi decreasing): drawn upward along east = 50, then to the left."""
    ax = _fig(figures, "fig04_formation").axes[0]
    assert ax.get_xlabel() == "east y (m)" and ax.get_ylabel() == "north x (m)"
    lead = next(ln for ln in ax.get_lines() if ln.get_label() == "virtual leader")
    east, north = np.asarray(lead.get_xdata()), np.asarray(lead.get_ydata())
    t = paper.dataset.time.values
    first = t < 40 * np.pi
    assert np.allclose(east[first], 50.0) and np.all(np.diff(north[first]) > 0)
    assert east[-1] < 50.0 - 0.1  # past 40 pi s the turn to port draws leftwards
    vessel = next(ln for ln in ax.get_lines() if ln.get_label() == "vessel 1")
    x = paper.dataset["eta"].sel(scheme="SC-ESO").values[:, 0, :2]
    np.testing.assert_array_equal(vessel.get_xdata(), x[:, 1])  # east across
    np.testing.assert_array_equal(vessel.get_ydata(), x[:, 0])  # north up
    assert vessel.get_ydata()[first][-1] > vessel.get_ydata()[0] + 100
