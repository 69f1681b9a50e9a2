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
from fxt_jax.export.rig import Rig
from fxt_jax.sim.engine import rollout
from fxt_jax.sim.metrics import Status, summary_to_dict
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.scenario import ScenarioSpec, nominal_world

#: the factors x0 is scaled by, in order, to find a run that saturates
SATURATION_SCALES = (2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0, 96.0, 128.0)
#: halvings of the interval between the last scale below the limit and the first that diverges
BISECTIONS = 6


def state_layout(controller: str, n: int) -> tuple:
    """(name, width) of the controller state a golden file stores, in column order (width None
    for a scalar): the names of the stored trajectory's signals (``Controller.record``)."""
    if controller == "pid":
        return (("z", None),)
    if controller == "adrc":
        return (("zhat", n + 1),)
    if controller == "sta":
        return (("v", None),)
    return (("psi_hat", n), ("phi", n), ("chi_hat", None), ("theta_norm", n))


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


def state_columns(state: dict) -> list[str]:
    names = []
    for name, values in state.items():
        width = np.shape(values)[1] if np.ndim(values) == 2 else None
        names += [name] if width is None else [f"{name}_{i + 1}" for i in range(width)]
    return names


def columns(n: int, controller: str = "fixed-time", delay: int = 0) -> list[str]:
    """The column names of a golden file for order n and ``controller``: run, t, y_1..y_n, u,
    saturated, u_acting (with a delay), then the state of :func:`state_layout`."""
    state = []
    for name, width in state_layout(controller, n):
        state += [name] if width is None else [f"{name}_{i + 1}" for i in range(width)]
    return [*signal_columns(n, delay), *state]


def signal_columns(n: int, delay: int = 0) -> list[str]:
    """The columns before the state: run, t, y_1..y_n, u, saturated, u_acting (with a delay)."""
    acting = ["u_acting"] if delay else []
    return ["run", "t", *(f"y_{i + 1}" for i in range(n)), "u", "saturated", *acting]


def to_text(runs: list[GoldenRun], header_lines=()) -> str:
    """The golden file: ``#`` comment lines, then one row per period of every run, numbers in
    ``%.17g`` (each float64 reads back exactly)."""
    n = runs[0].y.shape[1]
    lines = [f"# {line}" for line in header_lines]
    for k, run in enumerate(runs):
        s = run.summary
        lines.append(
            f"# run {k}: {run.label}, x0 = {run.x0.tolist()}, {len(run.t)} periods, "
            f"{int(run.saturated.sum())} saturated; JAX: {s['status']}, settling time "
            f"{s['settling_time']:.6g} s, peak |u| {s['peak_u']:.6g}"
        )
    delayed = runs[0].u_acting is not None
    names = [*signal_columns(n, delayed), *state_columns(runs[0].state)]
    lines.append("# columns: " + " ".join(names))
    for k, run in enumerate(runs):
        state = np.concatenate(
            [np.asarray(v, np.float64).reshape(len(run.t), -1) for v in run.state.values()], 1
        )
        for j in range(len(run.t)):
            acting = [run.u_acting[j]] if delayed else []
            values = [run.t[j], *run.y[j], run.u[j], float(run.saturated[j]), *acting, *state[j]]
            lines.append(f"{k} " + " ".join(f"{float(v):.17g}" for v in values))
    return "\n".join(lines) + "\n"


class GoldenError(ValueError):
    """A golden file that is not what :func:`to_text` writes (bad input: exit 2)."""


def _number(token: str, where: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise GoldenError(f"{where}: {token[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise GoldenError(f"{where}: {token!r} is not a finite number")
    return value


def _rows(path, columns):
    """(names, rows) of a golden file, every row checked: as many numbers as columns, all
    finite, a whole run index that starts at 0 and steps by one, saturated 0 or 1."""
    names, rows, run = None, [], 0
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            where = f"{path}:{lineno}"
            if line.startswith("# columns:"):
                names = line.split(":", 1)[1].split()
                if columns is not None and names != list(columns):
                    raise GoldenError(
                        f"{where}: the columns {' '.join(names)} are not the export's "
                        f"({' '.join(columns)})"
                    )
                if names[:2] != ["run", "t"] or "u" not in names or "saturated" not in names:
                    raise GoldenError(f"{where}: a '# columns:' line without run, t, u, saturated")
                continue
            if line.startswith("#") or not line.strip():
                continue
            if names is None:
                raise GoldenError(f"{where}: a row before the '# columns:' line")
            tokens = line.split()
            if len(tokens) != len(names):
                raise GoldenError(
                    f"{where}: {len(tokens)} values, expected {len(names)} (the columns)"
                )
            row = [_number(token, where) for token in tokens]
            if row[0] not in ((0,) if not rows else (run, run + 1)):
                raise GoldenError(
                    f"{where}: run index {tokens[0]} after {run} (runs are numbered 0, 1, ... "
                    "in order)"
                )
            if row[names.index("saturated")] not in (0, 1):
                raise GoldenError(
                    f"{where}: saturated is 0 or 1, not {tokens[names.index('saturated')]}"
                )
            run = int(row[0])
            rows.append(row)
    if names is None or not rows:
        raise GoldenError(f"{path}: not a golden file (no '# columns:' line or no rows)")
    return names, rows


def read_text(path, columns=None) -> dict:
    """A golden file as arrays: {"run": (R,), "t": (R,), "y": (R, n), "u": (R,), "saturated":
    (R,), "u_acting": (R,) where the file has it (a delayed export's), then each state of the
    file by name: (R,) for a scalar, (R, k) for name_1..name_k}.

    Every row is checked (:class:`GoldenError` naming the file, the line and what is wrong):
    as many finite numbers as columns, runs numbered 0, 1, ... in order, saturated 0 or 1;
    with ``columns``, the file's columns must be exactly those."""
    names, rows = _rows(path, columns)
    table = np.asarray(rows, np.float64)
    n = names.index("u") - 2
    out = {
        "run": table[:, 0].astype(int),
        "t": table[:, 1],
        "y": table[:, 2 : 2 + n],
        "u": table[:, 2 + n],
        "saturated": table[:, 3 + n] > 0,
    }
    first = 4 + n
    if names[first : first + 1] == ["u_acting"]:
        out["u_acting"] = table[:, first]
        first += 1
    groups: dict = {}
    for k, name in enumerate(names[first:], start=first):
        stem, _, index = name.rpartition("_")
        key = stem if index.isdigit() and stem else name
        groups.setdefault(key, []).append((k, key != name))
    for key, cols in groups.items():
        indexed = cols[0][1]
        out[key] = table[:, [k for k, _ in cols]] if indexed else table[:, cols[0][0]]
    return out
