"""What the detectors built on a compiled recursion share (`observers.adaptive`, `observers.bias_kalman`).

Both run one causal recursion of `observers._kernels` over a recording and
the same kernel on one sample at a time in their streams. What they share:

- `_RecursionDetector`: the batch runs over the recording's **good samples**
  only (``Recording.valid``), each dropped sample holding the last score and
  signal, as the stream holds its state and decision over it; the score,
  the stream and the features the threshold reads (``threshold_features``);
- `free_parts`: the collision-free training data (whole free recordings, or
  the free stretches of labelled ones, ``free_margin_s`` from every event and
  at least ``free_min_s`` long);
- `check_time`: the check of their times [s].
"""

from __future__ import annotations

import abc
import math
from typing import Sequence

import numpy as np

from vsadyn.detector import Detector, StreamingDetector, check_is_fitted
from vsadyn.detector_io import JsonDetectorIO
from vsadyn.errors import ConfigError, TrainingDataError
from vsadyn.events import collision_free_segments
from vsadyn.recording import Recording

__all__ = ["free_parts", "check_time"]


def free_parts(recordings: Sequence[Recording], free_margin_s: float, free_min_s: float) -> list[Recording]:
    """Collision-free training data: whole free recordings, or the free stretches of labelled ones.

    Parameters
    ----------
    recordings : sequence of vsadyn.Recording
    free_margin_s : float
        A stretch of a labelled recording keeps this far from every collision event [s].
    free_min_s : float
        A stretch lasts at least this long [s] (`vsadyn.collision_free_segments`).

    Returns
    -------
    list of vsadyn.Recording

    Raises
    ------
    TrainingDataError
        Nothing is collision-free.
    """
    out: list[Recording] = []
    for r in recordings:
        if r.label is None or not np.any(r.label):
            out.append(r)
        else:
            out += collision_free_segments(r, margin_s=free_margin_s, min_s=free_min_s)
    if not out:
        raise TrainingDataError(f"fit: expected collision-free training data (a recording without collisions, or "
                                f"stretches of at least {free_min_s} s, {free_margin_s} s away from every event), "
                                "got none")
    return out


def check_time(name: str, value: float, allow_zero: bool = True) -> float:
    """``value`` as a float, checked a finite non-negative (``allow_zero=False``: positive) time [s].

    Raises
    ------
    ConfigError
        Naming ``name`` and what was expected.
    """
    v = float(value)
    if not (math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
        raise ConfigError(f"{name}: expected a {'non-negative' if allow_zero else 'positive'} time [s], got {value!r}")
    return v


def _valid_rows(rec: Recording) -> np.ndarray | None:
    """Indices of the samples a stream would use (None: all of them)."""
    if rec.valid is None:
        return None
    keep = np.asarray(rec.valid, dtype=bool)
    return None if keep.all() else np.flatnonzero(keep)


def _held(values: np.ndarray, idx: np.ndarray, n: int, before: float) -> np.ndarray:
    """Rows ``values`` at ``idx`` spread over ``n`` samples, each dropped sample holding the last good row."""
    out = np.full((n,) + values.shape[1:], before)
    if idx.size:
        pos = np.searchsorted(idx, np.arange(n), side="right") - 1
        ok = pos >= 0
        out[ok] = values[pos[ok]]
    return out


class _RecursionDetector(JsonDetectorIO, Detector):
    """What the adaptive detectors share: one compiled recursion over a recording's good samples, its score and stream.

    Subclasses give `_inputs(rec)` (the kernel's arrays), `_run(inputs)` (score, per-joint signal, ...),
    `_check_rec`, `_new_stream` and, where the kernel reads time steps, `_subset`; for their files
    (`vsadyn.detector_io.JsonDetectorIO`) ``FORMAT``, ``_SAVED`` and ``_rebuild``.
    """

    _FITTED_ATTR = "threshold_"

    @property
    def threshold_features(self) -> tuple[str, ...]:
        """The features the threshold reads: ``features`` for ``threshold="dynamic"``, ``("1",)`` for a constant
        one (which therefore needs no reference or torque signal)."""
        return self.features if self.threshold == "dynamic" else ("1",)

    @abc.abstractmethod
    def _new_stream(self) -> StreamingDetector:
        """A fresh stream of this fitted detector."""

    def _subset(self, ins: tuple[np.ndarray, ...], idx: np.ndarray, recording: Recording) -> tuple[np.ndarray, ...]:
        return tuple(np.ascontiguousarray(a[idx]) for a in ins)

    def _run_recording(self, recording: Recording) -> tuple[np.ndarray, np.ndarray]:
        """Score and per-joint signal; dropped samples are skipped and hold the last values, as in the stream."""
        ins = self._inputs(recording)
        idx = _valid_rows(recording)
        if idx is None:
            return self._run(ins)[:2]
        score, sig = self._run(self._subset(ins, idx, recording))[:2]
        n = recording.n_samples
        return _held(score, idx, n, 0.0), _held(sig, idx, n, np.nan)

    def _signal(self, recording: Recording) -> np.ndarray:
        check_is_fitted(self, "threshold_")
        self._check_rec(recording)
        return self._run_recording(recording)[1]

    def score(self, recording: Recording) -> np.ndarray:
        """``max_j |e_j| / eps_j`` per sample, shape (N,); above 1 means collision."""
        check_is_fitted(self, "threshold_")
        self._check_rec(recording)
        if recording.n_samples == 0:
            return np.zeros(0)
        return self._run_recording(recording)[0]

    def stream(self) -> StreamingDetector:
        """A fresh streaming form of this fitted detector."""
        check_is_fitted(self, "threshold_")
        return self._new_stream()
