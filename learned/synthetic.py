"""Synthetic labelled recordings for tests and benchmarks (no simulator needed).

`synthetic_recording` makes a smooth multi-sine joint motion with a joint
torque of the form ``I ddq + G cos(q) + noise`` and collision events that add
a half-sine torque pulse to the joints while ``label == 1``. It is a stand-in of
the right size and shape for timing and for checks that a network can learn;
it is not a model of the arm (use `vsadyn.sim` for that).
"""

from __future__ import annotations

import numpy as np

from vsadyn.recording import Recording

__all__ = ["synthetic_recording"]


def synthetic_recording(duration: float = 10.0, fs: float = 1000.0, n_joints: int = 2, seed: int = 0,
                        event_rate: float = 0.3, event_ms: tuple[float, float] = (80.0, 250.0),
                        pulse_nm: tuple[float, float] = (1.0, 4.0), noise_nm: float = 0.05,
                        level: int = 4, name: str = "synthetic") -> Recording:
    """A labelled recording with collision pulses.

    Parameters
    ----------
    duration : float
        Length [s].
    fs : float
        Sampling rate [Hz].
    n_joints : int
    seed : int
        Seed of the numpy Generator that draws motion, events and noise.
    event_rate : float
        Mean collision events per second (0 for collision-free motion).
    event_ms : (float, float)
        Range of event durations [ms].
    pulse_nm : (float, float)
        Range of pulse amplitudes [N m] (the struck joint gets the full
        amplitude, the others a random fraction).
    noise_nm : float
        Standard deviation of the torque noise [N m].
    level : int
        Stiffness level written to ``stiffness_level``.

    Returns
    -------
    Recording
        With ``t``, ``q`` [rad], ``dq`` [rad/s], ``tau_J`` [N m],
        ``stiffness_level``, ``label`` and ``tau_ext`` [N m].
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    freqs = rng.uniform(0.1, 0.8, size=(3, n_joints))
    amps = rng.uniform(0.2, 0.6, size=(3, n_joints))
    phase = rng.uniform(0, 2 * np.pi, size=(3, n_joints))
    arg = 2 * np.pi * freqs[None] * t[:, None, None] + phase[None]
    q = (amps[None] * np.sin(arg)).sum(axis=1)
    dq_true = (amps[None] * 2 * np.pi * freqs[None] * np.cos(arg)).sum(axis=1)
    ddq = -(amps[None] * (2 * np.pi * freqs[None]) ** 2 * np.sin(arg)).sum(axis=1)
    inertia = np.linspace(0.3, 0.1, n_joints)
    grav = np.linspace(4.0, 1.5, n_joints)
    tau_ext = np.zeros((n, n_joints))
    label = np.zeros(n, dtype=np.int8)
    k = int(rng.uniform(0.5, 1.5) * fs)
    while event_rate > 0:
        k += int(rng.exponential(1.0 / event_rate) * fs) + int(0.3 * fs)
        length = int(rng.uniform(*event_ms) * fs / 1000.0)
        if k + length >= n - 1:
            break
        hit = rng.integers(n_joints)
        gains = rng.uniform(0.2, 0.8, n_joints) * rng.choice([-1.0, 1.0], n_joints)
        gains[hit] = rng.choice([-1.0, 1.0])
        pulse = np.sin(np.pi * np.arange(length) / length) * rng.uniform(*pulse_nm)
        tau_ext[k:k + length] += pulse[:, None] * gains[None, :]
        label[k:k + length] = 1
        k += length
    tau_J = inertia * ddq + grav * np.cos(q) - tau_ext + rng.normal(0.0, noise_nm, (n, n_joints))
    dq = dq_true + rng.normal(0.0, 0.01, (n, n_joints))
    return Recording(t=t, q=q, dq=dq, tau_J=tau_J, stiffness_level=np.full((n, n_joints), level, dtype=np.int8),
                     label=label, tau_ext=tau_ext, q_true=q, dq_true=dq_true, fs=fs,
                     meta={"name": name, "seed": int(seed), "level": int(level), "synthetic": True})
