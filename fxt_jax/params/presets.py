"""Built-in parameter sets.

``paper-case1`` and ``paper-case2`` are Section 4's two cases exactly as printed: observer as
printed (observer_damping 0), Psi_hat(0) = 0, gamma_2 = 1 and, since the paper does not give
it, gamma_1 = 1. The ``-damped`` variants add the critically damping k_i = 2 sqrt(delta_i)
(see :func:`fxt_jax.params.with_damped_observer`). ``chain3`` exercises n = 3 with the
paper's gains but step gains kappa = [1, 2, 4] and ell = 0.05 (without them the order-3 loop
is unstable: docs/paper-notes.md, "Order three"); it settles [-1, 1]^3.

``motor-arm``, ``duffing`` and ``van-der-pol`` are tuned sets for the plants of the same
names (:mod:`fxt_jax.plants.library`), with their provenance; README, "Plants".

``tuned-case1`` is the README's headline tuned set: what ``fxt tune`` (defaults) wrote,
shipped in ``fxt_jax/data/tuned-case1.json`` with its provenance (:func:`provenance`), so
every number the README reports about it can be re-derived on a fresh clone.
"""

from __future__ import annotations

import copy
import math
from importlib import resources

from fxt_jax.io.files import read_json_text
from fxt_jax.params.baseline_sets import converted
from fxt_jax.params.paramset import ParamSet
from fxt_jax.params.schema import from_dict

DEFAULT_FUZZY = {"centers": [-2.0, -1.0, 0.0, 1.0, 2.0], "width": 1.0, "rules": "shared"}

_CASE1 = {
    "schema": 1,
    "plant": "one-link-arm",
    "controller": "fixed-time",
    "psi": 1 / 16,
    "ell": 0.5,
    "mu": 16.0,
    "b": -2 / 7,
    "beta": 1.1,
    "gamma": [1.0, 1.0],
    "delta": [2.0, 2.0],
    "observer_damping": [0.0, 0.0],
    "chi_hat0": 0.04,
    "x0": [0.5, -1.5],
    "psi_hat0": [0.0, 0.0],
    "fuzzy": DEFAULT_FUZZY,
}

_CASE2 = {**_CASE1, "ell": 0.4, "b": -2 / 5, "chi_hat0": 0.02, "x0": [-0.5, 1.5]}

_CHAIN3 = {
    **_CASE1,
    "plant": "third-order-chain",
    "b": -0.1,
    "ell": 0.05,
    "kappa": [1.0, 2.0, 4.0],
    "gamma": [1.0, 1.0, 1.0],
    "delta": [2.0, 2.0, 2.0],
    "observer_damping": [2 * math.sqrt(2.0)] * 3,
    "x0": [0.1, 0.0, 0.0],
    "psi_hat0": [0.0, 0.0, 0.0],
}

_DAMPED = {"observer_damping": [2 * math.sqrt(2.0), 2 * math.sqrt(2.0)]}

PRESETS = {
    "paper-case1": _CASE1,
    "paper-case2": _CASE2,
    "paper-case1-damped": {**_CASE1, **_DAMPED},
    "paper-case2-damped": {**_CASE2, **_DAMPED},
    "chain3": _CHAIN3,
    **{
        name: converted(_CASE1, name, 1.0) | {"x0": _CASE1["x0"]} for name in ("pid", "adrc", "sta")
    },
}

_TUNED_FILES = {
    "tuned-case1": "tuned-case1.json",
    "tuned-robust-arm": "tuned-robust-arm.json",
    "tuned-box10": "tuned-box10.json",
    "motor-arm": "motor-arm.json",
    "duffing": "duffing.json",
    "van-der-pol": "van-der-pol.json",
    "tuned-robust-arm-defaults": "tuned-robust-arm-defaults.json",
    "tuned-robust-arm-more-keys": "tuned-robust-arm-more-keys.json",
    "tuned-finite-time": "tuned-finite-time.json",
    "tuned-default": "tuned-default.json",
    "tuned-default-robust-arm": "tuned-default-robust-arm.json",
    **{
        f"tuned-{c}{w}": f"tuned-{c}{w}.json"
        for c in ("pid", "adrc", "sta")
        for w in ("", "-robust-arm")
    },
}


def _load_tuned(file_name: str) -> dict:
    text = resources.files("fxt_jax.params").joinpath("data", file_name).read_text(encoding="utf-8")
    return read_json_text(text)  # our own files, read as strictly as a user's


_TUNED = {name: _load_tuned(f) for name, f in _TUNED_FILES.items()}
PRESETS.update(
    {name: {k: v for k, v in d.items() if k != "provenance"} for name, d in _TUNED.items()}
)

DESCRIPTIONS = {
    "paper-case1": "Section 4, case 1 as printed (one-link arm, b = -2/7, x0 = [0.5, -1.5])",
    "paper-case2": "Section 4, case 2 as printed (one-link arm, b = -2/5, x0 = [-0.5, 1.5])",
    "paper-case1-damped": "case 1 with observer damping k_i = 2 sqrt(delta_i)",
    "paper-case2-damped": "case 2 with observer damping k_i = 2 sqrt(delta_i)",
    "chain3": "third-order chain (n = 3), b = -0.1, damped observers, step gains kappa = 1, 2, 4",
    "pid": "PID on the one-link arm, default gains: closed-loop poles at -5 (docs/baselines.md)",
    "adrc": "linear ADRC on the one-link arm, default gains: w_c = 5, w_o = 25, b0 = 1",
    "sta": "super-twisting on the one-link arm, default gains: c_1 = 5, k_1 = 15, k_2 = 110",
    "tuned-case1": "fxt tune (defaults) from paper-case1-damped over [-3, 3]^2: the headline set",
    "tuned-robust-arm": "fxt tune --scenario robust-arm from tuned-case1 (domain randomisation)",
    "tuned-box10": "fxt tune --box 10 --adversarial 16 from tuned-case1: certified to norm 100",
    "motor-arm": "fxt tune for plant motor-arm (DC-motor-driven arm, n = 3) over [-1, 1]^3",
    "duffing": "fxt tune for plant duffing (forced double-well Duffing oscillator) over [-3, 3]^2",
    "van-der-pol": "fxt tune for plant van-der-pol (forced van der Pol oscillator) over [-3, 3]^2",
    "tuned-robust-arm-defaults": "fxt tune --scenario robust-arm --tune paper: the defaults "
    "of then, the paper's four keys (no recipe)",
    "tuned-robust-arm-more-keys": "fxt tune --scenario robust-arm --tune "
    "psi,ell,b,delta,gamma,mu,beta,kappa: the paper's law under robust-arm, eight keys",
    "tuned-finite-time": "fxt tune --preset paper-case1-damped --controller finite-time",
    "tuned-default": "fxt tune, nothing else: the paper's law from its default start and keys",
    "tuned-default-robust-arm": "fxt tune --scenario robust-arm, nothing else",
    "tuned-pid": "fxt tune --preset pid (nominal arm, no actuator limit)",
    "tuned-pid-robust-arm": "fxt tune --preset pid --scenario robust-arm",
    "tuned-adrc": "fxt tune --preset adrc (nominal arm, no actuator limit)",
    "tuned-adrc-robust-arm": "fxt tune --preset adrc --scenario robust-arm",
    "tuned-sta": "fxt tune --preset sta (nominal arm, no actuator limit)",
    "tuned-sta-robust-arm": "fxt tune --preset sta --scenario robust-arm",
}


def as_dict(name: str) -> dict:
    """The JSON-style dict of preset ``name`` (a fresh copy)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return copy.deepcopy(PRESETS[name])


def provenance(name: str) -> dict | None:
    """How preset ``name`` was made (the tuner's provenance block), or None for a hand-set one."""
    return copy.deepcopy(_TUNED.get(name, {}).get("provenance"))


def get(name: str) -> ParamSet:
    """The validated :class:`ParamSet` of preset ``name``."""
    return from_dict(as_dict(name))
