"""Residual sources of the adaptive detectors: what ``r`` is before any correction or compensation.

`observers.AdaptiveResidualDetector` thresholds ``r - c - theta . psi``; its
``source`` gives ``r``, for a whole recording (``residual``) and one sample at
a time (``stream().step(sample)``, None for a sample it cannot use):

- a dynamic model (`vsadyn.ArmModel` or ``pinocchio.Model``): the link-side
  `observers.MomentumObserver`'s external torque estimate (its first-order
  filter's pole ``a_f`` passes the compensation's regressors through the same
  filter);
- a `vsadyn.TorqueMap`: its residual (`observers.TorqueMapResidual`);
- a signal name (``"tau_J"``): the measured torque itself, a model-free
  residual for a learned correction to explain.

A model or a torque map is stepped through a private, reset copy (the step
wrapper), so a stream never shares state with the detector or another stream.
"""

from __future__ import annotations

import abc
import copy
from typing import Any

import numpy as np

from vsadyn.model import TorqueMap
from vsadyn.recording import Recording, Sample

from .base import sample_signal
from .momentum import MomentumObserver
from .torque_map import TorqueMapResidual

__all__ = ["make_source"]


class _Source(abc.ABC):
    """The residual ``r`` before compensation; ``a_f`` is its first-order filter's pole per joint (0: none)."""

    nj: int
    a_f: np.ndarray
    torque_signal: str
    needed: tuple
    model: Any = None

    @abc.abstractmethod
    def residual(self, rec: Recording) -> np.ndarray:
        """The residual of a whole recording, shape (N, nj)."""

    @abc.abstractmethod
    def stream(self) -> Any:
        """An object whose ``step(sample)`` gives the residual of one sample, or None for a dropped one."""


class _ObjectStep:
    """A private, reset copy of a residual object; ``step`` is None where the object raised its ``fault``."""

    def __init__(self, obj: Any, method: str) -> None:
        self.obj = copy.deepcopy(obj)
        self.obj.reset()
        self._step = getattr(self.obj, method)

    def step(self, s: Sample) -> Any:
        r = self._step(s)
        return None if self.obj.fault or r is None else r


class _ObjectSource(_Source):
    """A source backed by an observer or a torque-map residual (``residual``, ``reset``, a step method)."""

    def __init__(self, obj: Any, step_method: str) -> None:
        self.obj, self._method = obj, step_method

    def residual(self, rec: Recording) -> np.ndarray:
        return self.obj.residual(rec)

    def stream(self) -> _ObjectStep:
        return _ObjectStep(self.obj, self._method)


class _MomentumSource(_ObjectSource):
    def __init__(self, model: Any, gains: Any, fs: float, reported_stiffness: Any, friction: bool) -> None:
        obs = MomentumObserver(model, gains=gains, fs=fs, reported_stiffness=reported_stiffness, friction=friction)
        super().__init__(obs, "step_fast")
        self.nj = obs.nj
        self.a_f = np.exp(-obs.K / fs)
        self.torque_signal = obs.inputs.torque_signal
        self.model = obs.model
        self.needed = obs.inputs.needed


class _MapSource(_ObjectSource):
    def __init__(self, torque_map: TorqueMap) -> None:
        res = TorqueMapResidual(torque_map)
        super().__init__(res, "step")
        self.nj = res.nj
        self.a_f = np.zeros(self.nj)
        self.torque_signal = torque_map.torque_signal
        self.needed = res.signals


class _SignalSource(_Source):
    """The measured torque itself: a model-free residual for a learned estimator to explain."""

    def __init__(self, name: str, nj: int) -> None:
        self.name = name
        self.nj = nj
        self.a_f = np.zeros(nj)
        self.torque_signal = name
        self.needed = (name,)

    def residual(self, rec: Recording) -> np.ndarray:
        return np.array(rec.signal(self.name), dtype=np.float64)

    def stream(self) -> "_SignalStep":
        return _SignalStep(self.name, self.nj)


class _SignalStep:
    def __init__(self, name: str, nj: int) -> None:
        self.name, self.nj = name, nj

    def step(self, s: Sample) -> Any:
        v = sample_signal(s, self.name)
        if v is None or np.shape(v) != (self.nj,):
            return None
        return np.asarray(v, dtype=np.float64)


def make_source(source: Any, fs: float, nj: int, gains: Any, reported_stiffness: Any, friction: bool) -> "_Source":
    """The residual source ``source`` stands for (see the module docstring).

    Parameters
    ----------
    source : vsadyn.ArmModel, pinocchio.Model, vsadyn.TorqueMap or str
        A dynamic model, a torque map or the name of a measured torque signal.
    fs : float
        Sampling rate [Hz] (the momentum observer's).
    nj : int
        Number of joints (a signal source's width).
    gains : float or array_like, shape (nj,)
        The momentum observer's gains [rad/s] (a model source only).
    reported_stiffness : array_like, optional
        The data-sheet stiffness table the robot reports tau_J with (a model source only).
    friction : bool
        Whether the momentum observer models friction (a model source only).

    Returns
    -------
    _Source
        ``residual(rec) -> (N, nj)``, ``stream()``, the pole ``a_f`` (nj,), ``torque_signal``, ``needed``
        signals, ``nj`` and ``model`` (None without one).
    """
    if isinstance(source, TorqueMap):
        return _MapSource(source)
    if isinstance(source, str):
        return _SignalSource(source, nj)
    return _MomentumSource(source, gains, fs, reported_stiffness, friction)
