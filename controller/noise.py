"""The random inputs of a run: x(0), the disturbance w and the sensor noise v of eq. (1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import DesignModel

__all__ = ["NoiseDraws", "draw_noise", "gaussian", "gaussian_root", "normal_cdf"]


@dataclass(frozen=True)
class NoiseDraws:
    """Random inputs of one run (shapes (n,), (N, m), (N, p)) or of S runs (a leading S axis).

    Drawn in a fixed order from one generator, so a seed fixes every number:
    x(0) ~ N(x0, P0), then w(0..N-1) ~ N(0, Q), then v(0..N-1) ~ N(0, R).
    """

    x0: np.ndarray
    w: np.ndarray
    v: np.ndarray


def gaussian_root(cov: np.ndarray) -> np.ndarray:
    """A square root F of a PSD covariance, ``F @ F.T = cov``, from its eigendecomposition.

    Columns are the principal axes scaled by their standard deviations (ascending), so
    semidefinite and singular covariances are fine.
    """
    vals, vecs = np.linalg.eigh(np.asarray(cov, dtype=float))
    return vecs * np.sqrt(np.clip(vals, 0.0, None))


_ROOTS: dict = {}  # covariance (its bytes) -> its gaussian_root, read-only: a campaign draws from a few, often


def _root(cov) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    key = (cov.shape, cov.tobytes())
    root = _ROOTS.get(key)
    if root is None:
        if len(_ROOTS) >= 64:
            _ROOTS.clear()
        root = _ROOTS[key] = gaussian_root(cov)
        root.setflags(write=False)
    return root


def gaussian(rng: np.random.Generator, cov: np.ndarray, size: tuple = ()) -> np.ndarray:
    """Zero-mean draws with covariance ``cov``, shape ``size + (dim,)``."""
    root = _root(cov)
    return rng.standard_normal(tuple(size) + (root.shape[0],)) @ root.T


def normal_cdf(z) -> np.ndarray:
    """The standard normal distribution function Phi, elementwise (0 and 1 at -+inf).

    scipy.special is imported here, on first use, not with the module: it costs every
    command 0.3 s of start-up."""
    from scipy.special import ndtr

    return ndtr(np.asarray(z, dtype=float))


def draw_noise(model: DesignModel, rng: np.random.Generator, samples: int | None = None) -> NoiseDraws:
    """Draw x(0), w and v for one run (``samples=None``) or S runs."""
    lead = () if samples is None else (int(samples),)
    x0 = model.x0 + gaussian(rng, model.P0, lead)
    w = gaussian(rng, model.Q, lead + (model.N,))
    v = gaussian(rng, model.R, lead + (model.N,))
    return NoiseDraws(x0=x0, w=w, v=v)
