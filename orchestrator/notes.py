"""What the tool says on stderr, beside its results on stdout: progress, notes, warnings, errors."""

from __future__ import annotations

import sys

__all__ = ["error", "info", "note", "warn"]


def info(message: str) -> None:
    """Progress and logs go to stderr, so that stdout holds only results (``--json``, a recording)."""
    print(message, file=sys.stderr, flush=True)


def note(message: str) -> None:
    """Something the user should know that changes nothing they asked for."""
    info(f"onoff-cosim: note: {message}")


def warn(message: str) -> None:
    """Something that may be wrong, and the run goes on."""
    info(f"onoff-cosim: warning: {message}")


def error(message: str) -> None:
    """Why a command stops (its exit status says what kind)."""
    info(f"onoff-cosim: error: {message}")
