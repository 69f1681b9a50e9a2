"""Error-controlled steps against a fine fixed step: every per-sample metric, on 10^3 states.

    python benchmarks/adaptive_reference.py [--n 1000] [--pairs tsit5,dopri5,bs3]
        [--json benchmarks/results/bench_adaptive_reference.json]

paper-case1-damped, x0 uniform in [-3, 3]^2 (seed 0), 10 s, float64, library calls on one
device. The reference is RK4 at dt = 1e-4; RK4 at dt = 1e-3 (the default, sample rule and
crossing rule) is compared with it too, so the adaptive rows can be read against what the
fixed step itself does. Per row: statuses that differ, over samples settled in both the p99
and max |settling-time difference|, p99 relative effort and chattering difference, p99
absolute tail-max difference, p99 divergence-time difference; attempted steps per sample
and the warm wall time (second call; compile apart).
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import numpy as np  # noqa: E402

from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.params import presets  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402


def compare(s, r) -> dict:
    both = (s["status"] == 0) & (r["status"] == 0)
    d = np.abs(s["settling_time"] - r["settling_time"])[both]
    dv = (s["status"] == 2) & (r["status"] == 2)
    rel = lambda k: np.abs(s[k] / r[k] - 1)[both]  # noqa: E731
    return {
        "statuses_differing": int(np.sum(s["status"] != r["status"])),
        "settling_p99_ms": float(np.percentile(d, 99) * 1e3),
        "settling_max_ms": float(d.max() * 1e3),
        "effort_rel_p99": float(np.percentile(rel("effort"), 99)),
        "chattering_rel_p99": float(np.percentile(rel("chattering"), 99)),
        "tail_max_abs_p99": float(
            np.percentile(np.abs(s["tail_max"] - r["tail_max"]).max(1)[both], 99)
        ),
        "t_fail_p99_ms": float(np.percentile(np.abs(s["t_fail"] - r["t_fail"])[dv], 99) * 1e3),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--pairs", default="tsit5,dopri5,bs3")
    ap.add_argument("--json", default="benchmarks/results/bench_adaptive_reference.json")
    args = ap.parse_args(argv)
    p = presets.get("paper-case1-damped")
    x0s = np.random.default_rng(0).uniform(-3, 3, (args.n, 2))

    def run(options, twice=False):
        res = run_batch(p, x0s, options)
        if twice:
            res = run_batch(p, x0s, options)
        return res, {k: np.asarray(v) for k, v in res.summary._asdict().items()}

    fine, ref = run(SimOptions(t1=10.0, dt=1e-4, integrator="rk4"))
    print(f"reference RK4 dt = 1e-4: {fine.seconds:.0f} s", flush=True)
    configs = [("RK4 dt=1e-3", SimOptions(t1=10.0, integrator="rk4")), ("RK4 dt=1e-3 crossing",
               SimOptions(t1=10.0, settle="crossing", integrator="rk4"))]  # fmt: skip
    for pair in args.pairs.split(","):
        for rtol, atol in ((1e-7, 1e-7), (1e-6, 1e-7), (1e-6, 1e-6)):
            o = SimOptions(t1=10.0, integrator="adaptive", pair=pair, rtol=rtol, atol=atol)
            configs.append((f"{pair} rtol={rtol:g} atol={atol:g}", o))
    records, rows = [], []
    for label, o in configs:
        res, s = run(o, twice=True)
        rec = {"run": label, "seconds_warm": res.seconds} | compare(s, ref)
        if res.steps is not None:
            attempts = res.steps["accepted"] + res.steps["rejected"]
            ok = s["status"] == 0
            rec["attempts_mean_settled"] = float(attempts[ok].mean())
            rec["attempts_max"] = int(attempts.max())
            rec["attempts_total"] = int(attempts.sum())
        records.append(rec)
        rows.append(
            [label, rec["statuses_differing"], f"{rec['settling_p99_ms']:.2f}",
             f"{rec['settling_max_ms']:.1f}", f"{rec['effort_rel_p99']:.1e}",
             f"{rec['chattering_rel_p99']:.1e}", f"{rec['tail_max_abs_p99']:.1e}",
             f"{rec['t_fail_p99_ms']:.2f}", f"{rec.get('attempts_mean_settled', 10000):.0f}",
             f"{res.seconds:.1f}"]
        )  # fmt: skip
        print("  ", rows[-1], flush=True)
    print()
    heads = ["run", "differ", "dT p99 ms", "dT max ms", "effort", "chatter", "tail", "t_fail ms",
             "steps/settled", "s (warm)"]  # fmt: skip
    print(table(rows, heads))
    write_json(
        args.json,
        {"benchmark": "adaptive_reference", "command": " ".join(["python", *sys.argv]),
         "n": args.n, "reference": "RK4 dt=1e-4", "reference_seconds": fine.seconds,
         "records": records},
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
