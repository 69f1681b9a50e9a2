"""Writing results: atomically, as strict JSON, into folders that appear whole or not at all;
and reading JSON as strictly (:func:`read_json_text`: no duplicate keys, no NaN literals).

* :func:`write_atomic`: a file through a temporary file and a rename (never half-written).
* :func:`staged_output`: a folder filled in a hidden temporary sibling and moved into place
  on success (a failed run leaves no partial output, and no temporary folder).
* :func:`staged_files`: files that belong together (a parameter set, its history, its
  figure) written in a hidden temporary folder and moved into place together on success.
* :func:`is_writer`: under ``jax.distributed`` only process 0 writes; the others run the same
  checks and computations and their writers do nothing (every process sees the same result).
* :func:`to_json`: strict JSON. Non-finite floats (NaN, +-inf) become ``null``; the statuses
  beside them say why, so no file this package writes contains ``NaN`` or ``Infinity``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import tempfile
import warnings

import numpy as np


class DuplicateKeyError(ValueError):
    """A JSON object that names a key twice (which value was meant?)."""

    def __init__(self, key: str):
        self.key = key
        super().__init__(f"key {json.dumps(key)} appears twice in one object (which was meant?)")


def _unique_keys(pairs) -> dict:
    out = {}
    for key, value in pairs:
        if key in out:
            raise DuplicateKeyError(key)
        out[key] = value
    return out


def _no_constant(name):
    raise ValueError(f"{name} is not JSON (use a finite number)")


def read_json_text(text: str):
    """JSON as every file the tool reads is parsed: a key given twice in one object
    (:class:`DuplicateKeyError`) and NaN / Infinity literals (ValueError) are refused, where
    ``json.loads`` would silently keep the last value or read a non-number."""
    return json.loads(text, object_pairs_hook=_unique_keys, parse_constant=_no_constant)


def finite_or_none(value):
    """``value`` with every non-finite float replaced by None, recursively (dicts, lists,
    arrays)."""
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite_or_none(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def to_json(payload, indent: int | None = 2) -> str:
    """Strict JSON text of ``payload`` (non-finite floats as null)."""
    return json.dumps(finite_or_none(payload), indent=indent, allow_nan=False) + "\n"


def is_writer() -> bool:
    """True in a single process and in process 0 of a ``jax.distributed`` run."""
    import jax

    return jax.process_index() == 0


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path, text: str, force: bool = True) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half-written).

    The file gets the permissions a plain ``open`` would give it (0666 less the umask).
    """
    path = os.fspath(path)
    if not force and os.path.exists(path):
        raise FileExistsError(f"{path} exists; pass --force to overwrite")
    if not is_writer():
        return
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path, payload, force: bool = True) -> None:
    """Strict JSON (:func:`to_json`) written atomically."""
    write_atomic(path, to_json(payload), force=force)


@contextlib.contextmanager
def staged_output(out_dir, force: bool = False):
    """Yield a hidden temporary folder beside ``out_dir``; on success it replaces ``out_dir``.

    Without ``force`` an existing non-empty ``out_dir`` is refused (FileExistsError) before
    anything is written; with ``force`` it is replaced whole, so no stale file survives.
    On any exception (or Ctrl-C) the temporary folder is removed and ``out_dir`` is untouched.
    """
    out_dir = os.path.abspath(os.fspath(out_dir))
    check_output_dir(out_dir, force or not is_writer())  # process 0 may have written it already
    if not is_writer():  # fill a scratch folder that is thrown away
        scratch = tempfile.mkdtemp(prefix=".fxt-scratch-")
        try:
            yield scratch
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
        return
    parent = os.path.dirname(out_dir)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".fxt-", dir=parent)
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        yield tmp
        if os.path.isdir(out_dir):
            old = tempfile.mkdtemp(prefix=".fxt-old-", dir=parent)
            os.replace(out_dir, os.path.join(old, "previous"))
            os.replace(tmp, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def staged_files(paths):
    """Yield a hidden temporary folder beside ``paths`` (files of one folder); on success each
    file written there under a path's base name replaces that path, all in one go.

    A path for which nothing was staged (a figure that could not be drawn) is removed, so no
    stale file is left beside new ones; Ctrl-C is held off while the files move. On any
    exception the temporary folder is removed and every path is untouched.
    """
    paths = [os.path.abspath(os.fspath(p)) for p in paths]
    parent = os.path.dirname(paths[0])
    if not is_writer():  # fill a scratch folder that is thrown away
        scratch = tempfile.mkdtemp(prefix=".fxt-scratch-")
        try:
            yield scratch
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
        return
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".fxt-", dir=parent)
    try:
        yield tmp
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            for path in paths:
                staged = os.path.join(tmp, os.path.basename(path))
                if os.path.exists(staged):
                    os.replace(staged, path)
                elif os.path.lexists(path) and not os.path.isdir(path):
                    os.unlink(path)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def check_output_dir(out_dir, force: bool = False) -> None:
    """Refuse an output folder that cannot be written, before any work is done.

    Raises:
      FileExistsError: ``out_dir`` is a non-empty folder and ``force`` is off.
      IsADirectoryError: ``out_dir`` is the current folder or one that holds it (replacing
        it whole would delete the folder the user is working in).
      NotADirectoryError: ``out_dir`` (or its parent) is an existing file.
      PermissionError: the first existing ancestor is not writable.
      ValueError: ``out_dir`` is empty.
    """
    if not os.fspath(out_dir):
        raise ValueError("output folder is an empty string")
    out_dir = os.path.abspath(os.fspath(out_dir))
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise NotADirectoryError(f"{out_dir} exists and is not a folder")
    here = os.path.realpath(os.getcwd())
    real = os.path.realpath(out_dir)
    if os.path.isdir(out_dir) and (here == real or here.startswith(real.rstrip(os.sep) + os.sep)):
        raise IsADirectoryError(
            f"{out_dir} is the current folder or holds it; name a folder of its own "
            "(an output folder is replaced whole)"
        )
    if os.path.isdir(out_dir) and os.listdir(out_dir) and not force:
        raise FileExistsError(f"{out_dir} exists and is not empty; pass --force to replace it")
    check_writable_parent(out_dir)


def check_writable_parent(path) -> None:
    """Raise unless the folder that would hold ``path`` can be created and written."""
    ancestor = os.path.dirname(os.path.abspath(os.fspath(path)))
    while not os.path.exists(ancestor):
        ancestor = os.path.dirname(ancestor)
    if not os.path.isdir(ancestor):
        raise NotADirectoryError(f"{ancestor} is a file, so {path} cannot be created under it")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise PermissionError(f"{ancestor} is not writable, so {path} cannot be created")
    try:  # os.access says yes to root everywhere, /proc and read-only mounts included: try it
        os.rmdir(tempfile.mkdtemp(prefix=".fxt-probe-", dir=ancestor))
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise PermissionError(
            f"{ancestor} is not writable ({reason}), so {path} cannot be created"
        ) from None


def save_figure(fig, path) -> None:
    """Save a matplotlib ``fig`` as PNG at 120 dpi."""
    fig.savefig(path, dpi=120)


def save_all(figures: dict, out_dir) -> list:
    """Draw and save each ``{file name: () -> Figure}``; returns the names written.

    A figure that cannot be drawn (say, an initial state of 1e308 that no axis can span) is a
    warning, never an error: the data it would have shown are already written. Under
    ``jax.distributed`` only process 0 draws.
    """
    if not is_writer():
        return list(figures)
    written = []
    for name, make in figures.items():
        try:
            save_figure(make(), os.path.join(out_dir, name))
            written.append(name)
        except Exception as exc:  # noqa: BLE001 -- any drawing failure must not lose the results
            warnings.warn(f"figure {name} not drawn: {type(exc).__name__}: {exc}", stacklevel=2)
    return written
