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

from onoff_cosim.controller._tail_device import device_tables, principal_axes
from onoff_cosim.controller.model import DesignModel
from onoff_cosim.controller.tails import tail_solver

from ..errors import UserError

__all__ = ["C_FLAGS", "CSRC", "CTailSolver", "build_tail_library", "principal_axes", "tail_tables"]

#: The C sources of the exported controller.
CSRC = Path(__file__).resolve().parent / "csrc"

#: The flags the exported sources compile with, warnings as errors (issue 21).
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")

#: The compile-time sizes of ``onoff_tail_work`` and its table (``onoff_tail.h``).
MAX_INPUTS, MAX_STATES, MAX_DIRS, MAX_TABLE_BITS = 64, 8, 128, 12


def tail_tables(model: DesignModel, Tu: int, table_bits: int = MAX_TABLE_BITS) -> tuple:
    """The tables of the tail from ``Tu``: the weighted input columns G (one row per input),
    the bound directions, the zonotope supports lo, hi of inputs l.. along each, and the
    subset sums of the last ``table_bits`` inputs sorted by their first coordinate, the
    bounding boxes of their blocks and their codes (:func:`onoff_cosim.controller._tail_device.device_tables`,
    which the online controller's node-budget solve reads too)."""
    return device_tables(tail_solver(model).columns(Tu), table_bits)


def compiler() -> str:
    """The C compiler the export's checks use (gcc, else cc); a :class:`UserError` if none."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise UserError("no C compiler (gcc or cc) on PATH: install one to build the exported controller")
    return cc


def run_tool(command: list[str], what: str) -> str:
    """Run a compiler or binutils command; its stdout, or a :class:`UserError` with its output."""
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        raise UserError(f"{what} failed:\n{(proc.stdout + proc.stderr).strip()[-3000:]}")
    return proc.stdout


def build_tail_library(out_dir: str | Path, table_bits: int = MAX_TABLE_BITS) -> Path:
    """``libonoff_tail.so`` in ``out_dir``, compiled from the exported sources with
    :data:`C_FLAGS` (and ``-shared -fPIC``), its table of at most ``table_bits`` inputs (a
    device keeps it small; the host can afford numba's 20); a compiler's refusal is a
    :class:`UserError`."""
    out = Path(out_dir) / f"libonoff_tail{table_bits}.so"
    config = Path(out_dir) / "standalone"  # the solver alone: its own onoff_config.h, in double
    config.mkdir(exist_ok=True)
    (config / "onoff_config.h").write_text(STANDALONE_CONFIG, encoding="utf-8")
    command = [compiler(), *C_FLAGS, "-I", str(config), f"-DONOFF_TAIL_MAX_TABLE_BITS={int(table_bits)}"]
    command += ["-shared", "-fPIC", "-o", str(out)]
    command.append(str(CSRC / "onoff_tail.c"))
    run_tool(command, "compiling the exported tail solver")
    return out


#: ``onoff_config.h`` of the tail solver built alone (:func:`build_tail_library`): double
#: precision, the maxima of :data:`MAX_INPUTS` etc. (``onoff_tail.h``'s defaults).
STANDALONE_CONFIG = """#ifndef ONOFF_CONFIG_H
#define ONOFF_CONFIG_H
#include <float.h>
typedef double onoff_real;
#define ONOFF_R(x) x
#define ONOFF_REAL_MAX DBL_MAX
#endif
"""


class _Work(ctypes.Structure):
    _fields_ = [
        ("resid", ctypes.c_double * (MAX_STATES * (MAX_INPUTS + 1))),
        ("bound", ctypes.c_double * (2 * MAX_INPUTS)),
        ("tried", ctypes.c_ubyte * (MAX_INPUTS + 1)),
        ("first", ctypes.c_ubyte * MAX_INPUTS),
        ("bits", ctypes.c_ubyte * MAX_INPUTS),
        ("nodes", ctypes.c_ulong),
        ("budget_hit", ctypes.c_int),
        ("lower", ctypes.c_double),
    ]


class CTailSolver:
    """The C tail solver of a compiled library, called on a model's tables (checks, bench)."""

    def __init__(self, library: str | Path, model: DesignModel, table_bits: int = MAX_TABLE_BITS):
        self.model, self._lib, self.table_bits = model, ctypes.CDLL(str(library)), table_bits
        self._lib.onoff_tail_solve.restype = ctypes.c_double
        self._calls: dict[int, tuple] = {}
        self._work = _Work()

    def solve(self, xhat, Tu: int) -> tuple[np.ndarray, float, int]:
        """The optimal tail from ``Tu`` for the estimate, its cost, and the nodes visited."""
        return self.solve_target(tail_solver(self.model).target(np.asarray(xhat, dtype=float), Tu), Tu)

    def solve_target(self, r, Tu: int) -> tuple[np.ndarray, float, int]:
        """As :meth:`solve`, for the weighted target r of the estimate (what a bench times);
        the search starts from the all-OFF tail, with no node budget."""
        call = self._calls.get(Tu) or self._prepare(Tu)
        target, bits, Q, args, _ = call
        target[:] = Q @ np.asarray(r, dtype=float)  # the target in the tables' rotated axes
        bits[:] = 0
        cost = self._lib.onoff_tail_solve(*args)
        if cost < 0:
            raise UserError(f"the tail from {Tu} ({len(bits)} inputs) exceeds the C solver's compile-time sizes")
        return bits.astype(np.int8), float(cost), int(self._work.nodes)

    def _prepare(self, Tu: int) -> tuple:
        """The tables of ``Tu`` and the call's arguments, made once (ctypes' own cost is then
        a few microseconds a solve)."""
        tables = tail_tables(self.model, Tu, self.table_bits)
        G, dirs, lo, hi, m, sums, bmin, bmax, codes, Q = tables
        target, bits = np.zeros(G.shape[1]), np.zeros(G.shape[0], dtype=np.uint8)
        ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        arrays = (G, target, dirs, lo, hi)
        args = (G.shape[0], G.shape[1], dirs.shape[0], *map(ptr, arrays), m, *map(ptr, (sums, bmin, bmax, codes)))
        # the tables ride along: the pointers in args point into them
        budget = ctypes.c_ulong(0)
        self._calls[Tu] = (target, bits, Q, (*args, budget, ctypes.byref(self._work), ptr(bits)), tables)
        return self._calls[Tu]
