"""Binary tails with Bonmin through CasADi (the ``method="bonmin"`` backend)."""

from __future__ import annotations

import contextlib
import os
import sys
import time

import numpy as np

__all__ = ["BonminTail"]


@contextlib.contextmanager
def silenced_stdout():
    """Send file descriptor 1 to /dev/null while Bonmin runs.

    Bonmin's ``NLP0012I``/``NLP0014I`` lines and Ipopt's banner are written by C++
    straight to the process's stdout and ignore the log-level options, so they
    are silenced at the descriptor level; Python's own stdout is flushed first.
    """
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        fd = 1
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


class BonminTail:
    """A Bonmin MIQP for one tail length: min_b ||G' b - r||^2, b binary, r a parameter.

    Built once (named ``ca.Function`` with inputs x0, p, lbx, ubx) and reused for
    every target of that length.
    """

    def __init__(self, G: np.ndarray, *, time_limit: float = 10.0):
        import casadi as ca

        n, d = G.shape
        b = ca.SX.sym("b", n)  # the decision vector: one binary per input of the tail
        discrete = [True] * n  # Bonmin's integrality flags, next to it
        r = ca.SX.sym("r", d)  # the weighted target, a parameter
        err = ca.mtimes(ca.DM(G).T, b) - r
        self.n = n
        self.time_limit = float(time_limit)
        opts = {
            "discrete": discrete,
            "print_time": False,
            "bonmin": {
                "time_limit": self.time_limit,
                "bb_log_level": 0,
                "nlp_log_level": 0,
                "fp_log_level": 0,
                "lp_log_level": 0,
                "milp_log_level": 0,
                "oa_log_level": 0,
            },
        }
        with silenced_stdout():
            self.solver = ca.nlpsol("binary_tail", "bonmin", {"x": b, "p": r, "f": ca.dot(err, err)}, opts)

    def solve(self, r: np.ndarray):
        """Returns (bits or None, cost, proven_optimal, status, seconds)."""
        t0 = time.perf_counter()
        with silenced_stdout():
            sol = self.solver(x0=np.full(self.n, 0.5), p=np.asarray(r, dtype=float), lbx=0.0, ubx=1.0)
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        x = np.asarray(sol["x"], dtype=float).ravel()
        bits = np.rint(x).astype(np.int8)
        feasible = bool(np.all(np.abs(x - bits) < 1e-6)) and float(sol["f"]) < 1e49
        proven = status == "SUCCESS" and bool(stats.get("success", False))
        return (bits if feasible else None), float(sol["f"]), proven and feasible, status, elapsed
