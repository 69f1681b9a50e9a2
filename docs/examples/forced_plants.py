"""Two plants of a user's own, for ``fxt tune --plant-file docs/examples/forced_plants.py``:
a hardening spring pushed periodically on its actuated state, and an inverted pendulum that
is unstable without control. Each has a small mismatched term on x_1 that vanishes at the
origin (the origin stays an equilibrium of the unactuated channel).

    fxt tune --plant-file docs/examples/forced_plants.py --set plant=hardening-spring --box 2
    fxt tune --plant-file docs/examples/forced_plants.py --set plant=inverted-pendulum --box 1
"""

import jax.numpy as jnp

from fxt_jax import Plant


def _spring_drift(x, c):
    """f_1 = 0, f_2 = -(k x_1 + k3 x_1^3 + c x_2) / m: a damped hardening spring."""
    return jnp.stack([0.0 * x[0], -(c["k"] * x[0] + c["k3"] * x[0] ** 3 + c["c"] * x[1]) / c["m"]])


def _spring_disturbance(t, x, c):
    """d_1 = e x_2 sin(x_1) (mismatched, 0 at the origin); d_2 = F sin(omega t) / m (matched)."""
    return jnp.stack([c["e"] * x[1] * jnp.sin(x[0]), c["F"] * jnp.sin(c["omega"] * t) / c["m"]])


HARDENING_SPRING = Plant(
    name="hardening-spring",
    n=2,
    constants={"m": 1.0, "k": 2.0, "k3": 0.5, "c": 0.2, "e": 0.05, "F": 1.0, "omega": 1.5},
    drift=_spring_drift,
    disturbance=_spring_disturbance,
    input_gain=lambda c: 1.0 / c["m"],
    description="hardening spring m x'' + c x' + k x + k3 x^3 = u + F sin(omega t)",
    positive=("m",),
    nonnegative=("k", "k3", "c", "e", "F", "omega"),
    disturbance_amplitudes=("e", "F"),
)


def _pendulum_drift(x, c):
    """f_1 = 0, f_2 = (g / l) sin(x_1) - b x_2: upright, so unstable without control."""
    return jnp.stack([0.0 * x[0], c["g"] / c["l"] * jnp.sin(x[0]) - c["b"] * x[1]])


def _pendulum_disturbance(t, x, c):
    """d_1 = e x_2 cos(t) (mismatched, 0 at rest); d_2 = F cos(omega t) (a periodic torque)."""
    return jnp.stack([c["e"] * x[1] * jnp.cos(t), c["F"] * jnp.cos(c["omega"] * t)])


INVERTED_PENDULUM = Plant(
    name="inverted-pendulum",
    n=2,
    constants={"g": 9.81, "l": 0.5, "b": 0.1, "e": 0.05, "F": 0.5, "omega": 2.0},
    drift=_pendulum_drift,
    disturbance=_pendulum_disturbance,
    description="inverted pendulum q'' = (g / l) sin q - b q' + u + F cos(omega t)",
    positive=("g", "l"),
    nonnegative=("b", "e", "F", "omega"),
    disturbance_amplitudes=("e", "F"),
)
