"""Scoring one set of tuned values: its draws as one engine batch (:func:`evaluate`, a pure
function of a picklable :class:`TrialTask`, so it runs here or on a Dask worker), and the
objectives and constraints from the per-draw metrics (:func:`score`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["TrialTask", "Score", "trial_task", "evaluate", "score", "draw_values"]


@dataclass(frozen=True)
class TrialTask:
    """The work of one trial, in plain data (pickled to Dask workers).

    Attributes:
        base: the scenario data (the tune's [set] applied).
        source: the base scenario file (for messages).
        assignments: per parameter ``(name, leaves, operation)``: tuned values, then draws.
        values: per draw, the value of every parameter in ``assignments`` order.
        samples: the sample index of each draw.
        seeds: the seed of each draw's sample (its sea, where the tune's [set] has
            ``environment.seed = "sample"``).
        scheme: the index of the scheme scored.
        metrics: metric columns to keep.
        threads: engine threads (None: all cores).
    """

    base: dict
    source: str
    assignments: tuple
    values: tuple
    samples: tuple
    seeds: tuple
    scheme: int
    metrics: tuple[str, ...]
    threads: int | None = None


def trial_task(tune, params: Mapping[str, Any], which: str = "train", threads=None) -> TrialTask:
    """The :class:`TrialTask` of ``params`` (by label) on the ``train`` or ``held_out`` draws."""
    from shoal.study.sampling import sample_seed

    tuned = tuple(params[label] for label in tune.labels)
    draws = tune.draws(which)
    values = tuple(tuned + tuple(float(x) for x in row) for row in draws)
    if not values:  # no draws: one run of the nominal scenario
        values = (tuned,)
    assignments = tuple((p.name, p.leaves, p.operation) for p in tune.sweep.parameters)
    samples = tuple(int(s) for s in tune.samples_of(which)) or (0,)
    # the tuned values go by their labels; the sweep names them the same (spec._sweep_text)
    return TrialTask(
        base=tune.sweep.base,
        source=tune.sweep.scenario_source,
        assignments=assignments,
        values=values,
        samples=samples,
        seeds=tuple(sample_seed(tune.sweep.seed, s) for s in samples),
        scheme=tune.scheme_index,
        metrics=tune.metrics,
        threads=threads,
    )


def evaluate(task: TrialTask):
    """Simulate every draw of ``task`` (one engine call per set of simulation options) and
    return a pandas DataFrame: one row per draw and vessel, ``draw``, ``sample``, ``vessel``,
    ``diverged`` and the metrics.

    A pure function of the task: the same task gives the same numbers anywhere.

    Raises:
        shoal.study.spec.SweepCaseError: a draw the scenario loader rejects (naming it).
    """
    import pandas as pd

    from shoal.engine.simulation import simulate
    from shoal.report.metrics import metrics_table
    from shoal.scenario.schema import ScenarioFileError
    from shoal.study.design import _case_data
    from shoal.study.paths import _PathError, resolve_data
    from shoal.study.spec import SweepCaseError

    names = [name for name, _, _ in task.assignments]
    groups: dict[Any, list[tuple[int, Any]]] = {}
    for j, row in enumerate(task.values):
        vals = dict(zip(names, row, strict=True))
        try:
            data = _case_data(task.base, task.assignments, vals, sample_seed=task.seeds[j])
            scenario = resolve_data(data, task.source)
        except (ScenarioFileError, _PathError) as exc:
            problems = getattr(exc, "problems", None) or [("(scenario)", str(exc))]
            raise SweepCaseError(
                task.source,
                [(f, f"draw {j} (sample {task.samples[j]}): {m}") for f, m in problems],
            ) from None
        opts = dataclasses.replace(scenario.options, record_interval=0.0, threads=task.threads)
        groups.setdefault(opts, []).append((j, scenario.run_for(scenario.schemes[task.scheme])))
    frames = []
    for opts, items in groups.items():
        result = simulate([run for _, run in items], opts)
        mt = metrics_table(result)
        draw_of = np.array([j for j, _ in items])
        part = pd.DataFrame(
            {
                "draw": draw_of[mt["run"].to_numpy(dtype=int)],
                "vessel": mt["vessel"].to_numpy(dtype=int),
                "diverged": mt["diverged"].to_numpy(dtype=bool),
            }
        )
        for m in task.metrics:
            part[m] = mt[m].to_numpy(dtype=float)
        frames.append(part)
    df = pd.concat(frames, ignore_index=True).sort_values(["draw", "vessel"], kind="stable")
    df.insert(1, "sample", np.asarray(task.samples)[df["draw"].to_numpy()])
    return df.reset_index(drop=True)


def draw_values(df, metric: str, vessels: str, worst: float) -> np.ndarray:
    """Per draw, ``metric`` combined over the vessels (max, mean, sum, min).

    A draw whose run diverged (or whose metric is not a number) gets ``worst``
    (+inf or -inf: the bad side of the quantity); ``lost`` and ``diverged`` are 1 there.
    """
    n = int(df["draw"].max()) + 1
    div = df.groupby("draw")["diverged"].any().reindex(range(n), fill_value=True).to_numpy()
    if metric == "diverged":
        return div.astype(float)
    col = df[metric].astype(float)
    if metric == "lost":
        col = col.where(~df["diverged"], 1.0)
    agg = {"max": "max", "mean": "mean", "sum": "sum", "min": "min"}[vessels]
    per = col.groupby(df["draw"]).agg(agg).reindex(range(n)).to_numpy(dtype=float)
    if metric == "lost":
        return np.where(np.isfinite(per), per, 1.0)
    bad = div | ~np.isfinite(per)
    return np.where(bad, worst, per)


def _statistic(x: np.ndarray, statistic: str, q: float | None) -> float:
    if statistic == "mean":
        return float(np.mean(x))
    if statistic == "median":
        return float(np.quantile(x, 0.5, method="inverted_cdf"))
    if statistic == "max":
        return float(np.max(x))
    if statistic == "min":
        return float(np.min(x))
    if statistic == "std":
        return float(np.std(x)) if np.all(np.isfinite(x)) else math.inf
    # inverted_cdf: an observed value (never an interpolation with an infinite one)
    return float(np.quantile(x, q, method="inverted_cdf"))


@dataclass(frozen=True)
class Score:
    """What one set of tuned values scored on a set of draws.

    Attributes:
        values: the objectives, in file order (inf where the statistic takes a diverged draw).
        constraints: per constraint, its statistic.
        violations: per constraint, how far outside its bounds (<= 0: met), for Optuna.
        feasible: every constraint met.
        lost_rate: the fraction of draws in which a vessel was lost (or the run diverged).
        diverged: draws whose run diverged.
        draws: the number of draws.
    """

    values: tuple[float, ...]
    constraints: tuple[float, ...]
    violations: tuple[float, ...]
    feasible: bool
    lost_rate: float
    diverged: int
    draws: int

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


_BIG = 1e300  # a violation by an infinite statistic, as a number Optuna can compare


def score(tune, df, params: Mapping[str, Any] | None = None) -> Score:
    """The objectives and constraints of ``tune`` over the per-draw metrics ``df`` (and the
    tuned values ``params``, by label, for an objective on a tuned value)."""
    values = []
    for o in tune.spec.objectives:
        if o.parameter is not None:
            if params is None:
                raise ValueError(f"the objective on {o.parameter} needs the tuned values")
            values.append(float(params[o.parameter]))
            continue
        worst = math.inf if o.direction == "minimize" else -math.inf
        x = draw_values(df, o.metric, o.vessels, worst)
        values.append(_statistic(x, o.statistic, o.quantile))
    stats, viol = [], []
    for c in tune.spec.constraints:
        worst = math.inf if c.max is not None else -math.inf
        x = draw_values(df, c.metric, c.vessels, worst)
        s = _statistic(x, c.statistic, c.quantile)
        v = -math.inf
        if c.max is not None:
            v = max(v, s - c.max)
        if c.min is not None:
            v = max(v, c.min - s)
        stats.append(s)
        viol.append(float(min(max(v, -_BIG), _BIG)))
    lost = draw_values(df, "lost", "max", 1.0)
    div = draw_values(df, "diverged", "max", 1.0)
    return Score(
        values=tuple(values),
        constraints=tuple(stats),
        violations=tuple(viol),
        feasible=all(v <= 0 for v in viol),
        lost_rate=float(np.mean(lost > 0)),
        diverged=int(div.sum()),
        draws=int(len(lost)),
    )


def objective_text(tune, values: Sequence[float]) -> str:
    """``p90(max iae_position) = 12.3`` for each objective."""
    return ", ".join(
        f"{o.short()} = {v:.4g}" for o, v in zip(tune.spec.objectives, values, strict=True)
    )
