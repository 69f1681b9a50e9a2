"""The parameter set: one pytree of every gain of one closed loop.

Its JSON form, keys and allowed ranges are in :mod:`fxt_jax.params.schema`; reading and writing
files in :mod:`fxt_jax.params.files`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.errors import InputError


class ParamError(InputError):
    """A parameter set key is missing, of the wrong type, or out of its allowed range.

    The message names the key, the value and the allowed range.
    """

    def __init__(self, message: str):
        self.field, self.value, self.allowed = "", None, message
        ValueError.__init__(self, message)


@dataclasses.dataclass(frozen=True)
class ParamSet:
    """All parameters of one closed loop; a pytree whose float leaves are differentiable.

    ``plant``, ``controller`` and ``rules`` are static (they select code, not numbers);
    every other field is a float array leaf: scalars have shape (), per-state fields (n,),
    ``centers`` (m,), ``plant_constants`` a dict of scalars.

    The paper's laws (``fixed-time``, ``finite-time``) use the fields from ``psi`` to
    ``width``; a baseline controller (``pid``, ``adrc``, ``sta``) has them None and keeps its
    gains in ``gains``, a dict of scalars (empty for the paper's laws).
    """

    plant: str
    controller: str
    rules: str
    plant_constants: dict
    psi: Any
    ell: Any
    mu: Any
    b: Any
    beta: Any
    gamma: Any
    delta: Any
    observer_damping: Any
    kappa: Any
    chi_hat0: Any
    x0: Any
    psi_hat0: Any
    centers: Any
    width: Any
    gains: Any = dataclasses.field(default_factory=dict)

    @property
    def n(self) -> int:
        """System order (static: the length of x0)."""
        return int(np.shape(self.x0)[0])

    def replace(self, **changes) -> ParamSet:
        """A copy with ``changes`` applied (no validation; use ``from_dict`` for that)."""
        return dataclasses.replace(self, **changes)


jax.tree_util.register_dataclass(
    ParamSet,
    data_fields=[
        f.name
        for f in dataclasses.fields(ParamSet)
        if f.name not in ("plant", "controller", "rules")
    ],
    meta_fields=["plant", "controller", "rules"],
)


def for_sample(p: ParamSet, x0, constants: dict | None = None) -> ParamSet:
    """``p`` for one sample of a batch: its initial state ``x0`` and, where given, its own
    values of some plant constants (a scenario draw); every other constant is ``p``'s."""
    merged = dict(p.plant_constants) if not constants else {**p.plant_constants, **constants}
    return p.replace(x0=x0, plant_constants=merged)


def cast_params(p: ParamSet, dtype) -> ParamSet:
    """``p`` with every float leaf cast to ``dtype`` (static fields untouched)."""
    return jax.tree_util.tree_map(lambda leaf: jnp.asarray(leaf, dtype), p)


def with_damped_observer(p: ParamSet, factor: float = 2.0) -> ParamSet:
    """``p`` with observer_damping k_i = factor * sqrt(delta_i) (2: critically damped).

    With e = x_i - phi_i the printed observer gives e'' + delta_i e = Psi_i' (undamped);
    k_i adds k_i e' and factor 2 makes the error dynamics critically damped.
    """
    return p.replace(observer_damping=factor * np.sqrt(np.asarray(p.delta)))
