"""What the tool says on stderr, beside its results on stdout: progress, notes, warnings, errors."""

from __future__ import annotations

import sys
import time

__all__ = [
    "StatusLine",
    "end_status",
    "energy_unit",
    "error",
    "format_energy",
    "info",
    "note",
    "note_once",
    "set_verbose",
    "status",
    "stderr_is_terminal",
    "verbose",
    "warn",
    "warn_once",
]


def info(message: str) -> None:
    """Progress and logs go to stderr, so that stdout holds only results (``--json``, a recording).
    A status line a terminal shows is ended first, so the message starts a line of its own."""
    end_status()
    print(message, file=sys.stderr, flush=True)


#: Whether a status line on a terminal is open: written after a carriage return, not yet ended.
_open = [False]


def stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed
        return False


def end_status() -> None:
    """End an open status line (a newline), so that what follows starts a line of its own."""
    if _open[0]:
        _open[0] = False
        sys.stderr.write("\n")
        sys.stderr.flush()


def status(line: str, *, width: int = 0, final: bool = False) -> int:
    """Show a progress line on stderr. On a terminal it rewrites the open line in place (padded
    to ``width``, the last line's length, which it returns) and ``final`` ends it; elsewhere (a
    file, a pipe, a log) each call is a whole line, so nothing runs into it."""
    if not stderr_is_terminal():
        end_status()
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
        return len(line)
    sys.stderr.write("\r" + line.ljust(width))
    _open[0] = True
    if final:
        end_status()
    sys.stderr.flush()
    return len(line)


def note(message: str) -> None:
    """Something the user should know that changes nothing they asked for."""
    info(f"onoff-cosim: note: {message}")


def warn(message: str) -> None:
    """Something that may be wrong, and the run goes on."""
    info(f"onoff-cosim: warning: {message}")


#: What this process has said once (:func:`note_once`, :func:`warn_once`): a command says a
#: note about its plant once, however often it checks or loads the plant.
_said: set = set()
_verbose = [False]


def note_once(message: str) -> None:
    """:func:`note`, unless this process has said the same note already."""
    if message not in _said:
        _said.add(message)
        note(message)


def warn_once(message: str) -> None:
    """:func:`warn`, unless this process has said the same warning already."""
    if message not in _said:
        _said.add(message)
        warn(message)


def set_verbose(on: bool) -> None:
    """A command begins: ``--verbose`` (details otherwise summarised in a line are said one a
    line), and nothing said once yet (:func:`note_once`)."""
    _verbose[0] = bool(on)
    _said.clear()


def verbose() -> bool:
    """Whether ``--verbose`` was given (:func:`set_verbose`)."""
    return _verbose[0]


def error(message: str) -> None:
    """Why a command stops (its exit status says what kind)."""
    info(f"onoff-cosim: error: {message}")


class StatusLine:
    """One line on stderr that a long computation keeps rewriting: silent for its first
    second (a quick step shows nothing), then at most five times a second, and ended by
    :meth:`close` (the last text kept, with the time taken). Called with the text. On a
    stderr that is not a terminal it writes whole lines instead, at most one every
    ``every_line`` seconds, and the last at :meth:`close`."""

    def __init__(self, label: str, *, enabled: bool = True, after: float = 1.0, every_line: float = 2.0):
        self.label, self.enabled, self.after = label, enabled, after
        self.every = 0.2 if stderr_is_terminal() else every_line
        self.t0 = time.perf_counter()
        self._shown, self._last, self._width, self._text = False, -float("inf"), 0, ""

    def __call__(self, text: str) -> None:
        self._text = text
        now = time.perf_counter()
        if not self.enabled or now - self.t0 < self.after or now - self._last < self.every:
            return
        self._last, self._shown = now, True
        self._write(f"{self.label}: {text} ({now - self.t0:.0f} s)")

    def _write(self, line: str, final: bool = False) -> None:
        import shutil

        if stderr_is_terminal():
            width = shutil.get_terminal_size((100, 20)).columns - 1  # a wrapped line cannot be rewritten
            line = line if len(line) <= width else line[: width - 3] + "..."
        self._width = status(line, width=self._width, final=final)

    def close(self) -> None:
        if self._shown:
            self._write(f"{self.label}: {self._text} ({time.perf_counter() - self.t0:.1f} s)", final=True)
            self._shown = False


_ENERGY_UNITS = (("GJ", 1e9), ("MJ", 1e6), ("kJ", 1e3), ("J", 1.0), ("mJ", 1e-3), ("uJ", 1e-6), ("nJ", 1e-9))


def energy_unit(joules: float) -> tuple[str, float]:
    """The unit an energy reads best in, nJ to GJ, and its size in joules."""
    return next(((u, s) for u, s in _ENERGY_UNITS if abs(joules) >= s), _ENERGY_UNITS[-1])


def format_energy(joules: float) -> str:
    """An energy in the unit that reads best (nJ to GJ), three significant digits: a piezo's
    200 nJ, a motor's 2.8 J and a heater's 1.6 MJ in the same sentence."""
    unit, scale = energy_unit(joules)
    return f"{joules / scale:.3g} {unit}"
