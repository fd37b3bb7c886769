"""The controller for the robot in C (issue 21): the exact tail solver, compiled with the
export's flags, against the Python solver and against enumeration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from onoff_cosim.controller.tails import tail_solver
from onoff_cosim.orchestrator.export.tails import CTailSolver, build_tail_library


@pytest.fixture(scope="module", params=[12, 20], ids=["device-table", "host-table"])
def library(request, tmp_path_factory):
    """Compiled with -std=c99 -Wall -Wextra -Werror -pedantic -O2, a table of 12 inputs (a
    device's) or 20 (numba's: 2^20 codes, which a 16-bit code would have wrapped)."""
    return build_tail_library(tmp_path_factory.mktemp("ctail"), request.param), request.param


@pytest.mark.parametrize("n_inputs", [9, 16, 25])
def test_the_c_tail_is_the_python_exact_tail(library, paper_model, n_inputs):
    """On 200 estimates spread over the leg's reachable range, the C tail from N - n equals
    the Python exact solver's: the same cost to 1e-12 relative and the same bits."""
    model = paper_model()
    Tu = model.N - n_inputs
    c, py = CTailSolver(*library[:1], model, library[1]), tail_solver(model)
    rng = np.random.default_rng(n_inputs)
    xs = model.x0 + rng.normal(size=(200, 2)) * np.sqrt(np.diag(model.P0)) * 3
    for x in xs:
        bits, cost, _ = c.solve(x, Tu)
        want = py.solve(x, Tu)
        assert cost == pytest.approx(want.cost, rel=1e-12, abs=1e-12)
        np.testing.assert_array_equal(bits, want.bits)


def test_the_c_tail_is_the_enumerated_optimum(library, paper_model):
    """Short tails of a random two-state model against all 2^12 sequences."""
    model = paper_model(N=12)
    c, solver = CTailSolver(*library[:1], model, library[1]), tail_solver(model)
    every = np.array(list(itertools.product((0, 1), repeat=12)), dtype=float)
    G = solver.columns(0)
    rng = np.random.default_rng(1)
    for x in model.x0 + rng.normal(size=(50, 2)) * [0.05, 50.0]:
        r = solver.target(x, 0)
        costs = np.sum((every @ G - r) ** 2, axis=1)
        bits, cost, _ = c.solve(x, 0)
        assert cost == pytest.approx(costs.min(), rel=1e-12, abs=1e-12)
        np.testing.assert_array_equal(bits, every[int(np.argmin(costs))])
