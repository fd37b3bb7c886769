"""Benchmark: planning at long horizons (issue 11).

    python bench/horizon.py [--json] [--bonmin-limit 60] [--skip-bonmin]

For N in {25, 50, 100, 200} x a in {1, 3, 5} on paper-smsu with only [task] N and
[sensing] measurements changed, the wall time of `onoff-cosim schedule` in a fresh
process (imports and cached compiled kernels included, as a user waits for it), the
open loop's status and gap, and the measurement search's method, gap and time. Then
for the open loop at N = 50 and N = 100 the time Bonmin (and CPLEX, where the optional
package is installed) take on the same problem, and whether they reach the exact
solver's certified objective plus its gap.

Targets (issue 11, this 2-core machine): N = 100, a = 3 in at most 2 s end to end with
the open loop proven to the default gap; N = 200, a = 5 in at most 10 s; N = 25 no
slower than before (1.2 s measured end to end before the change).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HORIZONS = (25, 50, 100, 200)
COUNTS = (1, 3, 5)
CLI = [
    sys.executable,
    "-c",
    "import sys; from onoff_cosim.orchestrator.cli.main import main; sys.exit(main(sys.argv[1:]))",
]


def _scenario(folder: Path, N: int, a: int) -> Path:
    path = folder / f"horizon-{N}-{a}.toml"
    path.write_text(f'[scenario]\nextends = "paper-smsu"\n[task]\nN = {N}\n[sensing]\nmeasurements = {a}\n')
    return path


def schedule_row(folder: Path, N: int, a: int) -> dict:
    """One `schedule --json` in a fresh process, timed from the outside."""
    t0 = time.perf_counter()
    command = CLI + ["schedule", str(_scenario(folder, N, a)), "--json", "--replan"]  # plan, never the cache
    proc = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"N": N, "a": a, "wall_s": wall, "error": proc.stderr.strip()[-400:]}
    out = json.loads(proc.stdout)
    ol, ms = out["open_loop"], out["measurements"]
    return {
        "N": N,
        "a": a,
        "wall_s": wall,
        "open_loop": {k: ol[k] for k in ("status", "gap", "gap_limit", "proven", "solve_s")},
        "measurements": {k: ms[k] for k in ("search", "gap", "search_s", "searched_times")},
        "updates": out["updates"]["times"],
    }


def open_loop_rows(N: int, *, bonmin_limit: float, skip_bonmin: bool) -> dict:
    """The open loop of eq. (17) at N by the certified exact search, Bonmin and CPLEX."""
    import numpy as np

    from onoff_cosim.controller import _tail_cplex
    from onoff_cosim.controller.openloop import open_loop_plan
    from onoff_cosim.controller.tails import tail_solver
    from onoff_cosim.orchestrator.config.scenario import load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        model = load_scenario(_scenario(Path(tmp), N, 1)).model
    t0 = time.perf_counter()
    exact = open_loop_plan(model)
    row = {"exact": {"wall_s": time.perf_counter() - t0, "objective": exact.objective, "gap": exact.gap}}
    target = exact.lower_bound + exact.gap_limit  # the certified bound plus the gap asked for
    solver = tail_solver(model)
    G, r = solver.columns(0), solver.target(model.x0, 0)
    backends = [] if skip_bonmin else ["bonmin"]
    if _tail_cplex.available():
        backends.append("cplex")
    for name in backends:
        if name == "bonmin":
            from onoff_cosim.controller._tail_bonmin import BonminTail

            backend = BonminTail(G, time_limit=bonmin_limit)
        else:
            backend = _tail_cplex.CplexTail(G, time_limit=bonmin_limit)
        bits, cost, proven, status, elapsed = backend.solve(r)
        cost = float(np.sum((G.T @ bits - r) ** 2)) if bits is not None else float("inf")
        row[name] = {
            "wall_s": elapsed,
            "objective": cost,
            "status": status,
            "reached_exact_gap": bool(cost <= target),
            "speedup_of_exact": elapsed / row["exact"]["wall_s"],
        }
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--bonmin-limit", type=float, default=60.0, help="seconds per Bonmin/CPLEX solve (default 60)")
    parser.add_argument("--skip-bonmin", action="store_true", help="leave Bonmin out (CPLEX still runs if installed)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        schedule_row(Path(tmp), 25, 1)  # warm the compiled kernels' on-disk cache
        rows = [schedule_row(Path(tmp), N, a) for N in HORIZONS for a in COUNTS]
    open_loop = {
        str(N): open_loop_rows(N, bonmin_limit=args.bonmin_limit, skip_bonmin=args.skip_bonmin) for N in (50, 100)
    }
    result = {"schedule": rows, "open_loop": open_loop}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for row in rows:
            if "error" in row:
                print(f"N={row['N']:3d} a={row['a']}  {row['wall_s']:6.2f} s  ERROR {row['error']}")
                continue
            ol, ms = row["open_loop"], row["measurements"]
            print(
                f"N={row['N']:3d} a={row['a']}  {row['wall_s']:6.2f} s  open loop {ol['status']} gap {ol['gap']:.2e}"
                f"  times {ms['search']} gap {ms['gap']:.1e} ({ms['search_s']:.3f} s)"
            )
        for N, row in open_loop.items():
            print(f"open loop N={N}: " + ", ".join(f"{k} {v['wall_s']:.3g} s" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
