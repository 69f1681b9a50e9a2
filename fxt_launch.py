"""The ``fxt`` executable from its very first line (``python -m fxt_launch`` is the same).

Importing any module of ``fxt_jax`` imports JAX, which takes seconds; a Ctrl-C then would
surface as a traceback from inside JAX (or as an ImportError, or in a garbage-collection
callback). Until the command is ready, Ctrl-C here ends the process at once with one line and
status 130: nothing has been written yet. Then :func:`fxt_jax.cli.console` takes over.
And a Ctrl-C in the last moments of teardown, after the atexit handlers, when the interpreter
has given SIGINT back to the system, is ignored rather than reported as a death by SIGINT.
"""

import atexit
import os
import signal


def _interrupted(signum, frame) -> None:
    os.write(2, b"fxt: interrupted\n")
    os._exit(130)


def main() -> None:
    signal.signal(signal.SIGINT, _interrupted)
    # registered before any other, so it runs last; an ignored signal stays ignored at exit
    atexit.register(signal.signal, signal.SIGINT, signal.SIG_IGN)
    from fxt_jax.cli import console  # imports the library, JAX and every command

    console()  # which handles Ctrl-C from here on


if __name__ == "__main__":
    main()
