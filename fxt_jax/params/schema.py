"""The JSON form of a parameter set: keys, allowed ranges, validation (``from_dict``) and back.

Keys use the paper's symbols (Section 3, Case 1/2 of Section 4):

=====================  ======================================================  ===============
key                    meaning                                                 allowed
=====================  ======================================================  ===============
schema                 file format version                                     1
plant                  plant name (``plants.registry.PLANTS``); its drift and  registered name
                       disturbance must be finite, shape (n,), at x0
plant_constants        physical constants of the plant (optional)              finite; arm: N, m,
                                                                               g, L > 0, M >= 0
controller             ``fixed-time`` (Section 3) | ``finite-time`` (Sec. 4)   either, or a
                       (a baseline's set: ``fxt_jax.params.baseline_sets``)    baseline
psi                    psi in (20), (52), (54)                                 > 0
ell                    ell in (20), (52), (54)                                 > 0
mu                     mu in (54)                                              > 0
b                      tau_{i+1} = tau_i + b, eq. (15)                         (-1/n, 0)
beta                   eta = beta (2 - b), below (21)                          > 1
gamma                  gamma_i in (21)/(31)/(45)/(53), one per state           each > 0
delta                  delta_i in observers (22)/(32)/(43)/(51)                each > 0
observer_damping       k_i added as k_i (x_i - phi_i) to phi_i' (0 = paper)   each >= 0
kappa                  step gains kappa_i on the feedback of sigma_(i+1), u    each > 0
                       (optional, default 1 = paper; docs/paper-notes.md)
chi_hat0               chi_hat(0)                                              >= 0
x0                     initial state x(0)                                      finite
psi_hat0               Psi_hat_i(0) (optional, default 0 as in Section 4)      finite
fuzzy.centers          Gaussian membership centres (eq. 11)                    finite, >= 1
fuzzy.width            Gaussian width w: exp(-(x - c)^2 / (2 w^2))             > 0
fuzzy.rules            ``shared`` (rule j = j-th membership of every input)    either
                       or ``grid`` (every combination)
=====================  ======================================================  ===============

Choices the paper leaves open and their defaults: theta_hat_i(0) = 0, phi_i(0) = x_i(0)
(observer auxiliary states start at the plant state), gamma_1 = 1 in the presets.
"""

from __future__ import annotations

import numpy as np

from fxt_jax.io.reading import FileFormatError, check_fields
from fxt_jax.model.fuzzy import RULE_LAYOUTS
from fxt_jax.model.registry import BASELINES
from fxt_jax.model.registry import CONTROLLERS as CONTROLLER_REGISTRY
from fxt_jax.params import baseline_sets
from fxt_jax.params.paramset import ParamError, ParamSet
from fxt_jax.params.validate import check as _check
from fxt_jax.params.validate import choice as _choice
from fxt_jax.params.validate import number as _number
from fxt_jax.params.validate import number_list as _number_list
from fxt_jax.params.validate import short as _short
from fxt_jax.plants.plant import PlantError, check_terms
from fxt_jax.plants.registry import PLANTS, get_plant

SCHEMA = 1
CONTROLLERS = tuple(CONTROLLER_REGISTRY)
_SCALARS = ("psi", "ell", "mu", "b", "beta", "chi_hat0")
_PER_STATE = ("gamma", "delta", "observer_damping", "kappa", "x0", "psi_hat0")
REQUIRED = (
    "schema",
    "plant",
    "controller",
    *_SCALARS,
    "gamma",
    "delta",
    "observer_damping",
    "x0",
    "fuzzy",
)
OPTIONAL = ("plant_constants", "psi_hat0", "kappa", "provenance", "name")
STRING_KEYS = ("plant", "controller", "fuzzy.rules")
LIST_KEYS = (*_PER_STATE, "fuzzy.centers")


def _check_order(d: dict, n: int, plant: str) -> None:
    """Every per-state list of another length than n, named in one message (a set written
    for another plant order has several)."""
    wrong = [
        f"{k} ({len(d[k])})"
        for k in _PER_STATE
        if isinstance(d.get(k), (list, tuple)) and len(d[k]) != n
    ]
    if len(wrong) > 1:
        raise ParamError(
            f"plant {plant!r} has n = {n}, but these per-state lists have another length: "
            f"{', '.join(wrong)}; give each {n} values (--set KEY=v1,...,v{n}) or start from a "
            f"preset of order {n}"
        )


def _plant_constants(d: dict, plant, x0) -> dict:
    """The plant's constants with ``d``'s ``plant_constants`` applied, checked, and its
    drift and disturbance checked finite at ``x0``."""
    constants = dict(plant.constants)
    given = d.get("plant_constants", {})
    if not isinstance(given, dict):
        raise ParamError(f"plant_constants: expected an object, got {given!r}")
    for k, val in given.items():
        if k not in plant.constants:
            raise ParamError(
                f"plant_constants.{k}: unknown for plant {plant.name!r}; known: "
                f"{', '.join(plant.constants)}"
            )
        constants[k] = _number(f"plant_constants.{k}", val)
    for k in plant.positive:
        _check(f"plant_constants.{k}", constants[k], constants[k] > 0, f"{k} > 0")
    for k in plant.nonnegative:
        _check(f"plant_constants.{k}", constants[k], constants[k] >= 0, f"{k} >= 0")
    try:
        check_terms(plant, x0, constants, f"x0 = {x0}")
    except PlantError as exc:
        raise ParamError(str(exc)) from None
    return constants


def from_dict(d: dict) -> ParamSet:
    """Validate a JSON-style dict and build a :class:`ParamSet`.

    Raises:
      ParamError: naming the key, the value and the allowed range for the first problem.
    """
    if not isinstance(d, dict):
        raise ParamError(f"parameter set: expected a JSON object, got {type(d).__name__}")
    kind = d.get("controller")
    if "gains" in d and kind not in BASELINES:  # a baseline's set: its controller is wrong
        _choice("controller", kind, CONTROLLERS)
        raise ParamError(
            f"gains: the {kind} law has none (its keys are psi, ell, ...); a set with gains is "
            f"a baseline's: controller one of {', '.join(map(repr, BASELINES))}"
        )
    if isinstance(kind, str) and kind in BASELINES:
        required, optional = baseline_sets.REQUIRED, baseline_sets.OPTIONAL
    else:
        required, optional = REQUIRED, OPTIONAL
    missing = [k for k in required if k not in d]
    if missing:
        raise ParamError(f"missing key(s): {', '.join(missing)}")
    unknown = sorted(set(d) - set(required) - set(optional))
    if unknown:
        raise ParamError(
            f"unknown key(s): {', '.join(unknown)}; allowed: {', '.join(required + optional)}"
            + (f" (a {kind} set keeps its gains in 'gains')" if required is not REQUIRED else "")
        )
    try:  # what the tool itself reads back from a set is of the kind it wrote
        check_fields(d, {}, {"provenance": "object", "name": "string"})
    except FileFormatError as exc:
        raise ParamError(str(exc)) from None
    if type(d["schema"]) is not int or d["schema"] != SCHEMA:
        raise ParamError(
            f"schema = {_short(d['schema'])}: this version reads schema {SCHEMA} (the integer)"
        )
    if not isinstance(d["plant"], str) or d["plant"] not in PLANTS:
        raise ParamError(
            f"plant = {_short(d['plant'])}: must be a registered plant "
            f"({', '.join(map(repr, sorted(PLANTS)))}); a plant of your own: --plant-file FILE.py"
        )
    plant = get_plant(d["plant"])
    n = plant.n
    controller = _choice("controller", d["controller"], CONTROLLERS)
    if controller in BASELINES:
        x0 = _number_list("x0", d["x0"], n, plant.name)
        constants = _plant_constants(d, plant, x0)
        return baseline_sets.build(d, plant, constants, x0)

    s = {k: _number(k, d[k]) for k in _SCALARS}
    _check("psi", s["psi"], s["psi"] > 0, "psi > 0")
    _check("ell", s["ell"], s["ell"] > 0, "ell > 0")
    _check("mu", s["mu"], s["mu"] > 0, "mu > 0")
    _check(
        "b",
        s["b"],
        -1.0 / n < s["b"] < 0,
        f"-1/n < b < 0, i.e. ({-1.0 / n:.6g}, 0) for n = {n}, so that tau_(n+1) = 1 + n b > 0",
    )
    _check("beta", s["beta"], s["beta"] > 1, "beta > 1 (eta = beta (2 - b) > 2 - b)")
    _check("chi_hat0", s["chi_hat0"], s["chi_hat0"] >= 0, "chi_hat0 >= 0")

    _check_order(d, n, plant.name)
    v = {
        k: _number_list(k, d[k], n, plant.name)
        for k in ("gamma", "delta", "observer_damping", "x0")
    }
    v["psi_hat0"] = _number_list("psi_hat0", d.get("psi_hat0", [0.0] * n), n, plant.name)
    v["kappa"] = _number_list("kappa", d.get("kappa", [1.0] * n), n, plant.name)
    for k, cond, allowed in (
        ("kappa", lambda g: g > 0, "> 0"),
        ("gamma", lambda g: g > 0, "> 0"),
        ("delta", lambda g: g > 0, "> 0"),
        ("observer_damping", lambda g: g >= 0, ">= 0"),
    ):
        for i, val in enumerate(v[k]):
            _check(f"{k}[{i}]", val, cond(val), f"{k}_{i + 1} {allowed}")

    fuzzy = d["fuzzy"]
    if not isinstance(fuzzy, dict):
        raise ParamError(f"fuzzy: expected an object with centers, width, rules, got {fuzzy!r}")
    for k in ("centers", "width", "rules"):
        if k not in fuzzy:
            raise ParamError(f"missing key: fuzzy.{k}")
    extra = sorted(set(fuzzy) - {"centers", "width", "rules"})
    if extra:
        raise ParamError(f"unknown key(s): {', '.join('fuzzy.' + e for e in extra)}")
    centers = _number_list("fuzzy.centers", fuzzy["centers"])
    width = _number("fuzzy.width", fuzzy["width"])
    _check("fuzzy.width", width, width > 0, "width > 0")
    rules = _choice("fuzzy.rules", fuzzy["rules"], RULE_LAYOUTS)
    if rules == "grid" and len(centers) ** n > 4096:
        raise ParamError(
            f"fuzzy.rules = 'grid' with {len(centers)} centres and n = {n} gives "
            f"{len(centers) ** n} rules; at most 4096 allowed"
        )

    constants = _plant_constants(d, plant, v["x0"])

    f64 = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    return ParamSet(
        plant=plant.name,
        controller=controller,
        rules=rules,
        plant_constants={k: f64(val) for k, val in constants.items()},
        **{k: f64(s[k]) for k in _SCALARS},
        **{k: f64(v[k]) for k in _PER_STATE},
        centers=f64(centers),
        width=f64(width),
    )


def to_dict(p: ParamSet) -> dict:
    """The JSON-style dict of ``p`` (inverse of :func:`from_dict`)."""
    if p.controller in BASELINES:
        return baseline_sets.to_dict(p, SCHEMA)
    scalar = lambda x: float(np.asarray(x))  # noqa: E731
    vector = lambda x: [float(v) for v in np.asarray(x).reshape(-1)]  # noqa: E731
    return {
        "schema": SCHEMA,
        "plant": p.plant,
        "plant_constants": {k: scalar(val) for k, val in p.plant_constants.items()},
        "controller": p.controller,
        **{k: scalar(getattr(p, k)) for k in _SCALARS},
        **{k: vector(getattr(p, k)) for k in _PER_STATE},
        "fuzzy": {"centers": vector(p.centers), "width": scalar(p.width), "rules": p.rules},
    }
