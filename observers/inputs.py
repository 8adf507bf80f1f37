"""What an observer reads from the robot: the measured momentum ``z`` and the known torque ``u``.

Every observer of this package estimates the external torque from::

    z' = u + tau_ext

with, on the **link side** (a robot that reports the joint torque tau_J)::

    z = M(q) q'
    u = s(level) tau_J + C(q, q')^T q' - g(q) - tau_f,link(q')

and on the **motor side** (total momentum, for a robot that reports motor
current but no joint torque; ``B`` the link-referred rotor inertia)::

    z = M(q) q' + B theta'
    u = tau_m + C(q, q')^T q' - g(q) - tau_f,link(q') - tau_f,motor(theta')

The motor-side form adds the link and motor equations of the elastic joint so
that the spring torque cancels; it needs the motor friction, which is what
friction identification buys.

**Stiffness rescaling.** A DVSA reports ``tau_J = K_reported(level) (theta - q)``
with the data-sheet stiffness. When the observer's model carries another
stiffness table (an identified one), the joint torque actually transmitted is
``K_model(level) / K_reported(level) * tau_J``; with ``rescale_tau_J=True``
(the default) the observer applies this factor ``s(level)`` per joint and
level, which is 1 when the tables agree. The reported table defaults to the
data-sheet table of `vsadyn.DEFAULT_CONFIG` when its shape matches the model,
else to the model's own table (no rescaling).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vsadyn.config import DEFAULT_CONFIG
from vsadyn.errors import ConfigError, DataFileError, DimensionError
from vsadyn.recording import N_LEVELS, Recording, Sample, check_levels

from .dynamics import as_arm_model, friction_scalar, link_dynamics

__all__ = ["ObserverInputs", "SIDES"]

SIDES = ("link", "motor")


def _fric_scalar(v: float, fc: float, fv: float, fs: float, vs: float, vsm: float) -> float:
    if fs != 0.0:
        x = v / vs
        return (fc + fs * math.exp(-x * x)) * math.tanh(v / vsm) + fv * v
    return fc * math.tanh(v / vsm) + fv * v


class ObserverInputs:
    """Computes ``(z, u)`` of the module docstring from recordings (batched) or samples (one at a time).

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
        The model the observer trusts (nominal, identified or true).
    side : {"link", "motor"}
        Which equations to use (see the module docstring).
    friction : bool
        Subtract the model's friction (link side: link friction; motor side:
        link and motor friction). False ignores friction (to measure what
        identifying it buys).
    rescale_tau_J : bool
        Rescale the reported joint torque by ``K_model / K_reported`` (link side).
    reported_stiffness : array_like, shape (nj, 4), optional
        The stiffness table the robot uses to report tau_J [N m/rad].
    closed_form : bool or None
        Passed to `observers.dynamics.link_dynamics`.
    """

    def __init__(
        self,
        model: Any,
        side: str = "link",
        friction: bool = True,
        rescale_tau_J: bool = True,
        reported_stiffness: Any = None,
        closed_form: bool | None = None,
    ) -> None:
        if side not in SIDES:
            raise ConfigError(f"side: expected one of {SIDES}, got {side!r}")
        self.model = as_arm_model(model)
        self.side = side
        self.friction = bool(friction)
        self.dyn = link_dynamics(self.model, closed_form)
        self.nj = self.dyn.nj
        nj = self.nj
        K = self.model.stiffness_table
        if reported_stiffness is None:
            default = np.asarray(DEFAULT_CONFIG["actuator"]["stiffness"], dtype=np.float64)
            reported = default if default.shape == K.shape else K
        else:
            reported = np.asarray(reported_stiffness, dtype=np.float64)
            if reported.shape != (nj, N_LEVELS):
                raise DimensionError(f"reported_stiffness: expected shape ({nj}, {N_LEVELS}), got {reported.shape}")
            if np.any(reported <= 0) or not np.all(np.isfinite(reported)):
                raise ConfigError("reported_stiffness: expected positive finite stiffness values")
        ratio = K / reported
        self.tau_J_scale = ratio  # (nj, 4)
        self.rescale = bool(rescale_tau_J) and side == "link" and not np.all(ratio == 1.0)
        self._ratio_rows = [list(map(float, ratio[j])) for j in range(nj)]
        self._lf = friction_scalar(self.model.link_friction)
        self._mf = friction_scalar(self.model.motor_friction)
        self._B = [float(b) for b in self.model.rotor_inertia]
        self.fast = self.dyn.closed_form
        if side == "link":
            self.needed = ("q", "dq", "tau_J") + (("stiffness_level",) if self.rescale else ())
        else:
            self.needed = ("q", "dq", "dtheta", "tau_m")

    @property
    def torque_signal(self) -> str:
        """Name of the measured torque this side reads (``"tau_J"`` or ``"tau_m"``)."""
        return "tau_J" if self.side == "link" else "tau_m"

    # ------------------------------------------------------------ batched
    def batch(self, rec: Recording) -> tuple[np.ndarray, np.ndarray]:
        """``(z, u)`` for every sample of ``rec``, both shape (N, nj)."""
        if rec.n_joints != self.nj:
            raise DimensionError(f"q: expected shape (N, {self.nj}), got {rec.q.shape}")
        for name in self.needed:
            if getattr(rec, name) is None:
                raise DataFileError(
                    f"recording {rec.meta.get('name', '?')!r} has no signal {name!r}, "
                    f"which the {self.side}-side observer needs"
                )
        q, dq = rec.q, rec.dq
        z, beta = self.dyn.momentum_batch(q, dq)
        u = beta
        if self.friction:
            u = u - self.model.link_friction.torque(dq)
        if self.side == "link":
            tau = rec.tau_J
            if self.rescale:
                tau = tau * self._scale_batch(rec.stiffness_level.astype(np.int64) - 1)
            u = u + tau
        else:
            z = z + rec.dtheta * self.model.rotor_inertia
            u = u + rec.tau_m
            if self.friction:
                u = u - self.model.motor_friction.torque(rec.dtheta)
        return z, u

    def _scale_batch(self, lv0: np.ndarray) -> np.ndarray:
        """Per-sample rescaling factors, shape (N, nj), from 0-based levels."""
        out = np.empty(lv0.shape)
        for j in range(self.nj):
            out[:, j] = self.tau_J_scale[j][lv0[:, j]]
        return out

    # ------------------------------------------------------------- scalar
    def step(self, s: Sample) -> tuple[Any, Any] | None:
        """``(z, u)`` at one sample, or None for a dropped sample.

        A sample is dropped when ``s.valid`` is False, a signal this side
        needs is missing (None), a value is non-finite, or a stiffness level
        is outside 1..4. For the two-link closed form ``z`` and ``u`` are
        tuples of floats, else arrays of shape (nj,).
        """
        if not s.valid:
            return None
        if self.side == "link":
            q, dq, tau = s.q, s.dq, s.tau_J
            dth = None
        else:
            q, dq, tau, dth = s.q, s.dq, s.tau_m, s.dtheta
            if dth is None:
                return None
        if q is None or dq is None or tau is None:
            return None
        if self.fast:
            return self._step2(q.tolist(), dq.tolist(), tau.tolist(), None if dth is None else dth.tolist(),
                               s.stiffness_level)
        return self._step_generic(q, dq, tau, dth, s.stiffness_level)

    def _step2(self, q, dq, tau, dth, lv) -> tuple[Any, Any] | None:
        if len(q) != 2 or len(dq) != 2 or len(tau) != 2:
            return None
        chk = q[0] + q[1] + dq[0] + dq[1] + tau[0] + tau[1]
        if dth is not None:
            if len(dth) != 2:
                return None
            chk += dth[0] + dth[1]
        if not math.isfinite(chk):
            return None
        t0, t1 = tau
        if self.rescale:
            if lv is None:
                return None
            l0, l1 = int(lv[0]), int(lv[1])
            if not (1 <= l0 <= N_LEVELS and 1 <= l1 <= N_LEVELS):
                return None
            t0 *= self._ratio_rows[0][l0 - 1]
            t1 *= self._ratio_rows[1][l1 - 1]
        (z0, z1), (b0, b1) = self.dyn.momentum_step(q, dq)
        u0, u1 = b0 + t0, b1 + t1
        if self.friction:
            u0 -= _fric_scalar(dq[0], *self._lf[0])
            u1 -= _fric_scalar(dq[1], *self._lf[1])
        if dth is not None:
            z0 += self._B[0] * dth[0]
            z1 += self._B[1] * dth[1]
            if self.friction:
                u0 -= _fric_scalar(dth[0], *self._mf[0])
                u1 -= _fric_scalar(dth[1], *self._mf[1])
        return (z0, z1), (u0, u1)

    def _step_generic(self, q, dq, tau, dth, lv) -> tuple[np.ndarray, np.ndarray] | None:
        arrs = [np.asarray(a, dtype=np.float64) for a in (q, dq, tau) + (() if dth is None else (dth,))]
        if any(a.shape != (self.nj,) for a in arrs) or not all(np.all(np.isfinite(a)) for a in arrs):
            return None
        q, dq, tau = arrs[:3]
        if self.rescale:
            if lv is None:
                return None
            try:
                lv0 = check_levels(np.asarray(lv)).astype(np.int64) - 1
            except ValueError:
                return None
            if lv0.shape != (self.nj,):
                return None
            tau = tau * self.tau_J_scale[np.arange(self.nj), lv0]
        z, beta = self.dyn.momentum_step(q, dq)
        u = beta + tau
        if self.friction:
            u = u - self.model.link_friction.torque(dq)
        if dth is not None:
            z = z + self.model.rotor_inertia * arrs[3]
            if self.friction:
                u = u - self.model.motor_friction.torque(arrs[3])
        return z, u
