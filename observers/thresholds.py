"""Collision thresholds on observer residuals: constant, and dynamic (state-dependent, tuned with CasADi).

A threshold gives ``eps_i(t)`` per joint; the decision is ``|r_i(t)| > eps_i(t)``
on any joint and the score ``max_i |r_i| / eps_i``.

- `ConstantThreshold`: ``eps_i = margin * quantile_t |r_i(t)|`` over free-motion
  residuals (``quantile=1``: the envelope, the largest free-motion residual).
- `DynamicThreshold`: ``eps_i(t) = margin * sum_f c_if phi_f,i(t)`` with
  non-negative coefficients and features ``phi`` such as ``1``, ``|q'_i|``,
  ``|q''_ref,i|`` and ``|tau_i|``. The coefficients solve, per joint, the linear
  programme (`tune_dynamic_threshold`)::

      min_{c >= 0, s >= 0}  mean_k(c . phi_k) + w mean_k(s_k)
      s.t.                  c . phi_k + s_k >= |r_k|       for the training samples k

  the smallest mean threshold that keeps the residual below it, a sample being
  allowed above only through its slack ``s_k``. With ``w = 1 / b`` this is
  quantile regression at level ``1 - b``: at the optimum at most a fraction
  ``b`` of the samples lies strictly above the threshold (the optimality
  condition of the constant term), so ``b`` is the **share of false-positive
  samples** allowed on the training data (``fp_share``; a share of samples,
  not the studies' false alarms per hour). ``b = 0`` drops the slack (hard
  envelope). The joint share is ``fp_share / nj`` so that the share of
  training samples with *any* joint over its threshold is at most
  ``fp_share``; `DynamicThreshold.fit` checks this on all training samples
  (the LP may see a subsample) and raises the constant term by the smallest
  amount that restores it if needed.

**Ties.** An envelope or an LP optimum puts some training samples exactly on
the threshold; both thresholds are raised by the relative amount `TIE_MARGIN`
(1e-9) so that those samples are not decided by rounding (the batch and the
streaming forms compute the ratio in a different order).

CasADi is imported only inside `tune_dynamic_threshold`; the solver is HiGHS
through ``casadi.conic`` (``"highs"``), or IPOPT through ``casadi.nlpsol``
(``"ipopt"``).

The words a detector takes for its threshold are `THRESHOLDS`: ``"constant"``
(a `ConstantThreshold`) and ``"dynamic"`` (a `DynamicThreshold`, the CasADi
programme), the same in every detector of the package.

**In a detector file** (`vsadyn.detector_io`) a threshold is the object
``observers.ConstantThreshold`` (version 1) or ``observers.DynamicThreshold``
(version 2) with its parameters and, once fitted, its learned attributes
(``eps_``, or ``coef_``, ``train_fp_share_`` and ``train_mean_threshold_``),
bit for bit. A ``DynamicThreshold`` of version 1 is read through its
``FORMAT_HISTORY``: the parameter ``budget`` is ``fp_share``, the learned
``train_false_alarm_rate_`` is ``train_fp_share_``.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import scipy.sparse

from vsadyn.detector_io import Renamed, init_params
from vsadyn.errors import CheckpointError, ConfigError, DimensionError, NotFittedError

__all__ = [
    "ConstantThreshold",
    "DynamicThreshold",
    "tune_dynamic_threshold",
    "DEFAULT_FEATURES",
    "THRESHOLDS",
    "SOLVERS",
    "TIE_MARGIN",
]

#: default features of the dynamic threshold ("tau" is the torque the observer reads)
DEFAULT_FEATURES = ("1", "dq", "ddq_ref", "tau")
#: what a detector's ``threshold`` option says: a constant envelope or the CasADi-tuned dynamic threshold
THRESHOLDS = ("constant", "dynamic")
SOLVERS = ("highs", "ipopt")
#: relative raise of every fitted threshold, so that no training sample sits exactly on it
TIE_MARGIN = 1e-9


class _ThresholdIO:
    """The state of a threshold in a detector file: its parameters and the learned attributes it has."""

    FORMAT: str = ""
    FORMAT_VERSION: int = 1
    _LEARNED: tuple[str, ...] = ()

    def _json_state(self, path: object = None) -> dict:
        fitted = {k: getattr(self, k) for k in self._LEARNED if getattr(self, k, None) is not None}
        return {"params": init_params(self), "fitted": fitted}

    @classmethod
    def _from_json_state(cls, state: dict, path: object = None) -> "_ThresholdIO":
        try:
            th = cls(**state["params"])
            fitted = dict(state["fitted"])
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"{cls.FORMAT}: expected its parameters and learned attributes: {exc}") from exc
        unknown = sorted(set(fitted) - set(cls._LEARNED))
        if unknown:
            raise CheckpointError(f"{cls.FORMAT}: unknown learned attributes {unknown}; expected {list(cls._LEARNED)}")
        for k, v in fitted.items():
            setattr(th, k, v)
        return th


def _check_residuals(residuals: Sequence[np.ndarray]) -> tuple[np.ndarray, int]:
    rs = [np.asarray(r, dtype=np.float64) for r in residuals]
    if not rs:
        raise DimensionError("residuals: expected at least one (N, nj) array, got none")
    nj = rs[0].shape[1] if rs[0].ndim == 2 else -1
    for r in rs:
        if r.ndim != 2 or r.shape[1] != nj:
            raise DimensionError(f"residuals: expected arrays of shape (N, {nj}), got {r.shape}")
        if not np.all(np.isfinite(r)):
            raise ConfigError("residuals: expected finite values")
    R = np.abs(np.concatenate(rs, axis=0))
    if R.shape[0] == 0:
        raise DimensionError("residuals: expected at least one sample, got 0")
    return R, nj


class ConstantThreshold(_ThresholdIO):
    """Constant per-joint threshold from the free-motion residual envelope.

    Parameters
    ----------
    quantile : float in (0, 1]
        Quantile of ``|r_i|`` over the training samples (1 = maximum).
    margin : float >= 1 (any positive value is accepted)
        Multiplier on that quantile.

    Attributes
    ----------
    eps_ : ndarray, shape (nj,)
        Thresholds [N m] after `fit`.
    """

    feature_names: tuple[str, ...] = ("1",)
    FORMAT = "observers.ConstantThreshold"
    _LEARNED = ("eps_",)

    def __init__(self, quantile: float = 1.0, margin: float = 1.2) -> None:
        self.quantile = quantile
        self.margin = margin

    def _check_params(self) -> None:
        if not (0.0 < float(self.quantile) <= 1.0):
            raise ConfigError(f"quantile: expected a value in (0, 1], got {self.quantile!r}")
        if not (math.isfinite(self.margin) and self.margin > 0):
            raise ConfigError(f"margin: expected a positive factor, got {self.margin!r}")

    def fit(self, residuals: Sequence[np.ndarray], features: Sequence[np.ndarray] | None = None) -> "ConstantThreshold":
        """Fit from free-motion residuals, a list of arrays of shape (N, nj) [N m]."""
        self._check_params()
        R, nj = _check_residuals(residuals)
        q = np.quantile(R, float(self.quantile), axis=0) if self.quantile < 1.0 else R.max(axis=0)
        eps = self.margin * q * (1.0 + TIE_MARGIN)
        floor = np.finfo(float).tiny
        self.eps_ = np.maximum(eps, floor)
        return self

    @property
    def coef_(self) -> np.ndarray:
        """Coefficients in the dynamic form, shape (nj, 1) (the constant term only)."""
        return self._fitted()[:, None]

    def _fitted(self) -> np.ndarray:
        eps = getattr(self, "eps_", None)
        if eps is None:
            raise NotFittedError("this ConstantThreshold is not fitted yet; call fit(residuals) before using it")
        return eps

    def value(self, features: np.ndarray | None = None, n: int | None = None) -> np.ndarray:
        """Thresholds [N m], shape (N, nj) (``n`` rows, or as many as ``features`` has)."""
        eps = self._fitted()
        if n is None:
            if features is None:
                raise DimensionError("value: pass the number of samples n or the features array")
            n = features.shape[0]
        return np.broadcast_to(eps, (n, eps.shape[0])).copy()

    def __repr__(self) -> str:
        eps = getattr(self, "eps_", None)
        return f"ConstantThreshold(quantile={self.quantile}, margin={self.margin}, eps_={None if eps is None else eps.round(4).tolist()})"


def tune_dynamic_threshold(
    r_abs: np.ndarray,
    phi: np.ndarray,
    fp_share: float,
    solver: str = "highs",
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Solve the threshold LP of the module docstring for one joint with CasADi.

    Parameters
    ----------
    r_abs : ndarray, shape (N,)
        Absolute free-motion residual [N m].
    phi : ndarray, shape (N, nf)
        Non-negative features (a column of ones for the constant term).
    fp_share : float in [0, 1)
        Share of the samples allowed strictly above the threshold (0: none).
    solver : {"highs", "ipopt"}
    weights : ndarray, shape (N,), optional
        Positive sample weights (how many samples each row stands for when
        the rows are a subsample); the means and the share are weighted.

    Returns
    -------
    c : ndarray, shape (nf,)
        Non-negative coefficients: threshold ``phi @ c`` [N m].
    """
    import casadi as ca  # only here: the observers themselves do not need CasADi

    if solver not in SOLVERS:
        raise ConfigError(f"solver: expected one of {SOLVERS}, got {solver!r}")
    r_abs = np.asarray(r_abs, dtype=np.float64).reshape(-1)
    phi = np.asarray(phi, dtype=np.float64)
    n = r_abs.shape[0]
    if phi.ndim != 2 or phi.shape[0] != n:
        raise DimensionError(f"phi: expected shape ({n}, nf), got {phi.shape}")
    if not (0.0 <= fp_share < 1.0):
        raise ConfigError(f"fp_share: expected a share of samples in [0, 1), got {fp_share!r}")
    if np.any(phi < 0) or not np.all(np.isfinite(phi)) or not np.all(np.isfinite(r_abs)):
        raise ConfigError("phi, r_abs: expected finite values and non-negative features")
    if weights is None:
        wts = np.ones(n)
    else:
        wts = np.asarray(weights, dtype=np.float64).reshape(-1)
        if wts.shape != (n,) or np.any(wts <= 0) or not np.all(np.isfinite(wts)):
            raise ConfigError(f"weights: expected {n} positive finite values")
    W = float(wts.sum())
    nf = phi.shape[1]
    # scale features and residual to order one (the coefficients are unscaled at the end)
    col = phi.mean(axis=0)
    active = col > 0
    if not active.any():
        raise ConfigError("phi: every feature is zero on the training samples; include the constant feature '1'")
    scale = np.where(active, col, 1.0)
    P = phi[:, active] / scale[active]
    rs = float(max(r_abs.mean(), np.finfo(float).tiny))
    b = r_abs / rs
    na = P.shape[1]
    slack = fp_share > 0
    ns = n if slack else 0
    nx = na + ns
    cost = np.concatenate([wts @ P / W, wts / (fp_share * W) if slack else np.zeros(0)])
    A = scipy.sparse.csc_matrix(P)
    if slack:
        A = scipy.sparse.hstack([A, scipy.sparse.identity(n, format="csc")], format="csc")
    A.sort_indices()
    sp = ca.Sparsity(n, nx, A.indptr.tolist(), A.indices.tolist())
    Adm = ca.DM(sp, A.data)
    lbx = np.zeros(nx)
    if solver == "highs":
        lp = ca.conic("threshold_lp", "highs", {"a": sp, "h": ca.Sparsity(nx, nx)},
                      {"highs": {"output_flag": False}, "error_on_fail": True})
        sol = lp(g=cost, a=Adm, lba=b, uba=np.inf, lbx=lbx, ubx=np.inf)
        x = np.asarray(sol["x"]).reshape(-1)
    else:
        xs = ca.MX.sym("x", nx)
        nlp = {"x": xs, "f": ca.dot(ca.DM(cost), xs), "g": ca.mtimes(Adm, xs)}
        opts = {"ipopt": {"print_level": 0, "tol": 1e-10, "max_iter": 3000}, "print_time": False, "error_on_fail": True}
        s = ca.nlpsol("threshold_nlp", "ipopt", nlp, opts)
        sol = s(x0=np.concatenate([np.full(na, 1.0), np.zeros(ns)]), lbg=b, ubg=np.inf, lbx=lbx, ubx=np.inf)
        x = np.asarray(sol["x"]).reshape(-1)
    c = np.zeros(nf)
    c[active] = np.maximum(x[:na], 0.0) * rs / scale[active]
    return c


class DynamicThreshold(_ThresholdIO):
    """State-dependent threshold ``eps_i = margin * sum_f c_if phi_f,i`` tuned by a CasADi LP.

    Parameters
    ----------
    fp_share : float in [0, 1)
        Share of false-positive samples: the share of training samples
        allowed over the threshold on any joint (see the module docstring).
    margin : float
        Multiplier applied after tuning (``>= 1`` keeps the share).
    features : sequence of str
        Feature names, as `observers.features` builds them for the detectors:
        ``"1"`` (constant), ``"dq"``, ``"ddq_ref"``, ``"tau"`` (the torque the
        observer reads), ``"reversal"`` (where a velocity scale is known) or
        any per-joint signal of a `Recording`, each of joint ``i``'s own
        signal. ``"1"`` must be included.
    subsample : int
        Use every ``subsample``-th training sample in the LP.
    solver : {"highs", "ipopt"}

    Attributes
    ----------
    coef_ : ndarray, shape (nj, nf)
        Coefficients (in units of N m per unit of each feature), margin included.
    train_fp_share_ : float
        Share of the training samples over the threshold on any joint.
    train_mean_threshold_ : ndarray, shape (nj,)
        Mean threshold over the training samples [N m].
    """

    FORMAT = "observers.DynamicThreshold"
    FORMAT_VERSION = 2
    #: version 1 named ``fp_share`` ``budget`` and ``train_fp_share_`` ``train_false_alarm_rate_``
    FORMAT_HISTORY = {1: Renamed(params={"budget": "fp_share"}, fitted={"train_false_alarm_rate_": "train_fp_share_"})}
    _LEARNED = ("coef_", "train_fp_share_", "train_mean_threshold_")

    def __init__(self, fp_share: float = 1e-4, margin: float = 1.0, features: Sequence[str] = DEFAULT_FEATURES,
                 subsample: int = 10, solver: str = "highs") -> None:
        self.fp_share = fp_share
        self.margin = margin
        self.features = tuple(features)
        self.subsample = subsample
        self.solver = solver

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(self.features)

    def _check_params(self) -> None:
        if "1" not in self.features:
            raise ConfigError(f"features: expected the constant feature '1' among {list(self.features)}")
        if len(set(self.features)) != len(self.features):
            raise ConfigError(f"features: expected distinct names, got {list(self.features)}")
        if not (0.0 <= float(self.fp_share) < 1.0):
            raise ConfigError(f"fp_share: expected a share of samples in [0, 1), got {self.fp_share!r}")
        if not (math.isfinite(self.margin) and self.margin > 0):
            raise ConfigError(f"margin: expected a positive factor, got {self.margin!r}")
        if int(self.subsample) != self.subsample or self.subsample < 1:
            raise ConfigError(f"subsample: expected a positive integer, got {self.subsample!r}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"solver: expected one of {SOLVERS}, got {self.solver!r}")

    def fit(self, residuals: Sequence[np.ndarray], features: Sequence[np.ndarray]) -> "DynamicThreshold":
        """Tune from free-motion residuals (list of (N, nj)) and features (list of (N, nj, nf), non-negative)."""
        self._check_params()
        R, nj = _check_residuals(residuals)
        nf = len(self.features)
        Fs = [np.asarray(f, dtype=np.float64) for f in features]
        if len(Fs) != len(residuals):
            raise DimensionError(f"features: expected {len(residuals)} arrays (one per residual), got {len(Fs)}")
        for f, r in zip(Fs, residuals):
            if f.shape != (np.shape(r)[0], nj, nf):
                raise DimensionError(f"features: expected shape ({np.shape(r)[0]}, {nj}, {nf}), got {f.shape}")
        Phi = np.concatenate(Fs, axis=0)
        i1 = self.features.index("1")
        bj = float(self.fp_share) / nj
        coef = np.zeros((nj, nf))
        N = R.shape[0]
        sub = np.arange(0, N, int(self.subsample))
        n_top = int(min(N, max(2000, math.ceil(20 * bj * N))))
        for j in range(nj):
            # pass 1 on a strided subsample; pass 2 adds the samples closest to (or over) that threshold,
            # which are the ones that bind, and weights the subsample for the samples it stands for
            c = tune_dynamic_threshold(R[sub, j], Phi[sub, j, :], bj, self.solver)
            if sub.size < N:
                excess = R[:, j] - Phi[:, j, :] @ c
                top = np.argpartition(-excess, n_top - 1)[:n_top] if n_top < N else np.arange(N)
                rest = np.setdiff1d(sub, top, assume_unique=False)
                rows = np.concatenate([top, rest])
                wts = np.concatenate([np.ones(top.size), np.full(rest.size, (N - top.size) / max(rest.size, 1))])
                c = tune_dynamic_threshold(R[rows, j], Phi[rows, j, :], bj, self.solver, weights=wts)
            c = c * (self.margin * (1.0 + TIE_MARGIN))
            # enforce the share on every training sample (the LP may have seen a subsample)
            eps = Phi[:, j, :] @ c
            excess = R[:, j] - eps
            allowed = int(math.floor(bj * R.shape[0]))
            if np.count_nonzero(excess > 0) > allowed:
                delta = np.sort(excess)[::-1][allowed]
                c[i1] += delta + 1e-12 * max(abs(delta), float(eps.max()))
            # a strictly positive constant term keeps the score finite where every feature vanishes
            c[i1] = max(c[i1], 1e-12 * max(float(R[:, j].max()), 1.0))
            coef[j] = c
        self.coef_ = coef
        eps_all = np.einsum("njf,jf->nj", Phi, coef)
        self.train_fp_share_ = float(np.mean(np.any(R > eps_all, axis=1)))
        self.train_mean_threshold_ = eps_all.mean(axis=0)
        return self

    def _fitted(self) -> np.ndarray:
        c = getattr(self, "coef_", None)
        if c is None:
            raise NotFittedError("this DynamicThreshold is not fitted yet; call fit(residuals, features) before using it")
        return c

    def value(self, features: np.ndarray, n: int | None = None) -> np.ndarray:
        """Thresholds [N m], shape (N, nj), from features of shape (N, nj, nf)."""
        c = self._fitted()
        f = np.asarray(features, dtype=np.float64)
        if f.ndim != 3 or f.shape[1:] != c.shape:
            raise DimensionError(f"features: expected shape (N, {c.shape[0]}, {c.shape[1]}), got {f.shape}")
        return np.einsum("njf,jf->nj", f, c)

    def __repr__(self) -> str:
        c = getattr(self, "coef_", None)
        return (f"DynamicThreshold(fp_share={self.fp_share}, margin={self.margin}, features={list(self.features)}, "
                f"coef_={None if c is None else c.round(5).tolist()})")
