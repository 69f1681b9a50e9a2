"""Parameter sets checked in the independent numpy/scipy loops, on states and draws of its own.

    python benchmarks/verify_independent.py SET [SET ...] [--scenario robust-arm] [--n 64]
        [--seed 424242] [--jobs 2] [--json benchmarks/results/bench_verify_independent.json]

Each SET (a preset name or a parameter-set file: the paper's laws or a baseline) runs from
``--n`` initial states uniform in [-3, 3]^2 under two conditions, 10 s at dt = 1e-3:

* ``nominal``: the nominal plant under the scenario's limit, control period, noise and
  fixed rig knobs (delay, quantization), a drawn actuator lag at the middle of its range;
* the scenario itself: each state with its own draw of every ranged knob.

The loops are those of tests/ (``reference_scenarios``, ``reference_baselines``,
``reference_rig``), which do not import fxt_jax: solve_ivp per control period. The states,
the draws and the noise are drawn here by numpy from ``--seed`` (default 424242, a seed the
tuner never uses: its batches, pools, validation and held-out sets come from seeds 0,
10000, 20000 and 30000 and their SeedSequence children), following the scenario's text
(docs/scenarios.md: ``scale`` ranges multiply the nominal constant, ``disturbance_scale``
the declared amplitudes, noise N(0, sigma^2) per sample). Every set meets the same states
and draws. Per set and condition: settled, not settled, diverged, worst / p95 / median
settling time (of the settled) and median effort. Exits 1 when a set settles none of its
states under a condition.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

import numpy as np  # noqa: E402

T1, DT, BOX = 10.0, 1e-3, 3.0
ARM = {"N": 1.0, "M": 1.0, "m": 1.0, "g": 10.0, "L": 1.0, "d1_amp": 0.1, "d2_amp": 1.0}
ARM |= {"d2_omega": 0.01}
RIG = ("delay", "quantization", "actuator_lag")


def load_set(name: str) -> dict:
    """A set's JSON form: a preset's (fxt_jax.params.presets, read only for its numbers) or a
    file's, without its provenance."""
    if os.path.exists(name):
        with open(name, encoding="utf-8") as fh:
            d = json.load(fh)
    else:
        from fxt_jax.params import presets

        d = presets.as_dict(name)
    return {k: v for k, v in d.items() if k != "provenance"}


def scenario_knobs(name: str) -> dict:
    """The knobs of a built-in scenario or a scenario file (its JSON text)."""
    if os.path.exists(name):
        with open(name, encoding="utf-8") as fh:
            return json.load(fh)
    from fxt_jax.sim.scenario import BUILT_IN

    return dict(BUILT_IN[name])


def _value(rng, spec, nominal: float, count: int) -> np.ndarray:
    """``count`` draws of one knob (docs/scenarios.md, "Scenario files")."""
    if not isinstance(spec, dict):
        return np.full(count, float(spec))
    ((kind, (lo, hi)),) = spec.items()
    if kind == "uniform":
        return rng.uniform(lo, hi, count)
    if kind == "log_uniform":
        return np.exp(rng.uniform(math.log(lo), math.log(hi), count))
    if kind == "scale":
        return nominal * rng.uniform(lo, hi, count)
    raise ValueError(f"unknown distribution {kind!r}")


def _middle(spec) -> float:
    """A fixed knob's value, or the middle of a range (the nominal condition's lag)."""
    if not isinstance(spec, dict):
        return float(spec)
    ((kind, (lo, hi)),) = spec.items()
    return math.sqrt(lo * hi) if kind == "log_uniform" else 0.5 * (lo + hi)


def worlds(knobs: dict, count: int, seed: int) -> dict:
    """Per-state draws: {"x0", "constants" (list of dicts), "disturbance_scale", the rig's
    knobs, "noise" (count, periods + 1, 2)} for the scenario and for its nominal condition."""
    rng = np.random.default_rng([seed, 11])
    x0 = rng.uniform(-BOX, BOX, (count, 2))
    tc = float(knobs["control_period"])
    sigma = np.broadcast_to(np.asarray(knobs.get("noise", 0.0), float), (2,))
    periods = int(round(T1 / tc))
    noise = rng.standard_normal((count, periods + 1, 2)) * sigma
    drawn = {k: _value(rng, knobs[k], ARM[k], count) for k in sorted(ARM) if k in knobs}
    scale = _value(rng, knobs.get("disturbance_scale", 1.0), 1.0, count)
    lag = _value(rng, knobs.get("actuator_lag", 0.0), 0.0, count)
    constants = [{**ARM, **{k: float(v[i]) for k, v in drawn.items()}} for i in range(count)]
    fixed = {
        "u_max": float(knobs["u_max"]) if "u_max" in knobs else None,
        "control_period": tc,
        "delay": int(knobs.get("delay", 0)),
        "quantization": knobs.get("quantization", 0.0),
    }
    return {
        "x0": x0,
        "noise": noise,
        "fixed": fixed,
        "scenario": [
            {"constants": constants[i], "disturbance_scale": float(scale[i]), "lag": float(lag[i])}
            for i in range(count)
        ],
        "nominal": {
            "constants": dict(ARM),
            "disturbance_scale": 1.0,
            "lag": _middle(knobs.get("actuator_lag", 0.0)),
        },
    }


def run_one(task) -> dict:
    """One trajectory in the independent loop: (set, x0, world, fixed knobs, noise) ->
    status, settling time, effort."""
    d, x0, world, fixed, noise = task
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    import reference_baselines as rb
    import reference_rig as rr
    import reference_scenarios as rs

    d = d | {"x0": [float(v) for v in x0]}
    rig = fixed["delay"] or np.any(np.asarray(fixed["quantization"]) != 0) or world["lag"] > 0
    constants, a = world["constants"], world["disturbance_scale"]
    scenario = {
        "u_max": fixed["u_max"],
        "control_period": fixed["control_period"],
        "disturbance_scale": a,
    }
    rig_knobs = {
        "delay": fixed["delay"],
        "quantization": fixed["quantization"],
        "actuator_lag": world["lag"],
    }
    baseline = d["controller"] in ("pid", "adrc", "sta")
    if baseline and rig:
        out = rr.simulate_baseline(
            d,
            T1,
            DT,
            fixed["control_period"],
            u_max=fixed["u_max"],
            noise=noise,
            constants=constants,
            disturbance_scale=a,
            **rig_knobs,
        )
    elif baseline:
        out = rb.simulate(
            d,
            T1,
            DT,
            u_max=fixed["u_max"],
            control_period=fixed["control_period"],
            noise=noise,
            constants=constants,
            disturbance_scale=a,
        )
    elif rig:
        out = rr.simulate_rig(d, constants, scenario | rig_knobs, T1, DT, noise=noise)
    else:
        out = rs.simulate_scenario(d, constants, scenario, T1, DT, noise=noise)
    status, settling = rs.settling(out, T1)
    effort = np.asarray(out["effort"])
    return {
        "status": status,
        "settling_time": settling,
        "effort": float(effort[-1]) if effort.size else None,
    }


def _indexed(item):
    """(index, record) of one task, so that results arriving out of order keep their place."""
    i, task = item
    return i, run_one(task)


def summary(records: list) -> dict:
    """Counts by status, worst / p95 / median settling time and median effort of the settled."""
    done = [r for r in records if r["status"] == "settled"]
    times = np.array([r["settling_time"] for r in done])
    efforts = np.array([r["effort"] for r in done])
    stat = lambda f, a: float(f(a)) if a.size else None  # noqa: E731
    return {
        "count": len(records),
        "settled": len(done),
        "not_settled": sum(r["status"] == "not_settled" for r in records),
        "diverged": sum(r["status"] == "diverged" for r in records),
        "worst_settling_time": stat(np.max, times),
        "p95_settling_time": stat(lambda a: np.percentile(a, 95), times),
        "median_settling_time": stat(np.median, times),
        "median_effort": stat(np.median, efforts),
    }


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("sets", nargs="+", metavar="SET")
    ap.add_argument("--scenario", default="robust-arm")
    ap.add_argument("--n", type=int, default=64, help="initial states (default 64)")
    ap.add_argument("--seed", type=int, default=424242)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--conditions", default="nominal,scenario")
    ap.add_argument("--json", default="benchmarks/results/bench_verify_independent.json")
    args = ap.parse_args()
    knobs = scenario_knobs(args.scenario)
    drawn = worlds(knobs, args.n, args.seed)
    conditions = args.conditions.split(",")
    sets = {name: load_set(name) for name in args.sets}
    tasks, keys = [], []
    for name, d in sets.items():
        for cond in conditions:
            for i in range(args.n):
                world = drawn["nominal"] if cond == "nominal" else drawn["scenario"][i]
                tasks.append((d, drawn["x0"][i], world, drawn["fixed"], drawn["noise"][i]))
                keys.append((name, cond))
    started = time.perf_counter()
    print(f"{len(tasks)} trajectories ({len(sets)} sets x {conditions} x {args.n} states)")
    records = [None] * len(tasks)
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        done = pool.imap_unordered(_indexed, enumerate(tasks), chunksize=1)
        for count, (i, record) in enumerate(done, 1):
            records[i] = record
            if count % max(1, len(tasks) // 10) == 0 or count == len(tasks):
                took = time.perf_counter() - started
                print(f"  {count}/{len(tasks)} in {took:.0f} s", flush=True)
    seconds = time.perf_counter() - started
    rows, out, failed = [], {}, []
    for name in sets:
        for cond in conditions:
            s = summary([r for r, k in zip(records, keys) if k == (name, cond)])
            out.setdefault(name, {})[cond] = s
            failed += [f"{name} ({cond})"] * (s["settled"] == 0)
            fmt = lambda v, f=".3f": "-" if v is None else format(v, f)  # noqa: E731
            rows.append(
                [
                    name,
                    cond,
                    f"{s['settled']}/{s['count']}",
                    s["not_settled"],
                    s["diverged"],
                    fmt(s["worst_settling_time"]),
                    fmt(s["p95_settling_time"]),
                    fmt(s["median_settling_time"]),
                    fmt(s["median_effort"], ".1f"),
                ]
            )
    print(
        table(
            rows, ["set", "condition", "settled", "not", "div", "worst", "p95", "median", "effort"]
        )
    )
    load = os.getloadavg()
    print(
        f"{len(tasks)} trajectories in {seconds:.0f} s on {args.jobs} processes (load average "
        f"{load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}); scenario {args.scenario}, seed {args.seed}"
    )
    write_json(
        args.json,
        {
            "benchmark": "verify_independent",
            "scenario": args.scenario,
            "states": args.n,
            "seed": args.seed,
            "t1": T1,
            "dt": DT,
            "seconds": round(seconds, 1),
            "load_average": [round(v, 2) for v in load],
            "results": out,
        },
    )
    if failed:
        print(f"settles none of its states: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
