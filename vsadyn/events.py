"""Runs of a binary signal: collision events, positive runs of a decision, collision-free stretches.

One rule, used by every package: a **run** of a 0/1 signal is a maximal
stretch of consecutive ones; it starts at its first sample and ends at the
first sample after it (exclusive). A **collision event** is a run of
``label == 1``. `collision_free_segments` cuts a recording into the stretches
that keep a guard time away from every event.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import ConfigError, DimensionError

__all__ = ["runs", "event_runs", "count_runs", "collision_free_segments"]


def runs(x: Any) -> tuple[np.ndarray, np.ndarray]:
    """Starts and (exclusive) ends of the runs of non-zero samples of a 1-D array.

    Parameters
    ----------
    x : array_like, shape (N,)
        Any array whose non-zero entries count as "on" (bool, 0/1 ints, ...).

    Returns
    -------
    starts, ends : ndarray of int64, shape (R,)
        ``x[starts[i]:ends[i]]`` is the i-th run, in time order.
    """
    a = np.asarray(x)
    if a.ndim != 1:
        raise DimensionError(f"runs: expected a 1-D signal of shape (N,), got {a.shape}")
    on = np.zeros(a.shape[0] + 2, dtype=np.int8)
    on[1:-1] = a != 0
    d = np.diff(on)
    return np.flatnonzero(d == 1).astype(np.int64), np.flatnonzero(d == -1).astype(np.int64)


def event_runs(label: Any) -> tuple[np.ndarray, np.ndarray]:
    """Onsets and (exclusive) ends of the collision events of a label, shape (E,) each (see `runs`).

    Parameters
    ----------
    label : array_like of 0/1 or bool, shape (N,)
        A collision label (or any decision).

    Returns
    -------
    onsets, ends : ndarray of int, shape (E,)
        First sample of each event and the sample after its last one.

    Examples
    --------
    >>> from vsadyn import event_runs
    >>> [a.tolist() for a in event_runs([0, 1, 1, 0, 0, 1])]
    [[1, 5], [3, 6]]
    """
    return runs(label)


def count_runs(x: Any) -> int:
    """Number of runs of non-zero samples (the number of events of a label).

    Parameters
    ----------
    x : array_like, shape (N,)
        A label or a decision.

    Returns
    -------
    int

    Examples
    --------
    >>> from vsadyn import count_runs
    >>> count_runs([0, 1, 1, 0, 1])
    2
    """
    a = np.asarray(x)
    if a.ndim != 1:
        raise DimensionError(f"count_runs: expected a 1-D signal of shape (N,), got {a.shape}")
    if a.shape[0] == 0:
        return 0
    on = a != 0
    return int(on[0]) + int(np.count_nonzero(on[1:] & ~on[:-1]))


def collision_free_segments(rec: Any, margin_s: float = 0.5, min_s: float = 2.0) -> list:
    """The stretches of a recording at least ``margin_s`` away from every collision event.

    Useful to identify a model or tune a threshold on the collision-free part of
    a stream: each event is widened by ``margin_s`` on both sides (the arm still
    moves off the contact after the label falls), invalid samples
    (``Recording.valid`` False: dropped, or the drives off) are left out too,
    and the stretches that remain and last at least ``min_s`` are returned as
    recordings.

    Parameters
    ----------
    rec : Recording
    margin_s : float
        Guard time around each event [s].
    min_s : float
        Shortest stretch kept [s].

    Returns
    -------
    list of Recording
        Slices of ``rec`` in time order (``meta["slice"]`` gives their rows).
    """
    if not (margin_s >= 0 and min_s > 0):
        raise ConfigError(f"margin_s, min_s: expected margin_s >= 0 and min_s > 0, got {margin_s!r}, {min_s!r}")
    n = rec.n_samples
    busy = np.zeros(n, dtype=bool)
    if rec.label is not None:
        m = int(round(margin_s * rec.fs))
        for s, e in zip(*event_runs(rec.label)):
            busy[max(0, s - m):min(n, e + m)] = True
    if getattr(rec, "valid", None) is not None:  # dropped samples, drives off: no data to learn from
        busy |= ~np.asarray(rec.valid, dtype=bool)
    starts, ends = runs(~busy)
    k = int(np.ceil(min_s * rec.fs))
    return [rec.slice(int(s), int(e)) for s, e in zip(starts, ends) if e - s >= k]
