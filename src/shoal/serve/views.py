"""What the tuning page shows of one rerun: Bokeh figures and the metrics tables (HTML).

:func:`outcome_of` runs a validated setting with :func:`shoal.engine.simulation.simulate`
(the call ``shoal run`` makes) and computes its metrics. :class:`Figures` draws the current
setting in colour and the previous one faded behind it (the browser draws them: the server
only sends the new data):

* the formation: every vessel's track per scheme, north (x) up and east (y) to the right at one
  scale, with the desired tracks dashed; the frame is the desired tracks with a margin (pan or
  zoom out to follow a vessel that runs far off);
* the errors: x_e and y_e (m) per vessel over time, the formation threshold (+-0.5 m) dotted;
* the forces: the applied tau_u, tau_v (N) and tau_r (N m) per vessel, the limits dashed.

A click on a scheme in the legend hides it (and the error axes then fit the others). Lines
are drawn from every k-th record (at most :data:`POINTS_PER_LINE` points); the numbers in the
tables come from the engine's accumulators over every RK4 step, as in ``shoal run``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from shoal.report.figures import scheme_styles
from shoal.report.html import saturated_text
from shoal.usertext import html_text

__all__ = ["Outcome", "outcome_of", "Figures", "tables_html", "POINTS_PER_LINE"]

POINTS_PER_LINE = 800
"""Most points drawn per line (every k-th record); the metrics use every step."""
_FADED = {"alpha": 0.28, "lw": 0.9}


@dataclass
class Outcome:
    """One rerun: the setting applied, the engine's result, its metrics and timings (s)."""

    applied: object
    result: object
    metrics: object  # shoal.report.metrics.metrics_table
    comparison: object  # shoal.report.metrics.comparison_table
    t_simulate: float
    number: int

    @property
    def names(self) -> list[str]:
        return [r.label for r in self.result.runs]


def outcome_of(applied, number: int) -> Outcome:
    """Simulate ``applied.scenario`` (every scheme) and compute its metrics."""
    from shoal.engine.simulation import simulate
    from shoal.report.metrics import comparison_table, metrics_table

    t0 = time.perf_counter()
    sc = applied.scenario
    result = simulate(sc.runs(), sc.options)
    mt = metrics_table(result)
    ct = comparison_table(mt)
    return Outcome(applied, result, mt, ct, time.perf_counter() - t0, number)


# ---------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------


def _stride(n: int) -> int:
    return max(1, math.ceil(n / POINTS_PER_LINE))


_EMPTY = {"t": np.zeros(0), "x": np.zeros(0), "y": np.zeros(0)}


class Figures:
    """The page's Bokeh figures of one browser session, updated in place on every rerun.

    Every line has its own ``ColumnDataSource`` named ``"KIND|WHEN|SCHEME|VESSEL"`` (KIND
    formation, x_e, y_e, tau_u, tau_v or tau_r; WHEN now or before; VESSEL from 1), with
    the columns ``t`` (s) and ``y``, and ``x`` for the tracks (north x, m). So the browser's
    copy of any drawn line can be read back (the page's test does).
    """

    KINDS = (("x_e", "eta_e", 0, "x_e (m)"), ("y_e", "eta_e", 1, "y_e (m)"),
             ("tau_u", "tau", 0, "tau_u (N)"), ("tau_v", "tau", 1, "tau_v (N)"),
             ("tau_r", "tau", 2, "tau_r (N m)"))  # fmt: skip

    def __init__(self, scheme_names: list[str], n_vessels: int):
        from bokeh.core.properties import value
        from bokeh.layouts import gridplot
        from bokeh.models import ColumnDataSource, DataRange1d, Legend, LegendItem, Range1d, Span
        from bokeh.plotting import figure

        self.names = list(scheme_names)
        self.n = n_vessels
        styles = scheme_styles(self.names)
        dash = {"-": "solid", "--": "dashed", "-.": "dashdot", ":": "dotted"}
        self.sources: dict[tuple, ColumnDataSource] = {}
        self.renderers: dict[tuple, list] = {}
        self.spans: dict[tuple, list] = {}
        self.x_range, self.y_range = Range1d(0, 1), Range1d(0, 1)
        tools = "pan,wheel_zoom,box_zoom,reset,save"

        def lines(fig, kind, xcol, ycol, v):
            for name in self.names:
                st = styles[name]
                for when in ("before", "now"):
                    key = (kind, when, name, v)
                    src = ColumnDataSource(dict(_EMPTY), name="|".join(map(str, key)))
                    self.sources[key] = src
                    r = fig.line(
                        xcol, ycol, source=src, color=st["color"],
                        line_dash=dash.get(st["ls"], "solid"),
                        line_width=1.0 if when == "before" else 1.6,
                        alpha=_FADED["alpha"] if when == "before" else 1.0,
                    )  # fmt: skip
                    self.renderers.setdefault((kind, when, name), []).append(r)

        # formation: north x up, east y to the right, at one scale (square frame and ranges)
        fmap = figure(frame_width=400, frame_height=400, x_range=self.x_range, y_range=self.y_range,
                      title="Formation: tracks (desired: thin black)", tools=tools,
                      x_axis_label="east y (m)", y_axis_label="north x (m)")  # fmt: skip
        self.desired = []
        for v in range(n_vessels):
            src = ColumnDataSource(dict(_EMPTY), name=f"desired|{v + 1}")
            fmap.line("y", "x", source=src, color="#333333", line_width=0.8, line_dash="dashed")
            self.desired.append(src)
            lines(fmap, "formation", "y", "x", v + 1)
        items = [LegendItem(label=value(n), renderers=self.renderers[("formation", "now", n)])
                 for n in self.names]  # fmt: skip
        self.legend = Legend(items=items, click_policy="hide", label_text_font_size="9pt")
        fmap.add_layout(self.legend, "right")
        self.formation = fmap

        grids = {}
        # time (s), shared by the panels of one grid (a model in two panes breaks Panel's layout)
        shared_t = {"x_e": DataRange1d(), "tau_u": DataRange1d()}
        shared_t.update(y_e=shared_t["x_e"], tau_v=shared_t["tau_u"], tau_r=shared_t["tau_u"])
        for kind, _, _, label in self.KINDS:
            row = []
            for v in range(n_vessels):
                f = figure(width=330, height=175, tools=tools, x_range=shared_t[kind],
                           y_axis_label=label if v == 0 else None,
                           title=f"vessel {v + 1}" if kind in ("x_e", "tau_u") else "")  # fmt: skip
                f.y_range.only_visible = True  # a hidden scheme leaves the range
                f.title.text_font_size = "9pt"
                lines(f, kind, "t", "y", v + 1)
                if kind.startswith("tau"):
                    spans = [Span(dimension="width", location=s, line_color="#b22222",
                                  line_dash="dashed", line_width=1) for s in (1, -1)]  # fmt: skip
                    for s in spans:
                        f.add_layout(s)
                    self.spans[(kind, v)] = spans
                else:
                    for s in (0.5, -0.5):
                        f.add_layout(Span(dimension="width", location=s, line_color="#777777",
                                          line_dash="dotted", line_width=1))  # fmt: skip
                row.append(f)
            grids[kind] = row
        for f in grids["y_e"] + grids["tau_r"]:
            f.xaxis.axis_label = "t (s)"
        self.errors = gridplot([grids["x_e"], grids["y_e"]], toolbar_location="right")
        self.forces = gridplot([grids["tau_u"], grids["tau_v"], grids["tau_r"]],
                               toolbar_location="right")  # fmt: skip

    def _fill(self, when: str, out: Outcome | None) -> None:
        have = set(out.names) if out is not None else set()
        data = {}
        if out is not None:
            k = _stride(len(out.result.time))
            t = out.result.time[::k]
            eta = out.result.channel("eta")[:, ::k]
            by_channel = {c: out.result.channel(c)[:, ::k] for c in ("eta_e", "tau")}
            for i, name in enumerate(out.names):
                for v in range(min(self.n, eta.shape[2])):
                    data[("formation", when, name, v + 1)] = {
                        "t": t,
                        "x": eta[i, :, v, 0],
                        "y": eta[i, :, v, 1],
                    }
                    for kind, channel, j, _ in self.KINDS:
                        y = by_channel[channel][i, :, v, j]
                        data[(kind, when, name, v + 1)] = {"t": t, "x": y, "y": y}
        for key, src in self.sources.items():
            if key[1] == when:
                src.data = data.get(key, dict(_EMPTY))
        for (_, w, name), rs in self.renderers.items():
            if w == when:
                for r in rs:
                    r.visible = name in have

    def update(self, out: Outcome, previous: Outcome | None) -> None:
        """Draw ``out`` in colour and ``previous`` (if any) faded behind it."""
        self._fill("before", previous)
        self._fill("now", out)
        for item in self.legend.items:
            item.visible = item.label.value in set(out.names)
        k = _stride(len(out.result.time))
        eta_d = out.result.channel("eta_d")[0, ::k]
        for v, src in enumerate(self.desired):
            src.data = {"t": out.result.time[::k], "x": eta_d[:, v, 0], "y": eta_d[:, v, 1]}
        xy = eta_d[:, : self.n, :2]
        lo, hi = np.nanmin(xy, axis=(0, 1)), np.nanmax(xy, axis=(0, 1))
        half = 0.5 * float(np.max(hi - lo)) * 1.15 + 5.0
        mid = 0.5 * (lo + hi)
        self.x_range.start, self.x_range.end = float(mid[1] - half), float(mid[1] + half)
        self.y_range.start, self.y_range.end = float(mid[0] - half), float(mid[0] + half)
        for (kind, v), spans in self.spans.items():
            j = {"tau_u": 0, "tau_v": 1, "tau_r": 2}[kind]
            lim = float(out.applied.scenario.vessels[v].tau_max[j])
            spans[0].location, spans[1].location = lim, -lim


# ---------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------


def fmt(v: float) -> str:
    """A metric as the tables of ``shoal run`` show it (4 significant digits, '-' if none)."""
    return f"{v:.4g}" if np.isfinite(v) else "-"


def _change(now: float, before: float) -> str:
    if not (np.isfinite(now) and np.isfinite(before)) or before == 0 or now == before:
        return ""
    rel = now / before - 1
    cls = "better" if rel < 0 else "worse"
    pct = 100 * rel
    text = f"{pct:+.3g}%" if abs(pct) >= 1e-3 else ("-" if pct < 0 else "+") + "<0.001%"
    return f' <span class="{cls}">{text}</span>'


def tables_html(out: Outcome, previous: Outcome | None) -> tuple[str, str]:
    """The comparison table (IAE and RMSE per error, vessel and scheme, with ranks; any
    divergence above it) and the per-vessel table, as HTML. Each value cell carries its
    full-precision ``data-value``, and the previous setting's value, faded, where there is one.
    """
    ct = out.comparison
    names = out.names
    before = {}
    if previous is not None:
        for r in previous.comparison.to_dict("records"):
            before[(r["error"], r["method"])] = r
    h = html_text
    head = "".join(f"<th>{h(n)}</th>" for n in names)
    rows = []
    for r in ct.to_dict("records"):
        cells = []
        old = before.get((r["error"], r["method"]))
        for n in names:
            v, rank = float(r[n]), r[f"rank {n}"]
            text = fmt(v) + (f" ({int(rank)})" if np.isfinite(rank) else "")
            was = ""
            if old is not None and n in old:
                pv = float(old[n])
                was = f'<span class="prev">was {fmt(pv)}{_change(v, pv)}</span>'
            best = ' class="best"' if n == r["best"] else ""
            cells.append(
                f'<td{best} data-scheme="{h(n)}" data-error="{h(r["error"])}" '
                f'data-method="{h(r["method"])}" data-value="{v!r}">'
                f'<span class="now">{h(text)}</span>{was}</td>'
            )
        method = "IAE" if r["method"] == "IAE" else "RMSE"
        rows.append(f"<tr><th>{h(r['error'])}</th><td>{method}</td>{''.join(cells)}</tr>")
    comparison = (
        f'<table class="metrics" id="comparison" data-rerun="{out.number}">'
        f"<caption>IAE and RMSE (integral) of x_e, y_e (m), psi_e (rad), |v_e| (m/s); (rank), "
        f"1 = lowest; faded: the previous setting</caption>"
        f"<thead><tr><th>error</th><th>method</th>{head}</tr></thead>"
        f"<tbody>{''.join(rows)}</tbody></table>"
    )
    vrows = []
    for r in out.metrics.to_dict("records"):
        peak = "/".join(f"{r[f'peak_tau_c_{c}']:.3g}" for c in "uvr")
        lim = "/".join(fmt(r[f"tau_max_{c}"]) for c in "uvr")
        sat = "/".join(saturated_text(r[f"saturated_fraction_{c}"]) for c in "uvr")
        lost = f'<span class="lost">at {fmt(r["time_lost"])} s</span>' if r["lost"] else "no"
        vrows.append(
            f"<tr><td>{h(r['scheme'])}</td><td>{r['vessel']}</td><td>{peak}</td><td>{lim}</td>"
            f'<td>{sat}</td><td data-value="{float(r["time_to_formation"])!r}">'
            f"{fmt(r['time_to_formation'])}</td><td>{fmt(r['min_distance'])}</td>"
            f"<td>{lost}</td></tr>"
        )
    vessels = (
        '<table class="metrics" id="vessels"><caption>Per vessel (tau_c: commanded, before '
        "the actuator clip)</caption><thead><tr><th>scheme</th><th>vessel</th>"
        "<th>peak |tau_c| u/v/r</th><th>limit</th><th>saturated u/v/r</th>"
        "<th>t formation (s)</th><th>min dist (m)</th><th>lost</th></tr></thead>"
        f"<tbody>{''.join(vrows)}</tbody></table>"
    )
    diverged = "".join(
        f'<p class="lost">DIVERGED {h(out.result.failure_message(i))}</p>'
        for i in range(len(names))
        if out.result.diverged[i]
    )
    return diverged + comparison, vessels
