"""The tuning objective: a smooth surrogate of settling time plus weighted control effort.

Per initial state (from the scan's soft accumulators, ``fxt_jax.metrics.soft_accumulate``):

    J = S + w_e * effort + w_u * peak_soft + (t1 - alive_soft)

* S: the soft last exceedance of the eps band plus dt (exactly the settling time when the
  band indicator is hard), or t1 for a diverged sample.
* effort: integral of u^2 (0 for a diverged sample: its blow-up would swamp the batch).
* peak_soft: log-sum-exp soft maximum of |u| (only with w_u > 0).
* alive_soft: the soft time before the state (max |x_i|, chi_hat) grows past
  ``alive_level``; t1 - alive_soft is about 0 for a healthy sample and is the finite,
  differentiable penalty that tells a diverging sample to grow more slowly.

Aggregated over the batch by the mean, a soft worst case (temperature * log mean exp(J /
temperature)) or CVaR (mean of the worst ``alpha`` fraction).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from fxt_jax.metrics import DIVERGED, SoftSettings
from fxt_jax.simulation import DEFAULT_BLOWUP, n_steps_for, rollout

AGGREGATES = ("mean", "softmax", "cvar")


class Objective(NamedTuple):
    """What the tuner minimises; static fields are Python values."""

    t1: float = 4.0
    dt: float = 2e-3
    integrator: str = "rk4"
    eps: float = 0.02
    effort_weight: float = 1e-3
    peak_weight: float = 0.0
    aggregate: str = "mean"
    temperature: float = 0.5
    cvar_alpha: float = 0.2
    soft: SoftSettings = SoftSettings()
    checkpoint: str = "step"  # rematerialisation in the backward pass (simulation.CHECKPOINTS)

    def describe(self) -> dict:
        d = self._asdict()
        d["soft"] = self.soft._asdict()
        return d


def per_sample(params, x0s, obj: Objective, dtype=jnp.float64):
    """(J (B,), exact summaries, soft accumulators) for a batch of initial states."""
    n_steps = n_steps_for(obj.t1, obj.dt)

    def one(x0):
        return rollout(params.replace(x0=x0), obj.dt, 0.0, obj.eps, DEFAULT_BLOWUP, obj.soft, n_steps=n_steps,
                       integrator=obj.integrator, save=False, dtype=dtype, checkpoint=obj.checkpoint)

    summary, soft = jax.vmap(one)(x0s)
    diverged = summary.status == DIVERGED
    settle = jnp.where(diverged, obj.t1, soft.last_outside + obj.dt)
    effort = jnp.where(diverged, 0.0, summary.effort)
    cost = settle + obj.effort_weight * effort + (obj.t1 - soft.alive_time)
    if obj.peak_weight:
        cost = cost + obj.peak_weight * soft.log_peak_u / obj.soft.u_temperature
    return cost, summary, soft


def aggregate(costs, obj: Objective):
    """Mean, soft worst case, or CVaR of the per-sample costs."""
    if obj.aggregate == "mean":
        return jnp.mean(costs)
    if obj.aggregate == "softmax":
        return obj.temperature * (jax.nn.logsumexp(costs / obj.temperature) - jnp.log(costs.shape[0]))
    if obj.aggregate == "cvar":
        k = max(1, int(round(obj.cvar_alpha * costs.shape[0])))
        return jnp.mean(jax.lax.top_k(costs, k)[0])
    raise ValueError(f"aggregate = {obj.aggregate!r}: choose one of {AGGREGATES}")


def loss(z, base, x0s, obj: Objective, dtype=jnp.float64, keep_damping_ratio: bool = True):
    """The scalar to minimise and auxiliary diagnostics, as a function of the unconstrained z
    (``tuning.space.from_unconstrained``)."""
    from tuning.space import from_unconstrained

    costs, summary, soft = per_sample(from_unconstrained(base, z, keep_damping_ratio), x0s, obj, dtype)
    return aggregate(costs, obj), (summary, soft)
