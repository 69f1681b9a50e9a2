"""The search space: constraints kept by reparameterisation, never by clipping.

Each tunable key maps to an unconstrained array z:

=================  ==============================  ==========================
key                parameter from z                keeps
=================  ==============================  ==========================
psi, ell, mu       exp(z)                          > 0
delta, gamma       exp(z) (per state)              > 0
kappa              exp(z) (per step)               > 0
observer_damping   exp(z) (per state)              > 0 (a 0 start becomes 1e-3)
beta               1 + exp(z)                      > 1
b                  -(1/n) sigmoid(z)               in (-1/n, 0)
=================  ==============================  ==========================

For b and beta, z is clipped to [-30, 30] first: in float64 sigmoid(+-50) is exactly 1 or 0
and 1 + exp(-50) is exactly 1, which would put b on -1/n or 0 and beta on 1, outside the
parameter set's ranges (tau_(n+1) = 0, or eta = 2 - b). Within the clip every z maps to a
valid set; beyond it the gradient is 0 (the search has reached a degenerate edge anyway).

A baseline controller's gains (``pid``, ``adrc``, ``sta``: ``fxt_jax.model.baselines``) are
all positive (kb may also be 0, its conditional-integration setting) and map through exp(z);
their keys are those of the parameter set's ``gains`` (``kp``, ``w_c``, ``k1``, ...), and
with no keys named the tuner tunes every gain of the controller but ``kb``.

Observer damping follows delta (``keep_damping_ratio``, default on): when delta is tuned and
observer_damping is not, k_i = k_i0 sqrt(delta_i / delta_i0), so the damping ratio
zeta_i = k_i / (2 sqrt(delta_i)) of the observer error e'' + k_i e' + delta_i e = Psi_i' stays
where the starting set had it (critical, zeta = 1, for the ``-damped`` presets; k = 0, the
paper's undamped observer, stays 0). Without it a larger delta only makes the observer ring:
its decay rate is capped at k_i / 2 however large delta gets, and the tuned worst case stalls
there (measured: 2.62 s with a fixed k = 2 sqrt 2, see the README). The damping is this
package's deviation from the paper (docs/paper-notes.md), so coupling it to delta adds no free
parameter; ``TuneConfig.keep_damping_ratio = False`` (``--free-damping``) turns the coupling off.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.errors import InputError
from fxt_jax.model.registry import BASELINES, get_controller

TUNABLE = ("psi", "ell", "b", "delta", "observer_damping", "beta", "gamma", "mu", "kappa")
PAPER_TUNE = ("psi", "ell", "b", "delta")  # the four the paper's design discussion names
# the paper's laws' defaults: the paper's four and the keys that measurably help (docs/tuning.md)
DEFAULT_TUNE = ("psi", "ell", "b", "delta", "gamma", "mu", "beta", "kappa")
NAMED_TUNES = {"paper": PAPER_TUNE, "default": DEFAULT_TUNE, "all": TUNABLE}
# every baseline gain of orders 1..8, for a first check before the plant is known
GAIN_KEYS = tuple(
    dict.fromkeys(g.key for c in BASELINES for n in range(1, 9) for g in get_controller(c).gains(n))
)
_POSITIVE = ("psi", "ell", "mu", "delta", "gamma", "observer_damping", "kappa")
_FLOOR = 1e-3  # a zero observer_damping has no logarithm; it starts from this instead
Z_CLIP = 30.0  # |z| bound for b and beta (module docstring)


def check_names(names) -> tuple | None:
    """Validate a list of tunable keys (None: the controller's defaults); returns a tuple. A
    name of :data:`NAMED_TUNES` (``paper``: psi, ell, b, delta) stands for its keys."""
    if names is None:
        return None
    given = ",".join(names)
    names = tuple(k for name in names for k in NAMED_TUNES.get(name, (name,)))
    unknown = [k for k in names if k not in TUNABLE + GAIN_KEYS]
    if unknown or not names:
        raise InputError(
            "TuneConfig.tune",
            given,
            f"{', '.join(unknown) or 'nothing'}: choose from {', '.join(NAMED_TUNES)} (named "
            f"sets), {', '.join(TUNABLE)} (the paper's laws) or a baseline's gains "
            f"({', '.join(GAIN_KEYS)})",
        )
    repeated = sorted({k for k in names if names.count(k) > 1})
    if repeated:
        named = " (a named set included)" if any(k in NAMED_TUNES for k in given.split(",")) else ""
        raise InputError("TuneConfig.tune", given, f"{', '.join(repeated)} named twice{named}")
    return names


def keys_for(params, names) -> tuple:
    """The keys to tune of ``params``: ``names`` checked against its controller, or its
    controller's defaults when ``names`` is None."""
    controller = get_controller(params.controller)
    if controller.paper:
        allowed, default = TUNABLE, DEFAULT_TUNE
    else:
        allowed = tuple(g.key for g in controller.gains(params.n))
        default = controller.default_tune(params.n)
    if names is None:
        return default
    wrong = [k for k in names if k not in allowed]
    if wrong:
        raise InputError(
            "TuneConfig.tune",
            ",".join(names),
            f"{', '.join(wrong)} {'is not a key' if len(wrong) == 1 else 'are not keys'} of "
            f"the {controller.name} controller; "
            f"choose from {', '.join(allowed)}",
        )
    return tuple(names)


def value_of(params, key):
    """The current value of tunable ``key`` (a baseline's gain or a field of the set)."""
    return params.gains[key] if key in params.gains else getattr(params, key)


def to_unconstrained(params, names) -> dict:
    """z for each tunable key of ``params`` (float64 numpy arrays)."""
    z = {}
    n = params.n
    for k in names:
        v = np.asarray(value_of(params, k), np.float64)
        if k in _POSITIVE or k in params.gains:
            z[k] = np.log(np.maximum(v, _FLOOR))
        elif k == "beta":
            z[k] = np.log(v - 1.0)
        elif k == "b":
            s = -v * n  # in (0, 1)
            z[k] = np.log(s) - np.log1p(-s)
    return z


def from_unconstrained(params, z: dict, keep_damping_ratio: bool = True):
    """``params`` with each key in ``z`` replaced by its constrained value (differentiable);
    with ``keep_damping_ratio`` the observer damping follows a tuned delta (module docstring)."""
    n = params.n
    changes = {}
    for k, zk in z.items():
        if k in _POSITIVE or k in params.gains:
            changes[k] = jnp.exp(zk)
        elif k == "beta":
            changes[k] = 1.0 + jnp.exp(jnp.clip(zk, -Z_CLIP, Z_CLIP))
        elif k == "b":
            changes[k] = -jax.nn.sigmoid(jnp.clip(zk, -Z_CLIP, Z_CLIP)) / n
    return assign(params, changes, keep_damping_ratio)


def assign(params, values: dict, keep_damping_ratio: bool = True):
    """``params`` with tunable keys set to ``values`` (constrained scale); with
    ``keep_damping_ratio`` the observer damping follows a changed delta (module docstring)."""
    changes = {k: v for k, v in values.items() if k not in params.gains}
    gains = {k: v for k, v in values.items() if k in params.gains}
    if keep_damping_ratio and "delta" in changes and "observer_damping" not in changes:
        changes["observer_damping"] = params.observer_damping * jnp.sqrt(
            changes["delta"] / params.delta
        )
    if gains:
        changes["gains"] = {**params.gains, **gains}
    return params.replace(**changes)
