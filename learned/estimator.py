"""A causal torque estimator trained on collision-free data only.

`TorqueEstimator` predicts, at every sample k, a per-joint target signal (the
measured joint torque, or the residual of an identified model) from the recent
history of state signals. It is trained on collision-free recordings only; a
collision detector then thresholds the prediction error.

Window
------
At sample k the network sees every input channel of every joint at the samples
``k - i * spacing`` for ``i = 0 .. n_points - 1`` (causal: nothing after k).
Before the first complete window (k < span - 1, ``span = (n_points - 1) *
spacing + 1``) the missing past is the recording's first sample (edge
padding), identically in `TorqueEstimator.predict` and `EstimatorStream`.
Training uses complete windows only. The flattened network input is
time-major: ``x[(i * nj + j) * nc + c]`` is channel c of joint j at the i-th
point, oldest first.

Normalisation
-------------
Per joint and channel, mean and standard deviation fitted on the training
recordings (a constant channel gets a unit standard deviation); the targets
likewise per joint. At run time these are fixed constants (causal).
Normalised inputs are clipped to ``[-INPUT_CLIP, INPUT_CLIP]`` (64 training
standard deviations; the exact inference below needs a bound).

Network and training
--------------------
An MLP on the flattened window (``nj * n_channels * n_points`` inputs), tanh
hidden layers, ``nj`` outputs (one network for all joints, so that couplings
are learned). Adam on the mean squared error of the normalised targets plus
``l2 * sum ||W||^2`` over the weight matrices (not the biases), mini-batches
from a permutation drawn each epoch by a `torch.Generator` seeded with
``seed`` (consecutive slices of the windows gathered in that order, as in
`learned.training`); the initial weights come from the same seed
(`seeded_model`). Training runs with deterministic algorithms, a fixed thread
count (`torch_threads`) and denormals flushed to zero, so the same seed and
thread count give bit-identical weights on the same machine. The last 10 % of
the training windows (in recording order) are held out for validation; the
weights of the epoch with the lowest validation loss are kept. ``fit`` refuses
a recording with a labelled collision (``label == 1``): train on its
collision-free stretches (`vsadyn.collision_free_segments`).

Exact inference
---------------
After fitting, the weights are copied to float64 numpy arrays. ``predict``
runs the affine layers in numpy (in chunks of rows, with BLAS); the stream
runs one row in a single compiled call (numba, `observers._kernels.estimator_step`
on preallocated float64 state; `observers.AdaptiveResidualDetector` runs the
same network, `observers._kernels.mlp_stage`, inside its own step). To make the
stream's output equal ``predict``'s rows bit for bit, every affine layer is
evaluated in **exact** fixed-point arithmetic carried by float64: per layer,
the inputs are rounded to a grid ``gx`` and the weights to a grid ``gw``
(powers of two), the bias to the grid ``gx * gw``, with the grids chosen so
that the sum of the absolute values of all products and the bias is at most
``2**52`` grid units. Then every product, every partial sum and every fused
multiply-add that any BLAS kernel may form is an integer multiple of ``gx *
gw`` below ``2**53`` of them, hence exactly representable: ``x @ W + b`` is
the exact value whatever the summation order, blocking, threading or batch
size. The elementwise steps are the same operations on each element in both
paths: normalisation, clipping, rounding to a grid by ``rint`` and
power-of-two scaling, and de-normalisation are correctly rounded (or exact)
whichever code performs them, and ``tanh`` and its rounding to the next
grid are one compiled function in both (`observers._kernels.tanh_on_grid`),
never NumPy's vectorised ``tanh``, whose SIMD path may differ from the scalar
one in the last bit. That function forms ``tanh`` without a call (a table
and a polynomial for ``exp``, in a loop that vectorises) and asks the C
library's ``tanh`` only for a layer with a value near a rounding boundary of
the grid; it equals ``rint(tanh(s) * scale) * unit`` with the library's
``tanh`` bit for bit (the margin is 175 times both functions' error bounds),
at a seventh of the cost: the library's tanh was half of the network's time.
For the default layout the grids are
``2**-20`` training standard deviations for the inputs, ``2**-23`` for the
tanh activations and ``2**-19`` (first layer) to ``2**-22`` (other layers) of
a layer's largest weight; the numpy inference then follows the trained network
(evaluated in float64) to a few 1e-6 of the targets' standard deviation.

Dropped samples
---------------
The stream skips a sample with ``valid == False`` (it holds the previous
prediction and raises ``fault``), so after a drop its window is made of the
received samples only; ``predict`` sees the recording's rows as they are,
including the held values of dropped samples. The two agree sample for sample
on recordings without dropped samples.

Checkpoints (`TorqueEstimator.save`, `TorqueEstimator.load`) are ``torch.save``
files of plain values and tensors, written atomically and read with
``torch.load(weights_only=True)``; a SHA-256 of the weights and the
normalisation (`checkpoint_digest`) reveals damaged tensor bytes, which
``torch.load`` itself does not notice. The settings are stored by name (``params``); a
file written before a parameter was renamed (`RENAMED_PARAMS`: ``inputs`` is
now ``channels``, ``n_threads`` is ``threads``) loads with the old names
mapped to the new ones. Nested in a detector's JSON file (the
unfitted template of `observers.AdaptiveResidualDetector`'s ``correction``,
`vsadyn.detector_io`), an estimator is its settings only (``get_params``); the
fitted one travels as its checkpoint.
"""

from __future__ import annotations

import hashlib
import io
import math
import operator
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vsadyn.detector import as_recording_list, check_is_fitted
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
from vsadyn.recording import MEASURED_JOINT_FIELDS, TRUTH_JOINT_FIELDS, Recording, Sample, check_joint_array

from .training import _deterministic, flushed_denormals, read_envelope, renamed_settings, seeded_model, torch_threads
from .windows import WindowSpec, windows_at

__all__ = ["TorqueEstimator", "EstimatorStream", "checkpoint_digest", "ESTIMATOR_FORMAT", "ESTIMATOR_VERSION",
           "INPUT_CLIP", "RENAMED_PARAMS"]

ESTIMATOR_FORMAT = "learned.estimator"
ESTIMATOR_VERSION = 1
#: normalised inputs are clipped to +-INPUT_CLIP training standard deviations (a power of two)
INPUT_CLIP = 64.0
#: validation share of the training windows (the last ones)
VAL_FRACTION = 0.1
#: rows per chunk in `TorqueEstimator.predict`
_PREDICT_CHUNK = 4096
#: the special input name for the stiffness level (``Recording.stiffness_level`` as float)
LEVEL = "level"
_PARAMS = ("channels", "n_points", "spacing", "spacing_s", "hidden", "epochs", "batch_size", "lr", "l2",
           "max_train_samples", "seed", "threads", "progress")
#: constructor parameters renamed since the first checkpoints (old name -> current name); `load` maps them
RENAMED_PARAMS = {"inputs": "channels", "n_threads": "threads"}


# ------------------------------------------------------------------ network


def _build_net(n_in: int, hidden: Sequence[int], n_out: int) -> nn.Sequential:
    """``Linear -> tanh`` per hidden layer, then a linear output layer."""
    layers: list[nn.Module] = []
    prev = n_in
    for h in hidden:
        layers += [nn.Linear(prev, int(h)), nn.Tanh()]
        prev = int(h)
    layers.append(nn.Linear(prev, n_out))
    return nn.Sequential(*layers)


def _exponent(m: float) -> int:
    """The smallest e with ``m <= 2**e`` for ``m > 0`` (0 for ``m == 0``), exactly (no logarithm)."""
    if m <= 0.0:
        return 0
    f, e = math.frexp(m)  # m = f * 2**e, 0.5 <= f < 1
    return e - 1 if f == 0.5 else e


class _ExactLayer:
    """One affine layer on fixed-point grids (see the module docstring), float64."""

    def __init__(self, w: np.ndarray, b: np.ndarray, x_exp: int) -> None:
        k = w.shape[0]
        w_exp = _exponent(float(np.max(np.abs(w))))
        bound = k * 2.0 ** (x_exp + w_exp) + float(np.max(np.abs(b)))
        u_exp = _exponent(bound) - 52  # grid unit of the sum: bound / unit <= 2**52
        bits = x_exp + w_exp - u_exp  # bits of the input and weight integers together
        if bits < 24:
            raise ConfigError(f"exact inference: the bias ({float(np.max(np.abs(b))):.3g}) is too large for "
                              f"weights of magnitude <= 2**{w_exp} (only {bits} bits left for the products)")
        # split so that the input grid relative to an input of order 1 matches the weight grid relative to
        # the largest weight (the first layer's inputs are bounded by INPUT_CLIP but are mostly of order 1)
        x_bits = min(bits, (bits + x_exp + 1) // 2)
        self.x_exp = x_exp
        self.gx_exp = x_exp - x_bits
        gw_exp = w_exp - (bits - x_bits)
        self.w = np.ldexp(np.rint(np.ldexp(w, -gw_exp)), gw_exp)
        self.b = np.ldexp(np.rint(np.ldexp(b, -u_exp)), u_exp)
        self.x_scale = 2.0 ** -self.gx_exp  # exact powers of two
        self.x_unit = 2.0 ** self.gx_exp

    def quantize(self, x: np.ndarray) -> np.ndarray:
        """Round ``x`` (already within ``+-2**x_exp``) to this layer's input grid, elementwise."""
        return np.rint(x * self.x_scale) * self.x_unit


class _ExactMLP:
    """Float64 numpy inference of the trained MLP, exact per layer (row results do not depend on the batch)."""

    def __init__(self, net: nn.Sequential) -> None:
        lin = [m for m in net if isinstance(m, nn.Linear)]
        self.layers: list[_ExactLayer] = []
        x_exp = _exponent(INPUT_CLIP)
        for m in lin:
            w = m.weight.detach().to(torch.float64).numpy().T.copy()  # (in, out)
            b = m.bias.detach().to(torch.float64).numpy().copy()
            self.layers.append(_ExactLayer(w, b, x_exp))
            x_exp = 0  # tanh outputs lie in [-1, 1]
        self.clip = INPUT_CLIP

    def prepare_inputs(self, z: np.ndarray) -> np.ndarray:
        """Clip normalised inputs to ``+-INPUT_CLIP`` and round them to the first layer's grid (elementwise)."""
        return self.layers[0].quantize(np.clip(z, -self.clip, self.clip))

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Normalised outputs, shape (n, n_out), of prepared inputs ``x`` of shape (n, n_in)."""
        h = x
        last = len(self.layers) - 1
        tanh_rows = _kernels().tanh_on_grid_rows
        for i, layer in enumerate(self.layers):
            s = h @ layer.w + layer.b  # exact (fixed point)
            if i < last:
                nxt = self.layers[i + 1]
                h = np.empty_like(s)
                tanh_rows(s, nxt.x_scale, nxt.x_unit, h)
            else:
                h = s
        return h

    def packed(self, in_mean: np.ndarray, in_std: np.ndarray, out_mean: np.ndarray, out_std: np.ndarray,
               spec: WindowSpec) -> tuple[np.ndarray, np.ndarray]:
        """The constants of the compiled step (`observers._kernels.mlp_stage`): float64 values ``wts`` and the
        int64 layout ``lay``, whose head also places the stream's state (``lay[16]`` values)."""
        nj, nc = in_mean.shape
        chunks: list[np.ndarray] = []
        size = 0

        def put(a: Any) -> int:
            nonlocal size
            a = np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1))
            chunks.append(a)
            size += a.size
            return size - a.size

        head = [nj, nc, spec.span, spec.spacing, spec.n_points, len(self.layers),
                put(in_mean), put(in_std), put(out_mean), put(out_std), put([self.clip])]
        body: list[int] = []
        for layer in self.layers:
            body += [layer.w.shape[0], layer.w.shape[1], put(layer.w), put(layer.b),
                     put([layer.x_scale, layer.x_unit])]
        n = nj * nc
        width = max(layer.w.shape[1] for layer in self.layers)
        ring = 2 + nj  # the state: [newest slot, started, prediction (nj), ring, two activation buffers, raw row]
        buf0 = ring + spec.span * n
        buf1 = buf0 + width
        raw = buf1 + width
        head += [size, ring, buf0, buf1, raw, raw + n]
        lay = np.array(head + body, dtype=np.int64)
        assert lay.size == _kernels().MLP_HEAD + 5 * len(self.layers)
        return np.concatenate(chunks), lay


def _kernels() -> Any:
    """`observers._kernels`, imported on first use: it holds the exact network's compiled step, which
    `observers.AdaptiveResidualDetector` also runs inside its own (importing `observers` up front would slow
    ``import learned``)."""
    from observers import _kernels

    return _kernels


_DIGEST_KEYS = ("in_mean", "in_std", "out_mean", "out_std")


def checkpoint_digest(ck: dict[str, Any]) -> str:
    """SHA-256 of a checkpoint's weights and normalisation (names, dtypes, shapes and bytes).

    Stored under ``"sha256"`` by `TorqueEstimator.save` and checked by
    `TorqueEstimator.load`: ``torch.load`` does not notice damaged tensor bytes.
    """
    h = hashlib.sha256()
    items = [(f"state_dict.{k}", v) for k, v in sorted(ck["state_dict"].items())]
    items += [(k, ck[k]) for k in _DIGEST_KEYS]
    for name, v in items:
        a = v.detach().cpu().contiguous().numpy()
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------- estimator


class TorqueEstimator:
    """A causal MLP that predicts a per-joint target from the recent history of state signals.

    Parameters
    ----------
    channels : sequence of str
        Per-joint input signals, read with ``Recording.signal(name)`` (shape
        (N, nj)) in `predict` and as the `Sample` attribute of the same name
        (or ``sample.extras[name]``) in the stream. ``"level"`` is the
        stiffness level (``stiffness_level``) as a float. Ground-truth fields
        (``tau_ext``, ``q_true``, ``dq_true``) are refused.
    n_points : int
        Window points, the current sample included (8).
    spacing : int
        Distance between window points [samples] (1); ignored when ``spacing_s`` is given.
    spacing_s : float or None
        Distance between window points [s], converted at the training rate
        (rounded to an integer >= 1 samples).
    hidden : sequence of int
        Widths of the tanh hidden layers ((64, 64)).
    epochs, batch_size, lr : int, int, float
        Adam training (20 epochs, mini-batches of 512, learning rate 1e-3).
    l2 : float
        Weight of ``sum ||W||^2`` over the weight matrices in the loss (1e-5).
    max_train_samples : int
        At most this many training windows: above it, an evenly strided subset
        of the window end indices (deterministic).
    seed : int
        Seed of the initial weights and of the mini-batch shuffling.
    threads : int or None
        Torch CPU threads for training (None: `learned.training.default_threads`).
    progress : bool
        tqdm progress bar over the epochs.

    Attributes
    ----------
    net_ : torch.nn.Sequential
        The trained network (float32, eval mode; inference uses its float64 copy).
    window_ : WindowSpec
        Window geometry in samples at the training rate.
    n_joints_, fs_ : int, float
    in_mean_, in_std_ : ndarray, shape (nj, n_channels)
        Input normalisation.
    out_mean_, out_std_ : ndarray, shape (nj,)
        Target normalisation.
    history_ : dict
        ``{"train": [...], "val": [...]}``: per epoch, the mean training loss
        (MSE of the normalised targets, without the L2 term, over the epoch's
        mini-batches) and the validation MSE after the epoch.
    best_epoch_ : int
        Index into ``history_`` of the kept weights.
    val_target_rms_ : ndarray, shape (nj,)
        RMS of the validation targets about the training mean (the error of a constant prediction); kept in
        its checkpoint (None when loaded from a file written before it was).
    val_rmse_ : ndarray, shape (nj,)
        Validation RMSE per joint in target units, of the kept weights (numpy inference).
    n_train_windows_, n_val_windows_ : int
    """

    FORMAT = ESTIMATOR_FORMAT
    FORMAT_VERSION = ESTIMATOR_VERSION

    def __init__(self, channels: Sequence[str] = ("q", "dq", "dq_ref", "ddq_ref"), n_points: int = 8,
                 spacing: int = 1, spacing_s: float | None = None, hidden: Sequence[int] = (64, 64),
                 epochs: int = 20, batch_size: int = 512, lr: float = 1e-3, l2: float = 1e-5,
                 max_train_samples: int = 200_000, seed: int = 0, threads: int | None = None,
                 progress: bool = False) -> None:
        self.channels = tuple(channels) if not isinstance(channels, str) else (channels,)
        self.n_points = n_points
        self.spacing = spacing
        self.spacing_s = spacing_s
        self.hidden = tuple(hidden)
        self.epochs = epochs
        self.batch_size = batch_size
        self.lr = lr
        self.l2 = l2
        self.max_train_samples = max_train_samples
        self.seed = seed
        self.threads = threads
        self.progress = progress
        self.net_ = None

    # ------------------------------------------------------------ settings
    def get_params(self) -> dict[str, Any]:
        """The constructor's parameters (plain python values)."""
        out = {k: getattr(self, k) for k in _PARAMS}
        out["channels"] = list(self.channels)
        out["hidden"] = [int(h) for h in self.hidden]
        return out

    def _json_state(self, path: Any = None) -> dict[str, Any]:
        """The settings, as a nested object of a detector file (the fitted estimator is its checkpoint)."""
        return {"params": self.get_params()}

    @classmethod
    def _from_json_state(cls, state: dict[str, Any], path: Any = None) -> "TorqueEstimator":
        """An unfitted estimator with the settings of `_json_state`."""
        try:
            return cls(**renamed_settings(state["params"], RENAMED_PARAMS, path))
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"{path}: invalid TorqueEstimator settings: {exc}") from exc

    def _check_params(self) -> None:
        if not self.channels or not all(isinstance(c, str) for c in self.channels):
            raise ConfigError(f"channels: expected a non-empty sequence of signal names, got {self.channels!r}")
        if len(set(self.channels)) != len(self.channels):
            raise ConfigError(f"channels: expected distinct names, got {list(self.channels)}")
        truth = [c for c in self.channels if c in TRUTH_JOINT_FIELDS]
        if truth:
            raise ConfigError(f"channels: {truth} are ground truth, which a robot does not measure; expected "
                              f"measured signals such as {list(MEASURED_JOINT_FIELDS)}, an extra, or 'level'")
        for name in ("n_points", "epochs", "batch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ConfigError(f"{name}: expected a positive integer, got {v!r}")
        v = self.max_train_samples
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
            raise ConfigError(f"max_train_samples: expected an integer >= 2, got {v!r}")
        if self.spacing_s is None:
            v = self.spacing
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ConfigError(f"spacing: expected a positive integer number of samples, got {v!r}")
        elif not (isinstance(self.spacing_s, (int, float)) and math.isfinite(self.spacing_s) and self.spacing_s > 0):
            raise ConfigError(f"spacing_s: expected a positive duration [s] or None, got {self.spacing_s!r}")
        if not all(isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1 for h in self.hidden):
            raise ConfigError(f"hidden: expected a sequence of positive layer widths, got {self.hidden!r}")
        if not (isinstance(self.lr, (int, float)) and self.lr > 0):
            raise ConfigError(f"lr: expected a positive learning rate, got {self.lr!r}")
        if not (isinstance(self.l2, (int, float)) and self.l2 >= 0):
            raise ConfigError(f"l2: expected a penalty weight >= 0, got {self.l2!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ConfigError(f"seed: expected an integer, got {self.seed!r}")

    # ------------------------------------------------------------ features
    def _raw(self, rec: Recording) -> np.ndarray:
        """The recording's inputs, shape (N, nj, n_channels), float64, finite."""
        name = rec.meta.get("name", "?")
        cols = []
        for c in self.channels:
            if c == LEVEL:
                if rec.stiffness_level is None:
                    raise SignalError(f"recording {name!r} has no signal 'level' (stiffness_level), "
                                      f"which this TorqueEstimator needs")
                v = rec.stiffness_level
            else:
                v = rec.signal(c)
            a = np.asarray(v, dtype=np.float64)
            if a.shape != (rec.n_samples, rec.n_joints):
                raise DimensionError(f"recording {name!r}: input {c!r}: expected shape "
                                     f"({rec.n_samples}, {rec.n_joints}), got {a.shape}")
            cols.append(a)
        raw = np.stack(cols, axis=2)
        bad = ~np.isfinite(raw)
        if bad.any():
            k, j, c = np.argwhere(bad)[0]
            raise NonFiniteError(f"recording {name!r}: expected finite inputs, got {raw[k, j, c]} in "
                                 f"{self.channels[c]!r} at sample {k}, joint {j}")
        return raw

    def _features(self, raw: np.ndarray) -> np.ndarray:
        """Normalised, clipped and grid-rounded inputs, same shape as ``raw`` (elementwise: rows or batches)."""
        return self._infer.prepare_inputs((raw - self.in_mean_) / self.in_std_)

    # ----------------------------------------------------------------- fit
    def fit(self, recordings: Recording | Sequence[Recording],
            targets: np.ndarray | Sequence[np.ndarray]) -> "TorqueEstimator":
        """Train on collision-free recordings and their per-joint targets; returns self.

        Parameters
        ----------
        recordings : Recording or sequence of Recording
            Collision-free training recordings, all at the same rate and joint count.
        targets : ndarray or sequence of ndarray
            One float array of shape (N_i, nj) per recording (the signal to
            predict: e.g. ``tau_J``, or a model's residual).

        Raises
        ------
        TrainingDataError
            No recordings, a different number of targets, different sampling
            rates or joint counts, a recording with a labelled collision
            (``label == 1`` anywhere), or fewer than 2 complete windows in all.
        DimensionError, NonFiniteError
            A target of the wrong shape, or holding NaN or inf; an input of the wrong shape.
        SignalError
            A recording lacks an input.
        """
        self._check_params()
        if isinstance(recordings, Recording) and isinstance(targets, np.ndarray):
            targets = [targets]
        recs = as_recording_list(recordings)
        if isinstance(targets, np.ndarray) or not isinstance(targets, Sequence):
            raise TrainingDataError(f"targets: expected a list of arrays, one per recording, "
                                    f"got {type(targets).__name__}")
        if len(targets) != len(recs):
            raise TrainingDataError(f"targets: expected one array per recording ({len(recs)}), got {len(targets)}")
        fs, nj = recs[0].fs, recs[0].n_joints
        for r in recs:
            if r.fs != fs:
                raise TrainingDataError(f"recording {r.meta.get('name', '?')!r}: expected fs={fs} Hz like the "
                                        f"first, got {r.fs}")
            if r.n_joints != nj:
                raise TrainingDataError(f"recording {r.meta.get('name', '?')!r}: expected {nj} joints like the "
                                        f"first, got {r.n_joints}")
            if r.label is not None and r.label.any():
                raise TrainingDataError(
                    f"recording {r.meta.get('name', '?')!r}: expected collision-free training data, got "
                    f"{r.n_events} labelled collision event(s); train on vsadyn.collision_free_segments(rec)"
                )
        ys = [check_joint_array(f"targets[{i}]", y, r.n_samples, nj) for i, (r, y) in enumerate(zip(recs, targets))]
        spacing = max(1, int(round(self.spacing_s * fs))) if self.spacing_s is not None else int(self.spacing)
        spec = WindowSpec(int(self.n_points), spacing)
        raws = [self._raw(r) for r in recs]

        # window end indices (complete windows only) into the concatenation of the recordings
        starts = np.cumsum([0] + [a.shape[0] for a in raws])
        ends = np.concatenate([np.arange(s + spec.span - 1, s + a.shape[0], dtype=np.int64)
                               for s, a in zip(starts[:-1], raws)])
        if ends.size < 2:
            raise TrainingDataError(f"expected at least 2 complete windows of {spec.span} samples "
                                    f"({spec.n_points} points at spacing {spec.spacing}) in the training "
                                    f"recordings, got {ends.size}")
        m = int(self.max_train_samples)
        if ends.size > m:
            ends = ends[(np.arange(m, dtype=np.int64) * ends.size) // m]

        allraw = np.concatenate(raws)
        ally = np.concatenate(ys)
        in_mean, in_sd = allraw.mean(axis=0), allraw.std(axis=0)
        in_std = np.where(in_sd > 0, in_sd, 1.0)
        out_mean, out_sd = ally.mean(axis=0), ally.std(axis=0)
        out_std = np.where(out_sd > 0, out_sd, 1.0)
        z = np.clip((allraw - in_mean) / in_std, -INPUT_CLIP, INPUT_CLIP).reshape(allraw.shape[0], -1)
        X = windows_at(z, spec, ends, layout="time", dtype=np.float32)
        Y = ((ally[ends] - out_mean) / out_std).astype(np.float32)
        n_val = max(1, int(round(VAL_FRACTION * ends.size)))
        n_val = min(n_val, ends.size - 1)

        net = seeded_model(lambda: _build_net(X.shape[1], self.hidden, nj), int(self.seed))
        hist, best = self._train(net, X[:-n_val], Y[:-n_val], X[-n_val:], Y[-n_val:])
        # the learned attributes are set together, once training has succeeded
        self.in_mean_, self.in_std_, self.out_mean_, self.out_std_ = in_mean, in_std, out_mean, out_std
        self.history_, self.best_epoch_ = hist, best
        self.window_, self.n_joints_, self.fs_ = spec, int(nj), float(fs)
        self.n_train_windows_, self.n_val_windows_ = int(ends.size - n_val), int(n_val)
        self._set_net(net)
        vend = ends[-n_val:]
        xv = self._infer.prepare_inputs(windows_at(z, spec, vend, layout="time"))
        pred = self._infer.forward(xv) * self.out_std_ + self.out_mean_
        self.val_rmse_ = np.sqrt(np.mean((pred - ally[vend]) ** 2, axis=0))
        # the error of predicting the training mean on the same windows: what the network has to beat
        self.val_target_rms_ = np.sqrt(np.mean((ally[vend] - self.out_mean_) ** 2, axis=0))
        return self

    def _train(self, net: nn.Sequential, X: np.ndarray, Y: np.ndarray, Xv: np.ndarray,
               Yv: np.ndarray) -> tuple[dict[str, list[float]], int]:
        """Adam on MSE + L2, keeping the best validation epoch; returns the history and that epoch."""
        from tqdm.auto import tqdm

        Xt, Yt = torch.from_numpy(np.ascontiguousarray(X)), torch.from_numpy(np.ascontiguousarray(Y))
        Xvt, Yvt = torch.from_numpy(Xv), torch.from_numpy(Yv)
        n, bs = Xt.shape[0], int(self.batch_size)
        gen = torch.Generator().manual_seed(int(self.seed))
        weights = [p for name, p in net.named_parameters() if name.endswith("weight")]
        opt = torch.optim.Adam(net.parameters(), lr=float(self.lr))
        hist: dict[str, list[float]] = {"train": [], "val": []}
        best, best_val, best_state = 0, math.inf, None
        starts = range(0, n, bs)
        sizes = [min(bs, n - a) for a in starts]
        with torch_threads(self.threads), _deterministic(), flushed_denormals():
            mses = torch.empty(len(sizes))
            bar = tqdm(range(int(self.epochs)), desc="TorqueEstimator", disable=not self.progress, leave=False)
            for epoch in bar:
                net.train()
                perm = torch.randperm(n, generator=gen)
                Xe, Ye = Xt.index_select(0, perm), Yt.index_select(0, perm)  # this epoch's order, contiguous
                for b, a in enumerate(starts):
                    mse = F.mse_loss(net(Xe[a:a + bs]), Ye[a:a + bs])
                    loss = mse + self.l2 * sum((w * w).sum() for w in weights) if self.l2 else mse
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    mses[b] = mse.detach()
                total = 0.0
                for v, size in zip(mses.tolist(), sizes):
                    total += v * size
                net.eval()
                with torch.inference_mode():
                    val = float(F.mse_loss(net(Xvt), Yvt))
                hist["train"].append(total / n)
                hist["val"].append(val)
                if val < best_val or best_state is None:
                    best, best_val = epoch, val
                    best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
                bar.set_postfix(train=f"{total / n:.4f}", val=f"{val:.4f}")
        net.load_state_dict(best_state)
        return hist, best

    def _set_net(self, net: nn.Sequential) -> None:
        self.net_ = net.eval()
        self._infer = _ExactMLP(self.net_)

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    @property
    def n_parameters_(self) -> int:
        check_is_fitted(self, "net_")
        return int(sum(p.numel() for p in self.net_.parameters()))

    # ------------------------------------------------------------- predict
    def _check_recording(self, rec: Recording) -> None:
        if not isinstance(rec, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
        name = rec.meta.get("name", "?")
        if rec.n_joints != self.n_joints_:
            raise DimensionError(f"recording {name!r}: expected {self.n_joints_} joints as in training, "
                                 f"got {rec.n_joints}")
        if rec.fs != self.fs_:
            raise TimeAxisError(f"recording {name!r}: expected fs={self.fs_} Hz as in training, got {rec.fs}")

    def predict(self, recording: Recording) -> np.ndarray:
        """Predicted target per sample, shape (N, nj), float64 (causal; edge padding at the start).

        Every row is taken as received (see the module docstring on dropped
        samples). Raises `NotFittedError` before `fit`, `DimensionError` for
        another joint count, `TimeAxisError` for another sampling rate and
        `SignalError` for a missing input.
        """
        check_is_fitted(self, "net_")
        self._check_recording(recording)
        feats = self._features(self._raw(recording))
        n = feats.shape[0]
        out = np.empty((n, self.n_joints_), dtype=np.float64)
        for a in range(0, n, _PREDICT_CHUNK):
            b = min(n, a + _PREDICT_CHUNK)
            out[a:b] = self._infer.forward(windows_at(feats, self.window_, np.arange(a, b), layout="time"))
        return out * self.out_std_ + self.out_mean_

    def predict_stream(self, recording: Recording) -> np.ndarray:
        """Predictions of `stream` over a whole recording, shape (N, nj) (slow; for checks).

        Rows before the first good sample are NaN.
        """
        s = self.stream()
        out = np.full((recording.n_samples, self.n_joints_), np.nan)
        for k, x in enumerate(recording.samples()):
            y = s.step(x)
            if y is not None:
                out[k] = y
        return out

    def stream(self) -> "EstimatorStream":
        """A fresh streaming form of this fitted estimator."""
        check_is_fitted(self, "net_")
        return EstimatorStream(self)

    # --------------------------------------------------------- checkpoints
    def _checkpoint(self) -> dict[str, Any]:
        check_is_fitted(self, "net_")
        ck = {
            "format": ESTIMATOR_FORMAT,
            "version": ESTIMATOR_VERSION,
            "params": self.get_params(),
            "n_joints": int(self.n_joints_),
            "fs": float(self.fs_),
            "window": {"n_points": int(self.window_.n_points), "spacing": int(self.window_.spacing)},
            "in_mean": torch.from_numpy(np.array(self.in_mean_, dtype=np.float64)),
            "in_std": torch.from_numpy(np.array(self.in_std_, dtype=np.float64)),
            "out_mean": torch.from_numpy(np.array(self.out_mean_, dtype=np.float64)),
            "out_std": torch.from_numpy(np.array(self.out_std_, dtype=np.float64)),
            "history": {k: [float(v) for v in vs] for k, vs in self.history_.items()},
            "best_epoch": int(self.best_epoch_),
            "val_rmse": torch.from_numpy(np.array(self.val_rmse_, dtype=np.float64)),
            "val_target_rms": torch.from_numpy(np.array(self.val_target_rms_, dtype=np.float64)),
            "n_train_windows": int(self.n_train_windows_),
            "n_val_windows": int(self.n_val_windows_),
            "state_dict": {k: v.detach().clone() for k, v in self.net_.state_dict().items()},
        }
        ck["sha256"] = checkpoint_digest(ck)
        return ck

    def save(self, path: str | Path) -> Path:
        """Write a checkpoint atomically (format ``learned.estimator``, version 1); returns the path."""
        buf = io.BytesIO()
        torch.save(self._checkpoint(), buf)
        return atomic_write(path, lambda fh: fh.write(buf.getvalue()))

    @classmethod
    def load(cls, path: str | Path) -> "TorqueEstimator":
        """An estimator rebuilt from a checkpoint written by `save`; it predicts identically.

        Raises `CheckpointError` for a missing, truncated or corrupted file,
        another format or version, missing entries, or weights or
        normalisation whose shapes do not match the stored architecture.
        """
        path = Path(path)
        ck = read_envelope(path, ESTIMATOR_FORMAT, ESTIMATOR_VERSION)
        need = ("params", "n_joints", "fs", "window", "in_mean", "in_std", "out_mean", "out_std", "state_dict",
                "sha256")
        missing = [k for k in need if k not in ck]
        if missing:
            raise CheckpointError(f"{path}: checkpoint lacks {missing}")
        try:
            digest = checkpoint_digest(ck)
        except (AttributeError, TypeError) as exc:
            raise CheckpointError(f"{path}: expected tensors for the weights and the normalisation: {exc}") from exc
        if digest != ck["sha256"]:
            raise CheckpointError(f"{path}: the weights' checksum does not match (corrupted file)")
        params = renamed_settings(ck["params"], RENAMED_PARAMS, path)
        try:
            est = cls(**params)
            est._check_params()
            nj, fs = int(ck["n_joints"]), float(ck["fs"])
            spec = WindowSpec(int(ck["window"]["n_points"]), int(ck["window"]["spacing"]))
        except (TypeError, KeyError, ValueError) as exc:
            raise CheckpointError(f"{path}: invalid settings in checkpoint: {exc}") from exc
        nc = est.n_channels
        n_in = nj * nc * spec.n_points
        net = _build_net(n_in, est.hidden, nj)
        try:
            net.load_state_dict(ck["state_dict"])
        except (RuntimeError, TypeError, AttributeError) as exc:
            first = str(exc).strip().split("\n")[0][:200]
            raise CheckpointError(
                f"{path}: weights do not match the stored architecture ({n_in} inputs = {nj} joints x {nc} "
                f"channels x {spec.n_points} points, hidden {list(est.hidden)}, {nj} outputs): {first}"
            ) from exc
        if not all(torch.isfinite(v).all() for v in net.state_dict().values()):
            raise CheckpointError(f"{path}: expected finite weights")
        norm = {}
        for key, shape in (("in_mean", (nj, nc)), ("in_std", (nj, nc)), ("out_mean", (nj,)), ("out_std", (nj,))):
            v = ck[key]
            if not isinstance(v, torch.Tensor) or tuple(v.shape) != shape:
                got = tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
                raise CheckpointError(f"{path}: {key}: expected shape {shape}, got {got}")
            a = v.numpy().astype(np.float64)
            if not np.all(np.isfinite(a)) or (key.endswith("std") and not np.all(a > 0)):
                raise CheckpointError(f"{path}: {key}: expected finite values (positive for a std)")
            norm[key] = a
        est.in_mean_, est.in_std_ = norm["in_mean"], norm["in_std"]
        est.out_mean_, est.out_std_ = norm["out_mean"], norm["out_std"]
        est.window_, est.n_joints_, est.fs_ = spec, nj, fs
        hist = ck.get("history") or {"train": [], "val": []}
        est.history_ = {k: [float(x) for x in v] for k, v in hist.items()}
        est.best_epoch_ = int(ck.get("best_epoch", 0))
        vr = ck.get("val_rmse")
        est.val_rmse_ = vr.numpy().astype(np.float64) if isinstance(vr, torch.Tensor) else np.full(nj, np.nan)
        vt = ck.get("val_target_rms")  # absent in files written before it was kept: None (unknown)
        est.val_target_rms_ = vt.numpy().astype(np.float64) if isinstance(vt, torch.Tensor) else None
        est.n_train_windows_ = int(ck.get("n_train_windows", 0))
        est.n_val_windows_ = int(ck.get("n_val_windows", 0))
        try:
            est._set_net(net)
        except ConfigError as exc:
            raise CheckpointError(f"{path}: {exc}") from exc
        return est


# ------------------------------------------------------------------- stream


class EstimatorStream:
    """Streaming form of a fitted `TorqueEstimator`: one `Sample` in, one prediction out.

    Keeps the last ``span`` prepared input rows in a ring buffer and evaluates
    the window ending at the new sample in one compiled call
    (`observers._kernels.estimator_step`: the channels' checks, normalisation,
    the ring, the exact fixed-point layers, tanh and the de-normalisation, on
    preallocated float64 state), with the same elementwise operations as
    `TorqueEstimator.predict` and exact affine layers: on a recording without
    dropped samples, ``step`` returns ``predict``'s rows bit for bit. The first
    good sample fills the whole buffer (edge padding, as in ``predict``).

    A sample with ``valid == False``, a missing input, an input of the wrong
    shape or a non-finite value does not enter the buffer: ``fault`` becomes
    True and ``step`` returns the previous prediction (None before the first
    good sample). The next good sample clears ``fault``.

    Parameters
    ----------
    est : TorqueEstimator
        A fitted estimator.

    Attributes
    ----------
    fault : bool
        True after a bad sample, until the next good one.
    prediction : tuple of float or None
        The last prediction returned (nj floats), None before the first good sample.

    The stream holds its own copy of the estimator's constants: refitting the
    estimator does not change a stream made before.
    """

    def __init__(self, est: TorqueEstimator) -> None:
        self._step_kernel = _kernels().estimator_step
        self._channels = est.channels
        self._nj, self._nc = est.n_joints_, est.n_channels
        self._wts, self._lay = est._infer.packed(est.in_mean_, est.in_std_, est.out_mean_, est.out_std_, est.window_)
        self._buf = np.concatenate([self._wts, np.zeros(int(self._lay[16]))])  # [constants, state]
        self._st = self._buf[self._wts.size:]
        self._pred = self._st[2:2 + self._nj]
        self._get = _channel_getter(self.readers())
        self.reset()

    def readers(self) -> tuple[tuple[str, str], ...]:
        """How each channel is read from a `Sample`: ``("field", name)``, ``("level", "")`` (the stiffness level
        as a float) or ``("extra", name)``."""
        return tuple(("level", "") if c == LEVEL else ("field", c) if c in MEASURED_JOINT_FIELDS else ("extra", c)
                     for c in self._channels)

    def compiled_network(self) -> tuple[np.ndarray, np.ndarray, tuple[tuple[str, str], ...]]:
        """``(wts, lay, readers)``: the constants of `observers._kernels.mlp_stage` and the channels' readers, for a
        host that runs this network inside its own compiled step (`observers.AdaptiveStream`) with its own state
        (``lay[16]`` zeros to start; this stream's state is not shared)."""
        return self._wts.copy(), self._lay.copy(), self.readers()

    def reset(self) -> None:
        """Forget the past: the next good sample starts a new padded window."""
        self._st[:2] = 0.0
        self.fault = False
        self.prediction: tuple[float, ...] | None = None

    def step(self, sample: Sample) -> tuple[float, ...] | None:
        """Advance by one sample; the prediction for it (nj floats), see the class docstring for faults."""
        if sample.valid:
            cols = self._get(sample)
            for v in cols:
                if type(v) is not _NDARRAY or v.dtype is not _FLOAT64 or v.ndim != 1:
                    cols = _as_float_rows(cols)  # None: one is missing or not an array of numbers
                    break
            if cols is not None and self._step_kernel(self._buf, self._lay, *cols):
                self.fault = False
                self.prediction = p = tuple(self._pred.tolist())
                return p
        self.fault = True
        return self.prediction


_NDARRAY = np.ndarray
_FLOAT64 = np.dtype(np.float64)


def _channel_getter(readers: Sequence[tuple[str, str]]) -> Any:
    """``sample -> tuple`` of the raw values of the channels ``readers`` (`EstimatorStream.readers`): one C-level
    call (``operator.attrgetter``) when every channel is a `Sample` field."""
    if all(kind == "field" for kind, _ in readers):
        get = operator.attrgetter(*(name for _, name in readers))
        return get if len(readers) > 1 else (lambda s: (get(s),))
    gets = tuple(_getter(kind, name) for kind, name in readers)
    return lambda s: tuple(g(s) for g in gets)


def _as_float_rows(values: Sequence[Any]) -> tuple[np.ndarray, ...] | None:
    """``values`` as one-dimensional float64 arrays (the compiled step checks their length and values), or None
    where one is missing or is not one-dimensional numbers."""
    out = []
    for v in values:
        if v is None:
            return None
        try:
            v = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if v.ndim != 1:
            return None
        out.append(v)
    return tuple(out)


def _getter(kind: str, name: str) -> Any:
    """``sample -> value`` of a channel read as ``kind`` (see `EstimatorStream.readers`)."""
    if kind == "level":
        return lambda s: s.stiffness_level
    if kind == "field":
        return lambda s: getattr(s, name)
    return lambda s: s.extras.get(name)
