"""Section V as commands: brute force (Fig. 6), the energy trade-off, the choice of nominal sequence."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from itertools import combinations

import numpy as np

from onoff_cosim.controller.model import DesignModel
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.online import closed_loop, closed_loop_grid
from onoff_cosim.controller.openloop import open_loop_plan
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.controller.stats import mean_stderr
from onoff_cosim.controller.switching import switch_ons, switching_energy

__all__ = ["BruteForce", "PairedCheck", "bruteforce", "confirm_best", "energy_tradeoff", "paired_check"]


@dataclass(frozen=True)
class BruteForce:
    """Mean closed-loop cost of every (measurement times, update times) on common draws."""

    grid: dict  # (times, updates) -> (mean, stderr)
    best: tuple
    best_mean: float
    best_stderr: float
    ip_solved: int
    samples: int
    wall_s: float

    def to_json(self) -> dict:
        return {
            "best": {
                "times_measure": list(self.best[0]),
                "times_update": list(self.best[1]),
                "mean_cost": self.best_mean,
                "stderr": self.best_stderr,
            },
            "ip_solved": self.ip_solved,
            "samples": self.samples,
            "wall_s": self.wall_s,
            "grid": [
                {"times_measure": list(t), "times_update": list(u), "mean_cost": m, "stderr": s}
                for (t, u), (m, s) in self.grid.items()
            ],
        }


def _update_choices(times: tuple[int, ...], N: int, multiple: bool):
    """Update times the enumeration covers: one update anywhere from the last measurement
    to N-1, or (multiple) one update right after each measurement with the last anywhere."""
    last = times[-1]
    for Tu in range(last, N):
        if multiple and len(times) > 1:
            yield tuple(times[:-1]) + (Tu,)
        else:
            yield (Tu,)


def bruteforce(
    model: DesignModel, a: int, *, samples: int = 1000, seed: int = 0, multiple: bool = False, bits=None, progress=None
) -> BruteForce:
    """The complete enumeration the paper compares against (Fig. 6, Table I).

    Every set of ``a`` measurement times and every update time at or after the last
    measurement (with ``multiple``, also an update after each earlier measurement) is
    simulated in closed loop on the design model over the same ``samples`` draws, with
    every tail solved exactly (:func:`closed_loop_grid`: the runs :func:`closed_loop` makes,
    each shared prefix once). The integer programs solved are counted (plus one for the
    open-loop plan). ``progress(text)``, if given, is told each grid point done (with the
    step the grid has reached and an estimate of the time left, :class:`_GridProgress`).
    """
    t0 = time.perf_counter()
    bits = open_loop_plan(model).bits if bits is None else bits
    draws = draw_noise(model, np.random.default_rng(seed), samples)
    sets = list(combinations(range(model.N), a))
    points = {times: list(_update_choices(times, model.N, multiple)) for times in sets}
    grid = {(times, ups): None for times, choices in points.items() for ups in choices}  # the order they are listed
    ip = 1
    track = _GridProgress(model.N, grid, samples, "grid point", progress)
    for (times, ups), cost, solved in closed_loop_grid(model, bits, grid, draws):
        grid[(times, ups)] = mean_stderr(cost)
        ip += solved
        track.done((times, ups))
    key = min(grid, key=lambda k: grid[k][0])
    return BruteForce(grid, key, grid[key][0], grid[key][1], ip, samples, time.perf_counter() - t0)


class _GridProgress:
    """What :func:`closed_loop_grid` has done, as a line of text for ``say``: the points done of
    all, the step reached, and an estimate of the time left once it can be made.

    The grid steps every schedule prefix breadth first and yields a schedule when its last
    event is done, so a point ending at step k means every step up to k is done. Nearly all
    of the time is the exact tails of eq. (7): at step k one a distinct prefix updated there,
    for each of the S samples, and a tail's search shrinks steeply with its length N - k (on
    a 40-step buck converter about 1.7 times a step). So the estimate takes the time a tail
    row took at the last step done, c, and the ratio r (at most 1) a step by which that time
    fell since the second step with rows (a geometric mean: one step's time is noisy on a
    loaded machine), and adds up ``rows(j) c r^(j - k)`` over the steps j still to come; it is
    said from the third step with rows (the first one's time holds the kernels' warming up)."""

    def __init__(self, N: int, schedules, samples: int, what: str, say):
        self.N, self.samples, self.what, self.say = N, samples, what, say
        self.total, self.count = len(schedules), 0
        self.last = {}
        for times, ups in schedules:
            events = sorted({*times, *ups})
            self.last[(tuple(times), tuple(ups))] = max(events) if events else -1
        if say is None:
            return
        prefixes: set = set()
        for times, ups in schedules:
            for k in ups:  # the branch updated at k: the events of this schedule up to k
                prefixes.add((k, tuple(t for t in times if t <= k), tuple(u for u in ups if u <= k)))
        self.rows = np.zeros(N + 1)
        for k, _, _ in prefixes:
            self.rows[k] += samples
        self.reached, self.t_reached, self.costs = -1, time.perf_counter(), []

    def done(self, point) -> None:
        self.count += 1
        if self.say is None:
            return
        k = self.last[point]
        now = time.perf_counter()
        if k > self.reached:  # steps reached+1 .. k done since the last point
            rows = self.rows[self.reached + 1 : k + 1].sum()
            if rows:
                self.costs.append((now - self.t_reached) / rows)
            self.reached, self.t_reached = k, now
        text = f"{self.what} {self.count} of {self.total} ({self.samples} samples each), step {k + 1} of {self.N}"
        left = self._left(k)
        if left is not None:
            text += f", {_duration(left)} left"
        self.say(text)

    def _left(self, k: int) -> float | None:
        ahead = self.rows[k + 1 :]
        if len(self.costs) < 3 or not ahead.any():
            return None
        c, first = self.costs[-1], self.costs[1]  # costs[0] holds the warming up
        r = min(1.0, (c / first) ** (1 / (len(self.costs) - 2))) if first > 0 else 1.0
        return float(np.sum(ahead * c * r ** np.arange(1, len(ahead) + 1)))


def _duration(seconds: float) -> str:
    if seconds < 1:
        return "under 1 s"
    return f"about {seconds:.0f} s" if seconds < 120 else f"about {seconds / 60:.0f} min"


@dataclass(frozen=True)
class PairedCheck:
    """Closed-loop costs of a few (measurement, update) points on the same fresh draws.

    ``mean[i]``/``stderr[i]`` per point, and ``difference[i]``/``difference_stderr[i]`` of
    point i minus the ``reference`` point, sample by sample (paired: the common draws cancel
    most of the variance, so a difference is resolved far below either standard error).
    """

    points: tuple  # ((times, updates), ...)
    reference: tuple
    mean: np.ndarray
    stderr: np.ndarray
    difference: np.ndarray
    difference_stderr: np.ndarray
    samples: int
    seed: list

    @property
    def best(self) -> int:
        return int(np.argmin(self.mean))

    def significant(self, i: int, z: float = 2.0) -> bool:
        """Whether point i is better than the reference by more than ``z`` paired standard errors."""
        return bool(self.difference[i] + z * self.difference_stderr[i] < 0)

    def row(self, i: int) -> dict:
        times, ups = self.points[i]
        return {
            "times_measure": list(times),
            "times_update": list(ups),
            "mean_cost": float(self.mean[i]),
            "stderr": float(self.stderr[i]),
            "difference_to_reference": float(self.difference[i]),
            "difference_stderr": float(self.difference_stderr[i]),
        }

    def to_json(self) -> dict:
        b = self.best
        return {
            "best": {**self.row(b), "significantly_better": self.significant(b)},
            "reference": self.row(self.points.index(self.reference)),
            "points": [self.row(i) for i in range(len(self.points))],
            "samples": self.samples,
            "seed": self.seed,
        }


def paired_check(
    model: DesignModel, bits, points, reference, *, samples: int = 40000, seed=(0, 1), progress=None
) -> PairedCheck:
    """Re-run ``points`` (and ``reference``) in closed loop on ``samples`` common fresh draws.

    A grid searched on a few draws picks its best partly by chance (the smallest of many
    noisy means is biased low); fresh draws, independent of those the grid used, give the
    chosen points an unbiased mean, and common draws give their paired differences.
    ``progress(text)``, if given, is told each point done (:class:`_GridProgress`).
    """
    points = tuple(dict.fromkeys([*map(_point, points), _point(reference)]))
    draws = draw_noise(model, np.random.default_rng(list(seed)), samples)
    track = _GridProgress(model.N, points, samples, "checking point", progress)
    cost = {}
    for point, c, _ in closed_loop_grid(model, bits, points, draws):
        cost[point] = c
        track.done(point)
    costs = np.array([cost[point] for point in points])
    d = costs - costs[points.index(_point(reference))]
    return PairedCheck(
        points,
        _point(reference),
        *mean_stderr(costs, axis=1),
        *mean_stderr(d, axis=1),
        samples,
        list(seed),
    )


def _point(p) -> tuple:
    times, ups = p
    return tuple(int(t) for t in times), tuple(int(u) for u in ups)


def confirm_best(bf: BruteForce, model: DesignModel, bits, reference, *, top: int = 5, **kw) -> PairedCheck:
    """The ``top`` grid points of a brute force and ``reference`` again, by :func:`paired_check`."""
    ranked = sorted(bf.grid, key=lambda k: bf.grid[k][0])[:top]
    return paired_check(model, bits, ranked, reference, **kw)


def _mean_cost(cost: np.ndarray) -> dict:
    mean, stderr = mean_stderr(cost)
    return {"mean_cost": mean, "stderr": stderr}


def _energy_aware_rows(
    model, weights, draws, *, samples, settings: PlanningSettings, policy, planner, say
) -> list[dict]:
    """Eq. (23) for each weight: the energy-aware open loop's switches and nominal error, and
    the closed loop with one measurement on that nominal sequence, its measurement and
    update times planned for ``settings.objective`` (the user's, not always the paper's)."""
    act = settings.actuation_of(model)
    rows = []
    for i, lam in enumerate(weights):
        stage = f"energy weight {i + 1} of {len(weights)} ({lam:g} per J)"
        say(f"{stage}: the open loop of eq. (23)")
        ol = open_loop_plan(model, energy_weight=lam, actuation=act)
        weighted = replace(settings, energy_weight=lam, samples=min(samples, 1000))
        say(f"{stage}: planning a = 1")
        p = planner(Sensing(1, update_policy=policy), weighted, lambda t, stage=stage: say(f"{stage}: planning, {t}"))
        say(f"{stage}: closed loop, {samples} samples")
        res = closed_loop(model, ol.bits, p.measurement_times, p.updates.times, draws)
        ons = switch_ons(res.bits)
        rows.append(
            {
                "energy_weight": lam,
                "objective": settings.objective,
                "open_loop_switches": ol.switches,
                "open_loop_transitions": ol.transitions,
                "open_loop_actuator_J": float(act.energy(ol.bits)),
                "nominal_cost": ol.nominal_cost,
                **_mean_cost(res.cost),
                "mean_switches": float(ons.mean()),
                "mean_actuator_J": float(np.mean(act.energy(res.bits))),
            }
        )
    return rows


def _sensing_rows(
    model, measurements, draws, *, samples, settings, sensor_J, policy, objective, planner, given, say
) -> list[dict]:
    """For a = 0, 1, ... measurements: the expected error against the energy of a motion,
    each a planned with ``objective`` (its nominal sequence too, for the closed-loop one)."""
    act = settings.actuation_of(model)
    base = open_loop_plan(model).bits
    rows = []
    measurements = list(measurements)
    for i, a in enumerate(measurements):
        stage = f"energy vs error {i + 1} of {len(measurements)} (a = {a})"
        settings = PlanningSettings(objective=objective, samples=min(samples, 1000))
        if a and a not in given:
            say(f"{stage}: planning")
        sub = lambda t, stage=stage: say(f"{stage}: planning, {t}")  # noqa: E731
        p = given.get(a) or (planner(Sensing(a, update_policy=policy), settings, sub) if a else None)
        say(f"{stage}: closed loop, {samples} samples")
        times = p.measurement_times if p else ()
        ups = p.updates.times if p else ()
        bits, interim, aims = (p.open_loop.bits, p.interim, p.aims) if p else (base, None, None)
        res = closed_loop(model, bits, times, ups, draws, interim=interim, aims=aims)
        actuator = float(np.mean(act.energy(res.bits)))
        rows.append(
            {
                "measurements": a,
                "objective": objective,
                "times_measure": list(times),
                "times_update": list(ups),
                "reduced_cost": reduced_objective(model, times),
                **_mean_cost(res.cost),
                "sensor_J": a * sensor_J,
                "actuator_J": actuator,
                "total_J": a * sensor_J + actuator,
                "plan_file": a in given,
            }
        )
    for row in rows:
        row["pareto_optimal"] = not any(
            o["total_J"] <= row["total_J"] and o["mean_cost"] < row["mean_cost"] and o is not row for o in rows
        )
    return rows


def energy_tradeoff(
    model: DesignModel,
    *,
    weights=(0.0, 1e5, 1e6, 3e6, 1e7, 1e8),
    measurements=range(6),
    samples: int = 2000,
    seed: int = 0,
    C_act: float = 1e-9,
    sensor_J: float = 5e-7,
    policy: str = "auto",
    objective: str = "closed-loop",
    settings: PlanningSettings | None = None,
    table_objective: str = "paper",
    planner=None,
    given_plans: dict | None = None,
    progress=None,
) -> dict:
    """Two studies of energy.

    * The energy-aware open-loop plan (eq. 23) for each ``weight``: the plan's
      switches and nominal error, and the closed-loop mean cost and OFF-to-ON
      switches of the single-measurement controller built on it (the paper: about
      6 switchings down to 2 for about 5 % more error).
    * Beyond the paper, which left sensor energy out of its objective: for a = 0..5
      measurements, the expected error against the total energy of a motion
      (sensor samples plus the actuator's, by ``settings``' actuation: 1/2 C V^2 per
      OFF-to-ON switch by default, or a power while ON), each
      planned for ``objective`` (default the closed-loop cost, so that a measurement
      more never costs error; the reduced objective's times did: 363.7 at a = 4 against
      334.4 at a = 3).
    Monte Carlo on the design model with common draws. ``planner(sensing, settings, say)`` makes
    each plan, telling ``say(text)`` what it does (default: :func:`plan` on ``model``; the
    command's goes through the plan cache);
    ``given_plans`` ``{a: plan}`` replaces the energy-vs-error row's plan of those a (``energy --plan``).
    ``progress(text)``, if given, is told each stage begun and what its planning does.
    """
    draws = draw_noise(model, np.random.default_rng(seed), samples)
    planner = planner or (lambda sensing, chosen, say: plan(model, sensing, chosen, progress=say))
    say = progress or (lambda _text: None)
    settings = settings or PlanningSettings(C_act=C_act)
    table = replace(settings, objective=table_objective)
    kw = dict(samples=samples, policy=policy, planner=planner, say=say)
    act = settings.actuation_of(model)
    return {
        "open_loop_energy": _energy_aware_rows(model, weights, draws, settings=table, **kw),
        "sensing_energy": _sensing_rows(
            model,
            measurements,
            draws,
            sensor_J=sensor_J,
            objective=objective,
            settings=settings,
            given=given_plans or {},
            **kw,
        ),
        "actuation": act.kind,
        "actuator_unit_J": act.unit_J,  # a switch-on's (capacitive) or an ON period's (power)
        "per_switch_J": switching_energy(settings.C_act, model.levels),
        "samples": samples,
    }
