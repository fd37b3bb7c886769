"""The interim decision (issue 17, item 6): the inputs between two measurements chosen from
the first one's innovation, against dense quadrature, exact tails and the closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.interim import _problem, _values, expected_least_distance, interim_applies
from onoff_cosim.controller.model import ModelError
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import OnlineController, closed_loop
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.controller.tails import tail_solver
from onoff_cosim.orchestrator.config.scenario import load_scenario


def _dense(sums, r, t, sigma):
    """E min_b ||s_b - r - t nu||^2 by the trapezoid rule on 200,001 points over +-10 sigma."""
    nu = np.linspace(-10 * sigma, 10 * sigma, 200_001)
    d = ((sums[None, :, :] - r[None, None, :] - nu[:, None, None] * t) ** 2).sum(axis=2).min(axis=1)
    w = np.exp(-0.5 * (nu / sigma) ** 2)
    return float(np.trapezoid(d * w, nu) / np.trapezoid(w, nu))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_envelope_is_the_expected_least_distance(seed):
    """The lower envelope of lines, integrated piece by piece, against dense quadrature of the
    minimum itself, with repeated points and points of equal slope among them."""
    rng = np.random.default_rng(seed)
    sums = rng.normal(size=(40, 2)) * 3.0
    t = rng.normal(size=2)
    perp = np.array([-t[1], t[0]])
    sums = np.vstack([sums, sums[:5], sums[:5] + perp])  # duplicates; same t . s, other distance
    rows = rng.normal(size=(4, 2)) * 2.0
    got = expected_least_distance(sums, rows, t, 1.3)
    want = [_dense(sums, r, t, 1.3) for r in rows]
    np.testing.assert_allclose(got, want, rtol=1e-7)


@pytest.fixture(scope="module")
def tmsu():
    """paper-tmsu-high planned for the closed loop: measurements (15, 17), one update at 17."""
    model = load_scenario("paper-tmsu-high").model
    return model, plan(model, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop"))


def test_tmsu_high_gets_an_interim_decision_below_1436(tmsu):
    """The issue's target: predicted at most 1436 (the single update's 1439.1), and a closed
    loop of 20,000 fresh draws on the design model (filter, table, exact tails) confirms
    J + E[residual] within four standard errors."""
    model, p = tmsu
    d = p.interim
    assert d is not None and (d.measure_step, d.first_step, d.update_step) == (15, 15, 17)
    assert p.predicted_cost <= 1436.0
    assert d.single_cost == pytest.approx(1439.1, abs=0.5)
    draws = draw_noise(model, np.random.default_rng(9), 20_000)
    res = closed_loop(model, p.open_loop.bits, p.measurement_times, p.updates.times, draws, interim=d)
    rho = res.tail_residual[17]
    assert p.reduced_cost + rho.mean() == pytest.approx(p.predicted_cost, abs=4 * rho.std() / np.sqrt(rho.size))


def test_a_computation_delay_moves_the_chosen_inputs_one_later():
    """With [sensing] delay = 1 the update is at 18 and the measurement at 15 is usable from 16:
    the table sets inputs 16-17, and the closed loop confirms its predicted cost."""
    model = load_scenario("paper-tmsu-high").model
    p = plan(model, Sensing(2, update_policy="single", delay=1), PlanningSettings(objective="closed-loop"))
    d = p.interim
    assert p.updates.times == (18,) and (d.measure_step, d.first_step, d.update_step) == (15, 16, 18)
    assert p.predicted_cost < d.single_cost - 5.0
    draws = draw_noise(model, np.random.default_rng(5), 20_000)
    rho = closed_loop(model, p.open_loop.bits, p.measurement_times, (18,), draws, interim=d).tail_residual[18]
    assert p.reduced_cost + rho.mean() == pytest.approx(p.predicted_cost, abs=4 * rho.std() / np.sqrt(rho.size))


def test_each_interval_applies_the_best_inputs(tmsu):
    """At innovations inside intervals, the table's inputs are the best of the four by
    their conditional expected residual, estimated by exact tails of 20,000 draws of the
    second innovation (common to the four): within three standard errors of the best."""
    model, p = tmsu
    d = p.interim
    pr = _problem(model, p.measurement_times, 17, p.open_loop.bits)
    solver = tail_solver(model)
    rng = np.random.default_rng(3)
    z2 = rng.standard_normal(20_000)
    mids = np.r_[d.edges[0] - 0.05, 0.5 * (d.edges[1:] + d.edges[:-1]), d.edges[-1] + 0.05]
    p_part = pr.Phi @ _estimate_before(model, p, 15)
    for nu in mids[[0, len(mids) // 2, -1]]:
        r = p_part + pr.offsets[:, None, :] + nu * pr.a + (pr.sigma2 * z2)[None, :, None] * pr.t
        costs = np.array([_tail_costs(solver, model, row) for row in r])  # (4, draws)
        chosen = [tuple(c) for c in pr.choices].index(tuple(d.choose(nu)))
        diff = costs[chosen] - costs
        se = diff.std(axis=1) / np.sqrt(diff.shape[1]) + 1e-12
        assert (diff.mean(axis=1) <= 3 * se).all(), (nu, diff.mean(axis=1), se)
        exact = _values(pr, p_part, np.array([nu / pr.sigma1]))[:, 0]
        np.testing.assert_allclose(exact, costs.mean(axis=1), atol=4 * costs.std(axis=1).max() / np.sqrt(z2.size))


def _estimate_before(model, p, T1):
    from onoff_cosim.controller.openloop import nominal_trajectory

    return nominal_trajectory(model, p.open_loop.bits)[T1]


def _tail_costs(solver, model, targets):
    """The exact tail cost of each weighted target at 17: min_b ||G b - r||^2 by enumeration."""
    from onoff_cosim.controller._tail_exact import enumerate_sums

    sums = enumerate_sums(np.asarray(solver.columns(17), dtype=float))[0]
    return np.min(((sums[None, :, :] - targets[:, None, :]) ** 2).sum(axis=2), axis=1)


def test_single_and_batch_runs_apply_the_same_table(tmsu):
    """One run at a time and a batch of runs make the same decisions from the same noise."""
    model, p = tmsu
    draws = draw_noise(model, np.random.default_rng(4), 20)
    batch = closed_loop(model, p.open_loop.bits, p.measurement_times, p.updates.times, draws, interim=p.interim)
    assert (batch.bits[:, 15:17] != p.open_loop.bits[15:17]).any()  # the table does decide
    ctrl = OnlineController(model, p.open_loop.bits, p.measurement_times, p.updates.times, interim=p.interim)
    for s in range(20):
        ctrl.reset()
        x, bits = draws.x0[s].copy(), []
        for k in range(model.N):
            y = x @ model.C.T + draws.v[s, k] if ctrl.measures(k) else None
            bit = ctrl.step(k, y).bit
            bits.append(bit)
            x = model.step(x, model.levels[bit]) + draws.w[s, k] @ model.Bw.T
        assert bits == batch.bits[s].tolist()


def test_where_no_interim_decision_applies_and_how_to_turn_it_off(tmsu):
    model, p = tmsu
    assert interim_applies(model, (15,), 17) == "an interim decision needs exactly two measurements"
    assert "more than" in interim_applies(model, (5, 17), 17)  # 12 inputs between
    off = plan(model, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop", interim=False))
    assert off.interim is None and off.predicted_cost == pytest.approx(1439.1, abs=0.7)
    with pytest.raises(ModelError, match="interim"):
        PlanningSettings(interim="yes")
    with pytest.raises(ModelError, match="interim decision"):
        OnlineController(model, p.open_loop.bits, (15, 20), (20,), interim=p.interim)
