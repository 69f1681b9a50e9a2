"""``DIR/<prefix>.fmu``: the exported controller as an FMI 2.0 Co-Simulation FMU.

The FMU holds ``modelDescription.xml`` (:mod:`fxt_jax.export.fmu_xml`), the sources
(``sources/<prefix>_fmu.c``, the one generic wrapper of :mod:`fxt_jax.export.c_fmu`, and
``sources/<prefix>_controller.h``, listed in ``<SourceFiles>``) and, where a C compiler and
the FMI 2 headers are found, a binary for this platform
(``binaries/<platform>/<prefix>.so``), compiled with the export's flags
(``-std=c99 -O2 -Wall -Wextra -Werror -pedantic``, plus ``-shared -fPIC``). The FMI 2
headers (2-clause BSD, the Modelica Association's) are the ones FMPy ships; they are used
at build time only and are not copied into the FMU (importers that build from sources
bring their own). Without a compiler or without FMPy the FMU is written source-only, and
:class:`FMUBuild` says why.

Variables (value references in parentheses; n the order):

* inputs ``y[1]`` .. ``y[n]`` (1..n), the measured state, start values the set's x0;
* outputs ``u`` (n+1), ``u_command`` (n+2), ``saturated`` (n+3, Boolean), each depending on
  every y (direct feedthrough); with a delay of d periods ``u`` is the command to send, and
  ``u_acting`` (n+4) the control acting over the current period, which depends on no input;
* fixed parameters (n+4 ..., n+5 ... with a delay): ``Tc``, ``u_max`` (with a limit), the
  gains of the set under
  their keys (``psi``, ``kappa[1]``, ``fuzzy.width``; ``gains.kp``), then ``anti_windup``
  (Boolean, with a limit). They are baked into the controller: setting one to another value
  is refused;
* locals ``state.<name>``: the controller's state at the communication point, the golden
  file's columns (``state.psi_hat[1]``, ``state.chi_hat``, ``state.z``, ...).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import struct
import sys
import tempfile
import uuid
import zipfile
from typing import NamedTuple

from fxt_jax.export.c_fmu import fmu_source
from fxt_jax.export.fmu_xml import model_description, reference_clashes, variables

#: where FMI 2 puts a binary, per platform (64-bit only), and the library's suffix
PLATFORMS = {"linux": ("linux64", ".so"), "darwin": ("darwin64", ".dylib")}


#: units of the built-in plants: (unit of each y_i, unit of u), FMI unit names
class FMUBuild(NamedTuple):
    """What :func:`write_fmu` wrote: the FMU's path, its GUID, the platform folder of its
    binary (None: source-only) and one line on the binary (built, or why not)."""

    path: str
    guid: str
    platform: str | None
    note: str


def platform() -> tuple[str, str] | None:
    """(FMI 2 platform folder, library suffix) of this machine, or None (32-bit, Windows:
    no binary is built there)."""
    if struct.calcsize("P") != 8:
        return None
    for key, value in PLATFORMS.items():
        if sys.platform.startswith(key):
            return value
    return None


def fmi2_headers() -> str | None:
    """The folder of FMPy's FMI 2 headers (``fmi2Functions.h`` ...), or None without FMPy."""
    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.submodule_search_locations:
        return None
    folder = os.path.join(list(spec.submodule_search_locations)[0], "c-code")
    return folder if os.path.isfile(os.path.join(folder, "fmi2Functions.h")) else None


def fmu_guid(*texts: str) -> str:
    """A GUID that is a function of the FMU's contents (the same export, the same GUID)."""
    digest = hashlib.sha256("\0".join(texts).encode("utf-8")).hexdigest()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"fxt-export:{digest}")) + "}"


def build_binary(sources_dir: str, prefix: str, out_path: str, compiler: str) -> None:
    """Compile ``sources_dir/<prefix>_fmu.c`` into the shared library ``out_path`` with the
    export's flags, against FMPy's FMI 2 headers (CheckFailed if the compiler refuses)."""
    from fxt_jax.export.cc import compile_c

    headers = fmi2_headers()
    source = os.path.join(sources_dir, f"{prefix}_fmu.c")
    compile_c(compiler, [source], out_path, sources_dir, (), ("-shared", "-fPIC", "-I", headers))


def write_fmu(
    path,
    *,
    header: str,
    params,
    control_period: float,
    u_max=None,
    anti_windup: bool = True,
    prefix: str = "fxt",
    source: str = "a parameter set",
    version: str = "unknown",
    stop_time: float = 10.0,
    compiler: str | None = None,
    delay: int = 0,
) -> FMUBuild:
    """Write the FMU of an export to ``path`` (module docstring).

    Args:
      path: the ``.fmu`` file to write.
      header: the text of ``<prefix>_controller.h``.
      params, control_period, u_max, anti_windup, prefix: the export's.
      source, version: for the model's description.
      stop_time: the default experiment's stop time (the golden runs' horizon).
      compiler: the C compiler (:func:`fxt_jax.export.cc.find_compiler`'s rules).
      delay: the header's ``FXT_DELAY`` (with one, the output ``u_acting``).

    Raises:
      CheckFailed: the compiler refused the wrapper (a bug of this package: nothing is
        written).
    """
    from fxt_jax.export.cc import NoCompiler, find_compiler

    variables_ = variables(params, control_period, u_max, anti_windup, delay)
    params_ = [(v.name, v.start) for v in variables_ if v.causality == "parameter"]
    real_params = [(name, value) for name, value in params_ if not isinstance(value, bool)]
    y_start = [v.start for v in variables_ if v.causality == "input"]
    files = [f"{prefix}_fmu.c", f"{prefix}_controller.h"]
    kind = params.controller
    limit = f"|u| <= {float(u_max):g}" if u_max is not None else "no actuator limit"
    latency = f", delay {delay} periods" if delay else ""
    description = (
        f"fxt-jax {kind} controller from {source}: Tc = {float(control_period):g} s, "
        f"{limit}{latency}"
    )

    def wrapper(guid):
        return fmu_source(
            prefix,
            kind,
            guid=guid,
            control_period=control_period,
            parameters=real_params,
            y_start=y_start,
            version=version,
        )

    def xml(guid):
        return model_description(
            variables_,
            model_identifier=prefix,
            guid=guid,
            description=description,
            version=version,
            sources=[files[0]],
            control_period=control_period,
            stop_time=stop_time,
        )

    guid = fmu_guid(header, wrapper("@GUID@"), xml("@GUID@"))
    contents = {
        "modelDescription.xml": xml(guid),
        f"sources/{files[0]}": wrapper(guid),
        f"sources/{files[1]}": header,
    }
    where, note = platform(), None
    try:
        cc = find_compiler(compiler)
    except NoCompiler:
        cc, note = None, "source-only: no C compiler found (install gcc or clang, or set $CC)"
    if where is None:
        note = f"source-only: no binary is built on {sys.platform} (Linux and macOS only)"
    elif cc and fmi2_headers() is None:
        note = "source-only: the FMI 2 headers come with FMPy (pip install -e '.[fmu]')"
    binary = None
    with tempfile.TemporaryDirectory(prefix="fxt-fmu-") as build:
        sources = os.path.join(build, "sources")
        os.makedirs(sources)
        for name in files:
            with open(os.path.join(sources, name), "w", encoding="utf-8") as fh:
                fh.write(contents[f"sources/{name}"])
        if note is None:
            folder, suffix = where
            library = os.path.join(build, prefix + suffix)
            build_binary(sources, prefix, library, cc)
            with open(library, "rb") as fh:
                binary = (f"binaries/{folder}/{prefix}{suffix}", fh.read())
            note = f"binary for {folder} built with {os.path.basename(cc)}"
        _zip(path, contents, binary)
    return FMUBuild(os.fspath(path), guid, where[0] if binary else None, note)


def _zip(path, contents: dict, binary) -> None:
    """The FMU archive: text files, then the binary; fixed timestamps (the same export, the
    same archive, up to the compiler's output)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, text in contents.items():
            info = zipfile.ZipInfo(name, (1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, text.encode("utf-8"))
        if binary:
            info = zipfile.ZipInfo(binary[0], (1980, 1, 1, 0, 0, 0))
            info.compress_type, info.external_attr = zipfile.ZIP_DEFLATED, 0o755 << 16
            zf.writestr(info, binary[1])


def archive_problem(path) -> str | None:
    """Why the file at ``path`` is no readable zip archive (an FMU is one), or why its model
    description is not the export's (variables sharing a value reference:
    :func:`fxt_jax.export.fmu_xml.reference_clashes`, which FMPy's validator passes), or None."""
    import zlib

    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
    except (zipfile.BadZipFile, EOFError, OSError, zlib.error) as exc:
        return f"not a readable zip archive (empty, cut short or not an FMU: {exc})"
    if bad:
        return f"a damaged zip archive ({bad} fails its CRC)"
    clashes = reference_clashes(path)
    return f"not the export's: {'; '.join(clashes)}" if clashes else None
