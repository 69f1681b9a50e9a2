"""The falsifier: search for the initial state (and scenario draw) that settles slowest.

"Settling time does not depend on the initial state" is a claim about every initial state;
sampling only tests some. The closed loop is differentiable, so the worst case is searched
for: a random phase over the set, then multi-start projected gradient ascent (Adam) on the
smooth settling surrogate from the worst random points, vmapped over starts, with every
point re-scored by the exact metric of the same forward pass. With error-controlled steps
(``SimOptions(integrator="adaptive")``) the random phase and the random baseline are run
with them, the ascent's gradient stays on RK4 at the same dt, and the worst point of each
ascent step (by the RK4 score of the same pass) is scored again by the adaptive solver at the
end (``rescored``), so every reported score is the adaptive solver's.

Under a scenario the drawn knobs' values are searched with x0, inside their ranges: the plant
constants, the limit and the actuator lag by the ascent too; a drawn delay and drawn
quantization steps by the random phase only (the delay is whole periods, and the
straight-through derivative of the quantizer is 0 in its step), so the ascent keeps the ones
each start was drawn with (docs/rig.md).

Exact score (higher is worse): the settling time of a settled trajectory; t1 for one that
has not settled; 2 t1 - t_fail for a diverged one (divergence ranks above any settling
time, an earlier one above a later one). Budget: trajectory evaluations, a forward
simulation counting 1 and a gradient (forward plus backward) counting 2.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from fxt_jax.analysis.batch import run_batch
from fxt_jax.analysis.initial_states import Sampling, check_below_blowup, sample_initial_states
from fxt_jax.errors import choice, finite_number, require, whole_number
from fxt_jax.plants.registry import get_plant
from fxt_jax.search.geometry import projected
from fxt_jax.search.knobs import knob_space, world_function
from fxt_jax.sim.choice import choose
from fxt_jax.sim.engine import rollout
from fxt_jax.sim.integrators import INTEGRATORS
from fxt_jax.sim.metrics import SoftSettings, Status, surrogate_cost
from fxt_jax.sim.options import ADAPTIVE, ANALYSIS_OPTIONS, SimOptions
from fxt_jax.sim.scenario import ScenarioSpec, batch_inputs, nominal_world, spec_key, spec_of_key

MAX_BUDGET = 10_000_000


def min_budget(starts: int, random_fraction: float) -> int:
    """The smallest budget whose random phase, ``int(budget * random_fraction)``, holds
    ``starts`` points."""
    budget = max(1, int(np.ceil(starts / random_fraction)) - 1)
    while int(budget * random_fraction) < starts:
        budget += 1
    return budget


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
    options: SimOptions = ANALYSIS_OPTIONS
    soft: SoftSettings = SoftSettings()

    def __post_init__(self):
        choice("Falsify.region", self.region.kind, ("box", "ball"))
        check_below_blowup(self.region, self.options.blowup)
        whole_number("Falsify.starts", self.starts, 1, 4096)
        whole_number("Falsify.seed", self.seed, 0, 2**63 - 1)
        frac = finite_number("Falsify.random_fraction", self.random_fraction)
        require(0 < frac < 1, "Falsify.random_fraction", frac, "must be in (0, 1)")
        lr = finite_number("Falsify.lr", self.lr)
        require(lr > 0, "Falsify.lr", lr, "must be > 0")
        # the random phase (a fraction of the budget) needs at least one point per start: the
        # one range that applies is stated at once, not [1, 1e7] and then another rule
        least = min_budget(self.starts, frac)
        whole = isinstance(self.budget, int) and not isinstance(self.budget, bool)
        require(whole, "Falsify.budget", self.budget, "expected a whole number")
        require(
            least <= self.budget <= MAX_BUDGET,
            "Falsify.budget",
            self.budget,
            f"must be in [{least}, {MAX_BUDGET}] for {self.starts} starts (the random phase, "
            f"{frac:g} of the budget, needs one point per start)",
        )

    @property
    def random_budget(self) -> int:
        return int(self.budget * self.random_fraction)

    @property
    def ascent_steps(self) -> int:
        """Ascent steps the rest of the budget pays for (2 evaluations per start and step)."""
        return max(0, (self.budget - self.random_budget) // (2 * self.starts))


@dataclasses.dataclass(frozen=True)
class Falsification:
    """What :func:`falsify` returns; each case is a dict {x0, scenario (the searched knobs'
    values), status, settling_time (the horizon unless settled), diverged_at (the time of the
    first bad state, None unless diverged), score}.

    Attributes:
      worst: the worst case found (highest exact score).
      evaluations: trajectory evaluations spent (a gradient counts 2).
      random_phase: the worst case of the random phase.
      random_baseline: the worst of plain random sampling at the same budget and seed (with
        its ``evaluations``), or None when not asked for.
      history: per ascent step: best score so far, the batch's worst, the mean surrogate.
      seconds: wall time.
      config: the search's settings.
      rescored: ascent points (each step's worst) scored again by the adaptive solver (0 on
        fixed steps; not in ``evaluations``: the budget already paid for those points).
      integrator: the exact scores' integrator, what was asked and why
        (:meth:`fxt_jax.sim.choice.Choice.record`).
    """

    worst: dict
    evaluations: int
    random_phase: dict
    random_baseline: dict | None
    history: list
    seconds: float
    config: dict
    rescored: int = 0
    integrator: dict | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def exact_score(status, settling_time, t_fail, t1):
    """Higher is worse: settling time, t1 if not settled, 2 t1 - t_fail if diverged."""
    status = np.asarray(status)
    return np.where(
        status == Status.DIVERGED,
        2 * t1 - np.asarray(t_fail),
        np.where(status == Status.SETTLED, np.asarray(settling_time), t1),
    )


def _exact_batch(params, x0s, options, spec, names, seed):
    """Exact scores of a batch on ``options`` (a draw of the ranged knobs per state); (scores,
    knob values, per-sample summary)."""
    kw, drawn = batch_inputs(spec, params, len(x0s), seed, options.resolved_dtype)
    knob_values = np.zeros((len(x0s), len(names)))
    for j, k in enumerate(names):
        knob_values[:, j] = np.asarray(kw["worlds"].u_max) if k == "u_max" else drawn[k]
    res = run_batch(params, x0s, options, **kw).summary
    return (
        exact_score(res.status, res.settling_time, res.t_fail, options.t1),
        knob_values,
        res,
    )


def _rescored(params, steps: list, options, scenario, world_of, keys, t1) -> list:
    """The ascent's ``steps`` (x0s, knobs, summary, surrogate), each cut to its worst point by
    the fixed-step score, with that point's summary from ``options``'s own solver (the
    adaptive one): all in one batch, each point in the world the ascent gave it
    (``world_of(knobs, key)``: its plant constants, limit, noise and its start's noise key)."""
    worst = [
        int(np.argmax(exact_score(m.status, m.settling_time, m.t_fail, t1))) for _, _, m, _ in steps
    ]
    x0s = np.stack([s[0][j] for s, j in zip(steps, worst)])
    knobs = np.stack([s[1][j] for s, j in zip(steps, worst)])
    constants, worlds = jax.vmap(world_of)(jnp.asarray(knobs), keys[np.asarray(worst)])
    values = {k: np.broadcast_to(np.asarray(v), (len(x0s),)) for k, v in constants.items()}
    res = run_batch(
        params, x0s, options, plant_values=values, scenario=scenario, worlds=worlds
    ).summary
    return [
        (
            x0s[i : i + 1],
            knobs[i : i + 1],
            jax.tree_util.tree_map(lambda a, i=i: a[i : i + 1], res),
            s[3],
        )
        for i, s in enumerate(steps)
    ]


def _record(x0, knobs, names, summary, j, score) -> dict:
    """One case: sample ``j`` of a batch ``summary``; ``diverged_at`` is the time of its first
    bad state (None unless it diverged), ``settling_time`` the horizon unless it settled."""
    status = Status(int(summary.status[j]))
    t_fail = float(summary.t_fail[j])
    return {
        "x0": [float(v) for v in x0],
        "scenario": {k: float(v) for k, v in zip(names, knobs)},
        "status": status.label,
        "settling_time": float(summary.settling_time[j]),
        "diverged_at": t_fail if status == Status.DIVERGED else None,
        "score": float(score),
    }


def describe(case: dict) -> str:
    """``settled at 2.089 s`` / ``not_settled within the horizon`` / ``diverged at 0.010 s``."""
    if case["status"] == Status.DIVERGED.label:
        return f"diverged at {case['diverged_at']:.3f} s"
    if case["status"] == Status.SETTLED.label:
        return f"settled at {case['settling_time']:.3f} s"
    return f"not settled within {case['settling_time']:.3f} s"


def _world(at, sigma, key, n, dtype):
    """(plant constants, World) from ``to_world``'s (constants, u_max, rig fields)."""
    constants, u_max, rig = at
    rig = {k: v if k == "delay" else jnp.asarray(v, dtype) for k, v in rig.items()}
    world = nominal_world(n, dtype)._replace(
        u_max=jnp.asarray(u_max, dtype), noise=jnp.asarray(sigma, dtype), key=key, **rig
    )
    return constants, world


@functools.lru_cache(maxsize=16)
def _ascent(opts: SimOptions, soft: SoftSettings, spec_key, plant: str, kind: str, lr: float):
    """(grad, ascend, optimiser): the ascent's compiled programs for one structure (the
    options, the scenario's knobs, the plant, the region's kind, the learning rate). The
    parameter set, the region's radii and the knobs' ranges are arguments, so another search
    of the same structure (``fxt region`` runs one per radius) reuses them."""
    spec = spec_of_key(spec_key)
    model = get_plant(plant)
    to_world = world_function(spec, model)
    dtype = jnp.dtype(opts.resolved_dtype)

    def surrogate(u, params, key, r1, lo, span, sigma):
        knobs = lo + u["k"] * span
        constants, world = _world(
            to_world(knobs, params.plant_constants), sigma, key, model.n, dtype
        )
        p = params.replace(x0=u["x"] * r1, plant_constants=constants)
        r = rollout(p, opts, soft=soft, checkpoint="step", scenario=spec, world=world)
        return surrogate_cost(r.summary, r.soft, opts.t1, opts.dt, soft=soft), r.summary

    per_start = jax.vmap(
        jax.value_and_grad(surrogate, has_aux=True), in_axes=(0, None, 0, None, None, None, None)
    )
    grad = jax.jit(lambda params, u, keys, *numbers: per_start(u, params, keys, *numbers))
    optimiser = optax.adam(lr)

    @jax.jit
    def ascend(u, state, g, ratio):
        updates, state = optimiser.update(jax.tree_util.tree_map(jnp.negative, g), state, u)
        u = optax.apply_updates(u, updates)
        x = projected(u["x"], kind, ratio, 1.0)  # the region scaled to r1 = 1
        return {"x": x, "k": jnp.clip(u["k"], 0.0, 1.0)}, state

    return grad, ascend, optimiser


def falsify(
    params,
    cfg: FalsifyConfig = FalsifyConfig(),
    scenario: ScenarioSpec | None = None,
    progress=None,
    baseline: bool = True,
) -> Falsification:
    """Search ``cfg.region`` (and the ranges of ``scenario``) for the slowest-settling case.

    Returns:
      :class:`Falsification`.
    """
    plant = get_plant(params.plant)
    if scenario is not None:
        scenario.check(plant, cfg.options.dt)
    opts, n, t1 = cfg.options, params.n, cfg.options.t1
    # one integrator for every exact score (random phase, re-scoring, baseline): the one auto
    # picks for the random phase's batch
    chosen = choose(opts, scenario, batch=True, samples=cfg.random_budget)
    adaptive = chosen.integrator == ADAPTIVE
    # gradients: fixed steps (rk4 for auto and adaptive, else the fixed step asked for)
    ascent_opts = opts if opts.integrator in INTEGRATORS else opts.replace(integrator="rk4")
    names, lo, hi, to_world = knob_space(scenario, plant, params.plant_constants)
    dtype = jnp.dtype(opts.resolved_dtype)
    started = time.perf_counter()
    say = progress or (lambda s: None)

    x_rand = sample_initial_states(cfg.region, n, cfg.random_budget, cfg.seed)
    score, knob_values, res = _exact_batch(
        params, x_rand, chosen.options, scenario, names, cfg.seed
    )
    order = np.argsort(-score, kind="stable")
    best = _record(x_rand[order[0]], knob_values[order[0]], names, res, order[0], score[order[0]])
    random_phase = dict(best)
    say(f"random phase: {cfg.random_budget} states, worst {describe(best)}")
    evaluations = cfg.random_budget

    span = np.where(hi > lo, hi - lo, 1.0)
    sigma = np.broadcast_to(np.asarray(scenario.knobs.get("noise", 0.0) if scenario else 0.0), (n,))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(cfg.seed + 1), i))(
        jnp.arange(cfg.starts, dtype=jnp.uint32)
    )
    grad, ascend, optimiser = _ascent(
        ascent_opts, cfg.soft, spec_key(scenario), params.plant, cfg.region.kind, cfg.lr
    )
    numbers = (jnp.asarray(lo, dtype), jnp.asarray(span, dtype), jnp.asarray(sigma, dtype))

    def world_of(knobs, key):
        """(plant constants, World) of a point with these knob values and noise key."""
        return _world(to_world(knobs), sigma, key, n, dtype)

    u = {
        "x": jnp.asarray(x_rand[order[: cfg.starts]] / cfg.region.r1, dtype),
        "k": jnp.asarray((knob_values[order[: cfg.starts]] - lo) / span, dtype),
    }
    state = optimiser.init(u)
    history = []
    r1 = jnp.asarray(cfg.region.r1, dtype)
    ratio = jnp.asarray(cfg.region.r0 / cfg.region.r1, dtype)

    steps = []
    for _ in range(cfg.ascent_steps):
        (sur, summary), g = grad(params, u, keys, r1, *numbers)
        evaluations += 2 * cfg.starts
        x0s = np.asarray(u["x"]) * cfg.region.r1
        knobs = lo + np.asarray(u["k"]) * span
        if "delay" in names:  # the whole periods the rollout used
            knobs[:, names.index("delay")] = np.round(knobs[:, names.index("delay")])
        steps.append((x0s, knobs, summary, float(np.mean(sur))))
        u, state = ascend(u, state, g, ratio)
    rescored = 0
    if adaptive and steps:
        steps = _rescored(params, steps, chosen.options, scenario, world_of, keys, t1)
        rescored = cfg.ascent_steps
    for step, (x0s, knobs, summary, sur) in enumerate(steps):
        s = exact_score(summary.status, summary.settling_time, summary.t_fail, t1)
        j = int(np.argmax(s))
        if s[j] > best["score"]:
            best = _record(x0s[j], knobs[j], names, summary, j, s[j])
        history.append(
            {"step": step, "best_score": best["score"], "batch_worst": float(s[j]),
             "mean_surrogate": sur}
        )  # fmt: skip
    again = f", {rescored} points re-scored with adaptive steps" if rescored else ""
    say(
        f"ascent: {cfg.ascent_steps} steps x {cfg.starts} starts, worst {describe(best)} "
        f"({evaluations} evaluations{again}, {time.perf_counter() - started:.1f} s)"
    )
    config = {
        **{k: getattr(cfg, k) for k in ("budget", "starts", "random_fraction", "lr", "seed")},
        "region": dataclasses.asdict(cfg.region),
        "options": opts.as_dict(),
        "scenario": None if scenario is None else scenario.as_dict(),
        "counting": "a forward simulation counts 1, a gradient (forward + backward) 2",
    }
    random_baseline = None
    if baseline:
        x_base = sample_initial_states(cfg.region, n, cfg.budget, cfg.seed)
        s_base, k_base, r_base = _exact_batch(
            params, x_base, chosen.options, scenario, names, cfg.seed
        )
        j = int(np.argmax(s_base))
        random_baseline = {
            **_record(x_base[j], k_base[j], names, r_base, j, s_base[j]),
            "evaluations": cfg.budget,
        }
        say(f"random baseline: {cfg.budget} states, worst {describe(random_baseline)}")
    return Falsification(
        worst=best,
        evaluations=evaluations,
        random_phase=random_phase,
        random_baseline=random_baseline,
        history=history,
        seconds=time.perf_counter() - started,
        config=config,
        rescored=rescored,
        integrator=chosen.record(),
    )
