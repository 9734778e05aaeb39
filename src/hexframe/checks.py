"""Validation of numeric settings, shared by every stage: one message format, one error type.

Messages read ``"<name>: expected <what>, got <value>"`` and the error is always a :class:`SettingsError`.
"""

from __future__ import annotations

import math

from .errors import SettingsError

__all__ = ["positive_number", "positive_int", "angle_range", "cell_counts"]


def positive_number(value, name: str, *, allow_none: bool = False) -> float | None:
    """``value`` as a finite float > 0 (``None`` passes through when ``allow_none``)."""
    if value is None and allow_none:
        return None
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise SettingsError(f"{name}: expected a positive number, got {value!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise SettingsError(f"{name}: expected a positive number, got {value!r}")
    return f


def positive_int(value, name: str, *, what: str = "a positive whole number") -> int:
    """``value`` as an int >= 1; floats are accepted only when whole (3.0, not 3.5)."""
    try:
        f = float(value)
    except (TypeError, ValueError, OverflowError):
        raise SettingsError(f"{name}: expected {what}, got {value!r}") from None
    if not math.isfinite(f) or f != int(f) or f < 1:
        raise SettingsError(f"{name}: expected {what}, got {value!r}")
    return int(f)


def angle_range(angles) -> tuple[float, float]:
    """``(min, max)`` node angles in degrees with 0 <= min < max <= 180."""
    try:
        if len(angles) != 2:
            raise ValueError
        lo, hi = float(angles[0]), float(angles[1])
    except (TypeError, ValueError, IndexError):
        raise SettingsError(f"angles: expected (min, max) in degrees, got {angles!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi <= 180.0):
        raise SettingsError(f"angles: expected 0 <= min < max <= 180 degrees, got {angles!r}")
    return lo, hi


def cell_counts(cells) -> tuple[int, int]:
    """``(nu, nv)`` cell counts, each a positive whole number."""
    try:
        cu, cv = cells
    except (TypeError, ValueError):
        raise SettingsError(f"cells: expected two counts (nu, nv), got {cells!r}") from None
    return positive_int(cu, "cells[u]"), positive_int(cv, "cells[v]")
