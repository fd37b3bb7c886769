"""The online controller (filter, sensor schedule, tail updates) and the closed loop on the design model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kalman import IntermittentKalmanFilter
from .model import DesignModel, ModelError
from .tails import TailResult, tail_solver

__all__ = ["ClosedLoopResult", "NoiseDraws", "OnlineController", "closed_loop", "draw_noise"]


@dataclass(frozen=True)
class NoiseDraws:
    """Random inputs of one run (shapes (n,), (N, m), (N, p)) or of S runs (a leading S axis).

    Drawn in a fixed order from one generator, so a seed fixes every number:
    x(0) ~ N(x0, P0), then w(0..N-1) ~ N(0, Q), then v(0..N-1) ~ N(0, R).
    """

    x0: np.ndarray
    w: np.ndarray
    v: np.ndarray


def _gaussian(rng: np.random.Generator, cov: np.ndarray, size: tuple) -> np.ndarray:
    """Zero-mean draws with covariance ``cov`` (PSD allowed), shape size + (dim,)."""
    vals, vecs = np.linalg.eigh(cov)
    factor = vecs * np.sqrt(np.clip(vals, 0.0, None))
    z = rng.standard_normal(size + (cov.shape[0],))
    return z @ factor.T


def draw_noise(model: DesignModel, rng: np.random.Generator, samples: int | None = None) -> NoiseDraws:
    """Draw x(0), w and v for one run (``samples=None``) or S runs."""
    lead = () if samples is None else (int(samples),)
    x0 = model.x0 + _gaussian(rng, model.P0, lead)
    w = _gaussian(rng, model.Q, lead + (model.N,))
    v = _gaussian(rng, model.R, lead + (model.N,))
    return NoiseDraws(x0=x0, w=w, v=v)


class OnlineController:
    """The controller as it runs on the device: configure once, then ``reset()`` and ``step()``.

    At each control step k the caller asks :meth:`measures` whether the sensor is
    read, passes the measurement (if any) to :meth:`command`, which corrects the
    filter (eq. 4), re-solves the binary tail at update times (eq. 7) and returns
    the ON/OFF bit for step k; after applying it the caller calls
    :meth:`advance` with the applied input (the filter's prediction, eqs. 3, 5).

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
    ):
        self.model = model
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
        if batch is not None and method != "exact":
            raise ModelError("method", "batch closed loops use the exact tail solver only")
        self.method = method
        self.batch = batch
        if lut is not None:
            if batch is not None:
                raise ModelError("lookup table", "batch closed loops solve tails; use the table in single runs")
            if lut.measure_step not in self.times or lut.update_step not in self._update_set:
                raise ModelError(
                    "lookup table",
                    f"stores a measurement at {lut.measure_step} and an update at {lut.update_step}, but the plan "
                    f"measures at {sorted(self.times)} and updates at {list(self.updates)}",
                )
        self.lut = lut
        self.solver = tail_solver(model, time_limit=time_limit)
        self.reset()

    def reset(self) -> None:
        """Start a new run: filter at (x0, P0), the nominal input sequence."""
        self.filter = IntermittentKalmanFilter(self.model, batch=self.batch)
        shape = (self.model.N,) if self.batch is None else (self.batch, self.model.N)
        self.bits = np.broadcast_to(self.nominal, shape).copy()
        self.tail_costs: dict[int, np.ndarray | float] = {}
        self.tail_results: list[TailResult] = []
        self.ip_solved = 0
        self.last_y = None

    def measures(self, k: int) -> bool:
        """Whether the sensor is read at step k."""
        return k in self.times

    def command(self, k: int, y=None):
        """The bit for step k, after correcting with y (if measured) and updating (if due)."""
        if k in self.times:
            if y is None:
                raise ModelError("y", f"step {k} is a measurement time but no measurement was given")
            self.filter.correct(y)
            self.last_y = y
        if k in self._update_set:
            self._update(k)
        return self.bits[..., k]

    def _update(self, k: int) -> None:
        xhat = self.filter.x
        if self.lut is not None:
            y = None if self.last_y is None else float(np.ravel(self.last_y)[0])
            bits, cost = self.lut.lookup(self.model, xhat, k, y=y)
            self.bits[..., k:] = bits
            self.tail_costs[k] = cost
            return
        if self.batch is not None:
            res = self.solver.solve_batch(xhat, k)
            self.bits[:, k:] = res.bits
            self.tail_costs[k] = res.costs
            self.ip_solved += xhat.shape[0]
            return
        res = self.solver.solve(xhat, k, method=self.method)
        self.ip_solved += 1
        self.tail_results.append(res)
        if not res.success:
            # keep the previous plan rather than apply nothing; the result says why
            self.tail_costs[k] = float("nan")
            return
        self.bits[k:] = res.bits
        self.tail_costs[k] = res.cost

    def advance(self, u) -> None:
        """Predict the filter one step with the applied input u (volts)."""
        self.filter.predict(u)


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


def closed_loop(
    model: DesignModel,
    nominal_bits,
    measurement_times,
    update_times,
    draws: NoiseDraws,
    *,
    method: str = "exact",
) -> ClosedLoopResult:
    """Run the closed loop on the design model itself, for all draws at once.

    x(k+1) = A x(k) + B u(k) + B_w w(k), y(k) = C x(k) + v(k), eq. (1).
    """
    x = np.atleast_2d(np.asarray(draws.x0, dtype=float))
    S = x.shape[0]
    w = np.asarray(draws.w).reshape(S, model.N, -1)
    v = np.asarray(draws.v).reshape(S, model.N, -1)
    ctrl = OnlineController(
        model, nominal_bits, measurement_times, update_times, method=method, batch=S if method == "exact" else None
    )
    states = np.empty((S, model.N + 1, model.n_states))
    estimates = np.empty_like(states)
    applied = np.empty((S, model.N), dtype=np.int8)
    Bu = model.B[:, 0]
    if ctrl.batch is None:
        return _closed_loop_serial(model, ctrl, x, w, v, method)
    for k in range(model.N):
        states[:, k] = x
        estimates[:, k] = ctrl.filter.x
        y = x @ model.C.T + v[:, k] if ctrl.measures(k) else None
        b = ctrl.command(k, y)
        applied[:, k] = b
        u = model.inputs(b)
        x = x @ model.A.T + np.multiply.outer(u, Bu) + w[:, k] @ model.Bw.T
        ctrl.advance(u)
    states[:, model.N] = x
    estimates[:, model.N] = ctrl.filter.x
    err = x - model.xd
    return ClosedLoopResult(
        x, model.weighted_cost(err), dict(ctrl.tail_costs), applied, states, estimates, ctrl.ip_solved
    )


def _closed_loop_serial(model, ctrl, x, w, v, method) -> ClosedLoopResult:
    """One run at a time (for the Bonmin and CPLEX backends)."""
    S = x.shape[0]
    results = []
    for s in range(S):
        draws = NoiseDraws(x[s], w[s], v[s])
        results.append(_single_run(model, ctrl, draws))
    tails = {Tu: np.array([r[4][Tu] for r in results]) for Tu in results[0][4]} if results else {}
    return ClosedLoopResult(
        np.array([r[0][-1] for r in results]),
        np.array([model.weighted_cost(r[0][-1] - model.xd) for r in results]),
        tails,
        np.array([r[2] for r in results]),
        np.array([r[0] for r in results]),
        np.array([r[1] for r in results]),
        sum(r[3] for r in results),
    )


def _single_run(model, ctrl: OnlineController, draws: NoiseDraws):
    ctrl.reset()
    x = np.array(draws.x0, dtype=float)
    states, estimates, bits = [x.copy()], [ctrl.filter.x.copy()], []
    for k in range(model.N):
        y = model.C @ x + draws.v[k] if ctrl.measures(k) else None
        b = int(ctrl.command(k, y))
        u = model.levels[b]
        x = model.A @ x + model.B[:, 0] * u + model.Bw @ draws.w[k]
        ctrl.advance(u)
        bits.append(b)
        states.append(x.copy())
        estimates.append(ctrl.filter.x.copy())
    return np.array(states), np.array(estimates), np.array(bits), ctrl.ip_solved, dict(ctrl.tail_costs)
