"""`ArmModel`: one robot model type for the nominal, the "true" and the identified arm.

Link side (Pinocchio model)::

    M(q) q'' + C(q, q') q' + g(q) + tau_f,link(q') = tau_J + tau_ext

Motor side, referred to the link (rotor inertia ``B``)::

    B theta'' + tau_J + tau_f,motor(theta') = tau_m

Series spring at stiffness level ``l`` (1..n_levels), for a robot with
series-elastic joints::

    tau_J = K_l (theta - q)

Identified joint terms (`JointTerms`, optional, ``joint_terms``): a
position-dependent torque on each link, a bounded hardening of each level's
spring (`spring_hardening`), a deflection-side hysteresis and a lost motion;
the transmitted spring torque is then
``K_l d + c_l d u^2 / (1 + u^2) + H tanh(d' / v_h) - K_l w tanh(d / d_w)``
(``u = K_l d / T_l``) and the link side gains ``tau_pos(q)`` beside ``g(q)``
(see `JointTerms`).

A rigid-joint robot has no stiffness table (``stiffness_table=None``) and, if
its motor side is unknown, zero rotor inertia and zero motor friction.

The friction law of the whole library is `friction_law` (Coulomb + viscous +
Stribeck, smoothed by ``tanh``); `Friction` holds its per-joint parameters.

Inverse dynamics along a trajectory (``M q'' + C q' + g`` at each sample,
optionally with a payload) has one home: `inverse_dynamics` for any
``pinocchio.Model``, and `ArmModel.inverse_dynamics`, which calls it.

The model is fixed (like ``pinocchio.Model``); algorithms that need a
workspace create their own ``pinocchio.Data`` (`create_data`). The convenience
methods (`mass_matrix`, `rnea`, ...) use a private workspace and are not
thread-safe.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ConfigError, DataFileError, DimensionError, PhysicalConsistencyError
from .fileio import atomic_write_json, read_json
from .payload import Payload
from .recording import check_levels

__all__ = [
    "MODEL_FORMAT",
    "TORQUE_MAP_FORMAT",
    "ArmModel",
    "Friction",
    "JointTerms",
    "TorqueMap",
    "friction_law",
    "position_basis",
    "position_torque",
    "spring_hardening",
    "spring_hardening_stiffness",
    "inertial_consistency",
    "inverse_dynamics",
]

MODEL_FORMAT = "vsadyn.ArmModel"
TORQUE_MAP_FORMAT = "vsadyn.TorqueMap"
_FRICTION_KEYS = ("coulomb", "viscous", "stribeck", "v_stribeck", "v_smooth")


def friction_law(v: Any, coulomb: Any, viscous: Any, stribeck: Any, v_stribeck: Any, v_smooth: Any,
                 exp: Callable = np.exp, tanh: Callable = np.tanh) -> Any:
    """The friction torque of the Coulomb + viscous + Stribeck model [N m].

    ``tau_f(v) = (fc + fs exp(-(v / vs)^2)) tanh(v / v_smooth) + fv v``

    The one implementation of the law in this library: the simulator, the
    model, the observers and the identification all call it. Arguments
    broadcast (numpy); scalar code passes ``exp=math.exp, tanh=math.tanh`` to
    compute the same expression on plain floats, faster.

    Parameters
    ----------
    v : float or ndarray
        Velocity of the friction interface [rad/s].
    coulomb, viscous, stribeck : float or ndarray
        fc [N m], fv [N m s/rad], fs (extra static friction) [N m].
    v_stribeck, v_smooth : float or ndarray
        Stribeck velocity vs and tanh smoothing velocity [rad/s], positive.
    """
    r = v * (1.0 / v_stribeck)
    return (coulomb + stribeck * exp(-(r * r))) * tanh(v * (1.0 / v_smooth)) + viscous * v


def _vec(name: str, v: Any, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size == 1 and n > 1:
        a = np.full(n, float(a[0]))
    if a.shape != (n,):
        raise DimensionError(f"{name}: expected {n} values (one per joint), got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}: expected finite values, got {a.tolist()}")
    return a


@dataclass(frozen=True)
class Friction:
    """Per-joint Coulomb + viscous + Stribeck friction, smooth enough to integrate.

    ``tau_f(v) = (fc + fs exp(-(v / vs)^2)) tanh(v / v_smooth) + fv v``

    All attributes have shape (nj,): ``coulomb`` fc [N m], ``viscous`` fv
    [N m s/rad], ``stribeck`` fs (extra static friction) [N m], ``v_stribeck`` vs
    [rad/s], ``v_smooth`` [rad/s].

    Parameters
    ----------
    coulomb : ndarray, shape (nj,)
        Coulomb friction ``fc`` [N m].
    viscous : ndarray, shape (nj,)
        Viscous friction ``fv`` [N m s/rad].
    stribeck : ndarray, shape (nj,)
        Extra static (Stribeck) friction ``fs`` [N m].
    v_stribeck : ndarray, shape (nj,)
        Stribeck velocity ``vs`` [rad/s].
    v_smooth : ndarray, shape (nj,)
        Smoothing velocity of the ``tanh`` [rad/s].
    """

    coulomb: np.ndarray
    viscous: np.ndarray
    stribeck: np.ndarray
    v_stribeck: np.ndarray
    v_smooth: np.ndarray

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], n: int) -> "Friction":
        """Per-joint parameters from a mapping (``stribeck``, ``v_stribeck``, ``v_smooth`` optional)."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"friction: expected a mapping of {list(_FRICTION_KEYS)}, got {type(d).__name__}")
        keys = _FRICTION_KEYS
        unknown = set(d) - set(keys)
        if unknown:
            raise ConfigError(f"friction: unknown keys {sorted(unknown)}; expected {list(keys)}")
        defaults = {"stribeck": 0.0, "v_stribeck": 0.1, "v_smooth": 0.01}
        vals = {}
        for k in keys:
            if k not in d and k not in defaults:
                raise ConfigError(f"friction: missing key {k!r}")
            vals[k] = _vec(f"friction.{k}", d.get(k, defaults.get(k)), n)
        if np.any(vals["v_stribeck"] <= 0) or np.any(vals["v_smooth"] <= 0):
            raise ConfigError("friction: v_stribeck and v_smooth must be positive")
        return cls(**vals)

    @classmethod
    def zero(cls, n: int) -> "Friction":
        z = np.zeros(n)
        return cls(z, z.copy(), z.copy(), np.full(n, 0.1), np.full(n, 0.01))

    def to_dict(self) -> dict[str, list[float]]:
        return {k: getattr(self, k).tolist() for k in _FRICTION_KEYS}

    @property
    def n_joints(self) -> int:
        return int(self.coulomb.shape[0])

    def torque(self, v: np.ndarray) -> np.ndarray:
        """Friction torque [N m] at velocity ``v`` [rad/s], shape (..., nj) (`friction_law`)."""
        v = np.asarray(v, dtype=np.float64)
        return friction_law(v, self.coulomb, self.viscous, self.stribeck, self.v_stribeck, self.v_smooth)

    def joint_params(self) -> list[tuple[float, float, float, float, float]]:
        """Per joint, the parameters ``(fc, fv, fs, vs, v_smooth)`` as plain floats (for scalar code)."""
        return [tuple(float(getattr(self, k)[j]) for k in _FRICTION_KEYS) for j in range(self.n_joints)]

    def torque_scalar(self, v: float, joint: int) -> float:
        """`friction_law` of one joint at one velocity [rad/s], on plain floats (streaming code)."""
        fc, fv, fs, vs, vsm = (float(getattr(self, k)[joint]) for k in _FRICTION_KEYS)
        return friction_law(float(v), fc, fv, fs, vs, vsm, exp=math.exp, tanh=math.tanh)

    def scaled(self, **rel: Any) -> "Friction":
        """A copy with ``coulomb``/``viscous``/``stribeck`` multiplied by ``1 + rel[k]``."""
        d = {k: getattr(self, k).copy() for k in _FRICTION_KEYS}
        for k, r in rel.items():
            if k not in d:
                raise ConfigError(f"friction.scaled: unknown parameter {k!r}")
            d[k] = d[k] * (1.0 + np.asarray(r, dtype=np.float64))
        return Friction(**d)


def position_basis(q: np.ndarray, harmonics: int = 2) -> np.ndarray:
    """The position-dependent torque's Fourier basis per joint, shape (..., nj, 1 + 2 harmonics).

    ``[1, cos q_j, sin q_j, ..., cos(n q_j), sin(n q_j)]`` on row ``j`` (``n`` =
    ``harmonics``): the one home of the law ``tau_pos,j(q_j) = c_j0 + sum_k
    (a_jk cos(k q_j) + b_jk sin(k q_j))`` (`position_torque`, `JointTerms`,
    `TorqueMap` and the ``"position"`` regressor block of `identification.blocks`).

    Parameters
    ----------
    q : ndarray, shape (..., nj)
        Link angle [rad].
    harmonics : int
        Highest harmonic (>= 0; 0 is a constant torque per joint).
    """
    if isinstance(harmonics, bool) or not isinstance(harmonics, (int, np.integer)) or harmonics < 0:
        raise ConfigError(f"harmonics: expected an integer >= 0, got {harmonics!r}")
    q = np.asarray(q, dtype=np.float64)
    out = np.empty(q.shape + (1 + 2 * int(harmonics),))
    out[..., 0] = 1.0
    for k in range(1, int(harmonics) + 1):
        out[..., 2 * k - 1] = np.cos(k * q)
        out[..., 2 * k] = np.sin(k * q)
    return out


def position_torque(coefficients: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``tau_pos(q)`` [N m], shape of ``q`` (..., nj), from ``[c0, a1, b1, a2, b2, ...]`` per joint.

    Parameters
    ----------
    coefficients : ndarray, shape (nj, 1 + 2 n_harm)
        Per joint, the coefficients of `position_basis` [N m].
    q : ndarray, shape (..., nj)
        Link angle [rad].
    """
    c = np.asarray(coefficients, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] % 2 != 1 or q.ndim < 1 or q.shape[-1] != c.shape[0]:
        raise DimensionError(f"coefficients, q: expected shapes (nj, 1 + 2 n_harm) and (..., nj), got {c.shape} "
                             f"and {q.shape}")
    basis = position_basis(q, (c.shape[1] - 1) // 2)
    out = c[:, 0] * basis[..., 0]
    for i in range(1, c.shape[1]):
        out = out + c[:, i] * basis[..., i]
    return out


#: the largest incremental stiffness the hardening adds, as a share of ``c`` (at ``u^2 = 3``)
HARDENING_PEAK = 1.125


def spring_hardening(d: np.ndarray, K: np.ndarray, c: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The spring torque a harmonic drive in series adds beyond ``K d`` [N m]: a bounded, saturating hardening.

    ::

        tau_h(d) = c d u^2 / (1 + u^2),   u = K d / T

    Below the torque scale ``T`` the spring hardens like ``c (K/T)^2 d^3``
    (the catalogues' soft first segment); well above it the incremental
    stiffness settles at ``K + c`` (their stiff last segment). The law is odd
    in ``d``, its incremental stiffness ``K + c g(u^2)`` is bounded,
    ``0 <= g <= HARDENING_PEAK``, so with ``c > -K / HARDENING_PEAK`` the spring
    is monotonic everywhere, and past any deflection it was fitted on it grows
    no faster than linearly: unlike a polynomial, it cannot explode.

    Parameters
    ----------
    d : ndarray, shape (...)
        Deflection ``theta - q`` [rad].
    K : ndarray, broadcastable to ``d``
        The level's no-load stiffness [N m/rad].
    c : ndarray, broadcastable to ``d``
        The stiffness gained at full hardening [N m/rad] (negative: softening).
    T : ndarray, broadcastable to ``d``
        The torque scale of the hardening [N m], > 0.
    """
    d = np.asarray(d, dtype=np.float64)
    u2 = (np.asarray(K, dtype=np.float64) * d / np.asarray(T, dtype=np.float64)) ** 2
    return np.asarray(c, dtype=np.float64) * d * u2 / (1.0 + u2)


def spring_hardening_stiffness(d: np.ndarray, K: np.ndarray, c: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The incremental stiffness ``d(K d + tau_h)/dd`` of `spring_hardening`'s law [N m/rad], shape of ``d``."""
    d = np.asarray(d, dtype=np.float64)
    u2 = (np.asarray(K, dtype=np.float64) * d / np.asarray(T, dtype=np.float64)) ** 2
    return np.asarray(K, dtype=np.float64) + np.asarray(c, dtype=np.float64) * (u2 / (1 + u2) + 2 * u2 / (1 + u2) ** 2)


def inertial_consistency(pi: np.ndarray, tol: float = 1e-9) -> list[str]:
    """What makes a standard inertial parameter vector physically inconsistent; empty when it is consistent.

    Each body's ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]``
    (Pinocchio's order, inertia about the joint frame) must have a positive mass,
    a rotational inertia about its centre of mass ``I_c = I - m (|c|^2 1 - c c^T)``
    that is positive definite, and principal moments that satisfy the triangle
    inequalities ``I_1 <= I_2 + I_3`` (each pair): together, a pseudo-inertia
    matrix that is positive definite (Wensing, Kim & Slotine 2017, "Linear
    matrix inequalities for physically consistent inertial parameter
    identification"; Sousa & Cortesao 2014).

    Parameters
    ----------
    pi : ndarray, shape (10 nb,)
        The parameters of ``nb`` bodies.
    tol : float
        Relative tolerance of the inequalities (of the body's largest moment).

    Returns
    -------
    list of str
        One line per violation, e.g. ``"body 2: principal moments [...] break the triangle inequality"``.
    """
    pi = np.asarray(pi, dtype=np.float64).reshape(-1)
    if pi.size % 10 or not np.all(np.isfinite(pi)):
        raise DimensionError(f"inertial parameters: expected finite values, shape (10 nb,), got {pi.shape}")
    out = []
    for b in range(pi.size // 10):
        p = pi[10 * b : 10 * b + 10]
        m, h = p[0], p[1:4]
        if not m > 0:
            out.append(f"body {b + 1}: mass {m:.4g} kg is not positive")
            continue
        c = h / m
        I = np.array([[p[4], p[5], p[7]], [p[5], p[6], p[8]], [p[7], p[8], p[9]]])
        Ic = I - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        lam = np.linalg.eigvalsh(Ic)
        scale = max(float(np.max(np.abs(lam))), 1e-300)
        if lam[0] <= tol * scale:
            out.append(f"body {b + 1}: the rotational inertia about the centre of mass is not positive definite "
                       f"(principal moments {np.round(lam, 8).tolist()} kg m^2)")
        elif lam[2] > lam[0] + lam[1] + tol * scale:
            out.append(f"body {b + 1}: principal moments {np.round(lam, 8).tolist()} kg m^2 break the triangle "
                       "inequality")
    return out


def inverse_dynamics(model: Any, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, data: Any = None) -> np.ndarray:
    """Inverse dynamics ``M(q) q'' + C(q, q') q' + g(q)`` at each sample of a trajectory [N m], shape (..., nv).

    Pinocchio's RNEA (``pinocchio.rnea``) on every sample, in order: the one
    home of inverse dynamics along a trajectory in this library, for any
    robot's ``pinocchio.Model`` (`ArmModel.inverse_dynamics` calls it). Link
    side only: no friction, no rotor inertia, no joint terms.

    Parameters
    ----------
    model : pinocchio.Model
        The link dynamics (its own inertias and gravity).
    q, dq, ddq : ndarray, shape (..., nv)
        Link angle [rad], velocity [rad/s] and acceleration [rad/s^2], one row per sample
        (``nq == nv``: revolute or prismatic joints).
    data : pinocchio.Data, optional
        The workspace (a fresh ``model.createData()`` if omitted).

    Returns
    -------
    ndarray, shape (..., nv)
        The joint torque [N m] (zero samples: an empty array).

    Raises
    ------
    TypeError
        ``model`` is not a ``pinocchio.Model``.
    DimensionError
        ``q``, ``dq`` and ``ddq`` are not all of shape (..., nv).

    Examples
    --------
    >>> model = pin.buildSampleModelManipulator()
    >>> tau = inverse_dynamics(model, np.zeros((5, model.nv)), np.zeros((5, model.nv)), np.zeros((5, model.nv)))
    >>> tau.shape == (5, model.nv)
    True
    """
    if not isinstance(model, pin.Model):
        raise TypeError(f"model: expected a pinocchio.Model, got {type(model).__name__}")
    nv = int(model.nv)
    if int(model.nq) != nv:
        raise DimensionError(f"inverse_dynamics: expected a model with nq == nv, got nq={model.nq}, nv={nv}")
    arrs = [np.asarray(a, dtype=np.float64) for a in (q, dq, ddq)]
    shape = arrs[0].shape
    for name, a in zip(("q", "dq", "ddq"), arrs):
        if a.ndim < 1 or a.shape[-1] != nv or a.shape != shape:
            raise DimensionError(f"{name}: expected shape (..., {nv}) like q's {shape}, got {a.shape}")
    q2, dq2, ddq2 = (np.ascontiguousarray(a.reshape(-1, nv)) for a in arrs)
    if data is None:
        data = model.createData()
    out = np.empty(q2.shape)
    for k in range(q2.shape[0]):
        out[k] = pin.rnea(model, data, q2[k], dq2[k], ddq2[k])
    return out.reshape(shape)


def _opt_array(name: str, v: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=np.float64)
    if a.shape != shape:
        raise DimensionError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}: expected finite values")
    return a


@dataclass(frozen=True, eq=False)
class JointTerms:
    """Joint torques beyond rigid links, linear springs and the friction law (what identification blocks add).

    With deflection ``d = theta - q`` [rad], its rate ``d'`` [rad/s] and the
    level's stiffness ``K_l``, the spring transmits::

        tau_J = K_l d + K3_l d^3 + H tanh(d' / v_h) - K_l w tanh(d / d_w)

    (a cubic hardening or softening, a Coulomb-like deflection hysteresis and a
    lost motion of half-width ``w`` seen through a linear spring), plus the
    bounded hardening ``c_l d u^2 / (1 + u^2)``, ``u = K_l d / T_l``
    (`spring_hardening`, what `identification` fits: the cubic is kept for
    models that carry one, but grows without bound past its data), and a
    position-dependent torque (a cable's pull, a residual gravity) acts on each
    link like gravity::

        M q'' + C q' + g(q) + tau_pos(q) + tau_f = tau_J + tau_ext
        tau_pos,j(q) = c_j0 + sum_k (a_jk cos(k q_j) + b_jk sin(k q_j))

    Every term is optional (None: absent, the model's own equations).

    Parameters
    ----------
    position : ndarray, shape (nj, 1 + 2 n_harm), optional
        ``[c0, a1, b1, a2, b2, ...]`` per joint [N m].
    cubic : ndarray, shape (nj, n_levels), optional
        ``K3_l`` per joint and level [N m/rad^3].
    hysteresis : ndarray, shape (nj,), optional
        ``H`` [N m].
    hysteresis_rate : float
        ``v_h`` [rad/s].
    lost_motion : ndarray, shape (nj,), optional
        ``w`` [rad].
    lost_motion_scale : float
        ``d_w`` [rad].
    hardening : ndarray, shape (nj, n_levels), optional
        ``c_l`` per joint and level [N m/rad] (`spring_hardening`).
    hardening_torque : ndarray, shape (nj, n_levels), optional
        ``T_l`` per joint and level [N m], > 0; given with ``hardening``.
    """

    n_joints: int
    position: np.ndarray | None = None
    cubic: np.ndarray | None = None
    hysteresis: np.ndarray | None = None
    hysteresis_rate: float = 0.01
    lost_motion: np.ndarray | None = None
    lost_motion_scale: float = 1e-4
    hardening: np.ndarray | None = None
    hardening_torque: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = int(self.n_joints)
        if n < 1:
            raise DimensionError(f"n_joints: expected >= 1, got {self.n_joints!r}")
        pos = None if self.position is None else np.asarray(self.position, dtype=np.float64)
        if pos is not None and (pos.ndim != 2 or pos.shape[0] != n or pos.shape[1] % 2 != 1):
            raise DimensionError(f"position: expected shape ({n}, 1 + 2 n_harm), got {pos.shape}")
        object.__setattr__(self, "position", _opt_array("position", pos, None if pos is None else pos.shape))
        cub = None if self.cubic is None else np.asarray(self.cubic, dtype=np.float64)
        if cub is not None and (cub.ndim != 2 or cub.shape[0] != n):
            raise DimensionError(f"cubic: expected shape ({n}, n_levels), got {cub.shape}")
        object.__setattr__(self, "cubic", _opt_array("cubic", cub, None if cub is None else cub.shape))
        if (self.hardening is None) != (self.hardening_torque is None):
            raise ConfigError("hardening, hardening_torque: expected both or neither")
        if self.hardening is not None:
            h = np.asarray(self.hardening, dtype=np.float64)
            if h.ndim != 2 or h.shape[0] != n:
                raise DimensionError(f"hardening: expected shape ({n}, n_levels), got {h.shape}")
            object.__setattr__(self, "hardening", _opt_array("hardening", h, h.shape))
            ht = _opt_array("hardening_torque", self.hardening_torque, h.shape)
            if np.any(ht <= 0):
                raise ConfigError(f"hardening_torque: expected > 0 [N m], got {ht.tolist()}")
            object.__setattr__(self, "hardening_torque", ht)
        object.__setattr__(self, "hysteresis", _opt_array("hysteresis", self.hysteresis, (n,)))
        object.__setattr__(self, "lost_motion", _opt_array("lost_motion", self.lost_motion, (n,)))
        for key in ("hysteresis_rate", "lost_motion_scale"):
            v = float(getattr(self, key))
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{key}: expected > 0, got {getattr(self, key)!r}")
            object.__setattr__(self, key, v)
        object.__setattr__(self, "n_joints", n)

    @property
    def needs_rate(self) -> bool:
        """True when the spring torque reads the deflection rate (a hysteresis)."""
        return self.hysteresis is not None

    @property
    def spring_terms(self) -> bool:
        """True when the spring torque is not ``K_l d`` alone."""
        return (self.cubic is not None or self.hardening is not None or self.hysteresis is not None
                or self.lost_motion is not None)

    def position_torque(self, q: np.ndarray) -> np.ndarray:
        """``tau_pos(q)`` [N m], shape of ``q`` (..., nj); zeros without a position term (`position_torque`)."""
        q = np.asarray(q, dtype=np.float64)
        if self.position is None:
            return np.zeros(q.shape)
        return position_torque(self.position, q)

    def spring_extra(self, d: np.ndarray, K: np.ndarray, level: np.ndarray | None = None,
                     dd: np.ndarray | None = None) -> np.ndarray:
        """The spring torque beyond ``K_l d`` [N m], shape of ``d`` (..., nj).

        Parameters
        ----------
        d : ndarray, shape (..., nj)
            Deflection [rad].
        K : ndarray, shape (..., nj)
            The level's stiffness [N m/rad].
        level : ndarray of int, shape (..., nj), optional
            Levels 1..n_levels (needed with a cubic or a hardening term).
        dd : ndarray, shape (..., nj), optional
            Deflection rate [rad/s] (needed with a hysteresis).
        """
        d = np.asarray(d, dtype=np.float64)
        out = np.zeros(d.shape)
        if self.cubic is not None:
            if level is None:
                raise ConfigError("JointTerms.spring_extra: the cubic term needs the stiffness level")
            lv0 = np.broadcast_to(np.asarray(level), d.shape).astype(np.int64) - 1
            k3 = np.broadcast_to(self.cubic, d.shape[:-1] + self.cubic.shape)
            out = out + np.take_along_axis(k3, lv0[..., None], axis=-1)[..., 0] * d**3
        if self.hardening is not None:
            if level is None:
                raise ConfigError("JointTerms.spring_extra: the hardening term needs the stiffness level")
            lv0 = np.broadcast_to(np.asarray(level), d.shape).astype(np.int64)[..., None] - 1
            c = np.take_along_axis(np.broadcast_to(self.hardening, d.shape[:-1] + self.hardening.shape), lv0,
                                   axis=-1)[..., 0]
            T = np.take_along_axis(np.broadcast_to(self.hardening_torque, d.shape[:-1] + self.hardening.shape), lv0,
                                   axis=-1)[..., 0]
            out = out + spring_hardening(d, K, c, T)
        if self.hysteresis is not None:
            if dd is None:
                raise ConfigError("JointTerms.spring_extra: the hysteresis needs the deflection rate")
            out = out + self.hysteresis * np.tanh(np.asarray(dd, dtype=np.float64) / self.hysteresis_rate)
        if self.lost_motion is not None:
            out = out - np.asarray(K, dtype=np.float64) * self.lost_motion * np.tanh(d / self.lost_motion_scale)
        return out

    def to_dict(self) -> dict[str, Any]:
        lst = lambda a: None if a is None else a.tolist()
        return {"position": lst(self.position), "cubic": lst(self.cubic), "hysteresis": lst(self.hysteresis),
                "hysteresis_rate": self.hysteresis_rate, "lost_motion": lst(self.lost_motion),
                "lost_motion_scale": self.lost_motion_scale, "hardening": lst(self.hardening),
                "hardening_torque": lst(self.hardening_torque)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], n: int) -> "JointTerms":
        if not isinstance(d, Mapping):
            raise DataFileError(f"joint_terms: expected an object, got {type(d).__name__}")
        unknown = set(d) - {"position", "cubic", "hysteresis", "hysteresis_rate", "lost_motion", "lost_motion_scale",
                            "hardening", "hardening_torque"}
        if unknown:
            raise DataFileError(f"joint_terms: unknown entries {sorted(unknown)}")
        return cls(n, d.get("position"), d.get("cubic"), d.get("hysteresis"), d.get("hysteresis_rate", 0.01),
                   d.get("lost_motion"), d.get("lost_motion_scale", 1e-4), d.get("hardening"),
                   d.get("hardening_torque"))


@dataclass
class ArmModel:
    """The robot model: Pinocchio link dynamics plus actuators (series springs, rotors) and friction.

    Parameters
    ----------
    pin_model : pinocchio.Model
        Link dynamics (inertial parameters, kinematics, gravity). A model loaded
        from a URDF has Pinocchio's default gravity (0, 0, -9.81); set
        ``pin_model.gravity.linear`` to the robot's own.
    rotor_inertia : ndarray, shape (nj,), optional
        Motor + gearbox inertia referred to the link side, ``B`` [kg m^2]
        (zero if omitted: the motor side is unknown).
    stiffness_table : ndarray, shape (nj, n_levels), optional
        Spring stiffness [N m/rad] of each joint at levels 1..n_levels, for
        series-elastic joints; None for rigid joints.
    motor_friction, link_friction : Friction, optional
        Zero friction if omitted.
    name : str
        ``"nominal"``, ``"true"``, ``"identified"`` or a user name.
    urdf : str
        The URDF text the kinematics came from (kept so the model can be saved).
    switch_time : float
        Duration of the spring engagement transient when a level changes [s].
    info : dict
        Free-form provenance (e.g. identification metrics), saved with the model.
    joint_terms : JointTerms, optional
        Identified joint terms beyond the equations above (None: none).
    """

    pin_model: Any
    rotor_inertia: np.ndarray | None = None
    stiffness_table: np.ndarray | None = None
    motor_friction: Friction | None = None
    link_friction: Friction | None = None
    name: str = "model"
    urdf: str = ""
    switch_time: float = 0.02
    info: dict = field(default_factory=dict)
    joint_terms: JointTerms | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.pin_model, pin.Model):
            raise TypeError(f"pin_model: expected a pinocchio.Model, got {type(self.pin_model).__name__}")
        n = self.pin_model.nv
        self.rotor_inertia = _vec("rotor_inertia", np.zeros(n) if self.rotor_inertia is None else self.rotor_inertia, n)
        if self.stiffness_table is not None:
            st = np.asarray(self.stiffness_table, dtype=np.float64)
            if st.ndim != 2 or st.shape[0] != n or st.shape[1] < 1:
                raise DimensionError(f"stiffness_table: expected shape ({n}, n_levels), got {st.shape}")
            if np.any(st <= 0) or not np.all(np.isfinite(st)):
                raise ConfigError("stiffness_table: expected positive finite stiffness values")
            self.stiffness_table = st
        for side in ("motor_friction", "link_friction"):
            fr = getattr(self, side)
            if fr is None:
                setattr(self, side, Friction.zero(n))
            elif not isinstance(fr, Friction):
                raise TypeError(f"{side}: expected a vsadyn.Friction, got {type(fr).__name__}")
            elif fr.n_joints != n:
                raise DimensionError(f"{side}: expected parameters for {n} joints, got {fr.n_joints}")
        jt = self.joint_terms
        if jt is not None:
            if not isinstance(jt, JointTerms):
                raise TypeError(f"joint_terms: expected a vsadyn.JointTerms, got {type(jt).__name__}")
            if jt.n_joints != n:
                raise DimensionError(f"joint_terms: expected terms for {n} joints, got {jt.n_joints}")
            if jt.cubic is not None and (self.stiffness_table is None or jt.cubic.shape != self.stiffness_table.shape):
                raise DimensionError("joint_terms.cubic: expected the stiffness table's shape "
                                     f"{None if self.stiffness_table is None else self.stiffness_table.shape}, "
                                     f"got {jt.cubic.shape}")
            if jt.hardening is not None and (self.stiffness_table is None
                                             or jt.hardening.shape != self.stiffness_table.shape):
                raise DimensionError("joint_terms.hardening: expected the stiffness table's shape "
                                     f"{None if self.stiffness_table is None else self.stiffness_table.shape}, "
                                     f"got {jt.hardening.shape}")
        self._data = self.pin_model.createData()

    # ---------------------------------------------------------------- sizes
    @property
    def nq(self) -> int:
        return int(self.pin_model.nq)

    @property
    def nv(self) -> int:
        return int(self.pin_model.nv)

    @property
    def n_joints(self) -> int:
        return int(self.pin_model.nv)

    @property
    def n_levels(self) -> int:
        """Number of stiffness levels (0 for rigid joints)."""
        return 0 if self.stiffness_table is None else int(self.stiffness_table.shape[1])

    def create_data(self):
        """A fresh ``pinocchio.Data`` workspace for this model."""
        return self.pin_model.createData()

    # ------------------------------------------------------------ builders
    @classmethod
    def from_urdf(
        cls,
        urdf: str | Path,
        gravity: Any = None,
        name: str = "model",
        **actuators: Any,
    ) -> "ArmModel":
        """Load a URDF (a path or the URDF text) into a model.

        Parameters
        ----------
        urdf : path or str
            A URDF file, or its text.
        gravity : array_like, shape (3,), optional
            Gravity in the base frame [m/s^2]; Pinocchio's default (0, 0, -9.81) if omitted.
        name : str
        **actuators
            ``rotor_inertia``, ``stiffness_table``, ``motor_friction``,
            ``link_friction`` (a `Friction` or a mapping for `Friction.from_dict`),
            ``switch_time``, ``info``.
        """
        text = _read_urdf_text(urdf)
        try:
            model = pin.buildModelFromXML(text)
        except (RuntimeError, ValueError) as exc:
            raise DataFileError(f"URDF: not a model Pinocchio can read: {exc}") from exc
        if gravity is not None:
            g = np.asarray(gravity, dtype=np.float64)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise ConfigError(f"gravity: expected 3 finite values, got {np.shape(g)}")
            model.gravity.linear = g
        for side in ("motor_friction", "link_friction"):
            fr = actuators.get(side)
            if fr is not None and not isinstance(fr, Friction):
                actuators[side] = Friction.from_dict(fr, model.nv)
        return cls(pin_model=model, name=name, urdf=text, **actuators)

    @classmethod
    def from_pinocchio(cls, model: Any, name: str | None = None, **actuators: Any) -> "ArmModel":
        """Wrap a plain ``pinocchio.Model`` as a rigid-joint robot (or return an `ArmModel` unchanged).

        Parameters
        ----------
        model : pinocchio.Model or ArmModel
            A Pinocchio model becomes an arm with no stiffness table and, unless
            ``actuators`` say otherwise, zero link and motor friction and zero
            rotor inertia (the reported joint torque is used as it is). Its
            gravity is the model's own: a model loaded from a URDF has
            Pinocchio's default (0, 0, -9.81) until ``model.gravity.linear`` is set.
            An `ArmModel` is returned as it is (``name`` and ``actuators`` must then be omitted).
        name : str, optional
            The model's name (default: the Pinocchio model's own, else ``"pinocchio"``).
        **actuators
            ``rotor_inertia``, ``motor_friction``, ``link_friction`` (a `Friction`
            or a mapping for `Friction.from_dict`), ``info``.
        """
        if isinstance(model, ArmModel):
            if name is not None or actuators:
                raise ConfigError(f"model: already an ArmModel ({model.name!r}); use ArmModel.replace to change it")
            return model
        if not isinstance(model, pin.Model):
            raise TypeError(f"model: expected a vsadyn.ArmModel or a pinocchio.Model, got {type(model).__name__}")
        unknown = set(actuators) - {"rotor_inertia", "motor_friction", "link_friction", "info"}
        if unknown:
            raise TypeError(f"ArmModel.from_pinocchio: unknown arguments {sorted(unknown)}")
        for side in ("motor_friction", "link_friction"):
            fr = actuators.get(side)
            if fr is not None and not isinstance(fr, Friction):
                actuators[side] = Friction.from_dict(fr, model.nv)
        return cls(pin_model=model, name=(str(model.name) or "pinocchio") if name is None else name, **actuators)

    def replace(self, **changes: Any) -> "ArmModel":
        """A copy with some attributes replaced (the Pinocchio model is copied)."""
        kw = dict(
            pin_model=self.pin_model.copy(),
            rotor_inertia=self.rotor_inertia.copy(),
            stiffness_table=None if self.stiffness_table is None else self.stiffness_table.copy(),
            motor_friction=self.motor_friction,
            link_friction=self.link_friction,
            name=self.name,
            urdf=self.urdf,
            switch_time=self.switch_time,
            info=copy.deepcopy(self.info),
            joint_terms=self.joint_terms,
        )
        unknown = set(changes) - set(kw)
        if unknown:
            raise TypeError(f"ArmModel.replace: unknown fields {sorted(unknown)}")
        kw.update(changes)
        return ArmModel(**kw)

    # ----------------------------------------------------- inertial params
    def inertial_parameters(self) -> np.ndarray:
        """Standard inertial parameters, shape (10 nj,), Pinocchio's order per link:
        ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` (inertia at the joint frame)."""
        return np.concatenate([self.pin_model.inertias[j + 1].toDynamicParameters() for j in range(self.n_joints)])

    def with_inertial_parameters(self, pi: np.ndarray, name: str | None = None, check: bool = True) -> "ArmModel":
        """A copy whose link inertias are set from a (10 nj,) parameter vector.

        With ``check`` (the default) a vector that no rigid body has is
        refused (`inertial_consistency`: positive mass, positive-definite
        rotational inertia, the triangle inequalities); ``check=False`` takes it
        anyway (the dynamics stay linear in it, which is all RNEA needs).

        Raises
        ------
        PhysicalConsistencyError
            With ``check``, for an inconsistent vector (the message lists the violations).
        """
        pi = np.asarray(pi, dtype=np.float64).reshape(-1)
        if pi.shape != (10 * self.n_joints,):
            raise DimensionError(f"inertial parameters: expected shape ({10 * self.n_joints},), got {pi.shape}")
        if check:
            bad = inertial_consistency(pi)
            if bad:
                raise PhysicalConsistencyError("inertial parameters: expected a physically consistent body per link; "
                                               + "; ".join(bad))
        out = self.replace(name=self.name if name is None else name)
        for j in range(self.n_joints):
            out.pin_model.inertias[j + 1] = pin.Inertia.FromDynamicParameters(pi[10 * j : 10 * j + 10])
        out._data = out.pin_model.createData()
        return out

    def with_payload(self, payload: Payload) -> "ArmModel":
        """The model with a point-mass payload added to the body of the link that carries it.

        The point mass ``m`` at ``c`` (the link's frame) adds to that link's
        inertia Pinocchio's ``Inertia(m, c, 0)``: mass ``m``, first moment ``m c``
        and, about the joint, ``m (|c|^2 1 - c c^T)``. Gravity, the mass matrix
        and the Coriolis terms of every algorithm then include it (in the
        vertical plane of a planar arm the gravity torque of the carrying joint
        grows by ``m |g|`` times the payload's horizontal lever arm).

        Parameters
        ----------
        payload : vsadyn.Payload
            ``link`` counts the bodies of Pinocchio's joints 1..njoints-1 from 0
            (``-1``: the last).

        Returns
        -------
        ArmModel
            A new model (``name`` + ``"+payload"``); a massless payload leaves
            the inertias unchanged.

        Raises
        ------
        TypeError
            ``payload`` is not a `vsadyn.Payload`.
        ConfigError
            Its link is not one of this model's.
        """
        if not isinstance(payload, Payload):
            raise TypeError(f"payload: expected a vsadyn.Payload, got {type(payload).__name__}")
        jid = payload.joint_index(int(self.pin_model.njoints) - 1) + 1
        out = self.replace(name=self.name if payload.mass == 0 else f"{self.name}+payload")
        if payload.mass > 0:
            out.pin_model.inertias[jid] = out.pin_model.inertias[jid] + pin.Inertia(
                payload.mass, np.asarray(payload.com, dtype=np.float64), np.zeros((3, 3)))
            out._data = out.pin_model.createData()
        return out

    # ------------------------------------------------------------ dynamics
    def _q(self, q: Any, name: str = "q") -> np.ndarray:
        a = np.asarray(q, dtype=np.float64)
        if a.shape != (self.nv,):
            raise DimensionError(f"{name}: expected shape ({self.nv},), got {a.shape}")
        return a

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q), shape (nj, nj) (link side only, no rotor)."""
        M = pin.crba(self.pin_model, self._data, self._q(q))
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q') such that C q' is the Coriolis/centrifugal torque and M' - 2C is skew."""
        return pin.computeCoriolisMatrix(self.pin_model, self._data, self._q(q), self._q(dq, "dq")).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q), shape (nj,)."""
        return pin.computeGeneralizedGravity(self.pin_model, self._data, self._q(q)).copy()

    def rnea(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Inverse dynamics M q'' + C q' + g (no friction), shape (nj,)."""
        return pin.rnea(self.pin_model, self._data, self._q(q), self._q(dq, "dq"), self._q(ddq, "ddq")).copy()

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                         payload: Payload | None = None) -> np.ndarray:
        """Inverse dynamics ``M q'' + C q' + g`` (no friction) along a trajectory, shape (..., nj) [N m].

        `inverse_dynamics` on this model's link dynamics, or on those of the
        model carrying ``payload`` (`with_payload`: gravity, inertia and
        Coriolis terms include it). Each sample equals `rnea` at that sample.

        Parameters
        ----------
        q, dq, ddq : ndarray, shape (..., nj)
            Link angle [rad], velocity [rad/s] and acceleration [rad/s^2], one row per sample.
        payload : vsadyn.Payload, optional
            A point-mass payload carried along the whole trajectory; None or a
            massless one: the model as it is.

        Returns
        -------
        ndarray, shape (..., nj)
            The joint torque [N m].
        """
        if payload is not None and not isinstance(payload, Payload):
            raise TypeError(f"payload: expected a vsadyn.Payload or None, got {type(payload).__name__}")
        if payload is None or payload.mass == 0.0:
            return inverse_dynamics(self.pin_model, q, dq, ddq, self._data)
        loaded = self.with_payload(payload)
        return inverse_dynamics(loaded.pin_model, q, dq, ddq, loaded._data)

    def nle(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Non-linear effects C q' + g, shape (nj,)."""
        return pin.nonLinearEffects(self.pin_model, self._data, self._q(q), self._q(dq, "dq")).copy()

    def stiffness(self, levels: Any) -> np.ndarray:
        """Spring stiffness [N m/rad] for stiffness levels (1..n_levels), shape of ``levels``.

        ``levels`` has shape (..., nj); raises `StiffnessLevelError` for a level
        outside the table (`vsadyn.recording.check_levels`) and `ConfigError`
        for a rigid-joint model (no table).
        """
        if self.stiffness_table is None:
            raise ConfigError(f"model {self.name!r} has rigid joints (no stiffness table); no stiffness to look up")
        lv = np.asarray(levels)
        if lv.shape[-1:] != (self.n_joints,):
            raise DimensionError(f"stiffness levels: expected shape (..., {self.n_joints}), got {lv.shape}")
        idx = check_levels(lv, self.n_levels, "stiffness levels").astype(np.int64) - 1
        return np.take_along_axis(
            np.broadcast_to(self.stiffness_table, lv.shape[:-1] + self.stiffness_table.shape),
            idx[..., None],
            axis=-1,
        )[..., 0]

    # --------------------------------------------------------------- files
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (URDF text, inertial parameters, actuators, friction)."""
        if not self.urdf:
            raise ConfigError(f"model {self.name!r} carries no URDF text, so it cannot be written; "
                              "build it with ArmModel.from_urdf to save it")
        return {
            "format": MODEL_FORMAT,
            "version": 1,
            "name": self.name,
            "urdf": self.urdf,
            "gravity": np.asarray(self.pin_model.gravity.linear).tolist(),
            "inertial_parameters": self.inertial_parameters().tolist(),
            "rotor_inertia": self.rotor_inertia.tolist(),
            "stiffness_table": None if self.stiffness_table is None else self.stiffness_table.tolist(),
            "motor_friction": self.motor_friction.to_dict(),
            "link_friction": self.link_friction.to_dict(),
            "switch_time": self.switch_time,
            **({} if self.joint_terms is None else {"joint_terms": self.joint_terms.to_dict()}),
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ArmModel":
        """The model described by `to_dict`; raises `DataFileError` for any other description."""
        if not isinstance(d, Mapping):
            raise DataFileError(f"expected a {MODEL_FORMAT} description (a JSON object), got {type(d).__name__}")
        if d.get("format") != MODEL_FORMAT or d.get("version") != 1:
            raise DataFileError(
                f"expected a {MODEL_FORMAT} version 1 description, got {d.get('format')!r} version {d.get('version')!r}"
            )
        try:
            model = pin.buildModelFromXML(d["urdf"])
            model.gravity.linear = np.asarray(d["gravity"], dtype=np.float64)
            n = model.nv
            arm = cls(
                pin_model=model,
                rotor_inertia=d["rotor_inertia"],
                stiffness_table=d["stiffness_table"],
                motor_friction=Friction.from_dict(d["motor_friction"], n),
                link_friction=Friction.from_dict(d["link_friction"], n),
                name=d.get("name", "model"),
                urdf=d["urdf"],
                switch_time=float(d.get("switch_time", 0.02)),
                info=dict(d.get("info", {})),
                joint_terms=None if d.get("joint_terms") is None else JointTerms.from_dict(d["joint_terms"], n),
            )
            return arm.with_inertial_parameters(np.asarray(d["inertial_parameters"]), check=False)
        except KeyError as exc:
            raise DataFileError(f"model description lacks the entry {exc}") from exc
        except (ConfigError, DimensionError, TypeError, ValueError, RuntimeError) as exc:
            if isinstance(exc, DataFileError):
                raise
            raise DataFileError(f"model description is invalid: {exc}") from exc

    def save_json(self, path: str | Path) -> Path:
        """Write the model as JSON, atomically."""
        return atomic_write_json(path, self.to_dict())

    @classmethod
    def load_json(cls, path: str | Path) -> "ArmModel":
        """Load a model written by `save_json`; raises `DataFileError` for a bad file."""
        p = Path(path)
        d = read_json(p, "model file")
        try:
            return cls.from_dict(d)
        except DataFileError as exc:
            raise DataFileError(f"{p}: {exc}") from exc

    def __repr__(self) -> str:
        return (
            f"ArmModel(name={self.name!r}, nj={self.n_joints}, B={self.rotor_inertia.round(4).tolist()}, "
            f"K_max={None if self.stiffness_table is None else self.stiffness_table[:, -1].round(1).tolist()})"
        )


@dataclass(frozen=True, eq=False)
class TorqueMap:
    """A per-joint map from a robot's own model torque and velocity to its measured torque.

    For a robot without a dynamic model of its own in this library (only the
    torque its controller logs, e.g. a commercial arm's ``tau_dyn``)::

        tau_hat_j = gain_j * ref_j + offset_j + tau_f,j(v_j) [+ tau_pos,j(q_j)]

    with ``ref`` the logged model torque (signal ``reference_signal``), ``v`` the
    velocity (``velocity_signal``), ``tau_f`` the `friction_law` and, where the
    map has one (``position`` not None), a position-dependent torque in the
    joint's own angle ``q`` (signal ``position_signal``), the Fourier series of
    `position_basis` (a cable's pull, a gravity the controller's model gets
    wrong). The map reads sample k only, hence is causal.
    `identification.fit_torque_map` fits it; `observers.TorqueMapResidual`
    turns it into a residual.

    Parameters
    ----------
    gain, offset : ndarray, shape (nj,)
        Dimensionless gain on ``ref`` and offset [units of the torque signal].
    friction : Friction
    torque_signal, reference_signal, velocity_signal : str
        Names of the signals (`Recording.signal`) the map reads.
    info : dict
        Provenance (fit statistics).
    position : ndarray, shape (nj, 1 + 2 n_harm), optional
        ``[c0, a1, b1, a2, b2, ...]`` per joint [units of the torque signal];
        None (the default): no position term, the map reads no angle.
    position_signal : str
        The angle the position term reads [rad] (``"q"``).
    """

    gain: np.ndarray
    offset: np.ndarray
    friction: Friction
    torque_signal: str = "tau_m"
    reference_signal: str = "tau_dyn"
    velocity_signal: str = "dq"
    info: dict = field(default_factory=dict, compare=False)
    position: np.ndarray | None = None
    position_signal: str = "q"

    def __post_init__(self) -> None:
        if not isinstance(self.friction, Friction):
            raise TypeError(f"friction: expected a vsadyn.Friction, got {type(self.friction).__name__}")
        n = self.friction.n_joints
        object.__setattr__(self, "gain", _vec("gain", self.gain, n))
        object.__setattr__(self, "offset", _vec("offset", self.offset, n))
        if self.position is not None:
            pos = np.asarray(self.position, dtype=np.float64)
            if pos.ndim != 2 or pos.shape[0] != n or pos.shape[1] % 2 != 1:
                raise DimensionError(f"position: expected shape ({n}, 1 + 2 n_harm), got {pos.shape}")
            object.__setattr__(self, "position", _opt_array("position", pos, pos.shape))

    @property
    def n_joints(self) -> int:
        return self.friction.n_joints

    @property
    def signals(self) -> tuple[str, ...]:
        """The signals the map reads: torque, reference, velocity and, with a position term, the angle."""
        base = (self.torque_signal, self.reference_signal, self.velocity_signal)
        return base if self.position is None else base + (self.position_signal,)

    def predict(self, reference: np.ndarray, velocity: np.ndarray, angle: np.ndarray | None = None) -> np.ndarray:
        """Predicted torque, shape (..., nj), from the reference torque and velocity (shape (..., nj)).

        Parameters
        ----------
        reference, velocity : ndarray, shape (..., nj)
            The reference torque and the velocity [rad/s].
        angle : ndarray, shape (..., nj), optional
            The angle [rad] the position term reads (required with one, ignored without).
        """
        ref = np.asarray(reference, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        out = self.gain * ref + self.offset + self.friction.torque(v)
        if self.position is None:
            return out
        if angle is None:
            raise ConfigError(f"TorqueMap.predict: the map's position term needs the angle "
                              f"({self.position_signal!r}), got None")
        return out + position_torque(self.position, angle)

    def to_dict(self) -> dict[str, Any]:
        d = {"format": TORQUE_MAP_FORMAT, "version": 1, "gain": self.gain.tolist(), "offset": self.offset.tolist(),
             "friction": self.friction.to_dict(), "torque_signal": self.torque_signal,
             "reference_signal": self.reference_signal, "velocity_signal": self.velocity_signal,
             "info": self.info}
        if self.position is not None:  # version 2: the position term (a map without one stays version 1)
            d.update(version=2, position=self.position.tolist(), position_signal=self.position_signal)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TorqueMap":
        if not isinstance(d, Mapping) or d.get("format") != TORQUE_MAP_FORMAT or d.get("version") not in (1, 2):
            raise DataFileError(f"expected a {TORQUE_MAP_FORMAT} version 1 or 2 description")
        try:
            n = len(d["gain"])
            extra = {}
            if d["version"] == 2:
                extra = {"position": d["position"], "position_signal": d["position_signal"]}
            return cls(gain=d["gain"], offset=d["offset"], friction=Friction.from_dict(d["friction"], n),
                       torque_signal=d["torque_signal"], reference_signal=d["reference_signal"],
                       velocity_signal=d["velocity_signal"], info=dict(d.get("info", {})), **extra)
        except (KeyError, TypeError, ValueError) as exc:
            raise DataFileError(f"torque map description is invalid: {exc}") from exc


def _read_urdf_text(urdf: str | Path) -> str:
    s = str(urdf)
    if s.lstrip().startswith("<"):
        return s
    p = Path(s)
    if not p.is_file():
        raise DataFileError(f"URDF {p}: no such file")
    return p.read_text()
