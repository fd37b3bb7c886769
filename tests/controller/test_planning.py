"""Steps 1 and 3 against enumeration, analytic identities and the paper's Section V."""

from __future__ import annotations

from dataclasses import replace
from itertools import groupby

import numpy as np
import pytest

from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.online import closed_loop
from onoff_cosim.controller.openloop import near_optimal_peaks, nominal_trajectory, open_loop_plan
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.controller.updates import (
    estimate_distribution,
    latest_update_time,
    multiple_updates,
    tail_residual,
)

PAPER = PlanningSettings(objective="paper")


def _enumerate_open_loop(model, penalty=0.0):
    """Exhaustive search over all 2^N sequences, in blocks (the reference for Step 1)."""
    N = model.N
    G = model.input_columns() @ model.weight_factor().T
    r = (model.xd - model.free_response(model.x0, 0)) @ model.weight_factor().T
    lo_n = min(N, 13)
    hi_n = N - lo_n
    lo_codes = np.arange(2**lo_n)
    lo_bits = ((lo_codes[:, None] >> np.arange(lo_n)) & 1).astype(np.int8)  # inputs hi_n..N-1
    lo_sums = lo_bits @ G[hi_n:]
    best, best_bits = np.inf, None
    for code in range(2**hi_n):
        head = ((code >> np.arange(hi_n)) & 1).astype(np.int8)
        cost = np.sum((head @ G[:hi_n] + lo_sums - r) ** 2, axis=1)
        if penalty:
            full = np.concatenate([np.broadcast_to(head, (len(lo_bits), hi_n)), lo_bits], axis=1)
            trans = np.sum(np.diff(np.concatenate([np.zeros((len(full), 1), np.int8), full], 1), axis=1) != 0, 1)
            cost = cost + penalty * trans
        j = int(np.argmin(cost))
        if cost[j] < best:
            best, best_bits = float(cost[j]), np.concatenate([head, lo_bits[j]])
    return best_bits, best


def test_open_loop_is_the_enumerated_optimum(leg):
    ol = open_loop_plan(leg)
    _, best = _enumerate_open_loop(leg)
    assert ol.nominal_cost == pytest.approx(best, rel=1e-9, abs=1e-12)
    assert ol.nominal_cost < 1e-4  # many sequences reach the target almost exactly
    assert ol.expected_cost == pytest.approx(694.7, abs=0.05)
    text = "0" + "".join(map(str, ol.bits))  # u(-1) = 0
    assert ol.switches == text.count("01")  # OFF-to-ON, counted on the text of the sequence


@pytest.mark.parametrize("weight", [2e7, 1e8, 1e9])
def test_energy_aware_plan_is_the_enumerated_optimum(paper_model, weight):
    model = paper_model(N=16)
    per = 0.5 * 1e-9 * 20.0**2
    ol = open_loop_plan(model, energy_weight=weight)
    bits, best = _enumerate_open_loop(model, penalty=weight * per)
    assert ol.objective == pytest.approx(best, rel=1e-9, abs=1e-12)
    runs = [len(list(g)) for _, g in groupby("0" + "".join(map(str, ol.bits)))]
    assert ol.transitions == len(runs) - 1  # every change starts a new run of equal inputs
    assert ol.switching_energy_J == pytest.approx(2e-7 * (len(runs) - 1), rel=1e-12)  # 1/2 1 nF (20 V)^2 each


def test_energy_weight_trades_switches_for_error(leg):
    plain = open_loop_plan(leg)
    frugal = open_loop_plan(leg, energy_weight=1e8)
    assert frugal.transitions < plain.transitions
    assert frugal.nominal_cost > plain.nominal_cost


def test_estimate_distribution_matches_the_filter(leg):
    """The analytic law of xhat(Tu) (eqs. 19-21) against filter estimates in closed loop."""
    ol = open_loop_plan(leg)
    draws = draw_noise(leg, np.random.default_rng(4), 20000)
    res = closed_loop(leg, ol.bits, (16,), (), draws)
    mean, cov = estimate_distribution(leg, ol.bits, (16,), 19)
    est = res.estimates[:, 19]
    assert np.all(np.abs(est.mean(axis=0) - mean) < 4 * np.sqrt(np.diag(cov) / 20000))
    np.testing.assert_allclose(np.cov(est.T), cov, rtol=0.05)


def test_tail_residual_at_16_is_small(leg):
    """Paper: 2.35 (its own sample); the independent check gives about 2.1."""
    ol = open_loop_plan(leg)
    res = tail_residual(leg, ol.bits, (16,), 16, samples=4000, rng=np.random.default_rng(1))
    assert 1.5 < res.mean < 3.0
    assert res.mean < 0.01 * reduced_objective(leg, (16,))


def test_latest_update_and_residual_growth(leg):
    ol = open_loop_plan(leg)
    latest, res = latest_update_time(leg, ol.bits, (16,), rel_tol=0.05, samples=2000)
    # Independent check: about 8 at Tu = 17-18, 22 at 19 and 41 at 20 (J = 406, 5 % = 20.3).
    assert latest == 18
    assert 5 < res[17].mean < 12 and 5 < res[18].mean < 12 and 16 < res[19].mean < 28


def test_closed_loop_mean_is_reduced_objective_plus_residual(leg):
    """With one update the final error splits into independent parts: E cost = J + E residual."""
    ol = open_loop_plan(leg)
    draws = draw_noise(leg, np.random.default_rng(2), 8000)
    res = closed_loop(leg, ol.bits, (16,), (16,), draws)
    se = res.cost.std(ddof=1) / np.sqrt(len(res.cost))
    expect = reduced_objective(leg, (16,)) + res.tail_residual[16].mean()
    assert abs(res.cost.mean() - expect) < 3.5 * se
    assert res.ip_solved == 8000


def test_multiple_update_algorithm_high_disturbance(leg_high):
    """TMTU (Section V-B3): a single update at 23 leaves a large residual; the algorithm adds 17."""
    ol = open_loop_plan(leg_high)
    upd = multiple_updates(leg_high, ol.bits, (17, 23), samples=1000)
    assert upd.times == (17, 23)
    assert not upd.assumption_holds and "fails" in upd.message
    single_residual = upd.history[0][1]
    # Paper: 325.8 with the update at 23 only, 138.1 with both (a factor 2.4).
    assert single_residual > 2 * upd.residual
    # Case 2 tried 22 down to 17, latest first, none negligible; every integer program counted:
    # 1000 (update at 23) + 6 x 1000 (the tries) + 2 x 1000 (the final check at 17 and 23)
    assert [u[-1] for u, _, _ in upd.searched] == [22, 21, 20, 19, 18, 17]
    assert all(m > upd.threshold for _, m, _ in upd.searched)
    assert upd.ip_solved == 1000 + 6 * 1000 + 2 * 1000


def test_plan_smsu_and_tmsu(leg):
    p = plan(leg, Sensing(1), PAPER)
    assert p.measurement_times == (16,) and p.updates.times == (16,) and p.updates.assumption_holds
    p2 = plan(leg, Sensing(2, update_policy="single"), PAPER)
    assert p2.measurement_times == (16, 17) and p2.updates.times == (17,)


def test_plan_high_disturbance_moves_times_earlier(leg_high):
    p = plan(leg_high, Sensing(2, update_policy="all"), PAPER)
    assert p.schedule.times == (18, 24) and p.measurement_times == (17, 23) and p.shifted_by == 1
    assert p.reduced_cost == pytest.approx(1404.2, abs=0.1)


def test_full_state_fig4_with_tail_residual(leg):
    """Fig. 4: flat about 265-305 over steps 13-21 and a jump above 450 from step 22."""
    full = leg.with_(C=np.eye(2), R=np.zeros((2, 2)))
    ol = open_loop_plan(full)
    total = {}
    for t in range(13, 25):
        r = tail_residual(full, ol.bits, (t,), t, samples=2000, rng=np.random.default_rng(0))
        total[t] = reduced_objective(full, (t,)) + r.mean
    assert all(255 < total[t] < 320 for t in range(13, 22))
    assert all(total[t] > 450 for t in range(22, 25))


@pytest.mark.parametrize("a", [3, 4, 5])
def test_multiple_update_algorithm_terminates_with_many_measurements(leg, a):
    """Every plan ends with updates that use the measurements, never more updates than measurements."""
    p = plan(leg, Sensing(a), replace(PAPER, samples=300))
    assert 1 <= len(p.updates.times) <= a
    assert p.updates.times[-1] >= p.measurement_times[-1]
    assert set(p.updates.times) <= set(range(p.measurement_times[0], leg.N))


@pytest.mark.parametrize("max_error", [0.5, 5.0, 50.0])
def test_velocity_peak_census_is_the_enumeration(paper_model, max_error):
    """Fig. 10's census against numpy over all 2^12 sequences: count, extremes and median of the peaks."""
    model = paper_model(N=12, xd=[0.05, 0.0])
    bits = ((np.arange(2**12)[:, None] >> np.arange(12)) & 1).astype(np.int8)
    traj = np.array([nominal_trajectory(model, b) for b in bits])
    err = np.einsum("si,ij,sj->s", traj[:, -1] - model.xd, model.W, traj[:, -1] - model.xd)
    peaks = np.abs(traj[err <= max_error, :, 1]).max(axis=1)
    got = near_optimal_peaks(model, max_error)
    assert got["sequences"] == len(peaks) > 0
    assert got["min"] == pytest.approx(peaks.min(), rel=1e-12)
    assert got["max"] == pytest.approx(peaks.max(), rel=1e-12)
    assert got["median"] == pytest.approx(np.median(peaks), rel=1e-12)


@pytest.mark.parametrize(("A", "expected", "rel"), [(0.0, 0.1, 1e-9), (0.5, 0.01 / 0.75, 2e-3)])
def test_a_plant_measured_at_step_0_plans_without_a_traceback(A, expected, rel):
    """A 1-state plant whose best measurement is at step 0, before any input (issue 30, item 5:
    ``prefix_columns`` had no inputs to stack). x+ = A x + u + w, u in {0, 1}, x_d = 0.7,
    Q = 0.01: with A = 0 the final state is u(N-1) + w, so the cost is (1 - 0.7)^2 + Q = 0.1
    whatever is measured; with A = 0.5 the disturbances leave Q / (1 - A^2) = 0.01333 (the
    inputs reach 0.7 closely)."""
    from onoff_cosim.controller.closed_loop import prefix_columns
    from onoff_cosim.controller.model import DesignModel
    from onoff_cosim.controller.planning import check_plan

    model = DesignModel(
        A=[[A]], B=[[1.0]], C=[[1.0]], Q=0.01, R=0.01, P0=[[0.1]], N=10, xd=[0.7], W=[[1.0]], levels=(0.0, 1.0)
    )
    cols, free = prefix_columns(model, 0)
    assert cols.shape == (0, 1) and free.tolist() == model.x0.tolist()
    for a in (1, 2):
        settings, sensing = PlanningSettings(samples=300), Sensing(a)
        p = plan(model, sensing, settings)
        assert p.measurement_times[0] == 0
        check_plan(p, model, sensing, settings)
        assert p.predicted_cost == pytest.approx(expected, rel=rel)
