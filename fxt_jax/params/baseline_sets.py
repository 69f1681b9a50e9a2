"""Parameter sets of the baseline controllers (``pid``, ``adrc``, ``sta``;
``fxt_jax.model.baselines``): their JSON form and their default gains.

A baseline's set has the keys ``schema``, ``plant``, ``controller``, ``gains`` and ``x0``
(optional: ``plant_constants``, ``name``, ``provenance``); the paper's keys (psi, ell, ...)
belong to the paper's laws only. ``gains`` holds every gain of the controller
(``Controller.gains``), e.g. for ``pid`` on a plant of order 2::

    "gains": {"kp": 75.0, "kd": 15.0, "ki": 125.0, "kb": 0.0}

Default gains (:func:`default_gains`) place every closed-loop pole of the nominal chain of
integrators y_1^(n) = g u at -w, one bandwidth w (default :data:`BANDWIDTH`), with g the
plant's input gain at its nominal constants (all a baseline knows of the plant):

* ``pid``: k_i = w^(n+1) / g and k_j = C(n+1, j) w^(n+1-j) / g, the coefficients of
  (s + w)^(n+1); kb = 0 (conditional integration);
* ``adrc``: w_c = w, w_o = 5 w, b0 = g;
* ``sta``: c_i = C(n-1, i-1) w^(n-i), the coefficients of (s + w)^(n-1); k_1 = 1.5 sqrt(L) / g,
  k_2 = 1.1 L / g with L = 4 w^2 (the textbook choice for a perturbation whose rate is
  bounded by L).
"""

from __future__ import annotations

import math

import numpy as np

from fxt_jax.model.registry import BASELINES, get_controller
from fxt_jax.params.paramset import ParamError, ParamSet
from fxt_jax.params.validate import check, number, short

REQUIRED = ("schema", "plant", "controller", "gains", "x0")
OPTIONAL = ("plant_constants", "provenance", "name")
BANDWIDTH = 5.0  # rad/s: the default pole location of every baseline


def textbook_gains(controller: str, n: int, input_gain: float = 1.0, **family) -> dict:
    """The gains of baseline ``controller`` for order ``n`` from its textbook family, the
    pole-placement rules an engineer would grid over (g the plant's input gain):

    * ``pid`` (``w``, ``r``): the coefficients of (s + w)^n (s + r w), the closed loop of the
      nominal chain y_1^(n) = g u with the integral state: k_j is the coefficient of s^j over
      g (k_1 = kp, k_2 = kd, ...), k_i the constant term over g; kb = 0 (conditional
      integration, the clamping anti-windup);
    * ``adrc`` (``w_c``, ``w_o``): the two bandwidths, b0 = g;
    * ``sta`` (``w``, ``L``): c_i the coefficients of (s + w)^(n-1); k_1 = 1.5 sqrt(L) / g,
      k_2 = 1.1 L / g for a perturbation whose rate is bounded by L.
    """
    g = float(input_gain)
    if controller == "pid":
        w, r = float(family["w"]), float(family["r"])
        poly = np.poly1d([1.0, r * w]) * np.poly1d([1.0, w]) ** n  # degree n + 1, monic
        low = poly.coeffs[::-1]  # low[j]: the coefficient of s^j
        keys = [gain.key for gain in get_controller("pid").gains(n)][:n]
        gains = {key: float(low[j + 1]) / g for j, key in enumerate(keys)}
        return {**gains, "ki": float(low[0]) / g, "kb": 0.0}
    if controller == "adrc":
        return {"w_c": float(family["w_c"]), "w_o": float(family["w_o"]), "b0": g}
    if controller == "sta":
        w, lipschitz = float(family["w"]), float(family["L"])
        surface = {f"c{i}": math.comb(n - 1, i - 1) * w ** (n - i) for i in range(1, n)}
        return {**surface, "k1": 1.5 * math.sqrt(lipschitz) / g, "k2": 1.1 * lipschitz / g}
    raise ParamError(f"controller = {controller!r}: not a baseline ({', '.join(BASELINES)})")


def default_gains(controller: str, n: int, input_gain: float = 1.0, w: float = BANDWIDTH):
    """The default gains of baseline ``controller`` for order ``n`` (module docstring)."""
    family = {"pid": {"w": w, "r": 1.0}, "adrc": {"w_c": w, "w_o": 5.0 * w}}
    return textbook_gains(
        controller, n, input_gain, **family.get(controller, {"w": w, "L": 4 * w**2})
    )


def build(d: dict, plant, constants: dict, x0) -> ParamSet:
    """The :class:`ParamSet` of baseline set ``d`` whose plant, constants and x0 are checked."""
    controller = get_controller(d["controller"])
    gains = d["gains"]
    if not isinstance(gains, dict):
        raise ParamError(f"gains: expected an object of gain values, got {short(gains)}")
    spec = {g.key: g for g in controller.gains(plant.n)}
    unknown = sorted(set(gains) - set(spec))
    if unknown:
        raise ParamError(
            f"gains: unknown key(s) {', '.join(unknown)} for {controller.name} on plant "
            f"{plant.name!r} (n = {plant.n}); its gains: {', '.join(spec)}"
        )
    missing = [k for k, g in spec.items() if k not in gains and not g.inclusive]
    if missing:
        raise ParamError(
            f"gains: missing {', '.join(missing)} for {controller.name} (n = {plant.n}); "
            f"defaults: --controller {controller.name} on any preset of this plant"
        )
    values = {}
    for key, g in spec.items():
        value = number(f"gains.{key}", gains.get(key, g.minimum))
        if g.inclusive:
            check(f"gains.{key}", value, value >= g.minimum, f"{key} >= {g.minimum:g}")
        else:
            check(f"gains.{key}", value, value > g.minimum, f"{key} > {g.minimum:g}")
        values[key] = np.asarray(value, dtype=np.float64)
    none = dict.fromkeys(PAPER_FIELDS)
    return ParamSet(
        plant=plant.name,
        controller=controller.name,
        rules="shared",
        plant_constants={k: np.asarray(v, np.float64) for k, v in constants.items()},
        x0=np.asarray(x0, np.float64),
        gains=values,
        **none,
    )


PAPER_FIELDS = (
    "psi",
    "ell",
    "mu",
    "b",
    "beta",
    "gamma",
    "delta",
    "observer_damping",
    "kappa",
    "chi_hat0",
    "psi_hat0",
    "centers",
    "width",
)


def to_dict(p: ParamSet, schema: int) -> dict:
    """The JSON-style dict of baseline set ``p``."""
    return {
        "schema": schema,
        "plant": p.plant,
        "plant_constants": {k: float(np.asarray(v)) for k, v in p.plant_constants.items()},
        "controller": p.controller,
        "gains": {k: float(np.asarray(v)) for k, v in p.gains.items()},
        "x0": [float(v) for v in np.asarray(p.x0).reshape(-1)],
    }


def converted(raw: dict, controller: str, input_gain: float) -> dict:
    """The raw set ``raw`` for another controller kind: a paper set becomes a baseline set of
    the same plant, constants and x0 with :func:`default_gains`; a baseline set keeps its
    gains only for its own kind."""
    if controller not in BASELINES:
        if raw.get("controller") in BASELINES:
            raise ParamError(
                f"controller = {controller!r}: a {raw['controller']} set has no gains of the "
                "paper's law; start from a preset of the paper's law (e.g. paper-case1-damped)"
            )
        return {**raw, "controller": controller}
    if raw.get("controller") == controller:
        return dict(raw)
    n = len(raw.get("x0", ())) if isinstance(raw.get("x0"), list) else 0
    keep = {k: raw[k] for k in ("schema", "plant", "plant_constants", "x0", "name") if k in raw}
    return {**keep, "controller": controller, "gains": default_gains(controller, n, input_gain)}


def input_gain_of(raw: dict) -> float:
    """The input gain of ``raw``'s plant at its constants (1 where the plant is unknown: the
    set's validation reports that)."""
    from fxt_jax.plants.registry import PLANTS

    plant = PLANTS.get(raw.get("plant")) if isinstance(raw.get("plant"), str) else None
    if plant is None:
        return 1.0
    given = raw.get("plant_constants") if isinstance(raw.get("plant_constants"), dict) else {}
    try:
        return float(plant.input_gain({**plant.constants, **given}))
    except (TypeError, ValueError, ArithmeticError):
        return 1.0
