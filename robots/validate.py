"""Checks of numeric settings, one clear message each (the field, the rule, the unit, the value).

Every options object of the project (transcription options, simulator and plant options, tracking
options and disturbances, controller gains) checks its fields with these when it is made, so a
meaningless request (a negative speed, zero segments, a NaN noise) fails before any work starts,
with one line naming the field: ``speed: must be a finite number > 0 (m/s), got -1.0``.
"""

from __future__ import annotations

import math
from typing import Any


class SettingError(ValueError):
    """A setting is out of range; the message names it."""


def _fmt(unit: str) -> str:
    return f" ({unit})" if unit else ""


def number(name: str, x: Any, unit: str = "") -> float:
    """x as a finite float, else SettingError."""
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise SettingError(f"{name}: must be a finite number{_fmt(unit)}, got {x!r}")
    return float(x)


def positive(name: str, x: Any, unit: str = "") -> float:
    v = number(name, x, unit)
    if not v > 0.0:
        raise SettingError(f"{name}: must be a finite number > 0{_fmt(unit)}, got {x!r}")
    return v


def nonnegative(name: str, x: Any, unit: str = "") -> float:
    v = number(name, x, unit)
    if not v >= 0.0:
        raise SettingError(f"{name}: must be a finite number >= 0{_fmt(unit)}, got {x!r}")
    return v


def fraction(name: str, x: Any) -> float:
    """A margin that is a fraction: 0 <= x < 1."""
    v = number(name, x)
    if not 0.0 <= v < 1.0:
        raise SettingError(f"{name}: must be a fraction in [0, 1), got {x!r}")
    return v


def in_range(name: str, x: Any, lo: float, hi: float, unit: str = "") -> float:
    v = number(name, x, unit)
    if not lo <= v <= hi:
        raise SettingError(f"{name}: must be in [{lo:g}, {hi:g}]{_fmt(unit)}, got {x!r}")
    return v


def count(name: str, x: Any, least: int = 1) -> int:
    """An integer >= least."""
    if isinstance(x, bool) or not isinstance(x, int) or x < least:
        raise SettingError(f"{name}: must be an integer >= {least}, got {x!r}")
    return x


__all__ = ["SettingError", "count", "fraction", "in_range", "nonnegative", "number", "positive"]
