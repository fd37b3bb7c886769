"""The closed-loop objective: its predicted cost is what a fresh Monte Carlo of the same plan
measures, and it beats the paper's plan where assumption (12) fails (high disturbance)."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import closed_loop
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan

PAPER = PlanningSettings(objective="paper")


@pytest.fixture(scope="module")
def high(paper_model, paper):
    return paper_model(Q=paper.Q_high)


def _fresh_mc(model, p, samples=8000, seed=987654):
    """The plan's closed loop on the design model with draws the planner never saw."""
    draws = draw_noise(model, np.random.default_rng(seed), samples)
    cost = closed_loop(model, p.open_loop.bits, p.measurement_times, p.updates.times, draws).cost
    return cost.mean(), cost.std(ddof=1) / np.sqrt(samples)


def test_predicted_cost_agrees_with_a_fresh_monte_carlo(high):
    p = plan(high, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop"))
    mean, se = _fresh_mc(high, p)
    assert p.objective == "closed-loop" and p.updates.times == (p.measurement_times[-1],)
    assert abs(p.predicted_cost - mean) <= 3 * np.hypot(se, p.predicted_cost_stderr)


def test_closed_loop_beats_the_paper_plan_at_high_disturbance(high):
    closed, paper = plan(high, Sensing(2), PlanningSettings(objective="closed-loop")), plan(high, Sensing(2), PAPER)
    (mc_closed, se_closed), (mc_paper, se_paper) = _fresh_mc(high, closed), _fresh_mc(high, paper)
    # the paper's times (18, 24) -> (17, 23) leave the tail too little to act on
    assert mc_closed + 3 * np.hypot(se_closed, se_paper) < mc_paper
    assert closed.predicted_cost < paper.predicted_cost


@pytest.mark.parametrize("sigma", [0.3, 2.0, 9.0])
def test_quantization_error_is_the_gaussian_expectation(sigma):
    """The closed form of E[min_k (X - c_k)^2], X ~ N(mu, sigma^2), against a million draws."""
    from onoff_cosim.controller.closed_loop import _quantization_error

    rng = np.random.default_rng(31)
    c = np.unique(rng.normal(0.0, 3.0, 7))
    mu = np.array([-4.0, 0.3, 2.5])
    got = _quantization_error(mu, c, sigma)
    x = mu[:, None] + sigma * rng.standard_normal((3, 1_000_000))
    err = ((x[..., None] - c) ** 2).min(axis=-1)
    se = err.std(axis=1, ddof=1) / np.sqrt(err.shape[1])
    np.testing.assert_array_less(np.abs(got - err.mean(axis=1)), 4 * se)


def test_residual_floor_is_below_every_policy(high):
    """The floor under the tail residual is at most what a Monte Carlo of the residual gives,
    for the paper's nominal and the chosen one, on sets late and early (3 standard errors)."""
    from onoff_cosim.controller.closed_loop import residual_floor
    from onoff_cosim.controller.openloop import open_loop_plan
    from onoff_cosim.controller.updates import tail_residual

    closed = plan(high, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop"))
    for bits in (open_loop_plan(high).bits, closed.open_loop.bits):
        for times in [(17, 23), (18, 24), (15, 17), (16, 24)]:
            r = tail_residual(high, bits, times, times[-1], samples=4000, rng=np.random.default_rng(8))
            assert residual_floor(high, times) <= r.mean + 3 * r.stderr, (times, r.mean)
    assert residual_floor(high, (17, 23)) > 50  # two inputs left: the innovation at 23 cannot be absorbed


@pytest.mark.slow
def test_the_reach_floor_is_below_every_policy_on_the_dc_motor():
    """The DC motor stage (bench/scenarios): where the inputs before the first measurement
    cannot put the target where the tail needs it, the floor is far above J, and yet below
    the closed loop of every prefix tried (the open loop's, all ON, all OFF, two random ones)
    with one update or an update at each measurement (3000 draws, 3 standard errors)."""
    from pathlib import Path

    from onoff_cosim.controller.closed_loop import residual_floor
    from onoff_cosim.controller.noise import draw_noise
    from onoff_cosim.controller.objective import reduced_objective
    from onoff_cosim.controller.online import closed_loop
    from onoff_cosim.controller.openloop import open_loop_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario

    bench = Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "dc-motor.toml"
    model = load_scenario(str(bench)).model
    rng = np.random.default_rng(2)
    prefixes = [open_loop_plan(model).bits, np.ones(40, np.int8), np.zeros(40, np.int8)]
    prefixes += [rng.integers(0, 2, 40).astype(np.int8) for _ in range(2)]
    draws = draw_noise(model, np.random.default_rng(3), 3000)
    for times in [(10, 11), (21, 34), (25, 39)]:
        floor = reduced_objective(model, times) + residual_floor(model, times)
        assert floor - reduced_objective(model, times) > 0.09  # the reach adds it (the free shift: 0 to 0.061)
        for bits in prefixes:
            for updates in [times[-1:], times]:
                cost = closed_loop(model, bits, times, updates, draws).cost
                assert floor <= cost.mean() + 3 * cost.std() / np.sqrt(cost.size), (times, updates, cost.mean())


@pytest.mark.slow
def test_closed_loop_floor_is_the_enumerated_minimum(paper_model):
    """From any starting set, the J-ordered floor equals the minimum of J + residual floor over
    every pair of times (N = 14, all 91 pairs enumerated)."""
    from itertools import combinations

    from onoff_cosim.controller.closed_loop import closed_loop_floor, residual_floor
    from onoff_cosim.controller.objective import reduced_objective

    model = paper_model(N=14, xd=[0.05, 0.0], Q=50.0)
    every = {T: reduced_objective(model, T) + residual_floor(model, T) for T in combinations(range(14), 2)}
    want = min(every.values())
    for start in [(0, 1), (6, 12), min(every, key=every.get)]:
        f = closed_loop_floor(model, start)
        assert f.complete and f.value == pytest.approx(want, rel=1e-12) and every[f.times] == pytest.approx(want)


def test_two_measurements_cannot_reach_1420_at_high_disturbance(high):
    """Issue 12's aim of 1420 for TMSU-high: no causal policy with two measurements expects less
    than 1429.9 (J(15, 17) alone is 1429.9; the sets with lower J leave too few inputs)."""
    p = plan(high, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop"))
    floor = p.floor
    assert floor.complete and floor.times == (15, 17)
    assert 1420 < floor.value <= p.predicted_cost < floor.value + 15


def test_slab_floor_is_the_least_expected_distance_to_an_interval():
    """In one dimension the slab floor is exact: E[dist(X, [lo, hi])^2] for X ~ N(mu, s^2) is
    least at the interval's centre, and there equals the closed form (a million draws, 4 se;
    off centre it is larger)."""
    from onoff_cosim.controller.closed_loop import _slab_floor

    rng = np.random.default_rng(5)
    G = np.array([[0.7], [0.4], [-0.2]])  # the interval [-0.2, 1.1]
    lo, hi = -0.2, 1.1
    for s in (0.1, 0.6, 3.0):
        floor = _slab_floor(np.array([[s * s]]), G)
        for mu, at_least in ((0.45, False), (0.9, True), (-1.0, True)):
            x = mu + s * rng.standard_normal(1_000_000)
            d2 = np.maximum(0.0, np.maximum(lo - x, x - hi)) ** 2
            mean, se = d2.mean(), d2.std(ddof=1) / 1000.0
            assert floor <= mean + 4 * se + 1e-12
            if not at_least:
                assert abs(floor - mean) <= 4 * se + 1e-12


def test_scored_sets_are_those_scoring_every_set_gives(paper_model):
    """The bounded search scores few sets, and its top sets are the top of every pair with J
    below the best score, each scored on its own draws (N = 14, all 91 pairs enumerated)."""
    from itertools import combinations

    from onoff_cosim.controller.closed_loop import _residual_estimate, _scored_sets
    from onoff_cosim.controller.objective import reduced_objective
    from onoff_cosim.controller.openloop import open_loop_plan
    from onoff_cosim.controller.tails import tail_solver
    from onoff_cosim.controller.updates import estimate_draws

    model = paper_model(N=14, xd=[0.05, 0.0], Q=50.0)
    bits0, solver = open_loop_plan(model).bits, tail_solver(model)
    every = {}
    for T in combinations(range(14), 2):
        xs = estimate_draws(model, bits0, T, T[-1], samples=500, rng=np.random.default_rng(3))
        every[T] = reduced_objective(model, T) + _residual_estimate(solver, xs, T[-1], 500 // 8)[0]
    best = min(every.values())
    eligible = sorted((v, T) for T, v in every.items() if reduced_objective(model, T) < best)
    scored, count, bounded, complete = _scored_sets(model, 2, 0, bits0, 500, 3, 20_000, top=3)
    assert complete and count < len(every)
    assert [s[1] for s in scored[:3]] == [T for _, T in eligible[:3]]
    assert [s[0] for s in scored[:3]] == pytest.approx([v for v, _ in eligible[:3]], rel=1e-12)


def test_an_early_innovation_bounds_a_late_first_measurement():
    """The DC-motor stage measured at 36 and 37 of 40: the innovation at 37 alone allows a
    residual of 0.001, but the one at 36, which the 4 inputs after it cannot follow, bounds
    it by more than 1.5. A Monte Carlo of the residual of two policies there (all OFF and
    alternating before 37, exact tails at 37) lies above the bound (3 standard errors)."""
    from pathlib import Path

    from onoff_cosim.controller.closed_loop import _quantization_floor, _slab_floor, residual_floor
    from onoff_cosim.controller.kalman import covariance_history, gain
    from onoff_cosim.controller.tails import tail_solver
    from onoff_cosim.controller.updates import tail_residual
    from onoff_cosim.orchestrator.config.scenario import load_scenario

    model = load_scenario(Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "dc-motor.toml").model
    times = (36, 37)
    prior = covariance_history(model, times).prior[37]
    T = model.weight_factor() @ model.powers()[model.N - 37] @ gain(prior, model.C, model.R)
    cov, G = T @ (model.C @ prior @ model.C.T + model.R) @ T.T, np.asarray(tail_solver(model).columns(37), dtype=float)
    last_only = max(_slab_floor(cov, G), _quantization_floor(cov, G))
    floor = residual_floor(model, times)
    assert last_only < 0.01 and floor > 1.5
    for bits in (np.zeros(model.N, dtype=np.int8), np.tile([1, 0], model.N // 2).astype(np.int8)):
        r = tail_residual(model, bits, times, 37, samples=4000, rng=np.random.default_rng(3))
        assert floor <= r.mean + 3 * r.stderr, r.mean


def test_the_quantization_bound_is_a_bound_and_tight():
    """The bound over the shift against a grid ten times as dense: never above the grid's
    least value, and short of it by no more than the half grid step on its square root
    (random point sets and spreads); with ``enough`` below it, the coarse grid's bound, no
    higher."""
    from onoff_cosim.controller.closed_loop import _least_quantization_error, _quantization_error

    rng = np.random.default_rng(0)
    for _ in range(8):
        c = np.unique(rng.normal(size=int(rng.integers(3, 300))) * 3)
        sigma = float(rng.uniform(0.05, 2.0))
        grid = np.linspace(c[0] - 8 * sigma, c[-1] + 8 * sigma, 20001)
        dense = float(_quantization_error(grid, c, sigma).min())
        bound = _least_quantization_error(c, sigma)
        half_step = 0.5 * (grid[-1] - grid[0]) / 2000
        assert max(0.0, np.sqrt(dense) - half_step - 1e-12) ** 2 <= bound <= dense
        assert _least_quantization_error(c, sigma, enough=0.0) <= bound


@pytest.mark.slow
def test_a_state_known_exactly_with_a_noise_free_sensor_is_a_clear_error(paper_model):
    """P0 = 0, Q = 0 and R = 0: every innovation covariance C P C' + R is 0, so eq. (4) has no
    gain and the closed-loop search had NaN costs (it ended in a TypeError). Now a ModelError
    names R and what to change; with R > 0 the same model plans."""
    from onoff_cosim.controller.model import ModelError

    known = paper_model(Q=0.0, R=0.0, P0=[[0.0, 0.0], [0.0, 0.0]])
    with pytest.raises(ModelError, match=r"R: C P C' \+ R is singular"):
        plan(known, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop"))
    noisy = known.with_(R=np.array([[1e-6]]))
    p = plan(noisy, Sensing(1), PlanningSettings(objective="closed-loop"))
    assert np.isfinite(p.predicted_cost)


def test_a_search_cut_at_max_sets_still_scores_the_sets_it_listed(high):
    """A cap reached before any set was scored left nothing to choose from, and planning ended
    in a TypeError (the heated room's energy study at a = 5, 20,745 sets listed). Now the
    listed sets are scored as in a complete search, and the result says it was cut."""
    from onoff_cosim.controller.closed_loop import closed_loop_schedule

    cut = closed_loop_schedule(high, 2, max_sets=3, top=1, samples=500, nominal_samples=2000)
    assert "stopped at max_sets = 3" in cut.search and cut.scored >= 1
    assert np.isfinite(cut.expected_cost) and cut.expected_cost >= cut.reduced_cost
