"""A plant at an operating point (tests/fmus/Room: a room at 16 C, its wall driven by the outside
temperature): identify fits x+ = A x + B u + d exactly, with d the outside temperature's zero-order
hold; run steers the room to its target with that model, and refuses the model without d."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from onoff_cosim.orchestrator.cli.main import main

ROOM = Path(__file__).resolve().parents[1] / "fmus" / "Room"
# the room's physics (tests/fmus/Room/model.c): inputs [heater + draft, T_out]
AC = np.array([[-1 / 600, 1 / 600], [1 / 1800, -1 / 1800 - 1 / 3600]])
BC = np.array([[0.01, 0.0], [0.0, 1 / 3600]])
TS = 60.0


def _zoh():
    """Phi and Gamma of the exact step over Ts (Van Loan's block exponential)."""
    M = expm(np.block([[AC, BC], [np.zeros((2, 4))]]) * TS)
    return M[:2, :2], M[:2, 2:]


def _run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_identify_fits_the_offset_of_the_outside_temperature(capsys):
    Phi, Gamma = _zoh()
    code, out, err = _run(capsys, "identify", str(ROOM), "--Ts", "60", "--levels", "0,1", "--around", "16,16", "--json")
    assert code == 0, err
    got = json.loads(out)
    np.testing.assert_allclose(got["A"], Phi, rtol=1e-9)
    np.testing.assert_allclose(np.ravel(got["B"]), Gamma[:, 0], rtol=1e-9)
    np.testing.assert_allclose(got["offset"], 16.0 * Gamma[:, 1], rtol=1e-9)
    assert got["fit_error"] < 1e-12 and got["around"] == [16.0, 16.0]


def test_identify_toml_pastes_into_a_scenario(capsys, tmp_path):
    code, out, err = _run(capsys, "identify", str(ROOM), "--Ts", "60", "--levels", "0,1", "--toml")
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


def _model_table(offset: bool) -> str:
    Phi, Gamma = _zoh()
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in Phi)
    B, d = (", ".join(repr(float(v)) for v in col) for col in (Gamma[:, 0], 16.0 * Gamma[:, 1]))
    table = f"[model]\nTs = 60.0\nA = [{rows}]\nB = [{B}]\nC = [[1.0, 0.0]]\n"
    return table + (f"offset = [{d}]\n" if offset else "")


def test_the_closed_loop_steers_the_room_to_its_target(capsys, tmp_path):
    """From 16 C to 21 C in 40 minutes with one measurement: the final air temperature within
    0.2 C of the target (the plan predicts an expected cost of 0.0074, 0.09 C rms; without the
    measurement 0.069, 0.26 C rms), and a cost of that order."""
    code, out, err = _run(
        capsys, "run", _room_scenario(tmp_path, _model_table(True)), "--rrd", str(tmp_path / "r.rrd"), "--json"
    )
    assert code == 0, err
    got = json.loads(out)
    assert abs(got["final_state"][0] - 21.0) < 0.2 and got["cost"] < 0.04


def test_without_the_offset_the_model_probe_refuses_the_room(capsys, tmp_path):
    path = _room_scenario(tmp_path, _model_table(False), name="room-linear")
    code, out, err = _run(capsys, "run", path, "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and "[model] does not fit the plant" in err
