"""The paper's three-step strategy (Section IV) as one call: open loop, measurement times, updates."""

from __future__ import annotations

from dataclasses import dataclass, field

from .model import DesignModel, ModelError
from .objective import ScheduleResult, reduced_objective, schedule_measurements, shift_earlier
from .openloop import OpenLoopPlan, open_loop_plan
from .verification import NO_UPDATE, UpdatePlan, all_updates, multiple_updates, single_update

__all__ = ["OBJECTIVES", "POLICIES", "Plan", "plan"]

#: Update policies of Step 3: the multiple-update algorithm, one update, an update per measurement.
POLICIES = ("auto", "single", "all")

#: What Step 2 minimises: the paper's reduced objective (eq. 18, then the shift rule), or the
#: predicted closed-loop cost J + E[tail residual] with the nominal sequence chosen for it
#: (:func:`.beyond.closed_loop_schedule`).
OBJECTIVES = ("paper", "closed-loop")

_UPDATE_POLICIES = {"auto": multiple_updates, "single": single_update, "all": all_updates}


@dataclass(frozen=True)
class Plan:
    """The whole offline plan: Step 1, Step 2 (with the paper's shift rule) and Step 3."""

    open_loop: OpenLoopPlan
    schedule: ScheduleResult
    measurement_times: tuple[int, ...]
    shifted_by: int
    reduced_cost: float
    updates: UpdatePlan
    delay: int
    policy: str
    extra: dict = field(default_factory=dict)
    objective: str = "paper"
    predicted_cost: float = float("nan")  # J + E[residual at the last update], see plan()
    predicted_cost_stderr: float = float("nan")


def _measurement_times(model: DesignModel, a: int, given, *, delay: int, steps_to_act: int):
    """Step 2: the searched (or given) times and the times used after the shift rule."""
    if given is not None:
        times = model.check_times(given)
        if len(times) != a:
            raise ModelError("measurement times", f"{len(times)} times given for {a} measurements")
        return ScheduleResult(times, reduced_objective(model, times), "given", 1), times
    sched = schedule_measurements(model, a)
    final = shift_earlier(sched.times, model.N, steps_to_act=steps_to_act, delay=delay) if a else ()
    return sched, final


def plan(
    model: DesignModel,
    a: int,
    *,
    delay: int = 0,
    policy: str = "auto",
    rel_tol: float = 0.01,
    samples: int = 1000,
    seed: int = 0,
    energy_weight: float = 0.0,
    C_act: float = 1e-9,
    steps_to_act: int = 2,
    measurement_times=None,
    open_loop_gap: float | None = None,
    time_limit: float = 30.0,
    objective: str = "paper",
) -> Plan:
    """Plan a motion with ``a`` measurements (the three steps of Section IV).

    ``policy``: ``"single"`` updates once at T_la + delay; ``"all"`` after every
    measurement; ``"auto"`` runs the multiple-update algorithm. Measurement times
    that leave fewer than ``steps_to_act`` inputs after the last update are moved
    earlier (Section V-B3). ``measurement_times`` fixes the times instead of
    searching. ``open_loop_gap`` and ``time_limit`` bound the searches (see
    :func:`.openloop.open_loop_plan`; the gap also applies to the tails of Step 3).

    ``objective="closed-loop"`` replaces Steps 1-2 by :func:`.beyond.closed_loop_schedule`:
    measurement times, update and nominal sequence for the predicted closed-loop cost (no
    shift rule: the score already counts what the tail can reach); Step 3 then checks the
    update policy on that plan. ``predicted_cost`` is J plus the expected residual at the
    last update, from the closed-loop schedule's independent draws when its single update
    is kept, else from Step 3's Monte Carlo (``predicted_cost_stderr`` its standard error).
    ``extra["closed_loop_floor"]`` (closed-loop objective) is what no causal policy with ``a``
    measurements can beat (:func:`.beyond.closed_loop_floor`).
    """
    if policy not in POLICIES:
        raise ModelError("update policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
    if isinstance(delay, bool) or int(delay) != delay or delay < 0:
        raise ModelError("computation delay", f"must be an integer number of steps >= 0, got {delay!r}")
    if objective not in OBJECTIVES:
        raise ModelError("objective", f"must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    delay, closed = int(delay), None
    ol = open_loop_plan(model, energy_weight=energy_weight, C_act=C_act, gap=open_loop_gap, time_limit=time_limit)
    if objective == "closed-loop" and a > 0 and measurement_times is None:
        closed = _closed_loop_steps(model, a, delay=delay, seed=seed, energy_weight=energy_weight, C_act=C_act)
        ol, sched = closed[0], closed[1]
        final = sched.times
    else:
        sched, final = _measurement_times(model, a, measurement_times, delay=delay, steps_to_act=steps_to_act)
    shifted = (sched.times[-1] - final[-1]) if final else 0
    check = _UPDATE_POLICIES[policy]
    upd = check(model, ol.bits, final, delay=delay, rel_tol=rel_tol, samples=samples, seed=seed) if final else NO_UPDATE
    J = reduced_objective(model, final)
    if closed is not None and upd.times == (closed[2].Tu,):
        predicted, stderr = closed[2].expected_cost, closed[2].stderr
    else:
        predicted, stderr = J + upd.residual, upd.residual_stderr
    extra = _closed_loop_extra(model, final, delay, closed) if closed else {}
    return Plan(ol, sched, final, shifted, J, upd, delay, policy, extra, objective, predicted, stderr)


def _closed_loop_extra(model: DesignModel, times, delay: int, closed) -> dict:
    """What a closed-loop plan reports beyond the plan: its candidates and the floor no policy beats."""
    from .beyond import closed_loop_floor

    floor = closed_loop_floor(model, times, delay=delay)
    return {"closed_loop_candidates": closed[2].candidates, "closed_loop_floor": floor}


def _closed_loop_steps(model: DesignModel, a: int, *, delay: int, seed: int, energy_weight: float, C_act: float):
    """Steps 1-2 for the closed-loop objective: (open-loop plan of the chosen nominal
    sequence, the schedule result, the :class:`.beyond.ClosedLoopSchedule`)."""
    from .beyond import closed_loop_schedule
    from .openloop import open_loop_from_bits

    cl = closed_loop_schedule(model, a, delay=delay, samples=2000, seed=seed, top=3, nominal_samples=20_000)
    ol = open_loop_from_bits(model, cl.bits, energy_weight=energy_weight, C_act=C_act, method="closed-loop")
    message = f"closed-loop objective: {cl.search}; predicted {cl.expected_cost:.6g} +- {cl.stderr:.2g}"
    sched = ScheduleResult(cl.times, cl.reduced_cost, "closed-loop", cl.scored, True, message)
    return ol, sched, cl
