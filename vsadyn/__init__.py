"""vsadyn: a two-link arm with discrete variable stiffness actuators, its simulator and data protocols."""

from .config import DEFAULT_CONFIG, default_config, load_scenario, merge_config
from .errors import (
    CheckpointError,
    ConfigError,
    DataFileError,
    DimensionError,
    NonFiniteError,
    NotFittedError,
    RankDeficientError,
    StiffnessLevelError,
    TimeAxisError,
    VsadynError,
)
from .model import ArmModel, Friction
from .recording import Recording, Sample

__version__ = "0.1.0"

__all__ = [
    "ArmModel",
    "Friction",
    "Recording",
    "Sample",
    "DEFAULT_CONFIG",
    "default_config",
    "load_scenario",
    "merge_config",
    "VsadynError",
    "DimensionError",
    "NonFiniteError",
    "TimeAxisError",
    "StiffnessLevelError",
    "DataFileError",
    "ConfigError",
    "NotFittedError",
    "RankDeficientError",
    "CheckpointError",
    "__version__",
]
