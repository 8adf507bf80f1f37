"""Causal input windows and min-max normalisation for the learned detectors.

A window at sample k holds, per joint and channel, the ``n_points`` samples
``k - (n_points - 1) * spacing, ..., k - spacing, k`` (oldest first). MAD-CNN
uses 11 points at a spacing of 10 samples (0.01 s at 1 kHz): a span of 101
samples including k, so the first complete window is at k = 100.

Start of a recording (k < span - 1): the missing past is filled with the
recording's first sample (edge padding). This is causal (it uses sample 0
only), so every sample gets a decision; `predict` and the streaming form use
the same rule. Training uses complete windows only. A recording shorter than
one span is refused: it cannot hold a single complete window.

Normalisation: min-max per (joint, channel) to [0, 1], fitted on the training
recordings only. Values outside the training range are **not clipped** by
default (``clip=False``): a collision at a softer stiffness level may produce
torques beyond the training range, and clipping would erase exactly that
information; ``clip=True`` clips to [0, 1]. A channel that is constant in the
training data gets a unit range (no division by zero).

``paper_faithful=True`` reproduces the authors' preprocessing: the velocity
channel is a **centred** Savitzky-Golay derivative of ``q`` (21 samples, order
3) over the whole file, and each file is min-max normalised over itself (test
files included). Both look into the future: results so obtained are non-causal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from vsadyn.errors import ConfigError, DimensionError, NonFiniteError, TimeAxisError, TrainingDataError
from vsadyn.recording import Recording

__all__ = [
    "WindowSpec",
    "MinMaxScaler",
    "make_windows",
    "windows_at",
    "savgol_velocity",
    "raw_features",
    "SAVGOL_LENGTH",
    "SAVGOL_ORDER",
]

SAVGOL_LENGTH = 21  # samples, the authors' velocity filter
SAVGOL_ORDER = 3


@dataclass(frozen=True)
class WindowSpec:
    """Geometry of a causal window.

    Parameters
    ----------
    n_points : int
        Number of window points (11 for MAD-CNN).
    spacing : int
        Distance between points [samples] (10 at 1 kHz).
    """

    n_points: int = 11
    spacing: int = 10

    def __post_init__(self) -> None:
        if int(self.n_points) != self.n_points or self.n_points < 1:
            raise ConfigError(f"n_points: expected a positive integer, got {self.n_points!r}")
        if int(self.spacing) != self.spacing or self.spacing < 1:
            raise ConfigError(f"spacing: expected a positive integer number of samples, got {self.spacing!r}")

    @classmethod
    def from_seconds(cls, spacing_s: float, fs: float, n_points: int = 11) -> "WindowSpec":
        """A spec whose spacing is ``spacing_s`` [s] at the sampling rate ``fs`` [Hz].

        Raises `TimeAxisError` unless ``spacing_s * fs`` is a whole number of samples.
        """
        s = spacing_s * fs
        if not np.isfinite(s) or s < 1 or abs(s - round(s)) > 1e-6 * max(1.0, s):
            raise TimeAxisError(
                f"spacing_s: expected a whole number (>= 1) of samples at fs={fs} Hz, got {spacing_s} s = {s} samples"
            )
        return cls(n_points=int(n_points), spacing=int(round(s)))

    @property
    def span(self) -> int:
        """Samples covered by one window, the current one included."""
        return (self.n_points - 1) * self.spacing + 1

    @property
    def offsets(self) -> np.ndarray:
        """Sample offsets of the points relative to k, oldest first, shape (n_points,)."""
        return np.arange(-(self.n_points - 1), 1) * self.spacing


def make_windows(features: np.ndarray, spec: WindowSpec, start: int = 0, stop: int | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """Causal windows of normalised features.

    Parameters
    ----------
    features : ndarray, shape (N, n_joints, n_channels)
        Per-sample features (already normalised).
    spec : WindowSpec
    start, stop : int
        Return the windows of samples ``start:stop`` only (for chunked scoring).
    out : ndarray, optional
        Where to write the windows (float32, the shape below), e.g. a slice of a
        larger training array; returned.

    Returns
    -------
    ndarray, shape (stop - start, n_joints * n_channels, n_points), float32
        Joint-major channels; ``[..., -1]`` is the sample itself. Samples
        before 0 are the first sample repeated (edge padding, causal).
    """
    f = np.asarray(features)
    if f.ndim != 3:
        raise DimensionError(f"features: expected shape (N, n_joints, n_channels), got {f.shape}")
    n = f.shape[0]
    stop = n if stop is None else stop
    if not 0 <= start <= stop <= n:
        raise DimensionError(f"start/stop: expected 0 <= start <= stop <= {n}, got {start}, {stop}")
    flat = f.reshape(n, -1).astype(np.float32, copy=False)
    pad = spec.span - 1
    lo = start - pad  # first row needed
    if lo < 0:
        head = np.repeat(flat[:1], -lo, axis=0)
        src = np.concatenate([head, flat[:stop]], axis=0)
    else:
        src = flat[lo:stop]
    view = np.lib.stride_tricks.sliding_window_view(src, spec.span, axis=0)  # (stop-start, C, span)
    if out is None:
        return np.ascontiguousarray(view[:, :, ::spec.spacing])
    shape = (stop - start, flat.shape[1], spec.n_points)
    if out.shape != shape or out.dtype != np.float32:
        raise DimensionError(f"out: expected a float32 array of shape {shape}, got {out.dtype} {out.shape}")
    out[...] = view[:, :, ::spec.spacing]
    return out


def windows_at(features: np.ndarray, spec: WindowSpec, ends: np.ndarray, layout: str = "channels",
               dtype: Any = None) -> np.ndarray:
    """The causal windows that end at the samples ``ends`` (edge padding before sample 0, as `make_windows`).

    Parameters
    ----------
    features : ndarray, shape (N, ...)
        Per-sample features; each sample's values are flattened (joint-major for (N, n_joints, n_channels)).
    spec : WindowSpec
    ends : ndarray of int, shape (m,)
        The samples the windows end at (each window's newest point).
    layout : {"channels", "time"}
        ``"channels"``: shape (m, n_values, n_points), as `make_windows` and the networks' input;
        ``"time"``: shape (m, n_points * n_values), oldest point first, each point's values together (the
        free-motion estimator's input).
    dtype : dtype, optional
        Of the result (default: the features').

    Returns
    -------
    ndarray
        The windows, gathered by index: the same values as `make_windows`, in either layout.
    """
    f = np.asarray(features)
    if f.ndim < 2:
        raise DimensionError(f"features: expected shape (N, ...) with values per sample, got {f.shape}")
    if layout not in ("channels", "time"):
        raise ConfigError(f"layout: expected 'channels' or 'time', got {layout!r}")
    flat = f.reshape(f.shape[0], -1)
    if dtype is not None:
        flat = flat.astype(dtype, copy=False)
    e = np.asarray(ends, dtype=np.int64)
    idx = np.maximum(e[:, None] + spec.offsets[None, :], 0)
    w = flat[idx]  # (m, n_points, n_values)
    if layout == "time":
        return w.reshape(e.size, -1)
    return np.ascontiguousarray(w.transpose(0, 2, 1))


def savgol_velocity(q: np.ndarray, fs: float, length: int = SAVGOL_LENGTH, order: int = SAVGOL_ORDER) -> np.ndarray:
    """Centred (non-causal) Savitzky-Golay derivative of ``q`` [rad/s], as in the authors' code.

    ``q`` : ndarray, shape (N, n_joints) [rad]; ``fs`` [Hz]. Uses
    ``scipy.signal.savgol_filter(q, length, order, deriv=1, delta=1/fs, axis=0)``
    (polynomial fit at the file's edges). Needs N >= ``length``.
    """
    from scipy.signal import savgol_filter

    q = np.asarray(q, dtype=np.float64)
    if q.shape[0] < length:
        raise DimensionError(f"q: the Savitzky-Golay filter needs at least {length} samples, got {q.shape[0]}")
    return savgol_filter(q, length, order, deriv=1, delta=1.0 / fs, axis=0)


def raw_features(recording: Recording, channels: Sequence[str], paper_faithful: bool = False) -> np.ndarray:
    """The recording's channels stacked per joint, shape (N, n_joints, n_channels), float64.

    With ``paper_faithful`` the channel ``"dq"`` is `savgol_velocity` of ``q``
    (non-causal); every other channel is read as ``recording.signal(name)``.
    """
    cols = []
    for name in channels:
        if paper_faithful and name == "dq":
            cols.append(savgol_velocity(recording.q, recording.fs))
        else:
            cols.append(np.asarray(recording.signal(name), dtype=np.float64))
    return np.stack(cols, axis=2)


class MinMaxScaler:
    """Min-max scaling per (joint, channel) to [0, 1].

    Parameters
    ----------
    clip : bool
        Clip the transformed values to [0, 1] (values outside the training range otherwise pass).

    Attributes
    ----------
    lo_, hi_ : ndarray, shape (n_joints, n_channels)
        The training data's minimum and maximum (after `fit`).
    """

    def __init__(self, clip: bool = False) -> None:
        self.clip = clip
        self.lo_: np.ndarray | None = None
        self.hi_: np.ndarray | None = None

    def fit(self, arrays: Sequence[np.ndarray]) -> "MinMaxScaler":
        """Fit on a list of feature arrays of shape (N_i, n_joints, n_channels)."""
        if not arrays:
            raise TrainingDataError("expected at least one feature array to fit the normalisation, got none")
        lo = np.min([a.min(axis=0) for a in arrays], axis=0)
        hi = np.max([a.max(axis=0) for a in arrays], axis=0)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise NonFiniteError("normalisation: expected finite training features")
        self.lo_, self.hi_ = lo, hi
        return self

    @property
    def scale_(self) -> np.ndarray:
        rng = self.hi_ - self.lo_
        return np.where(rng > 0, rng, 1.0)

    def transform(self, a: np.ndarray) -> np.ndarray:
        """Scaled copy of ``a`` (..., n_joints, n_channels), float64."""
        out = (a - self.lo_) / self.scale_
        if self.clip:
            np.clip(out, 0.0, 1.0, out=out)
        return out

    @staticmethod
    def whole_file(a: np.ndarray) -> np.ndarray:
        """The authors' per-file min-max (uses the whole file, non-causal)."""
        lo, hi = a.min(axis=0), a.max(axis=0)
        rng = np.where(hi - lo > 0, hi - lo, 1.0)
        return (a - lo) / rng
