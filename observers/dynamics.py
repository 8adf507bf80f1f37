"""The link dynamics an observer needs: momentum and the "beta" terms, batched and per sample.

A generalized momentum observer only needs, at every sample, the link momentum
and the torque that changes it when no external torque acts::

    p = M(q) q'                                  [N m s]
    p' = tau + C(q, q')^T q' - g(q) - tau_f + tau_ext

(the identity ``M' = C + C^T`` turns ``M q'' + C q' + g`` into this form).
``C(q, q')^T q'`` equals ``dT/dq`` (T the kinetic energy) and ``g = dV/dq``.

Two implementations give the same numbers:

- `PlanarTwoLinkDynamics`: a closed form for two revolute joints about parallel
  z axes (the DVSA arm, and any planar 2R arm loaded into Pinocchio), built
  from the model's inertial parameters; vectorised over samples and a scalar
  path for streaming (a few microseconds per sample).
- `PinocchioDynamics`: any Pinocchio model with ``nq == nv`` (CRBA, the Coriolis
  matrix and the gravity vector per sample).

`link_dynamics(model)` picks the closed form when the model allows it. Models
are `vsadyn.ArmModel` objects; `as_arm_model` wraps a plain ``pinocchio.Model``
(rigid joints: no stiffness table, zero friction and rotor inertia).
"""

from __future__ import annotations

import abc

import math
from typing import Any

import numpy as np
import pinocchio as pin

from vsadyn.errors import ConfigError, DimensionError
from vsadyn.model import ArmModel
from vsadyn.twolink import planar_parameters

__all__ = [
    "as_arm_model",
    "link_dynamics",
    "LinkDynamics",
    "PlanarTwoLinkDynamics",
    "PinocchioDynamics",
]

def as_arm_model(model: Any) -> ArmModel:
    """Return ``model`` as an `ArmModel`.

    Parameters
    ----------
    model : ArmModel or pinocchio.Model
        A plain Pinocchio model is wrapped as a rigid-joint robot by
        `vsadyn.ArmModel.from_pinocchio` (no stiffness table, zero friction and
        rotor inertia: the reported joint torque is used as it is).
    """
    return ArmModel.from_pinocchio(model)


class LinkDynamics(abc.ABC):
    """Interface: momentum and beta terms of a link model (see the module docstring).

    Attributes
    ----------
    nj : int
        Number of joints.
    closed_form : bool
        True for the planar two-link closed form.
    """

    nj: int
    closed_form: bool = False

    @abc.abstractmethod
    def momentum_batch(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p, beta)`` for all samples, both of shape (N, nj).

        Parameters
        ----------
        q : ndarray, shape (N, nj)
            Link angles [rad].
        dq : ndarray, shape (N, nj)
            Link velocities [rad/s].

        Returns
        -------
        p : ndarray, shape (N, nj)
            Momentum ``M(q) q'`` [N m s].
        beta : ndarray, shape (N, nj)
            ``C(q, q')^T q' - g(q)`` [N m].
        """
        ...

    @abc.abstractmethod
    def momentum_step(self, q: Any, dq: Any) -> tuple[Any, Any]:
        """``(p, beta)`` at one sample (sequences of nj floats, or arrays)."""
        ...

    @abc.abstractmethod
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), shape (nj, nj) [kg m^2]."""
        ...


class PinocchioDynamics(LinkDynamics):
    """Momentum and beta terms of any Pinocchio model with ``nq == nv`` (revolute/prismatic chains).

    Each sample costs three Pinocchio calls (CRBA, Coriolis matrix, gravity).

    Parameters
    ----------
    pin_model : pinocchio.Model
        The robot's model (its ``gravity`` as the robot's).
    """

    closed_form = False

    def __init__(self, pin_model: Any) -> None:
        if pin_model.nq != pin_model.nv:
            raise DimensionError(
                f"model: expected nq == nv (revolute or prismatic joints), got nq={pin_model.nq}, nv={pin_model.nv}"
            )
        self.model = pin_model
        self.data = pin_model.createData()
        self.nj = int(pin_model.nv)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        M = pin.crba(self.model, self.data, np.asarray(q, dtype=np.float64))
        return np.triu(M) + np.triu(M, 1).T

    def momentum_step(self, q: Any, dq: Any) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(q, dtype=np.float64)
        dq = np.asarray(dq, dtype=np.float64)
        M = self.mass_matrix(q)
        C = pin.computeCoriolisMatrix(self.model, self.data, q, dq)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return M @ dq, C.T @ dq - g

    def momentum_batch(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = q.shape[0]
        p = np.empty((n, self.nj))
        beta = np.empty((n, self.nj))
        for k in range(n):
            p[k], beta[k] = self.momentum_step(q[k], dq[k])
        return p, beta


class PlanarTwoLinkDynamics(LinkDynamics):
    """Closed-form dynamics of two revolute joints about parallel z axes.

    With link 2's origin at ``L`` in link 1's frame, first moments ``h_i = m_i c_i``
    and inertias ``J_i`` about the joint axes (Pinocchio's dynamic parameters,
    only the in-plane parts matter)::

        f(q2)  = a cos q2 + b sin q2,  a = L . h2,  b = L x h2 (z component, sign as below)
        M      = [[J1 + m2 |L|^2 + J2 + 2 f, J2 + f], [J2 + f, J2]]
        C^T q' = [0, f'(q2) q1' (q1' + q2')]          (= dT/dq)
        g      = [G(q1; w1) + G(q1 + q2; h2), G(q1 + q2; h2)],  w1 = h1 + m2 L,
        G(th; w) = alpha sin th + beta cos th  (gravity in the base joint's frame)

    Use `PlanarTwoLinkDynamics.from_model`, which returns None when the model is
    not such an arm. Tested equal to Pinocchio to 1e-10.

    Parameters
    ----------
    J1, J2 : float
        Inertias of the links about their joint axes [kg m^2].
    m2L2 : float
        ``m2 |L|^2`` [kg m^2].
    a, b : float
        The coefficients of ``f(q2)`` [kg m^2].
    alpha1, beta1 : float
        Gravity coefficients of ``w1`` [N m].
    alpha2, beta2 : float
        Gravity coefficients of ``h2`` [N m].
    """

    closed_form = True
    nj = 2

    def __init__(self, J1: float, J2: float, m2L2: float, a: float, b: float,
                 alpha1: float, beta1: float, alpha2: float, beta2: float) -> None:
        self.J1, self.J2, self.m2L2, self.a, self.b = float(J1), float(J2), float(m2L2), float(a), float(b)
        self.alpha1, self.beta1, self.alpha2, self.beta2 = float(alpha1), float(beta1), float(alpha2), float(beta2)
        self.M11c = self.J1 + self.m2L2 + self.J2

    @classmethod
    def from_model(cls, pin_model: Any) -> "PlanarTwoLinkDynamics | None":
        """The closed form of ``pin_model``, or None if it is not a planar 2R chain about z.

        The parameters are `vsadyn.twolink.planar_parameters` of the model (the
        simulator's own closed form), regrouped for the momentum and beta terms.
        """
        try:
            tp = planar_parameters(pin_model)
        except ConfigError:
            return None
        L, h1, h2 = tp.a, tp.h[0], tp.h[1]
        m2, J1, J2 = tp.m[1], tp.I[0], tp.I[1]
        a = L[0] * h2[0] + L[1] * h2[1]
        b = L[1] * h2[0] - L[0] * h2[1]
        gx, gy = tp.g0
        w1 = h1 + m2 * L

        def ab(w: np.ndarray) -> tuple[float, float]:
            return gx * w[0] + gy * w[1], gx * w[1] - gy * w[0]

        al1, be1 = ab(w1)
        al2, be2 = ab(h2)
        return cls(J1, J2, m2 * float(L @ L), a, b, al1, be1, al2, be2)

    # ------------------------------------------------------------ batched
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        q2 = float(np.asarray(q)[1])
        f = self.a * math.cos(q2) + self.b * math.sin(q2)
        return np.array([[self.M11c + 2 * f, self.J2 + f], [self.J2 + f, self.J2]])

    def momentum_batch(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q1, q2 = q[:, 0], q[:, 1]
        d1, d2 = dq[:, 0], dq[:, 1]
        c2, s2 = np.cos(q2), np.sin(q2)
        f = self.a * c2 + self.b * s2
        fp = self.b * c2 - self.a * s2
        q12 = q1 + q2
        G2 = self.alpha2 * np.sin(q12) + self.beta2 * np.cos(q12)
        G1 = self.alpha1 * np.sin(q1) + self.beta1 * np.cos(q1) + G2
        p = np.empty_like(q)
        beta = np.empty_like(q)
        p[:, 0] = (self.M11c + 2 * f) * d1 + (self.J2 + f) * d2
        p[:, 1] = (self.J2 + f) * d1 + self.J2 * d2
        beta[:, 0] = -G1
        beta[:, 1] = fp * d1 * (d1 + d2) - G2
        return p, beta

    # ------------------------------------------------------------- scalar
    def momentum_step(self, q: Any, dq: Any) -> tuple[tuple[float, float], tuple[float, float]]:
        q1, q2 = q[0], q[1]
        d1, d2 = dq[0], dq[1]
        c2, s2 = math.cos(q2), math.sin(q2)
        f = self.a * c2 + self.b * s2
        q12 = q1 + q2
        G2 = self.alpha2 * math.sin(q12) + self.beta2 * math.cos(q12)
        G1 = self.alpha1 * math.sin(q1) + self.beta1 * math.cos(q1) + G2
        m12 = self.J2 + f
        return (
            ((self.M11c + 2 * f) * d1 + m12 * d2, m12 * d1 + self.J2 * d2),
            (-G1, (self.b * c2 - self.a * s2) * d1 * (d1 + d2) - G2),
        )


def link_dynamics(model: Any, closed_form: bool | None = None) -> LinkDynamics:
    """The momentum/beta implementation for ``model`` (ArmModel or pinocchio.Model).

    Parameters
    ----------
    closed_form : bool or None
        None (default) uses the planar two-link closed form when the model is
        such an arm and Pinocchio otherwise; True requires the closed form
        (raises `DimensionError` if the model is not a planar 2R arm); False
        forces Pinocchio.
    """
    pm = as_arm_model(model).pin_model
    if closed_form is False:
        return PinocchioDynamics(pm)
    cf = PlanarTwoLinkDynamics.from_model(pm)
    if cf is not None:
        return cf
    if closed_form:
        raise DimensionError(
            f"closed_form=True: expected a planar arm of two revolute joints about z, got a model with "
            f"nv={pm.nv} and joints {[pm.joints[j].shortname() for j in range(1, pm.njoints)]}"
        )
    return PinocchioDynamics(pm)
