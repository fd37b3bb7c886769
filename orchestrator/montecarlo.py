"""Monte Carlo campaigns of closed-loop runs: per-sample seeds, chunked saves, resume, workers and Dask."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from onoff_cosim.controller.planning import Plan, plan
from onoff_cosim.controller.verification import UpdatePlan
from onoff_cosim.plant_fmu import atomic_path, atomic_write, sweep_unpacked

from .errors import RunFailed, UserError
from .jsonout import dumps
from .scenario import Scenario, load_scenario

__all__ = ["Campaign", "open_loop_plan_of", "run_campaign", "run_chunk", "sample_seed"]

CHUNK = 50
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


def sample_seed(seed: int, index: int) -> list[int]:
    """The seed of sample ``index`` of a campaign: independent of the executor and chunking."""
    return [int(seed), int(index)]


def open_loop_plan_of(p: Plan) -> Plan:
    """The same nominal sequence with no measurement and no update (the open-loop column)."""
    return replace(p, measurement_times=(), updates=UpdatePlan((), 0.0, 0.0, 0.0, True))


def scenario_plan(scenario: Scenario, measurements: int | None = None, *, seed: int = 0) -> Plan:
    """The offline plan of a scenario; its verification Monte Carlo uses ``seed`` (0 for runs
    and campaigns, so the plan does not change with their seeds). Fixed measurement times in
    the scenario give way when ``measurements`` asks for another count."""
    a = scenario.measurements if measurements is None else measurements
    kwargs = scenario.plan_kwargs()
    if kwargs["measurement_times"] is not None and len(kwargs["measurement_times"]) != a:
        kwargs["measurement_times"] = None
    p = plan(scenario.model, a, seed=seed, **kwargs)
    _note_time_limits(scenario, p)
    return p


def _note_time_limits(scenario: Scenario, p: Plan) -> None:
    """A search stopped by ``[planning] time_limit`` is said on stderr, never silent."""
    limit = scenario.time_limit
    if p.open_loop.status == "time limit":
        print(
            f"onoff-cosim: note: {scenario.name}: the open-loop search stopped at [planning] time_limit = "
            f"{limit:g} s; its sequence is within {p.open_loop.gap:.3g} of the optimum (asked: "
            f"{p.open_loop.gap_limit:.3g}, [planning] open_loop_gap)",
            file=sys.stderr,
        )
    if p.schedule.message.startswith("stopped"):
        print(f"onoff-cosim: note: {scenario.name}: the measurement-time search {p.schedule.message}", file=sys.stderr)


def run_chunk(
    scenario_ref: str,
    indices: list[int],
    seed: int,
    plant: str,
    solver: str = "exact",
    plan_override: dict | None = None,
    open_loop: bool = True,
    plan: Plan | None = None,
) -> dict[str, np.ndarray]:
    """Run samples ``indices`` (closed loop and open loop on the same draws); a worker's unit of work.

    Everything comes from the scenario reference and ``plan`` (the campaign's, made once
    in the parent; without it the worker plans the scenario itself), built once per
    process, so the function can run in another process or on a Dask worker; the
    per-sample seeds make the numbers the same whichever executor ran them.
    """
    p, closed, opened = _worker_setup(scenario_ref, plant, solver, plan_override, open_loop, plan)
    rows = {f: [] for f in FIELDS}
    for i in indices:
        r = closed.run(sample_seed(seed, i), log=False)
        o = opened.run(sample_seed(seed, i), log=False) if open_loop else None
        failed = r if r.error else o if o is not None and o.error else None
        if failed is not None:
            at = f" at step {failed.error_step}" if failed.error_step is not None else ""
            at += f" (t = {failed.error_time:.6g} s)" if failed.error_time is not None else ""
            loop = "" if failed is r else " (open loop)"
            raise RunFailed(f"sample {i}{loop} (seed {sample_seed(seed, i)}){at}: {failed.error}")
        residual = r.tail_costs.get(p.updates.times[-1], np.nan) if p.updates.times else 0.0
        rows["index"].append(i)
        rows["cost"].append(r.cost)
        rows["open_loop_cost"].append(o.cost if o is not None else np.nan)
        rows["tail_residual"].append(float(residual))
        rows["switches"].append(r.switches)
        rows["sensor_J"].append(r.sensor_J)
        rows["actuator_J"].append(r.actuator_J)
        rows["ip_solved"].append(r.ip_solved)
        rows["final_state"].append(np.asarray(r.final_state, dtype=float))
        rows["open_loop_final_state"].append(o.final_state if o is not None else np.full(len(r.final_state), np.nan))
    return {k: np.asarray(v) for k, v in rows.items()}


_WORKERS: dict = {}
_ATEXIT = []


def _worker_setup(scenario_ref: str, plant: str, solver: str, plan_override, open_loop: bool, plan=None):
    """The plan and the loaded co-simulations of a worker process, built once and reused.

    The campaign's plan comes from the parent (planning once, not once per worker: the
    closed-loop objective takes seconds); without one the worker plans the scenario.
    Loading the FMU happens once per process and campaign setting, not per chunk; the
    FMU instance is reset between runs, as FMPy recommends for loops.
    """
    import atexit
    import pickle

    from .cosim import CoSimulation

    scenario = _with_objective(load_scenario(scenario_ref), plan_override)
    key = (
        scenario_ref,
        Path(scenario.source).stat().st_mtime_ns,
        plant,
        solver,
        json.dumps(plan_override, sort_keys=True),
        open_loop,
        None if plan is None else hashlib.sha256(pickle.dumps(plan)).hexdigest(),
    )
    if key not in _WORKERS:
        _close_workers()  # one campaign setting per process at a time
        p = plan if plan is not None else scenario_plan(scenario)
        if plan_override and plan is None:
            p = apply_override(p, scenario, plan_override)
        closed = CoSimulation(scenario, p, plant=plant, solver=solver)
        opened = CoSimulation(scenario, open_loop_plan_of(p), plant=plant) if open_loop else None
        if not _ATEXIT:
            atexit.register(_close_workers)
            _ATEXIT.append(True)
        _WORKERS[key] = (p, closed, opened)
    return _WORKERS[key]


def _close_workers() -> None:
    for value in _WORKERS.values():
        for cosim in value[1:]:
            if cosim is not None:
                cosim.close()
    _WORKERS.clear()


def _with_objective(scenario: Scenario, override: dict | None) -> Scenario:
    """``--objective`` reaches the workers in the plan override: ``{"objective": ...}``."""
    if override and "objective" in override:
        return replace(scenario, objective=override["objective"])
    return scenario


def apply_override(p: Plan, scenario: Scenario, override: dict) -> Plan:
    """A plan with another nominal sequence, measurement times and/or update times
    (``{"bits": [...], "times": [...], "updates": [...]}``; the studies beyond the paper)."""
    from onoff_cosim.controller.openloop import open_loop_from_bits

    if "bits" in override:
        p = replace(p, open_loop=open_loop_from_bits(scenario.model, override["bits"], C_act=scenario.C_act))
    if "times" in override:
        from onoff_cosim.controller.objective import reduced_objective

        times = scenario.model.check_times(override["times"])
        p = replace(p, measurement_times=times, reduced_cost=reduced_objective(scenario.model, times))
    if "updates" in override:
        p = replace(p, updates=replace(p.updates, times=tuple(int(t) for t in override["updates"])))
    return p


@dataclass
class Campaign:
    """A finished (or resumed) campaign's per-sample results and summary."""

    scenario: str
    samples: int
    seed: int
    plant: str
    rows: dict
    reduced_cost: float
    wall_s: float
    out_dir: Path

    def summary(self) -> dict:
        c = self.rows["cost"]
        o = self.rows["open_loop_cost"]
        n = len(c)
        return {
            "scenario": self.scenario,
            "samples": n,
            "seed": self.seed,
            "plant": self.plant,
            "mean_cost": float(np.mean(c)),
            "stderr": float(np.std(c, ddof=1) / np.sqrt(n)) if n > 1 else None,
            "open_loop_mean_cost": float(np.mean(o)) if np.isfinite(o).all() else None,
            "open_loop_stderr": float(np.std(o, ddof=1) / np.sqrt(n)) if n > 1 and np.isfinite(o).all() else None,
            "reduced_cost": self.reduced_cost,
            "tail_residual_mean": _finite_mean(self.rows["tail_residual"]),
            "ip_solved": int(np.sum(self.rows["ip_solved"])),
            "mean_switches": float(np.mean(self.rows["switches"])),
            "mean_actuator_J": float(np.mean(self.rows["actuator_J"])),
            "mean_sensor_J": float(np.mean(self.rows["sensor_J"])),
            "wall_s": self.wall_s,
            "results": str(self.out_dir / "samples.parquet"),
        }


def _finite_mean(values: np.ndarray) -> float | None:
    """The mean of the finite values (tails a backend could not solve are NaN), None if there are none."""
    finite = np.asarray(values, dtype=float)[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


class Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, total: int, label: str, *, enabled: bool = True):
        self.total, self.label, self.done = total, label, 0
        self.t0 = time.perf_counter()
        self.enabled = enabled and total > 0

    def advance(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        frac = self.done / self.total
        bar = "#" * int(30 * frac)
        elapsed = time.perf_counter() - self.t0
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total}  {elapsed:6.1f} s")
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _chunk_path(out_dir: Path, start: int) -> Path:
    return out_dir / "chunks" / f"samples-{start:07d}.npz"


def _save_chunk(out_dir: Path, start: int, rows: dict) -> None:
    with atomic_path(_chunk_path(out_dir, start)) as tmp:
        np.savez(tmp, **rows)


def _load_done(out_dir: Path) -> dict[int, dict]:
    """The completed chunks; a damaged one (truncated, garbage, wrong rows) is dropped with a
    warning, so that its samples run again (the per-sample seeds give the same numbers)."""
    done = {}
    for path in sorted((out_dir / "chunks").glob("samples-*.npz")):
        if ".partial" in path.name:  # left by an interrupted write of an older version
            continue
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
            print(f"onoff-cosim: warning: {path} is damaged ({exc}); its samples run again", file=sys.stderr)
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


def _prepare_out(out: Path, record: dict, resume: bool) -> dict[int, dict]:
    """Check the results folder against ``resume`` and the campaign's identity, record it;
    the chunks already done."""
    meta_path = out / "campaign.json"
    has_results = (out / "samples.parquet").exists() or any((out / "chunks").glob("samples-*.npz"))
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
    return _load_done(out) if resume else {}


@contextmanager
def _exclusive(out: Path):
    """Hold ``out/.lock`` (an flock, released when the process ends, however it ends): one
    campaign at a time writes a folder."""
    import fcntl

    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise UserError(f"cannot write to {out}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another process"
            raise UserError(f"{out}: another campaign (pid {holder}) is writing to this folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)


def _dask_client(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise UserError("--dask needs dask.distributed: pip install 'onoff-cosim[dask]'") from None
    try:
        return Client(address, timeout="10s")
    except OSError as exc:
        raise UserError(f"--dask {address}: cannot reach the scheduler ({exc})") from None


def _worker_init() -> None:
    """A local worker ignores Ctrl-C (the campaign decides) and dies with the campaign."""
    import signal

    from .isolation import _die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()


def _execute_local(tasks, args: tuple, *, workers: int, finished) -> None:
    """Chunks on local worker processes. On Ctrl-C, SIGTERM, a failed chunk or a dead worker
    the pool is stopped at once (workers killed, pending chunks dropped): what completed is kept."""
    import multiprocessing as mp
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init)
    try:
        futures = {pool.submit(run_chunk, args[0], idx, *args[1:]): s for s, idx in tasks}
        for fut in as_completed(futures):
            try:
                rows = fut.result()
            except BrokenProcessPool:
                raise RunFailed("a worker process died (killed from outside, or out of memory)") from None
            finished(futures[fut], rows)
    finally:
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        sweep_unpacked()  # the FMU folders of workers killed mid-chunk


def _execute(tasks, args: tuple, *, workers: int, dask_address: str | None, finished) -> None:
    """Run the chunks serially, on local worker processes or on a Dask cluster; ``finished(start, rows)``
    is called as each completes."""
    scenario_ref = args[0]
    if dask_address:
        from distributed import as_completed as dask_completed

        with _dask_client(dask_address) as client:
            futures = {client.submit(run_chunk, scenario_ref, idx, *args[1:], pure=False): s for s, idx in tasks}
            for fut in dask_completed(futures):
                finished(futures[fut], fut.result())
    elif workers > 1 and len(tasks) > 1:
        _execute_local(tasks, args, workers=workers, finished=finished)
    else:
        for s, idx in tasks:
            finished(s, run_chunk(scenario_ref, idx, *args[1:]))


def run_campaign(
    scenario_ref: str,
    *,
    samples: int,
    seed: int,
    plant: str = "fmu",
    workers: int = 1,
    dask_address: str | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    solver: str = "exact",
    progress: bool = True,
    plan_override: dict | None = None,
    open_loop: bool = True,
) -> Campaign:
    """Run ``samples`` closed-loop runs (and the open loop on the same draws) of a scenario.

    Samples are processed in chunks of 50, each saved atomically under
    ``out_dir/chunks`` as it completes; with ``resume`` the completed chunks of an
    interrupted campaign are kept and only the rest is run. ``workers`` > 1 uses
    local processes; ``dask_address`` sends the chunks to a dask.distributed
    scheduler. The per-sample seeds make the results identical either way.
    """
    scenario = _with_objective(load_scenario(scenario_ref), plan_override)
    if samples < 1:
        raise UserError(f"--samples must be >= 1, got {samples}")
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir) if out_dir else Path("runs") / f"mc-{scenario.name}-{plant}-{seed}"
    settings = {"samples": samples, "seed": seed, "plant": plant, "solver": solver}
    settings.update(plan_override=plan_override, open_loop=open_loop)
    p = scenario_plan(scenario)
    if plan_override:
        p = apply_override(p, scenario, plan_override)
    args = (scenario_ref, seed, plant, solver, plan_override, open_loop, p)
    record = campaign_record(scenario, p, settings, _fmu_sha256(scenario) if plant == "fmu" else None)
    if dask_address:
        _dask_client(dask_address).close()  # reach the scheduler before anything is written
    with _exclusive(out):
        results = _prepare_out(out, record, resume)
        bar = Progress(samples, f"{scenario.name} ({plant})", enabled=progress)
        bar.advance(sum(len(v["index"]) for v in results.values()))
        tasks = [(s, list(range(s, min(s + CHUNK, samples)))) for s in range(0, samples, CHUNK) if s not in results]

        def finished(start: int, rows: dict) -> None:
            results[start] = rows
            _save_chunk(out, start, rows)
            bar.advance(len(rows["index"]))

        t0 = time.perf_counter()
        _execute(tasks, args, workers=workers, dask_address=dask_address, finished=finished)
        wall = time.perf_counter() - t0
        rows = {k: np.concatenate([results[s][k] for s in sorted(results)]) for k in FIELDS}
        camp = Campaign(scenario.name, samples, seed, plant, rows, p.reduced_cost, wall, out)
        _write_results(out, camp)
    return camp


def _fmu_sha256(scenario: Scenario) -> str:
    """The sha256 of the plant FMU the scenario names (built first if it is a source folder)."""
    from onoff_cosim.plant_fmu import inspect_fmu

    from .plant import resolve_fmu

    return inspect_fmu(resolve_fmu(scenario.plant)).sha256


def _write_results(out: Path, camp: Campaign) -> None:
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
