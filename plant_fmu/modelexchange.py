"""A model-exchange FMU as a plant: FMPy's CVode integrates it between communication points.

Co-simulation FMUs step themselves; a model-exchange FMU gives only dx/dt = f(x, u, t),
its event indicators and its discrete update (FMI 2.0.4 chapter 3, FMI 3.0 section 3; FMI 1.0
for Model Exchange, which has no event modes: ``fmiEventUpdate`` until the iteration
converges, and no reset: the instance is made again), and the importer integrates.
:class:`ModelExchangeFMU` does this the way FMPy's own
``simulateME`` does, with CVode (BDF, dense Newton) from ``fmpy.sundials``, but over the
communication steps the orchestrator asks for and with the inputs *held*:

- a discrete input (the ON-OFF command) is written in Event Mode, followed by the event
  iteration (``NewDiscreteStates`` / ``UpdateDiscreteStates`` until no new states are
  needed), and CVode is restarted at that time;
- a continuous input (the disturbance, held over each fine step) is written in
  Continuous-Time Mode; its jump restarts CVode too, so that no step spans it;
- state events (roots of the event indicators), time events (``nextEventTime``) and step
  events (``CompletedIntegratorStep``) stop the integration, run the event iteration and
  restart CVode, as in ``simulateME``.

The relative tolerance is ``[plant] tolerance`` (default: the FMU's default experiment,
else 1e-8); the absolute tolerance is that times the FMU's state nominals (a nominal that is
not > 0 taken as 1, the FMI default).
"""

from __future__ import annotations

import math
import os

from .fmu import FMUInfo, FMUInstance, FMUStepError

__all__ = ["DEFAULT_TOLERANCE", "ModelExchangeFMU"]

#: CVode's relative tolerance when neither the scenario nor the FMU gives one.
DEFAULT_TOLERANCE = 1e-8


class _HeldInputs:
    """What ``fmpy.sundials.CVodeSolver`` asks of its ``input``: inputs here are written by
    :meth:`ModelExchangeFMU.set` and held, so between communication points there is nothing
    to apply."""

    def apply(self, time, continuous=True, discrete=True, after_event=False) -> None:
        return None


class ModelExchangeFMU(FMUInstance):
    """A model-exchange instance, integrated with CVode between communication points."""

    interface = "model-exchange"

    def __init__(
        self,
        info: FMUInfo | str | os.PathLike,
        *,
        tolerance: float | None = None,
        instance_name: str = "plant",
        unzipdir=None,
    ):
        super().__init__(info, instance_name=instance_name, unzipdir=unzipdir)
        self.tolerance = float(tolerance or self.info.default_tolerance or DEFAULT_TOLERANCE)
        md = self.info._model_description
        self.n_states = int(md.numberOfContinuousStates)
        self.n_indicators = int(md.numberOfEventIndicators or 0)
        # FMI 1.0 has no completedIntegratorStepNotNeeded: fmiCompletedIntegratorStep is always called
        self._needs_completed_step = self._fmi1 or bool(md.modelExchange.needsCompletedIntegratorStep)
        self._discrete = {
            v.name for v in self.info.variables.values() if v.variability in ("discrete", "fixed", "tunable")
        }
        self._solver = None
        self._time = 0.0
        self._restart = False
        self._next_event: float | None = None
        #: Called with a message where the FMU's data needed a repair (zero state nominals).
        self.on_note = None
        self._nominals_said = False

    def _fmpy_class(self) -> type:
        from fmpy.fmi1 import FMU1Model
        from fmpy.fmi2 import FMU2Model
        from fmpy.fmi3 import FMU3Model

        return FMU3Model if self._fmi3 else FMU1Model if self._fmi1 else FMU2Model

    def _initialize_fmi1(self, start_time: float, stop_time: float | None) -> None:
        """FMI 1.0: ``fmiSetTime(tStart)``, then ``fmiInitialize`` with the relative tolerance
        (FMI 1.0 model exchange has no stop time); its event info starts the event iteration."""
        fmu = self._fmu
        self._call("fmiSetTime", fmu.setTime, start_time)
        info = self._call("fmiInitialize", fmu.initialize, b"\x01", self.tolerance)
        self._fmi1_event_info = info

    # -- life cycle -------------------------------------------------------------

    def start(self, parameters=None, *, start_time: float = 0.0, stop_time: float | None = None) -> None:
        """Initialise (see :meth:`FMUInstance.start`), run the initial event iteration and
        enter Continuous-Time Mode with a fresh CVode at *start_time*."""
        self._solver = None
        super().start(parameters, start_time=start_time, stop_time=stop_time)
        self._time = float(start_time)
        self._event_iteration()
        if not self._fmi1:
            self._call("EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        self._solver = self._new_solver(start_time)
        self._restart = False

    def reset(self) -> None:
        self._solver = None
        super().reset()

    def close(self) -> None:
        self._solver = None
        super().close()

    def _new_solver(self, t: float):
        from fmpy.sundials import CVodeSolver

        fmu = self._fmu
        return CVodeSolver(
            nx=self.n_states,
            nz=self.n_indicators,
            get_x=fmu.getContinuousStates,
            set_x=fmu.setContinuousStates,
            get_dx=fmu.getContinuousStateDerivatives if self._fmi3 else fmu.getDerivatives,
            get_z=fmu.getEventIndicators,
            get_nominals=self._nominals,
            set_time=fmu.setTime,
            input=_HeldInputs(),
            startTime=t,
            relativeTolerance=self.tolerance,
        )

    def _nominals(self, buffer, n: int) -> None:
        """The FMU's state nominals into CVode's absolute-tolerance buffer, with any that is
        not a positive finite number (FMI requires nominal > 0) replaced by 1, the FMI
        default: a nominal of 0 gives CVode an absolute tolerance of 0 ("Initial ewt has
        component(s) equal to zero"). Said once per instance to ``on_note``, if set."""
        import numpy as np

        if self._fmi1:
            self._fmu.getNominalContinuousStates(buffer, n)
        else:
            self._fmu.getNominalsOfContinuousStates(buffer, n)
        values = np.ctypeslib.as_array(buffer, (n,))
        bad = ~(np.isfinite(values) & (values > 0))
        if bad.any():
            if self.on_note is not None and not self._nominals_said:
                self._nominals_said = True
                self.on_note(
                    f"{self.info.path.name}: state nominals {values[bad].tolist()} (not > 0, as FMI requires) "
                    "are taken as 1 for CVode's absolute tolerance"
                )
            values[bad] = 1.0

    def _event_iteration(self, *, k: int | None = None) -> None:
        """Update the discrete states until the FMU needs no more (in Event Mode)."""
        if self._fmi1:
            return self._fmi1_event_iteration(k=k)
        update = self._fmu.updateDiscreteStates if self._fmi3 else self._fmu.newDiscreteStates
        for _ in range(1000):
            needed, terminate, _, _, defined, next_time = self._call(
                "the event iteration", update, k=k, time=self._time
            )
            if terminate:
                raise FMUStepError(
                    f"{self.info.path.name}: the FMU asked to terminate at t = {self._time:.6g} s{self._log_tail()}",
                    step=k,
                    time=self._time,
                )
            if not needed:
                self._next_event = float(next_time) if defined else None
                return
        raise FMUStepError(
            f"{self.info.path.name}: the event iteration at t = {self._time:.6g} s did not converge "
            f"in 1000 updates{self._log_tail()}",
            step=k,
            time=self._time,
        )

    def _fmi1_event_iteration(self, *, k: int | None = None) -> None:
        """FMI 1.0: ``fmiEventUpdate`` until ``iterationConverged`` (fmiInitialize's event info
        first, right after the start); its ``upcomingTimeEvent`` gives the next time event."""
        info, self._fmi1_event_info = getattr(self, "_fmi1_event_info", None), None
        for _ in range(1000):
            if info is None:
                info = self._call("fmiEventUpdate", self._fmu.eventUpdate, k=k, time=self._time)
            converged, _, _, terminate, upcoming, next_time = info
            if terminate:
                raise FMUStepError(
                    f"{self.info.path.name}: the FMU asked to terminate at t = {self._time:.6g} s{self._log_tail()}",
                    step=k,
                    time=self._time,
                )
            if converged:
                self._next_event = float(next_time) if upcoming else None
                return
            info = None
        raise FMUStepError(
            f"{self.info.path.name}: the event iteration at t = {self._time:.6g} s did not converge "
            f"in 1000 updates{self._log_tail()}",
            step=k,
            time=self._time,
        )

    def _handle_event(self, *, k: int | None = None, action=None) -> None:
        """Event Mode, ``action()`` there (writing a discrete input), the event iteration, back
        to Continuous-Time Mode; CVode restarts. (FMI 1.0 has no modes: the action, then the
        event iteration.)"""
        if not self._fmi1:
            self._call("EnterEventMode", self._fmu.enterEventMode, k=k, time=self._time)
        if action is not None:
            action()
        self._event_iteration(k=k)
        if not self._fmi1:
            self._call("EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode, k=k, time=self._time)
        self._restart = True

    # -- values -----------------------------------------------------------------

    def set(self, name: str, value: float, *, k: int | None = None, time: float | None = None) -> None:
        """Write one input; a discrete one at an event (FMI: only in Event Mode)."""
        if self._solver is None or name not in self._discrete:
            super().set(name, value, k=k, time=time)
            self._restart = self._solver is not None
            return
        self._handle_event(k=k, action=lambda: super(ModelExchangeFMU, self).set(name, value, k=k, time=time))

    def writer(self, name: str, values):
        """As :meth:`FMUInstance.writer` (each value checked once), writing through :meth:`set`,
        which restarts the integrator or handles the event the write makes."""
        values = list(values)
        super().writer(name, values)

        def write(i: int, *, k: int | None = None, time: float | None = None) -> None:
            self.set(name, values[i], k=k, time=time)

        return write

    def get_state(self):
        """A snapshot: the FMU state (FMI ``GetFMUstate``) and the integrator's time."""
        return (super().get_state(), self._time, self._next_event)

    def set_state(self, state) -> None:
        fmu_state, self._time, self._next_event = state
        super().set_state(fmu_state)
        self._restart = True

    def free_state(self, state) -> None:
        super().free_state(state[0])

    # -- time -------------------------------------------------------------------

    def do_step(self, t: float, h: float, *, k: int | None = None) -> None:
        """Integrate from *t* to *t + h* with the inputs held, stopping at every event."""
        if self._solver is None:
            raise FMUStepError(f"{self.info.path.name}: step before start", step=k, time=t)
        if not math.isclose(t, self._time, rel_tol=1e-12, abs_tol=1e-12):
            raise FMUStepError(
                f"{self.info.path.name}: step from t = {t!r} s, but the integration is at {self._time!r} s",
                step=k,
                time=t,
            )
        end = t + h
        while not math.isclose(self._time, end, rel_tol=1e-12, abs_tol=1e-15) and self._time < end:
            self._advance(end, k)
        self._time = end

    def _advance(self, end: float, k: int | None) -> None:
        """One stretch of CVode: to *end*, or to the next time event, or to a state event."""
        fmu, solver = self._fmu, self._solver
        if self._restart:
            self._call("restarting CVode", solver.reset, self._time, k=k, time=self._time)
            self._restart = False
        target = end
        time_event = self._next_event is not None and self._next_event < end
        if time_event:
            target = max(self._next_event, self._time)
        state_event, _, reached = self._call("CVode", solver.step, self._time, target, k=k, time=self._time)
        self._time = float(reached)
        self._call("SetTime", fmu.setTime, self._time, k=k, time=self._time)
        step_event = False
        if self._needs_completed_step:
            done = self._call("CompletedIntegratorStep", fmu.completedIntegratorStep, k=k)
            step_event, terminate = (done, False) if self._fmi1 else done  # FMI 1.0: callEventUpdate only
            if terminate:
                raise FMUStepError(
                    f"{self.info.path.name}: the FMU asked to terminate at t = {self._time:.6g} s{self._log_tail()}",
                    step=k,
                    time=self._time,
                )
        at_time_event = time_event and math.isclose(self._time, target, rel_tol=1e-12, abs_tol=1e-15)
        if state_event or step_event or at_time_event:
            self._handle_event(k=k)
