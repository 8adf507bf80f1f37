"""The springs stage of `identification.identify`: each joint's stiffness and bounded hardening, level by level.

From the motor side with the rotor inertia ``B`` and the motor friction known,
the spring transmits::

    tau_m - B theta'' - tau_f,motor(theta') = K_l d + c_l d u^2 / (1 + u^2) (+ nuisance),   u = K_l d / T_l

at each stiffness level ``l`` the recordings hold (`vsadyn.model.spring_hardening`:
hardening that saturates, never a polynomial that grows without bound past the
data). For a fixed torque scale ``T_l`` the law is linear in ``K_l`` and
``c_l``; ``T_l`` is chosen on a grid (`TORQUE_SCALES` times the data's spring
torque) by the smallest residual, so the hardening may saturate inside the data
or beyond it.

Every term has a stated admissible band and an excitation rule, and is kept
only where both hold; otherwise it falls back to its prior and the fit says why:

===========  ==========================================================  ===============================
term         kept when                                                   prior
===========  ==========================================================  ===============================
``K_l``      at least `MIN_SAMPLES` moving samples at the level, the     the design table's ``K_l`` (or
             deflection column's share of variance >= ``min_share``,      the caller's prior)
             relative std <= `MAX_REL_STD`, and within `STIFFNESS_BAND`
             of the prior
``c_l``      ``K_l`` kept, the hardening column's share (after ``d`` and  0 (a linear spring)
             the nuisance) >= ``min_share``, ``|c| >= 2 std``; outside
             `HARDENING_BAND` (of ``K_l``) it is clipped to the band
===========  ==========================================================  ===============================

Each `SpringFit` also records its data's range (deflection and spring torque):
the identified model's validity domain (`vsadyn.ValidityDomain`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from vsadyn.errors import ConfigError, DimensionError
from vsadyn.model import HARDENING_PEAK, spring_hardening

from .blocks import MIN_SHARE as _BLOCKS_MIN_SHARE
from .lsq import ols

__all__ = ["SpringFit", "fit_spring", "stiffness_rule", "STIFFNESS_BAND", "HARDENING_BAND", "MIN_SHARE", "MAX_REL_STD",
           "MIN_SAMPLES", "TORQUE_SCALES", "projected_share"]

#: an identified stiffness within this share of its prior (the design table) is admissible
STIFFNESS_BAND = 0.5
#: the hardening's ``c / K``: admissible between these (a stiffening of up to half the no-load stiffness, or a
#: softening of a fifth; monotonic since ``-0.2 > -1 / HARDENING_PEAK``)
HARDENING_BAND = (-0.2, 0.5)
#: a column whose share of variance the other columns leave is below this is not excited (the blocks' floor)
MIN_SHARE = _BLOCKS_MIN_SHARE
#: a stiffness whose relative standard deviation exceeds this is not determined by the data
MAX_REL_STD = 0.05
#: fewer moving samples than this (after decimation) at a level: the level is not in the calibration
MIN_SAMPLES = 1000
#: the hardening's torque scales tried, as multiples of the data's 99th-percentile spring torque ``|K d|``
TORQUE_SCALES = tuple(float(x) for x in np.geomspace(0.1, 3.0, 16))
#: a hardening smaller than this many of its standard deviations is not determined
MIN_SIGNIFICANCE = 2.0

assert HARDENING_BAND[0] > -1.0 / HARDENING_PEAK  # the law stays monotonic inside the band


def projected_share(W: np.ndarray, col: int) -> float:
    """The share of column ``col``'s variance that the other columns of ``W`` (n, p) do not explain (0..1)."""
    W = np.asarray(W, dtype=np.float64)
    norms = np.linalg.norm(W, axis=0)
    if norms[col] == 0.0:
        return 0.0
    Wn = W / np.where(norms > 0, norms, 1.0)
    rest = np.delete(Wn, col, axis=1)
    b = Wn[:, col]
    if rest.shape[1]:
        Q, _ = np.linalg.qr(rest)
        b = b - Q @ (Q.T @ b)
    return float(np.sum(b**2))


@dataclass
class SpringFit:
    """One joint's spring at one level: what was fitted, what was kept, and why.

    Parameters
    ----------
    joint, level : int
        Joint (1-based) and stiffness level.
    K, K_std : float
        The stiffness used [N m/rad] and its standard deviation (None for a prior).
    K_fitted : float or None
        The least-squares value, also where it was not kept.
    K_prior : float
        The prior (the design table's value).
    K_status : {"fitted", "prior"}
    c, c_std, T : float
        The hardening used [N m/rad], its std, its torque scale [N m] (`vsadyn.model.spring_hardening`).
    c_status : {"fitted", "bound", "prior", "off"}
        ``bound``: clipped to `HARDENING_BAND`; ``off``: not asked for.
    share_K, share_c : float or None
        The columns' shares of variance (the excitation).
    n_samples : int
        Moving samples at the level.
    deflection, torque : list of float or None
        The data's range ``[min, max]`` of the deflection [rad] and the spring torque [N m].
    reasons : list of str
        Why a term fell back, in words.
    nuisance : dict
        The nuisance columns' values (e.g. a hysteresis fitted beside the spring).
    """

    joint: int
    level: int
    K: float
    K_prior: float
    K_status: str
    K_fitted: float | None = None
    K_std: float | None = None
    c: float = 0.0
    c_std: float | None = None
    T: float = 1.0
    c_status: str = "off"
    share_K: float | None = None
    share_c: float | None = None
    n_samples: int = 0
    deflection: list | None = None
    torque: list | None = None
    reasons: list = field(default_factory=list)
    nuisance: dict = field(default_factory=dict)

    @property
    def fell_back(self) -> bool:
        """True when a term asked for is not the data's (its prior, or clipped to its band)."""
        return self.K_status != "fitted" or self.c_status in ("prior", "bound")

    def card(self, stiffness_band: float = STIFFNESS_BAND,
             hardening_band: tuple[float, float] = HARDENING_BAND) -> list[dict[str, Any]]:
        """The identification card's rows of this spring (`identification.card`)."""
        dom = {"deflection": self.deflection, "torque": self.torque}
        iv = None if self.K_std is None or self.K_status != "fitted" else \
            [self.K - 1.96 * self.K_std, self.K + 1.96 * self.K_std]
        rows = [{"term": f"K{self.level}_{self.joint}", "group": "spring", "unit": "N m/rad", "value": self.K,
                 "interval": iv, "share": self.share_K,
                 "band": [self.K_prior * (1 - stiffness_band), self.K_prior * (1 + stiffness_band)],
                 "prior": self.K_prior, "status": self.K_status, "fitted_value": self.K_fitted,
                 "reason": "; ".join(r for r in self.reasons if r.startswith("K")) or None, "domain": dom}]
        if self.c_status != "off":
            civ = None if self.c_std is None or self.c_status != "fitted" else \
                [self.c - 1.96 * self.c_std, self.c + 1.96 * self.c_std]
            rows.append({"term": f"c{self.level}_{self.joint}", "group": "spring hardening", "unit": "N m/rad",
                         "value": self.c, "interval": civ, "share": self.share_c,
                         "band": [hardening_band[0] * self.K, hardening_band[1] * self.K], "prior": 0.0,
                         "status": self.c_status, "torque_scale": self.T,
                         "reason": "; ".join(r for r in self.reasons if r.startswith("c")) or None, "domain": dom})
        return rows

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("joint", "level", "K", "K_prior", "K_status", "K_fitted", "K_std", "c",
                                              "c_std", "T", "c_status", "share_K", "share_c", "n_samples",
                                              "deflection", "torque", "reasons", "nuisance")}


def _range(x: np.ndarray) -> list[float] | None:
    return [float(np.min(x)), float(np.max(x))] if x.size else None


def stiffness_rule(K: float, K_std: float, prior: float, share: float | None = None,
                   min_share: float = MIN_SHARE, stiffness_band: float = STIFFNESS_BAND,
                   max_rel_std: float = MAX_REL_STD) -> str | None:
    """Why a fitted stiffness cannot be kept (not excited, not determined, out of band), or None: the rule's one
    home (``share`` None: no excitation share to check)."""
    if share is not None and share < min_share:
        return f"K: the deflection explains {100 * share:.2g} % of the variance (< {100 * min_share:g} %): not excited"
    if not K_std <= max_rel_std * abs(K):
        return f"K: relative std {K_std / abs(K):.2g} > {max_rel_std:g}: not determined"
    if abs(K / prior - 1.0) > stiffness_band:
        return f"K: {K:.4g} N m/rad is outside the band of +-{100 * stiffness_band:g} % around the prior {prior:.4g}"
    return None


def fit_spring(torque: np.ndarray, d: np.ndarray, prior: float, *, joint: int = 1, level: int = 4,
               hardening: bool = True, nuisance: np.ndarray | None = None, nuisance_names: Sequence[str] = (),
               min_share: float = MIN_SHARE, stiffness_band: float = STIFFNESS_BAND,
               hardening_band: tuple[float, float] = HARDENING_BAND, max_rel_std: float = MAX_REL_STD,
               min_samples: int = MIN_SAMPLES) -> SpringFit:
    """Fit one joint's spring at one level (see the module docstring) and apply its rules.

    Parameters
    ----------
    torque : ndarray, shape (N,)
        The spring torque the motor side leaves, ``tau_m - B theta'' - tau_f,motor`` [N m], at the level's
        moving samples.
    d : ndarray, shape (N,)
        Deflection ``theta - q`` [rad] at those samples.
    prior : float
        The stiffness's prior [N m/rad] (the design table's), > 0.
    joint, level : int
        For the names and the card.
    hardening : bool
        Fit the bounded hardening (else a linear spring, ``c_status = "off"``).
    nuisance : ndarray, shape (N, m), optional
        Columns fitted beside the spring (e.g. a hysteresis), named ``nuisance_names``.
    min_share, stiffness_band, hardening_band, max_rel_std, min_samples
        The rules (module constants by default).

    Returns
    -------
    SpringFit
    """
    y = np.asarray(torque, dtype=np.float64).reshape(-1)
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    if y.shape != d.shape:
        raise DimensionError(f"torque, d: expected equal shapes (N,), got {y.shape} and {d.shape}")
    if not (np.isfinite(prior) and prior > 0):
        raise ConfigError(f"prior: expected a positive stiffness [N m/rad], got {prior!r}")
    lo, hi = hardening_band
    if not (-1.0 / HARDENING_PEAK < lo <= 0.0 <= hi):
        raise ConfigError(f"hardening_band: expected -1/{HARDENING_PEAK} < low <= 0 <= high, got {hardening_band}")
    N = np.zeros((d.size, 0)) if nuisance is None else np.asarray(nuisance, dtype=np.float64).reshape(d.size, -1)
    names = list(nuisance_names)
    if len(names) != N.shape[1]:
        raise DimensionError(f"nuisance_names: expected {N.shape[1]} names, got {len(names)}")
    fit = SpringFit(joint=int(joint), level=int(level), K=float(prior), K_prior=float(prior), K_status="prior",
                    c_status="prior" if hardening else "off", n_samples=int(d.size), deflection=_range(d))
    if d.size < min_samples:
        why = "not in the calibration" if d.size == 0 else f"only {d.size} moving samples (< {min_samples})"
        fit.reasons.append(f"K: {why}; the design table's value is kept")
        if hardening:
            fit.reasons.append("c: no stiffness fitted at this level; a linear spring")
        return fit
    W = np.column_stack([d, N])
    sc = np.linalg.norm(W, axis=0)
    sc = np.where(sc > 0, sc, 1.0)
    res = ols(W / sc, y, ["K"] + names)
    K, K_std = float(res.x[0] / sc[0]), float(res.std[0] / sc[0])
    fit.K_fitted, fit.share_K = K, projected_share(W, 0)
    fit.torque = _range(K * d)
    why = stiffness_rule(K, K_std, prior, fit.share_K, min_share, stiffness_band, max_rel_std)
    if why is not None:
        fit.reasons.append(why)
    else:
        fit.K, fit.K_std, fit.K_status = K, K_std, "fitted"
        fit.nuisance = {n: float(v / s) for n, v, s in zip(names, res.x[1:], sc[1:])}
    if fit.K_status != "fitted":
        if hardening:
            fit.reasons.append("c: the stiffness fell back; a linear spring")
        return fit
    if not hardening:
        return fit
    tq = float(np.quantile(np.abs(K * d), 0.99))
    if tq <= 0.0:
        fit.reasons.append("c: no spring torque in the data")
        return fit
    best = None
    for _ in range(2):  # the torque scale reads the no-load stiffness: once more with the hardening's own K
        Kd = fit.K if best is None else best[1]
        for Ts in TORQUE_SCALES:
            T = Ts * tq
            h = spring_hardening(d, Kd, 1.0, T)
            Wh = np.column_stack([d, h, N])
            s = np.linalg.norm(Wh, axis=0)
            s = np.where(s > 0, s, 1.0)
            r = ols(Wh / s, y, ["K", "c"] + names)
            x, xs = r.x / s, r.std / s
            c, status = float(x[1]), "fitted"
            if not (lo * x[0] <= c <= hi * x[0]):  # clipped to the band, the rest refitted with c fixed
                c, status = float(np.clip(c, lo * x[0], hi * x[0])), "bound"
                Wk = np.column_stack([d, N])
                r2 = ols(Wk / sc, y - c * h, ["K"] + names)
                x = np.concatenate([[r2.x[0] / sc[0], c], r2.x[1:] / sc[1:]])
                xs = np.concatenate([[r2.std[0] / sc[0], np.nan], r2.std[1:] / sc[1:]])
                sse = float(np.sum((y - c * h - Wk @ (r2.x / sc)) ** 2))
            else:
                sse = float(np.sum(r.residual**2))
            if best is None or sse < best[0]:
                best = (sse, float(x[0]), c, float(xs[1]), T, status, projected_share(Wh, 1),
                        {n: float(v) for n, v in zip(names, x[2:])}, float(xs[0]))
    _, K2, c, c_std, T, status, share, nuis, K2_std = best
    fit.share_c, fit.T = share, T
    if share < min_share:
        fit.reasons.append(f"c: the hardening explains {100 * share:.2g} % of the variance (< {100 * min_share:g} "
                           "%): not excited; a linear spring")
        return fit
    if status == "fitted" and abs(c) < MIN_SIGNIFICANCE * c_std:
        fit.reasons.append(f"c: {c:.3g} N m/rad is within {MIN_SIGNIFICANCE:g} std ({c_std:.2g}) of 0: not "
                           "determined; a linear spring")
        return fit
    if status == "bound":
        fit.reasons.append(f"c: the least-squares hardening leaves the band [{lo:g}, {hi:g}] K; clipped to {c:.4g}")
    if abs(K2 / prior - 1.0) > stiffness_band:  # the hardening moved K out of its band: keep the linear spring
        fit.reasons.append(f"c: with the hardening, K = {K2:.4g} leaves its band; a linear spring")
        return fit
    fit.K, fit.K_std, fit.c, fit.c_std, fit.c_status, fit.nuisance = K2, K2_std, c, \
        (None if status == "bound" else c_std), status, nuis
    fit.torque = _range(fit.K * d + spring_hardening(d, fit.K, c, T))
    return fit
