"""XLA settings for this package's workload on CPU, applied before JAX starts.

The closed loop is a few hundred tiny element-wise operations per step. On jaxlib 0.10, XLA:CPU
hands element-wise fusions to YNNPACK by default, which runs each operation as its own kernel;
turning that off lets XLA emit its own fused loops, measured 27% faster on 10^4 samples x 10 s
(``benchmarks/montecarlo_throughput.py``) and a few percent on one trajectory.
"""

from __future__ import annotations

import os
from importlib import metadata

YNN_OFF = "--xla_cpu_experimental_ynn_fusion_type="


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
