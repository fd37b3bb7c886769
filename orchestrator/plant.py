"""The plant a run steps: a mapped co-simulation FMU (any FMI 2.0/3.0) or the design model itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from onoff_cosim.controller.model import DesignModel
from .errors import UserError
from .scenario import PlantSpec
from onoff_cosim.plant_fmu import (
    CoSimulationFMU,
    FMUBuildError,
    FMUError,
    FMUInfo,
    VariableRole,
    builtin_fmu,
    check_variables,
    ensure_built,
    inspect_fmu,
    is_fmu_source_dir,
    piezoleg_parameters,
)

__all__ = ["DiscretePlant", "FMUPlant", "PlantError", "resolve_fmu"]


class PlantError(UserError):
    """The plant FMU cannot be used as the scenario maps it."""


def resolve_fmu(spec: PlantSpec) -> Path:
    """The .fmu file a ``[plant] fmu`` entry names, building it from C sources if needed.

    ``builtin:NAME`` is a model shipped in ``plant_fmu``; a path (relative to the
    scenario file) is either a ``.fmu`` or a model source folder shaped like
    ``plant_fmu/csrc/PiezoLeg``, which is built into the cache on first use.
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
    m = spec.map
    inputs = ("input",)
    outputs = ("output", "local")
    roles = [VariableRole("[plant.map] command", m.command, inputs)]
    if m.disturbance:
        roles.append(VariableRole("[plant.map] disturbance", m.disturbance, inputs, ("real",)))
    roles += [VariableRole("[plant.map] measured", name, outputs, ("real",)) for name in m.measured]
    roles += [VariableRole("[plant.map] state", name, outputs, ("real",)) for name in m.state]
    for name in m.initial_state or ():
        roles.append(VariableRole("[plant.map] initial_state", name, ("parameter",), ("real",)))
    for key in ("switches", "energy", "voltage"):
        name = getattr(m, key)
        if name:
            roles.append(VariableRole(f"[plant.map] {key}", name, outputs, ("real", "integer")))
    for name in spec.parameters:
        roles.append(VariableRole("[plant.parameters]", name, ("parameter",), ("real", "integer")))
    return roles


class FMUPlant:
    """A co-simulation FMU stepped at the fine step with the scenario's variable map.

    Checked before the first run (FMI version, co-simulation, each mapped
    variable's presence, causality and type, FMPy's validation; all problems in
    one error), instantiated once, and reset between runs.
    """

    kind = "fmu"

    def __init__(self, spec: PlantSpec, model: DesignModel | None, *, levels=None, C_act: float | None = None):
        """``model`` is the scenario's design model (needed for the built-in FMU, whose
        parameters are derived from it); without one, ``levels`` gives the input levels."""
        self.spec = spec
        self.model = model
        self.levels = tuple(levels) if levels is not None else model.levels
        self.C_act = C_act
        self.path = resolve_fmu(spec)
        try:
            self.info: FMUInfo = inspect_fmu(self.path)
        except FMUError as exc:
            raise PlantError(f"[plant] fmu: {exc}") from None
        problems = check_variables(self.info, _roles(spec))
        if problems:
            raise PlantError(
                f"{self.path}: the FMU does not fit the scenario's [plant] table:\n- " + "\n- ".join(problems)
            )
        self.parameters = self._parameters()
        cmd = self.info.variable(spec.map.command)
        if spec.map.command_levels is not None:
            self.command_levels = spec.map.command_levels
        elif cmd.kind in ("boolean", "integer"):
            self.command_levels = (0, 1)
        else:
            self.command_levels = self.levels
        self._w_offset = 0.0
        if spec.builtin == "PiezoLeg":
            self._w_offset = self.levels[0]  # OFF volts ride on w; V_on is the ON-OFF span
        try:
            self.fmu = CoSimulationFMU(self.info)
        except FMUError as exc:
            raise PlantError(str(exc)) from None
        self._read_state = self.fmu.getter(list(spec.map.state))
        self._read_measured = self.fmu.getter(list(spec.map.measured))
        self.identity = {
            "path": str(self.info.path),
            "sha256": self.info.sha256,
            "fmi_version": self.info.fmi_version,
            "model_name": self.info.model_name,
        }

    def _parameters(self) -> dict[str, float]:
        params: dict[str, float] = {}
        if self.spec.builtin == "PiezoLeg" and self.model is not None:
            m = self.model
            if not np.allclose(m.Bw, m.B, rtol=0, atol=0):
                raise PlantError(
                    "[model] Bw: the built-in PiezoLeg applies w through B; Bw must equal B "
                    "(or swap in an FMU with a separate disturbance path)"
                )
            try:
                params.update(piezoleg_parameters(m.A, m.B, m.Ts))
            except ValueError as exc:
                raise PlantError(f"[model] A, B: {exc}") from None
            params["V_on"] = m.levels[1] - m.levels[0]
            if self.C_act is not None:
                params["C_act"] = self.C_act
        params.update({k: float(v) for k, v in self.spec.parameters.items()})
        return params

    def start(self, x0: np.ndarray) -> None:
        params = dict(self.parameters)
        if self.spec.map.initial_state:
            params.update(zip(self.spec.map.initial_state, map(float, x0), strict=True))
        try:
            self.fmu.start(params)
        except FMUError as exc:
            raise PlantError(str(exc)) from None

    def apply(self, bit: int, *, step: int, time: float) -> None:
        self.fmu.set(self.spec.map.command, self.command_levels[int(bit)], step=step, time=time)

    def disturb(self, w: float, *, step: int, time: float) -> None:
        if self.spec.map.disturbance:
            self.fmu.set(self.spec.map.disturbance, w + self._w_offset, step=step, time=time)

    def advance(self, t: float, h: float, *, step: int) -> None:
        self.fmu.step(t, h, step=step)

    def state(self) -> np.ndarray:
        return np.array(self._read_state())

    def measured(self) -> np.ndarray:
        return np.array(self._read_measured())

    def read(self, name: str | None) -> float | None:
        return None if not name else self.fmu.get(name)

    @property
    def messages(self) -> list[str]:
        return self.fmu.messages

    def close(self) -> None:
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
        self._bit, self._w = 0, []

    def start(self, x0) -> None:
        self.x = np.array(x0, dtype=float)
        self._bit, self._w = 0, []

    def apply(self, bit: int, **_) -> None:
        self._bit = int(bit)

    def disturb(self, w: float, **_) -> None:
        self._w.append(float(w))

    def end_period(self) -> None:
        m = self.model
        w = np.mean(self._w) if self._w else 0.0
        self.x = m.A @ self.x + m.B[:, 0] * m.levels[self._bit] + m.Bw[:, 0] * w
        self._w = []

    def state(self) -> np.ndarray:
        return self.x.copy()

    def measured(self) -> np.ndarray:
        return self.model.C @ self.x

    def read(self, name) -> None:
        return None

    def close(self) -> None:
        pass
