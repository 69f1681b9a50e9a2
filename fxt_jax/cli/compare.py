"""``fxt compare``: several parameter sets on the same held-out states (and scenario draws)."""

from __future__ import annotations

import os

from fxt_jax.cli.common import (
    CLIError,
    add_output,
    add_plant_file,
    add_scenario_flags,
    add_sim_options,
    guard_output_dir,
    register_plant_files,
    sim_options,
)
from fxt_jax.sim.options import ANALYSIS_OPTIONS

DEFAULTS = ANALYSIS_OPTIONS
HELP = "several parameter sets on the same held-out initial states: one table, one figure"
DESCRIPTION = (
    "Run every SET (a preset name or a parameter-set file) from the same initial states and, with "
    "--scenario, the "
    "same draws; print and write a table (settled, diverged, and over the settled samples "
    "worst/median/p95 settling, median effort, peak |u|; "
    "the radius within which every sample settled) and a figure of settling time against ||x0||. "
    "Writes "
    "DIR/compare.json, DIR/compare.csv and DIR/compare.png."
)


def register(sub) -> None:
    p = sub.add_parser("compare", help=HELP, description=DESCRIPTION)
    p.add_argument("sets", nargs="+", metavar="SET", help="preset names or parameter-set files")
    add_sim_options(p, DEFAULTS, adaptive=True)
    add_scenario_flags(p)
    add_plant_file(p)
    p.add_argument(
        "--box",
        type=float,
        default=3.0,
        metavar="R",
        help="states uniform in [-R, R]^n (default 3)",
    )
    p.add_argument("--n", type=int, default=400, help="number of states (default 400)")
    p.add_argument(
        "--seed", type=int, default=10_000, help="seed of the states and draws (default 10000)"
    )
    add_output(p, "out/compare")
    p.set_defaults(func=run)


def _load(name):
    from fxt_jax.params import presets
    from fxt_jax.params.files import load_json

    if name in presets.PRESETS:
        return presets.get(name)
    if os.path.exists(name):
        return load_json(name)[0]
    raise CLIError(f"SET {name!r}: neither a preset ({', '.join(presets.PRESETS)}) nor a file")


def run(args) -> None:
    from fxt_jax.analysis.compare import ROW_KEYS, compare
    from fxt_jax.analysis.initial_states import Sampling, check_below_blowup
    from fxt_jax.errors import whole_number
    from fxt_jax.io.files import save_all, staged_output, write_atomic, write_json
    from fxt_jax.report.figures import settling_vs_norm_figure

    repeated = sorted({name for name in args.sets if args.sets.count(name) > 1})
    if repeated:
        raise CLIError(f"SET {repeated[0]!r} is named twice: give each set once")
    options = sim_options(args, DEFAULTS)
    sampling = Sampling("box", args.box)
    check_below_blowup(sampling, options.blowup)
    whole_number("count", args.n, 1)
    whole_number("seed", args.seed, 0, 2**63 - 1)
    guard_output_dir(args)  # the cheap checks come before a plant file is imported
    register_plant_files(args)
    sets = {name: _load(name) for name in args.sets}
    spec = scenario_of_first(args, sets)
    out = compare(
        sets, sampling, count=args.n, seed=args.seed, options=options, scenario=spec, progress=print
    )
    cell = lambda v: "" if v is None else str(v)  # noqa: E731  (an empty CSV cell: no value)
    lines = ["set," + ",".join(ROW_KEYS)] + [
        f"{k}," + ",".join(cell(r[c]) for c in ROW_KEYS) for k, r in out.rows.items()
    ]
    summaries = {label: res.summary for label, res in out.results.items()}
    with staged_output(args.out, force=args.force) as tmp:
        write_json(os.path.join(tmp, "compare.json"), out.to_dict())
        write_atomic(os.path.join(tmp, "compare.csv"), "\n".join(lines) + "\n")
        fig = lambda: settling_vs_norm_figure(out.x0, summaries, options.t1)  # noqa: E731
        written = ["compare.json", "compare.csv", *save_all({"compare.png": fig}, tmp)]
    fmt = lambda v: "-" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))  # noqa: E731
    print(
        "\n".join(
            ["  ".join(ROW_KEYS)]
            + [f"{k}: " + "  ".join(fmt(r[c]) for c in ROW_KEYS) for k, r in out.rows.items()]
        )
    )
    print(f"wrote {args.out}/{', '.join(written)}")


def scenario_of_first(args, sets):
    from fxt_jax.cli.common import scenario_of

    return scenario_of(args, next(iter(sets.values())))
