"""``fxt reproduce``: the paper's Section 4 -> REPORT.md, metrics.json, Figures 2-11."""

from __future__ import annotations

from fxt_jax.cli.common import add_output, guard_output_dir
from fxt_jax.sim.options import SimOptions

HELP = "reproduce the paper's Section 4 (both cases, Figures 2-11)"
DESCRIPTION = (
    "Run both cases of Section 4 with the observer as printed and damped (k_i = 2 sqrt(delta_i)) "
    "and the "
    "finite-time comparison; write figures in the layout of Figures 2-11, metrics.json and "
    "REPORT.md "
    "(measured vs claimed)."
)


def register(sub) -> None:
    p = sub.add_parser("reproduce", help=HELP, description=DESCRIPTION)
    d = SimOptions()
    p.add_argument(
        "--t1", type=float, default=d.t1, help=f"horizon (default {d.t1:g} s, as in the paper)"
    )
    p.add_argument("--dt", type=float, default=d.dt, help=f"RK4 step (default {d.dt:g})")
    add_output(p, "out/reproduce")
    p.set_defaults(func=run)


def run(args) -> None:
    from fxt_jax.io.files import staged_output
    from fxt_jax.report.reproduce import reproduce

    SimOptions(t1=args.t1, dt=args.dt)
    guard_output_dir(args)
    with staged_output(args.out, force=args.force) as tmp:
        reproduce(tmp, t1=args.t1, dt=args.dt, progress=print)
    print(f"wrote {args.out}/REPORT.md, metrics.json and figures fig02..fig11")
