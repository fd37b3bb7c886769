"""Benchmark: the studies' speed targets (issue 5).

    python bench/studies.py [--json] [--reproduce]

Measures 1000 closed-loop FMU runs (paper-smsu, 2 workers; target <= 20 s), with their cost a
run a core and its ratio to FMPy's floor (``fmu_step.floor_run``, measured in this process
before and after); a paper-smsu campaign as Table I runs it (closed and open loop, one worker)
a sample a core by CPU time against the floor's CPU time (``bench/cosim.py``'s
``campaign_vs_floor``; target 2x, issue 34); the brute-force enumeration for SMSU with 1000
samples (target <= 60 s) and, with --reproduce, the whole `onoff-cosim reproduce` (target
<= 6 minutes, issue 34), with its stages' wall and CPU times and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from cosim import campaign_vs_floor
from fmu_step import floor_run

from onoff_cosim.orchestrator.campaign.runner import run_campaign
from onoff_cosim.orchestrator.campaign.studies import bruteforce
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.plant_fmu import CoSimulationFMU, builtin_fmu


def _floor_s(runs: int = 100) -> float:
    """The median seconds of FMPy's floor under one 25-period run."""
    rng = np.random.default_rng(0)
    with CoSimulationFMU(builtin_fmu()) as plant:
        get_state = plant.getter(["theta", "omega"])
        return statistics.median(floor_run(plant, get_state, rng) for _ in range(runs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--reproduce", action="store_true", help="also time the whole reproduce (minutes)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--campaign-samples", type=int, default=500, help="samples of each campaign against the floor")
    args = parser.parse_args()
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        before = _floor_s()
        camp = run_campaign(
            "paper-smsu",
            samples=1000,
            seed=0,
            workers=args.workers,
            out_dir=Path(tmp) / "mc",
            progress=False,
            open_loop=False,
        )
        floor = (before + _floor_s()) / 2
        result["montecarlo_1000_fmu_runs_s"] = camp.wall_s
        result["montecarlo_ms_a_run_a_core"] = 1e3 * camp.wall_s * args.workers / 1000
        result["floor_ms_a_run"] = 1e3 * floor
        result["montecarlo_ratio_to_floor"] = camp.wall_s * args.workers / 1000 / floor
        result["campaign"] = campaign_vs_floor(args.campaign_samples, 3, Path(tmp))
        model = load_scenario("paper-smsu").model
        t0, c0 = time.perf_counter(), time.process_time()
        bruteforce(model, 1, samples=1000)
        result["bruteforce_smsu_1000_s"] = time.perf_counter() - t0
        result["bruteforce_smsu_1000_cpu_s"] = time.process_time() - c0
        if args.reproduce:
            from onoff_cosim.orchestrator.paper.reproduce import reproduce

            t0 = time.perf_counter()
            rep = reproduce(Path(tmp) / "rep", workers=args.workers, progress=False, log=lambda *_: None)
            result["reproduce_s"] = time.perf_counter() - t0
            result["reproduce_stage_s"] = rep["stage_s"]
            result["reproduce_stage_cpu_s"] = rep["stage_cpu_s"]
    result["load_average"] = os.getloadavg()
    result["targets_s"] = {"montecarlo_1000_fmu_runs": 20, "bruteforce_smsu_1000": 60, "reproduce": 360}
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            if key == "reproduce_stage_s":
                for stage, seconds in value.items():
                    print(f"  {seconds:8.1f} s  {stage}  (CPU {result['reproduce_stage_cpu_s'][stage]:.1f} s)")
            elif key == "campaign":
                print(
                    f"campaign paper-smsu (closed and open loop, one worker): {value['cpu_ms_a_sample']:.2f} ms a "
                    f"sample a core (CPU), {value['cpu_ratio_to_floor']:.2f}x FMPy's floor (target 2x)"
                )
            elif key == "load_average":
                print("load average " + " ".join(f"{v:.1f}" for v in value))
            elif key in ("reproduce_stage_cpu_s", "targets_s"):
                continue
            elif key.endswith("_ratio_to_floor"):
                print(f"{key}: {value:.2f}x")
            elif key.endswith("_ms_a_run") or key.endswith("_a_core"):
                print(f"{key}: {value:.2f} ms")
            else:
                print(f"{key}: {value:.1f} s")


if __name__ == "__main__":
    main()
