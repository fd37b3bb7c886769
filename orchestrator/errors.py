"""The errors the CLI turns into messages and exit statuses, without a traceback."""

from __future__ import annotations

__all__ = ["ControllerFailed", "RunFailed", "UserError"]


class UserError(RuntimeError):
    """A user's mistake or an environment problem with a clear message (exit status 2)."""


class RunFailed(RuntimeError):
    """The plant failed during a run: an FMI error, a non-finite output, a crash or a
    timeout (exit status 3). What completed before it is kept."""


class ControllerFailed(RunFailed):
    """The controller FMU in the loop (``--controller``) failed, not the plant (exit status 3)."""
