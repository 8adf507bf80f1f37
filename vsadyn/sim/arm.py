"""The simulated DVSA arm as `vsadyn.ArmModel` objects: the nominal CAD model and the "true" plant.

- `nominal_arm(config)`: the shipped URDF with the data-sheet actuators and
  friction of ``config`` (what a lab would start identification from, and the
  model the controller and the robot's torque report assume);
- `true_arm(config)`: the nominal model perturbed by
  ``config["plant_deviation"]``, the plant the simulator integrates.

Both are assumptions of this simulator (`vsadyn.sim.config`); the libraries
(`observers`, `identification`, `learned`) never build them: the caller passes a model.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from ..model import ArmModel, Friction
from .config import full_config

__all__ = ["builtin_urdf_path", "nominal_arm", "true_arm"]


def builtin_urdf_path(name: str = "dvsa_2link.urdf") -> Path:
    """Path of a URDF shipped with the simulator (package data of `vsadyn.sim`)."""
    return Path(str(resources.files("vsadyn.sim") / "data" / name))


def nominal_arm(config: Mapping[str, Any] | None = None) -> ArmModel:
    """The nominal CAD model: the URDF and data-sheet values as a user would have them."""
    cfg = full_config(config)
    act = cfg["actuator"]
    model = ArmModel.from_urdf(
        builtin_urdf_path(cfg["arm"]["urdf"]),
        gravity=cfg["arm"]["gravity"],
        name="nominal",
        rotor_inertia=act["rotor_inertia"],
        stiffness_table=act["stiffness"],
        motor_friction=cfg["motor_friction"],
        link_friction=cfg["link_friction"],
        switch_time=float(act["switch_time"]),
    )
    return model


def true_arm(config: Mapping[str, Any] | None = None) -> ArmModel:
    """The simulated "true" plant: the nominal model perturbed by ``config["plant_deviation"]``."""
    cfg = full_config(config)
    nom = nominal_arm(cfg)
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
    mf: Friction = nom.motor_friction.scaled(
        coulomb=dev["motor_coulomb"], viscous=dev["motor_viscous"], stribeck=dev["motor_stribeck"]
    )
    lf = nom.link_friction.scaled(coulomb=dev["link_coulomb"], viscous=dev["link_viscous"])
    k = nom.stiffness_table * (1.0 + np.asarray(dev["stiffness"], dtype=np.float64))[:, None]
    return ArmModel(
        pin_model=model,
        rotor_inertia=nom.rotor_inertia * (1.0 + np.asarray(dev["rotor_inertia"])),
        stiffness_table=k,
        motor_friction=mf,
        link_friction=lf,
        name="true",
        urdf=nom.urdf,
        switch_time=nom.switch_time,
    )
