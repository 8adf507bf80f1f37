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
  Stribeck friction, identified by least squares (`identification.friction`)
  on the collision-free stretches of the training part; the residual
  ``tau_cmd - prediction`` is compared with a constant envelope threshold or
  the CasADi-tuned dynamic threshold of `observers` (features ``1, |q'|,
  |q''_ref|, |tau_cmd|``; ``q''_ref`` is the backward difference of the logged
  desired velocity, which is causal).
- ``MAD-CNN``, ``MNN``, ``1D-CNN`` (learned): trained on the whole training
  part (its 102 events and the free motion in between) with the published
  recipe; channels ``[tau_cmd, q']`` per joint; MAD-CNN's branch shared by the
  six joints; the window is 11 points at 10 ms spacing (1 sample at 100 Hz).
- ``Hybrid``: MAD-CNN with the ``Res`` residual as a third channel.

False positives are rising edges of the (filtered) decision that start outside
every event of the evaluation stream, also given per hour. At 100 Hz a causal
filter of N ms holds ceil(N / 10) samples, so the filter sweep runs 0-100 ms.

Run
---
``python -m studies.real --data PATH --out DIR [--seed N] [--epochs E] [--methods ...]``
where ``PATH`` is the dataset folder (or the ``.csv.gz`` file). Writes
``results.json`` (schema of `studies.compare`, level ``"real"``), ``results.md``
and figures.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from tqdm.auto import tqdm

from vsadyn import ConfigError, DataFileError, Recording, Sample, __version__
from vsadyn.detector import Detector, StreamingDetector, as_recording_list, check_is_fitted, streaming_step_us
from vsadyn.doosan import collision_free_segments, load_doosan_split

from . import report

__all__ = ["TorqueMapResidual", "ResidualDetector", "with_reference_acceleration", "METHODS", "main"]

METHODS = ("Res-const", "Res-dyn", "MAD-CNN", "MNN", "1D-CNN", "Hybrid")
SWEEP_MS = tuple(float(c) for c in range(0, 101, 10))
MAIN_CF = (0.0, 30.0)
#: smoothing velocity of the Coulomb term of the friction map [rad/s]
V_SMOOTH = 0.02


def with_reference_acceleration(rec: Recording) -> Recording:
    """A copy with ``ddq_ref`` = backward difference of ``dq_ref`` (causal; 0 at the first sample)."""
    if rec.dq_ref is None:
        raise DataFileError("recording has no dq_ref to differentiate")
    out = copy.copy(rec)
    dd = np.zeros_like(rec.dq_ref)
    dd[1:] = np.diff(rec.dq_ref, axis=0) * rec.fs
    out.ddq_ref = dd
    return out


class TorqueMapResidual:
    """Residual of an identified per-joint map from the robot's model torque and velocity to its motor torque.

    ``r_j = tau_m,j - (a_j tau_dyn,j + b_j + tau_f,j(q'_j))`` with
    ``tau_f(v) = (fc + fs exp(-(v/vs)^2)) tanh(v / v_smooth) + fv v``.

    The map is instantaneous, hence causal; it has the residual-source face
    the hybrid detector expects (``residual``, ``reset``, ``step``).

    Attributes (after fit)
    ----------------------
    fits_ : list of identification.friction.FrictionFit, one per joint
    """

    def __init__(self, v_smooth: float = V_SMOOTH, stribeck: bool = True) -> None:
        self.v_smooth = v_smooth
        self.stribeck = stribeck
        self.fits_ = None

    def fit(self, recordings: Sequence[Recording]) -> "TorqueMapResidual":
        from identification.friction import fit_friction

        recs = as_recording_list(recordings)
        v = np.concatenate([r.dq for r in recs])
        y = np.concatenate([r.signal("tau_m") for r in recs])
        td = np.concatenate([r.signal("tau_dyn") for r in recs])
        nj = v.shape[1]
        fits = []
        for j in range(nj):
            extra = np.column_stack([td[:, j], np.ones(v.shape[0])])
            fits.append(fit_friction(v[:, j], y[:, j], self.v_smooth, extra=extra, extra_names=("a", "b"),
                                     stribeck=self.stribeck))
        self.fits_ = fits
        return self

    def _predict(self, v: np.ndarray, td: np.ndarray) -> np.ndarray:
        check_is_fitted(self, "fits_")
        out = np.empty(np.broadcast(v, td).shape)
        for j, f in enumerate(self.fits_):
            out[..., j] = f.params["a"] * td[..., j] + f.params["b"] + f.torque(v[..., j])
        return out

    def residual(self, rec: Recording) -> np.ndarray:
        """Residual [torque units of the log], shape (N, nj)."""
        return rec.signal("tau_m") - self._predict(rec.dq, rec.signal("tau_dyn"))

    def reset(self) -> None:
        self._last = None

    def step(self, sample: Sample) -> np.ndarray:
        """Residual of one sample; a dropped or non-finite sample repeats the last residual (NaN before any)."""
        td = sample.extras.get("tau_dyn")
        ok = sample.valid and sample.tau_m is not None and sample.dq is not None and td is not None
        if ok:
            r = np.asarray(sample.tau_m) - self._predict(np.asarray(sample.dq), np.asarray(td))
            ok = bool(np.all(np.isfinite(r)))
        if not ok:
            last = getattr(self, "_last", None)
            return np.full(len(self.fits_), np.nan) if last is None else last
        self._last = r
        return r

    def table(self) -> list[dict[str, Any]]:
        """Identified parameters per joint (with relative standard deviations [%])."""
        check_is_fitted(self, "fits_")
        return [{"joint": j + 1, **{k: float(v) for k, v in f.params.items()},
                 "rmse": float(f.rmse), **{f"rel_std_{k}": float(v) for k, v in f.rel_std.items()}}
                for j, f in enumerate(self.fits_)]


class ResidualDetector(Detector):
    """Threshold on the `TorqueMapResidual` (constant envelope or CasADi-tuned dynamic threshold).

    Parameters
    ----------
    threshold : {"constant", "dynamic"}
    margin_s, min_s : float
        Collision-free stretches used for fitting keep ``margin_s`` [s] away
        from every event and last at least ``min_s`` [s].
    """

    kind = "model-based"
    FEATURES = ("1", "dq", "ddq_ref", "tau_m")

    def __init__(self, threshold: str = "dynamic", margin_s: float = 0.5, min_s: float = 2.0) -> None:
        self.threshold = threshold
        self.margin_s = margin_s
        self.min_s = min_s
        self.map_ = None

    def _features(self, rec: Recording) -> np.ndarray:
        rec = rec if rec.ddq_ref is not None else with_reference_acceleration(rec)
        cols = [np.ones_like(rec.q), np.abs(rec.dq), np.abs(rec.ddq_ref), np.abs(rec.signal("tau_m"))]
        return np.stack(cols, axis=2)

    def fit(self, recordings: Sequence[Recording]) -> "ResidualDetector":
        from observers import ConstantThreshold, DynamicThreshold

        if self.threshold not in ("constant", "dynamic"):
            raise ConfigError(f"threshold: expected 'constant' or 'dynamic', got {self.threshold!r}")
        free = [s for r in as_recording_list(recordings)
                for s in collision_free_segments(r, margin_s=self.margin_s, min_s=self.min_s)]
        if not free:
            raise DataFileError("no collision-free stretch long enough to identify the torque map")
        free = [with_reference_acceleration(s) for s in free]
        self.map_ = TorqueMapResidual().fit(free)
        res = [np.abs(self.map_.residual(s)) for s in free]
        if self.threshold == "dynamic":
            th = DynamicThreshold(features=("1", "dq", "ddq_ref", "tau"))
            self.threshold_ = th.fit(res, [self._features(s) for s in free])
        else:
            self.threshold_ = ConstantThreshold().fit(res)
        self.n_free_samples_ = int(sum(s.n_samples for s in free))
        self.fs_ = float(free[0].fs)
        return self

    def _eps(self, rec: Recording) -> np.ndarray:
        th = self.threshold_
        if hasattr(th, "coef_") and np.ndim(th.coef_) == 2 and np.shape(th.coef_)[1] == len(self.FEATURES):
            return th.value(self._features(rec))
        return np.broadcast_to(np.asarray(th.eps_, dtype=np.float64), rec.q.shape)

    def score(self, recording: Recording) -> np.ndarray:
        check_is_fitted(self, "map_")
        r = np.abs(self.map_.residual(recording))
        return np.max(r / self._eps(recording), axis=1)

    def stream(self) -> "ResidualStream":
        check_is_fitted(self, "map_")
        return ResidualStream(self)


class ResidualStream(StreamingDetector):
    """Streaming form of `ResidualDetector`: a dropped or non-finite sample sets ``fault`` and repeats the last decision."""

    def __init__(self, det: ResidualDetector) -> None:
        self.det = det
        self.map = copy.deepcopy(det.map_)
        self.map.reset()
        self._prev_dq_ref = None
        self._decision = False
        self._score = float("nan")
        self.fault = False

    def last_score(self) -> float:
        return self._score

    def step(self, sample: Sample) -> bool:
        ok = (sample.valid and sample.dq is not None and sample.tau_m is not None and sample.dq_ref is not None
              and "tau_dyn" in sample.extras)
        if ok:
            vals = np.concatenate([sample.dq, sample.tau_m, sample.dq_ref, np.asarray(sample.extras["tau_dyn"])])
            ok = bool(np.all(np.isfinite(vals)))
        if not ok:
            self.fault = True
            return self._decision
        self.fault = False
        dq_ref = np.asarray(sample.dq_ref, dtype=np.float64)
        if self._prev_dq_ref is None:
            ddq_ref = np.zeros_like(dq_ref)
        else:
            ddq_ref = (dq_ref - self._prev_dq_ref) * self.det.fs_
        self._prev_dq_ref = dq_ref
        r = np.abs(self.map.step(sample))
        th = self.det.threshold_
        if hasattr(th, "coef_") and np.ndim(th.coef_) == 2 and np.shape(th.coef_)[1] == len(ResidualDetector.FEATURES):
            phi = np.stack([np.ones_like(dq_ref), np.abs(sample.dq), np.abs(ddq_ref), np.abs(sample.tau_m)], axis=1)
            eps = np.einsum("jf,jf->j", phi, th.coef_)
        else:
            eps = np.asarray(th.eps_, dtype=np.float64)
        self._score = float(np.max(r / eps))
        self._decision = self._score > 1.0
        return self._decision


def build_detector(name: str, seed: int, epochs: int | None, residual: TorqueMapResidual | None) -> Any:
    """A fresh detector for ``name`` (see `METHODS`) configured for the six-joint 100 Hz stream."""
    if name == "Res-const":
        return ResidualDetector(threshold="constant")
    if name == "Res-dyn":
        return ResidualDetector(threshold="dynamic")
    from learned import HybridDetector, LearnedDetector

    kw: dict[str, Any] = {"seed": seed, "channels": ("tau_m", "dq"), "spacing_s": 0.01}
    if epochs is not None:
        kw["epochs"] = epochs
    if name == "Hybrid":
        if residual is None:
            raise ConfigError("Hybrid: needs the fitted torque-map residual")
        return HybridDetector(residual=residual, **kw)
    if name not in report.METHOD_NAMES:
        raise ConfigError(f"method: expected one of {list(METHODS)}, got {name!r}")
    return LearnedDetector(model=name, **kw)


def _step_us(det: Any, rec: Recording, n: int = 2000) -> float | None:
    try:
        return streaming_step_us(det, rec, n)
    except ConfigError:  # a detector without a streaming form (e.g. look-ahead preprocessing)
        return None


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m studies.real", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="folder holding test_stream.csv.gz (or the file itself)")
    p.add_argument("--out", default="runs/real", help="output folder (default runs/real)")
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default: the published 30)")
    p.add_argument("--methods", nargs="+", default=None, help=f"subset of {' '.join(METHODS)} (ablations allowed too)")
    p.add_argument("--cache", default=None, help="folder for a binary cache of the parsed CSV (outside the repository)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.methods:
        bad = [m for m in a.methods if m not in report.METHOD_NAMES or m in ("Oracle", "MOB-const", "MOB-dyn",
                                                                                 "MOB-motor", "KF")]
        if bad:
            p.error(f"methods {bad} cannot run on the real stream; choose from {list(METHODS)} or the ablations")
    return a


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    a = _parse(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    import torch

    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    t_start = time.perf_counter()
    split = load_doosan_split(a.data, cache_dir=a.cache)
    train = with_reference_acceleration(split.train)
    evalr = with_reference_acceleration(split.eval)
    evalr.meta = dict(evalr.meta, split="eval")
    methods = list(a.methods or METHODS)
    if "Hybrid" in methods:  # the hybrid needs the residual map, fitted on the training part only
        res_det = ResidualDetector(threshold="dynamic").fit([train])
        residual = res_det.map_
    else:
        residual = None
    rows: list[dict] = []
    info: dict[str, dict] = {}
    evals = {}
    scores = {}
    for name in tqdm(methods, desc="real robot: methods", disable=a.no_progress, unit="method"):
        det = build_detector(name, a.seed, a.epochs, residual)
        t0 = time.perf_counter()
        det.fit([train])
        train_s = time.perf_counter() - t0
        dec = det.predict(evalr)
        scores[name] = det.score(evalr)
        grid = report.evaluate_grid({"real": [report.trace(evalr, dec, free=False)]}, evalr.fs, SWEEP_MS,
                                    report.CF_MODES, total=False)
        evals[name] = grid
        rows += report.rows_from_grid(name, grid)
        info[name] = {"kind": report.METHOD_KINDS[name], "train_s": float(train_s), "step_us": _step_us(det, evalr)}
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
        "eval_minutes": round(evalr.duration / 60.0, 2),
        "seed": a.seed,
        "epochs": a.epochs if a.epochs is not None else 30,
        "cf_ms_sweep": list(SWEEP_MS),
        "library_version": __version__,
        "wall_s": round(wall, 1),
        "fp_definition": "rising edges of the filtered decision starting outside every event of the evaluation stream",
    }
    extra = {}
    if residual is not None:
        extra["torque_map"] = residual.table()
    ops = report.operating_points(rows, methods=methods, max_fp=10.0, fp_key="FP_per_hour_collision",
                                  level="real", cf_max_ms=SWEEP_MS[-1])
    results = report.build_results(config, info, rows, operating_points=ops, **extra)
    report.write_results(out / "results.json", results)
    report.write_markdown(out / "results.md", results, main_cf=MAIN_CF)
    from . import figures

    fig = out / "figures"
    fig.mkdir(parents=True, exist_ok=True)
    figures.filter_sweep(rows, fig / "filter_sweep.png", level="real", fp_key="FP_per_hour_collision",
                         title="Real robot: continuous filter sweep (FP per hour of the evaluation stream)")
    dd = {m: g[("real", 0.0, "causal")].dd_ms for m, g in evals.items()}
    figures.dd_distributions(dd, fig / "dd_distributions.png", title="Real robot: detection delay, no filter")
    onset = int(np.flatnonzero(np.diff(np.r_[0, evalr.label]) == 1)[len(np.flatnonzero(np.diff(np.r_[0, evalr.label]) == 1)) // 2])
    figures.example_trace(evalr.t, evalr.label, fig / "example_trace.png",
                          torque={f"tau_cmd[{j + 1}]": evalr.tau_m[:, j] for j in range(3)},
                          scores=scores, onset=onset, window_ms=(-500.0, 1500.0),
                          title="Real robot: one collision, motor torque and detector scores")
    print((out / "results.md").read_text())
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}; wall time {wall:.0f} s")
    return results


if __name__ == "__main__":
    main()
