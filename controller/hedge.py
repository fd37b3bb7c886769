r"""Beyond the paper: hedged updates, an update per measurement whose early tails aim short of x_d.

An update that is not the last re-plans as if no later measurement came: eq. (7) aims the
tail at :math:`x_d`. Where the inputs can push one way only (a motor that can coast but not
brake), a later update cannot pull back an overshoot, so aiming the early tail at
:math:`x_d + \delta_i` leaves the later one room to correct either way. The shift
:math:`\delta_i` is chosen offline, per non-final update, for the expected closed-loop
cost; online the same exact tail solver runs with the target :math:`r = M\hat x + c + L\delta_i`
(:meth:`.tails.TailSolver.target_map`), so a device pays nothing more per update.

The expected cost of any causal policy with its last update at :math:`T_u` is
:math:`J(T) + E[\rho(\hat x(T_u))]` (eq. 18 plus the tail residual: the estimation error is
independent of everything the inputs depend on). With the design model as plant, the
filter's innovations :math:`\nu_i \sim N(0, S_i)` are independent, and :math:`\hat x` moves by
:math:`K_i\nu_i` at a measurement and by the applied input between (eqs. 3-5): the law of the
closed loop in the innovations alone (:class:`PolicyScore`), with common random numbers
per step across every policy it scores. The tails after an update do not depend on later
measurement times, so they are kept and reused while a later time is searched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kalman import covariance_history, gain
from .model import DesignModel
from .noise import gaussian_root
from .objective import reduced_objective
from .stats import mean_stderr
from .tails import tail_solver

__all__ = ["HEDGE_MAX_MEASUREMENTS", "HedgedPolicy", "PolicyScore", "aim_axes", "search_hedged"]

#: Most measurements whose times and shifts the hedged search moves one at a time.
HEDGE_MAX_MEASUREMENTS = 4

#: The shift grid along each axis: points across -span..span standard deviations, then one
#: zoom of ``AIM_ZOOM`` points across a grid step around the best.
AIM_GRID, AIM_SPAN, AIM_ZOOM = 9, 3.0, 5

#: A measurement before the last moves at most this many steps a round (each move re-solves
#: the long tails of its update); the last one tries every step after its neighbour.
TIME_WINDOW = 3

#: Rounds of the coordinate search (times, then shifts) at most.
MAX_ROUNDS = 4


class PolicyScore:
    r"""The expected closed-loop cost :math:`J(T) + E[\rho]` of the policy "measure at ``times``,
    update ``delay`` after each measurement, the update i aimed at :math:`x_d + \delta_i`", the
    last aimed at :math:`x_d`, from ``samples`` draws of the innovations.

    Every policy scored by one instance sees the same standard normal draws per step (the
    innovation of a measurement at step k is :math:`S_k^{1/2} z_k`): common random numbers."""

    def __init__(self, model: DesignModel, bits, *, delay: int = 0, samples: int = 500, seed: int = 0):
        self.model, self.delay, self.samples = model, int(delay), int(samples)
        self.bits = np.asarray(bits, dtype=np.int8)
        self.z = np.random.default_rng(seed).standard_normal((samples, model.N, model.n_outputs))
        self.solver = tail_solver(model)
        self._cache: dict = {}
        self.evaluations = 0

    def updates(self, times) -> tuple[int, ...]:
        return tuple(int(t) + self.delay for t in times)

    def residuals(self, times, aims) -> np.ndarray:
        """The residual at the last update, draw by draw (S,)."""
        m, times = self.model, tuple(int(t) for t in times)
        ups = self.updates(times)
        aims = [None if a is None or not np.any(a) else np.asarray(a, dtype=float) for a in aims]
        self.evaluations += 1
        hist = covariance_history(m, times)
        x = np.broadcast_to(m.x0, (self.samples, m.n_states)).copy()
        u = np.broadcast_to(self.bits, (self.samples, m.N)).copy()
        start, resume = 0, None
        keys = [self._key(times, aims, i, ups) for i in range(len(ups))]
        for i in reversed(range(len(ups) - 1)):
            if keys[i] in self._cache:
                x, u = self._cache[keys[i]]
                start, resume = ups[i], i
                break
        for k in range(start, m.N):
            if resume is None or k > start:
                if k in times:
                    P = hist.prior[k]
                    S = m.C @ P @ m.C.T + m.R
                    x = x + (self.z[:, k] @ gaussian_root(S).T) @ gain(P, m.C, m.R).T
                if k in ups:
                    i = ups.index(k)
                    if i == len(ups) - 1:
                        return self.solver.solve_batch(x, k).costs
                    u = u.copy()
                    u[:, k:] = self.solver.solve_batch(x, k, aim=aims[i]).bits
                    self._cache[keys[i]] = (x, u)
            x = m.step(x, m.inputs(u[:, k]))
        raise AssertionError("the last update lies outside the horizon")  # pragma: no cover - callers check

    def _key(self, times, aims, i, ups) -> tuple:
        seen = tuple(t for t in times if t <= ups[i])
        shifts = tuple(None if a is None else tuple(a) for a in aims[: i + 1])
        return seen, shifts

    def __call__(self, times, aims) -> tuple[float, float]:
        """(J + mean residual, its standard error)."""
        mean, se = mean_stderr(self.residuals(times, aims))
        return float(reduced_objective(self.model, times)) + mean, se


def aim_axes(model: DesignModel, times, i: int) -> np.ndarray:
    r"""Directions (columns, scaled by their standard deviations, largest first) in which to
    shift update i's target: the principal axes of how the later innovations move the final
    state, :math:`\sum_{l > i} A^{N - T_l} K_l S_l K_l' A^{N - T_l}{}'` (eqs. 3-5); what the later
    updates will learn and the hedge leaves them room to follow."""
    hist = covariance_history(model, times)
    cov = np.zeros((model.n_states, model.n_states))
    for T in times[i + 1 :]:
        P = hist.prior[T]
        K = gain(P, model.C, model.R)
        F = model.powers()[model.N - T] @ K
        cov += F @ (model.C @ P @ model.C.T + model.R) @ F.T
    root = gaussian_root(0.5 * (cov + cov.T))[:, ::-1]
    scale = np.linalg.norm(root, axis=0)
    return root[:, scale > 1e-6 * max(scale.max(initial=0.0), 1e-300)]


@dataclass(frozen=True)
class HedgedPolicy:
    """Times, updates (``delay`` after each) and the shift of x_d each update aims at (the last
    none), with the search's score on its own draws (``search_cost``, biased low by the search:
    the plan scores the policy again on independent draws) and the policies it scored."""

    times: tuple[int, ...]
    updates: tuple[int, ...]
    aims: np.ndarray  # (len(updates), n)
    search_cost: float
    evaluations: int


def _best_aim(score: PolicyScore, times, aims, i: int, best: float) -> tuple[list, float]:
    """Update i's shift searched along each axis of :func:`aim_axes` on a grid, then zoomed."""
    for axis in aim_axes(score.model, times, i).T:
        centre = np.array(aims[i], dtype=float)
        offsets = np.linspace(-AIM_SPAN, AIM_SPAN, AIM_GRID)
        for _ in range(2):
            found = None
            for s in offsets:
                trial = list(aims)
                trial[i] = centre + s * axis
                cost = score(times, trial)[0]
                if cost < best:
                    best, found = cost, trial
            if found is not None:
                aims = found
            step = offsets[1] - offsets[0]
            centre = np.array(aims[i], dtype=float)
            offsets = np.linspace(-step, step, AIM_ZOOM)
    return aims, best


def _best_time(score: PolicyScore, times, aims, i: int, best: float) -> tuple[tuple, float]:
    """Measurement i moved to every step between its neighbours (updates inside the horizon),
    within :data:`TIME_WINDOW` steps for all but the last."""
    N, d, now = score.model.N, score.delay, times[i]
    lo = times[i - 1] + 1 if i > 0 else 0
    hi = times[i + 1] - 1 if i + 1 < len(times) else N - 1 - d
    if i + 1 < len(times):
        lo, hi = max(lo, now - TIME_WINDOW), min(hi, now + TIME_WINDOW)
    for t in range(lo, hi + 1):
        if t == times[i]:
            continue
        trial = times[:i] + (t,) + times[i + 1 :]
        cost = score(trial, aims)[0]
        if cost < best:
            best, found = cost, trial
            times = found
    return times, best


def search_hedged(
    model: DesignModel, bits, start, *, delay: int = 0, samples: int = 500, seed: int = 0, move_times: bool = True
) -> HedgedPolicy:
    """The hedged policy from the measurement times ``start``: the times and each non-final
    update's shift searched one coordinate at a time (each time over the steps between its
    neighbours, each shift along :func:`aim_axes`), all on the common draws of one
    :class:`PolicyScore`, until a round changes nothing; ``move_times=False`` keeps the times
    (given ones) and searches the shifts alone."""
    score = PolicyScore(model, bits, delay=delay, samples=samples, seed=seed)
    times = tuple(int(t) for t in start)
    aims = [np.zeros(model.n_states) for _ in times]
    best = score(times, aims)[0]
    for _ in range(MAX_ROUNDS):
        before = (times, best)
        for i in range(len(times) if move_times else 0):
            times, best = _best_time(score, times, aims, i, best)
        for i in range(len(times) - 1):
            aims, best = _best_aim(score, times, aims, i, best)
        if before[0] == times and best >= before[1]:
            break
    arr = np.array(aims, dtype=float).reshape(len(times), model.n_states)
    arr[-1] = 0.0
    return HedgedPolicy(times, score.updates(times), arr, best, score.evaluations)
