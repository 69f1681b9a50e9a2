"""Several parameter sets on the same held-out initial states (and scenario draws).

The fair comparison: every set meets exactly the same states and the same draws, and is
judged by the same exact metrics (``fxt compare``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fxt_jax.analysis.batch import run_batch
from fxt_jax.analysis.initial_states import Sampling, check_below_blowup, sample_initial_states
from fxt_jax.analysis.statistics import settled_statistics
from fxt_jax.analysis.verdict import verdict
from fxt_jax.errors import InputError
from fxt_jax.sim.choice import choose
from fxt_jax.sim.options import ANALYSIS_OPTIONS, SimOptions
from fxt_jax.sim.scenario import batch_inputs

ROW_KEYS = (
    "settled",
    "diverged",
    "worst_settling_time",
    "median_settling_time",
    "p95_settling_time",
    "median_effort",
    "max_peak_u",
    "all_settled_radius",
)


@dataclasses.dataclass(frozen=True)
class Comparison:
    """What :func:`compare` returns.

    Attributes:
      rows: {label: the set's :class:`~fxt_jax.analysis.statistics.Statistics` as a dict,
        plus ``all_settled_radius``, the largest ||x0|| below which every sample settled
        (None when no sample settled inside the first failure)}.
      x0: the shared initial states, shape (N, n).
      results: {label: :class:`~fxt_jax.analysis.batch.BatchResult`}.
      scenario: the world's knobs (None for the nominal one).
      sampling: how the states were drawn, with the simulation options.
    """

    rows: dict
    x0: np.ndarray
    results: dict
    scenario: dict | None
    sampling: dict

    def to_dict(self) -> dict:
        """JSON-ready (``compare.json``): the rows, the scenario and the sampling."""
        return {"rows": self.rows, "scenario": self.scenario, "sampling": self.sampling}


def compare(
    sets: dict,
    sampling: Sampling = Sampling("box", 3.0),
    *,
    count: int = 400,
    seed: int = 10_000,
    options: SimOptions = ANALYSIS_OPTIONS,
    scenario=None,
    progress=None,
    x0s=None,
) -> Comparison:
    """Every ``{label: ParamSet}`` on the same states and draws (the ``fxt compare`` call).

    The sets must be of one plant (InputError naming the first that is not); they may be of
    any controller kinds. ``x0s`` (shape (count, n)) replaces the sampled states.
    """
    first_label, first = next(iter(sets.items()))
    for label, p in sets.items():
        if p.plant != first.plant:
            raise InputError(
                "SET",
                label,
                f"is for plant {p.plant!r}, {first_label} for {first.plant!r}: "
                "compare sets of one plant",
            )
    given = x0s is not None
    if not given:
        check_below_blowup(sampling, options.blowup)
        x0s = sample_initial_states(sampling, first.n, count, seed)
    else:
        x0s = np.asarray(x0s, dtype=np.float64)
    rows, results = {}, {}
    for label, p in sets.items():
        kw, _ = batch_inputs(scenario, p, len(x0s), seed, options.resolved_dtype)
        if progress:
            chosen = choose(options, scenario, batch=True, samples=len(x0s))
            progress(f"{label}: {len(x0s)} states; {chosen.describe()}")
        res = results[label] = run_batch(p, x0s, options, **kw)
        rows[label] = settled_statistics(res.summary).to_dict() | {
            "all_settled_radius": verdict(x0s, res.summary)["all_settled_radius"],
            "integrator": res.integrator,
        }
    return Comparison(
        rows=rows,
        x0=x0s,
        results=results,
        scenario=None if scenario is None else scenario.as_dict(),
        sampling={
            "kind": "given" if given else sampling.kind,
            "r1": sampling.r1,
            "count": len(x0s),
            "seed": seed,
        }
        | options.as_dict(),
    )
