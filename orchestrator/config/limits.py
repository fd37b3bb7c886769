"""What a request will need, checked against the machine before anything is allocated."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import UserError

__all__ = [
    "MAX_EXTENDS_DEPTH",
    "MAX_SCENARIO_BYTES",
    "MAX_STEPS_PER_PERIOD",
    "MAX_TEXT_BYTES",
    "check_memory",
    "check_monte_carlo",
    "format_bytes",
    "parse_bytes",
    "physical_memory",
    "read_bounded",
]

#: The largest scenario, plan or lookup-table file read (a table of 2^20 sequences is ~ 60 MiB).
MAX_TEXT_BYTES = 256 << 20

#: The largest scenario file, and the most all the files of one ``extends`` chain may hold
#: together: Python's TOML reader takes about 1-2 s for 1 MiB of its slowest content (a long
#: array of small integers) on this 2-core machine under load, and a scenario of a few
#: hundred states is still well under it.
MAX_SCENARIO_BYTES = 1 << 20

#: How many files one scenario's ``extends`` chain may hold (itself included).
MAX_EXTENDS_DEPTH = 32

#: The most FMU communication steps a control period may take (``[plant] step`` against
#: ``Ts``): paper-smsu at this bound runs in about 8 s and records 16 MB here (the built-in
#: scenarios take 10 or 20).
MAX_STEPS_PER_PERIOD = 10_000

#: The share of this machine's memory one request may plan to hold.
SHARE = 0.5


def physical_memory() -> int:
    """This machine's memory in bytes."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not Linux
        return 8 << 30


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def check_memory(nbytes: float, what: str, hint: str) -> None:
    """Refuse a request whose data would need more than half of this machine's memory,
    saying what (``what``: the option or key and its value), how much, and ``hint``."""
    limit = SHARE * physical_memory()
    if nbytes > limit:
        raise UserError(
            f"{what}: needs about {format_bytes(nbytes)} of memory, more than half of this machine's "
            f"{format_bytes(physical_memory())}; {hint}"
        )


def read_bounded(path: str | Path, what: str, limit: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of the regular file ``path``, refused (naming ``what``, an option or
    the file's role) when it is not a regular file (a folder, a FIFO that would block, a
    device such as /dev/zero) or is larger than ``limit`` bytes. ``OSError`` and
    ``UnicodeDecodeError`` pass to the caller, which names the file its own way."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file"
        raise UserError(f"{what} {path}: {kind}; name a file")
    with os.fdopen(fd, "rb") as f:
        if info.st_size > limit:
            raise UserError(
                f"{what} {path}: {format_bytes(info.st_size)}, more than the {format_bytes(limit)} such a file can be"
            )
        data = f.read(limit + 1)
    if len(data) > limit:
        raise UserError(f"{what} {path}: more than the {format_bytes(limit)} such a file can be")
    return data.decode("utf-8")


_UNITS = {"B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12}
_UNITS.update({"KIB": 1 << 10, "MIB": 1 << 20, "GIB": 1 << 30, "TIB": 1 << 40})


def parse_bytes(value) -> int:
    """A size as a scenario writes it: a whole number of bytes, a number with a unit
    ("512 MiB", "2 GB"), or a share of this machine's memory ("50%"). A ``ValueError`` says
    what is accepted."""
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return value
    text = value.strip().upper() if isinstance(value, str) else ""
    try:
        if text.endswith("%") and 0 < float(text[:-1]) <= 100:
            return int(float(text[:-1]) / 100 * physical_memory())
        number = text.rstrip("KMGTIB ")
        unit = text[len(number) :].strip() or "B"
        size = float(number) * _UNITS[unit]
        if size >= 1 and size < float("inf"):
            return int(size)
    except (ValueError, KeyError):
        pass
    raise ValueError(f'must be a size: bytes, "512 MiB", "2 GB" or "50%" of this machine\'s memory, got {value!r}')


def check_monte_carlo(model, samples: int, what: str, hint: str) -> None:
    """A Monte Carlo on the design model holds its draws and trajectories (a few numbers a
    sample, state and step: x(0), w, v, states and estimates): refused before it is drawn."""
    n, m, p = model.n_states, model.Bw.shape[1], model.n_outputs
    check_memory(8 * 4 * samples * (model.N * (m + p + 2 * n) + n), what, hint)
