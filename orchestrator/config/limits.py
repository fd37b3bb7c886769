"""What a request will need, checked against the machine before anything is allocated."""

from __future__ import annotations

import os

from ..errors import UserError

__all__ = ["check_memory", "format_bytes", "physical_memory"]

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
