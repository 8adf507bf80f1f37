"""Residual detectors on a robot's own torque map (`vsadyn.TorqueMap`), for robots without a model here.

A commercial arm that logs its controller's model torque ``tau_dyn`` but has no
joint torque sensor (the Doosan stream of `vsadyn.io`) can still be monitored
by a model-based residual: the torque map identified on collision-free data
(`identification.fit_torque_map`) predicts the measured motor torque, and

    r_j = tau_m,j - (a_j tau_dyn,j + b_j + tau_f,j(q'_j) [+ tau_pos,j(q_j)])

(the position term where the map has one, `vsadyn.TorqueMap`) is compared with a threshold:

- `TorqueMapResidual`: the residual, with the residual-source face the hybrid
  detector expects (``residual``, ``reset``, ``step``);
- `TorqueMapResidualDetector`: a detector on that residual, with a constant
  envelope or the CasADi-tuned dynamic threshold (``threshold="constant" |
  "dynamic"``; features ``1, |q'|, |q''_ref|, |tau|`` of `observers.features`),
  tuned on the collision-free stretches of the training recordings
  (`vsadyn.collision_free_segments`, ``free_margin_s`` from every event and
  at least ``free_min_s`` long).

`TorqueMapResidualDetector` saves and loads as JSON (`vsadyn.detector_io`,
format ``observers.TorqueMapResidualDetector``, version 2: the map's
`vsadyn.TorqueMap` description, the parameters and the fitted threshold).
A file of version 1 (written under the format name
``observers.ResidualDetector``; `vsadyn.detector_io.RENAMED_FORMATS`) is read
through its ``FORMAT_HISTORY``: its ``margin_s`` and ``min_s`` are
``free_margin_s`` and ``free_min_s``.

The map is instantaneous, so both are causal. ``q''_ref`` is the recording's
``ddq_ref`` when it has one, else the backward difference of ``dq_ref``
(`observers.features.reference_acceleration`, causal: zero at the first
sample); the threshold is tuned on the backward difference of ``dq_ref``
(`with_reference_acceleration`).
"""

from __future__ import annotations

import copy
from typing import Any, Sequence

import numpy as np

from vsadyn.detector import Detector, StreamingDetector, as_recording_list, check_is_fitted, require_signals
from vsadyn.detector_io import JsonDetectorIO, Renamed
from vsadyn.errors import ConfigError, DimensionError, TrainingDataError
from vsadyn.events import collision_free_segments
from vsadyn.model import TorqueMap
from vsadyn.recording import Recording, Sample

from .base import sample_signal
from .features import SampleFeatures, feature_matrix, with_reference_acceleration
from .thresholds import DEFAULT_FEATURES, THRESHOLDS, ConstantThreshold, DynamicThreshold

__all__ = ["TorqueMapResidual", "TorqueMapResidualDetector", "TorqueMapResidualStream", "RESIDUAL_FEATURES"]

#: the dynamic threshold's features of a `TorqueMapResidualDetector` ("tau" is the map's torque signal)
RESIDUAL_FEATURES = DEFAULT_FEATURES


class TorqueMapResidual:
    """``r = tau - TorqueMap.predict(ref, v)`` per sample; see the module docstring.

    Parameters
    ----------
    torque_map : vsadyn.TorqueMap
        The identified map (the caller fits it: `identification.fit_torque_map`).

    Attributes
    ----------
    fault : bool
        True after a dropped or non-finite sample until the next good one.
    """

    def __init__(self, torque_map: TorqueMap) -> None:
        if not isinstance(torque_map, TorqueMap):
            raise TypeError(f"torque_map: expected a vsadyn.TorqueMap, got {type(torque_map).__name__}")
        self.map = torque_map
        self.nj = torque_map.n_joints
        # torque, reference, velocity and, with a position term, the angle (`vsadyn.TorqueMap.signals`)
        self.signals = torque_map.signals
        self.reset()

    def _check(self, rec: Recording) -> None:
        if not isinstance(rec, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
        if rec.n_joints != self.nj:
            raise DimensionError(f"recording {rec.meta.get('name', '?')!r}: expected {self.nj} joints (the torque "
                                 f"map's), got {rec.n_joints}")
        require_signals(rec, self.signals, "the torque map")

    def residual(self, rec: Recording) -> np.ndarray:
        """Residual at every sample, shape (N, nj) [units of the torque signal]."""
        self._check(rec)
        tau, ref, v, *angle = (rec.signal(s) for s in self.signals)
        return tau - self.map.predict(ref, v, *angle)

    def reset(self) -> None:
        """Forget the past (the last residual and the fault flag)."""
        self._last: np.ndarray | None = None
        self.fault = False

    def step(self, sample: Sample) -> np.ndarray:
        """Residual of one sample, shape (nj,); a dropped or non-finite sample repeats the last one (NaN before any)."""
        vals = [sample_signal(sample, s) for s in self.signals] if sample.valid else [None]
        r = None
        if all(v is not None and np.shape(v) == (self.nj,) for v in vals):
            tau, ref, v, *angle = (np.asarray(x, dtype=np.float64) for x in vals)
            r = tau - self.map.predict(ref, v, *angle)
            if not np.all(np.isfinite(r)):
                r = None
        if r is None:
            self.fault = True
            return np.full(self.nj, np.nan) if self._last is None else self._last
        self.fault = False
        self._last = r
        return r


class TorqueMapResidualDetector(JsonDetectorIO, Detector):
    """A detector on a torque map's residual: `TorqueMapResidual` against a constant or CasADi-tuned threshold.

    Parameters
    ----------
    torque_map : vsadyn.TorqueMap
        The identified map (fitted by the caller on collision-free training data).
    threshold : {"constant", "dynamic"}
        The constant envelope or the dynamic threshold of the state (features `RESIDUAL_FEATURES`).
    free_margin_s, free_min_s : float
        The collision-free stretches the threshold is tuned on keep ``free_margin_s``
        [s] away from every event and last at least ``free_min_s`` [s].

    Attributes
    ----------
    residual_ : TorqueMapResidual
    threshold_ : ConstantThreshold or DynamicThreshold
    n_free_samples_ : int
    fs_ : float
    """

    kind = "model-based"
    FORMAT = "observers.TorqueMapResidualDetector"
    FORMAT_VERSION = 2
    #: how version 1 (format ``observers.ResidualDetector``) named the parameters
    FORMAT_HISTORY = {1: Renamed(params={"margin_s": "free_margin_s", "min_s": "free_min_s"})}
    _FITTED_ATTR = "residual_"
    _SAVED = ("threshold_", "n_free_samples_", "fs_")

    def __init__(self, torque_map: TorqueMap, threshold: str = "dynamic", free_margin_s: float = 0.5,
                 free_min_s: float = 2.0) -> None:
        self.torque_map = torque_map
        self.threshold = threshold
        self.free_margin_s = free_margin_s
        self.free_min_s = free_min_s

    def _features(self, rec: Recording) -> np.ndarray:
        return feature_matrix(rec, RESIDUAL_FEATURES, self.torque_map.torque_signal)

    def fit(self, recordings: Recording | Sequence[Recording]) -> "TorqueMapResidualDetector":
        """Tune the threshold on the collision-free stretches of the training recordings."""
        if self.threshold not in THRESHOLDS:
            raise ConfigError(f"threshold: expected 'constant' or 'dynamic', got {self.threshold!r}")
        residual = TorqueMapResidual(self.torque_map)
        recs = as_recording_list(recordings)
        for r in recs:
            residual._check(r)
        free = [s for r in recs
                for s in collision_free_segments(r, margin_s=self.free_margin_s, min_s=self.free_min_s)]
        if not free:
            raise TrainingDataError(f"fit: no collision-free stretch of at least {self.free_min_s} s, "
                                    f"{self.free_margin_s} s away from every event, to tune the threshold on")
        if self.threshold == "dynamic":
            free = [with_reference_acceleration(s) for s in free]
        res = [np.abs(residual.residual(s)) for s in free]
        if self.threshold == "dynamic":
            th = DynamicThreshold(features=RESIDUAL_FEATURES)
            self.threshold_ = th.fit(res, [self._features(s) for s in free])
        else:
            self.threshold_ = ConstantThreshold().fit(res)
        self.residual_ = residual
        self.n_free_samples_ = int(sum(s.n_samples for s in free))
        self.fs_ = float(free[0].fs)
        return self

    def _eps(self, rec: Recording) -> np.ndarray:
        if isinstance(self.threshold_, DynamicThreshold):
            return self.threshold_.value(self._features(rec))
        return self.threshold_.value(n=rec.n_samples)

    def score(self, recording: Recording) -> np.ndarray:
        """``max_j |r_j| / eps_j`` per sample, shape (N,); above 1 means collision."""
        check_is_fitted(self, "residual_")
        r = np.abs(self.residual_.residual(recording))
        if r.shape[0] == 0:
            return np.zeros(0)
        return np.max(r / self._eps(recording), axis=1)

    def stream(self) -> "TorqueMapResidualStream":
        """A fresh streaming form of this fitted detector."""
        check_is_fitted(self, "residual_")
        return TorqueMapResidualStream(self)

    def _rebuild(self, state: Any, path: Any) -> None:
        self.residual_ = TorqueMapResidual(self.torque_map)

    def __repr__(self) -> str:
        return (f"TorqueMapResidualDetector(threshold={self.threshold!r}, free_margin_s={self.free_margin_s}, "
                f"free_min_s={self.free_min_s})")


class TorqueMapResidualStream(StreamingDetector):
    """Streaming form of `TorqueMapResidualDetector`: a dropped or non-finite sample sets ``fault`` and repeats the
    last decision.

    The dynamic threshold's features are those of `observers.features.SampleFeatures` (``q''_ref``: the
    sample's ``ddq_ref``, else the difference of ``dq_ref`` since the last good sample).

    Parameters
    ----------
    det : TorqueMapResidualDetector
        A fitted detector.
    """

    def __init__(self, det: TorqueMapResidualDetector) -> None:
        self.fs = det.fs_
        self.residual = copy.deepcopy(det.residual_)
        self.residual.reset()
        th = det.threshold_
        self._coef = th.coef_ if isinstance(th, DynamicThreshold) else None
        self._eps = None if self._coef is not None else np.asarray(th.eps_, dtype=np.float64)
        self.features = SampleFeatures(RESIDUAL_FEATURES, self.residual.nj, det.fs_, det.torque_map.torque_signal)
        self._decision = False
        self._score = float("nan")
        self.fault = False

    def last_score(self) -> float:
        return self._score

    def step(self, sample: Sample) -> bool:
        """Advance by one sample; return the raw collision decision."""
        r = np.abs(self.residual.step(sample))
        if self.residual.fault:
            self.fault = True
            return self._decision
        if self._coef is not None:
            phi = self.features.row(sample)
            if phi is None:
                self.fault = True
                return self._decision
            eps = np.einsum("jf,jf->j", phi, self._coef)
            if not np.all(np.isfinite(eps)):
                self.fault = True
                return self._decision
            self.features.commit()
        else:
            eps = self._eps
        self.fault = False
        self._score = float(np.max(r / eps))
        self._decision = self._score > 1.0
        return self._decision
