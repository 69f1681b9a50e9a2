"""``fxt --coordinator HOST:PORT --num-processes P --process-id I COMMAND ...``: one command
over P processes (on one host or several) with JAX's distributed runtime.

Every process runs the same command, checks included (so a refused output folder stops
every process, not only process 0); the batched drivers split the samples by process and
gather the results (:func:`fxt_jax.analysis.batch.run_batch`), so every process holds the whole
result; only process 0 prints and writes (:func:`fxt_jax.io.files.is_writer`). The processes
must see the same files (one host, or a shared file system: ``fxt tune --resume`` reads the
checkpoint process 0 wrote). On CPU the processes talk through gloo collectives.
"""

from __future__ import annotations

import os
import sys

from fxt_jax.cli.common import CLIError


def join(args) -> None:
    """Initialise ``jax.distributed`` when ``--coordinator`` is given (all three flags)."""
    given = [args.coordinator, args.num_processes, args.process_id]
    if all(v is None for v in given):
        return
    if any(v is None for v in given):
        raise CLIError("--coordinator, --num-processes and --process-id go together")
    if args.num_processes < 1:
        raise CLIError(f"--num-processes {args.num_processes}: must be >= 1")
    if not 0 <= args.process_id < args.num_processes:
        raise CLIError(
            f"--process-id {args.process_id}: must be in 0..{args.num_processes - 1} "
            f"for --num-processes {args.num_processes}"
        )
    import jax

    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            coordinator_address=args.coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
        )
    except Exception as exc:  # a bad address, a port in use, a peer that never came
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CLIError(f"--coordinator {args.coordinator}: cannot join: {first}") from None
    if jax.process_index() != 0:
        _silence()


def _silence() -> None:
    """A non-zero process prints nothing: stdout goes to /dev/null (errors still show)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # an in-process stdout replacement
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (lives as long as the process)
        return
    sys.stdout.flush()
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)  # C++ runtime lines too; stderr stays for errors
    os.close(devnull)
