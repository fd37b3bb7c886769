"""Issue 19: careless and hostile input. Every case is exit 2 (the user's or the
environment's error) naming the file, key or flag, never a traceback (exit 1), and
nothing finished is lost."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from onoff_cosim.orchestrator.cli.main import main


def _files(tmp_path):
    """The malformed inputs, written once per test."""
    (tmp_path / "five.toml").write_text("scenario = 5\n")
    (tmp_path / "latin1.toml").write_bytes(b"[scenario]\ndescription = '\xe9t\xe9'\n")
    (tmp_path / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    (tmp_path / "levels.toml").write_text('[scenario]\nextends = "paper-smsu"\n[input]\nlevels = [0, 1e308]\n')
    (tmp_path / "latin1.json").write_bytes(b'{"k": "\xe9"}')
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    (tmp_path / "folder.json").mkdir()
    os.mkfifo(tmp_path / "fifo.json")
    (tmp_path / "tolerance.toml").write_text(
        '[scenario]\nextends = "paper-smsu"\n[plant]\ninterface = "model-exchange"\ntolerance = 1e-300\n'
    )


CASES = [
    (["schedule", "five.toml"], "scenario = 5 is not a table"),
    (["schedule", "latin1.toml"], "latin1.toml: not UTF-8 text"),
    (["schedule", "deep.toml"], "deep.toml: arrays or tables nested too deeply"),
    (["schedule", "levels.toml"], "[input] levels: must be at most 1e100 in magnitude"),
    (["run", "tolerance.toml"], "[plant] tolerance: must be a relative tolerance from 1e-14"),  # was exit 3
    (["build-fmu", "--out", "/proc/x.fmu"], "/proc/x.fmu: cannot write in /proc"),  # named the temporary
    (["lut", "--samples", "1000000000000"], "--samples 1000000000000: needs about"),  # a traceback before
    (["bruteforce", "paper-smsu", "--samples", "1000000000000"], "--samples 1000000000000: needs about"),
    (["bruteforce", "paper-smsu", "--check-samples", "1000000000000"], "--check-samples 1000000000000: needs"),
    (["energy", "--samples", "1000000000000"], "--samples 1000000000000: needs about"),
    (["energy", "--max-measurements", "1000000"], "--max-measurements 1000000: paper-smsu has 25 steps"),
    (["reproduce", "--out", "r", "--grid-samples", "1000000000000"], "--grid-samples 1000000000000: needs"),
    (["reproduce", "--out", "r", "--fresh-samples", "1000000000000"], "--fresh-samples 1000000000000: needs"),
    (["run", "--plant", "discrete", "--bind", "0.0.0.0"], "--bind 0.0.0.0: the address --serve listens on"),
    (["run", "--plant", "discrete", "--seed", "-1"], "argument --seed: -1 is less than 0"),
    (["identify", "paper-smsu", "--levels", "a,b"], "argument --levels: 'a,b' is not a comma-separated list"),
    (["identify", "paper-smsu", "--levels", "0,20"], "--levels are for a bare FMU"),
    (["identify", "leg.fmu", "--Ts", "0"], "argument --Ts: 0 must be a finite number above 0"),
    (["identify", "leg.fmu", "--Ts", "nan"], "argument --Ts: nan must be a finite number above 0"),
    (["energy", "--weights", "abc"], "argument --weights: 'abc' is not a comma-separated list"),
    (["bruteforce", "paper-smsu", "--samples", "0"], "argument --samples: 0 is less than 1"),
    (["lut", "--samples", "0"], "argument --samples: 0 is less than 1"),
    (["run", "--plant", "discrete", "--lut", "latin1.json"], "--lut latin1.json: not UTF-8 text"),
    (["run", "--plant", "discrete", "--lut", "deep.json"], "--lut deep.json: not a lookup table (arrays nested"),
    (["run", "--plant", "discrete", "--lut", "folder.json"], "--lut folder.json: a folder"),
    (["run", "--plant", "discrete", "--lut", "fifo.json"], "--lut fifo.json: not a regular file"),  # blocked before
    (["run", "--plant", "discrete", "--lut", "/dev/zero"], "--lut /dev/zero: not a regular file"),
    (["run", "--plant", "discrete", "--plan", "deep.json"], "--plan deep.json: cannot read it as a plan file"),
    (["run", "--plant", "discrete", "--plan", "fifo.json"], "--plan fifo.json: not a regular file"),
]


@pytest.mark.parametrize(("argv", "message"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_exit_2_with_what_is_wrong(tmp_path, capsys, monkeypatch, argv, message):
    _files(tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own exit, with our type's message
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err


def test_an_unwritable_cache_says_what_to_set(tmp_path, cli, monkeypatch):
    monkeypatch.setenv("ONOFF_COSIM_CACHE", "/proc/no-cache-here")
    code, _, err = cli("run", "--rrd", tmp_path / "x.rrd")
    assert code == 2 and "cannot create the FMU cache folder /proc/no-cache-here" in err
    assert "set ONOFF_COSIM_CACHE to a folder you can write" in err


@pytest.mark.slow  # Rerun's SDK tries to connect for 11 s
def test_a_viewer_that_cannot_be_reached_keeps_the_run(tmp_path, cli):
    """--connect to nothing was a traceback after the run (exit 1, results not printed): now
    the results and the recording come first, then exit 2 naming the viewer and the file."""
    rrd = tmp_path / "r.rrd"
    code, out, err = cli(
        "run", "--plant", "discrete", "--rrd", rrd, "--json", "--connect", "--url", "rerun+http://127.0.0.1:1/proxy"
    )
    assert code == 2 and "the Rerun viewer could not be reached" in err and f"the recording is in {rrd}" in err
    assert json.loads(out)["cost"] > 0 and rrd.stat().st_size > 0


def _listening(port: int) -> set[str]:
    """The IPv4 addresses listening on ``port`` (from /proc/net/tcp; state 0A is LISTEN)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hexport = local.split(":")
        if state == "0A" and int(hexport, 16) == port:
            found.add(".".join(str(int(address[i : i + 2], 16)) for i in (6, 4, 2, 0)))
    return found


def _processes() -> dict[int, tuple[str, int]]:
    """Every live (not zombie) process: its name and its parent's pid, from /proc."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            text = stat.read_text()
            name, rest = text[text.index("(") + 1 : text.rindex(")")], text[text.rindex(")") + 2 :].split()
            if rest[0] != "Z":
                found[int(stat.parent.name)] = (name, int(rest[1]))
    return found


def _children(pid: int) -> dict[int, str]:
    """The live children of ``pid`` and their names."""
    return {child: name for child, (name, parent) in _processes().items() if parent == pid}


def _alive(pid: int | None, name: str = "rerun") -> bool:
    return pid is not None and _processes().get(pid, ("", 0))[0] == name


@contextlib.contextmanager
def _serving(tmp_path, *flags):
    """`run --serve --headless` in a session of its own, until it says what it serves: yields
    the process, that line and the server's pid. Ended afterwards whatever happened, with its
    group and the server (which runs in a session of its own)."""
    argv = [sys.executable, "-m", "onoff_cosim.orchestrator", "run", "--plant", "discrete"]
    argv += ["--rrd", str(tmp_path / "r.rrd"), "--serve", "--headless", *flags]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, start_new_session=True)
    servers: dict[int, str] = {}
    try:
        line = ""
        for line in proc.stderr:  # ends at EOF if the command ends without serving
            if "serving " in line:
                break
        servers = {pid: name for pid, name in _children(proc.pid).items() if name == "rerun"}
        yield proc, line, next(iter(servers), None)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        for pid in servers:
            if _alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)


def _served(url: str, into: Path) -> dict:
    """What Rerun's server at ``url`` holds, as :func:`recording_contents` reads it: Rerun's own
    client saves what the server sends until the file holds the recording's summary (or 120 s)."""
    import rerun_cli

    from onoff_cosim.orchestrator.record.run import recording_contents

    binary = Path(rerun_cli.__file__).parent / "rerun"
    client = subprocess.Popen(
        [str(binary), "--save", str(into), "--connect", url],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline, got = time.monotonic() + 120, {}
        while time.monotonic() < deadline and not got.get("summary"):
            time.sleep(0.5)
            with warnings.catch_warnings(), contextlib.suppress(Exception):  # a file still being written
                warnings.simplefilter("ignore")
                got = recording_contents(into)
        return got
    finally:
        os.killpg(client.pid, signal.SIGKILL)
        client.wait()


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads Linux's /proc/net/tcp")
def test_serve_listens_on_loopback_only(tmp_path):
    """`run --serve` bound the web viewer to 0.0.0.0:9090 (anyone who could reach the machine
    opened the recording); now 127.0.0.1 unless --bind says otherwise, the URL on stderr. The
    server holds the written file's recording, blueprint included, and ends with the command."""
    from rerun.chunk import RrdReader

    from onoff_cosim.orchestrator.record.run import GRPC_PORT, WEB_VIEWER_PORT, recording_contents

    if _listening(WEB_VIEWER_PORT) or _listening(GRPC_PORT):
        pytest.skip("the viewer's ports are taken on this machine")
    with _serving(tmp_path) as (proc, line, server):
        assert "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy" in line
        assert _listening(WEB_VIEWER_PORT) == {"127.0.0.1"} and _listening(GRPC_PORT) == {"127.0.0.1"}
        got = tmp_path / "served.rrd"
        assert _served("rerun+http://127.0.0.1:9876/proxy", got) == recording_contents(tmp_path / "r.rrd")
        with warnings.catch_warnings():  # Rerun's client wrote it as a stream, with no footer
            warnings.simplefilter("ignore")
            assert len(RrdReader(str(got)).blueprints()) == 1  # the file's default blueprint came along
        proc.send_signal(signal.SIGINT)
        assert proc.wait(120) == 0
        assert not _alive(server)  # the command waited for its server to end
    assert not _listening(WEB_VIEWER_PORT) and not _listening(GRPC_PORT)


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads Linux's /proc/net/tcp")
def test_serve_leaves_no_server_behind_when_killed(tmp_path):
    """SIGKILL of `run --serve` left Rerun's server running, orphaned, on its ports and a core
    (the binary spun while serving a file). It now dies with the command (PR_SET_PDEATHSIG) and
    idles while it serves. An address of 127/8 of its own keeps clear of other test runs."""
    import random

    from onoff_cosim.orchestrator.record.run import GRPC_PORT, WEB_VIEWER_PORT

    if "0.0.0.0" in _listening(WEB_VIEWER_PORT) | _listening(GRPC_PORT):
        pytest.skip("the viewer's ports are taken on every address of this machine")
    bind = f"127.{random.randrange(1, 255)}.{random.randrange(0, 256)}.{random.randrange(1, 255)}"
    with _serving(tmp_path, "--bind", bind) as (proc, line, server):
        assert f"(listening on {bind})" in line and server is not None, line
        assert _listening(WEB_VIEWER_PORT) >= {bind} and _listening(GRPC_PORT) >= {bind}
        ticks = _cpu_ticks(server)
        time.sleep(2.0)
        # a core spun is 2 s of CPU in these 2 s, whatever the load; an idle server uses next to none
        assert (_cpu_ticks(server) - ticks) / os.sysconf("SC_CLK_TCK") < 0.5
        os.kill(proc.pid, signal.SIGKILL)  # the command only, not its group
        assert proc.wait(60) == -signal.SIGKILL
        deadline = time.monotonic() + 2.0
        while _alive(server) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(server)
    assert bind not in _listening(WEB_VIEWER_PORT) | _listening(GRPC_PORT)


def _cpu_ticks(pid: int) -> int:
    """User and system clock ticks ``pid`` has used (from /proc/PID/stat)."""
    text = Path(f"/proc/{pid}/stat").read_text()
    fields = text[text.rindex(")") + 2 :].split()
    return int(fields[11]) + int(fields[12])


def test_a_folder_holding_someone_elses_files_is_not_a_campaign_folder(tmp_path, cli):
    """`montecarlo --out` into a folder with another tool's summary.json overwrote it."""
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "summary.json").write_text('{"theirs": true}')
    argv = ["montecarlo", "paper-smsu", "--plant", "discrete", "--samples", 4, "--out", out, "--quiet"]
    code, _, err = cli(*argv)
    assert code == 2 and "holds files (summary.json) but no campaign.json" in err, err
    assert json.loads((out / "summary.json").read_text()) == {"theirs": True}
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]  # no lock, no chunks left behind


@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_a_chunk_that_is_not_a_file_stops_a_resume(tmp_path, cli, kind):
    """A folder where a chunk belongs was a traceback on --resume; a FIFO blocked for ever."""
    out = tmp_path / "camp"
    argv = ["montecarlo", "paper-smsu", "--plant", "discrete", "--samples", 4, "--out", out, "--quiet"]
    assert cli(*argv)[0] == 0
    chunk = next((out / "chunks").glob("samples-*.npz"))
    chunk.unlink()
    chunk.mkdir() if kind == "folder" else os.mkfifo(chunk)
    code, _, err = cli(*argv, "--resume")
    assert code == 2 and f"{chunk} is not a plain file" in err, err


def _accepts(port: int) -> bool:
    import socket

    try:
        socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
        return True
    except OSError:
        return False


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    """A Dask process in its own session (killed as a group: the worker with its nanny)."""
    log = (cwd / f"{argv[1]}-{time.monotonic_ns()}.log").open("w")
    return subprocess.Popen(argv, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


@pytest.mark.dask
@pytest.mark.slow
def test_fmu_campaign_on_standard_dask_workers_with_one_killed(tmp_path, monkeypatch):
    """`dask worker` processes are daemonic: the plant's isolation child could not start there
    (exit 1, a traceback). A real scheduler and two workers, started in their own folder so
    that the scenario's relative path means nothing to them; one worker (with its nanny) is
    killed as soon as the first chunk is saved. The campaign equals the local one."""
    pytest.importorskip("distributed")
    import threading

    import numpy as np

    from onoff_cosim.orchestrator.campaign.runner import run_campaign

    bin_dir = Path(sys.executable).parent
    elsewhere = tmp_path / "workers"
    elsewhere.mkdir()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.toml").write_text('[scenario]\nextends = "paper-smsu"\n')
    port = 8700 + os.getpid() % 200
    address = f"tcp://127.0.0.1:{port}"
    dask = str(bin_dir / "dask")
    procs = [_start([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], tmp_path)]
    try:
        deadline = time.monotonic() + 300  # the scheduler up (a fixed 3 s was too little on a loaded machine)
        while not _accepts(port):
            assert procs[0].poll() is None and time.monotonic() < deadline, "the dask scheduler did not start"
            time.sleep(0.2)
        for _ in range(2):
            procs.append(_start([dask, "worker", address, "--nthreads", "1", "--no-dashboard"], elsewhere))
        local = run_campaign("mine.toml", samples=200, seed=4, out_dir=tmp_path / "local", progress=False)
        saved_at_kill = []

        def kill_one() -> None:
            chunks = tmp_path / "dask" / "chunks"
            deadline = time.monotonic() + 120
            while not any(chunks.glob("samples-*.npz")) and time.monotonic() < deadline:
                time.sleep(0.05)
            os.killpg(procs[1].pid, signal.SIGKILL)
            saved_at_kill.append(len(list(chunks.glob("samples-*.npz"))))

        killer = threading.Thread(target=kill_one)
        killer.start()
        remote = run_campaign(
            "mine.toml", samples=200, seed=4, out_dir=tmp_path / "dask", dask_address=address, progress=False
        )
        killer.join()
        assert procs[1].poll() is not None and saved_at_kill[0] < 4  # killed with chunks still to run
    finally:
        for proc in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    for key in ("cost", "open_loop_cost", "switches", "final_state"):
        np.testing.assert_array_equal(remote.rows[key], local.rows[key])
    assert remote.rows["index"].tolist() == list(range(200))


def test_a_worker_that_reads_another_scenario_refuses_the_chunk(tmp_path):
    """Workers find a scenario file by its absolute path; one whose file there differs from the
    one planned with (another machine, an edit since) refuses instead of running it."""
    from onoff_cosim.orchestrator.campaign.runner import ChunkTask, run_chunk, scenario_digest
    from onoff_cosim.orchestrator.config.plans import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario
    from onoff_cosim.orchestrator.errors import UserError

    path = tmp_path / "mine.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n')
    scenario = load_scenario(path)
    task = ChunkTask(str(path), (0,), 0, "discrete", "exact", False, scenario_plan(scenario), scenario_digest(scenario))
    assert run_chunk(task)["index"].tolist() == [0]
    path.write_text('[scenario]\nextends = "paper-smsu"\n[noise]\nR = 2e-4\n')
    with pytest.raises(UserError, match="this worker reads another scenario at that path"):
        run_chunk(task)


def test_the_sweep_spares_a_folder_in_use_in_another_pid_namespace(piezoleg_fmu, tmp_path, monkeypatch):
    """The sweep took any onoff-fmu-<pid>-* folder whose pid it could not see for stale: a
    campaign in another PID namespace (a container sharing /tmp) lost its unpacked FMU. Its
    owner's flock now says it is in use, whatever the pid in its name. The test's temporary
    folder is its own: in the shared /tmp, any other process's sweep (a parallel test, another
    run) rightly took the unlocked folder in the instant before its holder locked it."""
    import tempfile

    from onoff_cosim.plant_fmu import inspect_fmu, release_unpacked, sweep_unpacked, unpack_fmu

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = subprocess.Popen(["true"])
    dead.wait()
    folder = Path(tempfile.mkdtemp(prefix=f"onoff-fmu-{dead.pid}-"))  # a pid we cannot see
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import fcntl, os, sys; fd = os.open({str(folder)!r}, os.O_RDONLY); "
            "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "held\n"
        mine = unpack_fmu(inspect_fmu(piezoleg_fmu))  # sweeps first
        sweep_unpacked()
        assert folder.is_dir() and Path(mine).is_dir()  # neither the other's nor our own
    finally:
        holder.communicate("")
    sweep_unpacked()
    assert not folder.exists()  # its owner gone, it is stale
    release_unpacked(mine)


def _padded_fmu(src: Path, dst: Path, pad: int, *, declared: int | None = None) -> Path:
    """``src`` with a file of ``pad`` zero bytes added (declared as ``declared`` bytes, a lie)."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            zout.writestr(item, zin.read(item))
        zout.writestr("resources/padding.bin", bytes(pad))
    if declared is not None:  # rewrite the size in the central directory (4 bytes at offset 24)
        data = bytearray(dst.read_bytes())
        at = data.rfind(b"PK\x01\x02")
        data[at + 24 : at + 28] = declared.to_bytes(4, "little")
        dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize(
    ("pad", "declared", "limit", "message"),
    [
        (5 << 20, None, 'max_unpacked = "4 MiB"\n', "more than the 4 MiB allowed ([plant] max_unpacked)"),
        (1024, 0xFFFFFF00, "", "unpacks to 4 GiB, more than the 1 GiB allowed ([plant] max_unpacked)"),
    ],
    ids=["over-the-scenario-limit", "a-bomb-over-the-default"],
)
def test_an_fmu_that_unpacks_too_large_is_refused(tmp_path, cli, piezoleg_fmu, pad, declared, limit, message):
    """No limit on unpacking before: a 1 MB FMU became 4.1 GB in /tmp with --workers 2."""
    fmu = _padded_fmu(Path(piezoleg_fmu), tmp_path / "padded.fmu", pad, declared=declared)
    scenario = tmp_path / "s.toml"
    bare_map = '[plant.map]\ncommand = "u"\ndisturbance = "w"\nmeasured = "theta"\nstate = ["theta", "omega"]\n'
    bare_map += 'initial_state = ["theta0", "omega0"]\n'
    scenario.write_text(f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{fmu}"\n{limit}{bare_map}')
    code, _, err = cli("run", scenario, "--rrd", tmp_path / "r.rrd")
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "r.rrd").exists()


def test_one_unpack_per_process_for_the_probe_and_both_loops(tmp_path, monkeypatch):
    """Each co-simulation unpacked its own copy: two a worker (closed and open loop), and one
    more for each probe."""
    from onoff_cosim.orchestrator.campaign.runner import run_campaign
    from onoff_cosim.plant_fmu import fmu as fmu_module

    calls = []
    extract = fmu_module._extract
    monkeypatch.setattr(fmu_module, "_extract", lambda *a: (calls.append(a[1]), extract(*a))[1])
    fmu_module.clear_unpacked()
    camp = run_campaign("paper-smsu", samples=3, seed=0, out_dir=tmp_path / "mc", progress=False, plan_cache=True)
    assert camp.rows["index"].tolist() == [0, 1, 2] and len(calls) == 1, calls


def test_a_damaged_fmu_in_the_build_cache_is_rebuilt(tmp_path, monkeypatch):
    """The cache was keyed by the sources alone: a truncated or replaced file was used as is."""
    from onoff_cosim.plant_fmu import builtin_source_dir, ensure_built, inspect_fmu

    monkeypatch.setenv("ONOFF_COSIM_CACHE", str(tmp_path / "cache"))
    built = ensure_built(builtin_source_dir("PiezoLeg"))
    good = built.read_bytes()
    built.write_bytes(good[: len(good) // 2])  # a build killed mid-copy, a full disk
    again = ensure_built(builtin_source_dir("PiezoLeg"))
    assert again == built and inspect_fmu(again).model_name == "PiezoLeg" and len(again.read_bytes()) > len(good) // 2
    assert ensure_built(builtin_source_dir("PiezoLeg")).stat().st_mtime_ns == again.stat().st_mtime_ns  # kept now


def test_workers_beyond_the_cores_are_capped_with_a_note(capsys):
    from onoff_cosim.orchestrator.campaign.runner import _checked_counts

    assert _checked_counts(10, 1000, None) == (os.cpu_count() or 1)
    assert f"--workers 1000: this machine has {os.cpu_count()} cores" in capsys.readouterr().err
    assert _checked_counts(10, 1000, "tcp://somewhere:8786") == 1000  # a Dask cluster has its own


def test_errors_cross_a_process_pool_with_their_message():
    """A campaign's worker that refuses its input raises ModelError, ScenarioError or
    FieldError; each comes back through pickle as itself, message and fields intact (a
    refused unpickle broke the pool and read as "a worker process died")."""
    import pickle

    from onoff_cosim.controller.model import ModelError
    from onoff_cosim.orchestrator.config.tables import FieldError, ScenarioError

    for exc in (
        ModelError("interim decision", "chooses from a measurement at 15"),
        ScenarioError("s.toml", "must be a number", table="noise", key="Q"),
        FieldError("samples", "must be >= 2"),
    ):
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and str(back) == str(exc) and vars(back) == vars(exc)
