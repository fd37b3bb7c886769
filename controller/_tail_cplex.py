"""Binary tails as a MIQP in CPLEX, the solver the paper used (optional ``method="cplex"``)."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["CplexTail", "available"]


def available() -> bool:
    try:
        import cplex  # noqa: F401
    except ImportError:
        return False
    return True


class CplexTail:
    """min_b b'(G G')b - 2 (G r)' b + r'r over b in {0,1}^n, one model per tail length."""

    def __init__(self, G: np.ndarray, *, time_limit: float = 10.0):
        try:
            import cplex
        except ImportError as exc:
            raise ImportError(
                "method='cplex' needs the optional cplex package: pip install 'onoff-cosim[cplex]'"
            ) from exc
        self._cplex = cplex
        self.G = np.asarray(G, dtype=float)
        self.n = self.G.shape[0]
        self.time_limit = float(time_limit)
        H = self.G @ self.G.T
        prob = cplex.Cplex()
        for stream in (prob.set_log_stream, prob.set_results_stream, prob.set_warning_stream, prob.set_error_stream):
            stream(None)
        prob.parameters.threads.set(1)
        prob.parameters.timelimit.set(self.time_limit)
        prob.parameters.mip.tolerances.mipgap.set(0.0)
        prob.parameters.mip.tolerances.absmipgap.set(0.0)
        prob.objective.set_sense(prob.objective.sense.minimize)
        names = [f"b{i}" for i in range(self.n)]
        prob.variables.add(
            obj=[0.0] * self.n,
            lb=[0.0] * self.n,
            ub=[1.0] * self.n,
            types=[prob.variables.type.binary] * self.n,
            names=names,
        )
        # CPLEX's quadratic objective is 1/2 b'Qb, so pass Q = 2 H.
        prob.objective.set_quadratic([[list(range(self.n)), list(2.0 * H[i])] for i in range(self.n)])
        self.prob = prob

    def solve(self, r: np.ndarray):
        """Returns (bits or None, cost, proven_optimal, status, seconds)."""
        r = np.asarray(r, dtype=float)
        lin = -2.0 * (self.G @ r)
        self.prob.objective.set_linear(list(enumerate(lin.tolist())))
        self.prob.objective.set_offset(float(r @ r))
        t0 = time.perf_counter()
        self.prob.solve()
        elapsed = time.perf_counter() - t0
        sol = self.prob.solution
        status = sol.get_status_string()
        try:
            x = np.asarray(sol.get_values(), dtype=float)
        except self._cplex.exceptions.CplexError:
            return None, np.inf, False, status, elapsed
        bits = np.rint(x).astype(np.int8)
        cost = float(np.sum((self.G.T @ bits - r) ** 2))
        proven = sol.get_status() == sol.status.MIP_optimal
        return bits, cost, proven, status, elapsed
