"""Error-controlled steps for the Monte-Carlo, end to end, against fixed RK4 at dt = 1e-3.

    python benchmarks/montecarlo_adaptive.py [--n 100000] [--anchor 10000] [--rtol 1e-7]
        [--atol 1e-7] [--json benchmarks/results/bench_montecarlo_adaptive.json]

paper-case1-damped, x0 uniform in [-3, 3]^2 (seed 0), 10 s, float64. Both runs are the
command a user types, in a new process with a fresh compilation cache (so compile time is
in the number): ``fxt montecarlo --integrator adaptive`` on all ``--n`` states, then
``fxt montecarlo`` (RK4, dt = 1e-3, the default) on the first ``--anchor`` of the same
states (``--x0-file``); the anchor's time is scaled by n / anchor when it ran on fewer.
Compared on the anchor's states: the fraction of per-sample statuses identical, and over
samples settled in both the p99 and max |settling-time difference| (RK4 reads it at the first
sample after the crossing, up to 1 ms late), effort and divergence time; plus accepted and
rejected steps per sample.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import numpy as np  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def fxt(args: list, out: str, cache: str) -> tuple:
    """Run ``fxt montecarlo`` in a new process; (wall seconds, samples.npz, summary, cmd)."""
    cmd = [sys.executable, "-m", "fxt_jax.cli", "montecarlo", *args, "--out", out, "--force"]
    env = dict(os.environ, FXT_COMPILATION_CACHE=cache)
    env["PYTHONPATH"] = os.pathsep.join([ROOT, env.get("PYTHONPATH", "")])
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode:
        sys.stderr.write(done.stdout + done.stderr)
        raise SystemExit(f"failed: {' '.join(cmd)}")
    print(done.stdout.strip().splitlines()[-4], flush=True)
    import json

    with open(os.path.join(out, "summary.json"), encoding="utf-8") as fh:
        summary = json.load(fh)
    return seconds, dict(np.load(os.path.join(out, "samples.npz"))), summary, cmd


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--anchor", type=int, default=10_000)
    ap.add_argument("--rtol", type=float, default=1e-7)
    ap.add_argument("--atol", type=float, default=1e-7)
    ap.add_argument("--json", default="benchmarks/results/bench_montecarlo_adaptive.json")
    args = ap.parse_args(argv)
    common = ["--preset", "paper-case1-damped", "--t1", "10"]
    work = tempfile.mkdtemp(prefix="fxt-bench-adaptive-")
    tol = ["--rtol", f"{args.rtol:g}", "--atol", f"{args.atol:g}"]
    sec_a, a, sum_a, cmd_a = fxt(
        [*common, "--box", "3", "--n", str(args.n), "--integrator", "adaptive", *tol],
        os.path.join(work, "adaptive"),
        os.path.join(work, "cache-a"),
    )
    m = min(args.anchor, args.n)
    x0_file = os.path.join(work, "x0.npy")
    np.save(x0_file, a["x0"][:m])
    sec_r, r, _, cmd_r = fxt(
        [*common, "--x0-file", x0_file], os.path.join(work, "rk4"), os.path.join(work, "cache-r")
    )
    scaled = sec_r * args.n / m
    sa, sr = a["status"][:m], r["status"]
    same = float(np.mean(sa == sr))
    both = (sa == "settled") & (sr == "settled")
    d = np.abs(a["settling_time"][:m] - r["settling_time"])[both]
    dv = (sa == "diverged") & (sr == "diverged")
    effort = np.abs(a["effort"][:m] / r["effort"] - 1)[both]
    steps = sum_a[sum_a["controller"]]["steps"]
    record = {
        "benchmark": "montecarlo_adaptive",
        "preset": "paper-case1-damped",
        "n": args.n,
        "anchor_n": m,
        "t1": 10.0,
        "rtol": args.rtol,
        "atol": args.atol,
        "adaptive_command": " ".join(cmd_a[1:]),
        "anchor_command": " ".join(cmd_r[1:]),
        "adaptive_seconds": sec_a,
        "anchor_seconds": sec_r,
        "anchor_seconds_scaled_to_n": scaled,
        "statuses_identical": same,
        "statuses_differing": int(np.sum(sa != sr)),
        "settled_both": int(both.sum()),
        "settling_diff_p99_ms": float(np.percentile(d, 99) * 1e3),
        "settling_diff_max_ms": float(d.max() * 1e3),
        "settling_diff_over_2ms": int(np.sum(d > 2e-3)),
        "effort_rel_p99": float(np.percentile(effort, 99)),
        "t_fail_diff_p99_ms": float(np.percentile(np.abs(a["t_fail"][:m] - r["t_fail"])[dv], 99))
        * 1e3,
        "counts_adaptive": {k: int(np.sum(a["status"] == k)) for k in np.unique(a["status"])},
        "steps": steps,
    }
    rows = [
        ["adaptive (DP5, PI)", f"{args.n}", f"{sec_a:.1f}", "-", "-", "-"],
        [
            "RK4 dt = 1e-3",
            f"{m}" + (f" (x{args.n // m} scaled)" if m < args.n else ""),
            f"{sec_r:.1f}" + (f" -> {scaled:.0f}" if m < args.n else ""),
            f"{100 * same:.3f}% ({record['statuses_differing']} differ)",
            f"{record['settling_diff_p99_ms']:.2f} / {record['settling_diff_max_ms']:.0f}",
            f"{record['effort_rel_p99']:.1e}",
        ],
    ]
    print()
    print(
        table(rows, ["run", "samples", "seconds", "statuses identical", "p99/max dT ms", "effort"])
    )
    acc, rej = steps["accepted"], steps["rejected"]
    print(
        f"\nadaptive steps per sample: accepted mean {acc['mean']:.0f}, median "
        f"{acc['median']:.0f}, p99 {acc['p99']:.0f}, max {acc['max']}; rejected mean "
        f"{rej['mean']:.1f}, p99 {rej['p99']:.0f}"
    )
    goal = same >= 0.9999 and record["settling_diff_p99_ms"] <= 2 and sec_a <= 60
    print(f"goal (>= 99.99% identical, p99 <= 2 ms, <= 60 s): {'met' if goal else 'missed'}")
    record["goal_met"] = bool(goal)
    write_json(args.json, record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
