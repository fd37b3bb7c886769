"""Benchmark: one closed-loop FMU run (25 periods) at h = 10 us and 1 us, with and without Rerun logging.

    python bench/cosim.py [--json] [--repeat R]

Target (issue 4): at most 50 ms a run at 10 us without logging; the logging overhead is reported.
Each configuration also runs with the FMU in the same process (``isolate=False``), so the
cost of the child process that survives crashes and hangs (issue 10) is measured beside it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from _timing import timed

from onoff_cosim.controller.planning import plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.record.run import write_recording
from onoff_cosim.orchestrator.sim.master import CoSimulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeat", type=int, default=20, help="runs per configuration (median reported)")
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
    result["target_run_s_at_10us"] = 0.05
    if args.json:
        print(json.dumps(result))
    else:
        for key, v in result.items():
            if isinstance(v, dict):
                print(
                    f"{key}: run {v['run_s'] * 1e3:.2f} ms (FMU in the same process "
                    f"{v['run_in_process_s'] * 1e3:.2f} ms), with Rerun logging {v['run_logged_s'] * 1e3:.1f} ms "
                    f"(overhead {v['logging_overhead_s'] * 1e3:.1f} ms)"
                )


if __name__ == "__main__":
    main()
