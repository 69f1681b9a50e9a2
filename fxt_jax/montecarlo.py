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
from fxt_jax.errors import InputError, finite_number, require, whole_number
from fxt_jax.metrics import Status
from fxt_jax.options import SimOptions
from fxt_jax.outputs import staged_output, write_json
from fxt_jax.sampling import Sampling, sample_initial_states
from fxt_jax.verdict import statistics, verdict


def draw_plant_factors(spreads: dict | None, count: int, seed: int, params) -> dict | None:
    """Per-sample factors uniform in [1 - s, 1 + s] for each plant constant named in ``spreads``.

    Drawn from their own stream (``default_rng([seed, 1])``), so adding a robustness axis does
    not change the initial states.
    """
    if not spreads:
        return None
    rng = np.random.default_rng([seed, 1])
    factors = {}
    for key, spread in spreads.items():
        if key not in params.plant_constants:
            raise InputError(
                "perturb",
                key,
                f"unknown constant; the plant has {', '.join(params.plant_constants)}",
            )
        s = finite_number(f"perturb.{key}", spread)
        require(0 <= s < 1, f"perturb.{key}", s, "spread must be in [0, 1)")
        factors[key] = rng.uniform(1 - s, 1 + s, count)
    return factors


def check_request(
    params, sampling: Sampling, count: int, seed: int, n_bins: int = 8, perturb=None
) -> None:
    """Refuse a bad Monte-Carlo request before any work (the CLI calls it before touching
    its output folder): sample count and seed, bins, perturbed constants and spreads."""
    from fxt_jax.sampling import MAX_SAMPLES

    whole_number("n_bins", n_bins, 1)
    whole_number("seed", seed, 0)
    if sampling.kind in ("box", "ball"):
        whole_number("count", count, 1)
    total = sampling.count(params.n, count)
    require(
        total is None or total <= MAX_SAMPLES,
        "count",
        total,
        f"at most {MAX_SAMPLES:.0e} initial states per run",
    )
    draw_plant_factors(perturb, 1, 0, params)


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
    perturb: dict | None = None,
    n_bins: int = 8,
    progress=None,
) -> dict:
    """Sample initial states, run them, and summarise (the ``fxt montecarlo`` library call).

    Args:
      params: the ParamSet (its x0 is replaced by each sample).
      sampling: how initial states are drawn; ``count`` of them for box/ball, from ``seed``.
      options: horizon, step, band, integrator and dtype of every trajectory.
      compare_finite_time: also run the Section 4 finite-time controller on the same samples.
      perturb: {plant constant: spread s}: per-sample factors uniform in [1 - s, 1 + s].
      n_bins: ||x0|| bins of the verdict.

    Returns:
      {"x0": (N, n), "<controller>": {"results": per-sample arrays, "summary": counts,
       statistics, verdict, devices, throughput} for each controller run, "theory",
       "sampling", "plant_factors"}.
    """
    from fxt_jax.theory import theorem1

    check_request(params, sampling, count, seed, n_bins, perturb)
    x0s = sample_initial_states(sampling, params.n, count, seed)
    factors = draw_plant_factors(perturb, len(x0s), seed, params)
    runs = {params.controller: params}
    if compare_finite_time and params.controller != "finite-time":
        runs["finite-time"] = params.replace(controller="finite-time")
    out = {"x0": x0s, "controllers": list(runs)}
    for label, p in runs.items():
        if progress:
            progress(f"{label}: {len(x0s)} initial states, {options.t1:g} s at dt = {options.dt:g}")
        res = run_batch(
            p, x0s, options, chunk=chunk, devices=devices, plant_factors=factors, progress=progress
        )
        summary = statistics(res)
        summary["verdict"] = verdict(x0s, res, n_bins)
        summary["devices"] = res["devices"]
        summary["seconds"] = res["seconds"]
        summary["trajectory_steps_per_second"] = len(x0s) * res["n_steps"] / res["seconds"]
        out[label] = {"results": res, "summary": summary}
    bound = theorem1(params)
    out["theory"] = {"T": bound.T, "failing": [c.name for c in bound.conditions if not c.holds]}
    out["sampling"] = (
        dataclasses.asdict(sampling) | {"count": len(x0s), "seed": seed} | options.as_dict()
    )
    out["perturb"] = dict(perturb or {})
    out["plant_factors"] = factors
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
    for key, val in (out.get("plant_factors") or {}).items():
        arrays[f"factor_{key}"] = val
    return arrays


def summary_record(out: dict) -> dict:
    """The JSON summary of a :func:`montecarlo` result (``summary.json``)."""
    labels = out["controllers"]
    return {
        "sampling": out["sampling"],
        "controller": labels[0],
        "theory": out["theory"],
        "perturb": out["perturb"],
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
        if n == 2:
            per_axis = out["sampling"]["per_axis"] if out["sampling"]["kind"] == "grid" else 0
            figures["region.png"] = lambda: plotting.region_figure(out["x0"], runs, t1, per_axis)
        written += plotting.save_all(figures, tmp)
    return written
