"""The C compiler of an export's checks and of its FMU's binary.

The compiler is the one named (``--cc``), else ``$CC``, else the first of cc, gcc, clang on
the PATH (:func:`find_compiler`; :class:`NoCompiler` when there is none), and every program
is compiled with :data:`CFLAGS` (:func:`compile_c`; :class:`CheckFailed` with the
compiler's first complaint when it refuses).
"""

from __future__ import annotations

import os
import shutil
import subprocess

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
COMPILERS = ("cc", "gcc", "clang")


class NoCompiler(RuntimeError):
    """No C compiler was found (exit 2 on the command line)."""


class CheckFailed(RuntimeError):
    """A program did not compile, did not run, or the golden test failed (exit 1)."""


def find_compiler(compiler: str | None = None) -> str:
    """The C compiler to use (module docstring); NoCompiler if none is found."""
    candidates = [compiler] if compiler else ([os.environ["CC"]] if os.environ.get("CC") else [])
    candidates = candidates or list(COMPILERS)
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    tried = ", ".join(candidates)
    raise NoCompiler(
        f"no C compiler found (tried {tried}); install one (gcc or clang) or name it with --cc "
        "or $CC"
    )


def compile_c(compiler, sources, output, include_dir, defines=(), extra=()) -> None:
    """Compile ``sources`` into ``output`` with :data:`CFLAGS`; CheckFailed with the first
    diagnostic line when the compiler refuses."""
    cmd = [compiler, *CFLAGS, *defines, *extra, "-I", os.fspath(include_dir), *sources]
    cmd += ["-o", os.fspath(output), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        lines = [ln for ln in (done.stderr + done.stdout).splitlines() if ln.strip()]
        first = next((ln for ln in lines if "error" in ln or "warning" in ln), None)
        raise CheckFailed(
            f"{os.path.basename(compiler)} refused {os.path.basename(sources[0])}: "
            f"{first or (lines[0] if lines else 'exit status ' + str(done.returncode))}"
        )
