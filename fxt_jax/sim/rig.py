"""A rig's realities in the sampled-data loop: measurement quantization, a transport delay of
whole control periods and a first-order actuator lag (docs/rig.md).

Both sampled-data loops (``fxt_jax.sim.sampled_data`` on fixed steps,
``fxt_jax.sim.adaptive_sampled`` on error-controlled ones) call these pure functions, so the
two compute the same semantics. Which of the three act is static (the plan's
``delay_slots``, ``quantized``, ``lagged``); their values are traced (``World.delay``,
``World.quantization``, ``World.actuator_lag``). With none acting nothing here is called and
the loops are today's, bit for bit.

* **Quantization**: y_i = q_i round((x_i + nu_i) / q_i) where q_i > 0, y_i = x_i + nu_i where
  q_i = 0. The value is exact; its derivative is the straight-through estimator (identity in
  the measurement, 0 in q), so a gradient through the loop keeps the feedback's sensitivity
  instead of the staircase's zero.
* **Delay**: the control computed from the sample at t_j acts on [t_(j+d), t_(j+d+1)); before
  that, u = 0. The loop carries the commanded controls of the last D periods (D = the
  largest delay the scenario allows, static; d <= D traced), newest first.
* **Actuator lag**: u_a' = (u_h - u_a) / tau, u_a(t0) = 0, with u_h the held (limited,
  delayed) command. u_h is constant over a period, so inside the period starting at t_j
  u_a(t) = u_h + (u_a(t_j) - u_h) exp(-(t - t_j) / tau) exactly: the plant's field reads
  u_a(t) in closed form, and the loop carries u_a at each period's start. No stiffness enters
  the integrator, whatever tau.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from fxt_jax.errors import require


class RigState(NamedTuple):
    """What a rig adds to a trajectory's carry (a field is None where its knob does not act).

    Attributes:
      sent: (D,) the commanded controls of periods j-1, ..., j-D (0 before t0).
      u_lag: () the actuator's output u_a at the current period's start.
    """

    sent: jnp.ndarray | None = None
    u_lag: jnp.ndarray | None = None


def check_world(plan, world) -> None:
    """Refuse a World that lacks a value the plan's rig reads (InputError naming it)."""
    for needed, name in ((plan.quantized, "quantization"), (plan.lagged, "actuator_lag")):
        require(
            not needed or getattr(world, name) is not None,
            f"World.{name}",
            None,
            f"the scenario has {name}: give its World (fxt_jax.sim.scenario.fixed, or worlds "
            "of a draw)",
        )


def initial(plan, dtype) -> RigState | None:
    """The rig's state at t0: nothing sent before t0 (u = 0), u_a(t0) = 0; None when neither
    a delay nor a lag acts (nothing is carried)."""
    if not (plan.delay_slots or plan.lagged):
        return None
    zero = jnp.zeros((), dtype)
    return RigState(
        jnp.zeros((plan.delay_slots,), dtype) if plan.delay_slots else None,
        zero if plan.lagged else None,
    )


@jax.custom_jvp
def quantized(v, q):
    """q round(v / q) where q > 0, v where q = 0 (leafwise over the components).

    Double ``where``: v / q is only formed with q > 0. The derivative is the straight-through
    estimator (module docstring)."""
    on = q > 0
    step = jnp.where(on, q, 1.0)
    return jnp.where(on, step * jnp.round(v / step), v)


@quantized.defjvp
def _quantized_jvp(primals, tangents):
    v, q = primals
    dv, _ = tangents
    return quantized(v, q), dv


def measurement(plan, seen, world):
    """The sample the controller gets: ``seen`` (the state plus its noise draw) quantized by
    ``world.quantization`` where the plan quantizes."""
    if not plan.quantized:
        return seen
    return seen._replace(x=quantized(seen.x, world.quantization.astype(seen.x.dtype)))


def delayed(plan, rig: RigState | None, u_now, world):
    """(the commanded control acting in this period, the register for the next period):
    with delay d the one sent d periods ago (``u_now`` itself for d = 0), from the register
    ``rig.sent`` and ``u_now`` pushed in front of it; ``u_now`` and the register unchanged
    without a delay."""
    if not plan.delay_slots:
        return u_now, None
    full = jnp.concatenate([jnp.reshape(u_now, (1,)), rig.sent])
    d = plan.delay_slots if world.delay is None else world.delay
    return full[d], full[: plan.delay_slots]


def plant_input(plan, u_held, u_start, tau, since):
    """The control the plant sees ``since`` seconds into a period: ``u_held``, or through the
    lag the closed form u_h + (u_a(t_j) - u_h) exp(-since / tau) (module docstring); a World
    value tau = 0 is no lag (double ``where``: since / tau is only formed with tau > 0)."""
    if not plan.lagged:
        return u_held
    on = tau > 0
    decay = jnp.exp(-since / jnp.where(on, tau, 1.0))
    return jnp.where(on, u_held + (u_start - u_held) * decay, u_held)


def advanced(plan, rig: RigState | None, sent, u_held, tau, span) -> RigState | None:
    """The rig's state at the next period's start, ``span`` seconds on: the new register
    ``sent`` and u_a at the period's end."""
    if rig is None:
        return None
    u_lag = plant_input(plan, u_held, rig.u_lag, tau, span) if plan.lagged else None
    return RigState(sent, u_lag)
