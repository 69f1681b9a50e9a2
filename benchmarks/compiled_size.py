"""RK4's stages written out (four copies of the vector field) or in a loop (one): compile
and run times of the programs a rollout and a batch compile.

    python benchmarks/compiled_size.py [--json benchmarks/results/bench_compiled_size.json]

paper-case1-damped, 2 s at dt = 1e-3, float64, on one core of this machine (pinned, so the
two rows of a program are not blurred by the second core). Each program is built twice by
the engine, with ``Plan.looped`` False (the written-out step, what ``run_batch`` compiles)
and True (``fxt_jax.sim.integrators.rk4_looped``, what one ``rollout`` compiles), and timed
from tracing to the end of compilation, then run (the best of ``--repeats``). The results of
the two must agree to rounding; the script exits 1 where they do not.

* one rollout, forward: the stored trajectory's sum of x^2;
* its reverse-mode gradient in x0 (checkpoint ``none``: every step's intermediates kept;
  ``step``: one carry per step, what a differentiated ``rollout`` picks);
* a vmapped batch of states, forward (the settling times), at 64, 512 and 2048 states
  (``run_batch`` loops below ``LOOPED_STEP_SAMPLES`` step-samples: 512 x 2000 is 1e6);
* the tuner's mode: ``jax.jacfwd`` over three gains (psi, ell, b) of the batch's efforts, at
  64 states.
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

from fxt_jax.params import presets  # noqa: E402
from fxt_jax.sim.engine import _rollout  # noqa: E402
from fxt_jax.sim.options import SimOptions, clock  # noqa: E402
from fxt_jax.sim.plans import Plan  # noqa: E402
from fxt_jax.sim.scenario import nominal_world  # noqa: E402

BASE = presets.get("paper-case1-damped")
OPTIONS = SimOptions(t1=2.0, dt=1e-3, integrator="rk4")


def run(p, looped: bool, save=False, checkpoint="none"):
    plan = Plan("rk4", "float64", save=save, checkpoint=checkpoint, looped=looped)
    world = nominal_world(p.n, jnp.float64)
    return _rollout(p, clock(OPTIONS), None, world, plan=plan, n_steps=OPTIONS.n_steps)


def programs(looped: bool) -> dict:
    """{name: (function of a batch of x0, the batch size)}."""

    def energy(x0, checkpoint="none"):
        tr = run(BASE.replace(x0=x0), looped, save=True, checkpoint=checkpoint).trajectory
        return jnp.sum(tr.x**2)

    def settling(x0s):
        return jax.vmap(lambda x0: run(BASE.replace(x0=x0), looped).summary.settling_time)(x0s)

    def effort_jacobian(x0s):
        def efforts(g):
            p = BASE.replace(psi=g[0], ell=g[1], b=g[2])
            return jax.vmap(lambda x0: run(p.replace(x0=x0), looped).summary.effort)(x0s)

        return jax.jacfwd(efforts)(jnp.array([BASE.psi, BASE.ell, BASE.b]))

    return {
        "one rollout, forward": (lambda x: energy(x[0]), 1),
        "jax.grad of one rollout, checkpoint none": (lambda x: jax.grad(energy)(x[0]), 1),
        "jax.grad of one rollout, checkpoint step": (
            lambda x: jax.grad(lambda a: energy(a, "step"))(x[0]),
            1,
        ),
        "64 states vmapped, forward": (settling, 64),
        "512 states vmapped, forward": (settling, 512),
        "2048 states vmapped, forward": (settling, 2048),
        "64 states, jacfwd over 3 gains": (effort_jacobian, 64),
    }


def measure(fn, x0s, repeats: int) -> tuple:
    """(compile seconds from tracing on, best run seconds, the result)."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(x0s).compile()
    compile_s = time.perf_counter() - start
    out = jax.block_until_ready(compiled(x0s))
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(x0s))
        runs.append(time.perf_counter() - start)
    return compile_s, min(runs), np.asarray(out)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default="benchmarks/results/bench_compiled_size.json")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    records, cells, agree = [], [], True
    for name in programs(False):
        (fn_w, size), (fn_l, _) = programs(False)[name], programs(True)[name]
        x0s = jnp.asarray(rng.uniform(-2.0, 2.0, (size, 2)))
        cw, rw, out_w = measure(fn_w, x0s, args.repeats)
        cl, rl, out_l = measure(fn_l, x0s, args.repeats)
        close = bool(np.allclose(out_w, out_l, rtol=1e-12, atol=1e-12, equal_nan=True))
        agree &= close
        records.append(
            {"program": name, "compile_written_out_s": cw, "compile_looped_s": cl}
            | {"run_written_out_s": rw, "run_looped_s": rl, "results_agree": close}
        )
        cells.append(
            [name, f"{cw:.2f}", f"{cl:.2f}", f"{rw * 1e3:.1f}", f"{rl * 1e3:.1f}"]
            + [f"{cw / cl:.2f}", f"{rl / rw:.2f}", "yes" if close else "NO"]
        )
        print(cells[-1], flush=True)
    headers = ["program", "compile out [s]", "compile loop [s]", "run out [ms]", "run loop [ms]"]
    print(table(cells, headers + ["compile x", "run x", "agree"]))
    write_json(args.json, {"records": records, "options": str(OPTIONS)})
    if not agree:
        raise SystemExit("the written-out and looped steps disagree beyond rounding")


if __name__ == "__main__":
    main()
