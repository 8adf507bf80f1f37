"""Unmodelled effects of the simulated world, and its calibration and operation sessions.

The ideal world (every ``effects.<name>.scale`` at 0, the default) has exactly
the structure that `identification` fits: rigid links, linear springs, the
one friction law, white sensor noise. Each effect below breaks one of those
assumptions. It is switched on and scaled by ``effects.<name>.scale`` (0 off,
1 its default magnitude, 2 twice that); every default magnitude is a labelled
assumption, with the published measurement it is taken from in the comments of
`EFFECT_DEFAULTS`.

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

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.signal import lfilter

from ..errors import ConfigError
from ..payload import Payload

__all__ = ["EFFECT_DEFAULTS", "SESSION_DEFAULTS", "EFFECTS", "effect_scale", "with_effects", "operation_world",
           "load_worlds", "PlantEffects", "RunEffects", "PayloadSchedule", "prepare_run_effects", "dead_band",
           "level_switch_schedule", "payload_schedule", "coloured_noise", "thermal_state", "offset_drift",
           "forward_fill", "smoothstep", "rest_runs"]

#: the effects, their default magnitudes and the sources of those numbers (all assumptions for this arm)
EFFECT_DEFAULTS: dict[str, dict[str, Any]] = {
    # The spring acts through a harmonic drive in series, whose torsional stiffness rises with load: the
    # Harmonic Drive CSF/CSG catalogues give three segments K1 < K2 < K3 (K3/K1 about 1.5-2.5, of the order of
    # 1e4 N m/rad for the sizes of these joints, the change between their T1 and T2), and Tuttle & Seering
    # (1996, "A nonlinear model of a harmonic drive gear transmission", IEEE T-RA 12(3)) measured the curve.
    # In series, 1/K_eff = 1/K + 1/K_hd(tau): the pair stiffens by K (1/K1 - 1/K3), at most a few per cent for
    # the stiffest spring (600 N m/rad) and in proportion to K at the softer levels (the springs themselves are
    # linear). Assumption: h = 4 % at the stiffest level (the 2-6 % that K1-K3 of 1-2e4 N m/rad give), half of
    # it reached at T = 12 / 8 N m (between the catalogues' T1 and T2 for these torques).
    "spring_nonlinearity": {"scale": 0.0, "hardening": 0.04, "torque": [12.0, 8.0]},
    # Hysteresis of elastic joints: Taghirad & Belanger (1998, "Modeling and parameter identification of
    # harmonic drive systems", ASME JDSMC 120) and Ruderman & Bertram (2011, IFAC WC, "Modeling and
    # observation of hysteresis lost motion in elastic robot joints") report loops of a few per cent of the
    # rated torque. Assumption: 0.25 / 0.15 N m (about 1 % of the 25-40 N m range), v_h in rad/s.
    "spring_hysteresis": {"scale": 0.0, "torque": [0.25, 0.15], "rate": 0.01},
    # A discrete VSA engages a new spring through a locking mechanism; no published figure for this arm.
    # Assumption: a play of at most 1 mrad in all (half-width 0.5 mrad, of the order of a harmonic drive's
    # lost motion, <= 1 arcmin = 0.29 mrad in the catalogues) closing over 0.1 s; a switch once per 30-120 s
    # (uniform), held 1-3 s, in the calibration session as in operation (a task that needs another stiffness
    # does so in either; the switch times are logged in ``stiffness_level``).
    "engagement_play": {"scale": 0.0, "play": [0.0005, 0.0005], "play_time": 0.10, "interval": [30.0, 120.0],
                        "hold": [1.0, 3.0], "calibration": True},
    # Lost motion of harmonic drives: <= 1 arcmin (2.9e-4 rad) in the Harmonic Drive CSG/CSD catalogues;
    # Ruderman & Bertram (2011) measured lost motion of the same order. Assumption: 2 arcmin full width.
    "lost_motion": {"scale": 0.0, "width": [0.0006, 0.0006]},
    # Load-dependent friction: Bittencourt & Gunnarsson (2012, "Static friction in a robot joint - modeling
    # and identification of load and temperature effects", ASME JDSMC 134) and Hamon, Gautier & Garrec
    # (2010, IROS) find the Coulomb level growing with the load torque; a harmonic drive's efficiency of
    # 73-78 % at rated load (Harmonic Drive catalogues' efficiency curves) puts the load-dependent share of
    # its losses at several per cent of the transmitted torque. Assumption: 5 %.
    "load_friction": {"scale": 0.0, "coefficient": [0.05, 0.05]},
    # Position-dependent friction of a gear train (e.g. the output-angle dependence of harmonic-drive
    # friction in Tuttle & Seering 1996). Assumption: +-15 %, two periods per link revolution.
    "position_friction": {"scale": 0.0, "amplitude": [0.15, 0.15], "periods": [2.0, 2.0], "phase": [0.3, 1.1]},
    # Temperature: Bittencourt & Gunnarsson (2012) and the Harmonic Drive catalogues (no-load running torque
    # against temperature) show friction falling by tens of per cent as the grease warms up over a session.
    # Assumption: 30 % lower when warm, time constant 15 min.
    "thermal_friction": {"scale": 0.0, "drop": 0.30, "time_constant": 900.0},
    # Harmonic-drive torque ripple at twice the wave-generator frequency (Tuttle & Seering 1996; Godler,
    # Ohnishi & Yamashita 1995, "Ripple compensation for torque sensors built into harmonic drives").
    # Assumption: ratio 100, 0.12 / 0.08 N m at harmonic 2.
    "gear_ripple": {"scale": 0.0, "amplitude": [0.12, 0.08], "gear_ratio": [100.0, 100.0], "harmonic": 2.0,
                    "phase": [0.0, 0.7]},
    # Encoder eccentricity: a few um of eccentricity on a ~50 mm scale gives tens of arcsec once per revolution
    # (encoder makers' installation notes). Assumption: 1e-4 rad (21 arcsec), once per revolution.
    "encoder_error": {"scale": 0.0, "amplitude": [1.0e-4, 1.0e-4], "periods": [1.0, 1.0], "phase": [0.4, 1.9]},
    # Zero drift of strain-gauge joint-torque sensors and of current sensing with temperature (a known
    # problem of torque-controlled arms, e.g. the DLR/KUKA LWR), which is why cobots zero their torque
    # sensors at start-up after a standstill (e.g. Franka's and KUKA's start-up routines). Assumption: the
    # offsets follow the joints' thermal state (the clock of thermal_friction, one time constant), drifting
    # by 0.10 / 0.08 N m on tau_J and 0.15 / 0.10 N m on the current's torque from cold to warm; they are
    # re-zeroed at each session's start after a 2 s standstill, which leaves about 0.02 N m (issue statement:
    # the zeroing's repeatability), drawn per session.
    "offset_drift": {"scale": 0.0, "tau_J": [0.10, -0.08], "tau_m": [0.15, -0.10], "zero_residual": 0.02},
    # Coloured measurement noise (electrical pick-up, filtering in the drives). Assumption: AR(1) noise of
    # 0.03 / 0.025 N m on tau_J and 0.05 / 0.03 N m on tau_m, correlation time 20 ms, beside the white noise.
    "coloured_noise": {"scale": 0.0, "tau_J": [0.03, 0.025], "tau_m": [0.05, 0.03], "correlation_time": 0.02},
    # Cable or hose dress: a position-dependent torque on the links, with some hysteresis (the cables'
    # internal friction). No published figure for this arm. Assumption: joint 2 carries at most 0.2 N m over
    # its range (0.05 N m/rad about the rest pose, a 0.03 N m two-period term, 0.04 N m of it hysteretic:
    # about 20 %); joint 1, which carries the whole dress, about 0.9 N m (0.5 N m/rad, 0.12 N m, 0.18 N m
    # hysteretic). The hysteresis is Coulomb-like, smoothed over ``rate`` [rad/s].
    "cable_torque": {"scale": 0.0, "stiffness": [0.5, 0.05], "rest": [1.5708, 0.0], "amplitude": [0.12, 0.03],
                     "friction": [0.18, 0.04], "rate": 0.01},
    # Sampling of an EtherCAT drive network with distributed clocks: the slaves latch their inputs on a
    # clock synchronised to well under 1 us (EtherCAT Technology Group, distributed-clocks documentation),
    # and a real-time master keeps its cycle within a few us (Cereia, Bertolotti & Scanzio 2011,
    # "Performance of a real-time EtherCAT master under Linux", IEEE T-II 7(4), report tens of us only for
    # a master without real-time scheduling). Assumption: 3 us std (of the 2-5 us such loops show), one
    # dropped sample per 10 s.
    "sample_timing": {"scale": 0.0, "jitter": 3.0e-6, "drop_rate": 1.0e-4},
    # Payloads of 0-1.5 kg (issue statement) at 50-100 % of link 2. A cobot is operated with its payload
    # declared: Franka, Universal Robots, KUKA and Doosan require the mass and centre of mass, and document that
    # a wrong one causes protective stops. Assumptions: a declaration error drawn per object, 5-10 % of the
    # mass (sign random) and 1-2 cm of the centre of mass (direction random in the arm's plane); objects
    # grasped and released at logged events about once per 20-60 s (uniform), at the next rest of the motion,
    # each recording starting with an object held with probability ``held``. ``declared`` false: one mass per
    # recording from its start, declared as none (the harsh scenario).
    "payload": {"scale": 0.0, "mass": [0.0, 1.5], "point": [0.5, 1.0], "declared": True,
                "mass_error": [0.05, 0.10], "com_error": [0.01, 0.02], "interval": [20.0, 60.0], "held": 0.5},
}
EFFECTS: tuple[str, ...] = tuple(EFFECT_DEFAULTS)

#: the session: clock at the first recording [s], whether it is the operation session, and where a warm
#: operation session's clock starts [s] (`operation_world`)
SESSION_DEFAULTS: dict[str, Any] = {"start": 0.0, "operation": False, "warm_start": 3600.0}


def effect_scale(cfg: Mapping[str, Any], name: str) -> float:
    """The scale of effect ``name`` in ``cfg`` (0 when off); raises `ConfigError` for a negative one."""
    s = float(cfg["effects"][name]["scale"])
    if s < 0:
        raise ConfigError(f"effects.{name}.scale: expected >= 0, got {s}")
    return s


def with_effects(cfg: Mapping[str, Any], magnitudes: Mapping[str, float]) -> dict[str, Any]:
    """A copy of ``cfg`` with ``effects[name].scale = magnitude`` for each entry ("all": every effect)."""
    out = copy.deepcopy(dict(cfg))
    for name, m in magnitudes.items():
        names = EFFECTS if name == "all" else (name,)
        if name != "all" and name not in EFFECTS:
            raise ConfigError(f"effect {name!r}: expected one of {list(EFFECTS)} or 'all'")
        if not (isinstance(m, (int, float)) and not isinstance(m, bool) and math.isfinite(m) and m >= 0):
            raise ConfigError(f"effect {name!r}: expected a magnitude >= 0, got {m!r}")
        for n in names:
            out["effects"][n] = dict(out["effects"][n], scale=float(m))
    return out


def operation_world(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The operation session of a world: warm (the clock at ``session.warm_start``) and ``operation`` set."""
    out = copy.deepcopy(dict(cfg))
    out["session"] = dict(out["session"], operation=True, start=float(out["session"]["warm_start"]))
    return out


def load_worlds(path: str | Path | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The calibration and the operation world of a scenario file (both the default config for None).

    The file's top-level entries other than ``"calibration"`` and ``"operation"``
    override both worlds; those two, the one session each. A file without them
    describes one world used for both sessions (the paper's protocol).
    """
    from .config import default_config, merge_config, read_scenario_file

    base = default_config()
    if path is None:
        return base, copy.deepcopy(base)
    raw = read_scenario_file(path)
    cal_o, op_o = raw.pop("calibration", {}), raw.pop("operation", {})
    common = merge_config(base, raw)  # its errors name the key (as `load_scenario`'s do)
    return merge_config(common, cal_o, "calibration."), merge_config(common, op_o, "operation.")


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
