"""Kalman disturbance observer: momentum and external torque as the state, torque a random walk.

Per joint, with the measured momentum ``z`` and known torque ``u`` of
`observers.inputs`::

    x = [p, tau_ext]          p' = u + tau_ext + w_p,   tau_ext' = w_tau_ext,   z = p + v

discretised over ``dt`` (``u`` by the trapezoid of the last two samples, as in
`observers.momentum`)::

    x_k = F x_{k-1} + G ubar_k + w,  F = [[1, dt], [0, 1]],  G = [dt, 0]^T,
    Q = diag(q_p dt, q_tau_ext dt),  R = r_p

The joints are stacked as ``x = [p_0 .. p_{nj-1}, tau_0 .. tau_{nj-1}]`` (they
decouple, Q and R being diagonal). The filter starts at ``x_0 = [z_0, 0]`` with
the **steady-state** posterior covariance, so its gain is the stationary gain
from the first step; ``implementation="filterpy"`` runs filterpy's
`KalmanFilter` (the reference), ``"fast"`` (default) the same constant-gain
recursion in scalar code, tested equal to filterpy's to 1e-9.
`steady_state_gain` solves the Riccati equation; python-control's ``dlqe``
gives the same gain (``L = F K``), which the tests check.

**Limiting case.** With ``r_p -> 0`` the momentum is taken as exact and the
torque update becomes ``tau_k = (1 - K_tau dt) tau_{k-1} + K_tau dt ((z_k -
z_{k-1}) / dt - ubar_k)``: the discrete momentum observer with
``exp(-K_O dt) = 1 - K_tau dt`` (`equivalent_mob_gain`).

**Gaps.** After dropped samples the next good one is predicted over the whole
interval (``F`` and ``Q`` for that length); the fast path then takes one
Riccati step from the steady-state covariance for its gain and returns to the
steady state (filterpy propagates the covariance itself, so the two differ
slightly after a gap).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
import scipy.signal
from filterpy.kalman import KalmanFilter

from vsadyn.errors import ConfigError

from .base import ResidualObserver, per_joint

__all__ = ["KalmanDisturbanceObserver", "steady_state_gain", "IMPLEMENTATIONS"]

IMPLEMENTATIONS = ("fast", "filterpy")


def _matrices(nj: int, dt: float, q_p: np.ndarray, q_tau_ext: np.ndarray, r_p: np.ndarray):
    I, Z = np.eye(nj), np.zeros((nj, nj))
    F = np.block([[I, dt * I], [Z, I]])
    G = np.vstack([dt * I, Z])
    H = np.hstack([I, Z])
    Q = np.diag(np.concatenate([q_p * dt, q_tau_ext * dt]))
    R = np.diag(r_p)
    return F, G, H, Q, R


def steady_state_gain(F: np.ndarray, H: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stationary Kalman filter of ``x_k = F x_{k-1} + w``, ``z = H x + v``.

    Parameters
    ----------
    F : ndarray, shape (nx, nx)
        State transition.
    H : ndarray, shape (nz, nx)
        Measurement matrix.
    Q : ndarray, shape (nx, nx)
        Process noise covariance.
    R : ndarray, shape (nz, nz)
        Measurement noise covariance.

    Returns
    -------
    K : ndarray, shape (nx, nz)
        Update gain ``P^- H^T (H P^- H^T + R)^-1``.
    P_prior, P_post : ndarray, shape (nx, nx)
        Stationary prior and posterior covariances.
    """
    P = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
    P = 0.5 * (P + P.T)
    S = H @ P @ H.T + R
    K = np.linalg.solve(S.T, (P @ H.T).T).T
    IKH = np.eye(F.shape[0]) - K @ H
    P_post = IKH @ P @ IKH.T + K @ R @ K.T
    return K, P, 0.5 * (P_post + P_post.T)


class KalmanDisturbanceObserver(ResidualObserver):
    """Kalman filter on ``[momentum, external torque]`` per joint (see the module docstring).

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
    q_tau_ext : float or array_like, shape (nj,)
        Intensity of the external torque's process noise ``w_tau_ext`` (its random walk) [N^2 m^2 / s].
    q_p : float or array_like, shape (nj,)
        Intensity of the momentum model error [N^2 m^2 s] (may be 0).
    r_p : float or array_like, shape (nj,)
        Variance of the measured momentum [N^2 m^2 s^2] (positive).
    side, fs, friction, reported_stiffness, closed_form, payload
        As for `MomentumObserver`.
    implementation : {"fast", "filterpy"}
        Constant-gain scalar recursion or filterpy's `KalmanFilter`.

    Attributes
    ----------
    F, G, H, Q, R : ndarray
        The discrete model at the nominal step (see the module docstring).
    K : ndarray, shape (2 nj, nj)
        Stationary update gain.
    P_prior, P_post : ndarray, shape (2 nj, 2 nj)
        Stationary covariances.
    x : ndarray, shape (2 nj,)
        Current state estimate ``[p, tau_ext]``; NaN before the first sample.
    kf : filterpy.kalman.KalmanFilter or None
        The reference filter (``implementation="filterpy"``).
    """

    def __init__(self, model: Any, q_tau_ext: Any = 6.0e-3, q_p: Any = 0.0, r_p: Any = 1.0e-6,
                 side: str = "link", fs: float = 1000.0, friction: bool = True,
                 reported_stiffness: Any = None, closed_form: bool | None = None,
                 implementation: str = "fast", payload: str = "declared") -> None:
        if implementation not in IMPLEMENTATIONS:
            raise ConfigError(f"implementation: expected one of {IMPLEMENTATIONS}, got {implementation!r}")
        self.implementation = implementation
        self.kf = None
        self._ready = False
        super().__init__(model, side, fs, friction, reported_stiffness, closed_form, payload)
        nj = self.nj
        self.q_tau_ext = per_joint("q_tau_ext", q_tau_ext, nj)
        self.q_p = per_joint("q_p", q_p, nj, allow_zero=True)
        self.r_p = per_joint("r_p", r_p, nj)
        self.F, self.G, self.H, self.Q, self.R = _matrices(nj, self.dt, self.q_p, self.q_tau_ext, self.r_p)
        self.K, self.P_prior, self.P_post = steady_state_gain(self.F, self.H, self.Q, self.R)
        self._kp = [float(self.K[j, j]) for j in range(nj)]
        self._kt = [float(self.K[nj + j, j]) for j in range(nj)]
        self._ready = True
        self.reset()

    # ----------------------------------------------------------- analysis
    def equivalent_mob_gain(self) -> np.ndarray:
        """Gains ``K_O`` [rad/s] of the momentum observer this filter reduces to as ``r_p -> 0``.

        ``exp(-K_O dt) = 1 - K_tau dt`` with the stationary torque gain ``K_tau``
        (exact in the limit; an approximation otherwise).
        """
        kt = np.asarray(self._kt)
        return -np.log1p(-kt * self.dt) / self.dt

    def closed_loop(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, W)``: the stationary filter as ``x_k = A x_{k-1} + W [ubar_k; z_k]``."""
        IKH = np.eye(2 * self.nj) - self.K @ self.H
        return IKH @ self.F, np.hstack([IKH @ self.G, self.K])

    # ---------------------------------------------------------- streaming
    def reset(self) -> None:
        super().reset()
        self._x: Any = None
        if getattr(self, "_ready", False) and self.implementation == "filterpy":
            nj = self.nj
            kf = KalmanFilter(dim_x=2 * nj, dim_z=nj, dim_u=nj)
            kf.F, kf.B, kf.H = self.F.copy(), self.G.copy(), self.H.copy()
            kf.Q, kf.R, kf.P = self.Q.copy(), self.R.copy(), self.P_post.copy()
            self.kf = kf

    @property
    def x(self) -> np.ndarray:
        if self._x is None:
            return np.full(2 * self.nj, np.nan)
        if self.implementation == "filterpy":
            return self.kf.x.reshape(-1).copy()
        return np.asarray(self._x, dtype=np.float64).reshape(-1)

    def residual_now(self) -> np.ndarray:
        return self.x[self.nj:]

    def _init_state(self, z: Any, u: Any) -> None:
        nj = self.nj
        if self.implementation == "filterpy":
            self.kf.x = np.concatenate([np.asarray(z, dtype=np.float64), np.zeros(nj)]).reshape(-1, 1)
            self.kf.P = self.P_post.copy()
            self._x = True
        elif self.inputs.fast:
            self._x = (z[0], z[1], 0.0, 0.0)
        else:
            self._x = np.concatenate([np.asarray(z, dtype=np.float64), np.zeros(nj)])

    def _gap_model(self, dt: float):
        F, G, H, Q, R = _matrices(self.nj, dt, self.q_p, self.q_tau_ext, self.r_p)
        return F, G, Q

    def _advance(self, z: Any, u: Any, dt: float, nominal: bool) -> None:
        up = self._u_prev
        nj = self.nj
        if self.implementation == "filterpy":
            ubar = (0.5 * (np.asarray(u, dtype=np.float64) + np.asarray(up, dtype=np.float64))).reshape(-1, 1)
            if nominal:
                self.kf.predict(u=ubar)
            else:
                F, G, Q = self._gap_model(dt)
                self.kf.predict(u=ubar, B=G, F=F, Q=Q)
            self.kf.update(np.asarray(z, dtype=np.float64).reshape(-1, 1))
            return
        if not nominal:
            F, G, Q = self._gap_model(dt)
            Pm = F @ self.P_post @ F.T + Q
            S = self.H @ Pm @ self.H.T + self.R
            Kg = np.linalg.solve(S.T, (Pm @ self.H.T).T).T
            kp = [float(Kg[j, j]) for j in range(nj)]
            kt = [float(Kg[nj + j, j]) for j in range(nj)]
        else:
            kp, kt = self._kp, self._kt
        if self.inputs.fast:
            p0, p1, t0, t1 = self._x
            h = self.dt if nominal else dt
            pp0 = p0 + h * (0.5 * (u[0] + up[0]) + t0)
            pp1 = p1 + h * (0.5 * (u[1] + up[1]) + t1)
            e0, e1 = z[0] - pp0, z[1] - pp1
            self._x = (pp0 + kp[0] * e0, pp1 + kp[1] * e1, t0 + kt[0] * e0, t1 + kt[1] * e1)
            return
        h = self.dt if nominal else dt
        x = self._x
        pp = x[:nj] + h * (0.5 * (u + up) + x[nj:])
        e = z - pp
        self._x = np.concatenate([pp + np.asarray(kp) * e, x[nj:] + np.asarray(kt) * e])

    def _batch_uniform(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The stationary filter as one linear filter per joint (scipy ``lfilter``).

        With the posterior momentum error ``eps_k = z_k - p_k`` and the MOB's
        torque measurement ``m_k = (z_k - z_{k-1}) / dt - ubar_k``, the filter
        reads ``e_k = eps_{k-1} - dt tau_{k-1} + dt m_k``, ``eps_k = (1 - K_p) e_k``,
        ``tau_k = tau_{k-1} + K_tau e_k``, from the zero state (``p_0 = z_0``,
        ``tau_0 = 0``): a linear system driven by a torque-sized input, which
        keeps the batch form equal to the recursion to rounding.
        """
        if self.implementation == "filterpy":
            n = z.shape[0]
            return self._batch_loop(np.arange(n) * self.dt, z, u)
        dt = self.dt
        m = np.zeros_like(z)
        m[1:] = (z[1:] - z[:-1]) * self.fs - 0.5 * (u[1:] + u[:-1])
        out = np.empty_like(z)
        C = np.array([[0.0, 1.0]])
        for j in range(self.nj):
            kp, kt = self._kp[j], self._kt[j]
            A = np.array([[1.0 - kp, -(1.0 - kp) * dt], [kt, 1.0 - kt * dt]])
            b = np.array([[(1.0 - kp) * dt], [kt * dt]])
            # x_k = A x_{k-1} + b m_k, y_k = C x_k  ==  state s_k = x_{k-1}: y_k = C A s_k + C b m_k
            num, den = scipy.signal.ss2tf(A, b, C @ A, C @ b)
            out[:, j] = scipy.signal.lfilter(num[0], den, m[:, j])
        return out

    def step_fast(self, sample: Any) -> tuple[float, ...] | None:
        """`update` then the torque estimate as a tuple of floats; None before the first sample."""
        self.update(sample)
        if self._x is None:
            return None
        if self.inputs.fast and self.implementation == "fast":
            return self._x[2:]
        return tuple(self.residual_now().tolist())

    def __repr__(self) -> str:
        return (f"KalmanDisturbanceObserver(side={self.side!r}, q_tau_ext={self.q_tau_ext.tolist()}, "
                f"r_p={self.r_p.tolist()}, implementation={self.implementation!r})")
