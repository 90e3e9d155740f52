"""The tables shoal run prints, as Rich tables: the general comparison of any schemes and vessels
(narrow to fit 100 columns, or wide), the per-vessel table, the lost vessels, and a reference
table beside ours.
"""

from __future__ import annotations

import numpy as np
from rich.table import Table

from shoal.usertext import plain

# ---------------------------------------------------------------------------
# Tables printed by shoal run
# ---------------------------------------------------------------------------


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "-"
    return f"{v:.4g}"


def _cell(value: float, rank: float) -> str:
    return _fmt(value) + (f" ({int(rank)})" if np.isfinite(rank) else "")


def comparison_tables(mt, wide: bool = False, rmse: str = "integral") -> list[Table]:
    """Rich tables of :func:`shoal.report.metrics.comparison_table`, for any schemes and vessels.

    Narrow (default, fits 100 columns for 4 schemes): one row per error and
    method, a column per scheme with its value and rank (1 = lowest). Wide: one
    row per error, IAE and RMSE side by side per scheme, and the orders. ``mt`` is a
    metrics table or its records (:func:`shoal.report.metrics.metrics_records`).
    """
    from shoal.report.metrics import comparison_records, records

    mt = records(mt)
    recs = comparison_records(mt, rmse)
    schemes = list(dict.fromkeys(r["scheme"] for r in mt))
    vessels = len({r["vessel"] for r in mt})
    title = (
        f"Comparison of {len(schemes)} schemes over {vessels} vessels: IAE and "
        f"RMSE ({rmse}) of x_e, y_e (m), psi_e (rad), |v_e| (m/s); (rank), 1 = lowest"
    )
    table = Table(title=title)
    if not wide:
        table.add_column("error")
        table.add_column("method")
        for name in schemes:
            table.add_column(plain(name), justify="right")
        table.add_column("best")
        for r in recs:
            table.add_row(
                plain(r["error"]),
                "IAE" if r["method"] == "IAE" else "RMSE",
                *[_cell(r[n], r[f"rank {n}"]) for n in schemes],
                plain(r["best"]) or "-",
            )
        return [table]
    table.add_column("error")
    for name in schemes:
        table.add_column(f"{plain(name)} IAE / RMSE", justify="right")
    table.add_column("order (IAE)")
    table.add_column("order (RMSE)")
    for iae, rms in zip(recs[::2], recs[1::2], strict=True):
        table.add_row(
            plain(iae["error"]),
            *[f"{_cell(iae[n], iae[f'rank {n}'])} / {_cell(rms[n], rms[f'rank {n}'])}"
              for n in schemes],
            plain(iae["order"]), plain(rms["order"]),
        )  # fmt: skip
    return [table]


def vessel_table(mt) -> Table:
    """Per scheme and vessel: peak commanded force, saturation, formation, distance, lost.

    ``mt`` is a metrics table or its records."""
    from shoal.report.metrics import records

    table = Table(title="Per vessel (tau_c: commanded, before the actuator clip)")
    for col in ("scheme", "vessel", "peak |tau_c| u/v/r", "limit", "saturated u/v/r",
                "t formation (s)", "min dist (m)", "lost"):  # fmt: skip
        table.add_column(col, overflow="fold")  # wrapped, never cut with an ellipsis
    for r in records(mt):
        peak = "/".join(f"{r[f'peak_tau_c_{c}']:.3g}" for c in "uvr")
        lim = "/".join(_fmt(r[f"tau_max_{c}"]) for c in "uvr")
        sat = "/".join(saturated_text(r[f"saturated_fraction_{c}"]) for c in "uvr")
        lost = f"[red]at {_fmt(r['time_lost'])} s[/red]" if r["lost"] else "no"
        table.add_row(
            plain(r["scheme"]), str(r["vessel"]), peak, lim, sat,
            _fmt(r["time_to_formation"]), _fmt(r["min_distance"]), lost,
        )  # fmt: skip
    return table


def network_table(mt) -> Table | None:
    """Per scheme: the network's and the avoidance's totals over its vessels (messages
    sent, received and lost, the oldest message used, the least distances, the time within
    the safety radius, collisions); None where no run cooperates."""
    from shoal.report.metrics import records

    rows = [r for r in records(mt) if "messages_sent" in r]
    if not rows:
        return None
    table = Table(title="Network and collision avoidance (over each scheme's vessels)")
    for col in ("scheme", "sent", "received", "lost", "oldest message (s)",
                "min dist (m)", "min obstacle clearance (m)", "below safety (s)",
                "collisions"):  # fmt: skip
        table.add_column(col, overflow="fold")
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["scheme"], []).append(r)

    def total(rs, key, how=sum):
        vals = [x[key] for x in rs if x[key] == x[key]]  # NaN: not recorded
        return how(vals) if vals else float("nan")

    for scheme, rs in by.items():
        coll = total(rs, "collisions")
        table.add_row(
            plain(scheme), _fmt(total(rs, "messages_sent")), _fmt(total(rs, "messages_received")),
            _fmt(total(rs, "messages_lost")), _fmt(total(rs, "max_message_age", max)),
            _fmt(total(rs, "min_distance", min)), _fmt(total(rs, "min_obstacle_clearance", min)),
            _fmt(total(rs, "time_below_safety")),
            f"[red]{_fmt(coll)}[/red]" if coll > 0 else _fmt(coll),
        )  # fmt: skip
    return table


def saturated_text(fraction: float) -> str:
    """A saturated fraction as shown everywhere (terminal and report): a percentage, 1 decimal."""
    from shoal.report.html import saturated_text as text

    return text(fraction)


def lost_lines(mt) -> list[str]:
    """One line per lost vessel: scheme, vessel, when and why (see shoal.report.metrics)."""
    from shoal.report.metrics import records

    out = []
    for r in records(mt):
        if not r["lost"]:
            continue
        if r["diverged"]:
            why = "its run diverged"
        elif not np.isfinite(r["time_formed"]):
            why = "it never came within the formation threshold"
        else:
            why = f"it left its place after forming at {_fmt(r['time_formed'])} s"
        out.append(
            f"scheme {r['scheme']} vessel {r['vessel']}: lost at {_fmt(r['time_lost'])} s ({why})"
        )
    return out


def reference_tables(t3, reference, reading: str, wide: bool = False) -> list[Table]:
    """Rich tables of our values beside the reference's (the paper's Table 3 for paper.toml).

    ``t3`` is a reference table or its records
    (:func:`shoal.report.metrics.reference_records`)."""
    from shoal.report.metrics import records

    t3 = records(t3)
    label, first = reference.label, reference.schemes[0]
    schemes = list(reference.schemes)
    name = "Table 3" if reference.claims == "fu2021" else plain(reference.title)
    table = Table(title=f"{name}: ours / {label} (baseline reading: {plain(reading)})")
    table.add_column("error")
    table.add_column("method")
    for s in schemes:
        table.add_column(plain(s), justify="right")
    table.add_column(f"{plain(first)} vs {label}", justify="right")
    table.add_column(f"order ours | {label}" if wide else "order ours")
    for values in t3:
        rel = values[f"{first} vs {label}"]
        order = values["ours order"]
        if wide:
            order = f"{order} | {values[f'{label} order']}"
        table.add_row(
            plain(values["error"]),
            plain("IAE" if values["method"] == "IAE" else "RMSE"),
            *[f"{_fmt(values[s])} / {_fmt(values[f'{label} ' + s])}" for s in schemes],
            f"{rel:+.1%}" if np.isfinite(rel) else "-",
            plain(order),
        )
    best = int(sum(bool(r[f"{first} best"]) for r in t3))
    ref_best = reference.best_rows
    if ref_best is None:
        ref_best = int(sum(str(r[f"{label} order"]).split(" < ")[0] == first for r in t3))
    note = Table.grid()
    note.add_row(
        f"{plain(first)} lowest in {best} of {len(t3)} rows ({label}: {ref_best} of {len(t3)})."
    )
    return [table, note]
