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
alone (what `PlantDynamics.derivative` evaluates, e.g. in the impact simulator
of the safety loop, `vsadyn.sim.impact`).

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
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["N_EFFECT", "N_LINK", "N_PLANT", "RECORDING_ATOL", "RECORDING_RTOL", "closed_loop", "open_loop", "plant_rhs"]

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
def _friction(v, fc, fs, fv, ivs, ivsm):
    """`vsadyn.friction_law` of one interface: ``(fc + fs exp(-(v/vs)^2)) tanh(v/vsm) + fv v``."""
    r = v * ivs
    return (fc + fs * np.exp(-(r * r))) * np.tanh(v * ivsm) + fv * v


@njit(cache=True)
def _rhs(x, lc, pp, fe, u, K0, K1, F, s, on2, te0, te1, flags, out, row):
    """dx/dt of one run's state ``x`` (8: q, theta, dq, dtheta per joint) into ``out[row]`` (8).

    ``lc`` link constants, ``pp`` plant constants, ``fe`` plant effects, ``u`` the inputs held over the
    period; ``K0, K1`` the springs' stiffness, ``F, s, on2`` the contact force, its distance and link,
    ``te0, te1`` a further torque on the links. ``flags``: friction, band, hardening, hysteresis, ripple,
    cable, external torque, hold link 1, link 2, motor 1, motor 2 (`PlantDynamics.derivative`).
    """
    q0, q1, th0, th1, d1, d2, w0, w1 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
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
        tj0 = tj0 + fe[_HYST] * np.tanh((w0 - d1) / fe[_HRATE])
        tj1 = tj1 + fe[_HYST + 1] * np.tanh((w1 - d2) / fe[_HRATE + 1])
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
    out[row, 0] = d1
    out[row, 1] = d2
    out[row, 2] = w0
    out[row, 3] = w1
    h0, h1 = flags[7], flags[8]
    if not (h0 or h1):
        det = m11 * I2 - m12 * m12
        out[row, 4] = (I2 * rhs1 - m12 * rhs2) / det
        out[row, 5] = (m11 * rhs2 - m12 * rhs1) / det
    elif h0 and h1:
        out[row, 4] = 0.0
        out[row, 5] = 0.0
    elif h0:
        out[row, 4] = 0.0
        out[row, 5] = rhs2 / I2
    else:
        out[row, 4] = rhs1 / m11
        out[row, 5] = 0.0
    out[row, 6] = 0.0 if flags[9] else dm0 * pp[_BINV]
    out[row, 7] = 0.0 if flags[10] else dm1 * pp[_BINV + 1]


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
    xb = np.empty(8)
    ob = np.empty((1, 8))
    for b in range(B):
        for i in range(8):
            xb[i] = x[i, b]
        _rhs(xb, lc[b], pp[b], fe[b], held[b], K[0, b], K[1, b], F[b], s[b], on2[b], te[0, b], te[1, b], flags,
             ob, 0)
        for i in range(8):
            out[i, b] = ob[0, i]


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
    for b in range(b_lo, b_hi):
        for i in range(8):
            x[i] = x0[i, b]
        iseg = 0
        for i in range(N_LINK):
            lc[i] = lc_seg[b, 0, i]
        ppb = pp[b]
        feb = fe[b]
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
            # the gain-scheduled PID (`pid_torque`)
            g0 = gains[0, lvi[k, 0, b]]
            g1 = gains[1, lvi[k, 1, b]]
            I0 = min(max(I0 + (qr[k, 0, b] - qm0) * dt, -ilim), ilim)
            I1 = min(max(I1 + (qr[k, 1, b] - qm1) * dt, -ilim), ilim)
            ta0 = (tff[k, 0, b] + g0[0] * (thd[k, 0, b] - tm0) + g0[1] * I0 + g0[2] * (dqr[k, 0, b] - vt0)
                   + g0[3] * (vq0 - vt0))
            ta1 = (tff[k, 1, b] + g1[0] * (thd[k, 1, b] - tm1) + g1[1] * I1 + g1[2] * (dqr[k, 1, b] - vt1)
                   + g1[3] * (vq1 - vt1))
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
                    _rhs(xs, lc, ppb, feb, u, Kc0, Kc1, Fc, sk, lk, 0.0, 0.0, flags, kk, st)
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
    for b in range(B):
        for j in range(8):
            x[j] = x0[j, b]
            X[0, j, b] = x[j]
        ub = held[b]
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
                _rhs(xs, lc[b], pp[b], fe[b], ub, K[0, b], K[1, b], 0.0, 0.0, 0.0, te[0, b], te[1, b], flags, kk, st)
            for j in range(8):
                x[j] = x[j] + sixth * (kk[0, j] + 2.0 * (kk[1, j] + kk[2, j]) + kk[3, j])
            if (k + 1) % out_every == 0:
                for j in range(8):
                    X[(k + 1) // out_every, j, b] = x[j]
