"""Issue 29, section 3: hostile and careless inputs. Each case is refused with exit 2 naming
the file, field or variable (or handled as the README says), never a traceback."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from onoff_cosim.orchestrator.config.limits import MAX_EXTENDS_DEPTH, MAX_SCENARIO_BYTES
from onoff_cosim.orchestrator.config.scenario import load_scenario


def _chain(folder: Path, length: int) -> Path:
    """Scenario files s0 ... s{length-1}, each extending the one before; s0 extends paper-smsu."""
    (folder / "s0.toml").write_text('[scenario]\nextends = "paper-smsu"\n')
    for i in range(1, length):
        (folder / f"s{i}.toml").write_text(f'[scenario]\nextends = "s{i - 1}.toml"\n')
    return folder / f"s{length - 1}.toml"


def test_extends_a_thousand_deep_is_refused_naming_the_file(tmp_path, cli):
    top = _chain(tmp_path, 1000)  # a RecursionError traceback before
    code, out, err = cli("schedule", top)
    assert code == 2 and out == ""
    deepest = 1000 - MAX_EXTENDS_DEPTH  # the file whose extends would be one too many
    assert f"s{deepest}.toml: [scenario] extends: 's{deepest - 1}.toml' would be file 33" in err
    assert str(top) in err and "at most 32 scenario files" in err
    assert "Traceback" not in err


def test_a_chain_of_extends_at_the_limit_loads(tmp_path):
    top = _chain(tmp_path, MAX_EXTENDS_DEPTH - 1)  # with paper-smsu: 32 files
    assert load_scenario(top).model.N == 25
    with pytest.raises(ValueError, match="would be file 33"):
        load_scenario(_chain(tmp_path, MAX_EXTENDS_DEPTH))


def test_a_scenario_larger_than_toml_reads_quickly_is_refused(tmp_path, cli):
    big = tmp_path / "big.toml"
    big.write_text('[scenario]\nextends = "paper-smsu"\n' + "#" * MAX_SCENARIO_BYTES + "\n")
    code, _, err = cli("schedule", big)
    assert code == 2 and f"scenario {big}: 1 MiB, more than the 1 MiB such a file can be" in err


def test_a_chain_of_extends_larger_than_one_scenario_may_be_is_refused(tmp_path, cli):
    half = "#" * (MAX_SCENARIO_BYTES // 2 + 10) + "\n"
    (tmp_path / "base.toml").write_text('[scenario]\nextends = "paper-smsu"\n' + half)
    top = tmp_path / "top.toml"
    top.write_text('[scenario]\nextends = "base.toml"\n' + half)
    code, _, err = cli("schedule", top)
    assert code == 2
    assert f"{top}: the files of its extends chain hold more than 1 MiB together (at {tmp_path / 'base.toml'})" in err


def test_a_plant_step_of_too_many_fmu_steps_a_period_is_refused(tmp_path, cli):
    tiny = tmp_path / "tiny.toml"  # 1e8 steps a period: accepted and ran without end before
    tiny.write_text('[scenario]\nextends = "paper-smsu"\n[plant]\nstep = 1e-12\n')
    code, _, err = cli("run", tiny, "--rrd", tmp_path / "tiny.rrd")
    assert code == 2
    assert f"{tiny}: [plant] step: 1e-12 s is 1e+08 FMU steps a control period (Ts = 0.0001 s), more than " in err
    assert "the 10000 a period may take; choose a step of at least 1e-08 s" in err
    assert not list(tmp_path.glob("tiny.*rrd*"))
    at_bound = tmp_path / "bound.toml"
    at_bound.write_text('[scenario]\nextends = "paper-smsu"\n[plant]\nstep = 1e-8\n')
    assert load_scenario(at_bound).plant.step == 1e-8


def test_identify_refuses_a_step_of_too_many_fmu_steps_a_period(cli, piezoleg_fmu):
    argv = ("identify", piezoleg_fmu, "--command", "u", "--state", "theta,omega", "--step", "1e-12")
    code, _, err = cli(*argv)
    assert code == 2 and "--step 1e-12: 1e+08 FMU steps a period of --Ts 0.0001 s, more than the 10000" in err


def test_progress_on_a_stderr_that_is_not_a_terminal_is_whole_lines(capsys):
    from onoff_cosim.orchestrator.campaign.runner import Progress
    from onoff_cosim.orchestrator.notes import StatusLine, error

    line = StatusLine("planning x", after=0.0)
    line("Step 2")
    error("boom")  # ran into the progress line before ("0.0 sonoff-cosim: error: ...")
    line.close()
    err = capsys.readouterr().err
    assert "\r" not in err
    first, second, last = err.splitlines(keepends=True)
    assert first.startswith("planning x: Step 2 (") and first.endswith(" s)\n")
    assert second == "onoff-cosim: error: boom\n" and last.startswith("planning x: Step 2 (")
    bar = Progress(100, "mc")
    bar.advance(0)
    for _ in range(20):
        bar.advance(5)
    lines = capsys.readouterr().err.splitlines(keepends=True)
    assert [int(line.split("] ")[1].split("/")[0]) for line in lines] == list(range(0, 101, 10))
    assert all(line.startswith("mc [") and line.endswith(" s\n") for line in lines)


def test_a_message_ends_the_status_line_a_terminal_shows(capsys, monkeypatch):
    from onoff_cosim.orchestrator import notes

    monkeypatch.setattr(notes, "stderr_is_terminal", lambda: True)
    line = notes.StatusLine("planning x", after=0.0)
    line("Step 2")
    notes.error("boom")
    err = capsys.readouterr().err
    assert err.startswith("\rplanning x: Step 2 (") and err.endswith(" s)\nonoff-cosim: error: boom\n")
    line.close()  # a line of its own, not a rewrite of the error
    assert capsys.readouterr().err.startswith("\rplanning x: Step 2 (")


def test_a_campaign_that_fails_says_so_on_a_line_of_its_own(tmp_path, cli):
    # the Faulty leg's doStep errs from t = 1 ms: after the probe (one period, 0.1 ms), in every sample
    faulty = Path(__file__).resolve().parents[1] / "fmus" / "Faulty"
    fail = tmp_path / "fail.toml"
    fail.write_text(
        f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{faulty}"\n'
        "[plant.parameters]\nfault = 5\nfault_time = 1e-3\n"
    )
    code, _, err = cli("montecarlo", fail, "--samples", "10", "--out", tmp_path / "mc")
    assert code == 3 and "\r" not in err
    bar = next(line for line in err.splitlines() if line.startswith("fail (fmu) ["))
    assert re.search(r"\] 0/10 +\d+\.\d s$", bar)
    assert "\nonoff-cosim: error: the plant failed: " in err


def _crafted_recording(path: Path, summary: str, entity: str) -> None:
    """A real .rrd (Rerun's own writer) whose summary and an entity carry what the file's author chose."""
    import rerun as rr

    rec = rr.RecordingStream("onoff-cosim", recording_id="crafted")
    rec.save(str(path))
    rec.log("summary", rr.TextDocument(summary, media_type="text/markdown"), static=True)
    rec.log(entity, rr.Scalars([1.0]))
    rec.flush()
    rec.disconnect()


def test_inspect_escapes_the_control_characters_a_recording_carries(tmp_path, cli):
    evil = tmp_path / "evil.rrd"
    # clear the screen, home, set the title, a C1 CSI, a carriage return, a right-to-left override
    summary = "# run\n\tcost 1\x1b[2J\x1b[H\x1b]0;pwned\x07 \x9b31m \r over \u202e rlo \\x1b"
    _crafted_recording(evil, summary, "evil\x1b]0;t\x07/\u202ename")
    code, out, _ = cli("inspect", evil)
    assert code == 0
    assert "# run\n\tcost 1\\x1b[2J\\x1b[H\\x1b]0;pwned\\x07 \\x9b31m \\x0d over \\u202e rlo \\x1b\n" in out
    assert not any(ord(ch) < 0x20 and ch not in "\n\t" or 0x7F <= ord(ch) <= 0x9F for ch in out)
    assert "\u202e" not in out and "/summary " in out
    code, out, _ = cli("inspect", evil, "--json")
    assert code == 0 and all(ord(ch) < 0x7F for ch in out) and json.loads(out)["summary"] == summary


def _library_identifiers() -> set[str]:
    """Every identifier in the C sources an export or its controller FMU compiles beside the plan."""
    from onoff_cosim.orchestrator.export.tails import CSRC
    from onoff_cosim.plant_fmu import build

    sources = [*CSRC.rglob("*.[ch]"), *(Path(build.__file__).parent / "csrc" / "common").glob("*.[ch]")]
    assert len(sources) >= 8
    return {word for path in sources for word in re.findall(r"\b[A-Za-z_]\w*\b", path.read_text())}


HOSTILE_NAMES = ["onoff", "ONOFF", "onoff_err", "Onoff-x", "fmi2", "λπ-ü", "_A", "__x", "a__b", "9", "", "-", "ü"]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_a_scenario_name_cannot_give_a_c_name_the_library_or_c_holds(name):
    from onoff_cosim.orchestrator.export.controller import c_identifier

    library = _library_identifiers()
    assert {"onoff_plan", "onoff_controller", "ONOFF_PLAN"} <= library
    ident = c_identifier(name)
    made = {f"{ident}_plan", f"{ident}_controller", f"{ident.upper()}_PLAN_H"}
    assert not made & library, made & library
    assert re.fullmatch(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*", ident), ident  # no _X, no __, ASCII


def test_c_identifiers_transliterate_and_keep_plain_names():
    from onoff_cosim.orchestrator.export.controller import c_identifier

    assert c_identifier("paper-tmtu-high") == "paper_tmtu_high"  # the README's name, unchanged
    assert c_identifier("onoff") == "plan_onoff" and c_identifier("Émile") == "Emile"
    assert c_identifier("λπ-ü") == "u3bb_u3c0_u"  # was _____plan, which C reserves
    assert c_identifier("3d") == "plan_3d"


@pytest.mark.parametrize("stem", ["onoff", "λπ-ü"])
def test_an_export_of_a_scenario_named_like_the_library_compiles(tmp_path, cli, stem):
    scenario = tmp_path / f"{stem}.toml"  # onoff.toml did not compile: onoff_plan is the library's type
    scenario.write_text('[scenario]\nextends = "paper-smsu"\n')
    code, out, err = cli("export-controller", scenario, "--out", tmp_path / "ctl", "--no-fmu", "--json")
    assert code == 0, err
    plan_c = {"onoff": "plan_onoff_plan.c", "λπ-ü": "u3bb_u3c0_u_plan.c"}[stem]
    assert plan_c in json.loads(out)["files"] and (tmp_path / "ctl" / plan_c).is_file()


def test_a_name_too_long_for_an_export_is_refused_before_planning(tmp_path, cli, monkeypatch):
    from onoff_cosim.orchestrator.cli import commands

    def no_planning(*args, **kwargs):
        raise AssertionError("planned")

    monkeypatch.setattr(commands, "_plan_for", no_planning)
    scenario = tmp_path / ("n" * 245 + ".toml")  # failed only after planning and the compile before
    scenario.write_text('[scenario]\nextends = "paper-smsu"\n')
    code, _, err = cli("export-controller", scenario, "--out", tmp_path / "ctl")
    assert code == 2 and not (tmp_path / "ctl").exists()
    assert f"scenario '{'n' * 37}...': its name makes a C identifier of 245 characters, more than the 64" in err


def _stage(folder: Path) -> Path:
    stage = folder / "stage.toml"
    stage.write_text('[scenario]\nextends = "paper-smsu"\n')
    return stage


def test_schedule_out_onto_its_scenario_or_another_file_is_refused(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    stage = _stage(tmp_path)
    text = stage.read_text()
    (tmp_path / "link.json").symlink_to(stage)
    os.link(stage, tmp_path / "hard.json")
    (tmp_path / "notes.json").write_text('{"mine": true}')
    for out in ("stage.toml", "./stage.toml", "link.json", "hard.json"):  # was replaced with JSON, exit 0
        code, _, err = cli("schedule", "stage.toml", "--out", out)
        assert code == 2 and f"--out {Path(out)}: that is the scenario ({stage}), which this command reads" in err
    base = tmp_path / "base.toml"  # a file the scenario extends is an input too
    base.write_text('[scenario]\nextends = "paper-smsu"\n')
    (tmp_path / "top.toml").write_text('[scenario]\nextends = "base.toml"\n')
    code, _, err = cli("schedule", "top.toml", "--out", "base.toml")
    assert code == 2 and f"that is the scenario ({base})" in err
    code, _, err = cli("schedule", "stage.toml", "--out", "notes.json")
    assert code == 2 and "--out notes.json: an existing file that is not a plan file" in err
    assert stage.read_text() == text and base.read_text().startswith("[scenario]")
    assert (tmp_path / "notes.json").read_text() == '{"mine": true}'
    for _ in range(2):  # a plan file is replaced by a new one
        code, _, err = cli("schedule", "stage.toml", "--out", "plan.json")
        assert code == 0, err


def test_the_other_outputs_refuse_an_input_or_another_kind_of_file(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    stage = _stage(tmp_path)
    (tmp_path / "notes.rrd").write_text("mine")
    (tmp_path / "x.rrd").symlink_to(stage)
    (tmp_path / "run.parquet").write_text("mine")
    code, _, err = cli("schedule", "stage.toml", "--out", "plan.json")
    assert code == 0
    cases = [
        (["lut", "stage.toml", "--out", "stage.toml"], f"--out stage.toml: that is the scenario ({stage})"),
        (["lut", "stage.toml", "--out", "plan.json"], "--out plan.json: an existing file that is not a lookup table"),
        (["lut", "stage.toml", "--out", "stage.json"], "--out stage.json: its C header stage.h: "),
        (["run", "stage.toml", "--plant", "discrete", "--rrd", "x.rrd"], "--rrd x.rrd: that is the scenario"),
        (["run", "stage.toml", "--plant", "discrete", "--rrd", "notes.rrd"], "not a Rerun recording"),
        (["run", "stage.toml", "--plant", "discrete", "--rrd", "run.rrd"], "its time series run.parquet: an exi"),
        (
            ["run", "stage.toml", "--plant", "discrete", "--plan", "plan.json", "--save", "plan.json"],
            "--save plan.json: that is the --plan file (plan.json)",
        ),  # fmt: skip
        (["montecarlo", "stage.toml", "--plant", "discrete", "--rrd", "x.rrd"], "--rrd x.rrd: that is the scenario"),
        (["build-fmu", "--out", "plan.json"], "--out plan.json: an existing file that is not an FMU"),
    ]
    (tmp_path / "stage.h").write_text("int mine;\n")
    for argv, message in cases:
        code, _, err = cli(*argv)
        assert code == 2 and message in err, (argv, err)
    assert (tmp_path / "stage.h").read_text() == "int mine;\n" and not (tmp_path / "stage.json").exists()
    assert stage.read_text().startswith("[scenario]") and (tmp_path / "notes.rrd").read_text() == "mine"


def _held_at_exit(argv: list[str]) -> subprocess.Popen:
    """The command in a process of its own, held in its exit handlers until a signal is handled."""
    code = textwrap.dedent(
        """
        import atexit, sys, time
        sys.argv[0] = "onoff-cosim"
        from onoff_cosim.orchestrator.cli import exiting, main
        def held():  # runs before the command's own last handler, as any other exit handler
            print("exiting", file=sys.stderr, flush=True)
            for _ in range(3000):
                if exiting._EXIT["code"] == 130:
                    break
                time.sleep(0.02)
        atexit.register(held)
        sys.exit(main())
        """
    )
    cmd = [sys.executable, "-c", code, *argv]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, text=True)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_command_exits_is_status_130(sig):
    proc = _held_at_exit(["schedule", "paper-smsu", "--json"])
    try:
        lines = []
        for line in proc.stderr:  # until the command has printed its results and is exiting
            lines.append(line)
            if line == "exiting\n":
                break
        assert lines[-1:] == ["exiting\n"], lines
        os.killpg(proc.pid, sig)  # was status -2 (ended by the signal) for a SIGINT here
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err
        assert json.loads(out)["scenario"] == "paper-smsu" and "Traceback" not in err
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_a_sigint_while_the_command_starts_is_status_130_without_a_traceback():
    code = textwrap.dedent(
        """
        import os, signal, sys
        sys.argv[0] = "onoff-cosim"
        import onoff_cosim.orchestrator.cli.exiting
        os.kill(os.getpid(), signal.SIGINT)  # a Ctrl-C before main runs (its imports take a second and more)
        import onoff_cosim.orchestrator.cli
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, text=True
    )
    try:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 130 and err == "onoff-cosim: interrupted\n"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_a_program_importing_the_cli_keeps_its_own_exit():
    code = "import sys; import onoff_cosim.orchestrator.cli; print(sys.excepthook is sys.__excepthook__); sys.exit(7)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 7 and proc.stdout == "True\n"


def _digests(folder: Path) -> dict:
    import hashlib

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _disk_full(monkeypatch):
    """The recording's one write fails as on a full disk; everything else (the run, the encoding) is real."""
    from onoff_cosim.orchestrator.record import run as record_run

    def full(path, data):
        Path(path).write_bytes(data[: len(data) // 2])  # what fitted, then the disk was full
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(record_run, "write_bytes", full)


def test_a_disk_full_while_the_recording_is_written_keeps_the_previous_pair(tmp_path, cli, monkeypatch):
    runs = tmp_path / "runs"
    rrd = runs / "run.rrd"
    code, _, err = cli("run", "--plant", "discrete", "--rrd", rrd)
    assert code == 0, err
    before = _digests(runs)
    assert {"run.rrd", "run.parquet"} <= set(before)
    _disk_full(monkeypatch)  # was a RuntimeError traceback from Rerun's writer, exit 1, no results
    code, out, err = cli("run", "--plant", "discrete", "--seed", "1", "--rrd", rrd)
    assert code == 2 and out.startswith("final state")
    assert f"the run finished but its recording {rrd} could not be written ([Errno 28] No space left" in err
    assert "its results are above" in err and "Traceback" not in err
    assert _digests(runs) == before  # the previous pair, byte for byte; no temporary left


def test_a_disk_full_while_a_campaign_recording_is_written_prints_the_results(tmp_path, cli, monkeypatch):
    _disk_full(monkeypatch)
    rrd, out_dir = tmp_path / "mc.rrd", tmp_path / "mc"
    argv = ("montecarlo", "paper-smsu", "--plant", "discrete", "--samples", "50", "--out", out_dir, "--rrd", rrd)
    code, out, err = cli(*argv, "--json")
    assert code == 2 and json.loads(out)["samples"] == 50
    assert f"the campaign finished but its recording {rrd} could not be written (No space left on device)" in err
    assert not rrd.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".mc.rrd")]


def test_an_unexpected_error_keeps_python_s_status_1():
    code = textwrap.dedent(
        """
        import sys
        sys.argv[0] = "onoff-cosim"
        from onoff_cosim.orchestrator.cli import commands, main
        def broken(args):
            raise RuntimeError("a bug")
        commands.cmd_schedule = broken
        sys.exit(main())
        """
    )
    proc = subprocess.run([sys.executable, "-c", code, "schedule", "paper-smsu"], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 1 and "RuntimeError: a bug" in proc.stderr


def _lock_holder(lock: Path) -> subprocess.Popen:
    """Another process holding the recording's lock until its stdin closes."""
    code = textwrap.dedent(
        f"""
        import sys
        from onoff_cosim.plant_fmu import exclusive_lock
        with exclusive_lock({str(lock)!r}):
            print("held", flush=True)
            sys.stdin.read()
        """
    )
    return subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, start_new_session=True
    )


@pytest.mark.parametrize("command", ["run", "montecarlo"])
def test_a_second_command_on_a_recording_being_written_is_refused(tmp_path, cli, command):
    rrd = tmp_path / "same.rrd"
    lock = tmp_path / ".same.rrd.lock"
    argv = [command, "paper-smsu", "--plant", "discrete", "--rrd", rrd]
    argv += ["--samples", "50", "--out", tmp_path / "mc"] if command == "montecarlo" else []
    holder = _lock_holder(lock)  # before: both exit 0, one recording lost without a word
    try:
        assert holder.stdout.readline() == "held\n"
        code, out, err = cli(*argv)
        assert code == 2 and out == ""
        assert f"--rrd {rrd}: another onoff-cosim (pid {holder.pid}) is writing this recording now; this one is " in err
        assert "refused, not queued" in err and not rrd.exists()
        holder.stdin.close()
        assert holder.wait(timeout=120) == 0
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(holder.pid, signal.SIGKILL)
        holder.wait()
    assert not lock.exists()  # its holder removed it
    code, _, err = cli(*argv)
    assert code == 0, err
    assert rrd.is_file() and not lock.exists()  # and so did this command (it stayed behind before)


def test_a_lock_removed_by_its_holder_is_not_held_by_two(tmp_path):
    """The process that waited on a lock file its holder then removed takes the new file, so
    the two never hold it at once (threads: one flock each, as two processes)."""
    import threading

    from onoff_cosim.plant_fmu import exclusive_lock

    lock = tmp_path / ".x.lock"
    inside, order = threading.Lock(), []

    def worker(name):
        for _ in range(50):
            with exclusive_lock(lock):
                assert inside.acquire(blocking=False), "two holders at once"
                order.append(name)
                inside.release()

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(order) == 150 and not lock.exists()
