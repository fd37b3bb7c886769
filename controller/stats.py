"""Monte Carlo estimates: a sample mean with its standard error."""

from __future__ import annotations

import numpy as np

__all__ = ["mean_stderr"]


def mean_stderr(values, axis: int | None = None):
    """The sample mean and its standard error s / sqrt(n), s with n - 1 degrees of freedom.

    Over all values as two floats (the standard error 0.0 for fewer than two), or along
    ``axis`` as two arrays.
    """
    values = np.asarray(values, dtype=float)
    if axis is not None:
        n = values.shape[axis]
        return values.mean(axis=axis), values.std(axis=axis, ddof=1) / np.sqrt(n)
    n = values.size
    mean = float(values.mean())
    return mean, float(values.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0
