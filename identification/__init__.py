"""identification: the arm's link dynamics, friction and spring stiffness from collision-free data.

Identify the simulated (or a real) DVSA arm the way a lab would, so that the
observers run on an identified `vsadyn.ArmModel` and never on the simulator's
truth::

    from identification import identify
    res = identify(recordings, nominal)               # collision-free, stiffness level 4; nominal: an ArmModel
    res.model.save_json("model.json")                 # ArmModel named "identified", metrics in info
    res.validate(held_out, true_model=true)           # the truth, where it is known (simulation)

Everything comes from the caller: the recordings and the nominal model (for the
simulated arm, `vsadyn.sim.nominal_arm`); the package never imports the simulator.

Modules:

- `identification.excitation`: optimised periodic Fourier excitation (Swevers)
  in the paper's constrained joint space (``python -m studies.excitation`` runs it
  for the simulated arm).
- `identification.signals`: offline zero-phase filtering and differentiation.
- `identification.regressor`: Pinocchio's joint torque regressor, base
  parameters by QR with column pivoting, friction columns.
- `identification.lsq`: ordinary, weighted and iteratively reweighted least
  squares with relative standard deviations.
- `identification.friction`: Coulomb + viscous + Stribeck friction by separable
  non-linear least squares; rotor inertia and spring stiffness from the motor side.
- `identification.torque_map`: the per-joint torque map (`vsadyn.TorqueMap`) of a
  robot that logs its own model torque (`fit_torque_map`).
- `identification.payload`: the payload (`vsadyn.Payload`) from a short static
  routine, each pose approached from both sides (`identify_payload`).
- `identification.identify`: the whole procedure, as stages, and its validation.
- `identification.springs`: each level's stiffness and bounded hardening with their bands and
  excitation rules (`fit_spring`).
- `identification.card`: the identification card, one row per term, and the warning of a fallback.
- `identification.rigid`: base parameters and joint friction of a rigid arm
  with joint-torque sensing, any URDF (`identify_rigid`).
- `identification.metrics`: RMSE, R^2, symmetric relative error.
- `identification.synthetic`: exact noise-free recordings of a model (tests).
- `identification.fit`: ``python -m identification.fit --data DIR --out model.json``.
"""

from .card import card_markdown
from .friction import FrictionFit, StiffnessFit, fit_friction, fit_motor_side, fit_stiffness
from .identify import (IdentificationResult, estimate_noise_floor, identify, level_stretches, parameter_errors,
                       parameter_table)
from .lsq import LSQResult, irls, ols, wls
from .payload import PayloadFit, StaticPoses, fit_payload, identify_payload, static_poses
from .metrics import r2, rmse, symmetric_relative_error
from .rigid import RigidIdentification, identify_rigid
from .regressor import BaseParameters, base_parameters, friction_regressor, joint_torque_regressor, stacked_regressor
from .signals import FilterSpec, process_recording
from .springs import SpringFit, fit_spring
from .torque_map import fit_torque_map

__all__ = [
    "identify",
    "IdentificationResult",
    "level_stretches",
    "parameter_table",
    "parameter_errors",
    "estimate_noise_floor",
    "identify_rigid",
    "RigidIdentification",
    "FourierTrajectory",
    "load_excitation",
    "optimise_excitation",
    "regressor_condition",
    "FrictionFit",
    "StiffnessFit",
    "fit_friction",
    "fit_motor_side",
    "fit_stiffness",
    "fit_spring",
    "SpringFit",
    "card_markdown",
    "fit_torque_map",
    "identify_payload",
    "fit_payload",
    "PayloadFit",
    "StaticPoses",
    "static_poses",
    "LSQResult",
    "ols",
    "wls",
    "irls",
    "rmse",
    "r2",
    "symmetric_relative_error",
    "BaseParameters",
    "base_parameters",
    "joint_torque_regressor",
    "stacked_regressor",
    "friction_regressor",
    "FilterSpec",
    "process_recording",
]


_EXCITATION = ("FourierTrajectory", "load_excitation", "optimise_excitation", "regressor_condition")


def __getattr__(name: str):
    # imported on first use (the optimiser is only needed to design an excitation)
    if name in _EXCITATION:
        from . import excitation

        return getattr(excitation, name)
    raise AttributeError(f"module 'identification' has no attribute {name!r}")
