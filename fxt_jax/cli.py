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

from fxt_jax import presets

EXIT_BAD_INPUT = 2


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fxt-jax")
    except PackageNotFoundError:  # running from a source tree
        return "unknown"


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


# --- parser ------------------------------------------------------------------------------------

DESCRIPTION = """\
fxt: adaptive fuzzy fixed-time control (strict-feedback systems with mismatched disturbances)
as a differentiable JAX closed loop. Equation numbers refer to the seed paper.

  fxt simulate --preset paper-case1-damped     one trajectory: npz, metrics.json, plot
  fxt reproduce                                the paper's Section 4, figures and REPORT.md
  fxt bound --preset paper-case1               Theorem 1's settling-time bound, or why none
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fxt", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"fxt-jax {_version()}")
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
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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
