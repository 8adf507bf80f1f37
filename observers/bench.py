"""Benchmark of one streaming step of the observer detectors (both joints, one core).

Run ``python -m observers.bench [--steps 20000] [--repeats 5]``. The last line
printed is a JSON object with, in microseconds per sample (best of the repeats):

- ``mob_step_us``: `MomentumObserverDetector` (link side, constant threshold);
- ``kf_step_us``: `KalmanObserverDetector` (link side, constant threshold, fast path);

and, for information, the dynamic-threshold, motor-side and filterpy variants
and the batch scoring rate (samples per second).

The input is a synthetic, collision-free recording of the nominal arm (smooth
joint motion, joint torque from inverse dynamics plus noise), so the benchmark
needs nothing but the package. The detectors use the "true" plant model, whose
stiffness table differs from the data sheet, so the per-level rescaling of
tau_J is part of the measured step (as with an identified model).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def synthetic_recording(n: int, seed: int = 0, fs: float = 1000.0):
    """A collision-free two-link recording of ``n`` samples (smooth motion, torque from inverse dynamics)."""
    from vsadyn import ArmModel, Recording

    model = ArmModel.nominal()
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    w = np.array([[0.7, 1.3], [1.1, 0.5]])
    ph = rng.uniform(0, 2 * np.pi, (2, 2))
    amp = np.array([0.8, 0.6])
    q = np.zeros((n, 2))
    dq = np.zeros((n, 2))
    ddq = np.zeros((n, 2))
    for j in range(2):
        for i in range(2):
            arg = w[j, i] * t + ph[j, i]
            q[:, j] += amp[j] / 2 * np.sin(arg)
            dq[:, j] += amp[j] / 2 * w[j, i] * np.cos(arg)
            ddq[:, j] -= amp[j] / 2 * w[j, i] ** 2 * np.sin(arg)
    tau = np.array([model.rnea(q[k], dq[k], ddq[k]) for k in range(n)]) + model.link_friction.torque(dq)
    tau_J = tau + 0.03 * rng.standard_normal((n, 2))
    theta = q + tau_J / model.stiffness_table[:, -1]
    return Recording(
        t=t, q=q, dq=dq + 1e-3 * rng.standard_normal((n, 2)), theta=theta, dtheta=dq.copy(), tau_J=tau_J,
        tau_m=tau_J + model.motor_friction.torque(dq), q_ref=q, dq_ref=dq, ddq_ref=ddq,
        stiffness_level=np.full((n, 2), 4, dtype=np.int8), label=np.zeros(n, dtype=np.int8),
        meta={"name": "bench"}, fs=fs,
    )


def time_stream(det, samples, repeats: int) -> float:
    """Best time per `step` [us] over ``repeats`` passes through ``samples``."""
    best = float("inf")
    for _ in range(repeats):
        s = det.stream()
        step = s.step
        t0 = time.perf_counter()
        for x in samples:
            step(x)
        best = min(best, (time.perf_counter() - t0) / len(samples))
    return best * 1e6


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from vsadyn import ArmModel

    from .detectors import KalmanObserverDetector, MomentumObserverDetector

    model = ArmModel.true_plant()
    train = synthetic_recording(20000, seed=1)
    rec = synthetic_recording(args.steps, seed=2)
    samples = list(rec.samples())
    dets = {
        "mob_step_us": MomentumObserverDetector(model),
        "kf_step_us": KalmanObserverDetector(model),
        "mob_dynamic_step_us": MomentumObserverDetector(model, threshold="dynamic"),
        "kf_dynamic_step_us": KalmanObserverDetector(model, threshold="dynamic"),
        "mob_motor_step_us": MomentumObserverDetector(model, side="motor"),
        "kf_filterpy_step_us": KalmanObserverDetector(model, implementation="filterpy"),
    }
    out: dict = {}
    for key, det in dets.items():
        det.fit([train])
        reps = 1 if "filterpy" in key else args.repeats
        sub = samples[: min(len(samples), 5000)] if "filterpy" in key else samples
        out[key] = round(time_stream(det, sub, reps), 3)
        print(f"{key:24s} {out[key]:8.2f} us/step")
    big = synthetic_recording(200000, seed=3)
    for key, det in (("mob_batch_samples_per_s", dets["mob_step_us"]), ("kf_batch_samples_per_s", dets["kf_step_us"])):
        t0 = time.perf_counter()
        det.score(big)
        out[key] = round(big.n_samples / (time.perf_counter() - t0))
        print(f"{key:24s} {out[key]:10.0f} samples/s")
    out["steps"] = args.steps
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
