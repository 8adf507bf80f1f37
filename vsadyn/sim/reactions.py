"""What the arm does after a detector's alarm: the safety reactions of `vsadyn.sim.impact`.

A reaction starts at the alarm's sample plus the actuation latency (at least
one control period: the decision at sample k can act on the command of k + 1
at the earliest) and replaces the gain-scheduled PID's command
(`vsadyn.sim.controller`) per joint, with the measured signals ``q, theta``
and their causal velocity estimates:

==========  ======================================================================================================
``none``     nothing: the motion goes on (the reference row)
``stop``     hold the motor where it is: ``tau_m = g(q_h) + kp (theta_h - theta) - kd theta' + kt (q' - theta')``,
             ``q_h, theta_h`` the measured link and motor angles when the reaction starts (the integral is dropped)
``soften``   switch every joint to stiffness level 1 (the spring blends over the DVSA's ``switch_time``) and go
             on with the level-1 gains and motor targets
``reflex``   torque-mode retract along the external torque's direction ``d`` (unit, from a residual) for
             ``reflex_time``: ``tau_m = g(q) + T_r d - kd theta' + kt (q' - theta')``, then ``stop``
``zero_g``   gravity-compensated float: ``tau_m = g(q) + kt (q' - theta')`` (only the spring's oscillation damped)
==========  ======================================================================================================

``soften`` combines with one of the others: ``soften+stop``, ``soften+reflex``,
``soften+zero_g`` (the gains are then level 1's). ``g`` is the nominal model's
gravity torque; ``kp, kd, kt`` the controller's gains of the current level.

The commands are `stop_torque`, `retract_torque` and `zero_g_torque`; the
impact loop computes the PID's command first (`vsadyn.sim.controller.pid_torque`),
replaces it where a run reacts, and saturates the result at the motor's limit
(`vsadyn.sim.controller.saturate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["REACTIONS", "MODES", "Reaction", "parse_reaction", "stop_torque", "retract_torque", "zero_g_torque"]

#: the reaction names and what they may be combined into (``soften+<mode>``)
REACTIONS = ("none", "stop", "soften", "reflex", "zero_g", "soften+stop", "soften+reflex", "soften+zero_g")
#: what happens to the motor command: "track" (the PID goes on), or one of the safety modes
MODES = ("track", "stop", "reflex", "zero_g")


@dataclass(frozen=True)
class Reaction:
    """A parsed reaction: ``soften`` (switch to level 1) and a motor ``mode`` (one of `MODES`)."""

    soften: bool = False
    mode: str = "track"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"reaction mode: expected one of {list(MODES)}, got {self.mode!r}")

    @property
    def name(self) -> str:
        if not self.soften:
            return "none" if self.mode == "track" else self.mode
        return "soften" if self.mode == "track" else f"soften+{self.mode}"

    @property
    def acts(self) -> bool:
        """False for ``none``."""
        return self.soften or self.mode != "track"


def parse_reaction(name: str | Reaction) -> Reaction:
    """The `Reaction` of a name such as ``"stop"`` or ``"soften+stop"`` (see `REACTIONS`).

    Parameters
    ----------
    name : str or Reaction
        A name of `REACTIONS` (or a `Reaction`, returned as it is).

    Returns
    -------
    Reaction
    """
    if isinstance(name, Reaction):
        return name
    if not isinstance(name, str) or not name:
        raise ConfigError(f"reaction: expected one of {list(REACTIONS)}, got {name!r}")
    parts = name.split("+")
    known = {"none", "stop", "soften", "reflex", "zero_g"}
    bad = [p for p in parts if p not in known]
    if bad or len(set(parts)) != len(parts):
        raise ConfigError(f"reaction {name!r}: expected one of {list(REACTIONS)}")
    if "none" in parts:
        if len(parts) > 1:
            raise ConfigError(f"reaction {name!r}: 'none' combines with nothing; expected one of {list(REACTIONS)}")
        return Reaction()
    modes = [p for p in parts if p != "soften"]
    if len(modes) > 1:
        raise ConfigError(f"reaction {name!r}: at most one of stop, reflex, zero_g (with soften); "
                          f"expected one of {list(REACTIONS)}")
    return Reaction(soften="soften" in parts, mode=modes[0] if modes else "track")


# ------------------------------------------------------------------ the reactions' motor commands
# Every argument is an array of shape (2, B) (joint, run) unless said otherwise; ``gains`` has shape
# (2, B, 4), each joint's and run's [kp, ki, kd, kt] at its current level
# (`vsadyn.sim.controller.GainScheduledPID.gains_at`); the results are motor torques [N m] before saturation.
def stop_torque(gains: np.ndarray, gravity_hold: np.ndarray, theta_hold: np.ndarray, dq: np.ndarray,
                theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """``stop``: hold the motor where it was, ``g(q_h) + kp (theta_h - theta) - kd theta' + kt (q' - theta')``.

    Parameters
    ----------
    gains : ndarray, shape (2, B, 4)
    gravity_hold : ndarray, shape (2, B)
        The nominal gravity torque at the held link angles ``q_h`` [N m].
    theta_hold : ndarray, shape (2, B)
        The measured motor angles when the hold started [rad].
    dq, theta, dtheta : ndarray, shape (2, B)
        Link velocity estimate [rad/s], measured motor angle [rad], its velocity estimate [rad/s].

    Returns
    -------
    ndarray, shape (2, B)
    """
    return gravity_hold + gains[..., 0] * (theta_hold - theta) - gains[..., 2] * dtheta + gains[..., 3] * (dq - dtheta)


def retract_torque(gains: np.ndarray, gravity: np.ndarray, push: np.ndarray, dq: np.ndarray,
                   dtheta: np.ndarray) -> np.ndarray:
    """``reflex``: the torque-mode retract, ``g(q) + T_r d - kd theta' + kt (q' - theta')``.

    Parameters
    ----------
    gains : ndarray, shape (2, B, 4)
    gravity : ndarray, shape (2, B)
        The nominal gravity torque at the measured link angles [N m].
    push : ndarray, shape (2, B)
        ``T_r d``: the reflex torque per joint times the unit retract direction [N m].
    dq, dtheta : ndarray, shape (2, B)
        Link and motor velocity estimates [rad/s].

    Returns
    -------
    ndarray, shape (2, B)
    """
    return gravity + push - gains[..., 2] * dtheta + gains[..., 3] * (dq - dtheta)


def zero_g_torque(gains: np.ndarray, gravity: np.ndarray, dq: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """``zero_g``: the gravity-compensated float, ``g(q) + kt (q' - theta')``.

    Parameters
    ----------
    gains : ndarray, shape (2, B, 4)
    gravity : ndarray, shape (2, B)
        The nominal gravity torque at the measured link angles [N m].
    dq, dtheta : ndarray, shape (2, B)
        Link and motor velocity estimates [rad/s].

    Returns
    -------
    ndarray, shape (2, B)
    """
    return gravity + gains[..., 3] * (dq - dtheta)
