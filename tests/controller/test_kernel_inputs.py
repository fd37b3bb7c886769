"""No input crashes the compiled tail kernels: bad input is refused with a ModelError first (fuzzed)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from onoff_cosim.controller import _tail_exact
from onoff_cosim.controller.model import ModelError
from onoff_cosim.controller.tails import nearest_subset_sum, tail_solver

BAD = [np.nan, np.inf, -np.inf, 1e300, -1e300]
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(BAD))


def _outcome(call):
    """Either a clean ModelError or a result; anything else (a crash, another error) fails."""
    try:
        return call()
    except ModelError as exc:
        assert str(exc).split(":")[0] in {"xhat", "target", "targets", "G", "columns"}
        return None


@settings(max_examples=150, deadline=None)
@given(x=hnp.arrays(np.float64, st.integers(0, 4), elements=floats), Tu=st.integers(0, 24))
# An estimate in range whose target passes LIMIT (found by CI): the exact solve accepts it,
# and meet in the middle, which checks its target, is no reference there.
@example(x=np.array([4.97605197e97, 4.97605197e97]), Tu=5)
def test_solve_refuses_non_finite_and_out_of_range_estimates(leg, x, Tu):
    solver = tail_solver(leg)
    res = _outcome(lambda: solver.solve(x, Tu))
    ok = x.shape == (2,) and np.all(np.isfinite(x)) and np.abs(x).max() <= _tail_exact.LIMIT
    assert (res is not None) == ok
    if res is not None:
        assert np.isfinite(res.cost) and res.bits.shape == (leg.N - Tu,)
        in_range = np.abs(solver.target(x, Tu)).max(initial=0.0) <= _tail_exact.LIMIT
        ref = solver.solve(x, Tu, method="mitm") if leg.N - Tu <= 20 and in_range else res
        assert res.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-10)


@settings(max_examples=100, deadline=None)
@given(xs=hnp.arrays(np.float64, st.tuples(st.integers(0, 5), st.integers(1, 3)), elements=floats))
# Estimates in range whose tail target lands at or past LIMIT (found by CI): the batch
# must accept them, as the one-estimate path does, and agree with it.
@example(xs=np.array([[7.02101209e96, 7.02101209e96]]))
@example(xs=np.array([[1e100, -1e100], [0.0, 0.0]]))
def test_batch_refuses_bad_rows(leg, xs):
    solver = tail_solver(leg)
    res = _outcome(lambda: solver.solve_batch(xs, 16))
    ok = xs.shape[1] == 2 and np.all(np.isfinite(xs)) and (xs.size == 0 or np.abs(xs).max() <= _tail_exact.LIMIT)
    assert (res is not None) == ok
    if res is not None:
        assert res.costs.shape == (xs.shape[0],) and np.all(np.isfinite(res.costs))
        for x, cost in zip(xs, res.costs, strict=True):
            assert cost == pytest.approx(solver.solve(x, 16).cost, rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(
    G=hnp.arrays(np.float64, st.tuples(st.integers(0, 8), st.integers(1, 3)), elements=floats),
    t=hnp.arrays(np.float64, st.integers(1, 3), elements=floats),
)
def test_subset_sum_refuses_bad_columns_and_targets(G, t):
    res = _outcome(lambda: nearest_subset_sum(G, t))
    finite = np.all(np.isfinite(G)) and np.all(np.isfinite(t))
    small = max(np.abs(G).max(initial=0), np.abs(t).max()) <= _tail_exact.LIMIT
    assert (res is not None) == (G.shape[1] == t.shape[0] and finite and small)
    if res is not None and len(G):
        _, best = nearest_subset_sum(G, t, method="enumerate")
        # distances of large vectors carry rounding of order eps * |vector|^2: the tolerance scales with it
        scale = np.abs(t).sum() + np.abs(G).sum()
        assert res[1] == pytest.approx(best, rel=1e-9, abs=1e-12 + 1e-14 * scale**2)


@pytest.mark.parametrize("value", ["0.1", ["a", "b"], None, object(), [[0.1, 0.2]], [], [0.1, "x"]])
def test_wrong_types_and_shapes_are_named(leg, value):
    with pytest.raises(ModelError, match="^xhat: must"):
        tail_solver(leg).solve(value, 10)


def test_a_nan_estimate_from_the_filter_is_refused_not_a_segfault(leg):
    """The case of the issue: a NaN estimate at the update (3 of 3 tries crashed before)."""
    solver = tail_solver(leg)
    solver.solve([0.1, 0.0], 16)  # prepare the compiled path
    for x in ([np.nan, 0.0], [0.0, np.nan], [np.inf, 1.0]):
        with pytest.raises(ModelError, match="xhat: must be finite"):
            solver.solve(x, 16)
    with pytest.raises(ModelError, match="targets: must be finite"):
        _tail_exact.ExactTailKernel(solver.columns(16)).solve_many(np.array([[np.nan, 0.0]]))


@pytest.mark.parametrize(
    ("G", "t"),
    [
        ([[1e-320, 1e-320]], [0.0, 0.0]),
        ([[5e-324, 0.0]], [0.0, 0.2]),
        ([[1e-320, 1e-320], [1e-320, 0.0]], [1e-320, 0.0]),
        ([[1e-320, 0.0]], [1e100, 0.0]),
    ],
)
def test_sums_spread_by_a_subnormal_amount(G, t):
    """The table's bucket scale is 1 / width: for sums that differ by a subnormal amount it
    overflowed, and a target at the first sum gave 0 x inf = NaN as a bucket index, read
    out of bounds (a segfault CI found). Now the answer is enumeration's."""
    G = np.array(G)
    _, cost = nearest_subset_sum(G, np.array(t))
    _, best = nearest_subset_sum(G, np.array(t), method="enumerate")
    assert cost == best
