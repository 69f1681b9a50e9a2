"""Wall time of `fxt tune` on its defaults, cold and with the compilation cache warm, and the
held-out quality it reaches (issue 14, target 2: <= 60 s, 400/400, worst <= 2.1 s, median
effort <= 60).

    python benchmarks/tune_wall.py [--runs 2] [--json benchmarks/results/bench_tune_wall.json]

Runs the command a user types, ``fxt tune --out DIR/tuned.json``, ``--runs`` times in fresh
processes against one fresh compilation-cache folder: the first run compiles everything
(cold), the later ones load the compiled programs from the cache (warm). Wall time is the
whole process, from start to exit; quality is read from the written file's provenance.
Exits 1 when a run fails or misses the quality bar.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

LAUNCH = "from fxt_jax.cli import console; console()"
TARGET = {"seconds": 60.0, "settled": 400, "worst": 2.1, "median_effort": 60.0}


def one_run(out: str, env: dict) -> dict:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", LAUNCH, "tune", "--out", out, "--force"],
        env=env,
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"tune_wall: fxt tune failed (exit {done.returncode}):\n{done.stderr[-2000:]}")
    with open(out) as f:
        provenance = json.load(f)["provenance"]
    after = provenance["holdout_after"]
    return {
        "seconds": seconds,
        "training_seconds": provenance["training_seconds"],
        "gradient_mode": provenance["gradient_mode"],
        "settled": after["settled"],
        "count": after["count"],
        "worst_settling_time": after["worst_settling_time"],
        "median_effort": after["median_effort"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--json", default="benchmarks/results/bench_tune_wall.json")
    args = ap.parse_args()
    scratch = tempfile.mkdtemp(prefix="fxt-tune-wall-")
    env = {**os.environ, "FXT_COMPILATION_CACHE": os.path.join(scratch, "cache")}
    records = []
    for i in range(args.runs):
        rec = {"run": "cold" if i == 0 else "warm cache", **one_run(f"{scratch}/t{i}.json", env)}
        rec["quality_met"] = bool(
            rec["settled"] >= TARGET["settled"]
            and rec["worst_settling_time"] <= TARGET["worst"]
            and rec["median_effort"] <= TARGET["median_effort"]
        )
        rec["time_met"] = rec["seconds"] <= TARGET["seconds"]
        records.append(rec)
        print(f"  {rec['run']:10s} {rec['seconds']:.1f} s  {rec}", flush=True)
    print()
    print(
        table(
            [
                [
                    r["run"],
                    f"{r['seconds']:.1f}",
                    f"{r['training_seconds']:.1f}",
                    f"{r['settled']}/{r['count']}",
                    f"{r['worst_settling_time']:.3f}",
                    f"{r['median_effort']:.1f}",
                ]
                for r in records
            ],
            ["run", "wall s", "training s", "settled", "worst s", "median effort"],
        )
    )
    for r in records:
        verdict = "met" if r["time_met"] and r["quality_met"] else "MISSED"
        print(f"{r['run']}: target (<= {TARGET['seconds']:g} s and the quality bar) {verdict}")
    write_json(args.json, {"benchmark": "tune_wall", "target": TARGET, "records": records})
    return 0 if all(r["quality_met"] for r in records) else 1


if __name__ == "__main__":
    sys.exit(main())
