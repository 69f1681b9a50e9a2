"""Everything that defines a tuning run: :class:`TuneConfig` (validated on construction)."""

from __future__ import annotations

import dataclasses

import numpy as np

from fxt_jax.analysis.initial_states import Sampling, check_below_blowup
from fxt_jax.errors import InputError, choice, finite_number, require, whole_number
from fxt_jax.model.registry import BASELINES, get_controller
from fxt_jax.sim.options import ANALYSIS_OPTIONS, SimOptions
from fxt_jax.sim.scenario import ScenarioSpec
from tuning.gradient import GRADIENT_MODES
from tuning.objective import Objective, auto_effort_weight
from tuning.space import check_names, keys_for


def free_damping_rule(baseline: str | None = None) -> str:
    """Why a free observer damping (``keep_damping_ratio=False``, ``--free-damping``) is a
    no-op: it concerns the paper's laws, and only while delta is tuned (the damping follows
    delta otherwise); ``baseline`` names the baseline a set is."""
    why = (
        f"this set is {baseline}, whose gains have no delta"
        if baseline
        else "delta is not among the tuned keys"
    )
    return f"applies only to the paper's laws with delta tuned ({why})"


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Everything that defines a tuning run (and goes into provenance); validated on construction.

    Attributes:
      tune: keys to tune (``tuning.space.TUNABLE`` for the paper's laws, a baseline's gains);
        None: the controller's defaults (``tuning.space.keys_for``).
      sampling: where training and held-out initial states come from.
      n: initial states per step (>= 1).
      steps: optimiser steps (>= 1).
      lr: Adam learning rate on the unconstrained scale (> 0).
      clip: global-norm gradient clip (> 0).
      seed: seed of the batches and the held-out set (>= 0).
      fresh_batch: a fresh batch each step (else one fixed batch).
      patience: early stop after this many steps without improvement (>= 1).
      holdout_n: held-out initial states for the exact before/after check (>= 1), drawn
        from a box or ball; from a file the check runs on its rows (``tuning.tuner.held_out``).
      holdout: horizon and step of the held-out check.
      objective: what is minimised (``tuning.objective.Objective``).
      keep_damping_ratio: observer damping follows delta (``tuning.space``).
      adversarial: this many extra states per batch that the falsifier moves: each step they
        take one normalised gradient-ascent step on the cost (from the same backward pass),
        projected onto the sampling region, so the batch keeps the current worst cases (a
        min-max); 0 turns it off.
      scenario: train under this world (docs/scenarios.md): a fresh draw for every batch
        sample at every step (domain randomisation); the held-out check then reports the
        nominal plant and fresh scenario draws side by side.
      curriculum: grow a wide box and ramp a ranged scenario in stages, the training horizon
        following the settling time (``tuning.curriculum``); False tunes in one run.
      population: candidates of the global phase (``tuning.global_phase``) scored on the
        first training batch before gradient descent, the start among them; 0 or 1 skips it
        (gradient descent from the start itself).
      selection: candidates of the selection phase (``tuning.selection``): the gradient
        phase's best step, its last step, the start and perturbations of the best, ranked on
        a validation batch of their own by the exact metric; 0 or 1 skips it.
      gradient: ``"forward"`` (one tangent per tuned scalar), ``"reverse"`` (one backward
        pass through the checkpointed scan) or ``"auto"``: forward when at most
        ``FORWARD_MAX_SCALARS`` scalars are tuned and ``adversarial`` is 0, else reverse.
    """

    tune: tuple | None = None
    sampling: Sampling = Sampling("box", 3.0)
    n: int = 48
    steps: int = 150
    lr: float = 0.05
    clip: float = 1.0
    seed: int = 0
    fresh_batch: bool = True
    patience: int = 40
    holdout_n: int = 400
    holdout: SimOptions = ANALYSIS_OPTIONS
    objective: Objective = Objective()
    keep_damping_ratio: bool = True
    scenario: ScenarioSpec | None = None
    adversarial: int = 0
    gradient: str = "auto"
    population: int = 64
    curriculum: bool = True
    selection: int = 16

    def __post_init__(self):
        object.__setattr__(self, "tune", check_names(self.tune))
        whole_number("TuneConfig.n", self.n, 1, 100_000)
        whole_number("TuneConfig.steps", self.steps, 1, 1_000_000)
        whole_number("TuneConfig.seed", self.seed, 0, 2**63 - 1)
        whole_number("TuneConfig.patience", self.patience, 1)
        whole_number("TuneConfig.holdout_n", self.holdout_n, 1, 1_000_000)
        whole_number("TuneConfig.adversarial", self.adversarial, 0, 100_000)
        whole_number("TuneConfig.population", self.population, 0, 100_000)
        whole_number("TuneConfig.selection", self.selection, 0, 100_000)
        check_below_blowup(self.sampling, self.objective.sim.blowup)
        require(
            not self.adversarial or self.sampling.kind in ("box", "ball"),
            "TuneConfig.adversarial",
            self.adversarial,
            "needs a box or ball to move the states in (not a file)",
        )
        choice("TuneConfig.gradient", self.gradient, GRADIENT_MODES)
        require(
            not (self.adversarial and self.gradient == "forward"),
            "TuneConfig.gradient",
            self.gradient,
            "adversarial states need the gradient with respect to every state: use reverse or auto",
        )
        for name in ("lr", "clip"):
            value = finite_number(f"TuneConfig.{name}", getattr(self, name))
            require(value > 0, f"TuneConfig.{name}", value, "must be > 0")
            object.__setattr__(self, name, value)

    def replace(self, **changes) -> TuneConfig:
        return dataclasses.replace(self, **changes)

    def resolved(self, base) -> TuneConfig:
        """This config with its choices made for start ``base``: the keys to tune (the
        controller's defaults when None, ``tuning.space.keys_for``), the ``auto``
        aggregate (CVaR under a scenario with ranged knobs, else the mean) and the ``auto``
        effort weight (``tuning.objective.auto_effort_weight``)."""
        objective = self.objective
        ranged = self.scenario is not None and self.scenario.ranged
        if objective.aggregate == "auto":
            objective = objective.replace(aggregate="cvar" if ranged else "mean")
        if objective.effort_weight == "auto":
            paper = get_controller(base.controller).paper
            objective = objective.replace(effort_weight=auto_effort_weight(paper, ranged))
        tune = keys_for(base, self.tune)
        acting = self.scenario is not None and self.scenario.limited and self.scenario.anti_windup
        require(
            "kb" not in tune or acting,
            "TuneConfig.tune",
            ",".join(tune),
            "kb (back-calculation) acts only with an actuator limit and anti-windup: its "
            "gradient would be 0 (give --u-max or a --scenario with one)",
        )
        if not self.keep_damping_ratio:
            why = None
            if "delta" not in tune:
                why = free_damping_rule(base.controller if base.controller in BASELINES else None)
            elif "observer_damping" in tune:
                why = "a no-op: observer_damping is tuned itself, so it follows nothing"
            elif not np.any(np.asarray(base.observer_damping)):
                why = (
                    "a no-op: this set's observer is undamped (observer_damping = 0), and 0 stays 0"
                )
            if why:
                raise InputError("TuneConfig.keep_damping_ratio", False, why)
        return self.replace(tune=tune, objective=objective)

    def record(self) -> dict:
        """JSON-ready fields (provenance; also what a checkpoint must match to be resumed)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return d | {
            "tune": None if self.tune is None else list(self.tune),
            "sampling": dataclasses.asdict(self.sampling),
            "holdout": self.holdout.as_dict(),
            "objective": self.objective.describe(),
            "scenario": None if self.scenario is None else self.scenario.as_dict(),
        }
