"""Every assumed number of the simulated DVSA arm, in one documented place.

**These are assumptions.** The published DVSA arm's stiffness table, inertias
and friction are not available; the values below are chosen to be physically
plausible for a 0.3 m + 0.25 m arm with harmonic-drive actuators and series
springs, and are named as such in every result this library writes.

The configuration is a nested dictionary. A scenario file (JSON) overrides any
subset of it (`load_scenario`; a top-level ``description`` string is allowed, and
a file may describe a calibration and an operation world, `vsadyn.sim.load_worlds`); unknown keys are refused with `ConfigError` so a
typo never passes silently, and so is a value of another kind than the default's:
a number where a number stands, a flag for a flag, and a table (list) of the
same shape as the default's (a ragged or resized table is refused).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from ..fileio import read_json

__all__ = ["DEFAULT_CONFIG", "default_config", "merge_config", "full_config", "load_scenario", "config_hash",
           "EFFECT_DEFAULTS", "EFFECTS", "SESSION_DEFAULTS", "effect_scale", "with_effects", "operation_world",
           "load_worlds"]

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


DEFAULT_CONFIG: dict[str, Any] = {
    # ------------------------------------------------------------------ arm
    "arm": {
        "urdf": "dvsa_2link.urdf",  # package data of vsadyn; link lengths 0.30 m and 0.25 m
        "gravity": [0.0, -9.81, 0.0],  # vertical x-y plane, table top at y = 0
    },
    # ------------------------------------------------- actuators (nominal CAD)
    "actuator": {
        # rotor + gearbox inertia referred to the link side [kg m^2] (ratio-squared scaled)
        "rotor_inertia": [0.060, 0.035],
        # discrete stiffness table [N m/rad]: rows = joints, columns = levels 1..4 (4 stiffest).
        # ASSUMPTION: spans about an order of magnitude, as DVSA designs do.
        "stiffness": [
            [60.0, 140.0, 300.0, 600.0],
            [40.0, 95.0, 200.0, 400.0],
        ],
        # spring engagement transient when a level changes [s] (smooth blend of the two stiffnesses)
        "switch_time": 0.02,
    },
    # ------------------------------------------------------ friction (nominal)
    # motor side: Coulomb + viscous + Stribeck, smoothed by tanh(v / v_smooth)
    "motor_friction": {
        "coulomb": [0.40, 0.28],  # [N m]
        "viscous": [0.30, 0.18],  # [N m s/rad]
        "stribeck": [0.18, 0.12],  # extra static friction at zero speed [N m]
        "v_stribeck": [0.10, 0.10],  # Stribeck velocity [rad/s]
        "v_smooth": [0.01, 0.01],  # tanh smoothing velocity [rad/s]
    },
    # link side (bearings): small Coulomb + viscous
    "link_friction": {
        "coulomb": [0.03, 0.02],
        "viscous": [0.010, 0.008],
        "stribeck": [0.0, 0.0],
        "v_stribeck": [0.10, 0.10],
        "v_smooth": [0.01, 0.01],
    },
    # ---------------------------------------- the "true" plant versus nominal
    # relative deviations (+0.08 = 8 % larger than the CAD value) unless stated
    "plant_deviation": {
        "mass": [0.08, -0.06],
        "com_shift": [0.012, -0.008],  # absolute shift of the centre of mass along the link [m]
        "inertia": [0.12, -0.10],  # about the centre of mass
        "rotor_inertia": [0.05, -0.04],
        "stiffness": [0.03, -0.025],  # every level of joint 1 / joint 2 (series springs' tolerance)
        "motor_coulomb": [0.25, -0.15],
        "motor_viscous": [0.30, 0.20],
        "motor_stribeck": [-0.20, 0.25],
        "link_coulomb": [0.50, 0.40],
        "link_viscous": [0.50, -0.30],
    },
    # ------------------------------------------- controller (gain-scheduled PID)
    # Acts on the motor side to make the link track q_ref:
    #   theta_d = q_ref + g_nom(q_ref) / K_nom(level)           (motor target: spring pre-deflected by gravity)
    #   tau_m = g_nom(q_ref) + ff + kp (theta_d - theta) + kd (dq_ref - dtheta)
    #           + ki * integral(q_ref - q) + kt (dq - dtheta)
    # with ff = (M_nom(q_ref) + B_nom) ddq_ref (nominal inertia feed-forward, switchable) and the last term a
    # spring-velocity feedback that damps the link oscillation. Gains per joint (rows) and level (columns 1..4).
    "controller": {
        "rate": 1000.0,  # [Hz]
        "kp": [[40.0, 55.0, 70.0, 90.0], [18.0, 24.0, 30.0, 38.0]],  # [N m/rad]
        "ki": [[60.0, 90.0, 120.0, 150.0], [30.0, 45.0, 60.0, 75.0]],  # [N m/(rad s)]
        "kd": [[2.0, 2.2, 2.5, 2.8], [0.8, 0.9, 1.0, 1.1]],  # [N m s/rad]
        "kt": [[1.0, 1.5, 2.0, 2.5], [0.4, 0.6, 0.8, 1.0]],  # spring-velocity damping [N m s/rad]
        "feedforward": True,
        "integral_limit": 0.2,  # anti-windup bound on the integrated link error [rad s]
        "tau_max": [40.0, 25.0],  # motor torque saturation (link side) [N m]
    },
    # -------------------------------------------------------------- motion
    # Random point-to-point rest-to-rest moves in the paper's constrained joint space (vsadyn.sim.motion).
    "motion": {
        "theta_m": 0.20,  # safety margin theta_m of the joint-space constraint [rad]
        "v_max": [1.5, 2.0],  # joint velocity limit [rad/s]
        "a_max": [6.0, 8.0],  # joint acceleration limit [rad/s^2]
        "min_move_time": 0.6,  # shortest move [s]
        "dwell": [0.05, 0.40],  # rest between moves, uniform [s]
        "ee_x_min": 0.05,  # targets alternate between x < -ee_x_min and x > ee_x_min [m]
        "min_move": 0.25,  # smallest joint-space move (max over joints) [rad]
        "max_tries": 2000,  # rejection-sampling tries per target before giving up
    },
    # --------------------------------------------- excitation (identification)
    "excitation": {
        "file": "excitation.json",  # package data of vsadyn; if absent a seeded random Fourier series is used
        "base_freq": 0.1,  # fallback: fundamental frequency [Hz] (period 10 s)
        "n_harmonics": 5,
        "q0": [1.5708, 0.0],  # fallback: centre of the motion [rad]
        "amplitude": [0.7, 0.9],  # fallback: largest excursion from q0 [rad]
    },
    # ---------------------------------------------------------- the calibration an integrator runs
    # (vsadyn.sim.protocol): the paper's protocol calibrates at level 4 alone (its excitation split); a world may
    # add the excitation trajectory at further levels (split "excitation" at each of them) and a load
    # identification with a known test mass at the tool (split "excitation_payload", the same trajectory at each
    # listed level, the mass declared exactly). "uncalibrated" is the stiffness prior of a level the
    # calibration does not determine: "table" (the design table) or "scaled" (the table times the ratio
    # identified / table at level 4: springs that share one tolerance)
    "calibration_plan": {
        "levels": "4",  # levels the excitation runs at, e.g. "4,3,2" (4 is always the protocol's own excitation)
        "excitation_s": 120.0,  # excitation at each further level [s]
        "test_mass": 0.0,  # the load identification's test mass [kg]; 0: none
        "test_mass_point": 1.0,  # where it sits along link 2 (a fraction of its length: 1 is the tool)
        "payload_s": 60.0,  # the load identification's excitation at each level [s]
        "uncalibrated": "scaled",
    },
    # ---------------------------------------------------------- collisions
    # An operator's tool pushes normal to a link with a smooth force profile (vsadyn.sim.contact):
    #   raised-cosine rise to the peak in `rise`, raised-cosine decay to zero at `duration`.
    # The tool's limit switch closes while the force exceeds `switch_threshold` (the ground-truth label).
    "collision": {
        "gap": [1.5, 5.0],  # rest between the end of one event and the onset of the next, uniform [s]
        "first_onset": [0.5, 3.0],  # onset of the first event of a recording, uniform [s]
        "light_fraction": 0.20,  # share of light touches
        "light_force": [3.0, 8.0],  # peak force of a light touch, uniform [N]
        "force": [8.0, 40.0],  # peak force of the others, uniform [N]
        "rise": [0.010, 0.060],  # rise time to peak [s]
        "duration": [0.080, 0.400],  # total contact duration [s]
        "point": [0.2, 0.95],  # contact point along the link, fraction of the link length
        "switch_threshold": 1.0,  # limit-switch closing force [N]
        "end_margin": 0.2,  # no event may end later than this before the end of a recording [s]
    },
    # ------------------------------------------------------------- sensors
    "sensors": {
        "rate": 1000.0,  # [Hz]
        "link_encoder_counts": 262144,  # counts per revolution (2^18)
        "motor_encoder_counts": 262144,  # counts per revolution, referred to the link side
        "tau_J_noise": [0.05, 0.04],  # white noise on the reported joint torque, std [N m]
        "tau_m_noise": [0.08, 0.05],  # motor torque from current, noise std [N m]
        "velocity_cutoff": 200.0,  # causal velocity estimate: first-order low-pass of the difference [Hz]
    },
    # ----------------------------------------------------------- simulator
    "sim": {
        "rate": 2000.0,  # internal fixed-step RK4 rate [Hz]; an integer multiple of the controller rate
        "chunk_duration": 30.0,  # long splits are cut into recordings of at most this length [s]
        "warmup": 0.5,  # simulated before t = 0 of every recording and discarded [s]
        "n_batches": 2,  # runs are integrated in this many fixed batches (results do not depend on workers)
        "n_workers": 2,  # processes that integrate the batches in parallel
        "friction": True,
        "contacts": True,
    },
    # ------------------------------------------- unmodelled effects (vsadyn.sim.effects)
    # every effect off (scale 0): the ideal world, whose structure identification fits exactly
    "effects": copy.deepcopy(EFFECT_DEFAULTS),
    # the session: clock at its first recording [s], operation or calibration, a warm session's start [s]
    "session": copy.deepcopy(SESSION_DEFAULTS),
}


def default_config() -> dict[str, Any]:
    """A deep copy of `DEFAULT_CONFIG` (safe to modify)."""
    return copy.deepcopy(DEFAULT_CONFIG)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_value(where: str, default: Any, val: Any) -> None:
    """Refuse an override of another kind or shape than the default value (see the module docstring)."""
    if isinstance(default, bool):
        if not isinstance(val, bool):
            raise ConfigError(f"config key {where!r}: expected true or false, got {val!r}")
    elif _is_number(default):
        if not _is_number(val) or not np.isfinite(val):
            raise ConfigError(f"config key {where!r}: expected a finite number, got {val!r}")
    elif isinstance(default, str):
        if not isinstance(val, str):
            raise ConfigError(f"config key {where!r}: expected a string, got {val!r}")
    elif isinstance(default, (list, tuple)):
        shape = np.shape(default)
        if not isinstance(val, (list, tuple)):
            raise ConfigError(f"config key {where!r}: expected a list of shape {list(shape)}, got {val!r}")
        try:
            arr = np.array(val, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"config key {where!r}: expected a table of numbers of shape {list(shape)}, "
                              f"got a ragged or non-numeric table {val!r}") from None
        if arr.shape != shape:
            raise ConfigError(f"config key {where!r}: expected a table of shape {list(shape)}, got shape "
                              f"{list(arr.shape)}")
        if not np.all(np.isfinite(arr)) or any(isinstance(x, bool) for x in np.ravel(np.array(val, dtype=object))):
            raise ConfigError(f"config key {where!r}: expected finite numbers, got {val!r}")


def merge_config(base: Mapping[str, Any], overrides: Mapping[str, Any], _path: str = "") -> dict[str, Any]:
    """Deep-merge ``overrides`` into a copy of ``base``.

    Unknown keys, and values of another kind or shape than the base's, raise
    `ConfigError` naming the key.

    Parameters
    ----------
    base : mapping
        A full configuration.
    overrides : mapping
        Entries to change, nested as in ``base``.
    _path : str
        The key prefix in error messages (internal).

    Returns
    -------
    dict

    Examples
    --------
    >>> from vsadyn.sim import default_config, merge_config
    >>> merge_config(default_config(), {"sim": {"n_workers": 1}})["sim"]["n_workers"]
    1
    """
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"config{' ' + _path.rstrip('.') if _path else ''}: expected a mapping, "
                          f"got {type(overrides).__name__}")
    out = copy.deepcopy(dict(base))
    for key, val in overrides.items():
        where = f"{_path}{key}"
        if key not in out:
            raise ConfigError(f"unknown config key {where!r}; expected one of {sorted(out)}")
        if isinstance(out[key], dict):
            if not isinstance(val, Mapping):
                raise ConfigError(f"config key {where!r}: expected a mapping, got {type(val).__name__}")
            out[key] = merge_config(out[key], val, where + ".")
        else:
            _check_value(where, out[key], val)
            out[key] = copy.deepcopy(val)
    return out


def full_config(config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The default configuration with ``config`` (a full or partial configuration) merged in.

    Parameters
    ----------
    config : mapping, optional
        Overrides of the default configuration (`vsadyn.sim.config`); unknown keys raise `ConfigError`.

    Returns
    -------
    dict
    """
    return default_config() if config is None else merge_config(default_config(), config)


def load_scenario(path: str | Path | None = None, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The default configuration with the overrides of a JSON scenario file applied.

    Raises `ConfigError` when the file is unreadable, not JSON, or names unknown keys.

    Parameters
    ----------
    path : str or Path, optional
        A JSON scenario file (None: no overrides).
    base : mapping, optional
        The configuration to apply them to (default: `default_config`).

    Returns
    -------
    dict
    """
    cfg = default_config() if base is None else copy.deepcopy(dict(base))
    if path is None:
        return cfg
    p = Path(path)
    overrides = read_scenario_file(p)
    if "calibration" in overrides or "operation" in overrides:
        raise ConfigError(f"scenario file {p}: describes a calibration and an operation world; "
                          "expected one world here (read it with vsadyn.sim.load_worlds)")
    return merge_config(cfg, overrides)


def read_scenario_file(path: str | Path) -> dict[str, Any]:
    """The overrides of a JSON scenario file (its optional top-level ``description`` string dropped).

    Raises `ConfigError` when the file is unreadable, not JSON or not an object.
    """
    p = Path(path)
    overrides = read_json(p, "scenario file", ConfigError)
    if not isinstance(overrides, dict):
        raise ConfigError(f"scenario file {p}: expected a JSON object at top level")
    out = dict(overrides)
    d = out.pop("description", "")
    if not isinstance(d, str):
        raise ConfigError(f"scenario file {p}: 'description' expected a string, got {type(d).__name__}")
    return out



def config_hash(cfg: Mapping[str, Any]) -> str:
    """A stable sha256 (hex, 16 chars) of a configuration, for caching generated data.

    Parameters
    ----------
    cfg : mapping
        A configuration.

    Returns
    -------
    str
    """
    blob = json.dumps(cfg, sort_keys=True, separators=(",", ":")).encode("utf-8")
    return hashlib.sha256(blob).hexdigest()[:16]


# ------------------------------------------------------------ world transforms
def effect_scale(cfg: Mapping[str, Any], name: str) -> float:
    """The scale of effect ``name`` in ``cfg`` (0 when off); raises `ConfigError` for a negative one."""
    s = float(cfg["effects"][name]["scale"])
    if s < 0:
        raise ConfigError(f"effects.{name}.scale: expected >= 0, got {s}")
    return s


def with_effects(cfg: Mapping[str, Any], magnitudes: Mapping[str, float]) -> dict[str, Any]:
    """A copy of ``cfg`` with ``effects[name].scale = magnitude`` for each entry ("all": every effect).

    Parameters
    ----------
    cfg : mapping
        A configuration.
    magnitudes : mapping of str to float
        Effect name (one of `EFFECTS`, or ``"all"``) to its scale (0 off, 1 its default magnitude).

    Returns
    -------
    dict

    Examples
    --------
    >>> from vsadyn.sim import default_config, with_effects
    >>> with_effects(default_config(), {"gear_ripple": 2.0})["effects"]["gear_ripple"]["scale"]
    2.0
    """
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
    """The operation session of a world: warm (the clock at ``session.warm_start``) and ``operation`` set.

    Parameters
    ----------
    cfg : mapping
        The calibration world's configuration.

    Returns
    -------
    dict
    """
    out = copy.deepcopy(dict(cfg))
    out["session"] = dict(out["session"], operation=True, start=float(out["session"]["warm_start"]))
    return out


def load_worlds(path: str | Path | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The calibration and the operation world of a scenario file (both the default config for None).

    The file's top-level entries other than ``"calibration"`` and ``"operation"``
    override both worlds; those two, the one session each. A file without them
    describes one world used for both sessions (the paper's protocol).

    Parameters
    ----------
    path : str or Path, optional
        A scenario file.

    Returns
    -------
    calibration, operation : dict
        The two worlds' configurations.
    """

    base = default_config()
    if path is None:
        return base, copy.deepcopy(base)
    raw = read_scenario_file(path)
    cal_o, op_o = raw.pop("calibration", {}), raw.pop("operation", {})
    common = merge_config(base, raw)  # its errors name the key (as `load_scenario`'s do)
    return merge_config(common, cal_o, "calibration."), merge_config(common, op_o, "operation.")
