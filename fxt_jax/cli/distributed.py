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
import re
import sys
import tempfile
import threading
import time

from fxt_jax.cli.common import CLIError

DEFAULT_JOIN_TIMEOUT = 60.0  # seconds to wait for every process to join
_ADDRESS = re.compile(
    r"^(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<host>[A-Za-z0-9._-]+)):(?P<port>[0-9]{1,5})$"
)


def check_address(address: str) -> None:
    """Refuse anything but ``HOST:PORT`` (``[IPV6]:PORT``) with a port in 1..65535."""
    m = _ADDRESS.match(address or "")
    if not m or not 1 <= int(m["port"]) <= 65535:
        raise CLIError(
            f"--coordinator {address}: expected HOST:PORT (e.g. 127.0.0.1:12345) with a port "
            "in 1..65535"
        )


def check(args) -> None:
    """The flags' own rules (all three or none; P >= 1; 0 <= I < P; HOST:PORT; a timeout
    > 0), before anything is joined or computed."""
    given = [args.coordinator, args.num_processes, args.process_id]
    if all(v is None for v in given):
        if getattr(args, "join_timeout", None) is not None:
            raise CLIError("--join-timeout: only with --coordinator (one process joins nothing)")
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
    check_address(args.coordinator)
    timeout = _timeout(args)
    if not (timeout > 0 and timeout <= 86_400):  # NaN fails too
        raise CLIError(f"--join-timeout {timeout}: must be in (0, 86400] seconds")


def _timeout(args) -> float:
    value = getattr(args, "join_timeout", None)
    return DEFAULT_JOIN_TIMEOUT if value is None else float(value)


def join(args) -> None:
    """Initialise ``jax.distributed`` when ``--coordinator`` is given (all three flags).

    The join runs in a daemon thread and the main thread waits for it, so Ctrl-C is honoured
    while waiting, and a peer that never comes is reported after ``--join-timeout`` seconds
    (default 60) as one line. XLA's client aborts the whole process when its own deadline
    passes, so that deadline is set beyond ours, and on Ctrl-C or our deadline the process
    ends at once (``os._exit``: nothing has been written yet, and a half-joined runtime
    cannot be shut down cleanly).
    """
    check(args)
    if args.coordinator is None:
        return
    import jax

    timeout = _timeout(args)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    outcome = {}

    def connect():
        try:
            jax.distributed.initialize(
                coordinator_address=args.coordinator,
                num_processes=args.num_processes,
                process_id=args.process_id,
                initialization_timeout=int(timeout) + 60,  # ours comes first
            )
        except Exception as exc:  # noqa: BLE001 -- a bad address, a port in use
            outcome["error"] = exc

    worker = threading.Thread(target=connect, name="fxt-join", daemon=True)
    command = f"fxt {getattr(args, 'command', '')}".rstrip()
    chatter = _Captured()  # gRPC's and XLA's own log lines while joining
    try:
        worker.start()
        deadline = time.monotonic() + timeout
        while worker.is_alive() and time.monotonic() < deadline:
            worker.join(0.1)
    except KeyboardInterrupt:
        chatter.drop()
        _leave(f"{command}: interrupted while joining {args.coordinator}", 130)
    if worker.is_alive() or "error" in outcome:
        chatter.drop()  # the one line below says what went wrong
    else:
        chatter.replay()
    if worker.is_alive():
        _leave(
            f"{command}: error: --coordinator {args.coordinator}: not all "
            f"{args.num_processes} processes joined within --join-timeout {timeout:g} s "
            "(is every process started, with the same address and --num-processes?)",
            2,
        )
    if "error" in outcome:
        exc = outcome["error"]
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CLIError(f"--coordinator {args.coordinator}: cannot join: {first}")
    if jax.process_index() != 0:
        _silence()


class _Captured:
    """Holds file descriptor 2 (stderr) in a temporary file until :meth:`replay` or
    :meth:`drop`: the C++ runtime logs a failed join in lines of its own (``E1216 ...
    add_port.cc ...``), and a failure must be one line."""

    def __init__(self):
        self.saved = None
        try:
            sys.stderr.flush()
            self.file = tempfile.TemporaryFile()
            self.saved = os.dup(2)
            os.dup2(self.file.fileno(), 2)
        except (OSError, ValueError):  # no real stderr: nothing to hold
            self.saved = None

    def _restore(self) -> bytes:
        if self.saved is None:
            return b""
        os.dup2(self.saved, 2)
        os.close(self.saved)
        self.saved = None
        self.file.seek(0)
        text = self.file.read()
        self.file.close()
        return text

    def drop(self) -> None:
        self._restore()

    def replay(self) -> None:
        text = self._restore()
        if text:
            os.write(2, text)


def _leave(line: str, status: int) -> None:
    """One line on stderr, then end the process (the join thread is stuck in XLA)."""
    sys.stdout.flush()
    print(line, file=sys.stderr, flush=True)
    os._exit(status)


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
