"""Validation metrics: torque RMSE, coefficient of determination, symmetric relative parameter error."""

from __future__ import annotations

import numpy as np

from vsadyn.errors import DimensionError

__all__ = ["rmse", "r2", "symmetric_relative_error"]


def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise DimensionError(f"measured and predicted: expected equal shapes, got {a.shape} and {b.shape}")
    return a, b


def rmse(measured, predicted) -> np.ndarray:
    """Root-mean-square error along axis 0: shape (nj,) for (N, nj) inputs, a scalar for (N,).

    Parameters
    ----------
    measured, predicted : array_like, shape (N, nj) or (N,)

    Returns
    -------
    ndarray, shape (nj,), or float
    """
    a, b = _pair(measured, predicted)
    return np.sqrt(np.mean((a - b) ** 2, axis=0))


def r2(measured, predicted) -> np.ndarray:
    """Coefficient of determination ``1 - SS_res / SS_tot`` along axis 0 (per joint).

    Parameters
    ----------
    measured, predicted : array_like, shape (N, nj) or (N,)

    Returns
    -------
    ndarray, shape (nj,), or float
    """
    a, b = _pair(measured, predicted)
    ss_res = np.sum((a - b) ** 2, axis=0)
    ss_tot = np.sum((a - np.mean(a, axis=0)) ** 2, axis=0)
    return 1.0 - ss_res / np.where(ss_tot > 0, ss_tot, np.nan)


def symmetric_relative_error(estimate, truth) -> np.ndarray:
    """``2 |e - t| / (|e| + |t|)`` element-wise (0 where both are 0); lies in [0, 2].

    Symmetric in its arguments and bounded, unlike ``|e - t| / |t|``, so a
    parameter whose true value is near zero does not dominate a summary.

    Parameters
    ----------
    estimate, truth : array_like
        Same shape.

    Returns
    -------
    ndarray

    Examples
    --------
    >>> from identification import symmetric_relative_error
    >>> symmetric_relative_error([1.1, 0.0], [1.0, 0.0]).round(4).tolist()
    [0.0952, 0.0]
    """
    e, t = _pair(estimate, truth)
    den = np.abs(e) + np.abs(t)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, 2.0 * np.abs(e - t) / np.where(den > 0, den, 1.0), 0.0)
