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
