"""Compiled branch and bound for the measurement times of eq. (18), with a certificate.

The reduced objective of a set of times T is trace(W P_N) after the intermittent filter
(eqs. 16, 21). The search fixes times from the *last* one backwards. For a partial set
S = {s_1 < ... < s_j} with r times still to place before s_1, a lower bound is the cost
of S applied to the covariance P_all(s_1) reached by measuring at *every* allowed step
before s_1: the filter's Riccati map is monotone (a smaller prior covariance gives a
smaller posterior, and propagation keeps the order), so no r measurements before s_1
can leave a covariance below P_all(s_1), and the map from the covariance at s_1 to
trace(W P_N) through S is monotone too. A complete set is evaluated exactly from the
covariance with no earlier measurement. Children are sorted by their bounds, so a level
stops at the first child that cannot beat the incumbent.

Between measurements the covariance moves by P -> A^d P A'^d + S_d with the tables
A^d and S_d = sum_{i<d} A^i Bw Q Bw' A'^i, so evaluating a set costs O(a) small matrix
products, not O(N).
"""

from __future__ import annotations

import ctypes

import numpy as np

from ._jit import njit
from .kalman import corrected_covariance, gain
from .model import ModelError

__all__ = ["ScheduleSearch"]

#: The largest state and output counts of the C search (``csrc/schedule_bb.c``).
C_MAX = 16


def _c_search():
    """The C search of the extension module built at install time, or None (a checkout
    used without installing it): the numba kernel below is the same search."""
    try:
        from . import _cschedule
    except ImportError:
        return None
    fn = ctypes.CDLL(_cschedule.__file__).onoff_schedule_search
    fn.restype = ctypes.c_int
    i64, f64 = ctypes.c_int64, ctypes.c_double
    ptr = ctypes.c_void_p
    fn.argtypes = [i64, ptr, ptr, ptr, i64, i64, i64, ptr, ptr, ptr, ptr, ptr, f64, i64]
    fn.argtypes += [ptr] * 8 + [ptr, i64, ptr, ptr, ptr]
    return fn


_C_SEARCH = _c_search()


@njit()
def _mm(X, Y):
    """X @ Y for small matrices, in loops (numba's BLAS-backed ``@`` costs seconds to compile)."""
    out = np.zeros((X.shape[0], Y.shape[1]))
    for r in range(X.shape[0]):
        for k in range(X.shape[1]):
            x = X[r, k]
            for c in range(Y.shape[1]):
                out[r, c] += x * Y[k, c]
    return out


@njit()
def _inv(S):
    """The inverse of a small symmetric positive definite S, by Gauss-Jordan elimination with
    partial pivoting (in loops, for the same reason as :func:`_mm`)."""
    m = S.shape[0]
    M = S.copy()
    out = np.eye(m)
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(M[r, col]) > abs(M[piv, col]):
                piv = r
        for c in range(m):
            M[col, c], M[piv, c] = M[piv, c], M[col, c]
            out[col, c], out[piv, c] = out[piv, c], out[col, c]
        d = M[col, col]
        for c in range(m):
            M[col, c] /= d
            out[col, c] /= d
        for r in range(m):
            if r != col:
                f = M[r, col]
                for c in range(m):
                    M[r, c] -= f * M[col, c]
                    out[r, c] -= f * out[col, c]
    return out


@njit()
def _measure(P, C, R):
    """The measurement update P - P C' (C P C' + R)^-1 C P, symmetrised."""
    PCt = _mm(P, C.T)
    S = _mm(C, PCt) + R
    K = _mm(PCt, _inv(S))
    out = P - _mm(K, _mm(C, P))
    return 0.5 * (out + out.T)


@njit()
def _through(P, times, start, stop, N, Apow, Spow, C, R, W):
    """trace(W P_N) from the prior P at times[start], measuring at times[start:stop] (ascending)."""
    for j in range(start, stop):
        P = _measure(P, C, R)
        nxt = times[j + 1] if j + 1 < stop else N
        d = nxt - times[j]
        P = _mm(_mm(Apow[d], P), Apow[d].T) + Spow[d]
    return np.sum(W * P.T)


@njit()
def _children(level, chosen, a, allowed, Pall, Pnone, N, Apow, Spow, C, R, W, cand, cbound):
    """The candidate times of ``level`` (before the earliest chosen time) with their bounds,
    sorted; returns how many. ``chosen[level-1]`` is the earliest time fixed so far."""
    upper = chosen[level - 1] if level > 0 else N
    need = a - level - 1  # times still to place before this one
    times = np.empty(a, dtype=np.int64)
    for j in range(level):
        times[a - 1 - j] = chosen[j]
    count = 0
    placed = 0
    for t in range(upper):
        if not allowed[t]:
            continue
        if placed >= need:  # enough allowed steps before t for the rest
            times[a - 1 - level] = t
            P = Pnone[t] if need == 0 else Pall[t]
            cand[level, count] = t
            cbound[level, count] = _through(P, times, a - 1 - level, a, N, Apow, Spow, C, R, W)
            count += 1
        placed += 1
    for j in range(1, count):  # insertion sort by bound, stable (numba's argsort and fancy
        b, t = cbound[level, j], cand[level, j]  # indexing cost seconds to compile)
        m = j - 1
        while m >= 0 and cbound[level, m] > b:
            cbound[level, m + 1], cand[level, m + 1] = cbound[level, m], cand[level, m]
            m -= 1
        cbound[level, m + 1], cand[level, m + 1] = b, t
    return count


@njit()
def _search(a, allowed, Pall, Pnone, N, Apow, Spow, C, R, W, gap, budget, cand, cbound, ncand, ptr, chosen, best_times,
            f, i, out_sets, out_cost, out_n):  # fmt: skip
    """Resumable depth-first search; ``f = [best, gap_lb]``, ``i = [level, nodes, started]``.
    Returns True once the tree is exhausted (``level`` back above the root).

    With ``out_sets`` of at least one row the search *collects* instead: every complete set
    whose cost is below the fixed threshold ``f[0]`` goes into ``out_sets``/``out_cost``
    (``out_n[0]`` counts them all, also past the arrays' size) and the threshold stays."""
    collect = out_sets.shape[0] > 0
    best, gap_lb = f[0], f[1]
    level, nodes = i[0], i[1]
    if i[2] == 0:
        # level is 0 here; passed as the variable, not the literal 0, which numba would compile
        # _children a second time for
        ncand[0] = _children(level, chosen, a, allowed, Pall, Pnone, N, Apow, Spow, C, R, W, cand, cbound)
        ptr[0] = 0
        i[2] = 1
    done = False
    for _ in range(budget):
        if ptr[level] >= ncand[level] or cbound[level, ptr[level]] >= best - gap:
            if ptr[level] < ncand[level] and cbound[level, ptr[level]] < best:
                gap_lb = min(gap_lb, cbound[level, ptr[level]])  # cut by the gap, not by the incumbent
            if level == 0:
                done = True
                break
            level -= 1
            continue
        k = ptr[level]
        ptr[level] += 1
        chosen[level] = cand[level, k]
        nodes += 1
        if level == a - 1:  # a complete set: the bound was its exact cost
            if collect:
                if out_n[0] < out_sets.shape[0]:
                    for j in range(a):  # loops: slice assignment costs seconds to compile
                        out_sets[out_n[0], j] = chosen[j]
                    out_cost[out_n[0]] = cbound[level, k]
                out_n[0] += 1
            elif cbound[level, k] < best:
                best = cbound[level, k]
                for j in range(a):
                    best_times[j] = chosen[j]
            continue
        level += 1
        ncand[level] = _children(level, chosen, a, allowed, Pall, Pnone, N, Apow, Spow, C, R, W, cand, cbound)
        ptr[level] = 0
    f[0], f[1] = best, gap_lb
    i[0], i[1] = level, nodes
    return done


_NO_COLLECTION = (np.zeros((0, 1), dtype=np.int64), np.zeros(0), np.zeros(1, dtype=np.int64))


class ScheduleSearch:
    """The tables of one model and measurement count, and a resumable search over them."""

    def __init__(self, model, a: int, allowed: np.ndarray):
        N, n = model.N, model.n_states
        A = model.A
        BQB = model.Bw @ model.Q @ model.Bw.T
        self.Apow = np.empty((N + 1, n, n))
        self.Spow = np.empty((N + 1, n, n))
        self.Apow[0], self.Spow[0] = np.eye(n), np.zeros((n, n))
        for d in range(1, N + 1):
            self.Apow[d] = A @ self.Apow[d - 1]
            self.Spow[d] = A @ self.Spow[d - 1] @ A.T + BQB
        self.Pall = np.empty((N + 1, n, n))  # priors measuring at every allowed step before t
        self.Pnone = np.empty((N + 1, n, n))  # priors with no measurement before t
        P = Q0 = model.P0.copy()
        for t in range(N + 1):
            self.Pall[t] = P
            self.Pnone[t] = self.Apow[t] @ Q0 @ self.Apow[t].T + self.Spow[t]
            if t < N:
                Pm = corrected_covariance(P, gain(P, model.C, model.R), model.C) if allowed[t] else P
                P = A @ Pm @ A.T + BQB
        self.args = (
            int(a),
            np.ascontiguousarray(allowed, dtype=np.bool_),
            self.Pall,
            self.Pnone,
            int(N),
            self.Apow,
            self.Spow,
            np.ascontiguousarray(model.C, dtype=float),
            np.ascontiguousarray(model.R, dtype=float),
            np.ascontiguousarray(model.W, dtype=float),
        )
        self.a, self.N = int(a), int(N)
        self._times = np.zeros(max(1, int(a)), dtype=np.int64)  # the C search's scratch

    def start(self):
        """A fresh search state (cand, cbound, ncand, ptr, chosen, best_times, f, i)."""
        a, N = self.a, self.N
        return (
            np.zeros((a, N), dtype=np.int64),
            np.full((a, N), np.inf),
            np.zeros(a, dtype=np.int64),
            np.zeros(a, dtype=np.int64),
            np.zeros(a, dtype=np.int64),
            np.zeros(a, dtype=np.int64),
            np.array([np.inf, np.inf]),
            np.zeros(3, dtype=np.int64),
        )

    def run(self, state, gap: float, budget: int) -> bool:
        return self._slice(state, gap, budget, *_NO_COLLECTION)

    def _slice(self, state, gap: float, budget: int, out_sets, out_cost, out_n) -> bool:
        """One slice of the search: in C where the extension is built and the sizes fit, else
        the numba kernel (the same search, the same answers)."""
        a, allowed, Pall, Pnone, N, Apow, Spow, C, R, W = self.args
        if _C_SEARCH is None or C.shape[1] > C_MAX or C.shape[0] > C_MAX or C.shape[0] == 0:
            return bool(_search(*self.args, float(gap), int(budget), *state, out_sets, out_cost, out_n))
        arrays = (allowed, Pall, Pnone)
        head = [a, *(x.ctypes.data for x in arrays), N, C.shape[1], C.shape[0]]
        head += [x.ctypes.data for x in (Apow, Spow, C, R, W)]
        rows = out_sets.shape[0]
        tail = [x.ctypes.data for x in state] + [out_sets.ctypes.data, rows, out_cost.ctypes.data, out_n.ctypes.data]
        done = _C_SEARCH(*head, float(gap), int(budget), *tail, self._times.ctypes.data)
        return bool(done)

    def least_cost(self) -> float:
        """The least reduced cost over the allowed sets, searched to the end (exact)."""
        state = self.start()
        while not self.run(state, 0.0, 20_000):
            pass
        least = float(state[6][0])
        if not np.isfinite(least):  # an innovation covariance C P C' + R of 0: no gain of eq. (4) exists
            raise ModelError(
                "R",
                "C P C' + R is singular at a measurement time: with R = 0, a measurement of a state known "
                "exactly there (P0 = 0 and Q = 0) adds nothing; give the sensor noise R > 0, an uncertain "
                "state (P0 or Q > 0), or plan with 0 measurements",
            )
        return least

    def below(self, threshold: float, *, cap: int = 100_000) -> tuple[np.ndarray, np.ndarray, int]:
        """Every allowed set whose reduced cost is below ``threshold``, sorted by that cost:
        (sets (k, a) ascending in time, costs (k,), how many there are, which exceeds k when
        more than ``cap`` qualify). The bound prunes the rest, so this is cheap when few do."""
        state = self.start()
        state[6][0] = float(threshold)
        out_sets = np.zeros((cap, self.a), dtype=np.int64)
        out_cost = np.zeros(cap)
        out_n = np.zeros(1, dtype=np.int64)
        while not self._slice(state, 0.0, 20_000, out_sets, out_cost, out_n):
            pass
        k = min(int(out_n[0]), cap)
        order = np.argsort(out_cost[:k], kind="stable")
        return np.sort(out_sets[:k][order], axis=1), out_cost[:k][order], int(out_n[0])

    @staticmethod
    def open_bound(state) -> float:
        """The least bound of the children not yet explored on the stack of a stopped search."""
        cand, cbound, ncand, ptr, _, _, _, i = state
        out = np.inf
        for level in range(int(i[0]) + 1):
            if ptr[level] < ncand[level]:
                out = min(out, float(cbound[level, ptr[level]]))
        return out
