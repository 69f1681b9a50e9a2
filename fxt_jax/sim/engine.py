"""The rollout engine: the closed loop stepped under ``lax.scan``, one place for every caller.

``engine(plan)`` is a factory in the optax style: it returns ``Engine(start, advance,
finish)``, three pure functions of one trajectory that the Monte-Carlo driver vmaps over
samples and runs in time segments, and that :func:`rollout` chains into one scan. Structure
(integrator, dtype, whether to store the trajectory, checkpointing) is the static
:class:`Plan`; every number (gains, x0, dt, t0, eps, blow-up bound) is traced, in a
:class:`Clock`, so changing them does not recompile. The result is always a
:class:`Rollout`: the exact metrics, plus the smooth surrogates when asked for (tuning) and
the stored trajectory when asked for (``simulate``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from fxt_jax.errors import require
from fxt_jax.params.paramset import cast_params
from fxt_jax.sim import adaptive, adaptive_sampled, adaptive_solve, metrics, rig
from fxt_jax.sim import sampled_data as sampled
from fxt_jax.sim.choice import FALLBACK, choose, differentiated, traced
from fxt_jax.sim.diagnostics import component_magnitudes, runaway_magnitude
from fxt_jax.sim.integrators import checkpointed_scan, stepper
from fxt_jax.sim.loop import dynamics, initial_state
from fxt_jax.sim.options import ADAPTIVE, Clock, SimOptions, clock
from fxt_jax.sim.plans import CHECKPOINTS, Plan, plan_for

__all__ = [
    "CHECKPOINTS",
    "Carry",
    "Engine",
    "Plan",
    "engine",
    "plan_for",
    "rollout",
    "simulate",
    "summarize",
]
from fxt_jax.sim.resources import check_trajectory
from fxt_jax.sim.results import Rollout, Trajectory
from fxt_jax.sim.results import record as _record
from fxt_jax.sim.rig import RigState
from fxt_jax.sim.scenario import ScenarioSpec, World, nominal_world


class Carry(NamedTuple):
    """What the scan carries: the flat state z = ravel(loop state, effort), the metrics, and
    a rig's state (sent controls, the actuator's output; ``fxt_jax.sim.rig``) where one acts."""

    z: jnp.ndarray
    acc: metrics.Accumulator
    sacc: metrics.SoftAccumulator | None
    rig: RigState | None = None


class Engine(NamedTuple):
    """Pure functions of one trajectory (see :func:`engine`)."""

    start: Callable  # (p, soft=None) -> Carry
    # (p, carry, k0, clock, soft=None, *, n_steps) -> (Carry, per-step records or None)
    advance: Callable
    finish: Callable  # (p, carry, clock, soft=None, *, n_steps, records=None) -> Rollout


def _augmented(p, blowup, unravel, u_max=None, anti_windup=True):
    """f(t, z) -> (z', signals) on the flat state z = (loop state, effort): the loop plus the
    effort quadrature u^2, as one vector so that every integrator stage is one array op.

    The state entering each evaluation is clipped to [-blowup, blowup]. That changes nothing
    for a trajectory that stays below the bound; inside a step in which a trajectory blows
    up, it keeps the Runge-Kutta stages finite, so the discarded step has finite partials
    and contributes 0, not 0 * inf = NaN, to a gradient. (f does not depend on the effort
    entry, so clipping it there changes nothing.)
    """

    def f(t, z):
        y = unravel(jnp.clip(z, -blowup, blowup))[0]
        dy, signals = dynamics(t, y, p, u_max, anti_windup)
        return ravel_pytree((dy, jnp.square(signals.u)))[0], signals

    return f


def engine(plan: Plan) -> Engine:
    """The rollout engine for ``plan``: ``Engine(start, advance, finish)``.

    * ``start(p, soft=None)``: the carry at t0 (initial loop state, zero effort, empty metrics).
    * ``advance(p, carry, k0, clock, soft=None, *, n_steps)``: steps k0 .. k0 + n_steps - 1;
      running a horizon in one call or in consecutive segments gives the same numbers.
    * ``finish(p, carry, clock, soft=None, *, n_steps, records=None)``: fold in the final
      sample t_N (N = ``n_steps``, the whole horizon) and return a :class:`Rollout`
      (with the trajectory when ``records`` from a saving ``advance`` are passed).

    ``p`` and ``clock`` must already be in the plan's dtype (``cast_params``, :func:`clock`).
    ``soft`` is a :class:`metrics.SoftSettings` or None, and the same in all three calls.
    An :class:`fxt_jax.sim.adaptive.AdaptivePlan` gives the error-controlled engine (one
    ``advance`` iteration is one attempted step per trajectory, ``clock`` is its own).
    """
    if isinstance(plan, adaptive_sampled.SampledPlan):
        return Engine(*adaptive_sampled.make(plan))
    if isinstance(plan, adaptive.AdaptivePlan):
        return Engine(*adaptive.make(plan)[:3])
    dtype = jnp.dtype(plan.dtype)
    step = stepper(plan.integrator, plan.looped)

    def flat_initial(p):
        """(z0, unravel): the flat initial state (loop state, effort = 0) and its inverse."""
        y0 = initial_state(p, dtype)
        return ravel_pytree((y0, jnp.zeros((), dtype))), y0

    def start(p, soft=None) -> Carry:
        (z0, _), _ = flat_initial(p)
        return Carry(
            z0,
            metrics.init_accumulator(p.n, dtype),
            metrics.init_soft(dtype) if soft is not None else None,
            rig.initial(plan, dtype),
        )

    def advance(
        p, carry: Carry, k0, clk: Clock, soft=None, *, n_steps: int, world: World | None = None
    ):
        (_, unravel), _ = flat_initial(p)
        world = world if world is not None else nominal_world(p.n, dtype)
        if plan.substeps:
            record = functools.partial(_record, p) if plan.save else None
            return sampled.advance(
                plan, p, carry, k0, clk, soft, world, unravel, n_steps=n_steps, record=record
            )
        u_max = world.u_max if plan.limited else None
        f = _augmented(p, clk.blowup, unravel, u_max, plan.anti_windup)

        def body(carry, k):
            z, acc, sacc, _ = carry
            y, effort = unravel(z)
            t = clk.t0 + k.astype(dtype) * clk.dt
            # double where: a diverged trajectory steps from the resting state 0 (finite
            # everywhere), so its discarded step has finite partials and adds 0, not NaN, to
            # any gradient
            z_next, signals = step(f, t, jnp.where(acc.alive, z, 0.0), clk.dt)
            # a control that is not finite at t_k (e.g. 2^(3 beta - 2) overflowing), or a state
            # already beyond the blow-up bound (an x0 of 1e300), is a failure at t_k itself:
            # nothing non-finite reaches the metrics (after t0 the state was checked on commit)
            acc = metrics.record_failure(acc, metrics.failed_at(z, signals.u, clk), t)
            saturated = jnp.abs(signals.u_command) > u_max if plan.limited else False
            acc, sacc = metrics.observe(
                acc, sacc, k, t, y.x, runaway_magnitude(y, p), signals.u, saturated, clk, soft
            )
            out = _record(p, y, signals, effort, acc.alive) if plan.save else None
            z, acc = metrics.commit_step(acc, z, z_next, t + clk.dt, clk)
            return Carry(z, acc, sacc), out

        ks = jnp.asarray(k0, jnp.int32) + jnp.arange(n_steps, dtype=jnp.int32)
        if plan.checkpoint == "nested":
            return checkpointed_scan(body, carry, ks)
        return jax.lax.scan(jax.checkpoint(body) if plan.checkpoint == "step" else body, carry, ks)

    def finish(
        p,
        carry: Carry,
        clk: Clock,
        soft=None,
        *,
        n_steps: int,
        records=None,
        world: World | None = None,
    ) -> Rollout:
        (_, unravel), y0 = flat_initial(p)
        world = world if world is not None else nominal_world(p.n, dtype)
        y_n, effort_n = unravel(carry.z)
        t_n = clk.t0 + n_steps * clk.dt
        if plan.substeps:  # the control acting at t_N; a fresh command that is not finite fails
            cmd = sampled.final_command(plan, p, t_n, y_n, world, n_steps, carry.rig)
            signals_n, saturated, fresh = cmd.signals, cmd.saturated, cmd.fresh
        else:
            signals_n = dynamics(
                t_n, y_n, p, world.u_max if plan.limited else None, plan.anti_windup
            )[1]
            saturated = jnp.abs(signals_n.u_command) > world.u_max if plan.limited else False
            fresh = signals_n.u
        acc = metrics.record_failure(carry.acc, ~jnp.isfinite(fresh), t_n)
        # the last sample is always in the tail (t_N >= tail_start)
        acc, sacc = metrics.observe(
            acc,
            carry.sacc,
            n_steps,
            t_n,
            y_n.x,
            runaway_magnitude(y_n, p),
            signals_n.u,
            saturated,
            clk,
            soft,
        )
        # a diverged trajectory is frozen at its last good state, so y_n is where it ran away from
        growth = component_magnitudes(y_n, p) / (1.0 + component_magnitudes(y0, p))
        summary = metrics.finalize(acc, effort_n, n_steps, growth, clk)
        trajectory = None
        if records is not None:
            sent = fresh if plan.delay_slots else None  # the command sent at t_N
            last = _record(p, y_n, signals_n, effort_n, acc.alive, sent)
            stacked = jax.tree_util.tree_map(
                lambda a, b: jnp.concatenate([a, b[None]]), records, last
            )
            t = clk.t0 + jnp.arange(n_steps + 1, dtype=dtype) * clk.dt
            trajectory = Trajectory(t=t, summary=summary, **stacked)
        return Rollout(summary, sacc, trajectory)

    return Engine(start, advance, finish)


@functools.partial(jax.jit, static_argnames=("plan", "n_steps"))
def _rollout(p, clk: Clock, soft, world, *, plan: Plan, n_steps: int) -> Rollout:
    eng = engine(plan)
    p = cast_params(p, jnp.dtype(plan.dtype))
    carry, records = eng.advance(p, eng.start(p, soft), 0, clk, soft, n_steps=n_steps, world=world)
    return eng.finish(p, carry, clk, soft, n_steps=n_steps, records=records, world=world)


def rollout(
    params,
    options: SimOptions = SimOptions(),
    *,
    save: bool = False,
    soft=None,
    checkpoint: str | None = None,
    scenario: ScenarioSpec | None = None,
    world: World | None = None,
) -> Rollout:
    """One trajectory of ``params`` under ``options``: jitted once per shape, traced numbers.

    Args:
      params: a :class:`fxt_jax.params.ParamSet` (its x0 is the initial state).
      options: :class:`fxt_jax.sim.options.SimOptions`.
      save: store the trajectory (``Rollout.trajectory``); otherwise metrics only, memory
        O(1) in the horizon. A stored trajectory that cannot fit in memory is refused
        (InputError on ``SimOptions.t1``) before anything is allocated.
      soft: a :class:`metrics.SoftSettings` to also accumulate the smooth surrogates.
      checkpoint: rematerialisation for reverse mode (:class:`Plan`); None: ``"step"`` when
        the call is differentiated (one carry per step kept for the backward pass, each step
        recomputed there), ``"none"`` otherwise.
      scenario: the structure of the world (actuator limit, anti-windup, control period;
        docs/scenarios.md); ``world`` its traced values for this trajectory (limit, noise
        sigma, noise key; default: no limit, no noise). Plant and disturbance constants are
        the parameter set's (``fxt_jax.sim.scenario.fixed`` draws a whole world).

    The default integrator ``auto`` takes error-controlled steps where they apply and RK4 at
    ``dt`` where they do not (:func:`fxt_jax.sim.choice.choose`: differentiated, by
    ``jax.grad`` or with ``soft`` or ``checkpoint``; a single sampled-data trajectory); a
    trajectory that exhausts the adaptive step budget is simulated on RK4 instead.

    Returns:
      :class:`Rollout` (``steps`` holds the accepted and rejected step counts where adaptive
      steps ran). Differentiable in every float leaf of ``params`` on fixed steps; vmappable.
    """
    if save:
        check_trajectory(options, params.n)
    is_traced = traced((params, world))
    autodiff = differentiated((params, world))
    if checkpoint is None:
        checkpoint = "step" if autodiff else "none"
    gradient = soft is not None or checkpoint != "none" or autodiff
    chosen = choose(options, scenario, save=save, gradient=gradient)
    options = chosen.options
    record = None if is_traced else chosen.record()
    plan = plan_for(options, scenario, save=save, checkpoint=checkpoint, looped=True)
    if options.integrator == ADAPTIVE:
        require(soft is None, "SimOptions.integrator", ADAPTIVE, "no smooth surrogates; use rk4")
        require(
            not isinstance(plan, adaptive_sampled.SampledPlan),
            "SimOptions.integrator",
            ADAPTIVE,
            "sampled-data control on adaptive steps runs in batches (fxt_jax.run_batch, "
            "fxt montecarlo, fxt compare); use rk4 or auto for one rollout",
        )
        out = adaptive_solve.rollout(params, options, plan, world, budget=chosen.requested)
        if out is not None:
            return out._replace(integrator=record)
        # auto, and the step budget ran out: the trajectory on fixed steps instead
        options = options.replace(integrator=FALLBACK)
        plan = plan_for(options, scenario, save=save, looped=True)
        record = {**record, "integrator": FALLBACK, "reason": "the adaptive step budget ran out"}
    if world is None:
        world = nominal_world(params.n, options.resolved_dtype)
    out = _rollout(params, clock(options), soft, world, plan=plan, n_steps=options.n_steps)
    return out._replace(integrator=record)


def simulate(params, t1: float = 20.0, dt: float = 1e-3, **options) -> Trajectory:
    """Simulate the closed loop of ``params`` from t0 to t1 and store the trajectory.

    Differentiable in every float leaf of ``params`` (``jax.grad`` of any scalar function of
    the result works); callable under ``jit``/``vmap`` with ``t1``, ``dt`` as Python floats.
    Keyword arguments are the other fields of :class:`fxt_jax.sim.options.SimOptions` (t0,
    integrator, eps, dtype, blowup), validated there.

    Returns:
      :class:`Trajectory` with ``summary`` metrics.
    """
    return rollout(params, SimOptions(t1=t1, dt=dt, **options), save=True).trajectory


def summarize(params, t1: float = 20.0, dt: float = 1e-3, **options) -> metrics.Summary:
    """Like :func:`simulate` but keeps only the in-scan metrics (memory O(1) in the horizon)."""
    return rollout(params, SimOptions(t1=t1, dt=dt, **options)).summary
