"""The `Recording`: one continuous run of the robot, and its files.

A recording holds what a detector may read (the *measured* signals), the
ground truth used for labels, analysis and the oracle, and a JSON-serialisable
``meta`` dictionary. Arrays are indexed ``[sample]`` or ``[sample, joint]`` in
SI units (rad, rad/s, N m, N, m, s); joint 0 is the base joint.

Files are one compressed ``.npz`` per recording, written atomically; loading
validates shapes, dtypes, time and finiteness and says what is wrong.
"""

from __future__ import annotations

import io
import json
import struct
import zipfile
import zlib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .errors import (
    DataFileError,
    DimensionError,
    NonFiniteError,
    SignalError,
    StiffnessLevelError,
    TimeAxisError,
)
from .events import count_runs
from .fileio import atomic_write

__all__ = [
    "Recording",
    "Sample",
    "MEASURED_JOINT_FIELDS",
    "TRUTH_JOINT_FIELDS",
    "FORMAT_VERSION",
    "N_LEVELS",
    "check_joint_array",
    "check_levels",
]

FORMAT_VERSION = 1
N_LEVELS = 4  # discrete stiffness levels 1..4 (4 is the stiffest)

#: measured per-joint signals, shape (N, nj); ``None`` when a robot lacks the sensor
MEASURED_JOINT_FIELDS = ("q", "dq", "theta", "dtheta", "tau_J", "tau_m", "q_ref", "dq_ref", "ddq_ref")
#: ground-truth per-joint signals, shape (N, nj)
TRUTH_JOINT_FIELDS = ("tau_ext", "q_true", "dq_true")
#: ground-truth per-sample signals, shape (N,)
_TRUTH_SAMPLE_FIELDS = ("contact_link", "contact_force", "contact_point")


def check_joint_array(name: str, a: Any, n: int | None = None, nj: int | None = None) -> np.ndarray:
    """Return ``a`` as a float64 array of shape (n, nj), or raise a specific error.

    ``n`` or ``nj`` of ``None`` accept any size. Non-finite values raise
    `NonFiniteError` naming the first bad sample.
    """
    arr = np.asarray(a, dtype=np.float64)
    exp = f"({'N' if n is None else n}, {'nj' if nj is None else nj})"
    if arr.ndim != 2 or (n is not None and arr.shape[0] != n) or (nj is not None and arr.shape[1] != nj):
        raise DimensionError(f"{name}: expected shape {exp}, got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise NonFiniteError(f"{name}: expected finite values, got {arr[k, j]} at sample {k}, joint {j}")
    return arr


def check_levels(levels: Any, n_levels: int = N_LEVELS, name: str = "stiffness_level") -> np.ndarray:
    """Return ``levels`` as int8, or raise `StiffnessLevelError` if any is not an integer in 1..n_levels.

    The one check of a stiffness level: recordings, models, scenarios and
    observers all call it.
    """
    try:
        arr = np.asarray(levels)
    except (TypeError, ValueError) as exc:
        raise StiffnessLevelError(f"{name}: expected integer levels 1..{n_levels}, got {levels!r}") from exc
    if arr.dtype.kind not in "biuf":
        raise StiffnessLevelError(f"{name}: expected integer levels 1..{n_levels}, got {levels!r}")
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise StiffnessLevelError(f"{name}: expected integer levels 1..{n_levels}, got non-integer values")
    bad = (arr < 1) | (arr > n_levels)
    if np.any(bad):
        raise StiffnessLevelError(
            f"{name}: expected integer levels 1..{n_levels}, got {np.unique(arr[bad]).tolist()}"
        )
    return arr.astype(np.int8)


@dataclass
class Sample:
    """One sample of the measured signals, as a detector receives it on the robot.

    Attributes are the measured fields of `Recording` at one index: ``t``
    (float), per-joint rows of shape (nj,) (``None`` where the robot lacks the
    sensor) and ``stiffness_level`` (int8, shape (nj,)). ``valid`` is False for
    a dropped sample (a detector must treat it explicitly, e.g. raise its fault
    flag and hold its state).
    """

    t: float
    q: np.ndarray | None = None
    dq: np.ndarray | None = None
    theta: np.ndarray | None = None
    dtheta: np.ndarray | None = None
    tau_J: np.ndarray | None = None
    tau_m: np.ndarray | None = None
    q_ref: np.ndarray | None = None
    dq_ref: np.ndarray | None = None
    ddq_ref: np.ndarray | None = None
    stiffness_level: np.ndarray | None = None
    extras: dict = field(default_factory=dict)
    valid: bool = True
    tau_ext: np.ndarray | None = None


@dataclass
class Recording:
    """One continuous run sampled at ``fs`` [Hz].

    Parameters (all arrays; per-joint ones have shape (N, nj))
    ----------
    t : shape (N,)
        Time [s], strictly increasing.
    q, dq : measured link angle [rad] and causal velocity estimate [rad/s].
    theta, dtheta : motor angle and velocity referred to the link side (``None`` if absent).
    tau_J : joint torque as the robot reports it [N m] (``None`` if no torque sensing).
    tau_m : motor torque from current [N m].
    q_ref, dq_ref, ddq_ref : the controller's reference (``None`` if unknown).
    stiffness_level : int8, shape (N, nj), 1..4.
    label : int8, shape (N,), 1 while the collision tool's switch is closed.
    contact_link : int8, shape (N,), link in contact (0-based), -1 for none.
    contact_force : shape (N,), contact force magnitude [N] (0 when none).
    contact_point : shape (N,), distance of the contact from the link's joint [m] (0 when none).
    tau_ext, q_true, dq_true : true external joint torque and true link state.
    valid : bool, shape (N,), optional: False for a dropped sample, whose measured values repeat the
        last received ones (``None``: every sample arrived). `sample` passes it on as ``Sample.valid``.
    extras : other named arrays of shape (N,) or (N, nj) (e.g. a robot's own model torque).
    meta : JSON-serialisable description (seed, scenario, parameters, version).
    fs : sampling rate [Hz].
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau_m: np.ndarray | None = None
    tau_J: np.ndarray | None = None
    theta: np.ndarray | None = None
    dtheta: np.ndarray | None = None
    q_ref: np.ndarray | None = None
    dq_ref: np.ndarray | None = None
    ddq_ref: np.ndarray | None = None
    stiffness_level: np.ndarray | None = None
    label: np.ndarray | None = None
    contact_link: np.ndarray | None = None
    contact_force: np.ndarray | None = None
    contact_point: np.ndarray | None = None
    tau_ext: np.ndarray | None = None
    q_true: np.ndarray | None = None
    dq_true: np.ndarray | None = None
    valid: np.ndarray | None = None
    extras: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    fs: float = 1000.0

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ sizes
    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    def __len__(self) -> int:
        return self.n_samples

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def duration(self) -> float:
        """Duration [s] (number of samples / fs)."""
        return self.n_samples / self.fs

    @property
    def dt(self) -> float:
        return 1.0 / self.fs

    @property
    def n_events(self) -> int:
        """Number of collision events (maximal runs of ``label == 1``)."""
        return 0 if self.label is None else count_runs(self.label)

    # ------------------------------------------------------------- validation
    def validate(self) -> None:
        """Check shapes, dtypes, time and finiteness; raise a specific error naming the field."""
        t = np.asarray(self.t, dtype=np.float64)
        if t.ndim != 1:
            raise DimensionError(f"t: expected shape (N,), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise NonFiniteError(f"t: expected finite times, got {int((~np.isfinite(t)).sum())} non-finite")
        if t.size > 1:
            d = np.diff(t)
            if np.any(d <= 0):
                k = int(np.argmax(d <= 0))
                raise TimeAxisError(
                    f"t: expected strictly increasing time, got t[{k + 1}]={t[k + 1]!r} <= t[{k}]={t[k]!r}"
                )
        try:
            fs = float(self.fs)
        except (TypeError, ValueError):
            fs = float("nan")
        if not (np.isfinite(fs) and fs > 0):
            raise TimeAxisError(f"fs: expected a positive sampling rate, got {self.fs!r}")
        self.fs = fs
        self.t = t
        n = t.shape[0]
        self.q = check_joint_array("q", self.q, n)
        nj = self.q.shape[1]
        for name in MEASURED_JOINT_FIELDS[1:] + TRUTH_JOINT_FIELDS:
            v = getattr(self, name)
            if v is not None:
                setattr(self, name, check_joint_array(name, v, n, nj))
        if self.stiffness_level is not None:
            lv = np.asarray(self.stiffness_level)
            if lv.shape != (n, nj):
                raise DimensionError(f"stiffness_level: expected shape ({n}, {nj}), got {lv.shape}")
            self.stiffness_level = check_levels(lv)
        if self.label is not None:
            lab = np.asarray(self.label)
            if lab.shape != (n,):
                raise DimensionError(f"label: expected shape ({n},), got {lab.shape}")
            if not np.all((lab == 0) | (lab == 1)):
                raise SignalError("label: expected values 0 or 1")
            self.label = lab.astype(np.int8)
        if self.valid is not None:
            ok = np.asarray(self.valid)
            if ok.shape != (n,):
                raise DimensionError(f"valid: expected shape ({n},), got {ok.shape}")
            if not np.all((ok == 0) | (ok == 1)):
                raise SignalError("valid: expected booleans (1 for a received sample, 0 for a dropped one)")
            self.valid = ok.astype(bool)
        for name in _TRUTH_SAMPLE_FIELDS:
            v = getattr(self, name)
            if v is None:
                continue
            arr = np.asarray(v, dtype=np.int8 if name == "contact_link" else np.float64)
            if arr.shape != (n,):
                raise DimensionError(f"{name}: expected shape ({n},), got {arr.shape}")
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise NonFiniteError(f"{name}: expected finite values")
            setattr(self, name, arr)
        for name, v in list(self.extras.items()):
            arr = np.asarray(v)
            if arr.shape[:1] != (n,) or arr.ndim > 2:
                raise DimensionError(f"extras[{name!r}]: expected shape (N,) or (N, nj) with N={n}, got {arr.shape}")
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise NonFiniteError(f"extras[{name!r}]: expected finite values")
            self.extras[name] = arr

    # ---------------------------------------------------------------- access
    def signal(self, name: str) -> np.ndarray:
        """Return a per-joint signal by name (a field or an extra), shape (N, nj).

        Raises `SignalError` if the recording does not carry it.
        """
        v = getattr(self, name, None) if name in MEASURED_JOINT_FIELDS + TRUTH_JOINT_FIELDS else None
        if v is None:
            v = self.extras.get(name)
        if v is None:
            have = [f for f in MEASURED_JOINT_FIELDS if getattr(self, f) is not None] + sorted(self.extras)
            raise SignalError(f"recording {self.meta.get('name', '?')!r} has no signal {name!r}; it has {have}")
        return v

    def sample(self, k: int, truth: bool = False) -> Sample:
        """The measured signals at index ``k`` as a `Sample`; ``truth=True`` adds the true ``tau_ext``."""
        kw = {}
        for name in MEASURED_JOINT_FIELDS:
            v = getattr(self, name)
            kw[name] = None if v is None else v[k]
        lv = None if self.stiffness_level is None else self.stiffness_level[k]
        ex = {key: val[k] for key, val in self.extras.items()}
        te = self.tau_ext[k] if truth and self.tau_ext is not None else None
        ok = True if self.valid is None else bool(self.valid[k])
        return Sample(t=float(self.t[k]), stiffness_level=lv, extras=ex, tau_ext=te, valid=ok, **kw)

    def samples(self, truth: bool = False) -> Iterator[Sample]:
        """Iterate over the measured samples in time order (as a robot streams them); see `sample`."""
        for k in range(self.n_samples):
            yield self.sample(k, truth)

    def slice(self, start: int, stop: int) -> "Recording":
        """A new recording of samples ``start:stop`` (meta copied, ``slice`` noted)."""
        kw: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("meta", "fs"):
                continue
            if f.name == "extras":
                kw["extras"] = {k: a[start:stop] for k, a in v.items()}
            elif v is not None:
                kw[f.name] = v[start:stop]
        meta = dict(self.meta)
        meta["slice"] = [int(start), int(stop)]
        return Recording(meta=meta, fs=self.fs, **kw)

    # ----------------------------------------------------------------- files
    def to_arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for f in fields(self):
            if f.name in ("meta", "extras", "fs"):
                continue
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = v
        for k, v in self.extras.items():
            out[f"extra__{k}"] = v
        header = {"format": "vsadyn.Recording", "version": FORMAT_VERSION, "fs": self.fs, "meta": self.meta}
        out["__header__"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
        return out

    def save(self, path: str | Path) -> Path:
        """Write a compressed ``.npz`` atomically; returns the path."""
        arrays = self.to_arrays()
        return atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> "Recording":
        """Load and validate a recording written by `save`.

        Raises `DataFileError` for a missing, truncated, corrupted or foreign
        file, and the specific validation errors for bad contents.
        """
        path = Path(path)
        if not path.is_file():
            raise DataFileError(f"{path}: no such recording file")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, zlib.error, struct.error, EOFError, OSError, ValueError, KeyError,
                NotImplementedError, RuntimeError) as exc:  # zipfile's answers to damaged headers
            raise DataFileError(f"{path}: not a readable .npz recording (truncated or corrupted?): {exc}") from exc
        if "__header__" not in data:
            raise DataFileError(f"{path}: expected a vsadyn.Recording file, found no header")
        try:
            header = json.loads(bytes(data.pop("__header__")).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataFileError(f"{path}: corrupted header: {exc}") from exc
        if header.get("format") != "vsadyn.Recording" or header.get("version") != FORMAT_VERSION:
            raise DataFileError(
                f"{path}: expected format vsadyn.Recording version {FORMAT_VERSION}, "
                f"got {header.get('format')!r} version {header.get('version')!r}"
            )
        extras = {k[len("extra__"):]: data.pop(k) for k in list(data) if k.startswith("extra__")}
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise DataFileError(f"{path}: unknown arrays {sorted(unknown)}")
        for req in ("t", "q", "dq"):
            if req not in data:
                raise DataFileError(f"{path}: required array {req!r} is missing")
        try:
            return cls(extras=extras, meta=header.get("meta", {}), fs=float(header["fs"]), **data)
        except (DimensionError, NonFiniteError, TimeAxisError, StiffnessLevelError, SignalError) as exc:
            raise type(exc)(f"{path}: {exc}") from exc

    def save_bytes(self) -> bytes:
        """The ``.npz`` file's bytes (used for hashing)."""
        buf = io.BytesIO()
        np.savez_compressed(buf, **self.to_arrays())
        return buf.getvalue()
