"""Text pieces of the generated C: the symbol prefix, its renaming, exact number literals, and
the actuation every exported controller shares (the limit and the delay, :data:`ACTUATION`).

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
    "DELAY",
)

#: the actuation's fields of every controller struct (after its own state)
ACTUATION_FIELDS = r"""    FXT_REAL u_command; /* the command of the last call, before the limit */
    int saturated;      /* |u_command| > FXT_U_MAX */
    FXT_REAL u_acting;  /* the control acting in the last call's period (FXT_DELAY calls on) */
#if FXT_DELAY > 0
    FXT_REAL queue[FXT_DELAY]; /* the commands of the last FXT_DELAY calls, a ring (internal) */
    int oldest;                /* the ring's oldest entry (internal) */
#endif"""

#: the actuation every controller's fxt_step shares: the limit, the delay's queue, the
#: anti-windup weight (the numpy Controller's ``_actuate``)
ACTUATION = r"""
/* clip(u, -FXT_U_MAX, FXT_U_MAX); u itself without a limit */
static inline FXT_REAL fxt__clip(FXT_REAL u) {
#if FXT_LIMITED
    if (u > FXT_U_MAX) {
        return FXT_U_MAX;
    }
    if (u < -FXT_U_MAX) {
        return -FXT_U_MAX;
    }
#endif
    return u;
}

/* the actuation's part of fxt_init: nothing commanded, nothing sent */
static inline void fxt__actuation_init(fxt_controller *c) {
#if FXT_DELAY > 0
    int i;
    for (i = 0; i < FXT_DELAY; ++i) {
        c->queue[i] = FXT__K(0.0);
    }
    c->oldest = 0;
#endif
    c->u_command = FXT__K(0.0);
    c->saturated = 0;
    c->u_acting = FXT__K(0.0);
}

/* One call's actuation: records the command uc computed now (c->u_command, c->saturated)
 * and queues it. Returns the command acting in this period, the one queued FXT_DELAY calls
 * ago (0 for the first FXT_DELAY calls; uc itself without a delay); c->u_acting is it
 * limited, *w its anti-windup weight min(1, FXT_U_MAX / |acting|) (1 without anti-windup). */
static inline FXT_REAL fxt__actuate(fxt_controller *c, FXT_REAL uc, FXT_REAL *w) {
    FXT_REAL acting = uc;
#if FXT_DELAY > 0
    acting = c->queue[c->oldest];
    c->queue[c->oldest] = uc;
    c->oldest = (c->oldest + 1) % FXT_DELAY;
#endif
    c->u_command = uc;
    c->saturated = 0;
    c->u_acting = fxt__clip(acting);
    *w = FXT__K(1.0);
#if FXT_LIMITED
    c->saturated = FXT__FABS(uc) > FXT_U_MAX;
#if FXT_ANTI_WINDUP
    if (FXT__FABS(acting) > FXT_U_MAX) {
        *w = FXT_U_MAX / FXT__FABS(acting);
    }
#endif
#endif
    return acting;
}
"""


def delay_text(delay: int) -> str:
    """The header comment's line on when the returned command acts (``FXT_DELAY``)."""
    if not delay:
        return "Without a delay (FXT_DELAY 0) u is the control for the period starting now."
    periods = "one period" if delay == 1 else f"{int(delay)} periods"
    return (
        f"With FXT_DELAY {int(delay)} the rig applies u {periods} after the call (its latency):\n"
        " * u acts over the period starting then, and the controller's laws are fed the command\n"
        " * acting now, c.u_acting (returned FXT_DELAY calls ago, 0 for the first calls)."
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
