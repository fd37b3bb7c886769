"""The ``onoff-cosim`` command line: build-fmu, schedule, run, identify (and the studies)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from onoff_cosim.controller.model import ModelError
from .errors import UserError
from .scenario import BUILTIN_SCENARIOS, PlantMap, PlantSpec, ScenarioError, load_scenario
from onoff_cosim.plant_fmu import FMUBuildError, FMUError

__all__ = ["main"]

EXIT_USER_ERROR = 2
EXIT_RUN_FAILED = 3


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot serialise {type(obj).__name__}")


def _clean(obj):
    """Replace NaN and infinity by None, so the output is strict JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def emit_json(obj: dict) -> None:
    """Print exactly one JSON object on stdout."""
    sys.stdout.write(json.dumps(_clean(json.loads(json.dumps(obj, default=_json_default))), allow_nan=False) + "\n")
    sys.stdout.flush()


def info(message: str) -> None:
    """Progress and logs go to stderr, so that stdout holds only results."""
    print(message, file=sys.stderr, flush=True)


# -- build-fmu ---------------------------------------------------------------------------------------


def cmd_build_fmu(args) -> int:
    from onoff_cosim.plant_fmu import build_fmu, builtin_source_dir, inspect_fmu, is_fmu_source_dir

    source = Path(args.source) if args.source else None
    if source is None:
        source = builtin_source_dir(args.model)
    elif not is_fmu_source_dir(source):
        raise UserError(
            f"{source}: not an FMU source folder (needs config.h, model.c, modelDescription.xml, buildDescription.xml)"
        )
    out = Path(args.out) if args.out else Path.cwd() / f"{source.name}.fmu"
    info(f"building {source.name} from {source} ...")
    path = build_fmu(source, out, fmi_version=args.fmi)
    fmu = inspect_fmu(path)
    if args.json:
        emit_json(
            {
                "fmu": str(path),
                "model_name": fmu.model_name,
                "fmi_version": fmu.fmi_version,
                "sha256": fmu.sha256,
                "validation_problems": [],
            }
        )
    else:
        print(f"built {path} (FMI {fmu.fmi_version}, {fmu.model_name}); fmpy validation: no problems")
    return 0


# -- schedule ----------------------------------------------------------------------------------------


def _plan_for(scenario, measurements=None, seed: int = 0):
    """The scenario's plan, with a model error reported as the user's (file named)."""
    from .montecarlo import scenario_plan

    try:
        return scenario_plan(scenario, measurements, seed=seed)
    except ModelError as exc:
        raise UserError(f"{scenario.source}: {exc}") from None


def schedule_json(scenario, p) -> dict:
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
        },
        "measurements": {
            "times": list(p.measurement_times),
            "reduced_cost": p.reduced_cost,
            "searched_times": list(p.schedule.times),
            "shifted_by": p.shifted_by,
            "search": p.schedule.method,
        },
        "updates": {
            "times": list(p.updates.times),
            "policy": p.policy,
            "delay": p.delay,
            "assumption_holds": p.updates.assumption_holds,
            "threshold": p.updates.threshold,
            "message": p.updates.message,
        },
        "tail_residual": p.updates.residual,
        "tail_residual_stderr": p.updates.residual_stderr,
        "ip_solved": p.updates.ip_solved,
    }


def cmd_schedule(args) -> int:
    scenario = load_scenario(args.scenario)
    p = _plan_for(scenario, args.measurements, seed=args.seed)
    out = schedule_json(scenario, p)
    if args.json:
        emit_json(out)
        return 0
    ol, m, u = out["open_loop"], out["measurements"], out["updates"]
    print(f"scenario          {scenario.name}  ({scenario.description})")
    print(f"horizon           N = {scenario.model.N} steps of {scenario.model.Ts:g} s")
    print("Step 1  open loop (eq. 17" + (", 23)" if p.open_loop.energy_weight else ")"))
    print(f"  sequence        {''.join(map(str, ol['sequence']))}")
    print(f"  nominal cost    {ol['nominal_cost']:.4g}")
    print(f"  expected cost   {ol['expected_cost']:.2f}  (no measurement)")
    print(f"  switches        {ol['switches']} OFF-to-ON ({ol['transitions']} transitions)")
    print("Step 2  measurement times (eq. 18)")
    shifted = (
        f"  (searched best {tuple(m['searched_times'])}, moved {m['shifted_by']} earlier)" if m["shifted_by"] else ""
    )
    print(f"  times           {tuple(m['times'])}{shifted}")
    print(f"  reduced cost    {m['reduced_cost']:.2f}")
    print(f"Step 3  updates ({u['policy']} policy, delay {u['delay']})")
    print(f"  times           {tuple(u['times'])}")
    print(
        f"  tail residual   {out['tail_residual']:.3g} +- {out['tail_residual_stderr']:.2g}"
        f"  (negligible below {u['threshold']:.3g})"
    )
    print(f"  verdict         {u['message']}")
    return 0


# -- run ---------------------------------------------------------------------------------------------


def cmd_run(args) -> int:
    from .cosim import CoSimulation
    from .recording import check_writable, write_recording, write_timeseries

    scenario = load_scenario(args.scenario)
    rrd = Path(args.rrd) if args.rrd else Path("runs") / f"{scenario.name}-{args.seed}.rrd"
    if rrd.suffix != ".rrd":
        raise UserError(f"--rrd {rrd}: a Rerun recording file must end in .rrd")
    check_writable(rrd)
    p = _plan_for(scenario)  # the offline plan does not depend on the run's seed
    lut = None
    if args.lut:
        lut, p = _with_lut(args.lut, scenario, p)
    info(f"running {scenario.name} on the {args.plant} plant (seed {args.seed}, {args.solver} tails) ...")
    with CoSimulation(scenario, p, plant=args.plant, solver=args.solver, lut=lut) as cosim:
        result = cosim.run(args.seed)
        identity = cosim.plant.identity
    write_recording(rrd, scenario, result, fmu_identity=identity)
    table = write_timeseries(rrd.with_suffix(".parquet"), scenario, result)
    out = result.summary()
    out["rrd"] = str(rrd)
    out["timeseries"] = str(table)
    out["plant_fmu"] = identity
    if args.json:
        emit_json(out)
    else:
        names = scenario.plant.map.state
        if result.final_state is not None:
            err = result.final_state - scenario.model.xd
            fs = ", ".join(f"{n} = {v:.5g}" for n, v in zip(names, result.final_state, strict=True))
            es = ", ".join(f"{n} {v:+.4g}" for n, v in zip(names, err, strict=True))
            print(f"final state       {fs}")
            print(f"final error       {es}")
            print(f"cost              {result.cost:.4g}  (||x(N) - xd||^2_W; reduced objective {p.reduced_cost:.1f})")
        print(f"measurements      {tuple(result.measurement_times)}")
        print(
            f"updates           {tuple(result.update_times)}"
            + ("" if result.tail_proven else "  (a tail was NOT proven optimal)")
        )
        print(f"switches          {result.switches}")
        print(f"energy            sensor {result.sensor_J * 1e9:.0f} nJ, actuator {result.actuator_J * 1e9:.0f} nJ")
        print(f"recording         {rrd}  (open with: rerun {rrd})")
        print(f"time series       {table}")
    if result.error:
        info(
            f"onoff-cosim: error: the plant failed at step {result.error_step}"
            + (f" (t = {result.error_time:.6g} s)" if result.error_time is not None else "")
            + f": {result.error}\nwhat ran until then is in {rrd}"
        )
        return EXIT_RUN_FAILED
    return 0


def _with_lut(path: str, scenario, p):
    """Load a lookup table and make the plan's single update the table's."""
    from dataclasses import replace

    from onoff_cosim.controller.lut import LookupTable

    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UserError(f"--lut {path}: cannot read the file ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"--lut {path}: not JSON ({exc})") from None
    try:
        lut = LookupTable.from_json(data)
    except ModelError as exc:
        raise UserError(f"--lut {path}: {exc}") from None
    if lut.measure_step not in p.measurement_times:
        raise UserError(
            f"--lut {path}: the table is for a measurement at step {lut.measure_step}, but "
            f"{scenario.name} measures at {list(p.measurement_times)}"
        )
    if lut.update_step >= scenario.model.N or lut.update_step < max(p.measurement_times):
        raise UserError(f"--lut {path}: its update at step {lut.update_step} does not fit the plan")
    return lut, replace(p, updates=replace(p.updates, times=(lut.update_step,)))


# -- studies -----------------------------------------------------------------------------------------


def cmd_montecarlo(args) -> int:
    from .montecarlo import run_campaign

    load_scenario(args.scenario)  # validate before starting workers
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
    )
    out = camp.summary()
    if args.json:
        emit_json(out)
    else:
        print(
            f"scenario          {out['scenario']} on the {out['plant']} plant, {out['samples']} samples "
            f"(seed {out['seed']})"
        )
        print(f"closed loop       {out['mean_cost']:.1f} +- {out['stderr']:.1f}  (mean cost, standard error)")
        print(f"open loop         {out['open_loop_mean_cost']:.1f} +- {out['open_loop_stderr']:.1f}  (same draws)")
        print(f"reduced objective {out['reduced_cost']:.1f}")
        print(f"tail residual     {out['tail_residual_mean']:.2f}  (mean, at the final update)")
        print(f"integer programs  {out['ip_solved']}")
        print(f"wall time         {out['wall_s']:.1f} s")
        print(f"results           {out['results']}")
    return 0


def cmd_bruteforce(args) -> int:
    from .studies import bruteforce

    scenario = load_scenario(args.scenario)
    a = args.measurements if args.measurements is not None else scenario.measurements
    if a < 1:
        raise UserError("bruteforce needs at least one measurement")
    res = bruteforce(
        scenario.model, a, samples=args.samples, seed=args.seed, multiple=scenario.update_policy != "single" and a > 1
    )
    out = {"scenario": scenario.name, "measurements": a, "plant": "discrete", **res.to_json()}
    if not args.grid:
        out.pop("grid")
    if args.json:
        emit_json(out)
    else:
        b = out["best"]
        print(f"{scenario.name}: {len(res.grid)} (measurement, update) combinations x {args.samples} samples")
        print(
            f"best              measure {tuple(b['times_measure'])}, update {tuple(b['times_update'])}: "
            f"{b['mean_cost']:.1f} +- {b['stderr']:.1f}"
        )
        print(f"integer programs  {res.ip_solved}  ({res.wall_s:.1f} s)")
    return 0


def cmd_reproduce(args) -> int:
    from .report import reproduce

    res = reproduce(
        args.out,
        samples=args.samples,
        seed=args.seed,
        workers=args.workers,
        plant=args.plant,
        fresh_samples=args.fresh_samples,
        progress=not args.quiet,
        log=info,
    )
    out = {
        "out": str(Path(args.out) / "report.md"),
        "table1": res["table1"],
        "beyond": res["beyond"],
        "wall_s": res["wall_s"],
    }
    if args.json:
        emit_json(out)
    else:
        print(f"report            {out['out']}")
        for row, r in res["table1"].items():
            print(f"{row:<12} reduced {r['reduced']:8.1f}   Monte Carlo {r['monte_carlo']:8.1f} +- {r['stderr']:.1f}")
        for row, b in res["beyond"].items():
            print(
                f"{row}: measure {tuple(b['times_measure'])}, update {tuple(b['times_update'])}: "
                f"{b['ours']:.1f} +- {b['stderr']:.1f} (paper {b['paper']})"
            )
    return 0


def cmd_lut(args) -> int:
    from onoff_cosim.controller.lut import build_lookup_table

    scenario = load_scenario(args.scenario)
    p = _plan_for(scenario)
    lut = build_lookup_table(
        scenario.model, p.open_loop.bits, args.measure, args.update, samples=args.samples, seed=args.seed
    )
    out_json = Path(args.out)
    from .recording import check_writable

    check_writable(out_json)
    tmp = out_json.with_name(f".{out_json.name}.partial")
    tmp.write_text(json.dumps(lut.to_json(), indent=1))
    tmp.replace(out_json)
    header = out_json.with_suffix(".h")
    header.write_text(lut.to_c_header())
    cov = lut.coverage()
    out = {
        "scenario": scenario.name,
        "measure_step": args.measure,
        "update_step": args.update,
        "stored": int(len(lut.sequences)),
        "possible": int(2**lut.n_bits),
        "intervals": int(len(lut.index)),
        "coverage": cov.tolist(),
        "json": str(out_json),
        "header": str(header),
    }
    if args.json:
        emit_json(out)
    else:
        print(
            f"{out['stored']} of {out['possible']} sequences cover the {args.samples} Monte Carlo measurements "
            f"({out['intervals']} intervals of the measured value)"
        )
        for k in (1, 2, 4, 8, 16):
            if k <= len(cov):
                print(f"  {k:>2} stored: optimal update available with probability {cov[k - 1]:.3f}")
        print(f"table             {out_json}  (C header {header})")
    return 0


def cmd_energy(args) -> int:
    from .studies import energy_tradeoff

    scenario = load_scenario(args.scenario)
    weights = tuple(float(w) for w in args.weights.split(","))
    res = energy_tradeoff(
        scenario.model,
        weights=weights,
        measurements=range(args.max_measurements + 1),
        samples=args.samples,
        seed=args.seed,
        C_act=scenario.C_act,
        sensor_J=scenario.sensor_energy_J,
    )
    if args.json:
        emit_json({"scenario": scenario.name, **res})
    else:
        print("energy-aware open loop (eq. 23), one measurement:")
        print("  weight    switches  nominal    mean cost        closed-loop switches")
        for r in res["open_loop_energy"]:
            print(
                f"  {r['energy_weight']:8.0e}  {r['open_loop_switches']:>8}  {r['nominal_cost']:8.3g}  "
                f"{r['mean_cost']:8.1f} +- {r['stderr']:5.1f}  {r['mean_switches']:6.2f}"
            )
        print("energy of a motion against error:")
        print("  a  total nJ  mean cost")
        for r in res["sensing_energy"]:
            mark = "  (Pareto)" if r["pareto_optimal"] else ""
            print(f"  {r['measurements']}  {r['total_J'] * 1e9:8.0f}  {r['mean_cost']:8.1f} +- {r['stderr']:.1f}{mark}")
    return 0


# -- identify ----------------------------------------------------------------------------------------


def cmd_identify(args) -> int:
    from .identify import identify
    from .plant import FMUPlant

    target = args.target
    if target.endswith(".fmu") or Path(target).is_dir():
        state = tuple(args.state.split(",")) if args.state else PlantMap().state
        initial = tuple(args.initial_state.split(",")) if args.initial_state else None
        spec = PlantSpec(
            fmu=str(Path(target).resolve()),
            step=args.step or args.Ts / 10,
            map=PlantMap(
                command=args.command,
                command_levels=None,
                disturbance=None,
                measured=state[:1],
                state=state,
                initial_state=initial,
            ),
        )
        levels = tuple(float(v) for v in args.levels.split(","))
        plant = FMUPlant(spec, None, levels=levels)
        Ts, name = args.Ts, Path(target).name
        scale = None
    else:
        scenario = load_scenario(target)
        plant = FMUPlant(scenario.plant, scenario.model, C_act=scenario.C_act)
        Ts, name = scenario.model.Ts, scenario.name
        scale = np.sqrt(np.clip(np.diag(scenario.model.P0), 0, None)) if scenario.model.P0.any() else None
    try:
        result = identify(plant, Ts, seed=args.seed, state_scale=scale)
    finally:
        plant.close()
    out = result.to_json()
    out["source"] = name
    out["state"] = list(plant.spec.map.state)
    if args.json:
        emit_json(out)
    else:
        print(f"identified from {name} at Ts = {Ts:g} s ({result.samples} samples, states {', '.join(out['state'])})")
        print("A =\n" + np.array2string(result.A, precision=6))
        print("B =\n" + np.array2string(result.B, precision=6))
        print(f"fit error (relative) = {result.fit_error:.3g}")
    return 0


# -- parser ------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="onoff-cosim",
        description="Sparse-sensing ON-OFF control of capacitive actuators (Edamana & Oldham), planned "
        "offline and co-simulated against a plant FMU with Rerun recordings.",
        epilog=f"Built-in scenarios: {', '.join(BUILTIN_SCENARIOS)}; anything else by path to a .toml file.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("build-fmu", help="build the plant FMU from its C sources")
    p.add_argument("--out", help="where to write the .fmu (default ./<Model>.fmu)")
    p.add_argument("--model", default="PiezoLeg", help="built-in model (default PiezoLeg)")
    p.add_argument("--source", help="build a model source folder instead of a built-in model")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_build_fmu)

    p = sub.add_parser("schedule", help="plan: open-loop sequence, measurement and update times")
    p.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    p.add_argument("--measurements", "-a", type=int, help="number of measurements (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the verification Monte Carlo (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_schedule)

    p = sub.add_parser("run", help="one closed-loop co-simulation, recorded to a Rerun .rrd file")
    p.add_argument("scenario", nargs="?", default="paper-smsu", help="scenario (default paper-smsu)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    p.add_argument("--rrd", help="recording path (default runs/<scenario>-<seed>.rrd)")
    p.add_argument(
        "--plant",
        choices=("fmu", "discrete"),
        default="fmu",
        help="the scenario's FMU (default) or the controller's own discrete model",
    )
    p.add_argument("--solver", choices=("exact", "bonmin", "cplex"), default="exact", help="tail solver")
    p.add_argument("--lut", help="use a stored lookup table (from `onoff-cosim lut`) instead of online solves")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("montecarlo", help="a Monte Carlo campaign of closed-loop runs")
    p.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    p.add_argument("--samples", type=int, default=1000, help="number of runs (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed; sample i uses [seed, i] (default 0)")
    p.add_argument("--plant", choices=("fmu", "discrete"), default="fmu", help="plant (default fmu)")
    p.add_argument("--solver", choices=("exact", "bonmin", "cplex"), default="exact", help="tail solver")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--dask", metavar="ADDRESS", help="send the work to a dask.distributed scheduler")
    p.add_argument("--out", help="results folder (default runs/mc-<scenario>-<plant>-<seed>)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted campaign in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_montecarlo)

    p = sub.add_parser("bruteforce", help="complete enumeration of measurement and update times (Fig. 6)")
    p.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    p.add_argument("--samples", type=int, default=1000, help="common draws (default 1000)")
    p.add_argument("--measurements", "-a", type=int, help="number of measurements (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--grid", action="store_true", help="include every combination's mean in the JSON")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bruteforce)

    p = sub.add_parser("reproduce", help="Table I, Figures 3-11 and the studies beyond the paper")
    p.add_argument("--out", required=True, help="output folder (report.md, table1.json, figures)")
    p.add_argument("--samples", type=int, default=1000, help="Monte Carlo samples per case (default 1000)")
    p.add_argument(
        "--fresh-samples",
        type=int,
        default=16000,
        help="fresh samples validating the chosen nominal sequences (default 4000)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--plant", choices=("fmu", "discrete"), default="fmu", help="plant of the Monte Carlo column")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("lut", help="the lookup table of stored update sequences (Section V-B4, Fig. 11)")
    p.add_argument("scenario", nargs="?", default="paper-smsu", help="scenario (default paper-smsu)")
    p.add_argument("--measure", type=int, default=16, help="measurement step (default 16)")
    p.add_argument("--update", type=int, default=19, help="update step (default 19)")
    p.add_argument("--samples", type=int, default=1000, help="Monte Carlo measurements (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--out", default="lut.json", help="table file; a C header is written beside it (.h)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_lut)

    p = sub.add_parser("energy", help="energy-aware planning (eq. 23) and energy against error")
    p.add_argument("scenario", nargs="?", default="paper-smsu", help="scenario (default paper-smsu)")
    p.add_argument("--weights", default="0,1e5,1e6,3e6,1e7,1e8", help="energy weights in cost per joule")
    p.add_argument("--max-measurements", type=int, default=5, help="largest number of measurements (default 5)")
    p.add_argument("--samples", type=int, default=2000, help="Monte Carlo samples (default 2000)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_energy)

    p = sub.add_parser("identify", help="identify the discrete (A, B) at Ts from an FMU's responses")
    p.add_argument("target", metavar="SCENARIO_OR_FMU", help="a scenario (its [plant]) or a .fmu file")
    p.add_argument("--Ts", type=float, default=1e-4, help="sample time for a bare FMU (default 1e-4 s)")
    p.add_argument("--step", type=float, help="communication step for a bare FMU (default Ts/10)")
    p.add_argument("--command", default="u", help="command input of a bare FMU (default u)")
    p.add_argument("--levels", default="0,20", help="OFF,ON input levels in volts for a bare FMU (default 0,20)")
    p.add_argument("--state", help="comma-separated state outputs of a bare FMU (default theta,omega)")
    p.add_argument("--initial-state", help="comma-separated initial-state parameters of a bare FMU")
    p.add_argument("--seed", type=int, default=0, help="seed of the excitation (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_identify)

    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USER_ERROR
    try:
        return args.func(args)
    except (UserError, ScenarioError, ModelError, FMUError, FMUBuildError) as exc:
        print(f"onoff-cosim: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("onoff-cosim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
