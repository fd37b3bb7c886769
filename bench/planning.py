"""Benchmark: the closed-loop planner against `schedule paper-smsu` (issues 17 and 30).

    python bench/planning.py [--json] [--timeout 600] [--repeat 3] [--family 12] [--family-seed 1]

Each case is `onoff-cosim schedule SCENARIO --json --replan` in a fresh process with its own
empty plan cache (ONOFF_COSIM_CACHE in a temporary folder: the plan cache never answers), timed
from the outside with a timeout: paper-smsu (the reference, the paper objective),
paper-tmsu-high with the closed-loop objective, the leg at N = 100 with a = 3 planned for the
closed loop, the DC-motor stage of bench/scenarios/dc-motor.toml (N = 40, a = 2, a slow pole),
and two plants of kinds not in the repository: a DC motor stage with a faster pole (tau =
0.05 s) and W on the angle (N = 40, a = 2), and a 3-state hot plate (heater -> plate ->
lagging sensor, N = 40, a = 1). For each: wall time, its ratio to the reference, sets bounded
and scored, predicted cost, the closed-loop floor and floor / predicted.

Then a seeded family of generated plants (:mod:`onoff_cosim.controller.family`: 2-4 states,
stable, marginal and unstable poles, reachable and unreachable targets, W, Q and R over
decades), each written as a scenario file and planned the same way, once: per plant its
ratio to the reference's median, then the median and worst ratio, and any exit other than 0
or a clear refusal (2), or a traceback, counted as a failure.

Targets (issues 17 and 30, this 2-core machine): the DC motor at most 6x the reference,
paper-tmsu-high at most 2x, N = 100 with a = 3 under 20 s; each hand plant at most 6x with a
floor at least 20 % of its predicted cost; the family's median at most 6x, worst at most 20x,
no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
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


#: A DC motor stage with a faster pole than the bench one: d(theta)/dt = omega, d(omega)/dt =
#: -omega / tau + K u / tau, tau = 0.05 s, K = 2 rad/s/V, zero-order hold at Ts = 10 ms; W on the angle.
FAST_MOTOR = """[scenario]
description = "DC motor stage, tau = 0.05 s, W on the angle, two samples over 0.4 s"
[model]
Ts = 0.01
A = [[1.0, 0.009063462346100908], [0.0, 0.8187307530779818]]
B = [0.0018730753077981861, 0.3625384938440363]
C = [[1.0, 0.0]]
[input]
levels = [0.0, 12.0]
[noise]
Q = 1.0
R = 1e-4
P0 = [[1e-4, 0.0], [0.0, 0.25]]
[task]
N = 40
xd = [3.0, 0.0]
W = [[100.0, 0.0], [0.0, 1e-4]]
[sensing]
measurements = 2
[planning]
objective = "closed-loop"
"""

#: A hot plate: heater -> plate (time constants 20 s and 60 s, 200 s loss to ambient) -> a
#: sensor lagging by 15 s, temperatures above ambient, heater 0/1 (0.5 K/s ON), Ts = 2 s.
HOT_PLATE = """[scenario]
description = "hot plate: heater -> plate -> lagging sensor, Ts = 2 s, one sample over 80 s"
[model]
Ts = 2.0
A = [[0.906374802770256, 0.09314829342467691, 0.0], [0.03104943114155897, 0.9591588357109062, 0.0],
     [0.0020273678099939677, 0.12217035675624191, 0.8751733190429475]]
B = [0.9521487657996774, 0.015896793502237327, 0.000691534927282577]
C = [[0.0, 0.0, 1.0]]
[input]
levels = [0.0, 1.0]
[noise]
Q = 0.01
R = 0.01
P0 = [[0.25, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, 0.25]]
[task]
N = 40
xd = [0.0, 4.0, 0.0]
W = [[1e-4, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1e-4]]
[sensing]
measurements = 1
[planning]
objective = "closed-loop"
[plant.map]
state = ["heater", "plate", "sensor"]
initial_state = ["heater0", "plate0", "sensor0"]
measured = ["sensor"]
"""


def _cases(folder: Path) -> dict:
    (folder / "motor-fast.toml").write_text(FAST_MOTOR)
    (folder / "hot-plate.toml").write_text(HOT_PLATE)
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
        "fast DC motor N = 40, a = 2 (hand)": [str(folder / "motor-fast.toml")],
        "hot plate 3 states N = 40, a = 1 (hand)": [str(folder / "hot-plate.toml")],
    }


def _family(folder: Path, seed: int, count: int) -> dict:
    """The generated plants as scenario files in ``folder``: {name: argv}."""
    if count <= 0:
        return {}
    from onoff_cosim.controller.family import plant_family, scenario_text

    cases = {}
    for name, tables in plant_family(seed, count):
        path = folder / f"{name}.toml"
        path.write_text(scenario_text(tables))
        cases[name] = [str(path)]
    return cases


def _row(name: str, argv: list[str], timeout: float, cache: Path) -> dict:
    t0 = time.perf_counter()
    env = {**os.environ, "ONOFF_COSIM_CACHE": str(cache / name.replace(" ", "_").replace("/", "_"))}
    try:
        proc = subprocess.run(
            CLI + ["schedule", *argv, "--json", "--replan"], capture_output=True, text=True, timeout=timeout, env=env
        )
    except subprocess.TimeoutExpired:
        return {"case": name, "wall_s": None, "status": f"timeout after {timeout:g} s"}
    wall = time.perf_counter() - t0
    if "Traceback" in proc.stderr:
        return {"case": name, "wall_s": wall, "status": f"traceback: {proc.stderr.strip()[-300:]}"}
    if proc.returncode == 2:
        return {"case": name, "wall_s": wall, "status": f"refused: {proc.stderr.strip()[-200:]}"}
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
        "floor_share": None if floor is None or not predicted else floor / predicted,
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


def _print(rows: list[dict]) -> None:
    head = f"{'case':42} {'wall':>8} {'x ref':>6} {'bounded':>7} {'scored':>6} {'predicted':>10} {'floor':>10}"
    print(head + f" {'fl/pred':>7}  status")
    for r in rows:
        fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
        cells = [fmt(r["wall_s"], "8.2f"), fmt(r.get("ratio"), "6.1f"), fmt(r.get("sets_bounded"), "7d")]
        cells += [fmt(r.get("sets_scored"), "6d")]
        cells += [fmt(r.get("predicted"), "10.4g"), fmt(r.get("floor"), "10.4g"), fmt(r.get("floor_share"), "7.0%")]
        print(f"{r['case']:42} {' '.join(cells)}  {r['status']}")


def _summary(family: list[dict]) -> dict:
    ratios = [r["ratio"] for r in family if r.get("ratio") is not None and r["status"] == "ok"]
    shares = [r["floor_share"] for r in family if r.get("floor_share") is not None]
    failed = [r["case"] for r in family if r["status"] != "ok" and not r["status"].startswith("refused")]
    return {
        "members": len(family),
        "planned": len(ratios),
        "refused": sum(r["status"].startswith("refused") for r in family),
        "failed": failed,
        "median_ratio": statistics.median(ratios) if ratios else None,
        "worst_ratio": max(ratios) if ratios else None,
        "least_floor_share": min(shares) if shares else None,
        "below_20_percent": [r["case"] for r in family if (r.get("floor_share") or 1.0) < 0.2],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds a case may take (default 600)")
    parser.add_argument(
        "--repeat", type=int, default=3, help="rounds over all cases; each wall time is the median (default 3)"
    )
    parser.add_argument("--family", type=int, default=12, help="generated plants, each planned once (default 12)")
    parser.add_argument("--family-seed", type=int, default=1, help="the family's seed (default 1)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder, cache = Path(tmp), Path(tmp) / "cache"
        for warm in (["paper-smsu"], ["paper-tmsu-high", "--objective", "closed-loop"]):  # compile once
            subprocess.run(CLI + ["schedule", *warm, "--json", "--replan"], capture_output=True)
        cases = _cases(folder)
        rounds = [
            [_row(name, argv, args.timeout, cache) for name, argv in cases.items()] for _ in range(max(1, args.repeat))
        ]
        family = [
            _row(name, argv, args.timeout, cache)
            for name, argv in _family(folder, args.family_seed, args.family).items()
        ]
        family_ref = _row("paper-smsu (reference, after the family)", ["paper-smsu"], args.timeout, cache)
    rows = [_median_row(list(runs)) for runs in zip(*rounds, strict=True)]
    refs = [w for w in rows[0]["walls_s"] if w is not None]
    refs += [family_ref["wall_s"]] if family_ref["wall_s"] else []
    ref = statistics.median(refs) if refs else None
    for row in rows + family + [family_ref]:
        row["ratio"] = None if row["wall_s"] is None or not ref else row["wall_s"] / ref
    summary = {"reference_s": ref, "reference_walls_s": refs, **_summary(family)}
    if args.json:
        print(json.dumps({"rows": rows, "family": family, "family_summary": summary}))
        return
    _print(rows)
    print()
    _print(family + [family_ref])
    print()
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
