"""The ``fxt`` command line: a thin argparse layer over the library.

Every command that reads a parameter set takes ``--preset NAME`` or ``--params FILE`` and
any number of ``--set KEY=VALUE`` overrides. Bad input gives one line on stderr, exit 2, and
no output directory.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile

import fxt_jax
from fxt_jax import hostconfig, presets

EXIT_BAD_INPUT = 2


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


# --- shared pieces -----------------------------------------------------------------------------


def _add_param_source(p: argparse.ArgumentParser, default_preset: str | None = None) -> None:
    src = p.add_mutually_exclusive_group(required=default_preset is None)
    src.add_argument("--preset", metavar="NAME", default=default_preset,
                     help=f"built-in parameter set: {', '.join(presets.PRESETS)}"
                     + (f" (default {default_preset})" if default_preset else ""))
    src.add_argument("--params", metavar="FILE", help="parameter-set JSON file (as written by fxt tune)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a key, e.g. --set psi=0.1 --set observer_damping=2,2 --set fuzzy.width=1.5 "
                   "(lists are comma-separated; repeatable)")
    p.add_argument("--controller", choices=("fixed-time", "finite-time"),
                   help="override the controller: fixed-time (Section 3) or finite-time (Section 4)")


def _add_sim_options(p: argparse.ArgumentParser, t1: float = 20.0, dt: float = 1e-3) -> None:
    p.add_argument("--t1", type=float, default=t1, help=f"horizon in seconds (default {t1:g})")
    p.add_argument("--dt", type=float, default=dt, help=f"fixed step in seconds; must divide t1 (default {dt:g})")
    p.add_argument("--integrator", choices=("rk4", "euler"), default="rk4", help="default rk4")
    p.add_argument("--eps", type=float, default=0.02, help="settling band for max_i |x_i| (default 0.02)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64", help="default float64")


def load_params(args):
    """The validated ParamSet named by ``--preset``/``--params`` with ``--set`` applied."""
    from fxt_jax.params import ParamError, apply_overrides, from_dict, load_json

    if getattr(args, "params", None):
        _, raw = load_json(args.params)
        raw = {k: v for k, v in raw.items() if k not in ("provenance", "name")}
        origin = args.params
    else:
        try:
            raw = presets.as_dict(args.preset)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
        origin = f"preset {args.preset}"
    if getattr(args, "controller", None):
        raw["controller"] = args.controller
    try:
        return from_dict(apply_overrides(raw, args.overrides))
    except ParamError as exc:
        raise CLIError(f"{origin}: {exc}") from None


def _check_sim_options(args) -> None:
    from fxt_jax.simulation import n_steps_for

    if not args.eps > 0:
        raise CLIError(f"--eps {args.eps!r}: must be > 0")
    try:
        n_steps_for(args.t1, args.dt)
    except ValueError as exc:
        raise CLIError(f"--t1/--dt: {exc}") from None


@contextlib.contextmanager
def staged_output(out_dir: str):
    """Yield a temporary folder; on success move its files into ``out_dir``, else delete it.

    So a failed command leaves no partial output directory.
    """
    parent = os.path.dirname(os.path.abspath(out_dir))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".fxt-", dir=parent)
    try:
        yield tmp
        os.makedirs(out_dir, exist_ok=True)
        for name in os.listdir(tmp):
            os.replace(os.path.join(tmp, name), os.path.join(out_dir, name))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _dtype(args):
    import jax.numpy as jnp

    return jnp.float64 if args.dtype == "float64" else jnp.float32


# --- commands ----------------------------------------------------------------------------------


def cmd_simulate(args) -> None:
    import numpy as np

    from fxt_jax import plotting
    from fxt_jax.metrics import summary_to_dict
    from fxt_jax.params import to_dict
    from fxt_jax.simulation import simulate

    params = load_params(args)
    _check_sim_options(args)
    traj = simulate(params, t1=args.t1, dt=args.dt, integrator=args.integrator, eps=args.eps, dtype=_dtype(args))
    m = summary_to_dict(traj.summary)
    with staged_output(args.out) as tmp:
        np.savez_compressed(os.path.join(tmp, "trajectory.npz"),
                            **{k: np.asarray(getattr(traj, k)) for k in traj._fields if k != "summary"})
        record = {"metrics": m, "t1": args.t1, "dt": args.dt, "integrator": args.integrator, "eps": args.eps,
                  "dtype": args.dtype, "params": to_dict(params)}
        with open(os.path.join(tmp, "metrics.json"), "w", encoding="utf-8") as fh:
            json.dump(record, fh, indent=2)
        title = f"{args.preset or os.path.basename(args.params)} ({params.controller})"
        plotting.save(plotting.trajectory_figure(traj, title, args.eps), os.path.join(tmp, "trajectory.png"))
    fa = ", ".join(f"{v:.3e}" for v in m["final_abs"])
    print(f"{m['status']}: settling time {m['settling_time']:.3f} s, |x(t1)| = [{fa}], "
          f"effort {m['effort']:.4g}, peak |u| {m['peak_u']:.4g}"
          + (f", diverged at {m['diverged_at']:.4f} s" if m["diverged_at"] is not None else ""))
    print(f"wrote {args.out}/trajectory.npz, metrics.json, trajectory.png")


def cmd_reproduce(args) -> None:
    from fxt_jax.reproduce import reproduce

    with staged_output(args.out) as tmp:
        reproduce(tmp, t1=args.t1, dt=args.dt, progress=print)
    print(f"wrote {args.out}/REPORT.md, metrics.json and figures fig02..fig11")


def cmd_bound(args) -> None:
    from fxt_jax.theory import format_report, theorem1

    params = load_params(args)
    if not 0 < args.eta0 < 1:
        raise CLIError(f"--eta0 {args.eta0!r}: must be in (0, 1)")
    report = theorem1(params, eta0=args.eta0, c1_formula=args.c1)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print(format_report(report))


def _sampling(args):
    from fxt_jax.montecarlo import Sampling

    def numbers(flag, text, counts):
        try:
            vals = [float(v) for v in text.split(",")]
        except ValueError:
            vals = []
        if len(vals) not in counts:
            raise CLIError(f"{flag} {text}: expected {' or '.join(map(str, counts))} comma-separated number(s)")
        return vals

    if args.x0_file:
        return Sampling("file", path=args.x0_file)
    if args.grid:
        r, per_axis = numbers("--grid", args.grid, (2,))
        if not (r > 0 and per_axis >= 2 and per_axis == int(per_axis)):
            raise CLIError(f"--grid {args.grid}: expected R > 0 and N >= 2 points per axis (whole number)")
        return Sampling("grid", r1=r, per_axis=int(per_axis))
    if args.ball:
        vals = numbers("--ball", args.ball, (1, 2))
        r0, r1 = (0.0, vals[0]) if len(vals) == 1 else vals
        if not 0 <= r0 < r1:
            raise CLIError(f"--ball {args.ball}: expected R (ball) or R0,R1 with 0 <= R0 < R1 (shell)")
        return Sampling("ball", r1=r1, r0=r0)
    r = args.box if args.box is not None else 1.0
    if not r > 0:
        raise CLIError(f"--box {r!r}: must be > 0")
    return Sampling("box", r1=r)


def _perturbation(text, count, seed, params):
    """--perturb m=0.2,L=0.1: per-sample factors uniform in [1 - s, 1 + s] (own seed stream)."""
    import numpy as np

    if not text:
        return None
    factors, rng = {}, np.random.default_rng([seed, 1])
    for item in text.split(","):
        key, _, spread = item.partition("=")
        key = key.strip()
        if key not in params.plant_constants:
            raise CLIError(f"--perturb {item}: unknown constant; the plant has {', '.join(params.plant_constants)}")
        try:
            s = float(spread)
        except ValueError:
            raise CLIError(f"--perturb {item}: expected NAME=SPREAD with SPREAD in [0, 1)") from None
        if not 0 <= s < 1:
            raise CLIError(f"--perturb {item}: spread must be in [0, 1)")
        factors[key] = rng.uniform(1 - s, 1 + s, count)
    return factors


def cmd_montecarlo(args) -> None:
    import numpy as np

    from fxt_jax import plotting
    from fxt_jax.metrics import STATUS_NAMES
    from fxt_jax.closed_loop import component_names
    from fxt_jax.montecarlo import montecarlo, sample_initial_states

    params = load_params(args)
    _check_sim_options(args)
    sampling = _sampling(args)
    if args.n < 1:
        raise CLIError(f"--n {args.n}: must be >= 1")
    if args.chunk < 1:
        raise CLIError(f"--chunk {args.chunk}: must be >= 1")
    try:
        count = len(sample_initial_states(sampling, params.n, args.n, args.seed))
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    factors = _perturbation(args.perturb, count, args.seed, params)
    out = montecarlo(params, sampling, count=args.n, seed=args.seed, t1=args.t1, dt=args.dt, eps=args.eps,
                     compare_finite_time=args.compare_finite_time, chunk=args.chunk, dtype=_dtype(args),
                     plant_factors=factors, n_bins=args.bins, progress=print)
    labels = [k for k in ("fixed-time", "finite-time") if k in out]
    names = component_names(params.n)
    arrays = {"x0": out["x0"]}
    for label in labels:
        res, prefix = out[label]["results"], "" if label == labels[0] else "finite_time_"
        arrays[prefix + "status"] = np.array([STATUS_NAMES[k] for k in res["status"]])
        for key in ("settling_time", "effort", "peak_u", "t_fail", "final_abs", "tail_max"):
            arrays[prefix + key] = res[key]
        arrays[prefix + "runaway"] = np.array([names[k] if k >= 0 else "" for k in res["runaway"]])
    if factors:
        for key, val in factors.items():
            arrays[f"factor_{key}"] = val
    summary = {"sampling": out["sampling"], "controller": labels[0], "theory": out["theory"],
               "perturb": args.perturb, "dtype": args.dtype,
               **{label: out[label]["summary"] for label in labels}}
    runs = {label: out[label]["results"] for label in labels}
    with staged_output(args.out) as tmp:
        np.savez_compressed(os.path.join(tmp, "samples.npz"), **arrays)
        with open(os.path.join(tmp, "summary.json"), "w", encoding="utf-8") as fh:
            json.dump(summary, fh, indent=2)
        plotting.save(plotting.settling_vs_norm_figure(out["x0"], runs, args.t1, out["theory"]["T"]),
                      os.path.join(tmp, "settling_vs_norm.png"))
        if params.n == 2:
            plotting.save(plotting.region_figure(out["x0"], runs, args.t1,
                                                 sampling.per_axis if sampling.kind == "grid" else 0),
                          os.path.join(tmp, "region.png"))
    for label in labels:
        s = out[label]["summary"]
        st = s["settling_time"]
        print(f"{label}: {s['counts']}; settling time over settled samples: "
              + (f"max {st['max']:.3f} s, p95 {st['p95']:.3f} s, median {st['median']:.3f} s" if st else "none settled"))
        print(f"  verdict: {s['verdict']['text']}")
        if s["runaway"]:
            print(f"  runaway component of diverged samples: {s['runaway']}")
        print(f"  {s['trajectory_steps_per_second']:.3g} trajectory-steps/s on {len(s['devices'])} device(s)")
    t_bound = out["theory"]["T"]
    print(f"Theorem 1 bound: {t_bound:.4g} s" if t_bound else
          f"Theorem 1 bound: none (fails: {'; '.join(out['theory']['failing'])})")
    print(f"wrote {args.out}/samples.npz, summary.json, settling_vs_norm.png" + (", region.png" if params.n == 2 else ""))


def _tune_config(args, effort_weight):
    from fxt_jax.metrics import SoftSettings
    from fxt_jax.montecarlo import Sampling
    from tuning.objective import Objective
    from tuning.space import check_names
    from tuning.tuner import TuneConfig

    try:
        names = check_names(t.strip() for t in args.tune.split(","))
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    for flag, value, ok in (("--n", args.n, args.n >= 1), ("--steps", args.steps, args.steps >= 1),
                            ("--lr", args.lr, args.lr > 0), ("--effort-weight", effort_weight, effort_weight >= 0),
                            ("--peak-weight", args.peak_weight, args.peak_weight >= 0),
                            ("--temperature", args.temperature, args.temperature > 0),
                            ("--cvar-alpha", args.cvar_alpha, 0 < args.cvar_alpha <= 1),
                            ("--holdout-n", args.holdout_n, args.holdout_n >= 1),
                            ("--box", args.box, args.box is None or args.box > 0)):
        if not ok:
            raise CLIError(f"{flag} {value!r}: out of range")
    sampling = Sampling("file", path=args.x0_file) if args.x0_file else Sampling("box", args.box or 3.0)
    objective = Objective(t1=args.t1, dt=args.dt, integrator=args.integrator, eps=args.eps, effort_weight=effort_weight,
                          peak_weight=args.peak_weight, aggregate=args.aggregate, temperature=args.temperature,
                          cvar_alpha=args.cvar_alpha,
                          soft=SoftSettings())
    return TuneConfig(tune=names, sampling=sampling, n=args.n, steps=args.steps, lr=args.lr, seed=args.seed,
                      fresh_batch=not args.fixed_batch, patience=args.patience, holdout_n=args.holdout_n,
                      objective=objective, keep_damping_ratio=not args.free_damping)


def _run_tune(args, params, out_path, effort_weight):
    from fxt_jax import plotting
    from fxt_jax.params import save_json
    from tuning.tuner import provenance, tune, write_history

    cfg = _tune_config(args, effort_weight)
    if cfg.sampling.kind == "file":
        from fxt_jax.montecarlo import load_x0_file

        try:
            load_x0_file(cfg.sampling.path, params.n)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    ckpt = f"{out_path}.ckpt.npz"
    print(f"tuning {', '.join(cfg.tune)} of {args.preset or args.params}: {cfg.steps} steps, batch {cfg.n} from "
          f"{cfg.sampling.kind} {cfg.sampling.r1 if cfg.sampling.kind == 'box' else cfg.sampling.path}, "
          f"{args.t1:g} s at dt = {args.dt:g}, effort weight {effort_weight:g}, aggregate {args.aggregate}")
    result = tune(params, cfg, checkpoint_path=ckpt, resume=args.resume, progress=print, dtype=_dtype(args))
    origin = f"preset {args.preset}" if args.preset else f"file {args.params}"
    save_json(result["params"], out_path, provenance=provenance(result, origin), force=True)
    stem = os.path.splitext(out_path)[0]
    write_history(f"{stem}.history.json", result["history"])
    fig = plotting.settling_vs_norm_figure(result["holdout"], result["holdout_results"], cfg.holdout_t1)
    fig.axes[0].set_title("held-out initial states: before (start) and after tuning")
    plotting.save(fig, f"{stem}.png")
    if os.path.exists(ckpt):
        os.unlink(ckpt)
    b, a = result["before"], result["after"]
    for label, m in (("before", b), ("after", a)):
        print(f"{label}: settled {m['settled']}/{m['count']} (diverged {m['diverged']}), worst settling "
              f"{m['worst_settling_time']} s, median effort {m['median_effort']}")
    print(f"wrote {out_path}, {stem}.history.json, {stem}.png")
    return result


def cmd_tune(args) -> None:
    params = load_params(args)
    _check_sim_options(args)
    if args.sweep:
        try:
            weights = [float(w) for w in args.sweep.split(",")]
        except ValueError:
            raise CLIError(f"--sweep {args.sweep}: expected comma-separated effort weights") from None
        if any(w < 0 for w in weights) or not weights:
            raise CLIError(f"--sweep {args.sweep}: weights must be >= 0")
        stem = os.path.splitext(args.out)[0]
        outs = [f"{stem}_w{w:g}.json" for w in weights]
    else:
        weights, outs = [args.effort_weight], [args.out]
    for path in outs + ([f"{os.path.splitext(args.out)[0]}_front.csv"] if args.sweep else []):
        if os.path.exists(path) and not args.force and not args.resume:
            raise CLIError(f"{path} exists; pass --force to overwrite (or --resume to continue)")
    front = []
    for w, path in zip(weights, outs):
        r = _run_tune(args, params, path, w)
        front.append((w, r["after"], path))
    if args.sweep:
        _write_front(os.path.splitext(args.out)[0], front)


def _write_front(stem, front) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fxt_jax.params import write_atomic

    rows = ["effort_weight,worst_settling_time,median_effort,settled,count,file"]
    rows += [f"{w:g},{m['worst_settling_time']},{m['median_effort']},{m['settled']},{m['count']},{p}" for w, m, p in front]
    write_atomic(f"{stem}_front.csv", "\n".join(rows) + "\n")
    fig, ax = plt.subplots(figsize=(6, 4))
    pts = [(m["median_effort"], m["worst_settling_time"], w) for w, m, _ in front if m["worst_settling_time"] is not None]
    if pts:
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-")
        for e, s_, w in pts:
            ax.annotate(f"w={w:g}", (e, s_), fontsize=8, xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("median effort (integral of u^2), held out")
    ax.set_ylabel("worst settling time [s], held out")
    ax.set_title("trade-off front of fxt tune --sweep")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(f"{stem}_front.png", dpi=120)
    plt.close(fig)
    print("\n".join(rows))
    print(f"wrote {stem}_front.csv, {stem}_front.png")


# --- parser ------------------------------------------------------------------------------------

DESCRIPTION = """\
fxt: adaptive fuzzy fixed-time control (strict-feedback systems with mismatched disturbances)
as a differentiable JAX closed loop. Equation numbers refer to the seed paper.

  fxt simulate --preset paper-case1-damped     one trajectory: npz, metrics.json, plot
  fxt reproduce                                the paper's Section 4, figures and REPORT.md
  fxt bound --preset paper-case1               Theorem 1's settling-time bound, or why none
  fxt montecarlo --preset paper-case1-damped --box 3 --n 10000 --compare-finite-time
                                               is settling time independent of x0?
  fxt tune                                     tune psi, ell, b, delta for [-3, 3]^2 -> tuned.json
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fxt", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"fxt-jax {fxt_jax.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("simulate", help="simulate one closed-loop trajectory",
                       description="Simulate the closed loop (plant, fuzzy systems, observers, adaptive laws) "
                       "with a fixed-step integrator under lax.scan. Writes DIR/trajectory.npz "
                       "(t, x, u, chi_hat, psi_hat, phi, vartheta, theta_norm, effort, alive), "
                       "DIR/metrics.json and DIR/trajectory.png.")
    _add_param_source(p)
    _add_sim_options(p)
    p.add_argument("--out", metavar="DIR", default="out/simulate", help="output folder (default out/simulate)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("reproduce", help="reproduce the paper's Section 4 (both cases, Figures 2-11)",
                       description="Run both cases of Section 4 with the observer as printed and damped "
                       "(k_i = 2 sqrt(delta_i)) and the finite-time comparison; write figures in the "
                       "layout of Figures 2-11, metrics.json and REPORT.md (measured vs claimed).")
    p.add_argument("--t1", type=float, default=20.0, help="horizon (default 20 s, as in the paper)")
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step (default 1e-3)")
    p.add_argument("--out", metavar="DIR", default="out/reproduce", help="output folder (default out/reproduce)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("bound", help="Theorem 1's settling-time bound for a parameter set",
                       description="Evaluate Lemma 4 / Theorem 1: alpha, omega_1, omega_2_bar, rho_1,k, "
                       "rho_2,k, c_1 and the bound T, minimised over the free constants p, b_1, b_2. "
                       "Where no admissible constants exist, say which condition fails and what gain "
                       "would fix it.")
    _add_param_source(p)
    p.add_argument("--eta0", type=float, default=0.5, help="Lemma 4's eta_0 in (0, 1) (default 0.5)")
    p.add_argument("--c1", choices=("derived", "printed"), default="derived",
                   help="c_1 as derived from (56) (default) or as printed in Theorem 1")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_bound)

    p = sub.add_parser("montecarlo", help="vmapped Monte-Carlo over initial states: check the fixed-time claim",
                       description="Run the closed loop from many initial states (vmapped, sharded over all "
                       "JAX devices, metrics accumulated in the scan, processed in chunks) and report the "
                       "status of every sample, statistics over the settled ones, and a verdict on "
                       "settling time against ||x0||: bounded and flat, growing, or not stable beyond a "
                       "radius. Writes DIR/samples.npz, DIR/summary.json, DIR/settling_vs_norm.png and, "
                       "for 2-D plants, DIR/region.png.")
    _add_param_source(p)
    _add_sim_options(p, t1=10.0)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--box", type=float, metavar="R", help="uniform in [-R, R]^n (the default, R = 1)")
    where.add_argument("--ball", metavar="R|R0,R1", help="uniform in the ball ||x|| <= R, or the shell R0 <= ||x|| <= R1")
    where.add_argument("--grid", metavar="R,N", help="regular grid of N points per axis on [-R, R]^n (N^n samples)")
    where.add_argument("--x0-file", metavar="FILE", help="initial states from a CSV or .npy file, one per row")
    p.add_argument("--n", type=int, default=1000, help="number of samples for --box/--ball (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument("--compare-finite-time", action="store_true",
                   help="also run the finite-time controller of Section 4 on the same samples")
    p.add_argument("--perturb", metavar="NAME=S,...",
                   help="robustness axis: multiply plant constants by per-sample factors uniform in [1-S, 1+S], "
                   "e.g. --perturb m=0.2,L=0.1")
    p.add_argument("--chunk", type=int, default=4096, help="samples per compiled call (default 4096)")
    p.add_argument("--bins", type=int, default=8, help="number of ||x0|| bins for the verdict (default 8)")
    p.add_argument("--out", metavar="DIR", default="out/montecarlo", help="output folder (default out/montecarlo)")
    p.set_defaults(func=cmd_montecarlo)

    p = sub.add_parser("tune", help="gradient-based tuning of psi, ell, b, delta (the main job)",
                       description="Minimise a smooth surrogate of settling time plus a weighted control effort "
                       "over a batch of initial states with Adam (optax), differentiating through the "
                       "checkpointed scan. Constraints are kept by reparameterisation (psi, ell, delta > 0, "
                       "b in (-1/n, 0), beta > 1). Writes a parameter set that fxt simulate/montecarlo "
                       "--params take as is, with provenance and exact before/after metrics on held-out "
                       "initial states, plus FILE-stem.history.json and FILE-stem.png. With no arguments: "
                       "from paper-case1-damped over the box [-3, 3]^2, writing tuned.json.")
    _add_param_source(p, default_preset="paper-case1-damped")
    _add_sim_options(p, t1=4.0, dt=2e-3)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--box", type=float, metavar="R", help="training/held-out states uniform in [-R, R]^n (default 3)")
    where.add_argument("--x0-file", metavar="FILE", help="training/held-out states drawn from this CSV/.npy file")
    p.add_argument("--n", type=int, default=48, help="initial states per step (default 48)")
    p.add_argument("--steps", type=int, default=150, help="optimiser steps (default 150)")
    p.add_argument("--lr", type=float, default=0.05, help="Adam learning rate on the unconstrained scale (default 0.05)")
    p.add_argument("--effort-weight", type=float, default=1e-3, help="weight of the effort integral (default 1e-3)")
    p.add_argument("--peak-weight", type=float, default=0.0, help="weight of a soft peak |u| penalty (default 0)")
    p.add_argument("--aggregate", choices=("mean", "softmax", "cvar"), default="mean",
                   help="batch aggregate: mean (default), soft worst case (log-sum-exp) or CVaR")
    p.add_argument("--temperature", type=float, default=0.25, help="soft worst-case temperature in s (default 0.25)")
    p.add_argument("--cvar-alpha", type=float, default=0.2, help="CVaR fraction of worst samples (default 0.2)")
    p.add_argument("--tune", default="psi,ell,b,delta",
                   help="keys to tune, from psi,ell,b,delta,observer_damping,beta,gamma,mu (default psi,ell,b,delta)")
    p.add_argument("--seed", type=int, default=0, help="seed of the batches and the held-out set (default 0)")
    p.add_argument("--fixed-batch", action="store_true", help="reuse one batch of initial states every step")
    p.add_argument("--free-damping", action="store_true",
                   help="keep observer_damping at its starting value while delta is tuned (default: it follows "
                        "delta at the starting damping ratio, k_i = k_i0 sqrt(delta_i / delta_i0))")
    p.add_argument("--patience", type=int, default=40, help="early stop after this many steps without improvement")
    p.add_argument("--holdout-n", type=int, default=400, help="held-out initial states for the before/after check")
    p.add_argument("--sweep", metavar="W,W,...", help="tune for each effort weight and write the front (FILE-stem_front.csv/.png)")
    p.add_argument("--out", metavar="FILE", default="tuned.json", help="output parameter set (default tuned.json)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--resume", action="store_true", help="continue from FILE.ckpt.npz left by an interrupted run")
    p.set_defaults(func=cmd_tune)
    return parser


BATCHED_COMMANDS = ("montecarlo", "tune")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if hasattr(sys.stdout, "reconfigure"):
        sys.stdout.reconfigure(line_buffering=True)  # progress lines appear as they happen, piped too
    # batched commands expose every CPU core as a host device (the sample axis is sharded
    # over them); must happen before JAX initialises its backend
    hostconfig.configure(hostconfig.cpu_cores() if args.command in BATCHED_COMMANDS else None)
    import jax

    jax.config.update("jax_enable_x64", getattr(args, "dtype", "float64") == "float64")
    from fxt_jax.params import ParamError

    try:
        args.func(args)
    except (CLIError, ParamError, FileExistsError) as exc:
        print(f"fxt {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"fxt {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
