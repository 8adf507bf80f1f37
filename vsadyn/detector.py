"""The detector protocol shared by observer-based, learned and hybrid detectors.

Every detector has the same face, so a study is one loop over a list:

- ``fit(train_recordings) -> self``: learns what it needs (thresholds,
  normalisation, weights). Parameters live in ``__init__``; learned attributes
  end in ``_``; refitting with the same seed reproduces the result.
- ``score(recording) -> ndarray, shape (N,)``: raw score per sample.
- ``predict(recording) -> ndarray[bool], shape (N,)``: raw decision per sample,
  before any continuous filter.
- ``stream() -> StreamingDetector``: ``step(sample) -> bool`` gives the same
  decisions one `Sample` at a time, as on the robot.

Causality is a contract: the decision at sample k depends only on samples 0..k.

`vsadyn.check_detector` is the conformance suite every detector of the
library passes (`vsadyn.checks`).
"""

from __future__ import annotations

import abc
import time
from typing import Any, Iterable, Sequence

import numpy as np

from .errors import NotFittedError, SignalError, TrainingDataError
from .recording import Recording, Sample

__all__ = [
    "KINDS",
    "Detector",
    "StreamingDetector",
    "check_is_fitted",
    "as_recording_list",
    "require_signals",
    "streaming_step_us",
]


#: the families of detectors (`Detector.kind`)
KINDS = ("model-based", "learned", "hybrid", "reference")


class StreamingDetector(abc.ABC):
    """One-sample-at-a-time form of a fitted detector.

    ``fault`` is True after a dropped or non-finite sample until the detector
    has recovered (documented per detector); such a sample never crashes the
    stream and never produces a silent zero.
    """

    fault: bool = False

    @abc.abstractmethod
    def step(self, sample: Sample) -> bool:
        """Advance by one sample and return the raw collision decision."""

    def last_score(self) -> float:  # pragma: no cover - optional
        return float("nan")


class Detector(abc.ABC):
    """Base class of every detector (see the module docstring for the protocol)."""

    #: "model-based", "learned", "hybrid" or "reference" (reads ground truth or nothing: not a robot's detector)
    kind: str = "model-based"
    #: True for a reference detector whose stream reads ground truth (`Sample.tau_ext`)
    needs_truth: bool = False
    #: the threshold ``predict`` applies to ``score``: ``predict(rec) == score(rec) > decision_threshold``.
    #: 1.0 here (a score is a residual over its tuned threshold); a learned detector's is its probability
    #: threshold; None for a detector whose decision is no threshold on its score (then it has no trade-off
    #: curve). `vsadyn.check_detector` checks the identity; `vsadyn.metrics` scales it for the trade-off curve.
    decision_threshold: float | None = 1.0

    @abc.abstractmethod
    def fit(self, recordings: Sequence[Recording]) -> "Detector":
        """Learn from training recordings; returns ``self``."""

    @abc.abstractmethod
    def score(self, recording: Recording) -> np.ndarray:
        """Raw score per sample, shape (N,)."""

    def predict(self, recording: Recording) -> np.ndarray:
        """Raw decision per sample (bool, shape (N,)), before any continuous filter: ``score > decision_threshold``."""
        return self.score(recording) > self.decision_threshold

    @abc.abstractmethod
    def stream(self) -> StreamingDetector:
        """A fresh streaming form of this fitted detector."""

    def predict_stream(self, recording: Recording) -> np.ndarray:
        """Decisions from `stream` over a whole recording (slow; for checks)."""
        s = self.stream()
        return np.fromiter((s.step(x) for x in recording.samples(self.needs_truth)), dtype=bool,
                           count=recording.n_samples)


def check_is_fitted(obj: object, attribute: str) -> None:
    """Raise `NotFittedError` unless ``obj`` has the learned attribute ``attribute``.

    Parameters
    ----------
    obj : object
        A detector (or any estimator).
    attribute : str
        The learned attribute ``fit`` sets (ending in ``_``, e.g. ``"threshold_"``).

    Raises
    ------
    NotFittedError
        ``obj`` has no ``attribute``: ``fit`` was not called.
    """
    if getattr(obj, attribute, None) is None:
        raise NotFittedError(
            f"this {type(obj).__name__} is not fitted yet; call fit(train_recordings) before using it"
        )


def as_recording_list(recordings: Recording | Iterable[Recording]) -> list[Recording]:
    """Accept one recording or an iterable of them; refuse anything else clearly."""
    if isinstance(recordings, Recording):
        return [recordings]
    try:
        out = list(recordings)
    except TypeError:
        raise TypeError(f"expected a vsadyn.Recording or a list of them, got {type(recordings).__name__}") from None
    if not out:
        raise TrainingDataError("expected at least one training recording, got none")
    for r in out:
        if not isinstance(r, Recording):
            raise TypeError(f"expected vsadyn.Recording objects, got {type(r).__name__}")
    return out


def require_signals(recording: Recording, names: Iterable[str], who: str = "this detector") -> None:
    """Raise `SignalError` naming the first signal in ``names`` that the recording lacks."""
    if not isinstance(recording, Recording):
        raise TypeError(f"expected a vsadyn.Recording, got {type(recording).__name__}")
    for n in names:
        v = getattr(recording, n, None) if n in recording.__dataclass_fields__ else None
        if v is None and n not in recording.extras:
            raise SignalError(f"recording {recording.meta.get('name', '?')!r} has no signal {n!r}, which {who} needs")


def streaming_step_us(detector: Any, recording: Recording, n: int = 2000, warmup: int = 200) -> float:
    """Mean wall time [us] of one ``stream().step(sample)`` over the first ``n`` samples of ``recording``.

    ``detector`` is a fitted `Detector` or anything else with a ``stream()``
    whose ``step(sample)`` runs one sample (a residual source, an estimator).
    A first stream runs ``warmup`` samples (buffers, caches), then a fresh
    stream is timed; the samples are built before timing starts.
    """
    truth = bool(getattr(detector, "needs_truth", False))
    samples = [recording.sample(k, truth) for k in range(min(n, recording.n_samples))]
    if not samples:
        raise SignalError("streaming_step_us: the recording has no samples")
    s = detector.stream()
    for x in samples[:warmup]:
        s.step(x)
    s = detector.stream()
    t0 = time.perf_counter()
    for x in samples:
        s.step(x)
    return (time.perf_counter() - t0) / len(samples) * 1e6
