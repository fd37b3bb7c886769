"""The closed loop, once per control period: sensor, controller, plant, observer.

:func:`run_closed_loop` is the one loop every run goes through, whichever plant it steps
(an FMU, in this process or in a child, or the design model) and whoever observes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onoff_cosim.controller.noise import NoiseDraws
from onoff_cosim.controller.online import ControlStep, OnlineController
from onoff_cosim.plant_fmu import FMUStepError

from .observers import RunObserver
from .plant import Counters, Plant

__all__ = ["LoopOutcome", "run_closed_loop"]


@dataclass(frozen=True)
class LoopOutcome:
    """What a closed loop ended with: the controller's record of each control step that ran
    (None where they reached the observer as events instead, see :mod:`.master`), the final
    state (None if the plant failed), the failure with the control step it happened in,
    and the plant's own counters."""

    steps: list[ControlStep] | None
    final_state: np.ndarray | None
    failure: FMUStepError | None = None
    failure_step: int | None = None
    counters: Counters = Counters()


def run_closed_loop(
    plant: Plant,
    controller: OnlineController,
    draws: NoiseDraws,
    observer: RunObserver,
    *,
    ripple: np.ndarray | None = None,
    keep_steps: bool = True,
) -> LoopOutcome:
    """One closed-loop run: at each control step k the sensor is read at the scheduled
    times (plant output plus the drawn noise v(k)), the controller steps (eqs. 3-7), the
    observer sees it, and the plant holds the command over the period with the disturbance
    w(k) (plus the supply ``ripple`` at each fine step, volts, one row per period). A plant
    failure ends the loop; the observer is told and the outcome holds what ran."""
    steps, k = [], 0
    controller.reset()
    try:
        plant.start(draws.x0)
        for k in range(len(draws.w)):
            y = plant.measured() + draws.v[k] if controller.measures(k) else None
            steps.append(act := controller.step(k, y))
            observer.control(k, plant.state, y, act)
            w = float(draws.w[k][0])
            w = w if ripple is None else w + ripple[k]
            observer.period(k, plant.hold(k, act.bit, w, trace=observer.fine))
        final, failure, at = plant.state(), None, None
    except FMUStepError as exc:
        observer.failed(k, getattr(exc, "partial", None))
        final, failure, at = None, exc, (k if exc.step is None else exc.step)
    return LoopOutcome(steps if keep_steps else None, final, failure, at, plant.counters())
