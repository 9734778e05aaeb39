"""Validation of numeric settings, shared by every stage: one message format, one error type.

Messages read ``"<name>: expected <what>, got <value>"`` and the error is always a :class:`SettingsError`.
"""

from __future__ import annotations

import math

from .errors import SettingsError

__all__ = ["positive_number", "positive_int"]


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
