"""Timing helper shared by the benchmarks."""

from __future__ import annotations

import time


def timed(fn) -> float:
    """Wall seconds of one call of fn()."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0
