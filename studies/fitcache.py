"""A content-addressed cache of fitted detectors: a study never fits the same detector on the same data twice.

An entry's key is the SHA-256 of everything a fit depends on:

- the training data: the manifests of the datasets the training recordings come
  from (each manifest holds the SHA-256 of every file), and any change made to
  them (e.g. a relabelling);
- the method's name and its recipe: the unfitted detector's constructor
  parameters (`vsadyn.detector_io.init_params`, as its file format writes them:
  the identified model, the seed, the epochs, the threads, every option);
- the code: a hash of the library's sources (``vsadyn``, ``identification``,
  ``observers``, ``learned``), so that no change of the code is read from an
  old entry; and the library version.

An entry is a folder ``ROOT/<key[:2]>/<key>/`` holding the fitted detector in
its own checkpoint format (`vsadyn.load_detector`, tensors read with
``weights_only=True``) and ``entry.json`` (the method, the fit's wall time, the
key's parts). It is written in a temporary folder and renamed into place, so a
reader never sees half an entry; an entry that fails to load is removed and
refitted.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import shutil
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from vsadyn import __version__, load_detector
from vsadyn.detector_io import from_jsonable, init_params, to_jsonable
from vsadyn.errors import CheckpointError, ConfigError
from vsadyn.fileio import atomic_write_json

__all__ = ["FitCache", "code_hash", "manifest_hash", "recordings_hash", "data_hash", "ENTRY_FILE",
           "add_fit_cache_options", "fit_cache_root",
           "clear_if_asked", "check_fit_cache_args"]

#: the entry's description, beside the detector's file
ENTRY_FILE = "entry.json"
#: the packages whose sources the key holds
CODE_PACKAGES = ("vsadyn", "identification", "observers", "learned")


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """SHA-256 of the library's Python sources (`CODE_PACKAGES`), file names and contents, in sorted order."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]
    for pkg in CODE_PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=64)
def manifest_hash(folder: str) -> str:
    """SHA-256 of a dataset's ``manifest.json`` (which holds the SHA-256 of each of its files)."""
    p = Path(folder) / "manifest.json"
    if not p.is_file():
        raise ConfigError(f"{folder}: no manifest.json; expected a dataset folder")
    return hashlib.sha256(p.read_bytes()).hexdigest()


def recordings_hash(recordings: Sequence[Any]) -> str:
    """SHA-256 of recordings' contents, for training data that are no dataset folder (e.g. a real robot's stream):
    every array field (name, dtype, shape, bytes), the extras, the meta data and the rate, in order."""
    h = hashlib.sha256()
    for rec in recordings:
        for f in dataclasses.fields(rec):
            v = getattr(rec, f.name)
            if isinstance(v, np.ndarray):
                a = np.ascontiguousarray(v)
                h.update(f"{f.name}:{a.dtype.str}:{a.shape}".encode())
                h.update(a.tobytes())
        for k in sorted(rec.extras):
            a = np.ascontiguousarray(rec.extras[k])
            h.update(f"extras.{k}:{a.dtype.str}:{a.shape}".encode())
            h.update(a.tobytes())
        h.update(json.dumps(rec.meta, sort_keys=True, default=str).encode())
        h.update(repr(float(rec.fs)).encode())
    return h.hexdigest()


def data_hash(item: Any) -> str:
    """The key's part of one source of training data: a dataset folder (its manifest's hash, `manifest_hash`), or
    a sequence of recordings (their contents' hash, `recordings_hash`)."""
    if isinstance(item, (str, os.PathLike)):
        return manifest_hash(str(item))
    return "recordings:" + recordings_hash(list(item))


class FitCache:
    """Fitted detectors by content (see the module docstring).

    Parameters
    ----------
    root : path-like or None
        The cache folder; None: no cache (every fit runs, nothing is written).
    """

    def __init__(self, root: str | Path | None) -> None:
        self.root = None if root is None else Path(root)

    @property
    def enabled(self) -> bool:
        return self.root is not None

    def clear(self) -> int:
        """Remove every entry; returns how many there were."""
        if self.root is None or not self.root.is_dir():
            return 0
        n = sum(1 for _ in self.root.glob("*/*/" + ENTRY_FILE))
        shutil.rmtree(self.root)
        return n

    @staticmethod
    def key(method: str, detector: Any, data: Sequence[Any], extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The key's parts (JSON) and its hash: ``{"parts": ..., "hash": ...}``.

        ``data`` are the dataset folders the training recordings come from, or for data that are no dataset
        (a real robot's stream) the recordings themselves, as a list (`data_hash`); ``extra`` anything else the
        fit reads (e.g. a relabelling's contact force).
        """
        parts = {"method": method, "type": f"{type(detector).__module__}:{type(detector).__qualname__}",
                 "recipe": to_jsonable(init_params(detector), f"{method} parameters"),
                 "data": [data_hash(d) for d in data], "extra": dict(extra or {}),
                 "code": code_hash(), "version": __version__}
        text = json.dumps(parts, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return {"parts": parts, "hash": hashlib.sha256(text.encode()).hexdigest()}

    def _folder(self, h: str) -> Path:
        assert self.root is not None
        return self.root / h[:2] / h

    def load(self, key: Mapping[str, Any]) -> tuple[Any, dict[str, Any]] | None:
        """The fitted detector of ``key`` and its entry, or None (no cache, no entry, or an unreadable one)."""
        if self.root is None:
            return None
        folder = self._folder(key["hash"])
        entry_path = folder / ENTRY_FILE
        if not entry_path.is_file():
            return None
        try:
            entry = json.loads(entry_path.read_text())
            det = load_detector(folder / entry["file"])
        except (OSError, ValueError, KeyError, TypeError, CheckpointError) as exc:
            warnings.warn(f"fit cache: entry {folder} is unreadable ({type(exc).__name__}: {exc}); it is removed "
                          "and the detector refitted", RuntimeWarning, stacklevel=2)
            shutil.rmtree(folder, ignore_errors=True)
            return None
        return det, entry

    def save(self, key: Mapping[str, Any], detector: Any, train_s: float) -> Path | None:
        """Store a fitted detector under ``key`` (atomically); None where the detector has no file format."""
        if self.root is None or not callable(getattr(detector, "save", None)):
            return None
        folder = self._folder(key["hash"])
        if (folder / ENTRY_FILE).is_file():
            return folder
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{key['hash'][:12]}-", dir=folder.parent))
        try:
            path = Path(detector.save(tmp / "detector"))
            atomic_write_json(tmp / ENTRY_FILE, {"file": path.name, "method": key["parts"]["method"],
                                                 "train_s": float(train_s), "created": time.time(),
                                                 "key": key["hash"], "parts": {k: v for k, v in key["parts"].items()
                                                                              if k != "recipe"}})
            try:
                os.replace(tmp, folder)  # atomic: another process that got there first keeps its entry
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)
        except ConfigError:  # a detector whose format is not registered: not cached
            shutil.rmtree(tmp, ignore_errors=True)
            return None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return folder

    def result(self, kind: str, parts: Mapping[str, Any], make: Callable[[], Any]) -> tuple[Any, bool]:
        """``make()``, or its result where the same ``parts`` (plain JSON values, e.g. a dataset's `manifest_hash`
        and a configuration's hash) made it before with the same code: returns (result, from the cache).

        For results that are no detector (an identified model and its report): they are stored as
        `vsadyn.detector_io.to_jsonable` writes them, in ``ROOT/<kind>/<key>.json`` (atomically); an
        unreadable entry is made again, with a warning.
        """
        if self.root is None:
            return make(), False
        text = json.dumps({"kind": kind, "parts": dict(parts), "code": code_hash(), "version": __version__},
                          sort_keys=True, separators=(",", ":"), allow_nan=False)
        entry = self.root / kind / f"{hashlib.sha256(text.encode()).hexdigest()}.json"
        if entry.is_file():
            try:
                return from_jsonable(json.loads(entry.read_text())), True
            except (OSError, ValueError, KeyError, TypeError) as exc:
                warnings.warn(f"fit cache: {entry} is unreadable ({type(exc).__name__}: {exc}); it is made again",
                              RuntimeWarning, stacklevel=2)
        value = make()
        entry.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(entry, to_jsonable(value, kind))
        return value, False

    def fit(self, method: str, detector: Any, train: Sequence[Any], data: Sequence[Any],
            extra: Mapping[str, Any] | None = None) -> tuple[Any, float, bool]:
        """``detector.fit(train)``, or its cached fit: returns (fitted detector, fit wall time [s], from cache).

        The wall time of a cached fit is the original fit's.
        """
        key = None
        if self.enabled:
            try:
                key = self.key(method, detector, data, extra)
            except ConfigError:  # a recipe that holds an object no file describes (e.g. a live residual source)
                key = None  # is fitted every time, never cached
        if key is not None:
            hit = self.load(key)
            if hit is not None:
                return hit[0], float(hit[1].get("train_s", 0.0)), True
        t0 = time.perf_counter()
        detector.fit(train)
        train_s = time.perf_counter() - t0
        if key is not None:
            self.save(key, detector, train_s)
        return detector, train_s, False


def add_fit_cache_options(p: Any, default: str = "DATA/fitted") -> None:
    """``--fit-cache DIR``, ``--no-fit-cache`` and ``--clear-fit-cache``: the same in every study (``default``
    names the folder `fit_cache_root` is given when ``--fit-cache`` is not)."""
    p.add_argument("--fit-cache", default=None, metavar="DIR",
                   help="the cache of fitted detectors and identified models, by content hash (studies.fitcache; "
                        f"{default} if not given): a fit of the same method on the same data with the same code is "
                        "read, not repeated")
    p.add_argument("--no-fit-cache", action="store_true", help="fit everything, read and write no cache")
    p.add_argument("--clear-fit-cache", action="store_true", help="empty the fit cache before running")


def fit_cache_root(a: Any, data_root: str | Path) -> Path | None:
    """The fit cache's folder of a study's options: ``--fit-cache``, else ``data_root/fitted`` (the study's data
    folder, or its output folder where it has none); None with ``--no-fit-cache``."""
    if getattr(a, "no_fit_cache", False):
        return None
    return Path(a.fit_cache) if getattr(a, "fit_cache", None) else Path(data_root) / "fitted"


def clear_if_asked(a: Any, data_root: str | Path) -> None:
    """Empty the fit cache where ``--clear-fit-cache`` asks (and say how many entries went)."""
    root = fit_cache_root(a, data_root)
    if getattr(a, "clear_fit_cache", False) and root is not None:
        print(f"fit cache {root}: removed {FitCache(root).clear()} entries")


def check_fit_cache_args(p: Any, a: Any) -> None:
    """Refuse ``--fit-cache`` with ``--no-fit-cache``, and a ``--fit-cache`` that is a file (one line, exit 2)."""
    if getattr(a, "no_fit_cache", False) and (getattr(a, "fit_cache", None) or getattr(a, "clear_fit_cache", False)):
        p.error("--no-fit-cache: not with --fit-cache or --clear-fit-cache")
    if getattr(a, "fit_cache", None) and Path(a.fit_cache).exists() and not Path(a.fit_cache).is_dir():
        p.error(f"--fit-cache {a.fit_cache}: is a file; expected a folder")
