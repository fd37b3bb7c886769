"""How the ``onoff-cosim`` process ends: with 130 for a Ctrl-C at any time, not by the signal.

A Ctrl-C while :func:`.main.main` runs is caught there. This module covers the rest of the
process: the imports before it (about a second and a half: numpy, numba, the solvers), where
a Ctrl-C was a traceback, and the exit after it (the exit handlers, the interpreter's
teardown), where the process was ended by the signal (status -2). It is imported first by
:mod:`onoff_cosim.orchestrator.cli`, and acts only in the command's own process.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys

__all__ = ["EXIT_RUN_FAILED", "EXIT_USER_ERROR", "exit_with", "the_command"]

#: The statuses of a mistake in the input or the environment, and of a failed plant or controller FMU.
EXIT_USER_ERROR = 2
EXIT_RUN_FAILED = 3


def the_command() -> bool:
    """Whether this process is the ``onoff-cosim`` command (its console script, or ``python -m
    onoff_cosim.orchestrator``), not a program or a test that imports it."""
    first = sys.argv[0] if sys.argv else ""
    return os.path.basename(first) == "onoff-cosim" or first.endswith(os.path.join("orchestrator", "__main__.py"))


#: The command's exit status once it is known (its result, or 130 for a Ctrl-C after it).
_EXIT: dict = {"code": None}


def _interrupted_at_exit(signum, frame) -> None:
    """A Ctrl-C or SIGTERM while the command exits: the exit goes on, and its status is 130."""
    _EXIT["code"] = 130


def _exit_now() -> None:
    """The command's last exit handler: the output flushed, then exit with the command's status.
    Registered before anything else of the command, so every other handler has run; what
    it skips is the interpreter's own teardown, during which Python restores the default
    SIGINT action, so that a Ctrl-C there ended the process by the signal (status -2)."""
    if _EXIT["code"] is None:
        return
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(_EXIT["code"])


def _uncaught(kind, value, tb) -> None:
    """A Ctrl-C while the command starts (its imports take a second) is an interruption, not a
    traceback."""
    if not issubclass(kind, KeyboardInterrupt):
        return sys.__excepthook__(kind, value, tb)
    with contextlib.suppress(Exception):
        sys.stderr.write("onoff-cosim: interrupted\n")
    _EXIT["code"] = 130
    _arm()


def _arm() -> None:
    with contextlib.suppress(ValueError):  # not the main thread
        signal.signal(signal.SIGINT, _interrupted_at_exit)
        signal.signal(signal.SIGTERM, _interrupted_at_exit)


def exit_with(code: int) -> None:
    """The command ends with ``code`` (130 if a Ctrl-C or SIGTERM comes while it exits)."""
    _EXIT["code"] = code
    _arm()


if the_command():
    atexit.register(_exit_now)
    sys.excepthook = _uncaught
