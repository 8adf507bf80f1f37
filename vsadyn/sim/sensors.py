"""Sensor models at the logging rate (config section ``sensors``): the only home of the robot's sensors.

The simulator's batched loop and its recordings call these functions; nothing
else models a sensor.

- Encoders (link and motor, the motor one referred to the link side) quantise
  the angle to ``2 pi / counts``: ``quantise(x) = res * round(x / res)``.
- Velocities are causal estimates: the backward difference of the quantised
  angle, low-passed by a first-order filter with cut-off ``velocity_cutoff``::

      v_k = v_{k-1} + alpha ((x_k - x_{k-1}) fs - v_{k-1}),   alpha = 1 - exp(-2 pi f_c / fs)

- Joint torque as the robot reports it: ``tau_J = K_nominal(t) (theta_meas - q_meas)``
  plus white noise of std ``tau_J_noise`` (so a spring-stiffness error of the
  plant appears as a torque error, as on the real robot). ``K_nominal(t)`` is
  the data sheet's stiffness of the current level and, through a level switch,
  the same smooth blend from the old to the new level's value over the switch
  time as the spring's own stiffness (`vsadyn.sim.simulator.stiffness_track`):
  the sensor reports the torque the engaging spring carries, never the new
  level's stiffness times a deflection the old spring still holds.
- Motor torque from current: the commanded torque plus white noise of std ``tau_m_noise``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..recording import causal_velocity, velocity_alpha

__all__ = ["encoder_resolution", "quantise", "velocity_alpha", "VelocityEstimator", "velocity_estimate",
           "reported_joint_torque", "white_noise"]


def encoder_resolution(counts: float) -> float:
    """Angle of one encoder count [rad]."""
    return 2.0 * np.pi / float(counts)


def quantise(x: np.ndarray, resolution: float) -> np.ndarray:
    """Encoder reading of angle ``x`` [rad]: the nearest multiple of ``resolution``."""
    return resolution * np.round(np.asarray(x, dtype=np.float64) / resolution)


class VelocityEstimator:
    """Causal velocity estimate, one sample at a time (batched over any leading shape).

    Parameters
    ----------
    x0 : ndarray
        First angle reading [rad].
    fs : float
        Sampling rate [Hz].
    cutoff : float
        Low-pass cut-off [Hz].
    v0 : ndarray, optional
        Initial estimate [rad/s] (zero if omitted).
    """

    def __init__(self, x0: np.ndarray, fs: float, cutoff: float, v0: np.ndarray | None = None) -> None:
        self.fs = float(fs)
        self.alpha = velocity_alpha(cutoff, fs)
        self.x = np.array(x0, dtype=np.float64)
        self.v = np.zeros_like(self.x) if v0 is None else np.array(v0, dtype=np.float64)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Advance with the new reading ``x`` and return the estimate [rad/s]."""
        raw = (x - self.x) * self.fs
        self.v = self.v + self.alpha * (raw - self.v)
        self.x = np.array(x, dtype=np.float64)
        return self.v

    def step_over(self, x: np.ndarray, gap: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """Advance where ``keep`` (a reading received ``gap`` samples after the last one); elsewhere hold."""
        raw = (x - self.x) * (self.fs / gap)
        self.v = np.where(keep, self.v + self.alpha * (raw - self.v), self.v)
        self.x = np.where(keep, x, self.x)
        return self.v


def velocity_estimate(x: np.ndarray, fs: float, cutoff: float, v0: Any = 0.0) -> np.ndarray:
    """The `VelocityEstimator` run over a whole array ``x`` of shape (N, ...) (offline, same filter).

    `vsadyn.recording.causal_velocity` at cut-off ``cutoff`` (the light package's causal differentiator).
    """
    return causal_velocity(x, fs, cutoff, v0)


def reported_joint_torque(theta: np.ndarray, q: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """The joint torque a DVSA reports, ``K_reported (theta_meas - q_meas)`` [N m], before noise.

    ``stiffness`` is the data-sheet stiffness per sample and joint (shape of
    ``theta``) [N m/rad]: the current level's, blended through a level switch as
    the spring's engagement blends it (see the module docstring). The robot
    does not know its springs' true stiffness, so a stiffness error of the
    plant shows up as a torque error.
    """
    return stiffness * (theta - q)


def white_noise(rng: np.random.Generator, shape: tuple, std: Any) -> np.ndarray:
    """Gaussian white noise of per-joint standard deviation ``std`` (broadcast on the last axis)."""
    return rng.standard_normal(shape) * np.asarray(std, dtype=np.float64)
