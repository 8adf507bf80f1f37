"""Results of a comparison: the evaluation grid, ``results.json`` and ``results.md``.

A study (``studies.compare``, ``studies.real``) collects each detector's raw
decisions per level, calls `evaluate_method` to get one result row per
(level, filter length, filter mode), picks `operating_points`, and writes
`build_results` with `write_results` and `write_markdown`.

``results.json`` (``"schema": 2``)::

    {"schema": 2,
     "config": {...},                      # what produced the numbers (free form, JSON)
     "methods": {NAME: {"kind": "model-based" | "learned" | "hybrid" | "reference",
                        "train_s": float, "step_us": float}},
     "rows": [{"method", "level", "cf_ms", "cf_mode", "events", "DFn",
               "DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms",
               "FPn_free", "FPn_collision", "free_minutes",
               # optional: "collision_minutes", "FP_per_hour_free", "FP_per_hour_collision",
               # the robot's evaluation (causal rows; null in paper rows): "alarms_free", "alarms_collision",
               # "FA_free", "FA_collision", "release_alarms", "FA_per_hour_free", "FA_per_hour_collision",
               # "FA_per_hour", "early", "DD_p50_all_ms", "DD_p95_all_ms", "within_5ms" ... "within_50ms",
               # "seed", "n_seeds", "<field>_std", "<field>_ci_low", "<field>_ci_high" (mean over seeds)
               }, ...],
     "operating_points": [{"method", "level", "cf_mode", "max_fp", "fp_key", "reached",
                           "cf_ms", "events", "DFn", "DD_mean_ms", ...}, ...],
     # optional (studies.compare): detections per band of the events' peak external torque
     "by_strength": {"signal", "level", "cf_ms", "cf_mode",
                     "methods": {NAME: [{"lo", "hi", "events", "detected"}, ...]}},
     # optional (several seeds): each seed's own rows, from which the intervals can be recomputed
     "rows_per_seed": [{"seed": int, "rows": [row, ...]}, ...],
     # optional (several seeds, or one seed's per-event outcomes): `results_statistics`
     "statistics": {"over": "seeds" | "events", "level", "n_boot", "seed", "n_seeds", "seeds", "criterion",
                    "intervals": [{"method", "level", "cf_ms", "cf_mode", "at_operating_point", "field",
                                   "mean", "ci_low", "ci_high", "n"}, ...],
                    "significance": [{"level", "rank", "method", "cf_ms", "n", "DFn", "DFn_ci_low", ...,
                                      "previous", "previous_field", "previous_diff", "previous_low",
                                      "previous_high", "previous_significant", "best", "best_...": ...}, ...],
                    "seed_spread": [{"method", "kind", "level", "cf_ms", "at_operating_point", "seeds",
                                     "DFn", "DFn_min", "DFn_max", "DFn_std", "fa_key", "FA", ...}, ...]}}

The schema number stays 2: every entry added since (the interval fields of a
row, ``rows_per_seed``, ``statistics``) is optional, so a file written before
them loads unchanged.

In a ``"causal"`` row, DFn and DD are the robot's evaluation (alarms against
the event windows, `studies.metrics`); in a ``"paper"`` row they are the
paper's (after-the-fact filter, rising edges). Method names are exactly those
of `METHOD_NAMES`; levels are ``"4"``, ``"3"``, ``"2"``, ``"total"``
(simulation) or ``"real"`` (a real robot's stream). A delay that is undefined
(no event detected, or a quantile that falls on a miss) is ``null``, never NaN.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from vsadyn.errors import ConfigError, DataFileError
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.recording import Recording

from .metrics import (
    CF_MODES,
    PRE_ONSET_MS,
    RELEASE_MS,
    RESET_S,
    WITHIN_MS,
    Evaluation,
    evaluate_sweep,
    event_peaks,
    operating_point,
    unpack_trace,
)
from .stats import (
    LEVEL,
    N_BOOT,
    bootstrap_columns_ci,
    bootstrap_events_ci,
    paired_difference,
    paired_events_difference,
)

__all__ = [
    "SCHEMA",
    "METHOD_NAMES",
    "METHOD_KINDS",
    "KINDS",
    "REFERENCE_METHODS",
    "ALARM_FIELDS",
    "MAX_FA_PER_HOUR_FREE",
    "MAX_FA_PER_HOUR_STREAM",
    "LEVELS",
    "ROW_FIELDS",
    "OPTIONAL_ROW_FIELDS",
    "GOALS",
    "PAPER_MAD_CNN",
    "trace",
    "event_peaks_by_level",
    "evaluate_grid",
    "row_from_evaluation",
    "rows_from_grid",
    "evaluate_method",
    "mean_over_seeds",
    "results_statistics",
    "STAT_FIELDS",
    "operating_points",
    "winners",
    "build_results",
    "jsonable",
    "validate_results",
    "write_results",
    "load_results",
    "render_markdown",
    "write_markdown",
]

SCHEMA = 2

#: every detector's name, in the order tables list them
METHOD_NAMES = (
    "MOB-const", "MOB-dyn", "MOB-motor", "KF",
    "MAD-CNN", "M-CNN", "MD-CNN", "MA-CNN", "AD-CNN", "MNN", "1D-CNN",
    "Hybrid", "Oracle", "Always-on", "Never",
    "Res-const", "Res-dyn",
    "Adaptive", "Adaptive-state", "KF-bias", "FM-Net", "PI-Hybrid",
)
#: the kind of each detector
METHOD_KINDS = {
    "MOB-const": "model-based", "MOB-dyn": "model-based", "MOB-motor": "model-based", "KF": "model-based",
    "MAD-CNN": "learned", "M-CNN": "learned", "MD-CNN": "learned", "MA-CNN": "learned",
    "AD-CNN": "learned", "MNN": "learned", "1D-CNN": "learned",
    "Hybrid": "hybrid", "Oracle": "reference", "Always-on": "reference", "Never": "reference",
    # real robot without a dynamic model of its own: identified map of the controller's model torque
    "Res-const": "model-based", "Res-dyn": "model-based",
    # detectors that adapt to what the model misses, or learn it from free motion only
    "Adaptive": "model-based", "Adaptive-state": "model-based", "KF-bias": "model-based", "FM-Net": "learned", "PI-Hybrid": "hybrid",
}
KINDS = ("model-based", "learned", "hybrid", "reference")
#: the reference rows: they bound the real detectors and never win a column
REFERENCE_METHODS = ("Oracle", "Always-on", "Never")
LEVELS = ("4", "3", "2", "total", "real")
_LEVEL_TITLES = {"4": "Level 4 (highest)", "3": "Level 3", "2": "Level 2", "total": "Total", "real": "Real robot"}

ROW_FIELDS = (
    "method", "level", "cf_ms", "cf_mode", "events", "DFn",
    "DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms",
    "FPn_free", "FPn_collision", "free_minutes",
)
#: the robot's evaluation (alarms, false alarms, delays with misses): causal rows only, null in paper rows
ALARM_FIELDS = ("alarms_free", "alarms_collision", "FA_free", "FA_collision", "release_alarms", "FA_per_hour_free",
                "FA_per_hour_collision", "FA_per_hour", "early", "DD_p50_all_ms", "DD_p95_all_ms") \
    + tuple(f"within_{ms:g}ms" for ms in WITHIN_MS)
OPTIONAL_ROW_FIELDS = ("collision_minutes", "FP_per_hour_free", "FP_per_hour_collision", "seed", "n_seeds") \
    + ALARM_FIELDS
_NUMERIC_FIELDS = (
    "events", "DFn", "DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", "FPn_free", "FPn_collision",
    "free_minutes", "collision_minutes", "FP_per_hour_free", "FP_per_hour_collision",
) + ALARM_FIELDS
_NULLABLE = {"DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", "FP_per_hour_free",
             "FP_per_hour_collision"} | set(ALARM_FIELDS)
#: DD may be negative in a causal row (an early detection: the alarm came before the label's onset)
_SIGNED = {"DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", "DD_p50_all_ms", "DD_p95_all_ms"}
#: a numeric field's spread over seeds: the standard deviation and the interval of the mean (`mean_over_seeds`)
_SPREAD_SUFFIXES = ("_std", "_ci_low", "_ci_high")
_ROW_KEYS = set(ROW_FIELDS) | set(OPTIONAL_ROW_FIELDS) | {f + x for f in _NUMERIC_FIELDS for x in _SPREAD_SUFFIXES}

#: the operating point's false-alarm budget: 10 false alarms per 45 minutes of free motion (simulation) ...
MAX_FA_PER_HOUR_FREE = 10.0 / 0.75
#: ... and 10 per hour of motion on a real robot's stream (no collision-free recordings)
MAX_FA_PER_HOUR_STREAM = 10.0

#: the project's goals for the best detector (simulated protocol, causal filter included in DD)
GOALS = {"DFn": 0, "FPn_free": 10, "DD_mean_ms": 15.0}

#: MAD-CNN's published totals (paper, ablation table: 516 events, 45 free minutes, no filter)
PAPER_MAD_CNN = {"events": 516, "DFn": 0, "DD_mean_ms": 12.0502, "FPn": 581, "cf_ms": 0.0}


# --------------------------------------------------------------------------- the evaluation grid
def trace(recording: Recording, decision: Any, free: bool | None = None
          ) -> tuple[np.ndarray | None, np.ndarray, bool, np.ndarray | None]:
    """The ``(label, decision, free, contact)`` of a recording and a detector's raw decision.

    ``free`` defaults to whether ``recording.meta["split"]`` ends in
    ``"free"`` (``"test_free"``, ``"train_free"``); a recording without a
    label is collision-free. ``contact`` is ``contact_force > 0`` where the
    recording has the ground truth (the event windows open there), else None.
    """
    if free is None:
        split = str(recording.meta.get("split", ""))
        free = split.endswith("free") or recording.label is None
    contact = None if recording.contact_force is None else recording.contact_force > 0.0
    return recording.label, np.asarray(decision), bool(free), contact


def event_peaks_by_level(recordings_by_level: Mapping[str, Sequence[Recording]], field: str) -> dict[str, np.ndarray]:
    """Each event's peak ``|recording.<field>|`` per level, in the order `evaluate_grid` counts the events.

    Collision-free recordings (see `trace`) contribute nothing, as in the evaluation.

    Parameters
    ----------
    recordings_by_level : mapping level -> sequence of Recording
    field : str
        A per-sample field of the recordings, e.g. ``"tau_ext"`` [N m] or ``"contact_force"`` [N].
    """
    out = {}
    for lv, recs in recordings_by_level.items():
        parts = [np.zeros(0)]
        for r in recs:
            if not trace(r, np.zeros(0))[2]:
                x = getattr(r, field, None)
                if x is None:
                    raise ConfigError(f"recording {r.meta.get('name', '?')!r}: has no field {field!r} "
                                      "to take event peaks of")
                parts.append(event_peaks(r.label, x))
        out[str(lv)] = np.concatenate(parts)
    return out


def evaluate_grid(
    decisions_by_level: Mapping[str, Sequence[tuple[Any, Any, bool]]],
    fs: float,
    cf_ms_list: Sequence[float] = (0.0, 15.0),
    modes: Sequence[str] = CF_MODES,
    total: bool | None = None,
    merge_ms: float = 0.0,
    reset_s: float = RESET_S,
    release_ms: float = RELEASE_MS,
    pre_onset_ms: float = PRE_ONSET_MS,
) -> dict[tuple[str, float, str], Evaluation]:
    """Evaluate one detector's decisions on every level, filter length and mode.

    Parameters
    ----------
    decisions_by_level : mapping level -> sequence of (label, decision, free[, contact])
        Level keys among `LEVELS` (``"4"``, ``"3"``, ``"2"``, or ``"real"``);
        each tuple is one recording (see `trace`): label (N,) 0/1 or None
        for a free recording, raw decision (N,) bool, whether the recording
        is collision-free, and where the contact is on (or None).
    fs : float
        Sampling rate [Hz].
    cf_ms_list : sequence of float
        Continuous filter lengths [ms].
    modes : sequence of str
        Filter modes (``"causal"``, ``"paper"``).
    total : bool or None
        Add a ``"total"`` level pooling all levels; default: when there is
        more than one level.
    merge_ms : float
        False-positive merging gap [ms] (`studies.metrics.evaluate`).
    reset_s, release_ms, pre_onset_ms : float
        The alarms' reset time, the release tolerance and the window's opening
        before the onset without a contact signal (`studies.metrics.evaluate`).

    Returns
    -------
    dict (level, cf_ms, mode) -> Evaluation
    """
    for lv in decisions_by_level:
        if str(lv) not in LEVELS or str(lv) == "total":
            raise ConfigError(f"level: expected one of {[x for x in LEVELS if x != 'total']}, got {lv!r}")
    for m in modes:
        if m not in CF_MODES:
            raise ConfigError(f"cf_mode: expected one of {list(CF_MODES)}, got {m!r}")
    grid: dict[tuple[str, float, str], Evaluation] = {}
    per_level: dict[str, list[dict]] = {}
    for lv, traces in decisions_by_level.items():
        per_level[str(lv)] = []
        for tr in traces:
            lab, dec, free, contact = unpack_trace(tr)
            per_level[str(lv)].append(evaluate_sweep(lab, dec, fs, cf_ms_list, modes, free=free, merge_ms=merge_ms,
                                                     contact=contact, reset_s=reset_s, release_ms=release_ms,
                                                     pre_onset_ms=pre_onset_ms))
    keys = [(float(c), m) for c in cf_ms_list for m in modes]
    for lv, sweeps in per_level.items():
        for c, m in keys:
            grid[(lv, c, m)] = Evaluation.merge(s[(c, m)] for s in sweeps) if sweeps else \
                Evaluation(cf_ms=c, cf_mode=m, has_alarms=m == "causal")
    if total is None:
        total = len(per_level) > 1
    if total:
        for c, m in keys:
            grid[("total", c, m)] = Evaluation.merge(grid[(lv, c, m)] for lv in per_level)
    return grid


def row_from_evaluation(method: str, level: str, ev: Evaluation, **extra: Any) -> dict[str, Any]:
    """One result row (the schema's fields plus FP-per-hour fields) from an `Evaluation`."""
    d = ev.as_dict()
    row = {"method": method, "level": str(level)}
    row.update({k: d[k] for k in ROW_FIELDS[2:]})
    row.update({k: d[k] for k in ("collision_minutes", "FP_per_hour_free", "FP_per_hour_collision") + ALARM_FIELDS})
    row.update(extra)
    return row


def rows_from_grid(method: str, grid: Mapping[tuple[str, float, str], Evaluation]) -> list[dict[str, Any]]:
    """Result rows of one detector, ordered by level, filter mode and length."""
    order = {lv: i for i, lv in enumerate(LEVELS)}
    keys = sorted(grid, key=lambda k: (order[k[0]], CF_MODES.index(k[2]), k[1]))
    return [row_from_evaluation(method, k[0], grid[k]) for k in keys]


def evaluate_method(
    name: str,
    decisions_by_level: Mapping[str, Sequence[tuple[Any, Any, bool]]],
    fs: float,
    cf_ms_list: Sequence[float] = (0.0, 15.0),
    modes: Sequence[str] = CF_MODES,
    total: bool | None = None,
    merge_ms: float = 0.0,
) -> list[dict[str, Any]]:
    """Result rows of one detector over every level, filter length and mode.

    ``rows_from_grid(name, evaluate_grid(...))``; see `evaluate_grid` for the
    parameters. ``name`` must be one of `METHOD_NAMES`.
    """
    if name not in METHOD_NAMES:
        raise ConfigError(f"method: expected one of {list(METHOD_NAMES)}, got {name!r}")
    return rows_from_grid(name, evaluate_grid(decisions_by_level, fs, cf_ms_list, modes, total, merge_ms))


def mean_over_seeds(
    rows_per_seed: Sequence[Sequence[Mapping[str, Any]]],
    *,
    level: float = LEVEL,
    n_boot: int = N_BOOT,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Average result rows over seeds: each numeric field's mean, spread and interval, and ``n_seeds``.

    Rows are matched by (method, level, cf_ms, cf_mode); a row missing from
    some seed is averaged over the seeds that have it. A delay that is None
    in some seeds is averaged over the others (None if all are None).

    Each numeric field ``f`` gets ``f_std``, the sample standard deviation
    (0 for one seed), and ``f_ci_low``, ``f_ci_high``: the percentile-bootstrap
    interval of the mean over the seeds (`studies.stats.bootstrap_mean_ci`;
    zero width for one seed, None where ``f`` is None).

    Parameters
    ----------
    rows_per_seed : sequence of sequences of row mappings
        One sequence of rows (`evaluate_method`) per seed.
    level, n_boot, seed
        The intervals' coverage, resamples and random seed (`studies.stats`).
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for rows in rows_per_seed:
        for r in rows:
            groups.setdefault((r["method"], str(r["level"]), float(r["cf_ms"]), r["cf_mode"]), []).append(r)
    out = []
    for (method, lv, cf, mode), rs in groups.items():
        row: dict[str, Any] = {"method": method, "level": lv, "cf_ms": cf, "cf_mode": mode}
        fields = [f for f in _NUMERIC_FIELDS if f in rs[0] or any(r.get(f) is not None for r in rs)]
        table = np.array([[np.nan if r.get(f) is None else float(r[f]) for f in fields] for r in rs]).reshape(
            len(rs), len(fields))
        _, low, high = bootstrap_columns_ci(table, level=level, n_boot=n_boot, seed=seed) if fields else ((), (), ())
        for j, f in enumerate(fields):
            vals = table[~np.isnan(table[:, j]), j]
            row[f] = float(np.mean(vals)) if vals.size else None
            row[f + "_std"] = float(np.std(vals, ddof=1)) if vals.size > 1 else (0.0 if vals.size else None)
            row[f + "_ci_low"] = float(low[j]) if vals.size else None
            row[f + "_ci_high"] = float(high[j]) if vals.size else None
        row["n_seeds"] = len(rs)
        out.append(row)
    return out


def operating_points(
    rows: Sequence[Mapping[str, Any]],
    methods: Iterable[str] | None = None,
    max_fp: float = MAX_FA_PER_HOUR_FREE,
    fp_key: str = "FA_per_hour_free",
    level: str = "total",
    cf_max_ms: float = 20.0,
) -> list[dict[str, Any]]:
    """`studies.metrics.operating_point` of each method (default: every method in ``rows``).

    The default budget is 10 false alarms per 45 minutes of free motion
    (`MAX_FA_PER_HOUR_FREE` per hour); a real stream uses ``FA_per_hour_collision``
    and `MAX_FA_PER_HOUR_STREAM`.
    """
    if methods is None:
        present = {r["method"] for r in rows}
        methods = [m for m in METHOD_NAMES if m in present]
    return [operating_point(rows, m, max_fp, fp_key, level, "causal", cf_max_ms) for m in methods]


_operating_points = operating_points  # build_results' parameter of the same name shadows it


# --------------------------------------------------------------------------- winners
_LOWER_IS_BETTER = ("DFn", "DD_mean_ms", "DD_p95_ms", "FPn_free", "FPn_collision")


def winners(
    rows: Sequence[Mapping[str, Any]],
    level: str = "total",
    cf_ms: float = 0.0,
    cf_mode: str = "causal",
    columns: Sequence[str] | None = None,
    exclude: Sequence[str] = REFERENCE_METHODS,
) -> list[dict[str, Any]]:
    """Which detector wins each column (lowest value), and by how much over the runner-up.

    ``columns`` default: DFn, mean DD and the false alarms per hour (free, and in
    collision recordings) for causal rows; the paper's FPn for paper rows. The
    reference rows (`REFERENCE_METHODS`) never win: Never would win every
    false-alarm column, Always-on every delay.

    Returns one dict per column: ``column, winners`` (list; several on a
    tie), ``value``, ``runner_up``, ``runner_up_value``, ``margin``
    (runner-up minus winner) and ``ratio`` (runner-up / winner, None if the
    winner is 0). Columns with no defined value are skipped; a column that
    is all zeros or equal for everyone is a tie of all.
    """
    sel = [
        r for r in rows
        if str(r["level"]) == str(level) and float(r["cf_ms"]) == float(cf_ms) and r["cf_mode"] == cf_mode
        and r["method"] not in exclude
    ]
    if columns is None:
        columns = ("DFn", "DD_mean_ms", "FA_per_hour_free", "FA_per_hour_collision") if cf_mode == "causal" \
            else ("DFn", "DD_mean_ms", "FPn_free", "FPn_collision")
    if all(r.get("free_minutes", 0) == 0 for r in sel):
        columns = [c for c in columns if c not in ("FPn_free", "FA_per_hour_free")]
    return _rank(sel, columns)


def _rank(sel: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[dict[str, Any]]:
    out = []
    for col in columns:
        vals = [(float(r[col]), r["method"]) for r in sel if r.get(col) is not None]
        if not vals:
            continue
        vals.sort(key=lambda x: (x[0], METHOD_NAMES.index(x[1]) if x[1] in METHOD_NAMES else 99))
        best = vals[0][0]
        win = [m for v, m in vals if v == best]
        rest = [(v, m) for v, m in vals if v != best]
        d: dict[str, Any] = {"column": col, "winners": win, "value": best,
                             "runner_up": None, "runner_up_value": None, "margin": None, "ratio": None}
        if rest:
            d.update(runner_up=rest[0][1], runner_up_value=rest[0][0], margin=rest[0][0] - best,
                     ratio=None if best == 0 else rest[0][0] / best)
        out.append(d)
    return out


# --------------------------------------------------------------------------- statistics
#: the fields given with an interval in `results_statistics` (the report's main columns)
STAT_FIELDS = ("DFn", "detected_share", "DD_mean_ms", "FA_per_hour_free", "FA_per_hour_collision")
#: what the significance table ranks by: failures at the operating point, then the mean delay
CRITERION = ("DFn", "DD_mean_ms")


def _seed_values(per_seed: Sequence[Mapping[tuple, Mapping[str, Any]]], key: tuple, field: str) -> np.ndarray:
    """One field of one row across the seeds, NaN where a seed lacks the row or the value."""
    out = np.full(len(per_seed), np.nan)
    for i, idx in enumerate(per_seed):
        r = idx.get(key)
        if r is None:
            continue
        if field == "detected_share":
            v = None if not r.get("events") else 1.0 - float(r["DFn"]) / float(r["events"])
        else:
            v = r.get(field)
        if v is not None:
            out[i] = float(v)
    return out


def _pair(a: Mapping[str, Any], b: Mapping[str, Any], over: str, opts: Mapping[str, Any]) -> dict[str, Any]:
    """The criterion's paired difference ``a - b``: in DFn, or in the mean DD where the DFn are equal."""
    field = "DFn" if a["DFn"] != b["DFn"] else "DD_mean_ms"
    if over == "seeds":
        va, vb = a["_seeds"].get(field), b["_seeds"].get(field)
        d = None if va is None or vb is None else paired_difference(va, vb, **opts)
    elif field == "DFn":
        ok = a["_detected"] is not None and b["_detected"] is not None and a["_detected"].shape == b["_detected"].shape
        d = paired_events_difference(a["_detected"], b["_detected"], **opts) if ok else None
    else:  # over the events both detect
        ok = a["_dd"] is not None and b["_dd"] is not None and a["_dd"].shape == b["_dd"].shape \
            and bool(np.any(~np.isnan(a["_dd"] - b["_dd"])))
        d = paired_difference(a["_dd"], b["_dd"], **opts) if ok else None
    if d is None:
        return {"field": field, "diff": None, "low": None, "high": None, "significant": None}
    return {"field": field, "diff": d["mean_diff"], "low": d["low"], "high": d["high"], "significant": d["significant"]}


def results_statistics(
    rows: Sequence[Mapping[str, Any]],
    operating_points: Sequence[Mapping[str, Any]],
    methods: Mapping[str, Mapping[str, Any]],
    *,
    rows_per_seed: Sequence[Sequence[Mapping[str, Any]]] | None = None,
    seeds: Sequence[int] | None = None,
    grids: Mapping[str, Mapping[tuple[str, float, str], Evaluation]] | None = None,
    cf_ms: Sequence[float] = (0.0, 15.0),
    level: float = LEVEL,
    n_boot: int = N_BOOT,
    seed: int = 0,
) -> dict[str, Any] | None:
    """Intervals, the significance of the ranking and the learned detectors' seed spread.

    With several seeds (``rows_per_seed``) everything is over the seeds: the
    mean over the seeds and its percentile-bootstrap interval
    (`studies.stats.bootstrap_mean_ci`, the same numbers as the
    ``<field>_ci_low/high`` of `mean_over_seeds`), and differences paired by
    seed (`studies.stats.paired_difference`). With one seed and its
    evaluation grids (``grids``), over that seed's events
    (`studies.stats.bootstrap_events_ci`; DFn differences paired by event,
    `studies.stats.paired_events_difference`; DD differences over the events
    both detect); false alarms then get no interval.

    Parameters
    ----------
    rows : sequence of row mappings
        The reported rows (the mean over the seeds with several).
    operating_points : sequence of mappings
        `operating_points` of ``rows``: each method's operating filter.
    methods : mapping name -> {"kind", ...}
        A method marked ``"learned": False`` (learned nothing) is not ranked.
    rows_per_seed : sequence of sequences of row mappings, optional
        Each seed's rows, in the order of ``seeds``.
    seeds : sequence of int, optional
        The seeds' numbers (default 0, 1, ...).
    grids : mapping name -> `evaluate_grid` result, optional
        One seed's evaluation grid per method (its per-event outcomes).
    cf_ms : sequence of float
        Causal filters [ms] whose rows get intervals, besides each method's operating filter.
    level, n_boot, seed
        The intervals' coverage, resamples and random seed (`studies.stats`).

    Returns
    -------
    dict or None
        ``over, level, n_boot, seed, n_seeds, seeds, criterion, intervals,
        significance, seed_spread`` (see the module docstring); None with
        one seed and no grids.
    """
    multi = rows_per_seed is not None and len(rows_per_seed) >= 2
    if not multi and grids is None:
        return None
    opts = {"level": level, "n_boot": n_boot, "seed": seed}
    over = "seeds" if multi else "events"
    per_seed = [_index(rs) for rs in rows_per_seed] if multi else []
    if multi:
        seeds = list(range(len(per_seed))) if seeds is None else [int(x) for x in seeds]
        if len(seeds) != len(per_seed):
            raise ConfigError(f"seeds: expected {len(per_seed)} seed numbers (one per rows_per_seed), got {len(seeds)}")
    else:
        seeds = None
    idx = _index(rows)
    present = [m for m in METHOD_NAMES if any(k[0] == m for k in idx)]
    levels = [lv for lv in LEVELS if any(k[1] == lv for k in idx)]
    op_cf = {o["method"]: float(o["cf_ms"]) for o in operating_points if o["reached"]}

    intervals: list[dict[str, Any]] = []
    cells: dict[tuple[str, str, float], dict[str, Any]] = {}  # what the ranking needs of each (method, level, cf)
    for m in present:
        for lv in levels:
            cfs = sorted({float(c) for c in cf_ms if (m, lv, float(c), "causal") in idx}
                         | ({op_cf[m]} if m in op_cf and (m, lv, op_cf[m], "causal") in idx else set()))
            for cf in cfs:
                key = (m, lv, cf, "causal")
                cell: dict[str, Any] = {"_seeds": {}, "_detected": None, "_dd": None}
                if multi:
                    fields = [f for f in STAT_FIELDS if f == "detected_share" or idx[key].get(f) is not None]
                    table = np.column_stack([_seed_values(per_seed, key, f) for f in fields])
                    mean, low, high = bootstrap_columns_ci(table, **opts)
                    n = (~np.isnan(table)).sum(axis=0)
                    found = {f: (mean[j], low[j], high[j], int(n[j])) for j, f in enumerate(fields)}
                    cell["_seeds"] = {f: table[:, j] for j, f in enumerate(fields)}
                else:
                    ev = grids.get(m, {}).get((lv, cf, "causal"))
                    if ev is None or ev.events == 0:
                        continue
                    b = bootstrap_events_ci(ev.detected, ev.dd_all_ms, **opts)
                    found = {f: (b[f], b[f + "_ci_low"], b[f + "_ci_high"], b["events"])
                             for f in ("DFn", "detected_share", "DD_mean_ms")}
                    cell["_detected"], cell["_dd"] = np.asarray(ev.detected, bool), np.asarray(ev.dd_all_ms, float)
                for f, (v, lo, hi, n) in found.items():
                    intervals.append({"method": m, "level": lv, "cf_ms": cf, "cf_mode": "causal",
                                      "at_operating_point": op_cf.get(m) == cf, "field": f, "mean": v,
                                      "ci_low": lo, "ci_high": hi, "n": n})
                cell.update({f: found[f] for f in found})
                cells[(m, lv, cf)] = cell

    significance: list[dict[str, Any]] = []
    ranked = [m for m in present if m in op_cf and m not in REFERENCE_METHODS
              and methods.get(m, {}).get("learned") is not False]
    for lv in levels:
        cand = []
        for m in ranked:
            c = cells.get((m, lv, op_cf[m]))
            if c is None or "DFn" not in c or c["DFn"][0] is None or not math.isfinite(c["DFn"][0]):
                continue
            dd = c.get("DD_mean_ms", (None, None, None, 0))
            dd_v = None if dd[0] is None or not math.isfinite(dd[0]) else float(dd[0])
            cand.append({"method": m, "cf_ms": op_cf[m], "n": c["DFn"][3], "DFn": float(c["DFn"][0]),
                         "DFn_ci_low": c["DFn"][1], "DFn_ci_high": c["DFn"][2], "DD_mean_ms": dd_v,
                         "DD_mean_ms_ci_low": dd[1] if dd_v is not None else None,
                         "DD_mean_ms_ci_high": dd[2] if dd_v is not None else None,
                         "_seeds": c["_seeds"], "_detected": c["_detected"], "_dd": c["_dd"]})
        cand.sort(key=lambda r: (r["DFn"], math.inf if r["DD_mean_ms"] is None else r["DD_mean_ms"],
                                 METHOD_NAMES.index(r["method"])))
        for i, r in enumerate(cand):
            out = {"level": lv, "rank": i + 1}
            out.update({k: v for k, v in r.items() if not k.startswith("_")})
            for who, j in (("previous", i - 1), ("best", 0)):
                d = _pair(r, cand[j], over, opts) if i > 0 else \
                    {"field": None, "diff": None, "low": None, "high": None, "significant": None}
                out.update({who: cand[j]["method"] if i > 0 else None, f"{who}_field": d["field"],
                            f"{who}_diff": d["diff"], f"{who}_low": d["low"], f"{who}_high": d["high"],
                            f"{who}_significant": d["significant"]})
            significance.append(out)

    spread: list[dict[str, Any]] = []
    if multi:
        top = "total" if "total" in levels else (operating_points[0]["level"] if operating_points else levels[-1])
        fa_key = operating_points[0]["fp_key"] if operating_points else "FA_per_hour_free"
        for m in present:
            if methods.get(m, {}).get("kind") not in ("learned", "hybrid"):
                continue
            cf = op_cf.get(m, 0.0)
            key = (m, top, cf, "causal")
            if key not in idx:
                continue
            r: dict[str, Any] = {"method": m, "kind": methods[m]["kind"], "level": top, "cf_ms": cf,
                                 "at_operating_point": m in op_cf, "seeds": list(seeds), "fa_key": fa_key}
            for name, f in (("DFn", "DFn"), ("DD_mean_ms", "DD_mean_ms"), ("FA", fa_key)):
                v = _seed_values(per_seed, key, f)
                ok = v[~np.isnan(v)]
                r[name] = [None if np.isnan(x) else float(x) for x in v]
                r[f"{name}_min"] = float(ok.min()) if ok.size else None
                r[f"{name}_max"] = float(ok.max()) if ok.size else None
                r[f"{name}_std"] = float(np.std(ok, ddof=1)) if ok.size > 1 else (0.0 if ok.size else None)
            spread.append(r)

    return {"over": over, "level": float(level), "n_boot": int(n_boot), "seed": int(seed),
            "n_seeds": len(per_seed) if multi else 1, "seeds": seeds,
            "criterion": "DFn at each method's operating filter, then the mean DD",
            "intervals": intervals, "significance": significance, "seed_spread": spread}


# --------------------------------------------------------------------------- results.json
def _finite_or_none(name: str, v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    if not math.isfinite(f):
        raise DataFileError(f"{name}: expected a finite number or null, got {v!r}")
    return f


def jsonable(obj: Any) -> Any:
    """Numpy scalars and arrays to plain JSON types; NaN to None."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


_jsonable = jsonable


def build_results(
    config: Mapping[str, Any],
    methods: Mapping[str, Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]],
    operating_points: Sequence[Mapping[str, Any]] | None = None,
    *,
    rows_per_seed: Sequence[Sequence[Mapping[str, Any]]] | None = None,
    seeds: Sequence[int] | None = None,
    grids: Mapping[str, Mapping[tuple[str, float, str], Evaluation]] | None = None,
    stats_cf_ms: Sequence[float] = (0.0, 15.0),
    **extra: Any,
) -> dict[str, Any]:
    """Assemble and validate a ``results.json`` object.

    Parameters
    ----------
    config : mapping
        What produced the numbers (protocol, seed(s), scale, arm config hash...).
    methods : mapping name -> {"kind", "train_s", "step_us"}
        ``kind`` defaults to `METHOD_KINDS` when omitted.
    rows : sequence of row mappings (`evaluate_method`).
    operating_points : sequence of mappings, optional
        Default: `operating_points` of ``rows`` at level ``"total"`` if the
        rows have it, else ``"real"`` (with ``FP_per_hour_collision``).
    rows_per_seed : sequence of sequences of row mappings, optional
        With several seeds, each seed's rows (``rows`` being their
        `mean_over_seeds`): kept as ``"rows_per_seed"`` and used for the
        ``"statistics"`` over the seeds (`results_statistics`).
    seeds : sequence of int, optional
        The seeds' numbers, in the order of ``rows_per_seed``; default
        ``config["seeds"]`` when it has one per seed, else 0, 1, ...
    grids : mapping name -> `evaluate_grid` result, optional
        With one seed, each method's evaluation grid: the ``"statistics"``
        are then over the seed's events. Not written to the file.
    stats_cf_ms : sequence of float
        Causal filters [ms] whose rows get intervals in ``"statistics"``,
        besides each method's operating filter.
    **extra
        Further top-level entries (JSON-serialisable), e.g. ``"oracle"``.

    Returns
    -------
    dict
        Validated by `validate_results`.
    """
    meth = {}
    for name, m in methods.items():
        d = dict(m)
        d.setdefault("kind", METHOD_KINDS.get(name))
        meth[name] = d
    if operating_points is None:
        levels = {str(r["level"]) for r in rows}
        if "total" in levels or not levels:
            operating_points = _operating_points(rows)
        else:
            lv = "real" if "real" in levels else sorted(levels)[0]
            operating_points = _operating_points(rows, max_fp=MAX_FA_PER_HOUR_STREAM, fp_key="FA_per_hour_collision",
                                                 level=lv)
    obj = {"schema": SCHEMA, "config": dict(config), "methods": meth, "rows": [dict(r) for r in rows],
           "operating_points": [dict(o) for o in operating_points]}
    multi = rows_per_seed is not None and len(rows_per_seed) >= 2
    if multi:
        if seeds is None:
            cs = config.get("seeds")
            seeds = list(cs) if isinstance(cs, (list, tuple)) and len(cs) == len(rows_per_seed) \
                else list(range(len(rows_per_seed)))
        if len(seeds) != len(rows_per_seed):
            raise ConfigError(f"seeds: expected {len(rows_per_seed)} seed numbers (one per rows_per_seed), "
                              f"got {len(seeds)}")
        obj["rows_per_seed"] = [{"seed": int(sd), "rows": [dict(r) for r in rs]}
                                for sd, rs in zip(seeds, rows_per_seed)]
    st = results_statistics(rows, obj["operating_points"], meth, rows_per_seed=rows_per_seed if multi else None,
                            seeds=seeds if multi else None, grids=None if multi else grids, cf_ms=stats_cf_ms)
    if st is not None:
        obj["statistics"] = st
    for k, v in extra.items():
        if k in obj:
            raise ConfigError(f"build_results: extra entry {k!r} would overwrite a schema entry")
        obj[k] = v
    obj = _jsonable(obj)
    validate_results(obj)
    return obj


def validate_results(obj: Any, allowed_methods: Sequence[str] = METHOD_NAMES) -> dict[str, Any]:
    """Check a results object against the schema; raise `DataFileError` naming the first problem.

    Returns ``obj`` unchanged when valid.
    """
    if not isinstance(obj, Mapping):
        raise DataFileError(f"results: expected a JSON object, got {type(obj).__name__}")
    for key in ("schema", "config", "methods", "rows"):
        if key not in obj:
            raise DataFileError(f"results: missing entry {key!r}")
    if obj["schema"] != SCHEMA:
        raise DataFileError(f"results.schema: expected {SCHEMA}, got {obj['schema']!r}")
    if not isinstance(obj["config"], Mapping):
        raise DataFileError("results.config: expected an object")
    methods = obj["methods"]
    if not isinstance(methods, Mapping):
        raise DataFileError("results.methods: expected an object")
    for name, m in methods.items():
        where = f"results.methods[{name!r}]"
        if name not in allowed_methods:
            raise DataFileError(f"{where}: expected a method name among {list(allowed_methods)}")
        if not isinstance(m, Mapping):
            raise DataFileError(f"{where}: expected an object")
        if m.get("kind") not in KINDS:
            raise DataFileError(f"{where}.kind: expected one of {list(KINDS)}, got {m.get('kind')!r}")
        for f in ("train_s", "step_us"):
            if f not in m:
                raise DataFileError(f"{where}.{f}: missing")
            v = m[f]
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                                  or v < 0):
                raise DataFileError(f"{where}.{f}: expected a number >= 0 or null, got {v!r}")
    _validate_rows(obj["rows"], methods, "results.rows")
    rps = obj.get("rows_per_seed")
    if rps is not None:
        if not isinstance(rps, list):
            raise DataFileError("results.rows_per_seed: expected a list")
        for i, e in enumerate(rps):
            w = f"results.rows_per_seed[{i}]"
            if not isinstance(e, Mapping) or set(e) != {"seed", "rows"}:
                raise DataFileError(f"{w}: expected an object with seed and rows")
            if isinstance(e["seed"], bool) or not isinstance(e["seed"], int):
                raise DataFileError(f"{w}.seed: expected an integer, got {e['seed']!r}")
            _validate_rows(e["rows"], methods, f"{w}.rows")
    st = obj.get("statistics")
    if st is not None:
        _validate_statistics(st, methods)
    bs = obj.get("by_strength")
    if bs is not None:
        _validate_strength(bs, methods)
    ops = obj.get("operating_points", [])
    if not isinstance(ops, list):
        raise DataFileError("results.operating_points: expected a list")
    for i, o in enumerate(ops):
        where = f"results.operating_points[{i}]"
        if not isinstance(o, Mapping):
            raise DataFileError(f"{where}: expected an object")
        for f in ("method", "level", "reached", "cf_ms", "DFn", "DD_mean_ms", "max_fp", "fp_key"):
            if f not in o:
                raise DataFileError(f"{where}: missing field {f!r}")
        if o["method"] not in methods:
            raise DataFileError(f"{where}.method: {o['method']!r} is not listed in results.methods")
        if not isinstance(o["reached"], bool):
            raise DataFileError(f"{where}.reached: expected true or false, got {o['reached']!r}")
        if o["reached"] and o["cf_ms"] is None:
            raise DataFileError(f"{where}: reached but cf_ms is null")
    return obj  # type: ignore[return-value]


def _validate_rows(rows: Any, methods: Mapping[str, Any], where_rows: str) -> None:
    """Check a list of result rows (`validate_results`); ``where_rows`` names it in the messages."""
    if not isinstance(rows, list):
        raise DataFileError(f"{where_rows}: expected a list")
    seen = set()
    for i, r in enumerate(rows):
        where = f"{where_rows}[{i}]"
        if not isinstance(r, Mapping):
            raise DataFileError(f"{where}: expected an object")
        for f in ROW_FIELDS:
            if f not in r:
                raise DataFileError(f"{where}: missing field {f!r}")
        unknown = set(r) - _ROW_KEYS
        if unknown:
            raise DataFileError(f"{where}: unknown fields {sorted(unknown)}")
        if r["method"] not in methods:
            raise DataFileError(f"{where}.method: {r['method']!r} is not listed in results.methods")
        if r["level"] not in LEVELS:
            raise DataFileError(f"{where}.level: expected one of {list(LEVELS)}, got {r['level']!r}")
        if r["cf_mode"] not in CF_MODES:
            raise DataFileError(f"{where}.cf_mode: expected one of {list(CF_MODES)}, got {r['cf_mode']!r}")
        spread = tuple(k for k in r if k.endswith(_SPREAD_SUFFIXES))
        for f in ("cf_ms",) + _NUMERIC_FIELDS + spread:
            if f not in r:
                continue
            v = r[f]
            if v is None:
                if f in _NULLABLE or f in spread:
                    continue
                raise DataFileError(f"{where}.{f}: expected a number, got null")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DataFileError(f"{where}.{f}: expected a finite number, got {v!r}")
            if v < 0 and _base_field(f) not in _SIGNED:
                raise DataFileError(f"{where}.{f}: expected a finite number >= 0, got {v!r}")
        if r["DFn"] > r["events"]:
            raise DataFileError(f"{where}: DFn {r['DFn']} exceeds events {r['events']}")
        key = (r["method"], r["level"], float(r["cf_ms"]), r["cf_mode"], r.get("seed"))
        if key in seen:
            raise DataFileError(f"{where}: duplicate row for {key[:4]}")
        seen.add(key)


def _base_field(f: str) -> str:
    """``DD_mean_ms`` of ``DD_mean_ms_ci_low`` (and of itself)."""
    for suffix in _SPREAD_SUFFIXES:
        if f.endswith(suffix):
            return f[: -len(suffix)]
    return f


def _validate_statistics(st: Any, methods: Mapping[str, Any]) -> None:
    where = "results.statistics"
    if not isinstance(st, Mapping):
        raise DataFileError(f"{where}: expected an object")
    if st.get("over") not in ("seeds", "events"):
        raise DataFileError(f"{where}.over: expected 'seeds' or 'events', got {st.get('over')!r}")
    lv = st.get("level")
    if isinstance(lv, bool) or not isinstance(lv, (int, float)) or not 0.0 < lv < 1.0:
        raise DataFileError(f"{where}.level: expected a coverage between 0 and 1, got {lv!r}")
    for key in ("intervals", "significance", "seed_spread"):
        items = st.get(key)
        if not isinstance(items, list):
            raise DataFileError(f"{where}.{key}: expected a list")
        for i, e in enumerate(items):
            if not isinstance(e, Mapping):
                raise DataFileError(f"{where}.{key}[{i}]: expected an object")
            if e.get("method") not in methods:
                raise DataFileError(f"{where}.{key}[{i}].method: {e.get('method')!r} is not listed in results.methods")
            if e.get("level") not in LEVELS:
                raise DataFileError(f"{where}.{key}[{i}].level: expected one of {list(LEVELS)}, got {e.get('level')!r}")
    for i, e in enumerate(st["intervals"]):
        lo, m, hi = e.get("ci_low"), e.get("mean"), e.get("ci_high")
        if None not in (lo, m, hi) and not lo <= m <= hi:
            raise DataFileError(f"{where}.intervals[{i}]: expected ci_low <= mean <= ci_high, "
                                f"got {lo!r}, {m!r}, {hi!r}")


def _validate_strength(bs: Any, methods: Mapping[str, Any]) -> None:
    where = "results.by_strength"
    if not isinstance(bs, Mapping):
        raise DataFileError(f"{where}: expected an object")
    for f in ("signal", "level", "cf_ms", "cf_mode", "methods"):
        if f not in bs:
            raise DataFileError(f"{where}: missing field {f!r}")
    if bs["level"] not in LEVELS or bs["cf_mode"] not in CF_MODES:
        raise DataFileError(f"{where}: expected a level among {list(LEVELS)} and a cf_mode among {list(CF_MODES)}")
    if not isinstance(bs["methods"], Mapping):
        raise DataFileError(f"{where}.methods: expected an object")
    for name, bands in bs["methods"].items():
        w = f"{where}.methods[{name!r}]"
        if name not in methods:
            raise DataFileError(f"{w}: {name!r} is not listed in results.methods")
        if not isinstance(bands, list) or not bands:
            raise DataFileError(f"{w}: expected a non-empty list of bands")
        for i, b in enumerate(bands):
            if not isinstance(b, Mapping) or not {"lo", "hi", "events", "detected"} <= set(b):
                raise DataFileError(f"{w}[{i}]: expected an object with lo, hi, events, detected")
            ok = all(isinstance(b[k], int) and not isinstance(b[k], bool) and b[k] >= 0 for k in ("events", "detected"))
            if not ok or b["detected"] > b["events"]:
                raise DataFileError(f"{w}[{i}]: expected counts 0 <= detected <= events, got {b['detected']!r}, "
                                    f"{b['events']!r}")


def write_results(path: str | Path, results: Mapping[str, Any]) -> Path:
    """Validate and write ``results.json`` atomically (NaN refused)."""
    validate_results(results)
    return atomic_write_json(path, results)


def load_results(path: str | Path) -> dict[str, Any]:
    """Read and validate a ``results.json``; `DataFileError` if missing, not JSON or off-schema."""
    p = Path(path)
    try:
        obj = json.loads(p.read_text())
    except FileNotFoundError:
        raise DataFileError(f"{p}: no such results file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataFileError(f"{p}: not a readable JSON results file: {exc}") from exc
    try:
        return validate_results(obj)
    except DataFileError as exc:
        raise DataFileError(f"{p}: {exc}") from exc


# --------------------------------------------------------------------------- results.md
def _fmt(v: Any, nd: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and v.is_integer() and nd == 0:
        return str(int(v))
    if isinstance(v, int):
        return str(v)
    return f"{float(v):.{nd}f}"


_FP_TITLES = {"FPn_free": "FPn (free)", "FPn_collision": "FPn (in collision rec.)",
              "FP_per_hour_collision": "FP per hour", "FP_per_hour_free": "FP per hour (free)",
              "FA_per_hour_free": "FA per hour (free)", "FA_per_hour_collision": "FA per hour (stream)"}


def _with_cf(cf: float) -> str:
    return "without a filter" if float(cf) == 0 else f"with a {_num(cf)} ms causal filter"


def _num(v: Any) -> str:
    """An integer-valued number without decimals, others with one."""
    if v is None:
        return "-"
    f = float(v)
    return str(int(f)) if f.is_integer() else f"{f:.1f}"


def _fmt_int(v: Any) -> str:
    if v is None:
        return "-"
    f = float(v)
    return str(int(f)) if f.is_integer() else f"{f:.1f}"


def _table(header: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return lines + [""]


def _index(rows: Sequence[Mapping[str, Any]]) -> dict[tuple, Mapping[str, Any]]:
    return {(r["method"], str(r["level"]), float(r["cf_ms"]), r["cf_mode"]): r for r in rows}


def _cf_title(cf: float, mode: str) -> str:
    who = "the robot's evaluation (alarms)" if mode == "causal" else "the paper's evaluation (rising edges)"
    if cf == 0:
        return f"no continuous filter, {who}"
    kind = "causal" if mode == "causal" else "after-the-fact (acausal)"
    return f"{_fmt(cf, 0 if float(cf).is_integer() else 1)} ms {kind} filter, {who}"


def _band_title(b: Mapping[str, Any]) -> str:
    lo = _num(b["lo"])
    return f">= {lo} N m (n={b['events']})" if b["hi"] is None else f"{lo}-{_num(b['hi'])} N m (n={b['events']})"


def _share(b: Mapping[str, Any]) -> str:
    if not b["events"]:
        return "-"
    return f"{100.0 * b['detected'] / b['events']:.1f} % ({b['detected']}/{b['events']})"


def _dfn(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return "-"
    return f"{_fmt_int(r['DFn'])}/{_fmt_int(r['events'])}"


def _miss(r: Mapping[str, Any] | None, key: str) -> str:
    """A delay quantile with misses counted as infinite: 'miss' where it falls on one."""
    if r is None:
        return "-"
    if r.get(key) is None:
        return "miss" if r.get("events") else "-"
    return _fmt(r[key])


def _pct(v: Any) -> str:
    return "-" if v is None else f"{100.0 * float(v):.0f} %"


def render_markdown(
    results: Mapping[str, Any],
    title: str = "Collision detection comparison",
    main_cf: Sequence[float] = (0.0, 15.0),
    notes: Sequence[str] = (),
) -> str:
    """The human-readable report of a results object.

    Sections: set-up; for each filter in ``main_cf`` the robot's evaluation per
    level (causal filter, alarms, false alarms per hour, delays with misses);
    the paper's tables (after-the-fact filter, rising edges) for filters > 0;
    the comparison laid out like the paper's comparison figure; the causal
    versus paper difference; DD distributions; delay over the oracle's; the
    operating points; the goals; what the intervals are, the significance of
    the ranking and the learned detectors' seed spread (`results_statistics`);
    the winner of each column; train and streaming step time.

    DFn, the mean DD and the false alarms per hour are written ``mean [low,
    high]`` where the rows (several seeds) or the statistics (one seed's
    events) give an interval.
    """
    validate_results(results)
    hidden = {m: v for m, v in results["methods"].items() if v.get("learned") is False}
    if hidden:  # a learned detector that learned nothing (--quick) is not a result: left out of every table
        results = _without_methods(results, set(hidden))
    rows = results["rows"]
    idx = _index(rows)
    present = [m for m in METHOD_NAMES if m in results["methods"]]
    levels = [lv for lv in LEVELS if any(str(r["level"]) == lv for r in rows)]
    top = "total" if "total" in levels else (levels[-1] if levels else "total")
    cfs = sorted({float(r["cf_ms"]) for r in rows})
    main = [float(c) for c in main_cf if float(c) in cfs] or cfs[:1]
    has_free = any(r["free_minutes"] for r in rows)
    out: list[str] = [f"# {title}", ""]
    stats = results.get("statistics")
    ivx = {(e["method"], e["level"], float(e["cf_ms"]), e["cf_mode"], e["field"]): (e["ci_low"], e["ci_high"])
           for e in (stats or {}).get("intervals", [])}

    def ci(r: Mapping[str, Any] | None, field: str, text: str) -> str:
        """``text [low, high]`` where the row, or the statistics, give ``field`` an interval."""
        if r is None:
            return text
        lo, hi = r.get(field + "_ci_low"), r.get(field + "_ci_high")
        if lo is None or hi is None:
            lo, hi = ivx.get((r["method"], str(r["level"]), float(r["cf_ms"]), r["cf_mode"], field), (None, None))
        if lo is None or hi is None:
            return text
        f = _num if field == "DFn" else _fmt
        return f"{text} [{f(lo)}, {f(hi)}]"

    cfg = results.get("config", {})
    if cfg:
        out += ["## Set-up", ""]
        for k, v in cfg.items():
            if isinstance(v, (str, int, float, bool)) or v is None:
                out.append(f"- {k}: {v}")
            elif isinstance(v, (list, tuple)) and len(v) <= 12 and all(not isinstance(x, (dict, list)) for x in v):
                out.append(f"- {k}: {', '.join(map(str, v))}")
        r0 = next((r for r in rows if str(r["level"]) == top), None)
        if r0 is not None and has_free:
            out.append(f"- {top} test set: {_fmt_int(r0['events'])} collision events, "
                       f"{_fmt(r0.get('collision_minutes'), 1)} min of collision recordings, "
                       f"{_fmt(r0['free_minutes'], 1)} min of collision-free motion")
        elif r0 is not None:
            out.append(f"- {top} evaluation stream: {_fmt_int(r0['events'])} collision events in "
                       f"{_fmt(r0.get('collision_minutes'), 1)} min")
        ev = cfg.get("evaluation") if isinstance(cfg.get("evaluation"), Mapping) else {}
        out.append(f"- the robot's evaluation (causal rows): a filtered positive raises an alarm that holds "
                   f"{_num(ev.get('reset_s', RESET_S))} s; an alarm detects an event when it starts inside the "
                   f"event's window, which opens {ev.get('window', 'at the true contact start')} and closes at the "
                   f"event's end; DD is measured from the label onset (DD <= 0: an early detection); alarms within "
                   f"{_num(ev.get('release_ms', RELEASE_MS))} ms after an event are release alarms; every other "
                   "alarm is a false alarm (FA), given per hour of motion")
        out.append("- the causal filter delays each detection by (N - 1) samples and that delay is in DD; "
                   "the paper mode removes short positive runs after the fact (acausal), hides that delay, and "
                   "counts false positives as rising edges (FPn), as the paper does")
        out.append("")
    for n in notes:
        out += [n, ""]

    # ---- per-level tables: the robot's evaluation (causal), the paper's (paper mode)
    def per_level(cf: float, mode: str) -> None:
        out.append(f"## Per level, {_cf_title(cf, mode)}")
        out.append("")
        body = []
        for lv in levels:
            get = lambda m: idx.get((m, lv, cf, mode))  # noqa: E731
            body.append([f"{_LEVEL_TITLES[lv]}", "DFn"] + [ci(get(m), "DFn", _dfn(get(m))) for m in present])
            body.append(["", "DD mean (ms)"] + [ci(get(m), "DD_mean_ms", _fmt(get(m) and get(m)["DD_mean_ms"]))
                                                for m in present])
            if mode == "causal":
                body.append(["", "DD p95, misses in (ms)"] + [_miss(get(m), "DD_p95_all_ms") for m in present])
                if has_free:
                    body.append(["", "FA per hour (free)"] + [
                        ci(get(m), "FA_per_hour_free", _fmt(get(m) and get(m).get("FA_per_hour_free")))
                        for m in present])
                body.append(["", "FA per hour (collision rec.)"] + [
                    ci(get(m), "FA_per_hour_collision", _fmt(get(m) and get(m).get("FA_per_hour_collision")))
                    for m in present])
                body.append(["", "release alarms"] + [_fmt_int(get(m) and get(m).get("release_alarms"))
                                                      for m in present])
            else:
                if has_free:
                    body.append(["", "FPn (free)"] + [_fmt_int(get(m) and get(m)["FPn_free"]) for m in present])
                body.append(["", "FPn (in collision rec.)"] + [_fmt_int(get(m) and get(m)["FPn_collision"])
                                                               for m in present])
                if not has_free:
                    body.append(["", "FP per hour"] + [_fmt(get(m) and get(m).get("FP_per_hour_collision"))
                                                       for m in present])
        out.extend(_table(["Level", "Metric"] + present, body))

    for cf in main:
        per_level(cf, "causal")
    for cf in main:
        if cf > 0 and any(k[2] == float(cf) and k[3] == "paper" for k in idx):
            per_level(cf, "paper")

    # ---- comparison-figure layout
    fcf = [c for c in main if c > 0]
    if fcf:
        c = fcf[-1]
        out.append(f"## Comparison ({_LEVEL_TITLES[top].lower()}), without and with a {_fmt(c, 0)} ms filter")
        out.append("")
        fa_col = "FA_per_hour_free" if has_free else "FA_per_hour_collision"
        fp_col = "FPn_free" if has_free else "FPn_collision"
        hdr = ["Method", "DFn w/o CF", "DFn causal", "DFn paper", "DD w/o CF", "DD causal", "DD paper",
               "FA/h w/o CF", "FA/h causal", f"{'FPn' if has_free else 'FPn (stream)'} paper"]
        body = []
        for m in present:
            a_, b_, p_ = idx.get((m, top, 0.0, "causal")), idx.get((m, top, c, "causal")), idx.get((m, top, c, "paper"))
            body.append([m, _dfn(a_), _dfn(b_), _dfn(p_), _fmt(a_ and a_["DD_mean_ms"]), _fmt(b_ and b_["DD_mean_ms"]),
                         _fmt(p_ and p_["DD_mean_ms"]), _fmt(a_ and a_.get(fa_col)), _fmt(b_ and b_.get(fa_col)),
                         _fmt_int(p_ and p_[fp_col])])
        out.extend(_table(hdr, body))

    # ---- causal versus paper
    pairs = sorted({k[2] for k in idx if k[3] == "paper" and k[2] > 0 and k[2] in main
                    and (k[0], k[1], k[2], "causal") in idx})
    if pairs:
        out.append(f"## The robot's evaluation versus the paper's ({_LEVEL_TITLES[top].lower()})")
        out.append("")
        out.append("The same filter length, evaluated as a robot reacts (causal filter, alarms, windows) and as "
                   "the paper counts (after-the-fact filter, detection at the run's start, rising edges). The "
                   "difference in DD is the filter's delay the paper's protocol does not count; the false "
                   "alarms and the paper's FPn count different things (an alarm holds for the reset time; "
                   "an alarm in an event's window or release is not false).")
        out.append("")
        body = []
        for m in present:
            for c in pairs:
                a_, p_ = idx.get((m, top, c, "causal")), idx.get((m, top, c, "paper"))
                if a_ is None or p_ is None:
                    continue
                diff = (None if a_["DD_mean_ms"] is None or p_["DD_mean_ms"] is None
                        else a_["DD_mean_ms"] - p_["DD_mean_ms"])
                body.append([m, _fmt(c, 0), _dfn(a_), _dfn(p_), _fmt(a_["DD_mean_ms"]), _fmt(p_["DD_mean_ms"]),
                             _fmt(diff), _fmt_int(a_.get("FA_collision")), _fmt_int(p_["FPn_collision"])])
        out.extend(_table(["Method", "CF (ms)", "DFn robot", "DFn paper", "DD robot", "DD paper",
                           "DD difference (ms)", "FA in coll. rec.", "FPn in coll. rec. (paper)"], body))

    # ---- DD distributions
    for cf in main:
        out.append(f"## Detection delay distribution ({_LEVEL_TITLES[top].lower()}, {_cf_title(cf, 'causal')})")
        out.append("")
        out.append("Detected within x ms: the share of all events whose first alarm came at most x ms after the "
                   "label onset (early detections included). The quantiles with misses count a missed event as "
                   "infinitely late ('miss' where the quantile falls on one); mean, p95 and max are over the "
                   "detected events.")
        out.append("")
        body = []
        for m in present:
            r = idx.get((m, top, cf, "causal"))
            if r is None:
                continue
            body.append([m, _dfn(r), _fmt_int(r.get("early"))]
                        + [_pct(r.get(f"within_{ms:g}ms")) for ms in WITHIN_MS]
                        + [_miss(r, "DD_p50_all_ms"), _miss(r, "DD_p95_all_ms"), _fmt(r["DD_mean_ms"]),
                           _fmt(r["DD_p95_ms"]), _fmt(r["DD_max_ms"])])
        out.extend(_table(["Method", "DFn", "early"] + [f"within {ms:g} ms" for ms in WITHIN_MS]
                          + ["p50, misses in", "p95, misses in", "mean (ms)", "p95 (ms)", "max (ms)"], body))

    # ---- collision strength
    bs = results.get("by_strength")
    if bs:
        meths = [m for m in present if m in bs["methods"]]
        if meths:
            bands = bs["methods"][meths[0]]
            out.append(f"## Detected share by collision strength ({_LEVEL_TITLES[bs['level']].lower()}, "
                       f"{_cf_title(bs['cf_ms'], bs['cf_mode'])})")
            out.append("")
            out.append(f"Events grouped by their {bs['signal']}; each cell is the share of the band's events "
                       "detected (detected/events).")
            out.append("")
            hdr = ["Method"] + [_band_title(b) for b in bands]
            body = [[m] + [_share(b) for b in bs["methods"][m]] for m in meths]
            out.extend(_table(hdr, body))

    # ---- oracle
    if "Oracle" in present:
        out.append(f"## Delay over the oracle's ({_LEVEL_TITLES[top].lower()}, causal)")
        out.append("")
        out.append("Ratio of mean DDs: each detector's mean DD over the oracle's (true external torque above "
                   "the joint torque noise floor).")
        out.append("")
        body = []
        for m in present:
            if m in REFERENCE_METHODS:
                continue
            vals = []
            for cf in main:
                r, o = idx.get((m, top, cf, "causal")), idx.get(("Oracle", top, cf, "causal"))
                ok = r and o and r["DD_mean_ms"] is not None and o["DD_mean_ms"]
                vals.append(_fmt(r["DD_mean_ms"] / o["DD_mean_ms"], 2) if ok else "-")
            body.append([m] + vals)
        o0 = [_fmt(idx.get(("Oracle", top, cf, "causal"), {}).get("DD_mean_ms")) for cf in main]
        out.extend(_table(["Method"] + [f"DD / oracle DD, {_cf_title(cf, 'causal')}" for cf in main],
                          body + [["(Oracle mean DD, ms)"] + o0]))

    # ---- operating points
    ops = results.get("operating_points", [])
    if ops:
        o = ops[0]
        fk = o["fp_key"]
        crit = {"FA_per_hour_free": f"at most {_fmt(o['max_fp'] * 0.75, 0)} false alarms per 45 min of free motion",
                "FA_per_hour_collision": f"at most {_fmt(o['max_fp'], 0)} false alarms per hour of motion",
                "FPn_free": f"at most {_fmt_int(o['max_fp'])} free-motion false positives (rising edges)",
                "FP_per_hour_collision": f"at most {_fmt_int(o['max_fp'])} false positives per hour of motion",
                }.get(fk, f"at most {_fmt_int(o['max_fp'])} {fk}")
        cf_max = o.get("cf_max_ms", 20.0)
        out.append("## Operating points (causal filter)")
        out.append("")
        out.append(f"The shortest causal filter (0-{_fmt(cf_max, 0)} ms) with {crit}, and the detector's DFn and "
                   "DD there (the filter's delay included). This is the fair head-to-head; an always-on "
                   "detector raises one alarm per reset time and can never reach it.")
        out.append("")
        body = []
        for op in ops:
            if not op["reached"]:
                body.append([op["method"], "not reached", "-", "-", "-", "-", "-"])
            else:
                r_op = idx.get((op["method"], op["level"], float(op["cf_ms"]), "causal"))
                body.append([op["method"], _fmt(op["cf_ms"], 0), ci(r_op, "DFn", _dfn(op)),
                             ci(r_op, "DD_mean_ms", _fmt(op["DD_mean_ms"])),
                             _miss(op, "DD_p95_all_ms") if "DD_p95_all_ms" in op else _fmt(op.get("DD_p95_ms")),
                             _pct(op.get("within_20ms")), ci(r_op, fk, _fmt(op.get(fk), 1))])
        out.extend(_table(["Method", "CF (ms)", "DFn", "DD mean (ms)", "DD p95, misses in (ms)",
                           "within 20 ms", _FP_TITLES.get(fk, fk)], body))

        # ---- goals
        if has_free:
            out.append("## Goals")
            out.append("")
            out.append(f"Goals for the best detector: DFn {GOALS['DFn']}, at most {GOALS['FPn_free']} false alarms "
                       f"per 45 min of free motion, mean DD at most {GOALS['DD_mean_ms']:g} ms including the "
                       "filter's delay (checked at each detector's operating point). Published MAD-CNN (paper, no "
                       f"filter): {PAPER_MAD_CNN['DFn']}/{PAPER_MAD_CNN['events']}, DD "
                       f"{PAPER_MAD_CNN['DD_mean_ms']:.2f} ms, {PAPER_MAD_CNN['FPn']} FP.")
            out.append("")
            body = []
            scored = []
            for op in ops:
                if op["method"] in REFERENCE_METHODS:
                    continue
                if not op["reached"]:
                    body.append([op["method"], "not reached", "-", "-", "no", "-", "-", "no"])
                    continue
                g1 = op["DFn"] == GOALS["DFn"]
                g3 = op["DD_mean_ms"] is not None and op["DD_mean_ms"] <= GOALS["DD_mean_ms"]
                body.append([op["method"], _fmt(op["cf_ms"], 0), _dfn(op), _fmt(op["DD_mean_ms"]), "yes",
                             "yes" if g1 else "no", "yes" if g3 else "no", "yes" if g1 and g3 else "no"])
                dd = op["DD_mean_ms"] if op["DD_mean_ms"] is not None else math.inf
                scored.append((-(1 + g1 + g3), op["DFn"], dd, op["method"]))
            out.extend(_table(["Method", "CF (ms)", "DFn", "DD mean (ms)", "FA goal", "DFn goal", "DD goal",
                               "all goals"], body))
            if scored:
                best = min(scored)[3]
                bop = next(op for op in ops if op["method"] == best)
                line = (f"Best detector at its operating point: **{best}** ({_dfn(bop)} failures, mean DD "
                        f"{_fmt(bop['DD_mean_ms'])} ms {_with_cf(bop['cf_ms'])}, "
                        f"{_fmt(bop.get(fk))} {_FP_TITLES.get(fk, fk)}); "
                        f"{'meets' if -min(scored)[0] == 3 else 'does not meet'} all goals.")
                mad = next((op for op in ops if op["method"] == "MAD-CNN"), None)
                if mad is not None and best != "MAD-CNN":
                    line += (" MAD-CNN: " + ("no filter up to 20 ms reaches the FA budget." if not mad["reached"] else
                             f"{_dfn(mad)} failures, mean DD {_fmt(mad['DD_mean_ms'])} ms "
                             f"{_with_cf(mad['cf_ms'])}."))
                out += [line, ""]

    # ---- intervals, significance, seed spread
    out.extend(_statistics_markdown(results, rows))

    # ---- winners
    out.append("## Winner per column")
    out.append("")
    settings = [(cf, "causal") for cf in main] + [(cf, "paper") for cf in main if cf > 0
                                                  and any(k[2] == cf and k[3] == "paper" for k in idx)]
    body = []
    names = {"DFn": "DFn", "DD_mean_ms": "DD mean (ms)", "FPn_free": "FPn (free)",
             "FPn_collision": "FPn (in collision rec.)", "FP_per_hour_collision": "FP per hour",
             "FA_per_hour_free": "FA per hour (free)", "FA_per_hour_collision": "FA per hour (collision rec.)"}
    for cf, mode in settings:
        for w in winners(rows, top, cf, mode):
            by = "-" if w["runner_up"] is None else (
                f"{_num(w['margin'])} less than {w['runner_up']} ({_num(w['runner_up_value'])})"
                + ("" if w["ratio"] is None else f", {w['ratio']:.2f}x"))
            body.append([_cf_title(cf, mode), names[w["column"]], ", ".join(w["winners"]), _num(w["value"]), by])
    if ops:
        reached = [op for op in ops if op["reached"] and op["method"] not in REFERENCE_METHODS]
        for w in _rank(reached, ("DFn", "DD_mean_ms")):
            by = "-" if w["runner_up"] is None else (
                f"{_num(w['margin'])} less than {w['runner_up']} ({_num(w['runner_up_value'])})"
                + ("" if w["ratio"] is None else f", {w['ratio']:.2f}x"))
            body.append(["operating point", names[w["column"]], ", ".join(w["winners"]), _num(w["value"]), by])
    out.extend(_table(["Setting", "Column", "Winner", "Value", "By"], body))
    if body:
        out.append("The reference rows (Oracle, Always-on, Never) are excluded: they bound the detectors. Lower is "
                   "better in every column.")
        out.append("")

    # ---- timing
    out.append("## Training time and streaming step time")
    out.append("")
    meth = results["methods"]

    def own(m: str) -> str:
        n = meth[m].get("train_events")
        return "-" if n is None else f"{meth[m]['train_detected']}/{n}"

    body = [[m, meth[m]["kind"], _fmt(meth[m].get("train_s"), 1), _fmt(meth[m].get("step_us"), 1), own(m)]
            for m in present]
    out.extend(_table(["Method", "Kind", "train (s)", "step (us)", "own training collisions detected"], body))
    if hidden:
        out.append("## Not reported: learned nothing at this scale")
        out.append("")
        out.append("These learned detectors detect fewer than half of the collisions they were trained on, so "
                   "their numbers here say nothing about them (their rows stay in results.json, marked "
                   "`learned: false`). Run without --quick for results.")
        out.append("")
        out.extend(_table(["Method", "own training collisions detected"],
                          [[m, f"{v.get('train_detected')}/{v.get('train_events')}"] for m, v in hidden.items()]))
    return "\n".join(out).rstrip() + "\n"


def _diff_cell(r: Mapping[str, Any], who: str) -> str:
    """One paired difference of the significance table: ``+3 DFn [1, 5] vs X: **significant**``."""
    other = r.get(who)
    if other is None:
        return "-"
    field = r[f"{who}_field"]
    unit, f = ("DFn", _num) if field == "DFn" else ("ms DD", _fmt)
    if r[f"{who}_diff"] is None or r[f"{who}_low"] is None:
        return f"vs {other}: {unit} not compared"
    d = float(r[f"{who}_diff"])
    verdict = "**significant**" if r[f"{who}_significant"] else "not significant"
    return (f"{'+' if d >= 0 else ''}{f(d)} {unit} [{f(r[f'{who}_low'])}, {f(r[f'{who}_high'])}] vs {other}: "
            f"{verdict}")


def _statistics_markdown(results: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The sections on the intervals, the ranking's significance and the learned detectors' seed spread."""
    st = results.get("statistics")
    n_seeds = max([int(r.get("n_seeds") or 1) for r in rows] or [1])
    with_ci = any(k.endswith("_ci_low") for r in rows for k in r)
    out = ["## Intervals", ""]
    pct = "95 %" if st is None else f"{100.0 * st['level']:g} %"
    if st is not None and st["over"] == "seeds":
        out.append(f"A number followed by [low, high] is the mean over {st['n_seeds']} seeds "
                   f"({', '.join(map(str, st['seeds']))}) and the {pct} percentile-bootstrap interval of that mean over the seeds ({st['n_boot']} "
                   "resamples). With a handful of seeds the interval is close to the range of the seed means and "
                   "optimistic; read it as how far the seeds agree.")
    elif n_seeds > 1 and with_ci:
        out.append(f"A number followed by [low, high] is the mean over {n_seeds} seeds and the {pct} "
                   "percentile-bootstrap interval of that mean over the seeds. Each seed's rows were not kept, so "
                   "there is no significance table and no seed spread.")
    elif st is not None:
        n_ev = max([e["n"] for e in st["intervals"] if e["field"] == "DFn"] or [0])
        out.append(f"One seed: DFn, the detected share and the mean DD carry the {pct} percentile-bootstrap "
                   f"interval over the seed's events (up to {n_ev} at a level, {st['n_boot']} resamples); the false "
                   "alarms have none (they belong to the motion, not to the events). Intervals across seeds need "
                   "several seeds (--seeds).")
    else:
        out.append("One seed, without its per-event outcomes: no intervals. Intervals need several seeds (--seeds), "
                   "or the evaluation grids of one seed (over its events).")
    out.append("")
    if st is None:
        return out

    sig = st["significance"]
    out += ["## Significance", ""]
    if not sig:
        out += ["No detector (the reference rows aside) reaches its operating point: nothing to rank.", ""]
    else:
        unit = "seeds" if st["over"] == "seeds" else "events"
        out.append("Each detector at its operating filter (the operating points above), ranked at each level by DFn, "
                   "ties broken by the mean DD. Each is compared with the detector ranked just above it and with "
                   f"the best: the paired difference (this detector minus the other) over the same {unit}, and its "
                   f"{pct} interval; **significant** where the interval excludes 0. Where the two DFn are equal, the "
                   "mean DD decides" + (" (over the events both detect)." if unit == "events" else "."))
        out.append("")
        body = []
        for r in sig:
            dfn = f"{_num(r['DFn'])} [{_num(r['DFn_ci_low'])}, {_num(r['DFn_ci_high'])}]"
            dd = "-" if r["DD_mean_ms"] is None else \
                f"{_fmt(r['DD_mean_ms'])} [{_fmt(r['DD_mean_ms_ci_low'])}, {_fmt(r['DD_mean_ms_ci_high'])}]"
            body.append([_LEVEL_TITLES[r["level"]], str(r["rank"]), r["method"], _fmt(r["cf_ms"], 0), dfn, dd,
                         _diff_cell(r, "previous"), _diff_cell(r, "best")])
        out.extend(_table(["Level", "Rank", "Method", "CF (ms)", "DFn", "DD mean (ms)", "vs the one above",
                           "vs the best"], body))

    if st["over"] == "seeds":
        out += ["## Seed spread of the learned detectors", ""]
        spread = st["seed_spread"]
        if not spread:
            out += ["No learned or hybrid detector in this comparison.", ""]
            return out
        fk = spread[0]["fa_key"]
        out.append(f"Each learned and hybrid detector seed by seed ({_LEVEL_TITLES[spread[0]['level']].lower()}, "
                   "causal, at its operating filter; without a filter where it has none): DFn, mean DD and "
                   f"{_FP_TITLES.get(fk, fk)} per seed (seeds {', '.join(map(str, spread[0]['seeds']))}), their "
                   "range and sample standard deviation.")
        out.append("")

        def vals(v: Sequence[Any], f: Any) -> str:
            return ", ".join(f(x) for x in v)

        body = []
        for r in spread:
            cf = _fmt(r["cf_ms"], 0) + ("" if r["at_operating_point"] else " (budget not reached)")
            body.append([r["method"], r["kind"], cf,
                         vals(r["DFn"], _num), f"{_num(r['DFn_min'])}-{_num(r['DFn_max'])}", _fmt(r["DFn_std"]),
                         vals(r["DD_mean_ms"], _fmt), vals(r["FA"], _fmt),
                         f"{_fmt(r['FA_min'])}-{_fmt(r['FA_max'])}", _fmt(r["FA_std"])])
        out.extend(_table(["Method", "Kind", "CF (ms)", "DFn per seed", "DFn min-max", "DFn sd",
                           "DD mean per seed (ms)", "FA/h per seed", "FA/h min-max", "FA/h sd"], body))
    return out


def _without_methods(results: Mapping[str, Any], drop: set[str]) -> dict[str, Any]:
    """A copy of a results object without the methods in ``drop`` (rows, operating points, strength bands)."""
    out = dict(results)
    out["methods"] = {m: v for m, v in results["methods"].items() if m not in drop}
    out["rows"] = [r for r in results["rows"] if r["method"] not in drop]
    out["operating_points"] = [o for o in results.get("operating_points", []) if o["method"] not in drop]
    if isinstance(results.get("rows_per_seed"), list):
        out["rows_per_seed"] = [dict(e, rows=[r for r in e["rows"] if r["method"] not in drop])
                                for e in results["rows_per_seed"]]
    if isinstance(results.get("statistics"), Mapping):
        out["statistics"] = dict(results["statistics"], **{
            k: [e for e in results["statistics"][k] if e["method"] not in drop]
            for k in ("intervals", "significance", "seed_spread")})
    if isinstance(results.get("by_strength"), Mapping) and "methods" in results["by_strength"]:
        bs = dict(results["by_strength"])
        bs["methods"] = {m: v for m, v in bs["methods"].items() if m not in drop}
        out["by_strength"] = bs
    return out


def write_markdown(path: str | Path, results: Mapping[str, Any], **kwargs: Any) -> Path:
    """Render `render_markdown` and write it atomically."""
    return atomic_write_text(path, render_markdown(results, **kwargs))
