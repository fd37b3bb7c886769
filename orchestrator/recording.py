"""Rerun recordings (.rrd) and Parquet time series of a run, written completely or not at all."""

from __future__ import annotations

import json
import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from .cosim import RunResult
from .errors import UserError
from .scenario import Scenario

__all__ = [
    "blueprint",
    "check_writable",
    "entity_row_counts",
    "package_versions",
    "write_recording",
    "write_timeseries",
]

STATE_NAMES_DEFAULT = ("theta", "omega")


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in ("onoff-cosim", "numpy", "scipy", "fmpy", "casadi", "rerun-sdk", "numba"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def blueprint(state_names):
    """The default layout: one time-series view per state (plant, estimate band, nominal,
    target, samples), then input and disturbance, energy, and the event log."""
    import rerun.blueprint as rrb

    views = [
        rrb.TimeSeriesView(
            origin="/",
            name=f"{s}",
            contents=[f"plant/state/{s}", f"estimate/{s}/**", f"nominal/{s}", f"target/{s}", f"sensor/{s}"],
        )
        for s in state_names
    ]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*views),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="/", name="input", contents=["input/**", "disturbance/**"]),
                rrb.TimeSeriesView(origin="/", name="energy and solver", contents=["energy/**", "solver/**"]),
                rrb.TextLogView(origin="events", name="events"),
            ),
            row_shares=[2, 1],
        ),
        collapse_panels=True,
    )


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


def _commit(tmp: Path, path: Path) -> None:
    os.replace(tmp, path)


def write_recording(
    path: str | Path, scenario: Scenario, result: RunResult, *, state_names=None, fmu_identity: dict | None = None
) -> Path:
    """Write the run to ``path`` as a Rerun recording, atomically (temporary file, then rename).

    Timelines ``sim_time`` (s) and ``step`` (control step). Entities follow the
    data flow: ``plant/state/*`` (fine steps), ``input/command``, ``input/voltage``,
    ``disturbance/w``, ``sensor/*`` (rows only at sampling times),
    ``estimate/*/{mean,upper,lower}`` (+-2 sigma from the filter covariance),
    ``nominal/*``, ``target/*``, ``events`` (measurements and updates),
    ``solver/tail_solve_time``, ``energy/{sensor_J,actuator_J}``; static
    ``meta/*``: scenario, seed, FMU identity, package versions.
    """
    import rerun as rr

    path = Path(path)
    check_writable(path)
    model = scenario.model
    names = tuple(state_names or scenario.plant.map.state)
    measured_names = tuple(scenario.plant.map.measured)
    log = result.log
    rec = rr.RecordingStream("onoff-cosim", recording_id=f"{scenario.name}-{result.seed}")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    rec.save(str(tmp), default_blueprint=blueprint(names))
    try:
        meta = {
            "scenario": scenario.name,
            "source": scenario.source,
            "seed": result.seed,
            "plant": result.plant,
            "fmu": fmu_identity or {},
            "versions": package_versions(),
            "measurement_times": list(result.measurement_times),
            "update_times": list(result.update_times),
            "error": result.error,
        }
        rec.log("meta/run", rr.TextDocument(json.dumps(meta, indent=2), media_type="text/markdown"), static=True)
        rec.log("meta/scenario", rr.TextDocument(scenario.text or "", media_type="text/plain"), static=True)
        for s in names:
            rec.log(f"target/{s}", rr.SeriesLines(names=f"target {s}", colors=[120, 120, 120]), static=True)
            rec.log(f"nominal/{s}", rr.SeriesLines(names=f"nominal {s}", colors=[60, 160, 60]), static=True)
            rec.log(f"plant/state/{s}", rr.SeriesLines(names=f"plant {s}", colors=[40, 110, 230]), static=True)
            rec.log(f"estimate/{s}/mean", rr.SeriesLines(names=f"estimate {s}", colors=[230, 130, 30]), static=True)

        def send(entity, times_s, steps, values):
            values = np.asarray(values, dtype=float)
            if len(values) == 0:
                return
            indexes = [rr.TimeColumn("sim_time", duration=np.asarray(times_s, dtype=float))]
            if steps is not None:
                indexes.append(rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64)))
            rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values))

        fine_t = np.asarray(log.fine_time)
        fine_x = np.asarray(log.fine_state).reshape(len(fine_t), -1) if len(fine_t) else np.zeros((0, len(names)))
        fine_step = np.floor(fine_t / model.Ts - 1e-9).astype(np.int64) if len(fine_t) else None
        for i, s in enumerate(names):
            send(f"plant/state/{s}", fine_t, fine_step, fine_x[:, i])
        send("input/voltage", fine_t, fine_step, log.fine_voltage)
        send("disturbance/w", fine_t, fine_step, log.fine_w)

        k = np.asarray(log.step, dtype=np.int64)
        tk = np.asarray(log.step_time, dtype=float)
        send("input/command", tk, k, log.command)
        est = np.asarray(log.estimate).reshape(len(k), -1) if len(k) else np.zeros((0, len(names)))
        std = np.asarray(log.estimate_std).reshape(len(k), -1) if len(k) else np.zeros((0, len(names)))
        for i, s in enumerate(names):
            send(f"estimate/{s}/mean", tk, k, est[:, i])
            send(f"estimate/{s}/upper", tk, k, est[:, i] + 2 * std[:, i])
            send(f"estimate/{s}/lower", tk, k, est[:, i] - 2 * std[:, i])
            nk = np.arange(model.N + 1)
            send(f"nominal/{s}", nk * model.Ts, nk, result.nominal[:, i])
            send(f"target/{s}", [0.0, model.N * model.Ts], [0, model.N], [model.xd[i]] * 2)
        ks = np.asarray(log.sample_step, dtype=np.int64)
        ys = np.asarray(log.sample_value).reshape(len(ks), -1) if len(ks) else np.zeros((0, len(measured_names)))
        for i, s in enumerate(measured_names):
            send(f"sensor/{s}", ks * model.Ts, ks, ys[:, i])
        done = len(log.sensor_energy)  # periods completed (one fewer if the plant failed mid-period)
        send("energy/sensor_J", tk[:done] + model.Ts, k[:done] + 1, log.sensor_energy)
        send("energy/actuator_J", tk[:done] + model.Ts, k[:done] + 1, log.actuator_energy)
        if log.updates:
            ku = np.array([u[0] for u in log.updates], dtype=np.int64)
            send("solver/tail_solve_time", ku * model.Ts, ku, [u[2] for u in log.updates])
            send("solver/tail_cost", ku * model.Ts, ku, [u[1] for u in log.updates])
        for kk in ks:
            rec.set_time("sim_time", duration=float(kk * model.Ts))
            rec.set_time("step", sequence=int(kk))
            rec.log("events", rr.TextLog(f"measurement at step {kk}", level="INFO"))
        for kk, cost, secs, proven in log.updates:
            rec.set_time("sim_time", duration=float(kk * model.Ts))
            rec.set_time("step", sequence=int(kk))
            note = "proven optimal" if proven else "NOT proven optimal"
            rec.log(
                "events",
                rr.TextLog(
                    f"tail update at step {kk}: predicted cost {cost:.4g}, {secs * 1e6:.0f} us, {note}", level="INFO"
                ),
            )
        if result.error:
            t_err = result.error_time if result.error_time is not None else (result.error_step or 0) * model.Ts
            rec.set_time("sim_time", duration=float(t_err))
            rec.set_time("step", sequence=int(result.error_step or 0))
            rec.log("events", rr.TextLog(f"plant error: {result.error}", level="ERROR"))
        rec.flush()
        rec.disconnect()
        _commit(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_timeseries(path: str | Path, scenario: Scenario, result: RunResult) -> Path:
    """Write the control-step series (Parquet) beside the recording, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    check_writable(path)
    log = result.log
    names = scenario.plant.map.state
    cols: dict[str, list] = {"step": list(log.step), "sim_time_s": list(log.step_time), "command": list(log.command)}
    true = np.asarray(log.true_state).reshape(len(log.step), -1)
    est = np.asarray(log.estimate).reshape(len(log.step), -1)
    std = np.asarray(log.estimate_std).reshape(len(log.step), -1)
    for i, s in enumerate(names):
        cols[f"{s}"] = true[:, i].tolist()
        cols[f"{s}_estimate"] = est[:, i].tolist()
        cols[f"{s}_std"] = std[:, i].tolist()
        cols[f"{s}_nominal"] = result.nominal[: len(log.step), i].tolist()
    sampled = dict(zip(log.sample_step, log.sample_value, strict=True))
    for j, s in enumerate(scenario.plant.map.measured):
        cols[f"sensor_{s}"] = [float(sampled[k][j]) if k in sampled else None for k in log.step]
    updates = {u[0]: u for u in log.updates}
    cols["tail_update"] = [k in updates for k in log.step]
    cols["tail_cost"] = [float(updates[k][1]) if k in updates else None for k in log.step]
    missing = [None] * (len(log.step) - len(log.sensor_energy))  # a period the plant failed in
    cols["sensor_energy_J"] = list(log.sensor_energy) + missing
    cols["actuator_energy_J"] = list(log.actuator_energy) + missing
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        pq.write_table(pa.table(cols), tmp)
        _commit(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def entity_row_counts(path: str | Path) -> dict[str, int]:
    """Rows per entity path in an .rrd, read back with Rerun's own reader (static rows excluded)."""
    from rerun.chunk import RrdReader

    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        if chunk.is_static:
            counts.setdefault(chunk.entity_path, 0)
            continue
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    return counts
