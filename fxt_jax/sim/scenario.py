"""Scenarios: the world a gain set meets (docs/scenarios.md).

A :class:`ScenarioSpec` says, for each knob, a fixed value or a distribution; ``draw`` turns
it into per-sample values on the host (``numpy.random.default_rng([seed, 2])``), before any
chunking, so results do not depend on chunks or devices. The structural knobs (control
period, anti-windup, noise) are fixed per run; the rest (plant and disturbance constants, the
actuator limit, and a rig's delay, quantization and actuator lag, docs/rig.md) may differ per
sample. The rig's knobs are drawn from a stream of their own (``default_rng([seed, 3])``), so
adding them to a scenario leaves its other draws as they were.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.errors import InputError, finite_number, require
from fxt_jax.io.reading import FileFormatError, check_fields, json_kind, read_json_file
from fxt_jax.plants.plant import SCENARIO_RIG_KNOBS, SCENARIO_STRUCTURAL, SCENARIO_WORLD_KNOBS
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim import rig
from fxt_jax.sim.distributions import DISTRIBUTIONS, checked_range, sample
from fxt_jax.sim.options import MAX_STEPS

STRUCTURAL = SCENARIO_STRUCTURAL  # fixed values only
WORLD_KNOBS = SCENARIO_WORLD_KNOBS
RIG_KNOBS = SCENARIO_RIG_KNOBS  # a rig's realities (docs/rig.md): they need a control period

BUILT_IN = {
    "nominal": {"name": "nominal"},
    "robust-arm": {
        "name": "robust-arm",
        "m": {"scale": [0.7, 1.3]},
        "L": {"scale": [0.7, 1.3]},
        "M": {"scale": [0.7, 1.3]},
        "disturbance_scale": {"uniform": [0.0, 3.0]},
        "d2_omega": {"log_uniform": [0.01, 2.0]},
        "u_max": 20.0,
        "control_period": 0.01,
        "noise": 1e-3,
    },
}
BUILT_IN["robust-arm-rig"] = {
    **BUILT_IN["robust-arm"],
    "name": "robust-arm-rig",
    "delay": 1,
    "quantization": [2 * math.pi / 4096, 0.0],
    "actuator_lag": {"uniform": [0.002, 0.010]},
}


class World(NamedTuple):
    """The traced scenario values of one trajectory (docs/scenarios.md); the plant and
    disturbance constants travel in the parameter set. The rig's fields (docs/rig.md) are
    None where the scenario has no such knob."""

    u_max: jnp.ndarray  # actuator limit U (used when Plan.limited)
    noise: jnp.ndarray  # (n,) sigma of the measurement noise (sampled-data control)
    key: jnp.ndarray  # (2,) uint32 PRNG key of this trajectory's noise
    delay: jnp.ndarray | None = None  # int32 delay d in periods (Plan.delay_slots >= d)
    quantization: jnp.ndarray | None = None  # (n,) quantization steps q_i (0: none)
    actuator_lag: jnp.ndarray | None = None  # the actuator's time constant tau [s]


def nominal_world(n: int, dtype) -> World:
    """No limit, no noise, no rig (numpy leaves: building three JAX scalars one operation at
    a time cost more than a short adaptive solve)."""
    dtype = np.dtype(dtype)
    return World(np.asarray(np.inf, dtype), np.zeros((n,), dtype), np.zeros((2,), np.uint32))


def noise_keys(seed: int, indices) -> jnp.ndarray:
    """The noise key of each sample: ``fold_in(PRNGKey(seed), sample index)``, shape (N, 2)."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(indices, jnp.uint32))


def _check_sign(plant, knob, field, spec, least, what) -> None:
    """A knob's value (or a range's lower end) that its quantity cannot take: u_max <= 0, a
    negative disturbance scale, a plant constant outside the plant's ``positive`` /
    ``nonnegative`` rule (a scale range multiplies a nominal of that sign)."""
    if knob == "u_max" or knob in plant.positive:
        require(least > 0, field, spec, f"{what} > 0 ({knob} is positive)")
    elif knob == "disturbance_scale" or knob in plant.nonnegative:
        require(least >= 0, field, spec, f"{what} >= 0 ({knob} cannot be negative)")


def _drawn(spec) -> bool:
    """Whether a knob's value is drawn: a distribution, or a list holding one."""
    return isinstance(spec, dict) or (
        isinstance(spec, list) and any(isinstance(e, dict) for e in spec)
    )


@dataclasses.dataclass(frozen=True)
class ScenarioSpec:
    """A validated scenario: ``knobs`` maps a knob to a number or {distribution: [lo, hi]}.

    Attributes:
      name: a label (recorded in outputs and provenance).
      knobs: plant constants (by the plant's names), ``disturbance_scale``, ``u_max``,
        ``control_period``, ``anti_windup``, ``noise`` (docs/scenarios.md).
    """

    name: str = "nominal"
    knobs: dict = dataclasses.field(default_factory=dict)

    def check(self, plant, dt: float, t1: float | None = None) -> None:
        """Refuse, before any work, knobs this plant does not have, bad ranges, values a
        constant cannot take (a mass <= 0: the plant's ``positive`` and ``nonnegative``
        names), a period that is not > 0 or not a whole multiple of ``dt``, and
        ``anti_windup`` without ``u_max`` (it would do nothing), and the rig's knobs outside
        their ranges or without a control period (docs/rig.md): InputError naming the knob.
        With ``t1`` (and t0 = 0) a period or a delay longer than the horizon is refused too."""
        allowed = set(plant.constants) | set(WORLD_KNOBS) | set(STRUCTURAL) | set(RIG_KNOBS)
        for knob, spec in self.knobs.items():
            field = f"scenario.{knob}"
            require(
                knob in allowed,
                field,
                spec,
                f"not a knob of plant {plant.name!r}; its knobs: {', '.join(sorted(allowed))}",
            )
            if knob in RIG_KNOBS:
                rig.check_knob(plant.n, knob, spec, self.knobs, t1)
                continue
            if knob == "anti_windup":
                require(isinstance(spec, bool), field, spec, "expected true or false")
                require(
                    "u_max" in self.knobs,
                    field,
                    spec,
                    "has no effect without an actuator limit (u_max, --u-max U)",
                )
                continue
            if knob == "noise":
                sig = spec if isinstance(spec, list) else [spec]
                require(
                    len(sig) in (1, plant.n), field, spec, f"one sigma or one per state ({plant.n})"
                )
                for s in sig:
                    require(finite_number(field, s) >= 0, field, spec, "sigma must be >= 0")
                continue
            if isinstance(spec, dict):
                require(knob != "control_period", field, spec, "fixed values only")
                require(
                    len(spec) == 1 and next(iter(spec)) in DISTRIBUTIONS,
                    field,
                    spec,
                    f"expected a number or one of {{{', '.join(DISTRIBUTIONS)}: [lo, hi]}}",
                )
                kind, rng = next(iter(spec.items()))
                require(
                    kind != "scale" or knob in plant.constants,
                    field,
                    spec,
                    "scale applies to plant constants",
                )
                lo, _ = checked_range(field, rng, kind)
                _check_sign(plant, knob, field, spec, lo, f"{kind} needs lo")
                continue
            value = finite_number(field, spec)
            if knob == "control_period":
                require(value > 0, field, value, "must be > 0")
                horizon = t1 is not None and t1 <= MAX_STEPS * dt
                longest = t1 if horizon else MAX_STEPS * dt
                span = f"t1 = {t1:g}" if horizon else f"{longest:g} ({MAX_STEPS:.0e} steps)"
                require(
                    value <= longest * (1 + 1e-12),
                    field,
                    value,
                    f"must be in (0, {span}] s, a whole multiple of dt = {dt:g}",
                )
                m = round(value / dt)
                require(
                    m >= 1 and abs(m * dt - value) <= 1e-9 * max(1.0, value),
                    field,
                    value,
                    f"must be a whole multiple of dt = {dt:g}",
                )
            _check_sign(plant, knob, field, spec, value, "must be")

    def substeps(self, dt: float) -> int:
        """Plant steps per control period: 0 for continuous control; noise alone implies Tc = dt."""
        tc = self.knobs.get("control_period")
        if tc is None:
            return 1 if np.any(np.asarray(self.knobs.get("noise", 0.0)) > 0) else 0
        return round(tc / dt)

    @property
    def anti_windup(self) -> bool:
        return bool(self.knobs.get("anti_windup", True))

    @property
    def ranged(self) -> bool:
        """Whether a knob is drawn from a range (domain randomisation), not fixed."""
        return any(_drawn(v) and k not in STRUCTURAL for k, v in self.knobs.items())

    @property
    def delay_slots(self) -> int:
        """The length D of the register of sent controls: the delay, or a drawn one's upper
        end; 0 without a delay (docs/rig.md)."""
        d = self.knobs.get("delay", 0)
        return int(d["uniform"][1]) if isinstance(d, dict) else int(d)

    @property
    def quantized(self) -> bool:
        """Whether some state's measurement is quantized (a step > 0, or a drawn one)."""
        q = self.knobs.get("quantization", 0)
        return not rig.at_rest(q)

    @property
    def lagged(self) -> bool:
        """Whether the actuator lags (tau > 0, or a drawn tau)."""
        return not rig.at_rest(self.knobs.get("actuator_lag", 0))

    @property
    def limited(self) -> bool:
        return "u_max" in self.knobs

    def as_dict(self) -> dict:
        return {"name": self.name, **copy.deepcopy(self.knobs)}


def spec_from_dict(d: dict) -> ScenarioSpec:
    """A ScenarioSpec from its JSON form (``{"name": ..., knob: value or {dist: [lo, hi]}}``)."""
    try:
        check_fields(d, {}, {"name": "string"})
    except FileFormatError as exc:  # name the key and what JSON has, not a Python type
        field = f"scenario.{exc.field}" if exc.field else "scenario"
        raise InputError(field, exc.value, exc.why) from None
    return ScenarioSpec(d.get("name", "scenario"), {k: v for k, v in d.items() if k != "name"})


def spec_key(spec: ScenarioSpec | None) -> str | None:
    """A hashable stand-in for a scenario (its JSON), for caches of compiled programs keyed by
    structure (a spec holds a dict, so it is not hashable itself); :func:`spec_of_key`
    inverts it."""
    return None if spec is None else json.dumps(spec.as_dict(), sort_keys=True)


def spec_of_key(key: str | None) -> ScenarioSpec | None:
    """The scenario :func:`spec_key` stands for."""
    return None if key is None else spec_from_dict(json.loads(key))


MAX_FILE_BYTES = 2**20  # a scenario is a few lines; a larger file is not one


def load_spec(name_or_path: str) -> ScenarioSpec:
    """A built-in scenario by name, or a scenario JSON file."""
    if name_or_path in BUILT_IN:
        return spec_from_dict(copy.deepcopy(BUILT_IN[name_or_path]))
    try:
        raw = read_json_file(name_or_path, MAX_FILE_BYTES)
    except FileFormatError as exc:
        if not exc.readable:
            why = f"neither a built-in ({', '.join(BUILT_IN)}) nor a readable file ({exc.why})"
        else:
            why = f"not a scenario JSON file: {exc.why}"
        raise InputError("scenario", name_or_path, why) from None
    if not isinstance(raw, dict):
        raise InputError(
            "scenario",
            name_or_path,
            f"expected a JSON object with knob names as keys, got {json_kind(raw)}",
        )
    return spec_from_dict(raw)


def constants_with_knobs(plant, nominal: dict, knobs: dict) -> dict:
    """The plant constants of one world: ``nominal`` with each plant-constant knob's value in
    ``knobs``, then every disturbance amplitude times ``knobs["disturbance_scale"]`` (1 when
    absent). Plain arithmetic, so it serves host draws (numpy columns) and traced values
    (the falsifier's search over the ranges) alike."""
    constants = {k: knobs.get(k, v) for k, v in nominal.items()}
    scale = knobs.get("disturbance_scale", 1.0)
    for name in plant.disturbance_amplitudes:
        constants[name] = constants[name] * scale
    return constants


def draw(spec: ScenarioSpec, plant, nominal_constants: dict, count: int, seed: int) -> dict:
    """Per-sample values: {"constants": {name: (N,)}, "u_max": (N,), "noise": (N, n),
    "factors": {knob: (N,)}}, the last holding each random knob's draws (for reports), and
    each rig knob's values ("delay" (N,), "quantization" (N, n), "actuator_lag" (N,)) where the
    scenario has it."""
    rng = np.random.default_rng([seed, 2])
    columns, drawn = {}, {}
    for knob in sorted(spec.knobs):  # a fixed order: the draw does not depend on the file's
        value = spec.knobs[knob]
        if knob in STRUCTURAL or knob in RIG_KNOBS:
            continue
        columns[knob] = sample(rng, value, float(nominal_constants.get(knob, 1.0)), count)
        if isinstance(value, dict):
            drawn[knob] = columns[knob]
    nominal = {k: np.full(count, float(v)) for k, v in nominal_constants.items()}
    constants = constants_with_knobs(plant, nominal, columns)
    sigma = np.broadcast_to(np.asarray(spec.knobs.get("noise", 0.0), np.float64), (plant.n,))
    rig_values, rig_drawn = rig.draws(spec.knobs, plant.n, count, seed)
    return {
        "constants": constants,
        "u_max": columns.get("u_max", np.full(count, np.inf)),
        "noise": np.tile(sigma, (count, 1)),
        "factors": {**drawn, **rig_drawn},
        **rig_values,
    }


def worlds(values: dict, seed: int, dtype) -> World:
    """Per-sample :class:`World` arrays (N leading axis) of a :func:`draw` result."""
    count = values["u_max"].shape[0]

    def knob(name, kind):
        return jnp.asarray(values[name], kind) if name in values else None

    return World(
        jnp.asarray(values["u_max"], dtype),
        jnp.asarray(values["noise"], dtype),
        noise_keys(seed, np.arange(count)),
        delay=knob("delay", jnp.int32),
        quantization=knob("quantization", dtype),
        actuator_lag=knob("actuator_lag", dtype),
    )


def fixed(spec: ScenarioSpec, params, seed: int = 0, dtype="float64"):
    """(params with the scenario's constants, World) for one trajectory: one draw (sample 0)."""
    values = draw(spec, get_plant(params.plant), params.plant_constants, 1, seed)
    constants = {k: np.float64(v[0]) for k, v in values["constants"].items()}
    world = jax.tree_util.tree_map(lambda a: a[0], worlds(values, seed, dtype))
    return params.replace(plant_constants=constants), world


def batch_inputs(
    spec: ScenarioSpec | None, params, count: int, seed: int, dtype
) -> tuple[dict, dict]:
    """(``run_batch`` keyword arguments, each random knob's draws) for ``count`` samples of
    ``spec`` (nothing for the nominal world)."""
    if spec is None:
        return {}, {}
    values = draw(spec, get_plant(params.plant), params.plant_constants, count, seed)
    kw = {
        "plant_values": values["constants"],
        "scenario": spec,
        "worlds": worlds(values, seed, dtype),
    }
    return kw, values["factors"]
