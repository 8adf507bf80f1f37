"""observers: model-based collision detection with momentum and Kalman disturbance observers.

A library of its own on top of `vsadyn`::

    from observers import MomentumObserver
    obs = MomentumObserver(model, gains=50.0)       # any vsadyn.ArmModel or pinocchio.Model
    r = obs.residual(recording)                      # external torque estimate, shape (N, nj) [N m]

- `MomentumObserver`: generalized momentum observer, link side (q, q', tau_J) or
  motor side (total momentum from tau_m, the rotor inertia and motor friction),
  in an exact discrete form (`observers.momentum`).
- `KalmanDisturbanceObserver`: Kalman filter on [momentum, external torque]
  with filterpy's `KalmanFilter` as the reference (`observers.kalman`).
- `ConstantThreshold`, `DynamicThreshold`: thresholds; the dynamic one is tuned
  by a CasADi linear programme to a share of false-positive training samples
  (``fp_share``; `observers.thresholds`; CasADi is imported only when tuning).
  Every detector takes ``threshold="constant"`` or ``"dynamic"`` (`THRESHOLDS`).
- `observers.features`: the dynamic threshold's state features
  (``1, |q'|, |q''_ref|, |tau|``, the friction reversal), built in one place
  for a recording and for a streaming sample.
- `MomentumObserverDetector`, `KalmanObserverDetector`: detectors following the
  protocol of `vsadyn.detector` (fit/score/predict/stream, isolation).
- `AdaptiveResidualDetector`, `BiasKalmanDetector`: detectors that follow what
  the identified model misses (online least squares of offset, friction and
  payload terms, or a Kalman bias state, frozen around alarms) against
  thresholds that follow the operating state (`observers.adaptive`, its
  residual sources `observers.sources`, and `observers.bias_kalman`).
- `TorqueMapResidualDetector`, `TorqueMapResidual`: for a robot that logs its
  own model torque (no model here): the residual of an identified
  `vsadyn.TorqueMap` and a detector on it (`observers.torque_map`).

Everything the observers need comes from the caller: the model (identified,
nominal, or a plain ``pinocchio.Model`` of any robot), the sampling rate, and,
for series-elastic joints whose reported torque uses a data-sheet stiffness,
that table (``reported_stiffness``). The package never imports the simulator
(`vsadyn.sim`).
- `transfer_function`, `bandwidth`, `observer_summary`: python-control analysis.

Every detector here saves a fitted state as JSON (``det.save("det.json")``) and
loads it bit for bit (``type(det).load(path)`` or `vsadyn.load_detector`): the
constructor's parameters, the model or torque map, the thresholds and the
other learned attributes (`vsadyn.detector_io`).

``python -m observers.bench`` measures one streaming step.
"""

from .adaptive import AdaptiveResidualDetector, AdaptiveStream
from .analysis import bandwidth, observer_summary, transfer_function
from .bias_kalman import BiasKalmanDetector, BiasKalmanStream
from .detectors import (
    Isolation,
    KalmanObserverDetector,
    MomentumObserverDetector,
    ObserverDetector,
    ObserverStream,
    collision_free,
)
from .dynamics import PinocchioDynamics, PlanarTwoLinkDynamics, as_arm_model, link_dynamics
from .features import STATE_FEATURES, with_reference_acceleration
from .inputs import ObserverInputs
from .kalman import KalmanDisturbanceObserver, steady_state_gain
from .momentum import MomentumObserver
from .thresholds import THRESHOLDS, ConstantThreshold, DynamicThreshold, tune_dynamic_threshold
from .torque_map import TorqueMapResidual, TorqueMapResidualDetector, TorqueMapResidualStream

__all__ = [
    "MomentumObserver",
    "KalmanDisturbanceObserver",
    "steady_state_gain",
    "ConstantThreshold",
    "DynamicThreshold",
    "tune_dynamic_threshold",
    "THRESHOLDS",
    "STATE_FEATURES",
    "ObserverDetector",
    "MomentumObserverDetector",
    "KalmanObserverDetector",
    "ObserverStream",
    "AdaptiveResidualDetector",
    "AdaptiveStream",
    "BiasKalmanDetector",
    "BiasKalmanStream",
    "TorqueMapResidualDetector",
    "TorqueMapResidualStream",
    "TorqueMapResidual",
    "with_reference_acceleration",
    "Isolation",
    "collision_free",
    "ObserverInputs",
    "link_dynamics",
    "as_arm_model",
    "PlanarTwoLinkDynamics",
    "PinocchioDynamics",
    "transfer_function",
    "bandwidth",
    "observer_summary",
]
