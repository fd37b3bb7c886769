"""The co-simulation master: plant step, sensor, estimator, planner, once per control period."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from onoff_cosim.controller.planning import Plan, nominal_trajectory
from onoff_cosim.controller.simulate import OnlineController, draw_noise
from .errors import UserError
from .plant import DiscretePlant, FMUPlant
from .scenario import Scenario
from onoff_cosim.plant_fmu import FMUStepError

__all__ = ["CoSimulation", "RunLog", "RunResult"]


@dataclass
class RunLog:
    """Everything a run produced, as arrays, for the recording and the CSV/Parquet files."""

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
    updates: list = field(default_factory=list)  # (k, predicted tail cost, solve seconds, proven)
    sensor_energy: list = field(default_factory=list)  # cumulative J at each step
    actuator_energy: list = field(default_factory=list)  # cumulative J at each step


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
    log: RunLog
    nominal: np.ndarray
    error: str | None = None
    error_step: int | None = None
    error_time: float | None = None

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
    backend.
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
    ):
        self.scenario = scenario
        self.plan = plan
        self.model = scenario.model
        if plant not in ("fmu", "discrete"):
            raise UserError(f"--plant must be 'fmu' or 'discrete', got {plant!r}")
        if plant == "fmu" and self.model.Q.shape[0] != 1:
            raise UserError("[noise] Q: an FMU plant takes one disturbance input; Q must be a scalar")
        self.plant = (
            FMUPlant(scenario.plant, self.model, C_act=scenario.C_act) if plant == "fmu" else DiscretePlant(self.model)
        )
        self.controller = OnlineController(
            self.model,
            plan.open_loop.bits,
            plan.measurement_times,
            plan.updates.times,
            method=solver,
            time_limit=time_limit,
            lut=lut,
        )
        self.substeps = round(self.model.Ts / scenario.plant.step)
        self.h = self.model.Ts / self.substeps
        self.nominal = nominal_trajectory(self.model, plan.open_loop.bits)

    def close(self) -> None:
        self.plant.close()

    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, seed, *, log: bool = True, fine: bool = True) -> RunResult:
        """One closed-loop run; ``seed`` (an int, or a list such as [campaign seed, sample])
        fixes every draw (x(0), w, v)."""
        model, sc, ctrl, plant = self.model, self.scenario, self.controller, self.plant
        rng = np.random.default_rng(seed)
        draws = draw_noise(model, rng)
        ripple = sc.ripple
        pm = sc.plant.map if isinstance(plant, FMUPlant) else None
        rec = RunLog()
        ctrl.reset()
        sensor_J = 0.0
        samples = 0
        error = error_step = error_time = None
        Ts, h, n_sub = model.Ts, self.h, self.substeps
        k = 0
        try:
            plant.start(draws.x0)
            for k in range(model.N):
                t_k = k * Ts
                y = None
                if ctrl.measures(k):
                    y = plant.measured() + draws.v[k]
                    sensor_J += sc.sensor_energy_J
                    samples += 1
                    if log:
                        rec.sample_step.append(k)
                        rec.sample_value.append(y.copy())
                if log:
                    rec.true_state.append(plant.state())
                bit = int(ctrl.command(k, y))
                if log:
                    if k in ctrl.tail_costs and ctrl.tail_results and ctrl.tail_results[-1].Tu == k:
                        r = ctrl.tail_results[-1]
                        rec.updates.append((k, r.cost, r.solve_time, r.proven_optimal))
                    elif k in ctrl.tail_costs:
                        rec.updates.append((k, float(ctrl.tail_costs[k]), 0.0, True))
                    rec.step.append(k)
                    rec.step_time.append(t_k)
                    rec.command.append(bit)
                    rec.estimate.append(np.array(ctrl.filter.x))
                    rec.estimate_std.append(ctrl.filter.std)
                plant.apply(bit, step=k, time=t_k)
                w_k = float(draws.w[k][0])
                if isinstance(plant, DiscretePlant):
                    for j in range(n_sub):
                        t = t_k + j * h
                        plant.disturb(w_k + ripple.at(t))
                    plant.end_period()
                    if log and fine:
                        rec.fine_time.append(t_k + Ts)
                        rec.fine_state.append(plant.state())
                        rec.fine_w.append(w_k)
                        rec.fine_voltage.append(model.levels[bit] + w_k)
                else:
                    if not ripple.enabled:
                        plant.disturb(w_k, step=k, time=t_k)
                    for j in range(n_sub):
                        t = (k * n_sub + j) * h
                        w_t = w_k + ripple.at(t)
                        if ripple.enabled:
                            plant.disturb(w_t, step=k, time=t)
                        plant.advance(t, h, step=k)
                        if log and fine:
                            rec.fine_time.append(t + h)
                            rec.fine_state.append(plant.state())
                            rec.fine_w.append(w_t)
                            v = plant.read(pm.voltage) if pm.voltage else model.levels[bit] + w_t
                            rec.fine_voltage.append(v)
                ctrl.advance(model.levels[bit])
                if log:
                    rec.sensor_energy.append(sensor_J)
                    rec.actuator_energy.append(self._actuator_energy(ctrl.bits[: k + 1]))
            final = plant.state()
        except FMUStepError as exc:
            error, error_step, error_time, final = str(exc), exc.step if exc.step is not None else k, exc.time, None
        cost = None if final is None else float(model.weighted_cost(final - model.xd))
        applied = ctrl.bits[: model.N]
        switches = self._switches(applied)
        actuator_J = self._actuator_energy(applied)
        tail_proven = all(r.proven_optimal for r in ctrl.tail_results)
        return RunResult(
            scenario=sc.name,
            seed=seed,
            plant=plant.kind,
            final_state=final,
            cost=cost,
            measurement_times=tuple(self.plan.measurement_times),
            update_times=tuple(self.plan.updates.times),
            switches=switches,
            sensor_J=sensor_J,
            actuator_J=actuator_J,
            ip_solved=ctrl.ip_solved,
            tail_proven=tail_proven,
            log=rec,
            nominal=self.nominal,
            error=error,
            error_step=error_step,
            error_time=error_time,
        )

    def _switches(self, bits) -> int:
        pm = self.scenario.plant.map
        if isinstance(self.plant, FMUPlant) and pm.switches:
            try:
                return int(round(self.plant.read(pm.switches)))
            except FMUStepError:
                pass
        b = np.concatenate([[0], np.asarray(bits, dtype=int)])
        return int(np.sum(np.diff(b) == 1))

    def _actuator_energy(self, bits) -> float:
        """Charging energy: the FMU's counter if mapped, else 1/2 C_act V_on^2 per OFF-to-ON switch."""
        pm = self.scenario.plant.map
        if isinstance(self.plant, FMUPlant) and pm.energy:
            try:
                return float(self.plant.read(pm.energy))
            except FMUStepError:
                pass
        b = np.concatenate([[0], np.asarray(bits, dtype=int)])
        span = self.model.levels[1] - self.model.levels[0]
        return float(np.sum(np.diff(b) == 1)) * 0.5 * self.scenario.C_act * span**2
