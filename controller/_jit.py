"""numba's compiled kernels, cached in the user's cache folder and never in the install tree.

numba caches a ``cache=True`` function beside its source file by default, which here is
``site-packages/onoff_cosim/controller/__pycache__``: a later ``pip install -e .`` removes
the package but not those files, and the leftover folder then shadows the editable
package as a namespace package. :func:`njit` puts the cache in :func:`cache_folder`
instead (``$ONOFF_COSIM_CACHE/numba``, else ``~/.cache/onoff-cosim/numba``; a
``NUMBA_CACHE_DIR`` the user set wins). Where that folder cannot be written the kernels
are compiled in every process and cached nowhere, rather than in the install tree.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numba as nb
from numba.core import config

__all__ = ["cache_folder", "njit"]


def cache_folder() -> Path:
    """Where the compiled kernels are kept: the same root as the built FMUs
    (:func:`onoff_cosim.plant_fmu.build.cache_dir`, which this package may not import), then ``numba``."""
    env = os.environ.get("ONOFF_COSIM_CACHE")
    if env:
        root = Path(env).expanduser()
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg) if xdg else Path.home() / ".cache") / "onoff-cosim"
    return root / "numba"


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


_FOLDER = config.CACHE_DIR or str(cache_folder())
_CACHE = _writable(Path(_FOLDER))


def njit(**options):
    """``numba.njit(cache=True, **options)`` with the cache in :func:`cache_folder`.

    numba fixes a function's cache folder when it is decorated, from ``numba.config.CACHE_DIR``;
    that setting is ours only for the decoration, so other numba users in the process keep theirs.
    """

    def decorate(function):
        if not _CACHE:
            return nb.njit(cache=False, **options)(function)
        saved, config.CACHE_DIR = config.CACHE_DIR, _FOLDER
        try:
            return nb.njit(cache=True, **options)(function)
        finally:
            config.CACHE_DIR = saved

    return decorate
