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
from fxt_jax.errors import require
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim.choice import choose
from fxt_jax.sim.engine import plan_for
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.scenario import batch_inputs, draw, spec_key, worlds
from tuning import global_phase, selection, textbook
from tuning.checkpoint import fingerprint as _fingerprint
from tuning.checkpoint import load as _load_checkpoint
from tuning.checkpoint import save as _save_checkpoint
from tuning.config import TuneConfig
from tuning.gradient import (
    affordable_mode,
    batch_mesh,
    optimiser,
    placed,
    scalar_count,
    step_programs,
)
from tuning.space import from_unconstrained, to_unconstrained


def held_out(sampling: Sampling) -> bool:
    """Whether the before/after check's states are drawn apart from training (a box or a
    ball), or are the training states themselves (a file's rows, a grid's points)."""
    return sampling.kind in ("box", "ball")


def check_states(sampling: Sampling, count: int) -> str:
    """What the before/after check runs on, in words: ``400 held-out initial states`` or
    ``the 1 row of x0.csv (the training states, not held out)``."""
    if held_out(sampling):
        return f"{count} held-out initial states"
    rows = "row" if count == 1 else "rows"
    what = f"{rows} of {sampling.path}" if sampling.kind == "file" else "grid points"
    return f"the {count} {what} (the training states, not held out)"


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
      holdout: the initial states of the before/after check, shape (N, n): held out
        (:func:`held_out`) for a box or a ball, a file's rows or a grid's points otherwise.
      holdout_results: {label: BatchResult} of the held-out runs (for the figure).
      best_step: the gradient phase's best step (0-based); the selection phase may keep
        another candidate (``selection["chosen"]``).
      config: the TuneConfig as recorded in provenance.
      gradient_mode: ``forward`` or ``reverse``, as used.
      global_phase: what the global phase did (``GlobalPhase.record``), None when skipped.
      selection: what the selection phase chose (``Selection.record``), None when skipped.
      stages: the curriculum's stages (``tuning.curriculum``), None for a single run.
      budget: trajectories simulated by each phase (a gradient step counts its batch twice,
        as the falsifier counts a gradient), and the held-out checks'.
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
    global_phase: dict | None = None
    selection: dict | None = None
    budget: dict | None = None
    stages: list | None = None


def _batch(cfg: TuneConfig, n_states: int, step: int) -> np.ndarray:
    seed = [cfg.seed, step if cfg.fresh_batch else 0]
    return sample_initial_states(
        cfg.sampling, n_states, cfg.n, int(np.random.SeedSequence(seed).generate_state(1)[0])
    )


ADVERSARY_STEP = 0.05  # of the region's size r1, per tuning step


def _ascend_states(states, grad_x, sampling: Sampling):
    """One normalised ascent step of each adversarial state, projected onto the region."""
    from fxt_jax.search.geometry import project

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


def _selection(start_set, cfg: TuneConfig, obj, best_z, last_z, drawn, progress):
    """The selection phase (``tuning.selection``) on its own validation batch."""
    count = min(cfg.holdout_n, selection.VALIDATION_STATES)
    states = sample_initial_states(cfg.sampling, start_set.n, count, cfg.seed + 30_000)
    if len(states) > count:  # a file's or grid's rows (not drawn): a seeded subset of them
        rows = np.random.default_rng(cfg.seed + 30_000).choice(len(states), count, replace=False)
        states = states[np.sort(rows)]
    x0s, world = drawn(states, cfg.seed + 30_000)
    zs, labels = selection.candidates(
        jax.device_get(best_z),
        jax.device_get(last_z),
        to_unconstrained(start_set, cfg.tune),
        cfg.selection,
        cfg.seed,
        textbook.candidates(start_set, cfg.tune),
    )
    world = None if world is None else (cfg.scenario, *world)
    x0s = jnp.asarray(x0s, jnp.dtype(obj.sim.resolved_dtype))
    out = selection.select(start_set, obj, zs, labels, x0s, world, cfg.keep_damping_ratio)
    r = out.record()
    progress(
        f"selection: {r['chosen']} of {r['candidates']} candidates (settles {r['chosen_settled']}"
        f" validation states, score {r['chosen_score']:.3f}; the gradient phase's best "
        f"{r['gradient_best_settled']}, {r['gradient_best_score']:.3f}), "
        f"{r['evaluations']} trajectories in {r['seconds']:.1f} s"
    )
    return out


def tune(
    base,
    cfg: TuneConfig = TuneConfig(),
    *,
    checkpoint_path: str | None = None,
    resume: bool = False,
    progress=print,
    reference=None,
) -> TuneResult:
    """Tune ``cfg.tune`` of ``base`` with Adam; returns the best parameter set and a record.

    With ``checkpoint_path`` every step's complete loop state is written there; with
    ``resume`` a checkpoint written for the same ``base`` and ``cfg`` is continued (a
    different one is refused), giving the numbers of an uninterrupted run. The held-out
    "before" is ``reference`` (default ``base``): a curriculum stage starts from the previous
    stage's set but is judged against the user's start.

    Returns:
      :class:`TuneResult`.
    """
    cfg = cfg.resolved(base)
    obj = cfg.objective
    dtype = jnp.dtype(obj.sim.resolved_dtype)
    spec = cfg.scenario
    if spec is not None:
        plant = get_plant(base.plant)
        spec.check(plant, obj.sim.dt)
        spec.check(plant, cfg.holdout.dt)
        plan_for(obj.sim, spec)
        plan_for(cfg.holdout, spec)

    def drawn(x0s, seed):
        """``x0s`` and a fresh scenario draw for each of them (None without a scenario)."""
        if spec is None:
            return x0s, None
        values = draw(spec, plant, base.plant_constants, len(x0s), seed)
        consts = {k: jnp.asarray(v, dtype) for k, v in values["constants"].items()}
        return x0s, (consts, worlds(values, seed, dtype))

    def batch(step):
        """The training states of ``step`` (and their scenario draws)."""
        x0s = _batch(cfg, base.n, step)
        if adversaries is not None:
            x0s = np.concatenate([x0s, adversaries])
        return drawn(x0s, int(np.random.SeedSequence([cfg.seed, step, 2]).generate_state(1)[0]))

    # what the gradient will cost is refused or settled before any work (the global phase too)
    mode = affordable_mode(base, cfg)
    if mode == "forward":  # nothing is stored for a backward pass
        obj = obj.replace(checkpoint="none")
    adversaries = None
    if cfg.adversarial:
        adversaries = sample_initial_states(
            cfg.sampling, base.n, cfg.adversarial, cfg.seed + 20_000
        )
    # a checkpoint is read before any work: one written for another start or config (the
    # global phase is a function of both) or of fewer steps than it took is refused at once
    mesh = batch_mesh(len(_batch(cfg, base.n, 0)) + cfg.adversarial)  # a file has its own rows
    fingerprint = _fingerprint(base, cfg)
    resumed = None
    if resume and checkpoint_path and os.path.exists(checkpoint_path):
        z0 = {k: jnp.asarray(v) for k, v in to_unconstrained(base, cfg.tune).items()}
        resumed = _load_checkpoint(
            checkpoint_path, fingerprint, z0, optimiser(cfg.clip, cfg.lr).init(z0)
        )
        require(
            resumed[0] <= cfg.steps,
            "TuneConfig.steps",
            cfg.steps,
            f"must be >= the {resumed[0]} steps {checkpoint_path} has taken (or delete it to "
            "start afresh)",
        )
    phase = None
    start_set = base
    if cfg.population > 1:  # the global phase: where gradient descent begins
        grid = len(textbook.grid(base.controller))
        total = global_phase.total_candidates(cfg.population, grid)
        progress(
            f"global phase: {total} candidates (the start"
            + (f" and a textbook grid of {grid}" if grid else "")
            + f" among them; {total - cfg.population - grid} drawn around the best as it goes) on "
            f"the first batch of {cfg.n + cfg.adversarial} states"
        )
        x0s0, w0 = batch(0)
        phase = global_phase.search(
            base,
            cfg.tune,
            obj,
            jnp.asarray(x0s0, dtype),
            None if w0 is None else (spec, *w0),
            cfg.population,
            cfg.seed,
            cfg.keep_damping_ratio,
        )
        start_set = from_unconstrained(base, phase.best, cfg.keep_damping_ratio)
        start_set = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float64), start_set)
        r = phase.record(len(x0s0))
        progress(
            f"global phase: {r['chosen']} of {r['candidates']} (score {r['best_score']:.3f}, "
            f"settles {r['best_settled']}; the start {r['start_score']:.3f}, "
            f"{r['start_settled']}), "
            f"{r['evaluations']} trajectories in {r['seconds']:.1f} s"
        )
    z = {k: jnp.asarray(v) for k, v in to_unconstrained(start_set, cfg.tune).items()}
    z = placed(z, mesh)
    opt_state = placed(optimiser(cfg.clip, cfg.lr).init(z), mesh)
    history, start, stale = [], 0, 0
    best = {"loss": float("inf"), "step": -1, "z": z}
    if resumed is not None:
        start, z, opt_state, history, best, stale = resumed
        z, opt_state = placed((z, opt_state), mesh)
        progress(f"resumed from {checkpoint_path} at step {start}")

    value_and_grad, apply = step_programs(
        mode, bool(cfg.adversarial), obj, cfg.keep_damping_ratio, spec_key(spec), cfg.clip, cfg.lr
    )
    progress(f"gradient: {mode} mode over {scalar_count(z)} tuned scalars")

    holdout = sample_initial_states(cfg.sampling, base.n, cfg.holdout_n, cfg.seed + 10_000)
    for step in range(start, cfg.steps):
        if stale >= cfg.patience:
            break
        t_start = time.perf_counter()
        x0s, world = batch(step)
        x0s = placed(jnp.asarray(x0s, dtype), mesh, PartitionSpec("batch"))
        (value, (summary, soft)), grads = value_and_grad(z, x0s, world, start_set)
        if adversaries is not None:
            grads, g_x = grads
            adversaries = _ascend_states(
                adversaries, np.asarray(g_x)[-cfg.adversarial :], cfg.sampling
            )
        gnorm = float(optax.tree.norm(grads))
        value = float(value)
        if not np.isfinite(value):
            raise FloatingPointError(f"step {step + 1}: the loss is not finite ({value})")
        if value < best["loss"] - 1e-9:
            best, stale = {"loss": value, "step": step, "z": z}, 0
        else:
            stale += 1
        if np.isfinite(gnorm):  # an overflowing gradient (a sliding mode's) is a step skipped
            z, opt_state = apply(z, opt_state, grads)
        else:
            progress(f"step {step + 1}: gradient norm {gnorm}: step skipped, gains kept")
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
    chosen = None
    if cfg.selection > 1:
        chosen = _selection(start_set, cfg, obj, best["z"], z, drawn, progress)
        best = best | {"z": chosen.best}
    tuned = from_unconstrained(start_set, best["z"], cfg.keep_damping_ratio)
    tuned = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float64), tuned)
    progress(
        f"check on {check_states(cfg.sampling, len(holdout))}, {cfg.holdout.t1:g} s; "
        + choose(cfg.holdout, None, batch=True, samples=len(holdout)).describe()
    )
    reference = base if reference is None else reference
    runs = {
        label: run_batch(p, holdout, cfg.holdout)
        for label, p in (("before", reference), ("after", tuned))
    }
    scenario_metrics = {"before_scenario": None, "after_scenario": None}
    if spec is not None:
        progress(
            f"the check under scenario {spec.name}: a fresh draw per initial state; "
            + choose(cfg.holdout, spec, batch=True, samples=len(holdout)).describe()
        )
        kw, _ = batch_inputs(
            spec, base, len(holdout), cfg.seed + 10_000, cfg.holdout.resolved_dtype
        )
        for label, p in (("before", reference), ("after", tuned)):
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
        global_phase=None if phase is None else phase.record(cfg.n + cfg.adversarial),
        selection=None if chosen is None else chosen.record(),
        budget={
            "global_phase": 0 if phase is None else phase.evaluations,
            "gradient_phase": 2 * len(history) * (cfg.n + cfg.adversarial),
            "selection_phase": 0 if chosen is None else chosen.evaluations,
            "held_out_checks": sum(len(holdout) for _ in runs),
        },
    )
