"""Reading a sweep's results: only verified chunks (checksums in the store's index), as one
DataFrame sorted by run and vessel; their summary statistics are shoal.study.summary.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from shoal.study.spec import SweepResultsError

__all__ = [
    "load_results",
    "summarize",
]

# ---------------------------------------------------------------------------
# Reading and summarizing results
# ---------------------------------------------------------------------------


def load_results(folder: str | Path):
    """All verified rows of a results folder as a pandas DataFrame, sorted by run and vessel.

    This is the verified loader: every chunk the index lists is checked
    against its SHA-256, run range, row count and the sweep's fingerprint
    before its rows are used (``pandas.read_parquet(RESULTS)`` checks nothing).
    Chunks not done yet are absent.

    Raises:
        SweepResultsError: naming the folder and the chunk, for a chunk that does not
            verify, a chunk file the index does not list, no chunk done, or a run and
            vessel in two rows; the fix is to run the same ``shoal sweep`` again.
    """
    import pyarrow as pa

    from shoal.study.store import verified_tables

    folder = Path(folder)
    _, tables, _ = verified_tables(folder)
    if not tables:
        raise SweepResultsError(f"{folder}: no results yet (no chunk is done)")
    table = pa.concat_tables(tables)
    df = table.to_pandas().sort_values(["run", "vessel"], kind="stable").reset_index(drop=True)
    if df.duplicated(["run", "vessel"]).any():
        dup = df[df.duplicated(["run", "vessel"], keep=False)].iloc[0]
        raise SweepResultsError(
            f"{folder}: run {dup['run']}, vessel {dup['vessel']} appears more than once"
        )
    return df


def summarize(
    df,
    metrics: Sequence[str],
    by: Sequence[str] = (),
    *,
    grid: Sequence[str] | None = None,
    pool: bool = False,
):
    """Per scheme, grid point (and ``by`` columns) and metric: n, mean, std, quantiles, counts.

    Diverged runs and lost vessels are left out of the statistics and counted;
    ``pool=True`` pools every grid point. See :func:`shoal.study.summary.summarize`.
    """
    from shoal.study.summary import summarize as _summarize

    return _summarize(df, metrics, by, grid=grid, pool=pool)
