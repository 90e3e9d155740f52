"""A tune's outputs: the best trial (or the Pareto front) scored again on held-out draws
beside the scenario's own values, the optimisation history, the parameter importances,
figures, and the tuned scenario as a file ``shoal run`` takes. Written whole into
``RESULTS/outputs/`` (:func:`shoal.safety.atomic_folder`; checksums in its marker).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shoal.tune.objective import Score, evaluate, objective_text, score, trial_task

__all__ = [
    "OUTPUTS",
    "TunedResult",
    "best_trials",
    "pareto_front",
    "tuned_scenario_data",
    "summarize_tune",
    "write_outputs",
    "MAX_FRONT_HELD_OUT",
]

OUTPUTS = "outputs"
"""The subfolder of a tune's results folder that holds its outputs."""
MAX_FRONT_HELD_OUT = 20
"""Most Pareto-front trials scored again on the held-out draws (spread along the front)."""


@dataclass
class TunedResult:
    """A tune's result: the best trials, and what they and the baseline score.

    Attributes:
        best: per best trial (one, or the Pareto front), ``(number, params, train values)``.
        held_out: per best trial (same order, up to MAX_FRONT_HELD_OUT), its held-out Score.
        baseline: the scenario's own values of the tuned parameters (by label), or None
            where the scenario has no one value there.
        baseline_train, baseline_held_out: their Scores (None without a baseline).
        feasible: whether the best trials met every constraint on the training draws.
        importances: per objective, parameter -> importance (Optuna's PED-ANOVA), or a note
            why none.
    """

    best: list = field(default_factory=list)
    held_out: list = field(default_factory=list)
    baseline: dict | None = None
    baseline_train: Score | None = None
    baseline_held_out: Score | None = None
    feasible: bool = True
    importances: list = field(default_factory=list)
    train_scores: dict = field(default_factory=dict)  # trial number -> Score on the tuned draws


def _complete(study):
    from optuna.trial import TrialState

    return [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]


def _feasible(t) -> bool:
    return bool(t.user_attrs.get("feasible", True))


def _violation(t) -> float:
    return float(sum(max(0.0, v) for v in t.user_attrs.get("constraints", ())))


def _signed(values: Sequence[float], directions: Sequence[str]) -> np.ndarray:
    """Values turned so that lower is better on every objective."""
    return np.array([v if d == "minimize" else -v for v, d in zip(values, directions, strict=True)])


def pareto_front(trials: list, directions: Sequence[str]) -> list:
    """The trials no other trial dominates (lower-is-better after turning maximized ones),
    in trial order; ties (equal values) all kept."""
    pts = [_signed(t.values, directions) for t in trials]
    out = []
    for i, a in enumerate(pts):
        dominated = any(np.all(b <= a) and np.any(b < a) for j, b in enumerate(pts) if j != i)
        if not dominated:
            out.append(trials[i])
    return sorted(out, key=lambda t: t.number)


def best_trials(study, tune) -> tuple[list, bool]:
    """The best feasible trial (one objective; the lowest number wins ties) or the Pareto
    front of the feasible trials; with no feasible trial, the least violating ones and False.
    """
    done = _complete(study)
    if not done:
        return [], False
    ok = [t for t in done if _feasible(t)]
    feasible = bool(ok)
    if not ok:
        least = min(_violation(t) for t in done)
        ok = [t for t in done if _violation(t) == least]
    if len(tune.directions) == 1:
        sign = 1.0 if tune.directions[0] == "minimize" else -1.0
        return [min(ok, key=lambda t: (sign * t.values[0], t.number))], feasible
    return pareto_front(ok, tune.directions), feasible


def _spread(items: list, k: int) -> list:
    if len(items) <= k:
        return list(items)
    idx = sorted({int(i) for i in np.linspace(0, len(items) - 1, k).round()})
    return [items[i] for i in idx]


def _score_of(tune, params: dict, which: str, threads=None) -> Score:
    return score(tune, evaluate(trial_task(tune, params, which, threads)), params)


def _importances(study, tune) -> list:
    import optuna

    done = _complete(study)
    out = []
    for j in range(len(tune.directions)):
        if len(tune.labels) == 1:
            out.append({tune.labels[0]: 1.0})
            continue
        if len(done) < 2:
            out.append(f"needs at least 2 complete trials; has {len(done)}")
            continue
        sign = 1.0 if tune.directions[j] == "minimize" else -1.0  # PED-ANOVA: lower is better
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # its note that lower targets are better
                imp = optuna.importance.get_param_importances(
                    study,
                    # PED-ANOVA: needs no scikit-learn (fANOVA does), draws nothing at random
                    evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                    # PED-ANOVA ranks the trials: an infinite value (a diverged draw) ranks last
                    target=lambda t, j=j, sign=sign: min(max(sign * t.values[j], -1e300), 1e300),
                )
        except (ValueError, RuntimeError, TypeError, ImportError) as exc:
            out.append(f"not computed: {exc}")
            continue
        out.append({k: float(v) for k, v in imp.items()})
    return out


def summarize_tune(study, tune, *, threads=None, held_out: bool = True) -> TunedResult:
    """The best trials, scored again on the held-out draws, beside the baseline."""
    best, feasible = best_trials(study, tune)
    res = TunedResult(feasible=feasible)
    res.best = [(t.number, dict(t.params), list(t.values)) for t in best]
    for t in best:
        sc = t.user_attrs.get("shoal.score")
        if isinstance(sc, dict):
            res.train_scores[t.number] = Score(**{k: tuple(v) if isinstance(v, list) else v
                                                  for k, v in sc.items()})  # fmt: skip
    res.importances = _importances(study, tune)
    if held_out and tune.held_out:
        for number, params, _ in _spread(res.best, MAX_FRONT_HELD_OUT):
            res.held_out.append((number, _score_of(tune, params, "held_out", threads)))
    if len(tune.baseline) == len(tune.labels):
        res.baseline = dict(tune.baseline)
        res.baseline_train = _score_of(tune, res.baseline, "train", threads)
        if held_out and tune.held_out:
            res.baseline_held_out = _score_of(tune, res.baseline, "held_out", threads)
    return res


def tuned_scenario_data(tune, params: dict) -> dict:
    """The scenario data with the tuned values applied (the tune's [set] included)."""
    import copy

    from shoal.study.paths import apply_value

    data = copy.deepcopy(tune.sweep.base)
    for p, label in zip(tune.tuned, tune.labels, strict=True):
        apply_value(data, p.leaves, params[label], p.operation)
    data["name"] = f"{data.get('name', 'scenario')}-tuned"[:80]
    return data


def _tuned_toml(tune, number: int, params: dict) -> str:
    from shoal.scenario.toml import to_toml

    head = [
        f"# The scenario of the tune {tune.name!r} with the values of its best trial ({number}):",
        *(f"#   {label} = {params[label]!r}" for label in tune.labels),
        "# Run it with: shoal run tuned.toml",
        "",
    ]
    text = to_toml(tuned_scenario_data(tune, params))
    return "\n".join(h.replace("\n", " ") for h in head) + text


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else ("-inf" if x < 0 else "nan")
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x


def _best_record(tune, res: TunedResult, df) -> dict:
    held = dict(res.held_out)
    best = []
    for number, params, values in res.best:
        h = held.get(number)
        best.append(
            {
                "trial": number,
                "params": params,
                "objectives_train": values,
                "objectives_held_out": list(h.values) if h else None,
                "held_out": h.as_dict() if h else None,
            }
        )
    return _jsonable(
        {
            "tune": tune.name,
            "scheme": tune.scheme_name,
            "objectives": [o.model_dump(mode="json") for o in tune.spec.objectives],
            "constraints": [c.model_dump(mode="json") for c in tune.spec.constraints],
            "samples": tune.spec.samples,
            "held_out_samples": tune.held_out,
            "held_out_first_sample": int(tune.samples_of("held_out")[0]) if tune.held_out else None,
            "feasible": res.feasible,
            "best": best,
            "baseline": {
                "params": res.baseline,
                "train": res.baseline_train.as_dict() if res.baseline_train else None,
                "held_out": res.baseline_held_out.as_dict() if res.baseline_held_out else None,
            },
            "importances": res.importances,
            "trials": {
                "complete": int((df["state"] == "COMPLETE").sum()) if len(df) else 0,
                "failed": int((df["state"] == "FAIL").sum()) if len(df) else 0,
                "requeued": int(df["requeue_of"].notna().sum()) if len(df) else 0,
            },
            "fingerprint": tune.fingerprint,
        }
    )


def _figures(tune, df, res: TunedResult, folder: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shoal.usertext import figure_text, mathtext_safe

    written = []
    done = df[df["state"] == "COMPLETE"]
    with figure_text():
        n_obj = len(tune.directions)
        fig, axes = plt.subplots(n_obj, 1, figsize=(7, 3 * n_obj), squeeze=False)
        for j, o in enumerate(tune.spec.objectives):
            ax = axes[j, 0]
            y = done[f"value_{j + 1}"].astype(float).to_numpy()
            x = done["number"].to_numpy()
            feas = done["feasible"].fillna(True).astype(bool).to_numpy()
            ax.plot(x[feas], y[feas], "o", ms=4, label="feasible trial")
            if (~feas).any():
                ax.plot(x[~feas], y[~feas], "x", ms=4, color="grey", label="infeasible")
            if feas.any():
                yy = np.where(feas & np.isfinite(y), y, np.nan)
                if o.direction == "minimize":
                    run = np.fmin.accumulate(np.where(np.isnan(yy), np.inf, yy))
                else:
                    run = np.fmax.accumulate(np.where(np.isnan(yy), -np.inf, yy))
                ax.step(x, np.where(np.isfinite(run), run, np.nan), where="post", label="best")
            finite = y[np.isfinite(y)]
            if finite.size and finite.min() > 0 and finite.max() > 100 * finite.min():
                ax.set_yscale("log")  # lost vessels cost orders of magnitude: show both
            ax.set_xlabel("trial")
            ax.set_ylabel(mathtext_safe(o.short()))
            ax.legend(fontsize=8)
        axes[0, 0].set_title(mathtext_safe(f"{tune.name}: optimisation history"))
        fig.tight_layout()
        fig.savefig(folder / "history.png", dpi=110)
        plt.close(fig)
        written.append("history.png")

        if n_obj >= 2:
            fig, ax = plt.subplots(figsize=(6, 5))
            ax.plot(done["value_1"], done["value_2"], "o", ms=4, alpha=0.5, label="trials")
            front = [n for n, _, _ in res.best]
            f = done[done["number"].isin(front)].sort_values("value_1")
            ax.plot(f["value_1"], f["value_2"], "o-", color="C3", label="Pareto front")
            ax.set_xlabel(mathtext_safe(tune.spec.objectives[0].short()))
            ax.set_ylabel(mathtext_safe(tune.spec.objectives[1].short()))
            ax.set_title(mathtext_safe(f"{tune.name}: Pareto front"))
            ax.legend(fontsize=8)
            fig.tight_layout()
            fig.savefig(folder / "pareto.png", dpi=110)
            plt.close(fig)
            written.append("pareto.png")

        imps = [i for i in res.importances if isinstance(i, dict)]
        if imps and len(tune.labels) > 1:
            fig, ax = plt.subplots(figsize=(6, 1 + 0.4 * len(tune.labels)))
            labels = list(tune.labels)
            for j, imp in enumerate(res.importances):
                if isinstance(imp, dict):
                    ax.barh(np.arange(len(labels)) + 0.8 * j / max(1, n_obj),
                            [imp.get(k, 0.0) for k in labels], height=0.8 / max(1, n_obj),
                            label=mathtext_safe(tune.spec.objectives[j].short()))  # fmt: skip
            ax.set_yticks(np.arange(len(labels)), [mathtext_safe(k) for k in labels])
            ax.set_xlabel("importance (PED-ANOVA)")
            ax.legend(fontsize=8)
            fig.tight_layout()
            fig.savefig(folder / "importances.png", dpi=110)
            plt.close(fig)
            written.append("importances.png")
    return written


def write_outputs(study, tune, folder: str | Path, res: TunedResult) -> Path:
    """Write ``folder/outputs/`` whole: history.csv, best.json, importances.csv, pareto.csv
    (several objectives), tuned.toml, and the figures. Returns the outputs folder.

    Raises:
        shoal.safety.OutputTargetError: the outputs folder holds files shoal did not write.
    """
    import pandas as pd

    from shoal.safety import atomic_folder
    from shoal.tune.study import trials_frame

    out = Path(folder) / OUTPUTS
    df = trials_frame(study, tune)
    with atomic_folder(out, "tune-outputs", "shoal tune", option="--output") as tmp:
        df.to_csv(tmp / "history.csv", index=False)
        (tmp / "best.json").write_text(
            json.dumps(_best_record(tune, res, df), indent=1) + "\n", encoding="utf-8"
        )
        rows = []
        for j, imp in enumerate(res.importances):
            if isinstance(imp, dict):
                rows += [{"objective": j + 1, "parameter": k, "importance": v}
                         for k, v in imp.items()]  # fmt: skip
        pd.DataFrame(rows, columns=["objective", "parameter", "importance"]).to_csv(
            tmp / "importances.csv", index=False
        )
        if len(tune.directions) > 1:
            front = [n for n, _, _ in res.best]
            df[df["number"].isin(front)].to_csv(tmp / "pareto.csv", index=False)
        if res.best:
            number, params, _ = res.best[0]
            if len(res.best) > 1:  # a front: the tuned file takes its first point's values
                number, params, _ = res.best[0]
            (tmp / "tuned.toml").write_text(_tuned_toml(tune, number, params), encoding="utf-8")
        _figures(tune, df, res, tmp)
    return out


def _constraint_text(tune, sc: Score) -> str:
    parts = []
    for c, v in zip(tune.spec.constraints, sc.constraints, strict=True):
        bounds = " and ".join(
            b for b in (f"<= {c.max:g}" if c.max is not None else "",
                        f">= {c.min:g}" if c.min is not None else "") if b
        )  # fmt: skip
        ok = (c.max is None or v <= c.max) and (c.min is None or v >= c.min)
        parts.append(f"{c.short()} = {v:.4g} ({bounds}: {'met' if ok else 'NOT met'})")
    return "; ".join(parts)


def result_lines(tune, res: TunedResult) -> list[str]:
    """The result as lines of text (for the terminal)."""
    lines = []
    held = dict(res.held_out)
    if not res.best:
        return ["no complete trial"]
    if not res.feasible:
        lines.append("no trial met every constraint: the least violating is shown")
    for number, params, values in res.best[:10]:
        shown = ", ".join(f"{k} = {_num(v)}" for k, v in params.items())
        lines.append(f"trial {number}: {shown}")
        lines.append(f"  tuned draws ({tune.spec.samples}): {objective_text(tune, values)}")
        if tune.spec.constraints and number in res.train_scores:
            lines.append(f"  {_constraint_text(tune, res.train_scores[number])}")
        if number in held:
            h = held[number]
            lines.append(
                f"  held-out draws ({h.draws}): {objective_text(tune, h.values)}; lost in "
                f"{100 * h.lost_rate:.1f}% of draws"
                + ("" if h.feasible else "; constraints NOT met")
            )
    if len(res.best) > 10:
        lines.append(f"... {len(res.best) - 10} more on the Pareto front (pareto.csv)")
    if res.baseline is not None and res.baseline_train is not None:
        shown = ", ".join(f"{k} = {_num(v)}" for k, v in res.baseline.items())
        lines.append(f"the scenario's own values: {shown}")
        b = res.baseline_train
        lines.append(f"  tuned draws ({b.draws}): {objective_text(tune, b.values)}; lost in "
                     f"{100 * b.lost_rate:.1f}% of draws")  # fmt: skip
        if tune.spec.constraints:
            lines.append(f"  {_constraint_text(tune, b)}")
        if res.baseline_held_out is not None:
            h = res.baseline_held_out
            lines.append(
                f"  held-out draws ({h.draws}): {objective_text(tune, h.values)}; lost in "
                f"{100 * h.lost_rate:.1f}% of draws"
                + ("" if h.feasible else "; constraints NOT met")
            )
    return lines


def _num(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else repr(v)
