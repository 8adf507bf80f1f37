"""Optimised periodic excitation trajectories (Swevers et al. 1997) for identification.

Each joint follows a finite Fourier series with fundamental ``w_f = 2 pi f``::

    q_i(t) = q0_i + sum_l  a_il / (w_f l) sin(w_f l t) - b_il / (w_f l) cos(w_f l t),   l = 1..H

so that ``dq_i = sum_l a_il cos(w_f l t) + b_il sin(w_f l t)``. The
coefficients are chosen to minimise the condition number of the stacked
identification regressor (base inertial columns plus link-friction columns)
over one period, subject to

- the paper's constrained joint space (`vsadyn.twolink.satisfies_constraints`): the optimiser keeps
  the motion inside its central region ``theta_1 in [asin(l2/l1), pi -
  asin(l2/l1)]``, where the bounds on the relative elbow angle are constant,
  ``q2 in [-pi + theta_m, pi - theta_m]`` (a box, so linear constraints on the
  coefficients), shrunk by 0.02 rad;
- the velocity and acceleration limits the caller passes (``config["motion"]``:
  ``v_max``, ``a_max``, ``theta_m``), imposed at 97 % on a grid of 200 samples per period so that they
  also hold between the grid points (checked on a dense grid afterwards);
- rest at ``t = 0`` (``dq(0) = ddq(0) = 0``, hence at the start of every
  period) so the simulator starts the trajectory from standstill.

The optimiser is SciPy's SLSQP with analytic (linear) constraint Jacobians,
started from several seeded random feasible trajectories; the comparison
baseline is the median condition number of random Fourier trajectories with
the same period, harmonics and duration, scaled to use the same limits.

``python -m studies.excitation --out vsadyn/sim/data/excitation.json``
regenerates the simulator's shipped file for the simulated arm.

What limits the condition number
--------------------------------
The smallest singular value of the stacked regressor is at most that of any
subset of its columns (``min ||W x||`` over fewer directions), in particular
of one joint's Coulomb/viscous pair ``[tanh(v / v_s), v]`` on that joint's
rows. Over N samples with ``|v| <= v_max`` that pair's smallest singular
value is at most ``sqrt(N lambda*)``, where ``lambda*`` is the largest
smallest eigenvalue of ``E[(tanh(|v|/v_s), |v|)^T (tanh(|v|/v_s), |v|)]``
over every distribution of the speed (`friction_separation_bound`; the best
one is two-valued: a slow crawl and ``v_max``, a bang-bang velocity no
band-limited series reaches). `condition_floor` divides a trajectory's
largest singular value by that cap: no trajectory with the same largest
singular value (set by gravity of link 2, about ``g sqrt(N)``, in SI units)
can be conditioned better.

Two sharper statements hold for this arm. The link-2 gravity columns
``g cos(q1 + q2)`` and ``g sin(q1 + q2)`` act on both joints' rows, so their
squared norms add up to ``2 g^2 N`` whatever the motion: every trajectory has a
largest singular value of at least ``g sqrt(N)`` (``gravity_bound``). And a
Fourier series of the given period and harmonics cannot reach the two-valued
speed distribution: `family_friction_cap` searches, within the optimiser's own
constraints, the best smallest singular value one joint's friction pair can
have on its own (multi-start SLSQP, so a best-found value, not a certificate).
The ratio of the two is the floor of the whole family.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import scipy.optimize

from vsadyn.errors import ConfigError, DataFileError, DimensionError
from vsadyn.excitation import load_excitation as read_excitation
from vsadyn.model import ArmModel
from vsadyn.twolink import satisfies_constraints

from .regressor import BaseParameters, base_parameters, friction_regressor, stacked_regressor

__all__ = [
    "FourierTrajectory",
    "link_lengths",
    "check_trajectory",
    "excitation_box",
    "regressor_condition",
    "friction_separation_bound",
    "condition_floor",
    "family_friction_cap",
    "random_fourier",
    "optimise_excitation",
    "load_excitation",
    "limits",
]


HEADROOM = 0.97  # share of v_max and a_max the optimiser uses on its grid, so the limits hold between grid points


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic finite-Fourier-series joint trajectory.

    Parameters
    ----------
    base_freq : float
        Fundamental frequency ``f`` [Hz] (period ``1 / f``).
    q0 : ndarray, shape (nj,)
        Offset [rad].
    a, b : ndarray, shape (nj, H)
        Velocity amplitudes of the cosine and sine terms [rad/s].
    duration : float
        Length of the motion [s] (a whole number of periods is not required).
    """

    base_freq: float
    q0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        a = np.atleast_2d(np.asarray(self.a, dtype=np.float64))
        b = np.atleast_2d(np.asarray(self.b, dtype=np.float64))
        q0 = np.asarray(self.q0, dtype=np.float64).reshape(-1)
        if a.shape != b.shape or a.shape[0] != q0.shape[0]:
            raise DimensionError(f"a, b, q0: expected shapes (nj, H), (nj, H), (nj,), got {a.shape}, {b.shape}, {q0.shape}")
        if not (self.base_freq > 0 and self.duration > 0):
            raise ConfigError(f"base_freq and duration: expected positive values, got {self.base_freq}, {self.duration}")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "q0", q0)

    @property
    def n_harmonics(self) -> int:
        return int(self.a.shape[1])

    @property
    def period(self) -> float:
        return 1.0 / self.base_freq

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [rad], velocity [rad/s] and acceleration [rad/s^2] at times ``t`` (N,), each (N, nj)."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        w = 2.0 * np.pi * self.base_freq
        ls = np.arange(1, self.n_harmonics + 1)
        ph = w * np.outer(t, ls)  # (N, H)
        s, c = np.sin(ph), np.cos(ph)
        wl = w * ls
        q = self.q0 + (s / wl) @ self.a.T - (c / wl) @ self.b.T
        dq = c @ self.a.T + s @ self.b.T
        ddq = (-s * wl) @ self.a.T + (c * wl) @ self.b.T
        return q, dq, ddq

    def sample(self, fs: float = 1000.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``t, q, dq, ddq`` sampled at ``fs`` [Hz] over ``duration``."""
        t = np.arange(int(round(self.duration * fs))) / fs
        return (t, *self.evaluate(t))

    def to_dict(self) -> dict[str, Any]:
        return {
            "base_freq": float(self.base_freq),
            "n_harmonics": self.n_harmonics,
            "a": self.a.tolist(),
            "b": self.b.tolist(),
            "q0": self.q0.tolist(),
            "duration": float(self.duration),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FourierTrajectory":
        missing = {"base_freq", "a", "b", "q0", "duration"} - set(d)
        if missing:
            raise ConfigError(f"excitation: missing keys {sorted(missing)}")
        tr = cls(float(d["base_freq"]), d["q0"], d["a"], d["b"], float(d["duration"]))
        if "n_harmonics" in d and int(d["n_harmonics"]) != tr.n_harmonics:
            raise ConfigError(f"excitation: n_harmonics {d['n_harmonics']} does not match {tr.n_harmonics} coefficients")
        return tr


# ------------------------------------------------------------------ joint space
def link_lengths(model: ArmModel) -> tuple[float, float]:
    """Link lengths ``l1, l2`` [m] of a two-link arm (joint-2 offset and end-effector frame offset)."""
    pm = model.pin_model
    l1 = float(np.linalg.norm(pm.jointPlacements[2].translation))
    ee = [f for f in pm.frames if f.name == "ee"]
    if not ee:
        raise ConfigError("model: expected an end-effector frame named 'ee'")
    l2 = float(np.linalg.norm(ee[0].placement.translation))
    return l1, l2


def excitation_box(l1: float, l2: float, theta_m: float, margin: float = 0.02) -> np.ndarray:
    """The box in (q1, q2) used by the optimiser, shape (2, 2) rows ``[lo, hi]`` per joint [rad].

    ``q1`` in the central region ``[asin(l2/l1), pi - asin(l2/l1)]`` and
    ``q2 in [-pi + theta_m, pi - theta_m]``, each shrunk by ``margin``.
    """
    al = float(np.arcsin(min(l2 / l1, 1.0)))
    return np.array([[al + margin, np.pi - al - margin], [-np.pi + theta_m + margin, np.pi - theta_m - margin]])


def check_trajectory(traj: FourierTrajectory, model: ArmModel, config: Mapping[str, Any] | None = None,
                     fs: float = 200.0) -> dict:
    """Check a trajectory against the joint-space constraint and the limits on a dense grid.

    Returns ``{"in_joint_space": bool, "max_velocity": [...], "max_acceleration": [...],
    "velocity_ok": bool, "acceleration_ok": bool, "rest_at_start": bool}``.
    """
    v_max, a_max, theta_m = limits(config, model.n_joints)
    t, q, dq, ddq = traj.sample(fs)
    vm = np.max(np.abs(dq), axis=0)
    am = np.max(np.abs(ddq), axis=0)
    _, dq0, ddq0 = traj.evaluate(np.array([0.0]))
    return {
        "in_joint_space": bool(np.all(satisfies_constraints(q, *link_lengths(model), theta_m))),
        "max_velocity": vm.tolist(),
        "max_acceleration": am.tolist(),
        "velocity_ok": bool(np.all(vm <= v_max * (1 + 1e-9))),
        "acceleration_ok": bool(np.all(am <= a_max * (1 + 1e-9))),
        "rest_at_start": bool(np.max(np.abs(dq0)) < 1e-9 and np.max(np.abs(ddq0)) < 1e-9),
    }


# ---------------------------------------------------------------- conditioning
def _design(model: ArmModel, bp: BaseParameters, q, dq, ddq) -> np.ndarray:
    Yb = bp.reduce(stacked_regressor(model, q, dq, ddq))
    F = friction_regressor(dq, model.link_friction.v_smooth)
    return np.concatenate([Yb, F], axis=2).reshape(-1, Yb.shape[2] + F.shape[2])


def regressor_condition(
    traj: FourierTrajectory, model: ArmModel, bp: BaseParameters | None = None, n_points: int = 200
) -> float:
    """Condition number of the stacked base + link-friction regressor over one period.

    Parameters
    ----------
    traj : FourierTrajectory
    model : ArmModel
        Kinematics, gravity and friction smoothing of the arm.
    bp : BaseParameters, optional
        Base-parameter reduction (computed from ``model`` if omitted).
    n_points : int
        Samples per period.
    """
    bp = base_parameters(model) if bp is None else bp
    t = np.arange(n_points) * traj.period / n_points
    W = _design(model, bp, *traj.evaluate(t))
    s = np.linalg.svd(W, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def _pair_min_eig(w: np.ndarray, t1, u1, t2, u2) -> np.ndarray:
    """Smallest eigenvalue of w phi(u1) phi(u1)^T + (1 - w) phi(u2) phi(u2)^T, phi = (tanh, speed)."""
    a = w * t1 * t1 + (1 - w) * t2 * t2
    b = w * t1 * u1 + (1 - w) * t2 * u2
    c = w * u1 * u1 + (1 - w) * u2 * u2
    return (a + c) / 2 - np.sqrt(((a - c) / 2) ** 2 + b * b)


def friction_separation_bound(v_limit: float, v_smooth: float, n_grid: int = 300) -> float:
    """The best possible separation of one joint's Coulomb and viscous friction columns, per sample.

    ``lambda* = max`` over speed distributions on ``[0, v_limit]`` of the
    smallest eigenvalue of ``E[phi phi^T]``, ``phi = (tanh(|v| / v_smooth), |v|)``.
    The maximum is attained by two speeds (searched on a grid of ``n_grid``
    speeds and weights, then refined); a trajectory of N samples whose speed
    stays within ``v_limit`` has a regressor whose smallest singular value is
    at most ``sqrt(N lambda*)``.

    Parameters
    ----------
    v_limit : float
        Velocity limit [rad/s].
    v_smooth : float
        Smoothing velocity of the Coulomb term [rad/s].
    """
    if not (np.isfinite(v_limit) and v_limit > 0 and np.isfinite(v_smooth) and v_smooth > 0):
        raise ConfigError(f"v_limit, v_smooth: expected positive velocities, got {v_limit!r}, {v_smooth!r}")
    u = np.linspace(0.0, float(v_limit), int(n_grid))
    t = np.tanh(u / v_smooth)
    best, arg = -np.inf, None
    for w in np.linspace(0.005, 0.995, 199):
        lam = _pair_min_eig(w, t[:, None], u[:, None], t[None, :], u[None, :])
        k = int(np.argmax(lam))
        if lam.flat[k] > best:
            best, arg = float(lam.flat[k]), (w, u[k // u.size], u[k % u.size])

    def neg(x):
        w, u1, u2 = x
        return -float(_pair_min_eig(w, np.tanh(u1 / v_smooth), u1, np.tanh(u2 / v_smooth), u2))

    sol = scipy.optimize.minimize(neg, np.array(arg), method="L-BFGS-B",
                                  bounds=[(0.0, 1.0), (0.0, v_limit), (0.0, v_limit)])
    return max(best, -float(sol.fun))


def condition_floor(traj: "FourierTrajectory", model: ArmModel, config: Mapping[str, Any] | None = None,
                    bp: BaseParameters | None = None, n_points: int = 200,
                    family_cap: list[float] | None = None) -> dict:
    """How far a trajectory's conditioning is from what its velocity limits allow.

    Returns ``{"sv_max", "sv_min", "friction_cap": [per joint], "floor",
    "gravity_bound"}``: the regressor's largest and smallest singular values
    over one period (``n_points`` samples, as `regressor_condition`), each
    joint's cap ``sqrt(n_points lambda*)`` on the smallest singular value
    (`friction_separation_bound` at the joint's ``v_max`` of
    ``config["motion"]``), ``floor = sv_max / min(cap)``, the lowest condition
    number any trajectory with this largest singular value can have, and
    ``gravity_bound = |g| sqrt(n_points)``, under every trajectory's largest
    singular value (the link-2 gravity columns, see the module notes).

    If ``family_cap`` (per joint, from `family_friction_cap`) is given, the
    result also holds it and ``family_floor = gravity_bound / min(family_cap)``:
    no trajectory of that Fourier family is conditioned better.
    """
    bp = base_parameters(model) if bp is None else bp
    v_max, _, _ = limits(config, model.n_joints)
    t = np.arange(n_points) * traj.period / n_points
    s = np.linalg.svd(_design(model, bp, *traj.evaluate(t)), compute_uv=False)
    vs = np.asarray(model.link_friction.v_smooth, dtype=np.float64).reshape(-1)
    cap = [float(np.sqrt(n_points * friction_separation_bound(float(v), float(w)))) for v, w in zip(v_max, vs)]
    g = float(np.linalg.norm(model.pin_model.gravity.linear))
    out = {"sv_max": float(s[0]), "sv_min": float(s[-1]), "friction_cap": cap, "floor": float(s[0] / min(cap)),
           "gravity_bound": g * float(np.sqrt(n_points))}
    if family_cap is not None:
        fc = [float(c) for c in family_cap]
        if len(fc) != model.n_joints or not all(np.isfinite(c) and c > 0 for c in fc):
            raise ConfigError(f"family_cap: expected {model.n_joints} positive values, got {family_cap!r}")
        out.update(family_cap=fc, family_floor=out["gravity_bound"] / min(fc))
    return out


def _half(row: np.ndarray) -> float:
    return float(row[1] - row[0]) / 2


def family_friction_cap(
    model: ArmModel,
    config: Mapping[str, Any] | None = None,
    base_freq: float = 0.1,
    n_harmonics: int = 5,
    n_points: int = 200,
    n_starts: int = 30,
    seed: int = 0,
    maxiter: int = 300,
    headroom: float = HEADROOM,
) -> list[float]:
    """Best smallest singular value of each joint's Coulomb/viscous pair within a Fourier family.

    For each joint, maximise the smallest singular value of ``[tanh(v /
    v_smooth), v]`` over one period (``n_points`` samples) across the
    joint's Fourier coefficients, under the constraints `optimise_excitation`
    imposes (rest at ``t = 0``, the position inside the excitation box with
    the offset free, ``headroom`` times ``v_max`` and ``a_max``, all on the grid). The
    full regressor's smallest singular value is at most this value, since the
    pair's columns act on that joint's rows only.

    Parameters
    ----------
    model : ArmModel
        Kinematics (for the box) and friction smoothing.
    config : mapping, optional
        Configuration with a ``motion`` section (default configuration if omitted).
    base_freq, n_harmonics : float, int
        The family: fundamental [Hz] and harmonics per joint.
    n_points : int
        Samples per period (as `regressor_condition`).
    n_starts, seed, maxiter : int
        SLSQP runs from seeded random feasible starts; iterations per run.
    headroom : float
        Share of the limits used, as in `optimise_excitation` (`HEADROOM`).

    Returns
    -------
    list of float
        Per joint, the best value found. The search is local from several
        starts, so it is a best-found value and not a certificate.
    """
    nj = model.n_joints
    if nj != 2:
        raise DimensionError(f"model: expected a two-link arm for the paper's joint-space box, got {nj} joints")
    if int(n_harmonics) < 1 or int(n_starts) < 1 or int(n_points) < 4 * int(n_harmonics):
        raise ConfigError(f"n_harmonics, n_starts, n_points: expected >= 1, >= 1 and >= 4 H, got "
                          f"{n_harmonics}, {n_starts}, {n_points}")
    v_max, a_max, theta_m = limits(config, nj)
    box = excitation_box(*link_lengths(model), theta_m)
    vs = np.asarray(model.link_friction.v_smooth, dtype=np.float64).reshape(-1)
    H = int(n_harmonics)
    st = _Structure(1, H, base_freq, np.arange(int(n_points)) / (int(n_points) * base_freq))
    # x = [q0, a (H), b (H)] of one joint; the offset is free, as in the optimiser
    P, V, A = st.joint_matrix(st.P, 0, True), st.joint_matrix(st.V, 0, False), st.joint_matrix(st.A, 0, False)
    E = st.rest_constraints()
    G = np.vstack([P, -P, V, -V, A, -A])
    rng = np.random.default_rng(seed)
    caps = []
    for j in range(nj):
        lim = np.concatenate([np.full(st.n, box[j, 1]), np.full(st.n, -box[j, 0]),
                              np.full(2 * st.n, headroom * v_max[j]), np.full(2 * st.n, headroom * a_max[j])])

        def neg_smin(x, w=float(vs[j])):
            v = V @ x
            return -float(np.linalg.svd(np.column_stack([np.tanh(v / w), v]), compute_uv=False)[-1])

        cons = [{"type": "ineq", "fun": lambda x: lim - G @ x, "jac": lambda x: -G},
                {"type": "eq", "fun": lambda x: E @ x, "jac": lambda x: E}]
        best = 0.0
        for _ in range(int(n_starts)):
            x0 = np.concatenate([[0.0], rng.standard_normal(2 * H)])
            x0 -= E.T @ np.linalg.solve(E @ E.T, E @ x0)
            x0 *= 0.9 * float(np.min(_half(box[j]) / np.maximum(np.abs(P @ x0), 1e-300)))  # about the centre
            x0 *= min(1.0, 0.9 * headroom * min(v_max[j] / max(np.max(np.abs(V @ x0)), 1e-300),
                                                a_max[j] / max(np.max(np.abs(A @ x0)), 1e-300)))
            x0[0] = box[j].mean()
            sol = scipy.optimize.minimize(neg_smin, x0, method="SLSQP", constraints=cons,
                                          options={"maxiter": int(maxiter), "ftol": 1e-10})
            if np.all(lim - G @ sol.x >= -1e-7) and np.max(np.abs(E @ sol.x)) <= 1e-7:
                best = max(best, -float(sol.fun))
        caps.append(best)
    return caps


# ----------------------------------------------------------- linear structure
class _Structure:
    """Matrices mapping the coefficient vector x = [q0 (nj), a (nj H), b (nj H)] to q, dq, ddq on a grid."""

    def __init__(self, nj: int, H: int, f: float, t: np.ndarray):
        self.nj, self.H, self.f = nj, H, f
        w = 2.0 * np.pi * f
        ls = np.arange(1, H + 1)
        ph = w * np.outer(t, ls)
        s, c = np.sin(ph), np.cos(ph)
        wl = w * ls
        self.n = t.size
        # per joint, maps (a_j, b_j) -> values on the grid
        self.P = np.hstack([s / wl, -c / wl])  # position part
        self.V = np.hstack([c, s])
        self.A = np.hstack([-s * wl, c * wl])
        self.size = nj + 2 * nj * H
        self.wl = wl

    def split(self, x):
        nj, H = self.nj, self.H
        return x[:nj], x[nj : nj + nj * H].reshape(nj, H), x[nj + nj * H :].reshape(nj, H)

    def joint_matrix(self, M: np.ndarray, j: int, with_q0: bool) -> np.ndarray:
        """Matrix (n, size) giving the grid values of joint j."""
        nj, H = self.nj, self.H
        out = np.zeros((self.n, self.size))
        if with_q0:
            out[:, j] = 1.0
        out[:, nj + j * H : nj + (j + 1) * H] = M[:, :H]
        out[:, nj + nj * H + j * H : nj + nj * H + (j + 1) * H] = M[:, H:]
        return out

    def rest_constraints(self) -> np.ndarray:
        """Rows E with E x = 0 meaning dq(0) = 0 and ddq(0) = 0 for each joint."""
        nj, H = self.nj, self.H
        rows = []
        for j in range(nj):
            r = np.zeros(self.size)
            r[nj + j * H : nj + (j + 1) * H] = 1.0  # sum a = 0
            rows.append(r)
            r = np.zeros(self.size)
            r[nj + nj * H + j * H : nj + nj * H + (j + 1) * H] = self.wl  # sum w l b = 0
            rows.append(r)
        return np.array(rows)


def limits(config: Mapping[str, Any] | None, nj: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``(v_max, a_max, theta_m)`` from ``config["motion"]``; the caller's robot limits, never a default."""
    mot = config.get("motion") if isinstance(config, Mapping) else None
    if not isinstance(mot, Mapping) or not {"v_max", "a_max", "theta_m"} <= set(mot):
        raise ConfigError("config: expected the robot's motion limits, a mapping with a 'motion' section holding "
                          "v_max [rad/s], a_max [rad/s^2] (one per joint) and theta_m [rad]")
    try:
        v_max = np.broadcast_to(np.asarray(mot["v_max"], dtype=np.float64), (nj,)).copy()
        a_max = np.broadcast_to(np.asarray(mot["a_max"], dtype=np.float64), (nj,)).copy()
        theta_m = float(mot["theta_m"])
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"config['motion']: expected v_max, a_max of {nj} values and a number theta_m: {exc}") from exc
    if not (np.all(v_max > 0) and np.all(a_max > 0) and np.isfinite(theta_m)):
        raise ConfigError("config['motion']: expected positive v_max, a_max and a finite theta_m")
    return v_max, a_max, theta_m


def _project_rest(st: _Structure, x: np.ndarray) -> np.ndarray:
    E = st.rest_constraints()
    return x - E.T @ np.linalg.solve(E @ E.T, E @ x)


def _scale_to_limits(st: _Structure, x: np.ndarray, box: np.ndarray, v_max, a_max, safety: float = 0.98) -> np.ndarray:
    """Scale the Fourier coefficients (about q0 = box centre) to the largest feasible amplitude."""
    q0, a, b = st.split(x)
    centre = box.mean(axis=1)
    half = (box[:, 1] - box[:, 0]) / 2
    s = np.inf
    for j in range(st.nj):
        ab = np.concatenate([a[j], b[j]])
        p = st.P @ ab
        s = min(s, half[j] / max(np.max(np.abs(p)), 1e-300))
        s = min(s, v_max[j] / max(np.max(np.abs(st.V @ ab)), 1e-300))
        s = min(s, a_max[j] / max(np.max(np.abs(st.A @ ab)), 1e-300))
    y = x.copy()
    y[: st.nj] = centre
    y[st.nj :] *= safety * s
    return y


def random_fourier(
    rng: np.random.Generator,
    base_freq: float,
    n_harmonics: int,
    duration: float,
    box: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    n_grid: int = 400,
) -> FourierTrajectory:
    """A random Fourier trajectory at rest at t = 0, scaled to use the box and the limits.

    Coefficients are standard normal, projected onto ``dq(0) = ddq(0) = 0``,
    and scaled by the largest factor that keeps the motion inside ``box``
    (centred on it) and within ``v_max`` [rad/s], ``a_max`` [rad/s^2].
    """
    nj = box.shape[0]
    t = np.arange(n_grid) / (n_grid * base_freq)
    st = _Structure(nj, n_harmonics, base_freq, t)
    x = np.concatenate([box.mean(axis=1), rng.standard_normal(2 * nj * n_harmonics)])
    x = _project_rest(st, x)
    x = _scale_to_limits(st, x, box, v_max, a_max)
    q0, a, b = st.split(x)
    return FourierTrajectory(base_freq, q0, a, b, duration)


def optimise_excitation(
    model: ArmModel,
    config: Mapping[str, Any],
    base_freq: float = 0.1,
    n_harmonics: int = 5,
    duration: float = 120.0,
    seed: int = 0,
    n_starts: int = 4,
    n_grid: int = 200,
    maxiter: int = 150,
    bp: BaseParameters | None = None,
) -> tuple[FourierTrajectory, dict]:
    """Minimise the regressor's condition number over the Fourier coefficients.

    Parameters
    ----------
    model : ArmModel
        The nominal model (kinematics, gravity, friction smoothing).
    config : mapping
        The robot's limits: a ``motion`` section with ``v_max``, ``a_max``, ``theta_m`` (`limits`).
    base_freq : float
        Fundamental frequency [Hz].
    n_harmonics : int
        Harmonics per joint ``H``.
    duration : float
        Length of the returned trajectory [s].
    seed : int
        Seed of the random starting points.
    n_starts : int
        Number of SLSQP runs from random feasible starts (the best is kept).
    n_grid : int
        Constraint and regressor samples per period.
    maxiter : int
        SLSQP iterations per start.

    Returns
    -------
    traj : FourierTrajectory
    info : dict
        ``condition_number`` and the optimiser's diagnostics.
    """
    nj = model.n_joints
    if nj != 2:
        raise DimensionError(f"model: expected a two-link arm for the paper's joint-space constraint, got {nj} joints")
    bp = base_parameters(model) if bp is None else bp
    v_max, a_max, theta_m = limits(config, nj)
    # the constraints hold on the grid; 3 % headroom keeps them between grid points too
    v_max, a_max = HEADROOM * v_max, HEADROOM * a_max
    l1, l2 = link_lengths(model)
    box = excitation_box(l1, l2, theta_m)
    t = np.arange(n_grid) / (n_grid * base_freq)
    st = _Structure(nj, n_harmonics, base_freq, t)

    rows, lo_b = [], []
    for j in range(nj):
        Pq = st.joint_matrix(st.P, j, True)
        Pv = st.joint_matrix(st.V, j, False)
        Pa = st.joint_matrix(st.A, j, False)
        rows += [Pq, -Pq, Pv, -Pv, Pa, -Pa]
        lo_b += [np.full(st.n, box[j, 0]), np.full(st.n, -box[j, 1]), np.full(st.n, -v_max[j]),
                 np.full(st.n, -v_max[j]), np.full(st.n, -a_max[j]), np.full(st.n, -a_max[j])]
    G = np.vstack(rows)
    g0 = np.concatenate(lo_b)  # G x >= g0
    E = st.rest_constraints()

    def design(x):
        q0, a, b = st.split(x)
        q = q0 + st.P @ np.hstack([a, b]).T
        dq = st.V @ np.hstack([a, b]).T
        ddq = st.A @ np.hstack([a, b]).T
        return _design(model, bp, q, dq, ddq)

    def objective(x):
        s = np.linalg.svd(design(x), compute_uv=False)
        return float(np.log(s[0] / max(s[-1], 1e-300)))

    cons = [
        {"type": "ineq", "fun": lambda x: G @ x - g0, "jac": lambda x: G},
        {"type": "eq", "fun": lambda x: E @ x, "jac": lambda x: E},
    ]
    rng = np.random.default_rng(seed)
    best = None
    runs = []
    for _ in range(n_starts):
        x0tr = random_fourier(rng, base_freq, n_harmonics, duration, box, v_max, a_max, n_grid)
        x0 = np.concatenate([x0tr.q0, x0tr.a.ravel(), x0tr.b.ravel()])
        sol = scipy.optimize.minimize(objective, x0, method="SLSQP", constraints=cons,
                                      options={"maxiter": maxiter, "ftol": 1e-9})
        x = sol.x
        viol = float(np.max(np.concatenate([g0 - G @ x, np.abs(E @ x)])))
        runs.append({"start_cond": float(np.exp(objective(x0))), "cond": float(np.exp(sol.fun)),
                     "success": bool(sol.success), "nit": int(sol.nit), "max_violation": viol})
        if viol <= 1e-7 and (best is None or sol.fun < best[0]):
            best = (sol.fun, x)
    if best is None:
        raise ConfigError("excitation: no optimisation run ended feasible; relax the limits or add starts")
    q0, a, b = st.split(best[1])
    traj = FourierTrajectory(base_freq, q0, a, b, duration)
    return traj, {"condition_number": regressor_condition(traj, model, bp), "runs": runs, "box": box.tolist(),
                  "v_max": v_max.tolist(), "a_max": a_max.tolist(), "theta_m": theta_m}


def load_excitation(path: str | Path) -> tuple[FourierTrajectory, FourierTrajectory, dict]:
    """Read an excitation file (e.g. the simulator's shipped ``vsadyn/sim/data/excitation.json``).

    The file is parsed and checked by `vsadyn.excitation.load_excitation`, the one
    reader of the format. Returns the identification trajectory, the held-out
    validation trajectory and the file's entries (trajectory and provenance).

    Parameters
    ----------
    path : str or Path
        An excitation JSON file.
    """
    p = Path(path)
    d = read_excitation(p)
    if d is None:
        raise DataFileError(f"excitation file {p}: no such file")
    if "val" not in d:
        raise DataFileError(f"excitation file {p}: missing key 'val' (the held-out trajectory)")
    return FourierTrajectory.from_dict(d), FourierTrajectory.from_dict(d["val"]), d
