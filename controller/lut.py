"""The lookup table of stored update sequences (Section V-B4, Fig. 11).

With one measurement at T_l and one update at T_u (no earlier update), the estimate
at T_u is an affine function of the scalar measurement y(T_l) (eqs. 3-5 with the
nominal inputs), so the optimal tail is a piecewise-constant function of y: a
partition of the measured value into intervals, each selecting one stored
sequence. A device stores the breakpoints and the sequences instead of solving
integer programs online.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .kalman import covariance_history, gain
from .model import DesignModel, ModelError
from .noise import normal_cdf
from .openloop import nominal_trajectory
from .tails import tail_solver

__all__ = [
    "LookupTable",
    "PlanLookupTable",
    "UpdateTable",
    "build_lookup_table",
    "build_plan_table",
    "estimate_from_measurement",
    "packed_tails",
    "plan_fingerprint",
    "schedule_fingerprint",
]


def estimate_from_measurement(model: DesignModel, bits, Tl: int, Tu: int, y) -> np.ndarray:
    r"""The estimate :math:`\hat x(T_u)` as an affine function of y(T_l), eqs. (3)-(5).

    :math:`\hat x(T_l/T_l) = \hat x(T_l) + K (y - C \hat x(T_l) - d_y)` with the prior
    mean from the nominal inputs, then predicted to T_u with them.
    """
    if model.n_outputs != 1:
        raise ModelError("C", "the lookup table partitions a scalar measurement (C must have one row)")
    y = np.atleast_1d(np.asarray(y, dtype=float))
    prior = nominal_trajectory(model, bits)[Tl]
    K = gain(covariance_history(model, ()).prior[Tl], model.C, model.R)[:, 0]
    post = prior + np.outer(y - model.output(prior)[0], K)  # y - C x - d_y
    u = model.inputs(bits)
    x = post
    for k in range(Tl, Tu):
        x = model.step(x, u[k])
    return x


@dataclass(frozen=True)
class LookupTable:
    """Stored tails for a measurement at ``measure_step`` and an update at ``update_step``.

    ``breakpoints`` (ascending, length m - 1) split the measured value into m
    intervals; interval j selects ``sequences[index[j]]``. ``probability[i]`` is
    the Monte Carlo frequency with which sequence i is the optimum, and
    ``interval_probability[j]`` the probability that the measurement falls in interval
    j under its Gaussian law (the sub-range probabilities of Fig. 11a; the outer
    intervals reach to infinity, as :meth:`select` does).
    """

    measure_step: int
    update_step: int
    breakpoints: np.ndarray
    index: np.ndarray
    sequences: np.ndarray
    probability: np.ndarray
    y_range: tuple[float, float]
    samples: int
    allowed: np.ndarray | None = None  # indices of the sequences a truncated table keeps
    fingerprint: str = ""  # of the design model and nominal sequence it was made for (:func:`plan_fingerprint`)
    interval_probability: np.ndarray | None = None  # None in a table written before it was kept

    @property
    def n_bits(self) -> int:
        return self.sequences.shape[1]

    def coverage(self) -> np.ndarray:
        """Probability that the optimal update is stored, against the number stored (Fig. 11b)."""
        return np.cumsum(np.sort(self.probability)[::-1])

    def select(self, y: float) -> np.ndarray:
        """The stored sequence for a measured value y."""
        return self.sequences[self.index[int(np.searchsorted(self.breakpoints, y, side="right"))]]

    def truncated(self, keep: int) -> LookupTable:
        """Keep the ``keep`` most probable sequences (a device with less memory)."""
        order = np.argsort(self.probability, kind="stable")[::-1][:keep]
        return replace(self, allowed=np.sort(order))

    def lookup(self, model: DesignModel, xhat, k: int, y: float | None = None):
        """Bits and predicted cost for the update at step k (the :class:`OnlineController` hook).

        With all sequences stored the interval of y selects the optimum; with a
        truncated table the best stored sequence for ``xhat`` is chosen.
        """
        if k != self.update_step:
            raise ModelError("lookup table", f"stores updates at step {self.update_step}, not {k}")
        solver = tail_solver(model)
        if self.allowed is None and y is not None:
            bits = self.select(float(y))
            return bits, float(_tail_costs(solver, bits[None, :], xhat, k)[0])
        return _least_cost(solver, self.sequences if self.allowed is None else self.sequences[self.allowed], xhat, k)

    def check_fits(self, model: DesignModel) -> None:
        """That the table can serve this design model's horizon: its steps inside it and every
        stored tail of N - update_step bits (else a :class:`ModelError` naming the field)."""
        _check_tails("sequences", self.sequences, model.N, self.measure_step, self.update_step)

    def to_json(self) -> dict:
        return {
            "fingerprint": self.fingerprint,
            "measure_step": self.measure_step,
            "update_step": self.update_step,
            "breakpoints": self.breakpoints.tolist(),
            "index": self.index.tolist(),
            "sequences": self.sequences.tolist(),
            "probability": self.probability.tolist(),
            "y_range": list(self.y_range),
            "samples": self.samples,
            "allowed": None if self.allowed is None else self.allowed.tolist(),
            "interval_probability": None if self.interval_probability is None else self.interval_probability.tolist(),
        }

    @classmethod
    def from_json(cls, data: dict) -> LookupTable:
        """A table from :meth:`to_json`, every field checked; a :class:`ModelError` names the field."""
        if not isinstance(data, dict):
            raise ModelError("lookup table", f"must be a JSON object, got {type(data).__name__}")
        missing = [k for k in _JSON_FIELDS if k not in data]
        if missing:
            raise ModelError("lookup table", f"missing {', '.join(missing)} (made by another tool or version?)")
        seqs = _integers(data, "sequences", ndim=2, low=0, high=1)
        n_seq = len(seqs)
        index = _integers(data, "index", ndim=1, low=0, high=n_seq - 1)
        breakpoints = _numbers(data, "breakpoints", ndim=1)
        if len(index) != len(breakpoints) + 1:
            raise _field("index", f"has {len(index)} intervals but there are {len(breakpoints)} breakpoints")
        if np.any(np.diff(breakpoints) <= 0):
            raise _field("breakpoints", "must be strictly increasing")
        probability = _numbers(data, "probability", ndim=1)
        if len(probability) != n_seq or np.any((probability < 0) | (probability > 1)):
            raise _field("probability", f"must be {n_seq} numbers in [0, 1]")
        y_range = _numbers(data, "y_range", ndim=1)
        if len(y_range) != 2 or y_range[0] > y_range[1]:
            raise _field("y_range", f"must be [low, high], got {data['y_range']!r}")
        allowed = None if data.get("allowed") is None else _integers(data, "allowed", ndim=1, low=0, high=n_seq - 1)
        fingerprint = data["fingerprint"]
        if not isinstance(fingerprint, str) or not fingerprint:
            raise _field("fingerprint", "must be the text written by onoff-cosim lut")
        measure, update = _step(data, "measure_step"), _step(data, "update_step")
        if update < measure:
            raise _field("update_step", f"{update} precedes the measurement at {measure}")
        samples = _step(data, "samples")
        interval_p = None
        if data.get("interval_probability") is not None:
            interval_p = _numbers(data, "interval_probability", ndim=1)
            if len(interval_p) != len(index) or np.any((interval_p < 0) | (interval_p > 1)):
                raise _field("interval_probability", f"must be {len(index)} numbers in [0, 1], one per interval")
        return cls(
            measure,
            update,
            breakpoints,
            index,
            seqs.astype(np.int8),
            probability,
            tuple(y_range),
            samples,
            allowed,
            fingerprint,
            interval_p,
        )

    def to_c_header(self, name: str = "onoff_lut") -> str:
        """A C header for a microcontroller: breakpoints, interval-to-sequence map, packed sequences."""
        n_int = len(self.index)
        packed = packed_tails(self.sequences)
        lines = [
            "/* Lookup table of stored ON-OFF update sequences (Edamana & Oldham, Section V-B4).",
            f" * Measure at step {self.measure_step}, update at step {self.update_step}; {len(packed)} sequences of",
            f" * {self.n_bits} bits (bit i = input at step {self.update_step} + i). Find the interval j of the",
            " * measured value y: the first j with y < breakpoints[j] (or the last interval), then",
            " * apply sequences[interval_sequence[j]]. */",
            f"#ifndef {name.upper()}_H",
            f"#define {name.upper()}_H",
            "#include <stdint.h>",
            f"#define {name.upper()}_MEASURE_STEP {self.measure_step}",
            f"#define {name.upper()}_UPDATE_STEP {self.update_step}",
            f"#define {name.upper()}_BITS {self.n_bits}",
            f"#define {name.upper()}_INTERVALS {n_int}",
            f"#define {name.upper()}_SEQUENCES {len(packed)}",
            f"static const float {name}_breakpoints[{max(1, n_int - 1)}] = {{"
            + ", ".join(map(_c_float, self.breakpoints if n_int > 1 else [0.0]))
            + "};",
            f"static const uint8_t {name}_interval_sequence[{n_int}] = {{"
            + ", ".join(str(int(i)) for i in self.index)
            + "};",
            f"static const uint32_t {name}_sequences[{len(packed)}] = {{"
            + ", ".join(f"0x{p:x}u" for p in packed)
            + "};",
            "#endif",
            "",
        ]
        return "\n".join(lines)


_JSON_FIELDS = (
    "fingerprint",
    "measure_step",
    "update_step",
    "breakpoints",
    "index",
    "sequences",
    "probability",
    "y_range",
    "samples",
)


def _tail_costs(solver, sequences: np.ndarray, xhat, Tu: int) -> np.ndarray:
    """The predicted cost ||G' b - r||^2 (eq. 7) of each stored tail b for the estimate."""
    r = solver.target(np.asarray(xhat, dtype=float), Tu)
    return np.sum((sequences @ solver.columns(Tu) - r) ** 2, axis=1)


def _least_cost(solver, sequences: np.ndarray, xhat, Tu: int) -> tuple[np.ndarray, float]:
    """The stored tail of least predicted cost for the estimate, and that cost."""
    costs = _tail_costs(solver, sequences, xhat, Tu)
    best = int(np.argmin(costs))
    return sequences[best], float(costs[best])


def packed_tails(sequences) -> list[int]:
    """Each tail as an integer, bit i the input at the update step + i (the C headers' form)."""
    return [int(sum(int(b) << i for i, b in enumerate(seq))) for seq in sequences]


def _check_tails(name: str, sequences: np.ndarray, N: int, measure: int, update: int) -> None:
    """Stored tails for the update at ``update`` after a measurement at ``measure``, horizon N."""
    if not measure <= update < N:
        raise _field("update_step", f"{update} must lie after the measurement at {measure} and before N = {N}")
    if sequences.ndim != 2 or len(sequences) == 0 or sequences.shape[1] != N - update:
        raise _field(
            name,
            f"holds tails of shape {sequences.shape}; the update at {update} of a horizon N = {N} needs at least "
            f"one tail of {N - update} bits",
        )


def _field(name: str, message: str) -> ModelError:
    return ModelError("lookup table", f"{name}: {message}")


def _step(data: dict, name: str) -> int:
    value = data[name]
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise _field(name, f"must be a whole number >= 0, got {value!r}")
    return value


def _numbers(data: dict, name: str, *, ndim: int) -> np.ndarray:
    value = data[name]

    def leaves(v):
        return [x for item in v for x in leaves(item)] if isinstance(v, list) else [v]

    if not isinstance(value, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in leaves(value)
    ):
        raise _field(name, f"must be a list of numbers, got {str(value)[:60]}")
    try:
        arr = np.array(value, dtype=float)
    except ValueError:
        raise _field(name, "must be a rectangular list") from None
    if arr.ndim != ndim and not (arr.size == 0 and ndim >= 1):
        raise _field(name, f"must be {ndim}-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _field(name, "must be finite")
    return arr.reshape(-1) if ndim == 1 else arr


def _integers(data: dict, name: str, *, ndim: int, low: int, high: int) -> np.ndarray:
    arr = _numbers(data, name, ndim=ndim)
    if np.any(arr != np.round(arr)) or np.any((arr < low) | (arr > high)):
        bad = arr[(arr != np.round(arr)) | (arr < low) | (arr > high)][0]
        raise _field(name, f"entry {bad:g} is not a whole number in {low}..{high}")
    return arr.astype(np.int64)


def plan_fingerprint(model: DesignModel, bits, Tl: int, Tu: int) -> str:
    """A short hash of what a table is valid for: the design model, the nominal sequence and (Tl, Tu)."""
    import hashlib

    h = hashlib.sha256()
    for arr in (model.A, model.B, model.Bw, model.C, model.Q, model.R, model.P0, model.W, model.xd, model.x0) + (
        () if not model.offset.any() else (model.offset,)  # an eq. (1) model keeps its fingerprint
    ):
        h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    if model.output_offset.any():  # a model without one keeps its fingerprint
        h.update(b"output_offset" + np.ascontiguousarray(model.output_offset, dtype=float).tobytes())
    h.update(np.asarray(model.levels + (model.Ts,), dtype=float).tobytes())
    h.update(np.asarray([model.N, Tl, Tu], dtype=np.int64).tobytes())
    h.update(np.asarray(bits, dtype=np.int8).tobytes())
    return h.hexdigest()[:16]


def build_lookup_table(
    model: DesignModel, bits, Tl: int, Tu: int, *, samples: int = 1000, seed: int = 0, tol: float = 1e-12
) -> LookupTable:
    """Build the table from the Monte Carlo measurements y(T_l) of the open-loop motion.

    The measured values are drawn from their law (Gaussian, from the open-loop
    covariance and R); the optimal tail is computed for each. The partition's
    breakpoints between neighbouring samples with different optima are located by
    bisection on y to ``tol`` (relative to the measured range). An optimum that no
    sample needed (a narrow interval between two sampled ones) is not stored: the
    table covers what the Monte Carlo measurements need, as in the paper.
    """
    for name, step in (("measurement step", Tl), ("update step", Tu)):  # an update at the measurement is allowed
        model.check_times((step,), name=name)
    if Tu < Tl:
        raise ModelError("update time", f"{Tu} precedes the measurement at {Tl}")
    rng = np.random.default_rng(seed)
    prior = nominal_trajectory(model, bits)[Tl]
    var = float((model.C @ covariance_history(model, ()).prior[Tl] @ model.C.T + model.R)[0, 0])
    y_mean, y_std = float(model.output(prior)[0]), float(np.sqrt(var))  # in the sensor's units, with d_y
    ys = np.sort(y_mean + y_std * rng.standard_normal(samples))
    solver = tail_solver(model)
    best = solver.solve_batch(estimate_from_measurement(model, bits, Tl, Tu, ys), Tu).bits

    def optimum(y: float) -> np.ndarray:
        return solver.solve_batch(estimate_from_measurement(model, bits, Tl, Tu, [y]), Tu).bits[0]

    codes = best @ (1 << np.arange(best.shape[1]))
    uniq, inverse, counts = np.unique(codes, return_inverse=True, return_counts=True)
    sequences = ((uniq[:, None] >> np.arange(best.shape[1])) & 1).astype(np.int8)
    probability = counts / samples
    span = ys[-1] - ys[0] if samples > 1 else 1.0
    breakpoints, index = [], [int(inverse[0])]
    for j in range(1, samples):
        if codes[j] == codes[j - 1]:
            continue
        lo, hi = ys[j - 1], ys[j]
        code_lo = codes[j - 1]
        while hi - lo > tol * span:
            mid = 0.5 * (lo + hi)
            if int(optimum(mid) @ (1 << np.arange(best.shape[1]))) == code_lo:
                lo = mid
            else:
                hi = mid
        breakpoints.append(0.5 * (lo + hi))
        index.append(int(inverse[j]))
    return LookupTable(
        Tl,
        Tu,
        np.asarray(breakpoints),
        np.asarray(index),
        sequences,
        probability,
        (float(ys[0]), float(ys[-1])),
        samples,
        fingerprint=plan_fingerprint(model, bits, Tl, Tu),
        interval_probability=np.diff(normal_cdf((np.r_[-np.inf, breakpoints, np.inf] - y_mean) / y_std)),
    )


# -- plans with several measurements: one table per update ------------------------------------------


@dataclass(frozen=True)
class UpdateTable:
    """The stored tails of one update of a plan, keyed by the measurements before it.

    With more than one measurement (or an earlier update) the estimate at the update is no
    longer a function of one scalar, so the table keeps the tails that were optimal in a
    Monte Carlo of the plan's closed loop (the sequences a device stores), and an update
    takes the stored tail of least predicted cost for its estimate, eq. (7) over the stored
    set. That is the exact optimum whenever the optimum is stored: ``coverage`` is the share
    of updates in fresh draws (not the ones the table was built from) for which it was.
    """

    update_step: int
    measured_before: tuple[int, ...]
    sequences: np.ndarray  # (m, N - update_step) bits
    probability: np.ndarray  # (m,) how often each was the optimum in the building draws
    coverage: float

    def choose(self, solver, xhat) -> tuple[np.ndarray, float]:
        """The stored tail of least predicted cost ||G' b - r||^2 for the estimate, and that cost."""
        return _least_cost(solver, self.sequences, xhat, self.update_step)

    def stores(self, bits) -> np.ndarray:
        """Whether each of the tails ``bits`` (S, N - update_step) is among the stored ones."""
        stored = {seq.tobytes() for seq in np.asarray(self.sequences, dtype=np.int8)}
        return np.array([row.tobytes() in stored for row in np.asarray(bits, dtype=np.int8)])


def schedule_fingerprint(
    model: DesignModel, bits, measurement_times, update_times, interim=None, *, digits: int = 16, aims=None
) -> str:
    """A short hash of what a plan table is valid for: the design model, the nominal sequence,
    the measurement times, the update times, the plan's interim decision and its hedged
    updates' aims, if any (a table of one plan never fits another); ``digits=64``: the whole
    SHA-256 (the plan's digest)."""
    import hashlib

    h = hashlib.sha256(plan_fingerprint(model, bits, 0, 0).encode())
    h.update(np.asarray([len(measurement_times), *measurement_times, *update_times], dtype=np.int64).tobytes())
    if interim is not None:
        steps = (interim.measure_step, interim.first_step, interim.update_step)
        h.update(np.asarray(steps, dtype=np.int64).tobytes() + np.asarray(interim.edges, dtype=float).tobytes())
        h.update(np.ascontiguousarray(interim.choices, dtype=np.int8).tobytes())
    if aims is not None and np.any(np.asarray(aims) != 0):
        h.update(b"aims" + np.ascontiguousarray(aims, dtype=np.float64).tobytes())
    return h.hexdigest()[:digits]


@dataclass(frozen=True)
class PlanLookupTable:
    """The lookup tables of a whole plan: one :class:`UpdateTable` per update time."""

    measurement_times: tuple[int, ...]
    update_times: tuple[int, ...]
    tables: tuple[UpdateTable, ...]
    samples: int
    fingerprint: str

    def made_for(self, model: DesignModel, bits, measurement_times, update_times, interim=None) -> bool:
        """Whether these tables are for this plan: its times and its fingerprint."""
        plan = (tuple(measurement_times), tuple(update_times))
        return (self.measurement_times, self.update_times) == plan and self.fingerprint == schedule_fingerprint(
            model, bits, *plan, interim
        )

    def lookup(self, model: DesignModel, xhat, k: int, y: float | None = None):
        """Bits and predicted cost for the update at step k (the :class:`OnlineController` hook)."""
        for table in self.tables:
            if table.update_step == k:
                return table.choose(tail_solver(model), xhat)
        raise ModelError("lookup table", f"stores updates at {list(self.update_times)}, not at {k}")

    def check_fits(self, model: DesignModel) -> None:
        """That the tables can serve this design model's horizon: one per update time, each
        update inside it, after the first measurement, with tails of N - update_step bits."""
        first = self.measurement_times[0] if self.measurement_times else model.N
        if [t.update_step for t in self.tables] != list(self.update_times):
            raise _field("tables", f"must be one table per update time {list(self.update_times)}")
        for i, t in enumerate(self.tables):
            _check_tails(f"tables[{i}].sequences", t.sequences, model.N, first, t.update_step)

    def to_json(self) -> dict:
        return {
            "kind": "plan",
            "fingerprint": self.fingerprint,
            "measurement_times": list(self.measurement_times),
            "update_times": list(self.update_times),
            "samples": self.samples,
            "tables": [
                {
                    "update_step": t.update_step,
                    "measured_before": list(t.measured_before),
                    "sequences": t.sequences.tolist(),
                    "probability": t.probability.tolist(),
                    "coverage": t.coverage,
                }
                for t in self.tables
            ],
        }

    @classmethod
    def from_json(cls, data: dict) -> PlanLookupTable:
        """A table from :meth:`to_json`, every field checked; a :class:`ModelError` names the field."""
        fingerprint = data.get("fingerprint")
        if not isinstance(fingerprint, str) or not fingerprint:
            raise _field("fingerprint", "must be the text written by onoff-cosim lut")
        times = tuple(_integers(data, "measurement_times", ndim=1, low=0, high=1 << 30).tolist())
        updates = tuple(_integers(data, "update_times", ndim=1, low=0, high=1 << 30).tolist())
        entries = data.get("tables")
        if not isinstance(entries, list) or len(entries) != len(updates):
            raise _field("tables", f"must be one table per update time ({len(updates)})")
        tables = []
        for i, entry in enumerate(entries):
            if not isinstance(entry, dict):
                raise _field(f"tables[{i}]", "must be a JSON object")
            seqs = _integers(entry, "sequences", ndim=2, low=0, high=1)
            probability = _numbers(entry, "probability", ndim=1)
            coverage = _numbers({"coverage": [entry.get("coverage")]}, "coverage", ndim=1)[0]
            if len(probability) != len(seqs) or not 0 <= coverage <= 1 or _step(entry, "update_step") != updates[i]:
                raise _field(f"tables[{i}]", "sequences, probability, coverage or update_step do not fit")
            before = tuple(_integers(entry, "measured_before", ndim=1, low=0, high=1 << 30).tolist())
            tables.append(UpdateTable(updates[i], before, seqs.astype(np.int8), probability, float(coverage)))
        return cls(times, updates, tuple(tables), _step(data, "samples"), fingerprint)

    def to_c_header(self, model: DesignModel, name: str = "onoff_lut") -> str:
        """A C header: per update, the stored tails packed in bits, the weighted input columns
        G (one row per tail input) and the target map r = M xhat + c, so that a device picks
        the stored tail b of least ||G' b - r||^2 for its estimate (what :meth:`lookup` does)."""
        N = name.upper()
        lines = [
            "/* Lookup tables of stored ON-OFF update sequences for a whole plan (onoff-cosim lut).",
            f" * Measurements at {list(self.measurement_times)}, updates at {list(self.update_times)}. At update j,",
            " * compute r = M_j xhat + c_j, then apply the stored tail b (bit i: the input at the update",
            " * step + i) of least sum_k (sum_i b_i G_j[i][k] - r_k)^2. */",
            f"#ifndef {N}_H",
            f"#define {N}_H",
            "#include <stdint.h>",
            f"#define {N}_STATES {model.n_states}",
            f"#define {N}_UPDATES {len(self.tables)}",
        ]
        solver = tail_solver(model)
        for j, t in enumerate(self.tables):
            lines += _c_update_table(f"{name}_{j}", t, solver)
        return "\n".join(lines + ["#endif", ""])


def _c_float(value: float) -> str:
    """A C float constant (``5`` is an int in C: ``5.0f``, not ``5f``)."""
    text = f"{float(value):.9g}"
    return text + ("f" if any(c in text for c in ".e") else ".0f")


def _c_floats(name: str, values) -> str:
    """A C array of floats, braces nested as its shape (1-D or 2-D)."""
    arr = np.asarray(values, dtype=float)
    shape = "".join(f"[{d}]" for d in arr.shape)
    rows = [arr] if arr.ndim == 1 else list(arr)
    inner = ["{" + ", ".join(map(_c_float, row)) + "}" for row in rows]
    return f"static const float {name}{shape} = " + (inner[0] if arr.ndim == 1 else "{" + ", ".join(inner) + "}") + ";"


def _c_update_table(prefix: str, table: UpdateTable, solver) -> list[str]:
    """One update's arrays in C: its step, packed tails, G, M and c."""
    m, n_bits = table.sequences.shape
    M, c = solver.target_map(table.update_step)
    if n_bits <= 64:  # bit i of sequence s: (sequences[s] >> i) & 1
        packed = packed_tails(table.sequences)
        sequences = f"static const uint64_t {prefix}_sequences[{m}] = {{" + ", ".join(f"0x{p:x}ull" for p in packed)
    else:  # longer tails: one byte a bit, sequences[s][i]
        rows = ", ".join("{" + ", ".join(map(str, seq)) + "}" for seq in table.sequences)
        sequences = f"static const uint8_t {prefix}_sequences[{m}][{n_bits}] = {{{rows}"
    return [
        f"#define {prefix.upper()}_STEP {table.update_step}",
        f"#define {prefix.upper()}_BITS {n_bits}",
        f"#define {prefix.upper()}_SEQUENCES {m}",
        sequences + "};",
        _c_floats(f"{prefix}_G", solver.columns(table.update_step)),
        _c_floats(f"{prefix}_M", M),
        _c_floats(f"{prefix}_c", c),
    ]


def build_plan_table(
    model: DesignModel, bits, measurement_times, update_times, *, samples: int = 1000, seed: int = 0, interim=None
) -> PlanLookupTable:
    """The tables of a plan with any number of measurements and updates.

    The plan's closed loop (with its ``interim`` decision, if any) runs on the design model for
    ``samples`` draws (exact tails); the tails solved at each update are stored with their
    frequencies. The coverage of each table is measured on as many fresh draws (seed
    ``seed + 1``): the share of updates whose optimum the table stores.
    """
    from .noise import draw_noise
    from .online import closed_loop

    times, updates = tuple(measurement_times), tuple(update_times)
    built, check = (
        closed_loop(model, bits, times, updates, draw_noise(model, np.random.default_rng(s), samples), interim=interim)
        for s in (seed, seed + 1)
    )
    tables = []
    for Tu in updates:
        codes, counts = np.unique(built.tail_bits[Tu], axis=0, return_counts=True)
        order = np.argsort(-counts, kind="stable")
        table = UpdateTable(
            Tu, tuple(t for t in times if t <= Tu), codes[order].astype(np.int8), counts[order] / samples, 0.0
        )
        tables.append(replace(table, coverage=float(np.mean(table.stores(check.tail_bits[Tu])))))
    return PlanLookupTable(
        times, updates, tuple(tables), samples, schedule_fingerprint(model, bits, times, updates, interim)
    )
