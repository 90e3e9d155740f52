"""Sweep files: the TOML schema (Pydantic), its limits and constants, and the errors that name the
file, the field and the fix.
"""

from __future__ import annotations

import difflib
import math
import re
import typing
from collections.abc import Iterable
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

from shoal.scenario.schema import MAX_MAGNITUDE, ScenarioFileError, clip_text, parse_quantity

__all__ = [
    "SweepFileError",
    "SweepResultsError",
    "SweepFile",
    "ParameterSpec",
    "GridSpec",
    "IDENTITY_COLUMNS",
    "DEFAULT_CHUNK_SIZE",
    "MAX_RUNS",
    "SweepCaseError",
]


DEFAULT_CHUNK_SIZE = 128
"""Runs per chunk unless the sweep file or the command says otherwise."""
MAX_RUNS = 50_000_000
"""Most runs a sweep may ask for."""
MAX_DRAW_BYTES = 2**30
"""Most memory the Monte-Carlo draws of a sweep may take (all samples are drawn at load)."""
MANIFEST = "_sweep.json"
FORMAT = "shoal-sweep/1"
IDENTITY_COLUMNS = (
    "run", "point", "sample", "seed", "scheme", "vessel", "diverged", "diverged_at",
)  # fmt: skip
"""Columns of every result row besides the parameters and metrics."""
_METADATA_KEY = b"shoal.sweep"
_CHUNK_RE = re.compile(r"^chunk-(\d{6,})\.parquet$")
_LHS_TAG = 0x4C48_5300  # "LHS": entropy word of the Latin-hypercube design


# ---------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------


class SweepFileError(ScenarioFileError):
    """A sweep file that cannot be used: every problem, each with its field.

    Same shape as :class:`shoal.scenario.schema.ScenarioFileError` (``source``,
    ``problems`` as ``(field, message)`` pairs, list items counted from 1).
    """


class SweepCaseError(SweepFileError):
    """A case of a sweep that the scenario loader rejects, found as its chunk runs.

    ``load_sweep`` resolves a bounded set of cases; the others are resolved in
    :func:`run_chunk`, which raises this naming the case, grid point and sample.
    """


class SweepResultsError(RuntimeError):
    """A results folder that does not hold this sweep (or is not a sweep's at all)."""


# ---------------------------------------------------------------------------
# The sweep file schema
# ---------------------------------------------------------------------------


def _q(value: Any) -> str:
    """``repr(value)`` capped (user text in messages: 80 characters and the length)."""
    return clip_text(repr(value))


def _number_in(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError("expected a number, got a boolean")
    if isinstance(value, str):
        return parse_quantity(value)
    return value


# bounded like the scenario file's numbers, so that high - low, or mean + k std, is finite
Number = Annotated[
    float,
    BeforeValidator(_number_in),
    Field(strict=True, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE),
]
_PATH_RE = r"^[A-Za-z0-9_*-]+(\.[A-Za-z0-9_*-]+)*$"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class GridSpec(_Model):
    """``num`` values from ``start`` to ``stop`` (both included), evenly or log-spaced."""

    start: Number
    stop: Number
    num: Annotated[int, Field(strict=True, ge=1, le=100_000)]
    scale: Literal["linear", "log"] = "linear"

    @model_validator(mode="after")
    def _check(self) -> GridSpec:
        if self.scale == "log" and not (self.start > 0 and self.stop > 0):
            raise ValueError(
                f"a log grid needs start and stop > 0; got start = {self.start:g}, "
                f"stop = {self.stop:g}"
            )
        if self.num == 1 and self.start != self.stop:
            raise ValueError("num = 1 needs start = stop (or give values = [x])")
        return self

    def values(self) -> tuple[float, ...]:
        if self.scale == "log":
            v = np.geomspace(self.start, self.stop, self.num)
        else:
            v = np.linspace(self.start, self.stop, self.num)
        return tuple(float(x) for x in v)


class ParameterSpec(_Model):
    """One varied quantity: a list (``values``), a ``grid`` or a random ``distribution``."""

    path: Annotated[str, Field(pattern=_PATH_RE, max_length=300)]
    name: Annotated[str, Field(min_length=1, max_length=120)] | None = None
    values: Annotated[list[Any], Field(min_length=1)] | None = None
    grid: GridSpec | None = None
    distribution: Literal["uniform", "normal"] | None = None
    low: Number | None = None
    high: Number | None = None
    mean: Number | None = None
    std: (
        Annotated[float, BeforeValidator(_number_in), Field(strict=True, gt=0, le=MAX_MAGNITUDE)]
        | None
    ) = None
    operation: Literal["set", "add", "scale"] = "set"
    independent: Annotated[bool, Field(strict=True)] = False

    @model_validator(mode="after")
    def _check(self) -> ParameterSpec:
        given = [k for k in ("values", "grid", "distribution") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "expected exactly one of values = [...], grid = {start, stop, num} or "
                f"distribution = 'uniform' | 'normal'; got {', '.join(given) or 'none'}"
            )
        bounds = {k: getattr(self, k) for k in ("low", "high", "mean", "std")}
        if self.distribution is None:
            extra = [k for k, v in bounds.items() if v is not None]
            if extra:
                raise ValueError(f"{', '.join(extra)} only go with a distribution")
        elif self.distribution == "uniform":
            if self.low is None or self.high is None:
                raise ValueError("a uniform distribution needs low and high")
            if self.mean is not None or self.std is not None:
                raise ValueError("a uniform distribution takes low and high, not mean or std")
            if not self.low < self.high:
                raise ValueError(f"needs low < high; got low = {self.low:g}, high = {self.high:g}")
        else:
            if self.mean is None or self.std is None:
                raise ValueError("a normal distribution needs mean and std (low, high truncate it)")
            lo = -math.inf if self.low is None else self.low
            hi = math.inf if self.high is None else self.high
            if not lo < hi:
                raise ValueError(f"needs low < high; got low = {lo:g}, high = {hi:g}")
        if self.independent and "*" not in self.path:
            raise ValueError(
                "independent = true draws each match of a * on its own; the path has no *"
            )
        if self.independent and self.name is not None:
            raise ValueError(
                "independent parameters are named by their concrete paths; leave out name"
            )
        return self

    @property
    def kind(self) -> str:
        return "values" if self.values is not None else "grid" if self.grid else "random"


class SweepFile(_Model):
    """A whole sweep file (see the module docstring for the layout)."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=80)]
    description: str = ""
    scenario: Annotated[str, Field(min_length=1)]
    schemes: Annotated[list[str | dict[str, Any]], Field(min_length=1)] | None = None
    samples: Annotated[int, Field(strict=True, ge=1, le=MAX_RUNS)] | None = None
    sampling: Literal["independent", "latin-hypercube"] = "independent"
    seed: Annotated[int, Field(strict=True, ge=0, lt=2**63)] = 0
    metrics: Annotated[list[str], Field(min_length=1)] | None = None
    chunk_size: Annotated[int, Field(strict=True, ge=1, le=1_000_000)] | None = None
    set_: Annotated[dict[str, Any], Field(alias="set")] = {}
    parameters: list[ParameterSpec] = []

    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True
    )

    @field_validator("metrics")
    @classmethod
    def _unique_metrics(cls, v):
        if v is not None and len(set(v)) != len(v):
            dup = sorted({m for m in v if v.count(m) > 1})
            raise ValueError(f"each metric once; repeated: {', '.join(dup)}")
        return v


# ---------------------------------------------------------------------------
# Error formatting
# ---------------------------------------------------------------------------


def _dotted(loc: Iterable) -> str:
    parts = []
    for p in loc:
        if isinstance(p, str) and p.startswith(("function-", "union[", "list[", "dict[")):
            continue
        parts.append(str(p + 1) if isinstance(p, int) else str(p))
    return ".".join(parts) or "(file)"


def _models_in(tp: Any) -> list[type[BaseModel]]:
    """The Pydantic models an annotation may hold (through Annotated, unions, lists)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out = []
    for arg in typing.get_args(tp):
        out.extend(_models_in(arg))
    return out


def _model_fields_at(loc: tuple) -> list[str] | None:
    """The keys allowed at ``loc`` of a sweep file (for 'did you mean')."""
    models: list = [SweepFile]
    for part in loc:
        if isinstance(part, int):
            continue
        nxt = []
        for m in models:
            f = next((f for k, f in m.model_fields.items() if (f.alias or k) == part), None)
            if f is not None:
                nxt.extend(_models_in(f.annotation))
        models = nxt
    if len(models) == 1:
        return [f.alias or k for k, f in models[0].model_fields.items()]
    return None


def _problems_from(exc: ValidationError) -> list[tuple[str, str]]:
    problems = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        if err["type"] == "extra_forbidden":
            allowed = _model_fields_at(loc[:-1])
            key = str(loc[-1])
            if allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                msg = f"unknown key{hint}; expected one of: {', '.join(allowed)}"
            else:
                msg = "unknown key"
        elif err["type"] == "missing":
            msg = "required field is missing"
        else:
            msg = err["msg"]
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, ") :]
            if "input" in err and not isinstance(err["input"], dict):
                msg += f"; got {_q(err['input'])}"
        problems.append((_dotted(loc), msg))
    return problems
