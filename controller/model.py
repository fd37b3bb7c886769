"""The discrete design model of Section II, eq. (1), with the task of eq. (2) and its validation."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["DesignModel", "ModelError", "model_error"]


#: The input levels (OFF, ON) when a model or scenario names none: the paper's 0 and 20 V
#: piezo drive (Section V).
DEFAULT_LEVELS = (0.0, 20.0)

#: The least motion :func:`model_error` divides by, as a share of one period's input effect.
MOTION_FLOOR = 0.1


def model_error(residuals, motion, W, B, levels) -> np.ndarray:
    r"""The model error both ``identify`` and a run's probe report, for one-period prediction
    errors :math:`e = x_\mathrm{plant}(k+1) - \hat x(k+1)`, :math:`\hat x(k+1) = A x(k) + B u(k) + d`
    the model's (one (n,) or a batch (S, n)), and the model's ``motion`` over those periods,
    :math:`\hat x(k+1) - x(k)`: in the task's metric W (eq. 17's),

    .. math:: \frac{\|e\|_W}{\max(\|\hat x(k+1) - x(k)\|_W,\; 0.1\,\|\delta\|_W)},
              \qquad \delta = B (u_\mathrm{ON} - u_\mathrm{OFF}),

    the miss as a share of how far the model moves the state in that period, or of a tenth of
    what one period ON instead of OFF moves it (:data:`MOTION_FLOOR`) where the state barely
    moves: at an equilibrium a relative error would divide by nothing. 0.01: a 1 % miss."""
    e, motion = np.asarray(residuals, dtype=float), np.asarray(motion, dtype=float)
    W = np.asarray(W, dtype=float)
    delta = np.asarray(B, dtype=float)[:, 0] * (levels[1] - levels[0])

    def norm(v):
        return np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", v, W, v), 0.0))

    scale = np.maximum(norm(motion), MOTION_FLOOR * float(norm(delta)))
    return norm(e) / np.maximum(scale, 1e-300)


class ModelError(ValueError):
    """A design model or schedule is inconsistent; the message names the field."""

    def __init__(self, field_name: str, message: str):
        super().__init__(f"{field_name}: {message}")
        self.field, self.message = field_name, message

    def __reduce__(self):
        # raised in a campaign's worker process, it crosses back by pickle: with its own
        # arguments, not the joined text (which its __init__ would refuse, breaking the pool)
        return type(self), (self.field, self.message)


def _matrix(name: str, value, *, ndim: int = 2) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(name, f"must be numeric ({exc})") from None
    if ndim == 2 and arr.ndim == 1:
        arr = arr.reshape(-1, 1) if name in {"B", "Bw"} else arr.reshape(1, -1)
    if ndim == 2 and arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != ndim:
        raise ModelError(name, f"must be a {ndim}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(name, "must be finite (found NaN or infinity)")
    return arr


def _check_psd(name: str, m: np.ndarray, *, definite: bool = False) -> None:
    if m.shape[0] != m.shape[1]:
        raise ModelError(name, f"must be square, got shape {m.shape}")
    if not np.allclose(m, m.T, rtol=1e-10, atol=1e-14 * max(1.0, np.abs(m).max())):
        raise ModelError(name, "must be symmetric")
    eig = np.linalg.eigvalsh(m)
    tol = 1e-12 * max(1.0, np.abs(eig).max())
    if definite and eig.min() <= tol:
        raise ModelError(name, f"must be positive definite (smallest eigenvalue {eig.min():.3g})")
    if not definite and eig.min() < -tol:
        raise ModelError(name, f"must be positive semidefinite (smallest eigenvalue {eig.min():.3g})")


@dataclass(frozen=True, eq=False)
class DesignModel:
    r"""Discrete LTI plant, noise and end-point task of the paper, eqs. (1)-(2).

    .. math::
        x(k+1) = A x(k) + B u(k) + d + B_w w(k), \quad y(k) = C x(k) + d_y + v(k)

    with :math:`w \sim N(0, Q)`, :math:`v \sim N(0, R)`,
    :math:`x(0) \sim N(x_0, P_0)`, and the binary input
    :math:`u(k) \in \{u_\mathrm{off}, u_\mathrm{on}\}` (``levels``, in volts). The
    task is :math:`\min E\|x(N) - x_d\|^2_W`.

    Parameters
    ----------
    A, B, C : array_like
        State (n x n), input (n x 1, per volt) and output (p x n) matrices.
    Q, R, P0 : array_like
        Disturbance (scalar or m x m), measurement noise (p x p) and initial-state
        covariances.
    N : int
        Horizon (number of control steps).
    xd : array_like
        Target final state.
    W : array_like
        Positive definite weight on the final error.
    levels : (float, float)
        OFF and ON input values.
    Bw : array_like, optional
        Disturbance input matrix; defaults to ``B``.
    x0 : array_like, optional
        Mean of the initial state; defaults to zero.
    offset : array_like, optional
        The constant d of an affine plant linearised at an operating point (gravity, a
        heater's ambient, a sensor's bias in the state); defaults to zero, eq. (1) itself.
        It shifts the free response only: covariances, gains and J do not see it.
    output_offset : array_like, optional
        The constant :math:`d_y` of the measured output (p entries, one per output): eq. (2)'s
        output with an affine term, as ``offset`` is eq. (1)'s, for a sensor that reads
        :math:`C x` plus a bias (an ADC's divider and offset). Defaults to zero, eq. (2)
        itself. Every innovation is :math:`y - C \hat x - d_y` (:meth:`output`); like
        ``offset`` it moves no covariance, gain or cost.
    Ts : float, optional
        Sample time in seconds (for reporting and the plant's fine step).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray
    N: int
    xd: np.ndarray
    W: np.ndarray
    levels: tuple[float, float] = DEFAULT_LEVELS
    Bw: np.ndarray | None = None
    x0: np.ndarray | None = None
    Ts: float = 1e-4
    offset: np.ndarray | None = None
    output_offset: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        arrays = self._checked_matrices()
        n = arrays["A"].shape[0]
        xd = _matrix("xd", self.xd, ndim=1)
        if xd.shape != (n,):
            raise ModelError("xd", f"must have {n} entries, got {xd.shape[0]}")
        x0 = np.zeros(n) if self.x0 is None else _matrix("x0", self.x0, ndim=1)
        if x0.shape != (n,):
            raise ModelError("x0", f"must have {n} entries, got {x0.shape[0]}")
        offset = np.zeros(n) if self.offset is None else _matrix("offset", self.offset, ndim=1)
        if offset.shape != (n,):
            raise ModelError("offset", f"must have {n} entries (one per state), got {offset.shape[0]}")
        p = arrays["C"].shape[0]
        d_y = np.zeros(p) if self.output_offset is None else _matrix("output_offset", self.output_offset, ndim=1)
        if d_y.shape != (p,):
            raise ModelError("output_offset", f"must have {p} entries (one per row of C), got {d_y.shape[0]}")
        if isinstance(self.N, bool) or int(self.N) != self.N or int(self.N) < 1:
            raise ModelError("N", f"must be an integer >= 1, got {self.N!r}")
        try:
            levels = tuple(float(v) for v in self.levels)
        except (TypeError, ValueError):
            raise ModelError("levels", f"must be two numbers (OFF, ON), got {self.levels!r}") from None
        if len(levels) != 2 or not all(np.isfinite(levels)):
            raise ModelError("levels", f"must be two finite numbers (OFF, ON), got {self.levels!r}")
        if levels[0] == levels[1]:
            raise ModelError("levels", f"OFF and ON must differ, both are {levels[0]}")
        if max(map(abs, levels)) > 1e100:
            why = "energies go as their squares"
            raise ModelError("levels", f"must be at most 1e100 in magnitude ({why}), got {levels}")
        if not (np.isfinite(self.Ts) and self.Ts > 0):
            raise ModelError("Ts", f"must be a positive number of seconds, got {self.Ts!r}")
        for name, value in {**arrays, "xd": xd, "x0": x0, "offset": offset, "output_offset": d_y}.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "N", int(self.N))
        object.__setattr__(self, "levels", levels)
        object.__setattr__(self, "Ts", float(self.Ts))

    def _checked_matrices(self) -> dict[str, np.ndarray]:
        """A, B, Bw, C and the covariances and weight, with shapes that fit and PSD where required."""
        A = _matrix("A", self.A)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ModelError("A", f"must be square, got shape {A.shape}")
        B = _matrix("B", self.B)
        if B.shape != (n, 1):
            raise ModelError("B", f"must have shape ({n}, 1) to match A, got {B.shape}")
        Bw = B if self.Bw is None else _matrix("Bw", self.Bw)
        if Bw.shape[0] != n:
            raise ModelError("Bw", f"must have {n} rows to match A, got shape {Bw.shape}")
        C = _matrix("C", self.C)
        if C.shape[1] != n:
            raise ModelError("C", f"must have {n} columns to match A, got shape {C.shape}")
        m, p = Bw.shape[1], C.shape[0]
        out = {"A": A, "B": B, "Bw": Bw, "C": C}
        for name, value, shape, what in (
            ("Q", self.Q, (m, m), "to match Bw"),
            ("R", self.R, (p, p), "to match C"),
            ("P0", self.P0, (n, n), ""),
            ("W", self.W, (n, n), ""),
        ):
            M = _matrix(name, value)
            if M.shape != shape:
                raise ModelError(name, f"must be {shape[0]} x {shape[1]}{' ' + what if what else ''}, got {M.shape}")
            _check_psd(name, M, definite=name == "W")
            out[name] = M
        return out

    # -- derived quantities ---------------------------------------------------------

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    def with_(self, **changes) -> DesignModel:
        """A copy with some fields changed (validated again). A new C without a new
        ``output_offset`` keeps a zero one zero (of the new C's rows)."""
        if "C" in changes and "output_offset" not in changes and not self.output_offset.any():
            changes["output_offset"] = None
        return replace(self, _cache={}, **changes)

    def derived(self, key, compute):
        """A value that depends only on the model, computed once: ``compute()`` on the first
        call for ``key``, the same object after (the model is frozen, so it stays true)."""
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    def powers(self) -> np.ndarray:
        """``A^0 .. A^N`` stacked, shape (N + 1, n, n)."""
        if "powers" not in self._cache:
            out = np.empty((self.N + 1, self.n_states, self.n_states))
            out[0] = np.eye(self.n_states)
            for k in range(self.N):
                out[k + 1] = self.A @ out[k]
            out.setflags(write=False)
            self._cache["powers"] = out
        return self._cache["powers"]

    def input_columns(self) -> np.ndarray:
        r"""Columns :math:`g_i = A^{N-1-i} B (u_\mathrm{on} - u_\mathrm{off})`, shape (N, n).

        With :math:`u(i) = u_\mathrm{off} + b_i (u_\mathrm{on} - u_\mathrm{off})`,
        the final state of eq. (7) is an offset plus :math:`\sum_i b_i g_i`.
        """
        if "columns" not in self._cache:
            P = self.powers()
            span = self.levels[1] - self.levels[0]
            g = np.stack([P[self.N - 1 - i] @ self.B[:, 0] * span for i in range(self.N)])
            g.setflags(write=False)
            self._cache["columns"] = g
        return self._cache["columns"]

    def weight_factor(self) -> np.ndarray:
        """``L`` with ``L.T @ L = W``, so ``||e||_W = ||L e||``."""
        if "L" not in self._cache:
            L = np.linalg.cholesky(self.W).T
            L.setflags(write=False)
            self._cache["L"] = L
        return self._cache["L"]

    def weighted_cost(self, err: np.ndarray) -> np.ndarray:
        """:math:`e' W e` for one error (n,) or a batch (..., n)."""
        err = np.asarray(err, dtype=float)
        return np.einsum("...i,ij,...j->...", err, self.W, err)

    def drift(self, level: int = 0) -> np.ndarray:
        """What one step adds to :math:`A x` with input ``level`` held (0 OFF, 1 ON):
        :math:`B u + d`, eq. (1) with the offset d and no disturbance."""
        return self.B[:, 0] * self.levels[level] + self.offset

    def step(self, x: np.ndarray, u) -> np.ndarray:
        """:math:`A x + B u + d` for x of shape (n,) or (S, n) and u a number or (S,)."""
        return np.asarray(x) @ self.A.T + np.multiply.outer(u, self.B[:, 0]) + self.offset

    def output(self, x: np.ndarray) -> np.ndarray:
        r"""The noise-free measured output :math:`C x + d_y` (eq. 2 with the output offset) for
        x of shape (n,) or (S, n): the one place the model's output is formed, so that the
        plant's reading, the innovation :math:`y - C \hat x - d_y` and every gate agree."""
        return np.asarray(x) @ self.C.T + self.output_offset

    def free_response(self, x: np.ndarray, k: int) -> np.ndarray:
        r"""Final state from :math:`x(k)` with all remaining inputs OFF:
        :math:`A^{N-k} x + \sum_{i=k}^{N-1} A^{N-1-i} (B u_\mathrm{off} + d)`, for x of shape (n,) or (S, n)."""
        if "off" not in self._cache:
            P = self.powers()
            off = np.zeros((self.N + 1, self.n_states))
            for i in range(self.N - 1, -1, -1):
                off[i] = off[i + 1] + P[self.N - 1 - i] @ self.drift(0)
            off.setflags(write=False)
            self._cache["off"] = off
        return np.asarray(x) @ self.powers()[self.N - k].T + self._cache["off"][k]

    def inputs(self, bits) -> np.ndarray:
        """Input values in volts for binary ``bits`` (0 = OFF, 1 = ON)."""
        bits = np.asarray(bits)
        return np.where(bits.astype(bool), self.levels[1], self.levels[0])

    def check_times(self, times, *, name: str = "measurement times", max_count: int | None = None) -> tuple[int, ...]:
        """Validate a set of step indices in 0..N-1 (sorted, distinct)."""
        try:
            ts = tuple(int(t) for t in times)
        except (TypeError, ValueError):
            raise ModelError(name, f"must be integer steps, got {times!r}") from None
        if any(int(t) != t for t in times):
            raise ModelError(name, f"must be integer steps, got {list(times)!r}")
        bad = [t for t in ts if not 0 <= t < self.N]
        if bad:
            raise ModelError(name, f"steps {bad} are outside 0..{self.N - 1} (horizon N = {self.N})")
        if len(set(ts)) != len(ts):
            raise ModelError(name, f"must be distinct, got {list(ts)}")
        if max_count is not None and len(ts) > max_count:
            raise ModelError(name, f"at most {max_count} allowed, got {len(ts)}")
        return tuple(sorted(ts))

    def check_measurement_count(self, a: int) -> int:
        if isinstance(a, bool) or int(a) != a or a < 0:
            raise ModelError("measurements", f"must be an integer >= 0, got {a!r}")
        if a > self.N:
            raise ModelError("measurements", f"{a} measurements do not fit in a horizon of N = {self.N} steps")
        return int(a)
