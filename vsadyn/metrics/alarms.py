"""Runs, events, the continuous filter, alarms and event windows: the evaluation's building blocks.

The definitions are those of `vsadyn.metrics` (its module docstring). Every
function here works on plain arrays, in samples; `cf_samples` converts a
filter length in milliseconds at a rate ``fs``. `AlarmFilter` is the
streaming form of the causal filter and the alarm, for a robot's control
loop: it raises exactly the alarms that `alarm_starts` finds afterwards.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import ConfigError, DimensionError, NonFiniteError, SignalError, TimeAxisError
from ..events import event_runs, runs

__all__ = [
    "CF_MODES",
    "RESET_S",
    "RELEASE_MS",
    "PRE_ONSET_MS",
    "runs_from_decision",
    "events_from_labels",
    "cf_samples",
    "filtered_runs",
    "continuous_filter",
    "alarm_starts",
    "event_windows",
    "AlarmFilter",
]

#: the continuous filter's modes: "causal" (default) and "paper" (acausal, the authors' protocol)
CF_MODES = ("causal", "paper")

#: how long an alarm holds before the detector can raise a new one [s]
RESET_S = 1.0
#: after an event's end, alarms within this tolerance are release alarms, not false alarms [ms]
RELEASE_MS = 300.0
#: where the data do not give the contact start, the window opens this long before the label onset [ms]
PRE_ONSET_MS = 50.0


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

    Parameters
    ----------
    cf_ms : float
        The filter's length [ms] (>= 0).
    fs : float
        Sampling rate [Hz].

    Returns
    -------
    int

    Examples
    --------
    >>> from vsadyn.metrics import cf_samples
    >>> cf_samples(15.0, 1000.0), cf_samples(15.0, 100.0)
    (15, 2)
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
        The fixed tolerance where ``contact`` is None, never on, or off at the onset [ms].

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
        cs, ce = runs(np.asarray(contact, dtype=bool))
        if cs.size:  # a contact signal that is never on gives no contact start: the fixed tolerance applies
            j = np.searchsorted(cs, on, side="right") - 1  # the contact run starting at or before each onset
            inside = (j >= 0) & (ce[np.maximum(j, 0)] > on)
            w0 = np.where(inside, cs[np.maximum(j, 0)], w0)
    prev_end = np.concatenate(([0], off[:-1])) if on.size else np.zeros(0, np.int64)
    return np.minimum(np.maximum(w0, prev_end), on)



class AlarmFilter:
    """The evaluation's causal filter and alarm, one sample at a time: what a robot's control loop runs.

    ``step(raw)`` takes the detector's raw decision at this sample and returns
    True when an alarm starts here, which is where the robot reacts. It is
    `continuous_filter` (causal mode) followed by `alarm_starts`, streamed: the
    filtered decision is positive once the raw decision has been positive for
    the last ``cf_samples(cf_ms, fs)`` samples; a positive filtered sample
    raises an alarm unless one is held, and an alarm holds for
    ``round(reset_s * fs)`` samples (at least one). The samples at which
    ``step`` returns True are exactly ``alarm_starts(*filtered_runs(
    *runs_from_decision(raw), n, "causal"), reset)`` of the whole stream.

    Parameters
    ----------
    fs : float
        Sampling rate [Hz].
    cf_ms : float
        Continuous filter length [ms] (0: none).
    reset_s : float
        How long an alarm holds [s].

    Attributes
    ----------
    n : int
        The filter's length [samples].
    reset : int
        The alarm's hold [samples].
    k : int
        Samples stepped so far.
    count : int
        Consecutive raw positives up to the last sample.
    active : bool
        Whether an alarm is held at the last sample (it started at most ``reset - 1`` samples before).
    alarms : int
        Alarms raised so far.
    last_alarm : int
        The sample index of the latest alarm start (-1 before the first).

    Examples
    --------
    >>> f = AlarmFilter(fs=1000.0, cf_ms=3.0, reset_s=0.005)
    >>> [f.step(x) for x in [1, 1, 1, 1, 1, 1, 1, 1, 0, 1]]
    [False, False, True, False, False, False, False, True, False, False]
    """

    def __init__(self, fs: float, cf_ms: float = 0.0, reset_s: float = RESET_S) -> None:
        f = _check_fs(fs)
        self.fs, self.cf_ms, self.reset_s = f, _check_ms("cf_ms", cf_ms), _check_reset(reset_s)
        self.n = max(1, cf_samples(self.cf_ms, f))
        self.reset = reset_samples(self.reset_s, f)
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the past: no positive counted, no alarm held (as at the stream's first sample)."""
        self.k = 0
        self.count = 0
        self.alarms = 0
        self.last_alarm = -1
        self._next = 0  # the first sample at which a new alarm may start

    @property
    def active(self) -> bool:
        return self.last_alarm >= 0 and self.k - 1 < self.last_alarm + self.reset

    def step(self, raw: Any) -> bool:
        """Advance by one sample with the raw decision ``raw``; True when an alarm starts at this sample."""
        if isinstance(raw, (bool, np.bool_)):
            r = bool(raw)
        elif isinstance(raw, (int, np.integer)) and raw in (0, 1):
            r = bool(raw)
        else:
            raise SignalError(f"raw: expected a boolean or 0/1 decision, got {raw!r}")
        k = self.k
        self.k += 1
        self.count = self.count + 1 if r else 0
        if self.count >= self.n and k >= self._next:
            self.alarms += 1
            self.last_alarm = k
            self._next = k + self.reset
            return True
        return False

    def __repr__(self) -> str:
        return f"AlarmFilter(fs={self.fs:g}, cf_ms={self.cf_ms:g}, reset_s={self.reset_s:g})"


def _check_reset(reset_s: Any) -> float:
    if isinstance(reset_s, bool) or not isinstance(reset_s, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(reset_s) and reset_s > 0):
        raise ConfigError(f"reset_s: expected a positive duration [s], got {reset_s!r}")
    return float(reset_s)


def reset_samples(reset_s: float, fs: float) -> int:
    """An alarm's hold in samples: ``round(reset_s * fs)``, at least one.

    Parameters
    ----------
    reset_s : float
        How long an alarm holds [s].
    fs : float
        Sampling rate [Hz].

    Returns
    -------
    int
    """
    return max(1, int(round(_check_reset(reset_s) * _check_fs(fs))))
