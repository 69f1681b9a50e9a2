"""Trajectory metrics, accumulated inside the scan so that no trajectory has to be stored.

Definitions (eps = 0.02 by default; samples at t_k = t0 + k dt, k = 0..N):

* settling_time: the first sample time after the last sample with max_i |x_i| > eps
  (0 if it never leaves the band); status ``not_settled`` and settling_time = t1 when the
  final sample is outside the band.
* final_abs: |x_i(t1)| (the paper's "precision at 20 s"); tail_max: max |x_i| over the last
  10% of the horizon.
* effort: integral of u^2 dt, integrated by the same integrator as the state.
* peak_u: max |u| over the samples.
* status: ``settled`` | ``not_settled`` | ``diverged``; ``t_fail`` is the time of the first
  state that is non-finite or exceeds the blow-up bound (inf if none). After a failure the
  state is frozen and later samples count for nothing.
* runaway: for a diverged trajectory, the state component that grew most, relative to its
  start, by the last good state: argmax |v(t_fail-)| / (1 + |v(0)|) over x_i, chi_hat,
  ||theta_hat_i||, Psi_hat_i, phi_i (``closed_loop.component_names``); -1 otherwise.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from fxt_jax.closed_loop import component_names

STATUS_NAMES = ("settled", "not_settled", "diverged")
SETTLED, NOT_SETTLED, DIVERGED = range(3)


class Accumulator(NamedTuple):
    """Running metrics carried through the scan (one trajectory; vmapped for many)."""

    alive: jnp.ndarray  # bool: no failure so far
    t_fail: jnp.ndarray  # time of the first failed state, inf if none
    last_outside: jnp.ndarray  # int32: last sample index with max|x| > eps, -1 if none
    peak_u: jnp.ndarray
    tail_max: jnp.ndarray  # (n,)
    final_abs: jnp.ndarray  # (n,)
    runaway: jnp.ndarray  # int32 index into closed_loop.component_names, -1 if none


class Summary(NamedTuple):
    """Per-trajectory metrics; every field is finite except t_fail (inf when not diverged)."""

    status: jnp.ndarray  # int32, index into STATUS_NAMES
    settling_time: jnp.ndarray
    effort: jnp.ndarray
    peak_u: jnp.ndarray
    final_abs: jnp.ndarray  # (n,)
    tail_max: jnp.ndarray  # (n,)
    t_fail: jnp.ndarray
    runaway: jnp.ndarray


def init_accumulator(n: int, dtype) -> Accumulator:
    return Accumulator(
        alive=jnp.asarray(True),
        t_fail=jnp.asarray(jnp.inf, dtype),
        last_outside=jnp.asarray(-1, jnp.int32),
        peak_u=jnp.asarray(0.0, dtype),
        tail_max=jnp.zeros((n,), dtype),
        final_abs=jnp.zeros((n,), dtype),
        runaway=jnp.asarray(-1, jnp.int32),
    )


def accumulate(acc: Accumulator, k, x_k, u_k, in_tail, eps) -> Accumulator:
    """Fold sample k (state ``x_k``, control ``u_k``) into ``acc`` if the trajectory is alive."""
    abs_x = jnp.abs(x_k)
    alive = acc.alive
    outside = alive & (jnp.max(abs_x) > eps)
    return acc._replace(
        last_outside=jnp.where(outside, jnp.asarray(k, jnp.int32), acc.last_outside),
        peak_u=jnp.where(alive, jnp.maximum(acc.peak_u, jnp.abs(u_k)), acc.peak_u),
        tail_max=jnp.where(alive & in_tail, jnp.maximum(acc.tail_max, abs_x), acc.tail_max),
        final_abs=jnp.where(alive, abs_x, acc.final_abs),
    )


def record_failure(acc: Accumulator, failed_now, t_next, growth) -> Accumulator:
    """Mark the trajectory diverged at ``t_next`` if ``failed_now`` and it was alive.

    ``growth`` is the vector |v| / (1 + |v(0)|) of the last good state's components.
    """
    newly = acc.alive & failed_now
    return acc._replace(
        alive=acc.alive & ~failed_now,
        t_fail=jnp.where(newly, t_next, acc.t_fail),
        runaway=jnp.where(newly, jnp.argmax(growth).astype(jnp.int32), acc.runaway),
    )


def finalize(acc: Accumulator, effort, n_steps: int, t0, dt) -> Summary:
    """Turn the running accumulator into a :class:`Summary` (statuses as ints)."""
    settled = acc.last_outside < n_steps
    status = jnp.where(~acc.alive, DIVERGED, jnp.where(settled, SETTLED, NOT_SETTLED)).astype(jnp.int32)
    settling = t0 + (acc.last_outside + 1).astype(effort.dtype) * dt
    horizon = t0 + n_steps * dt
    return Summary(
        status=status,
        settling_time=jnp.where(status == SETTLED, settling, horizon),
        effort=effort,
        peak_u=acc.peak_u,
        final_abs=acc.final_abs,
        tail_max=acc.tail_max,
        t_fail=acc.t_fail,
        runaway=acc.runaway,
    )


def summary_to_dict(s: Summary) -> dict:
    """JSON-ready metrics of one trajectory (snake_case keys, status as a string)."""
    status = STATUS_NAMES[int(s.status)]
    t_fail = float(s.t_fail)
    runaway = int(s.runaway)
    names = component_names(int(np.shape(s.final_abs)[0]))
    return {
        "status": status,
        "settling_time": float(s.settling_time),
        "effort": float(s.effort),
        "peak_u": float(s.peak_u),
        "final_abs": [float(v) for v in np.asarray(s.final_abs)],
        "tail_max": [float(v) for v in np.asarray(s.tail_max)],
        "diverged_at": t_fail if np.isfinite(t_fail) else None,
        "runaway": names[runaway] if runaway >= 0 else None,
    }
