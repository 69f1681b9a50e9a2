"""``fxt bound``: Theorem 1's settling-time bound for a parameter set, or why there is none."""

from __future__ import annotations

from fxt_jax.cli.common import CLIError, add_param_source, load_params
from fxt_jax.model.theory import C1_FORMULAS

HELP = "Theorem 1's settling-time bound for a parameter set"
DESCRIPTION = (
    "Evaluate Lemma 4 / Theorem 1: alpha, omega_1, omega_2_bar, rho_1,k, rho_2,k, c_1 and the "
    "bound T, "
    "minimised over the free constants p, b_1, b_2. Where no admissible constants exist, say which "
    "condition fails and what gain would fix it."
)


def register(sub) -> None:
    p = sub.add_parser("bound", help=HELP, description=DESCRIPTION)
    add_param_source(p)
    p.add_argument(
        "--eta0", type=float, default=0.5, help="Lemma 4's eta_0 in (0, 1) (default 0.5)"
    )
    p.add_argument(
        "--c1",
        choices=C1_FORMULAS,
        default=C1_FORMULAS[0],
        help="c_1 as derived from (56) (default) or as printed in Theorem 1",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args) -> None:
    from fxt_jax.io.files import to_json
    from fxt_jax.model.theory import format_report, theorem1

    if not 0 < args.eta0 < 1:
        raise CLIError(f"--eta0 {args.eta0!r}: must be in (0, 1)")
    params = load_params(args)
    if params.controller != "fixed-time":
        raise CLIError(
            f"controller {params.controller}: Theorem 1 bounds the paper's fixed-time law only; "
            "fxt region measures any controller"
        )
    report = theorem1(params, eta0=args.eta0, c1_formula=args.c1)
    print(to_json(report.as_dict()).rstrip() if args.json else format_report(report))
