"""Study: the interim decision on paper-tmsu-high (issue 17, item 6), confirmed by the closed loop.

    python bench/interim.py [--json] [--samples 100000] [--seeds 2]

Not a speed benchmark. Plans paper-tmsu-high for the closed loop (measurements (15, 17), one
update at 17), with and without the interim decision (``[planning] interim``), and runs
each plan's closed loop on the design model for ``--samples`` fresh draws per seed (filter,
table, exact tails): J + the mean tail residual at the update, with its standard error,
against the plan's predicted cost. Target (issue 17): predicted at most 1436, confirmed.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import closed_loop
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.controller.stats import mean_stderr
from onoff_cosim.orchestrator.config.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--seeds", type=int, default=2)
    args = ap.parse_args()
    model = load_scenario("paper-tmsu-high").model
    rows = []
    for interim in (True, False):
        t0 = time.perf_counter()
        p = plan(model, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop", interim=interim))
        row = {"interim": p.interim is not None, "plan_s": time.perf_counter() - t0, "predicted": p.predicted_cost}
        row["intervals"] = len(p.interim.choices) if p.interim is not None else 0
        for seed in range(args.seeds):
            draws = draw_noise(model, np.random.default_rng([17, seed]), args.samples)
            res = closed_loop(model, p.open_loop.bits, p.measurement_times, p.updates.times, draws, interim=p.interim)
            mean, se = mean_stderr(res.tail_residual[p.updates.times[-1]])
            row[f"seed {seed}"] = {"J + E[residual]": p.reduced_cost + mean, "stderr": se}
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for r in rows:
        seeds = [v for k, v in r.items() if k.startswith("seed")]
        checks = ", ".join(f"{v['J + E[residual]']:.2f} +- {v['stderr']:.2f}" for v in seeds)
        what = f"interim ({r['intervals']} intervals)" if r["interim"] else "single update"
        print(f"{what:24s} predicted {r['predicted']:.2f}; closed loop {checks}; planned in {r['plan_s']:.1f} s")


if __name__ == "__main__":
    main()
