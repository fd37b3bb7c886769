"""Observers of a closed-loop run: the log that recordings are written from, and one that keeps nothing."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from onoff_cosim.controller.online import ControlStep
from onoff_cosim.controller.switching import Actuation

from .plant import Period

__all__ = ["RunLog", "RunObserver", "TailUpdate"]


class RunObserver:
    """What the co-simulation master tells an observer, once per control step.

    ``control`` comes before the plant holds the command (a reader of the plant's state at
    step k, called only by an observer that keeps it; the sample if one was taken; the
    controller's record); ``period`` after it, with the
    fine-step trace when ``fine`` is set; ``failed`` when the plant failed mid-period,
    with the trace up to the failure. This base class keeps nothing.
    """

    fine = False

    def control(self, k: int, state, y: np.ndarray | None, act: ControlStep) -> None:
        pass

    def period(self, k: int, period: Period | None) -> None:
        pass

    def failed(self, k: int, partial: Period | None) -> None:
        pass


class TailUpdate(NamedTuple):
    """A tail re-solved at control step ``k``: its predicted final error, the seconds the
    solve took and whether its optimality was proven."""

    k: int
    cost: float
    solve_s: float
    proven: bool


@dataclass
class RunLog(RunObserver):
    """Everything a run produced, as lists, for the recording and the Parquet file.

    ``sensor_J`` prices a sample; ``actuation`` the actuator's use (a charging per switch,
    eq. 23, or a power while ON). The cumulative actuator energy is the plant's own counter
    where it has one.
    """

    sensor_J: float = 0.0
    actuation: Actuation = Actuation(C_act=0.0)
    fine_time: list = field(default_factory=list)  # s, after each fine step
    fine_state: list = field(default_factory=list)  # plant state outputs at fine steps
    fine_w: list = field(default_factory=list)  # disturbance voltage held over each fine step
    fine_voltage: list = field(default_factory=list)  # applied voltage (FMU output if mapped)
    step: list = field(default_factory=list)  # control step k
    step_time: list = field(default_factory=list)  # k Ts
    command: list = field(default_factory=list)  # bit applied at k
    estimate: list = field(default_factory=list)  # filter estimate at k after any correction
    estimate_std: list = field(default_factory=list)  # its standard deviations
    true_state: list = field(default_factory=list)  # plant state at k
    sample_step: list = field(default_factory=list)  # steps at which the sensor was read
    sample_value: list = field(default_factory=list)  # noisy measurements
    updates: list[TailUpdate] = field(default_factory=list)
    sensor_energy: list = field(default_factory=list)  # cumulative J at the end of each period
    actuator_energy: list = field(default_factory=list)  # cumulative J at the end of each period
    Ts: float = 1e-4
    fine = True

    def control(self, k: int, state, y, act: ControlStep) -> None:
        if y is not None:
            self.sample_step.append(k)
            self.sample_value.append(np.array(y))
        self.true_state.append(np.array(state()))
        if act.updated:
            t = act.tail
            entry = (
                TailUpdate(k, t.cost, t.solve_time, t.proven_optimal)
                if t
                else TailUpdate(k, float(act.tail_cost), act.solve_time or 0.0, True)
            )
            self.updates.append(entry)
        self.step.append(k)
        self.step_time.append(k * self.Ts)
        self.command.append(int(act.bit))
        self.estimate.append(act.estimate)
        self.estimate_std.append(act.std)

    def period(self, k: int, period: Period | None) -> None:
        self._fine(period)
        self.sensor_energy.append(len(self.sample_step) * self.sensor_J)
        own = period.energy_J if period is not None else None
        if own is None:  # the plant keeps no count: what the actuation model says of the inputs so far
            own = float(self.actuation.energy(self.command))
        self.actuator_energy.append(own)

    def failed(self, k: int, partial: Period | None) -> None:
        self._fine(partial)

    def _fine(self, period: Period | None) -> None:
        if period is None:
            return
        self.fine_time.extend(period.time.tolist())
        self.fine_state.extend(list(period.state))
        self.fine_w.extend(period.w.tolist())
        self.fine_voltage.extend(period.voltage.tolist())
