"""The common evaluation of every detector: events, windows, continuous filter, alarms, DFn, DD, false alarms.

Definitions (all counted in samples and converted to milliseconds at the
recording's rate ``fs``):

- **collision event**: a maximal run of ``label == 1``; its *onset* is its
  first sample, its *end* the first sample after it (exclusive).
- **continuous filter** (CF) of ``n`` samples, two modes:

  * ``"causal"`` (the default): the filtered decision at sample k is 1 only
    if the raw decision was 1 at samples k-n+1 .. k. It needs nothing after
    k, and it delays every detection by n-1 samples.
  * ``"paper"``: the authors' after-the-fact removal of positive runs shorter
    than n samples; a run that survives keeps its first sample, so the
    detection time is the run's start. **This mode is acausal**: whether the
    sample at k is positive depends on up to n-1 later samples, and the
    filter's delay does not appear in DD. It exists only to reproduce the
    paper's numbers and to measure what that protocol hides.

  Both modes keep exactly the same positive runs (those of at least n raw
  positives); they differ only in where a kept run starts. ``n <= 1`` is
  the identity. A filter of ``cf_ms`` milliseconds at ``fs`` Hz uses
  ``n = ceil(cf_ms * fs / 1000)`` samples (see `cf_samples`), so the
  filter never asks for less than ``cf_ms`` of consecutive positives.

**The robot's evaluation** (``cf_mode="causal"``, the default; what every report leads with):

- **alarm**: a filtered positive raises an alarm, which triggers the robot's
  reaction and holds for the reset time (``reset_s``, default 1 s); if the
  filtered decision is still, or again, positive when the reset has passed,
  that is a new alarm (`alarm_starts`). A detector that is always on raises
  one alarm per reset time; staying on after a detection buys nothing.
- **event window**: where an alarm detects the event. It opens at the true
  contact start (the contact run, e.g. ``contact_force > 0``, that holds the
  onset) where the data know it, else ``pre_onset_ms`` (default 50 ms) before
  the onset, and closes at the event's end. A **release tolerance** of
  ``release_ms`` (default 300 ms) after the end holds the arm's ringing after
  the release: alarms that start there are *release alarms*, counted apart.
- **detection delay** (DD): the first alarm in the window minus the label
  onset (the paper's reference); DD <= 0 is an early detection (the contact
  had begun, the limit switch had not closed yet). No alarm in the window is
  a **detection failure** (DF). An alarm raised before the window and still
  held does not detect the event: it started as a false alarm.
- **false alarms** (FA): alarms that start outside every window and every
  release tolerance; in a collision-free recording every alarm. Reported per
  hour of motion, for free-motion and collision recordings apart and together.
- **delay with misses**: the share of events detected within 5, 10, 15, 20
  and 50 ms, and the median and 95th percentile of DD over all events with
  misses counted as infinite (None when the quantile falls on a miss), beside
  the mean DD over the detected events.

**The paper's evaluation** (``cf_mode="paper"``; reproduces its tables):

- **detection delay**: the first sample at or after the onset, and before the
  event's end, where the filtered decision is 1, minus the onset; none is a
  detection failure. A positive run that began before the onset and
  continues into the event detects it *at the onset* (DD = 0).
- **false positives** (FPn): rising edges of the filtered decision (starts of
  its maximal positive runs; a run that is positive at sample 0 counts as
  one). In a collision-free recording every rising edge is a false positive
  (``FPn_free``, the paper's count). In a collision recording the rising
  edges that start outside every event are counted apart
  (``FPn_collision``). With ``merge_ms > 0``, positive runs separated by a
  gap shorter than ``merge_ms`` are merged and count once (the paper's
  "successive FPs within the time step are considered as one FP"). The
  rising-edge counts are also given beside the alarms in causal rows.

- **oracle**: the earliest sample at which the true external torque exceeds
  ``k`` times the measured joint torque's noise floor on any joint
  (`vsadyn.reference.oracle_decision`); evaluated like any detector, it is the
  lower bound on DD that no causal detector can beat by much.

Everything here is vectorised over runs, not samples: one evaluation of a
4.5 M-sample test set takes milliseconds once the raw decision's runs are
known, so a 0-20 ms filter sweep over a dozen detectors is cheap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from vsadyn.errors import ConfigError, DimensionError, NonFiniteError, SignalError, TimeAxisError
from vsadyn.events import event_runs, runs
from vsadyn.reference import ORACLE_K, oracle_decision

__all__ = [
    "CF_MODES",
    "RESET_S",
    "RELEASE_MS",
    "PRE_ONSET_MS",
    "WITHIN_MS",
    "alarm_starts",
    "event_windows",
    "Evaluation",
    "events_from_labels",
    "runs_from_decision",
    "cf_samples",
    "continuous_filter",
    "filtered_runs",
    "evaluate",
    "evaluate_sweep",
    "evaluate_many",
    "unpack_trace",
    "fp_per_hour",
    "estimate_noise_std",
    "oracle_detection_times",
    "dd_vs_oracle",
    "operating_point",
    "STRENGTH_EDGES",
    "event_peaks",
    "detection_by_strength",
]

#: the continuous filter's modes: "causal" (default) and "paper" (acausal, the authors' protocol)
CF_MODES = ("causal", "paper")

#: how long an alarm holds before the detector can raise a new one [s]
RESET_S = 1.0
#: after an event's end, alarms within this tolerance are release alarms, not false alarms [ms]
RELEASE_MS = 300.0
#: where the data do not give the contact start, the window opens this long before the label onset [ms]
PRE_ONSET_MS = 50.0
#: the delays at which the share of detected events is reported [ms]
WITHIN_MS = (5.0, 10.0, 15.0, 20.0, 50.0)

#: band edges [N m] of the events' peak external joint torque in `detection_by_strength`
STRENGTH_EDGES = (0.0, 0.5, 1.0, 2.0, 4.0, math.inf)


# --------------------------------------------------------------------------- input checks
def _check_binary(name: str, a: Any, n: int | None = None) -> np.ndarray:
    """Return ``a`` as a bool array of shape (n,), or raise a specific error."""
    arr = np.asarray(a)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        exp = "(N,)" if n is None else f"({n},)"
        raise DimensionError(f"{name}: expected shape {exp}, got {arr.shape}")
    if arr.dtype == bool:
        return arr
    if arr.dtype.kind not in "biuf":
        raise SignalError(f"{name}: expected a boolean or 0/1 array, got dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        k = int(np.argmax(~np.isfinite(arr)))
        raise NonFiniteError(f"{name}: expected finite 0/1 values, got {arr[k]} at sample {k}")
    bad = (arr != 0) & (arr != 1)
    if bad.any():
        k = int(np.argmax(bad))
        raise SignalError(f"{name}: expected values 0 or 1, got {arr[k]!r} at sample {k}")
    return arr.astype(bool)


def _check_fs(fs: Any) -> float:
    try:
        f = float(fs)
    except (TypeError, ValueError):
        raise TimeAxisError(f"fs: expected a positive sampling rate [Hz], got {fs!r}") from None
    if not (math.isfinite(f) and f > 0):
        raise TimeAxisError(f"fs: expected a positive sampling rate [Hz], got {fs!r}")
    return f


def _check_mode(mode: Any) -> str:
    if mode not in CF_MODES:
        raise ConfigError(f"cf_mode: expected one of {list(CF_MODES)}, got {mode!r}")
    return mode


def _check_ms(name: str, v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a duration >= 0 [ms], got {v!r}") from None
    if not (math.isfinite(f) and f >= 0):
        raise ConfigError(f"{name}: expected a duration >= 0 [ms], got {v!r}")
    return f


# --------------------------------------------------------------------------- runs and events
def runs_from_decision(x: Any) -> tuple[np.ndarray, np.ndarray]:
    """Maximal runs of ones of a binary sequence.

    Parameters
    ----------
    x : array_like of bool or 0/1, shape (N,)

    Returns
    -------
    starts, ends : ndarray of int64, shape (R,)
        First sample of each run and the sample after its last (exclusive),
        in increasing order.
    """
    return runs(_check_binary("decision", x))


def events_from_labels(label: Any) -> tuple[np.ndarray, np.ndarray]:
    """Collision events of a label sequence.

    Parameters
    ----------
    label : array_like of 0/1, shape (N,)
        1 while the collision tool's switch is closed.

    Returns
    -------
    onsets, ends : ndarray of int64, shape (E,)
        Onset (first sample) of each event and its end (first sample after it,
        exclusive). An event still running at the last sample ends at N.
    """
    return event_runs(_check_binary("label", label))


def cf_samples(cf_ms: float, fs: float) -> int:
    """Number of samples of a continuous filter of ``cf_ms`` milliseconds at ``fs`` Hz.

    ``ceil(cf_ms * fs / 1000)`` (with a 1e-9 tolerance against rounding
    noise), so 15 ms at 1 kHz is 15 samples and 15 ms at 100 Hz is 2.
    """
    cf = _check_ms("cf_ms", cf_ms)
    f = _check_fs(fs)
    return int(math.ceil(cf * f / 1000.0 - 1e-9))


def filtered_runs(
    starts: np.ndarray, ends: np.ndarray, n: int, mode: str = "causal"
) -> tuple[np.ndarray, np.ndarray]:
    """Positive runs after a continuous filter of ``n`` samples, from the raw runs.

    Parameters
    ----------
    starts, ends : ndarray of int, shape (R,)
        Raw positive runs (as returned by `runs_from_decision`).
    n : int
        Filter length in samples; ``n <= 1`` returns the runs unchanged.
    mode : {"causal", "paper"}
        ``"causal"``: a run of length L >= n becomes positive from
        ``start + n - 1`` to its end; shorter runs vanish. ``"paper"``
        (acausal): runs shorter than n vanish, the others are kept whole.

    Returns
    -------
    starts, ends : ndarray of int64
        The filtered decision's maximal positive runs (still disjoint and
        separated by at least one negative sample).
    """
    _check_mode(mode)
    starts = np.asarray(starts, dtype=np.int64)
    ends = np.asarray(ends, dtype=np.int64)
    if n <= 1:
        return starts, ends
    keep = (ends - starts) >= n
    s, e = starts[keep], ends[keep]
    if mode == "causal":
        s = s + (n - 1)
    return s, e


def continuous_filter(decision: Any, n_samples: int, mode: str = "causal") -> np.ndarray:
    """Apply a continuous filter of ``n_samples`` samples to a raw decision.

    Parameters
    ----------
    decision : array_like of bool or 0/1, shape (N,)
        Raw decision per sample.
    n_samples : int
        Filter length; ``n_samples <= 1`` is the identity.
    mode : {"causal", "paper"}
        ``"causal"`` (default): 1 at k only if the raw decision was 1 at
        k-n+1 .. k (samples before 0 count as 0). ``"paper"``: removes positive
        runs shorter than ``n_samples`` after the fact and keeps the others
        whole; **acausal** (it reads up to n-1 future samples).

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    b = _check_binary("decision", decision)
    _check_mode(mode)
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)):
        raise ConfigError(f"n_samples: expected an integer number of samples, got {n_samples!r}")
    s, e = filtered_runs(*runs_from_decision(b), int(n_samples), mode)
    return _runs_to_mask(s, e, b.size)


def _runs_to_mask(starts: np.ndarray, ends: np.ndarray, n: int) -> np.ndarray:
    d = np.zeros(n + 1, dtype=np.int32)
    np.add.at(d, starts, 1)
    np.add.at(d, ends, -1)
    return np.cumsum(d[:n]) > 0


def _merge_runs(starts: np.ndarray, ends: np.ndarray, gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Merge runs separated by fewer than ``gap`` negative samples."""
    if gap <= 0 or starts.size < 2:
        return starts, ends
    new_group = np.concatenate(([True], (starts[1:] - ends[:-1]) >= gap))
    idx = np.flatnonzero(new_group)
    last = np.concatenate((idx[1:] - 1, [starts.size - 1]))
    return starts[idx], ends[last]


def alarm_starts(starts: Any, ends: Any, reset: int) -> np.ndarray:
    """The samples at which alarms start, from the filtered decision's positive runs.

    An alarm starts at the first positive sample and holds for ``reset``
    samples; the first positive sample at or after the end of the hold starts
    the next one (so a decision positive for T samples raises ``ceil(T / reset)``
    alarms).

    Parameters
    ----------
    starts, ends : array_like of int, shape (R,)
        Disjoint positive runs in time order (`runs_from_decision`, `filtered_runs`).
    reset : int
        Hold of an alarm [samples], at least 1.

    Returns
    -------
    ndarray of int64, shape (A,)
        Increasing alarm start samples.
    """
    reset = int(reset)
    if reset < 1:
        raise ConfigError(f"reset: expected at least one sample, got {reset}")
    out: list[np.ndarray] = []
    nxt = np.iinfo(np.int64).min  # the first sample at which a new alarm may start
    for s_, e_ in zip(np.asarray(starts, dtype=np.int64).tolist(), np.asarray(ends, dtype=np.int64).tolist()):
        k = s_ if s_ >= nxt else nxt
        if k >= e_:
            continue  # the whole run falls inside the current alarm's hold
        m = (e_ - 1 - k) // reset + 1  # alarms at k, k + reset, ... before the run ends
        out.append(np.arange(k, k + m * reset, reset, dtype=np.int64))
        nxt = k + m * reset
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def event_windows(on: np.ndarray, off: np.ndarray, contact: Any, fs: float,
                  pre_onset_ms: float = PRE_ONSET_MS) -> np.ndarray:
    """Where each event's window opens [sample]: its contact run's start, else ``pre_onset_ms`` before the onset.

    Parameters
    ----------
    on, off : ndarray of int, shape (E,)
        Event onsets and ends (`events_from_labels`).
    contact : array_like of bool, shape (N,), or None
        True while the contact is physically on (e.g. ``contact_force > 0``).
    fs : float
        Sampling rate [Hz].
    pre_onset_ms : float
        The fixed tolerance where ``contact`` is None or off at the onset [ms].

    Returns
    -------
    ndarray of int64, shape (E,)
        Never before the previous event's end nor before sample 0, never after the onset.
    """
    on = np.asarray(on, dtype=np.int64)
    off = np.asarray(off, dtype=np.int64)
    pre = int(math.ceil(_check_ms("pre_onset_ms", pre_onset_ms) * _check_fs(fs) / 1000.0 - 1e-9))
    w0 = on - pre
    if contact is not None and on.size:
        c = np.asarray(contact, dtype=bool)
        cs, ce = runs(c)
        j = np.searchsorted(cs, on, side="right") - 1  # the contact run starting at or before each onset
        inside = (j >= 0) & (ce[np.maximum(j, 0)] > on)
        w0 = np.where(inside, cs[np.maximum(j, 0)], w0)
    prev_end = np.concatenate(([0], off[:-1])) if on.size else np.zeros(0, np.int64)
    return np.minimum(np.maximum(w0, prev_end), on)


# --------------------------------------------------------------------------- the evaluation
def _stat(a: np.ndarray, fn) -> float | None:
    return None if a.size == 0 else float(fn(a))


@dataclass
class Evaluation:
    """Counts and delays of one detector on one or several recordings.

    Attributes
    ----------
    events : int
        Collision events (in collision recordings).
    detected : ndarray of bool, shape (events,)
        Whether each event was detected.
    dd_all_ms : ndarray of float, shape (events,)
        Detection delay of each event [ms], NaN for a detection failure.
    fp_free : int
        Rising edges of the filtered decision in collision-free recordings.
    fp_collision : int
        Rising edges in collision recordings that start outside every event.
    free_s, collision_s : float
        Total duration of the collision-free and the collision recordings [s].
    cf_ms : float
        The continuous filter's length [ms].
    cf_mode : str
        ``"causal"`` or ``"paper"``.
    alarms_free, alarms_collision : int
        Alarms raised in collision-free and in collision recordings (causal mode).
    fa_free, fa_collision : int
        False alarms among them (every alarm of a collision-free recording).
    release_alarms : int
        Alarms that started within the release tolerance after an event.
    has_alarms : bool
        Whether the alarm fields were evaluated (the causal mode); the paper mode has none.
    """

    events: int = 0
    detected: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    dd_all_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fp_free: int = 0
    fp_collision: int = 0
    free_s: float = 0.0
    collision_s: float = 0.0
    cf_ms: float = 0.0
    cf_mode: str = "causal"
    alarms_free: int = 0
    alarms_collision: int = 0
    fa_free: int = 0
    fa_collision: int = 0
    release_alarms: int = 0
    has_alarms: bool = False

    # ------------------------------------------------------------------ derived
    @property
    def DFn(self) -> int:
        """Number of detection failures."""
        return int(self.events - np.count_nonzero(self.detected))

    @property
    def dd_ms(self) -> np.ndarray:
        """Delays of the detected events [ms], shape (events - DFn,)."""
        return self.dd_all_ms[self.detected]

    @property
    def DD_mean_ms(self) -> float | None:
        """Mean DD over detected events [ms] (the paper's figure); None if none detected."""
        return _stat(self.dd_ms, np.mean)

    @property
    def DD_median_ms(self) -> float | None:
        return _stat(self.dd_ms, np.median)

    @property
    def DD_p95_ms(self) -> float | None:
        return _stat(self.dd_ms, lambda a: np.percentile(a, 95))

    @property
    def DD_max_ms(self) -> float | None:
        return _stat(self.dd_ms, np.max)

    @property
    def free_minutes(self) -> float:
        return self.free_s / 60.0

    @property
    def collision_minutes(self) -> float:
        return self.collision_s / 60.0

    @property
    def FP_per_hour_free(self) -> float | None:
        """Free-motion false positives per hour; None without free-motion time."""
        return fp_per_hour(self.fp_free, self.free_s)

    @property
    def FP_per_hour_collision(self) -> float | None:
        """False positives outside events per hour of collision recordings; None without them."""
        return fp_per_hour(self.fp_collision, self.collision_s)

    @property
    def FA_per_hour_free(self) -> float | None:
        """False alarms per hour of collision-free motion; None without it (or in the paper mode)."""
        return fp_per_hour(self.fa_free, self.free_s) if self.has_alarms else None

    @property
    def FA_per_hour_collision(self) -> float | None:
        """False alarms per hour of collision recordings; None without them (or in the paper mode)."""
        return fp_per_hour(self.fa_collision, self.collision_s) if self.has_alarms else None

    @property
    def FA_per_hour(self) -> float | None:
        """False alarms per hour of all motion, free and collision recordings together."""
        return fp_per_hour(self.fa_free + self.fa_collision, self.free_s + self.collision_s) \
            if self.has_alarms else None

    @property
    def early(self) -> int:
        """Detected events whose first alarm came at or before the label onset (DD <= 0)."""
        return int(np.count_nonzero(self.dd_ms <= 0.0))

    def within(self, ms: float) -> float | None:
        """Share of all events detected within ``ms`` of the onset (early detections included); None without events."""
        if self.events == 0:
            return None
        return float(np.count_nonzero(self.detected & (np.nan_to_num(self.dd_all_ms, nan=np.inf) <= ms))) / self.events

    def dd_quantile_all(self, q: float) -> float | None:
        """The q-th percentile of DD over all events, a miss counting as infinite (nearest rank) [ms].

        None when there are no events or the quantile falls on a miss.
        """
        if self.events == 0:
            return None
        a = np.sort(np.where(self.detected, self.dd_all_ms, np.inf))
        v = float(a[max(0, int(math.ceil(q / 100.0 * a.size)) - 1)])
        return v if math.isfinite(v) else None

    # ------------------------------------------------------------------ combine
    @classmethod
    def merge(cls, evaluations: Iterable["Evaluation"]) -> "Evaluation":
        """Pool several evaluations (sum the counts and durations, concatenate the delays).

        All must use the same filter (``cf_ms``, ``cf_mode``); an empty
        iterable gives an empty evaluation.
        """
        evs = list(evaluations)
        if not evs:
            return cls()
        keys = {(e.cf_ms, e.cf_mode, e.has_alarms) for e in evs}
        if len(keys) > 1:
            raise ConfigError(f"Evaluation.merge: expected one filter setting, got {sorted(keys)}")
        return cls(
            events=sum(e.events for e in evs),
            detected=np.concatenate([e.detected for e in evs]),
            dd_all_ms=np.concatenate([e.dd_all_ms for e in evs]),
            fp_free=sum(e.fp_free for e in evs),
            fp_collision=sum(e.fp_collision for e in evs),
            free_s=float(sum(e.free_s for e in evs)),
            collision_s=float(sum(e.collision_s for e in evs)),
            cf_ms=evs[0].cf_ms,
            cf_mode=evs[0].cf_mode,
            alarms_free=sum(e.alarms_free for e in evs),
            alarms_collision=sum(e.alarms_collision for e in evs),
            fa_free=sum(e.fa_free for e in evs),
            fa_collision=sum(e.fa_collision for e in evs),
            release_alarms=sum(e.release_alarms for e in evs),
            has_alarms=evs[0].has_alarms,
        )

    def as_dict(self) -> dict[str, Any]:
        """The summary as a JSON-ready dictionary (None where a delay is undefined)."""
        return {
            "cf_ms": float(self.cf_ms),
            "cf_mode": self.cf_mode,
            "events": int(self.events),
            "DFn": self.DFn,
            "DD_mean_ms": self.DD_mean_ms,
            "DD_median_ms": self.DD_median_ms,
            "DD_p95_ms": self.DD_p95_ms,
            "DD_max_ms": self.DD_max_ms,
            "FPn_free": int(self.fp_free),
            "FPn_collision": int(self.fp_collision),
            "free_minutes": float(self.free_minutes),
            "collision_minutes": float(self.collision_minutes),
            "FP_per_hour_free": self.FP_per_hour_free,
            "FP_per_hour_collision": self.FP_per_hour_collision,
            **self.alarm_dict(),
        }

    def alarm_dict(self) -> dict[str, Any]:
        """The robot's evaluation (alarms, false alarms, delays with misses); None in the paper mode."""
        keys = ("alarms_free", "alarms_collision", "FA_free", "FA_collision", "release_alarms", "FA_per_hour_free",
                "FA_per_hour_collision", "FA_per_hour", "early", "DD_p50_all_ms", "DD_p95_all_ms") \
            + tuple(_within_key(ms) for ms in WITHIN_MS)
        if not self.has_alarms:
            return dict.fromkeys(keys)
        out = {"alarms_free": int(self.alarms_free), "alarms_collision": int(self.alarms_collision),
               "FA_free": int(self.fa_free), "FA_collision": int(self.fa_collision),
               "release_alarms": int(self.release_alarms), "FA_per_hour_free": self.FA_per_hour_free,
               "FA_per_hour_collision": self.FA_per_hour_collision, "FA_per_hour": self.FA_per_hour,
               "early": self.early, "DD_p50_all_ms": self.dd_quantile_all(50.0),
               "DD_p95_all_ms": self.dd_quantile_all(95.0)}
        out.update({_within_key(ms): self.within(ms) for ms in WITHIN_MS})
        return out


def _within_key(ms: float) -> str:
    return f"within_{ms:g}ms"


def evaluate_sweep(
    label: Any,
    decision: Any,
    fs: float,
    cf_ms_list: Sequence[float] = (0.0,),
    modes: Sequence[str] = ("causal",),
    free: bool = False,
    merge_ms: float = 0.0,
    contact: Any = None,
    reset_s: float = RESET_S,
    release_ms: float = RELEASE_MS,
    pre_onset_ms: float = PRE_ONSET_MS,
) -> dict[tuple[float, str], Evaluation]:
    """`evaluate` one recording for several filter lengths and modes at once.

    The raw decision's runs, the events and their windows are found once, so a
    0-20 ms sweep costs little more than one evaluation.

    Returns
    -------
    dict (cf_ms, mode) -> Evaluation
    """
    prep = _prepare(label, decision, fs, free, merge_ms, contact, reset_s, release_ms, pre_onset_ms)
    return {(_check_ms("cf_ms", c), _check_mode(m)): _evaluate_prepared(prep, float(c), m)
            for c in cf_ms_list for m in modes}


@dataclass
class _Prepared:
    fs: float
    n: int
    free: bool
    gap: int
    lab: np.ndarray
    on: np.ndarray
    off: np.ndarray
    rs: np.ndarray
    re: np.ndarray
    w0: np.ndarray
    reset: int
    release: int


def _prepare(label: Any, decision: Any, fs: float, free: bool, merge_ms: float, contact: Any = None,
             reset_s: float = RESET_S, release_ms: float = RELEASE_MS, pre_onset_ms: float = PRE_ONSET_MS) -> _Prepared:
    f = _check_fs(fs)
    gap = int(math.ceil(_check_ms("merge_ms", merge_ms) * f / 1000.0 - 1e-9))
    dec = _check_binary("decision", decision)
    n = dec.size
    if label is None and not free:
        raise SignalError("label: expected a 0/1 array for a collision recording, got None")
    lab = np.zeros(n, bool) if label is None else _check_binary("label", label, n)
    on, off = runs_from_decision(lab)
    if free and on.size:
        raise SignalError(
            f"label: expected no collision event in a collision-free recording, got {on.size} events"
        )
    if contact is not None:
        contact = _check_binary("contact", contact, n)
    if isinstance(reset_s, bool) or not isinstance(reset_s, (int, float)) or not (math.isfinite(reset_s)
                                                                                    and reset_s > 0):
        raise ConfigError(f"reset_s: expected a positive duration [s], got {reset_s!r}")
    reset = max(1, int(round(float(reset_s) * f)))
    release = int(math.ceil(_check_ms("release_ms", release_ms) * f / 1000.0 - 1e-9))
    w0 = event_windows(on, off, contact, f, pre_onset_ms)
    rs, re = runs_from_decision(dec)
    return _Prepared(f, n, bool(free), gap, lab, on, off, rs, re, w0, reset, release)


def _evaluate_prepared(p: _Prepared, cf_ms: float, cf_mode: str) -> Evaluation:
    s, e = filtered_runs(p.rs, p.re, cf_samples(cf_ms, p.fs), cf_mode)
    on, off = p.on, p.off
    ms = 1000.0 / p.fs
    # the paper's false positives: rising edges of the filtered decision (outside every event)
    ms_, _ = _merge_runs(s, e, p.gap)
    if p.free:
        fp_free, fp_coll = int(ms_.size), 0
    else:
        fp_free = 0
        fp_coll = int(np.count_nonzero(~p.lab[ms_])) if ms_.size else 0
    dur = p.n / p.fs
    common = dict(events=int(on.size), fp_free=fp_free, fp_collision=fp_coll, free_s=dur if p.free else 0.0,
                  collision_s=0.0 if p.free else dur, cf_ms=cf_ms, cf_mode=cf_mode)
    if cf_mode == "paper":
        # the paper's detection: the first filtered run that ends after the onset, if it starts before the event's end
        if s.size:
            idx = np.searchsorted(e, on, side="right")
            first = s[np.minimum(idx, s.size - 1)]
            detected = (idx < s.size) & (first < off)
        else:
            first = np.zeros(on.size, np.int64)
            detected = np.zeros(on.size, bool)
        dd = np.where(detected, (np.maximum(first, on) - on) * ms, np.nan)
        return Evaluation(detected=detected.astype(bool), dd_all_ms=dd.astype(np.float64), **common)
    # the robot's evaluation: alarms against the event windows
    a = alarm_starts(s, e, p.reset)
    if on.size and a.size:
        idx = np.searchsorted(a, p.w0, side="left")  # the first alarm at or after each window opens
        first = a[np.minimum(idx, a.size - 1)]
        detected = (idx < a.size) & (first < off)
        j = np.searchsorted(p.w0, a, side="right") - 1  # the last window opened at or before each alarm
        jj = np.maximum(j, 0)
        in_window = (j >= 0) & (a < off[jj])
        in_release = (j >= 0) & ~in_window & (a < off[jj] + p.release)
    else:
        first = np.zeros(on.size, np.int64)
        detected = np.zeros(on.size, bool)
        in_window = in_release = np.zeros(a.size, bool)
    dd = np.where(detected, (first - on) * ms, np.nan)
    n_fa = int(np.count_nonzero(~in_window & ~in_release))
    return Evaluation(detected=detected.astype(bool), dd_all_ms=dd.astype(np.float64),
                      alarms_free=int(a.size) if p.free else 0, alarms_collision=0 if p.free else int(a.size),
                      fa_free=n_fa if p.free else 0, fa_collision=0 if p.free else n_fa,
                      release_alarms=int(np.count_nonzero(in_release)), has_alarms=True, **common)


def evaluate(
    label: Any,
    decision: Any,
    fs: float,
    cf_ms: float = 0.0,
    cf_mode: str = "causal",
    free: bool = False,
    merge_ms: float = 0.0,
    contact: Any = None,
    reset_s: float = RESET_S,
    release_ms: float = RELEASE_MS,
    pre_onset_ms: float = PRE_ONSET_MS,
) -> Evaluation:
    """Evaluate one raw decision sequence against its labels.

    Parameters
    ----------
    label : array_like of 0/1, shape (N,), or None
        Ground-truth collision label; ``None`` is allowed only with
        ``free=True`` (all zeros).
    decision : array_like of bool or 0/1, shape (N,)
        The detector's raw decision per sample (before any filter).
    fs : float
        Sampling rate [Hz].
    cf_ms : float
        Continuous filter length [ms] (0: none); see `cf_samples`.
    cf_mode : {"causal", "paper"}
        ``"causal"``: the robot's evaluation (alarms, windows); ``"paper"``: the
        paper's (acausal filter, rising edges); see the module docstring.
    free : bool
        True for a collision-free recording: every alarm (every rising edge)
        is false. Its label must hold no event.
    merge_ms : float
        The paper's rising edges separated by less than this gap [ms] count once.
    contact : array_like of bool, shape (N,), optional
        True while the contact is physically on (``contact_force > 0``): the
        event windows open at its start. Without it, ``pre_onset_ms`` before the onset.
    reset_s : float
        How long an alarm holds [s].
    release_ms : float
        Release tolerance after each event [ms].
    pre_onset_ms : float
        The window's opening before the onset where ``contact`` is not given [ms].

    Returns
    -------
    Evaluation
    """
    _check_mode(cf_mode)
    cf = _check_ms("cf_ms", cf_ms)
    prep = _prepare(label, decision, fs, free, merge_ms, contact, reset_s, release_ms, pre_onset_ms)
    return _evaluate_prepared(prep, cf, cf_mode)


def evaluate_many(
    traces: Iterable[tuple[Any, ...]],
    fs: float,
    cf_ms: float = 0.0,
    cf_mode: str = "causal",
    merge_ms: float = 0.0,
    **windows: Any,
) -> Evaluation:
    """`evaluate` each ``(label, decision, free[, contact])`` tuple and pool the results (`Evaluation.merge`).

    ``windows`` are `evaluate`'s ``reset_s``, ``release_ms``, ``pre_onset_ms``.
    """
    evs = [evaluate(*unpack_trace(tr)[:2], fs, cf_ms, cf_mode, free=unpack_trace(tr)[2], merge_ms=merge_ms,
                    contact=unpack_trace(tr)[3], **windows) for tr in traces]
    if not evs:
        return Evaluation(cf_ms=_check_ms("cf_ms", cf_ms), cf_mode=_check_mode(cf_mode),
                          has_alarms=cf_mode == "causal")
    return Evaluation.merge(evs)


def unpack_trace(trace: Sequence[Any]) -> tuple[Any, Any, bool, Any]:
    """``(label, decision, free, contact)`` from a 3- or 4-tuple (contact None when absent)."""
    if len(trace) not in (3, 4):
        raise DimensionError(f"trace: expected (label, decision, free[, contact]), got {len(trace)} items")
    return (trace[0], trace[1], bool(trace[2]), trace[3] if len(trace) == 4 else None)


def fp_per_hour(count: int, seconds: float) -> float | None:
    """False positives per hour of motion; None when ``seconds`` is 0."""
    if seconds < 0 or not math.isfinite(seconds):
        raise TimeAxisError(f"seconds: expected a duration >= 0, got {seconds!r}")
    return None if seconds == 0 else float(count) * 3600.0 / float(seconds)


# --------------------------------------------------------------------------- collision strength
def event_peaks(label: Any, signal: Any) -> np.ndarray:
    """The peak of ``|signal|`` (over the event's samples and all joints) of each labelled event.

    Parameters
    ----------
    label : array_like of 0/1, shape (N,)
    signal : array_like, shape (N,) or (N, nj)
        E.g. the true external joint torque ``tau_ext`` [N m].

    Returns
    -------
    ndarray, shape (E,)
        In the order of `events_from_labels`.
    """
    lab = _check_binary("label", label)
    x = np.asarray(signal, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] != lab.shape[0]:
        raise DimensionError(f"signal: expected shape ({lab.shape[0]},) or ({lab.shape[0]}, nj), got {x.shape}")
    on, _ = events_from_labels(lab)
    if on.size == 0:
        return np.zeros(0)
    a = np.abs(x).max(axis=1)
    if not np.all(np.isfinite(a[lab])):
        raise NonFiniteError("signal: expected finite values inside the events")
    a = np.where(lab, a, -np.inf)  # samples between events never count
    return np.maximum.reduceat(a, on)


def detection_by_strength(
    detected: Any, peaks: Any, edges: Sequence[float] = STRENGTH_EDGES
) -> list[dict[str, Any]]:
    """Detection counts per band of event strength.

    Parameters
    ----------
    detected : array_like of bool, shape (E,)
        Whether each event was detected (`Evaluation.detected`).
    peaks : array_like, shape (E,)
        Each event's strength, e.g. `event_peaks` of ``tau_ext`` [N m].
    edges : increasing sequence of float
        Band edges; band i holds ``edges[i] <= peak < edges[i + 1]``.

    Returns
    -------
    list of ``{"lo", "hi", "events", "detected"}`` (``hi`` is None for an infinite edge).
    """
    d = _check_binary("detected", detected)
    p = np.asarray(peaks, dtype=np.float64)
    if p.shape != d.shape:
        raise DimensionError(f"peaks: expected shape {d.shape} (one per event), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise NonFiniteError("peaks: expected finite values")
    e = np.asarray(edges, dtype=np.float64)
    if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0) or np.isnan(e).any():
        raise ConfigError(f"edges: expected an increasing sequence of at least two values, got {list(edges)}")
    out = []
    for lo, hi in zip(e[:-1], e[1:]):
        m = (p >= lo) & (p < hi)
        out.append({"lo": float(lo), "hi": None if math.isinf(hi) else float(hi), "events": int(m.sum()),
                    "detected": int(np.count_nonzero(d & m))})
    return out


# --------------------------------------------------------------------------- the oracle
def estimate_noise_std(signal: Any) -> np.ndarray:
    """Per-joint white-noise standard deviation of a measured signal, from its differences.

    At a high sampling rate the motion changes little from one sample to the
    next, so the first difference is dominated by the sensor noise:
    ``std(noise) = 1.4826 * MAD(diff) / sqrt(2)`` (median absolute deviation,
    robust to the few large steps of a collision).

    Parameters
    ----------
    signal : array_like, shape (N, nj)
        E.g. the measured joint torque [N m] of a collision-free recording.

    Returns
    -------
    ndarray, shape (nj,)
    """
    x = np.asarray(signal, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 3:
        raise DimensionError(f"signal: expected shape (N, nj) with N >= 3, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise NonFiniteError("signal: expected finite values")
    d = np.diff(x, axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(2.0)


def oracle_detection_times(label: Any, tau_ext: Any, noise_std: Any, fs: float, k: float = ORACLE_K) -> np.ndarray:
    """Oracle detection delay of each event [ms] (NaN where the torque never rises above the floor).

    Parameters
    ----------
    label : array_like of 0/1, shape (N,)
    tau_ext : array_like, shape (N, nj)
    noise_std : float or array_like, shape (nj,)
    fs : float
        Sampling rate [Hz].
    k : float
        Threshold in noise standard deviations.

    Returns
    -------
    ndarray, shape (E,)
        ``evaluate(label, oracle_decision(...), fs).dd_all_ms``.
    """
    dec = oracle_decision(tau_ext, noise_std, k)
    return evaluate(label, dec, fs).dd_all_ms


def dd_vs_oracle(method: Evaluation, oracle: Evaluation) -> dict[str, float | None]:
    """Compare a detector's delays with the oracle's, event by event.

    Both evaluations must cover the same events in the same order (the same
    recordings, merged in the same order).

    Returns
    -------
    dict
        ``ratio``: mean DD / mean oracle DD over the events both detected
        (None if the oracle's mean is 0 or nothing is shared);
        ``excess_mean_ms`` and ``excess_median_ms``: DD minus oracle DD over
        the same events [ms]; ``shared``: number of such events.
    """
    if method.events != oracle.events:
        raise DimensionError(
            f"dd_vs_oracle: expected the same events, got {method.events} and {oracle.events}"
        )
    both = method.detected & oracle.detected
    if not both.any():
        return {"ratio": None, "excess_mean_ms": None, "excess_median_ms": None, "shared": 0}
    a, b = method.dd_all_ms[both], oracle.dd_all_ms[both]
    mb = float(np.mean(b))
    return {
        "ratio": None if mb == 0 else float(np.mean(a)) / mb,
        "excess_mean_ms": float(np.mean(a - b)),
        "excess_median_ms": float(np.median(a - b)),
        "shared": int(both.sum()),
    }


# --------------------------------------------------------------------------- operating point
#: further row fields an operating point carries when its row has them (the robot's evaluation)
_OP_EXTRA = ("DD_p50_all_ms", "DD_p95_all_ms", "within_10ms", "within_20ms", "FA_per_hour_free",
             "FA_per_hour_collision", "FA_per_hour", "release_alarms", "early", "FPn_free", "FPn_collision")


def operating_point(
    rows: Sequence[Mapping[str, Any]],
    method: str,
    max_fp: float = 10.0,
    fp_key: str = "FPn_free",
    level: str = "total",
    cf_mode: str = "causal",
    cf_max_ms: float = 20.0,
) -> dict[str, Any]:
    """The shortest causal filter at which a detector's false positives are at most ``max_fp``.

    A causal N ms filter adds about N - 1 ms of delay, which the paper's
    protocol does not count; this is the fair head-to-head.

    Parameters
    ----------
    rows : sequence of mapping
        Result rows (`studies.report` schema) of a filter sweep.
    method : str
        The detector's name.
    max_fp : float
        Largest acceptable value of ``fp_key``.
    fp_key : str
        Row field compared with ``max_fp``: ``"FA_per_hour_free"`` (simulation:
        false alarms per hour of free motion; `studies.report` uses 10 per 45
        min), ``"FA_per_hour_collision"`` (a real stream), or the paper's
        ``"FPn_free"``.
    level : str
        Which level's rows ("total" by default, "real" for the real robot).
    cf_mode : str
        Filter mode of the sweep (``"causal"``; the paper mode hides the delay).
    cf_max_ms : float
        Longest filter considered [ms].

    Returns
    -------
    dict
        ``method, level, cf_mode, max_fp, fp_key, reached`` and, when
        reached, the row's ``cf_ms, events, DFn, DD_mean_ms, DD_median_ms,
        DD_p95_ms, DD_max_ms`` and the ``fp_key`` value; when not reached
        these are None.
    """
    _check_mode(cf_mode)
    cand = [
        r for r in rows
        if r.get("method") == method and str(r.get("level")) == str(level) and r.get("cf_mode") == cf_mode
        and float(r.get("cf_ms", math.inf)) <= cf_max_ms + 1e-9
    ]
    out: dict[str, Any] = {
        "method": method, "level": str(level), "cf_mode": cf_mode, "max_fp": float(max_fp), "fp_key": fp_key,
        "cf_max_ms": float(cf_max_ms), "reached": False, "cf_ms": None, "events": None, "DFn": None, "DD_mean_ms": None,
        "DD_median_ms": None, "DD_p95_ms": None, "DD_max_ms": None, fp_key: None,
    }
    if cand and any(fp_key not in r for r in cand):
        raise ConfigError(f"operating_point: rows of {method!r} lack the field {fp_key!r}")
    for r in sorted(cand, key=lambda r: float(r["cf_ms"])):
        v = r[fp_key]
        if v is not None and float(v) <= max_fp:
            out.update(reached=True, cf_ms=float(r["cf_ms"]))
            for key in ("events", "DFn", "DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", fp_key):
                out[key] = r.get(key)
            for key in _OP_EXTRA:
                if key in r:
                    out[key] = r[key]
            break
    return out
