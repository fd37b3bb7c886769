"""The paper's three-step strategy (Section IV) as one call: open loop, measurement times, updates.

What a plan is made from is written once, as two frozen dataclasses whose fields are the
keys of a scenario file's tables: :class:`Sensing` (``[sensing]``) and
:class:`PlanningSettings` (``[planning]``). Each checks its values when it is made, with a
:class:`.model.ModelError` naming the field; a change is ``dataclasses.replace``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ._tail_exact import SEARCH_TIME_LIMIT
from .choices import OBJECTIVES, POLICIES
from .closed_loop import ClosedLoopFloor, ClosedLoopSchedule
from .interim import InterimDecision
from .model import DesignModel, ModelError
from .objective import ScheduleResult, reduced_objective, schedule_measurements, shift_earlier
from .openloop import OpenLoopPlan, nominal_cost, open_loop_plan
from .switching import Actuation
from .updates import NO_UPDATE, UpdatePlan, all_updates, multiple_updates, single_update

__all__ = ["OBJECTIVES", "POLICIES", "Plan", "PlanningSettings", "Sensing", "check_plan", "plan"]

_UPDATE_POLICIES = {"auto": multiple_updates, "single": single_update, "all": all_updates}


def _number(name: str, value, *, integer: bool = False, optional: bool = False):
    """A finite number (an integer with ``integer``; None allowed with ``optional``), else a ModelError."""
    if value is None and optional:
        return None
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise ModelError(name, f"must be {'an integer' if integer else 'a number'}, got {value!r}")
    if not math.isfinite(value):
        raise ModelError(name, f"must be finite, got {value!r}")
    return value


@dataclass(frozen=True)
class Sensing:
    """``[sensing]``: how many measurements (``times`` fixes them instead of searching), the
    update policy of Step 3, the computation delay Td in control steps, the energy of a
    sample [J] and the gate of the online check of a measurement (innovations beyond ``gate``
    standard deviations of their predicted spread are rejected). The times are checked
    against a model's horizon by :func:`plan`."""

    measurements: int = 1
    times: tuple[int, ...] | None = None
    update_policy: str = "auto"
    delay: int = 0
    energy_per_sample: float = 5e-7
    gate: float = 6.0

    def __post_init__(self):
        if _number("measurements", self.measurements, integer=True) < 0:
            raise ModelError("measurements", f"must be an integer >= 0, got {self.measurements!r}")
        if self.times is not None:
            if not isinstance(self.times, list | tuple) or any(isinstance(t, bool) for t in self.times):
                raise ModelError("times", f"must be a list of integer steps, got {self.times!r}")
            object.__setattr__(self, "times", tuple(_number("times", t, integer=True) for t in self.times))
            if len(self.times) != self.measurements:
                raise ModelError("times", f"lists {len(self.times)} times but measurements = {self.measurements}")
        if self.update_policy not in POLICIES:
            raise ModelError("update_policy", f"must be one of {', '.join(POLICIES)}, got {self.update_policy!r}")
        if _number("delay", self.delay, integer=True) < 0:
            raise ModelError("delay", f"must be >= 0 steps, got {self.delay}")
        if _number("energy_per_sample", self.energy_per_sample) < 0:
            raise ModelError("energy_per_sample", f"must be >= 0 J, got {self.energy_per_sample}")
        if isinstance(self.gate, bool) or not isinstance(self.gate, int | float) or not self.gate > 0:
            raise ModelError("gate", f"must be a number of standard deviations > 0 (inf: no gate), got {self.gate!r}")


@dataclass(frozen=True)
class PlanningSettings:
    """``[planning]``: what Step 2 minimises (``objective``), Step 3's Monte Carlo size and
    tolerance, the switching-energy weight and capacitance of eq. (23), and the bounds of
    every search: the open loop's absolute gap (None: 1e-9 x trace(W P_N)) and seconds each;
    ``interim``: a closed-loop plan with two measurements may choose the inputs between them
    from the first (:mod:`.interim`) where that lowers its predicted cost; ``hedge``: a
    closed-loop plan of the ``auto`` policy may update at each measurement, the early tails
    aimed at shifted targets (:mod:`.hedge`), where that beats the single update."""

    objective: str = "closed-loop"
    samples: int = 1000
    rel_tol: float = 0.01
    energy_weight: float = 0.0
    C_act: float = 1e-9
    open_loop_gap: float | None = None
    time_limit: float = SEARCH_TIME_LIMIT
    actuation: str = "capacitive"
    actuator_power: float = 0.0
    interim: bool = True
    hedge: bool = True

    def actuation_of(self, model: DesignModel) -> Actuation:
        """How this plan counts the actuator's energy (:class:`.switching.Actuation`)."""
        return Actuation(self.actuation, self.C_act, self.actuator_power, tuple(model.levels), model.Ts)

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ModelError("objective", f"must be one of {', '.join(map(repr, OBJECTIVES))}, got {self.objective!r}")
        if _number("samples", self.samples, integer=True) < 2:
            raise ModelError("samples", f"must be >= 2, got {self.samples}")
        if not 0 < _number("rel_tol", self.rel_tol) < 1:
            raise ModelError("rel_tol", f"must be between 0 and 1, got {self.rel_tol}")
        if _number("energy_weight", self.energy_weight) < 0:
            raise ModelError("energy_weight", f"must be >= 0, got {self.energy_weight}")
        if _number("C_act", self.C_act) < 0:
            raise ModelError("C_act", f"must be >= 0 F, got {self.C_act}")
        gap = _number("open_loop_gap", self.open_loop_gap, optional=True)
        if gap is not None and gap < 0:
            raise ModelError("open_loop_gap", f"must be >= 0 (0: the exact optimum), got {gap}")
        for name in ("interim", "hedge"):
            if not isinstance(getattr(self, name), bool):
                raise ModelError(name, f"must be true or false, got {getattr(self, name)!r}")
        if not _number("time_limit", self.time_limit) > 0:
            raise ModelError("time_limit", f"must be a positive number of seconds, got {self.time_limit}")
        Actuation(self.actuation, self.C_act, _number("actuator_power", self.actuator_power))  # its own checks


@dataclass(frozen=True, kw_only=True)
class Plan:
    """The whole offline plan: Step 1, Step 2 (with the paper's shift rule) and Step 3.

    ``predicted_cost`` is J plus the expected residual at the last update (its Monte Carlo
    standard error beside it); a closed-loop plan also carries its ``candidates`` (the best
    sets scored: times, update, predicted cost) and the ``floor`` no causal policy with as
    many measurements can beat (:func:`.closed_loop.closed_loop_floor`). ``aims``: the
    hedged updates' targets as shifts of x_d, one row per update (the last zero), or None
    where every update aims at x_d (:mod:`.hedge`).
    """

    open_loop: OpenLoopPlan
    schedule: ScheduleResult
    measurement_times: tuple[int, ...]
    shifted_by: int
    reduced_cost: float
    updates: UpdatePlan
    delay: int
    policy: str
    objective: str
    predicted_cost: float
    predicted_cost_stderr: float
    candidates: tuple = ()
    floor: ClosedLoopFloor | None = None
    interim: InterimDecision | None = None
    aims: np.ndarray | None = None


def check_plan(p: Plan, model: DesignModel, sensing: Sensing, settings: PlanningSettings) -> None:
    """That ``p`` is a plan :func:`plan` could have made for this model, sensing and settings
    (a plan read from a file or a cache is checked before anything runs it), else a
    :class:`ModelError` naming the field (``plan.open_loop.bits``, ...).

    What is checked is what the controllers rely on: the nominal sequence is N bits of 0/1
    (eq. 17) with the input levels they select; the measurement times are as many as asked,
    distinct, ascending and inside the horizon (the given ones where ``[sensing] times``
    fixes them); the update times are the policy's (Step 3: ``single`` T_la + delay, ``all``
    each T_i + delay, ``auto`` ending at T_la + delay, none before T_1 + delay); the interim
    decision (if any) chooses the inputs between its two measurements and the single update;
    the costs are finite, and the two the plan states in closed form, the nominal error
    (eq. 17) and the reduced cost trace(W P_N) (eq. 18), are what those forms give again."""
    if not isinstance(p, Plan) or not isinstance(p.open_loop, OpenLoopPlan) or not isinstance(p.updates, UpdatePlan):
        raise ModelError("plan", "not a plan (its parts are missing)")
    N = model.N
    _check_bits("plan.open_loop.bits", p.open_loop.bits, (N,))
    inputs = p.open_loop.inputs
    if (
        not isinstance(inputs, np.ndarray)
        or inputs.dtype != np.float64
        or not np.array_equal(inputs, model.inputs(p.open_loop.bits))
    ):
        raise ModelError("plan.open_loop.inputs", f"must be the input levels {model.levels} the N = {N} bits select")
    times = _steps("plan.measurement_times", p.measurement_times, N)
    if len(times) != sensing.measurements:
        raise ModelError("plan.measurement_times", f"{list(times)}: {sensing.measurements} asked ([sensing])")
    if sensing.times is not None and times != tuple(sorted(sensing.times)):
        raise ModelError(
            "plan.measurement_times", f"{list(times)}, not the given [sensing] times {list(sensing.times)}"
        )
    ups = _steps("plan.updates.times", p.updates.times, N)
    for name, value, wanted in (
        ("plan.delay", p.delay, sensing.delay),
        ("plan.policy", p.policy, sensing.update_policy),
        ("plan.objective", p.objective, settings.objective),
    ):
        if value != wanted:
            raise ModelError(name, f"{value!r}, where the scenario says {wanted!r}")
    _check_updates(ups, times, sensing)
    for name in ("predicted_cost", "predicted_cost_stderr", "reduced_cost"):
        value = getattr(p, name)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
            raise ModelError(f"plan.{name}", f"must be a finite number >= 0, got {value!r}")
    _check_recomputed("plan.reduced_cost", p.reduced_cost, reduced_objective(model, times))
    _check_recomputed("plan.open_loop.nominal_cost", p.open_loop.nominal_cost, nominal_cost(model, p.open_loop.bits))
    if p.interim is not None:
        _check_interim(p.interim, times, ups, N)
    if p.aims is not None:
        _check_aims(p, model, ups, settings)


def _check_aims(p: Plan, model: DesignModel, ups: tuple[int, ...], settings: PlanningSettings) -> None:
    """Hedged updates (:mod:`.hedge`): a finite shift of x_d per update, the last update aimed
    at x_d itself, only where the settings allow them and no interim decision is taken."""
    name, a = "plan.aims", p.aims
    if not settings.hedge or p.policy != "auto" or p.interim is not None:
        raise ModelError(name, "hedged updates need [planning] hedge = true, the auto policy and no interim decision")
    if not isinstance(a, np.ndarray) or a.dtype != np.float64 or a.shape != (len(ups), model.n_states):
        raise ModelError(name, f"must be a float64 array of shape ({len(ups)}, {model.n_states}): a shift per update")
    if not np.all(np.isfinite(a)):
        raise ModelError(name, "must be finite")
    if len(ups) < 2 or np.any(a[-1] != 0):
        raise ModelError(name, "the last update aims at x_d (its shift is zero) and an earlier one is hedged")


def _check_recomputed(name: str, value: float, exact: float) -> None:
    """A closed-form value the plan states (eq. 17 or eq. 18), as it is computed again here."""
    if not abs(value - exact) <= 1e-9 * max(1.0, abs(exact)):
        raise ModelError(name, f"{value!r}, but its closed form gives {exact!r} for the plan's sequence and times")


def _steps(name: str, values, N: int) -> tuple[int, ...]:
    """Step indices: integers, distinct and ascending, inside 0..N-1."""
    if not isinstance(values, tuple) or any(isinstance(t, bool) or not isinstance(t, int) for t in values):
        raise ModelError(name, f"must be a list of integer steps, got {values!r}")
    if any(not 0 <= t < N for t in values) or any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ModelError(name, f"{list(values)}: steps must be ascending, distinct and inside 0..{N - 1} (N = {N})")
    return values


def _check_bits(name: str, bits, shape: tuple) -> None:
    if not isinstance(bits, np.ndarray) or bits.dtype != np.int8 or bits.shape != shape:
        raise ModelError(name, f"must be an int8 array of shape {shape}")
    if np.any((bits != 0) & (bits != 1)):
        raise ModelError(name, f"must be bits of 0/1, got {sorted(set(bits.ravel().tolist()) - {0, 1})}")


def _check_updates(ups: tuple[int, ...], times: tuple[int, ...], sensing: Sensing) -> None:
    """The update times Step 3's policy makes of these measurement times (:mod:`.updates`)."""
    d, name = sensing.delay, "plan.updates.times"
    if not times:
        if ups:
            raise ModelError(name, f"{list(ups)}: updates without a measurement")
        return
    wanted = {"single": (times[-1] + d,), "all": tuple(t + d for t in times)}.get(sensing.update_policy)
    if wanted is not None and ups != wanted:
        raise ModelError(name, f"{list(ups)}: the {sensing.update_policy!r} policy updates at {list(wanted)}")
    if not ups or ups[-1] != times[-1] + d or ups[0] < times[0] + d:
        raise ModelError(
            name,
            f"{list(ups)}: the updates must end at T_la + delay = {times[-1] + d} and start at T_1 + delay or later",
        )


def _check_interim(d: InterimDecision, times: tuple[int, ...], ups: tuple[int, ...], N: int) -> None:
    """An interim decision between the two measurements and the single update."""
    name = "plan.interim"
    if len(times) != 2 or ups != (d.update_step,) or d.measure_step != times[0]:
        raise ModelError(name, f"decides after step {d.measure_step} for the update at {d.update_step}; the plan "
                         f"measures at {list(times)} and updates at {list(ups)}")  # fmt: skip
    if not (isinstance(d.first_step, int) and d.measure_step <= d.first_step < d.update_step <= N):
        raise ModelError(f"{name}.first_step", f"{d.first_step!r} must lie in {d.measure_step}..{d.update_step - 1}")
    edges = d.edges
    if not isinstance(edges, np.ndarray) or edges.dtype != np.float64 or edges.ndim != 1:
        raise ModelError(f"{name}.edges", "must be a float64 array")
    if not np.all(np.isfinite(edges)) or np.any(np.diff(edges) < 0):
        raise ModelError(f"{name}.edges", "must be finite and ascending")
    _check_bits(f"{name}.choices", d.choices, (len(edges) + 1, d.update_step - d.first_step))
    for field in ("expected_cost", "quadrature_error", "single_cost"):
        value = getattr(d, field)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ModelError(f"{name}.{field}", f"must be a finite number, got {value!r}")


def _measurement_times(model: DesignModel, sensing: Sensing, *, steps_to_act: int):
    """Step 2: the searched (or given) times and the times used after the shift rule."""
    a = sensing.measurements
    if sensing.times is not None:
        times = model.check_times(sensing.times)
        return ScheduleResult(times, reduced_objective(model, times), "given", 1), times
    sched = schedule_measurements(model, a)
    final = shift_earlier(sched.times, model.N, steps_to_act=steps_to_act, delay=sensing.delay) if a else ()
    return sched, final


def plan(
    model: DesignModel,
    sensing: Sensing = Sensing(),
    settings: PlanningSettings = PlanningSettings(),
    *,
    seed: int = 0,
    steps_to_act: int = 2,
    progress=None,
) -> Plan:
    """Plan a motion with ``sensing.measurements`` measurements (the three steps of Section IV).

    ``sensing.update_policy``: ``"single"`` updates once at T_la + delay; ``"all"`` after
    every measurement; ``"auto"`` runs the multiple-update algorithm. With the paper's
    objective, measurement times that leave fewer than ``steps_to_act`` inputs after the
    last update are moved earlier (Section V-B3); ``sensing.times`` fixes the times
    instead of searching. ``settings.open_loop_gap`` and ``time_limit`` bound the searches
    (see :func:`.openloop.open_loop_plan`; the gap also applies to the tails of Step 3).

    ``settings.objective = "closed-loop"`` replaces Steps 1-2 by
    :func:`.closed_loop.closed_loop_schedule`: measurement times, update and nominal
    sequence for the predicted closed-loop cost (no shift rule: the score already counts
    what the tail can reach); Step 3 then checks the update policy on that plan. The
    predicted cost comes from the closed-loop schedule's independent draws when its single
    update is kept, else from Step 3's Monte Carlo (seeded by ``seed``). ``progress(text)``,
    if given, hears which step runs and how a long search goes.
    """
    say = progress or (lambda _text: None)
    a, delay, s = model.check_measurement_count(sensing.measurements), sensing.delay, settings
    searched = s.objective == "closed-loop" and a > 0 and sensing.times is None
    say("Step 1, the open-loop sequence")
    ol, closed = _open_loop(model, s, start=searched), None
    if searched:
        closed = _closed_loop_schedule(model, a, delay=delay, seed=seed, bits0=ol.bits, say=say)
        ol, sched = _closed_loop_steps(model, closed, s)
        final = sched.times
    else:
        say("Step 2, the measurement times")
        sched, final = _measurement_times(model, sensing, steps_to_act=steps_to_act)
    if closed is not None and _hedge_applies(sensing, s, a):
        chosen = _choose_policy(model, closed, ol, sched, sensing, s, seed, say)
        ol, sched, final, upd, interim, predicted, stderr, aims = chosen
    else:
        ol, upd, interim, predicted, stderr, aims = _step_3(model, closed, ol, final, sensing, s, seed, say)
    return Plan(
        open_loop=ol,
        schedule=sched,
        measurement_times=final,
        shifted_by=(sched.times[-1] - final[-1]) if final else 0,
        reduced_cost=reduced_objective(model, final),
        updates=upd,
        delay=delay,
        policy=sensing.update_policy,
        objective=s.objective,
        predicted_cost=predicted,
        predicted_cost_stderr=stderr,
        candidates=closed.candidates if closed else (),
        floor=_floor(model, final, delay) if closed else None,
        interim=interim,
        aims=aims,
    )


def _step_3(model, closed, ol, final, sensing, s, seed, say):
    """Step 3 by the policy, with the closed-loop schedule's interim decision where its single
    update is kept, or hedged updates at given times (:func:`_hedge_given_times`): (open loop,
    updates, interim, predicted cost, its error, aims)."""
    upd = _updates(model, ol.bits, final, sensing, s, seed, say) if final else NO_UPDATE
    if closed is not None and upd.times == (closed.Tu,):
        ol, interim, predicted, stderr = _with_interim(model, closed, ol, s, say)
        return ol, upd, interim, predicted, stderr, None
    predicted, stderr = reduced_objective(model, final) + upd.residual, upd.residual_stderr
    if sensing.times is not None and s.objective == "closed-loop" and _hedge_applies(sensing, s, len(final)):
        return ol, *_hedge_given_times(model, ol, final, upd, predicted, stderr, sensing, s, seed, say)
    return ol, upd, None, predicted, stderr, None


#: The hedged search's draws (common to every policy it scores), the comparison's against the
#: single update (the real closed loop, common draws) and the winner's score (independent draws).
HEDGE_SEARCH_SAMPLES, HEDGE_COMPARE_SAMPLES, HEDGE_SCORE_SAMPLES = 500, 2000, 4000


def _hedge_applies(sensing: Sensing, s: PlanningSettings, a: int) -> bool:
    from .hedge import HEDGE_MAX_MEASUREMENTS

    return s.hedge and sensing.update_policy == "auto" and 2 <= a <= HEDGE_MAX_MEASUREMENTS


def _choose_policy(model, cl, ol, sched, sensing, s, seed, say):
    """Step 3 of a closed-loop plan of the auto policy: the single update (with its interim
    decision, if taken) or hedged updates (:func:`.hedge.search_hedged`, from the single
    update's times), whichever :func:`_hedge_wins` keeps. Returns the plan's (open loop,
    schedule, times, updates, interim, predicted cost, its error, aims)."""
    from .hedge import search_hedged

    ol_s, interim, predicted, stderr = _with_interim(model, cl, ol, s, say)
    say(f"Step 3, hedged updates: times and targets on {HEDGE_SEARCH_SAMPLES} common draws")
    h = search_hedged(model, ol.bits, cl.times, delay=sensing.delay, samples=HEDGE_SEARCH_SAMPLES, seed=seed)
    single = (ol_s.bits, cl.times, (cl.Tu,), interim)
    won, compared = _hedge_wins(model, single, ol.bits, h, s, seed, say, "the single update")
    if won is None:
        upd = _updates(model, ol_s.bits, cl.times, replace(sensing, update_policy="single"), s, seed, say)
        sched = replace(sched, message=f"{sched.message}; {compared}: single update kept")
        upd = replace(upd, message=f"{upd.message}; {compared}")
        return ol_s, sched, cl.times, upd, interim, predicted, stderr, None
    upd, predicted, stderr = won
    message = f"{sched.message}; then hedged from {cl.times}: {compared}"
    sched = replace(sched, times=h.times, reduced_cost=reduced_objective(model, h.times), message=message)
    return ol, sched, h.times, upd, None, predicted, stderr, h.aims


def _hedge_given_times(model, ol, times, upd, predicted, stderr, sensing, s, seed, say):
    """Step 3 at given measurement times (``[sensing] times``, closed-loop objective, auto
    policy): the multiple-update algorithm's updates ``upd`` or hedged updates at the same
    times (only their shifts searched), whichever :func:`_hedge_wins` keeps. Returns
    (updates, interim = None, predicted cost, its error, aims)."""
    from .hedge import search_hedged

    say(f"Step 3, hedged updates: targets on {HEDGE_SEARCH_SAMPLES} common draws")
    h = search_hedged(
        model, ol.bits, times, delay=sensing.delay, samples=HEDGE_SEARCH_SAMPLES, seed=seed, move_times=False
    )
    won, compared = _hedge_wins(model, (ol.bits, times, upd.times, None), ol.bits, h, s, seed, say, "Step 3's updates")
    if won is None:
        return replace(upd, message=f"{upd.message}; {compared}: kept"), None, predicted, stderr, None
    return won[0], None, won[1], won[2], h.aims


def _hedge_wins(model, other, bits, h, s, seed, say, name):
    """Whether the hedged policy ``h`` beats ``other`` = (bits, times, updates, interim) on the
    real closed loop (:func:`.online.closed_loop`) on common draws by more than twice the
    paired difference's standard error: ((its updates, predicted cost, error), what was
    compared) if so, the predicted cost from independent draws; else (None, what was compared)."""
    from .noise import draw_noise
    from .online import closed_loop
    from .stats import mean_stderr

    bits_o, times_o, ups_o, interim = other
    say(f"Step 3, hedged updates {h.updates} against {name} at {ups_o} ({HEDGE_COMPARE_SAMPLES} draws)")
    draws = draw_noise(model, np.random.default_rng(seed), HEDGE_COMPARE_SAMPLES)
    base = closed_loop(model, bits_o, times_o, ups_o, draws, interim=interim)
    hedged = closed_loop(model, bits, h.times, h.updates, draws, aims=h.aims)
    Jo, Jh = reduced_objective(model, times_o), reduced_objective(model, h.times)
    gain, gain_se = mean_stderr((Jo + base.tail_residual[ups_o[-1]]) - (Jh + hedged.tail_residual[h.updates[-1]]))
    compared = f"hedged updates {'beat' if gain > 0 else 'lose to'} {name} by {abs(gain):.4g}"
    compared += f" +- {gain_se:.2g} on {HEDGE_COMPARE_SAMPLES} common draws"
    if gain <= 2.0 * gain_se:
        return None, compared
    say(f"Step 3, the hedged updates scored on {HEDGE_SCORE_SAMPLES} independent draws")
    fresh = draw_noise(model, np.random.default_rng([seed, 1]), HEDGE_SCORE_SAMPLES)
    res = closed_loop(model, bits, h.times, h.updates, fresh, aims=h.aims)
    residual, residual_se = mean_stderr(res.tail_residual[h.updates[-1]])
    threshold = s.rel_tol * Jh
    holds = residual <= threshold
    verdict = "assumption (12) holds at the final update" if holds else "assumption (12) fails at the final update"
    upd = UpdatePlan(
        h.updates, residual, residual_se, threshold, holds, ((h.updates, residual),), res.ip_solved,
        f"{verdict}; hedged: the updates before the last aim at shifted targets ({compared})",
    )  # fmt: skip
    return (upd, Jh + residual, residual_se), compared


def _with_interim(model: DesignModel, cl: ClosedLoopSchedule, ol: OpenLoopPlan, s: PlanningSettings, say):
    """The closed-loop plan, with an interim decision where ``s.interim`` allows, one applies
    and it lowers the predicted cost by more than :data:`.interim.INTERIM_MIN_GAIN` of it and
    twice its standard error (:func:`.interim.choose_interim`): (open-loop plan, decision or
    None, predicted cost, its error)."""
    from .interim import INTERIM_MIN_GAIN, choose_interim
    from .openloop import open_loop_from_bits

    if not s.interim:
        return ol, None, cl.expected_cost, cl.stderr
    say(f"Step 2, the inputs between the measurements {cl.times} chosen from the first")
    found = choose_interim(model, cl.times, cl.Tu, ol.bits)
    if found is None or cl.expected_cost - found[0].expected_cost <= max(
        INTERIM_MIN_GAIN * cl.expected_cost, 2.0 * cl.stderr
    ):
        return ol, None, cl.expected_cost, cl.stderr
    d, bits = found
    act = s.actuation_of(model)
    new = open_loop_from_bits(model, bits, energy_weight=s.energy_weight, actuation=act, method="closed-loop")
    return replace(new, solve_time=ol.solve_time), d, d.expected_cost, d.quadrature_error


#: Node steps of Step 1's certified search where its sequence only seeds the closed-loop
#: search (:func:`.closed_loop.closed_loop_schedule` scores the sets with it and chooses the
#: nominal sequence again): a node budget, not a clock, so the same scenario gives the same
#: plan. Where the search ends within it (the paper's N = 25, the bench DC motor) the
#: sequence is the certified optimum as before; proving a 40-input sequence optimal took a
#: minute on a DC motor that reaches x_d almost exactly (these steps find that same sequence
#: in 0.06 s), and 30 s, the time limit, unproven, on a 3-state hot plate (these steps: 0.4 s,
#: 2 % above its nominal error).
CLOSED_LOOP_START_STEPS = 200_000


def _open_loop(model: DesignModel, s: PlanningSettings, *, start: bool = False) -> OpenLoopPlan:
    """Step 1 with the settings' energy weight (eq. 23) and search bounds; ``start``: only a
    start for the closed-loop search, its search bounded by :data:`CLOSED_LOOP_START_STEPS`
    node steps too (with no energy weight)."""
    from .openloop import default_gap, open_loop_from_bits
    from .tails import tail_solver

    if start and s.energy_weight == 0:
        gap = default_gap(model) if s.open_loop_gap is None else s.open_loop_gap
        solver = tail_solver(model)
        cert = solver.single_kernel(0).search(
            solver.target(model.x0, 0), gap=gap, time_limit=0.0, slice_steps=CLOSED_LOOP_START_STEPS
        )
        ol = open_loop_from_bits(model, cert.bits, actuation=s.actuation_of(model), method="closed-loop start")
        return replace(ol, solve_time=cert.elapsed)
    return open_loop_plan(
        model,
        energy_weight=s.energy_weight,
        gap=s.open_loop_gap,
        time_limit=s.time_limit,
        actuation=s.actuation_of(model),
    )


def _updates(model: DesignModel, bits, times, sensing: Sensing, s: PlanningSettings, seed: int, say) -> UpdatePlan:
    """Step 3 by the update policy: its update times and the expected residual after them."""
    say(f"Step 3, the update times ({s.samples} Monte Carlo samples)")
    check = _UPDATE_POLICIES[sensing.update_policy]
    return check(model, bits, times, delay=sensing.delay, rel_tol=s.rel_tol, samples=s.samples, seed=seed)


def _floor(model: DesignModel, times, delay: int) -> ClosedLoopFloor:
    from .closed_loop import closed_loop_floor

    return closed_loop_floor(model, times, delay=delay)


def _closed_loop_schedule(model: DesignModel, a: int, *, delay: int, seed: int, bits0, say) -> ClosedLoopSchedule:
    from .closed_loop import closed_loop_schedule

    return closed_loop_schedule(
        model, a, delay=delay, samples=2000, seed=seed, top=3, nominal_samples=20_000, bits0=bits0,
        progress=lambda t: say(f"Step 2, {t}"),
    )  # fmt: skip


def _closed_loop_steps(model: DesignModel, cl: ClosedLoopSchedule, s: PlanningSettings):
    """Steps 1-2 for the closed-loop objective: the open-loop plan of the chosen nominal
    sequence and the schedule result."""
    from .openloop import open_loop_from_bits

    act = s.actuation_of(model)
    ol = open_loop_from_bits(model, cl.bits, energy_weight=s.energy_weight, actuation=act, method="closed-loop")
    ol = replace(ol, solve_time=cl.nominal_s)  # the time choosing it, for the closed-loop cost
    message = f"closed-loop objective: {cl.search}, each set scored with a single update"
    return ol, ScheduleResult(
        cl.times, cl.reduced_cost, "closed-loop", cl.scored, True, message, solve_time=cl.search_s
    )
