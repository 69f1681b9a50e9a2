"""The tuner's checkpoint: all loop state, written atomically, resumable only by the same run.

It holds the optimiser state, the best set so far, the early-stop counter and the history,
with a fingerprint of the start and of every setting of the optimisation loop; a
checkpoint of another configuration, or a truncated file, is refused.
"""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from fxt_jax.errors import InputError
from fxt_jax.io.files import is_writer, read_json_text
from fxt_jax.io.reading import FileFormatError, check_fields


def fingerprint(base, cfg) -> dict:
    """What a checkpoint must have been written for to be resumed: the start (the set the run
    begins from, before its global phase, which is a function of the start and the settings:
    so a checkpoint is checked before any work) and every setting of the optimisation loop
    (not the number of steps, which a resumed run may extend but not cut, nor the
    selection phase and the held-out check, which come after the loop, nor the gradient mode,
    which gives the same gradient to rounding)."""
    from fxt_jax.io.files import finite_or_none
    from fxt_jax.params.schema import to_dict

    skip = ("steps", "holdout_n", "holdout", "gradient", "selection")
    loop = {k: v for k, v in cfg.record().items() if k not in skip}
    return json.loads(json.dumps(finite_or_none({"start": to_dict(base), "config": loop})))


def _flat(value, prefix=""):
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: value}


def changes(old, new, limit: int = 3) -> str:
    """What differs between a checkpoint's fingerprint and this run's, in words:
    ``config.lr 0.05 -> 0.1, start.psi 0.0625 -> 0.1`` (``start.*`` is the starting set,
    ``config.*`` the loop's settings)."""
    a, b = _flat(old if isinstance(old, dict) else {}), _flat(new)
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k, "absent") != b.get(k, "absent")]
    short = lambda v: "absent" if v == "absent" else json.dumps(v)[:40]  # noqa: E731
    text = ", ".join(
        f"{k} {short(a.get(k, 'absent'))} -> {short(b.get(k, 'absent'))}" for k in keys[:limit]
    )
    more = len(keys) - limit
    return (text + (f" and {more} more" if more > 0 else "")) or "another format"


def save(path, fingerprint, step, z, opt_state, history, best, stale):
    """All loop state (optimiser, best so far, early-stop counter, history), written atomically
    (by process 0 alone under ``jax.distributed``)."""
    if not is_writer():
        return
    leaves = jax.tree_util.tree_leaves((z, opt_state, best["z"]))
    arrays = {f"leaf_{i}": np.asarray(v) for i, v in enumerate(leaves)}
    meta = json.dumps(
        {
            "fingerprint": fingerprint,
            "step": step,
            "history": history,
            "best_loss": best["loss"],
            "best_step": best["step"],
            "stale": stale,
        }
    )
    tmp = f"{path}.tmp.npz"
    try:
        np.savez(tmp, meta=np.array(meta), **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


# what a checkpoint's meta record holds (save), each of its JSON kind
META = {
    "fingerprint": "object",
    "step": "integer",
    "history": "array",
    "best_loss": "number",
    "best_step": "integer",
    "stale": "integer",
}


def _check_meta(meta) -> None:
    """FileFormatError unless ``meta`` is what :func:`save` writes: the fields of
    :data:`META`, one history record per step taken, the best step among them and an
    early-stop count of at most the steps taken."""
    check_fields(meta, META)
    step = meta["step"]
    rules = (
        ("step", step >= 0, "must be >= 0"),
        ("history", len(meta["history"]) == step, f"must hold one record per step ({step})"),
        ("best_step", -1 <= meta["best_step"] < max(step, 1), f"must be in [-1, {step})"),
        ("stale", 0 <= meta["stale"] <= step, f"must be in [0, {step}]"),
    )
    for field, ok, why in rules:
        if not ok:
            raise FileFormatError(why, field, meta[field])


def load(path, fingerprint, z, opt_state):
    """The loop state of a checkpoint written for the same start and config; InputError
    otherwise (naming the field of a checkpoint that is not what :func:`save` writes)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = read_json_text(str(data["meta"]))
            treedef = jax.tree_util.tree_structure((z, opt_state, z))
            template = jax.tree_util.tree_leaves((z, opt_state, z))
            leaves = [np.asarray(data[f"leaf_{i}"]) for i in range(treedef.num_leaves)]
    except Exception as exc:  # noqa: BLE001 -- truncated, corrupt or foreign: one clear refusal
        raise InputError(
            "resume",
            path,
            f"cannot be read as a tuner checkpoint ({type(exc).__name__}); "
            "delete it to start afresh",
        ) from None
    try:
        check_fields(meta, {"fingerprint": "object"})
    except FileFormatError as exc:
        raise InputError("resume", path, f"is not a tuner checkpoint: {exc}") from None
    if meta["fingerprint"] != fingerprint:
        raise InputError(
            "resume",
            path,
            f"was written for another run ({changes(meta['fingerprint'], fingerprint)}); "
            "rerun with the original options, or delete it to start afresh",
        )
    try:
        _check_meta(meta)
    except FileFormatError as exc:
        raise InputError(
            "resume", path, f"is not a tuner checkpoint: {exc}; delete it to start afresh"
        ) from None
    if any(a.shape != np.shape(b) for a, b in zip(leaves, template)):
        raise InputError("resume", path, "holds arrays of other shapes than this run's")
    if not all(np.issubdtype(a.dtype, np.number) and np.all(np.isfinite(a)) for a in leaves):
        raise InputError("resume", path, "holds values that are not finite numbers")
    z, opt_state, best_z = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(v) for v in leaves])
    best = {"loss": meta["best_loss"], "step": meta["best_step"], "z": best_z}
    return meta["step"], z, opt_state, meta["history"], best, meta["stale"]
