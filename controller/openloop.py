"""Step 1 of Section IV: the open-loop binary sequence, eq. (17), or eq. (23) with switching energy."""

from __future__ import annotations

from dataclasses import dataclass, replace
from time import perf_counter

import numpy as np

from . import _tail_exact
from ._jit import njit
from ._tail_exact import SEARCH_TIME_LIMIT
from .model import DesignModel, ModelError
from .objective import open_loop_covariance
from .switching import Actuation, switch_ons, transitions
from .tails import tail_solver

__all__ = ["OpenLoopPlan", "default_gap", "nominal_trajectory", "open_loop_from_bits", "open_loop_plan"]


@dataclass(frozen=True)
class OpenLoopPlan:
    """Step 1: the open-loop binary sequence of eq. (17), or eq. (23) with ``energy_weight``.

    ``nominal_cost`` is the disturbance-free final error, ``expected_cost`` adds
    trace(W P_N) with no measurement; ``switches`` counts OFF-to-ON transitions
    (charging events), ``transitions`` all changes as in eq. (23).
    """

    bits: np.ndarray
    inputs: np.ndarray
    nominal_cost: float
    expected_cost: float
    switches: int
    transitions: int
    switching_energy_J: float
    energy_weight: float
    objective: float
    method: str = "exact"
    proven_optimal: bool = True
    lower_bound: float | None = None  # proven: no sequence has a smaller objective
    gap: float = 0.0  # objective - lower_bound
    gap_limit: float = 0.0  # the gap asked for ([planning] open_loop_gap)
    proven: bool = True  # gap <= gap_limit (False: the time limit came first)
    status: str = "optimal"  # "optimal", "within gap", "time limit", or "given"
    solve_time: float = 0.0


@njit()
def _penalized_start(n, r):
    """A fresh state for :func:`_penalized_search`: (resid, trans, state, bits, best_bits, f, i)."""
    resid = np.empty((n + 1, r.shape[0]))
    for c in range(r.shape[0]):  # loops, not slice assignment (its error path costs seconds to compile)
        resid[0, c] = r[c]
    trans = np.zeros(n + 1, dtype=np.int64)
    state = np.zeros(n + 1, dtype=np.int64)
    bits = np.zeros(n, dtype=np.int8)
    best_bits = np.zeros(n, dtype=np.int8)
    f = np.array([np.inf, np.inf])  # incumbent, least bound pruned by the gap
    i = np.zeros(2, dtype=np.int64)  # level, done
    return resid, trans, state, bits, best_bits, f, i


@njit()
def _penalized_search(G, rho, on_mode, dirs, lo, hi, gap, budget, resid, trans, state, bits, best_bits, f, i):
    """Min ||G'b - r||^2 + rho * transitions(b) over b in {0,1}^n, u(-1) = 0, resumable
    (with ``on_mode``, rho * the ON inputs instead: an actuator that draws a power while ON).

    Depth-first over all inputs in time order; a node is pruned when its
    transitions so far times rho plus the squared distance from its residual to
    the zonotope of the free inputs (the lower bound of :mod:`._tail_exact`)
    reaches the incumbent, or ``incumbent - gap`` (its bound then kept in ``f[1]``).
    At most ``budget`` steps per call; returns True when the tree is exhausted.
    """
    n, d = G.shape
    best, gap_lb, level = f[0], f[1], i[0]
    done = False
    for _ in range(budget):
        if level == n:
            cost = rho * trans[n]
            for c in range(d):
                cost += resid[n, c] * resid[n, c]
            if cost < best:
                best = cost
                for c in range(n):
                    best_bits[c] = bits[c]
            level -= 1
            continue
        if state[level] >= 2:
            state[level] = 0
            if level == 0:
                done = True
                break
            level -= 1
            continue
        prev = bits[level - 1] if level > 0 else 0
        bit = prev if state[level] == 0 else 1 - prev  # try keeping the input first
        state[level] += 1
        for c in range(d):
            resid[level + 1, c] = resid[level, c] - bit * G[level, c]
        trans[level + 1] = trans[level] + (bit if on_mode else (1 if bit != prev else 0))
        bound = _tail_exact._lower_bound_sq(resid[level + 1], dirs, lo, hi, level + 1) + rho * trans[level + 1]
        if bound >= best:
            continue
        if bound >= best - gap:
            gap_lb = min(gap_lb, bound)
            continue
        bits[level] = bit
        level += 1
    f[0], f[1], i[0], i[1] = best, gap_lb, level, 1 if done else 0
    return done


@njit()
def _penalized_open_bound(G, rho, on_mode, dirs, lo, hi, resid, trans, state, bits, level):
    """The least bound over the nodes a stopped :func:`_penalized_search` has not explored."""
    out = np.inf
    q = np.empty(resid.shape[1])
    n = G.shape[0]
    if level == n:  # a leaf not evaluated yet
        out = rho * trans[n] + np.sum(resid[n] ** 2)
    for lvl in range(min(level, n - 1), -1, -1):
        if state[lvl] == 1:  # the second child is untried
            prev = bits[lvl - 1] if lvl > 0 else 0
            bit = 1 - prev
            for c in range(q.shape[0]):
                q[c] = resid[lvl, c] - bit * G[lvl, c]
            step = bit if on_mode else 1
            b = _tail_exact._lower_bound_sq(q, dirs, lo, hi, lvl + 1) + rho * (trans[lvl] + step)
            out = min(out, b)
        elif state[lvl] == 0:
            out = min(out, _tail_exact._lower_bound_sq(resid[lvl], dirs, lo, hi, lvl) + rho * trans[lvl])
    return out


def _penalized(
    G, r, rho, *, gap: float, time_limit: float, slice_steps: int = 0, on_mode: bool = False
) -> _tail_exact.Certificate:
    """Eq. (23)'s search in compiled slices (Ctrl-C between them), with its certificate."""
    t0 = perf_counter()
    dirs = _tail_exact.bound_directions(G)
    lo, hi = _tail_exact.zonotope_bounds(G, dirs)
    st = _penalized_start(G.shape[0], r)
    resid, trans, state, bits, best_bits, f, i = st
    bound, status = _tail_exact.run_in_slices(
        lambda: _penalized_search(G, rho, on_mode, dirs, lo, hi, gap, slice_steps or _tail_exact.SLICE_STEPS, *st),
        f,
        time_limit=time_limit,
        open_bound=lambda: _penalized_open_bound(G, rho, on_mode, dirs, lo, hi, resid, trans, state, bits, int(i[0])),
    )
    return _tail_exact.Certificate(best_bits.copy(), float(f[0]), bound, 0, perf_counter() - t0, status, gap)


def nominal_trajectory(model: DesignModel, bits) -> np.ndarray:
    """Disturbance-free states x(0..N) from the mean x(0) under ``bits``, eq. (1) with w = 0."""
    u = model.inputs(bits)
    x = np.empty((model.N + 1, model.n_states))
    x[0] = model.x0
    for k in range(model.N):
        x[k + 1] = model.step(x[k], u[k])
    return x


def default_gap(model: DesignModel) -> float:
    """The default ``[planning] open_loop_gap``: 1e-9 x trace(W P_N) with no measurement, far
    below anything the closed loop can feel (its cost is at least trace(W P_N) reduced)."""
    return 1e-9 * float(np.trace(model.W @ open_loop_covariance(model)))


def open_loop_plan(
    model: DesignModel,
    *,
    energy_weight: float = 0.0,
    C_act: float = 1e-9,
    gap: float | None = None,
    time_limit: float = SEARCH_TIME_LIMIT,
    actuation: Actuation | None = None,
) -> OpenLoopPlan:
    r"""Step 1: the optimal open-loop sequence from the mean initial state, with a certificate.

    Eq. (17): :math:`\min_u \|\sum_i A^{N-1-i} B u(i) - x_d\|^2_W` (from x(0) = x0,
    the mean). With ``energy_weight`` :math:`\lambda > 0`, eq. (23) is added:
    :math:`\lambda J_C`, :math:`J_C = \frac12 C_\mathrm{act} u_\max^2
    \sum_k (u(k) - u(k-1))^2`, in cost units per joule. An ``actuation`` that draws
    a power while ON (:class:`.switching.Actuation`) weights its ON-time energy instead.

    The search (:mod:`._tail_exact`, branch and bound) stops once the best sequence is
    proven within ``gap`` of the optimum (absolute, default :func:`default_gap`; 0 asks
    for the exact optimum) or after ``time_limit`` seconds, and the plan carries the proven
    ``lower_bound`` and the gap reached. Where exactness is cheap (N = 25) the search ends
    with no gap pruning and the plan is the exact optimum.
    """
    if not (np.isfinite(energy_weight) and energy_weight >= 0):
        raise ModelError("energy_weight", f"must be a finite number >= 0, got {energy_weight!r}")
    if not (np.isfinite(C_act) and C_act >= 0):
        raise ModelError("C_act", f"must be a finite capacitance >= 0 F, got {C_act!r}")
    if not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise ModelError("time_limit", f"must be a positive number of seconds, got {time_limit!r}")
    gap = default_gap(model) if gap is None else _tail_exact._check_gap(gap)
    solver = tail_solver(model)
    act = actuation or Actuation("capacitive", C_act, levels=model.levels, Ts=model.Ts)
    rho = energy_weight * act.unit_J
    if rho == 0.0:
        cert = solver.single_kernel(0).search(solver.target(model.x0, 0), gap=gap, time_limit=time_limit)
    else:
        G = _tail_exact.checked("columns", solver.columns(0), ndim=2)
        r = _tail_exact.checked("target", solver.target(model.x0, 0), ndim=1, width=G.shape[1])
        if not (np.isfinite(rho) and rho <= _tail_exact.LIMIT):
            raise ModelError("energy_weight", f"energy_weight x switching energy = {rho:g} is out of range")
        cert = _penalized(G, r, rho, gap=gap, time_limit=time_limit, on_mode=act.kind == "power")
    plan = open_loop_from_bits(model, cert.bits, energy_weight=energy_weight, actuation=act, method="exact")
    return replace(
        plan,
        proven_optimal=cert.status == "optimal",
        lower_bound=plan.objective - cert.gap_reached,  # the gap in the search's own arithmetic
        gap=cert.gap_reached,
        gap_limit=gap,
        proven=cert.proven,
        status=cert.status,
        solve_time=cert.elapsed,
    )


def nominal_cost(model: DesignModel, bits) -> float:
    """The disturbance-free final error of a nominal sequence, eq. (17)'s objective:
    (x_N - x_d)' W (x_N - x_d) with x_N = A^N x_0 + sum_k A^(N-1-k) (B u_k + offset)."""
    xN = model.free_response(model.x0, 0) + model.input_columns().T @ np.asarray(bits)
    return float(model.weighted_cost(xN - model.xd))


def open_loop_from_bits(
    model: DesignModel,
    bits,
    *,
    energy_weight: float = 0.0,
    C_act: float = 1e-9,
    method: str = "given",
    actuation: Actuation | None = None,
) -> OpenLoopPlan:
    """An :class:`OpenLoopPlan` for a given sequence (the optimum of eq. 17 when ``method="exact"``)."""
    bits = np.asarray(bits, dtype=np.int8)
    if bits.shape != (model.N,) or not np.isin(bits, (0, 1)).all():
        raise ModelError("nominal sequence", f"must be {model.N} bits of 0/1")
    nominal = nominal_cost(model, bits)
    act = actuation or Actuation("capacitive", C_act, levels=model.levels, Ts=model.Ts)
    energy_J = act.unit_J * act.penalty_units(bits)  # eq. (23)'s J_C, or the ON-time energy
    n_trans = transitions(bits)
    return OpenLoopPlan(
        bits=bits,
        inputs=model.inputs(bits),
        nominal_cost=nominal,
        expected_cost=nominal + float(np.trace(model.W @ open_loop_covariance(model))),
        switches=switch_ons(bits),
        transitions=n_trans,
        switching_energy_J=energy_J,
        energy_weight=float(energy_weight),
        objective=nominal + energy_weight * energy_J,
        method=method,
        proven_optimal=method == "exact",
        lower_bound=nominal + energy_weight * energy_J if method == "exact" else None,
        proven=method == "exact",
        status="optimal" if method == "exact" else method,  # "given", or "closed-loop" (beyond.py)
    )


#: Largest horizon :func:`near_optimal_peaks` enumerates (2^N sequences, a few ns each).
CENSUS_MAX_N = 28


@njit()
def _peak_census(A, Bu, N, x0, xd, W, state, max_error, out):  # pragma: no cover - compiled
    """Depth-first over all 2^N sequences: the peak |x_state(k)|, k = 0..N, of each whose
    final error (x(N) - xd)' W (x(N) - xd) is at most ``max_error``, into ``out``; the count.
    ``Bu[c]`` is B times the input level of bit c."""
    n = A.shape[0]
    X = np.empty((N + 1, n))
    peak = np.empty(N + 1)
    X[0] = x0
    peak[0] = abs(x0[state])
    choice = np.zeros(N + 1, np.int64)
    depth, count = 0, 0
    while depth >= 0:
        if depth == N:
            err = 0.0
            for i in range(n):
                for j in range(n):
                    err += (X[N, i] - xd[i]) * W[i, j] * (X[N, j] - xd[j])
            if err <= max_error:
                if count < out.size:
                    out[count] = peak[N]
                count += 1
            depth -= 1
            continue
        c = choice[depth]
        if c > 1:
            choice[depth] = 0
            depth -= 1
            continue
        choice[depth] = c + 1
        for i in range(n):
            acc = Bu[c, i]
            for j in range(n):
                acc += A[i, j] * X[depth, j]
            X[depth + 1, i] = acc
        peak[depth + 1] = max(peak[depth], abs(X[depth + 1, state]))
        depth += 1
    return count


def near_optimal_peaks(model: DesignModel, max_error: float, *, state: int = 1, keep: int = 1_000_000) -> dict:
    """How high state ``state`` peaks on the nominal motion of each sequence near-optimal for eq. (17).

    Every one of the 2^N input sequences whose nominal final error
    :math:`\\|x(N) - x_d\\|^2_W` is at most ``max_error`` is enumerated (N at most
    :data:`CENSUS_MAX_N`), and the peak of :math:`|x_\\mathrm{state}(k)|` over the sampling
    instants of its disturbance-free motion is taken. The many sequences that reach the
    target almost exactly move very differently on the way: this is the spread of, for the
    leg, the velocity peak of Fig. 10.
    """
    if model.N > CENSUS_MAX_N:
        raise ModelError("N", f"the census enumerates 2^N sequences; N = {model.N} is above {CENSUS_MAX_N}")
    if not 0 <= state < model.n_states:
        raise ModelError("state", f"must be in 0..{model.n_states - 1}, got {state}")
    Bu = np.ascontiguousarray(np.stack([model.drift(0), model.drift(1)]))  # B u + d at each level
    out = np.empty(keep)
    count = _peak_census(
        np.ascontiguousarray(model.A, dtype=float),
        Bu,
        int(model.N),
        np.asarray(model.x0, float),
        np.asarray(model.xd, float),
        np.ascontiguousarray(model.W, dtype=float),
        int(state),
        float(max_error),
        out,
    )
    peaks = np.sort(out[: min(count, keep)])
    return {
        "max_error": float(max_error),
        "sequences": int(count),
        "min": float(peaks[0]) if count else None,
        "median": float(np.median(peaks)) if count else None,
        "max": float(peaks[-1]) if count else None,
        "quartiles": [float(q) for q in np.quantile(peaks, [0.25, 0.75])] if count else None,
    }
