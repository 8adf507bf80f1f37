"""Short routines a cobot's user runs, simulated: the static payload routine.

`static_routine_reference` visits a few poses, each approached from both sides
(from ``q - approach`` and from ``q + approach``), and holds each arrival at
rest: the friction and hysteresis a joint keeps after a move change sign with
the direction of approach, so the mean of the two arrivals cancels them to
first order. `payload_routine` is that motion as a `Scenario` carrying a given
true payload (and declaring another one, or none), whose recording
`identification.identify_payload` reads.

Each move is a rest-to-rest quintic (zero velocity and acceleration at both
ends), so the reference is exactly at rest during a hold (``dq_ref = ddq_ref =
0``): the routine's rest windows are where the robot's own reference stands
still.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError, DimensionError
from ..payload import Payload
from ..twolink import satisfies_constraints
from .motion import Reference
from .simulator import Scenario

__all__ = ["PAYLOAD_POSES", "static_routine_reference", "payload_routine"]

#: poses of the DVSA arm's static payload routine (q1, q2) [rad]: inside the paper's joint space, with link
#: 2's absolute angle spread over half a turn (the payload's first moment along and across link 2) and link 1
#: at three angles (its mass through joint 1's lever)
PAYLOAD_POSES = np.array([[1.2, -1.3], [1.2, 0.9], [1.57, -0.8], [1.57, 1.0], [2.0, -1.5], [2.0, 0.3]])


def _quintic(q0: np.ndarray, q1: np.ndarray, T: float, fs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rest-to-rest quintic from ``q0`` to ``q1`` in ``T`` s, sampled at ``fs`` (end excluded)."""
    s = (np.arange(int(round(T * fs))) / fs / T)[:, None]
    d = (q1 - q0)[None, :]
    q = q0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
    dq = d * (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    ddq = d * (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return q, dq, ddq


def static_routine_reference(poses: Any = PAYLOAD_POSES, approach: float = 0.15, move_s: float = 1.0,
                             hold_s: float = 2.0, fs: float = 1000.0, lead_s: float = 1.0) -> Reference:
    """The static routine's reference: each pose reached from below and from above, held ``hold_s`` each.

    Parameters
    ----------
    poses : array_like, shape (P, nj)
        The poses [rad].
    approach : float
        How far before the pose each approach starts, on every joint [rad]:
        from ``q - approach`` (every joint rising into the pose) and from
        ``q + approach`` (falling into it).
    move_s : float
        Duration of each quintic move [s].
    hold_s : float
        Rest at each arrival [s] (the routine averages its last second or so).
    fs : float
        Sampling rate of the reference [Hz].
    lead_s : float
        Rest at the start, at the first approach point [s] (covers a simulator's warm-up).

    Returns
    -------
    Reference
        From ``t = -lead_s`` to its end; the holds are exactly at rest.
    """
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] < 1:
        raise DimensionError(f"poses: expected shape (P, nj) with P >= 1, got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ConfigError("poses: expected finite angles [rad]")
    for name, v in (("approach", approach), ("move_s", move_s), ("hold_s", hold_s), ("fs", fs)):
        if not (np.isfinite(v) and v > 0):
            raise ConfigError(f"{name}: expected a positive number, got {v!r}")
    if not (np.isfinite(lead_s) and lead_s >= 0):
        raise ConfigError(f"lead_s: expected >= 0 [s], got {lead_s!r}")
    nj = P.shape[1]
    parts_q, parts_dq, parts_ddq = [], [], []

    def hold(q: np.ndarray, T: float) -> None:
        n = int(round(T * fs))
        parts_q.append(np.repeat(q[None], n, 0))
        parts_dq.append(np.zeros((n, nj)))
        parts_ddq.append(np.zeros((n, nj)))

    def move(a: np.ndarray, b: np.ndarray) -> None:
        q, dq, ddq = _quintic(a, b, move_s, fs)
        parts_q.append(q), parts_dq.append(dq), parts_ddq.append(ddq)

    cur = P[0] - approach
    hold(cur, lead_s)
    for p in P:
        for side in (-1.0, 1.0):
            start = p + side * approach
            move(cur, start)
            move(start, p)
            hold(p, hold_s)
            cur = p
    q, dq, ddq = (np.concatenate(x) for x in (parts_q, parts_dq, parts_ddq))
    t = -lead_s + np.arange(q.shape[0]) / fs
    return Reference(t, q, dq, ddq)


def payload_routine(payload: Payload, poses: Any = PAYLOAD_POSES, seed: Any = 0, declared: Payload | None = None,
                    levels: tuple[int, int] = (4, 4), noise: bool = True, name: str = "payload_routine",
                    approach: float = 0.15, move_s: float = 1.0, hold_s: float = 2.0, fs: float = 1000.0,
                    check_poses: Sequence[float] | None = (0.30, 0.25, 0.20)) -> Scenario:
    """The static payload routine of the DVSA arm as a `Scenario` with ``payload`` on link 2.

    Parameters
    ----------
    payload : vsadyn.Payload
        The true payload (on the last link) the arm carries through the routine.
    poses : array_like, shape (P, 2)
        The poses [rad] (default `PAYLOAD_POSES`).
    seed : int or sequence of int
        The run's seed (sensor noise).
    declared : vsadyn.Payload, optional
        What the robot declares meanwhile (default: none, the payload being what the routine identifies).
    levels : (l1, l2)
        Stiffness levels.
    noise : bool
        Sensor noise.
    name : str
    approach, move_s, hold_s, fs
        See `static_routine_reference`.
    check_poses : (l1, l2, theta_m), optional
        Link lengths [m] and margin [rad] with which every pose (and its two approach points) must lie in the
        paper's joint space; None skips the check.

    Returns
    -------
    Scenario
        Collision-free, ``duration`` the routine's length; its recording
        carries the declared and the true payload per sample.
    """
    if not isinstance(payload, Payload):
        raise TypeError(f"payload: expected a vsadyn.Payload, got {type(payload).__name__}")
    ref = static_routine_reference(poses, approach, move_s, hold_s, fs)
    if check_poses is not None:
        l1, l2, tm = (float(v) for v in check_poses)
        P = np.asarray(poses, dtype=np.float64)
        pts = np.concatenate([P, P - approach, P + approach])
        ok = satisfies_constraints(pts, l1, l2, tm)
        if not np.all(ok):
            raise ConfigError(f"poses: {pts[~ok].tolist()} (poses and approach points) lie outside the paper's "
                              "joint space")
    duration = float(ref.t[-1]) + 1.0 / fs
    return Scenario(name=name, duration=round(duration, 6), seed=seed, levels=levels, reference=ref,
                    collisions=[], noise=noise, payload=payload, declared_payload=declared,
                    meta={"routine": "static payload", "poses": np.asarray(poses, dtype=np.float64).tolist(),
                          "approach": float(approach), "hold_s": float(hold_s)})
