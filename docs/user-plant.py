"""A plant of your own, for ``--plant-file docs/user-plant.py`` (or ``fxt_jax.load_plant_file``).

Every ``fxt_jax.Plant`` defined at module level is registered under its ``name``; then any
command can use it through ``--set plant=NAME``:

    fxt simulate   --plant-file docs/user-plant.py --preset paper-case1-damped \
                   --set plant=damped-pendulum
    fxt montecarlo --plant-file docs/user-plant.py --preset paper-case1-damped \
                   --set plant=damped-pendulum --box 2
    fxt tune       --plant-file docs/user-plant.py --preset paper-case1-damped \
                   --set plant=damped-pendulum --box 2

The plant must be in the strict-feedback form of eq. (1) of the paper:

    x_i' = f_i(x_1..x_i) + x_{i+1} + d_i(t, x),   i < n
    x_n' = f_n(x)        + g u     + d_n(t, x)

Write f, d and g with jax.numpy (they are traced, vmapped and differentiated), index the
state as x[0]..x[n-1] and read constants from the dict c. Parameter sets name the plant, so
pass the same --plant-file whenever you use a set tuned for it. A preset of another order
needs its per-state lists set as well (gamma, delta, observer_damping, kappa, x0, psi_hat0):
start from ``chain3`` or ``motor-arm`` for n = 3. If ``fxt tune`` refuses its result because
nothing settled, read ``fxt tune --help``: a persistent disturbance needs a faster observer
and a stronger gain near the origin (``--set psi=5 --set ell=0.05 --set delta=50,50
--set observer_damping=14.142,14.142`` settles the forced Duffing and van der Pol plants).

Keep disturbances on the unactuated channels (i < n) zero at the origin: otherwise x_{i+1}
must cancel them and max_i |x_i| cannot settle (registration warns).
"""

import jax.numpy as jnp

from fxt_jax import Plant


def drift(x, c):
    """m l^2 q'' + b q' + m g l sin q = u, x = (q, q'):
    f_1 = 0, f_2 = -(b x_2 + m g l sin x_1) / (m l^2)."""
    inertia = c["m"] * c["l"] ** 2
    return jnp.stack(
        [
            jnp.zeros_like(x[0]),
            -(c["b"] * x[1] + c["m"] * c["g"] * c["l"] * jnp.sin(x[0])) / inertia,
        ]
    )


def disturbance(t, x, c):
    """A gust torque gust sin(0.5 t) on the last (actuated) channel, so q'' gets it divided by
    m l^2 like u; none on the first."""
    return jnp.stack([jnp.zeros_like(x[0]), c["gust"] * jnp.sin(0.5 * t) / (c["m"] * c["l"] ** 2)])


DAMPED_PENDULUM = Plant(
    name="damped-pendulum",
    n=2,
    constants={"m": 0.5, "l": 0.8, "g": 9.81, "b": 0.1, "gust": 0.2},
    drift=drift,
    disturbance=disturbance,
    input_gain=lambda c: 1.0 / (c["m"] * c["l"] ** 2),  # u is a torque: q'' gets u / (m l^2)
    description="pendulum m l^2 q'' + b q' + m g l sin q = u + gust sin(0.5 t)",
    positive=("m", "l", "g"),
    nonnegative=("b", "gust"),
    disturbance_amplitudes=("gust",),
)
