"""Monte-Carlo against what users would write instead: a vmapped plain RK4 scan, vmapped
diffrax, and a loop over scipy.

    python benchmarks/montecarlo_compare.py [--n 10000] [--json out/bench_montecarlo_compare.json]

Task: the statuses and settling times (to within 2 ms) of N initial states uniform in
[-3, 3]^2 for paper-case1-damped over 10 s (part of them diverge). Each configuration runs in
its own process (the host device count is fixed when JAX starts).

* fxt: ``fxt_jax.analysis.batch.run_batch`` (RK4, dt = 1e-3, in-scan metrics, time segments with
  diverged samples dropped), float64 and float32, 1 and 2 host devices, all N samples.
* plain: the simplest vmapped fixed-step RK4 ``lax.scan`` of the same vector field at
  dt = 1e-3 with the last exceedance of the band tracked in the scan (no divergence handling:
  a diverged sample runs to the end on NaN), float64, 1 device, on a subset.
* diffrax: vmapped ``diffeqsolve`` (Tsit5, PID rtol 1e-6 / atol 1e-8, max_steps 20000, saved
  every 2 ms), float64, 1 device, on a subset.
* scipy: a Python loop of ``solve_ivp`` (LSODA, rtol 1e-8) on the independent numpy
  implementation in tests/reference.py, saved every 1 ms, on a small subset.

Subset times are scaled linearly to N (each sample is independent) and marked so. Agreement
of statuses and settling times with the fxt float64 run is reported on each subset.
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
import json, os, sys, time
sys.path.insert(0, os.path.join(os.getcwd(), "tests"))
from fxt_jax.io import hostconfig
hostconfig.configure()
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from fxt_jax.params import presets
from fxt_jax.params import schema
from fxt_jax.analysis.batch import run_batch
from fxt_jax.sim.loop import initial_state, vector_field
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.params.paramset import cast_params
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states

mode, count, dtype_name = sys.argv[1], int(sys.argv[2]), sys.argv[3]
T1, DT, EPS = 10.0, 1e-3, 0.02
p = presets.get("paper-case1-damped")
x0s = sample_initial_states(Sampling("box", 3.0), 2, count, 0)
STATUS = {s.label: int(s) for s in Status}

def settle_from_grid(xs, ts, ok):
    out = np.nonzero(np.max(np.abs(xs), axis=1) > EPS)[0]
    if not ok:
        return 2, T1
    if out.size == 0:
        return 0, 0.0
    if out[-1] == len(ts) - 1:
        return 1, T1
    return 0, float(ts[out[-1] + 1])

if mode == "fxt":
    dt = jnp.float64 if dtype_name == "float64" else jnp.float32
    # compile the chunk shapes apart? shapes differ; warm caches
    run_batch(p, x0s[:256], SimOptions(t1=0.5, dt=DT, dtype=dt, integrator="rk4"))
    t = time.perf_counter()
    res = run_batch(p, x0s, SimOptions(t1=T1, dt=DT, dtype=dt, integrator="rk4"))
    seconds = time.perf_counter() - t
    status, settle = res.summary.status.tolist(), res.summary.settling_time.tolist()
elif mode == "plain":
    n_steps = round(T1 / DT)
    def one(x0):
        q = cast_params(p.replace(x0=x0), jnp.float64)
        z0, unravel = ravel_pytree(initial_state(q, jnp.float64))
        f = lambda t, z: ravel_pytree(vector_field(t, unravel(z), q))[0]
        def body(c, k):
            z, last = c
            t = k * DT
            last = jnp.where(jnp.max(jnp.abs(z[:2])) > EPS, k, last)
            k1 = f(t, z); k2 = f(t + DT / 2, z + DT / 2 * k1)
            k3 = f(t + DT / 2, z + DT / 2 * k2); k4 = f(t + DT, z + DT * k3)
            return (z + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4), last), None
        (z, last), _ = jax.lax.scan(body, (z0, -1.0), jnp.arange(n_steps, dtype=jnp.float64))
        last = jnp.where(jnp.max(jnp.abs(z[:2])) > EPS, n_steps, last)
        ok = jnp.all(jnp.isfinite(z)) & (jnp.max(jnp.abs(z[:-1])) <= 1e6)
        return ok, last
    run = jax.jit(jax.vmap(one))
    jax.block_until_ready(run(jnp.asarray(x0s)))
    t = time.perf_counter()
    ok, last = (np.asarray(a) for a in jax.block_until_ready(run(jnp.asarray(x0s))))
    seconds = time.perf_counter() - t
    status = np.where(~ok, 2, np.where(last >= round(T1 / DT), 1, 0))
    settle = np.where(status == 0, (last + 1) * DT, T1)
    status, settle = status.tolist(), settle.tolist()
elif mode == "diffrax":
    import diffrax
    ts = jnp.arange(round(T1 / 2e-3) + 1) * 2e-3
    def one(x0):
        q = cast_params(p.replace(x0=x0), jnp.float64)
        sol = diffrax.diffeqsolve(diffrax.ODETerm(vector_field), diffrax.Tsit5(), 0.0, T1, None,
                                  initial_state(q, jnp.float64), args=q,
                                  saveat=diffrax.SaveAt(ts=ts),
                                  stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
                                  max_steps=20000, throw=False)
        return sol.ys.x, sol.result == diffrax.RESULTS.successful
    run = jax.jit(jax.vmap(one))
    jax.block_until_ready(run(jnp.asarray(x0s[:2])))
    t = time.perf_counter()
    xs, ok = (np.asarray(a) for a in jax.block_until_ready(run(jnp.asarray(x0s))))
    seconds = time.perf_counter() - t
    finite = lambda i: bool(ok[i]) and np.all(np.isfinite(xs[i])) and np.max(np.abs(xs[i])) <= 1e6
    pairs = [settle_from_grid(xs[i], np.asarray(ts), finite(i)) for i in range(count)]
    status, settle = [a for a, _ in pairs], [b for _, b in pairs]
elif mode == "scipy":
    import reference
    d = schema.to_dict(p)
    t = time.perf_counter()
    status, settle = [], []
    for x0 in x0s:
        d["x0"] = list(x0)
        ref = reference.simulate(d, d["plant_constants"], T1, DT, rtol=1e-8, atol=1e-10,
                                 method="LSODA")
        s, st = reference.settling(ref, T1, EPS)
        status.append(STATUS[s]); settle.append(st)
    seconds = time.perf_counter() - t
print(json.dumps({"mode": mode, "count": count, "dtype": dtype_name,
                  "devices": len(jax.devices()), "seconds": seconds, "status": status,
                  "settling_time": settle}))
"""


def child(mode, count, dtype, devices):
    env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, mode, str(count), dtype],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        cwd=os.path.join(os.path.dirname(__file__), ".."),
    )
    if out.returncode != 0:
        raise SystemExit(f"{mode} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def agreement(sub, full):
    import numpy as np

    k = sub["count"]
    s_a, s_b = np.asarray(sub["status"]), np.asarray(full["status"][:k])
    t_a, t_b = np.asarray(sub["settling_time"]), np.asarray(full["settling_time"][:k])
    both = (s_a == 0) & (s_b == 0)
    return {
        "status_agree": int(np.sum(s_a == s_b)),
        "of": k,
        "max_settling_diff_s": float(np.max(np.abs(t_a[both] - t_b[both]))) if both.any() else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--plain-n", type=int, default=2000)
    ap.add_argument("--diffrax-n", type=int, default=200)
    ap.add_argument("--scipy-n", type=int, default=20)
    ap.add_argument("--json", default="out/bench_montecarlo_compare.json")
    args = ap.parse_args()
    runs = []
    for devices in (1, 2):
        for dtype in ("float64", "float32"):
            runs.append(child("fxt", args.n, dtype, devices))
            print(f"  fxt {dtype} {devices} device(s): {runs[-1]['seconds']:.1f} s", flush=True)
    reference_run = runs[0]
    for mode, count in (
        ("plain", args.plain_n),
        ("diffrax", args.diffrax_n),
        ("scipy", args.scipy_n),
    ):
        try:
            runs.append(child(mode, count, "float64", 1))
        except SystemExit as exc:
            print(f"  {mode}: skipped ({str(exc).splitlines()[-1]})")
            continue
        print(f"  {mode} ({count} samples): {runs[-1]['seconds']:.1f} s", flush=True)
    rows, records = [], []
    best_fxt = min(r["seconds"] for r in runs if r["mode"] == "fxt")
    for r in runs:
        scaled = r["seconds"] * args.n / r["count"]
        agree = agreement(r, reference_run)
        rec = {k: r[k] for k in ("mode", "count", "dtype", "devices", "seconds")} | {
            "seconds_for_n": scaled,
            "extrapolated": r["count"] != args.n,
            "agreement_with_fxt_float64": agree,
            "slower_than_best_fxt": scaled / best_fxt,
        }
        records.append(rec)
        rows.append(
            [
                r["mode"],
                r["dtype"],
                r["devices"],
                r["count"],
                f"{r['seconds']:.2f}",
                f"{scaled:.1f}" + (" (scaled)" if rec["extrapolated"] else ""),
                f"{scaled / best_fxt:.1f}x",
                f"{agree['status_agree']}/{agree['of']}",
                "-"
                if agree["max_settling_diff_s"] is None
                else f"{agree['max_settling_diff_s']:.4f}",
            ]
        )
    print()
    print(
        table(
            rows,
            [
                "method",
                "dtype",
                "devices",
                "samples",
                "run s",
                f"s for {args.n}",
                "vs best fxt",
                "status agree",
                "max |dT| s",
            ],
        )
    )
    write_json(
        args.json,
        {
            "benchmark": "montecarlo_compare",
            "n": args.n,
            "t1": 10.0,
            "dt": 1e-3,
            "records": records,
        },
    )


if __name__ == "__main__":
    main()
