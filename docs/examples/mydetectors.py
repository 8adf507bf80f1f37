"""A detector class of your own: the one the guide's "Your own detector" page and its gallery example use.

Importable by name, so that ``python -m studies.compare --methods MOB-const mydetectors:TorqueStep`` runs
it beside the library's detectors (`studies.methods.external_method`), from the folder that holds this file.
"""

from collections import deque

import numpy as np

from vsadyn import Detector, DimensionError, StreamingDetector, check_is_fitted
from vsadyn.detector import as_recording_list, require_signals


class TorqueStep(Detector):
    """Joint-torque step over a short lag, over a threshold tuned on collision-free motion."""

    kind = "model-based"  # its family in the reports: it reads no network, needs no collision data
    train_splits = ("train_free",)  # studies.compare fits it on the collision-free motion

    def __init__(self, lag_ms=20.0, margin=1.5):
        self.lag_ms = lag_ms  # parameters only: nothing is computed here
        self.margin = margin

    def _steps(self, rec):
        require_signals(rec, ["tau_J"], "TorqueStep")
        if rec.n_joints != self.n_joints_:
            raise DimensionError(f"expected {self.n_joints_} joints, got {rec.n_joints}")
        past = np.maximum(np.arange(rec.n_samples) - self.lag_, 0)  # sample k - lag (the first sample before it)
        return np.abs(rec.tau_J - rec.tau_J[past])

    def fit(self, recordings):
        recs = as_recording_list(recordings)
        self.n_joints_ = recs[0].n_joints
        self.lag_ = max(1, round(self.lag_ms * recs[0].fs / 1000.0))  # samples
        peak = np.max([self._steps(r).max(axis=0) for r in recs], axis=0)  # the largest step of free motion
        self.threshold_ = self.margin * peak  # per joint [N m]
        return self

    def score(self, recording):
        check_is_fitted(self, "threshold_")
        return (self._steps(recording) / self.threshold_).max(axis=1)  # > 1: a collision

    def stream(self):
        check_is_fitted(self, "threshold_")
        return TorqueStepStream(self)


class TorqueStepStream(StreamingDetector):
    """The same decisions, one sample at a time."""

    def __init__(self, det):
        self.det, self.past, self.fault = det, deque(maxlen=det.lag_ + 1), False

    def step(self, sample):
        tau = sample.tau_J
        if not sample.valid or tau is None or not np.all(np.isfinite(tau)):
            self.fault = True  # a dropped sample: no decision from it, no crash
            return False
        self.fault = False
        self.past.append(np.asarray(tau, dtype=np.float64))
        steps = np.abs(self.past[-1] - self.past[0])
        return bool((steps / self.det.threshold_).max() > self.det.decision_threshold)
