"""The reduced objective (eqs. 14, 16, 18, 22) and the search for the best measurement times."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from time import perf_counter

import numpy as np

from ._tail_exact import SEARCH_TIME_LIMIT
from .kalman import covariance_history, gain
from .model import DesignModel, ModelError

__all__ = [
    "ScheduleResult",
    "full_state_objective",
    "open_loop_covariance",
    "reduced_objective",
    "reduced_objective_batch",
    "schedule_measurements",
    "shift_earlier",
]


def open_loop_covariance(model: DesignModel) -> np.ndarray:
    r"""Final covariance with no measurement:
    :math:`A^N P_0 A'^N + \sum_{i=0}^{N-1} A^{N-1-i} B_w Q B_w' A'^{N-1-i}`."""
    P = model.powers()
    BQB = model.Bw @ model.Q @ model.Bw.T
    out = P[model.N] @ model.P0 @ P[model.N].T
    for i in range(model.N):
        out = out + P[model.N - 1 - i] @ BQB @ P[model.N - 1 - i].T
    return out


def reduced_objective(model: DesignModel, times=()) -> float:
    r"""Reduced objective of eq. (16) (eq. (14) for one time, (15) for two).

    .. math::
        J(T_{l1}..T_{la}) = \operatorname{tr} W \Big\{ A^N P_0 A'^N
        + \sum_{i=0}^{N-1} A^{N-1-i} B_w Q B_w' A'^{N-1-i}
        - \sum_{j=1}^{a} A^{N-T_{lj}} P_{T_{lj}} C' [C P_{T_{lj}} C' + R]^{-1}
          C P_{T_{lj}} A'^{N-T_{lj}} \Big\}

    with each :math:`P_{T_{lj}}` the filter's prior covariance given the earlier
    measurements (eq. 21). It is the expected final cost
    :math:`E\|x(N) - x_d\|^2_W` when the tails can cancel the estimate's
    projected error, assumption (12). The weight W enters as the paper's costs
    in Section V do (units (rad/s)^2).
    """
    times = model.check_times(times)
    hist = covariance_history(model, times)
    P = model.powers()
    total = open_loop_covariance(model)
    for t in times:
        Pt = hist.prior[t]
        K = gain(Pt, model.C, model.R)
        total = total - P[model.N - t] @ (K @ model.C @ Pt) @ P[model.N - t].T
    return float(np.trace(model.W @ total))


def full_state_objective(model: DesignModel, t: int) -> float:
    r"""Eq. (22): the reduced objective with C = I, R = 0 and one measurement at t,

    .. math:: \operatorname{tr} W \sum_{i=t}^{N-1} A^{N-1-i} B_w Q B_w' A'^{N-1-i}.
    """
    (t,) = model.check_times([t])
    P = model.powers()
    BQB = model.Bw @ model.Q @ model.Bw.T
    total = sum(
        (P[model.N - 1 - i] @ BQB @ P[model.N - 1 - i].T for i in range(t, model.N)),
        np.zeros((model.n_states, model.n_states)),
    )
    return float(np.trace(model.W @ total))


def reduced_objective_batch(model: DesignModel, masks: np.ndarray) -> np.ndarray:
    """trace(W P_N) for many schedules at once; ``masks`` is (M, N) bool, True = measure.

    The same quantity as :func:`reduced_objective` (eq. 16 equals the filter's
    final covariance), propagated for all schedules together.
    """
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim != 2 or masks.shape[1] != model.N:
        raise ModelError("masks", f"must have shape (M, {model.N}), got {masks.shape}")
    A, C, R = model.A, model.C, model.R
    BQB = model.Bw @ model.Q @ model.Bw.T
    P = np.broadcast_to(model.P0, (masks.shape[0],) + model.P0.shape).copy()
    for k in range(model.N):
        sel = masks[:, k]
        if sel.any():
            Pk = P[sel]
            S = C @ Pk @ C.T + R
            K = Pk @ C.T @ np.linalg.pinv(S, hermitian=True)
            Pk = Pk - K @ C @ Pk
            P[sel] = 0.5 * (Pk + np.swapaxes(Pk, 1, 2))
        P = A @ P @ A.T + BQB
    return np.einsum("ij,mji->m", model.W, P)


@dataclass(frozen=True)
class ScheduleResult:
    """Best measurement times under the reduced objective (Step 2, eq. 18)."""

    times: tuple[int, ...]
    reduced_cost: float
    method: str
    evaluated: int
    success: bool = True
    message: str = "optimal over the allowed times"
    lower_bound: float | None = None  # proven: no allowed set of times does better
    gap: float = 0.0  # reduced_cost - lower_bound (0: optimal)
    solve_time: float = 0.0


def shift_earlier(times, N: int, *, steps_to_act: int = 2, delay: int = 0) -> tuple[int, ...]:
    """The paper's rule of Section V-B3: move all measurement times earlier by the
    fewest steps that leave at least ``steps_to_act`` inputs after the last update
    (at the last time plus ``delay``). (18, 24) becomes (17, 23) for N = 25."""
    times = tuple(sorted(int(t) for t in times))
    if not times:
        return times
    shift = max(0, times[-1] + delay + steps_to_act - N)
    if times[0] - shift < 0:
        raise ModelError("measurement times", f"{list(times)} cannot be moved earlier by {shift} steps")
    return tuple(t - shift for t in times)


def schedule_measurements(
    model: DesignModel,
    a: int,
    *,
    method: str = "auto",
    allowed=None,
    max_exhaustive: int = 2_000,
    gap: float = 0.0,
    time_limit: float = SEARCH_TIME_LIMIT,
) -> ScheduleResult:
    """Best ``a`` measurement times minimising the reduced objective, eq. (18).

    Parameters
    ----------
    model : DesignModel
    a : int
        Number of measurements.
    method : {"auto", "exhaustive", "branch_and_bound"}
        ``"exhaustive"`` evaluates all C(N, a) sets (vectorised);
        ``"branch_and_bound"`` is the compiled search of :mod:`._schedule_bb` (times fixed
        from the last backwards, bounded by measuring at every earlier step), exact when it
        finishes. ``"auto"`` uses exhaustive up to ``max_exhaustive`` sets.
    allowed : iterable of int, optional
        Steps at which the sensor may be used (default all of 0..N-1).
    gap, time_limit :
        The branch and bound stops once its best set is within ``gap`` of the optimum
        (0: exact) or after ``time_limit`` seconds; the result carries the proven
        ``lower_bound`` and the ``gap`` reached, and says which in ``message``.
    """
    a = model.check_measurement_count(a)
    steps = tuple(range(model.N)) if allowed is None else model.check_times(allowed, name="allowed steps")
    if a > len(steps):
        raise ModelError("measurements", f"{a} measurements but only {len(steps)} allowed steps")
    if method not in {"auto", "exhaustive", "branch_and_bound"}:
        raise ModelError("method", f"must be 'auto', 'exhaustive' or 'branch_and_bound', got {method!r}")
    if a == 0:
        cost = reduced_objective(model, ())
        return ScheduleResult((), cost, "exhaustive", 1, lower_bound=cost)
    from math import comb

    count = comb(len(steps), a)
    if method == "exhaustive" or (method == "auto" and count <= max_exhaustive):
        return _exhaustive(model, a, steps)
    return _branch_and_bound(model, a, steps, gap=gap, time_limit=time_limit)


def _exhaustive(model: DesignModel, a: int, steps: tuple[int, ...]) -> ScheduleResult:
    t0 = perf_counter()
    combos = np.array(list(combinations(steps, a)), dtype=int)
    masks = np.zeros((len(combos), model.N), dtype=bool)
    np.put_along_axis(masks, combos, True, axis=1)
    costs = np.empty(len(combos))
    for lo in range(0, len(combos), 20_000):
        costs[lo : lo + 20_000] = reduced_objective_batch(model, masks[lo : lo + 20_000])
    best = int(np.argmin(costs))
    times = tuple(int(t) for t in combos[best])
    cost = reduced_objective(model, times)
    return ScheduleResult(times, cost, "exhaustive", len(combos), lower_bound=cost, solve_time=perf_counter() - t0)


def _branch_and_bound(model: DesignModel, a: int, steps, *, gap: float, time_limit: float) -> ScheduleResult:
    """The compiled search in slices (Ctrl-C between them), with its certificate."""
    from ._schedule_bb import ScheduleSearch
    from ._tail_exact import run_in_slices

    t0 = perf_counter()
    allowed = np.zeros(model.N, dtype=bool)
    allowed[list(steps)] = True
    search = ScheduleSearch(model, a, allowed)
    state = search.start()
    best_times, f, i = state[5], state[6], state[7]
    bound, status = run_in_slices(
        lambda: search.run(state, gap, 20_000), f, time_limit=time_limit, open_bound=lambda: search.open_bound(state)
    )
    times = tuple(sorted(int(t) for t in best_times))
    cost = reduced_objective(model, times)
    reached = max(0.0, float(f[0]) - bound)  # in the search's own arithmetic
    bound = cost - reached
    message = {
        "optimal": "optimal over the allowed times",
        "within gap": f"within the gap {gap:g} of the optimum",
        "time limit": f"stopped at the time limit of {time_limit:g} s, {reached:.3g} from the proven bound",
    }[status]
    return ScheduleResult(
        times, cost, "branch_and_bound", int(i[1]), True, message, float(bound), reached, perf_counter() - t0
    )
