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


def parse_quantity(text: str) -> float:
    """``"40 pi"`` -> 40 pi, ``"-pi/2"`` -> -pi/2, ``"1 deg"`` -> radians(1), ``"2.5"`` -> 2.5."""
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


def _number_in(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError(f"expected {_QUANTITY_HELP}, got a boolean")
    if isinstance(value, str):
        return parse_quantity(value)
    return value


def _triple_in(value: Any) -> Any:
    """A single number stands for the same value on all three axes."""
    if isinstance(value, int | float | str) and not isinstance(value, bool):
        return [value, value, value]
    return value


def _bounded(**bounds) -> Any:
    """A number (or a string with pi or deg) within ``bounds`` (Pydantic's gt, ge, lt, le)."""
    return Annotated[float, BeforeValidator(_number_in), Field(strict=True, **bounds)]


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
