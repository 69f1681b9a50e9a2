"""Close any controller object with the plant, integrated as the sampled-data loop does.

``close_loop(controller, params, control_period)`` runs the plant of ``params`` from its x0:
per control period the controller gets ``y_j = x(t_j)`` (``reset(y_0)`` first) and returns
u_j, which is held while the plant takes m steps of dt of the simulation's integrator (RK4),
exactly as :func:`fxt_jax.sim.sampled_data.advance` integrates it. The controller may be the
numpy :class:`~fxt_jax.export.controller.Controller`, the C header through
:class:`~fxt_jax.export.check.CController`, or any object with ``reset`` and ``step``, so
an implementation outside JAX is judged by the same metrics on the same plant: status and
settling time as :mod:`fxt_jax.sim.metrics` defines them (``settle="sample"``).

On a rig (:class:`~fxt_jax.export.rig.Rig`, docs/rig.md) the loop is the rig's, in the
plant's world: the controller gets what the encoder reports (y_j = Q(x(t_j)); ``reset``
takes x0 itself), what it returns reaches the actuator d periods later (0 before anything
has), and the plant sees the actuator's output through the lag, in the closed form the
simulation uses (:func:`fxt_jax.sim.rig.lag_output`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.errors import require
from fxt_jax.export.rig import Rig
from fxt_jax.plants.plant import plant_rhs
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim.choice import FALLBACK
from fxt_jax.sim.integrators import INTEGRATORS
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.rig import lag_output


class ClosedLoop(NamedTuple):
    """One closed-loop run at t_k = t0 + k dt, k = 0..N.

    Attributes:
      t: (N+1,); x: plant state (N+1, n); u: the control held at each t_k (N+1,), the last
        entry the one acting at t_N (with a delay: the command sent d periods earlier; before
        the lag); status: ``settled`` | ``not_settled`` |
        ``diverged``; settling_time: as :mod:`fxt_jax.sim.metrics` (t1 unless settled);
        saturated: per period, whether the controller reported a saturated command (when it
        has a ``saturated`` attribute; else all False).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: str
    settling_time: float
    saturated: np.ndarray


@functools.partial(jax.jit, static_argnames=("plant", "integrator", "m", "lagged"))
def _period(constants, t0, k0, x, u, u_start, tau, dt, blowup, *, plant, integrator, m, lagged):
    """Steps k0 .. k0 + m - 1 of the plant with u held (through the lag tau from the
    actuator's output ``u_start`` where ``lagged``): (the states after each step (m, n), the
    actuator's output at the period's end)."""
    model, step = get_plant(plant), INTEGRATORS[integrator]
    k0 = jnp.asarray(k0, jnp.int32)
    t_start = t0 + k0.astype(x.dtype) * dt  # t_j as the loop computes it

    def acting(tk):
        return lag_output(u, u_start, tau, tk - t_start) if lagged else u

    def f(tk, xk):
        return plant_rhs(model, tk, jnp.clip(xk, -blowup, blowup), acting(tk), constants), None

    def body(xk, k):
        x_next, _ = step(f, t0 + k.astype(x.dtype) * dt, xk, dt)  # t_k as the loop computes it
        return x_next, x_next

    states = jax.lax.scan(body, x, k0 + jnp.arange(m, dtype=jnp.int32))[1]
    return states, acting(t_start + m * dt)


def _times(options: SimOptions, n_steps: int) -> np.ndarray:
    return options.t0 + np.arange(n_steps + 1, dtype=np.float64) * options.dt


def close_loop(
    controller,
    params,
    control_period,
    options: SimOptions = SimOptions(t1=10.0),
    rig: Rig = Rig(),
):
    """Run ``controller`` (``reset(y0)``, ``step(y) -> u``) against the plant of ``params``.

    Args:
      controller: the object to close the loop with (module docstring).
      params: the :class:`~fxt_jax.params.ParamSet` whose plant, constants and x0 are used.
      control_period: Tc, a whole multiple of ``options.dt``.
      options: horizon, step, integrator, settling band and blow-up bound (float64); the
        plant takes fixed steps of dt (``auto`` and ``adaptive`` mean RK4 here, as a stored
        sampled-data trajectory of the simulation has them, ``fxt_jax.sim.choice``).
      rig: the rig's delay, quantization and actuator lag, applied outside the controller
        (module docstring).

    Returns:
      :class:`ClosedLoop`.
    """
    dt = options.dt
    m = round(control_period / dt)
    require(
        m >= 1 and abs(m * dt - control_period) <= 1e-9 * max(1.0, control_period),
        "control_period",
        control_period,
        f"must be a whole multiple of dt = {dt:g}",
    )
    n_steps = options.n_steps
    require(n_steps % m == 0, "SimOptions.t1", options.t1, "must be whole control periods")
    constants = {k: jnp.asarray(v, jnp.float64) for k, v in params.plant_constants.items()}
    x = np.asarray(params.x0, np.float64)
    xs, us, flags = [x], [], []
    failed_at = None
    in_flight = [0.0] * rig.delay  # sent, not yet at the actuator (nothing before t0)
    u_lag, tau = 0.0, 0.0 if rig.actuator_lag is None else rig.actuator_lag
    controller.reset(x)
    for j in range(n_steps // m):
        sent = float(controller.step(rig.measured(x)))
        flags.append(bool(getattr(controller, "saturated", False)))
        if not np.isfinite(sent):
            failed_at = j * m
            break
        in_flight.append(sent)
        u = in_flight.pop(0)
        block, u_lag = _period(
            constants,
            options.t0,
            j * m,
            x,
            u,
            u_lag,
            tau,
            dt,
            options.blowup,
            plant=params.plant,
            integrator=options.integrator if options.integrator in INTEGRATORS else FALLBACK,
            m=m,
            lagged=rig.actuator_lag is not None,
        )
        block = np.asarray(block)
        us.extend([u] * m)
        bad = ~np.all(np.isfinite(block) & (np.abs(block) <= options.blowup), axis=1)
        if bad.any():
            first = int(np.argmax(bad))
            xs.extend(block[:first])
            failed_at = j * m + first + 1
            break
        xs.extend(block)
        x = block[-1]
    if failed_at is None:  # the control at t_N (the simulation's last u), and whether it is finite
        sent = float(controller.step(rig.measured(x)))
        us.append([*in_flight, sent][0])
        failed_at = None if np.isfinite(sent) else n_steps
    x_all = np.asarray(xs)
    status, settling = _judge(x_all, failed_at, n_steps, options)
    return ClosedLoop(
        t=_times(options, n_steps)[: len(x_all)],
        x=x_all,
        u=np.asarray(us[: len(x_all)]),
        status=status,
        settling_time=settling,
        saturated=np.asarray(flags, bool),
    )


def _judge(x, failed_at, n_steps: int, options: SimOptions) -> tuple[str, float]:
    """(status, settling time) of :func:`fxt_jax.sim.metrics.finalize` for these samples."""
    horizon = options.t0 + n_steps * options.dt
    if failed_at is not None:
        return Status.DIVERGED.label, horizon
    outside = np.flatnonzero(np.max(np.abs(x), axis=1) > options.eps)
    last = int(outside[-1]) if outside.size else -1
    if last >= n_steps:
        return Status.NOT_SETTLED.label, horizon
    return Status.SETTLED.label, options.t0 + (last + 1) * options.dt
