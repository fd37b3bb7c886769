"""Scenario files: the built-in cases, inheritance, and errors that name file, table and key."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.orchestrator.config.scenario import (
    BUILTIN_SCENARIOS,
    ScenarioError,
    builtin_scenario_dir,
    load_scenario,
)


@pytest.mark.parametrize("name", [n for n in BUILTIN_SCENARIOS if n.startswith("paper-") and n != "paper-smsu-fine"])
def test_builtin_scenarios_load(name):
    sc = load_scenario(name)
    assert sc.name == name and sc.model.N == 25 and sc.plant.fmu == "builtin:PiezoLeg"
    np.testing.assert_allclose(sc.model.A, [[0.984, 9.795e-5], [-270.343, 0.955]])


def test_fine_scenario_is_the_paper_leg_sampled_four_times_finer():
    """paper-smsu-fine's (A, B) at 25 us, stepped four times, give the paper's (A, B) at 100 us
    (the plant's continuous model is the same), and Q keeps the disturbance intensity."""
    fine, paper = load_scenario("paper-smsu-fine"), load_scenario("paper-smsu")
    A, B = fine.model.A, fine.model.B[:, 0]
    A4 = np.linalg.matrix_power(A, 4)
    B4 = sum(np.linalg.matrix_power(A, j) @ B for j in range(4))
    np.testing.assert_allclose(A4, paper.model.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B4, paper.model.B[:, 0], rtol=1e-9)
    assert fine.model.N * fine.model.Ts == pytest.approx(paper.model.N * paper.model.Ts)
    assert fine.model.Q[0, 0] * fine.model.Ts == pytest.approx(paper.model.Q[0, 0] * paper.model.Ts)


def test_paper_readings():
    smsu, high, full = load_scenario("paper-smsu"), load_scenario("paper-tmtu-high"), load_scenario("paper-full-state")
    assert smsu.model.Q[0, 0] == 10.0 and high.model.Q[0, 0] == 50.0
    np.testing.assert_allclose(np.diag(smsu.model.P0), [1e-4, 100.0])  # std 0.01 rad (docs/paper-readings.md)
    assert full.model.C.shape == (2, 2) and not full.model.R.any()
    assert smsu.plant.step == pytest.approx(1e-5)


BASE = """
[model]
Ts = 1e-4
A = [[0.984, 9.795e-5], [-270.343, 0.955]]
B = [1.273e-4, 2.527]
C = [[1.0, 0.0]]
[noise]
Q = 10.0
R = 1e-4
P0 = [[1e-4, 0.0], [0.0, 100.0]]
[task]
N = 25
xd = [0.1, 0.0]
W = [[5.3e4, 0.0], [0.0, 1.0]]
"""


def _write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_extends_a_builtin(tmp_path):
    path = _write(tmp_path, '[scenario]\nextends = "paper-smsu"\n[sensing]\nmeasurements = 3\n')
    sc = load_scenario(path)
    assert sc.sensing.measurements == 3 and sc.model.Q[0, 0] == 10.0 and sc.name == "s"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (BASE.replace("[task]\nN = 25", "[task]\nN = 0"), r"\[task\] N: must be an integer >= 1"),
        (BASE.replace("Q = 10.0", 'Q = "ten"'), r"\[noise\] Q: must be a number"),
        (
            BASE.replace("W = [[5.3e4, 0.0], [0.0, 1.0]]", "W = [[1.0, 0.0], [0.0, 0.0]]"),
            r"\[task\] W: must be positive definite",
        ),
        (BASE.replace("[noise]", "[noize]"), r"unknown table \[noize\]"),
        (BASE + "[sensing]\nmeasurements = 2\ntimes = [3]\n", r"\[sensing\] times: lists 1 times"),
        (BASE + '[sensing]\nupdate_policy = "often"\n', r"\[sensing\] update_policy: must be one of"),
        (BASE + "[sensing]\nmeasurments = 1\n", r"\[sensing\] measurments: unknown key"),
        (BASE + "[plant]\nstep = 3e-5\n", r"\[plant\] step: 3e-05 s must divide the sample time"),
        (BASE + '[plant.map]\nstate = ["theta"]\n', r"\[plant.map\] state: maps 1 outputs but the design model has 2"),
        (BASE.replace("[model]\nTs = 1e-4\n", "[model]\n"), r"\[model\] Ts: is required"),
        ("[model\nA = 1", "not valid TOML"),
    ],
)
def test_errors_name_file_table_key(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_missing_and_unknown():
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario("does/not/exist.toml")
    with pytest.raises(ScenarioError, match="no built-in scenario of that name"):
        load_scenario("paper-nope")


def test_extends_cycle(tmp_path):
    _write(tmp_path, '[scenario]\nextends = "b.toml"\n', "a.toml")
    _write(tmp_path, '[scenario]\nextends = "a.toml"\n', "b.toml")
    with pytest.raises(ScenarioError, match="in a cycle"):
        load_scenario(tmp_path / "a.toml")


# -- strict values (issue 10) ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ('[model]\nA = [["0.984", 9.795e-5], [-270.343, 0.955]]', r"\[model\] A: must be a number .* got '0.984'"),
        ('[input]\nlevels = ["0", "20"]', r"\[input\] levels: must be a number"),
        ("[input]\nlevels = [0.0, nan]", r"\[input\] levels: must be finite"),
        ("[sensing]\nenergy_per_sample = nan", r"\[sensing\] energy_per_sample: must be finite"),
        ("[disturbance]\nripple_amplitude = nan", r"\[disturbance\] ripple_amplitude: must be finite"),
        ("[disturbance]\nripple_frequency = inf", r"\[disturbance\] ripple_frequency: must be finite"),
        ("[plant.map]\ncommand_levels = [0.0, nan]", r"\[plant.map\] command_levels: must be two finite numbers"),
        ('[plant.map]\ncommand_levels = [0, "1"]', r"\[plant.map\] command_levels: must be two finite numbers"),
        ("[plant.parameters]\nC_act = nan", r"\[plant\] parameters: must be a table of finite"),
        ('[scenario]\nextend = "paper-tmsu"', r"\[scenario\] extend: unknown key \(allowed: description, extends\)"),
        (
            '[plant]\ninstances = "sometimes"',
            r"\[plant\] instances: must be one of 'auto', 'reset', 'fresh', got 'sometimes'",
        ),
        ('[plant]\ninterface = "ME"', r"\[plant\] interface: must be one of 'auto', 'co-simulation', 'model-exchange'"),
        ("[plant]\ntolerance = 2.0", r"\[plant\] tolerance: must be a relative tolerance from 1e-14 .* got 2.0"),
        ('[plant]\ntolerance = "tight"', r"\[plant\] tolerance: must be a number"),
        (
            '[planning]\nobjective = "best"',
            r"\[planning\] objective: must be one of 'paper', 'closed-loop', got 'best'",
        ),
    ],
)
def test_values_are_typed_strictly(tmp_path, toml, message):
    path = tmp_path / "s.toml"
    head = '[scenario]\nextends = "paper-smsu"\n' if not toml.startswith("[scenario]") else ""
    text = head + toml + "\n"
    if toml.startswith("[scenario]"):
        text = toml.replace("extend =", 'extends = "paper-smsu"\nextend =') + "\n"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_boolean_command_takes_only_0_1(tmp_path, capsys):
    from onoff_cosim.orchestrator.cli.main import main

    path = tmp_path / "b.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n[plant.map]\ncommand_levels = [1.0, 2.0]\n')
    code = main(["run", str(path), "--rrd", str(tmp_path / "r.rrd")])
    assert code == 2 and "'u' is Boolean; give [0, 1] or [false, true], got [1.0, 2.0]" in capsys.readouterr().err
    path.write_text('[scenario]\nextends = "paper-smsu"\n[plant.map]\ncommand_levels = [false, true]\n')
    assert main(["run", str(path), "--rrd", str(tmp_path / "r.rrd")]) == 0


def test_paper_scenarios_pin_the_paper_objective_and_new_ones_default_to_closed_loop(tmp_path):
    from onoff_cosim.orchestrator.config.scenario import BUILTIN_SCENARIOS

    assert {load_scenario(n).planning.objective for n in BUILTIN_SCENARIOS if n.startswith("paper-")} == {"paper"}
    assert load_scenario(_write(tmp_path, BASE)).planning.objective == "closed-loop"


def test_a_parents_relative_fmu_is_relative_to_the_parent(tmp_path):
    """rc-leg names its FMU as ../fmus/PiezoLegRC; a scenario elsewhere that extends it looked
    for that folder beside itself ("../fmus/PiezoLegRC does not exist")."""
    child = tmp_path / "deeper" / "mine.toml"
    child.parent.mkdir()
    child.write_text('[scenario]\nextends = "rc-leg"\n')
    folder = load_scenario(child).plant.model_folder()
    assert folder == (builtin_scenario_dir().parent / "fmus" / "PiezoLegRC").resolve()


def test_every_shipped_scenario_is_a_builtin_name():
    """rc-leg shipped but was no built-in name: `extends = "rc-leg"` worked from a relative
    path only, by accident."""
    assert set(BUILTIN_SCENARIOS) == {p.stem for p in builtin_scenario_dir().glob("*.toml")}
