"""A plan as a file: written once by ``schedule --out``, read by every command with ``--plan``,
and kept in a cache keyed by what the plan depends on, so an unchanged scenario is planned once.

A plan depends on the design model (``[model]``, ``[input]``, ``[noise]``, ``[task]``),
``[sensing]``, ``[planning]``, the number of measurements asked for, the planning seed
and the controller's code; not on ``[plant]`` or ``[disturbance]``, which only the run
uses. Those values, as the scenario resolved them, are the plan's *basis*; its
``identity`` is their SHA-256. A plan file of another basis is refused, naming every
value that differs.

The file's ``digest`` is the SHA-256 of its basis and its plan data together, so a plan
edited after it was written (other times, flipped bits, a false cost) is refused naming the
file; its arrays are decoded only to the dtypes a plan has (:data:`ARRAY_DTYPES`), and the
plan is then checked as :func:`onoff_cosim.controller.planning.check_plan` checks one, before
anything runs it. A cache entry that fails any of this is planned again and replaced.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import math
import types
import typing
from pathlib import Path

import numpy as np

from onoff_cosim.controller.model import ModelError
from onoff_cosim.controller.planning import Plan, Sensing, check_plan
from onoff_cosim.plant_fmu import atomic_write
from onoff_cosim.plant_fmu.build import cache_dir

from ..errors import UserError
from .limits import read_bounded
from .scenario import Scenario

__all__ = [
    "FORMAT",
    "PlanFileError",
    "cached_plan",
    "code_version",
    "plan_basis",
    "plan_check",
    "plan_digest",
    "read_plan",
    "write_plan",
]

#: The plan file's format; a file of another format is refused (2: with the digest of its data).
FORMAT = 2

#: The dtypes a plan file's arrays may be decoded to (a plan holds int8 bits and float64
#: values); any other, a bytes dtype of 400 MB an element say, is refused before numpy sees it.
ARRAY_DTYPES = frozenset({"bool", "int8", "int16", "int32", "int64", "uint8", "float64"})
_KIND = "onoff-cosim plan"


class PlanFileError(UserError):
    """A plan file is unreadable, damaged, or made for another scenario or code (exit status 2)."""


@functools.cache
def code_version() -> dict:
    """The package version and a hash of what computes a plan: the controller's Python code
    as its syntax tree, docstrings left out (so a reworded docstring or comment keeps every
    saved plan valid, and any change of code does not), and its C sources (the schedule
    search the installed package runs, ``controller/csrc``)."""
    import onoff_cosim.controller as controller

    try:
        version = importlib.metadata.version("onoff-cosim")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - run from a bare checkout
        version = "unknown"
    return {"version": version, "controller_sha256": code_digest(Path(controller.__file__).parent)}


def code_digest(folder: Path) -> str:
    """The SHA-256 of the code in a controller folder: each module's :func:`_code_of` and the
    bytes of ``csrc/*.c`` and ``csrc/*.h``."""
    digest = hashlib.sha256()
    for path in sorted(folder.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + _code_of(path.read_text(encoding="utf-8")).encode() + b"\0")
    for path in sorted([*folder.glob("csrc/*.c"), *folder.glob("csrc/*.h")]):
        digest.update(b"csrc/" + path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _code_of(source: str) -> str:
    """A module's code without its comments and docstrings: its syntax tree, dumped (the
    docstring of the module, each class and each function removed; positions left out)."""
    import ast

    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
                if isinstance(body[0].value.value, str):
                    node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree, annotate_fields=False, include_attributes=False)


#: Settings fields no plan reads (the sensor's energy a sample is the studies' and the runs').
_NOT_PLANNED = {"sensing": ("energy_per_sample", "gate")}


def plan_basis(scenario: Scenario, measurements: int | None = None, seed: int = 0) -> dict:
    """Everything the scenario's plan depends on, as plain JSON values."""
    return basis_for(scenario, effective_sensing(scenario, measurements), scenario.planning, seed)


def basis_for(scenario: Scenario, sensing: Sensing, settings, seed: int = 0) -> dict:
    """What a plan of the scenario's design model with this ``sensing`` and ``settings``
    depends on (:func:`plan_basis` for the scenario's own; a study's variants)."""
    m = scenario.model
    model = {name: _encode(getattr(m, name)) for name in ("A", "B", "Bw", "C", "Ts", "levels", "Q", "R", "P0", "x0")}
    model.update(N=m.N, xd=_encode(m.xd), W=_encode(m.W))
    if m.offset.any():  # an eq. (1) model keeps the identity it had before offsets existed
        model["offset"] = _encode(m.offset)
    if m.output_offset.any():  # likewise a model whose sensor reads C x with no offset
        model["output_offset"] = _encode(m.output_offset)
    return {
        "model": model,
        "sensing": {k: v for k, v in _encode(sensing).items() if k not in _NOT_PLANNED["sensing"]},
        "planning": _encode(settings),
        "seed": int(seed),
        "code": code_version(),
    }


def effective_sensing(scenario: Scenario, measurements: int | None = None) -> Sensing:
    """``[sensing]`` with another number of measurements where one is asked for (its fixed
    times then give way)."""
    sensing = scenario.sensing
    if measurements is not None and measurements != sensing.measurements:
        sensing = dataclasses.replace(sensing, measurements=int(measurements), times=None)
    return sensing


def plan_identity(basis: dict) -> str:
    return hashlib.sha256(json.dumps(basis, sort_keys=True).encode()).hexdigest()


def write_plan(path: str | Path, scenario: Scenario, p: Plan, basis: dict) -> Path:
    """The plan file of ``p``, atomically: the basis and its identity, then the plan itself."""
    try:
        return atomic_write(path, json.dumps(_document(p, basis, scenario.name), indent=1, allow_nan=False) + "\n")
    except OSError as exc:
        raise UserError(f"cannot write the plan {path}: {exc.strerror or exc}") from None


def read_plan(path: str | Path, basis: dict, check=None) -> Plan:
    """The plan in the file ``path``, if it was made for ``basis`` and is as it was written;
    else :class:`PlanFileError` naming the file and every value that differs, or what is
    wrong. ``check(plan)`` (a :class:`ModelError` if the plan cannot be this scenario's:
    :func:`plan_check`) runs on the decoded plan."""
    path = Path(path)
    try:
        doc = json.loads(read_bounded(path, "--plan"))
    except PlanFileError:
        raise
    except UserError as exc:  # a folder, a FIFO or a device where the file belongs
        raise PlanFileError(str(exc)) from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise PlanFileError(f"--plan {path}: cannot read it as a plan file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("kind") != _KIND:
        raise PlanFileError(f"--plan {path}: not an onoff-cosim plan file (write one with: onoff-cosim schedule --out)")
    if doc.get("format") != FORMAT:
        raise PlanFileError(f"--plan {path}: plan format {doc.get('format')!r}, this onoff-cosim reads {FORMAT}")
    saved = doc.get("basis")
    if not isinstance(saved, dict) or doc.get("identity") != plan_identity(saved):
        raise PlanFileError(f"--plan {path}: the file is damaged (its identity does not match its contents)")
    if doc.get("digest") != plan_digest(saved, doc.get("plan")):
        raise PlanFileError(
            f"--plan {path}: the plan data was changed after onoff-cosim wrote it (its digest does not match); "
            "plan again with onoff-cosim schedule SCENARIO --out FILE"
        )
    if saved != basis:
        differ = "\n- ".join(_differences(saved, basis))
        raise PlanFileError(
            f"--plan {path}: the plan was made for another scenario or code than this one:\n- {differ}\n"
            "plan again with onoff-cosim schedule SCENARIO --out FILE"
        )
    try:
        p = _decode(Plan, doc["plan"])
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise PlanFileError(f"--plan {path}: the file is damaged ({type(exc).__name__}: {exc})") from None
    if check is not None:
        try:
            check(p)
        except ModelError as exc:
            raise PlanFileError(f"--plan {path}: not a plan of this scenario ({exc})") from None
    return p


def plan_check(scenario: Scenario, sensing: Sensing, settings):
    """The ``check`` of :func:`read_plan` for a plan of the scenario's design model with this
    ``sensing`` and ``settings``."""
    return lambda p: check_plan(p, scenario.model, sensing, settings)


def plan_digest(basis, plan) -> str:
    """The SHA-256 of a plan file's basis and plan data together (their JSON, keys sorted)."""
    try:
        text = json.dumps({"basis": basis, "plan": plan}, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError):
        return ""
    return hashlib.sha256(text.encode()).hexdigest()


def cached_plan(basis: dict, make, check=None) -> tuple[Plan, bool]:
    """The plan of ``basis`` from the cache (``$ONOFF_COSIM_CACHE/plans``), or ``make()``'s, then
    cached; and whether it came from the cache. An entry that cannot be read, was edited
    (its digest), or fails ``check`` (as in :func:`read_plan`) is planned again and replaced."""
    path = cache_dir() / "plans" / f"{plan_identity(basis)}.json"
    if path.is_file():
        try:
            return read_plan(path, basis, check), True
        except PlanFileError:
            pass  # damaged, edited or stale: plan again and replace it
    p = make()
    try:
        atomic_write(path, json.dumps(_document(p, basis), allow_nan=False))
    except OSError:
        pass  # an unwritable cache costs a second planning next time, nothing else
    return p, False


def _document(p: Plan, basis: dict, scenario: str | None = None) -> dict:
    """What a plan file holds: its format, the basis and its identity, then the plan."""
    head = {"format": FORMAT, "kind": _KIND} | ({"scenario": scenario} if scenario else {})
    data = _encode(p)
    return head | {"identity": plan_identity(basis), "digest": plan_digest(basis, data), "basis": basis, "plan": data}


def _differences(saved: dict, now: dict, prefix: str = "") -> list[str]:
    """Each value that differs between two bases, with its place ("sensing.measurements")."""
    out = []
    for key in sorted(set(saved) | set(now)):
        a, b, where = saved.get(key, "unset"), now.get(key, "unset"), f"{prefix}{key}"
        if isinstance(a, dict) and isinstance(b, dict) and "array" not in a:
            out += _differences(a, b, where + ".")
        elif a != b:
            out.append(f"{where}: {_short(a)} in the plan, {_short(b)} now")
    return out


def _short(value) -> str:
    if isinstance(value, dict) and set(value) == {"array", "dtype"}:
        value = value["array"]
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _encode(value):
    """Plain JSON of a plan's values: dataclasses as objects, arrays with their dtype,
    non-finite floats as strings; exact (floats round-trip through their repr)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _encode(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return {"array": _encode(value.tolist()), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return _encode(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return {"float": repr(value)}
    if isinstance(value, list | tuple):
        return [_encode(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _encode(v) for k, v in value.items()}
    return value


def _decode(hint, data):
    """The value of type ``hint`` that :func:`_encode` wrote as ``data``."""
    if isinstance(data, dict) and set(data) == {"float"}:
        return float(data["float"])
    if isinstance(data, dict) and set(data) == {"array", "dtype"}:
        return _decode_array(data["array"], data["dtype"])
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        known = {f.name for f in dataclasses.fields(hint)}
        if not isinstance(data, dict) or set(data) - known:
            raise ValueError(f"{hint.__name__}: unexpected fields {sorted(set(data) - known)}")
        return hint(**{k: _decode(hints[k], v) for k, v in data.items()})
    options = [a for a in typing.get_args(hint) if a is not type(None)] if isinstance(hint, types.UnionType) else []
    if data is not None and len(options) == 1:
        return _decode(options[0], data)
    if isinstance(data, list):
        return tuple(_decode(None, v) for v in data)
    return data


def _decode_array(values, dtype) -> np.ndarray:
    """An array of one of :data:`ARRAY_DTYPES`, its values exactly what the file holds: a 0.5
    or NaN where integers belong is refused, not cast."""
    if not isinstance(dtype, str) or dtype not in ARRAY_DTYPES:
        raise ValueError(f"array dtype {str(dtype)[:40]!r}: a plan's arrays are one of {sorted(ARRAY_DTYPES)}")
    raw = np.array(_decode(None, values), dtype=object)
    flat = raw.ravel()
    if any(isinstance(v, str | tuple | dict | type(None)) for v in flat):
        raise ValueError(f"the {dtype} array holds something other than numbers")
    if dtype == "float64":
        return raw.astype(np.float64)
    if dtype == "bool":
        if any(v not in (0, 1) for v in flat):
            raise ValueError("the bool array holds values other than 0/1")
        return raw.astype(bool)
    fractional = [v for v in flat if isinstance(v, float) and not v.is_integer()]
    if fractional:
        raise ValueError(f"the {dtype} array holds {fractional[0]}")
    info = np.iinfo(np.dtype(dtype))
    if any(not info.min <= int(v) <= info.max for v in flat):
        raise ValueError(f"the {dtype} array holds a value outside {info.min}..{info.max}")
    return raw.astype(np.dtype(dtype))
