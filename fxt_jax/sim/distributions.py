"""The distributions a scenario knob may be drawn from (docs/scenarios.md, "Scenario files"):
their ranges checked, their values drawn on the host."""

from __future__ import annotations

import math

import numpy as np

from fxt_jax.errors import finite_number, require

DISTRIBUTIONS = ("uniform", "log_uniform", "scale")


def checked_range(field, spec, kind):
    """(lo, hi) of a ``kind`` range ``spec``: two finite numbers, lo <= hi, lo > 0 for
    log_uniform; InputError naming ``field`` otherwise."""
    require(
        isinstance(spec, (list, tuple)) and len(spec) == 2,
        field,
        spec,
        f"{kind}: expected [lo, hi]",
    )
    lo, hi = (finite_number(field, v) for v in spec)
    require(lo <= hi, field, spec, f"{kind} range needs lo <= hi")
    if kind == "log_uniform":
        require(lo > 0, field, spec, "log_uniform needs lo > 0")
    return lo, hi


def sample(rng, spec, nominal, count):
    """``count`` values of a knob: its fixed value, or draws of its distribution from the
    numpy generator ``rng`` (a scale range multiplies ``nominal``)."""
    if not isinstance(spec, dict):
        return np.full(count, float(spec))
    kind, (lo, hi) = next(iter(spec.items()))
    if kind == "uniform":
        return rng.uniform(lo, hi, count)
    if kind == "log_uniform":
        return np.exp(rng.uniform(math.log(lo), math.log(hi), count))
    return nominal * rng.uniform(lo, hi, count)
