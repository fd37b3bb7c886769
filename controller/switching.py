"""Input changes of a binary sequence and the energy the actuator spends on them (eq. 23)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import DEFAULT_LEVELS, ModelError

__all__ = ["ACTUATIONS", "Actuation", "on_periods", "switch_ons", "switching_energy", "transitions"]

#: How actuation energy is counted: a capacitive actuator charged at each OFF-to-ON switch
#: (the paper's piezo, eq. 23), or an actuator drawing a power while ON (a motor, a heater).
ACTUATIONS = ("capacitive", "power")


def _changes(bits) -> np.ndarray:
    """u(k) - u(k-1) along the last axis, with u(-1) = 0 (the actuator starts discharged)."""
    b = np.asarray(bits, dtype=np.int64)
    return np.diff(b, axis=-1, prepend=np.zeros(b.shape[:-1] + (1,), dtype=np.int64))


def switch_ons(bits):
    """OFF-to-ON switches (charging events) of one sequence, or of each row of a batch."""
    b = np.asarray(bits, dtype=np.int64)
    if b.ndim == 1:  # one sequence (a run's): counted in Python, a tenth of numpy's cost at this size
        seq = b.tolist()
        return sum(1 for before, now in zip([0, *seq], seq, strict=False) if now - before == 1)
    ons = np.sum(_changes(b) == 1, axis=-1)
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


def on_periods(bits):
    """Control periods with the input ON, of one sequence or of each row of a batch."""
    ons = np.sum(np.asarray(bits, dtype=np.int64) == 1, axis=-1)
    return int(ons) if np.ndim(ons) == 0 else ons


@dataclass(frozen=True)
class Actuation:
    r"""How the actuator's energy is counted, in the plant's own terms.

    ``"capacitive"``: :math:`\frac12 C_\mathrm{act} u_\max^2` per OFF-to-ON switch (the
    paper's piezo, eq. 23; its planning weight counts every input change, as eq. 23 does).
    ``"power"``: ``power`` watts while ON, ``power * Ts`` per ON period (a motor, a heater);
    its planning weight counts the ON periods.
    """

    kind: str = "capacitive"
    C_act: float = 1e-9
    power: float = 0.0
    levels: tuple = DEFAULT_LEVELS
    Ts: float = 1e-4

    def __post_init__(self):
        if self.kind not in ACTUATIONS:
            raise ModelError("actuation", f"must be one of {', '.join(ACTUATIONS)}, got {self.kind!r}")
        if self.kind == "power" and not (np.isfinite(self.power) and self.power > 0):
            raise ModelError("actuator_power", f'must be a power > 0 W with actuation = "power", got {self.power}')

    @property
    def unit_J(self) -> float:
        """The energy of one counted unit: a switch-on (capacitive) or an ON period (power)."""
        return switching_energy(self.C_act, self.levels) if self.kind == "capacitive" else self.power * self.Ts

    def energy(self, bits):
        """The actuator energy [J] of a sequence (or of each row of a batch)."""
        counts = switch_ons(bits) if self.kind == "capacitive" else on_periods(bits)
        return counts * self.unit_J

    def penalty_units(self, bits):
        """What eq. (23)'s weight multiplies: input changes (capacitive) or ON periods (power)."""
        return transitions(bits) if self.kind == "capacitive" else on_periods(bits)
