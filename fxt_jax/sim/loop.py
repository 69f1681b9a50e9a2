"""The closed loop: plant (1) and any controller of ``fxt_jax.model.registry`` wired into one
state pytree and one vector field (for the paper's laws: fuzzy systems (11)-(13), controller
(15)/(20)/(52), adaptive laws (21)/(54) and observers (22)).

``vector_field(t, y, p)`` has diffrax's ``ODETerm`` signature, so the same function drops
into any ODE solver; ``dynamics`` also returns the controller's signals.
"""

from __future__ import annotations

import jax.numpy as jnp

from fxt_jax.model.controller import Actuation
from fxt_jax.model.paper_law import LoopState
from fxt_jax.model.registry import get_controller
from fxt_jax.plants.plant import plant_rhs
from fxt_jax.plants.registry import get_plant

__all__ = ["LoopState", "actuate", "dynamics", "initial_state", "saturate", "vector_field"]


def initial_state(p, dtype=None):
    """The loop state at t0 of ``p``'s controller (x(0) = x0; for the paper's laws
    theta_hat(0) = 0, Psi_hat(0) = psi_hat0, phi(0) = x0, chi_hat(0) = chi_hat0)."""
    dtype = dtype or jnp.result_type(p.x0)
    return get_controller(p.controller).initial_state(p, dtype)


def saturate(u_command, u_max, anti_windup: bool):
    """(u_a, w): the applied control clip(u, -U, U) and the anti-windup weight
    w = min(1, U / |u|) (1 without anti-windup), docs/scenarios.md.

    Double ``where``: U / |u| is only evaluated where the actuator saturates, so its
    derivative never meets an infinite U or a zero u.
    """
    u_applied = jnp.clip(u_command, -u_max, u_max)
    if not anti_windup:
        return u_applied, jnp.ones_like(u_command)
    over = jnp.abs(u_command) > u_max
    return u_applied, jnp.where(over, u_max / jnp.where(over, jnp.abs(u_command), 1.0), 1.0)


def actuate(signals, u_max, anti_windup: bool):
    """(signals with ``u`` applied and ``u_command`` commanded, :class:`Actuation`) for the
    limit ``u_max`` (None: no limit, the paper's loop)."""
    if u_max is None:
        return signals, Actuation(signals.u, signals.u)
    u_applied, weight = saturate(signals.u, u_max, anti_windup)
    act = Actuation(u_applied, signals.u, weight if anti_windup else None)
    return signals._replace(u=u_applied, u_command=signals.u), act


def dynamics(t, y, p, u_max=None, anti_windup: bool = True):
    """The closed-loop time derivative of ``y`` and the controller's signals at ``(t, y)``.

    With ``u_max`` the actuator saturates (docs/scenarios.md): the plant and the controller
    get the applied control, and ``signals.u`` is the applied control while
    ``signals.u_command`` is the commanded one. Without it this is the paper's loop.
    """
    controller = get_controller(p.controller)
    signals, act = actuate(controller.command(t, y, p), u_max, anti_windup)
    dx = plant_rhs(get_plant(p.plant), t, y.x, act.applied, p.plant_constants)
    return controller.rates(t, y, signals, act, p)._replace(x=dx), signals


def vector_field(t, y, p):
    """y' = F(t, y; p), diffrax ``ODETerm`` signature ``f(t, y, args)``."""
    return dynamics(t, y, p)[0]
