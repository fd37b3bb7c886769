"""The paper's three-step strategy (Section IV): open-loop plan, measurement times, verification."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numba as nb
import numpy as np

from . import _tail_exact
from .kalman import covariance_history
from .model import DesignModel, ModelError
from .objective import ScheduleResult, open_loop_covariance, reduced_objective, schedule_measurements
from .objective import shift_earlier as _shift_earlier
from .simulate import closed_loop, draw_noise
from .tails import nearest_subset_sum, tail_solver

__all__ = [
    "ClosedLoopSchedule",
    "OpenLoopPlan",
    "Plan",
    "TailResidual",
    "UpdatePlan",
    "choose_nominal_sequence",
    "closed_loop_schedule",
    "estimate_distribution",
    "latest_update_time",
    "multiple_updates",
    "nominal_trajectory",
    "open_loop_from_bits",
    "open_loop_plan",
    "plan",
    "tail_residual",
    "transitions",
]


def transitions(bits) -> int:
    r"""Number of input changes :math:`\sum_{k=0}^{N-1} (u(k) - u(k-1))^2` with u(-1) = 0 (eq. 23)."""
    b = np.concatenate([[0], np.asarray(bits, dtype=int)])
    return int(np.sum(np.diff(b) != 0))


def _switch_ons(bits) -> int:
    b = np.concatenate([[0], np.asarray(bits, dtype=int)])
    return int(np.sum(np.diff(b) == 1))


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
    the zonotope of the free inputs (a lower bound, see _tail_exact) reaches the
    incumbent.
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
        bound = 0.0
        for k in range(dirs.shape[0]):
            proj = 0.0
            for c in range(d):
                proj += dirs[k, c] * resid[level + 1, c]
            gap = proj - hi[level + 1, k]
            if lo[level + 1, k] - proj > gap:
                gap = lo[level + 1, k] - proj
            if gap > bound:
                bound = gap
        if bound * bound + rho * trans[level + 1] >= best:
            continue
        bits[level] = bit
        level += 1
    return best_bits, best


def nominal_trajectory(model: DesignModel, bits) -> np.ndarray:
    """Disturbance-free states x(0..N) from the mean x(0) under ``bits``."""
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
    per_transition = 0.5 * C_act * model.levels[1] ** 2
    rho = energy_weight * per_transition
    if rho == 0.0:
        bits = solver.solve(model.x0, 0).bits
    else:
        G = solver.columns(0)
        r = solver.target(model.x0, 0)
        dirs = _tail_exact.directions(model.n_states)
        lo, hi = _tail_exact.zonotope_bounds(G, dirs)
        bits, _ = _dfs_penalized(np.ascontiguousarray(G), np.ascontiguousarray(r), rho, dirs, lo, hi)
    found = open_loop_from_bits(model, bits, energy_weight=energy_weight, C_act=C_act)
    return replace(found, method="exact", proven_optimal=True)


def open_loop_from_bits(model: DesignModel, bits, *, energy_weight: float = 0.0, C_act: float = 1e-9) -> OpenLoopPlan:
    """An :class:`OpenLoopPlan` for a given sequence (not necessarily the optimum of eq. 17)."""
    bits = np.asarray(bits, dtype=np.int8)
    if bits.shape != (model.N,) or not np.isin(bits, (0, 1)).all():
        raise ModelError("nominal sequence", f"must be {model.N} bits of 0/1")
    xN = model.free_response(model.x0, 0) + model.input_columns().T @ bits
    nominal = float(model.weighted_cost(xN - model.xd))
    per_transition = 0.5 * C_act * model.levels[1] ** 2
    n_trans = transitions(bits)
    return OpenLoopPlan(
        bits=bits,
        inputs=model.inputs(bits),
        nominal_cost=nominal,
        expected_cost=nominal + float(np.trace(model.W @ open_loop_covariance(model))),
        switches=_switch_ons(bits),
        transitions=n_trans,
        switching_energy_J=per_transition * n_trans,
        energy_weight=float(energy_weight),
        objective=nominal + energy_weight * per_transition * n_trans,
        method="given",
        proven_optimal=False,
    )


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
    model: DesignModel, bits, times, Tu: int, *, samples: int = 1000, rng: np.random.Generator | None = None
) -> TailResidual:
    """Step 3, Case 1: draw the estimate at Tu from its distribution and solve each tail exactly."""
    rng = np.random.default_rng(0) if rng is None else rng
    mean, cov = estimate_distribution(model, bits, times, Tu)
    vals, vecs = np.linalg.eigh(cov)
    xs = mean + (rng.standard_normal((samples, model.n_states)) * np.sqrt(np.clip(vals, 0, None))) @ vecs.T
    costs = tail_solver(model).solve_batch(xs, Tu).costs
    return TailResidual(
        Tu, float(costs.mean()), float(costs.std(ddof=1) / np.sqrt(samples)) if samples > 1 else 0.0, samples, samples
    )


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
        res = tail_residual(model, bits, times, Tu, samples=samples, rng=np.random.default_rng(seed))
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


def _mc_final_residual(model, bits, times, updates, draws) -> tuple[float, float, int]:
    res = closed_loop(model, bits, times, updates, draws)
    tail = res.tail_residual[updates[-1]]
    return float(tail.mean()), float(tail.std(ddof=1) / np.sqrt(len(tail))), res.ip_solved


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
        return UpdatePlan((), 0.0, 0.0, 0.0, True, message="no measurement: open loop")
    final = times[-1] + delay
    if final >= model.N:
        raise ModelError("delay", f"the update at {times[-1]} + {delay} falls outside the horizon N = {model.N}")
    J = reduced_objective(model, times)
    threshold = rel_tol * J
    draws = draw_noise(model, np.random.default_rng(seed), samples)
    updates = [final]
    history = []
    ip = 0
    while True:
        mean, se, n_ip = _mc_final_residual(model, bits, times, tuple(sorted(updates)), draws)
        ip += n_ip
        history.append((tuple(sorted(updates)), mean))
        if mean <= threshold:
            msg = "assumption (12) holds at the final update"
            return UpdatePlan(tuple(sorted(updates)), mean, se, threshold, True, tuple(history), ip, msg)
        earliest = min(updates)
        earlier = [t for t in times if t + delay < earliest]
        if len(updates) >= len(times) or not earlier:
            msg = (
                f"assumption (12) fails: tail residual {mean:.4g} > {threshold:.4g} even with updates using "
                "every measurement; the separation is not exact here and a combined Monte Carlo optimisation "
                "of update times would be needed"
            )
            return UpdatePlan(tuple(sorted(updates)), mean, se, threshold, False, tuple(history), ip, msg)
        window = range(earlier[0] + delay, earliest)
        chosen = None
        for Tu in reversed(window):  # latest first
            cand = tuple(sorted([u for u in updates if u < Tu] + [Tu]))
            m_cand, _, n_ip = _mc_final_residual(model, bits, [t for t in times if t + delay <= Tu], cand, draws)
            ip += n_ip
            if m_cand <= threshold:
                chosen = Tu
                break
        if chosen is None:
            chosen = earlier[-1] + delay
        updates.append(chosen)


@dataclass(frozen=True)
class Plan:
    """The whole offline plan: Step 1, Step 2 (with the paper's shift rule) and Step 3."""

    open_loop: OpenLoopPlan
    schedule: ScheduleResult
    measurement_times: tuple[int, ...]
    shifted_by: int
    reduced_cost: float
    updates: UpdatePlan
    delay: int
    policy: str
    extra: dict = field(default_factory=dict)


POLICIES = ("auto", "single", "all")


def plan(
    model: DesignModel,
    a: int,
    *,
    delay: int = 0,
    policy: str = "auto",
    rel_tol: float = 0.01,
    samples: int = 1000,
    seed: int = 0,
    energy_weight: float = 0.0,
    C_act: float = 1e-9,
    steps_to_act: int = 2,
    measurement_times=None,
) -> Plan:
    """Plan a motion with ``a`` measurements (the three steps of Section IV).

    ``policy``: ``"single"`` updates once at T_la + delay; ``"all"`` after every
    measurement; ``"auto"`` runs the multiple-update algorithm. Measurement times
    that leave fewer than ``steps_to_act`` inputs after the last update are moved
    earlier (Section V-B3). ``measurement_times`` fixes the times instead of
    searching.
    """
    if policy not in POLICIES:
        raise ModelError("update policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
    if isinstance(delay, bool) or int(delay) != delay or delay < 0:
        raise ModelError("computation delay", f"must be an integer number of steps >= 0, got {delay!r}")
    delay = int(delay)
    ol = open_loop_plan(model, energy_weight=energy_weight, C_act=C_act)
    if measurement_times is not None:
        times = model.check_times(measurement_times)
        if len(times) != a:
            raise ModelError("measurement times", f"{len(times)} times given for {a} measurements")
        sched = ScheduleResult(times, reduced_objective(model, times), "given", 1)
        final = times
    else:
        sched = schedule_measurements(model, a)
        final = _shift_earlier(sched.times, model.N, steps_to_act=steps_to_act, delay=delay) if a else ()
    shifted = (sched.times[-1] - final[-1]) if final else 0
    J = reduced_objective(model, final)
    if not final:
        upd = UpdatePlan((), 0.0, 0.0, 0.0, True, message="no measurement: open loop")
    elif policy == "single":
        Tu = final[-1] + delay
        if Tu >= model.N:
            raise ModelError("computation delay", f"update at {Tu} is outside the horizon N = {model.N}")
        res = tail_residual(model, ol.bits, final, Tu, samples=samples, rng=np.random.default_rng(seed))
        holds = res.mean <= rel_tol * J
        upd = UpdatePlan(
            (Tu,),
            res.mean,
            res.stderr,
            rel_tol * J,
            holds,
            ((Tu,), res.mean),
            res.ip_solved,
            "assumption (12) holds" if holds else "assumption (12) fails at the single update",
        )
    elif policy == "all":
        ups = tuple(t + delay for t in final)
        if ups[-1] >= model.N:
            raise ModelError("computation delay", f"update at {ups[-1]} is outside the horizon N = {model.N}")
        draws = draw_noise(model, np.random.default_rng(seed), samples)
        mean, se, ip = _mc_final_residual(model, ol.bits, final, ups, draws)
        holds = mean <= rel_tol * J
        upd = UpdatePlan(
            ups,
            mean,
            se,
            rel_tol * J,
            holds,
            ((ups, mean),),
            ip,
            "assumption (12) holds" if holds else "assumption (12) fails at the final update",
        )
    else:
        upd = multiple_updates(model, ol.bits, final, delay=delay, rel_tol=rel_tol, samples=samples, seed=seed)
    return Plan(ol, sched, final, shifted, J, upd, delay, policy)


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
    returned ``criterion`` is re-estimated on independent draws.
    """
    from scipy.optimize import minimize

    times = model.check_times(times)
    bits0 = open_loop_plan(model).bits
    m0, cov = estimate_distribution(model, bits0, times, Tu)
    vals, vecs = np.linalg.eigh(cov)
    root = vecs * np.sqrt(np.clip(vals, 0, None))
    rng = np.random.default_rng(seed)
    solver = tail_solver(model)

    def draws(count):
        return rng.standard_normal((count, model.n_states)) @ root.T

    def make_F(z):
        return lambda m: float(solver.solve_batch(np.asarray(m) + z, Tu).costs.mean())

    F_coarse = make_F(draws(coarse_samples))
    axes = root[:, ::-1]
    best_m, best_F = m0, F_coarse(m0)
    offsets = np.linspace(-span, span, grid)
    second = offsets if model.n_states >= 2 else [0.0]
    for a in offsets:
        for b in second:
            m = m0 + axes[:, 0] * a + (axes[:, 1] * b if model.n_states >= 2 else 0.0)
            f = F_coarse(m)
            if f < best_F:
                best_m, best_F = m, f
    F_fine = make_F(draws(samples))
    scale = np.abs(axes[:, 0]) + 1e-300
    res = minimize(
        lambda s: F_fine(best_m + s * scale),
        np.zeros(model.n_states),
        method="Nelder-Mead",
        options={
            "xatol": 1e-3,
            "fatol": 1e-3 * best_F,
            "maxfev": 200,
            "initial_simplex": np.vstack([np.zeros(model.n_states), 0.25 * np.eye(model.n_states)]),
        },
    )
    best_m = best_m + res.x * scale
    # The prefix reaching best_m, in the metric of A^{N-Tu} weighted by W.
    L = model.weight_factor()
    P = model.powers()
    Mfin = L @ P[model.N - Tu]
    cols = np.stack([P[Tu - 1 - i] @ model.B[:, 0] * (model.levels[1] - model.levels[0]) for i in range(Tu)])
    free = model.x0 @ P[Tu].T + np.sum([P[Tu - 1 - i] @ model.B[:, 0] * model.levels[0] for i in range(Tu)], axis=0)
    prefix, _ = nearest_subset_sum(cols @ Mfin.T, Mfin @ (best_m - free))
    m_reached = free + cols.T @ prefix
    tail = solver.solve(m_reached, Tu).bits
    bits = np.concatenate([prefix, tail]).astype(np.int8)
    F_check = make_F(draws(samples))  # independent draws: an unbiased estimate
    J = reduced_objective(model, times)
    crit, crit0 = F_check(m_reached), F_check(m0)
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
    }


@dataclass(frozen=True)
class ClosedLoopSchedule:
    """Measurement times, update and nominal sequence chosen for the expected closed-loop cost."""

    times: tuple[int, ...]
    Tu: int
    bits: np.ndarray
    expected_cost: float
    reduced_cost: float
    residual: float
    candidates: tuple = ()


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
) -> ClosedLoopSchedule:
    r"""Step 2 with the input constraint inside: the times that minimise the expected closed-loop cost.

    The reduced objective (eq. 18) assumes the tails cancel the projected error,
    assumption (12). Where that fails (the high-disturbance case, whose best times
    (18, 24) leave one or two inputs to act), the paper calls for a combined
    optimisation. With one update at :math:`T_u = T_{la} + T_d` the expected cost
    is exactly :math:`J(T) + E[\rho(\hat x(T_u))]` (the estimation error is
    independent of the estimate), so every set of times is scored by that sum:
    the residual from the estimate's analytic law and exact tails (``samples``
    common draws), no closed-loop simulation. The ``top`` best sets then get their
    nominal sequence chosen by :func:`choose_nominal_sequence`, and the lowest
    expected cost wins.
    """
    from itertools import combinations
    from math import comb

    a = model.check_measurement_count(a)
    if a == 0:
        raise ModelError("measurements", "a closed-loop schedule needs at least one measurement")
    if comb(model.N, a) > max_sets:
        raise ModelError("measurements", f"C({model.N}, {a}) sets exceed max_sets = {max_sets}")
    bits0 = open_loop_plan(model).bits
    scored = []
    for times in combinations(range(model.N), a):
        Tu = times[-1] + delay
        if Tu >= model.N:
            continue
        J = reduced_objective(model, times)
        r = tail_residual(model, bits0, times, Tu, samples=samples, rng=np.random.default_rng(seed)).mean
        scored.append((J + r, times, Tu))
    scored.sort()
    best = None
    candidates = []
    for _, times, Tu in scored[:top]:
        c = choose_nominal_sequence(model, times, Tu, samples=nominal_samples, seed=seed)
        candidates.append((times, Tu, c["expected_cost"]))
        if best is None or c["expected_cost"] < best[0]["expected_cost"]:
            best = (c, times, Tu)
    c, times, Tu = best
    return ClosedLoopSchedule(
        tuple(times), Tu, c["bits"], c["expected_cost"], c["reduced_cost"], c["criterion"], tuple(candidates)
    )
