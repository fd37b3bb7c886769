"""One measure of model error for identify and a run's probe (issue 31, item 1): a model
identify accepts is one run accepts, whether the plant starts at an equilibrium, where its
FMU starts ([plant] initial_state = "fixed"), or anywhere; the probe runs before planning."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.controller.model import MOTION_FLOOR, model_error

# The leg's design model (DESIGN.md), and its ON equilibrium x = (I - A)^-1 B 20.
A = np.array([[0.984, 9.795e-5], [-270.343, 0.955]])
B = np.array([[1.273e-4], [2.527]])
W = np.diag([5.3e4, 1.0])
ON_EQUILIBRIUM = np.linalg.solve(np.eye(2) - A, B[:, 0] * 20.0)

#: The leg with its own fixed dynamics (fault 0: none); the built-in leg takes [model]'s.
FAULTY = Path(__file__).resolve().parents[1] / "fmus" / "Faulty"
OFF_MODEL = f'[model]\nA = [[0.984, 9.795e-5], [-250.0, 0.955]]\n[plant]\nfmu = "{FAULTY}"\n'


def test_the_model_error_by_hand():
    """||e||_W over ||motion||_W, or over a tenth of one period's input effect where the
    state barely moves (sqrt(5.3e4 (20 * 1.273e-4)^2 + (20 * 2.527)^2) = 50.57)."""
    delta = float(np.sqrt(W[0, 0] * (20 * 1.273e-4) ** 2 + (20 * 2.527) ** 2))
    e = np.array([0.0, 0.3])
    assert model_error(e, np.array([0.0, 60.0]), W, B, (0.0, 20.0)) == pytest.approx(0.3 / 60.0, rel=1e-12)
    at_rest = model_error(e, np.zeros(2), W, B, (0.0, 20.0))
    assert at_rest == pytest.approx(0.3 / (MOTION_FLOOR * delta), rel=1e-12)
    batch = model_error(np.array([e, 2 * e]), np.zeros((2, 2)), W, B, (0.0, 20.0))
    np.testing.assert_allclose(batch, [at_rest, 2 * at_rest], rtol=1e-12)


def _scenario(tmp_path, body: str, name: str = "s") -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n' + body)
    return str(path)


def test_a_start_at_the_on_equilibrium_is_probed_and_identified_alike(tmp_path, cli):
    """x(0) at the ON equilibrium: over the probe's ON period the leg does not move, which the
    old relative measure divided by (2.54 for the 20-sim spring, 0.0119 here): identify fits it
    (error ~1e-15), run accepts its own model, and both accept the identified one."""
    x0 = ", ".join(repr(float(v)) for v in ON_EQUILIBRIUM)
    path = _scenario(tmp_path, f"[noise]\nx0 = [{x0}]\n", "eq")
    code, out, err = cli("identify", path, "--json")
    assert code == 0, err
    fitted = json.loads(out)
    assert fitted["fit_error"] < 1e-9
    np.testing.assert_allclose(fitted["A"], A, rtol=1e-9, atol=1e-12)
    code, _, err = cli("run", path, "--rrd", str(tmp_path / "eq.rrd"))
    assert code == 0, err


def test_a_model_off_by_a_little_is_refused_by_run_and_identify_fits_the_right_one(tmp_path, cli):
    """[model] A21 = -250 where the Faulty leg has -270.343: from x(0) + one deviation (0.01, 10) it misses
    omega by 20.3 x 0.01 = 0.203 rad/s in a period whose motion is 3.2 rad/s, under the floor
    of 5.06 (a tenth of the input's 50.6): 0.203 / 5.06 = 4.0 %, refused; identify's model runs."""
    path = _scenario(tmp_path, OFF_MODEL, "off")
    code, _, err = cli("run", path, "--rrd", str(tmp_path / "off.rrd"))
    assert code == 2 and "differ by 0.0402 relative" in err, err
    code, out, err = cli("identify", path, "--json")
    assert code == 0, err
    fitted = json.loads(out)
    model = f'[model]\nA = {fitted["A"]}\nB = {[b[0] for b in fitted["B"]]}\n[plant]\nfmu = "{FAULTY}"\n'
    identified = _scenario(tmp_path, model, "fixed-up")
    code, _, err = cli("run", identified, "--rrd", str(tmp_path / "ok.rrd"))
    assert code == 0, err


def test_a_plant_that_starts_where_its_fmu_starts_is_probed_from_there(tmp_path, cli):
    """[plant] initial_state = "fixed" with x0 = (0.05, 0) in [noise]: the leg starts at rest,
    not at 0.05 rad. The probe predicts from the state it reads (0, 0), so the model fits (the
    old probe predicted from x0 and refused: Dymola's Drivetrain read 5.7)."""
    from onoff_cosim.plant_fmu import builtin_fmu

    body = (
        "[noise]\nx0 = [0.05, 0.0]\n"
        f'[plant]\nfmu = "{builtin_fmu("PiezoLeg")}"\ninitial_state = "fixed"\n'
        '[plant.map]\ncommand = "u"\nmeasured = "theta"\nstate = ["theta", "omega"]\ndisturbance = "w"\n'
    )
    path = _scenario(tmp_path, body, "fixed")
    code, out, err = cli("run", path, "--rrd", str(tmp_path / "f.rrd"), "--json")
    assert code == 0, err
    assert json.loads(out)["error"] is None


def test_the_probe_comes_before_the_planning(tmp_path, cli, monkeypatch):
    """A model that does not fit is refused before any planning (one refusal had come after
    134 s of it): the planner is made to fail, and the probe's message is what the user sees."""
    import onoff_cosim.orchestrator.config.plans as plans

    def planning(*_args, **_kwargs):
        raise AssertionError("planned before the probe")

    monkeypatch.setattr(plans, "plan", planning)
    path = _scenario(tmp_path, OFF_MODEL, "early")
    for command in (["run", path, "--rrd", str(tmp_path / "e.rrd"), "--replan"],
                    ["montecarlo", path, "--samples", "4", "--replan", "--out", str(tmp_path / "mc")]):  # fmt: skip
        code, _, err = cli(*command)
        assert code == 2 and "[model] does not fit the plant" in err and "planned before" not in err, err


def test_identify_needs_no_noise_map(tmp_path, cli):
    """A map without a disturbance input or x(0) parameters: run refuses it (the noise would not
    reach the plant) unless the scenario says so; identify fits it (a fit needs no noise)."""
    from onoff_cosim.plant_fmu import builtin_fmu

    body = (
        f'[plant]\nfmu = "{builtin_fmu("PiezoLeg")}"\n'
        '[plant.map]\ncommand = "u"\nmeasured = "theta"\nstate = ["theta", "omega"]\n'
    )
    path = _scenario(tmp_path, body, "quiet")
    code, _, err = cli("run", path, "--rrd", str(tmp_path / "q.rrd"))
    assert code == 2 and "names no disturbance input" in err
    code, out, err = cli("identify", path, "--around", "0.01,0", "--json")
    assert code == 0, err
    np.testing.assert_allclose(json.loads(out)["A"], A, rtol=1e-9, atol=1e-12)
    assert "--around without [plant.map] initial_state cannot move the plant" in err


def test_an_fmu_that_aborts_in_identify_is_a_plant_failure(tmp_path, cli):
    """abort() at t = 1 ms of identify's first run: exit 3 (the plant failed), as in a run."""
    path = _scenario(tmp_path, f'[plant]\nfmu = "{FAULTY}"\n[plant.parameters]\nfault = 3\nfault_time = 1e-3\n', "ab")
    code, _, err = cli("identify", path, "--json")
    assert code == 3, err
    assert "the plant failed: ab failed while it was identified" in err and "SIGABRT" in err


def test_an_fmu_that_ignores_its_start_parameters_is_told_the_ways_out(tmp_path, cli):
    """Mapped x(0) parameters the FMU does not take (fault_time and fault_above here): the
    refusal names initial_state = "fixed" and start = "read"."""
    body = (
        "[noise]\nx0 = [0.02, 0.0]\n"
        f'[plant]\nfmu = "{FAULTY}"\n[plant.map]\ninitial_state = ["fault_time", "fault_above"]\n'
    )
    code, _, err = cli("run", _scenario(tmp_path, body, "ign"), "--rrd", str(tmp_path / "i.rrd"))
    assert code == 2 and "the FMU did not start where it was told" in err
    assert '[plant] initial_state = "fixed"' in err and '[plant] start = "read"' in err


@pytest.mark.parametrize(
    ("measured", "C", "offset"),
    [("theta_neg", [[-1.0, 0.0]], [0.0]), ("theta_sensor", [[0.5, 0.0]], [0.01]), ("omega", [[0.0, 1.0]], [0.0])],
    ids=["negated", "gain-and-bias", "second-state"],
)
def test_identify_writes_c_from_the_measured_output(tmp_path, cli, measured, C, offset):
    """[plant.map] measured is the leg's -theta, a sensor 0.5 theta + 0.01, or omega (the second
    state): identify's C picks it among the states, or is fitted from the samples with the
    output offset it has; --toml writes that C and the offset ([model] output_offset)."""
    body = f'[plant]\nfmu = "{FAULTY}"\n[plant.map]\nmeasured = "{measured}"\n'
    path = _scenario(tmp_path, body, measured)
    code, out, err = cli("identify", path, "--json")
    assert code == 0, err
    got = json.loads(out)
    np.testing.assert_allclose(got["C"], C, atol=1e-9)
    np.testing.assert_allclose(got["output_offset"], offset, atol=1e-9)
    code, out, err = cli("identify", path, "--toml")
    assert code == 0, err
    import tomllib

    table = tomllib.loads(out)["model"]
    np.testing.assert_allclose(table["C"], C, atol=1e-9)
    np.testing.assert_allclose(table.get("output_offset", [0.0]), offset, atol=1e-9)
    assert ("output_offset" in table) == any(offset)


def test_identify_of_a_model_folder_takes_its_measured_output(tmp_path, cli):
    """A model folder whose plant.toml measures the second state (omega): identify of the bare
    folder writes C = [[0, 1]] (it took the first state, whatever plant.toml said)."""
    import shutil

    folder = tmp_path / "Faulty"
    shutil.copytree(FAULTY, folder)
    toml = folder / "plant.toml"
    toml.write_text(toml.read_text().replace('measured = ["theta"]', 'measured = ["omega"]'))
    code, out, err = cli("identify", str(folder), "--json")
    assert code == 0, err
    np.testing.assert_allclose(json.loads(out)["C"], [[0.0, 1.0]], atol=0)


def test_identify_fits_how_the_disturbance_enters(tmp_path, cli):
    """The room's outside temperature mapped as the disturbance: it enters through the wall, so
    Bw is the T_out column of the exact step (Van Loan), not B; --toml writes it."""
    from scipy.linalg import expm

    room = Path(__file__).resolve().parents[1] / "fmus" / "Room"
    Ac = np.array([[-1 / 600, 1 / 600], [1 / 1800, -1 / 1800 - 1 / 3600]])
    Bc = np.array([[0.01, 0.0], [0.0, 1 / 3600]])
    M = expm(np.block([[Ac, Bc], [np.zeros((2, 4))]]) * 60.0)
    Gamma = M[:2, 2:]
    argv = ["identify", str(room), "--Ts", "60", "--levels", "0,1", "--around", "16,16"]
    code, out, err = cli(*argv, "--json")
    assert code == 0, err
    np.testing.assert_allclose(np.ravel(json.loads(out)["Bw"]), Gamma[:, 0], rtol=1e-9)  # the draft: Bw = B
    toml = (room / "plant.toml").read_text()
    assert 'disturbance = "draft"' in toml
    import shutil

    folder = tmp_path / "Room"
    shutil.copytree(room, folder)
    (folder / "plant.toml").write_text(toml.replace('disturbance = "draft"', 'disturbance = "T_out"'))
    code, out, err = cli(*argv[:1], str(folder), *argv[2:], "--toml")
    assert code == 0, err
    import tomllib

    np.testing.assert_allclose(tomllib.loads(out)["model"]["Bw"], Gamma[:, 1], rtol=1e-9)


def test_a_wrong_bw_is_refused_by_the_probe(tmp_path, cli):
    """[model] Bw = 0 where the leg's disturbance enters with the command (Bw = B): the probe's
    third period, ON with w = sqrt(Q), misses by B sqrt(10) (W-norm 8.0) in a period that moves
    the state by 50.6: 0.158, refused."""
    body = f'[model]\nBw = [0.0, 0.0]\n[plant]\nfmu = "{FAULTY}"\n'
    code, _, err = cli("run", _scenario(tmp_path, body, "bw"), "--rrd", str(tmp_path / "bw.rrd"))
    assert code == 2 and "differ by 0.158 relative" in err, err


def test_the_command_mapped_as_the_disturbance_is_refused(tmp_path, cli):
    body = f'[plant]\nfmu = "{FAULTY}"\n[plant.map]\ndisturbance = "u"\n'
    code, _, err = cli("run", _scenario(tmp_path, body, "twice"), "--rrd", str(tmp_path / "t.rrd"))
    assert code == 2 and "[plant.map] command and [plant.map] disturbance both map 'u'" in err, err
