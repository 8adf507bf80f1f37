"""The comparison on real robot data: a 6-DoF collaborative arm at 100 Hz with 320 labelled collisions.

What it shows
-------------
Whether the ranking found on the simulated DVSA arm holds on a real, rigid-joint
commercial robot (the paper's own first item of future work). The stream has
no joint torque sensor: the measured torque is motor current times a motor
constant (``tau_cmd``), and the controller logs its own model torque
(``tau_dyn``). Following the data's README, everything is tuned and trained on
the first 30 % of the stream and reported on the last 70 %; an event that
straddles the boundary belongs to neither part.

Detectors
---------
- ``Res-const`` / ``Res-dyn`` (model-based, no dynamic model of this robot):
  per joint, ``tau_cmd ~ a tau_dyn + b + tau_f(q')`` with Coulomb + viscous +
  Stribeck friction (`vsadyn.TorqueMap`), identified by least squares
  (`identification.fit_torque_map`) on the collision-free stretches of the
  training part; the residual ``tau_cmd - prediction`` is compared with a
  constant envelope threshold or the CasADi-tuned dynamic threshold
  (`observers.TorqueMapResidualDetector`; features ``1, |q'|, |q''_ref|, |tau_cmd|``;
  ``q''_ref`` is the backward difference of the logged desired velocity, which
  is causal).
- ``MAD-CNN``, ``MNN``, ``1D-CNN`` (learned): trained on the whole training
  part (its 102 events and the free motion in between) with the published
  recipe; channels ``[tau_cmd, q']`` per joint; MAD-CNN's branch shared by the
  six joints; the window is 11 points at 10 ms spacing (1 sample at 100 Hz).
- ``Hybrid``: MAD-CNN with the ``Res`` residual as a third channel.
- ``Adaptive`` / ``Adaptive-state`` (model-based): the ``Res`` residual minus
  an online compensation of offset and friction drift, frozen around alarms
  (`observers.AdaptiveResidualDetector`), against a constant or a
  state-dependent threshold.
- ``FM-Net`` (learned, collision-free training data only): a causal network
  predicting ``tau_cmd`` from 8 points (80 ms) of ``q, q', q'_ref, q''_ref,
  tau_dyn``; the alarm is its prediction error. ``PI-Hybrid``: the same
  network predicting the ``Res`` residual, and the online compensation.

Where every motor current in the log is exactly zero for 0.5 s or longer the
drives are off (`vsadyn.io.drives_off`: 23.0 s of the training part, 10.7 s
of the evaluation part): those samples are left out of every tuning set and
no alarm is counted there.

Opt-in identification blocks of the map (``--blocks position``, off by
default so that every number of a plain run stays as it was): a Fourier series
in each joint's own angle up to ``--harmonics`` (`identification.fit_torque_map`;
the other blocks are laws of a series spring, which this robot does not have).
``results.md`` gives the map's RMSE per joint on the collision-free stretches of
the training part and, held out, of the evaluation part, with and without the
blocks.

The hindsight bound (`vsadyn.metrics.hindsight`, **acausal, a bound and not a
detector**): the ``Res`` residual smoothed by a centred moving average of
``--bound-smooth`` samples; its threshold per joint is the 99.99 % quantile of
its magnitude on the training part's collision-free stretches; an event's bound
is the first sample of its window where any joint exceeds it. Each detector's
DD at its operating point is set beside it: the median of ``DD - bound`` over
its detected events, the share of them within 20 ms of the bound, and the
events that never exceed it (``results.json``: ``hindsight``).

The torque map's identification card (`identification.fit_torque_map`,
`identification.card`) sits beside the RMSE table: per joint the gain, the
offset, the friction and the position columns with their values, intervals,
excitation shares, bands and status (a term that is not excited or leaves its
band falls back to its prior, with a warning); with it the map's validity
domain (the range of ``tau_dyn``, ``q'`` and ``q`` per joint in fitting) and
the share of evaluation samples outside it (``results.json``:
``torque_map_identification``).

Each detector's detection at the false-alarm budget
(`vsadyn.metrics.detection_at_budget`, at the causal filters of
`studies.protocol.BUDGET_CF`): its score thresholded at the lowest of its own
values on the evaluation stream that keeps the stream's false alarms within
``MAX_FA_PER_HOUR_STREAM`` per hour (``choose_on="all"``: the operating
point's criterion on this stream). **A ceiling, not a result**: the
threshold is chosen on the very stream it is judged on (``results.json``:
``detection_at_budget_stream``).

The evaluation is the robot's (`vsadyn.metrics`): alarms that hold 1 s, event
windows that open 50 ms before the label's onset (this robot logs no contact
signal), release alarms within 300 ms after an event, false alarms per hour of
the evaluation stream; the paper's rising-edge counts stay beside them.
Always-on and Never are reference rows. At 100 Hz a causal filter of N ms
holds ceil(N / 10) samples, so the filter sweep runs 0-100 ms; the operating
point is the shortest filter with at most 10 false alarms per hour.

Run
---
``python -m studies.real --data PATH --out DIR [--seed N] [--epochs E] [--methods ...] [--blocks position]``
where ``PATH`` is the dataset folder (or the ``.csv.gz`` file). Writes
``results.json`` (schema of `studies.compare`, level ``"real"``), ``results.md``
and figures.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from identification import fit_torque_map
from identification.card import card_markdown
from identification.torque_map import TORQUE_MAP_BLOCKS
from observers import TorqueMapResidual, with_reference_acceleration
from vsadyn import ConfigError, Recording, TorqueMap, ValidityDomain, __version__, collision_free_segments, event_runs
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.detector import streaming_step_us
from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.io import load_doosan_split
from vsadyn.metrics import (
    BOUND_QUANTILE,
    BOUND_SMOOTH,
    BOUND_WITHIN_MS,
    CEILING_NOTE,
    CF_MODES,
    MAX_FA_PER_HOUR_STREAM,
    SCALES,
    build_results,
    dd_against_bound,
    detection_at_budget,
    evaluate_detector,
    hindsight_bound,
    hindsight_threshold,
    operating_points,
    write_results,
)

from . import methods as registry
from . import report
from .cells import add_backend_options, backend_options, check_backend_args, run_cells
from .fitcache import FitCache, add_fit_cache_options, check_fit_cache_args, clear_if_asked, fit_cache_root
from .protocol import BUDGET_CF, add_evaluation_options

__all__ = ["METHODS", "RUNNABLE", "context", "build_detector", "fit_map", "run", "main"]

METHODS = registry.default_methods("real", by_family=True)
SWEEP_MS = tuple(float(c) for c in range(0, 101, 10))
MAIN_CF = (0.0, 30.0)
#: collision-free stretches for the map and the thresholds: this far from every event [s], at least this long [s]
FREE_MARGIN_S, FREE_MIN_S = 0.5, 2.0
#: the adaptive residual on this robot: offset and friction drift (no gravity columns without a dynamic model)
ADAPTIVE = {"adapt": ("offset", "coulomb", "viscous"), "threshold": "constant"}


def _free(rec: Recording, what: str) -> list[Recording]:
    free = collision_free_segments(rec, margin_s=FREE_MARGIN_S, min_s=FREE_MIN_S)
    if not free:
        raise ConfigError(f"the {what} part has no collision-free stretch")
    return free


def fit_map(train: Recording, blocks: Sequence[str] = (), harmonics: int = 2) -> TorqueMap:
    """The torque map identified on the collision-free stretches of the training part (with the opt-in
    ``blocks`` of `identification.fit_torque_map`; none: the plain map)."""
    free = _free(train, "training")
    return fit_torque_map(free, blocks=tuple(blocks) or None, harmonics=harmonics) if blocks else fit_torque_map(free)


def map_rmse(torque_map: TorqueMap, train: Recording, evalr: Recording) -> dict[str, list[float]]:
    """The map's RMSE per joint [units of tau_cmd] on the collision-free stretches of the training part (where it
    was fitted) and of the evaluation part (held out)."""
    res = TorqueMapResidual(torque_map)
    out = {}
    for key, rec, what in (("train", train, "training"), ("held_out", evalr, "evaluation")):
        r = np.concatenate([res.residual(f) for f in _free(rec, what)])
        out[key] = np.sqrt(np.mean(r**2, axis=0)).tolist()
    return out


def hindsight(torque_map: TorqueMap, train: Recording, evalr: Recording, pre_onset_ms: float,
              smooth: int = BOUND_SMOOTH, quantile: float = BOUND_QUANTILE) -> dict[str, Any]:
    """The hindsight bound of every evaluation event on the ``Res`` residual of ``torque_map`` (acausal; see
    `vsadyn.metrics.hindsight`): the threshold from the training part's collision-free stretches, the bounds
    [ms from the label onset, None: never exceeded]."""
    res = TorqueMapResidual(torque_map)
    thr = hindsight_threshold([res.residual(f) for f in _free(train, "training")], smooth, quantile)
    r = res.residual(evalr)
    valid = np.ones(evalr.n_samples, bool) if evalr.valid is None else np.asarray(evalr.valid, dtype=bool)
    r = np.where(valid[:, None] & np.isfinite(r), r, 0.0)  # left-out samples (drives off) count as zero residual
    bound = hindsight_bound(r, evalr.label, evalr.fs, thr, smooth, pre_onset_ms=pre_onset_ms, valid=valid)
    return {"acausal": True, "residual": "Res (tau_cmd minus the torque map's prediction), per joint",
            "smoothing": f"centred moving average of {smooth} samples ({smooth * 1000.0 / evalr.fs:g} ms)",
            "smooth_samples": int(smooth), "quantile": float(quantile), "threshold": thr.tolist(),
            "free_motion": "collision-free stretches of the training part", "within_ms": BOUND_WITHIN_MS,
            "bound_ms": [None if not np.isfinite(b) else float(b) for b in bound],
            "events": int(bound.size), "no_bound": int(np.count_nonzero(~np.isfinite(bound))),
            "bound_median_ms": float(np.nanmedian(bound)) if np.isfinite(bound).any() else None}


#: the learned estimator of FM-Net and PI-Hybrid on this robot: it reads the controller's model torque too
ESTIMATOR = {"spacing_s": 0.01, "torque_signal": "tau_m", "channels": ("q", "dq", "dq_ref", "ddq_ref", "tau_dyn")}
#: every method that can run on this stream: `METHODS` and the ablations (no dynamic model, no ground truth: never
#: a method that reads a simulation's truth, `studies.methods.needs_truth`, such as the Oracle or MOB-true)
RUNNABLE = tuple(m for m in METHODS + tuple(n for n in registry.LEARNED_ARCHITECTURES if n not in METHODS)
                 if m not in registry.needs_truth([m]))


def context(torque_map: TorqueMap | None, seed: int, epochs: int | None) -> registry.Context:
    """What the methods need of the six-joint 100 Hz stream (`studies.methods.Context`): its torque map,
    the motor-current channels with an 11-point window at 10 ms spacing, the estimator's inputs."""
    return registry.Context(
        torque_map=torque_map, seed=seed, epochs=epochs,
        estimator_epochs=registry.ESTIMATOR_EPOCHS if epochs is None else epochs,
        learned_options={"channels": ("tau_m", "dq"), "spacing_s": 0.01}, estimator_options=ESTIMATOR,
        adapt=ADAPTIVE["adapt"], adaptive_threshold=ADAPTIVE["threshold"],
        residual_options={"free_margin_s": FREE_MARGIN_S, "free_min_s": FREE_MIN_S})


def build_detector(name: str, seed: int, epochs: int | None, torque_map: TorqueMap | None) -> Any:
    """A fresh detector for ``name`` (one of `RUNNABLE`) configured for the six-joint 100 Hz stream."""
    return registry.build(name, context(torque_map, seed, epochs), among=RUNNABLE)


def _needs_map(names: Sequence[str]) -> bool:
    """Whether any of ``names`` reads the torque map (the residual, adaptive and hybrid detectors)."""
    return any(registry.method(m).kind in ("model-based", "hybrid") for m in names)


def _step_us(det: Any, rec: Recording, n: int = 2000) -> float | None:
    try:
        return streaming_step_us(det, rec, n)
    except ConfigError:  # a detector without a streaming form (e.g. look-ahead preprocessing)
        return None


@functools.lru_cache(maxsize=1)
def _split(data: str, cache: str | None) -> tuple[Any, Recording, Recording]:
    """The stream's split and its training and evaluation parts with the reference acceleration, read once per
    process."""
    split = load_doosan_split(data, cache_dir=cache)
    train = with_reference_acceleration(split.train)
    evalr = with_reference_acceleration(split.eval)
    evalr.meta = dict(evalr.meta, split="eval")
    return split, train, evalr


def method_cell(data: str, cache: str | None, name: str, seed: int, epochs: int | None, torque_map: Any,
                windows: Mapping[str, float], threads: int, fit_cache: str | None = None) -> dict[str, Any]:
    """One method on the real stream: fit on the training part (or read its fit from ``fit_cache``,
    `studies.fitcache.FitCache`, keyed by the training part's contents), score and evaluate the evaluation part.
    Depends on its arguments only (`studies.cells`)."""
    _, train, evalr = _split(data, cache)
    tmap = None if torque_map is None else from_jsonable(torque_map)
    det = build_detector(name, seed, epochs, tmap)
    det, train_s, from_cache = FitCache(fit_cache).fit(name, det, [train], [[train]])
    # no contact signal on a real robot: each window opens pre_onset_ms before the label's onset; no alarm
    # where the drives are off (Recording.valid, vsadyn.io.drives_off)
    ev = evaluate_detector(det, {"real": [evalr]}, name=name, cf_ms=SWEEP_MS, modes=CF_MODES, keep_scores=True,
                           **windows)
    budget = at_budget(evalr, ev.scores["real"][0], windows) if ev.scores is not None else None
    score = det.score(evalr) if ev.scores is None else ev.scores["real"][0]
    score = np.where(np.isneginf(score), 0.0, score)  # the samples left out (drives off) drawn at 0
    return {"score": score, "grid": ev.grid, "rows": ev.rows, "threshold": ev.threshold, "point": ev.point,
            "curve": ev.curve, "budget": budget,
            "info": {"kind": registry.method(name).kind, "train_s": float(train_s), "from_cache": bool(from_cache),
                     "step_us": _step_us(det, evalr)}}


def at_budget(evalr: Recording, score: np.ndarray, windows: Mapping[str, float]) -> list[dict[str, Any]]:
    """A score's detection at the stream's false-alarm budget at each filter of `studies.protocol.BUDGET_CF`
    (`vsadyn.metrics.detection_at_budget`, ``choose_on="all"``: at most ``MAX_FA_PER_HOUR_STREAM`` false alarms
    per hour of the evaluation stream, the operating point's criterion). A CEILING: the threshold is chosen on the
    stream it is judged on. ``score``: shape (N,), ``-inf`` where left out (drives off)."""
    return detection_at_budget({"real": [(evalr, score)]}, evalr.fs, BUDGET_CF, max_fa_per_hour=MAX_FA_PER_HOUR_STREAM,
                               choose_on="all", **windows)


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.real", __doc__)
    p.add_argument("--data", required=True, help="folder holding test_stream.csv.gz (or the file itself)")
    p.add_argument("--out", default="runs/real", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default: the published 30)")
    p.add_argument("--methods", nargs="+", default=None, help=f"subset of {' '.join(METHODS)} (ablations allowed too)")
    p.add_argument("--cache", default=None, help="folder for a binary cache of the parsed CSV (outside the repository)")
    p.add_argument("--blocks", nargs="+", default=[], choices=TORQUE_MAP_BLOCKS,
                   help="opt-in identification blocks of the torque map (default: none, the plain map)")
    p.add_argument("--harmonics", type=int, default=2, help="highest harmonic of the position block")
    p.add_argument("--bound-smooth", type=int, default=BOUND_SMOOTH,
                   help="samples of the hindsight bound's centred (acausal) moving average, odd")
    add_evaluation_options(p, pre_onset=True)
    add_backend_options(p)
    add_fit_cache_options(p, default="OUT/fitted")
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, fit, evaluate, write ``--out``; returns the results object."""
    p = build_parser()
    a = p.parse_args(argv)
    if a.methods:
        # the observers need a dynamic model of the robot, which this stream does not come with
        bad = [m for m in a.methods if m not in RUNNABLE]
        if bad:
            p.error(f"methods {bad} cannot run on the real stream; choose from {list(RUNNABLE)}")
    if a.epochs is not None and a.epochs < 1:
        p.error(f"--epochs: expected a positive integer, got {a.epochs}")
    if not (a.reset_s > 0 and a.release_ms >= 0 and a.pre_onset_ms >= 0):
        p.error("--reset-s, --release-ms, --pre-onset-ms: expected a positive reset and tolerances >= 0")
    if a.harmonics < 0:
        p.error(f"--harmonics: expected an integer >= 0, got {a.harmonics}")
    if a.bound_smooth < 1 or a.bound_smooth % 2 != 1:
        p.error(f"--bound-smooth: expected an odd number of samples >= 1, got {a.bound_smooth}")
    windows = {"reset_s": a.reset_s, "release_ms": a.release_ms, "pre_onset_ms": a.pre_onset_ms}
    check_backend_args(p, a)
    check_fit_cache_args(p, a)
    clear_if_asked(a, a.out)
    fit_cache = fit_cache_root(a, a.out)
    t_start = time.perf_counter()
    split, train, evalr = _split(a.data, a.cache)  # a missing or damaged file fails before anything is written
    methods = list(a.methods or METHODS)
    # the residual detectors and the hybrid share one map, identified on the training part only
    blocks = tuple(b for b in TORQUE_MAP_BLOCKS if b in a.blocks)
    torque_map = fit_map(train, blocks, a.harmonics) if _needs_map(methods) else None
    rows: list[dict] = []
    info: dict[str, dict] = {}
    evals = {}
    scores = {}
    thresholds = {}
    curves: dict[str, list] = {}
    points: dict[str, dict] = {}
    budgets: dict[str, Any] = {}
    fa_key = "FA_per_hour_collision"
    map_json = None if torque_map is None else to_jsonable(torque_map, "torque map")
    opts = backend_options(a)
    cells = [(a.data, a.cache, name, a.seed, a.epochs, map_json, windows, opts["threads"],
              None if fit_cache is None else str(fit_cache)) for name in methods]
    done = run_cells(method_cell, cells, progress=a.progress, desc="real robot: methods", **opts)
    _split.cache_clear()
    for name, c in zip(methods, done):
        scores[name] = c["score"]
        evals[name] = c["grid"]
        rows += c["rows"]
        if c["threshold"] is None:
            points[name] = c["point"]
        else:
            thresholds[name] = c["threshold"]
            curves[name] = c["curve"]
        info[name] = c["info"]
        budgets[name] = c["budget"]
    wall = time.perf_counter() - t_start
    config = {
        "dataset": "doosan-6dof real collision stream (100 Hz, 6 joints, motor-current torque)",
        "fs": evalr.fs,
        "train_fraction": 0.3,
        "train_rows": [0, int(split.train_stop)],
        "eval_rows": [int(split.eval_start), int(split.eval_start + evalr.n_samples)],
        "train_events": int(split.train.n_events),
        "eval_events": int(evalr.n_events),
        "dropped_events": [list(map(int, e)) for e in split.dropped_events],
        "drives_off_s": {"train": float(split.train.meta.get("drives_off_samples", 0)) / evalr.fs,
                         "eval": float(evalr.meta.get("drives_off_samples", 0)) / evalr.fs},
        "eval_minutes": round(evalr.duration / 60.0, 2),
        "seed": a.seed,
        "epochs": a.epochs if a.epochs is not None else 30,
        "cf_ms_sweep": list(SWEEP_MS),
        "torque_map_terms": "tau_cmd ~ a tau_dyn + b + friction(q')" + (
            f" + position term (Fourier series in q_j up to harmonic {a.harmonics})" if blocks else ""),
        "torque_map_blocks": list(blocks),
        "library_version": __version__,
        "wall_s": round(wall, 1),
        "fp_definition": "the paper's FPn: rising edges of the filtered decision starting outside every event",
        "evaluation": {"reset_s": a.reset_s, "release_ms": a.release_ms, "pre_onset_ms": a.pre_onset_ms,
                       "window": f"{a.pre_onset_ms:g} ms before the label onset (no contact signal on this robot)",
                       "operating_point": "shortest causal filter with at most 10 false alarms per hour of motion"},
    }
    if blocks:
        config["torque_map_harmonics"] = a.harmonics
    extra = {}
    ops = operating_points(rows, methods=methods, max_fp=MAX_FA_PER_HOUR_STREAM, fp_key=fa_key,
                           level="real", cf_max_ms=SWEEP_MS[-1])
    notes: list[str] = []
    if torque_map is not None:
        extra["torque_map"] = torque_map.info["joints"]
        plain = torque_map if not blocks else fit_map(train)
        rmse = {"plain": map_rmse(plain, train, evalr)}
        if blocks:
            rmse["blocks"] = map_rmse(torque_map, train, evalr)
            extra["torque_map_blocks"] = torque_map.info.get("blocks", {})
        extra["map_rmse"] = rmse
        hb = hindsight(torque_map, train, evalr, a.pre_onset_ms, a.bound_smooth)
        hb["methods"] = _against_bound(ops, evals, hb["bound_ms"])
        extra["hindsight"] = hb
        ident = map_identification(torque_map, evalr)
        extra["torque_map_identification"] = ident
        notes = [_rmse_markdown(rmse, blocks, extra.get("torque_map_blocks", {})), _card_markdown(ident),
                 _hindsight_markdown(hb)]
    extra["detection_at_budget_stream"] = {
        "ceiling": True, "note": CEILING_NOTE, "cf_ms": list(BUDGET_CF), "choose_on": "all", "fa_key": "FA_per_hour",
        "max_fa_per_hour": MAX_FA_PER_HOUR_STREAM, "level": "real",
        "methods": {m: budgets[m] for m in methods}}
    notes.append(_budget_markdown(extra["detection_at_budget_stream"], info))
    extra["tradeoff"] = {"fa_key": fa_key, "budget": MAX_FA_PER_HOUR_STREAM, "scales": list(SCALES),
                         "curves": curves, "points": points}
    results = build_results(config, info, rows, operating_points=ops, **extra)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write_results(out / "results.json", results)
    report.write_markdown(out / "results.md", results, main_cf=MAIN_CF, figure="figures/tradeoff.png", notes=notes)
    _figures(out / "figures", evalr, rows, evals, scores, thresholds, curves, points, info)
    print((out / "results.md").read_text())
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}; wall time {wall:.0f} s")
    return results


def map_identification(torque_map: TorqueMap, evalr: Recording) -> dict[str, Any]:
    """The map's identification card, its rules, its torque signs and its validity domain
    (`identification.fit_torque_map`), with the share of the evaluation part's samples outside the domain
    (`vsadyn.ValidityDomain.share_outside`: all samples, and per quantity)."""
    dom = ValidityDomain.of(torque_map)
    return {"card": torque_map.info["card"], "rules": torque_map.info.get("rules"),
            "torque_sign": torque_map.info.get("torque_sign"), "domain": torque_map.info.get("domain"),
            "outside_eval": None if dom is None else dom.share_outside(evalr, by_level=False)}


def _card_markdown(ident: Mapping[str, Any]) -> str:
    """The map's identification card and the evaluation part's share outside its domain, as Markdown."""
    card = ident["card"]
    fb = [r["term"] for r in card if r["status"] != "fitted"]
    lines = ["## The torque map's identification card", "",
             ("Per joint (`identification.fit_torque_map`): the value the map uses, its 95 % interval (value +- 1.96 "
              "std of the fit), its excitation (the share of its unit-norm column's variance the map's other columns "
              "leave), its band and its status: a term that is not excited or leaves its band falls back to its "
              "prior (a = 1, b = 0, friction 0) and the rest is refitted; `bound`: at an end of its search interval. "
              "The friction's sign rule reads the torque signal's direction against the velocity (-1: `tau_cmd` "
              "counts against `q'`), inferred per joint from the fitted friction's power: "
              + ", ".join(f"joint {j + 1} {s:+g}" for j, s in enumerate(ident.get("torque_sign") or [])) + ". "
              + (f"Not the data's: {', '.join(fb)}." if fb else "Every term keeps its fit.")
              + " The domain is the range seen in fitting."), "", card_markdown(card).rstrip()]
    out = ident.get("outside_eval")
    if out:
        q = ", ".join(f"{k} {100 * v:.2f} %" for k, v in out["quantities"].items() if v)
        lines += ["", (f"Evaluation samples outside the map's validity domain (`vsadyn.ValidityDomain`, each range "
                       f"widened by 5 % of its span): **{100 * out['share']:.2f} %** of {out['n_samples']}"
                       + (f" (by {q})" if q else "") + ".")]
    return "\n".join(lines)


def _budget_markdown(ab: Mapping[str, Any], info: Mapping[str, Mapping[str, Any]]) -> str:
    """Each detector's detection at the stream's false-alarm budget (a ceiling), as Markdown."""
    def fmt(v: Any, nd: int = 1) -> str:
        return "-" if v is None else f"{float(v):.{nd}f}"

    lines = ["## Detection at the false-alarm budget (a ceiling: threshold chosen on the evaluation stream)", "",
             (f"Each detector's score thresholded at the lowest of its own values on the evaluation stream that keeps "
              f"its false alarms within {ab['max_fa_per_hour']:g} per hour of the stream, at each causal filter "
              "(`vsadyn.metrics.detection_at_budget`, `choose_on=\"all\"`): the events detected there (DFn, the mean "
              "DD with the filter's delay, the false alarms per hour of the stream). **A ceiling, not a result**: "
              "the threshold is chosen in hindsight, on the very stream it is judged on, not on the training part "
              "like the operating points. The quantile is the share of the stream's samples at or below the "
              "threshold; n/a: no threshold on a score (the reference rows)."), "",
             "| Method | Family | CF (ms) | Detected | DFn | DD mean (ms) | FA per hour | Threshold | Quantile |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m, entries in ab["methods"].items():
        kind = info.get(m, {}).get("kind", "other")
        if not entries:
            lines.append(f"| {m} | {kind} | n/a | n/a | n/a | n/a | n/a | n/a | n/a |")
            continue
        for e in entries:
            lv = e["levels"][ab["level"]]
            share = "-" if lv["detected_share"] is None else f"{100 * lv['detected_share']:.1f} %"
            share += " (never fires)" if e.get("never") else ""
            thr = "inf" if e["threshold"] is None else f"{float(e['threshold']):.4g}"
            lines.append(f"| {m} | {kind} | {e['cf_ms']:g} | {share} | {lv['DFn']}/{lv['events']} | "
                         f"{fmt(lv['DD_mean_ms'])} | {fmt(lv['FA_per_hour'])} | {thr} | "
                         f"{100 * float(e['quantile']):.4f} % |")
    return "\n".join(lines)


def _against_bound(ops: Sequence[Mapping[str, Any]], evals: Mapping[str, Any],
                   bound_ms: Sequence[float | None]) -> dict[str, dict[str, Any]]:
    """Each method's delays at its operating point beside the hindsight bounds (`vsadyn.metrics.dd_against_bound`);
    a method whose operating point is not reached has none."""
    b = np.array([np.nan if x is None else x for x in bound_ms], dtype=np.float64)
    out = {}
    for op in ops:
        name = op["method"]
        if not op["reached"]:
            out[name] = {"reached": False}
            continue
        ev = evals[name][("real", float(op["cf_ms"]), "causal")]
        out[name] = {"reached": True, "cf_ms": float(op["cf_ms"]), "DFn": int(ev.DFn),
                     **dd_against_bound(ev.dd_all_ms, b, BOUND_WITHIN_MS)}
    return out


def _rmse_markdown(rmse: Mapping[str, Mapping[str, Sequence[float]]], blocks: Sequence[str],
                   reports: Mapping[str, Sequence[Mapping[str, Any]]] | None = None) -> str:
    """The map's RMSE per joint, with and without the blocks, and each block's excitation check, as Markdown."""
    cols = [("plain", "no blocks")] + ([("blocks", "blocks: " + ", ".join(blocks))] if "blocks" in rmse else [])
    head = "| Joint | " + " | ".join(f"{lab}, train | {lab}, held out" for _, lab in cols) + " |"
    lines = ["## The torque map's RMSE per joint", "",
             ("RMSE of `tau_cmd` minus the map's prediction (units of `tau_cmd`) on the collision-free stretches "
              "of the training part (where the map is fitted) and of the evaluation part (held out)."), "", head,
             "|---|" + "---|" * (2 * len(cols))]
    nj = len(rmse["plain"]["train"])
    for j in range(nj):
        cells = [f"{rmse[k]['train'][j]:.4g} | {rmse[k]['held_out'][j]:.4g}" for k, _ in cols]
        lines.append(f"| {j + 1} | " + " | ".join(cells) + " |")
    for block, per_joint in (reports or {}).items():
        lines += ["", (f"The {block} block's excitation check (`identification.blocks.excitation_report`): a column "
                       "whose share of variance the other columns leave is below the limit is reported and not "
                       "fitted."), "", "| Joint | fitted | not fitted (share) | condition |", "|---|---|---|---|"]
        for rep in per_joint:
            share = dict(zip(rep["columns"], rep["share"]))
            dropped = ", ".join(f"{c} ({share[c]:.2g})" for c in rep["dropped"]) or "-"
            lines.append(f"| {rep['joint']} | {', '.join(rep['fitted']) or '-'} | {dropped} | {rep['condition']:.3g} |")
    return "\n".join(lines)


def _hindsight_markdown(hb: Mapping[str, Any]) -> str:
    """The hindsight bound and each detector's DD beside it, as a Markdown section."""
    def fmt(v: float | None) -> str:
        return "-" if v is None else f"{v:.0f}"

    lines = ["## Hindsight bound (acausal: a bound, not a detector)", "",
             (f"Per event, the first sample of its window where the `Res` residual, smoothed by a "
              f"{hb['smoothing']} (acausal), exceeds on any joint its {100 * hb['quantile']:g} % quantile on the "
              f"{hb['free_motion']}, in ms from the label onset. {hb['no_bound']} of {hb['events']} events never "
              f"exceed it; the median bound of the others is {fmt(hb['bound_median_ms'])} ms. Each detector at its "
              f"operating point: the median of DD minus the bound over its detected events that have one, and the "
              f"share of them detected within {hb['within_ms']:g} ms of it."), "",
             ("| Method | CF (ms) | DFn | detected with a bound | median DD - bound (ms) | within 20 ms of the bound "
              "| earlier than the bound | detected without a bound |"), "|---|---|---|---|---|---|---|---|"]
    for name, m in hb["methods"].items():
        if not m["reached"]:
            lines.append(f"| {name} | not reached | - | - | - | - | - | - |")
            continue
        share = "-" if m["share_within"] is None else f"{100 * m['share_within']:.0f} %"
        lines.append(f"| {name} | {m['cf_ms']:g} | {m['DFn']}/{m['events']} | {m['detected_with_bound']} | "
                     f"{fmt(m['median_dd_minus_bound_ms'])} | {share} | {m['before_bound']} | "
                     f"{m['detected_no_bound']} |")
    return "\n".join(lines)


def _figures(fig: Path, evalr: Recording, rows: Sequence[Mapping[str, Any]], evals: Mapping[str, Any],
             scores: Mapping[str, np.ndarray], thresholds: Mapping[str, float], curves: Mapping[str, list],
             points: Mapping[str, dict], info: Mapping[str, Mapping[str, Any]]) -> None:
    """The real stream's figures: trade-off curves, the filter sweep, the delays and one collision's trace."""
    from . import figures

    fa_key = "FA_per_hour_collision"
    fig.mkdir(parents=True, exist_ok=True)
    figures.tradeoff(curves, fig / "tradeoff.png", points=points, fa_key=fa_key, budget=MAX_FA_PER_HOUR_STREAM,
                     title="Real robot: detected share against false alarms per hour of motion")
    figures.delay_tradeoff(curves, fig / "delay_tradeoff.png", fa_key=fa_key, budget=MAX_FA_PER_HOUR_STREAM,
                           title="Real robot: mean detection delay against false alarms per hour of motion")
    figures.filter_sweep(rows, fig / "filter_sweep.png", level="real", fp_keys=figures.FP_KEYS_STREAM,
                         title="Real robot: continuous filter sweep (per hour of the evaluation stream)")
    dd = {m: g[("real", 0.0, "causal")].dd_ms for m, g in evals.items() if info[m]["kind"] != "reference"}
    figures.dd_distributions(dd, fig / "dd_distributions.png", title="Real robot: detection delay, no filter")
    onsets, _ = event_runs(evalr.label)
    onset = int(onsets[len(onsets) // 2])
    figures.example_trace(evalr.t, evalr.label, fig / "example_trace.png",
                          torque={f"tau_cmd[{j + 1}]": evalr.tau_m[:, j] for j in range(3)},
                          scores={m: scores[m] for m in thresholds}, thresholds=thresholds, onset=onset,
                          units={m: "probability" if info[m]["kind"] in ("learned", "hybrid") else "|r| / threshold"
                                 for m in thresholds},
                          window_ms=(-500.0, 1500.0),
                          title="Real robot: one collision, motor torque, detector scores and thresholds")


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
