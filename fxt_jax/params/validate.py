"""The primitive checks of parameter-set JSON: each raises a :class:`ParamError` naming the
key, the value and what is allowed."""

from __future__ import annotations

import math

from fxt_jax.params.paramset import ParamError


def short(value) -> str:
    """repr of ``value``, cut to 60 characters (a hostile value can be huge)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def number(key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{key}: expected a number, got {short(value)} ({type(value).__name__})")
    try:
        result = float(value)
    except OverflowError:
        raise ParamError(f"{key} = {short(value)}: too large for a float; must be finite") from None
    if not math.isfinite(result):
        raise ParamError(f"{key} = {value!r}: must be finite")
    return result


def number_list(key, value, length=None, plant=None):
    if not isinstance(value, (list, tuple)):
        raise ParamError(
            f"{key}: expected a list of numbers, got {short(value)} ({type(value).__name__})"
        )
    if length is not None and len(value) != length:
        whose = f"plant {plant!r} has n = {length}" if plant else f"n = {length}"
        raise ParamError(
            f"{key}: expected {length} values (one per state: {whose}), got {len(value)}"
            + (
                f"; give it {length} comma-separated values (--set {key}=...), or start from a "
                f"preset of order {length}"
                if plant
                else ""
            )
        )
    if len(value) == 0:
        raise ParamError(f"{key}: expected at least one value, got an empty list")
    return [number(f"{key}[{i}]", v) for i, v in enumerate(value)]


def check(key, value, ok, allowed):
    if not ok:
        raise ParamError(f"{key} = {value!r} is out of range: allowed {allowed}")


def choice(key, value, choices):
    if not isinstance(value, str) or value not in choices:
        raise ParamError(f"{key} = {short(value)}: must be one of {', '.join(map(repr, choices))}")
    return value
