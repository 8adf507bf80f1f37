"""Learned collision detectors: MAD-CNN as published, its ablations, MNN, 1D-CNN and the residual hybrid.

Public API
----------
- `LearnedDetector`, `HybridDetector`: detectors per the `vsadyn.detector` protocol.
- `build_model`, `MODEL_NAMES`: the architecture registry (`learned.models`).
- `WindowSpec`, `make_windows`, `MinMaxScaler`: causal windows and normalisation (`learned.windows`).
- `train_model`: training as published (`learned.training`).
- `TorqueEstimator`, `EstimatorStream`: a causal torque estimator trained on collision-free data
  (`learned.estimator`), whose prediction error a detector thresholds.

Command lines: ``python -m learned.train`` and ``python -m learned.bench``.
"""

from .detector import LearnedDetector, LearnedStream
from .estimator import EstimatorStream, TorqueEstimator
from .hybrid import HybridDetector, momentum_observer
from .models import MODEL_NAMES, build_model, count_parameters
from .training import train_model
from .windows import MinMaxScaler, WindowSpec, make_windows

__all__ = [
    "LearnedDetector",
    "LearnedStream",
    "TorqueEstimator",
    "EstimatorStream",
    "HybridDetector",
    "momentum_observer",
    "MODEL_NAMES",
    "build_model",
    "count_parameters",
    "train_model",
    "MinMaxScaler",
    "WindowSpec",
    "make_windows",
]
