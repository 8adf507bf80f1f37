"""Contact with a human body region: a mass-spring-damper after ISO/TS 15066, Annex A.

The second contact model of the simulator (the first, `vsadyn.sim.contact`, is
the paper's operator push with a prescribed force profile). Here the force
comes from the robot's motion and the body's impedance, so whatever the robot
does after a detection changes it.

The body region is a point-like mass at ``b`` in the arm's plane; the link is
the segment from its joint ``o(q)`` along ``u(q)``, with left normal ``n(q)``.
The link hits the body from the side ``sigma`` (+1 / -1: the body lies on the
link's ``sigma n`` side before the impact). With the body's distance from the
link's line and along it::

    delta = -sigma n . (b - o)         (penetration; > 0 once the link's line has passed the body)
    s     =  u . (b - o)               (where on the link it touches)
    f     =  max(0, k delta (1 + 3/2 alpha delta'))  while in contact, else 0

Contact needs ``0 <= s <= length`` (a body beyond the link's end slips off it)
and ``0 < delta < thickness``: the link is a bar, and a body more than its
thickness behind the face is behind the bar, not in it. ``delta' = sigma n . (v_c - b')`` with ``v_c = J_c(q, s) q'`` the velocity of the
link's point at ``s``. The force pushes the body along ``sigma n`` and the
link back: ``tau_ext = -f J_c(q, s)^T sigma n``. As the link turns, its normal
turns with it and the contact point slides along the link, so the force stays
normal to the link. ``delta`` is a function of the configuration, so without
damping the contact is conservative: the energy stored is ``k delta^2 / 2``.
A **transient** contact leaves the body free, ``m b'' = f sigma n`` (its
effective mass, pushed away); a **clamped** one holds it where it is (backed
by a wall: quasi-static, the skin's spring alone). The damping is Hunt and
Crossley's, proportional to the penetration, so the force starts from zero at
first touch (a linear damper would jump to ``c v`` at contact); ``alpha``
[s/m] is an assumption (the standard gives no damping; ``alpha v`` is about
one minus the coefficient of restitution at impact speed ``v``).

The values of `ISO_TS_15066` are those of ISO/TS 15066:2016, Annex A: the
effective spring constant and effective mass of each body region (Table A.3),
and the maximum permissible quasi-static contact force (Table A.2); the
permissible force of a transient contact is twice the quasi-static one
(the standard's transient multiplier; the skull, forehead and face are not
listed, as transient contact with the head is to be avoided altogether).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import ConfigError
from .integrator import rk4_step

__all__ = ["ISO_TS_15066", "CONTACTS", "BodyRegion", "body_region", "contact_point", "contact_jacobian",
           "link_normal", "link_contact"]

#: body regions (ISO/TS 15066:2016, Annex A): effective mass [kg], effective spring constant [N/m],
#: maximum permissible quasi-static force [N]
ISO_TS_15066: dict[str, dict[str, float]] = {
    "hand": {"mass": 0.6, "stiffness": 75_000.0, "quasi_static_N": 140.0},  # hands and fingers
    "lower_arm": {"mass": 2.0, "stiffness": 40_000.0, "quasi_static_N": 160.0},  # lower arms, wrist joints
    "upper_arm": {"mass": 3.0, "stiffness": 30_000.0, "quasi_static_N": 150.0},  # upper arms, elbow joints
    "chest": {"mass": 40.0, "stiffness": 25_000.0, "quasi_static_N": 140.0},
    "abdomen": {"mass": 40.0, "stiffness": 10_000.0, "quasi_static_N": 110.0},
    "pelvis": {"mass": 40.0, "stiffness": 25_000.0, "quasi_static_N": 180.0},
    "back_shoulders": {"mass": 40.0, "stiffness": 35_000.0, "quasi_static_N": 210.0},
    "thigh": {"mass": 75.0, "stiffness": 50_000.0, "quasi_static_N": 220.0},  # thighs and knees
    "lower_leg": {"mass": 75.0, "stiffness": 60_000.0, "quasi_static_N": 130.0},
}
#: the standard's factor from the quasi-static to the transient permissible force
TRANSIENT_FACTOR = 2.0
#: "transient": the body is free (its effective mass is pushed away); "clamped": backed by a wall
CONTACTS = ("transient", "clamped")


@dataclass(frozen=True)
class BodyRegion:
    """One body region in one kind of contact.

    Parameters
    ----------
    name : str
    mass : float
        Effective mass [kg] (unused when clamped: the wall holds the body).
    stiffness : float
        Effective spring constant [N/m].
    alpha : float
        Hunt-Crossley damping factor [s/m] (>= 0).
    quasi_static_N : float
        Maximum permissible quasi-static force [N].
    contact : {"transient", "clamped"}
    """

    name: str
    mass: float
    stiffness: float
    alpha: float
    quasi_static_N: float
    contact: str = "transient"

    def __post_init__(self) -> None:
        if self.contact not in CONTACTS:
            raise ConfigError(f"body contact: expected one of {list(CONTACTS)}, got {self.contact!r}")
        for key in ("mass", "stiffness", "quasi_static_N"):
            v = getattr(self, key)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"body region {self.name!r}: {key} expected > 0, got {v!r}")
        if not (np.isfinite(self.alpha) and self.alpha >= 0):
            raise ConfigError(f"body region {self.name!r}: alpha expected >= 0 s/m, got {self.alpha!r}")

    @property
    def clamped(self) -> bool:
        return self.contact == "clamped"

    @property
    def permissible_N(self) -> float:
        """The permissible force of this contact [N]: quasi-static when clamped, twice that when transient."""
        return self.quasi_static_N * (1.0 if self.clamped else TRANSIENT_FACTOR)

    @property
    def natural_frequency(self) -> float:
        """``sqrt(k / m)`` [rad/s] of the body on its skin spring."""
        return float(np.sqrt(self.stiffness / self.mass))

    def force(self, pen: np.ndarray, dpen: np.ndarray) -> np.ndarray:
        """The force [N] the body feels at penetration ``pen`` [m] and its rate ``dpen`` [m/s]:
        ``max(0, k pen (1 + 3/2 alpha pen'))`` in contact (``pen > 0``), else 0 (the skin never pulls)."""
        pen = np.asarray(pen, dtype=np.float64)
        kp = self.stiffness * pen
        if self.alpha:
            kp = kp * (1.0 + (1.5 * self.alpha) * np.asarray(dpen))
        return np.where(pen > 0, np.maximum(kp, 0.0), 0.0)

    def free_vibration(self, x0: float, v0: float, duration: float, rate: float = 20000.0,
                       bilateral: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The body's mass on its skin against a fixed surface from compression ``x0`` [m] and velocity
        ``v0`` [m/s] (toward the surface when positive); fixed-step RK4 (`vsadyn.sim.integrator.rk4_step`)
        at ``rate`` [Hz]. ``bilateral``: held in contact, ``m x'' = -k x (1 + 3/2 alpha x')``; else the
        contact law `force` (the mass leaves the surface). Returns the times [s] and the compressions [m]."""
        if not (duration > 0 and rate > 0):
            raise ConfigError(f"free_vibration: expected duration > 0 and rate > 0, got {duration}, {rate}")
        n = int(round(duration * rate))
        h = 1.0 / rate
        k, a, m = self.stiffness, 1.5 * self.alpha, self.mass
        if bilateral:
            f = lambda y: np.array([y[1], -k * y[0] * (1.0 + a * y[1]) / m])
        else:
            f = lambda y: np.array([y[1], -float(self.force(y[0], y[1])) / m])
        y = np.array([float(x0), float(v0)])
        xs = np.empty(n + 1)
        xs[0] = y[0]
        for i in range(n):
            y = rk4_step(f, y, h)
            xs[i + 1] = y[0]
        return np.arange(n + 1) * h, xs

    @property
    def key(self) -> str:
        """``name/contact``, e.g. ``hand/clamped``."""
        return f"{self.name}/{self.contact}"


def body_region(name: str, contact: str = "transient", alpha: float = 0.2,
                table: Mapping[str, Mapping[str, float]] | None = None) -> BodyRegion:
    """The `BodyRegion` ``name`` of ``table`` (default `ISO_TS_15066`) in a ``contact``.

    ``alpha`` (Hunt-Crossley damping [s/m]) is an assumption of this library (ISO/TS 15066 gives none).

    Parameters
    ----------
    name : str
        A region of ``table`` (e.g. ``"hand"``, ``"chest"``).
    contact : {"transient", "clamped"}
        Free body (twice the quasi-static limit permitted) or backed by a wall.
    alpha : float
        Hunt-Crossley damping factor [s/m].
    table : mapping, optional
        Regions by name, each with ``mass`` [kg], ``stiffness`` [N/m] and the quasi-static force [N].

    Returns
    -------
    BodyRegion
    """
    tab = ISO_TS_15066 if table is None else table
    if name not in tab:
        raise ConfigError(f"body region: expected one of {sorted(tab)}, got {name!r}")
    v = copy.deepcopy(dict(tab[name]))
    return BodyRegion(name=name, mass=float(v["mass"]), stiffness=float(v["stiffness"]),
                      alpha=float(alpha), quasi_static_N=float(v["quasi_static_N"]), contact=contact)


# ----------------------------------------------------------- kinematics
def contact_point(q: np.ndarray, link: np.ndarray, s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Position [m] of the point at distance ``s`` from the joint of ``link`` (0 or 1), shape (2, ...).

    ``q`` has shape (2, ...) (joint first); ``a`` is joint 2's position in link 1's frame.
    """
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    q12 = q[0] + q[1]
    c12, s12 = np.cos(q12), np.sin(q12)
    on2 = (np.asarray(link) == 1).astype(np.float64)
    px = on2 * (a[0] * c1 - a[1] * s1) + s * np.where(on2 > 0, c12, c1)
    py = on2 * (a[0] * s1 + a[1] * c1) + s * np.where(on2 > 0, s12, s1)
    return np.stack([px, py])


def contact_jacobian(q: np.ndarray, link: np.ndarray, s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``J_c(q)`` of `contact_point`, shape (2 [x, y], 2 [joint], ...)."""
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    q12 = q[0] + q[1]
    c12, s12 = np.cos(q12), np.sin(q12)
    on2 = (np.asarray(link) == 1).astype(np.float64)
    # link 1: s [-sin q1, cos q1], 0; link 2: d(R(q1) a)/dq1 + s [-sin q12, cos q12], s [-sin q12, cos q12]
    jx2 = -s * s12
    jy2 = s * c12
    jx1 = np.where(on2 > 0, -(a[0] * s1 + a[1] * c1) + jx2, -s * s1)
    jy1 = np.where(on2 > 0, (a[0] * c1 - a[1] * s1) + jy2, s * c1)
    return np.stack([np.stack([jx1, on2 * jx2]), np.stack([jy1, on2 * jy2])])


def link_normal(q: np.ndarray, link: np.ndarray) -> np.ndarray:
    """The left normal of ``link`` (0 or 1) in the base frame, shape (2, ...)."""
    ang = np.where(np.asarray(link) == 1, q[0] + q[1], q[0])
    return np.stack([-np.sin(ang), np.cos(ang)])


def link_contact(q: np.ndarray, dq: np.ndarray, link: np.ndarray, side: np.ndarray, body: np.ndarray,
                 body_velocity: np.ndarray, a: np.ndarray, lengths: tuple[float, float],
                 thickness: float = np.inf) -> tuple:
    """The contact of point bodies with links (see the module docstring), batched over the last axis.

    Parameters
    ----------
    q, dq : ndarray, shape (2, B)
        Link angles [rad] and velocities [rad/s].
    link : ndarray of int, shape (B,)
        The link that hits (0 or 1).
    side : ndarray, shape (B,)
        ``sigma``, +1 / -1.
    body, body_velocity : ndarray, shape (2, B)
        The bodies' positions [m] and velocities [m/s].
    a : ndarray, shape (2,)
        Joint 2's position in link 1's frame [m].
    lengths : (l1, l2)
        The links' lengths [m] (a body beyond a link's end is not touched).
    thickness : float
        The links' thickness [m] (a body deeper behind the face is not touched).

    Returns
    -------
    pen, dpen : ndarray, shape (B,)
        Penetration [m] (negative out of contact, beyond the link's ends or behind it) and its rate [m/s].
    s : ndarray, shape (B,)
        Where on the link the body lies [m from the link's joint].
    J : ndarray, shape (2, 2, B)
        The contact Jacobian at ``s``.
    normal : ndarray, shape (2, B)
        ``sigma n``: the direction in which the link pushes the body.
    """
    link = np.asarray(link)
    on2 = (link == 1).astype(np.float64)
    phi = q[0] + on2 * q[1]
    u = np.stack([np.cos(phi), np.sin(phi)])
    normal = np.asarray(side, dtype=np.float64) * np.stack([-u[1], u[0]])
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    o = on2 * np.stack([a[0] * c1 - a[1] * s1, a[0] * s1 + a[1] * c1])
    rel = body - o
    s = np.sum(u * rel, axis=0)
    length = np.where(on2 > 0, lengths[1], lengths[0])
    pen = -np.sum(normal * rel, axis=0)
    pen = np.where((s >= 0) & (s <= length) & (pen < thickness), pen, -1.0)
    J = contact_jacobian(q, link, s, a)
    vc = np.einsum("xjb,jb->xb", J, dq)
    dpen = np.sum(normal * (vc - body_velocity), axis=0)
    return pen, dpen, s, J, normal
