"""The closed-loop objective: its predicted cost is what a fresh Monte Carlo of the same plan
measures, and it beats the paper's plan where assumption (12) fails (high disturbance)."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.planning import plan
from onoff_cosim.controller.simulate import closed_loop


@pytest.fixture(scope="module")
def high(paper_model, paper):
    return paper_model(Q=paper.Q_high)


def _fresh_mc(model, p, samples=8000, seed=987654):
    """The plan's closed loop on the design model with draws the planner never saw."""
    draws = draw_noise(model, np.random.default_rng(seed), samples)
    cost = closed_loop(model, p.open_loop.bits, p.measurement_times, p.updates.times, draws).cost
    return cost.mean(), cost.std(ddof=1) / np.sqrt(samples)


def test_predicted_cost_agrees_with_a_fresh_monte_carlo(high):
    p = plan(high, 2, objective="closed-loop", policy="single")
    mean, se = _fresh_mc(high, p)
    assert p.objective == "closed-loop" and p.updates.times == (p.measurement_times[-1],)
    assert abs(p.predicted_cost - mean) <= 3 * np.hypot(se, p.predicted_cost_stderr)


def test_closed_loop_beats_the_paper_plan_at_high_disturbance(high):
    closed, paper = plan(high, 2, objective="closed-loop"), plan(high, 2, objective="paper")
    (mc_closed, se_closed), (mc_paper, se_paper) = _fresh_mc(high, closed), _fresh_mc(high, paper)
    # the paper's times (18, 24) -> (17, 23) leave the tail too little to act on
    assert mc_closed + 3 * np.hypot(se_closed, se_paper) < mc_paper
    assert closed.predicted_cost < paper.predicted_cost
