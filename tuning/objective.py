"""The tuning objective: a smooth surrogate of settling time plus weighted control effort.

Per initial state, :func:`fxt_jax.sim.metrics.surrogate_cost` of the scan's soft
accumulators (the falsifier ascends the same cost):

    J = S + w_e * effort + w_u * peak_soft + (t1 - alive_soft)

Aggregated over the batch by the mean, a soft worst case (temperature * log mean exp(J /
temperature)) or CVaR (mean of the worst ``alpha`` fraction).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from fxt_jax.errors import choice, finite_number, require
from fxt_jax.params.paramset import for_sample
from fxt_jax.sim.engine import CHECKPOINTS, rollout
from fxt_jax.sim.metrics import SoftSettings, surrogate_cost
from fxt_jax.sim.options import SimOptions
from tuning.space import from_unconstrained

AGGREGATES = ("auto", "mean", "softmax", "cvar")
# the ``auto`` effort weight of the paper's laws on the nominal plant (the default run:
# median effort 54.8 at a worst settling time of 2.02 s, against 84.1 at 1.75 s with 6e-3)
# and under ranged draws; and of a baseline, whatever the world: tuned for speed as an
# engineer tunes it, so that it is no worse than its textbook grid (under robust-arm, PID at
# 6e-3 kept p95 1.82 s at effort 144 where the grid's best gives 1.53 s at 229; at 1e-3 it
# gives 1.50 s at 234, ADRC and super-twisting beat their grids at both weights)
EFFORT_WEIGHTS = {"nominal": 1e-2, "ranged": 6e-3, "baseline": 1e-3}


def auto_effort_weight(paper: bool, ranged: bool) -> float:
    """The ``auto`` effort weight (:data:`EFFORT_WEIGHTS`) of the paper's laws (``paper``)
    or a baseline, under a scenario with ranged knobs (``ranged``) or not."""
    if not paper:
        return EFFORT_WEIGHTS["baseline"]
    return EFFORT_WEIGHTS["ranged" if ranged else "nominal"]


@dataclasses.dataclass(frozen=True)
class Objective:
    """What the tuner minimises (validated on construction).

    Attributes:
      sim: horizon, step, band, integrator and dtype of the training rollouts.
      effort_weight: w_e >= 0, weight of the effort integral, or ``auto``:
        :data:`EFFORT_WEIGHTS` ``["ranged"]`` under a scenario with ranged knobs (the worst
        draws need their effort to settle at all; measured: the fixed-time law under
        robust-arm from the defaults settles 400 / 400 held-out draws at 6e-3 and 305 / 400
        at 1e-2), ``["nominal"]`` otherwise, and ``["baseline"]`` for a baseline
        (:func:`auto_effort_weight`; ``TuneConfig`` resolves it; outside one,
        :attr:`w_effort` is the nominal weight).
      peak_weight: w_u >= 0, weight of the soft peak |u|.
      distance_weight: w_d >= 0, weight of the mean log-distance to the band
        (:func:`fxt_jax.sim.metrics.surrogate_cost`): the direction from a start that settles
        nothing; 0 is the settling surrogate alone.
      aggregate: ``mean``, ``softmax`` (soft worst case), ``cvar``, or ``auto``: ``cvar``
        under a scenario with ranged knobs (the rare hard draws decide whether a set holds
        up; measured: PID under robust-arm settles 394 / 400 held-out draws tuned on the
        mean, 397 / 400 on CVaR), ``mean`` otherwise (``TuneConfig`` resolves it).
      temperature: > 0, of the soft worst case, in seconds of cost.
      cvar_alpha: in (0, 1], the fraction of worst samples CVaR averages.
      soft: softness of the surrogates (``metrics.SoftSettings``).
      checkpoint: rematerialisation in the backward pass (``simulation.CHECKPOINTS``).
    """

    sim: SimOptions = SimOptions(t1=4.0, dt=2e-3, integrator="rk4")
    effort_weight: float | str = "auto"
    peak_weight: float = 0.0
    distance_weight: float = 0.1
    aggregate: str = "auto"
    temperature: float = 0.25
    cvar_alpha: float = 0.2
    soft: SoftSettings = SoftSettings()
    checkpoint: str = "step"

    def __post_init__(self):
        if self.effort_weight != "auto":
            w = finite_number("Objective.effort_weight", self.effort_weight)
            require(w >= 0, "Objective.effort_weight", w, "must be >= 0 (or auto)")
            object.__setattr__(self, "effort_weight", w)
        for name in (
            "peak_weight",
            "distance_weight",
            "temperature",
            "cvar_alpha",
        ):
            object.__setattr__(self, name, finite_number(f"Objective.{name}", getattr(self, name)))
        require(self.peak_weight >= 0, "Objective.peak_weight", self.peak_weight, "must be >= 0")
        require(
            self.distance_weight >= 0,
            "Objective.distance_weight",
            self.distance_weight,
            "must be >= 0",
        )
        require(self.temperature > 0, "Objective.temperature", self.temperature, "must be > 0")
        require(
            0 < self.cvar_alpha <= 1, "Objective.cvar_alpha", self.cvar_alpha, "must be in (0, 1]"
        )
        choice("Objective.aggregate", self.aggregate, AGGREGATES)
        choice("Objective.checkpoint", self.checkpoint, CHECKPOINTS)

    def replace(self, **changes) -> Objective:
        return dataclasses.replace(self, **changes)

    @property
    def w_effort(self) -> float:
        """The effort weight as a number (``auto`` unresolved: the nominal weight)."""
        return EFFORT_WEIGHTS["nominal"] if self.effort_weight == "auto" else self.effort_weight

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
            p = for_sample(params, x0, v)
            return rollout(
                p, obj.sim, soft=obj.soft, checkpoint=obj.checkpoint, scenario=spec, world=w
            )

        result = jax.vmap(one)(x0s, values, worlds)
    summary, soft = result.summary, result.soft
    cost = surrogate_cost(
        summary,
        soft,
        t1,
        dt,
        obj.w_effort,
        obj.peak_weight,
        obj.soft,
        distance_weight=obj.distance_weight,
        eps=obj.sim.eps,
    )
    return cost, summary, soft


def aggregate(costs, obj: Objective):
    """Mean, soft worst case, or CVaR of the per-sample costs, over the last axis (``auto``
    outside a ``TuneConfig``, which knows no scenario, is the mean)."""
    n = costs.shape[-1]
    if obj.aggregate in ("mean", "auto"):
        return jnp.mean(costs, axis=-1)
    if obj.aggregate == "softmax":
        return obj.temperature * (jax.nn.logsumexp(costs / obj.temperature, axis=-1) - jnp.log(n))
    k = max(1, int(round(obj.cvar_alpha * n)))
    return jnp.mean(jax.lax.top_k(costs, k)[0], axis=-1)


def loss(z, base, x0s, obj: Objective, keep_damping_ratio: bool = True, world=None):
    """The scalar to minimise and auxiliary diagnostics, as a function of the unconstrained z
    (``tuning.space.from_unconstrained``); ``world`` as in :func:`per_sample`."""
    costs, summary, soft = per_sample(
        from_unconstrained(base, z, keep_damping_ratio), x0s, obj, world
    )
    return aggregate(costs, obj), (summary, soft)
