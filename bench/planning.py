"""Benchmark: the closed-loop planner against `schedule paper-smsu` (issue 17).

    python bench/planning.py [--json] [--timeout 600] [--repeat 3]

Each case is `onoff-cosim schedule SCENARIO --json --replan` in a fresh process (so the
plan cache never answers), timed from the outside with a timeout: paper-smsu (the
reference, the paper objective), paper-tmsu-high with the closed-loop objective, the
leg at N = 100 with a = 3 planned for the closed loop, and the DC-motor stage of
bench/scenarios/dc-motor.toml (N = 40, a = 2, a slow pole). For each: wall time, its
ratio to the reference, sets bounded and scored, predicted cost, the closed-loop floor and the gap
(predicted - floor) / predicted.

Targets (issue 17, this 2-core machine): the DC motor at most 6x the reference,
paper-tmsu-high at most 2x, N = 100 with a = 3 under 20 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [
    sys.executable,
    "-c",
    "import sys; from onoff_cosim.orchestrator.cli.main import main; sys.exit(main(sys.argv[1:]))",
]
HERE = Path(__file__).parent


def _cases(folder: Path) -> dict:
    n100 = folder / "leg-100-3.toml"
    n100.write_text(
        '[scenario]\nextends = "paper-smsu"\n[task]\nN = 100\n[sensing]\nmeasurements = 3\n'
        '[planning]\nobjective = "closed-loop"\n'
    )
    return {
        "paper-smsu (reference)": ["paper-smsu"],
        "paper-tmsu-high, closed-loop": ["paper-tmsu-high", "--objective", "closed-loop"],
        "leg N = 100, a = 3, closed-loop": [str(n100)],
        "DC motor N = 40, a = 2, closed-loop": [str(HERE / "scenarios" / "dc-motor.toml")],
    }


def _row(name: str, argv: list[str], timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            CLI + ["schedule", *argv, "--json", "--replan"], capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return {"case": name, "wall_s": None, "status": f"timeout after {timeout:g} s"}
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"case": name, "wall_s": wall, "status": f"exit {proc.returncode}: {proc.stderr.strip()[-300:]}"}
    out = json.loads(proc.stdout)
    floor = (out.get("closed_loop_floor") or {}).get("value")
    predicted = out["predicted_cost"]
    return {
        "case": name,
        "wall_s": wall,
        "status": "ok",
        "times": out["measurements"]["times"],
        "sets_bounded": _bounded(out["measurements"]["search_message"]),
        "sets_scored": _scored(out["measurements"]["search_message"]),
        "predicted": predicted,
        "floor": floor,
        "gap": None if floor is None else (predicted - floor) / predicted,
    }


def _median_row(runs: list[dict]) -> dict:
    """One case over the rounds (interleaved, so that a noisy spell hits every case): the
    median wall time, the rest from the last run (planning is deterministic)."""
    walls = [r["wall_s"] for r in runs if r["wall_s"] is not None and r["status"] == "ok"]
    row = dict(runs[-1])
    row["wall_s"] = statistics.median(walls) if len(walls) == len(runs) else row["wall_s"]
    row["walls_s"] = [r["wall_s"] for r in runs]
    return row


def _scored(message: str) -> int | None:
    """Sets scored exactly, from the search message ("J-ordered, 759 sets bounded, 13 scored")."""
    words = message.replace(",", " ").replace(";", " ").split()
    return int(words[words.index("scored") - 1]) if "scored" in words else None


def _bounded(message: str) -> int | None:
    words = message.replace(",", " ").replace(";", " ").split()
    return int(words[words.index("bounded") - 2]) if "bounded" in words else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds a case may take (default 600)")
    parser.add_argument(
        "--repeat", type=int, default=3, help="rounds over all cases; each wall time is the median (default 3)"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for warm in (["paper-smsu"], ["paper-tmsu-high", "--objective", "closed-loop"]):  # compile once
            subprocess.run(CLI + ["schedule", *warm, "--json", "--replan"], capture_output=True)
        cases = _cases(Path(tmp))
        rounds = [[_row(name, argv, args.timeout) for name, argv in cases.items()] for _ in range(max(1, args.repeat))]
    rows = [_median_row(list(runs)) for runs in zip(*rounds, strict=True)]
    ref = rows[0]["wall_s"]
    for row in rows:
        row["ratio"] = None if row["wall_s"] is None or not ref else row["wall_s"] / ref
    if args.json:
        print(json.dumps({"rows": rows}))
        return
    head = (
        f"{'case':38} {'wall':>8} {'x ref':>6} {'bounded':>7} {'scored':>6} {'predicted':>10} {'floor':>10} {'gap':>7}"
    )
    print(head + "  status")
    for r in rows:
        fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
        cells = [fmt(r["wall_s"], "8.2f"), fmt(r.get("ratio"), "6.1f"), fmt(r.get("sets_bounded"), "7d")]
        cells += [fmt(r.get("sets_scored"), "6d")]
        cells += [fmt(r.get("predicted"), "10.4g"), fmt(r.get("floor"), "10.4g"), fmt(r.get("gap"), "7.2%")]
        print(f"{r['case']:38} {' '.join(cells)}  {r['status']}")


if __name__ == "__main__":
    main()
