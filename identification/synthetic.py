"""Exact, noise-free recordings of a model along an analytic trajectory (for tests and checks).

Independent of the simulator: the link torque is the model's inverse dynamics
along the trajectory, the motor angle follows from the spring, and the motor
torque from the motor-side equation::

    tau_J = M(q) q'' + C(q, q') q' + g(q) + tau_f,link(q')
    theta = q + tau_J / K_level
    tau_m = B theta'' + tau_J + tau_f,motor(theta')

``theta'`` and ``theta''`` use central differences of ``tau_J`` on the
analytic trajectory with a small step (``h`` = 1e-4 s), far finer than the
sampling.
"""

from __future__ import annotations

import numpy as np

from vsadyn.model import ArmModel
from vsadyn.recording import Recording

__all__ = ["link_torque", "noise_free_recording"]


def link_torque(model: ArmModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """``M q'' + C q' + g + tau_f,link(q')`` along a trajectory, shape (N, nj) [N m]."""
    tau = model.inverse_dynamics(q, dq, ddq)
    return tau + model.link_friction.torque(dq)


def noise_free_recording(
    model: ArmModel,
    traj,
    level: int = 4,
    fs: float = 1000.0,
    nominal: ArmModel | None = None,
    duration: float | None = None,
    h: float = 1e-4,
    name: str = "noise_free",
) -> Recording:
    """An exact recording of ``model`` following ``traj`` at stiffness ``level``.

    Parameters
    ----------
    model : ArmModel
        The plant that produces the data.
    traj : object with ``evaluate(t) -> (q, dq, ddq)``
        E.g. an `identification.excitation.FourierTrajectory`.
    level : int
        Stiffness level of both joints.
    fs : float
        Sampling rate [Hz].
    nominal : ArmModel, optional
        Model whose stiffness defines the reported ``tau_J = K_nominal (theta - q)``
        (``model`` itself if omitted, i.e. a perfect torque sensor).
    duration : float, optional
        Length [s] (``traj.duration`` if omitted).
    h : float
        Step of the central differences for ``theta'`` and ``theta''`` [s].
    """
    T = traj.duration if duration is None else duration
    t = np.arange(int(round(T * fs))) / fs
    nj = model.n_joints
    lv = np.full((t.size, nj), level, dtype=np.int8)
    K = model.stiffness(lv[0])
    Knom = (model if nominal is None else nominal).stiffness(lv[0])

    def theta_at(tt):
        q, dq, ddq = traj.evaluate(tt)
        return q, dq, ddq, link_torque(model, q, dq, ddq)

    q, dq, ddq, tau = theta_at(t)
    _, _, _, tau_p = theta_at(t + h)
    _, _, _, tau_m1 = theta_at(t - h)
    dtau = (tau_p - tau_m1) / (2 * h)
    ddtau = (tau_p - 2 * tau + tau_m1) / h**2
    theta = q + tau / K
    dtheta = dq + dtau / K
    ddtheta = ddq + ddtau / K
    tau_m = model.rotor_inertia * ddtheta + tau + model.motor_friction.torque(dtheta)
    return Recording(
        t=t, q=q, dq=dq, theta=theta, dtheta=dtheta, tau_J=Knom * (theta - q), tau_m=tau_m,
        q_ref=q, dq_ref=dq, ddq_ref=ddq, stiffness_level=lv, label=np.zeros(t.size, dtype=np.int8),
        meta={"name": name, "split": "synthetic", "level": int(level), "noise": False}, fs=fs,
    )
