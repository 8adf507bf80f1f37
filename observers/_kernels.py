"""Compiled recursions of the adaptive detectors (`observers.adaptive`, `observers.bias_kalman`).

One kernel per detector runs the whole causal recursion of a recording; the
streaming forms run the same code on one sample with the state arrays
(`adaptive_run`'s sample is `_adaptive_sample`), so batch and stream perform
the same floating-point operations in the same order (their decisions agree
bit for bit). Every transcendental function of the features is evaluated
here, never in NumPy's vectorised loops (whose SIMD paths may differ from the
scalar ones in the last bit).

The adaptive detector's stream (`observers.AdaptiveStream`) keeps its whole
state in one float64 and one int64 array (`adaptive_stream_state`) and steps
in one compiled call for a measured residual (`adaptive_stream_step`: the
input checks, the reference acceleration, a learned correction's network,
the compensation and the threshold), or in two around a residual or a
correction computed in Python (`adaptive_stream_stage`,
`adaptive_stream_finish`). The learned correction's exact fixed-point
network (`learned.TorqueEstimator`) lives here for that reason:
`mlp_stage`, `mlp_commit`, its own stream's step `estimator_step` and the
one tanh of its batch and stream, `tanh_on_grid`.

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
from numba import literal_unroll, njit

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
def _adaptive_sample(k, r, dq, ddq, tau, G, feat, coef, v_rev, tau_scale, terms, term_col, a_f, lam, p_base, hold_n,
                     max_freeze_n, warm_n, theta, P, psif, counters, adapt, k_gain, ph, out_score, out_e):
    """Sample ``k`` of `adaptive_run` (the batch loops over it; a stream calls it on one row).

    ``k_gain`` and ``ph`` are scratch arrays of ``p`` values.
    """
    nj = r.shape[1]
    p = terms.shape[0]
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
        return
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
    alarm (the calibration pass). Each sample is `_adaptive_sample`, which the
    stream (`adaptive_stream_finish`) runs on its one row.
    """
    p = terms.shape[0]
    k_gain = np.empty(p)
    ph = np.empty(p)
    for k in range(r.shape[0]):
        _adaptive_sample(k, r, dq, ddq, tau, G, feat, coef, v_rev, tau_scale, terms, term_col, a_f, lam, p_base,
                         hold_n, max_freeze_n, warm_n, theta, P, psif, counters, adapt, k_gain, ph, out_score, out_e)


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


# ------------------------------------------------------------ the exact MLP (learned.TorqueEstimator's inference)
#: `tanh_on_grid` asks the library's ``tanh`` where its own value lies within this distance (9.1e-13) of a
#: rounding boundary of the grid: 175 times the two evaluations' combined error bound (5e-15 + 2.2e-16)
TANH_MARGIN = 2.0 ** -40
#: the head of an exact MLP's integer layout ``lay`` (`mlp_stage`); then 5 entries per layer
MLP_HEAD = 17
# exp(-2 |s|) = 2**-t, t = 2 log2(e) |s| (at most 120), as 2**-floor(t) * 2**-1/2 * exp(-f) with
# f = (t - floor(t) - 1/2) ln 2 in [-0.347, 0.347]: a table and Taylor's polynomial of degree 13
_TWO_LOG2E = 2.0 * 1.4426950408889634
_LN2 = 0.6931471805599453
_SQRT_HALF = 0.7071067811865476
_POW2 = np.array([2.0 ** -k for k in range(122)])
(_E0, _E1, _E2, _E3, _E4, _E5, _E6, _E7, _E8, _E9, _E10, _E11, _E12, _E13) = (
    (-1.0) ** n / math.factorial(n) for n in range(14))


@njit(cache=True, error_model="numpy", inline="always")
def _tanh_fast(a):
    """``tanh(a)`` for ``a >= 0`` within 5e-15, without a call (see `tanh_on_grid`)."""
    t = min(_TWO_LOG2E * a, 120.0)
    k = math.floor(t)
    f = (t - k - 0.5) * _LN2
    p = ((((((((((((_E13 * f + _E12) * f + _E11) * f + _E10) * f + _E9) * f + _E8) * f + _E7) * f + _E6) * f
               + _E5) * f + _E4) * f + _E3) * f + _E2) * f + _E1) * f + _E0
    u = _POW2[int(k)] * _SQRT_HALF * p
    return (1.0 - u) / (1.0 + u)


@njit(cache=True, error_model="numpy")
def tanh_on_grid(s, out, scale, unit):
    """``out[i] = rint(tanh(s[i]) * scale) * unit``, bit for bit, for a power of two ``scale = 1 / unit``.

    The one tanh of `learned.TorqueEstimator`'s batch and stream (1-D arrays;
    `tanh_on_grid_rows` for 2-D). The C library's ``tanh`` costs some 10-20
    ns a value, most of the network's time; this loop has no call and
    vectorises (about 2 ns). It forms ``y = tanh(|s|) scale`` from ``u =
    exp(-2 |s|)`` (a power of two from a table times Taylor's polynomial of
    degree 13 on a third of an octave) as ``(1 - u) / (1 + u)``, within
    ``5e-15`` of the true ``tanh`` (the worst case of the rounding errors;
    3.3e-16 seen over two million values), and the library's ``tanh``
    (glibc: 2 ulp, ``2.2e-16``) is as close; so where ``y`` is farther than
    ``TANH_MARGIN * scale`` from every rounding boundary ``k + 1/2``, both
    round to the same integer ``k``. Where a value is not (about 2 in 10**5
    on the 2**-23 grid; every value on a grid finer than 2**-38), the whole
    array is evaluated with the library's ``tanh`` instead. The sign is the
    argument's (``tanh`` is odd and rounding half to even is symmetric;
    ``-0.0`` stays ``-0.0``). ``s`` and ``out`` may not overlap. Returns the
    number of values near a boundary (0: the fast form stood).
    """
    lim = 0.5 - TANH_MARGIN * scale
    near = 0
    for i in range(s.shape[0]):
        y = _tanh_fast(abs(s[i])) * scale
        r = np.rint(y)
        near += 1 if abs(y - r) >= lim else 0
        out[i] = math.copysign(r * unit, s[i])
    if near:
        for i in range(s.shape[0]):
            out[i] = np.rint(math.tanh(s[i]) * scale) * unit
    return near


@njit(cache=True)
def tanh_on_grid_rows(s, scale, unit, out):
    """`tanh_on_grid` on each row of a 2-D array (the batch inference's)."""
    for i in range(s.shape[0]):
        tanh_on_grid(s[i], out[i], scale, unit)


@njit(cache=True)
def _accumulate(acc, W, w0, x, x0, n):
    """``acc += x[x0:x0 + n] @ W[w0:w0 + n]``, four inputs at a time (an exact layer: in any order)."""
    n_out = acc.shape[0]
    i = 0
    while i + 4 <= n:
        a0, a1, a2, a3 = x[x0 + i], x[x0 + i + 1], x[x0 + i + 2], x[x0 + i + 3]
        r = w0 + i
        for o in range(n_out):
            acc[o] += (W[r, o] * a0 + W[r + 1, o] * a1) + (W[r + 2, o] * a2 + W[r + 3, o] * a3)
        i += 4
    while i < n:
        a, r = x[x0 + i], w0 + i
        for o in range(n_out):
            acc[o] += W[r, o] * a
        i += 1


@njit(cache=True)
def mlp_stage(wts, lay, st, raw):
    """Stage one step of an exact MLP over a window of prepared rows; returns the ring position to commit.

    ``raw`` holds the ``nj nc`` finite raw inputs of the new sample (channel
    ``c`` of joint ``j`` at ``j nc + c``). They are normalised, clipped to
    ``+-clip``, rounded to the first layer's grid and written to the ring
    slot after the newest committed one (the whole ring on the first sample:
    edge padding); the window ending there runs through the exact layers
    (`tanh_on_grid` between them) and the de-normalised prediction goes to
    ``st[2:2 + nj]``. Nothing else changes until `mlp_commit`: a staged row
    that is never committed sits in a slot the next staged row overwrites and
    no window reads.

    ``lay`` (int64): ``[nj, nc, span, spacing, n_points, n_layers, mean, std,
    out_mean, out_std, clip, n_wts, ring, buf0, buf1, raw, st_size]``
    (offsets into ``wts``, then into ``st``), then ``[n_in, n_out, w, b,
    grid]`` per layer (offsets into ``wts``; ``grid`` holds the layer's input
    grid ``[scale, unit]``). ``st``: ``[newest ring slot, started,
    prediction (nj), ...]`` with the ring of ``span`` rows, two activation
    buffers (a layer's input, its sums) and the raw row at their offsets. The
    affine layers are exact (fixed point), so their order of summation does
    not matter (`_accumulate` adds four products at a time); the elementwise
    operations are those of `learned.TorqueEstimator.predict`. No allocation.
    """
    nj, nc, span, sp, T, nl = lay[0], lay[1], lay[2], lay[3], lay[4], lay[5]
    mean, std, omean, ostd, clip = lay[6], lay[7], lay[8], lay[9], wts[lay[10]]
    ring, inb, outb = lay[12], lay[13], lay[14]
    n = nj * nc
    g0 = lay[MLP_HEAD + 4]
    scale0, unit0 = wts[g0], wts[g0 + 1]
    first = st[1] == 0.0
    pos = 0 if first else (int(st[0]) + 1) % span
    for i in range(n):
        z = (raw[i] - wts[mean + i]) / wts[std + i]
        z = min(max(z, -clip), clip)
        v = np.rint(z * scale0) * unit0
        if first:
            for r in range(span):
                st[ring + r * n + i] = v
        else:
            st[ring + pos * n + i] = v
    for q in range(nl):
        base = MLP_HEAD + 5 * q
        n_in, n_out, w, b = lay[base], lay[base + 1], lay[base + 2], lay[base + 3]
        W = wts[w:w + n_in * n_out].reshape((n_in, n_out))
        acc = st[outb:outb + n_out]
        for o in range(n_out):
            acc[o] = wts[b + o]
        if q == 0:  # the window's rows straight from the ring, oldest first
            for t in range(T):
                _accumulate(acc, W, t * n, st, ring + ((pos - (T - 1 - t) * sp) % span) * n, n)
        else:
            _accumulate(acc, W, 0, st, inb, n_in)
        if q < nl - 1:  # the next layer's input, on its grid
            g = lay[base + 9]
            tanh_on_grid(acc, st[inb:inb + n_out], wts[g], wts[g + 1])
        else:
            for o in range(n_out):
                st[2 + o] = acc[o] * wts[ostd + o] + wts[omean + o]
    return pos


@njit(cache=True)
def mlp_commit(st, pos):
    """Keep the row `mlp_stage` staged at ``pos`` (the window advances)."""
    st[0] = pos
    st[1] = 1.0


@njit(cache=True)
def _mlp_load(st, raw, nj, nc, c, a):
    """Channel ``c`` (array ``a``) into the raw row; False when its shape is not (nj,) or a value is not finite."""
    if a.shape[0] != nj:
        return False
    for j in range(nj):
        v = a[j]
        if not math.isfinite(v):
            return False
        st[raw + j * nc + c] = v
    return True


@njit(cache=True)
def estimator_step(buf, lay, *cols):
    """One `learned.EstimatorStream` step in one call: the channels' arrays in, False (nothing changed) when one
    is misshapen or not finite.

    ``buf`` is ``[wts, st]`` (``lay[11]`` values of constants, then the state) of `mlp_stage`; the
    prediction is ``st[2:2 + nj]``.
    """
    nw = lay[11]
    wts, st = buf[:nw], buf[nw:]
    nj, nc, raw = lay[0], lay[1], lay[15]
    ok = True
    c = 0
    for a in literal_unroll(cols):  # (enumerate refuses a tuple of arrays of several layouts)
        if ok:
            ok = _mlp_load(st, raw, nj, nc, c, a)
        c += 1  # noqa: SIM113
    if not ok:
        return False
    pos = mlp_stage(wts, lay, st, st[raw:raw + nj * nc])
    mlp_commit(st, pos)
    return True


# ------------------------------------------------- the adaptive detector's stream (`observers.AdaptiveStream`)
# Its whole state and constants are two arrays: floats F and integers I. The header of I holds the sizes, the
# modes, the slot of each input role (-1: not read), offsets into I and, from _F_LAM on, the offset of each
# field of F (`adaptive_stream_state` builds both).
(_NJ, _NF, _P, _HOLD, _FREEZE, _WARM, _ADAPT, _CORR, _SRC, _M, _NC,
 _S_DQ, _S_DDQ, _S_DQREF, _S_TAU, _S_R, _S_Q,
 _I_FEAT, _I_TERMS, _I_TCOL, _I_CNT, _I_LAY, _I_ESLOT, _I_MISS, _I_LEN,
 _HAS_PREV, _STAGED_REF, _POS) = range(28)
_F_FIELDS = ("lam", "fs", "coef", "v_rev", "tau_scale", "a_f", "p0", "theta", "P", "psif", "prev_ref", "ref", "dq",
             "ddq", "tau", "r", "c", "rr", "zero", "score", "e", "k_gain", "ph", "slots", "est_wts", "est_st")
(_F_LAM, _F_FS, _F_COEF, _F_VREV, _F_TSC, _F_AF, _F_P0, _F_THETA, _F_PP, _F_PSIF, _F_PREV, _F_REF, _F_DQ,
 _F_DDQ, _F_TAU, _F_R, _F_C, _F_RR, _F_ZERO, _F_SCORE, _F_E, _F_KG, _F_PH, _F_SLOTS, _F_EW, _F_ES) = \
    range(28, 28 + len(_F_FIELDS))
_I_HEAD = 28 + len(_F_FIELDS)
#: correction modes: none, the compiled exact MLP (run inside the step), a Python object's prediction
CORR_NONE, CORR_MLP, CORR_OBJECT = 0, 1, 2
#: source modes: a sample signal (read inside the step), a Python object's residual
SRC_SIGNAL, SRC_OBJECT = 0, 1
#: input roles of the stream's slots (the sample signals it reads)
ROLES = ("dq", "ddq_ref", "dq_ref", "tau", "r", "q")


def adaptive_stream_state(*, nj: int, lam: float, fs: float, coef: np.ndarray, v_rev: np.ndarray,
                          tau_scale: np.ndarray, a_f: np.ndarray, p0: np.ndarray, theta: np.ndarray, P: np.ndarray,
                          counters: np.ndarray, feat: np.ndarray, terms: np.ndarray, term_col: np.ndarray,
                          hold_n: int, max_freeze_n: int, warm_n: int, adapt: bool, roles: dict[str, int],
                          n_slots: int, corr: int, src: int, est: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The float and integer arrays ``(F, I)`` of `adaptive_stream_step`, `_stage` and `_finish`.

    ``theta`` (nj, p), ``P`` (nj, p, p) and ``counters`` (5,) are the
    compensation's starting state (`adaptive_run`'s), copied. ``roles`` maps
    each of `ROLES` that the step reads to its slot (the position of that
    signal among the arrays a step passes); ``est`` is ``(wts, lay,
    channel_slots)`` of a compiled correction (`mlp_stage`).
    """
    nf, p = int(np.size(feat)), int(np.size(terms))
    wts, lay, eslots = est if est is not None else (np.zeros(0), np.zeros(int(MLP_HEAD), dtype=np.int64), [])
    st_size = int(lay[16]) if est is not None else 0
    fields = {"lam": [lam], "fs": [fs], "coef": coef, "v_rev": v_rev, "tau_scale": tau_scale, "a_f": a_f, "p0": p0,
              "theta": theta, "P": P, "psif": np.zeros(nj * p), "prev_ref": np.zeros(nj), "ref": np.zeros(nj),
              "dq": np.zeros(nj), "ddq": np.zeros(nj), "tau": np.zeros(nj), "r": np.zeros(nj), "c": np.zeros(nj),
              "rr": np.zeros(nj), "zero": np.zeros(nj), "score": [np.nan], "e": np.zeros(nj), "k_gain": np.zeros(p),
              "ph": np.zeros(p), "slots": np.zeros(n_slots * nj), "est_wts": wts, "est_st": np.zeros(st_size)}
    parts, offs, size = [], [], 0
    for name in _F_FIELDS:
        a = np.ascontiguousarray(np.asarray(fields[name], dtype=np.float64).reshape(-1))
        parts.append(a)
        offs.append(size)
        size += a.size
    F = np.concatenate(parts)
    head = np.full(_I_HEAD, -1, dtype=np.int64)
    head[[_NJ, _NF, _P, _HOLD, _FREEZE, _WARM, _ADAPT, _CORR, _SRC, _M, _NC]] = [
        nj, nf, p, hold_n, max_freeze_n, warm_n, int(bool(adapt)), corr, src, n_slots, len(eslots)]
    for k, name in enumerate(ROLES):
        head[_S_DQ + k] = roles.get(name, -1)
    head[[_HAS_PREV, _STAGED_REF, _POS]] = 0
    head[_F_LAM:_F_LAM + len(_F_FIELDS)] = offs
    blocks = [np.asarray(feat, dtype=np.int64).reshape(-1), np.asarray(terms, dtype=np.int64).reshape(-1),
              np.asarray(term_col, dtype=np.int64).reshape(-1), np.asarray(counters, dtype=np.int64).reshape(-1),
              np.asarray(lay, dtype=np.int64).reshape(-1), np.asarray(eslots, dtype=np.int64).reshape(-1),
              np.zeros(n_slots, dtype=np.int64), np.zeros(n_slots, dtype=np.int64)]  # missing flags, lengths
    at = _I_HEAD
    for k, b in enumerate(blocks):
        head[_I_FEAT + k] = at
        at += b.size
    return F, np.concatenate([head] + blocks)


@njit(cache=True)
def _load_slot(F, I, k, a):
    """Slot ``k``'s array into F's slot rows (its first nj values; the length is checked by the roles)."""
    nj = I[_NJ]
    o = I[_F_SLOTS] + k * nj
    for j in range(min(nj, a.shape[0])):
        F[o + j] = a[j]


@njit(cache=True)
def _slot_ok(I, k, n, finite, F):
    """Slot ``k`` is present (not missing), of nj values and, where ``finite``, finite."""
    if I[I[_I_MISS] + k] != 0 or n != I[_NJ]:
        return False
    if finite:
        o = I[_F_SLOTS] + k * I[_NJ]
        for j in range(I[_NJ]):
            if not math.isfinite(F[o + j]):
                return False
    return True


@njit(cache=True)
def _row_from_slot(F, I, k, dst):
    nj = I[_NJ]
    o = I[_F_SLOTS] + k * nj
    for j in range(nj):
        F[dst + j] = F[o + j]


@njit(cache=True)
def _stage(F, I):
    """Check the sample's inputs, form the features' rows and stage the compiled correction (see
    `adaptive_stream_stage`)."""
    nj = I[_NJ]
    lens = I[I[_I_LEN]:I[_I_LEN] + I[_M]]
    # the threshold's state signals, as observers.features.SampleFeatures reads them
    k = I[_S_DQ]
    if not _slot_ok(I, k, lens[k], True, F):
        return 1
    _row_from_slot(F, I, k, I[_F_DQ])
    I[_STAGED_REF] = 0
    k = I[_S_DDQ]
    if k >= 0:
        if I[I[_I_MISS] + k] == 0:  # the sample's own ddq_ref
            if not _slot_ok(I, k, lens[k], True, F):
                return 1
            _row_from_slot(F, I, k, I[_F_DDQ])
        else:  # none: the backward difference of dq_ref over the samples used (0 at the first)
            kr = I[_S_DQREF]
            if not _slot_ok(I, kr, lens[kr], True, F):
                return 1
            _row_from_slot(F, I, kr, I[_F_REF])
            dd, ref, prev, fs = I[_F_DDQ], I[_F_REF], I[_F_PREV], F[I[_F_FS]]
            for j in range(nj):
                F[dd + j] = (F[ref + j] - F[prev + j]) * fs if I[_HAS_PREV] != 0 else 0.0
            I[_STAGED_REF] = 1
    k = I[_S_TAU]
    if k >= 0:
        if not _slot_ok(I, k, lens[k], True, F):
            return 1
        _row_from_slot(F, I, k, I[_F_TAU])
    k = I[_S_Q]  # the model columns' position
    if k >= 0 and not _slot_ok(I, k, lens[k], True, F):
        return 1
    if I[_SRC] == SRC_SIGNAL:  # the measured signal as the residual: any values, nj of them
        k = I[_S_R]
        if not _slot_ok(I, k, lens[k], False, F):
            return 1
        _row_from_slot(F, I, k, I[_F_R])
    if I[_CORR] == CORR_MLP:
        lay = I[I[_I_LAY]:I[_I_ESLOT]]
        nc = I[_NC]
        wts = F[I[_F_EW]:I[_F_ES]]
        st = F[I[_F_ES]:I[_F_ES] + lay[16]]
        raw = lay[15]
        for c in range(nc):
            k = I[I[_I_ESLOT] + c]
            if not _slot_ok(I, k, lens[k], True, F):
                return 2
            o = I[_F_SLOTS] + k * nj
            for j in range(nj):
                st[raw + j * nc + c] = F[o + j]
        I[_POS] = mlp_stage(wts, lay, st, st[raw:raw + nj * nc])
    return 0


@njit(cache=True)
def _load_all(F, I, slots):
    """Every slot's array into F (as far as it fits) and the slots' lengths into I."""
    at = I[_I_LEN]
    k = 0
    for a in literal_unroll(slots):  # (enumerate refuses a tuple of arrays of several layouts)
        I[at + k] = a.shape[0]
        _load_slot(F, I, k, a)
        k += 1  # noqa: SIM113


@njit(cache=True)
def adaptive_stream_stage(F, I, *slots):
    """The first half of a step whose source or correction is a Python object: check the sample's inputs
    (``slots``: one array per signal, by `ROLES` and the correction's channels), form the threshold's state
    rows and stage the compiled correction's window (`mlp_stage`). Returns 0 (go on), 1 (drop the sample:
    a state signal or ``q`` is missing, misshapen or not finite) or 2 (the correction's inputs are: drop it
    once the source has seen the sample, as a correction object that faults would). Nothing is committed.
    """
    _load_all(F, I, slots)
    return _stage(F, I)


@njit(cache=True)
def _finish(F, I, G):
    """Commit the staged sample and run the compensation on it (`_adaptive_sample`); returns 1 for an alarm."""
    nj, p, nf = I[_NJ], I[_P], I[_NF]
    corr = I[_CORR]
    r, c, rr = I[_F_R], I[_F_C], I[_F_RR]
    if corr == CORR_MLP:
        st = F[I[_F_ES]:]
        mlp_commit(st, I[_POS])
        for j in range(nj):
            F[c + j] = st[2 + j]
    for j in range(nj):
        F[rr + j] = F[r + j] - F[c + j] if corr != CORR_NONE else F[r + j]
    if I[_STAGED_REF] != 0:
        for j in range(nj):
            F[I[_F_PREV] + j] = F[I[_F_REF] + j]
        I[_HAS_PREV] = 1
    row = (1, nj)
    _adaptive_sample(0, F[rr:rr + nj].reshape(row), F[I[_F_DQ]:I[_F_DQ] + nj].reshape(row),
                     F[I[_F_DDQ]:I[_F_DDQ] + nj].reshape(row), F[I[_F_TAU]:I[_F_TAU] + nj].reshape(row), G,
                     I[I[_I_FEAT]:I[_I_FEAT] + nf], F[I[_F_COEF]:I[_F_COEF] + nj * nf].reshape((nj, nf)),
                     F[I[_F_VREV]:I[_F_VREV] + nj], F[I[_F_TSC]:I[_F_TSC] + nj],
                     I[I[_I_TERMS]:I[_I_TERMS] + p], I[I[_I_TCOL]:I[_I_TCOL] + p], F[I[_F_AF]:I[_F_AF] + nj],
                     F[I[_F_LAM]], F[I[_F_P0]:I[_F_P0] + nj * p].reshape((nj, p)), I[_HOLD], I[_FREEZE], I[_WARM],
                     F[I[_F_THETA]:I[_F_THETA] + nj * p].reshape((nj, p)),
                     F[I[_F_PP]:I[_F_PP] + nj * p * p].reshape((nj, p, p)),
                     F[I[_F_PSIF]:I[_F_PSIF] + nj * p].reshape((nj, p)), I[I[_I_CNT]:I[_I_CNT] + 5], I[_ADAPT] != 0,
                     F[I[_F_KG]:I[_F_KG] + p], F[I[_F_PH]:I[_F_PH] + p], F[I[_F_SCORE]:I[_F_SCORE] + 1],
                     F[I[_F_E]:I[_F_E] + nj].reshape(row))
    return 1 if F[I[_F_SCORE]] > 1.0 else 0


@njit(cache=True)
def adaptive_stream_finish(F, I, G, r, c):
    """The second half of such a step, after `adaptive_stream_stage` returned 0 and the source (and a
    correction object) gave their values: ``G`` the model columns (nj, width), C-contiguous (zeros (nj, 1)
    without model terms), ``r`` the residual (nj values; ignored for a signal source), ``c`` the correction
    object's prediction (nj values; ignored otherwise). Returns 1 for an alarm, 0 for none, -1 for an ``r``,
    -2 for a ``c`` and -3 for a ``G`` of the wrong size (nothing committed then).
    """
    nj = I[_NJ]
    if I[_SRC] == SRC_OBJECT:
        if len(r) != nj:
            return -1
        for j in range(nj):
            F[I[_F_R] + j] = r[j]
    if I[_CORR] == CORR_OBJECT:
        if len(c) != nj:
            return -2
        for j in range(nj):
            F[I[_F_C] + j] = c[j]
    if G.shape[0] != nj:
        return -3
    return _finish(F, I, G[None, :, :])


@njit(cache=True)
def adaptive_stream_step(F, I, *slots):
    """A whole step in one call, for a signal source with no correction object and no model columns:
    `adaptive_stream_stage` then `adaptive_stream_finish`. Returns 1 (alarm), 0 (none) or -1 (the sample is
    dropped; nothing changed)."""
    _load_all(F, I, slots)
    if _stage(F, I) != 0:
        return -1
    nj = I[_NJ]
    z = I[_F_ZERO]
    return _finish(F, I, F[z:z + nj].reshape((1, nj, 1)))
