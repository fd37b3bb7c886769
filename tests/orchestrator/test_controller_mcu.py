"""The exported controller as a firmware runs it (issue 32): its API under a fuzz of call
patterns with the sanitizers on, single precision (no double, the cost of the double one),
the node budget (the Python controller stops at the C solver's tail), checked measurements.

One small export a precision, built once: paper-smsu with a table of 4 inputs (a head of 5
inputs to search at its update at 16) and a budget of 6 nodes, so that budget hits happen."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.controller.kalman import covariance_history
from onoff_cosim.controller.model import ModelError
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import OnlineController
from onoff_cosim.orchestrator.config.plans import scenario_plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.errors import UserError
from onoff_cosim.orchestrator.export.controller import ControllerPlan
from onoff_cosim.orchestrator.export.package import export_controller
from onoff_cosim.orchestrator.export.tails import C_FLAGS, compiler
from onoff_cosim.orchestrator.sim.loop import run_closed_loop
from onoff_cosim.orchestrator.sim.observers import RunObserver
from onoff_cosim.orchestrator.sim.plant import DiscretePlant

DATA = Path(__file__).resolve().parents[1] / "data"
TABLE_BITS, BUDGET = 4, 6
SOURCES = ("onoff_controller.c", "onoff_tail.c", "paper_smsu_plan.c")


@pytest.fixture(scope="module")
def smsu(tmp_path_factory):
    """paper-smsu's plan and its exports in double and single precision (C only)."""
    scenario = load_scenario("paper-smsu")
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=False, progress=False)
    root, out = tmp_path_factory.mktemp("mcu"), {}
    for precision in ("double", "single"):
        plan = ControllerPlan(
            scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times, table_bits=TABLE_BITS,
            precision=precision, node_budget=BUDGET,
        )  # fmt: skip
        out[precision] = export_controller(root / precision, "paper-smsu", plan, about={}, fmus=False)
    return scenario, p, out


def _build(folder: Path, main: Path, exe: Path, *flags: str) -> Path:
    plan = ('-DPLAN_H="paper_smsu_plan.h"', "-DPLAN=paper_smsu_plan")
    command = [compiler(), *C_FLAGS, *flags, "-I", str(folder), *plan]
    subprocess.run([*command, "-o", str(exe), str(main), *(str(folder / s) for s in SOURCES), "-lm"], check=True)
    return exe


@pytest.mark.parametrize("precision", ["double", "single"])
def test_a_fuzz_of_call_patterns_under_asan_and_ubsan(smsu, precision, tmp_path):
    """~10,000 calls: in order, repeated, out of order, negative, past N, resyncs; y NaN,
    +-inf, 1e308 (float's largest in single), -1e6, a denormal; NULL controller, bit, y. Each
    status is the one the API defines, the bit OFF on every error, a failed call leaves the
    struct byte for byte (memcmp), a bad y at a measurement is rejected and never corrected
    with, the estimate stays finite, no solve exceeds its budget; no sanitizer report."""
    folder = Path(smsu[2][precision]["out"])
    sanitize = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1")
    exe = _build(folder, DATA / "controller_fuzz.c", tmp_path / "fuzz", *sanitize)
    proc = subprocess.run([str(exe), "400"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    counts = {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", proc.stdout)}
    assert counts["calls"] > 5000 and counts["plan"] == 0
    for exercised in ("ok", "step", "horizon", "null", "rejected", "budget_hit", "resync"):
        assert counts[exercised] > 0, (exercised, proc.stdout)


def test_the_single_export_holds_no_double_and_compiles_with_every_warning(smsu, tmp_path):
    """No `double` in any C file of the single export; each compiles with -Wdouble-promotion
    -Wconversion -Werror (and the firmware loop example_main.c with them); the double export
    carries its compile-time check that double is 64 bits."""
    single, double = (Path(smsu[2][p]["out"]) for p in ("single", "double"))
    files = sorted(single.glob("*.[ch]"))
    assert {f.name for f in files} >= {*SOURCES, "example_main.c", "onoff_config.h", "onoff_tail.h"}
    assert [f.name for f in files if "double" in f.read_text()] == []
    strict = ("-Wdouble-promotion", "-Wconversion", "-Wshadow")
    for source in [*SOURCES, "example_main.c"]:
        command = [compiler(), *C_FLAGS, *strict, "-c", "-I", str(single), str(single / source)]
        subprocess.run([*command, "-o", str(tmp_path / "x.o")], check=True)
    assert "typedef float onoff_real;" in (single / "onoff_config.h").read_text()
    config = (double / "onoff_config.h").read_text()
    assert "sizeof(double) == 8" in config and "typedef double onoff_real;" in config


def test_example_main_runs_the_plan(smsu, tmp_path):
    """The generated firmware loop compiles with the export and runs the horizon (exit 0)."""
    folder = Path(smsu[2]["double"]["out"])
    sources = [str(folder / s) for s in ("example_main.c", *SOURCES)]
    exe = tmp_path / "example"
    subprocess.run([compiler(), *C_FLAGS, "-I", str(folder), "-o", str(exe), *sources], check=True)
    assert subprocess.run([str(exe)], timeout=30).returncode == 0


def _c_loop(folder: Path, model, draws, exe: Path) -> np.ndarray:
    """The final states of the C controller's closed loops on the design model (controller_loop.c)."""
    S, N = draws.x0.shape[0], model.N
    head = [S, model.n_states, model.Bw.shape[1], model.n_outputs, N]
    numbers = [model.A, model.B[:, 0], model.offset, model.Bw, model.C]
    for s in range(S):  # x(0), then w(k) and v(k) of each step
        numbers += [draws.x0[s], np.hstack([draws.w[s], draws.v[s]])]
    text = " ".join(map(str, head)) + "\n" + " ".join(float(v).hex() for a in numbers for v in np.ravel(a))
    proc = subprocess.run([str(exe)], input=text, capture_output=True, text=True, timeout=60, check=True)
    return np.array([[float.fromhex(v) for v in line.split()] for line in proc.stdout.splitlines()])


def test_single_precision_costs_what_double_does_and_the_budget_is_pythons(smsu, tmp_path):
    """30 seeds of paper-smsu's closed loop on its design model with the C controllers (6-node
    budget): the double one ends where OnlineController with the same budget does (the C
    solver's node order in Python: the same tails), and some of its updates did stop at the
    budget; the single one's mean cost is within 1 % of the double one's."""
    scenario, p, out = smsu
    model = scenario.model
    draws = draw_noise(model, np.random.default_rng(2026), samples=30)
    finals = {}
    for precision in ("double", "single"):
        exe = _build(Path(out[precision]["out"]), DATA / "controller_loop.c", tmp_path / f"loop-{precision}")
        finals[precision] = _c_loop(Path(out[precision]["out"]), model, draws, exe)
    python = OnlineController(
        model, p.open_loop.bits, p.measurement_times, p.updates.times, node_budget=BUDGET, table_bits=TABLE_BITS
    )
    one, hits = type(draws), 0
    for s in range(30):
        res = run_closed_loop(DiscretePlant(model), python, one(draws.x0[s], draws.w[s], draws.v[s]), RunObserver())
        np.testing.assert_allclose(finals["double"][s], res.final_state, rtol=1e-9, atol=1e-12)
        hits += any(step.budget_hit for step in res.steps)
    assert hits > 0
    cost = {k: float(np.mean(model.weighted_cost(v - model.xd))) for k, v in finals.items()}
    assert cost["single"] == pytest.approx(cost["double"], rel=0.01)


def test_a_bad_measurement_is_rejected_as_a_missed_one(smsu):
    """y = NaN, inf, 1e308 and -1e6 at paper-smsu's measurement (16): rejected (counted), the
    estimate left as with no measurement (y=None, counted as missed), the step's covariance
    P(16/15) (uncorrected); a y within the gate corrects."""
    scenario, p, _ = smsu
    model = scenario.model
    c = OnlineController(model, p.open_loop.bits, p.measurement_times, p.updates.times)

    def at_16(y):
        c.reset()
        for k in range(16):
            c.step(k)
        return c.step(16, y), c.rejected, c.missed

    skipped, rejected, missed = at_16(None)
    assert (rejected, missed) == (0, 1) and not skipped.measured
    prior = covariance_history(model, p.measurement_times).prior[16]
    np.testing.assert_array_equal(skipped.covariance, prior)
    for bad in (np.nan, np.inf, 1e308, -1e6):
        step, rejected, missed = at_16(np.array([bad]))
        assert (rejected, missed, step.measured) == (1, 0, False) and step.rejected
        np.testing.assert_array_equal(step.estimate, skipped.estimate)
        assert step.bit == skipped.bit and step.tail_cost == skipped.tail_cost
    good, rejected, _ = at_16(model.C @ skipped.estimate + 0.01)
    assert rejected == 0 and good.measured and not np.array_equal(good.estimate, skipped.estimate)
    with pytest.raises(ModelError, match="gate"):
        OnlineController(model, p.open_loop.bits, p.measurement_times, p.updates.times, gate=0.0)


def test_the_gate_is_a_sensing_key(tmp_path):
    """[sensing] gate reaches the controller; 0 or a string is refused naming the file and key."""
    from onoff_cosim.orchestrator.config.tables import ScenarioError

    good = tmp_path / "g.toml"
    good.write_text('[scenario]\nextends = "paper-smsu"\n[sensing]\ngate = 4.5\n')
    assert load_scenario(str(good)).sensing.gate == 4.5
    for bad in ("0.0", '"six"'):
        path = tmp_path / "b.toml"
        path.write_text(f'[scenario]\nextends = "paper-smsu"\n[sensing]\ngate = {bad}\n')
        with pytest.raises(ScenarioError, match=r"b\.toml: \[sensing\] gate"):
            load_scenario(str(path))


def test_export_options_are_checked(smsu, tmp_path):
    """--precision and --node-budget outside their ranges: a UserError, nothing written."""
    scenario, p, _ = smsu
    args = (scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times)
    for kwargs in ({"precision": "half"}, {"node_budget": -1}, {"node_budget": 1 << 40}):
        with pytest.raises(UserError):
            export_controller(tmp_path / "x", "x", ControllerPlan(*args, **kwargs), about={}, fmus=False)
    assert not (tmp_path / "x").exists()
