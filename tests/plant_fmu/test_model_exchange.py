"""The built-in leg through model exchange (CVode, tests against its exact co-simulation
build): held inputs, events for the command, the tolerance honoured, snapshots."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.plant_fmu import (
    CoSimulationFMU,
    FMUError,
    FMUStepError,
    ModelExchangeFMU,
    ensure_built,
    inspect_fmu,
    open_fmu,
)


def _drive(fmu, periods=25, h=1e-5):
    """A run's worth of inputs: the command every third period, a disturbance stepping
    at every fine step. Returns the state after every fine step."""
    fmu.start({"theta0": 0.01, "omega0": -3.0})
    read = fmu.getter(["theta", "omega"])
    rows = []
    for k in range(periods):
        fmu.set("u", k % 3 == 0)
        for j in range(10):
            fmu.set("w", 0.5 * k + 0.1 * j)
            fmu.do_step((10 * k + j) * h, h)
            rows.append(read())
    return np.array(rows)


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def leg_fmu(request, _fmu_cache):
    """The built-in leg in both FMI versions, each with both interfaces."""
    from onoff_cosim.plant_fmu import builtin_fmu

    return builtin_fmu("PiezoLeg", fmi_version=request.param)


@pytest.fixture(scope="module")
def exact(leg_fmu):
    """The co-simulation build: the exact zero-order-hold solution (matrix exponential)."""
    with CoSimulationFMU(leg_fmu) as fmu:
        return _drive(fmu), fmu.get("switches"), fmu.get("E_act")


def _error(rows, exact_rows):
    """Largest deviation over the run, relative to each state's largest magnitude."""
    return np.max(np.abs(rows - exact_rows) / np.abs(exact_rows).max(axis=0))


def test_model_exchange_agrees_with_co_simulation_to_1e_6(leg_fmu, exact):
    assert inspect_fmu(leg_fmu).default_tolerance == 1e-10  # the model's own default experiment
    with open_fmu(leg_fmu, interface="model-exchange") as fmu:
        assert isinstance(fmu, ModelExchangeFMU) and fmu.tolerance == 1e-10
        rows = _drive(fmu)
        # the command's transitions are counted at the events that set it, as CS counts them per step
        assert (fmu.get("switches"), fmu.get("E_act")) == exact[1:] == (9.0, pytest.approx(1.8e-6))
    assert _error(rows, exact[0]) < 1e-6


def test_the_tolerance_is_what_cvode_gets(leg_fmu, exact):
    errors = []
    for tol in (1e-5, 1e-7, 1e-9):
        with ModelExchangeFMU(leg_fmu, tolerance=tol) as fmu:
            errors.append(_error(_drive(fmu), exact[0]))
    # tighter tolerances, smaller errors, each well within its tolerance's reach
    assert errors[0] > 10 * errors[1] > 100 * errors[2] and errors[0] < 1e-2


def test_snapshots_restore_the_integration(leg_fmu):
    with ModelExchangeFMU(leg_fmu) as fmu:
        fmu.start()
        fmu.set("u", True)
        for j in range(5):
            fmu.do_step(j * 1e-5, 1e-5)
        snap = fmu.get_state()
        read = fmu.getter(["theta", "omega"])
        snap_values = read()
        fmu.do_step(5e-5, 1e-4)
        after = read()
        fmu.set_state(snap)
        fmu.do_step(5e-5, 1e-4)  # CVode restarts at the snapshot, so equal to its tolerance, not bit for bit
        assert read() == pytest.approx(after, rel=1e-7)
        assert read() != pytest.approx(snap_values, rel=1e-3)
        fmu.free_state(snap)


def test_stepping_from_the_wrong_time_is_an_error(leg_fmu):
    with ModelExchangeFMU(leg_fmu) as fmu:
        fmu.start()
        with pytest.raises(FMUStepError, match="step from t = 0.001 s, but the integration is at 0.0 s"):
            fmu.do_step(1e-3, 1e-5)


def test_an_fmu_without_the_interface_is_refused(_fmu_cache):
    typed = ensure_built(Path(__file__).resolve().parents[1] / "fmus" / "Typed")  # co-simulation only
    with pytest.raises(FMUError, match="has no model-exchange interface \\(it has co-simulation\\)"):
        ModelExchangeFMU(typed)
