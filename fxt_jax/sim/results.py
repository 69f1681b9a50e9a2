"""What a rollout returns: the result type and the stored trajectory (``fxt_jax.sim.engine``)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from fxt_jax.model.registry import get_controller
from fxt_jax.sim import metrics


class Trajectory(NamedTuple):
    """A stored closed-loop trajectory at t_k = t0 + k dt, k = 0..N (N + 1 samples).

    Arrays: t (N+1,), x (N+1, n), u (N+1,), effort (N+1,) (running integral of u^2), alive
    (N+1,) (False after divergence; the state is frozen at its last good value there);
    summary: :class:`metrics.Summary`; signals: the controller's own stored signals by name
    (``Controller.record``), also readable as attributes. The paper's laws store chi_hat
    (N+1,), psi_hat, phi, vartheta and theta_norm (||theta_hat_i||), each (N+1, n); PID its
    integral ``z``, ADRC its observer ``zhat`` (N+1, n+1), super-twisting ``v`` and ``s``.
    u_sent (N+1,): with a rig's delay (docs/rig.md), the command sent at each step's period
    start (limited), which acts d periods later; ``u`` is the one acting. None without a delay.
    """

    t: jnp.ndarray
    x: jnp.ndarray
    u: jnp.ndarray
    effort: jnp.ndarray
    alive: jnp.ndarray
    summary: metrics.Summary
    signals: dict
    u_sent: jnp.ndarray | None = None

    def __getattr__(self, name):
        signals = tuple.__getitem__(self, 6)
        if name in signals:
            return signals[name]
        raise AttributeError(f"Trajectory has no field or stored signal {name!r}")

    def arrays(self) -> dict:
        """Every stored array by name (t, x, u, effort, alive and the controller's signals)."""
        fixed = {k: getattr(self, k) for k in ("t", "x", "u", "effort", "alive")}
        sent = {} if self.u_sent is None else {"u_sent": self.u_sent}
        return {**fixed, **sent, **self.signals}


class Rollout(NamedTuple):
    """What one rollout returns.

    Attributes:
      summary: exact per-trajectory metrics (:class:`metrics.Summary`).
      soft: smooth surrogates (:class:`metrics.SoftAccumulator`) when a
        :class:`metrics.SoftSettings` was given, else None.
      trajectory: the stored :class:`Trajectory` when the plan saves, else None.
      steps: with error-controlled steps (``integrator="adaptive"``), the accepted and
        rejected step counts ``{"accepted": ..., "rejected": ...}``; else None.
      integrator: what ran (``fxt_jax.sim.choice.Choice.record``); None inside a JAX
        transformation (a traced result holds arrays only).
    """

    summary: metrics.Summary
    soft: metrics.SoftAccumulator | None = None
    trajectory: Trajectory | None = None
    steps: dict | None = None
    integrator: dict | None = None


def record(p, y, signals, effort, alive, sent=None) -> dict:
    """One stored sample of a :class:`Trajectory` (every field but t and summary; ``u_sent``
    only where ``sent``, the command sent at the period's sample under a delay, is given)."""
    out = {
        "x": y.x,
        "u": signals.u,
        "effort": effort,
        "alive": alive,
        "signals": get_controller(p.controller).record(y, signals),
    }
    return out if sent is None else {**out, "u_sent": sent}
