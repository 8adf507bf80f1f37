"""Any robot: the Franka Panda, simulated rigidly, identified from data, and watched by a momentum observer.

Shows that the identification and the observers work on any URDF arm, with
nothing of the DVSA simulator: the 7-DoF Panda of ``example-robot-data`` (the
two finger joints locked) is

1. simulated rigidly (Pinocchio's ABA, semi-implicit Euler with ``substeps``
   steps per 1 kHz sample, the torque held over the sample) with joint friction
   (`vsadyn.Friction`, Coulomb + viscous) and a computed-torque controller that
   follows a periodic sum of sines per joint (inside the joint limits, below a
   velocity bound) and knows only the nominal model;
2. measured with seeded white noise on ``q`` and on the joint torque ``tau_J``
   (the motor torque: the joints are rigid), with a causal velocity (backward
   difference of the measured ``q``, first-order low-pass at ``velocity_cutoff``);
3. identified (`identification.identify_rigid`: base parameters and per-joint
   Coulomb + viscous friction) from a collision-free excitation run, starting
   from a nominal model whose inertial parameters are the URDF's perturbed by up
   to +-30 % (seeded): neither the identification nor the observer sees the
   URDF's inertias;
4. run a second time with a constant force (world axes, at the ``panda_hand_tcp``
   frame) for ``--wrench-s`` seconds; the true external joint torque is
   ``J(q)^T f``. `observers.MomentumObserver` on the identified model (gain
   ``K_O`` per joint) estimates it from the measured recording.

The figure of merit, over the window ``W`` from the wrench's start plus the
observer's settling time ``5 / min(K_O)`` to its end::

    ext_torque_rel_error = || mean_W (r_k - tau_ext,k) || / || mean_W tau_ext,k ||

(the bias of the estimate relative to the torque, 2-norm over the joints);
``ext_torque_rms_rel_error`` is the per-sample version,
``sqrt(mean_W ||r_k - tau_ext,k||^2 / mean_W ||tau_ext,k||^2)``, which includes the
noise of the estimate.

Assumptions (this example's, not the library's): friction, noise levels and
gains are the constants of `PlantConfig`; no self-collision or contact model
other than the applied force.

Usage::

    python -m examples.panda [--seed 0] [--duration 30] [--out DIR] [--quick] [--no-progress]

The last line printed is a JSON object: ``ext_torque_rel_error`` and
``ext_torque_rms_rel_error`` (above), ``ext_torque_rel_error_nominal_model`` (the
same observer on the nominal model, without friction: what identification
buys), ``identification_rmse`` [N m] (RMS over the joints of the fit's residual
against the filtered torque) and its ``_per_joint`` list,
``validation_rmse_per_joint`` [N m] (prediction of the raw measured torque on
the collision-free start of the wrench run), ``base_parameter_rel_error`` and
``nominal_base_parameter_rel_error`` (against the URDF, which only this report
reads), ``condition_number``, ``n_joints``, ``n_base``, ``settling_s``, ``seconds``.
With ``--out DIR`` it also writes ``DIR/panda_observer.png`` (estimate and truth
per joint) and ``DIR/panda_summary.json`` (the same plus the identified model's
inertial parameters and friction).
"""

from __future__ import annotations

import importlib.metadata
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from identification import FilterSpec, identify_rigid
from identification.excitation import FourierTrajectory, random_fourier
from observers import MomentumObserver
from vsadyn import ArmModel, Recording
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.errors import ConfigError, DataFileError
from vsadyn.fileio import atomic_write_json
from vsadyn.model import Friction
from vsadyn.recording import velocity_alpha

__all__ = ["panda_urdf_path", "load_panda", "PlantConfig", "random_excitation", "Wrench", "simulate",
           "external_torque", "perturbed_model", "run_example", "build_parser", "run", "main"]

#: where ``example-robot-data`` installs the Panda's URDF, below its package root
PANDA_URDF = "share/example-robot-data/robots/panda_description/urdf/panda.urdf"
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
WRENCH_FRAME = "panda_hand_tcp"


def panda_urdf_path() -> Path:
    """The Panda URDF installed by the ``example-robot-data`` distribution.

    Raises
    ------
    DataFileError
        The distribution is not installed or has no Panda URDF.
    """
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        raise DataFileError("example-robot-data: not installed; pip install example-robot-data") from None
    for f in files:
        if str(f).endswith(PANDA_URDF):
            p = Path(f.locate())
            if p.is_file():
                return p
    raise DataFileError(f"example-robot-data: no file ending in {PANDA_URDF} among its installed files")


def load_panda() -> pin.Model:
    """The 7-DoF Panda arm: the URDF's model (no meshes) with the two finger joints locked at zero.

    Gravity is Pinocchio's default, (0, 0, -9.81) m/s^2 in the base frame.
    """
    full = pin.buildModelFromUrdf(str(panda_urdf_path()))
    lock = [full.getJointId(n) for n in FINGER_JOINTS]
    model = pin.buildReducedModel(full, lock, pin.neutral(full))
    model.name = "panda"
    return model


def perturbed_model(model: pin.Model, rel: float, seed: int) -> pin.Model:
    """A copy of ``model`` whose standard inertial parameters are each scaled by ``1 + U(-rel, rel)``.

    The nominal "CAD" model of this example: right kinematics, wrong inertias.
    """
    arm = ArmModel.from_pinocchio(model)
    rng = np.random.default_rng(seed)
    pi = arm.inertial_parameters()
    return arm.with_inertial_parameters(pi * (1.0 + rng.uniform(-rel, rel, pi.shape)), check=False).pin_model


@dataclass(frozen=True)
class PlantConfig:
    """The simulated plant, its sensors and its controller (this example's assumptions).

    Attributes
    ----------
    coulomb, viscous : tuple of float, length 7
        Joint friction fc [N m] and fv [N m s/rad] (the friction law of `vsadyn.friction_law`).
    v_smooth : float
        Smoothing velocity of the Coulomb term [rad/s].
    q_noise : float
        Standard deviation of the position noise [rad].
    tau_noise : float
        Standard deviation of the joint-torque noise [N m].
    velocity_cutoff : float
        Cut-off [Hz] of the causal first-order low-pass on the backward
        difference of the measured ``q`` that gives the measured ``dq``
        (0: the raw backward difference).
    kp, kd : float
        Computed-torque gains [1/s^2], [1/s].
    fs : float
        Sampling and control rate [Hz].
    substeps : int
        Integration steps per sample.
    """

    coulomb: tuple = (0.6, 0.6, 0.5, 0.5, 0.3, 0.3, 0.2)
    viscous: tuple = (0.30, 0.30, 0.20, 0.20, 0.10, 0.10, 0.05)
    v_smooth: float = 0.02
    q_noise: float = 1e-5
    tau_noise: float = 0.05
    velocity_cutoff: float = 50.0
    kp: float = 100.0
    kd: float = 20.0
    fs: float = 1000.0
    substeps: int = 5

    def friction(self, nj: int) -> Friction:
        if len(self.coulomb) != nj or len(self.viscous) != nj:
            raise ConfigError(f"friction: expected {nj} Coulomb and viscous values, got {len(self.coulomb)} "
                              f"and {len(self.viscous)}")
        return Friction(coulomb=np.array(self.coulomb, float), viscous=np.array(self.viscous, float),
                        stribeck=np.zeros(nj), v_stribeck=np.full(nj, 0.1), v_smooth=np.full(nj, self.v_smooth))


def random_excitation(model: pin.Model, seed: int, duration: float, period: float = 10.0, harmonics: int = 5,
                      amplitude: float = 0.8, v_max: float = 1.0, margin: float = 0.2) -> FourierTrajectory:
    """A random periodic excitation inside the joint limits (`identification.excitation.random_fourier`).

    Each joint's motion stays within ``amplitude`` [rad] of the middle of its
    range and ``margin`` [rad] inside its limits, and its speed below
    ``min(v_max, velocityLimit / 2)`` [rad/s]; the coefficients are seeded
    standard normal draws, the motion starts at rest.
    """
    nj = model.nv
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    center = 0.5 * (lo + hi)
    amp = np.minimum(amplitude, 0.5 * (hi - lo) - margin)
    if np.any(amp <= 0):
        raise ConfigError(f"excitation: the joint ranges {(hi - lo).tolist()} leave no room inside a margin "
                          f"of {margin} rad")
    vmax = np.minimum(v_max, 0.5 * np.asarray(model.velocityLimit))
    return random_fourier(np.random.default_rng(seed), 1.0 / period, harmonics, float(duration),
                          np.c_[center - amp, center + amp], vmax, np.full(nj, np.inf))


@dataclass(frozen=True)
class Wrench:
    """A constant force in world axes at a frame's origin, from ``t_on`` to ``t_off`` [s].

    Attributes
    ----------
    force : tuple of float, length 3
        [N], world axes.
    t_on, t_off : float
        [s].
    frame : str
        Frame of the model where it acts.
    """

    force: tuple = (10.0, -6.0, -12.0)
    t_on: float = 2.0
    t_off: float = 3.5
    frame: str = WRENCH_FRAME


def external_torque(model: pin.Model, data: Any, q: np.ndarray, frame_id: int, force: np.ndarray) -> np.ndarray:
    """``J(q)^T f``: joint torque [N m], shape (nj,), of a force ``f`` [N] (world axes) at a frame's origin."""
    J = pin.computeFrameJacobian(model, data, q, frame_id, pin.LOCAL_WORLD_ALIGNED)
    return J[:3].T @ np.asarray(force, dtype=np.float64)


def _joint_forces(model: pin.Model, data: Any, frame_id: int, force: np.ndarray) -> Any:
    """The force at the frame's origin as Pinocchio's per-joint ``fext`` (joint-local), after forward kinematics."""
    fext = pin.StdVec_Force()
    for _ in range(model.njoints):
        fext.append(pin.Force.Zero())
    frame = model.frames[frame_id]
    oMf = data.oMf[frame_id]
    f0 = pin.SE3(np.eye(3), oMf.translation).act(pin.Force(np.asarray(force, dtype=np.float64), np.zeros(3)))
    fext[frame.parentJoint] = data.oMi[frame.parentJoint].actInv(f0)
    return fext


def simulate(
    plant: pin.Model,
    controller: pin.Model,
    excitation: FourierTrajectory,
    duration: float,
    config: PlantConfig,
    seed: int,
    wrench: Wrench | None = None,
    name: str = "panda",
    progress: bool = False,
) -> Recording:
    """Simulate the rigid arm following ``excitation``; returns the measured `Recording` with its truth.

    Parameters
    ----------
    plant : pinocchio.Model
        The true link dynamics (with the joint friction of ``config``).
    controller : pinocchio.Model
        The model the computed-torque controller uses
        (``tau = RNEA(q_m, dq_m, ddq_r + kp (q_r - q_m) + kd (dq_r - dq_m))``, measured ``q_m``, ``dq_m``).
    excitation : FourierTrajectory
        The reference; the arm starts on it, at rest relative to it.
    duration : float
        [s].
    config : PlantConfig
    seed : int
        Seed of the sensor noise.
    wrench : Wrench, optional
        External force; ``label`` is 1 and ``tau_ext`` its joint torque while it acts.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    Recording
        ``q`` (measured), ``dq`` (causal: the low-passed backward difference of
        the measured ``q``, started at the reference's initial velocity, on which the arm starts),
        ``tau_J`` (motor torque plus noise), the reference, ``label``, ``tau_ext``,
        ``contact_link``, ``contact_force`` and the true ``q_true``, ``dq_true``.
    """
    fs, nsub = float(config.fs), int(config.substeps)
    n = int(round(duration * fs))
    nj = plant.nv
    if n < 2:
        raise ConfigError(f"duration: expected at least 2 samples at {fs} Hz, got {duration!r} s")
    h = 1.0 / (fs * nsub)
    rng = np.random.default_rng(seed)
    fr = config.friction(nj)
    pdata, cdata = plant.createData(), controller.createData()
    t = np.arange(n) / fs
    q_r, dq_r, ddq_r = excitation.evaluate(t)
    q, v = q_r[0].copy(), dq_r[0].copy()
    out = {k: np.zeros((n, nj)) for k in ("q", "dq", "tau", "q_true", "dq_true", "tau_ext")}
    label = np.zeros(n, np.int8)
    fid = plant.getFrameId(wrench.frame) if wrench is not None else -1
    if wrench is not None and fid >= plant.nframes:
        raise ConfigError(f"wrench.frame: expected a frame of the model, got {wrench.frame!r}")
    force = None if wrench is None else np.asarray(wrench.force, dtype=np.float64)
    q_prev = None
    dq_f = dq_r[0].copy()
    alpha = velocity_alpha(config.velocity_cutoff if config.velocity_cutoff > 0 else None, fs)
    steps = range(n)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=name, mininterval=1.0, leave=False)
    for k in steps:
        qm = q + config.q_noise * rng.standard_normal(nj)
        if q_prev is not None:
            dq_f = dq_f + alpha * ((qm - q_prev) * fs - dq_f)  # the law of vsadyn.recording.causal_velocity
        dqm = dq_f
        q_prev = qm
        a_cmd = ddq_r[k] + config.kp * (q_r[k] - qm) + config.kd * (dq_r[k] - dqm)
        tau = pin.rnea(controller, cdata, qm, dqm, a_cmd).copy()
        on = wrench is not None and wrench.t_on <= t[k] < wrench.t_off
        out["q"][k], out["dq"][k], out["tau"][k] = qm, dqm, tau
        out["q_true"][k], out["dq_true"][k] = q, v
        if on:
            label[k] = 1
            out["tau_ext"][k] = external_torque(plant, pdata, q, fid, force)
        for _ in range(nsub):
            u = tau - fr.torque(v)
            if on:
                pin.forwardKinematics(plant, pdata, q)
                pin.updateFramePlacement(plant, pdata, fid)
                acc = pin.aba(plant, pdata, q, v, u, _joint_forces(plant, pdata, fid, force))
            else:
                acc = pin.aba(plant, pdata, q, v, u)
            v = v + h * acc
            q = q + h * v
    tau_J = out["tau"] + config.tau_noise * rng.standard_normal((n, nj))
    return Recording(
        t=t, q=out["q"], dq=out["dq"], tau_J=tau_J, q_ref=q_r, dq_ref=dq_r, ddq_ref=ddq_r, label=label,
        contact_link=np.where(label == 1, plant.frames[fid].parentJoint - 1 if fid >= 0 else -1, -1),
        contact_force=label * (0.0 if force is None else float(np.linalg.norm(force))),
        tau_ext=out["tau_ext"], q_true=out["q_true"], dq_true=out["dq_true"], fs=fs,
        meta={"name": name, "robot": "panda", "seed": int(seed), "scenario": "wrench" if wrench else "excitation",
              "plant": {"q_noise": config.q_noise, "tau_noise": config.tau_noise, "substeps": nsub,
                        "velocity_cutoff": config.velocity_cutoff}},
    )


def run_example(
    seed: int = 0,
    duration: float = 30.0,
    quick: bool = False,
    gain: float = 50.0,
    wrench_s: float = 1.5,
    cutoff: float = 10.0,
    config: PlantConfig = PlantConfig(),
    progress: bool = False,
) -> tuple[dict, dict]:
    """Simulate, identify, observe; returns ``(summary, arrays)``.

    Parameters
    ----------
    seed : int
        Seed of the excitation, the nominal model's perturbation and the noise.
    duration : float
        Length of the identification (excitation) run [s]; ``quick`` caps it at 12 s.
    quick : bool
        Small scale (for tests): 12 s of excitation, a 4 s wrench run.
    gain : float
        Observer gain ``K_O`` [rad/s], every joint.
    wrench_s : float
        How long the force acts [s].
    cutoff : float
        Low-pass cut-off of the identification's offline processing [Hz]; the
        measured torque gets the same zero-phase filter as the positions (the
        controller feeds the measurement noise back into the torque, whose
        content above the cut-off the filtered acceleration cannot explain).
    config : PlantConfig
    progress : bool

    Returns
    -------
    summary : dict
        JSON-serialisable results (see the module docstring).
    arrays : dict
        ``t``, ``r`` (estimate), ``tau_ext`` (truth), ``window`` (bool), ``label`` of the
        wrench run; ``identified``/``urdf``/``nominal`` inertial parameters; ``result``
        (the `RigidIdentification`).
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ConfigError(f"duration: expected a positive length [s], got {duration!r}")
    if not (np.isfinite(gain) and gain > 0):
        raise ConfigError(f"gain: expected a positive observer gain [rad/s], got {gain!r}")
    if not (np.isfinite(wrench_s) and wrench_s > 0):
        raise ConfigError(f"wrench_s: expected a positive duration [s], got {wrench_s!r}")
    settling = 5.0 / gain
    if (wrench_s - settling) * config.fs < 10:
        raise ConfigError(f"wrench_s: {wrench_s} s leaves no window after the observer's settling time "
                          f"{settling:.3f} s (5 / gain); expected at least 10 samples more")
    t0 = time.perf_counter()
    truth = load_panda()
    nj = truth.nv
    nominal = perturbed_model(truth, 0.3, seed)
    ex_s = min(duration, 12.0) if quick else float(duration)
    t_on = 2.0
    wrench = Wrench(t_on=t_on, t_off=t_on + wrench_s)
    run_s = t_on + wrench_s + 1.0

    excitation = random_excitation(truth, seed, ex_s)
    rec_id = simulate(truth, nominal, excitation, ex_s, config, seed + 1, name="excitation", progress=progress)
    t1 = time.perf_counter()
    res = identify_rigid(rec_id, nominal, v_smooth=config.v_smooth, filter_spec=FilterSpec(cutoff=cutoff, filter_torque=True))
    t2 = time.perf_counter()

    motion = random_excitation(truth, seed + 100, run_s, v_max=0.5)
    rec_w = simulate(truth, nominal, motion, run_s, config, seed + 2, wrench=wrench, name="wrench", progress=progress)
    val = res.validate(rec_w.slice(0, int(round((t_on - 0.1) * config.fs))))
    obs = MomentumObserver(res.model, gains=gain, fs=rec_w.fs)
    r = obs.residual(rec_w)
    r_nom = MomentumObserver(nominal, gains=gain, fs=rec_w.fs).residual(rec_w)
    t3 = time.perf_counter()

    window = (rec_w.t >= wrench.t_on + settling) & (rec_w.t < wrench.t_off)
    true_mean = rec_w.tau_ext[window].mean(axis=0)
    est_mean = r[window].mean(axis=0)
    rel = float(np.linalg.norm(est_mean - true_mean) / np.linalg.norm(true_mean))
    rel_nom = float(np.linalg.norm(r_nom[window].mean(axis=0) - true_mean) / np.linalg.norm(true_mean))
    rms_rel = float(np.sqrt(np.mean(np.sum((r[window] - rec_w.tau_ext[window]) ** 2, axis=1))
                            / np.mean(np.sum(rec_w.tau_ext[window] ** 2, axis=1))))
    arm_truth = ArmModel.from_pinocchio(truth)
    bp = res.base
    beta_true = bp.beta(arm_truth.inertial_parameters())
    beta_nom = bp.beta(ArmModel.from_pinocchio(nominal).inertial_parameters())
    fr_true = config.friction(nj)
    summary = {
        "robot": "panda",
        "n_joints": int(nj),
        "n_base": int(bp.n_base),
        "seed": int(seed),
        "quick": bool(quick),
        "excitation_s": float(ex_s),
        "wrench_s": float(wrench_s),
        "wrench_force_N": list(wrench.force),
        "wrench_frame": wrench.frame,
        "gain": float(gain),
        "settling_s": float(settling),
        "window_samples": int(np.count_nonzero(window)),
        "ext_torque_rel_error": rel,
        "ext_torque_rms_rel_error": rms_rel,
        "ext_torque_rel_error_nominal_model": rel_nom,
        "tau_ext_true_mean": true_mean.tolist(),
        "tau_ext_estimated_mean": est_mean.tolist(),
        "identification_rmse": float(np.sqrt(np.mean(np.square(res.info["rmse"])))),
        "identification_rmse_per_joint": res.info["rmse"],
        "validation_rmse_per_joint": val["rmse"],
        "tau_noise": float(config.tau_noise),
        "condition_number": float(res.info["condition_number"]),
        "base_parameter_rel_error": float(np.linalg.norm(res.beta - beta_true) / np.linalg.norm(beta_true)),
        "nominal_base_parameter_rel_error": float(np.linalg.norm(beta_nom - beta_true) / np.linalg.norm(beta_true)),
        "coulomb_identified": res.friction.coulomb.tolist(),
        "coulomb_true": fr_true.coulomb.tolist(),
        "viscous_identified": res.friction.viscous.tolist(),
        "viscous_true": fr_true.viscous.tolist(),
        "seconds": {"simulate_excitation": round(t1 - t0, 2), "identify": round(t2 - t1, 2),
                    "simulate_wrench_and_observe": round(t3 - t2, 2), "total": round(t3 - t0, 2)},
    }
    arrays = {"t": rec_w.t, "r": r, "tau_ext": rec_w.tau_ext, "window": window, "label": rec_w.label,
              "identified": res.model.inertial_parameters(), "urdf": arm_truth.inertial_parameters(),
              "nominal": ArmModel.from_pinocchio(nominal).inertial_parameters(), "result": res}
    return summary, arrays


def format_table(summary: dict) -> str:
    """Per joint: true and estimated mean external torque over the window [N m]."""
    head = f"{'joint':>5s} {'true [N m]':>11s} {'estimated':>11s} {'error':>9s}"
    lines = [head, "-" * len(head)]
    for j, (a, b) in enumerate(zip(summary["tau_ext_true_mean"], summary["tau_ext_estimated_mean"])):
        lines.append(f"{j + 1:5d} {a:11.4f} {b:11.4f} {b - a:9.4f}")
    lines.append(f"ext_torque_rel_error = ||mean(r - tau_ext)|| / ||mean(tau_ext)|| over the window "
                 f"= {100 * summary['ext_torque_rel_error']:.3f} %")
    return "\n".join(lines)


def write_figure(path: Path, arrays: dict, summary: dict) -> Path:
    """Estimate and truth per joint, the averaging window shaded; written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vsadyn.fileio import atomic_write

    t, r, te, w = arrays["t"], arrays["r"], arrays["tau_ext"], arrays["window"]
    nj = r.shape[1]
    fig, axes = plt.subplots(nj, 1, figsize=(8, 1.5 * nj + 1), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, r[:, j], "C0", lw=0.6, label="momentum observer (identified model)")
        ax.plot(t, te[:, j], "k", lw=1.2, zorder=3, label="true J^T f")
        ax.axvspan(t[w][0], t[w][-1], color="C1", alpha=0.15, lw=0)
        ax.set_ylabel(f"joint {j + 1}\n[N m]")
    axes[0].legend(loc="upper left", fontsize=8, ncol=2)
    axes[0].set_title(f"Panda, identified model: ext_torque_rel_error {100 * summary['ext_torque_rel_error']:.2f} %")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    try:
        atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    finally:
        plt.close(fig)
    return path


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m examples.panda", __doc__)
    p.add_argument("--seed", type=int, default=0, help="seed of the excitation, the nominal model and the noise")
    p.add_argument("--duration", type=float, default=30.0, help="identification (excitation) run [s]")
    p.add_argument("--wrench-s", type=float, default=1.5, help="how long the external force acts [s]")
    p.add_argument("--gain", type=float, default=50.0, help="momentum observer gain K_O [rad/s]")
    p.add_argument("--cutoff", type=float, default=10.0,
                   help="identification low-pass cut-off of positions and torques [Hz]")
    p.add_argument("--quick", action="store_true", help="small scale: 12 s of excitation (tests)")
    p.add_argument("--out", default=None, help="folder for panda_observer.png and panda_summary.json")
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict:
    """The command's work: parse ``argv``, run the example, print the table and the JSON line; returns the summary."""
    args = build_parser().parse_args(argv)
    summary, arrays = run_example(seed=args.seed, duration=args.duration, quick=args.quick, gain=args.gain,
                                  wrench_s=args.wrench_s, cutoff=args.cutoff, progress=args.progress)
    print(format_table(summary))
    if args.out is not None:
        out = Path(args.out)
        fig = write_figure(out / "panda_observer.png", arrays, summary)
        full = {**summary, "identified_inertial_parameters": arrays["identified"].tolist(),
                "nominal_inertial_parameters": arrays["nominal"].tolist(),
                "identified_link_friction": arrays["result"].model.link_friction.to_dict()}
        js = atomic_write_json(out / "panda_summary.json", full)
        print(f"wrote {fig} and {js}")
    print(json.dumps(summary))
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
