"""The hindsight bound: how early an acausal look at a residual sees each event, a floor for the delays.

A delay measured from a label's onset mixes the detector with the event: on a
robot whose label is an operator's switch, a gentle push may take a while to
load the joints. The hindsight bound asks the data instead. Given a residual
(what a model leaves unexplained, shape (N, nj)):

1. smooth it with a **centred** moving average of ``smooth`` samples
   (`centred_mean`): sample k reads samples k - h .. k + h (``h = smooth //
   2``), so the bound is **acausal** (it is a bound, not a detector);
2. the threshold per joint is the ``quantile`` (99.99 % by default) of the
   smoothed residual's magnitude over collision-free motion, each stretch
   smoothed on its own (`hindsight_threshold`);
3. an event's bound is the first sample of its window (the evaluation's
   `vsadyn.metrics.event_windows`: from ``pre_onset_ms`` before the onset, or
   the contact start, to the event's end) where any joint's smoothed residual
   exceeds its threshold, minus the onset, in ms (`hindsight_bound`); NaN
   where no sample of the window exceeds it (the residual never shows the
   event above the free motion's extreme).

`dd_against_bound` sets a detector's delays beside the bounds: the median of
``DD - bound`` over the detected events that have a bound, the share of them
detected within ``within_ms`` of their bound (``DD - bound <= within_ms``),
and how many events have no bound at all.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError, DimensionError, NonFiniteError
from .alarms import PRE_ONSET_MS, _check_fs, event_windows, events_from_labels

__all__ = ["BOUND_QUANTILE", "BOUND_SMOOTH", "BOUND_WITHIN_MS", "centred_mean", "dd_against_bound",
           "hindsight_bound", "hindsight_threshold"]

#: the free-motion quantile of the smoothed residual's magnitude that an event must exceed
BOUND_QUANTILE = 0.9999
#: samples of the centred moving average (odd)
BOUND_SMOOTH = 5
#: a detection within this of its bound counts as at the bound [ms]
BOUND_WITHIN_MS = 20.0


def _check_smooth(smooth: Any) -> int:
    if isinstance(smooth, bool) or not isinstance(smooth, (int, np.integer)) or smooth < 1 or smooth % 2 != 1:
        raise ConfigError(f"smooth: expected an odd number of samples >= 1, got {smooth!r}")
    return int(smooth)


def _check_residual(name: str, r: Any) -> np.ndarray:
    a = np.asarray(r, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise DimensionError(f"{name}: expected shape (N, nj), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name}: expected finite values (mark left-out samples with valid), got NaN or inf")
    return a


def centred_mean(x: Any, smooth: int = BOUND_SMOOTH) -> np.ndarray:
    """Centred moving average along axis 0 (acausal): sample k is the mean of samples k - h .. k + h.

    Near the ends the window holds the samples there are (``h = smooth // 2``).

    Parameters
    ----------
    x : array_like, shape (N,) or (N, nj)
        The signal.
    smooth : int
        Window length in samples (odd, >= 1; 1 is the identity).

    Returns
    -------
    ndarray, shape of ``x``
    """
    n_win = _check_smooth(smooth)
    a = np.asarray(x, dtype=np.float64)
    flat = a.reshape(a.shape[0], -1) if a.ndim > 1 else a[:, None]
    n, h = flat.shape[0], n_win // 2
    c = np.concatenate([np.zeros((1, flat.shape[1])), np.cumsum(flat, axis=0)])
    k = np.arange(n)
    lo, hi = np.maximum(k - h, 0), np.minimum(k + h + 1, n)
    out = (c[hi] - c[lo]) / (hi - lo)[:, None]
    return out.reshape(a.shape)


def hindsight_threshold(free: Sequence[Any], smooth: int = BOUND_SMOOTH,
                        quantile: float = BOUND_QUANTILE) -> np.ndarray:
    """Per joint, the ``quantile`` of the smoothed residual's magnitude over collision-free stretches.

    Parameters
    ----------
    free : sequence of array_like, each shape (N_i, nj)
        The residual on each collision-free stretch (each is smoothed on its own).
    smooth : int
        Samples of `centred_mean`.
    quantile : float
        In (0, 1).

    Returns
    -------
    ndarray, shape (nj,)
        The threshold [units of the residual].
    """
    if not (isinstance(quantile, (int, float)) and 0.0 < float(quantile) < 1.0):
        raise ConfigError(f"quantile: expected a number in (0, 1), got {quantile!r}")
    parts = [_check_residual("free residual", r) for r in free]
    if not parts or sum(p.shape[0] for p in parts) == 0:
        raise ConfigError("free: expected at least one collision-free stretch with samples")
    if len({p.shape[1] for p in parts}) != 1:
        raise DimensionError(f"free residual: expected one number of joints, got {sorted({p.shape[1] for p in parts})}")
    mag = np.concatenate([np.abs(centred_mean(p, smooth)) for p in parts])
    return np.quantile(mag, float(quantile), axis=0)


def hindsight_bound(residual: Any, label: Any, fs: float, threshold: Any, smooth: int = BOUND_SMOOTH,
                    pre_onset_ms: float = PRE_ONSET_MS, contact: Any = None, valid: Any = None) -> np.ndarray:
    """Each event's hindsight bound [ms from its label onset], NaN where the window never exceeds the threshold.

    Parameters
    ----------
    residual : array_like, shape (N, nj)
        The residual of the whole recording (finite; left-out samples marked by ``valid``).
    label : array_like of 0/1, shape (N,)
        The collision label (events: its runs of ones).
    fs : float
        Sampling rate [Hz].
    threshold : array_like, shape (nj,)
        Per joint, > 0 (`hindsight_threshold`).
    smooth : int
        Samples of `centred_mean`.
    pre_onset_ms : float
        Where the window opens without a contact signal (`vsadyn.metrics.event_windows`) [ms].
    contact : array_like of bool, shape (N,), optional
        The contact signal, where the data have one.
    valid : array_like of bool, shape (N,), optional
        False where the sample is left out (it never exceeds).

    Returns
    -------
    ndarray of float, shape (E,)
        First exceeding sample of each event's window minus its onset [ms]; NaN for none.
    """
    r = _check_residual("residual", residual)
    f = _check_fs(fs)
    lab = np.asarray(label)
    if lab.shape != (r.shape[0],):
        raise DimensionError(f"label: expected shape ({r.shape[0]},), got {lab.shape}")
    thr = np.asarray(threshold, dtype=np.float64).reshape(-1)
    if thr.shape != (r.shape[1],) or not np.all(np.isfinite(thr) & (thr > 0)):
        raise ConfigError(f"threshold: expected {r.shape[1]} finite values > 0, got {np.asarray(threshold).tolist()}")
    over = np.any(np.abs(centred_mean(r, smooth)) > thr, axis=1)
    if valid is not None:
        ok = np.asarray(valid, dtype=bool)
        if ok.shape != over.shape:
            raise DimensionError(f"valid: expected shape {over.shape}, got {ok.shape}")
        over &= ok
    on, off = events_from_labels(lab)
    w0 = event_windows(on, off, contact, f, pre_onset_ms)
    idx = np.flatnonzero(over)
    first = idx[np.minimum(np.searchsorted(idx, w0, side="left"), max(idx.size - 1, 0))] if idx.size \
        else np.zeros(on.size, np.int64)
    hit = (first >= w0) & (first < off) if idx.size else np.zeros(on.size, bool)
    return np.where(hit, (first - on) * (1000.0 / f), np.nan)


def dd_against_bound(dd_all_ms: Any, bound_ms: Any, within_ms: float = BOUND_WITHIN_MS) -> dict[str, Any]:
    """A detector's delays beside the hindsight bounds, per event.

    Parameters
    ----------
    dd_all_ms : array_like, shape (E,)
        Each event's DD [ms], NaN for a detection failure (`vsadyn.metrics.Evaluation.dd_all_ms`).
    bound_ms : array_like, shape (E,)
        Each event's bound [ms], NaN where it has none (`hindsight_bound`).
    within_ms : float
        The tolerance of "at the bound" [ms].

    Returns
    -------
    dict
        ``events``; ``no_bound`` (events whose residual never exceeds the
        threshold) and ``detected_no_bound`` (of those, detected anyway);
        ``detected_with_bound``; ``median_dd_minus_bound_ms`` (over those,
        None for none); ``within_ms`` and ``share_within`` (of those, detected
        with ``DD - bound <= within_ms``); ``share_within_of_bounded`` (the
        same count over every event with a bound, misses included);
        ``before_bound`` (detected earlier than the bound).
    """
    dd = np.asarray(dd_all_ms, dtype=np.float64).reshape(-1)
    b = np.asarray(bound_ms, dtype=np.float64).reshape(-1)
    if dd.shape != b.shape:
        raise DimensionError(f"dd_all_ms, bound_ms: expected equal shapes (E,), got {dd.shape} and {b.shape}")
    w = float(within_ms)
    if not (math.isfinite(w) and w >= 0):
        raise ConfigError(f"within_ms: expected a number >= 0, got {within_ms!r}")
    det, has = np.isfinite(dd), np.isfinite(b)
    both = det & has
    diff = dd[both] - b[both]
    n_within = int(np.count_nonzero(diff <= w + 1e-9))
    return {"events": int(dd.size), "no_bound": int(np.count_nonzero(~has)),
            "detected_no_bound": int(np.count_nonzero(det & ~has)), "detected_with_bound": int(both.sum()),
            "median_dd_minus_bound_ms": float(np.median(diff)) if diff.size else None, "within_ms": w,
            "share_within": n_within / diff.size if diff.size else None,
            "share_within_of_bounded": n_within / int(has.sum()) if has.any() else None,
            "before_bound": int(np.count_nonzero(diff < 0))}
