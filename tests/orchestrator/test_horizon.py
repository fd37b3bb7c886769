"""Long horizons through the CLI: planning with certificates in the JSON, a time limit that
is said, and Ctrl-C honoured while a search runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from onoff_cosim.orchestrator.cli.main import main

CLI = [  # says "main" on stderr once imported, so that a signal sent after it reaches main()
    sys.executable,
    "-c",
    "import sys; from onoff_cosim.orchestrator.cli.main import main; print('main', file=sys.stderr, flush=True); "
    "sys.exit(main(sys.argv[1:]))",
]


def _scenario(tmp_path, N: int, a: int, planning: str = "") -> str:
    path = tmp_path / f"h{N}.toml"
    path.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[task]\nN = {N}\n[sensing]\nmeasurements = {a}\n[planning]\n{planning}'
    )
    return str(path)


#: What the Ctrl-C tests read of the command they start.
PIPES = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}


def test_long_horizon_schedule_carries_its_certificates(tmp_path, capsys):
    code = main(["schedule", _scenario(tmp_path, 200, 5), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    ol, ms = out["open_loop"], out["measurements"]
    # the open loop within the default gap of 1e-9 x trace(W P_N) of the optimum, proven
    assert ol["proven"] and ol["status"] == "within gap" and 0 <= ol["gap"] <= ol["gap_limit"]
    assert ol["lower_bound"] == pytest.approx(ol["objective"] - ol["gap"], abs=1e-15)
    assert ms["search"] == "branch_and_bound" and ms["gap"] == 0.0 and len(ms["searched_times"]) == 5
    assert ms["search_message"] == "optimal over the allowed times"


def test_paper_horizon_stays_exact(capsys):
    code = main(["schedule", "paper-smsu", "--json"])
    ol = json.loads(capsys.readouterr().out)["open_loop"]
    assert code == 0 and ol["status"] == "optimal" and ol["gap"] == 0.0 and ol["proven"]


def test_a_time_limit_is_said_and_the_gap_reported(tmp_path, capsys):
    # N = 45 proven exactly (gap 0) takes many seconds; one second is not enough
    code = main(["schedule", _scenario(tmp_path, 45, 1, "open_loop_gap = 0.0\ntime_limit = 1.0\n"), "--json"])
    captured = capsys.readouterr()
    ol = json.loads(captured.out)["open_loop"]
    assert code == 0 and ol["status"] == "time limit" and not ol["proven"] and ol["gap"] > 0
    assert "the open-loop search stopped at [planning] time_limit = 1 s" in captured.err


def _await_status(proc, step: str) -> None:
    """Read the command's stderr until its status line shows ``step`` (fails if it ends first)."""
    seen = b""
    while step.encode() not in seen:
        chunk = proc.stderr.read1(4096)
        assert chunk, seen[-500:]
        seen += chunk


# How fast Ctrl-C is heard (within a second, as the README says) is measured by
# bench/ctrl_c.py; these check that it is heard during the search, whatever the load.
@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a child process")
def test_ctrl_c_stops_planning_with_exit_130(tmp_path, started):
    scenario = _scenario(tmp_path, 45, 1, "open_loop_gap = 0.0\ntime_limit = 600.0\n")
    with started(CLI + ["schedule", scenario, "--json", "--replan"], **PIPES) as proc:
        _await_status(proc, "main")
        time.sleep(2.0)  # deeper in: the exact open-loop search (silent) takes minutes; 130 at any point
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130
        assert proc.stdout.read() == b""


@pytest.mark.parametrize("step", ["Step 2, ", "sets scored; nominal sequence "])
def test_ctrl_c_stops_a_long_closed_loop_planning_with_exit_130(tmp_path, step, started):
    """N = 100 with three measurements planned for the closed loop: long tails and a 90-input
    prefix, each searched in slices, so Ctrl-C is heard at any point (it once waited for
    minutes, issue 17). The signal is sent once the status line shows ``step``: any of the
    candidates' nominal sequences (the status line shows a stage at most every 2 s, so which
    of them it shows depends on the machine's speed)."""
    scenario = _scenario(tmp_path, 100, 3, 'objective = "closed-loop"\n')
    with started(CLI + ["schedule", scenario, "--replan"], **PIPES) as proc:
        _await_status(proc, step)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130


def test_fine_scenario_runs_end_to_end_on_the_fmu(tmp_path, capsys):
    """N = 100 at Ts = 25 us on the built-in FMU: one measurement at 65 and a 35-input tail
    (solved to the gap, with a certificate), end to end."""
    code = main(["run", "paper-smsu-fine", "--json", "--rrd", str(tmp_path / "fine.rrd")])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["plant"] == "fmu" and out["measurement_times"] == [65] and out["update_times"] == [65]
    # one tail solved; the cost of one draw lies within ten times the expected 406.1 (its chi-square tail)
    assert out["ip_solved"] == 1 and out["cost"] < 10 * 406.1


def test_objective_flag_overrides_the_scenario(capsys):
    code = main(["schedule", "paper-smsu", "--objective", "closed-loop", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["objective"] == "closed-loop" and out["measurements"]["search"] == "closed-loop"
    assert out["predicted_cost"] >= out["measurements"]["reduced_cost"] and out["predicted_cost_stderr"] > 0
    code = main(["schedule", "paper-smsu", "--json"])
    assert code == 0 and json.loads(capsys.readouterr().out)["objective"] == "paper"
