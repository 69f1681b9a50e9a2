"""Several parameter sets on the same held-out initial states (and scenario draws).

The fair comparison: every set meets exactly the same states and the same draws, and is
judged by the same exact metrics (``fxt compare``).
"""

from __future__ import annotations

import numpy as np

from fxt_jax.batch import run_batch
from fxt_jax.metrics import Status
from fxt_jax.options import SimOptions
from fxt_jax.sampling import Sampling, sample_initial_states
from fxt_jax.scenario import batch_inputs
from fxt_jax.verdict import verdict


def _row(res, x0s) -> dict:
    st, settled = res["settling_time"], res["status"] == Status.SETTLED
    pick = lambda f: float(f(st[settled])) if settled.any() else None  # noqa: E731
    return {
        "count": int(st.size),
        "settled": int(settled.sum()),
        "diverged": int(np.sum(res["status"] == Status.DIVERGED)),
        "worst_settling_time": pick(np.max),
        "median_settling_time": pick(np.median),
        "p95_settling_time": pick(lambda a: np.percentile(a, 95)),
        "median_effort": float(np.median(res["effort"][settled])) if settled.any() else None,
        "max_peak_u": float(np.max(res["peak_u"][settled])) if settled.any() else None,
        "all_settled_radius": verdict(x0s, res)["all_settled_radius"],
    }


def compare(
    sets: dict,
    sampling: Sampling = Sampling("box", 3.0),
    *,
    count: int = 400,
    seed: int = 10_000,
    options: SimOptions = SimOptions(t1=10.0),
    scenario=None,
    progress=None,
) -> dict:
    """{label: metrics row} for each ``{label: ParamSet}`` on the same states and draws, plus
    ``x0`` and the per-set ``results`` (for the figure)."""
    first = next(iter(sets.values()))
    x0s = sample_initial_states(sampling, first.n, count, seed)
    rows, results = {}, {}
    for label, p in sets.items():
        if p.n != first.n:
            raise ValueError(f"{label}: order {p.n}, the first set has {first.n}")
        kw, _ = batch_inputs(scenario, p, len(x0s), seed, options.resolved_dtype)
        if progress:
            progress(f"{label}: {len(x0s)} states")
        results[label] = run_batch(p, x0s, options, **kw)
        rows[label] = _row(results[label], x0s)
    return {
        "rows": rows,
        "x0": x0s,
        "results": results,
        "scenario": None if scenario is None else scenario.as_dict(),
        "sampling": {"kind": sampling.kind, "r1": sampling.r1, "count": len(x0s), "seed": seed}
        | options.as_dict(),
    }
