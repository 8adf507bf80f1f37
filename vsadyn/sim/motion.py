"""Reference motions: the paper's constrained random point-to-point moves and Fourier excitation.

Joint-space constraint (paper, section "Data Collection", three cases). The paper
writes it in absolute link angles: ``theta_1`` is link 1's angle from +x (our
``q1``) and ``theta_2`` is link 2's *absolute* angle (our ``q1 + q2``). With
margin ``theta_m`` and ``s = asin(l2 / l1)`` (``l2 < l1``), link 1 must satisfy
``theta_1 in [theta_m, pi - theta_m]`` and::

    theta_1 in [theta_m, s]:          theta_2 in [asin(l1 sin theta_1 / l2) + theta_m, pi + theta_1 - theta_m]
    theta_1 in [pi - s, pi - theta_m]: theta_2 in [theta_m - (pi - theta_1), pi + asin(l1 sin(pi - theta_1) / l2)]
    theta_1 in [s, pi - s]:           theta_2 in [theta_m - (pi - theta_1), pi + theta_1 - theta_m]

This is implemented exactly as published (`vsadyn.twolink.theta2_range`). Note that the first
case, as published, is stricter than the table alone requires (it keeps link 2
pointing above the horizontal by ``asin(l1 sin theta_1 / l2) + theta_m``), so the
allowed space is not mirror-symmetric; both cases keep the arm above the table
(y >= 0) and the elbow away from link 1 (|q2| <= pi - theta_m).

Point-to-point motion (`point_to_point_reference`): end-effector targets are
sampled alternately in the negative-x and positive-x half-planes (rejection
sampling of joint targets inside the constraint), each consecutive pair is joined
by a rest-to-rest cubic (zero velocity at both ends) whose duration respects the
velocity and acceleration limits, with a random dwell at each target. Targets are
only accepted if the straight joint-space path to them stays inside the
constraint (checked on a fine grid), because the allowed space is not convex.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError, DimensionError, NonFiniteError, TimeAxisError
from ..excitation import fourier_coefficients
from ..twolink import end_effector, satisfies_constraints, theta2_range

__all__ = [
    "Reference",
    "sample_target",
    "point_to_point_reference",
    "fourier_reference",
    "random_fourier_coefficients",
    "excitation_path",
]


# --------------------------------------------------------------- reference
@dataclass
class Reference:
    """A joint reference sampled on a time grid.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time [s], strictly increasing.
    q, dq, ddq : ndarray, shape (N, 2)
        Link position [rad], velocity [rad/s] and acceleration [rad/s^2].
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64)
        if self.t.ndim != 1 or self.t.size < 1:
            raise DimensionError(f"reference t: expected shape (N,) with N >= 1, got {self.t.shape}")
        if not np.all(np.isfinite(self.t)):
            raise NonFiniteError("reference t: expected finite times")
        if self.t.size > 1 and np.any(np.diff(self.t) <= 0):
            k = int(np.argmax(np.diff(self.t) <= 0))
            raise TimeAxisError(f"reference t: expected strictly increasing time, got t[{k + 1}] <= t[{k}]")
        n = self.t.shape[0]
        for name in ("q", "dq", "ddq"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (n, 2):
                raise DimensionError(f"reference {name}: expected shape ({n}, 2), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise NonFiniteError(f"reference {name}: expected finite values")
            setattr(self, name, a)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at times ``t`` (shape (M,)), linearly interpolated; held at rest outside the grid."""
        t = np.asarray(t, dtype=np.float64)
        if self.t.size == 1:
            q = np.repeat(self.q, t.size, 0)
            return q, np.zeros_like(q), np.zeros_like(q)
        same = t.shape == self.t.shape and np.array_equal(t, self.t)
        if same:
            return self.q.copy(), self.dq.copy(), self.ddq.copy()
        out = []
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        for k, a in enumerate((self.q, self.dq, self.ddq)):
            v = np.stack([np.interp(t, self.t, a[:, j]) for j in range(2)], -1)
            if k > 0:
                v[~inside] = 0.0
            out.append(v)
        return out[0], out[1], out[2]


def _path_ok(qa: np.ndarray, qb: np.ndarray, l1: float, l2: float, theta_m: float, n: int = 64) -> bool:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return bool(np.all(satisfies_constraints(qa + s * (qb - qa), l1, l2, theta_m)))


def sample_target(
    rng: np.random.Generator,
    side: int,
    l1: float,
    l2: float,
    motion: Mapping[str, Any],
    q_from: np.ndarray | None = None,
) -> np.ndarray:
    """A random joint target whose end effector lies on ``side`` (-1: x < -x_min, +1: x > x_min).

    The target satisfies the constraint and, if ``q_from`` is given, the straight
    joint path from ``q_from`` does too and the move is at least ``min_move``.
    Raises `ConfigError` if no target is found in ``max_tries`` draws.
    """
    tm = float(motion["theta_m"])
    xmin = float(motion["ee_x_min"])
    for _ in range(int(motion["max_tries"])):
        th1 = rng.uniform(tm, np.pi - tm)
        lo, hi = theta2_range(th1, l1, l2, tm)
        if not np.isfinite(lo) or hi <= lo:
            continue
        th2 = rng.uniform(lo, hi)
        q = np.array([th1, th2 - th1])
        x = end_effector(q, l1, l2)[0]
        if side * x <= xmin:
            continue
        if q_from is not None:
            if np.max(np.abs(q - q_from)) < float(motion["min_move"]):
                continue
            if not _path_ok(q_from, q, l1, l2, tm):
                continue
        return q
    raise ConfigError(
        f"motion: no admissible target on side {side:+d} in {motion['max_tries']} tries; "
        "check theta_m, ee_x_min and min_move"
    )


def point_to_point_reference(
    rng: np.random.Generator,
    duration: float,
    fs: float,
    l1: float,
    l2: float,
    motion: Mapping[str, Any],
    t0: float = 0.0,
) -> Reference:
    """Random rest-to-rest point-to-point motion on the grid ``t0 + k / fs`` covering ``duration`` [s].

    Each move is the cubic ``q0 + D (3 s^2 - 2 s^3)``, ``s = tau / T``, with
    ``T = max(min_move_time, 1.5 |D| / v_max, sqrt(6 |D| / a_max))`` per joint
    (so both the velocity and acceleration limits hold); a dwell drawn from
    ``motion["dwell"]`` follows every move.
    """
    if duration <= 0:
        raise ConfigError(f"motion duration: expected > 0, got {duration}")
    vmax = np.asarray(motion["v_max"], dtype=np.float64)
    amax = np.asarray(motion["a_max"], dtype=np.float64)
    dwell = motion["dwell"]
    side = 1 if rng.random() < 0.5 else -1
    q = sample_target(rng, side, l1, l2, motion)
    starts, lens, q0s, ds = [t0], [float(rng.uniform(*dwell))], [q], [np.zeros(2)]
    t = t0 + lens[0]
    t_end = t0 + duration
    while t < t_end:
        side = -side
        qn = sample_target(rng, side, l1, l2, motion, q_from=q)
        d = qn - q
        T = float(max(motion["min_move_time"], np.max(1.5 * np.abs(d) / vmax), np.max(np.sqrt(6 * np.abs(d) / amax))))
        starts.append(t), lens.append(T), q0s.append(q), ds.append(d)
        t += T
        w = float(rng.uniform(*dwell))
        starts.append(t), lens.append(w), q0s.append(qn), ds.append(np.zeros(2))
        t += w
        q = qn
    n = int(round(duration * fs))
    tt = t0 + np.arange(n) / fs
    starts_a = np.asarray(starts)
    idx = np.clip(np.searchsorted(starts_a, tt, side="right") - 1, 0, len(starts) - 1)
    T = np.asarray(lens)[idx][:, None]
    s = np.clip((tt - starts_a[idx])[:, None] / T, 0.0, 1.0)
    Q0 = np.asarray(q0s)[idx]
    D = np.asarray(ds)[idx]
    qr = Q0 + D * (3 * s**2 - 2 * s**3)
    dqr = D * (6 * s - 6 * s**2) / T
    ddqr = D * (6 - 12 * s) / T**2
    ddqr[np.all(D == 0, axis=1)] = 0.0
    return Reference(tt, qr, dqr, ddqr)


# -------------------------------------------------------------- Fourier
def fourier_reference(
    coeffs: Any, base_freq: float, duration: float, fs: float, q0: Any, t0: float = 0.0
) -> Reference:
    """Finite Fourier series excitation (Swevers et al.), evaluated analytically.

    ``q_i(t) = q0_i + sum_l a_il / (w l) sin(w l t) - b_il / (w l) cos(w l t)``,
    ``w = 2 pi base_freq``; ``dq`` and ``ddq`` are its exact derivatives.

    Parameters
    ----------
    coeffs : (a, b) or mapping with "a", "b"
        Arrays of shape (2, H) [rad/s].
    base_freq : float
        Fundamental frequency [Hz].
    duration, fs : float
        Length [s] and rate [Hz] of the grid ``t0 + k / fs``.
    q0 : array_like, shape (2,)
        Offset [rad].
    """
    a, b = fourier_coefficients(coeffs)
    if not (np.isfinite(base_freq) and base_freq > 0):
        raise ConfigError(f"base_freq: expected a positive frequency, got {base_freq}")
    q0 = np.asarray(q0, dtype=np.float64).reshape(-1)
    if q0.shape != (2,):
        raise DimensionError(f"q0: expected shape (2,), got {q0.shape}")
    n = int(round(duration * fs))
    t = t0 + np.arange(n) / fs
    w = 2 * np.pi * base_freq
    L = np.arange(1, a.shape[1] + 1)
    ph = w * t[:, None] * L[None, :]  # (N, H)
    s, c = np.sin(ph), np.cos(ph)
    wl = w * L
    q = q0 + s @ (a / wl).T - c @ (b / wl).T
    dq = c @ a.T + s @ b.T
    ddq = -s @ (a * wl).T + c @ (b * wl).T
    return Reference(t, q, dq, ddq)


def random_fourier_coefficients(
    rng: np.random.Generator,
    l1: float,
    l2: float,
    motion: Mapping[str, Any],
    excitation: Mapping[str, Any],
) -> dict[str, Any]:
    """A seeded random Fourier excitation inside the constraint and the velocity/acceleration limits.

    Used when no optimised excitation is shipped. Coefficients are drawn, scaled
    so that the excursion stays within ``excitation["amplitude"]`` and 80 % of the
    limits, and accepted when a whole period (sampled at 200 Hz) satisfies the
    joint-space constraint. Returns the same keys as `vsadyn.excitation.load_excitation`.
    """
    H = int(excitation["n_harmonics"])
    f = float(excitation["base_freq"])
    q0 = np.asarray(excitation["q0"], dtype=np.float64)
    amp = np.asarray(excitation["amplitude"], dtype=np.float64)
    vmax = 0.8 * np.asarray(motion["v_max"], dtype=np.float64)
    amax = 0.8 * np.asarray(motion["a_max"], dtype=np.float64)
    tm = float(motion["theta_m"])
    for _ in range(int(motion["max_tries"])):
        a = rng.standard_normal((2, H)) / np.arange(1, H + 1)
        b = rng.standard_normal((2, H)) / np.arange(1, H + 1)
        ref = fourier_reference((a, b), f, 1.0 / f, 200.0, q0)
        dev = np.abs(ref.q - q0).max(0)
        scale = np.min(
            np.stack([amp / dev, vmax / np.abs(ref.dq).max(0), amax / np.abs(ref.ddq).max(0)]), axis=0
        )
        a, b = a * scale[:, None], b * scale[:, None]
        ref = fourier_reference((a, b), f, 1.0 / f, 200.0, q0)
        if np.all(satisfies_constraints(ref.q, l1, l2, tm)):
            return {"base_freq": f, "n_harmonics": H, "a": a.tolist(), "b": b.tolist(), "q0": q0.tolist(),
                    "source": "random"}
    raise ConfigError("excitation: no random Fourier series inside the constraint; reduce excitation.amplitude")


def excitation_path(name: str = "excitation.json") -> Path:
    """Path of the shipped excitation file (package data of `vsadyn.sim`)."""
    return Path(str(resources.files("vsadyn.sim") / "data" / name))
