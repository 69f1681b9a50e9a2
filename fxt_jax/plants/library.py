"""The built-in plants: the paper's arm, a third-order chain, and three benchmarks from the
literature (a DC-motor-driven arm, Duffing's and van der Pol's oscillators).

Every disturbance acting on an unactuated channel (i < n) vanishes at the origin: otherwise
x_{i+1} would have to cancel it and max_i |x_i| could not settle into the band whatever
the controller does (:func:`fxt_jax.plants.plant.origin_offsets`). Disturbances on the actuated
channel n may persist (the paper's d_2 = sin(0.01 t)); u cancels them.
"""

from __future__ import annotations

import jax.numpy as jnp

from fxt_jax.plants.plant import Plant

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


# --- a third-order chain, so that n > 2 is exercised -------------------------------------------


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
    """d_1 = e sin(x_1) sin t, d_2 = e x_2 cos(x_1) sin(0.5 t), d_3 = sin(0.01 t).

    Before fxt-jax 0.2 d_1 = e sin t and d_2 = e cos(x_1) sin(0.5 t): they do not vanish at the
    origin, so x_2 had to carry -d_1 (amplitude e = 0.1 > eps = 0.02) and no controller could
    settle max_i |x_i| (docs/paper-notes.md, "Order three").
    """
    e = c["e"]
    return jnp.stack(
        [
            e * jnp.sin(x[0]) * jnp.sin(t),
            e * x[1] * jnp.cos(x[0]) * jnp.sin(0.5 * t),
            jnp.sin(0.01 * t),
        ]
    )


THIRD_ORDER_CHAIN = Plant(
    name="third-order-chain",
    n=3,
    constants={"a": 0.5, "k": 1.0, "e": 0.1},
    drift=_chain_drift,
    disturbance=_chain_disturbance,
    description=(
        "third-order strict-feedback chain (a sin x1; -a x2 + a sin x1 cos x2; -x3 - k sin x1) "
        "with mismatched disturbances"
    ),
    nonnegative=("e",),
    disturbance_amplitudes=("e",),
)


# --- a single-link manipulator driven by a DC motor (third order) ------------------------------


def _motor_arm_drift(x, c):
    """D q'' + B q' + N sin q = I, La I' + R I + Km q' = V (Dawson, Carroll & Schneider,
    IEEE TCST 2(3), 1994; the adaptive-backstepping benchmark of e.g. Kwan & Lewis 2000)
    with x_1 = q, x_2 = q', x_3 = I / D:

      f_1 = 0,  f_2 = -(B x_2 + N sin x_1) / D,  f_3 = -(Km / (La D)) x_2 - (R / La) x_3,
      g = 1 / (La D)  (u = V, the armature voltage).
    """
    D, B, N, La, R, Km = (c[k] for k in ("D", "B", "N", "La", "R", "Km"))
    return jnp.stack(
        [
            jnp.zeros_like(x[0]),
            -(B * x[1] + N * jnp.sin(x[0])) / D,
            -(Km / (La * D)) * x[1] - (R / La) * x[2],
        ]
    )


def _motor_arm_disturbance(t, x, c):
    """d_2 = tl_amp x_2 cos t (a fluctuating friction torque / D, zero at rest),
    d_3 = v_amp sin(v_omega t) / (La D) (a voltage disturbance, matched)."""
    return jnp.stack(
        [
            jnp.zeros_like(x[0]),
            c["tl_amp"] * x[1] * jnp.cos(t) / c["D"],
            c["v_amp"] * jnp.sin(c["v_omega"] * t) / (c["La"] * c["D"]),
        ]
    )


MOTOR_ARM = Plant(
    name="motor-arm",
    n=3,
    constants={
        "D": 1.0,
        "B": 1.0,
        "N": 10.0,
        "La": 0.05,
        "R": 0.5,
        "Km": 10.0,
        "tl_amp": 0.1,
        "v_amp": 0.05,
        "v_omega": 1.0,
    },
    drift=_motor_arm_drift,
    disturbance=_motor_arm_disturbance,
    input_gain=lambda c: 1.0 / (c["La"] * c["D"]),
    description=(
        "single-link arm driven by a DC motor: D q'' + B q' + N sin q = I, "
        "La I' + R I + Km q' = V (Dawson et al. 1994); x = (q, q', I/D), u = V"
    ),
    positive=("D", "La"),
    nonnegative=("B", "N", "R", "Km", "tl_amp", "v_amp", "v_omega"),
    disturbance_amplitudes=("tl_amp", "v_amp"),
)


# --- Duffing's and van der Pol's oscillators (second order) -----------------------------------


def _duffing_drift(x, c):
    """x'' + c x' + a x + b x^3 = u + F cos(omega t): f_1 = 0, f_2 = -c x_2 - a x_1 - b x_1^3
    (the double-well a = -1, b = 1, c = 0.3, F = 0.5, omega = 1.2 is chaotic unforced by u:
    Guckenheimer & Holmes 1983, section 2.2)."""
    return jnp.stack([jnp.zeros_like(x[0]), -c["c"] * x[1] - c["a"] * x[0] - c["b"] * x[0] ** 3])


def _duffing_forcing(t, x, c):
    """d_2 = F cos(omega t), matched."""
    return jnp.stack([jnp.zeros_like(x[0]), c["F"] * jnp.cos(c["omega"] * t)])


DUFFING = Plant(
    name="duffing",
    n=2,
    constants={"c": 0.3, "a": -1.0, "b": 1.0, "F": 0.5, "omega": 1.2},
    drift=_duffing_drift,
    disturbance=_duffing_forcing,
    description="Duffing oscillator x'' + c x' + a x + b x^3 = u + F cos(omega t), double well",
    nonnegative=("c", "b", "F", "omega"),
    disturbance_amplitudes=("F",),
)


def _van_der_pol_drift(x, c):
    """x'' - mu (1 - x^2) x' + x = u + F sin(omega t): f_1 = 0,
    f_2 = mu (1 - x_1^2) x_2 - x_1 (van der Pol 1926; mu = 1, a stable limit cycle)."""
    return jnp.stack([jnp.zeros_like(x[0]), c["mu"] * (1.0 - x[0] ** 2) * x[1] - x[0]])


def _van_der_pol_forcing(t, x, c):
    """d_2 = F sin(omega t), matched."""
    return jnp.stack([jnp.zeros_like(x[0]), c["F"] * jnp.sin(c["omega"] * t)])


VAN_DER_POL = Plant(
    name="van-der-pol",
    n=2,
    constants={"mu": 1.0, "F": 0.5, "omega": 1.0},
    drift=_van_der_pol_drift,
    disturbance=_van_der_pol_forcing,
    description="van der Pol oscillator x'' - mu (1 - x^2) x' + x = u + F sin(omega t)",
    nonnegative=("mu", "F", "omega"),
    disturbance_amplitudes=("F",),
)

BUILT_IN = (ONE_LINK_ARM, THIRD_ORDER_CHAIN, MOTOR_ARM, DUFFING, VAN_DER_POL)
