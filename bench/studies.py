"""Benchmark: the studies' speed targets (issue 5).

    python bench/studies.py [--json] [--reproduce]

Measures 1000 closed-loop FMU runs (paper-smsu, 2 workers; target <= 20 s), the
brute-force enumeration for SMSU with 1000 samples (target <= 60 s) and, with
--reproduce, the whole `onoff-cosim reproduce` (target <= 10 minutes).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from _timing import timed

from onoff_cosim.orchestrator.campaign.runner import run_campaign
from onoff_cosim.orchestrator.campaign.studies import bruteforce
from onoff_cosim.orchestrator.config.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--reproduce", action="store_true", help="also time the whole reproduce (minutes)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    args = parser.parse_args()
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        camp = run_campaign(
            "paper-smsu",
            samples=1000,
            seed=0,
            workers=args.workers,
            out_dir=Path(tmp) / "mc",
            progress=False,
            open_loop=False,
        )
        result["montecarlo_1000_fmu_runs_s"] = camp.wall_s
        model = load_scenario("paper-smsu").model
        result["bruteforce_smsu_1000_s"] = timed(lambda: bruteforce(model, 1, samples=1000))
        if args.reproduce:
            from onoff_cosim.orchestrator.paper.reproduce import reproduce

            t0 = time.perf_counter()
            reproduce(Path(tmp) / "rep", workers=args.workers, progress=False, log=lambda *_: None)
            result["reproduce_s"] = time.perf_counter() - t0
    result["targets_s"] = {"montecarlo_1000_fmu_runs": 20, "bruteforce_smsu_1000": 60, "reproduce": 600}
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            if key != "targets_s":
                print(f"{key}: {value:.1f} s")


if __name__ == "__main__":
    main()
