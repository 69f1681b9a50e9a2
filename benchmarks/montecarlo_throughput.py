"""Monte-Carlo throughput (trajectory-steps per second) on this machine.

    python benchmarks/montecarlo_throughput.py [--sizes 1000,10000] [--t1 1]
        [--json out/bench_montecarlo.json]

Runs paper-case1-damped over the box [-3, 3]^2 (so part of the samples diverge), RK4 at
dt = 1e-3, for each sample count, in float64 and float32, on one device and on two forced
host devices (each configuration in its own process, since the device count is fixed when
JAX starts). Each configuration runs twice; the second run is timed (the first, with
compilation, is reported apart). Throughput counts every requested sample-step; "simulated"
counts only those run (diverged samples are dropped between time segments).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

CHILD = r"""
import json, sys, time
from fxt_jax.io import hostconfig
hostconfig.configure()
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from fxt_jax.params import presets
from fxt_jax.analysis.batch import run_batch
from fxt_jax.sim.options import SimOptions
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states
count, t1, dtype, chunk = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], int(sys.argv[4])
p = presets.get("paper-case1-damped")
x0s = sample_initial_states(Sampling("box", 3.0), 2, count, 0)
dt = jnp.float64 if dtype == "float64" else jnp.float32
t = time.perf_counter()
run_batch(p, x0s, SimOptions(t1=t1, dtype=dt, integrator="rk4"), chunk=chunk)
warm = time.perf_counter() - t
t = time.perf_counter()
res = run_batch(p, x0s, SimOptions(t1=t1, dtype=dt, integrator="rk4"), chunk=chunk)
run = time.perf_counter() - t
steps = count * res.n_steps
print(json.dumps({"count": count, "t1": t1, "dtype": dtype, "devices": len(jax.devices()),
                  "chunk": chunk, "compile_and_first_run_s": warm, "run_s": run,
                  "trajectory_steps_per_s": steps / run,
                  "simulated_steps_per_s": res.steps_simulated / run,
                  "diverged": int((res.summary.status == 2).sum())}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default="1000,10000")
    ap.add_argument("--t1", type=float, default=1.0, help="horizon per trajectory (default 1 s)")
    ap.add_argument("--chunk", type=int, default=4096)
    ap.add_argument("--json", default="out/bench_montecarlo.json")
    args = ap.parse_args()
    rows, records = [], []
    for devices in (1, 2):
        for dtype in ("float64", "float32"):
            for count in [int(s) for s in args.sizes.split(",")]:
                env = {
                    **os.environ,
                    "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
                }
                out = subprocess.run(
                    [sys.executable, "-c", CHILD, str(count), str(args.t1), dtype, str(args.chunk)],
                    capture_output=True,
                    text=True,
                    env=env,
                    check=True,
                )
                rec = json.loads(out.stdout.strip().splitlines()[-1])
                records.append(rec)
                rows.append(
                    [
                        devices,
                        dtype,
                        count,
                        f"{rec['trajectory_steps_per_s']:.3g}",
                        f"{rec['run_s']:.2f}",
                        f"{rec['simulated_steps_per_s']:.3g}",
                        f"{rec['compile_and_first_run_s']:.2f}",
                        rec["diverged"],
                    ]
                )
                print(
                    table(
                        rows[-1:],
                        [
                            "devices",
                            "dtype",
                            "samples",
                            "traj-steps/s",
                            "run s",
                            "simulated/s",
                            "first run s",
                            "diverged",
                        ],
                    ).splitlines()[-1],
                    flush=True,
                )
    print()
    print(
        table(
            rows,
            [
                "devices",
                "dtype",
                "samples",
                "traj-steps/s",
                "run s",
                "simulated/s",
                "first run s",
                "diverged",
            ],
        )
    )
    write_json(args.json, {"benchmark": "montecarlo_throughput", "records": records})


if __name__ == "__main__":
    main()
