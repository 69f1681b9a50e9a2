"""The golden file (``golden.txt``): its columns, how :func:`to_text` writes the runs of
:mod:`fxt_jax.export.golden` and how :func:`read_text` reads one back, every row checked.

One row per control period of every run: ``run``, ``t``, the measurement ``y_1..y_n``, the
command ``u`` (the one sent, with a delay), ``saturated``, with a delay ``u_acting`` (the
control acting over the period), then the controller's state before the period's step
(:func:`state_layout`), numbers in ``%.17g``.
"""

from __future__ import annotations

import math

import numpy as np


def state_layout(controller: str, n: int) -> tuple:
    """(name, width) of the controller state a golden file stores, in column order (width None
    for a scalar): the names of the stored trajectory's signals (``Controller.record``)."""
    if controller == "pid":
        return (("z", None),)
    if controller == "adrc":
        return (("zhat", n + 1),)
    if controller == "sta":
        return (("v", None),)
    return (("psi_hat", n), ("phi", n), ("chi_hat", None), ("theta_norm", n))


def state_columns(state: dict) -> list[str]:
    names = []
    for name, values in state.items():
        width = np.shape(values)[1] if np.ndim(values) == 2 else None
        names += [name] if width is None else [f"{name}_{i + 1}" for i in range(width)]
    return names


def columns(n: int, controller: str = "fixed-time", delay: int = 0) -> list[str]:
    """The column names of a golden file for order n and ``controller``: run, t, y_1..y_n, u,
    saturated, u_acting (with a delay), then the state of :func:`state_layout`."""
    state = []
    for name, width in state_layout(controller, n):
        state += [name] if width is None else [f"{name}_{i + 1}" for i in range(width)]
    return [*signal_columns(n, delay), *state]


def signal_columns(n: int, delay: int = 0) -> list[str]:
    """The columns before the state: run, t, y_1..y_n, u, saturated, u_acting (with a delay)."""
    acting = ["u_acting"] if delay else []
    return ["run", "t", *(f"y_{i + 1}" for i in range(n)), "u", "saturated", *acting]


def to_text(runs, header_lines=()) -> str:
    """The golden file of ``runs`` (:class:`~fxt_jax.export.golden.GoldenRun`): ``#`` comment
    lines, then one row per period of every run, numbers in ``%.17g`` (each float64 reads back
    exactly)."""
    n = runs[0].y.shape[1]
    lines = [f"# {line}" for line in header_lines]
    for k, run in enumerate(runs):
        s = run.summary
        lines.append(
            f"# run {k}: {run.label}, x0 = {run.x0.tolist()}, {len(run.t)} periods, "
            f"{int(run.saturated.sum())} saturated; JAX: {s['status']}, settling time "
            f"{s['settling_time']:.6g} s, peak |u| {s['peak_u']:.6g}"
        )
    delayed = runs[0].u_acting is not None
    names = [*signal_columns(n, delayed), *state_columns(runs[0].state)]
    lines.append("# columns: " + " ".join(names))
    for k, run in enumerate(runs):
        state = np.concatenate(
            [np.asarray(v, np.float64).reshape(len(run.t), -1) for v in run.state.values()], 1
        )
        for j in range(len(run.t)):
            acting = [run.u_acting[j]] if delayed else []
            values = [run.t[j], *run.y[j], run.u[j], float(run.saturated[j]), *acting, *state[j]]
            lines.append(f"{k} " + " ".join(f"{float(v):.17g}" for v in values))
    return "\n".join(lines) + "\n"


class GoldenError(ValueError):
    """A golden file that is not what :func:`to_text` writes (bad input: exit 2)."""


def _number(token: str, where: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise GoldenError(f"{where}: {token[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise GoldenError(f"{where}: {token!r} is not a finite number")
    return value


def _rows(path, columns):
    """(names, rows) of a golden file, every row checked: as many numbers as columns, all
    finite, a whole run index that starts at 0 and steps by one, saturated 0 or 1."""
    names, rows, run = None, [], 0
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            where = f"{path}:{lineno}"
            if line.startswith("# columns:"):
                names = line.split(":", 1)[1].split()
                if columns is not None and names != list(columns):
                    raise GoldenError(
                        f"{where}: the columns {' '.join(names)} are not the export's "
                        f"({' '.join(columns)})"
                    )
                if names[:2] != ["run", "t"] or "u" not in names or "saturated" not in names:
                    raise GoldenError(f"{where}: a '# columns:' line without run, t, u, saturated")
                continue
            if line.startswith("#") or not line.strip():
                continue
            if names is None:
                raise GoldenError(f"{where}: a row before the '# columns:' line")
            tokens = line.split()
            if len(tokens) != len(names):
                raise GoldenError(
                    f"{where}: {len(tokens)} values, expected {len(names)} (the columns)"
                )
            row = [_number(token, where) for token in tokens]
            if row[0] not in ((0,) if not rows else (run, run + 1)):
                raise GoldenError(
                    f"{where}: run index {tokens[0]} after {run} (runs are numbered 0, 1, ... "
                    "in order)"
                )
            if row[names.index("saturated")] not in (0, 1):
                raise GoldenError(
                    f"{where}: saturated is 0 or 1, not {tokens[names.index('saturated')]}"
                )
            run = int(row[0])
            rows.append(row)
    if names is None or not rows:
        raise GoldenError(f"{path}: not a golden file (no '# columns:' line or no rows)")
    return names, rows


def read_text(path, columns=None) -> dict:
    """A golden file as arrays: {"run": (R,), "t": (R,), "y": (R, n), "u": (R,), "saturated":
    (R,), "u_acting": (R,) where the file has it (a delayed export's), then each state of the
    file by name: (R,) for a scalar, (R, k) for name_1..name_k}.

    Every row is checked (:class:`GoldenError` naming the file, the line and what is wrong):
    as many finite numbers as columns, runs numbered 0, 1, ... in order, saturated 0 or 1;
    with ``columns``, the file's columns must be exactly those."""
    names, rows = _rows(path, columns)
    table = np.asarray(rows, np.float64)
    n = names.index("u") - 2
    out = {
        "run": table[:, 0].astype(int),
        "t": table[:, 1],
        "y": table[:, 2 : 2 + n],
        "u": table[:, 2 + n],
        "saturated": table[:, 3 + n] > 0,
    }
    first = 4 + n
    if names[first : first + 1] == ["u_acting"]:
        out["u_acting"] = table[:, first]
        first += 1
    groups: dict = {}
    for k, name in enumerate(names[first:], start=first):
        stem, _, index = name.rpartition("_")
        key = stem if index.isdigit() and stem else name
        groups.setdefault(key, []).append((k, key != name))
    for key, cols in groups.items():
        indexed = cols[0][1]
        out[key] = table[:, [k for k, _ in cols]] if indexed else table[:, cols[0][0]]
    return out
