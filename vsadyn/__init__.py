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

# the simulator and its data protocol
from .contact import Collision
from .motion import Reference, fourier_reference
from .sim import Scenario, simulate
from .dataset import Dataset, generate_dataset, load_dataset

__version__ = "0.1.0"

__all__ = [
    "ArmModel",
    "Friction",
    "Recording",
    "Sample",
    "Collision",
    "Reference",
    "fourier_reference",
    "Scenario",
    "simulate",
    "Dataset",
    "generate_dataset",
    "load_dataset",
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
