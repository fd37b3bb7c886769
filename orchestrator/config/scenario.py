"""Scenario files (TOML): the single source of the design model, plant mapping, sensing and noise.

Each table becomes a frozen dataclass whose fields are its keys (see :mod:`.tables`):
``[model]``, ``[input]``, ``[noise]`` and ``[task]`` the controller's
:class:`~onoff_cosim.controller.model.DesignModel`; ``[sensing]``
:class:`~onoff_cosim.controller.planning.Sensing`; ``[planning]``
:class:`~onoff_cosim.controller.planning.PlanningSettings`; ``[disturbance]``
:class:`Disturbance`; ``[plant]`` :class:`PlantSpec` with ``[plant.map]`` :class:`PlantMap`.
"""

from __future__ import annotations

import copy
import importlib.resources
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from onoff_cosim.controller.model import DEFAULT_LEVELS, DesignModel, ModelError
from onoff_cosim.controller.planning import PlanningSettings, Sensing
from onoff_cosim.models import BUILTIN_SCENARIOS
from onoff_cosim.plant_fmu import (
    DEFAULT_MODEL,
    INTERFACES,
    FMUBuildError,
    PlantData,
    PlantDataError,
    builtin_source_dir,
    is_fmu_source_dir,
)

from .limits import (
    MAX_EXTENDS_DEPTH,
    MAX_SCENARIO_BYTES,
    MAX_STEPS_PER_PERIOD,
    check_memory,
    check_monte_carlo,
    format_bytes,
    parse_bytes,
    read_bounded,
)
from .tables import FieldError, ScenarioError, Table, message_of, read_table

__all__ = [
    "BUILTIN_SCENARIOS",
    "Disturbance",
    "PlantMap",
    "PlantSpec",
    "Scenario",
    "ScenarioError",
    "builtin_scenario_dir",
    "load_scenario",
    "plant_without_model",
]

#: The tables of a scenario file.
TABLES = ("scenario", "model", "input", "noise", "task", "sensing", "disturbance", "plant", "planning")

# Which table and key of the file each DesignModel field comes from.
_MODEL_KEYS = {
    "model": ("A", "B", "Bw", "C", "Ts", "offset", "output_offset"),
    "input": ("levels",),
    "noise": ("Q", "R", "P0", "x0"),
    "task": ("N", "xd", "W"),
}
_OPTIONAL = {"Bw": None, "x0": None, "offset": None, "output_offset": None, "levels": list(DEFAULT_LEVELS)}


def builtin_scenario_dir() -> Path:
    """The folder of the built-in scenario files (``models/scenarios``)."""
    return Path(str(importlib.resources.files("onoff_cosim.models") / "scenarios"))


@dataclass(frozen=True)
class Disturbance:
    """``[disturbance]``: the supply ripple added to the per-period Gaussian disturbance voltage
    at the fine step, a sin(2 pi f t + phase) [V, Hz, rad]."""

    ripple_amplitude: float = 0.0
    ripple_frequency: float = 0.0
    ripple_phase: float = 0.0

    def __post_init__(self):
        if self.ripple_frequency < 0:
            raise FieldError("ripple_frequency", f"must be >= 0 Hz, got {self.ripple_frequency}")

    @property
    def ripple(self) -> bool:
        """Whether there is a ripple at all."""
        return self.ripple_amplitude != 0.0 and self.ripple_frequency != 0.0

    def ripple_at(self, t: float) -> float:
        """The ripple voltage at time t (0 when off)."""
        if not self.ripple:
            return 0.0
        return self.ripple_amplitude * math.sin(2 * math.pi * self.ripple_frequency * t + self.ripple_phase)


@dataclass(frozen=True)
class PlantMap:
    """``[plant.map]``: how the plant FMU's variables serve the controller.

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


def _not_toml(default):
    return field(default=default, metadata={"toml": False})


@dataclass(frozen=True)
class PlantSpec:
    """``[plant]``: which FMU, its fine step, variable map and parameter overrides.

    ``data`` is the model folder's ``plant.toml`` (empty for a bare .fmu file); ``base_dir``
    the scenario file's folder, against which a relative ``fmu`` is resolved.
    """

    fmu: str = f"builtin:{DEFAULT_MODEL}"
    step: float | None = None  # the communication step [s]; None: Ts / 10 (set by the loader)
    map: PlantMap = PlantMap()
    parameters: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)  # inputs held at these values for the whole run
    fmi_version: int = 2  # for built-in models and source folders; a .fmu file says its own
    step_timeout: float = 10.0  # seconds of wall time one communication step may take
    validation: str = "error"  # FMPy's validation problems: "error" stops, "warn" prints them and goes on
    model_tolerance: float = 0.01  # relative mismatch of [model] and the plant over a probe period
    instances: str = "auto"  # "reset" reuses one instance, "fresh" instantiates per run, "auto" checks reset
    interface: str = "auto"  # "co-simulation", "model-exchange", or "auto" (co-simulation where present)
    tolerance: float | None = None  # CVode's relative tolerance for model exchange (None: the FMU's, else 1e-8)
    disturbance: str = "map"  # "none": the plant takes no disturbance, so [noise] Q never reaches it (said)
    initial_state: str = "map"  # "fixed": the plant starts where its FMU starts, not at the drawn x(0) (said)
    start: str = "set"  # "read": x(0)'s mean is the state the FMU reads after initialisation (said)
    output_limit: float = 1e100  # a state or measured output larger in magnitude is a plant failure
    memory_limit: object = "50%"  # what the plant's process may map beyond its start (RLIMIT_AS)
    max_unpacked: object = "1 GiB"  # the largest the FMU archive may unpack to
    base_dir: Path = _not_toml(Path("."))
    data: PlantData = _not_toml(PlantData())

    def plant_noise(self) -> dict:
        """What of the scenario's noise the plant takes: ``disturbance`` "map" or "none",
        ``initial_state`` "map" or "fixed", ``start`` "set" or "read" (stated by the
        recording, --json and a campaign)."""
        return {"disturbance": self.disturbance, "initial_state": self.initial_state, "start": self.start}

    def __post_init__(self):
        if self.step is not None and not (self.step > 0 and math.isfinite(self.step)):
            raise FieldError("step", f"must be a positive number of seconds, got {self.step}")
        if self.fmi_version not in (1, 2, 3):
            raise FieldError("fmi_version", f"must be 1, 2 or 3, got {self.fmi_version}")
        if not isinstance(self.parameters, dict) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in self.parameters.values()
        ):
            raise FieldError("parameters", "must be a table of finite numeric parameter values")
        if not isinstance(self.inputs, dict) or not all(
            isinstance(v, int | float) and math.isfinite(v) for v in self.inputs.values()
        ):
            raise FieldError("inputs", "must be a table of finite input values (numbers, or true/false)")
        if not self.step_timeout > 0:
            raise FieldError("step_timeout", f"must be a positive number of seconds, got {self.step_timeout}")
        if not (self.output_limit > 0 and math.isfinite(self.output_limit)):
            raise FieldError("output_limit", f"must be a positive finite magnitude, got {self.output_limit}")
        if not self.model_tolerance > 0:
            raise FieldError("model_tolerance", f"must be a positive relative error, got {self.model_tolerance}")
        for key in ("memory_limit", "max_unpacked"):
            try:
                parse_bytes(getattr(self, key))
            except ValueError as exc:
                raise FieldError(key, str(exc)) from None
        _one_of("validation", self.validation, ("error", "warn"))
        _one_of("instances", self.instances, ("auto", "reset", "fresh"))
        _one_of("interface", self.interface, INTERFACES)
        _one_of("disturbance", self.disturbance, ("map", "none"))
        _one_of("initial_state", self.initial_state, ("map", "fixed"))
        _one_of("start", self.start, ("set", "read"))
        if self.tolerance is not None and not 1e-14 <= self.tolerance < 1:
            raise FieldError(
                "tolerance",
                f"must be a relative tolerance from 1e-14 (near the double precision CVode computes in) "
                f"up to 1, got {self.tolerance}",
            )

    @property
    def memory_limit_bytes(self) -> int:
        """``memory_limit`` in bytes."""
        return parse_bytes(self.memory_limit)

    @property
    def max_unpacked_bytes(self) -> int:
        """``max_unpacked`` in bytes."""
        return parse_bytes(self.max_unpacked)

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


def _one_of(key: str, value: str, allowed) -> None:
    if value not in allowed:
        raise FieldError(key, f"must be one of {', '.join(map(repr, allowed))}, got {value!r}")


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: the design model and, per table, everything the run and the plan need."""

    name: str
    source: str
    description: str
    model: DesignModel
    sensing: Sensing = Sensing()
    planning: PlanningSettings = PlanningSettings()
    disturbance: Disturbance = Disturbance()
    plant: PlantSpec = PlantSpec()
    text: str = field(repr=False, default="")
    data: dict = field(repr=False, default_factory=dict)  # the file's tables after ``extends``
    files: tuple[Path, ...] = field(repr=False, default=())  # the file and those it extends, resolved
    input_unit: str | None = None  # [input] unit: the command's (V for the leg, kW for a heater); None: unsaid

    def with_planning(self, **changes) -> Scenario:
        """The scenario with ``[planning]`` keys changed (``--objective``), checked as the file's are."""
        return replace(self, planning=replace(self.planning, **changes))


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


def _read(
    path: Path, seen: tuple[Path, ...] = (), budget: int = MAX_SCENARIO_BYTES, chain: list | None = None
) -> tuple[dict, str]:
    """The tables of the scenario file ``path`` merged over those it extends. ``seen`` holds
    the files that extend it, ``budget`` the bytes the chain may still read; each file read
    is appended to ``chain``."""
    if chain is not None:
        chain.append(path.resolve())
    try:
        text = read_bounded(path, "scenario", limit=MAX_SCENARIO_BYTES)
        budget -= len(text.encode("utf-8"))
        if budget < 0:
            raise ScenarioError(
                seen[0],
                f"the files of its extends chain hold more than {format_bytes(MAX_SCENARIO_BYTES)} together "
                f"(at {path}), the most one scenario can be",
            )
        data = tomllib.loads(text)
    except OSError as exc:
        raise ScenarioError(path, f"cannot read the file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, f"not UTF-8 text, as TOML must be ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, f"not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(path, "arrays or tables nested too deeply to read") from None
    for key, value in data.items():
        if key in TABLES and not isinstance(value, dict):
            raise ScenarioError(path, f"{key} = {value!r} is not a table: write it as [{key}] with its keys below")
    parent = data.get("scenario", {}).get("extends")
    if parent is None:
        return data, text
    if not isinstance(parent, str):
        raise ScenarioError(path, "must name a scenario (a built-in name or a path)", table="scenario", key="extends")
    base_path, _ = _resolve(parent if parent in BUILTIN_SCENARIOS else (path.parent / parent))
    if base_path.resolve() in seen:
        raise ScenarioError(path, f"extends {parent!r} in a cycle", table="scenario", key="extends")
    if len(seen) + 1 >= MAX_EXTENDS_DEPTH:
        first = f", from {seen[0]}" if seen else ""
        raise ScenarioError(
            path,
            f"{parent!r} would be file {MAX_EXTENDS_DEPTH + 1} of one chain{first}; "
            f"a chain of extends holds at most {MAX_EXTENDS_DEPTH} scenario files",
            table="scenario",
            key="extends",
        )
    base, _ = _read(base_path, seen + (path.resolve(),), budget, chain)
    _anchor_paths(base, base_path.parent)
    base.get("scenario", {}).pop("extends", None)
    base.get("scenario", {}).pop("description", None)
    return _merge(base, data), text


def _anchor_paths(data: dict, folder: Path) -> None:
    """A parent's relative ``[plant] fmu`` is relative to the parent's own folder, not to the
    file that extends it: made absolute before the two are merged."""
    plant = data.get("plant")
    fmu = plant.get("fmu") if isinstance(plant, dict) else None
    if isinstance(fmu, str) and not fmu.startswith("builtin:") and not Path(fmu).expanduser().is_absolute():
        plant["fmu"] = str((folder / fmu).resolve())


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or any scenario file by path.

    Every problem raises :class:`ScenarioError` naming the file, table and key.
    """
    path, name = _resolve(name_or_path)
    chain: list[Path] = []
    data, text = _read(path, chain=chain)
    src = path if str(name_or_path) not in BUILTIN_SCENARIOS else f"{name} ({path})"
    for key in data:
        if key not in TABLES:
            raise ScenarioError(src, f"unknown table [{key}] (allowed: {', '.join(sorted(TABLES))})")
    meta = Table(src, data, "scenario", required=False)
    meta.check_unknown({"description", "extends"})
    if "model" not in data:
        raise ScenarioError(
            src,
            "the table is missing: identify it from the plant (onoff-cosim identify SCENARIO --toml, with "
            "[plant] and [plant.map] written) and put the [model] it prints in the scenario",
            table="model",
        )
    model = _design_model(src, data)
    planning = read_table(Table(src, data, "planning", required=False), PlanningSettings)
    _check_sizes(src, model, planning)
    return Scenario(
        name=name,
        source=str(path),
        description=meta.get("description", "", kind=str),
        model=model,
        sensing=_sensing(src, data, model),
        planning=planning,
        disturbance=read_table(Table(src, data, "disturbance", required=False), Disturbance),
        plant=_plant_spec(src, data, model, path.parent),
        text=text,
        data=data,
        input_unit=Table(src, data, "input", required=False).get("unit", None, kind=str) or None,
        files=tuple(chain),
    )


def _design_model(src, data: dict) -> DesignModel:
    """``[model]``, ``[input]``, ``[noise]`` and ``[task]``: the design model of eqs. (1)-(2)."""
    values, where = {}, {}
    for name, keys in _MODEL_KEYS.items():
        table = Table(src, data, name, required=name != "input")
        table.check_unknown(keys + (("unit",) if name == "input" else ()))
        for key in keys:
            where[key] = table
            if key == "N":
                values[key] = table.get(key, kind=int)
            elif key == "Ts":
                values[key] = table.get(key, kind=float)
            else:
                values[key] = table.matrix(key, _OPTIONAL.get(key, ...))
    values["levels"] = tuple(values["levels"].reshape(-1))
    try:
        return DesignModel(**values)
    except ModelError as exc:
        raise where.get(exc.field, where["A"]).error(exc.field, message_of(exc)) from None


def _check_sizes(src, model: DesignModel, planning: PlanningSettings) -> None:
    """The horizon's tables (A^0..A^N and the covariances, a few n x n matrices a step) and
    Step 3's Monte Carlo (draws and trajectories, a few numbers a sample, state and step) must
    fit in memory; refused before anything is allocated, naming the key."""
    n = model.n_states
    check_memory(8 * 8 * (model.N + 1) * n * n, f"{src}: [task] N = {model.N}", "choose a shorter horizon")
    what = f"{src}: [planning] samples = {planning.samples}"
    check_monte_carlo(model, planning.samples, what, "ask for fewer samples")


def _sensing(src, data: dict, model: DesignModel) -> Sensing:
    """``[sensing]``, with the count and the times checked against the model's horizon."""
    table = Table(src, data, "sensing", required=False)
    sensing = read_table(table, Sensing)
    try:
        model.check_measurement_count(sensing.measurements)
        if sensing.times is not None:
            model.check_times(sensing.times, name="times")
    except ModelError as exc:
        raise table.error(exc.field, message_of(exc)) from None
    return sensing


def plant_without_model(name_or_path: str | Path, Ts: float) -> tuple[str, PlantSpec, dict] | None:
    """A scenario's ``[plant]`` (its name, the spec, the file's tables) where the scenario has no
    ``[model]`` yet, at the sample time ``Ts``: what ``identify`` needs to make the ``[model]``
    (the map's counts are not checked against a model there is none of). None if the scenario
    has a ``[model]`` (load it with :func:`load_scenario`)."""
    path, name = _resolve(name_or_path)
    data, _ = _read(path, chain=[])
    if "model" in data:
        return None
    src = path if str(name_or_path) not in BUILTIN_SCENARIOS else f"{name} ({path})"
    for key in data:
        if key not in TABLES:
            raise ScenarioError(src, f"unknown table [{key}] (allowed: {', '.join(sorted(TABLES))})")
    return name, _plant_spec(src, data, None, path.parent, Ts=Ts), data


def _plant_spec(src, data: dict, model: DesignModel | None, base_dir: Path, *, Ts: float | None = None) -> PlantSpec:
    """``[plant]``: the FMU (a built-in model by default), its fine step, parameters and map
    (at ``[model]`` Ts, or at ``Ts`` where there is no model yet)."""
    table = Table(src, data, "plant", required=False)
    spec = read_table(table, PlantSpec, also=("map",), base_dir=base_dir, map=PlantMap())
    Ts = model.Ts if model is not None else Ts
    step = spec.step if spec.step is not None else Ts / 10
    ratio = Ts / step
    if ratio > MAX_STEPS_PER_PERIOD + 0.5:
        least = Ts / MAX_STEPS_PER_PERIOD
        raise table.error(
            "step",
            f"{step:g} s is {ratio:.3g} FMU steps a control period (Ts = {Ts:g} s), more than the "
            f"{MAX_STEPS_PER_PERIOD} a period may take; choose a step of at least {least:g} s",
        )
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise table.error("step", f"{step:g} s must divide the sample time Ts = {Ts:g} s")
    try:
        folder = spec.model_folder()
        folder_data = PlantData.read(folder) if folder is not None else PlantData()
    except (FMUBuildError, PlantDataError) as exc:
        raise table.error("fmu", str(exc)) from None
    defaults = dict(folder_data.map)
    if spec.start == "read":  # the FMU starts as it does: a folder's initial-state parameters are not used
        defaults.pop("initial_state", None)
    pmap = _plant_map(src, data, model, defaults)
    held = {"parameters": dict(spec.parameters), "inputs": dict(spec.inputs)}
    return replace(spec, step=step, map=pmap, data=folder_data, **held)


def _plant_map(src, data: dict, model: DesignModel | None, defaults: dict) -> PlantMap:
    """``[plant.map]`` over the model folder's defaults, with the counts checked against the model."""
    table = Table(src, data, "plant.map", required=False)
    given = vars(read_table(table, PlantMap, read={"command_levels": _command_levels}))
    given = {f.name: given[f.name] for f in fields(PlantMap) if f.name in table.data}
    values = {**defaults, **given}
    for key in ("measured", "state", "initial_state"):
        if isinstance(values.get(key), str):
            values[key] = (values[key],)
    counts = {"state": model.n_states, "initial_state": model.n_states, "measured": model.n_outputs} if model else {}
    for key, n in counts.items():
        names = values.get(key)
        if names is not None and len(names) != n:
            what = "C has" if key == "measured" else "the design model has"
            unit = "rows" if key == "measured" else "states"
            kind = "parameters" if key == "initial_state" else "outputs"
            raise table.error(key, f"maps {len(names)} {kind} but {what} {n} {unit}")
    return PlantMap(**values)


def _command_levels(table: Table) -> tuple:
    """[OFF, ON] as written to the command input: two numbers, or two Booleans."""
    levels = table.get("command_levels")
    ok = isinstance(levels, list) and len(levels) == 2
    booleans = ok and all(isinstance(v, bool) for v in levels)
    numbers = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in levels)
    if not (booleans or numbers):
        raise table.error("command_levels", f"must be two finite numbers or two Booleans [OFF, ON], got {levels!r}")
    if levels[0] == levels[1]:
        raise table.error("command_levels", "OFF and ON must differ")
    return tuple(levels)
