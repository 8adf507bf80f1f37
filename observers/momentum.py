"""The generalized momentum observer (De Luca and Mattone 2003), in an exact discrete form.

Continuous form, with the measured momentum ``z`` and known torque ``u`` of
`observers.inputs` (``z = M(q) q'`` on the link side)::

    r(t) = K_O ( z(t) - z(0) - integral_0^t (u + r) ds ),   so   r' = K_O (tau_ext - r)

per joint with diagonal gains ``K_O`` [rad/s]: ``r`` is ``tau_ext`` seen through a
first-order low-pass of bandwidth ``K_O``.

**Exact discrete form.** Over one sample interval ``dt`` the mean external
torque follows from the momentum balance, ``tau_k = (z_k - z_{k-1}) / dt - (u_k
+ u_{k-1}) / 2`` (the trapezoid is exact for ``u`` linear over the interval),
and the first-order filter is integrated exactly for a torque constant over
the interval::

    r_k = a r_{k-1} + (1 - a) tau_k,   a = exp(-K_O dt),   r_0 = 0

For a step of external torque at a sample instant this gives
``r_k = (1 - exp(-K_O k dt)) tau_ext`` exactly; no forward-Euler error, and
any ``dt`` (a gap after dropped samples) is handled by the same formula.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.signal

from .base import ResidualObserver, per_joint

__all__ = ["MomentumObserver"]


class MomentumObserver(ResidualObserver):
    """Generalized momentum observer, link side or motor side (total momentum).

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
        The model the observer trusts; any Pinocchio model with ``nq == nv``
        works (the planar two-link arm uses a closed form).
    gains : float or array_like, shape (nj,)
        Observer gains ``K_O`` [rad/s] (bandwidth of ``r``), one per joint.
    side : {"link", "motor"}
        ``"link"`` reads q, q' and tau_J; ``"motor"`` reads q, q', theta' and
        tau_m (see `observers.inputs`).
    fs : float
        Nominal sampling rate [Hz].
    friction, reported_stiffness, closed_form
        See `observers.inputs.ObserverInputs`.
    payload : {"declared", "true", "none"}
        Which payload of each recording the model carries (`observers.inputs`).

    Attributes
    ----------
    K : ndarray, shape (nj,)
        Gains [rad/s].
    r : ndarray, shape (nj,)
        Current residual (external torque estimate) [N m]; NaN before the first sample.
    fault, n_dropped
        See `observers.base`.

    Examples
    --------
    >>> from vsadyn import ArmModel
    >>> model = ArmModel.load_json("identified_model.json")   # doctest: +SKIP
    >>> obs = MomentumObserver(model, gains=50.0)              # doctest: +SKIP
    >>> r = obs.residual(recording)                            # doctest: +SKIP
    """

    def __init__(self, model: Any, gains: Any = 50.0, side: str = "link", fs: float = 1000.0,
                 friction: bool = True, reported_stiffness: Any = None,
                 closed_form: bool | None = None, payload: str = "declared") -> None:
        super().__init__(model, side, fs, friction, reported_stiffness, closed_form, payload)
        self.K = per_joint("gains", gains, self.nj)
        self._a = [math.exp(-k * self.dt) for k in self.K]
        self._b = [-math.expm1(-k * self.dt) for k in self.K]
        self._Karr = self.K.copy()

    def reset(self) -> None:
        super().reset()
        self._r: Any = None

    @property
    def r(self) -> np.ndarray:
        return self.residual_now()

    def residual_now(self) -> np.ndarray:
        if self._r is None:
            return np.full(self.nj, np.nan)
        return np.array(self._r, dtype=np.float64)

    def coefficients(self, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(a, 1 - a)`` of the discrete filter for a step ``dt`` [s] (default ``1 / fs``)."""
        d = self.dt if dt is None else float(dt)
        return np.exp(-self.K * d), -np.expm1(-self.K * d)

    # ---------------------------------------------------------------- hooks
    def _init_state(self, z: Any, u: Any) -> None:
        self._r = (0.0,) * self.nj if self.inputs.fast else np.zeros(self.nj)

    def _advance(self, z: Any, u: Any, dt: float, nominal: bool) -> None:
        zp, up, r = self._z_prev, self._u_prev, self._r
        if self.inputs.fast:
            if nominal:
                a0, a1 = self._a
                b0, b1 = self._b
                inv = self.fs
            else:
                a0, a1 = math.exp(-self.K[0] * dt), math.exp(-self.K[1] * dt)
                b0, b1 = -math.expm1(-self.K[0] * dt), -math.expm1(-self.K[1] * dt)
                inv = 1.0 / dt
            x0 = (z[0] - zp[0]) * inv - 0.5 * (u[0] + up[0])
            x1 = (z[1] - zp[1]) * inv - 0.5 * (u[1] + up[1])
            self._r = (a0 * r[0] + b0 * x0, a1 * r[1] + b1 * x1)
            return
        if nominal:
            a, b, inv = np.asarray(self._a), np.asarray(self._b), self.fs
        else:
            a, b, inv = np.exp(-self._Karr * dt), -np.expm1(-self._Karr * dt), 1.0 / dt
        x = (z - zp) * inv - 0.5 * (u + up)
        self._r = a * r + b * x

    def _batch_uniform(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = np.zeros_like(z)
        x[1:] = (z[1:] - z[:-1]) * self.fs - 0.5 * (u[1:] + u[:-1])
        out = np.empty_like(z)
        for j in range(self.nj):
            out[:, j] = scipy.signal.lfilter([self._b[j]], [1.0, -self._a[j]], x[:, j])
        return out

    # ----------------------------------------------------------- fast path
    def step_fast(self, sample: Any) -> tuple[float, ...] | None:
        """`update` then the residual as a tuple of floats (no array allocation); None before the first sample."""
        self.update(sample)
        return self._r if self.inputs.fast or self._r is None else tuple(self._r.tolist())

    def __repr__(self) -> str:
        return f"MomentumObserver(side={self.side!r}, K={self.K.tolist()}, model={self.model.name!r})"
