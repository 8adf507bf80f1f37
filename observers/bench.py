"""Benchmark of one streaming step of the observer detectors (both joints, one core).

Run ``python -m observers.bench [--steps 20000] [--repeats 5]``. The last line
printed is a JSON object with, in microseconds per sample (best of the repeats):

- ``mob_step_us``: `MomentumObserverDetector` (link side, constant threshold);
- ``kf_step_us``: `KalmanObserverDetector` (link side, constant threshold, fast path);

- ``adaptive_step_us``: `AdaptiveResidualDetector` (momentum observer, online
  compensation of offset, friction, spring and every link's gravity columns,
  constant threshold); ``adaptive_state_step_us`` with the state-dependent
  threshold;
- ``kf_bias_step_us``: `BiasKalmanDetector`;

and, for information, the dynamic-threshold, motor-side and filterpy variants
and the batch scoring rate (samples per second).

The input is a synthetic, collision-free recording of the benchmark's own
planar two-link arm (`bench_arm`: a URDF written here, with stated actuator
values that matter only for timing; smooth joint motion, joint torque from
inverse dynamics plus noise), so the benchmark needs nothing but the package.
The detectors are given a reported stiffness table that differs from the
model's, so the per-level rescaling of tau_J is part of the measured step (as
with an identified model).
"""

from __future__ import annotations

import json
import os
import time
from typing import Any, Sequence

import numpy as np

from vsadyn.cli import ArgumentParser, run_command

__all__ = ["bench_arm", "synthetic_recording", "time_stream", "run", "main"]

_URDF = """<?xml version="1.0"?>
<robot name="bench_2r">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3.2" upper="3.2" effort="50" velocity="6"/></joint>
  <link name="l1"><inertial><origin xyz="0.15 0 0"/><mass value="1.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-3.2" upper="3.2" effort="30" velocity="6"/></joint>
  <link name="l2"><inertial><origin xyz="0.12 0 0"/><mass value="1.0"/>
    <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial></link>
</robot>
"""

#: the bench arm's spring table [N m/rad] and the (different) table its torque report uses
BENCH_STIFFNESS = np.array([[60.0, 140.0, 300.0, 600.0], [40.0, 95.0, 200.0, 400.0]])
BENCH_REPORTED = BENCH_STIFFNESS * np.array([[1.03], [0.975]])
#: the adaptive detector's compensation terms in the benchmark (the studies' set for a dynamic model)
ADAPT = ("offset", "coulomb", "viscous", "spring", "gravity")


def bench_arm():
    """The benchmark's planar two-link arm with series springs (its numbers only matter for timing)."""
    from vsadyn import ArmModel

    fr = {"coulomb": [0.4, 0.3], "viscous": [0.3, 0.2], "stribeck": [0.2, 0.1], "v_stribeck": [0.1, 0.1],
          "v_smooth": [0.01, 0.01]}
    return ArmModel.from_urdf(_URDF, gravity=[0.0, -9.81, 0.0], name="bench", rotor_inertia=[0.06, 0.035],
                              stiffness_table=BENCH_STIFFNESS, motor_friction=fr,
                              link_friction={"coulomb": [0.03, 0.02], "viscous": [0.01, 0.008]})


def synthetic_recording(n: int, seed: int = 0, fs: float = 1000.0):
    """A collision-free two-link recording of ``n`` samples (smooth motion, torque from inverse dynamics)."""
    from vsadyn import Recording

    model = bench_arm()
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
    tau = model.inverse_dynamics(q, dq, ddq) + model.link_friction.torque(dq)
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


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m observers.bench", __doc__)
    p.add_argument("--steps", type=int, default=20000, help="streaming steps to time")
    p.add_argument("--repeats", type=int, default=5, help="passes per detector (the best is kept)")
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the benchmark; returns the JSON object it prints last."""
    args = build_parser().parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        build_parser().error("--steps and --repeats: expected positive integers")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from .adaptive import AdaptiveResidualDetector
    from .bias_kalman import BiasKalmanDetector
    from .detectors import KalmanObserverDetector, MomentumObserverDetector

    model = bench_arm()
    kw = {"reported_stiffness": BENCH_REPORTED}
    train = synthetic_recording(20000, seed=1)
    rec = synthetic_recording(args.steps, seed=2)
    samples = list(rec.samples())
    dets = {
        "mob_step_us": MomentumObserverDetector(model, **kw),
        "kf_step_us": KalmanObserverDetector(model, **kw),
        "mob_dynamic_step_us": MomentumObserverDetector(model, threshold="dynamic", **kw),
        "kf_dynamic_step_us": KalmanObserverDetector(model, threshold="dynamic", **kw),
        "mob_motor_step_us": MomentumObserverDetector(model, side="motor"),
        "kf_filterpy_step_us": KalmanObserverDetector(model, implementation="filterpy", **kw),
        "adaptive_step_us": AdaptiveResidualDetector(model, adapt=ADAPT, **kw),
        "adaptive_state_step_us": AdaptiveResidualDetector(model, adapt=ADAPT, threshold="dynamic", **kw),
        "kf_bias_step_us": BiasKalmanDetector(model, **kw),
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


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
