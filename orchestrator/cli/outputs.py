"""The files a command writes, checked before it computes anything: never one of its own
inputs (the same file by its name, a link or a hard link), and never an existing file of
another kind than the command writes there (a command replaces only files of its own)."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

from ..errors import UserError

__all__ = ["KINDS", "check_output", "command_inputs"]

#: What each kind of output looks like in its first bytes: a plan file, a lookup table and
#: its C header (as :mod:`..config.planfile` and :mod:`..config.lutfile` write them), a
#: Rerun recording, a Parquet table and an FMU (a zip archive).
KINDS = {
    "a plan file": re.compile(rb'\A\s*\{[^{}]*"kind":\s*"onoff-cosim plan"'),
    "a lookup table": re.compile(rb'\A\s*\{\s*("kind":\s*"plan",\s*)?"fingerprint":'),
    "a lookup table's C header": re.compile(rb"\A/\* Lookup tables? of stored ON-OFF update sequences"),
    "a Rerun recording": re.compile(rb"\ARRF[0-9]"),
    "a Parquet table": re.compile(rb"\APAR1"),
    "an FMU": re.compile(rb"\APK\x03\x04"),
}


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)  # links and hard links: the same file
    except OSError:  # one of them does not exist (yet): the same name once resolved
        return a.resolve() == b.resolve()


def command_inputs(args, scenario=None) -> list[tuple[str, Path]]:
    """What a command reads from files: the scenario and the files it extends, the plant
    FMU (a .fmu file), ``--plan``, ``--lut`` and ``--controller``; each with what it is."""
    found: list[tuple[str, Path]] = []
    if scenario is not None:
        found += [("the scenario", f) for f in scenario.files]
        fmu = scenario.plant.fmu
        if not fmu.startswith("builtin:"):
            path = Path(fmu).expanduser()
            found.append(("the plant FMU", path if path.is_absolute() else scenario.plant.base_dir / path))
    for flag in ("plan", "lut", "controller"):
        value = getattr(args, flag, None)
        if value:
            found.append((f"the --{flag} file", Path(value)))
    return found


def check_output(path: str | os.PathLike, flag: str, inputs: Iterable[tuple[str, Path]], kind: str) -> None:
    """Refuse ``path`` (the output of ``flag``) when it is one of ``inputs`` (also through a
    link) or an existing, non-empty file that is not ``kind`` (:data:`KINDS`), naming both. A
    link to another file is not refused: the write replaces the link and leaves its target."""
    path = Path(path)
    for what, source in inputs:
        if _same(path, source):
            raise UserError(f"{flag} {path}: that is {what} ({source}), which this command reads; name another file")
    if path.is_file() and not path.is_symlink() and path.stat().st_size > 0:  # a link is replaced, not followed
        with open(path, "rb") as f:
            head = f.read(4096)
        if not KINDS[kind].match(head):
            raise UserError(
                f"{flag} {path}: an existing file that is not {kind}; it would be replaced, so remove it "
                "yourself or name another file"
            )
