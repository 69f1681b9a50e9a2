"""The one error type for bad input, so every layer speaks of the same thing.

Library code raises :class:`InputError` naming the *field* (``SimOptions.dt``,
``Sampling.r1``, ``b``, ``plant_constants.m``), the value and what is allowed. The command
line maps fields to its flags (``--dt``, ``--box``) and prints one line with exit status 2.
"""

from __future__ import annotations

import math


class InputError(ValueError):
    """A value outside what a field allows.

    Attributes:
      field: dotted name of the offending field (``"SimOptions.dt"``, ``"b"``), or ``""``.
      value: the offending value (``None`` when the message says everything).
      allowed: what would be accepted, in words.
    """

    def __init__(self, field: str, value, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{field} = {value!r}: {allowed}" if field else allowed)


def require(ok: bool, field: str, value, allowed: str) -> None:
    """Raise :class:`InputError` unless ``ok``."""
    if not ok:
        raise InputError(field, value, allowed)


def finite_number(field: str, value) -> float:
    """``value`` as a float; InputError unless it is a finite real number (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(field, value, "expected a number")
    try:
        value = float(value)
    except OverflowError:  # an integer too large for a float
        raise InputError(field, "a number too large", "must be a finite float") from None
    require(math.isfinite(value), field, value, "must be finite")
    return value


def whole_number(field: str, value, lo: int, hi: int | None = None) -> int:
    """``value`` as an int in [lo, hi]; InputError otherwise (bools and floats refused)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(field, value, "expected a whole number")
    allowed = f"must be >= {lo}" if hi is None else f"must be in [{lo}, {hi}]"
    require(value >= lo and (hi is None or value <= hi), field, value, allowed)
    return value


def choice(field: str, value, choices) -> str:
    """``value`` if it is one of ``choices``; InputError naming them otherwise."""
    require(value in tuple(choices), field, value, f"choose one of {', '.join(map(str, choices))}")
    return value
