"""Our plant FMU in a co-simulation master no one here wrote (issue 21, item 4): libcosim,
through libcosimpy (pip install 'onoff-cosim[libcosim]'), on FMI Library."""

from __future__ import annotations

import json

import numpy as np
import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.plant_fmu import builtin_fmu

pytestmark = pytest.mark.libcosim


def _libcosim_final_state(fmu, bits, fine_step_ns: int, substeps: int) -> list[float]:
    """The leg stepped by libcosim at the fine step, the command held over each period."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_size=fine_step_ns)
    leg = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(fmu), instance_name="leg"))
    ref = {v.name.decode(): v.reference for v in ex.slave_variables(leg)}
    command, observer = CosimManipulator.create_override(), CosimObserver.create_last_value()
    ex.add_manipulator(manipulator=command)
    ex.add_observer(observer=observer)
    for bit in bits:
        command.slave_boolean_values(leg, [ref["u"]], [bool(bit)])
        for _ in range(substeps):
            assert ex.step()
    return observer.last_real_values(leg, [ref["theta"], ref["omega"]])


def test_libcosim_runs_the_leg_to_the_state_our_master_reaches(tmp_path, capfd):
    """Noise-free (Q = 0, P0 = 0, no measurement): the nominal sequence of paper-smsu applied
    by libcosim gives the final state our orchestrator's run gives, and FMI Library reads the
    model description without the ordering error it reported before (ModelExchange after
    CoSimulation)."""
    pytest.importorskip("libcosimpy")
    scenario = tmp_path / "quiet.toml"
    scenario.write_text(
        '[scenario]\nextends = "paper-smsu"\n[noise]\nQ = 0.0\nP0 = [[0.0, 0.0], [0.0, 0.0]]\n'
        "[sensing]\nmeasurements = 0\n"
    )
    assert main(["schedule", str(scenario), "--json"]) == 0
    bits = json.loads(capfd.readouterr().out)["open_loop"]["sequence"]
    assert main(["run", str(scenario), "--json", "--rrd", str(tmp_path / "q.rrd")]) == 0
    ours = json.loads(capfd.readouterr().out)["final_state"]
    theirs = _libcosim_final_state(builtin_fmu("PiezoLeg"), bits, fine_step_ns=10_000, substeps=10)
    np.testing.assert_allclose(theirs, ours, rtol=1e-8, atol=1e-12)
    assert "cannot be placed after" not in capfd.readouterr().err


def _libcosim_closed_loop(plant_fmu, controller_fmu, x0, N: int, Ts_ns: int):
    """The leg and our controller FMU (FMI 2.0) connected in libcosim, both stepped once a
    control period (the leg steps with the exact zero-order hold: one step of Ts is its fine
    steps); theta -> y, u -> u. The command the leg held over each step and its final state."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_size=Ts_ns)
    leg = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(plant_fmu), instance_name="leg"))
    ctl = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(controller_fmu), instance_name="controller"))
    ref = {(s, v.name.decode()): v.reference for s in (leg, ctl) for v in ex.slave_variables(s)}
    ex.real_initial_value(leg, ref[leg, "theta0"], float(x0[0]))
    ex.real_initial_value(leg, ref[leg, "omega0"], float(x0[1]))
    ex.connect_real_variables(leg, ref[leg, "theta"], ctl, ref[ctl, "y"])
    ex.connect_boolean_variables(ctl, ref[ctl, "u"], leg, ref[leg, "u"])
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer=observer)
    commands = []
    for _ in range(N):
        assert ex.step()
        commands.append(int(observer.last_boolean_values(leg, [ref[leg, "u"]])[0]))
    return commands, observer.last_real_values(leg, [ref[leg, "theta"], ref[leg, "omega"]])


def test_libcosim_runs_the_leg_with_our_controller_fmu_as_our_master_does(tmp_path, capfd):
    """No disturbance and no sensor noise, x(0) drawn from P0 (the estimate starts at 0, so
    the measurements matter), two measurements with a computation delay of one period: the
    leg and the exported controller FMU in libcosim give the commands and the final state
    of our orchestrator's run of the Python controller.

    libcosim steps every FMU, then passes the outputs on (a Jacobi master), so a command
    there is computed before the measurement of the same instant arrives: a plan that updates
    one period after each measurement (``[sensing] delay = 1``) is what such a master runs."""
    pytest.importorskip("libcosimpy")
    from onoff_cosim.controller.noise import draw_noise
    from onoff_cosim.orchestrator.config.plans import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario
    from onoff_cosim.orchestrator.sim.master import CoSimulation

    path = tmp_path / "delayed.toml"
    path.write_text('[scenario]\nextends = "paper-tmtu-high"\n[noise]\nQ = 0.0\nR = 0.0\n[sensing]\ndelay = 1\n')
    assert main(["export-controller", str(path), "--out", str(tmp_path / "ctl"), "--json"]) == 0
    export = json.loads(capfd.readouterr().out)
    scenario = load_scenario(path)
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=True, progress=False)
    assert all(u == t + 1 for t, u in zip(p.measurement_times, p.updates.times, strict=True))
    with CoSimulation(scenario, p) as cosim:
        ours = cosim.run(3)
    x0 = draw_noise(scenario.model, np.random.default_rng(3)).x0
    np.testing.assert_allclose(ours.log.true_state[0], x0, rtol=1e-15)
    model = scenario.model
    commands, final = _libcosim_closed_loop(
        builtin_fmu("PiezoLeg"), tmp_path / "ctl" / export["fmus"]["fmi2"], x0, model.N, round(model.Ts * 1e9)
    )
    assert commands == ours.log.command
    assert ours.log.command != list(p.open_loop.bits)  # the measurements changed the inputs
    np.testing.assert_allclose(final, ours.final_state, rtol=1e-8, atol=1e-12)
