"""What rig and world ``fxt export`` exports for: the period, the limit, the anti-windup
switch and the rig's delay, quantization and actuator lag, from the flags or else from
``--scenario`` (a flag wins), checked as a scenario's knobs are."""

from __future__ import annotations

from fxt_jax.cli.common import CLIError

#: the scenario knobs an export takes: its world (the period, the limit) and the rig's
EXPORT_KNOBS = ("control_period", "u_max", "anti_windup", "delay", "quantization", "actuator_lag")


def world_knobs(args) -> dict:
    """The export's knobs: a flag's value, else the scenario's (``--scenario``); a drawn limit
    is refused (the controller is built for one). Sets ``args.knob_flags`` to the knobs a
    flag gave, so an error names that flag, or else the scenario's key."""
    from fxt_jax.errors import InputError
    from fxt_jax.sim.scenario import load_spec

    scenario = load_spec(args.scenario).knobs if args.scenario else {}
    knobs = {k: v for k, v in scenario.items() if k in EXPORT_KNOBS}
    given = {
        "control_period": args.control_period,
        "u_max": args.u_max,
        "anti_windup": False if args.no_anti_windup else None,
        "delay": args.delay,
        "actuator_lag": args.actuator_lag,
    }
    if args.quantization is not None:
        try:
            steps = [float(v) for v in args.quantization.split(",")]
        except ValueError:
            raise CLIError(
                f"--quantization {args.quantization or repr('')}: expected one step or one per "
                "state, comma-separated"
            ) from None
        given["quantization"] = steps[0] if len(steps) == 1 else steps
    args.knob_flags = {k for k, v in given.items() if v is not None}
    knobs.update({k: v for k, v in given.items() if v is not None})
    if isinstance(knobs.get("u_max"), dict):
        raise InputError(
            "scenario.u_max",
            knobs["u_max"],
            "the exported controller is built for one limit: give --u-max U",
        )
    return knobs


def export_rig(args, knobs: dict, params, options):
    """(the Rig of the export's ``knobs``, notes on what of the scenario it does not use or
    where it took one value of a range), after ``ScenarioSpec.check`` (InputError naming the
    flag or the scenario's key)."""
    from fxt_jax.export.rig import rig_of
    from fxt_jax.plants.registry import get_plant
    from fxt_jax.sim.scenario import ScenarioSpec, load_spec

    ScenarioSpec("export", knobs).check(get_plant(params.plant), options.dt, options.t1)
    rig = rig_of(knobs, params.n)
    notes = []
    if args.scenario:
        unused = sorted(set(load_spec(args.scenario).knobs) - set(EXPORT_KNOBS))
        if unused:
            notes.append(
                f"--scenario {args.scenario}: {', '.join(unused)} not used: the golden runs are "
                "the set's own plant, noise-free (the export takes the period, the limit and "
                "the rig)"
            )
    for knob, taken in (("quantization", rig.quantization), ("actuator_lag", rig.actuator_lag)):
        value = knobs.get(knob)
        drawn = isinstance(value, dict) or (
            isinstance(value, list) and any(isinstance(v, dict) for v in value)
        )
        if drawn:
            shown = list(taken) if knob == "quantization" else f"{taken:g} s"
            notes.append(
                f"{knob} is drawn in the scenario: the golden runs take {shown}, the upper end "
                "of its range"
            )
    return rig, notes
