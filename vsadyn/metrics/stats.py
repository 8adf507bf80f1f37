"""Intervals and significance across seeds and across events: the percentile bootstrap.

A study that runs several seeds reports each number as the mean over the
seeds and a 95 % interval from resampling the seeds (`bootstrap_mean_ci`);
one seed's evaluation is resampled over its collision events instead
(`bootstrap_events_ci`). Two methods evaluated on the same seeds are
compared pair by pair (`paired_difference`); on one seed, on the same events
(`paired_events_difference`). A difference is *significant* when its
interval excludes 0.

Every draw comes from ``numpy.random.default_rng(seed)``: the same input and
seed give the same numbers. A resample of ``n`` units is a row of counts
(how often each unit was drawn, summing to ``n``); its statistic is a
weighted sum, so many statistics of the same units share one set of draws.

The percentile bootstrap is optimistic for a handful of seeds: with 3 seeds
there are only 10 distinct resamples, and the interval is close to the range
of the seed means. Read an interval over 3 seeds as "the seeds agree", not
as a calibrated 95 % interval; more seeds make it so.

`vsadyn.metrics.results_statistics` builds the results' statistics with it.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from ..errors import ConfigError, DimensionError, NonFiniteError

__all__ = [
    "LEVEL",
    "N_BOOT",
    "bootstrap_mean_ci",
    "bootstrap_columns_ci",
    "bootstrap_events_ci",
    "paired_difference",
    "paired_events_difference",
]

#: the intervals' coverage
LEVEL = 0.95
#: resamples per interval
N_BOOT = 2000

#: resampled units per chunk of draws (bounds the memory of one chunk)
_CHUNK = 1 << 21
#: a set of resample counts this small is kept for the next call with the same (n, n_boot, seed)
_CACHE_MAX = 1 << 21


# --------------------------------------------------------------------------- checks
def _check_options(level: Any, n_boot: Any, seed: Any) -> tuple[float, int, int]:
    if isinstance(level, bool) or not isinstance(level, (int, float)) or not (0.0 < float(level) < 1.0):
        raise ConfigError(f"level: expected a coverage strictly between 0 and 1, got {level!r}")
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 1:
        raise ConfigError(f"n_boot: expected a positive integer number of resamples, got {n_boot!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
    return float(level), int(n_boot), int(seed)


def _as_values(name: str, values: Any, ndim: int = 1) -> np.ndarray:
    """``values`` as a float array of ``ndim`` dimensions (None to NaN); reject infinities."""
    try:
        x = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected numbers (None or NaN for a missing value), got {values!r}") from None
    shape = "(n,)" if ndim == 1 else "(n, k)"
    if x.ndim != ndim:
        raise DimensionError(f"{name}: expected shape {shape}, got {x.shape}")
    if x.shape[0] == 0:
        raise DimensionError(f"{name}: expected at least one value, got shape {x.shape}")
    if np.isinf(x).any():
        raise NonFiniteError(f"{name}: expected finite values (NaN for a missing one), got an infinity")
    return x


# --------------------------------------------------------------------------- draws
def _count_chunks(n: int, n_boot: int, seed: int):
    """The resamples of ``n`` units as count rows, shape (k, n) per chunk, ``n_boot`` rows in all."""
    rng = np.random.default_rng(seed)
    per = max(1, _CHUNK // n)
    for b0 in range(0, n_boot, per):
        k = min(per, n_boot - b0)
        idx = rng.integers(0, n, size=(k, n)) + (np.arange(k) * n)[:, None]
        yield np.bincount(idx.ravel(), minlength=k * n).reshape(k, n).astype(np.float64)


@lru_cache(maxsize=4)
def _cached_counts(n: int, n_boot: int, seed: int) -> np.ndarray:
    w = np.concatenate(list(_count_chunks(n, n_boot, seed)))
    w.setflags(write=False)
    return w


def _resampled_sums(x: np.ndarray, n_boot: int, seed: int) -> np.ndarray:
    """Sums of each column of ``x`` (n, k) over ``n_boot`` resamples of its n rows, shape (n_boot, k)."""
    n = x.shape[0]
    if n * n_boot <= _CACHE_MAX:
        return _cached_counts(n, n_boot, seed) @ x
    return np.concatenate([w @ x for w in _count_chunks(n, n_boot, seed)])


def _percentiles(stat: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """The percentile interval of resampled statistics, shape (n_boot, k) -> two arrays (k,).

    numpy's default (linear) percentile, from one sort along the resamples.
    """
    a = np.sort(stat, axis=0)
    out = []
    for q in ((1.0 - level) / 2.0, (1.0 + level) / 2.0):
        h = (a.shape[0] - 1) * q
        i = int(np.floor(h))
        j = min(i + 1, a.shape[0] - 1)
        out.append(a[i] + (h - i) * (a[j] - a[i]))
    return out[0], out[1]


# --------------------------------------------------------------------------- over seeds
def bootstrap_columns_ci(
    values: Any, *, level: float = LEVEL, n_boot: int = N_BOOT, seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`bootstrap_mean_ci` of each column of a table, with the same draws a column alone would get.

    Parameters
    ----------
    values : array_like, shape (n, k)
        ``n`` units (seeds) of ``k`` quantities; None or NaN is a missing value.
    level, n_boot, seed
        As in `bootstrap_mean_ci`.

    Returns
    -------
    mean, low, high : ndarray, shape (k,)
        ``low <= mean <= high``; NaN in a column with no value.
    """
    level, n_boot, seed = _check_options(level, n_boot, seed)
    x = _as_values("values", values, ndim=2)
    k = x.shape[1]
    mean, low, high = (np.full(k, np.nan) for _ in range(3))
    valid = ~np.isnan(x)
    patterns: dict[bytes, list[int]] = {}
    for j in range(k):
        patterns.setdefault(valid[:, j].tobytes(), []).append(j)
    for cols in patterns.values():
        rows = valid[:, cols[0]]
        n = int(rows.sum())
        if n == 0:
            continue
        sub = x[np.ix_(rows, cols)]
        means = _resampled_sums(sub, n_boot, seed) / n
        lo, hi = _percentiles(means, level)
        m = sub.mean(axis=0)
        const = sub.min(axis=0) == sub.max(axis=0)  # equal values: every resample's mean is theirs
        mean[cols] = m
        low[cols] = np.where(const, m, np.minimum(lo, m))  # the interval holds the mean, to the last bit
        high[cols] = np.where(const, m, np.maximum(hi, m))
    return mean, low, high


def bootstrap_mean_ci(
    values: Any, *, level: float = LEVEL, n_boot: int = N_BOOT, seed: int = 0,
) -> tuple[float, float, float]:
    """The mean of per-seed values and its percentile-bootstrap interval.

    Parameters
    ----------
    values : array_like, shape (n,)
        One value per seed (or any other unit resampled with replacement).
        None and NaN are missing values and are skipped: the mean and the
        interval are those of the remaining values.
    level : float
        The interval's coverage, strictly between 0 and 1.
    n_boot : int
        Number of resamples.
    seed : int
        Seed of ``numpy.random.default_rng``; the same seed gives the same interval.

    Returns
    -------
    mean, low, high : float
        The sample mean and the ``(1 - level) / 2`` and ``(1 + level) / 2``
        percentiles of the resampled means. One value, or equal values,
        give ``low = high = mean`` (a zero-width interval: one seed says
        nothing about the spread); all values missing give NaN three times.

    Raises
    ------
    DimensionError
        ``values`` is not one-dimensional or is empty.
    NonFiniteError
        A value is infinite.
    ConfigError
        A value is not a number, or ``level``, ``n_boot`` or ``seed`` is out of range.
    """
    x = _as_values("values", values)
    m, lo, hi = bootstrap_columns_ci(x[:, None], level=level, n_boot=n_boot, seed=seed)
    return float(m[0]), float(lo[0]), float(hi[0])


def paired_difference(
    a_per_seed: Any, b_per_seed: Any, *, level: float = LEVEL, n_boot: int = N_BOOT, seed: int = 0,
) -> dict[str, Any]:
    """The paired bootstrap of the mean difference ``a - b`` of two methods over the same seeds.

    Element ``i`` of both inputs must come from the same seed (the same
    data): the seeds are resampled as pairs, so what the two methods share
    (an easy or a hard seed) cancels.

    Parameters
    ----------
    a_per_seed, b_per_seed : array_like, shape (n,)
        The two methods' values, seed by seed; a pair with a missing value
        (None or NaN) in either is skipped.
    level, n_boot, seed
        As in `bootstrap_mean_ci`.

    Returns
    -------
    dict
        ``mean_diff, low, high`` (NaN when no pair is complete), ``n`` (the
        complete pairs) and ``significant``: whether the interval excludes 0.
        With fewer than two pairs nothing is significant (one seed has no
        spread to judge a difference by; use `paired_events_difference`).

    Raises
    ------
    DimensionError
        The inputs are not one-dimensional, are empty or differ in length.
    """
    a = _as_values("a_per_seed", a_per_seed)
    b = _as_values("b_per_seed", b_per_seed)
    if a.shape != b.shape:
        raise DimensionError(f"b_per_seed: expected shape {a.shape} (paired with a_per_seed), got {b.shape}")
    d = a - b
    n = int(np.count_nonzero(~np.isnan(d)))
    m, lo, hi = bootstrap_mean_ci(d, level=level, n_boot=n_boot, seed=seed)
    sig = bool(n >= 2 and (lo > 0.0 or hi < 0.0))
    return {"mean_diff": m, "low": lo, "high": hi, "n": n, "significant": sig}


# --------------------------------------------------------------------------- over events
def _events(name: str, detected: Any) -> np.ndarray:
    det = np.asarray(detected)
    if det.ndim != 1:
        raise DimensionError(f"{name}: expected shape (events,), got {det.shape}")
    if det.size == 0:
        raise DimensionError(f"{name}: expected at least one event, got shape {det.shape}")
    if det.dtype != bool:
        if det.dtype.kind not in "biuf" or not np.isin(det, (0, 1)).all():
            raise ConfigError(f"{name}: expected a boolean (or 0/1) per event")
        det = det.astype(bool)
    return det


def bootstrap_events_ci(
    detected: Any, dd_all_ms: Any, *, level: float = LEVEL, n_boot: int = N_BOOT, seed: int = 0,
) -> dict[str, Any]:
    """One evaluation's detection failures, detected share and mean delay, with intervals over its events.

    The events are resampled with replacement; the false alarms are not
    (they belong to the motion, not to the events) and get no interval here.

    Parameters
    ----------
    detected : array_like of bool, shape (events,)
        Whether each event was detected (`vsadyn.metrics.Evaluation.detected`).
    dd_all_ms : array_like of float, shape (events,)
        Each event's detection delay [ms], NaN for a miss
        (`vsadyn.metrics.Evaluation.dd_all_ms`).
    level, n_boot, seed
        As in `bootstrap_mean_ci`.

    Returns
    -------
    dict
        ``events``; ``DFn, DFn_ci_low, DFn_ci_high`` (failures among
        ``events`` events); ``detected_share, detected_share_ci_low,
        detected_share_ci_high``; ``DD_mean_ms, DD_mean_ms_ci_low,
        DD_mean_ms_ci_high`` over the detected events [ms] (None when none
        is detected; resamples without a detected event are left out).

    Raises
    ------
    DimensionError
        No event, a shape other than (events,), or the two inputs differ in length.
    NonFiniteError
        A detected event's delay is not finite.
    """
    level, n_boot, seed = _check_options(level, n_boot, seed)
    det = _events("detected", detected)
    dd = np.asarray(dd_all_ms, dtype=np.float64)
    if dd.shape != det.shape:
        raise DimensionError(f"dd_all_ms: expected shape {det.shape} (one delay per event), got {dd.shape}")
    if not np.isfinite(dd[det]).all():
        raise NonFiniteError("dd_all_ms: expected a finite delay for every detected event")
    n = det.size
    x = np.column_stack([det.astype(np.float64), np.where(det, dd, 0.0)])
    sums = _resampled_sums(x, n_boot, seed)  # detected events and their summed delays, per resample
    dfn = n - int(det.sum())
    s = float(det.mean())
    flo, fhi = (float(v[0]) for v in _percentiles(n - sums[:, :1], level))  # failures per resample (integers)
    out: dict[str, Any] = {"events": int(n), "DFn": dfn, "DFn_ci_low": float(min(dfn, flo)),
                           "DFn_ci_high": float(max(dfn, fhi)), "detected_share": s,
                           "detected_share_ci_low": float(min(s, 1.0 - fhi / n)),
                           "detected_share_ci_high": float(max(s, 1.0 - flo / n))}
    if det.any():
        ok = sums[:, 0] > 0
        means = sums[ok, 1] / sums[ok, 0]
        dlo, dhi = _percentiles(means[:, None], level)
        m = float(dd[det].mean())
        out.update(DD_mean_ms=m, DD_mean_ms_ci_low=float(min(m, dlo[0])), DD_mean_ms_ci_high=float(max(m, dhi[0])))
    else:
        out.update(DD_mean_ms=None, DD_mean_ms_ci_low=None, DD_mean_ms_ci_high=None)
    return out


def paired_events_difference(
    detected_a: Any, detected_b: Any, *, level: float = LEVEL, n_boot: int = N_BOOT, seed: int = 0,
) -> dict[str, Any]:
    """The paired bootstrap of the difference in detection failures, ``DFn(a) - DFn(b)``, on the same events.

    Element ``i`` of both inputs must be the same event (the same test set
    evaluated in the same order, as `vsadyn.metrics.grid.evaluate_grid` does); the
    events are resampled as pairs, so an event both miss or both detect
    does not widen the interval.

    Parameters
    ----------
    detected_a, detected_b : array_like of bool, shape (events,)
    level, n_boot, seed
        As in `bootstrap_mean_ci`.

    Returns
    -------
    dict
        ``mean_diff, low, high`` in failures (``mean_diff`` is the observed
        ``DFn(a) - DFn(b)``), ``n`` (events) and ``significant``: whether
        the interval excludes 0.

    Raises
    ------
    DimensionError
        No event, or the two inputs differ in length.
    """
    a = _events("detected_a", detected_a)
    b = _events("detected_b", detected_b)
    if a.shape != b.shape:
        raise DimensionError(f"detected_b: expected shape {a.shape} (the same events as detected_a), got {b.shape}")
    n = a.size
    miss = (~a).astype(np.float64) - (~b).astype(np.float64)
    level, n_boot, seed = _check_options(level, n_boot, seed)
    lo, hi = (float(v[0]) for v in _percentiles(_resampled_sums(miss[:, None], n_boot, seed), level))
    m = float(miss.sum())
    return {"mean_diff": m, "low": float(min(m, lo)), "high": float(max(m, hi)), "n": int(n),
            "significant": bool(lo > 0.0 or hi < 0.0)}
