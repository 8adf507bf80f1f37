"""Loader of the real collision stream of a 6-DoF Doosan collaborative arm.

The recording (``test_stream.csv.gz`` and its ``README.md``, kept outside the
repository because its source carries no licence) is one continuous stream at
100 Hz: six joints, motor-current torque ``tau_cmd``, the controller's model
torque ``tau_dyn``, joint positions and velocities in degrees, the desired
ones, and a collision label. There is no joint torque sensor.

`load_doosan` turns it into one `Recording` (SI units):

====================  =========================  ====================================
CSV columns (j=1..6)  Recording field            conversion
====================  =========================  ====================================
``tau_cmd{j}``        ``tau_m``                  as logged (motor current x constant)
``q{j}``              ``q``                      degrees -> radians
``qdot{j}``           ``dq``                     deg/s -> rad/s
``qdes{j}``           ``q_ref``                  degrees -> radians
``qdotdes{j}``        ``dq_ref``                 deg/s -> rad/s
``tau_dyn{j}``        ``extras["tau_dyn"]``      as logged (the controller's own scale)
``label_collision``   ``label``                  0/1 (``label_free`` must be its complement)
====================  =========================  ====================================

``t = k / 100`` s; ``tau_J``, ``theta`` and ``stiffness_level`` are None.

**Drives off.** Where the log holds exactly zero torque (motor current) on all
six joints for at least `DRIVES_OFF_MIN_S` (the published file has one
such stretch in each part: 23.0 s in the training part, 10.7 s in the
evaluation part), the robot reports no motion at all; those samples are
marked ``Recording.valid = False`` (``meta["drives_off_samples"]`` counts
them). A detector's stream holds its state there; the studies raise no alarm
there and do not count that time as motion.

`split_doosan` applies the README's split for honest evaluation: tune and
train on the first 30 % of the rows, report on the last 70 %. A collision
event that straddles the boundary belongs to neither part: the training part
ends at the event's onset and the evaluation part starts at the event's end,
so the rows of that event are in neither recording (no label, no metric, no
training sample comes from it). With the published file the boundary is row
45300, one event (rows 45293-45369) straddles it, and the evaluation part
holds 217 events.

This module uses only numpy and the standard library. Loading the 151,001 x
38 file takes about half a second; ``cache_dir`` keeps a binary copy keyed
by the file's sha256 for later calls (give a folder outside the repository).
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataFileError, SignalError
from ..events import event_runs
from ..fileio import atomic_write
from ..recording import Recording

__all__ = [
    "DOOSAN_FS",
    "DOOSAN_JOINTS",
    "DOOSAN_FILE",
    "TRAIN_FRACTION",
    "DRIVES_OFF_MIN_S",
    "drives_off",
    "REQUIRED_COLUMNS",
    "DoosanSplit",
    "load_doosan",
    "split_doosan",
    "load_doosan_split",
]

#: sampling rate of the stream [Hz]
DOOSAN_FS = 100.0
#: number of joints
DOOSAN_JOINTS = 6
#: file name inside the dataset folder
DOOSAN_FILE = "test_stream.csv.gz"
#: the README's split: the first 30 % of rows for tuning and training
TRAIN_FRACTION = 0.3
#: all logged torques exactly zero for at least this long [s]: the drives are off
DRIVES_OFF_MIN_S = 0.5

_PER_JOINT = ("tau_cmd", "q", "qdot", "qdes", "qdotdes", "tau_dyn")
REQUIRED_COLUMNS = tuple(f"{s}{j}" for j in range(1, DOOSAN_JOINTS + 1) for s in _PER_JOINT) + (
    "label_collision",
    "label_free",
)
_CACHE_VERSION = 1


def _resolve(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.is_dir():
        p = p / DOOSAN_FILE
    if not p.is_file():
        raise DataFileError(
            f"{p}: no such file; expected the Doosan stream {DOOSAN_FILE} (or the folder holding it)"
        )
    return p


def _read_csv(p: Path, raw: bytes) -> tuple[list[str], np.ndarray]:
    """Parse the gzip-compressed CSV bytes into (header, array (N, ncol))."""
    try:
        text = gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else None
    except (EOFError, OSError, zlib.error) as exc:
        raise DataFileError(f"{p}: not a readable gzip file (truncated or corrupted?): {exc}") from exc
    if text is None:
        raise DataFileError(f"{p}: expected a gzip-compressed CSV file, got no gzip header")
    try:
        s = text.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{p}: expected UTF-8 CSV text: {exc}") from exc
    head, sep, body = s.partition("\n")
    header = [h.strip() for h in head.strip().split(",")]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise DataFileError(f"{p}: expected columns {list(REQUIRED_COLUMNS)}; missing {missing}")
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise DataFileError(f"{p}: duplicate columns {dup}")
    if not body.strip():
        raise DataFileError(f"{p}: header present but no data rows")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise DataFileError(f"{p}: malformed data row (truncated or corrupted?): {exc}") from exc
    if data.shape[1] != len(header):
        raise DataFileError(f"{p}: expected {len(header)} values per row, got {data.shape[1]}")
    return header, data


def _load_table(p: Path, cache_dir: str | os.PathLike | None) -> tuple[list[str], np.ndarray, str]:
    raw = p.read_bytes()
    digest = hashlib.sha256(raw).hexdigest()
    cache = None if cache_dir is None else Path(cache_dir) / f"doosan-{digest[:16]}-v{_CACHE_VERSION}.npz"
    if cache is not None and cache.is_file():
        try:
            with np.load(cache, allow_pickle=False) as z:
                header = json.loads(bytes(z["header"]).decode("utf-8"))
                data = z["data"]
            if data.ndim == 2 and data.shape[1] == len(header):
                return header, data, digest
        except (OSError, ValueError, KeyError, EOFError):
            pass  # an unreadable cache is rebuilt from the CSV
    header, data = _read_csv(p, raw)
    if cache is not None:
        hdr = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
        atomic_write(cache, lambda fh: np.savez(fh, header=hdr, data=data))
    return header, data, digest


def load_doosan(path: str | os.PathLike, cache_dir: str | os.PathLike | None = None) -> Recording:
    """Load the whole Doosan stream as one `Recording`.

    Parameters
    ----------
    path : path-like
        ``test_stream.csv.gz`` or the folder holding it.
    cache_dir : path-like, optional
        Folder for a binary copy (keyed by the file's sha256) that later calls
        read instead of the CSV. Keep it outside the repository.

    Returns
    -------
    Recording
        ``fs = 100``, six joints; ``q, dq, q_ref, dq_ref`` [rad, rad/s],
        ``tau_m`` (= ``tau_cmd``), ``extras["tau_dyn"]``, ``label``;
        ``meta`` has ``name``, ``split = "all"``, ``level = None``,
        ``source_sha256``, ``n_events``.

    Raises
    ------
    DataFileError
        File missing, not gzip, truncated or corrupted, a column missing, a
        malformed row, a non-finite value (row and column named), a label not
        0/1, or ``label_free`` not the complement of ``label_collision``.
    """
    p = _resolve(path)
    header, data, digest = _load_table(p, cache_dir)
    col = {h: i for i, h in enumerate(header)}
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataFileError(
            f"{p}: expected finite values, got {data[r, c]} in column {header[c]!r} at data row {r + 1}"
        )

    def block(prefix: str) -> np.ndarray:
        return data[:, [col[f"{prefix}{j}"] for j in range(1, DOOSAN_JOINTS + 1)]]

    lab = data[:, col["label_collision"]]
    free = data[:, col["label_free"]]
    for name, v in (("label_collision", lab), ("label_free", free)):
        nb = (v != 0) & (v != 1)
        if nb.any():
            r = int(np.argmax(nb))
            raise DataFileError(f"{p}: column {name!r}: expected 0 or 1, got {v[r]} at data row {r + 1}")
    mismatch = lab + free != 1
    if mismatch.any():
        r = int(np.argmax(mismatch))
        raise DataFileError(
            f"{p}: expected label_free = 1 - label_collision, got {free[r]} and {lab[r]} at data row {r + 1}"
        )
    n = data.shape[0]
    deg = np.pi / 180.0
    off = drives_off(block("tau_cmd"), DOOSAN_FS)
    rec = Recording(
        t=np.arange(n, dtype=np.float64) / DOOSAN_FS,
        q=block("q") * deg,
        dq=block("qdot") * deg,
        q_ref=block("qdes") * deg,
        dq_ref=block("qdotdes") * deg,
        tau_m=block("tau_cmd"),
        extras={"tau_dyn": block("tau_dyn")},
        label=lab.astype(np.int8),
        valid=~off if off.any() else None,
        meta={
            "name": "doosan-6dof",
            "drives_off_samples": int(off.sum()),
            "split": "all",
            "level": None,
            "robot": "Doosan 6-DoF collaborative arm (real)",
            "source": p.name,
            "source_sha256": digest,
            "units": {"q": "rad", "dq": "rad/s", "tau_m": "as logged", "tau_dyn": "as logged"},
        },
        fs=DOOSAN_FS,
    )
    rec.meta["n_events"] = rec.n_events
    return rec


def drives_off(tau: np.ndarray, fs: float, min_s: float = DRIVES_OFF_MIN_S) -> np.ndarray:
    """True where every joint's logged torque is exactly zero for at least ``min_s`` [s], shape (N,).

    A motor current of exactly zero on all joints at once does not happen in
    motion (the arm holds itself against gravity): the drives are off.

    Parameters
    ----------
    tau : ndarray, shape (N, nj)
        The logged motor torques (or currents).
    fs : float
        Sampling rate [Hz].
    min_s : float
        The shortest stretch of exact zeros counted [s].

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    zero = np.all(tau == 0.0, axis=1)
    out = np.zeros(zero.shape[0], dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], zero.astype(np.int8), [0]])))
    k = int(np.ceil(min_s * fs))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a >= k:
            out[a:b] = True
    return out


@dataclass
class DoosanSplit:
    """The README's split of the Doosan stream.

    Parameters
    ----------
    train : Recording
        Rows ``[0, train_stop)``: tune and train only on this part.
    eval : Recording
        Rows ``[eval_start, N)``: report only on this part.
    boundary : int
        ``floor(train_fraction * N)``, the nominal split row.
    train_stop, eval_start : int
        Actual limits; they differ from ``boundary`` only when an event
        straddles it (then ``train_stop`` is its onset, ``eval_start`` its end).
    dropped_events : list of (int, int)
        ``(onset, end)`` rows of the straddling events, in neither part.
    """

    train: Recording
    eval: Recording
    boundary: int
    train_stop: int
    eval_start: int
    dropped_events: list

    @property
    def n_train_events(self) -> int:
        return self.train.n_events

    @property
    def n_eval_events(self) -> int:
        return self.eval.n_events


def split_doosan(rec: Recording, train_fraction: float = TRAIN_FRACTION) -> DoosanSplit:
    """Split a stream into its training head and evaluation tail (see the module docstring).

    Parameters
    ----------
    rec : Recording
        The whole stream (`load_doosan`); any recording with a label works.
    train_fraction : float
        Fraction of the rows (by time) for training, 0 < f < 1 (default 0.3).

    Returns
    -------
    DoosanSplit
    """
    if not (isinstance(train_fraction, (int, float)) and 0.0 < float(train_fraction) < 1.0):
        raise ConfigError(f"train_fraction: expected a number in (0, 1), got {train_fraction!r}")
    if rec.label is None:
        raise SignalError(f"recording {rec.meta.get('name', '?')!r}: expected a collision label to split on")
    n = rec.n_samples
    b = int(np.floor(float(train_fraction) * n))
    on, off = event_runs(rec.label)
    straddle = (on < b) & (off > b)
    dropped = [(int(s), int(e)) for s, e in zip(on[straddle], off[straddle])]
    train_stop = min([b] + [s for s, _ in dropped])
    eval_start = max([b] + [e for _, e in dropped])
    if train_stop <= 0 or eval_start >= n:
        raise ConfigError(f"train_fraction {train_fraction}: the split at row {b} of {n} leaves an empty part")
    train = rec.slice(0, train_stop)
    ev = rec.slice(eval_start, n)
    for part, name in ((train, "train"), (ev, "eval")):
        part.meta.update(split=name, n_events=part.n_events, train_fraction=float(train_fraction),
                         boundary=b, dropped_events=[list(x) for x in dropped],
                         drives_off_samples=0 if part.valid is None else int(np.count_nonzero(~part.valid)))
    return DoosanSplit(train=train, eval=ev, boundary=b, train_stop=train_stop, eval_start=eval_start,
                       dropped_events=dropped)


def load_doosan_split(
    path: str | os.PathLike,
    train_fraction: float = TRAIN_FRACTION,
    cache_dir: str | os.PathLike | None = None,
) -> DoosanSplit:
    """`load_doosan` then `split_doosan`.

    Parameters
    ----------
    path : str or os.PathLike
        The stream (``test_stream.csv.gz``) or the folder holding it.
    train_fraction : float
        Share of the rows before the nominal split.
    cache_dir : str or os.PathLike, optional
        Where `load_doosan` caches the parsed stream.

    Returns
    -------
    DoosanSplit
    """
    return split_doosan(load_doosan(path, cache_dir=cache_dir), train_fraction)
