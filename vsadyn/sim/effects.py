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
spring_nonlinearity    progressive spring: ``tau = K d (1 + h (d / d_ref)^2)`` (``h`` = ``hardening``)
spring_hysteresis      a Coulomb-like internal friction of the spring: ``+ H tanh(d' / v_h)`` (loop area 4 H A)
engagement_play        in the operation session, level switches during motion (about every ``interval`` s, to an
                       adjacent level for ``hold`` s) and a play of half-width ``play`` that closes smoothly over
                       ``play_time`` after each engagement (a dead band in the spring deflection)
lost_motion            a constant dead band of full width ``width`` between the motor and the spring
load_friction          motor Coulomb friction grows with the transmitted torque: ``fc + mu |tau_J|``
position_friction      motor friction times ``1 + a sin(n q + phi)`` (``n`` periods per link revolution)
thermal_friction       motor friction times ``1 - drop (1 - exp(-t_s / T))``, ``t_s`` the session clock (cold start)
gear_ripple            motor-side torque ``A sin(k N theta + phi)``: harmonic ``k`` of the wave generator (ratio N)
encoder_error          the link encoder reads ``q + e sin(n q + phi)`` (eccentricity, ``n`` per revolution)
offset_drift           the joint-torque and current readings drift by ``size min(t_s / time, 1)``
coloured_noise         first-order (AR(1)) noise of std ``tau_J``/``tau_m`` and correlation time ``correlation_time``
cable_torque           a cable/hose torque on the link ``-(k (q - r) + a sin(2 (q - r)))``
sample_timing          each sample taken ``e ~ N(0, jitter)`` late (its time stamp says so), and dropped with
                       probability ``drop_rate`` (the recording's ``valid`` is 0 and its values are the last good ones)
payload                an unknown point mass, drawn per recording in ``mass`` [kg], at a fraction ``point`` of link 2
=====================  =========================================================================================

Sessions. ``session.start`` is the session clock [s] at the first recording of
a world (each later recording starts where the earlier ones ended);
``session.operation`` marks the operation session (only there do level
switches happen). `operation_world` turns a calibration world into its
operation session: warm (``session.start = session.warm_start``), offsets
drifted, switches on. A scenario file may describe the two sessions
separately (`load_worlds`): ``{... common overrides ..., "calibration": {...},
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

__all__ = ["EFFECT_DEFAULTS", "SESSION_DEFAULTS", "EFFECTS", "effect_scale", "with_effects", "operation_world",
           "load_worlds", "PlantEffects", "RunEffects", "prepare_run_effects", "dead_band",
           "level_switch_schedule", "coloured_noise", "offset_drift", "forward_fill", "smoothstep"]

#: the effects, their default magnitudes and the sources of those numbers (all assumptions for this arm)
EFFECT_DEFAULTS: dict[str, dict[str, Any]] = {
    # Harmonic-drive and series-spring stiffness rises with load: the Harmonic Drive catalogues give a
    # three-segment torsional stiffness with K3/K1 of about 1.5-2.5, and Tuttle & Seering (1996, "A nonlinear
    # model of a harmonic drive gear transmission", IEEE T-RA 12(3)) measured the softening-to-hardening curve.
    # Assumption: 20 % stiffer at 0.05 rad (the deflection of the stiffest level at about 30 N m).
    "spring_nonlinearity": {"scale": 0.0, "hardening": 0.20, "deflection": 0.05},
    # Hysteresis of elastic joints: Taghirad & Belanger (1998, "Modeling and parameter identification of
    # harmonic drive systems", ASME JDSMC 120) and Ruderman & Bertram (2011, IFAC WC, "Modeling and
    # observation of hysteresis lost motion in elastic robot joints") report loops of a few per cent of the
    # rated torque. Assumption: 0.25 / 0.15 N m (about 1 % of the 25-40 N m range), v_h in rad/s.
    "spring_hysteresis": {"scale": 0.0, "torque": [0.25, 0.15], "rate": 0.01},
    # A discrete VSA engages a new spring through a locking mechanism; no published figure for this arm.
    # Assumption: 4 mrad of play closing over 0.1 s, a switch every 8 s on average held 1-3 s.
    "engagement_play": {"scale": 0.0, "play": [0.004, 0.004], "play_time": 0.10, "interval": 8.0,
                        "hold": [1.0, 3.0]},
    # Lost motion of harmonic drives: <= 1 arcmin (2.9e-4 rad) in the Harmonic Drive CSG/CSD catalogues;
    # Ruderman & Bertram (2011) measured lost motion of the same order. Assumption: 2 arcmin full width.
    "lost_motion": {"scale": 0.0, "width": [0.0006, 0.0006]},
    # Load-dependent friction: Bittencourt & Gunnarsson (2012, "Static friction in a robot joint - modeling
    # and identification of load and temperature effects", ASME JDSMC 134) and Hamon, Gautier & Garrec
    # (2010, IROS) find the Coulomb level growing by a few per cent of the load torque. Assumption: 2 %.
    "load_friction": {"scale": 0.0, "coefficient": [0.02, 0.02]},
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
    # problem of torque-controlled arms, e.g. the DLR/KUKA LWR). Assumption: 0.10 / 0.08 N m on tau_J and
    # 0.15 / 0.10 N m on the current's torque over 30 min, then constant.
    "offset_drift": {"scale": 0.0, "tau_J": [0.10, -0.08], "tau_m": [0.15, -0.10], "time": 1800.0},
    # Coloured measurement noise (electrical pick-up, filtering in the drives). Assumption: AR(1) noise of
    # 0.03 / 0.025 N m on tau_J and 0.05 / 0.03 N m on tau_m, correlation time 20 ms, beside the white noise.
    "coloured_noise": {"scale": 0.0, "tau_J": [0.03, 0.025], "tau_m": [0.05, 0.03], "correlation_time": 0.02},
    # Cable or hose dress: a position-dependent torque on the links. Assumption (no published figure for
    # this arm): 0.6 / 0.25 N m/rad about the rest pose, plus a 0.15 / 0.05 N m two-period term.
    "cable_torque": {"scale": 0.0, "stiffness": [0.6, 0.25], "rest": [1.5708, 0.0], "amplitude": [0.15, 0.05]},
    # Real-time loop jitter of tens of us (e.g. Cereia, Bertolotti & Scanzio 2011, "Performance of a real-time
    # EtherCAT master under Linux", IEEE T-II 7(4)). Assumption: 20 us std, one dropped sample per 10 s.
    "sample_timing": {"scale": 0.0, "jitter": 2.0e-5, "drop_rate": 1.0e-4},
    # An unknown payload in the operation session (0-1.5 kg, issue statement), at 50-100 % of link 2.
    "payload": {"scale": 0.0, "mass": [0.0, 1.5], "point": [0.5, 1.0]},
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

    hardening: np.ndarray | None = None  # h / d_ref^2
    hysteresis: np.ndarray | None = None  # H
    hysteresis_rate: Any = 0.01
    load_mu: np.ndarray | None = None
    ripple_amp: np.ndarray | None = None
    ripple_k: np.ndarray | None = None  # harmonic x gear ratio
    ripple_phase: np.ndarray | None = None
    cable_k: np.ndarray | None = None
    cable_a: np.ndarray | None = None
    cable_rest: np.ndarray | None = None

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "PlantEffects | None":
        col = lambda v: np.asarray(v, dtype=np.float64).reshape(2, 1)
        e = cfg["effects"]
        out = cls()
        s = effect_scale(cfg, "spring_nonlinearity")
        if s > 0:
            out.hardening = col(s * float(e["spring_nonlinearity"]["hardening"])
                                / float(e["spring_nonlinearity"]["deflection"]) ** 2 * np.ones(2))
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
        return None if all(getattr(out, k) is None for k in ("hardening", "hysteresis", "load_mu", "ripple_amp",
                                                             "cable_k")) else out

    _FIELDS = ("hardening", "hysteresis", "load_mu", "ripple_amp", "ripple_k", "ripple_phase", "cable_k", "cable_a",
               "cable_rest")
    _OFF = {"hysteresis_rate": 1.0}  # what a run without the effect gets (its amplitude is zero)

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
        out = cls()
        for k in cls._FIELDS + ("hysteresis_rate",):
            cols = [None if p is None else getattr(p, k) for p in per_run]
            if k != "hysteresis_rate" and all(c is None for c in cols):
                continue
            if k == "hysteresis_rate" and out.hysteresis is None:
                continue
            fill = cls._OFF.get(k, 0.0)
            cols = [np.full((2, 1), fill) if c is None or (k == "hysteresis_rate" and p.hysteresis is None)
                    else np.broadcast_to(np.asarray(c, dtype=np.float64), (2, 1)) for c, p in
                    zip(cols, [p or cls() for p in per_run])]
            setattr(out, k, np.concatenate(cols, axis=1))
        return out

    def spring(self, d: np.ndarray, x: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Spring torque for deflection ``d`` (after any dead band), state ``x`` (4, 2, B), stiffness ``K``."""
        tau = K * d
        if self.hardening is not None:
            tau = tau * (1.0 + self.hardening * (d * d))
        if self.hysteresis is not None:
            tau = tau + self.hysteresis * np.tanh((x[3] - x[2]) / self.hysteresis_rate)
        return tau

    def motor_torque(self, theta: np.ndarray) -> np.ndarray | None:
        """Gear ripple on the motor side [N m] (None when off)."""
        if self.ripple_amp is None:
            return None
        return self.ripple_amp * np.sin(self.ripple_k * theta + self.ripple_phase)

    def link_torque(self, q: np.ndarray) -> np.ndarray | None:
        """Cable torque on the links [N m] (None when off)."""
        if self.cable_k is None:
            return None
        r = q - self.cable_rest
        return -(self.cable_k * r + self.cable_a * np.sin(2.0 * r))


def dead_band(d: np.ndarray, half_width: np.ndarray) -> np.ndarray:
    """Deflection through a dead band of ``half_width``: 0 inside, ``d -+ half_width`` outside (continuous)."""
    return d - np.minimum(np.maximum(d, -half_width), half_width)


# -------------------------------------------------------------- run effects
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
    payload: tuple | None = None  # (mass [kg], distance from joint 2 [m])
    position: tuple | None = None  # position-dependent friction (amplitude, periods, phase), each (2,)

    @property
    def any_dynamic(self) -> bool:
        return self.friction_factor is not None or self.dead_band is not None or self.position is not None

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        if self.payload is not None:
            d["payload"] = {"mass": float(self.payload[0]), "distance": float(self.payload[1])}
        if self.dropped is not None:
            d["dropped_samples"] = int(self.dropped.sum())
        return d


def level_switch_schedule(rng: np.random.Generator, level: int, duration: float, interval: float,
                          hold: Sequence[float], n_levels: int = 4) -> list[tuple[float, tuple[int, int]]]:
    """Switches from ``level`` to an adjacent level (held ``hold`` s) about every ``interval`` s, and back."""
    sched: list[tuple[float, tuple[int, int]]] = [(0.0, (level, level))]
    t = 0.0
    adj = [lv for lv in (level - 1, level + 1) if 1 <= lv <= n_levels]
    while True:
        t += float(rng.exponential(interval))
        h = float(rng.uniform(hold[0], hold[1]))
        if t + h >= duration - 0.5:
            return sched
        new = int(adj[int(rng.integers(len(adj)))])
        sched += [(round(t, 3), (new, new)), (round(t + h, 3), (level, level))]
        t += h


def coloured_noise(rng: np.random.Generator, n: int, std: Any, tc: float, fs: float) -> np.ndarray:
    """Stationary AR(1) noise, shape (n, len(std)), of standard deviation ``std`` and correlation time ``tc``."""
    std = np.asarray(std, dtype=np.float64)
    a = math.exp(-1.0 / (tc * fs)) if tc > 0 else 0.0
    w = rng.standard_normal((n, std.size))
    w[0] /= math.sqrt(1.0 - a * a) if a < 1 else 1.0  # start in the stationary distribution
    x = lfilter([math.sqrt(1.0 - a * a)], [1.0, -a], w, axis=0)
    return x * std


def offset_drift(size: Any, t_session: np.ndarray, time: float) -> np.ndarray:
    """The offset ``size min(t_s / time, 1)`` at session times ``t_session``, shape (N, len(size))."""
    frac = np.clip(np.asarray(t_session, dtype=np.float64) / float(time), 0.0, 1.0)
    return frac[:, None] * np.asarray(size, dtype=np.float64)[None, :]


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
                        session_time: float, switch_times: Sequence[float], l2: float) -> RunEffects:
    """The per-sample effects of one run on its grid ``t`` (recording time, warm-up negative)."""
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
    s = effect_scale(cfg, "thermal_friction")
    if s > 0:
        th = e["thermal_friction"]
        fac = fac * np.clip(1.0 - s * float(th["drop"]) * (1.0 - np.exp(-np.maximum(ts, 0.0)
                                                                        / float(th["time_constant"]))), 0.05, None)[:, None]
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
        out.offsets = (s * offset_drift(od["tau_J"], ts, od["time"]), s * offset_drift(od["tau_m"], ts, od["time"]))
    s = effect_scale(cfg, "coloured_noise")
    if s > 0:
        cn = e["coloured_noise"]
        tc = float(cn["correlation_time"])
        out.coloured = (s * coloured_noise(r_noise, n, cn["tau_J"], tc, fs),
                        s * coloured_noise(r_noise, n, cn["tau_m"], tc, fs))
    s = effect_scale(cfg, "payload")
    if s > 0:
        pl = e["payload"]
        mass = s * float(r_load.uniform(pl["mass"][0], pl["mass"][1]))
        out.payload = (mass, float(r_load.uniform(pl["point"][0], pl["point"][1])) * l2)
    return out
