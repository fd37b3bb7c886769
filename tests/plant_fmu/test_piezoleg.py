"""The built-in PiezoLeg FMU against the paper's discrete model and the FMI rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from onoff_cosim.plant_fmu import CoSimulationFMU, FMUStepError, inspect_fmu


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def leg_fmu(request, _fmu_cache):
    """The built-in FMU in both FMI versions, built from the same sources."""
    from onoff_cosim.plant_fmu import builtin_fmu

    return builtin_fmu("PiezoLeg", fmi_version=request.param)


@pytest.fixture
def plant(leg_fmu):
    fmu = CoSimulationFMU(leg_fmu)
    yield fmu
    fmu.close()


def test_validates_with_fmpy(leg_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(leg_fmu)) == []
    assert inspect_fmu(leg_fmu).fmi_version in ("2.0", "3.0")


def test_variables_units_and_experiment(leg_fmu):
    info = inspect_fmu(leg_fmu)
    assert info.co_simulation and info.model_exchange  # both interfaces, from the same sources
    real, integer = ("Real", "Integer") if info.fmi_version == "2.0" else ("Float64", "Int32")
    expect = {
        "u": ("input", "Boolean", None),
        "w": ("input", real, "V"),
        "theta": ("output", real, "rad"),
        "omega": ("output", real, "rad/s"),
        "V": ("output", real, "V"),
        "switches": ("output", integer, None),
        "E_act": ("output", real, "J"),
        "V_on": ("parameter", real, "V"),
        "C_act": ("parameter", real, "F"),
        "theta0": ("parameter", real, "rad"),
        "omega0": ("parameter", real, "rad/s"),
    }
    for name, (causality, type_, unit) in expect.items():
        var = info.variable(name)
        assert (var.causality, var.type, var.unit) == (causality, type_, unit), name
        assert var.description
    assert info.default_stop == pytest.approx(2.5e-3) and info.default_step == pytest.approx(1e-5)


def _sample(plant, x0, u, w, h, Ts):
    """One period Ts of the FMU from x0 with command u and disturbance w, in steps of h."""
    plant.start({"theta0": x0[0], "omega0": x0[1]})
    plant.set("u", u)
    plant.set("w", w)
    n = round(Ts / h)
    for j in range(n):
        plant.do_step(j * h, h)
    return np.array([plant.get("theta"), plant.get("omega")])


def test_zero_order_hold_reproduces_paper_A_B(plant, paper):
    """Sampling at Ts gives the paper's A and B to 1e-6 relative per entry."""
    A = np.column_stack([_sample(plant, e, 0, 0.0, 1e-5, paper.Ts) for e in np.eye(2)])
    B = _sample(plant, [0.0, 0.0], 0, 1.0, 1e-5, paper.Ts)  # one volt of w
    assert_allclose(A, paper.A, rtol=1e-6, atol=0)
    assert_allclose(B, paper.B[:, 0], rtol=1e-6, atol=0)


@pytest.mark.parametrize("seed", range(5))
def test_matches_discrete_model_over_25_periods(plant, paper, seed):
    rng = np.random.default_rng(seed)
    u = rng.integers(0, 2, 25)
    w = rng.normal(0.0, math.sqrt(50.0), 25)
    x = rng.normal(0.0, [0.01, 10.0])
    plant.start({"theta0": x[0], "omega0": x[1]})
    h = 1e-5
    fmu_traj, model_traj = [], []
    for k in range(25):
        plant.set("u", bool(u[k]))
        plant.set("w", w[k])
        for j in range(10):
            plant.do_step((10 * k + j) * h, h)
        x = paper.A @ x + paper.B[:, 0] * (20.0 * u[k] + w[k])
        fmu_traj.append([plant.get("theta"), plant.get("omega")])
        model_traj.append(x)
    fmu_traj, model_traj = np.array(fmu_traj), np.array(model_traj)
    scale = np.abs(model_traj).max(axis=0)
    assert np.all(np.abs(fmu_traj - model_traj) <= 1e-6 * scale)


@pytest.mark.parametrize("h", [1e-7, 1e-6, 1e-5, 1e-4, 1e-3])
@pytest.mark.parametrize("k", [2, 7, 10])
def test_step_splitting_invariance(leg_fmu, h, k):
    """One step of h and k steps of h/k agree to 1e-12 relative."""
    results = []
    for n_steps in (1, k):
        with CoSimulationFMU(leg_fmu) as plant:
            plant.start({"theta0": 0.013, "omega0": -7.0})
            plant.set("u", True)
            plant.set("w", 1.7)
            for j in range(n_steps):
                plant.do_step(j * (h / n_steps), h / n_steps)
            results.append(np.array([plant.get("theta"), plant.get("omega")]))
    assert_allclose(results[1], results[0], rtol=1e-12, atol=1e-12 * np.abs(results[0]).max())


def test_switch_and_energy_counters(plant):
    u = [0, 1, 1, 0, 1, 0, 0, 1, 1, 1, 0, 1]
    plant.start({"C_act": 2e-9, "V_on": 15.0})
    for k, uk in enumerate(u):
        plant.set("u", uk)
        plant.do_step(k * 1e-4, 1e-4)
        assert plant.get("V") == pytest.approx(15.0 * uk)
    transitions = 4  # OFF-to-ON at indices 1, 4, 7, 11
    assert plant.get("switches") == transitions
    assert plant.get("E_act") == pytest.approx(transitions * 0.5 * 2e-9 * 15.0**2, rel=1e-12)


def test_reset_returns_to_start_values(plant):
    plant.start({"theta0": 0.05, "C_act": 5e-9})
    plant.set("u", True)
    plant.do_step(0.0, 1e-4)
    plant.reset()
    plant.start()
    assert plant.get("theta") == 0.0 and plant.get("omega") == 0.0
    assert plant.get("C_act") == pytest.approx(1e-9)
    assert plant.get("switches") == 0 and plant.get("E_act") == 0.0


def test_two_instances_are_independent(leg_fmu):
    with CoSimulationFMU(leg_fmu, instance_name="a") as a, CoSimulationFMU(leg_fmu, instance_name="b") as b:
        a.start({"theta0": 0.02})
        b.start({"theta0": -0.01})
        a.set("u", True)
        for j in range(10):
            a.do_step(j * 1e-5, 1e-5)
        b.do_step(0.0, 1e-5)
        assert a.get("switches") == 1 and b.get("switches") == 0
        assert a.get("theta") != b.get("theta")
        assert b.get("time") == pytest.approx(1e-5) and a.get("time") == pytest.approx(1e-4)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (lambda p: p.set("w", math.nan), "w must be finite"),
        (lambda p: p.set("w", math.inf), "w must be finite"),
        (lambda p: p.do_step(0.0, -1e-5), "communicationStepSize must be finite and > 0"),
        (lambda p: p.do_step(0.0, 0.0), "communicationStepSize must be finite and > 0"),
        (lambda p: p.do_step(0.0, math.nan), "communicationStepSize must be finite and > 0"),
        (lambda p: p.do_step(0.5, 1e-5), "does not match the FMU's time"),
        (lambda p: p.set("theta0", 0.1), "parameter theta0 is fixed after initialization"),
    ],
)
def test_bad_calls_return_error_and_log(plant, action, message):
    plant.start()
    with pytest.raises(FMUStepError, match=message):
        action(plant)
    # The instance is still usable: the host did not crash and state is intact.
    plant.do_step(0.0, 1e-5)
    assert plant.get("time") == pytest.approx(1e-5)


def test_non_finite_parameter_is_rejected(plant):
    with pytest.raises(FMUStepError, match="Ac21 must be finite"):
        plant.start({"Ac21": math.inf})


def test_do_step_before_initialization_is_rejected(plant):
    with pytest.raises(FMUStepError, match="fmi[23]DoStep must not be called in the current state"):
        plant.do_step(0.0, 1e-5)


def test_fmi2_and_fmi3_builds_agree_exactly(_fmu_cache):
    """The two FMI versions share the model sources: the same inputs give the same numbers."""
    from onoff_cosim.plant_fmu import builtin_fmu

    out = []
    for version in (2, 3):
        with CoSimulationFMU(builtin_fmu(fmi_version=version)) as plant:
            plant.start({"theta0": 0.01, "omega0": -3.0})
            for k in range(25):
                plant.set("u", k % 3 == 0)
                plant.set("w", 0.5 * k)
                for j in range(10):
                    plant.do_step((10 * k + j) * 1e-5, 1e-5)
            out.append([plant.get(n) for n in ("theta", "omega", "switches", "E_act")])
    assert out[0] == out[1]


def _periods(plant, k0, commands, w, h=1e-5):
    """Hold each command (and w) over one period of 10 fine steps, from period k0."""
    for i, u in enumerate(commands):
        plant.set("u", bool(u))
        plant.set("w", w)
        for j in range(10):
            plant.do_step((10 * (k0 + i) + j) * h, h)
    return np.array([plant.get(n) for n in ("theta", "omega", "switches", "E_act", "time")])


def test_state_snapshots_restore_state_time_and_counters(plant, leg_fmu, paper):
    """The FMU advertises get/set FMU state: a snapshot taken mid-run restores everything exactly,
    and a continuation from it follows the paper's discrete model."""
    assert inspect_fmu(leg_fmu).can_get_and_set_state
    plant.start({"theta0": 0.01, "omega0": -4.0})
    at5 = _periods(plant, 0, [1, 1, 0, 1, 0], 0.3)
    snap = plant.get_state()
    ahead = _periods(plant, 5, [1, 0, 0, 1, 1], -0.7)
    plant.set_state(snap)
    assert np.array_equal(np.array([plant.get(n) for n in ("theta", "omega", "switches", "E_act", "time")]), at5)
    again = _periods(plant, 5, [1, 0, 0, 1, 1], -0.7)
    assert np.array_equal(again, ahead)  # bit for bit
    plant.set_state(snap)  # a snapshot can be restored more than once
    off = _periods(plant, 5, [0], 2.0)
    x6 = paper.A @ at5[:2] + paper.B[:, 0] * 2.0  # u = 0: only w drives, through B
    assert_allclose(off[:2], x6, rtol=1e-6)
    assert off[2] == at5[2] and off[4] == pytest.approx(6e-4)
    plant.free_state(snap)
