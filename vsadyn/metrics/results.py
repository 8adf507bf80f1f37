"""The results file of an evaluation: ``results.json``, its schema, its validation and its statistics.

``results.json`` (``"schema": 2``)::

    {"schema": 2,
     "config": {...},                      # what produced the numbers (free form, JSON)
     "methods": {NAME: {"kind": "model-based" | "learned" | "hybrid" | "reference" | "other",
                        "train_s": float, "step_us": float, ...}},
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
     # optional: detections per band of the events' peak external torque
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
row, ``rows_per_seed``, ``statistics``, the ``"other"`` kind) is optional or
widens a choice, so a file written before them loads unchanged.

Method names and level keys are free: any non-empty name (a user's
``"Mine"``), any level key (``"1"``, ``"real"``, ``"payload-2kg"``; ``"total"``
is the pool of the others). A method's ``kind`` is its family; a method
given without one is ``"other"``, a neutral family. In a ``"causal"`` row,
DFn and DD are the robot's evaluation (alarms against the event windows); in
a ``"paper"`` row they are the paper's (after-the-fact filter, rising edges).
A delay that is undefined (no event detected, or a quantile that falls on a
miss) is ``null``, never NaN.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..detector import KINDS as DETECTOR_KINDS
from ..errors import ConfigError, DataFileError
from ..fileio import atomic_write_json, read_json
from .alarms import CF_MODES
from .evaluation import Evaluation
from .grid import (
    ALARM_FIELDS,
    NUMERIC_FIELDS,
    OPTIONAL_ROW_FIELDS,
    ROW_FIELDS,
    TOTAL,
    default_operating_points,
    level_order,
)
from .stats import LEVEL, N_BOOT, bootstrap_columns_ci, bootstrap_events_ci, paired_difference, paired_events_difference

__all__ = [
    "SCHEMA",
    "KINDS",
    "STAT_FIELDS",
    "results_statistics",
    "jsonable",
    "build_results",
    "validate_results",
    "write_results",
    "load_results",
    "index_rows",
]

SCHEMA = 2
#: the families of methods in a results file: the detectors' (`vsadyn.detector.KINDS`) and "other", the neutral
#: family of a method given without a kind
KINDS = DETECTOR_KINDS + ("other",)

_NULLABLE = {"DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", "FP_per_hour_free",
             "FP_per_hour_collision"} | set(ALARM_FIELDS)
#: DD may be negative in a causal row (an early detection: the alarm came before the label's onset)
_SIGNED = {"DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", "DD_p50_all_ms", "DD_p95_all_ms"}
#: a numeric field's spread over seeds: the standard deviation and the interval of the mean (`mean_over_seeds`)
_SPREAD_SUFFIXES = ("_std", "_ci_low", "_ci_high")
_ROW_KEYS = set(ROW_FIELDS) | set(OPTIONAL_ROW_FIELDS) | {f + x for f in NUMERIC_FIELDS for x in _SPREAD_SUFFIXES}


def index_rows(rows: Sequence[Mapping[str, Any]]) -> dict[tuple, Mapping[str, Any]]:
    """Rows by ``(method, level, cf_ms, cf_mode)``.

    Parameters
    ----------
    rows : sequence of mapping
        Result rows.

    Returns
    -------
    dict of tuple to mapping
    """
    return {(r["method"], str(r["level"]), float(r["cf_ms"]), r["cf_mode"]): r for r in rows}


_index = index_rows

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
    (`vsadyn.metrics.stats.bootstrap_mean_ci`, the same numbers as the
    ``<field>_ci_low/high`` of `mean_over_seeds`), and differences paired by
    seed (`vsadyn.metrics.stats.paired_difference`). With one seed and its
    evaluation grids (``grids``), over that seed's events
    (`vsadyn.metrics.stats.bootstrap_events_ci`; DFn differences paired by event,
    `vsadyn.metrics.stats.paired_events_difference`; DD differences over the events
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
        The intervals' coverage, resamples and random seed (`vsadyn.metrics.stats`).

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
    present = list(dict.fromkeys([m for m in methods if any(k[0] == m for k in idx)] + [k[0] for k in idx]))
    levels = level_order(k[1] for k in idx)
    op_cf = {o["method"]: float(o["cf_ms"]) for o in operating_points if o["reached"]}
    intervals, cells = _intervals(idx, present, levels, op_cf, cf_ms, per_seed, grids, opts)
    ranked = [m for m in present if m in op_cf and methods.get(m, {}).get("kind") != "reference"
              and methods.get(m, {}).get("learned") is not False]
    significance = [r for lv in levels for r in _significance(cells, ranked, lv, op_cf, present, over, opts)]
    spread = _seed_spread(idx, present, levels, op_cf, operating_points, methods, per_seed, seeds) if multi else []
    return {"over": over, "level": float(level), "n_boot": int(n_boot), "seed": int(seed),
            "n_seeds": len(per_seed) if multi else 1, "seeds": seeds,
            "criterion": "DFn at each method's operating filter, then the mean DD",
            "intervals": intervals, "significance": significance, "seed_spread": spread}


def _intervals(idx: Mapping[tuple, Mapping[str, Any]], present: Sequence[str], levels: Sequence[str],
               op_cf: Mapping[str, float], cf_ms: Sequence[float], per_seed: Sequence[Mapping[tuple, Any]],
               grids: Mapping[str, Mapping[tuple, Evaluation]] | None, opts: Mapping[str, Any]
               ) -> tuple[list[dict[str, Any]], dict[tuple[str, str, float], dict[str, Any]]]:
    """The interval of each `STAT_FIELDS` field at each method's listed and operating filters, and per
    (method, level, filter) what the ranking needs: the values with intervals and their per-seed or
    per-event outcomes."""
    intervals: list[dict[str, Any]] = []
    cells: dict[tuple[str, str, float], dict[str, Any]] = {}
    for m in present:
        for lv in levels:
            cfs = sorted({float(c) for c in cf_ms if (m, lv, float(c), "causal") in idx}
                         | ({op_cf[m]} if m in op_cf and (m, lv, op_cf[m], "causal") in idx else set()))
            for cf in cfs:
                key = (m, lv, cf, "causal")
                cell: dict[str, Any] = {"_seeds": {}, "_detected": None, "_dd": None}
                if per_seed:
                    fields = [f for f in STAT_FIELDS if f == "detected_share" or idx[key].get(f) is not None]
                    table = np.column_stack([_seed_values(per_seed, key, f) for f in fields])
                    mean, low, high = bootstrap_columns_ci(table, **opts)
                    n = (~np.isnan(table)).sum(axis=0)
                    found = {f: (mean[j], low[j], high[j], int(n[j])) for j, f in enumerate(fields)}
                    cell["_seeds"] = {f: table[:, j] for j, f in enumerate(fields)}
                else:
                    ev = (grids or {}).get(m, {}).get((lv, cf, "causal"))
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
    return intervals, cells


def _significance(cells: Mapping[tuple[str, str, float], Mapping[str, Any]], ranked: Sequence[str], lv: str,
                  op_cf: Mapping[str, float], present: Sequence[str], over: str, opts: Mapping[str, Any]
                  ) -> list[dict[str, Any]]:
    """One level's ranking at the operating filters (DFn, then the mean DD), each method against the one
    above it and against the best."""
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
                             present.index(r["method"])))
    out_rows = []
    for i, r in enumerate(cand):
        out = {"level": lv, "rank": i + 1}
        out.update({k: v for k, v in r.items() if not k.startswith("_")})
        for who, j in (("previous", i - 1), ("best", 0)):
            d = _pair(r, cand[j], over, opts) if i > 0 else \
                {"field": None, "diff": None, "low": None, "high": None, "significant": None}
            out.update({who: cand[j]["method"] if i > 0 else None, f"{who}_field": d["field"],
                        f"{who}_diff": d["diff"], f"{who}_low": d["low"], f"{who}_high": d["high"],
                        f"{who}_significant": d["significant"]})
        out_rows.append(out)
    return out_rows


def _seed_spread(idx: Mapping[tuple, Mapping[str, Any]], present: Sequence[str], levels: Sequence[str],
                 op_cf: Mapping[str, float], operating_points: Sequence[Mapping[str, Any]],
                 methods: Mapping[str, Mapping[str, Any]], per_seed: Sequence[Mapping[tuple, Any]],
                 seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Each learned and hybrid detector seed by seed at its operating filter: DFn, mean DD, false alarms."""
    spread: list[dict[str, Any]] = []
    top = TOTAL if TOTAL in levels else (operating_points[0]["level"] if operating_points else levels[-1])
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
    return spread


# --------------------------------------------------------------------------- results.json
def jsonable(obj: Any) -> Any:
    """Numpy scalars and arrays to plain JSON types; NaN to None.

    Parameters
    ----------
    obj : object
        Nested dicts, lists, tuples, numpy scalars and arrays.

    Returns
    -------
    object
        The same structure of plain ``dict``, ``list``, ``float``, ``int``, ``str``, ``bool`` and ``None``.

    Examples
    --------
    >>> import numpy as np
    >>> from vsadyn.metrics import jsonable
    >>> jsonable({"x": np.float32(0.5), "y": np.array([1.0, np.nan])})
    {'x': 0.5, 'y': [1.0, None]}
    """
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
    methods : mapping name -> {"kind", "train_s", "step_us", ...}
        Any names; ``kind`` (one of `KINDS`) defaults to ``"other"`` and the
        times to None when omitted. A method that has rows but no entry here
        gets one with these defaults.
    rows : sequence of row mappings (`vsadyn.metrics.grid.method_rows`).
    operating_points : sequence of mappings, optional
        Default: `vsadyn.metrics.default_operating_points` of ``rows``.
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
    for name in list(methods) + [r["method"] for r in rows if r["method"] not in methods]:
        d = dict(methods.get(name, {}))
        d.setdefault("kind", "other")
        d.setdefault("train_s", None)
        d.setdefault("step_us", None)
        meth[name] = d
    if operating_points is None:
        operating_points = default_operating_points(rows)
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


def validate_results(obj: Any, allowed_methods: Sequence[str] | None = None) -> dict[str, Any]:
    """Check a results object against the schema; raise `DataFileError` naming the first problem.

    Returns ``obj`` unchanged when valid.

    Parameters
    ----------
    obj : object
        A parsed ``results.json``.
    allowed_methods : sequence of str, optional
        If given, the only method names allowed in the rows.

    Returns
    -------
    dict
        ``obj``.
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
        if not isinstance(name, str) or not name.strip():
            raise DataFileError(f"{where}: expected a non-empty method name")
        if allowed_methods is not None and name not in allowed_methods:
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
        if not _is_level(r["level"]):
            raise DataFileError(f"{where}.level: expected a non-empty level name (a string), got {r['level']!r}")
        if r["cf_mode"] not in CF_MODES:
            raise DataFileError(f"{where}.cf_mode: expected one of {list(CF_MODES)}, got {r['cf_mode']!r}")
        spread = tuple(k for k in r if k.endswith(_SPREAD_SUFFIXES))
        for f in ("cf_ms",) + NUMERIC_FIELDS + spread:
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
            if not _is_level(e.get("level")):
                raise DataFileError(f"{where}.{key}[{i}].level: expected a non-empty level name, got {e.get('level')!r}")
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
    if not _is_level(bs["level"]) or bs["cf_mode"] not in CF_MODES:
        raise DataFileError(f"{where}: expected a level name and a cf_mode among {list(CF_MODES)}")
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
    """Validate and write ``results.json`` atomically (NaN refused).

    Parameters
    ----------
    path : str or Path
        The file to write (``results.json``).
    results : mapping
        A results object (`build_results`).

    Returns
    -------
    Path
        The file written.
    """
    validate_results(results)
    return atomic_write_json(path, results)


def load_results(path: str | Path) -> dict[str, Any]:
    """Read and validate a ``results.json``; `DataFileError` if missing, not JSON or off-schema.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    dict
    """
    p = Path(path)
    obj = read_json(p, "results file")
    try:
        return validate_results(obj)
    except DataFileError as exc:
        raise DataFileError(f"{p}: {exc}") from exc


def _is_level(v: Any) -> bool:
    return isinstance(v, str) and bool(v.strip())
