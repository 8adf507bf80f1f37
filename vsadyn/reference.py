"""Reference detectors: rows every study reports beside the real detectors.

- `OracleDetector`: the true external torque above ``k`` sigma of the torque
  noise on some joint. It reads ground truth (``tau_ext``), so it bounds what a
  causal detector can reach; no robot can run it.
- `ConstantDetector`: always on (``AlwaysOn``) or never (``Never``): the two
  trivial detectors an evaluation must not let win.

They follow the detector protocol (`vsadyn.detector`) and pass
`vsadyn.check_detector` like every other detector.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .detector import Detector, StreamingDetector, as_recording_list, check_is_fitted
from .detector_io import JsonDetectorIO
from .errors import ConfigError, DimensionError, NonFiniteError, SignalError
from .recording import Recording, Sample

__all__ = ["ORACLE_K", "oracle_decision", "OracleDetector", "OracleStream", "ConstantDetector", "AlwaysOn", "Never"]

#: the oracle's threshold in units of the joint torque noise standard deviation
ORACLE_K = 3.0


def _noise_std(noise_std: Any, nj: int) -> np.ndarray:
    sd = np.asarray(noise_std, dtype=np.float64)
    if sd.ndim == 0:
        sd = np.full(nj, float(sd))
    if sd.shape != (nj,):
        raise DimensionError(f"noise_std: expected shape ({nj},), got {sd.shape}")
    if not np.all(np.isfinite(sd)) or np.any(sd <= 0):
        raise NonFiniteError(f"noise_std: expected positive finite values, got {sd.tolist()}")
    return sd


def _check_k(k: Any) -> float:
    if not (isinstance(k, (int, float)) and math.isfinite(k) and k > 0):
        raise ConfigError(f"k: expected a positive number of standard deviations, got {k!r}")
    return float(k)


def oracle_decision(tau_ext: Any, noise_std: Any, k: float = ORACLE_K) -> np.ndarray:
    """The oracle's decision: the true external torque is above the sensor noise on some joint.

    Parameters
    ----------
    tau_ext : array_like, shape (N, nj)
        True external joint torque [N m] (ground truth of the simulator).
    noise_std : float or array_like, shape (nj,)
        Standard deviation of the measured joint torque's noise [N m] (from
        the sensor configuration, or `studies.metrics.estimate_noise_std`).
    k : float
        Threshold in noise standard deviations (default `ORACLE_K` = 3: a
        3-sigma excursion, about 0.3 % of the noise samples per joint).

    Returns
    -------
    ndarray of bool, shape (N,)
        ``any_j |tau_ext[:, j]| > k * noise_std[j]``.
    """
    te = np.asarray(tau_ext, dtype=np.float64)
    if te.ndim != 2:
        raise DimensionError(f"tau_ext: expected shape (N, nj), got {te.shape}")
    if not np.all(np.isfinite(te)):
        raise NonFiniteError("tau_ext: expected finite values")
    sd = _noise_std(noise_std, te.shape[1])
    return np.any(np.abs(te) > _check_k(k) * sd, axis=1)


class OracleDetector(JsonDetectorIO, Detector):
    """The earliest possible detection: ``|tau_ext|`` above ``k`` sigma of the torque noise on some joint.

    Parameters
    ----------
    noise_std : float or array_like, shape (nj,)
        Standard deviation of the measured joint torque's noise [N m]; the caller
        passes it (e.g. the sensor's data sheet or `studies.metrics.estimate_noise_std`).
    k : float
        Threshold in noise standard deviations (`ORACLE_K`).

    Attributes
    ----------
    noise_std_ : ndarray, shape (nj,)
    n_joints_ : int

    ``score`` is ``max_j |tau_ext_j| / (k sigma_j)``; ``predict`` is
    `oracle_decision` (the same comparison the stream makes).
    """

    kind = "reference"
    decision_threshold = None  # its decision is its own rule, not a threshold to scale
    needs_truth = True
    FORMAT = "vsadyn.OracleDetector"
    _FITTED_ATTR = "noise_std_"
    _SAVED = ("noise_std_", "n_joints_")

    def __init__(self, noise_std: Any, k: float = ORACLE_K) -> None:
        self.noise_std = noise_std
        self.k = k

    def fit(self, recordings: Recording | Sequence[Recording]) -> "OracleDetector":
        """Check the noise level against the recordings' joints; nothing is learned."""
        recs = as_recording_list(recordings)
        nj = recs[0].n_joints
        self.noise_std_ = _noise_std(self.noise_std, nj)
        _check_k(self.k)
        self.n_joints_ = nj
        return self

    def _tau_ext(self, recording: Recording) -> np.ndarray:
        check_is_fitted(self, "noise_std_")
        if not isinstance(recording, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(recording).__name__}")
        if recording.n_joints != self.n_joints_:
            raise DimensionError(f"recording {recording.meta.get('name', '?')!r}: expected {self.n_joints_} joints, "
                                 f"got {recording.n_joints}")
        if recording.tau_ext is None:
            raise SignalError(f"recording {recording.meta.get('name', '?')!r} has no signal 'tau_ext' (the true "
                              "external torque), which the oracle needs")
        return recording.tau_ext

    def score(self, recording: Recording) -> np.ndarray:
        te = self._tau_ext(recording)
        if te.shape[0] == 0:
            return np.zeros(0)
        return (np.abs(te) / (float(self.k) * self.noise_std_)).max(axis=1)

    def predict(self, recording: Recording) -> np.ndarray:
        return oracle_decision(self._tau_ext(recording), self.noise_std_, self.k)

    def stream(self) -> "OracleStream":
        check_is_fitted(self, "noise_std_")
        return OracleStream(self)

    def __repr__(self) -> str:
        return f"OracleDetector(noise_std={self.noise_std!r}, k={self.k!r})"


class OracleStream(StreamingDetector):
    """Streaming oracle: reads ``sample.tau_ext`` (ground truth); a sample without it is a fault."""

    def __init__(self, det: OracleDetector) -> None:
        self.limit = float(det.k) * det.noise_std_
        self.fault = False
        self._decision = False
        self._score = float("nan")

    def last_score(self) -> float:
        return self._score

    def step(self, sample: Sample) -> bool:
        te = sample.tau_ext if sample.valid else None
        if te is None or np.shape(te) != self.limit.shape or not np.all(np.isfinite(te)):
            self.fault = True
            return self._decision
        self.fault = False
        a = np.abs(np.asarray(te, dtype=np.float64))
        self._score = float((a / self.limit).max())
        self._decision = bool(np.any(a > self.limit))
        return self._decision


class ConstantDetector(JsonDetectorIO, Detector):
    """A detector whose decision never changes: always positive (``on=True``) or never.

    ``fit`` only records the joint count (nothing is learned); ``score`` is 1.0
    or 0.0 per sample and ``predict`` is ``score > 0.5``. An evaluation that
    such a detector could win is broken: it is a reference row of every study.

    Parameters
    ----------
    on : bool
        The constant decision.
    """

    kind = "reference"
    decision_threshold = None  # its decision is its own rule, not a threshold to scale
    FORMAT = "vsadyn.ConstantDetector"
    _FITTED_ATTR = "n_joints_"
    _SAVED = ("n_joints_",)

    def __init__(self, on: bool) -> None:
        self.on = on

    def fit(self, recordings: Recording | Sequence[Recording]) -> "ConstantDetector":
        if not isinstance(self.on, (bool, np.bool_)):
            raise ConfigError(f"on: expected True or False, got {self.on!r}")
        self.n_joints_ = as_recording_list(recordings)[0].n_joints
        return self

    def score(self, recording: Recording) -> np.ndarray:
        check_is_fitted(self, "n_joints_")
        if not isinstance(recording, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(recording).__name__}")
        if recording.n_joints != self.n_joints_:
            raise DimensionError(f"recording {recording.meta.get('name', '?')!r}: expected {self.n_joints_} joints, "
                                 f"got {recording.n_joints}")
        return np.full(recording.n_samples, 1.0 if self.on else 0.0)

    def predict(self, recording: Recording) -> np.ndarray:
        return self.score(recording) > 0.5

    def stream(self) -> "ConstantStream":
        check_is_fitted(self, "n_joints_")
        return ConstantStream(bool(self.on))

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class ConstantStream(StreamingDetector):
    """The stream of a `ConstantDetector`; a dropped sample raises ``fault`` and answers the same."""

    def __init__(self, on: bool) -> None:
        self.on = on
        self.fault = False

    def last_score(self) -> float:
        return 1.0 if self.on else 0.0

    def step(self, sample: Sample) -> bool:
        ok = sample.valid and sample.q is not None and bool(np.all(np.isfinite(sample.q)))
        self.fault = not ok
        return self.on


class AlwaysOn(ConstantDetector):
    """Always positive: detects every event at once and raises one alarm per reset time."""

    FORMAT = "vsadyn.AlwaysOn"

    def __init__(self) -> None:
        super().__init__(True)


class Never(ConstantDetector):
    """Never positive: no false alarm, and every event missed."""

    FORMAT = "vsadyn.Never"

    def __init__(self) -> None:
        super().__init__(False)
