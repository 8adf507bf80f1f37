"""What every residual observer of this package shares: inputs, time steps, dropped samples.

An observer is a filter in the filterpy style: textbook symbols as attributes,
`reset` and `step(sample)` to advance, `residual(recording)` for a whole file
(vectorised where the time axis is uniform, the same equations otherwise).

**Time steps.** The nominal step is ``1 / fs``. An interval within 1e-6 of a
sample of that length uses precomputed coefficients; any other interval (after
dropped samples) uses the exact discrete form for its own length.

**Dropped samples.** A sample is dropped when ``sample.valid`` is False, a
needed signal is missing, a value is non-finite, a stiffness level is outside
1..4, or its time does not increase. Then `step` raises the ``fault`` flag,
counts it in ``n_dropped`` and **holds the state** (residual and the previous
momentum and torque); the next good sample clears ``fault`` and advances the
filter over the whole gap. The residual is never set to zero silently.
"""

from __future__ import annotations

import abc

import math
from typing import Any

import numpy as np

from vsadyn.errors import ConfigError, DimensionError
from vsadyn.recording import PAYLOAD_FIELDS, Recording, Sample

from .inputs import ObserverInputs

__all__ = ["ResidualObserver", "NOMINAL_STEP_TOL", "per_joint", "sample_signal"]

#: relative tolerance for treating a time step as exactly one nominal sample
NOMINAL_STEP_TOL = 1e-6
#: the per-joint signals of a `vsadyn.Sample` that are its own fields (any other name is one of its ``extras``)
_SAMPLE_JOINT_FIELDS = (frozenset(Sample.__dataclass_fields__) - {"t", "extras", "valid", "stiffness_level"}
                        - {name for pair in PAYLOAD_FIELDS for name in pair})


def sample_signal(sample: Sample, name: str) -> Any:
    """A per-joint signal of one sample by name, as `vsadyn.Recording.signal` reads it of a recording.

    Parameters
    ----------
    sample : vsadyn.Sample
    name : str
        A per-joint field of the sample (``"dq"``, ``"tau_J"``, ``"dq_ref"``, ...) or the name of one of its
        ``extras`` (a robot's own signal, e.g. ``"tau_dyn"``).

    Returns
    -------
    array_like, shape (nj,), or None
        The sample's value as it carries it (not copied, not checked); None where the sample lacks it.
    """
    return getattr(sample, name, None) if name in _SAMPLE_JOINT_FIELDS else sample.extras.get(name)


def per_joint(name: str, value: Any, nj: int, positive: bool = True, allow_zero: bool = False) -> np.ndarray:
    """``value`` (scalar or (nj,)) as a float array of shape (nj,), checked positive and finite."""
    a = np.asarray(value, dtype=np.float64).reshape(-1)
    if a.size == 1:
        a = np.full(nj, float(a[0]))
    if a.shape != (nj,):
        raise DimensionError(f"{name}: expected a scalar or {nj} values (one per joint), got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}: expected finite values, got {a.tolist()}")
    if positive and (np.any(a < 0) if allow_zero else np.any(a <= 0)):
        raise ConfigError(f"{name}: expected {'non-negative' if allow_zero else 'positive'} values, got {a.tolist()}")
    return a


class ResidualObserver(abc.ABC):
    """Base class: holds the inputs model, the sampling rate and the streaming bookkeeping.

    Subclasses implement `_init_state(z, u)`, `_advance(z, u, dt, nominal)`,
    `_batch_uniform(z, u)` and `residual_now()`.

    Attributes
    ----------
    inputs : ObserverInputs
    nj : int
    fs : float
        Nominal sampling rate [Hz].
    fault : bool
        True after a dropped sample until the next good one.
    n_dropped : int
        Dropped samples since `reset`.
    """

    def __init__(self, model: Any, side: str = "link", fs: float = 1000.0, friction: bool = True,
                 reported_stiffness: Any = None, closed_form: bool | None = None, payload: str = "declared") -> None:
        fs = float(fs)
        if not (math.isfinite(fs) and fs > 0):
            raise ConfigError(f"fs: expected a positive sampling rate [Hz], got {fs!r}")
        self.inputs = ObserverInputs(model, side, friction, reported_stiffness, closed_form, payload=payload)
        self.model = self.inputs.model
        self.side = side
        self.nj = self.inputs.nj
        self.fs = fs
        self.dt = 1.0 / fs
        self.reset()

    @property
    def needs_truth(self) -> bool:
        """Whether the observer reads ground truth (the true payload, ``payload="true"``): its samples are a
        recording's ``sample(k, truth=True)``."""
        return self.inputs.payload == "true"

    # ---------------------------------------------------------- streaming
    def reset(self) -> None:
        """Forget the past: the next sample initialises the observer."""
        self.fault = False
        self.n_dropped = 0
        self.n_steps = 0
        self._t_prev: float | None = None
        self._z_prev: Any = None
        self._u_prev: Any = None

    def update(self, sample: Sample) -> bool:
        """Advance by one sample; return False (and raise ``fault``) for a dropped sample."""
        zu = self.inputs.step(sample)
        t = sample.t
        if zu is None or not math.isfinite(t) or (self._t_prev is not None and t <= self._t_prev):
            self.fault = True
            self.n_dropped += 1
            return False
        z, u = zu
        if self._t_prev is None:
            self._init_state(z, u)
        else:
            dt = t - self._t_prev
            self._advance(z, u, dt, abs(dt * self.fs - 1.0) < NOMINAL_STEP_TOL)
        self._t_prev, self._z_prev, self._u_prev = t, z, u
        self.fault = False
        self.n_steps += 1
        return True

    def step(self, sample: Sample) -> np.ndarray:
        """Advance by one sample and return the external torque estimate, shape (nj,) [N m].

        Before the first good sample the estimate is NaN (nothing is known yet).
        """
        self.update(sample)
        return self.residual_now()

    @abc.abstractmethod
    def residual_now(self) -> np.ndarray:
        ...

    # ------------------------------------------------------------ batched
    def residual(self, recording: Recording) -> np.ndarray:
        """External torque estimate at every sample of ``recording``, shape (N, nj) [N m].

        Equal (to rounding) to calling `step` on each sample after `reset`;
        causal: row k depends on samples 0..k only. A dropped sample
        (``recording.valid`` False) is skipped as the stream skips it: its row
        holds the last good estimate (NaN before the first). The observer's
        streaming state is not changed.
        """
        z, u = self.inputs.batch(recording)
        n = recording.n_samples
        if n == 0:
            return np.zeros((0, self.nj))
        t = recording.t
        keep = None if recording.valid is None else np.asarray(recording.valid, dtype=bool)
        if keep is not None and not keep.all():
            # dropped samples, as the stream treats them: skipped, the estimate held until the next good one
            idx = np.flatnonzero(keep)
            out = np.full((n, self.nj), np.nan)
            if idx.size:
                out[idx] = self._batch_any(t[idx], z[idx], u[idx])
                filled = np.maximum.accumulate(np.where(keep, np.arange(n), -1))
                ok = filled >= 0
                out[ok] = out[filled[ok]]
            return out
        return self._batch_any(t, z, u)

    def _batch_any(self, t: np.ndarray, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        dt = np.diff(t)
        if np.all(np.abs(dt * self.fs - 1.0) < NOMINAL_STEP_TOL):
            return self._batch_uniform(z, u)
        return self._batch_loop(t, z, u)

    def _batch_loop(self, t: np.ndarray, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        saved = self.__dict__.copy()
        try:
            self.reset()
            out = np.empty_like(z)
            self._init_state(self._row(z[0]), self._row(u[0]))
            out[0] = self.residual_now()
            for k in range(1, t.shape[0]):
                d = t[k] - t[k - 1]
                zk, uk = self._row(z[k]), self._row(u[k])
                self._z_prev, self._u_prev = self._row(z[k - 1]), self._row(u[k - 1])
                self._advance(zk, uk, d, abs(d * self.fs - 1.0) < NOMINAL_STEP_TOL)
                out[k] = self.residual_now()
            return out
        finally:
            self.__dict__.clear()
            self.__dict__.update(saved)

    def _row(self, a: np.ndarray) -> Any:
        return tuple(a.tolist()) if self.inputs.fast else a.copy()

    # ------------------------------------------------------------ hooks
    @abc.abstractmethod
    def _init_state(self, z: Any, u: Any) -> None:
        ...

    @abc.abstractmethod
    def _advance(self, z: Any, u: Any, dt: float, nominal: bool) -> None:
        ...

    @abc.abstractmethod
    def _batch_uniform(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        ...
