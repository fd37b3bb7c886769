"""The co-simulation master: closed-loop runs of one scenario and plan against one plant.

One loop (:func:`.loop.run_closed_loop`) runs every run. An FMU plant runs it in a child
process (:mod:`.isolation`): the parent checks the FMU (:func:`.fmuplant.map_fmu`) and
runs no native code; the child builds the :class:`~.fmuplant.FMUPlant` from that check,
runs the loop and streams its events into the parent's one :class:`~.observers.RunLog`,
which therefore holds what ran however the child ends. The design model runs it here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from multiprocessing import sharedctypes
from pathlib import Path

import numpy as np

from onoff_cosim.controller.noise import NoiseDraws, draw_noise
from onoff_cosim.controller.online import ControlStep, OnlineController
from onoff_cosim.controller.openloop import nominal_trajectory
from onoff_cosim.controller.planning import Plan
from onoff_cosim.controller.switching import switch_ons
from onoff_cosim.plant_fmu import FMUStepError

from ..config.scenario import Scenario
from ..errors import ControllerFailed, RunFailed, UserError
from .fmuplant import FMUPlant, MappedFMU, check_design_model, map_fmu
from .isolation import ChildFailure, FMUChild, step_error
from .loop import LoopOutcome, run_closed_loop
from .observers import RunLog, RunObserver
from .plant import Counters, DiscretePlant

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
    input_unit: str | None = None  # the command's unit: [input] unit, else the FMU command input's declared one
    objective: str | None = None  # what Step 2 minimised for the plan that ran ("paper" or "closed-loop")
    controller: str = "python"  # the Python controller, or the path of the controller FMU in the loop
    failed: str | None = None  # what failed when ``error`` is set: "plant" or "controller FMU"
    interim: dict | None = None  # the plan's interim decision: its steps, the inputs it applied, the nominal ones

    def interim_text(self) -> str | None:
        """What the interim decision did, for people: "inputs 15-16 from the innovation at 15:
        01 (nominal 10)" (None without one)."""
        d = self.interim
        if d is None:
            return None
        applied, nominal = "".join(map(str, d["applied"])), "".join(map(str, d["nominal"]))
        first, last = d["inputs"]
        return f"inputs {first}-{last} from the innovation at {d['measurement']}: {applied} (nominal {nominal})"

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
            "objective": self.objective,
            "switches": self.switches,
            "energy": {"sensor_J": self.sensor_J, "actuator_J": self.actuator_J},
            "ip_solved": self.ip_solved,
            "tail_proven_optimal": self.tail_proven,
            "controller": self.controller,
            "interim": self.interim,
            "error": self.error,
        }


class CoSimulation:
    """Closed-loop runs of one scenario and plan against one plant instance.

    Configure once (the FMU is checked and, in its child process, instantiated and probed
    here), then call :meth:`run` for each seed; the FMU is reset between runs. ``plant``
    is ``"fmu"`` or ``"discrete"`` (the design model itself); ``solver`` the tail backend.
    A crash of the FMU or a step longer than ``[plant] step_timeout`` ends the run with an
    error and what ran, not the tool.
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
        mapped: MappedFMU | None = None,
        notes: bool = True,
        controller_fmu=None,
    ):
        """``mapped``: the FMU already checked against the scenario (:func:`.fmuplant.map_fmu`);
        ``isolate=False`` runs an FMU plant in this process (to measure what isolation costs);
        ``notes=False`` keeps the check's warnings to itself (a campaign's workers, whose parent
        said them once); ``controller_fmu``: the controller FMU of ``export-controller`` in the
        loop in place of the Python controller (software in the loop), loaded where the loop
        runs (for an FMU plant, in its child process)."""
        self.scenario, self.plan, self.model = scenario, plan, scenario.model
        if plant not in ("fmu", "discrete"):
            raise UserError(f"--plant must be 'fmu' or 'discrete', got {plant!r}")
        if plant == "fmu" and self.model.Q.shape[0] != 1:
            raise UserError("[noise] Q: an FMU plant takes one disturbance input; Q must be a scalar")
        self.kind = plant
        self.controller = OnlineController(
            self.model,
            plan.open_loop.bits,
            plan.measurement_times,
            plan.updates.times,
            method=solver,
            time_limit=time_limit,
            lut=lut,
            interim=plan.interim,
            aims=plan.aims,
            gate=scenario.sensing.gate,
        )
        self.nominal = nominal_trajectory(self.model, plan.open_loop.bits)
        self.controller_fmu = controller_fmu
        make_controller = self._controller_maker(controller_fmu)
        ripple = self._ripple()
        if plant == "fmu":
            self.mapped: MappedFMU | None = mapped or map_fmu(
                scenario.plant, self.model, C_act=scenario.planning.C_act, notes=notes
            )
            self.identity = self.mapped.identity
            if isolate:
                loop = _IsolatedLoop(self.mapped, make_controller, ripple, self.model, controller_fmu, notes=notes)
                self._loop = loop
            else:
                self._loop = _LocalLoop(_probed(self.mapped, self.model, notes=notes), make_controller(), ripple)
        else:
            self.mapped, self.identity = None, DiscretePlant.identity
            self._loop = _LocalLoop(DiscretePlant(self.model), make_controller(), ripple)

    def _controller_maker(self, controller_fmu):
        """What makes the loop's controller: the Python one, or the controller FMU (checked
        here against the plan without loading its code, loaded by the call; ``phase`` the
        flag it raises while its code runs, see :class:`.controllerfmu.FMUController`)."""
        if controller_fmu is None:
            return lambda phase=None: self.controller
        from .controllerfmu import FMUController, check_controller_fmu

        p = self.plan
        plan = (self.model, p.open_loop.bits, p.measurement_times, p.updates.times, p.interim, p.aims)
        check_controller_fmu(controller_fmu, *plan)
        return lambda phase=None: FMUController(controller_fmu, *plan, phase=phase)

    def _ripple(self) -> np.ndarray | None:
        """The supply ripple at the start of every fine step (``[plant] step``) of every period,
        volts (None when off); the design model takes its mean over each period."""
        dist, model = self.scenario.disturbance, self.model
        if not dist.ripple:
            return None
        n = round(model.Ts / self.scenario.plant.step)
        h = model.Ts / n
        return np.array([[dist.ripple_at((k * n + j) * h) for j in range(n)] for k in range(model.N)])

    def close(self) -> None:
        self._loop.close()

    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, seed, *, log: bool = True) -> RunResult:
        """One closed-loop run; ``seed`` (an int, or a list such as [campaign seed, sample])
        fixes every draw (x(0), w, v). With ``log`` the result carries the :class:`RunLog`."""
        draws = draw_noise(self.model, np.random.default_rng(seed))
        sc = self.scenario
        runlog = (
            RunLog(sc.sensing.energy_per_sample, sc.planning.actuation_of(self.model), Ts=self.model.Ts)
            if log
            else None
        )
        return self._result(seed, self._loop.run(draws, runlog or RunObserver()), runlog)

    def run_batch(self, seeds) -> list[RunResult | None]:
        """Runs of ``seeds`` without logs, as :meth:`run` makes them, in one exchange with the
        FMU's process (a campaign's chunk). The results come in order and end at the first run
        whose plant failed (its ``error`` set). If the FMU's process dies or hangs in a run, the
        results of the runs before it in the batch die with it (None in their places)."""
        return self.start_batch(seeds)()

    def start_batch(self, seeds):
        """:meth:`run_batch` begun: an FMU's process starts on the runs at once, and the call
        returned gives their results (waiting for them), so that another co-simulation's
        process (the open loop of a campaign) can run its batch meanwhile. The design model
        runs its batch when the results are asked for."""
        seeds = list(seeds)
        draws = [draw_noise(self.model, np.random.default_rng(seed)) for seed in seeds]
        collect = self._loop.start_batch(draws)

        def results() -> list[RunResult | None]:
            outcomes = zip(seeds, collect(), strict=False)
            return [None if o is None else self._result(seed, o, None) for seed, o in outcomes]

        return results

    @property
    def concurrent(self) -> bool:
        """Whether :meth:`start_batch` runs in a process of its own (an isolated FMU plant)."""
        return isinstance(self._loop, _IsolatedLoop)

    def _result(self, seed, outcome: LoopOutcome, log: RunLog | None) -> RunResult:
        model, sc, steps = self.model, self.scenario, outcome.steps
        applied = self.controller.nominal.copy()
        applied[: len(steps)] = [s.bit for s in steps]
        counters, failure = outcome.counters, outcome.failure
        switches = counters.switches if counters.switches is not None else switch_ons(applied)
        charged = float(sc.planning.actuation_of(model).energy(applied))
        final, cost = outcome.final_state, None
        if final is not None:
            with np.errstate(over="ignore", invalid="ignore"):
                cost = float(model.weighted_cost(final - model.xd))
            if not math.isfinite(cost) and failure is None:  # finite outputs, a cost that overflows
                failure = FMUStepError(
                    f"the cost (x - xd)' W (x - xd) of the final state {list(map(float, final))} is {cost}, not a "
                    "finite number: [task] W or [plant] output_limit is too large for it",
                    step=model.N,
                    time=model.N * model.Ts,
                )
                outcome = replace(outcome, failure_step=model.N)
                cost = None
        return RunResult(
            scenario=sc.name,
            seed=seed,
            plant=self.kind,
            final_state=final,
            cost=cost,
            measurement_times=tuple(self.plan.measurement_times),
            update_times=tuple(self.plan.updates.times),
            switches=switches,
            sensor_J=sum(1 for s in steps if s.measured) * sc.sensing.energy_per_sample,
            actuator_J=counters.energy_J if counters.energy_J is not None else charged,
            ip_solved=sum(s.solved for s in steps),
            tail_proven=all(s.tail.proven_optimal for s in steps if s.tail is not None),
            log=log,
            nominal=self.nominal,
            tail_costs={s.k: s.tail_cost for s in steps if s.updated},
            error=None if failure is None else str(failure),
            failed=None if failure is None else _failed_part(failure),
            error_step=outcome.failure_step,
            error_time=None if failure is None else failure.time,
            reduced_cost=self.plan.reduced_cost,
            objective=self.plan.objective,
            controller="python" if self.controller_fmu is None else str(self.controller_fmu),
            interim=self._interim_applied(steps),
            units=self.mapped.units() if self.mapped is not None else {},
            input_unit=self.scenario.input_unit or (self.mapped.command_unit() if self.mapped is not None else None),
        )

    def _interim_applied(self, steps) -> dict | None:
        """What the plan's interim decision did in this run (None without one)."""
        d = self.plan.interim
        if d is None:
            return None
        span = range(d.first_step, d.update_step)
        applied = [int(steps[k].bit) for k in span if k < len(steps)]
        nominal = [int(self.plan.open_loop.bits[k]) for k in span]
        return {"measurement": d.measure_step, "inputs": [span[0], span[-1]], "applied": applied, "nominal": nominal}


def _failed_part(failure: Exception) -> str:
    """What a run's failure was in: the controller FMU in the loop, or the plant."""
    from .controllerfmu import ControllerFMUError

    return "controller FMU" if isinstance(failure, ControllerFMUError) else "plant"


def _probed(mapped: MappedFMU, model, unzipdir=None, heartbeat=None, notes: bool = True) -> FMUPlant:
    """The FMU instantiated, its reset checked and its fit to ``[model]`` probed; ``notes=False``
    keeps what it finds (a broken reset, state nominals) to itself: a campaign's workers, whose
    parent's probe said it once."""
    plant = FMUPlant(mapped, unzipdir=unzipdir, notes=notes)
    plant.heartbeat = heartbeat
    try:
        plant.check_reset(model.x0, say=notes)
        check_design_model(plant, model)
    except BaseException:
        plant.close()
        raise
    return plant


class _LocalLoop:
    """The loop in this process (the design model as the plant)."""

    def __init__(self, plant, controller: OnlineController, ripple):
        self.plant, self.controller, self.ripple = plant, controller, ripple

    def run(self, draws: NoiseDraws, observer: RunObserver) -> LoopOutcome:
        return run_closed_loop(self.plant, self.controller, draws, observer, ripple=self.ripple)

    def run_batch(self, draws: list[NoiseDraws]) -> list[LoopOutcome]:
        return _batch(self.run, draws)

    def start_batch(self, draws: list[NoiseDraws]):
        return lambda: self.run_batch(draws)

    def close(self) -> None:
        self.plant.close()
        _close_controller(self.controller)


def _batch(run, draws: list[NoiseDraws], mark=None) -> list[LoopOutcome]:
    """``run(draws, observer)`` for each of ``draws`` (``mark(i)`` first), up to the first
    whose plant failed."""
    outcomes = []
    for i, d in enumerate(draws):
        if mark is not None:
            mark(i)
        outcomes.append(outcome := run(d, RunObserver()))
        if outcome.failure is not None:
            break
    return outcomes


def _close_controller(controller) -> None:
    if hasattr(controller, "close"):  # the controller FMU
        controller.close()


class _LoopHost:
    """In the child: the FMU plant and the controller, running the loop on request. With
    ``stream`` the observer sends each event to the parent as it happens (and the steps
    travel only that way); without, the outcome carries the steps."""

    def __init__(self, plant: FMUPlant, controller: OnlineController, ripple, send_event, at=None, count=None):
        """``at``: shared with the parent, [the run of a batch under way, ``count()`` as it began]."""
        self.plant, self.controller, self.ripple, self._send = plant, controller, ripple, send_event
        self._at, self._count = at, count

    def run(self, draws: NoiseDraws, stream: bool) -> LoopOutcome:
        observer = _Sender(self._send) if stream else RunObserver()
        return run_closed_loop(self.plant, self.controller, draws, observer, ripple=self.ripple, keep_steps=not stream)

    def run_batch(self, draws: list[NoiseDraws]) -> list[LoopOutcome]:
        """Runs without streaming, one answer for all; ``at`` says which run is under way."""

        def mark(i: int) -> None:
            self._at[0], self._at[1] = i, self._count()

        def run(d: NoiseDraws, observer: RunObserver) -> LoopOutcome:
            return run_closed_loop(self.plant, self.controller, d, observer, ripple=self.ripple)

        return _batch(run, draws, mark)

    def close(self) -> None:
        self.plant.close()
        _close_controller(self.controller)


class _Sender(RunObserver):
    """In the child: each event of the loop sent to the parent's observer, with the fine trace."""

    fine = True

    def __init__(self, send):
        self._send = send

    def control(self, k, state, y, act) -> None:
        self._send(("control", k, state(), y, act))

    def period(self, k, period) -> None:
        self._send(("period", k, period))

    def failed(self, k, partial) -> None:
        self._send(("failed", k, partial))


class _IsolatedLoop:
    """The loop in a child process with the FMU (see :mod:`.isolation`): one round trip per run."""

    def __init__(self, mapped: MappedFMU, make_controller, ripple, model, controller_fmu=None, notes: bool = True):
        self.mapped, self.controller_fmu = mapped, controller_fmu
        self._child = None
        # 1 while the controller FMU's code runs in the child: a death or a hang then is its own
        self._phase = sharedctypes.RawValue("b", 0)
        # the run of a batch under way in the child, and the child's step count as it began
        self._at = sharedctypes.RawArray("q", 2)

        def make(unzipdir, heartbeat, send_event):
            plant = _probed(mapped, model, unzipdir, heartbeat, notes=notes)
            controller = make_controller(phase=self._phase)
            return _LoopHost(plant, controller, ripple, send_event, self._at, heartbeat.count)

        try:
            self._child = FMUChild(mapped, make)
        except (ChildFailure, FMUStepError) as exc:  # a plant failure (exit 3), not the user's mistake
            why = exc.why if isinstance(exc, ChildFailure) else str(exc)
            if self._phase.value:
                name = Path(controller_fmu).name
                raise ControllerFailed(f"the controller FMU {name} failed while it was loaded: {why}") from None
            raise RunFailed(
                f"{mapped.name} failed before the run, while it was loaded and probed (a reset check and one "
                f"control period from x(0)): {why}"
            ) from None

    def _error(self, failure: ChildFailure):
        m = self.mapped
        exc = step_error(m.name, failure, k=None, steps_before=0, substeps=m.substeps, h=m.h)
        if self._phase.value:  # the child died or hung inside the controller FMU, not the plant
            from .controllerfmu import ControllerFMUError

            return ControllerFMUError(
                f"the controller FMU {Path(self.controller_fmu).name}: {failure.why}", step=exc.step, time=exc.time
            )
        return exc

    def run(self, draws: NoiseDraws, observer: RunObserver) -> LoopOutcome:
        """The run in the child; if the child dies or hangs, the outcome of what it reported."""
        stream = observer.fine
        steps: list[ControlStep] = []

        def on_event(event) -> None:
            kind, k, *rest = event
            if kind == "control":
                x, y, act = rest
                steps.append(act)
                observer.control(k, lambda: x, y, act)
            else:
                getattr(observer, kind)(k, rest[0])

        try:
            outcome = self._child.call("run", draws, stream, on_event=on_event if stream else None)
        except ChildFailure as failure:
            exc = self._error(failure)
            return LoopOutcome(steps, None, exc, exc.step, Counters())
        outcome = self._noted(outcome)
        return outcome if outcome.steps is not None else replace(outcome, steps=steps)

    def run_batch(self, draws: list[NoiseDraws]) -> list[LoopOutcome | None]:
        """The runs in the child, one round trip for all (see :meth:`CoSimulation.run_batch`)."""
        return self.start_batch(draws)()

    def start_batch(self, draws: list[NoiseDraws]):
        """:meth:`run_batch` sent to the child; the call returned waits for its outcomes."""
        try:
            start = self._child.request("run_batch", draws)
        except ChildFailure as failure:
            failed = self._failed_batch(failure)
            return lambda: failed

        def collect() -> list[LoopOutcome | None]:
            try:
                outcomes = self._child.answer(start)
            except ChildFailure as failure:
                return self._failed_batch(failure)
            return [self._noted(outcome) for outcome in outcomes]

        return collect

    def _failed_batch(self, failure: ChildFailure) -> list[LoopOutcome | None]:
        """A batch whose child died or hung in run i, after the steps it had done in it."""
        i, began = self._at
        exc = self._error(ChildFailure(failure.why, self._child.progress - began))
        return [None] * i + [LoopOutcome([], None, exc, exc.step, Counters())]

    def _noted(self, outcome: LoopOutcome) -> LoopOutcome:
        """The outcome with its failure's text saying if the memory limit may be the cause."""
        if outcome.failure is not None and (note := self._child.memory_note(str(outcome.failure))):
            failure = FMUStepError(f"{outcome.failure}{note}", step=outcome.failure.step, time=outcome.failure.time)
            failure.partial = getattr(outcome.failure, "partial", None)
            outcome = replace(outcome, failure=failure)
        return outcome

    def close(self) -> None:
        if self._child is not None:
            self._child.close()
            self._child = None
