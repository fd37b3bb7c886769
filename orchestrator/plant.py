"""The plants a run steps: one protocol, met by a mapped FMU (any FMI 2.0/3.0) and by the design model."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from onoff_cosim.controller.model import DesignModel
from onoff_cosim.plant_fmu import (
    FMUBuildError,
    FMUError,
    FMUInfo,
    FMUStepError,
    VariableRole,
    builtin_fmu,
    check_variables,
    ensure_built,
    inspect_fmu,
    is_fmu_source_dir,
    open_fmu,
    validation_problems,
)

from .errors import UserError
from .scenario import PlantSpec

__all__ = ["Counters", "DiscretePlant", "FMUPlant", "Period", "Plant", "PlantError", "resolve_fmu"]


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


def resolve_fmu(spec: PlantSpec) -> Path:
    """The .fmu file a ``[plant] fmu`` entry names, building it from C sources if needed.

    ``builtin:NAME`` is a model shipped in ``plant_fmu``; a path (relative to the
    scenario file) is either a ``.fmu`` or a model source folder shaped like the
    built-in ones, which is built into the cache on first use.
    """
    try:
        if spec.builtin is not None:
            return builtin_fmu(spec.builtin, fmi_version=spec.fmi_version)
        path = Path(spec.fmu).expanduser()
        if not path.is_absolute():
            path = spec.base_dir / path
        if is_fmu_source_dir(path):
            return ensure_built(path, fmi_version=spec.fmi_version)
        if not path.exists():
            raise PlantError(f"[plant] fmu: {path} does not exist")
        return path
    except FMUBuildError as exc:
        raise PlantError(f"[plant] fmu: {exc}") from None


def _roles(spec: PlantSpec) -> list[VariableRole]:
    """Each mapped variable with the causalities and types its role allows."""
    m = spec.map
    inputs = ("input",)
    outputs = ("output", "local")
    roles = [VariableRole("[plant.map] command", m.command, inputs)] if m.command else []
    if m.disturbance:
        roles.append(VariableRole("[plant.map] disturbance", m.disturbance, inputs, ("real",)))
    roles += [VariableRole("[plant.map] measured", name, outputs, ("real",)) for name in m.measured]
    roles += [VariableRole("[plant.map] state", name, outputs, ("real",)) for name in m.state]
    for name in m.initial_state or ():
        roles.append(VariableRole("[plant.map] initial_state", name, ("parameter",), ("real",), start_settable=True))
    for key in ("switches", "energy", "voltage"):
        name = getattr(m, key)
        if name:
            roles.append(VariableRole(f"[plant.map] {key}", name, outputs, ("real", "integer")))
    for name in spec.parameters:
        roles.append(VariableRole("[plant.parameters]", name, ("parameter",), ("real", "integer")))
    return roles


def _unmapped(spec: PlantSpec) -> list[str]:
    """The map entries every plant needs that neither the scenario nor the model folder gives."""
    need = {"command": spec.map.command, "measured": spec.map.measured, "state": spec.map.state}
    return [f"[plant.map] {key}: not mapped (the FMU carries no defaults; name it)" for key, v in need.items() if not v]


class FMUPlant:
    """A co-simulation FMU stepped at the fine step with the scenario's variable map.

    Checked before the first run (FMI version, co-simulation, each mapped
    variable's presence, causality and type, FMPy's validation; all problems in
    one error), instantiated once, and reset between runs. Parameters named in
    the model folder's ``plant.toml`` ``[design]`` follow from ``model``.
    """

    kind = "fmu"

    def __init__(
        self,
        spec: PlantSpec,
        model: DesignModel | None = None,
        *,
        Ts=None,
        levels=None,
        C_act: float | None = None,
        instantiate: bool = True,
        unzipdir=None,
        checked: bool = False,
    ):
        """``model`` is the scenario's design model; without one (identifying a bare FMU),
        ``Ts`` and ``levels`` give the control period and the input levels. With
        ``instantiate=False`` the FMU is checked and its parameters worked out, but its
        native code is not loaded (see :mod:`.isolation`, which runs it elsewhere); ``checked``
        skips the checks that such a parent already made."""
        self.spec = spec
        self.model = model
        self.levels = tuple(levels) if levels is not None else model.levels
        self.Ts = float(Ts) if Ts is not None else model.Ts
        self.substeps = max(1, round(self.Ts / spec.step))
        self.h = self.Ts / self.substeps
        self.path = resolve_fmu(spec)
        try:
            self.info: FMUInfo = inspect_fmu(self.path)
        except FMUError as exc:
            raise PlantError(f"[plant] fmu: {exc}") from None
        if not checked:
            self._check()
        self.parameters = self._parameters(C_act)
        self.command_levels = self._command_levels()
        via_w = spec.data.design.off_level_via_disturbance
        self._w_offset = self.levels[0] if via_w else 0.0
        self.identity = {
            "path": str(self.info.path),
            "sha256": self.info.sha256,
            "fmi_version": self.info.fmi_version,
            "model_name": self.info.model_name,
            "interface": self.info.interface(spec.interface),
        }
        #: Called after every communication step (the isolated plant's progress counter).
        self.heartbeat = None
        #: Instantiate afresh for every run instead of FMI reset (``[plant] instances``; with
        #: ``auto``, :meth:`check_reset` decides).
        self.fresh_each_run = spec.instances == "fresh"
        self._unzipdir = unzipdir
        if instantiate:
            self._instantiate(unzipdir)

    def _instantiate(self, unzipdir) -> None:
        spec = self.spec
        try:
            self.fmu = open_fmu(self.info, interface=spec.interface, tolerance=spec.tolerance, unzipdir=unzipdir)
        except FMUError as exc:
            raise PlantError(str(exc)) from None
        self._read_state = self.fmu.getter(list(spec.map.state))
        self._read_measured = self.fmu.getter(list(spec.map.measured))
        self._read_voltage = self._reader(spec.map.voltage)
        self._read_energy = self._reader(spec.map.energy)

    def _check(self) -> None:
        """Every problem with the map and FMPy's validation in one error; with ``[plant]
        validation = "warn"``, validation problems are printed instead and the run goes on."""
        spec = self.spec
        problems = _unmapped(spec) + check_variables(self.info, _roles(spec), validate=False, interface=spec.interface)
        for name, value in spec.parameters.items():
            var = self.info.variables.get(name)
            problem = var.value_problem(value) if var is not None else None
            if problem:
                problems.append(f"[plant.parameters] {name} = {value!r}: {name!r} {problem}")
        found = validation_problems(self.info)
        if spec.validation == "warn":
            for problem in found:
                print(f"onoff-cosim: warning: {self.path.name}: FMPy validation: {problem}", file=sys.stderr)
        else:
            hint = ' ([plant] validation = "warn" runs it anyway)'
            problems += [f"validation: {p}{hint}" for p in found]
        if problems:
            raise PlantError(
                f"{self.path}: the FMU does not fit the scenario's [plant] table:\n- " + "\n- ".join(problems)
            )

    def _reader(self, name: str | None):
        """A reader of one optional output as a float (the fast path for Real outputs), or None."""
        if not name:
            return None
        if self.info.variable(name).kind == "real":
            read = self.fmu.getter([name])
            return lambda: read()[0]
        return lambda: self.fmu.get(name)

    def _command_levels(self) -> tuple:
        """Values written to the command input for OFF and ON, checked against its type."""
        name, levels = self.spec.map.command, self.spec.map.command_levels
        var = self.info.variable(name)
        kind, default = var.kind, levels is None
        if default:
            levels = (0, 1) if kind in ("boolean", "integer") else self.levels
        if kind == "integer":  # in the type's range and, for an Enumeration, among its items
            for value in levels:
                problem = var.value_problem(value)
                if problem:
                    given = "command_levels (default [0, 1])" if default else "command_levels"
                    raise PlantError(f"[plant.map] {given}: the command input {name!r} {problem}")
            return tuple(int(v) for v in levels)
        if kind == "boolean" and tuple(levels) != (0, 1):  # (False, True) == (0, 1) too
            raise PlantError(
                f"[plant.map] command_levels: the command input {name!r} is Boolean; give [0, 1] or "
                f"[false, true], got {list(levels)}"
            )
        if kind == "real" and any(isinstance(v, bool) for v in levels):
            raise PlantError(f"[plant.map] command_levels: the command input {name!r} is Real; give two numbers")
        return tuple(levels)

    def _parameters(self, C_act: float | None) -> dict[str, float]:
        """The ``[design]`` parameters from the design model, then the scenario's overrides."""
        params: dict[str, float] = {}
        m = self.model
        if m is not None:
            try:
                params.update(self.spec.data.design.values(m.A, m.B, m.Bw, m.Ts, m.levels, C_act))
            except ValueError as exc:
                raise PlantError(f"[model] {exc}") from None
        params.update({k: float(v) for k, v in self.spec.parameters.items()})
        return params

    def check_reset(self, x0) -> bool:
        """Run one probe period twice with an FMI reset between; if the FMU does not repeat
        itself bit for bit (a broken reset: corrupted or frozen state), instantiate it afresh
        for every run from now on, and say so once on stderr. Returns whether reset is used.
        Only with ``[plant] instances = "auto"``; ``reset`` and ``fresh`` are taken as given."""
        if self.spec.instances != "auto":
            return not self.fresh_each_run
        outputs = []
        for _ in range(2):
            self.start(x0)
            self.hold(0, 1, 0.0)
            outputs.append(self.state())
        if np.array_equal(outputs[0], outputs[1]):
            return True
        self.fresh_each_run = True
        print(
            f"onoff-cosim: note: {self.path.name} does not return to its start values after an FMI reset "
            "(a probe run differed); it is instantiated afresh for every run",
            file=sys.stderr,
        )
        return False

    def start(self, x0: np.ndarray) -> None:
        if self.fresh_each_run and self.fmu.initialized:
            self.fmu.close()
            self._instantiate(self._unzipdir)
        params = dict(self.parameters)
        initial = self.spec.map.initial_state
        if initial:
            params.update(zip(initial, map(float, x0), strict=True))
        try:
            self.fmu.start(params)
        except FMUError as exc:
            raise PlantError(str(exc)) from None
        if initial:
            self._check_start(np.asarray(x0, dtype=float))

    def _check_start(self, x0: np.ndarray) -> None:
        """After initialisation the mapped state must read back as the x(0) that was set."""
        got = self.state()
        if np.allclose(got, x0, rtol=1e-6, atol=1e-12 * max(1.0, float(np.abs(x0).max(initial=0.0)))):
            return
        m = self.spec.map
        set_ = ", ".join(f"{n} = {v:.6g}" for n, v in zip(m.initial_state, x0, strict=True))
        read = ", ".join(f"{n} = {v:.6g}" for n, v in zip(m.state, got, strict=True))
        raise PlantError(
            f"{self.path.name}: the FMU did not start where it was told: set {set_} ([plant.map] initial_state), "
            f"read {read} ([plant.map] state) after initialisation"
        )

    def hold(self, k: int, bit: int, w, *, trace: bool = False) -> Period | None:
        """The command set once, then ``DoStep`` per fine step (a true step, no interpolation);
        a disturbance held over the period is written once, one that varies every fine step."""
        pm, n, h = self.spec.map, self.substeps, self.h
        self.fmu.set(pm.command, self.command_levels[int(bit)], step=k, time=k * self.Ts)
        constant = np.ndim(w) == 0
        w = np.full(n, float(w)) if constant else np.asarray(w, dtype=float)
        rows: list[tuple] = []
        try:
            for j in range(n):
                t = (k * n + j) * h
                if pm.disturbance and (j == 0 or not constant):
                    self.fmu.set(pm.disturbance, w[j] + self._w_offset, step=k, time=t)
                self.fmu.step(t, h, step=k)
                if self.heartbeat is not None:
                    self.heartbeat()
                if trace:
                    volts = self._read_voltage() if self._read_voltage else self.levels[int(bit)] + w[j]
                    rows.append((t + h, self._read_state(), w[j], volts))
        except FMUStepError as exc:
            exc.partial = self._period(rows, energy=False)
            raise
        return self._period(rows) if trace else None

    def _period(self, rows: list[tuple], *, energy: bool = True) -> Period:
        n = len(self.spec.map.state)
        t, x, w, v = (list(col) for col in zip(*rows, strict=True)) if rows else ([], [], [], [])
        e = float(self._read_energy()) if energy and self._read_energy else None
        return Period(np.array(t), np.array(x, dtype=float).reshape(len(t), n), np.array(w), np.array(v), e)

    def state(self) -> np.ndarray:
        return np.array(self._read_state())

    def measured(self) -> np.ndarray:
        return np.array(self._read_measured())

    def counters(self) -> Counters:
        """The FMU's switch and energy counters, where the map names them and they can be read."""
        if not hasattr(self, "fmu"):  # not instantiated here (the FMU runs in a child process)
            return Counters()
        pm = self.spec.map
        values = {}
        for key, name, conv in (("switches", pm.switches, lambda v: int(round(v))), ("energy_J", pm.energy, float)):
            try:
                values[key] = conv(self.fmu.get(name)) if name else None
            except FMUStepError:
                values[key] = None
        return Counters(**values)

    @property
    def messages(self) -> list[str]:
        return self.fmu.messages if hasattr(self, "fmu") else []

    def close(self) -> None:
        if hasattr(self, "fmu"):
            self.fmu.close()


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
        self.x = m.A @ self.x + m.B[:, 0] * m.levels[int(bit)] + m.Bw[:, 0] * w_mean
        if not trace:
            return None
        volts = m.levels[int(bit)] + w_mean
        return Period(np.array([k * m.Ts + m.Ts]), self.x.copy()[None, :], np.array([w_mean]), np.array([volts]))

    def state(self) -> np.ndarray:
        return self.x.copy()

    def measured(self) -> np.ndarray:
        return self.model.C @ self.x

    def counters(self) -> Counters:
        return Counters()

    def close(self) -> None:
        pass
