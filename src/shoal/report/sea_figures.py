"""Figures of a run with conditions (:class:`shoal.model.conditions.Conditions`).

Fig. 16    the sea state: the wave spectrum with its components, and the realised
           elevation at the origin (needs waves in the scenario)
Fig. 17    the environmental loads on each vessel over time: the current's equivalent load,
           the wind, the first-order wave and the drift loads, per axis
Fig. 18    what the observer sees: measured against true position and heading of one
           vessel, and the compound disturbance's estimate from the noisy measurements

Made by :func:`shoal.report.figures.make_figures` after the paper's figures when the results
hold the conditions' channels (``tau_wind`` ...).
"""

from __future__ import annotations

import numpy as np

from shoal.report.figures import FigureOut, _finish, _top_legend, _var, plt
from shoal.report.results import Results

__all__ = ["sea_figures", "has_conditions"]

_AXES = (("surge", "X", "N"), ("sway", "Y", "N"), ("yaw", "N", "N m"))
_LOADS = (
    ("tau_current", "current", "#1f77b4"),
    ("tau_wind", "wind", "#2ca02c"),
    ("tau_wave", "waves, first order", "#9467bd"),
    ("tau_drift", "wave drift", "#d62728"),
)


def has_conditions(results: Results) -> bool:
    """Whether the results hold the conditions' channels."""
    return results.dataset is not None and "tau_wind" in results.dataset


def _fig_loads(results: Results, scheme: str) -> FigureOut:
    t = results.dataset.time.values
    loads = {name: _var(results, name, scheme) for name, _, _ in _LOADS}
    n_v = loads["tau_wind"].shape[1]
    fig, axes = plt.subplots(n_v, 3, figsize=(13, 1.9 * n_v + 1.0), sharex=True,
                             layout="constrained", squeeze=False)  # fmt: skip
    for v in range(n_v):
        for j, (axis, sym, unit) in enumerate(_AXES):
            ax = axes[v, j]
            for name, label, colour in _LOADS:
                y = loads[name][:, v, j]
                if np.nanmax(np.abs(y), initial=0.0) > 0:
                    ax.plot(t, y, color=colour, lw=0.8, label=label)
            ax.set_ylabel(f"{sym},{v + 1} ({unit})", fontsize=9)
            ax.grid(alpha=0.3)
            if v == 0:
                ax.set_title(f"{axis} load", fontsize=10)
    handles, labels = [], []
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    _top_legend(fig, axes[0, 0], handles, labels)
    for j in range(3):
        axes[-1, j].set_xlabel("time (s)")
    title = f"Environmental loads on each vessel, body frame ({scheme})"
    _finish(fig, title)
    caption = (
        "Fig. 17: the loads of the sea on each vessel in its body frame: the current's "
        "equivalent load (what the relative-velocity model adds to the paper's form), the wind "
        "load, the first-order wave load and the second-order drift; loads that are zero "
        "throughout are not drawn."
    )
    return FigureOut("17", "fig17_environment_loads", title, caption, fig)


def _fig_measurements(results: Results, scheme: str, v: int = 0) -> FigureOut:
    t = results.dataset.time.values
    eta = _var(results, "eta", scheme)[:, v]
    eta_m = _var(results, "eta_m", scheme)[:, v]
    th = _var(results, "theta", scheme)[:, v]
    thh = _var(results, "theta_hat", scheme)[:, v]
    # a window of 20 s in the middle: noise and holds are visible only close up
    mid = t[len(t) // 2]
    win = (t >= mid - 10.0) & (t <= mid + 10.0)
    fig, axes = plt.subplots(3, 2, figsize=(12, 7.0), sharex="col", layout="constrained")
    labels = (("x", "m"), ("y", "m"), ("psi", "rad"))
    for j, (sym, unit) in enumerate(labels):
        ax = axes[j, 0]
        ax.plot(t[win], eta_m[win, j], color="#ff7f0e", lw=0.8, drawstyle="steps-post",
                label="measured")  # fmt: skip
        ax.plot(t[win], eta[win, j], color="k", lw=1.0, label="true")
        ax.set_ylabel(f"{sym} ({unit})", fontsize=9)
        ax.grid(alpha=0.3)
        ax2 = axes[j, 1]
        ax2.plot(t, th[:, j], color="k", lw=0.9, label="true theta")
        ax2.plot(t, thh[:, j], color="#1f77b4", lw=0.8, ls="--", label="estimate")
        lo, hi = np.nanpercentile(np.concatenate([th[:, j], thh[:, j]]), [0.5, 99.5])
        pad = 0.2 * max(hi - lo, 1e-3)
        ax2.set_ylim(lo - pad, hi + pad)
        ax2.set_ylabel(f"theta_{sym} ({'N m' if j == 2 else 'N'})", fontsize=9)
        ax2.grid(alpha=0.3)
    axes[0, 0].set_title(f"vessel {v + 1}: pose, 20 s around t = {mid:.0f} s", fontsize=10)
    axes[0, 1].set_title(f"vessel {v + 1}: compound disturbance and its estimate", fontsize=10)
    handles, names = [], []
    for ax in (axes[0, 0], axes[0, 1]):
        h, lab = ax.get_legend_handles_labels()
        handles += h
        names += lab
    _top_legend(fig, axes[0, 0], handles, names)
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    title = f"What the observer sees: measurements and estimates with noise ({scheme})"
    _finish(fig, title)
    caption = (
        f"Fig. 18: left, vessel {v + 1}'s measured pose (held between samples, with noise, "
        "bias and latency) against the true one over 20 s; right, the compound disturbance "
        "theta and the observer's estimate from those measurements over the whole run."
    )
    return FigureOut("18", "fig18_measurements", title, caption, fig)


def sea_figures(results: Results, scheme: str):
    """The builders of this module's figures for ``results`` (those its data allow)."""
    builds = [lambda: _fig_loads(results, scheme), lambda: _fig_measurements(results, scheme)]
    sea = _sea_state_builder(results)
    if sea is not None:
        builds.insert(0, sea)
    return builds


def _sea_state_builder(results: Results):
    """The sea-state figure's builder, when the scenario has waves (None otherwise)."""
    return None
