"""Files written completely or not at all: a temporary sibling, renamed into place on success.

It lives in ``plant_fmu``, the lowest package that writes files (the FMU build), so that
the orchestrator's recordings, tables, reports and campaign chunks use the same helper;
``controller`` writes no files.
"""

from __future__ import annotations

import errno
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = [
    "LockBusy",
    "atomic_path",
    "atomic_paths",
    "atomic_write",
    "file_sha256",
    "exclusive_lock",
    "lock_folder",
    "lock_name",
    "locked_folder",
    "new_locked_folder",
    "open_lock",
    "partial_name",
    "pid_alive",
    "remove_if_unlocked",
    "sweep_locked",
    "sweep_partials",
]


def partial_name(path: Path) -> Path:
    """A new temporary sibling of *path*, to be renamed over it: ``NAME`` inside a private
    folder ``.NAME.PID.RANDOM.partial`` (mode 0700) beside *path*.

    The folder's name cannot be guessed and it is made with ``mkdir`` (which fails on
    anything already there), and nobody else may create entries inside it, so no link
    planted in the output folder is ever followed by a writer; the file keeps its name,
    so writers that infer the format from the suffix (matplotlib, ``numpy.savez``) write
    the right thing. :func:`_discard` removes the folder.
    """
    import tempfile

    try:
        folder = tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".partial", dir=path.parent)
    except OSError as exc:  # named by the file the user asked for, not by the temporary
        why = f"cannot write in {path.parent} ({exc.strerror or exc})"
        raise OSError(exc.errno, why, str(path)) from None
    return Path(folder) / path.name


def _discard(tmp: Path) -> None:
    """Remove a temporary of :func:`partial_name` (its private folder too); never follows a link."""
    tmp.unlink(missing_ok=True)
    try:
        tmp.parent.rmdir()
    except OSError:
        pass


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
    """Remove temporary siblings of *path* left by processes that died mid-write (kill -9):
    a private folder with what it holds, or a file or link (removed, never followed)."""
    import shutil

    for stale in path.parent.glob(f".{path.name}.*.partial*"):
        pid = stale.name[len(path.name) + 2 :].split(".", 1)[0]
        if not (pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid))):
            continue
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale, ignore_errors=True)
        else:
            stale.unlink(missing_ok=True)


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes (hex), read in blocks of 1 MiB."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def lock_folder(path: str | os.PathLike, *, wait: bool) -> int | None:
    """An open descriptor of the folder holding its flock (exclusive), or None if another
    process holds it (``wait=False``). The lock lasts while the descriptor is open in this
    process or a child it forked, and ends however the process ends (SIGKILL included)."""
    import fcntl

    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def remove_if_unlocked(path: Path) -> bool | None:
    """Remove a folder whose lock (:func:`lock_folder`) is free: True if removed, False if in
    use, None if it is not one (a link, a file) or cannot be opened."""
    import shutil

    if path.is_symlink() or not path.is_dir():
        return None
    try:
        fd = lock_folder(path, wait=False)
    except OSError:
        return None
    if fd is None:
        return False
    try:
        shutil.rmtree(path, ignore_errors=True)
    finally:
        os.close(fd)
    return True


#: The name a :func:`locked_folder` has between ``mkdtemp`` and its lock: ``.new-PID-PREFIX...``.
_STAGING = ".new-"


def sweep_locked(prefix: str, folder: str | os.PathLike | None = None) -> int:
    """Remove the :func:`locked_folder` folders ``PREFIX*`` in ``folder`` (the temporary folder
    by default) that nobody holds any more (their process was killed, SIGKILL included), and
    their staging names of dead processes; returns how many were removed."""
    import shutil
    import tempfile

    where = Path(folder if folder is not None else tempfile.gettempdir())
    removed = sum(remove_if_unlocked(path) is True for path in where.glob(f"{prefix}*"))
    for stale in where.glob(f"{_STAGING}*-{prefix}*"):
        pid = stale.name[len(_STAGING) :].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)) and not stale.is_symlink():
            shutil.rmtree(stale, ignore_errors=True)
            removed += 1
    return removed


def new_locked_folder(prefix: str, folder: str | os.PathLike | None = None) -> tuple[Path, int]:
    """A new private folder ``PREFIX<random>`` in ``folder`` (the temporary folder by default)
    and the open descriptor that holds its flock: the caller removes the folder, then closes
    the descriptor. If the process is killed first, the lock ends with it and the next
    :func:`sweep_locked` of the prefix removes the folder.

    The folder holds its flock from before it has its name (it is made as
    ``.new-PID-PREFIX<random>``, locked, then renamed), so no sweep ever sees it unlocked."""
    import shutil
    import tempfile

    staging = tempfile.mkdtemp(prefix=f"{_STAGING}{os.getpid()}-{prefix}", dir=folder)
    fd = lock_folder(staging, wait=True)
    path = Path(staging).with_name(Path(staging).name.split("-", 2)[2])
    try:
        os.rename(staging, path)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        os.close(fd)
        raise
    return path, fd


@contextmanager
def locked_folder(prefix: str, folder: str | os.PathLike | None = None) -> Iterator[Path]:
    """A :func:`new_locked_folder`, removed when the block ends; stale folders of this prefix
    are swept first."""
    import shutil

    sweep_locked(prefix, folder)
    path, fd = new_locked_folder(prefix, folder)
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)
        os.close(fd)


def _check_replaceable(path: Path) -> None:
    """A target a rename can replace: absent, a file or a link (a folder cannot be), checked
    before any file of a set is replaced."""
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(21, f"{path} is a folder, not a file it can replace", str(path))


def open_lock(path: Path) -> int:
    """A lock file's descriptor, opened read-write without following a link at *path*
    (``O_NOFOLLOW``: a planted link fails with ELOOP instead of being written through)."""
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OSError(exc.errno, "a symbolic link where a lock file belongs; remove it", str(path)) from None
        raise


class LockBusy(OSError):
    """Another process holds the lock (``pid``: its id as it wrote it, or None)."""

    def __init__(self, path: Path, pid: int | None):
        super().__init__(errno.EWOULDBLOCK, "held by another process", str(path))
        self.pid = pid


def lock_name(path: Path) -> Path:
    """The lock file of the output *path*: ``.NAME.lock`` beside it."""
    return path.with_name(f".{path.name}.lock")


#: The lock files each thread of this process holds (a lock it holds is not taken twice).
_HELD = threading.local()


@contextmanager
def exclusive_lock(path: str | os.PathLike, *, wait: bool = True) -> Iterator[None]:
    """Hold an exclusive lock (flock) on the lock file *path*, and remove the file when done.

    The holder writes its process id into the file and removes the file while it still
    holds the lock; a process that opened the file before that and then gets the lock
    sees that the name no longer leads to its file, and opens the new one. So no lock file
    is left behind, and two processes never both believe they hold it. ``wait=False``
    raises :class:`LockBusy` at once when another process holds it. The lock is released
    when the process ends, however it ends (a file left by a killed holder is harmless and
    taken over). A lock this thread already holds is held again at no cost.
    """
    import fcntl

    path = Path(path)
    key = path.parent.resolve() / path.name
    held = _HELD.__dict__.setdefault("paths", set())
    if key in held:
        yield
        return
    while True:
        fd = open_lock(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            pid = _holder(fd)
            os.close(fd)
            raise LockBusy(path, pid) from None
        except BaseException:
            os.close(fd)
            raise
        try:
            current = os.stat(path, follow_symlinks=False)
        except FileNotFoundError:
            current = None
        if current is not None and os.path.samestat(os.fstat(fd), current):
            break
        os.close(fd)  # removed (or replaced) by the holder before us: take the new file
    held.add(key)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        held.discard(key)
        try:
            path.unlink()
        except OSError:
            pass
        os.close(fd)


def _holder(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode().strip()
    except (OSError, UnicodeDecodeError):
        return None
    return int(text) if text.isdigit() else None


@contextmanager
def atomic_paths(*paths: str | os.PathLike) -> Iterator[list[Path]]:
    """Temporary paths to write; on success they replace *paths* together, else none does.

    The renames happen under an exclusive lock on ``.FIRST.lock`` beside the first
    file (:func:`exclusive_lock`, removed after), so two processes writing the same set
    leave one process's set, never a mix. Stale temporaries of dead processes are swept
    first.
    """
    paths = [Path(p) for p in paths]
    for path in paths:
        path.parent.mkdir(parents=True, exist_ok=True)
        sweep_partials(path)
        _check_replaceable(path)
    tmps: list[Path] = []
    try:
        tmps.extend(partial_name(p) for p in paths)
        yield tmps
        with exclusive_lock(lock_name(paths[0])):
            for path in paths:
                _check_replaceable(path)
            for tmp, path in zip(tmps, paths, strict=True):
                os.replace(tmp, path)
    finally:
        for tmp in tmps:
            _discard(tmp)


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
    _check_replaceable(path)
    tmp = partial_name(path)
    try:
        yield tmp
        os.replace(tmp, path)  # a link at *path* is replaced, not followed
    finally:
        _discard(tmp)


def atomic_write(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write *data* (text as UTF-8, or bytes) to *path* atomically; returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data, encoding="utf-8")
    return path
