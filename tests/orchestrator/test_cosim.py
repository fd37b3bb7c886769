"""The co-simulation master against the design model, and its determinism."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.planning import plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.sim.master import CoSimulation


@pytest.fixture(scope="module")
def smsu():
    sc = load_scenario("paper-smsu")
    return sc, plan(sc.model, sc.sensing, sc.planning)


def test_fmu_and_discrete_plants_agree(smsu):
    """With the ripple off, the FMU and the controller's own model give the same final state."""
    sc, p = smsu
    with CoSimulation(sc, p) as fmu, CoSimulation(sc, p, plant="discrete") as disc:
        for seed in range(4):
            a, b = fmu.run(seed, log=False), disc.run(seed, log=False)
            np.testing.assert_allclose(a.final_state, b.final_state, rtol=1e-6)
            assert a.cost == pytest.approx(b.cost, rel=1e-5)
            assert a.switches == b.switches


def test_same_seed_same_numbers_and_reset_between_runs(smsu):
    sc, p = smsu
    with CoSimulation(sc, p) as cosim:
        first = cosim.run(11)
        cosim.run(12)
        again = cosim.run(11)
    assert np.array_equal(first.final_state, again.final_state)
    assert first.log.sample_value[0] == pytest.approx(again.log.sample_value[0])
    assert first.switches == again.switches and first.actuator_J == again.actuator_J


def test_fine_step_and_energy_accounting(smsu):
    sc, p = smsu
    with CoSimulation(sc, p) as cosim:
        r = cosim.run(0)
    assert len(r.log.fine_time) == 250 and r.log.fine_time[-1] == pytest.approx(2.5e-3)
    assert r.log.sample_step == [16]
    assert r.sensor_J == pytest.approx(5e-7)
    bits = np.array(r.log.command)
    ons = int(np.sum(np.diff(np.r_[0, bits]) == 1))
    assert r.switches == ons  # the FMU's counter agrees with the applied commands
    assert r.actuator_J == pytest.approx(ons * 0.5 * 1e-9 * 20.0**2)


def test_ripple_is_resolved_at_the_fine_step(tmp_path):
    path = tmp_path / "ripple.toml"
    path.write_text(
        '[scenario]\nextends = "paper-smsu"\n[disturbance]\nripple_amplitude = 2.0\nripple_frequency = 25000.0\n'
    )
    sc = load_scenario(path)
    p = plan(sc.model, sc.sensing, sc.planning)
    with CoSimulation(sc, p) as cosim:
        r = cosim.run(0)
    w = np.array(r.log.fine_w[:10])
    t = np.arange(10) * 1e-5
    expected = w[0] + 2.0 * np.sin(2 * np.pi * 25000.0 * t)  # w(0) held, ripple on top
    np.testing.assert_allclose(w, expected, atol=1e-12)


@pytest.mark.bonmin
def test_bonmin_tails_in_the_loop(smsu):
    sc, p = smsu
    with CoSimulation(sc, p, solver="bonmin") as b, CoSimulation(sc, p) as e:
        rb, re = b.run(5, log=False), e.run(5, log=False)
    assert rb.tail_proven
    np.testing.assert_allclose(rb.final_state, re.final_state, rtol=1e-9)


def test_fmi3_plant_gives_the_same_run(tmp_path, smsu):
    """The master drives an FMI 3.0 FMU (the built-in leg built as FMI 3.0) to the same numbers."""
    path = tmp_path / "fmi3.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n[plant]\nfmi_version = 3\n')
    sc3 = load_scenario(path)
    sc, p = smsu
    with CoSimulation(sc, p) as two, CoSimulation(sc3, p) as three:
        assert three.mapped.info.fmi_version == "3.0"
        for seed in (0, 1):
            a, b = two.run(seed), three.run(seed)
            assert np.array_equal(a.final_state, b.final_state) and a.switches == b.switches
            assert a.actuator_J == b.actuator_J


def test_discrete_plant_through_the_master_is_the_design_model_loop(smsu):
    """The master on --plant discrete and controller.simulate.closed_loop run the same control
    law on the same draws: the same final states to the last bit."""
    from onoff_cosim.controller.noise import draw_noise
    from onoff_cosim.controller.online import closed_loop

    sc, p = smsu
    with CoSimulation(sc, p, plant="discrete") as disc:
        runs = [disc.run(seed, log=False) for seed in range(3)]
    for seed, run in enumerate(runs):
        draws = draw_noise(sc.model, np.random.default_rng(seed))
        ref = closed_loop(sc.model, p.open_loop.bits, p.measurement_times, p.updates.times, draws)
        assert np.array_equal(run.final_state, ref.final_state[0])
