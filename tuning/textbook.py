"""The textbook family of each baseline: the grid of gains an engineer would try first.

A baseline tuned by ``fxt tune`` should end no worse than what a short table of textbook
rules gives (``fxt_jax.params.baseline_sets.textbook_gains``): PID by pole placement
(s + w)^n (s + r w) with clamping anti-windup, ADRC by its two bandwidths, super-twisting by
k_1 = 1.5 sqrt(L), k_2 = 1.1 L over a Lipschitz bound L. The grid of each (:data:`GRIDS`)
seeds the global phase (every point is scored beside the Latin hypercube) and the selection
phase (every point meets the validation batch), so the tuner's result ranks at least as high
as the grid's best on its own validation batch. The paper's laws have no such family.
"""

from __future__ import annotations

import itertools

import numpy as np

from fxt_jax.model.registry import BASELINES
from fxt_jax.params.baseline_sets import textbook_gains
from fxt_jax.plants.registry import get_plant
from tuning.space import assign, to_unconstrained

# the family's parameters of each baseline, every combination a grid point
GRIDS = {
    "pid": {"w": (3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0), "r": (0.5, 1.0, 2.0, 4.0)},
    "adrc": {"w_c": (4.0, 6.0, 8.0, 10.0, 13.0, 16.0), "w_o": (15.0, 25.0, 40.0, 60.0, 100.0)},
    "sta": {"w": (2.0, 3.0, 5.0, 8.0), "L": (10.0, 25.0, 50.0, 100.0, 200.0, 400.0)},
}


def grid(controller: str) -> list:
    """The family parameters of every grid point of ``controller`` ({} list for the paper's
    laws, which have no textbook family)."""
    if controller not in BASELINES:
        return []
    axes = GRIDS[controller]
    return [dict(zip(axes, values)) for values in itertools.product(*axes.values())]


def label(family: dict) -> str:
    """A grid point in words: ``textbook w=7, r=2``."""
    return "textbook " + ", ".join(f"{k}={v:g}" for k, v in family.items())


def gain_sets(base) -> list:
    """(family parameters, gains) of every grid point for ``base``'s controller and plant,
    at the input gain of its plant at its constants (what a baseline knows of the plant)."""
    plant = get_plant(base.plant)
    g = float(plant.input_gain({k: float(v) for k, v in base.plant_constants.items()}))
    return [(f, textbook_gains(base.controller, base.n, g, **f)) for f in grid(base.controller)]


def candidates(base, names) -> tuple:
    """(unconstrained parameters of the tuned keys ``names`` with a leading grid axis, the
    labels): every grid point of ``base``'s family; (None, ()) for the paper's laws. A key
    that is not tuned keeps ``base``'s value, so a grid point is projected onto the tuned
    keys."""
    points = gain_sets(base)
    if not points:
        return None, ()
    zs = [
        to_unconstrained(assign(base, {k: gains[k] for k in names}, False), names)
        for _, gains in points
    ]
    stacked = {k: np.stack([np.asarray(z[k], np.float64) for z in zs]) for k in names}
    return stacked, tuple(label(f) for f, _ in points)
