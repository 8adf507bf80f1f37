"""`ArmModel`: one robot model type for the nominal, the "true" and the identified arm.

Link side (Pinocchio model)::

    M(q) q'' + C(q, q') q' + g(q) + tau_f,link(q') = tau_J + tau_ext

Motor side, referred to the link (rotor inertia ``B``)::

    B theta'' + tau_J + tau_f,motor(theta') = tau_m

Series spring at stiffness level ``l`` (1..4)::

    tau_J = K_l (theta - q)

The model is fixed (like ``pinocchio.Model``); algorithms that need a
workspace create their own ``pinocchio.Data`` (`create_data`). The convenience
methods (`mass_matrix`, `rnea`, ...) use a private workspace and are not
thread-safe.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from .config import default_config
from .errors import ConfigError, DataFileError, DimensionError, StiffnessLevelError
from .fileio import atomic_write_json
from .recording import N_LEVELS

__all__ = ["Friction", "ArmModel", "builtin_urdf_path", "MODEL_FORMAT"]

MODEL_FORMAT = "vsadyn.ArmModel"


def builtin_urdf_path(name: str = "dvsa_2link.urdf") -> Path:
    """Path of a URDF shipped as package data of `vsadyn`."""
    return Path(str(resources.files("vsadyn") / "data" / name))


def _vec(name: str, v: Any, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size == 1 and n > 1:
        a = np.full(n, float(a[0]))
    if a.shape != (n,):
        raise DimensionError(f"{name}: expected {n} values (one per joint), got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise DimensionError(f"{name}: expected finite values, got {a.tolist()}")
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
        keys = ("coulomb", "viscous", "stribeck", "v_stribeck", "v_smooth")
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
        return {k: getattr(self, k).tolist() for k in ("coulomb", "viscous", "stribeck", "v_stribeck", "v_smooth")}

    def torque(self, v: np.ndarray) -> np.ndarray:
        """Friction torque [N m] at velocity ``v`` [rad/s], shape (..., nj)."""
        v = np.asarray(v, dtype=np.float64)
        sat = self.coulomb + self.stribeck * np.exp(-((v / self.v_stribeck) ** 2))
        return sat * np.tanh(v / self.v_smooth) + self.viscous * v

    def scaled(self, **rel: Any) -> "Friction":
        """A copy with ``coulomb``/``viscous``/``stribeck`` multiplied by ``1 + rel[k]``."""
        d = {k: getattr(self, k).copy() for k in ("coulomb", "viscous", "stribeck", "v_stribeck", "v_smooth")}
        for k, r in rel.items():
            if k not in d:
                raise ConfigError(f"friction.scaled: unknown parameter {k!r}")
            d[k] = d[k] * (1.0 + np.asarray(r, dtype=np.float64))
        return Friction(**d)


@dataclass
class ArmModel:
    """The robot model: Pinocchio link dynamics plus DVSA actuators and friction.

    Parameters
    ----------
    pin_model : pinocchio.Model
        Link dynamics (inertial parameters, kinematics, gravity).
    rotor_inertia : ndarray, shape (nj,)
        Motor + gearbox inertia referred to the link side, ``B`` [kg m^2].
    stiffness_table : ndarray, shape (nj, 4)
        Spring stiffness [N m/rad] of each joint at levels 1..4.
    motor_friction, link_friction : Friction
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
    rotor_inertia: np.ndarray
    stiffness_table: np.ndarray
    motor_friction: Friction
    link_friction: Friction
    name: str = "model"
    urdf: str = ""
    switch_time: float = 0.02
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.pin_model.nv
        self.rotor_inertia = _vec("rotor_inertia", self.rotor_inertia, n)
        st = np.asarray(self.stiffness_table, dtype=np.float64)
        if st.shape != (n, N_LEVELS):
            raise DimensionError(f"stiffness_table: expected shape ({n}, {N_LEVELS}), got {st.shape}")
        if np.any(st <= 0) or not np.all(np.isfinite(st)):
            raise ConfigError("stiffness_table: expected positive finite stiffness values")
        self.stiffness_table = st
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

    def create_data(self):
        """A fresh ``pinocchio.Data`` workspace for this model."""
        return self.pin_model.createData()

    # ------------------------------------------------------------ builders
    @classmethod
    def from_urdf(
        cls,
        urdf: str | Path | None = None,
        config: Mapping[str, Any] | None = None,
        name: str = "nominal",
    ) -> "ArmModel":
        """Load a URDF (a path, URDF text, or the built-in arm) with actuators and friction from ``config``."""
        cfg = default_config() if config is None else config
        if urdf is None:
            urdf = builtin_urdf_path(cfg["arm"]["urdf"])
        text = _read_urdf_text(urdf)
        model = pin.buildModelFromXML(text)
        model.gravity.linear = np.asarray(cfg["arm"]["gravity"], dtype=np.float64)
        n = model.nv
        act = cfg["actuator"]
        return cls(
            pin_model=model,
            rotor_inertia=act["rotor_inertia"],
            stiffness_table=act["stiffness"],
            motor_friction=Friction.from_dict(cfg["motor_friction"], n),
            link_friction=Friction.from_dict(cfg["link_friction"], n),
            name=name,
            urdf=text,
            switch_time=float(act["switch_time"]),
        )

    @classmethod
    def nominal(cls, config: Mapping[str, Any] | None = None) -> "ArmModel":
        """The nominal CAD model: the URDF and data sheet values as a user would have them."""
        return cls.from_urdf(None, config, name="nominal")

    @classmethod
    def true_plant(cls, config: Mapping[str, Any] | None = None) -> "ArmModel":
        """The simulated "true" plant: nominal perturbed by ``config["plant_deviation"]``."""
        cfg = default_config() if config is None else config
        nom = cls.nominal(cfg)
        dev = cfg["plant_deviation"]
        n = nom.n_joints
        model = nom.pin_model.copy()
        for j in range(n):
            jid = j + 1
            old = model.inertias[jid]
            mass = old.mass * (1.0 + dev["mass"][j])
            lever = old.lever.copy()
            norm = np.linalg.norm(lever)
            axis = lever / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
            lever = lever + dev["com_shift"][j] * axis
            inertia_c = old.inertia * (1.0 + dev["inertia"][j])
            model.inertias[jid] = pin.Inertia(mass, lever, inertia_c)
        mf = nom.motor_friction.scaled(
            coulomb=dev["motor_coulomb"], viscous=dev["motor_viscous"], stribeck=dev["motor_stribeck"]
        )
        lf = nom.link_friction.scaled(coulomb=dev["link_coulomb"], viscous=dev["link_viscous"])
        k = nom.stiffness_table * (1.0 + np.asarray(dev["stiffness"], dtype=np.float64))[:, None]
        return cls(
            pin_model=model,
            rotor_inertia=nom.rotor_inertia * (1.0 + np.asarray(dev["rotor_inertia"])),
            stiffness_table=k,
            motor_friction=mf,
            link_friction=lf,
            name="true",
            urdf=nom.urdf,
            switch_time=nom.switch_time,
        )

    def replace(self, **changes: Any) -> "ArmModel":
        """A copy with some attributes replaced (the Pinocchio model is copied)."""
        kw = dict(
            pin_model=self.pin_model.copy(),
            rotor_inertia=self.rotor_inertia.copy(),
            stiffness_table=self.stiffness_table.copy(),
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
        """Spring stiffness [N m/rad] for stiffness levels (1..4), shape of ``levels``.

        ``levels`` has shape (..., nj); raises `StiffnessLevelError` for a level
        outside 1..4.
        """
        lv = np.asarray(levels)
        if lv.shape[-1:] != (self.n_joints,):
            raise DimensionError(f"stiffness levels: expected shape (..., {self.n_joints}), got {lv.shape}")
        if lv.dtype.kind not in "iu" and not np.all(lv == np.round(lv)):
            raise StiffnessLevelError(f"stiffness levels: expected integers 1..{N_LEVELS}, got {lv!r}")
        if np.any((lv < 1) | (lv > N_LEVELS)):
            bad = np.unique(lv[(lv < 1) | (lv > N_LEVELS)]).tolist()
            raise StiffnessLevelError(f"stiffness level: expected 1..{N_LEVELS}, got {bad}")
        idx = lv.astype(np.int64) - 1
        return np.take_along_axis(
            np.broadcast_to(self.stiffness_table, lv.shape[:-1] + self.stiffness_table.shape),
            idx[..., None],
            axis=-1,
        )[..., 0]

    # --------------------------------------------------------------- files
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (URDF text, inertial parameters, actuators, friction)."""
        return {
            "format": MODEL_FORMAT,
            "version": 1,
            "name": self.name,
            "urdf": self.urdf,
            "gravity": np.asarray(self.pin_model.gravity.linear).tolist(),
            "inertial_parameters": self.inertial_parameters().tolist(),
            "rotor_inertia": self.rotor_inertia.tolist(),
            "stiffness_table": self.stiffness_table.tolist(),
            "motor_friction": self.motor_friction.to_dict(),
            "link_friction": self.link_friction.to_dict(),
            "switch_time": self.switch_time,
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ArmModel":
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

    def save_json(self, path: str | Path) -> Path:
        """Write the model as JSON, atomically."""
        return atomic_write_json(path, self.to_dict())

    @classmethod
    def load_json(cls, path: str | Path) -> "ArmModel":
        """Load a model written by `save_json`; raises `DataFileError` for a bad file."""
        p = Path(path)
        try:
            d = json.loads(p.read_text())
        except OSError as exc:
            raise DataFileError(f"{p}: cannot read model file: {exc}") from exc
        except json.JSONDecodeError as exc:
            raise DataFileError(f"{p}: not a JSON model file (truncated?): {exc}") from exc
        try:
            return cls.from_dict(d)
        except DataFileError as exc:
            raise DataFileError(f"{p}: {exc}") from exc

    def __repr__(self) -> str:
        return (
            f"ArmModel(name={self.name!r}, nj={self.n_joints}, B={self.rotor_inertia.round(4).tolist()}, "
            f"K4={self.stiffness_table[:, -1].round(1).tolist()})"
        )


def _read_urdf_text(urdf: str | Path) -> str:
    s = str(urdf)
    if s.lstrip().startswith("<"):
        return s
    p = Path(s)
    if not p.is_file():
        raise DataFileError(f"URDF {p}: no such file")
    return p.read_text()
