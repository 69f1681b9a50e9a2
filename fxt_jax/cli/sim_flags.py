"""The simulation flags every ``fxt`` command shares: --t1, --dt, --integrator (auto by
default) and its tolerances, --eps, --dtype, --settle (``fxt_jax.cli.common`` re-exports
them)."""

from __future__ import annotations

import argparse

from fxt_jax.cli.flags import check_horizon
from fxt_jax.sim.integrators import INTEGRATORS
from fxt_jax.sim.options import ADAPTIVE, AUTO, DTYPES, SETTLE_MODES, SimOptions


def add_sim_options(
    p: argparse.ArgumentParser,
    defaults: SimOptions = SimOptions(),
    t1_help: str | None = None,
    adaptive: bool = False,
    dt_role: str = "the spacing of a stored trajectory",
) -> None:
    """--t1, --dt, --integrator, --eps, --dtype, --settle with the defaults of ``defaults``;
    with ``adaptive`` also ``--integrator adaptive`` and its --rtol, --atol (``dt_role``: what
    --dt is then)."""
    p.add_argument(
        "--t1",
        type=float,
        default=defaults.t1,
        help=t1_help or f"horizon in seconds (default {defaults.t1:g})",
    )
    p.add_argument(
        "--dt",
        type=float,
        default=defaults.dt,
        help=f"fixed step in seconds; must divide t1 (default {defaults.dt:g})",
    )
    p.add_argument(
        "--integrator",
        choices=(AUTO, *INTEGRATORS, ADAPTIVE) if adaptive else tuple(INTEGRATORS),
        default=defaults.integrator,
        help=f"default {defaults.integrator}"
        + (
            "; auto: adaptive wherever error-controlled steps apply, rk4 at --dt where they "
            "do not (the command prints which ran and why); adaptive: error-controlled steps "
            "per trajectory (continuous control, with or without a limit, or sampled-data "
            f"control in a batch; --dt is then {dt_role}); rk4: fixed steps of --dt"
            if adaptive
            else ""
        ),
    )
    if adaptive:
        p.add_argument(
            "--rtol",
            type=float,
            default=defaults.rtol,
            help=f"relative tolerance of adaptive steps (default {defaults.rtol:g})",
        )
        p.add_argument(
            "--atol",
            type=float,
            default=defaults.atol,
            help=f"absolute tolerance of adaptive steps (default {defaults.atol:g})",
        )
        p.add_argument(
            "--max-steps",
            type=int,
            default=defaults.max_steps,
            help="most attempted adaptive steps per trajectory; auto finishes a trajectory "
            f"that needs more on rk4 (default {defaults.max_steps})",
        )
    p.add_argument(
        "--eps",
        type=float,
        default=defaults.eps,
        help=f"settling band for max_i |x_i| (default {defaults.eps:g})",
    )
    p.add_argument(
        "--dtype", choices=DTYPES, default=defaults.dtype or DTYPES[0], help=f"default {DTYPES[0]}"
    )
    p.add_argument(
        "--settle",
        choices=SETTLE_MODES,
        default=defaults.settle,
        help="settling time at the first sample after the last one outside the band, or at the "
        f"interpolated band crossing (steadier under a larger --dt; default {defaults.settle})",
    )


def given(args, dest: str) -> bool:
    """Whether the flag of ``dest`` was typed (not its default): ``args._given``, the parser's."""
    return dest in getattr(args, "_given", ())


def sim_options(args, base: SimOptions = SimOptions(), t1: float | None = None) -> SimOptions:
    """The validated SimOptions of the flags of :func:`add_sim_options` (InputError if bad);
    ``t1`` is the horizon when the command picks it (else --t1, else ``base``'s).

    A horizon of too many steps names --t1 when --t1 was typed and --dt was not."""
    t1 = t1 if t1 is not None else (base.t1 if args.t1 is None else args.t1)
    if given(args, "t1") and not given(args, "dt"):
        check_horizon(t1, args.dt, base.t0)
    return base.replace(
        rtol=getattr(args, "rtol", base.rtol),
        atol=getattr(args, "atol", base.atol),
        max_steps=getattr(args, "max_steps", base.max_steps),
        t1=t1,
        dt=args.dt,
        integrator=args.integrator,
        eps=args.eps,
        dtype=args.dtype,
        settle=args.settle,
    )
