"""The protocol every study builds on: levels, filters, quick settings, worlds, data, fits and their evaluation.

One home for what the comparison (`studies.compare`) and the studies built on it (robustness, safety, paper,
learning, payload, realism, the authors' recordings) share:

- the method list (`METHODS`, `ALL_METHODS`, `OPT_IN`) and the protocol's numbers (`LEVELS`, the filter sweep
  `SWEEP_MS`, `MAIN_CF`, `BUDGET_CF`, the quick settings `QUICK_SCALE`, `QUICK_TRAIN_SCALE`, `QUICK_EPOCHS`);
- the worlds: `world_file` (a shipped scenario name or a file), `world_blocks`;
- the data of a seed: `prepare_seed` (simulate or reuse, identify, with the fit cache) and `seed_data` (its
  recordings, read once per process);
- a method's detector and fit: `simulated_context`, `build_detector`, `identify_arm`, `fit_and_evaluate`
  (with `studies.fitcache.FitCache`), `method_cell` and `run_grid` (the cells of `studies.cells`),
  `learned_something` (a --quick row that learned nothing is marked);
- the command line shared by the studies: `add_evaluation_options`, `check_common_args`,
  `parse_switch_guard`, `selected_methods`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vsadyn import ArmModel, ConfigError, Recording, event_runs
from vsadyn.cli import ArgumentParser
from vsadyn.dataset import load_dataset
from vsadyn.detector import streaming_step_us
from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.fileio import atomic_write_json
from vsadyn.metrics import (
    CF_MODES,
    MAX_FA_PER_HOUR_FREE,
    PRE_ONSET_MS,
    RELEASE_MS,
    RESET_S,
    STRENGTH_EDGES,
    detection_at_budget,
    detection_by_strength,
    evaluate_detector,
    event_peaks_by_level,
    is_free,
    trace,
)
from vsadyn.metrics.detector import decide
from vsadyn.metrics.grid import evaluate_grid
from vsadyn.sim import (
    config_hash,
    generate_dataset,
    nominal_arm,
    protocol_scenarios,
    simulate,
    switch_label,
    true_arm,
)

from . import methods as registry
from .fitcache import FitCache, check_fit_cache_args, manifest_hash
from .modelcheck import model_check
from .cells import run_cells


#: every method of the comparison, in report order
METHODS = registry.default_methods("compare")


#: the methods that run only when ``--methods`` names them: the learned detectors conditioned on what the robot
#: logs (`studies.methods.CONDITIONED`), beside the plain ones
OPT_IN = registry.CONDITIONED


#: every method ``--methods`` may name, in report order (each conditioned one after the plain Hybrid)
ALL_METHODS = METHODS[:METHODS.index("Hybrid") + 1] + OPT_IN + METHODS[METHODS.index("Hybrid") + 1:]


LEVELS = (4, 3, 2)


#: --quick: every duration of the protocol times QUICK_SCALE, except the learned detectors' training collisions
#: (times QUICK_TRAIN_SCALE: about a dozen events, fewer teach MAD-CNN nothing), trained for QUICK_EPOCHS epochs
QUICK_SCALE = 0.04


QUICK_TRAIN_SCALE = 0.15


QUICK_EPOCHS = 10


#: a learned detector that detects fewer than this share of its own training collisions has learned nothing
LEARNED_MIN_TRAIN_SHARE = 0.5


#: a free-motion estimator whose held-out RMSE is at least this share of its target's spread learned nothing
ESTIMATOR_MIN_GAIN = 0.9


SWEEP_MS = tuple(float(c) for c in range(21))


MAIN_CF = (0.0, 15.0)


#: the causal filters [ms] of each detector's detection at the false-alarm budget (a ceiling, `_at_budget`)
BUDGET_CF = (0.0, 20.0)


def simulated_context(model: ArmModel | None, cfg: Mapping[str, Any], seed: int, quick: bool,
                      progress: bool = False, threads: int | None = None,
                      epochs: int | None = None, true_model: ArmModel | None = None) -> registry.Context:
    """What the methods need of the simulated arm (`studies.registry.Context`), from its config ``cfg``.

    The joint-torque noise (the oracle) and the data-sheet stiffness table the
    robot reports tau_J with (the link-side observers rescale by the identified
    table over it) come from ``cfg``; ``quick`` trains the learned detectors for
    `QUICK_EPOCHS` epochs, ``epochs`` (when given) for that many, the free-motion
    estimator included. ``threads``: the learned detectors' torch threads
    (None: their default). ``true_model``: the world's true arm (``MOB-true``;
    None: ``vsadyn.sim.true_arm(cfg)``, pass the operation world's where the test
    data come from another world).
    """
    if epochs is None and quick:
        epochs = QUICK_EPOCHS
    return registry.Context(model=model, observer_options={"reported_stiffness": cfg["actuator"]["stiffness"]},
                           noise_std=cfg["sensors"]["tau_J_noise"], seed=seed,
                           true_model=true_arm(cfg) if true_model is None else true_model,
                           epochs=epochs, estimator_epochs=registry.ESTIMATOR_EPOCHS if epochs is None else epochs,
                           estimator_options={"spacing_s": 0.005}, progress=progress, threads=threads)


def build_detector(name: str, model: ArmModel | None, cfg: Mapping[str, Any], seed: int, quick: bool,
                   progress: bool = False, threads: int | None = None, epochs: int | None = None) -> Any:
    """A fresh, unfitted detector for method ``name`` (one of `METHODS`) on the simulated arm."""
    return registry.build(name, simulated_context(model, cfg, seed, quick, progress, threads, epochs),
                          among=ALL_METHODS)


def _step_us(det: Any, rec: Recording, n: int) -> float | None:
    """Mean wall time of one streaming step [us] over ``n`` samples of ``rec``; None for a detector without a
    streaming form (a learned detector with the authors' acausal preprocessing, ``paper_faithful=True``)."""
    if getattr(det, "paper_faithful", False) or getattr(getattr(det, "detector_", None), "paper_faithful", False):
        return None  # (a guard around such a detector has no streaming form either)
    return streaming_step_us(det, rec, n)


def identify_arm(split: Callable[[str], list], cfg: Mapping[str, Any], out: Path) -> tuple[ArmModel, dict]:
    """The simulated arm identified from ``split("train_free") + split("excitation")`` (and the load
    identification ``split("excitation_payload")`` where the world's calibration plan has one) and validated on
    ``split("excitation_val")`` (`studies.methods.identify_arm`, with `world_blocks` and the plan's prior of a level
    it does not calibrate), saved as ``out/identified_model.json``."""
    return registry.identify_arm(split("train_free") + split("excitation"), nominal_arm(cfg), out,
                                validation=split("excitation_val"), true_model=true_arm(cfg),
                                noise_floor=cfg["sensors"]["tau_J_noise"], blocks=world_blocks(cfg),
                                loaded=split("excitation_payload"),
                                uncalibrated=cfg["calibration_plan"]["uncalibrated"])


def world_blocks(cfg: Mapping[str, Any]) -> tuple[str, ...]:
    """The identification blocks of a world: `studies.methods.REALISTIC_BLOCKS` where an effect is on, else none."""
    return registry.REALISTIC_BLOCKS if effects_on(cfg) else ()


def fit_and_evaluate(name: str, det: Any, train: Sequence[Recording], test: Mapping[int, Sequence[Recording]],
                     ex_i: int, quick: bool, windows: Mapping[str, float],
                     guards: Sequence[str] = (), cache: FitCache | None = None, cache_data: Sequence[str] = (),
                     cache_extra: Mapping[str, Any] | None = None, keep_detector: bool = False) -> dict[str, Any]:
    """Fit one method's detector and evaluate it on the test recordings of every level in `LEVELS`.

    ``test[level]`` are the level's recordings; ``test[4][ex_i]`` is the example
    the trace and the step time come from; ``windows`` go to the evaluation
    (`vsadyn.metrics.evaluate_detector`, the 0-20 ms sweep in both modes).
    Returns ``info`` (kind, training time, step time, and for a learned
    detector whether it learned anything), ``grid``, ``rows``, the trade-off
    ``curve`` (a detector with a decision threshold) or ``point`` (the
    reference rows, the other None), ``budget`` (the detection at the
    false-alarm budget at each filter of `BUDGET_CF`, a ceiling: its threshold
    is chosen on the test free motion, `_at_budget`; None without a threshold
    on a score) and the example's ``trace``.

    ``guards`` are guarded names of ``name`` (`studies.methods.guard_name`):
    each is evaluated on the same fit behind its `vsadyn.SwitchGuard`
    (`vsadyn.SwitchGuard.around`), so that it differs from the plain row in the
    guard only; their results, with the same entries, are under ``guarded``
    (name -> result), each ``info`` with a ``guard`` entry (`_guard_info`).

    ``cache`` (`studies.fitcache.FitCache`) reads the fitted detector where the same method was fitted on the same
    data (``cache_data``: the dataset folders ``train`` comes from; ``cache_extra``: anything else the fit reads)
    with the same code, and stores it otherwise; ``info["from_cache"]`` says which, ``train_s`` is the original
    fit's time. ``keep_detector``: the fitted detector (``det`` itself, or the cache's) under ``detector``.
    """
    from vsadyn import SwitchGuard

    spec = registry.method(name)
    example = test[4][ex_i]
    det, train_s, from_cache = (cache or FitCache(None)).fit(name, det, train, cache_data, cache_extra)
    by_level = {str(lv): test[lv] for lv in LEVELS}
    ev = evaluate_detector(det, by_level, name=name, cf_ms=SWEEP_MS, modes=CF_MODES, keep_scores=True, **windows)
    info = {"kind": spec.kind, "train_s": float(train_s), "step_us": _step_us(det, example, 300 if quick else 3000),
            "note": spec.note, "train_splits": list(spec.train), "from_cache": bool(from_cache)}
    if spec.kind in ("learned", "hybrid"):
        info.update(learned_something(det, train, example.fs, quick))
    out = {"info": info, "grid": ev.grid, "rows": ev.rows, "curve": ev.curve, "point": ev.point,
           "budget": _at_budget(ev, by_level, windows), "trace": _example_signals(det, example, ev.threshold)}
    if keep_detector:
        out["detector"] = det
    guarded = {}
    for g in guards:
        parsed = registry.parse_guarded(g)
        if parsed is None or parsed[0] != name:
            raise ConfigError(f"guards: expected guarded names of {name!r} (e.g. {registry.guard_name(name, 0.1)!r}), "
                              f"got {g!r}")
        gspec = registry.method(g)
        gdet = SwitchGuard.around(det, window_s=parsed[1], factor=parsed[2])
        gev = evaluate_detector(gdet, by_level, name=g, cf_ms=SWEEP_MS, modes=CF_MODES, keep_scores=True,
                                **windows)
        ginfo = {**info, "note": gspec.note, "step_us": _step_us(gdet, example, 300 if quick else 3000),
                 "guard": _guard_info(name, parsed[1], parsed[2], by_level, ev.grid, gev.grid,
                                      windows.get("pre_onset_ms"))}
        guarded[g] = {"info": ginfo, "grid": gev.grid, "rows": gev.rows, "curve": gev.curve, "point": gev.point,
                      "budget": _at_budget(gev, by_level, windows),
                      "trace": _example_signals(gdet, example, gev.threshold)}
    if guards:
        out["guarded"] = guarded
    return out


def _at_budget(ev: Any, by_level: Mapping[str, Sequence[Recording]],
               windows: Mapping[str, float]) -> list[dict[str, Any]] | None:
    """The detection at the false-alarm budget at each filter of `BUDGET_CF` (`vsadyn.metrics.detection_at_budget`,
    a CEILING: the threshold is chosen on the test free motion), from the scores the evaluation ``ev`` kept; None for
    a detector without a threshold on a score (the reference rows) or without collision-free test recordings."""
    if ev.scores is None or not any(is_free(r) for recs in by_level.values() for r in recs):
        return None
    pairs = {lv: list(zip(by_level[lv], ev.scores[lv])) for lv in ev.scores}
    return detection_at_budget(pairs, ev.fs, BUDGET_CF, max_fa_per_hour=MAX_FA_PER_HOUR_FREE, **windows)


def _guard_info(base: str, window_s: float, factor: float, by_level: Mapping[str, Sequence[Recording]],
                plain: Mapping[tuple, Any], guarded: Mapping[tuple, Any], pre_onset_ms: float | None) -> dict[str, Any]:
    """What a guard changes: the events its windows touch (`vsadyn.guard.guarded_events`), and how many of them
    the plain and the guarded detector miss, all levels, causal, at every filter of `SWEEP_MS` (lists in its order).

    The guard windows' share of the free motion (``free_share``) says how much of it the guard withholds.
    """
    from vsadyn.guard import guarded_events, switch_mask

    touched = np.concatenate([guarded_events(r, window_s, pre_onset_ms) for recs in by_level.values() for r in recs])
    free = [r for recs in by_level.values() for r in recs if is_free(r)]
    n_free = sum(r.n_samples for r in free)
    in_free = sum(int(switch_mask(r.t, r.stiffness_level, window_s).sum()) for r in free)
    missed_plain, missed = [], []
    for cf in SWEEP_MS:
        dp = np.concatenate([plain[(lv, cf, "causal")].detected for lv in by_level])
        dg = np.concatenate([guarded[(lv, cf, "causal")].detected for lv in by_level])
        if dp.shape != touched.shape or dg.shape != touched.shape:  # the same labels: a mismatch is a bug
            raise RuntimeError(f"guard: {touched.size} events touched or not, {dp.size} evaluated")
        missed_plain.append(int(np.sum(~dp & touched)))
        missed.append(int(np.sum(~dg & touched)))
    return {"base": base, "window_s": float(window_s), "blank": bool(math.isinf(factor)),
            "factor": None if math.isinf(factor) else float(factor), "events": int(touched.size),
            "events_in_window": int(touched.sum()), "cf_ms": list(SWEEP_MS), "missed_in_window_plain": missed_plain,
            "missed_in_window": missed, "free_share": float(in_free / n_free) if n_free else None}


def prepare_seed(seed: int, cfg: Mapping[str, Any], methods: Sequence[str], scale: float, quick: bool, out: Path,
                 data_root: Path, progress: bool = True, operation: Mapping[str, Any] | None = None,
                 train_scale: float = QUICK_TRAIN_SCALE, fit_cache: str | Path | None = None) -> dict[str, Any]:
    """Generate (or reuse) the data of one seed and identify the arm: what every method cell of that seed reads.

    The datasets are folders under ``data_root`` named by the seed, the scale
    and the worlds' content hash (`vsadyn.sim.generate_dataset` reuses an
    identical one); with ``quick`` the learned detectors' training collisions
    are a dataset of their own at ``train_scale`` (`QUICK_TRAIN_SCALE`). ``cfg`` is the
    calibration world; the test splits are simulated in ``operation`` when it
    is given and differs. Returns plain values: the folders, the identified
    model as an exact JSON-able description (`vsadyn.detector_io.to_jsonable`),
    the true arm of the world the test data come from (``true_model``, the same
    description; ``MOB-true``'s model), the identification's validation, the data
    summary and the generation time.
    """
    t_start = time.perf_counter()
    op = None if operation is None or config_hash(operation) == config_hash(cfg) else operation
    tag = config_hash(cfg) if op is None else config_hash({"calibration": cfg, "operation": op})
    ds = generate_dataset(protocol="paper", out=data_root / f"paper-seed{seed}-scale{scale:g}-{tag}",
                          seed=seed, scale=scale, config=cfg, progress=progress, operation=op)
    quick_root = None
    if quick and any("train_collision" in registry.method(m).train for m in methods):
        quick_root = str(generate_dataset(
            protocol="paper", out=data_root / f"paper-seed{seed}-scale{train_scale:g}-{config_hash(cfg)}-train",
            seed=seed, scale=train_scale, config=cfg, progress=progress, splits=["train_collision"]).root)
    t_data = time.perf_counter() - t_start
    model, ident = _identified(ds, cfg, op, out, fit_cache) if registry.needs_model(methods) else (None, None)
    return {"seed": int(seed), "dataset": str(ds.root), "quick_train": quick_root,
            "fit_cache": None if fit_cache is None else str(fit_cache),
            "model": None if model is None else to_jsonable(model, "identified model"),
            "true_model": to_jsonable(true_arm(cfg if op is None else op), "true model"), "identification": ident,
            "summary": ds.summary(), "data_s": t_data}


def _identified(ds: Any, cfg: Mapping[str, Any], op: Mapping[str, Any] | None, out: Path,
                fit_cache: str | Path | None) -> tuple[ArmModel, dict[str, Any]]:
    """`identify_arm` on a seed's dataset, with the card and `studies.modelcheck.model_check` on its operation
    data; read from ``fit_cache`` where the same data and code made it before (then saved to ``out`` all the same)."""

    def make() -> dict[str, Any]:
        model, ident = identify_arm(ds.select, cfg, out)
        # the identification card, and how far the model is from the truth on the operation data
        test = {lv: ds.select(split="test_collision", level=lv) + ds.select(split="test_free", level=lv)
                for lv in LEVELS}
        free = {lv: ds.select(split="test_free", level=lv) for lv in LEVELS}
        ident = dict(ident, card=model.info["identification"]["card"], rules=model.info["identification"]["rules"],
                     check=model_check(model, nominal_arm(cfg).stiffness_table, test, free,
                                       true=true_arm(cfg if op is None else op),
                                       reported_stiffness=cfg["actuator"]["stiffness"]))
        return {"model": model, "identification": ident}

    got, hit = FitCache(fit_cache).result("identification", {
        "data": manifest_hash(str(ds.root)), "config": config_hash(cfg),
        "operation": None if op is None else config_hash(op)}, make)
    model, ident = got["model"], dict(got["identification"], from_cache=hit) if hit else got["identification"]
    if hit:
        Path(out).mkdir(parents=True, exist_ok=True)
        model.save_json(Path(out) / "identified_model.json")
    return model, ident


def _test_entries(ds: Any, level: int) -> list[Mapping[str, Any]]:
    """The manifest entries of a level's test recordings, in the evaluation's order (collisions, then free)."""
    return ds.entries("test_collision", level) + ds.entries("test_free", level)


@functools.lru_cache(maxsize=1)
def seed_data(dataset: str, quick_train: str | None) -> dict[str, Any]:
    """A seed's recordings, read once per process: ``split(name)`` and ``test[level]`` (see `method_cell`)."""
    ds = load_dataset(dataset, verify=False)  # verified when `prepare_seed` made or reused it
    quick_ds = None if quick_train is None else load_dataset(quick_train, verify=False)
    loaded: dict[str, list[Recording]] = {}

    def split(name: str) -> list[Recording]:
        if name not in loaded:
            loaded[name] = quick_ds.select(name) if quick_ds is not None and name == "train_collision" \
                else ds.select(name)
        return loaded[name]

    test = {lv: [Recording.load(ds.root / e["file"]) for e in _test_entries(ds, lv)] for lv in LEVELS}
    # each test event's peak true external joint torque, in the evaluation's event order
    peaks = event_peaks_by_level({str(lv): test[lv] for lv in LEVELS}, "tau_ext")
    return {"split": split, "test": test, "peaks": peaks}


def relabelled(rec: Recording, switch_threshold: float) -> Recording:
    """``rec`` with its label redefined as a limit switch closing at ``switch_threshold`` [N] of the recorded
    contact force (`vsadyn.sim.switch_label`, the simulator's own law); a recording without a contact force is
    returned as it is."""
    if rec.contact_force is None:
        return rec
    return dataclasses.replace(rec, label=switch_label(rec.contact_force, switch_threshold))


def method_cell(prep: Mapping[str, Any], name: str, cfg: Mapping[str, Any], quick: bool,
                windows: Mapping[str, float], threads: int, epochs: int | None = None, *,
                train_seed: int | None = None, learned_options: Mapping[str, Any] | None = None,
                extra_train: Sequence[str] = (), label_force: float | None = None,
                guards: Sequence[str] = ()) -> dict[str, Any]:
    """One cell of the comparison: method ``name`` on the seed that ``prep`` (`prepare_seed`) describes.

    Builds the detector (learned ones with ``threads`` torch threads), fits it
    on its training splits, evaluates it at every level (`fit_and_evaluate`)
    and adds its detection by collision strength. Depends on its arguments
    only; runs in any process (`studies.cells`).

    The keyword options vary one thing of the cell (`studies.paper` uses them):
    ``train_seed`` trains with another seed than the data's (default
    ``prep["seed"]``); ``learned_options`` go to the learned detectors
    (`studies.methods.Context.learned_options`, e.g. ``lr`` or
    ``paper_faithful``); ``extra_train`` are dataset folders whose
    ``train_collision`` recordings are added to the training data (a longer
    training, `studies.learning.extra_datasets`); ``label_force`` [N] redefines
    every label, training and test, as the limit switch closing at that contact
    force (`relabelled`); ``guards`` are guarded names of ``name`` evaluated on the same fit
    (`fit_and_evaluate`; their results under ``guarded``, each with its ``strength``).
    """
    data = seed_data(prep["dataset"], prep["quick_train"])
    model = None if prep["model"] is None else from_jsonable(prep["model"])
    spec = registry.method(name)
    test = data["test"]
    peaks = data["peaks"]
    train = [r for s in spec.train for r in data["split"](s)]
    for folder in extra_train:
        train += load_dataset(folder, verify=False).select("train_collision")
    if label_force is not None:
        test = {lv: [relabelled(r, label_force) for r in recs] for lv, recs in test.items()}
        train = [relabelled(r, label_force) for r in train]
        peaks = event_peaks_by_level({str(lv): test[lv] for lv in LEVELS}, "tau_ext")
    ex_i = next(i for i, r in enumerate(test[4]) if r.n_events > 0)
    truth = None if prep.get("true_model") is None else from_jsonable(prep["true_model"])
    ctx = simulated_context(model, cfg, prep["seed"] if train_seed is None else int(train_seed), quick,
                            threads=threads, epochs=epochs, true_model=truth)
    if learned_options:
        ctx = ctx.with_(learned_options={**dict(ctx.learned_options), **dict(learned_options)})
    det = registry.build(name, ctx, among=ALL_METHODS)
    folders = [prep["dataset"]] + ([prep["quick_train"]] if prep.get("quick_train") else []) + list(extra_train)
    res = fit_and_evaluate(name, det, train, test, ex_i, quick or epochs is not None, windows, guards=guards,
                           cache=FitCache(prep.get("fit_cache")), cache_data=folders,
                           cache_extra={"splits": list(spec.train), "label_force": label_force})
    for r in [res, *res.get("guarded", {}).values()]:
        r["strength"] = _strength(r["grid"], peaks)
        r["example_index"] = ex_i
    return res


def run_grid(seeds: Sequence[int], cfg: Mapping[str, Any], methods: Sequence[str], scale: float, quick: bool,
             out: Path, data_root: Path, progress: bool = True, windows: Mapping[str, float] | None = None,
             operation: Mapping[str, Any] | None = None, backend: Mapping[str, Any] | None = None,
             epochs: int | None = None, fit_cache: str | Path | None = None) -> list[dict[str, Any]]:
    """The comparison's grid, seeds x methods: data and identification per seed here, then every
    (seed, method) cell where ``backend`` says (`studies.cells.run_cells` options; default: here, one by one).
    ``epochs``: the learned detectors' training epochs (None: the published 30, or `QUICK_EPOCHS` with ``quick``).
    ``fit_cache``: the folder of `studies.fitcache.FitCache` (None: no cache), for the identification and every cell.
    A guarded name in ``methods`` (`studies.methods.guard_name`) is evaluated in its base's cell, on the base's
    fit; the base's own rows are kept only where ``methods`` names it.

    Returns one dict per seed: ``rows``, ``methods`` (per-method info), ``evals``, ``identification``,
    ``example`` (the level-4 test recording the traces show), ``traces``, ``strength``, ``data_s``,
    ``dataset``, ``summary``, ``tradeoff`` (``curves``, ``points``), ``budget`` (method -> `_at_budget` or None).
    """
    windows = dict(windows or {})
    opts = {"backend": "local", "workers": 1, "address": None, "threads": 1, **dict(backend or {})}
    preps = [prepare_seed(s, cfg, methods, scale, quick, out, data_root, progress=progress, operation=operation,
                          fit_cache=fit_cache) for s in seeds]
    bases = _cell_bases(methods)
    cells = [(prep, base, dict(cfg), quick, windows, opts["threads"], epochs, guards)
             for prep in preps for base, guards in bases.items()]
    results = run_cells(_guarded_cell, cells, progress=progress, desc="comparison cells", **opts)
    seed_data.cache_clear()
    per_seed = []
    for k, prep in enumerate(preps):
        res = {}
        for (base, guards), r in zip(bases.items(), results[k * len(bases):(k + 1) * len(bases)]):
            res[base] = r
            res.update(r.get("guarded", {}))
        res = {m: res[m] for m in methods}
        ds = load_dataset(prep["dataset"], verify=False)
        ex_i = next(iter(res.values()))["example_index"]
        example = Recording.load(ds.root / _test_entries(ds, 4)[ex_i]["file"])
        per_seed.append({
            "rows": [row for m in methods for row in res[m]["rows"]],
            "methods": {m: res[m]["info"] for m in methods},
            "evals": {m: res[m]["grid"] for m in methods},
            "identification": prep["identification"], "example": example,
            "traces": {m: res[m]["trace"] for m in methods},
            "strength": {m: res[m]["strength"] for m in methods},
            "data_s": prep["data_s"], "dataset": prep["dataset"], "summary": prep["summary"],
            "tradeoff": {"curves": {m: res[m]["curve"] for m in methods if res[m]["curve"] is not None},
                         "points": {m: res[m]["point"] for m in methods if res[m]["curve"] is None}},
            "budget": {m: res[m].get("budget") for m in methods},
        })
    return per_seed


def _cell_bases(methods: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """The comparison's cells: each base method (in the order ``methods`` first names it) with its guarded names."""
    out: dict[str, list[str]] = {}
    for m in methods:
        g = registry.parse_guarded(m)
        out.setdefault(m if g is None else g[0], [])
        if g is not None:
            out[g[0]].append(m)
    return {b: tuple(g) for b, g in out.items()}


def _guarded_cell(prep: Mapping[str, Any], name: str, cfg: Mapping[str, Any], quick: bool,
                  windows: Mapping[str, float], threads: int, epochs: int | None,
                  guards: Sequence[str]) -> dict[str, Any]:
    """`method_cell` with its guarded names as a positional argument (`studies.cells.run_cells` passes positions)."""
    return method_cell(prep, name, cfg, quick, windows, threads, epochs, guards=guards)


def run_seed(seed: int, cfg: Mapping[str, Any], methods: Sequence[str], scale: float, quick: bool, out: Path,
             data_root: Path, progress: bool = True, windows: Mapping[str, float] | None = None,
             operation: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One seed of the comparison, its cells in this process (`run_grid` with one seed)."""
    return run_grid([seed], cfg, methods, scale, quick, out, data_root, progress=progress, windows=windows,
                    operation=operation)[0]


def quick_training_collisions(seed: int, cfg: Mapping[str, Any]) -> list[Recording]:
    """The ``train_collision`` split simulated at `QUICK_TRAIN_SCALE` (the learned detectors' --quick training)."""
    scenarios = [sc for sc in protocol_scenarios("paper", seed=seed, scale=QUICK_TRAIN_SCALE, config=cfg)
                 if sc.meta["split"] == "train_collision"]
    return list(simulate(scenarios, config=cfg))


def learned_something(det: Any, train: Sequence[Recording], fs: float, quick: bool) -> dict[str, Any]:
    """How many of its own training collisions a learned detector detects (causal, no filter).

    In a --quick run a detector below `LEARNED_MIN_TRAIN_SHARE` has learned nothing at that scale: its rows
    are kept in results.json but marked, and the report does not show them as results.
    """
    est = getattr(det, "correction_", None)
    if est is not None and getattr(est, "val_rmse_", None) is not None:
        return _estimator_learned(det, est, quick)
    coll = [r for r in train if r.n_events]
    ev = evaluate_grid({"train": [trace(r, det.predict(r), free=False) for r in coll]}, fs, (0.0,),
                       ("causal",))[("train", 0.0, "causal")]
    detected = ev.events - ev.DFn
    out: dict[str, Any] = {"train_events": int(ev.events), "train_detected": int(detected)}
    if quick and ev.events and detected < LEARNED_MIN_TRAIN_SHARE * ev.events:
        out["learned"] = False
        out["note"] = (f"learned nothing at --quick scale: detects {detected} of its {ev.events} training "
                       "collisions; not a result")
    return out


def _estimator_learned(det: Any, est: Any, quick: bool) -> dict[str, Any]:
    """A free-motion estimator (FM-Net, PI-Hybrid) learned something when its held-out RMSE is below its target's spread.

    Its target's spread is the RMS of the residual it explains on its own validation windows
    (``val_target_rms_``, or the normalisation's standard deviation where that is missing).
    """
    rmse = np.asarray(est.val_rmse_, dtype=np.float64)
    spread = np.asarray(getattr(est, "val_target_rms_", None) if getattr(est, "val_target_rms_", None) is not None
                        else est.out_std_, dtype=np.float64)
    share = float(np.max(rmse / np.maximum(spread, 1e-300)))
    out: dict[str, Any] = {"val_rmse": [float(x) for x in rmse], "val_rmse_share": share}
    if quick and share >= ESTIMATOR_MIN_GAIN:
        out["learned"] = False
        out["note"] = (f"learned nothing at --quick scale: its held-out error is {100 * share:.0f} % of the "
                       "residual it should explain; not a result")
    return out


def _strength(grid: Mapping[tuple, Any], peaks: Mapping[str, np.ndarray]) -> list[dict]:
    """Detections per band of peak external torque, all levels pooled, causal, no filter."""
    ev = [grid[(lv, 0.0, "causal")] for lv in peaks]
    detected = np.concatenate([e.detected for e in ev])
    p = np.concatenate([peaks[lv] for lv in peaks])
    if p.shape != detected.shape:  # the two event lists come from the same labels; a mismatch is a bug
        raise RuntimeError(f"strength: {p.size} event peaks for {detected.size} evaluated events")
    return detection_by_strength(detected, p, STRENGTH_EDGES)


def pool_strength(per_seed: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Sum the strength bands over seeds."""
    out: dict[str, list[dict]] = {}
    for m in methods:
        bands = [dict(b) for b in per_seed[0]["strength"][m]]
        for r in per_seed[1:]:
            for b, o in zip(bands, r["strength"][m]):
                b["events"] += o["events"]
                b["detected"] += o["detected"]
        out[m] = bands
    return {"signal": "peak |tau_ext| over the event's samples and both joints [N m] (true external joint torque)",
            "level": "total", "cf_ms": 0.0, "cf_mode": "causal", "methods": out}


def _example_signals(det: Any, rec: Recording, threshold: float | None) -> dict[str, Any]:
    """The example recording's score, raw decision (as the evaluation takes it) and threshold, for its figure."""
    score = np.asarray(det.score(rec), dtype=np.float64)
    _, traces, _ = decide(det, {"example": [rec]})
    return {"decision": np.asarray(traces["example"][0][1], dtype=bool), "score": score, "threshold": threshold}


def add_evaluation_options(p: ArgumentParser, pre_onset: bool = False) -> None:
    """The evaluation's windows on the command line (``--reset-s``, ``--release-ms``), shared by the studies.

    Parameters
    ----------
    p : ArgumentParser
        The command's parser.
    pre_onset : bool
        Also ``--pre-onset-ms`` (the window before the label onset, for streams with no contact signal).
    """
    p.add_argument("--reset-s", type=float, default=RESET_S, help="how long an alarm holds [s]")
    p.add_argument("--release-ms", type=float, default=RELEASE_MS,
                   help="alarms this long after an event's end are release alarms, not false alarms [ms]")
    if pre_onset:
        p.add_argument("--pre-onset-ms", type=float, default=PRE_ONSET_MS,
                       help="the event window opens this long before the label onset (no contact signal) [ms]")


def check_common_args(p: ArgumentParser, a: Any) -> None:
    """Refuse unknown ``--methods``, a non-positive ``--scale`` and bad evaluation windows (one line, exit 2).

    A guarded name (`studies.methods.guard_name`) is a method where the command has ``--switch-guard``.
    """
    guarded = hasattr(a, "switch_guard")  # the comparison's own parser (robustness shares this check)
    if a.methods:
        for m in a.methods:  # a detector class of your own, "module:Class": importable, with the protocol
            if registry.is_external(m) and not guarded:
                p.error(f"--methods {m}: a detector class of your own runs in python -m studies.compare only")
            if registry.is_external(m):
                try:
                    registry.external_method(m)
                except ConfigError as exc:
                    p.error(f"--methods: {exc}")
        bad = [m for m in a.methods if m not in ALL_METHODS and not (guarded and _known_guarded(m))
               and not registry.is_external(m)]
        if bad:
            p.error(f"unknown methods {bad}; expected some of {list(ALL_METHODS)}"
                    + (f" or a guarded one (e.g. {registry.guard_name('MOB-motor', 0.1)})" if guarded else ""))
    for spec in getattr(a, "switch_guard", None) or []:
        try:
            parse_switch_guard(spec)
        except ConfigError as exc:
            p.error(f"--switch-guard: {exc}")
    if a.scale is not None and not (math.isfinite(a.scale) and a.scale > 0):
        p.error(f"--scale: expected a positive factor, got {a.scale}")
    if not (a.reset_s > 0 and a.release_ms >= 0):
        p.error(f"--reset-s, --release-ms: expected a positive reset and a release tolerance >= 0, got "
                f"{a.reset_s}, {a.release_ms}")
    check_fit_cache_args(p, a)


def _known_guarded(name: str) -> bool:
    try:
        registry.method(name, among=ALL_METHODS)
    except ConfigError:
        return False
    return registry.parse_guarded(name) is not None


def parse_switch_guard(spec: Sequence[str]) -> tuple[float, float]:
    """``(window_s, factor)`` of one ``--switch-guard WINDOW_S [FACTOR]`` (factor inf: blank); `ConfigError`."""
    if not 1 <= len(spec) <= 2:
        raise ConfigError(f"expected WINDOW_S [FACTOR], got {' '.join(spec)!r}")
    try:
        vals = [float(x) for x in spec]
    except ValueError:
        raise ConfigError(f"expected numbers WINDOW_S [FACTOR], got {' '.join(spec)!r}") from None
    window_s, factor = vals[0], vals[1] if len(vals) == 2 else math.inf
    registry.guard_name("x", window_s, factor)  # the ranges: 0 < window <= 0.15 s, factor > 1
    return window_s, factor


def selected_methods(methods: Sequence[str] | None, switch_guard: Sequence[Sequence[str]] | None = None) -> list[str]:
    """The comparison's row names: ``methods`` (None: `METHODS`; the opt-in `OPT_IN` only when named) in report
    order (`ALL_METHODS`), each followed by its guarded
    names, those named in ``methods`` and one per ``--switch-guard`` spec (`parse_switch_guard`); then the
    detector classes of your own named in ``methods`` (``module:Class``, `studies.methods.external_method`)."""
    chosen = list(METHODS) if methods is None else list(dict.fromkeys(methods))
    specs = [parse_switch_guard(s) for s in switch_guard or []]
    out = []
    for m in ALL_METHODS:
        if m in chosen:
            out.append(m)
        named = [n for n in chosen if (registry.parse_guarded(n) or ("",))[0] == m]
        added = [registry.guard_name(m, w, f) for w, f in specs if m in chosen and registry.guardable(m, f)]
        out += [n for n in dict.fromkeys(named + added) if n not in out]
    return out + [n for n in chosen if registry.is_external(n)]  # classes of your own, last, in the order named


#: the shipped scenario files (``--worlds ideal realistic``)
SCENARIOS_DIR = Path(__file__).resolve().parent / "scenarios"


def world_file(name: str) -> Path:
    """The scenario file of a world: a shipped name (``studies/scenarios/<name>.json``) or a path."""
    p = Path(name)
    if p.suffix == ".json" or p.exists():
        if not p.is_file():
            raise ConfigError(f"world {name!r}: no such scenario file")
        return p
    f = SCENARIOS_DIR / f"{name}.json"
    if not f.is_file():
        have = sorted(x.stem for x in SCENARIOS_DIR.glob("*.json"))
        raise ConfigError(f"world {name!r}: expected a scenario file or one of {have}")
    return f


def effects_on(cfg: Mapping[str, Any]) -> dict[str, float]:
    """The unmodelled effects switched on in a world, with their scales."""
    return {k: float(v["scale"]) for k, v in cfg["effects"].items() if float(v["scale"]) > 0}



def _best(ops: Sequence[Mapping[str, Any]], kind_of: Mapping[str, str], kind: str) -> str | None:
    """The method of a kind with the fewest DFn, then the lowest mean DD, at its operating point."""
    sel = [o for o in ops if o["reached"] and kind_of.get(o["method"]) == kind]
    if not sel:
        return None
    sel.sort(key=lambda o: (o["DFn"], o["DD_mean_ms"] if o["DD_mean_ms"] is not None else 1e9))
    return sel[0]["method"]


def _figures(out: Path, rows: list[dict], kinds: Mapping[str, str], res0: Mapping[str, Any],
             ops: Sequence[Mapping[str, Any]], by_strength: Mapping[str, Any] | None = None,
             shown: set[str] | None = None) -> list[str]:
    from . import figures

    fig = out / "figures"
    fig.mkdir(parents=True, exist_ok=True)
    written = []
    shown = set(kinds) if shown is None else shown
    tr = res0["tradeoff"]
    curves = {m: c for m, c in tr["curves"].items() if m in shown}
    points = {m: p for m, p in tr["points"].items() if m in shown}
    if curves or points:
        written.append(figures.tradeoff(curves, fig / "tradeoff.png", points=points, fa_key="FA_per_hour_free",
                                        budget=MAX_FA_PER_HOUR_FREE,
                                        title="Detected share against false alarms (all levels)"))
    best_mb = _best(ops, kinds, "model-based")
    sweep_methods = [m for m in ("MAD-CNN", best_mb, "Hybrid") if m and any(r["method"] == m for r in rows)]
    if sweep_methods:
        written.append(figures.filter_sweep(rows, fig / "filter_sweep.png", methods=sweep_methods,
                                            title="Continuous filter sweep (all levels)"))
    for cf in MAIN_CF:
        written.append(figures.per_level_bars(rows, fig / f"per_level_cf{int(cf)}ms.png", cf_ms=cf, cf_mode="causal",
                                              title=f"DFn / DD / false alarms per level, causal filter {cf:g} ms"))
    dd = {m: g[("total", 0.0, "causal")].dd_ms for m, g in res0["evals"].items()
          if ("total", 0.0, "causal") in g and m in shown}
    if dd:
        written.append(figures.dd_distributions(dd, fig / "dd_distributions.png",
                                                title="Detection delay, all levels, no filter"))
    if by_strength and any(kinds.get(m) != "reference" for m in by_strength.get("methods", {})):
        written.append(figures.detection_by_strength(
            by_strength, fig / "detection_by_strength.png",
            title="Detected share by collision strength (all levels, no filter)"))
    ex: Recording = res0["example"]
    onset = int(event_runs(ex.label)[0][0])
    traces = {m: s for m, s in res0["traces"].items() if m in shown and s["threshold"] is not None}
    pick = [m for m in ("MOB-dyn", "KF", "MAD-CNN", "Hybrid") if m in traces]
    units = {m: "probability" if kinds.get(m) in ("learned", "hybrid") else "|r| / threshold" for m in pick}
    written.append(figures.example_trace(
        ex.t, ex.label, fig / "example_trace.png",
        torque={f"tau_J[{j}]": ex.tau_J[:, j] for j in range(ex.n_joints)}
        | ({} if ex.tau_ext is None else {f"tau_ext[{j}]": ex.tau_ext[:, j] for j in range(ex.n_joints)}),
        scores={m: traces[m]["score"] for m in pick} or None,
        thresholds={m: traces[m]["threshold"] for m in pick},
        decisions={m: traces[m]["decision"] for m in pick} or None,
        onset=onset, units=units,
        title="One level-4 collision: torque, detector scores and thresholds, label and decisions",
    ))
    return [str(p) for p in written]


def publish(out: Path, results: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
            methods: Mapping[str, Mapping[str, Any]], res0: Mapping[str, Any], wall: float,
            by_strength: Mapping[str, Any] | None = None) -> list[str]:
    """Draw a comparison's figures from its results (the methods that learned something only), write
    ``figures.json``, print ``results.md`` and where everything went; returns the figures' paths.

    ``res0`` holds one seed's ``tradeoff``, ``evals``, ``example`` and ``traces`` (`run_grid`).
    """
    shown = {m for m in methods if methods[m].get("learned") is not False}  # the figures show results only
    kinds = {m: methods[m]["kind"] for m in shown}
    if by_strength is not None:
        by_strength = dict(by_strength, methods={m: v for m, v in by_strength["methods"].items() if m in shown})
    figs = _figures(out, [r for r in rows if r["method"] in shown], kinds, res0,
                    [o for o in results["operating_points"] if o["method"] in shown], by_strength, shown)
    atomic_write_json(out / "figures.json", {"figures": figs})
    print((out / "results.md").read_text())
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {len(figs)} figures in {out / 'figures'}; "
          f"wall time {wall:.0f} s")
    return figs

__all__ = sorted(n for n in dir() if n.isupper() or n in (
    "simulated_context", "build_detector", "identify_arm", "world_blocks", "fit_and_evaluate", "prepare_seed",
    "seed_data", "relabelled", "method_cell", "run_grid", "run_seed", "quick_training_collisions",
    "learned_something", "add_evaluation_options", "check_common_args", "parse_switch_guard", "selected_methods",
    "world_file", "publish"))
