"""Collision detectors built on the observers, following the detector protocol of `vsadyn.detector`.

- `MomentumObserverDetector`: generalized momentum observer (link or motor side).
- `KalmanObserverDetector`: Kalman disturbance observer.

Both share `ObserverDetector`:

- ``fit(train)`` builds the observer at the training data's rate and tunes the
  threshold on the **collision-free** training recordings (those whose label
  is all zero, or every recording when none carries labels);
- ``score(rec)`` is ``max_i |r_i| / eps_i`` (the residual-to-threshold ratio);
- ``predict(rec)`` is ``score > 1``;
- ``isolate(rec)`` names the link that was hit: the most distal joint over its
  threshold (a hit on link ``j`` loads joints ``0..j`` only), ``-1`` when none;
- ``stream().step(sample)`` gives the same decisions one sample at a time.

**Which payload.** ``payload="declared"`` (the default) reads the payload each
recording declares, ``"none"`` none, ``"true"`` the recording's true payload
(ground truth: `observers.inputs`). With ``"true"`` the detector reads the
truth: its ``kind`` is ``"reference"`` and ``needs_truth`` is True (its stream
is fed ``Recording.sample(k, truth=True)``), a reference row beside the oracle
(the observer on a world's true model and payload), not a robot's detector.

**Dropped samples in the stream.** A sample that the observer cannot use (see
`observers.base`) or whose threshold features are missing or non-finite sets
``fault``, holds the observer state and returns the **previous decision**
(False before the first good sample); `last_score` is held likewise (NaN before
the first good sample). The next good sample clears ``fault``.

**Thresholds.** ``threshold="constant"`` or ``"dynamic"`` (`observers.THRESHOLDS`,
the words of every detector here) or a threshold object; the dynamic one reads
the state features of `observers.features` (``1, |q'|, |q''_ref|, |tau|`` by
default, ``tau`` being the torque the observer reads and ``q''_ref`` the
recording's own ``ddq_ref``, ``ddq_fallback=False``).

**Files.** ``save(path)`` writes a fitted detector as JSON (`vsadyn.detector_io`:
format ``observers.MomentumObserverDetector``, version 1, or
``observers.KalmanObserverDetector``, version 2): the constructor's parameters
(the model as its `vsadyn.ArmModel` description, or Pinocchio's serialisation
of a plain ``pinocchio.Model``; the threshold's settings) and the learned
attributes (``threshold_`` with its envelope or coefficients, ``fs_``).
``load(path)`` (or `vsadyn.load_detector`) rebuilds the observer from them:
scores, decisions and streams are bit for bit those of the saved detector. A
``KalmanObserverDetector`` file of version 1 is read through its
``FORMAT_HISTORY``: its ``q_tau`` is ``q_tau_ext``.
"""

from __future__ import annotations

import abc

import copy
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from vsadyn.detector import Detector, StreamingDetector, as_recording_list, check_is_fitted
from vsadyn.detector_io import JsonDetectorIO, Renamed
from vsadyn.errors import ConfigError, TrainingDataError
from vsadyn.recording import Recording, Sample

from .features import SampleFeatures, feature_matrix
from .kalman import KalmanDisturbanceObserver
from .momentum import MomentumObserver
from .thresholds import ConstantThreshold, DynamicThreshold

__all__ = ["ObserverDetector", "MomentumObserverDetector", "KalmanObserverDetector", "Isolation", "ObserverStream",
           "collision_free"]


def collision_free(recordings: Sequence[Recording]) -> list[Recording]:
    """The recordings whose label is all zero; all of them if none carries a label.

    Raises `TrainingDataError` when labels exist but no recording is collision-free.

    Parameters
    ----------
    recordings : sequence of Recording

    Returns
    -------
    list of Recording
    """
    recs = list(recordings)
    labelled = [r for r in recs if r.label is not None]
    if not labelled:
        return recs
    free = [r for r in recs if r.label is None or not np.any(r.label)]
    if not free:
        raise TrainingDataError(
            "fit: expected at least one collision-free training recording (label all 0) to tune the threshold, "
            f"got {len(recs)} recordings that all contain collisions"
        )
    return free


@dataclass
class Isolation:
    """Result of `ObserverDetector.isolate`.

    Parameters
    ----------
    link : ndarray of int8, shape (N,)
        Link hit (0-based), the most distal joint over its threshold; -1 for none.
    tau_ext : ndarray, shape (N, nj)
        External joint torque estimate (the residual) [N m].
    over : ndarray of bool, shape (N, nj)
        Joints over their thresholds.
    """

    link: np.ndarray
    tau_ext: np.ndarray
    over: np.ndarray


def _most_distal(over: np.ndarray) -> np.ndarray:
    nj = over.shape[1]
    rev = over[:, ::-1]
    idx = nj - 1 - np.argmax(rev, axis=1)
    return np.where(over.any(axis=1), idx, -1).astype(np.int8)


class ObserverDetector(JsonDetectorIO, Detector):
    """Residual observer + threshold as a detector (see the module docstring).

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
        The model the observer trusts (nominal, identified or true).
    threshold : {"constant", "dynamic"} or a ConstantThreshold / DynamicThreshold
        An unfitted threshold (copied at `fit`); the words (`observers.THRESHOLDS`) use the defaults.
    side : {"link", "motor"}
    friction, reported_stiffness, closed_form
        See `observers.inputs.ObserverInputs`.
    payload : {"declared", "true", "none"}
        Which payload of each recording the model carries (`observers.inputs.PAYLOADS`; the module docstring).

    Attributes
    ----------
    observer_ : MomentumObserver or KalmanDisturbanceObserver
    threshold_ : ConstantThreshold or DynamicThreshold
    fs_ : float
        Sampling rate of the training data [Hz].
    """

    _FITTED_ATTR = "observer_"
    _SAVED = ("threshold_", "fs_")

    def __init__(self, model: Any, threshold: Any = "constant", side: str = "link", friction: bool = True,
                 reported_stiffness: Any = None, closed_form: bool | None = None, payload: str = "declared") -> None:
        self.model = model
        self.threshold = threshold
        self.side = side
        self.friction = friction
        self.reported_stiffness = reported_stiffness
        self.closed_form = closed_form
        self.payload = payload

    @property
    def kind(self) -> str:  # type: ignore[override]
        """``"model-based"``; ``"reference"`` when it reads the true payload (ground truth)."""
        return "reference" if self.payload == "true" else "model-based"

    @property
    def needs_truth(self) -> bool:  # type: ignore[override]
        """Whether its stream reads ground truth (the true payload, ``payload="true"``)."""
        return self.payload == "true"

    # ------------------------------------------------------------- hooks
    @abc.abstractmethod
    def _make_observer(self, fs: float) -> MomentumObserver | KalmanDisturbanceObserver:
        ...

    def _observer_kwargs(self, fs: float) -> dict[str, Any]:
        return dict(side=self.side, fs=fs, friction=self.friction, reported_stiffness=self.reported_stiffness,
                    closed_form=self.closed_form, payload=self.payload)

    def _threshold_template(self) -> ConstantThreshold | DynamicThreshold:
        th = self.threshold
        if isinstance(th, str):
            if th == "constant":
                return ConstantThreshold()
            if th == "dynamic":
                return DynamicThreshold()
            raise ConfigError(f"threshold: expected 'constant', 'dynamic' or a threshold object, got {th!r}")
        if isinstance(th, (ConstantThreshold, DynamicThreshold)):
            return copy.deepcopy(th)
        raise ConfigError(f"threshold: expected 'constant', 'dynamic' or a threshold object, got {type(th).__name__}")

    # ------------------------------------------------------------- fit
    def fit(self, recordings: Recording | Sequence[Recording]) -> "ObserverDetector":
        """Build the observer and tune the threshold on the collision-free training recordings."""
        recs = collision_free(as_recording_list(recordings))
        fss = sorted({float(r.fs) for r in recs})
        if len(fss) != 1:
            raise TrainingDataError(f"fit: expected training recordings at one sampling rate, got {fss} Hz")
        njs = sorted({r.n_joints for r in recs})
        if len(njs) != 1:
            raise TrainingDataError(f"fit: expected training recordings of one joint count, got {njs}")
        obs = self._make_observer(fss[0])
        th = self._threshold_template()
        residuals = [obs.residual(r) for r in recs]
        if isinstance(th, DynamicThreshold):
            th.fit(residuals, [self._features(r, th, obs) for r in recs])
        else:
            th.fit(residuals)
        self.observer_ = obs
        self.threshold_ = th
        self.fs_ = fss[0]
        return self

    # ----------------------------------------------------------- batched
    @staticmethod
    def _features(rec: Recording, th: Any, obs: Any) -> np.ndarray:
        """The dynamic threshold's features (`observers.features.feature_matrix`), shape (N, nj, nf).

        ``q''_ref`` is the recording's own ``ddq_ref`` (a recording without one is refused, a sample without one
        dropped), as the observers have always read it.
        """
        return feature_matrix(rec, th.feature_names, obs.inputs.torque_signal, ddq_fallback=False)

    def residual(self, recording: Recording) -> np.ndarray:
        """External torque estimate (the observer's residual), shape (N, nj) [N m]."""
        check_is_fitted(self, "observer_")
        return self.observer_.residual(recording)

    def thresholds(self, recording: Recording) -> np.ndarray:
        """Threshold per sample and joint, shape (N, nj) [N m]."""
        check_is_fitted(self, "threshold_")
        if isinstance(self.threshold_, DynamicThreshold):
            return self.threshold_.value(self._features(recording, self.threshold_, self.observer_))
        return self.threshold_.value(n=recording.n_samples)

    def score(self, recording: Recording) -> np.ndarray:
        """``max_i |r_i| / eps_i`` per sample, shape (N,); above 1 means collision."""
        check_is_fitted(self, "observer_")
        r = self.residual(recording)
        eps = self.thresholds(recording)
        return (np.abs(r) / eps).max(axis=1) if r.shape[0] else np.zeros(0)

    def isolate(self, recording: Recording) -> Isolation:
        """Which link was hit at each sample and the external torque estimate (see `Isolation`)."""
        r = self.residual(recording)
        over = np.abs(r) / self.thresholds(recording) > 1.0
        return Isolation(link=_most_distal(over), tau_ext=r, over=over)

    def stream(self) -> "ObserverStream":
        """A fresh streaming form of this fitted detector."""
        check_is_fitted(self, "observer_")
        return ObserverStream(self)

    def _rebuild(self, state: Any, path: Any) -> None:
        self.observer_ = self._make_observer(self.fs_)

    def __repr__(self) -> str:
        extra = "" if self.payload == "declared" else f", payload={self.payload!r}"
        return f"{type(self).__name__}(side={self.side!r}, threshold={self.threshold!r}{extra})"


class MomentumObserverDetector(ObserverDetector):
    """Generalized momentum observer + threshold.

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
    gains : float or array_like, shape (nj,)
        Observer gains ``K_O`` [rad/s].
    threshold, side, friction, reported_stiffness, closed_form, payload
        See `ObserverDetector`.
    """

    FORMAT = "observers.MomentumObserverDetector"

    def __init__(self, model: Any, gains: Any = 50.0, threshold: Any = "constant", side: str = "link",
                 friction: bool = True, reported_stiffness: Any = None,
                 closed_form: bool | None = None, payload: str = "declared") -> None:
        super().__init__(model, threshold, side, friction, reported_stiffness, closed_form, payload)
        self.gains = gains

    def _make_observer(self, fs: float) -> MomentumObserver:
        return MomentumObserver(self.model, gains=self.gains, **self._observer_kwargs(fs))


class KalmanObserverDetector(ObserverDetector):
    """Kalman disturbance observer + threshold.

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
    q_tau_ext, q_p, r_p : float or array_like, shape (nj,)
        Noise intensities: the external torque's process noise [N^2 m^2 / s], the momentum model error's
        [N^2 m^2 s] and the measured momentum's variance [N^2 m^2 s^2] (see `KalmanDisturbanceObserver`).
    implementation : {"fast", "filterpy"}
    threshold, side, friction, reported_stiffness, closed_form, payload
        See `ObserverDetector`.
    """

    FORMAT = "observers.KalmanObserverDetector"
    FORMAT_VERSION = 2
    #: how version 1 named the external torque's process noise
    FORMAT_HISTORY = {1: Renamed(params={"q_tau": "q_tau_ext"})}

    def __init__(self, model: Any, q_tau_ext: Any = 6.0e-3, q_p: Any = 0.0, r_p: Any = 1.0e-6,
                 threshold: Any = "constant", side: str = "link", friction: bool = True,
                 reported_stiffness: Any = None, closed_form: bool | None = None,
                 implementation: str = "fast", payload: str = "declared") -> None:
        super().__init__(model, threshold, side, friction, reported_stiffness, closed_form, payload)
        self.q_tau_ext = q_tau_ext
        self.q_p = q_p
        self.r_p = r_p
        self.implementation = implementation

    def _make_observer(self, fs: float) -> KalmanDisturbanceObserver:
        return KalmanDisturbanceObserver(self.model, q_tau_ext=self.q_tau_ext, q_p=self.q_p, r_p=self.r_p,
                                         implementation=self.implementation, **self._observer_kwargs(fs))


class ObserverStream(StreamingDetector):
    """One-sample-at-a-time form of a fitted `ObserverDetector` (see the module docstring).

    Parameters
    ----------
    det : ObserverDetector
        A fitted detector.

    Attributes
    ----------
    observer : MomentumObserver or KalmanDisturbanceObserver
        A private copy of the detector's observer, reset.
    fault : bool
    n_dropped : int
    link : int
        Isolation at the last good sample (-1 none).
    """

    def __init__(self, det: ObserverDetector) -> None:
        self.observer = copy.deepcopy(det.observer_)
        self.observer.reset()
        th = det.threshold_
        nj = self.observer.nj
        self.nj = nj
        self._dynamic = isinstance(th, DynamicThreshold)
        if self._dynamic:
            self.features = SampleFeatures(th.feature_names, nj, det.fs_, self.observer.inputs.torque_signal,
                                           ddq_fallback=False)
            self._coef = [list(map(float, th.coef_[j])) for j in range(nj)]
        else:
            self._eps = [float(e) for e in th.eps_]
        self._two = nj == 2 and self.observer.inputs.fast
        self.fault = False
        self.n_dropped = 0
        self.link = -1
        self._decision = False
        self._score = float("nan")
        self._r: tuple[float, ...] | None = None

    def last_score(self) -> float:
        return self._score

    @property
    def tau_ext(self) -> np.ndarray:
        """External torque estimate at the last good sample [N m] (NaN before the first)."""
        return np.full(self.nj, np.nan) if self._r is None else np.array(self._r)

    def _thresholds(self, s: Sample) -> list[float] | None:
        if not self._dynamic:
            return self._eps
        cols = self.features.columns(s)
        if cols is None:
            return None
        nj = self.nj
        eps = [0.0] * nj
        for j in range(nj):
            c = self._coef[j]
            e = 0.0
            for f, col in enumerate(cols):
                e += c[f] * col[j]
            eps[j] = e
        if not math.isfinite(sum(eps)):
            return None
        return eps

    def step(self, sample: Sample) -> bool:
        """Advance by one sample; return the raw collision decision."""
        eps = self._thresholds(sample) if sample.valid else None
        if eps is None:
            self.fault = True
            self.n_dropped += 1
            return self._decision
        r = self.observer.step_fast(sample)
        if self.observer.fault or r is None:
            self.fault = True
            self.n_dropped += 1
            return self._decision
        if self._dynamic:
            self.features.commit()
        self.fault = False
        self._r = r
        if self._two:
            a0 = abs(r[0]) / eps[0]
            a1 = abs(r[1]) / eps[1]
            sc = a0 if a0 >= a1 else a1
            self.link = 1 if a1 > 1.0 else (0 if a0 > 1.0 else -1)
        else:
            ratios = [abs(r[j]) / eps[j] for j in range(self.nj)]
            sc = max(ratios)
            self.link = -1
            for j in range(self.nj - 1, -1, -1):
                if ratios[j] > 1.0:
                    self.link = j
                    break
        self._score = sc
        self._decision = sc > 1.0
        return self._decision
