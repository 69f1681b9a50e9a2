"""Reading back the files the tool writes and a user may edit: one strict decoder and one
structural check, so every reader (parameter sets, scenarios, the tuner's checkpoints and
curriculum stages) says in one line which file and which field is wrong.

* :func:`read_json_file`: the JSON value of a file, read as strictly as
  :func:`~fxt_jax.io.files.read_json_text`, every failure a :class:`FileFormatError` saying
  why (unreadable, too large, not UTF-8, not JSON at line and column, a NaN literal, a key
  given twice, nesting too deep, an integer of thousands of digits).
* :func:`check_fields`: a JSON object holds the keys it must, each of the kind it must be
  (an object, an array, a string, a finite number, an integer, true or false).

Each reader turns a :class:`FileFormatError` into its own error type (``ParamError``,
``InputError``), adding the file's name and the flag.
"""

from __future__ import annotations

import json
import math

from fxt_jax.io.files import DuplicateKeyError, read_json_text

# the kinds check_fields knows, as a message says them (a bool is never a number here)
KINDS = {
    "object": "an object",
    "array": "an array",
    "string": "a string",
    "number": "a finite number",
    "integer": "an integer",
    "boolean": "true or false",
}
INTEGER_LIMIT = 2**63  # an integer field beyond int64 is a typo, not a count


class FileFormatError(ValueError):
    """A file that is not what its reader expects.

    Attributes:
      why: what is wrong, in words (``expected an integer, got a string``).
      field: the dotted field it is about (``""`` for the file as a whole).
      value: the offending value (None when there is none to show).
      readable: False when the file could not be read at all (missing, a folder).
    """

    def __init__(self, why: str, field: str = "", value=None, readable: bool = True):
        self.why, self.field, self.value, self.readable = why, field, value, readable
        super().__init__(f"{field}: {why}" if field else why)


def json_kind(value) -> str:
    """The JSON kind of ``value`` in words: ``an object``, ``an array``, ``a string``,
    ``a number``, ``true or false`` or ``null``."""
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, (list, tuple)):
        return "an array"
    if isinstance(value, str):
        return "a string"
    if value is None:
        return "null"
    return "a number"


def _is(value, kind: str) -> bool:
    """Whether ``value`` (parsed JSON) is of ``kind`` (:data:`KINDS`)."""
    if kind == "object":
        return isinstance(value, dict)
    if kind == "array":
        return isinstance(value, list)
    if kind == "string":
        return isinstance(value, str)
    if kind == "boolean":
        return isinstance(value, bool)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if kind == "integer":
        return isinstance(value, int) and abs(value) < INTEGER_LIMIT
    try:  # a number: finite as a float (an integer of 400 digits is not)
        return math.isfinite(float(value))
    except OverflowError:
        return False


def check_fields(record, required: dict, optional: dict | None = None, field: str = "") -> dict:
    """``record`` if it is a JSON object in which every key of ``required`` (and each key of
    ``optional`` that is present) holds a value of the kind named (:data:`KINDS`); a
    :class:`FileFormatError` naming the first field that is missing or of another kind
    otherwise (``field`` is the dotted name of ``record`` itself)."""
    where = lambda key: f"{field}.{key}" if field else key  # noqa: E731
    if not isinstance(record, dict):
        raise FileFormatError(f"expected an object, got {json_kind(record)}", field, record)
    for key, kind in {**required, **(optional or {})}.items():
        if key not in record:
            if key in required:
                raise FileFormatError("missing", where(key))
            continue
        value = record[key]
        if not _is(value, kind):
            raise FileFormatError(
                f"expected {KINDS[kind]}, got {_described(value)}", where(key), value
            )
    return record


def _described(value) -> str:
    """``value`` in words for a message: its JSON kind, or a number itself (cut short)."""
    kind = json_kind(value)
    if kind != "a number":
        return kind
    text = repr(value)
    return text if len(text) <= 24 else f"a number of {len(text)} digits"


def read_json_file(path, max_bytes: int):
    """The JSON value stored in ``path`` (at most ``max_bytes``), parsed strictly; a
    :class:`FileFormatError` saying why not."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise FileFormatError(str(exc.strerror or exc), readable=False) from None
    if len(data) > max_bytes:
        raise FileFormatError(f"larger than {max_bytes / 2**20:g} MiB")
    try:
        return read_json_text(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise FileFormatError(
            f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except RecursionError:
        raise FileFormatError("JSON nested too deeply") from None
    except DuplicateKeyError as exc:
        raise FileFormatError(str(exc)) from None
    except ValueError as exc:  # a NaN literal, an integer of 5000 digits
        raise FileFormatError(f"not valid JSON ({str(exc).splitlines()[0][:120]})") from None
