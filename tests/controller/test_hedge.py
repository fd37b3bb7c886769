"""Hedged updates (issue 30, item 2): the early tails aim at a shifted target, against an
independent Monte Carlo of plant, filter and enumerated tails written here from eqs. (1)-(7)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from onoff_cosim.controller.hedge import PolicyScore, search_hedged
from onoff_cosim.controller.model import DesignModel, ModelError
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.online import closed_loop
from onoff_cosim.controller.openloop import open_loop_plan

# The bench's DC motor (bench/scenarios/dc-motor.toml) over 20 steps, to 0.5 rad: it can
# coast but not brake, so an early tail aimed at x_d overshoots where the later one cannot help.
A = np.array([[1.0, 0.00990066334662235], [0.0, 0.9801986733067553]])
B = np.array([[0.00019867330675530224], [0.0396026533864894]])


@pytest.fixture(scope="module")
def motor():
    W = [[100.0, 0.0], [0.0, 0.01]]
    return DesignModel(
        A=A, B=B, C=[[1.0, 0.0]], Q=1.0, R=1e-4, P0=[[1e-4, 0.0], [0.0, 0.25]], N=20, xd=[0.5, 0.0], W=W,
        levels=(0.0, 12.0), Ts=0.01,
    )  # fmt: skip


def _independent_costs(model, bits, times, aims, samples: int, seed: int) -> np.ndarray:
    """||x(N) - x_d||_W^2 of S runs: the plant x+ = A x + B u + B w, y = C x + v, the Kalman
    filter (eqs. 3-5) and at each measurement the tail u(k..N-1) of least ||xhat(N) - x_d -
    aim||_W^2 over all 2^(N-k) binary tails (eq. 7), enumerated."""
    rng = np.random.default_rng(seed)
    N, n, u_on = model.N, 2, model.levels[1]
    W, C, R, Q = np.asarray(model.W), model.C, model.R, model.Q
    x = model.x0 + rng.standard_normal((samples, n)) @ np.linalg.cholesky(model.P0).T
    w = rng.standard_normal((samples, N)) * np.sqrt(Q[0, 0])
    v = rng.standard_normal((samples, N)) * np.sqrt(R[0, 0])
    xhat, P = np.broadcast_to(model.x0, (samples, n)).copy(), model.P0.copy()
    u = np.broadcast_to(np.asarray(bits) * u_on, (samples, N)).astype(float).copy()
    for k in range(N):
        if k in times:
            K = P @ C.T / (C @ P @ C.T + R)[0, 0]
            xhat = xhat + (x @ C.T + v[:, k : k + 1] - xhat @ C.T) @ K.T
            P = (np.eye(n) - K @ C) @ P
            m = N - k
            tails = np.array(list(itertools.product((0.0, u_on), repeat=m)))
            effect = sum(np.outer(tails[:, i], np.linalg.matrix_power(A, N - 1 - k - i) @ B[:, 0]) for i in range(m))
            goal = model.xd + np.asarray(aims[times.index(k)])
            free = xhat @ np.linalg.matrix_power(A, m).T
            L = np.linalg.cholesky(W).T
            E, a = effect @ L.T, (free - goal) @ L.T  # ||a + E_b||^2 = |a|^2 + 2 a.E_b + |E_b|^2
            u[:, k:] = tails[np.argmin(2.0 * a @ E.T + np.sum(E * E, axis=1), axis=1)]
        x = x @ A.T + (u[:, k : k + 1] + w[:, k : k + 1]) @ B.T
        xhat = xhat @ A.T + u[:, k : k + 1] @ B.T
        P = A @ P @ A.T + B @ Q @ B.T
    e = x - model.xd
    return np.einsum("si,ij,sj->s", e, W, e)


def test_the_hedged_policy_costs_what_an_independent_closed_loop_finds(motor):
    """The search moves the second measurement and aims the first update short of x_d; its
    policy's cost by :class:`PolicyScore` (the closed loop's law in the innovations) and by
    the real closed loop (:func:`.online.closed_loop`) is what plant, filter and enumerated
    tails give here (2000 draws each, 3.5 standard errors), and it beats the same times with
    every update aimed at x_d by more than 5 standard errors of the paired difference."""
    bits = open_loop_plan(motor).bits
    h = search_hedged(motor, bits, (5, 6), samples=400, seed=1)
    assert h.updates == h.times and h.times[0] < h.times[1] - 2
    assert h.aims[0, 0] < -0.01 and not h.aims[-1].any()  # short of the target, the last at x_d
    hedged = _independent_costs(motor, bits, h.times, list(h.aims), 2000, seed=11)
    plain = _independent_costs(motor, bits, h.times, [np.zeros(2)] * 2, 2000, seed=11)
    want, want_se = hedged.mean(), hedged.std(ddof=1) / np.sqrt(len(hedged))
    score, score_se = PolicyScore(motor, bits, samples=2000, seed=5)(h.times, h.aims)
    assert abs(score - want) < 3.5 * np.hypot(want_se, score_se), (score, want)
    res = closed_loop(motor, bits, h.times, h.updates, draw_noise(motor, np.random.default_rng(7), 2000), aims=h.aims)
    loop = reduced_objective(motor, h.times) + res.tail_residual[h.updates[-1]]
    assert abs(loop.mean() - want) < 3.5 * np.hypot(want_se, loop.std(ddof=1) / np.sqrt(2000))
    gain = plain - hedged
    assert gain.mean() > 5 * gain.std(ddof=1) / np.sqrt(len(gain)), gain.mean()


def test_a_plan_at_given_times_predicts_what_an_independent_closed_loop_of_its_policy_costs(motor):
    """[sensing] times = (5, 11), closed-loop objective, auto policy: the plan hedges its first
    update (the multiple-update algorithm's unshifted updates lose), passes check_plan, and
    its predicted cost is what plant, filter and enumerated tails give for its policy (its
    nominal sequence, times and aims; 3000 draws, 3.5 standard errors)."""
    from onoff_cosim.controller.planning import PlanningSettings, Sensing, check_plan, plan

    sensing, settings = Sensing(2, times=(5, 11)), PlanningSettings(samples=500)
    p = plan(motor, sensing, settings)
    check_plan(p, motor, sensing, settings)
    assert p.measurement_times == p.updates.times == (5, 11) and p.aims is not None and p.aims[0, 0] < 0
    costs = _independent_costs(motor, p.open_loop.bits, (5, 11), list(p.aims), 3000, seed=21)
    se = np.hypot(costs.std(ddof=1) / np.sqrt(len(costs)), p.predicted_cost_stderr)
    assert abs(p.predicted_cost - costs.mean()) < 3.5 * se, (p.predicted_cost, costs.mean())


def test_online_controller_checks_the_aims(motor):
    from onoff_cosim.controller.online import OnlineController

    bits = open_loop_plan(motor).bits
    with pytest.raises(ModelError, match="aims"):
        OnlineController(motor, bits, (5, 11), (5, 11), aims=np.zeros((1, 2)))
    with pytest.raises(ModelError, match="aims"):
        OnlineController(motor, bits, (5, 11), (5, 11), aims=[[np.nan, 0.0], [0.0, 0.0]])


def test_check_plan_refuses_aims_that_are_not_a_hedged_plans(leg_high):
    """A plan's aims: one finite shift per update, the last zero, only with hedge = true and
    the auto policy; a plan of two updates with a hedged first passes."""
    from onoff_cosim.controller.planning import PlanningSettings, Sensing, check_plan, plan

    paper = PlanningSettings(objective="paper", samples=300)
    sensing = Sensing(measurements=2, update_policy="all")
    p = plan(leg_high, sensing, paper)
    auto = Sensing(measurements=2, update_policy="auto")
    p = replace(p, policy="auto")
    good = np.array([[0.001, 0.0], [0.0, 0.0]])
    check_plan(replace(p, aims=good), leg_high, auto, paper)
    bad = [
        (good[:1], "shape"),
        (good.astype(np.float32), "float64"),
        (np.array([[np.inf, 0.0], [0.0, 0.0]]), "finite"),
        (np.array([[0.0, 0.0], [0.001, 0.0]]), "last update"),
    ]
    for aims, match in bad:
        with pytest.raises(ModelError, match=match):
            check_plan(replace(p, aims=aims), leg_high, auto, paper)
    with pytest.raises(ModelError, match="hedge = true"):
        check_plan(replace(p, aims=good), leg_high, auto, replace(paper, hedge=False))
    with pytest.raises(ModelError, match="hedge = true"):
        check_plan(replace(p, aims=good, policy="all"), leg_high, sensing, paper)


def test_a_hedged_plan_round_trips_through_a_plan_file(leg_high):
    from onoff_cosim.controller.planning import Plan, PlanningSettings, Sensing, plan
    from onoff_cosim.orchestrator.config.planfile import _decode, _encode

    p = plan(leg_high, Sensing(measurements=2, update_policy="all"), PlanningSettings(objective="paper", samples=300))
    p = replace(p, policy="auto", aims=np.array([[0.001, -2.5], [0.0, 0.0]]))
    back = _decode(Plan, _encode(p))
    assert back.aims.dtype == np.float64
    np.testing.assert_array_equal(back.aims, p.aims)


@pytest.mark.slow
def test_the_dc_motor_plan_is_hedged_and_the_closed_loop_confirms_its_cost(tmp_path, capsys):
    """bench/scenarios/dc-motor.toml (issue 30): the plan updates at each measurement, the
    first aimed short of x_d; its predicted cost is at most 0.22 (independently: 0.1966 +-
    0.0011 measuring at (10, 28), 0.05 rad short) and montecarlo --plant discrete on 4000
    fresh draws finds it within 3 standard errors; schedule says what each update aims at."""
    import json
    from pathlib import Path

    from onoff_cosim.orchestrator.cli.main import main

    motor = str(Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "dc-motor.toml")
    assert main(["schedule", motor, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    predicted, se = out["predicted_cost"], out["predicted_cost_stderr"]
    assert predicted <= 0.22
    aims = out["updates"]["aims"]
    assert [a["step"] for a in aims] == out["updates"]["times"] and len(aims) == 2
    assert aims[0]["target"][0] < 1.5 - 0.01 and aims[1]["target"] == [1.5, 0.0] and not any(aims[1]["shift"])
    argv = ["montecarlo", motor, "--plant", "discrete", "--samples", "4000", "--seed", "3", "--json", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "mc")]) == 0
    mc = json.loads(capsys.readouterr().out)
    assert abs(mc["mean_cost"] - predicted) < 3 * np.hypot(mc["stderr"], se), (mc["mean_cost"], predicted)
