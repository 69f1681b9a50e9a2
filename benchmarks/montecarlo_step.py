"""The larger-step lever for the Monte-Carlo target (issue 14, target 1), measured.

    python benchmarks/montecarlo_step.py [--subset 10000] [--full 100000] [--json ...]

paper-case1-damped over [-3, 3]^2, 10 s, float64, RK4. On a subset of states it runs the
reference step dt = 1e-3 (the sample rule, what ``fxt montecarlo`` does by default), a
refinement dt = 5e-4 (how much the reference itself moves), and larger steps with the
settling time read at the sample or at the interpolated band crossing (``--settle
crossing``): statuses identical or not (and how many differ from the refinement's, so a
sample that the reference itself has not resolved is seen as such), how many settled samples
move by more than 2 ms, p99 and max of the move, and wall time. Then, unless ``--full 0``,
the end-to-end library call for 10^5 states at the largest step whose statuses were
identical, beside the default.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import numpy as np  # noqa: E402

from fxt_jax.params import presets
from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.analysis.montecarlo import montecarlo  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states  # noqa: E402

CANDIDATES = [
    (5e-4, "sample"),
    (2e-3, "sample"),
    (2e-3, "crossing"),
    (4e-3, "crossing"),
    (5e-3, "crossing"),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", type=int, default=10_000)
    ap.add_argument("--full", type=int, default=100_000)
    ap.add_argument("--json", default="benchmarks/results/bench_montecarlo_step.json")
    args = ap.parse_args(argv)
    p = presets.get("paper-case1-damped")
    x0s = sample_initial_states(Sampling("box", 3.0), 2, args.subset, seed=0)
    ref = run_batch(p, x0s, SimOptions(t1=10.0, dt=1e-3, integrator="rk4"))
    ref_s = ref.summary
    settled = ref_s.status == 0
    rows = [["1e-3 (reference)", "sample", "-", "-", "-", "-", "-", f"{ref.seconds:.1f}"]]
    records = [{"dt": 1e-3, "settle": "sample", "seconds": ref.seconds}]
    refined = None  # the statuses at dt = 5e-4, the first candidate
    for dt, settle in CANDIDATES:
        run = run_batch(p, x0s, SimOptions(t1=10.0, dt=dt, settle=settle, integrator="rk4"))
        r = run.summary
        refined = r.status if refined is None else refined
        same = bool(np.array_equal(r.status, ref_s.status))
        move = np.abs(r.settling_time - ref_s.settling_time)[settled & (r.status == 0)]
        rec = {
            "dt": dt,
            "settle": settle,
            "statuses_identical": same,
            "status_changes": int(np.sum(r.status != ref_s.status)),
            "changed_samples": np.flatnonzero(r.status != ref_s.status).tolist(),
            "status_changes_vs_5e-4": int(np.sum(r.status != refined)),
            "settled": int(settled.sum()),
            "moved_over_2ms": int(np.sum(move > 2e-3)),
            "p99_move_ms": float(np.quantile(move, 0.99) * 1e3),
            "max_move_ms": float(move.max() * 1e3),
            "seconds": run.seconds,
        }
        records.append(rec)
        rows.append(
            [
                f"{dt:g}",
                settle,
                "yes" if same else f"no ({rec['status_changes']})",
                rec["status_changes_vs_5e-4"],
                f"{rec['moved_over_2ms']}/{rec['settled']}",
                f"{rec['p99_move_ms']:.2f}",
                f"{rec['max_move_ms']:.1f}",
                f"{run.seconds:.1f}",
            ]
        )
    rows[0][3] = records[1]["status_changes"]  # the reference against the refinement
    rows[1][3] = "-"
    print(f"subset: {args.subset} states in [-3, 3]^2, 10 s, float64; moves against dt = 1e-3")
    print(
        table(
            rows,
            [
                "dt",
                "settle",
                "statuses same",
                "differ from 5e-4",
                "moved > 2 ms",
                "p99 ms",
                "max ms",
                "seconds",
            ],
        )
    )
    full = {}
    if args.full:
        ok = [r for r in records[1:] if r.get("statuses_identical") and r["dt"] > 1e-3]
        dt, settle = (ok[-1]["dt"], ok[-1]["settle"]) if ok else (1e-3, "sample")
        for label, options in (
            ("default dt = 1e-3", SimOptions(t1=10.0, integrator="rk4")),
            (f"dt = {dt:g}, {settle}", SimOptions(t1=10.0, dt=dt, settle=settle, integrator="rk4")),
        ):
            t = time.perf_counter()
            out = montecarlo(p, Sampling("box", 3.0), count=args.full, options=options)
            seconds = time.perf_counter() - t
            full[label] = {"seconds": seconds, **out.runs["fixed-time"].summary["counts"]}
            print(f"{args.full} states, {label}: {seconds:.1f} s end to end, {full[label]}")
    write_json(args.json, {"subset": args.subset, "rows": records, "full": full})
    return 0


if __name__ == "__main__":
    sys.exit(main())
