"""Dotted paths into a scenario file's data (``vessels.*.plant.m11``): expansion of named values
(parameter sets, disturbances) into numbers, and applying a value with an operation (set, add,
scale).
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import (
    ValidationError,
)

from shoal.model.disturbances import MONOMIALS, NO_DISTURBANCE, PAPER_DISTURBANCE, DisturbanceModel
from shoal.model.geometry import CYBERSHIP2_HULL, Hull
from shoal.model.vessel import PARAMETER_SETS, VesselParameters
from shoal.scenario.conditions import HULLS, SEED_FROM_SAMPLE
from shoal.scenario.files import parse_scenario, resolve
from shoal.scenario.schema import (
    ScenarioFile,
    ScenarioFileError,
    parse_quantity,
)
from shoal.scenario.toml import to_toml
from shoal.study.spec import _q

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
    """Vessel coefficients as a scenario-file table (m11 .. d32, and the extended plant's
    coriolis, mass, xg and nonlinear damping where the set has them)."""
    return {k: v if isinstance(v, str) else float(v) for k, v in p.table().items()}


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


def hull_table(hull: Hull) -> dict:
    """A :class:`~shoal.model.geometry.Hull` as a scenario-file hull table."""
    from dataclasses import asdict

    return asdict(hull)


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
                    return copy.deepcopy(self._expand(("fleet", key), fleet[key], next_token))
            if (
                trail[-1:] == ("hull",)
                and next_token is not None
                and (trail[:1] == ("fleet",) or len(trail) == 3)
            ):  # a path into the hull, none given: the hull every vessel has by default
                return hull_table(CYBERSHIP2_HULL)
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
            if key == "hull" and child in HULLS:
                return hull_table(HULLS[child])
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


SAMPLE_SEEDED = ("environment", "network")
"""The sections whose ``seed`` a sweep's [set] may make "sample": each sample its own sea
(``environment.seed``), its own losses and delays (``network.seed``)."""


def sample_seeded(data: dict) -> list[str]:
    """The sections of ``data`` whose seed is "sample"."""
    sections = [(k, data.get(k)) for k in SAMPLE_SEEDED]
    return [k for k, v in sections if isinstance(v, dict) and v.get("seed") == SEED_FROM_SAMPLE]


def seed_from_sample(data: dict, sample_seed: int) -> None:
    """``environment.seed = "sample"`` (a sweep's [set]) becomes the sea seed of the sample
    whose seed is ``sample_seed`` (:func:`shoal.study.sampling.sea_seed`), and
    ``network.seed = "sample"`` its network seed (:func:`shoal.study.sampling.network_seed`),
    in place."""
    from shoal.study.sampling import network_seed, sea_seed

    derive = {"environment": sea_seed, "network": network_seed}
    for key in sample_seeded(data):
        data[key]["seed"] = derive[key](sample_seed)


def resolve_data(data: dict, source: str):
    """A :class:`shoal.Scenario` from scenario-file data, through S's loader.

    ``environment.seed = "sample"`` (or ``network.seed``) left in ``data`` (a sweep's base,
    which no sample owns; every case has its own seed by then, :func:`seed_from_sample`)
    reads as seed 0.

    Raises :class:`ScenarioFileError` with the loader's own field names.
    """
    for key in sample_seeded(data):
        data = {**data, key: {**data[key], "seed": 0}}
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
