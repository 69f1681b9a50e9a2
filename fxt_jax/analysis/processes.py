"""``run_batch`` under ``jax.distributed``: each process runs its share of the samples."""

from __future__ import annotations

import jax
import numpy as np

from fxt_jax.errors import require
from fxt_jax.sim.metrics import Summary


def across_processes(local_run, x0s, plant_values, worlds, progress) -> dict:
    """``run_batch`` under ``jax.distributed``: process p runs the p-th contiguous share of the
    samples on its own devices (``local_run(x0s, plant_values, worlds, progress)``, the batch
    driver on ``jax.local_devices()``); the shares are gathered with ``process_allgather``, so
    every process returns the whole result (identical to one process's run: a sample's result
    does not depend on its chunk or device). Returns the fields of the joined
    ``BatchResult``."""
    from jax.experimental import multihost_utils

    count, processes, me = x0s.shape[0], jax.process_count(), jax.process_index()
    for leaf in jax.tree_util.tree_leaves(worlds):
        require(
            np.shape(leaf)[:1] == (count,), "worlds", f"{np.shape(leaf)}", f"leading axis {count}"
        )
    share = -(-count // processes)
    mine = np.arange(me * share, min(count, (me + 1) * share))
    valid = mine.size
    index = mine if valid else np.zeros(1, np.int64)  # an empty share still joins the gather

    local = local_run(
        x0s[index],
        {k: np.asarray(v)[index] for k, v in (plant_values or {}).items()},
        None if worlds is None else jax.tree_util.tree_map(lambda a: np.asarray(a)[index], worlds),
        (lambda line: progress(f"{line} [process 0 of {processes}: its share]"))
        if progress and me == 0
        else None,
    )
    padded = {k: _padded_rows(v[:valid], share) for k, v in local.summary._asdict().items()}
    every = multihost_utils.process_allgather(padded)  # leaves (processes, share, ...)
    joined = Summary(
        **{
            k: np.asarray(v).reshape((processes * share,) + v.shape[2:])[:count]
            for k, v in every.items()
        }
    )
    steps = int(local.steps_simulated) if valid else 0
    totals = multihost_utils.process_allgather(  # int32 halves: x64 may be off (float32 runs)
        {
            "seconds": np.float32(local.seconds),
            "steps": np.array(divmod(steps, 2**30), np.int32),
        }
    )
    return {
        "summary": joined,
        "n_steps": local.n_steps,
        "steps_simulated": sum(int(hi) * 2**30 + int(lo) for hi, lo in np.asarray(totals["steps"])),
        "seconds": float(np.max(totals["seconds"])),
        "devices": tuple(str(d) for d in jax.devices()),
    }


def _padded_rows(a, size):
    """``a`` with zero rows appended up to ``size`` rows (every process gathers one shape)."""
    return np.concatenate([a, np.zeros((size - a.shape[0],) + a.shape[1:], a.dtype)])
