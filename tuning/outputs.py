"""Files a tuning run writes besides the parameter set: its history, figure and trade-off front.

Library calls, so that ``tuning.tuner.tune`` used from Python can leave the same files that
``fxt tune`` leaves.
"""

from __future__ import annotations

import os

from fxt_jax.io.files import save_all, write_atomic, write_json
from fxt_jax.params.files import save_json
from fxt_jax.report import figures
from tuning.tuner import provenance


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

    Data first, the figure last (a figure failure is a warning). Returns the paths written.
    """
    paths = side_paths(out_path)
    save_json(
        result.params,
        paths["params"],
        provenance=provenance(result, origin, changes),
        force=True,
    )
    write_json(paths["history"], result.history)

    def figure():
        runs = {label: res.summary for label, res in result.holdout_results.items()}
        fig = figures.settling_vs_norm_figure(result.holdout, runs, result.config["holdout"]["t1"])
        fig.axes[0].set_title("held-out initial states: before (start) and after tuning")
        return fig

    written = save_all(
        {os.path.basename(paths["figure"]): figure}, os.path.dirname(os.path.abspath(out_path))
    )
    return [paths["params"], paths["history"]] + [paths["figure"]] * len(written)


def front_csv(front: list) -> str:
    """CSV text of a sweep: one row per (effort weight, held-out metrics, file)."""
    rows = ["effort_weight,worst_settling_time,median_effort,settled,count,file"]
    rows += [
        f"{w:g},{m['worst_settling_time']},{m['median_effort']},{m['settled']},{m['count']},{p}"
        for w, m, p in front
    ]
    return "\n".join(rows) + "\n"


def write_front(stem: str, front: list) -> list:
    """``stem_front.csv`` and ``stem_front.png`` of a sweep; returns the paths written."""
    write_atomic(f"{stem}_front.csv", front_csv(front))
    figure = {
        os.path.basename(f"{stem}_front.png"): lambda: figures.front_figure(
            [(w, m) for w, m, _ in front]
        )
    }
    written = save_all(figure, os.path.dirname(os.path.abspath(stem)) or ".")
    return [f"{stem}_front.csv"] + [f"{stem}_front.png"] * len(written)
