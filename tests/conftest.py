"""Shared fixtures: the built-in FMU built once per session into a temporary cache."""

from __future__ import annotations

import numpy as np
import pytest

#: The paper's discrete model (Section V; shared/DESIGN.md).
PAPER_A = np.array([[0.984, 9.795e-5], [-270.343, 0.955]])
PAPER_B = np.array([[1.273e-4], [2.527]])
PAPER_TS = 1e-4


@pytest.fixture(scope="session", autouse=True)
def _fmu_cache(tmp_path_factory):
    """Build FMUs into a fresh cache, so the tests exercise the build itself."""
    mp = pytest.MonkeyPatch()
    mp.setenv("ONOFF_COSIM_CACHE", str(tmp_path_factory.mktemp("fmu-cache")))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def piezoleg_fmu(_fmu_cache):
    from plant_fmu import builtin_fmu

    return builtin_fmu("PiezoLeg")


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
