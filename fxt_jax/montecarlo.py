"""Monte-Carlo over initial states: is the settling time bounded independently of x0?

:func:`montecarlo` samples initial states (:mod:`fxt_jax.sampling`), runs them through the
sharded batch driver (:mod:`fxt_jax.batch`) and summarises them (:mod:`fxt_jax.verdict`);
:func:`write_montecarlo` writes the files ``fxt montecarlo`` writes, so a library user gets
the same ones.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from fxt_jax.batch import run_batch
from fxt_jax.diagnostics import component_names
from fxt_jax.errors import finite_number, require, whole_number
from fxt_jax.metrics import Status
from fxt_jax.options import SimOptions
from fxt_jax.outputs import staged_output, write_json
from fxt_jax.plant import get_plant
from fxt_jax.sampling import Sampling, sample_initial_states
from fxt_jax.scenario import ScenarioSpec, batch_inputs
from fxt_jax.simulation import plan_for
from fxt_jax.verdict import statistics, verdict


def with_perturbation(
    scenario: ScenarioSpec | None, spreads: dict | None, params
) -> ScenarioSpec | None:
    """``scenario`` plus ``--perturb``'s shorthand: each named constant times U(1 - s, 1 + s)."""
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
    return ScenarioSpec(scenario.name if scenario else "perturb", knobs)


def check_request(
    params,
    sampling: Sampling,
    count: int,
    seed: int,
    n_bins: int = 8,
    scenario=None,
    options: SimOptions = SimOptions(t1=10.0),
) -> None:
    """Refuse a bad Monte-Carlo request before any work (the CLI calls it before touching
    its output folder): sample count and seed, bins, the scenario's knobs and ranges."""
    from fxt_jax.sampling import check_request as check_sampling

    whole_number("n_bins", n_bins, 1)
    check_sampling(sampling, params.n, count, seed)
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


def montecarlo(
    params,
    sampling: Sampling = Sampling(),
    *,
    count: int = 1000,
    seed: int = 0,
    options: SimOptions = SimOptions(t1=10.0),
    compare_finite_time: bool = False,
    chunk: int = 4096,
    devices=None,
    scenario: ScenarioSpec | None = None,
    perturb: dict | None = None,
    n_bins: int = 8,
    progress=None,
) -> dict:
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
      {"x0": (N, n), "<controller>": {"results": per-sample arrays, "summary": counts,
       statistics, verdict, failure by knob, devices, throughput} for each controller run,
       "theory", "sampling", "scenario", "draws" (each random knob's per-sample values)}.
    """
    from fxt_jax.theory import theorem1

    spec = with_perturbation(scenario, perturb, params)
    check_request(params, sampling, count, seed, n_bins, spec, options)
    x0s = sample_initial_states(sampling, params.n, count, seed)
    kw, draws = batch_inputs(spec, params, len(x0s), seed, options.resolved_dtype)
    runs = {params.controller: params}
    if compare_finite_time and params.controller != "finite-time":
        runs["finite-time"] = params.replace(controller="finite-time")
    out = {"x0": x0s, "controllers": list(runs)}
    for label, p in runs.items():
        if progress:
            progress(
                f"{label}: {len(x0s)} initial states, {options.t1:g} s at dt = {options.dt:g}"
                + (f", scenario {spec.name}" if spec else "")
            )
        res = run_batch(p, x0s, options, chunk=chunk, devices=devices, progress=progress, **kw)
        summary = statistics(res)
        summary["verdict"] = verdict(x0s, res, n_bins)
        if draws:
            summary["failure_by_knob"] = knob_breakdown(draws, res["status"])
        summary["devices"] = res["devices"]
        summary["seconds"] = res["seconds"]
        summary["trajectory_steps_per_second"] = len(x0s) * res["n_steps"] / res["seconds"]
        out[label] = {"results": res, "summary": summary}
    bound = theorem1(params)
    out["theory"] = {"T": bound.T, "failing": [c.name for c in bound.conditions if not c.holds]}
    out["sampling"] = (
        dataclasses.asdict(sampling) | {"count": len(x0s), "seed": seed} | options.as_dict()
    )
    out["scenario"] = spec.as_dict() if spec else None
    out["draws"] = draws
    return out


def sample_arrays(out: dict, n: int) -> dict:
    """The per-sample arrays of a :func:`montecarlo` result as ``samples.npz`` holds them
    (statuses and runaway components as strings; the second controller prefixed)."""
    labels = out["controllers"]
    names = component_names(n)
    arrays = {"x0": out["x0"]}
    for label in labels:
        res, prefix = out[label]["results"], "" if label == labels[0] else "finite_time_"
        arrays[prefix + "status"] = np.array([Status(int(k)).label for k in res["status"]])
        for key in ("settling_time", "effort", "peak_u", "t_fail", "final_abs", "tail_max"):
            arrays[prefix + key] = res[key]
        arrays[prefix + "runaway"] = np.array([names[k] if k >= 0 else "" for k in res["runaway"]])
    for key, val in (out.get("draws") or {}).items():
        arrays[f"knob_{key}"] = val
    return arrays


def summary_record(out: dict) -> dict:
    """The JSON summary of a :func:`montecarlo` result (``summary.json``)."""
    labels = out["controllers"]
    return {
        "sampling": out["sampling"],
        "controller": labels[0],
        "theory": out["theory"],
        "scenario": out["scenario"],
        **{label: out[label]["summary"] for label in labels},
    }


def write_montecarlo(out_dir, out: dict, *, force: bool = False) -> list:
    """Write samples.npz, summary.json, settling_vs_norm.png and (n = 2) region.png.

    Data first, figures after: a figure that cannot be drawn is a warning and the data files
    are still written. The folder appears whole (``outputs.staged_output``). Returns the names
    of the files written.
    """
    from fxt_jax import plotting

    n = out["x0"].shape[1]
    runs = {label: out[label]["results"] for label in out["controllers"]}
    t1 = out["sampling"]["t1"]
    written = ["samples.npz", "summary.json"]
    with staged_output(out_dir, force=force) as tmp:
        np.savez_compressed(os.path.join(tmp, "samples.npz"), **sample_arrays(out, n))
        write_json(os.path.join(tmp, "summary.json"), summary_record(out))
        figures = {
            "settling_vs_norm.png": lambda: plotting.settling_vs_norm_figure(
                out["x0"], runs, t1, out["theory"]["T"]
            )
        }
        if n >= 2:  # n > 2: the projection on (x_1, x_2), labelled
            per_axis = out["sampling"]["per_axis"] if out["sampling"]["kind"] == "grid" else 0
            figures["region.png"] = lambda: plotting.region_figure(out["x0"], runs, t1, per_axis)
        first = out[out["controllers"][0]]["summary"]
        if first.get("failure_by_knob"):
            figures["failure_by_knob.png"] = lambda: plotting.knob_figure(
                first["failure_by_knob"], out["controllers"][0]
            )
        written += plotting.save_all(figures, tmp)
    return written
