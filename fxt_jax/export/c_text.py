"""Text pieces of the generated C: the symbol prefix, its renaming, exact number literals."""

from __future__ import annotations

import re

import numpy as np

from fxt_jax.errors import InputError

PREFIX_RULE = "a C identifier: a lowercase letter, then lowercase letters, digits or _ (<= 32)"


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a valid symbol prefix, else InputError on ``prefix``."""
    if not isinstance(prefix, str) or not re.fullmatch(r"[a-z][a-z0-9_]{0,31}", prefix):
        raise InputError("prefix", prefix, PREFIX_RULE)
    return prefix


def renamed(text: str, prefix: str) -> str:
    """``text`` with the default symbols fxt_* / FXT_* renamed to prefix_* / PREFIX_*."""
    check_prefix(prefix)
    text = re.sub(r"\bfxt_", f"{prefix}_", text)
    return re.sub(r"\bFXT_", f"{prefix.upper()}_", text)


def literal(value) -> str:
    """A float64 as a C double literal that reads back exactly (shortest round trip)."""
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"cannot export the non-finite constant {value!r}")
    text = repr(value)
    return text if any(c in text for c in ".e") else text + ".0"


def real_array(values) -> str:
    return ", ".join(f"FXT_K({literal(v)})" for v in np.asarray(values, np.float64).reshape(-1))
