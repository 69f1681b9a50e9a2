"""Sampled-data control: the controller as it would run on a microcontroller (docs/scenarios.md).

Every control period Tc = m dt the controller samples the state (plus measurement noise),
computes u, which is held (zero-order hold, clipped at the actuator limit) while the plant
is integrated by m fixed steps of dt; the controller's own states (for the paper's laws
theta_hat, Psi_hat, phi, chi_hat) then advance by one period from the sample and the applied
input: one explicit Euler step unless the controller says otherwise
(``fxt_jax.model.controller.Controller.update``). A rig's delay, quantization and actuator lag
(``fxt_jax.sim.rig``, docs/rig.md) enter here where the plan has them.
Metrics are judged on the true plant state at every dt. The continuous loop of
``fxt_jax.sim.engine.engine`` is a separate, static branch, so the nominal numbers never move.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from fxt_jax.model.controller import Actuation
from fxt_jax.model.numerics import is_exploded
from fxt_jax.model.registry import get_controller
from fxt_jax.plants.plant import plant_rhs
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim import metrics, rig
from fxt_jax.sim.integrators import stepper
from fxt_jax.sim.loop import actuate


def measured(y, world, period):
    """The controller's view of ``y`` in control period ``period``: x plus Gaussian noise of
    sigma ``world.noise`` drawn from ``fold_in(world.key, period)``."""
    draw = jax.random.normal(jax.random.fold_in(world.key, period), y.x.shape, y.x.dtype)
    return y._replace(x=y.x + world.noise * draw)


class Command(NamedTuple):
    """What the controller's sample gives the period it starts.

    Attributes:
      signals: the controller's signals at the sample, ``u`` the control acting in this
        period as the actuator applies it (``u_command`` as commanded, under a limit).
      act: the :class:`~fxt_jax.model.controller.Actuation` of that control (what the
        controller's own laws are fed).
      saturated: whether that control exceeds the limit.
      sent: the register of sent controls for the next period (None without a delay).
      fresh: the control commanded at this sample, limited (a divergence where not finite);
        without a delay it is the acting one.
    """

    signals: NamedTuple
    act: Actuation
    saturated: jnp.ndarray
    sent: jnp.ndarray | None
    fresh: jnp.ndarray


def _actuated(plan, signals, world):
    """(signals with u applied, Actuation, saturated?) of the commanded ``signals.u``."""
    if not plan.limited:
        return (*actuate(signals, None, plan.anti_windup), False)
    signals, act = actuate(signals, world.u_max, plan.anti_windup)
    return signals, act, jnp.abs(act.commanded) > world.u_max


def command(plan, p, t, seen, world, state: rig.RigState | None = None) -> Command:
    """The :class:`Command` at the measurement ``seen``: with a delay the control acting is
    the one commanded d periods ago (``state.sent``; 0 before t0 + d Tc, ``fxt_jax.sim.rig``)."""
    raw = get_controller(p.controller).command(t, seen, p)
    fresh = _actuated(plan, raw, world)
    if not plan.delay_slots:
        return Command(*fresh, None, fresh[0].u)
    acting, sent = rig.delayed(plan, state, raw.u, world)
    return Command(*_actuated(plan, raw._replace(u=acting), world), sent, fresh[0].u)


def final_command(plan, p, t_n, y_n, world, n_steps: int, state=None) -> Command:
    """The :class:`Command` of the last sample t_N (what the controller would command)."""
    seen = rig.measurement(plan, measured(y_n, world, n_steps // plan.substeps), world)
    return command(plan, p, t_n, seen, world, state)


def advance(plan, p, carry, k0, clk, soft, world, unravel, *, n_steps: int, record=None):
    """Steps k0 .. k0 + n_steps - 1 (whole control periods) of the sampled-data loop.

    With ``record`` (``(y, signals, effort, alive, sent) -> dict``, when the plan saves) it
    also returns one record per dt step, as the continuous loop does; the controller's
    quantities in it are those of the period's sample (``sent``: the command sent at it, with
    a delay; None without one).
    """
    m = plan.substeps
    carry_type = type(carry)
    if n_steps % m:
        raise ValueError(f"a segment of {n_steps} steps is not whole control periods of {m} steps")
    dtype = jnp.dtype(plan.dtype)
    plant = get_plant(p.plant)
    controller = get_controller(p.controller)
    step = stepper(plan.integrator, plan.looped)

    rig.check_world(plan, world)
    tau = world.actuator_lag if plan.lagged else None

    def period(carry, j):
        z, acc, sacc, state = carry
        t = clk.t0 + (j * m).astype(dtype) * clk.dt
        # double where: a diverged trajectory computes from rest, so its discarded work has
        # finite partials (as in the continuous loop)
        y, effort = unravel(jnp.where(acc.alive, z, 0.0))
        at_rest = jax.tree_util.tree_map(lambda a: jnp.where(acc.alive, a, 0.0), state)
        seen = rig.measurement(plan, measured(y, world, j), world)
        cmd = command(plan, p, t, seen, world, at_rest)
        signals, act, saturated = cmd.signals, cmd.act, cmd.saturated
        u_applied = act.applied  # held over the period (the effort, peak |u| and chattering)
        acc = metrics.record_failure(acc, metrics.failed_at(z, cmd.fresh, clk), t)
        u_start = at_rest.u_lag if plan.lagged else None

        def plant_f(tk, xe):
            x = jnp.clip(xe[:-1], -clk.blowup, clk.blowup)
            u = rig.plant_input(plan, u_applied, u_start, tau, tk - t)
            dx = plant_rhs(plant, tk, x, u, p.plant_constants)
            return jnp.concatenate([dx, jnp.square(u_applied)[None]]), None

        def substep(c, i):
            xe, acc, sacc = c
            k = j * m + i
            tk = clk.t0 + k.astype(dtype) * clk.dt
            x = xe[:-1]
            magnitude = controller.runaway_magnitude(y._replace(x=x))
            acc, sacc = metrics.observe(
                acc, sacc, k, tk, x, magnitude, u_applied, saturated, clk, soft
            )
            xe_next, _ = step(plant_f, tk, jnp.where(acc.alive, xe, 0.0), clk.dt)
            sent = cmd.fresh if plan.delay_slots else None
            out = record(y._replace(x=x), signals, xe[-1], acc.alive, sent) if record else None
            xe, acc = metrics.commit_step(acc, xe, xe_next, tk + clk.dt, clk)
            return (xe, acc, sacc), out

        xe0 = jnp.concatenate([y.x, effort[None]])
        (xe, acc, sacc), outs = jax.lax.scan(
            substep, (xe0, acc, sacc), jnp.arange(m, dtype=jnp.int32)
        )
        tc = m * clk.dt
        y_next = controller.update(t, seen, signals, act, p, tc)._replace(x=xe[:-1])
        z_next = ravel_pytree((y_next, xe[-1]))[0]
        state_next = rig.advanced(plan, at_rest, cmd.sent, u_applied, tau, tc)
        acc = metrics.record_failure(acc, is_exploded(z_next[:-1], clk.blowup), t + tc)
        kept = jax.tree_util.tree_map(lambda a, b: jnp.where(acc.alive, a, b), state_next, state)
        return carry_type(jnp.where(acc.alive, z_next, z), acc, sacc, kept), outs

    j0 = jnp.asarray(k0, jnp.int32) // m
    periods = j0 + jnp.arange(n_steps // m, dtype=jnp.int32)
    body = jax.checkpoint(period) if plan.checkpoint != "none" else period
    carry, outs = jax.lax.scan(body, carry, periods)
    if outs is not None:  # (periods, m, ...) -> (steps, ...)
        outs = jax.tree_util.tree_map(lambda a: a.reshape((n_steps,) + a.shape[2:]), outs)
    return carry, outs
