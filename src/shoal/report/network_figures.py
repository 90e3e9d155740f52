"""Figures of a fleet that communicates: its graph, its messages and its least distances.

Fig. 19    the communication graph: each vessel at its ideal slot eps_i in the virtual
           leader's frame, the directed links as arrows (sender -> receiver, width by the
           weight a_ij), the leader's links to the pinned vessels dashed; beside it the
           formation as sailed, each vessel's position in the leader's frame over the last
           quarter of the run (only for a formation law that sends messages)
Fig. 20    the messages: each vessel's broadcasts sent and the messages lost on the links
           into it, cumulative over time, per scheme; the nominal and measured rates in a
           box (only for runs whose vessels hear each other)
Fig. 21    the least distances: each vessel's distance to its nearest neighbour and to the
           nearest obstacle's edge over time, per scheme, against the safety radius and the
           collision distance, the time below the safety radius shaded (with collision
           avoidance; without it, only where the vessels came closer than half their ideal
           spacing)

The obstacles (with the safety radius around them, dashed) are drawn on the trajectory
figures (Figs. 4 and 5) by :func:`draw_obstacles`.

Made by :func:`shoal.report.figures.make_figures` after the others when the results hold
the cooperation's variables (``formation_law``, written by
:func:`shoal.report.results.to_dataset` for cooperative runs) and its channels
(:data:`shoal.engine.options.NETWORK_CHANNELS`: ``messages`` = [sent, received, lost],
``clearance`` = [nearest vessel (m), nearest obstacle edge (m), oldest message age (s)]).
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrowPatch
from matplotlib.path import Path as MplPath

from shoal.report.figures import (
    _VESSEL_COLOURS,
    FigureOut,
    _finish,
    _ok_schemes,
    _top_legend,
    _var,
    plt,
)
from shoal.report.results import Results
from shoal.usertext import mathtext_safe

__all__ = [
    "has_cooperation",
    "network_figures",
    "draw_obstacles",
    "obstacles_of",
    "graph_of",
    "communicating",
    "close_schemes",
]

_LEADER_COLOUR = "#444444"
_SAFETY_STYLE = {"color": "#b22222", "ls": "--", "lw": 1.0}
_COLLISION_STYLE = {"color": "#7f0000", "ls": "-", "lw": 1.2}
_SHADE = {"color": "#f4a582", "alpha": 0.35, "lw": 0}
_OBSTACLE_FILL = "#9e9e9e"
_BOX = {"boxstyle": "round", "fc": "white", "ec": "0.7", "alpha": 0.9}


def has_cooperation(results: Results) -> bool:
    """Whether the results hold a cooperative run's variables (any run with a formation
    law other than the virtual leader's, a network or collision avoidance)."""
    return results.dataset is not None and "formation_law" in results.dataset


def _colour(v: int) -> str:
    return _VESSEL_COLOURS[v % len(_VESSEL_COLOURS)]


def _width(v: int, n: int) -> float:
    """Line width of vessel v of n: the first widest, so that a line another covers shows
    at its edges (the two vessels of the nearest pair have one distance; equal senders
    send equal counts)."""
    return 1.0 + 1.6 * (n - 1 - v) / max(n - 1, 1)


def _n_vessels(results: Results, scheme: str) -> int:
    """The scheme's own vessels (runs with fewer vessels are padded with NaN)."""
    slots = np.asarray(results.dataset["slots"].sel(scheme=scheme).values)
    return int(np.sum(np.isfinite(slots[:, 0])))


def _scalar(results: Results, name: str, scheme: str):
    return results.dataset[name].sel(scheme=scheme).values.item()


def graph_of(results: Results, scheme: str) -> dict:
    """One scheme's formation law as recorded: ``law`` and ``topology`` (text), ``slots``
    (n, 3: eps_i in the leader's frame, m, m, rad), ``pin`` (n: b_i) and ``weight``
    (n, n: weight[i, j] = a_ij, vessel i hears vessel j); ``words``: the law's summary
    ("" in results written before it was recorded)."""
    n = _n_vessels(results, scheme)
    ds = results.dataset
    return {
        "words": str(_scalar(results, "formation", scheme)) if "formation" in ds else "",
        "law": str(_scalar(results, "formation_law", scheme)),
        "topology": str(_scalar(results, "topology", scheme)),
        "slots": np.asarray(ds["slots"].sel(scheme=scheme).values)[:n],
        "pin": np.asarray(ds["pin"].sel(scheme=scheme).values)[:n],
        "weight": np.asarray(ds["link_weight"].sel(scheme=scheme).values)[:n, :n],
    }


def _edges(g: dict) -> list[tuple[int, int, float]]:
    """(sender, receiver, weight) of the graph, the leader (-1) first, as
    :attr:`shoal.guidance.graph.Graph.edges` numbers them (0-based)."""
    out = [(-1, i, float(b)) for i, b in enumerate(g["pin"]) if b > 0]
    w = g["weight"]
    out += [(j, i, float(w[i, j])) for i in range(len(w)) for j in range(len(w)) if w[i, j] > 0]
    return out


def _law_text(g: dict) -> str:
    """The law in words: the law's own summary as recorded ("consensus on a ring of 3,
    vessel 1 pinned, lambda2 0.382"), else made from the graph."""
    if g.get("words"):
        return g["words"]
    n = len(g["pin"])
    pins = [str(i + 1) for i, b in enumerate(g["pin"]) if b > 0]
    pinned = f"vessel{'s' * (len(pins) > 1)} {', '.join(pins)} pinned" if pins else "none pinned"
    if len(pins) == n > 1:
        pinned = "every vessel pinned"
    if g["law"] == "consensus":
        topo = g["topology"]
        where = {"": "a custom graph", "custom": "a custom graph", "complete": "a complete graph"}
        where = f"{where.get(topo, f'a {topo}')} of {n}"
        return f"consensus on {where}, {pinned}"
    if g["law"] == "leader-follower":
        follows = [f"{i + 1} follows {j + 1}" for j, i, _ in _edges(g) if j >= 0]  # one leader each
        return "leader-follower: " + ", ".join(follows)
    return g["law"]


def communicating(results: Results) -> list[str]:
    """The schemes that did not diverge, whose law links vessels to vessels (a_ij > 0:
    not the virtual leader's, whose messages no one uses) and whose vessels sent messages."""
    ds = results.dataset
    if "messages" not in ds or "link_weight" not in ds:
        return []
    out = []
    for s in _ok_schemes(results):
        sent = np.asarray(ds["messages"].sel(scheme=s).values)[..., 0]
        links = np.asarray(ds["link_weight"].sel(scheme=s).values)
        if np.nanmax(links, initial=0.0) > 0 and np.nanmax(sent, initial=0.0) > 0:
            out.append(s)
    return out


def _graph_groups(results: Results, schemes: list[str]) -> list[tuple[list[str], dict]]:
    """The schemes whose law sends messages, grouped by identical graphs."""
    groups: list[tuple[list[str], dict]] = []
    for s in schemes:
        g = graph_of(results, s)
        if not any(j >= 0 for j, _, _ in _edges(g)):
            continue  # the virtual leader's law: no messages, no graph to draw
        for names, h in groups:
            if all(
                np.array_equal(g[k], h[k], equal_nan=True) for k in ("slots", "pin", "weight")
            ) and all(g[k] == h[k] for k in ("law", "topology", "words")):
                names.append(s)
                break
        else:
            groups.append(([s], g))
    return groups


def _leader_node(slots: np.ndarray) -> tuple[float, float]:
    """Where the leader's node is drawn, (starboard y, forward x) in the leader's frame:
    ahead of the formation, so that it does not hide a vessel in the leader's own slot
    (the paper's vessel 1 sits at eps = 0)."""
    x, y = slots[:, 0], slots[:, 1]
    span = max(float(np.ptp(x)), float(np.ptp(y)), 1.0)
    return float(np.mean(y)), float(np.max(x)) + 0.45 * span


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(*v))
    return v / n if n > 0 else v


def _blocked(pts: dict, j: int, i: int, clearance: float) -> bool:
    """Whether a node other than j and i lies within ``clearance`` of the segment j-i."""
    a, b = np.asarray(pts[j]), np.asarray(pts[i])
    ab = b - a
    for k, p in pts.items():
        if k in (j, i):
            continue
        u = np.clip(np.dot(np.asarray(p) - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        if np.linalg.norm(a + u * ab - p) < clearance:
            return True
    return False


def _draw_graph(ax, g: dict) -> int:
    """The graph on its slots (east: starboard y, up: forward x); returns the arrows drawn."""
    slots = g["slots"]
    pts = {i: (float(slots[i, 1]), float(slots[i, 0])) for i in range(len(slots))}
    pts[-1] = _leader_node(slots)
    edges = _edges(g)
    wmax = max((w for _, _, w in edges), default=1.0)
    span = max(float(np.ptp(slots[:, 0])), float(np.ptp(slots[:, 1])), 1.0)
    node = 0.07 * span  # node radius (m of the plot)
    arrows = 0
    thin = 0.6 if len(edges) > 12 else 1.0  # a dense graph (complete) in thinner lines
    reach = list(pts.values())  # what the limits must hold: nodes and the arcs' bows
    for j, i, w in edges:
        leader = j < 0
        # curved, so that the links j -> i and i -> j of a pair stay apart; more where
        # another vessel sits on the straight line (a column, a ring in a row)
        blocked = _blocked(pts, j, i, 1.6 * node)
        bend = (0.25 if blocked else 0.0) if leader else (0.4 if blocked else 0.18)
        a, b = np.asarray(pts[j]), np.asarray(pts[i])
        d = b - a
        # a quadratic Bezier curve as matplotlib's arc3 makes it, the control point off
        # the chord's middle by bend x its length; cut at the nodes' rims along the
        # tangents, so that the heads show
        c = 0.5 * (a + b) + bend * np.array([d[1], -d[0]])
        start = a + node * _unit(c - a)
        end = b + (1.25 * node if g["pin"][i] > 0 else node) * _unit(c - b)
        codes = [MplPath.MOVETO, MplPath.CURVE3, MplPath.CURVE3]
        arrow = FancyArrowPatch(
            path=MplPath(np.array([start, c, end]), codes),
            arrowstyle="-|>,head_length=0.7,head_width=0.35",
            mutation_scale=12.0,
            lw=thin * (0.8 + 1.8 * w / wmax),
            alpha=0.75 if thin < 1 else 1.0,
            ls=(0, (4, 3)) if leader else "-",
            color=_LEADER_COLOUR if leader else "#3b6ea5",
            zorder=2,
            gid=f"edge:{'leader' if leader else j + 1}->{i + 1}",
        )
        ax.add_patch(arrow)
        reach.append(tuple(0.25 * a + 0.5 * c + 0.25 * b))
        arrows += 1
    for i in range(len(slots)):
        pinned = g["pin"][i] > 0
        ax.add_patch(Circle(pts[i], node, facecolor=_colour(i), edgecolor="k",
                            lw=2.2 if pinned else 0.8, zorder=3))  # fmt: skip
        if pinned:  # a second ring: this vessel knows the leader's state
            ax.add_patch(Circle(pts[i], 1.35 * node, fill=False, edgecolor="k", lw=1.0,
                                zorder=3))  # fmt: skip
        ax.text(*pts[i], str(i + 1), ha="center", va="center", color="white", fontsize=9,
                fontweight="bold", zorder=4)  # fmt: skip
    lx, ly = pts[-1]
    ax.plot(lx, ly, marker="*", ms=16, color=_LEADER_COLOUR, zorder=4, ls="none")
    ax.annotate("virtual leader", (lx, ly), xytext=(0, 10), textcoords="offset points",
                ha="center", fontsize=8, color=_LEADER_COLOUR)  # fmt: skip
    xs = [p[0] for p in reach]
    ys = [p[1] for p in reach]
    pad = 2.2 * node
    ax.set_xlim(min(xs) - pad, max(xs) + pad)
    ax.set_ylim(min(ys) - pad, max(ys) + pad + 0.6 * node)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("starboard y_L (m)")
    ax.set_ylabel("forward x_L (m)")
    ax.grid(alpha=0.3)
    return arrows


def _leader_frame(results: Results, scheme: str, slots: np.ndarray) -> np.ndarray:
    """Each vessel's position in the virtual leader's frame over time, (time, n, 2) as
    (forward x, starboard y): eps_i + R(psi_t)^T (p - p_d), with psi_t = psi_d - eps_psi
    (eta_d is the ideal slot's pose, so R(psi_t) is the leader's rotation)."""
    n = len(slots)
    eta_e = _var(results, "eta_e", scheme)[:, :n]
    psi_t = _var(results, "eta_d", scheme)[:, :n, 2] - slots[None, :, 2]
    c, s = np.cos(psi_t), np.sin(psi_t)
    ex, ey = eta_e[..., 0], eta_e[..., 1]
    return np.stack([slots[None, :, 0] + c * ex + s * ey, slots[None, :, 1] - s * ex + c * ey], -1)


def _draw_sailed(ax, results: Results, scheme: str, g: dict) -> None:
    """The formation as sailed: the slots (hollow) and each vessel's track in the leader's
    frame over the last quarter of the run, its last position filled. The panel shows the
    formation's neighbourhood; a vessel that ended outside it is named in a box with its
    distance from its slot (else one runaway vessel would shrink the formation to a dot)."""
    t = results.dataset.time.values
    slots = g["slots"]
    rel = _leader_frame(results, scheme, slots)
    tail = t >= t[0] + 0.75 * (t[-1] - t[0])
    lo = slots[:, 1::-1].min(axis=0)  # (starboard y, forward x)
    hi = slots[:, 1::-1].max(axis=0)
    reach = max(0.75 * float(np.max(hi - lo)), 5.0)
    lo, hi = lo - reach, hi + reach
    away = []
    for i in range(len(slots)):
        c = _colour(i)
        ax.plot(slots[i, 1], slots[i, 0], "o", ms=13, mfc="none", mec=c, mew=1.5)
        ax.plot(rel[tail, i, 1], rel[tail, i, 0], color=c, lw=0.9, gid=f"sailed {i + 1}")
        end = rel[-1, i, ::-1]
        ax.plot(*end, "o", ms=5, color=c, gid=f"end {i + 1}")
        ax.annotate(str(i + 1), (slots[i, 1], slots[i, 0]), xytext=(8, 6),
                    textcoords="offset points", fontsize=8, color=c)  # fmt: skip
        if not (np.all(end >= lo) and np.all(end <= hi)):
            off = float(np.hypot(*(rel[-1, i] - slots[i, :2])))
            away.append(f"vessel {i + 1}: {off:,.0f} m from its slot" if np.isfinite(off)
                        else f"vessel {i + 1}: not finite")  # fmt: skip
    if away:
        ax.text(0.02, 0.02, "outside the panel at the end:\n" + "\n".join(away),
                transform=ax.transAxes, ha="left", va="bottom", fontsize=7.5, color="#b22222",
                bbox=_BOX)  # fmt: skip
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("starboard y_L (m)")
    ax.set_ylabel("forward x_L (m)")
    ax.grid(alpha=0.3)
    ax.set_title(
        mathtext_safe(f"as sailed ({scheme}): t = {t[tail][0]:.0f}-{t[-1]:.0f} s"), fontsize=10
    )


def _fig_graph(results: Results, groups: list[tuple[list[str], dict]]) -> FigureOut:
    rows = len(groups)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 4.6 * rows), layout="constrained",
                             squeeze=False)  # fmt: skip
    for r, (names, g) in enumerate(groups):
        _draw_graph(axes[r, 0], g)
        which = f"the graph of scheme{'s' * (len(names) > 1)} {', '.join(names)}"
        # the law's words on lines of their own (a panel is ~60 characters wide)
        head = textwrap.wrap(_law_text(g), 60) if rows > 1 else []
        axes[r, 0].set_title(mathtext_safe("\n".join([*head, which])), fontsize=9.5)
        _draw_sailed(axes[r, 1], results, names[0], g)
    handles = [
        Line2D([], [], color="#3b6ea5", lw=1.6, marker=">", label="message link j -> i"),
        Line2D(
            [],
            [],
            color=_LEADER_COLOUR,
            lw=1.2,
            ls=(0, (4, 3)),
            marker=">",
            label="the leader's state (pinned)",
        ),  # fmt: skip
        Line2D(
            [],
            [],
            color="k",
            marker="o",
            mfc="none",
            ms=11,
            mew=2.2,
            ls="none",
            label="pinned vessel (double ring)",
        ),  # fmt: skip
        Line2D(
            [], [], color="0.3", marker="o", mfc="none", ms=10, ls="none", label="ideal slot"
        ),  # fmt: skip
        Line2D([], [], color="0.3", lw=0.9, marker="o", ms=4, label="sailed, last quarter"),
    ]
    _top_legend(fig, axes[0, 0], handles, [h.get_label() for h in handles])
    first = groups[0][1]
    title = "\n".join(textwrap.wrap(f"Communication graph: {_law_text(first)}", 100))
    if rows > 1:
        title = f"Communication graphs of {rows} formation laws"
    _finish(fig, title)
    caption = (
        "Fig. 19: left, the communication graph on the ideal formation (each vessel at its "
        "slot eps_i in the virtual leader's frame, forward up, starboard right): an arrow j -> "
        "i means vessel i uses vessel j's messages, its width the weight a_ij; the dashed "
        "arrows give the leader's state to the pinned vessels (double ring); the leader's node "
        "is drawn ahead of the formation. Right, the formation as sailed: each vessel's "
        "position in the leader's frame over the last quarter of the run (filled: at the end) "
        "against its slot (hollow)."
    )
    return FigureOut("19", "fig19_communication_graph", title, caption, fig)


def _rate_text(results: Results, scheme: str, messages: np.ndarray, t: np.ndarray) -> str:
    """The nominal network and the measured rates of one scheme, for a text box."""
    n = messages.shape[1]
    span = max(float(t[-1] - t[0]), 1e-12)
    last = messages[-1]  # cumulative: the totals at the end
    sent = float(np.nansum(last[:, 0]))
    received, lost = float(np.nansum(last[:, 1])), float(np.nansum(last[:, 2]))
    lines = [f"links: {_scalar(results, 'network', scheme)}"]
    rate = _scalar(results, "message_rate", scheme)
    if np.isfinite(rate):
        lines.append(f"nominal: {rate:g} messages/s per vessel")
    lines.append(f"sent: {sent / n / span:.3g} messages/s per vessel ({sent:.0f} in all)")
    if received + lost > 0:
        lines.append(
            f"lost: {lost:.0f} of {received + lost:.0f} ({100 * lost / (received + lost):.1f}%)"
        )
    return "\n".join(lines)


def _fig_messages(results: Results, schemes: list[str]) -> FigureOut:
    t = results.dataset.time.values
    rows = len(schemes)
    fig, axes = plt.subplots(rows, 2, figsize=(12, 2.6 * rows + 1.2), sharex=True,
                             layout="constrained", squeeze=False)  # fmt: skip
    handles = {}
    for r, s in enumerate(schemes):
        n = _n_vessels(results, s)
        m = _var(results, "messages", s)[:, :n]
        for col, (k, what) in enumerate(((0, "sent"), (2, "lost on the way in"))):
            ax = axes[r, col]
            for v in range(n):
                (h,) = ax.plot(t, m[:, v, k], color=_colour(v), lw=_width(v, n),
                               gid=f"{s}:{v + 1}:{what}")  # fmt: skip
                handles.setdefault(v, h)
            ax.set_ylabel(mathtext_safe(f"{s}\nmessages {what.split()[0]}"), fontsize=9)
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
        axes[r, 0].text(0.02, 0.97, mathtext_safe(_rate_text(results, s, m, t)),
                        transform=axes[r, 0].transAxes, ha="left", va="top", fontsize=7.5,
                        bbox=_BOX)  # fmt: skip
    axes[0, 0].set_title("broadcasts sent by each vessel (cumulative)", fontsize=10)
    axes[0, 1].set_title("messages lost on the links into each vessel (cumulative)", fontsize=10)
    for c in range(2):
        axes[-1, c].set_xlabel("time (s)")
    order = sorted(handles)
    _top_legend(fig, axes[0, 0], [handles[v] for v in order], [f"vessel {v + 1}" for v in order])
    title = "Messages sent and lost over time, every scheme that communicates"
    _finish(fig, title)
    caption = (
        "Fig. 20: left, the messages each vessel broadcast, cumulative; right, the messages "
        "lost on the links into each vessel (drawn by the network's loss model), cumulative. "
        "The box gives the links' settings, the measured sending rate per vessel and the "
        "share of the deliveries lost."
    )
    return FigureOut("20", "fig20_messages", title, caption, fig)


def _radius(results: Results, name: str, scheme: str) -> float:
    ds = results.dataset
    return float(_scalar(results, name, scheme)) if name in ds else math.nan


def close_schemes(results: Results) -> list[str]:
    """The schemes of the least-distance figure: those with collision avoidance, and those
    without it whose vessels came closer than half the least spacing of their slots."""
    ds = results.dataset
    if "clearance" not in ds:
        return []
    out = []
    for s in _ok_schemes(results):
        if np.isfinite(_radius(results, "safety_radius", s)):
            out.append(s)
            continue
        g = graph_of(results, s)
        spacing = _least_spacing(g["slots"])
        d = np.asarray(ds["clearance"].sel(scheme=s).values)[:, : len(g["slots"]), 0]
        if np.isfinite(spacing) and np.nanmin(d, initial=np.inf) < 0.5 * spacing:
            out.append(s)
    return out


def _least_spacing(slots: np.ndarray) -> float:
    """The least distance between two slots (m); NaN for one vessel."""
    xy = slots[:, :2]
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    d[np.diag_indices(len(xy))] = np.inf
    return float(d.min()) if len(xy) > 1 else math.nan


def _runs_of(below: np.ndarray) -> list[tuple[int, int]]:
    """(first, one past the last) index of each run of True in ``below``."""
    edges = np.diff(np.concatenate([[0], below.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _below_spans(t: np.ndarray, below: np.ndarray) -> float:
    """Time (s) within the records where ``below`` holds (a record stands for the interval
    from it to the next)."""
    if t.size < 2:
        return 0.0
    dt = np.diff(t)
    return float(np.sum(dt[below[:-1]]))


def _fig_distance(results: Results, schemes: list[str]) -> FigureOut:
    t = results.dataset.time.values
    with_obstacles = [s for s in schemes if _obstacles(results, s).size]
    cols = 2 if with_obstacles else 1
    rows = len(schemes)
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 2.7 * rows + 1.2), sharex=True,
                             layout="constrained", squeeze=False)  # fmt: skip
    handles: dict[str, object] = {}
    for r, s in enumerate(schemes):
        n = _n_vessels(results, s)
        clear = _var(results, "clearance", s)[:, :n]
        safety = _radius(results, "safety_radius", s)
        collision = _radius(results, "collision_distance", s)
        big = _radius(results, "detection_radius", s)
        spacing = _least_spacing(graph_of(results, s)["slots"])
        parts = [(0, "nearest vessel")] + ([(1, "nearest obstacle edge")] if cols == 2 else [])
        near = np.fmin.reduce(
            [np.nanmin(clear[:, :, k], axis=1) for k, _ in parts]
        )  # the fleet's least distance to anything, per record
        below = np.isfinite(safety) & (near < safety)
        for c, (k, what) in enumerate(parts):
            ax = axes[r, c]
            y = np.where(np.isfinite(clear[:, :, k]), clear[:, :, k], np.nan)
            if k == 1 and s not in with_obstacles:
                ax.text(0.5, 0.5, "no obstacles", transform=ax.transAxes, ha="center")
                ax.set_yticks([])
                continue
            for v in range(n):
                (h,) = ax.plot(t, y[:, v], color=_colour(v), lw=_width(v, n),
                               gid=f"{s}:{v + 1}:{what}")  # fmt: skip
                handles.setdefault(f"vessel {v + 1}", h)
            if np.isfinite(safety):
                handles.setdefault("safety radius", ax.axhline(safety, **_SAFETY_STYLE))
                handles.setdefault("collision distance", ax.axhline(collision, **_COLLISION_STYLE))
                for k0, k1 in _runs_of(below):
                    # a record stands for the interval to the next one
                    h = ax.axvspan(t[k0], t[min(k1, t.size - 1)], gid="below safety", **_SHADE)
                    handles.setdefault("below the safety radius", h)
            else:
                handles.setdefault(
                    "least spacing of the slots",
                    ax.axhline(spacing, color="0.4", ls=":", lw=1.0),
                )
            # the interesting part is near the safety radius: cut the axis above the
            # detection radius, the slots' spacing (what the formation keeps) and the least
            least = float(np.nanmin(y)) if np.isfinite(y).any() else 1.0
            top = np.nanmax([3.0 * least, 2.0 * big, 1.3 * spacing, 1.0])
            peak = float(np.nanmax(y)) if np.isfinite(y).any() else top
            # below 0: inside an obstacle (a distance to a vessel never is)
            ax.set_ylim(min(0.0, 1.1 * least), min(1.05 * peak, top))
            ax.grid(alpha=0.3)
            ax.set_ylabel(mathtext_safe(f"{s}\n{what} (m)"), fontsize=9)
            ax.text(0.99, 0.96, _distance_text(t, y, below, safety), transform=ax.transAxes,
                    ha="right", va="top", fontsize=7.5,
                    bbox=_BOX)  # fmt: skip
    heads = ["distance to the nearest vessel (m)", "clearance to the nearest obstacle's edge (m)"]
    for c, head in enumerate(heads[:cols]):
        axes[0, c].set_title(head, fontsize=10)
        axes[-1, c].set_xlabel("time (s)")
    _top_legend(fig, axes[0, 0], list(handles.values()), list(handles))
    title = "Least distances over time: to the nearest vessel and obstacle"
    _finish(fig, title)
    caption = (
        "Fig. 21: each vessel's distance to its nearest neighbour (centre to centre) and its "
        "clearance to the nearest obstacle's edge, against the safety radius (dashed) and the "
        "collision distance (solid); shaded where some vessel was closer than the safety "
        "radius to a vessel or an obstacle. Runs without collision avoidance show the least "
        "spacing of their slots instead. The axes stop above the detection radius; the box "
        "gives the least distance and the time below the safety radius, from the records."
    )
    return FigureOut("21", "fig21_least_distance", title, caption, fig)


def _distance_text(t, y, below, safety) -> str:
    least = float(np.nanmin(y)) if np.isfinite(y).any() else math.nan
    text = f"least: {least:.3g} m"
    if np.isfinite(safety):
        text += f"; below {safety:g} m: {_below_spans(t, below):.3g} s"
    return text


def _obstacles(results: Results, scheme: str) -> np.ndarray:
    """(k, 3) obstacles of a scheme: x, y (m, earth frame), radius (m)."""
    ds = results.dataset
    if ds is None or "obstacles" not in ds:
        return np.zeros((0, 3))
    o = np.asarray(ds["obstacles"].sel(scheme=scheme).values)
    return o[np.isfinite(o).all(axis=1)]


def obstacles_of(results: Results, scheme: str) -> tuple[np.ndarray, float]:
    """The obstacles of a scheme ((k, 3): x, y, radius in m) and its safety radius (m, NaN
    without avoidance)."""
    return _obstacles(results, scheme), _radius(results, "safety_radius", scheme)


def draw_obstacles(ax, results: Results, scheme: str, label: bool = True) -> list:
    """Draw the scheme's obstacles on a chart (east right, north up): each a filled circle,
    and the safety radius around it dashed. Returns legend handles (none without
    obstacles)."""
    obs, safety = obstacles_of(results, scheme)
    handles = []
    for k, (x, y, rho) in enumerate(obs):
        body = Circle((y, x), rho, facecolor=_OBSTACLE_FILL, edgecolor="k", lw=0.8, alpha=0.8,
                      zorder=1, gid=f"obstacle {k + 1}")  # fmt: skip
        ax.add_patch(body)
        if k == 0:
            handles.append(body)
        if np.isfinite(safety):
            ring = Circle((y, x), rho + safety, fill=False, edgecolor="#b22222", ls="--",
                          lw=0.9, zorder=1, gid=f"obstacle {k + 1} safety")  # fmt: skip
            ax.add_patch(ring)
            if k == 0:
                handles.append(ring)
    if handles and label:
        handles[0].set_label("obstacle")
        if len(handles) > 1:
            handles[1].set_label(f"safety radius ({safety:g} m)")
    return handles


def network_figures(results: Results, main: str | None = None) -> list:
    """The builders of this module's figures for ``results`` (those its data allow)."""
    if not has_cooperation(results):
        return []
    ok = _ok_schemes(results)
    order = ([main] if main in ok else []) + [s for s in ok if s != main]
    builds = []
    groups = _graph_groups(results, order)
    if groups:
        builds.append(lambda: _fig_graph(results, groups))
    talk = communicating(results)
    if talk:
        builds.append(lambda: _fig_messages(results, talk))
    close = close_schemes(results)
    if close:
        builds.append(lambda: _fig_distance(results, close))
    return builds
