"""Atomic file writes (a temporary file in the same folder, then a rename) and the one JSON reader.

A crash or a full disk never leaves a half-written file under the final name;
a missing, unreadable or truncated JSON file raises one specific error naming
the file and what it was expected to be (`read_json`).

A file that a later index makes durable (the recordings of a dataset, before
its manifest) may be written with ``durable=False``: it is renamed into place at
once and flushed to the disk by a background thread of the writing process
(`sync_later`), while the writer goes on; `sync_files` then makes every listed
file durable (at little cost, the background thread having flushed them)
before the index that names them is written.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from .errors import DataFileError

__all__ = ["atomic_write", "atomic_write_text", "atomic_write_json", "read_json", "folder_lock", "sync_later",
           "sync_files"]


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = "wb",
                 durable: bool = True) -> Path:
    """Call ``write(fileobj)`` on a temporary file, fsync it and rename it to ``path``.

    Parameters
    ----------
    path : path-like
        Final file name. Its parent folder is created if missing.
    write : callable
        Receives an open file object (binary unless ``mode`` says text).
    mode : str
        ``"wb"`` (default) or ``"w"``.
    durable : bool
        Flush the file to the disk before the rename (default). ``False``: rename it at once (the name
        still never shows a partial file) and flush it in the background (`sync_later`); the caller
        makes it durable with `sync_files` before anything that vouches for it is written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    if not durable:
        sync_later(path)
    return path


_SYNC_LOCK = threading.Lock()
_SYNC: dict[int, tuple[ThreadPoolExecutor, list[Future]]] = {}  # per process (a forked child starts its own)


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def sync_later(path: str | os.PathLike) -> None:
    """Flush ``path`` to the disk in a background thread of this process (the caller goes on)."""
    with _SYNC_LOCK:
        pool, pending = _SYNC.get(os.getpid(), (None, []))
        if pool is None:
            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vsadyn-sync")
            _SYNC[os.getpid()] = (pool, pending)
        pending[:] = [f for f in pending if not f.done() or f.exception() is not None]
        pending.append(pool.submit(_fsync_path, Path(path)))


def sync_files(paths: Iterable[str | os.PathLike], folder: str | os.PathLike | None = None) -> None:
    """Make ``paths`` (and the entries of ``folder``) durable: each is flushed to the disk.

    The files may have been written by any process (`atomic_write` with ``durable=False``): this
    process's background flushes are awaited (their errors raised), then every file is flushed again
    here, which costs little once the background thread, or the system, has written it out.
    """
    with _SYNC_LOCK:
        _, pending = _SYNC.get(os.getpid(), (None, []))
        waiting = list(pending)
        pending.clear()
    for f in waiting:
        f.result()
    for p in paths:
        _fsync_path(Path(p))
    if folder is not None:
        try:
            fd = os.open(folder, os.O_RDONLY)
        except OSError:  # pragma: no cover - a system whose folders cannot be opened
            return
        try:
            os.fsync(fd)
        except OSError:  # pragma: no cover - a system that does not flush folders
            pass
        finally:
            os.close(fd)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) atomically to ``path``."""
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> Path:
    """Write ``obj`` as JSON atomically to ``path`` (NaN is refused, keys kept in order)."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def read_json(path: str | os.PathLike, what: str = "JSON file", error: type[Exception] = DataFileError) -> Any:
    """The parsed content of a JSON file, or ``error`` naming the file and what it should have been.

    Parameters
    ----------
    path : path-like
    what : str
        What the file should be, for the message (``"results file"``, ``"model file"``).
    error : exception class
        Raised for a missing, unreadable, non-UTF-8 or incomplete file
        (`vsadyn.DataFileError` by default; a configuration's `ConfigError`, a
        detector file's `CheckpointError`).

    Returns
    -------
    object
        What ``json.loads`` gives (no schema check: the caller validates).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{p}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{p}: cannot read {what}: {exc}") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{p}: not a complete JSON {what} (truncated or corrupted?): {exc}") from exc


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (another process asking for it waits), where the system has one.

    The lock is a file ``.<name>.lock`` beside the folder (the folder's own content is untouched), locked with
    ``fcntl.flock`` on POSIX systems; elsewhere the block runs unlocked (the writes stay atomic, so two
    writers of the same content only do the work twice).
    """
    p = Path(folder)
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(p.parent / f".{p.name}.lock", "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
