"""One trajectory with error-controlled steps: a ``while_loop`` to t1, and the stored
trajectory on the grid t0 + k dt interpolated from the accepted steps
(``rollout(..., integrator="adaptive")``; the steps themselves are ``fxt_jax.sim.adaptive``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from fxt_jax.errors import InputError
from fxt_jax.params.paramset import cast_params
from fxt_jax.sim import embedded
from fxt_jax.sim.adaptive import AdaptiveClock, AdaptivePlan, Lane, _flat, clock, make
from fxt_jax.sim.loop import dynamics
from fxt_jax.sim.options import AUTO, SimOptions
from fxt_jax.sim.results import Trajectory
from fxt_jax.sim.results import record as _record
from fxt_jax.sim.scenario import nominal_world


def stored(plan: AdaptivePlan, p, clk, buffer, carry: Lane, n_samples: int, world) -> dict:
    """The trajectory at t0 + k dt (k < n_samples) from the recorded accepted steps (T, Z, Q):
    each sample is the pair's own dense output of the step that holds it (the cubic Hermite
    interpolant for a pair without one), and the controller's signals are evaluated there
    (one vectorised call, not a scan)."""
    dtype = jnp.dtype(plan.dtype)
    _, unravel, _ = _flat(p, dtype)
    T, Z, Q = buffer
    u_max = world.u_max if plan.limited else None
    own = Q.ndim == 3  # (rows, 4, size): dense coefficients; (rows, size): f at the row
    T = jnp.where(jnp.arange(T.shape[0]) <= carry.acc.accepted, T, jnp.inf)
    ts = clk.t0 + jnp.arange(n_samples, dtype=dtype) * clk.dt
    ts = jnp.minimum(ts, clk.t1)

    def sample(t):
        i = jnp.clip(jnp.searchsorted(T, t, side="right") - 1, 0, T.shape[0] - 2)
        ok = jnp.isfinite(T[i + 1])
        h = jnp.where(ok, T[i + 1] - T[i], 1.0)
        s = jnp.where(ok, jnp.clip((t - T[i]) / h, 0.0, 1.0), 0.0)
        if own:
            inside = embedded.dense(Z[i], Q[i + 1], s)
        else:
            inside = embedded.hermite(Z[i], Z[i + 1], Q[i], Q[i + 1], h, s)
        z = jnp.where(ok, inside, Z[i])
        y, effort = unravel(z)
        signals = dynamics(t, y, p, u_max, plan.anti_windup)[1]
        return _record(p, y, signals, effort, t < carry.acc.t_fail)

    return ts, jax.vmap(sample)(ts)


@functools.partial(jax.jit, static_argnames=("plan", "n_samples"))
def _rollout(p, clk: AdaptiveClock, world, *, plan: AdaptivePlan, n_samples: int):
    p = cast_params(p, jnp.dtype(plan.dtype))
    start, _, finish, solve = make(plan)
    buffer = None
    if plan.save:
        z0 = start(p).z
        rows = plan.max_steps + 1
        own = embedded.PAIRS[plan.pair].dense is not None and not plan.looped
        per_row = (4,) + z0.shape if own else z0.shape
        buffer = (
            jnp.full((rows,), jnp.inf, z0.dtype),
            jnp.zeros((rows,) + z0.shape, z0.dtype),
            jnp.zeros((rows,) + per_row, z0.dtype),
        )
    carry, buffer = solve(p, clk, buffer, world)
    out = finish(p, carry, clk, world=world)
    trajectory = None
    if plan.save:
        ts, recs = stored(plan, p, clk, buffer, carry, n_samples, world)
        trajectory = Trajectory(t=ts, summary=out.summary, **recs)
    steps = {"accepted": carry.acc.accepted, "rejected": carry.acc.rejected}
    return out._replace(trajectory=trajectory), steps, carry.done


def rollout(params, options: SimOptions, plan: AdaptivePlan, world=None, *, budget: str):
    """One trajectory with error-controlled steps: the metrics, the accepted and rejected
    step counts (``Rollout.steps``) and, with ``plan.save``, the trajectory on the grid
    t0 + k dt from the pair's dense output. When the step budget (``SimOptions.max_steps``)
    runs out before t1: None where ``budget`` is ``"auto"`` (the caller runs fixed steps
    instead), an InputError naming the budget otherwise."""
    if world is None:
        world = nominal_world(params.n, options.resolved_dtype)
    n_samples = options.n_steps + 1 if plan.save else 0
    out, steps, done = _rollout(params, clock(options), world, plan=plan, n_samples=n_samples)
    if not isinstance(done, jax.core.Tracer) and not bool(done):
        if budget == AUTO:
            return None
        raise InputError(
            "SimOptions.max_steps",
            options.max_steps,
            f"the trajectory did not reach t1 = {options.t1:g} within this many attempted "
            "steps; raise it, loosen rtol/atol, or let the integrator be auto (it finishes "
            "such a run on fixed steps)",
        )
    return out._replace(steps=steps)
