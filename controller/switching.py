"""Input changes of a binary sequence and the charging energy they cost (eq. 23)."""

from __future__ import annotations

import numpy as np

__all__ = ["switch_ons", "switching_energy", "transitions"]


def _changes(bits) -> np.ndarray:
    """u(k) - u(k-1) along the last axis, with u(-1) = 0 (the actuator starts discharged)."""
    b = np.asarray(bits, dtype=np.int64)
    return np.diff(b, axis=-1, prepend=np.zeros(b.shape[:-1] + (1,), dtype=np.int64))


def switch_ons(bits):
    """OFF-to-ON switches (charging events) of one sequence, or of each row of a batch."""
    ons = np.sum(_changes(bits) == 1, axis=-1)
    return int(ons) if np.ndim(ons) == 0 else ons


def transitions(bits):
    r"""Number of input changes :math:`\sum_{k=0}^{N-1} (u(k) - u(k-1))^2` with u(-1) = 0, eq. (23)."""
    n = np.sum(_changes(bits) != 0, axis=-1)
    return int(n) if np.ndim(n) == 0 else n


def switching_energy(C_act: float, levels, switches=1):
    r"""Charging energy of ``switches`` OFF-to-ON switches, each :math:`\frac12 C_\mathrm{act} u_\max^2` (eq. 23).

    :math:`u_\max` is the ON level above OFF, ``levels[1] - levels[0]`` (the paper's
    20 V with OFF at 0 V). ``switches`` may be a count or an array of counts.
    """
    return switches * 0.5 * float(C_act) * (float(levels[1]) - float(levels[0])) ** 2
