"""The command's unit (issue 31, item 8): a command may be watts, not volts. Recordings name the
applied level ``input/level``, titled with ``[input] unit`` or else the FMU command input's
declared unit; help and the key reference say no volts for it."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOM = Path(__file__).resolve().parents[1] / "fmus" / "Room"


def _titles(node) -> list[str]:
    """The names of a blueprint's containers and views, depth first."""
    names = [str(node.name)] if getattr(node, "name", None) is not None else []
    for attr in ("contents", "root_container", "tabs"):
        child = getattr(node, attr, None)
        for c in child if isinstance(child, list | tuple) else [child] if child is not None else []:
            if not isinstance(c, str):
                names += _titles(c)
    return names


@pytest.mark.parametrize(
    ("unit", "title"), [("kW", "input level [kW]"), ("V", "input level [V]"), (None, "input level")]
)
def test_the_run_blueprint_titles_the_level_with_its_unit(unit, title):
    from onoff_cosim.orchestrator.record.blueprints import run_blueprint

    titles = _titles(run_blueprint(["T_air", "T_wall"], level_unit=unit))
    assert title in titles and not any("voltage" in t for t in titles), titles


def test_the_unit_comes_from_the_scenario_else_the_fmu(tmp_path, room_in_kw):
    from onoff_cosim.orchestrator.config import load_scenario
    from onoff_cosim.orchestrator.sim.fmuplant import map_fmu

    assert load_scenario("paper-smsu").input_unit == "V"
    fmu = room_in_kw  # the room whose heater declares kW (FMPy's validation asks for a unit table)
    path = tmp_path / "room.toml"
    body = (
        "[model]\nTs = 60.0\nA = [[0.9, 0.09], [0.03, 0.95]]\nB = [0.57, 0.0095]\nC = [[1.0, 0.0]]\n"
        "[input]\nlevels = [0.0, 1.0]\n{unit}[noise]\nQ = 0.0\nR = 0.01\nP0 = [[0.0, 0.0], [0.0, 0.0]]\n"
        "[task]\nN = 10\nxd = [21.0, 17.5]\nW = [[1.0, 0.0], [0.0, 0.001]]\n"
        f'[plant]\nfmu = "{fmu}"\nvalidation = "warn"\n[plant.map]\ncommand = "heater"\nmeasured = ["T_air"]\n'
        'state = ["T_air", "T_wall"]\ninitial_state = ["T_air0", "T_wall0"]\n'
    )
    path.write_text(body.format(unit=""))
    scenario = load_scenario(path)
    assert scenario.input_unit is None
    assert map_fmu(scenario.plant, scenario.model, notes=False).command_unit() == "kW"
    path.write_text(body.format(unit='unit = "W"\n'))
    assert load_scenario(path).input_unit == "W"


def test_help_and_reference_say_no_volts_for_the_command():
    from onoff_cosim.orchestrator.cli.main import build_parser
    from onoff_cosim.orchestrator.config.reference import MEANING

    identify = " ".join(build_parser()._subparsers._group_actions[0].choices["identify"].format_help().split())
    assert "volts" not in identify and "its command's unit" in identify
    assert "[V]" not in MEANING["input"]["levels"] and "voltage" not in MEANING["plant.map"]["disturbance"]


def test_a_floor_gap_is_printed_with_its_error():
    """The floor is exact, the predicted cost a Monte Carlo mean (standard error s): the gap
    (predicted - floor) / predicted has the standard error floor / predicted^2 s. A floor of
    100.46 under a prediction of 100 +- 0.5: gap -0.46 % +- 0.5 %, no gap at all."""
    from types import SimpleNamespace

    from onoff_cosim.controller.closed_loop import ClosedLoopFloor
    from onoff_cosim.orchestrator.cli.commands import _floor_json
    from onoff_cosim.orchestrator.cli.render import floor_gap

    floor = ClosedLoopFloor(100.46, (16,), 3, True)
    got = _floor_json(SimpleNamespace(floor=floor, predicted_cost=100.0, predicted_cost_stderr=0.5))
    assert got["gap"] == pytest.approx(-0.0046, rel=1e-12) and got["gap_stderr"] == pytest.approx(0.005023, rel=1e-12)
    assert floor_gap(got) == "gap -0.46 % +- 0.5 %"
