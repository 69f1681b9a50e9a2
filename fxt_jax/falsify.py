"""The falsifier: search for the initial state (and scenario draw) that settles slowest.

"Settling time does not depend on the initial state" is a claim about every initial state;
sampling only tests some. The closed loop is differentiable, so the worst case is searched
for: a random phase over the set, then multi-start projected gradient ascent (Adam) on the
smooth settling surrogate from the worst random points, vmapped over starts, with every
point re-scored by the exact metric of the same forward pass.

Exact score (higher is worse): the settling time of a settled trajectory; t1 for one that
has not settled; 2 t1 - t_fail for a diverged one (divergence ranks above any settling
time, an earlier one above a later one). Budget: trajectory evaluations, a forward
simulation counting 1 and a gradient (forward plus backward) counting 2.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from fxt_jax.batch import run_batch
from fxt_jax.errors import choice, finite_number, require, whole_number
from fxt_jax.metrics import SoftSettings, Status
from fxt_jax.options import SimOptions
from fxt_jax.plant import get_plant
from fxt_jax.sampling import Sampling, sample_initial_states
from fxt_jax.scenario import STRUCTURAL, ScenarioSpec, batch_inputs, nominal_world
from fxt_jax.simulation import rollout


@dataclasses.dataclass(frozen=True)
class FalsifyConfig:
    """A falsification run (validated on construction).

    Attributes:
      region: where x0 may lie: ``box`` or ``ball`` (a shell with r0 > 0).
      budget: trajectory evaluations in all (a gradient counts 2).
      starts: ascent starts (the worst points of the random phase).
      random_fraction: share of the budget spent on the random phase.
      lr: Adam step, as a fraction of the region's size r1.
      seed: seed of the random phase and of the noise keys.
      options: horizon, step and band of every trajectory.
      soft: softness of the surrogate.
    """

    region: Sampling = Sampling("box", 3.0)
    budget: int = 2000
    starts: int = 16
    random_fraction: float = 0.25
    lr: float = 0.02
    seed: int = 0
    options: SimOptions = SimOptions(t1=10.0, dt=1e-3)
    soft: SoftSettings = SoftSettings()

    def __post_init__(self):
        choice("Falsify.region", self.region.kind, ("box", "ball"))
        whole_number("Falsify.budget", self.budget, 1, 10_000_000)
        whole_number("Falsify.starts", self.starts, 1, 4096)
        whole_number("Falsify.seed", self.seed, 0)
        frac = finite_number("Falsify.random_fraction", self.random_fraction)
        require(0 < frac < 1, "Falsify.random_fraction", frac, "must be in (0, 1)")
        lr = finite_number("Falsify.lr", self.lr)
        require(lr > 0, "Falsify.lr", lr, "must be > 0")
        require(
            self.random_budget >= self.starts,
            "Falsify.budget",
            self.budget,
            f"too small for {self.starts} starts: the random phase needs at least one point per start "
            f"(budget >= {int(np.ceil(self.starts / frac))})",
        )

    @property
    def random_budget(self) -> int:
        return int(self.budget * self.random_fraction)

    @property
    def ascent_steps(self) -> int:
        """Ascent steps the rest of the budget pays for (2 evaluations per start and step)."""
        return max(0, (self.budget - self.random_budget) // (2 * self.starts))


def exact_score(status, settling_time, t_fail, t1):
    """Higher is worse: settling time, t1 if not settled, 2 t1 - t_fail if diverged."""
    status = np.asarray(status)
    return np.where(
        status == Status.DIVERGED,
        2 * t1 - np.asarray(t_fail),
        np.where(status == Status.SETTLED, np.asarray(settling_time), t1),
    )


def project(x, region: Sampling):
    """The nearest point of the region (box: clip; ball or shell: radial)."""
    if region.kind == "box":
        return jnp.clip(x, -region.r1, region.r1)
    norm = jnp.linalg.norm(x, axis=-1, keepdims=True)
    safe = jnp.where(norm > 0, norm, 1.0)
    radius = jnp.clip(norm, region.r0, region.r1)
    direction = jnp.where(norm > 0, x / safe, jnp.eye(x.shape[-1])[0])
    return direction * radius


def knob_space(spec: ScenarioSpec | None, plant, nominal: dict):
    """(names, lo, hi, to_world) for the scenario knobs drawn from ranges: the falsifier
    searches their values inside the ranges; ``to_world(values)`` gives (constants, u_max)."""
    ranged = {
        k: v
        for k, v in (spec.knobs if spec else {}).items()
        if isinstance(v, dict) and k not in STRUCTURAL
    }
    names = sorted(ranged)
    lo, hi = [], []
    for k in names:
        kind, (a, b) = next(iter(ranged[k].items()))
        scale = float(nominal[k]) if kind == "scale" else 1.0
        lo.append(a * scale)
        hi.append(b * scale)
    fixed_scale = spec.knobs.get("disturbance_scale", 1.0) if spec else 1.0
    fixed_u_max = spec.knobs.get("u_max", np.inf) if spec else np.inf

    def to_world(values):
        constants = {k: jnp.asarray(v) for k, v in nominal.items()}
        for j, k in enumerate(names):
            if k in constants:
                constants[k] = values[j]
        for k, v in (spec.knobs if spec else {}).items():
            if k in constants and not isinstance(v, dict):
                constants[k] = jnp.asarray(float(v))
        a = (
            values[names.index("disturbance_scale")]
            if "disturbance_scale" in names
            else fixed_scale
        )
        for k in plant.disturbance_amplitudes:
            constants[k] = constants[k] * a
        u_max = (
            values[names.index("u_max")] if "u_max" in names else jnp.asarray(float(fixed_u_max))
        )
        return constants, u_max

    return names, np.asarray(lo, np.float64), np.asarray(hi, np.float64), to_world


def _exact_batch(params, x0s, cfg, spec, names, seed):
    """Exact scores of a batch (a draw of the ranged knobs per state); (scores, knob values, results)."""
    kw, drawn = batch_inputs(spec, params, len(x0s), seed, cfg.options.resolved_dtype)
    knob_values = np.zeros((len(x0s), len(names)))
    for j, k in enumerate(names):
        knob_values[:, j] = np.asarray(kw["worlds"].u_max) if k == "u_max" else drawn[k]
    res = run_batch(params, x0s, cfg.options, **kw)
    return (
        exact_score(res["status"], res["settling_time"], res["t_fail"], cfg.options.t1),
        knob_values,
        res,
    )


def _record(x0, knobs, names, status, settling, score) -> dict:
    return {
        "x0": [float(v) for v in x0],
        "scenario": {k: float(v) for k, v in zip(names, knobs)},
        "status": Status(int(status)).label,
        "settling_time": float(settling),
        "score": float(score),
    }


def falsify(
    params,
    cfg: FalsifyConfig = FalsifyConfig(),
    scenario: ScenarioSpec | None = None,
    progress=None,
    baseline: bool = True,
) -> dict:
    """Search ``cfg.region`` (and the ranges of ``scenario``) for the slowest-settling case.

    Returns:
      {"worst": {x0, scenario, status, settling_time, score}, "evaluations": budget spent,
       "random_phase": its best, "random_baseline": the best of plain random sampling at the
       same budget and seed (when ``baseline``), "history": per ascent step, "config"}.
    """
    plant = get_plant(params.plant)
    if scenario is not None:
        scenario.check(plant, cfg.options.dt)
    opts, n, t1 = cfg.options, params.n, cfg.options.t1
    names, lo, hi, to_world = knob_space(scenario, plant, params.plant_constants)
    dtype = jnp.dtype(opts.resolved_dtype)
    started = time.perf_counter()
    say = progress or (lambda s: None)

    x_rand = sample_initial_states(cfg.region, n, cfg.random_budget, cfg.seed)
    score, knob_values, res = _exact_batch(params, x_rand, cfg, scenario, names, cfg.seed)
    order = np.argsort(-score, kind="stable")
    best = _record(
        x_rand[order[0]],
        knob_values[order[0]],
        names,
        res["status"][order[0]],
        res["settling_time"][order[0]],
        score[order[0]],
    )
    random_phase = dict(best)
    say(
        f"random phase: {cfg.random_budget} states, worst {best['status']} at {best['settling_time']:.3f} s"
    )
    evaluations = cfg.random_budget

    span = np.where(hi > lo, hi - lo, 1.0)
    sigma = np.broadcast_to(np.asarray(scenario.knobs.get("noise", 0.0) if scenario else 0.0), (n,))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(cfg.seed + 1), i))(
        jnp.arange(cfg.starts, dtype=jnp.uint32)
    )

    def surrogate(u, key):
        x0 = u["x"] * cfg.region.r1
        knobs = jnp.asarray(lo, dtype) + u["k"] * jnp.asarray(span, dtype)
        constants, u_max = to_world(knobs)
        world = nominal_world(n, dtype)._replace(
            u_max=jnp.asarray(u_max, dtype), noise=jnp.asarray(sigma, dtype), key=key
        )
        p = params.replace(x0=x0, plant_constants=constants)
        r = rollout(p, opts, soft=cfg.soft, checkpoint="step", scenario=scenario, world=world)
        return r.soft.last_outside + opts.dt + (t1 - r.soft.alive_time), r.summary

    grad = jax.jit(jax.vmap(jax.value_and_grad(surrogate, has_aux=True)))
    optimiser = optax.adam(cfg.lr)
    u = {
        "x": jnp.asarray(x_rand[order[: cfg.starts]] / cfg.region.r1, dtype),
        "k": jnp.asarray((knob_values[order[: cfg.starts]] - lo) / span, dtype),
    }
    state = optimiser.init(u)
    history = []

    @jax.jit
    def ascend(u, state, g):
        updates, state = optimiser.update(jax.tree_util.tree_map(jnp.negative, g), state, u)
        u = optax.apply_updates(u, updates)
        unit = Sampling(cfg.region.kind, 1.0, cfg.region.r0 / cfg.region.r1)
        return {"x": project(u["x"], unit), "k": jnp.clip(u["k"], 0.0, 1.0)}, state

    for step in range(cfg.ascent_steps):
        (sur, summary), g = grad(u, keys)
        evaluations += 2 * cfg.starts
        s = exact_score(summary.status, summary.settling_time, summary.t_fail, t1)
        j = int(np.argmax(s))
        if s[j] > best["score"]:
            x0 = np.asarray(u["x"][j]) * cfg.region.r1
            knobs = lo + np.asarray(u["k"][j]) * span
            best = _record(x0, knobs, names, summary.status[j], summary.settling_time[j], s[j])
        history.append(
            {
                "step": step,
                "best_score": best["score"],
                "batch_worst": float(s[j]),
                "mean_surrogate": float(np.mean(np.asarray(sur))),
            }
        )
        u, state = ascend(u, state, g)
    say(
        f"ascent: {cfg.ascent_steps} steps x {cfg.starts} starts, worst {best['status']} at "
        f"{best['settling_time']:.3f} s ({evaluations} evaluations, {time.perf_counter() - started:.1f} s)"
    )
    out = {
        "worst": best,
        "evaluations": evaluations,
        "random_phase": random_phase,
        "history": history,
        "seconds": time.perf_counter() - started,
        "config": {
            **{k: getattr(cfg, k) for k in ("budget", "starts", "random_fraction", "lr", "seed")},
            "region": dataclasses.asdict(cfg.region),
            "options": opts.as_dict(),
            "scenario": None if scenario is None else scenario.as_dict(),
            "counting": "a forward simulation counts 1, a gradient (forward + backward) 2",
        },
    }
    if baseline:
        x_base = sample_initial_states(cfg.region, n, cfg.budget, cfg.seed)
        s_base, k_base, r_base = _exact_batch(params, x_base, cfg, scenario, names, cfg.seed)
        j = int(np.argmax(s_base))
        out["random_baseline"] = {
            **_record(
                x_base[j],
                k_base[j],
                names,
                r_base["status"][j],
                r_base["settling_time"][j],
                s_base[j],
            ),
            "evaluations": cfg.budget,
        }
        say(
            f"random baseline: {cfg.budget} states, worst {out['random_baseline']['status']} at "
            f"{out['random_baseline']['settling_time']:.3f} s"
        )
    return out
