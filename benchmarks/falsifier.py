"""The falsifier and the region search against what a user would do instead: a dense scan.

    python benchmarks/falsifier.py [--json benchmarks/results/bench_falsifier.json]

1. tuned-case1 in [-3, 3]^2: the worst settling time of a 101 x 101 grid (10,201 runs)
   against ``fxt falsify --budget 2000`` (and random sampling at 2000).
2. tuned-case1 under m, L, M x U(0.7, 1.3): random sampling of 10^4 (x0, draw) pairs
   against the falsifier at a fifth of that budget.
3. paper-case1-damped: the smallest ||x0|| that does not settle within 10 s in a dense
   polar scan (radii 1.45-1.70 every 0.0025, 180 directions) against ``fxt region``'s radius.
All at dt = 1e-3, 10 s horizons unless said; times on this machine.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import table, timed, write_json  # noqa: E402

import numpy as np  # noqa: E402

from fxt_jax.params import presets
from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.search.falsify import FalsifyConfig, exact_score, falsify  # noqa: E402
from fxt_jax.sim.metrics import Status  # noqa: E402
from fxt_jax.analysis.montecarlo import montecarlo  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.search.region import region  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling  # noqa: E402
from fxt_jax.sim.scenario import ScenarioSpec  # noqa: E402

TEN = SimOptions(t1=10.0, dt=1e-3)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", default="benchmarks/results/bench_falsifier.json")
    args = ap.parse_args()
    rows, record = [], {}
    tuned = presets.get("tuned-case1")

    grid, t_grid = timed(
        lambda: montecarlo(tuned, Sampling("grid", 3.0, per_axis=101), options=TEN)
    )
    g = grid.runs["fixed-time"].summary
    rows.append(["1 grid 101x101", 10201, f"{g['settling_time']['max']:.3f}", f"{t_grid:.0f}"])
    fal, t_fal = timed(
        lambda: falsify(tuned, FalsifyConfig(region=Sampling("box", 3.0), budget=2000))
    )
    rows.append(["1 falsify", fal.evaluations, f"{fal.worst['settling_time']:.3f}", f"{t_fal:.0f}"])
    rows.append(["1 random, same budget", 2000, f"{fal.random_baseline['settling_time']:.3f}", "-"])
    record["grid_vs_falsifier"] = {
        "grid_worst": g["settling_time"]["max"],
        "grid_runs": 10201,
        "grid_seconds": t_grid,
        "falsifier": fal.worst,
        "falsifier_evaluations": fal.evaluations,
        "falsifier_seconds": t_fal,
        "random_baseline": fal.random_baseline,
    }

    spec = ScenarioSpec("plant-constants", {k: {"scale": [0.7, 1.3]} for k in ("m", "L", "M")})
    rnd, t_rnd = timed(
        lambda: montecarlo(
            tuned, Sampling("box", 3.0), count=10_000, seed=7, options=TEN, scenario=spec
        )
    )
    r = rnd.runs["fixed-time"].result.summary
    worst_random = float(np.max(exact_score(r.status, r.settling_time, r.t_fail, TEN.t1)))
    rows.append(["2 random 10^4 (x0, draw)", 10_000, f"{worst_random:.3f}", f"{t_rnd:.0f}"])
    fs, t_fs = timed(
        lambda: falsify(
            tuned, FalsifyConfig(region=Sampling("box", 3.0), budget=2000), spec, baseline=False
        )
    )
    rows.append(
        [
            "2 falsify (x0 and draw)",
            fs.evaluations,
            f"{fs.worst['settling_time']:.3f}",
            f"{t_fs:.0f}",
        ]
    )
    record["scenario"] = {
        "random_worst": worst_random,
        "random_runs": 10_000,
        "falsifier": fs.worst,
        "falsifier_evaluations": fs.evaluations,
    }

    paper = presets.get("paper-case1-damped")
    radii = np.arange(1.45, 1.70 + 1e-9, 0.0025)
    angles = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    x0s = np.array([[r * np.cos(a), r * np.sin(a)] for r in radii for a in angles])
    scan, t_scan = timed(lambda: run_batch(paper, x0s, TEN))
    failed = scan.summary.status != Status.SETTLED
    scan_radius = float(np.min(np.linalg.norm(x0s[failed], axis=1))) if failed.any() else None
    rows.append(
        ["3 polar scan: smallest failing ||x0||", len(x0s), f"{scan_radius:.3f}", f"{t_scan:.0f}"]
    )
    reg, t_reg = timed(
        lambda: region(paper, FalsifyConfig(budget=400, starts=8), r_max=5.0, tol=0.02)
    )
    rows.append(
        [
            "3 fxt region: radius / failure found",
            reg.evaluations,
            f"{reg.radius:.3f} / {reg.counterexample_norm:.3f}",
            f"{t_reg:.0f}",
        ]
    )
    record["region"] = {
        "scan_smallest_failing_norm": scan_radius,
        "scan_runs": len(x0s),
        "scan_seconds": t_scan,
        "region_radius": reg.radius,
        "region_counterexample_norm": reg.counterexample_norm,
        "region_evaluations": reg.evaluations,
        "region_seconds": t_reg,
        "statement": reg.statement,
    }
    print(table(rows, ["what", "trajectories", "worst settling [s] / radius", "seconds"]))
    write_json(args.json, record)


if __name__ == "__main__":
    main()
