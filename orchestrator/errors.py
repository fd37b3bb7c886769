"""The user-facing error type: the CLI prints its message and exits non-zero, without a traceback."""

from __future__ import annotations

__all__ = ["UserError"]


class UserError(RuntimeError):
    """A user's mistake or an environment problem with a clear message (exit status 2)."""
