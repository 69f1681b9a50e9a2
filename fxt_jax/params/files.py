"""Parameter-set files: JSON with a schema version and provenance, never pickle."""

from __future__ import annotations

from fxt_jax.io.files import to_json, write_atomic
from fxt_jax.io.reading import FileFormatError, read_json_file
from fxt_jax.params.paramset import ParamError, ParamSet
from fxt_jax.params.schema import from_dict, to_dict

MAX_FILE_BYTES = 16 * 2**20  # a parameter set is a few kB; a larger file is not one


def load_json(path) -> tuple[ParamSet, dict]:
    """Read and validate a parameter-set file; returns (params, the raw dict).

    Any bytes at all give a :class:`ParamError` naming the file: not UTF-8, not JSON, NaN or
    Infinity literals, nesting too deep to parse, numbers too large for a float, wrong keys.
    """
    try:
        raw = read_json_file(path, MAX_FILE_BYTES)
    except FileFormatError as exc:
        if not exc.readable:
            raise ParamError(f"cannot read parameter file {path}: {exc.why}") from None
        raise ParamError(f"{path}: {exc.why}") from None
    try:
        return from_dict(raw), raw
    except ParamError as exc:
        raise ParamError(f"{path}: {exc}") from None


def save_json(p: ParamSet, path, provenance: dict | None = None, force: bool = True) -> None:
    """Write ``p`` (and optional provenance) as a parameter-set file, atomically."""
    d = to_dict(p)
    if provenance is not None:
        d["provenance"] = provenance
    write_atomic(path, to_json(d), force=force)
