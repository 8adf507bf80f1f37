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
  (`observers.ResidualDetector`; features ``1, |q'|, |q''_ref|, |tau_cmd|``;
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

The evaluation is the robot's (`studies.metrics`): alarms that hold 1 s, event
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
from observers import ResidualDetector, TorqueMapResidual, with_reference_acceleration
from vsadyn import AlwaysOn, ConfigError, Never, Recording, TorqueMap, __version__, collision_free_segments, event_runs
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.detector import streaming_step_us
from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.io import load_doosan_split

from . import report, tradeoff
from .cells import add_backend_options, backend_options, check_backend_args, run_cells
from .metrics import PRE_ONSET_MS, RELEASE_MS, RESET_S

__all__ = ["METHODS", "build_detector", "fit_map", "run", "main"]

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


def build_detector(name: str, seed: int, epochs: int | None, torque_map: TorqueMap | None) -> Any:
    """A fresh detector for ``name`` (see `METHODS`) configured for the six-joint 100 Hz stream."""
    if name in ("Res-const", "Res-dyn", "Adaptive", "Adaptive-state", "Hybrid", "PI-Hybrid") and torque_map is None:
        raise ConfigError(f"{name}: needs the identified torque map")
    if name == "Always-on":
        return AlwaysOn()
    if name == "Never":
        return Never()
    if name == "Res-const":
        return ResidualDetector(torque_map, threshold="constant", margin_s=FREE_MARGIN_S, min_s=FREE_MIN_S)
    if name == "Res-dyn":
        return ResidualDetector(torque_map, threshold="dynamic", margin_s=FREE_MARGIN_S, min_s=FREE_MIN_S)
    if name in ("Adaptive", "Adaptive-state", "FM-Net", "PI-Hybrid"):
        from .compare import ESTIMATOR_EPOCHS, robust_detector

        # the learned estimator reads the controller's model torque too; the 100 Hz window spans 80 ms
        return robust_detector(name, torque_map, {}, seed, ESTIMATOR_EPOCHS if epochs is None else epochs, spacing_s=0.01,
                               torque_signal="tau_m", channels=("q", "dq", "dq_ref", "ddq_ref", "tau_dyn"),
                               adapt=ADAPTIVE["adapt"], threshold=ADAPTIVE["threshold"])
    from learned import HybridDetector, LearnedDetector

    kw: dict[str, Any] = {"seed": seed, "channels": ("tau_m", "dq"), "spacing_s": 0.01}
    if epochs is not None:
        kw["epochs"] = epochs
    if name == "Hybrid":
        return HybridDetector(residual=TorqueMapResidual(torque_map), **kw)
    if name not in report.METHOD_NAMES:
        raise ConfigError(f"method: expected one of {list(METHODS)}, got {name!r}")
    return LearnedDetector(model=name, **kw)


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
    fa_key = "FA_per_hour_collision"
    t0 = time.perf_counter()
    det.fit([train])
    train_s = time.perf_counter() - t0
    thr = tradeoff.decision_threshold(det)
    score = det.score(evalr)
    dec = det.predict(evalr) if thr is None else score > thr
    if evalr.valid is not None:  # drives off (vsadyn.io.drives_off): no motion, no alarm
        dec = dec & evalr.valid
        score = np.where(evalr.valid, score, 0.0)
    # no contact signal on a real robot: each window opens PRE_ONSET_MS before the label's onset
    grid = report.evaluate_grid({"real": [report.trace(evalr, dec, free=False)]}, evalr.fs, SWEEP_MS,
                                report.CF_MODES, total=False, **windows)
    rows_m = report.rows_from_grid(name, grid)
    op = report.operating_points(rows_m, max_fp=report.MAX_FA_PER_HOUR_STREAM, fp_key=fa_key, level="real",
                                 cf_max_ms=SWEEP_MS[-1])[0]
    out: dict[str, Any] = {"score": score, "grid": grid, "rows": rows_m, "threshold": thr, "point": None,
                           "curve": None}
    if thr is None:
        out["point"] = tradeoff.point(grid, op["cf_ms"] if op["reached"] else 0.0, fa_key, "real")
    else:
        out["curve"] = tradeoff.curve({"real": [(evalr, score)]}, thr, evalr.fs,
                                      op["cf_ms"] if op["reached"] else SWEEP_MS[-1], fa_key, "real", **windows)
    out["info"] = {"kind": report.METHOD_KINDS[name], "train_s": float(train_s), "step_us": _step_us(det, evalr)}
    return out


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.real", __doc__)
    p.add_argument("--data", required=True, help="folder holding test_stream.csv.gz (or the file itself)")
    p.add_argument("--out", default="runs/real", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default: the published 30)")
    p.add_argument("--methods", nargs="+", default=None, help=f"subset of {' '.join(METHODS)} (ablations allowed too)")
    p.add_argument("--cache", default=None, help="folder for a binary cache of the parsed CSV (outside the repository)")
    p.add_argument("--reset-s", type=float, default=RESET_S, help="how long an alarm holds [s]")
    p.add_argument("--release-ms", type=float, default=RELEASE_MS,
                   help="alarms this long after an event's end are release alarms, not false alarms [ms]")
    p.add_argument("--pre-onset-ms", type=float, default=PRE_ONSET_MS,
                   help="the event window opens this long before the label onset (no contact signal) [ms]")
    add_backend_options(p)
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, fit, evaluate, write ``--out``; returns the results object."""
    p = build_parser()
    a = p.parse_args(argv)
    if a.methods:
        # the observers need a dynamic model of the robot, which this stream does not come with
        bad = [m for m in a.methods if m not in report.METHOD_NAMES or m in ("Oracle", "MOB-const", "MOB-dyn",
                                                                                 "MOB-motor", "KF", "KF-bias")]
        if bad:
            p.error(f"methods {bad} cannot run on the real stream; choose from {list(METHODS)} or the ablations")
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
    torque_map = fit_map(train) if {"Res-const", "Res-dyn", "Hybrid"} & set(methods) else None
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
    ops = report.operating_points(rows, methods=methods, max_fp=report.MAX_FA_PER_HOUR_STREAM, fp_key=fa_key,
                                  level="real", cf_max_ms=SWEEP_MS[-1])
    extra["tradeoff"] = {"fa_key": fa_key, "budget": report.MAX_FA_PER_HOUR_STREAM, "scales": list(tradeoff.SCALES),
                         "curves": curves, "points": points}
    results = report.build_results(config, info, rows, operating_points=ops, **extra)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    report.write_results(out / "results.json", results)
    report.write_markdown(out / "results.md", results, main_cf=MAIN_CF)
    from . import figures

    fig = out / "figures"
    fig.mkdir(parents=True, exist_ok=True)
    figures.tradeoff(curves, fig / "tradeoff.png", points=points, fa_key=fa_key, budget=report.MAX_FA_PER_HOUR_STREAM,
                     title="Real robot: detected share against false alarms per hour of motion")
    figures.delay_tradeoff(curves, fig / "delay_tradeoff.png", fa_key=fa_key, budget=report.MAX_FA_PER_HOUR_STREAM,
                           title="Real robot: mean detection delay against false alarms per hour of motion")
    figures.filter_sweep(rows, fig / "filter_sweep.png", level="real", fp_keys=figures.FP_KEYS_STREAM,
                         title="Real robot: continuous filter sweep (per hour of the evaluation stream)")
    dd = {m: g[("real", 0.0, "causal")].dd_ms for m, g in evals.items() if m not in report.REFERENCE_METHODS}
    figures.dd_distributions(dd, fig / "dd_distributions.png", title="Real robot: detection delay, no filter")
    onsets, _ = event_runs(evalr.label)
    onset = int(onsets[len(onsets) // 2])
    kinds = {m: report.METHOD_KINDS[m] for m in thresholds}
    figures.example_trace(evalr.t, evalr.label, fig / "example_trace.png",
                          torque={f"tau_cmd[{j + 1}]": evalr.tau_m[:, j] for j in range(3)},
                          scores={m: scores[m] for m in thresholds}, thresholds=thresholds, onset=onset,
                          units={m: "probability" if kinds[m] in ("learned", "hybrid") else "|r| / threshold"
                                 for m in thresholds},
                          window_ms=(-500.0, 1500.0),
                          title="Real robot: one collision, motor torque, detector scores and thresholds")
    print((out / "results.md").read_text())
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}; wall time {wall:.0f} s")
    return results


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
