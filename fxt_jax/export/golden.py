"""Golden vectors: what the JAX sampled-data loop measured, commanded and held per period.

Each run is ``fxt_jax.sim.engine.rollout`` under a scenario with the export's control period
and actuator limit, noise 0, so the stored trajectory at a period start t_j = j Tc is the
controller's measurement y_j = x(t_j), the applied control u_j, and the controller's state
c_j before that period's Euler step (docs/scenarios.md, "Sampled-data control"). The rows
are what a re-implementation must reproduce when it is driven by the same measurements.

With a rig (:class:`~fxt_jax.export.rig.Rig`, docs/rig.md) the runs are the rig's: with a
delay d, u_j is the command the controller sends at t_j (``Trajectory.u_sent``) and
``u_acting`` the one acting over the period (the trajectory's u, sent d periods earlier);
with quantization, y_j is what the encoder reports, Q(x(t_j)), and every run starts on the
encoder's grid (x0 rounded to it), so the first measurement is the state itself and a
controller started from it starts as the simulation's does; a lag only moves the plant.

Runs: the parameter set's own x0 and, when that run never reaches the limit, a second one
from x0 scaled up until the actuator saturates and the loop still does not diverge
(:func:`saturating_run`: the scales :data:`SATURATION_SCALES`, then a bisection between the
largest scale that stays below the limit and the first that diverges), so the vectors hold
saturation episodes and the anti-windup weight w < 1 is exercised. Where no such start is
found (the limit is only reached by a loop that diverges, or x0 = 0), the golden runs hold
no saturation, and :class:`Saturation` says so and why: the export's output, its README and
its manifest repeat it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fxt_jax.errors import InputError
from fxt_jax.export.golden_file import (  # noqa: F401 (re-exported: the file's format)
    GoldenError,
    columns,
    read_text,
    signal_columns,
    state_columns,
    state_layout,
    to_text,
)
from fxt_jax.export.rig import Rig
from fxt_jax.sim.engine import rollout
from fxt_jax.sim.metrics import Status, summary_to_dict
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.scenario import ScenarioSpec, nominal_world

#: the factors x0 is scaled by, in order, to find a run that saturates
SATURATION_SCALES = (2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0, 96.0, 128.0)
#: halvings of the interval between the last scale below the limit and the first that diverges
BISECTIONS = 6


class GoldenRun(NamedTuple):
    """One JAX sampled-data run, one row per control period j = 0..J (t_J = t1 included).

    Attributes:
      label: ``"x0"`` or ``"x0 * S"`` (the saturating run).
      x0: its initial state (n,).
      t: period start times (J+1,).
      y: measurements (J+1, n); u: applied controls (J+1,) (with a delay: the commands sent,
        limited); saturated: |u| at the limit.
      state: the controller's state at the sample, before the period's update, by name
        (:func:`state_layout`; also readable as attributes): for the paper's laws psi_hat,
        phi (J+1, n), chi_hat (J+1,), theta_norm (J+1, n) (||theta_hat_i||); for ``pid`` z,
        for ``adrc`` zhat (J+1, n+1), for ``sta`` v.
      summary: the run's metrics (``summary_to_dict``: status, settling_time, ...).
      u_acting: with a delay, the control acting over each period (J+1,) (0 for the first d,
        then u of d periods earlier); None without one.
    """

    label: str
    x0: np.ndarray
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    saturated: np.ndarray
    state: dict
    summary: dict
    u_acting: np.ndarray | None = None

    def __getattr__(self, name):
        state = tuple.__getitem__(self, 6)
        if name in state:
            return state[name]
        raise AttributeError(f"GoldenRun has no field or state {name!r}")


def scenario(
    control_period: float, u_max=None, anti_windup: bool = True, rig: Rig = Rig()
) -> ScenarioSpec:
    """The scenario of an export: the control period, the limit (if any), the rig's knobs
    (if any), no noise."""
    knobs = {"control_period": float(control_period)}
    if u_max is not None:
        knobs["u_max"] = float(u_max)
        if not anti_windup:
            knobs["anti_windup"] = False
    return ScenarioSpec("export", {**knobs, **rig.knobs()})


def sampled_run(params, control_period, u_max=None, anti_windup=True, options=None, rig=Rig()):
    """(trajectory, substeps m) of the JAX sampled-data loop of ``params`` (float64, noise 0)
    on ``rig``."""
    from fxt_jax.plants.registry import get_plant

    options = options or SimOptions(t1=10.0, dtype="float64")
    spec = scenario(control_period, u_max, anti_windup, rig)
    spec.check(get_plant(params.plant), options.dt, options.t1)
    world = nominal_world(params.n, options.resolved_dtype)
    if u_max is not None:
        world = world._replace(u_max=np.asarray(u_max, options.resolved_dtype))
    world = world._replace(**rig.world(options.resolved_dtype))
    traj = rollout(params, options, save=True, scenario=spec, world=world).trajectory
    return traj, spec.substeps(options.dt)


def _run(params, label, control_period, u_max, anti_windup, options, rig=Rig()) -> GoldenRun:
    traj, m = sampled_run(params, control_period, u_max, anti_windup, options, rig)
    pick = lambda name: np.asarray(getattr(traj, name), np.float64)[::m]  # noqa: E731
    u = pick("u_sent") if rig.delay else pick("u")
    return GoldenRun(
        label=label,
        x0=np.asarray(params.x0, np.float64),
        t=pick("t"),
        y=rig.measured(pick("x")),
        u=u,
        saturated=(np.abs(u) >= u_max) if u_max is not None else np.zeros(u.shape, bool),
        state={name: pick(name) for name, _ in state_layout(params.controller, params.n)},
        summary=summary_to_dict(traj.summary),
        u_acting=pick("u") if rig.delay else None,
    )


class Saturation(NamedTuple):
    """Whether the golden runs of a limited export reach the limit, and the evidence.

    Attributes:
      exercised: a run saturates (the clip and the anti-windup code are compared).
      note: one sentence: which run saturates, or why none does (the largest start tried
        that stays below the limit, its peak |u|, the smallest that diverges).
    """

    exercised: bool
    note: str

    def as_dict(self) -> dict:
        return {"exercised": self.exercised, "note": self.note}


def saturating_run(params, first, control_period, u_max, anti_windup, options, rig=Rig()):
    """(the saturating run from x0 * s, or None; the :class:`Saturation`), after ``first``
    (the run from x0) stayed below the limit: the scales :data:`SATURATION_SCALES` in order,
    and after the first that diverges :data:`BISECTIONS` halvings between it and the largest
    that stayed below the limit (each start on the encoder's grid, with quantization)."""
    if not np.any(first.x0):
        return None, Saturation(False, "x0 = 0: no start to scale up until |u| reaches the limit")
    tried: dict = {}

    def attempt(scale):
        x0 = rig.measured(first.x0 * scale)
        if not all(math.isfinite(v) for v in x0):
            return None
        label = f"x0 * {scale:g}"
        run = _run(params.replace(x0=x0), label, control_period, u_max, anti_windup, options, rig)
        tried[scale] = run
        return run

    def diverged(run) -> bool:
        return run.summary["status"] == Status.DIVERGED.label

    below, above = 1.0, None  # the largest scale below the limit; the first that diverges
    for scale in SATURATION_SCALES:
        run = attempt(scale)
        if run is None:
            break
        if diverged(run):
            above = scale
            break
        if run.saturated.any():
            return run, _found(run)
        below = scale
    for _ in range(BISECTIONS if above is not None else 0):
        mid = 0.5 * (below + above)
        run = attempt(mid)
        if diverged(run):
            above = mid
        elif run.saturated.any():
            return run, _found(run)
        else:
            below = mid
    peak = tried[below].summary["peak_u"] if below in tried else first.summary["peak_u"]
    stop = (
        f"x0 * {above:g} diverges"
        if above is not None
        else f"up to x0 * {max(tried, default=1.0):g} none diverges"
    )
    return None, Saturation(
        False,
        f"no golden run reaches the limit |u| = {float(u_max):g}: the largest start tried "
        f"below it, x0 * {below:g}, peaks at |u| = {peak:.4g}, and {stop}; the clip and the "
        "anti-windup code are not compared against the simulation",
    )


def _found(run) -> Saturation:
    return Saturation(
        True, f"the run from {run.label} saturates in {int(run.saturated.sum())} periods"
    )


class GoldenSet(NamedTuple):
    """The golden runs of an export and, with a limit, their :class:`Saturation` (None
    without one)."""

    runs: list
    saturation: Saturation | None


def golden_set(
    params, control_period, u_max=None, anti_windup=True, options=None, rig: Rig = Rig()
) -> GoldenSet:
    """The golden runs of an export (module docstring): from x0, and a saturating one.

    Args:
      params: the :class:`~fxt_jax.params.ParamSet` exported (its plant closes the loop).
      control_period: Tc [s], a whole multiple of ``options.dt``.
      u_max: the actuator limit, or None.
      anti_windup: with a limit, the anti-windup weight (docs/scenarios.md).
      options: :class:`~fxt_jax.sim.options.SimOptions` of the runs (default 10 s, dt 1e-3).
      rig: the rig's delay, quantization and actuator lag (:class:`~fxt_jax.export.rig.Rig`).
    """
    options = (options or SimOptions(t1=10.0)).replace(dtype="float64")
    params = params.replace(x0=rig.measured(params.x0))  # on the encoder's grid
    first = _run(params, "x0", control_period, u_max, anti_windup, options, rig)
    if first.summary["status"] == Status.DIVERGED.label:
        raise InputError(
            "",
            None,
            f"the JAX sampled-data run from x0 = {first.x0.tolist()} diverges at "
            f"{first.summary['diverged_at']:g} s with Tc = {float(control_period):g} s: nothing "
            "to check an export against (another x0, --set x0=..., or another control period)",
        )
    if u_max is None:
        return GoldenSet([first], None)
    if first.saturated.any():
        return GoldenSet([first], _found(first))
    run, saturation = saturating_run(
        params, first, control_period, u_max, anti_windup, options, rig
    )
    return GoldenSet([first] if run is None else [first, run], saturation)


def golden_runs(
    params, control_period, u_max=None, anti_windup=True, options=None, rig: Rig = Rig()
) -> list[GoldenRun]:
    """The runs of :func:`golden_set`."""
    return golden_set(params, control_period, u_max, anti_windup, options, rig).runs
