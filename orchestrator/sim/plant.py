"""The plants a run steps: one protocol, met by a mapped FMU (:mod:`.fmuplant`) and by the design model."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from onoff_cosim.controller.model import DesignModel

from ..errors import UserError

__all__ = ["Counters", "DiscretePlant", "Period", "Plant", "PlantError"]


class PlantError(UserError):
    """The plant FMU cannot be used as the scenario maps it."""


@dataclass(frozen=True)
class Period:
    """The fine-step trace of one control period: at the end of each fine step, the time [s],
    the plant's state, the disturbance voltage held over the step and the applied voltage;
    ``energy_J`` is the plant's own actuator-energy counter at the end (None if it has none)."""

    time: np.ndarray
    state: np.ndarray
    w: np.ndarray
    voltage: np.ndarray
    energy_J: float | None = None


@dataclass(frozen=True)
class Counters:
    """The plant's own counts at the end of a run, None where it keeps none."""

    switches: int | None = None
    energy_J: float | None = None


class Plant(Protocol):
    """What the co-simulation master steps: start from x(0), hold a command over one control
    period with its fine-step disturbance, read the state and the measured outputs."""

    kind: str
    identity: dict
    messages: list[str]

    def start(self, x0: np.ndarray) -> None: ...

    def hold(self, k: int, bit: int, w, *, trace: bool = False) -> Period | None:
        """Apply ``bit`` over period k with the disturbance ``w`` (one value per fine step, or
        one number held over the period); with ``trace``, return the fine-step trace. An FMI
        failure raises :class:`FMUStepError`, whose ``partial`` holds the trace up to the failure."""
        ...

    def state(self) -> np.ndarray: ...

    def measured(self) -> np.ndarray: ...

    def counters(self) -> Counters: ...

    def close(self) -> None: ...


class DiscretePlant:
    """The controller's own design model as the plant (``--plant discrete``).

    It advances once per control period, x(k+1) = A x + B u + Bw w (eq. 1); a
    supply ripple enters as its mean over the period (the FMU resolves it at the
    fine step).
    """

    kind = "discrete"
    identity = {"path": "discrete design model", "sha256": None, "fmi_version": None, "model_name": "DesignModel"}
    messages: list[str] = []

    def __init__(self, model: DesignModel):
        self.model = model
        self.x = np.zeros(model.n_states)

    def start(self, x0) -> None:
        self.x = np.array(x0, dtype=float)

    def hold(self, k: int, bit: int, w, *, trace: bool = False) -> Period | None:
        m = self.model
        w_mean = np.mean(w)
        self.x = m.A @ self.x + m.drift(int(bit)) + m.Bw[:, 0] * w_mean
        if not trace:
            return None
        volts = m.levels[int(bit)] + w_mean
        return Period(np.array([k * m.Ts + m.Ts]), self.x.copy()[None, :], np.array([w_mean]), np.array([volts]))

    def state(self) -> np.ndarray:
        return self.x.copy()

    def measured(self) -> np.ndarray:
        return self.model.output(self.x)  # C x + d_y, eq. (2) with the output offset

    def counters(self) -> Counters:
        return Counters()

    def close(self) -> None:
        pass
