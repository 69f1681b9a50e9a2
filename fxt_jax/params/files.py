"""Parameter-set files: JSON with a schema version and provenance, never pickle."""

from __future__ import annotations

import json

from fxt_jax.io.files import DuplicateKeyError, read_json_text, to_json, write_atomic
from fxt_jax.params.paramset import ParamError, ParamSet
from fxt_jax.params.schema import from_dict, to_dict

MAX_FILE_BYTES = 16 * 2**20  # a parameter set is a few kB; a larger file is not one


def load_json(path) -> tuple[ParamSet, dict]:
    """Read and validate a parameter-set file; returns (params, the raw dict).

    Any bytes at all give a :class:`ParamError` naming the file: not UTF-8, not JSON, NaN or
    Infinity literals, nesting too deep to parse, numbers too large for a float, wrong keys.
    """
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ParamError(f"cannot read parameter file {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ParamError(f"{path}: larger than {MAX_FILE_BYTES // 2**20} MiB, not a parameter set")
    try:
        raw = read_json_text(data.decode("utf-8"))
    except DuplicateKeyError as exc:
        raise ParamError(f"{path}: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ParamError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ParamError(
            f"{path}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except RecursionError:
        raise ParamError(f"{path}: JSON nested too deeply to be a parameter set") from None
    except ValueError as exc:  # NaN/Infinity literals, integers with too many digits
        raise ParamError(f"{path}: not valid JSON ({str(exc)[:120]})") from None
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
