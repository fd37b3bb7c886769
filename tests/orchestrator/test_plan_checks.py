"""A plan that lies is refused (issue 29, item 2): its digest covers its data, and a plan whose
digest was made to match is checked as a plan of the scenario before anything runs it, by
every command that takes one (``run`` and ``export-controller`` here); a poisoned cache entry
is planned again."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config.planfile import plan_digest
from onoff_cosim.plant_fmu.build import cache_dir


@pytest.fixture(scope="module")
def smsu_plan(tmp_path_factory):
    """paper-smsu's plan file (measures at 16, updates at 16) as written by schedule --out."""
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    assert main(["schedule", "paper-smsu", "--out", str(path)]) == 0
    doc = json.loads(path.read_text())
    assert doc["plan"]["measurement_times"] == [16] and doc["plan"]["updates"]["times"] == [16]
    return doc


def _bits(doc):
    return doc["plan"]["open_loop"]["bits"]


def _set_bit(i, value):
    return lambda d: _bits(d)["array"].__setitem__(i, value)


#: Edits a user (or a bad disk) makes to a plan file that still parses; each with what the
#: refusal must name once the digest is made to match.
EDITS = {
    "other measurement times": (lambda d: d["plan"].__setitem__("measurement_times", [12]), "plan.updates.times"),
    "flipped nominal bits": (
        lambda d: _bits(d)["array"].__setitem__(0, 1 - _bits(d)["array"][0]),
        "plan.open_loop.inputs",  # the inputs no longer at the levels of the bits
    ),
    "a nominal bit of 2": (_set_bit(3, 2), "plan.open_loop.bits: must be bits of 0/1"),
    "a nominal bit of 0.5": (_set_bit(0, 0.5), "int8 array holds 0.5"),
    "a NaN nominal bit": (_set_bit(0, {"float": "nan"}), "int8 array holds nan"),
    "no updates": (lambda d: d["plan"]["updates"].__setitem__("times", []), "plan.updates.times: []"),
    "two measurements": (lambda d: d["plan"].__setitem__("measurement_times", [10, 16]), "1 asked"),
    "an update outside the horizon": (lambda d: d["plan"]["updates"].__setitem__("times", [40]), "inside 0..24"),
    "a false cost": (lambda d: d["plan"].__setitem__("predicted_cost", -1.0), "plan.predicted_cost"),
    "a 10 GB dtype": (lambda d: _bits(d).__setitem__("dtype", "S400000000"), "array dtype 'S400000000'"),
}


def _lying(tmp_path, doc, edit, *, digest: bool):
    doc = json.loads(json.dumps(doc))
    edit(doc)
    if digest:  # a careful liar: the digest made to match the edited data
        doc["digest"] = plan_digest(doc["basis"], doc["plan"])
    path = tmp_path / "lying.json"
    path.write_text(json.dumps(doc))
    return str(path)


@pytest.mark.parametrize("what", sorted(EDITS))
def test_an_edited_plan_file_is_refused_by_its_digest(tmp_path, cli, smsu_plan, what):
    path = _lying(tmp_path, smsu_plan, EDITS[what][0], digest=False)
    code, _, err = cli("run", "paper-smsu", "--plan", path, "--plant", "discrete", "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2
    assert f"--plan {path}: the plan data was changed after onoff-cosim wrote it" in err
    assert not (tmp_path / "r.rrd").exists()


@pytest.mark.parametrize("command", ["run", "export-controller"])
@pytest.mark.parametrize("what", sorted(EDITS))
def test_a_plan_that_lies_is_refused_by_every_command(tmp_path, cli, smsu_plan, what, command):
    edit, named = EDITS[what]
    path = _lying(tmp_path, smsu_plan, edit, digest=True)
    out = ["--rrd", str(tmp_path / "r.rrd")] if command == "run" else ["--out", str(tmp_path / "ctl"), "--no-fmu"]
    extra = ["--plant", "discrete"] if command == "run" else []
    code, _, err = cli(command, "paper-smsu", "--plan", path, *extra, *out)
    assert code == 2, err
    assert f"--plan {path}" in err and named in err
    assert "Traceback" not in err
    assert not (tmp_path / "ctl").exists() and not (tmp_path / "r.rrd").exists()


def test_a_poisoned_cache_entry_is_planned_again(tmp_path, cli, monkeypatch):
    """A cache entry edited to say other times is not trusted: edited (its digest no longer
    matches), or with the digest made to match but the reduced cost of other times (eq. 18,
    recomputed by the check): schedule plans again, prints the true times, replaces the entry."""
    monkeypatch.setenv("ONOFF_COSIM_CACHE", str(tmp_path / "cache"))
    code, first, _ = cli("schedule", "paper-smsu", "--json")
    assert code == 0 and json.loads(first)["measurements"]["times"] == [16]
    (entry,) = (cache_dir() / "plans").glob("*.json")
    for digest in (False, True):
        doc = json.loads(entry.read_text())
        doc["plan"]["measurement_times"] = doc["plan"]["schedule"]["times"] = [12]
        doc["plan"]["updates"]["times"] = [12]
        if digest:
            doc["digest"] = plan_digest(doc["basis"], doc["plan"])
        entry.write_text(json.dumps(doc))
        code, again, err = cli("schedule", "paper-smsu", "--json")
        assert code == 0 and "plan from cache" not in err
        assert json.loads(again)["measurements"]["times"] == [16]
        assert json.loads(again)["measurements"]["reduced_cost"] == pytest.approx(406.03, abs=0.01)  # DESIGN.md
        assert json.loads(entry.read_text())["plan"]["measurement_times"] == [16]  # replaced


@pytest.mark.slow
def test_plans_of_every_policy_pass_the_check(leg_high):
    """The check refuses nothing the planner makes: each policy, with and without delay."""
    from onoff_cosim.controller.planning import PlanningSettings, Sensing, check_plan, plan

    settings = PlanningSettings(samples=200)
    for policy, delay in (("auto", 0), ("single", 1), ("all", 0)):
        sensing = Sensing(measurements=2, update_policy=policy, delay=delay)
        check_plan(plan(leg_high, sensing, settings), leg_high, sensing, settings)
    none = Sensing(measurements=0)
    check_plan(plan(leg_high, none, settings), leg_high, none, settings)
    energy = PlanningSettings(samples=200, energy_weight=1e6)
    check_plan(plan(leg_high, Sensing(), energy), leg_high, Sensing(), energy)
    closed = PlanningSettings(samples=200, objective="closed-loop")  # paper-tmsu-high's interim decision
    two = Sensing(measurements=2, update_policy="single")
    p = plan(leg_high, two, closed)
    assert p.interim is not None and p.measurement_times == (15, 17)
    check_plan(p, leg_high, two, closed)


def test_the_plan_identity_follows_the_code_not_its_docstrings(tmp_path):
    """A reworded docstring or comment keeps the code's digest (every saved plan stays valid);
    a changed constant, or an edit of the C search, changes it (issue 33, item 1)."""
    import shutil

    import onoff_cosim.controller as controller
    from onoff_cosim.orchestrator.config.planfile import code_digest

    source = Path(controller.__file__).parent
    folder = tmp_path / "controller"
    shutil.copytree(source, folder, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    assert (folder / "csrc" / "schedule_bb.c").is_file()
    before = code_digest(folder)
    planning = folder / "planning.py"
    text = planning.read_text()
    planning.write_text(text.replace('"""Plan a motion', '"""Plan (reworded) a motion', 1) + "\n# a comment\n")
    assert code_digest(folder) == before
    planning.write_text(text.replace("samples: int = 1000", "samples: int = 1001", 1))
    assert code_digest(folder) != before
    planning.write_text(text)
    c = folder / "csrc" / "schedule_bb.c"
    c.write_text(c.read_text() + "\n/* an edit */\n")
    assert code_digest(folder) != before


def test_a_setting_no_plan_reads_leaves_the_identity(tmp_path):
    """[sensing] energy_per_sample prices a sample in the studies and the runs: the plan's
    basis (and so its cache entry) is the same for any value; [sensing] delay is not."""
    from onoff_cosim.orchestrator.config import load_scenario
    from onoff_cosim.orchestrator.config.planfile import plan_basis

    base = plan_basis(load_scenario("paper-smsu"))
    for body, same in (("energy_per_sample = 1e-3\n", True), ("delay = 1\n", False)):
        path = tmp_path / "s.toml"
        path.write_text(f'[scenario]\nextends = "paper-smsu"\n[sensing]\n{body}')
        assert (plan_basis(load_scenario(str(path))) == base) is same
