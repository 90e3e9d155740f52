"""Figures of a results folder, after Fu et al. 2021, Figures 4-15 (matplotlib, Agg).

:func:`make_figures` builds the figures of a :class:`~shoal.report.results.Results`
(``shoal.report.results.load_results``); :func:`plot_results` writes them as PNG (or
SVG, PDF). Each scheme has one colour, one line style and one marker in every
figure (:func:`scheme_styles`), so the schemes stay apart in greyscale. Runs that
diverged are left out of every plot and named in the figure instead.

The frame is the model's north-east-down frame (:mod:`shoal.guidance.path`): x north, y
east, psi clockwise from north seen from above. Maps are drawn as charts are:
north (x) up, east (y) to the right, equal scale on both axes.

Axes are linear. Where one scheme's peak is more than :data:`ZOOM_RATIO` times
another's, a second column zooms on the small ones. No norm is taken over mixed
units: speed errors (m/s) and yaw-rate errors (rad/s) are separate figures, forces
(N) and moments (N m) separate panels.

=========  ===============================================================
paper      figure here
=========  ===============================================================
Fig. 4     the formation of one scheme along the leader's path, the formation
           drawn every 25 s (``formation_every``)
Fig. 5     the trajectories of every scheme, one panel each, same limits
Fig. 6, 7  y and x position errors per vessel, every scheme
Fig. 8a    translation speed error |(x_dot_e, y_dot_e)| (m/s) per vessel, every scheme
Fig. 8b    yaw-rate error |r_e| (rad/s) per vessel, every scheme (the paper's
           Fig. 8 plots one |v_e| over both)
Fig. 9     surge and sway forces of one scheme, applied and commanded, limits drawn
Fig. 10    yaw torque of one scheme, limits drawn
Fig. 11-13 the compound disturbance theta and its estimate, per vessel and channel
Fig. 14    the norms of theta and theta_hat per vessel: force (N), moment (N m)
Fig. 15    the estimation error per vessel: force (N), moment (N m)
Fig. 16-18 with conditions: sea state, environmental loads, measurements
           (:mod:`shoal.report.sea_figures`)
Fig. 19-21 a fleet that communicates: its graph, its messages, its least
           distances (:mod:`shoal.report.network_figures`); obstacles are drawn on
           Figs. 4 and 5
=========  ===============================================================

Figures 9-15 are of one scheme: SC-ESO if present and not diverged, else the
first scheme that did not diverge (``scheme=`` picks another).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from shoal.report.results import Results, atomic_folder  # noqa: E402
from shoal.usertext import figure_text, mathtext_safe  # noqa: E402

__all__ = [
    "SCHEME_COLOURS",
    "SCHEME_LINESTYLES",
    "SCHEME_MARKERS",
    "ZOOM_RATIO",
    "scheme_colours",
    "scheme_styles",
    "FigureOut",
    "make_figures",
    "plot_results",
    "figure_png",
    "main_scheme",
    "leader_track",
    "FORMATS",
]

SCHEME_COLOURS = {"SC-ESO": "#1f77b4", "ESO": "#ff7f0e", "HGO": "#2ca02c", "none": "#d62728"}
"""The paper's schemes' colours (blue, orange, green, red)."""
SCHEME_LINESTYLES = {"SC-ESO": "-", "ESO": "--", "HGO": "-.", "none": ":"}
"""The paper's schemes' line styles (solid, dashed, dash-dot, dotted)."""
SCHEME_MARKERS = {"SC-ESO": "o", "ESO": "s", "HGO": "^", "none": "x"}
"""The paper's schemes' markers (circle, square, triangle, cross)."""
_OTHER_COLOURS = (
    "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f",
    "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#000000",
)  # fmt: skip
_OTHER_STYLES = ((0, (5, 1, 1, 1)), (0, (1, 1)), (0, (8, 2)), (0, (3, 1, 1, 1, 1, 1)), "-", "--")
_OTHER_MARKERS = ("D", "v", "P", "*", "<", ">", "h", "p", "X", "d", "+", "1")
_VESSEL_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d")
FORMATS = ("png", "svg", "pdf")
ZOOM_RATIO = 20.0
"""Peak ratio between schemes above which an error figure gets a zoom column."""
MARKS_PER_LINE = 12
"""About this many markers on each line (``markevery``), staggered between schemes."""
_LIMIT_STYLE = {"color": "#b22222", "ls": "--", "lw": 1.0}
_EARTH = ("x", "y", "psi")
_EARTH_UNITS = ("N", "N", "N m")
EAST_LABEL = "east y (m)"
NORTH_LABEL = "north x (m)"


def scheme_colours(names: Sequence[str]) -> dict[str, str]:
    """A colour for each scheme: the paper's four fixed, others in order of appearance."""
    return {name: style["color"] for name, style in scheme_styles(names).items()}


def scheme_styles(names: Sequence[str]) -> dict[str, dict]:
    """Colour, line style and marker of each scheme (matplotlib ``plot`` keywords).

    The paper's four schemes have fixed styles; others take, in order of
    appearance, colours and markers from cycles of 12 and line styles from a cycle of
    6: up to 16 schemes differ pairwise in colour and marker.
    """
    out, k = {}, 0
    for name in names:
        if name in SCHEME_COLOURS:
            out[name] = {
                "color": SCHEME_COLOURS[name],
                "ls": SCHEME_LINESTYLES[name],
                "marker": SCHEME_MARKERS[name],
            }
        else:
            out[name] = {
                "color": _OTHER_COLOURS[k % len(_OTHER_COLOURS)],
                "ls": _OTHER_STYLES[k % len(_OTHER_STYLES)],
                "marker": _OTHER_MARKERS[k % len(_OTHER_MARKERS)],
            }
            k += 1
    return out


def _scheme_line(ax, x, y, name: str, style: dict, k: int, n: int, **kw):
    """Plot one line of scheme ``name`` in its style (the line's gid is "scheme:NAME").

    Markers come every ~1/MARKS_PER_LINE of the line, shifted between lines (``k``
    of ``n``) so that the schemes' markers do not sit on each other.
    """
    step = max(1, len(x) // MARKS_PER_LINE)
    (line,) = ax.plot(
        x,
        y,
        color=style["color"],
        ls=style["ls"],
        marker=style["marker"],
        markevery=(int(step * k / max(n, 1)) % step, step),
        ms=kw.pop("ms", 5),
        mfc="none" if style["marker"] not in ("x", "+", "1") else style["color"],
        mew=1.0,
        lw=kw.pop("lw", 1.2),
        gid=f"scheme:{name}",
        **kw,
    )
    return line


@dataclass
class FigureOut:
    """One figure: its paper number, file stem, title and the matplotlib figure."""

    number: str
    stem: str
    title: str
    caption: str
    figure: Figure


def _ok_schemes(results: Results) -> list[str]:
    ds = results.dataset
    div = dict(zip(ds.scheme.values.tolist(), ds["diverged"].values.tolist(), strict=True))
    return [s for s in ds.scheme.values.tolist() if not div[s]]


def main_scheme(results: Results, scheme: str | None = None) -> str | None:
    """The scheme of the single-scheme figures (4, 9-15)."""
    names = results.dataset.scheme.values.tolist()
    ok = _ok_schemes(results)
    if scheme is not None:
        if scheme not in names:
            raise ValueError(f"no scheme {scheme!r} in these results; expected one of {names}")
        return scheme
    if "SC-ESO" in ok:
        return "SC-ESO"
    return ok[0] if ok else None


def leader_track(results: Results) -> np.ndarray | None:
    """The leader's (x, y) at the record times, from the resolved scenario in provenance."""
    from shoal.guidance.path import Arc, Line
    from shoal.guidance.path import Path as LeaderPath

    spec = (results.provenance.get("scenario") or {}).get("path")
    if not spec:
        return None
    segs = []
    for s in spec["segments"]:
        if "line" in s:
            segs.append(Line(s["line"]["length"]))
        else:
            segs.append(Arc(s["arc"]["radius"], s["arc"]["angle"]))
    path = LeaderPath(tuple(spec["start"]), tuple(segs), spec["speed"])
    eta, _, _ = path.evaluate(results.dataset.time.values)
    return eta[:, :2]


def _var(results: Results, name: str, scheme: str) -> np.ndarray:
    """(time, vessel, 3) values of a channel for one scheme."""
    return np.asarray(results.dataset[name].sel(scheme=scheme).values)


def _divergence_note(results: Results, skipped: list[str]) -> str:
    if not skipped:
        return ""
    msgs = results.diverged()
    parts = []
    for s in skipped:
        m = msgs.get(s, "")
        t = m.split(" at t = ")[1].split(" s")[0] if " at t = " in m else "?"
        parts.append(f"{s} diverged at t = {t} s")
    return "Not plotted: " + "; ".join(parts) + "."


def _finish(fig: Figure, title: str, note: str = "") -> None:
    fig.suptitle(mathtext_safe(title + (f"\n{note}" if note else "")), fontsize=11)


def _top_legend(fig: Figure, ax, handles=None, labels=None) -> None:
    """One legend for the figure, below the panels (from ``ax``'s lines, or those given).

    Give ``handles`` and ``labels`` for labels made of user text: matplotlib
    leaves out of ``get_legend_handles_labels`` every label that starts with "_".
    """
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(
            handles,
            labels,
            loc="outside lower center",
            ncol=min(len(handles), 5),
            fontsize=8,
            frameon=False,
        )


def _peak(a: np.ndarray) -> float:
    a = np.abs(np.asarray(a, dtype=float))
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else 0.0


def _small_schemes(peaks: dict[str, float]) -> list[str]:
    """The schemes dwarfed by the largest: peak at most 1/ZOOM_RATIO of it (none if one)."""
    top = max(peaks.values(), default=0.0)
    return [s for s, p in peaks.items() if top > 0 and p * ZOOM_RATIO < top]


def _limits(*arrays: np.ndarray, pad: float = 0.05) -> tuple[float, float]:
    """(lo, hi) around the finite values of ``arrays``, padded by ``pad`` of the span."""
    vals = np.concatenate([np.ravel(np.asarray(a, dtype=float)) for a in arrays])
    vals = vals[np.isfinite(vals)]
    if not vals.size:
        return -1.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    span = max(hi - lo, 1e-9)
    return lo - pad * span, hi + pad * span


# ---------------------------------------------------------------------------
# The figures
# ---------------------------------------------------------------------------


def _chart(ax) -> None:
    """A map panel: east to the right, north up, one metre the same on both axes."""
    ax.set_xlabel(EAST_LABEL)
    ax.set_ylabel(NORTH_LABEL)
    ax.grid(alpha=0.3)


def _fig_formation(results: Results, scheme: str, every: float) -> FigureOut:
    t = results.dataset.time.values
    eta = _var(results, "eta", scheme)
    n_v = eta.shape[1]
    fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
    lead = leader_track(results)
    # plot(east, north): the NED frame drawn as a chart, north up
    if lead is not None:
        ax.plot(lead[:, 1], lead[:, 0], "k--", lw=1.2, label="virtual leader")
    for v in range(n_v):
        c = _VESSEL_COLOURS[v % len(_VESSEL_COLOURS)]
        ax.plot(eta[:, v, 1], eta[:, v, 0], color=c, lw=1.4, label=f"vessel {v + 1}")
        ax.plot(eta[0, v, 1], eta[0, v, 0], "o", color=c, ms=5, mfc="none")
    times = np.arange(0.0, t[-1] + 1e-9, every) if every > 0 else np.array([])
    for k, tk in enumerate(times):
        i = int(np.argmin(np.abs(t - tk)))
        pts = eta[i, :, 1::-1]  # (east, north) of each vessel
        if n_v > 2:
            order = _polygon_order(pts)
            poly = np.vstack([pts[order], pts[order[:1]]])
        else:
            poly = pts
        ax.plot(
            poly[:, 0],
            poly[:, 1],
            ":",
            color="#e75480",
            lw=1.3,
            label=f"formation every {every:g} s" if k == 0 else None,
        )
        for v in range(n_v):
            ax.plot(pts[v, 0], pts[v, 1], "D", color=_VESSEL_COLOURS[v % 7], ms=5)
        top = pts[int(np.argmax(pts[:, 1]))]  # the northernmost vessel
        ax.annotate(
            f"{t[i]:.0f} s",
            top,
            xytext=(0, 7),
            textcoords="offset points",
            fontsize=7,
            color="#c2185b",
            ha="center",
            va="bottom",
        )
    from shoal.report.network_figures import draw_obstacles

    draw_obstacles(ax, results, scheme)
    _chart(ax)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8, loc="best")
    title = f"Formation trajectories ({scheme}); rhombi every {every:g} s"
    _finish(fig, title)
    return FigureOut(
        "4",
        "fig04_formation",
        title,
        f"Fig. 4: the followers of the {scheme} scheme along the virtual leader's "
        f"path (black dashes), north up; circles mark the start, the dotted polygon joins the "
        f"vessels every {every:g} s.",
        fig,
    )


def _polygon_order(pts: np.ndarray) -> np.ndarray:
    c = pts.mean(axis=0)
    return np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))


def _fig_compare(results: Results, styles) -> FigureOut:
    names = results.dataset.scheme.values.tolist()
    ok = set(_ok_schemes(results))
    n = len(names)
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    lead = leader_track(results)
    # one set of limits for every panel, so the panels compare at a glance
    tracks = [_var(results, "eta", s)[:, :, :2] for s in names if s in ok]
    if lead is not None:
        tracks.append(lead[:, None, :])
    from shoal.report.network_figures import draw_obstacles, obstacles_of

    for s in names:  # the obstacles inside the limits, their safety rings included
        obs, safety = obstacles_of(results, s)
        reach = obs[:, 2] + (safety if np.isfinite(safety) else 0.0)
        for sign in (-1, 1):
            tracks.append(np.stack([obs[:, 0] + sign * reach, obs[:, 1] + sign * reach], -1))
    east = _limits(*[a[..., 1] for a in tracks]) if tracks else (-1.0, 1.0)
    north = _limits(*[a[..., 0] for a in tracks]) if tracks else (-1.0, 1.0)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(5.2 * cols, 4.2 * rows),
        layout="constrained",
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    handles, labels = [], []
    for k, name in enumerate(names):
        ax = axes.flat[k]
        st = styles[name]
        if lead is not None:
            (h,) = ax.plot(lead[:, 1], lead[:, 0], color="k", ls=(0, (2, 2)), lw=0.8)
            if k == 0:
                handles.append(h)
                labels.append("virtual leader")
        for h in draw_obstacles(ax, results, name, label=k == 0):
            if k == 0:
                handles.append(h)
                labels.append(h.get_label())
        if name not in ok:
            ax.text(
                0.5,
                0.5,
                mathtext_safe(f"{name}: diverged\n(not plotted)"),
                transform=ax.transAxes,
                ha="center",
                va="center",
                color="#b22222",
            )
        else:
            eta = _var(results, "eta", name)
            for v in range(eta.shape[1]):
                _scheme_line(ax, eta[:, v, 1], eta[:, v, 0], name, st, v, eta.shape[1])
                for i, where in ((0, "start"), (-1, "end")):
                    ax.annotate(
                        f"{v + 1}",
                        (eta[i, v, 1], eta[i, v, 0]),
                        xytext=(3, 3),
                        textcoords="offset points",
                        fontsize=7,
                        color=st["color"],
                        gid=f"vessel {v + 1} {where}",
                    )
        ax.set_title(mathtext_safe(name), color=st["color"], fontsize=10, fontweight="bold")
        _chart(ax)
        ax.set_xlim(*east)
        ax.set_ylim(*north)
        ax.set_aspect("equal", adjustable="box")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    _top_legend(fig, axes.flat[0], handles, labels)
    title = "Trajectories of every scheme, north up (numbers: vessel at start and end)"
    _finish(fig, title, _divergence_note(results, [s for s in names if s not in ok]))
    return FigureOut(
        "5",
        "fig05_schemes",
        title,
        "Fig. 5: each scheme's followers against the leader's path, one panel per scheme "
        "(its colour, line style and marker; the number at each end of a track is the "
        "vessel's), all panels at the same scale and limits, north up.",
        fig,
    )


_ERRORS = {
    # what: (symbol, unit, description, caption)
    "y": ("y_e", "m", "east position error", "Fig. 6: y_e = y - y_d of each vessel (east, m)."),
    "x": ("x_e", "m", "north position error", "Fig. 7: x_e = x - x_d of each vessel (north, m)."),
    "speed": (
        "|(x_dot_e, y_dot_e)|",
        "m/s",
        "translation speed error",
        "Fig. 8a: the translation speed error |(x_dot_e, y_dot_e)| of each vessel (m/s), the "
        "first two components of v_e = eta_dot - v_d (Eq. 15); its norm is the same in the "
        "body frame, sqrt(u_e^2 + v_e^2).",
    ),
    "yaw": (
        "|r_e|",
        "rad/s",
        "yaw-rate error",
        "Fig. 8b: the yaw-rate error |r_e| of each vessel (rad/s), the third component of v_e. "
        "The paper's Fig. 8 shows one |v_e| over all three components, a norm over m/s and "
        "rad/s; here they are apart.",
    ),
}


def _error_signal(results: Results, name: str, what: str) -> np.ndarray:
    """(time, vessel) values of one error signal of one scheme."""
    if what in ("x", "y"):
        return _var(results, "eta_e", name)[:, :, "xy".index(what)]
    ve = _var(results, "v_e", name)
    if what == "speed":
        return np.hypot(ve[:, :, 0], ve[:, :, 1])
    return np.abs(ve[:, :, 2])


def _fig_errors(results, styles, number, stem, what) -> FigureOut:
    t = results.dataset.time.values
    names = results.dataset.scheme.values.tolist()
    ok = _ok_schemes(results)
    n_v = results.dataset.sizes["vessel"]
    symbol, unit, desc, caption = _ERRORS[what]
    signals = {name: _error_signal(results, name, what) for name in ok}
    small = _small_schemes({name: _peak(y) for name, y in signals.items()})
    cols = 2 if small else 1
    fig, axes = plt.subplots(
        n_v,
        cols,
        figsize=(8 if cols == 1 else 11, 1.9 * n_v + 1.1),
        sharex=True,
        sharey="col",  # the vessels' panels compare: one y range per column
        layout="constrained",
        squeeze=False,
    )
    handles = []
    for v in range(n_v):
        for c in range(cols):
            ax = axes[v, c]
            shown = ok if c == 0 else small
            for name in shown:
                line = _scheme_line(
                    ax, t, signals[name][:, v], name, styles[name], ok.index(name), len(ok), lw=1.1
                )
                line.set_label(mathtext_safe(name))
                if v == 0 and c == 0:
                    handles.append(line)
            ax.axhline(0, color="k", lw=0.5)
            ax.grid(alpha=0.3)
            if what in ("x", "y"):
                ax.set_ylabel(f"{symbol}{v + 1} ({unit})", fontsize=9)
            else:
                ax.set_ylabel(f"vessel {v + 1} ({unit})", fontsize=9)
        if small:
            lo, hi = _limits(*[signals[s] for s in small], pad=0.08)
            axes[v, 1].set_ylim(lo, hi)
    if small:
        axes[0, 1].set_title(mathtext_safe("zoom: " + ", ".join(small)), fontsize=9, loc="left")
    axes[0, 0].set_title(symbol + (": all schemes" if small else ""), fontsize=9, loc="left")
    _top_legend(fig, axes[0, 0], handles, [h.get_label() for h in handles])
    for c in range(cols):
        axes[-1, c].set_xlabel("time (s)")
    title = f"{desc.capitalize()} of each vessel, every scheme"
    _finish(fig, title, _divergence_note(results, [s for s in names if s not in ok]))
    caption += (
        f" Linear axes; where one scheme's peak is more than {ZOOM_RATIO:g} times another's, "
        "the right-hand column shows the small ones alone on their own scale."
    )
    return FigureOut(number, stem, title, caption, fig)


def _fig_forces(results, scheme, colour, channels, number, stem) -> FigureOut:
    t = results.dataset.time.values
    tau = _var(results, "tau", scheme)
    tau_c = _var(results, "tau_c", scheme)
    tmax = np.asarray(results.dataset["tau_max"].sel(scheme=scheme).values)
    tmin = np.asarray(results.dataset["tau_min"].sel(scheme=scheme).values)
    n_v = tau.shape[1]
    names = {
        0: ("surge force", "tau_u", "N"),
        1: ("sway force", "tau_v", "N"),
        2: ("yaw torque", "tau_r", "N m"),
    }
    fig, axes = plt.subplots(
        n_v,
        len(channels),
        figsize=(4.6 * len(channels), 1.9 * n_v + 0.9),
        sharex=True,
        layout="constrained",
        squeeze=False,
    )
    for v in range(n_v):
        for k, ch in enumerate(channels):
            ax = axes[v, k]
            what, sym, unit = names[ch]
            ax.plot(t, tau_c[:, v, ch], color="0.6", lw=0.8, label="commanded tau_c")
            ax.plot(t, tau[:, v, ch], color=colour, lw=1.1, label="applied tau")
            ax.axhline(tmax[v, ch], **_LIMIT_STYLE, label="limit")
            ax.axhline(tmin[v, ch], **_LIMIT_STYLE)
            span = max(abs(tmax[v, ch]), abs(tmin[v, ch]))
            ax.set_ylim(-1.3 * span, 1.3 * span)
            ax.set_ylabel(f"{sym},{v + 1} ({unit})", fontsize=9)
            ax.grid(alpha=0.3)
            if v == 0:
                ax.set_title(what, fontsize=10)
    _top_legend(fig, axes[0, 0])
    for k in range(len(channels)):
        axes[-1, k].set_xlabel("time (s)")
    title = f"{' and '.join(names[c][0] for c in channels).capitalize()} of each vessel ({scheme})"
    _finish(fig, title)
    caption = (
        f"Fig. {number}: applied (colour) and commanded (grey) "
        f"{' and '.join(names[c][0] for c in channels)} of the {scheme} scheme; the dashed red "
        "lines are the actuator limits (the axes stop at 1.3 times the limit)."
    )
    return FigureOut(number, stem, title, caption, fig)


def _fig_disturbance(results, scheme, colour, v) -> FigureOut:
    t = results.dataset.time.values
    th = _var(results, "theta", scheme)[:, v]
    thh = _var(results, "theta_hat", scheme)[:, v]
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.6), sharex=True, layout="constrained")
    for j in range(3):
        ax = axes[j]
        ax.plot(t, th[:, j], color="k", lw=1.0, label="true theta")
        est = mathtext_safe(f"estimate ({scheme})")
        ax.plot(t, thh[:, j], color=colour, lw=1.0, ls="--", label=est)
        lo, hi = np.nanpercentile(th[:, j], [0.5, 99.5])
        pad = 0.25 * max(hi - lo, 1e-3)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"theta_{_EARTH[j]} ({_EARTH_UNITS[j]})", fontsize=9)
        ax.grid(alpha=0.3)
    _top_legend(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    number = str(11 + v) if v < 3 else f"11-13 (vessel {v + 1})"
    title = f"Compound disturbance of vessel {v + 1} and its estimate ({scheme})"
    _finish(fig, title)
    caption = (
        f"Fig. {number}: the earth-frame compound disturbance theta of vessel {v + 1} (Eq. 3; "
        "the paper labels its components surge, sway and yaw) against the observer's estimate. "
        "The axes show the true signal's 0.5-99.5 percentile range."
    )
    return FigureOut(number, f"fig{11 + min(v, 2)}_disturbance_vessel{v + 1}", title, caption, fig)


_PARTS = ((slice(0, 2), "force", "N"), (slice(2, 3), "moment", "N m"))
"""theta's force part (x, y; N) and moment part (psi; N m): never one norm over both."""


def _fig_norms(results, scheme, colour) -> FigureOut:
    t = results.dataset.time.values
    th = _var(results, "theta", scheme)
    thh = _var(results, "theta_hat", scheme)
    n_v = th.shape[1]
    fig, axes = plt.subplots(
        n_v, 2, figsize=(11, 1.9 * n_v + 0.9), sharex=True, sharey="col",
        layout="constrained", squeeze=False,
    )  # fmt: skip
    for c, (part, what, unit) in enumerate(_PARTS):
        top = 0.0
        for v in range(n_v):
            ax = axes[v, c]
            a = np.linalg.norm(th[:, v, part], axis=1)
            b = np.linalg.norm(thh[:, v, part], axis=1)
            ax.plot(t, a, color="k", lw=1.0, label="true")
            ax.plot(
                t, b, color=colour, lw=1.0, ls="--", label=mathtext_safe(f"estimate ({scheme})")
            )
            top = max(top, 1.25 * float(np.nanpercentile(a, 99.5)) + 1e-6)
            ax.set_ylabel(f"vessel {v + 1} ({unit})", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0, c].set_ylim(0, top)  # shared down the column
        sym = "|(theta_x, theta_y)|" if c == 0 else "|theta_psi|"
        axes[0, c].set_title(f"{what} {sym} ({unit})", fontsize=10)
    _top_legend(fig, axes[0, 0])
    for c in range(2):
        axes[-1, c].set_xlabel("time (s)")
    title = f"Compound-disturbance norms, true and estimated ({scheme})"
    _finish(fig, title)
    return FigureOut(
        "14",
        "fig14_disturbance_norms",
        title,
        "Fig. 14: the compound disturbance theta and its estimate per vessel: the force part "
        "|(theta_x, theta_y)| in N (left) and the moment |theta_psi| in N m (right), apart "
        "because a norm over N and N m has no unit.",
        fig,
    )


def _fig_est_errors(results, scheme, colour) -> FigureOut:
    t = results.dataset.time.values
    err = _var(results, "theta_hat", scheme) - _var(results, "theta", scheme)
    n_v = err.shape[1]
    prov = (results.provenance.get("scenario") or {}).get("options") or {}
    thr = prov.get("estimation_threshold", 0.02)
    transient = prov.get("transient", 100.0)
    fig, axes = plt.subplots(
        n_v, 2, figsize=(11, 1.9 * n_v + 0.9), sharex=True, sharey=True,
        layout="constrained", squeeze=False,
    )  # fmt: skip
    for c, (part, what, unit) in enumerate(_PARTS):
        for v in range(n_v):
            ax = axes[v, c]
            e = np.linalg.norm(err[:, v, part], axis=1)
            ax.semilogy(t, np.maximum(e, 1e-6), color=colour, lw=0.9, label="estimation error")
            ax.axhline(thr, **_LIMIT_STYLE, label=f"{thr:g} (the paper's bound)")
            ax.axvspan(
                0,
                min(transient, t[-1]),
                color="0.9",
                zorder=0,
                label=f"transient (< {transient:g} s)" if v == 0 and c == 0 else None,
            )
            after = t >= transient
            if after.any():
                frac = float(np.mean(e[after] < thr))
                ax.text(
                    0.99,
                    0.92,
                    f"after {transient:g} s: {100 * frac:.0f}% of the time < {thr:g} {unit}",
                    transform=ax.transAxes,
                    ha="right",
                    va="top",
                    fontsize=8,
                )
            ax.set_ylabel(f"vessel {v + 1} ({unit})", fontsize=9)
            ax.grid(alpha=0.3, which="both")
        sym = "|(e_x, e_y)|" if c == 0 else "|e_psi|"
        axes[0, c].set_title(f"{what} {sym} ({unit})", fontsize=10)
    _top_legend(fig, axes[0, 0])
    for c in range(2):
        axes[-1, c].set_xlabel("time (s)")
    title = f"Estimation error of the compound disturbance ({scheme}), log scale"
    _finish(fig, title)
    return FigureOut(
        "15",
        "fig15_estimation_errors",
        title,
        f"Fig. 15: the estimation error e = theta_hat - theta per vessel on a log axis: its "
        f"force part |(e_x, e_y)| in N (left) and moment |e_psi| in N m (right), against the "
        f"paper's {thr:g} (its text: 'most of the estimation error does not exceed 0.02').",
        fig,
    )


def make_figures(
    results: Results, scheme: str | None = None, formation_every: float = 25.0
) -> Iterator[FigureOut]:
    """The figures of ``results``, in the paper's order (each closed by its consumer)."""
    if results.dataset is None or results.dataset.sizes.get("time", 0) == 0:
        raise ValueError(
            f"{results.folder}: no time series recorded (record_interval = 0); run again "
            "with a record interval above 0 to plot"
        )
    names = results.dataset.scheme.values.tolist()
    styles = scheme_styles(names)
    colours = {name: st["color"] for name, st in styles.items()}
    main = main_scheme(results, scheme)
    ok = _ok_schemes(results)
    builds = []  # made one at a time, so that only one figure is open per step
    if main is not None and main in ok:
        builds.append(lambda: _fig_formation(results, main, formation_every))
    builds.append(lambda: _fig_compare(results, styles))
    if ok:
        for number, stem, what in (("6", "fig06_y_errors", "y"), ("7", "fig07_x_errors", "x"),
                                   ("8a", "fig08_speed_errors", "speed"),
                                   ("8b", "fig08_yaw_rate_errors", "yaw")):  # fmt: skip
            builds.append(lambda a=(number, stem, what): _fig_errors(results, styles, *a))
    if main is not None and main in ok:
        c = colours[main]
        builds.append(lambda: _fig_forces(results, main, c, (0, 1), "9", "fig09_surge_sway_forces"))
        builds.append(lambda: _fig_forces(results, main, c, (2,), "10", "fig10_yaw_torque"))
        for v in range(results.dataset.sizes["vessel"]):
            builds.append(lambda v=v: _fig_disturbance(results, main, c, v))
        builds.append(lambda: _fig_norms(results, main, c))
        builds.append(lambda: _fig_est_errors(results, main, c))
        from shoal.report.sea_figures import has_conditions, sea_figures

        if has_conditions(results):
            builds.extend(sea_figures(results, main))
    if ok:
        from shoal.report.network_figures import network_figures

        builds.extend(network_figures(results, main))
    for build in builds:
        with figure_text():  # no LaTeX, whatever the user's matplotlibrc says
            fo = build()
        yield fo


def figure_png(fig: Figure, dpi: int = 110) -> bytes:
    """The figure as PNG bytes."""
    buf = io.BytesIO()
    with figure_text():  # tick labels are made when drawn
        fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def plot_results(
    results: Results,
    folder: str | os.PathLike | None = None,
    formats: Sequence[str] = ("png",),
    dpi: int = 120,
    scheme: str | None = None,
    formation_every: float = 25.0,
) -> list[Path]:
    """Write every figure of ``results`` to ``folder`` (default ``RESULTS/figures``).

    The folder is written whole or not at all (a temporary sibling, renamed).
    Returns the files written.
    """
    formats = [f.lower().lstrip(".") for f in formats]
    for f in formats:
        if f not in FORMATS:
            raise ValueError(f"unknown figure format {f!r}; expected one of {', '.join(FORMATS)}")
    folder = Path(folder) if folder is not None else results.folder / "figures"
    written = []
    with atomic_folder(folder, "figures", "shoal plot") as tmp:
        for fo in make_figures(results, scheme, formation_every):
            try:
                for f in formats:
                    with figure_text():  # tick labels are made when drawn
                        fo.figure.savefig(tmp / f"{fo.stem}.{f}", format=f, dpi=dpi)
                    written.append(folder / f"{fo.stem}.{f}")
            finally:
                plt.close(fo.figure)
    return written
