"""``fxt export``: the controller as a header-only C99 file with golden vectors, a test and a
timing program; ``fxt export --check DIR`` compiles and runs them."""

from __future__ import annotations

import os
import sys

from fxt_jax.cli.common import (
    CLIError,
    CommandFailed,
    add_param_source,
    check_knob_flags,
    given,
    guard_output_dir,
    load_params,
    periods,
    source_label,
)
from fxt_jax.cli.export_rig import export_rig, world_knobs

HELP = "the controller as header-only C99 code, checked against the simulation"
DESCRIPTION = (
    "Write DIR/<prefix>_controller.h (header-only C99: the sampled-data law that "
    "--control-period simulates, gains and Tc baked in), golden vectors of the JAX sampled-data "
    "loop (golden.txt), a test program that checks them, a timing program, README.md and "
    "export.json. --check DIR compiles both programs with cc -std=c99 -O2 -Wall -Wextra -Werror "
    "-pedantic, runs them and prints the largest relative difference and ns per step."
)
DEFAULT_OUT = "out/export"
MAX_TIMED_STEPS = 10_000_000  # the timing program keeps every step's time (8 bytes each)
_EXPORT_ONLY = (
    ("preset", "--preset"),
    ("params", "--params"),
    ("overrides", "--set"),
    ("controller", "--controller"),
    ("plant_file", "--plant-file"),
    ("control_period", "--control-period"),
    ("u_max", "--u-max"),
    ("no_anti_windup", "--no-anti-windup"),
    ("scenario", "--scenario"),
    ("delay", "--delay"),
    ("quantization", "--quantization"),
    ("actuator_lag", "--actuator-lag"),
    ("prefix", "--prefix"),
    ("t1", "--t1"),
    ("dt", "--dt"),
    ("out", "--out"),
    ("force", "--force"),
    ("fmu", "--fmu"),
)


def register(sub) -> None:
    from fxt_jax.export.c_code import PREFIX_RULE, REALS

    p = sub.add_parser("export", help=HELP, description=DESCRIPTION)
    add_param_source(p, required=False)
    g = p.add_argument_group("the export")
    g.add_argument(
        "--control-period",
        type=float,
        metavar="TC",
        help="the period [s] fxt_step is called at (required unless --scenario gives one; a "
        "whole multiple of --dt)",
    )
    g.add_argument("--u-max", type=float, metavar="U", help="actuator limit: u is clipped to +-U")
    g.add_argument(
        "--no-anti-windup",
        action="store_true",
        help="with --u-max, switch anti-windup off (the paper's law: no weight on its adaptive "
        "laws; pid, sta: no conditional integration or back-calculation; adrc: the observer "
        "is fed the commanded control)",
    )
    from fxt_jax.sim.scenario import BUILT_IN

    r = p.add_argument_group("the rig it is exported for (docs/rig.md)")
    r.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help=f"take the control period, the limit and the rig (delay, quantization, actuator "
        f"lag) from a scenario (built-in {', '.join(BUILT_IN)} or a JSON file) where no flag "
        "gives them; its plant, disturbance and noise knobs are not the controller's and are "
        "not used",
    )
    r.add_argument(
        "--delay",
        type=periods,
        metavar="D",
        help="the rig's delay in whole control periods: fxt_step returns the command to send "
        "now, the rig applies it D periods later, and the controller's laws are fed the one "
        "acting (FXT_DELAY; default 0)",
    )
    r.add_argument(
        "--quantization",
        metavar="Q|Q1,...",
        help="the encoder's quantization steps (one, or one per state) in the golden runs; the "
        "controller does nothing about it",
    )
    r.add_argument(
        "--actuator-lag",
        type=float,
        metavar="TAU",
        help="a first-order actuator lag [s] after the limit in the golden runs; the controller "
        "does nothing about it",
    )
    g.add_argument(
        "--real",
        choices=REALS,
        help="FXT_REAL of the header (default double); with --check, the arithmetic to check "
        "(default: the export's)",
    )
    g.add_argument("--prefix", metavar="NAME", help=f"C symbol prefix (default fxt): {PREFIX_RULE}")
    g.add_argument(
        "--t1", type=float, metavar="T", help="horizon [s] of the golden runs (default 10)"
    )
    g.add_argument(
        "--dt", type=float, metavar="DT", help="plant step [s] of the golden runs (default 1e-3)"
    )
    g.add_argument(
        "--fmu",
        action="store_true",
        help="also write DIR/<prefix>.fmu, the controller as an FMI 2.0 Co-Simulation FMU, with a "
        "binary for this platform where a C compiler (--cc, $CC, cc, gcc, clang) and FMPy's FMI "
        "headers (pip install -e '.[fmu]') are found, source-only otherwise (docs/fmu.md)",
    )
    g.add_argument("--out", metavar="DIR", help=f"output folder (default {DEFAULT_OUT})")
    g.add_argument(
        "--force",
        action="store_true",
        help="replace an existing output folder (without it a non-empty one is refused)",
    )
    c = p.add_argument_group("checking an export")
    c.add_argument(
        "--check",
        metavar="DIR",
        help="compile DIR's test and timing programs, run them, print the largest relative "
        "difference and ns per step (exit 1 if the test fails, 2 if no C compiler is found)",
    )
    c.add_argument(
        "--cc",
        metavar="COMPILER",
        help="C compiler for --check and --fmu (default $CC, else cc, gcc, clang)",
    )
    c.add_argument(
        "--steps",
        type=int,
        default=100_000,
        help=f"timed steps for --check, at most {MAX_TIMED_STEPS:.0e} (default 100000)",
    )
    p.set_defaults(func=run)


def run(args) -> None:
    if args.check is not None:
        typed = [
            flag
            for name, flag in _EXPORT_ONLY
            if getattr(args, name, None) not in (None, False, [])
        ]
        if typed:
            raise CLIError(f"--check DIR checks an existing export: it takes no {typed[0]}")
        check(args)
    else:
        if (args.cc is not None and not args.fmu) or given(args, "steps"):
            flag = "--steps" if given(args, "steps") else "--cc"
            raise CLIError(
                f"{flag}: only with --check DIR" + (" or --fmu" if flag == "--cc" else "")
            )
        export(args)


def export(args) -> None:
    import fxt_jax
    from fxt_jax.cli.flags import set_blamed
    from fxt_jax.errors import InputError
    from fxt_jax.export.c_code import check_prefix
    from fxt_jax.export.check import CheckFailed
    from fxt_jax.export.writer import validate, write_export
    from fxt_jax.sim.options import SimOptions

    if not (args.preset or args.params):
        raise CLIError("one of --preset NAME or --params FILE is required (or --check DIR)")
    args.out = DEFAULT_OUT if args.out is None else args.out
    options = SimOptions(
        t1=10.0 if args.t1 is None else args.t1, dt=1e-3 if args.dt is None else args.dt
    )
    real = args.real or "double"
    prefix = check_prefix("fxt" if args.prefix is None else args.prefix)  # '' is no C name
    knobs = world_knobs(args)  # errors name the flag that gave a knob, or the scenario's key
    if "control_period" not in knobs:
        raise CLIError(
            "--control-period TC is required (or a --scenario that has one): the period [s] "
            "fxt_step is called at"
        )
    anti_windup = knobs.get("anti_windup", True)
    if not anti_windup and "u_max" not in knobs:
        raise CLIError("--no-anti-windup: needs --u-max (without a limit nothing winds up)")
    check_knob_flags(args)  # the cheap checks come before a plant file is imported
    guard_output_dir(args)
    params = load_params(args)
    rig, notes = export_rig(args, knobs, params, options)
    control_period, u_max = knobs["control_period"], knobs.get("u_max")
    try:
        validate(params, control_period, u_max, anti_windup, real, prefix, options, rig)
    except InputError as exc:
        if not exc.field.startswith("params."):
            raise
        key = exc.field.split(".", 1)[1]  # a number of the set: blame its --set, or the set
        source = f"--params {args.params}" if args.params else f"--preset {args.preset}"
        blamed = set_blamed(key, args.overrides) or source
        raise CLIError(f"{blamed}: {exc.allowed}") from None
    try:
        done = write_export(
            args.out,
            params,
            control_period,
            u_max=u_max,
            anti_windup=anti_windup,
            real=real,
            prefix=prefix,
            options=options,
            source=source_label(args) + "".join(f" --set {s}" for s in args.overrides),
            version=fxt_jax.__version__,
            force=args.force,
            fmu=args.fmu,
            compiler=args.cc,
            rig=rig,
        )
    except CheckFailed as exc:  # the FMU's wrapper did not compile: nothing was written
        raise CommandFailed(f"--fmu: {exc} (nothing written)") from None
    for k, r in enumerate(done.runs):
        s = r.summary
        print(
            f"golden run {k} ({r.label} = {r.x0.tolist()}): {len(r.t)} periods, "
            f"{int(r.saturated.sum())} saturated; JAX: {s['status']}, settling time "
            f"{s['settling_time']:.3f} s, peak |u| {s['peak_u']:.4g}"
        )
    if done.fmu is not None:
        print(f"FMU {os.path.basename(done.fmu.path)} (FMI 2.0 Co-Simulation): {done.fmu.note}")
    if rig.delay:
        print(
            f"delay: {rig.delay} control period{'s' if rig.delay > 1 else ''}: fxt_step returns "
            "the command to send now; the rig applies it that much later (README.md)"
        )
    for note in notes:
        print(f"fxt export: note: {note}", file=sys.stderr)
    if done.saturation is not None and not done.saturation.exercised:
        print(f"fxt export: warning: {done.saturation.note}", file=sys.stderr)
    print(f"wrote {args.out}/{', '.join(done.files)}")
    print(f"check it: fxt export --check {args.out}")


def check(args) -> None:
    from fxt_jax.errors import whole_number
    from fxt_jax.export.check import CFLAGS, CheckFailed, NoCompiler, check_export

    whole_number("steps", args.steps, 1, MAX_TIMED_STEPS)  # bad input: exit 2, naming --steps
    if not os.path.isdir(args.check):
        what = "a file, not a folder" if os.path.exists(args.check) else "no such folder"
        raise CLIError(
            f"--check {args.check!r}: {what}: give the folder fxt export wrote (export.json and "
            "its files)"
        )
    try:
        result = check_export(args.check, args.real, args.cc, steps=args.steps)
    except NoCompiler as exc:
        raise CLIError(str(exc)) from None
    except ValueError as exc:
        raise CLIError(f"--check {args.check!r}: {exc}") from None
    except CheckFailed as exc:
        raise CommandFailed(str(exc)) from None
    t, timing = result.test, result.timing
    print(
        f"compiled with {os.path.basename(result.compiler)} {' '.join(CFLAGS)} ({t.real}): "
        "no warnings"
    )
    verdict = "pass" if t.passed else "FAIL"
    delay = (
        f" (delay {t.delay} period{'s' if t.delay > 1 else ''}: u sent, u_acting)"
        if t.delay
        else ""
    )
    print(
        f"golden test{delay}: {t.periods} periods in {t.runs} runs ({t.saturated} saturated): max "
        f"relative difference {t.max_rel_u:.3g} (u), {t.max_rel_state:.3g} (state); tolerance "
        f"{t.tolerance:g}: {verdict}"
    )
    saturation = result.saturation
    if saturation is not None and not saturation["exercised"]:
        print(f"note: {saturation['note']}")
    if not t.passed:
        raise CommandFailed(
            f"the golden test failed ({t.real}): max relative difference {t.max_rel_u:.3g} (u), "
            f"{t.max_rel_state:.3g} (state) > tolerance {t.tolerance:g}"
        )
    note = (
        " (the max includes the host's preemptions: this is not a real-time OS)"
        if timing.max_ns > 100 * timing.median_ns
        else ""
    )
    print(
        f"timing: ns per step min {timing.min_ns} / median {timing.median_ns} / max "
        f"{timing.max_ns} over {timing.steps} steps (99th percentile {timing.p99_ns}; each "
        f"includes one clock read, about {timing.clock_ns} ns); fraction of the period Tc = "
        f"{timing.period_ns * 1e-9:g} s: {timing.fraction_median:.2e} (median), "
        f"{timing.fraction_max:.2e} (max){note}"
    )
    fmu_failed = report_fmu(result.fmu)
    if fmu_failed:
        raise CommandFailed(fmu_failed)


def report_fmu(fmu) -> str | None:
    """Print the FMU check's lines; the reason it failed (one line), or None."""
    if fmu is None:
        return None
    if fmu.skipped and not fmu.problems:
        print(f"FMU {fmu.file}: not checked: {fmu.skipped}")
        return None
    problems = "; ".join(fmu.problems)
    print(
        f"FMU {fmu.file}: FMPy's validator: "
        + (f"{len(fmu.problems)} problems: {problems}" if fmu.problems else "no problems")
    )
    if fmu.skipped:
        print(f"FMU {fmu.file}: not driven: {fmu.skipped}")
    r, lp, tol = fmu.replay, fmu.loop, fmu.tolerance
    if r is not None:
        built = " (built from its sources for the check)" if fmu.built_for_check else ""
        print(
            f"FMU golden replay through FMPy's FMU2Slave{built}: {r.periods} periods in "
            f"{r.runs} runs ({r.saturated} saturated, {r.flags_differ} flags differ): max "
            f"relative difference {r.max_rel_u:.3g} (u), {r.max_rel_state:.3g} (state); "
            f"tolerance {tol:g}: {'pass' if fmu.replay_passed else 'FAIL'}"
        )
    if lp is not None:
        print(
            f"FMU closed with the plant: {lp.status}, settling time {lp.settling_time:.4g} s "
            f"(JAX: {lp.jax_status}, {lp.jax_settling_time:.4g} s); max relative difference "
            f"{lp.max_rel_u:.3g} (u), {lp.max_rel_x:.3g} (x) against the JAX run: "
            f"{'pass' if fmu.loop_passed else 'FAIL'}"
        )
    elif fmu.loop_skipped:
        print(f"FMU: {fmu.loop_skipped}")
    return None if fmu.passed else f"the FMU {fmu.file} failed its check (the lines above)"
