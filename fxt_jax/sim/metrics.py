"""Trajectory metrics, accumulated inside the scan so that no trajectory has to be stored.

Definitions (eps = 0.02 by default; samples at t_k = t0 + k dt, k = 0..N):

* settling_time: the first sample time after the last sample with max_i |x_i| > eps
  (0 if it never leaves the band); status ``not_settled`` and settling_time = t1 when the
  final sample is outside the band. With ``SimOptions.settle = "crossing"`` the time is
  instead where log max_i |x_i|, interpolated linearly between that last outside sample and
  the next, crosses log eps (so it does not move in steps of dt).
* final_abs: |x_i(t1)| (the paper's "precision at 20 s"); tail_max: max |x_i| over the last
  10% of the horizon. For a diverged trajectory both are of its last good state (|x0| when
  it is diverged at t0: its state is frozen at the start), and tail_max is never below
  final_abs (the frozen state stands for the rest of the horizon).
* effort: integral of u^2 dt, integrated by the same integrator as the state.
* peak_u: max |u| over the samples.
* status: ``settled`` | ``not_settled`` | ``diverged``; ``t_fail`` is the time of the first
  state that is non-finite or exceeds the blow-up bound (inf if none). After a failure the
  state is frozen and later samples count for nothing.
* saturation_fraction: the fraction of samples (while alive) at which the commanded control
  exceeded the actuator limit (0 without one); chattering: the total variation of the
  applied control per second of horizon (docs/scenarios.md).
* runaway: for a diverged trajectory, the state component that grew most, relative to its
  start, by the last good state: argmax |v(t_fail-)| / (1 + |v(0)|) over x_i, chi_hat,
  ||theta_hat_i||, Psi_hat_i, phi_i (``fxt_jax.sim.diagnostics.component_names``); -1 otherwise.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.model.numerics import is_exploded
from fxt_jax.sim.diagnostics import component_names
from fxt_jax.sim.options import Clock


class Status(enum.IntEnum):
    """Outcome of one trajectory; the int values are what the scan stores."""

    SETTLED = 0
    NOT_SETTLED = 1
    DIVERGED = 2

    @property
    def label(self) -> str:
        """``settled`` | ``not_settled`` | ``diverged`` (as written to JSON)."""
        return self.name.lower()


STATUS_NAMES = tuple(s.label for s in Status)


class Accumulator(NamedTuple):
    """Running metrics carried through the scan (one trajectory; vmapped for many)."""

    alive: jnp.ndarray  # bool: no failure so far
    t_fail: jnp.ndarray  # time of the first failed state, inf if none
    last_outside: jnp.ndarray  # int32: last sample index with max|x| > eps, -1 if none
    m_outside: jnp.ndarray  # max|x| at that sample
    m_after: jnp.ndarray  # max|x| at the sample after it (once there is one)
    peak_u: jnp.ndarray
    tail_max: jnp.ndarray  # (n,)
    final_abs: jnp.ndarray  # (n,)
    samples: jnp.ndarray  # int32: samples folded in while alive
    saturated: jnp.ndarray  # int32: of those, samples with |u_command| > u_max
    variation_u: jnp.ndarray  # total variation of u over the samples
    last_u: jnp.ndarray  # u of the previous sample


class Summary(NamedTuple):
    """Per-trajectory metrics; every field is finite except t_fail (inf when not diverged)."""

    status: jnp.ndarray  # int32, a Status value
    settling_time: jnp.ndarray
    effort: jnp.ndarray
    peak_u: jnp.ndarray
    final_abs: jnp.ndarray  # (n,)
    tail_max: jnp.ndarray  # (n,)
    t_fail: jnp.ndarray
    runaway: jnp.ndarray
    saturation_fraction: jnp.ndarray  # fraction of samples with the actuator saturated
    chattering: jnp.ndarray  # total variation of u per second


def init_accumulator(n: int, dtype) -> Accumulator:
    return Accumulator(
        alive=jnp.asarray(True),
        t_fail=jnp.asarray(jnp.inf, dtype),
        last_outside=jnp.asarray(-1, jnp.int32),
        m_outside=jnp.asarray(0.0, dtype),
        m_after=jnp.asarray(0.0, dtype),
        peak_u=jnp.asarray(0.0, dtype),
        tail_max=jnp.zeros((n,), dtype),
        final_abs=jnp.zeros((n,), dtype),
        samples=jnp.asarray(0, jnp.int32),
        saturated=jnp.asarray(0, jnp.int32),
        variation_u=jnp.asarray(0.0, dtype),
        last_u=jnp.asarray(0.0, dtype),
    )


def accumulate(acc: Accumulator, k, x_k, u_k, in_tail, eps, saturated=False) -> Accumulator:
    """Fold sample k (state ``x_k``, applied control ``u_k``, whether the actuator saturates)
    into ``acc`` if the trajectory is alive."""
    abs_x = jnp.abs(x_k)
    alive = acc.alive
    m_k = jnp.max(abs_x)
    outside = alive & (m_k > eps)
    just_after = alive & ~outside & (acc.last_outside == k - 1)
    step_u = jnp.where(alive & (acc.samples > 0), jnp.abs(u_k - acc.last_u), 0.0)
    return acc._replace(
        samples=acc.samples + alive.astype(jnp.int32),
        saturated=acc.saturated + (alive & saturated).astype(jnp.int32),
        variation_u=acc.variation_u + step_u,
        last_u=jnp.where(alive, u_k, acc.last_u),
        last_outside=jnp.where(outside, jnp.asarray(k, jnp.int32), acc.last_outside),
        m_outside=jnp.where(outside, m_k, acc.m_outside),
        m_after=jnp.where(just_after, m_k, acc.m_after),
        peak_u=jnp.where(alive, jnp.maximum(acc.peak_u, jnp.abs(u_k)), acc.peak_u),
        tail_max=jnp.where(alive & in_tail, jnp.maximum(acc.tail_max, abs_x), acc.tail_max),
        # a trajectory diverged at t0 never folds a sample: its first (frozen) state stands
        final_abs=jnp.where(alive | (acc.samples == 0), abs_x, acc.final_abs),
    )


def record_failure(acc: Accumulator, failed_now, t_next) -> Accumulator:
    """Mark the trajectory diverged at ``t_next`` if ``failed_now`` and it was alive."""
    newly = acc.alive & failed_now
    return acc._replace(alive=acc.alive & ~failed_now, t_fail=jnp.where(newly, t_next, acc.t_fail))


def finalize(acc: Accumulator, effort, n_steps: int, growth, clk: Clock) -> Summary:
    """Turn the running accumulator into a :class:`Summary` (statuses as ints).

    ``growth`` is |v| / (1 + |v(0)|) for the components of the final state, which for a
    diverged trajectory is its last good state (it is frozen there). With ``clk.crossing``
    the settling time is the interpolated band crossing (module docstring).
    """
    t0, dt, eps, crossing = clk.t0, clk.dt, clk.eps, clk.crossing
    settled = acc.last_outside < n_steps
    status = jnp.where(
        ~acc.alive,
        int(Status.DIVERGED),
        jnp.where(settled, int(Status.SETTLED), int(Status.NOT_SETTLED)),
    )
    status = status.astype(jnp.int32)
    step = jnp.where(crossing & (acc.last_outside >= 0), crossing_fraction(acc, eps), 1.0)
    settling = t0 + (acc.last_outside.astype(effort.dtype) + step) * dt
    horizon = t0 + n_steps * dt
    return Summary(
        status=status,
        settling_time=jnp.where(status == int(Status.SETTLED), settling, horizon),
        effort=effort,
        peak_u=acc.peak_u,
        final_abs=acc.final_abs,
        tail_max=jnp.where(acc.alive, acc.tail_max, jnp.maximum(acc.tail_max, acc.final_abs)),
        t_fail=acc.t_fail,
        runaway=jnp.where(acc.alive, -1, jnp.argmax(growth)).astype(jnp.int32),
        saturation_fraction=acc.saturated / jnp.maximum(acc.samples, 1).astype(effort.dtype),
        chattering=acc.variation_u / (n_steps * dt),
    )


def crossing_fraction(acc: Accumulator, eps):
    """Where in (0, 1] of the step after the last outside sample log max|x| crosses log eps
    (linear interpolation of the log; 1 when the next sample's value is not usable)."""
    tiny = jnp.finfo(acc.m_outside.dtype).tiny
    lo = jnp.log(jnp.maximum(acc.m_after, tiny))
    hi = jnp.log(jnp.maximum(acc.m_outside, tiny))
    drop = hi - lo
    safe = jnp.where(drop > 0, drop, 1.0)
    return jnp.where(drop > 0, jnp.clip((hi - jnp.log(eps)) / safe, 0.0, 1.0), 1.0)


def summary_to_dict(s: Summary, controller: str = "fixed-time") -> dict:
    """JSON-ready metrics of one trajectory (snake_case keys, status as a string; the runaway
    component named as ``controller``'s)."""
    status = Status(int(s.status)).label
    t_fail = float(s.t_fail)
    runaway = int(s.runaway)
    names = component_names(int(np.shape(s.final_abs)[0]), controller)
    return {
        "status": status,
        "settling_time": float(s.settling_time),
        "effort": float(s.effort),
        "peak_u": float(s.peak_u),
        "final_abs": [float(v) for v in np.asarray(s.final_abs)],
        "tail_max": [float(v) for v in np.asarray(s.tail_max)],
        "diverged_at": t_fail if np.isfinite(t_fail) else None,
        "runaway": names[runaway] if runaway >= 0 else None,
        "saturation_fraction": float(s.saturation_fraction),
        "chattering": float(s.chattering),
    }


def observe(acc, sacc, k, t_k, x_k, magnitude, u_k, saturated, clk: Clock, soft=None):
    """Fold sample k (time ``t_k``, state ``x_k``, applied control ``u_k``) into the exact
    metrics and, with ``soft``, the smooth surrogates (``magnitude``: what the soft "alive"
    watches, :func:`fxt_jax.sim.diagnostics.runaway_magnitude`); what every loop does at every
    sample. Returns (acc, sacc)."""
    if soft is not None:
        sacc = soft_accumulate(sacc, acc.alive, t_k, x_k, magnitude, u_k, clk, soft)
    acc = accumulate(acc, k, x_k, u_k, t_k >= clk.tail_start, clk.eps, saturated)
    return acc, sacc


def failed_at(z, u, clk: Clock):
    """Whether sample t_k fails before any step is taken from it: the control ``u`` is not
    finite, or the flat state ``z`` (last entry the effort) is already beyond the blow-up
    bound (only possible at t0: later states are checked by :func:`commit_step`)."""
    return ~jnp.isfinite(u) | is_exploded(z[:-1], clk.blowup)


def commit_step(acc, z, z_next, t_next, clk: Clock):
    """Accept the step z -> ``z_next`` (flat state whose last entry is the effort integral)
    unless it fails: a non-finite entry or a state beyond the blow-up bound marks the
    trajectory diverged at ``t_next`` and freezes it at ``z`` (double ``where``, so the
    discarded step adds 0, not NaN, to a gradient). Returns (state, acc)."""
    # the effort entry is a running integral, not a state: only a non-finite value counts
    failed = is_exploded(z_next[:-1], clk.blowup) | ~jnp.isfinite(z_next[-1])
    acc = record_failure(acc, failed, t_next)
    return jnp.where(acc.alive, z_next, z), acc


# --- smooth surrogates (for gradient-based tuning) ------------------------------------------


class SoftSettings(NamedTuple):
    """Softness of the surrogates; all traced floats.

    band: width, in e-folds of max_i |x_i| / eps, of the sigmoid that softens
      "max_i |x_i| > eps" (log scale, so that a state resting well inside the band has an
      indicator of ~0: over thousands of steps a linear-scale tail would add up).
    alive_level, alive_width: a state is softly alive while log(1 + max magnitude) is below
      log(alive_level), with a sigmoid of width ``alive_width`` (in e-folds).
    u_temperature: kappa of the log-sum-exp soft peak of |u|.
    """

    band: float = 0.03
    alive_level: float = 1e3
    alive_width: float = 1.0
    u_temperature: float = 5.0


class SoftAccumulator(NamedTuple):
    last_outside: jnp.ndarray  # soft time of the last sample outside the band
    alive_time: jnp.ndarray  # soft time spent before blowing up
    log_peak_u: jnp.ndarray  # running log-sum-exp of kappa |u|
    distance: jnp.ndarray  # integral of log(1 + max_i |x_i| / eps) dt while alive


def init_soft(dtype) -> SoftAccumulator:
    zero = jnp.zeros((), dtype)
    return SoftAccumulator(zero, zero, jnp.asarray(-jnp.inf, dtype), zero)


def log_distance(x_k, eps):
    """log(1 + max_i |x_i| / eps): how far (in e-folds) a state is from the band; 0 at the
    origin, about log(r / eps) far from it. Its time integral falls as a trajectory gets closer
    to the band, also when it never enters it, so it gives the tuner a direction from a start
    that settles nothing (where the settling surrogate is flat at t1)."""
    return jnp.log1p(jnp.max(jnp.abs(x_k)) / eps)


def soft_accumulate(
    sacc: SoftAccumulator, alive, t_k, x_k, magnitude, u_k, clk: Clock, soft: SoftSettings
):
    """Fold sample k into the smooth surrogates (frozen once the trajectory has diverged).

    The soft last exceedance follows L_k = L_{k-1} (1 - o_k) + t_k o_k with
    o_k = sigmoid(log(max_i |x_i| / eps) / band): with a hard o it is exactly the time of the
    last sample outside the band, so L + dt is the settling time; soft, it is differentiable.
    """
    dt, eps = clk.dt, clk.eps
    r = jnp.max(jnp.abs(x_k))
    o = jax.nn.sigmoid((jnp.log(r + 1e-9 * eps) - jnp.log(eps)) / soft.band)
    a = jax.nn.sigmoid((jnp.log(soft.alive_level) - jnp.log1p(magnitude)) / soft.alive_width)
    new = SoftAccumulator(
        last_outside=sacc.last_outside * (1 - o) + t_k * o,
        alive_time=sacc.alive_time + dt * a,
        log_peak_u=jnp.logaddexp(sacc.log_peak_u, soft.u_temperature * jnp.abs(u_k)),
        distance=sacc.distance + dt * log_distance(x_k, eps),
    )
    return jax.tree_util.tree_map(lambda n, o_: jnp.where(alive, n, o_), new, sacc)


def surrogate_cost(
    summary: Summary,
    soft_acc: SoftAccumulator,
    t1,
    dt,
    effort_weight=0.0,
    peak_weight=0.0,
    soft: SoftSettings = SoftSettings(),
    distance_weight=0.0,
    eps=0.02,
):
    """The smooth cost of one trajectory (or a batch, leafwise), higher is worse:

        J = S + w_e effort + w_u peak_soft + (t1 - alive_soft) + w_d D

    * S: the soft last exceedance of the band plus dt (exactly the settling time when the
      band indicator is hard), or t1 for a diverged trajectory;
    * effort: the integral of u^2 (0 for a diverged trajectory: its blow-up would swamp a
      batch);
    * peak_soft: the log-sum-exp soft maximum of |u| (only with w_u > 0);
    * alive_soft: the soft time before max(|x_i|, chi_hat) grows past ``soft.alive_level``, so
      t1 - alive_soft is about 0 for a healthy trajectory and a finite, differentiable penalty
      telling a diverging one to grow more slowly;
    * D: the mean over the horizon of log(1 + max_i |x_i| / eps) (:func:`log_distance`), the
      time after a soft divergence counted at the distance of the blow-up level, so diverging
      earlier never lowers it: a direction towards the band from anywhere (only with w_d > 0).

    The tuner minimises it; the falsifier ascends it.
    """
    diverged = summary.status == int(Status.DIVERGED)
    settle = jnp.where(diverged, t1, soft_acc.last_outside + dt)
    effort = jnp.where(diverged, 0.0, summary.effort)
    cost = settle + effort_weight * effort + (t1 - soft_acc.alive_time)
    if peak_weight:
        cost = cost + peak_weight * soft_acc.log_peak_u / soft.u_temperature
    if distance_weight:
        far = jnp.log1p(soft.alive_level / eps)
        mean_distance = (soft_acc.distance + (t1 - soft_acc.alive_time) * far) / t1
        cost = cost + distance_weight * mean_distance
    return cost
