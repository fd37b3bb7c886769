"""``reproduce`` says which stage took how long: each stage's wall time, summing to the total."""

from __future__ import annotations

import json

import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.paper.reproduce import Stages


def test_stages_follow_each_other_and_sum_to_the_total():
    said = []
    stages = Stages(said.append)
    for name in ("a", "b", "c"):
        sum(range(10_000))
        stages.done(name)
    assert list(stages.seconds) == ["a", "b", "c"] and all(s >= 0 for s in stages.seconds.values())
    assert sum(stages.seconds.values()) == pytest.approx(stages.total, rel=1e-9, abs=1e-12)
    assert [line.split(":")[0] for line in said] == ["  (a", "  (b", "  (c"]
    assert list(stages.cpu) == ["a", "b", "c"] and all(s >= 0 for s in stages.cpu.values())
    assert all(", CPU " in line for line in said)


@pytest.mark.slow
def test_reproduce_prints_its_stage_times(tmp_path, capsys):
    argv = ["reproduce", "--out", str(tmp_path / "rep"), "--plant", "discrete", "--quiet"]
    argv += ["--samples", "20", "--grid-samples", "20", "--check-samples", "100", "--fresh-samples", "20"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    stages = out["stage_s"]
    assert list(stages)[:2] == ["plans", "Table I campaigns (discrete plant)"] and len(stages) == 10
    assert list(stages)[-1] == "report, tables and recording written"
    assert all(s >= 0 for s in stages.values())
    assert sum(stages.values()) == pytest.approx(out["wall_s"], rel=1e-6)
    assert list(out["stage_cpu_s"]) == list(stages) and all(s >= 0 for s in out["stage_cpu_s"].values())
    assert "Stages (wall time, CPU time): plans " in (tmp_path / "rep" / "report.md").read_text()
    assert main(argv) == 0  # the text output: the wall time and a line a stage
    text = capsys.readouterr().out
    assert "wall time " in text and all(f"s  {name}" in text for name in stages)
