"""The residual + MAD-CNN hybrid: MAD-CNN whose per-joint channels add an observer's residual.

Each joint's input gets a third channel, ``"residual"``: the external torque
estimate [N m] of a causal residual observer computed with the **identified**
model (by default `observers.MomentumObserver` on the link side). The network
is MAD-CNN's architecture with three channels per joint (``"Hybrid"`` in
`learned.models`).

The residual source is any object with the residual-observer interface of
`observers`:

- ``residual(recording) -> ndarray, shape (N, nj)`` (causal, batched), and
- ``reset()`` and ``step(sample) -> ndarray, shape (nj,)`` (streaming).

A plain callable ``residual_fn(recording) -> (N, nj)`` is accepted too; the
detector then scores and predicts but has no streaming form.

Training data: like MAD-CNN, the level-4 collision recordings; the hybrid may
also be given the level-4 free-motion recording that the observers use for
tuning (state so beside its results: it then sees 5 more minutes of data than
the pure learned models).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from vsadyn.errors import ConfigError, DimensionError
from vsadyn.recording import Recording, Sample

from .detector import LearnedDetector

__all__ = ["HybridDetector", "momentum_observer"]


def momentum_observer(arm_model: Any, fs: float = 1000.0, **options: Any) -> Any:
    """The default residual source: ``observers.MomentumObserver(arm_model, fs=fs, **options)``.

    ``arm_model`` is a `vsadyn.ArmModel` (the identified model) or the path of
    its JSON file (`vsadyn.ArmModel.load_json`).
    """
    try:
        from observers import MomentumObserver
    except ImportError as exc:  # pragma: no cover - the package ships with observers
        raise ConfigError("the default hybrid residual needs the observers package "
                          "(or pass residual=... with residual()/reset()/step())") from exc
    if isinstance(arm_model, (str, Path)):
        from vsadyn.model import ArmModel

        arm_model = ArmModel.load_json(arm_model)
    return MomentumObserver(arm_model, fs=fs, **options)


class HybridDetector(LearnedDetector):
    """MAD-CNN on ``channels + ("residual",)``; see the module docstring.

    Parameters
    ----------
    arm_model : vsadyn.ArmModel, path or None
        The identified model for the default momentum observer.
    residual : object, callable or None
        A residual source (``residual``/``reset``/``step``) or a batch-only
        callable; None builds `momentum_observer` from ``arm_model`` at fit.
    observer_options : dict or None
        Keyword arguments of the default observer (e.g. ``gains``).
    **kwargs
        `LearnedDetector` parameters (``model`` defaults to ``"Hybrid"``).
    """

    kind = "hybrid"
    extra_channels = ("residual",)

    def __init__(self, arm_model: Any = None, residual: Any = None, observer_options: dict | None = None,
                 model: str = "Hybrid", **kwargs: Any) -> None:
        super().__init__(model=model, **kwargs)
        self.arm_model = arm_model
        self.residual = residual
        self.observer_options = None if observer_options is None else dict(observer_options)
        self.residual_ = None

    def get_params(self) -> dict[str, Any]:
        out = super().get_params()
        out["observer_options"] = self.observer_options
        return out

    def _make_residual(self, fs: float) -> Any:
        if self.residual is not None:
            src = self.residual
            if not (callable(src) or hasattr(src, "residual")):
                raise ConfigError(f"residual: expected an observer (residual/reset/step) or a callable, "
                                  f"got {type(src).__name__}")
            return src
        if self.arm_model is None:
            raise ConfigError("HybridDetector: expected arm_model (the identified model) or residual=...")
        return momentum_observer(self.arm_model, fs=fs, **(self.observer_options or {}))

    def _prepare_fit(self, recs: list[Recording]) -> None:
        self.residual_ = self._make_residual(recs[0].fs)

    def _residual_of(self, rec: Recording) -> np.ndarray:
        src = self.residual_
        r = src.residual(rec) if hasattr(src, "residual") else src(rec)
        r = np.asarray(r, dtype=np.float64)
        if r.shape != (rec.n_samples, rec.n_joints):
            raise DimensionError(f"residual: expected shape ({rec.n_samples}, {rec.n_joints}), got {r.shape}")
        return r

    def _raw(self, rec: Recording) -> np.ndarray:
        base = super()._raw(rec)
        return np.concatenate([base, self._residual_of(rec)[:, :, None]], axis=2)

    # -------------------------------------------------------------- stream
    def stream(self):
        src = self.residual_
        if src is not None and not (hasattr(src, "step") and hasattr(src, "reset")):
            raise ConfigError("the hybrid's residual source is a batch-only callable; streaming needs an "
                              "observer with reset() and step(sample)")
        return super().stream()

    def _stream_state(self) -> Any:
        obs = copy.deepcopy(self.residual_)
        obs.reset()
        return obs

    def _sample_features(self, sample: Sample, state: Any) -> np.ndarray | None:
        r = np.asarray(state.step(sample), dtype=np.float64)  # the observer handles dropped samples itself
        base = super()._sample_features(sample, state)
        if base is None:
            return None
        return np.concatenate([base, r[:, None]], axis=1)

    # --------------------------------------------------------- checkpoints
    def load_checkpoint(self, path: str | Path, _ck: dict | None = None) -> "HybridDetector":
        """Load weights and normalisation; the residual source comes from this detector's settings."""
        super().load_checkpoint(path, _ck)
        self.residual_ = self._make_residual(self.fs_)
        return self

    @classmethod
    def load(cls, path: str | Path, **overrides: Any) -> "HybridDetector":
        """Rebuild from a checkpoint; pass ``arm_model=`` or ``residual=`` (not stored in the file)."""
        if "arm_model" not in overrides and "residual" not in overrides:
            raise ConfigError("HybridDetector.load: pass arm_model=... (the identified model) or residual=...")
        return super().load(path, **overrides)
