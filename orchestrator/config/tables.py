"""Reading one TOML table into a frozen dataclass: its keys are the dataclass's fields.

A table's allowed keys, their types and their defaults are the fields of the dataclass it
becomes, written once there; the dataclass checks its own values (raising a
:class:`FieldError` or :class:`~onoff_cosim.controller.model.ModelError` that names the
field), and :func:`read_table` turns every problem into a :class:`ScenarioError` naming
the file, the table and the key.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path

import numpy as np

from onoff_cosim.controller.model import ModelError

__all__ = ["FieldError", "ScenarioError", "Table", "read_table", "table_keys"]


class ScenarioError(ValueError):
    """A scenario file is missing, unreadable or wrong; the message names file, table and key."""

    def __init__(self, source: str | Path, message: str, *, table: str | None = None, key: str | None = None):
        where = str(source)
        if table:
            where += f": [{table}]"
            if key:
                where += f" {key}"
        super().__init__(f"{where}: {message}")
        self.source, self.table, self.key, self.message = str(source), table, key, message

    def __reduce__(self):  # pickled across a campaign's process pool with its own arguments
        return _scenario_error, (self.source, self.message, self.table, self.key)


class FieldError(ValueError):
    """A configuration dataclass refuses the value of one of its fields."""

    def __init__(self, field_name: str, message: str):
        super().__init__(f"{field_name}: {message}")
        self.field, self.message = field_name, message

    def __reduce__(self):
        return type(self), (self.field, self.message)


def _scenario_error(source, message, table, key) -> ScenarioError:
    return ScenarioError(source, message, table=table, key=key)


def message_of(exc: Exception) -> str:
    """An error's message without the ``field: `` prefix of FieldError and ModelError."""
    text = str(exc)
    return text.split(": ", 1)[1] if getattr(exc, "field", None) and ": " in text else text


class Table:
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

    def error(self, key: str | None, message: str) -> ScenarioError:
        return ScenarioError(self.source, message, table=self.name, key=key)

    def get(self, key: str, default=..., *, kind=None):
        """The value of ``key`` as ``kind`` (float, int, str, ``"names"``, or None: as written)."""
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

    def matrix(self, key: str, default=...):
        """A number or (nested) list of numbers: no strings or Booleans, every entry finite."""
        value = self.get(key, default)
        if value is None:
            return None
        bad = [x for x in _leaves(value) if isinstance(x, bool) or not isinstance(x, int | float)]
        if bad:
            raise self.error(key, f"must be a number or a (nested) list of numbers, got {bad[0]!r} in {value!r}")
        if not all(math.isfinite(x) for x in _leaves(value)):
            raise self.error(key, f"must be finite, got {value!r}")
        try:
            return np.array(value, dtype=float)
        except ValueError:
            raise self.error(key, f"must be a rectangular (nested) list, got {value!r}") from None

    def check_unknown(self, allowed) -> None:
        unknown = sorted(set(self.data) - set(allowed))
        if unknown:
            raise self.error(unknown[0], f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _leaves(value):
    return [x for item in value for x in _leaves(item)] if isinstance(value, list) else [value]


def table_keys(cls) -> tuple[str, ...]:
    """The TOML keys of a configuration dataclass: its fields, but those marked ``toml=False``."""
    return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("toml", True))


def _kind(hint):
    """How a field's type is read from TOML: float, int, str, "names" (tuple of str) or None."""
    options = [a for a in typing.get_args(hint) if a is not type(None)] if isinstance(hint, types.UnionType) else [hint]
    for option in options:
        if option in (float, int, str):
            return option
        if typing.get_origin(option) is tuple and typing.get_args(option)[:1] == (str,):
            return "names"
    return None


def read_table(table: Table, cls, *, read: dict | None = None, also: tuple[str, ...] = (), **given):
    """An instance of the dataclass ``cls`` from ``table``: every key checked against its
    fields (and ``also``, sub-tables read elsewhere), each value read as its field's type
    (``read[key](table)`` instead where given), missing keys at the field's default,
    ``given`` values (not from the table) passed through. Any refusal names the key."""
    keys = [k for k in table_keys(cls) if k not in given]
    table.check_unknown(set(keys) | set(also))
    hints = typing.get_type_hints(cls)
    values = {}
    for key in keys:
        if key in table.data:
            values[key] = read[key](table) if read and key in read else table.get(key, kind=_kind(hints[key]))
    try:
        return cls(**values, **given)
    except (FieldError, ModelError) as exc:
        key = exc.field if exc.field in table_keys(cls) else None
        raise table.error(key, message_of(exc)) from None
