"""Linear least squares for identification: ordinary, weighted and iteratively reweighted.

All solvers take a stacked regressor ``W`` of shape (N, p) and measurements
``y`` of shape (N,), and return a `LSQResult` with the estimate, its
covariance and the relative standard deviation of every parameter::

    sigma_x = sqrt(diag(s^2 (W^T S^-1 W)^-1)),   %sigma_r = 100 sigma_x / |x|

(Gautier and Khalil's relative standard deviation, with ``s^2`` the weighted
residual variance). A regressor that does not excite every parameter raises
`RankDeficientError` with its rank and condition number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsadyn.errors import DimensionError, NonFiniteError, RankDeficientError

__all__ = ["LSQResult", "check_excitation", "ols", "wls", "irls"]

#: a regressor whose condition number exceeds this is treated as rank deficient
MAX_CONDITION = 1e10


@dataclass(frozen=True)
class LSQResult:
    """Result of a linear least-squares fit.

    Parameters
    ----------
    x : ndarray, shape (p,)
        Estimate.
    cov : ndarray, shape (p, p)
        Covariance of the estimate.
    std : ndarray, shape (p,)
        Standard deviation of each parameter.
    rel_std : ndarray, shape (p,)
        Relative standard deviation [%] (``inf`` for a zero estimate).
    residual : ndarray, shape (N,)
        ``y - W x``.
    sigma2 : float
        Residual variance (weighted: that of the whitened residual).
    weights : ndarray, shape (N,)
        Final weight of each row (1 for OLS).
    condition_number : float
        Condition number of the (weighted) regressor.
    n_iter : int
        Iterations (IRLS), 1 otherwise.
    """

    x: np.ndarray
    cov: np.ndarray
    std: np.ndarray
    rel_std: np.ndarray
    residual: np.ndarray
    sigma2: float
    weights: np.ndarray
    condition_number: float
    n_iter: int = 1


def _check(W: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    W = np.asarray(W, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if W.ndim != 2:
        raise DimensionError(f"W: expected shape (N, p), got {W.shape}")
    if y.shape != (W.shape[0],):
        raise DimensionError(f"y: expected shape ({W.shape[0]},), got {y.shape}")
    for name, a in (("W", W), ("y", y)):
        if not np.all(np.isfinite(a)):
            k = int(np.argwhere(~np.isfinite(a))[0][0])
            raise NonFiniteError(f"{name}: expected finite values, got a NaN or inf in row {k}")
    n, p = W.shape
    if n < p:
        raise RankDeficientError(f"regressor: rank deficient, {n} rows for {p} parameters (recording too short)")
    return W, y


def check_excitation(W: np.ndarray, names: list | None = None, max_condition: float = MAX_CONDITION) -> float:
    """Return the condition number of ``W`` (N, p); raise `RankDeficientError` if it is not excited.

    The message gives the numerical rank, the number of parameters, the
    condition number and the least excited parameter (by column norm).
    """
    W = np.asarray(W, dtype=np.float64)
    n, p = W.shape
    if n < p:
        raise RankDeficientError(f"regressor: rank deficient, {n} rows for {p} parameters (recording too short)")
    s = np.linalg.svd(W, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    if not np.isfinite(cond) or cond > max_condition:
        rank = int(np.count_nonzero(s > s[0] * 1e-12)) if s[0] > 0 else 0
        colnorm = np.linalg.norm(W, axis=0)
        k = int(np.argmin(colnorm))
        which = names[k] if names is not None else f"column {k}"
        raise RankDeficientError(
            f"regressor: rank deficient, numerical rank {rank} of {p} parameters, condition number "
            f"{cond:.3g} > {max_condition:.1g}; the trajectory does not excite them "
            f"(least excited: {which}, column norm {colnorm[k]:.3g})"
        )
    return cond


def _solve(W: np.ndarray, y: np.ndarray, w: np.ndarray, names: list | None, n_iter: int = 1) -> LSQResult:
    sw = np.sqrt(w)
    Ws = W * sw[:, None]
    ys = y * sw
    cond = check_excitation(Ws, names)
    x, *_ = np.linalg.lstsq(Ws, ys, rcond=None)
    res = y - W @ x
    n, p = W.shape
    dof = max(n - p, 1)
    sigma2 = float(np.sum(w * res**2) / dof)
    cov = sigma2 * np.linalg.inv(Ws.T @ Ws)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(x != 0, 100.0 * std / np.abs(x), np.inf)
    return LSQResult(x, cov, std, rel, res, sigma2, w, cond, n_iter)


def ols(W: np.ndarray, y: np.ndarray, names: list | None = None) -> LSQResult:
    """Ordinary least squares ``min ||y - W x||^2``.

    Parameters
    ----------
    W : ndarray, shape (N, p)
        Stacked regressor.
    y : ndarray, shape (N,)
        Measurements.
    names : list of str, optional
        Parameter names (used in error messages).
    """
    W, y = _check(W, y)
    return _solve(W, y, np.ones(W.shape[0]), names)


def wls(W: np.ndarray, y: np.ndarray, groups: np.ndarray, names: list | None = None, n_iter: int = 3) -> LSQResult:
    """Weighted least squares with one noise variance per group of rows (e.g. per joint).

    The variance of each group is estimated from the OLS residual of that
    group, and each row is weighted by its inverse (Gautier's two-step WLS);
    the variances are then re-estimated from the weighted fit's residual
    ``n_iter - 1`` more times (the OLS residual of a quiet group is inflated by
    the error that a noisy group causes).

    Parameters
    ----------
    groups : ndarray of int, shape (N,)
        Group (joint) of each row.
    n_iter : int
        Number of weighted solves (1 is the classical two-step WLS).
    """
    W, y = _check(W, y)
    groups = np.asarray(groups)
    if groups.shape != (W.shape[0],):
        raise DimensionError(f"groups: expected shape ({W.shape[0]},), got {groups.shape}")
    res = _solve(W, y, np.ones(W.shape[0]), names)
    for it in range(max(int(n_iter), 1)):
        w = np.empty(W.shape[0])
        for g in np.unique(groups):
            m = groups == g
            var = float(np.mean(res.residual[m] ** 2))
            w[m] = 1.0 / max(var, 1e-300)
        res = _solve(W, y, w, names, n_iter=it + 2)
    return res


def irls(
    W: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray | None = None,
    names: list | None = None,
    c: float = 2.5,
    max_iter: int = 30,
    rtol: float = 1e-8,
) -> LSQResult:
    """Iteratively reweighted least squares with Huber weights (robust to outliers).

    Each iteration scales the residual of every group by its robust standard
    deviation (1.4826 x median absolute deviation) and weights a row by
    ``min(1, c / |r / s|)`` divided by the group's variance.

    Parameters
    ----------
    groups : ndarray of int, shape (N,), optional
        Group (joint) of each row; one group if omitted.
    c : float
        Huber threshold in robust standard deviations.
    max_iter : int
        Iteration limit.
    rtol : float
        Stop when the estimate changes by less than ``rtol`` relatively.
    """
    W, y = _check(W, y)
    groups = np.zeros(W.shape[0], dtype=int) if groups is None else np.asarray(groups)
    if groups.shape != (W.shape[0],):
        raise DimensionError(f"groups: expected shape ({W.shape[0]},), got {groups.shape}")
    res = _solve(W, y, np.ones(W.shape[0]), names)
    it = 1
    for it in range(2, max_iter + 2):
        w = np.empty(W.shape[0])
        for g in np.unique(groups):
            m = groups == g
            r = res.residual[m]
            s = 1.4826 * np.median(np.abs(r - np.median(r)))
            s = max(s, 1e-12 * (np.std(y[m]) + 1e-300), 1e-300)
            u = np.abs(r) / s
            w[m] = np.minimum(1.0, c / np.maximum(u, 1e-300)) / s**2
        new = _solve(W, y, w, names, n_iter=it)
        step = np.linalg.norm(new.x - res.x) / max(np.linalg.norm(res.x), 1e-300)
        res = new
        if step < rtol:
            break
    return res
