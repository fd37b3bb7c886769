"""Benchmark: binary-tail solvers on the same tails, drawn from the estimate's distribution.

    python bench/tails.py [--json] [--tails 20] [--bonmin-limit 10]

Prints {"exact": {n: median_s}, "bonmin": {...}, "cplex": {...}, "exact_batch_1000_n9": s,
"optimal_fraction": {method: {n: fraction}}, "speedup": {...}}. Bonmin is capped at
--bonmin-limit seconds a solve and skipped for larger n after three time-outs; CPLEX
only where the optional package is installed. Targets (issue 3): exact <= 50 us at
n = 25, batch of 1000 tails of n = 9 <= 5 ms, >= 1000x faster than Bonmin at n = 12
and than CPLEX at n = 16.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np
from _timing import timed

from onoff_cosim.controller._tail_cplex import available as cplex_available
from onoff_cosim.controller.openloop import open_loop_plan
from onoff_cosim.controller.tails import tail_solver
from onoff_cosim.controller.updates import estimate_distribution
from onoff_cosim.orchestrator.config.scenario import load_scenario

SIZES = (6, 9, 12, 16, 20, 25)


def draw_estimates(model, bits, Tu, count, rng):
    """Estimates at Tu after a measurement at Tu (or the initial state at Tu = 0)."""
    if Tu == 0:
        return model.x0 + rng.multivariate_normal(np.zeros(2), model.P0, size=count)
    mean, cov = estimate_distribution(model, bits, (Tu,), Tu)
    return rng.multivariate_normal(mean, cov, size=count)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--tails", type=int, default=20, help="tails per size (default 20)")
    parser.add_argument("--bonmin-limit", type=float, default=10.0, help="Bonmin time limit per solve (s)")
    parser.add_argument("--skip-bonmin", action="store_true", help="leave Bonmin out (quick runs)")
    args = parser.parse_args()

    model = load_scenario("paper-smsu").model  # the paper's leg, from the scenario file
    bits = open_loop_plan(model).bits
    exact = tail_solver(model)
    slow = tail_solver(model, time_limit=args.bonmin_limit)
    rng = np.random.default_rng(2026)
    methods = ["exact"] + ([] if args.skip_bonmin else ["bonmin"]) + (["cplex"] if cplex_available() else [])
    medians = {m: {} for m in methods}
    optimal = {m: {} for m in methods}
    timeouts = {m: 0 for m in methods}
    for n in SIZES:
        Tu = model.N - n
        xs = draw_estimates(model, bits, Tu, args.tails, rng)
        exact.solve(xs[0], Tu)  # build tables, compile: not timed
        best = []
        times = []
        for x in xs:
            t0 = time.perf_counter()
            r = exact.solve(x, Tu)
            times.append(time.perf_counter() - t0)
            best.append(r.cost)
        # the exact call is microseconds: time many repetitions for a stable median
        reps = []
        for x in xs:
            t0 = time.perf_counter()
            for _ in range(50):
                exact.solve(x, Tu)
            reps.append((time.perf_counter() - t0) / 50)
        medians["exact"][n] = statistics.median(reps)
        optimal["exact"][n] = 1.0
        for m in methods[1:]:
            if timeouts[m] >= 3:
                print(f"{m}: skipped at n = {n} after three time-outs", file=sys.stderr)
                continue
            ts, hits = [], 0
            for x, b in zip(xs, best, strict=True):
                r = slow.solve(x, Tu, method=m)
                ts.append(r.solve_time)
                if r.success and r.cost <= b * (1 + 1e-6) + 1e-9:
                    hits += 1
                if not r.proven_optimal:
                    timeouts[m] += 1
                    gap = (r.cost / b) if (r.success and b > 0) else float("inf")
                    print(f"{m}: n = {n} not proven optimal ({r.status}); cost {gap:.3g} x optimum", file=sys.stderr)
                if timeouts[m] >= 3:
                    break
            medians[m][n] = statistics.median(ts)
            optimal[m][n] = hits / len(ts)
            print(f"{m}: n = {n}: median {medians[m][n]:.4g} s, optimal {optimal[m][n]:.0%}", file=sys.stderr)

    xs = draw_estimates(model, bits, 16, 1000, rng)
    exact.solve_batch(xs, 16)
    batch = statistics.median([timed(lambda: exact.solve_batch(xs, 16)) for _ in range(20)])
    speedup = {}
    if "bonmin" in medians and 12 in medians["bonmin"]:
        speedup["bonmin_over_exact_n12"] = medians["bonmin"][12] / medians["exact"][12]
    if "cplex" in medians and 16 in medians["cplex"]:
        speedup["cplex_over_exact_n16"] = medians["cplex"][16] / medians["exact"][16]
    result = {
        **{m: {str(k): v for k, v in medians[m].items()} for m in ("exact", "bonmin", "cplex") if m in medians},
        "exact_batch_1000_n9": batch,
        "optimal_fraction": {m: {str(k): v for k, v in optimal[m].items()} for m in methods},
        "speedup": speedup,
    }
    if args.json:
        print(json.dumps(result))
    else:
        for m in methods:
            print(m.ljust(7), "  ".join(f"n={k}: {v * 1e6:9.1f} us" for k, v in medians[m].items()))
        print(f"exact batch of 1000 tails, n = 9: {batch * 1e3:.3f} ms")
        for k, v in speedup.items():
            print(f"{k}: {v:,.0f}x")


if __name__ == "__main__":
    main()
