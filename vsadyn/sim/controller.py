"""Gain-scheduled PID position control of the link through the series spring (config ``controller``).

At 1 kHz, for each joint, with the stiffness level's gains ``kp, ki, kd, kt``::

    theta_d = q_ref + g_nom(q_ref) / K_nom(level)          motor target (spring pre-deflected by gravity)
    tau_ff  = g_nom(q_ref) + (M_nom(q_ref) + B_nom) ddq_ref    (inertia part only if ``feedforward``)
    tau_m   = tau_ff + kp (theta_d - theta) + kd (dq_ref - dtheta)
              + ki * integral(q_ref - q) + kt (dq - dtheta)

``theta``, ``q``, ``dtheta``, ``dq`` are the *measured* (quantised, estimated)
signals. The last term feeds back the spring's deflection rate and damps the
link's oscillation on the spring; the integral acts on the link error and is
clipped to ``integral_limit`` (anti-windup); ``tau_m`` saturates at ``tau_max``.
The terms that depend only on the reference (``theta_d``, ``tau_ff``) are
computed for a whole run at once (`GainScheduledPID.plan`), the feedback one
step at a time, batched over runs: `pid_torque` is the law of one control
period (the closed-loop simulator reaches it through `GainScheduledPID.step`,
the impact simulator calls it with its own integrators) and `saturate` the
motor's limit, which the safety reactions' commands obey too.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .. import twolink
from ..errors import DimensionError
from ..recording import N_LEVELS

__all__ = ["GainScheduledPID", "pid_torque", "saturate"]


def saturate(tau: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
    """The motor torque within its limit: ``clip(tau, -tau_max, tau_max)`` per joint.

    Parameters
    ----------
    tau : ndarray, shape (2, B)
        Commanded motor torque [N m] (joint, run).
    tau_max : ndarray, shape (2,)
        The limit per joint [N m].

    Returns
    -------
    ndarray, shape (2, B)
    """
    lim = tau_max[:, None]
    return np.clip(tau, -lim, lim)


def pid_torque(
    gains: np.ndarray,
    theta_d: np.ndarray,
    tau_ff: np.ndarray,
    q_ref: np.ndarray,
    dq_ref: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    theta: np.ndarray,
    dtheta: np.ndarray,
    integral: np.ndarray,
    dt: float,
    integral_limit: float,
    tau_max: np.ndarray,
    advance: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The gain-scheduled PID law of one control period, batched over runs (see the module docstring).

    ::

        I     <- clip(I + (q_ref - q) dt, -integral_limit, integral_limit)
        tau_m =  saturate(tau_ff + kp (theta_d - theta) + ki I + kd (dq_ref - dtheta) + kt (dq - dtheta))

    Parameters
    ----------
    gains : ndarray, shape (2, B, 4)
        Each joint's and run's gains ``[kp, ki, kd, kt]`` at its current level
        (`GainScheduledPID.gains_at`) [N m/rad, N m/(rad s), N m s/rad, N m s/rad].
    theta_d, tau_ff : ndarray, shape (2, B)
        Motor target [rad] and feed-forward torque [N m] (`GainScheduledPID.plan`).
    q_ref, dq_ref : ndarray, shape (2, B)
        Link reference position [rad] and velocity [rad/s].
    q, dq, theta, dtheta : ndarray, shape (2, B)
        The measured link angle [rad], its velocity estimate [rad/s], the
        motor angle (link-referred) [rad] and its velocity estimate [rad/s].
    integral : ndarray, shape (2, B)
        The integral of the link error up to the last period [rad s]; not modified.
    dt : float
        Control period [s].
    integral_limit : float
        Anti-windup bound of the integral [rad s].
    tau_max : ndarray, shape (2,)
        Motor torque limit per joint [N m].
    advance : ndarray of bool, shape (B,), optional
        The runs whose integral advances this period (the others keep theirs,
        e.g. while a safety reaction holds the motor); all when not given.

    Returns
    -------
    tau_m : ndarray, shape (2, B)
        Motor torque [N m].
    integral : ndarray, shape (2, B)
        The advanced integral [rad s] (a new array).
    """
    if gains.shape != np.shape(theta) + (4,):
        raise DimensionError(f"gains: expected shape {np.shape(theta) + (4,)} (joint, run, [kp, ki, kd, kt]), "
                             f"got {gains.shape}")
    new = np.clip(integral + (q_ref - q) * dt, -integral_limit, integral_limit)
    if advance is not None:
        new = np.where(advance, new, integral)
    tau = (
        tau_ff
        + gains[..., 0] * (theta_d - theta)
        + gains[..., 1] * new
        + gains[..., 2] * (dq_ref - dtheta)
        + gains[..., 3] * (dq - dtheta)
    )
    return saturate(tau, tau_max), new


class GainScheduledPID:
    """The controller, batched over runs.

    Parameters
    ----------
    nominal : ArmModel
        The model the controller knows (the nominal CAD model by default).
    config : mapping
        Section ``controller`` of the configuration.
    fs : float
        Control rate [Hz].
    """

    def __init__(self, nominal, config: Mapping[str, Any], fs: float) -> None:
        self.params = twolink.TwoLinkParams.from_model(nominal)
        self.B = np.asarray(nominal.rotor_inertia, dtype=np.float64)
        self.K_table = np.asarray(nominal.stiffness_table, dtype=np.float64)
        gains = []
        for k in ("kp", "ki", "kd", "kt"):
            g = np.asarray(config[k], dtype=np.float64)
            if g.shape != (2, N_LEVELS):
                raise DimensionError(f"controller.{k}: expected shape (2, {N_LEVELS}), got {g.shape}")
            gains.append(g)
        #: gains per joint and level, shape (2, 4 levels, 4 gains [kp, ki, kd, kt])
        self.gains = np.stack(gains, -1)
        self.feedforward = bool(config["feedforward"])
        self.integral_limit = float(config["integral_limit"])
        self.tau_max = np.asarray(config["tau_max"], dtype=np.float64)
        self.fs = float(fs)
        self.dt = 1.0 / self.fs

    def plan(self, q_ref: np.ndarray, ddq_ref: np.ndarray, levels: np.ndarray,
             params: twolink.TwoLinkParams | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Motor target ``theta_d`` and feed-forward torque for a whole run.

        Parameters
        ----------
        q_ref, ddq_ref : ndarray, shape (N, 2)
            Reference position [rad] and acceleration [rad/s^2].
        levels : ndarray, shape (N, 2)
            Commanded stiffness level (1..4).
        params : vsadyn.twolink.TwoLinkParams, optional
            The link model of ``g_nom`` and ``M_nom`` (default: the controller's
            nominal model; e.g. that model with the payload the robot declares).

        Returns
        -------
        theta_d, tau_ff : ndarray, shape (N, 2)
        """
        params = self.params if params is None else params
        g = twolink.gravity(params, q_ref)
        K = self.K_table[np.arange(2)[None, :], levels.astype(np.int64) - 1]
        theta_d = q_ref + g / K
        tau_ff = g.copy()
        if self.feedforward:
            M = twolink.mass_matrix(params, q_ref)
            tau_ff += np.einsum("nij,nj->ni", M, ddq_ref) + self.B * ddq_ref
        return theta_d, tau_ff

    def gains_at(self, level_idx: np.ndarray) -> np.ndarray:
        """The gains of each joint and run at its level, shape (2, B, 4) ``[kp, ki, kd, kt]``.

        ``level_idx`` (int, shape (2, B)) is the level minus one (0..3).
        """
        return self.gains[np.arange(2)[:, None], level_idx]

    def reset(self, n_runs: int) -> None:
        """Zero the integrators of ``n_runs`` runs."""
        self.integral = np.zeros((2, n_runs))

    def step(
        self,
        theta_d: np.ndarray,
        tau_ff: np.ndarray,
        q_ref: np.ndarray,
        dq_ref: np.ndarray,
        level_idx: np.ndarray,
        q: np.ndarray,
        dq: np.ndarray,
        theta: np.ndarray,
        dtheta: np.ndarray,
    ) -> np.ndarray:
        """Motor torque [N m] for one control period (`pid_torque` on this controller's integrators).

        All arrays have shape (2, B) (joint, run); ``level_idx`` is the level minus
        one (0..3). Advances ``integral`` (call `reset` first).
        """
        tau, self.integral = pid_torque(self.gains_at(level_idx), theta_d, tau_ff, q_ref, dq_ref, q, dq, theta,
                                        dtheta, self.integral, self.dt, self.integral_limit, self.tau_max)
        return tau
