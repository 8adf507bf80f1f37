"""Robustness: every detector tuned once in the calibration world, then run in operation worlds with effects.

What it shows
-------------
The main comparison (`studies.compare`) fits, tunes and tests every detector
in one world. A robot is calibrated once (identification, training,
thresholds) and then operates in a world that differs from the one it was
calibrated in: a warm gearbox, drifted offsets, a payload, and the effects
the ideal simulator leaves out (`vsadyn.sim.EFFECTS`). This study measures
what each of those effects costs each detector, one effect at a time.

1. **Calibration.** The paper's protocol is simulated in the calibration
   world (the ``"calibration"`` part of ``--scenario``; the ideal world, every
   effect off, by default). The arm is identified from its level-4 free motion
   and excitation (`studies.protocol.identify_arm`), and every method is built
   and fitted once, exactly as in the comparison (`studies.protocol.build_detector`
   on the splits of the registry, `studies.methods.REGISTRY`, ``--quick`` with the comparison's
   quick settings). Each detector's **operating filter** is chosen on the
   calibration world's own test data: the shortest causal filter of the 0-20
   ms sweep with at most 10 false alarms per 45 min of free motion
   (`vsadyn.metrics.operating_points`); where no filter reaches that, the
   longest (20 ms), marked ``reached: false``.
2. **Operation worlds.** For each effect and magnitude (0, 1 and 2 times the
   effect's default magnitude unless ``--magnitudes`` says otherwise), the
   world ``operation_world(with_effects(calibration, {effect: magnitude}))``
   (`vsadyn.sim`: the operation session of that world: warm, its clock well
   past the calibration, offsets re-zeroed at its start, level switches on), and one world
   with every effect at once (``"all"``, always at magnitude 1). A scenario's
   ``"operation"`` part replaces the calibration world as the start of every
   operation world. Each world simulates the test splits (collisions and free
   motion at levels 4, 3, 2, in the world's operation session) and its level-4
   free motion (``train_free``, in the same world) with the calibration's seed:
   the same motions and the same collisions, only the world differs. Worlds
   with the same configuration are simulated and scored once (with the
   effects off, the magnitude-0 worlds are one world).
3. **Two columns**, both at each detector's calibration operating filter, in
   the robot's evaluation (causal filter, alarms, event windows:
   `vsadyn.metrics`):

   - **tuned**: the detector as calibrated, no retuning: decision ``score >
     threshold`` (`vsadyn.Detector.decision_threshold`); the reference rows
     (Oracle, Always-on, Never) their own ``predict``. What the robot sees.
   - **retuned**: the same fitted detector (same model, same weights), its
     threshold recalibrated on the operation world's own free motion. The
     rule: the smallest factor of `RETUNE_SCALES` (0.5 to 5 in steps of 0.05)
     whose false alarms on a world's ``train_free`` recordings (level 4, at
     the same filter) are at most `vsadyn.metrics.MAX_FA_PER_HOUR_FREE` per
     hour is found in the operation world (``scale_operation``; the largest,
     marked ``retune_reached: false``, where none is) and in the calibration
     world (``scale_calibration``); the calibrated threshold is multiplied by
     their ratio. So the threshold moves as much as the free motion's
     residual level moved, and with no change of world (magnitude 0) the
     retuned rows are the tuned ones. The retuning never sees a test
     recording. The reference rows have no threshold and no retuned rows.

   The retuned column at magnitude m is the cost of the effect once the
   false-alarm rate is restored; the tuned column's change beyond that is the
   cost of the shifted false-alarm rate, which a recalibrated threshold cures.

   Per level (4, 3, 2) and in total: DFn, DD (mean, median, p95, and p50/p95
   with the misses counted as infinitely late), false alarms per hour of free
   motion, of collision recordings and of both.
4. **Identification.** For each effect at magnitude 1 (and ``"all"``), the
   identification splits (``train_free``, ``excitation``, ``excitation_val``)
   simulated in the calibration world with that effect, identified as in the
   comparison: the held-out excitation's joint-torque RMSE over the noise
   floor, per joint, sorted, so that one can say which effect dominates the
   model error (``--no-identification`` skips it).

A learned detector that learned nothing at ``--quick`` scale (it detects fewer
than half of its own training collisions) keeps its rows in ``results.json``,
marked ``learned: false`` in ``methods``, and is shown in no table or figure.

Run
---
::

    python -m studies.robustness --out runs/robustness [--quick] [--effects gear_ripple payload all ...]
        [--magnitudes 0 1 2] [--methods MOB-dyn MAD-CNN ...] [--scale F] [--seed N]
        [--scenario worlds.json] [--data DIR] [--no-identification]

A scenario file may hold ``"calibration"`` and ``"operation"`` (each a partial
configuration) beside overrides common to both (`vsadyn.sim.load_worlds`).

``results.md`` has, per column, a table of detectors against worlds (each
cell: false alarms per hour of free motion · DFn, all levels), and per effect
(at its largest magnitude; ``"all"`` at 1) the family (model-based, learned,
hybrid) whose detectors add the most false alarms per hour and the one that
loses the most detections (percentage points of the events), each the median
over the family's detectors, against the effect's magnitude-0 world (the
calibration world for ``"all"`` or where magnitude 0 was not run).

Outputs in ``--out``: ``results.json``, ``results.md``, ``identified_model.json``
(the calibration world's identified arm), ``identification/<effect>/identified_model.json``
and ``figures/robustness_heatmap.png`` (magnitude 1, tuned and retuned).

``results.json`` (``"format": "studies.robustness"``, ``"version": 1``)::

    {"config": {seed, scale, quick, effects, magnitudes, operating_filters, retune_scales, wall_s, ...},
     "methods": {NAME: {"kind", "train_s", "note", "train_splits", "threshold", "operating_filter_ms", "reached",
                        ["retune_scale_calibration", "retune_reached_calibration"],
                        ["train_events", "train_detected", "learned"]}},
     "calibration": {"rows": [...], "operating_points": [...], "identification": {...}},
     "rows": [{the fields of a `vsadyn.metrics` result row (causal, at the operating filter),
               "effect", "magnitude", "column": "tuned" | "retuned", ["threshold_scale", "retune_reached"]}],
     "retune": [{"method", "effect", "magnitude", "cf_ms", "threshold_scale", "retune_reached",
                 "FA_per_hour_free_train", "train_free_minutes"}],
     "identification": [{"effect", "magnitude", "rmse_over_noise", "rmse", "r2", "worst_over_noise"}, ...]}
"""

from __future__ import annotations

import functools
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from vsadyn import ConfigError, Recording, __version__
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.dataset import load_dataset
from vsadyn.detector_io import from_jsonable, load_detector
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.metrics import (
    MAX_FA_PER_HOUR_FREE,
    RELEASE_MS,
    RESET_S,
    jsonable,
    operating_points,
    rows_from_grid,
    trace,
)
from vsadyn.metrics.detector import decide
from vsadyn.metrics.grid import evaluate_grid
from vsadyn.sim import EFFECTS, config_hash, generate_dataset, load_worlds, operation_world, with_effects

from . import protocol
from . import methods as registry
from .cells import add_backend_options, backend_options, check_backend_args, run_cells
from .fitcache import FitCache, add_fit_cache_options, clear_if_asked, fit_cache_root, manifest_hash
from .protocol import LEVELS, METHODS, QUICK_SCALE, SWEEP_MS, build_detector, identify_arm, learned_something
from .markdown import fmt, table

__all__ = ["ALL", "DEFAULT_MAGNITUDES", "DEFAULT_SCALE", "RETUNE_SCALES", "FORMAT", "operation_base", "calibrate",
           "calibration_cell", "retune", "evaluate_world", "evaluate_method", "world_cell", "identification_table",
           "study", "degradation", "render_markdown", "run", "main", "SCENARIO_PREFIX", "AS_CALIBRATED",
           "scenario_key", "world_name"]

FORMAT = "studies.robustness"
#: the world with every effect at once (at magnitude `ALL_MAGNITUDE`)
ALL = "all"
ALL_MAGNITUDE = 1.0
#: the effect key of a named scenario's operation world (``--scenarios``): ``"scenario:<name>"``, magnitude 1
SCENARIO_PREFIX = "scenario:"
#: the name of the reference among the scenario worlds: the operation world of ``--scenario`` as it is
AS_CALIBRATED = "as calibrated"
DEFAULT_MAGNITUDES = (0.0, 1.0, 2.0)
#: --quick's methods: each family's plain detectors and the oracle (every effect still runs)
QUICK_METHODS = registry.default_methods("robustness-quick")
#: the protocol's durations times this by default (a full run well under an hour on 2 cores)
DEFAULT_SCALE = 0.25
#: the retuned column's threshold factors, smallest first
RETUNE_SCALES = tuple(round(0.5 + 0.05 * i, 2) for i in range(91))
#: the splits simulated in each operation world
OPERATION_SPLITS = ("test_collision", "test_free", "train_free")
#: the splits the identification table simulates per effect
IDENTIFICATION_SPLITS = ("train_free", "excitation", "excitation_val", "excitation_payload")
#: the false-alarm field of the tables and the figure (the operating point's and the retuning's budget)
FA_KEY = "FA_per_hour_free"
#: the heat map's colour scale ends [false alarms per hour]
HEAT_FLOOR, HEAT_CAP = 1.0, 1000.0
COLUMNS = ("tuned", "retuned")
PANEL_TITLES = {"tuned": "tuned: the calibration's thresholds",
                "retuned": "retuned: threshold re-chosen on the world's free motion"}
FAMILIES = ("model-based", "learned", "hybrid")


# --------------------------------------------------------------------------- worlds and data
def world_name(effect: str, magnitude: float) -> str:
    """A world's name in the tables and in ``config["datasets"]``: ``"<effect> x<magnitude>"``, or a named
    scenario's name (``--scenarios``)."""
    if effect.startswith(SCENARIO_PREFIX):
        return effect[len(SCENARIO_PREFIX):]
    return f"{effect} x{magnitude:g}"


def scenario_key(name: str) -> str:
    """The effect key of a named scenario's world in the rows (``"scenario:<name>"``, magnitude 1)."""
    return SCENARIO_PREFIX + name


def operation_base(operation: Mapping[str, Any]) -> dict[str, Any]:
    """The operation session every operation world starts from.

    ``operation`` is `vsadyn.sim.load_worlds`' operation world (the calibration world without a scenario's
    ``"operation"`` part); unless it is already an operation session, `vsadyn.sim.operation_world` of it.
    """
    return dict(operation) if operation["session"]["operation"] else operation_world(operation)


def _operation(base: Mapping[str, Any], effect: str, magnitude: float) -> dict[str, Any]:
    """The operation world ``base`` (`operation_base`) with one effect (or ``"all"``) at ``magnitude``."""
    return with_effects(base, {effect: float(magnitude)})


def _dataset(data_root: Path, prefix: str, seed: int, scale: float, cfg: Mapping[str, Any], progress: bool,
             **kw: Any) -> Any:
    return generate_dataset(protocol="paper", out=data_root / f"{prefix}-seed{seed}-scale{scale:g}-{config_hash(cfg)}",
                            seed=seed, scale=scale, progress=progress, **kw)


def dataset_cell(data_root: str, prefix: str, seed: int, scale: float, cfg: Mapping[str, Any],
                 operation: Mapping[str, Any] | None, splits: Sequence[str]) -> str:
    """One world's dataset (`_dataset`, its own simulation in one process): the folder. Depends on its arguments
    only (`studies.cells`), so that the worlds are simulated side by side, never changing a file."""
    kw: dict[str, Any] = {"operation": operation} if operation is not None else {}
    return str(_dataset(Path(data_root), prefix, seed, scale, cfg, False, config=cfg, splits=list(splits),
                        n_workers=1, **kw).root)


def simulate_worlds(jobs: Sequence[tuple[str, Mapping[str, Any], Mapping[str, Any] | None, Sequence[str]]],
                    data_root: Path, seed: int, scale: float, workers: int, progress: bool = True) -> list[str]:
    """The datasets of ``jobs`` (prefix, world, operation world or None, splits), simulated ``workers`` at once
    in local processes (one pool for every world, each simulated in one process; the files are the same
    whatever ``workers``): their folders, in order."""
    cells = [(str(data_root), prefix, seed, scale, dict(cfg), None if op is None else dict(op), list(splits))
             for prefix, cfg, op, splits in jobs]
    return run_cells(dataset_cell, cells, workers=max(1, int(workers)), progress=progress,
                     desc="worlds: data")


# --------------------------------------------------------------------------- calibration
def calibrate(
    cal: Mapping[str, Any],
    methods: Sequence[str],
    seed: int,
    scale: float,
    quick: bool,
    out: Path,
    data_root: Path,
    progress: bool = True,
    windows: Mapping[str, float] | None = None,
    backend: Mapping[str, Any] | None = None,
    fit_cache: str | Path | None = None,
) -> dict[str, Any]:
    """Simulate the calibration world, identify, fit every method once and find its operating filter.

    The data and the identification are made here (`studies.protocol.prepare_seed`); each method is a cell
    (`calibration_cell`, run where ``backend`` says: `studies.cells.run_cells` options), which saves its
    fitted detector under ``out/detectors``. Returns ``{"detectors", "thresholds", "cf_ms", "reached",
    "methods", "rows", "operating_points", "identification", "dataset", "files"}``: the fitted detectors
    (loaded back), their decision thresholds (None for the reference rows), operating filters, the method
    information of ``results.json``, the calibration world's rows at the operating filter, its
    identification, and each detector's saved file. ``fit_cache``: the folder of `studies.fitcache.FitCache`
    (the identification and each method's fit are read where the same data and code made them; None: none).
    """
    windows = dict(windows or {})
    opts = {"backend": "local", "workers": 1, "address": None, "threads": 1, **dict(backend or {})}
    prep = protocol.prepare_seed(seed, cal, methods, scale, quick, out, data_root, progress=progress,
                                fit_cache=fit_cache)
    cells = [(prep, name, dict(cal), quick, windows, str(out / "detectors"), opts["threads"]) for name in methods]
    done = run_cells(calibration_cell, cells, progress=progress, desc="calibration: methods", **opts)
    protocol.seed_data.cache_clear()
    res: dict[str, Any] = {"detectors": {}, "thresholds": {}, "cf_ms": {}, "reached": {}, "methods": {},
                           "rows": [], "operating_points": [], "identification": prep["identification"],
                           "dataset": prep["dataset"], "files": {}}
    for name, c in zip(methods, done):
        res["detectors"][name] = load_detector(c["path"])
        res["files"][name] = c["path"]
        res["thresholds"][name] = c["info"]["threshold"]
        res["cf_ms"][name] = c["info"]["operating_filter_ms"]
        res["reached"][name] = c["info"]["reached"]
        res["methods"][name] = c["info"]
        res["rows"] += c["rows"]
        res["operating_points"].append(c["operating_point"])
    return res


def calibration_cell(prep: Mapping[str, Any], name: str, cal: Mapping[str, Any], quick: bool,
                     windows: Mapping[str, float], folder: str, threads: int) -> dict[str, Any]:
    """One method's calibration: fit it on its splits of the calibration world (``prep``,
    `studies.protocol.prepare_seed`), find its operating filter on that world's test data and its retuning
    scale on that world's free motion, save it under ``folder``. Depends on its arguments only."""
    data = protocol.seed_data(prep["dataset"], prep["quick_train"])
    test = {str(lv): recs for lv, recs in data["test"].items()}
    model = None if prep["model"] is None else from_jsonable(prep["model"])
    fs = test["4"][0].fs
    spec = registry.method(name)
    det = build_detector(name, model, cal, prep["seed"], quick, threads=threads)
    train = [r for sp in spec.train for r in data["split"](sp)]
    folders = [prep["dataset"]] + ([prep["quick_train"]] if prep.get("quick_train") else [])
    det, train_s, from_cache = FitCache(prep.get("fit_cache")).fit(name, det, train, folders,
                                                                   {"splits": list(spec.train), "label_force": None})
    thr, decisions, _ = decide(det, test)
    grid = evaluate_grid(decisions, fs, SWEEP_MS, ("causal",), **windows)
    rows_m = rows_from_grid(name, grid)
    op = operating_points(rows_m)[0]
    cf = float(op["cf_ms"]) if op["reached"] else float(SWEEP_MS[-1])
    info: dict[str, Any] = {"kind": spec.kind, "train_s": float(train_s), "note": spec.note, "from_cache": from_cache,
                            "train_splits": list(spec.train), "threshold": thr,
                            "operating_filter_ms": cf, "reached": bool(op["reached"])}
    if thr is not None:  # the retuning rule applied to the calibration world's own free motion, for reference
        tune = retune([(r, det.score(r)) for r in data["split"]("train_free")], thr, fs, cf, **windows)
        info["retune_scale_calibration"] = tune["threshold_scale"]
        info["retune_reached_calibration"] = tune["retune_reached"]
    if spec.kind in ("learned", "hybrid"):
        info.update(learned_something(det, train, fs, quick))
    path = Path(folder) / f"{name}-seed{prep['seed']}-{config_hash(cal)}{'-quick' if quick else ''}.det"
    path.parent.mkdir(parents=True, exist_ok=True)
    det.save(path)
    return {"path": str(path), "info": info, "operating_point": op,
            "rows": [dict(r, effect=None, magnitude=None, column="tuned") for r in rows_m if r["cf_ms"] == cf]}


# --------------------------------------------------------------------------- retuning
def retune(scores: Sequence[tuple[Recording, np.ndarray]], threshold: float, fs: float, cf_ms: float,
           budget: float = MAX_FA_PER_HOUR_FREE, scales: Sequence[float] = RETUNE_SCALES,
           **windows: Any) -> dict[str, Any]:
    """The smallest threshold factor whose false alarms on collision-free recordings are within ``budget``.

    Parameters
    ----------
    scores : sequence of (recording, score per sample)
        Collision-free recordings (the operation world's ``train_free``) and the detector's scores on them.
    threshold : float
        The calibrated decision threshold on the score.
    fs, cf_ms : float
        Sampling rate [Hz]; the causal filter [ms] (the detector's operating filter).
    budget : float
        False alarms per hour of free motion allowed.
    scales : increasing sequence of float
        The factors tried.

    Returns
    -------
    dict
        ``threshold_scale`` (the largest of ``scales`` when none meets the budget), ``retune_reached``,
        ``FA_per_hour_free_train`` (at that factor) and ``train_free_minutes``.
    """
    if not scores:
        raise ValueError("retune: expected at least one collision-free recording")
    last: dict[str, Any] = {}
    for s in sorted(float(x) for x in scales):
        dec = {"free": [trace(r, sc > s * threshold, free=True) for r, sc in scores]}
        ev = evaluate_grid(dec, fs, (float(cf_ms),), ("causal",), **windows)[("free", float(cf_ms), "causal")]
        last = {"threshold_scale": s, "retune_reached": False, "FA_per_hour_free_train": ev.FA_per_hour_free,
                "train_free_minutes": ev.free_minutes}
        if ev.FA_per_hour_free is not None and ev.FA_per_hour_free <= budget:
            last["retune_reached"] = True
            return last
    return last


# --------------------------------------------------------------------------- one operation world
def evaluate_world(calib: Mapping[str, Any], ds: Any, methods: Sequence[str],
                   windows: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Score every method on one operation world's data: the tuned and the retuned rows, and the retuning.

    ``calib`` is `calibrate`'s result; ``ds`` the world's dataset (``test_collision``, ``test_free``,
    ``train_free``). Returns ``{"rows": [...], "retune": [...]}``; rows without effect and magnitude.
    """
    test, free = _world_data(ds)
    rows: list[dict] = []
    tunes: list[dict] = []
    for name in methods:
        r, t = evaluate_method(calib["detectors"][name], name, calib["thresholds"][name], calib["cf_ms"][name],
                               calib["methods"][name].get("retune_scale_calibration"), test, free, windows)
        rows += r
        tunes += t
    return {"rows": rows, "retune": tunes}


def _world_data(ds: Any) -> tuple[dict[str, list[Recording]], list[Recording]]:
    test = {str(lv): ds.select("test_collision", lv) + ds.select("test_free", lv) for lv in LEVELS}
    return test, ds.select("train_free")


def evaluate_method(det: Any, name: str, thr: float | None, cf: float, s_cal: float | None,
                    test: Mapping[str, Sequence[Recording]], free: Sequence[Recording],
                    windows: Mapping[str, float] | None = None) -> tuple[list[dict], list[dict]]:
    """One calibrated detector on one operation world: its tuned and retuned rows and its retuning."""
    windows = dict(windows or {})
    fs = test["4"][0].fs
    thr_det, tuned, scores = decide(det, test)
    if thr is None or scores is None:
        grid = evaluate_grid(tuned, fs, (cf,), ("causal",), **windows)
        return [dict(r, column="tuned") for r in rows_from_grid(name, grid)], []
    if thr != thr_det:
        tuned = {lv: [trace(r, sc > thr) for r, sc in pairs] for lv, pairs in scores.items()}
    grid = evaluate_grid(tuned, fs, (cf,), ("causal",), **windows)
    rows = [dict(r, column="tuned") for r in rows_from_grid(name, grid)]
    _, _, free_scores = decide(det, {"free": list(free)})
    tune = retune(free_scores["free"], thr, fs, cf, **windows)
    s = tune["threshold_scale"] / float(s_cal)  # the threshold moves as the free motion's rule moved
    dec = {lv: [trace(r, sc > s * thr) for r, sc in pairs] for lv, pairs in scores.items()}
    grid = evaluate_grid(dec, fs, (cf,), ("causal",), **windows)
    rows += [dict(r, column="retuned", threshold_scale=s, retune_reached=tune["retune_reached"])
             for r in rows_from_grid(name, grid)]
    return rows, [{"method": name, "cf_ms": cf, **tune, "threshold_scale": s,
                   "scale_operation": tune["threshold_scale"], "scale_calibration": float(s_cal)}]


@functools.lru_cache(maxsize=1)
def _world_recordings(dataset: str) -> tuple[dict[str, list[Recording]], list[Recording]]:
    """An operation world's test and free-motion recordings, read once per process."""
    return _world_data(load_dataset(dataset, verify=False))


def world_cell(dataset: str, name: str, path: str, thr: float | None, cf: float, s_cal: float | None,
               windows: Mapping[str, float]) -> dict[str, Any]:
    """One calibrated detector (saved at ``path``) on one operation world's dataset: `evaluate_method`."""
    test, free = _world_recordings(dataset)
    rows, tunes = evaluate_method(load_detector(path), name, thr, cf, s_cal, test, free, windows)
    return {"rows": rows, "retune": tunes}


# --------------------------------------------------------------------------- identification
def identification_table(cal: Mapping[str, Any], effects: Sequence[str], seed: int, scale: float, out: Path,
                         data_root: Path, progress: bool = True,
                         baseline: Mapping[str, Any] | None = None, folders: Sequence[str] | None = None,
                         backend: Mapping[str, Any] | None = None,
                         fit_cache: str | Path | None = None) -> list[dict[str, Any]]:
    """Each effect's (at magnitude 1) held-out joint-torque RMSE over the noise floor, worst first.

    The identification splits are simulated in the calibration world with the effect on
    (``with_effects(cal, {effect: 1})``, not the operation session; ``folders``: these datasets where they are
    made already, one per effect) and identified as the comparison does (`studies.protocol.identify_arm`,
    validated on ``excitation_val``), one cell per effect (`identification_cell`, where ``backend`` says), each
    read from ``fit_cache`` where the same data and code identified it before.
    ``baseline`` (the calibration world's validation) adds the row ``effect: None``.
    """
    effects = list(effects)
    if folders is None:
        jobs = [("identification", with_effects(cal, {e: 1.0}), None, IDENTIFICATION_SPLITS) for e in effects]
        folders = simulate_worlds(jobs, data_root, seed, scale, int(dict(backend or {}).get("workers", 1)), progress)
    opts = {"backend": "local", "workers": 1, "address": None, "threads": 1, **dict(backend or {})}
    cells = [(e, folder, dict(cal), str(out / "identification" / e), None if fit_cache is None else str(fit_cache))
             for e, folder in zip(effects, folders)]
    vals = run_cells(identification_cell, cells, progress=progress, desc="identification: effects", **opts)
    out_rows = [] if baseline is None else [_ident_row(None, 0.0, baseline)]
    out_rows += [_ident_row(e, 1.0, val) for e, val in zip(effects, vals)]
    return sorted(out_rows, key=lambda r: -r["worst_over_noise"])


def identification_cell(effect: str, folder: str, cal: Mapping[str, Any], out: str,
                        fit_cache: str | None) -> dict[str, Any]:
    """One effect's identification (`identification_table`): the validation of `studies.protocol.identify_arm`
    on the dataset ``folder``, or its cached result. Depends on its arguments only (`studies.cells`)."""
    cfg = with_effects(cal, {effect: 1.0})
    ds = load_dataset(folder, verify=False)  # verified when it was made or reused

    def make() -> dict[str, Any]:
        return identify_arm(ds.select, cfg, Path(out))[1]

    val, _ = FitCache(fit_cache).result("identification-validation", {
        "data": manifest_hash(folder), "config": config_hash(cfg)}, make)
    return val


def _ident_row(effect: str | None, magnitude: float, val: Mapping[str, Any]) -> dict[str, Any]:
    tj = val["tau_J"]
    return {"effect": effect, "magnitude": magnitude, "rmse_over_noise": list(tj["rmse_over_noise"]),
            "rmse": list(tj["rmse"]), "r2": list(tj["r2"]), "noise_floor": list(val["noise_floor"]),
            "worst_over_noise": float(max(tj["rmse_over_noise"])), "n_samples": int(val["n_samples"])}


# --------------------------------------------------------------------------- the study
def study(
    cal: Mapping[str, Any],
    operation: Mapping[str, Any],
    methods: Sequence[str],
    effects: Sequence[str],
    magnitudes: Sequence[float],
    seed: int,
    scale: float,
    quick: bool,
    out: Path,
    data_root: Path,
    identification: bool = True,
    progress: bool = True,
    windows: Mapping[str, float] | None = None,
    backend: Mapping[str, Any] | None = None,
    scenarios: Sequence[tuple[str, Mapping[str, Any]]] = (),
    fit_cache: str | Path | None = None,
) -> dict[str, Any]:
    """Calibrate, run every operation world and the identification table; the results (not yet written).

    ``scenarios``: named operation worlds ``(name, world)`` run beside the effects (e.g. the harsh scenarios
    of ``studies/scenarios``), each as it is (magnitude 1, rows under ``scenario_key(name)``); when any is
    given, the operation world of ``operation`` itself runs too, as `AS_CALIBRATED`, their reference.

    The calibration is one cell per method and the operation worlds one cell per (world, method)
    (`studies.cells`, where ``backend`` says); the datasets are simulated here first.

    ``cal`` and ``operation`` are the two worlds of `vsadyn.sim.load_worlds`; the operation worlds are
    ``with_effects(operation_base(operation), {effect: magnitude})``.
    """
    windows = dict(windows or {})
    t0 = time.perf_counter()
    calib = calibrate(cal, methods, seed, scale, quick, out, data_root, progress, windows, backend, fit_cache)
    worlds = [(e, float(m)) for e in effects if e != ALL for m in magnitudes]
    if ALL in effects:
        worlds.append((ALL, ALL_MAGNITUDE))
    base = operation_base(operation)
    named = {scenario_key(AS_CALIBRATED): base} if scenarios else {}
    for name, world in scenarios:
        if name == AS_CALIBRATED or not name:
            raise ConfigError(f"scenario name {name!r}: expected a name other than {AS_CALIBRATED!r}")
        named[scenario_key(name)] = operation_base(world)
    worlds += [(k, 1.0) for k in named]
    opts = {"backend": "local", "workers": 1, "address": None, "threads": 1, **dict(backend or {})}
    keys: dict[str, str] = {}  # config hash -> dataset (identical worlds are simulated and scored once)
    world_key: dict[tuple[str, float], str] = {}
    world_cfg: dict[str, Mapping[str, Any]] = {}
    for e, m in worlds:
        op = named[e] if e in named else _operation(base, e, m)
        key = config_hash(op)
        world_cfg.setdefault(key, op)
        world_key[(e, m)] = key
    sim_workers = max(int(opts["workers"]), int(base["sim"]["n_workers"]))
    ident_jobs = ([("identification", with_effects(cal, {e: 1.0}), None, IDENTIFICATION_SPLITS)
                   for e in effects] if identification else [])
    folders = simulate_worlds([("operation", op, op, OPERATION_SPLITS) for op in world_cfg.values()] + ident_jobs,
                              data_root, seed, scale, sim_workers, progress)
    keys = dict(zip(world_cfg, folders))
    ident_folders = folders[len(world_cfg):]
    order = list(keys)
    cells = [(keys[k], name, calib["files"][name], calib["thresholds"][name], calib["cf_ms"][name],
              calib["methods"][name].get("retune_scale_calibration"), windows) for k in order for name in methods]
    done_cells = run_cells(world_cell, cells, progress=progress, desc="operation worlds: cells", **opts)
    _world_recordings.cache_clear()
    done: dict[str, dict[str, Any]] = {}
    for i, k in enumerate(order):
        part = done_cells[i * len(methods):(i + 1) * len(methods)]
        done[k] = {"rows": [r for c in part for r in c["rows"]], "retune": [t for c in part for t in c["retune"]],
                   "dataset": keys[k]}
    datasets: dict[str, str] = {}
    rows: list[dict] = []
    tunes: list[dict] = []
    for e, m in worlds:
        ev = done[world_key[(e, m)]]
        datasets[world_name(e, m)] = ev["dataset"]
        rows += [dict(r, effect=e, magnitude=m) for r in ev["rows"]]
        tunes += [dict(t, effect=e, magnitude=m) for t in ev["retune"]]
    ident = None
    if identification:
        ident = identification_table(cal, list(effects), seed, scale, out, data_root, progress,
                                     baseline=calib["identification"], folders=ident_folders, backend=opts,
                                     fit_cache=fit_cache)
    wall = time.perf_counter() - t0
    config = {
        "protocol": "paper",
        "seed": int(seed),
        "scale": float(scale),
        "quick": bool(quick),
        "methods": list(methods),
        "effects": list(effects),
        "magnitudes": [float(m) for m in magnitudes],
        "all_magnitude": ALL_MAGNITUDE,
        "scenarios": [k[len(SCENARIO_PREFIX):] for k in named],
        "scenario_hashes": {k[len(SCENARIO_PREFIX):]: config_hash(w) for k, w in named.items()},
        "calibration_config_hash": config_hash(cal),
        "operation_config_hash": config_hash(base),
        "library_version": __version__,
        "levels": [str(lv) for lv in LEVELS],
        "cf_mode": "causal",
        "cf_ms_sweep": list(SWEEP_MS),
        "operating_filters": {n: {"cf_ms": calib["cf_ms"][n], "reached": calib["reached"][n]} for n in methods},
        "operating_point": "shortest causal filter with at most 10 false alarms per 45 min of free motion, on the "
                           "calibration world's test data; the longest filter of the sweep where none has",
        "retune_scales": list(RETUNE_SCALES),
        "retune_budget_FA_per_hour_free": MAX_FA_PER_HOUR_FREE,
        "retune_data": "the operation world's train_free recordings (level 4), at the operating filter",
        "reference_rows": "no threshold: tuned rows only (no retuned rows)",
        "evaluation": {"reset_s": windows.get("reset_s", RESET_S), "release_ms": windows.get("release_ms", RELEASE_MS),
                       "window": "at the true contact start (contact_force > 0, ground truth)"},
        "wall_s": round(wall, 1),
        "datasets": {"calibration": calib["dataset"], **datasets},
        "assumptions": "simulated DVSA arm; all arm, sensor, collision and effect numbers are assumptions "
                       "(vsadyn/sim/config.py)",
    }
    return _jsonable({
        "format": FORMAT,
        "version": 1,
        "config": config,
        "methods": calib["methods"],
        "calibration": {"rows": calib["rows"], "operating_points": calib["operating_points"],
                        "identification": calib["identification"]},
        "rows": rows,
        "retune": tunes,
        "identification": ident,
    })


_jsonable = jsonable


# --------------------------------------------------------------------------- report
def _shown(res: Mapping[str, Any]) -> list[str]:
    """The methods shown as results (not those that learned nothing at --quick scale), in report order."""
    return [m for m in res["config"]["methods"] if res["methods"][m].get("learned") is not False]


def _index(res: Mapping[str, Any], level: str = "total") -> dict[tuple, Mapping[str, Any]]:
    return {(r["method"], r["effect"], float(r["magnitude"]), r["column"]): r
            for r in res["rows"] if r["level"] == level}


def _cell(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return "-"
    return f"{fmt(r.get(FA_KEY), 0)} · {int(r['DFn'])}"


def _world_columns(res: Mapping[str, Any], with_zero: bool = False) -> list[tuple[str, float]]:
    cfg = res["config"]
    cols = [(e, float(m)) for e in cfg["effects"] if e != ALL for m in cfg["magnitudes"] if with_zero or m != 0]
    if ALL in cfg["effects"]:
        cols.append((ALL, float(cfg["all_magnitude"])))
    return cols + [(scenario_key(n), 1.0) for n in cfg.get("scenarios", [])]


def _missed(r: Mapping[str, Any]) -> float | None:
    return None if not r["events"] else 100.0 * r["DFn"] / r["events"]


def degradation(res: Mapping[str, Any], column: str = "tuned") -> list[dict[str, Any]]:
    """Per effect (its largest magnitude; ``"all"`` at its own), each family's median change over its
    reference: false alarms per hour of free motion added, and the missed share of events [percentage points].

    The reference is the effect's magnitude-0 world when it was run, else the calibration world; a named
    scenario's (``--scenarios``) is the operation world as calibrated (`AS_CALIBRATED`).
    Families: model-based, learned, hybrid (the detectors shown, the registry's kinds).
    """
    idx = _index(res)
    cal = {r["method"]: r for r in res["calibration"]["rows"] if r["level"] == "total"}
    cfg = res["config"]
    shown = _shown(res)
    out = []
    nonzero = [float(m) for m in cfg["magnitudes"] if m != 0]
    targets = [(e, max(nonzero)) for e in cfg["effects"] if e != ALL and nonzero]
    if ALL in cfg["effects"]:
        targets.append((ALL, float(cfg["all_magnitude"])))
    ref = scenario_key(AS_CALIBRATED)
    targets += [(scenario_key(n), 1.0) for n in cfg.get("scenarios", []) if n != AS_CALIBRATED]
    for e, m in targets:
        named = e.startswith(SCENARIO_PREFIX)
        has_zero = 0.0 in [float(x) for x in cfg["magnitudes"]] and e != ALL and not named
        fam: dict[str, dict[str, list[float]]] = {}
        for name in shown:
            kind = res["methods"][name]["kind"]
            if kind not in FAMILIES:
                continue
            r = idx.get((name, e, m, column))
            base = (idx.get((name, ref, 1.0, column)) if named else
                    idx.get((name, e, 0.0, column)) if has_zero else cal.get(name))
            if r is None or base is None:
                continue
            d = fam.setdefault(kind, {"fa": [], "miss": []})
            if r.get(FA_KEY) is not None and base.get(FA_KEY) is not None:
                d["fa"].append(float(r[FA_KEY]) - float(base[FA_KEY]))
            if _missed(r) is not None and _missed(base) is not None:
                d["miss"].append(_missed(r) - _missed(base))
        summary = {k: {"FA_added_per_hour": float(np.median(v["fa"])) if v["fa"] else None,
                       "missed_added_pp": float(np.median(v["miss"])) if v["miss"] else None,
                       "n": max(len(v["fa"]), len(v["miss"]))} for k, v in fam.items()}
        against = AS_CALIBRATED if named else "magnitude 0" if has_zero else "calibration world"
        out.append({"effect": e, "magnitude": m, "column": column, "against": against, "families": summary})
    return out


def _worst(summary: Mapping[str, Mapping[str, Any]], key: str) -> str | None:
    vals = [(v[key], k) for k, v in summary.items() if v[key] is not None]
    if not vals:
        return None
    best = max(vals)
    return best[1] if best[0] > 0 else None


def _degradation_part(s: Mapping[str, Mapping[str, Any]], key: str, what: str, unit: str) -> str:
    w = _worst(s, key)
    others = ", ".join(f"{k} {s[k][key]:+.1f}" for k in FAMILIES if k in s and k != w and s[k][key] is not None)
    if w is None:
        return f"{what}: no family degrades ({others})"
    return f"{what}: **{w}** {s[w][key]:+.1f} {unit} (median of {s[w]['n']})" + (f"; {others}" if others else "")


def _degradation_lines(deg: Sequence[Mapping[str, Any]]) -> list[str]:
    lines = []
    for d in deg:
        s = d["families"]
        if s:
            lines.append(f"- {world_name(d['effect'], d['magnitude'])} (against {d['against']}): "
                         + _degradation_part(s, "FA_added_per_hour", "most false alarms added", "FA/h") + "; "
                         + _degradation_part(s, "missed_added_pp", "most detections lost", "pp of the events") + ".")
    return lines + ([""] if lines else [])


def render_markdown(res: Mapping[str, Any]) -> str:
    """The study's tables: per column, detectors against worlds; the degradations; the identification."""
    cfg = res["config"]
    shown = _shown(res)
    hidden = [m for m in cfg["methods"] if m not in shown]
    idx = _index(res)
    cal = {r["method"]: r for r in res["calibration"]["rows"] if r["level"] == "total"}
    events = sorted({int(r["events"]) for r in res["rows"] if r["level"] == "total"})
    out = ["# Robustness: tuned in the calibration world, run in operation worlds", "",
           f"Paper protocol, seed {cfg['seed']}, scale {cfg['scale']:g}{', --quick' if cfg['quick'] else ''}. Every "
           "detector is fitted and its operating filter chosen once, in the calibration world; each operation world "
           "adds one effect (or all of them) at a magnitude times its default. All numbers are the robot's "
           "evaluation (causal filter, alarms) at each detector's calibration operating filter, all levels pooled.",
           "", f"A cell is **FA/h · DFn**: false alarms per hour of free motion and detection failures (of "
           f"{'/'.join(str(x) for x in events) or '-'} events). The false-alarm budget is "
           f"{MAX_FA_PER_HOUR_FREE:.1f} per hour (10 per 45 min).", ""]
    out += ["## Calibration", "",
            "Each detector's operating filter (on the calibration world's own test data) and its numbers there.", ""]
    body = []
    for m in shown:
        info = res["methods"][m]
        r = cal.get(m)
        rs = info.get("retune_scale_calibration")
        cf = f"{info['operating_filter_ms']:g}" + ("" if info["reached"] else " (not reached)")
        body.append([m, info["kind"], cf, _cell(r), fmt(r and r.get("DD_mean_ms")),
                     "-" if rs is None else f"x{rs:g}" + ("" if info["retune_reached_calibration"] else "*")])
    out += table(["Method", "Kind", "filter (ms)", "FA/h · DFn", "DD mean (ms)", "retuning rule here"], body)
    out += ["'Retuning rule here': the factor the retuning rule picks on the calibration world's own "
            "train_free recordings; a retuned threshold is the calibrated one times the operation world's factor "
            "over this one (so with no change of world, retuned = tuned).", ""]

    cols = _world_columns(res)
    titles = {"tuned": "Tuned: the calibration's thresholds, no retuning",
              "retuned": "Retuned: the threshold re-chosen on the operation world's free motion"}
    notes = {"tuned": "What the robot sees after calibration.",
             "retuned": ("Each detector's threshold times (the smallest factor, 0.5-5, that keeps its false alarms "
                         "on the operation world's train_free recordings within the budget) / (the same factor in "
                         "the calibration world); its test data are never seen. The reference rows (Oracle, "
                         "Always-on, Never) have no threshold and no retuned rows. A factor marked * never met the "
                         "budget in the operation world (the largest was used).")}
    for column in COLUMNS:
        out += [f"## {titles[column]}", "", notes[column], ""]
        meths = [m for m in shown if column == "tuned" or res["methods"][m]["threshold"] is not None]
        body = []
        for m in meths:
            cells = []
            for e, mg in cols:
                r = idx.get((m, e, mg, column))
                c = _cell(r)
                if r is not None and column == "retuned":
                    c += f" (x{r['threshold_scale']:g}{'' if r['retune_reached'] else '*'})"
                cells.append(c)
            body.append([m, _cell(cal.get(m)) if column == "tuned" else "-"] + cells)
        out += table(["Method", "calibration"] + [world_name(e, mg) for e, mg in cols], body)
        if 0.0 in [float(x) for x in cfg["magnitudes"]]:
            zero = [e for e in cfg["effects"] if e != ALL and not e.startswith(SCENARIO_PREFIX)]
            if zero:
                out += [f"Magnitude 0 (each effect off; the operation session of the calibration world), {column}:", ""]
                out += table(["Method"] + zero, [[m] + [_cell(idx.get((m, e, 0.0, column))) for e in zero]
                                                  for m in meths])
        deg = degradation(res, column)
        if any(d["families"] for d in deg):
            out += [f"Which family degrades most ({column}; the median change over the family's detectors):", ""]
            out += _degradation_lines(deg)

    ident = res.get("identification")
    if ident:
        out += ["## Identification under each effect", "",
                "The arm identified from the calibration splits simulated with one effect at magnitude 1 (not the "
                "operation session), validated on the held-out excitation: the joint-torque RMSE over the noise "
                "floor per joint, worst first. 'calibration' is the calibration world itself, no effect added.", ""]
        base = next((r for r in ident if r["effect"] is None), None)
        body = []
        for r in ident:
            ratio = "-" if base is None or not base["worst_over_noise"] else \
                f"{r['worst_over_noise'] / base['worst_over_noise']:.2f}"
            body.append([r["effect"] or "calibration"] + [f"{v:.2f}" for v in r["rmse_over_noise"]]
                        + [f"{v:.3f}" for v in r["rmse"]] + [ratio])
        nj = len(ident[0]["rmse_over_noise"])
        out += table(["Effect"] + [f"joint {j + 1} RMSE / noise" for j in range(nj)]
                      + [f"joint {j + 1} RMSE (N m)" for j in range(nj)] + ["worst / calibration"], body)
        top = next((r for r in ident if r["effect"] is not None), None)
        if top is not None:
            out += [f"The largest model error: **{top['effect']}** ({top['worst_over_noise']:.2f} times the noise "
                    "floor on its worst joint" + ("" if base is None else
                                                  f", against {base['worst_over_noise']:.2f} in the calibration "
                                                  "world") + ").",
                    ""]
    if hidden:
        out += ["## Not reported: learned nothing at this scale", "",
                "These learned detectors detect fewer than half of their own training collisions, so their numbers "
                "say nothing about them (their rows stay in results.json; `learned: false` in methods). Run without "
                "--quick for results.", ""]
        out += table(["Method", "own training collisions detected"],
                      [[m, f"{res['methods'][m].get('train_detected')}/{res['methods'][m].get('train_events')}"]
                       for m in hidden])
    out.append(f"Wall time {cfg['wall_s']:.0f} s.")
    return "\n".join(out).rstrip() + "\n"


def _figure(res: Mapping[str, Any], out: Path) -> Path:
    from .figures import robustness_heatmap

    cfg = res["config"]
    mags = [float(m) for m in cfg["magnitudes"]]
    mag = 1.0 if 1.0 in mags else (max(mags) if mags else ALL_MAGNITUDE)
    cols = [(e, mag) for e in cfg["effects"] if e != ALL and mags]
    if ALL in cfg["effects"]:
        cols.append((ALL, float(cfg["all_magnitude"])))
    shown = _shown(res)
    hidden = [m for m in cfg["methods"] if m not in shown]
    idx = _index(res)
    labels = [world_name(e, m) for e, m in cols]
    panels = {}
    for column in COLUMNS:
        panels[PANEL_TITLES[column]] = {m: {lab: idx.get((m, e, mg, column)) for lab, (e, mg) in zip(labels, cols)}
                               for m in shown}
    note = None if not hidden else f"not shown (learned nothing at --quick scale): {', '.join(hidden)}"
    return robustness_heatmap(
        panels, out / "figures" / "robustness_heatmap.png", shown, labels, fa_key=FA_KEY, cap=HEAT_CAP,
        floor=HEAT_FLOOR, budget=MAX_FA_PER_HOUR_FREE, note=note,
        title=f"Calibrated once, run with each effect at magnitude {mag:g}\n"
              "colour: false alarms per hour of free motion; text: DFn/events (all levels)")


# --------------------------------------------------------------------------- command line
def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.robustness", __doc__)
    p.add_argument("--out", default="runs/robustness", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the data and the training")
    p.add_argument("--scale", type=float, default=None,
                   help=f"shrink every duration of the protocol ({DEFAULT_SCALE}, or {QUICK_SCALE} with --quick, "
                        "if not given)")
    p.add_argument("--quick", action="store_true",
                   help=f"a first look: the comparison's quick settings (scale {QUICK_SCALE}, fewer epochs), the "
                        f"methods {' '.join(QUICK_METHODS)} unless --methods says, no identification table unless "
                        "--identification says; every effect still runs")
    p.add_argument("--effects", nargs="+", default=None,
                   help=f"effects, one operation world each per magnitude, and '{ALL}' (every effect at once, "
                        f"magnitude {ALL_MAGNITUDE:g}); every one of {' '.join(EFFECTS)} and {ALL} if not given")
    p.add_argument("--magnitudes", type=float, nargs="+", default=list(DEFAULT_MAGNITUDES),
                   help="magnitudes of each effect, times its default (0: off)")
    p.add_argument("--methods", nargs="+", default=None,
                   help=f"subset of {' '.join(METHODS)} (every one if not given; --quick: {' '.join(QUICK_METHODS)})")
    p.add_argument("--scenario", default=None,
                   help="JSON worlds file: overrides common to both worlds, and 'calibration' / 'operation' parts")
    p.add_argument("--scenarios", nargs="+", default=[],
                   help="named operation worlds run as they are beside the effects (shipped scenario names, e.g. "
                        "the harsh undeclared_payload nonrealtime_timing frequent_switches, or files), each against "
                        f"the operation world of --scenario ('{AS_CALIBRATED}')")
    p.add_argument("--data", default=None, help="where generated datasets are cached (OUT/data if not given)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--identification", dest="identification", action="store_true", default=None,
                   help="the identification table (each effect identified; on by default, off with --quick)")
    g.add_argument("--no-identification", dest="identification", action="store_false",
                   help="skip the identification table")
    protocol.add_evaluation_options(p)
    add_fit_cache_options(p)
    add_backend_options(p)
    add_progress(p)
    return p


def parse_args(argv: Sequence[str] | None = None):
    p = build_parser()
    a = p.parse_args(argv)
    protocol.check_common_args(p, a)
    check_backend_args(p, a)
    if a.effects:
        bad = [e for e in a.effects if e not in EFFECTS and e != ALL]
        if bad:
            p.error(f"unknown effects {bad}; expected some of {list(EFFECTS) + [ALL]}")
    if not all(math.isfinite(m) and m >= 0 for m in a.magnitudes):
        p.error(f"--magnitudes: expected finite numbers >= 0 (times each effect's default), got {a.magnitudes}")
    if a.seed < 0:
        p.error(f"--seed: expected a non-negative integer, got {a.seed}")
    return a


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, simulate, fit, evaluate, write ``--out``; returns the results."""
    a = parse_args(argv)
    scale = a.scale if a.scale is not None else (QUICK_SCALE if a.quick else DEFAULT_SCALE)
    chosen = a.methods if a.methods is not None else (QUICK_METHODS if a.quick else METHODS)
    methods = [m for m in METHODS if m in chosen]
    identification = (not a.quick) if a.identification is None else a.identification
    effects = list(EFFECTS) + [ALL] if a.effects is None else list(dict.fromkeys(a.effects))
    magnitudes = sorted({float(m) for m in a.magnitudes})
    cal, operation = load_worlds(None if a.scenario is None else protocol.world_file(a.scenario))  # fails here
    scenarios = [(Path(n).stem, load_worlds(protocol.world_file(n))[1]) for n in dict.fromkeys(a.scenarios)]
    out = Path(a.out)
    data_root = out / "data" if a.data is None else Path(a.data)
    clear_if_asked(a, data_root)
    res = study(cal, operation, methods, effects, magnitudes, a.seed, scale, a.quick, out, data_root,
                identification=identification, progress=a.progress,
                windows={"reset_s": a.reset_s, "release_ms": a.release_ms}, backend=backend_options(a),
                scenarios=scenarios, fit_cache=fit_cache_root(a, data_root))
    res["config"]["scenario"] = a.scenario
    atomic_write_json(out / "results.json", res)
    atomic_write_text(out / "results.md", render_markdown(res))
    fig = _figure(res, out)
    print((out / "results.md").read_text())
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {fig}; wall time {res['config']['wall_s']:.0f} s")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
