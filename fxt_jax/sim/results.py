"""What a rollout returns: the result type and the stored trajectory (``fxt_jax.sim.engine``)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from fxt_jax.sim import metrics
from fxt_jax.sim.diagnostics import theta_norms
from fxt_jax.sim.loop import LoopState


class Trajectory(NamedTuple):
    """A stored closed-loop trajectory at t_k = t0 + k dt, k = 0..N (N + 1 samples).

    Arrays: t (N+1,), x (N+1, n), u (N+1,), chi_hat (N+1,), psi_hat (N+1, n),
    phi (N+1, n), vartheta (N+1, n), theta_norm (N+1, n) (||theta_hat_i||),
    effort (N+1,) (running integral of u^2), alive (N+1,) (False after divergence; the
    state is frozen at its last good value there); summary: :class:`metrics.Summary`.
    """

    t: jnp.ndarray
    x: jnp.ndarray
    u: jnp.ndarray
    chi_hat: jnp.ndarray
    psi_hat: jnp.ndarray
    phi: jnp.ndarray
    vartheta: jnp.ndarray
    theta_norm: jnp.ndarray
    effort: jnp.ndarray
    alive: jnp.ndarray
    summary: metrics.Summary


class Rollout(NamedTuple):
    """What one rollout returns.

    Attributes:
      summary: exact per-trajectory metrics (:class:`metrics.Summary`).
      soft: smooth surrogates (:class:`metrics.SoftAccumulator`) when a
        :class:`metrics.SoftSettings` was given, else None.
      trajectory: the stored :class:`Trajectory` when the plan saves, else None.
      steps: with error-controlled steps (``integrator="adaptive"``), the accepted and
        rejected step counts ``{"accepted": ..., "rejected": ...}``; else None.
    """

    summary: metrics.Summary
    soft: metrics.SoftAccumulator | None = None
    trajectory: Trajectory | None = None
    steps: dict | None = None


def record(y: LoopState, signals, effort, alive) -> dict:
    """One stored sample of a :class:`Trajectory` (every field but t and summary)."""
    return {
        "x": y.x,
        "u": signals.u,
        "chi_hat": y.chi_hat,
        "psi_hat": y.psi_hat,
        "phi": y.phi,
        "vartheta": signals.vartheta,
        "theta_norm": theta_norms(y),
        "effort": effort,
        "alive": alive,
    }
