"""The intermittent Kalman filter: predict every step, correct only at measurement steps (eqs. 3-7, 20-21)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import DesignModel

__all__ = [
    "CovarianceHistory",
    "IntermittentKalmanFilter",
    "corrected_covariance",
    "covariance_history",
    "gain",
    "standard_deviations",
]


def gain(P: np.ndarray, C: np.ndarray, R: np.ndarray) -> np.ndarray:
    r"""Kalman gain :math:`K = P C' (C P C' + R)^{-1}` of eq. (4).

    The pseudo-inverse serves the noise-free full-state case (C = I, R = 0,
    Section V-A), where :math:`C P C' + R` may be singular.
    """
    S = C @ P @ C.T + R
    return P @ C.T @ np.linalg.pinv(S, hermitian=True)


def corrected_covariance(P: np.ndarray, K: np.ndarray, C: np.ndarray) -> np.ndarray:
    r""":math:`P_{k/k} = P_k - K C P_k` of eq. (20) with the gain K of eq. (4), symmetrised."""
    out = P - K @ C @ P
    return 0.5 * (out + out.T)


@dataclass(frozen=True)
class CovarianceHistory:
    """Prior and posterior covariances of the filter over the horizon.

    ``prior[k]`` is :math:`P_k` before a measurement at step k (``prior[0] = P0``,
    ``prior[N]`` the final covariance), ``posterior[k]`` is :math:`P_{k/k}`
    (equal to ``prior[k]`` where no measurement is taken).
    """

    prior: np.ndarray
    posterior: np.ndarray
    times: tuple[int, ...]

    @property
    def final(self) -> np.ndarray:
        return self.prior[-1]


def covariance_history(model: DesignModel, times=()) -> CovarianceHistory:
    r"""Covariances of the intermittent filter with measurements at ``times``.

    Correction, eq. (20): :math:`P_{k/k} = P_k - P_k C'[C P_k C' + R]^{-1} C P_k`;
    prediction, eq. (21) one step at a time:
    :math:`P_{k+1} = A P_{k/k} A' + B_w Q B_w'`.
    """
    times = model.check_times(times)
    measured = set(times)
    n, N = model.n_states, model.N
    prior = np.empty((N + 1, n, n))
    post = np.empty((N, n, n))
    BQB = model.Bw @ model.Q @ model.Bw.T
    P = np.array(model.P0)
    for k in range(N):
        prior[k] = P
        if k in measured:
            K = gain(P, model.C, model.R)
            P = corrected_covariance(P, K, model.C)
        post[k] = P
        P = model.A @ P @ model.A.T + BQB
    prior[N] = P
    return CovarianceHistory(prior=prior, posterior=post, times=times)


class IntermittentKalmanFilter:
    r"""The online filter: estimates for one run or for a batch of runs at once.

    ``x`` has shape (n,) or (S, n) for S runs that share the schedule (the
    covariance does not depend on the data, so it is one matrix for all).

    * :meth:`correct` applies eq. (4) (and eq. (20) to P) with a measurement y,
    * :meth:`predict` applies one step of eqs. (3)/(5) and (6)/(21) with the
      input actually applied.
    """

    def __init__(self, model: DesignModel, *, batch: int | None = None, memo: dict | None = None):
        """``memo``: the covariances of earlier runs with the same schedule, kept by the caller
        (see :meth:`correct`); the matrices in it are computed once and shared, never written."""
        self.model = model
        self.k = 0
        x0 = np.array(model.x0, dtype=float)
        self.x = x0 if batch is None else np.tile(x0, (batch, 1))
        self.P = np.array(model.P0, dtype=float)
        self.innovation = None  # y - C x - d_y before the last correction
        self._BQB = model.Bw @ model.Q @ model.Bw.T
        self._memo = memo
        self._resume = None  # after skip(): the schedule's P(k/k), which the prediction starts from

    def _covariance(self, key: tuple, compute):
        """``compute()`` or, with a memo, what it gave the first time: the covariance does not
        depend on the data, only on where the filter corrects, so a caller that corrects at the
        same steps every run (the online controller) computes each matrix once."""
        if self._memo is None:
            return compute()
        got = self._memo.get(key)
        if got is None:
            got = self._memo[key] = compute()
            for a in got:
                a.setflags(write=False)
        return got

    def correct(self, y) -> None:
        """Measurement update at the current step, eq. (4)."""
        m = self.model

        def covariance():
            K = gain(self.P, m.C, m.R)
            return K, corrected_covariance(self.P, K, m.C)

        K, P = self._covariance(("correct", self.k), covariance)
        y = np.asarray(y, dtype=float).reshape(self.x.shape[:-1] + (m.n_outputs,))
        innovation = y - m.output(self.x)  # y - C x - d_y (eq. 4 with the output offset)
        self.innovation = innovation
        self.x = self.x + innovation @ K.T
        self.P = P

    def innovation_spread(self) -> np.ndarray:
        r"""The predicted standard deviation of each output's innovation at the current step,
        :math:`\sqrt{\operatorname{diag}(C P_k C' + R)}` (the prior of eq. 20)."""
        m = self.model
        (S,) = self._covariance(("spread", self.k), lambda: (np.diag(m.C @ self.P @ m.C.T + m.R).copy(),))
        return np.sqrt(np.clip(S, 0.0, None))

    def skip(self) -> None:
        """A scheduled measurement not taken (missed, or rejected by its check): the estimate
        stays uncorrected and ``P`` is this step's P(k/k-1), while the gains and covariances
        of the later steps stay the schedule's (computed as if it had been taken), as the
        exported controller's precomputed ones do."""
        m = self.model

        def covariance():
            K = gain(self.P, m.C, m.R)
            return K, corrected_covariance(self.P, K, m.C)

        _, self._resume = self._covariance(("correct", self.k), covariance)

    def predict(self, u) -> None:
        """Time update with the applied input u (volts, scalar or one per run)."""
        m = self.model
        u = np.asarray(u, dtype=float)
        self.x = m.step(self.x, u)
        P = self.P if self._resume is None else self._resume
        self._resume = None
        (self.P,) = self._covariance(("predict", self.k), lambda: (m.A @ P @ m.A.T + self._BQB,))
        self.k += 1

    @property
    def std(self) -> np.ndarray:
        """Standard deviation of each state's estimation error."""
        return standard_deviations(self.P)


def standard_deviations(P: np.ndarray) -> np.ndarray:
    """The square roots of a covariance's diagonal (negative rounding clipped to 0)."""
    return np.sqrt(np.clip(np.diag(P), 0.0, None))
