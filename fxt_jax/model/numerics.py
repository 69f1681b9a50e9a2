"""Singular and branching operations, each with an exact forward value and a finite gradient.

Every place where the paper's formulas are not smooth lives here, so that the rest of the
package can stay plain `jax.numpy`. A single NaN in one sample poisons a whole batched
gradient, so each function below documents its derivative at the singular point and has a
test that the gradient there is finite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _safe_log_abs(x):
    """log|x| with log|0| replaced by 0 (only ever used where the result is masked out)."""
    ax = jnp.abs(x)
    return jnp.log(jnp.where(ax > 0, ax, jnp.ones_like(ax)))


@jax.custom_jvp
def sig(x, a):
    """sig^a(x) = sign(x) |x|^a, the paper's fractional power (Notation, Section 1).

    Exact for every real ``x`` and ``a > 0``; ``sig(0, a) == 0``.

    Derivatives (custom JVP):
      * d/dx = a |x|^(a-1) for x != 0. At x == 0 it is 1 for a == 1 (the identity) and 0
        otherwise. For a > 1 that is the true derivative; for a < 1 the true derivative is
        +inf, and 0 is the documented choice (a subgradient convention, as for relu at 0)
        so that gradients stay finite when a state or error variable is exactly 0.
      * d/da = sig^a(x) log|x|, which is 0 at x == 0.

    Args:
      x: array of reals.
      a: exponent, broadcastable against ``x``; the paper's exponents are all > 0.

    Returns:
      Array of ``sign(x) * |x|**a`` with the broadcast shape and dtype of ``x``.
    """
    log_ax = _safe_log_abs(x)
    return jnp.where(x == 0, jnp.zeros_like(x), jnp.sign(x) * jnp.exp(a * log_ax))


@sig.defjvp
def _sig_jvp(primals, tangents):
    x, a = primals
    dx, da = tangents
    log_ax = _safe_log_abs(x)
    nonzero = x != 0
    value = jnp.where(nonzero, jnp.sign(x) * jnp.exp(a * log_ax), jnp.zeros_like(x))
    at_zero = jnp.where(a == 1, jnp.ones_like(value), jnp.zeros_like(value))
    dvalue_dx = jnp.where(nonzero, a * jnp.exp((a - 1) * log_ax), at_zero)
    dvalue_da = value * log_ax
    return value, dvalue_dx * dx + dvalue_da * da


def is_exploded(v, bound):
    """True when any entry of the array ``v`` is non-finite or exceeds ``bound`` in magnitude.

    Used to declare a trajectory diverged (divergence is a result, not a crash:
    docs/paper-notes.md).
    """
    return jnp.any(~jnp.isfinite(v) | (jnp.abs(v) > bound))
