"""The falsifier and the region search with error-controlled steps, beside fixed RK4.

    python benchmarks/search_adaptive.py [--json benchmarks/results/bench_search_adaptive.json]

The two searches of ``benchmarks/falsifier.py`` that the docs quote, each run twice in this
process, in this order: on RK4 at dt = 1e-3 (the docs' numbers) and with
``SimOptions(integrator="adaptive")`` (the random phase and baseline on adaptive steps, the
gradient ascent on RK4 at the same dt, each ascent step's worst point re-scored adaptively):

1. ``fxt falsify --preset tuned-case1 --budget 2000`` in [-3, 3]^2;
2. ``fxt region --preset paper-case1-damped --r-max 5`` (budget 400, 8 starts, tol 0.02).

Each row is wall time including compilation (a fresh compilation for each integrator).
Exits non-zero when a result moved by more than its tolerance (2 ms in settling time, the
region's bisection tolerance in radius).
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import table, timed, write_json  # noqa: E402

from fxt_jax.analysis.initial_states import Sampling  # noqa: E402
from fxt_jax.params import presets  # noqa: E402
from fxt_jax.search.falsify import FalsifyConfig, falsify  # noqa: E402
from fxt_jax.search.region import region  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402

SOLVERS = {
    "RK4, dt = 1e-3": SimOptions(t1=10.0, dt=1e-3, integrator="rk4"),
    "adaptive (DP5, rtol = atol = 1e-7)": SimOptions(t1=10.0, dt=1e-3, integrator="adaptive"),
}
TOL = 0.02  # the region's bisection tolerance


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", default="benchmarks/results/bench_search_adaptive.json")
    args = ap.parse_args()
    rows, record = [], {}  # write_json adds the machine: platform, devices, jax version
    tuned, paper = presets.get("tuned-case1"), presets.get("paper-case1-damped")
    for label, opts in SOLVERS.items():
        cfg = FalsifyConfig(region=Sampling("box", 3.0), budget=2000, options=opts)
        fal, t_fal = timed(lambda cfg=cfg: falsify(tuned, cfg))
        cfg = FalsifyConfig(budget=400, starts=8, options=opts)
        reg, t_reg = timed(lambda cfg=cfg: region(paper, cfg, r_max=5.0, tol=TOL))
        record[label] = {
            "falsify_worst": fal.worst,
            "falsify_evaluations": fal.evaluations,
            "falsify_rescored": fal.rescored,
            "falsify_seconds": t_fal,
            "region_radius": reg.radius,
            "region_worst_settling_time": reg.worst_settling_time,
            "region_counterexample_norm": reg.counterexample_norm,
            "region_evaluations": reg.evaluations,
            "region_seconds": t_reg,
        }
        rows.append(
            [
                label,
                f"{fal.worst['settling_time']:.3f} s at {[round(v, 2) for v in fal.worst['x0']]}",
                f"{t_fal:.0f}",
                f"{reg.radius:.3f} (T_max {reg.worst_settling_time:.2f} s), failure at "
                f"{reg.counterexample_norm:.3f}",
                f"{t_reg:.0f}",
            ]
        )
    head = ["solver", "falsify: worst", "s", "region: radius", "s"]
    print(table(rows, head))
    write_json(args.json, record)
    fixed, adaptive = (record[k] for k in SOLVERS)
    moved = abs(fixed["falsify_worst"]["score"] - adaptive["falsify_worst"]["score"]) > 2e-3
    moved |= abs(fixed["region_radius"] - adaptive["region_radius"]) > TOL * 5.0
    if moved:
        print("the adaptive searches moved beyond their tolerances", file=sys.stderr)
    return int(moved)


if __name__ == "__main__":
    sys.exit(main())
