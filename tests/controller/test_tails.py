"""Binary tails: the exact solver against exhaustive enumeration, meet-in-the-middle, Bonmin and CPLEX."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from onoff_cosim.controller._tail_cplex import available as cplex_available
from onoff_cosim.controller.model import ModelError
from onoff_cosim.controller.tails import nearest_subset_sum, solve_tail, solve_tails, tail_solver


def _random_columns(rng, n, d=2):
    scales = rng.uniform(0.05, 20.0, size=(1, d))
    return rng.normal(size=(n, d)) * scales, rng.normal(size=d) * scales[0] * np.sqrt(n) * 0.7


@pytest.mark.parametrize("n", range(1, 21))
def test_exact_equals_enumeration(n, rng):
    for _ in range(6):
        G, t = _random_columns(rng, n)
        bits, cost = nearest_subset_sum(G, t, method="exact")
        _, best = nearest_subset_sum(G, t, method="enumerate")
        assert cost == pytest.approx(best, rel=1e-9, abs=1e-12)
        assert cost == pytest.approx(np.sum((G.T @ bits - t) ** 2), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("n", [21, 22, 23, 24, 25])
@pytest.mark.parametrize("d", [2, 3])
def test_exact_equals_meet_in_the_middle(n, d, rng):
    for _ in range(3):
        G, t = _random_columns(rng, n, d)
        _, cost = nearest_subset_sum(G, t, method="exact")
        _, ref = nearest_subset_sum(G, t, method="mitm")
        assert cost == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_paper_tails_exact_vs_mitm_every_length(leg, rng):
    solver = tail_solver(leg)
    for Tu in range(0, leg.N):
        for x in rng.normal(size=(3, 2)) * [0.02, 20.0]:
            exact = solver.solve(x, Tu)
            ref = solver.solve(x, Tu, method="mitm")
            assert exact.proven_optimal and exact.success
            assert exact.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-10)
            # the reported cost is the weighted predicted final error of eq. (7)
            xN = leg.free_response(x, Tu) + leg.input_columns()[Tu:].T @ exact.bits
            assert exact.cost == pytest.approx(leg.weighted_cost(xN - leg.xd), rel=1e-8, abs=1e-10)


def test_batch_equals_single(leg, rng):
    xs = rng.normal(size=(200, 2)) * [0.02, 20.0]
    for Tu in (0, 9, 16, 24):
        batch = solve_tails(leg, xs, Tu)
        single = [solve_tail(leg, x, Tu).cost for x in xs]
        assert_allclose(batch.costs, single, rtol=1e-10, atol=1e-12)


def test_empty_tail_at_N(leg):
    res = solve_tail(leg, [0.1, 0.0], leg.N)
    assert res.bits.shape == (0,) and res.cost == pytest.approx(0.0, abs=1e-20)


def test_tail_errors(leg):
    with pytest.raises(ModelError, match="Tu: update time must be an integer step in 0..25"):
        solve_tail(leg, [0.0, 0.0], 26)
    with pytest.raises(ModelError, match="method: must be one of exact, bonmin, cplex, mitm"):
        solve_tail(leg, [0.0, 0.0], 3, method="gurobi")
    with pytest.raises(ModelError, match="xhat: must have 2 entries"):
        solve_tail(leg, [0.0, 0.0, 1.0], 3)


@pytest.mark.bonmin
def test_bonmin_agrees_with_exact_up_to_10(leg, rng):
    for n in range(1, 11):
        Tu = leg.N - n
        for x in rng.normal(size=(2, 2)) * [0.01, 10.0]:
            b = solve_tail(leg, x, Tu, method="bonmin")
            e = solve_tail(leg, x, Tu)
            assert b.success and b.proven_optimal, b.message
            assert b.cost == pytest.approx(e.cost, rel=1e-6, abs=1e-8)


@pytest.mark.bonmin
def test_bonmin_time_limit_is_reported_not_hidden(leg, capfd):
    res = solve_tail(leg, [0.004, -3.0], 0, method="bonmin", time_limit=0.05)
    assert not res.proven_optimal
    assert "not proven optimal" in res.message or "no binary solution" in res.message
    assert "NLP0014I" not in capfd.readouterr().out  # silenced at the descriptor


@pytest.mark.cplex
@pytest.mark.skipif(not cplex_available(), reason="the optional cplex package is not installed")
def test_cplex_agrees_with_exact(leg, rng):
    for n in (3, 9, 14):
        for x in rng.normal(size=(2, 2)) * [0.01, 10.0]:
            c = solve_tail(leg, x, leg.N - n, method="cplex")
            e = solve_tail(leg, x, leg.N - n)
            assert c.proven_optimal
            assert c.cost == pytest.approx(e.cost, rel=1e-6, abs=1e-6)


def _thin_columns(n: int) -> np.ndarray:
    """A slow pole's tail: columns nearly collinear (a thin zonotope, the DC-motor case)."""
    a = 0.98 ** np.arange(n)[::-1]
    return np.column_stack([10.0 * (1.0 - a) + 0.05, 0.1 * a])


@pytest.mark.parametrize("table_columns", [4, 8])
def test_a_thin_zonotope_outside_its_edge_is_solved_exactly(table_columns):
    """Targets beyond the thin side of a slow pole's zonotope, where the optimum is a knapsack
    of near ties: the search with a head of 12 - table_columns levels equals enumeration of
    all 2^12 tails (the bound directions include each column's normal)."""
    from onoff_cosim.controller._tail_exact import ExactTailKernel

    G = _thin_columns(12)
    kernel = ExactTailKernel(G, table_columns=table_columns)
    codes = np.arange(2**12)
    every = ((codes[:, None] >> np.arange(12)) & 1).astype(float) @ G
    for target in ([30.0, 1.2], [45.0, 0.9], [10.0, -0.4], [60.0, 0.3]):
        bits, cost, _ = kernel.solve(np.array(target))
        best = ((every - target) ** 2).sum(axis=1).min()
        assert cost == pytest.approx(best, rel=1e-12, abs=1e-14)
        assert cost == pytest.approx(((G.T @ bits - target) ** 2).sum(), rel=1e-12)


def _polygon_distance2(G: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Squared distance of each row of r to the 2-D zonotope of the rows of G, from its
    vertices (generators sorted by angle) and each edge as a segment: an independent answer."""
    g = np.where((np.arctan2(G[:, 1], G[:, 0]) < 0)[:, None], -G, G)
    g = g[np.argsort(np.arctan2(g[:, 1], g[:, 0]))]
    start = 0.5 * G.sum(axis=0) - 0.5 * g.sum(axis=0)
    steps = np.vstack([np.zeros(2), g, -g])
    vertices = start + np.cumsum(steps, axis=0)[:-1]
    best, inside = np.full(len(r), np.inf), np.ones(len(r), dtype=bool)
    for a, b in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
        e, w = b - a, r - a
        inside &= e[0] * w[:, 1] - e[1] * w[:, 0] >= -1e-12
        t = np.clip(w @ e / (e @ e), 0.0, 1.0)
        best = np.minimum(best, ((w - t[:, None] * e) ** 2).sum(axis=1))
    return np.where(inside, 0.0, best)


def test_relaxed_bound_is_the_distance_to_the_polygon_and_below_every_tail(rng):
    """In 2-D the relaxed bound equals the distance to the tail's polygon along its edges
    (the polygon's own vertices aside, where it may be lower), and never exceeds the exact tail."""
    from onoff_cosim.controller._tail_exact import Relaxation

    for G in (_thin_columns(14), rng.normal(size=(9, 2))):
        r = G.sum(axis=0) * 0.5 + rng.normal(size=(400, 2)) * np.abs(G).sum(axis=0)
        bound = Relaxation(G).rows(r)
        exact = _enumerated_rows(G, r)
        assert np.all(bound <= exact + 1e-9)
        assert np.all(bound <= _polygon_distance2(G, r) + 1e-9)
        assert np.median(bound / np.maximum(_polygon_distance2(G, r), 1e-300)) > 0.999


def _enumerated_rows(G, r):
    return np.array([nearest_subset_sum(G, t, method="enumerate")[1] for t in r])


def test_a_single_run_controller_prepares_its_update_solves(paper_model):
    """The exact solve of each update time is made ready when the controller is built, so a
    run's recorded tail solve time is the solve's (a first solve had carried the 0.6-0.9 s of
    loading the compiled kernel: 570,000 us in a recording)."""
    from onoff_cosim.controller.online import OnlineController
    from onoff_cosim.controller.openloop import open_loop_plan

    model = paper_model()
    bits = open_loop_plan(model).bits
    ctrl = OnlineController(model, bits, (16,), (16, 19))
    assert {16, 19} <= set(ctrl.solver._prepared)
    batch = OnlineController(paper_model(N=24), bits[:24], (15,), (15,), batch=8)  # a fresh model: no sharing
    assert 15 not in batch.solver._prepared  # batch runs solve in batches, nothing to prepare
