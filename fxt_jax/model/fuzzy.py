"""Fuzzy logic systems (paper eqs. 11-13): Gaussian memberships and the normalised basis.

The paper leaves the membership functions and the rule base open. Defaults (docs/paper-notes.md):
five Gaussian memberships per input, ``exp(-(x - c)^2 / (2 w^2))`` with centres
c in {-2, -1, 0, 1, 2} and width w = 1; rule j takes the j-th membership of every input
(``rules="shared"``, l = number of centres). ``rules="grid"`` takes every combination of
memberships (l = m^i rules for i inputs).

The basis (12) is computed in log space (a softmax of summed log-memberships), which is the
same number as the printed ratio of products but never 0/0 when every membership underflows
far from the centres.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

RULE_LAYOUTS = ("shared", "grid")


def log_memberships(x, centers, width):
    """Log of the Gaussian memberships phi_{F}(x_j) of each input against each centre.

    Args:
      x: inputs, shape (i,).
      centers: membership centres, shape (m,).
      width: Gaussian width w > 0 (scalar).

    Returns:
      Array of shape (i, m): ``-(x_j - c_k)^2 / (2 w^2)``.
    """
    return -jnp.square(x[:, None] - centers[None, :]) / (2.0 * jnp.square(width))


def rule_count(n_inputs: int, n_centers: int, rules: str) -> int:
    """Number l of fuzzy rules for ``n_inputs`` inputs (static)."""
    if rules == "shared":
        return n_centers
    if rules == "grid":
        return n_centers**n_inputs
    raise ValueError(f"rules must be one of {RULE_LAYOUTS}, got {rules!r}")


def log_firing_strengths(x, centers, width, rules: str):
    """Log of each rule's product of memberships, the numerator terms of (11)-(12).

    Returns:
      Array of shape (l,), l = ``rule_count(len(x), len(centers), rules)``.
    """
    log_mu = log_memberships(x, centers, width)
    if rules == "shared":
        return jnp.sum(log_mu, axis=0)
    if rules == "grid":
        total = log_mu[0]
        for row in log_mu[1:]:
            total = (total[:, None] + row[None, :]).reshape(-1)
        return total
    raise ValueError(f"rules must be one of {RULE_LAYOUTS}, got {rules!r}")


def basis(x, centers, width, rules: str):
    """Normalised fuzzy basis varphi(x) of eq. (12); entries in (0, 1) summing to 1.

    Args:
      x: inputs x_bar_i = (x_1, ..., x_i), shape (i,).
      centers: membership centres, shape (m,).
      width: Gaussian width (scalar).
      rules: ``"shared"`` or ``"grid"``.

    Returns:
      Array of shape (l,).
    """
    return jax.nn.softmax(log_firing_strengths(x, centers, width, rules))


def output(theta, x, centers, width, rules: str):
    """Fuzzy system output y(x) = theta^T varphi(x), eq. (13)."""
    return jnp.dot(theta, basis(x, centers, width, rules))
