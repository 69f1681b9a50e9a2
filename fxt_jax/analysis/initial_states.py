"""How initial states are drawn: box, ball or shell, grid, or a file.

Samples are drawn on the host from ``numpy.random.default_rng(seed)`` before any chunking,
so the same seed gives the same samples whatever the chunk size or device count.
"""

from __future__ import annotations

import dataclasses
import io
import math
import warnings

import numpy as np

from fxt_jax.errors import InputError, choice, finite_number, require, whole_number

KINDS = ("box", "ball", "grid", "file")
MAX_SAMPLES = 10_000_000  # more initial states than this in one request is refused
MAX_X0_FILE_BYTES = 256 * 2**20  # 10^7 states of 3 values in .npy; a CSV of 10^6 rows


@dataclasses.dataclass(frozen=True)
class Sampling:
    """How initial states are drawn (validated on construction).

    Attributes:
      kind: ``box`` (uniform in [-r1, r1]^n), ``ball`` (uniform in the shell
        r0 <= ||x|| <= r1; r0 = 0 is the ball), ``grid`` (``per_axis`` points per axis on
        [-r1, r1]^n) or ``file`` (rows of ``path``).
      r1: half-width of the box, outer radius of the ball, half-width of the grid (> 0).
      r0: inner radius of the shell, 0 <= r0 < r1.
      per_axis: grid points per axis (>= 2, grid only).
      path: CSV or .npy file (file only).
    """

    kind: str = "box"
    r1: float = 1.0
    r0: float = 0.0
    per_axis: int = 0
    path: str = ""

    def __post_init__(self):
        choice("Sampling.kind", self.kind, KINDS)
        if self.kind == "file":
            require(
                bool(self.path), "Sampling.path", self.path, "a file of initial states is needed"
            )
            return
        object.__setattr__(self, "r1", finite_number("Sampling.r1", self.r1))
        object.__setattr__(self, "r0", finite_number("Sampling.r0", self.r0))
        require(self.r1 > 0, "Sampling.r1", self.r1, "must be > 0")
        if self.kind == "ball":
            require(
                0 <= self.r0 < self.r1,
                "Sampling.r0",
                self.r0,
                f"must satisfy 0 <= r0 < r1 = {self.r1:g}",
            )
        if self.kind == "grid":
            whole_number("Sampling.per_axis", self.per_axis, 2)

    def count(self, n: int, requested: int) -> int | None:
        """How many states :func:`sample_initial_states` will return (None for a file)."""
        if self.kind == "grid":
            return self.per_axis**n
        if self.kind == "file":
            return None
        return requested


def norms(x) -> np.ndarray:
    """||x|| of each row (last axis) of ``x``, without overflow or underflow: rows of 1e200
    have norms of about 1e200, not inf, and rows of 1e-300 not 0 (such rows are scaled by
    their largest entry; other rows are ``np.linalg.norm``'s, to the last bit)."""
    x = np.asarray(x, np.float64)
    with np.errstate(all="ignore"):
        plain = np.linalg.norm(x, axis=-1)
        scale = np.max(np.abs(x), axis=-1) if x.shape[-1] else np.zeros(x.shape[:-1])
        redo = np.isfinite(scale) & (~np.isfinite(plain) | ((plain < 1e-150) & (scale > 0)))
        if np.any(redo):
            safe = np.where(redo, scale, 1.0)[..., None]
            scaled = safe[..., 0] * np.sqrt(np.sum(np.square(x / safe), axis=-1))
            plain = np.where(redo, scaled, plain)
    return plain


def check_request(sampling: Sampling, n: int, count: int, seed: int) -> None:
    """Refuse a bad sample count or seed before anything is drawn (a file is read later)."""
    if sampling.kind in ("box", "ball"):
        whole_number("count", count, 1)
    total = sampling.count(n, count)
    if sampling.kind == "grid":  # N^n states: the grid's N is the number to change
        require(
            total <= MAX_SAMPLES,
            "Sampling.per_axis",
            sampling.per_axis,
            f"N = {sampling.per_axis} points per axis gives {total} initial states in {n} "
            f"dimensions; at most {MAX_SAMPLES:.0e} per run (N <= "
            f"{math.floor(MAX_SAMPLES ** (1 / n) + 1e-9)})",
        )
    require(
        total is None or total <= MAX_SAMPLES,
        "count",
        total,
        f"at most {MAX_SAMPLES:.0e} initial states per run",
    )
    whole_number("seed", seed, 0, 2**63 - 1)


def check_below_blowup(sampling: Sampling, blowup: float) -> None:
    """InputError naming ``Sampling.r1`` unless the region lies below the blow-up level
    (``SimOptions.blowup``): a state component beyond it counts as diverged, so a box, grid
    or ball reaching it would start its states diverged, and say nothing about the loop. A
    file's rows are states the user chose, reported as they are (diverged at t0 if so)."""
    if sampling.kind == "file":
        return
    require(
        sampling.r1 < blowup,
        "Sampling.r1",
        sampling.r1,
        f"must be < the blow-up level {blowup:g} (the region lies below it: a state beyond "
        "it counts as diverged at t0)",
    )


def sample_initial_states(sampling: Sampling, n: int, count: int, seed: int) -> np.ndarray:
    """Initial states, shape (N, n) float64, reproducible from ``seed``.

    ``count`` is the number of samples for box and ball; a grid has ``per_axis**n`` and a
    file its rows.
    """
    check_request(sampling, n, count, seed)
    rng = np.random.default_rng(seed)
    # 2 r1 and r1^n leave the float range for a huge or tiny region (--ball 1e200, 1e-300):
    # such regions are drawn on the unit scale and multiplied by r1 (the same distribution;
    # ordinary regions keep the formulas, and so their exact numbers)
    huge = sampling.kind != "file" and abs(n * math.log(sampling.r1)) > 600
    if sampling.kind == "box":
        if huge:
            return sampling.r1 * rng.uniform(-1.0, 1.0, size=(count, n))
        return rng.uniform(-sampling.r1, sampling.r1, size=(count, n))
    if sampling.kind == "ball":
        direction = rng.standard_normal((count, n))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        # radius with density proportional to r^(n-1) between r0 and r1 (uniform in volume)
        u = rng.uniform(size=(count, 1))
        if huge:
            inner = (sampling.r0 / sampling.r1) ** n
            return direction * (sampling.r1 * (inner + u * (1.0 - inner)) ** (1.0 / n))
        radius = (sampling.r0**n + u * (sampling.r1**n - sampling.r0**n)) ** (1.0 / n)
        return direction * radius
    if sampling.kind == "grid":
        if huge:
            axis = sampling.r1 * np.linspace(-1.0, 1.0, sampling.per_axis)
        else:
            axis = np.linspace(-sampling.r1, sampling.r1, sampling.per_axis)
        mesh = np.meshgrid(*([axis] * n), indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=1)
    return load_x0_file(sampling.path, n)


_NOT_REAL = {"b": "true/false values", "c": "complex values", "m": "times", "M": "dates"}


def load_x0_file(path: str, n: int) -> np.ndarray:
    """Initial states from a CSV (comma-separated, '#' comments) or .npy file, one per row."""
    npy = str(path).endswith(".npy")
    try:  # read at most the cap: /dev/zero or a wrong file must not be read without end
        with open(path, "rb") as fh:
            raw = fh.read(MAX_X0_FILE_BYTES + 1)
    except OSError as exc:
        raise InputError(
            "Sampling.path", str(path), f"cannot read ({exc.strerror or exc})"
        ) from None
    require(
        len(raw) <= MAX_X0_FILE_BYTES,
        "Sampling.path",
        str(path),
        f"larger than {MAX_X0_FILE_BYTES // 2**20} MiB: not a table of initial states",
    )
    if not npy and not raw.strip(b" \t\r\n"):  # one line, not numpy's warning and an error
        raise InputError("Sampling.path", str(path), "is empty: expected one initial state per row")
    try:
        if npy:
            data = np.load(io.BytesIO(raw), allow_pickle=False)
        else:
            with warnings.catch_warnings():  # a file of comments only: "no data", said once
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(io.StringIO(raw.decode("utf-8")), delimiter=",", ndmin=2)
    except OSError as exc:
        raise InputError(
            "Sampling.path", str(path), f"cannot read ({exc.strerror or exc})"
        ) from None
    except (ValueError, UnicodeDecodeError) as exc:
        why = f"not a table of numbers ({str(exc).splitlines()[0][:200]})"
        if npy:  # numpy's reason speaks of pickles and allow_pickle: not the user's concern
            why = "not a .npy array of numbers (numpy.save's format)"
        raise InputError("Sampling.path", str(path), why) from None
    kind = np.asarray(data).dtype.kind  # a .npy file keeps its dtype: only real numbers
    require(
        kind in "iuf",
        "Sampling.path",
        str(path),
        f"holds {_NOT_REAL.get(kind, 'values that are not numbers')}: expected real numbers",
    )
    data = np.asarray(data, dtype=np.float64)
    if data.ndim == 1:
        data = data[None, :]
    require(data.size > 0, "Sampling.path", str(path), "holds no initial states (no rows)")
    require(
        data.ndim == 2 and data.shape[1] == n and data.shape[0] > 0,
        "Sampling.path",
        str(path),
        f"expected rows of {n} values (one initial state each), got shape {data.shape}",
    )
    require(
        bool(np.all(np.isfinite(data))), "Sampling.path", str(path), "contains non-finite values"
    )
    require(
        data.shape[0] <= MAX_SAMPLES, "Sampling.path", str(path), f"at most {MAX_SAMPLES:.0e} rows"
    )
    return data
