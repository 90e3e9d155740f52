"""A self-contained HTML report of a results folder: tables, claim checks, figures, provenance.

:func:`write_report` writes ``report.html`` into a results folder (or
elsewhere). The page needs nothing beside itself: the figures are embedded as
base64 PNG, the style is inline, and there is no script. It holds

* a summary of the run, with any divergence in red;
* the lost vessels (:func:`shoal.report.metrics.metrics_table`), in red;
* where the scenario declares the paper's reference (``[reference] paper =
  "fu2021"``), the checks of the paper's claims (docs/reading-of-the-paper.md#claims), each
  marked PASS, FAIL or
  n/a, with what was measured and the tolerance in its text (:func:`claim_checks`);
* the reference table beside ours (the paper's Table 3 for paper.toml) where
  the scenario declares a reference, and the main metrics of every scheme and vessel;
* the figures of :mod:`shoal.report.figures` (Figures 4-15 of the paper);
* every modelling choice the numbers depend on (``Scenario.choices``);
* the scenario as resolved and the provenance record.
"""

from __future__ import annotations

import base64
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shoal import __version__
from shoal.report.results import Results
from shoal.usertext import html_text

__all__ = [
    "Check",
    "claim_checks",
    "check_claims",
    "build_report",
    "write_report",
    "saturated_text",
    "HULL_LENGTH",
    "FORMATION_TIME",
    "FORMATION_TOLERANCE",
]

HULL_LENGTH = 1.2
"""Length (m) of the paper's model ship (Table 1): closer than this, two hulls touch."""

FORMATION_TIME = 75.0
"""The paper's "formation in about 75 s" (s)."""
FORMATION_TOLERANCE = 10.0
"""What "about" allows (s): the last vessel forms within 75 +- 10 s."""


def saturated_text(fraction) -> str:
    """A saturated fraction (share of time tau_c is at or beyond a limit) as shown in the
    terminal and the report: a percentage with one decimal, '-' when not finite."""
    try:
        f = float(fraction)
    except (TypeError, ValueError):
        return "-"
    return f"{100 * f:.1f}%" if math.isfinite(f) else "-"


def reference_info(results: Results) -> dict | None:
    """The reference the results' scenario declared (provenance), or None.

    A results folder from before ``[reference]`` (no such key) with a Table 3
    counts as the paper's.
    """
    return _reference_of(results.provenance, results.table3 is not None)


def _reference_of(provenance: dict, has_table3: bool) -> dict | None:
    scen = provenance.get("scenario") or {}
    if "reference" in scen:
        return scen["reference"]
    if has_table3:
        from shoal.report.metrics import FU2021

        return FU2021.describe()
    return None


def _observer_of(provenance: dict, scheme: str) -> str | None:
    for s in (provenance.get("scenario") or {}).get("schemes") or []:
        if s.get("name") == scheme:
            return s.get("observer")
    return None


CHOICE_NOTES = {
    "baseline_reading": "how the baselines ESO, HGO and none are built "
    "(docs/reading-of-the-paper.md#baselines)",
    "eso_gains": "which ESO gains (the printed ones are not Hurwitz; "
    "docs/reading-of-the-paper.md#eso-gains)",
    "eso_gains_values": "lambda_1..3 used",
    "eso_bandwidth_rad_s": "w0 of the bandwidth gains",
    "tau_max": "actuator limits (N, N, N m); the paper's Table 2 is lost "
    "(docs/reading-of-the-paper.md#actuator-limits)",
    "hgo_gain_Y": "HGO gain Y (1/s); not given by the paper (docs/reading-of-the-paper.md#hgo)",
    "plant_scale": "plant = scale x Table 1 ('each coefficient has a 5% error', "
    "docs/reading-of-the-paper.md#plant-scale)",
    "cbar_reading": "Cbar of Eq. 3 (docs/reading-of-the-paper.md#cbar)",
    "leader_heading": "psi_t of the leader (docs/reading-of-the-paper.md#leader-heading)",
    "theta_hat": "the disturbance estimate from the ESO state "
    "(docs/reading-of-the-paper.md#theta-hat)",
    "metrics_integration": "how IAE, ISE and RMSE are integrated "
    "(docs/reading-of-the-paper.md#metrics)",
}


@dataclass
class Check:
    """One claim of the paper, what we measured, and whether it holds (None: n/a)."""

    claim: str
    measured: str
    passed: bool | None


def _rows(mt: list[dict], scheme: str) -> list[dict]:
    # a scheme's rows by vessel (a stable sort, as pandas' sort_values of one column)
    return sorted((r for r in mt if r["scheme"] == scheme), key=lambda r: r["vessel"])


def _nanmin(values) -> float:
    # the least of the finite-or-infinite values, NaN if none (as pandas' Series.min)
    kept = [float(v) for v in values if v == v]
    return min(kept) if kept else math.nan


def _true(value) -> bool:
    # a flag from a fresh table (bool) or from a CSV read back ("True"/"False" or bool)
    return str(value).lower() == "true"


def _fmt(v, digits=4) -> str:
    """A number as text ('-' if not finite); not escaped (the HTML code escapes it)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "-"
    return f"{f:.{digits}g}"


def claim_checks(results: Results, main: str | None = None) -> list[Check]:
    """The paper's claims (docs/reading-of-the-paper.md#claims) checked against ``results``,
    each with its tolerance in its text.

    Only where the scenario declares the paper's reference (``[reference] paper =
    "fu2021"``): for any other scenario the list is empty. ``main`` is the
    scheme of the per-scheme claims (default SC-ESO, else the first).
    """
    return check_claims(results.metrics, results.table3, results.provenance, main)


def check_claims(metrics, table3, provenance: dict, main: str | None = None) -> list[Check]:
    """:func:`claim_checks` from the parts of a results folder: ``metrics`` (a metrics table
    or its records), ``table3`` (the reference table or its records, or None) and the
    provenance record. ``shoal run`` calls it before the folder is written."""
    from shoal.report.metrics import records

    ref = _reference_of(provenance, table3 is not None)
    if ref is None or ref.get("claims") != "fu2021":
        return []
    mt = records(metrics)
    t3 = records(table3) if table3 is not None else None
    names = list(dict.fromkeys(r["scheme"] for r in mt))
    div = dict(provenance.get("diverged") or {})
    if main is None:
        main = "SC-ESO" if "SC-ESO" in names else (names[0] if names else None)
    checks = []
    opts = (provenance.get("scenario") or {}).get("options") or {}
    ok_main = main is not None and main in names and main not in div

    # 1. formation in about 75 s: the last vessel, within the stated tolerance
    lo, hi = FORMATION_TIME - FORMATION_TOLERANCE, FORMATION_TIME + FORMATION_TOLERANCE
    claim = (
        f"Formation is reached in about {FORMATION_TIME:g} s ({main}; pass: the last vessel "
        f"within {opts.get('formation_threshold', 0.5):g} m of its place for good at "
        f"{FORMATION_TIME:g} +- {FORMATION_TOLERANCE:g} s, i.e. {lo:g} to {hi:g} s)"
    )
    if ok_main:
        t = np.array([r["time_to_formation"] for r in _rows(mt, main)], dtype=float)
        last = float(np.max(t)) if np.all(np.isfinite(t)) else math.nan
        measured = "last time outside: " + " / ".join(_fmt(x) + " s" for x in t)
        if not math.isfinite(last):
            measured += " (a vessel never formed)"
        checks.append(Check(claim, measured, bool(math.isfinite(last) and lo <= last <= hi)))
    else:
        checks.append(Check(claim, f"{main}: diverged or absent", False))

    # 2. the SC function keeps the commanded force within the limits (the applied
    # force cannot exceed them: the plant clips it, so only tau_c can fail)
    claim = (
        f"The SC function keeps the commanded forces within the actuator limits ({main}; "
        "pass: peak |tau_c| <= tau_max on every channel of every vessel)"
    )
    if ok_main:
        over = []
        r = _rows(mt, main)
        for row in r:
            for ch in "uvr":
                peak, lim = row[f"peak_tau_c_{ch}"], row[f"tau_max_{ch}"]
                if not (peak <= lim * (1 + 1e-12)):
                    over.append(f"vessel {row['vessel']} {ch}: {_fmt(peak)} > {_fmt(lim)}")
        peaks = np.array([[row[f"peak_tau_c_{c}"] for c in "uvr"] for row in r], dtype=float)
        limits = np.array([[row[f"tau_max_{c}"] for c in "uvr"] for row in r], dtype=float)
        measured = "; ".join(over) if over else (
            "peak |tau_c| u/v/r: " + "/".join(_fmt(x) for x in np.max(peaks, axis=0))
            + " against limits " + "/".join(_fmt(_nanmin(x)) for x in limits.T)
        )  # fmt: skip
        checks.append(Check(claim, measured, not over))
    else:
        checks.append(Check(claim, f"{main}: diverged or absent", False))

    # 3. SC-ESO lowest in (nearly) every row of Table 3
    if t3 is not None and len(t3) and {"SC-ESO", "ESO", "HGO", "none"} <= set(names):
        best = sum(_true(r["SC-ESO best"]) for r in t3)
        checks.append(
            Check(
                "SC-ESO has the lowest IAE/RMSE in nearly every row of Table 3 (paper: 16 of 18; "
                "pass: at least 16)",
                f"{best} of {len(t3)} rows",
                best >= 16,
            )
        )
        same = sum(r["ours order"] == r["paper order"] for r in t3)
        checks.append(
            Check(
                "The four schemes rank as in the paper's Table 3, row by row (pass: at least 16 "
                "of 18 rows in the paper's order)",
                f"{same} of {len(t3)} rows",
                same >= 16,
            )
        )
    else:
        checks.append(
            Check("SC-ESO lowest in Table 3", "the paper's four schemes did not run", None)
        )

    # 4. estimation error mostly under 0.02 after the transient
    thr = opts.get("estimation_threshold", 0.02)
    transient = opts.get("transient", 100.0)
    claim = (
        f"The estimation error is mostly under {thr:g} N after the transient ({main}, "
        f"t > {transient:g} s; pass: under it over half of the time, every vessel)"
    )
    if ok_main and _observer_of(provenance, main) == "none":
        checks.append(Check(claim, f"{main} has no observer: nothing is estimated", None))
    elif ok_main:
        r = _rows(mt, main)
        frac = np.array([row["est_fraction_below_after"] for row in r], dtype=float)
        mean = np.array([row["est_mean_after"] for row in r], dtype=float)
        if np.all(np.isfinite(frac)):
            checks.append(
                Check(
                    claim,
                    "time under: "
                    + " / ".join(f"{100 * f:.0f}%" for f in frac)
                    + "; mean error "
                    + " / ".join(_fmt(m, 3) for m in mean)
                    + " N",
                    bool(np.all(frac > 0.5)),
                )
            )
        else:
            checks.append(Check(claim, f"the run ends before {transient:g} s", None))
    else:
        checks.append(Check(claim, f"{main}: diverged or absent", None))

    # 5. without observer and saturation, vessels come close to colliding
    if "none" in names and "none" not in div:
        d = np.array([r["min_distance"] for r in _rows(mt, "none")], dtype=float)
        dmin = float(np.nanmin(d)) if np.isfinite(d).any() else math.nan
        ok = bool(np.isfinite(dmin) and dmin < HULL_LENGTH)
        checks.append(
            Check(
                f"Without observer, vessels come close enough to collide (pass: two hulls closer "
                f"than one hull length, {HULL_LENGTH:g} m)",
                f"least distance {_fmt(dmin)} m",
                ok,
            )
        )
    else:
        checks.append(
            Check(
                "Without observer, vessels come close enough to collide",
                "no 'none' scheme in these results",
                None,
            )
        )

    # 6. nothing diverged
    checks.append(
        Check(
            "Every run stays bounded (no divergence)",
            "; ".join(div.values()) if div else "no run diverged",
            not div,
        )
    )
    return checks


# ---------------------------------------------------------------------------
# HTML
# ---------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc;
     padding-bottom: 0.2em; margin-top: 1.8em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.pass { background: #dff3df; color: #145214; font-weight: bold; }
.fail { background: #fbe0e0; color: #8a1010; font-weight: bold; }
.na { background: #eee; color: #555; }
.warn { border: 2px solid #b22222; background: #fff3f3; padding: 0.6em 1em; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.8em; }
.small { color: #666; font-size: 0.85em; }
"""


_e = html_text  # every piece of text that goes into the page goes through this


def _table(header: list[str], rows: list[list[str]], table_id: str = "", raw=False) -> str:
    out = [f'<table id="{table_id}">' if table_id else "<table>", "<thead><tr>"]
    out += [f"<th>{_e(h)}</th>" for h in header]
    out.append("</tr></thead><tbody>")
    for row in rows:
        out.append("<tr>")
        for cell in row:
            if raw and isinstance(cell, tuple):
                cls, text = cell
                out.append(f'<td class="{cls}">{text}</td>')
            else:
                out.append(f"<td>{_e(cell)}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _table3_html(t3, ref: dict) -> str:
    schemes, label = list(ref["schemes"]), ref.get("label", "paper")
    first = schemes[0]
    header = ["error", "method"]
    for s in schemes:
        header += [f"{s} (ours)", f"{s} ({label})"]
    header += [f"{first} vs {label}", "our order", f"{label}'s order"]
    rows = []
    for r in t3.to_dict(orient="records"):
        row = [("", _e(r["error"])), ("", _e(r["method"]))]
        for s in schemes:
            row += [("num", _e(_fmt(r[s]))), ("num", _e(_fmt(r[f"{label} {s}"])))]
        rel = float(r[f"{first} vs {label}"])
        row.append(("num", f"{rel:+.1%}" if math.isfinite(rel) else "-"))
        row += [("", _e(r["ours order"])), ("", _e(r[f"{label} order"]))]
        rows.append(row)
    return _table(header, rows, "table3", raw=True)


_NETWORK_COLUMNS = [
    ("messages_sent", "messages sent", 6),
    ("messages_lost", "messages lost", 6),
    ("max_message_age", "oldest message used (s)", 3),
    ("min_obstacle_clearance", "least obstacle clearance (m)", 3),
    ("time_below_safety", "time below safety radius (s)", 3),
    ("collisions", "collisions", 6),
]
"""The network's and the avoidance's totals in the report's metrics table (only for results
with a cooperative run): key, header, significant digits."""


def _network_summary(mt) -> str:
    """A summary item on the messages and collisions ('' without a cooperative run)."""
    if "messages_sent" not in mt:
        return ""
    sent, lost = mt["messages_sent"].sum(), mt["messages_lost"].sum()
    heard = lost + mt["messages_received"].sum()
    share = f" ({100 * lost / heard:.1f}% of the deliveries)" if heard > 0 else ""
    return (
        f"<li>messages: {_e(_fmt(sent, 9))} sent, {_e(_fmt(lost, 9))} lost{_e(share)}; "
        f"collisions: {_e(_fmt(mt['collisions'].sum(), 9))}</li>"
    )


def _is_number(v) -> bool:
    number = isinstance(v, int | float | np.integer | np.floating)
    return number and not isinstance(v, bool | np.bool_) and math.isfinite(v)


def _metrics_html(mt) -> str:
    cols = [
        ("scheme", "scheme", None),
        ("vessel", "vessel", None),
        ("iae_x", "IAE x_e (m s)", 4),
        ("iae_y", "IAE y_e (m s)", 4),
        ("iae_ve", "IAE |v_e|", 4),
        ("time_to_formation", "t formation (s)", 4),
        ("min_distance", "least distance (m)", 3),
        ("peak_tau_u", "peak tau_u (N)", 3),
        ("peak_tau_v", "peak tau_v (N)", 3),
        ("peak_tau_r", "peak tau_r (N m)", 3),
        ("saturated_fraction_v", "sway saturated", None),
        ("est_mean_after", "mean est. error after transient", 3),
        ("lost", "lost", None),
    ]
    if "messages_sent" in mt:  # only where some run cooperates (metrics_table)
        cols += _NETWORK_COLUMNS
    rows = []
    for r in mt.to_dict(orient="records"):
        row = []
        for key, _, digits in cols:
            v = r.get(key)
            if key == "saturated_fraction_v":
                row.append(("num", _e(saturated_text(v))))
            elif key == "lost":
                lost = str(v).lower() == "true"
                text = f"at {_fmt(r.get('time_lost'))} s" if lost else "no"
                row.append(("fail" if lost else "", _e(text)))
            elif key == "collisions":
                hit = _is_number(v) and v > 0
                row.append(("fail" if hit else "num", _e(_fmt(v, digits))))
            elif digits is None:
                row.append(("", _e(v)))
            else:
                row.append(("num", _e(_fmt(v, digits))))
        rows.append(row)
    return _table([c[1] for c in cols], rows, "metrics", raw=True)


def _checks_html(checks: list[Check]) -> str:
    rows = []
    for c in checks:
        cls, word = (
            ("na", "n/a")
            if c.passed is None
            else (("pass", "PASS") if c.passed else ("fail", "FAIL"))
        )
        rows.append([("", _e(c.claim)), ("", _e(c.measured)), (cls, word)])
    return _table(["claim of the paper", "what we measured", "result"], rows, "checks", raw=True)


def _choices_html(choices: dict) -> str:
    rows = [
        [k, json.dumps(v) if not isinstance(v, str) else v, CHOICE_NOTES.get(k, "")]
        for k, v in choices.items()
    ]
    return _table(["choice", "value", "what it is"], rows, "choices")


def _provenance_html(prov: dict) -> str:
    keep = {k: v for k, v in prov.items() if k not in ("scenario", "scenario_toml")}
    rows = [[k, v if isinstance(v, str) else json.dumps(v)] for k, v in keep.items()]
    return _table(["field", "value"], rows, "provenance")


def build_report(results: Results, scheme: str | None = None, dpi: int = 100) -> str:
    """The report as one HTML string (figures embedded)."""
    import matplotlib.pyplot as plt

    from shoal.report.figures import main_scheme, make_figures

    prov = results.provenance
    scen = prov.get("scenario") or {}
    name = results.name
    div = results.diverged()
    figures_html = []
    has_series = results.dataset is not None and results.dataset.sizes.get("time", 0) > 0
    main = main_scheme(results, scheme) if has_series else scheme
    if has_series:
        for fo in make_figures(results, scheme):
            try:
                from shoal.report.figures import figure_png

                data = base64.b64encode(figure_png(fo.figure, dpi)).decode("ascii")
            finally:
                plt.close(fo.figure)
            figures_html.append(
                f'<figure id="{_e(fo.stem)}"><img class="figure" alt="{_e(fo.title)}" '
                f'src="data:image/png;base64,{data}"><figcaption><b>{_e(fo.title)}.</b> '
                f"{_e(fo.caption)}</figcaption></figure>"
            )
    else:
        figures_html.append("<p>No time series were recorded (record_interval = 0).</p>")
    checks = claim_checks(results, main)
    n_pass = sum(c.passed is True for c in checks)
    n_fail = sum(c.passed is False for c in checks)
    ref = reference_info(results)
    mt = results.metrics
    lost = mt[mt["lost"].astype(str).str.lower() == "true"] if "lost" in mt else mt.iloc[:0]
    opts = scen.get("options") or {}
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='generator' content='{GENERATOR} {_e(__version__)}'>",
        f"<title>shoal report: {_e(name)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>shoal report: {_e(name)}</h1>",
        f"<p>{_e(scen.get('description', ''))}</p>",
        f"<p class='small'>shoal {_e(prov.get('shoal_version', '?'))}, created "
        f"{_e(prov.get('created_utc', '?'))}; scenario SHA-256 "
        f"<code>{_e(prov.get('scenario_sha256', '?'))}</code></p>",
        "<h2 id='summary'>Summary</h2><ul>",
        f"<li>schemes: {_e(', '.join(results.schemes))}</li>",
        f"<li>vessels: {len(scen.get('vessels', []))}; time span {_e(_fmt(opts.get('t_end')))} s, "
        f"RK4 step {_e(_fmt(opts.get('dt')))} s</li>",
        f"<li>claims of the paper checked: {n_pass} pass, {n_fail} fail</li>" if checks else "",
        f"<li>lost vessels: {len(lost)}</li>",
        _network_summary(mt),
        "</ul>",
    ]
    if div:
        parts.append(
            '<div class="warn" id="diverged"><b>Diverged runs</b> (left out of the '
            "figures):<ul>" + "".join(f"<li>{_e(m)}</li>" for m in div.values()) + "</ul></div>"
        )
    if len(lost):
        parts.append(
            '<div class="warn" id="lost"><b>Lost vessels</b> (never formed, or beyond '
            f"{_e(_fmt(opts.get('lost_threshold', 5.0)))} m of their place after forming, or "
            "diverged):<ul>"
            + "".join(
                f"<li>{_e(r['scheme'])} vessel {_e(r['vessel'])}: lost at "
                f"{_e(_fmt(r['time_lost']))} s</li>"
                for r in lost.to_dict("records")
            )
            + "</ul></div>"
        )
    if checks:
        parts += ["<h2 id='claims'>Checks of the paper's claims</h2>", _checks_html(checks)]
    if ref is not None and results.table3 is not None and len(results.table3):
        paper = ref.get("claims") == "fu2021"
        title = "Table 3: ours beside the paper's" if paper else f"{ref['title']}: ours beside it"
        parts += [
            f"<h2 id='table3-section'>{_e(title)}</h2>",
            "<p class='small'>IAE = integral |e| dt; RMSE as labelled"
            + (" (the paper's values are its printed 'RMSE')" if paper else "")
            + ". Orders list the schemes best first.</p>",
            _table3_html(results.table3, ref),
        ]
    parts += [
        "<h2 id='metrics-section'>Metrics of every scheme and vessel</h2>",
        _metrics_html(results.metrics),
    ]
    parts += ["<h2 id='figures'>Figures</h2>", *figures_html]
    parts += [
        "<h2 id='choices-section'>Modelling choices</h2>",
        "<p class='small'>Every point where the paper is unclear is a named choice "
        "(see docs/reading-of-the-paper.md); these are the values this run used.</p>",
        _choices_html(scen.get("choices") or {}),
    ]
    if prov.get("scenario_toml"):
        parts += [
            "<h2 id='scenario-file'>Scenario file, every default filled in</h2>",
            f"<pre>{_e(prov['scenario_toml'])}</pre>",
        ]
    parts += [
        "<h2 id='provenance-section'>Provenance</h2>",
        _provenance_html(prov),
        "<details><summary>The scenario as resolved (JSON)</summary>"
        f"<pre>{_e(json.dumps(scen, indent=1))}</pre></details>",
        "</body></html>",
    ]
    return "\n".join(parts)


GENERATOR = "shoal"
"""The ``<meta name="generator">`` content of every report (followed by the version)."""

_GENERATOR_TAG = f"<meta name='generator' content='{GENERATOR} "
# Reports written before the generator tag began exactly like this.
_OLD_REPORT_START = (
    "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>shoal report:"
)


def is_shoal_report(path: str | os.PathLike) -> bool:
    """True if the file at ``path`` is a report shoal wrote (its generator tag, in the head).

    A ``report.html`` of an older shoal (no tag) counts only inside a ``shoal run``
    results folder of that time (see :func:`shoal.safety.legacy_results`).
    """
    from shoal.safety import legacy_results

    path = Path(path)
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            head = f.read(4096)
    except OSError:
        return False
    if _GENERATOR_TAG in head.split("</head>", 1)[0]:
        return True
    return (
        path.name == "report.html"
        and head.startswith(_OLD_REPORT_START)
        and legacy_results(path.parent)
    )


def write_report(
    results: Results, path: str | os.PathLike | None = None, scheme: str | None = None
) -> Path:
    """Write the report (default ``RESULTS/report.html``) and return its path.

    An existing file is replaced only if shoal wrote it (:func:`is_shoal_report`,
    or it lies in a folder carrying shoal's marker); the target is checked before
    the report is built, and the file is written to a temporary sibling and
    renamed, so it is whole or absent.

    Raises:
        shoal.safety.OutputTargetError: a target shoal must not write.
    """
    from shoal.safety import atomic_file, check_output_file

    path = Path(path) if path is not None else results.folder / "report.html"
    check_output_file(path, is_ours=is_shoal_report)
    text = build_report(results, scheme)
    with atomic_file(path, is_ours=is_shoal_report) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path
