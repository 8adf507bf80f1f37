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
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from ..fileio import read_json
from .effects import EFFECT_DEFAULTS, SESSION_DEFAULTS

__all__ = ["DEFAULT_CONFIG", "default_config", "merge_config", "full_config", "load_scenario", "config_hash"]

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
