"""The compiled plant: the simulator's right-hand side, integrator, sensors and controller (numba).

One control period of the closed-loop simulator (`vsadyn.sim.simulator`) is,
for each run of a batch: the encoders' readings (jitter, periodic error,
quantisation, a dropped sample held; `vsadyn.sim.sensors`), the causal velocity
estimates, the gain-scheduled PID (`vsadyn.sim.controller.pid_torque`), the
coefficients held over the period (motor friction with temperature, position
and load; the cable's torque; the dead band; `vsadyn.sim.effects`), then
``nsub`` classical RK4 steps (`vsadyn.sim.integrator.rk4_step`) of the plant
(`PlantDynamics.derivative`: closed-form link dynamics, the spring with its
hardening and hysteresis, friction, gear ripple, the contact force, a payload's
link constants from its grasp to its release). `closed_loop` runs a whole batch
of recordings in one compiled call; `plant_rhs` is the batched right-hand side
alone (what `PlantDynamics.derivative` evaluates). `impact_loop` is the impact
simulator's loop of the safety study (`vsadyn.sim.impact.ImpactSimulator.run`):
the same right-hand side with the body's contact force, its RK4 steps on the
arm's and the body's states together, the encoders, the PID and the safety
reactions' commands, for a batch of runs in one call.

The expressions are those of the NumPy code, operation for operation, so the
recordings equal the NumPy loop's where the operations are the same
(additions, products, divisions, rounding, clipping, and sin, cos and exp,
which agree with NumPy's bit for bit on this platform). ``tanh`` comes from the
platform's math library, which differs from NumPy's vectorised one by one ulp
on about a quarter of its arguments; the steep smoothing of the friction law at
zero velocity amplifies those differences in the true states to about 1e-8
over a few seconds, while the encoders' quantised readings, and with them every
measured signal, stay equal in the tests. `RECORDING_RTOL` and `RECORDING_ATOL`
state the agreement that is tested. Over longer recordings the true angle
eventually meets a half-count boundary where the two disagree: from there on
a reading may differ by an encoder count (and the controller's command by
that count's gain), and the two recordings go on as two equally valid
realisations of the same run, their true states about one count apart.
Every random number is drawn beforehand, in NumPy, from the run's seeds
(`vsadyn.sim.effects.prepare_run_effects`), so a seed gives the recording it
gave before. The functions are compiled once and cached on disk
(``cache=True``): a second process loads them without compiling.

Speed without a changed number: the right-hand side takes numbers and tuples,
never an array (an array handed to a function inlined in the loop costs two
atomic reference count updates per call: a third of the loop's time before),
and returns its derivative as a tuple; a saturated ``tanh`` (``|a| >= 22``,
exactly +-1 from the platform's own) and the exponential of a friction law
without a Stribeck term (``fs * exp(..)`` is ``fs * 0.0``) are not evaluated.
What remains is mostly the math library's ``sin``/``cos``, ``exp`` and ``tanh``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["N_EFFECT", "N_LINK", "N_PLANT", "RECORDING_ATOL", "RECORDING_RTOL", "closed_loop", "impact_loop", "open_loop",
           "plant_rhs"]

#: relative tolerance within which a compiled recording equals the NumPy loop's (one ulp of tanh per
#: evaluation, grown by the friction's steep smoothing at zero velocity over a few seconds)
RECORDING_RTOL = 1e-7
#: absolute tolerance of the same comparison, for signals that cross zero [SI units of the signal]
RECORDING_ATOL = 1e-7

# link constants (`PlantDynamics.link_constants`), one row per run (and per payload segment)
_ALPHA, _BETA, _A, _I2, _G1C, _G1S, _G2C, _G2S, _AX, _AY = range(10)
N_LINK = 10
# plant constants, one row per run: inverse rotor inertia, the link side's friction coefficients and the
# inverse Stribeck and smoothing velocities of both sides (link 0, 1; motor 0, 1)
_BINV = 0  # 2
_FCL, _FVL, _FSL = 2, 4, 6  # 2 each (link side)
_IVS, _IVSM = 8, 12  # 4 each: link joint 0, 1, motor joint 0, 1
N_PLANT = 16
# plant effects (`vsadyn.sim.effects.PlantEffects`), one row per run, 2 per entry (joint 0, 1)
_HARD, _HINV, _HYST, _HRATE, _RAMP, _RK, _RPH = 0, 2, 4, 6, 8, 10, 12
N_EFFECT = 14
# per-period inputs held over the period: motor torque, motor friction (fc, fv, fs), dead band, link torque
_TAU, _FCM, _FVM, _FSM, _BAND, _CAB = 0, 2, 4, 6, 8, 10
N_HELD = 12


@njit(cache=True, inline="always")
def _tanh(a):
    """``np.tanh(a)``, its saturation answered without the call.

    For ``|a| >= 22`` the platform's ``tanh`` returns exactly +-1 (glibc's own branch; the exact value
    rounds to 1 from ``|a| > 19.06`` on), so this is the same number bit for bit; the steep smoothing of
    the friction law saturates on about two thirds of the evaluations.
    """
    if a >= 22.0:
        return 1.0
    if a <= -22.0:
        return -1.0
    return np.tanh(a)


@njit(cache=True, inline="always")
def _friction(v, fc, fs, fv, ivs, ivsm):
    """`vsadyn.friction_law` of one interface: ``(fc + fs exp(-(v/vs)^2)) tanh(v/vsm) + fv v``.

    Without a Stribeck term (``fs == 0``, the link side of the shipped arm) the exponential is not
    evaluated: ``fs * exp(..)`` is then ``fs * 0.0`` for any finite velocity (the same signed zero), the
    same number.
    """
    r = v * ivs
    e = np.exp(-(r * r)) if fs != 0.0 else 0.0
    return (fc + fs * e) * _tanh(v * ivsm) + fv * v


@njit(cache=True)
def _tuple8(a):
    """The 8 first entries of ``a`` as a tuple (a state, for `_rhs`)."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7])


@njit(cache=True)
def _plant_tuple(a):
    """A row of plant constants (`N_PLANT`) as a tuple, for `_rhs`."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12], a[13], a[14], a[15])


@njit(cache=True)
def _link_tuple(a):
    """A row of link constants (`N_LINK`) as a tuple, for `_rhs`."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9])


@njit(cache=True)
def _effect_tuple(a):
    """A row of plant effects (`N_EFFECT`) as a tuple, for `_rhs`."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12], a[13])


@njit(cache=True)
def _held_tuple(a):
    """The inputs held over a period (`N_HELD`) as a tuple, for `_rhs`."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11])


@njit(cache=True)
def _flag_tuple(a):
    """The 11 switches of `_rhs` (the first entries of ``a``) as a tuple."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10])


@njit(cache=True, inline="always")
def _rhs(x, lc, pp, fe, u, K0, K1, F, s, on2, te0, te1, flags):
    """dx/dt of one run's state ``x`` (8: q, theta, dq, dtheta per joint), as a tuple of 8.

    ``lc`` link constants, ``pp`` plant constants, ``fe`` plant effects, ``u`` the inputs held over the
    period; ``K0, K1`` the springs' stiffness, ``F, s, on2`` the contact force, its distance and link,
    ``te0, te1`` a further torque on the links. ``flags``: friction, band, hardening, hysteresis, ripple,
    cable, external torque, hold link 1, link 2, motor 1, motor 2 (`PlantDynamics.derivative`).
    Every argument is a number or a tuple (`_tuple8`, `_link_tuple`, `_plant_tuple`, `_effect_tuple`,
    `_held_tuple`, `_flag_tuple`), none an array: inlined in a loop, an array argument costs two atomic
    reference count updates per call, which took a third of the closed loop's time.
    """
    q0, q1, th0, th1, d1, d2, w0, w1 = x
    c1, c2 = np.cos(q0), np.cos(q1)
    s1, s2 = np.sin(q0), np.sin(q1)
    alpha, beta = lc[_ALPHA], lc[_BETA]
    if beta != 0.0:
        P = alpha * c2 + beta * s2
        hh = beta * c2 - alpha * s2
    else:
        P = alpha * c2
        hh = -alpha * s2
    m11 = lc[_A] + 2.0 * P
    I2 = lc[_I2]
    m12 = I2 + P
    c12 = c1 * c2 - s1 * s2
    if lc[_G2S] != 0.0:
        g2 = lc[_G2C] * c12 + lc[_G2S] * (s1 * c2 + c1 * s2)
    else:
        g2 = lc[_G2C] * c12
    if lc[_G1S] != 0.0:
        g1 = (lc[_G1C] * c1 + lc[_G1S] * s1) + g2
    else:
        g1 = lc[_G1C] * c1 + g2
    dj0 = th0 - q0
    dj1 = th1 - q1
    if flags[1]:  # dead band
        b0, b1 = u[_BAND], u[_BAND + 1]
        dj0 = dj0 - min(max(dj0, -b0), b0)
        dj1 = dj1 - min(max(dj1, -b1), b1)
    tj0 = K0 * dj0
    tj1 = K1 * dj1
    if flags[2]:  # the harmonic drive's hardening
        ua = tj0 * fe[_HINV]
        ua2 = ua * ua
        tj0 = tj0 * (1.0 + fe[_HARD] * K0 * ua2 / (1.0 + ua2))
        ub = tj1 * fe[_HINV + 1]
        ub2 = ub * ub
        tj1 = tj1 * (1.0 + fe[_HARD + 1] * K1 * ub2 / (1.0 + ub2))
    if flags[3]:  # the spring's hysteresis
        tj0 = tj0 + fe[_HYST] * _tanh((w0 - d1) / fe[_HRATE])
        tj1 = tj1 + fe[_HYST + 1] * _tanh((w1 - d2) / fe[_HRATE + 1])
    if lc[_AY] != 0.0:
        lever = lc[_AX] * c2 + lc[_AY] * s2
    else:
        lever = lc[_AX] * c2
    Fs2 = F * on2 * s
    rhs1 = tj0 + F * (s + on2 * lever) - hh * (2.0 * d1 + d2) * d2 - g1
    rhs2 = tj1 + Fs2 + hh * d1 * d1 - g2
    if flags[6]:
        rhs1 = rhs1 + te0
        rhs2 = rhs2 + te1
    dm0 = u[_TAU] - tj0
    dm1 = u[_TAU + 1] - tj1
    if flags[0]:  # friction, link side (the plant's coefficients) and motor side (this period's)
        rhs1 = rhs1 - _friction(d1, pp[_FCL], pp[_FSL], pp[_FVL], pp[_IVS], pp[_IVSM])
        rhs2 = rhs2 - _friction(d2, pp[_FCL + 1], pp[_FSL + 1], pp[_FVL + 1], pp[_IVS + 1], pp[_IVSM + 1])
        dm0 = dm0 - _friction(w0, u[_FCM], u[_FSM], u[_FVM], pp[_IVS + 2], pp[_IVSM + 2])
        dm1 = dm1 - _friction(w1, u[_FCM + 1], u[_FSM + 1], u[_FVM + 1], pp[_IVS + 3], pp[_IVSM + 3])
    if flags[4]:  # gear ripple
        dm0 = dm0 - fe[_RAMP] * np.sin(fe[_RK] * th0 + fe[_RPH])
        dm1 = dm1 - fe[_RAMP + 1] * np.sin(fe[_RK + 1] * th1 + fe[_RPH + 1])
    if flags[5]:  # the cable's torque, held over the period
        rhs1 = rhs1 + u[_CAB]
        rhs2 = rhs2 + u[_CAB + 1]
    h0, h1 = flags[7], flags[8]
    if not (h0 or h1):
        det = m11 * I2 - m12 * m12
        a0 = (I2 * rhs1 - m12 * rhs2) / det
        a1 = (m11 * rhs2 - m12 * rhs1) / det
    elif h0 and h1:
        a0 = 0.0
        a1 = 0.0
    elif h0:
        a0 = 0.0
        a1 = rhs2 / I2
    else:
        a0 = rhs1 / m11
        a1 = 0.0
    b0 = 0.0 if flags[9] else dm0 * pp[_BINV]
    b1 = 0.0 if flags[10] else dm1 * pp[_BINV + 1]
    return d1, d2, w0, w1, a0, a1, b0, b1


@njit(cache=True)
def plant_rhs(x, lc, pp, fe, held, K, F, s, on2, te, flags, out):
    """The plant's right-hand side for a batch: ``out`` (8, B) = dx/dt of ``x`` (8, B).

    Parameters
    ----------
    x : ndarray, shape (8, B)
        q, theta, dq, dtheta (joint 0, 1 each) [rad, rad/s] per run.
    lc, pp, fe : ndarray, shapes (B, N_LINK), (B, N_PLANT), (B, N_EFFECT)
        Link constants, plant constants and plant effects of each run.
    held : ndarray, shape (B, N_HELD)
        The inputs held over the period (motor torque [N m], motor friction coefficients, dead band [rad],
        link torque [N m]).
    K : ndarray, shape (2, B)
        Spring stiffness [N m/rad].
    F, s, on2 : ndarray, shape (B,)
        Contact force [N] (signed), its distance from the joint [m], 1 on link 2.
    te : ndarray, shape (2, B)
        Further external torque on the links [N m] (used where ``flags[6]``).
    flags : ndarray of bool, shape (11,)
        See `_rhs`.
    out : ndarray, shape (8, B)
    """
    B = x.shape[1]
    fl = _flag_tuple(flags)
    for b in range(B):
        r = _rhs((x[0, b], x[1, b], x[2, b], x[3, b], x[4, b], x[5, b], x[6, b], x[7, b]), _link_tuple(lc[b]),
                 _plant_tuple(pp[b]), _effect_tuple(fe[b]), _held_tuple(held[b]), K[0, b], K[1, b], F[b], s[b], on2[b],
                 te[0, b], te[1, b], fl)
        for i in range(8):
            out[i, b] = r[i]


@njit(cache=True, inline="always")
def _quantise(v, res):
    return res * np.round(v / res)


@njit(cache=True)
def closed_loop(b_lo, b_hi, x0, lc_seg, seg_k, pp, fe, flags, n_steps, nsub, h, fr, fs, alpha, res_q, res_th,
                thd, tff, qr, dqr, lvi, gains, dt, ilim, tau_max, Kt, Fs, S, L1,
                fcm0, fvm0, fsm0, fric, band, jit, dropped, enc, pos, load_mu, cab,
                Q, TH, DQ, DTH, VQ, VTH, TAU, QM, THM):
    """A batch of closed-loop runs, each one control period after another (see the module docstring).

    Shapes: ``B`` runs, ``N`` periods (the longest run's); per-sample inputs ``(N + 1, 2, B)`` or
    ``(N + 1, B)``, outputs ``(N, 2, B)``, written for ``k < n_steps[b]``.

    Parameters
    ----------
    b_lo, b_hi : the runs ``b_lo <= b < b_hi`` of the batch are integrated.
    x0 : (8, B) initial states. lc_seg : (B, n_seg, N_LINK) each run's link constants per payload
        segment, from the period ``seg_k[b, i]`` on (int64 (B, n_seg), unused entries larger than N).
    pp, fe : (B, N_PLANT), (B, N_EFFECT). flags : bool (11,), as `_rhs` (flags 7-10 off), plus
        11: motor friction per period (temperature, position or load), 12: jitter, 13: encoder error,
        14: dropped samples, 15: position friction, 16: load friction.
    n_steps : int64 (B,). nsub, h : RK4 steps per period and their length [s]. fr : (3 nsub,) the
        fractions of a period at each step's start, middle and end. fs, alpha : sampling rate [Hz] and
        the velocity filter's factor. res_q, res_th : encoder resolutions [rad].
    thd, tff, qr, dqr : (N + 1, 2, B) the controller's plan and reference. lvi : int64 (N + 1, 2, B)
        level minus one. gains : (2, 4 levels, 4). dt, ilim : control period [s], integral limit [rad s].
        tau_max : (2,).
    Kt : (N + 1, 2, B) spring stiffness. Fs : (N + 1, B) signed contact force. S, L1 : (N, B) its
        distance and link for the period k -> k + 1.
    fcm0, fvm0, fsm0 : (2,) the plant's motor friction coefficients. fric, band : (N + 1, 2, B) friction
        factor and dead band. jit : (N + 1, B) sampling delay [s]. dropped : bool (N + 1, B).
        enc, pos : (3, 2, B) encoder error and position friction (amplitude, periods, phase).
        load_mu : (2, B). cab : (5, 2, B) the cable (k, a, rest, h, rate).
    """
    x = np.empty(8)
    xs = np.empty(8)
    kk = np.empty((4, 8))  # the RK4 stages
    u = np.zeros(N_HELD)
    lc = np.empty(N_LINK)
    half = 0.5 * h
    sixth = h / 6.0
    fs_dt = fs
    fl = _flag_tuple(flags)
    for b in range(b_lo, b_hi):
        for i in range(8):
            x[i] = x0[i, b]
        iseg = 0
        for i in range(N_LINK):
            lc[i] = lc_seg[b, 0, i]
        lct = _link_tuple(lc)
        ppb = _plant_tuple(pp[b])
        feb = _effect_tuple(fe[b])
        # sensors at sample 0
        qs0, qs1, ts0, ts1 = x[0], x[1], x[2], x[3]
        if flags[12]:
            jk = jit[0, b]
            qs0, qs1, ts0, ts1 = qs0 + jk * x[4], qs1 + jk * x[5], ts0 + jk * x[6], ts1 + jk * x[7]
        if flags[13]:
            qs0 = qs0 + enc[0, 0, b] * np.sin(enc[1, 0, b] * qs0 + enc[2, 0, b])
            qs1 = qs1 + enc[0, 1, b] * np.sin(enc[1, 1, b] * qs1 + enc[2, 1, b])
        qm0, qm1 = _quantise(qs0, res_q), _quantise(qs1, res_q)
        tm0, tm1 = _quantise(ts0, res_th), _quantise(ts1, res_th)
        # the velocity estimators' last readings and estimates
        eq0, eq1, et0, et1 = qm0, qm1, tm0, tm1
        vq0, vq1, vt0, vt1 = x[4], x[5], x[6], x[7]
        I0 = 0.0
        I1 = 0.0
        gap = 1.0
        for k in range(n_steps[b]):
            while iseg + 1 < seg_k.shape[1] and seg_k[b, iseg + 1] == k:
                iseg += 1
                for i in range(N_LINK):
                    lc[i] = lc_seg[b, iseg, i]
                lct = _link_tuple(lc)
            if k > 0:
                qs0, qs1, ts0, ts1 = x[0], x[1], x[2], x[3]
                if flags[12]:
                    jk = jit[k, b]
                    qs0, qs1, ts0, ts1 = qs0 + jk * x[4], qs1 + jk * x[5], ts0 + jk * x[6], ts1 + jk * x[7]
                if flags[13]:
                    qs0 = qs0 + enc[0, 0, b] * np.sin(enc[1, 0, b] * qs0 + enc[2, 0, b])
                    qs1 = qs1 + enc[0, 1, b] * np.sin(enc[1, 1, b] * qs1 + enc[2, 1, b])
                qn0, qn1 = _quantise(qs0, res_q), _quantise(qs1, res_q)
                tn0, tn1 = _quantise(ts0, res_th), _quantise(ts1, res_th)
                if not flags[14]:
                    vq0 = vq0 + alpha * ((qn0 - eq0) * fs_dt - vq0)
                    vq1 = vq1 + alpha * ((qn1 - eq1) * fs_dt - vq1)
                    vt0 = vt0 + alpha * ((tn0 - et0) * fs_dt - vt0)
                    vt1 = vt1 + alpha * ((tn1 - et1) * fs_dt - vt1)
                    eq0, eq1, et0, et1 = qn0, qn1, tn0, tn1
                    qm0, qm1, tm0, tm1 = qn0, qn1, tn0, tn1
                elif not dropped[k, b]:
                    f_g = fs / gap
                    vq0 = vq0 + alpha * ((qn0 - eq0) * f_g - vq0)
                    vq1 = vq1 + alpha * ((qn1 - eq1) * f_g - vq1)
                    vt0 = vt0 + alpha * ((tn0 - et0) * f_g - vt0)
                    vt1 = vt1 + alpha * ((tn1 - et1) * f_g - vt1)
                    eq0, eq1, et0, et1 = qn0, qn1, tn0, tn1
                    qm0, qm1, tm0, tm1 = qn0, qn1, tn0, tn1
                    gap = 1.0
                else:  # a dropped sample: every reading held, the next one differences over the gap
                    gap = gap + 1.0
            Q[k, 0, b] = x[0]; Q[k, 1, b] = x[1]; TH[k, 0, b] = x[2]; TH[k, 1, b] = x[3]
            DQ[k, 0, b] = x[4]; DQ[k, 1, b] = x[5]; DTH[k, 0, b] = x[6]; DTH[k, 1, b] = x[7]
            VQ[k, 0, b] = vq0; VQ[k, 1, b] = vq1; VTH[k, 0, b] = vt0; VTH[k, 1, b] = vt1
            QM[k, 0, b] = qm0; QM[k, 1, b] = qm1; THM[k, 0, b] = tm0; THM[k, 1, b] = tm1
            # the gain-scheduled PID (`pid_torque`); the gains read in place (a row view would cost
            # reference counting every period)
            l0, l1 = lvi[k, 0, b], lvi[k, 1, b]
            I0 = min(max(I0 + (qr[k, 0, b] - qm0) * dt, -ilim), ilim)
            I1 = min(max(I1 + (qr[k, 1, b] - qm1) * dt, -ilim), ilim)
            ta0 = (tff[k, 0, b] + gains[0, l0, 0] * (thd[k, 0, b] - tm0) + gains[0, l0, 1] * I0
                   + gains[0, l0, 2] * (dqr[k, 0, b] - vt0) + gains[0, l0, 3] * (vq0 - vt0))
            ta1 = (tff[k, 1, b] + gains[1, l1, 0] * (thd[k, 1, b] - tm1) + gains[1, l1, 1] * I1
                   + gains[1, l1, 2] * (dqr[k, 1, b] - vt1) + gains[1, l1, 3] * (vq1 - vt1))
            ta0 = min(max(ta0, -tau_max[0]), tau_max[0])
            ta1 = min(max(ta1, -tau_max[1]), tau_max[1])
            TAU[k, 0, b] = ta0
            TAU[k, 1, b] = ta1
            u[_TAU] = ta0
            u[_TAU + 1] = ta1
            K00, K01 = Kt[k, 0, b], Kt[k, 1, b]
            dK0, dK1 = Kt[k + 1, 0, b] - K00, Kt[k + 1, 1, b] - K01
            Fa = Fs[k, b]
            dF = Fs[k + 1, b] - Fa
            sk, lk = S[k, b], L1[k, b]
            if flags[1]:
                u[_BAND] = band[k, 0, b]
                u[_BAND + 1] = band[k, 1, b]
            if flags[11]:  # this period's motor friction (`PlantDynamics.step_friction`)
                for j in range(2):
                    fac = fric[k, j, b]
                    if flags[15]:
                        fac = fac * (1.0 + pos[0, j, b] * np.sin(pos[1, j, b] * x[j] + pos[2, j, b]))
                    dJ = x[2 + j] - x[j]
                    if flags[1]:
                        bw = band[k, j, b]
                        dJ = dJ - min(max(dJ, -bw), bw)
                    fc = fcm0[j] * fac
                    if flags[16]:
                        fc = fc + load_mu[j, b] * abs((Kt[k, j, b]) * dJ)
                    u[_FCM + j] = fc
                    u[_FVM + j] = fvm0[j] * fac
                    u[_FSM + j] = fsm0[j] * fac
            else:
                for j in range(2):
                    u[_FCM + j] = fcm0[j]
                    u[_FVM + j] = fvm0[j]
                    u[_FSM + j] = fsm0[j]
            if flags[5]:  # the cable's torque (`PlantEffects.link_torque`)
                for j in range(2):
                    r = x[j] - cab[2, j, b]
                    u[_CAB + j] = -(cab[0, j, b] * r + cab[1, j, b] * np.sin(2.0 * r)
                                    + cab[3, j, b] * np.tanh(x[4 + j] / cab[4, j, b]))
            ut = _held_tuple(u)
            for i in range(nsub):  # RK4 (`rk4_step`): stiffness and contact force at t, t + h/2, t + h
                fa, fm, fb = fr[3 * i], fr[3 * i + 1], fr[3 * i + 2]
                Ka0, Ka1 = K00 + fa * dK0, K01 + fa * dK1
                Km0, Km1 = K00 + fm * dK0, K01 + fm * dK1
                Kb0, Kb1 = K00 + fb * dK0, K01 + fb * dK1
                Fpa, Fpm, Fpb = Fa + fa * dF, Fa + fm * dF, Fa + fb * dF
                for st in range(4):  # one call site of the right-hand side (compiled inline once)
                    if st == 0:
                        for j in range(8):
                            xs[j] = x[j]
                        Kc0, Kc1, Fc = Ka0, Ka1, Fpa
                    elif st == 3:
                        for j in range(8):
                            xs[j] = x[j] + h * kk[2, j]
                        Kc0, Kc1, Fc = Kb0, Kb1, Fpb
                    else:
                        for j in range(8):
                            xs[j] = x[j] + half * kk[st - 1, j]
                        Kc0, Kc1, Fc = Km0, Km1, Fpm
                    r = _rhs(_tuple8(xs), lct, ppb, feb, ut, Kc0, Kc1, Fc, sk, lk, 0.0, 0.0, fl)
                    for j in range(8):
                        kk[st, j] = r[j]
                for j in range(8):
                    x[j] = x[j] + sixth * (kk[0, j] + 2.0 * (kk[1, j] + kk[2, j]) + kk[3, j])


@njit(cache=True)
def open_loop(x0, lc, pp, fe, held, K, te, flags, n, h, out_every, X):
    """The open-loop plant under inputs held over the whole run (`vsadyn.sim.simulator.integrate`).

    ``x0`` (8, B) initial states; ``lc, pp, fe, held`` as `plant_rhs`; ``K`` (2, B) stiffness, ``te`` (2, B)
    external torque on the links (no contact force); ``n`` RK4 steps of ``h`` [s]; ``X`` (n // out_every + 1,
    8, B) receives the state at the start and after every ``out_every``-th step.
    """
    B = x0.shape[1]
    x = np.empty(8)
    xs = np.empty(8)
    kk = np.empty((4, 8))
    half = 0.5 * h
    sixth = h / 6.0
    fl = _flag_tuple(flags)
    for b in range(B):
        for j in range(8):
            x[j] = x0[j, b]
            X[0, j, b] = x[j]
        ub = _held_tuple(held[b])
        lcb, ppb, feb = _link_tuple(lc[b]), _plant_tuple(pp[b]), _effect_tuple(fe[b])
        for k in range(n):
            for st in range(4):
                if st == 0:
                    for j in range(8):
                        xs[j] = x[j]
                elif st == 3:
                    for j in range(8):
                        xs[j] = x[j] + h * kk[2, j]
                else:
                    for j in range(8):
                        xs[j] = x[j] + half * kk[st - 1, j]
                r = _rhs(_tuple8(xs), lcb, ppb, feb, ub, K[0, b], K[1, b], 0.0, 0.0, 0.0, te[0, b], te[1, b], fl)
                for j in range(8):
                    kk[st, j] = r[j]
            for j in range(8):
                x[j] = x[j] + sixth * (kk[0, j] + 2.0 * (kk[1, j] + kk[2, j]) + kk[3, j])
            if (k + 1) % out_every == 0:
                for j in range(8):
                    X[(k + 1) // out_every, j, b] = x[j]


# ------------------------------------------------------------------ the impact loop (`vsadyn.sim.impact`)
# reaction modes of `impact_loop` (`vsadyn.sim.reactions.MODES`, in that order)
MODE_TRACK, MODE_STOP, MODE_REFLEX, MODE_ZERO_G = 0, 1, 2, 3
# controller scalars of `impact_loop` (``cpar``)
_C_DT, _C_ILIM, _C_FS, _C_ALPHA, _C_RESQ, _C_RESTH, _C_H, _C_SW = range(8)
N_CPAR = 8
# body scalars of `impact_loop` (``bpar``): stiffness, mass, Hunt-Crossley factor, link thickness, link lengths,
# joint 2's position in link 1's frame
_B_K, _B_M, _B_ALPHA, _B_THICK, _B_L0, _B_L1, _B_A0, _B_A1 = range(8)
N_BPAR = 8
# the per-sample traces of `impact_loop`: (B,) per sample (``o1``) and (2, B) per sample (``o2``)
O1_FORCE, O1_PEAK, O1_BODY_ENERGY, O1_POINT = range(4)
N_O1 = 4
O2_TAU_EXT, O2_TAU, O2_Q, O2_THETA, O2_DQ, O2_QM, O2_THM, O2_VQ, O2_VTH, O2_QREF, O2_DQREF, O2_DDQREF = range(12)
N_O2 = 12


@njit(cache=True, inline="always")
def _gravity(q0, q1, u1, h2, g0):
    """`vsadyn.twolink.gravity` at ``(q0, q1)`` of a model's ``u1, h2, g0`` (each (2,)): (g1, g2) [N m]."""
    q12 = q0 + q1
    c, s = np.cos(q12), np.sin(q12)
    t2 = -((c * -h2[1] - s * h2[0]) * g0[0] + (s * -h2[1] + c * h2[0]) * g0[1])
    c, s = np.cos(q0), np.sin(q0)
    t1 = -((c * -u1[1] - s * u1[0]) * g0[0] + (s * -u1[1] + c * u1[0]) * g0[1]) + t2
    return t1, t2


@njit(cache=True, inline="always")
def _body_contact(q0, q1, dq0, dq1, bx, by, bvx, bvy, on2, side, bpar):
    """`vsadyn.sim.body.link_contact` and `BodyRegion.force` of one run: the force [N], its torque on the links
    (2) [N m], the penetration [m], where on the link it acts [m] and the push direction ``sigma n`` (2)."""
    phi = q0 + on2 * q1
    u0, u1 = np.cos(phi), np.sin(phi)
    n0, n1 = side * -u1, side * u0
    c1, s1 = np.cos(q0), np.sin(q0)
    a0, a1 = bpar[_B_A0], bpar[_B_A1]
    r0 = bx - on2 * (a0 * c1 - a1 * s1)
    r1 = by - on2 * (a0 * s1 + a1 * c1)
    s = u0 * r0 + u1 * r1
    length = bpar[_B_L1] if on2 > 0 else bpar[_B_L0]
    pen = -(n0 * r0 + n1 * r1)
    if not (s >= 0 and s <= length and pen < bpar[_B_THICK]):
        pen = -1.0
    q12 = q0 + q1
    c12, s12 = np.cos(q12), np.sin(q12)
    jx2 = -s * s12
    jy2 = s * c12
    if on2 > 0:
        jx1 = -(a0 * s1 + a1 * c1) + jx2
        jy1 = (a0 * c1 - a1 * s1) + jy2
    else:
        jx1 = -s * s1
        jy1 = s * c1
    jx2 = on2 * jx2
    jy2 = on2 * jy2
    vc0 = jx1 * dq0 + jx2 * dq1
    vc1 = jy1 * dq0 + jy2 * dq1
    dpen = n0 * (vc0 - bvx) + n1 * (vc1 - bvy)
    f = 0.0
    if pen > 0:
        kp = bpar[_B_K] * pen
        if bpar[_B_ALPHA] != 0.0:
            kp = kp * (1.0 + (1.5 * bpar[_B_ALPHA]) * dpen)
        f = max(kp, 0.0)
    te0 = -f * (jx1 * n0 + jy1 * n1)
    te1 = -f * (jx2 * n0 + jy2 * n1)
    return f, te0, te1, pen, s, n0, n1


@njit(cache=True)
def impact_loop(k_from, k_to, fresh, imp, ref, plans, gains, level, nsub, cpar, tau_max, lc, pp, fe, umot, flags,
                gnom, K_L, K_1, soften, mode, k_r, reflex_n, push, body, clamped, bpar, p0, side, on2,
                st_x, st_b, st_i, st_e, st_h, held, start, o1, o2, lv, energy, xe, ke, save, sv_x, sv_b, sv_2):
    """Samples ``k_from[b] <= k < k_to`` of a batch of impact runs (`vsadyn.sim.impact.ImpactSimulator.run`).

    Per sample and run: the encoders and the causal velocity estimates, the body's force at the sample, the
    reaction's switches, the gain-scheduled PID (`vsadyn.sim.controller.pid_torque`, the integral advancing only
    while the run tracks), the reaction's command where it acts (`vsadyn.sim.reactions`), then ``nsub`` RK4
    steps (`vsadyn.sim.integrator.rk4_step`) of the arm and the body together, the springs' stiffness at each
    step's start, middle and end (blending to level 1 after a soften), the largest force the integrator met.
    Shapes: ``B`` runs, ``S`` impacts, ``N`` samples. The run's state is read from and written back to the
    ``st_*`` arrays, so a loop that steps detectors between samples calls this once per sample.

    Parameters
    ----------
    k_from : int64 (B,). k_to : int. fresh : bool (B,): the estimators' state already holds sample
        ``k_from`` (the run's first sample, or a branch's saved state): no encoder step there.
    imp : int64 (B,) each run's impact. ref : (3, N + 1, 2, S) the reference q, dq, ddq. plans : (4, N + 1, 2, S)
        theta_d, tau_ff at the commanded level, then at level 1. gains : (2, 4 levels, 4). level : int.
        nsub : RK4 steps per period.
    cpar : (N_CPAR,) control period [s], integral limit [rad s], rate [Hz], velocity filter factor, encoder
        resolutions [rad], RK4 step [s], the DVSA's switch time [s]. tau_max : (2,).
    lc, pp, fe : (N_LINK,), (N_PLANT,), (N_EFFECT,) the plant's rows (`plant_rhs`). umot : (6,) the motor's
        friction coefficients (Coulomb, viscous, Stribeck per joint). flags : bool (11,) as `_rhs`.
    gnom : (3, 2) the nominal model's ``u1, h2, g0`` (its gravity, for the reactions).
    K_L, K_1 : (2,) the springs' stiffness at the level and at level 1 [N m/rad]. soften : bool (B,).
    mode : int64 (B,) `MODE_TRACK`... k_r : int64 (B,) the reaction's sample (-1: never). reflex_n : int.
    push : (2, B) the reflex's torque [N m]. body, clamped : bool. bpar : (N_BPAR,). p0 : (2, B) where each
    body stands [m]. side : (B,) +-1. on2 : (B,) 1.0 where link 2 hits.
    st_x (8, B), st_b (4, B), st_i (2, B), st_e (4, 2, B), st_h (2, 2, B), held : bool (B,), start : int64 (B,)
        The state: arm, body (offset, velocity), the PID's integral, the estimators' last readings and
        estimates (q, then theta), the held angles (q, theta), whether a hold started, the contact start.
    o1 : (N_O1, N, B), o2 : (N_O2, N, 2, B), lv : int8 (N, 2, B) the traces.
    energy : bool; xe (N, 8, B), ke (N, 2, B): the state at each period's end and the stiffness there.
    save : bool; sv_x (N, 8, B), sv_b (N, 4, B), sv_2 (N, 5, 2, B): the state at each sample (integral,
        estimators).
    """
    B = imp.size
    h = cpar[_C_H]
    half = 0.5 * h
    sixth = h / 6.0
    fs, alpha_v = cpar[_C_FS], cpar[_C_ALPHA]
    res_q, res_th = cpar[_C_RESQ], cpar[_C_RESTH]
    dt, ilim, sw = cpar[_C_DT], cpar[_C_ILIM], cpar[_C_SW]
    x = np.empty(8)
    xs = np.empty(8)
    bb = np.empty(4)
    bs = np.empty(4)
    kk = np.empty((4, 8))
    kb = np.empty((4, 4))
    u = np.zeros(N_HELD)
    for j in range(2):
        u[_FCM + j] = umot[j]
        u[_FVM + j] = umot[2 + j]
        u[_FSM + j] = umot[4 + j]
    Ks = np.empty((3, 2))
    mb = bpar[_B_M]
    u1n, h2n, g0n = gnom[0], gnom[1], gnom[2]
    # the rows as tuples: an array passed to an inlined function costs reference counting at each call
    bpt = (bpar[0], bpar[1], bpar[2], bpar[3], bpar[4], bpar[5], bpar[6], bpar[7])
    lct, ppt, fet, fl = _link_tuple(lc), _plant_tuple(pp), _effect_tuple(fe), _flag_tuple(flags)
    for b in range(B):
        i_b = imp[b]
        for i in range(8):
            x[i] = st_x[i, b]
        for i in range(4):
            bb[i] = st_b[i, b]
        I0, I1 = st_i[0, b], st_i[1, b]
        eq0, eq1, vq0, vq1 = st_e[0, 0, b], st_e[0, 1, b], st_e[1, 0, b], st_e[1, 1, b]
        et0, et1, vt0, vt1 = st_e[2, 0, b], st_e[2, 1, b], st_e[3, 0, b], st_e[3, 1, b]
        hq0, hq1, ht0, ht1 = st_h[0, 0, b], st_h[0, 1, b], st_h[1, 0, b], st_h[1, 1, b]
        hld = held[b]
        kr = k_r[b]
        md = mode[b]
        sft = soften[b]
        on2b, sideb = on2[b], side[b]
        px, py = p0[0, b], p0[1, b]
        for k in range(k_from[b], k_to):
            if not (fresh[b] and k == k_from[b]):  # the encoders' readings and the velocity estimates
                qn0, qn1 = _quantise(x[0], res_q), _quantise(x[1], res_q)
                tn0, tn1 = _quantise(x[2], res_th), _quantise(x[3], res_th)
                vq0 = vq0 + alpha_v * ((qn0 - eq0) * fs - vq0)
                vq1 = vq1 + alpha_v * ((qn1 - eq1) * fs - vq1)
                vt0 = vt0 + alpha_v * ((tn0 - et0) * fs - vt0)
                vt1 = vt1 + alpha_v * ((tn1 - et1) * fs - vt1)
                eq0, eq1, et0, et1 = qn0, qn1, tn0, tn1
            qm0, qm1, tm0, tm1 = eq0, eq1, et0, et1
            if save:
                for i in range(8):
                    sv_x[k, i, b] = x[i]
                for i in range(4):
                    sv_b[k, i, b] = bb[i]
                sv_2[k, 0, 0, b] = I0; sv_2[k, 0, 1, b] = I1
                sv_2[k, 1, 0, b] = eq0; sv_2[k, 1, 1, b] = eq1; sv_2[k, 2, 0, b] = vq0; sv_2[k, 2, 1, b] = vq1
                sv_2[k, 3, 0, b] = et0; sv_2[k, 3, 1, b] = et1; sv_2[k, 4, 0, b] = vt0; sv_2[k, 4, 1, b] = vt1
            # the body's force at the sample
            f_k = 0.0
            if body:
                f_k, te0, te1, _, s_k, _, _ = _body_contact(x[0], x[1], x[4], x[5], px + bb[0], py + bb[1], bb[2],
                                                            bb[3], on2b, sideb, bpt)
                o2[O2_TAU_EXT, k, 0, b] = te0
                o2[O2_TAU_EXT, k, 1, b] = te1
                o1[O1_POINT, k, b] = s_k if f_k > 0 else 0.0
            o1[O1_FORCE, k, b] = f_k
            if f_k > 0 and start[b] < 0:
                start[b] = k
            # the reaction's switches at this sample
            act = kr >= 0 and k >= kr
            soft = act and sft
            lvl = 1 if soft else level
            g0 = gains[0, lvl - 1]
            g1 = gains[1, lvl - 1]
            if act and ((md == MODE_STOP and k == kr) or (md == MODE_REFLEX and k == kr + reflex_n)):
                hq0, hq1, ht0, ht1 = qm0, qm1, tm0, tm1
                hld = True
            pl = 2 if soft else 0
            track = (not act) or md == MODE_TRACK
            qr0, qr1 = ref[0, k, 0, i_b], ref[0, k, 1, i_b]
            dqr0, dqr1 = ref[1, k, 0, i_b], ref[1, k, 1, i_b]
            if track:
                dqf0, dqf1, ddqf0, ddqf1 = dqr0, dqr1, ref[2, k, 0, i_b], ref[2, k, 1, i_b]
                I0 = min(max(I0 + (qr0 - qm0) * dt, -ilim), ilim)
                I1 = min(max(I1 + (qr1 - qm1) * dt, -ilim), ilim)
            else:
                dqf0, dqf1, ddqf0, ddqf1 = 0.0, 0.0, 0.0, 0.0
            ta0 = (plans[pl + 1, k, 0, i_b] + g0[0] * (plans[pl, k, 0, i_b] - tm0) + g0[1] * I0
                   + g0[2] * (dqr0 - vt0) + g0[3] * (vq0 - vt0))
            ta1 = (plans[pl + 1, k, 1, i_b] + g1[0] * (plans[pl, k, 1, i_b] - tm1) + g1[1] * I1
                   + g1[2] * (dqr1 - vt1) + g1[3] * (vq1 - vt1))
            if not track:  # the reaction's command replaces the PID's
                if hld:
                    gh0, gh1 = _gravity(hq0, hq1, u1n, h2n, g0n)
                    ta0 = gh0 + g0[0] * (ht0 - tm0) - g0[2] * vt0 + g0[3] * (vq0 - vt0)
                    ta1 = gh1 + g1[0] * (ht1 - tm1) - g1[2] * vt1 + g1[3] * (vq1 - vt1)
                    qr0, qr1 = hq0, hq1
                elif md == MODE_REFLEX:
                    gq0, gq1 = _gravity(qm0, qm1, u1n, h2n, g0n)
                    ta0 = gq0 + push[0, b] - g0[2] * vt0 + g0[3] * (vq0 - vt0)
                    ta1 = gq1 + push[1, b] - g1[2] * vt1 + g1[3] * (vq1 - vt1)
                    qr0, qr1 = qm0, qm1
                elif md == MODE_ZERO_G:
                    gq0, gq1 = _gravity(qm0, qm1, u1n, h2n, g0n)
                    ta0 = gq0 + g0[3] * (vq0 - vt0)
                    ta1 = gq1 + g1[3] * (vq1 - vt1)
                    qr0, qr1 = qm0, qm1
            ta0 = min(max(ta0, -tau_max[0]), tau_max[0])
            ta1 = min(max(ta1, -tau_max[1]), tau_max[1])
            o2[O2_TAU, k, 0, b] = ta0; o2[O2_TAU, k, 1, b] = ta1
            o2[O2_Q, k, 0, b] = x[0]; o2[O2_Q, k, 1, b] = x[1]
            o2[O2_THETA, k, 0, b] = x[2]; o2[O2_THETA, k, 1, b] = x[3]
            o2[O2_DQ, k, 0, b] = x[4]; o2[O2_DQ, k, 1, b] = x[5]
            o2[O2_QM, k, 0, b] = qm0; o2[O2_QM, k, 1, b] = qm1
            o2[O2_THM, k, 0, b] = tm0; o2[O2_THM, k, 1, b] = tm1
            o2[O2_VQ, k, 0, b] = vq0; o2[O2_VQ, k, 1, b] = vq1
            o2[O2_VTH, k, 0, b] = vt0; o2[O2_VTH, k, 1, b] = vt1
            o2[O2_QREF, k, 0, b] = qr0; o2[O2_QREF, k, 1, b] = qr1
            o2[O2_DQREF, k, 0, b] = dqf0; o2[O2_DQREF, k, 1, b] = dqf1
            o2[O2_DDQREF, k, 0, b] = ddqf0; o2[O2_DDQREF, k, 1, b] = ddqf1
            lv[k, 0, b] = lvl
            lv[k, 1, b] = lvl
            # the period: the motor torque held, the stiffness at each step's start, middle and end
            u[_TAU] = ta0
            u[_TAU + 1] = ta1
            ut = _held_tuple(u)
            peak = f_k
            for i in range(nsub):
                for m in range(3):
                    fr = (i + 0.5 * m) / nsub
                    if soft:
                        blend = 1.0
                        if sw > 0:
                            sb = min(max(((k - kr) + fr) / fs / sw, 0.0), 1.0)
                            blend = 3 * (sb * sb) - 2 * sb ** 3.0
                        Ks[m, 0] = K_L[0] + (K_1[0] - K_L[0]) * blend
                        Ks[m, 1] = K_L[1] + (K_1[1] - K_L[1]) * blend
                    else:
                        Ks[m, 0] = K_L[0]
                        Ks[m, 1] = K_L[1]
                for st in range(4):  # one call site of the right-hand side
                    if st == 0:
                        for j in range(8):
                            xs[j] = x[j]
                        for j in range(4):
                            bs[j] = bb[j]
                        m = 0
                    elif st == 3:
                        for j in range(8):
                            xs[j] = x[j] + h * kk[2, j]
                        for j in range(4):
                            bs[j] = bb[j] + h * kb[2, j]
                        m = 2
                    else:
                        for j in range(8):
                            xs[j] = x[j] + half * kk[st - 1, j]
                        for j in range(4):
                            bs[j] = bb[j] + half * kb[st - 1, j]
                        m = 1
                    f, te0, te1, n0, n1 = 0.0, 0.0, 0.0, 0.0, 0.0
                    if body:
                        f, te0, te1, _, _, n0, n1 = _body_contact(xs[0], xs[1], xs[4], xs[5], px + bs[0], py + bs[1],
                                                                  bs[2], bs[3], on2b, sideb, bpt)
                        peak = max(peak, f)
                    r = _rhs(_tuple8(xs), lct, ppt, fet, ut, Ks[m, 0], Ks[m, 1], 0.0, 0.0, 0.0, te0, te1, fl)
                    for j in range(8):
                        kk[st, j] = r[j]
                    if body and not clamped:
                        kb[st, 0] = bs[2]
                        kb[st, 1] = bs[3]
                        kb[st, 2] = (f / mb) * n0
                        kb[st, 3] = (f / mb) * n1
                    else:
                        for j in range(4):
                            kb[st, j] = 0.0
                for j in range(8):
                    x[j] = x[j] + sixth * (kk[0, j] + 2.0 * (kk[1, j] + kk[2, j]) + kk[3, j])
                for j in range(4):
                    bb[j] = bb[j] + sixth * (kb[0, j] + 2.0 * (kb[1, j] + kb[2, j]) + kb[3, j])
            eb = 0.0
            if body:
                f_end, _, _, pen, _, _, _ = _body_contact(x[0], x[1], x[4], x[5], px + bb[0], py + bb[1], bb[2],
                                                          bb[3], on2b, sideb, bpt)
                peak = max(peak, f_end)
                pp_ = max(pen, 0.0)
                eb = 0.5 * bpar[_B_K] * (pp_ * pp_)
                if not clamped:
                    eb = eb + 0.5 * mb * (bb[2] * bb[2] + bb[3] * bb[3])
                else:
                    eb = eb + 0.0
            o1[O1_PEAK, k, b] = peak
            o1[O1_BODY_ENERGY, k, b] = eb
            if energy:
                for j in range(8):
                    xe[k, j, b] = x[j]
                ke[k, 0, b] = Ks[2, 0]
                ke[k, 1, b] = Ks[2, 1]
        for i in range(8):
            st_x[i, b] = x[i]
        for i in range(4):
            st_b[i, b] = bb[i]
        st_i[0, b], st_i[1, b] = I0, I1
        st_e[0, 0, b], st_e[0, 1, b], st_e[1, 0, b], st_e[1, 1, b] = eq0, eq1, vq0, vq1
        st_e[2, 0, b], st_e[2, 1, b], st_e[3, 0, b], st_e[3, 1, b] = et0, et1, vt0, vt1
        st_h[0, 0, b], st_h[0, 1, b], st_h[1, 0, b], st_h[1, 1, b] = hq0, hq1, ht0, ht1
        held[b] = hld


@njit(cache=True)
def take_before(a, idx, k_end, out):
    """``out[k, :, b] = a[k, :, idx[b]]`` for ``k < k_end[b]``: each run's samples before its branch.

    ``a`` (N, M, S), ``out`` (N, M, B) (the same dtype), ``idx`` and ``k_end`` int64 (B,).
    """
    for b in range(idx.size):
        i = idx[b]
        for k in range(min(k_end[b], a.shape[0])):
            for m in range(a.shape[1]):
                out[k, m, b] = a[k, m, i]
