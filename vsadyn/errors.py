"""The library's exception family.

Every package raises these (or subclasses) so that a caller can catch one
family and read a message that says what was expected and what was found,
e.g. ``"q: expected shape (N, 2), got (N, 3)"``.
"""

from __future__ import annotations

__all__ = [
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


class VsadynError(Exception):
    """Base class of every error raised on purpose by this library."""


class DimensionError(VsadynError, ValueError):
    """An array has the wrong shape (number of samples, joints or channels)."""


class NonFiniteError(VsadynError, ValueError):
    """An input holds NaN or infinite samples where finite values are required."""


class TimeAxisError(VsadynError, ValueError):
    """A time axis is not strictly increasing, or not sampled at the stated rate."""


class StiffnessLevelError(VsadynError, ValueError):
    """A stiffness level outside the actuator's table (levels 1..4)."""


class DataFileError(VsadynError, ValueError):
    """A data file is missing, truncated, corrupted or of an unknown format."""


class SignalError(VsadynError, ValueError):
    """A recording lacks a signal that is asked for, or a signal holds values outside its domain
    (a label that is not 0/1, a decision that is not boolean)."""


class TrainingDataError(VsadynError, ValueError):
    """Training data that cannot be used: no recordings, no collision-free recording where one is
    needed, recordings at different rates or with different joint counts."""


class ConfigError(VsadynError, ValueError):
    """A configuration (scenario, protocol, model file) has an unknown or invalid entry."""


class NotFittedError(VsadynError, ValueError, AttributeError):
    """A detector or estimator was used before ``fit`` was called."""


class RankDeficientError(VsadynError, ValueError):
    """A regressor does not excite the parameters it is asked to identify."""


class CheckpointError(VsadynError, ValueError):
    """A checkpoint belongs to another architecture, channel set or format."""


class ConformanceError(VsadynError, AssertionError):
    """A detector breaks the detector protocol (raised by `vsadyn.check_detector`)."""


class PhysicalConsistencyError(VsadynError, ValueError):
    """Inertial parameters that no rigid body has: a non-positive mass, a rotational inertia that is not
    positive definite, or principal moments that break the triangle inequalities."""


class IdentificationWarning(UserWarning):
    """An identified term that the data cannot determine, or that leaves its admissible band, fell back to
    its prior (the identification card says which and why)."""
