"""Cost of the tuning gradient: time against the forward pass, memory, compile time.

    python benchmarks/gradient.py [--json out/bench_gradient.json]

All float64, on this machine's CPU, for the tuner's objective (``tuning.objective.loss``) at
the default starting point (paper-case1-damped, psi, ell, b, delta tuned):

1. time of value_and_grad over time of the forward loss, for each checkpoint placement
   (``none``, ``step``, ``nested``; ``fxt_jax.simulation.CHECKPOINTS``), batch 48, 4 s at
   dt = 2e-3 (the tuner's default), median of repeats after compilation;
2. compile time of the forward and of the gradient for 500, 2000 and 10000 steps (flat in
   the number of steps means the scan is compiled once, not unrolled);
3. memory: XLA's buffer assignment for the compiled gradient (``memory_analysis()``: temporaries
   plus arguments and outputs) for 10^3 samples over 20 s at dt = 2e-3 and 1e-3, per placement
   (compiled, not run).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from fxt_jax import presets  # noqa: E402
from fxt_jax.sampling import Sampling, sample_initial_states  # noqa: E402
from fxt_jax.simulation import CHECKPOINTS  # noqa: E402
from tuning.objective import Objective, loss  # noqa: E402
from tuning.space import DEFAULT_TUNE, to_unconstrained  # noqa: E402

BASE = presets.get("paper-case1-damped")


def functions(obj):
    value = jax.jit(lambda z, x0s: loss(z, BASE, x0s, obj)[0])
    grad = jax.jit(jax.value_and_grad(lambda z, x0s: loss(z, BASE, x0s, obj)[0]))
    return value, grad


def compile_seconds(fn, *args):
    t = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return time.perf_counter() - t, compiled


def run_seconds(compiled, *args, repeats=3):
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def memory_bytes(compiled) -> int:
    m = compiled.memory_analysis()
    return int(m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", default="out/bench_gradient.json")
    ap.add_argument("--batch", type=int, default=48)
    args = ap.parse_args()
    z = to_unconstrained(BASE, DEFAULT_TUNE)
    x0s = sample_initial_states(Sampling("box", 3.0), 2, args.batch, 0)
    records = {"ratio": [], "compile": [], "memory": []}

    print(f"1. gradient / forward time, batch {args.batch}, 4 s at dt = 2e-3")
    for ck in CHECKPOINTS:
        value, grad = functions(Objective(t1=4.0, dt=2e-3, checkpoint=ck))
        cf, value_c = compile_seconds(value, z, x0s)
        cg, grad_c = compile_seconds(grad, z, x0s)
        tf, tg = run_seconds(value_c, z, x0s), run_seconds(grad_c, z, x0s)
        records["ratio"].append(
            {
                "checkpoint": ck,
                "forward_s": tf,
                "gradient_s": tg,
                "ratio": tg / tf,
                "compile_forward_s": cf,
                "compile_gradient_s": cg,
            }
        )
        print(
            f"  {ck:6s} forward {tf:.3f} s  gradient {tg:.3f} s  ratio {tg / tf:.2f}  compile {cf:.1f} / {cg:.1f} s",
            flush=True,
        )

    print("2. compile time against the number of steps (the tuner's default placement, step)")
    for t1 in (1.0, 4.0, 20.0):
        value, grad = functions(Objective(t1=t1, dt=2e-3))
        cf, _ = compile_seconds(value, z, x0s)
        cg, _ = compile_seconds(grad, z, x0s)
        records["compile"].append(
            {"n_steps": round(t1 / 2e-3), "compile_forward_s": cf, "compile_gradient_s": cg}
        )
        print(f"  {round(t1 / 2e-3):6d} steps: forward {cf:.1f} s, gradient {cg:.1f} s", flush=True)

    print("3. memory of the compiled gradient, 10^3 samples over 20 s")
    big = sample_initial_states(Sampling("box", 3.0), 2, 1000, 1)
    for dt in (2e-3, 1e-3):
        for ck in CHECKPOINTS:
            _, grad = functions(Objective(t1=20.0, dt=dt, checkpoint=ck))
            mem = memory_bytes(grad.lower(z, big).compile())
            records["memory"].append({"dt": dt, "checkpoint": ck, "bytes": mem})
            print(f"  dt {dt:g} {ck:6s} {mem / 2**30:.2f} GiB", flush=True)

    print()
    print(
        table(
            [
                [
                    r["checkpoint"],
                    f"{r['forward_s']:.3f}",
                    f"{r['gradient_s']:.3f}",
                    f"{r['ratio']:.2f}",
                    f"{r['compile_forward_s']:.1f}",
                    f"{r['compile_gradient_s']:.1f}",
                ]
                for r in records["ratio"]
            ],
            ["checkpoint", "forward s", "gradient s", "ratio", "compile fwd s", "compile grad s"],
        )
    )
    print()
    print(
        table(
            [
                [r["n_steps"], f"{r['compile_forward_s']:.1f}", f"{r['compile_gradient_s']:.1f}"]
                for r in records["compile"]
            ],
            ["steps", "compile fwd s", "compile grad s"],
        )
    )
    print()
    print(
        table(
            [
                [f"{r['dt']:g}", r["checkpoint"], f"{r['bytes'] / 2**30:.2f}"]
                for r in records["memory"]
            ],
            ["dt", "checkpoint", "GiB (10^3 samples, 20 s)"],
        )
    )
    write_json(args.json, {"benchmark": "gradient", "batch": args.batch, **records})


if __name__ == "__main__":
    main()
