"""What a diverged trajectory is diagnosed by: magnitudes of the loop-state components.

``component_magnitudes`` is compared with its value at t0 to name the component that ran
away (``metrics.Summary.runaway``); ``runaway_magnitude`` feeds the tuner's soft "alive"
surrogate. Neither takes part in the closed loop itself (``closed_loop``).
"""

from __future__ import annotations

import jax.numpy as jnp

from fxt_jax.sim.loop import LoopState


def component_names(n: int) -> tuple:
    """Names of the entries of :func:`component_magnitudes` for order ``n`` (4n + 1 names)."""
    return (
        tuple(f"x_{i + 1}" for i in range(n))
        + ("chi_hat",)
        + tuple(f"theta_hat_{i + 1}" for i in range(n))
        + tuple(f"psi_hat_{i + 1}" for i in range(n))
        + tuple(f"phi_{i + 1}" for i in range(n))
    )


def theta_norms(y: LoopState):
    """||theta_hat_i|| for i = 1..n, shape (n,)."""
    return jnp.stack([jnp.linalg.norm(th) for th in y.theta_hat])


def component_magnitudes(y: LoopState):
    """|x_i| (n), |chi_hat| (1), ||theta_hat_i|| (n), |Psi_hat_i| (n), |phi_i| (n): shape
    (4n + 1,)."""
    return jnp.concatenate(
        [jnp.abs(y.x), jnp.abs(y.chi_hat)[None], theta_norms(y), jnp.abs(y.psi_hat), jnp.abs(y.phi)]
    )


def runaway_magnitude(y: LoopState):
    """max(|x_i|, |chi_hat|): what grows without bound when the loop escapes
    (chi_hat and the virtual control feed each other; docs/paper-notes.md)."""
    return jnp.maximum(jnp.max(jnp.abs(y.x)), jnp.abs(y.chi_hat))
