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
from .openloop import nominal_trajectory
from .tails import tail_solver

__all__ = ["LookupTable", "build_lookup_table", "estimate_from_measurement"]


def estimate_from_measurement(model: DesignModel, bits, Tl: int, Tu: int, y) -> np.ndarray:
    r"""The estimate :math:`\hat x(T_u)` as an affine function of y(T_l), eqs. (3)-(5).

    :math:`\hat x(T_l/T_l) = \hat x(T_l) + K (y - C \hat x(T_l))` with the prior
    mean from the nominal inputs, then predicted to T_u with them.
    """
    if model.n_outputs != 1:
        raise ModelError("C", "the lookup table partitions a scalar measurement (C must have one row)")
    y = np.atleast_1d(np.asarray(y, dtype=float))
    prior = nominal_trajectory(model, bits)[Tl]
    K = gain(covariance_history(model, ()).prior[Tl], model.C, model.R)[:, 0]
    post = prior + np.outer(y - (model.C @ prior)[0], K)
    u = model.inputs(bits)
    x = post
    for k in range(Tl, Tu):
        x = x @ model.A.T + model.B[:, 0] * u[k]
    return x


@dataclass(frozen=True)
class LookupTable:
    """Stored tails for a measurement at ``measure_step`` and an update at ``update_step``.

    ``breakpoints`` (ascending, length m - 1) split the measured value into m
    intervals; interval j selects ``sequences[index[j]]``. ``probability[i]`` is
    the Monte Carlo frequency with which sequence i is the optimum.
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
        r = solver.target(np.asarray(xhat, dtype=float), k)
        G = solver.columns(k)
        allowed = self.allowed
        if allowed is None and y is not None:
            bits = self.select(float(y))
        else:
            cand = self.sequences if allowed is None else self.sequences[allowed]
            costs = np.sum((cand @ G - r) ** 2, axis=1)
            bits = cand[int(np.argmin(costs))]
        return bits, float(np.sum((bits @ G - r) ** 2))

    def to_json(self) -> dict:
        return {
            "measure_step": self.measure_step,
            "update_step": self.update_step,
            "breakpoints": self.breakpoints.tolist(),
            "index": self.index.tolist(),
            "sequences": self.sequences.tolist(),
            "probability": self.probability.tolist(),
            "y_range": list(self.y_range),
            "samples": self.samples,
            "allowed": None if self.allowed is None else self.allowed.tolist(),
        }

    @classmethod
    def from_json(cls, data: dict) -> LookupTable:
        try:
            return cls(
                int(data["measure_step"]),
                int(data["update_step"]),
                np.asarray(data["breakpoints"], dtype=float),
                np.asarray(data["index"], dtype=int),
                np.asarray(data["sequences"], dtype=np.int8),
                np.asarray(data["probability"], dtype=float),
                tuple(data["y_range"]),
                int(data["samples"]),
                None if data.get("allowed") is None else np.asarray(data["allowed"], dtype=int),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError("lookup table", f"malformed ({exc})") from None

    def to_c_header(self, name: str = "onoff_lut") -> str:
        """A C header for a microcontroller: breakpoints, interval-to-sequence map, packed sequences."""
        n_int = len(self.index)
        packed = [int(sum(int(b) << i for i, b in enumerate(seq))) for seq in self.sequences]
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
            + ", ".join(f"{v:.9g}f" for v in (self.breakpoints if n_int > 1 else [0.0]))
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
    model.check_times((Tl, Tu))
    if Tu < Tl:
        raise ModelError("update time", f"{Tu} precedes the measurement at {Tl}")
    rng = np.random.default_rng(seed)
    prior = nominal_trajectory(model, bits)[Tl]
    var = float((model.C @ covariance_history(model, ()).prior[Tl] @ model.C.T + model.R)[0, 0])
    ys = np.sort((model.C @ prior)[0] + np.sqrt(var) * rng.standard_normal(samples))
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
    )
