"""Check a tuned parameter set with the independent numpy/scipy implementation.

    python benchmarks/verify_tuned.py [--tuned FILE] [--worst 10] [--random 10]
        [--json out/bench_verify_tuned.json]

Recreates the tuner's held-out initial states (seed and count from the file's provenance),
runs them with ``fxt_jax.analysis.batch.run_batch`` (RK4, the provenance's dt), and re-simulates
the ``--worst`` slowest-settling ones plus ``--random`` others with tests/reference.py
(solve_ivp DOP853, rtol 1e-10, sampled every dt), comparing status and settling time.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import TUNED_PRESET, table, write_json  # noqa: E402

import numpy as np  # noqa: E402

import reference  # noqa: E402
from fxt_jax import load_json  # noqa: E402
from fxt_jax.params import schema
from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.sim.metrics import STATUS_NAMES  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--tuned",
        default=TUNED_PRESET,
        help="a parameter set written by fxt tune (default: the tuned-case1 preset)",
    )
    ap.add_argument("--worst", type=int, default=10)
    ap.add_argument("--random", type=int, default=10)
    ap.add_argument("--json", default="out/bench_verify_tuned.json")
    args = ap.parse_args()
    tuned, raw = load_json(args.tuned)
    prov = raw["provenance"]
    hold = prov["holdout"]
    x0s = sample_initial_states(
        Sampling(**prov["config"]["sampling"]), tuned.n, hold["count"], hold["seed"]
    )
    res = run_batch(tuned, x0s, SimOptions(t1=hold["t1"], dt=hold["dt"])).summary
    order = np.argsort(-res.settling_time)
    rng = np.random.default_rng(0)
    picked = list(order[: args.worst]) + list(
        rng.choice(order[args.worst :], args.random, replace=False)
    )
    d = schema.to_dict(tuned)
    rows, records = [], []
    for i in picked:
        d["x0"] = [float(v) for v in x0s[i]]
        ref = reference.simulate(
            d, d["plant_constants"], hold["t1"], hold["dt"], rtol=1e-10, atol=1e-12
        )
        status, settle = reference.settling(ref, hold["t1"])
        rec = {
            "x0": d["x0"],
            "jax_status": STATUS_NAMES[int(res.status[i])],
            "jax_settling": float(res.settling_time[i]),
            "reference_status": status,
            "reference_settling": settle,
        }
        records.append(rec)
        rows.append(
            [
                f"({x0s[i][0]:.2f}, {x0s[i][1]:.2f})",
                rec["jax_status"],
                f"{rec['jax_settling']:.3f}",
                status,
                f"{settle:.3f}",
                f"{abs(settle - rec['jax_settling']):.3f}",
            ]
        )
    print(
        table(
            rows,
            [
                "x0",
                "jax status",
                "jax settling",
                "reference status",
                "reference settling",
                "|diff| s",
            ],
        )
    )
    agree = sum(r["jax_status"] == r["reference_status"] for r in records)
    worst_diff = max(abs(r["jax_settling"] - r["reference_settling"]) for r in records)
    print(
        f"statuses agree on {agree}/{len(records)}; "
        f"max settling-time difference {worst_diff:.4f} s; "
        f"worst held-out settling time: jax {res.settling_time.max():.3f} s, "
        f"reference {max(r['reference_settling'] for r in records[: args.worst]):.3f} s"
    )
    write_json(
        args.json,
        {
            "benchmark": "verify_tuned",
            "tuned_file": args.tuned,
            "records": records,
            "status_agree": agree,
            "max_settling_diff_s": worst_diff,
        },
    )


if __name__ == "__main__":
    main()
