"""The searches' certificates are true: lower_bound <= the optimum (by enumeration) <= cost,
the gap asked for is met, and a search stopped early still bounds the optimum."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onoff_cosim.controller._tail_exact import ExactTailKernel
from onoff_cosim.controller.openloop import _penalized


def _enumerate(G, r, rho=0.0):
    """The optimum of ||G'b - r||^2 + rho * transitions(b) (u(-1) = 0) over all 2^n sequences."""
    n = G.shape[0]
    B = np.array(list(itertools.product((0, 1), repeat=n)), dtype=float)
    cost = np.sum((B @ G - r) ** 2, axis=1)
    if rho:
        cost += rho * np.abs(np.diff(np.hstack([np.zeros((len(B), 1)), B]), axis=1)).sum(axis=1)
    return float(cost.min())


problems = st.tuples(
    st.integers(8, 14),  # columns
    st.integers(0, 2**32 - 1),  # seed
    st.sampled_from([0.0, 1e-6, 1e-3, 0.1, 1.0]),  # gap
    st.sampled_from([0, 3, 40, 1000]),  # steps per slice before the stop (0: run to the end)
)


def _problem(n, seed, d=2):
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(n, d)) * np.geomspace(1.0, 0.05, n)[:, None]
    r = rng.normal(size=d) * 0.7 * np.abs(G).sum(axis=0)
    return G, r


@settings(max_examples=60, deadline=None)
@given(problems)
def test_tail_certificate_bounds_the_enumerated_optimum(problem):
    n, seed, gap, steps = problem
    G, r = _problem(n, seed)
    kernel = ExactTailKernel(G, table_columns=4)  # a deep tree: n - 4 head levels
    cert = kernel.search(r, gap=gap, time_limit=0.0 if steps else np.inf, slice_steps=steps)
    best = _enumerate(G, r)
    assert cert.lower_bound <= best * (1 + 1e-12) + 1e-15
    assert cert.cost == pytest.approx(float(np.sum((G.T @ cert.bits - r) ** 2)), rel=1e-9, abs=1e-15)
    assert best <= cert.cost * (1 + 1e-12) + 1e-15
    if cert.status != "time limit":
        assert cert.cost - best <= gap * (1 + 1e-9) + 1e-12
        if cert.status == "optimal":
            assert cert.cost == pytest.approx(best, rel=1e-9, abs=1e-14)


@settings(max_examples=40, deadline=None)
@given(problems, st.sampled_from([1e-3, 0.05, 0.5]))
def test_penalized_certificate_bounds_the_enumerated_optimum(problem, rho):
    n, seed, gap, steps = problem
    G, r = _problem(n, seed)
    cert = _penalized(G, r, rho, gap=gap, time_limit=0.0 if steps else np.inf, slice_steps=steps)
    best = _enumerate(G, r, rho)
    cost = float(np.sum((G.T @ cert.bits - r) ** 2)) + rho * int(np.abs(np.diff(np.r_[0, cert.bits])).sum())
    assert cost == pytest.approx(cert.cost, rel=1e-9, abs=1e-15)
    assert cert.lower_bound <= best * (1 + 1e-12) + 1e-15 and best <= cost * (1 + 1e-12) + 1e-15
    if cert.status != "time limit":
        assert cost - best <= gap * (1 + 1e-9) + 1e-12


def test_a_stopped_search_reports_the_time_limit(leg):
    """N = 45 exactly (gap 0) needs many seconds; a 0.3 s limit stops it with a valid bound."""
    import time

    from onoff_cosim.controller.tails import tail_solver

    m = leg.__class__(
        **{**{k: getattr(leg, k) for k in ("A", "B", "C", "Q", "R", "P0", "xd", "W", "levels", "Ts")}, "N": 45}
    )
    solver = tail_solver(m)
    kernel, target = solver.kernel(0), solver.target(m.x0, 0)
    t0 = time.perf_counter()
    cert = kernel.search(target, gap=0.0, time_limit=0.3)
    assert time.perf_counter() - t0 < 1.0
    assert cert.status == "time limit" and not cert.proven and 0.0 <= cert.lower_bound <= cert.cost
    fine = kernel.search(target, gap=1e-9)  # a sequence within 1e-9 of the optimum exists
    assert fine.status == "within gap" and cert.lower_bound <= fine.cost


@settings(max_examples=40, deadline=None)
@given(
    N=st.integers(4, 14),
    a=st.integers(1, 4),
    seed=st.integers(0, 2**32 - 1),
    q=st.sampled_from([0.1, 10.0, 1000.0]),
)
def test_measurement_branch_and_bound_is_exhaustive_search(paper_model, N, a, seed, q):
    """The compiled search finds the exhaustive optimum over random allowed steps."""
    from onoff_cosim.controller.objective import schedule_measurements

    rng = np.random.default_rng(seed)
    allowed = sorted(rng.choice(N, size=max(a, int(rng.integers(a, N + 1))), replace=False).tolist())
    model = paper_model(N=N, Q=[[q]])
    bb = schedule_measurements(model, a, method="branch_and_bound", allowed=allowed)
    ex = schedule_measurements(model, a, method="exhaustive", allowed=allowed)
    assert bb.reduced_cost == pytest.approx(ex.reduced_cost, rel=1e-10)
    assert bb.gap == 0.0 and bb.lower_bound == pytest.approx(ex.reduced_cost, rel=1e-10)
    assert set(bb.times) <= set(allowed)


def test_measurement_search_stopped_by_the_time_limit_still_bounds(paper_model):
    from onoff_cosim.controller._schedule_bb import ScheduleSearch
    from onoff_cosim.controller.objective import schedule_measurements

    model = paper_model(N=40)
    exact = schedule_measurements(model, 4, method="exhaustive")
    search = ScheduleSearch(model, 4, np.ones(40, dtype=bool))
    state = search.start()
    for _ in range(3):  # three tiny slices, then stop
        search.run(state, 0.0, 5)
    bound = min(state[6][0], search.open_bound(state))
    assert bound <= exact.reduced_cost * (1 + 1e-12) <= state[6][0] * (1 + 1e-12)


def test_the_schedule_search_is_the_c_extension_built_at_install():
    """The install compiled the C search (pyproject's ext-modules): a fresh install's first
    schedule does not wait for numba to compile the kernel."""
    from onoff_cosim.controller import _schedule_bb

    assert _schedule_bb._C_SEARCH is not None


@pytest.mark.slow
@pytest.mark.parametrize("full_state", [False, True], ids=["C=[1 0]", "C=I"])
def test_the_c_schedule_search_answers_as_the_numba_kernel_and_enumeration(paper_model, monkeypatch, full_state):
    """The least reduced cost and every set below a threshold, from the C search and from the
    numba kernel, equal exhaustive enumeration (N = 20, a = 3, random allowed steps)."""
    from onoff_cosim.controller import _schedule_bb
    from onoff_cosim.controller.objective import reduced_objective

    changes = {"C": np.eye(2), "R": np.diag([1e-4, 1.0])} if full_state else {}
    model = paper_model(N=20, **changes)
    allowed = np.ones(20, dtype=bool)
    allowed[[2, 7, 11]] = False
    sets = [s for s in itertools.combinations(range(20), 3) if allowed[list(s)].all()]
    costs = np.array([reduced_objective(model, s) for s in sets])
    threshold = np.sort(costs)[40]
    answers = []
    for c_search in (_schedule_bb._C_SEARCH, None):
        monkeypatch.setattr(_schedule_bb, "_C_SEARCH", c_search)
        search = _schedule_bb.ScheduleSearch(model, 3, allowed)
        found, found_costs, count = search.below(threshold)
        answers.append((search.least_cost(), found, found_costs, count))
    for least, found, found_costs, count in answers:
        assert least == pytest.approx(costs.min(), rel=1e-12)
        assert count == int(np.sum(costs < threshold)) == len(found)
        want = sorted((c, s) for c, s in zip(costs, sets, strict=True) if c < threshold)
        np.testing.assert_allclose(found_costs, [c for c, _ in want], rtol=1e-12)
