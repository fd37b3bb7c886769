"""Software in the loop: the controller FMU of ``export-controller`` in place of the Python
:class:`~onoff_cosim.controller.online.OnlineController` (issue 21).

:class:`FMUController` has the online controller's interface (``reset``, ``measures``,
``step`` returning a :class:`~onoff_cosim.controller.online.ControlStep`), so the one
closed loop (:func:`.loop.run_closed_loop`) runs it with the same plant, noise and
recording. At step k it sets ``measurement_valid`` and the measured ``y``, reads the
command and the estimate, and steps the FMU over the control period (the FMU commits
the step: its estimate predicted with the command applied)."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from onoff_cosim.controller.lut import schedule_fingerprint
from onoff_cosim.controller.model import DesignModel
from onoff_cosim.controller.online import ControlStep
from onoff_cosim.plant_fmu import FMUError, FMUStepError
from onoff_cosim.plant_fmu.fmu import CoSimulationFMU, inspect_fmu

from ..errors import UserError
from ..export.fmu import instantiation_token, read_plan_annotation, variable_names

__all__ = ["ControllerFMUError", "FMUController", "check_controller_fmu"]


class ControllerFMUError(FMUStepError):
    """The controller FMU in the loop failed: an FMI error, an output that is not a command,
    a crash or a hang (exit status 3, as a plant failure; the message names the FMU)."""


def check_controller_fmu(
    path, model: DesignModel, nominal_bits, measurement_times, update_times, interim=None, aims=None
) -> None:
    """A :class:`UserError` unless ``path`` is a controller FMU exported for this plan (read
    from its description: no code of it is loaded).

    What identifies the FMU is its instantiation token, which its binary checks: the token of
    this plan's digest (:func:`..export.fmu.instantiation_token`, with the fingerprint of the
    lookup table the FMU says it stores). A ``<Plan>`` element copied from another FMU's
    description changes the message, never the answer."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"--controller {path}: no such file")
    made = read_plan_annotation(path)
    if made is None:
        raise UserError(f"--controller {path}: not a controller FMU of onoff-cosim export-controller")
    times, updates = tuple(measurement_times), tuple(update_times)
    bits = np.asarray(nominal_bits, dtype=np.int8)
    digest = schedule_fingerprint(model, bits, times, updates, interim, digits=64, aims=aims)
    if made.get("token") != instantiation_token(digest, str(made.get("lut", ""))):
        raise UserError(
            f"--controller {path}: its instantiation token is not this plan's: it was exported for another plan "
            f"(it says measurements at [{made.get('measurement_times', '?')}] and updates at "
            f"[{made.get('update_times', '?')}]); this plan measures at {list(times)} and updates at "
            f"{list(updates)}: export it again with onoff-cosim export-controller"
        )


class FMUController:
    """The exported controller FMU of a plan, stepped once per control period."""

    def __init__(
        self,
        path,
        model: DesignModel,
        nominal_bits,
        measurement_times,
        update_times,
        interim=None,
        aims=None,
        *,
        phase=None,
    ):
        """``phase``: a shared flag (``multiprocessing.sharedctypes.RawValue``) set to 1 while
        the FMU's code runs, so that a parent whose child died or hung knows it was this FMU."""
        self.path = path = Path(path)
        self._phase = phase
        self.model, self.nominal = model, np.asarray(nominal_bits, dtype=np.int8)
        self.times, self.updates = tuple(measurement_times), tuple(update_times)
        check_controller_fmu(path, model, nominal_bits, measurement_times, update_times, interim, aims)
        self._running(True)  # its code is loaded and instantiated here
        try:
            self._fmu = CoSimulationFMU(inspect_fmu(path), instance_name="controller")
        except (FMUError, OSError) as exc:
            raise UserError(f"--controller {path}: {exc}") from None
        finally:
            self._running(False)
        self._y = variable_names(model, "y")
        names = ["u", "updated", "tail_cost", "nodes", "step_time", "rejected", "budget_hit", "tail_gap"]
        names += variable_names(model, "xhat")
        names += variable_names(model, "P")
        try:
            self._read = self._fmu.getter(names, any_type=True)
        except FMUError as exc:
            raise UserError(f"--controller {path}: not a controller FMU of onoff-cosim ({exc})") from None
        self._started = False

    def _running(self, on: bool) -> None:
        if self._phase is not None:
            self._phase.value = int(on)

    @contextlib.contextmanager
    def _calling(self, k: int, t: float):
        """The FMU's code running for step ``k`` (its phase flag raised): an FMI failure there
        is a :class:`ControllerFMUError` naming the FMU, at that step."""
        self._running(True)
        try:
            yield
        except FMUError as exc:
            raise ControllerFMUError(f"the controller FMU {self.path.name}: {exc}", step=k, time=t) from None
        finally:
            self._running(False)

    def reset(self) -> None:
        """A new run: the FMU back to its start (the plan's initial estimate and sequence)."""
        with self._calling(0, 0.0):
            if self._started:
                self._fmu.reset()
            self._fmu.start()
        self._started = True
        self._rejected = 0

    def measures(self, k: int) -> bool:
        return k in self.times

    def step(self, k: int, y=None) -> ControlStep:
        measured = y is not None and k in self.times
        t, Ts = k * self.model.Ts, self.model.Ts
        with self._calling(k, t):
            self._fmu.set("measurement_valid", float(measured), k=k, time=t)
            if measured:
                for name, value in zip(self._y, np.ravel(y), strict=True):
                    self._fmu.set(name, float(value), k=k, time=t)
            values = self._read()
            if values[0] not in (0.0, 1.0):
                raise FMUStepError(f"its output u = {values[0]!r} at step {k} is not a command (0 or 1)", time=t)
            self._fmu.do_step(t, Ts, k=k)
        n = self.model.n_states
        bit, updated, cost, nodes, seconds = int(values[0]), bool(values[1]), *values[2:5]
        rejected = int(values[5]) > self._rejected
        self._rejected = int(values[5])
        budget_hit, gap = bool(values[6]), float(values[7])
        estimate = np.array(values[8 : 8 + n])
        covariance = np.array(values[8 + n :]).reshape(n, n)
        solved = int(updated and int(nodes) > 0)
        return ControlStep(
            k, bit, estimate, covariance, measured and not rejected, None, cost if updated else None, solved,
            seconds if solved else None, rejected=rejected, budget_hit=budget_hit, tail_gap=gap,
        )  # fmt: skip

    def close(self) -> None:
        self._fmu.close()
