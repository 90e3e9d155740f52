"""Numbers and choices in the scenario file: quantities written with pi and deg, bounded
floats and triples, tagged unions whose errors name one member, and the strict base model
of every section (shared by :mod:`shoal.scenario.schema` and :mod:`shoal.scenario.conditions`).
"""

from __future__ import annotations

import math
import re
import typing
from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
)

from shoal.guidance.path import (
    MAX_LENGTH,
    MAX_TURN,
)

MAX_MAGNITUDE = 1.0e15
"""Largest magnitude of any number in a scenario file: products of two stay far from overflow."""
_ECHO = 80  # characters of user text echoed in a message


def clip_text(text: str, limit: int = _ECHO) -> str:
    """``text`` as is up to ``limit`` characters, else its start + ``"... (N characters)"``."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,} characters)"


# ---------------------------------------------------------------------------
# Numbers with pi and deg
# ---------------------------------------------------------------------------

_QUANTITY = re.compile(
    r"^\s*(?P<sign>[+-])?\s*(?P<num>(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?)?\s*\*?\s*"
    r"(?P<unit>pi|deg)?\s*(/\s*(?P<den>(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?))?\s*$"
)
_QUANTITY_HELP = "a number, or a string such as '40 pi', '-pi/2' or '1 deg'"


UNITS: dict[str, tuple[str, dict[str, float]]] = {
    "m": ("a length", {"m": 1.0, "km": 1000.0, "cm": 0.01, "mm": 0.001}),
    "s": ("a time", {"s": 1.0, "ms": 0.001, "min": 60.0}),
    "Hz": ("a rate", {"Hz": 1.0, "kHz": 1000.0}),
    "m/s": ("a speed", {"m/s": 1.0, "kn": 1852.0 / 3600.0}),
}
"""The units a field of one of these dimensions may be written in (SI unit -> (what it
measures, {unit: its size in the SI unit})): ``"0.2 s"``, ``"200 ms"``, ``"10 Hz"``,
``"4 m"``, ``"0.05 m/s"``, ``"2 kn"``. A bare number is in the SI unit."""
_UNIT_TAIL = re.compile(r"(?P<unit>[A-Za-z]+(/[A-Za-z]+)?)\s*$")


def parse_quantity(text: str, unit: str | None = None) -> float:
    """``"40 pi"`` -> 40 pi, ``"-pi/2"`` -> -pi/2, ``"1 deg"`` -> radians(1), ``"2.5"`` -> 2.5.

    With ``unit`` (a key of :data:`UNITS`: "m", "s", "Hz", "m/s") the text may end with a
    unit of that dimension, converted to the SI unit: ``parse_quantity("200 ms", "s")`` ->
    0.2. A unit of another dimension, or degrees in a quantity that is not an angle, is an
    error that says what the field measures.
    """
    if unit is None:
        return _parse_number(text)
    what, sizes = UNITS[unit]
    examples = [repr(f"2 {u}") for u in sizes]
    help_text = f"expected {what} in {unit}: a number, or a string such as " + (
        f"{', '.join(examples[:-1])} or {examples[-1]}" if len(examples) > 1 else examples[0]
    )
    body, factor = text, 1.0
    tail = _UNIT_TAIL.search(text)
    if tail and tail["unit"] not in ("pi", "deg"):
        written = tail["unit"]
        if written not in sizes:
            other = next((w for w, (_, s) in UNITS.items() if written in s), None)
            is_what = f" ({UNITS[other][0]})" if other is not None else ""
            raise ValueError(f"{help_text}; got {clip_text(repr(text))}{is_what}")
        body, factor = text[: tail.start()], sizes[written]
    if "deg" in body:
        raise ValueError(f"{help_text}; got {clip_text(repr(text))} (degrees are for angles)")
    try:
        value = _parse_number(body)
    except ValueError:
        raise ValueError(f"{help_text}; got {clip_text(repr(text))}") from None
    value *= factor
    if not math.isfinite(value):
        raise ValueError(f"{clip_text(repr(text))} overflows; expected a finite number")
    return value


def _parse_number(text: str) -> float:
    m = _QUANTITY.match(text)
    if not m or not (m["num"] or m["unit"]):
        raise ValueError(f"expected {_QUANTITY_HELP}, got {clip_text(repr(text))}")
    value = float(m["num"]) if m["num"] else 1.0
    if m["unit"] == "pi":
        value = value * math.pi
    elif m["unit"] == "deg":
        value = math.radians(value)
    if m["den"]:
        den = float(m["den"])
        if den == 0:
            raise ValueError(f"division by zero in {clip_text(repr(text))}")
        value = value / den
    if m["sign"] == "-":
        value = -value
    if not math.isfinite(value):  # "1e400", "1e308 pi"
        raise ValueError(f"{clip_text(repr(text))} overflows; expected a finite number")
    return value


def _number_in(value: Any, unit: str | None = None) -> Any:
    if isinstance(value, bool):
        raise ValueError(f"expected {_QUANTITY_HELP}, got a boolean")
    if isinstance(value, str):
        return parse_quantity(value, unit)
    return value


def _triple_in(value: Any) -> Any:
    """A single number stands for the same value on all three axes."""
    if isinstance(value, int | float | str) and not isinstance(value, bool):
        return [value, value, value]
    return value


def _bounded(**bounds) -> Any:
    """A number (or a string with pi or deg) within ``bounds`` (Pydantic's gt, ge, lt, le)."""
    return Annotated[float, BeforeValidator(_number_in), Field(strict=True, **bounds)]


def _in_units(unit: str, **bounds) -> Any:
    """A number in the SI unit ``unit``, or a string with a unit of its dimension
    (:data:`UNITS`), within ``bounds``."""
    return Annotated[
        float,
        BeforeValidator(lambda v: _number_in(v, unit)),
        Field(strict=True, **bounds),
    ]


_M = MAX_MAGNITUDE
Num = _bounded(ge=-_M, le=_M)
Positive = _bounded(gt=0, le=_M)
NonNegative = _bounded(ge=0, le=_M)
# positions (m) and headings (rad): beyond these float64 loses the engine's resolution
Coord = _bounded(ge=-MAX_LENGTH, le=MAX_LENGTH)
Angle = _bounded(ge=-MAX_TURN, le=MAX_TURN)
Vec3 = tuple[Num, Num, Num]
Pose = tuple[Coord, Coord, Angle]
Vec2or3 = Annotated[list[Num], Field(min_length=2, max_length=3)]
PosTriple = Annotated[tuple[Positive, Positive, Positive], BeforeValidator(_triple_in)]


def _either(*choices: tuple[str, Any], test, message: str):
    """A union whose member is picked by ``test(value)`` -> tag (errors name one member)."""
    members = tuple(Annotated[tp, Tag(tag)] for tag, tp in choices)
    return Annotated[
        typing.Union[members],  # noqa: UP007 (a runtime-built union)
        Discriminator(test, custom_error_type="invalid_choice", custom_error_message=message),
    ]


def _tag_str_or_table(value: Any) -> str | None:
    if isinstance(value, str):
        return "~name"
    if isinstance(value, Mapping | BaseModel):
        return "~table"
    return None


def _tag_str_or_list(value: Any) -> str | None:
    if isinstance(value, str):
        return "~name"
    if isinstance(value, list | tuple):
        return "~list"
    return None


class _Model(BaseModel):
    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, frozen=True, validate_default=False
    )
