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

Checkpoints
-----------
A hybrid's checkpoint (format ``learned.checkpoint``, `learned.detector`)
holds, besides the network, the description of its residual source under
``"residual"``: a JSON-able dict of format ``learned.hybrid.residual``
(`RESIDUAL_FORMAT`), version 1 (`RESIDUAL_VERSION`), whose values are those
of `vsadyn.detector_io.to_jsonable` (a model is a tagged `vsadyn.ArmModel`
description, bit for bit)::

    {"format": "learned.hybrid.residual", "version": 1,
     "source": "momentum_observer",        # the default: momentum_observer(arm_model, fs, **options)
     "arm_model": {...}, "options": {...} or None, "fs": 1000.0}

    {"format": "learned.hybrid.residual", "version": 1,
     "source": "torque_map",               # residual=observers.TorqueMapResidual(torque_map)
     "torque_map": {...}}

With it, `HybridDetector.load(path)` (and `vsadyn.load_detector`) needs
nothing else. A residual source of the caller's own (any other object or a
callable) is stored as ``None``: pass ``residual=`` (or ``arm_model=``) to
`HybridDetector.load`, which also overrides a stored description.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.errors import CheckpointError, ConfigError, DimensionError
from vsadyn.recording import Recording, Sample

from .detector import LearnedDetector

__all__ = ["HybridDetector", "momentum_observer", "RESIDUAL_FORMAT", "RESIDUAL_VERSION"]

#: format of the residual source's description in a hybrid's checkpoint
RESIDUAL_FORMAT = "learned.hybrid.residual"
RESIDUAL_VERSION = 1


def momentum_observer(arm_model: Any, fs: float = 1000.0, **options: Any) -> Any:
    """The default residual source: ``observers.MomentumObserver(arm_model, fs=fs, **options)``.

    ``arm_model`` is a `vsadyn.ArmModel` (the identified model) or the path of
    its JSON file (`vsadyn.ArmModel.load_json`).

    Parameters
    ----------
    arm_model : ArmModel or str or Path
        The identified model, or its JSON file.
    fs : float
        Sampling rate [Hz].
    **options
        Further arguments of `observers.MomentumObserver` (e.g. ``gains``).

    Returns
    -------
    observers.MomentumObserver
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

    def _extra_raw(self, rec: Recording) -> np.ndarray:
        return self._residual_of(rec)[:, :, None]

    # -------------------------------------------------------------- stream
    def _check_streamable(self) -> None:
        super()._check_streamable()
        src = self.residual_
        if src is not None and not (hasattr(src, "step") and hasattr(src, "reset")):
            raise ConfigError("the hybrid's residual source is a batch-only callable; streaming needs an "
                              "observer with reset() and step(sample)")

    def _stream_state(self) -> Any:
        obs = copy.deepcopy(self.residual_)
        obs.reset()
        return obs

    def _sample_features(self, sample: Sample, state: Any) -> tuple[np.ndarray, ...] | None:
        r = state.step(sample)  # the observer handles dropped samples itself
        base = super()._sample_features(sample, state)
        if base is None:
            return None
        r = np.ascontiguousarray(r, dtype=np.float64)
        if r.shape != (self.n_joints_,):
            raise DimensionError(f"residual: expected shape ({self.n_joints_},) from the stream, got {r.shape}")
        return base + (r,)

    # --------------------------------------------------------- checkpoints
    def residual_description(self) -> dict[str, Any] | None:
        """The JSON-able description of the fitted residual source (module docstring).

        None for a residual source of the caller's own, which the file cannot describe.
        """
        if self.residual_ is None:
            raise ConfigError("HybridDetector: not fitted; there is no residual source to describe")
        head = {"format": RESIDUAL_FORMAT, "version": RESIDUAL_VERSION}
        if self.residual is None:
            return {**head, "source": "momentum_observer", "arm_model": to_jsonable(self.residual_.model, "arm_model"),
                    "options": to_jsonable(self.observer_options, "observer_options"), "fs": float(self.fs_)}
        from observers.torque_map import TorqueMapResidual

        if type(self.residual_) is TorqueMapResidual:
            return {**head, "source": "torque_map", "torque_map": to_jsonable(self.residual_.map, "torque_map")}
        return None

    @staticmethod
    def _residual_overrides(desc: Any, path: str | Path) -> dict[str, Any]:
        """``load``'s keyword arguments that rebuild the residual source a description names."""
        if not isinstance(desc, dict) or desc.get("format") != RESIDUAL_FORMAT:
            found = desc.get("format") if isinstance(desc, dict) else type(desc).__name__
            raise CheckpointError(f"{path}: residual: expected a {RESIDUAL_FORMAT} description, got {found!r}")
        if desc.get("version") != RESIDUAL_VERSION:
            raise CheckpointError(f"{path}: residual: expected {RESIDUAL_FORMAT} version {RESIDUAL_VERSION}, "
                                  f"got version {desc.get('version')!r}")
        try:
            if desc.get("source") == "momentum_observer":
                return {"arm_model": from_jsonable(desc["arm_model"]),
                        "observer_options": from_jsonable(desc["options"])}
            if desc.get("source") == "torque_map":
                from observers.torque_map import TorqueMapResidual

                return {"residual": TorqueMapResidual(from_jsonable(desc["torque_map"]))}
        except KeyError as exc:
            raise CheckpointError(f"{path}: residual: the description lacks {exc}") from exc
        raise CheckpointError(f"{path}: residual: unknown source {desc.get('source')!r}; expected "
                              "'momentum_observer' or 'torque_map'")

    def _checkpoint(self) -> dict[str, Any]:
        ck = super()._checkpoint()
        ck["residual"] = self.residual_description()
        return ck

    def load_checkpoint(self, path: str | Path, _ck: dict | None = None) -> "HybridDetector":
        """Load weights and normalisation; the residual source comes from this detector's settings."""
        super().load_checkpoint(path, _ck)
        self.residual_ = self._make_residual(self.fs_)
        return self

    @classmethod
    def load(cls, path: str | Path, **overrides: Any) -> "HybridDetector":
        """Rebuild from a checkpoint, its residual source from the stored description (module docstring).

        ``arm_model=`` or ``residual=`` replace the stored source; either is
        needed when the checkpoint holds a source of the caller's own.
        """
        if "arm_model" not in overrides and "residual" not in overrides:
            ck = cls.read_checkpoint(path)
            if ck.get("detector") == cls.__name__:
                desc = ck.get("residual")
                if desc is None:
                    raise ConfigError("HybridDetector.load: the checkpoint describes no residual source (one of the "
                                      "caller's own, or a checkpoint older than the description); pass "
                                      "arm_model=... (the identified model) or residual=...")
                overrides = {**cls._residual_overrides(desc, path), **overrides}
        return super().load(path, **overrides)
