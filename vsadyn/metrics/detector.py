"""The common case in one call: a fitted detector and recordings in, its rows, operating point and curve out.

`evaluate_detector` scores a fitted detector (any object with the detector
protocol's ``score`` and ``predict``; `vsadyn.Detector` or a class of your
own) on recordings grouped by level, evaluates its raw decisions over a sweep
of causal filters (`evaluate_grid`), picks its operating point
(`operating_point`) and traces its trade-off curve (`vsadyn.metrics.tradeoff`).
The result, a `DetectorEvaluation`, writes a valid ``results.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, TimeAxisError
from ..recording import Recording
from .alarms import CF_MODES, PRE_ONSET_MS, RELEASE_MS, RESET_S, _check_mode
from .grid import (
    MAX_FA_PER_HOUR_FREE,
    MAX_FA_PER_HOUR_STREAM,
    TOTAL,
    check_level,
    evaluate_grid,
    operating_point,
    rows_from_grid,
    trace,
)
from .results import KINDS, build_results, write_results
from .tradeoff import SCALES, curve, decision_threshold, point

__all__ = ["SWEEP_MS", "DetectorEvaluation", "evaluate_detector", "decide", "recordings_by_level"]

#: the filter lengths of the default sweep [ms]: 0 (none) to 20 ms, every millisecond
SWEEP_MS = tuple(float(c) for c in range(0, 21))


@dataclass
class DetectorEvaluation:
    """One detector's evaluation (`evaluate_detector`): its grid, rows, operating point and trade-off.

    Parameters
    ----------
    method : str
        The detector's name in the rows.
    kind : str
        Its family (one of `vsadyn.metrics.KINDS`).
    fs : float
        The recordings' sampling rate [Hz].
    grid : dict (level, cf_ms, mode) -> Evaluation
        Every level (and ``"total"`` with several), filter and mode.
    rows : list of dict
        The result rows (`rows_from_grid`).
    operating_point : dict
        The shortest causal filter within the false-alarm budget (`operating_point`).
    threshold : float or None
        The decision threshold on the score (None: the detector's own ``predict``, no curve).
    curve : list of dict or None
        The trade-off curve at the operating filter (the longest swept filter where
        the budget is never met); None without a threshold.
    point : dict or None
        The single trade-off point of a detector without a threshold.
    fa_key : str
        The false-alarm field of the budget (``"FA_per_hour_free"`` or ``"FA_per_hour_collision"``).
    budget : float
        The budget [false alarms per hour].
    level : str
        The level the operating point and the curve are taken at.
    windows : dict
        The evaluation's ``reset_s``, ``release_ms``, ``pre_onset_ms``.
    scores : dict level -> list of ndarray, or None
        Each recording's score (-inf where masked invalid), with ``keep_scores``.
    """

    method: str
    kind: str
    fs: float
    grid: dict
    rows: list
    operating_point: dict
    threshold: float | None
    curve: list | None
    point: dict | None
    fa_key: str
    budget: float
    level: str
    windows: dict = field(default_factory=dict)
    scores: dict | None = None

    def results(self, config: Mapping[str, Any] | None = None, info: Mapping[str, Any] | None = None,
                **extra: Any) -> dict[str, Any]:
        """A validated ``results.json`` object of this one detector (`vsadyn.metrics.build_results`).

        Parameters
        ----------
        config : mapping, optional
            What produced the numbers (free form); the evaluation's windows are added.
        info : mapping, optional
            The method's entry (``train_s``, ``step_us``, ...); its ``kind`` is this evaluation's.
        **extra
            Further top-level entries.

        Returns
        -------
        dict
        """
        cfg = {"fs": self.fs, "evaluation": dict(self.windows), **dict(config or {})}
        tr = {"fa_key": self.fa_key, "budget": self.budget, "scales": list(SCALES),
              "curves": {} if self.curve is None else {self.method: self.curve},
              "points": {} if self.point is None else {self.method: self.point}}
        methods = {self.method: {**dict(info or {}), "kind": self.kind}}
        return build_results(cfg, methods, self.rows, [self.operating_point], grids={self.method: self.grid},
                             tradeoff=tr, **extra)

    def write(self, path: str | Path, config: Mapping[str, Any] | None = None, **kwargs: Any) -> Path:
        """Write `results` to ``path`` atomically (a ``.json`` file, or a folder that gets ``results.json``)."""
        p = Path(path)
        if p.suffix != ".json":
            p = p / "results.json"
        return write_results(p, self.results(config, **kwargs))


def recordings_by_level(recordings: Recording | Sequence[Recording] | Mapping[Any, Sequence[Recording]],
                        level: str = "all") -> dict[str, list[Recording]]:
    """Recordings grouped by level: a mapping level -> recordings as given, or one list (or recording) as ``level``.

    Raises `ConfigError` for an empty level or a level key `vsadyn.metrics.check_level` refuses, and
    `TypeError` for anything but recordings.

    Parameters
    ----------
    recordings : Recording, sequence of Recording, or mapping level -> sequence of Recording
        What `evaluate_detector` was given.
    level : str
        The level key of a plain list or recording.

    Returns
    -------
    dict of str to list of Recording
    """
    if isinstance(recordings, Recording):
        recordings = [recordings]
    groups = dict(recordings) if isinstance(recordings, Mapping) else {level: list(recordings)}
    if not groups:
        raise ConfigError("recordings: expected at least one level of recordings, got none")
    out: dict[str, list[Recording]] = {}
    for lv, recs in groups.items():
        key = check_level(lv, "recordings level")
        if key in out:
            raise ConfigError(f"recordings: two levels are named {key!r}")
        if isinstance(recs, Recording):
            recs = [recs]
        recs = list(recs)
        if not recs:
            raise ConfigError(f"recordings[{key!r}]: expected at least one recording, got none")
        for r in recs:
            if not isinstance(r, Recording):
                raise TypeError(f"recordings[{key!r}]: expected vsadyn.Recording objects, got {type(r).__name__}")
        out[key] = recs
    return out


def decide(detector: Any, recordings: Mapping[str, Sequence[Recording]], mask_invalid: bool = True,
           progress: bool = False) -> tuple[float | None, dict[str, list], dict[str, list] | None]:
    """Score once and decide: the decision threshold, the traces per level and the scores per level.

    With a decision threshold (`decision_threshold`), the decision is ``score >
    threshold`` (what ``predict`` returns, without scoring twice) and the
    scores are kept for the trade-off curve; without one, ``predict`` and no
    scores. With ``mask_invalid``, no decision is positive at a sample the
    recording marks invalid (``Recording.valid`` False: a dropped sample, the
    drives off): a fault is never an alarm. ``progress`` shows a bar over the
    recordings.

    Parameters
    ----------
    detector : object
        A fitted detector (``predict``, and ``score`` with a ``decision_threshold``).
    recordings : mapping level -> sequence of Recording
        The recordings to decide on (`recordings_by_level`).
    mask_invalid : bool
        No positive decision at a sample marked invalid.
    progress : bool
        Show a progress bar over the recordings.

    Returns
    -------
    threshold : float or None
    traces : dict level -> list of `trace` tuples
    scores : dict level -> list of (recording, score) or None
    """
    thr = decision_threshold(detector)
    traces: dict[str, list] = {}
    scores: dict[str, list] | None = None if thr is None else {}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=sum(len(v) for v in recordings.values()), unit="rec",
                   desc=f"{type(detector).__name__}: recordings")
    for lv, recs in recordings.items():
        traces[lv] = []
        for r in recs:
            if bar is not None:
                bar.update()
            if thr is None:
                dec, sc = np.asarray(detector.predict(r), dtype=bool), None
            else:
                sc = np.asarray(detector.score(r), dtype=np.float64)
                if mask_invalid and r.valid is not None:
                    sc = np.where(r.valid, sc, -np.inf)
                dec = sc > thr
            if dec.shape != (r.n_samples,):
                raise ConfigError(f"{type(detector).__name__}: expected one decision per sample, shape "
                                  f"({r.n_samples},), got {dec.shape}")
            if mask_invalid and r.valid is not None:
                dec = dec & np.asarray(r.valid, dtype=bool)
            traces[lv].append(trace(r, dec))
            if scores is not None:
                scores.setdefault(lv, []).append((r, sc))
    if bar is not None:
        bar.close()
    return thr, traces, scores


def evaluate_detector(
    detector: Any,
    recordings: Recording | Sequence[Recording] | Mapping[Any, Sequence[Recording]],
    *,
    name: str | None = None,
    level: str = "all",
    cf_ms: Sequence[float] = SWEEP_MS,
    modes: Sequence[str] = CF_MODES,
    reset_s: float = RESET_S,
    release_ms: float = RELEASE_MS,
    pre_onset_ms: float = PRE_ONSET_MS,
    merge_ms: float = 0.0,
    max_fa_per_hour: float | None = None,
    cf_max_ms: float | None = None,
    scales: Sequence[float] = SCALES,
    mask_invalid: bool = True,
    keep_scores: bool = False,
    progress: bool = False,
) -> DetectorEvaluation:
    """Evaluate a fitted detector on recordings: rows for every level and filter, the operating point, the curve.

    Parameters
    ----------
    detector : object
        A fitted detector: ``predict(recording)`` (and ``score`` where it has a
        ``decision_threshold``), e.g. any `vsadyn.Detector` subclass.
    recordings : Recording, sequence of Recording, or mapping level -> sequence of Recording
        The test recordings, collision and collision-free (`vsadyn.metrics.is_free`),
        all at one sampling rate; a plain sequence is one level named ``level``.
        Level keys are free (``"1"``, ``"real"``, ``"payload-2kg"``); several
        levels are also pooled as ``"total"``.
    name : str, optional
        The detector's name in the rows (default: its class name).
    level : str
        The level of a plain sequence of recordings.
    cf_ms : sequence of float
        The causal filter lengths evaluated [ms] (default 0-20 ms).
    modes : sequence of str
        ``"causal"`` (the robot's evaluation) and/or ``"paper"`` (the paper's, acausal).
    reset_s, release_ms, pre_onset_ms : float
        How long an alarm holds [s], the release tolerance [ms], the window's
        opening before the onset where the recording has no contact signal [ms].
    merge_ms : float
        The paper mode's merging gap of rising edges [ms].
    max_fa_per_hour : float, optional
        The operating point's false-alarm budget. Default: 10 per 45 min of
        free motion where there are collision-free recordings
        (``FA_per_hour_free``), else 10 per hour of motion
        (``FA_per_hour_collision``, a robot's stream).
    cf_max_ms : float, optional
        The longest filter the operating point may use [ms] (default: the longest in ``cf_ms``).
    scales : sequence of float
        The trade-off curve's threshold scales.
    mask_invalid : bool
        No alarm at a sample the recording marks invalid (``Recording.valid``).
    keep_scores : bool
        Keep each recording's score in the result (``scores``), e.g. for a figure.
    progress : bool
        A progress bar over the recordings while they are scored.

    Returns
    -------
    DetectorEvaluation

    Examples
    --------
    >>> ev = evaluate_detector(det, {"1": level1_recordings, "real": robot_log})  # doctest: +SKIP
    >>> ev.operating_point["cf_ms"], ev.operating_point["DFn"]                    # doctest: +SKIP
    >>> ev.write("runs/mine")                                                      # doctest: +SKIP
    """
    recs = recordings_by_level(recordings, level)
    fss = {float(r.fs) for rs in recs.values() for r in rs}
    if len(fss) != 1:
        raise TimeAxisError(f"recordings: expected one sampling rate, got {sorted(fss)} Hz")
    fs = fss.pop()
    modes = tuple(_check_mode(m) for m in modes)
    if "causal" not in modes:
        raise ConfigError("modes: expected 'causal' among them (the operating point is causal)")
    sweep = tuple(sorted({float(c) for c in cf_ms}))
    if not sweep:
        raise ConfigError("cf_ms: expected at least one filter length")
    cf_max = sweep[-1] if cf_max_ms is None else float(cf_max_ms)
    method = type(detector).__name__ if name is None else name
    kind = getattr(detector, "kind", "other")
    kind = kind if kind in KINDS else "other"
    windows = {"reset_s": float(reset_s), "release_ms": float(release_ms), "pre_onset_ms": float(pre_onset_ms)}

    thr, traces, scores = decide(detector, recs, mask_invalid, progress)
    grid = evaluate_grid(traces, fs, sweep, modes, merge_ms=merge_ms, **windows)
    rows = rows_from_grid(method, grid)
    top = TOTAL if len(recs) > 1 else next(iter(recs))
    has_free = any(tr[2] for trs in traces.values() for tr in trs)
    fa_key = "FA_per_hour_free" if has_free else "FA_per_hour_collision"
    budget = (MAX_FA_PER_HOUR_FREE if has_free else MAX_FA_PER_HOUR_STREAM) if max_fa_per_hour is None \
        else float(max_fa_per_hour)
    if not (math.isfinite(budget) and budget >= 0):
        raise ConfigError(f"max_fa_per_hour: expected a number >= 0, got {max_fa_per_hour!r}")
    op = operating_point(rows, method, budget, fa_key, top, "causal", cf_max)
    cf_op = op["cf_ms"] if op["reached"] else max(c for c in sweep if c <= cf_max + 1e-9) \
        if any(c <= cf_max + 1e-9 for c in sweep) else sweep[0]
    crv = pt = None
    if scores is None:
        pt = point(grid, cf_op, fa_key, top)
    else:
        crv = curve(scores, thr, fs, cf_op, fa_key, top, scales, **windows)
    kept = None if not keep_scores or scores is None else {lv: [sc for _, sc in p] for lv, p in scores.items()}
    return DetectorEvaluation(method=method, kind=kind, fs=fs, grid=grid, rows=rows, operating_point=op,
                              threshold=thr, curve=crv, point=pt, fa_key=fa_key, budget=budget, level=top,
                              windows=windows, scores=kept)
