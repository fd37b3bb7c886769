"""Scenario files (TOML): the single source of the design model, plant mapping, sensing and noise."""

from __future__ import annotations

import copy
import importlib.resources
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from onoff_cosim.controller.model import DesignModel, ModelError
from onoff_cosim.controller.planning import OBJECTIVES, POLICIES
from onoff_cosim.plant_fmu import (
    DEFAULT_MODEL,
    INTERFACES,
    MAP_KEYS,
    FMUBuildError,
    PlantData,
    PlantDataError,
    builtin_source_dir,
    is_fmu_source_dir,
)

__all__ = [
    "BUILTIN_SCENARIOS",
    "PlantMap",
    "PlantSpec",
    "Ripple",
    "Scenario",
    "ScenarioError",
    "builtin_scenario_dir",
    "load_scenario",
]

#: The paper's case studies, addressed by name.
BUILTIN_SCENARIOS = (
    "paper-full-state",
    "paper-smsu",
    "paper-smsu-fine",
    "paper-tmsu",
    "paper-tmsu-high",
    "paper-tmtu-high",
)

# Which table and key of the file each DesignModel field comes from (for error messages).
_MODEL_FIELDS = {
    "A": ("model", "A"),
    "B": ("model", "B"),
    "Bw": ("model", "Bw"),
    "C": ("model", "C"),
    "Ts": ("model", "Ts"),
    "levels": ("input", "levels"),
    "Q": ("noise", "Q"),
    "R": ("noise", "R"),
    "P0": ("noise", "P0"),
    "x0": ("noise", "x0"),
    "N": ("task", "N"),
    "xd": ("task", "xd"),
    "W": ("task", "W"),
}


class ScenarioError(ValueError):
    """A scenario file is missing, unreadable or wrong; the message names file, table and key."""

    def __init__(self, source: str | Path, message: str, *, table: str | None = None, key: str | None = None):
        where = str(source)
        if table:
            where += f": [{table}]"
            if key:
                where += f" {key}"
        super().__init__(f"{where}: {message}")
        self.source, self.table, self.key = str(source), table, key


def builtin_scenario_dir() -> Path:
    """The folder of the built-in scenario files (``models/scenarios``)."""
    return Path(str(importlib.resources.files("onoff_cosim.models") / "scenarios"))


@dataclass(frozen=True)
class Ripple:
    """Supply ripple added to the disturbance voltage at the fine step: a sin(2 pi f t + phase)."""

    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0

    @property
    def enabled(self) -> bool:
        return self.amplitude != 0.0 and self.frequency != 0.0

    def at(self, t: float) -> float:
        """The ripple voltage at time t (0 when off)."""
        if not self.enabled:
            return 0.0
        return self.amplitude * math.sin(2 * math.pi * self.frequency * t + self.phase)


@dataclass(frozen=True)
class PlantMap:
    """How the plant FMU's variables serve the controller (``[plant.map]``).

    Unset entries come from the model folder's ``plant.toml`` (see
    :class:`onoff_cosim.plant_fmu.PlantData`); an FMU without one is mapped in full by
    its scenario, and what is still missing is reported when the plant is loaded.
    """

    command: str | None = None
    command_levels: tuple | None = None
    disturbance: str | None = None
    measured: tuple[str, ...] = ()
    state: tuple[str, ...] = ()
    initial_state: tuple[str, ...] | None = None
    switches: str | None = None
    energy: str | None = None
    voltage: str | None = None


@dataclass(frozen=True)
class PlantSpec:
    """``[plant]``: which FMU, its fine step, variable map and parameter overrides.

    ``data`` is the model folder's ``plant.toml`` (empty for a bare .fmu file).
    """

    fmu: str
    step: float
    map: PlantMap
    parameters: dict = field(default_factory=dict)
    base_dir: Path = Path(".")
    fmi_version: int = 2  # for built-in models and source folders; a .fmu file says its own
    data: PlantData = PlantData()
    step_timeout: float = 10.0  # seconds of wall time one communication step may take
    validation: str = "error"  # FMPy's validation problems: "error" stops, "warn" prints them and goes on
    model_tolerance: float = 0.01  # relative mismatch of [model] and the plant over a probe period
    instances: str = "auto"  # "reset" reuses one instance, "fresh" instantiates per run, "auto" checks reset
    interface: str = "auto"  # "co-simulation", "model-exchange", or "auto" (co-simulation where present)
    tolerance: float | None = None  # CVode's relative tolerance for model exchange (None: the FMU's, else 1e-8)

    @property
    def builtin(self) -> str | None:
        return self.fmu.split(":", 1)[1] if self.fmu.startswith("builtin:") else None

    def model_folder(self) -> Path | None:
        """The model source folder the FMU is built from (None for a .fmu file)."""
        if self.builtin is not None:
            return builtin_source_dir(self.builtin)
        path = Path(self.fmu).expanduser()
        path = path if path.is_absolute() else self.base_dir / path
        return path if is_fmu_source_dir(path) else None


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: the design model and everything the run and the plan need."""

    name: str
    source: str
    description: str
    model: DesignModel
    measurements: int
    measurement_times: tuple[int, ...] | None
    update_policy: str
    delay: int
    sensor_energy_J: float
    C_act: float
    energy_weight: float
    plant: PlantSpec
    ripple: Ripple
    samples: int
    rel_tol: float
    open_loop_gap: float | None = None  # absolute; None: 1e-9 x trace(W P_N)
    time_limit: float = 30.0  # seconds for each planning search
    objective: str = "closed-loop"  # "paper" (eq. 18 and the shift rule) or "closed-loop"
    text: str = field(repr=False, default="")
    data: dict = field(repr=False, default_factory=dict)  # the file's tables after ``extends``

    def plan_kwargs(self) -> dict:
        """Keyword arguments of :func:`controller.planning.plan` from this scenario."""
        return dict(
            delay=self.delay,
            policy=self.update_policy,
            rel_tol=self.rel_tol,
            samples=self.samples,
            energy_weight=self.energy_weight,
            C_act=self.C_act,
            measurement_times=self.measurement_times,
            open_loop_gap=self.open_loop_gap,
            time_limit=self.time_limit,
            objective=self.objective,
        )


def _resolve(name_or_path: str | Path) -> tuple[Path, str]:
    text = str(name_or_path)
    if text in BUILTIN_SCENARIOS or (not text.endswith(".toml") and "/" not in text and "\\" not in text):
        path = builtin_scenario_dir() / f"{text}.toml"
        if not path.is_file():
            raise ScenarioError(
                text,
                f"no built-in scenario of that name (built-in: {', '.join(BUILTIN_SCENARIOS)}); "
                "give a path to a .toml file for anything else",
            )
        return path, text
    path = Path(text)
    if not path.is_file():
        raise ScenarioError(path, "no such scenario file")
    return path, path.stem


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read(path: Path, seen: tuple[Path, ...] = ()) -> tuple[dict, str]:
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except OSError as exc:
        raise ScenarioError(path, f"cannot read the file ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, f"not valid TOML: {exc}") from None
    parent = data.get("scenario", {}).get("extends")
    if parent is None:
        return data, text
    if not isinstance(parent, str):
        raise ScenarioError(path, "must name a scenario (a built-in name or a path)", table="scenario", key="extends")
    base_path, _ = _resolve(parent if parent in BUILTIN_SCENARIOS else (path.parent / parent))
    if base_path.resolve() in seen:
        raise ScenarioError(path, f"extends {parent!r} in a cycle", table="scenario", key="extends")
    base, _ = _read(base_path, seen + (path.resolve(),))
    base.get("scenario", {}).pop("extends", None)
    base.get("scenario", {}).pop("description", None)
    return _merge(base, data), text


class _Table:
    """Typed access to one TOML table with errors naming the file, table and key."""

    def __init__(self, source, data: dict, name: str, *, required: bool = True):
        self.source, self.name = source, name
        value = data
        for part in name.split("."):
            value = value.get(part, None) if isinstance(value, dict) else None
        if value is None:
            if required:
                raise ScenarioError(source, "the table is missing", table=name)
            value = {}
        if not isinstance(value, dict):
            raise ScenarioError(source, "must be a table", table=name)
        self.data = value
        self.used: set[str] = set()

    def error(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, message, table=self.name, key=key)

    def get(self, key: str, default=..., *, kind=None):
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise self.error(key, "is required")
            return default
        value = self.data[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise self.error(key, f"must be a number, got {value!r}")
            if not math.isfinite(value):
                raise self.error(key, f"must be finite, got {value!r}")
            return float(value)
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.error(key, f"must be an integer, got {value!r}")
            return value
        if kind is str:
            if not isinstance(value, str):
                raise self.error(key, f"must be a string, got {value!r}")
            return value
        if kind == "names":
            if isinstance(value, str):
                return (value,)
            if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
                raise self.error(key, f"must be a variable name or a list of names, got {value!r}")
            return tuple(value)
        return value

    def check_unknown(self, allowed: set[str]) -> None:
        unknown = sorted(set(self.data) - allowed)
        if unknown:
            raise self.error(unknown[0], f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _leaves(value):
    return [x for item in value for x in _leaves(item)] if isinstance(value, list) else [value]


def _matrix_from(table: _Table, key: str, default=...):
    """A number or (nested) list of numbers: no strings or Booleans, every entry finite."""
    value = table.get(key, default)
    if value is None:
        return None
    bad = [x for x in _leaves(value) if isinstance(x, bool) or not isinstance(x, int | float)]
    if bad:
        raise table.error(key, f"must be a number or a (nested) list of numbers, got {bad[0]!r} in {value!r}")
    if not all(math.isfinite(x) for x in _leaves(value)):
        raise table.error(key, f"must be finite, got {value!r}")
    try:
        return np.array(value, dtype=float)
    except ValueError:
        raise table.error(key, f"must be a rectangular (nested) list, got {value!r}") from None


def _model_error(table: _Table, key: str, exc: ModelError) -> ScenarioError:
    """A controller-side validation error, re-worded to name the file, table and key."""
    return table.error(key, str(exc).split(": ", 1)[1] if ": " in str(exc) else str(exc))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or any scenario file by path.

    Every problem raises :class:`ScenarioError` naming the file, table and key.
    """
    path, name = _resolve(name_or_path)
    data, text = _read(path)
    src = path if str(name_or_path) not in BUILTIN_SCENARIOS else f"{name} ({path})"
    known = {"scenario", "model", "input", "noise", "task", "sensing", "disturbance", "plant", "planning"}
    for key in data:
        if key not in known:
            raise ScenarioError(src, f"unknown table [{key}] (allowed: {', '.join(sorted(known))})")
    meta = _Table(src, data, "scenario", required=False)
    description = meta.get("description", "", kind=str)
    meta.get("extends", None)
    meta.check_unknown({"description", "extends"})
    model = _design_model(src, data)
    return Scenario(
        name=name,
        source=str(path),
        description=description,
        model=model,
        **_sensing(src, data, model),
        **_planning(src, data),
        ripple=_ripple(src, data),
        plant=_plant_spec(src, data, model, path.parent),
        text=text,
        data=data,
    )


def _design_model(src, data: dict) -> DesignModel:
    """``[model]``, ``[input]``, ``[noise]`` and ``[task]``: the design model of eqs. (1)-(2)."""
    mdl = _Table(src, data, "model")
    inp = _Table(src, data, "input", required=False)
    noise = _Table(src, data, "noise")
    task = _Table(src, data, "task")
    fields = dict(
        A=_matrix_from(mdl, "A"),
        B=_matrix_from(mdl, "B"),
        Bw=_matrix_from(mdl, "Bw", None),
        C=_matrix_from(mdl, "C"),
        Ts=mdl.get("Ts", kind=float),
        levels=tuple(_matrix_from(inp, "levels", [0.0, 20.0]).reshape(-1)),
        Q=_matrix_from(noise, "Q"),
        R=_matrix_from(noise, "R"),
        P0=_matrix_from(noise, "P0"),
        x0=_matrix_from(noise, "x0", None),
        N=task.get("N", kind=int),
        xd=_matrix_from(task, "xd"),
        W=_matrix_from(task, "W"),
    )
    mdl.check_unknown({"A", "B", "Bw", "C", "Ts"})
    inp.check_unknown({"levels"})
    noise.check_unknown({"Q", "R", "P0", "x0"})
    task.check_unknown({"N", "xd", "W"})
    try:
        return DesignModel(**fields)
    except ModelError as exc:
        table, key = _MODEL_FIELDS.get(exc.field, ("model", exc.field))
        message = str(exc).split(": ", 1)[1] if ": " in str(exc) else str(exc)
        raise ScenarioError(src, message, table=table, key=key) from None


def _sensing(src, data: dict, model: DesignModel) -> dict:
    """``[sensing]``: how many measurements, fixed times, update policy, delay, energy per sample."""
    sensing = _Table(src, data, "sensing", required=False)
    a = sensing.get("measurements", 1, kind=int)
    try:
        model.check_measurement_count(a)
    except ModelError as exc:
        raise _model_error(sensing, "measurements", exc) from None
    times = sensing.get("times", None)
    if times is not None:
        try:
            times = model.check_times(times)
        except ModelError as exc:
            raise _model_error(sensing, "times", exc) from None
        if len(times) != a:
            raise sensing.error("times", f"lists {len(times)} times but measurements = {a}")
    policy = sensing.get("update_policy", "auto", kind=str)
    if policy not in POLICIES:
        raise sensing.error("update_policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
    delay = sensing.get("delay", 0, kind=int)
    if delay < 0:
        raise sensing.error("delay", f"must be >= 0 steps, got {delay}")
    e_sample = sensing.get("energy_per_sample", 5e-7, kind=float)
    if e_sample < 0:
        raise sensing.error("energy_per_sample", f"must be >= 0 J, got {e_sample}")
    sensing.check_unknown({"measurements", "times", "update_policy", "delay", "energy_per_sample"})
    return dict(measurements=a, measurement_times=times, update_policy=policy, delay=delay, sensor_energy_J=e_sample)


def _ripple(src, data: dict) -> Ripple:
    """``[disturbance]``: the supply ripple on top of the per-period Gaussian disturbance."""
    dist = _Table(src, data, "disturbance", required=False)
    ripple = Ripple(
        amplitude=dist.get("ripple_amplitude", 0.0, kind=float),
        frequency=dist.get("ripple_frequency", 0.0, kind=float),
        phase=dist.get("ripple_phase", 0.0, kind=float),
    )
    if ripple.frequency < 0:
        raise dist.error("ripple_frequency", f"must be >= 0 Hz, got {ripple.frequency}")
    dist.check_unknown({"ripple_amplitude", "ripple_frequency", "ripple_phase"})
    return ripple


def _planning(src, data: dict) -> dict:
    """``[planning]``: Monte Carlo size and tolerance of Step 3, and the energy terms of eq. (23)."""
    planning = _Table(src, data, "planning", required=False)
    samples = planning.get("samples", 1000, kind=int)
    if samples < 2:
        raise planning.error("samples", f"must be >= 2, got {samples}")
    rel_tol = planning.get("rel_tol", 0.01, kind=float)
    if not 0 < rel_tol < 1:
        raise planning.error("rel_tol", f"must be between 0 and 1, got {rel_tol}")
    energy_weight = planning.get("energy_weight", 0.0, kind=float)
    C_act = planning.get("C_act", 1e-9, kind=float)
    if energy_weight < 0:
        raise planning.error("energy_weight", f"must be >= 0, got {energy_weight}")
    if C_act < 0:
        raise planning.error("C_act", f"must be >= 0 F, got {C_act}")
    open_loop_gap = planning.get("open_loop_gap", None, kind=float)
    if open_loop_gap is not None and open_loop_gap < 0:
        raise planning.error("open_loop_gap", f"must be >= 0 (0: the exact optimum), got {open_loop_gap}")
    time_limit = planning.get("time_limit", 30.0, kind=float)
    if not time_limit > 0:
        raise planning.error("time_limit", f"must be a positive number of seconds, got {time_limit}")
    objective = planning.get("objective", "closed-loop", kind=str)
    if objective not in OBJECTIVES:
        raise planning.error("objective", f"must be one of {', '.join(map(repr, OBJECTIVES))}, got {objective!r}")
    planning.check_unknown(
        {"samples", "rel_tol", "energy_weight", "C_act", "open_loop_gap", "time_limit", "objective"}
    )
    return dict(
        samples=samples,
        rel_tol=rel_tol,
        energy_weight=energy_weight,
        C_act=C_act,
        open_loop_gap=open_loop_gap,
        time_limit=time_limit,
        objective=objective,
    )


def _plant_spec(src, data: dict, model: DesignModel, base_dir: Path) -> PlantSpec:
    """``[plant]``: the FMU (a built-in model by default), its fine step, parameters and map."""
    plant = _Table(src, data, "plant", required=False)
    fmu = plant.get("fmu", f"builtin:{DEFAULT_MODEL}", kind=str)
    step = plant.get("step", model.Ts / 10, kind=float)
    if not (step > 0 and np.isfinite(step)):
        raise plant.error("step", f"must be a positive number of seconds, got {step}")
    ratio = model.Ts / step
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise plant.error("step", f"{step:g} s must divide the sample time Ts = {model.Ts:g} s")
    fmi_version = plant.get("fmi_version", 2, kind=int)
    if fmi_version not in (2, 3):
        raise plant.error("fmi_version", f"must be 2 or 3, got {fmi_version}")
    params = plant.get("parameters", {})
    if not isinstance(params, dict) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in params.values()
    ):
        raise plant.error("parameters", "must be a table of finite numeric parameter values")
    step_timeout = plant.get("step_timeout", 10.0, kind=float)
    if not step_timeout > 0:
        raise plant.error("step_timeout", f"must be a positive number of seconds, got {step_timeout}")
    model_tolerance = plant.get("model_tolerance", 0.01, kind=float)
    if not model_tolerance > 0:
        raise plant.error("model_tolerance", f"must be a positive relative error, got {model_tolerance}")
    validation = plant.get("validation", "error", kind=str)
    if validation not in ("error", "warn"):
        raise plant.error("validation", f"must be 'error' or 'warn', got {validation!r}")
    instances = plant.get("instances", "auto", kind=str)
    if instances not in ("auto", "reset", "fresh"):
        raise plant.error("instances", f"must be 'auto', 'reset' or 'fresh', got {instances!r}")
    interface = plant.get("interface", "auto", kind=str)
    if interface not in INTERFACES:
        raise plant.error("interface", f"must be one of {', '.join(map(repr, INTERFACES))}, got {interface!r}")
    tolerance = plant.get("tolerance", None, kind=float)
    if tolerance is not None and not 0 < tolerance < 1:
        raise plant.error("tolerance", f"must be a relative tolerance between 0 and 1, got {tolerance}")
    plant.check_unknown(
        {"fmu", "step", "map", "parameters", "fmi_version", "step_timeout", "validation", "model_tolerance",
         "instances", "interface", "tolerance"}
    )
    spec = PlantSpec(
        fmu=fmu,
        step=step,
        map=PlantMap(),
        base_dir=base_dir,
        fmi_version=fmi_version,
        step_timeout=step_timeout,
        validation=validation,
        model_tolerance=model_tolerance,
        instances=instances,
        interface=interface,
        tolerance=tolerance,
    )
    try:
        folder = spec.model_folder()
        folder_data = PlantData.read(folder) if folder is not None else PlantData()
    except (FMUBuildError, PlantDataError) as exc:
        raise plant.error("fmu", str(exc)) from None
    pmap = _plant_map(src, data, model, folder_data.map)
    return replace(spec, map=pmap, parameters=dict(params), data=folder_data)


def _plant_map(src, data: dict, model: DesignModel, defaults: dict) -> PlantMap:
    """``[plant.map]`` over the model folder's defaults, with the counts checked against the model."""
    m = _Table(src, data, "plant.map", required=False)
    m.check_unknown(set(MAP_KEYS))
    given = {}
    for key in m.data:
        if key == "command_levels":
            given[key] = _command_levels(m)
        elif key in ("measured", "state", "initial_state"):
            given[key] = m.get(key, kind="names")
        else:
            given[key] = m.get(key, kind=str)
    values = {**defaults, **given}
    for key in ("measured", "state", "initial_state"):
        if isinstance(values.get(key), str):
            values[key] = (values[key],)
    counts = {"state": model.n_states, "initial_state": model.n_states, "measured": model.n_outputs}
    for key, n in counts.items():
        names = values.get(key)
        if names is not None and len(names) != n:
            what = "C has" if key == "measured" else "the design model has"
            unit = "rows" if key == "measured" else "states"
            kind = "parameters" if key == "initial_state" else "outputs"
            raise m.error(key, f"maps {len(names)} {kind} but {what} {n} {unit}")
    return PlantMap(**values)


def _command_levels(m: _Table) -> tuple:
    """[OFF, ON] as written to the command input: two numbers, or two Booleans."""
    levels = m.get("command_levels")
    ok = isinstance(levels, list) and len(levels) == 2
    booleans = ok and all(isinstance(v, bool) for v in levels)
    numbers = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in levels)
    if not (booleans or numbers):
        raise m.error("command_levels", f"must be two finite numbers or two Booleans [OFF, ON], got {levels!r}")
    if levels[0] == levels[1]:
        raise m.error("command_levels", "OFF and ON must differ")
    return tuple(levels)
