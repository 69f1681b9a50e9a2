"""The metrics of error-controlled steps, without a fixed grid (``fxt_jax.sim.adaptive``).

The settling time is the last time max_i |x_i| is above eps, located inside the accepted step
where it happens by the cubic Hermite interpolant of the step's end values and derivatives
(``grid`` points per step, then bisection); tail_max takes the same dense points; effort is
the state's quadrature entry; peak |u| and chattering (total variation of u per second) are
over the accepted steps' ends. Shared by the continuous (``fxt_jax.sim.adaptive``) and the
sampled-data (``fxt_jax.sim.adaptive_sampled``) loops.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.sim import embedded, metrics

BISECTIONS = 14  # halvings of a dense interval when locating the band crossing


class Cross(NamedTuple):
    """The accepted step [t, t + h] in which max_i |x_i| was last seen above eps, its end
    values and derivatives of x, and ``lo``, the last dense fraction of it outside the band
    (1: outside at its end; t = -inf: never outside)."""

    t: jnp.ndarray
    h: jnp.ndarray
    x0: jnp.ndarray
    x1: jnp.ndarray
    d0: jnp.ndarray
    d1: jnp.ndarray
    lo: jnp.ndarray


def crossing_time(cross: Cross, eps, grid: int):
    """The last time max_i |x_i| > eps: the end of the step when it is outside there, else
    the band crossing after the last outside dense point, by bisection on the Hermite
    interpolant (to 2^-BISECTIONS of a dense interval)."""
    lo, hi = cross.lo, jnp.minimum(cross.lo + 1.0 / grid, 1.0)
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        x = embedded.hermite(cross.x0, cross.x1, cross.d0, cross.d1, cross.h, mid)
        out = jnp.max(jnp.abs(x)) > eps
        lo, hi = jnp.where(out, mid, lo), jnp.where(out, hi, mid)
    return jnp.where(cross.lo >= 1.0, cross.t + cross.h, cross.t + cross.h * 0.5 * (lo + hi))


class Acc(NamedTuple):
    """Running metrics of one adaptive trajectory."""

    alive: jnp.ndarray
    t_fail: jnp.ndarray
    cross: Cross  # the accepted step in which max|x| was last above eps
    peak_u: jnp.ndarray
    tail_max: jnp.ndarray  # (n,)
    final_abs: jnp.ndarray  # (n,)
    variation_u: jnp.ndarray
    accepted: jnp.ndarray  # int32
    rejected: jnp.ndarray  # int32


def grid_band(grid: int, dtype):
    """``band(acc, t, h, x0, x1, d0, d1, clk) -> (last-outside record, tail max)`` after the
    accepted step (t, x0) -> (t + h, x1) with end derivatives d0, d1: the step and the last of
    its ``grid + 1`` dense points outside the band, if any (the crossing is located by
    :func:`crossing_time` once, at the end), and the tail maximum (the interpolant's exact
    maximum over the step's part in the tail)."""
    # the Hermite basis at the grid's fractions, one constant matrix (grid + 1, 4)
    weights = np.stack(embedded.hermite_basis(np.arange(grid + 1) / grid), axis=1).astype(dtype)

    def band(acc, t, h, x0, x1, d0, d1, clk):
        xs = weights @ jnp.stack([x0, h * d0, x1, h * d1])  # (grid + 1, n)
        outside = jnp.max(jnp.abs(xs), axis=1) > clk.eps
        j = jnp.max(jnp.where(outside, jnp.arange(grid + 1), -1))
        here = Cross(t, h, x0, x1, d0, d1, j.astype(dtype) / grid)
        cross = jax.tree_util.tree_map(lambda a, b: jnp.where(j >= 0, a, b), here, acc.cross)
        s_lo = jnp.clip((clk.tail_start - t) / h, 0.0, 1.0)
        tail = embedded.hermite_max(x0, x1, d0, d1, h, s_lo)
        tail = jnp.where(t + h >= clk.tail_start, tail, 0.0)
        return cross, jnp.maximum(acc.tail_max, tail)

    return band


def summarized(acc: Acc, t_end, effort, growth, saturation_fraction, clk, plan) -> metrics.Summary:
    """The :class:`~fxt_jax.sim.metrics.Summary` of a finished lane (``t_end``: where its
    clock stopped; before t1 and not failed, the step budget ran out: not settled, which
    rollout and the batch driver refuse; ``growth``: each component's growth, for runaway)."""
    stopped = acc.alive & (t_end < clk.t1)
    t_out = crossing_time(acc.cross, clk.eps, plan.grid)
    status = jnp.where(
        ~acc.alive,
        int(metrics.Status.DIVERGED),
        jnp.where(t_out < clk.t1, int(metrics.Status.SETTLED), int(metrics.Status.NOT_SETTLED)),
    ).astype(jnp.int32)
    status = jnp.where(stopped, int(metrics.Status.NOT_SETTLED), status)
    settled = status == int(metrics.Status.SETTLED)
    return metrics.Summary(
        status=status,
        settling_time=jnp.where(settled, jnp.maximum(t_out, clk.t0), clk.t1),
        effort=effort,
        peak_u=acc.peak_u,
        final_abs=acc.final_abs,
        # a diverged trajectory's frozen state stands for the rest of the horizon
        tail_max=jnp.where(acc.alive, acc.tail_max, jnp.maximum(acc.tail_max, acc.final_abs)),
        t_fail=acc.t_fail,
        runaway=jnp.where(acc.alive, -1, jnp.argmax(growth)).astype(jnp.int32),
        saturation_fraction=saturation_fraction,
        chattering=acc.variation_u / (clk.t1 - clk.t0),
    )
