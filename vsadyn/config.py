"""Every assumed number of the simulated DVSA arm, in one documented place.

**These are assumptions.** The published DVSA arm's stiffness table, inertias
and friction are not available; the values below are chosen to be physically
plausible for a 0.3 m + 0.25 m arm with harmonic-drive actuators and series
springs, and are named as such in every result this library writes.

The configuration is a nested dictionary. A scenario file (JSON) overrides any
subset of it (`load_scenario`); unknown keys are refused with `ConfigError` so a
typo never passes silently.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

from .errors import ConfigError

__all__ = ["DEFAULT_CONFIG", "default_config", "merge_config", "load_scenario", "config_hash"]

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
}


def default_config() -> dict[str, Any]:
    """A deep copy of `DEFAULT_CONFIG` (safe to modify)."""
    return copy.deepcopy(DEFAULT_CONFIG)


def merge_config(base: Mapping[str, Any], overrides: Mapping[str, Any], _path: str = "") -> dict[str, Any]:
    """Deep-merge ``overrides`` into a copy of ``base``; unknown keys raise `ConfigError`."""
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
            out[key] = copy.deepcopy(val)
    return out


def load_scenario(path: str | Path | None = None, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The default configuration with the overrides of a JSON scenario file applied.

    Raises `ConfigError` when the file is unreadable, not JSON, or names unknown keys.
    """
    cfg = default_config() if base is None else copy.deepcopy(dict(base))
    if path is None:
        return cfg
    p = Path(path)
    try:
        overrides = json.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"scenario file {p}: cannot read: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"scenario file {p}: expected JSON: {exc}") from exc
    if not isinstance(overrides, dict):
        raise ConfigError(f"scenario file {p}: expected a JSON object at top level")
    return merge_config(cfg, overrides)


def config_hash(cfg: Mapping[str, Any]) -> str:
    """A stable sha256 (hex, 16 chars) of a configuration, for caching generated data."""
    blob = json.dumps(cfg, sort_keys=True, separators=(",", ":")).encode("utf-8")
    return hashlib.sha256(blob).hexdigest()[:16]
