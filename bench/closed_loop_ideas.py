"""Study: ideas beyond the paper for TMSU-high with two measurements (issue 12, item 3).

    python bench/closed_loop_ideas.py [--json] [--samples 1500] [--draws 300]

Not a speed benchmark: it measures what two ideas would gain over the closed-loop plan
(measure at (15, 17), update at 17, the nominal sequence chosen for it), on the design
model, and prints the floor no causal policy with two measurements can beat.

* ``adaptive second time``: after the measurement at T1, choose T2 from the estimate,
  by J(T1, T2) + E[rho(xhat(T2)) | xhat(T1)] (J does not depend on the estimate; the
  estimate at T2 is the prediction plus K times the innovation).
* ``inputs between``: after the measurement at T1, choose the inputs T1..T2-1 for the
  expected residual after the measurement at T2, instead of the nominal ones (with the
  single update's nominal prefix; ``controller/interim.py`` makes it a plan's interim
  decision, its prefix chosen for it too: bench/interim.py).

Each conditional expectation is estimated with ``draws`` innovations; the choice uses one
half of them and the evaluation the other half, so the gain is not biased by the choice.
Gains are paired against the plan on the same estimates, with their standard errors.
"""

from __future__ import annotations

import argparse
import itertools
import json

import numpy as np

from onoff_cosim.controller.kalman import covariance_history, gain
from onoff_cosim.controller.noise import gaussian
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.controller.stats import mean_stderr
from onoff_cosim.controller.tails import tail_solver
from onoff_cosim.controller.updates import estimate_distribution
from onoff_cosim.orchestrator.config.scenario import load_scenario


def _estimates_at(model, bits, T1: int, samples: int, rng) -> np.ndarray:
    """Draws of the estimate right after the measurement at T1 (no earlier update)."""
    mean, cov = estimate_distribution(model, bits, (T1,), T1)
    return mean + gaussian(rng, cov, (samples,))


def _residuals(model, solver, x1, inputs, T1: int, T2: int, z) -> tuple[np.ndarray, np.ndarray]:
    """E[rho(xhat(T2)) | xhat(T1)] for each estimate, from the two halves of the innovations z."""
    prior = covariance_history(model, (T1,)).prior[T2]
    K = gain(prior, model.C, model.R)[:, 0]
    S = float((model.C @ prior @ model.C.T + model.R)[0, 0])
    x = x1.copy()
    for k in range(T1, T2):
        x = x @ model.A.T + model.B[:, 0] * inputs[k - T1]
    xs = x[:, None, :] + np.sqrt(S) * z[..., None] * K
    rho = solver.solve_batch(xs.reshape(-1, x.shape[1]), T2).costs.reshape(z.shape)
    half = z.shape[1] // 2
    return rho[:, :half].mean(axis=1), rho[:, half:].mean(axis=1)


def _paired(chosen: np.ndarray, base: np.ndarray) -> dict:
    d = chosen - base
    return dict(zip(("gain", "stderr"), mean_stderr(d), strict=True))


def adaptive_second_time(model, p, solver, x1, z) -> dict:
    T1, T2 = p.measurement_times
    u = model.inputs(p.open_loop.bits)
    later = range(T1 + 1, model.N)
    rows = {t: _residuals(model, solver, x1, u[T1:t], T1, t, z) for t in later}
    J = {t: reduced_objective(model, (T1, t)) for t in later}
    choose = np.array([J[t] + rows[t][0] for t in later])
    value = np.array([J[t] + rows[t][1] for t in later])
    pick = np.argmin(choose, axis=0)
    chosen = value[pick, np.arange(x1.shape[0])]
    counts = np.bincount(pick, minlength=len(later))
    return {
        **_paired(chosen, J[T2] + rows[T2][1]),
        "T2_chosen": {t: int(c) for t, c in zip(later, counts, strict=True)},
    }


def inputs_between(model, p, solver, x1, z) -> dict:
    T1, T2 = p.measurement_times
    levels = np.asarray(model.levels, dtype=float)
    options = list(itertools.product((0, 1), repeat=T2 - T1))
    rows = [_residuals(model, solver, x1, levels[list(o)], T1, T2, z) for o in options]
    nominal = options.index(tuple(int(b) for b in p.open_loop.bits[T1:T2]))
    choose, value = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    chosen = value[np.argmin(choose, axis=0), np.arange(x1.shape[0])]
    return _paired(chosen, value[nominal])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--samples", type=int, default=1500, help="estimates after the first measurement")
    ap.add_argument("--draws", type=int, default=300, help="innovations per estimate (half choose, half evaluate)")
    args = ap.parse_args()
    model = load_scenario("paper-tmsu-high").model
    settings = PlanningSettings(objective="closed-loop", interim=False)  # the ideas against the single update
    p = plan(model, Sensing(2, update_policy="single"), settings)
    solver = tail_solver(model)
    rng = np.random.default_rng(5)
    x1 = _estimates_at(model, p.open_loop.bits, p.measurement_times[0], args.samples, rng)
    z = rng.standard_normal((args.samples, args.draws))
    floor = p.floor
    out = {
        "plan": {"times": list(p.measurement_times), "predicted": p.predicted_cost},
        "floor": {"value": floor.value, "times": list(floor.times)},
        "adaptive_second_time": adaptive_second_time(model, p, solver, x1, z),
        "inputs_between": inputs_between(model, p, solver, x1, z),
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"plan {tuple(p.measurement_times)}: predicted {p.predicted_cost:.1f}; floor {floor.value:.1f}")
    for key in ("adaptive_second_time", "inputs_between"):
        print(f"{key:22s} {out[key]['gain']:+.2f} +- {out[key]['stderr']:.2f}")


if __name__ == "__main__":
    main()
