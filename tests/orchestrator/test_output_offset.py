"""A sensor with an offset (issue 31, item 5): ``[model] output_offset`` d_y, y = C x + d_y + v
(eq. 2 with an affine output). The test leg (tests/fmus/Faulty) has a sensor ``theta_sensor`` =
0.5 theta + 0.01: identify fits C = [[0.5, 0]] and d_y = 0.01 from a bare FMU or from a scenario
without [model]; run on the FMU and on the design model agree; the exported controller subtracts
d_y as the Python one does; a plan made for another offset is refused."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.controller.model import ModelError

FAULTY = Path(__file__).resolve().parents[1] / "fmus" / "Faulty"
# the leg's design model (DESIGN.md): the Faulty FMU's fixed dynamics at Ts = 1e-4 s
A = np.array([[0.984, 9.795e-5], [-270.343, 0.955]])
B = np.array([1.273e-4, 2.527])
SENSOR_C, SENSOR_OFFSET = [[0.5, 0.0]], [0.01]  # tests/fmus/Faulty/model.c: 0.5 * x[0] + 0.01

# paper-smsu's tables without [model]: what a user writes before identifying
NO_MODEL = f"""[input]
levels = [0.0, 20.0]
[noise]
Q = 10.0
R = 2.5e-5
P0 = [[1e-4, 0.0], [0.0, 100.0]]
[task]
N = 25
xd = [0.1, 0.0]
W = [[5.3e4, 0.0], [0.0, 1.0]]
[sensing]
measurements = 1
[plant]
fmu = "{FAULTY}"
[plant.map]
measured = "theta_sensor"
"""


def test_identify_a_bare_fmu_fits_c_the_output_offset_and_bw(cli):
    """--measured theta_sensor --disturbance w on the bare folder: C and d_y of the sensor, and
    Bw = B (the leg's w is a voltage on the drive: 20 u + w), to rounding."""
    argv = ["identify", str(FAULTY), "--measured", "theta_sensor", "--disturbance", "w"]
    code, out, err = cli(*argv, "--json")
    assert code == 0, err
    got = json.loads(out)
    np.testing.assert_allclose(got["C"], SENSOR_C, atol=1e-9)
    np.testing.assert_allclose(got["output_offset"], SENSOR_OFFSET, atol=1e-9)
    np.testing.assert_allclose(np.ravel(got["Bw"]), B, rtol=1e-6)
    code, _, err = cli("identify", str(FAULTY), "--measured", "no_such_output")
    assert code == 2 and "no_such_output" in err


@pytest.mark.slow
def test_identify_makes_the_missing_model_and_run_agrees_on_the_fmu_and_the_design_model(tmp_path, cli):
    """A scenario without [model]: run refuses it naming identify; identify accepts it (Ts
    1e-4 s by default) and prints a [model] whose A is the leg's and whose C and output_offset
    are the sensor's; with it, run on the FMU and on the design model make the same decisions
    and end in the same state (the leg is the design model exactly), the measurement accepted."""
    bare = tmp_path / "bare.toml"
    bare.write_text(NO_MODEL)
    code, _, err = cli("run", bare, "--plant", "discrete")
    assert code == 2 and "[model]" in err and "onoff-cosim identify SCENARIO --toml" in err
    code, out, err = cli("identify", bare, "--toml")
    assert code == 0, err
    table = tomllib.loads(out)["model"]
    np.testing.assert_allclose(table["A"], A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(table["C"], SENSOR_C, atol=1e-9)
    np.testing.assert_allclose(table["output_offset"], SENSOR_OFFSET, atol=1e-9)
    full = tmp_path / "full.toml"
    full.write_text(out + "\n" + NO_MODEL)
    plan = tmp_path / "plan.json"
    code, _, err = cli("schedule", full, "--out", plan)
    assert code == 0, err
    import pyarrow.parquet as pq

    runs, series = {}, {}
    for leg in ("fmu", "discrete"):
        code, out, err = cli("run", full, "--plant", leg, "--plan", plan, "--json", "--rrd", tmp_path / f"{leg}.rrd")
        assert code == 0, err
        runs[leg] = json.loads(out)
        series[leg] = pq.read_table(runs[leg]["timeseries"]).to_pydict()
    fmu, discrete = runs["fmu"], runs["discrete"]
    assert series["fmu"]["command"] == series["discrete"]["command"]
    sensor = [c for c in series["fmu"] if c.startswith("sensor_") and not c.endswith("_J")]
    assert len(sensor) == 1 and np.isfinite(np.array(series["fmu"][sensor[0]], dtype=float)).sum() == 1
    for column in sensor + ["theta_estimate", "omega_estimate"]:
        np.testing.assert_allclose(
            np.array(series["fmu"][column], dtype=float), np.array(series["discrete"][column], dtype=float),
            rtol=1e-7, atol=1e-9, equal_nan=True,
        )  # fmt: skip
    np.testing.assert_allclose(fmu["final_state"], discrete["final_state"], rtol=1e-7, atol=1e-9)
    assert fmu["cost"] == pytest.approx(discrete["cost"], rel=1e-6)


def test_the_probe_refuses_a_model_without_the_sensors_offset(tmp_path, cli):
    """C = [[0.5, 0]] without output_offset on the leg's sensor: it reads 0.01 more than C x,
    which run's probe refuses before planning, naming output_offset and identify."""
    path = tmp_path / "s.toml"
    body = f'[plant]\nfmu = "{FAULTY}"\n[plant.map]\nmeasured = "theta_sensor"\n[model]\nC = [[0.5, 0.0]]\n'
    path.write_text('[scenario]\nextends = "paper-smsu"\n' + body + "[noise]\nR = 2.5e-5\n")
    code, _, err = cli("run", path, "--rrd", tmp_path / "r.rrd")
    assert code == 2 and "output_offset" in err and "identify SCENARIO --toml" in err and "plus 0.01" in err


def test_a_plan_for_one_output_offset_is_refused_for_another(tmp_path, cli):
    """A plan file made for output_offset = 0 is refused for 0.1 (the innovations it gates
    differ), and one made for 0.1 is taken."""
    paths = {}
    for d in (0.0, 0.1):
        paths[d] = tmp_path / f"s{d}.toml"
        model = f"[model]\nC = [[0.5, 0.0]]\noutput_offset = [{d}]\n[noise]\nR = 2.5e-5\n"
        paths[d].write_text('[scenario]\nextends = "paper-smsu"\n' + model)
        code, _, err = cli("schedule", paths[d], "--out", tmp_path / f"p{d}.json")
        assert code == 0, err
    code, _, err = cli("run", paths[0.1], "--plant", "discrete", "--plan", tmp_path / "p0.0.json")
    assert code == 2 and "output_offset" in err
    argv = ["run", paths[0.1], "--plant", "discrete", "--rrd", tmp_path / "r.rrd", "--plan"]
    code, _, err = cli(*argv, tmp_path / "p0.1.json")
    assert code == 0, err


def test_an_output_offset_of_the_wrong_size_is_named(tmp_path, cli):
    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n[model]\noutput_offset = [0.1, 0.2]\n')
    code, _, err = cli("schedule", path)
    assert code == 2 and "[model]" in err and "output_offset" in err and "one per row of C" in err


def test_the_model_output_and_the_innovation_carry_the_offset(paper_model):
    """DesignModel.output is C x + d_y, and the filter's innovation y - C x - d_y: the same
    estimate from y + d_y with the offset as from y without it."""
    from onoff_cosim.controller.kalman import IntermittentKalmanFilter as KalmanFilter

    paper_model = paper_model()
    m = paper_model.with_(output_offset=[0.1])
    x = np.array([0.02, 3.0])
    np.testing.assert_allclose(m.output(x), [0.12], rtol=0, atol=1e-15)
    plain, offset = KalmanFilter(paper_model), KalmanFilter(m)
    plain.correct([0.03])
    offset.correct([0.13])
    np.testing.assert_allclose(offset.x, plain.x, rtol=0, atol=1e-12)
    with pytest.raises(ModelError, match="output_offset"):
        paper_model.with_(output_offset=[0.1, 0.2])
    assert paper_model.with_(C=np.eye(2), R=1e-4 * np.eye(2)).output_offset.shape == (2,)  # a zero one follows C


def test_a_lookup_tables_intervals_move_with_the_offset(paper_model):
    """The lookup table partitions the measured value: with d_y every breakpoint moves by d_y
    (the same draws, shifted), the tails stay, and the table's fingerprint changes."""
    from onoff_cosim.controller.lut import build_lookup_table, plan_fingerprint
    from onoff_cosim.controller.openloop import open_loop_plan

    paper_model = paper_model()
    bits = open_loop_plan(paper_model).bits
    plain = build_lookup_table(paper_model, bits, 16, 16, samples=200)
    moved = build_lookup_table(paper_model.with_(output_offset=[0.25]), bits, 16, 16, samples=200)
    np.testing.assert_allclose(moved.breakpoints, np.asarray(plain.breakpoints) + 0.25, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(moved.sequences, plain.sequences)
    assert plan_fingerprint(paper_model, bits, 16, 16) != plan_fingerprint(
        paper_model.with_(output_offset=[0.25]), bits, 16, 16
    )


@pytest.mark.slow
@pytest.mark.parametrize("version", ["fmi3"])
def test_the_exported_controller_subtracts_the_offset_as_the_python_one_does(tmp_path, paper_model, version):
    """paper-smsu's leg measured through a sensor 0.5 theta + 0.1 (R scaled by 0.25, the same
    sensor in theta): the exported controller (C, as a controller FMU) and OnlineController
    on the design model make the same decisions and estimates on 8 seeds, and every
    measurement passes the gate (an innovation 0.1 off would fail it: its spread is ~0.005)."""
    from onoff_cosim.controller.noise import draw_noise
    from onoff_cosim.controller.online import OnlineController
    from onoff_cosim.orchestrator.config.plans import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario
    from onoff_cosim.orchestrator.export.controller import ControllerPlan
    from onoff_cosim.orchestrator.export.package import export_controller
    from onoff_cosim.orchestrator.sim.controllerfmu import FMUController
    from onoff_cosim.orchestrator.sim.loop import run_closed_loop
    from onoff_cosim.orchestrator.sim.observers import RunObserver
    from onoff_cosim.orchestrator.sim.plant import DiscretePlant

    path = tmp_path / "sensor.toml"
    path.write_text(
        '[scenario]\nextends = "paper-smsu"\n[model]\nC = [[0.5, 0.0]]\noutput_offset = [0.1]\n[noise]\nR = 2.5e-5\n'
    )
    scenario = load_scenario(path)
    model = scenario.model
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=False, progress=False)
    bits, times, updates = p.open_loop.bits, p.measurement_times, p.updates.times
    out = export_controller(tmp_path / "out", "sensor", ControllerPlan(model, bits, times, updates), about={})
    source = (Path(out["out"]) / "sensor_plan.c").read_text()
    assert "output_offset" in source
    python = OnlineController(model, bits, times, updates)
    fmu = FMUController(Path(out["out"]) / out["fmus"][version], model, bits, times, updates)
    try:
        for seed in range(8):
            draws = draw_noise(model, np.random.default_rng([7, seed]))
            a = run_closed_loop(DiscretePlant(model), python, draws, RunObserver())
            assert python.rejected == 0, seed
            b = run_closed_loop(DiscretePlant(model), fmu, draws, RunObserver())
            assert [s.bit for s in a.steps] == [s.bit for s in b.steps], seed
            for sa, sb in zip(a.steps, b.steps, strict=True):
                np.testing.assert_allclose(sb.estimate, sa.estimate, rtol=1e-9, atol=1e-12)
                if sa.updated:
                    assert sb.tail_cost == pytest.approx(sa.tail_cost, rel=1e-9, abs=1e-9)
            np.testing.assert_allclose(b.final_state, a.final_state, rtol=1e-9, atol=1e-12)
    finally:
        fmu.close()
