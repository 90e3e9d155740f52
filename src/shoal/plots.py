"""Figures of a results folder, after Fu et al. 2021, Figures 4-15 (matplotlib, Agg).

:func:`make_figures` builds the figures of a :class:`~shoal.output.Results`
(``shoal.output.load_results``); :func:`plot_results` writes them as PNG (or
SVG, PDF). One colour per scheme in every figure (:func:`scheme_colours`).
Runs that diverged are left out of every plot and named in the figure instead.

=========  ===============================================================
paper      figure here
=========  ===============================================================
Fig. 4     the formation of one scheme along the leader's path, the formation
           drawn every 25 s (``formation_every``)
Fig. 5     the trajectories of every scheme, one panel each
Fig. 6, 7  y and x position errors per vessel, every scheme
Fig. 8     total velocity error |v_e| per vessel, every scheme
Fig. 9     surge and sway forces of one scheme, applied and commanded, limits drawn
Fig. 10    yaw torque of one scheme, limits drawn
Fig. 11-13 the compound disturbance theta and its estimate, per vessel and channel
Fig. 14    the norms |theta| and |theta_hat| per vessel
Fig. 15    the estimation error |theta_hat - theta| per vessel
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

from .output import Results, atomic_folder  # noqa: E402
from .usertext import figure_text, mathtext_safe  # noqa: E402

__all__ = [
    "SCHEME_COLOURS",
    "scheme_colours",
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
_OTHER_COLOURS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
_VESSEL_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d")
_VESSEL_STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 2)), (0, (8, 2)))
FORMATS = ("png", "svg", "pdf")
_LIMIT_STYLE = {"color": "#b22222", "ls": "--", "lw": 1.0}
_EARTH = ("x", "y", "psi")
_EARTH_UNITS = ("N", "N", "N m")


def scheme_colours(names: Sequence[str]) -> dict[str, str]:
    """A colour for each scheme: the paper's four fixed, others in order of appearance."""
    out, k = {}, 0
    for name in names:
        if name in SCHEME_COLOURS:
            out[name] = SCHEME_COLOURS[name]
        else:
            out[name] = _OTHER_COLOURS[k % len(_OTHER_COLOURS)]
            k += 1
    return out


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
    from .path import Arc, Line
    from .path import Path as LeaderPath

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


def _symlog_if_wide(ax, series: list[np.ndarray], linthresh: float) -> bool:
    """Use a symmetric-log y axis when one series is 20x larger than another."""
    peaks = [np.nanmax(np.abs(s)) for s in series if s.size and np.isfinite(s).any()]
    peaks = [p for p in peaks if p > 0]
    if len(peaks) > 1 and max(peaks) > 20 * min(peaks) and max(peaks) > 10 * linthresh:
        ax.set_yscale("symlog", linthresh=linthresh)
        return True
    return False


# ---------------------------------------------------------------------------
# The figures
# ---------------------------------------------------------------------------


def _fig_formation(results: Results, scheme: str, every: float) -> FigureOut:
    t = results.dataset.time.values
    eta = _var(results, "eta", scheme)
    n_v = eta.shape[1]
    fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
    lead = leader_track(results)
    if lead is not None:
        ax.plot(lead[:, 0], lead[:, 1], "k--", lw=1.2, label="virtual leader")
    for v in range(n_v):
        c = _VESSEL_COLOURS[v % len(_VESSEL_COLOURS)]
        ax.plot(eta[:, v, 0], eta[:, v, 1], color=c, lw=1.4, label=f"vessel {v + 1}")
        ax.plot(eta[0, v, 0], eta[0, v, 1], "o", color=c, ms=5, mfc="none")
    times = np.arange(0.0, t[-1] + 1e-9, every) if every > 0 else np.array([])
    for k, tk in enumerate(times):
        i = int(np.argmin(np.abs(t - tk)))
        pts = eta[i, :, :2]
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
        top = pts[int(np.argmax(pts[:, 1]))]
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
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    title = f"Formation trajectories ({scheme}); rhombi every {every:g} s"
    _finish(fig, title)
    return FigureOut(
        "4",
        "fig04_formation",
        title,
        f"Fig. 4: the followers of the {scheme} scheme along the virtual leader's "
        f"path (black dashes); circles mark the start, the dotted polygon joins the "
        f"vessels every {every:g} s.",
        fig,
    )


def _polygon_order(pts: np.ndarray) -> np.ndarray:
    c = pts.mean(axis=0)
    return np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))


def _fig_compare(results: Results, colours) -> FigureOut:
    names = results.dataset.scheme.values.tolist()
    ok = set(_ok_schemes(results))
    n = len(names)
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(5.2 * cols, 4.2 * rows), layout="constrained", squeeze=False
    )
    lead = leader_track(results)
    for k, name in enumerate(names):
        ax = axes.flat[k]
        if lead is not None:
            ax.plot(lead[:, 0], lead[:, 1], "k--", lw=1.0, label="leader")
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
                ax.plot(
                    eta[:, v, 0],
                    eta[:, v, 1],
                    color=colours[name],
                    lw=1.2,
                    ls=_VESSEL_STYLES[v % len(_VESSEL_STYLES)],
                    label=f"vessel {v + 1}",
                )
                ax.plot(eta[0, v, 0], eta[0, v, 1], "o", color=colours[name], ms=4, mfc="none")
        ax.set_title(mathtext_safe(name), color=colours[name], fontsize=10, fontweight="bold")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    title = "Trajectories of every scheme (line style: vessel)"
    _finish(fig, title, _divergence_note(results, [s for s in names if s not in ok]))
    return FigureOut(
        "5",
        "fig05_schemes",
        title,
        "Fig. 5: each scheme's followers (one panel per scheme, in its colour; "
        "line style per vessel) against the leader's path.",
        fig,
    )


def _fig_errors(results, colours, number, stem, what) -> FigureOut:
    t = results.dataset.time.values
    names = results.dataset.scheme.values.tolist()
    ok = _ok_schemes(results)
    n_v = results.dataset.sizes["vessel"]
    fig, axes = plt.subplots(
        n_v, 1, figsize=(8, 1.9 * n_v + 0.9), sharex=True, layout="constrained", squeeze=False
    )
    label, unit, linthresh = {
        "y": ("y_e", "m", 1.0),
        "x": ("x_e", "m", 1.0),
        "ve": ("|v_e|", "m/s, rad/s", 0.1),
    }[what]
    handles = []
    for v in range(n_v):
        ax = axes[v, 0]
        series = []
        for name in ok:
            if what == "ve":
                ve = _var(results, "v_e", name)[:, v]
                y = np.sqrt(np.sum(ve**2, axis=1))
            else:
                y = _var(results, "eta_e", name)[:, v, "xy".index(what)]
            series.append(y)
            (line,) = ax.plot(t, y, color=colours[name], lw=1.1, label=mathtext_safe(name))
            if v == 0:
                handles.append(line)
        log = _symlog_if_wide(ax, series, linthresh)
        ax.set_ylabel(f"{label}{v + 1} ({unit})" + ("\nsymlog" if log else ""), fontsize=9)
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(alpha=0.3)
    _top_legend(fig, axes[0, 0], handles, [h.get_label() for h in handles])
    axes[-1, 0].set_xlabel("time (s)")
    desc = {"y": "y position error", "x": "x position error", "ve": "total velocity error"}[what]
    title = f"{desc.capitalize()} of each vessel, every scheme"
    _finish(fig, title, _divergence_note(results, [s for s in names if s not in ok]))
    caption = {
        "y": "Fig. 6: y_e = y - y_d of each vessel.",
        "x": "Fig. 7: x_e = x - x_d of each vessel.",
        "ve": "Fig. 8: |v_e| = |eta_dot - v_d| of each vessel (its three components combined).",
    }[what]
    caption += " A symmetric-log axis is used where the schemes differ by more than 20 times."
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


def _fig_norms(results, scheme, colour) -> FigureOut:
    t = results.dataset.time.values
    th = _var(results, "theta", scheme)
    thh = _var(results, "theta_hat", scheme)
    n_v = th.shape[1]
    fig, axes = plt.subplots(
        n_v, 1, figsize=(8, 1.9 * n_v + 0.9), sharex=True, layout="constrained", squeeze=False
    )
    for v in range(n_v):
        ax = axes[v, 0]
        a = np.linalg.norm(th[:, v], axis=1)
        b = np.linalg.norm(thh[:, v], axis=1)
        ax.plot(t, a, color="k", lw=1.0, label="|theta| (true)")
        ax.plot(t, b, color=colour, lw=1.0, ls="--", label=mathtext_safe(f"|theta_hat| ({scheme})"))
        ax.set_ylim(0, 1.25 * np.nanpercentile(a, 99.5) + 1e-6)
        ax.set_ylabel(f"vessel {v + 1}\n(N, N m)", fontsize=9)
        ax.grid(alpha=0.3)
    _top_legend(fig, axes[0, 0])
    axes[-1, 0].set_xlabel("time (s)")
    title = f"Compound-disturbance norms, true and estimated ({scheme})"
    _finish(fig, title)
    return FigureOut(
        "14",
        "fig14_disturbance_norms",
        title,
        "Fig. 14: |theta| (the three components, N and N m, combined) and the norm "
        "of its estimate, per vessel.",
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
        n_v, 1, figsize=(8, 1.9 * n_v + 0.9), sharex=True, layout="constrained", squeeze=False
    )
    for v in range(n_v):
        ax = axes[v, 0]
        e = np.linalg.norm(err[:, v], axis=1)
        ax.semilogy(t, np.maximum(e, 1e-6), color=colour, lw=0.9, label="|theta_hat - theta|")
        ax.axhline(thr, **_LIMIT_STYLE, label=f"{thr:g} (the paper's bound)")
        ax.axvspan(
            0,
            min(transient, t[-1]),
            color="0.9",
            zorder=0,
            label=f"transient (< {transient:g} s)" if v == 0 else None,
        )
        after = t >= transient
        if after.any():
            frac = float(np.mean(e[after] < thr))
            ax.text(
                0.99,
                0.92,
                f"after {transient:g} s: {100 * frac:.0f}% of the time < {thr:g}",
                transform=ax.transAxes,
                ha="right",
                va="top",
                fontsize=8,
            )
        ax.set_ylabel(f"vessel {v + 1}\n(N, N m)", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    _top_legend(fig, axes[0, 0])
    axes[-1, 0].set_xlabel("time (s)")
    title = f"Estimation error of the compound disturbance ({scheme}), log scale"
    _finish(fig, title)
    return FigureOut(
        "15",
        "fig15_estimation_errors",
        title,
        f"Fig. 15: |theta_hat - theta| per vessel on a log axis, against the "
        f"paper's {thr:g} (its text: 'most of the estimation error does not "
        f"exceed 0.02').",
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
    colours = scheme_colours(names)
    main = main_scheme(results, scheme)
    ok = _ok_schemes(results)
    builds = []  # made one at a time, so that only one figure is open per step
    if main is not None and main in ok:
        builds.append(lambda: _fig_formation(results, main, formation_every))
    builds.append(lambda: _fig_compare(results, colours))
    if ok:
        for number, stem, what in (("6", "fig06_y_errors", "y"), ("7", "fig07_x_errors", "x"),
                                   ("8", "fig08_velocity_errors", "ve")):  # fmt: skip
            builds.append(lambda a=(number, stem, what): _fig_errors(results, colours, *a))
    if main is not None and main in ok:
        c = colours[main]
        builds.append(lambda: _fig_forces(results, main, c, (0, 1), "9", "fig09_surge_sway_forces"))
        builds.append(lambda: _fig_forces(results, main, c, (2,), "10", "fig10_yaw_torque"))
        for v in range(results.dataset.sizes["vessel"]):
            builds.append(lambda v=v: _fig_disturbance(results, main, c, v))
        builds.append(lambda: _fig_norms(results, main, c))
        builds.append(lambda: _fig_est_errors(results, main, c))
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
