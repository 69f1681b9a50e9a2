"""``fxt simulate``: one closed-loop trajectory -> trajectory.npz, metrics.json, trajectory.png."""

from __future__ import annotations

import os

from fxt_jax.cli.common import (
    add_output,
    add_param_source,
    add_scenario_flags,
    add_sim_options,
    guard_output_dir,
    load_params,
    scenario_of,
    sim_options,
)

HELP = "simulate one closed-loop trajectory"
DESCRIPTION = (
    "Simulate the closed loop (plant, fuzzy systems, observers, adaptive laws) with a fixed-step "
    "integrator under lax.scan. Writes DIR/trajectory.npz (t, x, u, chi_hat, psi_hat, phi, "
    "vartheta, "
    "theta_norm, effort, alive), DIR/metrics.json and DIR/trajectory.png."
)


def register(sub) -> None:
    p = sub.add_parser("simulate", help=HELP, description=DESCRIPTION)
    add_param_source(p)
    add_sim_options(p, adaptive=True)
    add_scenario_flags(p)
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the scenario's one draw and of the measurement noise (default 0)",
    )
    add_output(p, "out/simulate")
    p.set_defaults(func=run)


def run(args) -> None:
    from fxt_jax.errors import whole_number
    from fxt_jax.params.schema import to_dict
    from fxt_jax.report.writers import write_simulation
    from fxt_jax.sim.choice import choose
    from fxt_jax.sim.engine import rollout
    from fxt_jax.sim.metrics import summary_to_dict
    from fxt_jax.sim.resources import check_trajectory
    from fxt_jax.sim.scenario import fixed

    options = sim_options(args)
    whole_number("seed", args.seed, 0, 2**63 - 1)
    guard_output_dir(args)  # the cheap checks come before a plant file is imported
    params = load_params(args)
    spec = scenario_of(args, params)
    check_trajectory(options, params.n, announce=print)
    world = None
    if spec is not None:
        params, world = fixed(spec, params, args.seed, options.resolved_dtype)
    out = rollout(params, options, save=True, scenario=spec, world=world)
    traj = out.trajectory
    m = summary_to_dict(traj.summary, params.controller)
    record = {
        "metrics": m,
        "options": options.as_dict(),
        "params": to_dict(params),
        "scenario": None if spec is None else spec.as_dict() | {"seed": args.seed},
    }
    record["integrator"] = out.integrator
    if out.steps is not None:
        record["steps"] = {k: int(v) for k, v in out.steps.items()}
    title = f"{args.preset or os.path.basename(args.params)} ({params.controller})"
    written = write_simulation(args.out, traj, record, title, force=args.force)
    fa = ", ".join(f"{v:.3e}" for v in m["final_abs"])
    where = "|x(t1)|" if m["diverged_at"] is None else "|x| at the last good state"
    print(
        f"{m['status']}: settling time {m['settling_time']:.3f} s, {where} = [{fa}], "
        f"effort {m['effort']:.4g}, peak |u| {m['peak_u']:.4g}"
        + (f", diverged at {m['diverged_at']:.4f} s" if m["diverged_at"] is not None else "")
        + (
            f"; steps: {record['steps']['accepted']} accepted, {record['steps']['rejected']} "
            "rejected"
            if out.steps is not None
            else ""
        )
    )
    chosen = choose(options, spec, save=True)
    ran = out.integrator["integrator"]
    print(
        chosen.describe()
        if ran == chosen.integrator
        else f"integrator: {ran} ({out.integrator['reason']})"
    )
    print(f"wrote {args.out}/{', '.join(written)}")
