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
    from onoff_cosim.plant_fmu import builtin_fmu

    return builtin_fmu("PiezoLeg")


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def paper_model(**changes):
    """The Section V leg joint with the readings of shared/DESIGN.md (case SMSU)."""
    from onoff_cosim.controller.model import DesignModel

    base = dict(
        A=PAPER_A,
        B=PAPER_B,
        C=[[1.0, 0.0]],
        Q=10.0,
        R=1e-4,
        P0=np.diag([1e-4, 100.0]),
        N=25,
        xd=[0.1, 0.0],
        W=np.diag([5.3e4, 1.0]),
        levels=(0.0, 20.0),
        Ts=PAPER_TS,
    )
    base.update(changes)
    return DesignModel(**base)


@pytest.fixture(scope="session")
def leg():
    return paper_model()


@pytest.fixture(scope="session")
def leg_high():
    return paper_model(Q=50.0)
