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

The evaluation is the robot's (`vsadyn.metrics`): alarms that hold 1 s, event
windows that open 50 ms before the label's onset (this robot logs no contact
signal), release alarms within 300 ms after an event, false alarms per hour of
the evaluation stream; the paper's rising-edge counts stay beside them.
Always-on and Never are reference rows. At 100 Hz a causal filter of N ms
holds ceil(N / 10) samples, so the filter sweep runs 0-100 ms; the operating
point is the shortest filter with at most 10 false alarms per hour.

Run
---
``python -m studies.real --data PATH --out DIR [--seed N] [--epochs E] [--methods ...]``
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
from observers import with_reference_acceleration
from vsadyn import ConfigError, Recording, TorqueMap, __version__, collision_free_segments, event_runs
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.detector import streaming_step_us
from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.io import load_doosan_split
from vsadyn.metrics import (
    CF_MODES,
    MAX_FA_PER_HOUR_STREAM,
    SCALES,
    build_results,
    evaluate_detector,
    operating_points,
    write_results,
)

from . import methods as registry
from .compare import add_evaluation_options
from . import report
from .cells import add_backend_options, backend_options, check_backend_args, run_cells

__all__ = ["METHODS", "RUNNABLE", "context", "build_detector", "fit_map", "run", "main"]

METHODS = ("Res-const", "Res-dyn", "Adaptive", "Adaptive-state", "MAD-CNN", "MNN", "1D-CNN", "FM-Net", "Hybrid", "PI-Hybrid",
           "Always-on", "Never")
SWEEP_MS = tuple(float(c) for c in range(0, 101, 10))
MAIN_CF = (0.0, 30.0)
#: collision-free stretches for the map and the thresholds: this far from every event [s], at least this long [s]
FREE_MARGIN_S, FREE_MIN_S = 0.5, 2.0
#: the adaptive residual on this robot: offset and friction drift (no gravity columns without a dynamic model)
ADAPTIVE = {"adapt": ("offset", "coulomb", "viscous"), "threshold": "constant"}


def fit_map(train: Recording) -> TorqueMap:
    """The torque map identified on the collision-free stretches of the training part."""
    free = collision_free_segments(train, margin_s=FREE_MARGIN_S, min_s=FREE_MIN_S)
    if not free:
        raise ConfigError("the training part has no collision-free stretch to identify the torque map on")
    return fit_torque_map(free)


#: the learned estimator of FM-Net and PI-Hybrid on this robot: it reads the controller's model torque too
ESTIMATOR = {"spacing_s": 0.01, "torque_signal": "tau_m", "channels": ("q", "dq", "dq_ref", "ddq_ref", "tau_dyn")}
#: every method that can run on this stream: `METHODS` and the ablations (no dynamic model, no ground truth)
RUNNABLE = METHODS + tuple(m for m in registry.LEARNED_ARCHITECTURES if m not in METHODS)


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
                windows: Mapping[str, float], threads: int) -> dict[str, Any]:
    """One method on the real stream: fit on the training part, score and evaluate the evaluation part.
    Depends on its arguments only (`studies.cells`)."""
    _, train, evalr = _split(data, cache)
    tmap = None if torque_map is None else from_jsonable(torque_map)
    det = build_detector(name, seed, epochs, tmap)
    t0 = time.perf_counter()
    det.fit([train])
    train_s = time.perf_counter() - t0
    # no contact signal on a real robot: each window opens pre_onset_ms before the label's onset; no alarm
    # where the drives are off (Recording.valid, vsadyn.io.drives_off)
    ev = evaluate_detector(det, {"real": [evalr]}, name=name, cf_ms=SWEEP_MS, modes=CF_MODES, keep_scores=True,
                           **windows)
    score = det.score(evalr) if ev.scores is None else ev.scores["real"][0]
    score = np.where(np.isneginf(score), 0.0, score)  # the samples left out (drives off) drawn at 0
    return {"score": score, "grid": ev.grid, "rows": ev.rows, "threshold": ev.threshold, "point": ev.point,
            "curve": ev.curve, "info": {"kind": registry.method(name).kind, "train_s": float(train_s),
                                        "step_us": _step_us(det, evalr)}}


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.real", __doc__)
    p.add_argument("--data", required=True, help="folder holding test_stream.csv.gz (or the file itself)")
    p.add_argument("--out", default="runs/real", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default: the published 30)")
    p.add_argument("--methods", nargs="+", default=None, help=f"subset of {' '.join(METHODS)} (ablations allowed too)")
    p.add_argument("--cache", default=None, help="folder for a binary cache of the parsed CSV (outside the repository)")
    add_evaluation_options(p, pre_onset=True)
    add_backend_options(p)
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
    windows = {"reset_s": a.reset_s, "release_ms": a.release_ms, "pre_onset_ms": a.pre_onset_ms}
    check_backend_args(p, a)
    t_start = time.perf_counter()
    split, train, evalr = _split(a.data, a.cache)  # a missing or damaged file fails before anything is written
    methods = list(a.methods or METHODS)
    # the residual detectors and the hybrid share one map, identified on the training part only
    torque_map = fit_map(train) if _needs_map(methods) else None
    rows: list[dict] = []
    info: dict[str, dict] = {}
    evals = {}
    scores = {}
    thresholds = {}
    curves: dict[str, list] = {}
    points: dict[str, dict] = {}
    fa_key = "FA_per_hour_collision"
    map_json = None if torque_map is None else to_jsonable(torque_map, "torque map")
    opts = backend_options(a)
    cells = [(a.data, a.cache, name, a.seed, a.epochs, map_json, windows, opts["threads"]) for name in methods]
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
        "library_version": __version__,
        "wall_s": round(wall, 1),
        "fp_definition": "the paper's FPn: rising edges of the filtered decision starting outside every event",
        "evaluation": {"reset_s": a.reset_s, "release_ms": a.release_ms, "pre_onset_ms": a.pre_onset_ms,
                       "window": f"{a.pre_onset_ms:g} ms before the label onset (no contact signal on this robot)",
                       "operating_point": "shortest causal filter with at most 10 false alarms per hour of motion"},
    }
    extra = {}
    if torque_map is not None:
        extra["torque_map"] = torque_map.info["joints"]
    ops = operating_points(rows, methods=methods, max_fp=MAX_FA_PER_HOUR_STREAM, fp_key=fa_key,
                           level="real", cf_max_ms=SWEEP_MS[-1])
    extra["tradeoff"] = {"fa_key": fa_key, "budget": MAX_FA_PER_HOUR_STREAM, "scales": list(SCALES),
                         "curves": curves, "points": points}
    results = build_results(config, info, rows, operating_points=ops, **extra)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write_results(out / "results.json", results)
    report.write_markdown(out / "results.md", results, main_cf=MAIN_CF, figure="figures/tradeoff.png")
    _figures(out / "figures", evalr, rows, evals, scores, thresholds, curves, points, info)
    print((out / "results.md").read_text())
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}; wall time {wall:.0f} s")
    return results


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
