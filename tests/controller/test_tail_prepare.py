"""TailSolver.prepare leaves nothing for a run's first timed solve to compile or load."""

from __future__ import annotations

import numpy as np

from onoff_cosim.controller import _tail_exact
from onoff_cosim.controller.tails import tail_solver


def test_prepare_loads_the_specialisation_a_run_solves_with(leg):
    """A run's estimates are writable arrays; numba keys a specialisation on that flag, so a
    prepare from the read-only x0 left the first timed solve of a run loading another one
    (26 ms in a recording where the solve itself takes 12 us). The solve after prepare must
    reuse a signature prepare made, and give the tail that enumeration gives."""
    solver = tail_solver(leg)
    Tu = leg.N - 8
    solver.prepare(Tu)
    before = len(_tail_exact._solve_bits.signatures)
    xhat = np.array(leg.x0, dtype=float) + 1e-4  # writable, as the filter's estimate
    result = solver.solve(xhat, Tu)
    assert len(_tail_exact._solve_bits.signatures) == before
    G = solver.columns(Tu)
    r = solver.target(xhat, Tu)
    codes = np.arange(2**8)
    bits = (codes[:, None] >> np.arange(8)) & 1
    best = np.min(np.sum((bits @ G - r) ** 2, axis=1))
    assert abs(result.cost - best) <= 1e-9 * max(1.0, best)
