"""Figures 4-15 and the animation from a results folder; diverged runs are left out."""

from __future__ import annotations

import matplotlib
import matplotlib.colors as mcolors
import pytest
from PIL import Image

import shoal
from shoal.animation import animate_results, hull_outline
from shoal.output import load_results, write_results
from shoal.plots import SCHEME_COLOURS, make_figures, plot_results, scheme_colours
from shoal.scenario_files import load_scenario

matplotlib.rcParams["figure.max_open_warning"] = 0  # the module keeps one set of figures open

STEMS = [
    "fig04_formation", "fig05_schemes", "fig06_y_errors", "fig07_x_errors",
    "fig08_velocity_errors", "fig09_surge_sway_forces", "fig10_yaw_torque",
    "fig11_disturbance_vessel1", "fig12_disturbance_vessel2", "fig13_disturbance_vessel3",
    "fig14_disturbance_norms", "fig15_estimation_errors",
]  # fmt: skip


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
        if fo.stem in ("fig06_y_errors", "fig07_x_errors", "fig08_velocity_errors"):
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
