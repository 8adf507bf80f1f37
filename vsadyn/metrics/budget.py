"""Detection at the false-alarm budget, for any score: a CEILING, the threshold chosen in hindsight.

A detector's own threshold is tuned on its calibration data; its operating
point (`vsadyn.metrics.operating_point`) is the shortest filter at which that
threshold stays within the false-alarm budget. Where no detector reaches it,
the operating points rank nothing, and scaling a threshold (the trade-off
curve, `vsadyn.metrics.tradeoff`) is meaningless for a probability: 3 x 0.5
never fires. This module asks instead: *how much could this score detect if
its threshold were chosen on the test free motion itself, as low as the
budget allows?*

For one causal filter of ``cf_ms``:

1. the candidate thresholds are the distinct values of the score on the
   collision-free recordings (`vsadyn.metrics.is_free`) of every level
   together (samples masked invalid, ``-inf``, left out): the score's own
   quantiles. The decision is ``score > threshold``, as every detector's
   ``predict`` (`vsadyn.metrics.decision_threshold`), so the highest
   candidate, the free motion's maximum, never fires on the free motion: the
   budget can always be met;
2. the false alarms on the free motion (`vsadyn.metrics.evaluation.evaluate_many`: the
   same causal filter, alarms held for the reset time) never increase with the
   threshold (a higher threshold keeps a subset of the positives, and the
   alarms of a subset are never more), so a bisection over the sorted
   candidates finds the **lowest** candidate with at most ``max_fa_per_hour``
   false alarms per hour of free motion (the most detections);
3. every recording, collision and free, is evaluated at that threshold
   (`vsadyn.metrics.grid.evaluate_grid`): detected events, DFn, mean DD and false
   alarms per level and in total.

A continuous stream whose collision-free motion lies between its events (a
real robot's log, budgeted per hour of the stream) chooses with
``choose_on="all"``: the candidates are the values of every recording's score
and the criterion is the false alarms per hour of all the motion
(``FA_per_hour``: the alarms outside every event window, release alarms
apart), the operating point's own criterion on such a stream. There an alarm
that an event's window holds can hide a later positive, so a higher threshold
can, rarely, raise one false alarm more; the bisection's threshold meets the
budget all the same (the highest candidate never fires), it is then the lowest
only up to such a hold.

The threshold is chosen on the very free motion it is judged on: the numbers
are a **ceiling** (what the score's ranking of samples allows), never a
result, and every output says so (``"ceiling": True`` and `CEILING_NOTE`).
Nothing here knows a simulator, a method or a level name.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, DimensionError, NonFiniteError, TimeAxisError
from ..recording import Recording
from .alarms import PRE_ONSET_MS, RELEASE_MS, RESET_S, _check_fs, _check_ms
from .detector import recordings_by_level
from .evaluation import Evaluation, evaluate_many
from .grid import MAX_FA_PER_HOUR_FREE, TOTAL, check_level, evaluate_grid, is_free, trace

__all__ = ["CEILING_NOTE", "detection_at_budget", "detector_at_budget"]

#: what every output of this module says about itself
CEILING_NOTE = ("a ceiling, not a result: the threshold is chosen on the test free motion itself (in hindsight), "
                "the lowest of the score's free-motion values that keeps the false alarms within the budget")


def detection_at_budget(
    scores_by_level: Mapping[Any, Sequence[tuple[Recording, Any]]],
    fs: float | None = None,
    cf_ms: float | Sequence[float] = 0.0,
    *,
    max_fa_per_hour: float = MAX_FA_PER_HOUR_FREE,
    reset_s: float = RESET_S,
    release_ms: float = RELEASE_MS,
    pre_onset_ms: float = PRE_ONSET_MS,
    choose_on: str = "free",
) -> dict[str, Any] | list[dict[str, Any]]:
    """The detection at the lowest threshold whose free-motion false alarms meet the budget: a CEILING.

    The threshold is chosen among the distinct values of the score on the
    collision-free recordings of all levels together (the decision is
    ``score > threshold``), by bisection, as the lowest one with at most
    ``max_fa_per_hour`` false alarms per hour of free motion at the causal
    filter ``cf_ms``; then every recording is evaluated at it. The threshold
    is chosen on the test free motion: the numbers are a ceiling, not a result.

    Parameters
    ----------
    scores_by_level : mapping level -> sequence of (Recording, array_like)
        Per level (any key, `vsadyn.metrics.check_level`), each recording with
        its score, shape (N,) float (a residual ratio, a raw residual [N m], a
        probability in [0, 1]: any score whose larger values mean "collision").
        ``-inf`` marks a sample left out (never positive); NaN is refused. At
        least one recording must be collision-free (`vsadyn.metrics.is_free`).
    fs : float, optional
        Sampling rate [Hz]; default the recordings' (they must agree, and agree with ``fs`` where given).
    cf_ms : float or sequence of float
        The causal continuous filter [ms]; a sequence gives one result per filter, in its order.
    max_fa_per_hour : float
        The budget: false alarms per hour of free motion (default `MAX_FA_PER_HOUR_FREE`,
        10 per 45 min).
    reset_s, release_ms, pre_onset_ms : float
        The alarms' reset time [s], the release tolerance [ms] and the window's opening before the onset
        without a contact signal [ms] (`vsadyn.metrics.evaluate`).
    choose_on : {"free", "all"}
        ``"free"``: the threshold is chosen on the collision-free recordings, their false alarms per hour of free
        motion; ``"all"``: on every recording, the false alarms per hour of all the motion (a stream whose free
        motion lies between its events; no collision-free recording needed; see the module docstring).

    Returns
    -------
    dict, or list of dict (``cf_ms`` a sequence)
        ``ceiling`` (always True) and ``note`` (`CEILING_NOTE`); ``cf_ms``,
        ``cf_mode`` (``"causal"``), ``decision`` (``"score > threshold"``),
        ``fa_key`` (``"FA_per_hour_free"``; ``"FA_per_hour"`` with ``choose_on="all"``), ``choose_on``,
        ``max_fa_per_hour``;
        ``threshold`` (the chosen value, in the score's units; ``inf`` where
        the free motion's maximum is infinite); ``quantile`` (the share of
        the free-motion samples with a score at or below it); ``candidates``
        (distinct free-motion values searched) and ``free_samples``;
        ``never`` (True when at the threshold no alarm is raised in any
        recording: the score ranks no event above the free motion's
        extremes); ``levels``: level -> ``events, detected, DFn,
        detected_share`` (None without events), ``DD_mean_ms`` (None when none
        is detected, the filter's delay included), ``FA_free, FA_collision,
        FA_per_hour_free, FA_per_hour_collision, FA_per_hour`` [per hour, None
        without such motion], ``free_minutes`` [min], every level given and
        ``"total"``.

    Raises
    ------
    DimensionError
        A score whose shape is not (N,) of its recording.
    NonFiniteError
        A score with NaN.
    ConfigError
        No level, no collision-free recording (or none with a sample that is not left out), a bad
        budget or filter.
    TimeAxisError
        Recordings at different rates, or a bad ``fs``.

    Examples
    --------
    >>> res = detection_at_budget({"4": [(rec, p) for rec, p in zip(recs, probs)]}, cf_ms=[0.0, 20.0])  # doctest: +SKIP
    >>> res[0]["threshold"], res[0]["levels"]["total"]["detected_share"]                              # doctest: +SKIP
    """
    levels, f = _check_scores(scores_by_level, fs)
    budget = _check_budget(max_fa_per_hour)
    windows = {"reset_s": float(reset_s), "release_ms": float(release_ms), "pre_onset_ms": float(pre_onset_ms)}
    if choose_on not in ("free", "all"):
        raise ConfigError(f"choose_on: expected 'free' or 'all', got {choose_on!r}")
    free = [(r, sc) for pairs in levels.values() for r, sc in pairs if choose_on == "all" or is_free(r)]
    if not free:
        raise ConfigError("scores_by_level: expected at least one collision-free recording (vsadyn.metrics.is_free) "
                          "to choose the threshold on, got none")
    pooled = np.concatenate([sc for _, sc in free])
    cand = np.unique(pooled[pooled > -np.inf])
    if cand.size == 0:
        raise ConfigError(f"scores_by_level: every {'collision-free ' if choose_on == 'free' else ''}sample is left "
                          "out (-inf); no threshold to choose")
    single = isinstance(cf_ms, (int, float, np.integer, np.floating)) and not isinstance(cf_ms, bool)
    cfs = [cf_ms] if single else list(cf_ms)
    if not cfs:
        raise ConfigError("cf_ms: expected at least one filter length [ms]")
    out = [_at_filter(levels, free, pooled, cand, f, _check_ms("cf_ms", c), budget, windows, choose_on) for c in cfs]
    return out[0] if single else out


def detector_at_budget(
    detector: Any,
    recordings: Recording | Sequence[Recording] | Mapping[Any, Sequence[Recording]],
    cf_ms: float | Sequence[float] = 0.0,
    *,
    level: str = "all",
    mask_invalid: bool = True,
    **kwargs: Any,
) -> dict[str, Any] | list[dict[str, Any]]:
    """`detection_at_budget` of a fitted detector's ``score`` on recordings: a CEILING.

    Each recording is scored once; with ``mask_invalid`` a sample the recording
    marks invalid (``Recording.valid`` False) scores ``-inf`` (never positive),
    as in `vsadyn.metrics.detector.decide`.

    Parameters
    ----------
    detector : object
        A fitted detector with ``score(recording)``, shape (N,): any score whose larger values mean
        "collision" (its ``decision_threshold`` is not used).
    recordings : Recording, sequence of Recording, or mapping level -> sequence of Recording
        Collision and collision-free recordings (`vsadyn.metrics.recordings_by_level`).
    cf_ms : float or sequence of float
        The causal filter(s) [ms].
    level : str
        The level key of a plain sequence of recordings.
    mask_invalid : bool
        Score ``-inf`` where the recording marks a sample invalid.
    **kwargs
        `detection_at_budget`'s ``fs``, ``max_fa_per_hour``, ``reset_s``, ``release_ms``, ``pre_onset_ms``.

    Returns
    -------
    dict, or list of dict
        `detection_at_budget`.
    """
    if not callable(getattr(detector, "score", None)):
        raise ConfigError(f"{type(detector).__name__}: expected a detector with a score(recording) method")
    recs = recordings_by_level(recordings, level)
    scores = {}
    for lv, rs in recs.items():
        scores[lv] = []
        for r in rs:
            sc = np.asarray(detector.score(r), dtype=np.float64)
            if mask_invalid and r.valid is not None and sc.shape == (r.n_samples,):
                sc = np.where(np.asarray(r.valid, dtype=bool), sc, -np.inf)
            scores[lv].append((r, sc))
    return detection_at_budget(scores, cf_ms=cf_ms, **kwargs)


# --------------------------------------------------------------------------- internals
def _check_budget(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(float(v)) and float(v) >= 0):
        raise ConfigError(f"max_fa_per_hour: expected a number >= 0 [false alarms per hour], got {v!r}")
    return float(v)


def _check_scores(scores_by_level: Any, fs: Any) -> tuple[dict[str, list[tuple[Recording, np.ndarray]]], float]:
    """The scores per level as float arrays of their recordings' shape, and the one sampling rate."""
    if not isinstance(scores_by_level, Mapping) or not scores_by_level:
        raise ConfigError("scores_by_level: expected a mapping level -> [(recording, score), ...] with at least "
                          f"one level, got {type(scores_by_level).__name__}")
    out: dict[str, list[tuple[Recording, np.ndarray]]] = {}
    rates = set()
    for lv, pairs in scores_by_level.items():
        key = check_level(lv, "scores_by_level level")
        if key in out:
            raise ConfigError(f"scores_by_level: two levels are named {key!r}")
        out[key] = []
        for i, p in enumerate(pairs):
            where = f"scores_by_level[{key!r}][{i}]"
            if not isinstance(p, (tuple, list)) or len(p) != 2:
                raise ConfigError(f"{where}: expected a (recording, score) pair")
            rec, sc = p
            if not isinstance(rec, Recording):
                raise TypeError(f"{where}: expected a vsadyn.Recording, got {type(rec).__name__}")
            a = np.asarray(sc, dtype=np.float64)
            if a.shape != (rec.n_samples,):
                raise DimensionError(f"{where}: expected a score of shape ({rec.n_samples},), got {a.shape}")
            if np.isnan(a).any():
                k = int(np.argmax(np.isnan(a)))
                raise NonFiniteError(f"{where}: expected a score without NaN (mark a left-out sample -inf), "
                                     f"got NaN at sample {k}")
            rates.add(float(rec.fs))
            out[key].append((rec, a))
        if not out[key]:
            raise ConfigError(f"scores_by_level[{key!r}]: expected at least one recording, got none")
    if len(rates) != 1:
        raise TimeAxisError(f"scores_by_level: expected recordings at one sampling rate, got {sorted(rates)} Hz")
    f = rates.pop()
    if fs is not None and _check_fs(fs) != f:
        raise TimeAxisError(f"fs: expected the recordings' rate {f:g} Hz, got {fs!r}")
    return out, f


def _free_eval(free: Sequence[tuple[Recording, np.ndarray]], thr: float, fs: float, cf_ms: float,
               windows: Mapping[str, float], choose_on: str = "free") -> Evaluation:
    return evaluate_many([trace(r, sc > thr, free=True if choose_on == "free" else None) for r, sc in free], fs,
                         cf_ms, "causal", **windows)


def _at_filter(levels: Mapping[str, Sequence[tuple[Recording, np.ndarray]]],
               free: Sequence[tuple[Recording, np.ndarray]], pooled: np.ndarray, cand: np.ndarray, fs: float,
               cf_ms: float, budget: float, windows: Mapping[str, float], choose_on: str = "free") -> dict[str, Any]:
    fa_key = "FA_per_hour_free" if choose_on == "free" else "FA_per_hour"

    def meets(i: int) -> bool:
        v = getattr(_free_eval(free, float(cand[i]), fs, cf_ms, windows, choose_on), fa_key)
        return v is not None and float(v) <= budget  # the operating point's criterion

    # the highest candidate (the free maximum) raises no free-motion alarm with "score > threshold": lo..hi holds
    # the lowest one meeting the budget, the false alarms being non-increasing in the threshold
    lo, hi = 0, cand.size - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if meets(mid):
            hi = mid
        else:
            lo = mid + 1
    thr = float(cand[lo])
    dec = {lv: [trace(r, sc > thr) for r, sc in pairs] for lv, pairs in levels.items()}
    grid = evaluate_grid(dec, fs, (cf_ms,), ("causal",), total=True, **windows)
    per_level = {lv: _summary(grid[(lv, cf_ms, "causal")]) for lv in list(levels) + [TOTAL]}
    tot = grid[(TOTAL, cf_ms, "causal")]
    return {"ceiling": True, "note": CEILING_NOTE, "cf_ms": cf_ms, "cf_mode": "causal",
            "decision": "score > threshold", "fa_key": fa_key, "choose_on": choose_on, "max_fa_per_hour": budget,
            "threshold": thr, "quantile": float(np.count_nonzero(pooled <= thr)) / pooled.size,
            "candidates": int(cand.size), "free_samples": int(pooled.size),
            "never": bool(tot.alarms_free + tot.alarms_collision == 0), "levels": per_level}


def _summary(ev: Evaluation) -> dict[str, Any]:
    det = int(ev.events - ev.DFn)
    return {"events": int(ev.events), "detected": det, "DFn": int(ev.DFn),
            "detected_share": det / ev.events if ev.events else None, "DD_mean_ms": ev.DD_mean_ms,
            "FA_free": int(ev.fa_free), "FA_collision": int(ev.fa_collision),
            "FA_per_hour_free": ev.FA_per_hour_free, "FA_per_hour_collision": ev.FA_per_hour_collision,
            "FA_per_hour": ev.FA_per_hour, "free_minutes": float(ev.free_minutes)}
