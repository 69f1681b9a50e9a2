"""Compile and run an export: the golden test, the timing, and the C controller from Python.

* :func:`check_export` (``fxt export --check DIR``): compiles the test and timing programs
  with ``cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic`` (in a temporary folder: DIR is
  only read), runs both, and returns their numbers; for an export with an FMU, also the
  checks of :mod:`fxt_jax.export.fmu_check` (FMPy's validator, the golden replay through
  the FMU, the FMU closed with the plant), or why they were not run.
* :class:`CController`: the exported header compiled into a shared library and called
  through ctypes, with the numpy :class:`~fxt_jax.export.controller.Controller`'s
  interface (``reset(y0)``, ``step(y) -> u``), so the C code itself can be closed with the
  plant (:func:`fxt_jax.export.closed_loop.close_loop`).

The compiler is ``compiler`` if given, else ``$CC``, else the first of cc, gcc, clang on
the PATH; :class:`NoCompiler` when there is none.
"""

from __future__ import annotations

import ctypes
import os
import subprocess
import tempfile
from typing import NamedTuple

import numpy as np

from fxt_jax.export.cc import (  # noqa: F401 (re-exported: the check's compiler)
    CFLAGS,
    COMPILERS,
    CheckFailed,
    NoCompiler,
    compile_c,
    find_compiler,
)
from fxt_jax.export.controller import ControllerState
from fxt_jax.export.manifest import (  # noqa: F401 (read_manifest: re-exported)
    MANIFEST,
    ManifestError,
    delay,
    promised,
    read_manifest,
)


class TestResult(NamedTuple):
    """What the golden test program printed (``RESULT`` line); ``delay``: the header's
    ``FXT_DELAY``."""

    real: str
    delay: int
    periods: int
    runs: int
    saturated: int
    flags_differ: int
    max_rel_u: float
    max_rel_state: float
    tolerance: float
    state_tolerance: float
    passed: bool
    line: str


class TimingResult(NamedTuple):
    """ns per ``fxt_step`` (each includes one clock read, about ``clock_ns``)."""

    real: str
    steps: int
    min_ns: int
    median_ns: int
    max_ns: int
    p99_ns: int
    clock_ns: int
    period_ns: float
    line: str

    @property
    def fraction_median(self) -> float:
        return self.median_ns / self.period_ns

    @property
    def fraction_max(self) -> float:
        return self.max_ns / self.period_ns


class CheckResult(NamedTuple):
    """What :func:`check_export` found; ``saturation`` is the manifest's record of whether
    the golden runs reach the limit (None without a limit)."""

    directory: str
    compiler: str
    test: TestResult
    timing: TimingResult | None
    saturation: dict | None = None
    fmu: object = None  # fxt_jax.export.fmu_check.FMUCheck when the export has an FMU


def macro_defines(manifest: dict, real: str) -> list[str]:
    return [f"-D{manifest['prefix'].upper()}_USE_FLOAT={1 if real == 'float' else 0}"]


def _result_fields(stdout: str) -> dict:
    line = next((ln for ln in stdout.splitlines() if ln.startswith("RESULT ")), None)
    if line is None:
        raise CheckFailed(f"no RESULT line in the program's output: {stdout.strip()[:200]!r}")
    return dict(item.split("=", 1) for item in line.split()[1:])


def _run(args, timeout) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise CheckFailed(f"{os.path.basename(args[0])} ran past {timeout} s") from None


def check_export(
    directory,
    real: str | None = None,
    compiler: str | None = None,
    *,
    steps: int = 100_000,
    timeout: float = 300.0,
    timing: bool = True,
    fmu: bool = True,
) -> CheckResult:
    """Compile and run the golden test (and the timing) of the export in ``directory``.

    Args:
      directory: a folder written by ``fxt export``.
      real: ``"double"`` or ``"float"`` (default: the export's own).
      compiler: the C compiler (module docstring).
      steps: timed steps (10^5).
      timing: also compile and run the timing program.
      fmu: also check the export's FMU, if it has one (:mod:`fxt_jax.export.fmu_check`).

    Raises:
      ValueError: ``directory`` is not an export. NoCompiler: no compiler.
      CheckFailed: a program did not compile or run. (A failed comparison is returned, with
        ``test.passed`` False.)
    """
    directory = os.path.abspath(os.fspath(directory))
    manifest = read_manifest(directory)
    real = real or manifest["real"]
    files = manifest["files"]
    golden = os.path.join(directory, files["golden"])
    table = check_golden(golden, manifest)
    if fmu and "fmu" in files and not os.path.isfile(os.path.join(directory, files["fmu"])):
        raise ManifestError(f"{directory}/{files['fmu']}: missing (export.json names it)")
    cc = find_compiler(compiler)
    defines = macro_defines(manifest, real)
    with tempfile.TemporaryDirectory(prefix="fxt-check-") as build:
        test_exe = os.path.join(build, "test")
        compile_c(cc, [os.path.join(directory, files["test"])], test_exe, directory, defines)
        done = _run([test_exe, golden], timeout)
        if done.returncode not in (0, 1):
            raise CheckFailed(
                f"the test program exited {done.returncode}: {done.stderr.strip()[:200]}"
            )
        f = _result_fields(done.stdout)
        test = TestResult(
            real=f["real"],
            delay=int(f["delay"]),
            periods=int(f["periods"]),
            runs=int(f["runs"]),
            saturated=int(f["saturated"]),
            flags_differ=int(f["flags_differ"]),
            max_rel_u=float(f["max_rel_u"]),
            max_rel_state=float(f["max_rel_state"]),
            tolerance=float(f["tolerance"]),
            state_tolerance=float(f["state_tolerance"]),
            passed=f["pass"] == "1" and done.returncode == 0,
            line=done.stdout.splitlines()[0],
        )
        if test.delay != delay(manifest):
            raise CheckFailed(
                f"the header's delay is {test.delay} periods (FXT_DELAY); {MANIFEST} promises "
                f"{delay(manifest)}"
            )
        covered = (test.runs, test.periods, test.saturated)
        if covered != promised(manifest):
            raise CheckFailed(
                f"the test program compared {_coverage(covered)}; {MANIFEST} promises "
                f"{_coverage(promised(manifest))}"
            )
        timed = None
        if timing:
            time_exe = os.path.join(build, "time")
            compile_c(cc, [os.path.join(directory, files["timing"])], time_exe, directory, defines)
            done = _run([time_exe, golden, str(int(steps))], timeout)
            if done.returncode != 0:
                raise CheckFailed(
                    f"the timing program exited {done.returncode}: {done.stderr.strip()[:200]}"
                )
            f = _result_fields(done.stdout)
            timed = TimingResult(
                real=f["real"],
                steps=int(f["steps"]),
                min_ns=int(f["min_ns"]),
                median_ns=int(f["median_ns"]),
                max_ns=int(f["max_ns"]),
                p99_ns=int(f["p99_ns"]),
                clock_ns=int(f["clock_ns"]),
                period_ns=float(f["period_ns"]),
                line=done.stdout.splitlines()[0],
            )
    fmu_result = None
    if fmu and "fmu" in files:
        from fxt_jax.export.fmu_check import check_fmu

        fmu_result = check_fmu(directory, manifest, table, cc)
    return CheckResult(directory, cc, test, timed, manifest.get("saturation"), fmu_result)


def _coverage(counts) -> str:
    runs, periods, saturated = counts
    return f"{periods} periods in {runs} runs ({saturated} saturated)"


def check_golden(path, manifest) -> dict:
    """The golden file ``path`` read row by row (GoldenError, a ValueError naming the file and
    the line, for a malformed one) and compared with what the manifest promises: each run's
    periods and saturated periods, and with a delay d that each run's acting control is 0
    for its first d periods and then exactly the command sent d periods earlier (CheckFailed
    otherwise). Returns its table (``golden.read_text``)."""
    from fxt_jax.export import golden

    d = delay(manifest)
    columns = golden.signal_columns(manifest["n"], d)
    try:
        table = golden.read_text(path, [*columns, *manifest["state_columns"]])
    except FileNotFoundError:
        raise golden.GoldenError(f"{path}: missing (export.json names it)") from None
    runs = manifest["runs"]
    held = [
        (int((table["run"] == k).sum()), int(table["saturated"][table["run"] == k].sum()))
        for k in range(int(table["run"].max()) + 1)
    ]
    want = [(r["periods"], r["saturated_periods"]) for r in runs]
    if held != want:
        raise CheckFailed(
            f"{os.path.basename(path)} holds {_runs(held)}; {MANIFEST} promises {_runs(want)}: "
            "a check of this file would not cover the export's golden vectors"
        )
    for k in range(len(held) if d else 0):
        sent, acting = table["u"][table["run"] == k], table["u_acting"][table["run"] == k]
        if np.any(acting[:d] != 0) or np.any(acting[d:] != sent[:-d]):
            raise CheckFailed(
                f"{os.path.basename(path)}: run {k}'s u_acting is not u delayed by {d} periods: "
                f"the golden vectors are not of the delay {MANIFEST} promises"
            )
    return table


def _runs(pairs) -> str:
    """``2 runs: 1001 periods (0 saturated), 1001 (18 saturated)``"""
    each = ", ".join(
        f"{p} {'periods ' if k == 0 else ''}({s} saturated)" for k, (p, s) in enumerate(pairs)
    )
    return f"{len(pairs)} run{'s' if len(pairs) != 1 else ''}: {each}"


_ABI = r"""#include "fxt_controller.h"
int fxt__abi_size(void) { return (int)sizeof(fxt_controller); }
void fxt__abi_init(void *c, const FXT_REAL *y0) { fxt_init((fxt_controller *)c, y0); }
FXT_REAL fxt__abi_step(void *c, const FXT_REAL *y) { return fxt_step((fxt_controller *)c, y); }
int fxt__abi_saturated(const void *c) { return ((const fxt_controller *)c)->saturated; }
FXT_REAL fxt__abi_u_command(const void *c) { return ((const fxt_controller *)c)->u_command; }
FXT_REAL fxt__abi_u_acting(const void *c) { return ((const fxt_controller *)c)->u_acting; }
void fxt__abi_state(const void *c, FXT_REAL *out) {
    const fxt_controller *s = (const fxt_controller *)c;
@STATE@
}
"""
#: the body of fxt__abi_state: the state as one vector, per controller
_ABI_STATE = {
    "paper": """    int i, k = 0;
    for (i = 0; i < FXT_RULES_TOTAL; ++i) out[k++] = s->theta_hat[i];
    for (i = 0; i < FXT_N; ++i) out[k++] = s->psi_hat[i];
    for (i = 0; i < FXT_N; ++i) out[k++] = s->phi[i];
    out[k] = s->chi_hat;""",
    "pid": "    out[0] = s->z;",
    "adrc": "    int i;\n    for (i = 0; i <= FXT_N; ++i) out[i] = s->zhat[i];",
    "sta": "    out[0] = s->v;",
}


class CController:
    """The exported C controller in this process (ctypes), with ``reset(y0)``/``step(y)``.

    Args:
      directory: an export folder (its header and ``export.json``).
      real: ``"double"`` or ``"float"`` (default: the export's own).
      compiler: the C compiler (module docstring); the library is built with :data:`CFLAGS`
        plus ``-shared -fPIC``.
    """

    def __init__(self, directory, real: str | None = None, compiler: str | None = None):
        from fxt_jax.export.c_code import renamed

        directory = os.path.abspath(os.fspath(directory))
        manifest = read_manifest(directory)
        self.real = real or manifest["real"]
        self.n, self.rules = int(manifest["n"]), [int(r) for r in manifest["rules"]]
        self.controller = manifest.get("controller", "fixed-time")
        kind = self.controller if self.controller in _ABI_STATE else "paper"
        self._ctype = ctypes.c_float if self.real == "float" else ctypes.c_double
        self._dtype = np.float32 if self.real == "float" else np.float64
        prefix = manifest["prefix"]
        with tempfile.TemporaryDirectory(prefix="fxt-abi-") as build:
            source = os.path.join(build, "abi.c")
            with open(source, "w", encoding="utf-8") as fh:
                fh.write(renamed(_ABI.replace("@STATE@", _ABI_STATE[kind]), prefix))
            library = os.path.join(build, "libfxt_abi.so")
            compile_c(
                find_compiler(compiler),
                [source],
                library,
                directory,
                macro_defines(manifest, self.real),
                ("-shared", "-fPIC"),
            )
            self._lib = ctypes.CDLL(library)  # loaded: the file may go
        fn = lambda name: getattr(self._lib, f"{prefix}__abi_{name}")  # noqa: E731
        self._size, self._init, self._step = fn("size"), fn("init"), fn("step")
        self._saturated, self._u_command, self._u_acting, self._state = (
            fn("saturated"),
            fn("u_command"),
            fn("u_acting"),
            fn("state"),
        )
        self._step.restype = self._u_command.restype = self._u_acting.restype = self._ctype
        self._buffer = ctypes.create_string_buffer(int(self._size()))
        self._ready = False

    def _array(self, y):
        y = np.ascontiguousarray(np.asarray(y, np.float64).reshape(-1), self._dtype)
        if y.shape != (self.n,):
            raise ValueError(f"expected {self.n} values, one per state, got shape {y.shape}")
        return y, y.ctypes.data_as(ctypes.POINTER(self._ctype))

    def reset(self, y0) -> None:
        y, ptr = self._array(y0)
        self._init(self._buffer, ptr)
        self._ready = True

    def step(self, y) -> float:
        if not self._ready:
            raise RuntimeError("CController.step before reset(y0)")
        y, ptr = self._array(y)
        return float(self._step(self._buffer, ptr))

    @property
    def saturated(self) -> bool:
        return bool(self._saturated(self._buffer))

    @property
    def u_command(self) -> float:
        return float(self._u_command(self._buffer))

    @property
    def u_acting(self) -> float:
        return float(self._u_acting(self._buffer))

    @property
    def state(self):
        """The state as the numpy Controller's (``ControllerState``; for a baseline its
        ``PIDState``, ``ADRCState`` or ``STAState``)."""
        if self.controller in _ABI_STATE:
            from fxt_jax.export import baselines

            size = self.n + 1 if self.controller == "adrc" else 1
            out = np.zeros(size, self._dtype)
            self._state(self._buffer, out.ctypes.data_as(ctypes.POINTER(self._ctype)))
            if self.controller == "adrc":
                return baselines.ADRCState(out)
            kind = baselines.PIDState if self.controller == "pid" else baselines.STAState
            return kind(out[0])
        total = sum(self.rules)
        out = np.zeros(total + 2 * self.n + 1, self._dtype)
        self._state(self._buffer, out.ctypes.data_as(ctypes.POINTER(self._ctype)))
        splits = np.cumsum(self.rules)[:-1]
        return ControllerState(
            theta_hat=tuple(np.split(out[:total], splits)),
            psi_hat=out[total : total + self.n],
            phi=out[total + self.n : total + 2 * self.n],
            chi_hat=out[-1],
        )
