"""Pieces every ``fxt`` command shares: parameter source, simulation flags, output guard.

The command modules map flags to library configs and nothing else. Defaults and choices
come from the configs (``SimOptions``, ``Sampling``, ``TuneConfig``), so they cannot drift;
a library :class:`~fxt_jax.errors.InputError` names a field, and
:func:`~fxt_jax.cli.flags.flag_message` translates it to the flag the user typed.
"""

from __future__ import annotations

import argparse
import os

from fxt_jax.cli.flags import (  # noqa: F401 (re-exported)
    FLOAT32_MAX,
    KNOB_FLAGS,
    beyond_float32,
    check_horizon,
    flag_for,
    flag_message,
    float32_message,
    periods,
    set_blamed,
)
from fxt_jax.cli.sim_flags import add_sim_options, given, sim_options  # noqa: F401 (re-exported)
from fxt_jax.params import presets
from fxt_jax.params.baseline_sets import converted, input_gain_of
from fxt_jax.params.overrides import SETTABLE, apply_overrides  # noqa: F401 (re-exported)
from fxt_jax.params.paramset import ParamError
from fxt_jax.params.schema import CONTROLLERS, from_dict

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class CommandFailed(Exception):
    """The command ran but did not achieve what it is for (say, a tuner that made things
    worse): printed as one line, exit status 1, never presented as a result."""


# --- parameter source -----------------------------------------------------------------------------


def add_param_source(
    p: argparse.ArgumentParser, default_preset: str | None = None, required: bool | None = None
) -> None:
    """--preset NAME | --params FILE, repeatable --set KEY=VALUE, --controller, --plant-file.

    The source is required when there is no default preset, unless ``required`` says
    otherwise (``fxt export --check`` takes none)."""
    required = default_preset is None if required is None else required
    src = p.add_mutually_exclusive_group(required=required)
    src.add_argument(
        "--preset",
        metavar="NAME",
        default=default_preset,
        help=f"built-in parameter set: {', '.join(presets.PRESETS)}"
        + (f" (default {default_preset})" if default_preset else ""),
    )
    src.add_argument(
        "--params", metavar="FILE", help="parameter-set JSON file (as written by fxt tune)"
    )
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        dest="overrides",
        help="override a key, e.g. --set psi=0.1 --set observer_damping=2,2 --set fuzzy.width=1.5 "
        "--set gains.kp=100 (a baseline's gains; lists are comma-separated; repeatable)",
    )
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        help="override the controller: fixed-time (Section 3), finite-time (Section 4), or a "
        "baseline: pid, adrc (linear ADRC), sta (super-twisting); a baseline starts from its "
        "default gains for the set's plant (docs/baselines.md)",
    )
    add_plant_file(p)


def add_plant_file(p: argparse.ArgumentParser) -> None:
    """--plant-file FILE.py (repeatable)."""
    p.add_argument(
        "--plant-file",
        metavar="FILE.py",
        action="append",
        default=[],
        help="a Python file defining fxt_jax.Plant objects: each is registered before the "
        "parameters are read, so --set plant=NAME can name it (repeatable; docs/user-plant.py)",
    )


def register_plant_files(args) -> None:
    """Import and register every ``--plant-file``; CLIError (exit 2) when one is unusable."""
    from fxt_jax.plants.plant import PlantError
    from fxt_jax.plants.registry import load_plant_file

    for path in getattr(args, "plant_file", None) or ():
        try:
            load_plant_file(path)
        except PlantError as exc:
            raise CLIError(str(exc)) from None


def load_params(args):
    """The validated ParamSet named by ``--preset``/``--params`` with ``--set`` applied."""
    from fxt_jax.params.files import load_json

    check_knob_flags(args)  # the cheap checks come before a plant file is imported
    register_plant_files(args)
    if getattr(args, "params", None):
        _, raw = load_json(args.params)
        raw = {k: v for k, v in raw.items() if k not in ("provenance", "name")}
        origin = args.params
    else:
        try:
            raw = presets.as_dict(args.preset)
        except ValueError as exc:
            raise CLIError(f"--preset {exc}") from None
        origin = f"preset {args.preset}"
    if getattr(args, "controller", None):
        for item in args.overrides:
            if item.split("=", 1)[0].strip() == "controller":
                raise CLIError(
                    f"--controller {args.controller} with --set {item.strip()}: give one "
                    "(which controller was meant?)"
                )
    overrides = [o for o in args.overrides if not o.strip().startswith("gains.")]
    gain_overrides = [o for o in args.overrides if o.strip().startswith("gains.")]
    try:
        changed = apply_overrides(raw, overrides)
        if changed.get("plant") != raw.get("plant"):
            # the set's constants belong to its old plant: start from the new plant's defaults
            changed = apply_overrides({**raw, "plant_constants": {}}, overrides)
        target = getattr(args, "controller", None) or changed.get("controller")
        if isinstance(target, str) and target in CONTROLLERS:  # --set controller= converts too
            source = {**changed, "controller": raw.get("controller")}
            changed = converted(source, target, input_gain_of(changed))
            refuse_dropped(overrides, changed, target)
        changed = apply_overrides(changed, gain_overrides)
        if getattr(args, "dtype", None) == "float32" and beyond_float32(changed):
            raise CLIError(float32_message(beyond_float32(changed), args.overrides, origin))
        return from_dict(changed)
    except ParamError as exc:
        if str(exc).startswith("--set "):
            raise CLIError(str(exc)) from None
        raise CLIError(f"{set_blamed(str(exc), args.overrides) or origin}: {exc}") from None


def refuse_dropped(overrides, converted_set: dict, controller: str) -> None:
    """CLIError naming a ``--set KEY=VALUE`` whose key the conversion to ``controller`` left
    out (``--controller pid --set psi=1``: a PID set has no psi, so it would do nothing)."""
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if key.split(".")[0] not in converted_set:
            keys = ", ".join(k for k in converted_set if k != "schema")
            raise CLIError(
                f"--set {item.strip()}: a {controller} set has no {key} (its keys: {keys}; "
                "its gains are set with --set gains.KEY=VALUE), so it would do nothing"
            )


def source_label(args) -> str:
    """``preset NAME`` or ``file PATH``: where the parameters came from (provenance, titles)."""
    return (
        f"preset {args.preset}" if getattr(args, "params", None) is None else f"file {args.params}"
    )


def source_changes(args) -> dict:
    """The ``--set`` assignments and ``--plant-file`` paths applied to the source (provenance)."""
    return {
        "overrides": list(getattr(args, "overrides", None) or ()),
        "plant_files": list(getattr(args, "plant_file", None) or ()),
    }


# --- outputs --------------------------------------------------------------------------------------


def add_output(p: argparse.ArgumentParser, default: str, what: str = "DIR") -> None:
    """--out and --force."""
    kind = "folder" if what == "DIR" else "file"
    p.add_argument(
        "--out", metavar=what, default=default, help=f"output {kind} (default {default})"
    )
    p.add_argument(
        "--force",
        action="store_true",
        help=f"replace an existing output {kind} (without it an existing non-empty one is refused)",
    )


def guard_output_dir(args) -> None:
    """Refuse ``--out`` before any work: a file, an unwritable place, an empty string, or an
    existing non-empty folder without ``--force``."""
    from fxt_jax.io.files import check_output_dir

    try:
        check_output_dir(args.out, args.force)
    except (OSError, ValueError) as exc:
        raise CLIError(f"--out {args.out!r}: {exc}") from None


def guard_output_files(paths, force: bool, flag: str = "--out", hint: str = "") -> None:
    """Refuse to overwrite any of ``paths`` without ``force``; refuse unwritable places."""
    from fxt_jax.io.files import check_writable_parent

    for path in paths:
        if os.path.isdir(path):
            raise CLIError(f"{flag} {path!r}: is a folder; expected a file name")
        try:
            check_writable_parent(path)
        except OSError as exc:
            raise CLIError(f"{flag} {path!r}: {exc}") from None
        if os.path.exists(path) and not force:
            raise CLIError(f"{path} exists; pass --force to overwrite{hint}")


# --- scenarios ------------------------------------------------------------------------------------


def add_scenario_flags(p: argparse.ArgumentParser) -> None:
    """--scenario NAME|FILE and the single-knob flags that override it (docs/scenarios.md)."""
    from fxt_jax.sim.scenario import BUILT_IN

    g = p.add_argument_group("scenario (docs/scenarios.md)")
    g.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help=f"the world: built-in {', '.join(BUILT_IN)} or a JSON file of knobs (fixed values or "
        "uniform / log_uniform / scale ranges)",
    )
    g.add_argument(
        "--u-max", type=float, metavar="U", help="actuator limit: the plant gets clip(u, -U, U)"
    )
    g.add_argument(
        "--no-anti-windup",
        action="store_true",
        help="with a limit, do not scale the adaptive laws' driving terms while saturated",
    )
    g.add_argument(
        "--control-period",
        type=float,
        metavar="TC",
        help="sampled-data control with zero-order hold every TC seconds (a multiple of --dt)",
    )
    g.add_argument(
        "--noise",
        metavar="S|S1,S2,...",
        help="Gaussian measurement noise sigma (one, or one per state)",
    )
    for flag, metavar, kind, what in (  # a rig's realities (docs/rig.md)
        ("--delay", "D", periods, "transport delay of D whole control periods: u from t_(j+D)"),
        ("--quantization", "Q|Q1,...", str, "sample quantization steps (one, or one per state)"),
        ("--actuator-lag", "TAU", float, "first-order actuator lag [s] after the limit"),
    ):
        g.add_argument(flag, type=kind, metavar=metavar, help=f"{what}; needs a control period")


def check_knob_flags(args) -> None:
    """--u-max and --control-period must be finite and > 0 (InputError naming the flag); what
    needs the plant (its knobs, a period in whole steps) is :func:`scenario_of`'s."""
    from fxt_jax.errors import finite_number, require

    for knob in ("u_max", "control_period"):
        if getattr(args, knob, None) is not None:
            args.knob_flags = getattr(args, "knob_flags", set()) | {knob}
            value = finite_number(f"scenario.{knob}", getattr(args, knob))
            require(value > 0, f"scenario.{knob}", value, "must be > 0")
            beyond = getattr(args, "dtype", None) == "float32" and value > FLOAT32_MAX
            why = f"beyond float32's range (<= {FLOAT32_MAX:.4g}); use --dtype float64"
            require(not beyond, f"scenario.{knob}", value, why)


def scenario_of(args, params):
    """The validated ScenarioSpec of --scenario and the knob flags, or None (the nominal world)."""
    from fxt_jax.plants.registry import get_plant
    from fxt_jax.sim.scenario import ScenarioSpec, load_spec

    spec = load_spec(args.scenario) if args.scenario else None
    knobs = dict(spec.knobs) if spec else {}
    typed = {
        "u_max": args.u_max,
        "anti_windup": False if args.no_anti_windup else None,
        "control_period": args.control_period,
        "delay": args.delay,
        "actuator_lag": args.actuator_lag,
    }
    args.knob_flags = {k for k, v in typed.items() if v is not None}  # errors name the flag
    knobs.update({k: v for k, v in typed.items() if v is not None})
    for knob, what in (("noise", "sigma"), ("quantization", "step")):
        text = getattr(args, knob)
        if text is None:
            continue
        args.knob_flags.add(knob)
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise CLIError(
                f"{KNOB_FLAGS[knob]} {text or repr('')}: expected one {what} or one per state, "
                "comma-separated"
            ) from None
        knobs[knob] = values[0] if len(values) == 1 else values
    if spec is None and not knobs:
        return None
    spec = ScenarioSpec(spec.name if spec else "custom", knobs)
    spec.check(get_plant(params.plant), args.dt, getattr(args, "t1", None))
    return spec
