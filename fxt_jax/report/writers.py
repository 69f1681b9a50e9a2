"""The files each command writes: data first, figures after, into folders that appear whole.

Library calls, so a user of the library gets the same files as the command line:
:func:`write_simulation` (``fxt simulate``) and :func:`write_montecarlo` (``fxt montecarlo``).
"""

from __future__ import annotations

import os

import numpy as np

from fxt_jax.io.files import save_all, staged_output, write_json
from fxt_jax.sim.diagnostics import component_names
from fxt_jax.sim.metrics import Status


def write_simulation(
    out_dir, trajectory, record: dict, title: str = "", *, force: bool = False
) -> list:
    """The files of ``fxt simulate``: trajectory.npz, metrics.json, trajectory.png.

    ``record`` is the JSON payload (metrics, options, parameters). Data first, the figure
    after (a figure failure is a warning). Returns the names written.
    """
    from fxt_jax.report import figures

    eps = record.get("options", {}).get("eps", 0.02)
    with staged_output(out_dir, force=force) as tmp:
        arrays = {k: np.asarray(v) for k, v in trajectory.arrays().items()}
        np.savez_compressed(os.path.join(tmp, "trajectory.npz"), **arrays)
        write_json(os.path.join(tmp, "metrics.json"), record)
        drawings = {"trajectory.png": lambda: figures.trajectory_figure(trajectory, title, eps)}
        return ["trajectory.npz", "metrics.json", *save_all(drawings, tmp)]


def sample_arrays(out, n: int) -> dict:
    """The per-sample arrays of a :class:`~fxt_jax.analysis.montecarlo.MonteCarlo` as
    ``samples.npz`` holds them (statuses and runaway components as strings; the second
    controller's prefixed ``finite_time_``)."""
    arrays = {"x0": out.x0}
    for i, (label, run) in enumerate(out.runs.items()):
        s, prefix = run.result.summary, "" if i == 0 else "finite_time_"
        names = component_names(n, label)
        arrays[prefix + "status"] = np.array([Status(int(k)).label for k in s.status])
        for key in ("settling_time", "effort", "peak_u", "t_fail", "final_abs", "tail_max"):
            arrays[prefix + key] = getattr(s, key)
        arrays[prefix + "runaway"] = np.array([names[k] if k >= 0 else "" for k in s.runaway])
        for kind, counts in (run.result.steps or {}).items():  # adaptive steps per sample
            arrays[f"{prefix}{kind}_steps"] = np.asarray(counts)
    for key, val in (out.draws or {}).items():
        arrays[f"knob_{key}"] = val
    return arrays


def write_montecarlo(out_dir, out, *, force: bool = False) -> list:
    """Write samples.npz, summary.json, settling_vs_norm.png and (n >= 2) region.png of a
    :class:`~fxt_jax.analysis.montecarlo.MonteCarlo` (and failure_by_knob.png under a
    scenario).

    Data first, figures after: a figure that cannot be drawn is a warning and the data files
    are still written. The folder appears whole (:func:`fxt_jax.io.files.staged_output`).
    Returns the names of the files written.
    """
    from fxt_jax.report import figures

    n = out.x0.shape[1]
    runs = {label: run.result.summary for label, run in out.runs.items()}
    t1 = out.sampling["t1"]
    first_label, first = next(iter(out.runs.items()))
    written = ["samples.npz", "summary.json"]
    with staged_output(out_dir, force=force) as tmp:
        np.savez_compressed(os.path.join(tmp, "samples.npz"), **sample_arrays(out, n))
        write_json(os.path.join(tmp, "summary.json"), out.to_dict())
        drawings = {
            "settling_vs_norm.png": lambda: figures.settling_vs_norm_figure(
                out.x0, runs, t1, out.theory["T"] if out.theory else None
            )
        }
        if n >= 2:  # n > 2: the projection on (x_1, x_2), labelled
            per_axis = out.sampling["per_axis"] if out.sampling["kind"] == "grid" else 0
            drawings["region.png"] = lambda: figures.region_figure(out.x0, runs, t1, per_axis)
        if first.summary.get("failure_by_knob"):
            drawings["failure_by_knob.png"] = lambda: figures.knob_figure(
                first.summary["failure_by_knob"], first_label
            )
        written += save_all(drawings, tmp)
    return written
