"""Benchmark: the exported controller's worst-case update on a Cortex-M4F at 80 MHz (issue 32).

    python bench/wcet.py [--json] [--precision single|double] [--seeds 1000] [--budget 1e9] [--clock 80e6] [ROW ...]

Rows (default all): paper-smsu, paper-tmtu-high, paper-tmsu-high planned for the closed loop
(bench/scenarios/tmsu-closed-loop.toml, an interim decision), the DC motor stage of
bench/scenarios/dc-motor.toml with its tails solved (``dc-motor``, 10,000 seeds on the host as
the issue's figure) and with a lookup table (``dc-motor-lut``: the scenario with
``[planning] hedge = false``, whose tables ``onoff-cosim lut`` builds). Each is exported
(``export-controller --no-fmu``), then measured by
:func:`onoff_cosim.orchestrator.export.target.measure_target`: ``--seeds`` closed-loop runs on
the design model run natively, those whose tail search visits most nodes emulated first, then
the others until ``--budget`` instructions have been emulated, no step stopped early. A
solved row is exported with ``--target`` (and ``--allow-overrun``), so an update that
overruns its deadline gets the node budget set from it (``--node-budget auto``), printed
with its fit and what it costs. Printed
per update (and the worst other step): the worst instructions and their median over the
emulated runs, the soft-float share (instructions inside compiler-rt), the time at 1.25-2
cycles an instruction, the deadline and whether the 2-cycle bound fits it; the stack, RAM and
ROM of the target image. Each row is exported in single and double precision
(``export-controller --precision``; ``--precision`` picks one). Needs the ``[target]`` extra.
The figures are instruction counts, not wall times: the machine's load does not change them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.export.target import measure_target, require_target_tools

HERE = Path(__file__).resolve().parent
DC_MOTOR = HERE / "scenarios" / "dc-motor.toml"

#: name -> (scenario, lookup table?, host seeds (None: --seeds))
ROWS = {
    "paper-smsu": ("paper-smsu", False, None),
    "paper-tmtu-high": ("paper-tmtu-high", False, None),
    "tmsu-closed-loop": (str(HERE / "scenarios" / "tmsu-closed-loop.toml"), False, None),
    "dc-motor": (str(DC_MOTOR), False, 10_000),
    "dc-motor-lut": (None, True, None),  # written in the run's folder: dc-motor with hedge = false
}


def _cli(*args: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "onoff_cosim.orchestrator", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"onoff-cosim {' '.join(args)} failed:\n{proc.stderr[-2000:]}")


def measure_row(name: str, tmp: Path, seeds: int, budget: float, clock: float, precision: str = "double") -> dict:
    scenario_name, lut, row_seeds = ROWS[name]
    out = tmp / f"{name}-{precision}"
    export = ["export-controller", "--no-fmu", "--out", str(out), "--precision", precision]
    if lut:
        scenario_name = str(tmp / "dc-motor-lut.toml")
        if not Path(scenario_name).exists():
            Path(scenario_name).write_text(
                f'[scenario]\nextends = "{DC_MOTOR}"\n'
                'description = "the DC motor stage, its updates aimed at x_d (a lookup table stores those)"\n'
                "[planning]\nhedge = false\n",
                encoding="utf-8",
            )
        table = tmp / "dc-motor-lut.json"
        if not table.exists():
            _cli("lut", scenario_name, "--out", str(table))
        export += ["--lut", str(table)]
    else:  # the export's own --target measurement sets the node budget an overrunning solve needs
        export += ["--target", "cortex-m4f", "--clock", repr(clock), "--allow-overrun"]
    _cli(*export, scenario_name)
    manifest = json.loads((out / "export.json").read_text(encoding="utf-8"))
    scenario = load_scenario(scenario_name)
    times = [int(t) for t in manifest["plan"]["measurement_times"].split()]
    updates = [int(t) for t in manifest["plan"]["update_times"].split()]
    interim = manifest["interim"]["inputs"][0] if manifest.get("interim") else None
    work = tmp / f"{name}-{precision}-work"
    work.mkdir()
    t0 = time.perf_counter()
    report = measure_target(
        out, manifest["name"], scenario.model, times, updates, clock=clock, delay=scenario.sensing.delay,
        interim_step=interim, host_seeds=row_seeds or seeds, budget=budget, limit=None, work=work,
    )  # fmt: skip
    report["precision"] = precision
    report["node_budget"] = manifest["node_budget"]
    report["budget_search"] = (manifest.get("target") or {}).get("node_budget_search")
    report["row"], report["Ts_us"], report["seconds"] = name, 1e6 * scenario.model.Ts, time.perf_counter() - t0
    report["modes"] = {str(m["step"]): m["mode"] for m in manifest["modes"]}
    report["measurement_times"], report["update_times"] = times, updates
    return report


def _time(s: dict) -> str:
    if s["wcet_us"] >= 1e5:
        return f"{s['us_low'] / 1e6:.1f}-{s['wcet_us'] / 1e6:.1f} s"
    if s["wcet_us"] >= 1e4:
        return f"{s['us_low'] / 1e3:.0f}-{s['wcet_us'] / 1e3:.0f} ms"
    return f"{s['us_low']:.0f}-{s['wcet_us']:.0f} us"


def print_table(rows: list[dict]) -> None:
    print("| export (Ts) | step | worst instructions (soft-float share) | median | nodes | time | fits? |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        label = f"{r['row']} {r['precision']} ({r['Ts_us']:g} us; y at {r['measurement_times']}, "
        label += f"updates at {r['update_times']})"
        cells = r["updates"] + ([r["plain"]] if r["plain"] else [])
        for s in cells:
            kind = "interim" if s["step"] == r["interim_step"] else "update" if s in r["updates"] else "other, worst"
            mode = r["modes"].get(str(s["step"]), "")
            over = s["wcet_us"] / s["deadline_us"]
            fits = "yes" if s["fits"] else f"no (x{over:.0f})" if over >= 2 else "no"
            print(
                f"| {label} | {kind} {s['step']}{f' ({mode})' if mode and kind == 'update' else ''} | "
                f"{s['instructions']:,} ({100 * s['soft_float_share']:.0f} %) | {s['median_instructions']:,.0f} | "
                f"{s['host_max_nodes']:,} | {_time(s)} | {fits} |"
            )
            label = ""
    print()
    print("| export | emulated runs (of host) | stack | RAM | ROM (compiler-rt) | bench s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['row']} {r['precision']} | {r['emulated_runs']} ({r['host_seeds']}) | {r['stack_bytes']} B | "
            f"{r['ram_bytes']} B | "
            f"{r['rom_bytes']:,} B ({r['rom_library_bytes']:,} B) | {r['seconds']:.0f} |"
        )
    searched = [r for r in rows if r["budget_search"]]
    if searched:
        print()
        print("| export | node budget (from the deadline) | cost per node (fixed + per node) | host runs hitting it | "
              "mean tail gap | mean cost (unbounded) |")  # fmt: skip
        print("| --- | --- | --- | --- | --- | --- |")
    for r in searched:
        b = r["budget_search"]
        fits = [(k, f) for k, f in b["fits"].items() if f["per_node"]]
        line = "; ".join(f"{k}: {f['fixed']:,.0f} + {f['per_node']:,.0f}" for k, f in fits)
        if "reason" in b:
            print(f"| {r['row']} {r['precision']} | none fits: {b['reason']} | {line} | | | |")
            continue
        print(
            f"| {r['row']} {r['precision']} | {b['budget']:,} (tried {b['tried']}) | {line} | "
            f"{b['budget_hit_runs']} of {b['host_runs']} | "
            f"{b['mean_tail_gap']:.4g} | {b['mean_cost']:.5g} ({b['mean_cost_unbounded']:.5g}, "
            f"{100 * b['cost_change']:+.2f} %) |"
        )
    if rows:
        print(f"\ntarget: {rows[0]['description']}; {rows[0]['compiler']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rows", nargs="*", metavar="ROW", help=f"of {', '.join(ROWS)} (default all)")
    ap.add_argument("--seeds", type=int, default=1000, help="closed-loop runs on the host (the DC motor's: 10,000)")
    ap.add_argument("--budget", type=float, default=1e9, help="instructions to emulate a row at most (default 1e9)")
    ap.add_argument("--clock", type=float, default=80e6)
    ap.add_argument(
        "--precision", choices=("single", "double"), help="export in this precision only (default: a row of each)"
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    unknown = [r for r in args.rows if r not in ROWS]
    if unknown:
        ap.error(f"no row {', '.join(unknown)}: the rows are {', '.join(ROWS)}")
    args.rows = args.rows or list(ROWS)
    require_target_tools()
    with tempfile.TemporaryDirectory() as tmp:
        precisions = [args.precision] if args.precision else ["single", "double"]
        rows = [
            measure_row(name, Path(tmp), args.seeds, args.budget, args.clock, precision)
            for name in args.rows
            for precision in precisions
        ]
    if args.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
    else:
        print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
