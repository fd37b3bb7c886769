"""Beyond the paper: the nominal sequence and the measurement times chosen for the expected closed-loop cost."""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from time import perf_counter

import numpy as np

from ._tail_exact import QUICK_TAIL_LENGTH, enumerate_sums
from .kalman import covariance_history, gain
from .model import DesignModel, ModelError
from .noise import gaussian_root, normal_cdf
from .objective import reduced_objective
from .openloop import open_loop_plan
from .stats import mean_stderr
from .tails import TailSolver, nearest_subset_sum, tail_solver
from .updates import estimate_distribution, estimate_draws

__all__ = [
    "ClosedLoopFloor",
    "ClosedLoopSchedule",
    "choose_nominal_sequence",
    "closed_loop_floor",
    "closed_loop_schedule",
    "residual_floor",
]


#: Tails longer than this are scored with control variates (:func:`_residual_estimate`):
#: up to it an exact tail costs microseconds, beyond it up to a millisecond near the edge.
CHEAP_TAIL_LENGTH = QUICK_TAIL_LENGTH


#: The relaxed criterion's refinement draws, in multiples of the grid's (a smooth function).
RELAXED_FINE_SHARE = 5

#: A long tail's set score solves one draw in this many exactly (:func:`_residual_estimate`).
SCORE_EXACT_SHARE = 8

#: Exact tails longer than this cost tens of microseconds a draw (a 23-input tail of a 3-state
#: hot plate: 90-260 us; 4 states and a target out of reach: 500 us; the paper's 9: about
#: 1 us). There a set's score (:func:`_residual_estimate`) solves one draw in
#: :data:`SCORE_EXACT_SHARE` exactly, the relaxed bound a control variate for the rest, and
#: :func:`choose_nominal_sequence` screens each grid by the relaxed bound on its draws (common
#: random numbers), evaluates the grid's best, refines (at most
#: :data:`COSTLY_REFINE_EVALUATIONS` steps) and chooses among the sequences with one exact
#: draw in :data:`SCREEN_SHARE`, and scores the choice on one in :data:`SCREEN_SHARE` of the
#: independent draws (the standard error says what that leaves).
FINE_TAIL_LENGTH, SCREEN_SHARE, COSTLY_REFINE_EVALUATIONS = 12, 8, 60


def _residual_estimate(solver: TailSolver, xs: np.ndarray, Tu: int, exact: int) -> tuple[float, float]:
    r"""The expected tail residual :math:`E[\rho(\hat x(T_u))]` from the draws ``xs``: (estimate,
    standard error), never below :func:`_residual_bound` of the same draws.

    A tail of at most :data:`FINE_TAIL_LENGTH` inputs is solved exactly for every draw. A
    longer one uses the relaxed bound :math:`\ell \le \rho` (:meth:`.tails.TailSolver.bound_batch`)
    as a control variate: :math:`\bar\ell_A + \overline{(\rho - \ell)}_B` over disjoint parts of
    the draws, B the first ``exact`` of them, unbiased, and at least :math:`\bar\ell_A` since
    :math:`\rho \ge \ell` draw by draw. Where the tail's reachable points are dense (long
    tails) :math:`\rho - \ell` is the small integrality gap, and a few exact tails carry it.
    """
    if _all_exact(solver, xs, Tu, exact):
        return mean_stderr(solver.solve_batch(xs, Tu).costs)
    head, rest = xs[:exact], xs[exact:]
    ell = solver.bound_batch(rest, Tu)
    diff = solver.solve_batch(head, Tu).costs - solver.bound_batch(head, Tu)
    (m1, e1), (m2, e2) = mean_stderr(ell), mean_stderr(diff)
    return m1 + m2, float(np.hypot(e1, e2))


def _all_exact(solver: TailSolver, xs: np.ndarray, Tu: int, exact: int) -> bool:
    return solver.model.N - Tu <= FINE_TAIL_LENGTH or exact >= len(xs)


def _residual_bound(solver: TailSolver, xs: np.ndarray, Tu: int, exact: int) -> float:
    """A lower bound of :func:`_residual_estimate` on these draws, without its exact tails: the
    mean relaxed bound of the draws it solves exactly, or of those it does not."""
    part = xs if _all_exact(solver, xs, Tu, exact) else xs[exact:]
    return float(solver.bound_batch(part, Tu).mean())


class _ResidualCriterion:
    r"""F(m) = E_z[rho(m + z)]: the expected exact tail residual at Tu for estimates m + z,
    z ~ N(0, cov) drawn from one generator (common draws within one criterion); ``relaxed``
    replaces rho by its relaxed bound (convex in m: the distance to a zonotope)."""

    def __init__(self, solver: TailSolver, Tu: int, root: np.ndarray, rng: np.random.Generator):
        self.solver, self.Tu, self.root, self.rng = solver, Tu, root, rng

    def _draws(self, count: int) -> np.ndarray:
        return self.rng.standard_normal((count, self.root.shape[0])) @ self.root.T

    def with_draws(self, count: int, *, relaxed: bool = False, screen: int = 0):
        """F on ``count`` fresh common draws; with ``screen``, (F, F on the first ``screen`` of them)."""
        z = self._draws(count)
        if relaxed:
            F = lambda m, z=z: float(self.solver.bound_batch(np.asarray(m) + z, self.Tu).mean())  # noqa: E731
        else:
            F = lambda m, z=z: float(self.solver.solve_batch(np.asarray(m) + z, self.Tu).costs.mean())  # noqa: E731
        return (F, lambda m: F(m, z[:screen])) if screen else F

    def with_control_variate(self, count: int, exact: int):
        """F on ``count`` fresh common draws, ``exact`` of them solved exactly and the rest
        through the relaxed bound (:func:`_residual_estimate`, unbiased); and the relaxed F
        on the same draws (microseconds a draw: a screen)."""
        z = self._draws(count)
        bound = lambda m: float(self.solver.bound_batch(np.asarray(m) + z, self.Tu).mean())  # noqa: E731
        return (lambda m: _residual_estimate(self.solver, np.asarray(m) + z, self.Tu, exact)[0]), bound

    def with_draws_and_stderr(self, count: int, exact: int):
        """(estimate, standard error) of F on ``count`` fresh draws, ``exact`` of them solved
        exactly for a long tail (:func:`_residual_estimate`)."""
        z = self._draws(count)
        return lambda m: _residual_estimate(self.solver, np.asarray(m) + z, self.Tu, exact)


def _counted(F, progress, what: str):
    """F, telling ``progress`` how many times it was evaluated (``what``: the stage)."""
    if progress is None:
        return F
    count = [0]

    def counted(m):
        count[0] += 1
        progress(f"{what}, {count[0]} evaluations")
        return F(m)

    return counted


def _grid_search(
    F, m0: np.ndarray, axes: np.ndarray, *, grid: int, span: float, zoom: int = 1, screen=None
) -> tuple[np.ndarray, float]:
    """The best mean (and its F) on a grid along the two principal axes of the estimate's
    spread, offsets -span..span in ``grid`` points, then ``zoom`` times again on a grid as
    fine across one step of the last around its best (a 9-point grid zoomed once resolves
    span / 16 with 162 evaluations, where a 21-point grid resolves span / 10 with 441). An
    axis the estimate does not spread along (one measured output: a rank-one spread) is no
    grid axis. ``screen``: a cheaper F on a part of the same draws (common random numbers);
    each grid's points are screened by it and only its ``grid`` best evaluated by F."""
    length = np.linalg.norm(axes, axis=0)
    axes = axes[:, length > 1e-6 * max(float(length.max(initial=0.0)), 1e-300)][:, :2]
    best_m, best_F = m0, F(m0)
    centre, width = m0, span
    for _ in range(zoom + 1):
        offsets = np.linspace(-width, width, grid)
        second = offsets if axes.shape[1] >= 2 else [0.0]
        points = [
            centre + (axes[:, 0] * a if axes.shape[1] else 0.0) + (axes[:, 1] * b if axes.shape[1] >= 2 else 0.0)
            for a in offsets
            for b in second
        ]
        if screen is not None and len(points) > grid:
            kept = np.argsort([screen(m) for m in points], kind="stable")[:grid]
            points = [points[i] for i in sorted(kept)]
        for m in points:
            f = F(m)
            if f < best_F:
                best_m, best_F = m, f
        centre, width = best_m, 2.0 * width / (grid - 1)
    return best_m, best_F


def _refine(F, m: np.ndarray, scale: np.ndarray, *, fatol: float, maxfev: int = 200) -> np.ndarray:
    """Nelder-Mead from m in the coordinates m + s * scale, at most ``maxfev`` evaluations."""
    from scipy.optimize import minimize

    n = len(m)
    res = minimize(
        lambda s: F(m + s * scale),
        np.zeros(n),
        method="Nelder-Mead",
        options={
            "xatol": 1e-2,
            "fatol": fatol,
            "maxfev": maxfev,
            "initial_simplex": np.vstack([np.zeros(n), 0.25 * np.eye(n)]),
        },
    )
    return m + res.x * scale


def prefix_columns(model: DesignModel, T: int) -> tuple[np.ndarray, np.ndarray]:
    """The nominal state at step T as ``free + cols.T @ prefix`` for the bits u(0..T-1) (eq. 1,
    w = 0): ``cols[i]`` is what input i switched ON adds, ``free`` the state with all OFF
    (T = 0: no inputs, ``cols`` of shape (0, n), ``free`` = x0)."""
    P, B, n = model.powers(), model.B[:, 0], model.n_states
    cols = np.array([P[T - 1 - i] @ B * (model.levels[1] - model.levels[0]) for i in range(T)]).reshape(T, n)
    free = model.x0 @ P[T].T + sum((P[T - 1 - i] @ model.drift(0) for i in range(T)), np.zeros(n))
    return cols, free


def _sequence_reaching(model: DesignModel, solver: TailSolver, m: np.ndarray, Tu: int):
    """The prefix u(0..Tu-1) whose nominal state is nearest m (in the metric that maps it to the
    final error, exact subset sum), then that state's optimal tail; returns (bits, state reached)."""
    Mfin = model.weight_factor() @ model.powers()[model.N - Tu]
    cols, free = prefix_columns(model, Tu)
    prefix = _nearest_prefix(model, cols @ Mfin.T, Mfin @ (m - free))
    reached = free + cols.T @ prefix
    tail = solver.solve(reached, Tu).bits
    return np.concatenate([prefix, tail]).astype(np.int8), reached


def _nearest_prefix(model: DesignModel, G: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The prefix bits nearest ``target``: exact up to :data:`.tails.EXACT_TAIL_LENGTH` inputs,
    beyond within the default gap (:func:`.openloop.default_gap`) by the certified search in
    slices (a prefix of 90 inputs has no exact answer in reasonable time, and Ctrl-C must be heard)."""
    from ._tail_exact import SEARCH_TIME_LIMIT, ExactTailKernel
    from .openloop import default_gap
    from .tails import EXACT_TAIL_LENGTH

    if G.shape[0] <= EXACT_TAIL_LENGTH:
        return nearest_subset_sum(G, target)[0]
    return ExactTailKernel(G).search(target, gap=default_gap(model), time_limit=SEARCH_TIME_LIMIT).bits


def choose_nominal_sequence(
    model: DesignModel,
    times,
    Tu: int,
    *,
    samples: int = 100_000,
    seed: int = 0,
    grid: int = 9,
    span: float = 3.0,
    zoom: int = 1,
    coarse_samples: int = 2000,
    exact_samples: int = 2000,
    bits0=None,
    progress=None,
) -> dict:
    r"""Choose the nominal sequence for the expected closed-loop cost with one update at Tu.

    With a single update after the last measurement the final error splits into
    two independent parts, so :math:`E\|x(N) - x_d\|^2_W = J + E[\rho(\hat x(T_u))]`:
    the reduced objective J (fixed by the measurement times) plus the expected
    tail residual :math:`\rho`, whose law depends on the nominal sequence only
    through the mean :math:`m` of :math:`\hat x(T_u)` (its covariance is fixed,
    eqs. 19-21). The criterion :math:`F(m) = E_z[\rho(m + z)]` needs no
    closed-loop simulation: exact tails for Gaussian draws z. It is minimised
    first on a grid along the principal axes of the estimate's spread, zoomed in ``zoom``
    times (``coarse_samples`` common draws, :func:`_grid_search`), then by Nelder-Mead
    with ``samples`` common draws, which keeps the optimiser from fitting the noise of a
    small sample. A tail longer than :data:`CHEAP_TAIL_LENGTH` inputs is searched on its
    relaxed bound instead (the distance to the zonotope of the tail, convex in m,
    microseconds a draw where an exact tail near the edge takes up to a millisecond), the
    refinement on :data:`RELAXED_FINE_SHARE` times ``coarse_samples`` draws; its reachable
    points are dense, so the two criteria differ by a small integrality gap.
    The prefix u(0..Tu-1) whose nominal state is nearest the best mean (in the metric that
    maps it to the final error, exact subset sum), with that mean's optimal tail, competes
    on the fine draws with the one nearest the grid's best and the default sequence (the
    optimiser knows nothing of which means a prefix can reach). The returned ``criterion``
    is re-estimated on ``samples`` independent draws (for a long tail ``exact_samples`` of
    them exact, :func:`_residual_estimate`). ``bits0``: the default sequence (None: Step 1's,
    :func:`.openloop.open_loop_plan`; a caller that has it passes it, since a long horizon's
    certified open loop can take a minute). ``progress(text)`` hears each evaluation.
    """
    times = model.check_times(times)
    bits0 = open_loop_plan(model).bits if bits0 is None else np.asarray(bits0, dtype=np.int8)
    m0, cov = estimate_distribution(model, bits0, times, Tu)
    root, solver = gaussian_root(cov), tail_solver(model)
    criterion = _ResidualCriterion(solver, Tu, root, np.random.default_rng(seed))
    relaxed = model.N - Tu > CHEAP_TAIL_LENGTH
    axes = root[:, ::-1]
    coarse, screen, refine, fine, maxfev, check_samples = _criteria(
        criterion, relaxed, model.N - Tu, samples, coarse_samples, progress
    )
    grid_m, best_F = _grid_search(coarse, m0, axes, grid=grid, span=span, zoom=zoom, screen=screen)
    best_m = _refine(refine, grid_m, np.abs(axes[:, 0]) + 1e-300, fatol=1e-3 * best_F, maxfev=maxfev)
    options = [_sequence_reaching(model, solver, m, Tu) for m in (best_m, grid_m)] + [(bits0, m0)]
    bits, m_reached = min(options, key=lambda option: fine(option[1]))
    F_check = criterion.with_draws_and_stderr(check_samples, exact_samples)  # independent draws: unbiased
    (crit, stderr), (crit0, _), J = F_check(m_reached), F_check(m0), reduced_objective(model, times)
    chosen = {"bits": bits, "criterion": crit, "mean": m_reached, "expected_cost": J + crit, "stderr": stderr}
    default = {"criterion_default": crit0, "default_bits": bits0, "expected_cost_default": J + crit0}
    return {**chosen, **default, "reduced_cost": J, "Tu": Tu, "relaxed": relaxed}


def _criteria(criterion: _ResidualCriterion, relaxed: bool, tail: int, samples: int, coarse_samples: int, progress):
    """The estimates of F :func:`choose_nominal_sequence` uses for a tail of ``tail`` inputs:
    (grid, grid screen or None, refinement, choice, refinement steps, check draws)."""
    if not relaxed and tail > FINE_TAIL_LENGTH:  # one exact draw in SCREEN_SHARE, the bound a control variate
        coarse, screen = criterion.with_control_variate(coarse_samples, max(1, coarse_samples // SCREEN_SHARE))
        coarse, screen = _counted(coarse, progress, "grid"), _counted(screen, progress, "screen")
        return coarse, screen, coarse, coarse, COSTLY_REFINE_EVALUATIONS, max(coarse_samples, samples // SCREEN_SHARE)
    fine_samples = min(samples, RELAXED_FINE_SHARE * coarse_samples) if relaxed else samples
    coarse, fine = (
        _counted(criterion.with_draws(n, relaxed=relaxed), progress, what)
        for n, what in ((coarse_samples, "grid"), (fine_samples, "refinement"))
    )
    return coarse, None, fine, fine, 200, samples


@dataclass(frozen=True)
class ClosedLoopSchedule:
    """Measurement times, update and nominal sequence chosen for the expected closed-loop cost.

    ``expected_cost`` = ``reduced_cost`` + ``residual`` (eq. 16 plus the expected tail
    residual), with ``stderr`` its Monte Carlo standard error on independent draws;
    ``scored`` sets were scored, ``search`` says how the search ended."""

    times: tuple[int, ...]
    Tu: int
    bits: np.ndarray
    expected_cost: float
    reduced_cost: float
    residual: float
    candidates: tuple = ()
    stderr: float = 0.0
    scored: int = 0
    search: str = ""
    search_s: float = 0.0  # seconds scoring sets of times
    nominal_s: float = 0.0  # seconds choosing the candidates' nominal sequences


def _schedule_search(model: DesignModel, a: int, delay: int):
    """The compiled measurement-time search over the steps whose update (``delay`` later)
    stays in the horizon."""
    from ._schedule_bb import ScheduleSearch

    allowed = np.zeros(model.N, dtype=bool)
    allowed[: model.N - delay] = True
    return ScheduleSearch(model, a, allowed)


def _quiet(_text: str) -> None:
    pass


def _scored_sets(model, a, delay, bits0, samples, seed, max_sets, *, top=1, progress=_quiet):
    r"""The sets of times with J below the best score J + E[rho] (``samples`` common draws of the
    estimate, exact tails; a tail longer than :data:`FINE_TAIL_LENGTH` with control variates,
    one draw in :data:`SCORE_EXACT_SHARE` exact, see :func:`_residual_estimate`), the ``top``
    best of them scored, found without scoring most of them.

    Two lower bounds of a set's score, each cheaper than the score: J itself (the residual is
    >= 0, so no set with J above the best score can win), and J + the bound of
    :func:`_residual_estimate` on the same draws (each tail's distance to the zonotope of its
    inputs, microseconds a draw, :meth:`.tails.TailSolver.bound_batch`). The sets are listed
    in increasing J below a rising threshold, up to the best score (the compiled branch and
    bound of :mod:`._schedule_bb`; a cap, if reached, cuts the highest J, never an arbitrary
    part); each listed set is bounded, and scored in increasing bound while its bound is
    below the ``top``-th best score, which only falls. Since bound <= score on the same
    draws, no set left unscored could have been among the ``top`` best of those listed:
    the result is the one scoring them all would give. Returns (scores sorted, sets scored,
    sets bounded, complete)."""
    search = _schedule_search(model, a, delay)
    solver = tail_solver(model)
    J_min = search.least_cost()  # the least J first, by the same tables that list the sets below
    step = 1e-3 * abs(J_min) + 1e-12  # thresholds J_min + step, + 2 step, + 4 step, ...
    threshold, scored, bounded, pending = J_min + step, {}, set(), []
    exact = max(1, samples // SCORE_EXACT_SHARE)

    def cut() -> float:  # the top-th best score so far: what a set must beat to be a candidate
        return sorted(v[0] for v in scored.values())[top - 1] if len(scored) >= top else np.inf

    def best() -> float:  # the best score so far: what a set's J must beat to be listed
        return min((v[0] for v in scored.values()), default=np.inf)

    def draws(key):
        return estimate_draws(model, bits0, key, key[-1] + delay, samples=samples, rng=np.random.default_rng(seed))

    def score_below(limit: float) -> None:
        while pending and pending[0][0] < min(cut(), limit):
            _, key, J = heapq.heappop(pending)
            Tu = key[-1] + delay
            scored[key] = (J + _residual_estimate(solver, draws(key), Tu, exact)[0], key, Tu)
            progress(
                f"{len(bounded)} sets bounded, {len(scored)} scored, best {best():.6g}, all with J < {limit:.6g} listed"
            )

    while True:
        sets, costs, total = search.below(min(threshold, best()), cap=max_sets)
        for times, J in zip(sets, costs, strict=True):
            key = tuple(int(t) for t in times)
            if key not in bounded:
                bounded.add(key)
                bound = float(J) + _residual_bound(solver, draws(key), key[-1] + delay, exact)
                heapq.heappush(pending, (bound, key, float(J)))
        score_below(threshold)  # a set not listed yet has bound >= J >= threshold
        if total > max_sets or len(bounded) > max_sets:  # cut: the best of those listed (the least J)
            score_below(np.inf)
            return sorted(scored.values()), len(scored), len(bounded), False
        if threshold >= best():
            score_below(np.inf)  # every set with J below the best is listed
            return sorted(scored.values()), len(scored), len(bounded), True
        step *= 2
        threshold = J_min + step


def closed_loop_schedule(
    model: DesignModel,
    a: int,
    *,
    delay: int = 0,
    samples: int = 2000,
    seed: int = 0,
    top: int = 5,
    max_sets: int = 20_000,
    nominal_samples: int = 100_000,
    bits0=None,
    progress=None,
) -> ClosedLoopSchedule:
    r"""Step 2 with the input constraint inside: the times that minimise the expected closed-loop cost.

    The reduced objective (eq. 18) assumes the tails cancel the projected error,
    assumption (12). Where that fails (the high-disturbance case, whose best times
    (18, 24) leave one or two inputs to act), the paper calls for a combined
    optimisation. With one update at :math:`T_u = T_{la} + T_d` the expected cost
    is exactly :math:`J(T) + E[\rho(\hat x(T_u))]` (the estimation error is
    independent of the estimate), so every set of times is scored by that sum:
    the residual from the estimate's analytic law and exact tails (``samples``
    common draws), no closed-loop simulation. Since :math:`J(T)` is a lower bound of
    the score, only the sets whose J is below the best score are scored (see
    :func:`_scored_sets`; at most ``max_sets``, else the search says it stopped). The
    ``top`` best sets then get their nominal sequence chosen by
    :func:`choose_nominal_sequence` (those whose J cannot beat the best found are
    skipped, :func:`_best_candidate`), and the lowest expected cost wins; its standard
    error comes from the same independent draws. ``progress(text)``, if given, hears how
    the search goes (sets scored, best score, the J every listed set is below). ``bits0``:
    the nominal sequence the sets are scored with (None: Step 1's, eq. 17).
    """
    say = progress or _quiet
    a = model.check_measurement_count(a)
    if a == 0:
        raise ModelError("measurements", "a closed-loop schedule needs at least one measurement")
    bits0 = open_loop_plan(model).bits if bits0 is None else np.asarray(bits0, dtype=np.int8)
    t0 = perf_counter()
    scored, count, bounded, complete = _scored_sets(
        model, a, delay, bits0, samples, seed, max_sets, top=top, progress=say
    )
    search_s = perf_counter() - t0
    c, times, Tu, candidates, skipped = _best_candidate(
        model, scored[:top], samples=nominal_samples, seed=seed, say=say, scored=count, bits0=bits0
    )
    search = f"J-ordered, {bounded} sets bounded, {count} scored"
    search += f", {skipped} of {len(scored[:top])} candidates skipped by their J and residual floor" if skipped else ""
    search += "" if complete else f", stopped at max_sets = {max_sets}"
    nominal_s = perf_counter() - t0 - search_s
    parts = (c["bits"], c["expected_cost"], c["reduced_cost"], c["criterion"], tuple(candidates), c["stderr"])
    return ClosedLoopSchedule(tuple(times), Tu, *parts, count, search, search_s, nominal_s)


def _best_candidate(model, top_sets, *, samples, seed, say, scored, bits0):
    """The candidate sets' nominal sequences (:func:`choose_nominal_sequence`), the lowest
    expected cost winning. They are taken in increasing J (eq. 18: with the residual >= 0, a
    bound of every causal policy with those times), and one whose J, or J plus
    :func:`residual_floor` (the bound of every causal policy's residual), is no lower than
    the best expected cost found cannot win and is skipped. Returns (choice, times, Tu,
    ((times, Tu, expected cost) of those chosen), skipped)."""
    floors = sorted((reduced_objective(model, t), t, Tu) for _, t, Tu in top_sets)
    best, candidates = None, []
    for i, (J, times, Tu) in enumerate(floors):
        if best is not None and J >= best[0]["expected_cost"]:
            continue
        if best is not None:  # J + the floor of every causal policy's residual with these times
            enough = best[0]["expected_cost"] - J
            if residual_floor(model, times, delay=Tu - times[-1], enough=enough) >= enough:
                continue
        step = f"{scored} sets scored; nominal sequence {i + 1}/{len(floors)} {times}"
        c = choose_nominal_sequence(
            model, times, Tu, samples=samples, seed=seed, bits0=bits0, progress=lambda t, step=step: say(f"{step}, {t}")
        )
        candidates.append((times, Tu, c["expected_cost"]))
        if best is None or c["expected_cost"] < best[0]["expected_cost"]:
            best = (c, times, Tu)
    return (*best, tuple(candidates), len(floors) - len(candidates))


#: Standard deviations around the shift within which :func:`_quantization_error` sums intervals.
QUANTIZATION_WINDOW = 9.0

#: Tails longer than this get only the zonotope's bound in :func:`residual_floor`, not
#: the quantisation of their 2^m reachable points (with that many it adds little).
FLOOR_MAX_TAIL = 12


def _quantization_error(mu: np.ndarray, c: np.ndarray, sigma: float, window: float = QUANTIZATION_WINDOW) -> np.ndarray:
    r""":math:`E[\min_k (X - c_k)^2]`, :math:`X \sim N(\mu, \sigma^2)`, for each ``mu``; ``c``
    sorted and distinct. Each point owns the interval between the midpoints to its
    neighbours, and :math:`\int_a^b (z + d)^2 \varphi(z) dz = (1 + d^2)\Delta\Phi
    - [z \varphi(z)]_a^b - 2 d [\varphi(z)]_a^b` in standard units. Only the intervals that
    reach within ``window`` standard deviations of mu are summed: the others' terms are
    nonnegative (below 1e-18 of the probability at 9), so the value is a lower bound of the
    exact one, as the grid of :func:`_least_quantization_error` needs, and costs a window of
    points per shift, not all (``window = inf``: the exact value)."""
    mid = 0.5 * (c[1:] + c[:-1])
    first = np.searchsorted(mid, mu - window * sigma)  # the interval holding mu - window sigma
    last = np.searchsorted(mid, mu + window * sigma)
    width = int((last - first).max()) + 1
    edges = np.r_[-np.inf, mid, np.inf]
    j = np.minimum(first[:, None] + np.arange(width + 1)[None, :], len(edges) - 1)  # each edge once
    z = (edges[j] - mu[:, None]) / sigma  # interval first + i is [z_i, z_i+1]
    finite = np.isfinite(z)
    zf = np.where(finite, z, 0.0)
    pdf = np.where(finite, np.exp(-0.5 * zf * zf), 0.0) / np.sqrt(2.0 * np.pi)
    cdf, zpdf = normal_cdf(z), zf * pdf
    k = j[:, :-1]
    valid = first[:, None] + np.arange(width)[None, :] <= last[:, None]
    d = (mu[:, None] - c[np.minimum(k, len(c) - 1)]) / sigma
    each = (1.0 + d * d) * np.diff(cdf, axis=1) - np.diff(zpdf, axis=1) - 2.0 * d * np.diff(pdf, axis=1)
    return sigma**2 * np.where(valid, each, 0.0).sum(axis=1)


def _slab_floor(cov_r: np.ndarray, G: np.ndarray) -> float:
    r"""A lower bound of :math:`E[\operatorname{dist}(r_0 + \xi, Z)^2]` over every shift
    :math:`r_0`, for :math:`\xi \sim N(0, \Sigma_r)` and Z the zonotope of the rows of G
    (the tail's inputs relaxed to [0, 1], so every binary tail lies in it).

    Along a unit direction u, Z projects into an interval of width :math:`w_u = \sum_i |u
    \cdot g_i|` and :math:`u \cdot \xi \sim N(0, \sigma_u^2)`, :math:`\sigma_u^2 = u^T
    \Sigma_r u`; the distance is at least the distance of the projections, and the expected
    squared distance of a Gaussian to an interval is least when the two are centred (convex
    and even in the shift), where it is :math:`2\sigma_u^2[(1 + a^2)(1 - \Phi(a)) - a\varphi(a)]`
    with :math:`a = w_u / 2\sigma_u`: exact, no grid. The bound is the largest over the
    slab directions of :func:`._tail_exact.bound_directions` (in 2-D every generator's
    normal, where a thin zonotope is thinnest) and the principal axes of :math:`\Sigma_r`.
    """
    from ._tail_exact import bound_directions

    dirs = np.vstack([bound_directions(G), np.linalg.eigh(cov_r)[1].T])
    sig2 = np.einsum("ki,ij,kj->k", dirs, cov_r, dirs)
    keep = sig2 > 0
    if not keep.any():
        return 0.0
    half = 0.5 * np.abs(G @ dirs[keep].T).sum(axis=0)  # the zonotope's half width along each
    return float(max(0.0, _outside_interval(0.0, np.sqrt(sig2[keep]), -half, half).max()))


def _outside_interval(mean, sigma: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    r""":math:`E[\operatorname{dist}(X, [lo, hi])^2]`, :math:`X \sim N(\mu, \sigma^2)`, elementwise
    (:math:`\sigma > 0`): :math:`E[(X - hi)_+^2] + E[(lo - X)_+^2]`, each
    :math:`\sigma^2[(1 + b^2)(1 - \Phi(b)) - b\varphi(b)]` with b the edge's distance in standard units."""
    out = 0.0
    for b in ((hi - mean) / sigma, (mean - lo) / sigma):
        pdf = np.exp(-0.5 * b * b) / np.sqrt(2.0 * np.pi)
        out = out + sigma**2 * ((1.0 + b * b) * normal_cdf(-b) - b * pdf)
    return out


def _reach_floor(cov_r: np.ndarray, G: np.ndarray, G_before: np.ndarray, r: np.ndarray) -> float:
    r"""The slab bound of :func:`_slab_floor` where the inputs before the tail are fixed in
    advance (those before the first measurement can know nothing): the mean of the target the
    tail must meet is :math:`r - G_{before} b` with :math:`b \in [0, 1]^k` (every binary prefix
    lies in that zonotope), not anywhere. Along u the mean then lies in an interval, and the
    convex, even function of the mean's offset from the tail interval's centre
    (:func:`_outside_interval`) is least at the offset nearest zero the interval allows: a
    closed form, no grid. Directions: both zonotopes' slab directions, the principal axes of
    :math:`\Sigma_r`, and in 2-D every half degree."""
    from ._tail_exact import bound_directions

    dirs = [bound_directions(G), bound_directions(G_before), np.linalg.eigh(cov_r)[1].T]
    if G.shape[1] == 2:
        angle = np.linspace(0.0, np.pi, 360, endpoint=False)
        dirs.append(np.column_stack([np.cos(angle), np.sin(angle)]))
    dirs = np.vstack(dirs)
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    sig2 = np.einsum("ki,ij,kj->k", dirs, cov_r, dirs)
    dirs = dirs[sig2 > 0]
    if len(dirs) == 0:
        return 0.0
    sigma = np.sqrt(sig2[sig2 > 0])
    t, p = G @ dirs.T, G_before @ dirs.T
    t_lo, t_hi = np.minimum(t, 0).sum(axis=0), np.maximum(t, 0).sum(axis=0)
    ur = dirs @ r
    mean = np.clip(0.5 * (t_lo + t_hi), ur - np.maximum(p, 0).sum(axis=0), ur - np.minimum(p, 0).sum(axis=0))
    return float(max(0.0, _outside_interval(mean, sigma, t_lo, t_hi).max()))


def residual_floor(model: DesignModel, times, *, delay: int = 0, enough: float = np.inf) -> float:
    r"""A lower bound of the expected tail residual :math:`E[\rho(\hat x(T_u))]` that holds for
    every causal input policy measuring at ``times`` and updating last at :math:`T_u = T_{la} + T_d`.

    The final estimate is :math:`\hat x_N = A^{N - T_j}(\hat x^-_j + K_j \nu_j) + \sum_{l > j}
    A^{N - T_l} K_l \nu_l` plus the inputs' effect, with the innovations :math:`\nu_l \sim
    N(0, S_l)` independent of one another and of everything before them (eqs. 3-5; S and K
    are the schedule's, whatever the inputs). For each measurement j, let every input from
    :math:`T_j + T_d` on know all the innovations from j on (more information, so no more
    cost: a relaxation). The weighted target of those inputs is then :math:`r_0 + \xi_j`,
    :math:`\xi_j \sim N(0, \Sigma_j)`, :math:`\Sigma_j = \sum_{l \ge j} T_l S_l T_l'`,
    :math:`T_l = L A^{N - T_l} K_l`, whatever :math:`r_0` the policy made. So
    :math:`E\rho \ge \min_{r_0} E[\min_b \|G_j b - r_0 - \xi_j\|^2]` with :math:`G_j` the
    columns from :math:`T_j + T_d` (:func:`_slab_floor`, :func:`_quantization_floor`), and the largest over j is
    returned. j = last is the last innovation's bound. An earlier j counts where its tail is
    short: the innovation of a first measurement late in the horizon moves the target by far
    more than the few inputs after it can follow (the DC motor measured at 36, 37 of 40:
    the bound of 37 alone is 0.001, that of 36 about 1.7). For the first measurement the
    inputs before it are fixed in advance, so :math:`r_0` is not free there: it lies where a
    binary prefix can put it (:func:`_reach_floor`; the DC motor measured at (10, 11): 0.29
    where the free shift left J's 0.19, against 0.31 predicted).

    ``enough``: a bound that reaches it is returned at once (a caller that needs to know only
    whether the bound is below it; the cheap slab bounds are tried first).
    """
    times = model.check_times(times)
    if not times:
        return 0.0
    history, solver, L = covariance_history(model, times), tail_solver(model), model.weight_factor()
    spread = []
    for Tl in times:  # T_l S_l T_l': how much the innovation at Tl moves the weighted target
        prior = history.prior[Tl]
        T = L @ model.powers()[model.N - Tl] @ gain(prior, model.C, model.R)
        spread.append(T @ (model.C @ prior @ model.C.T + model.R) @ T.T)
    cases = []
    for j, Tj in enumerate(times):
        if Tj + delay < model.N:
            cov_r = np.sum(spread[j:], axis=0)
            cases.append((0.5 * (cov_r + cov_r.T), np.asarray(solver.columns(Tj + delay), dtype=float)))
    best = max((_slab_floor(cov, G) for cov, G in cases), default=0.0)
    if times[0] + delay < model.N:  # cases[0] is the first measurement's: its prefix is fixed in advance
        before = np.asarray(solver.columns(0), dtype=float)[: times[0] + delay]
        M, c = solver.target_map(0)
        best = max(best, _reach_floor(*cases[0], before, M @ model.x0 + c))
    for cov, G in sorted(cases, key=lambda case: case[1].shape[0]):  # the short tails (cheap) first
        if best >= enough:
            break
        best = max(best, _quantization_floor(cov, G, enough=enough, beat=best))  # the slab's is in best already
    return best


def _quantization_floor(cov_r: np.ndarray, G: np.ndarray, *, enough: float = np.inf, beat: float = 0.0) -> float:
    r"""A lower bound of :math:`\min_{r_0} E[\min_b \|G b - r_0 - \xi\|^2]`, :math:`\xi \sim N(0,
    \Sigma_r)`, for a tail of at most :data:`FLOOR_MAX_TAIL` inputs (0 for a longer one, or a
    target the innovations do not move); :func:`residual_floor` takes the larger of it and
    :func:`_slab_floor` (the distance to the tail's zonotope, what bounds a long tail near the
    edge of its reach).

    The residual's component along the direction u the innovations move the target most is
    at least :math:`\min_{\mu} E[\min_b (X - c_b)^2]`, :math:`X \sim N(\mu, \sigma^2)`,
    :math:`c_b = G b \cdot u`: a Gaussian quantised by the projected reachable points, at its
    best shift (:func:`_quantization_error`). The minimum over the shift is bounded below, not
    estimated: :math:`|f'| = |E[2(X - c(X))]| \le 2\sqrt f`, so :math:`\sqrt f` is 1-Lipschitz
    and the least grid value, less half a grid step on its square root, is a bound for every
    shift between (outside the grid, 8 sigma past the outermost points, f exceeds 40 sigma^2,
    against at most sigma^2 at the outermost points themselves).

    A caller that holds a bound ``beat`` already gets 0 at once where the exact error at one
    shift (the points' median), or the least on the coarse grid, is no higher: the least over
    the shifts cannot beat it then, and dense points, whose error is small everywhere, cost
    no fine grid."""
    vals, vecs = np.linalg.eigh(cov_r)
    sigma2, u = float(vals[-1]), vecs[:, -1]  # the direction the innovations move the target most
    if sigma2 <= 0 or G.shape[0] > FLOOR_MAX_TAIL:
        return 0.0
    c = np.unique(enumerate_sums(G)[0] @ u)
    if beat > 0 and _quantization_error(np.median(c)[None], c, np.sqrt(sigma2), np.inf)[0] <= beat:
        return 0.0
    return _least_quantization_error(c, np.sqrt(sigma2), enough=enough, beat=beat)


def _least_quantization_error(
    c: np.ndarray, sigma: float, *, points: int = 2001, enough: float = np.inf, beat: float = 0.0
) -> float:
    """A lower bound of min over the shift of :func:`_quantization_error` (see
    :func:`_quantization_floor`): the least value on a grid of ``points`` shifts, less half a
    grid step on its square root (sqrt f is 1-Lipschitz: no shift between is lower). A
    grid eight times coarser is tried first, with exact values: a bound of it that reaches
    ``enough`` is returned at once (the caller needs no more), and where its least value is
    no higher than ``beat`` (a bound the caller holds already), 0, since the least over the
    shifts is no higher either."""
    for count in (max(2, (points - 1) // 8 + 1), points):
        grid, h = np.linspace(c[0] - 8 * sigma, c[-1] + 8 * sigma, count, retstep=True)
        coarse = count < points
        least = float(_quantization_error(grid, c, sigma, np.inf if coarse else QUANTIZATION_WINDOW).min())
        if coarse and least <= beat:
            return 0.0
        bound = float(max(0.0, np.sqrt(least) - 0.5 * h) ** 2)
        if bound >= enough:
            break
    return bound


@dataclass(frozen=True)
class ClosedLoopFloor:
    """The least expected closed-loop cost any causal policy with ``a`` measurements can reach
    (a lower bound), the set of times it belongs to and how many sets were bounded."""

    value: float
    times: tuple[int, ...]
    sets: int
    complete: bool


def closed_loop_floor(
    model: DesignModel, times, *, delay: int = 0, max_sets: int = 20_000, max_bounded: int = 2_000
) -> ClosedLoopFloor:
    r"""A lower bound of the expected cost of every causal policy with ``len(times)`` measurements.

    With the last update at :math:`T_u` the expected cost is exactly :math:`J(T) +
    E[\rho(\hat x(T_u))]` (the estimation error is independent of everything the inputs
    depend on), and :math:`E\rho \ge` :func:`residual_floor`. Starting from the bound of
    the given set (``times``, say a plan's), the sets whose J is below it are bounded in
    increasing J (listed by the compiled branch and bound); J itself bounds every set not
    reached. Past ``max_bounded`` sets, or ``max_sets`` listed, the floor falls back to the
    least J not bounded and ``complete`` is false: still a bound, a weaker one.
    """
    times = model.check_times(times)
    best = float(reduced_objective(model, times) + residual_floor(model, times, delay=delay))
    best_times = tuple(times)
    search = _schedule_search(model, len(times), delay)
    sets, costs, total = search.below(best, cap=max_sets)
    if total > max_sets:  # the listing is cut, not in J order: only the least J bounds the rest
        return ClosedLoopFloor(min(best, search.least_cost()), best_times, 0, False)
    for k, (T, J) in enumerate(zip(sets, costs, strict=True)):
        if J >= best:
            return ClosedLoopFloor(best, best_times, k, True)  # sorted by J: no later set bounds lower
        if k >= max_bounded:
            return ClosedLoopFloor(min(best, float(J)), best_times, k, False)
        value = float(J) + residual_floor(model, tuple(int(t) for t in T), delay=delay, enough=best - float(J))
        if value < best:
            best, best_times = value, tuple(int(t) for t in T)
    return ClosedLoopFloor(float(best), best_times, len(sets), True)
