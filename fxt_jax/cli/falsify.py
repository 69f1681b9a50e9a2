"""``fxt falsify`` and ``fxt region``: search for the worst case instead of sampling for it."""

from __future__ import annotations

import os

from fxt_jax.cli.common import (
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
from fxt_jax.search.falsify import FalsifyConfig
from fxt_jax.sim.options import ANALYSIS_OPTIONS

D = FalsifyConfig()
DEFAULTS = ANALYSIS_OPTIONS

FALSIFY_HELP = "search for the initial state (and scenario draw) that settles slowest"
FALSIFY_DESCRIPTION = (
    "Find the initial state in a box or ball/shell (and, with --scenario, the draw within its "
    "ranges) that "
    "maximises settling time, divergence being the worst outcome: a random phase, then "
    "multi-start projected "
    "gradient ascent on the smooth settling surrogate from the worst random points (vmapped), "
    "every point "
    "re-scored by the exact metric. The budget counts trajectory evaluations: a forward "
    "simulation 1, a gradient "
    "2. Writes DIR/falsify.json (worst, evaluations, random_baseline at the same budget and seed, "
    "history) and "
    "DIR/falsify.png (the worst trajectory and the search)."
)
REGION_HELP = (
    "the largest ball of initial states with no counterexample found (region of attraction)"
)
REGION_DESCRIPTION = (
    "Bisection on the radius R with the falsifier searching each ball ||x0|| <= R for a state "
    "that does not "
    "settle within the horizon: 'settles within T_max for every ||x0|| <= R; no counterexample in "
    "N "
    "evaluations', the smallest failing state found just outside, and Theorem 1's bound beside "
    "it. Writes "
    "DIR/region.json and DIR/region.png."
)


def _common(p, what: str) -> None:
    add_param_source(p)
    add_sim_options(
        p,
        DEFAULTS,
        adaptive=True,
        dt_role="the RK4 step of the gradient ascent, whose every point is re-scored "
        "with adaptive steps",
    )
    add_scenario_flags(p)
    p.add_argument(
        "--budget",
        type=int,
        default=D.budget if what == "falsify" else 400,
        help="trajectory evaluations per search (default %(default)s)",
    )
    p.add_argument(
        "--starts",
        type=int,
        default=D.starts if what == "falsify" else 8,
        help="ascent starts (default %(default)s)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")


def register(sub) -> None:
    p = sub.add_parser("falsify", help=FALSIFY_HELP, description=FALSIFY_DESCRIPTION)
    _common(p, "falsify")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--box", type=float, metavar="R", help="search [-R, R]^n (default 3)")
    where.add_argument(
        "--ball",
        metavar="R|R0,R1",
        help="search the ball ||x|| <= R or the shell R0 <= ||x|| <= R1",
    )
    add_output(p, "out/falsify")
    p.set_defaults(func=run_falsify)
    p = sub.add_parser("region", help=REGION_HELP, description=REGION_DESCRIPTION)
    _common(p, "region")
    p.add_argument("--r-max", type=float, default=10.0, help="largest radius searched (default 10)")
    p.add_argument(
        "--tol", type=float, default=0.02, help="bisection tolerance on R (default 0.02)"
    )
    add_output(p, "out/region")
    p.set_defaults(func=run_region)


def _config(args, region) -> FalsifyConfig:
    return FalsifyConfig(
        region=region,
        budget=args.budget,
        starts=args.starts,
        seed=args.seed,
        options=sim_options(args, DEFAULTS),
    )


def run_falsify(args) -> None:
    from fxt_jax.cli.montecarlo import sampling_of
    from fxt_jax.io.files import save_all, staged_output, write_json
    from fxt_jax.params.schema import from_dict, to_dict
    from fxt_jax.report.figures import falsify_figure
    from fxt_jax.search.falsify import describe, falsify
    from fxt_jax.search.knobs import as_fixed
    from fxt_jax.sim.choice import choose
    from fxt_jax.sim.engine import plan_for, rollout
    from fxt_jax.sim.options import ADAPTIVE, AUTO
    from fxt_jax.sim.scenario import fixed

    cfg = _config(args, sampling_of(args, default_box=3.0))
    guard_output_dir(args)  # the cheap checks come before a plant file is imported
    params = load_params(args)
    spec = scenario_of(args, params)
    # the worst case's stored trajectory (the figure): on adaptive steps where they apply to
    # one stored trajectory, on RK4 where they do not (sampled-data control), checked before
    # the search so that it cannot throw the search's result away
    stored = cfg.options
    if stored.integrator == ADAPTIVE:
        stored = stored.replace(integrator=AUTO)
    plan_for(stored, spec, save=True)
    chosen = choose(cfg.options, spec, batch=True, samples=cfg.random_budget)
    print(
        f"falsify: {cfg.budget} trajectory evaluations of {cfg.options.t1:g} s: "
        f"{cfg.random_budget} random states, then {cfg.ascent_steps} ascent "
        f"steps x {cfg.starts} starts (gradients on rk4 at dt = {cfg.options.dt:g}), then "
        f"random sampling at the same budget; {chosen.describe()}"
    )
    out = falsify(params, cfg, spec, progress=print)
    worst = out.worst
    p = params.replace(x0=worst["x0"])
    if spec is not None:  # the worst draw as fixed knob values
        p, world = fixed(as_fixed(spec, worst["scenario"]), p, args.seed)
    else:
        world = None
    traj = rollout(from_dict(to_dict(p)), stored, save=True, scenario=spec, world=world).trajectory
    with staged_output(args.out, force=args.force) as tmp:
        record = out.to_dict()
        write_json(os.path.join(tmp, "falsify.json"), record)
        written = [
            "falsify.json",
            *save_all({"falsify.png": lambda: falsify_figure(traj, record)}, tmp),
        ]
    base = out.random_baseline
    print(
        f"worst: {describe(worst)} from x0 = {worst['x0']}"
        + (f" with {worst['scenario']}" if worst["scenario"] else "")
        + f" ({out.evaluations} evaluations)"
    )
    if base:
        print(f"random sampling at the same budget: {describe(base)}")
    print(f"wrote {args.out}/{', '.join(written)}")


def run_region(args) -> None:
    from fxt_jax.analysis.initial_states import Sampling
    from fxt_jax.io.files import save_all, staged_output, write_json
    from fxt_jax.model.theory import bound_summary
    from fxt_jax.report.figures import region_search_figure
    from fxt_jax.search.region import check_bracket, region
    from fxt_jax.sim.choice import choose

    # too long a bisection: blame --r-max when it is the one typed beside the default --tol
    blame = "r_max" if given(args, "r_max") and not given(args, "tol") else "tol"
    check_bracket(args.r_max, args.tol, blame)
    args.sampling_flag = "--r-max"  # the ball searched is ||x0|| <= r_max
    cfg = _config(args, Sampling("ball", args.r_max))
    guard_output_dir(args)  # the cheap checks come before a plant file is imported
    params = load_params(args)
    spec = scenario_of(args, params)
    print(f"region: {choose(cfg.options, spec, batch=True, samples=cfg.random_budget).describe()}")
    out = region(params, cfg, r_max=args.r_max, tol=args.tol, scenario=spec, progress=print)
    bound = bound_summary(params)
    record = out.to_dict() | {"theorem1": bound}
    with staged_output(args.out, force=args.force) as tmp:
        write_json(os.path.join(tmp, "region.json"), record)
        written = [
            "region.json",
            *save_all({"region.png": lambda: region_search_figure(record, params.n)}, tmp),
        ]
    print(out.statement)
    if bound is not None:
        print(
            f"Theorem 1 bound: {bound['T']:.4g} s"
            if bound["T"]
            else f"Theorem 1 bound: none (fails: {'; '.join(bound['failing'])})"
        )
    print(f"wrote {args.out}/{', '.join(written)}")
