"""Work-precision of one trajectory: this package's scan beside a plain RK4 scan and diffrax.

    python benchmarks/work_precision.py [--preset paper-case1-damped] [--t1 20]
        [--json out/bench_work_precision.json] [--plot out/work_precision.png]

Error is max |x - x_ref| over a 10 ms grid, x_ref from scipy DOP853 at rtol 1e-12 on the
independent numpy implementation (tests/reference.py). Time is the median of repeated calls of
the jitted function (compile apart), float64, one trajectory, on this machine's CPU.

* fxt simulate: ``fxt_jax.simulate`` (RK4 at fixed dt, metrics and stored trajectory).
* plain RK4 scan: the same vector field (``fxt_jax.sim.loop.vector_field``) in the
  simplest ``lax.scan`` a user would write: flat state, no metrics, no divergence handling.
* diffrax Tsit5 + PID, flat: the anchor a user would pick instead (issue 14, target 3):
  ``diffrax.diffeqsolve`` on the same equations written by hand on one flat state vector
  (:func:`flat_vector_field`, the two-state fixed-time loop of the one-link arm), saved on
  the grid, rtol from 1e-3 to 1e-10 (atol = rtol / 100).
* diffrax Tsit5 + PID, pytree: the same solver on the package's own vector field
  (``fxt_jax.sim.loop.vector_field``, a LoopState pytree): what the pytree costs.

diffrax is optional (``pip install -e ".[bench]"``); without it those curves are skipped and
the script says so and exits 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import print_fastest, table, write_json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402

import reference  # noqa: E402
from fxt_jax.params import schema
from fxt_jax.params import presets
from fxt_jax.sim.loop import initial_state, vector_field  # noqa: E402
from fxt_jax.params.paramset import cast_params  # noqa: E402
from fxt_jax.sim.engine import simulate  # noqa: E402

GRID = 1e-2


def median_time(fn, arg, repeats: int) -> float:
    jax.block_until_ready(fn(arg))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def plain_rk4(t1: float, dt: float):
    """x on the 10 ms grid from the simplest fixed-step RK4 scan of the vector field."""
    n_steps, every = round(t1 / dt), round(GRID / dt)

    def run(p):
        p = cast_params(p, jnp.float64)
        z0, unravel = ravel_pytree(initial_state(p, jnp.float64))
        f = lambda t, z: ravel_pytree(vector_field(t, unravel(z), p))[0]  # noqa: E731

        def body(z, k):
            t = k * dt
            k1 = f(t, z)
            k2 = f(t + dt / 2, z + dt / 2 * k1)
            k3 = f(t + dt / 2, z + dt / 2 * k2)
            k4 = f(t + dt, z + dt * k3)
            return z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), z[: p.n]

        z_n, xs = jax.lax.scan(body, z0, jnp.arange(n_steps, dtype=jnp.float64))
        return jnp.concatenate([xs, z_n[None, : p.n]])[::every]

    return jax.jit(run)


def flat_vector_field(t, z, p):
    """The two-state fixed-time loop with the one-link arm (paper eqs. 1, 12-13, 15, 20, 22,
    52, 21, 54, with the observer damping and step gains of docs/paper-notes.md), written the
    way a user would for diffrax: one flat vector z = [x1, x2, theta_1 (m), theta_2 (m),
    Psi_hat (2), phi (2), chi_hat], plain jax.numpy, shared rules."""
    m = p.centers.shape[0]
    x, th1, th2 = z[0:2], z[2 : 2 + m], z[2 + m : 2 + 2 * m]
    psi_hat, phi, chi = z[2 + 2 * m : 4 + 2 * m], z[4 + 2 * m : 6 + 2 * m], z[6 + 2 * m]
    sig = lambda v, a: jnp.sign(v) * jnp.abs(v) ** a  # noqa: E731
    tau2, tau3 = 1 + p.b, 1 + 2 * p.b
    eta, c = p.beta * (2 - p.b), 2.0 ** (3 * p.beta - 2)
    w2 = 2 * p.width**2
    phi1 = jax.nn.softmax(-((x[0] - p.centers) ** 2) / w2)
    phi2 = jax.nn.softmax(-((x[0] - p.centers) ** 2 + (x[1] - p.centers) ** 2) / w2)
    tp1, tp2 = th1 @ phi1, th2 @ phi2
    v1 = x[0]
    gain = p.ell * chi + p.psi
    sigma2 = (
        -p.kappa[0]
        * (sig(v1, tau2) * (gain + 1) + sig(v1, 2 - tau2) / 4 + c * sig(v1, eta + tau2 - 2))
        - tp1
        - psi_hat[0]
    )
    v2 = sig(x[1], 1 / tau2) - sig(sigma2, 1 / tau2)
    u = (
        -p.kappa[1] * (sig(v2, tau3) * gain + sig(v2, 2 - tau3) / 4 + c * sig(v2, eta + tau3 - 2))
        - tp2
        - psi_hat[1]
    )
    k = p.plant_constants
    dx = jnp.stack(
        [
            x[1] + k["d1_amp"] * jnp.cos(x[0]) * jnp.sin(x[1]),
            (u - k["M"] * x[1] - k["m"] * k["g"] * k["L"] * jnp.sin(x[0])) / k["N"]
            + k["d2_amp"] * jnp.sin(k["d2_omega"] * t),
        ]
    )
    dth1 = sig(v1, 2 - tau2) * phi1 - p.gamma[0] * th1
    dth2 = sig(v2, 2 - tau3) * phi2 - p.gamma[1] * th2
    e = x - phi
    dphi = jnp.stack([x[1], u]) + jnp.stack([tp1, tp2]) + psi_hat + p.observer_damping * e
    dchi = p.ell * (v1**2 + v2**2) - p.mu * p.psi * chi
    return jnp.concatenate([dx, dth1, dth2, p.delta * e, dphi, dchi[None]])


def diffrax_tsit5(t1: float, rtol: float, flat: bool, grid: float = GRID):
    """x on the grid (every ``grid`` s) from diffrax Tsit5 + PID on the flat or the pytree
    vector field."""
    import diffrax

    ts = jnp.arange(round(t1 / grid) + 1) * grid

    def run(p):
        p = cast_params(p, jnp.float64)
        y0 = initial_state(p, jnp.float64)
        if flat:
            y0 = jnp.concatenate([y0.x, *y0.theta_hat, y0.psi_hat, y0.phi, y0.chi_hat[None]])
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(flat_vector_field if flat else vector_field),
            diffrax.Tsit5(),
            0.0,
            t1,
            None,
            y0,
            args=p,
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=rtol / 100),
            max_steps=200_000,
        )
        return (sol.ys[:, :2] if flat else sol.ys.x), sol.stats["num_steps"]

    return jax.jit(run)


def flat_anchor_covers(p) -> bool:
    """The hand-written flat vector field covers one case only: the two-state fixed-time
    loop of the one-link arm with shared rules."""
    ok = p.plant == "one-link-arm" and p.n == 2 and p.rules == "shared"
    return ok and p.controller == "fixed-time"


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--preset", default="paper-case1-damped")
    ap.add_argument("--t1", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default="out/bench_work_precision.json")
    ap.add_argument("--plot", default="out/work_precision.png")
    args = ap.parse_args()
    p = presets.get(args.preset)
    d = schema.to_dict(p)
    ref = reference.simulate(d, d["plant_constants"], args.t1, GRID, rtol=1e-12, atol=1e-13)["x"]
    error = lambda x: float(np.max(np.abs(np.asarray(x) - ref)))  # noqa: E731
    records = []

    def add(method, setting, x, seconds, steps):
        records.append(
            {
                "method": method,
                "setting": setting,
                "error": error(x),
                "ms": 1e3 * seconds,
                "steps": int(steps),
            }
        )
        r = records[-1]
        print(
            f"  {method:22s} {setting:12s} error {r['error']:.2e}  {r['ms']:8.2f} ms  "
            f"{r['steps']} steps",
            flush=True,
        )

    for dt in (1e-2, 5e-3, 2e-3, 1e-3, 5e-4):
        every = round(GRID / dt)
        run = jax.jit(lambda q, dt=dt: simulate(q, args.t1, dt, integrator="rk4").x)
        add(
            "fxt simulate (RK4)",
            f"dt={dt:g}",
            run(p)[::every],
            median_time(run, p, args.repeats),
            round(args.t1 / dt),
        )
        run = plain_rk4(args.t1, dt)
        add(
            "plain RK4 scan",
            f"dt={dt:g}",
            run(p),
            median_time(run, p, args.repeats),
            round(args.t1 / dt),
        )
    try:
        import diffrax  # noqa: F401

        have_diffrax = True
    except ImportError:
        have_diffrax = False
        print("  diffrax not installed: its curve is skipped")
    anchors = [(False, "diffrax Tsit5 PID, pytree")]
    if flat_anchor_covers(p):
        anchors.insert(0, (True, "diffrax Tsit5 PID, flat"))
    elif have_diffrax:
        print(
            "  the flat anchor covers the one-link arm's fixed-time loop only: "
            f"skipped for {args.preset}"
        )
    if have_diffrax:
        for flat, method in anchors:
            for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-10):
                run = diffrax_tsit5(args.t1, rtol, flat)
                x, steps = run(p)
                add(method, f"rtol={rtol:g}", x, median_time(run, p, args.repeats), steps)
    rows = [
        [r["method"], r["setting"], f"{r['error']:.2e}", f"{r['ms']:.2f}", r["steps"]]
        for r in records
    ]
    print()
    print(table(rows, ["method", "setting", "max|x-x_ref|", "ms", "steps"]))
    target = 2e-5
    best = print_fastest(records, target, 22)
    write_json(
        args.json,
        {
            "benchmark": "work_precision",
            "preset": args.preset,
            "t1": args.t1,
            "grid": GRID,
            "target_error": target,
            "records": records,
            "fastest_at_target": {m: r for m, r in best.items()},
        },
    )
    plot(records, args.plot)
    if not have_diffrax or not flat_anchor_covers(p):
        print("work_precision: the flat diffrax anchor was not run, so target 3 is not compared")
        return 1
    return 0


def plot(records, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for method in dict.fromkeys(r["method"] for r in records):
        rs = [r for r in records if r["method"] == method]
        ax.loglog([r["error"] for r in rs], [r["ms"] for r in rs], "o-", label=method)
    ax.axvline(2e-5, color="grey", ls=":", lw=1)
    ax.set_xlabel("max |x - x_ref| over 20 s")
    ax.set_ylabel("wall time per trajectory [ms]")
    ax.set_title("work-precision, one trajectory (float64, CPU)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
