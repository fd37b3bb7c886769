"""A mapped FMU as a plant: checked once against the scenario (:func:`map_fmu`), run by :class:`FMUPlant`.

The check and the run are two objects. A :class:`MappedFMU` is what the check found:
the FMU's description, the parameters and command levels the run writes, the fine-step
grid, the identity a recording names. It loads no native code, so the parent process
makes it and a child process (:mod:`.isolation`) runs the :class:`FMUPlant` built from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from onoff_cosim.controller.kalman import standard_deviations
from onoff_cosim.controller.model import DesignModel, model_error
from onoff_cosim.plant_fmu import (
    FMUBuildError,
    FMUError,
    FMUInfo,
    FMUStepError,
    VariableRole,
    builtin_fmu,
    check_unpacked_size,
    check_variables,
    ensure_built,
    inspect_fmu,
    is_fmu_source_dir,
    is_unpacked_fmu,
    open_fmu,
    pack_fmu_folder,
    platform_fmu,
    release_unpacked,
    unpack_fmu,
    validation_problems,
)

from ..config.scenario import PlantSpec
from ..notes import note, note_once, verbose, warn, warn_once
from .plant import Counters, Period, PlantError

__all__ = ["ON_COMMAND", "FMUPlant", "MappedFMU", "check_design_model", "map_fmu", "resolve_fmu"]

#: ``[plant.map] disturbance = "command"``: the disturbance draws ride on the command's level
#: (the value written to the command input is the level plus w), for a plant whose only input
#: is the command.
ON_COMMAND = "command"


def resolve_fmu(spec: PlantSpec) -> Path:
    """The .fmu file a ``[plant] fmu`` entry names, building it from C sources if needed.

    ``builtin:NAME`` is a model shipped in ``plant_fmu``; a path (relative to the
    scenario file) is a ``.fmu``, a model source folder shaped like the built-in ones
    (built into the cache on first use), or an unpacked FMU folder (packed into the cache).
    An FMU without a binary for this platform that ships its sources is built for it
    (cached; :func:`~onoff_cosim.plant_fmu.platform_fmu`).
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
        if path.is_dir():
            if not is_unpacked_fmu(path):
                raise PlantError(
                    f"[plant] fmu: {path} is a folder, but neither an unpacked FMU (modelDescription.xml at its "
                    "top, beside binaries/ or sources/) nor a model source folder (config.h, model.c and "
                    "modelDescription.xml); name the .fmu file, or one of those folders"
                )
            return platform_fmu(
                pack_fmu_folder(path, max_bytes=spec.max_unpacked_bytes),
                max_bytes=spec.max_unpacked_bytes,
                named=path,
                say=note,
            )
        return platform_fmu(path, max_bytes=spec.max_unpacked_bytes, say=note)
    except FMUBuildError as exc:
        raise PlantError(f"[plant] fmu: {exc}") from None


@dataclass(frozen=True)
class MappedFMU:
    """An FMU checked against a scenario's ``[plant]`` table: everything a run of it needs
    but its native code. ``levels`` are the design model's input levels, ``Ts`` the
    control period, ``substeps`` fine steps of ``h`` seconds each; ``parameters``, the held
    ``inputs`` and ``command_levels`` are written to the FMU; ``w_offset`` is added to the
    disturbance."""

    spec: PlantSpec
    info: FMUInfo
    levels: tuple
    Ts: float
    substeps: int
    h: float
    parameters: dict
    inputs: dict  # [plant.inputs]: held at these values, written with the parameters before initialisation
    command_levels: tuple
    w_offset: float
    identity: dict
    check_start: bool = True  # read the state back after initialisation and hold it to x(0) (identify does not)
    # the end of the longest run made with it, passed as the experiment's stopTime (an FMU may
    # enforce its default experiment's): N Ts for a scenario's runs, identify's own horizon
    stop_time: float | None = None

    def ending_after(self, periods: int) -> MappedFMU:
        """This mapping for runs of up to ``periods`` control periods (half a fine step beyond
        their end, so that the last step's rounding never crosses the stop time)."""
        return replace(self, stop_time=max(self.stop_time or 0.0, periods * self.Ts + 0.5 * self.h))

    @property
    def name(self) -> str:
        return self.info.path.name

    @property
    def disturbance_on_command(self) -> bool:
        """Whether w rides on the command (``[plant.map] disturbance = "command"``): the command
        input is written ``level + w``, so w enters as the command does (Bw = B)."""
        return self.spec.map.disturbance == ON_COMMAND

    def units(self) -> dict:
        """The state outputs' units, as the FMU declares them."""
        return {s: self.info.variables[s].unit for s in self.spec.map.state if s in self.info.variables}

    def command_unit(self) -> str | None:
        """The command input's unit as the FMU declares it (None where it declares none)."""
        var = self.info.variables.get(self.spec.map.command)
        return var.unit if var is not None else None


def map_fmu(
    spec: PlantSpec,
    model: DesignModel | None = None,
    *,
    Ts=None,
    levels=None,
    C_act: float | None = None,
    notes: bool = True,
    noise: bool = True,
) -> MappedFMU:
    """Check the FMU a ``[plant]`` table names (FMI version, interface, each mapped variable's
    presence, causality and type, FMPy's validation; every problem in one error) and work
    out what a run writes to it. ``model`` is the scenario's design model; without one
    (identifying a bare FMU), ``Ts`` and ``levels`` give the control period and the levels.
    Parameters named in the model folder's ``plant.toml`` ``[design]`` follow from ``model``.
    With ``notes``, what the map leaves out of the scenario's noise is said on stderr
    (:func:`_dropped_noise`), and FMPy's validation problems under ``validation = "warn"``;
    ``noise=False`` (identify: a fit needs no noise) leaves the noise unchecked."""
    levels = tuple(levels) if levels is not None else model.levels
    Ts = float(Ts) if Ts is not None else model.Ts
    substeps = max(1, round(Ts / spec.step))
    path = resolve_fmu(spec)
    try:
        info = inspect_fmu(path, schema=spec.validation)
    except FMUError as exc:
        refused = "Failed to validate" in str(exc)
        hint = '\n([plant] validation = "warn" reads it unchecked, as FMPy can)' if refused else ""
        raise PlantError(f"[plant] fmu: {exc}{hint}") from None
    try:
        check_unpacked_size(info, spec.max_unpacked_bytes)
    except FMUError as exc:
        raise PlantError(str(exc)) from None
    _check(spec, info, levels, notes=notes)
    for message in _dropped_noise(spec, model) if model is not None and noise else ():
        if notes:
            warn(message)
    identity = {
        "path": str(info.path),
        "sha256": info.sha256,
        "fmi_version": info.fmi_version,
        "model_name": info.model_name,
        "interface": info.interface(spec.interface),
        "plant_noise": spec.plant_noise(),
    }
    return MappedFMU(
        spec=spec,
        info=info,
        levels=levels,
        Ts=Ts,
        substeps=substeps,
        h=Ts / substeps,
        parameters=_parameters(spec, model, C_act),
        inputs=dict(spec.inputs),
        command_levels=_command_levels(spec, info, levels),
        w_offset=levels[0] if spec.data.design.off_level_via_disturbance else 0.0,
        identity=identity,
        stop_time=None if model is None else model.N * Ts + 0.5 * Ts / substeps,
    )


def _roles(spec: PlantSpec) -> list[VariableRole]:
    """Each mapped variable with the causalities and types its role allows."""
    m = spec.map
    inputs = ("input",)
    outputs = ("output", "local")
    roles = [VariableRole("[plant.map] command", m.command, inputs)] if m.command else []
    if m.disturbance and m.disturbance != ON_COMMAND:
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
    for name in spec.inputs:
        roles.append(VariableRole("[plant.inputs]", name, inputs, ("real", "integer", "boolean")))
    return roles


def _unmapped(spec: PlantSpec, info: FMUInfo) -> list[str]:
    """The map entries every plant needs that neither the scenario nor the model folder gives;
    an FMU with no input variable at all is told so (nothing could take the command)."""
    need = {"command": spec.map.command, "measured": spec.map.measured, "state": spec.map.state}
    out = [f"[plant.map] {key}: not mapped (the FMU carries no defaults; name it)" for key, v in need.items() if not v]
    if not any(v.causality == "input" for v in info.variables.values()):
        out = [p for p in out if not p.startswith("[plant.map] command:")]
        out.insert(0, "the FMU has no input variable, so nothing can take the ON/OFF command ([plant.map] command)")
    return out


def _dropped_noise(spec: PlantSpec, model: DesignModel) -> list[str]:
    """The scenario's random draws the plant cannot receive, refused unless the scenario says
    so: the disturbance w(k) ~ N(0, Q) without ``[plant.map] disturbance``, x(0) ~ N(x0, P0)
    without ``initial_state``. A run would be less noisy than the plan assumes (a Dymola
    campaign reported 0.0043 against 4.65). ``[plant] disturbance = "none"`` or
    ``initial_state = "fixed"`` accepts it: then the notes returned say it, once."""
    problems, notes = [], []
    if spec.disturbance == "none" and spec.map.disturbance:
        problems.append(f'[plant] disturbance = "none" but [plant.map] disturbance = "{spec.map.disturbance}": say one')
    if spec.initial_state == "fixed" and spec.map.initial_state:
        problems.append('[plant] initial_state = "fixed" but [plant.map] names initial_state: say one')
    if spec.start == "read" and spec.map.initial_state:
        problems.append('[plant] start = "read" but [plant.map] names initial_state, which sets the start: say one')
    q = np.array2string(model.Q.ravel(), precision=4)
    if model.Q.any() and not spec.map.disturbance:
        what = f"the disturbance draws ([noise] Q = {q}) never reach the plant"
        if spec.disturbance == "none":
            notes.append(f'[plant] disturbance = "none": {what}, so costs will look better than the plan predicts')
        else:
            problems.append(
                f"[plant.map] names no disturbance input, so {what}. Map the input the disturbance enters by "
                '([plant.map] disturbance), or say the plant takes none ([plant] disturbance = "none")'
            )
    if spec.start == "read":
        if model.P0.any():
            notes.append(
                '[plant] start = "read": the plant starts where its FMU starts; the x(0) draws ([noise] P0) '
                "do not reach it"
            )
    elif (model.P0.any() or model.x0.any()) and not spec.map.initial_state:
        what = "the plant starts where its FMU starts, not at the drawn x(0) ([noise] P0, x0)"
        if spec.initial_state == "fixed":
            notes.append(f'[plant] initial_state = "fixed": {what}')
        else:
            problems.append(
                f"[plant.map] names no initial_state, so {what}. Map the parameters (or start values) that "
                'set the state ([plant.map] initial_state), say it is fixed ([plant] initial_state = "fixed"), or '
                'take x(0) from the FMU ([plant] start = "read")'
            )
    if problems:
        raise PlantError("the plant cannot take the scenario's noise:\n  " + "\n  ".join(problems))
    return notes


def _check(spec: PlantSpec, info: FMUInfo, levels: tuple, *, notes: bool = True) -> None:
    """Every problem with the map and FMPy's validation in one error; with ``[plant]
    validation = "warn"``, validation problems are printed instead and the run goes on."""
    problems = _unmapped(spec, info) + check_variables(info, _roles(spec), validate=False, interface=spec.interface)
    for table, values in (("[plant.parameters]", spec.parameters), ("[plant.inputs]", spec.inputs)):
        for name, value in values.items():
            var = info.variables.get(name)
            problem = var.value_problem(value) if var is not None else None
            if problem:
                problems.append(f"{table} {name} = {value!r}: {name!r} {problem}")
    problems += _mapped_twice(spec, info, levels)
    for role, name in (("command", spec.map.command), ("disturbance", spec.map.disturbance)):
        if name and name in spec.inputs:
            problems.append(f"[plant.inputs] {name}: it is the [plant.map] {role}, which the run writes; hold another")
    found = list(dict.fromkeys([*info.schema_problems, *validation_problems(info)]))  # each problem once
    if spec.validation == "warn":
        if notes and found and verbose():
            for problem in found:
                warn_once(f"{info.path.name}: FMPy validation: {problem}")
        elif notes and found:  # an export's 45 parser lines, one line a command
            some = "1 problem" if len(found) == 1 else f"{len(found)} problems"
            warn_once(
                f"{info.path.name}: FMPy's validation found {some}, run anyway ([plant] validation = "
                '"warn"); --verbose lists them'
            )
    else:
        hint = ' ([plant] validation = "warn" runs it anyway)'
        problems += [f"validation: {p}{hint}" for p in found]
    if problems:
        raise PlantError(f"{info.path}: the FMU does not fit the scenario's [plant] table:\n- " + "\n- ".join(problems))


def _mapped_twice(spec: PlantSpec, info: FMUInfo, levels: tuple) -> list[str]:
    """The command and the disturbance are two writes a fine step: one FMU variable mapped as
    both would have the disturbance overwrite the command. ``disturbance = "command"`` is the
    way to have the draws ride on the command, for a Real command written at the [input] levels."""
    m = spec.map
    if m.disturbance == ON_COMMAND:
        var = info.variables.get(m.command) if m.command else None
        if var is not None and var.kind != "real":
            return [
                f'[plant.map] disturbance = "command": the command input {m.command!r} is {var.type}; the draws '
                "ride on the command's level (level + w), which needs a Real input"
            ]
        if m.command_levels is not None and tuple(map(float, m.command_levels)) != tuple(map(float, levels)):
            return [
                f'[plant.map] disturbance = "command" writes the [input] level plus w to {m.command!r}, but '
                f"[plant.map] command_levels = {list(m.command_levels)} are not the [input] levels {list(levels)}; "
                "drop command_levels (the [input] levels are written) or map a disturbance input"
            ]
        return []
    if m.disturbance and m.disturbance == m.command:
        return [
            f"[plant.map] command and [plant.map] disturbance both map {m.command!r}: the disturbance write would "
            'overwrite the command. To have the draws ride on the command\'s level, say disturbance = "command"; '
            'else map the input the disturbance enters by, or none ([plant] disturbance = "none")'
        ]
    return []


def _command_levels(spec: PlantSpec, info: FMUInfo, design_levels: tuple) -> tuple:
    """Values written to the command input for OFF and ON, checked against its type."""
    name, levels = spec.map.command, spec.map.command_levels
    var = info.variable(name)
    kind, default = var.kind, levels is None
    if default:
        levels = (0, 1) if kind in ("boolean", "integer") else design_levels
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
    for value in levels:  # within the input's declared min/max
        problem = var.value_problem(value)
        if problem:
            given = "command_levels" if not default else "[input] levels (the command_levels by default)"
            raise PlantError(f"{given}: the command input {name!r} {problem}")
    return tuple(levels)


def _parameters(spec: PlantSpec, model: DesignModel | None, C_act: float | None) -> dict[str, float]:
    """The ``[design]`` parameters from the design model, then the scenario's overrides."""
    params: dict[str, float] = {}
    if model is not None:
        try:
            params.update(spec.data.design.values(model.A, model.B, model.Bw, model.Ts, model.levels, C_act))
        except ValueError as exc:
            raise PlantError(f"[model] {exc}") from None
    params.update({k: float(v) for k, v in spec.parameters.items()})
    return params


class FMUPlant:
    """A mapped FMU stepped at the fine step: instantiated once, reset between runs
    (or instantiated afresh for each, see :meth:`check_reset`)."""

    kind = "fmu"

    def __init__(self, mapped: MappedFMU, *, unzipdir=None, notes: bool = True):
        """``unzipdir``: the FMU already unpacked there (by the parent of an isolated run);
        ``notes=False``: the FMU's notes (state nominals taken as 1) are not said (a campaign's
        workers, whose parent's probe said them once)."""
        self.mapped = mapped
        self.notes = notes
        self.spec, self.info, self.identity = mapped.spec, mapped.info, mapped.identity
        #: Called after every communication step (the isolated plant's progress counter).
        self.heartbeat = None
        #: Instantiate afresh for every run instead of FMI reset (``[plant] instances``; with
        #: ``auto``, :meth:`check_reset` decides).
        self.fresh_each_run = mapped.spec.instances == "fresh"
        self._own_unpack = unzipdir is None
        self._unzipdir = unpack_fmu(self.info, max_bytes=self.spec.max_unpacked_bytes) if unzipdir is None else unzipdir
        try:
            self._instantiate()
        except BaseException:
            self._release()
            raise

    def _release(self) -> None:
        if self._own_unpack:
            release_unpacked(self._unzipdir)
            self._own_unpack = False

    def _instantiate(self) -> None:
        spec = self.spec
        try:
            self.fmu = open_fmu(self.info, interface=spec.interface, tolerance=spec.tolerance, unzipdir=self._unzipdir)
        except FMUError as exc:
            raise PlantError(str(exc)) from None
        if hasattr(self.fmu, "on_note"):
            self.fmu.on_note = note_once if self.notes else None
        self._read_state = self.fmu.getter(list(spec.map.state), limit=spec.output_limit)
        self._read_measured = self.fmu.getter(list(spec.map.measured), limit=spec.output_limit)
        self._read_voltage = self._reader(spec.map.voltage)
        self._read_energy = self._reader(spec.map.energy)
        self._write_command = self.fmu.writer(spec.map.command, self.mapped.command_levels)

    def _reader(self, name: str | None):
        """A reader of one optional output as a float (the fast path for Real outputs), or None."""
        if not name:
            return None
        if self.info.variable(name).kind == "real":
            read = self.fmu.getter([name])
            return lambda: read()[0]
        return lambda: self.fmu.get(name)

    def check_reset(self, x0, *, say: bool = True) -> bool:
        """Run one probe period twice with an FMI reset between; if the FMU does not repeat
        itself bit for bit (a broken reset: corrupted or frozen state), instantiate it afresh
        for every run from now on, and say so once on stderr (unless ``say`` is off). Returns
        whether reset is used.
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
        (note_once if say else lambda _text: None)(
            f"{self.info.path.name} does not return to its start values after an FMI reset "
            "(a probe run differed); it is instantiated afresh for every run"
        )
        return False

    def start(self, x0: np.ndarray) -> None:
        if self.fresh_each_run and self.fmu.initialized:
            self.fmu.close()
            self._instantiate()
        params = {**self.mapped.parameters, **self.mapped.inputs, **self._inputs_at_start()}
        initial = self.spec.map.initial_state
        if initial:
            params.update(zip(initial, map(float, x0), strict=True))
        try:
            self.fmu.start(params, stop_time=self.mapped.stop_time)
        except FMUError as exc:
            raise PlantError(str(exc)) from None
        if initial and self.mapped.check_start:
            self._check_start(np.asarray(x0, dtype=float))

    def _inputs_at_start(self) -> dict:
        """The command (OFF) and the disturbance (0) as the run starts, written before
        initialisation as FMPy's simulate_fmu writes its inputs, so that an FMU whose
        initial equations read its inputs starts where it will be driven from."""
        pm, mapped = self.spec.map, self.mapped
        out = {pm.command: mapped.command_levels[0]}
        if pm.disturbance and not mapped.disturbance_on_command:
            out[pm.disturbance] = mapped.w_offset
        return out

    def _check_start(self, x0: np.ndarray) -> None:
        """After initialisation the mapped state must read back as the x(0) that was set."""
        got = self.state()
        if _all_close(got, x0, rtol=1e-6, atol=1e-12 * max(1.0, float(np.abs(x0).max(initial=0.0)))):
            return
        m = self.spec.map
        set_ = ", ".join(f"{n} = {v:.6g}" for n, v in zip(m.initial_state, x0, strict=True))
        read = ", ".join(f"{n} = {v:.6g}" for n, v in zip(m.state, got, strict=True))
        raise PlantError(
            f"{self.info.path.name}: the FMU did not start where it was told: set {set_} ([plant.map] "
            f"initial_state), read {read} ([plant.map] state) after initialisation. If the FMU ignores "
            'those parameters, let it start where it starts: [plant] initial_state = "fixed" (x(0) draws '
            'dropped, said), or [plant] start = "read" (x(0) taken from the FMU); either without '
            "[plant.map] initial_state"
        )

    def hold(self, k: int, bit: int, w, *, trace: bool = False) -> Period | None:
        """The command set once, then ``DoStep`` per fine step (a true step, no interpolation);
        a disturbance held over the period is written once, one that varies every fine step.
        With ``[plant.map] disturbance = "command"`` the command input takes level + w instead."""
        mapped, pm = self.mapped, self.spec.map
        n, h = mapped.substeps, mapped.h
        constant = isinstance(w, float | int) or np.ndim(w) == 0
        w = [float(w)] * n if constant else np.asarray(w, dtype=float)
        rows: list[tuple] = []
        fmu, beat, disturbance, offset = self.fmu, self.heartbeat, pm.disturbance, mapped.w_offset
        if mapped.disturbance_on_command:
            disturbance, offset = pm.command, mapped.command_levels[int(bit)]
        else:
            self._write_command(int(bit), k=k, time=k * mapped.Ts)
        try:
            for j in range(n):
                t = (k * n + j) * h
                if disturbance and (j == 0 or not constant):
                    fmu.set(disturbance, w[j] + offset, k=k, time=t)
                fmu.do_step(t, h, k=k)
                if beat is not None:
                    beat()
                if trace:
                    volts = self._read_voltage() if self._read_voltage else mapped.levels[int(bit)] + w[j]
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
        return self.fmu.messages

    def close(self) -> None:
        self.fmu.close()
        self._release()


def _all_close(a, b, *, rtol: float, atol: float) -> bool:
    """``np.allclose(a, b, rtol, atol)`` of two short vectors, without numpy's overhead (a run
    checks its start once): the same comparison, element by element, where all are finite."""
    a, b = [float(v) for v in a], [float(v) for v in b]
    if len(a) != len(b) or not all(math.isfinite(v) for v in (*a, *b)):
        return bool(np.allclose(a, b, rtol=rtol, atol=atol))
    return all(abs(x - y) <= atol + rtol * abs(y) for x, y in zip(a, b, strict=True))


def _check_measured_map(plant: FMUPlant, model: DesignModel, x: np.ndarray) -> None:
    """The measured outputs must read C times the state the map reads plus ``[model]
    output_offset`` (eq. 2's affine output, :meth:`DesignModel.output`): a sign, a scale, a bias or
    a wrong variable would turn every measurement update the wrong way (a Dymola export whose
    output was minus the state took a cost from 0.033 to 1.55 without a word)."""
    y, want = plant.measured(), model.output(x)
    tol = plant.spec.model_tolerance
    for name, got, should in zip(plant.spec.map.measured, y, want, strict=True):
        size = max(abs(got), abs(should), 1e-12 * float(np.abs(x).max(initial=0.0)), 1e-300)
        if abs(got - should) <= tol * size:
            continue
        if should != 0 and abs(got + should) <= tol * size:
            why = "the sign is flipped"
        elif should != 0 and got / should > 0:
            why = f"it is {got / should:.4g} times that, or that plus {got - should:.6g} (a sensor offset)"
        else:
            why = "it is another quantity"
        raise PlantError(
            f"[plant.map] measured: {name!r} reads {got:.6g} where [model] C times the state ([plant.map] "
            f"state) plus [model] output_offset gives {should:.6g}: {why}. Fit C and output_offset from the "
            "FMU (onoff-cosim identify SCENARIO --toml), or map the output that is C x + output_offset"
        )


def check_design_model(plant: FMUPlant, model: DesignModel, *, measured: bool = True) -> None:
    """Compare the plant with ``[model]`` over one probe period each: ON from the mean x(0),
    OFF from x(0) one standard deviation away (if the map sets x(0)), and ON from x(0) with
    the disturbance held at one standard deviation, sqrt(Q) (if one is mapped: Bw is probed). Each prediction
    starts from the state the plant reports after its start, so a plant that starts where its
    FMU starts (``[plant] initial_state = "fixed"``, ``start = "read"``) is probed from there.
    A :func:`~onoff_cosim.controller.model.model_error` above ``[plant] model_tolerance`` is an
    error: the controller would plan for another plant (``identify`` runs this same probe on
    the model it fits, so it refuses what a run would). So is a measured output that does not
    read C x (:func:`_check_measured_map`; with ``measured``: identify fits A, B, not C)."""
    spec = plant.spec
    starts = [(model.x0, 1, 0.0)]
    if spec.map.initial_state:
        starts.append((model.x0 + standard_deviations(model.P0), 0, 0.0))
    if spec.map.disturbance and model.Q.shape == (1, 1) and model.Q[0, 0] > 0:  # how w enters: Bw
        starts.append((model.x0, 1, float(np.sqrt(model.Q[0, 0]))))
    worst = 0.0
    for x0, bit, w in starts:
        plant.start(x0)
        x = plant.state()
        plant.hold(0, bit, w)
        got = plant.state()
        want = model.A @ x + model.drift(bit) + model.Bw[:, 0] * w
        worst = max(worst, float(model_error(got - want, want - x, model.W, model.B, model.levels)))
        if measured:
            _check_measured_map(plant, model, got)
    if worst > spec.model_tolerance:
        raise PlantError(
            f"[model] does not fit the plant: over one probe period the FMU and [model] differ by {worst:.3g} "
            f"relative (W-norm, the model error of identify), more than [plant] model_tolerance = "
            f"{spec.model_tolerance:g}. "
            "Identify the model from the FMU (onoff-cosim identify SCENARIO --toml, and put its [model] in the "
            "scenario: identify checks its model with this same probe), or check [plant.map] state."
        )
