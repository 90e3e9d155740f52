"""Figures of a sweep's results (matplotlib, Agg): distributions, heatmaps, line plots.

Every figure leaves out the rows of diverged runs and lost vessels (a ``lost``
column, where the results have one) and says how many there were.
:func:`distribution_figure` draws, per metric, one box per scheme (log scale
where the values span more than two decades).
:func:`heatmap_figure` draws a metric over two grid parameters (the mean over
the samples and vessels of each grid point), one panel per scheme and facet
value, one colour scale; a cell with diverged runs or lost vessels is marked
with a cross, one with no value is grey, and the lowest clean cell is boxed.
:func:`line_figure` draws a metric over one grid parameter: the median per
scheme with 25th-75th and 5th-95th percentile bands.
:func:`plan_figures` chooses which (heatmaps only where exactly two grid
parameters vary, or a third gives a few facets); :func:`write_figures` writes them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from shoal.study.summary import (  # noqa: E402
    HeatmapChoice,
    SummaryChoiceError,
    choose_heatmap,
    format_value,
    lost_mask,
    select_at,
    summarize,
    varying,
)
from shoal.usertext import figure_text, mathtext_safe  # noqa: E402

__all__ = [
    "FigurePlan",
    "distribution_figure",
    "heatmap_figure",
    "line_figure",
    "plan_figures",
    "write_figures",
]

_FALLBACK = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")


def _colours(schemes: Sequence[str]) -> dict[str, str]:
    try:  # the colours of shoal's other figures, where that module offers them
        from shoal.report.figures import scheme_colours

        return dict(scheme_colours(list(schemes)))
    except Exception:  # noqa: BLE001
        return {s: _FALLBACK[i % len(_FALLBACK)] for i, s in enumerate(schemes)}


def _log_wanted(values: np.ndarray) -> bool:
    v = values[np.isfinite(values)]
    return v.size > 0 and bool(np.all(v > 0)) and v.max() / v.min() > 100


def distribution_figure(df, metrics: Sequence[str], schemes: Sequence[str] | None = None) -> Figure:
    """Box plots of ``metrics`` per scheme (rows of runs x vessels that did not diverge)."""
    with figure_text():  # no LaTeX, whatever the user's matplotlibrc says
        return _distribution_figure(df, metrics, schemes)


def _distribution_figure(df, metrics, schemes) -> Figure:
    schemes = list(schemes or dict.fromkeys(df["scheme"]))
    colours = _colours(schemes)
    n = len(metrics)
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.4 * nrow), layout="constrained")
    runs = df.drop_duplicates("run")
    div = runs.groupby("scheme")["diverged"].agg(["sum", "count"])
    lost = lost_mask(df)
    keep = ~df["diverged"].astype(bool) & (True if lost is None else ~lost)
    labels = []
    for s in schemes:
        d = int(div.loc[s, "sum"]) if s in div.index else 0
        here = (df["scheme"] == s) & ~df["diverged"].astype(bool)
        n_lost = 0 if lost is None else int((lost & here).sum())
        notes = [f"{d} div."] * bool(d) + [f"{n_lost} lost"] * bool(n_lost)
        labels.append(mathtext_safe(f"{s}\n({', '.join(notes)})" if notes else s))
    for k, m in enumerate(metrics):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        data = []
        for s in schemes:
            x = df.loc[(df["scheme"] == s) & keep, m].to_numpy(dtype=float)
            data.append(x[np.isfinite(x)])
        allv = np.concatenate(data) if data else np.zeros(0)
        if not any(len(x) for x in data):
            ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes)
        else:
            pos = [i + 1 for i, x in enumerate(data) if len(x)]
            bp = ax.boxplot(
                [x for x in data if len(x)],
                positions=pos,
                widths=0.6,
                whis=(5, 95),
                showfliers=True,
                flierprops={"markersize": 2, "alpha": 0.4},
                patch_artist=True,
                medianprops={"color": "black"},
            )
            for patch, i in zip(bp["boxes"], pos, strict=True):
                patch.set_facecolor(colours[schemes[i - 1]])
                patch.set_alpha(0.6)
            if _log_wanted(allv):
                ax.set_yscale("log")
        ax.set_xticks(range(1, len(schemes) + 1), labels, fontsize=8)
        for i, s in enumerate(schemes):
            rows = int((df["scheme"] == s).sum())
            if len(data[i]) < rows:  # diverged, lost, or no value (never in formation)
                ax.annotate(
                    f"n={len(data[i])}/{rows}",
                    (i + 1, 1.0),
                    xycoords=("data", "axes fraction"),
                    xytext=(0, -2),
                    textcoords="offset points",
                    ha="center",
                    va="top",
                    fontsize=7,
                    color="0.3",
                )
        ax.set_title(mathtext_safe(m), fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
    n_runs = runs["run"].nunique()
    fig.suptitle(
        f"{n_runs:,} runs; boxes: quartiles, whiskers: 5th-95th percentile, over runs x vessels",
        fontsize=9,
    )
    return fig


def plan_figures(
    df, manifest: dict, heatmap: str | None = None, at: Mapping[str, object] | None = None
) -> FigurePlan:
    """Which figures a results frame gets: a heatmap choice, a line-plot parameter, a note.

    Raises:
        SummaryChoiceError: for a ``heatmap`` ("A,B") or ``at`` that does not fit.
    """
    grid = [g for g in manifest.get("grid", []) if g in df.columns]
    at = dict(at or {})
    sub = select_at(df, at) if at else df
    free = [g for g in varying(sub, grid) if g not in at]
    if heatmap is not None:
        return FigurePlan(choose_heatmap(sub, grid, heatmap, at), None, None, at)
    if len(free) == 1:
        return FigurePlan(None, free[0], None, at)
    try:
        return FigurePlan(choose_heatmap(sub, grid, None, at), None, None, at)
    except SummaryChoiceError as exc:
        return FigurePlan(None, None, str(exc), at)


@dataclass(frozen=True)
class FigurePlan:
    """The figures :func:`write_figures` draws besides the box plots."""

    heatmap: HeatmapChoice | None
    line: str | None
    note: str | None
    at: Mapping[str, object]


def _ticks(values) -> list[str]:
    return [mathtext_safe(format_value(v)) for v in values]


def _numeric(values) -> bool:
    return all(isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
               for v in values)  # fmt: skip


def _positions(values) -> list:
    """Grid values in order: numbers ascending, others as they first appear."""
    vals = list(dict.fromkeys(values))
    return sorted(vals) if _numeric(vals) else vals


def heatmap_figure(
    df, x: str, y: str, metric: str, schemes: Sequence[str] | None = None,
    facet: str | None = None, at: Mapping[str, object] | None = None,
) -> Figure:  # fmt: skip
    """``metric`` over the grid of ``x`` and ``y``: a panel per scheme (and ``facet`` value).

    A cell is the mean over the samples and vessels of its grid point, of the
    rows whose run did not diverge and whose vessel was not lost; one colour
    scale for all panels. The lowest cell among those with no diverged run and
    no lost vessel is boxed. ``at`` ({parameter: value}) names the values the
    rows were taken at, in the title.
    """
    with figure_text():  # no LaTeX, whatever the user's matplotlibrc says
        return _heatmap_figure(df, x, y, metric, schemes, facet, at)


def _at_text(at) -> str:
    return "".join(f", {k} = {format_value(v)}" for k, v in (at or {}).items())


def _heatmap_figure(df, x, y, metric, schemes, facet, at) -> Figure:
    schemes = list(schemes or dict.fromkeys(df["scheme"]))
    xs, ys = _positions(df[x]), _positions(df[y])
    fs = _positions(df[facet]) if facet else [None]
    keys = [x, y] + ([facet] if facet else [])
    stats = summarize(df, [metric], grid=keys)
    cells = {}
    for _, r in stats.iterrows():
        cells[(r["scheme"], r[facet] if facet else None, r[y], r[x])] = r
    panels = []  # (scheme, facet value, mean grid, flagged rate grid)
    for fv in fs:
        for s in schemes:
            g = np.full((len(ys), len(xs)), np.nan)
            bad = np.zeros((len(ys), len(xs)))
            for i, yv in enumerate(ys):
                for j, xv in enumerate(xs):
                    r = cells.get((s, fv, yv, xv))
                    if r is None:
                        continue
                    g[i, j] = r["mean"]
                    lost = 0.0 if not np.isfinite(r["lost_rate"]) else r["lost_rate"]
                    bad[i, j] = max(r["divergence_rate"], lost) if r["n"] else 1.0
            panels.append((s, fv, g, bad))
    allv = np.concatenate([p[2].ravel() for p in panels])
    finite = allv[np.isfinite(allv)]
    if finite.size and _log_wanted(finite):
        norm = LogNorm(finite.min(), finite.max())
    elif finite.size:
        norm = Normalize(finite.min(), finite.max())
    else:
        norm = Normalize(0, 1)
    ncol = len(schemes) if facet else min(2, len(schemes))
    nrow = math.ceil(len(panels) / ncol)
    fig = Figure(figsize=(5.6 * ncol + 0.8, 4.6 * nrow), layout="constrained")
    cmap = plt.get_cmap("viridis").with_extremes(bad="#bbbbbb")
    annotate = len(xs) <= 16 and len(ys) <= 16
    mesh = None
    axes = []
    for k, (s, fv, g, bad) in enumerate(panels):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        axes.append(ax)
        mesh = ax.pcolormesh(np.ma.masked_invalid(g), cmap=cmap, norm=norm, shading="flat")
        ax.set_xticks(np.arange(len(xs)) + 0.5, _ticks(xs), fontsize=7)
        ax.set_yticks(np.arange(len(ys)) + 0.5, _ticks(ys), fontsize=7)
        if len(xs) > 12:
            for lab in ax.get_xticklabels()[1::2]:
                lab.set_visible(False)
        ax.set_xlabel(mathtext_safe(x))
        ax.set_ylabel(mathtext_safe(y))
        title = s if fv is None else f"{s}, {facet} = {format_value(fv)}"
        ax.set_title(mathtext_safe(title))
        clean = np.where((bad == 0) & np.isfinite(g), g, np.nan)
        best = np.unravel_index(np.nanargmin(clean), g.shape) if np.isfinite(clean).any() else None
        for i in range(len(ys)):
            for j in range(len(xs)):
                if 0 < bad[i, j] and np.isfinite(g[i, j]):
                    ax.plot(j + 0.5, i + 0.5, marker="x", color="red", markersize=7)
                elif annotate and np.isfinite(g[i, j]):
                    rgba = cmap(norm(g[i, j]))
                    lum = 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2]
                    ax.text(j + 0.5, i + 0.5, format_value(g[i, j]), ha="center", va="center",
                            fontsize=5 if len(xs) > 10 else 6,
                            color="black" if lum > 0.5 else "white")  # fmt: skip
        if best is not None:
            ax.add_patch(
                matplotlib.patches.Rectangle(
                    (best[1], best[0]), 1, 1, fill=False, edgecolor="red", linewidth=1.5
                )
            )
    if mesh is not None:
        fig.colorbar(mesh, ax=axes, label=mathtext_safe(f"mean {metric}"))
    fig.suptitle(
        f"{mathtext_safe(metric + _at_text(at))}: mean over samples and vessels\n(diverged "
        "runs and lost vessels left out)  grey: no value\nred box: lowest among cells with "
        "no diverged run and no lost vessel;  x: some runs diverged or vessels were lost",
        fontsize=9,
    )
    return fig


LINE_STYLES = ("-", "--", "-.", ":")
MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def line_figure(
    df, x: str, metric: str, schemes: Sequence[str] | None = None,
    at: Mapping[str, object] | None = None,
) -> Figure:  # fmt: skip
    """``metric`` over one grid parameter ``x``: the median per scheme with quantile bands.

    The bands span the 25th-75th and 5th-95th percentiles over the samples and
    vessels of each value of ``x`` (diverged runs and lost vessels left out);
    each scheme has its own colour, line style and marker; a red ring marks a
    value where some runs diverged or vessels were lost. ``at`` ({parameter:
    value}) names the values the rows were taken at, in the title.
    """
    with figure_text():  # no LaTeX, whatever the user's matplotlibrc says
        return _line_figure(df, x, metric, schemes, at)


def _line_figure(df, x, metric, schemes, at) -> Figure:
    schemes = list(schemes or dict.fromkeys(df["scheme"]))
    colours = _colours(schemes)
    xs = _positions(df[x])
    numeric = _numeric(xs)
    stats = summarize(df, [metric], grid=[x])
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    shown = []
    for k, s in enumerate(schemes):
        st = stats[stats["scheme"] == s].set_index(x).reindex(xs)
        pos = np.asarray(xs, dtype=float) if numeric else np.arange(len(xs), dtype=float)
        c = colours[s]
        ax.fill_between(pos, st["p5"].to_numpy(float), st["p95"].to_numpy(float), color=c,
                        alpha=0.15, linewidth=0)  # fmt: skip
        ax.fill_between(pos, st["p25"].to_numpy(float), st["p75"].to_numpy(float), color=c,
                        alpha=0.35, linewidth=0)  # fmt: skip
        med = st["median"].to_numpy(float)
        ax.plot(pos, med, color=c, linestyle=LINE_STYLES[k % len(LINE_STYLES)],
                marker=MARKERS[k % len(MARKERS)], markersize=4, label=mathtext_safe(s))  # fmt: skip
        lost = st["lost_rate"].fillna(0).to_numpy(float)
        flagged = (st["divergence_rate"].fillna(0).to_numpy(float) > 0) | (lost > 0)
        if flagged.any():
            ax.plot(pos[flagged], med[flagged], linestyle="none", marker="o", markersize=9,
                    markerfacecolor="none", markeredgecolor="red")  # fmt: skip
        shown.append(med)
    if not numeric:
        ax.set_xticks(np.arange(len(xs)), _ticks(xs), fontsize=8)
    elif _log_wanted(np.asarray(xs, dtype=float)):  # a log-spaced grid (e.g. gains 1-1000)
        ax.set_xscale("log")
    vals = stats[["p5", "p95"]].to_numpy(float).ravel()
    if _log_wanted(vals):
        ax.set_yscale("log")
    ax.set_xlabel(mathtext_safe(x))
    ax.set_ylabel(mathtext_safe(metric))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(
        f"{mathtext_safe(metric + _at_text(at))}: median, 25th-75th and 5th-95th percentile "
        "bands\n"
        "over samples and vessels; red ring: some runs diverged or vessels were lost",
        fontsize=9,
    )
    return fig


def write_figures(
    df, manifest: dict, folder: str | Path, metrics: Sequence[str], plan: FigurePlan | None = None
) -> list[Path]:
    """Write ``distributions.png`` and, as ``plan`` says (default :func:`plan_figures`),
    ``heatmap-<metric>.png`` or, for one varying grid parameter, ``line-<metric>.png``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    schemes = [s for s in manifest.get("schemes", []) if s in set(df["scheme"])] or None
    plan = plan or plan_figures(df, manifest)
    out = []
    fig = distribution_figure(df, list(metrics), schemes)
    path = folder / "distributions.png"
    with figure_text():  # tick labels are made when drawn
        fig.savefig(path, dpi=110)
    out.append(path)
    sub = select_at(df, plan.at) if plan.at else df
    for m in metrics:
        if plan.heatmap is not None:
            h = plan.heatmap
            fig = heatmap_figure(sub, h.x, h.y, m, schemes, h.facet, plan.at)
            path = f"heatmap-{m}.png"
        elif plan.line is not None:
            fig, path = line_figure(sub, plan.line, m, schemes, plan.at), f"line-{m}.png"
        else:
            break
        with figure_text():
            fig.savefig(folder / path, dpi=110)
        out.append(folder / path)
    return out
