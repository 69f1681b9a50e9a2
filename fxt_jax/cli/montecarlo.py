"""``fxt montecarlo``: many initial states, vmapped and sharded -> samples.npz, summary.json,
figures."""

from __future__ import annotations

import math

from fxt_jax.cli.common import (
    CLIError,
    add_output,
    add_param_source,
    add_scenario_flags,
    add_sim_options,
    given,
    guard_output_dir,
    load_params,
    scenario_of,
    sim_options,
)
from fxt_jax.sim.options import ANALYSIS_OPTIONS

HELP = "vmapped Monte-Carlo over initial states: check the fixed-time claim"
DESCRIPTION = (
    "Run the closed loop from many initial states (vmapped, sharded over all JAX devices, metrics "
    "accumulated in the scan, processed in chunks) and report the status of every sample, "
    "statistics "
    "over the settled ones, and a verdict on settling time against ||x0||: bounded and flat, "
    "growing, "
    "not stable beyond a radius, or (nothing diverged) not settled within the horizon. Writes "
    "DIR/samples.npz, DIR/summary.json, "
    "DIR/settling_vs_norm.png "
    "and DIR/region.png (for n > 2 the projection on x_1, x_2)."
)
DEFAULTS = ANALYSIS_OPTIONS


def register(sub) -> None:
    p = sub.add_parser("montecarlo", help=HELP, description=DESCRIPTION)
    add_param_source(p)
    add_sim_options(p, DEFAULTS, adaptive=True)
    add_scenario_flags(p)
    add_sampling_flags(p, box_help="uniform in [-R, R]^n (the default, R = 1)")
    p.add_argument(
        "--n", type=int, default=1000, help="number of samples for --box/--ball (default 1000)"
    )
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument(
        "--compare-finite-time",
        action="store_true",
        help="also run the finite-time controller of Section 4 on the same samples",
    )
    p.add_argument(
        "--perturb",
        metavar="NAME=S,...",
        help="shorthand for scenario scale knobs (added to --scenario): multiply plant constants "
        "by "
        "per-sample factors uniform in [1-S, 1+S], "
        "e.g. --perturb m=0.2,L=0.1",
    )
    p.add_argument(
        "--chunk", type=int, default=4096, help="samples per compiled call (default 4096)"
    )
    p.add_argument(
        "--bins", type=int, default=8, help="number of ||x0|| bins for the verdict (default 8)"
    )
    add_output(p, "out/montecarlo")
    p.set_defaults(func=run)


def add_sampling_flags(p, box_help: str, grid: bool = True, ball: bool = True) -> None:
    """The mutually exclusive --box / --ball / --grid / --x0-file group."""
    where = p.add_mutually_exclusive_group()
    where.add_argument("--box", type=float, metavar="R", help=box_help)
    if ball:
        where.add_argument(
            "--ball",
            metavar="R|R0,R1",
            help="uniform in the ball ||x|| <= R, or the shell R0 <= ||x|| <= R1",
        )
    if grid:
        where.add_argument(
            "--grid",
            metavar="R,N",
            help="regular grid of N points per axis on [-R, R]^n (N^n samples)",
        )
    where.add_argument(
        "--x0-file", metavar="FILE", help="initial states from a CSV or .npy file, one per row"
    )


def _numbers(flag, text, counts):
    """The finite numbers of ``text`` (comma-separated), as many as one of ``counts``."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in counts or not all(math.isfinite(v) for v in vals):
        raise CLIError(
            f"{flag} {text or repr('')}: expected {' or '.join(map(str, counts))} "
            "comma-separated finite number(s)"
        )
    return vals


def sampling_of(args, default_box: float):
    """The validated Sampling named by the flags of :func:`add_sampling_flags`."""
    from fxt_jax.analysis.initial_states import Sampling

    if getattr(args, "x0_file", None) is not None:
        args.sampling_flag = "--x0-file"
        return Sampling("file", path=args.x0_file)
    if getattr(args, "grid", None) is not None:  # --grid '' is refused, not the default box
        args.sampling_flag = "--grid"
        r, per_axis = _numbers("--grid", args.grid, (2,))
        if per_axis != int(per_axis):
            raise CLIError(f"--grid {args.grid}: N must be a whole number of points per axis")
        return Sampling("grid", r1=r, per_axis=int(per_axis))
    if getattr(args, "ball", None) is not None:
        args.sampling_flag = "--ball"
        vals = _numbers("--ball", args.ball, (1, 2))
        r0, r1 = (0.0, vals[0]) if len(vals) == 1 else vals
        return Sampling("ball", r1=r1, r0=r0)
    args.sampling_flag = "--box"
    return Sampling("box", r1=args.box if args.box is not None else default_box)


def parse_spreads(text: str | None) -> dict | None:
    """``m=0.2,L=0.1`` -> {"m": 0.2, "L": 0.1}; a name given twice is refused, and so is an
    empty ``--perturb ''`` (it would perturb nothing)."""
    if text is None:
        return None
    if not text.strip():
        raise CLIError("--perturb '': expected NAME=SPREAD,... with SPREAD in [0, 1)")
    spreads = {}
    for item in text.split(","):
        key, sep, spread = (s.strip() for s in item.partition("="))
        if not sep or not key:
            raise CLIError(f"--perturb {item}: expected NAME=SPREAD with SPREAD in [0, 1)")
        if key in spreads:
            raise CLIError(f"--perturb {text}: {key} given twice")
        try:
            spreads[key] = float(spread)
        except ValueError:
            raise CLIError(
                f"--perturb {item}: expected NAME=SPREAD with SPREAD in [0, 1)"
            ) from None
    return spreads


def run(args) -> None:
    from fxt_jax.analysis.initial_states import MAX_SAMPLES, check_below_blowup
    from fxt_jax.analysis.montecarlo import check_request, montecarlo, with_perturbation
    from fxt_jax.errors import whole_number
    from fxt_jax.report.writers import write_montecarlo

    options = sim_options(args, DEFAULTS)
    sampling = sampling_of(args, default_box=1.0)
    check_below_blowup(sampling, options.blowup)
    if given(args, "n") and sampling.kind in ("file", "grid"):
        what = "the file's rows" if sampling.kind == "file" else "N^n points"
        raise CLIError(f"--n with {args.sampling_flag}: give one ({what} are the samples)")
    spreads = parse_spreads(args.perturb)
    whole_number("chunk", args.chunk, 1)
    whole_number("n_bins", args.bins, 1)
    whole_number("seed", args.seed, 0, 2**63 - 1)
    if sampling.kind in ("box", "ball"):
        whole_number("count", args.n, 1, MAX_SAMPLES)
    guard_output_dir(args)  # the cheap checks come before a plant file is imported
    if args.compare_finite_time and args.controller not in (None, "fixed-time"):
        raise CLIError(
            f"--compare-finite-time: runs the finite-time law beside the fixed-time one; with "
            f"--controller {args.controller} use fxt compare"
        )
    params = load_params(args)
    if args.compare_finite_time and params.controller != "fixed-time":
        raise CLIError(
            f"--compare-finite-time: runs the finite-time law beside the fixed-time one; this set "
            f"is {params.controller} (fxt compare runs any sets side by side)"
        )
    spec = with_perturbation(scenario_of(args, params), spreads, params)
    check_request(params, sampling, args.n, args.seed, args.bins, spec, options)
    out = montecarlo(
        params,
        sampling,
        count=args.n,
        seed=args.seed,
        options=options,
        compare_finite_time=args.compare_finite_time,
        chunk=args.chunk,
        scenario=spec,
        n_bins=args.bins,
        progress=print,
    )
    written = write_montecarlo(args.out, out, force=args.force)
    for label, run in out.runs.items():
        s = run.summary
        st = s["settling_time"]
        print(
            f"{label}: {s['counts']}; settling time over settled samples: "
            + (
                f"max {st['max']:.3f} s, p95 {st['p95']:.3f} s, median {st['median']:.3f} s"
                if st
                else "none settled"
            )
        )
        print(f"  verdict: {s['verdict']['text']}")
        if s["runaway"]:
            print(f"  runaway component of diverged samples: {s['runaway']}")
        if "steps" in s:
            a, r = s["steps"]["accepted"], s["steps"]["rejected"]
            print(
                f"  adaptive steps per sample: accepted mean {a['mean']:.0f}, p99 {a['p99']:.0f}, "
                f"max {a['max']}; rejected mean {r['mean']:.1f}; {s['seconds']:.1f} s on "
                f"{len(s['devices'])} device(s)"
            )
            fell_back = s["integrator"].get("fixed_step_samples", 0)
            if fell_back:
                print(
                    f"  {fell_back} of {len(out.x0)} samples ran out of adaptive steps: their "
                    f"numbers are rk4's at dt = {options.dt:g}"
                )
        else:
            print(
                f"  {s['trajectory_steps_per_second']:.3g} trajectory-steps/s on "
                f"{len(s['devices'])} device(s)"
            )
    if out.theory is not None:
        t_bound = out.theory["T"]
        print(
            f"Theorem 1 bound: {t_bound:.4g} s"
            if t_bound
            else f"Theorem 1 bound: none (fails: {'; '.join(out.theory['failing'])})"
        )
    print(f"wrote {args.out}/{', '.join(written)}")
