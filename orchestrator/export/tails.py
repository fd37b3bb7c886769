"""The exported controller's tail solver in C (``csrc/onoff_tail.c``, eq. 7): where its
sources are, the tables it takes (computed here from the controller's own
:class:`~onoff_cosim.controller.tails.TailSolver`, so that C and Python solve the same
problem), and a shared library of it for checks and benchmarks on this machine."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np

from onoff_cosim.controller import _tail_exact
from onoff_cosim.controller.model import DesignModel
from onoff_cosim.controller.tails import tail_solver

from ..errors import UserError

__all__ = ["C_FLAGS", "CSRC", "CTailSolver", "build_tail_library", "tail_tables"]

#: The C sources of the exported controller.
CSRC = Path(__file__).resolve().parent / "csrc"

#: The flags the exported sources compile with, warnings as errors (issue 21).
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")

#: The compile-time sizes of ``onoff_tail_work`` (``onoff_tail.h``).
MAX_INPUTS, MAX_STATES, MAX_DIRS = 64, 8, 128


def tail_tables(model: DesignModel, Tu: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The tables of the tail from ``Tu``: the weighted input columns G (one row per input),
    the bound directions and the zonotope supports lo, hi of inputs l.. along each."""
    G = np.ascontiguousarray(tail_solver(model).columns(Tu), dtype=float)
    dirs = np.ascontiguousarray(_tail_exact.bound_directions(G), dtype=float)
    lo, hi = _tail_exact.zonotope_bounds(G, dirs)
    return G, dirs, np.ascontiguousarray(lo), np.ascontiguousarray(hi)


def build_tail_library(out_dir: str | Path) -> Path:
    """``libonoff_tail.so`` in ``out_dir``, compiled from the exported sources with
    :data:`C_FLAGS` (and ``-shared -fPIC``); a compiler's refusal is a :class:`UserError`."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise UserError("no C compiler (gcc or cc) on PATH: install one to build the exported controller")
    out = Path(out_dir) / "libonoff_tail.so"
    command = [cc, *C_FLAGS, "-shared", "-fPIC", "-o", str(out), str(CSRC / "onoff_tail.c")]
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        raise UserError(f"the exported tail solver did not compile:\n{proc.stderr.strip()}")
    return out


class _Work(ctypes.Structure):
    _fields_ = [
        ("resid", ctypes.c_double * (MAX_STATES * (MAX_INPUTS + 1))),
        ("bound", ctypes.c_double * (2 * MAX_INPUTS)),
        ("tried", ctypes.c_ubyte * (MAX_INPUTS + 1)),
        ("first", ctypes.c_ubyte * MAX_INPUTS),
        ("bits", ctypes.c_ubyte * MAX_INPUTS),
        ("nodes", ctypes.c_ulong),
    ]


class CTailSolver:
    """The C tail solver of a compiled library, called on a model's tables (checks, bench)."""

    def __init__(self, library: str | Path, model: DesignModel):
        self.model, self._lib = model, ctypes.CDLL(str(library))
        self._lib.onoff_tail_solve.restype = ctypes.c_double
        self._tables: dict[int, tuple] = {}
        self._work = _Work()

    def solve(self, xhat, Tu: int) -> tuple[np.ndarray, float, int]:
        """The optimal tail from ``Tu`` for the estimate, its cost, and the nodes visited."""
        if Tu not in self._tables:
            self._tables[Tu] = tail_tables(self.model, Tu)
        G, dirs, lo, hi = self._tables[Tu]
        r = np.ascontiguousarray(tail_solver(self.model).target(np.asarray(xhat, dtype=float), Tu), dtype=float)
        bits = np.zeros(G.shape[0], dtype=np.uint8)
        ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        cost = self._lib.onoff_tail_solve(
            G.shape[0],
            G.shape[1],
            dirs.shape[0],
            ptr(G),
            ptr(r),
            ptr(dirs),
            ptr(lo),
            ptr(hi),
            ctypes.byref(self._work),
            ptr(bits),
        )
        if cost < 0:
            raise UserError(f"the tail from {Tu} ({G.shape[0]} inputs, {G.shape[1]} states) exceeds the C sizes")
        return bits.astype(np.int8), float(cost), int(self._work.nodes)
