r"""Binary tails: the ON/OFF inputs u(Tu..N-1) that minimise the predicted final error, eq. (7).

Given the estimate :math:`\hat x(T_u)`, eq. (7) predicts

.. math::
    \hat x(N) = A^{N-T_u} \hat x(T_u) + \sum_{i=T_u}^{N-1} A^{N-1-i} B u(i),

and the tail minimises :math:`\|\hat x(N) - x_d\|_W^2` over
:math:`u(i) \in \{u_\mathrm{off}, u_\mathrm{on}\}`. With
:math:`u(i) = u_\mathrm{off} + b_i (u_\mathrm{on} - u_\mathrm{off})` and
:math:`W = L'L` this is a nearest-point problem: the weighted target
:math:`r = L(x_d - \text{free response})` against the :math:`2^n` sums of the
weighted columns :math:`L g_i`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from time import perf_counter

import numpy as np

from . import _tail_exact
from .model import DesignModel, ModelError

__all__ = [
    "EXACT_TAIL_LENGTH",
    "METHODS",
    "TailBatch",
    "TailResult",
    "TailSolver",
    "nearest_subset_sum",
    "solve_tail",
    "solve_tails",
    "tail_solver",
]

#: Tails up to this many inputs are solved exactly in one compiled call; longer ones to a
#: gap with a certificate (near-exact sequences abound there, and proving the last digits
#: is what costs: N = 45 took 20 s exactly, 10 ms to the default gap).
EXACT_TAIL_LENGTH = 32

#: Table size (columns enumerated) of the kernels for one-off searches, see
#: :meth:`TailSolver.single_kernel`; measured: the N = 25..200 open loops take at most 0.1 s.
SINGLE_TABLE_COLUMNS = 16

#: Backends of :func:`solve_tail`: a proven optimum ("exact", "mitm"), Bonmin
#: through CasADi, and CPLEX (optional extra).
METHODS = ("exact", "bonmin", "cplex", "mitm")


@dataclass(frozen=True)
class TailResult:
    r"""One solved tail; returned on failure too (``success`` False, ``bits`` None).

    ``cost`` is the predicted weighted final error :math:`\|\hat x(N) - x_d\|_W^2`
    of eq. (7) with the tail applied.
    """

    Tu: int
    bits: np.ndarray | None
    levels: tuple[float, float]
    cost: float
    method: str
    success: bool
    proven_optimal: bool
    status: str
    message: str
    solve_time: float
    nodes: int | None = None
    lower_bound: float | None = None  # proven bound on the optimum (None: cost is the optimum or unknown)

    @property
    def inputs(self) -> np.ndarray | None:
        """The tail's input values (volts)."""
        if self.bits is None:
            return None
        return np.where(self.bits.astype(bool), self.levels[1], self.levels[0])


@dataclass(frozen=True)
class TailBatch:
    """Many tails of one length solved together: exact, or each within ``gap`` of its
    optimum for tails longer than :data:`EXACT_TAIL_LENGTH`."""

    Tu: int
    bits: np.ndarray
    costs: np.ndarray
    method: str = "exact"
    proven_optimal: bool = True
    gap: float = 0.0


def _bits(code: int, n: int) -> np.ndarray:
    return ((int(code) >> np.arange(n)) & 1).astype(np.int8)


def nearest_subset_sum(G, target, *, method: str = "exact") -> tuple[np.ndarray, float]:
    """Exact ``argmin_b ||G' b - target||^2`` over b in {0,1}^n for rows G (n, d).

    ``method="exact"``: the compiled hybrid of :mod:`controller._tail_exact`;
    ``"mitm"``: meet in the middle (both halves' sums, a k-d tree on one);
    ``"enumerate"``: all 2^n sums (reference for tests, n <= 24).
    """
    G = _tail_exact.checked("G", np.atleast_2d(G), ndim=2)
    target = _tail_exact.checked("target", target, ndim=1, width=G.shape[1])
    n = G.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int8), float(target @ target)
    if method == "exact":
        return _tail_exact.solve_one(G, target)
    if method == "enumerate":
        if n > 24:
            raise ModelError("method", "enumeration is limited to n <= 24 columns")
        sums, codes = _tail_exact.enumerate_sums(G)
        dist = np.sum((sums - target) ** 2, axis=1)
        j = int(np.argmin(dist))
        return _bits(codes[j], n), float(dist[j])
    if method == "mitm":
        from scipy.spatial import cKDTree

        n1 = n // 2
        s1, c1 = _tail_exact.enumerate_sums(G[:n1])
        s2, c2 = _tail_exact.enumerate_sums(G[n1:])
        dist, idx = cKDTree(s2).query(target - s1, k=1)
        j = int(np.argmin(dist))
        bits = np.concatenate([_bits(c1[j], n1), _bits(c2[idx[j]], n - n1)])
        return bits, float(np.sum((G.T @ bits - target) ** 2))
    raise ModelError("method", f"must be 'exact', 'mitm' or 'enumerate', got {method!r}")


@dataclass
class TailSolver:
    """Binary tails of one model, with kernels and solver instances kept per tail length.

    Parameters
    ----------
    model : DesignModel
    time_limit : float
        Seconds per solve for the "bonmin" and "cplex" backends, and for an exact tail
        longer than :data:`EXACT_TAIL_LENGTH`.
    gap : float, optional
        Tails longer than :data:`EXACT_TAIL_LENGTH` are solved to within this absolute
        gap of the optimum, with a certificate (default: 1e-9 x trace(W P_N), see
        :func:`.openloop.default_gap`); shorter ones exactly, in one compiled call.
    """

    model: DesignModel
    time_limit: float = 10.0
    gap: float | None = None
    _kernels: dict = field(default_factory=dict, repr=False)
    _prepared: dict = field(default_factory=dict, repr=False)
    _bonmin: dict = field(default_factory=dict, repr=False)
    _cplex: dict = field(default_factory=dict, repr=False)

    def columns(self, Tu: int) -> np.ndarray:
        """Weighted columns ``L g_i`` of the inputs Tu..N-1, shape (N - Tu, n)."""
        return self.model.derived("weighted_columns", self._weighted_columns)[Tu:]

    def _weighted_columns(self) -> np.ndarray:
        G = self.model.input_columns() @ self.model.weight_factor().T
        G.setflags(write=False)
        return G

    def target_map(self, Tu: int, aim=None) -> tuple[np.ndarray, np.ndarray]:
        """``(M, c)`` with target ``r = M @ xhat + c``: M = -L A^{N-Tu}, c = L (x_d + aim - offset).

        ``aim``: a shift of x_d (a hedged update aims the tail at x_d + aim, :mod:`.hedge`);
        it changes c alone, by L aim."""
        m = self.model

        def compute():
            L = m.weight_factor()
            return -L @ m.powers()[m.N - Tu], L @ (m.xd - m.free_response(np.zeros(m.n_states), Tu))

        M, c = m.derived(("target_map", Tu), compute)
        if aim is None:
            return M, c
        return M, c + m.weight_factor() @ np.asarray(aim, dtype=float)

    def target(self, xhat, Tu: int, aim=None) -> np.ndarray:
        """Weighted target ``L (x_d + aim - A^{N-Tu} xhat - offset)`` for one or many estimates."""
        free = self.model.free_response(np.asarray(xhat, dtype=float), Tu)
        xd = self.model.xd if aim is None else self.model.xd + np.asarray(aim, dtype=float)
        return (xd - free) @ self.model.weight_factor().T

    def _check_Tu(self, Tu) -> int:
        if isinstance(Tu, bool) or int(Tu) != Tu or not 0 <= int(Tu) <= self.model.N:
            raise ModelError("Tu", f"update time must be an integer step in 0..{self.model.N}, got {Tu!r}")
        return int(Tu)

    def kernel(self, Tu: int) -> _tail_exact.ExactTailKernel:
        """The exact kernel for tails starting at Tu (its table is shared by all n >= 20)."""
        n = self.model.N - Tu
        if n not in self._kernels:
            G = self.columns(Tu)
            if n > _tail_exact.M_MAX:
                base = self.kernel(self.model.N - _tail_exact.M_MAX)
                self._kernels[n] = _tail_exact.ExactTailKernel(G, table=base.table, rotation=base.rotation)
            else:
                self._kernels[n] = _tail_exact.ExactTailKernel(G)
        return self._kernels[n]

    def tail_gap(self, Tu: int) -> float:
        """The gap a tail from Tu is solved to: 0 (exact) up to :data:`EXACT_TAIL_LENGTH`
        inputs, else :attr:`gap`."""
        if self.model.N - Tu <= EXACT_TAIL_LENGTH:
            return 0.0
        if self.gap is None:
            from .openloop import default_gap

            self.gap = default_gap(self.model)
        return self.gap

    def single_kernel(self, Tu: int) -> _tail_exact.ExactTailKernel:
        """A kernel for one-off searches from Tu (the open loop): a table of
        :data:`SINGLE_TABLE_COLUMNS` columns builds in ~10 ms where the shared 2^20-entry
        table of :meth:`kernel` takes ~0.3 s, which only many solves repay."""
        key = ("single", self.model.N - Tu)
        if key not in self._kernels:
            G = self.columns(Tu)
            self._kernels[key] = _tail_exact.ExactTailKernel(G, table_columns=SINGLE_TABLE_COLUMNS)
        return self._kernels[key]

    def prepare(self, Tu: int, aim=None) -> None:
        """Make the exact solve at ``Tu`` ready before it is needed: its tables built and the
        compiled kernel loaded (by one solve from x0), which costs a process's first solve
        0.6-0.9 s; a timed solve then times the solve alone (a run's recording showed its
        first update as 570,000 us). The estimate it solves from, x0, is read-only, the
        filter's are not: :func:`._tail_exact.checked` hands the kernel a writable array either
        way, so that both use the one specialisation this loads."""
        Tu = self._check_Tu(Tu)
        if Tu >= self.model.N:
            return
        if self.tail_gap(Tu) > 0:
            self.kernel(Tu)
            return
        self.solve(self.model.x0, Tu, aim=aim)

    def solve(self, xhat, Tu: int, *, method: str = "exact", aim=None) -> TailResult:
        """Solve one tail from the estimate ``xhat`` at update time ``Tu`` (aimed at x_d + ``aim``
        if given; its cost is then the distance to that target)."""
        xhat = _tail_exact.checked("xhat", xhat, ndim=1, width=self.model.n_states)
        key = Tu if aim is None else (Tu, np.asarray(aim, dtype=float).tobytes())
        if method == "exact":
            args = self._prepared.get(key)
            if args is not None and xhat.shape == (self.model.n_states,):
                return self._solve_prepared(args, xhat, Tu)  # the hot path: one compiled call
        Tu = self._check_Tu(Tu)
        if method not in METHODS:
            raise ModelError("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
        if method == "exact" and self.tail_gap(Tu) > 0:
            return self._solve_certified(xhat, Tu, aim)
        if method == "exact" and Tu < self.model.N:
            self._prepared[key] = self.kernel(Tu).affine_args(*self.target_map(Tu, aim))
            return self._solve_prepared(self._prepared[key], xhat, Tu)
        return self._solve_other(xhat, Tu, method, aim)

    def _solve_certified(self, xhat: np.ndarray, Tu: int, aim=None) -> TailResult:
        """A long tail: the search in slices, within :meth:`tail_gap` or the time limit."""
        target = self.target(xhat, Tu, aim)
        cert = self.kernel(Tu).search(target, gap=self.tail_gap(Tu), time_limit=self.time_limit)
        exact = cert.status == "optimal"
        if exact:
            message = "proven optimal"
        elif cert.proven:
            message = f"within {cert.gap_reached:.3g} of the optimum (gap {cert.gap:.3g})"
        else:
            message = f"stopped at the time limit of {self.time_limit:g} s, {cert.gap_reached:.3g} from the bound"
        return TailResult(
            Tu,
            cert.bits,
            self.model.levels,
            cert.cost,
            "exact",
            True,
            exact,
            cert.status,
            message,
            cert.elapsed,
            cert.leaves,
            cert.lower_bound,
        )

    def _solve_prepared(self, args: tuple, xhat: np.ndarray, Tu: int) -> TailResult:
        """The compiled exact solve of a tail whose kernel and target map are prepared."""
        t0 = perf_counter()
        bits, cost, nodes = _tail_exact._solve_bits(*args, xhat)  # xhat was checked by solve()
        elapsed = perf_counter() - t0
        levels = self.model.levels
        return TailResult(Tu, bits, levels, cost, "exact", True, True, "optimal", "proven optimal", elapsed, nodes)

    def _solve_other(self, xhat: np.ndarray, Tu: int, method: str, aim=None) -> TailResult:
        """An empty tail, meet in the middle, or the Bonmin / CPLEX backends (time-limited)."""
        n = self.model.N - Tu
        t0 = perf_counter()
        r = self.target(xhat, Tu, aim)
        if n == 0:
            bits, cost, proven, status = np.zeros(0, dtype=np.int8), float(r @ r), True, "empty tail"
        elif method == "mitm":
            bits, cost = nearest_subset_sum(self.columns(Tu), r, method="mitm")
            proven, status = True, "optimal"
        else:
            bits, cost, proven, status, _ = self._backend(method, Tu).solve(r)
        elapsed = perf_counter() - t0
        levels = self.model.levels
        if bits is None:
            message = f"{method} found no binary solution within {self.time_limit:g} s ({status})"
            return TailResult(Tu, None, levels, float("inf"), method, False, False, status, message, elapsed)
        if n:
            cost = float(np.sum((self.columns(Tu).T @ bits - r) ** 2))
        if proven:
            message = "proven optimal"
        else:
            message = f"not proven optimal: {method} stopped with status {status} (time limit {self.time_limit:g} s)"
        return TailResult(Tu, bits, levels, cost, method, True, proven, status, message, elapsed)

    def _backend(self, method: str, Tu: int):
        n = self.model.N - Tu
        store = self._bonmin if method == "bonmin" else self._cplex
        if n not in store:
            if method == "bonmin":
                from ._tail_bonmin import BonminTail

                store[n] = BonminTail(self.columns(Tu), time_limit=self.time_limit)
            else:
                from ._tail_cplex import CplexTail

                store[n] = CplexTail(self.columns(Tu), time_limit=self.time_limit)
        return store[n]

    def solve_batch(self, xhats, Tu: int, *, gap: float | None = None, aim=None) -> TailBatch:
        """Tails for many estimates (S, n) at one update time, in parallel: exact up to
        :data:`EXACT_TAIL_LENGTH` inputs, else each within the larger of ``gap`` and
        :meth:`tail_gap` of its optimum. ``aim``: the tails aim at x_d + aim (the costs are
        then the distances to that target, not the predicted final errors)."""
        Tu = self._check_Tu(Tu)
        xhats = _tail_exact.checked("xhat", np.atleast_2d(xhats), ndim=2, width=self.model.n_states)
        r = self.target(xhats, Tu, aim)
        if Tu == self.model.N:
            return TailBatch(Tu, np.zeros((len(r), 0), dtype=np.int8), np.sum(r**2, axis=1))
        used = self.tail_gap(Tu)
        if used > 0 and gap is not None:
            used = max(used, _tail_exact._check_gap(gap))
        bits, costs = self.kernel(Tu).solve_rows(r, gap=used)
        return TailBatch(Tu, bits, costs, proven_optimal=used == 0.0, gap=used)

    def solve_batches(self, blocks, Tu: int) -> list[TailBatch]:
        """:meth:`solve_batch` (no gap, no aim) of each of ``blocks`` (estimates (S_i, n)), the
        same answers; exact tails of up to :data:`._tail_exact.QUICK_TAIL_LENGTH` inputs in one
        compiled call for all the blocks (many small batches cost their calls, not their rows)."""
        Tu = self._check_Tu(Tu)
        if Tu == self.model.N or self.tail_gap(Tu) > 0 or self.model.N - Tu > _tail_exact.QUICK_TAIL_LENGTH:
            return [self.solve_batch(xhats, Tu) for xhats in blocks]
        n = self.model.n_states
        targets = [self.target(_tail_exact.checked("xhat", np.atleast_2d(x), ndim=2, width=n), Tu) for x in blocks]
        solved = self.kernel(Tu).solve_blocks(targets)
        return [TailBatch(Tu, bits, costs, proven_optimal=True, gap=0.0) for bits, costs in solved]

    def bound_batch(self, xhats, Tu: int) -> np.ndarray:
        """A lower bound of each estimate's optimal tail cost (S,): the distance to the
        zonotope of the tail's inputs relaxed to [0, 1] (see
        :class:`._tail_exact.Relaxation`); exact for an empty tail."""
        Tu = self._check_Tu(Tu)
        xhats = _tail_exact.checked("xhat", np.atleast_2d(xhats), ndim=2, width=self.model.n_states)
        r = self.target(xhats, Tu)
        if Tu == self.model.N:
            return np.sum(r**2, axis=1)
        key = ("relaxation", Tu)
        if key not in self._kernels:  # the slabs alone: no table to build for a bound
            self._kernels[key] = _tail_exact.Relaxation(self.columns(Tu))
        return self._kernels[key].rows(r)


def tail_solver(model: DesignModel, *, time_limit: float = 10.0) -> TailSolver:
    """The model's shared :class:`TailSolver` (kept in the model's cache)."""
    return model.derived(("tail_solver", float(time_limit)), lambda: TailSolver(model, time_limit=time_limit))


def solve_tail(model: DesignModel, xhat, Tu: int, *, method: str = "exact", time_limit: float = 10.0) -> TailResult:
    """The optimal binary tail u(Tu..N-1) from the estimate xhat(Tu), eq. (7).

    Parameters
    ----------
    model : DesignModel
    xhat : array_like, shape (n,)
        State estimate at the update time.
    Tu : int
        Update time, 0 <= Tu <= N.
    method : {"exact", "bonmin", "cplex", "mitm"}
        ``"exact"`` (default) returns a proven optimum in microseconds;
        ``"bonmin"`` solves the MIQP with Bonmin through CasADi and reports in the
        result whether it proved optimality; ``"cplex"`` needs the optional extra.
    time_limit : float
        Seconds per solve for Bonmin and CPLEX.
    """
    return tail_solver(model, time_limit=time_limit).solve(xhat, Tu, method=method)


def solve_tails(model: DesignModel, xhats, Tu: int) -> TailBatch:
    """Exact tails for a batch of estimates at one update time."""
    return tail_solver(model).solve_batch(xhats, Tu)
