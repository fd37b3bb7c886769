"""FMI 1.0 plants through FMPy (issue 31, item 3): the test room (tests/fmus/Room, its FMI 1.0
description in fmi1/) as an FMI 1.0 co-simulation FMU, and the same binary described as FMI 1.0
model exchange. identify recovers the exact step of the room's ODE (Van Loan), a run agrees with
the discrete model it was identified as, and the map is checked in FMI 1.0's own terms."""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

ROOM = Path(__file__).resolve().parents[1] / "fmus" / "Room"
# the room's physics (tests/fmus/Room/model.c): inputs [heater + draft, T_out]
AC = np.array([[-1 / 600, 1 / 600], [1 / 1800, -1 / 1800 - 1 / 3600]])
BC = np.array([[0.01, 0.0], [0.0, 1 / 3600]])
M = expm(np.block([[AC, BC], [np.zeros((2, 4))]]) * 60.0)
PHI, GAMMA = M[:2, :2], M[:2, 2:]
MAP = ["--command", "heater", "--state", "T_air,T_wall", "--initial-state", "T_air0,T_wall0"]


@pytest.fixture(scope="module")
def room1(tmp_path_factory):
    """The FMI 1.0 co-simulation FMU built from the room's sources, and the same archive whose
    description lacks <Implementation>: FMI 1.0 model exchange (the binary exports both APIs)."""
    from onoff_cosim.plant_fmu import ensure_built

    cs = ensure_built(ROOM, fmi_version=1)
    me = tmp_path_factory.mktemp("fmi1") / "RoomME.fmu"
    with zipfile.ZipFile(cs) as src, zipfile.ZipFile(me, "w") as out:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb"\s*<Implementation>.*</Implementation>", b"", data, flags=re.S)
            out.writestr(item, data)
    return {"co-simulation": cs, "model-exchange": me}


@pytest.mark.parametrize(("interface", "rtol"), [("co-simulation", 1e-9), ("model-exchange", 1e-5)])
def test_identify_recovers_the_exact_step(room1, cli, interface, rtol):
    """A and B the room's Phi and Gamma over 60 s, the offset the outside temperature's 16 C
    through the wall; model exchange through CVode at the FMU's tolerance 1e-8 (its state
    nominals are 0, taken as 1: an absolute tolerance of 1e-8 on states near 16)."""
    argv = ["identify", str(room1[interface]), "--Ts", "60", "--levels", "0,1", *MAP, "--around", "16,16"]
    code, out, err = cli(*argv, "--json")
    assert code == 0, err
    got = json.loads(out)
    for key, want in (("A", PHI), ("B", GAMMA[:, :1]), ("offset", 16.0 * GAMMA[:, 1])):
        np.testing.assert_allclose(got[key], want, rtol=rtol, atol=rtol * np.abs(want).max(), err_msg=key)


def _scenario(tmp_path, fmu: Path) -> str:
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in PHI)
    B, d = (", ".join(repr(float(v)) for v in col) for col in (GAMMA[:, 0], 16.0 * GAMMA[:, 1]))
    path = tmp_path / "room1.toml"
    path.write_text(
        f"[model]\nTs = 60.0\nA = [{rows}]\nB = [{B}]\nC = [[1.0, 0.0]]\noffset = [{d}]\n"
        "[input]\nlevels = [0.0, 1.0]\n[noise]\nQ = 0.0004\nR = 0.01\nP0 = [[0.25, 0.0], [0.0, 0.25]]\n"
        "x0 = [16.0, 16.0]\n[task]\nN = 40\nxd = [21.0, 17.5]\nW = [[1.0, 0.0], [0.0, 0.001]]\n"
        f'[sensing]\nmeasurements = 1\n[planning]\nobjective = "paper"\n[plant]\nfmu = "{fmu}"\n'
        '[plant.map]\ncommand = "heater"\ndisturbance = "draft"\nmeasured = ["T_air"]\n'
        'state = ["T_air", "T_wall"]\ninitial_state = ["T_air0", "T_wall0"]\n'
    )
    return str(path)


def test_a_run_agrees_with_the_discrete_model(room1, tmp_path, cli):
    """The closed loop on the FMI 1.0 co-simulation FMU and on the discrete model, the same draws
    (seed 5): the same final state to rounding, the same cost."""
    scenario = _scenario(tmp_path, room1["co-simulation"])
    got = {}
    for plant in ("fmu", "discrete"):
        argv = ["run", scenario, "--plant", plant, "--seed", "5", "--rrd", str(tmp_path / f"{plant}.rrd"), "--json"]
        code, out, err = cli(*argv)
        assert code == 0, err
        got[plant] = json.loads(out)
    np.testing.assert_allclose(got["fmu"]["final_state"], got["discrete"]["final_state"], rtol=1e-9)
    np.testing.assert_allclose(got["fmu"]["cost"], got["discrete"]["cost"], rtol=1e-6, atol=1e-12)


def test_the_map_is_checked_in_fmi1_terms(room1):
    """FMI 1.0 says causality internal and variability parameter; a wrong map is told so."""
    from onoff_cosim.plant_fmu import VariableRole, check_variables, inspect_fmu

    info = inspect_fmu(room1["co-simulation"])
    assert info.fmi_version == "1.0" and info.variable("T_air0").start_settable
    problems = check_variables(
        info,
        [
            VariableRole("[plant.map] command", "T_air0", ("input",)),
            VariableRole("[plant.map] initial_state", "T_air", ("parameter",), ("real",), start_settable=True),
            VariableRole("[plant.map] command", "der(T_air)", ("input",)),
        ],
    )
    assert problems == [
        "[plant.map] command: 'T_air0' has variability 'parameter', needs causality 'input'",
        "[plant.map] initial_state: 'T_air' has causality 'output' and no start value, needs variability "
        "'parameter' (or a variable with a start value, which FMI 1.0 lets be set)",
        "[plant.map] command: 'der(T_air)' has causality 'internal', needs causality 'input'",
    ]


@pytest.mark.slow
@pytest.mark.parametrize("interface", ["co-simulation", "model-exchange"])
def test_a_campaign_agrees_with_the_discrete_model(room1, tmp_path, cli, interface):
    """montecarlo on each FMI 1.0 interface and on the discrete model, the same 8 samples: the
    same mean cost (co-simulation to rounding; model exchange within CVode's 1e-8)."""
    scenario = _scenario(tmp_path, room1[interface])
    got = {}
    for plant in ("fmu", "discrete"):
        argv = ["montecarlo", scenario, "--plant", plant, "--samples", "8", "--quiet", "--json"]
        code, out, err = cli(*argv, "--out", str(tmp_path / f"mc-{plant}"))
        assert code == 0, err
        got[plant] = json.loads(out)["mean_cost"]
    rtol = 1e-7 if interface == "co-simulation" else 1e-3
    np.testing.assert_allclose(got["fmu"], got["discrete"], rtol=rtol)
