"""Files a tuning run writes besides the parameter set: its history, figure and trade-off front.

Library calls, so that ``tuning.tuner.tune`` used from Python can leave the same files that
``fxt tune`` leaves.
"""

from __future__ import annotations

import os
import platform
import time

import jax
import numpy as np
import optax

from fxt_jax.analysis.initial_states import Sampling
from fxt_jax.io.files import save_all, staged_files, write_atomic, write_json
from fxt_jax.params.files import save_json
from fxt_jax.report import figures
from tuning.tuner import TuneResult, check_states, held_out


def side_paths(out_path: str) -> dict:
    """The files that go with the parameter set ``out_path`` (``x.json`` ->
    ``x.history.json``...)."""
    stem = os.path.splitext(out_path)[0]
    return {
        "params": out_path,
        "history": f"{stem}.history.json",
        "figure": f"{stem}.png",
        "checkpoint": f"{out_path}.ckpt.npz",
    }


def write_tuned(result: dict, out_path: str, origin: str, changes: dict | None = None) -> list:
    """The tuned parameter set (with provenance), its history and its before/after figure.

    The three are one unit: staged together and moved into place together, so an interrupted
    write never leaves a new set beside an old history or figure (and a figure that could not
    be drawn, a warning, leaves none). Returns the paths written.
    """
    paths = side_paths(out_path)
    unit = [paths["params"], paths["history"], paths["figure"]]
    checked = check_record(result)

    def figure():
        runs = {label: res.summary for label, res in result.holdout_results.items()}
        fig = figures.settling_vs_norm_figure(result.holdout, runs, result.config["holdout"]["t1"])
        states = "held-out initial states" if checked["held_out"] else "the training states"
        fig.axes[0].set_title(f"{states}: before (start) and after tuning")
        return fig

    with staged_files(unit) as tmp:
        staged = {k: os.path.join(tmp, os.path.basename(paths[k])) for k in paths}
        provenance_ = provenance(result, origin, changes)
        save_json(result.params, staged["params"], provenance=provenance_, force=True)
        write_json(staged["history"], result.history)
        written = save_all({os.path.basename(paths["figure"]): figure}, tmp)
    return [paths["params"], paths["history"]] + [paths["figure"]] * len(written)


def front_csv(front: list) -> str:
    """CSV text of a sweep: one row per (effort weight, held-out metrics, file); a statistic
    with no value (nothing settled) is an empty cell."""
    cell = lambda v: "" if v is None else str(v)  # noqa: E731 (an empty cell: no value)
    rows = ["effort_weight,worst_settling_time,median_effort,settled,count,file"]
    rows += [
        f"{w:g},{cell(m['worst_settling_time'])},{cell(m['median_effort'])},{m['settled']},"
        f"{m['count']},{p}"
        for w, m, p in front
    ]
    return "\n".join(rows) + "\n"


def write_front(stem: str, front: list) -> list:
    """``stem_front.csv`` and ``stem_front.png`` of a sweep, written together; returns the
    paths written."""
    csv, png = f"{stem}_front.csv", f"{stem}_front.png"
    figure = {os.path.basename(png): lambda: figures.front_figure([(w, m) for w, m, _ in front])}
    with staged_files([csv, png]) as tmp:
        write_atomic(os.path.join(tmp, os.path.basename(csv)), front_csv(front))
        written = save_all(figure, tmp)
    return [csv] + [png] * len(written)


def library_versions() -> dict:
    import matplotlib

    import fxt_jax

    return {
        "fxt_jax": fxt_jax.__version__,
        "jax": jax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
        "matplotlib": matplotlib.__version__,
        "python": platform.python_version(),
    }


def provenance(result: TuneResult, origin: str, changes: dict | None = None) -> dict:
    """The provenance block written into a tuned parameter set: ``start`` is where the
    parameters came from (``preset NAME`` or ``file PATH``), ``changes`` the ``--set``
    assignments and ``--plant-file`` paths applied to it."""
    cfg = result.config
    scenario = {
        f"holdout_{k}": getattr(result, k)
        for k in ("before_scenario", "after_scenario")
        if getattr(result, k) is not None
    }
    return {
        "tool": "fxt tune",
        "start": origin,
        **(changes or {"overrides": [], "plant_files": []}),
        "config": cfg,
        "gradient_mode": result.gradient_mode,
        "global_phase": result.global_phase,
        "selection": result.selection,
        "budget": result.budget,
        "stages": result.stages,
        "best_step": result.best_step + 1,
        "steps_run": len(result.history),
        "training_seconds": round(sum(h["seconds"] for h in result.history), 1),
        "holdout": check_record(result),
        "holdout_before": result.before,
        "holdout_after": result.after,
        **scenario,
        "versions": library_versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def check_record(result: TuneResult) -> dict:
    """What the before/after check ran on (provenance ``holdout``): its states in words,
    whether they were held out (a box or a ball: drawn with ``seed``, apart from training)
    or are the training states themselves (a file's rows), their count, horizon and step,
    and per run what its integrator was (what ran, what was asked and why)."""
    cfg = result.config
    sampling = Sampling(**cfg["sampling"])
    drawn = held_out(sampling)
    return {
        "states": check_states(sampling, len(result.holdout)),
        "held_out": drawn,
        "count": len(result.holdout),
        "t1": cfg["holdout"]["t1"],
        "dt": cfg["holdout"]["dt"],
        **({"seed": cfg["seed"] + 10_000} if drawn else {}),
        "integrator": {label: run.integrator for label, run in result.holdout_results.items()},
    }


def tried(result) -> str:
    """What the tuner did, in words, for a refusal: the global phase, the stages, the steps."""
    parts = []
    if result.global_phase:
        g = result.global_phase
        parts.append(
            f"a global phase of {g['candidates']} candidates ({g['chosen']} chosen, settling "
            f"{g['best_settled']} of the first batch)"
        )
    for s in result.stages or []:
        where = f"box {s['radius']:g}" if s["radius"] else "the given states"
        parts.append(f"stage {s['stage']} ({where}): {s['settled']}/{s['count']} held out settled")
    parts.append(f"{len(result.history)} gradient steps")
    if result.selection:
        c = result.selection
        parts.append(
            f"a selection phase of {c['candidates']} candidates ({c['chosen']} chosen, settling "
            f"{c['chosen_settled']} validation states)"
        )
    return "; ".join(parts)
