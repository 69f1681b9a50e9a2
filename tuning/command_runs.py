"""``fxt tune``'s runs, one per effort weight, once its flags are checked (tuning.command):
each result judged by its held-out check, written, and reported."""

from __future__ import annotations

import os
import warnings

from fxt_jax.cli.common import CommandFailed, source_changes, source_label


def tune_each(args, params, spec, weights, configs, outs, batch) -> None:
    """One tuning run per effort weight (``run``'s loop): each result written beside its
    checkpoint's place, then the sweep's front; CommandFailed for a set that is refused."""
    from tuning.curriculum import stage_files, tune_curriculum
    from tuning.outputs import side_paths, tried, write_front, write_tuned
    from tuning.tuner import check_states

    front, failures = [], []
    for w, cfg, path in zip(weights, configs, outs):
        ckpt = side_paths(path)["checkpoint"]
        print(
            f"tuning {', '.join(cfg.tune)} of {args.preset or args.params}: {cfg.steps} steps, "
            f"{batch}, {cfg.objective.sim.t1:g} s at dt = {cfg.objective.sim.dt:g}, effort weight "
            f"{cfg.objective.effort_weight:g}, "
            f"aggregate {cfg.objective.aggregate}"
        )
        if not front:  # later weights reuse the compiled step
            print(
                "compiling the closed loop and its gradient (first step; about 30 s on 2 cores, "
                "less with a warm compilation cache)..."
            )
        try:
            result = tune_curriculum(params, cfg, checkpoint_path=ckpt, resume=args.resume)
        except KeyboardInterrupt:
            left = [f for f in [ckpt, *stage_files(ckpt)] if os.path.exists(f)]
            if left:
                again = "the same command" + ("" if args.resume else " with --resume")
                print(f"interrupted: the run so far is in {', '.join(left)}; {again} continues it")
            raise
        judged = (
            (result.before_scenario, result.after_scenario)
            if spec is not None
            else (result.before, result.after)
        )
        failure = failure_of(*judged, states=check_states(cfg.sampling, len(result.holdout)))
        if failure and not args.accept_rejected:
            path = f"{path[:-5]}.rejected.json"
            failures.append(
                f"{failure}; the set is in {path}, not presented as a result. Tried: "
                f"{tried(result)}. Next: see 'When a tuned set is refused' in docs/tuning.md"
            )
        elif failure:
            warnings.warn(
                f"{failure}; written to {path} anyway because of --accept-rejected", stacklevel=1
            )
        written = write_tuned(result, path, source_label(args), source_changes(args))
        for leftover in [ckpt, *stage_files(ckpt)]:
            if os.path.exists(leftover):
                os.unlink(leftover)
        for label in ("before", "after", "before_scenario", "after_scenario"):
            m = getattr(result, label)
            if m is None:
                continue
            num = lambda v, unit="": "none" if v is None else f"{v:.4g}{unit}"  # noqa: E731
            print(
                f"{label.replace('_scenario', f' ({spec.name})') if spec else label}: settled "
                f"{m['settled']}/{m['count']} (diverged {m['diverged']}), worst settling "
                f"{num(m['worst_settling_time'], ' s')}, p95 "
                f"{num(m['p95_settling_time'], ' s')}, median effort {num(m['median_effort'])}"
            )
        print(f"wrote {', '.join(written)}")
        front.append((w, result.after, path))
    if args.sweep:
        from tuning.outputs import front_csv

        written = write_front(args.out[:-5], front)
        print(front_csv(front).rstrip())
        print(f"wrote {', '.join(written)}")
    if failures:
        raise CommandFailed("; ".join(failures))


def failure_of(before: dict, after: dict, states: str) -> str | None:
    """Why a tuned set is not a result (none settled, or fewer than the start), else None;
    ``states`` says what the check ran on (:func:`tuning.tuner.check_states`)."""
    if after["settled"] == 0:
        return f"the tuned set settles none of {states}"
    if after["settled"] < before["settled"]:
        return (
            f"the tuned set settles fewer of {states} than the start "
            f"({after['settled']} < {before['settled']} of {after['count']})"
        )
    return None
