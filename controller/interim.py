r"""Beyond the paper: the inputs between two measurements, chosen from the first one.

With two measurements and one update (the paper's TMSU), the paper applies the nominal
inputs until the update at :math:`T_u = T_2 + T_d`, and so does
:func:`.closed_loop.closed_loop_schedule`. The first measurement says more than the
update uses it for: the :math:`k = T_2 - T_1` inputs from :math:`T_1 + T_d` to
:math:`T_u - 1` can be chosen from it, for the expected residual after the update. That
is an interim decision, stored as a table over the first innovation (an interval per
choice), which a device applies with one comparison per interval and no solve.

Why a table over one number is the whole policy: before its first measurement the filter
only predicts, so :math:`\hat x^-(T_1)` is the same in every run, and :math:`\hat x(T_1/T_1) =
\hat x^-(T_1) + K_1 \nu_1` is a function of the scalar innovation :math:`\nu_1 = y(T_1) - C
\hat x^-(T_1)` alone (eq. 4, a single sensor). After the choice :math:`o` of those inputs,
:math:`\hat x(T_u) = A^{T_u - T_1}\hat x(T_1/T_1) + (\text{inputs}) + A^{T_d} K_2 \nu_2`,
:math:`\nu_2 \sim N(0, S_2)` independent of :math:`\nu_1`, so the weighted target of the
tail is :math:`r = p + e_o + a\nu_1 + t\nu_2` and the value of a choice

.. math:: h_o(\nu_1) = E_{\nu_2}\big[\min_b \|G b - r\|^2\big]

is exact (:func:`expected_least_distance`: the squared distance from a point moving along
a line to the tail's :math:`2^m` reachable points is the lower envelope of :math:`2^m`
lines in :math:`\nu_2` plus :math:`\nu_2^2 |t|^2`, integrated against the Gaussian piece
by piece). The best choice :math:`\arg\min_o h_o(\nu_1)` changes at finitely many
innovations: those are the table's edges. The expected cost of the policy is
:math:`J(T_1, T_2) + E_{\nu_1}[\min_o h_o(\nu_1)]` (eq. 18 plus the residual: the
estimation error is independent of everything the inputs depend on, whatever the policy),
the outer expectation by quadrature on a fine grid of :math:`\nu_1`.

The first :math:`T_1` inputs are chosen for this policy too (:func:`choose_interim`): the
mean :math:`p` of the target they set is searched on a grid and refined, and the prefix
reaching nearest it competes with the closed-loop schedule's own.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ._jit import njit
from ._tail_exact import enumerate_sums, split_rows
from .kalman import covariance_history, gain
from .model import DesignModel
from .noise import gaussian_root
from .objective import reduced_objective
from .openloop import nominal_trajectory

__all__ = [
    "INTERIM_MAX_INPUTS",
    "INTERIM_MIN_GAIN",
    "INTERIM_MAX_TAIL",
    "InterimDecision",
    "choose_interim",
    "expected_least_distance",
    "interim_applies",
]

#: Most inputs an interim decision chooses (2^k choices are valued at every node).
INTERIM_MAX_INPUTS = 4

#: Longest tail after the update whose 2^m reachable points the exact value enumerates.
INTERIM_MAX_TAIL = 12

#: Least gain, relative to the predicted cost, for which a plan takes an interim decision.
INTERIM_MIN_GAIN = 1e-3

#: Quadrature over the first innovation: nodes on [-8, 8] standard deviations, the search's
#: (coarse) and the value's (fine; their difference is reported as the value's error).
COARSE_NODES, FINE_NODES = 81, 1601


@dataclass(frozen=True)
class InterimDecision:
    r"""The inputs ``first_step`` .. ``first_step + k - 1`` (k = ``choices.shape[1]``), chosen by
    the innovation :math:`\nu_1` of the measurement at ``measure_step``: interval i of
    ``edges`` (ascending; interval 0 below ``edges[0]``) applies ``choices[i]``.

    ``expected_cost`` is the policy's :math:`J + E[\min_o h_o(\nu_1)]`, ``quadrature_error``
    the difference of that value on the coarse and the fine grid, ``single_cost`` the
    same value with the nominal inputs kept (the single update's)."""

    measure_step: int
    first_step: int
    update_step: int
    edges: np.ndarray
    choices: np.ndarray
    expected_cost: float
    quadrature_error: float
    single_cost: float

    def choose(self, innovation) -> np.ndarray:
        """The bits of each innovation's interval: shape (k,) for a number, (S, k) for S of them."""
        return self.choices[np.searchsorted(self.edges, np.asarray(innovation, dtype=float), side="right")]


def interim_applies(model: DesignModel, times, Tu: int) -> str | None:
    """Why a plan measuring at ``times`` and updating once at Tu gets no interim decision
    (None: it may)."""
    if len(times) != 2:
        return "an interim decision needs exactly two measurements"
    if model.n_outputs != 1:
        return "an interim decision needs a single sensor output (its innovation is one number)"
    k, m = times[1] - times[0], model.N - Tu
    if k > INTERIM_MAX_INPUTS:
        return f"{k} inputs between the measurements: more than {INTERIM_MAX_INPUTS} to choose"
    if m > INTERIM_MAX_TAIL:
        return f"a tail of {m} inputs after the update: more than {INTERIM_MAX_TAIL} to enumerate"
    return None


@njit(fastmath=False, nogil=True)
def _expected_envelope(sums, keys, order, rows, t, sigma, out):  # pragma: no cover - compiled
    """out[i] = E_nu min_b ||sums[b] - rows[i] - t nu||^2, nu ~ N(0, sigma^2): see
    :func:`expected_least_distance` (``order`` sorts ``keys`` = t . sums ascending)."""
    M, d = sums.shape
    alpha = np.empty(M)
    beta = np.empty(M)
    stack = np.empty(M, dtype=np.int64)
    cut = np.empty(M + 1)
    tt = 0.0
    for j in range(d):
        tt += t[j] * t[j]
    for i in range(rows.shape[0]):
        tr = 0.0
        for j in range(d):
            tr += t[j] * rows[i, j]
        top = 0
        for q in range(M):
            b = order[q]
            a = 0.0
            for j in range(d):
                e = sums[b, j] - rows[i, j]
                a += e * e
            alpha[q] = a
            beta[q] = -2.0 * (keys[b] - tr)  # descending in q: the leftmost line first
            if top > 0 and beta[q] == beta[stack[top - 1]]:
                if a >= alpha[stack[top - 1]]:
                    continue
                top -= 1
            while top > 0:
                p = stack[top - 1]
                x = (alpha[q] - alpha[p]) / (beta[p] - beta[q])  # where q falls below p
                if x <= cut[top - 1]:
                    top -= 1  # q is below p wherever p was the least: p never is
                else:
                    break
            if top == 0:
                cut[0] = -np.inf
            else:
                p = stack[top - 1]
                cut[top] = (alpha[q] - alpha[p]) / (beta[p] - beta[q])
            stack[top] = q
            top += 1
        total = 0.0
        for s in range(top):
            lo = cut[s] / sigma
            hi = cut[s + 1] / sigma if s + 1 < top else np.inf
            q = stack[s]
            dcdf = 0.5 * (math.erfc(-hi / math.sqrt(2.0)) - math.erfc(-lo / math.sqrt(2.0)))
            plo = 0.0 if lo == -np.inf else math.exp(-0.5 * lo * lo) / math.sqrt(2.0 * math.pi)
            phi = 0.0 if hi == np.inf else math.exp(-0.5 * hi * hi) / math.sqrt(2.0 * math.pi)
            total += alpha[q] * dcdf + beta[q] * sigma * (plo - phi)
        out[i] = total + sigma * sigma * tt
    return out


def expected_least_distance(sums: np.ndarray, rows: np.ndarray, t: np.ndarray, sigma: float) -> np.ndarray:
    r""":math:`E_\nu[\min_b \|s_b - r_i - t\nu\|^2]`, :math:`\nu \sim N(0, \sigma^2)`, exactly, for
    each row :math:`r_i` of ``rows`` and the points :math:`s_b` (rows of ``sums``).

    :math:`\|s_b - r - t\nu\|^2 = \alpha_b + \beta_b\nu + |t|^2\nu^2` with :math:`\alpha_b =
    \|s_b - r\|^2`, :math:`\beta_b = -2 t\cdot(s_b - r)`, so the least is :math:`|t|^2\nu^2` plus
    the lower envelope of lines, built in one pass over the lines in decreasing slope (the
    slopes' order, that of :math:`t \cdot s_b`, is the same for every r), and each envelope
    piece :math:`[\nu_s, \nu_{s+1}]` integrates to :math:`\alpha \Delta\Phi + \beta\sigma
    (\varphi(z_s) - \varphi(z_{s+1}))` in standard units."""
    sums = np.ascontiguousarray(sums, dtype=float)
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=float)
    t = np.ascontiguousarray(t, dtype=float)
    keys = sums @ t
    order = np.argsort(keys, kind="stable").astype(np.int64)
    if sigma <= 0:
        return np.min(((sums[None, :, :] - rows[:, None, :]) ** 2).sum(axis=2), axis=1)
    out = np.empty(rows.shape[0])
    split_rows(len(rows), lambda a, b: _expected_envelope(sums, keys, order, rows[a:b], t, float(sigma), out[a:b]))
    return out


@dataclass(frozen=True)
class _Problem:
    """What the value of an interim decision needs, for measurements (T1, T2) and update Tu."""

    model: DesignModel
    T1: int
    T2: int
    Tu: int
    J: float
    sums: np.ndarray  # the tail's 2^m weighted reachable points
    choices: np.ndarray  # (2^k, k) bits
    offsets: np.ndarray  # (2^k, d): e_o, the target with m1 = 0 and choice o
    a: np.ndarray  # the target's move per unit of the first innovation
    sigma1: float
    t: np.ndarray  # ... per unit of the second
    sigma2: float
    Phi: np.ndarray  # p = Phi m1: the target's part set by the estimate before T1

    @property
    def first_step(self) -> int:
        """The first chosen input's step, T1 + Td: when the first measurement can be used."""
        return self.T1 + self.Tu - self.T2


def _problem(model: DesignModel, times, Tu: int, bits) -> _Problem:
    from .tails import tail_solver

    T1, T2 = times
    delay = Tu - T2
    hist = covariance_history(model, times)
    K1, K2 = (gain(hist.prior[T], model.C, model.R)[:, 0] for T in times)
    S1, S2 = (float((model.C @ hist.prior[T] @ model.C.T + model.R)[0, 0]) for T in times)
    solver = tail_solver(model)
    M = solver.target_map(Tu)[0]
    P = model.powers()
    k = T2 - T1
    choices = np.array(list(itertools.product((0, 1), repeat=k)), dtype=np.int8).reshape(-1, k)
    bits = np.asarray(bits, dtype=np.int8)
    offsets = []
    for o in choices:
        u = bits.copy()
        u[T1 + delay : Tu] = o
        x = np.zeros(model.n_states)
        for i in range(T1, Tu):
            x = model.step(x, model.levels[u[i]])
        offsets.append(solver.target(x, Tu))
    return _Problem(
        model, T1, T2, Tu, float(reduced_objective(model, times)),
        enumerate_sums(np.asarray(solver.columns(Tu), dtype=float))[0], choices, np.array(offsets),
        M @ P[Tu - T1] @ K1, math.sqrt(S1), M @ P[delay] @ K2, math.sqrt(S2), M @ P[Tu - T1],
    )  # fmt: skip


def _nodes(count: int) -> tuple[np.ndarray, np.ndarray]:
    """Trapezoid nodes on [-8, 8] standard deviations and their normal weights (summing to 1)."""
    z, h = np.linspace(-8.0, 8.0, count, retstep=True)
    w = np.exp(-0.5 * z * z) * h / math.sqrt(2.0 * math.pi)
    w[[0, -1]] *= 0.5
    return z, w / w.sum()


def _values(pr: _Problem, p: np.ndarray, z: np.ndarray) -> np.ndarray:
    """h_o(sigma1 z) for every choice o (rows) and node z (columns), the estimate's part p."""
    rows = p + pr.offsets[:, None, :] + (pr.sigma1 * z)[None, :, None] * pr.a
    flat = expected_least_distance(pr.sums, rows.reshape(-1, rows.shape[-1]), pr.t, pr.sigma2)
    return flat.reshape(len(pr.choices), len(z))


def _policy_value(pr: _Problem, p: np.ndarray, nodes) -> float:
    z, w = nodes
    return float(_values(pr, p, z).min(axis=0) @ w)


def _prefix_reaching(pr: _Problem, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inputs u(0..T1-1) whose estimate before T1 sets the target part nearest p (exact
    subset sum, :func:`.closed_loop._nearest_prefix`); returns (prefix, the p it sets)."""
    from .closed_loop import _nearest_prefix, prefix_columns

    cols, free = prefix_columns(pr.model, pr.T1)
    prefix = _nearest_prefix(pr.model, cols @ pr.Phi.T, p - pr.Phi @ free)
    return prefix.astype(np.int8), pr.Phi @ (free + cols.T @ prefix)


def _edges(pr: _Problem, p: np.ndarray, z: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The decision table of the target part p from its ``values`` at the nodes z
    (:func:`_values`): the best choice at each node, and each change between nodes placed by
    bisection where the two choices' values cross."""
    best = values.argmin(axis=0)
    change = np.flatnonzero(best[1:] != best[:-1])
    edges = []
    for i in change:
        lo, hi, left, right = z[i], z[i + 1], best[i], best[i + 1]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            v = _values(pr, p, np.array([mid]))[:, 0]
            lo, hi = (mid, hi) if v[left] <= v[right] else (lo, mid)
        edges.append(0.5 * (lo + hi) * pr.sigma1)
    return np.array(edges, dtype=float), pr.choices[np.r_[best[change], best[-1]] if len(change) else best[:1]]


def _search(pr: _Problem, p0: np.ndarray) -> np.ndarray:
    """The target part p minimising the policy's value: a grid along the principal axes of the
    target's spread (coarse quadrature), then Nelder-Mead (on an eighth of the fine nodes)."""
    from .closed_loop import _grid_search, _refine

    spread = np.outer(pr.a, pr.a) * pr.sigma1**2 + np.outer(pr.t, pr.t) * pr.sigma2**2
    axes = gaussian_root(spread)[:, ::-1]
    coarse, fine = _nodes(COARSE_NODES), _nodes((FINE_NODES - 1) // 8 + 1)
    grid_p, best = _grid_search(lambda p: _policy_value(pr, p, coarse), p0, axes, grid=7, span=3.0, zoom=1)
    scale = np.abs(axes[:, 0]) + 1e-300
    return _refine(lambda p: _policy_value(pr, p, fine), grid_p, scale, fatol=1e-4 * max(best, 1e-300))


def choose_interim(model: DesignModel, times, Tu: int, bits) -> tuple[InterimDecision, np.ndarray] | None:
    """The interim decision for measurements ``times`` = (T1, T2) and the single update at Tu,
    with the first T1 inputs chosen for it, and the nominal sequence that goes with it:
    (decision, bits), or None where :func:`interim_applies` says no.

    Two prefixes compete on the fine quadrature: that of ``bits`` (the single update's
    nominal sequence) and the one nearest the searched optimum (:func:`_search`). The
    nominal sequence applies the choice of a zero innovation between the measurements (what
    a missed first measurement leaves) and the optimal tail from the mean estimate at Tu."""
    from .tails import tail_solver

    times = model.check_times(times)
    if interim_applies(model, times, Tu) is not None:
        return None
    bits = np.asarray(bits, dtype=np.int8)
    pr = _problem(model, times, Tu, bits)
    T1, first = pr.T1, pr.first_step
    p_bits = pr.Phi @ nominal_trajectory(model, bits)[T1]
    z, w = _nodes(FINE_NODES)
    options = [(bits[:T1], p_bits), _prefix_reaching(pr, _search(pr, p_bits))]
    values = [_values(pr, p, z) for _, p in options]  # (choices, nodes) each, on the fine nodes
    best = int(np.argmin([v.min(axis=0) @ w for v in values]))
    (prefix, p), value = options[best], float(values[best].min(axis=0) @ w)
    edges, choices = _edges(pr, p, z, values[best])
    quadrature = abs(value - _policy_value(pr, p, _nodes(COARSE_NODES)))
    nominal = bits.copy()
    nominal[:T1] = prefix
    nominal[first:Tu] = choices[np.searchsorted(edges, 0.0, side="right")]
    mean = nominal_trajectory(model, nominal)[Tu]
    nominal[Tu:] = tail_solver(model).solve(mean, Tu).bits
    kept = int(np.flatnonzero((pr.choices == bits[first:Tu]).all(axis=1))[0])  # the nominal inputs' choice
    single = pr.J + float(values[0][kept] @ w)
    decision = InterimDecision(T1, first, Tu, edges, choices, pr.J + value, quadrature, single)
    return decision, nominal
