"""The optax loop: gradients of the smooth objective through the scan.

``tune`` is the library call behind ``fxt tune``. Each step draws a fresh batch of initial
states (or reuses a fixed one), takes one Adam step (with global-norm clipping) on the
unconstrained parameters of ``tuning.space``, prints one line of progress, and writes a
checkpoint so that an interrupted run resumes where it stopped. The gradient is taken in
forward or reverse mode (``tuning.gradient``).
"""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import PartitionSpec

from fxt_jax.analysis.batch import run_batch
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states
from fxt_jax.analysis.statistics import settled_statistics
from fxt_jax.errors import choice, finite_number, require, whole_number
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim.engine import plan_for
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import ANALYSIS_OPTIONS, SimOptions
from fxt_jax.sim.resources import gradient_bytes, require_memory
from fxt_jax.sim.scenario import ScenarioSpec, batch_inputs, draw, worlds
from tuning.checkpoint import fingerprint as _fingerprint
from tuning.checkpoint import load as _load_checkpoint
from tuning.checkpoint import save as _save_checkpoint
from tuning.gradient import (
    GRADIENT_MODES,
    batch_mesh,
    gradient_mode,
    placed,
    scalar_count,
    value_and_gradient,
)
from tuning.objective import Objective, loss
from tuning.space import DEFAULT_TUNE, check_names, from_unconstrained, to_unconstrained


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Everything that defines a tuning run (and goes into provenance); validated on construction.

    Attributes:
      tune: keys to tune (``tuning.space.TUNABLE``).
      sampling: where training and held-out initial states come from.
      n: initial states per step (>= 1).
      steps: optimiser steps (>= 1).
      lr: Adam learning rate on the unconstrained scale (> 0).
      clip: global-norm gradient clip (> 0).
      seed: seed of the batches and the held-out set (>= 0).
      fresh_batch: a fresh batch each step (else one fixed batch).
      patience: early stop after this many steps without improvement (>= 1).
      holdout_n: held-out initial states for the exact before/after check (>= 1).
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
      gradient: ``"forward"`` (one tangent per tuned scalar), ``"reverse"`` (one backward
        pass through the checkpointed scan) or ``"auto"``: forward when at most
        ``FORWARD_MAX_SCALARS`` scalars are tuned and ``adversarial`` is 0, else reverse.
    """

    tune: tuple = DEFAULT_TUNE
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

    def __post_init__(self):
        object.__setattr__(self, "tune", check_names(self.tune))
        whole_number("TuneConfig.n", self.n, 1, 100_000)
        whole_number("TuneConfig.steps", self.steps, 1, 1_000_000)
        whole_number("TuneConfig.seed", self.seed, 0, 2**63 - 1)
        whole_number("TuneConfig.patience", self.patience, 1)
        whole_number("TuneConfig.holdout_n", self.holdout_n, 1, 1_000_000)
        whole_number("TuneConfig.adversarial", self.adversarial, 0, 100_000)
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

    def record(self) -> dict:
        """JSON-ready fields (provenance; also what a checkpoint must match to be resumed)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return d | {
            "tune": list(self.tune),
            "sampling": dataclasses.asdict(self.sampling),
            "holdout": self.holdout.as_dict(),
            "objective": self.objective.describe(),
            "scenario": None if self.scenario is None else self.scenario.as_dict(),
        }


def exact_metrics(res) -> dict:
    """Exact (non-smooth) held-out metrics of a :class:`~fxt_jax.analysis.batch.BatchResult`:
    counts by status and settled-only statistics
    (:class:`~fxt_jax.analysis.statistics.Statistics`)."""
    return settled_statistics(res.summary).to_dict()


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` returns.

    Attributes:
      params: the best parameter set (float64 numpy leaves).
      history: one dict per optimiser step (loss, gradient norm, exact batch statistics).
      before, after: exact held-out metrics (:func:`exact_metrics`) of the start and of the
        tuned set on the nominal plant; before_scenario, after_scenario the same under fresh
        scenario draws (None without a scenario).
      holdout: the held-out initial states, shape (N, n).
      holdout_results: {label: BatchResult} of the held-out runs (for the figure).
      best_step: the step whose parameters were kept (0-based).
      config: the TuneConfig as recorded in provenance.
      gradient_mode: ``forward`` or ``reverse``, as used.
    """

    params: object
    history: list
    before: dict
    after: dict
    holdout: np.ndarray
    holdout_results: dict
    best_step: int
    config: dict
    gradient_mode: str
    before_scenario: dict | None = None
    after_scenario: dict | None = None


def _batch(cfg: TuneConfig, n_states: int, step: int) -> np.ndarray:
    seed = [cfg.seed, step if cfg.fresh_batch else 0]
    return sample_initial_states(
        cfg.sampling, n_states, cfg.n, int(np.random.SeedSequence(seed).generate_state(1)[0])
    )


ADVERSARY_STEP = 0.05  # of the region's size r1, per tuning step


def _ascend_states(states, grad_x, sampling: Sampling):
    """One normalised ascent step of each adversarial state, projected onto the region."""
    from fxt_jax.search.falsify import project

    norm = np.linalg.norm(grad_x, axis=1, keepdims=True)
    step = (
        np.where(norm > 0, grad_x / np.where(norm > 0, norm, 1.0), 0.0)
        * ADVERSARY_STEP
        * sampling.r1
    )
    return np.asarray(project(jnp.asarray(states + step), sampling))


def _step_record(step, value, gnorm, summary, soft, dt, seconds) -> dict:
    stats = settled_statistics(summary)
    settled = np.asarray(summary.status) == Status.SETTLED
    surrogate = np.asarray(soft.last_outside)[settled] + dt
    return {
        "step": step,
        "loss": value,
        "grad_norm": gnorm,
        "surrogate_settling_mean": float(surrogate.mean()) if surrogate.size else None,
        "exact_settling_max": stats.worst_settling_time,
        "exact_settling_mean": stats.mean_settling_time,
        "effort_median": stats.median_effort,
        "settled": stats.settled,
        "diverged": stats.diverged,
        "seconds": seconds,
    }


def _progress_line(record, steps, batch) -> str:
    fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
    return (
        f"step {record['step'] + 1:4d}/{steps}  loss {record['loss']:8.4f}  settle surrogate "
        f"{fmt(record['surrogate_settling_mean'], '.3f')} exact mean "
        f"{fmt(record['exact_settling_mean'], '.3f')} "
        f"max {fmt(record['exact_settling_max'], '.3f')}  effort med "
        f"{fmt(record['effort_median'], '.1f')}  "
        f"settled {record['settled']}/{batch} div {record['diverged']}  |g| "
        f"{record['grad_norm']:.3g}  "
        f"{record['seconds']:.2f}s"
    )


def tune(
    base,
    cfg: TuneConfig = TuneConfig(),
    *,
    checkpoint_path: str | None = None,
    resume: bool = False,
    progress=print,
) -> TuneResult:
    """Tune ``cfg.tune`` of ``base`` with Adam; returns the best parameter set and a record.

    With ``checkpoint_path`` every step's complete loop state is written there; with
    ``resume`` a checkpoint written for the same ``base`` and ``cfg`` is continued (a
    different one is refused), giving the numbers of an uninterrupted run.

    Returns:
      :class:`TuneResult`.
    """
    obj = cfg.objective
    dtype = jnp.dtype(obj.sim.resolved_dtype)
    z = {k: jnp.asarray(v) for k, v in to_unconstrained(base, cfg.tune).items()}
    mode = gradient_mode(cfg, z)
    if mode == "reverse":
        require_memory(
            gradient_bytes(cfg.n + cfg.adversarial, obj.sim.n_steps, base.n),
            "TuneConfig.n",
            cfg.n,
            "a smaller batch, a shorter training horizon, a larger dt"
            + ("" if cfg.adversarial else " or --gradient forward (nothing stored per step)"),
        )
    else:  # nothing is stored for a backward pass
        obj = obj.replace(checkpoint="none")
    mesh = batch_mesh(cfg.n + cfg.adversarial)
    z = placed(z, mesh)
    optimiser = optax.chain(optax.clip_by_global_norm(cfg.clip), optax.adam(cfg.lr))
    opt_state = placed(optimiser.init(z), mesh)
    history, start, stale = [], 0, 0
    best = {"loss": float("inf"), "step": -1, "z": z}
    fingerprint = _fingerprint(base, cfg)
    if resume and checkpoint_path and os.path.exists(checkpoint_path):
        start, z, opt_state, history, best, stale = _load_checkpoint(
            checkpoint_path, fingerprint, z, opt_state
        )
        z, opt_state = placed((z, opt_state), mesh)
        progress(f"resumed from {checkpoint_path} at step {start}")

    spec = cfg.scenario
    if spec is not None:
        plant = get_plant(base.plant)
        spec.check(plant, obj.sim.dt)
        spec.check(plant, cfg.holdout.dt)
        plan_for(obj.sim, spec)
        plan_for(cfg.holdout, spec)

    def batch_world(step_seed, count):
        if spec is None:
            return None
        values = draw(spec, plant, base.plant_constants, count, step_seed)
        consts = {k: jnp.asarray(v, dtype) for k, v in values["constants"].items()}
        return consts, worlds(values, step_seed, dtype)

    def objective(zz, x0s, w):
        world = None if w is None else (spec, *w)
        return loss(zz, base, x0s, obj, cfg.keep_damping_ratio, world)

    value_and_grad = value_and_gradient(objective, mode, with_states=bool(cfg.adversarial))
    progress(f"gradient: {mode} mode over {scalar_count(z)} tuned scalars")
    adversaries = None
    if cfg.adversarial:
        adversaries = sample_initial_states(
            cfg.sampling, base.n, cfg.adversarial, cfg.seed + 20_000
        )

    @jax.jit
    def apply(zz, state, grads):
        updates, state = optimiser.update(grads, state, zz)
        return optax.apply_updates(zz, updates), state

    holdout = sample_initial_states(cfg.sampling, base.n, cfg.holdout_n, cfg.seed + 10_000)
    for step in range(start, cfg.steps):
        if stale >= cfg.patience:
            break
        t_start = time.perf_counter()
        x0s = _batch(cfg, base.n, step)
        if adversaries is not None:
            x0s = np.concatenate([x0s, adversaries])
        world = batch_world(
            int(np.random.SeedSequence([cfg.seed, step, 2]).generate_state(1)[0]), len(x0s)
        )
        x0s = placed(jnp.asarray(x0s, dtype), mesh, PartitionSpec("batch"))
        (value, (summary, soft)), grads = value_and_grad(z, x0s, world)
        if adversaries is not None:
            grads, g_x = grads
            adversaries = _ascend_states(
                adversaries, np.asarray(g_x)[-cfg.adversarial :], cfg.sampling
            )
        gnorm = float(optax.tree.norm(grads))
        value = float(value)
        if not np.isfinite(value) or not np.isfinite(gnorm):
            raise FloatingPointError(
                f"step {step}: non-finite loss {value} or gradient norm {gnorm}"
            )
        if value < best["loss"] - 1e-9:
            best, stale = {"loss": value, "step": step, "z": z}, 0
        else:
            stale += 1
        z, opt_state = apply(z, opt_state, grads)
        record = _step_record(
            step, value, gnorm, summary, soft, obj.sim.dt, time.perf_counter() - t_start
        )
        history.append(record)
        progress(_progress_line(record, cfg.steps, len(x0s)))
        if checkpoint_path:
            _save_checkpoint(
                checkpoint_path, fingerprint, step + 1, z, opt_state, history, best, stale
            )
        if stale >= cfg.patience:
            progress(
                f"early stop: no improvement for {cfg.patience} steps (best at step "
                f"{best['step'] + 1})"
            )
    tuned = from_unconstrained(base, best["z"], cfg.keep_damping_ratio)
    tuned = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float64), tuned)
    progress(
        f"held-out check: {cfg.holdout_n} initial states, {cfg.holdout.t1:g} s at dt = "
        f"{cfg.holdout.dt:g}"
    )
    runs = {
        label: run_batch(p, holdout, cfg.holdout)
        for label, p in (("before", base), ("after", tuned))
    }
    scenario_metrics = {"before_scenario": None, "after_scenario": None}
    if spec is not None:
        progress(f"held-out check under scenario {spec.name}: a fresh draw per initial state")
        kw, _ = batch_inputs(
            spec, base, len(holdout), cfg.seed + 10_000, cfg.holdout.resolved_dtype
        )
        for label, p in (("before", base), ("after", tuned)):
            runs[f"{label} ({spec.name})"] = run_batch(p, holdout, cfg.holdout, **kw)
            scenario_metrics[f"{label}_scenario"] = exact_metrics(runs[f"{label} ({spec.name})"])
    return TuneResult(
        params=tuned,
        history=history,
        before=exact_metrics(runs["before"]),
        after=exact_metrics(runs["after"]),
        holdout=holdout,
        holdout_results=runs,
        best_step=best["step"],
        config=cfg.record(),
        gradient_mode=mode,
        **scenario_metrics,
    )
