"""A campaign's folder: its identity (``campaign.json``), the chunks saved as they complete,
the lock that lets one campaign at a time write it, and the results (``samples.parquet``,
``summary.json``)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onoff_cosim.controller.planning import Plan
from onoff_cosim.controller.stats import mean_stderr
from onoff_cosim.plant_fmu import atomic_path, atomic_write, open_lock

from ..config.scenario import Scenario
from ..errors import UserError
from ..jsonout import dumps
from ..notes import warn

__all__ = [
    "CHUNK",
    "FIELDS",
    "Campaign",
    "campaign_record",
    "exclusive",
    "load_done",
    "prepare_out",
    "previous_wall",
    "save_wall",
    "save_chunk",
    "write_results",
]

#: Samples a chunk: the unit of work of a worker and of a save.
CHUNK = 50
#: The per-sample columns of a campaign.
FIELDS = (
    "index",
    "cost",
    "open_loop_cost",
    "tail_residual",
    "switches",
    "sensor_J",
    "actuator_J",
    "ip_solved",
    "final_state",  # (samples, n)
    "open_loop_final_state",  # (samples, n), NaN without the open loop
)


@dataclass
class Campaign:
    """A finished (or resumed) campaign's per-sample results and summary."""

    scenario: str
    samples: int
    seed: int
    plant: str
    rows: dict
    reduced_cost: float
    wall_s: float  # across every run of the campaign (--resume adds to it), planning included
    out_dir: Path
    plan: Plan | None = None  # the plan every sample ran (None: not kept)
    plant_noise: dict | None = None  # what of the noise an FMU plant takes ([plant] disturbance, initial_state)
    wall_s_this_run: float | None = None  # of this run alone (None: the same as wall_s)

    def summary(self) -> dict:
        c, o = self.rows["cost"], self.rows["open_loop_cost"]
        n, opened = len(c), bool(np.isfinite(o).all())
        mean, stderr = mean_stderr(c)
        o_mean, o_stderr = mean_stderr(o) if opened else (None, None)
        return {
            "scenario": self.scenario,
            "samples": n,
            "seed": self.seed,
            "plant": self.plant,
            "mean_cost": mean,
            "stderr": stderr if n > 1 else None,
            "open_loop_mean_cost": o_mean,
            "open_loop_stderr": o_stderr if n > 1 else None,
            "reduced_cost": self.reduced_cost,
            "tail_residual_mean": _finite_mean(self.rows["tail_residual"]),
            "ip_solved": int(np.sum(self.rows["ip_solved"])),
            "mean_switches": float(np.mean(self.rows["switches"])),
            "mean_actuator_J": float(np.mean(self.rows["actuator_J"])),
            "mean_sensor_J": float(np.mean(self.rows["sensor_J"])),
            "wall_s": self.wall_s,
            "wall_s_this_run": self.wall_s if self.wall_s_this_run is None else self.wall_s_this_run,
            "results": str(self.out_dir / "samples.parquet"),
            **({"plant_noise": self.plant_noise} if self.plant_noise else {}),
        }


def previous_wall(out_dir: Path) -> float:
    """The wall time the campaign in ``out_dir`` had spent when its last chunk was saved (0 if
    none): what a resumed campaign adds its own to."""
    try:
        value = json.loads((out_dir / "wall.json").read_text())["wall_s"]
        return float(value) if isinstance(value, int | float) and math.isfinite(value) and value >= 0 else 0.0
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def save_wall(out_dir: Path, wall_s: float) -> None:
    """Record the campaign's wall time so far (beside its chunks, for a later ``--resume``)."""
    atomic_write(out_dir / "wall.json", dumps({"wall_s": wall_s}))


def _finite_mean(values: np.ndarray) -> float | None:
    """The mean of the finite values (tails a backend could not solve are NaN), None if there are none."""
    finite = np.asarray(values, dtype=float)[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def chunk_path(out_dir: Path, start: int) -> Path:
    return out_dir / "chunks" / f"samples-{start:07d}.npz"


def save_chunk(out_dir: Path, start: int, rows: dict) -> None:
    with atomic_path(chunk_path(out_dir, start)) as tmp:
        np.savez(tmp, **rows)


def load_done(out_dir: Path) -> dict[int, dict]:
    """The completed chunks; a damaged one (truncated, garbage, wrong rows) is dropped with a
    warning, so that its samples run again (the per-sample seeds give the same numbers)."""
    done = {}
    for path in sorted((out_dir / "chunks").glob("samples-*.npz")):
        if not path.is_file() or path.is_symlink():  # a folder, a FIFO (np.load would block), a link
            raise UserError(f"{path} is not a plain file, so it is not a result chunk of this tool; remove it")
        try:
            start = int(path.stem.split("-")[1])
            with np.load(path) as data:
                rows = {k: np.array(data[k]) for k in FIELDS}
            n = len(rows["index"])
            if not (0 < n <= CHUNK and all(len(v) == n for v in rows.values())):
                raise ValueError(f"{n} rows, or columns of different lengths")
            if not np.array_equal(rows["index"], np.arange(start, start + n)):
                raise ValueError("its sample numbers do not match its name")
        except Exception as exc:
            warn(f"{path} is damaged ({exc}); its samples run again")
            path.unlink(missing_ok=True)
            continue
        done[start] = rows
    return done


def _flatten(data: dict, prefix: str = "") -> dict:
    """Nested tables as ``{"[table] key": value}`` for naming what differs."""
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}.{key}" if prefix else key))
        else:
            out[f"[{prefix}] {key}" if prefix else key] = value
    return out


def campaign_record(scenario: Scenario, p: Plan, settings: dict, fmu_sha256: str | None) -> dict:
    """What identifies a campaign: the fully resolved scenario, the plan, the plant FMU and the
    settings, with a hash of all of it (``identity``). Stored as ``campaign.json``."""
    plan = {
        "nominal_sequence": [int(b) for b in p.open_loop.bits],
        "measurement_times": list(p.measurement_times),
        "update_times": list(p.updates.times),
    }
    record = {"settings": settings, "scenario": scenario.data, "plan": plan, "fmu_sha256": fmu_sha256}
    record = json.loads(dumps(record))
    record["identity"] = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()
    return {"format": 1, **record}


def _differences(old: dict, new: dict) -> list[str]:
    """What differs between two campaign records, in words."""
    out = []
    for key in new["settings"]:
        if old.get("settings", {}).get(key) != new["settings"][key]:
            out.append(f"{key}: {old.get('settings', {}).get(key)!r} saved, {new['settings'][key]!r} now")
    a, b = _flatten(old.get("scenario", {})), _flatten(new["scenario"])
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            out.append(f"scenario {key}: {a.get(key, 'unset')!r} saved, {b.get(key, 'unset')!r} now")
    for key in new["plan"]:
        if old.get("plan", {}).get(key) != new["plan"][key]:
            out.append(f"plan {key}: {old.get('plan', {}).get(key)} saved, {new['plan'][key]} now")
    if old.get("fmu_sha256") != new["fmu_sha256"]:
        out.append(f"plant FMU sha256: {old.get('fmu_sha256')} saved, {new['fmu_sha256']} now")
    return out


def _read_record(meta_path: Path, out: Path) -> dict:
    start_over = f"remove {out} to start over, or choose another --out"
    if not meta_path.is_file():
        raise UserError(
            f"{out} holds result chunks but no campaign.json, so they cannot be matched to a scenario; {start_over}"
        )
    try:
        old = json.loads(meta_path.read_text())
        if not isinstance(old, dict) or "identity" not in old:
            raise ValueError("no campaign identity in it")
    except (OSError, ValueError) as exc:
        raise UserError(f"{meta_path} is damaged ({exc}); {start_over}") from None
    return old


def prepare_out(out: Path, record: dict, resume: bool) -> dict[int, dict]:
    """Check the results folder against ``resume`` and the campaign's identity, record it;
    the chunks already done."""
    meta_path = out / "campaign.json"
    has_results = (out / "samples.parquet").exists() or any((out / "chunks").glob("samples-*.npz"))
    held = sorted(p.name for p in out.iterdir() if p.name not in (".lock", "chunks")) if out.is_dir() else []
    if held and not has_results:  # another tool's files (its summary.json, campaign.json) are not replaced
        if not meta_path.is_file():
            shown = ", ".join(held[:5]) + (f", ... ({len(held)} in all)" if len(held) > 5 else "")
            raise UserError(f"{out} holds files ({shown}) but no campaign.json; choose a new or empty --out")
        _read_record(meta_path, out)
    if has_results:
        if not resume:
            raise UserError(f"{out} already holds a campaign; pass --resume to continue it or choose another --out")
        old = _read_record(meta_path, out)
        if old["identity"] != record["identity"]:
            diff = _differences(old, record) or ["the saved identity does not match (an older or edited file)"]
            raise UserError(f"{out}: --resume with other settings than the saved campaign:\n- " + "\n- ".join(diff))
    try:
        (out / "chunks").mkdir(parents=True, exist_ok=True)
        atomic_write(meta_path, dumps(record, indent=2))
    except OSError as exc:
        raise UserError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return load_done(out) if resume else {}


@contextmanager
def undone_if_refused(out: Path):
    """A campaign that stops before its first chunk is saved (a plant the model probe refuses,
    Ctrl-C during the first chunk) leaves nothing behind in a folder it found empty: its
    ``campaign.json``, ``chunks/`` and ``.lock`` go, and the folder if it is then empty. A
    folder that held anything else, or a chunk, keeps everything (for --resume) but the lock
    made here. Entered before :func:`exclusive`, so that the lock is released first."""
    found = {p.name for p in out.iterdir()} - {".lock"} if out.is_dir() else set()
    fresh_lock = not os.path.lexists(out / ".lock")
    try:
        yield
    except BaseException:
        chunks = out / "chunks"
        if found and fresh_lock:  # a folder refused for what it holds keeps only that
            with contextlib.suppress(OSError):
                (out / ".lock").unlink()
        if not found and not any(chunks.glob("samples-*.npz")):
            for path in (out / "campaign.json", out / "wall.json", chunks, out / ".lock"):
                with contextlib.suppress(OSError):
                    path.rmdir() if path.is_dir() and not path.is_symlink() else path.unlink()
            with contextlib.suppress(OSError):
                out.rmdir()
        raise


@contextmanager
def exclusive(out: Path):
    """Hold ``out/.lock`` (an flock, released when the process ends, however it ends): one
    campaign at a time writes a folder. The lock is never truncated and a link planted in
    its place is refused, not written through (:func:`~onoff_cosim.plant_fmu.open_lock`)."""
    import errno
    import fcntl

    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = open_lock(out / ".lock")
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UserError(
                f"{out / '.lock'} is a symbolic link; remove it (a campaign lock is a plain file)"
            ) from None
        raise UserError(f"cannot write to {out}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another process"
            raise UserError(f"{out}: another campaign (pid {holder}) is writing to this folder") from None
        os.pwrite(fd, f"{os.getpid():<20}".encode(), 0)  # a fixed width: no truncation needed
        yield
    finally:
        os.close(fd)


def write_results(out: Path, camp: Campaign) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {}
    for key, values in camp.rows.items():  # a state vector per sample becomes one column per state
        if np.ndim(values) == 2:
            columns.update({f"{key}_{j}": values[:, j] for j in range(values.shape[1])})
        else:
            columns[key] = values
    with atomic_path(out / "samples.parquet") as tmp:
        pq.write_table(pa.table(columns), tmp)
    atomic_write(out / "summary.json", dumps(camp.summary(), indent=2))
