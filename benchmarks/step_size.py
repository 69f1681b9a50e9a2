"""Step-size study and work-precision of the fixed-step scan against a tight reference.

    python benchmarks/step_size.py [--json out/bench_step_size.json]

For paper-case1-damped and paper-case2-damped over 20 s (float64): error
max |x - x_ref| against scipy DOP853 at rtol 1e-12 (the numpy implementation in
tests/reference.py), wall time of the jitted scan (median of 5, compile apart), the settling
time and status at each dt, and the residual band max |x| over the last 10% of the horizon,
so that the settling threshold (0.02) is seen to measure the controller, not the integrator.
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

import reference  # noqa: E402
from fxt_jax.params import schema
from fxt_jax.params import presets
from fxt_jax.sim.engine import simulate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", default="out/bench_step_size.json")
    ap.add_argument("--t1", type=float, default=20.0)
    args = ap.parse_args()
    rows, records = [], []
    for name in ("paper-case1-damped", "paper-case2-damped"):
        p = presets.get(name)
        d = schema.to_dict(p)
        ref = reference.simulate(d, d["plant_constants"], args.t1, 1e-2, rtol=1e-12, atol=1e-13)
        for integrator, dts in (
            ("rk4", (1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)),
            ("euler", (1e-3, 1e-4)),
        ):
            for dt in dts:
                traj = simulate(p, args.t1, dt, integrator=integrator)
                jax.block_until_ready(traj)
                times = []
                for _ in range(5):
                    t = time.perf_counter()
                    jax.block_until_ready(simulate(p, args.t1, dt, integrator=integrator).x)
                    times.append(time.perf_counter() - t)
                every = int(round(1e-2 / dt))
                err = float(np.max(np.abs(np.asarray(traj.x)[::every] - ref["x"])))
                s = traj.summary
                rec = {
                    "preset": name,
                    "integrator": integrator,
                    "dt": dt,
                    "error": err,
                    "ms": 1e3 * float(np.median(times)),
                    "status": int(s.status),
                    "settling_time": float(s.settling_time),
                    "residual_band": [float(v) for v in np.asarray(s.tail_max)],
                }
                records.append(rec)
                rows.append(
                    [
                        name,
                        integrator,
                        f"{dt:g}",
                        f"{err:.2e}",
                        f"{rec['ms']:.1f}",
                        f"{rec['settling_time']:.3f}",
                        f"{max(rec['residual_band']):.2e}",
                    ]
                )
                print(
                    table(
                        rows[-1:],
                        [
                            "preset",
                            "integrator",
                            "dt",
                            "max|x-x_ref|",
                            "ms",
                            "settling [s]",
                            "residual band",
                        ],
                    ).splitlines()[-1],
                    flush=True,
                )
    print()
    print(
        table(
            rows,
            ["preset", "integrator", "dt", "max|x-x_ref|", "ms", "settling [s]", "residual band"],
        )
    )
    write_json(args.json, {"benchmark": "step_size", "t1": args.t1, "records": records})


if __name__ == "__main__":
    main()
