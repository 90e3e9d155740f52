"""Figures of a sweep's results (matplotlib, Agg): distributions and gain heatmaps.

:func:`distribution_figure` draws, per metric, one box per scheme over every
run and vessel that did not diverge (log scale where the values span more than
two decades), and names how many runs of each scheme diverged.
:func:`heatmap_figure` draws a metric over two grid parameters (the mean over
the samples and vessels of each grid point), one panel per scheme; a cell where
some run diverged is marked with a cross, and one where all did is left grey.
:func:`write_figures` writes both kinds for a results folder.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from .usertext import figure_text, mathtext_safe  # noqa: E402

__all__ = ["distribution_figure", "heatmap_figure", "heatmap_axes", "write_figures"]

_FALLBACK = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")


def _colours(schemes: Sequence[str]) -> dict[str, str]:
    try:  # the colours of shoal's other figures, where that module offers them
        from .plots import scheme_colours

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
    labels = []
    for s in schemes:
        d = int(div.loc[s, "sum"]) if s in div.index else 0
        labels.append(mathtext_safe(f"{s}\n({d} div.)" if d else s))
    for k, m in enumerate(metrics):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        data = []
        for s in schemes:
            x = df.loc[df["scheme"] == s, m].to_numpy(dtype=float)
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
            if len(data[i]) < rows:  # diverged, or no value (e.g. never in formation)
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


def heatmap_axes(manifest: dict, df) -> tuple[str, str] | None:
    """The two grid parameters a heatmap is drawn over (the first two numeric ones), or None."""
    types = manifest.get("columns", {})
    grid = [
        g
        for g in manifest.get("grid", [])
        if types.get(g) in ("float64", "int64") and g in df.columns and df[g].nunique() > 1
    ]
    return (grid[0], grid[1]) if len(grid) >= 2 else None


def heatmap_figure(df, x: str, y: str, metric: str, schemes: Sequence[str] | None = None) -> Figure:
    """``metric`` over the grid of ``x`` and ``y``, one panel per scheme (mean over the rest)."""
    with figure_text():  # no LaTeX, whatever the user's matplotlibrc says
        return _heatmap_figure(df, x, y, metric, schemes)


def _heatmap_figure(df, x, y, metric, schemes) -> Figure:
    schemes = list(schemes or dict.fromkeys(df["scheme"]))
    xs = np.sort(df[x].unique())
    ys = np.sort(df[y].unique())
    grids, divs = [], []
    for s in schemes:
        sub = df[df["scheme"] == s]
        mean = sub.groupby([y, x])[metric].mean()  # NaN (diverged) rows are skipped
        rate = sub.drop_duplicates("run").groupby([y, x])["diverged"].mean()
        g = np.full((len(ys), len(xs)), np.nan)
        r = np.zeros((len(ys), len(xs)))
        for (yv, xv), v in mean.items():
            g[np.searchsorted(ys, yv), np.searchsorted(xs, xv)] = v
        for (yv, xv), v in rate.items():
            r[np.searchsorted(ys, yv), np.searchsorted(xs, xv)] = v
        g[r >= 1] = np.nan
        grids.append(g)
        divs.append(r)
    allv = np.concatenate([g.ravel() for g in grids])
    finite = allv[np.isfinite(allv)]
    if finite.size and _log_wanted(finite):
        norm = LogNorm(finite.min(), finite.max())
    elif finite.size:
        norm = Normalize(finite.min(), finite.max())
    else:
        norm = Normalize(0, 1)
    ncol = min(2, len(schemes))
    nrow = math.ceil(len(schemes) / ncol)
    fig = Figure(figsize=(5.6 * ncol + 0.8, 4.6 * nrow), layout="constrained")
    cmap = plt.get_cmap("viridis").with_extremes(bad="#bbbbbb")
    annotate = len(xs) <= 16 and len(ys) <= 16
    mesh = None
    axes = []
    for k, (s, g, r) in enumerate(zip(schemes, grids, divs, strict=True)):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        axes.append(ax)
        mesh = ax.pcolormesh(np.ma.masked_invalid(g), cmap=cmap, norm=norm, shading="flat")
        ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:.3g}" for v in xs], fontsize=7)
        ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:.3g}" for v in ys], fontsize=7)
        if len(xs) > 12:
            for lab in ax.get_xticklabels()[1::2]:
                lab.set_visible(False)
        ax.set_xlabel(mathtext_safe(x))
        ax.set_ylabel(mathtext_safe(y))
        ax.set_title(mathtext_safe(s))
        best = np.unravel_index(np.nanargmin(g), g.shape) if np.isfinite(g).any() else None
        for i in range(len(ys)):
            for j in range(len(xs)):
                if 0 < r[i, j] < 1:
                    ax.plot(j + 0.5, i + 0.5, marker="x", color="red", markersize=7)
                elif annotate and np.isfinite(g[i, j]):
                    rgba = cmap(norm(g[i, j]))
                    lum = 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2]
                    ax.text(j + 0.5, i + 0.5, f"{g[i, j]:.3g}", ha="center", va="center",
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
        f"{mathtext_safe(metric)}: mean over samples and vessels\nred box: lowest;  "
        "x: some runs diverged;  grey: no value (all diverged, or e.g. never in formation)",
        fontsize=9,
    )
    return fig


def write_figures(df, manifest: dict, folder: str | Path, metrics: Sequence[str]) -> list[Path]:
    """Write ``distributions.png`` and, for two grid parameters, ``heatmap-<metric>.png``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    schemes = [s for s in manifest.get("schemes", []) if s in set(df["scheme"])] or None
    out = []
    fig = distribution_figure(df, list(metrics), schemes)
    path = folder / "distributions.png"
    with figure_text():  # tick labels are made when drawn
        fig.savefig(path, dpi=110)
    out.append(path)
    axes = heatmap_axes(manifest, df)
    if axes is not None:
        for m in metrics:
            fig = heatmap_figure(df, axes[0], axes[1], m, schemes)
            path = folder / f"heatmap-{m}.png"
            with figure_text():
                fig.savefig(path, dpi=110)
            out.append(path)
    return out
