"""Strict-feedback plants of the form (1):

    x_i' = f_i(x_1..x_i) + x_{i+1} + d_i(t, x),   i < n
    x_n' = f_n(x_1..x_n) + g u + d_n(t, x)

A plant is a name, an order n, default physical constants, and three pure functions of
``(t, x, constants)``. The controller never sees f, d or g: they are what the fuzzy systems
and observers must absorb. Eq. (1) has unit input gain g = 1; the arm's g = 1/N is 1 at the
paper's N = 1 and a model mismatch otherwise.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp


class Plant(NamedTuple):
    """A strict-feedback plant (eq. 1).

    Attributes:
      name: registry key.
      n: order (number of states).
      constants: default physical constants, name -> float.
      drift: ``f(x, c) -> (n,)``, the unknown functions f_i(x_bar_i).
      disturbance: ``d(t, x, c) -> (n,)``, the mismatched disturbances d_i.
      input_gain: ``g(c) -> scalar``, the gain of u in the last equation.
      description: one line for ``--help`` and the README.
      positive: names of constants that must be > 0 (a mass, a length, gravity).
      nonnegative: names of constants that must be >= 0 (a friction coefficient).
      disturbance_amplitudes: constants that a scenario's ``disturbance_scale`` multiplies.
    """

    name: str
    n: int
    constants: dict
    drift: Callable
    disturbance: Callable
    input_gain: Callable
    description: str
    positive: tuple = ()
    nonnegative: tuple = ()
    disturbance_amplitudes: tuple = ()


def plant_rhs(plant: Plant, t, x, u, constants):
    """Right-hand side x' of eq. (1) for state ``x`` (n,) under input ``u`` (scalar)."""
    chain = jnp.concatenate([x[1:], jnp.reshape(plant.input_gain(constants) * u, (1,))])
    return plant.drift(x, constants) + chain + plant.disturbance(t, x, constants)


# --- the one-link arm of Section 4, eqs. (69)-(70) -------------------------------------------


def _arm_drift(x, c):
    """f_1 = 0, f_2 = -(M x_2 + m g L sin x_1) / N, from N q'' + M q' + R sin q = F (69)."""
    f2 = -(c["M"] * x[1] + c["m"] * c["g"] * c["L"] * jnp.sin(x[0])) / c["N"]
    return jnp.stack([jnp.zeros_like(x[0]), f2])


def _arm_disturbance(t, x, c):
    """d_1 = d1_amp cos(x_1) sin(x_2), d_2 = d2_amp sin(d2_omega t); the paper (Section 4,
    before eq. 70) has d1_amp = 0.1, d2_amp = 1, d2_omega = 0.01."""
    return jnp.stack(
        [c["d1_amp"] * jnp.cos(x[0]) * jnp.sin(x[1]), c["d2_amp"] * jnp.sin(c["d2_omega"] * t)]
    )


ONE_LINK_ARM = Plant(
    name="one-link-arm",
    n=2,
    constants={
        "N": 1.0,
        "M": 1.0,
        "m": 1.0,
        "g": 10.0,
        "L": 1.0,
        "d1_amp": 0.1,
        "d2_amp": 1.0,
        "d2_omega": 0.01,
    },
    drift=_arm_drift,
    disturbance=_arm_disturbance,
    input_gain=lambda c: 1.0 / c["N"],
    description="one-link robot arm N q'' + M q' + m g L sin q = F, eqs. (69)-(70)",
    positive=("N", "m", "g", "L"),
    nonnegative=("M", "d1_amp", "d2_amp", "d2_omega"),
    disturbance_amplitudes=("d1_amp", "d2_amp"),
)


# --- a third-order example, so that n > 2 is exercised ----------------------------------------


def _chain_drift(x, c):
    """f_1 = a sin x_1, f_2 = -a x_2 + a sin(x_1) cos(x_2), f_3 = -x_3 - k sin x_1."""
    a, k = c["a"], c["k"]
    return jnp.stack(
        [
            a * jnp.sin(x[0]),
            -a * x[1] + a * jnp.sin(x[0]) * jnp.cos(x[1]),
            -x[2] - k * jnp.sin(x[0]),
        ]
    )


def _chain_disturbance(t, x, c):
    """d_1 = e sin t, d_2 = e cos(x_1) sin(0.5 t), d_3 = sin(0.01 t), all mismatched but d_3."""
    e = c["e"]
    return jnp.stack([e * jnp.sin(t), e * jnp.cos(x[0]) * jnp.sin(0.5 * t), jnp.sin(0.01 * t)])


THIRD_ORDER_CHAIN = Plant(
    name="third-order-chain",
    n=3,
    constants={"a": 0.5, "k": 1.0, "e": 0.1},
    drift=_chain_drift,
    disturbance=_chain_disturbance,
    input_gain=lambda c: 1.0,
    description=(
        "third-order strict-feedback chain with bounded nonlinearities "
        "(a sin x1; -a x2 + a sin x1 cos x2; -x3 - k sin x1) and mismatched disturbances"
    ),
)

PLANTS = {p.name: p for p in (ONE_LINK_ARM, THIRD_ORDER_CHAIN)}


def get_plant(name: str) -> Plant:
    """The registered plant ``name``; ValueError naming the choices otherwise."""
    try:
        return PLANTS[name]
    except KeyError:
        raise ValueError(f"unknown plant {name!r}; choose one of {sorted(PLANTS)}") from None
