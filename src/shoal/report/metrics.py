"""Performance metrics, the general comparison table, and reference tables (Fu et al. 2021;
the claim checks: docs/reading-of-the-paper.md#claims).

Definitions over [0, T], for a signal e(t) (a component of eta_e, or |v_e|)::

    IAE            = integral |e| dt
    ISE            = integral e^2 dt
    RMSE (mean)    = sqrt(ISE / T)        the paper's written definition
    RMSE (integral)= sqrt(ISE)            the one that fits the paper's numbers

The engine accumulates these at every RK4 step with the trapezoidal rule
(:mod:`shoal.engine.simulation`); :func:`metrics_table` turns the accumulators into
named metrics. The functions :func:`iae`, :func:`ise`, ... compute the same
from recorded time series (used to check the engine and for users' own data).
Time to formation is the last time the position error |(x_e, y_e)| was above
the threshold (NaN if it still is at the end); the saturated fraction is the
share of time a commanded force was at or beyond its limit.

Lost vessels (columns ``time_formed``, ``lost``, ``time_lost`` of
:func:`metrics_table`): a vessel has *formed* at the first time its position
error |(x_e, y_e)| was at most ``formation_threshold`` (0.5 m by default). It
is *lost* if

* it never formed during the run (``time_lost`` = 0 s: it never held its place),
* after forming, its position error went beyond ``lost_threshold``
  (``[simulation] lost_threshold``, 5 m by default: the paper's 5 m spacing, so
  the vessel is in a neighbour's place); ``time_lost`` is the first such time,
  even if it came back later, or
* its run diverged (``time_lost`` = the time of divergence).

``time_lost`` is NaN for a vessel that is not lost.

:func:`comparison_table` is the general table for any vessels and schemes
(IAE and RMSE per error signal and vessel, with the ranks of the schemes).
:class:`Reference` is a table of published values to compare with; the paper's
Table 3 is :data:`FU2021`, and :func:`table3` compares with it. A scenario file
declares its reference in ``[reference]`` (see :mod:`shoal.scenario.files`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from shoal.engine.options import METRIC_FIELDS, NETWORK_METRIC_FIELDS
from shoal.engine.simulation import BatchResult

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "iae",
    "ise",
    "rmse_mean",
    "rmse_integral",
    "time_to_formation",
    "min_pairwise_distance",
    "saturated_fraction",
    "metrics_table",
    "metrics_records",
    "records",
    "comparison_table",
    "comparison_records",
    "Reference",
    "FU2021",
    "reference_table",
    "reference_records",
    "table3",
    "PAPER_TABLE3",
    "ERROR_SIGNALS",
]

ERROR_SIGNALS = {"x": "x_e (m)", "y": "y_e (m)", "psi": "psi_e (rad)", "ve": "|v_e| (m/s)"}


def _trapz(y: np.ndarray, t: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.trapezoid(y, t, axis=axis)


def iae(t: np.ndarray, e: np.ndarray, axis: int = 0) -> np.ndarray:
    """Integral of |e| dt (trapezoidal), units of e times s."""
    return _trapz(np.abs(e), t, axis)


def ise(t: np.ndarray, e: np.ndarray, axis: int = 0) -> np.ndarray:
    """Integral of e^2 dt (trapezoidal)."""
    return _trapz(np.asarray(e) ** 2, t, axis)


def rmse_mean(t: np.ndarray, e: np.ndarray, axis: int = 0) -> np.ndarray:
    """sqrt((1/T) integral e^2 dt): the RMSE as the paper writes it."""
    return np.sqrt(ise(t, e, axis) / (t[-1] - t[0]))


def rmse_integral(t: np.ndarray, e: np.ndarray, axis: int = 0) -> np.ndarray:
    """sqrt(integral e^2 dt): the quantity that fits the paper's "RMSE" column."""
    return np.sqrt(ise(t, e, axis))


def time_to_formation(t: np.ndarray, position_error: np.ndarray, threshold: float) -> float:
    """Last time |position error| > threshold (s); NaN if it is above at the end."""
    above = np.flatnonzero(np.asarray(position_error) > threshold)
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return float("nan")
    return float(t[above[-1]])


def min_pairwise_distance(xy: np.ndarray) -> np.ndarray:
    """Per vessel, the smallest distance (m) to any other vessel; xy shape (time, vessel, 2)."""
    diff = xy[:, :, None, :] - xy[:, None, :, :]
    dist = np.sqrt(np.sum(diff**2, axis=-1))
    n = xy.shape[1]
    dist[:, np.arange(n), np.arange(n)] = np.inf
    return dist.min(axis=(0, 2))


def saturated_fraction(
    t: np.ndarray, tau_c: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray
) -> np.ndarray:
    """Share of [0, T] that tau_c was at or beyond a limit, per channel (trapezoidal)."""
    hit = ((tau_c <= tau_min) | (tau_c >= tau_max)).astype(float)
    return _trapz(hit, t, 0) / (t[-1] - t[0])


def records(table) -> list[dict]:
    """The rows of a table as dicts: a pandas DataFrame's records, or a list of dicts as is.

    The functions below take either, so that ``shoal run`` can do its work
    without importing pandas (and pyarrow, which pandas imports).
    """
    if isinstance(table, list):
        return table
    return table.to_dict("records")


def metrics_table(result: BatchResult) -> pd.DataFrame:
    """One row per (run, vessel) with every metric, named and in SI units.

    Columns: scheme, vessel (1-based), diverged; iae_*, ise_*, rmse_mean_*,
    rmse_integral_* for * in x, y, psi, ve; iae_position; peak_tau_*,
    peak_tau_c_*, mean_abs_tau_*, saturated_fraction_* for u, v, r;
    time_to_formation; min_distance; est_mean, est_rms, est_max_after,
    est_mean_after, est_fraction_below_after (|theta_hat - theta| in N, 'after'
    meaning after options.transient); time_formed (s, NaN if never), lost (bool)
    and time_lost (s, NaN if not lost): see the module docstring.

    Only when some run is cooperative (:attr:`shoal.engine.options.Run.cooperative`),
    the network's and the avoidance's totals follow
    (:data:`shoal.engine.options.NETWORK_METRIC_FIELDS`): messages_sent (broadcasts),
    messages_received and messages_lost (on the links into the vessel; counts),
    min_obstacle_clearance (m, to an obstacle's edge), time_below_safety (s, closer than
    the safety radius to a vessel or an obstacle), collisions (count) and
    max_message_age (s); NaN for the runs without them.
    """
    import pandas as pd

    return pd.DataFrame(metrics_records(result))


def metrics_records(result: BatchResult) -> list[dict]:
    """The rows of :func:`metrics_table` as dicts, in its order (no pandas needed)."""
    opts = result.options
    T = opts.n_steps * opts.dt
    rows = []
    f = {name: i for i, name in enumerate(METRIC_FIELDS)}
    # the network's columns only where some run cooperates: the paper's table stays as it was
    cooperative = any(run.cooperative for run in result.runs)
    totals = getattr(result, "network", None)
    for i, run in enumerate(result.runs):
        for v in range(run.n_vessels):
            a = result.accumulators[i, v]
            row = {
                "scheme": run.label,
                "run": i,
                "vessel": v + 1,
                "diverged": bool(result.diverged[i]),
            }
            for sig in ("x", "y", "psi", "ve"):
                row[f"iae_{sig}"] = a[f[f"iae_{sig}"]]
                row[f"ise_{sig}"] = a[f[f"ise_{sig}"]]
                row[f"rmse_mean_{sig}"] = np.sqrt(a[f[f"ise_{sig}"]] / T)
                row[f"rmse_integral_{sig}"] = np.sqrt(a[f[f"ise_{sig}"]])
            row["iae_position"] = a[f["iae_pos"]]
            for ch in ("u", "v", "r"):
                row[f"peak_tau_{ch}"] = a[f[f"peak_tau_{ch}"]]
                row[f"peak_tau_c_{ch}"] = a[f[f"peak_tau_c_{ch}"]]
                row[f"mean_abs_tau_{ch}"] = a[f[f"int_abs_tau_{ch}"]] / T
                row[f"saturated_fraction_{ch}"] = a[f[f"sat_time_{ch}"]] / T
                row[f"tau_max_{ch}"] = run.tau_max[v, "uvr".index(ch)]
            last = a[f["last_time_outside"]]
            row["time_to_formation"] = np.nan if last >= T - 0.5 * opts.dt else last
            row["min_distance"] = a[f["min_distance"]] if run.n_vessels > 1 else np.nan
            row["est_mean"] = a[f["iae_est"]] / T
            row["est_rms"] = np.sqrt(a[f["ise_est"]] / T)
            after = a[f["time_after"]]
            row["est_max_after"] = a[f["max_est_after"]] if after > 0 else np.nan
            row["est_mean_after"] = a[f["int_est_after"]] / after if after > 0 else np.nan
            row["est_fraction_below_after"] = (
                a[f["time_est_below"]] / after if after > 0 else np.nan
            )
            formed, left = a[f["time_formed"]], a[f["time_left"]]
            row["time_formed"] = formed if formed >= 0 else np.nan
            if result.diverged[i]:
                time_lost = float(result.failure[i, 0])
            elif not formed >= 0:
                time_lost = 0.0  # never formed
            else:
                time_lost = left if left >= 0 else np.nan
            row["lost"] = bool(result.diverged[i] or not formed >= 0 or left >= 0)
            row["time_lost"] = time_lost
            if cooperative:
                row.update(_network_row(totals, i, v))
            rows.append(row)
    return rows


def _network_row(totals: np.ndarray | None, i: int, v: int) -> dict:
    """The network's and avoidance's totals of run i, vessel v (NaN where not recorded).

    Floats, the counts too: a column of counts with NaN for the runs without a network is
    a float column in pandas, and :func:`shoal.report.results.write_csv` writes what
    pandas' ``to_csv`` writes (120.0)."""
    if totals is None:
        return {name: np.nan for name in NETWORK_METRIC_FIELDS}
    return {name: float(totals[i, v, k]) for k, name in enumerate(NETWORK_METRIC_FIELDS)}


PAPER_TABLE3: dict[tuple[str, str], tuple[float, float, float, float]] = {
    ("y_e1", "IAE"): (43.5229, 46.8453, 51.0188, 62.3349),
    ("y_e1", "RMSE"): (5.8023, 6.2423, 6.7945, 8.2916),
    ("y_e2", "IAE"): (68.7059, 71.9392, 77.3223, 149.6374),
    ("y_e2", "RMSE"): (9.1452, 9.5730, 10.2854, 19.8503),
    ("y_e3", "IAE"): (70.3077, 72.5880, 74.1627, 123.3579),
    ("y_e3", "RMSE"): (9.3580, 9.6589, 9.8679, 16.3768),
    ("x_e1", "IAE"): (724.6610, 788.2075, 789.1343, 864.3512),
    ("x_e1", "RMSE"): (95.9790, 104.3932, 104.5158, 114.4674),
    ("x_e2", "IAE"): (905.6605, 1071.9, 1072.9, 1105.4),
    ("x_e2", "RMSE"): (119.9877, 141.9806, 142.1105, 146.4097),
    ("x_e3", "IAE"): (1356.0, 1375.1, 1385.9, 2624.7),
    ("x_e3", "RMSE"): (179.6202, 182.1530, 183.5760, 347.4835),
    ("|v_e1|", "IAE"): (25.3042, 26.5956, 30.2307, 36.2265),
    ("|v_e1|", "RMSE"): (3.3568, 3.5276, 4.0084, 4.8015),
    ("|v_e2|", "IAE"): (55.9452, 56.5582, 58.0371, 118.0017),
    ("|v_e2|", "RMSE"): (7.9342, 8.0152, 8.2104, 16.1418),
    ("|v_e3|", "IAE"): (61.5521, 59.3313, 64.5834, 80.7873),
    ("|v_e3|", "RMSE"): (8.6783, 8.3844, 9.0763, 11.2202),
}
"""Table 3 of the paper: (SC-ESO, ESO, HGO, without observer) per (error, method)."""
PAPER_SCHEMES = ("SC-ESO", "ESO", "HGO", "none")


SIGNALS = ("x", "y", "psi", "ve")
"""The error signals of the tables: x_e, y_e (m), psi_e (rad) and |v_e| (m/s)."""


def error_name(signal: str, vessel: int) -> str:
    """The paper's name of a signal of one vessel: x_e1, y_e2, psi_e3, |v_e4|."""
    return f"|v_e{vessel}|" if signal == "ve" else f"{signal}_e{vessel}"


def _order(values: dict[str, float]) -> list[str]:
    """Scheme names with a finite value, best (lowest) first; ties keep the given order."""
    finite = {s: v for s, v in values.items() if np.isfinite(v)}
    return sorted(finite, key=finite.get)


def comparison_table(mt: pd.DataFrame, rmse: str = "integral") -> pd.DataFrame:
    """The general comparison of any schemes over any vessels.

    One row per (error signal, vessel, method): signal (x, y, psi, ve), vessel
    (1-based), error (x_e1, ..., |v_e1|), method ("IAE" or "RMSE (integral)" /
    "RMSE (mean)", see the module docstring; units m s, rad s, m for IAE and m,
    rad, m/s for the RMSE), then for each scheme of ``mt`` (in its order) its
    value and ``rank SCHEME`` (1 = lowest; NaN for a diverged run), then
    ``order`` (the schemes best first, " < " between) and ``best``. ``mt`` is a
    :func:`metrics_table`; the values are its ``iae_*`` and ``rmse_{rmse}_*``.
    """
    import pandas as pd

    return pd.DataFrame(comparison_records(mt, rmse))


def comparison_records(mt, rmse: str = "integral") -> list[dict]:
    """The rows of :func:`comparison_table` as dicts; ``mt`` a metrics table or its records."""
    if rmse not in ("integral", "mean"):
        raise ValueError(f"rmse must be 'integral' or 'mean', got {rmse!r}")
    mt = records(mt)
    schemes = list(dict.fromkeys(r["scheme"] for r in mt))
    vessels = sorted(set(int(r["vessel"]) for r in mt))
    by = {}
    for r in mt:
        by.setdefault((r["scheme"], int(r["vessel"])), r)  # the first, as a DataFrame lookup
    rows = []
    for sig in SIGNALS:
        for vessel in vessels:
            for method, col in (("IAE", f"iae_{sig}"), (f"RMSE ({rmse})", f"rmse_{rmse}_{sig}")):
                values = {}
                for s in schemes:
                    r = by.get((s, vessel))
                    ok = r is not None and not r["diverged"]
                    values[s] = float(r[col]) if ok else np.nan
                order = _order(values)
                row = {"signal": sig, "vessel": vessel, "error": error_name(sig, vessel)}
                row["method"] = method
                row.update(values)
                for s in schemes:
                    row[f"rank {s}"] = order.index(s) + 1 if s in order else np.nan
                row["order"] = " < ".join(order)
                row["best"] = order[0] if order else ""
                rows.append(row)
    return rows


@dataclass(frozen=True)
class Reference:
    """Published (or the user's own) values to compare a run with.

    Attributes:
        title: what the values are, e.g. "Fu et al. 2021, Table 3".
        schemes: the scheme names the values belong to, in the order of ``values``.
        rows: (signal, vessel, method, values) per row: signal in x, y, psi, ve;
            vessel 1-based; method "IAE" or "RMSE"; one value per scheme.
        label: the word for the reference in column names ("paper" for the paper).
        claims: "fu2021" where the paper's claim checks apply (shoal.report.html), else None.
        best_rows: how many rows the first scheme is lowest in, as the reference states
            (None: count them from ``rows``).
    """

    title: str
    schemes: tuple[str, ...]
    rows: tuple[tuple[str, int, str, tuple[float, ...]], ...]
    label: str = "reference"
    claims: str | None = None
    best_rows: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "schemes", tuple(self.schemes))
        rows = tuple((s, int(v), m, tuple(float(x) for x in vals)) for s, v, m, vals in self.rows)
        object.__setattr__(self, "rows", rows)
        for sig, vessel, method, vals in rows:
            if sig not in SIGNALS or method not in ("IAE", "RMSE") or vessel < 1:
                raise ValueError(f"reference row ({sig}, {vessel}, {method}): bad signal/method")
            if len(vals) != len(self.schemes):
                raise ValueError(
                    f"reference row {error_name(sig, vessel)} {method}: {len(vals)} values "
                    f"for {len(self.schemes)} schemes"
                )

    def describe(self) -> dict:
        """The reference as plain data (for provenance)."""
        return {
            "title": self.title,
            "schemes": list(self.schemes),
            "label": self.label,
            "claims": self.claims,
            "best_rows": self.best_rows,
            "rows": [
                {"signal": s, "vessel": v, "method": m, "values": list(x)}
                for s, v, m, x in self.rows
            ],
        }


def _paper_rows():
    for (err, method), values in PAPER_TABLE3.items():
        sig = {"y": "y", "x": "x", "|": "ve"}[err[0]]
        yield sig, int(err.strip("|")[-1]), method, values


FU2021 = Reference(
    title="Fu et al. 2021, Table 3",
    schemes=PAPER_SCHEMES,
    rows=tuple(_paper_rows()),
    label="paper",
    claims="fu2021",
    best_rows=16,
)
"""The paper's Table 3 and claim checks: what ``[reference] paper = "fu2021"`` declares."""


def reference_table(
    result: BatchResult | pd.DataFrame, reference: Reference, rmse: str = "integral"
) -> pd.DataFrame:
    """Our values beside a reference's, one row per row of the reference.

    Columns: error, method, then for each scheme of the reference our value
    (NaN where the scheme did not run or diverged) and ``"{label} {scheme}"``;
    ``"{first} vs {label}"`` (our first scheme's relative difference), ``"ours
    order"``, ``"{label} order"`` (best first) and ``"{first} best"`` (whether
    our first scheme is the lowest of ours). ``result`` is a BatchResult or a
    :func:`metrics_table`; ``rmse`` picks "integral" (sqrt(ISE)) or "mean".
    """
    import pandas as pd

    return pd.DataFrame(reference_records(result, reference, rmse))


def reference_records(
    result: BatchResult | pd.DataFrame | list[dict], reference: Reference, rmse: str = "integral"
) -> list[dict]:
    """The rows of :func:`reference_table` as dicts; ``result`` as there, or metrics records."""
    mt = metrics_records(result) if isinstance(result, BatchResult) else records(result)
    by = {}
    for r in mt:
        by.setdefault((r["scheme"], int(r["vessel"])), r)  # the first, as a DataFrame lookup
    label, first = reference.label, reference.schemes[0]
    rows = []
    for sig, vessel, method, ref in reference.rows:
        col = f"iae_{sig}" if method == "IAE" else f"rmse_{rmse}_{sig}"
        row = {"error": error_name(sig, vessel)}
        row["method"] = method if method == "IAE" else f"RMSE ({rmse})"
        ours = {}
        for k, scheme in enumerate(reference.schemes):
            sel = by.get((scheme, vessel))
            ok = sel is not None and not bool(sel["diverged"])
            ours[scheme] = float(sel[col]) if ok else np.nan
            row[scheme] = ours[scheme]
            row[f"{label} {scheme}"] = ref[k]
        row[f"{first} vs {label}"] = ours[first] / ref[0] - 1 if ref[0] else np.nan
        order = _order(ours)
        row["ours order"] = " < ".join(order)
        row[f"{label} order"] = " < ".join(_order(dict(zip(reference.schemes, ref, strict=True))))
        row[f"{first} best"] = bool(order) and order[0] == first
        rows.append(row)
    return rows


def table3(result: BatchResult, rmse: str = "integral") -> pd.DataFrame:
    """Our Table 3 beside the paper's (:func:`reference_table` with :data:`FU2021`).

    One row per (error, method) as in the paper; for each of the four schemes
    our value and the paper's, the relative difference of SC-ESO from the
    paper, and the ordering of the schemes in our row and the paper's (best
    first). ``rmse`` picks "integral" (sqrt(ISE), fits the paper) or "mean".
    """
    return reference_table(result, FU2021, rmse)
