"""The scan: the closed loop stepped under ``lax.scan``, jitted once per shape.

``rollout`` is the one place that scans. Structure (plant, controller, rule layout, number
of steps, integrator, whether to store the trajectory) is static; every number (gains, x0,
dt, t0, eps, blow-up bound) is traced, so changing them does not recompile.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from fxt_jax import metrics
from fxt_jax.closed_loop import LoopState, cast_params, component_magnitudes, dynamics, initial_state, theta_norms
from fxt_jax.integrators import INTEGRATORS
from fxt_jax.numerics import is_exploded

DEFAULT_BLOWUP = 1e6
CHECKPOINTS = ("none", "step", "nested")
TRACE_COUNT = {"rollout": 0}  # incremented each time the scan is traced (retracing tests)


class Trajectory(NamedTuple):
    """A stored closed-loop trajectory at t_k = t0 + k dt, k = 0..N (N + 1 samples).

    Arrays: t (N+1,), x (N+1, n), u (N+1,), chi_hat (N+1,), psi_hat (N+1, n),
    phi (N+1, n), vartheta (N+1, n), theta_norm (N+1, n) (||theta_hat_i||),
    effort (N+1,) (running integral of u^2), alive (N+1,) (False after divergence; the
    state is frozen at its last good value there); summary: :class:`metrics.Summary`.
    """

    t: jnp.ndarray
    x: jnp.ndarray
    u: jnp.ndarray
    chi_hat: jnp.ndarray
    psi_hat: jnp.ndarray
    phi: jnp.ndarray
    vartheta: jnp.ndarray
    theta_norm: jnp.ndarray
    effort: jnp.ndarray
    alive: jnp.ndarray
    summary: metrics.Summary


def default_dtype():
    """float64 when ``jax_enable_x64`` is on, else float32."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


def n_steps_for(t1: float, dt: float, t0: float = 0.0) -> int:
    """Number of steps N with t0 + N dt = t1; ValueError unless dt divides the horizon."""
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt = {dt!r}: must be a positive number")
    if not t1 > t0:
        raise ValueError(f"t1 = {t1!r}: must be greater than t0 = {t0!r}")
    n = round((t1 - t0) / dt)
    if n < 1 or abs(n * dt - (t1 - t0)) > 1e-9 * max(1.0, abs(t1 - t0)):
        raise ValueError(f"dt = {dt!r} does not divide the horizon t1 - t0 = {t1 - t0!r} into whole steps")
    return n


def _augmented(p, blowup, unravel):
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
        dy, signals = dynamics(t, y, p)
        return ravel_pytree((dy, jnp.square(signals.u)))[0], signals

    return f


def _record(y: LoopState, signals, effort, alive):
    return {
        "x": y.x,
        "u": signals.u,
        "chi_hat": y.chi_hat,
        "psi_hat": y.psi_hat,
        "phi": y.phi,
        "vartheta": signals.vartheta,
        "theta_norm": theta_norms(y),
        "effort": effort,
        "alive": alive,
    }


class Carry(NamedTuple):
    """What the scan carries: the flat state z = ravel(loop state, effort) and the metrics."""

    z: jnp.ndarray
    acc: metrics.Accumulator
    sacc: metrics.SoftAccumulator | None


def _flat_initial(p, dtype):
    """(z0, unravel): the flat initial state (loop state, effort = 0) and z -> (LoopState, effort)."""
    return ravel_pytree((initial_state(p, dtype), jnp.zeros((), dtype)))


def start(p, dtype, soft=None) -> Carry:
    """The carry at t0: the initial loop state (see ``initial_state``), zero effort, empty metrics.

    ``p`` must already be cast to ``dtype`` (``cast_params``).
    """
    z0 = _flat_initial(p, dtype)[0]
    return Carry(z0, metrics.init_accumulator(p.n, dtype), metrics.init_soft(dtype) if soft is not None else None)


def advance(p, carry: Carry, k0, dt, t0, eps, blowup, tail_start, soft=None, *, n_steps: int, integrator: str,
            save: bool, dtype, checkpoint: str = "none"):
    """Steps k0 .. k0 + n_steps - 1 of the scan (t_k = t0 + k dt); returns (carry, outputs).

    Running the horizon in one call or in consecutive segments gives the same numbers, which is
    what lets the Monte-Carlo driver drop diverged samples between segments.
    ``p`` and the numbers must already be cast to ``dtype``.
    """
    step = INTEGRATORS[integrator]
    unravel = _flat_initial(p, dtype)[1]
    f = _augmented(p, blowup, unravel)

    def body(carry, k):
        z, acc, sacc = carry
        y, effort = unravel(z)
        t = t0 + k.astype(dtype) * dt
        # double where: a diverged trajectory steps from the resting state 0 (finite
        # everywhere), so its discarded step has finite partials and adds 0, not NaN, to any
        # gradient
        z_next, signals = step(f, t, jnp.where(acc.alive, z, 0.0), dt)
        if soft is not None:
            sacc = metrics.soft_accumulate(sacc, acc.alive, t, dt, y.x, _runaway_magnitude(y), signals.u, eps, soft)
        acc = metrics.accumulate(acc, k, y.x, signals.u, t >= tail_start, eps)
        # the effort entry (last) is a running integral, not a state: only a non-finite value
        # counts there
        failed = is_exploded(z_next[:-1], blowup) | ~jnp.isfinite(z_next[-1])
        out = _record(y, signals, effort, acc.alive) if save else None
        acc = metrics.record_failure(acc, failed, t + dt)
        return Carry(jnp.where(acc.alive, z_next, z), acc, sacc), out

    ks = jnp.asarray(k0, jnp.int32) + jnp.arange(n_steps, dtype=jnp.int32)
    if checkpoint == "nested":
        return _checkpointed_scan(body, carry, ks)
    return jax.lax.scan(jax.checkpoint(body) if checkpoint == "step" else body, carry, ks)


def _checkpointed_scan(body, carry, ks):
    """``lax.scan(body, carry, ks)`` with two-level checkpointing for reverse mode.

    The steps are scanned in blocks of about sqrt(N); each block is rematerialised in the
    backward pass and, inside it, each step. Reverse-mode memory is then about 2 sqrt(N)
    carries (not N carries, and not N steps' intermediates), for one extra forward pass.
    """
    n = ks.shape[0]
    block = max(1, math.isqrt(n))
    n_blocks = n // block
    step = jax.checkpoint(body)
    carry, outs = jax.lax.scan(jax.checkpoint(lambda c, kb: jax.lax.scan(step, c, kb)), carry,
                               ks[: n_blocks * block].reshape(n_blocks, block))
    outs = jax.tree_util.tree_map(lambda a: a.reshape((n_blocks * block,) + a.shape[2:]), outs)
    if n_blocks * block == n:
        return carry, outs
    carry, tail = jax.lax.scan(step, carry, ks[n_blocks * block:])
    return carry, jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), outs, tail)


def finish(p, carry: Carry, dt, t0, eps, soft=None, *, n_steps: int, dtype):
    """Fold the final sample t_N into the metrics: (summary, soft accumulator, y_N, signals_N)."""
    y_n, effort_n = _flat_initial(p, dtype)[1](carry.z)
    t_n = t0 + n_steps * dt
    signals_n = dynamics(t_n, y_n, p)[1]
    acc, sacc = carry.acc, carry.sacc
    if soft is not None:
        sacc = metrics.soft_accumulate(sacc, acc.alive, t_n, dt, y_n.x, _runaway_magnitude(y_n), signals_n.u, eps, soft)
    acc = metrics.accumulate(acc, n_steps, y_n.x, signals_n.u, True, eps)
    # a diverged trajectory is frozen at its last good state, so y_n is where it ran away from
    growth = component_magnitudes(y_n) / (1.0 + component_magnitudes(initial_state(p, dtype)))
    summary = metrics.finalize(acc, effort_n, n_steps, t0, dt, growth)
    return summary, sacc, (y_n, effort_n, signals_n, acc.alive)


def _rollout(p, dt, t0, eps, blowup, soft=None, *, n_steps: int, integrator: str, save: bool, dtype,
             checkpoint: str = "none"):
    """The scan. With ``soft`` (a :class:`metrics.SoftSettings`) it also returns the smooth
    surrogates. ``checkpoint`` places rematerialisation for reverse mode (CHECKPOINTS):
    ``"none"`` stores every step's intermediates, ``"step"`` one carry per step, ``"nested"``
    about 2 sqrt(n_steps) carries (:func:`_checkpointed_scan`)."""
    TRACE_COUNT["rollout"] += 1
    p = cast_params(p, dtype)
    dt, t0, eps, blowup = (jnp.asarray(v, dtype) for v in (dt, t0, eps, blowup))
    tail_start = t0 + 0.9 * n_steps * dt
    carry, outs = advance(p, start(p, dtype, soft), 0, dt, t0, eps, blowup, tail_start, soft, n_steps=n_steps,
                          integrator=integrator, save=save, dtype=dtype, checkpoint=checkpoint)
    summary, sacc, last_sample = finish(p, carry, dt, t0, eps, soft, n_steps=n_steps, dtype=dtype)
    if soft is not None:
        return summary, sacc
    if not save:
        return summary
    y_n, effort_n, signals_n, alive_n = last_sample
    last = _record(y_n, signals_n, effort_n, alive_n)
    stacked = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), outs, last)
    t = t0 + jnp.arange(n_steps + 1, dtype=dtype) * dt
    return Trajectory(t=t, summary=summary, **stacked)


def _runaway_magnitude(y: LoopState):
    """max(|x_i|, |chi_hat|): what grows without bound when the loop escapes (DESIGN.md)."""
    return jnp.maximum(jnp.max(jnp.abs(y.x)), jnp.abs(y.chi_hat))


rollout = jax.jit(_rollout, static_argnames=("n_steps", "integrator", "save", "dtype", "checkpoint"))
rollout.__doc__ = """Jitted scan of the closed loop; see :func:`simulate` for the arguments."""


def _check_integrator(integrator):
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator = {integrator!r}: choose one of {sorted(INTEGRATORS)}")


def simulate(params, t1: float = 20.0, dt: float = 1e-3, *, t0: float = 0.0, integrator: str = "rk4",
             eps: float = 0.02, blowup: float = DEFAULT_BLOWUP, dtype=None) -> Trajectory:
    """Simulate the closed loop of ``params`` from t0 to t1 and store the trajectory.

    Differentiable in every float leaf of ``params`` (``jax.grad`` of any scalar function of
    the result works); callable under ``jit``/``vmap`` with ``t1``, ``dt`` as Python floats.

    Args:
      params: a :class:`fxt_jax.params.ParamSet`.
      t1, dt, t0: horizon and fixed step (dt must divide t1 - t0).
      integrator: ``"rk4"`` (default) or ``"euler"``.
      eps: settling band for the metrics.
      blowup: a state component beyond this magnitude counts as divergence.
      dtype: float64 or float32 (default: float64 if x64 is enabled).

    Returns:
      :class:`Trajectory` with ``summary`` metrics.
    """
    _check_integrator(integrator)
    return rollout(params, dt, t0, eps, blowup, n_steps=n_steps_for(t1, dt, t0), integrator=integrator,
                   save=True, dtype=jnp.dtype(dtype or default_dtype()))


def summarize(params, t1: float = 20.0, dt: float = 1e-3, *, t0: float = 0.0, integrator: str = "rk4",
              eps: float = 0.02, blowup: float = DEFAULT_BLOWUP, dtype=None) -> metrics.Summary:
    """Like :func:`simulate` but keeps only the in-scan metrics (memory O(1) in the horizon)."""
    _check_integrator(integrator)
    return rollout(params, dt, t0, eps, blowup, n_steps=n_steps_for(t1, dt, t0), integrator=integrator,
                   save=False, dtype=jnp.dtype(dtype or default_dtype()))
