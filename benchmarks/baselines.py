"""The paper's controller against the controllers an engineer would use instead, side by side.

    python benchmarks/baselines.py [--n 400] [--budget 256] [--reproduce 64]
        [--json benchmarks/results/bench_baselines.json] [--figures docs]

Every controller (the paper's fixed-time law tuned nominally and under robust-arm by ``fxt
tune`` with nothing else, and on the paper's four keys (``--tune paper``, the defaults
before), and on eight keys by hand; its finite-time law; PID, ADRC and super-twisting, each a
shipped preset made by ``fxt tune`` with its default budget from its default start), and
the best point of each baseline's textbook grid
(``tuning.textbook``: PID by pole placement, ADRC by its bandwidths, super-twisting by k1, k2
over L; the best per condition, most settled then the lowest worst case) runs from the same
``--n`` initial states in [-3, 3]^2 and, under a scenario, the same draws, under three
conditions:

* (a) ``nominal``: the paper's continuous loop, no actuator limit;
* (b) ``limited``: the nominal plant with |u| <= 20, Tc = 10 ms, noise sigma 1e-3;
* (c) ``robust-arm``: (b) plus plant constants, disturbance amplitudes and frequency drawn
  per state (docs/scenarios.md).

Per controller and condition: settled, diverged, worst and p95 settling (of the settled),
median effort, median chattering, max peak |u|, and the falsifier's worst case (``fxt
falsify`` with ``--budget`` evaluations, over x0 and the scenario's ranges). Then settling
time against ||x0|| from 0.01 to 100 (16 directions per norm) under (a) and (b), the curve
the fixed-time claim is about. With ``--reproduce K`` the PID and ADRC rows under (b) and (c)
are re-run on the first K states by the independent numpy/scipy loop of
tests/reference_baselines.py and the settled counts compared.

Prints the tables, writes JSON, benchmarks/results/baselines_table.md (the table
docs/baselines.md includes), docs/baselines_settling_vs_norm.png and docs/baselines_cdf.png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import machine, table, write_json  # noqa: E402

from fxt_jax.analysis.compare import compare  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states  # noqa: E402
from fxt_jax.io.files import save_figure  # noqa: E402
from fxt_jax.params import presets  # noqa: E402
from fxt_jax.search.falsify import FalsifyConfig, falsify  # noqa: E402
from fxt_jax.sim.metrics import Status  # noqa: E402
from fxt_jax.sim.scenario import ScenarioSpec, load_spec  # noqa: E402
from tuning import textbook  # noqa: E402
from tuning.space import assign  # noqa: E402

CONTROLLERS = {
    "fixed-time, default tune": "tuned-default",
    "fixed-time, default tune under robust-arm": "tuned-default-robust-arm",
    "fixed-time, paper's four keys, nominal": "tuned-case1",
    "fixed-time, paper's four keys, robust-arm": "tuned-robust-arm-defaults",
    "fixed-time, eight keys by hand, robust-arm": "tuned-robust-arm-more-keys",
    "finite-time (Section 4), tuned": "tuned-finite-time",
    "PID, tuned": "tuned-pid",
    "PID, tuned under robust-arm": "tuned-pid-robust-arm",
    "ADRC, tuned": "tuned-adrc",
    "ADRC, tuned under robust-arm": "tuned-adrc-robust-arm",
    "super-twisting, tuned": "tuned-sta",
    "super-twisting, tuned under robust-arm": "tuned-sta-robust-arm",
}
# each baseline's textbook grid (tuning.textbook), its best point a row of its own per condition
TEXTBOOK = {"PID": "pid", "ADRC": "adrc", "super-twisting": "sta"}
LIMITED = ScenarioSpec("limited", {"u_max": 20.0, "control_period": 0.01, "noise": 1e-3})
CONDITIONS = {"nominal": None, "limited": LIMITED, "robust-arm": load_spec("robust-arm")}
NORMS = np.logspace(-2, 2, 17)
DIRECTIONS = 16


def _fmt(v, digits=3):
    return "-" if v is None else f"{v:.{digits}g}"


def row_of(res, count: int) -> dict:
    """The statistics of one controller under one condition from its batch summary."""
    s = res.summary
    status = np.asarray(s.status)
    settled = status == Status.SETTLED
    times = np.asarray(s.settling_time)[settled]
    diverged = status == Status.DIVERGED
    return {
        "settled": int(settled.sum()),
        "count": count,
        "diverged": int(diverged.sum()),
        "worst_settling_time": float(times.max()) if times.size else None,
        "p95_settling_time": float(np.quantile(times, 0.95)) if times.size else None,
        "median_effort": float(np.median(np.asarray(s.effort)[settled])) if times.size else None,
        "median_chattering": float(np.median(np.asarray(s.chattering)[settled]))
        if times.size
        else None,
        "max_peak_u": float(np.max(np.asarray(s.peak_u)[~diverged])) if np.any(~diverged) else None,
    }


def textbook_best(preset: str, spec, count: int, seed: int) -> tuple:
    """(label, set, row) of the best point of a baseline's textbook grid on the benchmark's
    states and draws: most settled, then the lowest worst settling time (as the tuner ranks)."""
    base = presets.get(preset)
    sets = {textbook.label(f): assign(base, g, False) for f, g in textbook.gain_sets(base)}
    out = compare(sets, count=count, seed=seed, scenario=spec)
    rows = {label: row_of(res, count) for label, res in out.results.items()}
    key = lambda k: (-rows[k]["settled"], rows[k]["worst_settling_time"] or np.inf)  # noqa: E731
    label = min(rows, key=key)
    return label, sets[label], rows[label]


def worst_case(p, spec, budget: int) -> dict:
    """The falsifier's worst case over [-3, 3]^2 (and the scenario's ranges)."""
    found = falsify(p, FalsifyConfig(budget=budget, starts=4), spec, baseline=False)
    w = found.worst
    return {
        "status": w["status"],
        "settling_time": w["settling_time"],
        "diverged_at": w["diverged_at"],
        "x0": [round(float(v), 4) for v in w["x0"]],
        "evaluations": found.evaluations,
    }


def shell_states() -> np.ndarray:
    """DIRECTIONS evenly spread directions at each norm of NORMS, shape (len * D, 2)."""
    angles = 2 * np.pi * (np.arange(DIRECTIONS) + 0.5) / DIRECTIONS
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.concatenate([r * unit for r in NORMS])


def settling_curve(sets: dict, spec) -> dict:
    """{label: worst settling time per norm (None where one direction did not settle)}."""
    x0s = shell_states()
    out = compare(sets, count=len(x0s), scenario=spec, x0s=x0s)
    curves = {}
    for label, res in out.results.items():
        status = np.asarray(res.summary.status).reshape(len(NORMS), DIRECTIONS)
        times = np.asarray(res.summary.settling_time).reshape(len(NORMS), DIRECTIONS)
        ok = (status == Status.SETTLED).all(axis=1)
        curves[label] = [float(t.max()) if good else None for t, good in zip(times, ok)]
    return curves


def reproduce(preset: str, spec, x0s, seed: int, count: int, t1=10.0, dt=1e-3) -> int:
    """How many of ``x0s`` (the first of a batch of ``count``) the independent numpy/scipy
    loop (tests/reference_baselines.py) settles under ``spec``, each state with the same draw
    (constants, noise) as in the batch."""
    import jax
    import jax.numpy as jnp
    import reference_baselines as ref

    from fxt_jax.params.schema import to_dict
    from fxt_jax.plants.registry import get_plant
    from fxt_jax.sim.loop import initial_state
    from fxt_jax.sim.sampled_data import measured
    from fxt_jax.sim.scenario import draw, worlds

    p = presets.get(preset)
    values = draw(spec, get_plant(p.plant), p.plant_constants, count, seed)
    world_all = worlds(values, seed, jnp.float64)
    knobs = spec.knobs
    periods = int(round(t1 / knobs["control_period"]))
    rest = initial_state(p.replace(x0=np.zeros(p.n)), jnp.float64)
    settled = 0
    for i, x0 in enumerate(x0s):
        world = jax.tree_util.tree_map(lambda a, i=i: a[i], world_all)
        noise = np.stack([np.asarray(measured(rest, world, j).x) for j in range(periods + 1)])
        constants = {k: float(v[i]) for k, v in values["constants"].items()}
        d = to_dict(p) | {"x0": [float(v) for v in x0], "plant_constants": constants}
        run = ref.simulate(
            d,
            t1,
            dt,
            u_max=knobs.get("u_max"),
            control_period=knobs["control_period"],
            noise=noise,
            constants=constants,
        )
        settled += ref.settling(run, t1)[0] == "settled"
    return settled


def _style(i: int, label: str) -> dict:
    """One colour per controller (tab20 has enough), solid for the paper's laws, dashed for
    the baselines."""
    import matplotlib

    paper = label.startswith(("fixed-time", "finite-time"))
    return {"color": matplotlib.colormaps["tab20"](i), "ls": "-" if paper else "--"}


def figures(curves: dict, results: dict, out_dir: str) -> list:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (cond, per) in zip(axes, curves.items()):
        for i, (label, ys) in enumerate(per.items()):
            ys = np.array([np.nan if y is None else y for y in ys])
            ax.semilogx(NORMS, ys, marker="o", ms=3, label=label, **_style(i, label))
        ax.set_title(f"{cond}: worst settling over {DIRECTIONS} directions")
        ax.set_xlabel("||x0||")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("settling time [s] (gap: a direction did not settle)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    paths = [os.path.join(out_dir, "baselines_settling_vs_norm.png")]
    save_figure(fig, paths[0])
    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 3, sharey=True)
    for ax, (cond, per) in zip(axes, results.items()):
        for i, (label, res) in enumerate(per.items()):
            status = np.asarray(res.summary.status)
            t = np.sort(np.asarray(res.summary.settling_time)[status == Status.SETTLED])
            style = _style(i, label)
            ax.step(t, np.arange(1, t.size + 1) / status.size, where="post", label=label, **style)
        ax.set_title(cond)
        ax.set_xlabel("settling time [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of states settled by t")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    paths.append(os.path.join(out_dir, "baselines_cdf.png"))
    save_figure(fig, paths[-1])
    return paths


def describe_case(w: dict) -> str:
    """``settled in 2.1 s at [x0]``, ``not settled at [x0]`` or ``diverged at 0.04 s at [x0]``."""
    where = f"x0 = {w['x0']}"
    if w["status"] == "diverged":
        return f"diverged at {w['diverged_at']:.3g} s, {where}"
    if w["status"] == "settled":
        return f"settled in {w['settling_time']:.3g} s, {where}"
    return f"not settled in {w['settling_time']:.3g} s, {where}"


def markdown(rows: dict, n: int, budget: int) -> str:
    head = (
        "| controller | condition | settled | diverged | worst | p95 | median effort | "
        f"median chattering | peak abs(u) | falsifier's worst ({budget} evaluations) |\n"
        + "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for (label, cond), r in rows.items():
        found = describe_case(r["falsifier"])
        lines.append(
            f"| {label} | {cond} | {r['settled']} / {n} | {r['diverged']} | "
            f"{_fmt(r['worst_settling_time'])} | {_fmt(r['p95_settling_time'])} | "
            f"{_fmt(r['median_effort'])} | {_fmt(r['median_chattering'])} | "
            f"{_fmt(r['max_peak_u'])} | {found} |"
        )
    return head + "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--n", type=int, default=400, help="initial states (default 400)")
    ap.add_argument("--budget", type=int, default=256, help="falsifier evaluations (default 256)")
    ap.add_argument("--reproduce", type=int, default=0, help="states re-run independently")
    ap.add_argument("--seed", type=int, default=10_000)
    ap.add_argument("--json", default="benchmarks/results/bench_baselines.json")
    ap.add_argument("--figures", default="docs")
    args = ap.parse_args()
    started = time.perf_counter()
    sets = {label: presets.get(name) for label, name in CONTROLLERS.items()}
    rows, results = {}, {}
    for cond, spec in CONDITIONS.items():
        out = compare(sets, count=args.n, seed=args.seed, scenario=spec)
        results[cond] = out.results
        for label, res in out.results.items():
            row = row_of(res, args.n)
            row["falsifier"] = worst_case(sets[label], spec, args.budget)
            rows[(label, cond)] = row
            print(f"{cond:>10}  {label}: {row['settled']}/{args.n} settled", flush=True)
        for name, preset in TEXTBOOK.items():
            point, p, row = textbook_best(preset, spec, args.n, args.seed)
            row["falsifier"] = worst_case(p, spec, args.budget)
            label = f"{name}, textbook grid's best ({point.removeprefix('textbook ')})"
            rows[(label, cond)] = row
            print(f"{cond:>10}  {label}: {row['settled']}/{args.n} settled", flush=True)
    cells = [
        [
            label,
            cond,
            f"{r['settled']}/{args.n}",
            r["diverged"],
            _fmt(r["worst_settling_time"]),
            _fmt(r["p95_settling_time"]),
            _fmt(r["median_effort"]),
            _fmt(r["median_chattering"]),
            _fmt(r["max_peak_u"]),
            describe_case(r["falsifier"]).split(", x0")[0],
        ]
        for (label, cond), r in rows.items()
    ]
    headers = ["controller", "condition", "settled", "div", "worst", "p95", "effort", "chatter"]
    print(table(cells, headers + ["peak|u|", "falsifier"]))
    curves = {c: settling_curve(sets, CONDITIONS[c]) for c in ("nominal", "limited")}
    for cond, per in curves.items():
        print(
            f"\nworst settling time against ||x0|| ({cond}; '-' where one direction did not settle)"
        )
        cells = [[label, *(_fmt(v, 2) for v in ys)] for label, ys in per.items()]
        print(table(cells, ["controller", *(f"{r:.2g}" for r in NORMS)]))
    checks = []
    if args.reproduce:
        x0s = sample_initial_states(Sampling("box", 3.0), 2, args.n, args.seed)[: args.reproduce]
        for label in ("PID, tuned under robust-arm", "ADRC, tuned under robust-arm"):
            for cond in ("limited", "robust-arm"):
                spec = CONDITIONS[cond]
                theirs = reproduce(CONTROLLERS[label], spec, x0s, args.seed, args.n)
                status = np.asarray(results[cond][label].summary.status)[: args.reproduce]
                ours = int(np.sum(status == Status.SETTLED))
                checks.append(
                    {"controller": label, "condition": cond, "count": len(x0s)}
                    | {"independent_settled": theirs, "jax_settled": ours}
                )
                print(f"independent loop, {label}, {cond}: {theirs} vs {ours} of {len(x0s)}")
    paths = figures(curves, results, args.figures)
    table_path = os.path.join(os.path.dirname(args.json), "baselines_table.md")
    with open(table_path, "w", encoding="utf-8") as fh:
        fh.write(markdown(rows, args.n, args.budget))
    print(f"wrote {', '.join(paths)}, {table_path}")
    write_json(
        args.json,
        {
            "command": "python benchmarks/baselines.py " + " ".join(sys.argv[1:]),
            "controllers": CONTROLLERS,
            "rows": [{"controller": lab, "condition": c, **r} for (lab, c), r in rows.items()],
            "settling_vs_norm": {"norms": NORMS.tolist(), "curves": curves},
            "independent": checks,
            "seconds": time.perf_counter() - started,
            "machine_info": machine(),
        },
    )


if __name__ == "__main__":
    main()
