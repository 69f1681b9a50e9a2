"""The closed loop: one state pytree and the one vector field that wires plant (1), fuzzy
systems (11)-(13), controller (15)/(20)/(52), adaptive laws (21)/(54) and observers (22).

``vector_field(t, y, p)`` has diffrax's ``ODETerm`` signature, so the same function drops
into any ODE solver; ``dynamics`` also returns the controller's signals.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from fxt_jax.model import adaptive, fuzzy, observer
from fxt_jax.model.backstepping import ControlSignals, control, taus
from fxt_jax.plants.plant import plant_rhs
from fxt_jax.plants.registry import get_plant


class LoopState(NamedTuple):
    """State of the closed loop.

    Attributes:
      x: plant state, shape (n,).
      theta_hat: fuzzy weight estimates, tuple of n arrays of shapes (l_i,).
      psi_hat: compound-disturbance estimates Psi_hat_i, shape (n,).
      phi: observer auxiliary states phi_i, shape (n,).
      chi_hat: the adaptive parameter chi_hat, shape ().
    """

    x: jnp.ndarray
    theta_hat: tuple
    psi_hat: jnp.ndarray
    phi: jnp.ndarray
    chi_hat: jnp.ndarray


def initial_state(p, dtype=None) -> LoopState:
    """x(0) = x0, theta_hat(0) = 0, Psi_hat(0) = psi_hat0, phi(0) = x0, chi_hat(0) = chi_hat0."""
    dtype = dtype or jnp.result_type(p.x0)
    x0 = jnp.asarray(p.x0, dtype)
    m = int(jnp.shape(p.centers)[0])
    theta_hat = tuple(jnp.zeros((fuzzy.rule_count(i + 1, m, p.rules),), dtype) for i in range(p.n))
    return LoopState(
        x=x0,
        theta_hat=theta_hat,
        psi_hat=jnp.asarray(p.psi_hat0, dtype),
        phi=x0,
        chi_hat=jnp.asarray(p.chi_hat0, dtype),
    )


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


def controller_rates(y: LoopState, signals: ControlSignals, u_applied, weight, p):
    """(theta_hat', Psi_hat', phi', chi_hat') of (21)/(31)/(45)/(53), (22)/(32)/(43)/(51) and
    (54) at the controller's view ``y`` of the state, fed the applied control; ``weight``
    (the anti-windup w, None for the paper) scales the adaptive laws' driving terms."""
    tau = taus(p.b, p.n)
    dtheta = tuple(
        adaptive.theta_hat_rate(
            signals.vartheta[i], tau[i + 1], signals.basis[i], y.theta_hat[i], p.gamma[i], weight
        )
        for i in range(p.n)
    )
    dpsi_hat, dphi = observer.observer_rates(
        y.x, u_applied, signals.theta_phi, y.psi_hat, y.phi, p.delta, p.observer_damping
    )
    dchi = adaptive.chi_hat_rate(signals.vartheta, y.chi_hat, p.ell, p.mu, p.psi, weight)
    return dtheta, dpsi_hat, dphi, dchi


def dynamics(t, y: LoopState, p, u_max=None, anti_windup: bool = True):
    """The closed-loop time derivative of ``y`` and the controller's signals at ``(t, y)``.

    With ``u_max`` the actuator saturates (docs/scenarios.md): the plant and the last
    observer get the applied control, and ``signals.u`` is the applied control while
    ``signals.u_command`` is the commanded one. Without it this is the paper's loop.
    """
    plant = get_plant(p.plant)
    signals = control(y, p)
    if u_max is None:
        u_applied, weight = signals.u, None
    else:
        u_applied, weight = saturate(signals.u, u_max, anti_windup)
        signals = signals._replace(u=u_applied, u_command=signals.u)
    dx = plant_rhs(plant, t, y.x, u_applied, p.plant_constants)
    dtheta, dpsi_hat, dphi, dchi = controller_rates(y, signals, u_applied, weight, p)
    return LoopState(dx, dtheta, dpsi_hat, dphi, dchi), signals


def vector_field(t, y: LoopState, p) -> LoopState:
    """y' = F(t, y; p), diffrax ``ODETerm`` signature ``f(t, y, args)``."""
    return dynamics(t, y, p)[0]
