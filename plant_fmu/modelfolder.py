"""What the orchestrator needs to know about a model folder: its ``plant.toml`` beside ``config.h``.

``[map]`` holds the default ``[plant.map]`` of a scenario that runs the model (the same
keys); ``[design]`` names the parameters that the scenario's design model sets before a
run. A folder without the file has no defaults: its scenarios map every variable.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .fmu import FMUError

__all__ = ["MAP_KEYS", "PLANT_DATA", "DesignParameters", "PlantData", "PlantDataError", "continuous_model"]

#: The data file of a model folder.
PLANT_DATA = "plant.toml"

#: Keys of ``[map]`` (and of a scenario's ``[plant.map]``): names, or lists of names.
MAP_KEYS = (
    "command",
    "command_levels",
    "disturbance",
    "measured",
    "state",
    "initial_state",
    "switches",
    "energy",
    "voltage",
)
_DESIGN_KEYS = (
    "continuous_A",
    "continuous_B",
    "level_span",
    "actuator_capacitance",
    "disturbance_adds_to_input",
    "off_level_via_disturbance",
)


class PlantDataError(FMUError):
    """A model folder's ``plant.toml`` is unreadable or wrong; the message names the file and key."""


def continuous_model(A, B, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``(Ac, Bc)`` whose zero-order hold at Ts is the discrete ``(A, B)``.

    The matrix logarithm of the augmented ZOH matrix ``[[A, B], [0, 1]]`` divided by
    Ts is ``[[Ac, Bc], [0, 0]]``; it exists as a real matrix when A has no
    eigenvalue on the closed negative real axis.
    """
    from scipy.linalg import logm

    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    eig = np.linalg.eigvals(A)
    if np.any((np.abs(eig.imag) < 1e-12) & (eig.real <= 0)):
        raise ValueError(f"A has an eigenvalue on the negative real axis ({eig}); no real continuous model exists")
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:], M[n:, n:] = A, B, np.eye(m)
    L = np.real_if_close(logm(M) / Ts, tol=1e6)
    if np.iscomplexobj(L):
        raise ValueError("the matrix logarithm of (A, B) is not real; no continuous model exists")
    return L[:n, :n], L[:n, n:]


@dataclass(frozen=True)
class DesignParameters:
    """``[design]``: the FMU parameters that follow from the scenario's design model."""

    continuous_A: tuple[tuple[str, ...], ...] | None = None
    continuous_B: tuple[str, ...] | None = None
    level_span: str | None = None
    actuator_capacitance: str | None = None
    disturbance_adds_to_input: bool = False
    off_level_via_disturbance: bool = False

    def values(self, A, B, Bw, Ts: float, levels, C_act: float | None) -> dict[str, float]:
        """The parameter values for a design model; ``ValueError`` names the model field that does not fit."""
        params: dict[str, float] = {}
        if self.disturbance_adds_to_input and not np.array_equal(np.asarray(Bw), np.asarray(B)):
            raise ValueError(
                "Bw: this plant adds the disturbance to its input, so it enters through B; Bw must equal B "
                "(or swap in an FMU with a separate disturbance path)"
            )
        if self.continuous_A is not None:
            n = len(self.continuous_A)
            if np.shape(A) != (n, n) or np.size(B) != n:
                raise ValueError(f"A, B: the plant has {n} states: A must be {n} x {n} and B {n} x 1")
            try:
                Ac, Bc = continuous_model(A, B, Ts)
            except ValueError as exc:
                raise ValueError(f"A, B: {exc}") from None
            for i, row in enumerate(self.continuous_A):
                params.update({name: float(Ac[i, j]) for j, name in enumerate(row)})
            params.update({name: float(Bc[i, 0]) for i, name in enumerate(self.continuous_B or ())})
        if self.level_span:
            params[self.level_span] = float(levels[1]) - float(levels[0])
        if self.actuator_capacitance and C_act is not None:
            params[self.actuator_capacitance] = float(C_act)
        return params


@dataclass(frozen=True)
class PlantData:
    """A model folder's ``plant.toml``: default variable map and design parameters."""

    path: Path | None = None
    map: dict = field(default_factory=dict)
    design: DesignParameters = DesignParameters()

    @classmethod
    def read(cls, folder: str | Path) -> PlantData:
        """Read ``folder/plant.toml``; an empty :class:`PlantData` if the folder has none."""
        path = Path(folder) / PLANT_DATA
        if not path.is_file():
            return cls()
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise PlantDataError(f"{path}: cannot read it ({exc})") from None
        unknown = sorted(set(data) - {"map", "design"})
        if unknown:
            raise PlantDataError(f"{path}: unknown table [{unknown[0]}] (allowed: design, map)")
        return cls(path, _read_map(path, data.get("map", {})), _read_design(path, data.get("design", {})))


def _names(path: Path, table: str, key: str, value, *, nested: bool = False):
    def ok(v):
        return isinstance(v, str) or (isinstance(v, list) and v and all(isinstance(x, str) for x in v))

    if isinstance(value, str):
        return value
    if nested and isinstance(value, list) and value and all(ok(row) and isinstance(row, list) for row in value):
        return tuple(tuple(row) for row in value)
    if not nested and isinstance(value, list) and ok(value):
        return tuple(value)
    raise PlantDataError(f"{path}: [{table}] {key} must be a variable name or a list of names, got {value!r}")


def _read_map(path: Path, table: dict) -> dict:
    unknown = sorted(set(table) - set(MAP_KEYS))
    if unknown:
        raise PlantDataError(f"{path}: [map] {unknown[0]}: unknown key (allowed: {', '.join(MAP_KEYS)})")
    out = {}
    for key, value in table.items():
        if key == "command_levels":
            if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int | float) for v in value)):
                raise PlantDataError(f"{path}: [map] command_levels must be two numbers [OFF, ON], got {value!r}")
            out[key] = tuple(float(v) for v in value)
        else:
            out[key] = _names(path, "map", key, value)
    return out


def _read_design(path: Path, table: dict) -> DesignParameters:
    unknown = sorted(set(table) - set(_DESIGN_KEYS))
    if unknown:
        raise PlantDataError(f"{path}: [design] {unknown[0]}: unknown key (allowed: {', '.join(_DESIGN_KEYS)})")
    kw = {}
    for key, value in table.items():
        if key in ("disturbance_adds_to_input", "off_level_via_disturbance"):
            if not isinstance(value, bool):
                raise PlantDataError(f"{path}: [design] {key} must be true or false, got {value!r}")
            kw[key] = value
        elif key == "continuous_A":
            kw[key] = _names(path, "design", key, value, nested=True)
        elif key == "continuous_B":
            names = _names(path, "design", key, value)
            kw[key] = (names,) if isinstance(names, str) else names
        else:
            kw[key] = _names(path, "design", key, value)
            if not isinstance(kw[key], str):
                raise PlantDataError(f"{path}: [design] {key} must name one parameter, got {value!r}")
    design = DesignParameters(**kw)
    if (design.continuous_A is None) != (design.continuous_B is None):
        raise PlantDataError(f"{path}: [design] continuous_A and continuous_B go together")
    if design.continuous_A is not None:
        n = len(design.continuous_A)
        if any(len(row) != n for row in design.continuous_A) or len(design.continuous_B) != n:
            raise PlantDataError(f"{path}: [design] continuous_A must be {n} x {n} names and continuous_B {n}")
    return design
