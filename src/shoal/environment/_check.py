"""Validation helpers shared by the environment's dataclasses: messages name the field."""

from __future__ import annotations

import math


def finite(owner: str, name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")
    return float(value)


def positive(owner: str, name: str, value) -> float:
    v = finite(owner, name, value)
    if not v > 0:
        raise ValueError(f"{owner}.{name} must be positive, got {value!r}")
    return v


def non_negative(owner: str, name: str, value) -> float:
    v = finite(owner, name, value)
    if v < 0:
        raise ValueError(f"{owner}.{name} must be >= 0, got {value!r}")
    return v


def count(owner: str, name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{owner}.{name} must be a whole number in [{low}, {high}], got {value!r}")
    return value
