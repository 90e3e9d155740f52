"""Performance metrics (Fu et al. 2021, Table 3; the claim checks of
docs/reading-of-the-paper.md#claims).

Definitions over [0, T], for a signal e(t) (a component of eta_e, or |v_e|)::

    IAE            = integral |e| dt
    ISE            = integral e^2 dt
    RMSE (mean)    = sqrt(ISE / T)        the paper's written definition
    RMSE (integral)= sqrt(ISE)            the one that fits the paper's numbers

The engine accumulates these at every RK4 step with the trapezoidal rule
(:mod:`shoal.simulation`); :func:`metrics_table` turns the accumulators into
named metrics. The functions :func:`iae`, :func:`ise`, ... compute the same
from recorded time series (used to check the engine and for users' own data).
Time to formation is the last time the position error |(x_e, y_e)| was above
the threshold (NaN if it still is at the end); the saturated fraction is the
share of time a commanded force was at or beyond its limit.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .simulation import METRIC_FIELDS, BatchResult

__all__ = [
    "iae",
    "ise",
    "rmse_mean",
    "rmse_integral",
    "time_to_formation",
    "min_pairwise_distance",
    "saturated_fraction",
    "metrics_table",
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


def metrics_table(result: BatchResult) -> pd.DataFrame:
    """One row per (run, vessel) with every metric, named and in SI units.

    Columns: scheme, vessel (1-based), diverged; iae_*, ise_*, rmse_mean_*,
    rmse_integral_* for * in x, y, psi, ve; iae_position; peak_tau_*,
    peak_tau_c_*, mean_abs_tau_*, saturated_fraction_* for u, v, r;
    time_to_formation; min_distance; est_mean, est_rms, est_max_after,
    est_mean_after, est_fraction_below_after (|theta_hat - theta| in N, 'after'
    meaning after options.transient).
    """
    opts = result.options
    T = opts.n_steps * opts.dt
    rows = []
    f = {name: i for i, name in enumerate(METRIC_FIELDS)}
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
            rows.append(row)
    return pd.DataFrame(rows)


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


def table3(result: BatchResult, rmse: str = "integral") -> pd.DataFrame:
    """Our Table 3 beside the paper's.

    One row per (error, method) as in the paper; for each of the four schemes
    our value and the paper's, the relative difference of SC-ESO from the
    paper, and the ordering of the schemes in our row and the paper's (best
    first). ``rmse`` picks "integral" (sqrt(ISE), fits the paper) or "mean".
    """
    mt = metrics_table(result)
    present = [s for s in PAPER_SCHEMES if s in set(mt["scheme"])]
    rows = []
    for (err, method), paper in PAPER_TABLE3.items():
        sig = {"y": "y", "x": "x", "|": "ve"}[err[0]]
        vessel = int(err.strip("|")[-1])
        col = f"iae_{sig}" if method == "IAE" else f"rmse_{rmse}_{sig}"
        row = {"error": err, "method": method if method == "IAE" else f"RMSE ({rmse})"}
        ours = {}
        for k, scheme in enumerate(PAPER_SCHEMES):
            sel = mt[(mt["scheme"] == scheme) & (mt["vessel"] == vessel)]
            value = float(sel[col].iloc[0]) if len(sel) else np.nan
            ours[scheme] = value
            row[scheme] = value
            row[f"paper {scheme}"] = paper[k]
        row["SC-ESO vs paper"] = ours["SC-ESO"] / paper[0] - 1 if "SC-ESO" in present else np.nan
        finite = {s: v for s, v in ours.items() if np.isfinite(v)}
        row["ours order"] = " < ".join(sorted(finite, key=finite.get))
        row["paper order"] = " < ".join(
            s for _, s in sorted(zip(paper, PAPER_SCHEMES, strict=True))
        )
        row["SC-ESO best"] = bool(finite) and min(finite, key=finite.get) == "SC-ESO"
        rows.append(row)
    return pd.DataFrame(rows)
