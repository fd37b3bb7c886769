"""bruteforce and energy say on stderr what they are doing (docs/planning.md: a step over a
second shows itself), and nothing of it reaches stdout; under --json and --quiet they are quiet,
as planning is."""

from __future__ import annotations

import json

import pytest


@pytest.fixture
def speaking(monkeypatch):
    """Status lines that speak from the start, every call a whole line: whether a step takes
    over a second depends on the machine that day (test_the_status_line_is_silent_when_quick_or_disabled
    holds the first second's silence)."""
    from onoff_cosim.orchestrator import notes

    init = notes.StatusLine.__init__

    def speak(self, label, **kw):
        init(self, label, **{**kw, "after": 0.0, "every_line": 0.0})

    monkeypatch.setattr(notes.StatusLine, "__init__", speak)
    monkeypatch.setattr(notes, "stderr_is_terminal", lambda: False)


def test_bruteforce_says_each_grid_point_and_check_on_stderr(cli, speaking):
    # paper-smsu: N = 25, one measurement, one update at or after it: 25 * 26 / 2 = 325 points
    code, out, err = cli("bruteforce", "paper-smsu", "--samples", "20", "--check-samples", "20")
    lines = [line for line in err.splitlines() if line.startswith("bruteforce paper-smsu: ")]
    grid = [line for line in lines if ": grid point " in line]
    assert code == 0 and len(grid) == 325, lines[-3:]  # one line a point
    assert grid[0].startswith("bruteforce paper-smsu: grid point 1 of 325 (20 samples each), step 1 of 25")
    assert "grid point 325 of 325 (20 samples each), step 25 of 25 (" in grid[-1]  # nothing left: no estimate
    assert any(" left (" in line for line in grid)
    checks = [line for line in lines if ": checking point " in line]
    assert checks and "checking point 1 of " in checks[0] and "(20 samples each)" in checks[0]
    assert lines[-1].startswith(checks[-2].rsplit(" (", 1)[0])  # the last line said again at close
    assert "grid point" not in out and "checking" not in out and "integer programs" in out


def test_bruteforce_json_says_no_progress(cli, speaking):
    code, out, err = cli("bruteforce", "paper-smsu", "--samples", "20", "--check-samples", "0", "--json")
    assert code == 0 and json.loads(out)["ip_solved"] == 325 * 20 + 1
    assert "grid point" not in err and "grid point" not in out


def test_energy_says_each_stage_on_stderr(cli, speaking):
    argv = ("energy", "paper-smsu", "--weights", "0,1e7", "--max-measurements", "1", "--samples", "200")
    code, out, err = cli(*argv)
    for stage in (
        "energy paper-smsu: energy weight 1 of 2 (0 per J): closed loop, 200 samples (",
        "energy paper-smsu: energy weight 2 of 2 (1e+07 per J): the open loop of eq. (23) (",
        "energy paper-smsu: energy vs error 1 of 2 (a = 0): closed loop, 200 samples (",
        "energy paper-smsu: energy vs error 2 of 2 (a = 1): closed loop, 200 samples (",
    ):
        assert stage in err, (stage, err)
    assert "energy weight" not in out and code == 0
    code, out, err = cli(*argv, "--json")
    assert code == 0 and "energy weight" not in err and "energy weight" not in out and json.loads(out)["samples"] == 200


def test_the_grids_time_left_is_the_geometric_sum_of_its_rows():
    """Steps done with 1.0, 0.5, 0.25 s a tail row after the first (warming up): r = 1/2 a step,
    so the steps to come, each of ``rows`` rows, take rows * (0.125 + 0.0625 + ...)."""
    from onoff_cosim.orchestrator.campaign.studies import _GridProgress

    schedules = [((t,), (u,)) for t in range(6) for u in range(t, 6)]  # N = 6: step k updates k + 1 prefixes
    track = _GridProgress(6, schedules, 10, "grid point", lambda _text: None)
    assert list(track.rows) == [10, 20, 30, 40, 50, 60, 0]
    track.costs = [9.0, 1.0, 0.5, 0.25]
    assert track._left(3) == pytest.approx(50 * 0.125 + 60 * 0.0625, rel=1e-12)
    track.costs = [9.0, 1.0, 2.0, 4.0]  # a step slower than the one before: r stays at 1
    assert track._left(3) == pytest.approx(4.0 * (50 + 60), rel=1e-12)
    assert track._left(5) is None  # nothing ahead
