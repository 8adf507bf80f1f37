"""Regressors of the link and motor dynamics, and the reduction to base parameters.

Link side (linear in the standard inertial parameters ``pi``, shape (10 nj,))::

    M(q) q'' + C(q, q') q' + g(q) = Y(q, q', q'') pi

``Y`` is Pinocchio's ``computeJointTorqueRegressor``. Only a combination of the
columns of ``Y`` is excited by any motion (a planar arm never shows the
inertia about an axis in the plane, for instance); the **base parameters**
``beta = pi_b + K_d pi_d`` are found numerically by QR decomposition with
column pivoting of ``Y`` stacked over random states (Gautier 1990).

Friction columns (link or motor side) of joint ``j`` at velocity ``v`` [rad/s]::

    tau_f,j = fc_j tanh(v_j / v_smooth_j) + fv_j v_j (+ fs_j exp(-(v_j/vs_j)^2) tanh(v_j / v_smooth_j))

``v_smooth`` is the model's (known) smoothing velocity; the Stribeck velocity
``vs`` enters non-linearly and is fitted in `identification.friction`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg

from vsadyn.errors import DimensionError, RankDeficientError
from vsadyn.recording import check_joint_array
from vsadyn.model import ArmModel

__all__ = [
    "joint_torque_regressor",
    "stacked_regressor",
    "BaseParameters",
    "base_parameters",
    "friction_regressor",
    "LINK_FRICTION_NAMES",
    "standard_parameter_names",
]

#: names of the per-joint link-friction parameters, in column order
LINK_FRICTION_NAMES = ("fc", "fv")

_STD_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def standard_parameter_names(n_joints: int) -> list[str]:
    """Names of the (10 nj,) standard parameters, e.g. ``"mcx1"`` (links numbered from 1)."""
    return [f"{n}{j + 1}" for j in range(n_joints) for n in _STD_NAMES]


def _traj(name: str, a: np.ndarray, nj: int) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    return check_joint_array(name, arr[None, :] if arr.ndim == 1 else arr, nj=nj)


def joint_torque_regressor(model: ArmModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """Link-side regressor ``Y`` at one state, shape (nj, 10 nj).

    Parameters
    ----------
    model : ArmModel
        Only its kinematics and gravity are used (the regressor does not depend on the inertias).
    q, dq, ddq : ndarray, shape (nj,)
        Link angle [rad], velocity [rad/s], acceleration [rad/s^2].
    """
    nj = model.n_joints
    q, dq, ddq = (_traj(n, a, nj)[0] for n, a in (("q", q), ("dq", dq), ("ddq", ddq)))
    data = model.create_data()
    return pin.computeJointTorqueRegressor(model.pin_model, data, q, dq, ddq).copy()


def stacked_regressor(model: ArmModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """Regressor along a trajectory, shape (N, nj, 10 nj) (``Y[k] @ pi`` = RNEA at sample k).

    Parameters
    ----------
    q, dq, ddq : ndarray, shape (N, nj)
        Link angle [rad], velocity [rad/s], acceleration [rad/s^2].
    """
    nj = model.n_joints
    q = _traj("q", q, nj)
    dq = _traj("dq", dq, nj)
    ddq = _traj("ddq", ddq, nj)
    if not (q.shape == dq.shape == ddq.shape):
        raise DimensionError(f"q, dq, ddq: expected equal shapes, got {q.shape}, {dq.shape}, {ddq.shape}")
    data = model.create_data()
    pm = model.pin_model
    out = np.empty((q.shape[0], nj, 10 * nj))
    reg = pin.computeJointTorqueRegressor
    for k in range(q.shape[0]):
        out[k] = reg(pm, data, q[k], dq[k], ddq[k])
    return out


def friction_regressor(v: np.ndarray, v_smooth: np.ndarray) -> np.ndarray:
    """Coulomb + viscous friction columns, shape (N, nj, 2 nj).

    Column ``2 j`` is ``tanh(v_j / v_smooth_j)`` (Coulomb of joint j), column
    ``2 j + 1`` is ``v_j`` (viscous); both act on joint j only.

    Parameters
    ----------
    v : ndarray, shape (N, nj)
        Velocity [rad/s].
    v_smooth : ndarray, shape (nj,)
        Smoothing velocity of the Coulomb term [rad/s].
    """
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 2:
        raise DimensionError(f"v: expected shape (N, nj), got {v.shape}")
    n, nj = v.shape
    vs = np.asarray(v_smooth, dtype=np.float64).reshape(-1)
    if vs.shape != (nj,):
        raise DimensionError(f"v_smooth: expected shape ({nj},), got {vs.shape}")
    out = np.zeros((n, nj, 2 * nj))
    for j in range(nj):
        out[:, j, 2 * j] = np.tanh(v[:, j] / vs[j])
        out[:, j, 2 * j + 1] = v[:, j]
    return out


@dataclass(frozen=True)
class BaseParameters:
    """The base-parameter reduction of a regressor.

    Parameters
    ----------
    independent : ndarray of int, shape (nb,)
        Indices of the standard parameters kept as base columns (``b``).
    dependent : ndarray of int, shape (10 nj - nb,)
        Indices of the columns that are combinations of the base ones (``d``),
        or that are never excited.
    Kd : ndarray, shape (nb, 10 nj - nb)
        ``Y[:, d] = Y[:, b] Kd``, so ``beta = pi[b] + Kd pi[d]``.
    names : list of str
        One name per base parameter, e.g. ``"Izz2 + 0.09 m2"``.
    tol : float
        Rank tolerance used on the pivoted R's diagonal (relative to its first entry).
    """

    independent: np.ndarray
    dependent: np.ndarray
    Kd: np.ndarray
    names: list
    tol: float

    @property
    def n_base(self) -> int:
        return int(self.independent.size)

    @property
    def n_standard(self) -> int:
        return int(self.independent.size + self.dependent.size)

    @property
    def matrix(self) -> np.ndarray:
        """``A`` of shape (nb, 10 nj) with ``beta = A pi``."""
        A = np.zeros((self.n_base, self.n_standard))
        A[:, self.independent] = np.eye(self.n_base)
        A[:, self.dependent] = self.Kd
        return A

    def beta(self, pi: np.ndarray) -> np.ndarray:
        """Base parameters of a standard parameter vector ``pi`` (10 nj,), shape (nb,)."""
        pi = np.asarray(pi, dtype=np.float64).reshape(-1)
        if pi.shape != (self.n_standard,):
            raise DimensionError(f"pi: expected shape ({self.n_standard},), got {pi.shape}")
        return self.matrix @ pi

    def reduce(self, Y: np.ndarray) -> np.ndarray:
        """Base columns of a regressor ``Y`` (..., 10 nj) -> (..., nb)."""
        return np.asarray(Y)[..., self.independent]

    def full_parameters(self, beta: np.ndarray, pi_ref: np.ndarray) -> np.ndarray:
        """A standard parameter vector consistent with ``beta``, closest to ``pi_ref``.

        Returns ``pi = pi_ref + A^+ (beta - A pi_ref)``: the minimum-norm change
        of the reference (e.g. nominal CAD) parameters inside the affine set
        ``A pi = beta``. Unidentifiable combinations keep their reference values,
        and RNEA with the result reproduces the identified dynamics exactly.
        """
        beta = np.asarray(beta, dtype=np.float64).reshape(-1)
        if beta.shape != (self.n_base,):
            raise DimensionError(f"beta: expected shape ({self.n_base},), got {beta.shape}")
        pi_ref = np.asarray(pi_ref, dtype=np.float64).reshape(-1)
        A = self.matrix
        return pi_ref + np.linalg.pinv(A) @ (beta - A @ pi_ref)

    def consistent_parameters(self, beta: np.ndarray, pi_ref: np.ndarray, margin: float = 1e-6) -> np.ndarray | None:
        """A physically consistent standard vector with these base parameters, closest to ``pi_ref``; or None.

        `full_parameters` moves only the combinations ``beta`` fixes, so the
        directions the data cannot see (e.g. a planar arm's ``I_xx``, ``I_yy``)
        keep their reference values, which may then break a body's triangle
        inequality. This searches those unseen directions (the null space of
        the base map) for the nearest vector whose every body has a
        pseudo-inertia matrix ``[[tr(I)/2 1 - I, h], [h^T, m]]`` with eigenvalues
        of at least ``margin`` times its largest (Wensing, Kim & Slotine 2017):
        the identified dynamics are unchanged, since ``A pi = beta`` still holds.
        None where no such vector is found (the base parameters themselves are
        inconsistent).
        """
        import scipy.optimize

        from vsadyn.model import inertial_consistency

        pi0 = self.full_parameters(beta, pi_ref)
        if not inertial_consistency(pi0):
            return pi0
        N = scipy.linalg.null_space(self.matrix)
        nb = pi0.size // 10

        def lam(pi: np.ndarray) -> np.ndarray:
            out = []
            for b in range(nb):
                p = pi[10 * b: 10 * b + 10]
                I = np.array([[p[4], p[5], p[7]], [p[5], p[6], p[8]], [p[7], p[8], p[9]]])
                J = np.zeros((4, 4))
                J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
                J[:3, 3] = J[3, :3] = p[1:4]
                J[3, 3] = p[0]
                ev = np.linalg.eigvalsh(J)
                out.append(ev[0] - margin * max(abs(ev[-1]), 1e-12))
            return np.array(out)

        scale = max(float(np.max(np.abs(pi0))), 1e-12)
        res = scipy.optimize.minimize(lambda z: float(np.sum((N @ z) ** 2)) / scale**2, np.zeros(N.shape[1]),
                                      jac=lambda z: 2.0 * (N.T @ (N @ z)) / scale**2, method="SLSQP",
                                      constraints=[{"type": "ineq", "fun": lambda z: lam(pi0 + N @ z) / scale}],
                                      options={"maxiter": 200, "ftol": 1e-14})
        pi = pi0 + N @ res.x
        return pi if not inertial_consistency(pi) else None


def base_parameters(
    model: ArmModel,
    n_samples: int = 200,
    seed: int = 0,
    tol: float = 1e-8,
    q_range: float = np.pi,
) -> BaseParameters:
    """Find the base parameters numerically from the regressor at random states.

    Stacks ``Y`` at ``n_samples`` random states (uniform angles in
    [-q_range, q_range], velocities and accelerations standard normal), takes a
    QR decomposition with column pivoting ``W P = Q R``, and keeps the columns
    whose ``|R_ii| > tol |R_00|``.

    Parameters
    ----------
    model : ArmModel
        Kinematics and gravity of the arm.
    n_samples : int
        Number of random states (at least 10 nj / nj rows).
    seed : int
        Seed of the random states.
    tol : float
        Relative rank tolerance.
    """
    nj = model.n_joints
    if n_samples * nj < 10 * nj:
        raise DimensionError(f"n_samples: expected at least 10 states for {10 * nj} parameters, got {n_samples}")
    rng = np.random.default_rng(seed)
    q = rng.uniform(-q_range, q_range, (n_samples, nj))
    dq = rng.standard_normal((n_samples, nj))
    ddq = rng.standard_normal((n_samples, nj))
    W = stacked_regressor(model, q, dq, ddq).reshape(-1, 10 * nj)
    _, R, perm = scipy.linalg.qr(W, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    nb = int(np.count_nonzero(diag > tol * diag[0]))
    if nb == 0:
        raise RankDeficientError("regressor: rank deficient, no parameter is excited by the random states")
    b = np.sort(perm[:nb])
    d = np.sort(perm[nb:])
    # Kd from least squares on the stacked regressor: W[:, d] = W[:, b] Kd
    Kd, *_ = np.linalg.lstsq(W[:, b], W[:, d], rcond=None)
    Kd[np.abs(Kd) < 1e-10] = 0.0
    std = standard_parameter_names(nj)
    names = []
    for i, ib in enumerate(b):
        terms = [std[ib]]
        for jcol, idd in enumerate(d):
            c = Kd[i, jcol]
            if c != 0.0:
                terms.append(f"{'+' if c > 0 else '-'} {abs(c):.4g} {std[idd]}")
        names.append(" ".join(terms))
    return BaseParameters(independent=b, dependent=d, Kd=Kd, names=names, tol=tol)
