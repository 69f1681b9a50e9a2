"""Monte-Carlo over initial states: is the settling time bounded independently of x0?

:func:`montecarlo` samples initial states (:mod:`fxt_jax.analysis.initial_states`), runs
them through the sharded batch driver (:mod:`fxt_jax.analysis.batch`) and summarises them
(:mod:`fxt_jax.analysis.verdict`); :func:`fxt_jax.report.writers.write_montecarlo` writes the
files ``fxt montecarlo`` writes, so a library user gets the same ones.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from fxt_jax.analysis.batch import BatchResult, run_batch
from fxt_jax.analysis.initial_states import Sampling, check_below_blowup, sample_initial_states
from fxt_jax.analysis.initial_states import check_request as check_sampling
from fxt_jax.analysis.verdict import statistics, verdict
from fxt_jax.errors import finite_number, require, whole_number
from fxt_jax.model.theory import bound_summary
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim.choice import choose
from fxt_jax.sim.engine import plan_for
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import ANALYSIS_OPTIONS, SimOptions
from fxt_jax.sim.scenario import ScenarioSpec, batch_inputs


def with_perturbation(
    scenario: ScenarioSpec | None, spreads: dict | None, params
) -> ScenarioSpec | None:
    """``scenario`` plus ``--perturb``'s shorthand: each named constant times U(1 - s, 1 + s),
    named as perturbed (``robust-arm perturbed (m=0.2)``)."""
    if not spreads:
        return scenario
    knobs = dict(scenario.knobs) if scenario else {}
    for key, spread in spreads.items():
        require(
            key in params.plant_constants,
            "perturb",
            key,
            f"unknown constant; the plant has {', '.join(params.plant_constants)}",
        )
        s = finite_number(f"perturb.{key}", spread)
        require(0 <= s < 1, f"perturb.{key}", s, "spread must be in [0, 1)")
        knobs[key] = {"scale": [1 - s, 1 + s]}
    # the world is no longer the named scenario: say so wherever the name is shown
    shorthand = ",".join(f"{k}={v:g}" for k, v in spreads.items())
    name = f"{scenario.name} perturbed ({shorthand})" if scenario else f"perturbed ({shorthand})"
    return ScenarioSpec(name, knobs)


def check_request(
    params,
    sampling: Sampling,
    count: int,
    seed: int,
    n_bins: int = 8,
    scenario=None,
    options: SimOptions = ANALYSIS_OPTIONS,
) -> None:
    """Refuse a bad Monte-Carlo request before any work (the CLI calls it before touching
    its output folder): sample count and seed, bins, a region below the blow-up level, the
    scenario's knobs and ranges."""
    whole_number("n_bins", n_bins, 1)
    check_sampling(sampling, params.n, count, seed)
    check_below_blowup(sampling, options.blowup)
    if scenario is not None:
        scenario.check(get_plant(params.plant), options.dt)
        plan_for(options, scenario)


def knob_breakdown(draws: dict, status) -> dict:
    """Which scenario factor predicts failure: for each drawn knob, the failure rate (not
    settled) in each quarter of its range of draws, and its correlation with failure."""
    failed = (np.asarray(status) != Status.SETTLED).astype(np.float64)
    out = {}
    for knob, values in draws.items():
        values = np.asarray(values, np.float64)
        edges = np.quantile(values, [0, 0.25, 0.5, 0.75, 1.0])
        which = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, 3)
        bins = [
            {
                "lo": float(edges[b]),
                "hi": float(edges[b + 1]),
                "count": int(np.sum(which == b)),
                "failed": int(np.sum(failed[which == b])),
            }
            for b in range(4)
        ]
        spread = np.std(values) * np.std(failed)
        corr = (
            float(np.mean((values - values.mean()) * (failed - failed.mean())) / spread)
            if spread > 0
            else 0.0
        )
        out[knob] = {"quarters": bins, "correlation_with_failure": corr}
    return out


def step_counts(steps: dict) -> dict:
    """Accepted and rejected steps per sample (adaptive steps): mean, median, p99, max."""
    return {
        kind: {
            "mean": float(np.mean(v)),
            "median": float(np.median(v)),
            "p99": float(np.percentile(v, 99)),
            "max": int(np.max(v)),
            "total": int(np.sum(v)),
        }
        for kind, v in ((k, np.asarray(v)) for k, v in steps.items())
    }


class ControllerRun(NamedTuple):
    """One controller's share of a Monte-Carlo run.

    Attributes:
      result: the per-sample metrics (:class:`~fxt_jax.analysis.batch.BatchResult`).
      summary: what ``summary.json`` reports for it: counts, settled-only distributions,
        the verdict on the fixed-time claim (``summary["verdict"]["text"]``), failure by
        scenario knob, devices, seconds and throughput.
    """

    result: BatchResult
    summary: dict


@dataclasses.dataclass(frozen=True)
class MonteCarlo:
    """What :func:`montecarlo` returns.

    Attributes:
      x0: the initial states, shape (N, n).
      runs: {controller label: :class:`ControllerRun`}, the parameter set's own controller
        first (then ``finite-time`` with ``compare_finite_time``).
      theory: Theorem 1's bound T (None when it gives none) and the failing conditions.
      sampling: how the states were drawn, with the simulation options.
      scenario: the world's knobs (None for the nominal one).
      draws: each random scenario knob's per-sample values.
    """

    x0: np.ndarray
    runs: dict
    theory: dict
    sampling: dict
    scenario: dict | None
    draws: dict

    @property
    def controllers(self) -> list:
        return list(self.runs)

    def to_dict(self) -> dict:
        """The JSON summary (``summary.json``): everything but the per-sample arrays."""
        return {
            "sampling": self.sampling,
            "controller": self.controllers[0],
            "theory": self.theory,
            "scenario": self.scenario,
            **{label: run.summary for label, run in self.runs.items()},
        }


def montecarlo(
    params,
    sampling: Sampling = Sampling(),
    *,
    count: int = 1000,
    seed: int = 0,
    options: SimOptions = ANALYSIS_OPTIONS,
    compare_finite_time: bool = False,
    chunk: int = 4096,
    devices=None,
    scenario: ScenarioSpec | None = None,
    perturb: dict | None = None,
    n_bins: int = 8,
    progress=None,
) -> MonteCarlo:
    """Sample initial states (and a scenario draw per sample), run them, and summarise (the
    ``fxt montecarlo`` library call).

    Args:
      params: the ParamSet (its x0 is replaced by each sample).
      sampling: how initial states are drawn; ``count`` of them for box/ball, from ``seed``.
      options: horizon, step, band, integrator and dtype of every trajectory.
      compare_finite_time: also run the Section 4 finite-time controller on the same samples.
      scenario: the world (docs/scenarios.md); one draw per sample from ``seed``.
      perturb: {plant constant: spread s}: shorthand for scale knobs U(1 - s, 1 + s).
      n_bins: ||x0|| bins of the verdict.

    Returns:
      :class:`MonteCarlo`.
    """
    spec = with_perturbation(scenario, perturb, params)
    check_request(params, sampling, count, seed, n_bins, spec, options)
    x0s = sample_initial_states(sampling, params.n, count, seed)
    kw, draws = batch_inputs(spec, params, len(x0s), seed, options.resolved_dtype)
    controllers = {params.controller: params}
    if compare_finite_time and params.controller == "fixed-time":
        controllers["finite-time"] = params.replace(controller="finite-time")
    runs = {}
    chosen = choose(options, spec, batch=True, samples=len(x0s))
    for label, p in controllers.items():
        if progress:
            progress(
                f"{label}: {len(x0s)} initial states, {options.t1:g} s"
                + (f", scenario {spec.name}" if spec else "")
                + f"; {chosen.describe()}"
            )
        res = run_batch(p, x0s, options, chunk=chunk, devices=devices, progress=progress, **kw)
        summary = statistics(res.summary, label)
        summary["verdict"] = verdict(x0s, res.summary, n_bins)
        if draws:
            summary["failure_by_knob"] = knob_breakdown(draws, res.summary.status)
        summary["devices"] = list(res.devices)
        summary["seconds"] = res.seconds
        summary["integrator"] = res.integrator
        if res.steps is not None:
            summary["steps"] = step_counts(res.steps)
            summary["trajectory_steps_per_second"] = res.steps_simulated / res.seconds
        else:
            summary["trajectory_steps_per_second"] = len(x0s) * res.n_steps / res.seconds
        runs[label] = ControllerRun(res, summary)
    return MonteCarlo(
        x0=x0s,
        runs=runs,
        theory=bound_summary(params),
        sampling=dataclasses.asdict(sampling)
        | {"count": len(x0s), "seed": seed}
        | options.as_dict(),
        scenario=spec.as_dict() if spec else None,
        draws=draws,
    )
