"""Unmodelled effects of the simulated world, and its calibration and operation sessions.

The ideal world (every ``effects.<name>.scale`` at 0, the default) has exactly
the structure that `identification` fits: rigid links, linear springs, the
one friction law, white sensor noise. Each effect below breaks one of those
assumptions. It is switched on and scaled by ``effects.<name>.scale`` (0 off,
1 its default magnitude, 2 twice that); every default magnitude is a labelled
assumption, with the published measurement it is taken from in the comments of
`vsadyn.sim.config.EFFECT_DEFAULTS` (the home of every number of the simulator).

=====================  =========================================================================================
effect                 what it does (link-referred; per joint unless stated)
=====================  =========================================================================================
spring_nonlinearity    the spring in series with a harmonic drive that stiffens with load:
                       ``tau = K d (1 + h (K / K_max) u^2 / (1 + u^2))``, ``u = K d / T``: the stiffest level
                       (``K_max``) stiffens by up to ``h`` (``hardening``), a softer one in proportion to its ``K``
spring_hysteresis      a Coulomb-like internal friction of the spring: ``+ H tanh(d' / v_h)`` (loop area 4 H A)
engagement_play        level switches during motion (about once per ``interval`` s, uniform, to an adjacent level
                       for ``hold`` s, then back), in the operation session and, with ``calibration``, in the
                       calibration session too; a play of half-width ``play`` closes smoothly over ``play_time``
                       after each engagement (a dead band in the spring deflection)
lost_motion            a constant dead band of full width ``width`` between the motor and the spring
load_friction          motor Coulomb friction grows with the transmitted torque: ``fc + mu |tau_J|``
position_friction      motor friction times ``1 + a sin(n q + phi)`` (``n`` periods per link revolution)
thermal_friction       motor friction times ``1 - drop w(t_s)``, ``w = 1 - exp(-t_s / T)`` the joints' thermal
                       state on the session clock ``t_s`` (cold start at 0; `thermal_state`)
gear_ripple            motor-side torque ``A sin(k N theta + phi)``: harmonic ``k`` of the wave generator (ratio N)
encoder_error          the link encoder reads ``q + e sin(n q + phi)`` (eccentricity, ``n`` per revolution)
offset_drift           the joint-torque and current readings, re-zeroed at the session's start (a zeroing that
                       leaves ``N(0, zero_residual)`` per joint and signal), drift with the same thermal state as
                       the friction: ``residual + size (w(t_s) - w(start))``
coloured_noise         first-order (AR(1)) noise of std ``tau_J``/``tau_m`` and correlation time ``correlation_time``
cable_torque           a cable/hose torque on the link ``-(k (q - r) + a sin(2 (q - r)) + H tanh(q' / v_h))``, its
                       last term the cable's hysteresis (internal friction)
sample_timing          each sample taken ``e ~ N(0, jitter)`` late (its time stamp says so), and dropped with
                       probability ``drop_rate`` (the recording's ``valid`` is 0 and its values are the last good ones)
payload                point masses on link 2 at a fraction ``point`` of its length, ``mass`` [kg] each. Declared
                       (``declared``): objects are grasped and released at logged events (one about every
                       ``interval`` s, at the next rest of the motion), each declared with an error drawn per
                       object (mass ``mass_error``, centre of mass ``com_error``); the recording carries the
                       declaration and the truth per sample. Undeclared: one mass per recording, from its start,
                       declared as none
=====================  =========================================================================================

Sessions. ``session.start`` is the session clock [s] at the first recording of
a world (each later recording starts where the earlier ones ended);
``session.operation`` marks the operation session. `operation_world` turns a
calibration world into its operation session: warm (``session.start =
session.warm_start``), offsets re-zeroed at its start, switches on. A session's
own draws (what its zeroing leaves) come from ``Scenario.session_seed``, shared
by its recordings. A scenario file may describe the two sessions separately
(`load_worlds`): ``{... common overrides ..., "calibration": {...},
"operation": {...}}``; identification, training and threshold tuning see only
the calibration world, the test splits only the operation world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..payload import Payload

# the defaults and the world transforms live in vsadyn.sim.config, the home of every number of the simulator;
# they are importable from here too, as before
from .config import EFFECT_DEFAULTS, EFFECTS, SESSION_DEFAULTS, effect_scale, load_worlds, operation_world, with_effects

__all__ = ["EFFECT_DEFAULTS", "SESSION_DEFAULTS", "EFFECTS", "effect_scale", "with_effects", "operation_world",
           "load_worlds", "PlantEffects", "RunEffects", "PayloadSchedule", "prepare_run_effects", "dead_band",
           "level_switch_schedule", "payload_schedule", "coloured_noise", "thermal_state", "offset_drift",
           "forward_fill", "smoothstep", "rest_runs"]

# ------------------------------------------------------------ plant effects
@dataclass
class PlantEffects:
    """The effects that act inside the plant's dynamics, as arrays of shape (2, 1) (joint, run); None when off."""

    hardening: np.ndarray | None = None  # h / K_max
    hardening_inv_torque: np.ndarray | None = None  # 1 / T
    hysteresis: np.ndarray | None = None  # H
    hysteresis_rate: Any = 0.01
    load_mu: np.ndarray | None = None
    ripple_amp: np.ndarray | None = None
    ripple_k: np.ndarray | None = None  # harmonic x gear ratio
    ripple_phase: np.ndarray | None = None
    cable_k: np.ndarray | None = None
    cable_a: np.ndarray | None = None
    cable_rest: np.ndarray | None = None
    cable_h: np.ndarray | None = None  # the cable's hysteresis (Coulomb-like) [N m]
    cable_rate: Any = 0.01

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "PlantEffects | None":
        col = lambda v: np.asarray(v, dtype=np.float64).reshape(2, 1)
        e = cfg["effects"]
        out = cls()
        s = effect_scale(cfg, "spring_nonlinearity")
        if s > 0:
            sn = e["spring_nonlinearity"]
            k_max = np.max(np.asarray(cfg["actuator"]["stiffness"], dtype=np.float64), axis=1)
            T = np.asarray(sn["torque"], dtype=np.float64)
            if np.any(T <= 0):
                raise ConfigError(f"effects.spring_nonlinearity.torque: expected > 0 [N m], got {T.tolist()}")
            out.hardening = col(s * float(sn["hardening"]) / k_max)
            out.hardening_inv_torque = col(1.0 / T)
        s = effect_scale(cfg, "spring_hysteresis")
        if s > 0:
            out.hysteresis = col(s * np.asarray(e["spring_hysteresis"]["torque"]))
            out.hysteresis_rate = float(e["spring_hysteresis"]["rate"])
            if out.hysteresis_rate <= 0:
                raise ConfigError("effects.spring_hysteresis.rate: expected > 0")
        s = effect_scale(cfg, "load_friction")
        if s > 0:
            out.load_mu = col(s * np.asarray(e["load_friction"]["coefficient"]))
        s = effect_scale(cfg, "gear_ripple")
        if s > 0:
            g = e["gear_ripple"]
            out.ripple_amp = col(s * np.asarray(g["amplitude"]))
            out.ripple_k = col(float(g["harmonic"]) * np.asarray(g["gear_ratio"]))
            out.ripple_phase = col(g["phase"])
        s = effect_scale(cfg, "cable_torque")
        if s > 0:
            c = e["cable_torque"]
            out.cable_k, out.cable_a, out.cable_rest = col(s * np.asarray(c["stiffness"])), \
                col(s * np.asarray(c["amplitude"])), col(c["rest"])
            out.cable_h = col(s * np.asarray(c["friction"]))
            out.cable_rate = float(c["rate"])
            if out.cable_rate <= 0:
                raise ConfigError("effects.cable_torque.rate: expected > 0")
        return None if all(getattr(out, k) is None for k in ("hardening", "hysteresis", "load_mu", "ripple_amp",
                                                             "cable_k")) else out

    _FIELDS = ("hardening", "hardening_inv_torque", "hysteresis", "load_mu", "ripple_amp", "ripple_k",
               "ripple_phase", "cable_k", "cable_a", "cable_rest", "cable_h")
    #: each smoothing rate and the amplitude it belongs to; a run without the effect gets rate 1 (amplitude 0)
    _RATES = {"hysteresis_rate": "hysteresis", "cable_rate": "cable_h"}

    @classmethod
    def stack(cls, per_run: "list[PlantEffects | None]") -> "PlantEffects | None":
        """One object for a batch of runs (arrays (2, B)); a run without an effect gets a zero amplitude.

        Every expression of the dynamics then reduces, for that run, to the ideal
        world's exactly (``x * (1 + 0) = x``, ``x + 0 = x``).
        """
        if all(p is None for p in per_run):
            return None
        if len(per_run) == 1:
            return per_run[0]
        runs = [p or cls() for p in per_run]
        out = cls()
        for k in cls._FIELDS:
            cols = [getattr(p, k) for p in runs]
            if all(c is None for c in cols):
                continue
            setattr(out, k, np.concatenate([np.zeros((2, 1)) if c is None else
                                            np.broadcast_to(np.asarray(c, dtype=np.float64), (2, 1))
                                            for c in cols], axis=1))
        for rate, amp in cls._RATES.items():
            if getattr(out, amp) is None:
                continue
            setattr(out, rate, np.concatenate([np.full((2, 1), 1.0 if getattr(p, amp) is None else
                                                       float(getattr(p, rate))) for p in runs], axis=1))
        return out

    def spring(self, d: np.ndarray, x: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Spring torque for deflection ``d`` (after any dead band), state ``x`` (4, 2, B), stiffness ``K``.

        ``K`` (2, B) [N m/rad] is the spring's no-load stiffness at this instant
        (the level's, blended through a switch); the harmonic drive in series
        stiffens it by ``h (K / K_max) u^2 / (1 + u^2)``, ``u = K d / T``.
        """
        tau = K * d
        if self.hardening is not None:
            u = tau * self.hardening_inv_torque
            u2 = u * u
            tau = tau * (1.0 + self.hardening * K * u2 / (1.0 + u2))
        if self.hysteresis is not None:
            tau = tau + self.hysteresis * np.tanh((x[3] - x[2]) / self.hysteresis_rate)
        return tau

    def motor_torque(self, theta: np.ndarray) -> np.ndarray | None:
        """Gear ripple on the motor side [N m] (None when off)."""
        if self.ripple_amp is None:
            return None
        return self.ripple_amp * np.sin(self.ripple_k * theta + self.ripple_phase)

    def link_torque(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray | None:
        """Cable torque on the links [N m] at link angle ``q`` and velocity ``dq`` (2, B) (None when off)."""
        if self.cable_k is None:
            return None
        r = q - self.cable_rest
        return -(self.cable_k * r + self.cable_a * np.sin(2.0 * r) + self.cable_h * np.tanh(dq / self.cable_rate))


def dead_band(d: np.ndarray, half_width: np.ndarray) -> np.ndarray:
    """Deflection through a dead band of ``half_width``: 0 inside, ``d -+ half_width`` outside (continuous)."""
    return d - np.minimum(np.maximum(d, -half_width), half_width)


# -------------------------------------------------------------- run effects
@dataclass
class PayloadSchedule:
    """The payloads of one run: the true and the declared one from each event on, in time order.

    Attributes
    ----------
    times : list of float
        Event times on the run's grid [s] (recording time); the first is ``-inf``
        (the state the run starts in).
    kinds : list of str
        ``"start"``, then ``"grasp"`` or ``"release"`` per event.
    true, declared : list of vsadyn.Payload
        The payload on link 2 from each event on, and the one the robot declares.
    """

    times: list
    kinds: list
    true: list
    declared: list

    def index(self, t: np.ndarray) -> np.ndarray:
        """Which entry holds at each time of ``t`` (int, shape of ``t``)."""
        return np.searchsorted(np.asarray(self.times[1:], dtype=np.float64), np.asarray(t), side="right")

    def arrays(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(mass, com, mass_true, com_true)`` at the times ``t`` (N,): shapes (N,), (N, 3), (N,), (N, 3)."""
        i = self.index(t)
        m = np.array([p.mass for p in self.declared])[i]
        c = np.array([p.com for p in self.declared]).reshape(-1, 3)[i]
        mt = np.array([p.mass for p in self.true])[i]
        ct = np.array([p.com for p in self.true]).reshape(-1, 3)[i]
        return m, c, mt, ct

    def describe(self) -> list[dict[str, Any]]:
        """The events as JSON: time, kind, and the true and declared mass [kg] and centre of mass [m]."""
        return [{"t": None if not math.isfinite(t) else round(float(t), 6), "event": k,
                 "true": {"mass": p.mass, "com": list(p.com)}, "declared": {"mass": d.mass, "com": list(d.com)}}
                for t, k, p, d in zip(self.times, self.kinds, self.true, self.declared)]


@dataclass
class RunEffects:
    """Per-run, per-sample arrays of one run (length N + 1 of its grid), None when off."""

    friction_factor: np.ndarray | None = None  # (N+1, 2) motor friction multiplier
    dead_band: np.ndarray | None = None  # (N+1, 2) half-width [rad]
    jitter: np.ndarray | None = None  # (N+1,) sampling delay [s]
    dropped: np.ndarray | None = None  # (N+1,) bool
    encoder: tuple | None = None  # (amplitude, periods, phase), each (2,)
    offsets: tuple | None = None  # (tau_J (N+1, 2), tau_m (N+1, 2))
    coloured: tuple | None = None  # (tau_J (N+1, 2), tau_m (N+1, 2))
    payload: PayloadSchedule | None = None  # the true and declared payloads and their events
    position: tuple | None = None  # position-dependent friction (amplitude, periods, phase), each (2,)
    zero_residual: np.ndarray | None = None  # (2 signals, 2 joints): what the session's zeroing left [N m]

    @property
    def any_dynamic(self) -> bool:
        return self.friction_factor is not None or self.dead_band is not None or self.position is not None

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        if self.payload is not None:
            d["payload_events"] = self.payload.describe()
        if self.zero_residual is not None:
            d["zero_residual"] = {"tau_J": self.zero_residual[0].tolist(), "tau_m": self.zero_residual[1].tolist()}
        if self.dropped is not None:
            d["dropped_samples"] = int(self.dropped.sum())
        return d


def level_switch_schedule(rng: np.random.Generator, level: int, duration: float, interval: Sequence[float],
                          hold: Sequence[float], n_levels: int = 4) -> list[tuple[float, tuple[int, int]]]:
    """Switches from ``level`` to an adjacent level, held ``hold`` s, then back, once per ``interval`` s.

    Parameters
    ----------
    rng : numpy.random.Generator
    level : int
        The run's level (1..n_levels).
    duration : float
        The run's length [s]; no switch ends later than 0.5 s before it.
    interval : (float, float)
        The time from one switch away to the next is uniform in this range [s];
        the first falls at a uniform phase of such an interval.
    hold : (float, float)
        How long the adjacent level is held, uniform [s].

    Returns
    -------
    list of (t, (l1, l2))
        The schedule of `vsadyn.sim.Scenario` (first entry at t = 0).
    """
    lo, hi = float(interval[0]), float(interval[1])
    if not 0 < lo <= hi:
        raise ConfigError(f"engagement_play.interval: expected 0 < low <= high [s], got {list(interval)}")
    sched: list[tuple[float, tuple[int, int]]] = [(0.0, (level, level))]
    adj = [lv for lv in (level - 1, level + 1) if 1 <= lv <= n_levels]
    t = float(rng.uniform()) * float(rng.uniform(lo, hi))
    while True:
        h = float(rng.uniform(hold[0], hold[1]))
        if t + h >= duration - 0.5:
            return sched
        new = int(adj[int(rng.integers(len(adj)))])
        if t > 0.0:
            sched += [(round(t, 3), (new, new)), (round(t + h, 3), (level, level))]
        t += float(rng.uniform(lo, hi))


def rest_runs(rest: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """The maximal runs ``start:stop`` of True in ``rest`` (bool (N,)) at least ``min_len`` samples long."""
    r = np.concatenate([[False], np.asarray(rest, dtype=bool), [False]])
    edges = np.flatnonzero(r[1:] != r[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_len]


def payload_schedule(rng: np.random.Generator, cfg: Mapping[str, Any], t: np.ndarray, duration: float, l2: float,
                     rest: np.ndarray | None = None) -> PayloadSchedule:
    """The payloads of one run on its grid ``t`` [s] (section ``effects.payload``, see the module docstring).

    Declared: an object held from the start with probability ``held``; then a
    release or a grasp about once per ``interval`` s (uniform, the first at a
    uniform phase), each moved to the middle of the next rest of the motion
    (``rest``, bool (N,), True where the reference stands still; 20 ms at
    least) and none later than 0.5 s before the end. Each grasped object:
    mass uniform in ``mass`` x scale, centre of mass at a uniform fraction
    ``point`` of ``l2`` [m] along link 2; its declaration off by a share
    uniform in ``mass_error`` (random sign) and by a distance uniform in
    ``com_error`` [m] in a uniform direction of the arm's plane. A release
    declares and carries nothing. Undeclared: one object from the start, declared
    as none (the draws of the undeclared payload as they always were).
    """
    pl = cfg["effects"]["payload"]
    s = effect_scale(cfg, "payload")
    none = Payload(0.0)

    def draw() -> tuple[Payload, Payload]:
        mass = s * float(rng.uniform(pl["mass"][0], pl["mass"][1]))
        d = float(rng.uniform(pl["point"][0], pl["point"][1])) * l2
        true = Payload(mass, (d, 0.0, 0.0))
        if not pl["declared"]:
            return true, none
        err = float(rng.uniform(pl["mass_error"][0], pl["mass_error"][1])) * (1.0 if rng.uniform() < 0.5 else -1.0)
        dc = float(rng.uniform(pl["com_error"][0], pl["com_error"][1]))
        phi = float(rng.uniform(0.0, 2.0 * np.pi))
        return true, Payload(mass * (1.0 + err), (d + dc * math.cos(phi), dc * math.sin(phi), 0.0))

    if not pl["declared"]:
        true, decl = draw()
        return PayloadSchedule([-math.inf], ["start"], [true], [decl])
    held = float(pl["held"])
    if not 0.0 <= held <= 1.0:
        raise ConfigError(f"effects.payload.held: expected a probability in [0, 1], got {held}")
    lo, hi = float(pl["interval"][0]), float(pl["interval"][1])
    if not 0 < lo <= hi:
        raise ConfigError(f"effects.payload.interval: expected 0 < low <= high [s], got {pl['interval']}")
    holding = bool(rng.uniform() < held)
    true, decl = draw() if holding else (none, none)
    out = PayloadSchedule([-math.inf], ["start"], [true], [decl])
    runs = [] if rest is None else rest_runs(rest, 20)
    mids = np.array([t[(a + b - 1) // 2] for a, b in runs])
    te = float(rng.uniform()) * float(rng.uniform(lo, hi))
    last = 0.0
    while te < duration - 0.5:
        at = te
        if mids.size:
            later = mids[mids >= te]
            at = float(later[0]) if later.size else te
        if at >= duration - 0.5:
            break
        if at > last:  # two events never share a rest
            holding = not holding
            true, decl = draw() if holding else (none, none)
            out.times.append(at)
            out.kinds.append("grasp" if holding else "release")
            out.true.append(true)
            out.declared.append(decl)
            last = at
        te = max(te, at) + float(rng.uniform(lo, hi))
    return out


def coloured_noise(rng: np.random.Generator, n: int, std: Any, tc: float, fs: float) -> np.ndarray:
    """Stationary AR(1) noise, shape (n, len(std)), of standard deviation ``std`` and correlation time ``tc``."""
    from scipy.signal import lfilter  # imported here: scipy.signal takes seconds to import, and few runs need it

    std = np.asarray(std, dtype=np.float64)
    a = math.exp(-1.0 / (tc * fs)) if tc > 0 else 0.0
    w = rng.standard_normal((n, std.size))
    w[0] /= math.sqrt(1.0 - a * a) if a < 1 else 1.0  # start in the stationary distribution
    x = lfilter([math.sqrt(1.0 - a * a)], [1.0, -a], w, axis=0)
    return x * std


def thermal_state(t_session: Any, time_constant: float) -> np.ndarray:
    """The joints' thermal state ``w = 1 - exp(-t_s / T)`` (0 cold, 1 warm) at session times ``t_session`` [s].

    The one clock of the temperature effects: the motor friction
    (``thermal_friction``) and the sensor offsets (``offset_drift``) both follow
    it, with ``T`` = ``effects.thermal_friction.time_constant``; times before
    the cold start count as 0.
    """
    T = float(time_constant)
    if not T > 0:
        raise ConfigError(f"effects.thermal_friction.time_constant: expected > 0 [s], got {T}")
    return 1.0 - np.exp(-np.maximum(np.asarray(t_session, dtype=np.float64), 0.0) / T)


def offset_drift(size: Any, t_session: np.ndarray, time_constant: float, zeroed_at: float = 0.0) -> np.ndarray:
    """The offset's drift ``size (w(t_s) - w(zeroed_at))`` since a zeroing, shape (N, len(size)).

    Parameters
    ----------
    size : array_like, shape (nj,)
        The drift from a cold (w = 0) to a warm (w = 1) joint [N m].
    t_session : ndarray, shape (N,)
        Session clock [s].
    time_constant : float
        ``T`` of `thermal_state` [s].
    zeroed_at : float
        When the sensors were zeroed on the same clock [s] (the session's start).
    """
    w = thermal_state(t_session, time_constant) - thermal_state(float(zeroed_at), time_constant)
    return np.asarray(w)[:, None] * np.asarray(size, dtype=np.float64)[None, :]


def forward_fill(a: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``a`` (first axis = samples) with each invalid sample replaced by the last valid one before it."""
    idx = np.where(valid, np.arange(valid.size), 0)
    np.maximum.accumulate(idx, out=idx)
    return a[idx]


def smoothstep(s: np.ndarray) -> np.ndarray:
    """``3 s^2 - 2 s^3`` of ``s`` clipped to [0, 1]: a smooth blend from 0 to 1 (level changes, play)."""
    s = np.clip(s, 0.0, 1.0)
    return 3 * s**2 - 2 * s**3


def prepare_run_effects(cfg: Mapping[str, Any], rng_seed: np.random.SeedSequence, t: np.ndarray,
                        session_time: float, switch_times: Sequence[float], l2: float,
                        rest: np.ndarray | None = None,
                        session_seed: np.random.SeedSequence | None = None) -> RunEffects:
    """The per-sample effects of one run on its grid ``t`` (recording time, warm-up negative).

    Parameters
    ----------
    cfg : mapping
        The run's world (a full configuration).
    rng_seed : numpy.random.SeedSequence
        The run's own stream of effect draws.
    t : ndarray, shape (N + 1,)
        The run's grid [s].
    session_time : float
        The session clock at ``t = 0`` [s] (``session.start`` plus the run's place in its session).
    switch_times : sequence of float
        The run's level switches [s] (where the engagement play opens).
    l2 : float
        Length of link 2 [m] (where payloads sit).
    rest : ndarray of bool, shape (N + 1,), optional
        Where the motion's reference stands still (grasps and releases wait for it).
    session_seed : numpy.random.SeedSequence, optional
        The session's stream (what its zeroing leaves, the same for every run of the
        session); the run's own stream where not given.
    """
    e = cfg["effects"]
    fs = float(cfg["controller"]["rate"])
    n = t.size
    r_fric, r_time, r_noise, r_load = [np.random.default_rng(s) for s in rng_seed.spawn(4)]
    ts = session_time + t
    out = RunEffects()
    fac = np.ones((n, 2))
    on = False
    s = effect_scale(cfg, "position_friction")
    if s > 0:
        out.position = (s * np.asarray(e["position_friction"]["amplitude"]),
                         np.asarray(e["position_friction"]["periods"]), np.asarray(e["position_friction"]["phase"]))
    T_th = float(e["thermal_friction"]["time_constant"])
    s = effect_scale(cfg, "thermal_friction")
    if s > 0:
        th = e["thermal_friction"]
        fac = fac * np.clip(1.0 - s * float(th["drop"]) * thermal_state(ts, T_th), 0.05, None)[:, None]
        on = True
    if on:
        out.friction_factor = fac
    band = np.zeros((n, 2))
    has_band = False
    s = effect_scale(cfg, "lost_motion")
    if s > 0:
        band += 0.5 * s * np.asarray(e["lost_motion"]["width"])[None, :]
        has_band = True
    s = effect_scale(cfg, "engagement_play")
    if s > 0 and switch_times:
        ep = e["engagement_play"]
        play = s * np.asarray(ep["play"])[None, :]
        for t_s in switch_times:
            sel = (t >= t_s) & (t < t_s + float(ep["play_time"]))
            band[sel] += play * (1.0 - smoothstep((t[sel] - t_s) / float(ep["play_time"])))[:, None]
        has_band = True
    if has_band:
        out.dead_band = band
    s = effect_scale(cfg, "sample_timing")
    if s > 0:
        st = e["sample_timing"]
        jit = float(st["jitter"]) * s
        lim = min(4.0 * jit, 0.4 / fs)
        out.jitter = np.clip(r_time.standard_normal(n) * jit, -lim, lim)
        drop = r_time.random(n) < float(st["drop_rate"]) * s
        drop[0] = False
        out.dropped = drop
    s = effect_scale(cfg, "encoder_error")
    if s > 0:
        ee = e["encoder_error"]
        out.encoder = (s * np.asarray(ee["amplitude"]), np.asarray(ee["periods"]), np.asarray(ee["phase"]))
    s = effect_scale(cfg, "offset_drift")
    if s > 0:
        od = e["offset_drift"]
        start = float(cfg["session"]["start"])  # the session's zeroing
        sess = rng_seed.spawn(1)[0] if session_seed is None else session_seed
        res = float(od["zero_residual"]) * np.random.default_rng(sess).standard_normal((2, 2))
        out.zero_residual = s * res
        out.offsets = (s * (res[0][None, :] + offset_drift(od["tau_J"], ts, T_th, start)),
                       s * (res[1][None, :] + offset_drift(od["tau_m"], ts, T_th, start)))
    s = effect_scale(cfg, "coloured_noise")
    if s > 0:
        cn = e["coloured_noise"]
        tc = float(cn["correlation_time"])
        out.coloured = (s * coloured_noise(r_noise, n, cn["tau_J"], tc, fs),
                        s * coloured_noise(r_noise, n, cn["tau_m"], tc, fs))
    s = effect_scale(cfg, "payload")
    if s > 0:
        out.payload = payload_schedule(r_load, cfg, t, float(t[-1]), l2, rest)
    return out
