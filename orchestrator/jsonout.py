"""The one JSON encoder of the orchestrator: ``--json`` outputs and every JSON file it writes."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

__all__ = ["dumps", "plain"]


def plain(obj):
    """*obj* as plain JSON values: numpy scalars and arrays as numbers and lists, paths as
    strings, tuples as lists, NaN and infinity as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return plain(dataclasses.asdict(obj))
    if obj is None or isinstance(obj, str | int):
        return obj
    raise TypeError(f"cannot write a {type(obj).__name__} as JSON")


def dumps(obj, *, indent: int | None = None) -> str:
    """Strict JSON text of *obj* (see :func:`plain`)."""
    return json.dumps(plain(obj), indent=indent, allow_nan=False)
