"""Export of fitted learned detectors: torch.export programs, ONNX, and sample-by-sample streams.

``export_program(detector, path)`` (a ``.pt2`` file of `torch.export`) and
``export_onnx(detector, path)`` write the fitted network of a
`LearnedDetector` (every architecture of `learned.models`, the
`HybridDetector`'s network included) or of a `TorqueEstimator` as a graph
that a controller runs without this library.
TorchScript export is removed (PyTorch deprecates TorchScript: ``torch.jit.trace``,
``save`` and ``load`` warn so): `export_torchscript` raises
`ExportRemovedError`, naming `export_program` and `export_onnx`; a ``.ts``
(or ``.pt``) TorchScript file written by an earlier version still loads, with
a ``DeprecationWarning``, through `load_torchscript`.

Input of every exported graph
-----------------------------
``windows``: float64, shape ``(batch, n_joints * n_channels, n_points)``,
the **raw** window as the detector builds it, before any normalisation
(`raw_windows` builds it from a recording):

- channel axis joint-major: channel ``j * n_channels + c`` is the signal
  ``input_channels[c]`` of joint ``j`` (a detector's ``input_channels``, an
  estimator's ``channels``), in the recording's units (N m, rad/s, ...). For a
  `HybridDetector` the last channel of each joint is its observer's residual
  [N m], which the controller computes outside the graph (`OnnxStream` and
  `ProgramStream` run the detector's own residual stream);
- time axis: the window points ``k - (n_points - 1) * spacing, ..., k -
  spacing, k``, oldest first (``[..., -1]`` is the current sample ``k``);
  before the first complete window the missing past is the first sample
  (edge padding), as in the detector.

The detector's fitted normalisation is **inside** the graph: a controller
feeds raw values.

What the graph computes
-----------------------
- A `LearnedDetector`: ``(windows - lo) / scale`` per channel in float64 (the
  fitted min-max normalisation, clipped to [0, 1] when the detector has
  ``clip=True``), cast to float32, the network in eval mode, and the softmax.
  Output ``probability``: float32, shape ``(batch,)``, the collision
  probability (``softmax(logits)[:, 1]``); the raw decision is ``probability
  > detector.threshold``. It equals ``detector.score_windows`` of the
  normalised windows to float32 rounding (tested to 1e-5).
- A `TorqueEstimator`: its normalisation, the clipping to ``+-INPUT_CLIP``
  and the exact fixed-point MLP of `learned.estimator` in float64, then the
  de-normalisation. Output ``prediction``: float64, shape ``(batch,
  n_joints)``, the predicted target in its units, equal to the estimator's
  ``predict`` rows (to a last-bit difference of ``tanh``).

Files
-----
Every file holds, beside the graph, a JSON object with the exporter's format
(``learned.export``, version 1) and the detector's layout: class,
architecture, channels, joints, window points and spacing, sampling rate,
decision threshold, input and output (`export_metadata`). The ONNX model
keeps it in its metadata (``metadata_props``) under ``"vsadyn.export"``; a
``.pt2`` program (and an old TorchScript file) as their extra file
``vsadyn_export.json``.

- ``.pt2`` (`export_program`): ``torch.export.export`` with a dynamic batch
  dimension (``"batch"``), written by ``torch.export.save``. `load_program`
  reads it back with ``torch.export.load`` (``program.module()(windows)`` runs
  it) after checking the metadata, the layout of the detector it is meant for
  (another architecture, channels or window: `CheckpointError`) and that the
  archive holds no pickled object (``torch.export.load`` would unpickle one;
  this exporter writes plain tensors only).
- ``.onnx`` (`export_onnx`): ``torch.onnx.export(..., dynamo=True)``; the batch
  dimension is dynamic (``batch=None``, named ``"batch"``) or fixed. onnx,
  onnxscript and onnxruntime are the optional extra ``export``
  (``pip install 'vsa-collision[export]'``), imported only here.
- TorchScript: removed (`export_torchscript` raises `ExportRemovedError`);
  `load_torchscript` still reads an old file, with a ``DeprecationWarning``.

Streams
-------
`ProgramStream` and `OnnxStream` are the detector's own streaming form
(`LearnedStream`: edge padding, dropped samples and ``fault``, the hybrid's
residual stream) with the exported graph as its network (the program run by
torch, the ONNX model by onnxruntime): on a recording without dropped samples
their decisions are ``detector.predict``'s (to float32 rounding of the
probability). They do **not** reuse the past as the detector's own stream does
(`learned.incremental`): they keep the last ``span`` raw rows in a ring and run
the graph on the whole window at every sample, because the exported file *is*
the whole-window network, the artifact a controller runs without this library;
reusing columns would need another graph, with every layer's ring buffers as
inputs and outputs, which is not the file being checked (and whose state a
controller would have to carry between calls). The price: a program's step runs
the graph's ATen operators one by one in Python, about 90 times the detector's
own stream for MAD-CNN on one CPU thread, and onnxruntime's step about 8 times
(3.9 ms, 0.33-0.35 ms and 43-49 us, measured side by side on a shared 2-core
machine under load).
"""

from __future__ import annotations

import copy
import importlib
import io
import json
import warnings
import zipfile
import zlib
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import torch
from torch import nn

from vsadyn.detector import check_is_fitted
from vsadyn.errors import CheckpointError, ConfigError, DimensionError, VsadynError
from vsadyn.fileio import atomic_write
from vsadyn.recording import Recording

from .detector import LearnedDetector, LearnedStream
from .estimator import INPUT_CLIP, TorqueEstimator
from .windows import windows_at

__all__ = [
    "EXPORT_FORMAT",
    "EXPORT_TOL",
    "EXPORT_VERSION",
    "METADATA_KEY",
    "DetectorGraph",
    "EstimatorGraph",
    "ExportRemovedError",
    "OnnxStream",
    "ProgramStream",
    "export_metadata",
    "export_module",
    "export_onnx",
    "export_program",
    "export_torchscript",
    "load_program",
    "load_torchscript",
    "onnx_session",
    "program_metadata",
    "raw_windows",
]

EXPORT_FORMAT = "learned.export"
EXPORT_VERSION = 1
#: key of the layout description in the ONNX metadata (a .pt2 file, or an old TorchScript file, holds it as the
#: extra file below)
METADATA_KEY = "vsadyn.export"
_EXTRA_FILE = "vsadyn_export.json"
#: layout entries that must agree between a file and the detector that runs it
_LAYOUT_KEYS = ("detector", "architecture", "channels", "n_joints", "n_points", "spacing")
#: largest difference allowed between an exported graph and the PyTorch module it came from (checked at export)
EXPORT_TOL = 1e-5
_INSTALL = "pip install 'vsa-collision[export]'"


class ExportRemovedError(VsadynError, NotImplementedError):
    """An export format this library no longer writes (TorchScript); the message names the replacements."""


def _require(name: str, what: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(f"{what} needs the package {name!r}, which is not installed: {_INSTALL}") from exc


# --------------------------------------------------------------------- modules
class DetectorGraph(nn.Module):
    """Raw windows -> collision probability of a fitted `LearnedDetector` (module docstring)."""

    def __init__(self, det: LearnedDetector) -> None:
        super().__init__()
        sc = det.scaler_
        nch = det.n_joints_ * len(det.input_channels)
        self.register_buffer("lo", torch.from_numpy(np.array(sc.lo_, dtype=np.float64).reshape(nch, 1)))
        self.register_buffer("scale", torch.from_numpy(np.array(sc.scale_, dtype=np.float64).reshape(nch, 1)))
        self.clip = bool(sc.clip)
        self.net = copy.deepcopy(det.net_).eval()
        for p in self.net.parameters():
            p.requires_grad_(False)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        z = (windows - self.lo) / self.scale
        if self.clip:
            z = torch.clamp(z, 0.0, 1.0)
        return torch.softmax(self.net(z.to(torch.float32)), dim=1)[:, 1]


def _f64(a: Any) -> torch.Tensor:
    """A float64 tensor copy of ``a``."""
    return torch.from_numpy(np.array(a, dtype=np.float64))


class EstimatorGraph(nn.Module):
    """Raw windows -> prediction of a fitted `TorqueEstimator`, its exact float64 inference (module docstring)."""

    def __init__(self, est: TorqueEstimator) -> None:
        super().__init__()
        nch = est.n_joints_ * est.n_channels
        self.register_buffer("mean", _f64(est.in_mean_).reshape(nch, 1))
        self.register_buffer("std", _f64(est.in_std_).reshape(nch, 1))
        self.register_buffer("out_mean", _f64(est.out_mean_))
        self.register_buffer("out_std", _f64(est.out_std_))
        self.clip = float(INPUT_CLIP)
        layers = est._infer.layers
        self.n_layers = len(layers)
        self.grid = [(float(la.x_scale), float(la.x_unit)) for la in layers]
        for i, la in enumerate(layers):
            self.register_buffer(f"w{i}", _f64(la.w))
            self.register_buffer(f"b{i}", _f64(la.b))

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        z = torch.clamp((windows - self.mean) / self.std, -self.clip, self.clip)
        scale, unit = self.grid[0]
        h = (torch.round(z * scale) * unit).transpose(1, 2).flatten(1)  # time-major, as the estimator's rows
        s = h
        for i in range(self.n_layers):
            s = h @ getattr(self, f"w{i}") + getattr(self, f"b{i}")
            if i < self.n_layers - 1:
                scale, unit = self.grid[i + 1]
                h = torch.round(torch.tanh(s) * scale) * unit
        return s * self.out_std + self.out_mean


def _checked(obj: Any) -> Any:
    if isinstance(obj, LearnedDetector):
        check_is_fitted(obj, "net_")
        if obj.paper_faithful or obj.scaler_ is None:
            raise ConfigError("paper_faithful=True normalises every file over itself (the future included); it has "
                              "no fixed normalisation to export (use paper_faithful=False)")
        return obj
    if isinstance(obj, TorqueEstimator):
        check_is_fitted(obj, "net_")
        return obj
    raise TypeError(f"expected a fitted learned.LearnedDetector, HybridDetector or TorqueEstimator, got "
                    f"{type(obj).__name__}")


def export_module(detector: LearnedDetector | TorqueEstimator) -> nn.Module:
    """The PyTorch module that is exported: raw windows in, probability (or prediction) out (module docstring)."""
    obj = _checked(detector)
    module = DetectorGraph(obj) if isinstance(obj, LearnedDetector) else EstimatorGraph(obj)
    return module.eval()


def export_metadata(detector: LearnedDetector | TorqueEstimator) -> dict[str, Any]:
    """The layout description stored with an exported graph (module docstring)."""
    obj = _checked(detector)
    spec = obj.window_
    common = {"format": EXPORT_FORMAT, "version": EXPORT_VERSION, "detector": type(obj).__name__,
              "n_joints": int(obj.n_joints_), "n_points": int(spec.n_points), "spacing": int(spec.spacing),
              "fs": float(obj.fs_),
              "input": {"name": "windows", "dtype": "float64",
                        "shape": ["batch", int(obj.n_joints_) * _n_channels(obj), int(spec.n_points)],
                        "layout": "raw values, channel j * n_channels + c = signal c of joint j, "
                                  "window points oldest first (the last is the current sample)"}}
    if isinstance(obj, LearnedDetector):
        return {**common, "architecture": obj.model, "model_options": dict(obj.model_options or {}),
                "channels": list(obj.input_channels), "threshold": float(obj.threshold), "clip": bool(obj.clip),
                "output": {"name": "probability", "dtype": "float32", "shape": ["batch"],
                           "meaning": "collision probability; decision: probability > threshold"}}
    return {**common, "architecture": "TorqueEstimator MLP", "hidden": [int(h) for h in obj.hidden],
            "channels": list(obj.channels),
            "output": {"name": "prediction", "dtype": "float64", "shape": ["batch", int(obj.n_joints_)],
                       "meaning": "predicted target per joint, in its units"}}


def _n_channels(obj: Any) -> int:
    return len(obj.input_channels) if isinstance(obj, LearnedDetector) else obj.n_channels


def _output_name(obj: Any) -> str:
    return "probability" if isinstance(obj, LearnedDetector) else "prediction"


def _example(obj: Any, batch: int, seed: int = 0) -> torch.Tensor:
    """Raw windows spread over the training range of every channel, shape (batch, nj*nc, n_points), float64."""
    nch = int(obj.n_joints_) * _n_channels(obj)
    if isinstance(obj, LearnedDetector):
        lo = np.asarray(obj.scaler_.lo_, dtype=np.float64).reshape(nch, 1)
        width = np.asarray(obj.scaler_.scale_, dtype=np.float64).reshape(nch, 1)
    else:
        lo = (obj.in_mean_ - 2.0 * obj.in_std_).reshape(nch, 1)
        width = 4.0 * obj.in_std_.reshape(nch, 1)
    u = np.random.default_rng(seed).random((batch, nch, int(obj.window_.n_points)))
    return torch.from_numpy(lo + width * u)


def _target(path: str | Path) -> Path:
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p}: is a folder; expected a file name such as detector.onnx")
    return p


def _check_batch(batch: int | None) -> None:
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1):
        raise ConfigError(f"batch: expected None (a dynamic batch) or a positive integer, got {batch!r}")


def _compare(what: str, got: np.ndarray, ref: np.ndarray) -> None:
    err = float(np.max(np.abs(np.asarray(got, dtype=np.float64) - np.asarray(ref, dtype=np.float64))))
    if not err <= EXPORT_TOL:
        raise CheckpointError(f"{what} differs from the PyTorch module by {err:.3g} (tolerance {EXPORT_TOL})")


# ---------------------------------------------------------------------- export
def export_onnx(detector: LearnedDetector | TorqueEstimator, path: str | Path, *, batch: int | None = None,
                opset: int | None = None) -> Path:
    """Write the fitted network with its normalisation as an ONNX model (module docstring); returns the path.

    Parameters
    ----------
    detector : LearnedDetector, HybridDetector or TorqueEstimator
        Fitted (not ``paper_faithful``).
    path : path-like
        The ``.onnx`` file, written atomically.
    batch : int, optional
        A fixed batch size; None (default) exports a dynamic batch dimension ``"batch"``.
    opset : int, optional
        ONNX opset version (default: the exporter's).

    The exported model is checked with ``onnx.checker`` and run once in
    onnxruntime against the PyTorch module (`EXPORT_TOL`).

    Raises
    ------
    NotFittedError, ConfigError, TypeError
        An unfitted or ``paper_faithful`` detector, a bad ``batch`` or ``path``, another object.
    ImportError
        onnx, onnxscript or onnxruntime is missing (``pip install 'vsa-collision[export]'``).
    CheckpointError
        The exported model disagrees with the PyTorch module.
    """
    obj = _checked(detector)
    _check_batch(batch)
    path = _target(path)
    onnx = _require("onnx", "ONNX export")
    _require("onnxscript", "ONNX export (torch.onnx.export(..., dynamo=True))")
    ort = _require("onnxruntime", "checking the exported ONNX model")
    module = export_module(obj)
    example = _example(obj, 3 if batch is None else int(batch))
    out_name = _output_name(obj)
    kw: dict[str, Any] = {}
    if batch is None:
        kw["dynamic_shapes"] = {"windows": {0: torch.export.Dim("batch")}}
    if opset is not None:
        kw["opset_version"] = int(opset)
    # grad mode on: in eval mode without it the banded convolutions cache their matrix by data pointer,
    # which torch.export's fake tensors do not have (the parameters themselves need no gradient)
    with torch.inference_mode(False), torch.enable_grad():
        program = torch.onnx.export(module, (example,), dynamo=True, input_names=["windows"],
                                    output_names=[out_name], verbose=False, **kw)
        ref = module(example).numpy()
    proto = program.model_proto
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(export_metadata(obj))
    onnx.checker.check_model(proto)
    data = proto.SerializeToString()
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    session = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
    _compare("the exported ONNX model", session.run(None, {"windows": example.numpy()})[0], ref)
    return atomic_write(path, lambda fh: fh.write(data))


def export_torchscript(detector: LearnedDetector | TorqueEstimator, path: str | Path) -> Path:
    """Removed: TorchScript export; raises `ExportRemovedError` naming `export_program` and `export_onnx`.

    .. deprecated:: 0.1.0
        Deprecated with TorchScript itself (``torch.jit.trace``, ``save`` and
        ``load`` warn so in PyTorch), and now removed: write the same graph
        with `export_program` (a ``torch.export`` program, ``.pt2``, read back
        by `load_program`) or `export_onnx` (an ONNX model). An old TorchScript
        file still loads with `load_torchscript`.

    Parameters
    ----------
    detector : LearnedDetector or TorqueEstimator
        Not used.
    path : str or Path
        Not used: nothing is written.

    Raises
    ------
    ExportRemovedError
        Always.
    """
    raise ExportRemovedError(
        "learned.export_torchscript is removed (TorchScript is deprecated by PyTorch): export the same graph with "
        "learned.export_program(detector, 'detector.pt2') (torch.export; read back with learned.load_program) or "
        "learned.export_onnx(detector, 'detector.onnx') (ONNX); an old TorchScript file still loads with "
        "learned.export.load_torchscript")


def export_program(detector: LearnedDetector | TorqueEstimator, path: str | Path) -> Path:
    """Write the fitted network with its normalisation as a ``torch.export`` program (``.pt2``); returns the path.

    The replacement of the removed `export_torchscript`. The graph is
    `export_module`'s, exported by ``torch.export.export`` with a dynamic
    batch dimension ``"batch"`` and written by ``torch.export.save``, with
    `export_metadata` as the extra file ``vsadyn_export.json``; input and
    output as for `export_onnx` (module docstring). The written bytes are
    loaded back and run on two batch sizes (1 and 5) against the PyTorch
    module (`EXPORT_TOL`). `load_program` reads the file; `ProgramStream`
    runs it sample by sample.

    Parameters
    ----------
    detector : LearnedDetector, HybridDetector or TorqueEstimator
        Fitted (not ``paper_faithful``).
    path : path-like
        The ``.pt2`` file, written atomically.

    Raises
    ------
    NotFittedError, ConfigError, TypeError
        An unfitted or ``paper_faithful`` detector, a folder as ``path``, another object.
    CheckpointError
        The exported program disagrees with the PyTorch module.
    """
    obj = _checked(detector)
    path = _target(path)
    module = export_module(obj)
    example = _example(obj, 3)
    # grad mode on: see export_onnx (the banded convolutions' cache and torch.export's fake tensors)
    with torch.inference_mode(False), torch.enable_grad():
        program = torch.export.export(module, (example,), dynamic_shapes={"windows": {0: torch.export.Dim("batch")}})
    buf = io.BytesIO()
    torch.export.save(program, buf, extra_files={_EXTRA_FILE: json.dumps(export_metadata(obj))})
    data = buf.getvalue()
    loaded = torch.export.load(io.BytesIO(data)).module()
    with torch.no_grad():
        for b in (1, 5):
            x = _example(obj, b, seed=b)
            _compare(f"the exported program (batch {b})", loaded(x).numpy(), module(x).numpy())
    return atomic_write(path, lambda fh: fh.write(data))


# ---------------------------------------------------------------------- inputs
def raw_windows(detector: LearnedDetector | TorqueEstimator, recording: Recording, start: int = 0,
                stop: int | None = None) -> np.ndarray:
    """The exported graph's input for the samples ``start:stop`` of ``recording`` (module docstring).

    Parameters
    ----------
    detector : LearnedDetector or TorqueEstimator
        A fitted detector or estimator (its channels, window and spacing).
    recording : Recording
    start, stop : int
        The samples (default: all).

    Returns
    -------
    ndarray, shape (stop - start, n_joints * n_channels, n_points), float64
        Raw windows, joint-major channels, oldest point first, edge padding
        before the first complete window. For a `HybridDetector` the residual
        channel is its residual source's (batch) residual.
    """
    obj = _checked(detector)
    if isinstance(obj, LearnedDetector):
        obj._check_recording(recording)
        raw = obj._checked_raw(recording, obj.window_)
    else:
        obj._check_recording(recording)
        raw = obj._raw(recording)
    n = raw.shape[0]
    stop = n if stop is None else int(stop)
    if not 0 <= start <= stop <= n:
        raise DimensionError(f"start/stop: expected 0 <= start <= stop <= {n}, got {start}, {stop}")
    return windows_at(raw, obj.window_, np.arange(start, stop), dtype=np.float64)


def onnx_session(path: str | Path, threads: int = 1) -> Any:
    """An onnxruntime ``InferenceSession`` (CPU, ``threads`` threads) of an exported model.

    Raises `CheckpointError` for a missing file or one that is not an ONNX
    model, `ImportError` without onnxruntime.
    """
    ort = _require("onnxruntime", "running an exported ONNX model")
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such ONNX file")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    try:
        return ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own types for foreign or damaged files
        first = str(exc).strip().split("\n")[0][:160]
        raise CheckpointError(f"{p}: not an ONNX model onnxruntime can load: {type(exc).__name__}: {first}") from exc


def _checked_metadata(raw: str | bytes | None, path: Path, what: str) -> dict[str, Any]:
    """The layout description of an exported file (`export_metadata`), its format and version checked."""
    if raw is None:
        raise CheckpointError(f"{path}: {what} without the layout description of learned.export")
    try:
        meta = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: {what} whose layout description is not JSON: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT or meta.get("version") != EXPORT_VERSION:
        got = (meta.get("format"), meta.get("version")) if isinstance(meta, dict) else (type(meta).__name__, None)
        raise CheckpointError(f"{path}: expected {EXPORT_FORMAT} version {EXPORT_VERSION} metadata, got "
                              f"{got[0]!r} version {got[1]!r}")
    return meta


def _check_layout(path: Path, meta: dict[str, Any], detector: LearnedDetector | TorqueEstimator) -> None:
    """Raise `CheckpointError` unless the file's layout is the detector's (class, architecture, channels, window)."""
    mine = export_metadata(detector)
    diff = [k for k in _LAYOUT_KEYS if meta.get(k) != mine[k]]
    if diff:
        raise CheckpointError(f"{path}: exported from another detector: "
                              + ", ".join(f"{k} {meta.get(k)!r} (this detector: {mine[k]!r})" for k in diff))


def _onnx_metadata(session: Any, path: Path) -> dict[str, Any]:
    raw = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
    return _checked_metadata(raw, path, f"an ONNX model (metadata {METADATA_KEY!r})")


class _RawWindow:
    """The last ``span`` raw rows of a stream, and the window of ``n_points`` of them ending at the newest.

    The first row fills the whole ring (edge padding, as the detector's ``predict``).
    """

    def __init__(self, det: LearnedDetector) -> None:
        spec = det.window_
        self.span = spec.span
        self.offsets = spec.offsets
        self.buf = np.zeros((self.span, det.n_joints_ * len(det.input_channels)))
        self.head = -1  # index of the newest row; -1 before the first

    def push(self, cols: tuple[np.ndarray, ...]) -> np.ndarray | None:
        """Add one sample's raw features (one (nj,) array per channel); the window (channels, points),
        float64, or None (nothing added) if a value is not finite."""
        row = np.stack(cols, axis=1).reshape(-1)  # joint-major, as the graph's channels
        if not np.all(np.isfinite(row)):
            return None
        if self.head < 0:
            self.buf[:] = row
            self.head = 0
        else:
            self.head = (self.head + 1) % self.span
            self.buf[self.head] = row
        return np.ascontiguousarray(self.buf[(self.head + self.offsets) % self.span].T)


class OnnxStream(LearnedStream):
    """The streaming form of a fitted learned detector with its exported ONNX network as the network.

    Parameters
    ----------
    detector : LearnedDetector or HybridDetector
        The fitted detector the model was exported from: its stream's
        buffering, dropped-sample handling and (hybrid) residual stream are
        used as they are; the buffer holds raw rows.
    path : path-like
        The model written by `export_onnx` (a dynamic batch or a batch of one).
    threads : int
        onnxruntime's intra-op threads.

    ``step(sample) -> bool`` runs the ONNX graph on the window ending at the
    sample (the whole window at every sample, see the module docstring);
    ``last_score()`` is its probability. On a recording without dropped
    samples the decisions are ``detector.predict``'s.

    Raises
    ------
    TypeError, NotFittedError, ConfigError
        Not a fitted learned detector, or one without a streaming form.
    CheckpointError
        A missing or foreign file, or a model exported from a detector of
        another layout (joints, channels, window).
    """

    def __init__(self, detector: LearnedDetector, path: str | Path, *, threads: int = 1) -> None:
        if not isinstance(detector, LearnedDetector):
            raise TypeError(f"expected a fitted learned.LearnedDetector or HybridDetector, got "
                            f"{type(detector).__name__}")
        detector._check_streamable()
        path = Path(path)
        self.session = onnx_session(path, threads)
        meta = _onnx_metadata(self.session, path)
        _check_layout(path, meta, detector)
        self.metadata = meta
        self._input = self.session.get_inputs()[0].name
        super().__init__(detector)
        self._window = _RawWindow(detector)

    def _probability(self, cols: tuple[np.ndarray, ...]) -> float | None:
        win = self._window.push(cols)
        if win is None:
            return None
        return float(self.session.run(None, {self._input: win[None]})[0][0])


# -------------------------------------------------------------------- programs
#: archive entries (under the archive's root folder) of the payload descriptions and of the example inputs
_PT2_CONFIGS = ("data/weights/", "data/constants/")
_PT2_SAMPLE_INPUTS = "data/sample_inputs/"


def _pt2_checked(path: Path, z: zipfile.ZipFile) -> dict[str, Any]:
    """The layout description of an opened ``.pt2`` archive, after checking that it holds no pickled object."""
    names = set(z.namelist())
    roots = {PurePosixPath(n).parent for n in names if PurePosixPath(n).name == "archive_format"}
    if len(roots) != 1:
        raise CheckpointError(f"{path}: not a torch.export program archive (.pt2, written by learned.export_program)")
    root = roots.pop()

    def entry(rel: str) -> bytes | None:
        name = str(root / rel)
        return z.read(name) if name in names else None

    if entry("archive_format") != b"pt2":
        raise CheckpointError(f"{path}: not a torch.export program archive (archive_format is not 'pt2')")
    meta = _checked_metadata(entry(f"extra/{_EXTRA_FILE}"), path, f"a .pt2 archive (extra file {_EXTRA_FILE!r})")
    pickled: list[str] = []
    for name in sorted(names):
        rel = PurePosixPath(name).relative_to(root) if PurePosixPath(name).is_relative_to(root) else None
        if rel is None:
            continue
        key = str(rel)
        if key.startswith(_PT2_CONFIGS) and key.endswith(".pt"):  # torch's legacy weight files
            pickled.append(key)
        elif key.startswith(_PT2_CONFIGS) and key.endswith("_config.json"):
            constants = key.startswith("data/constants/")
            try:
                config = json.loads(z.read(name)).get("config", {})
                bad = [fqn for fqn, payload in config.items() if payload.get("use_pickle")
                       or (constants and not str(payload.get("path_name", "")).startswith("tensor_"))]
            except (UnicodeDecodeError, json.JSONDecodeError, AttributeError) as exc:
                raise CheckpointError(f"{path}: {key}: not a payload description of torch.export: {exc}") from exc
            pickled += [f"{key}: {fqn}" for fqn in bad]
        elif key.startswith(_PT2_SAMPLE_INPUTS):
            try:
                torch.load(io.BytesIO(z.read(name)), weights_only=True)
            except Exception as exc:  # noqa: BLE001 (torch.load's answer to a pickle beyond plain tensors varies)
                pickled.append(f"{key} ({type(exc).__name__})")
    if pickled:
        raise CheckpointError(f"{path}: expected a program of plain tensors (as learned.export_program writes), got "
                              f"pickled objects, which torch.export.load would unpickle: {pickled[:5]}")
    return meta


def _pt2_open(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The path and the checked layout description of a ``.pt2`` file (`_pt2_checked`)."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such .pt2 file")
    try:
        z = zipfile.ZipFile(p)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:  # zipfile's answers to a foreign file
        raise CheckpointError(f"{p}: not a torch.export program archive (.pt2): {type(exc).__name__}: {exc}") from exc
    with z:
        try:
            return p, _pt2_checked(p, z)
        except CheckpointError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, zlib.error, ValueError) as exc:  # a damaged entry
            raise CheckpointError(f"{p}: a damaged .pt2 archive: {type(exc).__name__}: {exc}") from exc


def program_metadata(path: str | Path) -> dict[str, Any]:
    """The layout description (`export_metadata`) of a ``.pt2`` file of `export_program`; the program is not loaded.

    Raises `CheckpointError` for a missing or foreign file, another format or
    version, or an archive with pickled objects (see `load_program`).
    """
    return _pt2_open(path)[1]


def load_program(path: str | Path,
                 detector: LearnedDetector | TorqueEstimator | None = None) -> torch.export.ExportedProgram:
    """The ``torch.export`` program of a ``.pt2`` file written by `export_program`.

    ``load_program(path).module()(windows)`` runs it: ``windows`` float64,
    shape ``(batch, n_joints * n_channels, n_points)``, raw values (module
    docstring); the output is the probability, shape ``(batch,)`` (or the
    estimator's prediction, shape ``(batch, n_joints)``).

    Parameters
    ----------
    path : path-like
        The ``.pt2`` file.
    detector : LearnedDetector, HybridDetector or TorqueEstimator, optional
        The fitted detector the program is meant for: its class, architecture,
        channels, joints and window must be the file's.

    Before ``torch.export.load`` deserialises anything, the archive's layout
    description is checked, and so is that it holds plain tensors only
    (``torch.export.load`` would unpickle any other object it finds).

    Raises
    ------
    CheckpointError
        A missing, damaged or foreign file, another format or version, an
        archive with pickled objects, or a program exported from a detector
        of another layout (the entries that differ are named).
    """
    return _load_program(path, detector)[0]


def _load_program(path: str | Path, detector: Any) -> tuple[torch.export.ExportedProgram, dict[str, Any]]:
    """`load_program` and the file's layout description."""
    p, meta = _pt2_open(path)
    if detector is not None:
        _check_layout(p, meta, _checked(detector))
    try:
        return torch.export.load(p), meta
    except Exception as exc:  # torch.export.load's errors for a damaged program vary by version
        first = str(exc).strip().split("\n")[0][:160]
        raise CheckpointError(f"{p}: not a program torch.export.load can read: {type(exc).__name__}: {first}") from exc


def load_torchscript(path: str | Path, detector: LearnedDetector | TorqueEstimator | None = None) -> Any:
    """Deprecated: the TorchScript module of a file an earlier ``export_torchscript`` wrote (``.ts``, ``.pt``).

    .. deprecated:: 0.1.0
        TorchScript export is removed (`export_torchscript`); this reader
        stays so that old files still run. Re-export the detector with
        `export_program` (``.pt2``, `load_program`) or `export_onnx`.

    The module is read with ``torch.jit.load`` (on the CPU) and runs as the
    exported graph (module docstring): ``module(windows)``. Its layout
    description (extra file ``vsadyn_export.json``) is checked as `load_program`
    checks a program's, and kept as the module's ``vsadyn_metadata`` attribute
    when it has one (a scripted module without it loads, with no layout check).

    Parameters
    ----------
    path : path-like
        The TorchScript file.
    detector : LearnedDetector, HybridDetector or TorqueEstimator, optional
        The fitted detector the file is meant for: its class, architecture,
        channels, joints and window must be the file's (which must then
        carry its layout description).

    Returns
    -------
    torch.jit.ScriptModule

    Warns
    -----
    DeprecationWarning
        Always (naming `export_program` and ONNX); torch's own warning of
        ``torch.jit.load`` is folded into it.

    Raises
    ------
    CheckpointError
        A missing or foreign file, a layout description of another format or
        version, or (with ``detector``) a file exported from a detector of another layout.
    """
    p = Path(path)
    warnings.warn(f"{p}: TorchScript files are deprecated (TorchScript export is removed); re-export the detector "
                  "with learned.export_program (a torch.export .pt2 program) or learned.export_onnx (ONNX)",
                  DeprecationWarning, stacklevel=2)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such TorchScript file")
    extra = {_EXTRA_FILE: ""}
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*torch\.jit\.load.* is deprecated",
                                    category=DeprecationWarning)  # this function's own warning says it
            module = torch.jit.load(str(p), map_location="cpu", _extra_files=extra)
    except Exception as exc:  # torch.jit.load's errors for a foreign or damaged file vary by version
        first = str(exc).strip().split("\n")[0][:160]
        raise CheckpointError(f"{p}: not a TorchScript file torch.jit.load can read: {type(exc).__name__}: "
                              f"{first}") from exc
    raw = extra[_EXTRA_FILE]
    meta = _checked_metadata(raw, p, f"a TorchScript file (extra file {_EXTRA_FILE!r})") if raw else None
    if detector is not None:
        if meta is None:
            raise CheckpointError(f"{p}: a TorchScript file without the layout description of learned.export "
                                  f"(extra file {_EXTRA_FILE!r}); load it without a detector")
        _check_layout(p, meta, _checked(detector))
    if meta is not None:
        module.vsadyn_metadata = meta
    return module


class ProgramStream(LearnedStream):
    """The streaming form of a fitted learned detector with its exported ``torch.export`` program as the network.

    Parameters
    ----------
    detector : LearnedDetector or HybridDetector
        The fitted detector the program was exported from: its stream's
        buffering, dropped-sample handling and (hybrid) residual stream are
        used as they are; the buffer holds raw rows.
    path : path-like
        The ``.pt2`` file written by `export_program` (read by `load_program`).

    ``step(sample) -> bool`` runs the program on the window ending at the
    sample (the whole window at every sample, see the module docstring; on
    torch's current number of threads); ``last_score()`` is its
    probability. On a recording without dropped samples the decisions are
    ``detector.predict``'s.

    Attributes
    ----------
    program : torch.export.ExportedProgram
    metadata : dict
        The file's layout description (`export_metadata`).

    Raises
    ------
    TypeError, NotFittedError, ConfigError
        Not a fitted learned detector, or one without a streaming form.
    CheckpointError
        A missing or foreign file, or a program exported from a detector of
        another layout (joints, channels, window).
    """

    def __init__(self, detector: LearnedDetector, path: str | Path) -> None:
        if not isinstance(detector, LearnedDetector):
            raise TypeError(f"expected a fitted learned.LearnedDetector or HybridDetector, got "
                            f"{type(detector).__name__}")
        detector._check_streamable()
        self.program, self.metadata = _load_program(path, detector)
        self._module = self.program.module()
        super().__init__(detector)
        self._window = _RawWindow(detector)

    def _probability(self, cols: tuple[np.ndarray, ...]) -> float | None:
        win = self._window.push(cols)
        if win is None:
            return None
        with torch.inference_mode():
            return float(self._module(torch.from_numpy(win[None]))[0])
