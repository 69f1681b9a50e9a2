"""What a request costs, computed before any work starts: memory and trajectory-steps.

A request that cannot fit in this machine's memory is refused with an :class:`InputError`
saying how much it would need and what to change, instead of allocating until the machine
runs out. A long one is announced (an estimate of steps and memory) before it starts.
"""

from __future__ import annotations

from fxt_jax.errors import InputError

STORED_SIGNALS_PER_STATE = (
    6  # x, psi_hat, phi, vartheta, theta_norm per state; u, chi_hat, effort, alive, t
)
SAMPLE_BYTES_PER_STATE = (
    160  # carry and results of one Monte-Carlo sample, per state (measured: ~0.4 kB, n = 2)
)
ANNOUNCE_STEPS = 2_000_000  # single trajectories longer than this are announced


def available_memory() -> int:
    """Bytes this process can still allocate (MemAvailable; 8 GiB if it cannot be read)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 8 * 2**30


def human(n_bytes: float) -> str:
    """``1.2 GB``-style size."""
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} B"


def trajectory_bytes(n_steps: int, n: int, itemsize: int) -> int:
    """Memory of one stored trajectory: the scan's stacked outputs, the copy that appends the
    last sample, and the host copy (three times the stored arrays)."""
    per_sample = (STORED_SIGNALS_PER_STATE * n + 4) * itemsize
    return 3 * (n_steps + 1) * per_sample


def batch_bytes(count: int, n: int, register: int = 0) -> int:
    """Host memory of a Monte-Carlo run's per-sample carry and results; ``register``: the
    length of a delay's register of sent controls (docs/rig.md), carried per sample too."""
    return count * (SAMPLE_BYTES_PER_STATE * max(n, 1) + 8 * register) * 2


def require_memory(needed: int, field: str, value, fix: str, fraction: float = 0.5) -> None:
    """InputError unless ``needed`` bytes fit in ``fraction`` of the available memory."""
    room = int(available_memory() * fraction)
    if needed > room:
        raise InputError(
            field,
            value,
            f"would need about {human(needed)} of memory, {human(room)} is available for it; {fix}",
        )


def check_trajectory(options, n: int, announce=None) -> None:
    """Refuse a stored trajectory that cannot fit; announce a long one through ``announce``."""
    import numpy as np

    n_steps = options.n_steps
    itemsize = np.dtype(options.resolved_dtype).itemsize
    needed = trajectory_bytes(n_steps, n, itemsize)
    require_memory(
        needed,
        "SimOptions.t1",
        options.t1,
        f"store fewer samples: a shorter t1 or a larger dt ({n_steps:,} steps of {options.dt:g} s "
        "now)",
    )
    if announce and n_steps > ANNOUNCE_STEPS:
        announce(
            f"simulating {n_steps:,} steps and storing every one (about {human(needed)}); this "
            "takes a while"
        )


def gradient_bytes(batch: int, n_steps: int, n: int) -> int:
    """Reverse-mode memory of a batch of rollouts checkpointed once per step."""
    return batch * n_steps * SAMPLE_BYTES_PER_STATE * max(n, 1)


def check_batch(
    count: int, n: int, n_steps: int, announce=None, register: int = 0, adaptive: bool = False
) -> None:
    """Refuse a Monte-Carlo run whose per-sample state cannot fit; announce the work (on
    adaptive steps, where the step count is each sample's own, the number of states only)."""
    needed = batch_bytes(count, n, register)
    require_memory(needed, "count", count, "fewer initial states per run")
    if announce and adaptive:
        announce(f"{count:,} initial states, each on its own error-controlled steps")
    elif announce:
        announce(
            f"{count:,} initial states x {n_steps:,} steps = {count * n_steps:.3g} trajectory-steps"
        )
