"""Speed of MAD-CNN on this machine: training, one streaming step, batch inference.

Usage::

    python -m learned.bench [--data DIR] [--minutes 4] [--epochs 30] [--all]

Training uses the paper's settings (Adam 1e-3, batch 1000, 30 epochs) on
``--minutes`` of level-4 collision data at 1 kHz: the dataset's
``train_collision`` split when ``--data`` is given, otherwise synthetic
recordings of the same size (`learned.synthetic`); the JSON says which, and
``threads`` the torch threads (``--threads``, else
`learned.training.default_threads`). ``madcnn_step_us`` is the mean time of
one ``stream().step`` (the incremental network, `learned.incremental`) on one
torch thread; ``mob_step_us`` that of `observers.MomentumObserverDetector` on
`observers.bench`'s arm in the same run, and ``madcnn_step_vs_mob`` their
ratio. ``madcnn_score_samples_per_s`` is ``score`` of a recording (the same
compiled step over its rows); ``madcnn_windows_per_s`` is batch scoring of
ready-made windows (``score_windows``' float32 form) with the training
thread count. ``--all`` adds parameter counts and step times of
every architecture. ``estimator_step_us`` is the mean time of one
`learned.estimator.EstimatorStream` step of a `TorqueEstimator` (default
settings, 2 joints) fitted on its own 20 s collision-free synthetic recording.
``fm_net_step_us`` and ``pi_hybrid_step_us`` time the whole detectors built on
it (`observers.AdaptiveResidualDetector` with the estimator as its correction:
on the measured torque, and on the momentum observer of `observers.bench`'s
arm with the online compensation). The last line printed is a JSON object.
"""

from __future__ import annotations

import json
import os
import platform
import time
from typing import Any, Sequence

import numpy as np
import torch

from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.detector import streaming_step_us


def _step_us(det, rec, n: int) -> float:
    from .training import torch_threads

    with torch_threads(1):
        return streaming_step_us(det, rec, n)


def _estimator_recording(duration: float, seed: int, n_joints: int = 2):
    """A collision-free synthetic recording with the reference signals the estimator reads by default."""
    from vsadyn.recording import Recording

    from .synthetic import synthetic_recording

    r = synthetic_recording(duration, seed=seed, n_joints=n_joints, event_rate=0.0, name="bench_estimator")
    ddq_ref = np.gradient(r.dq_true, r.dt, axis=0)  # the planned reference is known ahead
    return Recording(t=r.t, q=r.q, dq=r.dq, tau_J=r.tau_J, q_ref=r.q_true, dq_ref=r.dq_true, ddq_ref=ddq_ref,
                     stiffness_level=r.stiffness_level, fs=r.fs, meta=r.meta)


def _estimator_step_us(threads: int, n: int, progress: bool = False) -> float:
    """Mean wall time [us] of one `EstimatorStream.step` (as `streaming_step_us`: warm-up, then a fresh stream)."""
    from .estimator import TorqueEstimator

    rec = _estimator_recording(20.0, seed=4)
    est = TorqueEstimator(threads=threads, progress=progress).fit([rec], [rec.tau_J])
    return streaming_step_us(est, rec, n)


def _mob_step_us(n: int) -> float:
    """Step time [us] of the momentum observer detector on `observers.bench`'s arm (the reference of the field)."""
    from observers import MomentumObserverDetector
    from observers.bench import BENCH_REPORTED, bench_arm, synthetic_recording as arm_recording

    det = MomentumObserverDetector(bench_arm(), reported_stiffness=BENCH_REPORTED).fit([arm_recording(4000, seed=1)])
    return _step_us(det, arm_recording(max(n, 400), seed=2), n)


def _free_motion_detectors_step_us(threads: int, n: int) -> dict[str, float]:
    """Step times [us] of FM-Net and PI-Hybrid on `observers.bench`'s two-link arm (collision-free data)."""
    from observers import AdaptiveResidualDetector
    from observers.bench import ADAPT, BENCH_REPORTED, bench_arm, synthetic_recording as arm_recording

    from .estimator import TorqueEstimator

    model = bench_arm()
    train, rec = arm_recording(20000, seed=1), arm_recording(max(n, 400), seed=2)
    est = dict(spacing_s=0.005, threads=threads, epochs=5)
    dets = {
        "fm_net_step_us": AdaptiveResidualDetector("tau_J", correction=TorqueEstimator(**est), adapt=(),
                                                   kind="learned"),
        "pi_hybrid_step_us": AdaptiveResidualDetector(model, correction=TorqueEstimator(**est), adapt=ADAPT,
                                                      kind="hybrid", reported_stiffness=BENCH_REPORTED),
    }
    return {k: round(streaming_step_us(d.fit([train]), rec, n), 1) for k, d in dets.items()}


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m learned.bench", __doc__)
    p.add_argument("--data", default=None, help="dataset folder (synthetic data if not given)")
    p.add_argument("--minutes", type=float, default=4.0, help="training data when synthetic [min]")
    p.add_argument("--epochs", type=int, default=30, help="training epochs")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default_threads if not given)")
    p.add_argument("--steps", type=int, default=5000, help="streaming steps to time")
    p.add_argument("--all", action="store_true", help="every architecture's parameters and step time")
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Train and time MAD-CNN; print and return the JSON object."""
    p = build_parser()
    args = p.parse_args(argv)
    if args.minutes <= 0 or args.epochs < 1 or args.steps < 1 or (args.threads is not None and args.threads < 1):
        p.error("--minutes, --epochs, --steps, --threads: expected positive values")
    from .detector import LearnedDetector
    from .models import MODEL_NAMES, build_model, count_parameters
    from .synthetic import synthetic_recording
    from .training import default_threads, torch_threads
    from .windows import make_windows

    if args.data is not None:
        from vsadyn import load_dataset

        train = list(load_dataset(args.data).select(split="train_collision"))
        source = f"dataset:{args.data}"
    else:
        half = args.minutes * 30.0
        train = [synthetic_recording(half, seed=1, name="bench_link1"),
                 synthetic_recording(half, seed=2, name="bench_link2")]
        source = "synthetic"
    test = synthetic_recording(20.0, seed=3, name="bench_test", n_joints=train[0].n_joints)
    threads = args.threads or default_threads()
    det = LearnedDetector("MAD-CNN", epochs=args.epochs, threads=threads, progress=args.progress)
    t0 = time.perf_counter()
    det.fit(train)
    train_s = time.perf_counter() - t0

    step_us = _step_us(det, test, args.steps)
    feats = det.scaler_.transform(det._raw(test))
    win = make_windows(feats, det.window_)
    reps = max(1, 200_000 // win.shape[0])
    big = np.concatenate([win] * reps)
    with torch_threads(threads), torch.inference_mode():
        x = torch.from_numpy(big)
        det._infer.probability_batch(x[:1000])
        t0 = time.perf_counter()
        for a in range(0, x.shape[0], det.score_batch):
            det._infer.probability_batch(x[a:a + det.score_batch])
        wps = x.shape[0] / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    det.score(test)
    score_wps = test.n_samples / (time.perf_counter() - t0)
    mob_us = _mob_step_us(args.steps)
    est_step_us = _estimator_step_us(threads, args.steps, args.progress)
    fm_steps = _free_motion_detectors_step_us(threads, args.steps)

    out = {
        "madcnn_params": det.n_parameters_,
        "madcnn_train_s": round(train_s, 2),
        "madcnn_train_windows": det.n_train_windows_,
        "madcnn_epochs": args.epochs,
        "madcnn_step_us": round(step_us, 1),
        "mob_step_us": round(mob_us, 1),
        "madcnn_step_vs_mob": round(step_us / mob_us, 2),
        "madcnn_windows_per_s": round(wps),
        "madcnn_score_samples_per_s": round(score_wps),
        "estimator_step_us": round(est_step_us, 1),
        **fm_steps,
        "data": source,
        "threads": threads,
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "machine": platform.machine(),
    }
    if args.all:
        small = [synthetic_recording(3.0, seed=5)]
        out["params"], out["step_us"] = {}, {}
        for name in MODEL_NAMES:
            if name == "Hybrid":
                out["params"][name] = count_parameters(build_model(name, n_channels=3))
                continue
            d = LearnedDetector(name, epochs=1, threads=threads).fit(small)
            out["params"][name] = d.n_parameters_
            out["step_us"][name] = round(_step_us(d, test, 2000), 1)
    print(json.dumps(out))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
