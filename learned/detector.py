"""Learned collision detectors per the detector protocol, and their checkpoints.

`LearnedDetector` wraps any registered architecture (`learned.models`):

- ``fit(train_recordings)``: fits the min-max normalisation on the training
  recordings, builds causal windows (every sample with a complete window is
  one training example, labelled by ``label[k]``) and trains as published.
- ``score(recording, precision="float32")``: collision probability per
  sample, shape (N,).
- ``predict(recording, precision="float32")``: ``score > threshold`` (0.5).
- ``stream()``: a `LearnedStream` whose ``step(sample)`` advances the network
  incrementally (`learned.incremental`): each layer's columns are computed
  once, at the first sample whose window holds them, and kept in ring
  buffers, so a step costs about one new column per layer instead of the
  whole window.

Batch scoring has two precisions (`PRECISIONS`), both compiled forms of the
stream's incremental network (`learned.incremental`):

- ``"float32"``, the default: the float32 batch form (seven to eight times
  the float64 one's speed), whose probabilities are within float32 rounding of the
  stream's (`learned.incremental.FLOAT32_BOUND`, 2e-5; 5.4e-6 measured on a
  MAD-CNN trained as published). A sample whose float32 probability lies within
  `learned.incremental.TIE_TOL` (1e-4) of ``threshold`` is a possible tie:
  ``score`` gives it the exact float64 value (computed on its window alone), so
  that ``predict``'s decisions equal the stream's on every sample;
- ``"float64"``: the exact batch form, the same compiled operations as the
  stream's step, so the stream's probabilities equal ``score``'s bit for bit.

Both are causal (a sample's value depends on its window only), deterministic
and independent of the number of threads (``threads``). Decisions at samples
k < span - 1 use edge padding with the first sample (see `learned.windows`),
identically in ``predict`` and ``step``. ``score_windows`` (ready-made
windows) runs the float32 window form of the same network, equal to ``score``'s
float32 values bit for bit on a recording's windows in float64 (to the rounding
of the windows otherwise: `make_windows` builds them in float32).

Checkpoints (`save`, `load`, `load_checkpoint`) hold the weights, the
normalisation, the window, the channels and the detector's settings; they are
written atomically and read with ``torch.load(weights_only=True)``. Their
format is ``learned.checkpoint`` (version 1): a dict with ``format``,
``version``, ``detector`` (the class), ``architecture``, ``model_options``,
``channels``, ``n_joints``, ``fs``, ``window``, ``paper_faithful``,
``norm_lo``/``norm_hi`` (tensors, shape (nj, nc)), ``config`` (the
constructor's parameters, the conditioning's ``condition``,
``switch_horizon_s`` and ``payload_compensation`` included), ``history``,
``n_train_windows``, ``state_dict`` and ``payload_model`` (the model of the
payload terms, `learned.condition`, as `vsadyn.detector_io.to_jsonable`
describes it, or None); a `HybridDetector`'s also holds ``residual``, the description
of its residual source (`learned.hybrid`). `vsadyn.load_detector` reads any of
them through `load_learned_detector`; a loaded detector scores bit for bit as
the saved one. ``config`` holds the parameters by name; a checkpoint written
before a parameter was renamed (`RENAMED_PARAMS`: ``n_threads`` is now
``threads``) loads with the old name mapped to the new one.
"""

from __future__ import annotations

import importlib

import io
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from vsadyn.detector import Detector, StreamingDetector, as_recording_list, check_is_fitted
from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.errors import (
    CheckpointError,
    ConfigError,
    DimensionError,
    NonFiniteError,
    SignalError,
    TimeAxisError,
    TrainingDataError,
)
from vsadyn.fileio import atomic_write
from vsadyn.recording import MEASURED_JOINT_FIELDS, Recording, Sample

from .condition import DEFAULT_SWITCH_HORIZON_S, Conditioner
from .incremental import TIE_TOL, build_incremental
from .inference import make_inference
from .models import MODEL_NAMES, build_model, count_parameters
from .training import read_envelope, renamed_settings, seeded_model, train_model
from .windows import MinMaxScaler, WindowSpec, make_windows, raw_features

__all__ = ["LearnedDetector", "LearnedStream", "load_learned_detector", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION",
           "PRECISIONS", "RENAMED_PARAMS"]

CHECKPOINT_FORMAT = "learned.checkpoint"
CHECKPOINT_VERSION = 1
_PARAMS = ("model", "channels", "n_points", "spacing", "spacing_s", "epochs", "batch_size", "lr", "l2", "seed",
           "paper_faithful", "clip", "threads", "progress", "model_options", "threshold", "score_batch", "condition",
           "switch_horizon_s", "payload_compensation")
#: constructor parameters renamed since the first checkpoints (old name -> current name); `load` maps them
RENAMED_PARAMS = {"n_threads": "threads"}
#: the ``precision`` of `LearnedDetector.score`: the float32 batch form (default, ties exact) or the exact float64
PRECISIONS = ("float32", "float64")


class LearnedDetector(Detector):
    """A neural collision detector (MAD-CNN by default).

    Parameters
    ----------
    model : str
        Architecture name, one of `learned.models.MODEL_NAMES`.
    channels : sequence of str
        Per-joint input signals, read with ``Recording.signal`` (default
        ``("tau_J", "dq")``: joint torque [N m] and causal velocity [rad/s]).
    n_points : int
        Window points (11).
    spacing : int
        Window spacing [samples] (10); ignored when ``spacing_s`` is given.
    spacing_s : float or None
        Window spacing [s], converted at the training recordings' rate.
    epochs, batch_size, lr, l2, seed : training as published (30, 1000, 1e-3, 1e-3) and its seed.
    paper_faithful : bool
        The authors' preprocessing (centred Savitzky-Golay velocity, per-file
        min-max); **non-causal**, no streaming form.
    clip : bool
        Clip normalised inputs to [0, 1] (default False, see `learned.windows`).
    threads : int or None
        CPU threads for training (torch's) and for the float32 batch forms of
        `score` and `score_windows`, whose results do not depend on it (None:
        `learned.training.default_threads`: half of the usable CPUs, 1 to 4).
    progress : bool
        tqdm progress bar while training.
    model_options : dict or None
        Extra architecture options (``shared``, ``attention``, ``extra_fc``).
    threshold : float
        Decision threshold on the probability (0.5).
    score_batch : int
        Windows per call of the compiled window form in `score_windows`.
    condition : sequence of str
        Conditioning channels added to every joint's input after the signal
        channels (`learned.condition`): ``"switch"`` (time since the joint's
        last logged level switch [s], saturated at ``switch_horizon_s``),
        ``"payload_mass"`` (the declared mass [kg] on every joint),
        ``"payload_gravity"`` (the declared payload's gravity torque [N m]).
        Empty by default (none).
    switch_horizon_s : float
        Saturation of the ``"switch"`` channel [s] (0.25).
    payload_compensation : bool
        Take the declared payload's gravity torque off the ``tau_J``/``tau_m``
        channels (default False).
    payload_model : vsadyn.ArmModel or None
        The arm's (identified) model for ``"payload_gravity"`` and the
        compensation; the caller passes it (a checkpoint stores it).

    Attributes
    ----------
    net_ : the trained module (eval mode); ``scaler_`` : MinMaxScaler (None if
    paper_faithful); ``window_`` : WindowSpec; ``n_joints_``, ``fs_`` ;
    ``history_`` : loss per epoch; ``n_train_windows_``.
    """

    kind = "learned"
    extra_channels: tuple[str, ...] = ()
    FORMAT = CHECKPOINT_FORMAT
    FORMAT_VERSION = CHECKPOINT_VERSION

    def __init__(self, model: str = "MAD-CNN", channels: Sequence[str] = ("tau_J", "dq"), n_points: int = 11,
                 spacing: int = 10, spacing_s: float | None = None, epochs: int = 30, batch_size: int = 1000,
                 lr: float = 1e-3, l2: float = 1e-3, seed: int = 0, paper_faithful: bool = False,
                 clip: bool = False, threads: int | None = None, progress: bool = False,
                 model_options: dict | None = None, threshold: float = 0.5, score_batch: int = 50_000,
                 condition: Sequence[str] = (), switch_horizon_s: float = DEFAULT_SWITCH_HORIZON_S,
                 payload_compensation: bool = False, payload_model: Any = None) -> None:
        self.model = model
        self.channels = tuple(channels)
        self.n_points = n_points
        self.spacing = spacing
        self.spacing_s = spacing_s
        self.epochs = epochs
        self.batch_size = batch_size
        self.lr = lr
        self.l2 = l2
        self.seed = seed
        self.paper_faithful = paper_faithful
        self.clip = clip
        self.threads = threads
        self.progress = progress
        self.model_options = None if model_options is None else dict(model_options)
        self.threshold = threshold
        self.score_batch = score_batch
        self.condition = tuple(condition) if not isinstance(condition, str) else (condition,)
        self.switch_horizon_s = switch_horizon_s
        self.payload_compensation = payload_compensation
        self.payload_model = payload_model
        self.net_ = None

    # ------------------------------------------------------------ settings
    def get_params(self) -> dict[str, Any]:
        """The constructor's parameters (JSON-serialisable)."""
        out = {k: getattr(self, k) for k in _PARAMS}
        out["channels"] = list(self.channels)
        out["condition"] = list(self.condition)
        return out

    @property
    def input_channels(self) -> tuple[str, ...]:
        """Per-joint channels the network sees: ``channels``, any the detector adds, then ``condition``."""
        return self.channels + self.extra_channels + self.condition

    def _conditioner(self) -> Conditioner:
        """The conditioning of this detector's settings (`learned.condition`); `ConfigError` for bad ones."""
        return Conditioner(self.condition, self.switch_horizon_s, self.payload_compensation, self.payload_model,
                           self.channels)

    def _check_params(self) -> None:
        if self.model not in MODEL_NAMES:
            raise ConfigError(f"model: expected one of {list(MODEL_NAMES)}, got {self.model!r}")
        if not self.channels or not all(isinstance(c, str) for c in self.channels):
            raise ConfigError(f"channels: expected a non-empty sequence of signal names, got {self.channels!r}")
        if len(set(self.input_channels)) != len(self.input_channels):
            raise ConfigError(f"channels: expected distinct names, got {list(self.input_channels)}")
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"threshold: expected a probability in (0, 1), got {self.threshold!r}")
        self._cond = self._conditioner()

    # ------------------------------------------------------------ features
    def _raw(self, rec: Recording) -> np.ndarray:
        """Per-sample features before normalisation, shape (N, nj, n_input_channels), float64: the signal
        channels (less the declared payload's gravity torque where compensated), the detector's own, the
        conditioning channels."""
        base = raw_features(rec, self.channels, self.paper_faithful)
        cond = getattr(self, "_cond", None) or self._conditioner()
        chans, comp = cond.batch(rec) if cond.active else (None, None)
        if comp is not None:
            for i in cond.torque_index:
                base[:, :, i] = base[:, :, i] - comp
        parts = [base, self._extra_raw(rec)]
        if chans is not None:
            parts.append(chans)
        parts = [p for p in parts if p is not None]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=2)

    def _extra_raw(self, rec: Recording) -> np.ndarray | None:
        """The detector's own channels (``extra_channels``), shape (N, nj, n_extra), or None (hook)."""
        return None

    def _normalised(self, rec: Recording, raw: np.ndarray) -> np.ndarray:
        if self.paper_faithful:
            return MinMaxScaler.whole_file(raw)
        return self.scaler_.transform(raw)

    def _checked_raw(self, rec: Recording, spec: WindowSpec) -> np.ndarray:
        name = rec.meta.get("name", "?")
        if rec.n_samples < spec.span:
            raise DimensionError(
                f"recording {name!r}: expected at least {spec.span} samples for one window "
                f"({spec.n_points} points at spacing {spec.spacing}), got {rec.n_samples}"
            )
        raw = self._raw(rec)
        bad = ~np.isfinite(raw)
        if bad.any():
            k, j, c = np.argwhere(bad)[0]
            raise NonFiniteError(
                f"recording {name!r}: expected finite inputs, got {raw[k, j, c]} in channel "
                f"{self.input_channels[c]!r} at sample {k}, joint {j}"
            )
        return raw

    # ----------------------------------------------------------------- fit
    def fit(self, recordings: Recording | Sequence[Recording]) -> "LearnedDetector":
        """Train on labelled recordings (the paper: the 4-minute level-4 collision set); returns self."""
        self._check_params()
        recs = as_recording_list(recordings)
        fs = recs[0].fs
        nj = recs[0].n_joints
        for r in recs:
            if r.fs != fs:
                raise TrainingDataError(f"recording {r.meta.get('name', '?')!r}: expected fs={fs} Hz like the first, got {r.fs}")
            if r.n_joints != nj:
                raise TrainingDataError(f"recording {r.meta.get('name', '?')!r}: expected {nj} joints like the first, "
                                        f"got {r.n_joints}")
            if r.label is None:
                raise SignalError(f"recording {r.meta.get('name', '?')!r}: training needs a 'label' signal")
        spec = (WindowSpec.from_seconds(self.spacing_s, fs, self.n_points) if self.spacing_s is not None
                else WindowSpec(self.n_points, self.spacing))
        self._prepare_fit(recs)
        raws = [self._checked_raw(r, spec) for r in recs]
        self.scaler_ = None if self.paper_faithful else MinMaxScaler(self.clip).fit(raws)
        first = spec.span - 1
        nc = len(self.input_channels)
        # every complete window, built once into one contiguous array (the training set)
        X = np.empty((sum(a.shape[0] - first for a in raws), nj * nc, spec.n_points), dtype=np.float32)
        at = 0
        for r, a in zip(recs, raws):
            m = a.shape[0] - first
            make_windows(self._normalised(r, a), spec, start=first, out=X[at:at + m])
            at += m
        y = np.concatenate([r.label[first:] for r in recs]).astype(np.int64)
        opts = dict(self.model_options or {})
        net = seeded_model(lambda: build_model(self.model, nj, nc, spec.n_points, **opts), self.seed)
        self.history_ = train_model(net, X, y, epochs=self.epochs, batch_size=self.batch_size, lr=self.lr,
                                    l2=self.l2, seed=self.seed, threads=self.threads, progress=self.progress,
                                    desc=self.model)
        self.window_, self.n_joints_, self.fs_ = spec, nj, float(fs)
        self.n_train_windows_ = int(X.shape[0])
        self._set_net(net)
        return self

    def _prepare_fit(self, recs: list[Recording]) -> None:
        """Hook for subclasses (the hybrid tunes its residual here)."""

    def _set_net(self, net: torch.nn.Module) -> None:
        """Keep the trained module (eval mode) and its two inference forms (needs ``window_`` and ``scaler_``)."""
        self.net_ = net.eval()
        self._infer = make_inference(self.net_)
        sc = self.scaler_
        nj, nc = self.n_joints_, len(self.input_channels)
        lo = np.zeros((nj, nc)) if sc is None else sc.lo_
        scale = np.ones((nj, nc)) if sc is None else sc.scale_
        self._incremental = build_incremental(self.net_, self.window_.spacing, lo, scale,
                                              clip=bool(sc is not None and sc.clip))

    @property
    def n_parameters_(self) -> int:
        check_is_fitted(self, "net_")
        return count_parameters(self.net_)

    # --------------------------------------------------------------- score
    def _check_recording(self, rec: Recording) -> None:
        if not isinstance(rec, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
        if rec.n_joints != self.n_joints_:
            raise DimensionError(f"recording {rec.meta.get('name', '?')!r}: expected {self.n_joints_} joints, got {rec.n_joints}")
        if rec.fs != self.fs_:
            raise TimeAxisError(f"recording {rec.meta.get('name', '?')!r}: expected fs={self.fs_} Hz as in training, got {rec.fs}")

    def score(self, recording: Recording, precision: str = "float32") -> np.ndarray:
        """Collision probability per sample, shape (N,), float64 in [0, 1].

        Parameters
        ----------
        recording : Recording
        precision : {"float32", "float64"}
            ``"float32"`` (the default): the float32 batch form of the incremental network
            (`learned.incremental`, seven to eight times faster), except on the samples whose float32
            probability lies within `learned.incremental.TIE_TOL` of ``threshold`` (the ties), which get the
            exact float64 value: the decisions ``score > threshold`` are the stream's on every sample (the
            float32 error is far below the tolerance, tested and measured by ``python -m learned.bench``),
            and the other probabilities are within float32 rounding of the stream's. ``"float64"``: the
            exact float64 batch form, equal to the stream's probabilities bit for bit.

        Raises
        ------
        ConfigError
            Another ``precision``.
        """
        check_is_fitted(self, "net_")
        _check_precision(precision)
        self._check_recording(recording)
        feats = self._normalised(recording, self._checked_raw(recording, self.window_))
        return self._score_windows(feats, precision)

    def _score_windows(self, feats: np.ndarray, precision: str = "float32") -> np.ndarray:
        """Probabilities of every sample of normalised features (N, nj, nc) at ``precision`` (`score`)."""
        inc = self._incremental
        if precision == "float64":
            return inc.probability_batch(feats)
        p = inc.probability_batch32(feats, threads=_score_threads(self.threads))
        tie = np.flatnonzero(np.abs(p - self.threshold) < TIE_TOL)
        if tie.size:
            p[tie] = inc.probability_at(feats, tie)
        return p

    def score_windows(self, windows: np.ndarray) -> np.ndarray:
        """Collision probability of ready-made normalised windows, shape (B, nj*nc, T) -> (B,).

        The float32 window form of the incremental network (`learned.incremental.IncrementalNetwork.
        window_probability32`), ``score_batch`` windows per call, its first layer in float64: on a
        recording's windows in float64 it equals ``score``'s float32 probabilities bit for bit (before the
        ties are made exact); on the float32 windows of `make_windows`, to their rounding. For exact float64
        values, score the recording with ``precision="float64"``.
        """
        check_is_fitted(self, "net_")
        w = np.asarray(windows, dtype=np.float64)
        exp = (self.n_joints_ * len(self.input_channels), self.window_.n_points)
        if w.ndim != 3 or w.shape[1:] != exp:
            raise DimensionError(f"windows: expected shape (B, {exp[0]}, {exp[1]}), got {w.shape}")
        if not np.all(np.isfinite(w)):
            k = int(np.argmax(~np.isfinite(w).all(axis=(1, 2))))
            raise NonFiniteError(f"windows: expected finite values, got a non-finite value in window {k}")
        out = np.empty(w.shape[0], dtype=np.float64)
        step = max(1, int(self.score_batch))
        threads = _score_threads(self.threads)
        for a in range(0, w.shape[0], step):
            out[a:a + step] = self._incremental.window_probability32(w[a:a + step], threads=threads)
        return out

    @property
    def decision_threshold(self) -> float:
        """The probability threshold of ``predict`` (``threshold``, 0.5 as published)."""
        return float(self.threshold)

    def predict(self, recording: Recording, precision: str = "float32") -> np.ndarray:
        """Collision decision per sample, ``score(recording, precision) > threshold`` (0.5), bool shape (N,):
        the stream's decisions at either precision (`score`)."""
        return self.score(recording, precision) > self.threshold

    # -------------------------------------------------------------- stream
    def stream(self) -> "LearnedStream":
        """A fresh streaming form (the incremental network of `learned.incremental`)."""
        self._check_streamable()
        return LearnedStream(self)

    def _check_streamable(self) -> None:
        """Raise unless this detector is fitted and has a causal, sample-by-sample form."""
        check_is_fitted(self, "net_")
        if self.paper_faithful:
            raise ConfigError(
                "paper_faithful=True uses a centred velocity filter and whole-file normalisation, which need "
                "the future; it has no streaming form (use paper_faithful=False)"
            )

    def _sample_features(self, sample: Sample, state: Any) -> tuple[np.ndarray, ...] | None:
        """Raw features of one sample: one float64 array of shape (nj,) per input channel, or None if the
        sample lacks one (or holds one of another shape)."""
        if not sample.valid:
            return None
        shape = (self.n_joints_,)
        cols = []
        for name in self.channels:
            v = getattr(sample, name, None) if name in MEASURED_JOINT_FIELDS else None
            if v is None:
                v = sample.extras.get(name)
            if v is None:
                return None
            a = _joint_values(v, shape)
            if a is None:
                return None
            cols.append(a)
        return tuple(cols)

    def _stream_state(self) -> Any:
        """Per-stream state for `_sample_features` (the hybrid's residual stream)."""
        return None

    # --------------------------------------------------------- checkpoints
    def _checkpoint(self) -> dict[str, Any]:
        check_is_fitted(self, "net_")
        sc = self.scaler_
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "detector": type(self).__name__,
            "architecture": self.model,
            "model_options": dict(self.model_options or {}),
            "channels": list(self.input_channels),
            "n_joints": int(self.n_joints_),
            "fs": float(self.fs_),
            "window": {"n_points": int(self.window_.n_points), "spacing": int(self.window_.spacing)},
            "paper_faithful": bool(self.paper_faithful),
            "norm_lo": None if sc is None else torch.from_numpy(np.array(sc.lo_)),
            "norm_hi": None if sc is None else torch.from_numpy(np.array(sc.hi_)),
            "config": self.get_params(),
            "history": [float(h) for h in self.history_],
            "n_train_windows": int(self.n_train_windows_),
            "state_dict": {k: v.detach().clone() for k, v in self.net_.state_dict().items()},
            "payload_model": (None if self.payload_model is None
                              else to_jsonable(self.payload_model, "payload_model")),
        }

    def save(self, path: str | Path) -> Path:
        """Write a checkpoint atomically; returns the path."""
        obj = self._checkpoint()
        buf = io.BytesIO()
        torch.save(obj, buf)
        return atomic_write(path, lambda fh: fh.write(buf.getvalue()))

    @staticmethod
    def read_checkpoint(path: str | Path) -> dict[str, Any]:
        """Read and check a checkpoint file's envelope (``weights_only=True``)."""
        return read_envelope(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION)

    @classmethod
    def load(cls, path: str | Path, **overrides: Any) -> "LearnedDetector":
        """A detector rebuilt from a checkpoint (its saved settings, then ``overrides``)."""
        ck = cls.read_checkpoint(path)
        if ck.get("detector") != cls.__name__:
            raise CheckpointError(
                f"{path}: checkpoint holds a {ck.get('detector')!r}, not a {cls.__name__}; load it with "
                f"{ck.get('detector')}(...).load_checkpoint(path)"
            )
        params = renamed_settings(ck.get("config"), RENAMED_PARAMS, path)
        if ck.get("payload_model") is not None and "payload_model" not in overrides:
            params["payload_model"] = from_jsonable(ck["payload_model"])
        params.update(overrides)
        det = cls(**params)
        return det.load_checkpoint(path, _ck=ck)

    def load_checkpoint(self, path: str | Path, _ck: dict | None = None) -> "LearnedDetector":
        """Load weights and normalisation into this detector; its architecture and channels must match.

        Raises `CheckpointError` naming what differs (architecture, channels,
        options, preprocessing or the weights' shapes).
        """
        self._check_params()
        ck = self.read_checkpoint(path) if _ck is None else _ck
        if ck.get("architecture") != self.model:
            raise CheckpointError(f"{path}: checkpoint holds architecture {ck.get('architecture')!r}, "
                                  f"this detector is {self.model!r}")
        if list(ck.get("channels", [])) != list(self.input_channels):
            raise CheckpointError(f"{path}: checkpoint was trained on channels {ck.get('channels')}, "
                                  f"this detector uses {list(self.input_channels)}")
        if dict(ck.get("model_options") or {}) != dict(self.model_options or {}):
            raise CheckpointError(f"{path}: checkpoint has model options {ck.get('model_options')}, "
                                  f"this detector {self.model_options or {}}")
        if bool(ck.get("paper_faithful")) != bool(self.paper_faithful):
            raise CheckpointError(f"{path}: checkpoint has paper_faithful={ck.get('paper_faithful')}, "
                                  f"this detector {self.paper_faithful}")
        saved = ck.get("config") or {}
        for key, default in (("switch_horizon_s", DEFAULT_SWITCH_HORIZON_S), ("payload_compensation", False)):
            if saved.get(key, default) != getattr(self, key):
                raise CheckpointError(f"{path}: checkpoint has {key}={saved.get(key, default)!r}, "
                                      f"this detector {getattr(self, key)!r}")
        win = ck["window"]
        spec = WindowSpec(int(win["n_points"]), int(win["spacing"]))
        nj = int(ck["n_joints"])
        net = build_model(self.model, nj, len(self.input_channels), spec.n_points, **(self.model_options or {}))
        try:
            net.load_state_dict(ck["state_dict"])
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: weights do not fit {self.model} with {nj} joints, "
                                  f"{len(self.input_channels)} channels, {spec.n_points} points: {exc}") from exc
        if ck.get("norm_lo") is None:
            self.scaler_ = None
        else:
            sc = MinMaxScaler(self.clip)
            sc.lo_, sc.hi_ = ck["norm_lo"].numpy().astype(np.float64), ck["norm_hi"].numpy().astype(np.float64)
            if sc.lo_.shape != (nj, len(self.input_channels)):
                raise CheckpointError(f"{path}: normalisation has shape {sc.lo_.shape}, expected "
                                      f"({nj}, {len(self.input_channels)})")
            self.scaler_ = sc
        self.window_, self.n_joints_, self.fs_ = spec, nj, float(ck["fs"])
        self.history_ = list(ck.get("history", []))
        self.n_train_windows_ = int(ck.get("n_train_windows", 0))
        self._set_net(net)
        return self


def _check_precision(precision: Any) -> None:
    if precision not in PRECISIONS:
        raise ConfigError(f"precision: expected one of {list(PRECISIONS)}, got {precision!r}")


def _score_threads(threads: int | None) -> int:
    """Threads of the float32 batch forms: the detector's ``threads`` (None: `learned.training.default_threads`);
    the probabilities do not depend on it."""
    from .training import default_threads

    return int(threads) if threads else default_threads()


#: the classes a ``learned.checkpoint`` file may hold (its ``detector`` entry) -> "module:class", resolved when a
#: file names it (a subclass in a module of its own, the hybrid, is not imported here)
CHECKPOINT_CLASSES: dict[str, str] = {"LearnedDetector": "learned.detector:LearnedDetector",
                                      "HybridDetector": "learned.hybrid:HybridDetector"}


def load_learned_detector(path: str | Path, **overrides: Any) -> LearnedDetector:
    """The detector a ``learned.checkpoint`` file holds, of the class it names (`LearnedDetector` or `HybridDetector`).

    The loader `vsadyn.load_detector` uses for this format; ``overrides`` go to
    the class's ``load``.

    Parameters
    ----------
    path : str or Path
        A checkpoint written by ``save``.
    **overrides
        Passed to the class's ``load``.

    Returns
    -------
    LearnedDetector or HybridDetector
    """
    ck = LearnedDetector.read_checkpoint(path)
    name = ck.get("detector")
    if name not in CHECKPOINT_CLASSES:
        raise CheckpointError(f"{path}: checkpoint holds a {name!r}; expected one of {sorted(CHECKPOINT_CLASSES)}")
    module, attr = CHECKPOINT_CLASSES[name].split(":")
    return getattr(importlib.import_module(module), attr).load(path, **overrides)


def _joint_values(v: Any, shape: tuple[int]) -> np.ndarray | None:
    """``v`` as a C-contiguous float64 array of ``shape`` (itself when it already is one); None if it has another
    shape. One array type for every channel: the compiled stream step indexes their tuple."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.shape == shape and v.flags.c_contiguous:
        return v
    try:
        a = np.ascontiguousarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return a if a.shape == shape else None


class LearnedStream(StreamingDetector):
    """Streaming form of a fitted `LearnedDetector`: the incremental network, one sample at a time.

    ``step`` reads the sample's raw features, normalises them and advances the
    compiled network of `learned.incremental` by one sample: each layer's new
    columns are computed once and kept in per-class ring buffers of ``span``
    samples (the dilations, the window spacing and the pooling phases
    included), so a step costs about one column per layer. The probabilities
    equal ``score``'s bit for bit (the same compiled step). The first valid
    sample stands for the whole missing past (edge padding, as in ``predict``).

    Conditioning channels (`learned.condition`) are computed from every
    sample, dropped ones included (a level switch is logged whatever the
    sensors gave), and appended to the sample's channels as in ``score``.

    A dropped (``valid=False``) or non-finite sample does not advance the
    network; ``step`` returns the previous decision and ``fault`` is True until
    ``span`` valid samples have followed (the window then holds no gap again).

    Subclasses evaluate another form of the same network on the window
    (`learned.export.OnnxStream` and ``ProgramStream``) by overriding
    `_probability`.

    Parameters
    ----------
    det : LearnedDetector
        A fitted detector.
    """

    def __init__(self, det: LearnedDetector) -> None:
        self.det = det
        self.spec = det.window_
        self.span = self.spec.span
        self.state = det._stream_state()
        cond = det._conditioner()
        self._cond = cond.stream(det.n_joints_) if cond.active else None
        self._torque_index = cond.torque_index
        self._net = det._incremental
        self._net_state = self._net.new_state()
        self._threshold = float(det.threshold)
        self.fault = False
        self._clean = 0
        self.decision = False
        self.p = float("nan")

    def last_score(self) -> float:
        return self.p

    def _conditioned(self, cols: tuple[np.ndarray, ...], chans: tuple[np.ndarray, ...],
                     comp: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """One sample's channels compensated for the declared payload and followed by the conditioning ones
        (the operations of the batch form, `LearnedDetector._raw`)."""
        if comp is not None:
            cols = tuple(c - comp if i in self._torque_index else c for i, c in enumerate(cols))
        return cols + chans

    def _probability(self, cols: tuple[np.ndarray, ...]) -> float | None:
        """Advance by one sample's raw features (one (nj,) array per channel); its probability, or None
        (nothing advanced) if one of them is not finite."""
        p = self._net.step(self._net_state, cols)
        return None if p < 0.0 else p

    def step(self, sample: Sample) -> bool:
        extra = None if self._cond is None else self._cond.step(sample)  # every sample: switches are logged events
        cols = self.det._sample_features(sample, self.state)
        if cols is not None and self._cond is not None:
            cols = None if extra is None else self._conditioned(cols, *extra)
        p = None if cols is None else self._probability(cols)
        if p is None:
            self.fault, self._clean = True, 0
            return self.decision
        if self.fault:
            self._clean += 1
            if self._clean >= self.span:
                self.fault = False
        self.p = p
        self.decision = p > self._threshold
        return self.decision
