"""One trajectory with error-controlled steps: ``simulate(..., integrator="adaptive")`` beside
flat diffrax Tsit5 + PID and the package's fixed RK4, error against time.

    python benchmarks/adaptive_single.py [--preset paper-case1-damped] [--t1 20]
        [--json benchmarks/results/bench_adaptive_single.json]

Error is max |x - x_ref| over the 10 ms grid, x_ref from scipy DOP853 at rtol 1e-12 on the
independent numpy implementation (tests/reference.py), as in ``work_precision.py``. Each
time is the median of repeated calls on this machine's CPU (compile apart), float64, every
row of a table timed in alternation with the others (:func:`round_robin`: a shared host's
speed drifts by up to 2x within a minute, and alternating puts that drift on every row
alike):

* fxt adaptive, call: ``simulate(p, t1, 1e-2, integrator="adaptive", rtol=r, atol=r / 100,
  pair=...)`` (DP5 and Tsit5)
  exactly as a user calls it (the stored trajectory on the 10 ms grid, metrics, step
  counts), Python overhead included;
* fxt adaptive, jit: the same call inside ``jax.jit`` (what a user gets by jitting it);
* fxt RK4: ``simulate(..., integrator="rk4")`` at fixed dt, jitted (``work_precision.py``'s row);
* diffrax Tsit5 + PID, flat: ``diffeqsolve`` on the hand-written flat vector field, jitted,
  rtol r, atol r / 100 (``work_precision.py``'s anchor; needs ``pip install -e ".[bench]"``).

Then the default call, ``simulate(p, t1)`` with nothing else (``auto``: DP5 at rtol = atol =
1e-7, the trajectory stored every dt = 1 ms, 20,001 rows over 20 s: x, u, effort and the
controller's signals), its error over that whole 1 ms grid against DOP853 on the same grid,
as called and jitted (returning x only, which lets XLA drop u and the signals), beside flat
diffrax saving x on the same 1 ms grid (``SaveAt(ts=...)``), rtol 1e-6 and 1e-7.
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
from fxt_jax.sim.engine import rollout, simulate  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from work_precision import GRID, diffrax_tsit5, flat_anchor_covers  # noqa: E402

TARGET = 2e-5
DEFAULT_DT = SimOptions().dt  # the stored trajectory's spacing when nothing is asked


def round_robin(calls: dict, repeats: int) -> dict:
    """Median wall time of each of ``calls`` (name -> function of no arguments, results waited
    for), timed in turn, one call of each per round, after a warm-up round: a shared host's
    speed drifts by up to 2x within a minute, and alternating puts that drift on every row
    alike instead of on whichever row ran during a slow spell."""
    for fn in calls.values():
        jax.block_until_ready(fn())
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t = time.perf_counter()
            jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - t)
    return {name: float(np.median(ts)) for name, ts in times.items()}


def diffrax_rows(p, t1: float, method: str, rtols, grid: float) -> dict:
    """Rows of flat diffrax Tsit5 + PID (``work_precision.diffrax_tsit5``) saving x every
    ``grid`` s, one per rtol."""
    rows = {}
    for rtol in rtols:
        run = diffrax_tsit5(t1, rtol, True, grid)
        counted = {"steps": int(run(p)[1])}
        rows[method, f"rtol={rtol:g}"] = (lambda run=run: run(p), lambda o: o[0], counted)
    return rows


def rows_at_grid(p, t1: float, pairs, rtols, have_diffrax: bool) -> dict:
    """(method, setting) -> (call, x on the 10 ms grid from its result, step counts)."""
    rows = {}
    for pair in pairs:
        for rtol in rtols:
            kw = dict(integrator="adaptive", rtol=rtol, atol=rtol / 100, pair=pair)
            setting = f"{pair} rtol={rtol:g}"
            counted = rollout(p, SimOptions(t1=t1, dt=GRID, **kw), save=True).steps
            counted = {k: int(v) for k, v in counted.items()}
            jitted = jax.jit(lambda q, kw=kw: simulate(q, t1, GRID, **kw).x)
            call = lambda kw=kw: simulate(p, t1, GRID, **kw)  # noqa: E731
            rows["fxt adaptive, call", setting] = (call, lambda o: o.x, counted)
            rows["fxt adaptive, jit", setting] = (lambda j=jitted: j(p), lambda o: o, counted)
    for dt in (5e-3, 2e-3):
        run = jax.jit(lambda q, dt=dt: simulate(q, t1, dt, integrator="rk4").x)
        every = round(GRID / dt)
        counted = {"accepted": round(t1 / dt), "rejected": 0}
        rows["fxt RK4 (fixed)", f"dt={dt:g}"] = (
            lambda run=run: run(p),
            lambda o, every=every: o[::every],
            counted,
        )
    if have_diffrax:
        rows |= diffrax_rows(p, t1, "diffrax Tsit5 PID, flat", (1e-6, 1e-7, 1e-8), GRID)
    return rows


def rows_default_call(p, t1: float, have_diffrax: bool) -> dict:
    """The same for ``simulate(p, t1)`` with nothing else (stored every 1 ms) and diffrax
    saving on the same grid."""
    counted = {k: int(v) for k, v in rollout(p, SimOptions(t1=t1), save=True).steps.items()}
    setting = "auto, dt=1e-3"
    jitted = jax.jit(lambda q: simulate(q, t1).x)
    rows = {
        ("fxt simulate(p, t1), call", setting): (lambda: simulate(p, t1), lambda o: o.x, counted),
        ("fxt simulate(p, t1), jit x", setting): (lambda: jitted(p), lambda o: o, counted),
    }
    if have_diffrax:
        rows |= diffrax_rows(p, t1, "diffrax Tsit5 PID, 1 ms", (1e-6, 1e-7), DEFAULT_DT)
    return rows


def measured(rows: dict, reference_x, repeats: int) -> list:
    """Error against ``reference_x`` and the round-robin median time of every row."""
    medians = round_robin({key: fn for key, (fn, _, _) in rows.items()}, repeats)
    records = []
    for (method, setting), (fn, x_of, counted) in rows.items():
        error = float(np.max(np.abs(np.asarray(x_of(fn())) - reference_x)))
        ms = 1e3 * medians[method, setting]
        records.append(
            {"method": method, "setting": setting, "error": error, "ms": ms, "steps": counted}
        )
        print(f"  {method:26s} {setting:18s} error {error:.2e} {ms:8.2f} ms {counted}")
    return records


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
    t1 = args.t1
    try:
        import diffrax  # noqa: F401

        have_diffrax = flat_anchor_covers(p)
    except ImportError:
        have_diffrax = False
        print("  diffrax not installed: its rows are skipped")
    pairs = args.pairs.split(",")
    rtols = [float(r) for r in args.rtols.split(",")]

    def reference_x(dt: float):
        return reference.simulate(d, d["plant_constants"], t1, dt, rtol=1e-12, atol=1e-13)["x"]

    rows = rows_at_grid(p, t1, pairs, rtols, have_diffrax)
    at_grid = measured(rows, reference_x(GRID), args.repeats)
    rows = rows_default_call(p, t1, have_diffrax)
    records = measured(rows, reference_x(DEFAULT_DT), args.repeats)
    print()
    for title, rs in ((f"stored every {GRID:g} s", at_grid), ("the default call", records)):
        rows = [
            [r["method"], r["setting"], f"{r['error']:.2e}", f"{r['ms']:.2f}", r["steps"]]
            for r in rs
        ]
        print(title)
        print(table(rows, ["method", "setting", "max|x-x_ref|", "ms", "steps"]))
    best = print_fastest(at_grid + records, TARGET, 26)
    write_json(
        args.json,
        {
            "benchmark": "adaptive_single",
            "command": " ".join(["python", *sys.argv]),
            "preset": args.preset,
            "t1": t1,
            "grid": GRID,
            "target_error": TARGET,
            "records": at_grid,
            "default_call": {"dt": DEFAULT_DT, "records": records},
            "fastest_at_target": best,
        },
    )
    return 0 if have_diffrax else 1


if __name__ == "__main__":
    sys.exit(main())
