"""`SwitchGuard`: any detector, its threshold raised (or its alarm blanked) just after a logged level switch.

A variable-stiffness arm logs its stiffness level per sample
(``stiffness_level``); when a new spring engages, the reported torque carries
a short transient that no identified model follows (the engagement's play,
the blend of two springs). The guard wraps any fitted detector, model-based,
learned or hybrid, and for ``window_s`` seconds (at most 0.15 s) after each
logged switch divides its score by ``factor``::

    score_guarded(k) = score(k) / factor    if 0 <= t_k - t_switch < window_s
                       score(k)             otherwise

so that its decision ``score > decision_threshold`` has a threshold raised
``factor`` times; ``factor=inf`` blanks the alarm (the score is 0 there). A
switch is a sample whose level differs from the previous sample's on any joint.
A detector that decides by its own rule rather than a threshold on its score
(``decision_threshold`` None, the oracle) can only be blanked: its decision is
False in the window.

What it does not do:

- **collisions inside the window still count as events**: the guard never
  touches a recording's labels, so `vsadyn.metrics` scores a collision that
  starts in the window like any other, and the guard's cost shows up as misses
  or delays;
- **dropped samples stay faults, never alarms**: a sample with ``valid`` False
  scores 0 and raises the stream's ``fault`` flag, whatever the wrapped
  detector answers there (a non-finite value is the wrapped detector's fault).

Batch and stream take the same decisions (the stream keeps the last switch's
time stamp and the previous sample's level). The guard is causal: it reads
only the levels and time stamps up to the current sample.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .detector import Detector, StreamingDetector, as_recording_list, check_is_fitted
from .errors import CheckpointError, ConfigError
from .recording import Recording, Sample

__all__ = ["MAX_WINDOW_S", "SwitchGuard", "guarded_events", "switch_mask"]

#: the longest window the guard allows [s]
MAX_WINDOW_S = 0.15
#: a sample is in the window when ``t - t_switch < window_s - TIME_EPS`` [s] (time stamps are rounded sums)
TIME_EPS = 1e-9


def switch_mask(t: np.ndarray, stiffness_level: np.ndarray | None, window_s: float) -> np.ndarray:
    """True at the samples within ``window_s`` [s] after a logged level switch, shape (N,).

    The switch's own sample is in the window; a sample ``window_s`` after it is not.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time stamps [s].
    stiffness_level : ndarray of int, shape (N, nj), or None
        The logged levels (None: no switch, all False).
    window_s : float
        [s].
    """
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros(t.shape[0], dtype=bool)
    if stiffness_level is None or t.shape[0] < 2:
        return out
    lv = np.asarray(stiffness_level)
    sw = np.flatnonzero(np.any(lv[1:] != lv[:-1], axis=1)) + 1
    if sw.size == 0:
        return out
    # the last switch at or before each sample
    last = np.searchsorted(sw, np.arange(t.shape[0]), side="right") - 1
    has = last >= 0
    out[has] = (t[has] - t[sw[last[has]]]) < window_s - TIME_EPS
    return out


def guarded_events(recording: Recording, window_s: float, pre_onset_ms: float | None = None) -> np.ndarray:
    """Whether each collision event of a recording is touched by a guard window, shape (E,).

    An event is touched when its evaluation window (`vsadyn.metrics.event_windows`:
    from the true contact start, else ``pre_onset_ms`` before the label onset,
    to the event's end) shares a sample with a window of `switch_mask`. These
    are the events whose detection a guard can withhold. The events are those
    `vsadyn.metrics` evaluates, in its order: none in a collision-free recording
    (`vsadyn.metrics.is_free`).

    Parameters
    ----------
    recording : Recording
    window_s : float
        The guard's window after a logged level switch [s].
    pre_onset_ms : float, optional
        The window's opening before the onset without a contact signal [ms]
        (default `vsadyn.metrics.PRE_ONSET_MS`).

    Returns
    -------
    ndarray of bool, shape (E,)
    """
    from .metrics import PRE_ONSET_MS, event_windows, events_from_labels, is_free

    if not isinstance(recording, Recording):
        raise TypeError(f"recording: expected a vsadyn.Recording, got {type(recording).__name__}")
    if is_free(recording):
        return np.zeros(0, dtype=bool)
    on, off = events_from_labels(recording.label)
    contact = None if recording.contact_force is None else recording.contact_force > 0.0
    w0 = event_windows(on, off, contact, recording.fs, PRE_ONSET_MS if pre_onset_ms is None else pre_onset_ms)
    m = switch_mask(recording.t, recording.stiffness_level, float(window_s))
    c = np.concatenate(([0], np.cumsum(m, dtype=np.int64)))
    return (c[np.asarray(off, dtype=np.int64)] - c[w0]) > 0


def _dropped(rec: Recording) -> np.ndarray:
    bad = np.zeros(rec.n_samples, dtype=bool)
    if rec.valid is not None:
        bad |= ~np.asarray(rec.valid, dtype=bool)
    return bad


class SwitchGuard(Detector):
    """A detector whose threshold is raised ``factor`` times for ``window_s`` after each logged level switch.

    Parameters
    ----------
    detector : Detector
        Any detector (unfitted; `fit` fits a copy; `around` wraps a fitted one).
    window_s : float
        The window after a switch [s], 0 < window_s <= `MAX_WINDOW_S` (0.15 s).
    factor : float
        The threshold's raise inside the window (> 1); ``inf`` blanks the alarm there.

    Attributes
    ----------
    detector_ : Detector
        The fitted copy of ``detector``.
    """

    FORMAT = "vsadyn.SwitchGuard"
    FORMAT_VERSION = 1

    def __init__(self, detector: Any, window_s: float = 0.1, factor: float = math.inf) -> None:
        self.detector = detector
        self.window_s = window_s
        self.factor = factor

    @classmethod
    def around(cls, fitted: Detector, window_s: float = 0.1, factor: float = math.inf) -> SwitchGuard:
        """A guard around an already fitted detector, used as it is (no copy, no refit).

        The guarded and the plain detector then share one fit, so that a
        comparison of the two differs in the guard only. `fit` on the result
        refits a copy of ``fitted``, as for any guard.

        Parameters
        ----------
        fitted : Detector
            A fitted detector (`NotFittedError` otherwise, on the first score or stream).
        window_s, factor : float
            As for `SwitchGuard` [s], [-].

        Returns
        -------
        SwitchGuard
            Fitted: ``detector_`` is ``fitted`` itself.
        """
        out = cls(fitted, window_s=window_s, factor=factor)
        out._check_params()
        out.detector_ = fitted
        return out

    def _check_params(self) -> None:
        if not isinstance(self.detector, Detector):
            raise TypeError(f"detector: expected a vsadyn.Detector, got {type(self.detector).__name__}")
        w, f = self.window_s, self.factor
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (0 < w <= MAX_WINDOW_S):
            raise ConfigError(f"window_s: expected 0 < window_s <= {MAX_WINDOW_S} [s], got {w!r}")
        if isinstance(f, bool) or not isinstance(f, (int, float)) or math.isnan(f) or not f > 1:
            raise ConfigError(f"factor: expected a raise > 1 (inf blanks), got {f!r}")
        thr = self.detector.decision_threshold
        if thr is None and math.isinf(f):
            return  # a detector that decides by its own rule (the oracle) can be blanked
        if thr is None or not thr > 0:
            raise ConfigError(f"detector: expected a decision threshold > 0 on its score (the guard scales the "
                              f"score; a detector without one can only be blanked, factor=inf), got {thr!r}")

    @property
    def kind(self) -> str:  # the wrapped detector's family
        return getattr(self.detector, "kind", "model-based")

    @property
    def needs_truth(self) -> bool:
        return bool(getattr(self.detector, "needs_truth", False))

    @property
    def decision_threshold(self) -> float | None:
        return self.detector.decision_threshold

    def fit(self, recordings: Recording | Sequence[Recording]) -> SwitchGuard:
        """Fit a copy of the wrapped detector on ``recordings``; returns ``self``."""
        self._check_params()
        recs = as_recording_list(recordings)
        self.detector_ = copy.deepcopy(self.detector).fit(recs)
        return self

    def predict(self, recording: Recording) -> np.ndarray:
        """Raw decision per sample, shape (N,): ``score > decision_threshold``; for a detector without a decision
        threshold (blanking only), its own decision, False in each window and at a dropped sample."""
        check_is_fitted(self, "detector_")
        if self.detector_.decision_threshold is not None:
            return super().predict(recording)
        d = np.asarray(self.detector_.predict(recording), dtype=bool)
        return d & ~np.isinf(self._scale(recording))

    def _scale(self, rec: Recording) -> np.ndarray:
        """Per-sample divisor of the score: ``factor`` in a window, inf at a dropped sample, 1 elsewhere."""
        m = switch_mask(rec.t, rec.stiffness_level, float(self.window_s))
        out = np.where(m, float(self.factor), 1.0)
        out[_dropped(rec)] = math.inf
        return out

    def score(self, recording: Recording) -> np.ndarray:
        """The wrapped detector's score divided by ``factor`` in each window (0 at a dropped sample), shape (N,)."""
        check_is_fitted(self, "detector_")
        s = np.asarray(self.detector_.score(recording), dtype=np.float64)
        div = self._scale(recording)
        out = s / div
        out[np.isinf(div)] = 0.0  # blanked (or dropped): no alarm, whatever the score
        return out

    def stream(self) -> StreamingDetector:
        check_is_fitted(self, "detector_")
        return _GuardStream(self)

    # ----------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        """Write the guard (JSON) and its fitted detector beside it (``<stem>.guarded``, its own format)."""
        from . import __version__
        from .detector_io import file_sha256, to_jsonable
        from .fileio import atomic_write_json

        check_is_fitted(self, "detector_")
        path = Path(path)
        if path.is_dir():
            raise ConfigError(f"{path}: is a folder; expected a file name such as guard.json")
        if not hasattr(self.detector_, "save"):
            raise ConfigError(f"{type(self.detector_).__name__}: has no save(); the guard cannot be written")
        inner = path.with_name(path.stem + ".guarded")
        self.detector_.save(inner)
        return atomic_write_json(path, {
            "format": self.FORMAT, "version": self.FORMAT_VERSION, "vsadyn_version": __version__,
            "params": to_jsonable({"window_s": float(self.window_s), "factor": float(self.factor)}, "SwitchGuard"),
            "detector_file": {"file": inner.name, "sha256": file_sha256(inner)}})

    @classmethod
    def load(cls, path: str | Path) -> SwitchGuard:
        """The guard a file written by `save` holds; `CheckpointError` for a bad or mismatching file."""
        from .detector_io import _read_json, file_sha256, from_jsonable, load_detector

        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"{path}: no such detector file")
        d = _read_json(path)
        if not isinstance(d, dict) or d.get("format") != cls.FORMAT:
            raise CheckpointError(f"{path}: expected format {cls.FORMAT!r}, got "
                                  f"{d.get('format') if isinstance(d, dict) else type(d).__name__!r}")
        if d.get("version") != cls.FORMAT_VERSION:
            raise CheckpointError(f"{path}: expected {cls.FORMAT} version {cls.FORMAT_VERSION}, "
                                  f"got version {d.get('version')!r}")
        try:
            params: Mapping[str, Any] = from_jsonable(d["params"], path)
            df = d["detector_file"]
            inner = path.with_name(df["file"])
            digest = df["sha256"]
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"{path}: expected 'params' and 'detector_file' entries: {exc}") from exc
        if not inner.is_file() or file_sha256(inner) != digest:
            raise CheckpointError(f"{path}: the guarded detector's file {inner.name} is missing or does not match "
                                  "its checksum")
        det = load_detector(inner)
        out = cls(det, window_s=params["window_s"], factor=params["factor"])
        out._check_params()
        out.detector_ = det
        return out


class _GuardStream(StreamingDetector):
    """`SwitchGuard`'s stream: the wrapped stream's decision, withheld in a window and at a dropped sample."""

    def __init__(self, guard: SwitchGuard) -> None:
        self.guard = guard
        self.inner = guard.detector_.stream()
        self.window = float(guard.window_s) - TIME_EPS
        self.blank = math.isinf(float(guard.factor))
        self.factor = float(guard.factor)
        thr = guard.detector_.decision_threshold
        self.thr = math.nan if thr is None else float(thr)  # a finite factor has one (`_check_params`)
        self.prev_level: tuple | None = None
        self.t_switch = -math.inf
        self.fault = False
        self._score = float("nan")

    def last_score(self) -> float:
        return self._score

    def step(self, sample: Sample) -> bool:
        lv = sample.stiffness_level
        if lv is not None:
            key = tuple(np.asarray(lv).tolist())
            if self.prev_level is not None and key != self.prev_level:
                self.t_switch = float(sample.t)
            self.prev_level = key
        decision = bool(self.inner.step(sample))
        self.fault = bool(getattr(self.inner, "fault", False)) or not sample.valid
        if not sample.valid:
            self._score = 0.0
            return False
        in_window = 0.0 <= float(sample.t) - self.t_switch < self.window
        if not in_window:
            self._score = float(self.inner.last_score())
            return decision
        if self.blank:
            self._score = 0.0
            return False
        s = float(self.inner.last_score())
        if math.isnan(s):
            raise ConfigError("SwitchGuard: a finite factor needs the wrapped stream's last_score(); "
                              "use factor=inf (blanking) with this detector")
        self._score = s / self.factor
        return bool(self._score > self.thr)
