"""Benchmark: one closed-loop FMU run (25 periods) at h = 10 us and 1 us, with and without Rerun
logging, and a paper-smsu campaign's cost a sample a core against FMPy's floor.

    python bench/cosim.py [--json] [--repeat R] [--campaign-samples S] [--campaign-repeat C]

Target (issue 4): at most 50 ms a run at 10 us without logging; the logging overhead is reported.
Each configuration also runs with the FMU in the same process (``isolate=False``), so the
cost of the child process that survives crashes and hangs (issue 10) is measured beside it.

Target (issue 34): a campaign of paper-smsu on the FMU plant (a closed and an open loop a
sample, one worker) at most 2x FMPy's floor a sample a core. The floor is
``fmu_step.floor_run`` (a 25-period run through FMPy and nothing else), measured in the same
process just before and after each campaign, so a loaded machine slows both; a sample's floor
is two such runs. A sample a core is the CPU time of all the campaign's processes (the worker
and its two FMU processes, which run a chunk's closed and open loops at the same time) over
the samples, against the floor's CPU time: ``cpu_ratio_to_floor``, the target's figure, and
the one other work on a shared machine moves least. The wall time a sample (one worker, so up
to two cores busy) is given beside it, against two floor runs' wall time. Medians over C campaigns.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _timing import timed
from fmu_step import floor_run

from onoff_cosim.controller.planning import plan
from onoff_cosim.orchestrator.campaign import runner
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.record.run import write_recording
from onoff_cosim.orchestrator.sim.master import CoSimulation
from onoff_cosim.plant_fmu import CoSimulationFMU, builtin_fmu


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended and been reaped."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def campaign_vs_floor(samples: int, repeat: int, tmp: Path) -> dict:
    """A paper-smsu FMU campaign (closed and open loop, one worker) against FMPy's floor
    measured around it, ``repeat`` times: the medians a sample a core and their ratios."""
    rng = np.random.default_rng(0)
    walls, cpus, floors, floor_cpus = [], [], [], []
    with CoSimulationFMU(builtin_fmu()) as plant:
        get_state = plant.getter(["theta", "omega"])

        def floor() -> tuple[float, float]:
            c0 = time.process_time()
            runs = [floor_run(plant, get_state, rng) for _ in range(100)]
            return statistics.median(runs), (time.process_time() - c0) / len(runs)

        for i in range(repeat + 1):  # the first campaign warms up (plan from the cache, numba, the FMU build)
            before = floor()
            c0 = _cpu_s()
            camp = runner.run_campaign("paper-smsu", samples=samples, seed=i, out_dir=tmp / f"mc{i}", progress=False)
            runner.close_worker()  # its FMU processes end, so their CPU time is counted
            cpu = _cpu_s() - c0
            after = floor()
            if i == 0:
                continue
            walls.append(camp.wall_s_this_run / samples)
            cpus.append(cpu / samples)
            floors.append((before[0] + after[0]) / 2)
            floor_cpus.append((before[1] + after[1]) / 2)
    ratio = [w / (2 * f) for w, f in zip(walls, floors, strict=True)]
    cpu_ratio = [c / (2 * f) for c, f in zip(cpus, floor_cpus, strict=True)]
    return {
        "samples": samples,
        "campaigns": repeat,
        "ms_a_sample_a_core": 1e3 * statistics.median(cpus),  # CPU: all its processes
        "cpu_ms_a_sample": 1e3 * statistics.median(cpus),
        "wall_ms_a_sample": 1e3 * statistics.median(walls),  # one worker, up to two cores busy
        "floor_ms_a_run": 1e3 * statistics.median(floors),
        "floor_cpu_ms_a_run": 1e3 * statistics.median(floor_cpus),
        "cpu_ratio_to_floor": statistics.median(cpu_ratio),
        "wall_ratio_to_floor": statistics.median(ratio),
        "load_average": os.getloadavg()[0],
        "target_ratio": 2.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeat", type=int, default=20, help="runs per configuration (median reported)")
    parser.add_argument("--campaign-samples", type=int, default=500, help="samples of each campaign")
    parser.add_argument("--campaign-repeat", type=int, default=5, help="campaigns (median reported); 0: none")
    args = parser.parse_args()
    base = load_scenario("paper-smsu")
    p = plan(base.model, base.sensing, base.planning)
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        for h in (1e-5, 1e-6):
            sc = replace(base, plant=replace(base.plant, step=h))
            with CoSimulation(sc, p, isolate=False) as local:
                local.run(0, log=False)
                in_process = [timed(lambda s=s: local.run(s, log=False)) for s in range(args.repeat)]
            with CoSimulation(sc, p) as cosim:
                cosim.run(0, log=False)
                bare = [timed(lambda s=s: cosim.run(s, log=False)) for s in range(args.repeat)]
                logged = []
                for s in range(max(3, args.repeat // 4)):
                    t0 = time.perf_counter()
                    r = cosim.run(s, log=True)
                    write_recording(Path(tmp) / f"{s}.rrd", sc, r, fmu_identity=cosim.identity)
                    logged.append(time.perf_counter() - t0)
            key = f"h_{h:g}"
            result[key] = {
                "run_in_process_s": statistics.median(in_process),
                "run_s": statistics.median(bare),
                "run_logged_s": statistics.median(logged),
                "logging_overhead_s": statistics.median(logged) - statistics.median(bare),
            }
        if args.campaign_repeat > 0:
            result["campaign"] = campaign_vs_floor(args.campaign_samples, args.campaign_repeat, Path(tmp))
    result["target_run_s_at_10us"] = 0.05
    if args.json:
        print(json.dumps(result))
    else:
        for key, v in result.items():
            if key == "campaign":
                print(
                    f"campaign paper-smsu ({v['samples']} samples, closed and open loop, median of {v['campaigns']}): "
                    f"{v['cpu_ms_a_sample']:.2f} ms a sample a core (CPU), {v['cpu_ratio_to_floor']:.2f}x FMPy's "
                    f"floor ({v['floor_cpu_ms_a_run']:.2f} ms CPU a run; target 2x); wall {v['wall_ms_a_sample']:.2f} "
                    f"ms a sample with one worker, {v['wall_ratio_to_floor']:.2f}x two floor runs' wall "
                    f"({v['floor_ms_a_run']:.2f} ms a run); load average {v['load_average']:.1f}"
                )
            elif isinstance(v, dict):
                print(
                    f"{key}: run {v['run_s'] * 1e3:.2f} ms (FMU in the same process "
                    f"{v['run_in_process_s'] * 1e3:.2f} ms), with Rerun logging {v['run_logged_s'] * 1e3:.1f} ms "
                    f"(overhead {v['logging_overhead_s'] * 1e3:.1f} ms)"
                )


if __name__ == "__main__":
    main()
