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
    ConfigError,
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
    "PAYLOAD_FIELDS",
    "FORMAT_VERSION",
    "N_LEVELS",
    "check_joint_array",
    "check_levels",
    "ANGLE_UNITS",
    "FS_RTOL",
    "FS_SNAP",
    "STEP_TOL",
    "velocity_alpha",
    "causal_velocity",
]

FORMAT_VERSION = 1
N_LEVELS = 4  # discrete stiffness levels 1..4 (4 is the stiffest)

#: measured per-joint signals, shape (N, nj); ``None`` when a robot lacks the sensor
MEASURED_JOINT_FIELDS = ("q", "dq", "theta", "dtheta", "tau_J", "tau_m", "q_ref", "dq_ref", "ddq_ref")
#: ground-truth per-joint signals, shape (N, nj)
TRUTH_JOINT_FIELDS = ("tau_ext", "q_true", "dq_true")
#: ground-truth per-sample signals, shape (N,)
_TRUTH_SAMPLE_FIELDS = ("contact_link", "contact_force", "contact_point")
#: the payload on the last link, per sample: (mass (N,) [kg], centre of mass (N, 3) [m]); declared, then true
PAYLOAD_FIELDS = (("payload_mass", "payload_com"), ("payload_mass_true", "payload_com_true"))

#: units `Recording.from_arrays` accepts for the angular signals (q, dq, theta, dtheta, q_ref, dq_ref, ddq_ref)
ANGLE_UNITS = ("rad", "deg")
_ANGULAR_FIELDS = ("q", "dq", "theta", "dtheta", "q_ref", "dq_ref", "ddq_ref")
#: `Recording.from_arrays`: a given ``fs`` and the rate of the given time stamps agree within this share
FS_RTOL = 1e-3
#: `Recording.from_arrays`: a rate inferred from ``t`` this close (relative) to a whole number of Hz is that number
#: (times written to a file with a few decimals give 999.9999999999991 Hz for a 1 kHz log)
FS_SNAP = 1e-9
#: `Recording.from_arrays`: each time step lies within this share of the nominal step ``1 / fs`` (default)
STEP_TOL = 0.5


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

    Parameters
    ----------
    levels : array_like of int
        Stiffness levels, any shape.
    n_levels : int
        The largest valid level.
    name : str
        What the levels are, for the error message.

    Returns
    -------
    ndarray of int8
        ``levels``, same shape.

    Examples
    --------
    >>> from vsadyn import check_levels
    >>> check_levels([[4, 4], [1, 2]]).tolist()
    [[4, 4], [1, 2]]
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


def velocity_alpha(cutoff: float | None, fs: float) -> float:
    """Smoothing factor of the first-order low-pass at cut-off ``cutoff`` [Hz] and rate ``fs`` [Hz].

    ``alpha = 1 - exp(-2 pi cutoff / fs)``; ``cutoff=None`` is no low-pass (``alpha = 1``).
    Anything but ``None`` or a positive, finite number raises `ConfigError`.
    """
    if cutoff is None:
        return 1.0
    if isinstance(cutoff, bool) or not (isinstance(cutoff, (int, float, np.integer, np.floating))
                                        and np.isfinite(cutoff) and cutoff > 0):
        raise ConfigError(f"velocity_cutoff: expected a positive cut-off [Hz] or None, got {cutoff!r}")
    return float(1.0 - np.exp(-2.0 * np.pi * cutoff / fs))


def causal_velocity(
    x: Any,
    fs: float,
    cutoff: float | None = None,
    v0: Any = 0.0,
    valid: Any = None,
) -> np.ndarray:
    """Causal velocity estimate of an angle: the backward difference, optionally low-passed.

    The simulator's velocity sensor (`vsadyn.sim.sensors.velocity_estimate`)
    and the velocity `Recording.from_arrays` derives both call it::

        raw_k = (x_k - x_{k-1}) fs,   v_k = v_{k-1} + alpha (raw_k - v_{k-1}),   v_0 = v0

    with ``alpha`` from `velocity_alpha` (``cutoff=None``: ``v_k = raw_k``, the
    plain backward difference). ``v_k`` depends on ``x_0 .. x_k`` only.

    Parameters
    ----------
    x : array_like, shape (N, ...)
        Angle readings [rad] (or any unit: the result is that unit per second).
    fs : float
        Sampling rate [Hz]; the step is the nominal ``1 / fs``.
    cutoff : float, optional
        Cut-off of the first-order low-pass [Hz]; ``None`` for none.
    v0 : float or array_like of shape ``x.shape[1:]``
        The estimate at the first sample (no earlier reading to difference with).
    valid : array_like of bool, shape (N,), optional
        False for a dropped sample: the estimate holds there, and the next
        received sample differences over the gap, ``raw = (x_k - x_last) fs / gap``.
        Before the first received sample the estimate is ``v0``.

    Returns
    -------
    ndarray, shape (N, ...)
        Velocity [rad/s].
    """
    x = np.asarray(x, dtype=np.float64)
    fs = float(fs)
    alpha = velocity_alpha(cutoff, fs)
    v0 = np.broadcast_to(np.asarray(v0, dtype=np.float64), x.shape[1:])
    if valid is not None:
        keep = np.asarray(valid, dtype=bool)
        if keep.shape != x.shape[:1]:
            raise DimensionError(f"valid: expected shape ({x.shape[0]},), got {keep.shape}")
        if not keep.all():
            idx = np.flatnonzero(keep)
            out = np.empty_like(x)
            out[:] = v0
            if idx.size == 0:
                return out
            gap = np.diff(idx).reshape((-1,) + (1,) * (x.ndim - 1))
            raw = np.diff(x[idx], axis=0) * (fs / gap)
            v = np.concatenate([v0[None], _low_pass(raw, alpha, v0)], axis=0)
            last = np.maximum.accumulate(np.where(keep, np.arange(x.shape[0]), -1))
            seen = last >= 0
            pos = np.searchsorted(idx, last[seen])
            out[seen] = v[pos]
            return out
    if x.shape[0] == 0:
        return np.zeros_like(x)
    raw = np.diff(x, axis=0) * fs
    return np.concatenate([v0[None], _low_pass(raw, alpha, v0)], axis=0)


def _low_pass(raw: np.ndarray, alpha: float, v0: np.ndarray) -> np.ndarray:
    """``v_k = (1 - alpha) v_{k-1} + alpha raw_k`` from ``v0``, over the first axis (``alpha = 1``: ``raw``)."""
    if alpha == 1.0:
        return raw.copy()
    from scipy.signal import lfilter

    zi = ((1 - alpha) * v0)[None]
    out, _ = lfilter([alpha], [1.0, -(1 - alpha)], raw, axis=0, zi=zi)
    return out


# ------------------------------------------------------------ from_arrays' checks
def _numbers(name: str, a: Any) -> np.ndarray:
    """``a`` as float64, or `DimensionError` (ragged) / `SignalError` (not numbers)."""
    try:
        raw = np.asarray(a)
    except ValueError as exc:  # numpy's answer to ragged nested sequences
        raise DimensionError(f"{name}: expected a rectangular array, got a ragged sequence ({exc})") from exc
    if raw.dtype.kind not in "biuf":
        raise SignalError(f"{name}: expected numbers, got an array of dtype {raw.dtype} "
                          f"(e.g. {raw.reshape(-1)[:1].tolist()})")
    return raw.astype(np.float64)


def _joint_signal(name: str, a: Any, n: int, nj: int) -> np.ndarray:
    """A per-joint signal as float64 (N, nj); shape (N,) only for one joint."""
    arr = _numbers(name, a)
    if arr.ndim == 1 and nj == 1:
        arr = arr[:, None]
    if arr.shape != (n, nj):
        one = " or (N,) for one joint" if nj == 1 else ""
        raise DimensionError(f"{name}: expected shape ({n}, {nj}) like q{one}, got {arr.shape}")
    return arr


def _binary(name: str, a: Any, n: int, what: str) -> np.ndarray:
    """A per-sample 0/1 signal as bool (N,), or `SignalError` naming the values that are not."""
    try:
        arr = np.asarray(a)
    except ValueError as exc:
        raise DimensionError(f"{name}: expected shape ({n},), got a ragged sequence ({exc})") from exc
    if arr.shape != (n,):
        raise DimensionError(f"{name}: expected shape ({n},), got {arr.shape}")
    if arr.dtype.kind not in "biuf":
        raise SignalError(f"{name}: expected {what}, got an array of dtype {arr.dtype}")
    bad = ~((arr == 0) | (arr == 1))
    if bad.any():
        vals = np.unique(arr[bad])
        raise SignalError(f"{name}: expected {what}, got values {vals[:10].tolist()}"
                          f"{' ...' if vals.size > 10 else ''} (first at sample {int(np.argmax(bad))})")
    return arr.astype(bool)


def _time_axis(t: Any, fs: Any, n: int, tol: float) -> tuple[np.ndarray, float]:
    """The time stamps (N,) [s] and the rate [Hz] from ``t``, ``fs`` or both (see `Recording.from_arrays`)."""
    if t is None and fs is None:
        raise TimeAxisError("expected t (time stamps [s], shape (N,)) or fs (sampling rate [Hz]); got neither")
    rate = None
    if fs is not None:
        try:
            rate = float(fs)
        except (TypeError, ValueError):
            rate = float("nan")
        if not (np.isfinite(rate) and rate > 0):
            raise TimeAxisError(f"fs: expected a positive sampling rate [Hz], got {fs!r}")
    if t is None:
        return np.arange(n, dtype=np.float64) / rate, rate
    ta = _numbers("t", t)
    if ta.shape != (n,):
        raise DimensionError(f"t: expected shape ({n},) like q's samples, got {ta.shape}")
    bad = ~np.isfinite(ta)
    if bad.any():
        k = int(np.argmax(bad))
        raise NonFiniteError(f"t: expected finite times, got {ta[k]} at sample {k}")
    d = np.diff(ta)
    if np.any(d <= 0):
        k = int(np.argmax(d <= 0))
        raise TimeAxisError(f"t: expected strictly increasing time, got t[{k + 1}]={float(ta[k + 1])!r} <= "
                            f"t[{k}]={float(ta[k])!r}")
    if n < 2:
        if rate is None:
            raise TimeAxisError("t: one sample gives no rate; pass fs as well")
        return ta, rate
    step = float(np.median(d))
    if rate is None:
        rate = 1.0 / step
        whole = float(round(rate))
        if whole > 0 and abs(rate - whole) <= FS_SNAP * whole:  # a rate in whole Hz read through rounded times
            rate = whole
    elif abs(step * rate - 1.0) > FS_RTOL:
        raise TimeAxisError(f"fs={rate:g} Hz and t disagree: t's median step is {step:g} s ({1.0 / step:g} Hz); "
                            f"expected them to agree within {FS_RTOL:g} (relative)")
    dev = np.abs(d * rate - 1.0)
    if np.any(dev > tol):
        k = int(np.argmax(dev > tol))
        raise TimeAxisError(
            f"t: expected a uniform rate of {rate:g} Hz (every step within {tol:g} of 1 / fs = {1.0 / rate:g} s), "
            f"got a step of {d[k]:g} s from t[{k}]={float(ta[k])!r} to t[{k + 1}]={float(ta[k + 1])!r}; resample onto "
            "a uniform grid, or insert the missing samples (repeating the last values) and mark them valid=False"
        )
    return ta, rate


def _level_array(levels: Any, n: int, nj: int) -> np.ndarray | None:
    """Stiffness levels as int8 (N, nj) from one int, nj per-joint values, or (N, nj) (see `Recording.from_arrays`)."""
    if levels is None:
        return None
    try:
        arr = np.asarray(levels)
    except ValueError as exc:
        raise DimensionError(f"stiffness_level: expected an int, {nj} per-joint values or shape ({n}, {nj}), got a "
                             f"ragged sequence ({exc})") from exc
    if arr.ndim == 0 or (arr.ndim == 1 and arr.shape[0] == nj):
        shape_ok = True
    elif arr.ndim == 1 and nj == 1 and arr.shape[0] == n:
        arr = arr[:, None]
        shape_ok = True
    else:
        shape_ok = arr.shape == (n, nj)
    if not shape_ok:
        raise DimensionError(f"stiffness_level: expected an int (every sample and joint), {nj} per-joint values, "
                             f"or shape ({n}, {nj}); got shape {arr.shape}")
    return np.broadcast_to(check_levels(arr), (n, nj)).copy()


@dataclass
class Sample:
    """One sample of the measured signals, as a detector receives it on the robot.

    Attributes are the measured fields of `Recording` at one index: ``t``
    (float), per-joint rows of shape (nj,) (``None`` where the robot lacks the
    sensor) and ``stiffness_level`` (int8, shape (nj,)). ``valid`` is False for
    a dropped sample (a detector must treat it explicitly, e.g. raise its fault
    flag and hold its state). ``payload_mass`` [kg] (float) and ``payload_com``
    [m] (shape (3,), the last link's frame) are the payload the robot declares
    at this sample (``None`` where the recording carries none); the true
    payload (``payload_mass_true``, ``payload_com_true``) is ground truth, set
    only by ``Recording.sample(k, truth=True)``.

    Parameters
    ----------
    t : float
        Time stamp [s].
    q, dq, theta, dtheta, tau_J, tau_m, q_ref, dq_ref, ddq_ref : ndarray, shape (nj,), optional
        The measured per-joint rows of `Recording` at this sample [rad, rad/s, N m] (``None`` where the robot
        lacks the sensor).
    stiffness_level : ndarray of int8, shape (nj,), optional
        Stiffness level of each joint, 1..4.
    extras : dict of str to ndarray
        The recording's other named signals at this sample.
    valid : bool
        False for a dropped sample.
    tau_ext : ndarray, shape (nj,), optional
        True external joint torque [N m] (ground truth; the oracle reads it, a detector does not).
    payload_mass : float, optional
        Declared payload mass [kg].
    payload_com : ndarray, shape (3,), optional
        Declared payload centre of mass in the last link's frame [m].
    payload_mass_true, payload_com_true : float and ndarray of shape (3,), optional
        The true payload [kg, m] (ground truth, for analysis and the reference rows; a detector does not read it).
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
    payload_mass: float | None = None
    payload_com: np.ndarray | None = None
    payload_mass_true: float | None = None
    payload_com_true: np.ndarray | None = None


@dataclass
class Recording:
    """One continuous run sampled at ``fs`` [Hz].

    Every array is indexed ``[sample]`` (shape (N,)) or ``[sample, joint]`` (shape (N, nj)).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time [s], strictly increasing.
    q, dq : ndarray, shape (N, nj)
        Measured link angle [rad] and causal velocity estimate [rad/s].
    theta, dtheta : ndarray, shape (N, nj), optional
        Motor angle [rad] and velocity [rad/s] referred to the link side (``None`` if absent).
    tau_J : ndarray, shape (N, nj), optional
        Joint torque as the robot reports it [N m] (``None`` if no torque sensing).
    tau_m : ndarray, shape (N, nj), optional
        Motor torque from current [N m].
    q_ref, dq_ref, ddq_ref : ndarray, shape (N, nj), optional
        The controller's reference [rad, rad/s, rad/s^2] (``None`` if unknown).
    stiffness_level : ndarray of int8, shape (N, nj), optional
        Stiffness level, 1..4.
    label : ndarray of int8, shape (N,), optional
        1 while the collision tool's switch is closed.
    contact_link : ndarray of int8, shape (N,), optional
        Link in contact (0-based), -1 for none.
    contact_force : ndarray, shape (N,), optional
        Contact force magnitude [N] (0 when none).
    contact_point : ndarray, shape (N,), optional
        Distance of the contact from the link's joint [m] (0 when none).
    tau_ext, q_true, dq_true : ndarray, shape (N, nj), optional
        True external joint torque [N m] and true link state [rad, rad/s].
    valid : ndarray of bool, shape (N,), optional
        False for a dropped sample, whose measured values repeat the last received ones (``None``: every
        sample arrived). `sample` passes it on as ``Sample.valid``.
    payload_mass, payload_com : ndarray, shapes (N,) [kg] and (N, 3) [m], optional
        The payload the robot declares (what a cobot logs of its configured load), on the last link, its
        centre of mass in that link's frame; piecewise constant, changing at the logged grasp and release
        events (`vsadyn.payload`). Measured (a detector may read it); both or neither.
    payload_mass_true, payload_com_true : ndarray, optional
        The same for the true payload (ground truth, for analysis).
    extras : dict of str to ndarray
        Other named arrays of shape (N,) or (N, nj) (e.g. a robot's own model torque).
    meta : dict
        JSON-serialisable description (seed, scenario, parameters, version).
    fs : float
        Sampling rate [Hz].

    Examples
    --------
    >>> import numpy as np
    >>> from vsadyn import Recording
    >>> rec = Recording.from_arrays(np.zeros((1000, 2)), fs=1000.0)
    >>> rec.n_samples, rec.duration
    (1000, 1.0)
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
    payload_mass: np.ndarray | None = None
    payload_com: np.ndarray | None = None
    payload_mass_true: np.ndarray | None = None
    payload_com_true: np.ndarray | None = None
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
        for mass_name, com_name in PAYLOAD_FIELDS:
            self._check_payload(mass_name, com_name, n)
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

    def _check_payload(self, mass_name: str, com_name: str, n: int) -> None:
        """Validate one payload pair (both or neither; shapes (N,), (N, 3); finite; mass >= 0)."""
        m, c = getattr(self, mass_name), getattr(self, com_name)
        if m is None and c is None:
            return
        if m is None or c is None:
            have, miss = (mass_name, com_name) if c is None else (com_name, mass_name)
            raise SignalError(f"{miss}: expected with {have} (a payload is its mass and its centre of mass), "
                              "got only one of the two")
        m = _numbers(mass_name, m)
        if m.shape != (n,):
            raise DimensionError(f"{mass_name}: expected shape ({n},), got {m.shape}")
        c = _numbers(com_name, c)
        if c.shape != (n, 3):
            raise DimensionError(f"{com_name}: expected shape ({n}, 3), got {c.shape}")
        for name, a in ((mass_name, m), (com_name, c)):
            bad = ~np.isfinite(a)
            if bad.any():
                k = int(np.argwhere(bad)[0][0])
                raise NonFiniteError(f"{name}: expected finite values, got {a.reshape(n, -1)[k].tolist()} at "
                                     f"sample {k}")
        if np.any(m < 0):
            k = int(np.argmax(m < 0))
            raise SignalError(f"{mass_name}: expected masses >= 0 [kg], got {float(m[k])!r} at sample {k}")
        setattr(self, mass_name, m)
        setattr(self, com_name, c)

    # ---------------------------------------------------------- construction
    @classmethod
    def from_arrays(
        cls,
        q: Any,
        *,
        t: Any = None,
        fs: float | None = None,
        dq: Any = None,
        theta: Any = None,
        dtheta: Any = None,
        tau_J: Any = None,
        tau_m: Any = None,
        q_ref: Any = None,
        dq_ref: Any = None,
        ddq_ref: Any = None,
        stiffness_level: Any = None,
        label: Any = None,
        valid: Any = None,
        tau_ext: Any = None,
        payload_mass: Any = None,
        payload_com: Any = None,
        payload_mass_true: Any = None,
        payload_com_true: Any = None,
        extras: dict | None = None,
        meta: dict | None = None,
        units: str = "rad",
        velocity_cutoff: float | None = None,
        step_tolerance: float = STEP_TOL,
    ) -> "Recording":
        """A `Recording` from the plain arrays of any robot's log.

        Every array may be a list or a NumPy array; a per-joint signal has
        shape (N, nj), and for a single-joint robot shape (N,) is read as
        (N, 1). Signals a robot does not log stay ``None``.

        Parameters
        ----------
        q : array_like, shape (N, nj) or (N,)
            Measured link angle [rad, or deg with ``units="deg"``].
        t : array_like, shape (N,), optional
            Time stamps [s], strictly increasing. Without ``fs`` the rate is
            ``1 / median(diff(t))``; each step must lie within
            ``step_tolerance`` of the nominal ``1 / fs`` (sampling jitter is
            kept in ``t``, a gap is refused: insert the missing rows, repeat
            the last values and mark them ``valid=False``).
        fs : float, optional
            Sampling rate [Hz]. Without ``t``, ``t = k / fs``. With ``t``, it
            must agree with the rate of ``t`` within `FS_RTOL` (relative).
            One of ``t`` and ``fs`` is required.
        dq : array_like, shape (N, nj) or (N,), optional
            Link velocity [rad/s or deg/s]. Absent: the causal backward
            difference of ``q`` at the nominal step ``1 / fs`` (`causal_velocity`,
            0 at the first sample, differenced over the gap after a dropped
            sample), low-passed at ``velocity_cutoff`` if given.
        theta, dtheta : array_like, shape (N, nj) or (N,), optional
            Motor angle [rad or deg] and velocity [rad/s or deg/s], link side.
        tau_J, tau_m : array_like, shape (N, nj) or (N,), optional
            Joint torque as the robot reports it and motor torque [N m].
        q_ref, dq_ref, ddq_ref : array_like, shape (N, nj) or (N,), optional
            The controller's reference [rad, rad/s, rad/s^2, or the same in deg].
        stiffness_level : int, sequence of nj ints, or array_like of shape (N, nj), optional
            Stiffness level (1..`N_LEVELS`): one for every sample and joint,
            one per joint (a 1-D sequence of length nj is always read so), or
            per sample and joint; shape (N,) only for a single-joint robot.
        label : array_like of 0/1 or bool, shape (N,), optional
            Ground-truth collision label (1 during a collision).
        valid : array_like of 0/1 or bool, shape (N,), optional
            False for a dropped sample (its values repeat the last received ones).
        tau_ext : array_like, shape (N, nj) or (N,), optional
            True external joint torque [N m] (ground truth, when known).
        payload_mass : float or array_like, shape (N,), optional
            The payload the robot declares [kg] (one for the whole log, or per sample).
        payload_com : array_like, shape (3,) or (N, 3), optional
            Its centre of mass [m] in the last link's frame (required with
            ``payload_mass``; a mass without it raises `SignalError`).
        payload_mass_true, payload_com_true : float or array_like, optional
            The true payload, where known (ground truth: a weighed load, a
            simulation), in the same forms; both or neither.
        extras : dict of str -> array_like of shape (N,) or (N, nj), optional
            Other named signals, stored as given (no unit conversion).
        meta : dict, optional
            JSON-serialisable description; ``source_units`` and ``dq_source``
            are added unless present.
        units : {"rad", "deg"}
            Unit of the angular signals (``q, dq, theta, dtheta, q_ref,
            dq_ref, ddq_ref``); degrees are converted to radians.
        velocity_cutoff : float, optional
            Low-pass cut-off of the derived ``dq`` [Hz] (only when ``dq`` is absent).
        step_tolerance : float
            Largest relative deviation of a time step from ``1 / fs`` (default `STEP_TOL`).

        Returns
        -------
        Recording
            In SI units, validated.

        Raises
        ------
        ConfigError
            ``units`` not one of `ANGLE_UNITS`, a bad ``step_tolerance`` or
            ``velocity_cutoff``, ``velocity_cutoff`` with a given ``dq``, ``meta``
            or ``extras`` not a dict.
        DimensionError
            An array of the wrong shape (the expected one is named) or ragged.
        SignalError
            Non-numeric values, a label or ``valid`` not 0/1 (the values are named).
        TimeAxisError
            Neither ``t`` nor ``fs``, ``t`` not strictly increasing or not
            uniform within ``step_tolerance``, ``t`` and ``fs`` disagreeing.
        NonFiniteError
            NaN or infinite values (sample and joint named).
        StiffnessLevelError
            A level outside 1..`N_LEVELS`.

        Examples
        --------
        >>> import numpy as np
        >>> t = np.arange(2000) / 1000.0
        >>> rec = Recording.from_arrays(np.c_[30 * np.sin(t), 20 * np.cos(t)], fs=1000.0,
        ...                             tau_J=np.zeros((2000, 2)), stiffness_level=4, units="deg")
        >>> rec.n_joints, rec.fs, rec.stiffness_level.shape
        (2, 1000.0, (2000, 2))
        """
        if not isinstance(units, str) or units not in ANGLE_UNITS:
            raise ConfigError(f"units: expected one of {list(ANGLE_UNITS)} (the unit of the angular signals "
                              f"{list(_ANGULAR_FIELDS)}), got {units!r}")
        try:
            tol = float(step_tolerance)
        except (TypeError, ValueError):
            tol = float("nan")
        if not (np.isfinite(tol) and tol > 0):
            raise ConfigError(f"step_tolerance: expected a positive share of the step 1 / fs, got {step_tolerance!r}")
        if meta is not None and not isinstance(meta, dict):
            raise ConfigError(f"meta: expected a dict, got {type(meta).__name__}")
        if extras is not None and not isinstance(extras, dict):
            raise ConfigError(f"extras: expected a dict of named arrays, got {type(extras).__name__}")
        if velocity_cutoff is not None:
            if dq is not None:
                raise ConfigError("velocity_cutoff: applies to the derived dq only; dq was given")
            velocity_alpha(velocity_cutoff, 1.0)
        qa = _numbers("q", q)
        if qa.ndim == 1:
            qa = qa[:, None]
        if qa.ndim != 2 or qa.shape[1] == 0:
            raise DimensionError(f"q: expected shape (N, nj), or (N,) for one joint, got {qa.shape}")
        n, nj = qa.shape
        if n == 0:
            raise DimensionError("q: expected at least one sample, got shape (0, nj)")
        t_arr, fs_ = _time_axis(t, fs, n, tol)
        scale = np.pi / 180.0 if units == "deg" else 1.0
        sig: dict[str, Any] = {"q": qa}
        given = {"dq": dq, "theta": theta, "dtheta": dtheta, "tau_J": tau_J, "tau_m": tau_m, "q_ref": q_ref,
                 "dq_ref": dq_ref, "ddq_ref": ddq_ref, "tau_ext": tau_ext}
        for name, v in given.items():
            if v is not None:
                sig[name] = _joint_signal(name, v, n, nj)
        for name in _ANGULAR_FIELDS:
            if name in sig and scale != 1.0:
                sig[name] = sig[name] * scale
        ok = None if valid is None else _binary("valid", valid, n,
                                                "booleans (1 for a received sample, 0 for a dropped one)")
        pay: dict[str, Any] = {}
        given_pay = {"payload_mass": payload_mass, "payload_com": payload_com,
                     "payload_mass_true": payload_mass_true, "payload_com_true": payload_com_true}
        for mass_name, com_name in PAYLOAD_FIELDS:
            mass, com = given_pay[mass_name], given_pay[com_name]
            if mass is None and com is None:
                continue
            if mass is None or com is None:
                raise SignalError(f"{mass_name} and {com_name}: expected both (a payload is its mass and its "
                                  "centre of mass), got only one")
            pm, pc = _numbers(mass_name, mass), _numbers(com_name, com)
            if pm.ndim == 0:
                pm = np.full(n, float(pm))
            if pc.shape == (3,):
                pc = np.broadcast_to(pc, (n, 3)).copy()
            pay.update({mass_name: pm, com_name: pc})
        if dq is None:
            check_joint_array("q", sig["q"], n, nj)  # the velocity of a NaN would hide where it came from
            sig["dq"] = causal_velocity(sig["q"], fs_, velocity_cutoff, valid=ok)
        meta_ = dict(meta or {})
        meta_.setdefault("source_units", units)
        meta_.setdefault("dq_source", "given" if dq is not None else "backward difference" + (
            "" if velocity_cutoff is None else f", low-pass {float(velocity_cutoff):g} Hz"))
        return cls(
            t=t_arr,
            stiffness_level=_level_array(stiffness_level, n, nj),
            label=None if label is None else _binary("label", label, n, "0 or 1 (or booleans)").astype(np.int8),
            valid=ok,
            extras=dict(extras or {}),
            meta=meta_,
            fs=fs_,
            **pay,
            **sig,
        )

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
        """The measured signals at index ``k`` as a `Sample`; ``truth=True`` adds the true ``tau_ext`` and the
        true payload (``payload_mass_true``, ``payload_com_true``) where the recording carries them."""
        kw = {}
        for name in MEASURED_JOINT_FIELDS:
            v = getattr(self, name)
            kw[name] = None if v is None else v[k]
        lv = None if self.stiffness_level is None else self.stiffness_level[k]
        ex = {key: val[k] for key, val in self.extras.items()}
        te = self.tau_ext[k] if truth and self.tau_ext is not None else None
        ok = True if self.valid is None else bool(self.valid[k])
        pm = None if self.payload_mass is None else float(self.payload_mass[k])
        pc = None if self.payload_com is None else self.payload_com[k]
        if truth and self.payload_mass_true is not None:
            kw["payload_mass_true"] = float(self.payload_mass_true[k])
            kw["payload_com_true"] = self.payload_com_true[k]
        return Sample(t=float(self.t[k]), stiffness_level=lv, extras=ex, tau_ext=te, valid=ok, payload_mass=pm,
                      payload_com=pc, **kw)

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
