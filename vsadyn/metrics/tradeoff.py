"""The trade-off between detection and false alarms: a detector's threshold scaled around its tuned value.

A detector decides ``score > threshold`` (`vsadyn.Detector.decision_threshold`:
1.0 for a score that is a residual over its tuned threshold, the probability
threshold of a learned detector). Scaling that threshold by 0.5 ... 3
(`SCALES`) at the detector's operating filter traces a curve of detected
share against false alarms per hour; a detector without a decision threshold
(the reference rows: Oracle, Always-on, Never) is a single point. Two
detectors are compared by their curves, not by one setting each: a detector
whose curve lies above and left of another's is better at every false-alarm
rate.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from .evaluation import Evaluation
from .grid import TOTAL, evaluate_grid, trace

__all__ = ["SCALES", "decision_threshold", "curve", "point"]

#: the threshold scales of a curve (1: as tuned)
SCALES = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)


def decision_threshold(detector: Any) -> float | None:
    """The threshold a detector's ``predict`` applies to its ``score``: ``detector.decision_threshold``.

    Parameters
    ----------
    detector : object
        A fitted detector. `vsadyn.Detector` gives 1.0 (``predict`` is
        ``score > 1``); a learned detector its probability threshold; a
        detector whose decision is no threshold on its score (the reference
        rows), or an object without the attribute, None.

    Returns
    -------
    float or None
    """
    thr = getattr(detector, "decision_threshold", None)
    if thr is None:
        return None
    if isinstance(thr, bool) or not isinstance(thr, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(thr)):
        raise ConfigError(f"{type(detector).__name__}.decision_threshold: expected a finite number or None, "
                          f"got {thr!r}")
    return float(thr)


def curve(scores_by_level: Mapping[Any, Sequence[tuple[Any, np.ndarray]]], threshold: float, fs: float,
          cf_ms: float, fa_key: str = "FA_per_hour_free", level: str = TOTAL,
          scales: Sequence[float] = SCALES, **windows: Any) -> list[dict[str, Any]]:
    """The detector's evaluation at each threshold scale, at one causal filter.

    Parameters
    ----------
    scores_by_level : mapping level -> sequence of (recording, score per sample)
    threshold : float
        The tuned threshold on the score (`decision_threshold`).
    fs : float
        Sampling rate [Hz].
    cf_ms : float
        The filter [ms] (the detector's operating filter).
    fa_key : str
        The false-alarm field reported (``"FA_per_hour_free"``; a stream: ``"FA_per_hour_collision"``).
    level : str
        The pooled level to report (``"total"``, or the only level).
    scales : sequence of float
        The threshold's scales.
    **windows
        The evaluation's ``reset_s``, ``release_ms``, ``pre_onset_ms`` (`evaluate_grid`).

    Returns
    -------
    list of {"scale", "cf_ms", "events", "detected", "DD_mean_ms", fa_key}
        ``DD_mean_ms``: the mean delay of the detected events, the filter's included (None when none is).
    """
    out = []
    for s in scales:
        dec = {lv: [trace(rec, sc > s * threshold) for rec, sc in pairs] for lv, pairs in scores_by_level.items()}
        grid = evaluate_grid(dec, fs, (float(cf_ms),), ("causal",), **windows)
        ev = _at(grid, level, float(cf_ms))
        out.append({"scale": float(s), "cf_ms": float(cf_ms), "events": int(ev.events),
                    "detected": int(ev.events - ev.DFn), "DD_mean_ms": ev.DD_mean_ms, fa_key: getattr(ev, fa_key)})
    return out


def point(grid: Mapping[tuple, Evaluation], cf_ms: float, fa_key: str = "FA_per_hour_free",
          level: str = TOTAL) -> dict[str, Any]:
    """One detector's point (a detector without a decision threshold) from its evaluation grid, at ``cf_ms``.

    Parameters
    ----------
    grid : mapping (level, cf_ms, mode) -> Evaluation
        `evaluate_grid`'s result (causal mode at ``cf_ms`` included).
    cf_ms : float
        The filter [ms].
    fa_key : str
        The false-alarm field reported.
    level : str
        The level to report.

    Returns
    -------
    dict with ``cf_ms, events, detected`` and ``fa_key``
    """
    ev = _at(grid, level, float(cf_ms))
    return {"cf_ms": float(cf_ms), "events": int(ev.events), "detected": int(ev.events - ev.DFn),
            fa_key: getattr(ev, fa_key)}


def _at(grid: Mapping[tuple, Evaluation], level: str, cf_ms: float) -> Evaluation:
    """The grid's causal evaluation at ``level`` (``"total"`` falls back on the only level there is)."""
    key = (str(level), cf_ms, "causal")
    if key not in grid and str(level) == TOTAL:
        levels = {k[0] for k in grid}
        if len(levels) == 1:
            key = (levels.pop(), cf_ms, "causal")
    if key not in grid:
        raise ConfigError(f"no causal evaluation at level {level!r} and {cf_ms:g} ms in the grid; "
                          f"it has levels {sorted({k[0] for k in grid})}")
    return grid[key]
