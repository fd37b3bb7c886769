"""A plant at an operating point (tests/fmus/Room: a room at 16 C, its wall driven by the outside
temperature): identify fits x+ = A x + B u + d exactly, with d the outside temperature's zero-order
hold; run steers the room to its target with that model, and refuses the model without d."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

ROOM = Path(__file__).resolve().parents[1] / "fmus" / "Room"
# the room's physics (tests/fmus/Room/model.c): inputs [heater + draft, T_out]
AC = np.array([[-1 / 600, 1 / 600], [1 / 1800, -1 / 1800 - 1 / 3600]])
BC = np.array([[0.01, 0.0], [0.0, 1 / 3600]])
TS = 60.0
# the command in a fresh process, where a check needs what the plant's child process prints
CLI = [sys.executable, "-c", "import sys; from onoff_cosim.orchestrator.cli.main import main; sys.exit(main())"]


def _zoh():
    """Phi and Gamma of the exact step over Ts (Van Loan's block exponential)."""
    M = expm(np.block([[AC, BC], [np.zeros((2, 4))]]) * TS)
    return M[:2, :2], M[:2, 2:]


def test_identify_fits_the_offset_of_the_outside_temperature(cli):
    Phi, Gamma = _zoh()
    code, out, err = cli("identify", str(ROOM), "--Ts", "60", "--levels", "0,1", "--around", "16,16", "--json")
    assert code == 0, err
    got = json.loads(out)
    np.testing.assert_allclose(got["A"], Phi, rtol=1e-9)
    np.testing.assert_allclose(np.ravel(got["B"]), Gamma[:, 0], rtol=1e-9)
    np.testing.assert_allclose(got["offset"], 16.0 * Gamma[:, 1], rtol=1e-9)
    assert got["fit_error"] < 1e-12 and got["around"] == [16.0, 16.0]


def test_identify_toml_pastes_into_a_scenario(cli, tmp_path):
    code, out, err = cli("identify", str(ROOM), "--Ts", "60", "--levels", "0,1", "--toml")
    assert code == 0, err
    assert out.startswith("# identified from Room at Ts = 60 s") and "\n[model]\n" in out and "offset = [" in out
    path = _room_scenario(tmp_path, out)
    from onoff_cosim.orchestrator.config import load_scenario

    model = load_scenario(path).model
    np.testing.assert_allclose(model.offset, 16.0 * _zoh()[1][:, 1], rtol=1e-9)
    np.testing.assert_array_equal(model.C, [[1.0, 0.0]])


def _room_scenario(tmp_path, model_table: str, *, name: str = "room") -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(
        model_table + "\n[input]\nlevels = [0.0, 1.0]\n[noise]\nQ = 0.0004\nR = 0.01\nP0 = [[0.25, 0.0], [0.0, 0.25]]\n"
        "x0 = [16.0, 16.0]\n[task]\nN = 40\nxd = [21.0, 17.5]\nW = [[1.0, 0.0], [0.0, 0.001]]\n"
        f'[sensing]\nmeasurements = 1\n[planning]\nobjective = "paper"\n[plant]\nfmu = "{ROOM}"\n'
    )
    return str(path)


def _model_table(offset: bool, T_out: float = 16.0) -> str:
    Phi, Gamma = _zoh()
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in Phi)
    B, d = (", ".join(repr(float(v)) for v in col) for col in (Gamma[:, 0], T_out * Gamma[:, 1]))
    table = f"[model]\nTs = 60.0\nA = [{rows}]\nB = [{B}]\nC = [[1.0, 0.0]]\n"
    return table + (f"offset = [{d}]\n" if offset else "")


def test_the_closed_loop_steers_the_room_to_its_target(cli, tmp_path):
    """From 16 C to 21 C in 40 minutes with one measurement: the final air temperature within
    0.2 C of the target (the plan predicts an expected cost of 0.0074, 0.09 C rms; without the
    measurement 0.069, 0.26 C rms), and a cost of that order."""
    code, out, err = cli(
        "run", _room_scenario(tmp_path, _model_table(True)), "--rrd", str(tmp_path / "r.rrd"), "--json"
    )
    assert code == 0, err
    got = json.loads(out)
    assert abs(got["final_state"][0] - 21.0) < 0.2 and got["cost"] < 0.04


def test_without_the_offset_the_model_probe_refuses_the_room(cli, tmp_path):
    path = _room_scenario(tmp_path, _model_table(False), name="room-linear")
    code, out, err = cli("run", path, "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and "[model] does not fit the plant" in err


def test_a_held_input_moves_the_operating_point(cli, tmp_path):
    """[plant.inputs] T_out = 10 holds the outside temperature for the whole run, the probe and
    identify: identify --input gives d = 10 Gamma_out; the room identified at 16 C is refused
    by the probe there, the one identified at 10 C steers it from 10 C to 15 C."""
    _, Gamma = _zoh()
    code, out, err = cli("identify", str(ROOM), "--Ts", "60", "--levels", "0,1", "--input", "T_out=10", "--json")
    assert code == 0, err
    np.testing.assert_allclose(json.loads(out)["offset"], 10.0 * Gamma[:, 1], rtol=1e-9)
    warm = _room_scenario(tmp_path, _model_table(True), name="warm-model") + ""
    Path(warm).write_text(Path(warm).read_text() + "[plant.inputs]\nT_out = 10.0\n")
    code, _, err = cli("run", warm, "--rrd", str(tmp_path / "w.rrd"))
    assert code == 2 and "[model] does not fit the plant" in err
    cold = _room_scenario(tmp_path, _model_table(True, T_out=10.0), name="cold")
    text = (
        Path(cold).read_text().replace("x0 = [16.0, 16.0]", "x0 = [10.0, 10.0]").replace("[21.0, 17.5]", "[15.0, 11.5]")
    )
    Path(cold).write_text(text + "[plant.inputs]\nT_out = 10.0\n")
    code, out, err = cli("run", cold, "--rrd", str(tmp_path / "c.rrd"), "--json")
    assert code == 0, err
    assert abs(json.loads(out)["final_state"][0] - 15.0) < 0.2


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            "[plant.inputs]\nT_outside = 10.0\n",
            "[plant.inputs]: no variable named 'T_outside' (its input variables: heater, draft, T_out)",
        ),
        ("[plant.inputs]\nT_air0 = 10.0\n", "[plant.inputs]: 'T_air0' has causality 'parameter', needs 'input'"),
        (
            "[plant.inputs]\nheater = 1.0\n",
            "[plant.inputs] heater: it is the [plant.map] command, which the run writes",
        ),
        ('[plant.inputs]\nT_out = "x"\n', "[plant] inputs: must be a table of finite input values"),
        (
            "[plant.map]\ncommand_levels = [0.0, 3.0]\n",
            "command_levels: the command input 'heater' declares min/max [0, 2]: got 3",
        ),
    ],
    ids=["missing", "a-parameter", "the-command", "not-a-number", "beyond-max"],
)
def test_held_inputs_and_levels_are_checked_like_parameters(cli, tmp_path, extra, message):
    path = _room_scenario(tmp_path, _model_table(True))
    Path(path).write_text(Path(path).read_text() + extra)
    code, out, err = cli("run", path, "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and message in err and "planning" not in err and not (tmp_path / "r.rrd").exists()


def test_bare_identify_names_its_own_options(cli):
    code, _, err = cli("identify", str(ROOM), "--Ts", "60", "--levels", "0,1", "--param", "T_out=3")
    assert code == 2 and "does not fit identify's options" in err and "--param: 'T_out' has causality 'input'" in err
    code, _, err = cli("identify", str(ROOM), "--Ts", "60", "--input", "T_out")
    assert code == 2 and "--input 'T_out': needs NAME=VALUE" in err


def _as_bare_fmu(path: str, fmu: Path) -> None:
    """The scenario at ``path`` on ``fmu``, a bare .fmu: no plant.toml, so the map is given."""
    bare_map = '[plant.map]\ncommand = "heater"\ndisturbance = "draft"\nmeasured = "T_air"\n'
    bare_map += 'state = ["T_air", "T_wall"]\ninitial_state = ["T_air0", "T_wall0"]\n'
    Path(path).write_text(Path(path).read_text().replace(f'fmu = "{ROOM}"', f'fmu = "{fmu}"') + bare_map)


def test_validation_warn_reaches_the_model_description_check(cli, tmp_path, room_in_kw):
    fmu = room_in_kw
    path = _room_scenario(tmp_path, _model_table(True))
    _as_bare_fmu(path, fmu)
    code, _, err = cli("run", path, "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and 'The unit "kW" of variable "heater"' in err and 'validation = "warn"' in err
    Path(path).write_text(Path(path).read_text().replace("[plant]\n", '[plant]\nvalidation = "warn"\n'))
    code, out, err = cli("run", path, "--rrd", str(tmp_path / "r.rrd"), "--json")
    assert code == 0, err
    assert err.count("RoomUnchecked.fmu: FMPy's validation found 1 problem, run anyway") == 1, err
    assert abs(json.loads(out)["final_state"][0] - 21.0) < 0.2
    code, out, err = cli("run", path, "--rrd", str(tmp_path / "r.rrd"), "--json", "--verbose")
    assert code == 0 and err.count('The unit "kW" of variable "heater"') == 1, err


def _room_without_our_binary(tmp_path, extra: dict) -> Path:
    """The room's FMU with this platform's binary taken out and ``extra`` entries put in
    (a name ending in "/" is an empty folder entry, as some exporters write)."""
    import zipfile

    from onoff_cosim.plant_fmu import ensure_built

    out = tmp_path / "RoomElsewhere.fmu"
    with zipfile.ZipFile(ensure_built(ROOM)) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            if not (item.filename.startswith("binaries/") or item.filename.startswith("sources/")):
                dst.writestr(item, src.read(item.filename))
        for name, data in extra.items():
            dst.writestr(name, data)
    return out


@pytest.mark.parametrize(
    ("extra", "says", "not_said"),
    [
        (
            {"binaries/linux64/": b"", "sources/": b""},
            "it has no binaries at all",
            ["it ships sources", "binaries for"],
        ),
        ({"binaries/win64/Room.dll": b"MZ"}, "it has binaries for win64", ["it ships sources"]),
        (
            {"binaries/linux64/other.so": b"x", "sources/model.c": b"int x;"},
            "its linux64 folder holds other.so, not Room.*",
            [],
        ),
    ],
    ids=["empty-folders", "another-platform", "misnamed"],
)
def test_a_missing_binary_is_named_as_the_archive_has_it(cli, tmp_path, extra, says, not_said):
    import fmpy

    fmu = _room_without_our_binary(tmp_path, extra)
    path = _room_scenario(tmp_path, _model_table(True))
    _as_bare_fmu(path, fmu)
    code, _, err = cli("run", path, "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and f"no binary for this platform ({fmpy.platform})" in err and says in err
    assert not any(phrase in err for phrase in not_said)
    if "sources/model.c" in extra:  # built for this platform: the sources it lists are not all there
        assert "it ships sources, but building them failed" in err


def test_a_refused_campaign_leaves_no_files(cli, tmp_path):
    """montecarlo on the room without its offset: the model probe refuses it in the first chunk
    (exit 2), and the results folder it created is gone: no campaign.json, .lock or chunks/
    that a later --resume would mistake for a campaign. A folder that held a file keeps it."""
    path = _room_scenario(tmp_path, _model_table(False), name="room-linear")
    out = tmp_path / "mc"
    code, _, err = cli("montecarlo", path, "--samples", "4", "--quiet", "--out", str(out))
    assert code == 2 and "[model] does not fit the plant" in err and not out.exists()
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, _, _ = cli("montecarlo", path, "--samples", "4", "--quiet", "--out", str(out))
    assert code == 2 and (out / "notes.txt").read_text() == "mine"


def test_the_inputs_are_written_before_initialisation(tmp_path):
    """The command's OFF level (here 0.5 kW) reaches the FMU before initialisation, as FMPy's
    simulate_fmu writes inputs: the room's initial equations see it (heater_at_start)."""
    from onoff_cosim.orchestrator.config import load_scenario
    from onoff_cosim.orchestrator.sim.fmuplant import FMUPlant, map_fmu

    path = _room_scenario(tmp_path, _model_table(True))
    Path(path).write_text(Path(path).read_text() + "[plant.map]\ncommand_levels = [0.5, 1.0]\n")
    scenario = load_scenario(path)
    plant = FMUPlant(map_fmu(scenario.plant, scenario.model))
    try:
        plant.start(scenario.model.x0)
        assert plant.fmu.get("heater_at_start") == 0.5 and plant.fmu.get("heater") == 0.5
    finally:
        plant.close()


def test_an_fmu_without_inputs_is_told_so(cli, tmp_path):
    """A bare FMU with no input variable (the room's inputs taken out of its description):
    'has no input variable', not 'command: not mapped'."""
    import re
    import zipfile

    from onoff_cosim.plant_fmu import ensure_built

    fmu = tmp_path / "RoomNoInputs.fmu"
    with zipfile.ZipFile(ensure_built(ROOM)) as src, zipfile.ZipFile(fmu, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = re.sub(
                    r'\s*<ScalarVariable name="[^"]+" valueReference="\d" causality="input".*?</ScalarVariable>',
                    "",
                    data.decode(),
                )
                for old, new in (("5", "2"), ("6", "3"), ("9", "6"), ("10", "7"), ("11", "8")):  # 3 fewer before
                    text = text.replace(f'<Unknown index="{old}"/>', f'<Unknown index="x{new}"/>')
                    text = text.replace(f'derivative="{old}"', f'derivative="x{new}"')
                data = text.replace('index="x', 'index="').replace('derivative="x', 'derivative="').encode()
            dst.writestr(item, data)
    path = tmp_path / "no-inputs.toml"
    path.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{fmu}"\n[plant.map]\nmeasured = "T_air"\n'
        'state = ["T_air", "T_wall"]\ninitial_state = ["T_air0", "T_wall0"]\n'
    )
    code, _, err = cli("run", str(path), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and "the FMU has no input variable, so nothing can take the ON/OFF command" in err
    assert "command: not mapped" not in err


@pytest.mark.slow
def test_zero_state_nominals_do_not_stop_model_exchange(cli, tmp_path):
    """The room through model exchange: its state nominals are 0 (as a Dymola export's were),
    which made CVode fail ("Initial ewt has component(s) equal to zero"); taken as 1 (said
    once), the run ends where co-simulation's exact step ends, to CVode's tolerance."""
    path = _room_scenario(tmp_path, _model_table(True))
    code, out, err = cli("run", path, "--rrd", str(tmp_path / "cs.rrd"), "--json")
    assert code == 0, err
    exact = np.array(json.loads(out)["final_state"])
    Path(path).write_text(Path(path).read_text().replace("[plant]\n", '[plant]\ninterface = "model-exchange"\n'))
    proc = subprocess.run(  # the plant's child process writes to the real stderr
        [*CLI, "run", path, "--rrd", str(tmp_path / "me.rrd"), "--json"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("state nominals [0.0, 0.0] (not > 0, as FMI requires) are taken as 1") == 1
    np.testing.assert_allclose(json.loads(proc.stdout)["final_state"], exact, rtol=1e-6)


_HELD_START = "[plant.parameters]\nT_air0 = 18.0\nT_wall0 = 17.0\n"  # where the room's own parameters start it


@pytest.mark.slow
def test_start_read_takes_x0_from_the_fmu(tmp_path):
    """A room that starts where its own parameters put it (18 C air, 17 C wall), mapped with no
    initial state, in a scenario whose [noise] x0 is 0: refused as it stands (the x(0) draws
    cannot reach it, and the way out is named); with [plant] start = "read" x(0) is read from
    the FMU (said once), the plan starts there and the run reaches 21 C."""
    from onoff_cosim.plant_fmu import ensure_built

    path = Path(_room_scenario(tmp_path, _model_table(True)))
    text = path.read_text().replace("x0 = [16.0, 16.0]", "x0 = [0.0, 0.0]")
    text = text.replace(str(ROOM), str(ensure_built(ROOM)))  # a bare .fmu: its map names no initial state
    text += _HELD_START + '[plant.map]\ncommand = "heater"\n'
    text += 'disturbance = "draft"\nmeasured = "T_air"\nstate = ["T_air", "T_wall"]\n'
    path.write_text(text)
    proc = subprocess.run([*CLI, "run", str(path), "--rrd", str(tmp_path / "a.rrd")], capture_output=True, text=True)
    assert proc.returncode == 2 and '[plant] start = "read"' in proc.stderr
    path.write_text(text.replace("[plant]\n", '[plant]\nstart = "read"\n'))
    proc = subprocess.run(
        [*CLI, "run", str(path), "--rrd", str(tmp_path / "b.rrd"), "--json"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count('[plant] start = "read": x(0) is T_air = 18, T_wall = 17') == 1
    assert abs(json.loads(proc.stdout)["final_state"][0] - 21.0) < 0.2
    # the model folder itself: its plant.toml maps the initial state, which start = "read" leaves out
    folder = _room_scenario(tmp_path, _model_table(True), name="folder")
    text = Path(folder).read_text().replace("x0 = [16.0, 16.0]", "x0 = [0.0, 0.0]")
    Path(folder).write_text(text.replace("[plant]\n", '[plant]\nstart = "read"\n') + _HELD_START)
    proc = subprocess.run(
        [*CLI, "run", folder, "--rrd", str(tmp_path / "c.rrd"), "--json"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert abs(json.loads(proc.stdout)["final_state"][0] - 21.0) < 0.2
    Path(folder).write_text(Path(folder).read_text() + '[plant.map]\ninitial_state = ["T_air0", "T_wall0"]\n')
    proc = subprocess.run([*CLI, "run", folder, "--rrd", str(tmp_path / "d.rrd")], capture_output=True, text=True)
    assert proc.returncode == 2 and '[plant] start = "read" but [plant.map] names initial_state' in proc.stderr


def test_identify_holds_a_scenario_fit_to_its_model_tolerance(cli, tmp_path):
    """A scenario's fit is held to its [plant] model_tolerance (here 1e-20, below the room's
    exact fit of ~1e-15), a bare FMU's to --max-fit-error: exit 2 with what to try, or printed
    with a warning under --accept-poor-fit (the room's air alone, the wall unseen)."""
    path = _room_scenario(tmp_path, _model_table(True))
    Path(path).write_text(Path(path).read_text().replace("[plant]\n", "[plant]\nmodel_tolerance = 1e-20\n"))
    code, _, err = cli("identify", path, "--json")
    assert code == 2 and "(more than [plant] model_tolerance = 1e-20)" in err and "[plant.inputs], --input" in err
    bare = [
        "identify",
        str(ROOM),
        "--Ts",
        "60",
        "--levels",
        "0,1",
        "--state",
        "T_air",
        "--json",
        "--max-fit-error",
        "1e-6",
    ]
    code, _, err = cli(*bare)
    assert code == 2 and "(more than --max-fit-error 1e-06)" in err and "--accept-poor-fit prints it anyway" in err
    code, out, err = cli(*bare, "--accept-poor-fit")
    assert code == 0 and "(--accept-poor-fit)" in err and json.loads(out)["fit_error"] > 1e-6
