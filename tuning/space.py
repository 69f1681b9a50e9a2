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

TUNABLE = ("psi", "ell", "b", "delta", "observer_damping", "beta", "gamma", "mu", "kappa")
DEFAULT_TUNE = ("psi", "ell", "b", "delta")
_POSITIVE = ("psi", "ell", "mu", "delta", "gamma", "observer_damping", "kappa")
_FLOOR = 1e-3  # a zero observer_damping has no logarithm; it starts from this instead
Z_CLIP = 30.0  # |z| bound for b and beta (module docstring)


def check_names(names) -> tuple:
    """Validate a list of tunable keys; returns it as a tuple."""
    names = tuple(names)
    unknown = [k for k in names if k not in TUNABLE]
    if unknown or not names:
        raise InputError("TuneConfig.tune", ",".join(names), f"choose from {', '.join(TUNABLE)}")
    if len(set(names)) != len(names):
        raise InputError("TuneConfig.tune", ",".join(names), "a key is repeated")
    return names


def to_unconstrained(params, names) -> dict:
    """z for each tunable key of ``params`` (float64 numpy arrays)."""
    z = {}
    n = params.n
    for k in names:
        v = np.asarray(getattr(params, k), np.float64)
        if k in _POSITIVE:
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
        if k in _POSITIVE:
            changes[k] = jnp.exp(zk)
        elif k == "beta":
            changes[k] = 1.0 + jnp.exp(jnp.clip(zk, -Z_CLIP, Z_CLIP))
        elif k == "b":
            changes[k] = -jax.nn.sigmoid(jnp.clip(zk, -Z_CLIP, Z_CLIP)) / n
    return assign(params, changes, keep_damping_ratio)


def assign(params, values: dict, keep_damping_ratio: bool = True):
    """``params`` with tunable keys set to ``values`` (constrained scale); with
    ``keep_damping_ratio`` the observer damping follows a changed delta (module docstring)."""
    changes = dict(values)
    if keep_damping_ratio and "delta" in changes and "observer_damping" not in changes:
        changes["observer_damping"] = params.observer_damping * jnp.sqrt(
            changes["delta"] / params.delta
        )
    return params.replace(**changes)
