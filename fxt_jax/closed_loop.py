"""The closed loop: one state pytree and the one vector field that wires plant (1), fuzzy
systems (11)-(13), controller (15)/(20)/(52), adaptive laws (21)/(54) and observers (22).

``vector_field(t, y, p)`` has diffrax's ``ODETerm`` signature, so the same function drops
into any ODE solver; ``dynamics`` also returns the controller's signals.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from fxt_jax import adaptive, fuzzy, observer
from fxt_jax.controller import ControlSignals, control, taus
from fxt_jax.plant import get_plant, plant_rhs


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


def dynamics(t, y: LoopState, p) -> tuple[LoopState, ControlSignals]:
    """The closed-loop time derivative of ``y`` and the controller's signals at ``(t, y)``."""
    plant = get_plant(p.plant)
    signals = control(y, p)
    tau = taus(p.b, p.n)
    dx = plant_rhs(plant, t, y.x, signals.u, p.plant_constants)
    dtheta = tuple(
        adaptive.theta_hat_rate(
            signals.vartheta[i], tau[i + 1], signals.basis[i], y.theta_hat[i], p.gamma[i]
        )
        for i in range(p.n)
    )
    dpsi_hat, dphi = observer.observer_rates(
        y.x, signals.u, signals.theta_phi, y.psi_hat, y.phi, p.delta, p.observer_damping
    )
    dchi = adaptive.chi_hat_rate(signals.vartheta, y.chi_hat, p.ell, p.mu, p.psi)
    return LoopState(dx, dtheta, dpsi_hat, dphi, dchi), signals


def vector_field(t, y: LoopState, p) -> LoopState:
    """y' = F(t, y; p), diffrax ``ODETerm`` signature ``f(t, y, args)``."""
    return dynamics(t, y, p)[0]
