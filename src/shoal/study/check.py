"""Checking a sweep before it runs: every case of a small sweep, and a bounded, representative set
of a large one (every list and grid value, the extreme draws, cases spread over the sweep)
resolved through the scenario-file loader; the rest is checked as its chunk runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from shoal.scenario.schema import ScenarioFileError
from shoal.study.design import Parameter, Sweep, _case_data
from shoal.study.paths import _PathError, resolve_data
from shoal.study.sampling import sample_seed
from shoal.study.spec import SweepFileError, _q

__all__ = [
    "CHECK_ALL_CASES",
]

# ---------------------------------------------------------------------------
# Checking the cases
# ---------------------------------------------------------------------------


CHECK_ALL_CASES = 256
"""Sweeps of up to this many cases have every case resolved by :func:`load_sweep`."""
_CHECK_SPREAD = 64  # cases spread evenly over a larger sweep, besides its chosen ones
_CHECK_VALUES = 64  # values per list/grid parameter resolved (evenly spread, both ends)


def _spread(n: int, k: int) -> list[int]:
    """At most ``k`` indices spread evenly over range(n), first and last included."""
    if n <= k:
        return list(range(n))
    return sorted({int(i) for i in np.linspace(0, n - 1, k).round()})


def _cases_to_check(sweep: Sweep) -> list[int]:
    """The cases :func:`load_sweep` resolves: all of a small sweep, else a bounded set.

    For a larger sweep: every value of each list or grid parameter (up to
    _CHECK_VALUES of them, spread evenly, both ends included), at sample 0 with
    the other parameters at their first value; for each random parameter the
    samples that drew its smallest and its largest value (at grid point 0); and
    _CHECK_SPREAD cases spread evenly over the whole sweep. The rest are
    resolved as their chunk runs (:func:`run_chunk`).
    """
    n = sweep.n_cases
    if n <= CHECK_ALL_CASES:
        return list(range(n))
    cases: set[int] = set()
    lengths = [len(p.values) for p in sweep.grid_parameters]
    stride = sweep.samples * math.prod(lengths)
    for size in lengths:
        stride //= size  # cases between consecutive values of this parameter
        cases.update(i * stride for i in _spread(size, _CHECK_VALUES))
    cases.update(sweep.draw_extremes)
    cases.update(_spread(n, _CHECK_SPREAD))
    return sorted(cases)


def _case_problem(
    sweep_params: Sequence[Parameter], exc: Exception, values: Mapping, point: int, sample: int
) -> list[tuple[str, str]]:
    """The loader's problems with one case, each under the parameter that caused it."""
    if isinstance(exc, _PathError):
        return [("parameters", f"case (grid point {point}, sample {sample}): {exc}")]
    by_leaf = {leaf: p for p in sweep_params for leaf in p.leaves}
    out, shown_owners = [], set()
    for f, msg in exc.problems:
        trail = tuple(f.split("."))
        owner = next(
            (
                p
                for leaf, p in by_leaf.items()
                if trail[: len(leaf)] == leaf or leaf[: len(trail)] == trail
            ),
            None,
        )
        where = owner.field if owner else "parameters"
        if where in shown_owners:
            continue  # one line per parameter and case (not one per axis)
        shown_owners.add(where)
        shown = (
            f"{owner.name} = {_q(values[owner.name])}"
            if owner
            else ", ".join(f"{k} = {_q(v)}" for k, v in values.items())
        )
        out.append((where, f"{shown} (grid point {point}, sample {sample}) gives {f}: {msg}"))
    return out


def _check_cases(sweep: Sweep, max_problems: int = 5) -> None:
    """Resolve the cases of :func:`_cases_to_check`; sets ``sweep.checked_cases``."""
    problems: list[tuple[str, str]] = []
    bad = 0
    assignments = sweep._assignments()
    cases = _cases_to_check(sweep)
    for case in cases:
        values = sweep.design_values(case)
        try:
            seed = sample_seed(sweep.seed, case % sweep.samples)
            data = _case_data(sweep.base, assignments, values, sample_seed=seed)
            scenario = resolve_data(data, sweep.scenario_source)
        except (_PathError, ScenarioFileError) as exc:
            bad += 1
            if len(problems) < max_problems:
                point, sample = divmod(case, sweep.samples)
                problems.extend(_case_problem(sweep.parameters, exc, values, point, sample))
            continue
        names = tuple(s.name for s in scenario.schemes)
        if names != sweep.scheme_names:  # pragma: no cover (schemes cannot be varied)
            problems.append(("parameters", f"case {case} changes the schemes to {names}"))
        expected = sweep.vessels_per_point[case // sweep.samples]
        if len(scenario.vessels) != expected:  # pragma: no cover (_vessel_counts knows)
            problems.append(("parameters", f"case {case}: unexpected number of vessels"))
    sweep.checked_cases = len(cases)
    if problems:
        if bad > max_problems:
            problems.append(
                ("parameters", f"... {bad} of the {len(cases)} cases checked are bad in all")
            )
        raise SweepFileError(sweep.source, problems)


def _vessel_counts(sweep: Sweep, base_count: int) -> np.ndarray:
    """Vessels per grid point, without resolving the cases.

    Only a list or grid parameter whose path is ``vessels`` itself can change the
    count (a random one draws numbers, which the loader rejects there), so the
    count is the base scenario's except where such a parameter gives a list.
    """
    counts = np.full(sweep.n_points, base_count, dtype=np.int64)
    grid = sweep.grid_parameters
    lengths = [len(p.values) for p in grid]
    for j, p in enumerate(grid):
        if ("vessels",) not in p.leaves or p.operation != "set":
            continue
        per_value = np.array([len(v) if isinstance(v, list) else base_count for v in p.values])
        stride = math.prod(lengths[j + 1 :])
        counts = per_value[(np.arange(sweep.n_points) // stride) % lengths[j]]
    return counts
