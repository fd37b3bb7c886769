"""Identify the discrete design model (A, B) at Ts from an FMU's own responses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plant import FMUPlant

__all__ = ["Identification", "identify"]


@dataclass(frozen=True)
class Identification:
    r"""Least-squares fit of :math:`x(k+1) = A x(k) + B u(k)` to sampled FMU responses.

    ``fit_error`` is :math:`\|X_+ - [A\,B][X; U]\|_F / \|X_+\|_F` over all samples:
    zero (to rounding) for a linear plant whose mapped outputs are its full state.
    """

    A: np.ndarray
    B: np.ndarray
    Ts: float
    fit_error: float
    samples: int

    def to_json(self) -> dict:
        return {
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "Ts": self.Ts,
            "fit_error": self.fit_error,
            "samples": self.samples,
        }


def identify(
    plant: FMUPlant, Ts: float, *, periods: int = 60, runs: int = 6, seed: int = 0, state_scale=None
) -> Identification:
    """Excite the FMU with random ON/OFF commands held over each period Ts (and, where the
    map has initial-state parameters, random initial states), sample the mapped state
    outputs at every period, and fit (A, B) by least squares. The disturbance input
    (if mapped) is held at zero. B is per unit of the input levels (volts)."""
    rng = np.random.default_rng(seed)
    n_sub = max(1, round(Ts / plant.spec.step))
    h = Ts / n_sub
    levels = plant.levels
    X, U, Xn = [], [], []
    n = len(plant.spec.map.state)
    # Without a given scale, later runs start from random states the size of half the
    # response that the first run (from rest) reached.
    scale = None if state_scale is None else np.asarray(state_scale, dtype=float)
    for run in range(runs):
        if run == 1 and scale is None:
            scale = 0.5 * np.abs(np.array(Xn)).max(axis=0)
        x0 = rng.normal(size=n) * scale if (plant.spec.map.initial_state and run) else np.zeros(n)
        plant.start(x0)
        plant.disturb(0.0, step=0, time=0.0)
        x = plant.state()
        for k in range(periods):
            bit = int(rng.integers(0, 2))
            plant.apply(bit, step=k, time=k * Ts)
            for j in range(n_sub):
                plant.advance((k * n_sub + j) * h, h, step=k)
            xn = plant.state()
            X.append(x)
            U.append([levels[bit]])
            Xn.append(xn)
            x = xn
    X, U, Xn = np.array(X), np.array(U), np.array(Xn)
    Z = np.hstack([X, U])
    # Scale columns so that states of very different size (rad vs rad/s) fit equally well.
    col = np.abs(Z).max(axis=0)
    col[col == 0] = 1.0
    theta, *_ = np.linalg.lstsq(Z / col, Xn, rcond=None)
    AB = (theta / col[:, None]).T
    resid = Xn - Z @ AB.T
    fit = float(np.linalg.norm(resid) / max(np.linalg.norm(Xn), 1e-300))
    return Identification(A=AB[:, :n], B=AB[:, n:], Ts=float(Ts), fit_error=fit, samples=len(X))
