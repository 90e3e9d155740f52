"""Statistics of a sweep's result rows: per grid point, with diverged runs and lost vessels
masked out and counted.

:func:`summarize` groups the rows (runs x vessels) by scheme and every grid or
list parameter (the Monte-Carlo draws of one grid point are pooled), or only by
scheme with ``pool=True``, and gives per group and metric: n, mean, std,
median, the 5th, 25th, 75th and 95th percentiles, and the counts and rates of
diverged runs and lost vessels. A row is left out of the statistics when its
run diverged, its vessel was lost (a ``lost`` column, where the results have
one) or its value is not finite.

:func:`choose_heatmap` decides which two grid parameters a heatmap is drawn
over, and refuses (:class:`SummaryChoiceError`, naming the parameters and the
options that choose) when more vary than a heatmap shows.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "MAX_FACETS",
    "QUANTILES",
    "SummaryChoiceError",
    "HeatmapChoice",
    "choose_heatmap",
    "format_value",
    "grid_columns",
    "lost_mask",
    "parse_at",
    "select_at",
    "summarize",
    "varying",
]

QUANTILES = {"p5": 0.05, "p25": 0.25, "median": 0.5, "p75": 0.75, "p95": 0.95}
"""The quantiles of each group (linear interpolation, as numpy.percentile)."""
MAX_FACETS = 4
"""Most values of a third grid parameter that heatmaps are faceted by (one row each)."""

_IDENTITY = ("run", "point", "sample", "seed", "scheme", "vessel", "diverged", "diverged_at")
_LOST = ("lost", "time_lost")  # per-vessel flags of shoal.metrics_table, not parameters


class SummaryChoiceError(ValueError):
    """A summary or figure the options do not determine; the message names the fix."""


def format_value(v) -> str:
    """A value of a table cell or group key as text: numbers to 4 significant digits."""
    if v is None:
        return "-"
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return f"{float(v):.4g}" if math.isfinite(v) else "-"
    return str(v)


def lost_mask(df):
    """The rows whose vessel was lost (a boolean Series), or None where there is no ``lost``.

    The ``lost`` column may hold booleans or numbers (1 lost, 0 kept); a
    missing value counts as not lost.
    """
    if "lost" not in df.columns:
        return None
    import pandas as pd

    x = np.asarray(df["lost"].to_numpy(dtype=float, na_value=np.nan), dtype=float)
    return pd.Series(np.isfinite(x) & (x != 0), index=df.index, name="lost")


def grid_columns(df, metrics: Sequence[str] = ()) -> list[str]:
    """The parameter columns that are constant within each grid point (needs ``point``).

    Used where no manifest names the grid parameters: a random parameter
    varies within a point, a grid or list parameter does not.
    """
    if "point" not in df.columns:
        return []
    skip = {*_IDENTITY, *_LOST, *metrics}
    out = []
    for c in df.columns:
        if c in skip:
            continue
        if (df.groupby("point", sort=False)[c].nunique(dropna=False) <= 1).all():
            out.append(c)
    return out


def varying(df, grid: Sequence[str]) -> list[str]:
    """The grid parameters among ``grid`` that take more than one value in ``df``."""
    return [g for g in grid if g in df.columns and df[g].nunique(dropna=False) > 1]


def _sorted_groups(out, keys: Sequence[str], schemes: Sequence[str]):
    out = out.assign(_order=out["scheme"].map({s: i for i, s in enumerate(schemes)}))
    try:  # numbers ascending; a column of mixed types keeps the order of appearance
        out = out.sort_values(["_order", *keys[1:]], kind="stable")
    except TypeError:
        out = out.sort_values("_order", kind="stable")
    return out.drop(columns="_order")


def summarize(
    df,
    metrics: Sequence[str],
    by: Sequence[str] = (),
    *,
    grid: Sequence[str] | None = None,
    pool: bool = False,
):
    """Statistics per scheme, grid point (and ``by`` columns) and metric.

    Args:
        df: result rows (runs x vessels), as :func:`shoal.study.results.load_results` gives.
        metrics: the metric columns to summarize.
        by: further columns to group by (e.g. ``vessel``).
        grid: the grid and list parameters (a sweep's manifest ``grid``); None: the
            parameter columns constant within each ``point``.
        pool: group by scheme (and ``by``) only, pooling every grid point.

    Returns:
        A DataFrame, one row per group and metric: the group keys, ``metric``,
        ``n`` (rows used), ``mean``, ``std`` (ddof 1), ``median``, ``p5``, ``p25``,
        ``p75``, ``p95``, ``runs``, ``n_diverged`` (runs), ``divergence_rate``
        (of runs), ``n_lost`` (vessel rows of runs that did not diverge; missing
        without a ``lost`` column) and ``lost_rate`` (of those rows; NaN without
        one). Units are the metrics' own.
    """
    import pandas as pd

    if grid is None:
        grid = grid_columns(df, metrics)
    keys = ["scheme"]
    for k in ([] if pool else list(grid)) + list(by):
        if k in df.columns and k not in keys:
            keys.append(k)
    cols = [df[k] for k in keys]
    diverged = df["diverged"].fillna(False).astype(bool)
    lost = lost_mask(df)
    use = ~diverged if lost is None else ~diverged & ~lost

    def grouped(series):
        return series.groupby(cols, sort=False, dropna=False)

    runs = grouped(df["run"]).nunique().rename("runs")
    div = grouped(df["run"].where(diverged)).nunique().rename("n_diverged")
    counts = pd.concat([runs, div], axis=1)
    counts["divergence_rate"] = counts["n_diverged"] / counts["runs"]
    if lost is None:
        counts["n_lost"] = pd.array([pd.NA] * len(counts), dtype="Int64")
        counts["lost_rate"] = math.nan
    else:
        kept_rows = grouped(~diverged).sum()
        counts["n_lost"] = grouped(lost & ~diverged).sum().astype("Int64")
        counts["lost_rate"] = (counts["n_lost"] / kept_rows.where(kept_rows > 0)).astype(float)
    parts = []
    for m in metrics:
        x = df[m].astype(float)
        x = x.where(use & np.isfinite(x))
        g = grouped(x)
        stats = pd.DataFrame({"n": g.count(), "mean": g.mean(), "std": g.std(ddof=1)})
        for name, q in QUANTILES.items():
            stats[name] = g.quantile(q)
        stats = stats.join(counts)
        stats.insert(0, "metric", m)
        parts.append(stats)
    order = ["metric", "n", "mean", "std", "median", "p5", "p25", "p75", "p95", "runs",
             "n_diverged", "divergence_rate", "n_lost", "lost_rate"]  # fmt: skip
    if not parts:
        return pd.DataFrame(columns=[*keys, *order])
    out = pd.concat(parts).reset_index()
    out.columns = [*keys, *out.columns[len(keys) :]]
    out = out[[*keys, *order]]
    out["n"] = out["n"].astype(int)
    out["runs"] = out["runs"].astype(int)
    out["n_diverged"] = out["n_diverged"].astype(int)
    out = _sorted_groups(out, keys, list(dict.fromkeys(df["scheme"])))
    # a stable sort keeps the metrics in the order asked within a group
    return out.reset_index(drop=True)


# ---------------------------------------------------------------------------
# Which figures: heatmap axes, facets and fixed values
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class HeatmapChoice:
    """Two grid parameters (``x``, ``y``), an optional ``facet`` one, the ``at`` values fixed."""

    x: str
    y: str
    facet: str | None = None
    at: Mapping[str, object] = field(default_factory=dict)


def parse_at(items: Sequence[str] | None, grid: Sequence[str], df) -> dict:
    """``C=value`` options as {column: the value of the results it matches}.

    Raises:
        SummaryChoiceError: naming the option, for a column that is not a grid
            parameter or a value the results do not hold (with the values they hold).
    """
    out = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise SummaryChoiceError(f"--at expects PARAMETER=VALUE, got {item!r}")
        if name not in grid or name not in df.columns:
            raise SummaryChoiceError(
                f"--at {name}: not a grid parameter of these results; grid parameters: "
                + (", ".join(grid) or "none")
            )
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        held = list(dict.fromkeys(df[name].dropna()))
        match = [v for v in held if _same(v, value)]
        if not match:
            shown = ", ".join(format_value(v) for v in held[:12]) + (" ..." * (len(held) > 12))
            raise SummaryChoiceError(
                f"--at {name}={text.strip()}: no result has this value; {name} takes {shown}"
            )
        out[name] = match[0]
    return out


def _same(held, value) -> bool:
    if isinstance(held, str) or isinstance(value, str):
        return str(held) == str(value)
    try:
        return bool(np.isclose(float(held), float(value), rtol=1e-9, atol=0.0))
    except (TypeError, ValueError):
        return held == value


def select_at(df, at: Mapping[str, object]):
    """The rows of ``df`` at the fixed values ``at`` ({column: value})."""
    keep = np.ones(len(df), dtype=bool)
    for name, value in at.items():
        keep &= df[name].map(lambda v, value=value: _same(v, value)).to_numpy(dtype=bool)
    return df[keep]


def choose_heatmap(
    df, grid: Sequence[str], heatmap: str | None = None, at: Mapping[str, object] | None = None
) -> HeatmapChoice | None:
    """The heatmap to draw, or None where fewer than two grid parameters vary.

    Without ``heatmap``: the two varying grid parameters; with three, faceted
    by the one of at most :data:`MAX_FACETS` values (the fewest). ``heatmap``
    ("A,B") names the axes; every other varying parameter must then be fixed
    with ``at`` or be the one facet.

    Raises:
        SummaryChoiceError: naming the varying parameters and the options that choose.
    """
    at = dict(at or {})
    free = [g for g in varying(df, grid) if g not in at]
    if heatmap is None:
        if len(free) < 2:
            return None
        if len(free) == 2:
            return HeatmapChoice(free[0], free[1], None, at)
        if len(free) == 3:
            facet = min(free, key=lambda g: df[g].nunique())
            if df[facet].nunique() <= MAX_FACETS:
                x, y = (g for g in free if g != facet)
                return HeatmapChoice(x, y, facet, at)
        a, b, *rest = free
        fix = " ".join(f"--at {r}=VALUE" for r in rest)
        raise SummaryChoiceError(
            f"no heatmap: {len(free)} grid parameters vary ({', '.join(free)}) and a heatmap "
            f"shows two (and facets by a third of at most {MAX_FACETS} values); choose, "
            f"e.g. --heatmap {a},{b} {fix}"
        )
    names = [n.strip() for n in heatmap.split(",")]
    if len(names) != 2 or len(set(names)) != 2:
        raise SummaryChoiceError(f"--heatmap expects two parameters, A,B; got {heatmap!r}")
    bad = [n for n in names if n not in free]
    if bad:
        raise SummaryChoiceError(
            f"--heatmap {heatmap}: {', '.join(bad)} is not a grid parameter that varies here; "
            "those that do: " + (", ".join(free) or "none")
        )
    rest = [g for g in free if g not in names]
    if not rest:
        return HeatmapChoice(names[0], names[1], None, at)
    if len(rest) == 1 and df[rest[0]].nunique() <= MAX_FACETS:
        return HeatmapChoice(names[0], names[1], rest[0], at)
    fix = " ".join(f"--at {r}=VALUE" for r in rest)
    verb, them = ("varies", "it") if len(rest) == 1 else ("vary", "them")
    raise SummaryChoiceError(
        f"--heatmap {heatmap}: {', '.join(rest)} also {verb}; fix {them} with {fix}"
    )
