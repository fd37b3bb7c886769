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

__all__ = ["atomic_path", "atomic_paths", "atomic_write", "partial_name", "pid_alive", "sweep_partials"]


def partial_name(path: Path) -> Path:
    """The temporary sibling of *path*: hidden, tagged with the process id, same suffix.

    ``.NAME.PID.partial.SUFFIX``: hidden, so globs for finished files skip it; with the
    suffix kept, so writers that infer the format from it (matplotlib, ``numpy.savez``)
    write the right thing.
    """
    return path.with_name(f".{path.name}.{os.getpid()}.partial{path.suffix}")


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists (one we may not signal counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_partials(path: Path) -> None:
    """Remove temporary siblings of *path* left by processes that died mid-write (kill -9)."""
    for stale in path.parent.glob(f".{path.name}.*.partial*"):
        pid = stale.name[len(path.name) + 2 :].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)):
            stale.unlink(missing_ok=True)


@contextmanager
def atomic_paths(*paths: str | os.PathLike) -> Iterator[list[Path]]:
    """Temporary paths to write; on success they replace *paths* together, else none does.

    The renames happen under an exclusive lock on ``.FIRST.lock`` beside the first
    file, so two processes writing the same set leave one process's set, never a mix.
    Stale temporaries of dead processes are swept first.
    """
    import fcntl

    paths = [Path(p) for p in paths]
    for path in paths:
        path.parent.mkdir(parents=True, exist_ok=True)
        sweep_partials(path)
    tmps = [partial_name(p) for p in paths]
    try:
        yield tmps
        lock = os.open(paths[0].with_name(f".{paths[0].name}.lock"), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
            for tmp, path in zip(tmps, paths, strict=True):
                os.replace(tmp, path)
        finally:
            os.close(lock)
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces *path* in one rename.

    If the block raises, the temporary file is removed and *path* is left as it was,
    so a reader never sees a half-written file under the final name. The folder is
    created if needed, and temporaries that dead processes left beside *path* are removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_partials(path)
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
