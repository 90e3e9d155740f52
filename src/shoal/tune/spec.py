"""Tune files: the TOML schema (Pydantic), and :func:`load_tune`, which checks a tune file
through the sweep's loader (dotted paths, draws, the scenario loader) and returns a
:class:`Tune`.

A tune file names a scenario and one of its schemes, the values to tune by their dotted
paths (the paths of ``shoal sweep``), the Monte-Carlo draws every trial is scored on
(the sweep's random parameters), the objectives and constraints built from the metrics of
:func:`shoal.metrics_table`, the sampler, the budget and the seed::

    name = "paper-robust"
    scenario = "paper"               # a bundled scenario or a file (relative to this one)
    scheme = "SC-ESO"                # the scheme scored (default: the scenario's first)
    sampler = "tpe"                  # tpe, cmaes, nsga2, random, grid
    trials = 40                      # budget: completed trials
    samples = 50                     # draws per trial (the same draws for every trial)
    held_out = 200                   # fresh draws the best are scored on (default 4 x samples)
    seed = 1

    [set]                            # fixed changes to the scenario
    "simulation.t_end" = 150

    [[parameters]]                   # a value to tune
    path = "controller.kp"
    low = 2
    high = 40
    log = true                       # or integer = true, step = 0.5, choices = [...]

    [[draws]]                        # a random draw per sample (the sweep's keys)
    path = "vessels.*.plant.*"
    independent = true
    operation = "scale"
    distribution = "uniform"
    low = 0.95
    high = 1.05

    [[objectives]]                   # one, or several for a Pareto front (nsga2)
    metric = "iae_position"
    vessels = "max"                  # a draw's value: max, mean or sum over its vessels
    statistic = "quantile"           # over the draws: mean, median, max, min, quantile
    quantile = 0.9
    direction = "minimize"           # or maximize

    [[constraints]]                  # feasible when the statistic is within max / min
    metric = "lost"
    statistic = "max"
    max = 0

A draw whose run diverged counts as the worst value on the side that matters: +inf for
a quantity minimized or bounded above, -inf for one maximized or bounded below, and
``lost`` = 1.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from shoal.scenario.schema import MAX_MAGNITUDE, ScenarioFileError
from shoal.study.spec import _PATH_RE, ParameterSpec, _number_in, _problems_from, _q

__all__ = [
    "TuneFileError",
    "TuneFile",
    "TunedParameter",
    "ObjectiveSpec",
    "ConstraintSpec",
    "Tune",
    "read_tune",
    "load_tune",
    "SAMPLERS",
    "HELD_OUT_OFFSET",
    "MAX_TRIALS",
    "MAX_SAMPLES",
]

SAMPLERS = ("tpe", "cmaes", "nsga2", "random", "grid")
"""The Optuna samplers a tune file may name."""
MAX_TRIALS = 100_000
"""Most trials a tune file may ask for."""
MAX_SAMPLES = 100_000
"""Most draws per trial (and held-out draws)."""
HELD_OUT_OFFSET = 2**31
"""First sample index of the held-out draws: the training draws are samples 0 .. samples-1
of the seed, the held-out ones samples 2^31 .. (a disjoint stream of SeedSequence([seed, s]))."""
RESERVED_COLUMNS = ("number", "state", "feasible", "lost_rate", "diverged_draws", "requeue_of",
                    "failed", "start", "complete")  # fmt: skip
"""Columns of the trials' history (shoal.tune.study.trials_frame) besides the parameters."""
EXTRA_METRICS = ("diverged",)
"""Metrics a tune file may name besides the columns of :func:`shoal.metrics_table`."""

Number = Annotated[
    float,
    BeforeValidator(_number_in),
    Field(strict=True, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE),
]


class TuneFileError(ScenarioFileError):
    """A tune file that cannot be used: every problem, each with its dotted field.

    Same shape as :class:`shoal.scenario.schema.ScenarioFileError` (``source``,
    ``problems`` as ``(field, message)`` pairs, list items counted from 1).
    """


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class TunedParameter(_Model):
    """A value to tune: a range (``low``, ``high``; ``log``, ``integer``, ``step``) or ``choices``.

    ``grid_points``: values of a range for the grid sampler (both ends included).
    """

    path: Annotated[str, Field(pattern=_PATH_RE, max_length=300)]
    name: Annotated[str, Field(min_length=1, max_length=120)] | None = None
    low: Number | None = None
    high: Number | None = None
    log: Annotated[bool, Field(strict=True)] = False
    integer: Annotated[bool, Field(strict=True)] = False
    step: Annotated[float, BeforeValidator(_number_in), Field(strict=True, gt=0)] | None = None
    choices: Annotated[list[Any], Field(min_length=1, max_length=10_000)] | None = None
    grid_points: Annotated[int, Field(strict=True, ge=2, le=1000)] | None = None

    @model_validator(mode="after")
    def _check(self) -> TunedParameter:
        if self.choices is not None:
            extra = [
                k for k in ("low", "high", "step", "grid_points") if getattr(self, k) is not None
            ]
            extra += [k for k in ("log", "integer") if getattr(self, k)]
            if extra:
                raise ValueError(f"choices = [...] takes no {', '.join(extra)}")
            kinds = {type(c) for c in self.choices}
            if not all(isinstance(c, bool | int | float | str) for c in self.choices):
                raise ValueError("choices must be numbers, booleans or text")
            if len(kinds) > 1 and not kinds <= {int, float}:
                raise ValueError("choices must all be of one kind (numbers, booleans or text)")
            if any(isinstance(c, float) and not math.isfinite(c) for c in self.choices):
                raise ValueError("choices must be finite")
            if len({json.dumps(c) for c in self.choices}) != len(self.choices):
                raise ValueError("each choice once")
            return self
        if self.low is None or self.high is None:
            raise ValueError("expected low and high (a range), or choices = [...]")
        if not self.low < self.high:
            raise ValueError(f"needs low < high; got low = {self.low:g}, high = {self.high:g}")
        if self.log and self.low <= 0:
            raise ValueError(f"log = true needs low > 0; got low = {self.low:g}")
        if self.log and self.step is not None:
            raise ValueError("log = true takes no step (Optuna samples a log range without one)")
        if self.integer:
            if self.low != int(self.low) or self.high != int(self.high):
                raise ValueError(
                    f"integer = true needs whole low and high; got {self.low:g}, {self.high:g}"
                )
            if self.step is not None and self.step != int(self.step):
                raise ValueError(f"integer = true needs a whole step; got {self.step:g}")
        if self.step is not None and self.step > self.high - self.low:
            raise ValueError(
                f"step = {self.step:g} is larger than the range {self.high - self.low:g}"
            )
        return self

    @property
    def label(self) -> str:
        return self.name or self.path

    def grid_values(self) -> list:
        """The values the grid sampler visits."""
        if self.choices is not None:
            return list(self.choices)
        n = self.grid_points or 5
        if self.step is not None:  # the lattice of Optuna's distribution (its high rounded down)
            high = self.distribution().high
            count = int(round((high - self.low) / self.step)) + 1
            values = [min(self.low + i * self.step, high) for i in range(count)]
        elif self.log:
            values = list(np.geomspace(self.low, self.high, n))
        else:
            values = list(np.linspace(self.low, self.high, n))
        if self.integer:
            return sorted({int(round(v)) for v in values})
        return [float(v) for v in values]

    def distribution(self):
        """The Optuna distribution of this parameter."""
        import optuna.distributions as od

        if self.choices is not None:
            return od.CategoricalDistribution(tuple(self.choices))
        if self.integer:
            step = int(self.step or 1)
            return od.IntDistribution(int(self.low), int(self.high), log=self.log, step=step)
        return od.FloatDistribution(self.low, self.high, log=self.log, step=self.step)


_VESSELS = Literal["max", "mean", "sum", "min"]
_STATISTICS = Literal["mean", "median", "max", "min", "quantile", "std"]


class _MetricSpec(_Model):
    metric: Annotated[str, Field(min_length=1, max_length=80)] | None = None
    vessels: _VESSELS = "max"
    statistic: _STATISTICS = "mean"
    quantile: Annotated[float, Field(strict=False, ge=0, le=1)] | None = None

    @model_validator(mode="after")
    def _check_quantile(self):
        if self.statistic == "quantile" and self.quantile is None:
            raise ValueError("statistic = 'quantile' needs quantile = q (0 to 1), e.g. 0.9")
        if self.statistic != "quantile" and self.quantile is not None:
            raise ValueError(f"quantile goes with statistic = 'quantile', not {self.statistic!r}")
        return self

    @property
    def label(self) -> str:
        if getattr(self, "parameter", None) is not None:
            return f"the tuned value {self.parameter}"
        stat = f"p{100 * self.quantile:g}" if self.statistic == "quantile" else self.statistic
        return f"{stat} over draws of {self.vessels} over vessels of {self.metric}"

    def short(self) -> str:
        if getattr(self, "parameter", None) is not None:
            return str(self.parameter)
        stat = f"p{100 * self.quantile:g}" if self.statistic == "quantile" else self.statistic
        return f"{stat}({self.vessels} {self.metric})"


class ObjectiveSpec(_MetricSpec):
    """An objective: a statistic over the draws of a per-draw value of a metric, or a tuned
    value itself (``parameter = NAME``: e.g. the least bandwidth that meets the constraints).
    """

    parameter: Annotated[str, Field(min_length=1, max_length=300)] | None = None
    direction: Literal["minimize", "maximize"] = "minimize"

    @model_validator(mode="after")
    def _metric_or_parameter(self):
        if (self.metric is None) == (self.parameter is None):
            raise ValueError(
                "expected metric = NAME (a column of the metrics) or parameter = NAME (a tuned "
                "value), not both or neither"
            )
        if self.parameter is not None and (
            self.statistic != "mean" or self.vessels != "max" or self.quantile is not None
        ):
            raise ValueError("an objective on a tuned value takes no vessels, statistic, quantile")
        return self


class ConstraintSpec(_MetricSpec):
    """A constraint: the statistic must be at most ``max`` and/or at least ``min``."""

    max: Number | None = None
    min: Number | None = None

    @model_validator(mode="after")
    def _check_bounds(self):
        if self.metric is None:
            raise ValueError("a constraint needs metric = NAME (a column of the metrics)")
        if self.max is None and self.min is None:
            raise ValueError("a constraint needs max = X and/or min = Y")
        if self.max is not None and self.min is not None and not self.min <= self.max:
            raise ValueError(f"needs min <= max; got min = {self.min:g}, max = {self.max:g}")
        return self


class TuneFile(_Model):
    """A whole tune file (see the module docstring for the layout)."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=80)]
    description: Annotated[str, Field(max_length=10_000)] = ""
    scenario: Annotated[str, Field(min_length=1)]
    scheme: Annotated[str, Field(min_length=1, max_length=120)] | None = None
    sampler: Literal["tpe", "cmaes", "nsga2", "random", "grid"] = "tpe"
    trials: Annotated[int, Field(strict=True, ge=1, le=MAX_TRIALS)]
    samples: Annotated[int, Field(strict=True, ge=1, le=MAX_SAMPLES)] = 1
    held_out: Annotated[int, Field(strict=True, ge=0, le=MAX_SAMPLES)] | None = None
    startup_trials: Annotated[int, Field(strict=True, ge=0, le=MAX_TRIALS)] | None = None
    population: Annotated[int, Field(strict=True, ge=2, le=10_000)] | None = None
    seed: Annotated[int, Field(strict=True, ge=0, lt=2**63)] = 0
    set_: Annotated[dict[str, Any], Field(alias="set")] = {}
    parameters: Annotated[list[TunedParameter], Field(min_length=1, max_length=100)]
    draws: list[ParameterSpec] = []
    objectives: Annotated[list[ObjectiveSpec], Field(min_length=1, max_length=10)]
    constraints: Annotated[list[ConstraintSpec], Field(max_length=50)] = []

    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True
    )

    @field_validator("draws")
    @classmethod
    def _random_only(cls, v):
        for p in v:
            if p.kind != "random":
                raise ValueError(
                    f"a draw is random: give distribution = 'uniform' or 'normal' (for {p.path}); "
                    "values and grids of fixed values go in [set] or [[parameters]]"
                )
        return v

    @model_validator(mode="after")
    def _check(self) -> TuneFile:
        problems = []
        if self.draws and self.samples < 2:
            problems.append("[[draws]] are random: set samples = N (at least 2) draws per trial")
        if not self.draws and self.samples > 1:
            problems.append(
                f"samples = {self.samples} would repeat identical runs: no [[draws]] is random; "
                "expected 1 or none"
            )
        if not self.draws and self.held_out:
            problems.append("held_out draws need [[draws]]: without them every draw is the same")
        if len(self.objectives) > 1 and self.sampler in ("tpe", "cmaes", "grid", "random"):
            if self.sampler == "cmaes":
                problems.append(
                    "cmaes optimizes one objective; for several use sampler = 'nsga2' (or tpe, "
                    "random, grid)"
                )
        if self.sampler == "nsga2" and len(self.objectives) < 2 and self.population is None:
            pass  # NSGA-II also runs one objective; nothing to say
        if self.sampler == "cmaes" and any(p.choices is not None for p in self.parameters):
            problems.append(
                "cmaes samples numbers only: a parameter with choices would be drawn at "
                "random; use tpe or nsga2"
            )
        if self.population is not None and self.sampler != "nsga2":
            problems.append("population goes with sampler = 'nsga2'")
        if self.startup_trials is not None and self.sampler not in ("tpe",):
            problems.append("startup_trials goes with sampler = 'tpe'")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def grid_size(self) -> int:
        return math.prod(len(p.grid_values()) for p in self.parameters)


# ---------------------------------------------------------------------------
# Reading a tune file
# ---------------------------------------------------------------------------


def read_tune(path: str | Path, text: str | None = None) -> TuneFile:
    """Read and validate a tune file's own fields (the scenario is checked by load_tune)."""
    source = str(path)
    if text is None:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise TuneFileError(source, [("(file)", "no such file")]) from None
        except IsADirectoryError:
            raise TuneFileError(source, [("(file)", "is a folder; expected a TOML file")]) from None
        except UnicodeDecodeError as exc:
            raise TuneFileError(source, [("(file)", f"not UTF-8 text ({exc.reason})")]) from None
        except OSError as exc:
            raise TuneFileError(source, [("(file)", exc.strerror or str(exc))]) from None
    text = text.removeprefix("\ufeff")
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError, RecursionError) as exc:
        raise TuneFileError(source, [("(toml)", f"not valid TOML: {exc}")]) from None
    try:
        return TuneFile.model_validate(data)
    except ValidationError as exc:
        problems = _problems_from(exc)
        # 'did you mean' lists of the sweep's model do not fit here: name this file's keys
        fixed = []
        for f, msg in problems:
            if msg.startswith("unknown key") and "." not in f:
                allowed = [fl.alias or k for k, fl in TuneFile.model_fields.items()]
                import difflib

                close = difflib.get_close_matches(f, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                msg = f"unknown key{hint}; expected one of: {', '.join(allowed)}"
            fixed.append((f, msg))
        raise TuneFileError(source, fixed) from None


# ---------------------------------------------------------------------------
# The tune as resolved
# ---------------------------------------------------------------------------


@dataclass
class Tune:
    """A validated tune: its file, the sweep that carries its paths and draws, its metrics.

    Build with :func:`load_tune`. ``sweep`` is a :class:`shoal.study.design.Sweep` whose
    first parameters are the tuned ones (values: their range ends) and the rest the draws;
    only its base data, leaves and draws are used.
    """

    spec: TuneFile
    source: str
    sweep: Any
    scheme_index: int
    scheme_name: str
    metrics: tuple[str, ...]
    baseline: dict[str, Any] = field(default_factory=dict)  # the scenario's own values
    fingerprint_parts: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def seed(self) -> int:
        return self.spec.seed

    @property
    def n_tuned(self) -> int:
        return len(self.spec.parameters)

    @property
    def tuned(self):
        """The sweep parameters of the tuned values (leaves, operation), in file order."""
        return self.sweep.parameters[: self.n_tuned]

    @property
    def random(self):
        return self.sweep.parameters[self.n_tuned :]

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(p.label for p in self.spec.parameters)

    @property
    def directions(self) -> list[str]:
        return [o.direction for o in self.spec.objectives]

    @property
    def held_out(self) -> int:
        if self.spec.held_out is not None:
            return self.spec.held_out
        return 4 * self.spec.samples if self.spec.draws else 0

    def samples_of(self, which: str) -> np.ndarray:
        """The sample indices of the ``train`` draws or the ``held_out`` draws."""
        if which == "train":
            return np.arange(self.spec.samples, dtype=np.int64)
        return HELD_OUT_OFFSET + np.arange(self.held_out, dtype=np.int64)

    def draws(self, which: str) -> np.ndarray:
        """(n, n_random) values of the random parameters for ``train`` or ``held_out``."""
        return self.sweep.sample_draws(self.samples_of(which))

    @property
    def fingerprint(self) -> str:
        return hashlib.sha256(
            json.dumps(self.fingerprint_parts, sort_keys=True).encode()
        ).hexdigest()


def _sweep_text(spec: TuneFile) -> str:
    """The sweep file that carries a tune's paths and draws (tuned values first)."""
    from shoal.scenario.toml import to_toml

    params = []
    for p in spec.parameters:
        entry: dict[str, Any] = {"path": p.path}
        if p.name is not None:
            entry["name"] = p.name
        entry["values"] = list(p.choices) if p.choices is not None else [p.low, p.high]
        if p.integer and p.choices is None:
            entry["values"] = [int(p.low), int(p.high)]
        params.append(entry)
    for d in spec.draws:
        params.append(d.model_dump(mode="json", exclude_none=True, exclude_defaults=True))
    data: dict[str, Any] = {
        "name": spec.name,
        "scenario": spec.scenario,
        "seed": spec.seed,
        "samples": spec.samples if spec.draws else 1,
    }
    if spec.set_:
        data["set"] = spec.set_
    data["parameters"] = params
    return to_toml(data)


_FIELD_RE = re.compile(r"\bparameters\.(\d+)\b")


def _rename_fields(problems: Sequence[tuple[str, str]], n_tuned: int) -> list[tuple[str, str]]:
    """The sweep loader's fields as this tune file's: parameters.K past the tuned ones are
    draws.(K - n_tuned)."""

    def sub(m: re.Match) -> str:
        k = int(m.group(1))
        return f"parameters.{k}" if k <= n_tuned else f"draws.{k - n_tuned}"

    out = []
    for f, msg in problems:
        f2 = _FIELD_RE.sub(sub, f)
        msg2 = (
            _FIELD_RE.sub(sub, msg)
            .replace("(grid point", "(range end")
            .replace("grid point", "range end")
        )
        if f2.endswith(".values") and f2.startswith("parameters."):
            f2 = f2[: -len(".values")]
        out.append((f2, msg2))
    return out


def _base_value(data: dict, leaves) -> Any:
    """The scenario's own value at ``leaves`` (one value for all), or None."""
    from shoal.study.paths import _descend

    values = []
    for trail in leaves:
        try:
            node, key = _descend(data, trail)
            v = node[key]
        except (KeyError, IndexError, TypeError, ValueError):
            return None
        if isinstance(v, list) and v and all(x == v[0] for x in v):
            v = v[0]
        values.append(v)
    if values and all(v == values[0] for v in values):
        v = values[0]
        if isinstance(v, str):
            from shoal.scenario.schema import parse_quantity

            try:
                return parse_quantity(v)
            except ValueError:
                return v
        return v
    return None


def load_tune(path: str | Path, *, text: str | None = None, trials: int | None = None) -> Tune:
    """Read, validate and expand a tune file.

    The range ends (or choices) of the tuned values and the draws are resolved through the
    scenario loader (:func:`shoal.study.sweep.load_sweep`: every combination with every draw
    when there are at most 256, else every end, the extreme draws and an even spread), so
    that a range the loader rejects is reported before any trial runs.

    Args:
        path: the tune file (TOML).
        text: its text, if not read from ``path``.
        trials: the budget, replacing the file's.

    Raises:
        TuneFileError: naming the file, each bad field and what is expected.
    """
    from shoal.study.spec import SweepFileError
    from shoal.study.sweep import load_sweep, metric_names

    source = str(path)
    spec = read_tune(path, text)
    if trials is not None:
        if not 1 <= trials <= MAX_TRIALS:
            raise TuneFileError(source, [("--trials", f"expected 1 to {MAX_TRIALS}; got {trials}")])
        spec = spec.model_copy(update={"trials": trials})
    problems: list[tuple[str, str]] = []
    labels = [p.label for p in spec.parameters]
    for i, lab in enumerate(labels):
        if labels.index(lab) != i:
            problems.append((f"parameters.{i + 1}.name", f"{_q(lab)} is also parameter "
                             f"{labels.index(lab) + 1}; expected unique names"))  # fmt: skip
    for i, lab in enumerate(labels):
        if lab in RESERVED_COLUMNS or re.fullmatch(r"(value|constraint)_\d+", lab):
            problems.append((f"parameters.{i + 1}.name", f"{_q(lab)} is a column of the "
                             "trials' history; give the parameter another name"))  # fmt: skip
    if spec.sampler == "grid" and spec.grid_size() > MAX_TRIALS:
        problems.append(("parameters", f"the grid has {spec.grid_size():,} points; expected at "
                         f"most {MAX_TRIALS:,} (fewer grid_points)"))  # fmt: skip
    if problems:
        raise TuneFileError(source, problems)
    try:
        sweep = load_sweep(path, text=_sweep_text(spec), check_cases=True)
    except SweepFileError as exc:
        raise TuneFileError(source, _rename_fields(exc.problems, len(spec.parameters))) from None

    # --- the scheme
    names = sweep.scheme_names
    if spec.scheme is None:
        index = 0
    elif spec.scheme in names:
        index = names.index(spec.scheme)
    else:
        import difflib

        close = difflib.get_close_matches(spec.scheme, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise TuneFileError(
            source,
            [("scheme", f"{_q(spec.scheme)} is not a scheme of the scenario{hint}; expected "
              f"one of: {', '.join(names)}")],
        )  # fmt: skip

    # --- metrics
    available = tuple(metric_names(sweep.scenario(0))) + EXTRA_METRICS
    used = []
    for kind, items in (("objectives", spec.objectives), ("constraints", spec.constraints)):
        for j, m in enumerate(items):
            if getattr(m, "parameter", None) is not None:
                if m.parameter not in labels:
                    problems.append(
                        (f"{kind}.{j + 1}.parameter", f"{_q(m.parameter)} is not a tuned value; "
                         f"expected one of: {', '.join(labels)}")
                    )  # fmt: skip
                continue
            if m.metric not in available:
                import difflib

                close = difflib.get_close_matches(m.metric, available, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append(
                    (f"{kind}.{j + 1}.metric", f"unknown metric {_q(m.metric)}{hint}; expected "
                     "one of: " + ", ".join(available))
                )  # fmt: skip
            elif m.metric not in used:
                used.append(m.metric)
    keys = [(o.metric, o.parameter, o.vessels, o.statistic, o.quantile) for o in spec.objectives]
    for j, k in enumerate(keys):
        if keys.index(k) != j:
            problems.append((f"objectives.{j + 1}", f"the same as objectives.{keys.index(k) + 1}"))
    if problems:
        raise TuneFileError(source, problems)
    if "lost" not in used:
        used.append("lost")  # always reported
    metrics = tuple(m for m in used if m not in EXTRA_METRICS)

    tune = Tune(
        spec=spec,
        source=source,
        sweep=sweep,
        scheme_index=index,
        scheme_name=names[index],
        metrics=metrics,
    )
    for p, tp in zip(tune.tuned, spec.parameters, strict=True):
        v = _base_value(sweep.base, p.leaves)
        if v is not None and p.operation == "set":
            tune.baseline[tp.label] = v
    tune.fingerprint_parts = _fingerprint_parts(tune)
    return tune


def _fingerprint_parts(tune: Tune) -> dict[str, str]:
    """What the trials' values depend on, part by part (the budget and held-out count not)."""
    from shoal import __version__
    from shoal.engine.jit import _source_hash
    from shoal.scenario.definition import describe_scenario
    from shoal.study.fingerprint import _canonical
    from shoal.study.paths import resolve_data

    def sha(text: str | bytes) -> str:
        return hashlib.sha256(text.encode() if isinstance(text, str) else text).hexdigest()

    spec = tune.spec.model_dump(  # unset optional keys left out: a new key keeps old folders
        mode="json",
        by_alias=True,
        exclude_none=True,
        exclude={"name", "description", "trials", "held_out"},
    )
    scenario = describe_scenario(resolve_data(tune.sweep.base, tune.sweep.scenario_source))
    draws = np.ascontiguousarray(tune.draws("train"), dtype="<f8").tobytes()
    return {
        "format": "shoal-tune/1",
        "tune_file": sha(_canonical(spec)),
        "scenario": sha(_canonical(scenario)),
        "base": sha(_canonical(tune.sweep.base)),
        "draws": sha(draws),
        "shoal_version": str(__version__),
        "engine": _source_hash(),
    }


FINGERPRINT_TEXT = {
    "format": "the folder's format",
    "tune_file": "the tune file (parameters, draws, objectives, constraints, sampler or seed)",
    "scenario": "the scenario's values",
    "base": "the scenario file",
    "draws": "the draws",
    "shoal_version": "shoal's version",
    "engine": "the engine's code",
}
"""What each fingerprint part means, for the message that refuses a folder."""
