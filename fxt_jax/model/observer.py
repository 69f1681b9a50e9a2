"""Disturbance observers (22)/(32)/(43)/(51), with an optional damping k_i.

    Psi_hat_i' = delta_i (x_i - phi_i)
    phi_i'     = x_{i+1} + theta_hat_i^T varphi_i + Psi_hat_i + k_i (x_i - phi_i)

with x_{n+1} := u (the plant equation; (51) prints no x_{n+1} term). With e = x_i - phi_i,
k_i = 0 (the paper as printed) gives e'' + delta_i e = Psi_i', an undamped oscillator whose
estimate never settles; k_i > 0 gives e'' + k_i e' + delta_i e = Psi_i'.
"""

from __future__ import annotations

import jax.numpy as jnp


def observer_rates(x, u, theta_phi, psi_hat, phi, delta, damping):
    """(Psi_hat', phi') for all n observers at once; every argument but ``u`` has shape (n,)."""
    x_next = jnp.concatenate([x[1:], jnp.reshape(u, (1,))])
    innovation = x - phi
    return delta * innovation, x_next + theta_phi + psi_hat + damping * innovation
