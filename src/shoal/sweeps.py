"""Monte-Carlo studies and parameter sweeps: sweep files, seeds, chunks, Parquet, Dask.

A sweep file (TOML, validated with Pydantic) names a base scenario file and the
values to vary in it, each by its dotted path into the scenario file's
structure (the keys of :mod:`shoal.scenario_files`)::

    name = "paper-monte-carlo"
    scenario = "paper"                 # a bundled scenario, or a file (relative to this one)
    schemes = ["SC-ESO", "ESO", "HGO", "none"]   # default: the scenario's schemes
    samples = 1000                     # Monte-Carlo draws (needed when a parameter is random)
    sampling = "independent"           # or "latin-hypercube" (all random parameters at once)
    seed = 2021
    metrics = ["iae_x", "iae_y"]       # columns of shoal.metrics_table to keep (default all)
    chunk_size = 128                   # runs per engine call and per Parquet file

    [set]                              # fixed changes to the scenario, by dotted path
    "simulation.t_end" = 60

    [[parameters]]                     # a list: every value is a point of the grid
    path = "controller.kp"
    values = [5, 10, 20]

    [[parameters]]                     # a grid: num values from start to stop
    path = "eso.bandwidth"
    grid = { start = 1, stop = 6, num = 11, scale = "linear" }   # or "log"

    [[parameters]]                     # a random draw per Monte-Carlo sample
    path = "vessels.*.plant.*"         # every coefficient of every vessel's plant ...
    independent = true                 # ... each drawn on its own (default: one value for all)
    operation = "scale"                # multiply the base value (or "add"; default "set")
    distribution = "uniform"           # low, high; or "normal": mean, std (low/high truncate)
    low = 0.95
    high = 1.05

Paths count list items from 1 (``vessels.2.offset``), ``*`` matches every item
or key, and going into a value that the scenario file gives by name expands it
first: ``fleet.disturbance = "paper"`` becomes the table of Eq. 36-37, a named
parameter set its coefficients, a number given for three axes a list of three;
a vessel's missing key starts from the fleet's value, and a vessel's missing
``plant``, ``parameters`` or ``disturbance`` from what the base scenario
resolves to for that vessel. ``[set]`` tables merge: each value in them is set
at its own dotted path. Cases are resolved through the scenario-file loader
(:mod:`shoal.scenario_files`), so a sweep can vary anything a scenario file can
say, and nothing the loader would reject gets simulated: all cases of a small
sweep, and a bounded representative set of a larger one, before anything runs
(:func:`load_sweep`); every other case as its chunk runs (:func:`run_chunk`
raises :class:`SweepCaseError` naming it).

The sweep is the product of the list and grid parameters (the grid points,
first parameter slowest) with ``samples`` draws of the random parameters and
with the schemes. Case ``c = point * samples + sample``; run
``r = c * n_schemes + k``. The draws of a sample depend only on the sweep seed
and the sample's index: sample ``s`` has seed
``SeedSequence([seed, s]).generate_state(1, uint64) >> 1`` and its values are
``default_rng(that seed).random(n_random)`` mapped through each distribution's
inverse CDF (Latin hypercube: a joint stratified design from the sweep seed),
so every scheme and every grid point sees the same draws, and no number depends
on chunking, worker count or order.

Runs are executed in chunks of ``chunk_size`` consecutive runs, each chunk one
:func:`shoal.simulate` call with ``record_interval = 0`` (only the engine's
accumulators, turned into metrics by :func:`shoal.metrics_table`). Each
finished chunk is written at once as ``RESULTS/chunk-NNNNNN.parquet`` (a temp
file, fsync, then rename), one row per run and vessel, and then recorded in the
folder's index ``RESULTS/_sweep.sqlite`` with its SHA-256 (:mod:`shoal.sweep_store`:
fingerprint, checksums, client leases). Running the same sweep into the same
folder again runs only the chunks that are not done (verified) and says why it
recomputes any other. :func:`load_results` is the verified loader;
``pandas.read_parquet(RESULTS)`` reads the same files but checks nothing.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import time
import tomllib
import typing
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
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

from .disturbances import MONOMIALS, NO_DISTURBANCE, PAPER_DISTURBANCE, DisturbanceModel
from .scenario_files import (
    MAX_MAGNITUDE,
    ScenarioFile,
    ScenarioFileError,
    _absolute_plugin_files,
    clip_text,
    find_scenario,
    parse_quantity,
    parse_scenario,
    read_spec,
    resolve,
    to_toml,
)
from .vessel import PARAMETER_SETS, VesselParameters

__all__ = [
    "SweepFileError",
    "SweepResultsError",
    "SweepFile",
    "ParameterSpec",
    "GridSpec",
    "Parameter",
    "Sweep",
    "ChunkTask",
    "SweepOutcome",
    "read_sweep",
    "load_sweep",
    "sample_seed",
    "run_chunk",
    "run_sweep",
    "load_results",
    "read_manifest",
    "summarize",
    "metric_names",
    "IDENTITY_COLUMNS",
    "DEFAULT_CHUNK_SIZE",
    "MAX_RUNS",
    "SweepCaseError",
    "sample_seeds",
    "CHECK_ALL_CASES",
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

    Same shape as :class:`shoal.scenario_files.ScenarioFileError` (``source``,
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


# ---------------------------------------------------------------------------
# Dotted paths into the scenario data
# ---------------------------------------------------------------------------


class _PathError(ValueError):
    pass


_MISSING = object()
Trail = tuple[str, ...]


def _fmt(trail: Sequence[str]) -> str:
    return ".".join(trail) or "(the scenario)"


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_numeric(v: Any) -> bool:
    return _is_number(v) or (isinstance(v, list) and bool(v) and all(_is_number(x) for x in v))


def _kind(v: Any) -> str:
    if isinstance(v, str):
        return f"the text {_q(v)}"
    if _is_number(v):
        return f"the number {_q(v)}"
    if isinstance(v, bool):
        return "a boolean"
    return f"a {type(v).__name__}"


def params_table(p: VesselParameters) -> dict:
    """Vessel coefficients as a scenario-file table (m11 .. d32)."""
    return {k: float(v) for k, v in p.coefficients().items()}


def disturbance_table(model: DisturbanceModel) -> dict:
    """A :class:`~shoal.DisturbanceModel` as a scenario-file disturbance table."""
    channels = ("surge", "sway", "yaw")

    def terms(arr):
        return {
            c: {m: float(arr[j, k]) for k, m in enumerate(MONOMIALS) if arr[j, k] != 0}
            for j, c in enumerate(channels)
        }

    sines = {}
    for j, c in enumerate(channels):
        sines[c] = [
            {
                "amplitude": float(model.sine_amplitude[j, k]),
                "omega": float(model.sine_omega[j, k]),
                "phase": float(model.sine_phase[j, k]),
            }
            for k in range(model.sine_amplitude.shape[1])
            if model.sine_amplitude[j, k] != 0
            or model.sine_omega[j, k] != 0
            or model.sine_phase[j, k] != 0
        ]
    return {"tau_g": terms(model.g), "tau_d": terms(model.d), "sines": sines}


_NAMED_DISTURBANCES = {"paper": PAPER_DISTURBANCE, "none": NO_DISTURBANCE}


def _scheme_value_path(path: str) -> bool:
    """A value inside one scheme (a plug-in's argument, its own gains), not the scheme list."""
    return (
        re.fullmatch(r"schemes\.(\d+|\*)\.(observer|controller|eso|hgo|gains|sc)\..+", path)
        is not None
    )


class _Tree:
    """The scenario data of a sweep's base, with the expansions that paths need."""

    def __init__(self, data: dict, source: str):
        self.data = data
        self.source = source
        self._resolved = None

    def resolved(self):
        if self._resolved is None:
            self._resolved = resolve_data(copy.deepcopy(self.data), self.source)
        return self._resolved

    def _expand(self, trail: Trail, child: Any, next_token: str | None) -> Any:
        """The value at ``trail`` in the form a path going on with ``next_token`` needs."""
        if child is _MISSING:
            if len(trail) == 3 and trail[0] == "vessels":
                n, key = int(trail[1]) - 1, trail[2]
                if key in ("plant", "parameters", "disturbance"):
                    vessel = self.resolved().vessels[n]
                    if key == "plant":
                        # an explicit plant replaces the vessel's plant_scale (not both)
                        self.data["vessels"][n].pop("plant_scale", None)
                        return params_table(vessel.plant or vessel.nominal)
                    if key == "parameters":
                        return params_table(vessel.nominal)
                    return disturbance_table(vessel.disturbance)
                fleet = self.data.get("fleet")
                if isinstance(fleet, dict) and key in fleet:
                    return copy.deepcopy(fleet[key])
            return {} if next_token is not None else _MISSING
        if next_token is None:
            return child
        if isinstance(child, str):
            key = trail[-1] if trail else ""
            if len(trail) == 3 and trail[0] == "schemes" and key in ("observer", "controller"):
                return {"class": child}  # a class named alone: its arguments go in a table
            if key == "disturbance" and child in _NAMED_DISTURBANCES:
                return disturbance_table(_NAMED_DISTURBANCES[child])
            if key in ("parameters", "plant") and child in PARAMETER_SETS:
                return params_table(PARAMETER_SETS[child])
        if _is_number(child) and (next_token == "*" or next_token.isdigit()):
            return [child, child, child]  # "a number or three": the same on every axis
        return child

    def leaves(self, path: str, *, need_value: bool, numeric_only: bool = False) -> list[Trail]:
        """The concrete paths ``path`` stands for (expanding the data along the way)."""
        tokens = path.split(".")
        out: list[Trail] = []

        def visit(node: Any, i: int, trail: Trail) -> None:
            tok = tokens[i]
            last = i == len(tokens) - 1
            if isinstance(node, list):
                if tok == "*":
                    keys: list = list(range(len(node)))
                elif tok.isdigit() and 1 <= int(tok) <= len(node):
                    keys = [int(tok) - 1]
                elif tok.isdigit():
                    raise _PathError(
                        f"{_fmt(trail)} has {len(node)} item{'s' * (len(node) != 1)}; "
                        f"there is no item {tok} (items count from 1)"
                    )
                else:
                    raise _PathError(
                        f"{_fmt(trail)} is a list; expected an item number (1 to {len(node)}) "
                        f"or *, got {_q(tok)}"
                    )
                labels = [str(k + 1) for k in keys]
            elif isinstance(node, dict):
                keys = list(node) if tok == "*" else [tok]
                labels = [str(k) for k in keys]
            else:
                raise _PathError(f"{_fmt(trail)} is {_kind(node)}; it has no {_q(tok)} inside")
            if not keys:
                raise _PathError(f"{_fmt(trail)} is empty; * matches nothing")
            for key, label in zip(keys, labels, strict=True):
                t = trail + (label,)
                present = isinstance(node, list) or key in node
                child = node[key] if present else _MISSING
                if last:
                    if child is _MISSING and need_value:
                        child = self._expand(t, _MISSING, None)
                        if child is _MISSING:
                            raise _PathError(
                                f"{_fmt(t)} has no value in the scenario to add to or scale; "
                                "use operation = 'set'"
                            )
                        node[key] = child
                    if numeric_only and not _is_numeric(child):
                        if tok == "*":
                            continue  # a wildcard skips text under add/scale (e.g. 'source')
                        raise _PathError(
                            f"{_fmt(t)} is {_kind(child)}; add and scale need a number or numbers"
                        )
                    out.append(t)
                    continue
                new = self._expand(t, child, tokens[i + 1])
                if new is not child:
                    node[key] = new
                visit(new, i + 1, t)

        visit(self.data, 0, ())
        if not out:
            raise _PathError(f"{path} matches no number in the scenario")
        return out


def _descend(data: Any, trail: Trail) -> tuple[Any, Any]:
    node = data
    for label in trail[:-1]:
        node = node[int(label) - 1] if isinstance(node, list) else node[label]
    last = trail[-1]
    return node, (int(last) - 1 if isinstance(node, list) else last)


def _combine(old: Any, value: Any, operation: str, where: str) -> Any:
    if operation == "set":
        return copy.deepcopy(value)
    if isinstance(old, str):
        try:
            old = parse_quantity(old)
        except ValueError:
            raise _PathError(f"{where} is {_kind(old)}; cannot {operation} it") from None
    op = (lambda a, b: a + b) if operation == "add" else (lambda a, b: a * b)
    if _is_number(old) and _is_number(value):
        return op(old, value)
    if isinstance(old, list) and _is_numeric(old):
        if _is_number(value):
            return [op(a, value) for a in old]
        if isinstance(value, list) and len(value) == len(old) and _is_numeric(value):
            return [op(a, b) for a, b in zip(old, value, strict=True)]
    raise _PathError(f"{where} is {_kind(old)}; cannot {operation} {_q(value)} to it")


def apply_value(data: dict, leaves: Sequence[Trail], value: Any, operation: str) -> None:
    """Set (or add to, or scale) the value at each concrete path of ``leaves`` in ``data``."""
    for trail in leaves:
        node, key = _descend(data, trail)
        old = node[key] if isinstance(node, list) or key in node else _MISSING
        if old is _MISSING and operation != "set":
            raise _PathError(f"{_fmt(trail)} has no value to {operation}")
        node[key] = _combine(old, value, operation, _fmt(trail))


def resolve_data(data: dict, source: str):
    """A :class:`shoal.Scenario` from scenario-file data, through S's loader.

    Raises :class:`ScenarioFileError` with the loader's own field names.
    """
    try:
        spec = ScenarioFile.model_validate(data)
    except ValidationError:
        try:  # the loader's formatted messages: read the data back as a file
            return parse_scenario(to_toml(data), source)
        except TypeError as exc:
            raise ScenarioFileError(source, [("(scenario)", str(exc))]) from None
    return resolve(spec, source)


def _flatten(table: Mapping, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.extend(_flatten(v, key + "."))
        else:
            out.append((key, v))
    return out


# ---------------------------------------------------------------------------
# Seeds and the design
# ---------------------------------------------------------------------------


def sample_seed(seed: int, sample: int) -> int:
    """The seed of Monte-Carlo sample ``sample`` of a sweep with ``seed`` (63 bits)."""
    state = np.random.SeedSequence([int(seed), int(sample)]).generate_state(1, dtype=np.uint64)
    return int(state[0] >> np.uint64(1))


# NumPy's SeedSequence (pool of 4 uint32 words) and PCG64 (128-bit LCG, XSL-RR output),
# written out in vectorised uint arithmetic so that a million samples' seeds and draws
# cost a second, not a Generator each. The tests check them bit for bit against NumPy's.
_U32 = np.uint32
_U64 = np.uint64
_LOW32 = _U64(0xFFFFFFFF)
_SS_INIT_A, _SS_MULT_A = 0x43B0D7E5, 0x931E8875
_SS_INIT_B, _SS_MULT_B = 0x8B51F9DD, 0x58F38DED
_SS_MIX_L, _SS_MIX_R = 0xCA01F9DD, 0x4973F715
_PCG_MULT = (0x2360ED051FC65DA4, 0x4385DF649FCCF645)  # PCG_DEFAULT_MULTIPLIER_128 (high, low)
_BLOCK = 1 << 13  # samples per block: 64 KiB arrays stay in cache (measured best, 4-16 Ki)


def _uint32_words(n: int) -> list[int]:
    """The uint32 words SeedSequence makes of a non-negative int (little end first)."""
    words = []
    while True:
        words.append(n & 0xFFFFFFFF)
        n >>= 32
        if not n:
            return words


def _seed_sequence_state(entropy: list, n_words: int) -> list[np.ndarray]:
    """``SeedSequence(entropy).generate_state(n_words, uint32)``, one column per sample.

    ``entropy`` holds at most 4 uint32 words, each a scalar or an array over samples.
    """
    hash_a = [_SS_INIT_A]

    def hashmix(value):
        value = value ^ _U32(hash_a[0])
        hash_a[0] = (hash_a[0] * _SS_MULT_A) & 0xFFFFFFFF
        value = value * _U32(hash_a[0])
        return value ^ (value >> _U32(16))

    def mix(x, y):
        r = _U32(_SS_MIX_L) * x - _U32(_SS_MIX_R) * y
        return r ^ (r >> _U32(16))

    shape = np.broadcast_shapes(*(np.shape(e) for e in entropy))
    words = [np.broadcast_to(np.asarray(e, dtype=_U32), shape) for e in entropy]
    words += [np.zeros(shape, _U32)] * (4 - len(words))  # the pool is hashed out with zeros
    with np.errstate(over="ignore"):
        pool = [hashmix(w) for w in words]
        for src in range(4):
            for dst in range(4):
                if src != dst:
                    pool[dst] = mix(pool[dst], hashmix(pool[src]))
        hash_b, out = _SS_INIT_B, []
        for i in range(n_words):
            value = pool[i % 4] ^ _U32(hash_b)
            hash_b = (hash_b * _SS_MULT_B) & 0xFFFFFFFF
            value = value * _U32(hash_b)
            out.append(value ^ (value >> _U32(16)))
    return out


def _join64(words: list[np.ndarray], i: int) -> np.ndarray:
    return words[2 * i].astype(_U64) | (words[2 * i + 1].astype(_U64) << _U64(32))


def sample_seeds(seed: int, samples: np.ndarray) -> np.ndarray:
    """:func:`sample_seed` of many samples at once (uint64; the same numbers, bit for bit)."""
    samples = np.asarray(samples, dtype=np.int64)
    if samples.size and not (samples.min() >= 0 and samples.max() < 2**32):
        raise ValueError("sample indices must be in [0, 2^32)")
    entropy = [_U32(w) for w in _uint32_words(int(seed))] + [samples.astype(_U32)]
    state = _seed_sequence_state(entropy, 2)
    return _join64(state, 0) >> _U64(1)


def _mul128(hi, lo, const):
    """(hi, lo) * const mod 2^128, for uint64 arrays and a (high, low) constant."""
    c_hi, c_lo = _U64(const[0]), _U64(const[1])
    a0, a1 = lo & _LOW32, lo >> _U64(32)
    b0, b1 = c_lo & _LOW32, c_lo >> _U64(32)
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _U64(32)) + (p01 & _LOW32) + (p10 & _LOW32)
    top = p11 + (p01 >> _U64(32)) + (p10 >> _U64(32)) + (mid >> _U64(32))
    return top + hi * c_lo + lo * c_hi, lo * c_lo


def _add128(a_hi, a_lo, b_hi, b_lo):
    lo = a_lo + b_lo
    return a_hi + b_hi + (lo < a_lo).astype(_U64), lo


def _pcg64_uniforms(seeds: np.ndarray, d: int) -> np.ndarray:
    """``default_rng(seed).random(d)`` for each seed (a 63-bit uint64), as columns (d, n)."""
    n = seeds.shape[0]
    # default_rng(seed): PCG64(SeedSequence(seed)), seeded with generate_state(4, uint64)
    # as (state high, state low, increment high, increment low)
    entropy = [(seeds & _LOW32).astype(_U32), (seeds >> _U64(32)).astype(_U32)]
    words = _seed_sequence_state(entropy, 8)
    s_hi, s_lo, i_hi, i_lo = (_join64(words, i) for i in range(4))
    with np.errstate(over="ignore"):
        inc_hi = (i_hi << _U64(1)) | (i_lo >> _U64(63))
        inc_lo = (i_lo << _U64(1)) | _U64(1)
        zero = np.zeros(n, _U64)
        hi, lo = _add128(zero, zero, inc_hi, inc_lo)  # srandom: state 0, one step ...
        hi, lo = _add128(hi, lo, s_hi, s_lo)  # ... plus the seed, one more step
        hi, lo = _add128(*_mul128(hi, lo, _PCG_MULT), inc_hi, inc_lo)
        out = np.empty((d, n))
        for j in range(d):
            hi, lo = _add128(*_mul128(hi, lo, _PCG_MULT), inc_hi, inc_lo)
            x, rot = hi ^ lo, hi >> _U64(58)
            x = (x >> rot) | (x << ((_U64(64) - rot) & _U64(63)))
            out[j] = (x >> _U64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
    return out


def _ndtri(p: np.ndarray) -> np.ndarray:
    from scipy.special import ndtri

    return ndtri(p)


def _ndtr(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


@dataclass(frozen=True)
class Parameter:
    """One varied quantity of a sweep (an ``independent`` wildcard gives one per match).

    Attributes:
        name: its column in the results.
        path: the dotted path as written (may hold ``*``).
        leaves: the concrete paths its value goes to.
        kind: ``values`` (a list), ``grid`` or ``random``.
        operation: ``set``, ``add`` or ``scale``.
        values: the list or grid values (empty for random ones).
        distribution, low, high, mean, std: the random ones' distribution.
        field: where it is in the sweep file (``parameters.2``).
    """

    name: str
    path: str
    leaves: tuple[Trail, ...]
    kind: str
    operation: str
    values: tuple = ()
    distribution: str | None = None
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    field: str = ""

    def from_uniform(self, u: np.ndarray) -> np.ndarray:
        """Map uniforms in [0, 1) to this parameter's distribution (inverse CDF)."""
        u = np.clip(u, np.finfo(float).tiny, 1.0 - np.finfo(float).eps / 2)
        if self.distribution == "uniform":
            return self.low + (self.high - self.low) * u
        a = 0.0 if self.low is None else _ndtr((self.low - self.mean) / self.std)
        b = 1.0 if self.high is None else _ndtr((self.high - self.mean) / self.std)
        x = self.mean + self.std * _ndtri(a + (b - a) * u)
        lo = -np.inf if self.low is None else self.low
        hi = np.inf if self.high is None else self.high
        return np.clip(x, lo, hi)

    def describe(self) -> dict:
        d = {
            "name": self.name,
            "path": self.path,
            "leaves": [".".join(t) for t in self.leaves],
            "kind": self.kind,
            "operation": self.operation,
            "field": self.field,
        }
        if self.kind == "random":
            d["distribution"] = self.distribution
            for k in ("low", "high", "mean", "std"):
                if getattr(self, k) is not None:
                    d[k] = getattr(self, k)
        else:
            d["values"] = list(self.values)
        return d


def _column_type(values: Sequence[Any]) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int64"
    if all(_is_number(v) for v in values):
        return "float64"
    if all(isinstance(v, str) for v in values):
        return "string"
    return "json"


@dataclass
class Sweep:
    """A validated, expanded sweep: its base scenario data, parameters and design.

    Build with :func:`load_sweep`. ``design_values(case)`` gives a case's value
    of every parameter; :meth:`chunk_task` the work of one chunk.
    """

    spec: SweepFile
    source: str
    scenario_source: str
    base: dict
    parameters: tuple[Parameter, ...]
    scheme_names: tuple[str, ...]
    metrics: tuple[str, ...]
    samples: int
    chunk_size: int
    grid_values: tuple[tuple, ...]  # per grid point, the values of the grid parameters
    design_draws: np.ndarray | None  # (samples, n_random) if held (Latin hypercube), else None
    vessels_per_point: np.ndarray  # (n_points,): a case's vessels depend on its grid point only
    column_types: dict[str, str] = field(default_factory=dict)
    fingerprint_value: str | None = field(default=None, repr=False)  # see .fingerprint
    draw_extremes: tuple[int, ...] = ()  # samples drawing each random parameter's min and max
    checked_cases: int = 0  # cases resolved by load_sweep (the others: as their chunk runs)

    @property
    def fingerprint(self) -> str:
        """The sweep's fingerprint (:func:`_fingerprint`), computed on first use: it hashes
        every draw, which ``--check`` never needs."""
        if self.fingerprint_value is None:
            self.fingerprint_value = _fingerprint(self)
        return self.fingerprint_value

    @fingerprint.setter
    def fingerprint(self, value: str) -> None:
        self.fingerprint_value = value

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def seed(self) -> int:
        return self.spec.seed

    @property
    def grid_parameters(self) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.kind != "random")

    @property
    def random_parameters(self) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.kind == "random")

    @property
    def n_points(self) -> int:
        return len(self.grid_values)

    @property
    def n_cases(self) -> int:
        return self.n_points * self.samples

    @property
    def n_schemes(self) -> int:
        return len(self.scheme_names)

    @property
    def n_runs(self) -> int:
        return self.n_cases * self.n_schemes

    @property
    def n_chunks(self) -> int:
        return -(-self.n_runs // self.chunk_size)

    def chunk_runs(self, index: int) -> range:
        start = index * self.chunk_size
        return range(start, min(start + self.chunk_size, self.n_runs))

    def chunk_rows(self, index: int) -> int:
        """Rows of chunk ``index`` (one per run and vessel)."""
        runs = self.chunk_runs(index)
        cases = np.arange(runs.start, runs.stop) // self.n_schemes
        return int(self.vessels_per_point[cases // self.samples].sum())

    @property
    def vessels_per_case(self) -> np.ndarray:
        """(n_cases,) vessels of each case (an array as long as the sweep)."""
        return np.repeat(self.vessels_per_point, self.samples)

    @property
    def random_values(self) -> np.ndarray:
        """(samples, n_random): every sample's draws (held in memory once asked for)."""
        if self.design_draws is None:
            self.design_draws = self.sample_draws(np.arange(self.samples))
        return self.design_draws

    def sample_draws(self, samples: Sequence[int] | np.ndarray) -> np.ndarray:
        """(len(samples), n_random): the draws of these samples, made on demand.

        Independent sampling draws each sample from its own seed, so a million
        samples need not be held: ``default_rng(sample_seed(seed, s)).random(n_random)``
        (vectorised), mapped through each distribution's inverse CDF.
        """
        samples = np.asarray(samples, dtype=np.int64).reshape(-1)
        randoms = self.random_parameters
        if self.design_draws is not None:
            return self.design_draws[samples]
        out = np.empty((samples.size, len(randoms)), order="F")
        if randoms:
            u = _pcg64_uniforms(sample_seeds(self.seed, samples), len(randoms))
            for j, p in enumerate(randoms):
                out[:, j] = p.from_uniform(u[j])
        return out

    def design_values(self, case: int, draws: np.ndarray | None = None) -> dict[str, Any]:
        """The value of every parameter in case ``case`` (by column name).

        ``draws``: the case's sample's row of :meth:`sample_draws`, if already made.
        """
        point, sample = divmod(case, self.samples)
        grid = iter(self.grid_values[point])
        rand = iter(self.sample_draws([sample])[0] if draws is None else draws)
        out = {}
        for p in self.parameters:
            out[p.name] = next(grid) if p.kind != "random" else float(next(rand))
        return out

    def case_data(self, case: int) -> dict:
        """The scenario data of case ``case``: the base with the case's values applied."""
        return _case_data(self.base, self._assignments(), self.design_values(case))

    def scenario(self, case: int):
        """The :class:`shoal.Scenario` of case ``case``."""
        return resolve_data(self.case_data(case), self.scenario_source)

    def _assignments(self) -> tuple:
        return tuple((p.name, p.leaves, p.operation) for p in self.parameters)

    def chunk_task(self, index: int, threads: int | None = None) -> ChunkTask:
        runs = self.chunk_runs(index)
        first, last = runs.start // self.n_schemes, (runs.stop - 1) // self.n_schemes
        cases = []
        draws = self.sample_draws(np.arange(first, last + 1) % self.samples)  # in one go
        for c in range(first, last + 1):
            point, sample = divmod(c, self.samples)
            values = self.design_values(c, draws[c - first])
            cases.append((c, point, sample, sample_seed(self.seed, sample), tuple(values.values())))
        return ChunkTask(
            index=index,
            start=runs.start,
            stop=runs.stop,
            base=self.base,
            source=self.scenario_source,
            assignments=self._assignments(),
            cases=tuple(cases),
            n_schemes=self.n_schemes,
            metrics=self.metrics,
            columns=tuple(self.column_types.items()),
            threads=threads,
            fingerprint=self.fingerprint,
        )

    def describe(self) -> dict:
        """The sweep as resolved (for ``_sweep.json``)."""
        return {
            "name": self.name,
            "description": self.spec.description,
            "source": self.source,
            "scenario": self.spec.scenario,
            "scenario_source": self.scenario_source,
            "schemes": list(self.scheme_names),
            "samples": self.samples,
            "sampling": self.spec.sampling,
            "seed": self.seed,
            "n_points": self.n_points,
            "n_cases": self.n_cases,
            "n_runs": self.n_runs,
            "chunk_size": self.chunk_size,
            "n_chunks": self.n_chunks,
            "parameters": [p.describe() for p in self.parameters],
            "grid": [p.name for p in self.grid_parameters],
            "random": [p.name for p in self.random_parameters],
            "metrics": list(self.metrics),
            "columns": dict(self.column_types),
            "base_scenario": self.base,
        }


def _case_data(base: dict, assignments: Sequence, values: Mapping[str, Any]) -> dict:
    data = copy.deepcopy(base)
    for name, leaves, operation in assignments:
        apply_value(data, leaves, values[name], operation)
    data.setdefault("simulation", {})["record_interval"] = 0.0
    return data


# ---------------------------------------------------------------------------
# Reading and checking a sweep file
# ---------------------------------------------------------------------------


def read_sweep(path: str | Path, text: str | None = None) -> SweepFile:
    """Read and validate a sweep file's own fields (the scenario is checked by load_sweep)."""
    source = str(path)
    if text is None:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SweepFileError(source, [("(file)", "no such file")]) from None
        except IsADirectoryError:
            raise SweepFileError(
                source, [("(file)", "is a folder; expected a TOML file")]
            ) from None
        except UnicodeDecodeError as exc:
            raise SweepFileError(source, [("(file)", f"not UTF-8 text ({exc.reason})")]) from None
        except OSError as exc:
            raise SweepFileError(source, [("(file)", exc.strerror or str(exc))]) from None
    text = text.removeprefix("\ufeff")  # a UTF-8 byte-order mark is not TOML: drop it
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError, RecursionError) as exc:
        raise SweepFileError(source, [("(toml)", f"not valid TOML: {exc}")]) from None
    try:
        return SweepFile.model_validate(data)
    except ValidationError as exc:
        raise SweepFileError(source, _problems_from(exc)) from None


_metric_cache: dict[int, tuple[str, ...]] = {}


def metric_names(scenario=None) -> tuple[str, ...]:
    """The metric columns of :func:`shoal.metrics_table` (identity columns left out)."""
    from .metrics import metrics_table
    from .simulation import METRIC_FIELDS, BatchResult, SimulationOptions

    if scenario is None:
        from .scenarios import paper_scenario

        scenario = paper_scenario()
    n_v = len(scenario.vessels)
    if n_v in _metric_cache:
        return _metric_cache[n_v]
    run = scenario.run_for(scenario.schemes[0])
    fake = BatchResult(
        runs=[run],
        options=SimulationOptions(record_interval=0),
        time=np.zeros(0),
        records=np.zeros((1, 0, n_v, 27)),
        accumulators=np.ones((1, n_v, len(METRIC_FIELDS))),
        status=np.zeros(1, dtype=np.int64),
        failure=np.full((1, 9), np.nan),
        wall_time=0.0,
    )
    cols = metrics_table(fake).columns
    names = tuple(c for c in cols if c not in ("scheme", "run", "vessel", "diverged"))
    _metric_cache[n_v] = names
    return names


def _scenario_file(ref: str, sweep_source: str) -> Path:
    here = Path(sweep_source).parent
    candidate = Path(ref) if Path(ref).is_absolute() else here / ref
    if candidate.exists():
        return candidate
    return find_scenario(ref)


def _overlaps(a: Trail, b: Trail) -> bool:
    return a[: len(b)] == b or b[: len(a)] == a


def _attribute(
    exc: ScenarioFileError, owners: Sequence[tuple[str, Sequence[Trail]]], default: str
) -> list[tuple[str, str]]:
    """The loader's problems, each under the sweep-file field whose paths it concerns."""
    out = []
    for f, msg in exc.problems:
        trail = tuple(f.split("."))
        owner = next(
            (name for name, leaves in owners if any(_overlaps(trail, leaf) for leaf in leaves)),
            default,
        )
        out.append((owner, f"gives {exc.source}: {f}: {msg}"))
    return out


def _wrap_scenario_error(
    exc: ScenarioFileError, field_name: str, prefix: str = ""
) -> list[tuple[str, str]]:
    return [(field_name, f"{prefix}{exc.source}: {f}: {m}") for f, m in exc.problems]


def load_sweep(
    path: str | Path,
    *,
    text: str | None = None,
    samples: int | None = None,
    chunk_size: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    check_cases: bool = True,
) -> Sweep:
    """Read, validate and expand a sweep file.

    Args:
        path: the sweep file (TOML).
        text: its text, if not read from ``path``.
        samples, chunk_size: replace the file's values.
        overrides: more ``set`` entries (dotted scenario path -> value), applied last.
        check_cases: resolve cases through the scenario loader now (all of a sweep
            of up to CHECK_ALL_CASES, else a bounded representative set; see
            ``_cases_to_check``), so that a value the loader rejects is reported
            before anything runs. ``Sweep.checked_cases`` says how many.

    Raises:
        SweepFileError: naming the file, each bad field and what is expected.
    """
    source = str(path)
    spec = read_sweep(path, text)
    problems: list[tuple[str, str]] = []

    # --- base scenario
    try:
        scen_path = _scenario_file(spec.scenario, source)
        base_spec = read_spec(scen_path)
    except ScenarioFileError as exc:
        raise SweepFileError(source, _wrap_scenario_error(exc, "scenario")) from None
    scenario_source = str(scen_path)
    data = base_spec.model_dump(mode="json", exclude_none=True)
    if spec.schemes is not None:
        data["schemes"] = copy.deepcopy(spec.schemes)
        # the sweep's own schemes name plug-in files from the sweep file's folder
        _absolute_plugin_files(data, Path(source).resolve().parent)
    tree = _Tree(data, scenario_source)
    try:  # the base file's own cross-field problems (a path with a gap, ...), or bad schemes
        tree.resolved()
    except ScenarioFileError as exc:
        owners = [("schemes", [("schemes",)])] if spec.schemes is not None else []
        raise SweepFileError(source, _attribute(exc, owners, "scenario")) from None

    # --- fixed changes
    sets = [(f"set.{k}", k, v) for k, v in _flatten(spec.set_)]
    sets += [(f"--set {k}", k, v) for k, v in (overrides or {}).items()]
    set_owners: list[tuple[str, list[Trail]]] = []
    for where, key, value in sets:
        if not re.match(_PATH_RE, key):
            problems.append((where, "expected a dotted path such as simulation.t_end"))
            continue
        if key.split(".")[0] in ("schemes", "name") and not _scheme_value_path(key):
            problems.append((where, f"{key} is not a value to set here; use the sweep's schemes"))
            continue
        try:
            leaves = tree.leaves(key, need_value=False)
            apply_value(tree.data, leaves, value, "set")
            set_owners.append((where, leaves))
        except _PathError as exc:
            problems.append((where, str(exc)))
        except ScenarioFileError as exc:  # an earlier entry broke the scenario
            problems.extend(_attribute(exc, set_owners, where))
            break
        tree._resolved = None
    if problems:
        raise SweepFileError(source, problems)
    try:
        base_scenario = tree.resolved()
    except ScenarioFileError as exc:
        raise SweepFileError(source, _attribute(exc, set_owners, "set")) from None

    # --- parameters
    params: list[Parameter] = []
    for i, ps in enumerate(spec.parameters):
        at = f"parameters.{i + 1}"
        if ps.path.split(".")[0] in ("schemes", "name") and not _scheme_value_path(ps.path):
            problems.append(
                (
                    f"{at}.path",
                    f"{ps.path} cannot be varied; list the schemes in the sweep's schemes (a "
                    "scheme's own values can: schemes.N.observer.ARGUMENT, schemes.N.gains.kp)",
                )
            )
            continue
        try:
            leaves = tree.leaves(
                ps.path, need_value=ps.operation != "set", numeric_only=ps.operation != "set"
            )
        except _PathError as exc:
            problems.append((f"{at}.path", str(exc)))
            continue
        except ScenarioFileError as exc:  # pragma: no cover (the base resolved above)
            problems.extend(_wrap_scenario_error(exc, f"{at}.path"))
            continue
        try:  # a path to a key the scenario file does not have (a typo) shows here
            tree._resolved = None
            tree.resolved()
        except ScenarioFileError as exc:
            problems.extend(_attribute(exc, [(f"{at}.path", leaves)], f"{at}.path"))
            continue
        if ps.kind == "values":
            values = tuple(ps.values)
        elif ps.kind == "grid":
            values = ps.grid.values()
        else:
            values = ()
        if ps.operation != "set" and ps.kind != "random":
            bad = [v for v in values if not (_is_number(v) or _is_numeric(v))]
            if bad:
                problems.append((f"{at}.values", f"{ps.operation} needs numbers; got {_q(bad[0])}"))
                continue
        groups = (
            [(".".join(t), (t,)) for t in leaves]
            if ps.independent
            else [(ps.name or ps.path, tuple(leaves))]
        )
        for name, group in groups:
            params.append(
                Parameter(
                    name=name,
                    path=ps.path,
                    leaves=group,
                    kind=ps.kind,
                    operation=ps.operation,
                    values=values,
                    distribution=ps.distribution,
                    low=ps.low,
                    high=ps.high,
                    mean=ps.mean,
                    std=ps.std,
                    field=at,
                )
            )
    if problems:
        raise SweepFileError(source, problems)
    base_scenario = tree.resolved()

    # --- names and overlaps
    seen_names: dict[str, str] = {}
    seen_leaves: dict[Trail, str] = {}
    for p in params:
        if p.name in IDENTITY_COLUMNS:
            problems.append(
                (f"{p.field}.name", f"{_q(p.name)} is a column of every result; rename")
            )
        if p.name in seen_names and seen_names[p.name] != p.field:
            problems.append(
                (
                    f"{p.field}.name",
                    f"column {_q(p.name)} is also {seen_names[p.name]}; expected unique",
                )
            )
        seen_names.setdefault(p.name, p.field)
        for leaf in p.leaves:
            for other, f in seen_leaves.items():
                if f != p.field and (leaf[: len(other)] == other or other[: len(leaf)] == leaf):
                    problems.append(
                        (
                            f"{p.field}.path",
                            f"{_fmt(leaf)} is also varied by {f} ({_fmt(other)}); expected "
                            "each value varied by one parameter",
                        )
                    )
                    break
            seen_leaves[leaf] = p.field
    names = [p.name for p in params]

    # --- samples
    randoms = [p for p in params if p.kind == "random"]
    n_samples = samples if samples is not None else spec.samples
    if randoms and n_samples is None:
        problems.append(("samples", f"required: {randoms[0].field} is random; how many draws?"))
    if not randoms and n_samples is not None and n_samples > 1:
        problems.append(
            (
                "samples",
                f"{n_samples} samples would repeat identical runs: no parameter has a "
                "distribution; expected 1 or none",
            )
        )
    if samples is not None and samples < 1:
        problems.append(("samples", f"expected at least 1, got {samples}"))
    n_samples = n_samples or 1

    # --- schemes and metrics
    scheme_names = tuple(s.name for s in base_scenario.schemes)
    available = metric_names(base_scenario)
    if spec.metrics is not None:
        for j, m in enumerate(spec.metrics):
            if m not in available:
                close = difflib.get_close_matches(m, available, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append(
                    (
                        f"metrics.{j + 1}",
                        f"unknown metric {_q(m)}{hint}; expected one of: " + ", ".join(available),
                    )
                )
        clash = [m for m in spec.metrics if m in names]
        for m in clash:
            problems.append(("metrics", f"{_q(m)} is also a parameter's column name"))
    metrics = tuple(spec.metrics) if spec.metrics is not None else available
    size = chunk_size if chunk_size is not None else spec.chunk_size or DEFAULT_CHUNK_SIZE
    if size < 1:
        problems.append(("chunk_size", f"expected at least 1, got {size}"))

    n_points = math.prod(len(p.values) for p in params if p.kind != "random")
    n_runs = n_points * n_samples * len(scheme_names)
    if n_runs > MAX_RUNS:
        problems.append(("parameters", f"{n_runs:,} runs; expected at most {MAX_RUNS:,}"))
    draw_bytes = n_samples * len(randoms) * 8  # a Latin hypercube's draws are all held
    if spec.sampling == "latin-hypercube" and draw_bytes > MAX_DRAW_BYTES:
        problems.append(
            (
                "samples",
                f"{n_samples:,} samples x {len(randoms)} random parameters need "
                f"{draw_bytes / 2**30:.1f} GiB for the draws; expected at most "
                f"{MAX_DRAW_BYTES / 2**30:.0f} GiB (fewer samples or random parameters)",
            )
        )
    if problems:
        raise SweepFileError(source, problems)

    # --- design
    grid_params = [p for p in params if p.kind != "random"]
    grid_values = tuple(itertools.product(*(p.values for p in grid_params)))
    draws = None  # independent samples are drawn on demand (Sweep.sample_draws)
    if spec.sampling == "latin-hypercube" and randoms:  # a joint design: held whole
        draws = _uniforms(spec.seed, n_samples, len(randoms), spec.sampling)
        for j, p in enumerate(randoms):
            draws[:, j] = p.from_uniform(draws[:, j])  # in place (column-major)
    sweep = Sweep(
        spec=spec,
        source=source,
        scenario_source=scenario_source,
        base=tree.data,
        parameters=tuple(params),
        scheme_names=scheme_names,
        metrics=metrics,
        samples=n_samples,
        chunk_size=size,
        grid_values=grid_values,
        design_draws=draws,
        vessels_per_point=np.zeros(0, dtype=np.int64),
    )
    sweep.vessels_per_point = _vessel_counts(sweep, len(base_scenario.vessels))
    sweep.column_types = {
        p.name: _column_type(list(p.values)) if p.kind != "random" else "float64" for p in params
    }

    # --- the samples with each random parameter's extreme draws (of the first
    # EXTREMES_SCANNED samples: bounded for any size), then cases through the loader;
    # the fingerprint, a pass over every draw, waits until a run needs it
    sweep.draw_extremes = _scan_draws(sweep, min(sweep.samples, EXTREMES_SCANNED))
    if check_cases:
        _check_cases(sweep)
    return sweep


def _uniforms(seed: int, n: int, d: int, sampling: str) -> np.ndarray:
    """(n, d) uniforms in [0, 1): per sample from its own seed, or a Latin hypercube."""
    if d == 0:
        return np.zeros((n, 0))
    if sampling == "independent":  # default_rng(sample_seed(seed, s)).random(d), vectorised
        out = np.empty((n, d), order="F")  # column-major: each parameter's draws contiguous
        for start in range(0, n, _BLOCK):
            block = np.arange(start, min(start + _BLOCK, n))
            out[start : start + block.size] = _pcg64_uniforms(sample_seeds(seed, block), d).T
        return out
    rng = np.random.default_rng([int(seed), _LHS_TAG, int(n)])
    u = np.empty((n, d), order="F")
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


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
            data = _case_data(sweep.base, assignments, values)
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


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _fingerprint_design(sweep: Sweep) -> str:
    """The hash of the design: base data, parameters, drawn values, schemes, metrics, seed."""
    h = hashlib.sha256()
    h.update(FORMAT.encode())
    h.update(
        _canonical(
            {
                "base": sweep.base,
                "parameters": [p.describe() for p in sweep.parameters],
                "schemes": sweep.scheme_names,
                "metrics": sweep.metrics,
                "samples": sweep.samples,
                "seed": sweep.seed,
                "sampling": sweep.spec.sampling,
                "n_runs": sweep.n_runs,
            }
        ).encode()
    )
    # the draws' row-major bytes, a block of samples at a time (never all held)
    _scan_draws(sweep, sweep.samples, h)
    return h.hexdigest()


EXTREMES_SCANNED = 1 << 17
"""Samples scanned for each random parameter's extreme draws when a sweep is checked."""


def _scan_draws(sweep: Sweep, n: int, h=None) -> tuple[int, ...]:
    """The samples (of the first ``n``) with each random parameter's smallest and largest
    draw; the draws' row-major bytes also go into the hash ``h`` when given."""
    low = high = None
    for start in range(0, n, _BLOCK):
        block = sweep.sample_draws(np.arange(start, min(start + _BLOCK, n)))
        if h is not None:
            h.update(np.ascontiguousarray(block, dtype="<f8").tobytes())
        if block.shape[1]:
            i_lo, i_hi = np.argmin(block, axis=0), np.argmax(block, axis=0)
            cols = np.arange(block.shape[1])
            b_lo, b_hi = block[i_lo, cols], block[i_hi, cols]
            if low is None:
                low, high = (b_lo, i_lo + start), (b_hi, i_hi + start)
            else:  # strictly better only: the first sample wins ties, as np.argmin does
                lo, hi = b_lo < low[0], b_hi > high[0]
                low = (np.where(lo, b_lo, low[0]), np.where(lo, i_lo + start, low[1]))
                high = (np.where(hi, b_hi, high[0]), np.where(hi, i_hi + start, high[1]))
    if low is None:
        return ()
    return tuple(sorted({int(i) for i in (*low[1], *high[1])}))


def _fingerprint(sweep: Sweep) -> str:
    """The sweep's fingerprint: the design, the sweep file's content, the resolved base
    scenario, shoal's version and the engine's source hash (:mod:`shoal.sweep_store`)."""
    from .sweep_store import combine_fingerprint, fingerprint_parts

    return combine_fingerprint(fingerprint_parts(sweep, _fingerprint_design(sweep)))


# ---------------------------------------------------------------------------
# Running one chunk (anywhere: here, or on a Dask worker)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ChunkTask:
    """The work of one chunk, in plain data (pickled to Dask workers).

    Attributes:
        index: the chunk's number (its file name).
        start, stop: its runs, ``range(start, stop)``.
        base: the sweep's base scenario data.
        source: the base scenario file (for messages).
        assignments: per parameter ``(name, leaves, operation)``.
        cases: per case ``(case, point, sample, seed, values)``, values in parameter order.
        n_schemes: schemes per case.
        metrics: metric columns to keep.
        columns: ``(name, type)`` of the parameter columns.
        threads: engine threads (None: all cores).
        fingerprint: the sweep's fingerprint (stored in the file).
    """

    index: int
    start: int
    stop: int
    base: dict
    source: str
    assignments: tuple
    cases: tuple
    n_schemes: int
    metrics: tuple[str, ...]
    columns: tuple[tuple[str, str], ...]
    threads: int | None
    fingerprint: str


def _bad_case(task: ChunkTask, case, point, sample, values, exc) -> SweepCaseError:
    """The error :func:`run_chunk` raises for a case the scenario loader rejects."""
    owners = [
        Parameter(name=n, path=".".join(leaves[0]), leaves=leaves, kind="", operation=op, field=n)
        for n, leaves, op in task.assignments
    ]
    problems = _case_problem(owners, exc, values, point, sample)
    problems = [(f, f"case {case} (chunk {task.index}): {m}") for f, m in problems]
    return SweepCaseError(task.source, problems)


def _arrow_type(kind: str):
    import pyarrow as pa

    return {
        "bool": pa.bool_(),
        "int64": pa.int64(),
        "float64": pa.float64(),
        "string": pa.string(),
        "json": pa.string(),
    }[kind]


def result_schema(columns: Sequence[tuple[str, str]], metrics: Sequence[str], meta: dict | None):
    """The Arrow schema of a sweep's result rows."""
    import pyarrow as pa

    fields = [
        pa.field("run", pa.int64()),
        pa.field("point", pa.int64()),
        pa.field("sample", pa.int64()),
        pa.field("seed", pa.int64()),
        pa.field("scheme", pa.string()),
        pa.field("vessel", pa.int64()),
        pa.field("diverged", pa.bool_()),
        pa.field("diverged_at", pa.float64()),
    ]
    fields += [pa.field(name, _arrow_type(kind)) for name, kind in columns]
    fields += [pa.field(m, pa.float64()) for m in metrics]
    metadata = {_METADATA_KEY: json.dumps(meta).encode()} if meta else None
    return pa.schema(fields, metadata=metadata)


def run_chunk(task: ChunkTask):
    """Simulate one chunk and return its rows as a :class:`pyarrow.Table`.

    A pure function of the task: the same task gives the same table on any
    machine, with any number of engine threads.
    """
    import pyarrow as pa

    from .metrics import metrics_table
    from .simulation import simulate

    names = [name for name, _, _ in task.assignments]
    by_case = {}
    for case, point, sample, seed, values in task.cases:
        vals = dict(zip(names, values, strict=True))
        try:  # load_sweep resolved only some cases: this one may be bad
            scenario = resolve_data(_case_data(task.base, task.assignments, vals), task.source)
        except (ScenarioFileError, _PathError) as exc:
            raise _bad_case(task, case, point, sample, vals, exc) from None
        by_case[case] = (point, sample, seed, vals, scenario)

    # group the runs by simulation options (a sweep may vary dt or t_end)
    groups: dict[Any, list[tuple[int, Any]]] = {}
    for r in range(task.start, task.stop):
        case, k = divmod(r, task.n_schemes)
        scenario = by_case[case][4]
        opts = dataclasses.replace(scenario.options, record_interval=0.0, threads=task.threads)
        groups.setdefault(opts, []).append((r, scenario.run_for(scenario.schemes[k])))

    parts = {}
    for opts, items in groups.items():
        result = simulate([run for _, run in items], opts)
        mt = metrics_table(result)
        for j, (r, _) in enumerate(items):
            parts[r] = (mt[mt["run"] == j], float(result.failure[j, 0]))

    cols: dict[str, list] = {c: [] for c in IDENTITY_COLUMNS}
    kinds = dict(task.columns)
    for name in kinds:
        cols[name] = []
    for m in task.metrics:
        cols[m] = []
    for r in range(task.start, task.stop):
        case = r // task.n_schemes
        point, sample, seed, vals, _ = by_case[case]
        rows, t_fail = parts[r]
        n = len(rows)
        cols["run"] += [r] * n
        cols["point"] += [point] * n
        cols["sample"] += [sample] * n
        cols["seed"] += [seed] * n
        cols["scheme"] += rows["scheme"].tolist()
        cols["vessel"] += rows["vessel"].astype(int).tolist()
        diverged = rows["diverged"].astype(bool).tolist()
        cols["diverged"] += diverged
        cols["diverged_at"] += [t_fail if d else math.nan for d in diverged]
        for name, kind in kinds.items():
            v = vals[name]
            cols[name] += [json.dumps(v) if kind == "json" else v] * n
        for m in task.metrics:
            cols[m] += rows[m].astype(float).tolist()
    meta = {"fingerprint": task.fingerprint, "chunk": task.index, "runs": [task.start, task.stop]}
    schema = result_schema(task.columns, task.metrics, meta)
    return pa.Table.from_pydict(cols, schema=schema)


def warm_worker() -> int:
    """Import shoal and load its compiled kernels (run on each Dask worker first)."""
    from .scenarios import paper_scenario
    from .simulation import simulate

    sc = paper_scenario()
    simulate(sc.runs(), dataclasses.replace(sc.options, t_end=0.05, record_interval=0, threads=1))
    return os.getpid()


# ---------------------------------------------------------------------------
# The results folder (the store itself is shoal.sweep_store)
# ---------------------------------------------------------------------------


class SweepClusterError(RuntimeError):
    """The Dask cluster cannot run the sweep (no scheduler, no live worker); says how to fix."""


def _chunk_path(folder: Path, index: int) -> Path:
    return folder / f"chunk-{index:06d}.parquet"


def read_manifest(folder: str | Path) -> dict:
    """The description of the sweep in a results folder, from its index.

    Raises:
        SweepResultsError: not a results folder, an older shoal's folder, a damaged index.
    """
    from .sweep_store import read_index

    return read_index(folder)


def chunk_files(folder: str | Path) -> list[Path]:
    """The ``chunk-*.parquet`` files of a results folder, in chunk order (not verified)."""
    folder = Path(folder)
    files = [p for p in folder.iterdir() if _CHUNK_RE.match(p.name)]
    return sorted(files, key=lambda p: int(_CHUNK_RE.match(p.name).group(1)))


# ---------------------------------------------------------------------------
# Running a sweep
# ---------------------------------------------------------------------------

_WAIT_POLL_S = 0.5  # how often a client waiting on another client's chunks looks again
_MAX_RESUBMITS = 3  # times a chunk lost with its worker is submitted again


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes:
        folder: the results folder.
        n_runs, n_chunks: the sweep's size.
        chunks_before: chunks already done (verified) when it started.
        chunks_run: chunks run by this call.
        runs_run: runs simulated by this call.
        wall_time: seconds from the first chunk started to the last one written (not
            counting a cluster's start or shutdown).
        startup_time: seconds spent starting or connecting to a cluster and loading the
            compiled kernels on its workers.
        executor: ``local``, ``local-cluster (N workers)`` or the scheduler address.
        chunks_done: chunks done in the folder at the end (this and other clients).
        recomputed: ``(chunk, reason)`` of each chunk found bad and run again.
        resubmitted: chunks submitted again after their Dask worker was lost.
    """

    folder: Path
    n_runs: int
    n_chunks: int
    chunks_before: int
    chunks_run: int
    runs_run: int
    wall_time: float
    startup_time: float
    executor: str
    chunks_done: int = -1
    recomputed: list = field(default_factory=list)
    resubmitted: int = 0

    @property
    def complete(self) -> bool:
        if self.chunks_done >= 0:
            return self.chunks_done == self.n_chunks
        return self.chunks_before + self.chunks_run == self.n_chunks

    @property
    def runs_per_second(self) -> float:
        return self.runs_run / self.wall_time if self.wall_time > 0 else math.nan


def run_sweep(
    sweep: Sweep,
    folder: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    client=None,
    engine_threads: int | None = None,
    overwrite: bool = False,
    progress: bool = False,
    console=None,
    on_chunk: Callable[[int, int, int], None] | None = None,
    worker_timeout: float = 60.0,
    lease_expiry: float | None = None,
    notify: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run every chunk of ``sweep`` that is not done (verified) into ``folder``.

    Args:
        sweep: from :func:`load_sweep`.
        folder: the results folder (created; resumed if it holds this sweep; joined
            if another client is running this sweep there).
        scheduler: address of a Dask scheduler; the chunks run on its workers.
        workers: start a local Dask cluster of this many worker processes.
        client: a connected :class:`distributed.Client` to run on (left open); use it
            rather than ``scheduler`` where the process already has a client.
        engine_threads: engine threads per chunk (default: all cores here, 1 on Dask
            workers, so that workers do not oversubscribe the cores).
        overwrite: start again in a folder that holds another (or this) sweep
            (refused while another client is writing there).
        progress: show a Rich progress bar (chunks done, runs/s, time left).
        console: the Rich console of the progress bar.
        on_chunk: called as ``on_chunk(index, chunks_done, n_chunks)`` after each chunk
            is written and recorded.
        worker_timeout: seconds (on a Dask cluster) to wait for the scheduler to answer
            and for at least one live worker before failing with
            :class:`SweepClusterError`.
        lease_expiry: seconds without a heartbeat after which this client's lease is
            stale (default :data:`shoal.sweep_store.DEFAULT_LEASE_EXPIRY`).
        notify: called with each line worth telling the user (chunks recomputed and
            why, a stale client taken over, chunks retried after a lost worker).

    Raises:
        SweepResultsError: ``folder`` may not be written, holds something else, or
            another client is writing it while ``overwrite`` is asked.
        SweepClusterError: no scheduler or no live worker within ``worker_timeout``.
    """
    from .sweep_store import DEFAULT_LEASE_EXPIRY, SweepStore

    folder = Path(folder)
    if sum(x is not None for x in (scheduler, workers, client)) > 1:
        raise ValueError("give one of scheduler, workers or client")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if not worker_timeout > 0:
        raise ValueError(f"worker_timeout must be > 0 s, got {worker_timeout}")
    tell = notify or (lambda text: None)
    with SweepStore.open(
        sweep,
        folder,
        overwrite=overwrite,
        expiry=lease_expiry or DEFAULT_LEASE_EXPIRY,
        notify=tell,
    ) as store:
        done = store.done_chunks()
        todo = set(range(sweep.n_chunks)) - done
        before = len(done)
        state = {"chunks": 0, "runs": 0, "t0": None, "t1": None, "resubmitted": 0}
        bar = _ProgressBar(sweep, before, progress, console)

        def finished(index: int, table) -> None:
            store.write_chunk(index, table)
            todo.discard(index)
            state["chunks"] += 1
            state["runs"] += len(sweep.chunk_runs(index))
            bar.advance(state["runs"])
            if on_chunk is not None:
                on_chunk(index, before + state["chunks"], sweep.n_chunks)

        t_start = time.perf_counter()
        startup = 0.0
        if scheduler is None and workers is None and client is None:
            executor = "local"
            with bar:
                state["t0"] = bar.start()
                while True:
                    got, waiting = store.claim(todo, 1)
                    if not got:
                        if not waiting:
                            break
                        time.sleep(_WAIT_POLL_S)
                        continue
                    finished(got[0], run_chunk(sweep.chunk_task(got[0], engine_threads)))
                state["t1"] = time.perf_counter()
        else:
            executor, startup = _run_on_dask(
                sweep, store, todo, finished, bar, state, tell,
                scheduler=scheduler, workers=workers, client=client,
                engine_threads=engine_threads, worker_timeout=worker_timeout,
            )  # fmt: skip
        chunks_done = store.n_done()
        recomputed = list(store.recomputed)
    t0 = state["t0"] if state["t0"] is not None else t_start
    t1 = state["t1"] if state["t1"] is not None else time.perf_counter()
    return SweepOutcome(
        folder=folder,
        n_runs=sweep.n_runs,
        n_chunks=sweep.n_chunks,
        chunks_before=before,
        chunks_run=state["chunks"],
        runs_run=state["runs"],
        wall_time=t1 - t0,
        startup_time=startup,
        executor=executor,
        chunks_done=chunks_done,
        recomputed=recomputed,
        resubmitted=state["resubmitted"],
    )


def _run_on_dask(
    sweep, store, todo, finished, bar, state, tell, *, scheduler, workers, client,
    engine_threads, worker_timeout,
) -> tuple[str, float]:  # fmt: skip
    """The chunks of ``todo`` on a Dask cluster; returns ``(executor, startup seconds)``."""
    import concurrent.futures

    from distributed import Client, LocalCluster
    from distributed import wait as dask_wait

    t_start = time.perf_counter()
    cluster = None
    own_client = client is None
    where = scheduler
    # Dask logs every reconnection attempt with a traceback; shoal says what failed instead
    quiet = contextlib.ExitStack()
    quiet.enter_context(_quiet_logger("distributed"))
    try:
        if client is not None:
            executor = where = str(client.scheduler.address)
        elif workers is not None:
            executor = f"local-cluster ({workers} worker{'s' * (workers != 1)})"
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=40,
            )
            client = Client(cluster)
            where = executor
        else:
            executor = scheduler
            try:
                client = Client(scheduler, timeout=f"{worker_timeout}s")
            except OSError as exc:
                raise SweepClusterError(
                    f"cannot reach the Dask scheduler at {scheduler} within {worker_timeout:g} "
                    f"s ({exc}); check the address and that the scheduler runs, or wait "
                    "longer with --worker-timeout SECONDS"
                ) from None
        if todo:
            _wait_for_a_worker(client, where, worker_timeout)
            _warm(client)
        startup = time.perf_counter() - t_start
        threads = engine_threads or 1
        token = uuid.uuid4().hex[:8]
        attempts: dict[int, int] = {}
        pending: dict = {}

        def submit(i: int) -> None:
            n = attempts.get(i, 0)
            key = f"shoal-sweep-{sweep.fingerprint[:12]}-{token}-chunk-{i:06d}-{n}"
            fut = client.submit(
                run_chunk, sweep.chunk_task(i, threads), key=key, pure=False, retries=2
            )
            pending[fut] = i

        with bar:
            state["t0"] = bar.start()
            try:
                no_worker_since = None
                while True:
                    if not pending:
                        got, waiting = store.claim(todo, None)
                        if not got:
                            if not waiting:
                                break
                            time.sleep(_WAIT_POLL_S)
                            continue
                        for i in got:
                            submit(i)
                    try:
                        ready, _ = dask_wait(
                            list(pending), timeout=1.0, return_when="FIRST_COMPLETED"
                        )
                    except TimeoutError:
                        ready = ()
                    if not ready:
                        no_worker_since = _check_workers(
                            client, where, worker_timeout, no_worker_since
                        )
                        continue
                    no_worker_since = None
                    for fut in ready:
                        i = pending.pop(fut)
                        if fut.status == "finished":
                            finished(i, fut.result())
                            fut.release()
                            continue
                        exc = _lost_worker(fut)
                        if exc is None or attempts.get(i, 0) >= _MAX_RESUBMITS:
                            fut.result()  # raises the chunk's own error
                        attempts[i] = attempts.get(i, 0) + 1
                        state["resubmitted"] += 1
                        tell(f"retrying chunk {i}: {exc}")
                        fut.release()
                        submit(i)
                state["t1"] = time.perf_counter()
            except (OSError, concurrent.futures.CancelledError) as exc:
                # CommClosedError, FuturesCancelledError: the scheduler went away
                raise SweepClusterError(
                    f"lost the connection to the Dask scheduler at {where} "
                    f"({type(exc).__name__}: {exc}): restart it and its workers and run the "
                    "same command again (the chunks done are kept)"
                ) from None
            except BaseException:
                with contextlib.suppress(Exception):
                    client.cancel(list(pending))
                raise
    finally:
        if own_client and client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=10)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close(timeout=10)
        quiet.close()
    return executor, startup


@contextlib.contextmanager
def _quiet_logger(name: str):
    """Only critical messages from the logger ``name`` and its children, for a while."""
    import logging

    names = [name] + [n for n in logging.root.manager.loggerDict if n.startswith(name + ".")]
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _no_worker_error(where: str, timeout: float) -> SweepClusterError:
    return SweepClusterError(
        f"no Dask worker is alive at {where} (waited {timeout:g} s): start workers "
        f"(`dask worker {where}`) and run the same command again (the chunks done are "
        "kept), or wait longer with --worker-timeout SECONDS"
    )


def _wait_for_a_worker(client, where: str, timeout: float) -> None:
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        raise _no_worker_error(where, timeout) from None


def _warm(client) -> None:
    """Load the compiled kernels on every worker, best effort: a worker that dies or
    fails here costs nothing (its chunks are simply run elsewhere)."""
    with contextlib.suppress(Exception):
        client.run(warm_worker, on_error="ignore")


def _check_workers(client, where: str, timeout: float, since: float | None) -> float | None:
    """Fail when no worker (or no scheduler) has been alive for ``timeout`` seconds."""
    try:
        alive = len(client.nthreads()) > 0
        why = None
    except Exception as exc:  # noqa: BLE001 (the scheduler went away)
        alive, why = False, exc
    if alive:
        return None
    now = time.monotonic()
    if since is None:
        return now
    if now - since > timeout:
        if why is not None:
            raise SweepClusterError(
                f"lost the Dask scheduler at {where} ({type(why).__name__}: {why}) for "
                f"{timeout:g} s: restart it and its workers and run the same command again "
                "(the chunks done are kept), or wait longer with --worker-timeout SECONDS"
            )
        raise _no_worker_error(where, timeout)
    return since


def _lost_worker(fut) -> str | None:
    """Why ``fut`` failed when its worker (or the scheduler) was lost, else None."""
    from distributed.scheduler import KilledWorker

    if fut.status == "cancelled":
        return "the cluster cancelled it (a scheduler restart or lost connection)"
    try:
        exc = fut.exception(timeout=10)
    except Exception as e:  # noqa: BLE001
        return f"its result could not be fetched ({type(e).__name__})"
    if isinstance(exc, KilledWorker):
        return "the workers running it were lost"
    if isinstance(exc, OSError):
        return f"the connection to its worker failed ({type(exc).__name__})"
    return None


class _ProgressBar:
    """Rich progress: chunks done, runs per second, time left (a no-op when disabled)."""

    def __init__(self, sweep: Sweep, done: int, enabled: bool, console):
        self.sweep = sweep
        self.done = done
        self.enabled = enabled
        self.console = console
        self.progress = None
        self.task = None
        self.t0 = 0.0

    def __enter__(self):
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("chunks"),
                TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(),
                TextColumn("left"),
                TimeRemainingColumn(),
                console=self.console,
            )
            self.progress.__enter__()
            from .usertext import plain

            self.task = self.progress.add_task(  # the description is markup: the name is text
                plain(self.sweep.name), total=self.sweep.n_chunks, completed=self.done,
                rate="- runs/s",
            )  # fmt: skip
        return self

    def start(self) -> float:
        self.t0 = time.perf_counter()
        return self.t0

    def advance(self, runs: int) -> None:
        if self.progress is not None:
            rate = runs / max(time.perf_counter() - self.t0, 1e-9)
            self.progress.update(self.task, advance=1, rate=f"{rate:.1f} runs/s")

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)
        return False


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

    from .sweep_store import verified_tables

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
    ``pool=True`` pools every grid point. See :func:`shoal.sweep_summary.summarize`.
    """
    from .sweep_summary import summarize as _summarize

    return _summarize(df, metrics, by, grid=grid, pool=pool)
