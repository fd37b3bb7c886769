"""Benchmark: software in the loop, the exported controller FMU against the Python controller.

    python bench/sil.py [--json] [--seeds 1000] [--precision single] [--node-budget N]
                        [--max-tail BITS] [SCENARIO ...]

For each scenario (default: paper-smsu, paper-tmsu-high, paper-tmtu-high, the DC-motor
stage of bench/scenarios/dc-motor.toml, and paper-tmsu-high planned for the closed loop,
whose plan has an interim decision: bench/scenarios/tmsu-closed-loop.toml) the controller
is exported (export-controller: C99 and the FMI 3.0 FMU), then the closed loop runs on the design model
for ``--seeds`` seeds, once with OnlineController and once with the FMU (the same draws). Prints how many runs
made the same decisions (bits at every step and update times), the largest relative
difference of final cost and of predicted tail cost, the mean final cost of each and their
relative difference, the runs whose updates stopped at the node budget, and the median wall
time of a run of each. Target (issue 21): every decision the same, costs to 1e-9 relative.

``--precision single`` exports the controller in float (issue 32): the Python controller
stays double (it has no float32 path), so the decisions may differ where float rounding
tips them; the mean cost is then the comparison (target: within 1 %). ``--node-budget N``
bounds each update's tail solve in the export and in the Python controller alike (its C
node order, :mod:`onoff_cosim.controller._tail_device`): every decision the same again.
``--max-tail BITS`` is the export's (the C solver's table; the Python one's under a budget).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import OnlineController
from onoff_cosim.orchestrator.config.plans import scenario_plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.export.controller import ControllerPlan
from onoff_cosim.orchestrator.export.package import export_controller
from onoff_cosim.orchestrator.sim.controllerfmu import FMUController
from onoff_cosim.orchestrator.sim.loop import run_closed_loop
from onoff_cosim.orchestrator.sim.observers import RunObserver
from onoff_cosim.orchestrator.sim.plant import DiscretePlant

DEFAULT = (
    "paper-smsu",
    "paper-tmsu-high",
    "paper-tmtu-high",
    str(Path(__file__).parent / "scenarios" / "dc-motor.toml"),
    str(Path(__file__).parent / "scenarios" / "tmsu-closed-loop.toml"),
)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def compare(name: str, seeds: int, tmp: Path, precision: str = "double", budget: int = 0, max_tail: int = 12) -> dict:
    scenario = load_scenario(name)
    model = scenario.model
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=True, progress=False)
    times, updates = tuple(p.measurement_times), tuple(p.updates.times)
    gate = scenario.sensing.gate
    plan = ControllerPlan(
        model, p.open_loop.bits, times, updates, table_bits=max_tail, interim=p.interim, aims=p.aims,
        precision=precision, node_budget=budget, gate=gate,
    )  # fmt: skip
    out = export_controller(tmp / scenario.name, scenario.name, plan, about={"scenario": scenario.name})
    python = OnlineController(
        model, p.open_loop.bits, times, updates, interim=p.interim, aims=p.aims, gate=gate, node_budget=budget,
        table_bits=max_tail,
    )  # fmt: skip
    fmu_path = Path(out["out"]) / out["fmus"]["fmi3"]
    fmu = FMUController(fmu_path, model, p.open_loop.bits, times, updates, p.interim, p.aims)
    same, cost_rel, tail_rel, t_py, t_fmu = 0, 0.0, 0.0, [], []
    costs_py, costs_fmu, hits_py, hits_fmu = [], [], 0, 0
    for seed in range(seeds):
        draws = draw_noise(model, np.random.default_rng([11, seed]))
        t0 = time.perf_counter()
        a = run_closed_loop(DiscretePlant(model), python, draws, RunObserver())
        t1 = time.perf_counter()
        b = run_closed_loop(DiscretePlant(model), fmu, draws, RunObserver())
        t_py.append(t1 - t0)
        t_fmu.append(time.perf_counter() - t1)
        bits_a, bits_b = [s.bit for s in a.steps], [s.bit for s in b.steps]
        upd_a, upd_b = [s.k for s in a.steps if s.updated], [s.k for s in b.steps if s.updated]
        same += bits_a == bits_b and upd_a == upd_b
        ca, cb = (float(model.weighted_cost(o.final_state - model.xd)) for o in (a, b))
        cost_rel = max(cost_rel, _rel(ca, cb))
        costs_py.append(ca)
        costs_fmu.append(cb)
        hits_py += any(s.budget_hit for s in a.steps)
        hits_fmu += any(s.budget_hit for s in b.steps)
        for sa, sb in zip(a.steps, b.steps, strict=True):
            if sa.updated and sb.updated:
                tail_rel = max(tail_rel, _rel(sa.tail_cost, sb.tail_cost))
    fmu.close()
    return {
        "scenario": scenario.name,
        "measurement_times": list(times),
        "update_times": list(updates),
        "seeds": seeds,
        "precision": precision,
        "node_budget": budget,
        "max_tail": max_tail,
        "same_decisions": same,
        "python_mean_cost": statistics.fmean(costs_py),
        "fmu_mean_cost": statistics.fmean(costs_fmu),
        "mean_cost_rel_diff": _rel(statistics.fmean(costs_py), statistics.fmean(costs_fmu)),
        "runs_budget_hit_python": hits_py,
        "runs_budget_hit_fmu": hits_fmu,
        "max_cost_rel_diff": cost_rel,
        "max_tail_cost_rel_diff": tail_rel,
        "python_run_s": statistics.median(t_py),
        "fmu_run_s": statistics.median(t_fmu),
        "ram_bytes": out["ram_bytes"],
        "rom_bytes": out["rom_bytes"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=DEFAULT)
    ap.add_argument("--seeds", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--precision", choices=("double", "single"), default="double")
    ap.add_argument("--node-budget", type=int, default=0)
    ap.add_argument("--max-tail", type=int, default=12)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [
            compare(name, args.seeds, Path(tmp), args.precision, args.node_budget, args.max_tail)
            for name in args.scenarios
        ]
    if args.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
        return 0
    print(
        f"{'scenario':<18} {'times':<14} {'prec':<6} {'budget':>6} {'same':>10} {'cost rel':>9} {'tail rel':>9} "
        f"{'mean py':>10} {'mean fmu':>10} {'mean rel':>9} {'hit':>9} {'py run':>8} {'fmu run':>8} "
        f"{'RAM':>6} {'ROM':>7}"
    )
    for r in rows:
        t = f"{r['measurement_times']}"
        print(
            f"{r['scenario']:<18} {t:<14} {r['precision']:<6} {r['node_budget']:>6} "
            f"{r['same_decisions']:>5}/{r['seeds']:<4} "
            f"{r['max_cost_rel_diff']:9.1e} {r['max_tail_cost_rel_diff']:9.1e} {r['python_mean_cost']:10.5g} "
            f"{r['fmu_mean_cost']:10.5g} {r['mean_cost_rel_diff']:9.1e} "
            f"{r['runs_budget_hit_python']:>4}/{r['runs_budget_hit_fmu']:<4} "
            f"{1e3 * r['python_run_s']:6.2f}ms {1e3 * r['fmu_run_s']:6.2f}ms {r['ram_bytes']:>5}B {r['rom_bytes']:>6}B"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
