"""Speed of MAD-CNN on this machine: training, one streaming step, batch inference.

Usage::

    python -m learned.bench [--data DIR] [--minutes 4] [--epochs 30] [--all]

Training uses the paper's settings (Adam 1e-3, batch 1000, 30 epochs) on
``--minutes`` of level-4 collision data at 1 kHz: the dataset's
``train_collision`` split when ``--data`` is given, otherwise synthetic
recordings of the same size (`learned.synthetic`; the defaults are the paper's
240 k windows); the JSON says which, and ``threads`` the torch threads
(``--threads``, else `learned.training.default_threads`). ``madcnn_train_s``
is the training's wall time, ``madcnn_train_cpu_s`` the CPU time of the
process's threads over it (on a machine shared with other jobs the wall time
grows with their load, the CPU time much less). The roofline of that training:
``madcnn_flops_per_epoch`` is one epoch's floating-point operations, forward and
backward (`learned.training.epoch_flops`: every matrix product of the steps as
`torch.utils.flop_counter.FlopCounterMode` counts them, the banded convolutions'
zeros included; element-wise work not counted), ``madcnn_train_gflops`` the rate
reached (those FLOPs of every epoch over ``madcnn_train_s``;
``madcnn_train_gflops_per_cpu_s`` over the CPU time), ``madcnn_gemm_gflops`` the
rate of a step's own matrix products replayed alone
(`learned.training.step_gemm_gflops`) and ``peak_gflops`` the machine's measured
peak for that kernel, a large float32 matrix product
(`learned.training.matmul_gflops`), all with ``madcnn_train_threads`` threads.
``madcnn_step_us`` is the mean
time of one ``stream().step`` (the incremental network, `learned.incremental`)
on one torch thread; ``mob_step_us`` that of
`observers.MomentumObserverDetector` on `observers.bench`'s arm in the same
run, and ``madcnn_step_vs_mob`` their ratio. Batch scoring (`_batch_scoring`,
on the paper-scale test split below, best of three, ``score_threads`` threads
of the float32 forms, `LearnedDetector.threads`' default):
``madcnn_score_samples_per_s`` is ``score`` of a recording, the default float32
batch form of the incremental network, in scored samples (each one window) per
second, and ``madcnn_score_f64_samples_per_s`` the exact float64 form
(``precision="float64"``) in the same run, ``madcnn_score_f32_vs_f64`` their
ratio (``..._per_cpu_s`` and ``..._cpu``: per second of the process's CPU
time, less sensitive to other jobs' load; ``madcnn_score_samples_per_s_cpus``:
with every CPU);
``madcnn_windows_per_s`` is ``score_windows`` on ready-made windows (the
float32 window form), ``madcnn_windows_torch_per_s`` the float32 PyTorch form
of `learned.inference` on the same windows, ``madcnn_windows_vs_torch`` their
ratio (the forms compared are timed in turn, so that they see the same load).
The **paper-scale test split** is synthetic recordings of 60 s at 1 kHz
with collisions until there are 510 (``madcnn_split_collisions``,
``madcnn_split_samples``); on it, against the float64 stream (the exact batch
form, equal to it bit for bit): ``madcnn_max_prob_diff``, the largest
difference of the float32 probability; ``madcnn_tie_share`` (and
``madcnn_tie_samples``), the share of samples whose exact probability lies
within ``madcnn_tie_tol`` (`learned.incremental.TIE_TOL`) of the threshold;
``madcnn_f32_decisions_differ_outside_ties``, samples outside ties where the
float32 decision differs from the stream's (0 expected), and
``madcnn_score_decisions_differ``, samples where ``predict`` (ties made exact)
differs from the stream (0 expected). ``--all``
adds parameter counts and step times of every architecture.
``estimator_step_us`` is the mean time of one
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
from collections.abc import Sequence
from typing import Any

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
    from observers.bench import BENCH_REPORTED, bench_arm
    from observers.bench import synthetic_recording as arm_recording

    det = MomentumObserverDetector(bench_arm(), reported_stiffness=BENCH_REPORTED).fit([arm_recording(4000, seed=1)])
    return _step_us(det, arm_recording(max(n, 400), seed=2), n)


def _free_motion_detectors_step_us(threads: int, n: int) -> dict[str, float]:
    """Step times [us] of FM-Net and PI-Hybrid on `observers.bench`'s two-link arm (collision-free data)."""
    from observers import AdaptiveResidualDetector
    from observers.bench import ADAPT, BENCH_REPORTED, bench_arm
    from observers.bench import synthetic_recording as arm_recording

    from .estimator import TorqueEstimator

    model = bench_arm()
    train, rec = arm_recording(20000, seed=1), arm_recording(max(n, 400), seed=2)
    est = {"spacing_s": 0.005, "threads": threads, "epochs": 5}
    dets = {
        "fm_net_step_us": AdaptiveResidualDetector("tau_J", correction=TorqueEstimator(**est), adapt=(),
                                                   kind="learned"),
        "pi_hybrid_step_us": AdaptiveResidualDetector(model, correction=TorqueEstimator(**est), adapt=ADAPT,
                                                      kind="hybrid", reported_stiffness=BENCH_REPORTED),
    }
    return {k: round(streaming_step_us(d.fit([train]), rec, n), 1) for k, d in dets.items()}


#: collisions of the paper's test split (the published protocol's level-4 test set)
PAPER_TEST_COLLISIONS = 510


def _paper_test_split(n_joints: int, collisions: int = PAPER_TEST_COLLISIONS) -> list:
    """Synthetic test recordings of 60 s at 1 kHz (2.5 collisions per s) until they hold ``collisions``."""
    from .synthetic import synthetic_recording

    out: list = []
    while sum(r.n_events for r in out) < collisions:
        out.append(synthetic_recording(60.0, seed=300 + len(out), n_joints=n_joints, event_rate=2.5,
                                       name=f"bench_split{len(out)}"))
    return out


def _best_rates(fns: dict[str, Any], n: int, reps: int = 3) -> dict[str, tuple[float, float]]:
    """Per key, ``n`` over the best wall and the best CPU time of ``reps`` calls of ``fns[key]`` (after one
    warm-up call each); the calls are interleaved (one of each in turn), so that every form sees the same
    load of a shared machine."""
    for fn in fns.values():
        fn()
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(reps):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return {k: (n / min(wall[k]), n / max(min(cpu[k]), 1e-9)) for k in fns}


def _batch_scoring(det: Any, threads: int) -> dict[str, Any]:
    """Batch scoring speeds and the float32 form's agreement with the stream (module docstring)."""
    import copy

    from .incremental import TIE_TOL
    from .training import torch_threads
    from .windows import make_windows

    split = _paper_test_split(det.n_joints_)
    n = sum(r.n_samples for r in split)
    inc = det._incremental
    thr = float(det.threshold)
    d32, ties, raw_off, dec_off = 0.0, 0, 0, 0
    for r in split:
        feats = det._normalised(r, det._checked_raw(r, det.window_))
        p64 = det.score(r, precision="float64")  # the stream's probabilities, bit for bit
        p32 = inc.probability_batch32(feats)  # before the ties are made exact
        tie = np.abs(p64 - thr) < TIE_TOL
        d32 = max(d32, float(np.abs(p32 - p64).max()))
        ties += int(tie.sum())
        raw_off += int(((p32 > thr) != (p64 > thr))[~tie].sum())
        dec_off += int((det.predict(r) != (p64 > thr)).sum())

    def score_all(precision: str, on: Any = det) -> None:
        for r in split:
            on.score(r, precision=precision)

    every = copy.copy(det)
    every.threads = os.cpu_count() or 1
    rates = _best_rates({"f32": lambda: score_all("float32"), "f64": lambda: score_all("float64"),
                         "cpus": lambda: score_all("float32", every)}, n)
    (f32, f32_cpu), (f64, f64_cpu), f32_cpus = rates["f32"], rates["f64"], rates["cpus"][0]
    rec = split[0]
    win = make_windows(det._normalised(rec, det._checked_raw(rec, det.window_)), det.window_)
    with torch_threads(threads), torch.inference_mode():
        x = torch.from_numpy(win)

        def torch_form() -> None:
            for a in range(0, x.shape[0], det.score_batch):
                det._infer.probability_batch(x[a:a + det.score_batch])

        rates = _best_rates({"numba": lambda: det.score_windows(win), "torch": torch_form}, win.shape[0])
    wps, torch_wps = rates["numba"][0], rates["torch"][0]
    from .detector import _score_threads

    return {
        "madcnn_windows_per_s": round(wps),
        "madcnn_windows_torch_per_s": round(torch_wps),
        "madcnn_windows_vs_torch": round(wps / torch_wps, 2),
        "madcnn_score_samples_per_s": round(f32),
        "madcnn_score_f64_samples_per_s": round(f64),
        "madcnn_score_f32_vs_f64": round(f32 / f64, 2),
        "madcnn_score_f32_vs_f64_cpu": round(f32_cpu / f64_cpu, 2),
        "madcnn_score_samples_per_cpu_s": round(f32_cpu),
        "madcnn_score_f64_samples_per_cpu_s": round(f64_cpu),
        "madcnn_score_samples_per_s_cpus": round(f32_cpus),
        "score_threads": _score_threads(det.threads),
        "madcnn_split_samples": n,
        "madcnn_split_collisions": int(sum(r.n_events for r in split)),
        "madcnn_max_prob_diff": float(f"{d32:.3g}"),
        "madcnn_tie_tol": TIE_TOL,
        "madcnn_tie_samples": ties,
        "madcnn_tie_share": float(f"{ties / n:.3g}"),
        "madcnn_f32_decisions_differ_outside_ties": raw_off,
        "madcnn_score_decisions_differ": dec_off,
    }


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
    from .training import default_threads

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
    t0, c0 = time.perf_counter(), time.process_time()
    det.fit(train)
    train_s, train_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    from .training import epoch_flops, matmul_gflops, step_gemm_gflops

    x_shape = (det.n_joints_ * len(det.input_channels), det.window_.n_points)
    flops = epoch_flops(det.net_, det.n_train_windows_, det.batch_size, x_shape)
    roofline = {
        "madcnn_flops_per_epoch": flops,
        "madcnn_train_gflops": round(flops * args.epochs / train_s / 1e9, 2),
        "madcnn_train_gflops_per_cpu_s": round(flops * args.epochs / max(train_cpu_s, 1e-9) / 1e9, 2),
        "madcnn_gemm_gflops": round(step_gemm_gflops(det.net_, det.batch_size, x_shape, threads), 2),
        "peak_gflops": round(matmul_gflops(threads), 2),
        "madcnn_train_threads": threads,
    }

    step_us = _step_us(det, test, args.steps)
    scoring = _batch_scoring(det, threads)
    mob_us = _mob_step_us(args.steps)
    est_step_us = _estimator_step_us(threads, args.steps, args.progress)
    fm_steps = _free_motion_detectors_step_us(threads, args.steps)

    out = {
        "madcnn_params": det.n_parameters_,
        "madcnn_train_s": round(train_s, 2),
        "madcnn_train_cpu_s": round(train_cpu_s, 2),
        "madcnn_train_windows": det.n_train_windows_,
        "madcnn_epochs": args.epochs,
        **roofline,
        "madcnn_step_us": round(step_us, 1),
        "mob_step_us": round(mob_us, 1),
        "madcnn_step_vs_mob": round(step_us / mob_us, 2),
        **scoring,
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
