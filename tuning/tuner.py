"""The optax loop: gradients of the smooth objective through the checkpointed scan.

``tune`` is the library call behind ``fxt tune``. Each step draws a fresh batch of initial
states (or reuses a fixed one), takes one Adam step (with global-norm clipping) on the
unconstrained parameters of ``tuning.space``, prints one line of progress, and writes a
checkpoint so that an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import json
import os
import platform
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from fxt_jax.metrics import DIVERGED, SETTLED
from fxt_jax.montecarlo import Sampling, run_batch, sample_initial_states
from fxt_jax.params import write_atomic
from tuning.objective import Objective, loss
from tuning.space import DEFAULT_TUNE, check_names, from_unconstrained, to_unconstrained


class TuneConfig(NamedTuple):
    """Everything that defines a tuning run (and goes into provenance)."""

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
    holdout_t1: float = 10.0
    holdout_dt: float = 1e-3
    objective: Objective = Objective()
    keep_damping_ratio: bool = True  # observer damping follows delta (tuning.space)


def library_versions() -> dict:
    import matplotlib

    import fxt_jax

    return {"fxt_jax": fxt_jax.__version__, "jax": jax.__version__, "optax": optax.__version__,
            "numpy": np.__version__, "matplotlib": matplotlib.__version__, "python": platform.python_version()}


def exact_metrics(res: dict) -> dict:
    """Exact (non-smooth) metrics of run_batch results: statuses, worst/median settling, effort."""
    st, settled = res["settling_time"], res["status"] == SETTLED
    return {
        "count": int(st.size), "settled": int(settled.sum()),
        "diverged": int(np.sum(res["status"] == DIVERGED)),
        "not_settled": int(np.sum(~settled & (res["status"] != DIVERGED))),
        "worst_settling_time": float(st[settled].max()) if settled.any() else None,
        "median_settling_time": float(np.median(st[settled])) if settled.any() else None,
        "median_effort": float(np.median(res["effort"][settled])) if settled.any() else None,
        "max_effort": float(res["effort"][settled].max()) if settled.any() else None,
        "max_peak_u": float(res["peak_u"][settled].max()) if settled.any() else None,
    }


def _batch(cfg: TuneConfig, n_states: int, step: int) -> np.ndarray:
    seed = [cfg.seed, step if cfg.fresh_batch else 0]
    return sample_initial_states(cfg.sampling, n_states, cfg.n, int(np.random.SeedSequence(seed).generate_state(1)[0]))


def _save_checkpoint(path, step, z, opt_state, history, best):
    leaves = jax.tree_util.tree_leaves((z, opt_state, best["z"]))
    arrays = {f"leaf_{i}": np.asarray(v) for i, v in enumerate(leaves)}
    meta = json.dumps({"step": step, "history": history, "best_loss": best["loss"], "best_step": best["step"]})
    tmp = f"{path}.tmp.npz"
    np.savez(tmp, meta=np.array(meta), **arrays)
    os.replace(tmp, path)


def _load_checkpoint(path, z, opt_state):
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        template = (z, opt_state, z)
        treedef = jax.tree_util.tree_structure(template)
        leaves = [jnp.asarray(data[f"leaf_{i}"]) for i in range(treedef.num_leaves)]
    z, opt_state, best_z = jax.tree_util.tree_unflatten(treedef, leaves)
    best = {"loss": meta["best_loss"], "step": meta["best_step"], "z": best_z}
    return meta["step"], z, opt_state, meta["history"], best


def tune(base, cfg: TuneConfig = TuneConfig(), *, checkpoint_path: str | None = None, resume: bool = False,
         progress=print, dtype=jnp.float64) -> dict:
    """Tune ``cfg.tune`` of ``base`` with Adam; returns the best parameter set and a record.

    Returns:
      {"params": ParamSet, "history": [per-step dicts], "before": exact holdout metrics,
       "after": exact holdout metrics, "best_step": int, "config": dict}.
    """
    names = check_names(cfg.tune)
    obj = cfg.objective
    z = {k: jnp.asarray(v) for k, v in to_unconstrained(base, names).items()}
    optimiser = optax.chain(optax.clip_by_global_norm(cfg.clip), optax.adam(cfg.lr))
    opt_state = optimiser.init(z)
    history, start = [], 0
    best = {"loss": float("inf"), "step": -1, "z": z}
    if resume and checkpoint_path and os.path.exists(checkpoint_path):
        start, z, opt_state, history, best = _load_checkpoint(checkpoint_path, z, opt_state)
        progress(f"resumed from {checkpoint_path} at step {start}")

    value_and_grad = jax.jit(jax.value_and_grad(lambda zz, x0s: loss(zz, base, x0s, obj, dtype, cfg.keep_damping_ratio),
                                                 has_aux=True))

    @jax.jit
    def apply(zz, state, grads):
        updates, state = optimiser.update(grads, state, zz)
        return optax.apply_updates(zz, updates), state

    holdout = sample_initial_states(cfg.sampling, base.n, cfg.holdout_n, cfg.seed + 10_000)
    stale = 0
    for step in range(start, cfg.steps):
        t_start = time.perf_counter()
        x0s = _batch(cfg, base.n, step)
        (value, (summary, soft)), grads = value_and_grad(z, jnp.asarray(x0s, dtype))
        gnorm = float(optax.tree.norm(grads))
        value = float(value)
        if not np.isfinite(value) or not np.isfinite(gnorm):
            raise FloatingPointError(f"step {step}: non-finite loss {value} or gradient norm {gnorm}")
        if value < best["loss"] - 1e-9:
            best, stale = {"loss": value, "step": step, "z": z}, 0
        else:
            stale += 1
        z, opt_state = apply(z, opt_state, grads)
        status = np.asarray(summary.status)
        settled = status == SETTLED
        exact = np.asarray(summary.settling_time)[settled]
        record = {
            "step": step, "loss": value, "grad_norm": gnorm,
            "surrogate_settling_mean": float(np.mean(np.asarray(soft.last_outside)[settled] + obj.dt)) if settled.any() else None,
            "exact_settling_max": float(exact.max()) if exact.size else None,
            "exact_settling_mean": float(exact.mean()) if exact.size else None,
            "effort_median": float(np.median(np.asarray(summary.effort)[settled])) if settled.any() else None,
            "settled": int(settled.sum()), "diverged": int(np.sum(status == DIVERGED)),
            "seconds": time.perf_counter() - t_start,
        }
        history.append(record)
        fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
        progress(f"step {step + 1:4d}/{cfg.steps}  loss {value:8.4f}  settle surrogate {fmt(record['surrogate_settling_mean'], '.3f')} "
                 f"exact mean {fmt(record['exact_settling_mean'], '.3f')} max {fmt(record['exact_settling_max'], '.3f')}  "
                 f"effort med {fmt(record['effort_median'], '.1f')}  settled {record['settled']}/{cfg.n} div {record['diverged']}  "
                 f"|g| {gnorm:.3g}  {record['seconds']:.2f}s")
        if checkpoint_path:
            _save_checkpoint(checkpoint_path, step + 1, z, opt_state, history, best)
        if stale >= cfg.patience:
            progress(f"early stop: no improvement for {cfg.patience} steps (best at step {best['step'] + 1})")
            break
    tuned = from_unconstrained(base, best["z"], cfg.keep_damping_ratio)
    tuned = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float64), tuned)
    progress(f"held-out check: {cfg.holdout_n} initial states, {cfg.holdout_t1:g} s at dt = {cfg.holdout_dt:g}")
    runs = {label: run_batch(p, holdout, t1=cfg.holdout_t1, dt=cfg.holdout_dt)
            for label, p in (("before", base), ("after", tuned))}
    return {"params": tuned, "history": history, "before": exact_metrics(runs["before"]),
            "after": exact_metrics(runs["after"]), "holdout": holdout, "holdout_results": runs,
            "best_step": best["step"], "config": config_record(cfg)}


def config_record(cfg: TuneConfig) -> dict:
    import dataclasses

    d = cfg._asdict()
    d["sampling"] = dataclasses.asdict(cfg.sampling)
    d["objective"] = cfg.objective.describe()
    d["tune"] = list(cfg.tune)
    return d


def provenance(result: dict, origin: str) -> dict:
    """The provenance block written into a tuned parameter set."""
    return {
        "tool": "fxt tune", "start": origin, "config": result["config"], "best_step": result["best_step"] + 1,
        "steps_run": len(result["history"]),
        "holdout": {"count": len(result["holdout"]), "t1": result["config"]["holdout_t1"],
                    "dt": result["config"]["holdout_dt"], "seed": result["config"]["seed"] + 10_000},
        "holdout_before": result["before"], "holdout_after": result["after"],
        "versions": library_versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_history(path, history) -> None:
    write_atomic(path, json.dumps(history, indent=1) + "\n")
