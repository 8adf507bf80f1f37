"""Compiled recursions of the adaptive detectors (`observers.adaptive`, `observers.bias_kalman`).

One kernel per detector runs the whole causal recursion of a recording; the
streaming forms call the same kernel on one sample with the state arrays, so
batch and stream perform the same floating-point operations in the same
order (their decisions agree bit for bit). Every transcendental function of
the features is evaluated here, never in NumPy's vectorised loops (whose SIMD
paths may differ from the scalar ones in the last bit).

Feature codes of the threshold (``feat``): 0 constant, 1 ``|q'|``, 2
``|q''_ref|``, 3 ``|tau|``, 4 ``exp(-|q'| / v_rev)`` (the friction reversal),
the features of `observers.features` by their names.
Regressor codes of the adaptation (``terms``): 0 offset, 1 ``tanh(q' / v_rev)``
(Coulomb scale), 2 ``q'`` (viscous scale), 3 a model column ``G[:, j, c]``
(``c`` from ``term_col``), 4 ``tau^3 / tau_scale^2`` (a hardening or softening
spring read through a linear one).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["adaptive_run", "bias_kalman_run", "FEATURE_CODES", "TERM_CODES"]

FEATURE_CODES = {"1": 0, "dq": 1, "ddq_ref": 2, "tau": 3, "reversal": 4}
TERM_CODES = {"offset": 0, "coulomb": 1, "viscous": 2, "payload": 3, "gravity": 3, "rigid": 3, "spring": 4}


@njit(cache=True)
def _feature(code: int, dq: float, ddq: float, tau: float, v_rev: float) -> float:
    if code == 0:
        return 1.0
    if code == 1:
        return abs(dq)
    if code == 2:
        return abs(ddq)
    if code == 3:
        return abs(tau)
    return math.exp(-abs(dq) / v_rev)


@njit(cache=True)
def _threshold(j: int, dq: float, ddq: float, tau: float, feat: np.ndarray, coef: np.ndarray,
               v_rev: np.ndarray) -> float:
    e = 0.0
    for f in range(feat.shape[0]):
        e += coef[j, f] * _feature(feat[f], dq, ddq, tau, v_rev[j])
    return e


@njit(cache=True)
def _gate(alarm: bool, counters: np.ndarray, hold_n: int, max_freeze_n: int) -> bool:
    """Count this sample's alarm; True when the adaptation may run after it.

    ``counters = [frozen for, samples since the last alarm, released, may adapt]``.
    Adaptation runs once ``hold_n`` samples passed without an alarm. Inside
    an alarm and its hold it is frozen; a frozen stretch longer than
    ``max_freeze_n`` samples (alarms that flicker count as one) releases it
    until the next quiet hold: the robot has changed, not collided.
    """
    if alarm:
        counters[1] = 0
    else:
        counters[1] += 1
    if counters[1] > hold_n:
        counters[0] = 0
        counters[2] = 0
        ok = True
    elif counters[2] == 1:
        ok = True
    else:
        counters[0] += 1
        if counters[0] > max_freeze_n:
            counters[2] = 1
            ok = True
        else:
            ok = False
    counters[3] = 1 if ok else 0
    return ok


#: the RLS covariance's diagonal may grow to this multiple of its prior
P_CAP = 100.0


@njit(cache=True)
def _shrink(P, p_base, factor):
    """Scale each joint's ``P`` so that no diagonal entry exceeds ``factor`` times ``p_base``."""
    nj, p = p_base.shape
    for j in range(nj):
        big = 0.0
        for i in range(p):
            if p_base[j, i] > 0.0 and P[j, i, i] / (factor * p_base[j, i]) > big:
                big = P[j, i, i] / (factor * p_base[j, i])
        if big > 1.0:
            for i in range(p):
                for m in range(p):
                    P[j, i, m] /= big


@njit(cache=True)
def adaptive_run(r, dq, ddq, tau, G, feat, coef, v_rev, tau_scale, terms, term_col, a_f, lam, p_base, hold_n,
                 max_freeze_n, warm_n, theta, P, psif, counters, adapt, out_score, out_e):
    """RLS compensation of a residual, frozen around alarms; writes ``out_score`` (N,) and ``out_e`` (N, nj).

    State (updated in place): ``theta`` (nj, p), ``P`` (nj, p, p), ``psif``
    (nj, p) (the regressors through the residual's own first-order filter
    with pole ``a_f[j]``) and ``counters`` (5,) (see `_gate`). ``p_base``
    (nj, p) is the prior's diagonal: ``P``'s diagonal stays below `P_CAP`
    times it. The first ``warm_n`` samples adapt whatever the alarms
    (``counters[4]`` counts the samples seen); when they end, ``P`` is
    scaled back under ``p_base`` so that the start's wide prior does not
    leave the estimate agile for the rest of the recording. ``adapt`` False disables the
    update (the parameters stay at ``theta``). ``coef`` of ``inf`` gives no
    alarm (the calibration pass).
    """
    n, nj = r.shape
    p = terms.shape[0]
    k_gain = np.empty(p)
    ph = np.empty(p)
    for k in range(n):
        score = 0.0
        for j in range(nj):
            for i in range(p):
                t = terms[i]
                if t == 0:
                    v = 1.0
                elif t == 1:
                    v = math.tanh(dq[k, j] / v_rev[j])
                elif t == 2:
                    v = dq[k, j]
                elif t == 3:
                    v = G[k, j, term_col[i]]
                else:
                    v = tau[k, j] * tau[k, j] * tau[k, j] / (tau_scale[j] * tau_scale[j])
                psif[j, i] = a_f[j] * psif[j, i] + (1.0 - a_f[j]) * v
            c = 0.0
            for i in range(p):
                c += theta[j, i] * psif[j, i]
            e = r[k, j] - c
            out_e[k, j] = e
            eps = _threshold(j, dq[k, j], ddq[k, j], tau[k, j], feat, coef, v_rev)
            ratio = abs(e) / eps
            if ratio > score:
                score = ratio
        out_score[k] = score
        may = _gate(score > 1.0, counters, hold_n, max_freeze_n)
        counters[4] += 1
        if counters[4] == warm_n + 1:  # the warm-up is over: back to the memory's own uncertainty
            _shrink(P, p_base, 1.0)
        if not (adapt and (may or counters[4] <= warm_n)):
            continue
        for j in range(nj):
            # recursive least squares with exponential forgetting, on the filtered regressors
            den = lam
            for i in range(p):
                s = 0.0
                for m in range(p):
                    s += P[j, i, m] * psif[j, m]
                ph[i] = s
                den += psif[j, i] * s
            for i in range(p):
                k_gain[i] = ph[i] / den
            e = out_e[k, j]
            for i in range(p):
                theta[j, i] += k_gain[i] * e
            for i in range(p):
                for m in range(p):
                    P[j, i, m] = (P[j, i, m] - k_gain[i] * ph[m]) / lam
        # no excitation in a direction makes forgetting inflate P there: cap its scale
        _shrink(P, p_base, P_CAP)


@njit(cache=True)
def bias_kalman_run(z, u, dq, ddq, tau, feat, coef, v_rev, K_free, K_frozen, F_free, F_frozen, dt, hold_n,
                    max_freeze_n, x, u_prev, counters, started, out_score, out_d):
    """Per-joint Kalman filter on ``[p, d, b]`` with two stationary gains; writes ``out_score`` and ``out_d``.

    ``x`` (nj, 3), ``u_prev`` (nj,) and ``counters`` (4,) are updated in
    place; ``started[0]`` is 0 before the first sample (which initialises
    ``p = z``, ``d = 0`` and keeps ``b``). ``dt[k]`` is the interval before
    sample k. The bias is frozen (its gain row zero, the disturbance a random
    walk) at a sample after which `_gate` said no.
    """
    n, nj = z.shape
    for k in range(n):
        frozen = counters[3] == 0
        Fm = F_frozen if frozen else F_free
        Km = K_frozen if frozen else K_free
        score = 0.0
        for j in range(nj):
            if started[0] == 0:
                x[j, 0] = z[k, j]
                x[j, 1] = 0.0
            else:
                h = dt[k]
                ubar = 0.5 * (u[k, j] + u_prev[j])
                p_pred = x[j, 0] + h * (ubar + x[j, 1] + x[j, 2])
                d_pred = Fm[j] * x[j, 1]
                b_pred = x[j, 2]
                innov = z[k, j] - p_pred
                x[j, 0] = p_pred + Km[j, 0] * innov
                x[j, 1] = d_pred + Km[j, 1] * innov
                x[j, 2] = b_pred + Km[j, 2] * innov
            u_prev[j] = u[k, j]
            out_d[k, j] = x[j, 1]
            eps = _threshold(j, dq[k, j], ddq[k, j], tau[k, j], feat, coef, v_rev)
            ratio = abs(x[j, 1]) / eps
            if ratio > score:
                score = ratio
        started[0] = 1
        out_score[k] = score
        _gate(score > 1.0, counters, hold_n, max_freeze_n)
