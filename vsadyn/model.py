"""`ArmModel`: one robot model type for the nominal, the "true" and the identified arm.

Link side (Pinocchio model)::

    M(q) q'' + C(q, q') q' + g(q) + tau_f,link(q') = tau_J + tau_ext

Motor side, referred to the link (rotor inertia ``B``)::

    B theta'' + tau_J + tau_f,motor(theta') = tau_m

Series spring at stiffness level ``l`` (1..n_levels), for a robot with
series-elastic joints::

    tau_J = K_l (theta - q)

A rigid-joint robot has no stiffness table (``stiffness_table=None``) and, if
its motor side is unknown, zero rotor inertia and zero motor friction.

The friction law of the whole library is `friction_law` (Coulomb + viscous +
Stribeck, smoothed by ``tanh``); `Friction` holds its per-joint parameters.

The model is fixed (like ``pinocchio.Model``); algorithms that need a
workspace create their own ``pinocchio.Data`` (`create_data`). The convenience
methods (`mass_matrix`, `rnea`, ...) use a private workspace and are not
thread-safe.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pinocchio as pin

from .errors import ConfigError, DataFileError, DimensionError
from .fileio import atomic_write_json, read_json
from .payload import Payload
from .recording import check_levels

__all__ = ["friction_law", "Friction", "ArmModel", "TorqueMap", "MODEL_FORMAT", "TORQUE_MAP_FORMAT"]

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

    def with_inertial_parameters(self, pi: np.ndarray, name: str | None = None) -> "ArmModel":
        """A copy whose link inertias are set from a (10 nj,) parameter vector.

        The vector need not be physically consistent (identified base
        parameters mapped to a full set may not be); the dynamics stay linear
        in it, which is all RNEA needs.
        """
        pi = np.asarray(pi, dtype=np.float64).reshape(-1)
        if pi.shape != (10 * self.n_joints,):
            raise DimensionError(f"inertial parameters: expected shape ({10 * self.n_joints},), got {pi.shape}")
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
            )
            return arm.with_inertial_parameters(np.asarray(d["inertial_parameters"]))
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

        tau_hat_j = gain_j * ref_j + offset_j + tau_f,j(v_j)

    with ``ref`` the logged model torque (signal ``reference_signal``), ``v`` the
    velocity (``velocity_signal``) and ``tau_f`` the `friction_law`. The map is
    instantaneous, hence causal. `identification.fit_torque_map` fits it;
    `observers.TorqueMapResidual` turns it into a residual.

    Attributes
    ----------
    gain, offset : ndarray, shape (nj,)
        Dimensionless gain on ``ref`` and offset [units of the torque signal].
    friction : Friction
    torque_signal, reference_signal, velocity_signal : str
        Names of the signals (`Recording.signal`) the map reads.
    info : dict
        Provenance (fit statistics).
    """

    gain: np.ndarray
    offset: np.ndarray
    friction: Friction
    torque_signal: str = "tau_m"
    reference_signal: str = "tau_dyn"
    velocity_signal: str = "dq"
    info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.friction, Friction):
            raise TypeError(f"friction: expected a vsadyn.Friction, got {type(self.friction).__name__}")
        n = self.friction.n_joints
        object.__setattr__(self, "gain", _vec("gain", self.gain, n))
        object.__setattr__(self, "offset", _vec("offset", self.offset, n))

    @property
    def n_joints(self) -> int:
        return self.friction.n_joints

    def predict(self, reference: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Predicted torque, shape (..., nj), from the reference torque and velocity (shape (..., nj))."""
        ref = np.asarray(reference, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        return self.gain * ref + self.offset + self.friction.torque(v)

    def to_dict(self) -> dict[str, Any]:
        return {"format": TORQUE_MAP_FORMAT, "version": 1, "gain": self.gain.tolist(), "offset": self.offset.tolist(),
                "friction": self.friction.to_dict(), "torque_signal": self.torque_signal,
                "reference_signal": self.reference_signal, "velocity_signal": self.velocity_signal,
                "info": self.info}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TorqueMap":
        if not isinstance(d, Mapping) or d.get("format") != TORQUE_MAP_FORMAT or d.get("version") != 1:
            raise DataFileError(f"expected a {TORQUE_MAP_FORMAT} version 1 description")
        try:
            n = len(d["gain"])
            return cls(gain=d["gain"], offset=d["offset"], friction=Friction.from_dict(d["friction"], n),
                       torque_signal=d["torque_signal"], reference_signal=d["reference_signal"],
                       velocity_signal=d["velocity_signal"], info=dict(d.get("info", {})))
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
