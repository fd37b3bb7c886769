"""Load, check and step any FMI 1.0 / 2.0 / 3.0 FMU through FMPy (model exchange: :mod:`.modelexchange`)."""

from __future__ import annotations

import itertools
import math
import os
import shutil
import tempfile
import weakref
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .files import file_sha256, new_locked_folder, remove_if_unlocked

__all__ = [
    "CoSimulationFMU",
    "FMUInstance",
    "INTERFACES",
    "MAX_UNPACKED",
    "check_unpacked_size",
    "clear_unpacked",
    "release_unpacked",
    "sweep_unpacked",
    "unpack_fmu",
    "validation_problems",
    "FMUError",
    "FMUInfo",
    "FMUStepError",
    "FMUVariable",
    "VariableRole",
    "check_variables",
    "inspect_fmu",
]

#: ``[plant] interface``: ``auto`` takes co-simulation where the FMU has both.
INTERFACES = ("auto", "co-simulation", "model-exchange")

_REAL_TYPES = {"Real", "Float64", "Float32"}
_INTEGER_TYPES = {"Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"}
_BOOLEAN_TYPES = {"Boolean"}

#: The range of each integer type (FMI 2.0's Integer and Enumeration are 32-bit).
_INTEGER_RANGES = {
    "Integer": (-(2**31), 2**31 - 1),
    "Int8": (-(2**7), 2**7 - 1),
    "UInt8": (0, 2**8 - 1),
    "Int16": (-(2**15), 2**15 - 1),
    "UInt16": (0, 2**16 - 1),
    "Int32": (-(2**31), 2**31 - 1),
    "UInt32": (0, 2**32 - 1),
    "Int64": (-(2**63), 2**63 - 1),
    "UInt64": (0, 2**64 - 1),
}

#: The get/set function of each type: FMI 3.0 has one per type (an Enumeration is read and
#: written as Int64), FMI 2.0 one per kind (an Enumeration as Integer).
_FMI3_CALL = {t: t for t in ("Float64", "Float32", "Boolean", *_INTEGER_RANGES)} | {"Enumeration": "Int64"}
_FMI2_CALL = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}


class FMUError(RuntimeError):
    """An FMU is missing, corrupt, unsupported, or does not fit its variable map."""


class FMUStepError(FMUError):
    """An FMI call failed during a run; ``step`` (the control step) and ``time`` [s] say where."""

    def __init__(self, message: str, *, step: int | None = None, time: float | None = None):
        super().__init__(message)
        self.step = step
        self.time = time


@dataclass(frozen=True)
class FMUVariable:
    """One variable of the model description, as the FMI standard names its fields."""

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    start: object = None
    unit: str | None = None
    description: str | None = None
    initial: str | None = None  # "exact", "approx" or "calculated" (FMI), None where not given
    dimensions: tuple = ()  # FMI 3.0 <Dimension> elements: an array variable when not empty
    items: tuple = ()  # an Enumeration's item values
    min: float | None = None  # the declared bounds (the variable's own, else its declared type's)
    max: float | None = None

    def value_problem(self, value) -> str | None:
        """Why *value* cannot be written to this variable (None when it can): an integer
        type takes integral values in its range, an Enumeration one of its item values, and
        a number must lie within the declared min and max."""
        if self.kind == "real":
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return "needs a number"
            return self._bounds_problem(value)
        if self.kind == "boolean":
            return None if value in (0, 1) else "is Boolean: needs 0 or 1 (false or true)"
        if not float(value).is_integer():
            return f"is {self.type}: needs an integer, got {value!r}"
        if self.type == "Enumeration" and self.items and int(value) not in self.items:
            return f"is an Enumeration: needs one of its item values {list(self.items)}, got {int(value)}"
        lo, hi = _INTEGER_RANGES.get(self.type, _INTEGER_RANGES["Integer"])
        if not lo <= int(value) <= hi:
            return f"is {self.type}: needs a value in [{lo}, {hi}], got {int(value)}"
        return self._bounds_problem(value)

    def _bounds_problem(self, value) -> str | None:
        if self.min is not None and value < self.min or self.max is not None and value > self.max:
            lo = "-inf" if self.min is None else f"{self.min:g}"
            hi = "inf" if self.max is None else f"{self.max:g}"
            return f"declares min/max [{lo}, {hi}]: got {value:g}"
        return None

    @property
    def start_settable(self) -> bool:
        """Whether FMI lets the start value be set before initialisation: a parameter, or a
        local or output variable with ``initial="exact"`` or ``"approx"`` (not a constant)."""
        if self.causality == "parameter":
            return True
        return (
            self.causality in ("local", "output")
            and self.initial in ("exact", "approx")
            and (self.variability != "constant")
        )

    @property
    def kind(self) -> str:
        """``"real"``, ``"integer"`` or ``"boolean"`` (what set/get function it needs)."""
        if self.type in _REAL_TYPES:
            return "real"
        if self.type in _INTEGER_TYPES:
            return "integer"
        if self.type in _BOOLEAN_TYPES:
            return "boolean"
        return self.type.lower()


@dataclass(frozen=True)
class FMUInfo:
    """What the model description of an FMU says, read once."""

    path: Path
    sha256: str
    fmi_version: str
    model_name: str
    model_identifier: str | None
    instantiation_token: str
    co_simulation: bool
    model_exchange: bool
    variables: Mapping[str, FMUVariable] = field(repr=False)
    default_step: float | None = None
    default_stop: float | None = None
    can_get_and_set_state: bool = False
    model_exchange_identifier: str | None = None
    default_tolerance: float | None = None  # the DefaultExperiment's tolerance
    schema_problems: tuple = ()  # what FMPy's check of modelDescription.xml refused, read anyway (schema="warn")
    unpacked_bytes: int = 0  # what the archive unpacks to, as its directory declares
    _model_description: object = field(default=None, repr=False, compare=False)

    def identifier(self, interface: str) -> str | None:
        """The model identifier (binary name) of ``"co-simulation"`` or ``"model-exchange"``."""
        return self.model_identifier if interface == "co-simulation" else self.model_exchange_identifier

    def interface(self, requested: str = "auto") -> str:
        """The interface a run uses: co-simulation where the FMU has it, unless model
        exchange is asked for; :class:`FMUError` if the FMU lacks the one asked for."""
        if requested not in INTERFACES:
            raise FMUError(f"unknown FMU interface {requested!r}; use one of {', '.join(INTERFACES)}")
        has = {"co-simulation": self.co_simulation, "model-exchange": self.model_exchange}
        if requested == "auto":
            if not any(has.values()):
                raise FMUError(f"{self.path}: the FMU has neither a co-simulation nor a model-exchange interface")
            return "co-simulation" if self.co_simulation else "model-exchange"
        if not has[requested]:
            others = [name for name, present in has.items() if present]
            raise FMUError(
                f"{self.path}: the FMU has no {requested} interface (it has {' and '.join(others) or 'neither'})"
            )
        return requested

    def variable(self, name: str) -> FMUVariable:
        try:
            return self.variables[name]
        except KeyError:
            raise FMUError(f"{self.path}: the FMU has no variable named {name!r}") from None


def inspect_fmu(path: str | os.PathLike, *, schema: str = "error") -> FMUInfo:
    """Read an FMU's model description, with an :class:`FMUError` naming the file on failure.

    FMPy checks the description against the FMI schema and its own rules as it reads it;
    with ``schema="warn"`` a description it refuses is read again unchecked (as FMPy's own
    ``simulate_fmu(validate=False)`` does) and what it found is kept in ``schema_problems``."""
    path = Path(path)
    if not path.is_file():
        raise FMUError(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise FMUError(f"{path}: not an FMU (not a ZIP archive)")
    md, problems = _read_description(path, schema)
    fmi1 = md.fmiVersion.startswith("1.")
    variables = {
        v.name: FMUVariable(
            name=v.name,
            value_reference=int(v.valueReference),
            type=v.type,
            causality=v.causality,
            variability=v.variability,
            start=v.start,
            unit=v.unit or (v.declaredType.unit if v.declaredType is not None else None),
            description=v.description,
            initial=_fmi1_initial(v) if fmi1 else getattr(v, "initial", None),
            dimensions=tuple(getattr(v, "dimensions", None) or ()),
            items=_item_values(v),
            min=_declared_bound(v, "min"),
            max=_declared_bound(v, "max"),
        )
        for v in md.modelVariables
    }
    cs, me = md.coSimulation, md.modelExchange
    de = md.defaultExperiment
    return FMUInfo(
        path=path.resolve(),
        sha256=file_sha256(path),
        fmi_version=md.fmiVersion,
        model_name=md.modelName,
        model_identifier=cs.modelIdentifier if cs is not None else None,
        instantiation_token=md.guid if md.guid is not None else md.instantiationToken,
        co_simulation=cs is not None,
        model_exchange=md.modelExchange is not None,
        variables=variables,
        default_step=float(de.stepSize) if de is not None and de.stepSize is not None else None,
        default_stop=float(de.stopTime) if de is not None and de.stopTime is not None else None,
        can_get_and_set_state=bool(cs is not None and cs.canGetAndSetFMUstate),
        model_exchange_identifier=me.modelIdentifier if me is not None else None,
        default_tolerance=float(de.tolerance) if de is not None and de.tolerance is not None else None,
        schema_problems=problems,
        unpacked_bytes=_declared_size(path),
        _model_description=md,
    )


def _fmi1_initial(variable) -> str:
    """FMI 2.0's ``initial`` of an FMI 1.0 variable, which has none: FMI 1.0 lets the start
    value of any variable that declares one be set before initialisation (``fmiSetReal``
    before ``fmiInitialize``/``fmiInitializeSlave``), ``"exact"``; else ``"calculated"``. FMPy
    has already mapped FMI 1.0's causality ``internal`` to ``local`` and variability
    ``parameter`` to causality ``parameter``."""
    return "exact" if variable.start is not None and variable.variability != "constant" else "calculated"


def _declared_size(path: Path) -> int:
    with zipfile.ZipFile(path) as zf:
        return sum(m.file_size for m in zf.infolist())


def check_unpacked_size(info: FMUInfo, max_bytes: int, size: int | None = None) -> None:
    """An :class:`FMUError` if the FMU would unpack to more than ``max_bytes`` (``[plant]
    max_unpacked``): checked before anything is unpacked, or planned. ``size``: what the
    archive declares now (default: what it declared when inspected)."""
    size = info.unpacked_bytes if size is None else size
    if size > max_bytes:
        raise FMUError(
            f"{info.path}: unpacks to {_gib(size)}, more than the {_gib(max_bytes)} allowed "
            f"([plant] max_unpacked); raise it if this FMU is really that large"
        )


def _read_description(path: Path, schema: str):
    """FMPy's model description of the FMU at ``path``, checked; with ``schema="warn"`` one it
    refuses is read unchecked. Returns (description, what the check refused)."""
    from fmpy import read_model_description

    try:
        return read_model_description(str(path), validate=True), ()
    except Exception as exc:  # FMPy raises plain Exception for schema problems
        if schema != "warn":
            raise FMUError(f"{path}: cannot read modelDescription.xml: {exc}") from exc
        lines = (line.strip("- ").strip() for line in str(exc).splitlines())
        problems = tuple(line for line in lines if line and not line.endswith(":"))  # not FMPy's heading
    try:
        return read_model_description(str(path), validate=False), problems
    except Exception as again:
        raise FMUError(f"{path}: cannot read modelDescription.xml: {again}") from again


def _declared_bound(variable, which: str) -> float | None:
    """A variable's declared ``min`` or ``max`` (its own attribute, else its declared type's),
    as a number; None where none is declared or it is not a finite number."""
    for owner in (variable, getattr(variable, "declaredType", None)):
        value = getattr(owner, which, None) if owner is not None else None
        if value is None or value == "":
            continue
        try:
            number = float(value)
        except (TypeError, ValueError):
            return None
        return number if math.isfinite(number) else None
    return None


def _item_values(variable) -> tuple:
    """The item values of an Enumeration variable's declared type (empty for other types)."""
    declared = getattr(variable, "declaredType", None)
    items = getattr(declared, "items", None) or ()
    return tuple(int(item.value) for item in items if item.value is not None)


@dataclass(frozen=True)
class VariableRole:
    """A variable the caller needs: its role (for messages), name and allowed causalities/kinds."""

    role: str
    name: str
    causalities: tuple[str, ...]
    kinds: tuple[str, ...] = ("real", "integer", "boolean")
    start_settable: bool = False  # instead of the causalities: any variable whose start FMI lets us set


def check_variables(
    info: FMUInfo, roles: Iterable[VariableRole], *, validate: bool = True, interface: str = "auto"
) -> list[str]:
    """List every problem that stops *info* from serving the given roles.

    Checks the FMI version (1.0, 2.0 or 3.0), the interface (see :meth:`FMUInfo.interface`),
    that each named variable exists with an allowed causality and type, and
    (``validate``) FMPy's ``validate_fmu``. Returns an empty list when the FMU fits.
    """
    problems: list[str] = []
    if not info.fmi_version.startswith(("1.", "2.", "3.")):
        problems.append(f"FMI version {info.fmi_version} is not supported (need 1.0, 2.0 or 3.0)")
    fmi1 = info.fmi_version.startswith("1.")
    try:
        interface = info.interface(interface)
    except FMUError as exc:
        problems.append(str(exc).replace(f"{info.path}: ", ""))
        interface = None
    for role in roles:
        var = info.variables.get(role.name)
        if var is None:
            problems.append(f"{role.role}: no variable named {role.name!r}{_candidates(info, role)}")
            continue
        if role.start_settable and not var.start_settable:
            if fmi1:
                problems.append(
                    f"{role.role}: {role.name!r} has {_fmi1_said(var)} and no start value, needs variability "
                    "'parameter' (or a variable with a start value, which FMI 1.0 lets be set)"
                )
            else:
                problems.append(
                    f"{role.role}: {role.name!r} has causality {var.causality!r}, needs 'parameter' (or a local "
                    f"or output variable whose start can be set: initial='exact' or 'approx'; it has initial="
                    f"{var.initial or 'unset'!r})"
                )
        elif not role.start_settable and var.causality not in role.causalities:
            needs = " or ".join(_fmi1_causality(c) if fmi1 else repr(c) for c in role.causalities)
            has = _fmi1_said(var) if fmi1 else f"causality {var.causality!r}"
            problems.append(f"{role.role}: {role.name!r} has {has}, needs {needs}")
        if var.kind not in role.kinds:
            problems.append(f"{role.role}: {role.name!r} has type {var.type}, needs {' or '.join(role.kinds)}")
        if var.dimensions:
            problems.append(
                f"{role.role}: {role.name!r} is an array variable (FMI 3.0 <Dimension>); arrays are not "
                "supported: map scalar variables (an export's per-element variables, if it has them)"
            )
    if interface is not None:
        problems.extend(binary_problems(info, interface))
    if validate:
        problems.extend(f"validation: {p}" for p in validation_problems(info))
    return problems


def _fmi1_causality(causality: str) -> str:
    """An FMI 2.0 causality as FMI 1.0 says it (FMPy reads FMI 1.0 into FMI 2.0's terms)."""
    return {"local": "causality 'internal'", "parameter": "variability 'parameter'"}.get(
        causality, f"causality {causality!r}"
    )


def _fmi1_said(var: FMUVariable) -> str:
    """How an FMI 1.0 model description declares *var* (its causality, or variability parameter)."""
    return _fmi1_causality(var.causality)


def binary_problems(info: FMUInfo, interface: str = "co-simulation") -> list[str]:
    """Whether the FMU carries a binary for this platform, and if not, which platforms it has."""
    import fmpy

    identifier = info.identifier(interface)
    if not identifier:
        return []
    platform = fmpy.platform_tuple if info.fmi_version.startswith("3.") else fmpy.platform
    with zipfile.ZipFile(info.path) as zf:
        names = zf.namelist()
    binaries = [n.split("/") for n in names if n.startswith("binaries/") and n.count("/") >= 2]
    ours = [parts for parts in binaries if parts[1] == platform and parts[-1].startswith(identifier + ".")]
    if ours:
        return []
    files = [parts for parts in binaries if parts[1] and parts[-1]]  # an empty folder entry ends in "/"
    others = sorted({parts[1] for parts in files})
    has = f"it has binaries for {', '.join(others)}" if others else "it has no binaries at all"
    if platform in others:
        here = sorted({parts[-1] for parts in files if parts[1] == platform})
        has += f" (its {platform} folder holds {', '.join(here)}, not {identifier}.*)"
    sources = (
        " (it ships sources, which a plant's [plant] fmu builds for this platform)"
        if any(n.startswith("sources/") and not n.endswith("/") for n in names)
        else ""
    )
    return [f"no binary for this platform ({platform}): {has}{sources}"]


def validation_problems(info: FMUInfo) -> list[str]:
    """What FMPy's ``validate_fmu`` finds wrong with the FMU (an empty list when nothing)."""
    from fmpy.validation import validate_fmu

    try:
        return list(validate_fmu(str(info.path)))
    except Exception as exc:
        return [f"the validation itself failed: {exc}"]


def _candidates(info: FMUInfo, role: VariableRole) -> str:
    """The FMU's variables that could serve a role, for the message about a missing one."""
    names = [v.name for v in info.variables.values() if v.causality in role.causalities and v.kind in role.kinds]
    what = " or ".join(role.causalities)
    if not names:
        return f" (the FMU has no {what} variables of type {' or '.join(role.kinds)})"
    more = f", ... ({len(names)} in all)" if len(names) > 12 else ""
    return f" (its {what} variables: {', '.join(names[:12])}{more})"


_INSTANCES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_INSTANCE_NUMBERS = itertools.count(1)
_UNPACK_PREFIX = "onoff-fmu-"

#: The largest an FMU archive may unpack to, unless the caller says (``[plant] max_unpacked``).
MAX_UNPACKED = 1 << 30

#: Unpacked FMUs no run uses that a process keeps for the next one (the probe's for the run).
_IDLE_KEPT = 2


@dataclass
class _Unpacked:
    """One FMU unpacked by this process: its folder, the open folder whose flock marks it in
    use (inherited by forked children, so held while any of them lives), and its users."""

    folder: str
    fd: int
    pid: int
    users: int = 0
    idle_since: float = 0.0


_UNPACKED: dict[tuple, _Unpacked] = {}


def sweep_unpacked(wait_for: Iterable[int] = (), timeout: float = 2.0) -> int:
    """Remove the unpack folders nobody uses any more (their process died without cleaning
    up: kill -9, a crash); returns how many were removed.

    A folder is in use while its flock is held (by the process that unpacked it, or any
    child it forked), so the test works across PID namespaces (containers sharing /tmp),
    where a pid says nothing. Folders are named ``onoff-fmu-<pid>-*`` in the temp dir; those
    of the pids in ``wait_for`` (workers just killed, whose plant processes are still dying)
    are waited for up to ``timeout`` seconds."""
    import time

    waiting, removed = {str(p) for p in wait_for}, 0
    deadline = time.monotonic() + timeout
    while True:
        busy = 0
        for path in Path(tempfile.gettempdir()).glob(f"{_UNPACK_PREFIX}*-*"):
            gone = remove_if_unlocked(path)
            removed += gone is True
            busy += gone is False and path.name[len(_UNPACK_PREFIX) :].split("-", 1)[0] in waiting
        if not busy or time.monotonic() > deadline:
            return removed
        time.sleep(0.02)


def _extract(info: FMUInfo, folder: str, max_bytes: int) -> None:
    """Unpack the archive into ``folder``, refused whole if it would unpack to more than
    ``max_bytes`` (the sizes its directory declares; zipfile never writes more than them)."""
    with zipfile.ZipFile(info.path) as zf:
        members = zf.infolist()
        check_unpacked_size(info, max_bytes, sum(m.file_size for m in members))
        zf.extractall(folder, members)


def _gib(n: int) -> str:
    return f"{n / (1 << 30):.3g} GiB" if n >= 1 << 30 else f"{n / (1 << 20):.3g} MiB"


def unpack_fmu(info: FMUInfo, *, max_bytes: int | None = None) -> str:
    """The FMU unpacked in a temporary folder ``onoff-fmu-<pid>-*``, once per process: the
    probe, the closed and the open loop of one FMU share it. Hand it back with
    :func:`release_unpacked`; this process removes it when unused ones pile up, at exit,
    or (if it dies) the next :func:`sweep_unpacked` of any process.

    The folder is a :func:`.files.new_locked_folder` (locked before it has its name, so that
    no sweep ever sees it unlocked). ``max_bytes``: the limit on the unpacked size
    (:data:`MAX_UNPACKED`).
    """
    sweep_unpacked()
    key = (str(info.path.resolve()), info.sha256)
    entry = _UNPACKED.get(key)
    if entry is not None and entry.pid == os.getpid() and os.path.isdir(entry.folder):
        entry.users += 1
        return entry.folder
    path, fd = new_locked_folder(f"{_UNPACK_PREFIX}{os.getpid()}-")
    folder = str(path)
    try:
        _extract(info, folder, MAX_UNPACKED if max_bytes is None else max_bytes)
    except Exception as exc:
        shutil.rmtree(folder, ignore_errors=True)
        os.close(fd)
        if isinstance(exc, FMUError):
            raise
        raise FMUError(f"{info.path}: cannot unpack the FMU: {exc}") from exc
    if not _UNPACKED:
        import atexit

        atexit.register(clear_unpacked)
    _UNPACKED[key] = _Unpacked(folder, fd, os.getpid(), users=1)
    return folder


def release_unpacked(folder: str | None) -> None:
    """A user of :func:`unpack_fmu`'s folder is done with it; beyond :data:`_IDLE_KEPT`
    unused folders, the longest unused is removed."""
    import time

    for entry in _UNPACKED.values():
        if entry.folder == folder and entry.users > 0:
            entry.users -= 1
            entry.idle_since = time.monotonic()
    idle = sorted((e.idle_since, k) for k, e in _UNPACKED.items() if e.users == 0 and e.pid == os.getpid())
    for _, key in idle[: max(0, len(idle) - _IDLE_KEPT)]:
        _remove(_UNPACKED.pop(key))


def _remove(entry: _Unpacked) -> None:
    shutil.rmtree(entry.folder, ignore_errors=True)
    os.close(entry.fd)


def clear_unpacked() -> None:
    """Remove every folder this process unpacked (at exit; a forked child leaves its parent's)."""
    for key, entry in list(_UNPACKED.items()):
        if entry.pid == os.getpid():
            _remove(_UNPACKED.pop(key))


class FMUInstance:
    """One instance of an FMU, instantiated once and reset between runs: what co-simulation
    (:class:`CoSimulationFMU`) and model exchange (:class:`.modelexchange.ModelExchangeFMU`)
    share. A subclass names its FMPy class and how it advances time (:meth:`do_step`).

    The life cycle follows FMPy's ``efficient_loops`` example: the archive is
    extracted and the library loaded once; :meth:`start` sets parameters and
    initialises; :meth:`do_step` advances one communication step with the inputs
    held (a true step, no interpolation); :meth:`reset` returns the instance to
    its start values for the next run; :meth:`close` frees it.

    Every failed FMI call raises :class:`FMUStepError` with the FMU's own log
    messages (collected through the logger callback) in the text.
    """

    interface = ""  # "co-simulation" or "model-exchange"
    tolerance: float | None = None  # the relative tolerance passed to the FMU (model exchange: the solver's)

    def __init__(self, info: FMUInfo | str | os.PathLike, *, instance_name: str = "plant", unzipdir=None):
        """``unzipdir``: a folder the FMU is already unpacked in (see :func:`unpack_fmu`), kept
        by its owner; without one the archive is unpacked here and removed on :meth:`close`."""
        self.info = info if isinstance(info, FMUInfo) else inspect_fmu(info)
        self.info.interface(self.interface)  # an FMUError if the FMU lacks it
        self.messages: list[str] = []
        self._owns_dir = unzipdir is None
        self._unzipdir = unpack_fmu(self.info) if unzipdir is None else str(unzipdir)
        # Unique, so that FMI 2.0 log messages (one logger proxy per process) find their instance.
        self.instance_name = f"{instance_name}#{next(_INSTANCE_NUMBERS)}"
        _INSTANCES[self.instance_name] = self
        try:
            self._fmi3 = self.info.fmi_version.startswith("3.")
            self._fmi1 = self.info.fmi_version.startswith("1.")
            self._load()
        except FMUError:
            self._cleanup_dir()
            raise
        except Exception as exc:
            self._cleanup_dir()
            raise FMUError(f"{self.info.path}: cannot load or instantiate the FMU: {exc}{self._log_tail()}") from exc
        self._setters: dict[str, tuple] = {}
        self._initialized = False

    def _fmpy_class(self) -> type:
        raise NotImplementedError

    # -- life cycle -------------------------------------------------------------

    def _load(self) -> None:
        """Load the binary through FMPy's class for the FMI version and interface, and instantiate."""
        self._fmu = self._fmpy_class()(
            guid=self.info.instantiation_token,
            unzipDirectory=self._unzipdir,
            modelIdentifier=self.info.identifier(self.interface),
            instanceName=self.instance_name,
        )
        self._instantiate()

    def _instantiate(self) -> None:
        if self._fmi3:
            self._fmu.instantiate(logMessage=self._log_fmi3)
        elif self._fmi1:
            self._instantiate_fmi1()
        else:
            from ctypes import byref

            from fmpy import fmi2
            from fmpy.logging import addLoggerProxy

            # FMPy's default callbacks print to stdout; ours collect the messages
            # so that they end up in error texts and stdout stays for --json.
            self._callbacks = fmi2.fmi2CallbackFunctions()
            self._callbacks.logger = fmi2.fmi2CallbackLoggerTYPE(self._log_fmi2)
            self._callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
            self._callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
            addLoggerProxy(byref(self._callbacks))
            self._fmu.instantiate(callbacks=self._callbacks)

    def _instantiate_fmi1(self) -> None:
        """FMI 1.0: the callbacks (passed by value) collect the log as FMI 2.0's do. FMPy 0.3's
        FMI 1.0 co-simulation wrappers declare the status that ``fmiInitializeSlave``,
        ``fmiDoStep`` and the other calls return as a string (``c_char_p``), which would read a
        failing status as a pointer; they are declared ``c_int`` here, as FMI 1.0 defines them,
        so that FMPy's own status check applies."""
        from ctypes import byref, c_char_p, c_int

        from fmpy import fmi1
        from fmpy.logging import addLoggerProxy

        texts = ("fmi1GetVersion", "fmi1GetTypesPlatform", "fmi1GetModelTypesPlatform")
        for name, function in self._fmu._functions.items():
            if function.restype is c_char_p and name not in texts:
                function.restype = c_int
        self._callbacks = fmi1.fmi1CallbackFunctions()
        self._callbacks.logger = fmi1.fmi1CallbackLoggerTYPE(self._log_fmi2)
        self._callbacks.allocateMemory = fmi1.fmi1CallbackAllocateMemoryTYPE(fmi1.calloc)
        self._callbacks.freeMemory = fmi1.fmi1CallbackFreeMemoryTYPE(fmi1.free)
        self._callbacks.stepFinished = None
        addLoggerProxy(byref(self._callbacks))
        self._fmu.instantiate(functions=self._callbacks)
        if not self._fmu.component:
            raise FMUError(f"{self.info.path}: the FMU refused to instantiate{self._log_tail()}")

    def _log_fmi2(self, env, instance_name, status, category, message) -> None:
        # FMPy's logger proxy keeps one Python logger per process (the last instantiated),
        # so route by the instance name the FMU passes back.
        name = instance_name.decode("utf-8", "replace") if isinstance(instance_name, bytes) else str(instance_name)
        _INSTANCES.get(name, self)._record(status, message)

    def _log_fmi3(self, env, status, category, message) -> None:
        self._record(status, message)

    def _record(self, status: int, message: bytes | None) -> None:
        label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][status] if 0 <= status < 6 else str(status)
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append(f"[{label}] {text}")
        del self.messages[:-50]

    def _log_tail(self) -> str:
        return ("\nFMU log:\n  " + "\n  ".join(self.messages[-5:])) if self.messages else ""

    def _call(self, what: str, fn, *args, k: int | None = None, time: float | None = None):
        try:
            return fn(*args)
        except Exception as exc:
            where = f" at step {k}" if k is not None else ""
            where += f" (t = {time:.6g} s)" if time is not None else ""
            raise FMUStepError(
                f"{self.info.path.name}: {what} failed{where}: {exc}{self._log_tail()}", step=k, time=time
            ) from exc

    def start(
        self, parameters: Mapping[str, float] | None = None, *, start_time: float = 0.0, stop_time: float | None = None
    ) -> None:
        """Set *parameters* (e.g. the initial state) and initialise at *start_time*; with
        *stop_time* the experiment's end is defined (FMI 2.0 ``fmi2SetupExperiment``, FMI 3.0
        ``fmi3EnterInitializationMode``: ``stopTimeDefined``), so that an FMU which enforces its
        default experiment's stopTime runs to the end of this one instead."""
        if self._initialized:
            self.reset()
        fmu = self._fmu
        tol = self.tolerance
        if self._fmi1:  # one call initialises (fmiInitializeSlave, fmiInitialize), after the start values
            for name, value in (parameters or {}).items():
                self.set(name, value)
            self._initialize_fmi1(start_time, stop_time)
            self._initialized = True
            return
        if not self._fmi3:
            self._call("fmi2SetupExperiment", fmu.setupExperiment, tol, start_time, stop_time)
        for name, value in (parameters or {}).items():
            self.set(name, value)
        if self._fmi3:
            self._call(
                "fmi3EnterInitializationMode",
                lambda: fmu.enterInitializationMode(tolerance=tol, startTime=start_time, stopTime=stop_time),
            )
        else:
            self._call("fmi2EnterInitializationMode", fmu.enterInitializationMode)
        self._call("ExitInitializationMode", fmu.exitInitializationMode)
        self._initialized = True

    def _initialize_fmi1(self, start_time: float, stop_time: float | None) -> None:
        """FMI 1.0's initialisation of this interface (after the start values are set)."""
        raise NotImplementedError

    @property
    def initialized(self) -> bool:
        """Whether :meth:`start` has initialised the instance (and not reset it since)."""
        return self._initialized

    def reset(self) -> None:
        """Return to the start values (FMI ``Reset``; FMI 1.0 model exchange, which has none,
        frees the instance and instantiates it again), ready for :meth:`start`."""
        if self._fmi1 and self.interface == "model-exchange":
            if self._initialized:
                self._call("fmiTerminate", self._fmu.terminate)
            self._initialized = False
            self._fmu.freeInstance()
            self._fmu = None
            try:
                self._load()
            except FMUError:
                raise
            except Exception as exc:
                raise FMUStepError(f"{self.info.path.name}: instantiating the FMU again failed: {exc}") from exc
            return
        self._call("Reset", self._fmu.reset)
        self._initialized = False

    def close(self) -> None:
        """Terminate and free the instance and remove the extracted files."""
        fmu = getattr(self, "_fmu", None)
        if fmu is not None:
            try:
                if self._initialized:
                    fmu.terminate()
            except Exception:
                pass
            try:
                fmu.freeInstance()
            except Exception:
                pass
            self._fmu = None
        self._cleanup_dir()

    def _cleanup_dir(self) -> None:
        if getattr(self, "_unzipdir", None) and self._owns_dir:
            release_unpacked(self._unzipdir)
        self._unzipdir = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # -- values -----------------------------------------------------------------

    def _typed(self, var: FMUVariable, verb: str):
        """The FMPy call that gets or sets *var* by its own type (``getFloat32``, ``setInt8``, ...)."""
        calls = _FMI3_CALL if self._fmi3 else _FMI2_CALL
        suffix = calls.get(var.type)
        if suffix is None:
            raise FMUError(f"{self.info.path}: cannot {verb} {var.name!r} of type {var.type}")
        if self._fmi1 and self.interface == "model-exchange":  # its reset instantiates again: look up per call
            return lambda *args: getattr(self._fmu, verb + suffix)(*args)
        return getattr(self._fmu, verb + suffix)

    def _setter(self, name: str):
        cached = self._setters.get(name)
        if cached is None:
            var = self.info.variable(name)
            conv = {"real": float, "integer": int, "boolean": bool}.get(var.kind)
            cached = self._setters[name] = (self._typed(var, "set"), [var.value_reference], conv, var)
        return cached

    def set(self, name: str, value: float, *, k: int | None = None, time: float | None = None) -> None:
        """Write one variable by name (type taken from the model description)."""
        fn, vr, conv, var = self._setter(name)
        if conv is not float:  # ctypes would wrap an out-of-range integer without a word
            problem = var.value_problem(value)
            if problem:
                raise FMUError(f"{self.info.path.name}: cannot set {name} = {value!r}: {name!r} {problem}")
        self._call(f"setting {name} = {value!r}", fn, vr, [conv(value)], k=k, time=time)

    def writer(self, name: str, values: Sequence):
        """A fast writer of one variable that only ever takes one of ``values`` (a command's
        levels): each is checked and converted once, here; ``write(i, k=, time=)`` writes
        ``values[i]``."""
        fn, vr, conv, var = self._setter(name)
        checked = []
        for value in values:
            problem = var.value_problem(value) if conv is not float else None
            if problem:
                raise FMUError(f"{self.info.path.name}: cannot set {name} = {value!r}: {name!r} {problem}")
            checked.append((f"setting {name} = {value!r}", [conv(value)]))

        def write(i: int, *, k: int | None = None, time: float | None = None) -> None:
            what, value = checked[i]
            self._call(what, fn, vr, value, k=k, time=time)

        return write

    def getter(self, names: Sequence[str], *, limit: float = math.inf, any_type: bool = False):
        """A fast reader of Real variables *names* (of any type with ``any_type``: Booleans
        and integers read as floats too): call it to get a list of floats.

        A failed read, or a value that is NaN, infinite or larger in magnitude than *limit*,
        raises :class:`FMUStepError` naming the variable: such an output is the FMU's error,
        not a number (1e308 squared in a cost is infinite).
        """
        names = list(names)
        groups: dict[str, tuple] = {}  # one call per FMI type: (function, value refs, positions)
        for i, name in enumerate(names):
            var = self.info.variable(name)
            if var.kind != "real" and not any_type:
                raise FMUError(f"{self.info.path}: {name!r} is {var.type}, not a real-valued output")
            fn, vrs, where = groups.setdefault(var.type, (self._typed(var, "get"), [], []))
            vrs.append(var.value_reference)
            where.append(i)
        what = f"reading {', '.join(names)}"
        calls = list(groups.values())

        def read() -> list[float]:
            if len(calls) == 1:
                values = [float(v) for v in self._call(what, calls[0][0], calls[0][1])]
            else:
                values = [0.0] * len(names)
                for fn, vrs, where in calls:
                    for i, v in zip(where, self._call(what, fn, vrs), strict=True):
                        values[i] = float(v)
            if not all(abs(v) <= limit for v in values):  # False for NaN too
                self._not_finite(names, values, limit)
            return values

        return read

    def _not_finite(self, names, values, limit: float = math.inf) -> None:
        bad = ", ".join(f"{n} = {v!r}" for n, v in zip(names, values, strict=True) if not abs(v) <= limit)
        time = self._fmu_time()
        where = f" at t = {time:.6g} s" if time is not None else ""
        if all(math.isfinite(v) for v in values):
            what = f"an output beyond [plant] output_limit = {limit:g}"
        else:
            what = "a non-finite output"
        raise FMUStepError(f"{self.info.path.name}: the FMU returned {what}{where}: {bad}", time=time)

    def _fmu_time(self) -> float | None:
        """The FMU's own time if it exposes the independent variable, else None (for messages)."""
        var = next((v for v in self.info.variables.values() if v.causality == "independent"), None)
        if var is None or var.kind != "real":
            return None
        try:
            return float(self._typed(var, "get")([var.value_reference])[0])
        except Exception:
            return None

    def get(self, name: str) -> float:
        """Read one variable by name as a float."""
        var = self.info.variable(name)
        value = float(self._call(f"reading {name}", self._typed(var, "get"), [var.value_reference])[0])
        if not math.isfinite(value):
            self._not_finite([name], [value])
        return value

    def get_state(self):
        """A snapshot of the instance (FMI ``GetFMUstate``): state, time and counters; free it
        with :meth:`free_state`. Needs an FMU with ``canGetAndSetFMUstate``."""
        return self._call("GetFMUstate", self._fmu.getFMUState)

    def set_state(self, state) -> None:
        """Return the instance to a snapshot taken by :meth:`get_state` (FMI ``SetFMUstate``)."""
        self._call("SetFMUstate", self._fmu.setFMUState, state)

    def free_state(self, state) -> None:
        """Release a snapshot (FMI ``FreeFMUstate``)."""
        self._call("FreeFMUstate", self._fmu.freeFMUState, state)

    def do_step(self, t: float, h: float, *, k: int | None = None) -> None:
        """Advance from *t* by *h* with the inputs held."""
        raise NotImplementedError


class CoSimulationFMU(FMUInstance):
    """A co-simulation instance: the FMU steps itself (FMI ``DoStep``)."""

    interface = "co-simulation"

    def _fmpy_class(self) -> type:
        from fmpy.fmi1 import FMU1Slave
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        return FMU3Slave if self._fmi3 else FMU1Slave if self._fmi1 else FMU2Slave

    def _initialize_fmi1(self, start_time: float, stop_time: float | None) -> None:
        """``fmiInitializeSlave(tStart, StopTimeDefined, tStop)``: the stop time as FMI 2.0's set-up passes it."""
        self._call("fmiInitializeSlave", self._fmu.initialize, start_time, stop_time)

    def do_step(self, t: float, h: float, *, k: int | None = None) -> None:
        """Advance from communication point *t* by *h* (FMI ``DoStep``). FMPy raises for a
        status above Warning; one the standard does not define (FMI 2.0: 0..5, FMI 3.0: 0..4)
        is an error too, not a success with a plant that did not move. FMI 3.0 is called
        directly, as FMPy's ``doStep`` keeps the status to itself."""
        if self._fmi3:
            status = self._call("DoStep", self._fmi3_do_step, t, h, k=k, time=t)
            defined, call = range(5), "fmi3DoStep"
        elif self._fmi1:  # FMPy raises for a status above Warning, one FMI 1.0 does not define included
            status = self._call("DoStep", self._fmu.fmi1DoStep, self._fmu.component, t, h, b"\x01", k=k, time=t)
            defined, call = range(5), "fmiDoStep"
        else:
            status = self._call("DoStep", self._fmu.fmi2DoStep, self._fmu.component, t, h, 1, k=k, time=t)
            defined, call = range(6), "fmi2DoStep"
        if status not in defined:
            raise FMUStepError(
                f"{self.info.path.name}: {call} returned the status {status}, which FMI {self.info.fmi_version} "
                f"does not define (at step {k}, t = {t:.6g} s){self._log_tail()}",
                step=k,
                time=t,
            )

    def _fmi3_do_step(self, t: float, h: float) -> int:
        from ctypes import byref

        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        event, terminate, early, last = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
        fmu = self._fmu
        return fmu.fmi3DoStep(
            fmu.component, t, h, fmi3Boolean(True), byref(event), byref(terminate), byref(early), byref(last)
        )
