"""Every control law by its ``controller`` key (``fxt_jax.model.controller`` is the interface)."""

from __future__ import annotations

from fxt_jax.model.baselines import ADRC, PID, STA
from fxt_jax.model.controller import Controller
from fxt_jax.model.paper_law import FINITE_TIME, FIXED_TIME

CONTROLLERS: dict = {c.name: c for c in (FIXED_TIME, FINITE_TIME, PID(), ADRC(), STA())}
PAPER_LAWS = tuple(name for name, c in CONTROLLERS.items() if c.paper)
BASELINES = tuple(name for name, c in CONTROLLERS.items() if not c.paper)


def get_controller(name: str) -> Controller:
    """The controller registered under ``name`` (``KeyError`` if none: the parameter set's
    schema checks the key first)."""
    return CONTROLLERS[name]
