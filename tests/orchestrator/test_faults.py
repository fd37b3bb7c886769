"""Faults from plants we did not design (tests/fmus/Faulty): no crash, no hang, no silent
mix-up; exit 3 with the step, the time and the cause, and what ran kept."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.orchestrator.record.run import entity_row_counts

FAULTY = Path(__file__).resolve().parents[1] / "fmus" / "Faulty"


def _scenario(tmp_path, fault: int, *, at: float = 1e-3, above: float | None = None, timeout: float = 10.0, plant=""):
    params = f"fault = {fault}\nfault_time = {at}\n" + (f"fault_above = {above}\n" if above is not None else "")
    path = tmp_path / f"faulty-{fault}.toml"
    path.write_text(
        '[scenario]\nextends = "paper-smsu"\n'
        f'[plant]\nfmu = "{FAULTY}"\nstep_timeout = {timeout}\n{plant}[plant.parameters]\n{params}'
    )
    return str(path)


@pytest.mark.parametrize(
    ("fault", "message", "step", "fine_rows"),
    [
        # the angle read at the end of period 9 (t = 1 ms) is NaN: nine of its ten fine rows are kept
        (1, "non-finite output at t = 0.001 s: theta = nan", 9, 99),
        # finite but absurd (issue 19: 1e308 ended as a user error, 1e200 as exit 0 with no cost)
        (9, "an output beyond [plant] output_limit = 1e+100 at t = 0.001 s: theta = 1e+200", 9, 99),
        (3, "died with signal SIGABRT", 10, 100),
        (4, "died with signal SIGSEGV", 10, 100),
        (5, "the model reports a fault at t = 0.001 s", 10, 100),
        (10, "fmi2DoStep returned the status -1, which FMI 2.0 does not define", 10, 100),  # passed as OK before
        (8, "setting w = ", 10, 100),  # a failing set, with the FMU's own log line
    ],
    ids=["nan", "absurd", "abort", "segfault", "error-status", "illegal-status", "failing-set"],
)
def test_run_fails_with_exit_3_and_keeps_the_recording(tmp_path, cli, fault, message, step, fine_rows):
    rrd = tmp_path / "r.rrd"
    code, out, err = cli("run", _scenario(tmp_path, fault), "--rrd", str(rrd), "--json")
    assert code == 3, err
    result = json.loads(out)
    assert message in result["error"] and result["cost"] is None
    if fault == 8:
        assert "the supply input w is not accepted at t = 0.001 s" in result["error"]
    assert f"the plant failed at step {step}" in err and "(t = 0.001 s)" in err and "Traceback" not in err
    rows = entity_row_counts(rrd)  # what ran before the fault, at the fine step
    assert rows["/plant/state/theta"] == fine_rows and rows["/input/command"] >= 10
    assert rrd.with_suffix(".parquet").is_file()


def test_an_fmi3_status_the_standard_does_not_define_is_a_failure(tmp_path, cli):
    """FMPy checks only status > Warning, and its fmi3DoStep wrapper returns no status."""
    scenario = Path(_scenario(tmp_path, 10))
    scenario.write_text(scenario.read_text().replace("[plant]\n", "[plant]\nfmi_version = 3\n"))
    code, out, err = cli("run", str(scenario), "--rrd", str(tmp_path / "r.rrd"), "--json")
    assert code == 3, err
    assert "fmi3DoStep returned the status -1, which FMI 3.0 does not define" in json.loads(out)["error"]


def test_a_cost_that_overflows_is_never_exit_0(tmp_path, cli):
    """Outputs below a raised output_limit (1e200 < 1e300) whose weighted cost overflows: it
    ended as exit 0 with "cost": null; now a failure at the end of the horizon, recording kept."""
    scenario = Path(_scenario(tmp_path, 9, at=2.4e-3))
    scenario.write_text(scenario.read_text().replace("[plant]\n", "[plant]\noutput_limit = 1e300\n"))
    rrd = tmp_path / "r.rrd"
    code, out, err = cli("run", str(scenario), "--rrd", str(rrd), "--json")
    result = json.loads(out)
    assert code == 3 and result["cost"] is None and "is inf, not a finite number" in result["error"], err
    assert result["final_state"][0] == 1e200 and rrd.is_file()


def test_a_step_that_never_returns_times_out(tmp_path, cli):
    rrd = tmp_path / "hang.rrd"
    code, out, err = cli("run", _scenario(tmp_path, 2, timeout=1.0), "--rrd", str(rrd), "--json")
    assert code == 3
    assert "no communication step finished within step_timeout = 1 s" in json.loads(out)["error"]
    assert "at step 10 (t = 0.001 s)" in err
    assert entity_row_counts(rrd)["/plant/state/theta"] == 100


@pytest.mark.parametrize("workers", [1, 2])
def test_campaign_with_a_crashing_sample_exits_3_and_keeps_completed_chunks(tmp_path, cli, workers):
    # theta0 ~ N(0, 0.01): samples that start above 0.015 segfault at t = 1 ms; with seed 0 the
    # first is sample 78, so the first chunk (samples 0-49) completes before the crash
    scenario = _scenario(tmp_path, 4, above=0.015)
    out_dir = tmp_path / "mc"
    argv = ["montecarlo", scenario, "--samples", "150", "--out", str(out_dir), "--quiet", "--workers", str(workers)]
    code, out, err = cli(*argv)
    assert code == 3 and out == ""
    assert "the plant failed: sample" in err and "SIGSEGV" in err and "Traceback" not in err
    assert "BrokenProcessPool" not in err
    # serially sample 78 fails first; two workers may reach sample 96 or 105 (a later chunk) first
    assert "sample 78 " in err if workers == 1 else any(f"sample {i} " in err for i in (78, 96, 105))
    assert not (out_dir / "samples.parquet").exists()  # no summary of an incomplete campaign
    if workers == 1:  # chunks run in order: the completed one is kept
        import numpy as np

        with np.load(out_dir / "chunks" / "samples-0000000.npz") as chunk:
            assert list(chunk["index"]) == list(range(50))


def _await_hung(pid: int, count: int) -> list[int]:
    """Wait until ``count`` processes below ``pid`` sleep in pause(), where the Faulty FMU's
    doStep hangs (fault 2), and return them; fails after 300 s (planning, an FMU build and
    worker start-up come first, slow on a loaded machine)."""
    deadline = time.monotonic() + 300.0
    while len(hung := [p for p in _descendants(pid) if _waits_in(p, "pause")]) < count:
        assert time.monotonic() < deadline, f"no doStep hung below {pid}"
        time.sleep(0.2)
    return hung


def _waits_in(pid: int, call: str) -> bool:
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/wchan").read_text().endswith(call)
    return False


def _none_alive(pids: list[int], within: float = 30.0) -> bool:
    """Whether all of ``pids`` have ended, waiting up to ``within`` seconds for the kernel to
    deliver their parent-death signals and the reaper to collect them."""
    deadline = time.monotonic() + within
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return not any(_alive(p) for p in pids)


# How fast a signal is heard (within a second, as the README says) is measured by
# bench/ctrl_c.py; these check that it is heard and what it leaves, whatever the load.
@pytest.mark.parametrize("how", ["SIGTERM", "Ctrl-C"])
def test_a_signal_stops_a_hanging_campaign_and_leaves_no_process(tmp_path, how, started):
    scenario = _scenario(tmp_path, 2, timeout=600.0)
    cmd = [sys.executable, "-m", "onoff_cosim.orchestrator", "montecarlo", scenario, "--samples", "100"]
    cmd += ["--workers", "2", "--out", str(tmp_path / "mc"), "--quiet"]
    with started(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        _await_hung(proc.pid, 2)  # both workers' FMU processes hang in doStep at t = 1 ms
        before = _descendants(proc.pid)
        if how == "SIGTERM":
            proc.send_signal(signal.SIGTERM)
        else:  # a terminal sends SIGINT to the whole foreground process group
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert _none_alive(before), "orphaned processes left behind"
    left = [d for pid in [proc.pid, *before] for d in Path(tempfile.gettempdir()).glob(f"onoff-fmu-{pid}-*")]
    assert not left, f"unpack folders left behind: {left}"


def test_what_the_fmu_forks_ends_with_the_run(tmp_path, started):
    """An FMU that forks a helper left it running, holding the output pipes, so that
    `run ... | cat` waited until it exited; the plant's process group now ends with the run."""
    cmd = [sys.executable, "-m", "onoff_cosim.orchestrator", "run", _scenario(tmp_path, 11), "--json"]
    with started([*cmd, "--rrd", str(tmp_path / "r.rrd")], stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        out, err = proc.communicate(timeout=300)  # EOF on both pipes: nobody holds them (the helper never ends)
    assert proc.returncode == 0 and json.loads(out)["cost"] > 0, err


def test_ctrl_c_leaves_a_hung_step_with_exit_130(tmp_path, started):
    """Ctrl-C during a hung doStep took 4.6 s (a polite close to a child that cannot answer)."""
    cmd = [sys.executable, "-m", "onoff_cosim.orchestrator", "run", _scenario(tmp_path, 2, timeout=600.0)]
    with started([*cmd, "--rrd", str(tmp_path / "r.rrd")], stderr=subprocess.PIPE) as proc:
        hung = _await_hung(proc.pid, 1)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert _none_alive(hung), "the hung plant process was left behind"


@pytest.mark.parametrize("fault", [12, 13], ids=["malloc-fails", "crashes-on-null"])
def test_a_plant_that_allocates_without_bound_meets_memory_limit(tmp_path, cli, fault):
    """64 MiB more a step: caught only by step_timeout before (or by the machine)."""
    scenario = _scenario(tmp_path, fault, plant='memory_limit = "512 MiB"\n')
    code, out, err = cli("run", scenario, "--rrd", str(tmp_path / "r.rrd"), "--json")
    assert code == 3, err
    assert "the plant exceeded [plant] memory_limit = 512 MiB" in json.loads(out)["error"], err
    assert "the plant failed at step 1" in err  # t = 1 ms on: 64 MiB a fine step, 512 MiB within 1.1 ms


def _descendants(pid: int, command: str | None = None) -> list[int]:
    """The processes below ``pid`` (those whose command starts with ``command``, if given)."""
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid=,comm="], capture_output=True, text=True).stdout.split("\n")
    rows = [(int(a), int(b), c) for a, b, c in (line.split(None, 2) for line in out if line.strip())]
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        kids = [(p, c) for p, pp, c in rows if pp == parent]
        found += [p for p, c in kids if command is None or c.startswith(command)]
        frontier += [p for p, _ in kids]
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


# -- what is left on disk, and by whom (issue 10) --------------------------------------------------


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_unpack_folders_and_partial_files_of_dead_processes_are_swept(tmp_path, piezoleg_fmu):
    from onoff_cosim.plant_fmu import atomic_write, inspect_fmu, release_unpacked, unpack_fmu

    pid = _dead_pid()
    stale_dir = Path(tempfile.mkdtemp(prefix=f"onoff-fmu-{pid}-"))
    folder = unpack_fmu(inspect_fmu(piezoleg_fmu))
    try:
        assert not stale_dir.exists() and Path(folder).is_dir()
        assert Path(folder).name.startswith(f"onoff-fmu-{os.getpid()}-")
    finally:
        release_unpacked(folder)
    stale = tmp_path / f".x.rrd.{pid}.partial.rrd"
    stale.write_bytes(b"half a recording")
    mine = tmp_path / f".x.rrd.{os.getpid() + 10**7}.partial.rrd"  # a pid that cannot exist: swept too
    atomic_write(tmp_path / "x.rrd", b"done")
    assert not stale.exists() and not mine.exists() and (tmp_path / "x.rrd").read_bytes() == b"done"


def test_a_crashed_run_leaves_no_unpack_folder(tmp_path, cli):
    """What this process unpacked it keeps for its next run (the probe's for the run, the
    closed loop's for the open loop) and removes at exit: a crash leaves nothing more."""
    from onoff_cosim.plant_fmu import clear_unpacked

    code, _, _ = cli("run", _scenario(tmp_path, 4), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 3
    clear_unpacked()  # what atexit does
    assert not list(Path(tempfile.gettempdir()).glob(f"onoff-fmu-{os.getpid()}-*"))


def test_recording_and_series_are_written_as_a_pair(tmp_path, cli, monkeypatch):
    import pyarrow.parquet as pq

    from onoff_cosim.orchestrator.record import run as recording

    rrd = tmp_path / "pair.rrd"
    assert cli("run", "--seed", "1", "--rrd", str(rrd))[0] == 0
    first = (rrd.read_bytes(), rrd.with_suffix(".parquet").read_bytes())

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(recording, "_series_to", broken)
    code, out, err = cli("run", "--seed", "2", "--rrd", str(rrd))
    assert code == 2 and "No space left on device" in err  # an environment error, no traceback
    assert "its results are above" in err and "cost" in out  # the finished run's numbers are not lost
    monkeypatch.undo()
    assert (rrd.read_bytes(), rrd.with_suffix(".parquet").read_bytes()) == first  # neither was replaced
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]
    meta = pq.read_schema(rrd.with_suffix(".parquet")).metadata
    run_id = meta[b"onoff_cosim.run_id"].decode()
    from rerun.chunk import RrdReader

    texts = [str(c.to_record_batch()) for c in RrdReader(str(rrd)).stream() if c.entity_path == "/meta/run"]
    assert any(run_id in t for t in texts)  # the two files are of the same run


def test_fmi2_log_messages_reach_their_own_instance(piezoleg_fmu):
    import math

    from onoff_cosim.plant_fmu import CoSimulationFMU, FMUStepError

    with CoSimulationFMU(piezoleg_fmu, instance_name="a") as a, CoSimulationFMU(piezoleg_fmu, instance_name="b") as b:
        a.start()
        b.start()
        with pytest.raises(FMUStepError, match="w must be finite"):
            a.set("w", math.nan)  # a was instantiated first: FMPy's proxy points at b's logger
        assert any("w must be finite" in m for m in a.messages)
        assert not any("w must be finite" in m for m in b.messages)


def test_a_hanging_campaign_times_out_with_exit_3(tmp_path, cli):
    scenario = _scenario(tmp_path, 2, timeout=1.0)
    code, out, err = cli("montecarlo", scenario, "--samples", "20", "--out", str(tmp_path / "mc"), "--quiet")
    assert code == 3
    assert "sample 0 " in err and "step_timeout = 1 s" in err


def test_an_fmu_that_prints_does_not_break_json(tmp_path):
    """Native output of the FMU goes to stderr: stdout keeps exactly one JSON object."""
    cmd = [sys.executable, "-m", "onoff_cosim.orchestrator", "run", _scenario(tmp_path, 6, at=0.0)]
    proc = subprocess.run(cmd + ["--rrd", str(tmp_path / "r.rrd"), "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["error"] is None and len(proc.stdout.strip().splitlines()) == 1
    assert "licensed to nobody" in proc.stderr


def test_a_model_that_does_not_fit_the_plant_is_refused(tmp_path, cli):
    """[model] A off by a little (the FMU keeps the paper's dynamics): refused before the run."""
    path = tmp_path / "mismatch.toml"
    path.write_text(
        '[scenario]\nextends = "paper-smsu"\n'
        "[model]\nA = [[0.984, 9.795e-5], [-250.0, 0.955]]\n"
        f'[plant]\nfmu = "{FAULTY}"\n'
    )
    code, _, err = cli("run", str(path), "--rrd", str(tmp_path / "m.rrd"))
    assert code == 2 and "[model] does not fit the plant" in err and "model_tolerance = 0.01" in err
    path.write_text(path.read_text() + "model_tolerance = 10.0\n")
    assert cli("run", str(path), "--rrd", str(tmp_path / "m.rrd"))[0] == 0  # the user's call


def test_identify_refuses_a_degenerate_fit(cli):
    code, _, err = cli("identify", str(FAULTY), "--state", "theta,theta")  # every run from rest
    assert code == 2 and "collinear or constant (condition number" in err
    code, out, _ = cli("identify", str(FAULTY), "--json")
    result = json.loads(out)
    assert code == 0 and 1 < result["condition"] < 1e8 and result["fit_error"] < 1e-9


def test_an_fmu_with_a_broken_reset_gets_a_fresh_instance_per_run(tmp_path):
    """Fault 7: after an FMI reset the plant no longer moves. The probe sees it, says so once,
    and every run then uses a fresh instance: the same numbers as the built-in FMU."""
    from onoff_cosim.orchestrator.campaign.runner import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario
    from onoff_cosim.orchestrator.sim.master import CoSimulation

    broken = load_scenario(_scenario(tmp_path, 7))
    good = load_scenario("paper-smsu")
    p = scenario_plan(good)
    cmd = [
        sys.executable,
        "-c",
        "import sys; from onoff_cosim.orchestrator.cli.main import main; sys.exit(main(sys.argv[1:]))",
    ]
    proc = subprocess.run(
        cmd + ["run", _scenario(tmp_path, 7), "--rrd", str(tmp_path / "r.rrd")], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stderr.count("does not return to its start values after an FMI reset") == 1
    with CoSimulation(broken, p) as b, CoSimulation(good, p) as g:
        for seed in range(3):
            np.testing.assert_allclose(
                b.run(seed, log=False).final_state, g.run(seed, log=False).final_state, rtol=1e-9
            )


@pytest.mark.slow
def test_a_campaign_says_the_broken_reset_once(tmp_path):
    """A campaign over two workers (two chunks, each probing its plant): the note comes once,
    from the parent's probe before the campaign, on a line of its own ahead of the progress."""
    cmd = [sys.executable, "-c", "import sys; from onoff_cosim.orchestrator.cli.main import main; sys.exit(main())"]
    argv = ["montecarlo", _scenario(tmp_path, 7), "--samples", "16", "--workers", "2", "--out", str(tmp_path / "mc")]
    proc = subprocess.run(cmd + argv + ["--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    said = [i for i, line in enumerate(lines) if "does not return to its start values after an FMI reset" in line]
    progress = [i for i, line in enumerate(lines) if line.startswith("faulty-7 (fmu) [")]
    assert len(said) == 1 and lines[said[0]].startswith("onoff-cosim: note: ") and said[0] < progress[0], lines


@pytest.mark.parametrize("instances", ["fresh", "reset"])
def test_instances_fresh_or_reset_is_taken_as_given(tmp_path, capsys, instances):
    """``[plant] instances`` overrides the probe: ``fresh`` gives the right numbers without
    a note; ``reset`` reuses the instance although fault 7 breaks it, so the plant no longer
    moves after the first reset, which the [model] check then reports."""
    from onoff_cosim.orchestrator.campaign.runner import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario
    from onoff_cosim.orchestrator.sim.master import CoSimulation
    from onoff_cosim.orchestrator.sim.plant import PlantError

    path = Path(_scenario(tmp_path, 7))
    path.write_text(path.read_text().replace("[plant]\n", f'[plant]\ninstances = "{instances}"\n'))
    broken, good = load_scenario(path), load_scenario("paper-smsu")
    p = scenario_plan(good)
    if instances == "reset":
        with pytest.raises(PlantError, match="over one probe period the FMU and \\[model\\] differ by 1 relative"):
            CoSimulation(broken, p)
        return
    with CoSimulation(broken, p) as b, CoSimulation(good, p) as g:
        for seed in range(2):
            np.testing.assert_allclose(
                b.run(seed, log=False).final_state, g.run(seed, log=False).final_state, rtol=1e-9
            )
    assert "after an FMI reset" not in capsys.readouterr().err  # no probe, no note


def test_an_fmu_that_does_not_start_where_it_was_told_is_refused(tmp_path, cli):
    """initial_state mapped to parameters that do not set the state: the read-back catches it."""
    path = tmp_path / "start.toml"
    path.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{FAULTY}"\n'
        '[plant.map]\ninitial_state = ["fault_time", "fault_above"]\n'
    )
    code, _, err = cli("run", str(path), "--rrd", str(tmp_path / "s.rrd"))
    assert code == 2 and "the FMU did not start where it was told: set fault_time = 0.01" in err
    assert "read theta = 0, omega = 0" in err


def test_a_negated_state_output_is_caught_at_the_start(tmp_path, cli):
    """Mapped to an output that is minus the state, the read-back after initialisation differs
    from the x(0) that was set (here x(0) = (0.02, 0): theta0 set, theta_neg read -0.02)."""
    path = tmp_path / "neg.toml"
    path.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[noise]\nx0 = [0.02, 0.0]\n[plant]\nfmu = "{FAULTY}"\n'
        '[plant.map]\nstate = ["theta_neg", "omega"]\nmeasured = "theta"\n'
    )
    code, _, err = cli("run", str(path), "--rrd", str(tmp_path / "n.rrd"))
    assert code == 2 and "the FMU did not start where it was told: set theta0 = 0.02, omega0 = 0" in err
    assert "read theta_neg = -0.02, omega = 0" in err
    # identify fits to the state read back after every start, so it works on such an FMU
    code, out, err = cli("identify", str(path), "--json")
    assert code == 0, err
    assert json.loads(out)["A"][0][0] == pytest.approx(0.984, abs=1e-3)  # the leg's own A, in -theta


def test_identify_warns_when_the_fmu_steps_otherwise(cli):
    code, _, err = cli("identify", str(FAULTY), "--step", "2e-5", "--json")
    assert code == 0 and "default experiment steps by 1e-05 s; identifying with a communication step of 2e-05 s" in err
    code, _, err = cli("identify", str(FAULTY), "--json")
    assert code == 0 and "default experiment" not in err


def test_a_state_local_with_a_start_value_sets_x0(tmp_path):
    """Tool exports expose their states as locals with initial='exact' (e.g. Dymola's
    damper.phi_rel): mapped as initial_state they set x(0), and the runs match the
    parameter-started ones."""
    from onoff_cosim.orchestrator.campaign.runner import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario
    from onoff_cosim.orchestrator.sim.master import CoSimulation

    path = tmp_path / "locals.toml"
    path.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{FAULTY}"\n'
        '[plant.map]\nmeasured = "phi"\nstate = ["phi", "dphi"]\ninitial_state = ["phi", "dphi"]\n'
    )
    by_locals, by_params = load_scenario(path), load_scenario(_scenario(tmp_path, 0))
    p = scenario_plan(by_params)
    with CoSimulation(by_locals, p) as a, CoSimulation(by_params, p) as b:
        for seed in range(3):
            assert np.array_equal(a.run(seed, log=False).final_state, b.run(seed, log=False).final_state)


def test_no_write_follows_a_planted_link(tmp_path, cli):
    """Links planted at the recording, at every name a temporary could take, and at the lock:
    the recording replaces its link, nothing is written through any of them (issue 19, item 1)."""
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    out = tmp_path / "out"
    out.mkdir()
    for pid in range(os.getpid(), os.getpid() + 50):  # the old predictable names, for the next pids
        (out / f".x.rrd.{pid}.partial.rrd").symlink_to(victim)
        (out / f".x.parquet.{pid}.partial.parquet").symlink_to(victim)
    (out / "x.rrd").symlink_to(victim)
    (out / "x.parquet").symlink_to(victim)
    assert cli("run", "--plant", "discrete", "--rrd", str(out / "x.rrd"))[0] == 0
    assert victim.read_bytes() == b"precious"
    for name in ("x.rrd", "x.parquet"):
        assert not (out / name).is_symlink() and (out / name).stat().st_size > 100
    (out / ".y.rrd.lock").symlink_to(victim)
    code, _, err = cli("run", "--plant", "discrete", "--rrd", str(out / "y.rrd"))
    assert code == 2 and ".y.rrd.lock" in err and "symbolic link" in err
    assert victim.read_bytes() == b"precious" and not (out / "y.rrd").exists()


def test_a_planted_campaign_lock_link_is_refused_and_not_truncated(tmp_path, cli):
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    out = tmp_path / "mc"
    out.mkdir()
    (out / ".lock").symlink_to(victim)
    code, _, err = cli("montecarlo", "paper-smsu", "--plant", "discrete", "--samples", "5", "--out", str(out))
    assert code == 2 and "symbolic link" in err
    assert victim.read_bytes() == b"precious"


def test_a_recording_pair_whose_series_is_a_folder_replaces_neither(tmp_path, cli):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"RRF2 the previous recording")  # a recording by its magic (another file is refused first)
    (tmp_path / "x.parquet").mkdir()
    code, _, err = cli("run", "--plant", "discrete", "--rrd", str(rrd))
    assert code == 2 and "x.parquet" in err and "is a folder" in err
    assert rrd.read_bytes() == b"RRF2 the previous recording"


@pytest.mark.parametrize(
    ("argv", "body", "message"),
    [
        (
            ("montecarlo", "paper-smsu", "--samples", str(10**12), "--plant", "discrete"),
            None,
            "--samples 1000000000000",
        ),
        (("schedule",), "[planning]\nsamples = 100000000000\n", "[planning] samples = 100000000000"),
        (("schedule",), "[task]\nN = 1000000000\n", "[task] N = 1000000000"),
    ],
)
def test_a_request_too_big_for_memory_is_refused_before_allocating(tmp_path, cli, argv, body, message):
    """Refused at once with the memory it would need (issue 19, item 4); nothing written."""
    import resource

    if body is not None:
        path = tmp_path / "big.toml"
        path.write_text('[scenario]\nextends = "paper-smsu"\n' + body)
        argv = (*argv, str(path))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    code, out, err = cli(*argv, "--out", str(tmp_path / "out")) if argv[0] == "montecarlo" else cli(*argv)
    assert code == 2 and message in err and "of memory, more than half of this machine's" in err
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000  # KiB: nothing large was allocated
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("fault", "why"), [(4, "died with signal SIGSEGV"), (5, "the model reports a fault")])
def test_a_plant_failing_in_its_pre_run_probe_exits_3(tmp_path, cli, fault, why):
    """A crash or an FMI error while the FMU is probed is the plant's failure (exit 3), not the
    user's (it was exit 2, issue 18)."""
    code, out, err = cli("run", _scenario(tmp_path, fault, at=0.0), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 3 and "failed before the run, while it was loaded and probed" in err and why in err


def test_a_measured_output_that_is_not_c_x_is_refused(tmp_path, cli):
    """The state mapped right but the sensor mapped to minus the angle (issue 18: a Dymola
    export whose phiA was minus the state flipped every update, cost 0.033 -> 1.55): the probe
    refuses it, naming the output and the sign, before the run."""
    path = tmp_path / "neg-y.toml"
    path.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{FAULTY}"\n[plant.map]\nmeasured = "theta_neg"\n'
    )
    code, _, err = cli("run", str(path), "--rrd", str(tmp_path / "n.rrd"))
    assert code == 2 and "[plant.map] measured: 'theta_neg' reads -" in err and "the sign is flipped" in err
    assert not (tmp_path / "n.rrd").exists()
    path.write_text(path.read_text().replace("[plant.map]", "[model]\nC = [[-1.0, 0.0]]\n[plant.map]"))
    code, _, err = cli("run", str(path), "--rrd", str(tmp_path / "n.rrd"))
    assert code == 0, err  # C = -1 says what the output is: then it is C x


def test_an_fmu_that_enforces_its_default_stop_time_runs_to_the_end_of_the_task(tmp_path, cli):
    """Fault 14 stops at its default experiment's stopTime (2.5 ms) unless the importer defines
    one, as 20-sim's exports do. A 40-step run (4 ms) and identify (60 periods of 0.1 ms, 6 ms)
    define theirs, so both run past 2.5 ms; the FMU itself refuses a step beyond a defined end."""
    path = tmp_path / "stop.toml"
    path.write_text(
        '[scenario]\nextends = "paper-smsu"\n[task]\nN = 40\n'
        f'[plant]\nfmu = "{FAULTY}"\n[plant.parameters]\nfault = 14\n'
    )
    code, out, err = cli("run", str(path), "--rrd", str(tmp_path / "s.rrd"), "--json")
    assert code == 0, err
    assert json.loads(out)["error"] is None and "finish time" not in err
    code, out, err = cli("identify", str(path), "--json")
    assert code == 0, err
    assert json.loads(out)["A"][0][0] == pytest.approx(0.984, abs=1e-3)  # the leg's own A

    from onoff_cosim.plant_fmu import FMUStepError, ensure_built
    from onoff_cosim.plant_fmu.fmu import CoSimulationFMU, inspect_fmu

    fmu = CoSimulationFMU(inspect_fmu(ensure_built(FAULTY)))
    try:
        fmu.set("fault", 14)
        fmu.start(stop_time=1e-4)
        fmu.do_step(0.0, 1e-4)
        with pytest.raises(FMUStepError, match="Exceeded model finish time"):
            fmu.do_step(1e-4, 1e-5)
    finally:
        fmu.close()
