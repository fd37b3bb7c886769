"""The ``onoff-cosim`` commands: each takes the parsed arguments and returns the exit status."""

from __future__ import annotations

import contextlib
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from onoff_cosim.controller.kalman import standard_deviations
from onoff_cosim.controller.model import ModelError
from onoff_cosim.plant_fmu import FMUStepError

from ..config.scenario import PlantSpec, load_scenario, plant_without_model
from ..errors import RunFailed, UserError
from ..notes import warn
from . import render
from .exiting import EXIT_RUN_FAILED, EXIT_USER_ERROR
from .outputs import check_output, command_inputs

__all__ = [
    "EXIT_RUN_FAILED",
    "EXIT_USER_ERROR",
    "cmd_bruteforce",
    "cmd_build_fmu",
    "cmd_energy",
    "cmd_export_controller",
    "cmd_identify",
    "cmd_lut",
    "cmd_montecarlo",
    "cmd_reproduce",
    "cmd_run",
    "cmd_schedule",
    "schedule_json",
]


def _plan_for(args, scenario, measurements=None, seed: int = 0):
    """The scenario's plan: the ``--plan`` file's, the cached one (unless ``--replan``) or a new
    one; a model error is reported as the user's (file named)."""
    from ..config.plans import scenario_plan

    plan_file = getattr(args, "plan", None)
    try:
        return scenario_plan(
            scenario,
            measurements,
            seed=seed,
            plan_file=plan_file,
            cache=not getattr(args, "replan", False),
            progress=not (getattr(args, "json", False) or getattr(args, "quiet", False)),
        )
    except ModelError as exc:
        raise UserError(f"{scenario.source}: {exc}") from None


def _floor_json(p) -> dict | None:
    """The closed-loop objective's lower bound of any causal policy's expected cost, or None;
    ``gap`` = (predicted - floor) / predicted, how far the plan can be from the best policy, and
    ``gap_stderr`` its standard error: the floor is exact (quadrature), the predicted cost a
    Monte Carlo mean with standard error s, so d gap = floor / predicted^2 s. A negative gap
    within it is the estimate's noise, not a plan better than the bound."""
    f = p.floor
    if f is None:
        return None
    pred, s = p.predicted_cost, p.predicted_cost_stderr
    gap = (pred - f.value) / pred if pred > 0 else 0.0
    gap_stderr = f.value / pred**2 * s if pred > 0 else 0.0
    return {
        "value": f.value,
        "gap": gap,
        "gap_stderr": gap_stderr,
        "times": list(f.times),
        "sets_bounded": f.sets,
        "complete": f.complete,
    }


def cmd_build_fmu(args) -> int:
    from onoff_cosim.plant_fmu import build_fmu, builtin_source_dir, inspect_fmu, is_fmu_source_dir

    source = Path(args.source) if args.source else builtin_source_dir(args.model)
    if not is_fmu_source_dir(source):
        raise UserError(f"{source}: not an FMU source folder (needs config.h, model.c, modelDescription.xml)")
    out = Path(args.out) if args.out else Path.cwd() / f"{source.name}.fmu"
    from ..record.run import check_writable

    check_writable(out)  # before the compiler runs
    check_output(out, "--out", [], "an FMU")
    render.info(f"building {source.name} from {source} ...")
    path = build_fmu(source, out, fmi_version=args.fmi)
    fmu = inspect_fmu(path)
    if args.json:
        fields = {"model_name": fmu.model_name, "fmi_version": fmu.fmi_version, "sha256": fmu.sha256}
        render.emit_json({"fmu": str(path), **fields, "validation_problems": []})
    else:
        print(f"built {path} (FMI {fmu.fmi_version}, {fmu.model_name}); fmpy validation: no problems")
    return 0


def schedule_json(scenario, p) -> dict:
    """The ``schedule --json`` object (its field names are an interface)."""
    ol = p.open_loop
    return {
        "scenario": scenario.name,
        "horizon": scenario.model.N,
        "open_loop": {
            "sequence": [int(b) for b in ol.bits],
            "nominal_cost": ol.nominal_cost,
            "expected_cost": ol.expected_cost,
            "switches": ol.switches,
            "transitions": ol.transitions,
            "objective": ol.objective,
            "lower_bound": ol.lower_bound,
            "gap": None if ol.lower_bound is None else ol.gap,  # no bound, no gap (a closed-loop plan's)
            "gap_limit": ol.gap_limit,
            "proven": ol.proven,
            "status": ol.status,
            "solve_s": ol.solve_time,
        },
        "measurements": {
            "times": list(p.measurement_times),
            "reduced_cost": p.reduced_cost,
            "searched_times": list(p.schedule.times),
            "shifted_by": p.shifted_by,
            "search": p.schedule.method,
            "searched_cost": p.schedule.reduced_cost,
            "lower_bound": p.schedule.lower_bound,
            "gap": p.schedule.gap,
            "search_message": p.schedule.message,
            "search_s": p.schedule.solve_time,
        },
        "updates": {
            "times": list(p.updates.times),
            "policy": p.policy,
            "delay": p.delay,
            "assumption_holds": p.updates.assumption_holds,
            "threshold": p.updates.threshold,
            "message": p.updates.message,
            "aims": _aims_json(scenario.model, p),
        },
        "objective": p.objective,
        "predicted_cost": p.predicted_cost,
        "predicted_cost_stderr": p.predicted_cost_stderr,
        "closed_loop_floor": _floor_json(p),
        "interim": _interim_json(p),
        "tail_residual": p.updates.residual,
        "tail_residual_stderr": p.updates.residual_stderr,
        "ip_solved": p.updates.ip_solved,
    }


def _aims_json(model, p) -> list[dict]:
    """What each update's tail aims at: x_d + shift (a hedged update's shift, else zero)."""
    out = []
    for i, Tu in enumerate(p.updates.times):
        shift = np.zeros(model.n_states) if p.aims is None else p.aims[i]
        out.append({"step": int(Tu), "target": (model.xd + shift).tolist(), "shift": shift.tolist()})
    return out


def _interim_json(p) -> dict | None:
    """The plan's interim decision (:mod:`onoff_cosim.controller.interim`), or None."""
    d = p.interim
    if d is None:
        return None
    return {
        "measurement": d.measure_step,
        "inputs": [d.first_step, d.update_step - 1],
        "edges": d.edges.tolist(),
        "choices": d.choices.tolist(),
        "predicted_cost": d.expected_cost,
        "quadrature_error": d.quadrature_error,
        "single_update_cost": d.single_cost,
    }


def _scenario(args):
    """The scenario of a command, with ``--objective`` (where the command has it) applied and,
    where ``[plant] start = "read"``, x(0) as its FMU starts (:func:`..sim.start.read_start`)."""
    from ..sim.start import read_start

    scenario = read_start(load_scenario(args.scenario))
    objective = getattr(args, "objective", None)
    return scenario.with_planning(objective=objective) if objective else scenario


def cmd_schedule(args) -> int:
    from ..config.planfile import plan_basis, write_plan

    scenario = _scenario(args)
    if args.out:
        _check_plan_out(Path(args.out))
        check_output(args.out, "--out", command_inputs(args, scenario), "a plan file")
    p = _plan_for(args, scenario, args.measurements, seed=args.seed)
    out = schedule_json(scenario, p)
    if args.out:
        out["plan_file"] = str(write_plan(args.out, scenario, p, plan_basis(scenario, args.measurements, args.seed)))
    if args.json:
        render.emit_json(out)
    else:
        render.print_schedule(scenario, p, out)
    return 0


def _check_plan_out(path: Path) -> None:
    """A ``--out`` plan file that can be written, checked before the planning."""
    from ..record.run import check_writable

    if path.is_dir():
        raise UserError(f"--out {path}: a folder; give the plan file's name (e.g. plan.json)")
    check_writable(path)


def _check_samples(scenario, flag: str, samples: int) -> None:
    """A study's Monte Carlo on the design model must fit in memory (before any planning)."""
    from ..config.limits import check_monte_carlo

    check_monte_carlo(scenario.model, samples, f"{flag} {samples}", f"ask for fewer ({flag})")


def _with_lut(lut, path: str, scenario, p):
    """The plan with its updates the lookup table's, if the table fits the plan: a plan's
    tables (any measurements) must match its times exactly; the paper's one-measurement
    table (Section V-B4) sets the single update."""
    from onoff_cosim.controller.lut import PlanLookupTable, plan_fingerprint
    from onoff_cosim.controller.model import ModelError

    try:
        lut.check_fits(scenario.model)
    except ModelError as exc:
        raise UserError(f"--lut {path}: {exc}; build it with onoff-cosim lut for {scenario.name}") from None
    bits = p.open_loop.bits
    if isinstance(lut, PlanLookupTable):
        if p.aims is not None:
            raise UserError(
                f"--lut {path}: {scenario.name}'s plan has hedged updates; lookup tables store tails aimed at x_d"
            )
        if not lut.made_for(scenario.model, bits, p.measurement_times, p.updates.times, p.interim):
            raise UserError(
                f"--lut {path}: the tables are for measurements at {list(lut.measurement_times)} and updates at "
                f"{list(lut.update_times)}; {scenario.name}'s plan measures at {list(p.measurement_times)} and "
                f"updates at {list(p.updates.times)} (or another model or nominal sequence): build them with "
                "onoff-cosim lut"
            )
        return p
    if len(p.measurement_times) != 1:
        raise UserError(
            f"--lut {path}: a one-measurement table, and {scenario.name} measures at {list(p.measurement_times)}; "
            "its later tails depend on the earlier measurements: onoff-cosim lut builds a table per update"
        )
    if lut.measure_step not in p.measurement_times:
        raise UserError(
            f"--lut {path}: the table is for a measurement at step {lut.measure_step}, but "
            f"{scenario.name} measures at {list(p.measurement_times)}"
        )
    if lut.update_step >= scenario.model.N or lut.update_step < max(p.measurement_times):
        raise UserError(f"--lut {path}: its update at step {lut.update_step} does not fit the plan")
    if lut.fingerprint != plan_fingerprint(scenario.model, bits, lut.measure_step, lut.update_step):
        raise UserError(
            f"--lut {path}: the table was made for another scenario or plan than {scenario.name} "
            "(its fingerprint does not match); build one with onoff-cosim lut for this scenario"
        )
    return replace(p, updates=replace(p.updates, times=(lut.update_step,)))


def cmd_run(args) -> int:
    from ..config.lutfile import read_lookup_table
    from ..record.run import send_run, wants_viewer, write_run
    from ..sim.fmuplant import map_fmu
    from ..sim.master import CoSimulation

    if args.controller and args.lut:
        raise UserError(
            f"--controller with --lut: the controller FMU {args.controller} makes its own updates (a table it "
            "stores was given to export-controller --lut); pass one of the two"
        )
    scenario = _scenario(args)
    # everything the plan does not decide is checked before the planning: outputs, table, FMU
    _check_outputs(args)
    rrd = _recording_path(args.rrd or Path("runs") / f"{scenario.name}-{args.seed}.rrd")
    _check_recording_outputs(args, scenario, rrd, rrd.with_suffix(".parquet"))
    with recording_lock(rrd):  # until the recording is written: a second run on it is refused
        lut = read_lookup_table(args.lut) if args.lut else None
        mapped = map_fmu(scenario.plant, scenario.model, C_act=scenario.planning.C_act) if args.plant == "fmu" else None
        if mapped is not None:
            from ..sim.isolation import probe_design_model

            probe_design_model(mapped, scenario.model)  # a model that does not fit, refused before the planning
        p = _plan_for(args, scenario)  # the offline plan does not depend on the run's seed
        if lut is not None:
            p = _with_lut(lut, args.lut, scenario, p)
        by = f"the controller FMU {args.controller}" if args.controller else f"{args.solver} tails"
        render.info(f"running {scenario.name} on the {args.plant} plant (seed {args.seed}, {by}) ...")
        cosim_args = dict(plant=args.plant, solver=args.solver, lut=lut, mapped=mapped, controller_fmu=args.controller)
        with CoSimulation(scenario, p, **cosim_args) as cosim:
            result = cosim.run(args.seed)
            identity = cosim.identity
        try:
            rrd, table = write_run(rrd, scenario, result, fmu_identity=identity)
        except (OSError, UserError) as exc:  # a full disk: the numbers are printed, then the error
            _print_run(args, scenario, result, p, None, None, identity)
            why = f"the run finished but its recording {rrd} could not be written ({exc}); its results are above"
            raise UserError(why) from None
    _print_run(args, scenario, result, p, rrd, table, identity)
    if wants_viewer(args):
        _to_viewer(lambda: send_run(args, scenario, result, fmu_identity=identity), rrd)
    if args.serve:
        _serve_until_interrupted(args, rrd)
    if result.error:
        at = f" (t = {result.error_time:.6g} s)" if result.error_time is not None else ""
        render.info(
            f"onoff-cosim: error: the {result.failed or 'plant'} failed at step {result.error_step}{at}: "
            f"{result.error}\n"
            f"what ran until then is in {rrd}"
        )
        return EXIT_RUN_FAILED
    return 0


def _print_run(args, scenario, result, p, rrd, table, identity) -> None:
    if args.json:
        files = {"rrd": None if rrd is None else str(rrd), "timeseries": None if table is None else str(table)}
        render.emit_json({**result.summary(), **files, "plant_fmu": identity})
    else:
        with _text_out(args):
            render.print_run(scenario, result, p.reduced_cost, rrd, table)


def _recording_path(path) -> Path:
    """A --rrd path that ends in .rrd and can be written."""
    from ..record.run import check_writable

    path = Path(path)
    if path.suffix != ".rrd":
        raise UserError(f"--rrd {path}: a Rerun recording file must end in .rrd")
    check_writable(path)
    return path


@contextlib.contextmanager
def recording_lock(rrd: Path, flag: str = "--rrd"):
    """Hold the recording's lock (``.NAME.lock`` beside it, removed after) while a command
    makes and writes it: another onoff-cosim writing the same recording is refused at once
    (exit 2, naming its process) rather than waited for, since one of the two recordings
    would be lost either way."""
    from onoff_cosim.plant_fmu import LockBusy, exclusive_lock, lock_name

    held = contextlib.ExitStack()
    try:
        held.enter_context(exclusive_lock(lock_name(rrd), wait=False))
    except LockBusy as exc:
        who = f"onoff-cosim (pid {exc.pid})" if exc.pid else "onoff-cosim"
        raise UserError(
            f"{flag} {rrd}: another {who} is writing this recording now; this one is refused, not queued: "
            f"wait for it to end or name another {flag}"
        ) from None
    with held:
        yield


def _check_recording_outputs(args, scenario, rrd: Path | None, table: Path | None = None) -> None:
    """The recording, its time series and ``--save``: none an input, none another kind of file."""
    inputs = command_inputs(args, scenario)
    if rrd is not None:
        check_output(rrd, "--rrd", inputs, "a Rerun recording")
    if table is not None:
        check_output(table, f"--rrd {rrd}: its time series", inputs, "a Parquet table")
    if args.save:
        check_output(args.save, "--save", inputs, "a Rerun recording")


def _check_outputs(args) -> None:
    if args.bind is not None and not args.serve:
        raise UserError(f"--bind {args.bind}: the address --serve listens on; add --serve")
    if args.json and args.stdout:
        raise UserError("--stdout sends the recording to standard output, where --json prints; choose one")


def _text_out(args):
    """Where the text result goes: stdout, or stderr when --stdout carries the recording."""
    return contextlib.redirect_stdout(sys.stderr) if args.stdout else contextlib.nullcontext()


def _print_campaign(args, out: dict) -> None:
    if args.json:
        render.emit_json(out)
    else:
        with _text_out(args):
            render.print_campaign(out)


def _to_viewer(send, rrd: Path | None) -> None:
    """Stream to the viewer the flags name; a viewer that cannot be reached is exit 2, saying
    where the recording is (the results are printed before)."""
    try:
        send()
    except (RuntimeError, OSError) as exc:
        kept = f"; the recording is in {rrd}" if rrd else ""
        raise UserError(f"the Rerun viewer could not be reached ({exc}){kept}") from None


def _serve_until_interrupted(args, rrd: Path) -> None:
    """With ``--serve``, serve the recording to Rerun's web viewer, on ``--bind`` only, until Ctrl-C."""
    from ..record.run import serve_recording

    try:
        bind = args.bind or "127.0.0.1"
        proc, url = serve_recording(rrd, bind=bind, open_browser=not args.headless)
    except OSError as exc:
        raise UserError(f"--serve: {exc}; the recording is in {rrd}") from None
    render.info(f"serving {rrd} to the web viewer at {url} (listening on {bind}); Ctrl-C to stop")
    try:
        proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        proc.terminate()
        try:
            proc.wait(2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def cmd_montecarlo(args) -> int:
    from ..record.run import wants_viewer

    scenario = _scenario(args)  # validate before starting workers
    _check_outputs(args)
    if args.serve and not args.rrd:
        raise UserError("montecarlo --serve serves the campaign's recording: name it with --rrd FILE.rrd")
    if args.rrd:
        _recording_path(args.rrd)
    _check_recording_outputs(args, scenario, Path(args.rrd) if args.rrd else None)
    with recording_lock(Path(args.rrd)) if args.rrd else contextlib.nullcontext():
        camp, out = _campaign_recorded(args, scenario)
    if wants_viewer(args):
        from ..record.campaign import record_campaign
        from ..record.run import viewer_sink

        _to_viewer(lambda: record_campaign(viewer_sink(args), scenario, camp, plant=args.plant), args.rrd)
    if args.serve:
        _serve_until_interrupted(args, Path(out["rrd"]))
    return 0


def _campaign_recorded(args, scenario):
    """The campaign, its recording written (``--rrd``) and its results printed."""
    from ..campaign.runner import run_campaign

    camp = run_campaign(
        args.scenario,
        samples=args.samples,
        seed=args.seed,
        plant=args.plant,
        workers=args.workers,
        dask_address=args.dask,
        out_dir=args.out,
        resume=args.resume,
        solver=args.solver,
        progress=not args.quiet,
        objective=args.objective,
        plan_file=args.plan,
        plan_cache=not args.replan,
        controller_fmu=args.controller,
    )
    out = camp.summary()
    if args.rrd:
        from ..record.campaign import write_campaign_recording

        try:
            out["rrd"] = str(write_campaign_recording(args.rrd, scenario, camp, plant=args.plant))
        except OSError as exc:  # a full disk: the results are printed (and kept in the campaign's folder)
            _print_campaign(args, out)
            why = f"the campaign finished but its recording {args.rrd} could not be written ({exc.strerror or exc})"
            raise UserError(f"{why}; its results are above and in {camp.out_dir}") from None
    _print_campaign(args, out)
    return camp, out


def cmd_bruteforce(args) -> int:
    from ..campaign.studies import bruteforce, confirm_best

    scenario = _scenario(args)
    a = args.measurements if args.measurements is not None else scenario.sensing.measurements
    if a < 1:
        raise UserError("bruteforce needs at least one measurement")
    if args.check_samples == 1:  # the parser took it as a whole number >= 0
        raise UserError(f"--check-samples must be 0 (no check) or at least 2, got {args.check_samples}")
    _check_samples(scenario, "--samples", args.samples)
    _check_samples(scenario, "--check-samples", args.check_samples)
    multiple = scenario.sensing.update_policy != "single" and a > 1
    p = _plan_for(args, scenario, a, seed=args.seed)
    bits = p.open_loop.bits
    line = _study_line(args, f"bruteforce {scenario.name}")
    try:
        res = bruteforce(
            scenario.model, a, samples=args.samples, seed=args.seed, multiple=multiple, bits=bits, progress=line
        )
        out = {"scenario": scenario.name, "measurements": a, "plant": "discrete", **res.to_json()}
        if args.check_samples:
            own = (p.measurement_times, p.updates.times)
            line(f"checking the five best points and the plan's, {args.check_samples} samples")
            check = confirm_best(
                res, scenario.model, bits, own, samples=args.check_samples, seed=(args.seed, 1), progress=line
            )
            out["check"] = check.to_json()
    finally:
        line.close()
    if not args.grid:
        out.pop("grid")
    render.emit_json(out) if args.json else render.print_bruteforce(scenario, res, out, args.samples)
    return 0


def cmd_reproduce(args) -> int:
    from ..paper.reproduce import reproduce

    leg = load_scenario("paper-smsu")  # every reproduced scenario has its size (N = 25, two states)
    for name in ("samples", "grid_samples", "check_samples", "fresh_samples"):
        flag = f"--{name.replace('_', '-')}"
        if getattr(args, name) < 2:
            raise UserError(f"{flag} must be at least 2 (a standard error needs two samples)")
        _check_samples(leg, flag, getattr(args, name))
    res = reproduce(
        args.out,
        samples=args.samples,
        seed=args.seed,
        workers=args.workers,
        plant=args.plant,
        fresh_samples=args.fresh_samples,
        grid_samples=args.grid_samples,
        check_samples=args.check_samples,
        progress=not args.quiet,
        log=render.info,
    )
    out = {"out": str(Path(args.out) / "report.md"), "table1": res["table1"], "beyond": res["beyond"]}
    out["wall_s"], out["stage_s"], out["stage_cpu_s"] = res["wall_s"], res["stage_s"], res["stage_cpu_s"]
    render.emit_json(out) if args.json else render.print_reproduce(res, out)
    return 0


def cmd_lut(args) -> int:
    from ..config.lutfile import write_lookup_table
    from ..record.run import check_writable

    scenario = _scenario(args)
    check_writable(Path(args.out))
    inputs = command_inputs(args, scenario)
    check_output(args.out, "--out", inputs, "a lookup table")
    header = Path(args.out).with_suffix(".h")
    check_output(header, f"--out {args.out}: its C header", inputs, "a lookup table's C header")
    _check_samples(scenario, "--samples", args.samples)
    p = _plan_for(args, scenario)
    if len(p.measurement_times) == 1:
        return _paper_lut(args, scenario, p)
    from onoff_cosim.controller.lut import build_plan_table

    if args.measure is not None or args.update is not None:
        raise UserError(
            f"lut: {scenario.name}'s plan measures at {list(p.measurement_times)} and updates at "
            f"{list(p.updates.times)}; its tables follow those times (one per update): leave out --measure and --update"
        )
    model, bits = scenario.model, p.open_loop.bits
    if p.aims is not None:
        raise UserError(
            f"lut: {scenario.name}'s plan has hedged updates (tails aimed at shifted targets); lookup tables "
            "store tails aimed at x_d: plan with [planning] hedge = false for a table"
        )
    lut = build_plan_table(
        model, bits, p.measurement_times, p.updates.times, samples=args.samples, seed=args.seed, interim=p.interim
    )
    out_json, header = write_lookup_table(lut, args.out, model)
    tables = [
        {
            "update_step": t.update_step,
            "measured_before": list(t.measured_before),
            "stored": int(len(t.sequences)),
            "possible": int(2 ** t.sequences.shape[1]),
            "coverage": t.coverage,
        }
        for t in lut.tables
    ]
    out = {"scenario": scenario.name, "measurement_times": list(p.measurement_times), "tables": tables}
    out.update(update_times=list(p.updates.times), json=str(out_json), header=str(header))
    render.emit_json(out) if args.json else render.print_plan_lut(out)
    return 0


def _paper_lut(args, scenario, p) -> int:
    """The paper's table (Section V-B4): one measurement, the tail at one update as a partition
    of the measured value."""
    from onoff_cosim.controller.lut import build_lookup_table

    from ..config.lutfile import write_lookup_table

    measure = p.measurement_times[0] if args.measure is None else args.measure
    if measure not in p.measurement_times:
        raise UserError(
            f"lut --measure {measure}: {scenario.name}'s plan measures at {list(p.measurement_times)}; "
            "a table for another step would not fit it (give --measure with the plan's step)"
        )
    update = args.update if args.update is not None else (p.updates.times or (measure,))[-1]
    lut = build_lookup_table(scenario.model, p.open_loop.bits, measure, update, samples=args.samples, seed=args.seed)
    out_json, header = write_lookup_table(lut, args.out)
    cov = lut.coverage()
    out = {
        "scenario": scenario.name,
        "measure_step": measure,
        "update_step": update,
        "stored": int(len(lut.sequences)),
        "possible": int(2**lut.n_bits),
        "intervals": int(len(lut.index)),
        "coverage": cov.tolist(),
        "json": str(out_json),
        "header": str(header),
    }
    render.emit_json(out) if args.json else render.print_lut(out, cov, args.samples)
    return 0


def cmd_export_controller(args) -> int:
    """The planned controller as C99 and as a controller FMU (issue 21)."""
    from ..config.lutfile import read_lookup_table
    from ..config.planfile import plan_basis, plan_identity
    from ..export.controller import ControllerPlan, c_identifier
    from ..export.package import TargetSpec, check_out_dir, export_controller

    scenario = _scenario(args)
    c_identifier(scenario.name)  # a name the export cannot use is refused before any planning
    target = None
    auto = args.node_budget == "auto" or (args.node_budget is None and bool(args.target))
    if args.target:
        from ..export.target import require_target_tools

        require_target_tools()  # the missing extra named before any planning
        target = TargetSpec(
            args.target, args.clock, scenario.sensing.delay, args.wcet_seeds, args.allow_overrun, auto_budget=auto
        )
    elif args.allow_overrun or args.clock != 80e6 or args.wcet_seeds != 1000 or auto:
        raise UserError(
            "--clock, --wcet-seeds, --allow-overrun and --node-budget auto are options of --target; name the target"
        )
    node_budget = 0 if auto or args.node_budget is None else args.node_budget
    out = Path(args.out)
    check_out_dir(out, force=args.force)
    if args.max_tail > 20:
        raise UserError(f"--max-tail {args.max_tail}: at most 20 (a table of 2^20 entries is already 16 MiB and more)")
    lut = read_lookup_table(args.lut) if args.lut else None
    p = _plan_for(args, scenario, args.measurements)
    if lut is not None:
        p = _with_lut(lut, args.lut, scenario, p)
    plan = ControllerPlan(
        scenario.model,
        p.open_loop.bits,
        tuple(p.measurement_times),
        tuple(p.updates.times),
        lut,
        args.max_tail,
        interim=p.interim,
        aims=p.aims,
        precision=args.precision,
        node_budget=node_budget,
        gate=scenario.sensing.gate,
    )
    about = {"scenario": scenario.name, "scenario_identity": plan_identity(plan_basis(scenario, args.measurements))}
    summary = export_controller(
        out, scenario.name, plan, about=about, fmus=not args.no_fmu, force=args.force, target=target
    )
    render.emit_json(summary) if args.json else render.print_export(summary)
    return 0


def cmd_energy(args) -> int:
    scenario = _scenario(args)
    _check_samples(scenario, "--samples", args.samples)
    if args.max_measurements > scenario.model.N:
        raise UserError(f"--max-measurements {args.max_measurements}: {scenario.name} has {scenario.model.N} steps")
    objective = args.objective or "closed-loop"  # the study compares a = 0..5 for what a run achieves
    given = _energy_plan_file(args, scenario, objective) if args.plan else {}
    line = _study_line(args, f"energy {scenario.name}")
    try:
        res = _energy_study(args, scenario, objective, given, line)
    finally:
        line.close()
    if args.plan:
        res["plan_file"] = {"path": str(args.plan), "measurements": scenario.sensing.measurements}
    render.emit_json({"scenario": scenario.name, **res}) if args.json else render.print_energy(res)
    return 0


def _study_line(args, label: str):
    """The status line of a study's stages (:class:`..notes.StatusLine`: silent for a quick
    one); quiet under ``--json`` and ``--quiet``, as planning is (:func:`_plan_for`)."""
    from ..notes import StatusLine

    return StatusLine(label, enabled=not (getattr(args, "json", False) or getattr(args, "quiet", False)))


def _energy_study(args, scenario, objective: str, given: dict, line) -> dict:
    from ..campaign.studies import energy_tradeoff
    from ..config.plans import cached_planner

    return energy_tradeoff(
        scenario.model,
        weights=tuple(args.weights),
        measurements=range(args.max_measurements + 1),
        samples=args.samples,
        seed=args.seed,
        sensor_J=scenario.sensing.energy_per_sample,
        objective=objective,
        settings=scenario.planning,  # C_act, the actuation and its power
        table_objective=args.objective or scenario.planning.objective,  # eq. (23)'s table: the user's
        planner=cached_planner(scenario, cache=not args.replan),
        given_plans=given,
        progress=line,
    )


def _energy_plan_file(args, scenario, objective: str) -> dict:
    """``{a: plan}``: the ``--plan`` file's plan (checked against the scenario before anything is
    planned) for the energy-vs-error row of the scenario's own number of measurements a."""
    own = scenario.sensing.measurements
    if own > args.max_measurements or own == 0:
        raise UserError(
            f"--plan {args.plan}: its plan has {own} measurements, none of the study's rows with a plan "
            f"(a = 1..{args.max_measurements}); raise --max-measurements"
        )
    p = _plan_for(args, scenario, None, seed=args.seed)
    if p.objective != objective:
        raise UserError(
            f"--plan {args.plan}: the plan is for the {p.objective} objective, the study's rows for {objective}; "
            f"pass --objective {p.objective}"
        )
    return {own: p}


#: identify's options for a bare FMU and their defaults (argparse leaves them unset, so that one
#: given with a scenario, which says them in [plant], is refused rather than ignored).
_BARE_FMU = {"Ts": 1e-4, "levels": (0.0, 20.0), "validation": "error", "interface": "auto"}
_BARE_FMU.update(dict.fromkeys(("step", "command", "state", "initial_state", "param", "input", "measured")))
_BARE_FMU["disturbance"] = None


def _bare(args, name: str):
    """A bare-FMU option of identify as given, else its default."""
    value = getattr(args, name)
    return _BARE_FMU[name] if value is None else value


def _identify_plant(args):
    """The plant to identify and its state scale: a scenario's [plant], or a bare FMU or model folder."""
    from ..sim.fmuplant import map_fmu
    from ..sim.identify import PERIODS as IDENTIFY_PERIODS
    from ..sim.identify import bare_fmu_plant
    from ..sim.isolation import IsolatedPlant

    target = args.target
    if target.endswith(".fmu") or Path(target).is_dir():
        plant = bare_fmu_plant(
            target,
            Ts=_bare(args, "Ts"),
            levels=_bare(args, "levels"),
            step=args.step,
            command=args.command,
            state=tuple(args.state.split(",")) if args.state else None,
            initial_state=tuple(args.initial_state.split(",")) if args.initial_state else None,
            parameters=_assignments("--param", args.param),
            inputs=_assignments("--input", args.input),
            validation=_bare(args, "validation"),
            interface=_bare(args, "interface"),
            measured=tuple(args.measured.split(",")) if args.measured else None,
            disturbance=args.disturbance,
        )
        return plant, Path(target).name, None, None, None, None, None, None
    given = ["--" + name.replace("_", "-") for name in _BARE_FMU if getattr(args, name) not in (None, [])]
    unmodelled = plant_without_model(target, Ts=_bare(args, "Ts"))
    if unmodelled is not None:  # identify is how a [model] is made: [plant] and [plant.map] are enough
        return _unmodelled_plant(args, target, unmodelled, [g for g in given if g not in ("--Ts", "--levels")])
    if given:
        raise UserError(f"identify {target}: {', '.join(given)} are for a bare FMU; a scenario says them in [plant]")
    scenario = load_scenario(target)
    # a fit needs no noise: a map without a disturbance input or x(0) parameters is identified
    mapped = map_fmu(scenario.plant, scenario.model, C_act=scenario.planning.C_act, noise=False)
    # identify fits to the state read back after each start, so an FMU that does not start
    # exactly where it is told can still be identified
    plant = IsolatedPlant(replace(mapped, check_start=False).ending_after(IDENTIFY_PERIODS))
    P0 = scenario.model.P0
    scale = standard_deviations(P0) if P0.any() else None
    design = scenario.model
    w_scale = float(np.sqrt(design.Q[0, 0])) if design.Q.shape == (1, 1) else None
    return plant, scenario.name, scale, design.x0, scenario.plant.model_tolerance, design, design.W, w_scale


def _unmodelled_plant(args, target: str, unmodelled, given: list[str]):
    """identify's plant for a scenario without ``[model]``: its [plant] and [plant.map] at --Ts
    (default 1e-4 s) and the levels of [input] (else --levels, else 0, 20); the operating point,
    the state scale, W and the disturbance's size from [noise] and [task] where they fit the
    mapped state, else identify's defaults."""
    from ..sim.fmuplant import map_fmu
    from ..sim.identify import PERIODS as IDENTIFY_PERIODS
    from ..sim.isolation import IsolatedPlant

    name, spec, data = unmodelled
    if given:
        raise UserError(
            f"identify {target}: {', '.join(given)} are for a bare FMU; a scenario says them in [plant] "
            "(without [model], --Ts and --levels give the sample time and the levels)"
        )
    n = len(spec.map.state)
    given_levels = data.get("input", {}).get("levels")
    levels = _bare(args, "levels") if args.levels is not None or given_levels is None else given_levels

    def fitting(table: str, key: str, shape: tuple):
        try:
            value = np.array(data.get(table, {}).get(key), dtype=float)
        except (TypeError, ValueError):
            return None
        value = value.reshape(shape) if value.size == int(np.prod(shape)) else None
        return value if value is not None and np.all(np.isfinite(value)) else None

    try:
        levels = tuple(float(v) for v in levels)
    except (TypeError, ValueError):
        raise UserError(f"{target}: [input] levels: must be two numbers (OFF, ON), got {levels!r}") from None
    mapped = map_fmu(spec, None, Ts=_bare(args, "Ts"), levels=levels, notes=True, noise=False)
    plant = IsolatedPlant(replace(mapped, check_start=False).ending_after(IDENTIFY_PERIODS))
    P0, x0, Q = fitting("noise", "P0", (n, n)), fitting("noise", "x0", (n,)), fitting("noise", "Q", (1, 1))
    scale = np.sqrt(np.clip(np.diag(P0), 0.0, None)) if P0 is not None and P0.any() else None
    W = fitting("task", "W", (n, n))
    w_scale = float(np.sqrt(Q[0, 0])) if Q is not None and Q[0, 0] > 0 else None
    return plant, name, scale, x0, spec.model_tolerance, None, W, w_scale


def _assignments(flag: str, items: list[str]) -> dict:
    """``NAME=VALUE`` arguments as a dict (a number, or true/false)."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        words = {"true": True, "false": False}
        try:
            value = words[text.strip().lower()] if text.strip().lower() in words else float(text)
        except ValueError:
            value = None
        if not sep or not name.strip() or value is None or not math.isfinite(value):
            raise UserError(f"{flag} {item!r}: needs NAME=VALUE with a finite number (or true/false)")
        out[name.strip()] = value
    return out


def _around(text: str | None, default, n: int):
    """``--around x1,x2,...``: the operating point identify excites the plant about."""
    if text is None:
        return default
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise UserError(f"--around: needs {n} comma-separated numbers (one per state), got {text!r}") from None
    if len(values) != n or not all(map(math.isfinite, values)):
        raise UserError(f"--around: needs {n} finite numbers (one per state), got {text!r}")
    return values


def cmd_identify(args) -> int:
    from ..sim.identify import identify

    plant, name, scale, x0, tolerance, design, W, w_scale = _identify_plant(args)
    limit = args.max_fit_error or tolerance or PlantSpec.model_tolerance
    try:
        around = _around(args.around, x0, len(plant.spec.map.state))
        if args.around is not None and not plant.spec.map.initial_state:
            warn(
                f"identify {name}: --around without [plant.map] initial_state cannot move the plant to "
                "the operating point: the runs start where the FMU starts, and the fit is only taken about it"
            )
        result = identify(plant, seed=args.seed, state_scale=scale, around=around, W=W, w_scale=w_scale)
        refused = None if design is None else _probe_identified(plant, design, result)
    except FMUStepError as exc:  # the plant failed (exit 3), not the user's input
        raise RunFailed(f"{name} failed while it was identified: {exc}") from None
    finally:
        plant.close()
    point = ", ".join(f"{v:g}" for v in result.around)
    if result.fit_error > limit:
        by_scenario = tolerance and not args.max_fit_error
        given = f"[plant] model_tolerance = {limit:g}" if by_scenario else f"--max-fit-error {limit:g}"
        message = (
            f"identify {name}: the best affine (A, B, offset) still leaves a relative error of "
            f"{result.fit_error:.3g} (more than {given}), so run would refuse it too. The plant is not "
            f"x+ = A x + B u + d in the mapped state ({', '.join(plant.spec.map.state)}) around ({point}): "
            "map every state that matters, try another Ts, another operating point (--around) or the other "
            "inputs held ([plant.inputs], --input), or look for saturation"
        )
        if not args.accept_poor_fit:
            raise UserError(message + "; --accept-poor-fit prints it anyway")
        warn(message.split(". The plant", 1)[0] + " (--accept-poor-fit)")
    if refused is not None:
        message = f"identify {name}: run would refuse the identified model: {refused}"
        if not args.accept_poor_fit:
            raise UserError(message + "; --accept-poor-fit prints it anyway")
        warn(message + " (--accept-poor-fit)")
    out = {**result.to_json(), "source": name, "state": list(plant.spec.map.state)}
    if args.toml:
        print(render.model_toml(result, out, name, plant.spec.map))
    else:
        render.emit_json(out) if args.json else render.print_identification(result, out, name)
    return 0


def _probe_identified(plant, design, result) -> str | None:
    """Run's probe (:func:`..sim.fmuplant.check_design_model`) on the identified model in the
    scenario's place: why run would refuse it, or None. identify and run then agree."""
    from ..sim.fmuplant import check_design_model
    from ..sim.plant import PlantError

    try:
        fitted = {"A": result.A, "B": result.B, "offset": result.offset}
        if result.Bw is not None:
            fitted["Bw"] = result.Bw
        same = result.C is not None and result.C.shape == design.C.shape
        if same:  # the fitted y = C x + d_y, probed too: run reads the sensor against it
            fitted.update(C=result.C, output_offset=result.output_offset)
        check_design_model(plant, design.with_(**fitted), measured=same)
    except PlantError as exc:
        return str(exc).split(". Identify the model", 1)[0]
    return None


def cmd_inspect(args) -> int:
    """A recording's entities and summary on the terminal, without the viewer."""
    from ..record.run import recording_contents

    path = Path(args.rrd)
    if not path.is_file():
        raise UserError(f"{path}: no such recording file")
    try:
        contents = recording_contents(path)
    except Exception as exc:  # Rerun's reader raises its own errors for a file it cannot read
        why = render.terminal_safe(str(exc))
        raise UserError(f"{path}: not a Rerun recording this version can read ({why})") from None
    if args.json:  # JSON escapes every control character (and all of non-ASCII) itself
        render.emit_json({"rrd": str(path), **contents})
        return 0
    if contents["summary"]:  # the file's text: its own newlines and tabs kept, escapes shown
        print(render.terminal_safe(contents["summary"].rstrip(), keep="\n\t") + "\n")
    names = {entity: render.terminal_safe(entity) for entity in contents["entities"]}
    width = max((len(e) for e in names.values()), default=0)
    for entity, n in contents["entities"].items():
        rows = f"{n['rows']} rows" + (f" (+{n['static']} static)" if n["static"] else "")
        print(f"{names[entity]:<{width}}  {rows}")
    return 0
