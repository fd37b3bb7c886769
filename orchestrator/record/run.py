"""Rerun recordings (.rrd) and Parquet time series of a run, written completely or not at all."""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from onoff_cosim.plant_fmu import atomic_path, atomic_paths

from ..errors import UserError
from ..jsonout import dumps
from ..notes import energy_unit, format_energy
from .blueprints import COLORS, run_blueprint

if TYPE_CHECKING:  # annotations only: the parser's viewer flags (below) load none of the loop
    from ..config.scenario import Scenario
    from ..sim.master import RunResult

__all__ = [
    "add_viewer_args",
    "check_writable",
    "send_run",
    "wants_viewer",
    "entity_row_counts",
    "package_versions",
    "write_recording",
    "write_run",
]


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in ("onoff-cosim", "numpy", "scipy", "fmpy", "casadi", "rerun-sdk", "numba"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def check_writable(path: Path) -> None:
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the output folder {parent}: {exc.strerror or exc}") from None
    if not os.access(parent, os.W_OK):
        raise UserError(f"cannot write to {parent}: permission denied")
    if path.exists() and path.is_dir():
        raise UserError(f"{path} is a folder, not a file")


def _rows(values, count: int, width: int) -> np.ndarray:
    """A list of per-step vectors as a (count, width) array (also when empty)."""
    return np.asarray(values, dtype=float).reshape(count, -1) if count else np.zeros((0, width))


class _Series:
    """Scalar series sent column-wise on the ``sim_time`` (and ``step``) timelines."""

    def __init__(self, rec):
        import rerun as rr

        self.rr, self.rec = rr, rec

    def send(self, entity: str, times_s, steps, values) -> None:
        rr = self.rr
        values = np.asarray(values, dtype=float)
        if len(values) == 0:
            return
        indexes = [rr.TimeColumn("sim_time", duration=np.asarray(times_s, dtype=float))]
        if steps is not None:
            indexes.append(rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64)))
        self.rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values))

    def style(self, entity: str, name: str, color: str, *, points: bool = False, step: bool = False, width=None):
        """The legend name and colour of a series (static); ``step`` draws a held value."""
        rr = self.rr
        if points:
            kind = rr.SeriesPoints(names=name, colors=[COLORS[color]], markers="circle", marker_sizes=6.0)
        else:
            mode = rr.components.InterpolationMode.StepAfter if step else None
            kind = rr.SeriesLines(names=name, colors=[COLORS[color]], widths=width, interpolation_mode=mode)
        self.rec.log(entity, kind, static=True)

    def event(self, k: int, t: float, text: str, level: str = "INFO") -> None:
        self.rec.set_time("sim_time", duration=float(t))
        self.rec.set_time("step", sequence=int(k))
        self.rec.log("events", self.rr.TextLog(text, level=level))


def _summary_markdown(scenario: Scenario, result: RunResult, fmu_identity: dict | None) -> str:
    """The run at a glance, for the viewer's text panel."""
    fmu = fmu_identity or {}
    cost = "failed" if result.cost is None else f"{result.cost:.4g}"
    reduced = "" if result.reduced_cost is None else f"{result.reduced_cost:.4g}"
    ran = f"measured at {list(result.measurement_times)}, updated at {list(result.update_times)}"
    objective = f", planned for the {result.objective} objective" if result.objective else ""
    lines = [
        f"## {scenario.name}, seed {result.seed}",
        "",
        f"This run {ran}{objective}.",
        "",
        f"The scenario's description: {scenario.description}" if scenario.description else "",
        "",
        "| | |",
        "| --- | --- |",
        f"| plant | {result.plant}: {fmu.get('model_name', '')} (FMI {fmu.get('fmi_version') or '-'}) |",
        f"| FMU sha256 | `{(fmu.get('sha256') or '-')[:16]}` |",
        f"| controller | {_controller_text(result.controller)} |",
        f"| cost | {cost} (W-weighted final error) |",
        f"| reduced objective | {reduced} |",
        f"| objective | {result.objective or '-'} |",
        f"| measurements | {list(result.measurement_times)} |",
        f"| updates | {list(result.update_times)} |",
        *([f"| interim | {result.interim_text()} |"] if result.interim is not None else []),
        f"| switches | {result.switches} |",
        f"| energy | sensor {format_energy(result.sensor_J)}, actuator {format_energy(result.actuator_J)} |",
    ]
    noise = fmu.get("plant_noise") or {}
    if noise.get("disturbance") == "none":
        lines.append('| disturbance | none: the plant takes no [noise] Q draws (`[plant] disturbance = "none"`) |')
    if noise.get("initial_state") == "fixed":
        lines.append("| initial state | fixed: the plant starts where its FMU starts, not at the drawn x(0) |")
    if result.error:
        lines += ["", f"**The {result.failed or 'plant'} failed at step {result.error_step}:** {result.error}"]
    return "\n".join(lines)


def _controller_text(controller: str) -> str:
    """Who decided: the Python controller, or the exported controller FMU in the loop."""
    if controller == "python":
        return "Python (OnlineController)"
    return f"the controller FMU `{controller}` (C, in the loop)"


def _log_static(rec, scenario: Scenario, result: RunResult, names, fmu_identity: dict | None, run_id=None) -> None:
    """``meta/*`` (scenario, seed, FMU identity, versions), the summary, and the series styles, once."""
    import rerun as rr

    meta = {
        "run_id": run_id,
        "scenario": scenario.name,
        "source": scenario.source,
        "seed": result.seed,
        "plant": result.plant,
        "controller": result.controller,
        "fmu": fmu_identity or {},
        "versions": package_versions(),
        "measurement_times": list(result.measurement_times),
        "update_times": list(result.update_times),
        "interim": result.interim,
        "error": result.error,
    }
    rec.log("meta/run", rr.TextDocument(dumps(meta, indent=2), media_type="text/plain"), static=True)
    rec.log("meta/scenario", rr.TextDocument(scenario.text or "", media_type="text/plain"), static=True)
    summary = _summary_markdown(scenario, result, fmu_identity)
    rec.log("summary", rr.TextDocument(summary, media_type=rr.MediaType.MARKDOWN), static=True)
    series = _Series(rec)
    for s in names:
        series.style(f"target/{s}", "target", "target")
        series.style(f"nominal/{s}", "nominal", "nominal")
        series.style(f"plant/state/{s}", "plant", "plant", width=2.0)
        series.style(f"estimate/{s}/mean", "estimate", "estimate", width=2.0)
        series.style(f"estimate/{s}/upper", "estimate + 2σ", "band")
        series.style(f"estimate/{s}/lower", "estimate − 2σ", "band")
    for s in scenario.plant.map.measured:
        series.style(f"sensor/{s}", "measurement", "measurement", points=True)
    series.style("input/command", "command", "command", step=True)
    series.style("input/level", "applied level", "level", step=True)
    series.style("disturbance/w", "disturbance", "disturbance", step=True)
    unit, _ = _energy_unit(result)
    series.style(f"energy/sensor_{unit}", "sensor", "sensor_energy", step=True)
    series.style(f"energy/actuator_{unit}", "actuator", "actuator_energy", step=True)
    series.style("solver/tail_solve_time_us", "tail solve", "solver", points=True)
    series.style("solver/tail_cost", "predicted tail cost", "solver", points=True)


def _energy_unit(result: RunResult) -> tuple[str, float]:
    """The unit of the run's energy series: the one in which its larger total reads 1 to
    1000 thousand (``energy/sensor_nJ`` for the paper's leg at 1600 nJ, ``_mJ`` for a motor
    of 3 J, ``_kJ`` for a heater of 1.6 MJ), and its size in joules."""
    return energy_unit(max(result.sensor_J, result.actuator_J) / 1000)


def _log_fine(series: _Series, log, names, Ts: float) -> None:
    """The plant's states at the end of every fine step; the applied input level and the
    disturbance from the start of the fine step they are held over (drawn as steps)."""
    fine_t = np.asarray(log.fine_time)
    fine_x = _rows(log.fine_state, len(fine_t), len(names))
    fine_step = np.floor(fine_t / Ts - 1e-9).astype(np.int64) if len(fine_t) else None
    for i, s in enumerate(names):
        series.send(f"plant/state/{s}", fine_t, fine_step, fine_x[:, i])
    held = np.r_[0.0, fine_t[:-1]] if len(fine_t) else fine_t  # each value holds from the row before
    series.send("input/level", held, fine_step, log.fine_voltage)
    series.send("disturbance/w", held, fine_step, log.fine_w)


def _log_steps(series: _Series, result: RunResult, model, names, measured_names) -> None:
    """Command, estimate band, nominal, target, samples, energy and tail solves at the control steps."""
    log, Ts = result.log, model.Ts
    k = np.asarray(log.step, dtype=np.int64)
    tk = np.asarray(log.step_time, dtype=float)
    series.send("input/command", tk, k, log.command)
    est, std = _rows(log.estimate, len(k), len(names)), _rows(log.estimate_std, len(k), len(names))
    nk = np.arange(model.N + 1)
    for i, s in enumerate(names):
        series.send(f"estimate/{s}/mean", tk, k, est[:, i])
        series.send(f"estimate/{s}/upper", tk, k, est[:, i] + 2 * std[:, i])
        series.send(f"estimate/{s}/lower", tk, k, est[:, i] - 2 * std[:, i])
        series.send(f"nominal/{s}", nk * Ts, nk, result.nominal[:, i])
        series.send(f"target/{s}", [0.0, model.N * Ts], [0, model.N], [model.xd[i]] * 2)
    ks = np.asarray(log.sample_step, dtype=np.int64)
    ys = _rows(log.sample_value, len(ks), len(measured_names))
    for i, s in enumerate(measured_names):
        series.send(f"sensor/{s}", ks * Ts, ks, ys[:, i])
    done = len(log.sensor_energy)  # periods completed (one fewer if the plant failed mid-period)
    unit, scale = _energy_unit(result)
    series.send(f"energy/sensor_{unit}", tk[:done] + Ts, k[:done] + 1, np.asarray(log.sensor_energy) / scale)
    series.send(f"energy/actuator_{unit}", tk[:done] + Ts, k[:done] + 1, np.asarray(log.actuator_energy) / scale)
    if log.updates:
        ku = np.array([u.k for u in log.updates], dtype=np.int64)
        series.send("solver/tail_solve_time_us", ku * Ts, ku, [u.solve_s * 1e6 for u in log.updates])
        series.send("solver/tail_cost", ku * Ts, ku, [u.cost for u in log.updates])


def _log_events(series: _Series, result: RunResult, Ts: float) -> None:
    """Measurements, tail updates and a plant failure in the event log."""
    for kk in result.log.sample_step:
        series.event(kk, kk * Ts, f"measurement at step {kk}")
    for kk, cost, secs, proven in result.log.updates:
        note = "proven optimal" if proven else "NOT proven optimal"
        series.event(kk, kk * Ts, f"tail update at step {kk}: predicted cost {cost:.4g}, {secs * 1e6:.0f} us, {note}")
    d = result.interim
    if d is not None and len(d["applied"]) == len(d["nominal"]):  # the run reached the decision's inputs
        first = d["inputs"][0]
        series.event(first, first * Ts, f"interim decision at step {first}: {result.interim_text()}")
    if result.error:
        t_err = result.error_time if result.error_time is not None else (result.error_step or 0) * Ts
        series.event(result.error_step or 0, t_err, f"{result.failed or 'plant'} error: {result.error}", level="ERROR")


def write_recording(
    path: str | Path, scenario: Scenario, result: RunResult, *, fmu_identity: dict | None = None
) -> Path:
    """Write the run to ``path`` as a Rerun recording, atomically (temporary file, then rename).

    Timelines ``sim_time`` (s) and ``step`` (control step). Entities follow the
    data flow: ``plant/state/*`` (fine steps), ``input/command``, ``input/level`` (the applied
    level, in the command's unit; recordings before it named it ``input/voltage``),
    ``disturbance/w``, ``sensor/*`` (rows only at sampling times),
    ``estimate/*/{mean,upper,lower}`` (+-2 sigma from the filter covariance),
    ``nominal/*``, ``target/*``, ``events`` (measurements and updates),
    ``solver/tail_solve_time``, ``energy/{sensor_J,actuator_J}``; static
    ``meta/*``: scenario, seed, FMU identity, package versions.
    """
    path = Path(path)
    check_writable(path)
    with atomic_path(path) as tmp:
        _record_to(tmp, scenario, result, fmu_identity=fmu_identity)
    return path


def write_run(path: str | Path, scenario: Scenario, result: RunResult, *, fmu_identity: dict | None = None):
    """The recording at ``path`` and the Parquet series beside it, as a pair: both files are
    renamed into place together, under a lock, or neither is (see
    :func:`~onoff_cosim.plant_fmu.atomic_paths`). Both carry the same ``run_id``."""
    import uuid

    rrd = Path(path)
    parquet = rrd.with_suffix(".parquet")
    check_writable(rrd)
    run_id = uuid.uuid4().hex
    with atomic_paths(rrd, parquet) as (tmp_rrd, tmp_parquet):
        _record_to(tmp_rrd, scenario, result, fmu_identity=fmu_identity, run_id=run_id)
        _series_to(tmp_parquet, scenario, result, run_id=run_id)
    return rrd, parquet


class RecordingFile:
    """``open_sink(rec, blueprint)`` for a recording file that Python writes: the recording is
    encoded in memory (Rerun's binary stream, the same bytes ``rec.save`` writes) and written
    to ``path`` by :meth:`close`. Rerun's own file writer, on a full disk, raised a
    RuntimeError ("Failed to encode LogMsg ... No space left on device") or hung in ``save``;
    here a full disk is the write's ``OSError``, which the commands report as the user's."""

    def __init__(self, path: str | Path):
        self.path, self._stream = Path(path), None

    def __call__(self, rec, blueprint=None) -> None:
        self._stream = rec.binary_stream()
        if blueprint is not None:
            rec.send_blueprint(blueprint, make_active=False, make_default=True)

    def close(self, rec) -> None:
        """The recording complete (flushed, its stream ended), written to the file."""
        rec.flush()
        data = self._stream.read(flush=True) or b""
        rec.disconnect()
        write_bytes(self.path, data + (self._stream.read(flush=True) or b""))


def write_bytes(path: Path, data: bytes) -> None:
    """The one write of a recording's bytes to its file (a test makes it fail as a full disk does)."""
    with open(path, "wb") as f:
        f.write(data)


def end_recording(rec, open_sink) -> None:
    """Flush and end the recording ``rec``; a :class:`RecordingFile` then writes its file."""
    if isinstance(open_sink, RecordingFile):
        open_sink.close(rec)
    else:
        rec.flush()
        rec.disconnect()


def _record_to(path: Path, scenario: Scenario, result: RunResult, *, fmu_identity=None, run_id=None):
    """The run's recording into the file *path*."""
    _record(
        RecordingFile(path),
        scenario,
        result,
        fmu_identity=fmu_identity,
        run_id=run_id,
    )


def _record(open_sink, scenario: Scenario, result: RunResult, *, fmu_identity=None, run_id=None):
    """Log the run into a new recording whose sink ``open_sink(rec, blueprint)`` opens."""
    import rerun as rr

    names = tuple(scenario.plant.map.state)
    rec = rr.RecordingStream("onoff-cosim", recording_id=f"{scenario.name}-{result.seed}")
    blueprint = run_blueprint(names, result.units, energy_unit=_energy_unit(result)[0], level_unit=result.input_unit)
    open_sink(rec, blueprint)
    series = _Series(rec)
    _log_static(rec, scenario, result, names, fmu_identity, run_id)
    _log_fine(series, result.log, names, scenario.model.Ts)
    _log_steps(series, result, scenario.model, names, tuple(scenario.plant.map.measured))
    _log_events(series, result, scenario.model.Ts)
    end_recording(rec, open_sink)


def add_viewer_args(parser) -> None:
    """Rerun's standard script arguments (``--save``, ``--connect``, ``--url``, ``--serve``,
    ``--headless``, ``--stdout``) and ``--spawn``: where the recording goes besides ``--rrd``.

    Written out as ``rerun.script_add_args`` of the pinned rerun-sdk defines them (a test
    compares the two), because importing rerun to build the parser cost every command
    0.7 s of start-up."""
    group = parser.add_argument_group("Rerun viewer (the .rrd file is written either way)")
    group.add_argument("--headless", action="store_true", help="Don't show GUI")
    group.add_argument("--connect", dest="connect", action="store_true", help="Connect to an external viewer")
    group.add_argument(
        "--serve",
        dest="serve",
        action="store_true",
        help="Host a GRPC & web server and open a web viewer connecting to it.",
    )
    group.add_argument("--url", type=str, default=None, help="Connect to this Rerun URL")
    group.add_argument("--save", type=str, default=None, help="Save data to a .rrd file at this path")
    group.add_argument(
        "--stdout",
        dest="stdout",
        action="store_true",
        help="Log data to standard output, to be piped into a Rerun Viewer",
    )
    group.add_argument("--spawn", action="store_true", help="start a Rerun viewer and stream the recording to it")
    group.add_argument(
        "--bind",
        metavar="ADDRESS",
        help="with --serve: the address the web viewer listens on (default 127.0.0.1, this machine only; "
        "0.0.0.0 or :: for every interface)",
    )


def wants_viewer(args) -> bool:
    """Whether the recording is streamed to a viewer or another file (``--serve`` serves the
    written file instead: :func:`serve_recording`)."""
    return bool(args.spawn or args.connect or args.save or args.stdout)


def viewer_sink(args):
    """``open_sink(rec, blueprint)`` for the viewer the arguments ask for (see :func:`add_viewer_args`)."""

    def open_sink(rec, blueprint) -> None:
        if args.stdout:
            rec.stdout(default_blueprint=blueprint)
        elif args.connect:
            rec.connect_grpc(args.url, default_blueprint=blueprint)
        elif args.save:
            rec.save(args.save, default_blueprint=blueprint)
        else:
            rec.spawn(default_blueprint=blueprint)

    return open_sink


#: Rerun's own default ports: the web viewer's (HTTP) and its gRPC server's.
WEB_VIEWER_PORT, GRPC_PORT = 9090, 9876


def serve_recording(path: Path, *, bind: str, open_browser: bool):
    """Serve the recording file ``path`` to Rerun's web viewer, listening on ``bind`` only
    (Rerun's own ``--bind``: the SDK's ``serve_web_viewer`` listens on every interface and
    takes no address), with the pinned rerun-sdk's own viewer binary. Returns the server
    process (the caller ends it) and the viewer's URL; a server that does not start is an
    :class:`OSError` with its last words.

    The binary is started with no file and the file's stores are sent to its gRPC server
    (:func:`_send_file`): given a file (or stdin), rerun 0.41's server polls its emptied
    receiver set and keeps a core busy for as long as it serves; fed by a client, it sleeps.
    The server dies with this process (``PR_SET_PDEATHSIG``), also when it is killed."""
    import subprocess
    import tempfile
    from urllib.parse import quote

    import rerun_cli

    from ..sim.isolation import dies_with_this_process

    mode = "--web-viewer" if open_browser else "--serve-web"
    binary = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")  # as `python -m rerun_cli` finds it
    command = [binary, mode, "--bind", bind, "--web-viewer-port", str(WEB_VIEWER_PORT), "--port", str(GRPC_PORT)]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        command,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        preexec_fn=dies_with_this_process(),
    )
    local = "127.0.0.1" if bind in ("0.0.0.0", "::", "127.0.0.1") else bind
    host = f"[{local}]" if ":" in local else local
    try:
        _await_server(proc, log, bind, local)
        try:
            _send_file(path, f"rerun+http://{host}:{GRPC_PORT}/proxy")
        except (RuntimeError, ValueError) as exc:
            raise OSError(f"the recording could not be sent to Rerun's server ({exc})") from None
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    grpc = quote(f"rerun+http://{host}:{GRPC_PORT}/proxy", safe="")
    return proc, f"http://{host}:{WEB_VIEWER_PORT}/?url={grpc}"


def _await_server(proc, log, bind: str, local: str) -> None:
    """Wait until Rerun's server ``proc`` (writing to the file ``log``) accepts connections on
    both its ports; one that ends first or takes over 15 s is an :class:`OSError`."""
    import socket
    import time

    deadline = time.monotonic() + 15.0
    waiting = [WEB_VIEWER_PORT, GRPC_PORT]
    while waiting:
        time.sleep(0.1)
        if proc.poll() is not None:
            log.seek(0)
            lines = log.read().decode(errors="replace").strip().splitlines()
            why = lines[-1] if lines else f"status {proc.returncode}"
            raise OSError(f"Rerun's web viewer did not start on {bind} (ports {WEB_VIEWER_PORT}, {GRPC_PORT}): {why}")
        try:
            socket.create_connection((local, waiting[0]), timeout=0.5).close()
            waiting.pop(0)
        except OSError:
            if time.monotonic() > deadline:
                raise OSError(f"Rerun's web viewer did not start on {bind} within 15 s") from None


def _send_file(path: Path, url: str) -> None:
    """Send every recording of the .rrd file ``path``, under its own application and recording
    id and with the file's blueprint as its default, to the Rerun gRPC server at ``url``
    (which keeps them for the viewers that connect later)."""
    import rerun as rr
    import rerun_bindings
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    blueprints = {entry.application_id: entry for entry in reader.blueprints()}
    for entry in reader.recordings():
        app = entry.application_id
        rec = rr.RecordingStream(
            app, recording_id=entry.recording_id, make_default=False, make_thread_default=False, send_properties=False
        )
        storage = None
        if app in blueprints:
            native = rerun_bindings.new_blueprint(
                application_id=app, make_default=False, make_thread_default=False, default_enabled=True
            )
            blueprint = rr.RecordingStream._from_native(native)
            blueprint.send_chunks(reader.stream(store=blueprints[app]))
            storage = blueprint.memory_recording().storage
        rerun_bindings.connect_grpc(url=url, default_blueprint=storage, recording=rec.to_native())
        rec.send_chunks(reader.stream(store=entry))
        rec.flush()
        rec.disconnect()


def send_run(args, scenario: Scenario, result: RunResult, *, fmu_identity: dict | None = None) -> None:
    """Stream the run's recording to the viewer the arguments name (``--save`` writes atomically)."""
    if args.save:
        with atomic_path(Path(args.save)) as tmp:
            _record_to(tmp, scenario, result, fmu_identity=fmu_identity)
        return
    _record(viewer_sink(args), scenario, result, fmu_identity=fmu_identity)


def _series_to(path: Path, scenario: Scenario, result: RunResult, *, run_id: str | None = None) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    log = result.log
    n = len(log.step)
    cols: dict[str, list] = {"step": list(log.step), "sim_time_s": list(log.step_time), "command": list(log.command)}
    width = len(scenario.plant.map.state)
    true, est, std = (_rows(v, n, width) for v in (log.true_state, log.estimate, log.estimate_std))
    for i, s in enumerate(scenario.plant.map.state):
        cols[f"{s}"] = true[:, i].tolist()
        cols[f"{s}_estimate"] = est[:, i].tolist()
        cols[f"{s}_std"] = std[:, i].tolist()
        cols[f"{s}_nominal"] = result.nominal[:n, i].tolist()
    sampled = dict(zip(log.sample_step, log.sample_value, strict=True))
    for j, s in enumerate(scenario.plant.map.measured):
        cols[f"sensor_{s}"] = [float(sampled[k][j]) if k in sampled else None for k in log.step]
    updates = {u.k: u for u in log.updates}
    cols["tail_update"] = [k in updates for k in log.step]
    cols["tail_cost"] = [float(updates[k].cost) if k in updates else None for k in log.step]
    missing = [None] * (n - len(log.sensor_energy))  # a period the plant failed in
    cols["sensor_energy_J"] = list(log.sensor_energy) + missing
    cols["actuator_energy_J"] = list(log.actuator_energy) + missing
    meta = {"onoff_cosim.scenario": scenario.name, "onoff_cosim.seed": dumps(result.seed)}
    if run_id:
        meta["onoff_cosim.run_id"] = run_id
    pq.write_table(pa.table(cols).replace_schema_metadata(meta), path)


def recording_contents(path: str | Path) -> dict:
    """What a recording holds, read with Rerun's own reader, for a look without the viewer:
    each entity's rows (static ones counted apart) and the summary's text."""
    from rerun.chunk import RrdReader

    entities: dict[str, dict] = {}
    summary = None
    for chunk in RrdReader(str(path)).stream():
        entry = entities.setdefault(chunk.entity_path, {"rows": 0, "static": 0})
        entry["static" if chunk.is_static else "rows"] += chunk.num_rows
        if chunk.entity_path == "/summary" and summary is None:
            batch = chunk.to_record_batch()
            if "TextDocument:text" in batch.schema.names:
                texts = batch.column("TextDocument:text").to_pylist()[0]
                summary = texts[0] if texts else None
    return {"entities": dict(sorted(entities.items())), "summary": summary}


def entity_row_counts(path: str | Path) -> dict[str, int]:
    """Rows per entity path in an .rrd, read back with Rerun's own reader (static rows excluded)."""
    return {entity: n["rows"] for entity, n in recording_contents(path)["entities"].items()}
