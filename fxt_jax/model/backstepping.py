"""The backstepping controllers: transform (15), virtual controls (20)/(30)/(44), control (52),
and the finite-time comparison law of Section 4.

Printed ``|v|^eta * sig^(tau-2)(v)`` is computed as the single power ``sig^(eta+tau-2)(v)``
(eta + tau_{i+1} - 2 > 1 + (i-1) b > 0 for b in (-1/n, 0)), never as 0 * inf at v = 0.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from fxt_jax.model import fuzzy
from fxt_jax.model.numerics import sig


class ControlSignals(NamedTuple):
    """What the controller computes at one instant.

    Attributes:
      u: the control input (52), scalar.
      vartheta: error variables vartheta_1..vartheta_n of (15), shape (n,).
      sigma: virtual controls sigma_1 = 0, sigma_2..sigma_n, shape (n,).
      basis: fuzzy bases varphi_i(x_bar_i), a tuple of n arrays of shapes (l_i,).
      theta_phi: theta_hat_i^T varphi_i, shape (n,).
      u_command: the commanded control when an actuator limit applies (then ``u`` is the
        applied one, ``fxt_jax.sim.loop.dynamics``); None otherwise.
    """

    u: jnp.ndarray
    vartheta: jnp.ndarray
    sigma: jnp.ndarray
    basis: tuple
    theta_phi: jnp.ndarray
    u_command: jnp.ndarray | None = None


def taus(b, n: int):
    """tau_1 = 1, tau_{i+1} = tau_i + b (eq. 15): array of tau_1..tau_{n+1}, shape (n+1,)."""
    return 1.0 + b * jnp.arange(n + 1, dtype=jnp.result_type(b))


def eta(beta, b):
    """eta = beta (2 - b), from beta = eta / (2 - b) below (21)."""
    return beta * (2.0 - b)


def error_variable(x_i, sigma_i, tau_i):
    """vartheta_i = sig^(1/tau_i)(x_i) - sig^(1/tau_i)(sigma_i), eq. (15)."""
    return sig(x_i, 1.0 / tau_i) - sig(sigma_i, 1.0 / tau_i)


def stabilising_law(
    vartheta_i, tau_next, chi_hat, theta_phi_i, psi_hat_i, kappa_i, p, *, last: bool
):
    """sigma_{i+1} of (20)/(30)/(44), or u of (52) when ``last``.

    fixed-time:
      -kappa_i [sig^tau(v)(ell chi_hat + 1 + psi) + sig^(2-tau)(v)/4
                + 2^(3 beta - 2) sig^(eta + tau - 2)(v)] - theta_hat^T varphi - Psi_hat,
      with tau = tau_{i+1}; (52) has no "+ 1".
    kappa_i, the step gain, multiplies the feedback but not the compensation terms; it is a
      deviation (docs/paper-notes.md, "Step gains"); kappa_i = 1 is the paper. For n = 3 the
      paper's u has a smaller gain k' than the first virtual control's k, which leaves the
      linearised chain unstable (Routh: it needs kappa_3 k' > kappa_1 k); kappa fixes it.
    finite-time (Section 4): the Psi_hat and 2^(3 beta - 2) terms dropped (the paper prints
      only u; the virtual controls follow the same pattern, see docs/paper-notes.md).
    """
    gain = p.ell * chi_hat + p.psi + (0.0 if last else 1.0)
    feedback = sig(vartheta_i, tau_next) * gain + 0.25 * sig(vartheta_i, 2.0 - tau_next)
    compensation = theta_phi_i
    if p.controller == "fixed-time":
        power = eta(p.beta, p.b) + tau_next - 2.0
        feedback = feedback + jnp.exp2(3.0 * p.beta - 2.0) * sig(vartheta_i, power)
        compensation = compensation + psi_hat_i
    return -kappa_i * feedback - compensation


def control(y, p) -> ControlSignals:
    """Run the backstepping recursion of Section 3.1 on loop state ``y`` with parameters ``p``.

    Steps 1..n: vartheta_i from (15) with sigma_1 = 0; sigma_{i+1} from (20)/(30)/(44);
    u = sigma_{n+1} from (52).
    """
    n = p.n
    tau = taus(p.b, n)
    sigma_i = jnp.zeros_like(y.chi_hat)
    varthetas, sigmas, bases, theta_phis = [], [], [], []
    for i in range(n):
        # tau_1 = 1 and sigma_1 = 0, so vartheta_1 = x_1 exactly: no power needed
        vartheta_i = y.x[0] if i == 0 else error_variable(y.x[i], sigma_i, tau[i])
        basis_i = fuzzy.basis(y.x[: i + 1], p.centers, p.width, p.rules)
        theta_phi_i = jnp.dot(y.theta_hat[i], basis_i)
        varthetas.append(vartheta_i)
        sigmas.append(sigma_i)
        bases.append(basis_i)
        theta_phis.append(theta_phi_i)
        sigma_i = stabilising_law(
            vartheta_i,
            tau[i + 1],
            y.chi_hat,
            theta_phi_i,
            y.psi_hat[i],
            p.kappa[i],
            p,
            last=(i == n - 1),
        )
    return ControlSignals(
        u=sigma_i,
        vartheta=jnp.stack(varthetas),
        sigma=jnp.stack(sigmas),
        basis=tuple(bases),
        theta_phi=jnp.stack(theta_phis),
    )
