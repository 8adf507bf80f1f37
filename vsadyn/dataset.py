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
from .fileio import atomic_write, atomic_write_json, read_json, sync_files
from .recording import N_LEVELS, Recording, check_levels

__all__ = ["SPLITS", "MANIFEST_FORMAT", "Dataset", "load_dataset", "read_manifest", "recording_bytes",
           "recording_pieces", "write_recording", "write_dataset", "file_ok"]

MANIFEST_FORMAT = "vsadyn.Dataset"
SPLITS = ("train_collision", "train_free", "test_collision", "test_free", "excitation", "excitation_val",
          "excitation_payload")


class _Pieces:
    """A write-only, seekable file that keeps what is written as a list of pieces, without copying them.

    `zipfile` writes a member's header, its data, then seeks back and writes the header again with the
    sizes and CRC: a write at a piece's start with that piece's length replaces it; every other write
    appends. The data pieces are the arrays' own buffers (memoryviews), so a recording's file is laid
    out without a copy of its arrays, then hashed and written piece by piece (`recording_pieces`).
    """

    def __init__(self) -> None:
        self.pieces: list = []
        self.starts: dict[int, int] = {}  # offset -> index of the piece starting there
        self.size = 0
        self.pos = 0

    def write(self, b: Any) -> int:
        n = memoryview(b).nbytes
        if self.pos == self.size:
            if not isinstance(b, memoryview):
                b = bytes(b)
            self.starts[self.pos] = len(self.pieces)
            self.pieces.append(b)
            self.size += n
        else:
            i = self.starts.get(self.pos)
            if i is None or memoryview(self.pieces[i]).nbytes != n:
                raise io.UnsupportedOperation("_Pieces: only a piece's own bytes may be written again")
            self.pieces[i] = bytes(b)
        self.pos += n
        return n

    def tell(self) -> int:
        return self.pos

    def seek(self, pos: int, whence: int = 0) -> int:
        self.pos = {0: pos, 1: self.pos + pos, 2: self.size + pos}[whence]
        return self.pos

    def seekable(self) -> bool:
        return True

    def flush(self) -> None:
        pass


def _npy_pieces(arr: np.ndarray) -> tuple[bytes, memoryview]:
    """The ``.npy`` header and the data buffer that `np.save` writes for ``arr`` (its exact bytes)."""
    arr = np.asanyarray(arr)
    if arr.dtype.hasobject:
        raise ConfigError("recording_bytes: object arrays cannot be written")
    hdr = io.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, np.lib.format.header_data_from_array_1_0(arr))
    if arr.flags.c_contiguous:
        data = arr
    elif arr.flags.f_contiguous:  # written in Fortran order, as its header says
        data = arr.T
    else:
        data = np.ascontiguousarray(arr)
    return hdr.getvalue(), memoryview(data.reshape(-1).view(np.uint8))


def recording_pieces(rec: Recording) -> list:
    """The bytes of `recording_bytes` as a list of pieces (headers, then the arrays' own buffers)."""
    out = _Pieces()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, arr in rec.to_arrays().items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            hdr, data = _npy_pieces(arr)
            with zf.open(info, "w", force_zip64=True) as fh:
                fh.write(hdr)
                fh.write(data)
    return out.pieces


def recording_bytes(rec: Recording) -> bytes:
    """The recording as an uncompressed ``.npz`` with fixed zip timestamps (bit-reproducible).

    ``Recording.load`` reads it like any ``.npz`` (as it reads the compressed files of
    `Recording.save` and of datasets written before). Compression is not used: measured on
    the paper protocol's recordings, the noisy float64 signals shrink by a quarter at best and
    zlib's fastest level writes several times slower than the disk takes the stored bytes.
    """
    return b"".join(bytes(p) for p in recording_pieces(rec))


def write_recording(rec: Recording, root: str | Path, durable: bool = True) -> dict[str, Any]:
    """Write ``rec`` as ``root/<meta name>.npz`` (bit-reproducible, atomic); returns its manifest entry.

    ``rec.meta`` must give ``name``, ``split`` and ``level``. The file's bytes are those of
    `recording_bytes`, written and hashed from the arrays' own buffers. ``durable=False`` flushes
    it to the disk in the background (`vsadyn.fileio.atomic_write`); `write_dataset` makes every
    listed file durable before its manifest.
    """
    for k in ("name", "split", "level"):
        if k not in rec.meta:
            raise ConfigError(f"write_recording: expected meta[{k!r}] on the recording")
    pieces = recording_pieces(rec)
    h = hashlib.sha256()
    for piece in pieces:
        h.update(piece)

    def write(fh: Any) -> None:
        for piece in pieces:
            fh.write(piece)

    fname = f"{rec.meta['name']}.npz"
    atomic_write(Path(root) / fname, write, durable=durable)
    return {
        "file": fname,
        "name": rec.meta["name"],
        "split": rec.meta["split"],
        "level": None if rec.meta["level"] is None else int(rec.meta["level"]),
        "duration": float(rec.duration),
        "events": int(rec.n_events),
        "collisions": int(rec.meta.get("n_collisions", 0)),
        "sha256": h.hexdigest(),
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
    # every listed file durable before the manifest that vouches for it (recordings written with
    # ``durable=False`` were flushed in the background as they were written)
    sync_files((root / e["file"] for e in m["files"]), root)
    atomic_write_json(root / "manifest.json", m)
    return Dataset(root=root, manifest=m)
