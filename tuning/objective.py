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

import dataclasses

import jax
import jax.numpy as jnp

from fxt_jax.errors import choice, finite_number, require
from fxt_jax.metrics import SoftSettings, Status
from fxt_jax.options import SimOptions
from fxt_jax.simulation import CHECKPOINTS, rollout
from tuning.space import from_unconstrained

AGGREGATES = ("mean", "softmax", "cvar")


@dataclasses.dataclass(frozen=True)
class Objective:
    """What the tuner minimises (validated on construction).

    Attributes:
      sim: horizon, step, band, integrator and dtype of the training rollouts.
      effort_weight: w_e >= 0, weight of the effort integral.
      peak_weight: w_u >= 0, weight of the soft peak |u|.
      aggregate: ``mean``, ``softmax`` (soft worst case) or ``cvar``.
      temperature: > 0, of the soft worst case, in seconds of cost.
      cvar_alpha: in (0, 1], the fraction of worst samples CVaR averages.
      soft: softness of the surrogates (``metrics.SoftSettings``).
      checkpoint: rematerialisation in the backward pass (``simulation.CHECKPOINTS``).
    """

    sim: SimOptions = SimOptions(t1=4.0, dt=2e-3)
    effort_weight: float = 1e-3
    peak_weight: float = 0.0
    aggregate: str = "mean"
    temperature: float = 0.25
    cvar_alpha: float = 0.2
    soft: SoftSettings = SoftSettings()
    checkpoint: str = "step"

    def __post_init__(self):
        for name in ("effort_weight", "peak_weight", "temperature", "cvar_alpha"):
            object.__setattr__(self, name, finite_number(f"Objective.{name}", getattr(self, name)))
        require(
            self.effort_weight >= 0, "Objective.effort_weight", self.effort_weight, "must be >= 0"
        )
        require(self.peak_weight >= 0, "Objective.peak_weight", self.peak_weight, "must be >= 0")
        require(self.temperature > 0, "Objective.temperature", self.temperature, "must be > 0")
        require(
            0 < self.cvar_alpha <= 1, "Objective.cvar_alpha", self.cvar_alpha, "must be in (0, 1]"
        )
        choice("Objective.aggregate", self.aggregate, AGGREGATES)
        choice("Objective.checkpoint", self.checkpoint, CHECKPOINTS)

    def replace(self, **changes) -> Objective:
        return dataclasses.replace(self, **changes)

    def describe(self) -> dict:
        """JSON-ready fields (for provenance)."""
        return {
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)},
            "sim": self.sim.as_dict(),
            "soft": self.soft._asdict(),
        }


def per_sample(params, x0s, obj: Objective, world=None):
    """(J (B,), exact summaries, soft accumulators) for a batch of initial states.

    ``world`` (optional) is the batch's scenario: ``(spec, {constant: (B,) values}, World
    with a leading axis B)``, one draw per initial state (domain randomisation).
    """
    t1, dt = obj.sim.t1, obj.sim.dt
    if world is None:
        result = jax.vmap(
            lambda x0: rollout(
                params.replace(x0=x0), obj.sim, soft=obj.soft, checkpoint=obj.checkpoint
            )
        )(x0s)
    else:
        spec, values, worlds = world

        def one(x0, v, w):
            constants = {**params.plant_constants, **v}
            p = params.replace(x0=x0, plant_constants=constants)
            return rollout(
                p, obj.sim, soft=obj.soft, checkpoint=obj.checkpoint, scenario=spec, world=w
            )

        result = jax.vmap(one)(x0s, values, worlds)
    summary, soft = result.summary, result.soft
    diverged = summary.status == int(Status.DIVERGED)
    settle = jnp.where(diverged, t1, soft.last_outside + dt)
    effort = jnp.where(diverged, 0.0, summary.effort)
    cost = settle + obj.effort_weight * effort + (t1 - soft.alive_time)
    if obj.peak_weight:
        cost = cost + obj.peak_weight * soft.log_peak_u / obj.soft.u_temperature
    return cost, summary, soft


def aggregate(costs, obj: Objective):
    """Mean, soft worst case, or CVaR of the per-sample costs."""
    if obj.aggregate == "mean":
        return jnp.mean(costs)
    if obj.aggregate == "softmax":
        return obj.temperature * (
            jax.nn.logsumexp(costs / obj.temperature) - jnp.log(costs.shape[0])
        )
    k = max(1, int(round(obj.cvar_alpha * costs.shape[0])))
    return jnp.mean(jax.lax.top_k(costs, k)[0])


def loss(z, base, x0s, obj: Objective, keep_damping_ratio: bool = True, world=None):
    """The scalar to minimise and auxiliary diagnostics, as a function of the unconstrained z
    (``tuning.space.from_unconstrained``); ``world`` as in :func:`per_sample`."""
    costs, summary, soft = per_sample(
        from_unconstrained(base, z, keep_damping_ratio), x0s, obj, world
    )
    return aggregate(costs, obj), (summary, soft)
