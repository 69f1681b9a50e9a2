"""Adaptive laws: theta_hat_i (21)/(31)/(45)/(53) and the single chi_hat (54)."""

from __future__ import annotations

import jax.numpy as jnp

from fxt_jax.model.numerics import sig


def theta_hat_rate(vartheta_i, tau_next, basis_i, theta_hat_i, gamma_i, weight=None):
    """theta_hat_i' = w sig^(2 - tau_{i+1})(vartheta_i) varphi_i - gamma_i theta_hat_i, (21);
    w = None (1) is the paper, w < 1 the anti-windup weight while the actuator saturates."""
    drive = sig(vartheta_i, 2.0 - tau_next) * basis_i
    return (drive if weight is None else weight * drive) - gamma_i * theta_hat_i


def chi_hat_rate(vartheta, chi_hat, ell, mu, psi, weight=None):
    """chi_hat' = w ell sum_i vartheta_i^2 - mu psi chi_hat, eq. (54) (w as in theta_hat_rate)."""
    drive = ell * jnp.sum(jnp.square(vartheta))
    return (drive if weight is None else weight * drive) - mu * psi * chi_hat
