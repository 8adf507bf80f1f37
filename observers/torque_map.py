"""Residual detectors on a robot's own torque map (`vsadyn.TorqueMap`), for robots without a model here.

A commercial arm that logs its controller's model torque ``tau_dyn`` but has no
joint torque sensor (the Doosan stream of `vsadyn.io`) can still be monitored
by a model-based residual: the torque map identified on collision-free data
(`identification.fit_torque_map`) predicts the measured motor torque, and

    r_j = tau_m,j - (a_j tau_dyn,j + b_j + tau_f,j(q'_j))

is compared with a threshold:

- `TorqueMapResidual`: the residual, with the residual-source face the hybrid
  detector expects (``residual``, ``reset``, ``step``);
- `ResidualDetector`: the residual and a constant envelope or CasADi-tuned
  dynamic threshold (features ``1, |q'|, |q''_ref|, |tau|``), tuned on the
  collision-free stretches of the training recordings (`vsadyn.collision_free_segments`).

`ResidualDetector` saves and loads as JSON (`vsadyn.detector_io`, format
``observers.ResidualDetector``, version 1: the map's `vsadyn.TorqueMap`
description, the parameters and the fitted threshold).

The map is instantaneous, so both are causal. ``q''_ref`` is the recording's
``ddq_ref`` when it has one, else the backward difference of ``dq_ref``
(`with_reference_acceleration`, causal: zero at the first sample).
"""

from __future__ import annotations

import copy
from typing import Any, Sequence

import numpy as np

from vsadyn.detector import Detector, StreamingDetector, as_recording_list, check_is_fitted, require_signals
from vsadyn.detector_io import JsonDetectorIO
from vsadyn.errors import ConfigError, DimensionError, SignalError, TrainingDataError
from vsadyn.events import collision_free_segments
from vsadyn.model import TorqueMap
from vsadyn.recording import Recording, Sample, causal_velocity

from .thresholds import ConstantThreshold, DynamicThreshold

__all__ = ["TorqueMapResidual", "ResidualDetector", "ResidualStream", "with_reference_acceleration",
           "RESIDUAL_FEATURES"]

#: the dynamic threshold's features of a `ResidualDetector` ("tau" is the map's torque signal)
RESIDUAL_FEATURES = ("1", "dq", "ddq_ref", "tau")


def with_reference_acceleration(rec: Recording) -> Recording:
    """A copy with ``ddq_ref`` = backward difference of ``dq_ref`` (causal; 0 at the first sample)."""
    if rec.dq_ref is None:
        raise SignalError(f"recording {rec.meta.get('name', '?')!r} has no dq_ref to differentiate")
    out = copy.copy(rec)
    dd = causal_velocity(rec.dq_ref, rec.fs)
    out.ddq_ref = dd
    return out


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
        self.signals = (torque_map.torque_signal, torque_map.reference_signal, torque_map.velocity_signal)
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
        tau, ref, v = (rec.signal(s) for s in self.signals)
        return tau - self.map.predict(ref, v)

    def reset(self) -> None:
        self._last: np.ndarray | None = None
        self.fault = False

    @staticmethod
    def _read(sample: Sample, name: str) -> Any:
        return getattr(sample, name, None) if name in Sample.__dataclass_fields__ else sample.extras.get(name)

    def step(self, sample: Sample) -> np.ndarray:
        """Residual of one sample, shape (nj,); a dropped or non-finite sample repeats the last one (NaN before any)."""
        vals = [self._read(sample, s) for s in self.signals] if sample.valid else [None]
        r = None
        if all(v is not None and np.shape(v) == (self.nj,) for v in vals):
            tau, ref, v = (np.asarray(x, dtype=np.float64) for x in vals)
            r = tau - self.map.predict(ref, v)
            if not np.all(np.isfinite(r)):
                r = None
        if r is None:
            self.fault = True
            return np.full(self.nj, np.nan) if self._last is None else self._last
        self.fault = False
        self._last = r
        return r


class ResidualDetector(JsonDetectorIO, Detector):
    """Threshold on a `TorqueMapResidual` (constant envelope or CasADi-tuned dynamic threshold).

    Parameters
    ----------
    torque_map : vsadyn.TorqueMap
        The identified map (fitted by the caller on collision-free training data).
    threshold : {"constant", "dynamic"}
    margin_s, min_s : float
        The collision-free stretches the threshold is tuned on keep ``margin_s``
        [s] away from every event and last at least ``min_s`` [s].

    Attributes (after `fit`)
    ------------------------
    residual_ : TorqueMapResidual
    threshold_ : ConstantThreshold or DynamicThreshold
    n_free_samples_ : int
    fs_ : float
    """

    kind = "model-based"
    FORMAT = "observers.ResidualDetector"
    _FITTED_ATTR = "residual_"
    _SAVED = ("threshold_", "n_free_samples_", "fs_")

    def __init__(self, torque_map: TorqueMap, threshold: str = "dynamic", margin_s: float = 0.5,
                 min_s: float = 2.0) -> None:
        self.torque_map = torque_map
        self.threshold = threshold
        self.margin_s = margin_s
        self.min_s = min_s

    def _features(self, rec: Recording) -> np.ndarray:
        rec = rec if rec.ddq_ref is not None else with_reference_acceleration(rec)
        tau = rec.signal(self.torque_map.torque_signal)
        cols = [np.ones_like(rec.q), np.abs(rec.dq), np.abs(rec.ddq_ref), np.abs(tau)]
        return np.stack(cols, axis=2)

    def fit(self, recordings: Recording | Sequence[Recording]) -> "ResidualDetector":
        """Tune the threshold on the collision-free stretches of the training recordings."""
        if self.threshold not in ("constant", "dynamic"):
            raise ConfigError(f"threshold: expected 'constant' or 'dynamic', got {self.threshold!r}")
        residual = TorqueMapResidual(self.torque_map)
        recs = as_recording_list(recordings)
        for r in recs:
            residual._check(r)
        free = [s for r in recs for s in collision_free_segments(r, margin_s=self.margin_s, min_s=self.min_s)]
        if not free:
            raise TrainingDataError(f"fit: no collision-free stretch of at least {self.min_s} s, {self.margin_s} s "
                                    "away from every event, to tune the threshold on")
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

    def stream(self) -> "ResidualStream":
        check_is_fitted(self, "residual_")
        return ResidualStream(self)

    def _rebuild(self, state: Any, path: Any) -> None:
        self.residual_ = TorqueMapResidual(self.torque_map)

    def __repr__(self) -> str:
        return f"ResidualDetector(threshold={self.threshold!r}, margin_s={self.margin_s}, min_s={self.min_s})"


class ResidualStream(StreamingDetector):
    """Streaming form of `ResidualDetector`: a dropped or non-finite sample sets ``fault`` and repeats the last decision."""

    def __init__(self, det: ResidualDetector) -> None:
        self.fs = det.fs_
        self.residual = copy.deepcopy(det.residual_)
        self.residual.reset()
        th = det.threshold_
        self._coef = th.coef_ if isinstance(th, DynamicThreshold) else None
        self._eps = None if self._coef is not None else np.asarray(th.eps_, dtype=np.float64)
        self._tau = det.torque_map.torque_signal
        self._prev_dq_ref: np.ndarray | None = None
        self._decision = False
        self._score = float("nan")
        self.fault = False

    def last_score(self) -> float:
        return self._score

    def _reference_acceleration(self, sample: Sample) -> np.ndarray | None:
        if sample.ddq_ref is not None:
            return np.asarray(sample.ddq_ref, dtype=np.float64)
        if sample.dq_ref is None:
            return None
        dq_ref = np.asarray(sample.dq_ref, dtype=np.float64)
        dd = np.zeros_like(dq_ref) if self._prev_dq_ref is None else (dq_ref - self._prev_dq_ref) * self.fs
        self._prev_dq_ref = dq_ref
        return dd

    def step(self, sample: Sample) -> bool:
        r = np.abs(self.residual.step(sample))
        if self.residual.fault:
            self.fault = True
            return self._decision
        if self._coef is not None:
            dd = self._reference_acceleration(sample)
            tau = TorqueMapResidual._read(sample, self._tau)
            if dd is None or sample.dq is None or tau is None:
                self.fault = True
                return self._decision
            phi = np.stack([np.ones_like(dd), np.abs(sample.dq), np.abs(dd), np.abs(np.asarray(tau))], axis=1)
            eps = np.einsum("jf,jf->j", phi, self._coef)
            if not np.all(np.isfinite(eps)):
                self.fault = True
                return self._decision
        else:
            eps = self._eps
        self.fault = False
        self._score = float(np.max(r / eps))
        self._decision = self._score > 1.0
        return self._decision
