"""The live tuning page (Panel): controls, figures, the metrics table and the export button.

Each browser session gets its own :class:`TuningPage`. A change of any control validates the
setting as a scenario file is validated (:meth:`shoal.serve.controls.Tuning.apply`); a valid
one is rerun with the engine (every scheme) and redrawn, with the previous setting faded; an
invalid one is listed in the message box, with the file's own messages, and nothing is rerun:
the figures and the table keep the last valid setting, and the export button is disabled until
the input is valid again. An error inside the engine is shown the same way; the server goes on.

:func:`make_server` makes the server (Bokeh's Tornado server, through Panel) on one address; the
page has no input for a path: it tunes the one scenario the server was started with.
"""

from __future__ import annotations

import io
import time

import panel as pn

from shoal.serve.controls import AXES, CONTROLS, SettingError, Tuning
from shoal.serve.export import export_text
from shoal.serve.views import Figures, Outcome, outcome_of, tables_html
from shoal.usertext import html_text

__all__ = ["TuningPage", "make_server"]

_CSS = """
:host { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; }
table.metrics { border-collapse: collapse; font-size: 12.5px; margin: 6px 0 14px 0; }
table.metrics caption { caption-side: top; text-align: left; font-weight: 600; padding: 4px 0; }
table.metrics th, table.metrics td { border-bottom: 1px solid #e3e3e3; padding: 3px 8px;
  text-align: right; white-space: nowrap; vertical-align: top; }
table.metrics th:first-child, table.metrics td:first-child { text-align: left; }
table.metrics thead th { border-bottom: 2px solid #888; }
td.best .now { font-weight: 700; }
.prev { display: block; color: #9a9a9a; font-size: 11px; }
.better { color: #1a7f37; font-size: 11px; }
.worse { color: #b42318; font-size: 11px; }
.lost { color: #b42318; font-weight: 600; }
.problems { background: #fdecea; border: 1px solid #f5c2c0; color: #8a1c14; border-radius: 4px;
  padding: 6px 10px; margin: 0; }
.problems li { margin: 2px 0; }
.ok { background: #edf7ed; border: 1px solid #c3e6c3; color: #1e4620; border-radius: 4px;
  padding: 6px 10px; margin: 0; }
.note { color: #555; font-size: 12px; }
"""


class TuningPage:
    """One browser session's page for the scenario of ``tuning``."""

    def __init__(self, tuning: Tuning):
        self.tuning = tuning
        self.current: Outcome | None = None
        self.count = 0
        self._hold = False
        self.inputs: dict[str, list] = {}
        rows = []
        header = pn.Row(
            pn.pane.HTML("", width=120, margin=(0, 5)),
            *[pn.pane.HTML(f"<b>{a}</b>", width=78, margin=(0, 5)) for a in AXES],
        )
        rows.append(header)
        for c in CONTROLS:
            value = tuning.initial[c.key]
            values = value if c.axes == 3 else (value,)
            widgets = [
                pn.widgets.FloatInput(
                    value=float(v), width=78, margin=(2, 5),
                    css_classes=[f"ctl-{c.key}-{j + 1}"], step=_step(float(v)),
                )
                for j, v in enumerate(values)
            ]  # fmt: skip
            for w in widgets:
                w.param.watch(self._changed, "value")
            self.inputs[c.key] = widgets
            unit = f" <span class='note'>({html_text(c.unit)})</span>" if c.unit else ""
            label = pn.pane.HTML(
                f"<span title='{html_text(c.help)}'>{html_text(c.label)}</span>{unit}",
                width=120, margin=(6, 5, 0, 5),
            )  # fmt: skip
            rows.append(pn.Row(label, *widgets))
        self.schemes = pn.widgets.CheckBoxGroup(
            options=list(tuning.scheme_names), value=list(tuning.scheme_names),
            inline=False, css_classes=["ctl-schemes"],
        )  # fmt: skip
        self.schemes.param.watch(self._changed, "value")
        self.download = pn.widgets.FileDownload(
            callback=self._export, filename="scenario.toml", label="Export scenario (.toml)",
            color="primary", width=260, css_classes=["export"],
        )  # fmt: skip
        self.reset = pn.widgets.Button(label="Reset to the file", width=260, css_classes=["reset"])
        self.reset.on_click(self._reset)
        self.messages = pn.pane.HTML("", css_classes=["messages"], stylesheets=[_CSS],
                                     sizing_mode="stretch_width")  # fmt: skip
        self.status = pn.pane.HTML("", css_classes=["status"], stylesheets=[_CSS])
        self.table = pn.pane.HTML("", css_classes=["tables"], stylesheets=[_CSS])
        self.vessel_table = pn.pane.HTML("", css_classes=["tables"], stylesheets=[_CSS])
        self.figures = Figures(tuning.scheme_names, len(tuning.base_scenario.vessels))
        notes = "".join(f"<li>{html_text(n)}</li>" for n in tuning.notes)
        sc = tuning.base_scenario
        about = (
            f"<b>{html_text(sc.name)}</b> from <code>{html_text(tuning.source)}</code> "
            f"(read once, at the start): {len(sc.vessels)} vessels, {sc.options.n_steps} RK4 "
            f"steps of {sc.options.dt:g} s."
            + (
                f"<br><span class='note'>{html_text(sc.description)}</span>"
                if sc.description
                else ""
            )
            + (f"<ul class='note'>{notes}</ul>" if notes else "")
        )
        self.sidebar = pn.Column(
            pn.pane.HTML(about, stylesheets=[_CSS], width=400),
            pn.pane.HTML("<b>Controls</b> <span class='note'>(Enter or the arrows rerun; "
                         "hover a name for what it is)</span>", stylesheets=[_CSS]),
            *rows,
            pn.pane.HTML("<b>Schemes compared</b>"),
            self.schemes,
            self.download,
            self.reset,
            width=420,
        )  # fmt: skip
        self.main = pn.Column(
            self.messages,
            self.status,
            # side by side where the window is wide enough, else the table below the map
            pn.FlexBox(pn.pane.Bokeh(self.figures.formation), self.table, flex_wrap="wrap"),
            pn.pane.Bokeh(self.figures.errors),
            pn.pane.Bokeh(self.figures.forces),
            self.vessel_table,
            sizing_mode="stretch_width",
        )
        # The Bootstrap template: its files are Panel's own, served from here (the Fast
        # templates fetch web fonts from the internet, and the page must fetch nothing; with
        # no template, Panel 1.9.4 drew the two Bokeh grids blank here).
        self.layout = pn.template.BootstrapTemplate(
            title=f"shoal serve: {sc.name}", sidebar=[self.sidebar], main=[self.main],
            sidebar_width=450, header_background="#1f4e79",
        )  # fmt: skip
        self.rerun()

    # -- the setting on the page

    def setting(self) -> dict:
        """The controls' values as a setting (see :mod:`shoal.serve.controls`)."""
        out: dict = {}
        for c in CONTROLS:
            values = [w.value for w in self.inputs[c.key]]
            out[c.key] = tuple(values) if c.axes == 3 else values[0]
        out["schemes"] = tuple(n for n in self.tuning.scheme_names if n in self.schemes.value)
        return out

    def _changed(self, *_events) -> None:
        if not self._hold:
            self.rerun()

    def _reset(self, *_events) -> None:
        self._hold = True
        try:
            for c in CONTROLS:
                value = self.tuning.initial[c.key]
                for w, v in zip(self.inputs[c.key], value if c.axes == 3 else (value,),
                                strict=True):  # fmt: skip
                    w.value = float(v)
            self.schemes.value = list(self.tuning.scheme_names)
        finally:
            self._hold = False
        self.rerun()

    # -- a rerun

    def rerun(self) -> None:
        """Validate, simulate and redraw the current setting (or show why not)."""
        t0 = time.perf_counter()
        try:
            applied = self.tuning.apply(self.setting())
        except SettingError as exc:
            self._refuse(exc.problems)
            return
        try:
            out = outcome_of(applied, self.count + 1)
        except Exception as exc:  # noqa: BLE001 (a failure inside the engine: shown, not fatal)
            self._refuse([("", "(engine)", f"{type(exc).__name__}: {exc}")])
            return
        t1 = time.perf_counter()
        previous = self.current
        with pn.io.hold():  # one message to the browser, not one per changed model
            self.figures.update(out, previous)
            self.table.object, self.vessel_table.object = tables_html(out, previous)
            self.count, self.current = out.number, out
            self.download.filename, _ = export_text(applied, self.tuning.source)
            self.download.disabled = False
            changed = ", ".join(html_text(k) for k in applied.overrides) or "none (the file as is)"
            self.messages.object = (
                f'<p class="ok" data-rerun="{out.number}">Rerun {out.number}: valid; values '
                f"changed from the file: {changed}.</p>"
            )
        t2 = time.perf_counter()  # after the hold: the changes are sent by now
        self.status.object = (
            f'<p class="note" id="timing" data-simulate="{out.t_simulate:.4f}" '
            f'data-total="{t2 - t0:.4f}">rerun {out.number} on the server: validation '
            f"{t1 - t0 - out.t_simulate:.3f} s, simulation and metrics {out.t_simulate:.3f} s "
            f"(engine {out.result.wall_time:.3f} s), figures, table and sending "
            f"{t2 - t1:.3f} s; total {t2 - t0:.3f} s</p>"
        )

    def _refuse(self, problems) -> None:
        items = "".join(
            f"<li><b>{html_text(c)}</b>{': ' if c else ''}<code>{html_text(f)}</code>: "
            f"{html_text(m)}</li>"
            for c, f, m in problems
        )
        n = len(problems)
        self.messages.object = (
            f'<div class="problems" data-problems="{n}"><b>Not rerun: {n} problem'
            f"{'s' if n != 1 else ''}</b> (the same check as a scenario file; the figures and "
            f"the table still show the last valid setting, rerun {self.count})<ul>{items}</ul>"
            "</div>"
        )
        self.download.disabled = True

    def _export(self):
        """The file of the setting shown (the last valid one)."""
        if self.current is None:
            return io.BytesIO(b"")
        _, text = export_text(self.current.applied, self.tuning.source)
        return io.BytesIO(text.encode("utf-8"))


def _step(value: float) -> float:
    """An arrow step of about 5% of the value, rounded to 1, 2 or 5 x a power of ten."""
    import math

    if not (value > 0 and math.isfinite(value)):
        return 0.1
    raw = 0.05 * value
    e = math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        if m * 10**e >= raw:
            return m * 10.0**e
    return 10.0 ** (e + 1)  # pragma: no cover


def _origins(host: str, port: int) -> list[str]:
    import socket

    names = {host, "localhost", "127.0.0.1"}
    if host not in ("127.0.0.1", "localhost"):
        names |= {socket.gethostname(), socket.getfqdn()}
    return sorted(f"{n}:{port}" for n in names if n)


def make_server(tuning: Tuning, host: str, port: int):
    """A Panel (Bokeh) server for ``tuning``'s page on ``host:port``, not yet started."""
    pn.extension(notifications=False)
    return pn.serve(
        {"/": lambda: TuningPage(tuning).layout},
        address=host,
        port=port,
        websocket_origin=_origins(host, port),
        show=False,
        start=False,
        title=f"shoal serve: {tuning.base_scenario.name}",
        verbose=False,
    )
