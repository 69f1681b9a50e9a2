"""Cost of gradients: time against the forward pass, memory, compile time (issue 14, target 4).

    python benchmarks/gradient.py [--json out/bench_gradient.json] [--sections 1,2,3,4]

All float64, on one CPU device of this machine (pinned to one core, so the ratios are not
blurred by the second core), at the default starting point (paper-case1-damped):

1. the tuner's objective (``tuning.objective.loss``, psi, ell, b, delta tuned: 5 scalars,
   batch 48, 4 s at dt = 2e-3, the tuner's default): the gradient's time over the forward
   loss's, in reverse mode for each checkpoint placement (``none``, ``step``, ``nested``;
   ``fxt_jax.sim.engine.CHECKPOINTS``) and in forward mode (``tuning.gradient
   .value_and_forward_grad``, what ``fxt tune`` uses for few scalars); median of repeats
   after compilation, and compile times;
2. one trajectory, the user's call: ``jax.grad`` of sum(x^2) of ``fxt_jax.simulate`` over
   20 s at dt = 1e-3 with respect to the whole parameter set (reverse mode), and
   ``jax.jacfwd`` of the same with respect to psi, ell, b, delta (forward mode), against
   the forward pass they differentiate (``simulate`` on RK4 at dt: ``auto`` runs gradients on
   fixed steps), with the default call (``auto``: adaptive steps) beside it; compile times,
   and the user's eager first call (trace, compile, run) from cold;
3. compile time of the forward and of the tuner's gradients for 500, 2000 and 10000 steps
   (flat in the number of steps means the scan is compiled once, not unrolled);
4. memory: XLA's buffer assignment for the compiled gradient (``memory_analysis()``: temporaries
   plus arguments and outputs) for 10^3 samples over 20 s at dt = 2e-3 and 1e-3, per mode
   (compiled, not run).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fxt_jax import presets, simulate  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states  # noqa: E402
from fxt_jax.sim.engine import CHECKPOINTS  # noqa: E402
from tuning.objective import Objective, loss  # noqa: E402
from tuning.space import DEFAULT_TUNE, to_unconstrained  # noqa: E402
from tuning.gradient import value_and_forward_grad  # noqa: E402

BASE = presets.get("paper-case1-damped")


MODES = (*(f"reverse, checkpoint {ck}" for ck in CHECKPOINTS), "forward (jvp per scalar)")


def objective(t1: float, mode: str) -> Objective:
    checkpoint = mode.rsplit(" ", 1)[-1] if mode.startswith("reverse") else "none"
    return Objective(sim=SimOptions(t1=t1, dt=2e-3), checkpoint=checkpoint)


def functions(t1: float, mode: str):
    """(forward loss, value and gradient) of the tuner's objective, jitted."""
    obj = objective(t1, mode)
    f = lambda z, x0s: loss(z, BASE, x0s, obj)  # noqa: E731
    value = jax.jit(lambda z, x0s: f(z, x0s)[0])
    if mode.startswith("forward"):
        return value, jax.jit(value_and_forward_grad(f))
    return value, jax.jit(jax.value_and_grad(f, has_aux=True))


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


def one_trajectory(records: dict) -> None:
    """Section 2: ``simulate`` and gradients of sum(x^2) of it, 20 s at dt = 1e-3. The ratios
    are to the forward pass the gradients differentiate (RK4 at dt: ``auto`` runs gradients
    on fixed steps); the default forward call (``auto``, adaptive steps) is timed beside it.
    "first call" is the user's eager ``jax.grad(cost)(p)`` (or ``jacfwd``) from cold: tracing,
    compiling and one run."""
    print("2. one trajectory: simulate, 20 s at dt = 1e-3, and gradients of sum(x^2)")
    p = jax.tree_util.tree_map(jnp.asarray, BASE)
    tuned = {k: getattr(p, k) for k in DEFAULT_TUNE}
    cost = lambda q: jnp.sum(jnp.square(simulate(q, 20.0, 1e-3).x))  # noqa: E731
    of_tuned = lambda t: cost(p.replace(**t))  # noqa: E731
    rk4 = lambda q: simulate(q, 20.0, 1e-3, integrator="rk4").x  # noqa: E731
    calls = {
        "simulate, RK4 (the pass differentiated)": (rk4, p),
        "simulate, auto (the default call)": (lambda q: simulate(q, 20.0, 1e-3).x, p),
        "jax.grad, whole ParamSet (reverse)": (jax.grad(cost), p),
        "jax.jacfwd, psi, ell, b, delta (forward)": (jax.jacfwd(of_tuned), tuned),
    }
    base_s = None
    for name, (fn, arg) in calls.items():
        t = time.perf_counter()
        jax.block_until_ready(fn(arg))
        first = time.perf_counter() - t
        c, compiled = compile_seconds(jax.jit(fn), arg)
        t = run_seconds(compiled, arg)
        base_s = base_s or t
        records["simulate"].append(
            {"call": name, "seconds": t, "ratio": t / base_s, "compile_s": c, "first_call_s": first}
        )
        print(
            f"  {name:42s} {t:.3f} s  ratio {t / base_s:.2f}  compile {c:.1f} s  "
            f"first call {first:.1f} s",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", default="out/bench_gradient.json")
    ap.add_argument("--batch", type=int, default=48)
    ap.add_argument("--sections", default="1,2,3,4", help="which of the four to run (1,2,3,4)")
    args = ap.parse_args()
    sections = {int(k) for k in args.sections.split(",")}
    z = to_unconstrained(BASE, DEFAULT_TUNE)
    x0s = sample_initial_states(Sampling("box", 3.0), 2, args.batch, 0)
    records = {"ratio": [], "simulate": [], "compile": [], "memory": []}

    if 1 in sections:
        print(f"1. the tuner's gradient / its forward loss, batch {args.batch}, 4 s at dt = 2e-3")
        for mode in MODES:
            value, grad = functions(4.0, mode)
            cf, value_c = compile_seconds(value, z, x0s)
            cg, grad_c = compile_seconds(grad, z, x0s)
            tf, tg = run_seconds(value_c, z, x0s), run_seconds(grad_c, z, x0s)
            records["ratio"].append(
                {
                    "mode": mode,
                    "forward_s": tf,
                    "gradient_s": tg,
                    "ratio": tg / tf,
                    "compile_forward_s": cf,
                    "compile_gradient_s": cg,
                }
            )
            print(
                f"  {mode:26s} forward {tf:.3f} s  gradient {tg:.3f} s  ratio {tg / tf:.2f}  "
                f"compile {cf:.1f} / {cg:.1f} s",
                flush=True,
            )

    if 2 in sections:
        one_trajectory(records)

    if 3 in sections:
        print("3. compile time against the number of steps")
        for t1 in (1.0, 4.0, 20.0):
            row = {"n_steps": round(t1 / 2e-3)}
            for mode in ("reverse, checkpoint step", "forward (jvp per scalar)"):
                value, grad = functions(t1, mode)
                row["compile_forward_s"], _ = compile_seconds(value, z, x0s)
                row[f"compile_gradient_s, {mode}"], _ = compile_seconds(grad, z, x0s)
            records["compile"].append(row)
            print(f"  {row}", flush=True)

    if 4 in sections:
        print("4. memory of the compiled gradient, 10^3 samples over 20 s")
        big = sample_initial_states(Sampling("box", 3.0), 2, 1000, 1)
        for dt in (2e-3, 1e-3):
            for mode in MODES:
                obj = objective(20.0, mode).replace(sim=SimOptions(t1=20.0, dt=dt))
                f = lambda zz, x, o=obj: loss(zz, BASE, x, o)  # noqa: E731
                grad = jax.jit(
                    value_and_forward_grad(f)
                    if mode.startswith("forward")
                    else jax.value_and_grad(f, has_aux=True)
                )
                mem = memory_bytes(grad.lower(z, big).compile())
                records["memory"].append({"dt": dt, "mode": mode, "bytes": mem})
                print(f"  dt {dt:g} {mode:26s} {mem / 2**30:.2f} GiB", flush=True)

    tables = (
        ("ratio", ["tuner gradient", "forward s", "gradient s", "ratio", "compile fwd s",
                   "compile grad s"],
         lambda r: [r["mode"], f"{r['forward_s']:.3f}", f"{r['gradient_s']:.3f}",
                    f"{r['ratio']:.2f}", f"{r['compile_forward_s']:.1f}",
                    f"{r['compile_gradient_s']:.1f}"]),
        ("simulate", ["one trajectory, 20 s at 1e-3", "s", "ratio", "compile s", "first call s"],
         lambda r: [r["call"], f"{r['seconds']:.3f}", f"{r['ratio']:.2f}",
                    f"{r['compile_s']:.1f}", f"{r['first_call_s']:.1f}"]),
        ("memory", ["dt", "mode", "GiB (10^3 samples, 20 s)"],
         lambda r: [f"{r['dt']:g}", r["mode"], f"{r['bytes'] / 2**30:.2f}"]),
    )  # fmt: skip
    for key, heads, row in tables:  # the sections that ran
        if records[key]:
            print()
            print(table([row(r) for r in records[key]], heads))
    write_json(args.json, {"benchmark": "gradient", "batch": args.batch, **records})


if __name__ == "__main__":
    main()
