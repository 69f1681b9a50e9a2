"""Random search against the gradient tuner, at the same simulated trajectory-seconds.

    python benchmarks/random_search.py [--tuned FILE] [--json out/bench_random_search.json]

The tuner's budget is steps x batch x t1 trajectory-seconds of forward simulation (its
backward pass comes on top and is not counted, which favours random search). Random search
spends the same trajectory-seconds on candidates drawn log-uniformly over the same space
(psi, ell, delta in [1e-3, 10] x start, b uniform in (-1/n, 0); observer damping following
delta as in the tuner's run, ``tuning.space.assign``), each scored on a fresh
batch from the same box with the same horizon and step by the exact objective
(worst settling time of the batch, diverged = 2 t1, plus effort weight x median effort),
vmapped over candidates. The best candidate and the tuned set are then measured on the
same held-out initial states (10 s at dt = 1e-3, exact metrics).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import TUNED_PRESET, table, write_json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fxt_jax import load_json, presets  # noqa: E402
from fxt_jax.analysis.batch import run_batch  # noqa: E402
from fxt_jax.sim.metrics import Status  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402
from fxt_jax.analysis.initial_states import Sampling, sample_initial_states  # noqa: E402
from fxt_jax.sim.engine import rollout  # noqa: E402
from tuning.space import assign  # noqa: E402
from tuning.tuner import exact_metrics  # noqa: E402


def candidate(params, c, keep_damping_ratio):
    """The parameter set of candidate c = (psi, ell, b, delta_1..delta_n), in the tuner's space
    (observer damping following delta when the tuner's run did so)."""
    return assign(params, {"psi": c[0], "ell": c[1], "b": c[2], "delta": c[3:]}, keep_damping_ratio)


def score(params, cands, x0s, t1, dt, w, keep_damping_ratio):
    """Exact objective of each candidate (K,) on its batch x0s (K, B, n), vmapped."""
    options = SimOptions(t1=t1, dt=dt)

    def one(c, batch):
        p = candidate(params, c, keep_damping_ratio)
        s = jax.vmap(lambda x0: rollout(p.replace(x0=x0), options).summary)(batch)
        settle = jnp.where(s.status == int(Status.DIVERGED), 2 * t1, s.settling_time)
        effort = jnp.nanmedian(jnp.where(s.status == int(Status.SETTLED), s.effort, jnp.nan))
        return jnp.max(settle) + w * jnp.nan_to_num(effort, nan=1e6)

    return jax.jit(jax.vmap(one))(cands, x0s)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--tuned",
        default=TUNED_PRESET,
        help="a parameter set written by fxt tune (default: the tuned-case1 preset)",
    )
    ap.add_argument("--json", default="out/bench_random_search.json")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    tuned, raw = load_json(args.tuned)
    prov = raw["provenance"]
    cfg = prov["config"]
    kind, origin = prov["start"].split(maxsplit=1)
    start = presets.get(origin) if kind == "preset" else load_json(origin)[0]
    obj = cfg["objective"]
    sim = obj.get("sim", obj)  # the training horizon and step (top-level in older files)
    t1, dt, w, batch = sim["t1"], sim["dt"], obj["effort_weight"], cfg["n"]
    keep = bool(cfg.get("keep_damping_ratio", False))
    budget = prov["steps_run"] * batch * t1  # trajectory-seconds the tuner simulated forward
    k = max(1, int(budget // (batch * t1)))
    rng = np.random.default_rng(args.seed)
    n = start.n
    base = np.array([float(start.psi), float(start.ell)] + list(np.asarray(start.delta)))
    logs = rng.uniform(np.log(1e-3), np.log(10.0), size=(k, 2 + n)) + np.log(base)
    cands = np.concatenate(
        [np.exp(logs[:, :2]), rng.uniform(-1 / n, 0, (k, 1)) * 0.999, np.exp(logs[:, 2:])], axis=1
    )
    sampling = Sampling(**cfg["sampling"])
    x0s = np.stack(
        [sample_initial_states(sampling, n, batch, args.seed * 100_000 + i) for i in range(k)]
    )
    t = time.perf_counter()
    scores = np.concatenate(
        [
            np.asarray(
                score(
                    start,
                    jnp.asarray(cands[i : i + 16]),
                    jnp.asarray(x0s[i : i + 16]),
                    t1,
                    dt,
                    w,
                    keep,
                )
            )
            for i in range(0, k, 16)
        ]
    )
    seconds = time.perf_counter() - t
    best = cands[int(np.argmin(scores))]
    best_p = jax.tree_util.tree_map(
        lambda v: np.asarray(v, np.float64), candidate(start, jnp.asarray(best), keep)
    )
    holdout = sample_initial_states(sampling, n, prov["holdout"]["count"], prov["holdout"]["seed"])
    rows, record = [], {}
    for label, p in (("start", start), ("random search best", best_p), ("gradient tuner", tuned)):
        m = exact_metrics(
            run_batch(p, holdout, SimOptions(t1=prov["holdout"]["t1"], dt=prov["holdout"]["dt"]))
        )
        record[label] = m
        rows.append(
            [
                label,
                f"{m['settled']}/{m['count']}",
                m["worst_settling_time"],
                m["median_settling_time"],
                None if m["median_effort"] is None else round(m["median_effort"], 1),
            ]
        )
    print(
        f"budget: {budget:g} trajectory-seconds = {k} random candidates x {batch} states x "
        f"{t1:g} s ({seconds:.1f} s)"
    )
    print(
        table(
            rows,
            ["parameters", "settled", "worst settling [s]", "median settling [s]", "median effort"],
        )
    )
    write_json(
        args.json,
        {
            "benchmark": "random_search",
            "budget_trajectory_seconds": budget,
            "candidates": k,
            "random_search_seconds": seconds,
            "best_candidate": best.tolist(),
            "holdout": record,
            "tuned_file": args.tuned,
            "tuned_config": json.loads(json.dumps(cfg)),
        },
    )


if __name__ == "__main__":
    main()
