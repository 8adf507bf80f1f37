"""Tabular files (CSV, Parquet) to and from `Recording`: a user's own robot log.

`read_table` reads one file (one row per sample) into one `Recording` through
`Recording.from_arrays` (so a missing velocity is derived causally, degrees are
converted, and every check of that constructor applies). ``columns`` maps
the fields of the recording to the file's column names:

- a **per-sample** field (``t``, ``label``, ``valid``) takes one column name;
- a **per-joint** field (``q``, ``dq``, ``theta``, ``dtheta``, ``tau_J``,
  ``tau_m``, ``q_ref``, ``dq_ref``, ``ddq_ref``, ``tau_ext``,
  ``stiffness_level``) takes a list of column names, one per joint in joint
  order (joint 0, the base joint, first); every per-joint field has as many as
  ``q``. A single name is a single-joint robot;
- ``"extras"`` takes a dict of extra signal names, each to one column name
  (shape (N,)) or a list of them (shape (N, nj)).

``q`` is required; a field left out of ``columns`` is ``None`` (``dq``: derived
from ``q``); columns of the file that no field names are ignored. For example,
a log with columns ``time, q1, q2, tau1, tau2, contact`` (time in ms, angles in
degrees, a contact switch as the label)::

    from vsadyn.io import read_table

    rec = read_table("log.csv", {"t": "time", "q": ["q1", "q2"], "tau_J": ["tau1", "tau2"], "label": "contact"},
                     units="deg", time_unit="ms", stiffness_level=4)

There are no name patterns: build the lists in Python, e.g.
``[f"q{j}" for j in (1, 2)]``.

`write_table` writes a recording in the same form (atomically); without
``columns`` it uses `default_columns`: ``t``, ``label``, ``valid`` and
``<field>[<joint>]`` (``q[0]``, ``q[1]``, ``tau_J[0]``, ...), extras as
``extras.<name>`` or ``extras.<name>[<joint>]``. `read_table` without
``columns`` reads that layout back. Only the arrays are written: ``meta``,
and the simulator's ground truth other than ``label`` and ``tau_ext``
(``contact_*``, ``q_true``, ``dq_true``), are not.

Data rows are counted from 1, the header excluded (data row 1 is line 2 of a
CSV file). pandas (and pyarrow for Parquet) are imported only by these
functions: ``pip install 'vsa-collision[io]'``.
"""

from __future__ import annotations

import hashlib
import os
import warnings
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import (
    ConfigError,
    DataFileError,
    DimensionError,
    NonFiniteError,
    SignalError,
    StiffnessLevelError,
    TimeAxisError,
)
from ..fileio import atomic_write
from ..recording import ANGLE_UNITS, STEP_TOL, Recording

__all__ = ["FORMATS", "TIME_UNITS", "JOINT_FIELDS", "SAMPLE_FIELDS", "read_table", "write_table", "default_columns"]

#: the formats `read_table` and `write_table` know, by suffix or by ``fmt=``
FORMATS = ("csv", "parquet")
_SUFFIXES = {".csv": "csv", ".csv.gz": "csv", ".parquet": "parquet", ".pq": "parquet"}
#: units of a time column, as seconds per unit
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: fields that take one column per joint
JOINT_FIELDS = ("q", "dq", "theta", "dtheta", "tau_J", "tau_m", "q_ref", "dq_ref", "ddq_ref", "tau_ext",
                "stiffness_level")
#: fields that take one column
SAMPLE_FIELDS = ("t", "label", "valid")
_ANGULAR = ("q", "dq", "theta", "dtheta", "q_ref", "dq_ref", "ddq_ref")
_CONTENT_ERRORS = (DimensionError, NonFiniteError, TimeAxisError, StiffnessLevelError, SignalError)
_INSTALL = "pip install 'vsa-collision[io]'"


# ----------------------------------------------------------------------------- helpers
def _pandas(what: str) -> Any:
    try:
        import pandas as pd
    except ImportError as exc:
        raise ImportError(f"{what} needs pandas: {_INSTALL}") from exc
    return pd


def _pyarrow(what: str) -> Any:
    try:
        import pyarrow
    except ImportError as exc:
        raise ImportError(f"{what} of Parquet files needs pyarrow: {_INSTALL}") from exc
    return pyarrow


def _format(p: Path, fmt: str | None) -> str:
    if fmt is not None:
        if fmt not in FORMATS:
            raise ConfigError(f"{p}: fmt: expected one of {list(FORMATS)}, got {fmt!r}")
        return fmt
    name = p.name.lower()
    for suffix, f in _SUFFIXES.items():
        if name.endswith(suffix):
            return f
    raise ConfigError(f"{p}: cannot tell the format from the file name; expected a suffix among "
                      f"{list(_SUFFIXES)}, or pass fmt= one of {list(FORMATS)}")


def _check_units(p: Path, units: Any) -> None:
    if not isinstance(units, str) or units not in ANGLE_UNITS:
        raise ConfigError(f"{p}: units: expected one of {list(ANGLE_UNITS)} (the unit of the angular columns "
                          f"{list(_ANGULAR)}), got {units!r}")


def _names(p: Path, field: str, v: Any) -> list[str]:
    """A mapping entry as a list of column names (a single name for a single-joint robot)."""
    if isinstance(v, str):
        return [v]
    if isinstance(v, (list, tuple)) and v and all(isinstance(c, str) for c in v):
        return list(v)
    raise ConfigError(f"{p}: columns[{field!r}]: expected a column name or a non-empty list of column names "
                      f"(one per joint), got {v!r}")


def _mapping(p: Path, columns: Any) -> dict[str, Any]:
    """Validate a ``columns`` mapping: field -> name(s), ``"extras"`` -> {name: name(s)}; returns a normalised copy."""
    if not isinstance(columns, Mapping):
        raise ConfigError(f"{p}: columns: expected a dict of Recording fields to column names, got "
                          f"{type(columns).__name__}")
    known = SAMPLE_FIELDS + JOINT_FIELDS + ("extras",)
    unknown = [k for k in columns if k not in known]
    if unknown:
        raise ConfigError(f"{p}: columns: unknown fields {unknown}; expected some of {list(known)}")
    if "q" not in columns:
        raise ConfigError(f"{p}: columns: expected a 'q' entry (the link angle columns, one per joint)")
    out: dict[str, Any] = {}
    nj = len(_names(p, "q", columns["q"]))
    for field, v in columns.items():
        if field == "extras":
            if not isinstance(v, Mapping):
                raise ConfigError(f"{p}: columns['extras']: expected a dict of signal names to column names, "
                                  f"got {type(v).__name__}")
            ex = {}
            for name, cols in v.items():
                if not isinstance(name, str) or not name:
                    raise ConfigError(f"{p}: columns['extras']: expected signal names as strings, got {name!r}")
                if isinstance(cols, str):
                    ex[name] = cols
                else:
                    ex[name] = _names(p, f"extras.{name}", cols)
                    if len(ex[name]) != nj:
                        raise ConfigError(f"{p}: columns['extras'][{name!r}]: expected one column name, or {nj} "
                                          f"(one per joint, as for q), got {len(ex[name])}")
            out["extras"] = ex
        elif field in SAMPLE_FIELDS:
            if not isinstance(v, str):
                raise ConfigError(f"{p}: columns[{field!r}]: expected one column name, got {v!r}")
            out[field] = v
        else:
            out[field] = _names(p, field, v)
            if len(out[field]) != nj:
                raise ConfigError(f"{p}: columns[{field!r}]: expected {nj} column names (one per joint, as for q), "
                                  f"got {len(out[field])}")
    used = _flat(out)
    dup = sorted({c for c in used if used.count(c) > 1})
    if dup:
        raise ConfigError(f"{p}: columns: each column may feed one field, got {dup} more than once")
    return out


def _flat(mapping: Mapping[str, Any]) -> list[str]:
    out: list[str] = []
    for field, v in mapping.items():
        vals = v.values() if field == "extras" else [v]
        for x in vals:
            out += [x] if isinstance(x, str) else list(x)
    return out


def _layout_from_header(p: Path, header: list[str]) -> dict[str, Any]:
    """The `default_columns` layout found in a file's header."""
    have = set(header)
    if "q[0]" not in have:
        raise DataFileError(f"{p}: no columns= given and no column 'q[0]' of write_table's layout; pass columns= "
                            f"(the file has columns {header})")
    out: dict[str, Any] = {f: f for f in SAMPLE_FIELDS if f in have}
    for f in JOINT_FIELDS:
        cols = []
        while f"{f}[{len(cols)}]" in have:
            cols.append(f"{f}[{len(cols)}]")
        if cols:
            out[f] = cols
    ex: dict[str, Any] = {}
    for c in header:
        if c.startswith("extras.") and "[" not in c:
            ex[c[len("extras."):]] = c
        elif c.startswith("extras.") and c.endswith("[0]"):
            name = c[len("extras."):-len("[0]")]
            cols = []
            while f"extras.{name}[{len(cols)}]" in have:
                cols.append(f"extras.{name}[{len(cols)}]")
            ex[name] = cols
    if ex:
        out["extras"] = ex
    return out


def default_columns(recording: Recording) -> dict[str, Any]:
    """The column mapping `write_table` uses without ``columns``: every field the recording has.

    ``{"t": "t", "q": ["q[0]", "q[1]"], ..., "label": "label", "extras": {"tau_dyn": ["extras.tau_dyn[0]", ...]}}``.

    Parameters
    ----------
    recording : Recording

    Returns
    -------
    dict
        The mapping of `write_table` and `read_table`.
    """
    nj = recording.n_joints
    out: dict[str, Any] = {"t": "t"}
    for f in JOINT_FIELDS:
        if getattr(recording, f) is not None:
            out[f] = [f"{f}[{j}]" for j in range(nj)]
    for f in ("label", "valid"):
        if getattr(recording, f) is not None:
            out[f] = f
    if recording.extras:
        out["extras"] = {k: f"extras.{k}" if v.ndim == 1 else [f"extras.{k}[{j}]" for j in range(v.shape[1])]
                         for k, v in recording.extras.items()}
    return out


def _read_frame(p: Path, fmt: str) -> tuple[Any, list[str]]:
    """The table as a DataFrame and its header (CSV duplicates kept, not renamed)."""
    pd = _pandas("vsadyn.io.read_table")
    if p.stat().st_size == 0:
        raise DataFileError(f"{p}: empty file; expected a {fmt} table with a header row and one row per sample")
    damaged: tuple[type[BaseException], ...] = (pd.errors.ParserError, pd.errors.ParserWarning, UnicodeDecodeError,
                                                 ValueError, OSError, EOFError, zlib.error)
    if fmt == "parquet":
        damaged += (_pyarrow("vsadyn.io.read_table").ArrowException,)
    try:
        if fmt == "csv":
            head = pd.read_csv(p, header=None, nrows=1, dtype=str, keep_default_na=False)
            header = [str(h).strip() for h in head.iloc[0].tolist()] if len(head) else []
            with warnings.catch_warnings():  # rows longer than the header: an error, not a dropped field
                warnings.simplefilter("error", pd.errors.ParserWarning)
                df = pd.read_csv(p, index_col=False)
        else:
            df = pd.read_parquet(p, engine="pyarrow")
            header = [str(h) for h in df.columns]
    except pd.errors.EmptyDataError as exc:
        raise DataFileError(f"{p}: empty file (no header row); expected a {fmt} table") from exc
    except damaged as exc:
        raise DataFileError(f"{p}: not a readable {fmt} table (truncated or corrupted?): "
                            f"{type(exc).__name__}: {exc}") from exc
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise DataFileError(f"{p}: duplicate columns {dup}")
    df.columns = header if fmt == "csv" else df.columns.map(str)
    if len(df) == 0:
        raise DataFileError(f"{p}: header present but no data rows")
    return df, header


def _column(p: Path, pd: Any, df: Any, c: str) -> np.ndarray:
    """One column as float64 (N,); non-numeric cells raise `DataFileError`, missing ones `NonFiniteError`."""
    s = df[c]
    if s.dtype.kind in "biuf":
        v = s.to_numpy(dtype=np.float64, na_value=np.nan)
    else:
        num = pd.to_numeric(s, errors="coerce")
        bad = num.isna().to_numpy() & s.notna().to_numpy()
        if bad.any():
            r = int(np.argmax(bad))
            raise DataFileError(f"{p}: column {c!r}: expected numbers, got {s.iloc[r]!r} at data row {r + 1}")
        v = num.to_numpy(dtype=np.float64, na_value=np.nan)
    nf = ~np.isfinite(v)
    if nf.any():
        r = int(np.argmax(nf))
        raise NonFiniteError(f"{p}: column {c!r}: expected finite values, got {v[r]} at data row {r + 1}")
    return v


# ----------------------------------------------------------------------------- read
def read_table(
    path: str | os.PathLike,
    columns: Mapping[str, Any] | None = None,
    *,
    units: str = "rad",
    fs: float | None = None,
    time_unit: str = "s",
    label: int | bool | None = None,
    stiffness_level: Any = None,
    fmt: str | None = None,
    meta: dict | None = None,
    velocity_cutoff: float | None = None,
    step_tolerance: float = STEP_TOL,
) -> Recording:
    """Read a CSV or Parquet table (one row per sample) into a `Recording`.

    Parameters
    ----------
    path : path-like
        ``.csv``, ``.csv.gz``, ``.parquet`` or ``.pq`` (or any name with ``fmt``).
    columns : dict, optional
        Recording field -> column name(s) (see the module docstring): one
        name for ``t``, ``label``, ``valid``; a list of names, one per joint,
        for the per-joint fields; ``"extras"``: a dict of signal name ->
        name(s). ``None``: the layout `write_table` writes (`default_columns`).
    units : {"rad", "deg"}
        Unit of the angular columns (``q, dq, theta, dtheta, q_ref, dq_ref,
        ddq_ref``); degrees are converted to radians. Torques are read as N m.
    fs : float, optional
        Sampling rate [Hz]: required without a time column; with one, it
        must agree with the time stamps (`Recording.from_arrays`).
    time_unit : {"s", "ms", "us", "ns"}
        Unit of the time column.
    label : {0, 1}, optional
        One label for every row, for a file without a label column (e.g.
        ``0`` for a collision-free log). Not with ``columns["label"]``.
    stiffness_level : int or sequence of nj ints, optional
        The level of every row (one, or one per joint), for a file without
        level columns. Not with ``columns["stiffness_level"]``.
    fmt : {"csv", "parquet"}, optional
        The format; default from the file name's suffix.
    meta : dict, optional
        Added to the recording's ``meta`` (which holds ``name`` (the file's
        stem), ``source``, ``source_sha256`` and ``columns``).
    velocity_cutoff, step_tolerance
        As in `Recording.from_arrays` (the derived ``dq``'s low-pass [Hz]; the
        time steps' tolerance).

    Returns
    -------
    Recording
        SI units; ``fs`` from the time column's median step unless given.

    Raises
    ------
    ConfigError
        A bad ``units``, ``time_unit``, ``fmt``, ``label`` or ``columns`` entry
        (unknown field, wrong number of names per joint, a field given twice).
    DataFileError
        The file missing, empty, without data rows, unreadable (truncated,
        corrupted), with duplicate columns, missing a mapped column (the
        columns found are listed), or holding a non-numeric cell (column and
        data row named).
    TimeAxisError
        A time column that is not strictly increasing (data rows named) or not
        at one rate, or neither a time column nor ``fs``.
    SignalError
        Label (or ``valid``) values other than 0/1 (the values named).
    NonFiniteError, DimensionError, StiffnessLevelError
        Missing or infinite cells, levels outside 1..4 (as `Recording.from_arrays`).
    ImportError
        pandas (or, for Parquet, pyarrow) not installed: ``pip install 'vsa-collision[io]'``.

    Examples
    --------
    A 2-joint log with a time column in ms, angles in degrees and a contact switch::

        rec = read_table("log.csv", {"t": "time", "q": ["q1", "q2"], "tau_J": ["tau1", "tau2"],
                                     "label": "contact"}, units="deg", time_unit="ms", stiffness_level=4)
    """
    p = Path(path)
    _check_units(p, units)
    if time_unit not in TIME_UNITS:
        raise ConfigError(f"{p}: time_unit: expected one of {list(TIME_UNITS)}, got {time_unit!r}")
    if label is not None and label not in (0, 1):
        raise ConfigError(f"{p}: label: expected 0 or 1 for every row (or None), got {label!r}")
    f = _format(p, fmt)
    if not p.is_file():
        raise DataFileError(f"{p}: no such file; expected a {f} table")
    mapping = None if columns is None else _mapping(p, columns)
    pd = _pandas("vsadyn.io.read_table")
    df, header = _read_frame(p, f)
    if mapping is None:
        mapping = _layout_from_header(p, header)
    missing = [c for c in _flat(mapping) if c not in set(header)]
    if missing:
        hint = (" (a name with '{j}' is not a pattern: give one name per joint, e.g. [f'q{j}' for j in (1, 2)])"
                if any("{" in c for c in missing) else "")
        raise DataFileError(f"{p}: missing columns {missing}{hint}; the file has columns {header}")
    if label is not None and "label" in mapping:
        raise ConfigError(f"{p}: label: given both as a column ({mapping['label']!r}) and as a constant ({label!r})")
    if stiffness_level is not None and "stiffness_level" in mapping:
        raise ConfigError(f"{p}: stiffness_level: given both as columns and as a constant")
    n = len(df)
    arrays: dict[str, Any] = {}
    for field, v in mapping.items():
        if field == "extras":
            arrays["extras"] = {k: _column(p, pd, df, c) if isinstance(c, str)
                                else np.column_stack([_column(p, pd, df, x) for x in c]) for k, c in v.items()}
        elif field in SAMPLE_FIELDS:
            arrays[field] = _column(p, pd, df, v)
        else:
            arrays[field] = np.column_stack([_column(p, pd, df, c) for c in v])
    if "t" in arrays:
        t = arrays["t"] * TIME_UNITS[time_unit]
        d = np.diff(t)
        if np.any(d <= 0):
            k = int(np.argmax(d <= 0))
            raw = arrays["t"]
            raise TimeAxisError(f"{p}: column {mapping['t']!r}: expected strictly increasing time, got "
                                f"{float(raw[k + 1])!r} at data row {k + 2} after {float(raw[k])!r} at data row "
                                f"{k + 1}")
        arrays["t"] = t
    for field in ("label", "valid"):
        if field in arrays:
            v = arrays[field]
            bad = (v != 0) & (v != 1)
            if bad.any():
                vals = np.unique(v[bad])
                raise SignalError(f"{p}: column {mapping[field]!r}: expected {field} values 0 or 1, got "
                                  f"{vals[:10].tolist()}{' ...' if vals.size > 10 else ''} "
                                  f"(first at data row {int(np.argmax(bad)) + 1})")
    if label is not None:
        arrays["label"] = np.full(n, int(label), dtype=np.int8)
    if stiffness_level is not None:
        arrays["stiffness_level"] = stiffness_level
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    stem = p.name[: -len(".csv.gz")] if p.name.lower().endswith(".csv.gz") else p.stem
    meta_ = {"name": stem, "source": p.name, "source_sha256": digest, "columns": mapping}
    meta_.update(meta or {})
    q = arrays.pop("q")
    try:
        return Recording.from_arrays(q, fs=fs, units=units, meta=meta_, velocity_cutoff=velocity_cutoff,
                                     step_tolerance=step_tolerance, **arrays)
    except _CONTENT_ERRORS as exc:
        raise type(exc)(f"{p}: {exc}") from exc


# ----------------------------------------------------------------------------- write
def write_table(
    recording: Recording,
    path: str | os.PathLike,
    columns: Mapping[str, Any] | None = None,
    *,
    units: str = "rad",
    fmt: str | None = None,
) -> Path:
    """Write a recording as a CSV or Parquet table (one row per sample), atomically.

    Parameters
    ----------
    recording : Recording
    path : path-like
        ``.csv``, ``.csv.gz``, ``.parquet`` or ``.pq`` (or any name with ``fmt``).
    columns : dict, optional
        The mapping `read_table` takes (field -> column name(s)); only these
        fields are written. ``None``: `default_columns` (every field the
        recording has). ``t`` is written in seconds.
    units : {"rad", "deg"}
        Unit of the written angular columns.
    fmt : {"csv", "parquet"}, optional
        The format; default from the suffix.

    Returns
    -------
    Path
        ``read_table(path, columns, units=units)`` gives the recording back
        (to float precision; ``fs`` from the time stamps, ``meta`` not written).

    Raises
    ------
    ConfigError
        A bad ``units``, ``fmt`` or ``columns`` entry.
    SignalError
        ``columns`` names a field the recording does not have.
    """
    p = Path(path)
    if not isinstance(recording, Recording):
        raise TypeError(f"write_table: expected a vsadyn.Recording, got {type(recording).__name__}")
    _check_units(p, units)
    f = _format(p, fmt)
    mapping = default_columns(recording) if columns is None else _mapping(p, columns)
    pd = _pandas("vsadyn.io.write_table")
    if f == "parquet":
        _pyarrow("vsadyn.io.write_table")
    scale = 180.0 / np.pi if units == "deg" else 1.0
    data: dict[str, np.ndarray] = {}
    for field, v in mapping.items():
        if field == "extras":
            for name, c in v.items():
                if name not in recording.extras:
                    raise SignalError(f"{p}: columns['extras'][{name!r}]: the recording has no extra {name!r}; "
                                      f"it has {sorted(recording.extras)}")
                a = recording.extras[name]
                if isinstance(c, str):
                    if a.ndim != 1:
                        raise ConfigError(f"{p}: columns['extras'][{name!r}]: extras[{name!r}] has shape {a.shape}; "
                                          f"expected {a.shape[1]} column names")
                    data[c] = a
                else:
                    if a.ndim != 2 or a.shape[1] != len(c):
                        raise ConfigError(f"{p}: columns['extras'][{name!r}]: extras[{name!r}] has shape {a.shape}; "
                                          f"got {len(c)} column names")
                    data.update({x: a[:, j] for j, x in enumerate(c)})
            continue
        a = getattr(recording, field)
        if a is None:
            raise SignalError(f"{p}: columns[{field!r}]: the recording has no {field}")
        if field in SAMPLE_FIELDS:
            data[v] = a
        else:
            if field in _ANGULAR and scale != 1.0:
                a = a * scale
            data.update({c: a[:, j] for j, c in enumerate(v)})
    df = pd.DataFrame(data)
    if f == "csv":
        gz = p.name.lower().endswith(".gz")
        return atomic_write(p, lambda fh: df.to_csv(fh, index=False, compression="gzip" if gz else None))
    return atomic_write(p, lambda fh: df.to_parquet(fh, engine="pyarrow", index=False))
