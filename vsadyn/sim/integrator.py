"""One step of the classical fourth-order Runge-Kutta method: the integrator of every simulation here.

The closed-loop simulator (`vsadyn.sim.simulator`; its compiled loop,
`vsadyn.sim.compiled`, repeats this step's expressions), its open-loop physics
checks (`vsadyn.sim.simulator.integrate`), the impact simulator
(`vsadyn.sim.impact`) and the body's free vibration (`vsadyn.sim.body`) all
advance their states with `rk4_step`. What varies within a step (a spring's
stiffness blending after a level switch, a contact force that is linear in
time between control instants) enters as the derivative's further arguments
at the step's start, middle and end; what is held over the step (the motor
torque) is passed the same at all three.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from ..errors import DimensionError

__all__ = ["rk4_step"]

#: a state: one array, or a tuple of arrays integrated together (e.g. the arm's and the body's)
State = Any


def _axpy(x: State, a: float, d: State) -> State:
    """``x + a * d``, part by part for a state in parts."""
    if isinstance(x, tuple):
        return tuple(xi + a * di for xi, di in zip(x, d))
    return x + a * d


def rk4_step(deriv: Callable[..., State], x: State, h: float,
             inputs: Sequence[Sequence[Any]] = ((), (), ())) -> State:
    """Advance ``dx/dt = deriv(x, *u(t))`` by one classical Runge-Kutta step of length ``h``.

    ``x(t + h) = x + h/6 (k1 + 2 (k2 + k3) + k4)`` with ``k1 = deriv(x, *u0)``,
    ``k2 = deriv(x + h/2 k1, *u_half)``, ``k3 = deriv(x + h/2 k2, *u_half)``,
    ``k4 = deriv(x + h k3, *u1)``.

    Parameters
    ----------
    deriv : callable
        ``deriv(x, *u) -> dx/dt`` of the same structure as ``x`` (an array of
        its shape, or a tuple with one such array per part).
    x : ndarray, or tuple of ndarray
        The state at t, e.g. the arm's of shape (4, 2, B) (q, theta, dq,
        dtheta [rad, rad/s]; joint; run), or a tuple of parts advanced
        together, e.g. the arm's and the body's (offset and velocity, (4, B)).
    h : float
        Step [s].
    inputs : sequence of three sequences
        The further arguments ``u`` of ``deriv`` at t, t + h/2 and t + h: the
        same objects for what is held over the step (a motor torque of shape
        (2, B) [N m]), three values for what varies (a stiffness of shape
        (2, B) [N m/rad]).

    Returns
    -------
    ndarray, or tuple of ndarray
        The state at t + h, of the structure and shapes of ``x``.

    Examples
    --------
    >>> import numpy as np
    >>> x = rk4_step(lambda x, a: a * x, np.array([1.0]), 0.1, ((-1.0,), (-1.0,), (-1.0,)))
    >>> bool(abs(x[0] - np.exp(-0.1)) < 1e-7)
    True
    """
    if len(inputs) != 3:
        raise DimensionError(f"inputs: expected the derivative's arguments at t, t + h/2 and t + h (3 entries), "
                             f"got {len(inputs)}")
    u0, um, u1 = inputs
    half = 0.5 * h
    k1 = deriv(x, *u0)
    if isinstance(x, tuple) and (not isinstance(k1, tuple) or len(k1) != len(x)):
        raise DimensionError(f"deriv: expected a derivative in {len(x)} parts like the state, got "
                             f"{len(k1) if isinstance(k1, tuple) else 'one array'}")
    k2 = deriv(_axpy(x, half, k1), *um)
    k3 = deriv(_axpy(x, half, k2), *um)
    k4 = deriv(_axpy(x, h, k3), *u1)
    sixth = h / 6.0
    if isinstance(x, tuple):
        return tuple(xi + sixth * (a + 2.0 * (b + c) + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))
    return x + sixth * (k1 + 2.0 * (k2 + k3) + k4)
