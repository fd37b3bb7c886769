"""The exported controller (issue 21): its C library and controller FMUs make the Python
controller's decisions, software in the loop (the same noise, the same plant)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.controller.kalman import covariance_history
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import OnlineController
from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config.plans import scenario_plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.errors import UserError
from onoff_cosim.orchestrator.export.controller import ControllerPlan
from onoff_cosim.orchestrator.export.package import export_controller
from onoff_cosim.orchestrator.sim.controllerfmu import FMUController
from onoff_cosim.orchestrator.sim.loop import run_closed_loop
from onoff_cosim.orchestrator.sim.observers import RunObserver
from onoff_cosim.orchestrator.sim.plant import DiscretePlant


def _plan(name: str):
    scenario = load_scenario(name)
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=False, progress=False)
    return scenario, p


def _export(tmp: Path, name: str, **kwargs):
    scenario, p = _plan(name)
    plan = ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times, **kwargs)
    return scenario, p, export_controller(tmp / scenario.name, scenario.name, plan, about={"scenario": name})


@pytest.fixture(scope="module")
def tmtu(tmp_path_factory):
    """paper-tmtu-high exported: two measurements (17, 23), two exact tail solves."""
    return _export(tmp_path_factory.mktemp("export"), "paper-tmtu-high")


def _loop(model, controller, seed: int):
    draws = draw_noise(model, np.random.default_rng([7, seed]))
    return run_closed_loop(DiscretePlant(model), controller, draws, RunObserver())


def _same_decisions(model, python, fmu, seeds) -> None:
    """The bits, update times and tail costs of every run equal; final states to 1e-9."""
    for seed in seeds:
        a, b = _loop(model, python, seed), _loop(model, fmu, seed)
        assert [s.bit for s in a.steps] == [s.bit for s in b.steps], seed
        assert [s.k for s in a.steps if s.updated] == [s.k for s in b.steps if s.updated]
        for sa, sb in zip(a.steps, b.steps, strict=True):
            np.testing.assert_allclose(sb.estimate, sa.estimate, rtol=1e-9, atol=1e-12)
            if sa.updated:
                assert sb.tail_cost == pytest.approx(sa.tail_cost, rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(b.final_state, a.final_state, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("version", ["fmi3", "fmi2"])
def test_the_controller_fmu_makes_the_python_controllers_decisions(tmtu, version):
    """30 seeds of paper-tmtu-high's closed loop on its design model, the controller FMU
    (FMI 3.0 and 2.0, through FMPy) against OnlineController."""
    scenario, p, out = tmtu
    model = scenario.model
    python = OnlineController(model, p.open_loop.bits, p.measurement_times, p.updates.times)
    fmu = FMUController(
        Path(out["out"]) / out["fmus"][version], model, p.open_loop.bits, p.measurement_times, p.updates.times
    )
    try:
        _same_decisions(model, python, fmu, range(30))
    finally:
        fmu.close()


@pytest.mark.slow
def test_the_controller_fmu_applies_the_interim_table(tmp_path):
    """paper-tmsu-high planned for the closed loop has an interim decision (inputs 15-16 from
    the innovation at 15): the C controller (FMI 3.0 FMU) applies the same table as
    OnlineController, seed by seed, and the table does change the inputs."""
    scenario = load_scenario("paper-tmsu-high").with_planning(objective="closed-loop")
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=False, progress=False)
    assert p.interim is not None
    plan = ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times, interim=p.interim)
    out = export_controller(tmp_path / "tmsu", "tmsu", plan, about={"scenario": "tmsu"})
    assert out["interim"] == {"measurement": 15, "inputs": [15, 16], "intervals": len(p.interim.choices)}
    args = (scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times)
    python = OnlineController(*args, interim=p.interim)
    with pytest.raises(UserError, match="export it again"):  # the table is part of the plan's identity
        FMUController(Path(out["out"]) / out["fmus"]["fmi3"], *args)
    fmu = FMUController(Path(out["out"]) / out["fmus"]["fmi3"], *args, interim=p.interim)
    try:
        _same_decisions(scenario.model, python, fmu, range(30))
        changed = [_loop(scenario.model, python, s).steps[15].bit != p.open_loop.bits[15] for s in range(30)]
        assert any(changed)
    finally:
        fmu.close()


def test_the_controller_fmu_aims_the_hedged_update_where_the_python_controller_does(tmp_path):
    """The DC motor measured at (10, 28), the update at 10 aimed 0.05 rad short of x_d (issue
    30): the shift baked into that update's c makes the C controller (FMI 3.0 FMU) take the
    Python controller's decisions seed by seed; the hedge changes the inputs, and an FMU
    export of the same plan without it is another plan (refused)."""
    from onoff_cosim.controller.openloop import open_loop_plan

    motor = str(Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "dc-motor.toml")
    model = load_scenario(motor).model
    bits, times = open_loop_plan(model).bits, (10, 28)
    aims = np.array([[-0.05, 0.0], [0.0, 0.0]])
    plan = ControllerPlan(model, bits, times, times, aims=aims)
    out = export_controller(tmp_path / "motor", "motor", plan, about={"scenario": "motor"})
    assert out["aims"] == aims.tolist()
    path = Path(out["out"]) / out["fmus"]["fmi3"]
    with pytest.raises(UserError, match="export it again"):  # the aims are part of the plan's identity
        FMUController(path, model, bits, times, times)
    python = OnlineController(model, bits, times, times, aims=aims)
    fmu = FMUController(path, model, bits, times, times, aims=aims)
    plain = OnlineController(model, bits, times, times)
    try:
        _same_decisions(model, python, fmu, range(30))
        hedged = [[s.bit for s in _loop(model, c, seed).steps[10:28]] for c in (python, plain) for seed in range(10)]
        assert hedged[:10] != hedged[10:]
    finally:
        fmu.close()


def test_the_fmu_reports_the_schedules_covariances(tmtu):
    """P(k/k) of the FMU at every step is eqs. (20)-(21) for the schedule."""
    scenario, p, out = tmtu
    model = scenario.model
    fmu = FMUController(
        Path(out["out"]) / out["fmus"]["fmi3"], model, p.open_loop.bits, p.measurement_times, p.updates.times
    )
    try:
        steps = _loop(model, fmu, 0).steps
    finally:
        fmu.close()
    want = covariance_history(model, p.measurement_times).posterior
    np.testing.assert_allclose(np.array([s.covariance for s in steps]), want, rtol=1e-12, atol=0)


def test_the_export_states_its_ram_and_rom(tmtu):
    """The figures are the compiled objects': RAM the state's sizeof (the estimate, N bits and
    the tail work of 8 inputs), ROM the objects' text and data; the FMUs validate."""
    from fmpy.validation import validate_fmu

    _, _, out = tmtu
    folder = Path(out["out"])
    saved = json.loads((folder / "export.json").read_text())
    assert saved["ram_bytes"] == out["ram_bytes"] and 200 < out["ram_bytes"] < 1024
    assert out["rom_bytes"] == sum(o["text"] + o["data"] for o in out["objects"].values())
    assert out["flags"] == ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    for fmu in out["fmus"].values():
        assert validate_fmu(str(folder / fmu)) == []
    source = (folder / "paper_tmtu_high_plan.c").read_text()
    assert "malloc" not in source and "#include <stdio.h>" not in (folder / "onoff_controller.c").read_text()


def test_a_tail_too_long_for_the_c_solver_is_refused(paper_model, tmp_path):
    """A 35-input tail is beyond what both solvers solve exactly: refused, nothing written."""
    model = paper_model(N=40)
    plan = ControllerPlan(model, np.zeros(40, dtype=np.int8), (4,), (5,))
    with pytest.raises(UserError, match="35 inputs.*at most 32"):
        export_controller(tmp_path / "out", "long", plan, about={})
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == []


def test_export_controller_refuses_a_foreign_folder_and_a_controller_of_another_plan(tmtu, tmp_path, capsys):
    """--out holding other files: exit 2 and the folder untouched. run --controller with the
    FMU of another plan: exit 2 naming both plans' times."""
    (tmp_path / "mine.txt").write_text("keep")
    assert main(["export-controller", "paper-tmtu-high", "--out", str(tmp_path), "--no-fmu"]) == 2
    assert "holds files (mine.txt)" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]
    _, _, out = tmtu
    fmu = str(Path(out["out"]) / out["fmus"]["fmi3"])
    code = main(["run", "paper-smsu", "--plant", "discrete", "--controller", fmu, "--rrd", str(tmp_path / "r.rrd")])
    assert code == 2
    err = capsys.readouterr().err
    assert "its instantiation token is not this plan's" in err
    assert "measurements at [17 23]" in err and "this plan measures at [16]" in err
    assert not (tmp_path / "r.rrd").exists()


@pytest.mark.slow
def test_the_paper_lookup_table_and_the_dc_motor_in_the_loop(tmp_path):
    """The paper's table (interval of y, Section V-B4) exported for paper-smsu, and the
    DC-motor stage (closed-loop objective, its own plan): 40 seeds each."""
    from onoff_cosim.controller.lut import build_lookup_table

    scenario, p = _plan("paper-smsu")
    Tl, Tu = p.measurement_times[0], p.updates.times[-1]
    lut = build_lookup_table(scenario.model, p.open_loop.bits, Tl, Tu, samples=1000, seed=0)
    plan = ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, (Tu,), lut)
    out = export_controller(tmp_path / "lut", "paper-smsu", plan, about={})
    python = OnlineController(scenario.model, p.open_loop.bits, p.measurement_times, (Tu,), lut=lut)
    fmu = FMUController(
        tmp_path / "lut" / out["fmus"]["fmi3"], scenario.model, p.open_loop.bits, p.measurement_times, (Tu,)
    )
    _same_decisions(scenario.model, python, fmu, range(40))
    fmu.close()
    motor = str(Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "dc-motor.toml")
    scenario, p = _plan(motor)
    plan = ControllerPlan(
        scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times, interim=p.interim, aims=p.aims
    )
    out = export_controller(tmp_path / scenario.name, scenario.name, plan, about={"scenario": motor})
    args = (scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times)
    python = OnlineController(*args, interim=p.interim, aims=p.aims)
    fmu = FMUController(Path(out["out"]) / out["fmus"]["fmi2"], *args, p.interim, p.aims)
    _same_decisions(scenario.model, python, fmu, range(40))
    fmu.close()


def test_the_fmu_takes_a_missed_and_a_nan_measurement_as_python_does(tmtu):
    """paper-tmtu-high with its measurement at 17 missed (measurement_valid false) and y = NaN
    at 23: the FMU (FMI 3.0) counts them (missed, rejected), reports P(k/k-1) at both, the
    uncorrected covariance, and makes OnlineController's decisions; measurement_valid starts
    false in both descriptions (an unconnected input is no measurement)."""
    import zipfile

    scenario, p, out = tmtu
    model = scenario.model
    args = (model, p.open_loop.bits, p.measurement_times, p.updates.times)
    fmu = FMUController(Path(out["out"]) / out["fmus"]["fmi3"], *args)
    python = OnlineController(*args)
    runs = []
    try:
        for c in (python, fmu):
            c.reset()
            runs.append([c.step(k, np.array([np.nan]) if k == 23 else None) for k in range(model.N)])
    finally:
        fmu.close()
    prior = covariance_history(model, p.measurement_times).prior
    for steps in runs:
        assert [s.k for s in steps if s.rejected] == [23] and not any(s.measured for s in steps)
        for k in (17, 23):
            np.testing.assert_allclose(steps[k].covariance, prior[k], rtol=1e-12, atol=0)
    assert [s.bit for s in runs[0]] == [s.bit for s in runs[1]]
    for a, b in zip(*runs, strict=True):
        np.testing.assert_allclose(b.estimate, a.estimate, rtol=1e-9, atol=1e-12)
    for version in ("fmi3", "fmi2"):
        with zipfile.ZipFile(Path(out["out"]) / out["fmus"][version]) as zf:
            xml = zf.read("modelDescription.xml").decode()
        assert re.search(r'name="measurement_valid"[^/]*?start="false"', xml, re.S), version


def test_a_campaign_of_the_controller_fmu_has_its_own_folder_and_the_python_controllers_numbers(
    tmtu, tmp_path, monkeypatch, cli
):
    """`montecarlo --controller FMU` without --out writes beside, not onto, the Python
    controller's campaign of the same scenario, plant and seed (it was refused as another
    campaign's folder, with a --resume hint); and its closed loops, on the same per-sample
    seeds, cost what the Python controller's cost (software in the loop, bit-exact)."""
    import pyarrow.parquet as pq

    monkeypatch.chdir(tmp_path)
    _, _, out = tmtu
    fmu = Path(out["out"]) / out["fmus"]["fmi3"]
    common = ("montecarlo", "paper-tmtu-high", "--plant", "discrete", "--samples", "20", "--quiet")
    code, _, err = cli(*common)
    assert code == 0, err
    code, _, err = cli(*common, "--controller", fmu)
    assert code == 0, err
    python = tmp_path / "runs" / "mc-paper-tmtu-high-discrete-0"
    ours = tmp_path / "runs" / f"mc-paper-tmtu-high-discrete-0-{fmu.stem}"
    a = pq.read_table(python / "samples.parquet").to_pydict()
    b = pq.read_table(ours / "samples.parquet").to_pydict()
    column = next(c for c in a if "cost" in c and "open" not in c)
    assert len(a[column]) == len(b[column]) == 20 and a[column] == b[column]
