"""The ``onoff-cosim`` command line: build-fmu, schedule, run, identify (and the studies)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from controller.model import ModelError
from orchestrator.errors import UserError
from orchestrator.scenario import BUILTIN_SCENARIOS, PlantMap, PlantSpec, ScenarioError, load_scenario
from plant_fmu import FMUBuildError, FMUError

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
    from plant_fmu import build_fmu, builtin_source_dir, inspect_fmu, is_fmu_source_dir

    source = Path(args.source) if args.source else None
    if source is None:
        source = builtin_source_dir(args.model)
    elif not is_fmu_source_dir(source):
        raise UserError(f"{source}: not an FMU source folder (needs config.h, model.c, modelDescription.xml, "
                        "buildDescription.xml)")
    out = Path(args.out) if args.out else Path.cwd() / f"{source.name}.fmu"
    info(f"building {source.name} from {source} ...")
    path = build_fmu(source, out)
    fmu = inspect_fmu(path)
    if args.json:
        emit_json({"fmu": str(path), "model_name": fmu.model_name, "fmi_version": fmu.fmi_version,
                   "sha256": fmu.sha256, "validation_problems": []})
    else:
        print(f"built {path} (FMI {fmu.fmi_version}, {fmu.model_name}); fmpy validation: no problems")
    return 0


# -- schedule ----------------------------------------------------------------------------------------


def _plan_for(scenario, measurements=None, seed: int = 0):
    from controller.planning import plan

    a = scenario.measurements if measurements is None else measurements
    kwargs = scenario.plan_kwargs()
    if measurements is not None and scenario.measurement_times is not None and len(scenario.measurement_times) != a:
        kwargs["measurement_times"] = None
    try:
        return plan(scenario.model, a, seed=seed, **kwargs)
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
    shifted = f"  (searched best {tuple(m['searched_times'])}, moved {m['shifted_by']} earlier)" if m["shifted_by"] else ""
    print(f"  times           {tuple(m['times'])}{shifted}")
    print(f"  reduced cost    {m['reduced_cost']:.2f}")
    print(f"Step 3  updates ({u['policy']} policy, delay {u['delay']})")
    print(f"  times           {tuple(u['times'])}")
    print(f"  tail residual   {out['tail_residual']:.3g} +- {out['tail_residual_stderr']:.2g}"
          f"  (negligible below {u['threshold']:.3g})")
    print(f"  verdict         {u['message']}")
    return 0


# -- run ---------------------------------------------------------------------------------------------


def cmd_run(args) -> int:
    from orchestrator.cosim import CoSimulation
    from orchestrator.recording import check_writable, write_recording, write_timeseries

    scenario = load_scenario(args.scenario)
    rrd = Path(args.rrd) if args.rrd else Path("runs") / f"{scenario.name}-{args.seed}.rrd"
    if rrd.suffix != ".rrd":
        raise UserError(f"--rrd {rrd}: a Rerun recording file must end in .rrd")
    check_writable(rrd)
    p = _plan_for(scenario)  # the offline plan does not depend on the run's seed
    lut = None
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
        print(f"updates           {tuple(result.update_times)}"
              + ("" if result.tail_proven else "  (a tail was NOT proven optimal)"))
        print(f"switches          {result.switches}")
        print(f"energy            sensor {result.sensor_J * 1e9:.0f} nJ, actuator {result.actuator_J * 1e9:.0f} nJ")
        print(f"recording         {rrd}  (open with: rerun {rrd})")
        print(f"time series       {table}")
    if result.error:
        info(f"onoff-cosim: error: the plant failed at step {result.error_step}"
             + (f" (t = {result.error_time:.6g} s)" if result.error_time is not None else "")
             + f": {result.error}\nwhat ran until then is in {rrd}")
        return EXIT_RUN_FAILED
    return 0


# -- identify ----------------------------------------------------------------------------------------


def cmd_identify(args) -> int:
    from orchestrator.identify import identify
    from orchestrator.plant import FMUPlant

    target = args.target
    if target.endswith(".fmu") or Path(target).is_dir():
        state = tuple(args.state.split(",")) if args.state else PlantMap().state
        initial = tuple(args.initial_state.split(",")) if args.initial_state else None
        spec = PlantSpec(fmu=str(Path(target).resolve()), step=args.step or args.Ts / 10,
                         map=PlantMap(command=args.command, command_levels=None, disturbance=None,
                                      measured=state[:1], state=state, initial_state=initial))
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
    p.add_argument("--plant", choices=("fmu", "discrete"), default="fmu",
                   help="the scenario's FMU (default) or the controller's own discrete model")
    p.add_argument("--solver", choices=("exact", "bonmin", "cplex"), default="exact", help="tail solver")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_run)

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
