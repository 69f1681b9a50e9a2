"""What a diverged trajectory is diagnosed by: magnitudes of the loop-state components.

``component_magnitudes`` is compared with its value at t0 to name the component that ran
away (``metrics.Summary.runaway``, an index into ``component_names``); ``runaway_magnitude``
feeds the tuner's soft "alive" surrogate. Each controller defines its components
(``fxt_jax.model.controller.Controller``); neither takes part in the closed loop itself.
"""

from __future__ import annotations

from fxt_jax.model.registry import get_controller


def component_names(n: int, controller: str = "fixed-time") -> tuple:
    """Names of the entries of :func:`component_magnitudes` for order ``n`` under
    ``controller`` (the paper's laws: x_i, chi_hat, theta_hat_i, psi_hat_i, phi_i)."""
    return get_controller(controller).component_names(n)


def component_magnitudes(y, p):
    """|x_i| and the magnitude of each controller state of ``p``'s controller."""
    return get_controller(p.controller).component_magnitudes(y)


def runaway_magnitude(y, p):
    """What grows without bound when the loop escapes (the paper's laws: max(|x_i|,
    |chi_hat|); chi_hat and the virtual control feed each other, docs/paper-notes.md)."""
    return get_controller(p.controller).runaway_magnitude(y)
