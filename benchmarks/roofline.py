"""Roofline of the closed-loop step: operations per trajectory-step against this machine's
measured throughput for them, and the fraction of it the Monte-Carlo loop achieves.

    python benchmarks/roofline.py [--json out/bench_roofline.json]

The process is pinned to one core (so "per core" means one core, XLA's threads included).

1. Operations per RK4 step of one trajectory, counted in XLA's optimised HLO of one step of
   the scan (``fxt_jax.sim.engine.engine``'s advance, metrics included; after fusion and CSE):
   transcendental (exp, log, sin, cos; pow as one exp and one log) and arithmetic / compare /
   select / reduce, each weighted by its number of output elements.
2. Throughput of each kind on that core: long element-wise chains on 4096-element vectors
   (the chunk size of the Monte-Carlo driver), jitted, in float64 and float32.
3. Bound = sum over kinds of count / throughput; achieved = the Monte-Carlo loop's measured
   trajectory-steps per second on one device (4096 samples in [-0.5, 0.5]^2, 1 s at
   dt = 1e-3; every sample stays alive, so nothing is skipped).
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import sys
import time

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=1"
)
sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fxt_jax.params import presets
from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.sim.options import SimOptions, clock  # noqa: E402
from fxt_jax.params.paramset import cast_params  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states  # noqa: E402
from fxt_jax.sim.engine import Plan, engine  # noqa: E402

HLO_KINDS = {
    "exponential": "exp",
    "exponential-minus-one": "exp",
    "logistic": "exp",
    "tanh": "exp",
    "power": "exp",
    "log": "log",
    "log-plus-one": "log",
    "sine": "sin",
    "cosine": "cos",
}
ARITHMETIC = {
    "add",
    "subtract",
    "multiply",
    "divide",
    "negate",
    "maximum",
    "minimum",
    "abs",
    "sign",
    "select",
    "compare",
    "and",
    "or",
    "not",
    "clamp",
    "is-finite",
    "reduce",
    "floor",
    "round-nearest-even",
}
KINDS = ("exp", "log", "sin", "cos", "arithmetic")
INSTRUCTION = re.compile(r"= (?:f64|f32|pred|s32|s64)\[([\d,]*)\][^ ]* ([a-z][a-z-]*)\(")


def ops_per_step(p, dtype):
    """Element-wise operations in XLA's optimised HLO for one RK4 step of one trajectory
    (after fusion and common-subexpression elimination: what actually runs)."""
    p = cast_params(p, dtype)
    eng = engine(Plan("rk4", jnp.dtype(dtype).name))
    clk = clock(SimOptions(t1=10.0), dtype)
    carry = eng.start(p)
    f = lambda c: eng.advance(p, c, 0, clk, n_steps=1)[0]  # noqa: E731
    hlo = jax.jit(f).lower(carry).compile().as_text()
    counts = collections.Counter()
    for dims, opcode in INSTRUCTION.findall(hlo):
        size = int(np.prod([int(d) for d in dims.split(",") if d])) if dims else 1
        if opcode in HLO_KINDS:
            counts[HLO_KINDS[opcode]] += size
            if opcode == "power":
                counts["log"] += size  # pow = exp(b log a)
        elif opcode in ARITHMETIC:
            counts["arithmetic"] += size
    return dict(counts)


def throughput(kind: str, dtype, size=4096, chain=16, iters=2000) -> float:
    x = jnp.linspace(0.1, 0.9, size, dtype=dtype)
    op = {
        "exp": lambda v: jnp.exp(-v),
        "log": lambda v: -jnp.log(v),
        "sin": jnp.sin,
        "cos": lambda v: jnp.cos(v) * 0.5,
        "arithmetic": lambda v: v * 0.999 + 0.0005,
    }[kind]

    def body(c, _):
        for _ in range(chain):
            c = op(c)
        return c, None

    f = jax.jit(lambda v: jax.lax.scan(body, v, None, length=iters)[0])
    jax.block_until_ready(f(x))
    t = time.perf_counter()
    jax.block_until_ready(f(x))
    return size * chain * iters / (time.perf_counter() - t)


def achieved(dtype) -> float:
    p = presets.get("paper-case1-damped")
    x0s = sample_initial_states(Sampling("box", 0.5), 2, 4096, 0)
    run_batch(p, x0s, SimOptions(t1=0.25, dtype=dtype, integrator="rk4"))
    t = time.perf_counter()
    res = run_batch(p, x0s, SimOptions(t1=1.0, dtype=dtype, integrator="rk4"))
    seconds = time.perf_counter() - t
    assert res.steps_simulated == x0s.shape[0] * 1000, "every sample should stay alive"
    return res.steps_simulated / seconds


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", default="out/bench_roofline.json")
    args = ap.parse_args()
    p = presets.get("paper-case1-damped")
    records = []
    for dtype in (jnp.float64, jnp.float32):
        ops = ops_per_step(p, dtype)
        rates = {k: throughput(k, dtype) for k in KINDS}
        bound_s = sum(ops.get(k, 0) / rates[k] for k in KINDS)
        got = achieved(dtype)
        rec = {
            "dtype": jnp.dtype(dtype).name,
            "ops_per_step": ops,
            "throughput_per_s": rates,
            "bound_steps_per_s": 1.0 / bound_s,
            "achieved_steps_per_s": got,
            "fraction": got * bound_s,
        }
        records.append(rec)
        print(
            table(
                [
                    [k, ops.get(k, 0), f"{rates[k]:.3g}", f"{ops.get(k, 0) / rates[k] * 1e9:.1f}"]
                    for k in KINDS
                ],
                ["kind", "ops/step", "ops/s (1 core)", "ns/step"],
            )
        )
        print(
            f"{rec['dtype']}: bound {rec['bound_steps_per_s']:.3g} trajectory-steps/s per core, "
            f"achieved {got:.3g} ({100 * rec['fraction']:.0f}% of the bound)\n",
            flush=True,
        )
    write_json(args.json, {"benchmark": "roofline", "records": records})


if __name__ == "__main__":
    main()
