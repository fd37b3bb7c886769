"""A scenario's offline plan, and the changes to it that the studies beyond the paper make."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.openloop import open_loop_from_bits
from onoff_cosim.controller.planning import Plan, plan
from onoff_cosim.controller.updates import NO_UPDATE

from ..notes import StatusLine, info, note
from .planfile import basis_for, cached_plan, effective_sensing, plan_basis, plan_check, read_plan
from .scenario import Scenario

__all__ = ["PlanChange", "apply_change", "cached_planner", "open_loop_plan_of", "scenario_plan"]


def scenario_plan(
    scenario: Scenario,
    measurements: int | None = None,
    *,
    seed: int = 0,
    plan_file: str | Path | None = None,
    cache: bool = True,
    progress: bool = False,
) -> Plan:
    """The offline plan of a scenario; its verification Monte Carlo uses ``seed`` (0 for runs
    and campaigns, so the plan does not change with their seeds). Fixed measurement times in
    the scenario give way when ``measurements`` asks for another count.

    With ``plan_file`` the plan is that file's (:func:`.planfile.read_plan` refuses one made
    for anything else); else it comes from the plan cache when the cache holds it (unless
    ``cache`` is off), and is made and cached when not. With ``progress``, planning that
    takes over a second says on stderr what it is doing."""
    basis = plan_basis(scenario, measurements, seed)
    check = plan_check(scenario, effective_sensing(scenario, measurements), scenario.planning)
    if plan_file is not None:
        p = read_plan(plan_file, basis, check)
        info(f"{scenario.name}: plan from {plan_file}")
    elif cache:
        p, hit = cached_plan(basis, lambda: _make(scenario, measurements, seed, progress), check)
        if hit:
            info(f"{scenario.name}: plan from cache")
    else:
        p = _make(scenario, measurements, seed, progress)
    _note_time_limits(scenario, p)
    return p


def cached_planner(scenario: Scenario, *, cache: bool = True):
    """``planner(sensing, settings, say=None) -> Plan`` for the scenario's design model, through
    the plan cache (a study's variants: the energy study's weights and measurement counts), so
    that running the study again plans nothing; ``say(text)`` is told what a planning does."""

    def planner(sensing, settings, say=None) -> Plan:
        make = lambda: plan(scenario.model, sensing, settings, progress=say)  # noqa: E731
        if not cache:
            return make()
        return cached_plan(basis_for(scenario, sensing, settings), make, plan_check(scenario, sensing, settings))[0]

    return planner


def _make(scenario: Scenario, measurements: int | None, seed: int, progress: bool) -> Plan:
    line = StatusLine(f"planning {scenario.name}", enabled=progress)
    try:
        return plan(
            scenario.model, effective_sensing(scenario, measurements), scenario.planning, seed=seed, progress=line
        )
    finally:
        line.close()


def _note_time_limits(scenario: Scenario, p: Plan) -> None:
    """A search stopped by ``[planning] time_limit`` is said on stderr, never silent."""
    if p.open_loop.status == "time limit":
        note(
            f"{scenario.name}: the open-loop search stopped at [planning] time_limit = "
            f"{scenario.planning.time_limit:g} s; its sequence is within {p.open_loop.gap:.3g} of the optimum "
            f"(asked: {p.open_loop.gap_limit:.3g}, [planning] open_loop_gap)"
        )
    if p.schedule.message.startswith("stopped"):
        note(f"{scenario.name}: the measurement-time search {p.schedule.message}")


def open_loop_plan_of(p: Plan) -> Plan:
    """The same nominal sequence with no measurement, no update and so no interim decision (the
    open-loop column)."""
    return replace(p, measurement_times=(), updates=NO_UPDATE, interim=None, aims=None)


@dataclass(frozen=True)
class PlanChange:
    """Parts of a plan a study replaces (the studies beyond the paper): the nominal
    sequence ``bits``, the measurement ``times`` and the ``updates``; None keeps the plan's."""

    bits: tuple[int, ...] | None = None
    times: tuple[int, ...] | None = None
    updates: tuple[int, ...] | None = None

    def __post_init__(self):
        for key, value in vars(self).items():
            if value is not None:
                object.__setattr__(self, key, tuple(int(v) for v in value))

    def to_json(self) -> dict:
        """The parts set, as lists (a campaign's identity records them)."""
        return {k: [int(v) for v in vals] for k, vals in vars(self).items() if vals is not None}


def apply_change(p: Plan, scenario: Scenario, change: PlanChange) -> Plan:
    """``p`` with the parts ``change`` sets replaced."""
    model = scenario.model
    if change.bits is not None:
        p = replace(p, open_loop=open_loop_from_bits(model, change.bits, C_act=scenario.planning.C_act))
    if change.times is not None:
        times = model.check_times(change.times)
        p = replace(p, measurement_times=times, reduced_cost=reduced_objective(model, times))
    if change.updates is not None:
        p = replace(p, updates=replace(p.updates, times=tuple(int(t) for t in change.updates)))
    return p
