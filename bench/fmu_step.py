"""Benchmark: doStep calls per second through FMPy, and one 25-period run with I/O.

    python bench/fmu_step.py [--json] [--repeat R]

Target (issue 2): at least 50,000 doStep per second at h = 1e-5 s on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from onoff_cosim.plant_fmu import CoSimulationFMU, builtin_fmu


def floor_run(plant, get_state, rng, h: float = 1e-5) -> float:
    """Seconds of one 25-period run through FMPy with nothing else: start, then each period
    the command and the disturbance set, 10 doStep calls and the state read (FMPy's floor
    under a run of the co-simulation; ``bench/cosim.py`` measures campaigns against it)."""
    u = rng.integers(0, 2, 25)
    w = rng.normal(0.0, np.sqrt(10.0), 25)
    t0 = time.perf_counter()
    plant.start({"theta0": 0.0, "omega0": 0.0})
    for k in range(25):
        plant.set("u", bool(u[k]))
        plant.set("w", w[k])
        for j in range(10):
            plant.do_step((10 * k + j) * h, h)
        get_state()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeat", type=int, default=7, help="repetitions; the median is reported")
    args = parser.parse_args()

    h, n_calls = 1e-5, 50_000
    rng = np.random.default_rng(0)
    with CoSimulationFMU(builtin_fmu()) as plant:
        rates = []
        for _ in range(args.repeat):
            plant.start()
            step = plant.do_step  # FMPy doStep behind our error-reporting wrapper
            t0 = time.perf_counter()
            for i in range(n_calls):
                step(i * h, h)
            rates.append(n_calls / (time.perf_counter() - t0))

        get_state = plant.getter(["theta", "omega"])
        run_times = [floor_run(plant, get_state, rng, h) for _ in range(args.repeat * 5)]

    result = {
        "h_s": h,
        "dostep_per_s": statistics.median(rates),
        "run_25_periods_s": statistics.median(run_times),
        "target_dostep_per_s": 50_000,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"doStep through FMPy at h = {h:g} s: {result['dostep_per_s']:,.0f} per second (target 50,000)")
        print(f"one 25-period run (250 steps, set/get each period): {result['run_25_periods_s'] * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
