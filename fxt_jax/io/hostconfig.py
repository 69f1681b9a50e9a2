"""XLA settings for this package's workload on CPU, applied before JAX starts.

The closed loop is a few hundred tiny element-wise operations per step. On jaxlib 0.10, XLA:CPU
hands element-wise fusions to YNNPACK by default, which runs each operation as its own kernel;
turning that off lets XLA emit its own fused loops, measured 27% faster on 10^4 samples x 10 s
(``benchmarks/montecarlo_throughput.py``) and a few percent on one trajectory.

The command line also keeps XLA's compiled programs between runs (JAX's persistent
compilation cache, :func:`enable_compilation_cache`): a second ``fxt tune`` skips about 10 s
of compilation, a second ``fxt montecarlo`` or ``fxt simulate`` about 1.5 s.
"""

from __future__ import annotations

import os
from importlib import metadata

YNN_OFF = "--xla_cpu_experimental_ynn_fusion_type="
CACHE_ENV = "FXT_COMPILATION_CACHE"  # a folder, or "off"


def _jaxlib_has_ynn_flag() -> bool:
    """The flag is known to jaxlib 0.10.x (an unknown flag makes XLA abort, so check first)."""
    try:
        major, minor = (int(v) for v in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) == (0, 10)


def configure(host_devices: int | None = None) -> str:
    """Add this package's XLA flags to ``XLA_FLAGS`` and return the result.

    Must run before JAX initialises its backend (before the first computation). Flags the user
    already set are kept and win.

    Args:
      host_devices: expose this many CPU host devices (the Monte-Carlo sample axis is sharded
        over them); None leaves the device count alone.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    extra = []
    if host_devices and "xla_force_host_platform_device_count" not in flags:
        extra.append(f"--xla_force_host_platform_device_count={host_devices}")
    if "xla_cpu_experimental_ynn_fusion_type" not in flags and _jaxlib_has_ynn_flag():
        extra.append(YNN_OFF)
    os.environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()
    return os.environ["XLA_FLAGS"]


def cpu_cores() -> int:
    """CPU cores this process may run on."""
    return (
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    )


def compilation_cache_dir() -> str | None:
    """Where the command line keeps compiled programs: ``$FXT_COMPILATION_CACHE`` (``off``
    turns the cache off), else ``$XDG_CACHE_HOME/fxt-jax/xla``, else ``~/.cache/fxt-jax/xla``."""
    chosen = os.environ.get(CACHE_ENV)
    if chosen is not None:
        return None if chosen.strip().lower() in ("off", "0", "") else os.path.expanduser(chosen)
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "fxt-jax", "xla")


def enable_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache in :func:`compilation_cache_dir` for every
    program (however quick to compile) and return the folder: the user's own folder when
    ``jax_compilation_cache_dir`` is already set (it is kept), None (and no cache) when the
    cache is off or its folder cannot be created or written. A program is looked up by its
    HLO, flags and versions, so a cached one is the program that would have been compiled.
    The folder is not capped (JAX's cap needs the ``filelock`` package, not a dependency
    here): it grows with every new program and can be deleted at any time."""
    import jax

    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    path = compilation_cache_dir()
    if path is None:
        return None
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None
    if not os.access(path, os.W_OK | os.X_OK):
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
