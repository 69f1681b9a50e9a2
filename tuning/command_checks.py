"""Checks of ``fxt tune``'s flags: effort weights, no-op flags, the files --resume reads."""

from __future__ import annotations

import math
import os

import numpy as np

from fxt_jax.cli.common import CLIError, given
from fxt_jax.errors import InputError
from fxt_jax.sim.scenario import load_spec
from tuning.config import free_damping_rule
from tuning.objective import Objective

D_EFFORT = Objective().effort_weight  # "auto"


def weight(text: str):
    """--effort-weight: ``auto`` or a number (argparse names this function in its error)."""
    return text if text == "auto" else float(text)


def holdout_options(base, integrator: str):
    """The held-out check's SimOptions on ``integrator`` (--holdout-integrator); a refusal
    names that flag, not a tolerance tune has no flag for (its rtol = atol are fixed)."""
    try:
        return base.replace(integrator=integrator)
    except InputError as exc:
        raise CLIError(
            f"--holdout-integrator {integrator}: the held-out check's {exc}; use auto or rk4"
            + (" (or --dtype float64)" if "float32" in exc.allowed else "")
        ) from None


def effort_weights(args) -> list:
    """The effort weight of each run: --effort-weight, or the --sweep list (checked)."""
    if args.sweep is None:  # (an empty --sweep is refused below, not ignored)
        return [D_EFFORT if args.effort_weight is None else args.effort_weight]
    if args.effort_weight is not None:
        raise CLIError(
            f"--effort-weight {args.effort_weight} with --sweep {args.sweep}: give one "
            "(--sweep sets the effort weight of each run)"
        )
    try:
        weights = [float(w) for w in args.sweep.split(",")]
    except ValueError:
        raise CLIError(
            f"--sweep {args.sweep or repr('')}: expected comma-separated effort weights"
        ) from None
    for w in weights:
        if not (math.isfinite(w) and w >= 0):
            raise CLIError(f"--sweep {args.sweep}: weight {w:g} must be a finite number >= 0")
    if len(set(weights)) != len(weights):
        raise CLIError(f"--sweep {args.sweep}: a weight is repeated")
    return weights


def refuse_no_ops(args, scenario=None) -> None:
    """Flags that would change nothing are refused: which effect was expected?"""
    used = args.aggregate
    if scenario is None and getattr(args, "scenario", None):
        try:  # before the plant is known: the scenario's ranges are all that matters here
            scenario = load_spec(args.scenario)
        except InputError:
            scenario = None  # reported where the scenario is read for the run
    if used == "auto":  # as TuneConfig.resolved makes it
        ranged = scenario is not None and scenario.ranged
        used = f"auto, here {'cvar' if ranged else 'mean'}"
    for dest, aggregate in (("temperature", "softmax"), ("cvar_alpha", "cvar")):
        if given(args, dest) and aggregate not in (args.aggregate, used.split()[-1]):
            flag, used = f"--{dest.replace('_', '-')}", f"--aggregate {used}"
            raise CLIError(f"{flag}: only with --aggregate {aggregate} (a no-op with {used})")
    if given(args, "n") and getattr(args, "x0_file", None):
        raise CLIError("--n with --x0-file: give one (the file's rows are the batch)")
    if args.fixed_batch and getattr(args, "x0_file", None):
        raise CLIError(
            "--fixed-batch with --x0-file: a no-op (the file's rows are every step's batch)"
        )
    if given(args, "holdout_n") and getattr(args, "x0_file", None):
        raise CLIError(
            "--holdout-n with --x0-file: give one (the check runs on the file's rows, the "
            "training states; held-out states are drawn from --box)"
        )
    tuned = [t.strip() for t in args.tune.split(",")] if args.tune else None
    if args.free_damping and tuned is not None and "delta" not in tuned:
        raise CLIError(f"--free-damping: {free_damping_rule()}")


def resume_mismatch(ckpt: str, staged: bool) -> None:
    """CLIError where ``--resume`` finds only what the other kind of run leaves: a single
    stage's checkpoint ``ckpt`` for a run in stages (a curriculum, tuning.curriculum), or a
    curriculum's stage files for a single-stage run. Such a file would be ignored, the run
    would start afresh, and the output it replaces would not be guarded."""
    from tuning.curriculum import ONE_STAGE_BOX, stage_files

    own, other = (stage_files(ckpt), [ckpt]) if staged else ([ckpt], stage_files(ckpt))
    other = [f for f in other if os.path.exists(f)]
    if other and not any(os.path.exists(f) for f in own):
        left = "a single-stage run" if staged else "a run in stages"
        this = (
            f"runs in stages (a box wider than {ONE_STAGE_BOX:g} or a ranged scenario; "
            "--no-curriculum runs one)"
            if staged
            else "runs in one stage"
        )
        raise CLIError(
            f"--resume: {other[0]} was left by {left}, and this run {this}: rerun with the "
            "original options, or delete it to start afresh"
        )


def check_rows(rows, path: str, blowup: float) -> None:
    """CLIError naming --x0-file when a training state lies beyond the blow-up level: it
    counts as diverged at t0, and there is nothing to tune on."""
    big = np.flatnonzero(np.max(np.abs(rows), axis=1) >= blowup)
    if big.size:
        raise CLIError(
            f"--x0-file {path}: row {big[0] + 1} lies beyond the blow-up level {blowup:g} (it "
            f"counts as diverged at t0; {big.size} of {len(rows)} rows do): nothing to tune on"
        )
