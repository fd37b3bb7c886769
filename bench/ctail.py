"""Benchmark: the exported C tail solver (orchestrator/export/csrc/onoff_tail.c) against the
Python exact one (numba) on the same tails of paper-smsu, drawn as bench/tails.py draws them.

    python bench/ctail.py [--json] [--tails 400]

Prints, for n = 9, 16, 25 inputs, the median seconds a solve of each (the C one through
ctypes, its target computed beforehand; the Python one through TailSolver.solve) and
whether the two gave the same tails. The C table holds 12 inputs (a device's) or 20
(numba's). Target (issue 21): the C solve not slower than the Python exact one.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time

import numpy as np
from tails import draw_estimates

from onoff_cosim.controller.openloop import open_loop_plan
from onoff_cosim.controller.tails import tail_solver
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.export.tails import CTailSolver, build_tail_library

SIZES = (9, 16, 25)


def _median(fn, items) -> float:
    times = []
    for item in items:
        t0 = time.perf_counter()
        fn(item)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--tails", type=int, default=400)
    args = ap.parse_args(argv)
    model = load_scenario("paper-smsu").model
    bits, py, rng = open_loop_plan(model).bits, tail_solver(model), np.random.default_rng(0)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for table in (12, 20):
            c = CTailSolver(build_tail_library(tmp, table), model, table)
            for n in SIZES:
                Tu = model.N - n
                xs = draw_estimates(model, bits, Tu, args.tails, rng)
                rs = [py.target(x, Tu) for x in xs]
                c.solve_target(rs[0], Tu), py.solve(xs[0], Tu)  # tables built, kernels loaded
                same = all(
                    np.array_equal(c.solve_target(r, Tu)[0], py.solve(x, Tu).bits) for r, x in zip(rs, xs, strict=True)
                )
                out[f"table{table}_n{n}"] = {
                    "c_s": _median(lambda r, c=c, Tu=Tu: c.solve_target(r, Tu), rs),
                    "python_exact_s": _median(lambda x, Tu=Tu: py.solve(x, Tu), xs),
                    "same_tails": same,
                }
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
    else:
        for key, row in out.items():
            print(
                f"{key:>12}: C {row['c_s'] * 1e6:8.1f} us, Python exact {row['python_exact_s'] * 1e6:8.1f} us, "
                f"same tails {row['same_tails']}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
