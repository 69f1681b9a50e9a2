"""``export.json``, the manifest of an export: read once, checked against one schema.

``fxt export --check DIR`` (and :class:`~fxt_jax.export.check.CController`) read only what
:func:`read_manifest` has checked: every field they use is present and of its type, so an
edited or truncated manifest is one :class:`ManifestError` naming the file and the field
(``DIR/export.json: "files.golden": missing (a file name in the export folder)``), never a
``KeyError`` from deep inside the check.
"""

from __future__ import annotations

import json
import math
import os

from fxt_jax.export.c_text import check_prefix
from fxt_jax.export.controller import BASELINE_KINDS

MANIFEST = "export.json"
REALS = ("double", "float")
CONTROLLERS = ("fixed-time", "finite-time", *BASELINE_KINDS)
#: the files every export has (``files.fmu`` is optional: ``fxt export --fmu``)
FILE_KEYS = ("header", "golden", "test", "timing")


class ManifestError(ValueError):
    """``export.json`` is not what ``fxt export`` writes (bad input: exit 2)."""


def _is_int(v, lo: int = 0) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= lo


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_positive(v) -> bool:
    return _is_number(v) and v > 0


def _is_step(v) -> bool:
    return _is_number(v) and v >= 0


def _is_file_name(v) -> bool:
    return isinstance(v, str) and v not in ("", ".", "..") and os.path.basename(v) == v


def _is_prefix(v) -> bool:
    try:
        check_prefix(v)
    except ValueError:
        return False
    return True


_MISSING = object()


def _get(manifest, path: str):
    """The value at a dotted path (``runs[1].periods``), or _MISSING."""
    value = manifest
    for part in path.replace("[", ".[").split("."):
        if part.startswith("["):
            index = int(part[1:-1])
            if not isinstance(value, list) or index >= len(value):
                return _MISSING
            value = value[index]
        elif isinstance(value, dict) and part in value:
            value = value[part]
        else:
            return _MISSING
    return value


def _rules(manifest) -> list:
    """(path, test, what is expected) of every field the check reads."""
    rules = [
        ("prefix", _is_prefix, "a symbol prefix (fxt export --prefix)"),
        ("real", lambda v: v in REALS, f"one of {', '.join(REALS)}"),
        ("n", lambda v: _is_int(v, 1), "the plant order, a whole number >= 1"),
        (
            "rules",
            lambda v: isinstance(v, list) and all(_is_int(r, 1) for r in v),
            "a list of rule counts (whole numbers >= 1)",
        ),
        ("control_period", _is_positive, "Tc [s], a number > 0"),
        ("u_max", lambda v: v is None or _is_positive(v), "null or a number > 0"),
        ("files", lambda v: isinstance(v, dict), "an object of file names"),
        *[(f"files.{k}", _is_file_name, "a file name in the export folder") for k in FILE_KEYS],
        (
            "state_columns",
            lambda v: isinstance(v, list) and all(isinstance(c, str) and c for c in v),
            "a list of column names",
        ),
        ("runs", lambda v: isinstance(v, list) and v, "a non-empty list of golden runs"),
    ]
    if manifest.get("saturation") is not None:
        rules += [
            ("saturation.exercised", lambda v: isinstance(v, bool), "true or false"),
            ("saturation.note", lambda v: isinstance(v, str), "a sentence"),
        ]
    if "controller" in manifest:
        rules.append(("controller", lambda v: v in CONTROLLERS, f"one of {', '.join(CONTROLLERS)}"))
    if "rig" in manifest:  # exports written before it have no rig
        rules += [
            ("rig", lambda v: isinstance(v, dict), "the rig (delay, quantization, actuator_lag)"),
            ("rig.delay", lambda v: _is_int(v, 0), "a whole number of control periods >= 0"),
            (
                "rig.quantization",
                lambda v: v is None or (isinstance(v, list) and all(_is_step(q) for q in v)),
                "null or a list of quantization steps (numbers >= 0)",
            ),
            ("rig.actuator_lag", lambda v: v is None or _is_positive(v), "null or a number > 0"),
        ]
    files = manifest.get("files")
    if isinstance(files, dict) and "fmu" in files:  # the FMU's check reads these too
        rules += [
            ("files.fmu", _is_file_name, "a file name in the export folder"),
            ("params", lambda v: isinstance(v, dict), "the exported parameter set (an object)"),
            ("golden_options", lambda v: isinstance(v, dict), "the golden runs' options"),
            ("golden_options.t1", _is_positive, "the horizon [s], a number > 0"),
            ("golden_options.dt", _is_positive, "the plant step [s], a number > 0"),
            (
                "runs[0].x0",
                lambda v: isinstance(v, list) and v and all(_is_number(x) for x in v),
                "the first golden run's initial state (a list of numbers)",
            ),
            ("runs[0].jax.status", lambda v: isinstance(v, str), "the JAX run's status"),
            ("runs[0].jax.settling_time", _is_number, "the JAX run's settling time [s]"),
        ]
    runs = manifest.get("runs")
    for k in range(len(runs) if isinstance(runs, list) else 0):
        rules += [
            (f"runs[{k}]", lambda v: isinstance(v, dict), "an object"),
            (f"runs[{k}].periods", lambda v: _is_int(v, 1), "a whole number >= 1"),
            (f"runs[{k}].saturated_periods", lambda v: _is_int(v, 0), "a whole number >= 0"),
        ]
    return rules


def problem(manifest) -> str | None:
    """The first field of ``manifest`` the check cannot use, as ``"field": what``, or None."""
    if not isinstance(manifest, dict):
        return "the whole file: expected a JSON object"
    for path, test, expected in _rules(manifest):
        value = _get(manifest, path)
        if value is _MISSING:
            return f"{json.dumps(path)}: missing ({expected})"
        if not test(value):
            return f"{json.dumps(path)}: {_short(value)} is not {expected}"
    paper_law = manifest.get("controller", "fixed-time") not in BASELINE_KINDS
    if paper_law and len(manifest["rules"]) != manifest["n"]:
        return f'"rules": {len(manifest["rules"])} entries, expected n = {manifest["n"]}'
    steps = _get(manifest, "rig.quantization")
    n = manifest["n"]
    if isinstance(steps, list) and len(steps) != n:
        return f'"rig.quantization": {len(steps)} steps, expected one per state (n = {n})'
    return None


def delay(manifest) -> int:
    """The control periods from the controller's return to the actuator (0 for an export
    written before the manifest recorded its rig)."""
    return int((manifest.get("rig") or {}).get("delay", 0))


def _short(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def read_manifest(directory) -> dict:
    """The checked ``export.json`` of an export folder; ManifestError (a ValueError) naming
    the file and the field otherwise."""
    path = os.path.join(os.fspath(directory), MANIFEST)
    try:
        with open(path, encoding="utf-8") as fh:
            manifest = json.load(fh)
    except FileNotFoundError:
        raise ManifestError(f"{directory}: not an fxt export folder (no {MANIFEST})") from None
    except (OSError, ValueError) as exc:
        raise ManifestError(f"{path}: unreadable ({type(exc).__name__})") from None
    found = problem(manifest)
    if found:
        raise ManifestError(f"{path}: {found}")
    return manifest


def promised(manifest) -> tuple[int, int, int]:
    """(runs, periods, saturated periods) the manifest says the golden file holds."""
    runs = manifest["runs"]
    return (
        len(runs),
        sum(r["periods"] for r in runs),
        sum(r["saturated_periods"] for r in runs),
    )
