"""Text pieces of the generated C: the symbol prefix, its renaming, exact number literals.

The namespace of one export is collision-free with any other's: every symbol is the prefix,
then either ``_`` and one of :data:`PUBLIC_NAMES` (the API: ``arm_step``, ``ARM_U_MAX``) or
``__`` and an internal name (``arm__sig``, ``ARM__MU_PSI``). A prefix is lowercase words of
letters and digits joined by single underscores (no ``__``, no trailing ``_``), so ``__``
marks where a prefix ends and an internal name cannot equal another prefix's symbol; and no
public name ends in ``_`` plus another public name, so ``a`` and ``a_mu`` (or ``a_u``) share
a program.
"""

from __future__ import annotations

import re

import numpy as np

from fxt_jax.errors import InputError

PREFIX_RULE = (
    "a C identifier: lowercase words of letters and digits (the first starting with a letter) "
    "joined by single underscores, at most 32 characters (no __, no trailing _)"
)
#: the API's names after ``prefix_`` (``PREFIX_`` for macros); every other symbol is internal
#: and comes after ``prefix__``
PUBLIC_NAMES = (
    "controller",
    "init",
    "step",
    "N",
    "TC",
    "REAL",
    "USE_FLOAT",
    "LIMITED",
    "U_MAX",
    "ANTI_WINDUP",
    "FIXED_TIME",
    "GRID_RULES",
    "RULES_TOTAL",
    "CONTROLLER",
)


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a valid symbol prefix, else InputError on ``prefix``."""
    word = r"[a-z][a-z0-9]*(?:_[a-z0-9]+)*"
    if not isinstance(prefix, str) or len(prefix) > 32 or not re.fullmatch(word, prefix):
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
    return ", ".join(f"FXT__K({literal(v)})" for v in np.asarray(values, np.float64).reshape(-1))
