"""The ``fxt`` command line: CLI -> command modules -> library.

Each command is a module with ``register(subparsers)`` that maps flags to library configs and
calls the library; nothing here computes. ``fxt_jax``'s own commands are
:mod:`~fxt_jax.cli.simulate`, :mod:`~fxt_jax.cli.reproduce`, :mod:`~fxt_jax.cli.bound`,
:mod:`~fxt_jax.cli.montecarlo`, :mod:`~fxt_jax.cli.falsify`, :mod:`~fxt_jax.cli.compare` and
:mod:`~fxt_jax.cli.export`. Packages built on the library add commands through the
``fxt_jax.commands`` entry-point group: ``fxt tune`` is ``tuning.command``, registered there
by this project's pyproject.toml, so the core library never imports ``tuning`` (which imports
the core).

Bad input gives one line on stderr, exit status 2, and nothing written; Ctrl-C exits 130.
"""

from __future__ import annotations

import _thread
import argparse
import difflib
import os
import signal
import sys
import threading
import warnings
from importlib.metadata import entry_points

import fxt_jax
from fxt_jax.cli import (
    bound,
    compare,
    distributed,
    export,
    falsify,
    montecarlo,
    reproduce,
    simulate,
)
from fxt_jax.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    CLIError,
    CommandFailed,
    flag_message,
)
from fxt_jax.cli.flags import typed_values
from fxt_jax.io import hostconfig

CORE_COMMANDS = (simulate, reproduce, bound, montecarlo, falsify, compare, export)
BATCHED_COMMANDS = (
    "montecarlo",
    "tune",
    "falsify",
    "region",
)  # expose every CPU core as a JAX host device

DESCRIPTION = """\
fxt: adaptive fuzzy fixed-time control (strict-feedback systems with mismatched disturbances)
as a differentiable JAX closed loop. Equation numbers refer to the seed paper.

  fxt simulate --preset paper-case1-damped     one trajectory: npz, metrics.json, plot
  fxt reproduce                                the paper's Section 4, figures and REPORT.md
  fxt bound --preset paper-case1               Theorem 1's settling-time bound, or why none
  fxt montecarlo --preset paper-case1-damped --box 3 --n 10000 --compare-finite-time
                                               is settling time independent of x0?
  fxt tune                                     tune psi, ell, b, delta for [-3, 3]^2 -> tuned.json
  fxt falsify --preset tuned-case1 --box 3     search for the slowest initial state
  fxt region --preset paper-case1-damped       largest ball with no counterexample found
  fxt compare tuned-case1 tuned-robust-arm --scenario robust-arm   sets side by side
  fxt export --preset tuned-case1 --control-period 0.01 --u-max 20 --out DIR
                                               the controller as C99 code; --check DIR tests it
"""


def plugin_commands() -> list:
    """Command modules registered under the ``fxt_jax.commands`` entry-point group."""
    return [
        ep.load() for ep in sorted(entry_points(group="fxt_jax.commands"), key=lambda e: e.name)
    ]


class _StoreOnce(argparse._StoreAction):
    """A flag that takes one value, given once: a second ``--n`` is refused, not a silent
    override (``--set`` and ``--plant-file`` append, and stay repeatable). The flags given are
    recorded in ``args._given`` (so that a flag that would do nothing can be refused)."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = getattr(namespace, "_given", None)
        if given is None:
            given = set()
            namespace._given = given
        if option_string and self.dest in given:
            parser.error(f"{'/'.join(self.option_strings)} given twice (which value was meant?)")
        given.add(self.dest)
        super().__call__(parser, namespace, values, option_string)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away), exit status 2, and no
    guessing: a flag must be spelled out (``--set`` is never read as ``--settle``; an unknown
    one is named, with the flags it may have meant), and a single-valued flag is given once.
    Every subcommand's parser is of this class too."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self.register("action", None, _StoreOnce)
        self.register("action", "store", _StoreOnce)

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):
        args = sys.argv[1:] if args is None else list(args)
        self._refuse_unknown_flags(args)
        return super().parse_known_args(args, namespace)

    def _refuse_unknown_flags(self, tokens) -> None:
        """Name an unknown ``--flag`` (argparse would say "unrecognized arguments", or blame
        the command for a mistyped flag before it), with the flags it may have meant."""
        known = {s: a for a in self._actions for s in a.option_strings}
        commands = any(isinstance(a, argparse._SubParsersAction) for a in self._actions)
        value_next = False
        for token in tokens:
            if token == "--":
                return
            if value_next:
                value_next = False
                continue
            if token.startswith("--"):
                name = token.split("=", 1)[0]
                if name not in known:
                    close = [k for k in known if k.startswith(name)]
                    close = close or difflib.get_close_matches(name, list(known), n=3, cutoff=0.75)
                    hint = f"; did you mean {' or '.join(close)}?" if close else ""
                    self.error(f"unknown flag {name}{hint} (flags are never abbreviated)")
                value_next = "=" not in token and known[name].nargs != 0
            elif commands and not token.startswith("-"):
                return  # the command: its own parser checks the rest


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="fxt", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"fxt-jax {fxt_jax.__version__}")
    multi = parser.add_argument_group(
        "several processes (jax.distributed; start the same command once per process)"
    )
    multi.add_argument(
        "--coordinator", metavar="HOST:PORT", help="address of process 0's coordinator service"
    )
    multi.add_argument("--num-processes", type=int, metavar="P", help="number of processes")
    multi.add_argument("--process-id", type=int, metavar="I", help="this process, 0..P-1")
    multi.add_argument(
        "--join-timeout",
        type=float,
        metavar="S",
        help="give up, with one line and exit status 2, when not every process has joined "
        f"within S seconds (default {distributed.DEFAULT_JOIN_TIMEOUT:g})",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for command in (*CORE_COMMANDS, *plugin_commands()):
        command.register(sub)
    return parser


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    """``fxt: warning: MESSAGE`` (no source path and line: the user did not write that code)."""
    return f"fxt: warning: {message}\n"


def main(argv=None) -> int:
    """Run one ``fxt`` command; returns the exit status (0; 1 when the command failed at its
    job; 2 for bad input; 130 on Ctrl-C)."""
    from fxt_jax.errors import InputError

    parser = build_parser()
    args = parser.parse_args(argv)
    args.typed = typed_values(sys.argv[1:] if argv is None else list(argv))
    try:
        distributed.check(args)  # before any JAX initialisation
    except CLIError as exc:
        print(f"fxt {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    warnings.formatwarning = _one_line_warning
    if hasattr(sys.stdout, "reconfigure"):
        sys.stdout.reconfigure(
            line_buffering=True
        )  # progress lines appear as they happen, piped too
    # must happen before JAX initialises its backend
    hostconfig.configure(hostconfig.cpu_cores() if args.command in BATCHED_COMMANDS else None)
    import jax

    jax.config.update("jax_enable_x64", getattr(args, "dtype", "float64") == "float64")
    hostconfig.enable_compilation_cache()
    try:
        distributed.join(args)
        args.func(args)
    except InputError as exc:
        print(f"fxt {args.command}: error: {flag_message(exc, args)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (CLIError, FileExistsError) as exc:
        print(f"fxt {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (CommandFailed, FloatingPointError) as exc:  # ran, and did not achieve its purpose
        print(f"fxt {args.command}: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except BrokenPipeError:
        raise
    except OSError as exc:  # a write that failed after the checks (a full disk, a lost mount)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"fxt {args.command}: failed: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"fxt {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def console() -> None:
    """The ``fxt`` executable: :func:`main`, then exit with its status.

    After Ctrl-C (status 130) the process ends with ``os._exit`` once output is flushed:
    staged outputs are already cleaned up by then, and skipping interpreter teardown avoids
    tearing down XLA's threads mid-computation (which can crash at exit). A Ctrl-C that lands
    in a callback (JAX's garbage-collection callback), or that an import turned into another
    exception, is still a Ctrl-C. A Ctrl-C after the command has finished (during teardown)
    ends it at once with the command's status.
    """
    signal.signal(signal.SIGINT, _on_sigint)
    sys.unraisablehook = _unraisable(sys.unraisablehook)
    try:
        status = main()
    except KeyboardInterrupt:  # before the command started (parsing, importing JAX)
        print("fxt: interrupted", file=sys.stderr)
        status = EXIT_INTERRUPTED
    except BrokenPipeError:  # `fxt ... | head`: the reader left, so the command stops there
        _quiet_stdout()  # as a program killed by SIGPIPE would, without a traceback
        status = EXIT_BROKEN_PIPE
    except Exception:
        if not _SIGINTS:
            raise
        print("fxt: interrupted", file=sys.stderr)  # an ImportError left by a Ctrl-C
        status = EXIT_INTERRUPTED
    if status == EXIT_INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    # the command is over and its outputs are whole: a Ctrl-C during interpreter teardown
    # (atexit handlers, XLA's threads) ends the process with the command's own status, not
    # with a KeyboardInterrupt traceback from an atexit callback and status 1
    signal.signal(signal.SIGINT, lambda signum, frame: _leave_now(status))
    sys.exit(status)


_SIGINTS: list = []  # the Ctrl-Cs seen by console()


def _on_sigint(signum, frame) -> None:
    _SIGINTS.append(signum)
    raise KeyboardInterrupt


def _unraisable(hook):
    """``hook``, except that a KeyboardInterrupt raised where it cannot propagate (a gc
    callback) is raised again in the main thread, where the command handles it: from another
    thread, a moment later, once the callback has returned."""

    def handle(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            again = threading.Timer(0.05, _thread.interrupt_main)
            again.daemon = True
            again.start()
        else:
            hook(unraisable)

    return handle


EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: what a shell reports for a writer whose reader left


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of a pipe whose reader
    has gone raises nothing (the Python documentation's recipe for SIGPIPE)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # an in-process stdout replacement
        pass
    finally:
        os.close(devnull)


def _leave_now(status: int) -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
