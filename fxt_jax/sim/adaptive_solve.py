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
from fxt_jax.sim.adaptive import AdaptiveClock, AdaptivePlan, Lane, _flat, clock, make, plan_for
from fxt_jax.sim.loop import dynamics
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.results import Rollout, Trajectory
from fxt_jax.sim.results import record as _record


def stored(plan: AdaptivePlan, p, clk, buffer, carry: Lane, n_samples: int) -> dict:
    """The trajectory at t0 + k dt (k < n_samples) from the recorded accepted steps (T, Z, K):
    each sample is the Hermite interpolant of the step that holds it, and the controller's
    signals are evaluated there (one vectorised call, not a scan)."""
    dtype = jnp.dtype(plan.dtype)
    _, unravel, _ = _flat(p, dtype)
    T, Z, K = buffer
    T = jnp.where(jnp.arange(T.shape[0]) <= carry.acc.accepted, T, jnp.inf)
    ts = clk.t0 + jnp.arange(n_samples, dtype=dtype) * clk.dt
    ts = jnp.minimum(ts, clk.t1)

    def sample(t):
        i = jnp.clip(jnp.searchsorted(T, t, side="right") - 1, 0, T.shape[0] - 2)
        ok = jnp.isfinite(T[i + 1])
        h = jnp.where(ok, T[i + 1] - T[i], 1.0)
        s = jnp.where(ok, jnp.clip((t - T[i]) / h, 0.0, 1.0), 0.0)
        z = jnp.where(ok, embedded.hermite(Z[i], Z[i + 1], K[i], K[i + 1], h, s), Z[i])
        y, effort = unravel(z)
        signals = dynamics(t, y, p)[1]
        return _record(p, y, signals, effort, t < carry.acc.t_fail)

    return ts, jax.vmap(sample)(ts)


@functools.partial(jax.jit, static_argnames=("plan", "n_samples"))
def _rollout(p, clk: AdaptiveClock, *, plan: AdaptivePlan, n_samples: int):
    p = cast_params(p, jnp.dtype(plan.dtype))
    start, _, finish, solve = make(plan)
    buffer = None
    if plan.save:
        z0 = start(p).z
        rows = plan.max_steps + 1
        buffer = (
            jnp.full((rows,), jnp.inf, z0.dtype),
            jnp.zeros((rows,) + z0.shape, z0.dtype),
            jnp.zeros((rows,) + z0.shape, z0.dtype),
        )
    carry, buffer = solve(p, clk, buffer)
    out = finish(p, carry, clk)
    trajectory = None
    if plan.save:
        ts, recs = stored(plan, p, clk, buffer, carry, n_samples)
        trajectory = Trajectory(t=ts, summary=out.summary, **recs)
    steps = {"accepted": carry.acc.accepted, "rejected": carry.acc.rejected}
    return out._replace(trajectory=trajectory), steps, carry.done


def rollout(params, options: SimOptions, *, save: bool = False) -> Rollout:
    """One trajectory with error-controlled steps (``SimOptions.integrator = "adaptive"``):
    the metrics, the accepted and rejected step counts (``Rollout.steps``) and, with ``save``,
    the trajectory on the grid t0 + k dt, interpolated from the accepted steps."""
    plan = plan_for(options, save=save)
    out, steps, done = _rollout(
        params, clock(options), plan=plan, n_samples=options.n_steps + 1 if save else 0
    )
    if not isinstance(done, jax.core.Tracer) and not bool(done):
        raise InputError(
            "SimOptions.max_steps",
            options.max_steps,
            f"the trajectory did not reach t1 = {options.t1:g} within this many attempted "
            "steps; raise it or loosen rtol/atol",
        )
    return out._replace(steps=steps)
