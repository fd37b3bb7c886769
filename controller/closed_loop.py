"""Beyond the paper: the nominal sequence and the measurement times chosen for the expected closed-loop cost."""

from __future__ import annotations

from dataclasses import dataclass
from time import perf_counter

import numpy as np

from ._tail_exact import enumerate_sums
from .kalman import covariance_history, gain
from .model import DesignModel, ModelError
from .noise import gaussian_root, normal_cdf
from .objective import reduced_objective
from .openloop import open_loop_plan
from .stats import mean_stderr
from .tails import TailSolver, nearest_subset_sum, tail_solver
from .updates import estimate_distribution, tail_residual

__all__ = [
    "ClosedLoopFloor",
    "ClosedLoopSchedule",
    "choose_nominal_sequence",
    "closed_loop_floor",
    "closed_loop_schedule",
    "residual_floor",
]


class _ResidualCriterion:
    r"""F(m) = E_z[rho(m + z)]: the expected exact tail residual at Tu for estimates m + z,
    z ~ N(0, cov) drawn from one generator (common draws within one criterion)."""

    def __init__(self, solver: TailSolver, Tu: int, root: np.ndarray, rng: np.random.Generator):
        self.solver, self.Tu, self.root, self.rng = solver, Tu, root, rng

    def with_draws(self, count: int):
        z = self.rng.standard_normal((count, self.root.shape[0])) @ self.root.T
        return lambda m: float(self.solver.solve_batch(np.asarray(m) + z, self.Tu).costs.mean())

    def with_draws_and_stderr(self, count: int):
        """As :meth:`with_draws`, returning (mean, standard error)."""
        z = self.rng.standard_normal((count, self.root.shape[0])) @ self.root.T

        def F(m):
            return mean_stderr(self.solver.solve_batch(np.asarray(m) + z, self.Tu).costs)

        return F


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


def _grid_search(F, m0: np.ndarray, axes: np.ndarray, *, grid: int, span: float) -> tuple[np.ndarray, float]:
    """The best mean (and its F) on a grid along the two principal axes of the estimate's spread."""
    best_m, best_F = m0, F(m0)
    offsets = np.linspace(-span, span, grid)
    second = offsets if axes.shape[1] >= 2 else [0.0]
    for a in offsets:
        for b in second:
            m = m0 + axes[:, 0] * a + (axes[:, 1] * b if axes.shape[1] >= 2 else 0.0)
            f = F(m)
            if f < best_F:
                best_m, best_F = m, f
    return best_m, best_F


def _refine(F, m: np.ndarray, scale: np.ndarray, *, fatol: float) -> np.ndarray:
    """Nelder-Mead from m in the coordinates m + s * scale."""
    from scipy.optimize import minimize

    n = len(m)
    res = minimize(
        lambda s: F(m + s * scale),
        np.zeros(n),
        method="Nelder-Mead",
        options={
            "xatol": 1e-3,
            "fatol": fatol,
            "maxfev": 200,
            "initial_simplex": np.vstack([np.zeros(n), 0.25 * np.eye(n)]),
        },
    )
    return m + res.x * scale


def _sequence_reaching(model: DesignModel, solver: TailSolver, m: np.ndarray, Tu: int):
    """The prefix u(0..Tu-1) whose nominal state is nearest m (in the metric that maps it to the
    final error, exact subset sum), then that state's optimal tail; returns (bits, state reached)."""
    L = model.weight_factor()
    P = model.powers()
    Mfin = L @ P[model.N - Tu]
    B = model.B[:, 0]
    cols = np.stack([P[Tu - 1 - i] @ B * (model.levels[1] - model.levels[0]) for i in range(Tu)])
    free = model.x0 @ P[Tu].T + np.sum([P[Tu - 1 - i] @ B * model.levels[0] for i in range(Tu)], axis=0)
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
    grid: int = 21,
    span: float = 3.0,
    coarse_samples: int = 4000,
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
    first on a grid along the principal axes of the estimate's spread
    (``coarse_samples`` common draws), then by Nelder-Mead with ``samples`` common
    draws, which keeps the optimiser from fitting the noise of a small sample.
    The prefix u(0..Tu-1) whose nominal state is nearest to the best mean (in the
    metric that maps it to the final error) comes from the exact subset-sum
    solver, and the nominal tail after Tu is that mean's optimal tail. The
    returned ``criterion`` is re-estimated on independent draws. ``progress(text)``, if
    given, hears each evaluation of the criterion.
    """
    times = model.check_times(times)
    bits0 = open_loop_plan(model).bits
    m0, cov = estimate_distribution(model, bits0, times, Tu)
    root = gaussian_root(cov)
    solver = tail_solver(model)
    criterion = _ResidualCriterion(solver, Tu, root, np.random.default_rng(seed))
    axes = root[:, ::-1]
    coarse, fine = (
        _counted(criterion.with_draws(n), progress, what)
        for n, what in ((coarse_samples, "grid"), (samples, "refinement"))
    )
    best_m, best_F = _grid_search(coarse, m0, axes, grid=grid, span=span)
    best_m = _refine(fine, best_m, np.abs(axes[:, 0]) + 1e-300, fatol=1e-3 * best_F)
    bits, m_reached = _sequence_reaching(model, solver, best_m, Tu)
    F_check = criterion.with_draws_and_stderr(samples)  # independent draws: an unbiased estimate
    J = reduced_objective(model, times)
    (crit, stderr), (crit0, _) = F_check(m_reached), F_check(m0)
    return {
        "bits": bits,
        "criterion": crit,
        "criterion_default": crit0,
        "mean": m_reached,
        "default_bits": bits0,
        "reduced_cost": J,
        "Tu": Tu,
        "expected_cost": J + crit,
        "expected_cost_default": J + crit0,
        "stderr": stderr,
    }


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


def _scored_sets(model, a, delay, bits0, samples, seed, max_sets, progress=_quiet):
    """Every set of times scored by J + E[rho] that can beat the best: J <= J + E[rho] (the
    residual is >= 0), so the sets are taken in increasing J (the compiled branch and bound
    of :mod:`._schedule_bb` lists all below a threshold) and the threshold rises to the best
    score until no set below it is unscored. Returns (scores sorted, sets scored, complete)."""
    search = _schedule_search(model, a, delay)
    J_min = search.least_cost()  # the least J first, by the same tables that list the sets below
    # Thresholds J_min + step, + 2 step, + 4 step, ...: each round lists the sets below it
    # (so a cap, if reached, cuts the highest J, never an arbitrary part), up to the best score.
    step = 1e-3 * abs(J_min) + 1e-12
    threshold, best, scored = J_min + step, np.inf, {}
    while True:
        sets, costs, total = search.below(min(threshold, best), cap=max_sets)
        for times, J in zip(sets, costs, strict=True):
            key = tuple(int(t) for t in times)
            if key not in scored:
                Tu = key[-1] + delay
                r = tail_residual(model, bits0, key, Tu, samples=samples, rng=np.random.default_rng(seed)).mean
                scored[key] = (float(J) + r, key, Tu)
                best = min(best, float(J) + r)
                progress(f"{len(scored)} sets scored, best {best:.6g}, all with J < {threshold:.6g} listed")
        if total > max_sets or len(scored) > max_sets:
            return sorted(scored.values()), len(scored), False
        if threshold >= best:
            return sorted(scored.values()), len(scored), True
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
    :func:`choose_nominal_sequence`, and the lowest expected cost wins; its standard
    error comes from the same independent draws. ``progress(text)``, if given, hears how
    the search goes (sets scored, best score, the J every listed set is below).
    """
    say = progress or _quiet
    a = model.check_measurement_count(a)
    if a == 0:
        raise ModelError("measurements", "a closed-loop schedule needs at least one measurement")
    bits0 = open_loop_plan(model).bits
    t0 = perf_counter()
    scored, count, complete = _scored_sets(model, a, delay, bits0, samples, seed, max_sets, say)
    search_s, best, candidates = perf_counter() - t0, None, []
    for i, (_, times, Tu) in enumerate(scored[:top]):
        step = f"{count} sets scored; nominal sequence {i + 1}/{min(top, len(scored))} {times}"
        c = choose_nominal_sequence(
            model, times, Tu, samples=nominal_samples, seed=seed, progress=lambda t, step=step: say(f"{step}, {t}")
        )
        candidates.append((times, Tu, c["expected_cost"]))
        if best is None or c["expected_cost"] < best[0]["expected_cost"]:
            best = (c, times, Tu)
    c, times, Tu = best
    search = f"J-ordered, {count} sets scored" + ("" if complete else f", stopped at max_sets = {max_sets}")
    nominal_s = perf_counter() - t0 - search_s
    parts = (c["bits"], c["expected_cost"], c["reduced_cost"], c["criterion"], tuple(candidates), c["stderr"])
    return ClosedLoopSchedule(tuple(times), Tu, *parts, count, search, search_s, nominal_s)


#: Tails longer than this get the trivial residual floor 0 in :func:`residual_floor`
#: (2^m reachable points; with that many the floor is negligible anyway).
FLOOR_MAX_TAIL = 12


def _quantization_error(mu: np.ndarray, c: np.ndarray, sigma: float) -> np.ndarray:
    r""":math:`E[\min_k (X - c_k)^2]`, :math:`X \sim N(\mu, \sigma^2)`, for each ``mu``; ``c``
    sorted and distinct. Exact: each point owns the interval between the midpoints to its
    neighbours, and :math:`\int_a^b (z + d)^2 \varphi(z) dz = (1 + d^2)\Delta\Phi
    - [z \varphi(z)]_a^b - 2 d [\varphi(z)]_a^b` in standard units."""
    edges = np.r_[-np.inf, 0.5 * (c[1:] + c[:-1]), np.inf]
    a = (edges[None, :-1] - mu[:, None]) / sigma
    b = (edges[None, 1:] - mu[:, None]) / sigma
    d = (mu[:, None] - c[None, :]) / sigma
    pdf = lambda z: np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)  # noqa: E731 - zero at +-inf
    zpdf = lambda z: np.where(np.isfinite(z), z * pdf(np.where(np.isfinite(z), z, 0.0)), 0.0)  # noqa: E731
    terms = (1.0 + d * d) * (normal_cdf(b) - normal_cdf(a)) - (zpdf(b) - zpdf(a)) + 2.0 * d * (pdf(a) - pdf(b))
    return sigma**2 * terms.sum(axis=1)


def residual_floor(model: DesignModel, times, *, delay: int = 0) -> float:
    r"""A lower bound of the expected tail residual :math:`E[\rho(\hat x(T_u))]` that holds for
    every causal input policy measuring at ``times`` and updating last at :math:`T_u = T_{la} + T_d`.

    Whatever came before, :math:`\hat x(T_{la}) = \hat x^- + K\nu` with the innovation
    :math:`\nu \sim N(0, S)` independent of :math:`\hat x^-` (eqs. 3-5), so the weighted
    target of the tail is :math:`r_0 + t\,\nu/\sqrt S`, with :math:`t = M A^{T_d} K \sqrt S`.
    The residual :math:`\min_b \|G b - r\|^2` is at least its component along t, so
    :math:`E\rho \ge \min_{\mu} E[\min_b (X - c_b)^2]`, :math:`X \sim N(\mu, |t|^2)`,
    :math:`c_b = G b \cdot t/|t|`: a Gaussian quantised by the projected reachable
    points, at its best shift (:func:`_quantization_error`). The minimum over the shift is
    bounded below, not estimated: :math:`|f'| = |E[2(X - c(X))]| \le 2\sqrt f`, so
    :math:`\sqrt f` is 1-Lipschitz and the least grid value, less half a grid step on its
    square root, is a bound for every shift between (outside the grid, 8 sigma past the
    outermost points, f exceeds 40 sigma^2, against at most sigma^2 at the outermost
    points themselves). Zero for tails longer than :data:`FLOOR_MAX_TAIL`.
    """
    times = model.check_times(times)
    if not times:
        return 0.0
    Tl, Tu = times[-1], times[-1] + delay
    if Tu >= model.N or model.N - Tu > FLOOR_MAX_TAIL:
        return 0.0
    prior = covariance_history(model, times).prior[Tl]
    K = gain(prior, model.C, model.R)
    solver = tail_solver(model)
    M, _ = solver.target_map(Tu)
    T = M @ model.powers()[delay] @ K  # (n, p): the target moves by T nu
    S = model.C @ prior @ model.C.T + model.R
    vals, vecs = np.linalg.eigh(T @ S @ T.T)
    sigma2, u = float(vals[-1]), vecs[:, -1]  # the direction the innovation moves the target most
    if sigma2 <= 0:
        return 0.0
    sigma = np.sqrt(sigma2)
    sums, _ = enumerate_sums(np.asarray(solver.columns(Tu), dtype=float))
    c = np.unique(sums @ u)
    grid, h = np.linspace(c[0] - 8 * sigma, c[-1] + 8 * sigma, 2001, retstep=True)
    root = float(np.sqrt(_quantization_error(grid, c, sigma).min()))
    return float(max(0.0, root - 0.5 * h) ** 2)  # sqrt(f) is 1-Lipschitz in mu: no shift between is lower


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
        value = float(J) + residual_floor(model, tuple(int(t) for t in T), delay=delay)
        if value < best:
            best, best_times = value, tuple(int(t) for t in T)
    return ClosedLoopFloor(float(best), best_times, len(sets), True)
