"""Linear analysis of the observers with python-control: transfer functions and bandwidths.

Every observer of this package is linear in its inputs once the model terms
are computed. With a perfect model the torque balance reduces to the
momentum ``z`` integrating ``tau_ext`` (``u`` cancels), so the transfer function
from the true external torque to the estimate, per joint, is

- momentum observer: ``G(z) = (1 - a) z / (z - a)``, ``a = exp(-K_O dt)``
  (the discretised ``K_O / (s + K_O)``);
- Kalman observer: the stationary filter in series with the momentum
  integrator ``p_k = p_{k-1} + dt tau_k``.

Both have unit DC gain (no bias for a constant torque).
"""

from __future__ import annotations

from typing import Any

import control
import numpy as np
import scipy.optimize

from vsadyn.errors import DimensionError

from .kalman import KalmanDisturbanceObserver
from .momentum import MomentumObserver

__all__ = ["transfer_function", "bandwidth", "observer_summary"]


def _joint(obs: Any, joint: int) -> int:
    if not 0 <= joint < obs.nj:
        raise DimensionError(f"joint: expected 0..{obs.nj - 1}, got {joint}")
    return joint


def transfer_function(obs: MomentumObserver | KalmanDisturbanceObserver, joint: int = 0) -> control.TransferFunction:
    """Discrete transfer function (sample time ``1 / fs``) from ``tau_ext`` to the estimate of ``joint``.

    Parameters
    ----------
    obs : MomentumObserver or KalmanDisturbanceObserver
    joint : int
        The joint (0-based).

    Returns
    -------
    control.TransferFunction
    """
    j = _joint(obs, joint)
    dt = obs.dt
    if isinstance(obs, MomentumObserver):
        a = float(np.exp(-obs.K[j] * dt))
        return control.tf([1.0 - a, 0.0], [1.0, -a], dt)
    if isinstance(obs, KalmanDisturbanceObserver):
        kp, kt = obs._kp[j], obs._kt[j]
        Kj = np.array([[kp], [kt]])
        IKH = np.eye(2) - Kj @ np.array([[1.0, 0.0]])
        A = IKH @ np.array([[1.0, dt], [0.0, 1.0]])
        # filter: x_k = A x_{k-1} + K z_k, tau_hat = [0 1] x_k (as a proper system: state s_k = x_{k-1})
        est = control.ss(A, Kj, np.array([[0.0, 1.0]]) @ A, np.array([[kt]]), dt)
        # plant: z_k = z_{k-1} + dt tau_k
        plant = control.tf([dt, 0.0], [1.0, -1.0], dt)
        return control.minreal(control.series(plant, control.ss2tf(est)), verbose=False)
    raise TypeError(f"expected a MomentumObserver or KalmanDisturbanceObserver, got {type(obs).__name__}")


def bandwidth(obs: MomentumObserver | KalmanDisturbanceObserver, joint: int = 0, dbdrop: float = -3.0) -> float:
    """First frequency [rad/s] where the gain of `transfer_function` is ``dbdrop`` below its DC gain.

    python-control's ``frequency_response`` (on the unit circle) brackets the
    crossing, which is then solved by bisection on ``G(exp(j w dt))``.
    (``control.bandwidth`` of python-control 0.10 evaluates a discrete system
    at ``z = j w`` instead, so it is not used for these discrete systems.)
    Returns ``inf`` if the gain never drops that far below Nyquist.

    Parameters
    ----------
    obs : MomentumObserver or KalmanDisturbanceObserver
    joint : int
        The joint (0-based).
    dbdrop : float
        The drop [dB] (negative).

    Returns
    -------
    float
        [rad/s].
    """
    G = transfer_function(obs, joint)
    dt = float(G.dt)
    target = abs(float(np.real(control.dcgain(G)))) * 10 ** (dbdrop / 20)
    w = np.geomspace(1e-3, np.pi / dt, 4000)
    mag = np.abs(control.frequency_response(G, w).complex).reshape(-1)
    below = np.nonzero(mag < target)[0]
    if below.size == 0:
        return float("inf")
    i = int(below[0])
    if i == 0:
        return float(w[0])
    lo, hi = w[i - 1], w[i]

    def f(x: float) -> float:
        return abs(complex(G(np.exp(1j * x * dt)))) - target

    return float(scipy.optimize.brentq(f, lo, hi, xtol=1e-12, rtol=1e-12))


def observer_summary(obs: MomentumObserver | KalmanDisturbanceObserver) -> dict[str, Any]:
    """Per joint: bandwidth [rad/s and Hz], DC gain and poles, for the docs.

    Parameters
    ----------
    obs : MomentumObserver or KalmanDisturbanceObserver

    Returns
    -------
    dict
    """
    out: dict[str, Any] = {"observer": type(obs).__name__, "side": obs.side, "joints": []}
    for j in range(obs.nj):
        G = transfer_function(obs, j)
        bw = bandwidth(obs, j)
        out["joints"].append({
            "bandwidth_rad_s": bw,
            "bandwidth_hz": bw / (2 * np.pi),
            "dc_gain": float(np.real(control.dcgain(G))),
            "poles": [complex(p) for p in control.poles(G)],
        })
    return out
