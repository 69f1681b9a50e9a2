"""Settling time against ||x0|| on a log axis, from 0.01 to the certified radius.

    python benchmarks/settling_vs_norm.py [--n 4000]

The paper's damped gains (ball of radius 2: their region ends at 1.56) beside tuned-box10
(ball of radius 100), initial states log-uniform in norm so every decade is covered; 10 s at
dt = 1e-3. Writes docs/settling_vs_norm_log.png and benchmarks/results/bench_settling_vs_norm.json.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import write_json  # noqa: E402

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from fxt_jax.params import presets
from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.sim.metrics import Status  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402


def log_ball(count, r_max, seed):
    rng = np.random.default_rng(seed)
    direction = rng.standard_normal((count, 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return direction * np.exp(rng.uniform(np.log(0.01), np.log(r_max), (count, 1)))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--n", type=int, default=4000)
    args = ap.parse_args()
    fig = Figure(figsize=(8, 4.5))
    ax = fig.subplots()
    record = {}
    for k, (name, r_max) in enumerate((("paper-case1-damped", 2.0), ("tuned-box10", 100.0))):
        x0s = log_ball(args.n, r_max, k)
        res = run_batch(presets.get(name), x0s, SimOptions(t1=10.0)).summary
        norms = np.linalg.norm(x0s, axis=1)
        ok = res.status == Status.SETTLED
        ax.scatter(
            norms[ok],
            res.settling_time[ok],
            s=4,
            alpha=0.5,
            color=f"C{k}",
            label=f"{name}: settled",
        )
        if (~ok).any():
            ax.scatter(
                norms[~ok],
                np.full((~ok).sum(), 10.3),
                s=8,
                marker="x",
                color=f"C{k}",
                label=f"{name}: not settled / diverged ({(~ok).sum()})",
            )
        record[name] = {
            "count": args.n,
            "r_max": r_max,
            "settled": int(ok.sum()),
            "worst": float(res.settling_time[ok].max()),
            "smallest_failing_norm": float(norms[~ok].min()) if (~ok).any() else None,
        }
        print(name, record[name])
    ax.set_xscale("log")
    ax.set_xlabel(r"$\|x_0\|$ (log)")
    ax.set_ylabel("settling time [s]")
    ax.set_title("settling time against initial-state norm, 0.01 to the certified radius")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig("docs/settling_vs_norm_log.png", dpi=120)
    write_json("benchmarks/results/bench_settling_vs_norm.json", record)


if __name__ == "__main__":
    main()
