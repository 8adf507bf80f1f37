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

**Stiffness rescaling** (series-elastic joints only, and only when asked). A
DVSA reports ``tau_J = K_reported(level) (theta - q)`` with the data-sheet
stiffness. When the observer's model carries another stiffness table (an
identified one), the joint torque actually transmitted is ``K_model(level) /
K_reported(level) * tau_J``. Given ``reported_stiffness`` (the table the robot
reports with), the observer applies this factor ``s(level)`` per joint and
level and reads the recording's ``stiffness_level``. Without it, ``tau_J`` is
used as it is: the library never assumes a robot's table, so a plain
``pinocchio.Model`` (or any model without a stiffness table) means "tau_J is
the joint torque".

**Identified joint terms** (`vsadyn.JointTerms`, ``model.joint_terms``). A
position-dependent torque ``tau_pos(q)`` is taken off ``u`` beside ``g(q)``
(both sides); on the link side the spring's torque beyond ``K_model d``
(a cubic term, a deflection hysteresis, a lost motion) is added, with the
deflection read from the report, ``d = tau_J / K_reported(level)`` (the
model's own table without ``reported_stiffness``), and its rate ``theta' -
q'`` where a hysteresis needs it. A model without terms is read as before.

**Declared payload.** A recording (or sample) that carries the payload its
robot declares (``payload_mass``, ``payload_com``: `vsadyn.payload`) is read
with the model carrying that payload on its last link
(`vsadyn.ArmModel.with_payload`): ``M``, ``C`` and ``g`` above include it, and
change at the logged grasp and release events. A recording without a
declaration, or a declared mass of 0, uses the model as it is.

**Which payload** (``payload``). ``"declared"`` (the default) reads the
declaration as above; ``"none"`` ignores any payload (the model as it is);
``"true"`` reads the recording's **true** payload (``payload_mass_true``,
``payload_com_true``: ground truth, known to a simulation or a weighed load)
in the same way. A sample carries the true payload only when a recording's
``sample(k, truth=True)`` made it, so a detector reading it streams with
``needs_truth``. A recording that declares a payload but carries no true one
is refused (`SignalError`), and such a streamed sample is dropped; a
recording with neither uses the model as it is.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vsadyn.detector import require_signals
from vsadyn.errors import ConfigError, DimensionError, SignalError, StiffnessLevelError
from vsadyn.model import friction_law
from vsadyn.payload import Payload, payload_runs
from vsadyn.recording import Recording, Sample, check_levels

from .dynamics import LinkDynamics, as_arm_model, link_dynamics

__all__ = ["ObserverInputs", "PAYLOADS", "SIDES"]

SIDES = ("link", "motor")
#: which payload an observer reads of each recording or sample (see the module docstring)
PAYLOADS = ("declared", "true", "none")


def _fric_scalar(v: float, fc: float, fv: float, fs: float, vs: float, vsm: float) -> float:
    return friction_law(v, fc, fv, fs, vs, vsm, exp=math.exp, tanh=math.tanh)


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
    reported_stiffness : array_like, shape (nj, n_levels), optional
        The stiffness table the robot uses to report tau_J [N m/rad]; given,
        the link side rescales tau_J by ``K_model / K_reported`` (the model
        must have a stiffness table of the same shape). None: no rescaling.
    closed_form : bool or None
        Passed to `observers.dynamics.link_dynamics`.
    declared_payload : bool
        Read the payload a recording declares (see the module docstring); False
        ignores it (the model as it is, whatever the robot declares): the same
        as ``payload="none"``.
    payload : {"declared", "true", "none"}, optional
        Which payload to read (`PAYLOADS`, the module docstring); None: ``"declared"``,
        or ``"none"`` with ``declared_payload=False``.

    Attributes
    ----------
    payload : str
        The payload read (one of `PAYLOADS`).
    declared_payload : bool
        Whether it is the declared one.
    """

    def __init__(
        self,
        model: Any,
        side: str = "link",
        friction: bool = True,
        reported_stiffness: Any = None,
        closed_form: bool | None = None,
        declared_payload: bool = True,
        payload: str | None = None,
    ) -> None:
        if side not in SIDES:
            raise ConfigError(f"side: expected one of {SIDES}, got {side!r}")
        if payload is None:
            payload = "declared" if declared_payload else "none"
        elif payload not in PAYLOADS:
            raise ConfigError(f"payload: expected one of {PAYLOADS}, got {payload!r}")
        elif not declared_payload and payload != "none":
            raise ConfigError(f"payload={payload!r} with declared_payload=False: contradictory (declared_payload="
                              "False is payload='none')")
        self.model = as_arm_model(model)
        self.side = side
        self.friction = bool(friction)
        self.dyn = link_dynamics(self.model, closed_form)
        self.nj = self.dyn.nj
        self.payload = payload
        self.declared_payload = payload == "declared"
        self._truth = payload == "true"
        self._with_payload: dict[Payload, LinkDynamics] = {}  # the dynamics of each payload seen
        self._last_payload: tuple | None = None  # (mass, com) of the last streamed sample and its dynamics
        nj = self.nj
        self.rescale = reported_stiffness is not None and side == "link"
        if reported_stiffness is not None:
            K = self.model.stiffness_table
            if K is None:
                raise ConfigError(f"reported_stiffness: given, but the model {self.model.name!r} has no stiffness "
                                  "table to rescale tau_J with (rigid joints use tau_J as it is)")
            reported = np.asarray(reported_stiffness, dtype=np.float64)
            if reported.shape != K.shape:
                raise DimensionError(f"reported_stiffness: expected shape {K.shape} (the model's stiffness table), "
                                     f"got {reported.shape}")
            if np.any(reported <= 0) or not np.all(np.isfinite(reported)):
                raise ConfigError("reported_stiffness: expected positive finite stiffness values")
            ratio = K / reported
        else:
            ratio = None
        self.tau_J_scale = ratio  # (nj, n_levels) or None
        self.n_levels = 0 if ratio is None else int(ratio.shape[1])
        self._levels = range(1, self.n_levels + 1)
        self._ratio_rows = None if ratio is None else [list(map(float, ratio[j])) for j in range(nj)]
        self.terms = self.model.joint_terms
        self._spring = self.terms is not None and self.terms.spring_terms and side == "link"
        if self._spring:
            if self.model.stiffness_table is None:
                raise ConfigError(f"model {self.model.name!r}: spring terms without a stiffness table")
            self._K_rep = (np.asarray(reported_stiffness, dtype=np.float64) if reported_stiffness is not None
                           else self.model.stiffness_table)
        self._lf = self.model.link_friction.joint_params()
        self._mf = self.model.motor_friction.joint_params()
        self._B = [float(b) for b in self.model.rotor_inertia]
        self.fast = self.dyn.closed_form
        if side == "link":
            self.needed = ("q", "dq", "tau_J") + (("stiffness_level",) if self.rescale or self._spring else ())
            if self._spring and self.terms.needs_rate:
                self.needed = self.needed + ("dtheta",)
        else:
            self.needed = ("q", "dq", "dtheta", "tau_m")

    def dynamics_for(self, payload: Payload | None) -> LinkDynamics:
        """The link dynamics of the model carrying ``payload`` (the model's own for None or a massless one)."""
        if payload is None or payload.mass == 0.0:
            return self.dyn
        d = self._with_payload.get(payload)
        if d is None:
            d = link_dynamics(self.model.with_payload(payload), self.dyn.closed_form)
            self._with_payload[payload] = d
        return d

    def _sample_dynamics(self, s: Sample) -> LinkDynamics | None:
        """The dynamics for a sample's payload (`payload`); None for an unusable one (a dropped sample)."""
        if self.payload == "none":
            return self.dyn
        if self._truth:
            m, c = s.payload_mass_true, s.payload_com_true
            if m is None:  # no truth: a payload declared without it is unusable (the batch refuses it)
                return None if s.payload_mass is not None else self.dyn
        else:
            m, c = s.payload_mass, s.payload_com
        if m is None:
            return self.dyn
        if c is None:
            return None
        key = (m, tuple(np.asarray(c, dtype=np.float64).tolist()))
        last = self._last_payload
        if last is not None and last[0] == key:
            return last[1]
        try:
            d = self.dynamics_for(Payload(m, key[1]))
        except (ConfigError, DimensionError, TypeError, ValueError):
            return None
        self._last_payload = (key, d)
        return d

    @property
    def torque_signal(self) -> str:
        """Name of the measured torque this side reads (``"tau_J"`` or ``"tau_m"``)."""
        return "tau_J" if self.side == "link" else "tau_m"

    # ------------------------------------------------------------ batched
    def batch(self, rec: Recording) -> tuple[np.ndarray, np.ndarray]:
        """``(z, u)`` for every sample of ``rec``, both shape (N, nj)."""
        if not isinstance(rec, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
        if rec.n_joints != self.nj:
            raise DimensionError(f"q: expected shape (N, {self.nj}), got {rec.q.shape}")
        require_signals(rec, self.needed, f"the {self.side}-side observer")
        q, dq = rec.q, rec.dq
        runs = self._payload_runs(rec)
        if runs is None or all(p.mass == 0.0 for _, _, p in runs):
            z, beta = self.dyn.momentum_batch(q, dq)
        else:  # one model per stretch of one declared payload
            z, beta = np.empty_like(q), np.empty_like(q)
            for a, b, p in runs:
                z[a:b], beta[a:b] = self.dynamics_for(p).momentum_batch(q[a:b], dq[a:b])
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
        if self.terms is not None:
            u = u + self._terms(q, rec.tau_J if self._spring else None,
                                None if not self._spring else rec.stiffness_level,
                                rec.dtheta - dq if self._spring and self.terms.needs_rate else None)
        return z, u

    def _payload_runs(self, rec: Recording) -> list | None:
        """The stretches of one payload of ``rec`` that this observer reads (`payload`); None: the model as it is."""
        if self.payload == "none":
            return None
        runs = payload_runs(rec, truth=self._truth)
        if runs is None and self._truth and rec.payload_mass is not None:
            raise SignalError(f"recording {rec.meta.get('name', '?')!r} declares a payload but carries no true one "
                              "(payload_mass_true, payload_com_true), which the observer with payload='true' reads")
        return runs

    def _terms(self, q, tau_J, level, dd) -> np.ndarray:
        """The joint terms' part of ``u``: ``-tau_pos(q)`` plus, on the link side, the spring's extra torque."""
        out = -self.terms.position_torque(q)
        if self._spring:
            lv = np.asarray(level).astype(np.int64)
            if np.any(lv < 1) or np.any(lv > self._K_rep.shape[1]):
                raise StiffnessLevelError(f"stiffness_level: expected integer levels 1..{self._K_rep.shape[1]}")
            idx = lv - 1
            cols = np.arange(self.nj)
            d = np.asarray(tau_J, dtype=np.float64) / self._K_rep[cols, idx]
            out = out + self.terms.spring_extra(d, self.model.stiffness_table[cols, idx], lv, dd)
        return out

    def _scale_batch(self, lv0: np.ndarray) -> np.ndarray:
        """Per-sample rescaling factors, shape (N, nj), from 0-based levels."""
        if np.any(lv0 >= self.n_levels):
            raise StiffnessLevelError(f"stiffness_level: expected integer levels 1..{self.n_levels} (the reported "
                                      f"table's), got {sorted(set((lv0[lv0 >= self.n_levels] + 1).tolist()))}")
        out = np.empty(lv0.shape)
        for j in range(self.nj):
            out[:, j] = self.tau_J_scale[j][lv0[:, j]]
        return out

    # ------------------------------------------------------------- scalar
    def step(self, s: Sample) -> tuple[Any, Any] | None:
        """``(z, u)`` at one sample, or None for a dropped sample.

        A sample is dropped when ``s.valid`` is False, a signal this side
        needs is missing (None), a value is non-finite, a stiffness level
        is outside the table, or its declared payload is unusable (a mass
        without a centre of mass, a negative or non-finite value). For the
        two-link closed form ``z`` and ``u`` are tuples of floats, else arrays
        of shape (nj,).
        """
        if not s.valid:
            return None
        dyn = self._sample_dynamics(s)
        if dyn is None:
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
            zu = self._step2(q.tolist(), dq.tolist(), tau.tolist(), None if dth is None else dth.tolist(),
                             s.stiffness_level, dyn)
        else:
            zu = self._step_generic(q, dq, tau, dth, s.stiffness_level, dyn)
        if zu is None or self.terms is None:
            return zu
        return self._step_terms(s, zu)

    def _step_terms(self, s: Sample, zu: tuple) -> tuple | None:
        """``(z, u)`` of one sample with the joint terms added (None where what they read is missing)."""
        z, u = zu
        lv = dd = tau = None
        if self._spring:
            lv, tau = s.stiffness_level, s.tau_J
            if lv is None:
                return None
            if self.terms.needs_rate:
                if s.dtheta is None:
                    return None
                dd = (np.asarray(s.dtheta, dtype=np.float64) - np.asarray(s.dq, dtype=np.float64))[None]
                if not np.all(np.isfinite(dd)):
                    return None
            lv = np.asarray(lv)[None]
        try:
            extra = self._terms(np.asarray(s.q, dtype=np.float64)[None], None if tau is None else
                                np.asarray(tau, dtype=np.float64)[None], lv, dd)[0]
        except StiffnessLevelError:
            return None
        if self.fast:
            return z, (u[0] + float(extra[0]), u[1] + float(extra[1]))
        return z, u + extra

    def _step2(self, q, dq, tau, dth, lv, dyn=None) -> tuple[Any, Any] | None:
        dyn = self.dyn if dyn is None else dyn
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
            if l0 not in self._levels or l1 not in self._levels:  # the reported table's levels
                return None
            t0 *= self._ratio_rows[0][l0 - 1]
            t1 *= self._ratio_rows[1][l1 - 1]
        (z0, z1), (b0, b1) = dyn.momentum_step(q, dq)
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

    def _step_generic(self, q, dq, tau, dth, lv, dyn=None) -> tuple[np.ndarray, np.ndarray] | None:
        dyn = self.dyn if dyn is None else dyn
        arrs = [np.asarray(a, dtype=np.float64) for a in (q, dq, tau) + (() if dth is None else (dth,))]
        if any(a.shape != (self.nj,) for a in arrs) or not all(np.all(np.isfinite(a)) for a in arrs):
            return None
        q, dq, tau = arrs[:3]
        if self.rescale:
            if lv is None:
                return None
            try:
                lv0 = check_levels(np.asarray(lv), self.n_levels).astype(np.int64) - 1
            except StiffnessLevelError:
                return None
            if lv0.shape != (self.nj,):
                return None
            tau = tau * self.tau_J_scale[np.arange(self.nj), lv0]
        z, beta = dyn.momentum_step(q, dq)
        u = beta + tau
        if self.friction:
            u = u - self.model.link_friction.torque(dq)
        if dth is not None:
            z = z + self.model.rotor_inertia * arrs[3]
            if self.friction:
                u = u - self.model.motor_friction.torque(arrs[3])
        return z, u
