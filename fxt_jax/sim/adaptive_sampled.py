"""Error-controlled steps under sampled-data control: the plant strides inside each period.

In sampled-data control (``fxt_jax.sim.sampled_data``) the controller acts only at the
instants t0 + j Tc: it samples the state (plus noise), commands u, which is held (clipped at
the limit) over the period, and its own state advances by one period
(``Controller.update``). Between instants the plant with u held is as smooth as its drift
and disturbance, so error-controlled steps stride there: every control instant is a step
boundary (a step never crosses one, and the pair's first-same-as-last derivative is
evaluated again after the instant, where u jumps), and inside a period the step is the PI
controller's. Only (x, effort) is integrated; the controller's state is constant between
instants. The controller's update is taken at the instant itself, from the sample and the
command of that instant, as the fixed-step loop takes it at the period's end, and judged
(blown up or not) at the next instant, as there. A rig's delay, quantization and actuator lag
(``fxt_jax.sim.rig``) act as there: the register of sent controls and the actuator's output
advance at each instant, and inside a period the plant reads the lag's closed form, a smooth
function of time that the steps resolve like the disturbance.

Metrics as in ``fxt_jax.sim.adaptive`` (the settling time from the Hermite interpolant of
the accepted steps, tail and final values, divergence at an accepted step's end or at an
instant), plus the saturation fraction as the time saturated over the horizon; peak |u|
and chattering (total variation per second) are over the held controls and the command at
t1, as on fixed steps.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from fxt_jax.errors import require
from fxt_jax.model.numerics import is_exploded
from fxt_jax.model.registry import get_controller
from fxt_jax.plants.plant import plant_rhs
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim import embedded, metrics, rig
from fxt_jax.sim.adaptive import AdaptivePlan
from fxt_jax.sim.adaptive_metrics import Acc, Cross, grid_band, summarized
from fxt_jax.sim.diagnostics import component_magnitudes
from fxt_jax.sim.loop import initial_state
from fxt_jax.sim.results import Rollout
from fxt_jax.sim.sampled_data import command, measured
from fxt_jax.sim.scenario import nominal_world


@dataclasses.dataclass(frozen=True)
class SampledPlan(AdaptivePlan):
    """An :class:`~fxt_jax.sim.adaptive.AdaptivePlan` under sampled-data control.

    Attributes (beside the adaptive plan's):
      period: the control period Tc [s].
      limited: the actuator saturates at ``World.u_max``.
      anti_windup: with a limit, the controller's anti-windup acts (docs/scenarios.md).
      delay_slots, quantized, lagged: the rig's structure, as in
        :class:`fxt_jax.sim.engine.Plan` (docs/rig.md).
    """

    period: float = 0.01
    limited: bool = False
    anti_windup: bool = True
    delay_slots: int = 0
    quantized: bool = False
    lagged: bool = False


class SampledLane(NamedTuple):
    """One trajectory between attempts: xe = (x, effort) at t, its derivative k under the
    held control u, the loop state y (flat; its x is refreshed from xe at each instant), the
    index j of the current period, the next step h, the PI memory, the time saturated,
    whether it started and is done, and the rig's state at the period's start (None
    without a delay or a lag)."""

    xe: jnp.ndarray
    y: jnp.ndarray
    t: jnp.ndarray
    h: jnp.ndarray
    k: jnp.ndarray
    u: jnp.ndarray
    saturated: jnp.ndarray
    j: jnp.ndarray
    err_prev: jnp.ndarray
    t_saturated: jnp.ndarray
    started: jnp.ndarray
    done: jnp.ndarray
    acc: Acc
    rig: rig.RigState | None = None


def make(plan: SampledPlan):
    """(start, advance, finish) of one trajectory, with the contract of
    :func:`fxt_jax.sim.engine.engine` (``advance``'s ``n_steps`` counts attempts)."""
    dtype = jnp.dtype(plan.dtype)
    tab = embedded.PAIRS[plan.pair]
    ctrl = embedded.Controller()
    band = grid_band(plan.grid, dtype)

    def flat(p):
        y0 = initial_state(p, dtype)
        z0, unravel = ravel_pytree(y0)
        return y0, z0, unravel

    def field(p, u, blowup, state, t_start, world):
        """The plant and the effort with ``u`` held from ``t_start`` (through the lag from
        ``state.u_lag`` where the actuator lags)."""
        plant = get_plant(p.plant)
        tau = world.actuator_lag if plan.lagged else None
        u_start = state.u_lag if plan.lagged else None

        def g(t, xe):
            x = jnp.clip(xe[:-1], -blowup, blowup)
            u_plant = rig.plant_input(plan, u, u_start, tau, t - t_start)
            dx = plant_rhs(plant, t, x, u_plant, p.plant_constants)
            return jnp.concatenate([dx, jnp.square(u)[None]]), u

        return g

    def period_start(clk, j):
        """t_j = t0 + j Tc, the instant that starts period j."""
        return clk.t0 + j.astype(dtype) * plan.period

    def at(c: SampledLane, t, clk, world):
        """The rig's state at time ``t`` in the current period (before a command is sent)."""
        tau = world.actuator_lag if plan.lagged else None
        sent = None if c.rig is None else c.rig.sent
        return rig.advanced(plan, c.rig, sent, c.u, tau, t - period_start(clk, c.j))

    def instant(p, c: SampledLane, t, j, xe, clk, world, state):
        """At the control instant t (period j), the rig in ``state``: sample, command, hold,
        update the controller. Returns (loop state, held u, saturated, failed, k under the
        new u, the rig's state for the new period)."""
        _, _, unravel = flat(p)
        y = unravel(c.y)._replace(x=xe[:-1])
        seen = rig.measurement(plan, measured(y, world, j), world)
        cmd = command(plan, p, t, seen, world, state)
        act = cmd.act
        y_next = get_controller(p.controller).update(t, seen, cmd.signals, act, p, plan.period)
        z_next = ravel_pytree(y_next._replace(x=xe[:-1]))[0]
        # as the fixed loop: the state reaching t (the controller's as updated at the last
        # instant) and the command; the update made here is judged at the next instant
        failed = metrics.failed_at(jnp.concatenate([ravel_pytree(y)[0], xe[-1:]]), cmd.fresh, clk)
        state = None if state is None else state._replace(sent=cmd.sent)
        k, _ = field(p, act.applied, clk.blowup, state, t, world)(t, xe)
        return z_next, act.applied, cmd.saturated, failed, k, state

    def start(p, soft=None) -> SampledLane:
        y0, z0, _ = flat(p)
        zero = jnp.zeros((), dtype)
        x = jnp.zeros_like(y0.x)
        xe = jnp.concatenate([jnp.asarray(y0.x, dtype), zero[None]])
        cross = Cross(jnp.asarray(-jnp.inf, dtype), zero, x, x, x, x, jnp.ones((), dtype))
        acc = Acc(
            jnp.asarray(True), jnp.asarray(jnp.inf, dtype), cross, zero, jnp.zeros_like(x),
            jnp.abs(xe[:-1]), zero, jnp.asarray(0, jnp.int32), jnp.asarray(0, jnp.int32),
        )  # fmt: skip
        return SampledLane(xe, z0, zero, zero, jnp.zeros_like(xe), zero, jnp.asarray(False),
                           jnp.asarray(0, jnp.int32), jnp.ones((), dtype), zero,
                           jnp.asarray(False), jnp.asarray(False), acc,
                           rig.initial(plan, dtype))  # fmt: skip

    def first(p, c: SampledLane, clk, world) -> SampledLane:
        """The instant t0 (period 0) and the first step (where not yet started)."""
        y, u, saturated, failed, k, state = instant(p, c, clk.t0, 0, c.xe, clk, world, c.rig)
        span = jnp.minimum(plan.period, clk.t1 - clk.t0)
        h0 = embedded.initial_step(c.xe, k, clk.rtol, clk.atol, span)
        outside = jnp.max(c.acc.final_abs) > clk.eps
        acc = c.acc._replace(
            alive=~failed,
            t_fail=jnp.where(failed, clk.t0, jnp.inf).astype(dtype),
            cross=c.acc.cross._replace(t=jnp.where(outside, clk.t0, -jnp.inf).astype(dtype)),
            peak_u=jnp.where(failed, 0.0, jnp.abs(u)),
        )
        new = c._replace(y=y, t=clk.t0, h=h0, k=k, u=u, saturated=saturated, started=True,
                         done=failed, acc=acc, rig=state)  # fmt: skip
        return jax.tree_util.tree_map(lambda a, b: jnp.where(c.started, a, b), c, new)

    def attempt(p, c: SampledLane, clk, world) -> SampledLane:
        active = ~c.done
        periods = jnp.round((clk.t1 - clk.t0) / plan.period).astype(jnp.int32)
        # the next instant, or t1 exactly after the last period (t0 + N Tc may round below it)
        boundary = jnp.where(
            c.j + 1 >= periods, clk.t1, clk.t0 + (c.j + 1).astype(dtype) * plan.period
        )
        room = boundary - c.t
        last = c.t + c.h >= boundary
        h = jnp.where(active, jnp.where(last, room, c.h), 1.0)
        floor = h <= clk.h_min * (1.0 + 1e-6)
        t_new = jnp.where(last, boundary, c.t + h)
        h = t_new - c.t
        g = field(p, c.u, clk.blowup, c.rig, period_start(clk, c.j), world)
        xe1, err, k1, _ = embedded.attempt(tab, g, c.t, c.xe, c.k, h)
        r = embedded.error_norm(err, c.xe, xe1, clk.rtol, clk.atol)
        accept = active & ((r <= 1.0) | floor)
        failed = is_exploded(xe1[:-1], clk.blowup) | ~jnp.isfinite(xe1[-1])
        take = accept & ~failed
        cross, tail = band(c.acc, c.t, h, c.xe[:-1], xe1[:-1], c.k[:-1], k1[:-1], clk)
        # at the next instant (a step that ended on it, before t1): the next period begins
        at_instant = take & last & (boundary < clk.t1)
        y, u, saturated, lost, k_new, state = instant(
            p, c, boundary, c.j + 1, xe1, clk, world, at(c, boundary, clk, world)
        )
        lost = at_instant & lost
        a = c.acc
        diverged = (accept & failed) | lost
        acc = a._replace(
            alive=a.alive & ~diverged,
            t_fail=jnp.where(diverged, t_new, a.t_fail),
            cross=jax.tree_util.tree_map(lambda n, o: jnp.where(take, n, o), cross, a.cross),
            tail_max=jnp.where(take, tail, a.tail_max),
            final_abs=jnp.where(take, jnp.abs(xe1[:-1]), a.final_abs),
            peak_u=jnp.where(at_instant & ~lost, jnp.maximum(a.peak_u, jnp.abs(u)), a.peak_u),
            variation_u=a.variation_u + jnp.where(at_instant & ~lost, jnp.abs(u - c.u), 0.0),
            accepted=a.accepted + accept.astype(jnp.int32),
            rejected=a.rejected + (active & ~accept).astype(jnp.int32),
        )
        h_next = jnp.maximum(h * embedded.step_factor(ctrl, tab.order, r, c.err_prev), clk.h_min)
        step_in = lambda new, old: jnp.where(take, new, old)  # noqa: E731
        # a lost instant keeps the last good state (what runaway is judged from)
        switch = lambda new, old: jnp.where(at_instant & ~lost, new, old)  # noqa: E731
        return SampledLane(
            xe=step_in(xe1, c.xe),
            y=switch(y, c.y),
            t=step_in(t_new, c.t),
            h=jnp.where(active, jnp.where(last & take, jnp.maximum(c.h, h_next), h_next), c.h),
            k=switch(k_new, step_in(k1, c.k)),
            u=switch(u, c.u),
            saturated=switch(saturated, c.saturated),
            j=jnp.where(at_instant & ~lost, c.j + 1, c.j),
            err_prev=step_in(jnp.clip(r, 1e-4, 1.0), c.err_prev),
            t_saturated=c.t_saturated + jnp.where(take & c.saturated, h, 0.0),
            started=c.started,
            done=c.done | ~acc.alive | (take & last & (boundary >= clk.t1)),
            acc=acc,
            rig=jax.tree_util.tree_map(switch, state, c.rig),
        )

    def advance(p, carry, k0, clk, soft=None, *, n_steps: int, world=None):
        require(soft is None, "soft", soft, "adaptive steps have no smooth surrogates")
        world = nominal_world(p.n, dtype) if world is None else world
        rig.check_world(plan, world)
        carry = first(p, carry, clk, world)
        step = lambda c, _: (attempt(p, c, clk, world), None)  # noqa: E731
        return jax.lax.scan(step, carry, None, length=n_steps)[0], None

    def finish(p, carry, clk, soft=None, *, n_steps: int = 0, records=None, world=None):
        y0, _, unravel = flat(p)
        world = nominal_world(p.n, dtype) if world is None else world
        y_n = unravel(carry.y)._replace(x=carry.xe[:-1])
        # the command at t1 (what the controller would send next), as the fixed-step loop
        # folds in its last sample: into the peak, the variation and the divergence check
        # (with the controller's state as last updated)
        seen = rig.measurement(plan, measured(y_n, world, carry.j + 1), world)
        cmd = command(plan, p, clk.t1, seen, world, at(carry, clk.t1, clk, world))
        u_n, acc = cmd.signals.u, carry.acc
        state_n = jnp.concatenate([carry.y, carry.xe[-1:]])
        lost = acc.alive & metrics.failed_at(state_n, cmd.fresh, clk)
        keep = acc.alive & ~lost
        acc = acc._replace(
            alive=acc.alive & ~lost,
            t_fail=jnp.where(lost, clk.t1, acc.t_fail),
            peak_u=jnp.where(keep, jnp.maximum(acc.peak_u, jnp.abs(u_n)), acc.peak_u),
            variation_u=acc.variation_u + jnp.where(keep, jnp.abs(u_n - carry.u), 0.0),
        )
        growth = component_magnitudes(y_n, p) / (1.0 + component_magnitudes(y0, p))
        alive_for = jnp.minimum(acc.t_fail, clk.t1) - clk.t0  # as the fixed loop counts it
        saturated = jnp.where(alive_for > 0, carry.t_saturated / alive_for, 0.0)
        summary = summarized(acc, carry.t, carry.xe[-1], growth, saturated, clk, plan)
        return Rollout(summary, None, records)

    return start, advance, finish
