"""The reduced objective against Table I (through docs/paper-readings.md) and against its own derivation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from onoff_cosim.controller.kalman import IntermittentKalmanFilter, covariance_history
from onoff_cosim.controller.model import DesignModel, ModelError
from onoff_cosim.controller.objective import (
    full_state_objective,
    reduced_objective,
    reduced_objective_batch,
    schedule_measurements,
    shift_earlier,
)


def test_no_measurement_matches_table_I(leg):
    # docs/paper-readings.md: 694.7; Table I prints 695.4 including the paper's nominal error of ~0.7.
    assert reduced_objective(leg, ()) == pytest.approx(694.7, abs=0.05)
    assert reduced_objective(leg, ()) == pytest.approx(695.4, rel=5e-3)


def test_single_measurement_best_at_16(leg):
    res = schedule_measurements(leg, 1)
    assert res.times == (16,)
    assert res.reduced_cost == pytest.approx(406.0, abs=0.05)
    assert res.reduced_cost == pytest.approx(405.4, rel=5e-3)  # Table I, SMSU


def test_two_measurements_best_at_16_17(leg):
    res = schedule_measurements(leg, 2)
    assert res.times == (16, 17) and res.evaluated == 300
    assert res.reduced_cost == pytest.approx(351.0, abs=0.05)
    assert res.reduced_cost == pytest.approx(349.5, rel=5e-3)  # Table I, TMSU


def test_high_disturbance_pair_and_the_shift_rule(leg_high):
    res = schedule_measurements(leg_high, 2)
    assert res.times == (18, 24)
    assert res.reduced_cost == pytest.approx(1280.0, abs=0.5)
    moved = shift_earlier(res.times, leg_high.N)
    assert moved == (17, 23)
    assert reduced_objective(leg_high, moved) == pytest.approx(1404.2, abs=0.1)
    assert reduced_objective(leg_high, moved) == pytest.approx(1400.0, rel=5e-3)  # Table I


def test_shift_rule_with_delay_and_no_room():
    assert shift_earlier((10, 20), 25, delay=3) == (10 - 0, 20)  # 20 + 3 + 2 = 25 fits
    assert shift_earlier((10, 22), 25, delay=3) == (8, 20)
    with pytest.raises(ModelError, match="cannot be moved earlier"):
        shift_earlier((0, 24), 25)


def test_eq16_equals_the_filter_final_covariance(leg):
    """Eq. (16)'s closed-form sum and the recursion (20)-(21) are the same number."""
    for times in [(), (3,), (16,), (16, 17), (0, 12, 24), (5, 6, 7, 8)]:
        hist = covariance_history(leg, times)
        assert reduced_objective(leg, times) == pytest.approx(np.trace(leg.W @ hist.final), rel=1e-10)


def test_batch_objective_matches_scalar(leg, rng):
    masks = rng.random((40, leg.N)) < 0.15
    batch = reduced_objective_batch(leg, masks)
    single = [reduced_objective(leg, np.flatnonzero(m)) for m in masks]
    assert_allclose(batch, single, rtol=1e-10)


def test_full_state_eq22_is_the_reduced_objective_with_C_I_R_0(leg):
    full = leg.with_(C=np.eye(2), R=np.zeros((2, 2)))
    for t in (0, 8, 16, 24):
        assert full_state_objective(full, t) == pytest.approx(reduced_objective(full, (t,)), rel=1e-9)
    # eq. (22) decreases towards N - 1: measuring last is best if tails could act
    vals = [full_state_objective(full, t) for t in range(25)]
    assert np.all(np.diff(vals) < 0)


def _random_model(seed: int, n: int, N: int) -> DesignModel:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A /= 1.05 * np.abs(np.linalg.eigvals(A)).max()
    P0 = rng.normal(size=(n, n))
    return DesignModel(
        A=A,
        B=rng.normal(size=(n, 1)),
        C=rng.normal(size=(1, n)),
        Q=rng.uniform(0.1, 2),
        R=rng.uniform(0.01, 1),
        P0=P0 @ P0.T,
        N=N,
        xd=rng.normal(size=n),
        W=np.eye(n),
        levels=(0.0, 1.0),
    )


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), N=st.integers(4, 14), a=st.integers(1, 4))
def test_branch_and_bound_equals_exhaustive(seed, n, N, a):
    model = _random_model(seed, n, N)
    a = min(a, N)
    ex = schedule_measurements(model, a, method="exhaustive")
    bb = schedule_measurements(model, a, method="branch_and_bound")
    assert bb.reduced_cost == pytest.approx(ex.reduced_cost, rel=1e-9)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), extra=st.integers(0, 9))
def test_an_extra_measurement_never_hurts(seed, extra):
    model = _random_model(seed, 2, 10)
    base = (2, 6)
    assert reduced_objective(model, tuple(sorted(set(base) | {extra}))) <= reduced_objective(model, base) * (1 + 1e-12)


def test_online_filter_tracks_the_offline_covariances(leg):
    kf = IntermittentKalmanFilter(leg)
    hist = covariance_history(leg, (4, 16))
    for k in range(leg.N):
        assert_allclose(kf.P, hist.prior[k], rtol=1e-12)
        if k in (4, 16):
            kf.correct([0.01])
            assert_allclose(kf.P, hist.posterior[k], rtol=1e-12)
        kf.predict(20.0)
    assert_allclose(kf.P, hist.final, rtol=1e-12)


def test_schedule_errors(leg):
    with pytest.raises(ModelError, match="measurements: 30 measurements do not fit"):
        schedule_measurements(leg, 30)
    with pytest.raises(ModelError, match="method: must be"):
        schedule_measurements(leg, 1, method="greedy")
    with pytest.raises(ModelError, match="only 2 allowed steps"):
        schedule_measurements(leg, 3, allowed=(1, 2))


def test_power_actuation_counts_on_time_and_capacitive_counts_charges():
    """A motor draws its power while ON; the paper's piezo is charged at each switch-on."""
    from onoff_cosim.controller.switching import Actuation

    bits = [0, 1, 1, 0, 1, 0]
    motor = Actuation("power", power=24.0, levels=(0.0, 12.0), Ts=0.01)
    assert motor.energy(bits) == pytest.approx(3 * 24.0 * 0.01, rel=1e-15)
    piezo = Actuation("capacitive", C_act=1e-9, levels=(0.0, 20.0))
    assert piezo.energy(bits) == pytest.approx(2 * 0.5 * 1e-9 * 20.0**2, rel=1e-15)
    with pytest.raises(ModelError, match="actuator_power"):
        Actuation("power", power=0.0)


@pytest.mark.parametrize("weight", [0.0, 3e6, 1e7, 1e8])
def test_eq23_with_a_power_actuator_is_the_enumerated_optimum(paper_model, weight):
    """Eq. (23) with the ON-time energy of a power-drawing actuator: the search's sequence is
    the least of J + weight * P Ts * (ON periods) over all 2^12 sequences."""
    import itertools

    from onoff_cosim.controller.openloop import open_loop_from_bits, open_loop_plan
    from onoff_cosim.controller.switching import Actuation

    model = paper_model(N=12)
    act = Actuation("power", power=0.05, levels=model.levels, Ts=model.Ts)
    plan = open_loop_plan(model, energy_weight=weight, actuation=act, gap=0.0)
    every = [
        open_loop_from_bits(model, np.array(b), energy_weight=weight, actuation=act).objective
        for b in itertools.product((0, 1), repeat=model.N)
    ]
    assert plan.objective == pytest.approx(min(every), rel=1e-9, abs=1e-12)
    if weight >= 1e7:  # 50 and 500 per ON period of 5 uJ: the weight buys less ON-time
        assert plan.bits.sum() < open_loop_plan(model, actuation=act).bits.sum()
