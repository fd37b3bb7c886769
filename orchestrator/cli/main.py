"""The ``onoff-cosim`` command line: the parser and ``main``; the commands are in :mod:`.commands`.

The parser is built from light modules only: a command's module (:mod:`.commands`, and through
it numba, CasADi and FMPy) is imported when the command runs, so ``--help`` and a usage error
load none of them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys

from onoff_cosim.controller.choices import OBJECTIVES
from onoff_cosim.models import BUILTIN_SCENARIOS
from onoff_cosim.plant_fmu.build import DEFAULT_MODEL, builtin_models

from ..errors import ControllerFailed, RunFailed, UserError
from ..notes import error, info, set_verbose
from .exiting import EXIT_RUN_FAILED, EXIT_USER_ERROR, exit_with, the_command

__all__ = ["build_parser", "main"]

SCENARIO_HELP = "built-in scenario name or path to a .toml file"


def _node_budget(text: str) -> int | str:
    """An argparse type: ``auto`` or a whole number >= 0 (``--node-budget``)."""
    if text.strip().lower() == "auto":
        return "auto"
    return _whole(0)(text)


def _whole(minimum: int):
    """An argparse type: a whole number at least ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is less than {minimum}")
        return value

    parse.__name__ = "whole number"
    return parse


def _positive_float(text: str) -> float:
    """An argparse type: a finite number above zero."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number above 0")
    return value


def _numbers(count: int | None = None):
    """An argparse type: comma-separated finite numbers (``count`` of them, if given)."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
        if not all(abs(v) < float("inf") for v in values):
            raise argparse.ArgumentTypeError(f"{text!r}: every number must be finite")
        if count is not None and len(values) != count:
            raise argparse.ArgumentTypeError(f"{text!r}: needs {count} numbers, got {len(values)}")
        return values

    parse.__name__ = "list of numbers"
    return parse


SEED = _whole(0)


def _command(name: str):
    """``commands.<name>``, imported when the command runs, not when the parser is built."""

    def run(args) -> int:
        from . import commands

        return getattr(commands, name)(args)

    run.__name__ = name
    return run


def _parents() -> dict[str, argparse.ArgumentParser]:
    """Options shared by several commands, each defined once."""

    def parent(*specs):
        p = argparse.ArgumentParser(add_help=False)
        for flags, kwargs in specs:
            p.add_argument(*flags, **kwargs)
        return p

    return {
        "json": parent((("--json",), dict(action="store_true", help="print one JSON object on stdout"))),
        "seed": parent((("--seed",), dict(type=SEED, default=0, help="seed of every random draw (default 0)"))),
        "plant": parent(
            (
                ("--plant",),
                dict(
                    choices=("fmu", "discrete"),
                    default="fmu",
                    help="the scenario's FMU (default) or the controller's own discrete model",
                ),
            )
        ),
        "solver": parent(
            (("--solver",), dict(choices=("exact", "bonmin", "cplex"), default="exact", help="tail solver"))
        ),
        "samples": parent(
            (("--samples",), dict(type=_whole(1), default=1000, help="Monte Carlo samples (default 1000)"))
        ),
        "workers": parent((("--workers",), dict(type=_whole(1), default=1, help="local worker processes (default 1)"))),
        "quiet": parent((("--quiet",), dict(action="store_true", help="no progress bar"))),
        "measurements": parent(
            (("--measurements", "-a"), dict(type=_whole(0), help="number of measurements (default: the scenario's)"))
        ),
        "viewer": _viewer_parent(),
        "plan": parent(
            (
                ("--plan",),
                dict(
                    metavar="FILE",
                    help="use this plan (written by `schedule --out`) instead of planning; refused if it was "
                    "made for another scenario, number of measurements or code",
                ),
            ),
            (
                ("--replan",),
                dict(action="store_true", help="plan again even if the plan cache holds this scenario's plan"),
            ),
        ),
        "objective": parent(
            (
                ("--objective",),
                dict(
                    choices=OBJECTIVES,
                    help="what Step 2 minimises: the paper's reduced objective or the predicted closed-loop "
                    "cost (default: the scenario's [planning] objective; the paper-* scenarios pin paper)",
                ),
            )
        ),
    }


def _viewer_parent() -> argparse.ArgumentParser:
    from ..record.run import add_viewer_args

    p = argparse.ArgumentParser(add_help=False)
    add_viewer_args(p)
    return p


def _add_build_fmu(sub, P) -> None:
    p = sub.add_parser("build-fmu", parents=[P["json"]], help="build the plant FMU from its C sources")
    p.add_argument("--out", help="where to write the .fmu (default ./<Model>.fmu)")
    p.add_argument(
        "--model",
        default=DEFAULT_MODEL,
        help=f"built-in model: {', '.join(builtin_models())} (default {DEFAULT_MODEL})",
    )
    p.add_argument("--source", help="build a model source folder instead of a built-in model")
    p.add_argument("--fmi", type=int, choices=(1, 2, 3), default=2, help="FMI version (default 2)")
    p.set_defaults(func=_command("cmd_build_fmu"))


def _add_schedule(sub, P) -> None:
    parents = [P["measurements"], P["json"], P["objective"]]
    p = sub.add_parser("schedule", parents=parents, help="plan: open-loop sequence, measurement and update times")
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--out", metavar="FILE", help="also write the plan to FILE, for --plan on the other commands")
    p.add_argument("--replan", action="store_true", help="plan again even if the plan cache holds this plan")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the verification Monte Carlo (default 0)")
    p.set_defaults(func=_command("cmd_schedule"))


def _add_run(sub, P) -> None:
    parents = [P["seed"], P["plant"], P["solver"], P["json"], P["viewer"], P["objective"], P["plan"]]
    p = sub.add_parser("run", parents=parents, help="one closed-loop co-simulation, recorded to a Rerun .rrd file")
    p.add_argument("scenario", nargs="?", default="paper-smsu", help="scenario (default paper-smsu)")
    p.add_argument("--rrd", help="recording path (default runs/<scenario>-<seed>.rrd)")
    p.add_argument("--lut", help="use a stored lookup table (from `onoff-cosim lut`) instead of online solves")
    p.add_argument("--controller", metavar="FMU", help=CONTROLLER_HELP)
    p.set_defaults(func=_command("cmd_run"))


CONTROLLER_HELP = (
    "run the controller FMU of `onoff-cosim export-controller` in the loop instead of the Python controller "
    "(software in the loop); refused if it was exported for another plan"
)


def _add_export(sub, P) -> None:
    parents = [P["measurements"], P["json"], P["objective"], P["plan"]]
    p = sub.add_parser(
        "export-controller",
        parents=parents,
        help="the planned controller as C99 (no heap) and as a controller FMU (FMI 3.0 and 2.0)",
    )
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="the export folder: new, empty, or an earlier export (whose generated files are replaced; "
        "files of yours beside them are kept)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace generated files you edited since the earlier export, and files of yours it would overwrite",
    )
    p.add_argument("--lut", metavar="FILE", help="store the tails of this lookup table (from `onoff-cosim lut`)")
    p.add_argument(
        "--max-tail",
        type=_whole(1),
        default=12,
        metavar="BITS",
        help="the exact tail solver's table holds the subset sums of at most BITS inputs: 2^BITS entries of "
        "the state size each, the export's largest ROM item (default 12; at most 20)",
    )
    p.add_argument(
        "--precision",
        choices=("double", "single"),
        default="double",
        help="the C number type: double (default), or single: float data and arithmetic, no double in the code "
        "(a Cortex-M4F's FPU has single precision only); the controller FMU is built from the same code",
    )
    p.add_argument(
        "--node-budget",
        type=_node_budget,
        default=None,
        metavar="N|auto",
        help="head nodes an update's exact tail solve may visit (ONOFF_NODE_BUDGET); past it the best tail found "
        "so far is applied, from the tail planned before, and the step reports budget_hit and tail_gap. "
        "auto (the default with --target): unbounded if every update fits its deadline there, else the budget "
        "the measured cost per node allows in the deadline, re-measured to fit. Default without --target: 0, "
        "no bound",
    )
    p.add_argument("--no-fmu", action="store_true", help="write the C library only, not the controller FMUs")
    _add_target_options(p)
    p.set_defaults(func=_command("cmd_export_controller"))


def _add_target_options(p) -> None:
    """export-controller's --target and the options that go with it (issue 32)."""
    p.add_argument(
        "--target",
        choices=["cortex-m4f"],
        help="also cross-compile the export for this microcontroller and report, by emulation, each update's "
        "worst-case instructions and time, the stack, RAM and ROM (needs: pip install 'onoff-cosim[target]'); "
        "a solve that overruns its deadline gets a node budget set from it (--node-budget auto); an update that "
        "still overruns is refused",
    )
    p.add_argument(
        "--clock", type=_positive_float, default=80e6, metavar="HZ", help="the target's clock (default 80e6)"
    )
    p.add_argument(
        "--wcet-seeds",
        type=_whole(1),
        default=1000,
        metavar="N",
        help="runs on the design model to find the worst cases: all run on this machine, the first and those "
        "whose tail search visits most nodes emulated on the target (default 1000)",
    )
    p.add_argument(
        "--allow-overrun",
        action="store_true",
        help="keep an export whose update overruns its deadline on the --target (the report says so)",
    )


def _add_identify(sub, P) -> None:
    p = sub.add_parser("identify", parents=[P["json"]], help="identify the discrete (A, B, offset) at Ts from an FMU")
    p.add_argument("target", metavar="SCENARIO_OR_FMU", help="a scenario (its [plant]), a .fmu or a model folder")
    p.add_argument("--Ts", type=_positive_float, help="sample time for a bare FMU (default 1e-4 s)")
    p.add_argument("--step", type=_positive_float, help="communication step for a bare FMU (default Ts/10)")
    p.add_argument("--command", help="command input of a bare FMU (default: the model folder's plant.toml)")
    p.add_argument(
        "--levels", type=_numbers(2), help="OFF,ON input levels of a bare FMU, its command's unit (default 0,20)"
    )
    p.add_argument("--state", help="comma-separated state outputs of a bare FMU (default: its plant.toml)")
    p.add_argument("--initial-state", help="comma-separated initial-state parameters of a bare FMU")
    p.add_argument(
        "--measured",
        metavar="NAME[,NAME]",
        help="the measured outputs of a bare FMU, as [plant.map] measured: C and output_offset are fitted from them "
        "(default: its plant.toml, else the first state)",
    )
    p.add_argument(
        "--disturbance",
        metavar="NAME",
        help="the disturbance input of a bare FMU, as [plant.map] disturbance: excited so that Bw is fitted",
    )
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="a bare FMU's parameter (repeatable)"
    )
    p.add_argument(
        "--input",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a bare FMU's input held at VALUE, as [plant.inputs] (repeatable; true/false for a Boolean)",
    )
    p.add_argument("--validation", choices=("error", "warn"), help="as [plant] validation (default error)")
    p.add_argument(
        "--interface", choices=("auto", "co-simulation", "model-exchange"), help="as [plant] interface (default auto)"
    )
    p.add_argument("--seed", type=SEED, default=0, help="seed of the excitation (default 0)")
    p.add_argument(
        "--around",
        metavar="X1,X2,...",
        help="operating point to excite the plant about, one value per state (default: the scenario's x0, else 0)",
    )
    p.add_argument("--toml", action="store_true", help="print a [model] table to paste into a scenario")
    p.add_argument(
        "--max-fit-error",
        type=_positive_float,
        help="refuse a fit whose relative error is larger (default: the scenario's [plant] model_tolerance; 0.01)",
    )
    p.add_argument("--accept-poor-fit", action="store_true", help="print a fit above the limit anyway (a warning)")
    p.set_defaults(func=_command("cmd_identify"))


def _add_reproduce(sub, P) -> None:
    parents = [P["seed"], P["workers"], P["quiet"], P["json"]]
    p = sub.add_parser("reproduce", parents=parents, help="Table I, Figures 3-11 and the studies beyond the paper")
    p.add_argument("--out", required=True, help="output folder (report.md, table1.json, figures)")
    p.add_argument(
        "--samples",
        type=_whole(1),
        default=10000,
        help="Table I's Monte Carlo samples a row, paired across rows (default 10000)",
    )
    p.add_argument(
        "--grid-samples",
        type=_whole(1),
        default=1000,
        help="samples of the brute-force grids, the figures and the lookup table (default 1000, as the paper)",
    )
    p.add_argument(
        "--check-samples",
        type=_whole(1),
        default=40000,
        help="fresh paired design-model draws re-running each grid's best points (default 40000)",
    )
    p.add_argument(
        "--fresh-samples",
        type=_whole(1),
        default=16000,
        help="fresh samples validating the chosen nominal sequences (default 16000)",
    )
    p.add_argument("--plant", choices=("fmu", "discrete"), default="fmu", help="plant of the Monte Carlo column")
    p.set_defaults(func=_command("cmd_reproduce"))


def _add_study_commands(sub, P) -> None:
    parents = [P["samples"], P["plant"], P["solver"], P["workers"], P["quiet"], P["json"], P["viewer"], P["objective"]]
    parents.append(P["plan"])
    p = sub.add_parser("montecarlo", parents=parents, help="a Monte Carlo campaign of closed-loop runs")
    p.add_argument("--rrd", help="also write the campaign's Rerun recording to this .rrd file")
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--seed", type=SEED, default=0, help="campaign seed; sample i uses [seed, i] (default 0)")
    p.add_argument("--dask", metavar="ADDRESS", help="send the work to a dask.distributed scheduler")
    p.add_argument(
        "--out", help="results folder (default runs/mc-<scenario>-<plant>-<seed>, then -<FMU name> with --controller)"
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted campaign in --out")
    p.add_argument("--controller", metavar="FMU", help=CONTROLLER_HELP)
    p.set_defaults(func=_command("cmd_montecarlo"))

    parents = [P["samples"], P["measurements"], P["seed"], P["quiet"], P["json"], P["objective"], P["plan"]]
    p = sub.add_parser(
        "bruteforce",
        parents=parents,
        help="every measurement and update time (Fig. 6), in closed loop on the design model (no FMU: no --plant)",
    )
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--grid", action="store_true", help="include every combination's mean in the JSON")
    p.add_argument(
        "--check-samples",
        type=_whole(0),
        default=40000,
        help="fresh paired draws re-running the five best points and the plan's point (default 40000; 0: none)",
    )
    p.set_defaults(func=_command("cmd_bruteforce"))

    parents = [P["samples"], P["seed"], P["json"], P["objective"], P["plan"]]
    p = sub.add_parser("lut", parents=parents, help="the lookup table of stored update sequences (Fig. 11)")
    p.add_argument("scenario", nargs="?", default="paper-smsu", help="scenario (default paper-smsu)")
    p.add_argument("--measure", type=_whole(0), help="measurement step of a one-measurement plan (default: the plan's)")
    p.add_argument(
        "--update", type=_whole(0), help="update step of a one-measurement plan (default: the plan's last update)"
    )
    p.add_argument("--out", default="lut.json", help="table file; a C header is written beside it (.h)")
    p.set_defaults(func=_command("cmd_lut"))

    p = sub.add_parser(
        "energy",
        parents=[P["seed"], P["quiet"], P["json"], P["objective"], P["plan"]],
        help="energy-aware planning (eq. 23), energy vs error; --plan: the plan of the scenario's own "
        "number of measurements, for that row of the energy-vs-error study",
    )
    p.add_argument("scenario", nargs="?", default="paper-smsu", help="scenario (default paper-smsu)")
    weights = (0, 1e5, 1e6, 3e6, 1e7, 1e8)
    p.add_argument("--weights", type=_numbers(), default=weights, help="energy weights in cost per joule")
    p.add_argument("--max-measurements", type=_whole(1), default=5, help="largest number of measurements (default 5)")
    p.add_argument("--samples", type=_whole(1), default=2000, help="Monte Carlo samples (default 2000)")
    p.set_defaults(func=_command("cmd_energy"))

    p = sub.add_parser("inspect", parents=[P["json"]], help="a recording's summary and entities, without the viewer")
    p.add_argument("rrd", metavar="FILE.rrd", help="a recording written by run or montecarlo --rrd")
    p.set_defaults(func=_command("cmd_inspect"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="onoff-cosim",
        description="Sparse-sensing ON-OFF control of capacitive actuators (Edamana & Oldham), planned "
        "offline and co-simulated against a plant FMU with Rerun recordings.",
        epilog=f"Built-in scenarios: {', '.join(BUILTIN_SCENARIOS)}; anything else by path to a .toml file.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    P = _parents()
    for add in (_add_build_fmu, _add_schedule, _add_run, _add_identify, _add_export):  # the order --help lists
        add(sub, P)
    _add_study_commands(sub, P)
    _add_reproduce(sub, P)
    for command in sub.choices.values():
        command.add_argument(
            "--verbose",
            "-v",
            action="store_true",
            help="say in full what stderr otherwise summarises (FMPy's validation problems, one a line)",
        )
    return parser


def _input_errors() -> tuple[type[Exception], ...]:
    """What a mistake in the input raises (exit 2); looked up only when a command has raised,
    so after the command's own imports."""
    from onoff_cosim.controller.model import ModelError
    from onoff_cosim.plant_fmu import FMUBuildError, FMUError

    from ..config.tables import FieldError, ScenarioError

    return (UserError, ScenarioError, FieldError, ModelError, FMUError, FMUBuildError)


def _terminate(signum, frame) -> None:
    """SIGTERM stops a command as Ctrl-C does: the same cleanup, the same exit status."""
    raise KeyboardInterrupt


def main(argv=None) -> int:
    """Run a command. Exit status: 0 done, 2 a user error, 3 a plant failure (an FMI error,
    a non-finite output, a crash or a timeout), 130 interrupted (Ctrl-C or SIGTERM). As the
    process's command (``argv`` None), a Ctrl-C while it exits is 130 too (:mod:`.exiting`)."""
    if argv is not None or not the_command():
        return _main(argv)
    code = 1  # an exception no handler of _main expects: Python's traceback and status
    try:
        code = _main(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        code = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 1
        raise
    except KeyboardInterrupt:  # between the handlers of _main (while the arguments are read)
        info("onoff-cosim: interrupted")
        code = 130
    finally:
        exit_with(code)
    return code


def _main(argv) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USER_ERROR
    set_verbose(getattr(args, "verbose", False))
    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave SIGTERM alone
        previous = None
    try:
        return args.func(args)  # imports the command's module: a Ctrl-C meanwhile is 130 too
    except KeyboardInterrupt:
        info("onoff-cosim: interrupted")
        return 130
    except ControllerFailed as exc:
        error(str(exc))
        return EXIT_RUN_FAILED
    except RunFailed as exc:
        error(f"the plant failed: {exc}")
        return EXIT_RUN_FAILED
    except _input_errors() as exc:
        error(str(exc))
        return EXIT_USER_ERROR
    except BrokenPipeError:  # the reader went away (| head): not an error of ours, and nothing left to say
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0
    except OSError as exc:  # the environment: a full disk, a read-only folder, a planted link
        where = f"{exc.filename}: " if exc.filename else ""
        error(f"{where}{exc.strerror or exc}")
        return EXIT_USER_ERROR
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
