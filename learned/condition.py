"""Conditioning channels of the learned detectors: what the robot logs beside its signals.

A cobot logs more than its torques and angles: the stiffness level of each
joint (a level switch is a logged event) and the payload its user declared.
A `learned.LearnedDetector` (every architecture, the hybrid included) can read
them as further per-joint input channels, named in its ``condition``:

``"switch"``
    The time since the joint's last logged level switch [s], saturated at
    ``switch_horizon_s``; the horizon itself before the first switch. A switch
    is a sample whose level differs from the previous sample's on that joint
    (the first sample is none). Needs ``stiffness_level``.
``"payload_mass"``
    The declared payload mass [kg], the same on every joint; 0 where the
    recording declares none.
``"payload_gravity"``
    The declared payload's gravity torque [N m] per joint at the measured
    link angles, ``g_{model+payload}(q) - g_model(q)`` for the point mass on
    the last link (`vsadyn.ArmModel.with_payload`); 0 where none is declared.
    Needs ``payload_model``, the arm's (identified) model, passed by the caller.

and, as a condition on the torque channels rather than an input of its own,
``payload_compensation=True`` takes the declared payload's gravity torque off
the ``tau_J`` and ``tau_m`` channels (the network then sees the torque of the
arm without its load, as in a calibration without payload).

A network learns only what its training data vary: a channel that is constant
there (no payload declared in a calibration without load) keeps the weights it
was initialised with, and any other value at test time is an input the network
was never trained on. The compensation changes nothing where no payload is
declared, so it is the form that carries a declaration made only at test time.

Every channel is causal (the switch age reads the levels and time stamps up to
the sample; the payload terms the sample's own declaration and angles), and
the streaming form (`ConditionStream`) computes the same values with the same
operations as the batch form (`Conditioner.batch`), bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from vsadyn.errors import ConfigError, SignalError
from vsadyn.payload import Payload, payload_runs
from vsadyn.recording import Recording, Sample

__all__ = [
    "COMPENSATED_CHANNELS",
    "CONDITION_NAMES",
    "DEFAULT_SWITCH_HORIZON_S",
    "ConditionStream",
    "Conditioner",
    "PayloadGravity",
    "switch_age",
]

#: the conditioning channels a learned detector knows
CONDITION_NAMES = ("switch", "payload_mass", "payload_gravity")
#: the torque channels ``payload_compensation`` takes the declared payload's gravity torque off
COMPENSATED_CHANNELS = ("tau_J", "tau_m")
#: where the switch age saturates by default [s] (the window's span at 1 kHz plus the guard's longest window)
DEFAULT_SWITCH_HORIZON_S = 0.25


def switch_age(t: np.ndarray, stiffness_level: np.ndarray, horizon_s: float) -> np.ndarray:
    """Time since each joint's last logged level switch, saturated at ``horizon_s``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time stamps [s].
    stiffness_level : ndarray of int, shape (N, nj)
        The logged levels.
    horizon_s : float
        The saturation [s] (also the value before a joint's first switch).

    Returns
    -------
    ndarray, shape (N, nj), float64
        ``min(t_k - t_switch, horizon_s)`` [s]; 0 at a switch's own sample.
    """
    t = np.asarray(t, dtype=np.float64)
    lv = np.asarray(stiffness_level)
    n, nj = lv.shape
    out = np.full((n, nj), float(horizon_s))
    idx = np.arange(n)
    for j in range(nj):
        sw = np.flatnonzero(lv[1:, j] != lv[:-1, j]) + 1
        if sw.size == 0:
            continue
        last = np.searchsorted(sw, idx, side="right") - 1
        has = last >= 0
        out[has, j] = np.minimum(t[has] - t[sw[last[has]]], float(horizon_s))
    return out


class PayloadGravity:
    """The gravity torque of a declared point-mass payload on the last link, batched and per sample.

    ``g_{model+payload}(q) - g_model(q)`` (`vsadyn.ArmModel.with_payload`).
    On a planar two-link arm (two revolute joints about parallel axes, the
    closed form of `observers.dynamics.PlanarTwoLinkDynamics`) it is::

        g_p(q) = [G(q1; m L) + G(q1 + q2; m c), G(q1 + q2; m c)],   G(th; w) = alpha sin th + beta cos th

    with the coefficients the payload adds to the loaded model's; the batch
    and the per-sample forms evaluate it with the same operations (NumPy's
    sine and cosine on contiguous arrays), so they give the same numbers. Any
    other model: Pinocchio's gravity of both models at each sample, in both
    forms.

    Parameters
    ----------
    model : vsadyn.ArmModel
        The arm's model (the identified one); the caller passes it.
    """

    def __init__(self, model: Any) -> None:
        from observers.dynamics import PlanarTwoLinkDynamics
        from vsadyn.model import ArmModel

        if not isinstance(model, ArmModel):
            raise ConfigError(f"payload_model: expected a vsadyn.ArmModel (the arm's identified model), got "
                              f"{type(model).__name__}")
        self.model = model
        self._planar = PlanarTwoLinkDynamics.from_model(model.pin_model)
        self._terms: dict[tuple, Any] = {}
        self.nj = int(model.n_joints)

    def _coefficients(self, key: tuple) -> Any:
        """Per payload ``(mass, com)``: the closed form's added coefficients ``(alpha1, beta1, alpha2, beta2)``,
        or the loaded model (Pinocchio's path)."""
        c = self._terms.get(key)
        if c is None:
            loaded = self.model.with_payload(Payload(key[0], key[1]))
            if self._planar is not None:
                from observers.dynamics import PlanarTwoLinkDynamics

                lp, pp = PlanarTwoLinkDynamics.from_model(loaded.pin_model), self._planar
                c = (lp.alpha1 - pp.alpha1, lp.beta1 - pp.beta1, lp.alpha2 - pp.alpha2, lp.beta2 - pp.beta2)
            else:
                c = loaded
            self._terms[key] = c
        return c

    def _torque(self, q: np.ndarray, key: tuple) -> np.ndarray:
        c = self._coefficients(key)
        n = q.shape[0]
        if self._planar is not None:
            a1, b1, a2, b2 = c
            th = np.empty((2, n))
            th[0] = q[:, 0]
            th[1] = q[:, 0] + q[:, 1]
            s, co = np.sin(th), np.cos(th)
            out = np.empty((n, 2))
            out[:, 1] = a2 * s[1] + b2 * co[1]
            out[:, 0] = (a1 * s[0] + b1 * co[0]) + out[:, 1]
            return out
        out = np.empty((n, self.nj))
        for k in range(n):
            out[k] = c.gravity(q[k]) - self.model.gravity(q[k])
        return out

    def torque(self, q: np.ndarray, payload: Payload | None) -> np.ndarray:
        """The payload's gravity torque [N m] at link angles ``q`` (shape (n, nj)), shape (n, nj)."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        if payload is None or payload.mass == 0.0:
            return np.zeros_like(q)
        return self._torque(q, (float(payload.mass), tuple(float(x) for x in payload.com)))

    def batch(self, rec: Recording) -> np.ndarray:
        """The declared payload's gravity torque at every sample of ``rec``, shape (N, nj) [N m]."""
        if rec.q is None:
            raise SignalError(f"recording {rec.meta.get('name', '?')!r} has no signal 'q', which the payload's "
                              "gravity torque needs")
        out = np.zeros((rec.n_samples, rec.n_joints))
        for a, b, p in payload_runs(rec) or ():
            if p.mass != 0.0:
                out[a:b] = self.torque(rec.q[a:b], p)
        return out

    def step(self, sample: Sample) -> np.ndarray | None:
        """The declared payload's gravity torque at one sample, shape (nj,); None if the sample lacks ``q``."""
        if sample.q is None:
            return None
        m = sample.payload_mass
        if m is None or m == 0.0:
            return np.zeros(self.nj)
        if sample.payload_com is None:
            return None
        key = (float(m), tuple(np.asarray(sample.payload_com, dtype=np.float64).tolist()))
        if key not in self._terms:
            Payload(*key)  # a declaration that is not a payload raises here
        return self._torque(np.asarray(sample.q, dtype=np.float64).reshape(1, -1), key)[0]


class Conditioner:
    """The conditioning channels and the payload compensation of a learned detector (module docstring).

    Parameters
    ----------
    names : sequence of str
        Conditioning channels, each one of `CONDITION_NAMES`.
    switch_horizon_s : float
        Saturation of the ``"switch"`` channel [s] (> 0).
    payload_compensation : bool
        Take the declared payload's gravity torque off the torque channels.
    payload_model : vsadyn.ArmModel or None
        The arm's model; needed by ``"payload_gravity"`` and the compensation.
    channels : sequence of str
        The detector's per-joint signal channels (where the compensation applies).

    Raises
    ------
    ConfigError
        An unknown or repeated name, a horizon that is not a positive finite
        number, a payload term without ``payload_model``, a compensation
        without a torque channel.
    """

    def __init__(self, names: Sequence[str], switch_horizon_s: float, payload_compensation: bool,
                 payload_model: Any, channels: Sequence[str]) -> None:
        names = tuple(names)
        bad = [n for n in names if n not in CONDITION_NAMES]
        if bad or not all(isinstance(n, str) for n in names):
            raise ConfigError(f"condition: expected names among {list(CONDITION_NAMES)}, got {list(names)}")
        if len(set(names)) != len(names):
            raise ConfigError(f"condition: expected distinct names, got {list(names)}")
        try:
            h = float(switch_horizon_s)
        except (TypeError, ValueError):
            raise ConfigError(f"switch_horizon_s: expected a positive number of seconds, got "
                              f"{switch_horizon_s!r}") from None
        if not (math.isfinite(h) and h > 0):
            raise ConfigError(f"switch_horizon_s: expected a positive finite number of seconds, got {switch_horizon_s!r}")
        if not isinstance(payload_compensation, (bool, np.bool_)):
            raise ConfigError(f"payload_compensation: expected True or False, got {payload_compensation!r}")
        self.names = names
        self.horizon = h
        self.compensate = bool(payload_compensation)
        self.torque_index = tuple(i for i, c in enumerate(channels) if c in COMPENSATED_CHANNELS)
        if self.compensate and not self.torque_index:
            raise ConfigError(f"payload_compensation: expected a torque channel among {list(COMPENSATED_CHANNELS)} "
                              f"to compensate, the channels are {list(channels)}")
        needs_model = self.compensate or "payload_gravity" in names
        if needs_model and payload_model is None:
            raise ConfigError("payload_gravity and payload_compensation: expected payload_model, the arm's "
                              "(identified) model the declared payload's gravity torque is computed with")
        self.gravity = PayloadGravity(payload_model) if needs_model else None

    @property
    def active(self) -> bool:
        """Whether there is anything to add or compensate."""
        return bool(self.names) or self.compensate

    # ------------------------------------------------------------ batch
    def batch(self, rec: Recording) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(channels, compensation)`` of a whole recording.

        Returns
        -------
        channels : ndarray, shape (N, nj, len(names)), or None without names
            The conditioning channels, in the order of ``names``.
        compensation : ndarray, shape (N, nj), or None without compensation
            The declared payload's gravity torque [N m] to take off the torque channels.
        """
        g = self.gravity.batch(rec) if self.gravity is not None else None
        cols = []
        for name in self.names:
            if name == "switch":
                if rec.stiffness_level is None:
                    raise SignalError(f"recording {rec.meta.get('name', '?')!r} has no signal 'stiffness_level', "
                                      "which the 'switch' conditioning channel needs")
                cols.append(switch_age(rec.t, rec.stiffness_level, self.horizon))
            elif name == "payload_mass":
                m = np.zeros(rec.n_samples) if rec.payload_mass is None else np.asarray(rec.payload_mass, np.float64)
                cols.append(np.repeat(m[:, None], rec.n_joints, axis=1))
            else:
                cols.append(g)
        chans = np.stack(cols, axis=2) if cols else None
        return chans, (g if self.compensate else None)

    def stream(self, n_joints: int) -> ConditionStream:
        """A fresh per-sample form."""
        return ConditionStream(self, n_joints)


class ConditionStream:
    """The conditioning channels one sample at a time (the same numbers as `Conditioner.batch`).

    ``step(sample)`` reads every sample, dropped ones included (a level switch
    is a logged event whatever the sensors gave), and returns
    ``(channels, compensation)``: a tuple of one (nj,) array per name and the
    (nj,) compensation (or None), or None when the sample lacks what a channel
    needs (its levels, its angles).
    """

    def __init__(self, cond: Conditioner, n_joints: int) -> None:
        self.cond = cond
        self.nj = int(n_joints)
        self._prev: list | None = None
        self._t_switch: list = [None] * self.nj

    def step(self, sample: Sample) -> tuple[tuple[np.ndarray, ...], np.ndarray | None] | None:
        c = self.cond
        age = None
        if "switch" in c.names:
            lv = sample.stiffness_level
            if lv is None or np.shape(lv) != (self.nj,):
                return None
            lv = [int(v) for v in lv]
            t = float(sample.t)
            if self._prev is not None:
                for j in range(self.nj):
                    if lv[j] != self._prev[j]:
                        self._t_switch[j] = t
            self._prev = lv
            age = np.array([c.horizon if ts is None else min(t - ts, c.horizon) for ts in self._t_switch])
        g = None
        if c.gravity is not None:
            g = c.gravity.step(sample)
            if g is None:
                return None
        cols = []
        for name in c.names:
            if name == "switch":
                cols.append(age)
            elif name == "payload_mass":
                m = 0.0 if sample.payload_mass is None else float(sample.payload_mass)
                cols.append(np.full(self.nj, m))
            else:
                cols.append(np.ascontiguousarray(g, dtype=np.float64))
        return tuple(cols), (g if c.compensate else None)
