"""The affine design model x(k+1) = A x + B u + d (issue 18): an operating point is a change of
coordinates. With d = (I - A) x*, z = x - x* obeys eq. (1) itself, so every step of the method on
the affine model must give what it gives on the linear model in z: the same bits, times and updates,
the same costs, and states shifted by x*."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.closed_loop import residual_floor
from onoff_cosim.controller.lut import build_lookup_table
from onoff_cosim.controller.model import ModelError
from onoff_cosim.controller.noise import NoiseDraws, draw_noise
from onoff_cosim.controller.online import closed_loop
from onoff_cosim.controller.openloop import nominal_trajectory, open_loop_plan
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.controller.tails import solve_tail

X_STAR = np.array([-0.03, 0.4])  # an operating point, in the leg's state units


@pytest.fixture(scope="module")
def pair(paper_model):
    """(affine model, the same plant in z = x - x*): x0 and x_d move with the coordinates."""
    linear = paper_model(N=18, x0=[0.002, -0.01])
    offset = (np.eye(2) - linear.A) @ X_STAR
    affine = linear.with_(offset=offset, x0=linear.x0 + X_STAR, xd=linear.xd + X_STAR)
    return affine, linear


def test_offset_shifts_the_free_response_and_nothing_else(pair):
    affine, linear = pair
    bits = open_loop_plan(linear).bits
    np.testing.assert_allclose(nominal_trajectory(affine, bits), nominal_trajectory(linear, bits) + X_STAR, atol=1e-12)
    np.testing.assert_allclose(affine.free_response(X_STAR, 3), linear.free_response(np.zeros(2), 3) + X_STAR)
    assert np.array_equal(open_loop_plan(affine).bits, bits)
    weighted = {m: open_loop_plan(m, energy_weight=2e6, C_act=1e-9) for m in pair}  # eq. (23)
    assert np.array_equal(weighted[affine].bits, weighted[linear].bits)
    assert weighted[affine].objective == pytest.approx(weighted[linear].objective, rel=1e-9)


@pytest.mark.parametrize("objective", ["paper", "closed-loop"])
def test_every_planning_step_is_the_linear_one_in_shifted_coordinates(pair, objective):
    affine, linear = pair
    sensing, settings = Sensing(2), PlanningSettings(objective=objective, samples=400)
    pa, pl = plan(affine, sensing, settings), plan(linear, sensing, settings)
    assert np.array_equal(pa.open_loop.bits, pl.open_loop.bits)
    assert pa.measurement_times == pl.measurement_times and pa.updates.times == pl.updates.times
    assert pa.reduced_cost == pytest.approx(pl.reduced_cost, rel=1e-12)
    assert pa.predicted_cost == pytest.approx(pl.predicted_cost, rel=1e-9)
    assert residual_floor(affine, pa.measurement_times) == pytest.approx(residual_floor(linear, pl.measurement_times))


def test_tails_closed_loop_and_lookup_table_follow_the_shift(pair):
    affine, linear = pair
    bits = open_loop_plan(linear).bits
    z = np.array([0.01, -0.2])
    ta, tl = solve_tail(affine, z + X_STAR, 8), solve_tail(linear, z, 8)
    assert np.array_equal(ta.bits, tl.bits) and ta.cost == pytest.approx(tl.cost, rel=1e-10, abs=1e-15)
    d = draw_noise(linear, np.random.default_rng(4), 300)
    shifted = NoiseDraws(x0=d.x0 + X_STAR, w=d.w, v=d.v)  # y = C x = C z + C x*: the same noise
    ra, rl = closed_loop(affine, bits, (12,), (12,), shifted), closed_loop(linear, bits, (12,), (12,), d)
    np.testing.assert_allclose(ra.cost, rl.cost, rtol=1e-9, atol=1e-14)
    la = build_lookup_table(affine, bits, 12, 13, samples=200)
    ll = build_lookup_table(linear, bits, 12, 13, samples=200)
    y = (linear.C @ X_STAR)[0]
    np.testing.assert_allclose(la.breakpoints, ll.breakpoints + y, rtol=1e-9, atol=1e-12)
    assert la.fingerprint != ll.fingerprint


def test_offset_of_the_wrong_size_is_refused(paper_model):
    with pytest.raises(ModelError, match="offset: must have 2 entries"):
        paper_model(offset=[1.0, 2.0, 3.0])
