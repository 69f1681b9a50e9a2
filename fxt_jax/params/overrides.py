"""``--set KEY=VALUE`` assignments applied to a parameter set's JSON-style dict."""

from __future__ import annotations

import copy

from fxt_jax.params.paramset import ParamError
from fxt_jax.params.schema import LIST_KEYS, OPTIONAL, REQUIRED, STRING_KEYS

_NESTED = ("fuzzy", "plant_constants", "gains")
SETTABLE = tuple(k for k in REQUIRED + OPTIONAL if k not in ("provenance", "name", *_NESTED))


def _parse_value(key: str, text: str):
    if key in STRING_KEYS:
        return text
    try:
        if key in LIST_KEYS:
            items = [t.strip() for t in text.split(",")]
            if any(t == "" for t in items):
                raise ValueError
            return [float(t) for t in items]
        return float(text)
    except ValueError:
        kind = "comma-separated numbers (no empty items)" if key in LIST_KEYS else "a number"
        raise ParamError(f"--set {key}={text}: expected {kind}") from None


def apply_overrides(d: dict, assignments) -> dict:
    """Apply ``KEY=VALUE`` strings to a parameter dict (a new dict; nested keys with dots).

    List values are comma-separated (``observer_damping=2,2``); ``fuzzy.width=1.5`` and
    ``plant_constants.m=1.2`` reach nested keys. The result still has to pass
    :func:`fxt_jax.params.schema.from_dict`. A key set twice is refused (which one was meant?).
    """
    out = copy.deepcopy(d)
    seen = set()
    for item in assignments or ():
        key, eq, text = (s.strip() for s in item.partition("="))
        if not eq or not key:
            raise ParamError(f"--set {item!r}: expected KEY=VALUE")
        if key in seen:
            raise ParamError(f"--set {key}: given twice")
        seen.add(key)
        value = _parse_value(key, text)
        head, _, tail = key.partition(".")
        if tail:
            if head not in _NESTED or not tail:
                raise ParamError(
                    f"--set {key}: only fuzzy.*, plant_constants.* and gains.* are nested keys"
                )
            if not isinstance(out.get(head, {}), dict):
                raise ParamError(f"--set {key}: {head} is not an object in this parameter set")
            out.setdefault(head, {})[tail] = value
        elif key not in SETTABLE:
            raise ParamError(
                f"--set {key}: unknown key; settable: {', '.join(SETTABLE)}, fuzzy.*, "
                "plant_constants.*, gains.*"
            )
        else:
            out[key] = value
    return out
