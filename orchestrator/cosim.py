"""The co-simulation master: sensor, controller, plant and observer, once per control period."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field

import numpy as np

from onoff_cosim.controller.noise import NoiseDraws, draw_noise
from onoff_cosim.controller.openloop import nominal_trajectory
from onoff_cosim.controller.planning import Plan
from onoff_cosim.controller.simulate import ControlStep, OnlineController
from onoff_cosim.controller.switching import switch_ons, switching_energy
from onoff_cosim.plant_fmu import FMUStepError, unpack_fmu

from .errors import UserError
from .isolation import Child, ChildFailure, step_error
from .plant import DiscretePlant, FMUPlant, Plant, PlantError
from .runlog import NullObserver, RunLog, RunObserver
from .scenario import Scenario

__all__ = ["CoSimulation", "RunLog", "RunResult"]


@dataclass
class RunResult:
    """One closed-loop run; ``error`` is set when the plant failed mid-run (the log holds what ran)."""

    scenario: str
    seed: int | list
    plant: str
    final_state: np.ndarray | None
    cost: float | None
    measurement_times: tuple[int, ...]
    update_times: tuple[int, ...]
    switches: int
    sensor_J: float
    actuator_J: float
    ip_solved: int
    tail_proven: bool
    log: RunLog | None
    nominal: np.ndarray
    tail_costs: dict
    error: str | None = None
    error_step: int | None = None
    error_time: float | None = None
    reduced_cost: float | None = None  # the plan's reduced objective (eq. 16), for the recording
    units: dict = field(default_factory=dict)  # state name -> unit, from the FMU (for the recording)

    def summary(self) -> dict:
        """The ``run --json`` fields (without ``rrd``)."""
        return {
            "scenario": self.scenario,
            "seed": self.seed,
            "plant": self.plant,
            "final_state": None if self.final_state is None else [float(v) for v in self.final_state],
            "cost": self.cost,
            "measurement_times": list(self.measurement_times),
            "update_times": list(self.update_times),
            "switches": self.switches,
            "energy": {"sensor_J": self.sensor_J, "actuator_J": self.actuator_J},
            "ip_solved": self.ip_solved,
            "tail_proven_optimal": self.tail_proven,
            "error": self.error,
        }


class CoSimulation:
    """Closed-loop runs of one scenario and plan against one plant instance.

    Configure once (the FMU is loaded, checked and instantiated here), then call
    :meth:`run` for each seed; the FMU is reset between runs. ``plant`` is
    ``"fmu"`` or ``"discrete"`` (the design model itself); ``solver`` the tail
    backend. With ``isolate`` (the default) an FMU plant and the loop run in a child
    process (:mod:`.isolation`): a crash or a step longer than ``[plant] step_timeout``
    ends the run with an error and what ran, not the tool. ``events`` (in that child)
    receives the run log's events as they happen.
    """

    def __init__(
        self,
        scenario: Scenario,
        plan: Plan,
        *,
        plant: str = "fmu",
        solver: str = "exact",
        lut=None,
        time_limit: float = 10.0,
        isolate: bool = True,
        unzipdir=None,
        events=None,
    ):
        self.scenario = scenario
        self.plan = plan
        self._send_event = events  # in the child: where the run log's events go as they happen
        self.model = model = scenario.model
        if plant not in ("fmu", "discrete"):
            raise UserError(f"--plant must be 'fmu' or 'discrete', got {plant!r}")
        if plant == "fmu" and model.Q.shape[0] != 1:
            raise UserError("[noise] Q: an FMU plant takes one disturbance input; Q must be a scalar")
        self._child = self._unzipdir = None
        if plant == "fmu" and isolate:
            # The parent keeps the checked contract (identity, variables) and runs nothing native.
            self.plant: Plant = FMUPlant(scenario.plant, model, C_act=scenario.C_act, instantiate=False)
        elif plant == "fmu":  # in the child (or on request): checked by the parent already if unpacked there
            self.plant = FMUPlant(
                scenario.plant, model, C_act=scenario.C_act, unzipdir=unzipdir, checked=unzipdir is not None
            )
        else:
            self.plant = DiscretePlant(model)
        self.controller = OnlineController(
            model,
            plan.open_loop.bits,
            plan.measurement_times,
            plan.updates.times,
            method=solver,
            time_limit=time_limit,
            lut=lut,
        )
        self.substeps = round(model.Ts / scenario.plant.step)
        self.h = model.Ts / self.substeps
        # The supply ripple at the start of every fine step of every period, volts (None when off).
        fine = [[(k * self.substeps + j) * self.h for j in range(self.substeps)] for k in range(model.N)]
        ripple = scenario.ripple
        self._ripple = np.array([[ripple.at(t) for t in row] for row in fine]) if ripple.enabled else None
        self.nominal = nominal_trajectory(model, plan.open_loop.bits)
        if plant == "fmu" and isolate:
            self._start_child(solver=solver, lut=lut, time_limit=time_limit)
        elif plant == "fmu":
            self._check_model()

    def _check_model(self) -> None:
        """Compare the plant with ``[model]`` over one probe period each: ON from the mean
        x(0), and OFF from x(0) one standard deviation away (if the map sets x(0)). A
        relative mismatch (W-norm of the difference over that of the response) above
        ``[plant] model_tolerance`` is an error: the controller would plan for another plant."""
        model, spec = self.model, self.scenario.plant
        self.plant.check_reset(model.x0)
        starts = [(model.x0, 1)]
        if spec.map.initial_state:
            starts.append((model.x0 + np.sqrt(np.clip(np.diag(model.P0), 0.0, None)), 0))
        worst = 0.0
        for x0, bit in starts:
            self.plant.start(x0)
            self.plant.hold(0, bit, 0.0)
            got = self.plant.state()
            want = model.A @ x0 + model.B[:, 0] * model.levels[bit]
            scale = np.sqrt(model.weighted_cost(want - x0)) + np.sqrt(model.weighted_cost(want)) * 1e-12
            worst = max(worst, float(np.sqrt(model.weighted_cost(got - want)) / max(scale, 1e-300)))
        if worst > spec.model_tolerance:
            raise PlantError(
                f"[model] does not fit the plant: over one probe period the FMU and A, B differ by {worst:.3g} "
                f"relative (W-norm), more than [plant] model_tolerance = {spec.model_tolerance:g}. Identify the "
                "model from the FMU (onoff-cosim identify SCENARIO) or check [plant.map] state."
            )

    def _start_child(self, **options) -> None:
        """Fork the child that runs the closed loop with the FMU (see :mod:`.isolation`)."""
        self._unzipdir = unpack_fmu(self.plant.info)
        scenario, plan, unzipdir = self.scenario, self.plan, self._unzipdir

        def factory(heartbeat, send_event):
            inner = CoSimulation(scenario, plan, isolate=False, unzipdir=unzipdir, events=send_event, **options)
            inner.plant.heartbeat = heartbeat
            return inner

        try:
            self._child = Child(factory, step_timeout=scenario.plant.step_timeout, name=self.plant.info.path.name)
        except ChildFailure as failure:
            self.close()
            raise PlantError(str(step_error(self.plant.info.path.name, failure, k=None, **self._grid()))) from None
        except BaseException:
            self.close()
            raise

    def _grid(self) -> dict:
        return dict(steps_before=0, substeps=self.substeps, h=self.h)

    def close(self) -> None:
        if self._child is not None:
            self._child.close()
            self._child = None
        self.plant.close()
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, seed, *, log: bool = True) -> RunResult:
        """One closed-loop run; ``seed`` (an int, or a list such as [campaign seed, sample])
        fixes every draw (x(0), w, v). With ``log`` the result carries the :class:`RunLog`."""
        if self._child is not None:
            return self._run_in_child(seed, log)
        draws = draw_noise(self.model, np.random.default_rng(seed))
        observer = self._new_log() if log else NullObserver()
        if log and self._send_event is not None:
            observer = _Forwarding(observer, self._send_event)
        steps, final, failure = self._loop(draws, observer)
        return self._result(seed, steps, final, failure, getattr(observer, "log", observer) if log else None)

    def _new_log(self) -> RunLog:
        sc = self.scenario
        return RunLog(sc.sensor_energy_J, sc.C_act, self.model.levels, Ts=self.model.Ts)

    def _run_in_child(self, seed, log: bool) -> RunResult:
        """The run in the child; if the child dies or hangs, the result of what it reported."""
        mirror, steps = (self._new_log() if log else None), []

        def on_event(event) -> None:
            kind, k, *rest = event
            if kind == "control":
                x, y, act = rest
                steps.append(act)
                mirror.control(k, lambda: x, y, act)
            else:
                getattr(mirror, kind)(k, rest[0])

        try:
            return self._child.call("run", seed, log=log, on_event=on_event if log else None)
        except ChildFailure as failure:
            exc = step_error(self.plant.info.path.name, failure, k=None, **self._grid())
            return self._result(seed, steps, None, (exc.step, exc), mirror)

    def _loop(self, draws: NoiseDraws, observer: RunObserver):
        """The closed loop: (controller records, final state or None, (step, FMU failure) or None)."""
        ctrl, plant, steps, k = self.controller, self.plant, [], 0
        ctrl.reset()
        try:
            plant.start(draws.x0)
            for k in range(self.model.N):
                y = plant.measured() + draws.v[k] if ctrl.measures(k) else None
                steps.append(act := ctrl.step(k, y))
                observer.control(k, plant.state, y, act)
                w = float(draws.w[k][0])  # the per-period Gaussian, and the ripple at the fine step
                w = w if self._ripple is None else w + self._ripple[k]
                observer.period(k, plant.hold(k, act.bit, w, trace=observer.fine))
            return steps, plant.state(), None
        except FMUStepError as exc:
            observer.failed(k, getattr(exc, "partial", None))
            return steps, None, (k if exc.step is None else exc.step, exc)

    def _result(self, seed, steps: list[ControlStep], final, failure, log) -> RunResult:
        model, counters = self.model, self.plant.counters()
        applied = self.controller.nominal.copy()
        applied[: len(steps)] = [s.bit for s in steps]
        switches = counters.switches if counters.switches is not None else switch_ons(applied)
        own_energy = counters.energy_J
        charged = switching_energy(self.scenario.C_act, model.levels, float(switch_ons(applied)))
        samples = sum(1 for s in steps if s.measured)
        return RunResult(
            scenario=self.scenario.name,
            seed=seed,
            plant=self.plant.kind,
            final_state=final,
            cost=None if final is None else float(model.weighted_cost(final - model.xd)),
            measurement_times=tuple(self.plan.measurement_times),
            update_times=tuple(self.plan.updates.times),
            switches=switches,
            sensor_J=samples * self.scenario.sensor_energy_J,
            actuator_J=own_energy if own_energy is not None else charged,
            ip_solved=sum(s.solved for s in steps),
            tail_proven=all(s.tail.proven_optimal for s in steps if s.tail is not None),
            log=log,
            nominal=self.nominal,
            tail_costs={s.k: s.tail_cost for s in steps if s.updated},
            error=None if failure is None else str(failure[1]),
            error_step=None if failure is None else failure[0],
            error_time=None if failure is None else failure[1].time,
            reduced_cost=self.plan.reduced_cost,
            units=self._units(),
        )

    def _units(self) -> dict:
        """The state outputs' units, as the FMU declares them (none for the design model)."""
        info = getattr(self.plant, "info", None)
        if info is None:
            return {}
        return {s: info.variables[s].unit for s in self.scenario.plant.map.state if s in info.variables}


class _Forwarding(RunObserver):
    """In the child: a run log that also sends each event to the parent as it happens, so the
    parent holds what ran if the child dies mid-run."""

    def __init__(self, log: RunLog, send):
        self.log, self._send, self.fine = log, send, log.fine

    def control(self, k, state, y, act) -> None:
        x = state()
        self.log.control(k, lambda: x, y, act)
        self._send(("control", k, x, y, act))

    def period(self, k, period) -> None:
        self.log.period(k, period)
        self._send(("period", k, period))

    def failed(self, k, partial) -> None:
        self.log.failed(k, partial)
        self._send(("failed", k, partial))
