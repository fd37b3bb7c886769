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
