"""Lookup tables of stored update sequences (Section V-B4) as files: JSON for runs, a C header for devices.

The JSON carries ``digest``, the SHA-256 of the rest of its data (keys sorted), so a table
edited after ``onoff-cosim lut`` wrote it is refused naming the file; its fields are then
checked by the table's own ``from_json`` and, against the plan it is used with, by its
``check_fits``."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from onoff_cosim.controller.lut import LookupTable, PlanLookupTable
from onoff_cosim.controller.model import ModelError
from onoff_cosim.plant_fmu import atomic_write

from ..errors import UserError
from ..jsonout import dumps
from .limits import read_bounded

__all__ = ["read_lookup_table", "table_digest", "write_lookup_table"]


def table_digest(data: dict) -> str:
    """The SHA-256 of a table file's data without its digest (its JSON, keys sorted)."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, allow_nan=False).encode()).hexdigest()


def write_lookup_table(lut: LookupTable | PlanLookupTable, path: str | Path, model=None) -> tuple[Path, Path]:
    """Write the table to *path* (JSON) and its C header beside it (``.h``), each atomically
    (a plan's tables carry the design model's arrays in the header: ``model``)."""
    path = Path(path)
    header = path.with_suffix(".h")
    text = lut.to_c_header(model) if isinstance(lut, PlanLookupTable) else lut.to_c_header()
    data = json.loads(dumps(lut.to_json()))
    atomic_write(path, json.dumps({**data, "digest": table_digest(data)}, indent=1, allow_nan=False) + "\n")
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
    if not isinstance(data, dict):
        raise UserError(f"--lut {path}: not a lookup table (a JSON object written by onoff-cosim lut)")
    digest = data.pop("digest", None)
    if digest is None:
        raise UserError(
            f"--lut {path}: the table has no digest (an earlier onoff-cosim's?): build it again with onoff-cosim lut"
        )
    if digest != table_digest(data):
        raise UserError(
            f"--lut {path}: the table was changed after onoff-cosim lut wrote it (its digest does not match); "
            "build it again with onoff-cosim lut"
        )
    try:
        if data.get("kind") == "plan":
            return PlanLookupTable.from_json(data)
        return LookupTable.from_json(data)
    except ModelError as exc:
        raise UserError(f"--lut {path}: {exc}") from None
