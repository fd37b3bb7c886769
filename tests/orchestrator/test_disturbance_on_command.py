"""``[plant.map] disturbance = "command"`` (issue 31, item 6): the disturbance draws ride on the
command's level, for a plant whose only input is the command. The test room adds its draft to
its heater (tests/fmus/Room/model.c: heater + draft drive the air), so riding on the heater is
the draft input by another way: the same run, bit for bit, and identify's Bw is B."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.linalg import expm

ROOM = Path(__file__).resolve().parents[1] / "fmus" / "Room"
# the room's physics (tests/fmus/Room/model.c): inputs [heater + draft, T_out]
AC = np.array([[-1 / 600, 1 / 600], [1 / 1800, -1 / 1800 - 1 / 3600]])
BC = np.array([[0.01, 0.0], [0.0, 1 / 3600]])


def _scenario(tmp_path, disturbance: str, name: str) -> str:
    """The room steered from 16 C to 21 C with its exact model (Van Loan's step over 60 s)."""
    M = expm(np.block([[AC, BC], [np.zeros((2, 4))]]) * 60.0)
    Phi, Gamma = M[:2, :2], M[:2, 2:]
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in Phi)
    B, d = (", ".join(repr(float(v)) for v in col) for col in (Gamma[:, 0], 16.0 * Gamma[:, 1]))
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f"[model]\nTs = 60.0\nA = [{rows}]\nB = [{B}]\nC = [[1.0, 0.0]]\noffset = [{d}]\n"
        "[input]\nlevels = [0.0, 1.0]\n[noise]\nQ = 0.0004\nR = 0.01\nP0 = [[0.25, 0.0], [0.0, 0.25]]\n"
        "x0 = [16.0, 16.0]\n[task]\nN = 40\nxd = [21.0, 17.5]\nW = [[1.0, 0.0], [0.0, 0.001]]\n"
        f'[sensing]\nmeasurements = 1\n[planning]\nobjective = "paper"\n[plant]\nfmu = "{ROOM}"\n'
        f'[plant.map]\ndisturbance = "{disturbance}"\n'
    )
    return str(path)


def test_the_draws_on_the_command_run_as_they_do_on_the_draft(tmp_path, cli):
    runs = {}
    for way in ("draft", "command"):
        argv = ["run", _scenario(tmp_path, way, way), "--seed", "7", "--rrd", str(tmp_path / f"{way}.rrd"), "--json"]
        code, out, err = cli(*argv)
        assert code == 0, err
        runs[way] = json.loads(out)
    assert runs["command"]["final_state"] == runs["draft"]["final_state"]
    assert runs["command"]["cost"] == runs["draft"]["cost"]


def test_identify_fits_bw_equal_to_b_on_the_command(tmp_path, cli):
    import shutil

    folder = tmp_path / "Room"
    shutil.copytree(ROOM, folder)
    toml = folder / "plant.toml"
    toml.write_text(toml.read_text().replace('disturbance = "draft"', 'disturbance = "command"'))
    code, out, err = cli("identify", str(folder), "--Ts", "60", "--levels", "0,1", "--json")
    assert code == 0, err
    got = json.loads(out)
    np.testing.assert_allclose(got["Bw"], got["B"], rtol=1e-9)


def test_the_command_mapped_as_the_disturbance_is_refused_naming_both_keys(tmp_path, cli):
    code, _, err = cli("run", _scenario(tmp_path, "heater", "twice"), "--rrd", str(tmp_path / "t.rrd"))
    assert code == 2, err
    assert "[plant.map] command and [plant.map] disturbance both map 'heater'" in err
    assert 'disturbance = "command"' in err


def test_the_draws_on_a_boolean_command_are_refused(tmp_path, cli):
    faulty = ROOM.parent / "Faulty"
    path = tmp_path / "bool.toml"
    path.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{faulty}"\n[plant.map]\ndisturbance = "command"\n'
    )
    code, _, err = cli("run", str(path), "--rrd", str(tmp_path / "b.rrd"))
    assert code == 2 and "the command input 'u' is Boolean" in err, err
