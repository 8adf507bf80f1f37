"""Closed-form dynamics of the planar two-link arm, vectorised over a batch.

The simulator integrates many runs at once and cannot afford a Pinocchio call
per step, so the link dynamics are written out here in closed form. The
parameters come from an `ArmModel`'s Pinocchio model (`TwoLinkParams.from_model`),
and a test checks the result equals Pinocchio's ``crba``, ``computeCoriolisMatrix``,
``computeGeneralizedGravity`` and ``rnea`` to 1e-10.

Per link ``i`` (joint frame, rotating with ``q_i`` about z) the parameters are the
mass ``m_i``, the first moment ``h_i = m_i c_i`` (x, y) and the inertia ``I_i``
about the joint axis. Joint 2 sits at ``a = (a_x, a_y)`` in link 1's frame. With
``P(q2) = alpha cos q2 + beta sin q2``, ``alpha = a . h_2``, ``beta = a_y h_2x - a_x h_2y``::

    M11 = I1 + I2 + m2 |a|^2 + 2 P     M12 = I2 + P     M22 = I2
    C   = [[h dq2, h (dq1 + dq2)], [-h dq1, 0]],   h = dP/dq2   (Christoffel form)
    g   = gradient of  V = -g0 . (R(q1) u1 + R(q1 + q2) h2),   u1 = h1 + m2 a

Arrays are batched on the leading axes: ``q`` has shape (..., 2).

The module also holds the geometry of the paper's arm that the simulator's
motion generator and the excitation design share: the constrained joint space
(`theta2_range`, `satisfies_constraints`) and the end-effector position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, DimensionError

__all__ = ["TwoLinkParams", "planar_parameters", "mass_matrix", "coriolis_matrix", "gravity", "nle", "rnea",
           "forward_dynamics", "potential_energy", "kinetic_energy", "theta2_range", "satisfies_constraints",
           "end_effector"]


@dataclass(frozen=True)
class TwoLinkParams:
    """Parameters of the closed-form planar two-link model.

    Attributes
    ----------
    m : ndarray, shape (2,)
        Link masses [kg].
    h : ndarray, shape (2, 2)
        First moments ``m_i c_i`` in each link's joint frame (x, y) [kg m].
    I : ndarray, shape (2,)
        Inertia about each joint axis (z), at the joint frame [kg m^2].
    a : ndarray, shape (2,)
        Position of joint 2 in link 1's frame (x, y) [m].
    g0 : ndarray, shape (2,)
        Gravity vector in the plane (x, y) [m/s^2].
    l2 : float
        Length of link 2, joint 2 to the end-effector frame [m].
    """

    m: np.ndarray
    h: np.ndarray
    I: np.ndarray
    a: np.ndarray
    g0: np.ndarray

    l2: float = 0.25

    @property
    def link_lengths(self) -> tuple[float, float]:
        """(l1, l2): link 1 from joint 1 to joint 2, link 2 from joint 2 to the end-effector frame [m]."""
        return float(np.hypot(*self.a)), float(self.l2)

    @classmethod
    def from_model(cls, model) -> "TwoLinkParams":
        """Parameters of an `ArmModel` (or a ``pinocchio.Model``) of a planar two-link arm.

        The simulator's kinematics (contact points, the table) read the link
        angles in the base frame, so this also requires joint placements that do
        not rotate the frame and joint 1 at the base origin. `planar_parameters`
        is the looser form for dynamics alone.

        Raises `ConfigError` if the model is not two revolute joints about z with
        such placements.
        """
        pm = getattr(model, "pin_model", model)
        p = planar_parameters(pm)
        for jid in (1, 2):
            pl = pm.jointPlacements[jid]
            if not np.allclose(pl.rotation, np.eye(3), atol=1e-12):
                raise ConfigError(f"two-link model: joint {jid} placement must not rotate the frame")
        if not np.allclose(pm.jointPlacements[1].translation, 0.0, atol=1e-12):
            raise ConfigError("two-link model: joint 1 must sit at the base origin")
        return p

    # derived constants
    @property
    def alpha(self) -> float:
        return float(self.a @ self.h[1])

    @property
    def beta(self) -> float:
        return float(self.a[1] * self.h[1, 0] - self.a[0] * self.h[1, 1])

    @property
    def u1(self) -> np.ndarray:
        return self.h[0] + self.m[1] * self.a


_AXIS_TOL = 1e-12


def _rot_z_angle(R: np.ndarray) -> float | None:
    """The angle of a rotation about z, or None if ``R`` is not one."""
    if (abs(R[2, 2] - 1.0) > _AXIS_TOL or np.any(np.abs(R[:2, 2]) > _AXIS_TOL)
            or np.any(np.abs(R[2, :2]) > _AXIS_TOL)):
        return None
    return math.atan2(R[1, 0], R[0, 0])


def planar_parameters(model) -> TwoLinkParams:
    """The closed-form parameters of any Pinocchio model of two revolute joints about parallel z axes.

    Joint placements may rotate about z and joint 1 may sit anywhere: the
    rotations are folded into the parameters, so that with the model's own
    joint angles ``q`` the closed-form functions of this module give the
    model's dynamics. ``h[1]`` is link 2's first moment in link 1's axes at
    ``q2 = 0`` and ``g0`` is gravity in joint 1's axes at ``q1 = 0``.

    Raises `ConfigError`, naming what differs, for any other model.
    """
    pm = getattr(model, "pin_model", model)
    if pm.nv != 2 or pm.nq != 2 or pm.njoints != 3:
        raise ConfigError(f"two-link model: expected nq = nv = 2 and two joints, got nq={pm.nq}, nv={pm.nv}, "
                          f"{pm.njoints - 1} joints")
    for jid in (1, 2):
        sname = pm.joints[jid].shortname()
        if sname != "JointModelRZ":
            raise ConfigError(f"two-link model: joint {jid} must be revolute about z, got {sname}")
    if pm.parents[1] != 0 or pm.parents[2] != 1:
        raise ConfigError("two-link model: expected joint 1 on the base and joint 2 a child of joint 1")
    phi = []
    for jid in (1, 2):
        ang = _rot_z_angle(np.asarray(pm.jointPlacements[jid].rotation))
        if ang is None:
            raise ConfigError(f"two-link model: joint {jid} placement may rotate only about z "
                              f"(the joint axes must stay parallel)")
        phi.append(ang)
    m = np.empty(2)
    h = np.empty((2, 2))
    inertia = np.empty(2)
    for j in range(2):
        d = pm.inertias[j + 1].toDynamicParameters()
        m[j] = d[0]
        h[j] = d[1:3]
        inertia[j] = d[9]
    c, s = math.cos(phi[1]), math.sin(phi[1])
    h[1] = [c * h[1, 0] - s * h[1, 1], s * h[1, 0] + c * h[1, 1]]  # link 2's moment in link-1 axes, q2 = 0
    a = np.asarray(pm.jointPlacements[2].translation[:2], dtype=np.float64).copy()
    g3 = np.asarray(pm.gravity.linear, dtype=np.float64)
    c0, s0 = math.cos(phi[0]), math.sin(phi[0])
    g0 = np.array([c0 * g3[0] + s0 * g3[1], -s0 * g3[0] + c0 * g3[1]])  # gravity in joint-1 axes, q1 = 0
    l2 = 0.25
    for f in pm.frames:
        if f.parentJoint == 2 and f.name in ("ee", "ee_fixed", "tool0", "end_effector"):
            l2 = float(np.hypot(*f.placement.translation[:2]))
            break
    return TwoLinkParams(m=m, h=h, I=inertia, a=a, g0=g0, l2=l2)


def _check_q(name: str, q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (2,):
        raise DimensionError(f"{name}: expected shape (..., 2), got {q.shape}")
    return q


def mass_matrix(p: TwoLinkParams, q: np.ndarray) -> np.ndarray:
    """Joint-space inertia M(q), shape (..., 2, 2) [kg m^2] (link side only)."""
    q = _check_q("q", q)
    c2, s2 = np.cos(q[..., 1]), np.sin(q[..., 1])
    P = p.alpha * c2 + p.beta * s2
    m11 = p.I[0] + p.I[1] + p.m[1] * float(p.a @ p.a) + 2.0 * P
    m12 = p.I[1] + P
    m22 = np.full_like(m11, p.I[1])
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2)


def coriolis_matrix(p: TwoLinkParams, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Coriolis matrix C(q, q'), shape (..., 2, 2), with M' - 2C skew-symmetric."""
    q, dq = _check_q("q", q), _check_q("dq", dq)
    c2, s2 = np.cos(q[..., 1]), np.sin(q[..., 1])
    hh = -p.alpha * s2 + p.beta * c2
    d1, d2 = dq[..., 0], dq[..., 1]
    z = np.zeros_like(hh)
    return np.stack([np.stack([hh * d2, hh * (d1 + d2)], -1), np.stack([-hh * d1, z], -1)], -2)


def gravity(p: TwoLinkParams, q: np.ndarray) -> np.ndarray:
    """Gravity torque g(q), shape (..., 2) [N m]."""
    q = _check_q("q", q)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    u1, h2 = p.u1, p.h[1]
    # d/dphi of R(phi) u = R(phi) [-u_y, u_x]
    def dR(phi, u):
        c, s = np.cos(phi), np.sin(phi)
        return np.stack([c * -u[1] - s * u[0], s * -u[1] + c * u[0]], -1)

    t2 = -(dR(q12, h2) @ p.g0)
    t1 = -(dR(q1, u1) @ p.g0) + t2
    return np.stack([t1, t2], -1)


def potential_energy(p: TwoLinkParams, q: np.ndarray) -> np.ndarray:
    """Gravitational potential energy V(q), shape (...) [J], zero with every centre of mass at the origin."""
    q = _check_q("q", q)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]

    def R(phi, u):
        c, s = np.cos(phi), np.sin(phi)
        return np.stack([c * u[0] - s * u[1], s * u[0] + c * u[1]], -1)

    return -(R(q1, p.u1) @ p.g0) - (R(q12, p.h[1]) @ p.g0)


def kinetic_energy(p: TwoLinkParams, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Link kinetic energy 0.5 dq' M dq, shape (...) [J]."""
    M = mass_matrix(p, q)
    dq = _check_q("dq", dq)
    return 0.5 * np.einsum("...i,...ij,...j->...", dq, M, dq)


def nle(p: TwoLinkParams, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Non-linear effects C(q, q') q' + g(q), shape (..., 2) [N m]."""
    q, dq = _check_q("q", q), _check_q("dq", dq)
    s2, c2 = np.sin(q[..., 1]), np.cos(q[..., 1])
    hh = -p.alpha * s2 + p.beta * c2
    d1, d2 = dq[..., 0], dq[..., 1]
    cor = np.stack([hh * (2.0 * d1 * d2 + d2 * d2), -hh * d1 * d1], -1)
    return cor + gravity(p, q)


def rnea(p: TwoLinkParams, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """Inverse dynamics M(q) q'' + C(q, q') q' + g(q), shape (..., 2) [N m] (no friction)."""
    ddq = _check_q("ddq", ddq)
    M = mass_matrix(p, q)
    return np.einsum("...ij,...j->...i", M, ddq) + nle(p, q, dq)


def forward_dynamics(p: TwoLinkParams, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Link acceleration q'' = M(q)^-1 (tau - C q' - g), shape (..., 2) [rad/s^2]."""
    M = mass_matrix(p, q)
    rhs = _check_q("tau", tau) - nle(p, q, dq)
    det = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] ** 2
    a1 = (M[..., 1, 1] * rhs[..., 0] - M[..., 0, 1] * rhs[..., 1]) / det
    a2 = (M[..., 0, 0] * rhs[..., 1] - M[..., 0, 1] * rhs[..., 0]) / det
    return np.stack([a1, a2], -1)


# ------------------------------------------- the paper's constrained joint space
def theta2_range(theta1: np.ndarray, l1: float, l2: float, theta_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Allowed absolute angle of link 2 for link-1 angle ``theta1`` (the paper's equation).

    Parameters
    ----------
    theta1 : array_like
        Link 1 angle from +x [rad].
    l1, l2 : float
        Link lengths [m], ``l2 < l1`` as the equation assumes.
    theta_m : float
        Safety margin [rad].

    Returns
    -------
    lo, hi : ndarray, shape of ``theta1``
        Bounds of ``theta_2 = q1 + q2`` [rad]; NaN where ``theta1`` is outside
        ``[theta_m, pi - theta_m]``.
    """
    if not (0 < l2 < l1):
        raise ConfigError(f"joint-space constraint: expected 0 < l2 < l1, got l1={l1}, l2={l2}")
    th1 = np.asarray(theta1, dtype=np.float64)
    s = np.arcsin(l2 / l1)
    pi = np.pi
    lo = np.full(th1.shape, np.nan)
    hi = np.full(th1.shape, np.nan)
    c1 = (th1 >= theta_m) & (th1 <= s)
    c2 = (th1 >= pi - s) & (th1 <= pi - theta_m)
    c3 = (th1 > s) & (th1 < pi - s)
    with np.errstate(invalid="ignore"):
        lo = np.where(c1, np.arcsin(np.clip(l1 * np.sin(th1) / l2, -1, 1)) + theta_m, lo)
        hi = np.where(c1, pi + th1 - theta_m, hi)
        lo = np.where(c2, theta_m - (pi - th1), lo)
        hi = np.where(c2, pi + np.arcsin(np.clip(l1 * np.sin(pi - th1) / l2, -1, 1)), hi)
        lo = np.where(c3, theta_m - (pi - th1), lo)
        hi = np.where(c3, pi + th1 - theta_m, hi)
    return lo, hi


def satisfies_constraints(q: np.ndarray, l1: float, l2: float, theta_m: float) -> np.ndarray:
    """Whether link angles ``q`` (shape (..., 2), our convention) lie in the paper's constrained space."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (2,):
        raise DimensionError(f"q: expected shape (..., 2), got {q.shape}")
    lo, hi = theta2_range(q[..., 0], l1, l2, theta_m)
    th2 = q[..., 0] + q[..., 1]
    with np.errstate(invalid="ignore"):
        return np.isfinite(lo) & (th2 >= lo) & (th2 <= hi)


def end_effector(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """End-effector position (x, y) [m], shape (..., 2)."""
    q = np.asarray(q, dtype=np.float64)
    th2 = q[..., 0] + q[..., 1]
    return np.stack([l1 * np.cos(q[..., 0]) + l2 * np.cos(th2), l1 * np.sin(q[..., 0]) + l2 * np.sin(th2)], -1)
