"""One detector's evaluation on recordings: `Evaluation`, `evaluate` and its sweep, event strength, the oracle.

The definitions are those of `vsadyn.metrics` (its module docstring).
Everything is vectorised over runs, not samples: one evaluation of a
4.5 M-sample test set takes milliseconds once the raw decision's runs are
known, so a 0-20 ms filter sweep over a dozen detectors is cheap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from ..errors import ConfigError, DimensionError, NonFiniteError, SignalError, TimeAxisError
from ..reference import ORACLE_K, oracle_decision
from .alarms import (
    PRE_ONSET_MS,
    RELEASE_MS,
    RESET_S,
    _check_binary,
    _check_fs,
    _check_mode,
    _check_ms,
    _merge_runs,
    alarm_starts,
    cf_samples,
    event_windows,
    events_from_labels,
    filtered_runs,
    reset_samples,
    runs_from_decision,
)

__all__ = [
    "WITHIN_MS",
    "STRENGTH_EDGES",
    "Evaluation",
    "evaluate",
    "evaluate_sweep",
    "evaluate_many",
    "unpack_trace",
    "fp_per_hour",
    "event_peaks",
    "detection_by_strength",
    "estimate_noise_std",
    "oracle_detection_times",
    "dd_vs_oracle",
]

#: the delays at which the share of detected events is reported [ms]
WITHIN_MS = (5.0, 10.0, 15.0, 20.0, 50.0)

#: band edges [N m] of the events' peak external joint torque in `detection_by_strength`
STRENGTH_EDGES = (0.0, 0.5, 1.0, 2.0, 4.0, math.inf)


# --------------------------------------------------------------------------- the evaluation
def _stat(a: np.ndarray, fn) -> float | None:
    return None if a.size == 0 else float(fn(a))


@dataclass
class Evaluation:
    """Counts and delays of one detector on one or several recordings.

    Parameters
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

    Parameters
    ----------
    label, decision, fs, free, merge_ms, contact, reset_s, release_ms, pre_onset_ms
        As in `evaluate`.
    cf_ms_list : sequence of float
        Continuous filter lengths [ms].
    modes : sequence of {"causal", "paper"}
        Filter modes.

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
    reset = reset_samples(reset_s, f)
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

    Parameters
    ----------
    traces : iterable of tuple
        One ``(label, decision, free[, contact])`` tuple per recording (see `evaluate`).
    fs : float
        Sampling rate [Hz].
    cf_ms : float
        Continuous filter length [ms].
    cf_mode : {"causal", "paper"}
        Filter mode.
    merge_ms : float
        The paper's false-positive merging gap [ms].
    **windows
        ``reset_s`` [s], ``release_ms`` [ms], ``pre_onset_ms`` [ms] (`evaluate`).

    Returns
    -------
    Evaluation
        The pooled counts and delays.
    """
    evs = [evaluate(*unpack_trace(tr)[:2], fs, cf_ms, cf_mode, free=unpack_trace(tr)[2], merge_ms=merge_ms,
                    contact=unpack_trace(tr)[3], **windows) for tr in traces]
    if not evs:
        return Evaluation(cf_ms=_check_ms("cf_ms", cf_ms), cf_mode=_check_mode(cf_mode),
                          has_alarms=cf_mode == "causal")
    return Evaluation.merge(evs)


def unpack_trace(trace: Sequence[Any]) -> tuple[Any, Any, bool, Any]:
    """``(label, decision, free, contact)`` from a 3- or 4-tuple (contact None when absent).

    Parameters
    ----------
    trace : sequence
        ``(label, decision, free)`` or ``(label, decision, free, contact)``.

    Returns
    -------
    label, decision, free, contact
    """
    if len(trace) not in (3, 4):
        raise DimensionError(f"trace: expected (label, decision, free[, contact]), got {len(trace)} items")
    return (trace[0], trace[1], bool(trace[2]), trace[3] if len(trace) == 4 else None)


def fp_per_hour(count: int, seconds: float) -> float | None:
    """False positives per hour of motion; None when ``seconds`` is 0.

    Parameters
    ----------
    count : int
        False positives (or alarms).
    seconds : float
        Duration of motion they were counted in [s].

    Returns
    -------
    float or None
        ``count / (seconds / 3600)``.

    Examples
    --------
    >>> from vsadyn.metrics import fp_per_hour
    >>> fp_per_hour(10, 2700.0)
    13.333333333333334
    """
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

    Parameters
    ----------
    method : Evaluation
        The detector's evaluation.
    oracle : Evaluation
        The oracle's, on the same events.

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
