"""Monte Carlo campaigns of closed-loop runs: per-sample seeds, chunks on workers or Dask, resume."""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import pickle
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from onoff_cosim.controller.planning import Plan
from onoff_cosim.plant_fmu import sweep_unpacked

from ..config.limits import check_memory
from ..config.plans import PlanChange, apply_change, open_loop_plan_of, scenario_plan
from ..config.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario
from ..errors import RunFailed, UserError
from ..jsonout import dumps
from ..notes import note, status, stderr_is_terminal
from ..sim.fmuplant import map_fmu
from ..sim.isolation import probe_design_model
from ..sim.start import read_start
from . import store
from .store import CHUNK, FIELDS, Campaign

__all__ = ["Campaign", "ChunkTask", "close_worker", "run_campaign", "run_chunk", "sample_seed"]


def sample_seed(seed: int, index: int) -> list[int]:
    """The seed of sample ``index`` of a campaign: independent of the executor and chunking."""
    return [int(seed), int(index)]


@dataclass(frozen=True)
class ChunkTask:
    """A worker's unit of work: samples ``indices`` of the campaign ``seed``, run on ``plant``
    with the campaign's ``plan`` (made once, in the parent), closed loop and (with
    ``open_loop``) the open loop on the same draws. Everything else comes from the scenario
    file ``scenario_ref``, so a task can run in another process or on a Dask worker."""

    scenario_ref: str
    indices: tuple[int, ...]
    seed: int
    plant: str
    solver: str
    open_loop: bool
    plan: Plan
    scenario_digest: str = ""  # what the worker must read at scenario_ref (:func:`scenario_digest`)
    controller_fmu: str = ""  # the controller FMU in the loop (absolute path), else the Python controller


def scenario_digest(scenario: Scenario) -> str:
    """A hash of the fully resolved scenario: a worker that reads another file at the same path
    (another machine, an edit since) refuses the chunk rather than run something else."""
    return hashlib.sha256(json.dumps(json.loads(dumps(scenario.data)), sort_keys=True).encode()).hexdigest()


def _campaign_ref(scenario_ref: str, scenario: Scenario) -> str:
    """How workers find the scenario: a built-in by name (each reads its own install), a file
    by its absolute path (a Dask worker's working folder is its own)."""
    return scenario_ref if str(scenario_ref) in BUILTIN_SCENARIOS else str(Path(scenario.source).resolve())


def run_chunk(task: ChunkTask) -> dict[str, np.ndarray]:
    """Run one chunk; the per-sample seeds make its numbers the same whichever executor ran it."""
    rows = {f: [] for f in FIELDS}
    for i, r, o in _chunk_runs(task, *_worker_cosims(task)):
        updates = task.plan.updates.times
        residual = r.tail_costs.get(updates[-1], np.nan) if updates else 0.0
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


def _chunk_runs(task: ChunkTask, closed, opened, twin) -> list[tuple]:
    """(sample, closed-loop result, open-loop result or None) of each sample of the chunk: the
    closed loops in one batch and the open loops in another, at the same time where each has an
    FMU process of its own (else the open loops of the samples before the first closed-loop
    failure, after the closed ones); closed loops alone in two halves at the same time, in the
    processes of ``closed`` and its ``twin``. A failure raises :class:`RunFailed` naming the
    one a sample-by-sample order (closed, then open, sample after sample) meets first."""
    seeds = [sample_seed(task.seed, i) for i in task.indices]
    if opened is not None and closed.concurrent and opened.concurrent:
        runs, opens = _both_batches(closed, opened, seeds)
        c = _first_failed(runs)
        opens = opens[: len(seeds) if c is None else c]  # those the order above would have run
    elif opened is None and twin is not None and len(seeds) > 1:
        runs, opens = _halves(closed, twin, seeds), None
        c = _first_failed(runs)
    else:
        runs = closed.run_batch(seeds)
        c = _first_failed(runs)
        opens = opened.run_batch(seeds[: len(seeds) if c is None else c]) if opened is not None else None
    o = _first_failed(opens) if opens is not None else None
    if o is not None:
        _raise_failed(task, task.indices[o], opens[o], " (open loop)")
    if c is not None:
        _raise_failed(task, task.indices[c], runs[c], "")
    return [(i, runs[j], opens[j] if opens is not None else None) for j, i in enumerate(task.indices)]


def _both_batches(closed, opened, seeds) -> tuple[list, list]:
    """The closed and the open loops of ``seeds`` at the same time, each in its FMU's process
    (two cores for one worker). The open loops run past a closed loop that failed, and the
    caller drops those. If anything but a run's failure stops this (Ctrl-C), the worker's
    co-simulations are ended, so that no answer is left waiting in a process kept for the next chunk."""
    try:
        collect_closed = closed.start_batch(seeds)
        collect_open = opened.start_batch(seeds)
        return collect_closed(), collect_open()
    except BaseException:
        close_worker()
        raise


def _halves(closed, twin, seeds) -> list:
    """The closed loops of ``seeds``, the first half in ``closed``'s FMU process and the second
    in ``twin``'s at the same time, as one batch gives them: in order, ending at the first
    failure (the second half dropped when the first failed)."""
    h = (len(seeds) + 1) // 2
    try:
        first, second = closed.start_batch(seeds[:h]), twin.start_batch(seeds[h:])
        a, b = first(), second()
    except BaseException:
        close_worker()
        raise
    return a if len(a) < h or _first_failed(a) is not None else a + b


def _first_failed(results) -> int | None:
    """The position of the first failed result of a batch (those before it may be lost: None)."""
    return next((j for j, r in enumerate(results) if r is not None and r.error), None)


def _raise_failed(task: ChunkTask, i: int, failed, loop: str):
    at = f" at step {failed.error_step}" if failed.error_step is not None else ""
    at += f" (t = {failed.error_time:.6g} s)" if failed.error_time is not None else ""
    raise RunFailed(f"sample {i}{loop} (seed {sample_seed(task.seed, i)}){at}: {failed.error}")


_WORKER: dict = {}  # the one campaign setting a worker process holds: key -> (closed, open) co-simulations


def _worker_cosims(task: ChunkTask):
    """The loaded co-simulations of a worker process, built once per campaign setting and reused:
    the FMU is loaded once per process, not per chunk, and reset between runs."""
    import atexit

    from ..sim.master import CoSimulation

    scenario = read_start(load_scenario(task.scenario_ref), say=False)
    if task.scenario_digest and scenario_digest(scenario) != task.scenario_digest:
        raise UserError(
            f"{task.scenario_ref}: this worker reads another scenario at that path than the campaign planned "
            "with (give workers the same files: a shared folder, or the same copy at the same path)"
        )
    key = (
        task.scenario_ref,
        Path(scenario.source).stat().st_mtime_ns,
        task.plant,
        task.solver,
        task.open_loop,
        hashlib.sha256(pickle.dumps(task.plan)).hexdigest(),
        task.controller_fmu,
    )
    if key not in _WORKER:
        if not _WORKER:
            atexit.register(close_worker)
        close_worker()
        ctrl = task.controller_fmu or None
        loop = dict(plant=task.plant, solver=task.solver, notes=False, controller_fmu=ctrl)
        closed = CoSimulation(scenario, task.plan, **loop)
        opened = twin = None
        try:
            if task.open_loop:
                opened = CoSimulation(scenario, open_loop_plan_of(task.plan), plant=task.plant, notes=False)
            elif closed.concurrent:  # a second FMU process for closed loops alone (:func:`_halves`)
                twin = CoSimulation(scenario, task.plan, **loop, mapped=closed.mapped)
        except BaseException:
            closed.close()
            raise
        _WORKER[key] = (closed, opened, twin)
    return _WORKER[key]


def close_worker() -> None:
    """End this process's loaded co-simulations and their FMU processes (a campaign run here
    keeps them for the next chunk of the same setting; the next setting ends them itself)."""
    for cosims in _WORKER.values():
        for cosim in cosims:
            if cosim is not None:
                cosim.close()
    _WORKER.clear()


class Progress:
    """A one-line progress bar on stderr (:func:`..notes.status`): rewritten in place on a
    terminal; elsewhere a whole line at the start, at each tenth done and at the end."""

    def __init__(self, total: int, label: str, *, enabled: bool = True):
        self.total, self.label, self.done = total, label, 0
        self.t0 = time.perf_counter()
        self.enabled = enabled and total > 0
        self._width, self._tenth = 0, -1

    def advance(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        frac = self.done / self.total
        tenth = int(10 * frac)
        if tenth == self._tenth and not stderr_is_terminal():
            return
        self._tenth = tenth
        bar = "#" * int(30 * frac)
        elapsed = time.perf_counter() - self.t0
        line = f"{self.label} [{bar:<30}] {self.done}/{self.total}  {elapsed:6.1f} s"
        self._width = status(line, width=self._width, final=self.done >= self.total)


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

    from ..sim.isolation import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()


def _execute_local(tasks, *, workers: int, finished) -> None:
    """Chunks on local worker processes, at most two a worker submitted at a time (the task
    list is never built whole). On Ctrl-C, SIGTERM, a failed chunk or a dead worker the pool
    is stopped at once (workers killed, pending chunks dropped): what completed is kept."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init)
    try:
        pending = {pool.submit(run_chunk, task) for task in itertools.islice(tasks, 2 * workers)}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                try:
                    rows = fut.result()
                except BrokenProcessPool:
                    raise RunFailed("a worker process died (killed from outside, or out of memory)") from None
                finished(rows)
                pending.update(pool.submit(run_chunk, task) for task in itertools.islice(tasks, 1))
    finally:
        killed = list(getattr(pool, "_processes", {}).values())
        for proc in killed:
            proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        sweep_unpacked(wait_for=[p.pid for p in killed])  # the FMU folders of workers killed mid-chunk


#: Chunks a Dask scheduler holds at a time (the rest are submitted as these complete).
DASK_WINDOW = 64


def _execute(tasks, *, chunks: int, workers: int, dask_address: str | None, finished) -> None:
    """Run ``chunks`` chunks (``tasks``, an iterator) serially, on local worker processes or
    on a Dask cluster; ``finished(rows)`` is called as each completes."""
    tasks = iter(tasks)
    if dask_address:
        from distributed import as_completed as dask_completed

        with _dask_client(dask_address) as client:
            submit = lambda task: client.submit(run_chunk, task, pure=False)  # noqa: E731
            running = dask_completed([submit(task) for task in itertools.islice(tasks, DASK_WINDOW)])
            for fut in running:
                finished(fut.result())
                for task in itertools.islice(tasks, 1):
                    running.add(submit(task))
    elif workers > 1 and chunks > 1:
        _execute_local(tasks, workers=workers, finished=finished)
    else:
        for task in tasks:
            finished(run_chunk(task))


def default_out(scenario_name: str, plant: str, seed: int, controller_fmu=None) -> Path:
    """A campaign's results folder when ``--out`` is not given: ``runs/mc-<scenario>-<plant>-<seed>``,
    and ``-<controller FMU's name>`` after it for a controller FMU's campaign, which is another
    campaign than the Python controller's (the same folder refused it as another campaign's)."""
    name = f"mc-{scenario_name}-{plant}-{seed}"
    if controller_fmu is not None:
        name += f"-{Path(controller_fmu).stem}"
    return Path("runs") / name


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
    objective: str | None = None,
    change: PlanChange | None = None,
    open_loop: bool = True,
    plan_file: str | Path | None = None,
    plan_cache: bool = True,
    controller_fmu: str | Path | None = None,
) -> Campaign:
    """Run ``samples`` closed-loop runs (and the open loop on the same draws) of a scenario.

    The plan is made once, here (see :func:`_planned`). Chunks of :data:`.store.CHUNK`
    samples are saved under ``out_dir/chunks`` as they complete; ``resume`` keeps those of an
    interrupted campaign. ``workers`` > 1 uses local processes, ``dask_address`` a Dask
    scheduler; the per-sample seeds make the results identical either way. ``controller_fmu``:
    the controller FMU of ``export-controller`` in place of the Python controller."""
    workers = _checked_counts(samples, workers, dask_address)
    started = time.perf_counter()  # the wall time counts the planning too
    scenario, p, sha256 = _planned(scenario_ref, samples, plant, objective, change, plan_file, plan_cache, progress)
    out = Path(out_dir) if out_dir else default_out(scenario.name, plant, seed, controller_fmu)
    override = {**({"objective": objective} if objective else {}), **(change.to_json() if change else {})}
    settings = {"samples": samples, "seed": seed, "plant": plant, "solver": solver}
    settings.update(plan_override=override or None, open_loop=open_loop)
    settings.update(_controller_setting(controller_fmu, scenario, p))
    record = store.campaign_record(scenario, p, settings, sha256)
    if dask_address:
        _dask_client(dask_address).close()  # reach the scheduler before anything is written
    with store.undone_if_refused(out), store.exclusive(out):
        results = store.prepare_out(out, record, resume)
        before = store.previous_wall(out) if results else 0.0  # what earlier runs of it spent
        bar = Progress(samples, f"{scenario.name} ({plant})", enabled=progress)
        bar.advance(sum(len(v["index"]) for v in results.values()))
        starts = [s for s in range(0, samples, CHUNK) if s not in results] if results else range(0, samples, CHUNK)
        tasks = _tasks(_campaign_ref(scenario_ref, scenario), scenario, p, settings, starts)

        def finished(rows: dict) -> None:
            start = int(rows["index"][0])
            results[start] = rows
            store.save_chunk(out, start, rows)
            store.save_wall(out, before + time.perf_counter() - started)
            bar.advance(len(rows["index"]))

        _execute(tasks, chunks=len(starts), workers=workers, dask_address=dask_address, finished=finished)
        wall = time.perf_counter() - started
        rows = {k: np.concatenate([results[s][k] for s in sorted(results)]) for k in FIELDS}
        camp = Campaign(scenario.name, samples, seed, plant, rows, p.reduced_cost, before + wall, out, p)
        camp.plant_noise, camp.wall_s_this_run = _fed(scenario, plant), wall
        store.save_wall(out, camp.wall_s)
        store.write_results(out, camp)
    return camp


def _tasks(ref: str, scenario, p, settings: dict, starts):
    """The chunks of a campaign still to run, as tasks a worker process or Dask can take."""
    samples, seed, plant, solver = (settings[k] for k in ("samples", "seed", "plant", "solver"))
    task = ChunkTask(ref, (), seed, plant, solver, settings["open_loop"], p, scenario_digest(scenario))
    task = replace(task, controller_fmu=settings.get("controller_fmu", ""))
    return (replace(task, indices=tuple(range(s, min(s + CHUNK, samples)))) for s in starts)


def _controller_setting(controller_fmu, scenario, p) -> dict:
    """The campaign's setting of its controller FMU, as its workers find it (an absolute
    path), checked against the plan before any worker starts; none for the Python one."""
    if controller_fmu is None:
        return {}
    from ..sim.controllerfmu import check_controller_fmu

    check_controller_fmu(
        controller_fmu, scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times, p.interim, p.aims
    )
    return {"controller_fmu": str(Path(controller_fmu).resolve())}


def _checked_counts(samples: int, workers: int, dask_address: str | None) -> int:
    """The local workers to start: at most one a core (said), more would only make each step
    slower and fail healthy plants on their step_timeout."""
    if samples < 1:
        raise UserError(f"--samples must be >= 1, got {samples}")
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    cores = os.cpu_count() or 1
    if workers > cores and not dask_address:
        note(f"--workers {workers}: this machine has {cores} cores, so {cores} workers run")
        return cores
    return workers


def _fed(scenario, plant: str) -> dict | None:
    """What of the noise the campaign's FMU plant is fed (:meth:`PlantSpec.plant_noise`)."""
    return scenario.plant.plant_noise() if plant == "fmu" else None


def _planned(scenario_ref: str, samples: int, plant: str, objective, change, plan_file, plan_cache, progress: bool):
    """The campaign's scenario (``objective`` overrides its ``[planning] objective``), its plant
    FMU's sha256 (the FMU checked first: a wrong map fails before the planning) and its plan,
    from ``plan_file``, the cache or made (:func:`..config.plans.scenario_plan`), with ``change``."""
    scenario = read_start(load_scenario(scenario_ref))
    _check_size(scenario, samples)
    if objective is not None:
        scenario = scenario.with_planning(objective=objective)
    sha256 = None
    if plant == "fmu":
        mapped = map_fmu(scenario.plant, scenario.model, C_act=scenario.planning.C_act)
        # a model that does not fit, refused before the planning; the FMU's notes said once, here
        probe_design_model(mapped, scenario.model, notes=True)
        sha256 = mapped.info.sha256
    p = scenario_plan(scenario, plan_file=plan_file, cache=plan_cache, progress=progress)
    return scenario, (apply_change(p, scenario, change) if change is not None else p), sha256


def _check_size(scenario: Scenario, samples: int) -> None:
    """The per-sample results (held until the campaign ends, then copied into the Parquet
    table: about three times their size) must fit in memory."""
    n = scenario.model.n_states
    per_sample = 8 * (len(FIELDS) - 2 + 2 * n)
    check_memory(3 * samples * per_sample, f"--samples {samples}", "run fewer samples, or several campaigns")
