"""The online controller (filter, sensor schedule, tail updates) and the closed loop on the design model."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from time import perf_counter

import numpy as np

from ._tail_device import DeviceTail
from .kalman import IntermittentKalmanFilter, standard_deviations
from .lut import PlanLookupTable, plan_fingerprint
from .model import DesignModel, ModelError
from .noise import NoiseDraws
from .tails import TailResult, tail_solver

__all__ = ["ClosedLoopResult", "ControlStep", "OnlineController", "closed_loop", "closed_loop_grid"]


@dataclass(frozen=True)
class ControlStep:
    """What the controller did at control step k: the record :meth:`OnlineController.step` returns.

    ``bit`` is the ON/OFF command for step k (one per run in a batch); ``estimate`` and
    ``covariance`` the filter's estimate and error covariance after any correction at k
    (``std`` its standard deviations);
    ``tail`` the re-solved tail at an update time (single runs with an online solve),
    ``tail_cost`` the predicted final error of the tail applied at an update (any
    backend, a lookup table or a batch), ``solved`` the integer programs solved at k and
    ``solve_time`` the seconds they took where ``tail`` is None (the controller FMU's C solve).
    ``measured``: the estimate was corrected with a measurement at k; ``rejected``: the
    measurement given at k failed its check (not finite, or beyond the gate) and was not used
    (one per run in a batch); ``budget_hit`` and ``tail_gap``: the tail solve stopped at its
    node budget, its cost that far above its lower bound.
    """

    k: int
    bit: int | np.ndarray
    estimate: np.ndarray
    covariance: np.ndarray
    measured: bool = False
    tail: TailResult | None = None
    tail_cost: float | np.ndarray | None = None
    solved: int = 0
    solve_time: float | None = None  # seconds of the step's tail solve, where no TailResult says (the C one)
    rejected: bool | np.ndarray = False
    budget_hit: bool = False
    tail_gap: float = 0.0

    @property
    def updated(self) -> bool:
        return self.tail_cost is not None

    @property
    def std(self) -> np.ndarray:
        """Standard deviation of each state's estimation error."""
        return standard_deviations(self.covariance)


class OnlineController:
    """The controller as it runs on the device: configure once, then ``reset()`` and ``step()``.

    At each control step k the caller asks :meth:`measures` whether the sensor is
    read and passes the measurement (if any) to :meth:`step`, which checks it, corrects
    the filter (eq. 4), re-solves the binary tail at update times (eq. 7), predicts the
    filter with the commanded input (eqs. 3, 5) and returns a :class:`ControlStep`
    with the ON/OFF bit for step k.

    The check is the exported controller's: a measurement whose innovation y - C xhat is not
    finite, or exceeds ``gate`` standard deviations of its predicted spread
    sqrt(C P(k/k-1) C' + R) in any output, is rejected (counted in :attr:`rejected`) and
    treated as a missed one (``y=None`` at a measurement time, counted in :attr:`missed`):
    the estimate is not corrected with it and nothing is planned on it.

    With ``batch=S`` it runs S independent closed loops at once (vectorised
    filter, batch tail solves; exact method only).
    """

    def __init__(
        self,
        model: DesignModel,
        nominal_bits,
        measurement_times=(),
        update_times=(),
        *,
        method: str = "exact",
        time_limit: float = 10.0,
        batch: int | None = None,
        lut=None,
        tail_gap: float | None = None,
        interim=None,
        aims=None,
        gate: float = 6.0,
        node_budget: int = 0,
        table_bits: int = 12,
    ):
        """``gate``: the measurement check above (``[sensing] gate``; inf: only finiteness);
        ``node_budget``: head nodes an exact tail solve may visit (0: no bound), searched as the
        exported C controller does, from the tail planned so far (:mod:`._tail_device`; its
        table of ``table_bits`` inputs, the export's ``--max-tail``); ``tail_gap``: batch tails
        longer than :data:`.tails.EXACT_TAIL_LENGTH` are solved within this gap (at least the
        solver's own, :meth:`.tails.TailSolver.solve_batch`); ``interim``: the plan's
        :class:`.interim.InterimDecision`; ``aims``: the plan's hedged updates (:mod:`.hedge`),
        shape (len(update_times), n): the tail of update i aims at x_d + aims[i] (eq. 7), its
        ``tail_cost`` the predicted distance to that target, as the exported C controller's."""
        self.model = model
        self.tail_gap = tail_gap
        self._check_device(gate, node_budget, table_bits, batch, method, lut)
        nominal = np.asarray(nominal_bits, dtype=np.int8)
        if nominal.shape != (model.N,) or not np.isin(nominal, (0, 1)).all():
            raise ModelError("nominal sequence", f"must be {model.N} bits of 0/1, got {nominal_bits!r}")
        self.nominal = nominal
        self.times = frozenset(model.check_times(measurement_times))
        self.updates = model.check_times(update_times, name="update times")
        self._update_set = frozenset(self.updates)
        if self.updates and self.times and self.updates[-1] < max(self.times):
            raise ModelError(
                "update times",
                f"the last update ({self.updates[-1]}) comes before the last measurement ({max(self.times)}): "
                "that measurement would never be used",
            )
        self.method = method
        self.batch = batch
        self.aims = self._check_aims(aims)
        self.interim = interim
        if interim is not None:
            self._check_interim(interim)
        if lut is not None:
            self._check_lut(lut)
        self.lut = lut
        self.solver = tail_solver(model, time_limit=time_limit)
        self._prepare_solves()
        self._covariances: dict = {}  # the filter's, the same every run (it corrects at the same steps)
        # Single runs: before the first measurement or update every run does the same, so the
        # steps there are computed once: (the record, the filter's estimate after the step).
        self._prefix_end = min([*self.times, *self.updates, model.N])
        self._prefix: list[tuple[ControlStep, np.ndarray]] = []
        self.reset()

    def _prepare_solves(self) -> None:
        """The tail solves made ready before they are needed: the exported controller's (a
        node budget: :class:`._tail_device.DeviceTail` per update), or the exact solver's."""
        model, lut = self.model, self.lut
        self._device = {  # update step -> the exported controller's solve of it (a node budget)
            k: DeviceTail(model, k, self.table_bits, self.aims.get(k)) for k in self.updates if k < model.N
        } if self.node_budget else {}  # fmt: skip
        if not self.node_budget and self.method == "exact" and self.batch is None and lut is None:
            for k in self.updates:  # a single run: its solves timed alone
                self.solver.prepare(k, self.aims.get(k))

    def _check_device(self, gate, node_budget, table_bits, batch, method: str, lut) -> None:
        """The solver for a batch, the measurement gate and the node budget (with its table
        size), else a ModelError."""
        if batch is not None and method != "exact":
            raise ModelError("method", "batch closed loops use the exact tail solver only")
        if isinstance(gate, bool) or not (isinstance(gate, int | float) and gate > 0):
            raise ModelError("gate", f"must be a number > 0 of standard deviations (inf: no gate), got {gate!r}")
        self.gate = float(gate)
        if isinstance(node_budget, bool) or not isinstance(node_budget, int | np.integer) or node_budget < 0:
            raise ModelError("node_budget", f"must be a whole number >= 0 (0: no bound), got {node_budget!r}")
        self.node_budget = int(node_budget)
        self.table_bits = int(table_bits)
        if self.node_budget and (batch is not None or method != "exact" or lut is not None):
            raise ModelError("node_budget", "bounds the single runs' exact tail solves (no batch, no lookup table)")

    def _check_aims(self, aims) -> dict:
        """The hedged updates' shifts by update step (only the nonzero ones), else a ModelError."""
        if aims is None:
            return {}
        arr = np.asarray(aims, dtype=float)
        if arr.shape != (len(self.updates), self.model.n_states) or not np.all(np.isfinite(arr)):
            raise ModelError(
                "aims",
                f"must be {len(self.updates)} finite shifts of x_d ({self.model.n_states} values), one per update",
            )
        return {k: row.copy() for k, row in zip(self.updates, arr, strict=True) if np.any(row != 0)}

    def _check_lut(self, lut) -> None:
        if self.batch is not None:
            raise ModelError("lookup table", "batch closed loops solve tails; use the table in single runs")
        if self.aims:
            raise ModelError("lookup table", "stores tails aimed at x_d; this plan's hedged updates aim elsewhere")
        if isinstance(lut, PlanLookupTable):
            if not lut.made_for(self.model, self.nominal, sorted(self.times), self.updates, self.interim):
                raise ModelError(
                    "lookup table",
                    f"was made for another plan (measurements {list(lut.measurement_times)}, updates "
                    f"{list(lut.update_times)}, or another model or nominal sequence); build one for this plan",
                )
            return
        if lut.measure_step not in self.times or lut.update_step not in self._update_set:
            raise ModelError(
                "lookup table",
                f"stores a measurement at {lut.measure_step} and an update at {lut.update_step}, but the plan "
                f"measures at {sorted(self.times)} and updates at {list(self.updates)}",
            )
        if lut.fingerprint != plan_fingerprint(self.model, self.nominal, lut.measure_step, lut.update_step):
            raise ModelError(
                "lookup table",
                "was made for another design model or nominal sequence (its fingerprint does not match this "
                "plan's); build one for this scenario with onoff-cosim lut",
            )
        if lut.n_bits != self.model.N - lut.update_step:
            raise ModelError(
                "lookup table", f"sequences of {lut.n_bits} bits do not fill the tail from {lut.update_step}"
            )

    def _check_interim(self, d) -> None:
        k = d.choices.shape[1]
        if d.measure_step not in self.times or d.update_step not in self._update_set:
            raise ModelError(
                "interim decision",
                f"chooses from a measurement at {d.measure_step} for an update at {d.update_step}, but the plan "
                f"measures at {sorted(self.times)} and updates at {list(self.updates)}",
            )
        if not (d.measure_step <= d.first_step and d.first_step + k == d.update_step):
            raise ModelError(
                "interim decision", f"its {k} inputs from {d.first_step} do not end at its update {d.update_step}"
            )

    def reset(self) -> None:
        """Start a new run: filter at (x0, P0), the nominal input sequence."""
        self._filter = IntermittentKalmanFilter(self.model, batch=self.batch, memo=self._covariances)
        shape = (self.model.N,) if self.batch is None else (self.batch, self.model.N)
        self._bits = np.broadcast_to(self.nominal, shape).copy()
        self._last_y = None
        self._innovation = None  # the interim decision's measurement's innovation, once read
        self._innovation_ok = None  # batch runs: which runs have it (the others keep their inputs)
        self.missed = 0  # scheduled measurements not given (y=None)
        self.rejected = 0 if self.batch is None else np.zeros(self.batch, dtype=np.int64)  # failed the check
        self.tail_bits: dict[int, np.ndarray] = {}  # batch runs: update step -> the tails solved there

    def measures(self, k: int) -> bool:
        """Whether the sensor is read at step k."""
        return k in self.times

    @property
    def estimate(self) -> np.ndarray:
        """The filter's current estimate (before the next step's measurement)."""
        return self._filter.x.copy()

    def step(self, k: int, y=None) -> ControlStep:
        """Step k: correct with y (if measured), update the tail (if due), predict; the bit to apply."""
        f = self._filter
        if self.batch is None and k < self._prefix_end and k == f.k:  # the same in every run
            if k < len(self._prefix):
                record, f.x = self._prefix[k]
                f.P = self._covariances[("predict", k)][0]
                f.k += 1
                return record
            record = self._step(k, y)
            if k == len(self._prefix):
                f.x.setflags(write=False)
                self._prefix.append((record, f.x))
            return record
        return self._step(k, y)

    def _accepted(self, y):
        """The measurement check: y as an array, and whether it passes (per run in a batch):
        every output's innovation finite and within ``gate`` spreads."""
        m, f = self.model, self._filter
        y = np.asarray(y, dtype=float).reshape(f.x.shape[:-1] + (m.n_outputs,))
        with np.errstate(invalid="ignore", over="ignore"):
            nu = y - m.output(f.x)
            limit = self.gate * f.innovation_spread()
            ok = np.all(np.abs(nu) <= limit, axis=-1)  # NaN fails the comparison
        return y, ok if self.batch is not None else bool(ok)

    def _step(self, k: int, y) -> ControlStep:
        measured, rejected = k in self.times, False
        if measured and y is None:
            self.missed += 1
            self._filter.skip()
            measured = False
        elif measured:
            y, ok = self._accepted(y)
            rejected = ~ok if self.batch is not None else not ok
            self.rejected += rejected
            if self.batch is None and not ok:
                self._filter.skip()
                measured = False
            else:
                before = self._filter.x
                self._filter.correct(y)
                if self.batch is not None and not ok.all():  # the rejected runs keep their estimates
                    self._filter.x = np.where(ok[:, None], self._filter.x, before)
                    y = np.where(ok[:, None], y, self._last_y if self._last_y is not None else np.nan)
                self._last_y = y
                if self.interim is not None and k == self.interim.measure_step:
                    self._innovation = self._filter.innovation[..., 0]
                    self._innovation_ok = ok
        if self.interim is not None and k == self.interim.first_step and self._innovation is not None:
            d = self.interim
            chosen = d.choose(np.nan_to_num(self._innovation))
            if self.batch is not None:
                chosen = np.where(self._innovation_ok[:, None], chosen, self._bits[:, d.first_step : d.update_step])
            self._bits[..., d.first_step : d.update_step] = chosen
        tail, cost, solved = self._update(k) if k in self._update_set else (None, None, 0)
        if self.batch is None:
            bit = int(self._bits[k])
            u = self.model.levels[bit]
        else:
            bit = self._bits[:, k].copy()
            u = self.model.inputs(bit)
        # The filter replaces (never mutates) its estimate and covariance, so the record keeps them as they are.
        hit = tail is not None and tail.status == "node budget"
        gap = tail.cost - tail.lower_bound if hit else 0.0
        record = ControlStep(
            k, bit, self._filter.x, self._filter.P, measured, tail, cost, solved,
            rejected=rejected, budget_hit=hit, tail_gap=gap,
        )  # fmt: skip
        self._filter.predict(u)
        return record

    def _update(self, k: int):
        """Re-solve the tail from step k (eq. 7): (tail result or None, predicted cost, IPs solved)."""
        xhat = self._filter.x
        if self.lut is not None:
            y = None if self._last_y is None else float(np.ravel(self._last_y)[0])
            bits, cost = self.lut.lookup(self.model, xhat, k, y=y)
            self._bits[..., k:] = bits
            return None, cost, 0
        aim = self.aims.get(k)
        if k in self._device:
            return self._update_bounded(k)
        if self.batch is not None:
            res = self.solver.solve_batch(xhat, k, gap=self.tail_gap, aim=aim)
            self._bits[:, k:] = self.tail_bits[k] = res.bits
            return None, res.costs, xhat.shape[0]
        res = self.solver.solve(xhat, k, method=self.method, aim=aim)
        if not res.success:
            # keep the previous plan rather than apply nothing; the result says why
            return res, float("nan"), 1
        self._bits[k:] = res.bits
        return res, res.cost, 1

    def _update_bounded(self, k: int):
        """The exported controller's solve (:class:`._tail_device.DeviceTail`): at most
        ``node_budget`` head nodes, from the tail planned so far."""
        t0 = perf_counter()
        bits, cost, nodes, hit, lower = self._device[k].solve(self._filter.x, self._bits[k:], self.node_budget)
        elapsed = perf_counter() - t0
        self._bits[k:] = bits
        if hit:
            status, message = "node budget", f"stopped at {nodes} nodes, {cost - lower:.3g} above its bound"
        else:
            status, message = "optimal", "proven optimal"
        levels = self.model.levels
        res = TailResult(k, bits, levels, cost, "exact", True, not hit, status, message, elapsed, nodes, lower)
        return res, cost, 1


@dataclass(frozen=True)
class ClosedLoopResult:
    """S closed-loop runs on the design model."""

    final_state: np.ndarray  # (S, n)
    cost: np.ndarray  # (S,) ||x(N) - xd||_W^2
    tail_residual: dict  # Tu -> (S,) predicted error of the tail solved at Tu
    bits: np.ndarray  # (S, N) applied bits
    states: np.ndarray  # (S, N + 1, n)
    estimates: np.ndarray  # (S, N + 1, n) filter estimate before each step's measurement
    ip_solved: int
    tail_bits: dict = field(default_factory=dict)  # Tu -> (S, N - Tu) tails solved at Tu (exact batch runs)


def _simulate(model: DesignModel, ctrl: OnlineController, x0, w, v):
    """The closed loop of eq. (1) with the controller's steps, for one run (x0 of shape (n,))
    or a batch ((S, n)): the one place the design-model loop is written."""
    x = np.array(x0, dtype=float)
    lead = x.shape[:-1]
    states = np.empty(lead + (model.N + 1, model.n_states))
    estimates = np.empty_like(states)
    applied = np.empty(lead + (model.N,), dtype=np.int8)
    tails, solved = {}, 0
    ctrl.reset()
    for k in range(model.N):
        states[..., k, :], estimates[..., k, :] = x, ctrl.estimate
        y = model.output(x) + v[..., k, :] if ctrl.measures(k) else None
        act = ctrl.step(k, y)
        applied[..., k] = act.bit
        x = model.step(x, model.inputs(act.bit)) + w[..., k, :] @ model.Bw.T
        if act.updated:
            tails[k] = act.tail_cost
        solved += act.solved
    states[..., model.N, :], estimates[..., model.N, :] = x, ctrl.estimate
    return states, estimates, applied, tails, solved


def closed_loop(
    model: DesignModel,
    nominal_bits,
    measurement_times,
    update_times,
    draws: NoiseDraws,
    *,
    method: str = "exact",
    tail_gap: float | None = None,
    interim=None,
    aims=None,
) -> ClosedLoopResult:
    """Run the closed loop on the design model itself, for all draws at once.

    x(k+1) = A x(k) + B u(k) + B_w w(k), y(k) = C x(k) + v(k), eq. (1). The exact
    method runs all draws as one batch; Bonmin and CPLEX run them one at a time
    through the same loop.
    """
    x = np.atleast_2d(np.asarray(draws.x0, dtype=float))
    S = x.shape[0]
    w = np.asarray(draws.w).reshape(S, model.N, -1)
    v = np.asarray(draws.v).reshape(S, model.N, -1)
    batch = S if method == "exact" else None
    ctrl = OnlineController(
        model,
        nominal_bits,
        measurement_times,
        update_times,
        method=method,
        batch=batch,
        tail_gap=tail_gap,
        interim=interim,
        aims=aims,
    )
    if batch is not None:
        states, estimates, applied, tails, solved = _simulate(model, ctrl, x, w, v)
    else:
        runs = [_simulate(model, ctrl, x[s], w[s], v[s]) for s in range(S)]
        states, estimates, applied = (np.array([r[i] for r in runs]) for i in range(3))
        tails = {Tu: np.array([r[3][Tu] for r in runs]) for Tu in (runs[0][3] if runs else {})}
        solved = sum(r[4] for r in runs)
    final = states[:, model.N]
    cost = model.weighted_cost(final - model.xd)
    return ClosedLoopResult(final, cost, tails, applied, states, estimates, solved, dict(ctrl.tail_bits))


def closed_loop_grid(model: DesignModel, nominal_bits, schedules, draws: NoiseDraws):
    """:func:`closed_loop` (exact method) for many schedules on the same draws, each prefix once.

    Two schedules whose measurements and updates agree before step k are the same closed
    loop up to k, so the loop of eq. (1) with the filter of eqs. (3)-(5) is stepped once per
    distinct prefix, step after step for all prefixes (a tree of schedules, walked breadth
    first), and the tails of eq. (7) due at a step are solved in one call for all of them. A
    schedule goes on alone only after its last event, where the filter no longer steers
    anything and only x(k+1) = A x + B u + B_w w is stepped. Every run does the arithmetic
    :func:`closed_loop` does, array for array, so its costs are bit for bit those of
    ``closed_loop(...).cost``. Yields ``((times, updates), cost (S,), ip_solved)`` per
    schedule, in the order they end.
    """
    x0 = np.atleast_2d(np.asarray(draws.x0, dtype=float))
    S = x0.shape[0]
    w = np.asarray(draws.w).reshape(S, model.N, -1)
    v = np.asarray(draws.v).reshape(S, model.N, -1)
    nominal = np.asarray(nominal_bits, dtype=np.int8)
    if nominal.shape != (model.N,) or not np.isin(nominal, (0, 1)).all():
        raise ModelError("nominal sequence", f"must be {model.N} bits of 0/1, got {nominal_bits!r}")
    events = {}  # schedule as given -> {step: (measured, updated)}
    for given in schedules:
        times, ups = model.check_times(given[0]), model.check_times(given[1], name="update times")
        if ups and times and ups[-1] < times[-1]:
            raise ModelError("update times", f"the last update ({ups[-1]}) comes before the last measurement")
        events[(tuple(given[0]), tuple(given[1]))] = {k: (k in times, k in ups) for k in sorted({*times, *ups})}
    run = _GridRun(model, w, v)
    x, bits = np.array(x0, dtype=float), np.broadcast_to(nominal, (S, model.N)).copy()
    for sched in [s for s, e in events.items() if not e]:  # no measurement, no update: the open loop
        yield sched, run.finish(x, bits, 0), 0
    nodes = [(IntermittentKalmanFilter(model, batch=S), x, bits, [s for s, e in events.items() if e])]
    for k in range(model.N):
        nodes = yield from run.level(nodes, k, events)


class _GridRun:
    """The steps of :func:`closed_loop_grid`: each the arithmetic of :func:`_simulate` and
    :meth:`OnlineController._step` for a batch (exact tails, no interim decision or aims)."""

    def __init__(self, model: DesignModel, w, v):
        self.model, self.w, self.v = model, w, v
        self.solver = tail_solver(model)

    def level(self, nodes: list, k: int, events: dict):
        """Step k of every prefix alive (``(filter, x, bits, schedules)``, none written): the
        branches by their event at k, the tails due at k in one call, the schedules that end
        at k finished (yielded); returns the prefixes alive at k + 1."""
        m = self.model
        branches = []  # (filter, x, bits, updated, schedules ending at k, schedules going on)
        for f, x, bits, group in nodes:
            split: dict = {}
            for sched in group:
                split.setdefault(events[sched].get(k, (False, False)), []).append(sched)
            for (measured, updated), members in split.items():
                g = copy.copy(f) if len(split) > 1 else f  # a node's filter is its own, used once
                if measured:
                    g.correct(m.output(x) + self.v[..., k, :])
                ends = [s for s in members if max(events[s]) == k]
                rest = [s for s in members if max(events[s]) > k]
                branches.append((g, x, bits, updated, ends, rest))
        due = [b for b in branches if b[3]]
        tails = iter(self.solver.solve_batches([b[0].x for b in due], k) if due else ())
        alive = []
        for g, x, bits, updated, ends, rest in branches:
            if updated:
                bits = bits.copy()
                bits[:, k:] = next(tails).bits
            bit = bits[:, k].copy()
            if rest:
                g.predict(m.inputs(bit))
            x = m.step(x, m.inputs(bit)) + self.w[..., k, :] @ m.Bw.T
            for sched in ends:
                yield sched, self.finish(x, bits, k + 1), x.shape[0] * len(sched[1])
            if rest:
                alive.append((g, x, bits, rest))
        return alive

    def finish(self, x, bits, k: int) -> np.ndarray:
        """The cost of a run from step k on with its bits fixed (no filter: it steers nothing now)."""
        m = self.model
        for i in range(k, m.N):
            x = m.step(x, m.inputs(bits[:, i].copy())) + self.w[..., i, :] @ m.Bw.T
        states = np.empty((x.shape[0], m.N + 1, m.n_states))  # the layout closed_loop takes x(N) from
        states[:, m.N] = x
        return m.weighted_cost(states[:, m.N] - m.xd)
