"""vsadyn: the foundation every package of this library shares.

``import vsadyn`` loads only the light core (numpy, scipy, Pinocchio):

- `Recording`, `Sample` and their files (`vsadyn.recording`), datasets on disk
  (`vsadyn.dataset`);
- event runs and collision-free segments, one implementation (`vsadyn.events`);
- `ArmModel` (Pinocchio link model + actuators), `Friction` and the one friction
  law `friction_law`, `TorqueMap` (`vsadyn.model`); the validity domain of an
  identified model, `ValidityDomain` (`vsadyn.domain`); the payload description
  `Payload` a cobot's user declares (`vsadyn.payload`); the planar two-link closed
  form and the paper's joint space (`vsadyn.twolink`);
- the detector protocol (`Detector`, `StreamingDetector`), its conformance suite
  `check_detector`, and the reference detectors (`OracleDetector`, `AlwaysOn`, `Never`);
- detector files: `load_detector` reads any saved detector by its format header,
  `register_format` adds a format (`vsadyn.detector_io`);
- the exception family (`vsadyn.errors`), atomic file writes (`vsadyn.fileio`) and
  the command-line convention of every entry point (`vsadyn.cli`).

The simulator of the two-link DVSA arm is the subpackage `vsadyn.sim`; loaders
of real recordings are in `vsadyn.io`. Neither is imported here.
"""

__version__ = "0.1.0"

from .checks import CHECKS, check_detector
from .dataset import Dataset, load_dataset
from .detector import Detector, StreamingDetector, check_is_fitted
from .detector_io import load_detector, register_format
from .errors import (
    CheckpointError,
    ConfigError,
    ConformanceError,
    DataFileError,
    DimensionError,
    NonFiniteError,
    IdentificationWarning,
    NotFittedError,
    PhysicalConsistencyError,
    RankDeficientError,
    SignalError,
    StiffnessLevelError,
    TimeAxisError,
    TrainingDataError,
    VsadynError,
)
from .domain import ValidityDomain
from .guard import SwitchGuard
from .events import collision_free_segments, count_runs, event_runs, runs
from .model import ArmModel, Friction, JointTerms, TorqueMap, friction_law
from .payload import Payload, payload_runs
from .recording import N_LEVELS, Recording, Sample, check_levels
from .reference import AlwaysOn, Never, OracleDetector

__all__ = [
    "__version__",
    "Recording",
    "Sample",
    "N_LEVELS",
    "check_levels",
    "Dataset",
    "load_dataset",
    "runs",
    "event_runs",
    "count_runs",
    "collision_free_segments",
    "ArmModel",
    "Friction",
    "JointTerms",
    "TorqueMap",
    "friction_law",
    "Payload",
    "payload_runs",
    "Detector",
    "StreamingDetector",
    "check_is_fitted",
    "load_detector",
    "register_format",
    "check_detector",
    "SwitchGuard",
    "ValidityDomain",
    "CHECKS",
    "OracleDetector",
    "AlwaysOn",
    "Never",
    "VsadynError",
    "DimensionError",
    "NonFiniteError",
    "TimeAxisError",
    "StiffnessLevelError",
    "DataFileError",
    "SignalError",
    "TrainingDataError",
    "ConfigError",
    "NotFittedError",
    "RankDeficientError",
    "CheckpointError",
    "ConformanceError",
    "PhysicalConsistencyError",
    "IdentificationWarning",
]
