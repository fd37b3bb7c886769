"""Files written completely or not at all: a temporary sibling, renamed into place on success.

It lives in ``plant_fmu``, the lowest package that writes files (the FMU build), so that
the orchestrator's recordings, tables, reports and campaign chunks use the same helper;
``controller`` writes no files.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "atomic_write", "partial_name"]


def partial_name(path: Path) -> Path:
    """The temporary sibling of *path*: hidden, tagged with the process id, same suffix.

    ``.NAME.PID.partial.SUFFIX``: hidden, so globs for finished files skip it; with the
    suffix kept, so writers that infer the format from it (matplotlib, ``numpy.savez``)
    write the right thing.
    """
    return path.with_name(f".{path.name}.{os.getpid()}.partial{path.suffix}")


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces *path* in one rename.

    If the block raises, the temporary file is removed and *path* is left as it was,
    so a reader never sees a half-written file under the final name. The folder is
    created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = partial_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write *data* (text as UTF-8, or bytes) to *path* atomically; returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data, encoding="utf-8")
    return path
