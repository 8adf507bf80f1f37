"""Datasets on disk: a folder of recording files and its ``manifest.json``.

::

    DIR/<name>.npz        one Recording per file (`Recording.save` / `recording_bytes`)
    DIR/manifest.json     format, name, protocol, seed, scale, config_hash, version, and per file:
                          file, name, split, level, duration, events, sha256

`load_dataset` opens such a folder, checks the manifest and (by default) every
file's sha256, and `Dataset.select` loads the recordings of a split and level.
The simulator writes datasets in this layout (`vsadyn.sim.generate_dataset`);
any other source of recordings can too (`write_dataset`).

Split names are those of the paper's protocol (`SPLITS`): ``train_collision``,
``train_free``, ``test_collision``, ``test_free``, ``excitation``, ``excitation_val``, and the load
identification a world's calibration may add, ``excitation_payload``.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import ConfigError, DataFileError
from .fileio import atomic_write, atomic_write_json, read_json
from .recording import N_LEVELS, Recording, check_levels

__all__ = ["SPLITS", "MANIFEST_FORMAT", "Dataset", "load_dataset", "read_manifest", "recording_bytes",
           "write_recording", "write_dataset", "file_ok"]

MANIFEST_FORMAT = "vsadyn.Dataset"
SPLITS = ("train_collision", "train_free", "test_collision", "test_free", "excitation", "excitation_val",
          "excitation_payload")


def recording_bytes(rec: Recording) -> bytes:
    """The recording as an uncompressed ``.npz`` with fixed zip timestamps (bit-reproducible).

    ``Recording.load`` reads it like any ``.npz``. Compression is not used: the
    noisy float64 signals barely compress and zlib would dominate generation time.
    """
    arrays = rec.to_arrays()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def write_recording(rec: Recording, root: str | Path) -> dict[str, Any]:
    """Write ``rec`` as ``root/<meta name>.npz`` (bit-reproducible, atomic); returns its manifest entry.

    ``rec.meta`` must give ``name``, ``split`` and ``level``.
    """
    for k in ("name", "split", "level"):
        if k not in rec.meta:
            raise ConfigError(f"write_recording: expected meta[{k!r}] on the recording")
    data = recording_bytes(rec)
    fname = f"{rec.meta['name']}.npz"
    atomic_write(Path(root) / fname, lambda fh: fh.write(data))
    return {
        "file": fname,
        "name": rec.meta["name"],
        "split": rec.meta["split"],
        "level": None if rec.meta["level"] is None else int(rec.meta["level"]),
        "duration": float(rec.duration),
        "events": int(rec.n_events),
        "collisions": int(rec.meta.get("n_collisions", 0)),
        "sha256": hashlib.sha256(data).hexdigest(),
    }


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class Dataset:
    """A generated (or loaded) dataset: a folder of recordings and its manifest.

    Recordings are read from disk on each `select` (the caller keeps what it needs).

    Parameters
    ----------
    root : Path
        The dataset's folder.
    manifest : dict
        Its manifest (``manifest.json``: the recordings' splits, levels, files and checksums).
    """

    root: Path
    manifest: dict = field(default_factory=dict)

    @property
    def files(self) -> list[dict[str, Any]]:
        return list(self.manifest["files"])

    @property
    def config_hash(self) -> str:
        return str(self.manifest["config_hash"])

    def entries(self, split: str | None = None, level: int | None = None) -> list[dict[str, Any]]:
        """Manifest entries of a split (and level), in file order."""
        if split is not None and split not in SPLITS:
            raise ConfigError(f"split: expected one of {list(SPLITS)}, got {split!r}")
        if level is not None:
            level = int(check_levels(level, N_LEVELS, "level"))
        return [e for e in self.files
                if (split is None or e["split"] == split) and (level is None or e["level"] == int(level))]

    def select(self, split: str | None = None, level: int | None = None) -> list[Recording]:
        """The recordings of a split (and level), loaded and validated."""
        return [Recording.load(self.root / e["file"]) for e in self.entries(split, level)]

    def summary(self) -> list[dict[str, Any]]:
        """Rows ``split, level, minutes, events, files`` in protocol order."""
        rows: dict[tuple[str, int], dict[str, Any]] = {}
        for e in self.files:
            key = (e["split"], e["level"])
            r = rows.setdefault(key, {"split": e["split"], "level": e["level"], "minutes": 0.0, "events": 0,
                                      "files": 0})
            r["minutes"] += e["duration"] / 60.0
            r["events"] += e["events"]
            r["files"] += 1
        for r in rows.values():
            r["minutes"] = round(r["minutes"], 3)
        return list(rows.values())

    def summary_table(self) -> str:
        """`summary` as a plain-text table with a total line."""
        rows = self.summary()
        lines = [f"{'split':<17}{'level':>6}{'minutes':>10}{'events':>8}{'files':>7}"]
        for r in rows:
            lines.append(f"{r['split']:<17}{r['level']:>6}{r['minutes']:>10.2f}{r['events']:>8}{r['files']:>7}")
        tm = sum(r["minutes"] for r in rows)
        te = sum(r["events"] for r in rows)
        lines.append(f"{'total':<17}{'':>6}{tm:>10.2f}{te:>8}{sum(r['files'] for r in rows):>7}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, files={len(self.manifest.get('files', []))})"


def file_ok(root: Path, entry: Mapping[str, Any]) -> bool:
    p = root / entry["file"]
    return p.is_file() and _sha256(p) == entry["sha256"]


def _verify(root: Path, manifest: Mapping[str, Any]) -> None:
    for e in manifest["files"]:
        p = root / e["file"]
        if not p.is_file():
            raise DataFileError(f"{p}: listed in the manifest but missing")
        if _sha256(p) != e["sha256"]:
            raise DataFileError(f"{p}: sha256 does not match the manifest (truncated or corrupted)")


def read_manifest(root: Path) -> dict[str, Any]:
    mp = root / "manifest.json"
    if not mp.is_file():
        raise DataFileError(f"{mp}: no dataset manifest")
    m = read_json(mp, "dataset manifest")
    if not isinstance(m, dict) or m.get("format") != MANIFEST_FORMAT:
        raise DataFileError(f"{mp}: expected a {MANIFEST_FORMAT} manifest, got format "
                            f"{m.get('format') if isinstance(m, dict) else type(m).__name__!r}")
    for k in ("name", "protocol", "seed", "scale", "config_hash", "version", "files"):
        if k not in m:
            raise DataFileError(f"{mp}: manifest lacks the entry {k!r}")
    if not isinstance(m["files"], list):
        raise DataFileError(f"{mp}: manifest 'files' expected a list")
    for i, e in enumerate(m["files"]):
        if not isinstance(e, dict):
            raise DataFileError(f"{mp}: files[{i}] expected an object")
        for k in ("file", "name", "split", "level", "duration", "events", "sha256"):
            if k not in e:
                raise DataFileError(f"{mp}: files[{i}] lacks the entry {k!r}")
        if e["split"] not in SPLITS:
            raise DataFileError(f"{mp}: files[{i}] has unknown split {e['split']!r}; expected one of {list(SPLITS)}")
        if Path(e["file"]).name != e["file"]:
            raise DataFileError(f"{mp}: files[{i}] must name a file inside the dataset folder, got {e['file']!r}")
    return m


def load_dataset(root: str | Path, verify: bool = True) -> Dataset:
    """Open a dataset folder: validate its manifest and (``verify``) every file's sha256.

    Raises `DataFileError` naming the manifest or the file that is missing,
    truncated or corrupted.

    Parameters
    ----------
    root : str or Path
        The dataset's folder (holding ``manifest.json``).
    verify : bool
        Check every file's sha256 against the manifest.

    Returns
    -------
    Dataset
    """
    root = Path(root)
    m = read_manifest(root)
    if verify:
        _verify(root, m)
    return Dataset(root=root, manifest=m)


def write_dataset(root: str | Path, files: Sequence[Mapping[str, Any]], **manifest: Any) -> Dataset:
    """Write ``root/manifest.json`` (atomically) for the files already in ``root``; returns the dataset.

    ``files`` are manifest entries (`write_recording`); ``manifest`` gives
    ``name``, ``protocol``, ``seed``, ``scale``, ``config_hash``, ``version`` and
    any further entries.
    """
    m = {"format": MANIFEST_FORMAT, **manifest, "files": [dict(e) for e in files]}
    for k in ("name", "protocol", "seed", "scale", "config_hash", "version"):
        if k not in m:
            raise ConfigError(f"write_dataset: expected the manifest entry {k!r}")
    root = Path(root)
    atomic_write_json(root / "manifest.json", m)
    return Dataset(root=root, manifest=m)
