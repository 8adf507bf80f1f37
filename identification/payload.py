"""The payload from a short static routine: the alternative to declaring it.

The routine (e.g. `vsadyn.sim.payload_routine` in the simulator, or the same
motion on a real arm) holds the arm at rest at a few poses, each reached once
from each side. At rest the measured joint torque is the gravity torque, plus
what friction and hysteresis hold after the last move; that remainder changes
sign with the direction of approach, so the mean of the two arrivals at a pose
cancels it to first order. With the model's own gravity ``g(q)`` (the arm
without payload), the rest of the torque is the payload's, linear in its mass
and first moment ``phi = (m, m c_x, m c_y, m c_z)``::

    tau(q) - g(q) = Y_p(q) phi

``Y_p`` are the four columns of Pinocchio's joint torque regressor at rest
(``q' = q'' = 0``) that belong to the payload's link: the mass and first
moment of that link's body. Least squares over the poses gives ``phi``, and
``c = (m c) / m``.

**Tare.** Given the same routine run without the payload (``tare``), its
torques at the same poses take the place of the model's ``g(q)``: whatever
the model misses and the payload does not change (a cable's pull, sensor
offsets, the model's own gravity error) then cancels, and the model is needed
only for its kinematics (``Y_p``) and for the small step between the two
rests: the loaded link sags on its springs (about ``tau / K``), so the tare's
torque is carried to the loaded rest by ``g(q) - g(q_tare)``. A component no pose excites (``m c_z`` of a planar arm
moving in its own plane: gravity never acts along the joint axes) is not
identifiable: it is set to 0 and named in `PayloadFit.unidentified`.

Functions: `static_poses` (the rest windows of recordings, averaged per pose),
`fit_payload` (the fit with its statistics), `identify_payload` (the `vsadyn.Payload`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from vsadyn.detector import as_recording_list
from vsadyn.errors import ConfigError, DimensionError, SignalError, TrainingDataError
from vsadyn.model import ArmModel
from vsadyn.payload import Payload
from vsadyn.recording import Recording

from .lsq import ols

__all__ = ["StaticPoses", "PayloadFit", "static_poses", "fit_payload", "identify_payload", "PAYLOAD_COMPONENTS"]

#: the payload's parameters in the order of ``PayloadFit.phi``
PAYLOAD_COMPONENTS = ("m", "m c_x", "m c_y", "m c_z")
#: a regressor column whose norm is below this share of the largest is not excited by any pose
UNEXCITED = 1e-9


@dataclass(frozen=True)
class StaticPoses:
    """The rest windows of a static routine, averaged per pose.

    Parameters
    ----------
    q : ndarray, shape (P, nj)
        Mean link angle of each pose [rad].
    tau : ndarray, shape (P, nj)
        Mean measured torque over the pose's windows [N m] (the two approaches averaged).
    n_windows : ndarray of int, shape (P,)
        Rest windows averaged into each pose (2 for a pose reached from both sides).
    spread : ndarray, shape (P, nj)
        Half the range of the windows' torques at each pose [N m]: what friction and
        hysteresis held after the moves (0 for a pose seen once).
    """

    q: np.ndarray
    tau: np.ndarray
    n_windows: np.ndarray
    spread: np.ndarray

    @property
    def n_poses(self) -> int:
        return int(self.q.shape[0])


@dataclass(frozen=True)
class PayloadFit:
    """Result of `fit_payload`.

    Parameters
    ----------
    payload : vsadyn.Payload
    phi : ndarray, shape (4,)
        ``(m, m c_x, m c_y, m c_z)`` [kg, kg m] (0 where unidentified).
    std : ndarray, shape (4,)
        Their standard deviations from the least-squares residual (0 where unidentified).
    unidentified : tuple of str
        Components of `PAYLOAD_COMPONENTS` that no pose excites.
    residual_rms : ndarray, shape (nj,)
        RMS of the fit's torque residual per joint [N m].
    poses : StaticPoses
    info : dict
        The fit's condition number and the number of equations.
    """

    payload: Payload
    phi: np.ndarray
    std: np.ndarray
    unidentified: tuple
    residual_rms: np.ndarray
    poses: StaticPoses
    info: dict = field(default_factory=dict)


def _rest_mask(rec: Recording, v_tol: float) -> np.ndarray:
    """Where the arm is at rest: the reference standing still where it is logged, else ``|q'| <= v_tol``."""
    if rec.dq_ref is not None:
        ok = np.all(np.abs(rec.dq_ref) <= v_tol, axis=1)
        if rec.ddq_ref is not None:
            ok &= np.all(np.abs(rec.ddq_ref) <= 10.0 * v_tol, axis=1)
        return ok
    return np.all(np.abs(rec.dq) <= v_tol, axis=1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[False], mask, [False]])
    e = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(e[::2].tolist(), e[1::2].tolist()))


def _torque(rec: Recording, signal: str, model: ArmModel, reported: np.ndarray | None) -> np.ndarray:
    tau = rec.signal(signal)
    if reported is None:
        return tau
    if rec.stiffness_level is None:
        raise SignalError(f"recording {rec.meta.get('name', '?')!r}: reported_stiffness needs stiffness_level")
    lv = rec.stiffness_level.astype(np.int64) - 1
    j = np.arange(rec.n_joints)[None, :]
    return tau * (model.stiffness_table[j, lv] / reported[j, lv])


def static_poses(
    recordings: Recording | Sequence[Recording],
    model: ArmModel | Any = None,
    *,
    torque: str = "tau_J",
    reported_stiffness: Any = None,
    settle_s: float = 0.5,
    average_s: float = 1.0,
    v_tol: float = 1e-3,
    pose_tol: float = 0.01,
) -> StaticPoses:
    """The rest windows of recordings, each averaged over its last ``average_s``, grouped by pose.

    Parameters
    ----------
    recordings : Recording or sequence of Recording
        The routine's recordings (any arm). A stretch at rest is one where the
        logged reference stands still (``|q'_ref| <= v_tol`` and ``|q''_ref| <=
        10 v_tol``), or without a reference where ``|q'| <= v_tol``, on every
        joint; it counts when it lasts at least ``settle_s + average_s``.
        Dropped samples (``valid`` False) and collisions (``label`` 1) are left out.
    model : ArmModel or pinocchio.Model, optional
        Needed only with ``reported_stiffness`` (its stiffness table).
    torque : str
        The torque signal to average (``"tau_J"``; ``"tau_m"`` for a robot that
        measures motor current: the motor's friction then enters the spread).
    reported_stiffness : array_like, shape (nj, n_levels), optional
        The table the robot reports ``tau_J`` with; given, ``tau_J`` is rescaled by
        ``K_model / K_reported`` per level (as `observers.ObserverInputs` does).
    settle_s, average_s : float
        Skip at least ``settle_s`` [s] after the arm comes to rest; average the last ``average_s`` [s].
    v_tol : float
        Velocity below which the arm is at rest [rad/s].
    pose_tol : float
        Windows whose mean angles differ by less than this on every joint are one pose [rad].

    Returns
    -------
    StaticPoses

    Raises
    ------
    TrainingDataError
        No recordings, or no rest window long enough.
    DimensionError
        Recordings of different joint counts.
    """
    recs = as_recording_list(recordings)
    for name, v, low in (("settle_s", settle_s, 0.0), ("v_tol", v_tol, 0.0), ("average_s", average_s, None),
                         ("pose_tol", pose_tol, None)):
        if not (np.isfinite(v) and (v >= low if low is not None else v > 0)):
            raise ConfigError(f"{name}: expected a {'non-negative' if low is not None else 'positive'} number, "
                              f"got {v!r}")
    njs = sorted({r.n_joints for r in recs})
    if len(njs) != 1:
        raise DimensionError(f"recordings: expected one joint count, got {njs}")
    reported = None
    if reported_stiffness is not None:
        if model is None:
            raise ConfigError("reported_stiffness: given, but no model whose stiffness table to rescale with")
        arm = ArmModel.from_pinocchio(model)
        if arm.stiffness_table is None:
            raise ConfigError(f"reported_stiffness: the model {arm.name!r} has no stiffness table")
        reported = np.asarray(reported_stiffness, dtype=np.float64)
        if reported.shape != arm.stiffness_table.shape:
            raise DimensionError(f"reported_stiffness: expected shape {arm.stiffness_table.shape}, got "
                                 f"{reported.shape}")
        model = arm
    qs, taus = [], []
    for rec in recs:
        tau = _torque(rec, torque, model, reported)
        rest = _rest_mask(rec, float(v_tol))
        use = np.ones(rec.n_samples, dtype=bool)
        if rec.valid is not None:
            use &= rec.valid
        if rec.label is not None:
            use &= rec.label == 0
        need = int(round((settle_s + average_s) * rec.fs))
        n_avg = max(1, int(round(average_s * rec.fs)))
        for a, b in _runs(rest):
            if b - a < need:
                continue
            sel = slice(b - n_avg, b)
            ok = use[sel]
            if not ok.any():
                continue
            qs.append(rec.q[sel][ok].mean(axis=0))
            taus.append(tau[sel][ok].mean(axis=0))
    if not qs:
        raise TrainingDataError(f"static_poses: no rest of at least settle_s + average_s = {settle_s + average_s:g} "
                                f"s in {len(recs)} recordings; expected the static routine's holds")
    groups: list[list[int]] = []
    for i, q in enumerate(qs):
        for g in groups:
            if np.max(np.abs(qs[g[0]] - q)) < pose_tol:
                g.append(i)
                break
        else:
            groups.append([i])
    Q = np.array([np.mean([qs[i] for i in g], axis=0) for g in groups])
    T = np.array([np.mean([taus[i] for i in g], axis=0) for g in groups])
    S = np.array([0.5 * np.ptp([taus[i] for i in g], axis=0) for g in groups])
    return StaticPoses(q=Q, tau=T, n_windows=np.array([len(g) for g in groups]), spread=S)


def fit_payload(
    recordings: Recording | Sequence[Recording],
    model: ArmModel | Any,
    *,
    link: int = -1,
    torque: str = "tau_J",
    reported_stiffness: Any = None,
    settle_s: float = 0.5,
    average_s: float = 1.0,
    v_tol: float = 1e-3,
    pose_tol: float = 0.01,
    tare: Recording | Sequence[Recording] | None = None,
) -> PayloadFit:
    """Fit the payload on ``link`` from the static routine's recordings (see the module docstring).

    Parameters
    ----------
    recordings : Recording or sequence of Recording
        The routine (`static_poses` finds its rest windows).
    model : ArmModel or pinocchio.Model
        The arm without payload (its gravity is subtracted; identified, nominal or any robot's).
    link : int
        The link that carries the payload (0-based; -1 the last).
    torque, reported_stiffness, settle_s, average_s, v_tol, pose_tol
        See `static_poses`.
    tare : Recording or sequence of Recording, optional
        The same routine without the payload: its torque at each pose replaces
        the model's gravity (see the module docstring), carried to the loaded
        run's rest by the model's gravity difference between the two rests
        (the loaded link sags on its springs). Every pose of the loaded run
        must be among the tare's (within ``pose_tol``).

    Returns
    -------
    PayloadFit

    Raises
    ------
    RankDeficientError
        The poses do not excite the payload's mass and first moment (too few, or too alike).
    TrainingDataError
        A pose of the loaded run that the tare does not have.
    """
    arm = ArmModel.from_pinocchio(model)
    poses = static_poses(recordings, arm, torque=torque, reported_stiffness=reported_stiffness, settle_s=settle_s,
                         average_s=average_s, v_tol=v_tol, pose_tol=pose_tol)
    nj = arm.n_joints
    if poses.q.shape[1] != nj:
        raise DimensionError(f"recordings: expected {nj} joints (the model's), got {poses.q.shape[1]}")
    j = Payload(0.0, link=link).joint_index(int(arm.pin_model.njoints) - 1)
    data = arm.create_data()
    zero = np.zeros(arm.nv)
    empty = None
    if tare is not None:
        empty = static_poses(tare, arm, torque=torque, reported_stiffness=reported_stiffness, settle_s=settle_s,
                             average_s=average_s, v_tol=v_tol, pose_tol=pose_tol)
    rows, ys = [], []
    for q, tau in zip(poses.q, poses.tau):
        Y = pin.computeJointTorqueRegressor(arm.pin_model, data, q, zero, zero)
        rows.append(Y[:, 10 * j: 10 * j + 4])
        if empty is None:
            ys.append(tau - arm.gravity(q))
            continue
        d = np.max(np.abs(empty.q - q), axis=1)
        i = int(np.argmin(d))
        if d[i] >= pose_tol:
            raise TrainingDataError(f"fit_payload: the tare has no pose within pose_tol = {pose_tol:g} rad of "
                                    f"{q.round(4).tolist()}; expected the same routine without the payload")
        # the tare's torque, carried to the loaded rest by the model's gravity: the link sags on its springs
        # under the payload, so the two rests differ by about tau / K
        ys.append(tau - empty.tau[i] - (arm.gravity(q) - arm.gravity(empty.q[i])))
    W = np.concatenate(rows)
    y = np.concatenate(ys)
    norms = np.linalg.norm(W, axis=0)
    keep = norms > UNEXCITED * max(float(norms.max()), 1e-300)
    names = [n for n, k in zip(PAYLOAD_COMPONENTS, keep) if k]
    if W.shape[0] <= int(keep.sum()):
        raise TrainingDataError(f"fit_payload: {poses.n_poses} poses give {W.shape[0]} equations for "
                                f"{int(keep.sum())} unknowns {names}; expected more poses")
    res = ols(W[:, keep], y, names=names)
    phi, std = np.zeros(4), np.zeros(4)
    phi[keep], std[keep] = res.x, res.std
    m = float(phi[0])
    payload = Payload(max(m, 0.0), tuple((phi[1:] / m).tolist()) if m > 0 else (0.0, 0.0, 0.0), link=link)
    r = res.residual.reshape(-1, nj)
    return PayloadFit(payload=payload, phi=phi, std=std,
                      unidentified=tuple(n for n, k in zip(PAYLOAD_COMPONENTS, keep) if not k),
                      residual_rms=np.sqrt(np.mean(r * r, axis=0)), poses=poses,
                      info={"condition_number": float(res.condition_number), "n_equations": int(W.shape[0]),
                            "torque": torque, "tare": tare is not None})


def identify_payload(
    recordings: Recording | Sequence[Recording],
    model: ArmModel | Any,
    **options: Any,
) -> Payload:
    """The payload the static routine's recordings show: `fit_payload`'s `vsadyn.Payload`.

    Parameters
    ----------
    recordings : Recording or sequence of Recording
        A few poses at rest, each reached from both sides, about 1 s averaged each
        (`vsadyn.sim.payload_routine` simulates it).
    model : ArmModel or pinocchio.Model
        The arm without payload.
    **options
        ``link``, ``torque``, ``reported_stiffness``, ``settle_s``, ``average_s``,
        ``v_tol``, ``pose_tol``, ``tare`` (`fit_payload`).

    Returns
    -------
    vsadyn.Payload
        The same description a user declares (mass, centre of mass in the link's frame, link).

    Examples
    --------
    >>> from identification import identify_payload                     # doctest: +SKIP
    >>> payload = identify_payload(routine_recordings, identified_model)  # doctest: +SKIP
    >>> payload.save_json("payload.json")                               # doctest: +SKIP
    """
    return fit_payload(recordings, model, **options).payload
