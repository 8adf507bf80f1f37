"""A Kalman filter with a bias state per joint, frozen around alarms: the textbook adaptive detector.

**`BiasKalmanDetector`** follows the protocol of `vsadyn.detector`: a Kalman
filter on the momentum with an augmented bias state per joint::

    p' = u + d + b,   d' = -d / tau_d + w_d,   b' = w_b,   z = p + v

the external torque ``d`` a first-order Gauss-Markov process (collisions are
transient; ``w_d`` of intensity ``q_tau_ext``, the external torque's process
noise, as in `observers.KalmanDisturbanceObserver`), the model error ``b`` a
slow random walk (intensity ``q_b``). Both modes use stationary gains; while
frozen (an alarm and the ``hold_s`` after it, as for
`observers.AdaptiveResidualDetector`) the bias gain is zero and ``d`` is a
random walk, so a held contact stays in ``d``. The score is ``|d| / eps``,
``eps`` the constant envelope or the CasADi-tuned threshold of the state
(``threshold="constant" | "dynamic"``, features of `observers.features`).

It is causal: batch and stream run the same compiled recursion
(`observers._kernels`) and give the same decisions bit for bit; a dropped or
non-finite sample sets ``fault`` and holds the state in the stream, and the
batch skips the recording's dropped samples the same way
(`observers.recursion`); a gap is predicted over its whole length with the
same gains.

**Files.** It saves a fitted detector as JSON (`vsadyn.detector_io`, format
``observers.BiasKalmanDetector``, version 2): the constructor's parameters
and the learned attributes (the gains, the bias start, the velocity scale,
the threshold's coefficients); the observer inputs and the streams are
rebuilt from them, bit for bit. A version-1 file is read through
``FORMAT_HISTORY``: its ``q_d``, ``budget``, ``margin``, ``margin_s`` and
``min_s`` are ``q_tau_ext``, ``fp_share``, ``threshold_margin``,
``free_margin_s`` and ``free_min_s``, and its ``threshold="state"`` is
``"dynamic"``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import scipy.linalg

from vsadyn.detector import StreamingDetector, as_recording_list, require_signals
from vsadyn.detector_io import Renamed
from vsadyn.errors import ConfigError, DimensionError, TrainingDataError
from vsadyn.recording import Recording, Sample

from . import _kernels
from .base import per_joint
from .features import (
    STATE_FEATURES,
    SampleFeatures,
    check_features,
    feature_values,
    state_signals,
    tune_threshold,
    velocity_scale,
)
from .inputs import ObserverInputs
from .recursion import _RecursionDetector, check_time, free_parts
from .thresholds import THRESHOLDS

__all__ = ["BiasKalmanDetector", "BiasKalmanStream"]


def _bias_gains(dt: float, q_tau_ext: float, q_b: float, r_p: float,
                tau_d: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Stationary gains ``[K_p, K_d, K_b]`` of the free (bias adapting) and the frozen mode, and the free pole of d."""
    a_d = math.exp(-dt / tau_d)
    F = np.array([[1.0, dt, dt], [0.0, a_d, 0.0], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    Q = np.diag([1e-12 * r_p, q_tau_ext * dt, q_b * dt])
    R = np.array([[r_p]])
    P = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
    K_free = (P @ H.T / (H @ P @ H.T + R)).ravel()
    F2 = np.array([[1.0, dt], [0.0, 1.0]])
    P2 = scipy.linalg.solve_discrete_are(F2.T, H[:, :2].T, np.diag([1e-12 * r_p, q_tau_ext * dt]), R)
    K2 = (P2 @ H[:, :2].T / (H[:, :2] @ P2 @ H[:, :2].T + R)).ravel()
    return K_free, np.array([K2[0], K2[1], 0.0]), a_d


class BiasKalmanDetector(_RecursionDetector):
    """Kalman filter with an augmented bias state per joint, frozen around alarms (see the module docstring).

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
        The identified model (link side: q, q', tau_J).
    q_tau_ext : float or array_like, shape (nj,)
        Intensity of the external torque's process noise ``w_d`` [N^2 m^2 / s].
    q_b : float or array_like, shape (nj,)
        Intensity of the bias random walk [N^2 m^2 / s] (slow: a small share of ``q_tau_ext``).
    r_p : float or array_like, shape (nj,)
        Variance of the measured momentum [N^2 m^2 s^2].
    tau_d : float
        Correlation time of the external torque [s].
    threshold, features, fp_share, threshold_margin, hold_s, max_freeze_s, v_rev, reported_stiffness, friction,
    free_margin_s, free_min_s
        As for `observers.AdaptiveResidualDetector`.

    Attributes
    ----------
    b0_ : ndarray, shape (nj,)
        Bias at the end of the calibration data (every recording starts there).
    K_free_, K_frozen_ : ndarray, shape (nj, 3)
        Stationary gains ``[K_p, K_d, K_b]`` of the free and the frozen mode.
    threshold_ : ConstantThreshold or DynamicThreshold
    """

    kind = "model-based"

    FORMAT = "observers.BiasKalmanDetector"
    FORMAT_VERSION = 2
    #: how version 1 named the parameters and the threshold's words
    FORMAT_HISTORY = {1: Renamed(params={"q_d": "q_tau_ext", "budget": "fp_share", "margin": "threshold_margin",
                                         "margin_s": "free_margin_s", "min_s": "free_min_s"},
                                 values={"threshold": {"state": "dynamic"}})}
    _SAVED = ("K_free_", "K_frozen_", "_a_free", "fs_", "_hold_n", "_max_freeze_n", "v_rev_", "_feat", "_coef", "b0_",
              "threshold_")

    def __init__(self, model: Any, q_tau_ext: Any = 6.0e-3, q_b: Any = 6.0e-9, r_p: Any = 1.0e-6,
                 tau_d: float = 0.5, threshold: str = "dynamic", features: Sequence[str] = STATE_FEATURES,
                 fp_share: float = 1e-4, threshold_margin: float = 1.0, hold_s: float = 1.0,
                 max_freeze_s: float = 3.0, v_rev: Any = None, reported_stiffness: Any = None, friction: bool = True,
                 free_margin_s: float = 0.5, free_min_s: float = 2.0) -> None:
        self.model = model
        self.q_tau_ext = q_tau_ext
        self.q_b = q_b
        self.r_p = r_p
        self.tau_d = tau_d
        self.threshold = threshold
        self.features = tuple(features)
        self.fp_share = fp_share
        self.threshold_margin = threshold_margin
        self.hold_s = hold_s
        self.max_freeze_s = max_freeze_s
        self.v_rev = v_rev
        self.reported_stiffness = reported_stiffness
        self.friction = friction
        self.free_margin_s = free_margin_s
        self.free_min_s = free_min_s

    def _check_rec(self, rec: Recording) -> None:
        if not isinstance(rec, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
        if rec.n_joints != self.inputs_.nj:
            raise DimensionError(f"recording {rec.meta.get('name', '?')!r}: expected {self.inputs_.nj} joints, "
                                 f"got {rec.n_joints}")
        require_signals(rec, self.inputs_.needed, type(self).__name__)

    def fit(self, recordings: Recording | Sequence[Recording]) -> "BiasKalmanDetector":
        """Gains from the noise model; bias start and threshold from the collision-free training data."""
        if self.threshold not in THRESHOLDS:
            raise ConfigError(f"threshold: expected one of {THRESHOLDS}, got {self.threshold!r}")
        check_features(self.features)
        check_time("hold_s", self.hold_s)
        check_time("max_freeze_s", self.max_freeze_s)
        check_time("tau_d", self.tau_d, allow_zero=False)
        recs = as_recording_list(recordings)
        fss = sorted({float(r.fs) for r in recs})
        if len(fss) != 1:
            raise TrainingDataError(f"fit: expected training recordings at one sampling rate, got {fss} Hz")
        fs = fss[0]
        self.inputs_ = ObserverInputs(self.model, "link", self.friction, self.reported_stiffness)
        nj = self.inputs_.nj
        for r in recs:
            self._check_rec(r)
        q_tau_ext, q_b, r_p = (per_joint(n, v, nj) for n, v in (("q_tau_ext", self.q_tau_ext), ("q_b", self.q_b),
                                                                ("r_p", self.r_p)))
        dt = 1.0 / fs
        Kf, Kz, a = np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros(nj)
        for j in range(nj):
            Kf[j], Kz[j], a[j] = _bias_gains(dt, q_tau_ext[j], q_b[j], r_p[j], float(self.tau_d))
        self.K_free_, self.K_frozen_, self._a_free = Kf, Kz, a
        self.fs_ = fs
        self._hold_n = int(round(self.hold_s * fs))
        self._max_freeze_n = int(round(self.max_freeze_s * fs))
        free = free_parts(recs, self.free_margin_s, self.free_min_s)
        self.v_rev_ = velocity_scale(self.v_rev, free, nj)
        self._feat = np.array([0], dtype=np.int64)
        self._coef = np.full((nj, 1), np.inf)
        self.b0_ = np.zeros(nj)
        ins = [self._inputs(f) for f in free]
        outs = [self._run(x) for x in ins]
        # the bias the calibration data end with: the model's standing error, where every recording starts
        self.b0_ = outs[-1][2]
        ds = [o[1] for o in outs]
        feats = [feature_values(self.threshold_features, x[2], x[3], x[4], self.v_rev_) for x in ins]
        self._feat, self._coef, self.threshold_ = tune_threshold(self.threshold, self.threshold_features,
                                                                 self.fp_share, self.threshold_margin, ds, feats)
        return self

    def _inputs(self, rec: Recording) -> tuple[np.ndarray, ...]:
        z, u = self.inputs_.batch(rec)
        dq, ddq, tau = state_signals(rec, self.threshold_features, self.inputs_.torque_signal)
        dt = np.zeros(rec.n_samples)
        dt[1:] = np.diff(rec.t)
        return np.ascontiguousarray(z), np.ascontiguousarray(u), dq, ddq, tau, dt

    def _state(self) -> tuple[np.ndarray, ...]:
        nj = self.inputs_.nj
        x = np.zeros((nj, 3))
        x[:, 2] = self.b0_
        return x, np.zeros(nj), np.array([0, self._hold_n + 1, 0, 1], dtype=np.int64), np.zeros(1, dtype=np.int64)

    def _run(self, ins: tuple[np.ndarray, ...], state: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z, u, dq, ddq, tau, dt = ins
        x, u_prev, counters, started = self._state() if state is None else state
        n = z.shape[0]
        score, d = np.empty(n), np.empty_like(z)
        _kernels.bias_kalman_run(z, u, dq, ddq, tau, self._feat, self._coef, self.v_rev_, self.K_free_,
                                 self.K_frozen_, self._a_free, np.ones_like(self._a_free), dt, self._hold_n,
                                 self._max_freeze_n, x, u_prev, counters, started, score, d)
        return score, d, x[:, 2].copy()

    def _subset(self, ins: tuple[np.ndarray, ...], idx: np.ndarray, recording: Recording) -> tuple[np.ndarray, ...]:
        sub = list(super()._subset(ins, idx, recording))
        sub[5] = np.concatenate([[0.0], np.diff(recording.t[idx])])  # a gap is one longer interval
        return tuple(sub)

    def residual(self, recording: Recording) -> np.ndarray:
        """The external torque estimate ``d``, shape (N, nj) [N m]."""
        return self._signal(recording)

    def _new_stream(self) -> "BiasKalmanStream":
        return BiasKalmanStream(self)

    def _rebuild(self, state: Any, path: Path | None) -> None:
        self.inputs_ = ObserverInputs(self.model, "link", self.friction, self.reported_stiffness)

    def __repr__(self) -> str:
        return f"BiasKalmanDetector(q_tau_ext={self.q_tau_ext}, q_b={self.q_b}, tau_d={self.tau_d}, threshold={self.threshold!r})"


class BiasKalmanStream(StreamingDetector):
    """Streaming form of `BiasKalmanDetector`; a gap is predicted over its whole length with the same gains.

    Parameters
    ----------
    det : BiasKalmanDetector
        A fitted detector.
    """

    def __init__(self, det: BiasKalmanDetector) -> None:
        self.det = det
        self.state = det._state()
        self.features = SampleFeatures(det.threshold_features, det.inputs_.nj, det.fs_, det.inputs_.torque_signal,
                                       need_dq=True)
        self._score = np.empty(1)
        self._d = np.empty((1, det.inputs_.nj))
        self._t: float | None = None
        self._decision = False
        self._last = float("nan")
        self.fault = False
        self.n_dropped = 0

    def last_score(self) -> float:
        return self._last

    def step(self, sample: Sample) -> bool:
        """Advance by one sample; return the raw collision decision (the previous one for a dropped sample)."""
        zu = self.det.inputs_.step(sample)
        feats = self.features.read(sample) if zu is not None else None
        t = sample.t
        if feats is None or not math.isfinite(t) or (self._t is not None and t <= self._t):
            self.fault = True
            self.n_dropped += 1
            return self._decision
        z, u = (np.asarray(v, dtype=np.float64)[None] for v in zu)
        dt = np.array([0.0 if self._t is None else t - self._t])
        d = self.det
        x, u_prev, counters, started = self.state
        _kernels.bias_kalman_run(z, u, feats[0][None], feats[1][None], feats[2][None], d._feat, d._coef, d.v_rev_, d.K_free_,
                                 d.K_frozen_, d._a_free, np.ones_like(d._a_free), dt, d._hold_n, d._max_freeze_n,
                                 x, u_prev, counters, started, self._score, self._d)
        self.features.commit()
        self._t = t
        self.fault = False
        self._last = float(self._score[0])
        self._decision = self._last > 1.0
        return self._decision
