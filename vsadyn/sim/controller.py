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
step at a time (`GainScheduledPID.step`), batched over runs.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .. import twolink
from ..errors import DimensionError
from ..recording import N_LEVELS

__all__ = ["GainScheduledPID"]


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

    def plan(self, q_ref: np.ndarray, ddq_ref: np.ndarray, levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Motor target ``theta_d`` and feed-forward torque for a whole run.

        Parameters
        ----------
        q_ref, ddq_ref : ndarray, shape (N, 2)
            Reference position [rad] and acceleration [rad/s^2].
        levels : ndarray, shape (N, 2)
            Commanded stiffness level (1..4).

        Returns
        -------
        theta_d, tau_ff : ndarray, shape (N, 2)
        """
        g = twolink.gravity(self.params, q_ref)
        K = self.K_table[np.arange(2)[None, :], levels.astype(np.int64) - 1]
        theta_d = q_ref + g / K
        tau_ff = g.copy()
        if self.feedforward:
            M = twolink.mass_matrix(self.params, q_ref)
            tau_ff += np.einsum("nij,nj->ni", M, ddq_ref) + self.B * ddq_ref
        return theta_d, tau_ff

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
        """Motor torque [N m] for one control period; all arrays have shape (2, B) (joint, run).

        ``level_idx`` is the level minus one (0..3).
        """
        g = self.gains[np.arange(2)[:, None], level_idx]  # (2, B, 4)
        self.integral = np.clip(self.integral + (q_ref - q) * self.dt, -self.integral_limit, self.integral_limit)
        tau = (
            tau_ff
            + g[..., 0] * (theta_d - theta)
            + g[..., 1] * self.integral
            + g[..., 2] * (dq_ref - dtheta)
            + g[..., 3] * (dq - dtheta)
        )
        lim = self.tau_max[:, None]
        return np.clip(tau, -lim, lim)
