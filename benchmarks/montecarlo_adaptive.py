"""The default Monte-Carlo (integrator auto: error-controlled steps) end to end, against a plain
vmapped RK4 scan (what a user writes instead) and the package's RK4 at dt = 1e-3.

    python benchmarks/montecarlo_adaptive.py [--n 100000] [--anchor 10000]
        [--json benchmarks/results/bench_montecarlo_adaptive.json]

paper-case1-damped, x0 uniform in [-3, 3]^2 (seed 0), 10 s, float64. Three runs, each in a
new process (compile time in the number):

* ``fxt montecarlo --preset paper-case1-damped --box 3 --n N --t1 10``: the command with no
  integrator flag (auto: adaptive steps, a fresh compilation cache);
* the plain scan: the simplest vmapped fixed-step RK4 ``lax.scan`` of the same vector field
  at dt = 1e-3 (``montecarlo_compare.py``'s ``plain`` child: no divergence handling, no
  compaction) on the first ``--anchor`` states; the speed goal is the first run's time <= 0.3
  of this one's. The two alternate for ``--rounds`` rounds (default 2) and the fastest of
  each is compared, since this host's speed drifts by up to 2x within minutes;
* ``fxt montecarlo --integrator rk4`` on the same first ``--anchor`` states (``--x0-file``):
  the statuses and settling times the default must agree with (>= 99.99% identical statuses,
  settling within 2 ms at p99 over samples settled in both; RK4 reads it at the first sample
  after the crossing, up to 1 ms late), and effort and divergence times beside them.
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


def plain_scan(count: int) -> dict:
    """``montecarlo_compare.py``'s plain vmapped RK4 scan on the first ``count`` states, in a
    new process, timed from its start (compile included): {"seconds": ..., "status": ...}."""
    from montecarlo_compare import CHILD

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", CHILD, "plain", str(count), "float64"],
        env=env, capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    seconds = time.perf_counter() - start
    if done.returncode:
        sys.stderr.write(done.stdout + done.stderr)
        raise SystemExit("failed: the plain scan")
    import json

    out = json.loads(done.stdout.strip().splitlines()[-1])
    return out | {"seconds_end_to_end": seconds}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--anchor", type=int, default=10_000)
    ap.add_argument(
        "--rounds",
        type=int,
        default=2,
        help="rounds of (default command, plain scan), alternated; the ratio is "
        "of the two minima (this host's speed drifts by up to 2x within minutes)",
    )
    ap.add_argument("--json", default="benchmarks/results/bench_montecarlo_adaptive.json")
    args = ap.parse_args(argv)
    common = ["--preset", "paper-case1-damped", "--t1", "10"]
    work = tempfile.mkdtemp(prefix="fxt-bench-adaptive-")
    m = min(args.anchor, args.n)
    rounds = []
    for k in range(max(1, args.rounds)):  # each default run on a fresh compilation cache
        sec_a, a, sum_a, cmd_a = fxt(
            [*common, "--box", "3", "--n", str(args.n)],
            os.path.join(work, f"default-{k}"),
            os.path.join(work, f"cache-a-{k}"),
        )
        plain = plain_scan(m)
        row = {
            "default_seconds": sec_a,
            "plain_scan_seconds": plain["seconds_end_to_end"],
            "plain_scan_solve_seconds": plain["seconds"],
        }
        rounds.append(row)
        print(f"round {k + 1}: default {sec_a:.1f} s, plain scan {row['plain_scan_seconds']:.1f} s")
    sec_a = min(r["default_seconds"] for r in rounds)
    sec_p = min(r["plain_scan_seconds"] for r in rounds)
    x0_file = os.path.join(work, "x0.npy")
    np.save(x0_file, a["x0"][:m])
    sec_r, r, _, cmd_r = fxt(
        [*common, "--x0-file", x0_file, "--integrator", "rk4"],
        os.path.join(work, "rk4"),
        os.path.join(work, "cache-r"),
    )
    sa, sr = a["status"][:m], r["status"]
    same = float(np.mean(sa == sr))
    both = (sa == "settled") & (sr == "settled")
    d = np.abs(a["settling_time"][:m] - r["settling_time"])[both]
    dv = (sa == "diverged") & (sr == "diverged")
    effort = np.abs(a["effort"][:m] / r["effort"] - 1)[both]
    run = sum_a[sum_a["controller"]]
    steps = run["steps"]
    record = {
        "benchmark": "montecarlo_adaptive",
        "preset": "paper-case1-damped",
        "n": args.n,
        "anchor_n": m,
        "t1": 10.0,
        "default_command": " ".join(cmd_a[1:]),
        "integrator": run["integrator"],
        "default_seconds": sec_a,
        "plain_scan_seconds": sec_p,
        "ratio_to_plain_scan": sec_a / sec_p,
        "rounds": rounds,
        "rk4_command": " ".join(cmd_r[1:]),
        "rk4_seconds": sec_r,
        "statuses_identical": same,
        "statuses_differing": int(np.sum(sa != sr)),
        "settled_both": int(both.sum()),
        "settling_diff_p99_ms": float(np.percentile(d, 99) * 1e3),
        "settling_diff_max_ms": float(d.max() * 1e3),
        "settling_diff_over_2ms": int(np.sum(d > 2e-3)),
        "effort_rel_p99": float(np.percentile(effort, 99)),
        "t_fail_diff_p99_ms": float(np.percentile(np.abs(a["t_fail"][:m] - r["t_fail"])[dv], 99))
        * 1e3,
        "counts_default": {k: int(np.sum(a["status"] == k)) for k in np.unique(a["status"])},
        "steps": steps,
    }
    rows = [
        [f"fxt montecarlo (default: {run['integrator']['integrator']})", f"{args.n}",
         f"{sec_a:.1f}", "-", "-", "-"],
        ["plain vmapped RK4 scan, dt = 1e-3", f"{m}", f"{sec_p:.1f}", "-", "-", "-"],
        ["fxt montecarlo --integrator rk4", f"{m}", f"{sec_r:.1f}",
         f"{100 * same:.3f}% ({record['statuses_differing']} differ)",
         f"{record['settling_diff_p99_ms']:.2f} / {record['settling_diff_max_ms']:.0f}",
         f"{record['effort_rel_p99']:.1e}"],
    ]  # fmt: skip
    print()
    print(
        table(rows, ["run", "samples", "seconds", "statuses identical", "p99/max dT ms", "effort"])
    )
    acc, rej = steps["accepted"], steps["rejected"]
    print(
        f"\nadaptive steps per sample: accepted mean {acc['mean']:.0f}, median "
        f"{acc['median']:.0f}, p99 {acc['p99']:.0f}, max {acc['max']}; rejected mean "
        f"{rej['mean']:.1f}, p99 {rej['p99']:.0f}; time {record['ratio_to_plain_scan']:.2f} of "
        "the plain scan's"
    )
    goal = same >= 0.9999 and record["settling_diff_p99_ms"] <= 2
    goal = goal and record["ratio_to_plain_scan"] <= 0.3
    print(
        "goal (>= 99.99% identical, p99 <= 2 ms, <= 0.3 of the plain scan's time): "
        + ("met" if goal else "missed")
    )
    record["goal_met"] = bool(goal)
    write_json(args.json, record)
    return 0 if goal else 1  # a missed goal is not a result to build on


if __name__ == "__main__":
    sys.exit(main())
