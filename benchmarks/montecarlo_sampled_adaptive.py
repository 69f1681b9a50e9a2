"""Monte-Carlo under sampled-data control: error-controlled steps against fixed RK4.

    python benchmarks/montecarlo_sampled_adaptive.py [--n 10000]
        [--json benchmarks/results/bench_montecarlo_sampled_adaptive.json]

Robust-arm (|u| <= 20, Tc = 10 ms, noise 1e-3, drawn plant constants and disturbances), the
same ``--n`` states of [-3, 3]^2 and draws for both solvers, 10 s: ``fxt_jax.run_batch``
with RK4 at dt = 1e-3 (``--integrator rk4``) and with ``integrator="adaptive"`` (DP5,
rtol = atol = 1e-7, every control instant a step boundary; what ``fxt montecarlo
--scenario robust-arm`` runs under ``auto`` at this size), for the shipped robust-arm sets
of the fixed-time law, PID and ADRC. Each time includes its compilation (a fresh one per
solver and set). Exits non-zero when a status differs or a settling time moves by more
than the fixed grid's dt (the fixed loop reports the first sample after the last exit, the
adaptive one the exit itself).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import numpy as np  # noqa: E402

from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states  # noqa: E402
from fxt_jax.params import presets  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.sim.scenario import batch_inputs, load_spec  # noqa: E402

SETS = ("tuned-default-robust-arm", "tuned-pid-robust-arm", "tuned-adrc-robust-arm")
SOLVERS = {
    "rk4": SimOptions(t1=10.0, dt=1e-3, integrator="rk4"),  # auto would take adaptive steps
    "adaptive": SimOptions(t1=10.0, dt=1e-3, integrator="adaptive"),
}


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--json", default="benchmarks/results/bench_montecarlo_sampled_adaptive.json")
    args = ap.parse_args()
    spec = load_spec("robust-arm")
    x0s = sample_initial_states(Sampling("box", 3.0), 2, args.n, 11)
    rows, record, bad = [], {"n": args.n, "scenario": spec.as_dict()}, False
    for name in SETS:
        p = presets.get(name)
        kw, _ = batch_inputs(spec, p, args.n, 11, "float64")
        out = {}
        for label, opts in SOLVERS.items():
            t = time.perf_counter()
            res = run_batch(p, x0s, opts, **kw)
            out[label] = (res, time.perf_counter() - t)
        (f, t_f), (a, t_a) = out["rk4"], out["adaptive"]
        same = f.summary.status == a.summary.status
        both = same & (f.summary.status == 0)
        lag = f.summary.settling_time[both] - a.summary.settling_time[both]
        effort = np.abs(a.summary.effort[both] / f.summary.effort[both] - 1)
        steps = a.steps["accepted"]
        bad |= (not same.all()) or bool(np.any((lag < -1e-6) | (lag > 1e-3 + 1e-6)))
        record[name] = {
            "rk4_seconds": t_f,
            "adaptive_seconds": t_a,
            "statuses_identical": float(same.mean()),
            "settled": int(np.sum(f.summary.status == 0)),
            "settling_lag_max": float(lag.max(initial=0.0)),
            "settling_lag_min": float(lag.min(initial=0.0)),
            "effort_rel_max": float(effort.max(initial=0.0)),
            "accepted_mean": float(steps.mean()),
            "rejected_mean": float(a.steps["rejected"].mean()),
        }
        rows.append(
            [
                name,
                f"{t_f:.1f}",
                f"{t_a:.1f}",
                f"{t_f / t_a:.2f}x",
                f"{same.mean():.2%}",
                f"{lag.min(initial=0):.4f}..{lag.max(initial=0):.4f}",
                f"{effort.max(initial=0):.1e}",
                f"{steps.mean():.0f}",
            ]
        )
    head = ["set", "RK4 s", "adaptive s", "speed-up", "same status", "lag [s]", "effort", "steps"]
    print(table(rows, head))
    write_json(args.json, record)
    if bad:
        print("a status differs or a settling time moved beyond dt", file=sys.stderr)
    return int(bad)


if __name__ == "__main__":
    sys.exit(main())
