"""The batched simulator of the DVSA arm.

Plant (link-referred, per joint)::

    M(q) q'' + C(q, q') q' + g(q) + tau_f,link(q') = tau_J + tau_ext
    B theta'' + tau_J + tau_f,motor(theta') = tau_m
    tau_J = K(t) (theta - q)

``K(t)`` follows the scenario's stiffness schedule: after a level change the
spring stiffness blends smoothly (smoothstep) from the old to the new value over
the model's ``switch_time``; the robot's torque report follows the same blend
of its data-sheet stiffness (`vsadyn.sim.sensors.reported_joint_torque`). A
payload (`vsadyn.sim.effects`) is part of link 2 from its grasp to its release:
the link constants change at those events, and the controller's gravity and
inertia feed-forward takes the declared payload from the same events.

The link dynamics are the closed form of
`vsadyn.twolink` (equal to Pinocchio's), so many runs are integrated at once:
the state of a batch is ``(4, 2, B)`` (q, theta, dq, dtheta; joint; run),
advanced by fixed-step RK4 (`vsadyn.sim.integrator.rk4_step`) at ``sim.rate``
(>= 2 kHz) with the motor torque held over each 1 kHz control period. Sensors
and controller run at 1 kHz (`vsadyn.sim.sensors`, `vsadyn.sim.controller`).
The loop runs compiled (`vsadyn.sim.compiled`: the same laws, one recording
per call); ``simulate(..., reference=True)`` runs the NumPy loop instead, the
reference the compiled plant is tested against.
Contact forces (`vsadyn.sim.contact`) are linear in time between control instants.

Reproducibility: every run draws from its own ``numpy.random.SeedSequence``
(from ``Scenario.seed``), split into independent streams for motion,
collisions and sensor noise, and a run's numbers do not depend on the other
runs simulated with it. Scenarios are cut into ``sim.n_batches`` fixed batches
(the NumPy loop steps the runs of a batch together); the compiled plant takes
the runs one at a time, each from its preparation to its recording (and the
sink's file, in the process that simulated it), handed out to ``n_workers``
processes (this one among them), so results are bit-identical whatever
``n_workers``.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .. import __version__, twolink
from ..errors import ConfigError, DimensionError, StiffnessLevelError
from ..model import ArmModel, Friction, friction_law
from ..payload import Payload
from ..recording import N_LEVELS, Recording, check_levels, velocity_alpha
from . import compiled
from .arm import nominal_arm, true_arm
from .config import config_hash, full_config
from .contact import Collision, collision_tracks, contact_torque, sample_collisions, switch_label
from .controller import GainScheduledPID
from .effects import PayloadSchedule, PlantEffects, RunEffects, dead_band, effect_scale, forward_fill, \
    level_switch_schedule, prepare_run_effects, smoothstep
from .integrator import rk4_step
from .motion import Reference, point_to_point_reference
from .sensors import VelocityEstimator, encoder_resolution, quantise, reported_joint_torque, white_noise

__all__ = ["Scenario", "PlantDynamics", "Trajectory", "integrate", "simulate", "stiffness_track"]


def _check_level_pair(lv: Any, where: str) -> tuple[int, int]:
    if np.ndim(lv) != 1 or np.shape(lv)[0] != 2:
        raise DimensionError(f"{where}: expected a pair of levels (l1, l2), got shape {np.shape(lv)}")
    l1, l2 = check_levels(lv, N_LEVELS, where).tolist()
    return int(l1), int(l2)


@dataclass
class Scenario:
    """One simulated run.

    Parameters
    ----------
    name : str
        Name of the recording.
    duration : float
        Length [s].
    seed : int or sequence of int
        Entropy of the run's ``SeedSequence``.
    levels : (l1, l2) or list of (t, (l1, l2))
        Constant stiffness levels, or a schedule (first entry at t = 0).
    reference : Reference, optional
        Joint reference; ``None`` draws random point-to-point motion.
    collisions : "random", or a list of `Collision`
        ``[]`` for collision-free motion.
    collision_links : tuple of int
        Links the random collisions may hit (0, 1).
    noise : bool
        Add sensor noise (encoder quantisation is always applied).
    meta : dict
        Extra entries for the recording's ``meta``.
    session_time : float
        When the run starts in its session [s], counted from the session's ``session.start``
        (the clock that drives the temperature and offset drifts of `vsadyn.sim.effects`).
    session_seed : int or sequence of int, optional
        Entropy of the session's own draws (what the offsets' zeroing at the session's start
        leaves), shared by every run of one session; None: the run's own seed (a run alone is
        a session).
    payload : vsadyn.Payload, optional
        A true payload on link 2 (``link`` -1 or 1) for the whole run, in place of the world's
        ``payload`` effect (e.g. `vsadyn.sim.payload_routine`).
    declared_payload : vsadyn.Payload, optional
        What the robot declares with ``payload`` (default: none).
    """

    name: str
    duration: float
    seed: Any
    levels: Any = (4, 4)
    reference: Reference | None = None
    collisions: Any = "random"
    collision_links: tuple = (0, 1)
    noise: bool = True
    meta: dict = field(default_factory=dict)
    session_time: float = 0.0
    session_seed: Any = None
    payload: Payload | None = None
    declared_payload: Payload | None = None

    def __post_init__(self) -> None:
        for name in ("payload", "declared_payload"):
            p = getattr(self, name)
            if p is not None and (not isinstance(p, Payload) or p.link not in (-1, 1)):
                raise ConfigError(f"scenario {self.name!r} {name}: expected a vsadyn.Payload on link 2 (link -1 or "
                                  f"1), got {p!r}")
        if self.declared_payload is not None and self.payload is None:
            raise ConfigError(f"scenario {self.name!r}: declared_payload needs the true payload (payload)")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"scenario {self.name!r}: duration expected > 0 s, got {self.duration!r}")
        lv = self.levels
        try:
            entries = list(lv)
        except TypeError as exc:
            raise StiffnessLevelError(f"scenario {self.name!r} levels: expected (l1, l2) or a schedule, got {lv!r}") from exc
        if not entries or not isinstance(entries[0], (tuple, list)):
            self.schedule = [(0.0, _check_level_pair(entries, f"scenario {self.name!r} levels"))]
        else:
            sched = []
            for i, entry in enumerate(lv):
                try:
                    t, pair = entry
                except (TypeError, ValueError) as exc:
                    raise ConfigError(
                        f"scenario {self.name!r} levels[{i}]: expected (t, (l1, l2)), got {entry!r}"
                    ) from exc
                sched.append((float(t), _check_level_pair(pair, f"scenario {self.name!r} levels[{i}]")))
            if not sched or sched[0][0] != 0.0:
                raise ConfigError(f"scenario {self.name!r}: a level schedule must start at t = 0")
            if any(b[0] <= a[0] for a, b in zip(sched, sched[1:])):
                raise ConfigError(f"scenario {self.name!r}: level schedule times must increase")
            self.schedule = sched
        if isinstance(self.collisions, str):
            if self.collisions != "random":
                raise ConfigError(f"scenario {self.name!r}: collisions expected 'random' or a list, got {self.collisions!r}")
        else:
            cols = list(self.collisions)
            for c in cols:
                if not isinstance(c, Collision):
                    raise ConfigError(f"scenario {self.name!r}: collisions expected Collision objects, got {type(c).__name__}")
            self.collisions = cols
        if self.reference is not None and not isinstance(self.reference, Reference):
            raise ConfigError(f"scenario {self.name!r}: reference expected a vsadyn.sim.motion.Reference")

    def seed_sequence(self) -> np.random.SeedSequence:
        s = self.seed
        ent = [int(v) for v in s] if isinstance(s, (tuple, list)) else int(s)
        return np.random.SeedSequence(ent)

    def session_seed_sequence(self) -> np.random.SeedSequence | None:
        """The session's ``SeedSequence`` (None without ``session_seed``)."""
        s = self.session_seed
        if s is None:
            return None
        ent = [int(v) for v in s] if isinstance(s, (tuple, list)) else int(s)
        return np.random.SeedSequence(ent)

    def describe(self) -> dict[str, Any]:
        """JSON-serialisable summary (for ``meta``)."""
        return {
            "name": self.name,
            "duration": float(self.duration),
            "seed": list(self.seed) if isinstance(self.seed, (tuple, list)) else int(self.seed),
            "levels": [[t, list(p)] for t, p in self.schedule],
            "reference": "point-to-point" if self.reference is None else "given",
            "collisions": "random" if isinstance(self.collisions, str) else [c.to_dict() for c in self.collisions],
            "collision_links": list(self.collision_links),
            "noise": bool(self.noise),
            "session_time": float(self.session_time),
            **({} if self.payload is None else {"payload": self.payload.to_dict()}),
            **({} if self.declared_payload is None else {"declared_payload": self.declared_payload.to_dict()}),
        }


def stiffness_track(
    schedule: Sequence[tuple[float, tuple[int, int]]], table: np.ndarray, t: np.ndarray, switch_time: float
) -> tuple[np.ndarray, np.ndarray]:
    """Commanded levels and spring stiffness on the grid ``t``.

    Returns ``levels`` (int8, shape (N, 2)) and ``K`` (shape (N, 2)) [N m/rad]:
    after a change at ``t_s`` the stiffness moves from the old to the new value
    as ``smoothstep((t - t_s) / switch_time)``.
    """
    t = np.asarray(t, dtype=np.float64)
    levels = np.empty((t.size, 2), dtype=np.int8)
    K = np.empty((t.size, 2))
    ji = np.arange(2)
    prev = None
    for i, (ts, pair) in enumerate(schedule):
        t_next = schedule[i + 1][0] if i + 1 < len(schedule) else np.inf
        sel = (t >= ts) & (t < t_next) if i > 0 else (t < t_next)
        if sel.all():  # one level pair on the whole grid (most runs): filled, not masked
            sel = slice(None)
        levels[sel] = pair
        k_new = table[ji, np.asarray(pair) - 1]
        if prev is None or switch_time <= 0:
            K[sel] = k_new
        else:
            s = np.clip((t[sel] - ts) / switch_time, 0.0, 1.0)[:, None]
            K[sel] = prev + (k_new - prev) * smoothstep(s)
        prev = k_new
    return levels, K


# ----------------------------------------------------------------- plant
class PlantDynamics:
    """Right-hand side of the plant, batched: state ``x`` of shape (4, 2, B) = (q, theta, dq, dtheta).

    Parameters
    ----------
    plant : ArmModel
    friction : bool
        Include link- and motor-side friction.
    hold : sequence of 4 bool, optional
        Hold (zero acceleration of) link 1, link 2, motor 1, motor 2; a held
        link joint is a locked joint (the other link's equation is solved with
        its own inertia). For physics checks.
    effects : PlantEffects, optional
        The unmodelled effects inside the dynamics (`vsadyn.sim.effects`); per
        step, ``band`` (dead band half-width, (2, B)) and ``factor`` (motor friction
        coefficients, `step_friction`) and ``link_extra`` (a torque on the links held over
        the period, (2, B)) may be set on the object before `derivative` is called.
    links : sequence of ArmModel, optional
        One link model per run (e.g. with a payload); the rigid-body constants
        then become arrays over the runs. ``plant`` still gives the actuators.
    """

    _LINK_CONSTANTS = ("alpha", "beta", "A", "I2", "G1c", "G1s", "G2c", "G2s", "ax", "ay")

    @staticmethod
    def link_constants(model: ArmModel) -> dict[str, float]:
        """The scalar constants of the closed-form link dynamics of one model."""
        p = twolink.TwoLinkParams.from_model(model)
        u1, h2, g0 = p.u1, p.h[1], p.g0
        return dict(alpha=p.alpha, beta=p.beta, A=p.I[0] + p.I[1] + p.m[1] * float(p.a @ p.a), I2=float(p.I[1]),
                    G1c=g0[0] * u1[1] - g0[1] * u1[0], G1s=g0[0] * u1[0] + g0[1] * u1[1],
                    G2c=g0[0] * h2[1] - g0[1] * h2[0], G2s=g0[0] * h2[0] + g0[1] * h2[1],
                    ax=float(p.a[0]), ay=float(p.a[1]))

    def __init__(self, plant: ArmModel, friction: bool = True, hold: Sequence[bool] | None = None,
                 effects: PlantEffects | None = None, links: Sequence[ArmModel] | None = None) -> None:
        self.p = twolink.TwoLinkParams.from_model(plant)
        self._constants_cache: dict[int, tuple[ArmModel, dict[str, float]]] = {}
        self.set_links([plant] if links is None else links)
        self.effects = effects
        self.band: np.ndarray | None = None
        self.factor: np.ndarray | None = None
        self.link_extra: np.ndarray | None = None
        self._fbuf: tuple | None = None
        self.Binv = (1.0 / np.asarray(plant.rotor_inertia, dtype=np.float64))[:, None]
        lf, mf = plant.link_friction, plant.motor_friction
        if not friction:
            lf = mf = Friction.zero(2)
        col = lambda k: np.stack([getattr(lf, k), getattr(mf, k)])[:, :, None]  # (2 sides, 2 joints, 1)
        self.fc, self.fv, self.fs = col("coulomb"), col("viscous"), col("stribeck")
        self.vs, self.vsm = col("v_stribeck"), col("v_smooth")
        self.friction = bool(friction) and bool(np.any(self.fc) or np.any(self.fv) or np.any(self.fs))
        self.hold = None if hold is None else np.asarray(hold, dtype=bool)
        if self.hold is not None and self.hold.shape != (4,):
            raise DimensionError(f"hold: expected 4 flags (link1, link2, motor1, motor2), got {self.hold.shape}")

    def set_links(self, links: Sequence[ArmModel]) -> None:
        """Set the rigid-body constants from one link model per run (one model: every run's).

        A constant that is the same for every run stays a scalar; the runs of a
        batch may change their links between control periods (a payload grasped
        or released).
        """
        per = []
        for m in links:
            hit = self._constants_cache.get(id(m))
            if hit is None or hit[0] is not m:  # the model is kept with its constants, so its id stays its own
                hit = self._constants_cache[id(m)] = (m, self.link_constants(m))
            per.append(hit[1])
        consts = {k: (per[0][k] if all(c[k] == per[0][k] for c in per) else np.array([c[k] for c in per]))
                  for k in self._LINK_CONSTANTS}
        for k in self._LINK_CONSTANTS:
            setattr(self, k, consts[k])
        # which of the terms that vanish for the shipped arm are present (checked once, not per call)
        self._beta, self._g1s, self._g2s, self._ay = (bool(np.any(consts[k])) for k in ("beta", "G1s", "G2s", "ay"))
        self._packed: tuple | None = None  # the compiled plant's rows of these constants (`derivative`)

    def step_friction(self, factor: np.ndarray | float, tau_J: np.ndarray | None) -> tuple:
        """The (Coulomb, viscous, Stribeck) coefficients of one control period, each (2 sides, 2, B).

        The motor side's are multiplied by ``factor`` (temperature, position) and
        its Coulomb level grows by ``load_mu |tau_J|`` (the load at the period's start).
        """
        fc, fv, fs = self.fc[1] * factor, self.fv[1] * factor, self.fs[1] * factor
        if tau_J is not None and self.effects is not None and self.effects.load_mu is not None:
            fc = fc + self.effects.load_mu * np.abs(tau_J)
        shape = (2,) + np.broadcast_shapes(np.shape(fc), np.shape(fv), np.shape(fs), self.fc.shape[1:])
        if self._fbuf is None or self._fbuf[0].shape != shape:  # the link rows are constant: set them once
            self._fbuf = tuple(np.empty(shape) for _ in range(3))
            for buf, c in zip(self._fbuf, (self.fc, self.fv, self.fs)):
                buf[0] = c[0]
        for buf, motor in zip(self._fbuf, (fc, fv, fs)):
            buf[1] = motor
        return self._fbuf

    def friction_torque(self, v: np.ndarray) -> np.ndarray:
        """Link and motor friction (`vsadyn.friction_law`) for velocities ``v`` of shape (2, 2, B) (side, joint, run)."""
        return friction_law(v, self.fc, self.fv, self.fs, self.vs, self.vsm)

    def derivative(
        self, x: np.ndarray, tau_m: np.ndarray, K: np.ndarray, F: np.ndarray, s: np.ndarray, on2: np.ndarray,
        tau_e: np.ndarray | None = None, reference: bool = False,
    ) -> np.ndarray:
        """dx/dt for state ``x`` (4, 2, B), motor torque ``tau_m`` (2, B), stiffness ``K`` (2, B).

        The contact force ``F`` (signed by its direction, shape (B,)) acts at
        distance ``s`` (B,) from the joint of link 2 where ``on2`` is 1, else of
        link 1 (`vsadyn.sim.contact.contact_torque`). ``tau_e`` (2, B), optional, is a
        further generalised external torque on the links [N m]. Evaluated by the
        compiled plant (`vsadyn.sim.compiled.plant_rhs`); ``reference=True`` evaluates
        the same expressions with NumPy (the compiled plant's reference in the tests).
        """
        if reference:
            return self._derivative_numpy(x, tau_m, K, F, s, on2, tau_e)
        x = np.asarray(x, dtype=np.float64)
        B = x.shape[-1]
        if self._packed is None or self._packed[0] != B or self._packed[4] is not self.effects:
            self._packed = (B, self._link_rows(B), plant_constants(self, B), effect_constants(self.effects, B),
                            self.effects)
        _, lc, pp, fe, _ = self._packed
        held = np.empty((B, compiled.N_HELD))
        held[:, compiled._TAU:compiled._TAU + 2] = np.broadcast_to(tau_m, (2, B)).T
        if self.factor is not None:
            for at, c in zip((compiled._FCM, compiled._FVM, compiled._FSM), self.factor):
                held[:, at:at + 2] = np.broadcast_to(c[1], (2, B)).T
        else:
            for at, c in zip((compiled._FCM, compiled._FVM, compiled._FSM), (self.fc, self.fv, self.fs)):
                held[:, at:at + 2] = c[1, :, 0]
        held[:, compiled._BAND:compiled._BAND + 2] = 0.0 if self.band is None else np.broadcast_to(self.band, (2, B)).T
        held[:, compiled._CAB:compiled._CAB + 2] = 0.0 if self.link_extra is None else \
            np.broadcast_to(self.link_extra, (2, B)).T
        flags = rhs_flags(self, band=self.band is not None, cable=self.link_extra is not None,
                          external=tau_e is not None)
        vec = lambda a, shape: np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), shape))
        out = np.empty((8, B))
        compiled.plant_rhs(np.ascontiguousarray(x.reshape(8, B)), lc, pp, fe, held, vec(K, (2, B)), vec(F, (B,)),
                           vec(s, (B,)), vec(on2, (B,)), vec(0.0 if tau_e is None else tau_e, (2, B)), flags, out)
        return out.reshape(4, 2, B)

    def _link_rows(self, B: int) -> np.ndarray:
        """The current link constants as rows of `compiled` (B, `compiled.N_LINK`)."""
        return np.ascontiguousarray(np.stack([np.broadcast_to(np.asarray(getattr(self, k), dtype=np.float64), (B,))
                                              for k in self._LINK_CONSTANTS], axis=1))

    def _derivative_numpy(self, x: np.ndarray, tau_m: np.ndarray, K: np.ndarray, F: np.ndarray, s: np.ndarray,
                          on2: np.ndarray, tau_e: np.ndarray | None = None) -> np.ndarray:
        """`derivative` in NumPy: the reference of the compiled plant (and the NumPy loop's right-hand side)."""
        q, th = x[0], x[1]
        cq, sq = np.cos(q), np.sin(q)
        c1, c2, s1, s2 = cq[0], cq[1], sq[0], sq[1]
        d1, d2 = x[2, 0], x[2, 1]
        if self._beta:
            P = self.alpha * c2 + self.beta * s2
            hh = self.beta * c2 - self.alpha * s2
        else:
            P = self.alpha * c2
            hh = -self.alpha * s2
        m11 = self.A + 2.0 * P
        m12 = self.I2 + P
        c12 = c1 * c2 - s1 * s2
        if self._g2s:
            g2 = self.G2c * c12 + self.G2s * (s1 * c2 + c1 * s2)
        else:
            g2 = self.G2c * c12
        g1 = (self.G1c * c1 + self.G1s * s1 if self._g1s else self.G1c * c1) + g2
        fx, band, fac = self.effects, self.band, self.factor
        if fx is None and band is None:
            tauJ = K * (th - q)
        else:
            d = th - q if band is None else dead_band(th - q, band)
            tauJ = K * d if fx is None else fx.spring(d, x, K)
        lever = self.ax * c2 + self.ay * s2 if self._ay else self.ax * c2
        Fs2 = F * on2 * s
        rhs1 = tauJ[0] + F * (s + on2 * lever) - hh * (2.0 * d1 + d2) * d2 - g1
        rhs2 = tauJ[1] + Fs2 + hh * d1 * d1 - g2
        if tau_e is not None:
            rhs1 = rhs1 + tau_e[0]
            rhs2 = rhs2 + tau_e[1]
        dm = tau_m - tauJ
        if self.friction:
            if fac is None:
                f = self.friction_torque(x[2:4])
            else:  # this control period's coefficients (temperature, position, load; `step_friction`)
                f = friction_law(x[2:4], fac[0], fac[1], fac[2], self.vs, self.vsm)
            rhs1 = rhs1 - f[0, 0]
            rhs2 = rhs2 - f[0, 1]
            dm = dm - f[1]
        if fx is not None:
            rip = fx.motor_torque(th)
            if rip is not None:
                dm = dm - rip
        cab = self.link_extra
        if cab is not None:
            rhs1 = rhs1 + cab[0]
            rhs2 = rhs2 + cab[1]
        out = np.empty_like(x)
        out[0:2] = x[2:4]
        h = self.hold
        if h is None or not (h[0] or h[1]):
            det = m11 * self.I2 - m12 * m12
            out[2, 0] = (self.I2 * rhs1 - m12 * rhs2) / det
            out[2, 1] = (m11 * rhs2 - m12 * rhs1) / det
        elif h[0] and h[1]:
            out[2] = 0.0
        elif h[0]:
            out[2, 0], out[2, 1] = 0.0, rhs2 / self.I2
        else:
            out[2, 0], out[2, 1] = rhs1 / m11, 0.0
        out[3] = dm * self.Binv
        if h is not None:
            out[3, h[2:]] = 0.0
        return out

    def energy(self, x: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Total mechanical energy [J] of states ``x`` (4, 2, B): link kinetic + potential + rotor + spring."""
        q = np.moveaxis(x[0], 0, -1)
        dq = np.moveaxis(x[2], 0, -1)
        T = twolink.kinetic_energy(self.p, q, dq)
        V = twolink.potential_energy(self.p, q)
        Tm = 0.5 * np.sum(x[3] ** 2 / self.Binv, axis=0)
        Vs = 0.5 * np.sum(K * (x[1] - x[0]) ** 2, axis=0)
        return T + V + Tm + Vs


@dataclass
class Trajectory:
    """Result of `integrate`: arrays of shape (N, B, 2) sampled at ``t`` (shape (N,)) [SI units]."""

    t: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    dq: np.ndarray
    dtheta: np.ndarray
    energy: np.ndarray  # shape (N, B) [J]


def integrate(
    plant: ArmModel,
    x0: np.ndarray,
    duration: float,
    rate: float = 2000.0,
    tau_m: np.ndarray | float = 0.0,
    tau_ext: np.ndarray | float = 0.0,
    levels: tuple[int, int] = (4, 4),
    friction: bool = True,
    hold: Sequence[bool] | None = None,
    out_every: int = 1,
    reference: bool = False,
) -> Trajectory:
    """Integrate the open-loop plant with constant motor and external torques (for physics checks).

    Parameters
    ----------
    plant : ArmModel
    x0 : ndarray, shape (B, 8)
        Initial states ``[q1, q2, dq1, dq2, theta1, theta2, dtheta1, dtheta2]``.
    duration : float
        [s].
    rate : float
        RK4 rate [Hz].
    tau_m, tau_ext : float or ndarray, shape (B, 2)
        Constant motor torque and external joint torque [N m].
    levels : (l1, l2)
        Stiffness levels.
    friction : bool
    hold : 4 bools, optional
        See `PlantDynamics`.
    out_every : int
        Keep every ``out_every``-th step.
    reference : bool
        Step with the NumPy right-hand side and `rk4_step` instead of the compiled plant
        (`vsadyn.sim.compiled.open_loop`); the reference of the tests.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.ndim != 2 or x0.shape[1] != 8:
        raise DimensionError(f"x0: expected shape (B, 8), got {x0.shape}")
    B = x0.shape[0]
    dyn = PlantDynamics(plant, friction=friction, hold=hold)
    lv = _check_level_pair(levels, "levels")
    K = np.broadcast_to(plant.stiffness(np.array(lv))[:, None], (2, B)).copy()
    tm = np.broadcast_to(np.asarray(tau_m, dtype=np.float64), (B, 2)).T.copy()
    te = np.broadcast_to(np.asarray(tau_ext, dtype=np.float64), (B, 2)).T.copy()
    x = np.stack([x0[:, 0:2].T, x0[:, 4:6].T, x0[:, 2:4].T, x0[:, 6:8].T])
    n = int(round(duration * rate))
    h = 1.0 / rate
    zero = np.zeros(B)
    ext = te if np.any(te) else None
    if reference:  # the NumPy right-hand side and `rk4_step`, one step of the batch at a time

        def f(xx, tau, KK, F, s, on2):
            return dyn.derivative(xx, tau, KK, F, s, on2, tau_e=ext, reference=True)

        held = (tm, K, zero, zero, zero)  # every input held over the run
        rec = [x.copy()]
        for k in range(n):
            x = rk4_step(f, x, h, (held, held, held))
            if (k + 1) % out_every == 0:
                rec.append(x.copy())
        X = np.stack(rec)  # (N, 4, 2, B)
    else:
        u = np.zeros((B, compiled.N_HELD))
        u[:, compiled._TAU:compiled._TAU + 2] = tm.T
        for at, c in zip((compiled._FCM, compiled._FVM, compiled._FSM), (dyn.fc, dyn.fv, dyn.fs)):
            u[:, at:at + 2] = c[1, :, 0]
        Xc = np.empty((n // out_every + 1, 8, B))
        compiled.open_loop(np.ascontiguousarray(x.reshape(8, B)), dyn._link_rows(B), plant_constants(dyn, B),
                           effect_constants(None, B), u, np.ascontiguousarray(K), np.ascontiguousarray(te),
                           rhs_flags(dyn, band=False, cable=False, external=ext is not None), n, h, int(out_every), Xc)
        X = Xc.reshape(-1, 4, 2, B)
    t = np.arange(X.shape[0]) * h * out_every
    E = np.stack([dyn.energy(xx, K) for xx in X])
    tr = lambda a: np.moveaxis(a, -1, 1)  # (N, 2, B) -> (N, B, 2)
    return Trajectory(t=t, q=tr(X[:, 0]), theta=tr(X[:, 1]), dq=tr(X[:, 2]), dtheta=tr(X[:, 3]), energy=E)


# -------------------------------------------------------- closed loop runs
def _prepare(sc: Scenario, plant: ArmModel, nominal: ArmModel, ctrl: GainScheduledPID, cfg: Mapping[str, Any]) -> dict:
    """Everything of one run that does not depend on the closed loop: reference, levels, contacts, plan."""
    fs = float(cfg["controller"]["rate"])
    n_w = int(round(float(cfg["sim"]["warmup"]) * fs))
    n = int(round(sc.duration * fs))
    N = n_w + n
    t = -n_w / fs + np.arange(N + 1) / fs
    ss = sc.seed_sequence()
    s_motion, s_coll, s_noise, s_effects = ss.spawn(4)  # the first three as before the effects existed
    s_switch, s_run = s_effects.spawn(2)
    l1, l2 = ctrl.params.link_lengths
    if sc.reference is None:
        ref = point_to_point_reference(np.random.default_rng(s_motion), (N + 1) / fs, fs, l1, l2, cfg["motion"],
                                       t0=-n_w / fs)
        q_r, dq_r, ddq_r = ref.sample(t)
    else:
        q_r, dq_r, ddq_r = sc.reference.sample(t)
    schedule = sc.schedule
    ep = cfg["effects"]["engagement_play"]
    if (effect_scale(cfg, "engagement_play") > 0 and (cfg["session"]["operation"] or ep["calibration"])
            and len(schedule) == 1 and schedule[0][1][0] == schedule[0][1][1]):  # switches during motion
        schedule = level_switch_schedule(np.random.default_rng(s_switch), schedule[0][1][0], sc.duration,
                                         ep["interval"], ep["hold"], N_LEVELS)
    levels, K = stiffness_track(schedule, plant.stiffness_table, t, float(plant.switch_time))
    # what the robot's torque report multiplies the deflection with: its data sheet's stiffness, blended
    # through a switch as the spring engages (`vsadyn.sim.sensors.reported_joint_torque`)
    _, K_rep = stiffness_track(schedule, nominal.stiffness_table, t, float(nominal.switch_time))
    rest = np.all(dq_r == 0.0, axis=1) & np.all(ddq_r == 0.0, axis=1)
    fx = prepare_run_effects(cfg, s_run, t, float(cfg["session"]["start"]) + float(sc.session_time),
                             [ts for ts, _ in schedule[1:]], l2, rest=rest, session_seed=sc.session_seed_sequence())
    if sc.payload is not None:  # the scenario's own payload, in place of the world's
        fx.payload = PayloadSchedule([-np.inf], ["start"], [sc.payload], [sc.declared_payload or Payload(0.0)])
    segments = [(0, plant)]  # (first grid sample, link model) of each stretch of one payload
    plan_models: list[tuple[int, int, ArmModel]] = []  # the stretches the controller plans with a declared payload
    if fx.payload is not None:
        idx = fx.payload.index(t)
        starts = [0] + (np.flatnonzero(idx[1:] != idx[:-1]) + 1).tolist()
        stops = starts[1:] + [t.size]
        segments = [(a, plant.with_payload(fx.payload.true[idx[a]])) for a in starts]
        plan_models = [(a, b, nominal.with_payload(fx.payload.declared[idx[a]])) for a, b in zip(starts, stops)
                       if fx.payload.declared[idx[a]].mass > 0]
        plant = segments[0][1]
    if not cfg["sim"]["contacts"]:
        cols: list[Collision] = []
    elif isinstance(sc.collisions, str):
        cols = sample_collisions(np.random.default_rng(s_coll), sc.duration, sc.collision_links, (l1, l2),
                                 cfg["collision"])
    else:
        cols = list(sc.collisions)
    tracks = collision_tracks(cols, t)
    theta_d, tau_ff = ctrl.plan(q_r, ddq_r, levels)
    for a, b, m in plan_models:  # the controller compensates the payload the robot declares
        theta_d[a:b], tau_ff[a:b] = ctrl.plan(q_r[a:b], ddq_r[a:b], levels[a:b],
                                              params=twolink.TwoLinkParams.from_model(m))
    p_true = twolink.TwoLinkParams.from_model(plant)
    q0, dq0 = q_r[0], dq_r[0]
    th0 = q0 + twolink.gravity(p_true, q0) / K[0]
    return dict(scenario=sc, n_w=n_w, n=n, N=N, t=t, q_r=q_r, dq_r=dq_r, ddq_r=ddq_r, levels=levels, K=K,
                collisions=cols, tracks=tracks, theta_d=theta_d, tau_ff=tau_ff,
                x0=np.stack([q0, th0, dq0, dq0]), noise_seed=s_noise, effects=fx, plant=plant, schedule=schedule,
                K_rep=K_rep, segments=segments)


def _stack(preps: list[dict], key: str, N: int, pad: str) -> np.ndarray:
    """Stack per-run arrays of shape (N_j + 1, ...) to (N + 1, ..., B), padded at the end (a run alone: a view)."""
    if len(preps) == 1:
        a = preps[0][key] if key in preps[0] else preps[0]["tracks"][key]
        if a.shape[0] == N + 1:
            return a[..., None]
    out = []
    for p in preps:
        a = p[key] if key in p else p["tracks"][key]
        extra = N + 1 - a.shape[0]
        if extra:
            widths = [(0, extra)] + [(0, 0)] * (a.ndim - 1)
            a = np.pad(a, widths, mode="edge" if pad == "edge" else "constant")
        out.append(a)
    return np.stack(out, axis=-1)


def _run_batch(preps: list[dict], plant: ArmModel, ctrl: GainScheduledPID, cfg: Mapping[str, Any],
               progress: bool = False, position: int = 0, reference: bool = False) -> dict[str, np.ndarray]:
    """Integrate a batch of prepared runs in closed loop; arrays of shape (N, 2, B).

    The compiled plant (`vsadyn.sim.compiled.closed_loop`) integrates the batch; ``reference=True`` runs
    the NumPy loop of the same laws instead (one control period of the whole batch at a time: the
    reference the compiled plant is tested against, `vsadyn.sim.compiled.RECORDING_RTOL`). A run's
    samples after its own end (a batch's runs may differ in length) are left unset by the compiled plant.
    """
    fs = float(cfg["controller"]["rate"])
    rate = float(cfg["sim"]["rate"])
    nsub = int(round(rate / fs))
    if rate < 2000.0:
        raise ConfigError(f"sim.rate: expected at least 2000 Hz, got {rate}")
    if abs(nsub * fs - rate) > 1e-9 * rate:
        raise ConfigError(f"sim.rate: expected an integer multiple of the controller rate {fs} Hz, got {rate}")
    B = len(preps)
    N = max(p["N"] for p in preps)
    qr = _stack(preps, "q_r", N, "edge")
    dqr = _stack(preps, "dq_r", N, "zero")
    thd = _stack(preps, "theta_d", N, "edge")
    tff = _stack(preps, "tau_ff", N, "edge")
    Kt = _stack(preps, "K", N, "edge")
    lvi = _stack(preps, "levels", N, "edge").astype(np.int64) - 1
    Fs = _stack(preps, "signed", N, "zero")
    link = _stack(preps, "link", N, "zero")
    pt = _stack(preps, "point", N, "zero")
    # contact geometry for the step k -> k+1: that of whichever end is in contact
    nxt = link[1:] >= 0
    S = np.where(nxt, pt[1:], pt[:-1])
    L1 = np.where(nxt, link[1:] == 1, link[:-1] == 1).astype(np.float64)
    Kchange = np.any(Kt[1:] != Kt[:-1], axis=(1, 2))
    fxs: list[RunEffects] = [p["effects"] for p in preps]
    links = [p["plant"] for p in preps] if any(fx.payload is not None for fx in fxs) else None
    dyn = PlantDynamics(plant, friction=bool(cfg["sim"]["friction"]),
                        effects=PlantEffects.stack([PlantEffects.from_config(p.get("cfg", cfg)) for p in preps]),
                        links=links)
    # the control periods at which some run's links change (a payload grasped or released) and its new links
    link_changes: dict[int, list[ArmModel]] = {}
    if links is not None:
        cur = list(links)
        for k in sorted({a for p in preps for a, _ in p["segments"][1:]}):
            for j, p in enumerate(preps):
                for a, m in p["segments"][1:]:
                    if a == k:
                        cur[j] = m
            link_changes[k] = list(cur)

    def per_run(attr: str, fill: float) -> np.ndarray | None:  # a per-run effect array stacked to (N + 1, ..., B)
        if all(getattr(fx, attr) is None for fx in fxs):
            return None
        arrs = []
        for p, fx in zip(preps, fxs):
            a = getattr(fx, attr)
            a = np.full((p["N"] + 1,) + ((2,) if attr in ("dead_band", "friction_factor") else ()), fill) \
                if a is None else a
            arrs.append(np.pad(a, [(0, N + 1 - a.shape[0])] + [(0, 0)] * (a.ndim - 1), mode="edge"))
        return np.stack(arrs, axis=-1)

    band, fric = per_run("dead_band", 0.0), per_run("friction_factor", 1.0)
    jit, dropped = per_run("jitter", 0.0), per_run("dropped", False)
    def per_run_constant(attr: str) -> tuple | None:  # (amplitude, periods, phase), each (2, B); zero when off
        if all(getattr(fx, attr) is None for fx in fxs):
            return None
        zero = (np.zeros(2),) * 3
        parts = [getattr(fx, attr) or zero for fx in fxs]
        return tuple(np.stack([np.asarray(p[i], dtype=np.float64) for p in parts], axis=-1) for i in range(3))

    enc = per_run_constant("encoder")
    pos = per_run_constant("position")
    load = dyn.effects is not None and dyn.effects.load_mu is not None
    cable = dyn.effects is not None and dyn.effects.cable_k is not None
    sens = cfg["sensors"]
    if float(sens["rate"]) != fs:
        raise ConfigError(f"sensors.rate: expected the controller rate {fs} Hz, got {sens['rate']}")
    res_q = encoder_resolution(sens["link_encoder_counts"])
    res_th = encoder_resolution(sens["motor_encoder_counts"])
    cutoff = float(sens["velocity_cutoff"])
    x = np.stack([p["x0"] for p in preps], axis=-1)  # (4, 2, B)
    if not reference:
        return _run_compiled(preps, ctrl, cfg, dyn, x, N, nsub, rate, qr, dqr, thd, tff, Kt, lvi, Fs, S, L1,
                             {"fric": fric, "band": band, "jit": jit, "dropped": dropped, "enc": enc, "pos": pos,
                              "load": load, "cable": cable})

    def measure(x: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The encoders' readings at sample k: taken late by the jitter, the link one with its periodic error."""
        qs, ths = x[0], x[1]
        if jit is not None:
            qs, ths = qs + jit[k] * x[2], ths + jit[k] * x[3]
        if enc is not None:
            qs = qs + enc[0] * np.sin(enc[1] * qs + enc[2])
        return quantise(qs, res_q), quantise(ths, res_th)

    # the robot's sensors: quantised encoders and causal velocity estimates, started at the true velocity
    qm, thm = measure(x, 0)
    est_q = VelocityEstimator(qm, fs, cutoff, v0=x[2])
    est_th = VelocityEstimator(thm, fs, cutoff, v0=x[3])
    vq, vth = est_q.v, est_th.v
    ctrl.reset(B)
    h = 1.0 / rate
    fr = np.array([[i / nsub, (i + 0.5) / nsub, (i + 1) / nsub] for i in range(nsub)]).reshape(-1, 1)
    Q = np.empty((N, 2, B)); TH = np.empty_like(Q); DQ = np.empty_like(Q); DTH = np.empty_like(Q)
    VQ = np.empty_like(Q); VTH = np.empty_like(Q); TAU = np.empty_like(Q)
    QM = np.empty_like(Q); THM = np.empty_like(Q)
    f = dyn._derivative_numpy
    gap = np.ones(B)  # samples since the last one received (a dropped sample is not seen by the controller)
    steps = range(N)
    if progress:
        from tqdm import tqdm

        if mp.current_process().name != "MainProcess":
            import threading

            tqdm.set_lock(threading.RLock())  # no inter-process lock (it would leak a semaphore)
        steps = tqdm(steps, desc=f"batch {position}", position=position, leave=False, mininterval=1.0)
    for k in steps:
        if k > 0:
            if dropped is None:
                qm, thm = measure(x, k)
                vq, vth = est_q.step(qm), est_th.step(thm)
            else:  # a dropped sample holds every reading; the next one differences over the gap
                qn, thn = measure(x, k)
                drop = dropped[k]
                keep = ~drop
                vq_n, vth_n = est_q.step_over(qn, gap, keep), est_th.step_over(thn, gap, keep)
                qm, thm = np.where(drop, qm, qn), np.where(drop, thm, thn)
                vq, vth = vq_n, vth_n
                gap = np.where(drop, gap + 1.0, 1.0)
        Q[k] = x[0]; TH[k] = x[1]; DQ[k] = x[2]; DTH[k] = x[3]; VQ[k] = vq; VTH[k] = vth
        QM[k] = qm; THM[k] = thm
        tau = ctrl.step(thd[k], tff[k], qr[k], dqr[k], lvi[k], qm, vq, thm, vth)
        TAU[k] = tau
        K0 = Kt[k]
        Fp = Fs[k] + fr * (Fs[k + 1] - Fs[k])  # (3 nsub, B)
        Kp = (K0 + fr[:, :, None] * (Kt[k + 1] - K0)) if Kchange[k] else None
        sk, lk = S[k], L1[k]
        if band is not None:
            dyn.band = band[k]
        if fric is not None or pos is not None or load:
            fac = 1.0 if fric is None else fric[k]
            if pos is not None:
                fac = fac * (1.0 + pos[0] * np.sin(pos[1] * x[0] + pos[2]))
            dJ = x[1] - x[0] if band is None else dead_band(x[1] - x[0], band[k])
            dyn.factor = dyn.step_friction(fac, K0 * dJ if load else None)
        if cable:
            dyn.link_extra = dyn.effects.link_torque(x[0], x[2])  # the cable's torque, held over the period
        if k in link_changes:
            dyn.set_links(link_changes[k])
        for i in range(nsub):  # the motor torque held, the stiffness and the contact force at t, t + h/2, t + h
            Ks = (K0, K0, K0) if Kp is None else (Kp[3 * i], Kp[3 * i + 1], Kp[3 * i + 2])
            x = rk4_step(f, x, h, ((tau, Ks[0], Fp[3 * i], sk, lk), (tau, Ks[1], Fp[3 * i + 1], sk, lk),
                                   (tau, Ks[2], Fp[3 * i + 2], sk, lk)))
    return dict(Q=Q, TH=TH, DQ=DQ, DTH=DTH, VQ=VQ, VTH=VTH, TAU=TAU, QM=QM, THM=THM)


def _run_compiled(preps: list[dict], ctrl: GainScheduledPID, cfg: Mapping[str, Any], dyn: PlantDynamics,
                  x: np.ndarray, N: int, nsub: int, rate: float, qr: np.ndarray, dqr: np.ndarray, thd: np.ndarray,
                  tff: np.ndarray, Kt: np.ndarray, lvi: np.ndarray, Fs: np.ndarray, S: np.ndarray, L1: np.ndarray,
                  fx: dict[str, Any]) -> dict[str, np.ndarray]:
    """`_run_batch` on the compiled plant: the batch's arrays packed for `compiled.closed_loop`."""
    B = len(preps)
    fs = float(cfg["controller"]["rate"])
    sens = cfg["sensors"]
    c = np.ascontiguousarray
    n_seg = max(len(p["segments"]) for p in preps)
    lc_seg = np.zeros((B, n_seg, compiled.N_LINK))
    seg_k = np.full((B, n_seg), N + 1, dtype=np.int64)
    for j, p in enumerate(preps):
        for i, (a, m) in enumerate(p["segments"]):
            consts = PlantDynamics.link_constants(m)
            lc_seg[j, i] = [consts[k] for k in PlantDynamics._LINK_CONSTANTS]
            seg_k[j, i] = a
    pp = plant_constants(dyn, B)
    fe = effect_constants(dyn.effects, B)
    fz = lambda shape: np.zeros(shape)
    one = lambda a, shape, fill: np.full(shape, fill) if a is None else c(a, dtype=np.float64)
    trip = lambda t: fz((3, 2, B)) if t is None else c(np.stack([np.broadcast_to(a, (2, B)) for a in t]))
    eff = dyn.effects
    cab = fz((5, 2, B))
    if fx["cable"]:
        cab = c(np.stack([np.broadcast_to(np.asarray(a, dtype=np.float64), (2, B)) for a in
                          (eff.cable_k, eff.cable_a, eff.cable_rest, eff.cable_h, eff.cable_rate)]))
    load_mu = c(np.broadcast_to(eff.load_mu, (2, B))) if fx["load"] else fz((2, B))
    flags = rhs_flags(dyn, band=fx["band"] is not None, cable=fx["cable"])
    flags = np.concatenate([flags, [fx["fric"] is not None or fx["pos"] is not None or fx["load"],
                                    fx["jit"] is not None, fx["enc"] is not None, fx["dropped"] is not None,
                                    fx["pos"] is not None, fx["load"]]])
    fr = np.array([[i / nsub, (i + 0.5) / nsub, (i + 1) / nsub] for i in range(nsub)]).reshape(-1)
    out = {key: np.empty((N, 2, B)) for key in ("Q", "TH", "DQ", "DTH", "VQ", "VTH", "TAU", "QM", "THM")}
    args = (c(x.reshape(8, B)), lc_seg, seg_k, pp, fe, flags, np.array([p["N"] for p in preps], dtype=np.int64),
            nsub, 1.0 / rate, fr, fs, velocity_alpha(float(sens["velocity_cutoff"]), fs),
            encoder_resolution(sens["link_encoder_counts"]), encoder_resolution(sens["motor_encoder_counts"]),
            c(thd), c(tff), c(qr), c(dqr), c(lvi, dtype=np.int64), c(ctrl.gains), ctrl.dt, ctrl.integral_limit,
            c(ctrl.tau_max), c(Kt), c(Fs), c(S), c(L1), c(dyn.fc[1, :, 0]), c(dyn.fv[1, :, 0]), c(dyn.fs[1, :, 0]),
            one(fx["fric"], (N + 1, 2, B), 1.0), one(fx["band"], (N + 1, 2, B), 0.0),
            one(fx["jit"], (N + 1, B), 0.0),
            np.zeros((N + 1, B), dtype=bool) if fx["dropped"] is None else c(fx["dropped"], dtype=bool),
            trip(fx["enc"]), trip(fx["pos"]), load_mu, cab) + tuple(out[k] for k in out)
    compiled.closed_loop(0, B, *args)
    return out


def plant_constants(dyn: PlantDynamics, B: int) -> np.ndarray:
    """The plant's constants of `compiled` for ``B`` runs, shape (B, `compiled.N_PLANT`)."""
    pp = np.zeros((B, compiled.N_PLANT))
    pp[:, compiled._BINV:compiled._BINV + 2] = dyn.Binv[:, 0]
    pp[:, compiled._FCL:compiled._FCL + 2] = dyn.fc[0, :, 0]
    pp[:, compiled._FVL:compiled._FVL + 2] = dyn.fv[0, :, 0]
    pp[:, compiled._FSL:compiled._FSL + 2] = dyn.fs[0, :, 0]
    pp[:, compiled._IVS:compiled._IVS + 4] = (1.0 / dyn.vs[:, :, 0]).reshape(4)  # as `friction_law` divides
    pp[:, compiled._IVSM:compiled._IVSM + 4] = (1.0 / dyn.vsm[:, :, 0]).reshape(4)
    return pp


def effect_constants(eff: PlantEffects | None, B: int) -> np.ndarray:
    """The plant effects of `compiled` for ``B`` runs, shape (B, `compiled.N_EFFECT`) (zero where off)."""
    fe = np.zeros((B, compiled.N_EFFECT))
    if eff is None:
        return fe
    for at, name in ((compiled._HARD, "hardening"), (compiled._HINV, "hardening_inv_torque"),
                     (compiled._HYST, "hysteresis"), (compiled._HRATE, "hysteresis_rate"),
                     (compiled._RAMP, "ripple_amp"), (compiled._RK, "ripple_k"), (compiled._RPH, "ripple_phase")):
        v = getattr(eff, name)
        if v is not None and (name != "hysteresis_rate" or eff.hysteresis is not None):
            fe[:, at:at + 2] = np.broadcast_to(np.asarray(v, dtype=np.float64), (2, B)).T
    return fe


def rhs_flags(dyn: PlantDynamics, band: bool, cable: bool, external: bool = False) -> np.ndarray:
    """The switches of `compiled._rhs` for ``dyn``: friction, dead band, hardening, hysteresis, ripple, cable,
    external torque, and the four holds."""
    eff = dyn.effects
    hold = np.zeros(4, dtype=bool) if dyn.hold is None else dyn.hold
    return np.array([dyn.friction, band, eff is not None and eff.hardening is not None,
                     eff is not None and eff.hysteresis is not None, eff is not None and eff.ripple_amp is not None,
                     cable, external, *hold], dtype=bool)


def _finish(prep: dict, out: dict, j: int, plant: ArmModel, nominal: ArmModel, cfg: Mapping[str, Any],
            chash: str) -> Recording:
    """The recording of run ``j`` of a batch: measured signals, noise, ground truth, meta."""
    sc: Scenario = prep["scenario"]
    fs = float(cfg["controller"]["rate"])
    sens = cfg["sensors"]
    a, b = prep["n_w"], prep["n_w"] + prep["n"]
    # a run's own samples, compact: a view where the batch is the run alone (the arrays are the recording's
    # own then), a copy where it is one of several
    take = lambda key: np.ascontiguousarray(out[key][a:b, :, j]) if out[key].shape[2] > 1 else out[key][a:b, :, 0]
    q_true = take("Q")
    q_m, th_m = take("QM"), take("THM")  # the readings the controller saw
    levels = prep["levels"][a:b]
    tau_J = reported_joint_torque(th_m, q_m, prep["K_rep"][a:b])
    tau_m = take("TAU")
    if sc.noise:
        rng = np.random.default_rng(prep["noise_seed"])  # one stream: the joint torque's noise, then the current's
        tau_J = tau_J + white_noise(rng, tau_J.shape, sens["tau_J_noise"])
        tau_m = tau_m + white_noise(rng, tau_m.shape, sens["tau_m_noise"])
    fx: RunEffects = prep["effects"]
    if fx.offsets is not None:
        tau_J, tau_m = tau_J + fx.offsets[0][a:b], tau_m + fx.offsets[1][a:b]
    if fx.coloured is not None and sc.noise:
        tau_J, tau_m = tau_J + fx.coloured[0][a:b], tau_m + fx.coloured[1][a:b]
    valid = None
    t_rec = np.arange(prep["n"]) / fs
    if fx.jitter is not None:
        t_rec = t_rec + fx.jitter[a:b]
    if fx.dropped is not None:
        valid = ~fx.dropped[a:b]
        valid[0] = True  # a recording starts with a received sample
        tau_J, tau_m = forward_fill(tau_J, valid), forward_fill(tau_m, valid)
    tr = {k: v[a:b] for k, v in prep["tracks"].items()}
    p = twolink.TwoLinkParams.from_model(prep["plant"])
    tau_ext = contact_torque(q_true, tr["signed"], tr["point"], tr["link"], p.a)
    label = switch_label(tr["force"], cfg["collision"]["switch_threshold"])
    cols = [c.to_dict() for c in prep["collisions"]]
    desc = sc.describe()
    constant = len(sc.schedule) == 1 and len(set(sc.schedule[0][1])) == 1
    meta = {
        "name": sc.name,
        "seed": desc["seed"],
        "scenario": desc,
        "level": int(sc.schedule[0][1][0]) if constant else None,
        "config_hash": chash,
        "version": __version__,
        "plant": plant.name,
        "plant_deviation": cfg["plant_deviation"],
        "collisions": cols,
        "n_collisions": len(cols),
        "sensor_noise": {"tau_J": list(sens["tau_J_noise"]) if sc.noise else [0.0, 0.0],
                         "tau_m": list(sens["tau_m_noise"]) if sc.noise else [0.0, 0.0],
                         "link_encoder_counts": sens["link_encoder_counts"],
                         "motor_encoder_counts": sens["motor_encoder_counts"]},
        "assumptions": "simulated DVSA arm; geometry, stiffness table, friction and noise are stated assumptions",
    }
    active = {k: v["scale"] for k, v in cfg["effects"].items() if float(v["scale"]) > 0}
    if active or cfg["session"]["operation"]:
        meta["world"] = {"effects": active, "session": dict(cfg["session"]), **fx.describe()}
        if sc.session_seed is not None:
            meta["world"]["session_seed"] = _json_seed(sc.session_seed)
        if len(prep["schedule"]) > 1:
            meta["world"]["level_switches"] = [[t, list(p)] for t, p in prep["schedule"][1:]]
    meta.update(sc.meta)
    pay = {}
    if fx.payload is not None:  # what the robot declares, and the truth, per sample
        m, c, mt, ct = fx.payload.arrays(prep["t"][a:b])
        pay = dict(payload_mass=m, payload_com=c, payload_mass_true=mt, payload_com_true=ct)
    return Recording(
        t=t_rec,
        valid=valid,
        q=q_m,
        dq=take("VQ"),
        theta=th_m,
        dtheta=take("VTH"),
        tau_J=tau_J,
        tau_m=tau_m,
        q_ref=prep["q_r"][a:b].copy(),
        dq_ref=prep["dq_r"][a:b].copy(),
        ddq_ref=prep["ddq_r"][a:b].copy(),
        stiffness_level=levels.copy(),
        label=label,
        contact_link=tr["link"].copy(),
        contact_force=tr["force"].copy(),
        contact_point=tr["point"].copy(),
        tau_ext=tau_ext,
        q_true=q_true,
        dq_true=take("DQ"),
        meta=meta,
        fs=fs,
        **pay,
    )


def _json_seed(seed: Any) -> Any:
    """A seed as JSON (an int, or a list of ints)."""
    return [int(v) for v in seed] if isinstance(seed, (tuple, list)) else int(seed)


def _job_state(shared: Mapping[str, Any]) -> dict[str, Any]:
    """What every task of one `simulate` call shares, built once per process: the models and the controller.

    The compiled code is made ready here too: a process's first call of any compiled function sets up
    numba's typing and lowering registries (most of a second, the same for every function), after which
    the closed loop loads from its cache in a few milliseconds.
    """
    from time import perf_counter

    t0 = perf_counter()
    cfg = shared["config"]
    nominal = ArmModel.from_dict(shared["nominal"])
    if not shared["reference"]:
        compiled._quantise(0.0, 1.0)
    return dict(shared, plant=ArmModel.from_dict(shared["plant"]), nominal=nominal,
                ctrl=GainScheduledPID(nominal, cfg["controller"], float(cfg["controller"]["rate"])),
                start=perf_counter() - t0)


#: a worker process's `_job_state` (set by `_init_worker` when the process starts)
_STATE: dict[str, Any] = {}


def _init_worker(shared: Mapping[str, Any], ready: Any) -> None:
    import time

    _STATE.clear()
    _STATE.update(_job_state(shared))
    # from the pool's creation: the process's start, its imports and the set-up above
    _STATE["start"] = max(time.time() - shared["created"], _STATE["start"])
    with ready.get_lock():
        ready.value += 1


def _worker_task(task: tuple) -> tuple[list, dict[str, float]]:
    return _run_task(_STATE, task)


#: the phases whose seconds `simulate` adds up (`PHASES`)
PHASE_NAMES = ("start", "prepare", "integrate", "record", "sink")
#: seconds spent in each phase by the last `simulate` call, summed over its processes: the processes' start
#: (a worker's from the pool's creation until it can simulate: its imports, the models, the compiled code
#: made ready), each run's preparation (reference, collisions, effects, the controller's plan), its closed
#: loop, its recording's assembly (sensor noise, ground truth, meta, validation) and the sink (e.g. writing
#: the file); for `vsadyn.bench`
PHASES: dict[str, float] = dict.fromkeys(PHASE_NAMES, 0.0)


def _run_task(state: dict[str, Any], task: tuple) -> tuple[list, dict[str, float]]:
    """Simulate one task: ``(batch index, [(scenario index, Scenario, world index), ...])``; returns the
    recordings (or what ``sink`` returns), in the task's order, and the seconds of each phase (`PHASES`).

    The compiled plant integrates each run alone (a run's numbers do not depend on the others of its batch),
    from its preparation to its recording (and the sink's file) before the next: nothing of a batch is
    stacked, and a process holds one run's arrays at a time. The NumPy loop (``reference``) steps every run
    of a batch together, as one task.
    """
    from time import perf_counter

    index, items = task
    plant, nominal, cfg, ctrl = state["plant"], state["nominal"], state["config"], state["ctrl"]
    worlds, hashes, sink = state["worlds"], state["world_hashes"], state["sink"]
    world = lambda w: cfg if w < 0 else worlds[w]
    chash = lambda w: state["config_hash"] if w < 0 else hashes[w]
    secs = dict.fromkeys(PHASE_NAMES, 0.0)
    secs["start"] = state.get("start", 0.0)  # counted with the process's first task
    state["start"] = 0.0
    clock = [perf_counter()]

    def lap(phase: str) -> None:
        now = perf_counter()
        secs[phase] += now - clock[0]
        clock[0] = now

    def emit(rec: Recording) -> Any:
        if sink is None:
            return rec
        res = sink(rec)
        lap("sink")
        return res

    preps = []
    for _, sc, w in items:
        prep = _prepare(sc, plant, nominal, ctrl, world(w))
        prep["cfg"] = world(w)
        lap("prepare")
        if state["reference"]:
            preps.append(prep)
            continue
        out = _run_batch([prep], plant, ctrl, cfg)
        lap("integrate")
        rec = _finish(prep, out, 0, plant, nominal, prep["cfg"], chash(w))
        del prep, out
        lap("record")
        preps.append(emit(rec))
        del rec
    if not state["reference"]:
        return preps, secs
    out = _run_batch(preps, plant, ctrl, cfg, progress=state["progress"], position=index, reference=True)
    lap("integrate")
    res = []
    for j, (prep, (_, _, w)) in enumerate(zip(preps, items)):
        rec = _finish(prep, out, j, plant, nominal, prep["cfg"], chash(w))
        lap("record")
        res.append(emit(rec))
    return res, secs


def _run_tasks(tasks: list, shared: Mapping[str, Any], n_procs: int, done: Callable[[int], None]) -> dict:
    """Run ``tasks`` in ``n_procs`` processes: this one and ``n_procs - 1`` spawned workers; returns
    ``{scenario index: result}``.

    The workers take the tasks from the front of the list, a few at a time once they have started (a
    worker's start takes seconds: its imports and numba's set-up), and this process takes them from the
    back between its checks, so that no process waits while tasks remain and this process's loaded
    modules are put to use while the workers start (a short call may finish before any worker is ready).
    ``done(n)`` is called with the number of runs of every finished task (the progress bar).
    """
    results: dict[int, Any] = {}
    for k in PHASES:
        PHASES[k] = 0.0

    def store(task: tuple, res_secs: tuple[list, dict[str, float]]) -> None:
        res, secs = res_secs
        for (i, _, _), r in zip(task[1], res):
            results[i] = r
        for k, v in secs.items():
            PHASES[k] += v
        done(len(res))

    if n_procs <= 1:
        state = _job_state(shared)
        for t in tasks:
            store(t, _run_task(state, t))
        return results
    import time
    from collections import deque

    pending = deque(tasks)
    ctx = mp.get_context("spawn")
    ready = ctx.Value("i", 0)  # the workers that have started
    shared = dict(shared, created=time.time())
    with ctx.Pool(n_procs - 1, initializer=_init_worker, initargs=(shared, ready)) as pool:
        inflight: list = []

        def top_up() -> None:
            depth = 2 * ready.value  # per started worker: the task it runs and the next (none runs dry)
            while pending and len(inflight) < depth:
                t = pending.popleft()
                inflight.append((t, pool.apply_async(_worker_task, (t,))))

        def collect() -> None:
            for item in [it for it in inflight if it[1].ready()]:
                inflight.remove(item)
                store(item[0], item[1].get())

        top_up()
        state = _job_state(shared)
        while pending:
            t = pending.pop()
            store(t, _run_task(state, t))
            collect()
            top_up()
        for t, ar in inflight:
            store(t, ar.get())
    return results


#: the sections in which the runs of one `simulate` call may differ (`run_configs`)
RUN_SECTIONS = ("effects", "session")


def simulate(
    scenarios: Sequence[Scenario],
    plant: ArmModel | None = None,
    config: Mapping[str, Any] | None = None,
    progress: bool = False,
    n_workers: int | None = None,
    nominal: ArmModel | None = None,
    sink: Callable[[Recording], Any] | None = None,
    run_configs: Sequence[Mapping[str, Any]] | None = None,
    reference: bool = False,
) -> list:
    """Simulate scenarios in closed loop and return one `Recording` per scenario (in order).

    Parameters
    ----------
    scenarios : list of Scenario
    plant : ArmModel, optional
        The simulated arm (default: `vsadyn.sim.true_arm` of ``config``).
    config : mapping, optional
        Overrides of the default configuration (unknown keys raise `ConfigError`).
    progress : bool
        Show a tqdm progress bar (of the runs; of the steps of each batch with ``reference``).
    n_workers : int, optional
        Processes that simulate (default ``config["sim"]["n_workers"]``): this one and
        ``n_workers - 1`` workers; never changes the results. The runs are handed out one
        at a time, the longest first. Worker processes are started with the ``spawn`` method,
        so a script that calls this with more than one worker needs the
        ``if __name__ == "__main__":`` guard.
    nominal : ArmModel, optional
        The model the controller uses and the robot's torque report assumes
        (default: `vsadyn.sim.nominal_arm` of ``config``).
    sink : callable, optional
        Called with each recording inside the process that simulated it (it must be
        picklable); its return values replace the recordings in the result.
    run_configs : sequence of mapping, optional
        One configuration per scenario (e.g. the calibration and the operation
        world of `vsadyn.sim.effects`), differing from ``config`` only in the
        sections `RUN_SECTIONS`; runs of several worlds then share batches (and
        each run's numbers are those it has alone).
    reference : bool
        Integrate with the NumPy loop instead of the compiled plant (`vsadyn.sim.compiled`): slower, the
        reference the compiled plant is tested against (equal within `vsadyn.sim.compiled.RECORDING_RTOL`).
    """
    cfg = full_config(config)
    scenarios = list(scenarios)
    if not scenarios:
        return []
    for sc in scenarios:
        if not isinstance(sc, Scenario):
            raise ConfigError(f"simulate: expected Scenario objects, got {type(sc).__name__}")
    worlds = None
    if run_configs is not None:
        if len(run_configs) != len(scenarios):
            raise ConfigError(f"run_configs: expected one per scenario ({len(scenarios)}), got {len(run_configs)}")
        full = {}
        worlds = []
        for w in run_configs:  # one full configuration per distinct world (shared by its runs)
            key = id(w)
            if key not in full:
                fw = full_config(w)
                bad = [k for k in fw if k not in RUN_SECTIONS and fw[k] != cfg[k]]
                if bad:
                    raise ConfigError(f"run_configs: a run's configuration may differ from config only in "
                                      f"{list(RUN_SECTIONS)}, got differences in {bad}")
                full[key] = fw
            worlds.append(full[key])
    plant = true_arm(cfg) if plant is None else plant
    nominal = nominal_arm(cfg) if nominal is None else nominal
    nb = max(1, min(int(cfg["sim"]["n_batches"]), len(scenarios)))
    groups = [list(range(b, len(scenarios), nb)) for b in range(nb)]
    distinct: dict[int, int] = {}  # id of a world's configuration -> its index
    shared_worlds: list = []
    wi = [-1] * len(scenarios)
    if worlds is not None:
        for i, w in enumerate(worlds):
            if id(w) not in distinct:
                distinct[id(w)] = len(shared_worlds)
                shared_worlds.append(w)
            wi[i] = distinct[id(w)]
    shared = dict(plant=plant.to_dict(), nominal=nominal.to_dict(), config=cfg, config_hash=config_hash(cfg),
                  worlds=shared_worlds, world_hashes=[config_hash(w) for w in shared_worlds], sink=sink,
                  progress=progress, reference=bool(reference))
    if reference:  # a batch is one task: the NumPy loop steps its runs together
        tasks = [(b, [(i, scenarios[i], wi[i]) for i in g]) for b, g in enumerate(groups)]
    else:  # one run per task, the longest first (they are handed out in this order)
        tasks = [(b, [(i, scenarios[i], wi[i])]) for b, g in enumerate(groups) for i in g]
        tasks.sort(key=lambda t: -t[1][0][1].duration)
    nw = int(cfg["sim"]["n_workers"] if n_workers is None else n_workers)
    nw = max(1, min(nw, len(tasks)))
    bar = None
    if progress and not reference:
        from tqdm import tqdm

        bar = tqdm(total=len(scenarios), desc="simulate", leave=False, mininterval=1.0)
    try:
        results = _run_tasks(tasks, shared, nw, (lambda n: None) if bar is None else bar.update)
    finally:
        if bar is not None:
            bar.close()
    return [results[i] for i in range(len(scenarios))]
