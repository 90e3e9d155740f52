"""The formation moving along the leader's path, as a GIF (and MP4 where ffmpeg exists).

:func:`animate_results` draws one scheme's followers as hull shapes pointing
along their heading psi, with their wakes, their desired places (hollow
circles) and the virtual leader (black triangle) on its path, north up and
east to the right (the frame of :mod:`shoal.guidance.path`). The GIF is
written with matplotlib's PillowWriter; the MP4 with its FFMpegWriter when an
``ffmpeg`` executable is on the PATH.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from shoal.report.figures import (  # noqa: E402
    _VESSEL_COLOURS,
    EAST_LABEL,
    NORTH_LABEL,
    _ok_schemes,
    leader_track,
    main_scheme,
)
from shoal.report.results import Results  # noqa: E402
from shoal.safety import (  # noqa: E402
    OutputTargetError,
    atomic_file,
    check_output_file,
    write_marker,
)
from shoal.usertext import figure_text, mathtext_safe  # noqa: E402

__all__ = ["animate_results", "hull_outline", "ffmpeg_available", "ANIMATION_FORMATS"]

ANIMATION_FORMATS = ("auto", "gif", "mp4")


def ffmpeg_available() -> bool:
    """Whether an ffmpeg executable is on the PATH (for MP4)."""
    return shutil.which(matplotlib.rcParams["animation.ffmpeg_path"]) is not None or bool(
        shutil.which("ffmpeg")
    )


def hull_outline(x: float, y: float, psi: float, length: float) -> np.ndarray:
    """A boat-shaped polygon (5 corners) of ``length`` at (x, y), bow along heading psi."""
    w = 0.4 * length
    body = np.array(
        [[0.5, 0.0], [0.15, 0.5], [-0.5, 0.42], [-0.5, -0.42], [0.15, -0.5]]
    ) * np.array([length, w])
    c, s = np.cos(psi), np.sin(psi)
    rot = np.array([[c, -s], [s, c]])
    return body @ rot.T + np.array([x, y])


def animate_results(
    results: Results,
    folder: str | os.PathLike | None = None,
    scheme: str | None = None,
    fmt: str = "auto",
    fps: int = 15,
    frames: int = 150,
    dpi: int = 80,
    trail: float = 40.0,
) -> list[Path]:
    """Write ``animation.gif`` (and ``animation.mp4``) of one scheme; return the files.

    Args:
        folder: where to write (default: the results folder).
        scheme: which scheme (default SC-ESO, else the first that did not diverge).
        fmt: "gif", "mp4" (needs ffmpeg) or "auto" (GIF, and MP4 when ffmpeg exists).
        fps, frames, dpi: frames per second, number of frames, resolution.
        trail: length of the wakes drawn (s).
    """
    with figure_text():  # no LaTeX, whatever the user's matplotlibrc says
        return _animate(results, folder, scheme, fmt, fps, frames, dpi, trail)


def _animate(results, folder, scheme, fmt, fps, frames, dpi, trail) -> list[Path]:
    if fmt not in ANIMATION_FORMATS:
        raise ValueError(f"unknown animation format {fmt!r}; expected one of {ANIMATION_FORMATS}")
    if fmt == "mp4" and not ffmpeg_available():
        raise ValueError("MP4 needs an ffmpeg executable on the PATH; none was found (use gif)")
    ds = results.dataset
    if ds is None or ds.sizes.get("time", 0) < 2:
        raise ValueError(f"{results.folder}: no time series recorded; nothing to animate")
    main = main_scheme(results, scheme)
    if main is None or main not in _ok_schemes(results):
        raise ValueError(f"scheme {main!r} diverged (or none is left); nothing to animate")
    if frames < 2 or fps < 1:
        raise ValueError("expected at least 2 frames and 1 frame per second")
    folder = Path(folder) if folder is not None else results.folder
    exts = [e for e in ("gif", "mp4") if fmt == e or (fmt == "auto" and e == "gif")]
    if fmt == "auto" and ffmpeg_available():
        exts.append("mp4")
    # Before any frame is drawn: each file must be new or shoal's (OutputTargetError).
    if folder.exists() and not folder.is_dir():
        raise OutputTargetError(
            f"output folder {folder}: exists and is not a folder; choose another with --output"
        )
    for ext in exts:
        check_output_file(folder / f"animation.{ext}")
    if not folder.exists():
        # A folder shoal creates is shoal's: a later animation may replace its files.
        folder.mkdir(parents=True, exist_ok=True)
        write_marker(folder, "animation", "shoal animate")

    t = ds.time.values
    eta = np.asarray(ds["eta"].sel(scheme=main).values)
    eta_d = np.asarray(ds["eta_d"].sel(scheme=main).values)
    lead = leader_track(results)
    n_v = eta.shape[1]
    idx = np.unique(np.linspace(0, len(t) - 1, frames).round().astype(int))
    pts = [eta[:, :, :2].reshape(-1, 2)]
    if lead is not None:
        pts.append(lead)
    allp = np.vstack(pts)
    lo, hi = np.nanmin(allp, axis=0), np.nanmax(allp, axis=0)
    span = float(np.max(hi - lo)) or 1.0
    hull = span / 35.0
    pad = 0.08 * span

    fig, ax = plt.subplots(figsize=(6.4, 5.0), layout="constrained")
    # north-east-down drawn as a chart: east (y) to the right, north (x) up
    ax.set_xlim(lo[1] - pad, hi[1] + pad)
    ax.set_ylim(lo[0] - pad, hi[0] + pad)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(EAST_LABEL)
    ax.set_ylabel(NORTH_LABEL)
    ax.grid(alpha=0.3)
    if lead is not None:
        ax.plot(lead[:, 1], lead[:, 0], "k--", lw=0.8, label="leader's path")
    (leader_dot,) = ax.plot([], [], "k^", ms=7, label="virtual leader")
    wakes, hulls, targets = [], [], []
    for v in range(n_v):
        c = _VESSEL_COLOURS[v % len(_VESSEL_COLOURS)]
        (w,) = ax.plot([], [], color=c, lw=1.0, alpha=0.7)
        wakes.append(w)
        p = Polygon(
            hull_outline(0, 0, 0, hull), closed=True, fc=c, ec="k", lw=0.6, label=f"vessel {v + 1}"
        )
        ax.add_patch(p)
        hulls.append(p)
        (d,) = ax.plot([], [], "o", mfc="none", mec=c, ms=6)
        targets.append(d)
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.set_title(mathtext_safe(f"{results.name}: {main} (hulls not to scale)"), fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    n_trail = max(1, int(round(trail / max(t[1] - t[0], 1e-9))))

    def draw(i):
        k = idx[i]
        for v in range(n_v):
            j0 = max(0, k - n_trail)
            wakes[v].set_data(eta[j0 : k + 1, v, 1], eta[j0 : k + 1, v, 0])
            hull_xy = hull_outline(eta[k, v, 0], eta[k, v, 1], eta[k, v, 2], hull)
            hulls[v].set_xy(hull_xy[:, ::-1])  # (north, east) -> (east, north)
            targets[v].set_data([eta_d[k, v, 1]], [eta_d[k, v, 0]])
        if lead is not None:
            leader_dot.set_data([lead[k, 1]], [lead[k, 0]])
        clock.set_text(f"t = {t[k]:6.1f} s")
        return [*wakes, *hulls, *targets, leader_dot, clock]

    anim = animation.FuncAnimation(fig, draw, frames=len(idx), blit=False)
    written = []
    try:
        writers = {"gif": animation.PillowWriter, "mp4": animation.FFMpegWriter}
        for ext in exts:
            out = folder / f"animation.{ext}"
            with atomic_file(out) as tmp:  # whole or absent; checked again before the rename
                anim.save(tmp, writer=writers[ext](fps=fps), dpi=dpi)
            written.append(out)
    finally:
        plt.close(fig)
    return written
