"""Step 1 of Section IV: the open-loop binary sequence, eq. (17), or eq. (23) with switching energy."""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from . import _tail_exact
from .model import DesignModel, ModelError
from .objective import open_loop_covariance
from .switching import switch_ons, switching_energy, transitions
from .tails import tail_solver

__all__ = ["OpenLoopPlan", "nominal_trajectory", "open_loop_from_bits", "open_loop_plan"]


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


@nb.njit(cache=True)
def _dfs_penalized(G, r, rho, dirs, lo, hi):
    """Exact min ||G'b - r||^2 + rho * transitions(b) over b in {0,1}^n, u(-1) = 0.

    Depth-first over all inputs in time order; a node is pruned when its
    transitions so far times rho plus the squared distance from its residual to
    the zonotope of the free inputs (the lower bound of :mod:`._tail_exact`)
    reaches the incumbent.
    """
    n, d = G.shape
    best = np.inf
    best_bits = np.zeros(n, dtype=np.int8)
    bits = np.zeros(n, dtype=np.int8)
    resid = np.empty((n + 1, d))
    resid[0] = r
    trans = np.zeros(n + 1, dtype=np.int64)
    state = np.zeros(n + 1, dtype=np.int64)
    level = 0
    while level >= 0:
        if level == n:
            cost = rho * trans[n]
            for c in range(d):
                cost += resid[n, c] * resid[n, c]
            if cost < best:
                best = cost
                best_bits[:] = bits
            level -= 1
            continue
        if state[level] >= 2:
            state[level] = 0
            level -= 1
            continue
        prev = bits[level - 1] if level > 0 else 0
        bit = prev if state[level] == 0 else 1 - prev  # try keeping the input first
        state[level] += 1
        for c in range(d):
            resid[level + 1, c] = resid[level, c] - bit * G[level, c]
        trans[level + 1] = trans[level] + (1 if bit != prev else 0)
        bound_sq = _tail_exact._lower_bound_sq(resid[level + 1], dirs, lo, hi, level + 1)
        if bound_sq + rho * trans[level + 1] >= best:
            continue
        bits[level] = bit
        level += 1
    return best_bits, best


def nominal_trajectory(model: DesignModel, bits) -> np.ndarray:
    """Disturbance-free states x(0..N) from the mean x(0) under ``bits``, eq. (1) with w = 0."""
    u = model.inputs(bits)
    x = np.empty((model.N + 1, model.n_states))
    x[0] = model.x0
    for k in range(model.N):
        x[k + 1] = model.A @ x[k] + model.B[:, 0] * u[k]
    return x


def open_loop_plan(model: DesignModel, *, energy_weight: float = 0.0, C_act: float = 1e-9) -> OpenLoopPlan:
    r"""Step 1: the optimal open-loop sequence from the mean initial state, exactly.

    Eq. (17): :math:`\min_u \|\sum_i A^{N-1-i} B u(i) - x_d\|^2_W` (from x(0) = x0,
    the mean). With ``energy_weight`` :math:`\lambda > 0`, eq. (23) is added:
    :math:`\lambda J_C`, :math:`J_C = \frac12 C_\mathrm{act} u_\max^2
    \sum_k (u(k) - u(k-1))^2`, in cost units per joule.
    """
    if not (np.isfinite(energy_weight) and energy_weight >= 0):
        raise ModelError("energy_weight", f"must be a finite number >= 0, got {energy_weight!r}")
    if not (np.isfinite(C_act) and C_act >= 0):
        raise ModelError("C_act", f"must be a finite capacitance >= 0 F, got {C_act!r}")
    solver = tail_solver(model)
    rho = energy_weight * switching_energy(C_act, model.levels)
    if rho == 0.0:
        bits = solver.solve(model.x0, 0).bits
    else:
        G = _tail_exact.checked("columns", solver.columns(0), ndim=2)
        r = _tail_exact.checked("target", solver.target(model.x0, 0), ndim=1, width=G.shape[1])
        if not (np.isfinite(rho) and rho <= _tail_exact.LIMIT):
            raise ModelError("energy_weight", f"energy_weight x switching energy = {rho:g} is out of range")
        dirs = _tail_exact.directions(model.n_states)
        lo, hi = _tail_exact.zonotope_bounds(G, dirs)
        bits, _ = _dfs_penalized(G, r, rho, dirs, lo, hi)
    return open_loop_from_bits(model, bits, energy_weight=energy_weight, C_act=C_act, method="exact")


def open_loop_from_bits(
    model: DesignModel, bits, *, energy_weight: float = 0.0, C_act: float = 1e-9, method: str = "given"
) -> OpenLoopPlan:
    """An :class:`OpenLoopPlan` for a given sequence (the optimum of eq. 17 when ``method="exact"``)."""
    bits = np.asarray(bits, dtype=np.int8)
    if bits.shape != (model.N,) or not np.isin(bits, (0, 1)).all():
        raise ModelError("nominal sequence", f"must be {model.N} bits of 0/1")
    xN = model.free_response(model.x0, 0) + model.input_columns().T @ bits
    nominal = float(model.weighted_cost(xN - model.xd))
    per_transition = switching_energy(C_act, model.levels)
    n_trans = transitions(bits)
    return OpenLoopPlan(
        bits=bits,
        inputs=model.inputs(bits),
        nominal_cost=nominal,
        expected_cost=nominal + float(np.trace(model.W @ open_loop_covariance(model))),
        switches=switch_ons(bits),
        transitions=n_trans,
        switching_energy_J=per_transition * n_trans,
        energy_weight=float(energy_weight),
        objective=nominal + energy_weight * per_transition * n_trans,
        method=method,
        proven_optimal=method == "exact",
    )
