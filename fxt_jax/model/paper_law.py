"""The paper's two control laws behind the controller interface (``fxt_jax.model.controller``):
the fixed-time law of Section 3 and the finite-time comparison law of Section 4.

Their state is :class:`LoopState` (fuzzy weights (21), observers (22), chi_hat (54)); the
control is the backstepping recursion of :mod:`fxt_jax.model.backstepping`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from fxt_jax.model import adaptive, fuzzy, observer
from fxt_jax.model.backstepping import control, taus
from fxt_jax.model.controller import Actuation, Controller


class LoopState(NamedTuple):
    """State of the closed loop under the paper's laws.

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


def theta_norms(y: LoopState):
    """||theta_hat_i|| for i = 1..n, shape (n,)."""
    return jnp.stack([jnp.linalg.norm(th) for th in y.theta_hat])


class PaperLaw(Controller):
    """``fixed-time`` (Section 3) or ``finite-time`` (Section 4); ``ParamSet.controller``
    selects the law inside :func:`fxt_jax.model.backstepping.stabilising_law`."""

    paper = True

    def __init__(self, name: str):
        self.name = name

    def initial_state(self, p, dtype) -> LoopState:
        """x(0) = x0, theta_hat(0) = 0, Psi_hat(0) = psi_hat0, phi(0) = x0, chi_hat(0) =
        chi_hat0."""
        x0 = jnp.asarray(p.x0, dtype)
        m = int(jnp.shape(p.centers)[0])
        theta_hat = tuple(
            jnp.zeros((fuzzy.rule_count(i + 1, m, p.rules),), dtype) for i in range(p.n)
        )
        return LoopState(
            x=x0,
            theta_hat=theta_hat,
            psi_hat=jnp.asarray(p.psi_hat0, dtype),
            phi=x0,
            chi_hat=jnp.asarray(p.chi_hat0, dtype),
        )

    def command(self, t, y, p):
        """The signals of the recursion (15)/(20)/(30)/(44)/(52)."""
        return control(y, p)

    def rates(self, t, y: LoopState, signals, act: Actuation, p) -> LoopState:
        """(theta_hat', Psi_hat', phi', chi_hat') of (21)/(31)/(45)/(53), (22)/(32)/(43)/(51)
        and (54) at the controller's view ``y``, fed the applied control; the anti-windup
        weight scales the adaptive laws' driving terms (docs/scenarios.md)."""
        tau = taus(p.b, p.n)
        weight = act.weight
        dtheta = tuple(
            adaptive.theta_hat_rate(
                signals.vartheta[i],
                tau[i + 1],
                signals.basis[i],
                y.theta_hat[i],
                p.gamma[i],
                weight,
            )
            for i in range(p.n)
        )
        dpsi_hat, dphi = observer.observer_rates(
            y.x, act.applied, signals.theta_phi, y.psi_hat, y.phi, p.delta, p.observer_damping
        )
        dchi = adaptive.chi_hat_rate(signals.vartheta, y.chi_hat, p.ell, p.mu, p.psi, weight)
        return LoopState(None, dtheta, dpsi_hat, dphi, dchi)

    def runaway_magnitude(self, y: LoopState):
        """max(|x_i|, |chi_hat|): chi_hat and the virtual control feed each other when the
        loop escapes (docs/paper-notes.md)."""
        return jnp.maximum(jnp.max(jnp.abs(y.x)), jnp.abs(y.chi_hat))

    def component_magnitudes(self, y: LoopState):
        """|x_i| (n), |chi_hat| (1), ||theta_hat_i|| (n), |Psi_hat_i| (n), |phi_i| (n)."""
        return jnp.concatenate(
            [
                jnp.abs(y.x),
                jnp.abs(y.chi_hat)[None],
                theta_norms(y),
                jnp.abs(y.psi_hat),
                jnp.abs(y.phi),
            ]
        )

    def component_names(self, n: int) -> tuple:
        return (
            tuple(f"x_{i + 1}" for i in range(n))
            + ("chi_hat",)
            + tuple(f"theta_hat_{i + 1}" for i in range(n))
            + tuple(f"psi_hat_{i + 1}" for i in range(n))
            + tuple(f"phi_{i + 1}" for i in range(n))
        )

    def record(self, y: LoopState, signals) -> dict:
        return {
            "chi_hat": y.chi_hat,
            "psi_hat": y.psi_hat,
            "phi": y.phi,
            "vartheta": signals.vartheta,
            "theta_norm": theta_norms(y),
        }

    def switching(self, y: LoopState, signals):
        """vartheta_i: the argument of sig^tau_(i+1) (tau < 1), whose derivative is infinite
        at 0. (The powers sig^(1/tau_i) of x_i and sigma_i in (15) have a continuous
        derivative; measured, bracketing their zeros too halves the error of a stored
        trajectory again but doubles the steps of a Monte-Carlo run: docs/numerics.md.)"""
        return signals.vartheta


FIXED_TIME = PaperLaw("fixed-time")
FINITE_TIME = PaperLaw("finite-time")
