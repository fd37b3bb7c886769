"""The brute force's shared-prefix closed loops: the very numbers of one closed loop per schedule."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from onoff_cosim.controller.model import ModelError
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import closed_loop, closed_loop_grid
from onoff_cosim.controller.openloop import open_loop_plan


def test_each_schedule_of_a_grid_costs_bit_for_bit_what_its_own_closed_loop_costs(leg):
    """Every (measurement, update) pair with one measurement (Fig. 6's grid), two measurements
    late in the horizon with an update after each (TMTU's), a measurement with no update and no
    schedule at all: each cost equal to the last bit to ``closed_loop``'s, and its IPs counted alike."""
    bits = open_loop_plan(leg).bits
    draws = draw_noise(leg, np.random.default_rng(4), 64)
    schedules = [((t,), (u,)) for t in range(leg.N) for u in range(t, leg.N)]
    schedules += [((a, b), (a, u)) for a, b in combinations(range(17, leg.N), 2) for u in range(b, leg.N)]
    schedules += [((9,), ()), ((), ())]
    got = {s: (cost, ip) for s, cost, ip in closed_loop_grid(leg, bits, schedules, draws)}
    assert list(got) != schedules and sorted(got) == sorted(schedules)  # the tree's order, every schedule once
    for times, ups in schedules:
        ref = closed_loop(leg, bits, times, ups, draws)
        cost, ip = got[(times, ups)]
        np.testing.assert_array_equal(cost, ref.cost, err_msg=f"{times} {ups}")
        assert ip == ref.ip_solved == 64 * len(ups)


def test_a_grid_refuses_an_update_before_its_last_measurement(leg):
    draws = draw_noise(leg, np.random.default_rng(0), 4)
    with pytest.raises(ModelError, match="comes before the last measurement"):
        list(closed_loop_grid(leg, open_loop_plan(leg).bits, [((16,), (15,))], draws))
