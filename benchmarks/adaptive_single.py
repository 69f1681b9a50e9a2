"""One trajectory with error-controlled steps: ``simulate(..., integrator="adaptive")`` beside
flat diffrax Tsit5 + PID and the package's fixed RK4, error against time.

    python benchmarks/adaptive_single.py [--preset paper-case1-damped] [--t1 20]
        [--json benchmarks/results/bench_adaptive_single.json]

Error is max |x - x_ref| over the 10 ms grid, x_ref from scipy DOP853 at rtol 1e-12 on the
independent numpy implementation (tests/reference.py), as in ``work_precision.py``. Each
time is the median of repeated calls on this machine's CPU (compile apart), float64:

* fxt adaptive, call: ``simulate(p, t1, 1e-2, integrator="adaptive", rtol=r, atol=r / 100,
  pair=...)`` (DP5 and Tsit5)
  exactly as a user calls it (the stored trajectory on the 10 ms grid, metrics, step
  counts), Python overhead included;
* fxt adaptive, jit: the same call inside ``jax.jit`` (what a user gets by jitting it);
* fxt RK4: ``simulate`` at fixed dt, jitted (``work_precision.py``'s row);
* diffrax Tsit5 + PID, flat: ``diffeqsolve`` on the hand-written flat vector field, jitted,
  rtol r, atol r / 100 (``work_precision.py``'s anchor; needs ``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import print_fastest, table, write_json  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

import reference  # noqa: E402
from fxt_jax.params import presets, schema  # noqa: E402
from fxt_jax.sim.engine import simulate  # noqa: E402
from work_precision import GRID, diffrax_tsit5, flat_anchor_covers, median_time  # noqa: E402

TARGET = 2e-5


def call_time(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` (results waited for), after one warm-up call."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper-case1-damped")
    ap.add_argument("--t1", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--rtols", default="1e-5,1e-6,1e-7,1e-8")
    ap.add_argument("--pairs", default="dopri5,tsit5")
    ap.add_argument("--json", default="benchmarks/results/bench_adaptive_single.json")
    args = ap.parse_args(argv)
    p = presets.get(args.preset)
    d = schema.to_dict(p)
    ref = reference.simulate(d, d["plant_constants"], args.t1, GRID, rtol=1e-12, atol=1e-13)["x"]
    error = lambda x: float(np.max(np.abs(np.asarray(x) - ref)))  # noqa: E731
    records = []

    def add(method, setting, x, seconds, steps):
        records.append(
            {"method": method, "setting": setting, "error": error(x), "ms": 1e3 * seconds}
            | {"steps": steps}
        )
        r = records[-1]
        print(f"  {method:26s} {setting:18s} error {r['error']:.2e} {r['ms']:8.2f} ms {steps}")

    t1 = args.t1
    cases = [(pair, float(r)) for pair in args.pairs.split(",") for r in args.rtols.split(",")]
    for pair, rtol in cases:
        kw = dict(integrator="adaptive", rtol=rtol, atol=rtol / 100, pair=pair)
        setting = f"{pair} rtol={rtol:g}"
        out = simulate(p, t1, GRID, **kw)
        steps = None
        from fxt_jax.sim.engine import rollout
        from fxt_jax.sim.options import SimOptions

        steps = {
            k: int(v)
            for k, v in rollout(p, SimOptions(t1=t1, dt=GRID, **kw), save=True).steps.items()
        }
        add(
            "fxt adaptive, call",
            setting,
            out.x,
            call_time(lambda kw=kw: simulate(p, t1, GRID, **kw).x, args.repeats),
            steps,
        )
        jitted = jax.jit(lambda q, kw=kw: simulate(q, t1, GRID, **kw).x)
        add("fxt adaptive, jit", setting, jitted(p), median_time(jitted, p, args.repeats), steps)
    for dt in (5e-3, 2e-3):
        run = jax.jit(lambda q, dt=dt: simulate(q, t1, dt).x)
        every = round(GRID / dt)
        add(
            "fxt RK4 (fixed)",
            f"dt={dt:g}",
            run(p)[::every],
            median_time(run, p, args.repeats),
            {"accepted": round(t1 / dt), "rejected": 0},
        )
    have_diffrax = True
    try:
        import diffrax  # noqa: F401
    except ImportError:
        have_diffrax = False
        print("  diffrax not installed: its rows are skipped")
    if have_diffrax and flat_anchor_covers(p):
        for rtol in (1e-6, 1e-7, 1e-8):
            run = diffrax_tsit5(t1, rtol, True)
            x, n = run(p)
            add(
                "diffrax Tsit5 PID, flat",
                f"rtol={rtol:g}",
                x,
                median_time(run, p, args.repeats),
                {"steps": int(n)},
            )
    rows = [
        [r["method"], r["setting"], f"{r['error']:.2e}", f"{r['ms']:.2f}", r["steps"]]
        for r in records
    ]
    print()
    print(table(rows, ["method", "setting", "max|x-x_ref|", "ms", "steps"]))
    best = print_fastest(records, TARGET, 26)
    write_json(
        args.json,
        {
            "benchmark": "adaptive_single",
            "command": " ".join(["python", *sys.argv]),
            "preset": args.preset,
            "t1": t1,
            "grid": GRID,
            "target_error": TARGET,
            "records": records,
            "fastest_at_target": best,
        },
    )
    return 0 if have_diffrax else 1


if __name__ == "__main__":
    sys.exit(main())
