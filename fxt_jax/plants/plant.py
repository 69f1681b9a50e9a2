"""Strict-feedback plants of the form (1), and the registry every command reads:

    x_i' = f_i(x_1..x_i) + x_{i+1} + d_i(t, x),   i < n
    x_n' = f_n(x_1..x_n) + g u + d_n(t, x)

A plant is a name, an order n, default physical constants, and pure JAX functions of
``(t, x, constants)``. The controller never sees f, d or g: they are what the fuzzy systems
and observers must absorb. Eq. (1) has unit input gain g = 1; any other g is a model
mismatch the last observer absorbs.

A user's plant::

    import jax.numpy as jnp
    from fxt_jax import Plant

    PENDULUM = Plant(
        name="my-pendulum", n=2, constants={"k": 2.0},
        drift=lambda x, c: jnp.stack([0.0 * x[0], -c["k"] * jnp.sin(x[0])]),
    )

``fxt_jax.register_plant(PENDULUM)`` (or ``--plant-file FILE.py`` on any command, which
registers every Plant the file defines) makes it usable by name in a parameter set.
The built-in plants are in :mod:`fxt_jax.plants.library`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# the knobs a scenario sets beside the plant constants (fxt_jax.sim.scenario), so a plant's
# constant may not take their names
SCENARIO_STRUCTURAL = ("control_period", "anti_windup", "noise")  # fixed values only
SCENARIO_WORLD_KNOBS = ("u_max", "disturbance_scale")
SCENARIO_RIG_KNOBS = ("delay", "quantization", "actuator_lag")  # need a control period


def no_disturbance(t, x, c):
    """d = 0: the default disturbance."""
    return jnp.zeros_like(x)


def unit_gain(c):
    """g = 1: the default input gain, eq. (1)."""
    return 1.0


class Plant(NamedTuple):
    """A strict-feedback plant (eq. 1).

    Attributes:
      name: registry key (the ``plant`` of a parameter set).
      n: order (number of states), >= 1.
      constants: default physical constants, name -> float (``plant_constants`` overrides).
      drift: ``f(x, c) -> (n,)``, the unknown functions f_i(x_bar_i), in jax.numpy.
      disturbance: ``d(t, x, c) -> (n,)``, the mismatched disturbances d_i (default 0).
      input_gain: ``g(c) -> scalar``, the gain of u in the last equation (default 1).
      description: one line for ``--help`` and the README.
      positive: names of constants that must be > 0 (a mass, a length, gravity).
      nonnegative: names of constants that must be >= 0 (a friction coefficient).
      disturbance_amplitudes: constants that a scenario's ``disturbance_scale`` multiplies.
    """

    name: str
    n: int
    constants: dict
    drift: Callable
    disturbance: Callable = no_disturbance
    input_gain: Callable = unit_gain
    description: str = ""
    positive: tuple = ()
    nonnegative: tuple = ()
    disturbance_amplitudes: tuple = ()


def plant_rhs(plant: Plant, t, x, u, constants):
    """Right-hand side x' of eq. (1) for state ``x`` (n,) under input ``u`` (scalar)."""
    chain = jnp.concatenate([x[1:], jnp.reshape(plant.input_gain(constants) * u, (1,))])
    return plant.drift(x, constants) + chain + plant.disturbance(t, x, constants)


# --- checks ---------------------------------------------------------------------------------


class PlantError(ValueError):
    """A plant definition, or a plant evaluated at a parameter set's x0, is unusable."""


_JITTED: dict[str, tuple] = {}


def _terms_function(plant: Plant):
    """``(t, x, c) -> (f, d, g)`` under ``jax.jit``, one per registered plant object."""
    cached = _JITTED.get(plant.name)
    if cached is None or cached[0] is not plant:
        fn = jax.jit(
            lambda t, x, c: (plant.drift(x, c), plant.disturbance(t, x, c), plant.input_gain(c))
        )
        cached = _JITTED[plant.name] = (plant, fn)
    return cached[1]


def _terms(plant: Plant, t, x, constants):
    """(f(x), d(t, x), g) evaluated through ``jax.jit``, so non-JAX code fails here."""
    fn = _terms_function(plant)
    cst = {k: np.asarray(v, np.float64) for k, v in constants.items()}
    try:
        return fn(np.asarray(t, np.float64), np.asarray(x, np.float64), cst)
    except SystemExit as exc:  # a user's function must not end the command (exit 0, no output)
        raise PlantError(
            f"plant {plant.name!r}: drift/disturbance/input_gain called sys.exit({exc.code!r}) "
            "under jax.jit (a plant's functions return values)"
        ) from None
    except Exception as exc:  # a user's code can raise anything; say whose code it was
        raise PlantError(
            f"plant {plant.name!r}: drift/disturbance/input_gain failed under jax.jit "
            f"(write them with jax.numpy, indexing x[0]..x[{plant.n - 1}] and constants "
            f"c['name']): {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        ) from None


def check_terms(plant: Plant, x, constants, where: str) -> None:
    """f and d return finite real arrays of shape (n,) at ``x``, and g is a finite real
    scalar > 0; PlantError naming the plant, the function and ``where`` otherwise (a complex
    result would fail later, deep in JAX, with JAX's own error)."""
    f, d, g = _terms(plant, 0.0, x, constants)
    for label, value in (("drift", f), ("disturbance", d), ("input_gain", g)):
        if np.iscomplexobj(value):
            raise PlantError(
                f"plant {plant.name!r}: {label} returned complex values at {where}; the "
                "state and the input are real (take jnp.real, jnp.abs or write it in reals)"
            )
    for label, value in (("drift", f), ("disturbance", d)):
        if np.shape(value) != (plant.n,):
            raise PlantError(
                f"plant {plant.name!r}: {label} returned shape {np.shape(value)} at {where}; "
                f"expected ({plant.n},), one value per state"
            )
        if not np.all(np.isfinite(np.asarray(value))):
            raise PlantError(f"plant {plant.name!r}: {label} is not finite at {where}")
    if np.shape(g) != () or not math.isfinite(float(g)) or float(g) <= 0.0:
        raise PlantError(
            f"plant {plant.name!r}: input_gain must return a finite scalar > 0 at {where} "
            f"(the controller assumes u pushes x_n up), got {np.asarray(g).tolist()!r}"
        )


# knob names a scenario reads beside the plant constants
RESERVED_CONSTANTS = (*SCENARIO_WORLD_KNOBS, *SCENARIO_STRUCTURAL, *SCENARIO_RIG_KNOBS)


def check_definition(plant: Plant) -> None:
    """The fields have the right types and the functions run at the origin with the
    default constants; PlantError naming the field otherwise."""
    if (
        not isinstance(plant.name, str)
        or not plant.name.strip()
        or plant.name != plant.name.strip()
    ):
        raise PlantError(
            f"Plant.name = {plant.name!r}: a non-empty name without spaces at the ends"
        )
    if isinstance(plant.n, bool) or not isinstance(plant.n, int) or not 1 <= plant.n <= 16:
        raise PlantError(f"plant {plant.name!r}: Plant.n = {plant.n!r}: an integer in 1..16")
    if not isinstance(plant.constants, dict):
        raise PlantError(f"plant {plant.name!r}: Plant.constants must be a dict name -> float")
    for k, v in plant.constants.items():
        if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, (int, float)):
            raise PlantError(f"plant {plant.name!r}: Plant.constants[{k!r}] = {v!r}: a number")
        if not math.isfinite(float(v)):
            raise PlantError(f"plant {plant.name!r}: Plant.constants[{k!r}] = {v!r}: finite")
    reserved = [k for k in plant.constants if k in RESERVED_CONSTANTS]
    if reserved:
        raise PlantError(
            f"plant {plant.name!r}: constant name(s) {reserved} are scenario knobs; rename them"
        )
    for field in ("positive", "nonnegative", "disturbance_amplitudes"):
        names = getattr(plant, field)
        if not isinstance(names, tuple) or not all(isinstance(k, str) for k in names):
            raise PlantError(f"plant {plant.name!r}: Plant.{field} must be a tuple of names")
        unknown = [k for k in names if k not in plant.constants]
        if unknown:
            raise PlantError(
                f"plant {plant.name!r}: Plant.{field} names {unknown}, not in its constants"
            )
    for k in plant.positive:
        if not plant.constants[k] > 0:
            raise PlantError(f"plant {plant.name!r}: default {k} = {plant.constants[k]!r}: > 0")
    for k in plant.nonnegative:
        if not plant.constants[k] >= 0:
            raise PlantError(f"plant {plant.name!r}: default {k} = {plant.constants[k]!r}: >= 0")
    for field in ("drift", "disturbance", "input_gain"):
        if not callable(getattr(plant, field)):
            raise PlantError(f"plant {plant.name!r}: Plant.{field} must be a function")
    check_terms(plant, np.zeros(plant.n), plant.constants, "x = 0 with its default constants")


def origin_offsets(plant: Plant, constants=None, times=(0.0, 0.37, 1.0, 2.9, 7.3)) -> np.ndarray:
    """max over ``times`` of |f_i(0) + d_i(t, 0)| for the unactuated channels i < n.

    Where it is non-zero the origin is not an equilibrium of channel i: x_{i+1} must cancel
    it, so max_i |x_i| cannot settle below it whatever the controller does.
    """
    c = plant.constants if constants is None else constants
    zero = np.zeros(plant.n)
    worst = np.zeros(max(plant.n - 1, 0))
    for t in times:
        f, d, _ = _terms(plant, t, zero, c)
        worst = np.maximum(worst, np.abs(np.asarray(f + d))[: plant.n - 1])
    return worst
