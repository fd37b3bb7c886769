"""A plan is data: written by ``schedule --out``, read by ``--plan``, cached by what it depends on."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.orchestrator.config import load_scenario
from onoff_cosim.orchestrator.config.planfile import _decode, _encode, plan_basis
from onoff_cosim.plant_fmu.build import cache_dir

TIMES = ("solve_s", "search_s")


def _untimed(obj):
    if isinstance(obj, dict):
        return {k: _untimed(v) for k, v in obj.items() if k not in TIMES and k != "plan_file"}
    return obj


def _scenario(tmp_path, body: str = "", name: str = "s") -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n' + body)
    return str(path)


def test_a_plan_round_trips_exactly(leg_high):
    """Every field of a closed-loop plan (arrays with their dtype, nested results, the floor,
    non-finite floats) comes back from its JSON as it was."""
    p = plan(leg_high, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop"))
    from onoff_cosim.controller.planning import Plan

    back = _decode(Plan, json.loads(json.dumps(_encode(p))))
    assert _encode(back) == _encode(p)
    assert back.open_loop.bits.dtype == p.open_loop.bits.dtype and back.floor == p.floor
    assert back.candidates == p.candidates and back.measurement_times == p.measurement_times
    assert p.interim is not None and back.interim.choices.dtype == p.interim.choices.dtype  # its table too


def test_run_with_the_plan_file_equals_run_planning_itself(tmp_path, cli):
    sc = _scenario(tmp_path, "[planning]\nsamples = 300\n")
    plan_path = tmp_path / "plan.json"
    code, out, err = cli("schedule", sc, "--out", str(plan_path), "--replan", "--json")
    assert code == 0, err and json.loads(out)["plan_file"] == str(plan_path)
    runs = []
    for extra in ((), ("--plan", str(plan_path))):
        code, out, err = cli(
            "run", sc, "--plant", "discrete", "--seed", "3", *extra, "--json", "--rrd", str(tmp_path / "r.rrd")
        )
        assert code == 0, err
        runs.append({k: v for k, v in json.loads(out).items() if k not in ("rrd", "timeseries")})
    assert runs[0] == runs[1]
    assert f"plan from {plan_path}" in err


def test_a_plan_of_another_scenario_is_refused_naming_what_differs(tmp_path, cli):
    plan_path = tmp_path / "plan.json"
    assert cli("schedule", "paper-smsu", "--out", str(plan_path))[0] == 0
    other = _scenario(tmp_path, "[noise]\nQ = 50.0\n[sensing]\nmeasurements = 2\n")
    rrd = tmp_path / "r.rrd"
    code, out, err = cli("run", other, "--plan", str(plan_path), "--rrd", str(rrd))
    assert code == 2 and out == ""
    assert "model.Q: [[10.0]] in the plan, [[50.0]] now" in err
    assert "sensing.measurements: 1 in the plan, 2 now" in err
    assert not rrd.exists() and not rrd.with_suffix(".parquet").exists()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "cannot read it as a plan file"),
        ('{"kind": "something else"}', "not an onoff-cosim plan file"),
        ('{"kind": "onoff-cosim plan", "format": 99}', "plan format 99"),
    ],
)
def test_a_damaged_plan_file_is_refused(tmp_path, cli, content, message):
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(content)
    code, _, err = cli("run", "--plan", str(plan_path), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and message in err and str(plan_path) in err


def test_an_edited_plan_file_is_refused(tmp_path, cli):
    plan_path = tmp_path / "plan.json"
    assert cli("schedule", "paper-smsu", "--out", str(plan_path))[0] == 0
    doc = json.loads(plan_path.read_text())
    doc["basis"]["seed"] = 7  # the identity no longer matches the contents
    plan_path.write_text(json.dumps(doc))
    code, _, err = cli("run", "--plan", str(plan_path), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and "damaged (its identity does not match its contents)" in err


def test_the_second_command_takes_the_plan_from_the_cache(tmp_path, cli):
    sc = _scenario(tmp_path, "[planning]\nsamples = 400\n", name="cached")
    code, first, err = cli("schedule", sc, "--json")
    assert code == 0 and "plan from cache" not in err
    code, second, err = cli("schedule", sc, "--json")
    assert code == 0 and "cached: plan from cache" in err
    assert _untimed(json.loads(first)) == _untimed(json.loads(second))


def test_a_damaged_cache_entry_is_replaced_not_trusted(tmp_path, cli):
    sc = _scenario(tmp_path, "[planning]\nsamples = 500\n", name="damaged")
    code, first, _ = cli("schedule", sc, "--json")
    entries = sorted((cache_dir() / "plans").glob("*.json"), key=os.path.getmtime)
    entry = entries[-1]
    entry.write_text('{"kind": "onoff-cosim plan", "format": 1, "identity": "0", "basis": {}, "plan": {}}')
    code, second, err = cli("schedule", sc, "--json")
    assert code == 0 and "plan from cache" not in err
    assert _untimed(json.loads(first)) == _untimed(json.loads(second))
    assert json.loads(entry.read_text())["basis"] == plan_basis(load_scenario(sc))  # written anew


def test_what_the_plan_does_not_decide_is_checked_before_planning(tmp_path, cli):
    """A missing lookup table or a wrong map is reported without planning (no cache entry made)."""
    sc = _scenario(tmp_path, "[planning]\nsamples = 600\n", name="fast")
    bad_map = _scenario(tmp_path, '[planning]\nsamples = 600\n[plant.map]\nmeasured = "nothing"\n', name="badmap")
    before = set((cache_dir() / "plans").glob("*.json"))
    code, _, err = cli("run", sc, "--lut", str(tmp_path / "missing.json"), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and "missing.json" in err
    code, _, err = cli("run", bad_map, "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and "'nothing'" in err
    assert set((cache_dir() / "plans").glob("*.json")) == before


def test_the_plan_basis_leaves_out_what_only_the_run_uses(tmp_path):
    """[plant] and [disturbance] do not change the plan, so they do not change its identity."""
    a = load_scenario(_scenario(tmp_path, "", name="a"))
    b = load_scenario(_scenario(tmp_path, "[plant]\nstep = 2e-5\n[disturbance]\nripple_amplitude = 1.0\n", name="b"))
    c = load_scenario(_scenario(tmp_path, "[task]\nN = 24\n", name="c"))
    assert plan_basis(a) == plan_basis(b) != plan_basis(c)
    assert plan_basis(a, 2) != plan_basis(a) and plan_basis(a, seed=1) != plan_basis(a)
    assert Path(a.source).parent == tmp_path


def test_a_long_planning_says_what_it_does_and_how_long_it_took(tmp_path, cli, monkeypatch):
    """Planning longer than a second shows its steps on stderr; the times it reports are real.
    The status line is made to speak from the start (its first second silent is
    test_the_status_line_is_silent_when_quick_or_disabled's): whether a step happens to report
    after the first second depends on the machine's speed that day (a clean-clone CI run
    planned this with no report after 1 s)."""
    from onoff_cosim.orchestrator import notes

    init = notes.StatusLine.__init__

    def speaking(self, label, **kw):
        init(self, label, **{**kw, "after": 0.0, "every_line": 0.0})

    monkeypatch.setattr(notes.StatusLine, "__init__", speaking)
    plan_path = tmp_path / "plan.json"
    argv = ("schedule", "paper-tmsu-high", "--objective", "closed-loop", "--replan", "--out", str(plan_path))
    code, out, err = cli(*argv)
    assert code == 0 and "planning paper-tmsu-high: Step 2, " in err and "sets scored" in err
    assert "planning" not in out
    floor_line = next(line for line in out.splitlines() if line.strip().startswith("floor"))
    predicted = float(next(line for line in out.splitlines() if line.startswith("predicted cost")).split()[2])
    floor, gap = float(floor_line.split()[1].rstrip(":")), float(floor_line.split("(gap ")[1].split()[0])
    assert gap == pytest.approx(100 * (predicted - floor) / predicted, abs=0.01) and 0 < gap < 1
    saved = json.loads(plan_path.read_text())["plan"]
    assert saved["schedule"]["solve_time"] > 0.01 and saved["open_loop"]["solve_time"] > 0.1


def test_the_status_line_is_silent_when_quick_or_disabled(capsys, monkeypatch):
    from onoff_cosim.orchestrator import notes
    from onoff_cosim.orchestrator.notes import StatusLine

    monkeypatch.setattr(notes, "stderr_is_terminal", lambda: True)  # rewritten in place (test_hostile: a log)
    quick = StatusLine("quick")
    quick("step one")
    quick.close()
    off = StatusLine("off", enabled=False, after=0.0)
    off("step one")
    off.close()
    assert capsys.readouterr().err == ""
    slow = StatusLine("slow", after=0.0)
    slow("step two")
    slow.close()
    err = capsys.readouterr().err
    assert err.startswith("\rslow: step two (") and err.endswith(" s)\n")
