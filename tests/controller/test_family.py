"""Planning never ends in a traceback (issue 30): generated plants and the corner cases, each a plan."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.family import plant_family, scenario_text
from onoff_cosim.controller.planning import plan
from onoff_cosim.orchestrator.config.scenario import load_scenario


def _planned(tmp_path, name: str, tables: dict):
    path = tmp_path / f"{name}.toml"
    path.write_text(scenario_text(tables))
    sc = load_scenario(path)
    return sc.model, plan(sc.model, sc.sensing, sc.planning)


def _bounded(p) -> None:
    """What every plan's numbers must satisfy: J <= predicted cost (the residual is >= 0, eq. 18),
    and the floor, a bound of every causal policy, no higher than the predicted cost within 3 se."""
    assert np.isfinite(p.predicted_cost) and p.predicted_cost >= p.reduced_cost - 1e-12
    assert p.floor.value <= p.predicted_cost + 3 * p.predicted_cost_stderr + 1e-12


@pytest.mark.parametrize("index", [4, pytest.param(0, marks=pytest.mark.slow), pytest.param(8, marks=pytest.mark.slow)])
def test_generated_members_plan(tmp_path, index):
    name, tables = plant_family(7, 9, horizons=(12, 14))[index]
    _, p = _planned(tmp_path, name, tables)
    _bounded(p)


@pytest.mark.slow
@pytest.mark.parametrize("index", range(12))
def test_more_generated_members_plan(tmp_path, index):
    name, tables = plant_family(1, 12, horizons=(20, 30))[index]
    _, p = _planned(tmp_path, name, tables)
    _bounded(p)


def _tables(A, B, *, xd, W, measurements=2, N=14, P0=None) -> dict:
    n = len(A)
    names = [f"x{i + 1}" for i in range(n)]
    return {
        "model": {"Ts": 0.01, "A": A, "B": B, "C": [[1.0] + [0.0] * (n - 1)]},
        "input": {"levels": [0.0, 1.0]},
        "noise": {"Q": 0.01, "R": 1e-4, "P0": P0 or np.diag([0.01] * n).tolist()},
        "task": {"N": N, "xd": xd, "W": W},
        "sensing": {"measurements": measurements},
        "planning": {"objective": "closed-loop"},
        "plant.map": {"state": names, "initial_state": [f"{s}0" for s in names], "measured": names[:1]},
    }


@pytest.mark.slow
def test_useless_inputs_plan_at_the_cost_no_policy_changes(tmp_path):
    """B = 0 (and so no disturbance either, Bw = B): x(N) = A^N x(0) whatever the inputs, so
    every policy expects ||A^N x0 - x_d||_W^2 + trace(W A^N P0 A^N'), x0 = 0 here."""
    A, W = [[1.0, 0.01], [0.0, 0.9]], [[1.0, 0.0], [0.0, 0.01]]
    model, p = _planned(tmp_path, "b0", _tables(A, [0.0, 0.0], xd=[0.5, 0.0], W=W))
    AN = np.linalg.matrix_power(np.array(A), model.N)
    exact = float(model.xd @ model.W @ model.xd + np.trace(model.W @ AN @ model.P0 @ AN.T))
    assert abs(p.predicted_cost - exact) <= 4 * p.predicted_cost_stderr + 1e-9 * exact
    _bounded(p)


@pytest.mark.slow
def test_an_unreachable_target_and_a_one_state_plant_plan(tmp_path):
    far = _tables([[1.0, 0.01], [0.0, 0.9]], [1e-4, 0.01], xd=[50.0, 0.0], W=[[1.0, 0.0], [0.0, 0.01]])
    _, p = _planned(tmp_path, "far", far)
    _bounded(p)
    assert p.predicted_cost > 0.9 * 50.0**2  # the inputs move x1 by less than 0.01 over the horizon
    one = _tables([[0.5]], [1.0], xd=[0.5], W=[[1.0]], measurements=2)
    _, p = _planned(tmp_path, "one", one)
    _bounded(p)
