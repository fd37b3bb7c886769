"""Lookup tables of stored update sequences (Section V-B4) as files: JSON for runs, a C header for devices."""

from __future__ import annotations

import json
from pathlib import Path

from onoff_cosim.controller.lut import LookupTable, PlanLookupTable
from onoff_cosim.controller.model import ModelError
from onoff_cosim.plant_fmu import atomic_write

from ..errors import UserError
from ..jsonout import dumps
from .limits import read_bounded

__all__ = ["read_lookup_table", "write_lookup_table"]


def write_lookup_table(lut: LookupTable | PlanLookupTable, path: str | Path, model=None) -> tuple[Path, Path]:
    """Write the table to *path* (JSON) and its C header beside it (``.h``), each atomically
    (a plan's tables carry the design model's arrays in the header: ``model``)."""
    path = Path(path)
    header = path.with_suffix(".h")
    text = lut.to_c_header(model) if isinstance(lut, PlanLookupTable) else lut.to_c_header()
    atomic_write(path, dumps(lut.to_json(), indent=1))
    atomic_write(header, text)
    return path, header


def read_lookup_table(path: str | Path) -> LookupTable:
    """A table written by :func:`write_lookup_table`; errors name the file (``--lut``)."""
    try:
        data = json.loads(read_bounded(path, "--lut"))
    except OSError as exc:
        raise UserError(f"--lut {path}: cannot read the file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        why = f"{exc.reason} at byte {exc.start}"
        raise UserError(f"--lut {path}: not UTF-8 text, as a table file is ({why})") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"--lut {path}: not JSON ({exc})") from None
    except RecursionError:
        raise UserError(f"--lut {path}: not a lookup table (arrays nested too deeply to read)") from None
    try:
        if isinstance(data, dict) and data.get("kind") == "plan":
            return PlanLookupTable.from_json(data)
        return LookupTable.from_json(data)
    except ModelError as exc:
        raise UserError(f"--lut {path}: {exc}") from None
