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
from fxt_jax.model.registry import get_controller
from fxt_jax.sim import embedded, metrics
from fxt_jax.sim.adaptive_metrics import Acc, Cross, grid_band, summarized
from fxt_jax.sim.diagnostics import component_magnitudes
from fxt_jax.sim.loop import dynamics, initial_state
from fxt_jax.sim.options import TAIL_FRACTION, SimOptions
from fxt_jax.sim.results import Rollout
from fxt_jax.sim.scenario import nominal_world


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
        compile instead of one per stage (4.7 s against 8.6 s for Tsit5 on 4096 lanes; one
        20 s rollout of paper-case1-damped, DP5: 3.2 against 5.4 s), but nearly twice the
        time per attempt (that rollout: 4.9 against 2.7 ms), so off by default.
      limited: continuous control with the actuator limit ``World.u_max`` (the saturation's
        kink is a switching point, as the controller's own are).
      anti_windup: with a limit, the controller's anti-windup acts (docs/scenarios.md).
    """

    pair: str = "dopri5"
    dtype: str = "float64"
    save: bool = False
    grid: int = 8
    max_steps: int = 10_000
    looped: bool = False
    limited: bool = False
    anti_windup: bool = True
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
    # (and the step across a zero of a switching function, Controller.switching)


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


class Lane(NamedTuple):
    """What one trajectory carries between attempts: the flat state z = (loop state, effort)
    at t, f(t, z) (first-same-as-last), the applied control at t, the next step h, the
    previous accepted error (PI memory), whether it started and whether it is done, the
    switching values at t (:meth:`~fxt_jax.model.controller.Controller.switching`), whether
    the actuator saturates at t, the time it spent saturated, and whether the next accepted
    step ends just short of a bracketed zero (the one after it is then taken at the floor)."""

    z: jnp.ndarray
    t: jnp.ndarray
    h: jnp.ndarray
    k: jnp.ndarray
    u: jnp.ndarray
    err_prev: jnp.ndarray
    started: jnp.ndarray
    done: jnp.ndarray
    acc: Acc
    s: jnp.ndarray
    saturated: jnp.ndarray
    t_saturated: jnp.ndarray
    near_zero: jnp.ndarray


class Aux(NamedTuple):
    """What the field reports beside z': the applied control, the switching values, and
    whether the commanded control exceeds the limit."""

    u: jnp.ndarray
    s: jnp.ndarray
    saturated: jnp.ndarray


def _field(p, blowup, unravel, u_max=None, anti_windup: bool = True):
    """f(t, z) -> (z', :class:`Aux`) on the flat state; stage inputs clipped at the bound.
    With ``u_max`` the actuator saturates, and |u_command| - U joins the switching values."""
    controller = get_controller(p.controller)

    def f(t, z):
        y = unravel(jnp.clip(z, -blowup, blowup))[0]
        dy, signals = dynamics(t, y, p, u_max, anti_windup)
        s = controller.switching(y, signals)
        saturated = jnp.asarray(False)
        if u_max is not None:
            excess = jnp.abs(signals.u_command) - u_max
            s, saturated = jnp.concatenate([s, excess[None]]), excess > 0
        return ravel_pytree((dy, jnp.square(signals.u)))[0], Aux(signals.u, s, saturated)

    return f


def _changed_sign(s0, s1):
    """Per switching value: whether it changed sign over a step (a zero at either end counts)."""
    return jnp.sign(s0) != jnp.sign(s1)


def crosses(s0, s1):
    """Whether a switching value changed sign over a step (a zero at either end counts)."""
    return jnp.any(_changed_sign(s0, s1))


def first_zero(s0, s1):
    """The fraction of a step at which the first switching value that changed sign reaches
    0, on the straight line between its values at the step's ends (1 where none changed).
    A value that changed sign has s0 != s1, so the division is safe where it is selected."""
    changed = _changed_sign(s0, s1)
    frac = jnp.where(changed, jnp.clip(s0 / jnp.where(changed, s0 - s1, 1.0), 0.0, 1.0), 1.0)
    return jnp.min(frac, initial=1.0)


def _flat(p, dtype):
    y0 = initial_state(p, dtype)
    z0, unravel = ravel_pytree((y0, jnp.zeros((), dtype)))
    return z0, unravel, y0


def _x(unravel, v):
    return unravel(v)[0].x


def make(plan: AdaptivePlan):
    """(start, advance, finish, solve) of one trajectory; see :func:`fxt_jax.sim.engine.engine`
    for the first three's contract (``advance``'s ``n_steps`` counts attempts, ``k0`` is
    ignored); ``solve(p, clk)`` runs to the end under a while_loop (metrics only)."""
    dtype = jnp.dtype(plan.dtype)
    tab = embedded.PAIRS[plan.pair]
    ctrl = embedded.Controller()

    def field(p, clk, world):
        _, unravel, _ = _flat(p, dtype)
        world = nominal_world(p.n, dtype) if world is None else world
        u_max = world.u_max if plan.limited else None
        return _field(p, clk.blowup, unravel, u_max, plan.anti_windup), unravel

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
        s = jax.eval_shape(_switching_count(p, dtype, plan.limited))
        return Lane(z0, zero, zero, jnp.zeros_like(z0), zero, jnp.ones((), dtype),
                    jnp.asarray(False), jnp.asarray(False), acc, jnp.zeros(s.shape, dtype),
                    jnp.asarray(False), zero, jnp.asarray(False))  # fmt: skip

    def first(f, c: Lane, clk) -> Lane:
        """The state at t0 observed and the first step chosen (where not yet started)."""
        k0, aux = f(clk.t0, c.z)
        h0 = embedded.initial_step(c.z, k0, clk.rtol, clk.atol, clk.t1 - clk.t0)
        x0 = c.acc.final_abs
        failed = metrics.failed_at(c.z, aux.u, clk)
        acc = c.acc._replace(
            alive=~failed,
            t_fail=jnp.where(failed, clk.t0, jnp.inf).astype(dtype),
            cross=c.acc.cross._replace(
                t=jnp.where(jnp.max(x0) > clk.eps, clk.t0, -jnp.inf).astype(dtype)
            ),
            peak_u=jnp.where(failed, 0.0, jnp.abs(aux.u)),
        )
        new = c._replace(t=clk.t0, h=h0, k=k0, u=aux.u, started=jnp.asarray(True), done=failed,
                         acc=acc, s=aux.s, saturated=aux.saturated)  # fmt: skip
        return jax.tree_util.tree_map(lambda a, b: jnp.where(c.started, a, b), c, new)

    on_grid = grid_band(plan.grid, dtype)

    def band(unravel, c: Lane, z1, k1, h, clk):
        x0, x1 = _x(unravel, c.z), _x(unravel, z1)
        return on_grid(c.acc, c.t, h, x0, x1, _x(unravel, c.k), _x(unravel, k1), clk)

    def attempt(f, unravel, c: Lane, clk):
        """One attempted step of every lane: (the new lane, the step's dense coefficients)."""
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
        if plan.looped:
            z1, err, k1, aux = embedded.attempt_looped(tab, f, c.t, c.z, c.k, h)
            ks = None
        else:
            z1, err, k1, aux, ks = embedded.attempt_staged(tab, f, c.t, c.z, c.k, h)
        r = embedded.error_norm(err, c.z, z1, clk.rtol, clk.atol)
        # across a switching value's zero the field is not smooth and the error estimate does
        # not hold (it undershoots the true error a hundredfold there): such a step is taken
        # at the floor, a longer one is rejected and the zero bracketed (below)
        kink = crosses(c.s, aux.s) & ~floor
        accept = active & ((r <= 1.0) | floor) & ~kink
        reject = active & ~accept
        failed = is_exploded(z1[:-1], clk.blowup) | ~jnp.isfinite(z1[-1]) | ~jnp.isfinite(aux.u)
        take = accept & ~failed
        cross, tail = band(unravel, c, z1, k1, h, clk)
        a = c.acc
        acc = a._replace(
            alive=a.alive & ~(accept & failed),
            t_fail=jnp.where(accept & failed, t_new, a.t_fail),
            cross=jax.tree_util.tree_map(lambda n, o: jnp.where(take, n, o), cross, a.cross),
            tail_max=jnp.where(take, tail, a.tail_max),
            final_abs=jnp.where(take, jnp.abs(_x(unravel, z1)), a.final_abs),
            peak_u=jnp.where(take, jnp.maximum(a.peak_u, jnp.abs(aux.u)), a.peak_u),
            variation_u=a.variation_u + jnp.where(take, jnp.abs(aux.u - c.u), 0.0),
            accepted=a.accepted + accept.astype(jnp.int32),
            rejected=a.rejected + reject.astype(jnp.int32),
        )
        h_next = jnp.maximum(h * embedded.step_factor(ctrl, tab.order, r, c.err_prev), clk.h_min)
        # a step across a zero is retried up to half a floor short of where the line between
        # the switching values at its ends puts the zero (at the floor when that is closer),
        # and the step after that approach, across the zero, is taken at the floor
        h_zero = h * first_zero(c.s, aux.s) - 0.5 * clk.h_min
        h_next = jnp.where(
            kink, jnp.maximum(h_zero, clk.h_min), jnp.where(take & c.near_zero, clk.h_min, h_next)
        )
        near_zero = jnp.where(kink, h_zero > clk.h_min, c.near_zero & ~take)
        t = jnp.where(take, t_new, c.t)
        # saturated time: the trapezoid of the indicator at the step's ends
        sat_time = 0.5 * h * (c.saturated.astype(dtype) + aux.saturated.astype(dtype))
        lane = Lane(
            z=jnp.where(take, z1, c.z),
            t=t,
            h=jnp.where(active, jnp.where(last & take, c.h, h_next), c.h),
            k=jnp.where(take, k1, c.k),
            u=jnp.where(take, aux.u, c.u),
            err_prev=jnp.where(take, jnp.clip(r, 1e-4, 1.0), c.err_prev),
            started=c.started,
            done=c.done | ~acc.alive | (take & last),
            acc=acc,
            s=jnp.where(take, aux.s, c.s),
            saturated=jnp.where(take, aux.saturated, c.saturated),
            t_saturated=c.t_saturated + jnp.where(take, sat_time, 0.0),
            near_zero=jnp.where(active, near_zero, c.near_zero),
        )
        q = None if ks is None or tab.dense is None else embedded.dense_coefficients(tab, ks, h)
        return lane, q

    def advance(p, carry: Lane, k0, clk, soft=None, *, n_steps: int, world=None):
        require(soft is None, "soft", soft, "adaptive steps have no smooth surrogates")
        f, unravel = field(p, clk, world)
        carry = first(f, carry, clk)
        carry = jax.lax.scan(lambda c, _: (attempt(f, unravel, c, clk)[0], None), carry, None,
                             length=n_steps)[0]  # fmt: skip
        return carry, None

    def solve(p, clk, buffer=None, world=None):
        """Run to the end (while_loop); with ``buffer`` (T, Z, Q) also record every accepted
        step: row 0 holds t0 and z0, row i the end of accepted step i and, in Q, the step's
        dense coefficients (:func:`~fxt_jax.sim.embedded.dense_coefficients`; for a pair
        without them, f at the row's end, for the cubic Hermite interpolant)."""
        f, unravel = field(p, clk, world)
        c = first(f, start(p), clk)

        def cond(state):
            c = state[0]
            return ~c.done & (c.acc.accepted + c.acc.rejected < plan.max_steps)

        def body(state):
            c, buf = state
            new, q = attempt(f, unravel, c, clk)
            if buf is not None:
                # an accepted step's end goes to row `accepted`; a rejected or diverged attempt
                # writes nothing (its index is past the end and dropped): no read of the buffer
                took = new.acc.accepted > c.acc.accepted
                took &= new.t > c.t
                i = jnp.where(
                    took, jnp.minimum(new.acc.accepted, plan.max_steps), plan.max_steps + 1
                )
                row = (new.t, new.z, new.k if q is None else q)
                buf = tuple(b.at[i].set(v, mode="drop") for b, v in zip(buf, row))
            return new, buf

        if buffer is not None:
            first_row = (c.t, c.z, c.k if tab.dense is None or plan.looped else buffer[2][0])
            buffer = tuple(b.at[0].set(v) for b, v in zip(buffer, first_row))
        return jax.lax.while_loop(cond, body, (c, buffer))

    def finish(p, carry: Lane, clk, soft=None, *, n_steps: int = 0, records=None, world=None):
        _, unravel, y0 = _flat(p, dtype)
        y_n, effort = unravel(carry.z)
        growth = component_magnitudes(y_n, p) / (1.0 + component_magnitudes(y0, p))
        alive_for = jnp.minimum(carry.acc.t_fail, carry.t) - clk.t0
        saturated = jnp.where(
            alive_for > 0, carry.t_saturated / jnp.where(alive_for > 0, alive_for, 1.0), 0.0
        )
        summary = summarized(carry.acc, carry.t, effort, growth, saturated, clk, plan)
        return Rollout(summary, None, records)

    return start, advance, finish, solve


def _switching_count(p, dtype, limited: bool):
    """A function of no arguments whose shape is that of the switching values of ``p``'s
    loop (for ``jax.eval_shape``)."""

    def values():
        z0, unravel, _ = _flat(p, dtype)
        u_max = jnp.asarray(1.0, dtype) if limited else None
        return _field(p, jnp.asarray(1e6, dtype), unravel, u_max)(jnp.zeros((), dtype), z0)[1].s

    return values
