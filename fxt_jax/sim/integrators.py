"""Fixed-step integrators as tiny pure functions over pytree states.

Each takes ``f(t, y) -> (dy, aux)`` and returns ``(y_next, aux)`` where ``aux`` is what
``f`` reported at the start of the step (the controller's signals at ``(t, y)``), so the
first stage's work is reused for the recorded outputs.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def _axpy(a, x, y):
    """y + a x, leafwise over pytrees."""
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def euler_step(f, t, y, dt):
    """Explicit Euler: y + dt f(t, y)."""
    k1, aux = f(t, y)
    return _axpy(dt, k1, y), aux


def rk4_step(f, t, y, dt):
    """Classical fourth-order Runge-Kutta."""
    k1, aux = f(t, y)
    k2, _ = f(t + 0.5 * dt, _axpy(0.5 * dt, k1, y))
    k3, _ = f(t + 0.5 * dt, _axpy(0.5 * dt, k2, y))
    k4, _ = f(t + dt, _axpy(dt, k3, y))
    incr = jax.tree_util.tree_map(lambda a, b, c, d: a + 2.0 * b + 2.0 * c + d, k1, k2, k3, k4)
    return _axpy(dt / 6.0, incr, y), aux


def rk4_looped(f, t, y, dt):
    """:func:`rk4_step` with its four stages in one ``lax.scan``: one copy of ``f`` in the
    compiled program instead of four. The same operations in the same order (stage s at
    t + c_s dt from y + c_s dt k_(s-1), the sum k1 + 2 k2 + 2 k3 + k4 accumulated left to
    right), so the same numbers; it compiles 1.7-2.4 times faster, and a wide vmapped batch
    of it runs slower (docs/numerics.md, "Compiled size")."""
    dtype = jax.tree_util.tree_leaves(y)[0].dtype
    nodes = jnp.asarray([0.0, 0.5, 0.5, 1.0], dtype)
    weights = jnp.asarray([1.0, 2.0, 2.0, 1.0], dtype)
    zero = jax.tree_util.tree_map(jnp.zeros_like, y)

    def stage(carry, node_weight):
        k, incr = carry
        c, w = node_weight
        k, aux = f(t + c * dt, _axpy(c * dt, k, y))
        return (k, _axpy(w, k, incr)), aux

    (_, incr), aux = jax.lax.scan(stage, (zero, zero), (nodes, weights))
    return _axpy(dt / 6.0, incr, y), jax.tree_util.tree_map(lambda a: a[0], aux)


INTEGRATORS = {"rk4": rk4_step, "euler": euler_step}
_LOOPED = {"rk4": rk4_looped, "euler": euler_step}


def stepper(integrator: str, looped: bool):
    """The step function of ``integrator`` (a key of INTEGRATORS), its stages in a loop where
    ``looped`` (:func:`rk4_looped`; Euler has one stage)."""
    return (_LOOPED if looped else INTEGRATORS)[integrator]


def checkpointed_scan(body, carry, ks):
    """``lax.scan(body, carry, ks)`` with two-level checkpointing for reverse mode.

    The steps are scanned in blocks of about sqrt(N); each block is rematerialised in the
    backward pass and, inside it, each step. Reverse-mode memory is then about 2 sqrt(N)
    carries (not N carries, and not N steps' intermediates), for one extra forward pass.
    """
    n = ks.shape[0]
    block = max(1, math.isqrt(n))
    n_blocks = n // block
    step = jax.checkpoint(body)
    carry, outs = jax.lax.scan(
        jax.checkpoint(lambda c, kb: jax.lax.scan(step, c, kb)),
        carry,
        ks[: n_blocks * block].reshape(n_blocks, block),
    )
    outs = jax.tree_util.tree_map(lambda a: a.reshape((n_blocks * block,) + a.shape[2:]), outs)
    if n_blocks * block == n:
        return carry, outs
    carry, tail = jax.lax.scan(step, carry, ks[n_blocks * block :])
    return carry, jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), outs, tail)
