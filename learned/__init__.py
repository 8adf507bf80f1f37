"""Learned collision detectors: MAD-CNN as published, its ablations, MNN, 1D-CNN and the residual hybrid.

Public API
----------
- `LearnedDetector`, `HybridDetector`: detectors per the `vsadyn.detector` protocol; their
  ``score`` and ``stream`` run the incremental network of `learned.incremental`
  (`build_incremental`, `IncrementalNetwork`: each layer's columns computed once and kept in
  ring buffers; the stream equals ``score`` bit for bit).
- Conditioning on what the robot logs (`learned.condition`, `CONDITION_NAMES`): a detector's
  ``condition`` adds per-joint channels (``"switch"``: time since the last logged level switch;
  ``"payload_mass"``, ``"payload_gravity"``: the declared payload), and ``payload_compensation``
  takes the declared payload's gravity torque off the torque channels; off by default.
- `build_model`, `MODEL_NAMES`: the architecture registry (`learned.models`).
- `WindowSpec`, `make_windows`, `MinMaxScaler`: causal windows and normalisation (`learned.windows`).
- `train_model`: training as published (`learned.training`; ``threads=None`` chooses
  `learned.training.default_threads`).
- `TorqueEstimator`, `EstimatorStream`: a causal torque estimator trained on collision-free data
  (`learned.estimator`), whose prediction error a detector thresholds.
- Files: ``save``/``load`` of every detector and estimator (torch checkpoints read with
  ``weights_only=True``; `vsadyn.load_detector` reads them through `load_learned_detector`).
- `export_program` (a ``torch.export`` program, ``.pt2``) and `export_onnx` (TorchScript export is
  removed: `export_torchscript` raises `learned.export.ExportRemovedError`, and an old ``.ts`` file loads
  with `learned.export.load_torchscript` and a deprecation warning): the fitted network with its
  normalisation as a graph that takes raw windows (batch, n_joints * n_channels, n_points);
  `load_program` reads a ``.pt2`` back; `ProgramStream`, `OnnxStream`: the detector's stream running the exported graph;
  `raw_windows`: the graph's input from a recording (`learned.export`; ONNX needs
  ``pip install 'vsa-collision[export]'``).

Command lines: ``python -m learned.train`` and ``python -m learned.bench``.
"""

from .condition import CONDITION_NAMES
from .detector import LearnedDetector, LearnedStream, load_learned_detector
from .estimator import EstimatorStream, TorqueEstimator
from .export import (
    OnnxStream,
    ProgramStream,
    export_onnx,
    export_program,
    export_torchscript,
    load_program,
    raw_windows,
)
from .hybrid import HybridDetector, momentum_observer
from .incremental import IncrementalNetwork, build_incremental
from .models import MODEL_NAMES, build_model, count_parameters
from .training import train_model
from .windows import MinMaxScaler, WindowSpec, make_windows

__all__ = [
    "LearnedDetector",
    "LearnedStream",
    "load_learned_detector",
    "CONDITION_NAMES",
    "export_program",
    "load_program",
    "ProgramStream",
    "export_onnx",
    "export_torchscript",
    "OnnxStream",
    "raw_windows",
    "TorqueEstimator",
    "EstimatorStream",
    "HybridDetector",
    "momentum_observer",
    "IncrementalNetwork",
    "build_incremental",
    "MODEL_NAMES",
    "build_model",
    "count_parameters",
    "train_model",
    "MinMaxScaler",
    "WindowSpec",
    "make_windows",
]
