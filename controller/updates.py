"""Step 3 of Section IV: the tail residual by Monte Carlo, the latest update time, multiple updates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kalman import covariance_history
from .model import DesignModel, ModelError
from .noise import draw_noise, gaussian
from .objective import reduced_objective
from .online import closed_loop
from .openloop import nominal_trajectory
from .stats import mean_stderr
from .tails import tail_solver

__all__ = [
    "TailResidual",
    "UpdatePlan",
    "all_updates",
    "estimate_distribution",
    "estimate_draws",
    "latest_update_time",
    "multiple_updates",
    "single_update",
    "tail_residual",
]


def estimate_distribution(model: DesignModel, bits, times, Tu: int) -> tuple[np.ndarray, np.ndarray]:
    r"""Mean and covariance of the estimate :math:`\hat x(T_u)` when no update precedes Tu.

    The inputs up to Tu are the nominal ones, so the state is Gaussian with the
    open-loop covariance :math:`\Sigma_k` and the mean of eq. (19); the estimate
    :math:`\hat x(T_{la}/T_{la})` is the conditional mean, with covariance
    :math:`\Sigma_{T_{la}} - P_{T_{la}/T_{la}}` (eqs. 20-21). Predicted to
    :math:`T_u \ge T_{la}` with the nominal inputs it keeps that covariance
    propagated by A.
    """
    times = model.check_times(times)
    if times and Tu < times[-1]:
        raise ModelError("Tu", f"update time {Tu} precedes the last measurement {times[-1]}")
    hist = covariance_history(model, times)
    open_hist = covariance_history(model, ())
    last = times[-1] if times else 0
    cov = open_hist.posterior[last] - hist.posterior[last] if times else np.zeros_like(model.P0)
    Ak = model.powers()[Tu - last]
    cov = Ak @ cov @ Ak.T
    mean = nominal_trajectory(model, bits)[Tu]
    return mean, 0.5 * (cov + cov.T)


def estimate_draws(
    model: DesignModel, bits, times, Tu: int, *, samples: int, rng: np.random.Generator | None = None
) -> np.ndarray:
    """``samples`` draws (S, n) of the estimate at Tu from :func:`estimate_distribution`
    (``rng`` default: seed 0); the draws :func:`tail_residual` solves."""
    rng = np.random.default_rng(0) if rng is None else rng
    mean, cov = estimate_distribution(model, bits, times, Tu)
    return mean + gaussian(rng, cov, (samples,))


@dataclass(frozen=True)
class TailResidual:
    r"""Monte Carlo estimate of the tail residual
    :math:`E\|A^{N-T_u}\hat x(T_u) + \sum_{i\ge T_u} A^{N-1-i} B u(i) - x_d\|^2_W` (Step 3)."""

    Tu: int
    mean: float
    stderr: float
    samples: int
    ip_solved: int


def tail_residual(
    model: DesignModel,
    bits,
    times,
    Tu: int,
    *,
    samples: int = 1000,
    rng: np.random.Generator | None = None,
    gap: float | None = None,
) -> TailResidual:
    """Step 3, Case 1: draw the estimate at Tu from its distribution and solve each tail
    (exactly, or a long one within ``gap``: see :meth:`.tails.TailSolver.solve_batch`)."""
    xs = estimate_draws(model, bits, times, Tu, samples=samples, rng=rng)
    costs = tail_solver(model).solve_batch(xs, Tu, gap=gap).costs
    return TailResidual(Tu, *mean_stderr(costs), samples, samples)


def latest_update_time(
    model: DesignModel, bits, times, *, rel_tol: float = 0.01, samples: int = 1000, seed: int = 0
) -> tuple[int | None, dict[int, TailResidual]]:
    """The latest Tu >= T_la whose tail residual stays below ``rel_tol`` times the reduced objective.

    Scans Tu = T_la .. N-1 (common random numbers: the same seed at every Tu) and
    stops at the first Tu that exceeds the threshold; returns (Tu or None, residuals).
    """
    times = model.check_times(times)
    J = reduced_objective(model, times)
    start = times[-1] if times else 0
    residuals: dict[int, TailResidual] = {}
    latest = None
    for Tu in range(start, model.N):
        rng = np.random.default_rng(seed)
        res = tail_residual(model, bits, times, Tu, samples=samples, rng=rng, gap=VERIFY_GAP * rel_tol * J)
        residuals[Tu] = res
        if res.mean > rel_tol * J:
            break
        latest = Tu
    return latest, residuals


@dataclass(frozen=True)
class UpdatePlan:
    """Update times chosen by Step 3 (Case 1 or the multiple-update algorithm of Case 2)."""

    times: tuple[int, ...]
    residual: float
    residual_stderr: float
    threshold: float
    assumption_holds: bool
    history: tuple = ()
    ip_solved: int = 0
    message: str = ""
    searched: tuple = ()  # Case 2's tries: (update times, mean residual, integer programs) each


#: The plan of a motion without measurements: nothing to update.
NO_UPDATE = UpdatePlan((), 0.0, 0.0, 0.0, True, message="no measurement: open loop")


#: Step 3 solves its Monte Carlo tails to within this fraction of the decision threshold
#: (rel_tol x J): a millionth of what could change a decision. Tails up to
#: :data:`.tails.EXACT_TAIL_LENGTH` inputs are exact anyway; longer ones would otherwise be
#: proven to 1e-9 x trace(W P_N) each, tens of ms apiece at N = 100.
VERIFY_GAP = 1e-6


def _mc_final_residual(model, bits, times, updates, draws, threshold) -> tuple[float, float, int]:
    """Closed-loop Monte Carlo: the mean (and standard error) of the residual at the last update."""
    res = closed_loop(model, bits, times, updates, draws, tail_gap=VERIFY_GAP * threshold)
    return (*mean_stderr(res.tail_residual[updates[-1]]), res.ip_solved)


def _check_horizon(model: DesignModel, Tu: int) -> None:
    if Tu >= model.N:
        raise ModelError("computation delay", f"update at {Tu} is outside the horizon N = {model.N}")


def single_update(
    model: DesignModel, bits, times, *, delay: int = 0, rel_tol: float = 0.01, samples: int = 1000, seed: int = 0
) -> UpdatePlan:
    """Step 3, Case 1: one update at T_la + delay, checked with :func:`tail_residual`."""
    Tu = times[-1] + delay
    _check_horizon(model, Tu)
    threshold = rel_tol * reduced_objective(model, times)
    rng = np.random.default_rng(seed)
    res = tail_residual(model, bits, times, Tu, samples=samples, rng=rng, gap=VERIFY_GAP * threshold)
    holds = res.mean <= threshold
    msg = "assumption (12) holds" if holds else "assumption (12) fails at the single update"
    return UpdatePlan((Tu,), res.mean, res.stderr, threshold, holds, (((Tu,), res.mean),), res.ip_solved, msg)


def all_updates(
    model: DesignModel, bits, times, *, delay: int = 0, rel_tol: float = 0.01, samples: int = 1000, seed: int = 0
) -> UpdatePlan:
    """An update after every measurement, the residual at the last from closed-loop Monte Carlo."""
    ups = tuple(t + delay for t in times)
    _check_horizon(model, ups[-1])
    threshold = rel_tol * reduced_objective(model, times)
    draws = draw_noise(model, np.random.default_rng(seed), samples)
    mean, se, ip = _mc_final_residual(model, bits, times, ups, draws, threshold)
    holds = mean <= threshold
    msg = "assumption (12) holds" if holds else "assumption (12) fails at the final update"
    return UpdatePlan(ups, mean, se, threshold, holds, ((ups, mean),), ip, msg)


def multiple_updates(
    model: DesignModel, bits, times, *, delay: int = 0, rel_tol: float = 0.01, samples: int = 1000, seed: int = 0
) -> UpdatePlan:
    """Step 3: check the assumption at the last update and add updates where it fails.

    Case 1: a single update at T_la + delay; accepted if the tail residual is at
    most ``rel_tol`` times the reduced objective. Case 2 (the paper's algorithm):
    otherwise, working backwards from the final measurement, add the latest
    earlier update whose own residual is negligible (or, if none is, the update
    right after the latest earlier measurement) and re-check the residual at the
    final update, until it holds or there are as many updates as measurements
    (more updates than measurements bring no new information). Residuals come
    from closed-loop Monte Carlo on the design model with common random numbers.
    """
    times = model.check_times(times)
    if not times:
        return NO_UPDATE
    if times[-1] + delay >= model.N:
        raise ModelError("delay", f"the update at {times[-1]} + {delay} falls outside the horizon N = {model.N}")
    threshold = rel_tol * reduced_objective(model, times)
    draws = draw_noise(model, np.random.default_rng(seed), samples)
    updates, history, ip, searched = [times[-1] + delay], [], 0, []
    while True:
        ups = tuple(sorted(updates))
        mean, se, n_ip = _mc_final_residual(model, bits, times, ups, draws, threshold)
        ip += n_ip
        history.append((ups, mean))
        if mean <= threshold:
            msg = "assumption (12) holds at the final update"
            return UpdatePlan(ups, mean, se, threshold, True, tuple(history), ip, msg, tuple(searched))
        earlier = [t for t in times if t + delay < min(updates)]
        if len(updates) >= len(times) or not earlier:
            msg = (
                f"assumption (12) fails: tail residual {mean:.4g} > {threshold:.4g} even with updates using "
                "every measurement; the separation is not exact here and a combined Monte Carlo optimisation "
                "of update times would be needed"
            )
            return UpdatePlan(ups, mean, se, threshold, False, tuple(history), ip, msg, tuple(searched))
        chosen, tried = _latest_negligible_update(model, bits, times, updates, earlier, delay, threshold, draws)
        ip += sum(t[2] for t in tried)
        searched += tried
        updates.append(chosen)


def _latest_negligible_update(model, bits, times, updates, earlier, delay, threshold, draws) -> tuple[int, list]:
    """Case 2's search: the latest update before the earliest so far whose own residual is
    negligible, or else the update right after the latest earlier measurement; and the
    tries, (update times, mean residual, integer programs) each."""
    tried = []
    for Tu in reversed(range(earlier[0] + delay, min(updates))):  # latest first
        cand = tuple(sorted([u for u in updates if u < Tu] + [Tu]))
        mean, _, n_ip = _mc_final_residual(model, bits, [t for t in times if t + delay <= Tu], cand, draws, threshold)
        tried.append((cand, mean, n_ip))
        if mean <= threshold:
            return Tu, tried
    return earlier[-1] + delay, tried
