"""Error-controlled steps per trajectory: an embedded pair, a PI controller, grid-free metrics.

``engine(plan)`` returns the same ``Engine(start, advance, finish)`` as
:func:`fxt_jax.sim.engine.engine`, so the batch driver vmaps and segments it unchanged, but
one ``advance`` iteration is one *attempted* step: each trajectory (each vmapped lane) has
its own t and h and accepts or rejects on its own (``where``); a lane that reached t1 or
failed is ``done`` and its later iterations change nothing. ``rollout`` runs one trajectory
under a ``while_loop`` until it is done.

Metrics without a fixed grid (:class:`Acc`): the settling time is the last time max_i |x_i|
is above eps, located inside the accepted step where it happens by the cubic Hermite
interpolant of the step's end values and derivatives (``grid`` points per step, then
bisection); tail_max takes the same dense points; effort is the state's quadrature entry;
peak |u| and chattering (total variation of u per second) are over the accepted steps' ends.
Divergence is as for fixed steps (a state beyond the blow-up bound or non-finite, or a
control that is not finite, at an accepted step's end), plus a step size below ``h_min``.

The loop state stays an opaque pytree: it is ravelled with the effort into one flat vector
and only ``y.x`` is read.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from fxt_jax.errors import choice, require
from fxt_jax.model.numerics import is_exploded
from fxt_jax.sim import embedded, metrics
from fxt_jax.sim.diagnostics import component_magnitudes
from fxt_jax.sim.loop import dynamics, initial_state
from fxt_jax.sim.options import TAIL_FRACTION, SimOptions
from fxt_jax.sim.results import Rollout

BISECTIONS = 14  # halvings of a dense interval when locating the band crossing


@dataclasses.dataclass(frozen=True)
class AdaptivePlan:
    """Static structure of an adaptive solve (a hashable jit argument).

    Attributes:
      pair: key of ``fxt_jax.sim.embedded.PAIRS`` (``"tsit5"``, ``"bs3"``, ``"dopri5"``).
      dtype: ``"float64"`` or ``"float32"``.
      save: store the trajectory on the grid t0 + k dt (``rollout`` only).
      grid: dense-output points per accepted step for the band crossing and the tail.
      max_steps: most attempted steps of one trajectory (``rollout``; the batch driver
        counts segments); also the rows of the stored accepted steps.
      looped: the Runge-Kutta stages in a ``fori_loop``: one copy of the vector field to
        compile instead of one per stage (4.7 s against 8.6 s for Tsit5 on 4096 lanes), but
        twice the time per attempt, so off by default.
    """

    pair: str = "dopri5"
    dtype: str = "float64"
    save: bool = False
    grid: int = 8
    max_steps: int = 10_000
    looped: bool = False
    substeps = 0  # no fixed-step periods for the batch driver (a SampledPlan has its own)
    adaptive = True

    def __post_init__(self):
        choice("AdaptivePlan.pair", self.pair, embedded.PAIRS)
        require(self.grid >= 1, "AdaptivePlan.grid", self.grid, "must be >= 1")


class AdaptiveClock(NamedTuple):
    """The traced numbers of an adaptive solve, in its dtype."""

    t0: jnp.ndarray
    t1: jnp.ndarray
    eps: jnp.ndarray
    blowup: jnp.ndarray
    tail_start: jnp.ndarray
    rtol: jnp.ndarray
    atol: jnp.ndarray
    dt: jnp.ndarray  # the stored trajectory's sample spacing
    h_min: jnp.ndarray  # step floor: a step this small is taken whatever its error


def clock(options: SimOptions, dtype=None) -> AdaptiveClock:
    """The :class:`AdaptiveClock` of ``options`` (numpy scalars: placing nine jax scalars
    one by one cost half a millisecond per call, as much as a short solve)."""
    dtype = np.dtype(dtype or options.resolved_dtype)
    o = options
    t0, t1, eps, blowup, rtol, atol, dt, h_min = (
        np.asarray(v, dtype) for v in (o.t0, o.t1, o.eps, o.blowup, o.rtol, o.atol, o.dt, o.h_min)
    )
    tail = np.asarray(t0 + TAIL_FRACTION * (t1 - t0), dtype)
    return AdaptiveClock(t0, t1, eps, blowup, tail, rtol, atol, dt, h_min)


def plan_for(options: SimOptions, **kw) -> AdaptivePlan:
    return AdaptivePlan(options.pair, options.resolved_dtype, max_steps=options.max_steps, **kw)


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


class Lane(NamedTuple):
    """What one trajectory carries between attempts: the flat state z = (loop state, effort)
    at t, f(t, z) (first-same-as-last), the applied control at t, the next step h, the
    previous accepted error (PI memory), whether it started and whether it is done."""

    z: jnp.ndarray
    t: jnp.ndarray
    h: jnp.ndarray
    k: jnp.ndarray
    u: jnp.ndarray
    err_prev: jnp.ndarray
    started: jnp.ndarray
    done: jnp.ndarray
    acc: Acc


def _field(p, blowup, unravel):
    """f(t, z) -> (z', applied u) on the flat state; stage inputs clipped at the bound."""

    def f(t, z):
        y = unravel(jnp.clip(z, -blowup, blowup))[0]
        dy, signals = dynamics(t, y, p)
        return ravel_pytree((dy, jnp.square(signals.u)))[0], signals.u

    return f


def _flat(p, dtype):
    y0 = initial_state(p, dtype)
    z0, unravel = ravel_pytree((y0, jnp.zeros((), dtype)))
    return z0, unravel, y0


def _x(unravel, v):
    return unravel(v)[0].x


def grid_band(grid: int, dtype):
    """``band(acc, t, h, x0, x1, d0, d1, clk) -> (last-outside record, tail max)`` after the
    accepted step (t, x0) -> (t + h, x1) with end derivatives d0, d1: the step and the last of
    its ``grid + 1`` dense points outside the band, if any (the crossing is located by
    :func:`crossing_time` once, at the end), and the tail maximum (the interpolant's exact
    maximum over the step's part in the tail)."""
    frac = jnp.arange(grid + 1, dtype=dtype) / grid

    def band(acc, t, h, x0, x1, d0, d1, clk):
        xs = jax.vmap(lambda s: embedded.hermite(x0, x1, d0, d1, h, s))(frac)  # (grid + 1, n)
        outside = jnp.max(jnp.abs(xs), axis=1) > clk.eps
        j = jnp.max(jnp.where(outside, jnp.arange(grid + 1), -1))
        here = Cross(t, h, x0, x1, d0, d1, j.astype(dtype) / grid)
        cross = jax.tree_util.tree_map(lambda a, b: jnp.where(j >= 0, a, b), here, acc.cross)
        s_lo = jnp.clip((clk.tail_start - t) / h, 0.0, 1.0)
        tail = embedded.hermite_max(x0, x1, d0, d1, h, s_lo)
        tail = jnp.where(t + h >= clk.tail_start, tail, 0.0)
        return cross, jnp.maximum(acc.tail_max, tail)

    return band


def make(plan: AdaptivePlan):
    """(start, advance, finish, solve) of one trajectory; see :func:`fxt_jax.sim.engine.engine`
    for the first three's contract (``advance``'s ``n_steps`` counts attempts, ``k0`` is
    ignored); ``solve(p, clk)`` runs to the end under a while_loop (metrics only)."""
    dtype = jnp.dtype(plan.dtype)
    tab = embedded.PAIRS[plan.pair]
    ctrl = embedded.Controller()

    def start(p, soft=None) -> Lane:
        z0, _, y0 = _flat(p, dtype)
        zero = jnp.zeros((), dtype)
        n = y0.x.shape[0]
        x = jnp.zeros_like(y0.x)
        cross = Cross(jnp.asarray(-jnp.inf, dtype), zero, x, x, x, x, jnp.ones((), dtype))
        acc = Acc(
            jnp.asarray(True), jnp.asarray(jnp.inf, dtype), cross, zero,
            jnp.zeros((n,), dtype), jnp.abs(y0.x), zero, jnp.asarray(0, jnp.int32),
            jnp.asarray(0, jnp.int32),
        )  # fmt: skip
        return Lane(z0, zero, zero, jnp.zeros_like(z0), zero, jnp.ones((), dtype),
                    jnp.asarray(False), jnp.asarray(False), acc)  # fmt: skip

    def first(f, c: Lane, clk) -> Lane:
        """The state at t0 observed and the first step chosen (where not yet started)."""
        k0, u0 = f(clk.t0, c.z)
        h0 = embedded.initial_step(c.z, k0, clk.rtol, clk.atol, clk.t1 - clk.t0)
        x0 = c.acc.final_abs
        failed = metrics.failed_at(c.z, u0, clk)
        acc = c.acc._replace(
            alive=~failed,
            t_fail=jnp.where(failed, clk.t0, jnp.inf).astype(dtype),
            cross=c.acc.cross._replace(
                t=jnp.where(jnp.max(x0) > clk.eps, clk.t0, -jnp.inf).astype(dtype)
            ),
            peak_u=jnp.where(failed, 0.0, jnp.abs(u0)),
        )
        new = Lane(c.z, clk.t0, h0, k0, u0, c.err_prev, jnp.asarray(True), failed, acc)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(c.started, a, b), c, new)

    on_grid = grid_band(plan.grid, dtype)

    def band(unravel, c: Lane, z1, k1, h, clk):
        x0, x1 = _x(unravel, c.z), _x(unravel, z1)
        return on_grid(c.acc, c.t, h, x0, x1, _x(unravel, c.k), _x(unravel, k1), clk)

    def attempt(f, unravel, c: Lane, clk) -> Lane:
        active = ~c.done
        room = clk.t1 - c.t
        last = c.h >= room
        h = jnp.where(last, room, c.h)
        h = jnp.where(active, h, 1.0)  # a done lane steps from its frozen state, discarded
        # at the step floor a step is taken whatever its error estimate: where a fractional
        # power makes the field non-Lipschitz the estimate cannot be met at any step (judged
        # on the step asked for: t + h - t rounds, by 1e-5 of h at t = 10 in float32)
        floor = h <= clk.h_min * (1.0 + 1e-6)
        t_new = jnp.where(last, clk.t1, c.t + h)
        h = t_new - c.t  # the step the clock really takes
        step = embedded.attempt_looped if plan.looped else embedded.attempt
        z1, err, k1, u1 = step(tab, f, c.t, c.z, c.k, h)
        r = embedded.error_norm(err, c.z, z1, clk.rtol, clk.atol)
        accept = active & ((r <= 1.0) | floor)
        reject = active & ~accept
        failed = is_exploded(z1[:-1], clk.blowup) | ~jnp.isfinite(z1[-1]) | ~jnp.isfinite(u1)
        take = accept & ~failed
        cross, tail = band(unravel, c, z1, k1, h, clk)
        a = c.acc
        acc = a._replace(
            alive=a.alive & ~(accept & failed),
            t_fail=jnp.where(accept & failed, t_new, a.t_fail),
            cross=jax.tree_util.tree_map(lambda n, o: jnp.where(take, n, o), cross, a.cross),
            tail_max=jnp.where(take, tail, a.tail_max),
            final_abs=jnp.where(take, jnp.abs(_x(unravel, z1)), a.final_abs),
            peak_u=jnp.where(take, jnp.maximum(a.peak_u, jnp.abs(u1)), a.peak_u),
            variation_u=a.variation_u + jnp.where(take, jnp.abs(u1 - c.u), 0.0),
            accepted=a.accepted + accept.astype(jnp.int32),
            rejected=a.rejected + reject.astype(jnp.int32),
        )
        h_next = jnp.maximum(h * embedded.step_factor(ctrl, tab.order, r, c.err_prev), clk.h_min)
        t = jnp.where(take, t_new, c.t)
        return Lane(
            z=jnp.where(take, z1, c.z),
            t=t,
            h=jnp.where(active, jnp.where(last & take, c.h, h_next), c.h),
            k=jnp.where(take, k1, c.k),
            u=jnp.where(take, u1, c.u),
            err_prev=jnp.where(take, jnp.clip(r, 1e-4, 1.0), c.err_prev),
            started=c.started,
            done=c.done | ~acc.alive | (take & last),
            acc=acc,
        )

    def advance(p, carry: Lane, k0, clk, soft=None, *, n_steps: int, world=None):
        require(soft is None, "soft", soft, "adaptive steps have no smooth surrogates")
        _, unravel, _ = _flat(p, dtype)
        f = _field(p, clk.blowup, unravel)
        carry = first(f, carry, clk)
        carry = jax.lax.scan(lambda c, _: (attempt(f, unravel, c, clk), None), carry, None,
                             length=n_steps)[0]  # fmt: skip
        return carry, None

    def solve(p, clk, buffer=None):
        """Run to the end (while_loop); with ``buffer`` (T, Z, K) also record every accepted
        step's end (rows from 1; row 0 is t0)."""
        _, unravel, _ = _flat(p, dtype)
        f = _field(p, clk.blowup, unravel)
        c = first(f, start(p), clk)

        def cond(state):
            c = state[0]
            return ~c.done & (c.acc.accepted + c.acc.rejected < plan.max_steps)

        def body(state):
            c, buf = state
            new = attempt(f, unravel, c, clk)
            if buf is not None:
                # row `accepted` holds the latest state: a rejected attempt rewrites the same
                # values, a step that diverged repeats the frozen state at the same t (an
                # empty interval the interpolation never selects); no read of the buffer
                i = jnp.minimum(new.acc.accepted, plan.max_steps)
                buf = tuple(b.at[i].set(v) for b, v in zip(buf, (new.t, new.z, new.k)))
            return new, buf

        if buffer is not None:
            buffer = tuple(b.at[0].set(v) for b, v in zip(buffer, (c.t, c.z, c.k)))
        return jax.lax.while_loop(cond, body, (c, buffer))

    def finish(p, carry: Lane, clk, soft=None, *, n_steps: int = 0, records=None, world=None):
        _, unravel, y0 = _flat(p, dtype)
        y_n, effort = unravel(carry.z)
        growth = component_magnitudes(y_n, p) / (1.0 + component_magnitudes(y0, p))
        summary = summarized(carry.acc, carry.t, effort, growth, jnp.zeros((), dtype), clk, plan)
        return Rollout(summary, None, records)

    return start, advance, finish, solve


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
