"""The checks of an export's FMU, through FMPy (``fxt export --check DIR`` runs them when the
export has one; ``pip install -e ".[fmu]"`` installs FMPy).

* :func:`validate`: FMPy's validator on the FMU (``fmpy.validation.validate_fmu``: the XML
  schema, variable names, the model structure, start values, units).
* :class:`FMUController`: the FMU as a controller object (``reset(y0)``, ``step(y) -> u``,
  ``state``, ``saturated``, ``u_command``, ``u_acting``) driven through FMPy's
  ``FMU2Slave``: per period set y, get u, u_command, saturated (and with a delay u_acting),
  then ``doStep(t_k, Tc)``. It closes with the plant
  (:func:`fxt_jax.export.closed_loop.close_loop`) as the numpy and C controllers do.
* :func:`replay`: the golden measurements through an :class:`FMUController`, controls and
  states compared as the golden test program compares them (the max-norm difference
  relative to the run's largest |value| of each quantity).
* :func:`closed_loop`: the FMU closed with the plant of the export's set, integrated as the
  JAX sampled-data loop does (on the export's rig: its delay, quantization and lag outside
  the FMU), against the first golden run.
* :func:`check_fmu`: all three, with the export's tolerance, as one :class:`FMUCheck`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from typing import NamedTuple

import numpy as np

INSTALL = "pip install -e '.[fmu]'"


def have_fmpy() -> bool:
    """FMPy is importable."""
    try:
        import fmpy  # noqa: F401
    except ImportError:
        return False
    return True


def validate(path) -> list[str]:
    """The problems FMPy's validator finds in the FMU at ``path`` (empty: none)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(os.fspath(path)))


class FMUController:
    """The FMU at ``path`` as a controller object, through FMPy's ``FMU2Slave``.

    ``reset(y0)`` (re)starts the instance: setup at t = 0, initialisation with y = y0 (the
    controller's ``fxt_init``); ``step(y)`` sets y at t_k = k Tc, reads u (the control for
    [t_k, t_k + Tc)), ``u_command`` and ``saturated``, and calls ``doStep(t_k, Tc)`` (not
    after a non-finite u: the FMU refuses to step a controller that diverged). ``state``
    reads the controller's state at the current communication point (the golden file's
    columns, in order). ``log`` keeps the FMU's log messages; ``close()`` frees it.
    """

    def __init__(self, path, instance_name: str = "controller"):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        from fxt_jax.export.fmu import platform

        self.model = read_model_description(os.fspath(path))
        self.log: list[str] = []
        self._dir = extract(os.fspath(path))
        where = platform()
        if where is None or not os.path.isdir(os.path.join(self._dir, "binaries", where[0])):
            shutil.rmtree(self._dir, ignore_errors=True)
            raise FileNotFoundError(f"{path}: no binary for this platform (a source-only FMU)")
        byname = {v.name: v for v in self.model.modelVariables}

        def var(name):  # a variable the controller needs, or why the FMU is not usable
            if name not in byname:
                shutil.rmtree(self._dir, ignore_errors=True)
                raise ValueError(f"modelDescription.xml has no variable {name!r}")
            return byname[name]

        self.n = sum(v.causality == "input" for v in self.model.modelVariables)
        self._y = [var(f"y[{i + 1}]").valueReference for i in range(self.n)]
        self._u = [var("u").valueReference, var("u_command").valueReference]
        if "u_acting" in byname:  # an export with a delay
            self._u.append(byname["u_acting"].valueReference)
        self._sat = [var("saturated").valueReference]
        self.state_names = [v.name for v in self.model.modelVariables if v.causality == "local"]
        self._state = [byname[name].valueReference for name in self.state_names]
        self.control_period = float(var("Tc").start)

        def logger(env, name, status, category, message):
            self.log.append(message.decode("utf-8", "replace"))

        from fmpy import calloc, free
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._slave = FMU2Slave(
            guid=self.model.guid,
            unzipDirectory=self._dir,
            modelIdentifier=self.model.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self._slave.instantiate(callbacks=self._callbacks)
        self._k, self._started, self._last = 0, False, (np.nan, np.nan, False, np.nan)

    def reset(self, y0) -> None:
        s = self._slave
        if self._started:
            s.reset()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal(self._y, [float(v) for v in np.ravel(y0)])
        s.exitInitializationMode()
        self._k, self._started = 0, True

    def step(self, y) -> float:
        if not self._started:
            raise RuntimeError("FMUController.step before reset(y0)")
        s = self._slave
        s.setReal(self._y, [float(v) for v in np.ravel(y)])
        u, u_command, *acting = s.getReal(self._u)
        self._last = (u, u_command, bool(s.getBoolean(self._sat)[0]), (acting or [u])[0])
        if np.isfinite(u):
            s.doStep(
                currentCommunicationPoint=self._k * self.control_period,
                communicationStepSize=self.control_period,
            )
            self._k += 1
        return float(u)

    @property
    def u_command(self) -> float:
        return float(self._last[1])

    @property
    def saturated(self) -> bool:
        return self._last[2]

    @property
    def u_acting(self) -> float:
        """The control acting in the last step's period (its u without a delay)."""
        return float(self._last[3])

    @property
    def state(self) -> np.ndarray:
        return np.asarray(self._slave.getReal(self._state), np.float64)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._slave.terminate()
        with contextlib.suppress(Exception):
            self._slave.freeInstance()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Replay(NamedTuple):
    """The golden measurements through the FMU, as the golden test program reports them."""

    runs: int
    periods: int
    saturated: int
    flags_differ: int
    max_rel_u: float
    max_rel_state: float


def _rel(got, want) -> float:
    """||got - want||_inf / ||want||_inf (the difference itself where want is all 0)."""
    scale = float(np.max(np.abs(want))) if np.size(want) else 0.0
    d = float(np.max(np.abs(np.asarray(got) - want))) if np.size(want) else 0.0
    return d / scale if scale > 0 else d


def replay(controller: FMUController, table: dict, state_columns) -> Replay:
    """Drive ``controller`` with a golden file's measurements (``golden.read_text``): a reset
    at each run's first row, the state read before each step. Differences per run relative
    to that run's largest |value| of each quantity (u, and with a delay u_acting: the worst
    of the two), the worst over the runs."""
    state_want = np.column_stack(
        [
            np.asarray(table[name]).reshape(len(table["t"]), -1)
            for name in _state_keys(state_columns)
        ]
    )
    worst_u = worst_state = 0.0
    flags = 0
    runs = np.unique(table["run"])
    for run in runs:
        rows = np.flatnonzero(table["run"] == run)
        us, acting, states, sats = [], [], [], []
        controller.reset(table["y"][rows[0]])
        for j in rows:
            states.append(controller.state)
            us.append(controller.step(table["y"][j]))
            acting.append(controller.u_acting)
            sats.append(controller.saturated)
        worst_u = max(worst_u, _rel(us, table["u"][rows]))
        if "u_acting" in table:
            worst_u = max(worst_u, _rel(acting, table["u_acting"][rows]))
        got, want = np.asarray(states), state_want[rows]
        worst_state = max(
            worst_state, max(_rel(got[:, k], want[:, k]) for k in range(want.shape[1]))
        )
        flags += int(np.sum(np.asarray(sats) != table["saturated"][rows]))
    return Replay(
        len(runs), len(table["t"]), int(table["saturated"].sum()), flags, worst_u, worst_state
    )


def _state_keys(state_columns) -> list[str]:
    """The state names of a golden file, in column order (psi_hat_1, psi_hat_2 -> psi_hat)."""
    keys = []
    for name in state_columns:
        stem, _, index = name.rpartition("_")
        key = stem if index.isdigit() and stem else name
        if key not in keys:
            keys.append(key)
    return keys


class Loop(NamedTuple):
    """The FMU closed with the plant against the first golden run."""

    status: str
    settling_time: float
    jax_status: str
    jax_settling_time: float
    max_rel_u: float
    max_rel_x: float


def closed_loop(controller, params, manifest: dict, table: dict) -> Loop:
    """Close ``controller`` with the plant of ``params`` (the export's set) from golden run
    0's start over the golden runs' horizon, on the export's rig; compare with golden run 0
    at the period starts: the control acting, and the state as the controller measured it."""
    from fxt_jax.export.closed_loop import close_loop
    from fxt_jax.export.rig import Rig
    from fxt_jax.sim.options import SimOptions

    options = SimOptions(**{**manifest["golden_options"], "dtype": "float64"})
    tc = manifest["control_period"]
    m = round(tc / options.dt)
    rig = Rig.from_dict(manifest.get("rig"))
    start = params.replace(x0=np.asarray(manifest["runs"][0]["x0"], np.float64))
    loop = close_loop(controller, start, tc, options, rig)
    rows = table["run"] == 0
    first = manifest["runs"][0]["jax"]
    return Loop(
        loop.status,
        loop.settling_time,
        first["status"],
        first["settling_time"],
        _rel(loop.u[::m], table.get("u_acting", table["u"])[rows]),
        _rel(rig.measured(loop.x[::m]), table["y"][rows]),
    )


class FMUCheck(NamedTuple):
    """What :func:`check_fmu` found. ``skipped``: why nothing (or not everything) was
    checked, else None; ``problems``: FMPy's validator's; ``replay``, ``loop``: None where
    not run (``loop_skipped`` says why)."""

    file: str
    skipped: str | None
    problems: list
    replay: Replay | None
    loop: Loop | None
    loop_skipped: str | None
    tolerance: float
    period: float
    built_for_check: bool = False

    @property
    def replay_passed(self) -> bool:
        """The golden replay matched (controls, states, flags), or was not run."""
        r = self.replay
        return r is None or (
            r.flags_differ == 0 and max(r.max_rel_u, r.max_rel_state) <= self.tolerance
        )

    @property
    def loop_passed(self) -> bool:
        """The closed loop has the JAX run's status, its settling time within one period and
        its controls and states within the tolerance, or was not run."""
        lp = self.loop
        return lp is None or (
            lp.status == lp.jax_status
            and abs(lp.settling_time - lp.jax_settling_time) <= self.period
            and max(lp.max_rel_u, lp.max_rel_x) <= self.tolerance
        )

    @property
    def passed(self) -> bool:
        """Everything that was checked passed (what was not checked is in ``skipped``)."""
        return not self.problems and self.replay_passed and self.loop_passed


def check_fmu(directory, manifest: dict, table: dict, compiler=None) -> FMUCheck:
    """Validate the export's FMU and drive it (module docstring), with the tolerance of the
    export's real type. Without FMPy nothing is checked (``skipped`` says so); a
    source-only FMU is built from its own sources into a temporary copy for the check when
    a compiler is found."""
    from fxt_jax.export.cc import CheckFailed
    from fxt_jax.export.fmu import archive_problem
    from fxt_jax.export.manifest import ManifestError
    from fxt_jax.export.readme_baselines import TOLERANCES
    from fxt_jax.params.schema import from_dict

    name = manifest["files"]["fmu"]
    path = os.path.join(os.fspath(directory), name)
    tolerance = TOLERANCES[manifest["real"]]
    period = float(manifest["control_period"])
    if not os.path.isfile(path):
        raise ManifestError(f'{path}: missing (export.json names it in "files.fmu")')
    broken = archive_problem(path)
    if broken:
        raise CheckFailed(f"the FMU {name} is {broken}")
    if not have_fmpy():
        why = f"FMPy is not installed ({INSTALL}): its validation, golden replay and closed loop"
        return FMUCheck(name, why, [], None, None, None, tolerance, period)
    from fmpy.fmi1 import FMICallException

    problems = validate(path)
    with tempfile.TemporaryDirectory(prefix="fxt-fmu-check-") as work:
        usable, built = _with_binary(path, work, manifest, compiler)
        if usable is None:
            return FMUCheck(name, built, problems, None, None, None, tolerance, period)
        try:
            fmu = FMUController(usable)
        except Exception as exc:  # FMPy's own: a library that does not load, no instance
            raise CheckFailed(f"FMPy could not load or instantiate the FMU {name}: {exc}") from None
        with fmu:
            columns = manifest["state_columns"]
            if fmu.n != manifest["n"] or len(fmu.state_names) != len(columns):
                raise CheckFailed(
                    f"the FMU {name} has {fmu.n} inputs and {len(fmu.state_names)} state "
                    f"variables; export.json promises n = {manifest['n']} and {len(columns)} "
                    "(modelDescription.xml is not the export's)"
                )
            try:
                rep = replay(fmu, table, manifest["state_columns"])
                loop, loop_skipped = None, None
                try:
                    params = from_dict(manifest["params"])
                except (KeyError, TypeError, ValueError) as exc:  # a plant this process lacks
                    loop_skipped = f"the closed loop was not run: the set is unusable here ({exc})"
                else:
                    loop = closed_loop(fmu, params, manifest, table)
            except FMICallException as exc:
                said = f": {fmu.log[-1]}" if fmu.log else ""
                raise CheckFailed(f"the FMU {name} refused a call ({exc}){said}") from None
        return FMUCheck(name, None, problems, rep, loop, loop_skipped, tolerance, period, built)


def _with_binary(path, work, manifest, compiler):
    """(an FMU with a binary for this platform, or None; True when it was built here for the
    check, or why none is usable)."""
    import zipfile

    from fxt_jax.export import fmu as fmu_mod
    from fxt_jax.export.cc import NoCompiler, find_compiler

    where = fmu_mod.platform()
    if where is None:
        return None, "no binary can be built or loaded on this platform"
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        if any(n.startswith(f"binaries/{where[0]}/") for n in names):
            return path, False
        try:
            cc = find_compiler(compiler)
        except NoCompiler:
            return None, f"the FMU has no {where[0]} binary and no C compiler was found"
        if fmu_mod.fmi2_headers() is None:
            return None, f"the FMU has no {where[0]} binary (and FMPy's headers are missing)"
        sources = os.path.join(work, "sources")
        os.makedirs(sources)
        for n in names:
            if n.startswith("sources/"):
                with open(os.path.join(sources, os.path.basename(n)), "wb") as fh:
                    fh.write(zf.read(n))
        prefix = manifest["prefix"]
        library = os.path.join(work, prefix + where[1])
        fmu_mod.build_binary(sources, prefix, library, cc)
        copy = os.path.join(work, os.path.basename(path))
        with zipfile.ZipFile(copy, "w") as out:
            for n in names:
                out.writestr(n, zf.read(n))
            out.write(library, f"binaries/{where[0]}/{prefix}{where[1]}")
    return copy, True
