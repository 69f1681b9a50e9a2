"""The falsifier's search space under a scenario: the drawn knobs' values, searched with x0
inside their ranges (``fxt_jax.search.falsify``; docs/search.md, docs/rig.md)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from fxt_jax.sim.scenario import RIG_KNOBS, STRUCTURAL, ScenarioSpec, constants_with_knobs


def _searched(spec: ScenarioSpec | None) -> dict:
    """{name: range} of every drawn knob, under the names of the draws' factors
    (``fxt_jax.sim.scenario.draw``): a drawn quantization step of one state is
    ``quantization_i`` when the steps are given per state."""
    ranged = {}
    for k, v in (spec.knobs if spec else {}).items():
        if k in STRUCTURAL:
            continue
        if isinstance(v, dict):
            ranged[k] = v
        elif k == "quantization" and isinstance(v, list):
            ranged.update({f"{k}_{i + 1}": e for i, e in enumerate(v) if isinstance(e, dict)})
    return ranged


def _rig_world(spec: ScenarioSpec | None, n: int, named: dict) -> dict:
    """The rig's :class:`~fxt_jax.sim.scenario.World` fields of a point whose searched knobs
    have the values ``named`` (the rest fixed as the scenario gives them): a searched delay
    is rounded to whole periods (so the ascent, whose gradient in it is 0, keeps the delay its
    start was drawn with), a quantization is one step per state."""
    knobs = spec.knobs if spec else {}
    out = {}
    if "delay" in knobs:
        d = named["delay"] if "delay" in named else knobs["delay"]
        out["delay"] = jnp.round(jnp.asarray(d)).astype(jnp.int32)
    if "quantization" in knobs:
        q = knobs["quantization"]
        entries = q if isinstance(q, list) else [q]
        many = len(entries) > 1
        steps = [
            named[f"quantization_{i + 1}" if many else "quantization"]
            if isinstance(e, dict)
            else jnp.asarray(float(e))
            for i, e in enumerate(entries)
        ]
        out["quantization"] = jnp.broadcast_to(jnp.stack(steps), (n,))
    if "actuator_lag" in knobs:
        lag = knobs["actuator_lag"]
        out["actuator_lag"] = named["actuator_lag"] if isinstance(lag, dict) else float(lag)
    return out


def as_fixed(spec: ScenarioSpec, found: dict) -> ScenarioSpec:
    """``spec`` with the searched knobs fixed at the values of a case's ``scenario``
    (``quantization_i`` back into its place in the list of steps)."""
    knobs = dict(spec.knobs)
    steps = knobs.get("quantization")
    steps = list(steps) if isinstance(steps, list) else steps
    for name, value in found.items():
        head, _, i = name.rpartition("_")
        if head == "quantization" and isinstance(steps, list):
            steps[int(i) - 1] = value
        elif name == "quantization":
            steps = value
        else:
            knobs[name] = value
    if steps is not None:
        knobs["quantization"] = steps
    return ScenarioSpec(spec.name, knobs)


def knob_space(spec: ScenarioSpec | None, plant, nominal: dict):
    """(names, lo, hi, to_world) for the scenario knobs drawn from ranges: the falsifier
    searches their values inside the ranges; ``to_world(values, nominal=None)`` gives
    (constants, u_max, the rig's World fields), from the plant's ``nominal`` constants or
    those given (traced ones too: :func:`world_function`)."""
    ranged = _searched(spec)
    names = sorted(ranged)
    lo, hi = [], []
    for k in names:
        kind, (a, b) = next(iter(ranged[k].items()))
        scale = float(nominal[k]) if kind == "scale" else 1.0
        lo.append(a * scale)
        hi.append(b * scale)
    at = world_function(spec, plant)

    def to_world(values, constants=None):
        return at(values, nominal if constants is None else constants)

    return names, np.asarray(lo, np.float64), np.asarray(hi, np.float64), to_world


def world_function(spec: ScenarioSpec | None, plant):
    """``to_world(values, nominal)``: (plant constants, u_max, the rig's World fields) of a
    point whose searched knobs (in :func:`knob_space`'s order) have ``values``, the plant's
    nominal constants being ``nominal``; plain arithmetic, so both may be traced."""
    names = sorted(_searched(spec))
    fixed = {
        k: jnp.asarray(float(v))
        for k, v in (spec.knobs if spec else {}).items()
        if k not in STRUCTURAL and k not in RIG_KNOBS and not isinstance(v, dict)
    }

    def to_world(values, nominal):
        named = {k: values[j] for j, k in enumerate(names)}
        knobs = {**fixed, **named}
        nominal_j = {k: jnp.asarray(v) for k, v in nominal.items()}
        constants = constants_with_knobs(plant, nominal_j, knobs)
        return constants, knobs.get("u_max", jnp.inf), _rig_world(spec, plant.n, named)

    return to_world
