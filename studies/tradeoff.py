"""The trade-off between detection and false alarms: each detector's threshold scaled around its tuned value.

A detector decides ``score > threshold``. Scaling its tuned threshold by
0.5 ... 3 (`SCALES`) at its operating filter traces a curve of detected share
against false alarms per hour; the reference rows (Oracle, Always-on, Never)
are single points. Two detectors are compared by their curves, not by one
setting each: a detector whose curve lies above and left of another's is
better at every false-alarm rate.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from . import report

__all__ = ["SCALES", "decision_threshold", "curve", "point"]

#: the threshold scales of a curve (1: as tuned)
SCALES = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)


def decision_threshold(det: Any) -> float | None:
    """The threshold a detector's ``predict`` applies to its ``score`` (None when it is not a plain threshold).

    The observers' and residual detectors' score is the residual over its
    tuned threshold (decision above 1); the learned detectors' is a
    probability (decision above ``det.threshold``, 0.5 as published).
    """
    from learned import LearnedDetector
    from observers import AdaptiveResidualDetector, BiasKalmanDetector, ObserverDetector, ResidualDetector

    if isinstance(det, LearnedDetector):
        return float(det.threshold)
    if isinstance(det, (ObserverDetector, ResidualDetector, AdaptiveResidualDetector, BiasKalmanDetector)):
        # the adaptive detectors freeze their adaptation at their own threshold (score 1); a curve's other
        # scales move the decision only, not the freezes
        return 1.0
    return None


def curve(scores_by_level: Mapping[str, Sequence[tuple[Any, np.ndarray]]], threshold: float, fs: float,
          cf_ms: float, fa_key: str = "FA_per_hour_free", level: str = "total",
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
    **windows
        The evaluation's ``reset_s``, ``release_ms``, ``pre_onset_ms`` (`studies.report.evaluate_grid`).

    Returns
    -------
    list of {"scale", "cf_ms", "events", "detected", "DD_mean_ms", fa_key}
        ``DD_mean_ms``: the mean delay of the detected events, the filter's included (None when none is).
    """
    out = []
    for s in scales:
        dec = {lv: [report.trace(rec, sc > s * threshold) for rec, sc in pairs] for lv, pairs in scores_by_level.items()}
        ev = report.evaluate_grid(dec, fs, (float(cf_ms),), ("causal",), **windows)[(level, float(cf_ms), "causal")]
        out.append({"scale": float(s), "cf_ms": float(cf_ms), "events": int(ev.events),
                    "detected": int(ev.events - ev.DFn), "DD_mean_ms": ev.DD_mean_ms, fa_key: getattr(ev, fa_key)})
    return out


def point(grid: Mapping[tuple, Any], cf_ms: float, fa_key: str = "FA_per_hour_free",
          level: str = "total") -> dict[str, Any]:
    """One detector's point (a reference row) from its evaluation grid, at the filter ``cf_ms``."""
    ev = grid[(level, float(cf_ms), "causal")]
    return {"cf_ms": float(cf_ms), "events": int(ev.events), "detected": int(ev.events - ev.DFn),
            fa_key: getattr(ev, fa_key)}
