"""``fxt tune``: the command-line mapping of :func:`tuning.tuner.tune`.

Registered under the ``fxt_jax.commands`` entry-point group (pyproject.toml), so ``fxt_jax``
offers it without importing this package. Defaults come from ``TuneConfig`` and ``Objective``.
"""

from __future__ import annotations

import os
import warnings

from fxt_jax.cli.common import (
    CLIError,
    add_param_source,
    add_scenario_flags,
    add_sim_options,
    guard_output_files,
    load_params,
    scenario_of,
    sim_options,
)
from fxt_jax.cli.montecarlo import add_sampling_flags, sampling_of
from tuning.command_checks import (
    check_rows,
    effort_weights,
    holdout_options,
    refuse_no_ops,
    resume_mismatch,
    weight,
)
from tuning.command_runs import tune_each
from tuning.gradient import FORWARD_MAX_SCALARS, GRADIENT_MODES, affordable_mode
from tuning.objective import AGGREGATES, EFFORT_WEIGHTS, Objective
from tuning.space import DEFAULT_TUNE, PAPER_TUNE, TUNABLE
from tuning.tuner import TuneConfig

D = TuneConfig()
HELP = "gradient-based tuning of the controller's gains (the main job)"
DESCRIPTION = (
    f"Tune the controller's gains (default {', '.join(DEFAULT_TUNE)} of the paper's laws; a "
    "baseline's gains but kb) for every initial state of a box: "
    "Adam (optax) on a smooth surrogate of settling time plus weighted control effort, "
    "differentiated through the simulated closed loop. With no arguments: from "
    "paper-case1-damped over [-3, 3]^2, writing tuned.json (with provenance and exact "
    "before/after metrics on held-out states), tuned.history.json and tuned.png into the "
    "current folder, and tuned.json.ckpt.npz while it runs (--resume continues an interrupted "
    "run). A set that settles none of the held-out states, or fewer than its start, is not a "
    "result: it goes to FILE-stem.rejected.json and the exit status is 1. What to try when "
    "that happens, and every flag explained: docs/tuning.md."
)


def register(sub) -> None:
    p = sub.add_parser("tune", help=HELP, description=DESCRIPTION)
    o = D.objective
    add_param_source(p, default_preset="paper-case1-damped")
    t1_help = "training horizon in seconds (default 4 for fixed-time, 10 for finite-time)"
    add_sim_options(p, o.sim, t1_help=t1_help)
    p.set_defaults(t1=None)  # the training horizon follows the controller (horizon_for)
    add_scenario_flags(p)
    add_sampling_flags(
        p,
        box_help=f"training/held-out states uniform in [-R, R]^n (default {D.sampling.r1:g})",
        grid=False,
        ball=False,
    )
    p.add_argument("--n", type=int, default=D.n, help=f"initial states per step (default {D.n})")
    p.add_argument(
        "--steps", type=int, default=D.steps, help=f"optimiser steps (default {D.steps})"
    )
    p.add_argument(
        "--lr",
        type=float,
        default=D.lr,
        help=f"Adam learning rate on the unconstrained scale (default {D.lr:g})",
    )
    p.add_argument(
        "--effort-weight",
        type=weight,
        metavar="W|auto",
        help="weight of the effort integral (default auto: {nominal:g}, or {ranged:g} under a "
        "scenario with ranged knobs, where the worst draws need their effort; {baseline:g} for "
        "a baseline; --sweep runs several)".format(**EFFORT_WEIGHTS),
    )
    p.add_argument(
        "--peak-weight",
        type=float,
        default=o.peak_weight,
        help=f"weight of a soft peak |u| penalty (default {o.peak_weight:g})",
    )
    p.add_argument(
        "--aggregate",
        choices=AGGREGATES,
        default=o.aggregate,
        help="batch aggregate: mean, softmax (soft worst case), cvar, or auto: cvar under a "
        "scenario with ranged knobs, mean otherwise (default auto)",
    )
    p.add_argument(
        "--temperature",
        type=float,
        default=o.temperature,
        help=f"soft worst-case temperature in s (default {o.temperature:g})",
    )
    p.add_argument(
        "--cvar-alpha",
        type=float,
        default=o.cvar_alpha,
        help=f"CVaR fraction of worst samples (default {o.cvar_alpha:g})",
    )
    keys = f"of the paper's laws {','.join(TUNABLE)} (default {','.join(DEFAULT_TUNE)}; named "
    p.add_argument(
        "--tune",
        default=None,
        help=f"keys to tune: {keys}sets: 'paper' = {','.join(PAPER_TUNE)}, 'default', 'all' = "
        "every key; names and keys combine, e.g. paper,mu); of a baseline its gains (default "
        "all but kb)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=D.seed,
        help=f"seed of the batches and the held-out set (default {D.seed})",
    )
    p.add_argument(
        "--fixed-batch", action="store_true", help="reuse one batch of initial states every step"
    )
    p.add_argument(
        "--adversarial",
        type=int,
        default=D.adversarial,
        metavar="K",
        help="add K states to every batch that the falsifier moves uphill each step (a min-max: "
        "the tuned worst case holds between sampled points; default 0, off)",
    )
    p.add_argument(
        "--gradient",
        choices=GRADIENT_MODES,
        default=D.gradient,
        help="how the gradient is taken: forward (one tangent per tuned scalar, memory "
        "independent of the horizon), reverse (one backward pass through the checkpointed scan), "
        f"or auto: forward for at most {FORWARD_MAX_SCALARS} tuned scalars without --adversarial, "
        f"else reverse (default {D.gradient}); both give the same gradient to rounding",
    )
    p.add_argument(
        "--population",
        type=int,
        default=D.population,
        metavar="P",
        help="candidates of the global phase before gradient descent: a Latin hypercube over "
        "wide ranges of the tuned keys, the start among them, scored by the exact metric on the "
        f"first batch; 0 starts gradient descent from the start itself (default {D.population})",
    )
    p.add_argument(
        "--selection",
        type=int,
        default=D.selection,
        metavar="S",
        help="candidates of the selection phase after gradient descent: its best and last "
        "steps and the start (always; so at least 3) and perturbations of the best, ranked on "
        "a validation batch of their own by settled states, then the exact cost; 0 or 1 keeps "
        f"the gradient phase's best step (default {D.selection})",
    )
    p.add_argument(
        "--distance-weight",
        type=float,
        default=o.distance_weight,
        help="weight of the mean log-distance to the band in the cost: a direction from a "
        f"start that settles nothing (default {o.distance_weight:g}; 0 turns it off)",
    )
    p.add_argument(
        "--no-curriculum",
        action="store_true",
        help="tune in one run: no growing box for --box wider than 3, no ramped scenario ranges, "
        "no training horizon that follows the settling time (docs/tuning.md, Curricula)",
    )
    p.add_argument(
        "--free-damping",
        action="store_true",
        help="keep observer_damping at its starting value while delta is tuned (default: it "
        "follows delta at the starting damping ratio, k_i = k_i0 sqrt(delta_i / delta_i0))",
    )
    p.add_argument(
        "--patience",
        type=int,
        default=D.patience,
        help=f"early stop after this many steps without improvement (default {D.patience})",
    )
    p.add_argument(
        "--holdout-n",
        type=int,
        default=D.holdout_n,
        help=f"held-out initial states for the before/after check (default {D.holdout_n})",
    )
    p.add_argument(
        "--holdout-integrator",
        choices=("auto", "rk4", "adaptive"),
        default=D.holdout.integrator,
        help="integrator of the held-out check (10 s): auto (adaptive steps where they "
        "apply, rk4 where they do not), rk4 at dt = 1e-3, or adaptive (error-controlled "
        "steps at rtol = atol = 1e-7); the training always runs on fixed steps (default "
        f"{D.holdout.integrator})",
    )
    p.add_argument(
        "--sweep",
        metavar="W,W,...",
        help="tune for each effort weight and write the front (FILE-stem_front.csv/.png)",
    )
    p.add_argument(
        "--out",
        metavar="FILE.json",
        default="tuned.json",
        help="output parameter set (default tuned.json)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace existing output files (a rejected set still goes to FILE-stem.rejected.json)",
    )
    p.add_argument(
        "--accept-rejected",
        action="store_true",
        help="write a set that fails the held-out check (settles none, or fewer than the start) "
        "to --out as the result, with a warning, instead of FILE-stem.rejected.json and exit 1",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from FILE.ckpt.npz left by an interrupted run",
    )
    p.set_defaults(func=run)


FINITE_TIME_HORIZON = 10.0  # the finite-time law settles in 6-7 s: 4 s sees a flat surrogate


def horizon_for(args, controller: str) -> float:
    """The training horizon: --t1 if given, else 10 s for the finite-time law, else 4 s."""
    if args.t1 is not None:
        return args.t1
    return FINITE_TIME_HORIZON if controller == "finite-time" else D.objective.sim.t1


def config_of(
    args, effort_weight: float, scenario=None, controller: str = "fixed-time"
) -> TuneConfig:
    """The validated TuneConfig of the flags (InputError naming a bad field; CLIError a no-op)."""
    refuse_no_ops(args, scenario)
    objective = Objective(
        sim=sim_options(args, D.objective.sim, t1=horizon_for(args, controller)),
        effort_weight=effort_weight,
        peak_weight=args.peak_weight,
        distance_weight=args.distance_weight,
        aggregate=args.aggregate,
        temperature=args.temperature,
        cvar_alpha=args.cvar_alpha,
    )
    return TuneConfig(
        tune=None if args.tune is None else tuple(t.strip() for t in args.tune.split(",")),
        sampling=sampling_of(args, D.sampling.r1),
        n=args.n,
        steps=args.steps,
        lr=args.lr,
        seed=args.seed,
        fresh_batch=not args.fixed_batch,
        patience=args.patience,
        holdout_n=args.holdout_n,
        holdout=holdout_options(D.holdout, args.holdout_integrator),
        objective=objective,
        keep_damping_ratio=not args.free_damping,
        scenario=scenario,
        adversarial=args.adversarial,
        gradient=args.gradient,
        population=args.population,
        selection=args.selection,
        curriculum=not args.no_curriculum,
    )


def _out_paths(args, weights) -> list:
    if not args.out.endswith(".json") or not os.path.basename(args.out)[:-5]:
        raise CLIError(
            f"--out {args.out!r}: expected a file name ending in .json (the figure and history go "
            "beside it)"
        )
    if args.sweep is None:
        return [args.out]
    stem = args.out[:-5]
    paths = [f"{stem}_w{w:g}.json" for w in weights]
    if len(set(paths)) != len(paths):  # weights that print alike: name them in full
        paths = [f"{stem}_w{w!r}.json" for w in weights]
    return paths


def run(args) -> None:
    from fxt_jax.analysis.initial_states import sample_initial_states
    from fxt_jax.errors import InputError
    from fxt_jax.sim.engine import plan_for
    from tuning.curriculum import ONE_STAGE_BOX, stage_files, stages
    from tuning.outputs import side_paths

    weights = effort_weights(args)
    outs = _out_paths(args, weights)
    resumable = [side_paths(p)["checkpoint"] for p in outs]
    # a rejected set goes beside --out (unless accepted): it replaces nothing without --force
    kept = outs if args.accept_rejected else outs + [f"{p[:-5]}.rejected.json" for p in outs]
    protected = [q for p in kept for k, q in side_paths(p).items() if k != "checkpoint"]
    if args.sweep is not None:
        protected += [f"{args.out[:-5]}_front.csv", f"{args.out[:-5]}_front.png"]
    resuming = args.resume and any(os.path.exists(c) or stage_files(c) for c in resumable)
    again = "or --resume to continue an interrupted run"
    hint = f" (--resume: no checkpoint {resumable[0]})" if args.resume else f" ({again})"
    guard_output_files(protected, force=args.force or resuming, hint=hint)
    config_of(args, weights[0], None, args.controller or "fixed-time")  # before a plant file
    params = load_params(args)
    spec = scenario_of(args, params)
    configs = [config_of(args, w, spec, params.controller) for w in weights]
    configs = [c.resolved(params) for c in configs]
    try:  # the held-out check's integrator, refused before any work, naming its flag
        plan_for(configs[0].holdout, spec)
    except InputError as exc:
        raise CLIError(f"--holdout-integrator {args.holdout_integrator}: {exc.allowed}") from None
    staged = len(stages(configs[0])) > 1
    if args.no_curriculum and len(stages(configs[0].replace(curriculum=True))) == 1:
        raise CLIError(
            f"--no-curriculum: a no-op (this run is one stage: no box wider than {ONE_STAGE_BOX:g} "
            "and no ranged scenario)"
        )
    for path in resumable if args.resume else ():
        resume_mismatch(path, staged)
    affordable_mode(params, configs[0])  # the gradient's memory, before the first line of work
    batch = f"batch {configs[0].n} from box {configs[0].sampling.r1:g}"
    if configs[0].sampling.kind == "file":  # read and checked once
        rows = sample_initial_states(configs[0].sampling, params.n, 1, 0)
        check_rows(rows, configs[0].sampling.path, configs[0].objective.sim.blowup)
        batch = f"batch: the {len(rows)} row{'s' * (len(rows) != 1)} of {args.x0_file}"
    if configs[0].adversarial:
        batch += f" and {configs[0].adversarial} adversarial states"
    if args.resume and not resuming:
        warnings.warn(
            f"--resume: no checkpoint {resumable[0]} to continue; starting from step 1",
            stacklevel=1,
        )
    folder = os.path.dirname(os.path.abspath(args.out))
    made = not os.path.isdir(folder)
    os.makedirs(folder, exist_ok=True)
    try:
        tune_each(args, params, spec, weights, configs, outs, batch)
    finally:  # a refusal or an interrupt before anything was written leaves no folder behind
        if made and os.path.isdir(folder) and not os.listdir(folder):
            os.rmdir(folder)
