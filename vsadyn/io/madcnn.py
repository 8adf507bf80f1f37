"""Loader of the MAD-CNN authors' DVSA recordings (MATLAB ``.mat`` files, 1 kHz, two joints).

The authors of MAD-CNN (Niu et al.; code DOI 10.5281/zenodo.15517002) keep
their recordings as MATLAB files in a folder ``signal/``, one variable
``Expri_Data`` per file, one row per sample at 1 kHz. The columns, as their
``Data_process.py`` reads them:

==========  ==================================  ==========================  ====================
column      content                             Recording field             conversion
==========  ==================================  ==========================  ====================
0, 1        joint torque, joints 1 and 2        ``tau_J``                   as logged (N m)
2, 3        link position, joints 1 and 2       ``q``                       ``units`` -> rad
4, 5        not documented by the authors       ``extras["col4"/"col5"]``   as logged
6, 7        link reference position             ``q_ref``                   ``units`` -> rad
8           collision label (limit switch)      ``label``                   must be 0 or 1
==========  ==================================  ==========================  ====================

Columns after 8, if any, are not read (``meta["n_columns"]`` counts them all).

Derived signals, all **causal** (sample k uses samples 0..k only):

- ``dq``: `vsadyn.recording.causal_velocity` of ``q``: the backward
  difference ``(q_k - q_{k-1}) fs`` (0 at the first sample), low-passed when
  ``velocity_cutoff`` is given (the simulated robot's sensor filter). The
  authors' centred Savitzky-Golay derivative looks 10 samples ahead and is not
  used (``learned`` reproduces it with ``paper_faithful=True``);
- ``dq_ref``, ``ddq_ref``: backward differences of ``q_ref`` and of ``dq_ref``
  (0 at the first sample), the rule of `observers.with_reference_acceleration`;
- ``t = k / 1000`` s; ``stiffness_level`` constant, from the file name.

**Units.** Neither the paper nor the authors' code states the unit of the
positions. The default ``units="rad"`` rests on the paper's joint-space
constraint (its equation for the constrained ``theta_2``, written with ``pi``
and the margin ``theta_m`` in radians) and on the authors' code, which uses
the columns as they are. In radians no joint of the paper's arm leaves
``[-2 pi, 2 pi]``; a file whose positions do is refused with a hint to pass
``units="deg"``, so a wrong guess cannot pass silently. Torques are taken as
N m; columns 4-5 stay as logged.

**Stiffness levels.** The paper numbers the DVSA's four levels 1..4, level 4
the stiffest ("the highest stiffness level (level 4)"), level 1 reserved for
the post-collision reaction and never recorded. A name's ``<word>_stiff``
gives the level: ``highest`` -> 4, ``3rd`` -> 3, ``2nd`` -> 2 (also ``4th``
-> 4, ``1st`` and ``lowest`` -> 1). ``level=`` overrides the name; a name and
a ``level=`` that disagree are refused.

**The protocol** (`madcnn_protocol`, paper Table 1 and the authors' ``main.py``):

===========================================================  ===================  =====
file (``.mat``)                                              split                level
===========================================================  ===================  =====
``Training_collision_1st_link_highest_stiff_no_load_5mins``  ``train_collision``  4
``Training_collision_2nd_link_highest_stiff_no_load_2mins``  ``train_collision``  4
``Training_Free_motion_highest_stiff_no_load_5mins``         ``train_free``       4
``Testing_5mins_C{1,2}_no_load_{L}_stiff_clear_label``       ``test_collision``   4, 3, 2
``Testing_freemotion_{L}_stiff_no_load_15mins``              ``test_free``        4, 3, 2
``Collision_1st_link_highest_stiff_no_load_5mins``           ``extra_collision``  4
===========================================================  ===================  =====

with ``L`` in ``highest, 3rd, 2nd``. ``train_collision`` holds the first
``train_minutes`` (2) of each training collision file: the paper trains on
"four minutes" of level-4 collisions, the authors' code on the first 2 min of
the link-1 file and the whole 2-min link-2 file (the cut is at a sample, as
theirs; an event it splits keeps its first part). ``train_free`` is not used
by the authors (their detectors are learned); here it is the model-based
detectors' identification and tuning data (the paper's protocol for them).
``extra_collision`` appears neither in the paper's Table 1 nor in the
authors' code: it is optional, never used for training or testing here, and
listed so that a caller can look at it.

The authors' reader drops the last row of each file (``data[start:-1]``); this
loader keeps every row.

Uses numpy and scipy only.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.io import loadmat, whosmat
from scipy.io.matlab import MatReadError, matfile_version

from ..errors import (
    ConfigError,
    DataFileError,
    DimensionError,
    NonFiniteError,
    SignalError,
    StiffnessLevelError,
)
from ..events import event_runs
from ..recording import N_LEVELS, Recording, causal_velocity, check_levels, velocity_alpha

__all__ = [
    "MADCNN_FS",
    "MADCNN_VARIABLE",
    "MADCNN_COLUMNS",
    "MADCNN_SPLITS",
    "MADCNN_FILES",
    "MADCNN_OPTIONAL_FILES",
    "LEVEL_WORDS",
    "UNITS",
    "MadcnnData",
    "parse_madcnn_name",
    "load_madcnn_file",
    "madcnn_protocol",
]

#: sampling rate of the recordings [Hz]
MADCNN_FS = 1000.0
#: the MATLAB variable holding the samples
MADCNN_VARIABLE = "Expri_Data"
#: column indices of ``Expri_Data`` (0-based), per the authors' ``Data_process.py``
MADCNN_COLUMNS = {"tau_J": (0, 1), "q": (2, 3), "col4": (4,), "col5": (5,), "q_ref": (6, 7), "label": (8,)}
_N_COLUMNS = 9
_COLUMN_NAMES = ("tau_J joint 1", "tau_J joint 2", "q joint 1", "q joint 2", "col4 (undocumented)",
                 "col5 (undocumented)", "q_ref joint 1", "q_ref joint 2", "collision label")
#: the protocol's splits (those of `vsadyn.dataset.SPLITS` it uses, and the authors' extra file)
MADCNN_SPLITS = ("train_collision", "train_free", "test_collision", "test_free", "extra_collision")
#: the word before ``_stiff`` in a file name -> stiffness level (the paper's numbering, 4 the stiffest)
LEVEL_WORDS = {"highest": 4, "4th": 4, "3rd": 3, "2nd": 2, "1st": 1, "lowest": 1}
#: accepted position units and their factor to radians
UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
#: in radians no joint of the paper's arm leaves [-2 pi, 2 pi] (its constrained joint space)
_MAX_ABS_RAD = 2.0 * math.pi

_WORDS = {4: "highest", 3: "3rd", 2: "2nd"}
#: the files of the protocol: (stem, split, level, collided link 0-based or None), in protocol order
MADCNN_FILES: tuple[tuple[str, str, int, int | None], ...] = (
    ("Training_collision_1st_link_highest_stiff_no_load_5mins", "train_collision", 4, 0),
    ("Training_collision_2nd_link_highest_stiff_no_load_2mins", "train_collision", 4, 1),
    ("Training_Free_motion_highest_stiff_no_load_5mins", "train_free", 4, None),
) + tuple(
    (f"Testing_5mins_C{c}_no_load_{_WORDS[lv]}_stiff_clear_label", "test_collision", lv, c - 1)
    for lv in (4, 3, 2) for c in (1, 2)
) + tuple(
    (f"Testing_freemotion_{_WORDS[lv]}_stiff_no_load_15mins", "test_free", lv, None) for lv in (4, 3, 2)
)
#: files of the authors' folder outside the protocol: loaded when present, never required
MADCNN_OPTIONAL_FILES: tuple[tuple[str, str, int, int | None], ...] = (
    ("Collision_1st_link_highest_stiff_no_load_5mins", "extra_collision", 4, 0),
)

_LEVEL_RE = re.compile(r"(?:^|_)([a-z0-9]+)_stiff(?=_|$)")
_LINK_RE = re.compile(r"(?:^|_)(?:(1st|2nd)_link|c([12]))(?=_|$)")


def _stem(name: str) -> str:
    """The file name without a ``.mat`` suffix (any case)."""
    return name[:-4] if name.lower().endswith(".mat") else name


def _parse_name(name: str) -> tuple[dict[str, Any], str | None]:
    """`parse_madcnn_name`'s answer, and the message of its level error (None when the level is readable)."""
    stem = _stem(Path(name).name)
    low = stem.lower()
    words = _LEVEL_RE.findall(low)
    bad = [w for w in words if w not in LEVEL_WORDS]
    levels = sorted({LEVEL_WORDS[w] for w in words if w in LEVEL_WORDS})
    problem = None
    if bad:
        problem = (f"{stem}: unknown stiffness level {bad[0]!r} in the name; expected one of {list(LEVEL_WORDS)} "
                   "before '_stiff' (or pass level=)")
    elif len(levels) > 1:
        problem = f"{stem}: the name names several stiffness levels {levels}; pass level="
    free = "free" in low
    if low.startswith("training_collision"):
        split = "train_collision"
    elif low.startswith("training_free"):
        split = "train_free"
    elif low.startswith("testing"):
        split = "test_free" if free else "test_collision"
    elif low.startswith("collision"):
        split = "extra_collision"
    else:
        split = None
    m = _LINK_RE.search(low)
    link = None if m is None or free else (0 if (m.group(1) == "1st" or m.group(2) == "1") else 1)
    level = levels[0] if len(levels) == 1 and problem is None else None
    return {"name": stem, "split": split, "level": level, "link": link, "free": free}, problem


def parse_madcnn_name(name: str) -> dict[str, Any]:
    """What a file name of the authors' folder says: split, stiffness level, collided link.

    Parameters
    ----------
    name : str
        A file name or path, with or without ``.mat``, any case.

    Returns
    -------
    dict
        ``name`` (the stem), ``split`` (one of `MADCNN_SPLITS`, or None for a
        name outside the authors' scheme), ``level`` (int 1..4, or None when
        the name has no ``<word>_stiff``), ``link`` (0-based link the operator
        hit, or None), ``free`` (True for a free-motion file).

    Raises
    ------
    StiffnessLevelError
        The word before ``_stiff`` is not one of `LEVEL_WORDS`, or the name
        names two different levels.
    """
    info, problem = _parse_name(name)
    if problem is not None:
        raise StiffnessLevelError(problem)
    return info


def _where(k: int) -> str:
    return f"sample {k} (MATLAB row {k + 1})"


def _read_expri_data(p: Path) -> tuple[np.ndarray, bytes]:
    """``Expri_Data`` of the file as float64 (N, ncol), and the file's bytes' sha256 digest."""
    if not p.is_file():
        raise DataFileError(f"{p}: no such file; expected a MATLAB .mat file holding {MADCNN_VARIABLE!r}")
    size = p.stat().st_size
    if size == 0:
        raise DataFileError(f"{p}: empty file (0 bytes); expected a MATLAB .mat file holding {MADCNN_VARIABLE!r}")
    try:
        major, _ = matfile_version(str(p), appendmat=False)
    except (MatReadError, ValueError, TypeError, OSError, IndexError) as exc:
        raise DataFileError(f"{p}: not a readable MATLAB .mat file (truncated or corrupted?): {exc}") from exc
    if major == 2:
        raise DataFileError(
            f"{p}: a MATLAB v7.3 (HDF5) file, which scipy.io.loadmat cannot read; convert it to v7 in MATLAB or "
            f"Octave: load('{p.name}'); save('{p.name}', '{MADCNN_VARIABLE}', '-v7')"
        )
    try:
        content = loadmat(str(p), appendmat=False, variable_names=[MADCNN_VARIABLE])
    except (MatReadError, ValueError, TypeError, OSError, EOFError, IndexError, KeyError, OverflowError,
            MemoryError, NotImplementedError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{p}: not a readable MATLAB .mat file (truncated or corrupted?): {exc}") from exc
    if MADCNN_VARIABLE not in content:
        try:
            found = [w[0] for w in whosmat(str(p), appendmat=False)]
        except (MatReadError, ValueError, TypeError, OSError, EOFError, IndexError):
            found = sorted(k for k in content if not k.startswith("__"))
        raise DataFileError(f"{p}: expected the variable {MADCNN_VARIABLE!r}, found {found}")
    raw = content[MADCNN_VARIABLE]
    if not isinstance(raw, np.ndarray) or raw.dtype.kind not in "biuf":
        kind = f"a {type(raw).__name__}" if not isinstance(raw, np.ndarray) else f"an array of dtype {raw.dtype}"
        raise DataFileError(f"{p}: {MADCNN_VARIABLE}: expected a real numeric matrix, got {kind}")
    if raw.ndim != 2:
        raise DimensionError(f"{p}: {MADCNN_VARIABLE}: expected a matrix of shape (N, >= {_N_COLUMNS}), "
                             f"got shape {raw.shape}")
    if raw.size == 0:
        raise DataFileError(f"{p}: {MADCNN_VARIABLE} holds no samples (shape {raw.shape})")
    n, ncol = raw.shape
    if n < ncol:
        raise DimensionError(
            f"{p}: {MADCNN_VARIABLE}: expected one row per sample, shape (N, >= {_N_COLUMNS}) with N > columns, got "
            f"{raw.shape}; if the file is transposed, save {MADCNN_VARIABLE}.' (transposing is not guessed)"
        )
    if ncol < _N_COLUMNS:
        raise DimensionError(f"{p}: {MADCNN_VARIABLE}: expected at least {_N_COLUMNS} columns (torques 0-1, "
                             f"positions 2-3, 4-5, references 6-7, label 8), got shape {raw.shape}")
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    return np.asarray(raw, dtype=np.float64), digest


def load_madcnn_file(
    path: str | os.PathLike,
    *,
    level: int | None = None,
    units: str = "rad",
    velocity_cutoff: float | None = None,
) -> Recording:
    """Load one of the authors' ``.mat`` files as a `Recording` (see the module docstring).

    Parameters
    ----------
    path : path-like
        The ``.mat`` file (MATLAB v4 to v7.2, what `scipy.io.loadmat` reads).
    level : int, optional
        Stiffness level 1..4 of both joints; default: from the name's
        ``<word>_stiff`` (`LEVEL_WORDS`). Given, it stands for a name whose
        level cannot be read; it must agree with a name whose level can.
    units : {"rad", "deg"}
        Unit of the position columns 2-3 and 6-7 (default ``"rad"``, see the
        module docstring); the recording is in radians either way.
    velocity_cutoff : float, optional
        Cut-off [Hz] of the first-order low-pass on the backward-difference
        velocity (`vsadyn.recording.causal_velocity`); ``None``: none.

    Returns
    -------
    Recording
        ``fs = 1000``, two joints: ``t`` [s], ``q``, ``dq``, ``q_ref``,
        ``dq_ref``, ``ddq_ref`` [rad, rad/s, rad/s^2], ``tau_J`` [N m],
        ``stiffness_level`` (N, 2), ``label`` (N,), ``extras["col4"]``,
        ``extras["col5"]`` (N,). ``meta``: ``name`` (the stem), ``file``,
        ``split``, ``level``, ``link`` (0-based link hit in a collision file,
        else None), ``free``, ``units``, ``velocity``, ``n_columns``,
        ``n_events``, ``source_sha256``.

    Raises
    ------
    DataFileError
        Missing, empty, truncated or corrupted file; a v7.3 (HDF5) file; no
        variable ``Expri_Data``; a variable that is not a real matrix.
    DimensionError
        Fewer than 9 columns, or fewer rows than columns (a transposed matrix is refused, not guessed).
    NonFiniteError
        NaN or inf in columns 0-8 (column and sample named).
    SignalError
        A label not 0/1; a free-motion file with collision events; positions
        beyond 2 pi with ``units="rad"`` (degrees?).
    StiffnessLevelError
        No level in the name and none given, an unknown level word, or ``level`` outside 1..4
        or different from the name's.
    ConfigError
        ``units`` not in `UNITS`, or ``velocity_cutoff`` not a positive number.
    """
    p = Path(path)
    if units not in UNITS:
        raise ConfigError(f"units: expected one of {list(UNITS)}, got {units!r}")
    velocity_alpha(velocity_cutoff, MADCNN_FS)
    info, problem = _parse_name(p.name)
    if problem is not None and level is None:
        raise StiffnessLevelError(problem)
    if level is not None:
        if isinstance(level, bool) or not isinstance(level, (int, np.integer)):
            raise StiffnessLevelError(f"level: expected an integer level 1..{N_LEVELS}, got {level!r}")
        lv = int(check_levels(level, N_LEVELS, "level"))
        if info["level"] is not None and info["level"] != lv:
            raise StiffnessLevelError(f"{p.name}: level={lv} but the name says level {info['level']}")
    elif info["level"] is None:
        raise StiffnessLevelError(
            f"{p.name}: cannot tell the stiffness level from the name (expected '<word>_stiff' with a word of "
            f"{list(LEVEL_WORDS)}); pass level="
        )
    else:
        lv = int(info["level"])
    data, digest = _read_expri_data(p)
    n, ncol = data.shape
    used = data[:, :_N_COLUMNS]
    bad = ~np.isfinite(used)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise NonFiniteError(f"{p}: expected finite values, got {used[k, c]} in column {c} "
                             f"({_COLUMN_NAMES[c]}) at {_where(int(k))}")
    lab = used[:, 8]
    nb = (lab != 0) & (lab != 1)
    if nb.any():
        k = int(np.argmax(nb))
        vals = np.unique(lab[nb])
        raise SignalError(f"{p}: column 8 (collision label): expected 0 or 1, got {vals[:5].tolist()}"
                          f"{' ...' if vals.size > 5 else ''} ({int(nb.sum())} samples, first at {_where(k)})")
    on, _ = event_runs(lab)
    if info["free"] and on.size:
        raise SignalError(f"{p}: a free-motion file, expected no collision label, got {on.size} events "
                          f"(first at {_where(int(on[0]))})")
    f = UNITS[units]
    q = used[:, 2:4] * f
    q_ref = used[:, 6:8] * f
    for name, x in (("q", q), ("q_ref", q_ref)):
        big = np.abs(x) > _MAX_ABS_RAD
        if big.any():
            k, j = np.argwhere(big)[0]
            hint = "are they in degrees? pass units='deg'" if units == "rad" else "check the units"
            raise SignalError(f"{p}: {name} joint {j + 1} reaches {x[k, j]:.4g} rad at {_where(int(k))}, beyond "
                              f"one turn (2 pi), which no joint of the paper's arm reaches; {hint}")
    fs = MADCNN_FS
    dq = causal_velocity(q, fs, cutoff=velocity_cutoff)
    dq_ref = causal_velocity(q_ref, fs)
    vname = "backward difference (q_k - q_{k-1}) fs" + (
        "" if velocity_cutoff is None else f", first-order low-pass at {float(velocity_cutoff):g} Hz")
    try:
        rec = Recording(
            t=np.arange(n, dtype=np.float64) / fs,
            q=q,
            dq=dq,
            tau_J=used[:, 0:2].copy(),
            q_ref=q_ref,
            dq_ref=dq_ref,
            ddq_ref=causal_velocity(dq_ref, fs),
            stiffness_level=np.full((n, 2), lv, dtype=np.int8),
            label=lab.astype(np.int8),
            extras={"col4": used[:, 4].copy(), "col5": used[:, 5].copy()},
            meta={
                "name": info["name"],
                "file": p.name,
                "split": info["split"],
                "level": lv,
                "link": info["link"],
                "free": bool(info["free"]),
                "robot": "two-link DVSA arm of the MAD-CNN authors (real)",
                "units": {"q": "rad", "q_ref": "rad", "dq": "rad/s", "tau_J": "N m (as logged)", "col4": "as logged",
                          "col5": "as logged", "file_positions": units},
                "velocity": vname,
                "n_columns": int(ncol),
                "source_sha256": digest,
            },
            fs=fs,
        )
    except (DimensionError, NonFiniteError) as exc:
        raise type(exc)(f"{p}: {exc}") from exc
    rec.meta["n_events"] = rec.n_events
    return rec


@dataclass
class MadcnnData:
    """The authors' folder matched to the protocol (`madcnn_protocol`); recordings load on `select`.

    Parameters
    ----------
    root : Path
        The folder the files were found in.
    files : dict split -> list of (Path, level, link)
        The protocol's files per split (`MADCNN_SPLITS`), in protocol order;
        ``extra_collision`` is empty when its optional file is absent.
    ignored : list of str
        ``.mat`` files of the folder outside the protocol (not read).
    train_minutes : float
        How much of each training collision file ``train_collision`` keeps [min].
    units : str
        Unit of the files' positions (`load_madcnn_file`).
    velocity_cutoff : float or None
        The velocity low-pass passed to `load_madcnn_file`.
    """

    root: Path
    files: dict[str, list[tuple[Path, int, int | None]]]
    ignored: list[str] = field(default_factory=list)
    train_minutes: float = 2.0
    units: str = "rad"
    velocity_cutoff: float | None = None

    def entries(self, split: str | None = None, level: int | None = None) -> list[tuple[str, Path, int, int | None]]:
        """``(split, path, level, link)`` of the files of a split (and level), in protocol order."""
        if split is not None and split not in MADCNN_SPLITS:
            raise ConfigError(f"split: expected one of {list(MADCNN_SPLITS)}, got {split!r}")
        if level is not None:
            level = int(check_levels(level, N_LEVELS, "level"))
        return [(s, path, lv, link) for s in MADCNN_SPLITS if split is None or s == split
                for path, lv, link in self.files.get(s, []) if level is None or lv == level]

    def select(self, split: str | None = None, level: int | None = None) -> list[Recording]:
        """The recordings of a split (and level), loaded and validated.

        ``train_collision`` recordings are the first `train_minutes` of their
        files (``meta["slice"]`` gives the rows kept, ``meta["train_minutes"]``
        the rule); the others are whole files. ``meta["split"]`` is the split.
        """
        out = []
        for s, path, lv, link in self.entries(split, level):
            rec = load_madcnn_file(path, level=lv, units=self.units, velocity_cutoff=self.velocity_cutoff)
            if s == "train_collision":
                stop = min(rec.n_samples, int(round(self.train_minutes * 60.0 * rec.fs)))
                rec = rec.slice(0, stop)
                rec.meta.update(train_minutes=float(self.train_minutes), n_events=rec.n_events)
            rec.meta.update(split=s, link=link)
            out.append(rec)
        return out

    def summary(self) -> list[dict[str, Any]]:
        """One row per file: ``split``, ``level``, ``link``, ``file``."""
        return [{"split": s, "level": lv, "link": link, "file": path.name} for s, path, lv, link in self.entries()]


def madcnn_protocol(
    root: str | os.PathLike,
    *,
    train_minutes: float = 2.0,
    units: str = "rad",
    velocity_cutoff: float | None = None,
) -> MadcnnData:
    """Match the authors' folder to the paper's protocol (the module docstring's table).

    Parameters
    ----------
    root : path-like
        The folder holding the ``.mat`` files, or a folder with a ``signal/``
        subfolder holding them (the authors' layout). Names match in any
        case, with or without ``.mat``.
    train_minutes : float
        Minutes kept from the start of each training collision file (2, the
        paper's and the authors' rule).
    units, velocity_cutoff
        Passed to `load_madcnn_file`.

    Returns
    -------
    MadcnnData
        Nothing is read yet: `MadcnnData.select` loads.

    Raises
    ------
    DataFileError
        ``root`` is not a folder; a protocol file is missing (the message lists
        the missing files and the ``.mat`` files found); two files match one name.
    ConfigError
        ``train_minutes`` not a positive number, ``units`` unknown, ``velocity_cutoff`` not a positive number.
    """
    if isinstance(train_minutes, bool) or not isinstance(train_minutes, (int, float)) or not (
            math.isfinite(train_minutes) and train_minutes > 0):
        raise ConfigError(f"train_minutes: expected a positive number of minutes, got {train_minutes!r}")
    if units not in UNITS:
        raise ConfigError(f"units: expected one of {list(UNITS)}, got {units!r}")
    velocity_alpha(velocity_cutoff, MADCNN_FS)
    base = Path(root)
    if not base.is_dir():
        raise DataFileError(f"{base}: no such folder; expected the folder of the MAD-CNN authors' .mat files")
    expected = {stem.lower(): (stem, split, lv, link) for stem, split, lv, link in MADCNN_FILES + MADCNN_OPTIONAL_FILES}

    def scan(folder: Path) -> dict[str, list[Path]]:
        found: dict[str, list[Path]] = {}
        for f in sorted(folder.iterdir()):
            if f.is_file():
                found.setdefault(_stem(f.name).lower(), []).append(f)
        return found

    found = scan(base)
    sub = base / "signal"
    if not any(k in expected for k in found) and sub.is_dir():
        base, found = sub, scan(sub)
    dup = {k: v for k, v in found.items() if k in expected and len(v) > 1}
    if dup:
        k, v = next(iter(dup.items()))
        raise DataFileError(f"{base}: several files match {expected[k][0]}: {[f.name for f in v]}; keep one")
    missing = [stem + ".mat" for stem, *_ in MADCNN_FILES if stem.lower() not in found]
    mats = sorted(f.name for v in found.values() for f in v if f.name.lower().endswith(".mat"))
    if missing:
        raise DataFileError(f"{base}: missing {len(missing)} of the {len(MADCNN_FILES)} protocol files: {missing}; "
                            f"found .mat files: {mats or 'none'}")
    files: dict[str, list[tuple[Path, int, int | None]]] = {s: [] for s in MADCNN_SPLITS}
    for stem, split, lv, link in MADCNN_FILES + MADCNN_OPTIONAL_FILES:
        if stem.lower() in found:
            files[split].append((found[stem.lower()][0], lv, link))
    ignored = [f for f in mats if _stem(f).lower() not in expected]
    return MadcnnData(root=base, files=files, ignored=ignored, train_minutes=float(train_minutes), units=units,
                      velocity_cutoff=velocity_cutoff)
