"""What the tuning page shows of one rerun: Bokeh figures and the metrics tables (HTML).

:func:`outcome_of` runs a validated setting with :func:`shoal.engine.simulation.simulate`
(the call ``shoal run`` makes) and computes its metrics. :class:`Figures` draws the current
setting in colour and the previous one faded (the browser draws them: the server only sends
the new run's data):

* the formation: every vessel's track per scheme, north (x) up and east (y) to the right at one
  scale, with the desired tracks dashed; the frame is the desired tracks with a margin (pan or
  zoom out to follow a vessel that runs far off);
* the errors: x_e and y_e (m) per vessel over time, the formation threshold (+-0.5 m) dotted;
* the forces: the applied tau_u, tau_v (N) and tau_r (N m) per vessel, the limits dashed.

A click on a scheme in the legend hides its tracks; the checkboxes of the page choose the
schemes compared (the error axes fit the schemes drawn). Lines are drawn from every k-th
record (at most :data:`POINTS_PER_LINE` points); the numbers in the tables come from the
engine's accumulators over every RK4 step, as in ``shoal run``.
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

POINTS_PER_LINE = 500
"""Most points drawn per line (every k-th record); the metrics use every step."""
_STYLE = {"a": {"alpha": 1.0, "line_width": 1.6}, "b": {"alpha": 0.28, "line_width": 1.0}}
"""Line styles: the current setting ("a" here) and the previous one, faded ("b")."""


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


_COLUMNS = ("t", "north", "east", "x_e", "y_e", "tau_u", "tau_v", "tau_r")


def _empty() -> dict:
    return {c: np.zeros(0, dtype=np.float32) for c in _COLUMNS}


class Figures:
    """The page's Bokeh figures of one browser session, updated in place on every rerun.

    Each (scheme, vessel) has two line sets, each with a ``ColumnDataSource``: the current
    setting's is named ``"now|SCHEME|VESSEL"`` (VESSEL from 1), the previous one's
    ``"before|SCHEME|VESSEL"``. Their columns are t (s), north and east (x, y: m), x_e, y_e (m),
    tau_u, tau_v (N) and tau_r (N m), as float32 (drawn, not computed with); every panel of
    that scheme and vessel reads its columns. On a rerun the two sets swap roles (names and
    styles): the previous setting's data is in the browser already, so only the new run is
    sent. The browser's copy of a line can be read back by its source's name (the test does).
    """

    PANELS = (("x_e", "x_e (m)"), ("y_e", "y_e (m)"), ("tau_u", "tau_u (N)"),
              ("tau_v", "tau_v (N)"), ("tau_r", "tau_r (N m)"))  # fmt: skip

    def __init__(self, scheme_names: list[str], n_vessels: int):
        from bokeh.core.properties import value
        from bokeh.layouts import gridplot
        from bokeh.models import ColumnDataSource, DataRange1d, Legend, LegendItem, Span
        from bokeh.plotting import figure

        self.names = list(scheme_names)
        self.n = n_vessels
        styles = scheme_styles(self.names)
        dash = {"-": "solid", "--": "dashed", "-.": "dashdot", ":": "dotted"}
        keys = [(name, v) for name in self.names for v in range(1, n_vessels + 1)]
        # two sets of lines, "a" and "b"; one shows the current setting, the other the previous
        self.sources = {
            s: {k: ColumnDataSource(_empty(), name=f"{when}|{k[0]}|{k[1]}") for k in keys}
            for s, when in (("a", "now"), ("b", "before"))
        }
        self.renderers: dict[str, dict[tuple, list]] = {"a": {}, "b": {}}
        self.role = {"now": "a", "before": "b"}
        self.spans: dict[tuple, list] = {}
        tools = "pan,wheel_zoom,box_zoom,reset,save"

        def lines(fig, x: str, y: str, v: int):
            for name in self.names:
                st = styles[name]
                for which in ("a", "b"):
                    r = fig.line(
                        x, y, source=self.sources[which][(name, v)], color=st["color"],
                        line_dash=dash.get(st["ls"], "solid"), visible=False, **_STYLE[which],
                    )  # fmt: skip
                    self.renderers[which].setdefault((name, v), []).append(r)

        # formation: north x up, east y to the right, at one scale (a square frame and ranges)
        # the map's ranges fit the desired tracks only (a vessel that runs far off leaves the
        # frame), at one scale on both axes (match_aspect)
        self.x_range = DataRange1d(range_padding=0.12)
        self.y_range = DataRange1d(range_padding=0.12)
        fmap = figure(width=600, height=480, x_range=self.x_range, match_aspect=True,
                      y_range=self.y_range, title="Formation: tracks (desired: thin black)",
                      tools=tools, x_axis_label="east y (m)",
                      y_axis_label="north x (m)")  # fmt: skip
        self.desired = ColumnDataSource({"xs": [], "ys": []}, name="desired")
        desired = fmap.multi_line("xs", "ys", source=self.desired, color="#333333",
                                  line_width=0.8, line_dash="dashed")  # fmt: skip
        self.x_range.renderers = self.y_range.renderers = [desired]
        for v in range(1, n_vessels + 1):
            lines(fmap, "east", "north", v)
        items = []
        for n in self.names:  # a swatch in the current style; a click hides the tracks
            st = styles[n]
            swatch = fmap.line([], [], color=st["color"], line_dash=dash.get(st["ls"], "solid"),
                               **_STYLE["a"])  # fmt: skip
            tracks = [self.renderers[w][(n, v)][0] for w in "ab" for v in range(1, n_vessels + 1)]
            items.append(LegendItem(label=value(n), renderers=[swatch, *tracks]))
        self.legend = Legend(items=items, click_policy="hide", label_text_font_size="9pt")
        fmap.add_layout(self.legend, "right")
        self.formation = fmap

        # time (s) is shared by the panels of one grid
        t_errors, t_forces = DataRange1d(), DataRange1d()
        grids = {}
        for column, label in self.PANELS:
            row = []
            for v in range(1, n_vessels + 1):
                f = figure(width=330, height=175, tools=tools,
                           x_range=t_forces if column.startswith("tau") else t_errors,
                           y_axis_label=label if v == 1 else None,
                           title=f"vessel {v}" if column in ("x_e", "tau_u") else "")  # fmt: skip
                f.y_range.only_visible = True  # a scheme hidden in the legend leaves the range
                f.title.text_font_size = "9pt"
                lines(f, "t", column, v)
                if column.startswith("tau"):
                    spans = [Span(dimension="width", location=s, line_color="#b22222",
                                  line_dash="dashed", line_width=1) for s in (1, -1)]  # fmt: skip
                    for sp in spans:
                        f.add_layout(sp)
                    self.spans[(column, v)] = spans
                else:
                    for s in (0.5, -0.5):
                        f.add_layout(Span(dimension="width", location=s, line_color="#777777",
                                          line_dash="dotted", line_width=1))  # fmt: skip
                row.append(f)
            grids[column] = row
        for f in grids["y_e"] + grids["tau_r"]:
            f.xaxis.axis_label = "t (s)"
        self.errors = gridplot([grids["x_e"], grids["y_e"]], toolbar_location="right")
        self.forces = gridplot([grids["tau_u"], grids["tau_v"], grids["tau_r"]],
                               toolbar_location="right")  # fmt: skip
        self.drawn: Outcome | None = None

    def _data(self, out: Outcome) -> dict[tuple, dict]:
        k = _stride(len(out.result.time))
        t = out.result.time[::k].astype(np.float32)
        eta = out.result.channel("eta")[:, ::k].astype(np.float32)
        e = out.result.channel("eta_e")[:, ::k].astype(np.float32)
        tau = out.result.channel("tau")[:, ::k].astype(np.float32)
        data = {}
        for i, name in enumerate(out.names):
            for v in range(min(self.n, eta.shape[2])):
                data[(name, v + 1)] = {
                    "t": t, "north": eta[i, :, v, 0], "east": eta[i, :, v, 1],
                    "x_e": e[i, :, v, 0], "y_e": e[i, :, v, 1],
                    "tau_u": tau[i, :, v, 0], "tau_v": tau[i, :, v, 1], "tau_r": tau[i, :, v, 2],
                }  # fmt: skip
        return data

    def update(self, out: Outcome, previous: Outcome | None) -> None:
        """Draw ``out`` in colour and ``previous`` (if any) faded behind it."""
        if previous is not None and previous is self.drawn:
            # the previous run's data is in the browser already: its lines are faded, and
            # the new data goes into the other set (changing styles and names is cheap;
            # resending data or moving a source to another renderer is not)
            self.role = {"now": self.role["before"], "before": self.role["now"]}
        else:
            previous = None
            for src in self.sources[self.role["before"]].values():
                src.data = _empty()
        now, before = self.role["now"], self.role["before"]
        data = self._data(out)
        for key, src in self.sources[now].items():
            src.data = data.get(key, _empty())
            src.name = f"now|{key[0]}|{key[1]}"
        for key, src in self.sources[before].items():
            src.name = f"before|{key[0]}|{key[1]}"
        for which, o, style in ((now, out, _STYLE["a"]), (before, previous, _STYLE["b"])):
            have = set(o.names) if o is not None else set()
            for (name, _), rs in self.renderers[which].items():
                for r in rs:
                    r.visible = name in have
                    r.glyph.line_alpha, r.glyph.line_width = style["alpha"], style["line_width"]
        for item in self.legend.items:
            item.visible = item.label.value in set(out.names)
        k = _stride(len(out.result.time))
        eta_d = out.result.channel("eta_d")[0, ::k]
        self.desired.data = {
            "xs": [eta_d[:, v, 1].astype(np.float32) for v in range(self.n)],
            "ys": [eta_d[:, v, 0].astype(np.float32) for v in range(self.n)],
        }
        for (column, v), spans in self.spans.items():
            j = {"tau_u": 0, "tau_v": 1, "tau_r": 2}[column]
            lim = float(out.applied.scenario.vessels[v - 1].tau_max[j])
            spans[0].location, spans[1].location = lim, -lim
        self.drawn = out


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
