"""The paper's data protocol: splits, files, caching.

``generate_dataset(protocol="paper", out=DIR, seed=0, scale=1.0)`` simulates the
splits below (durations times ``scale``), cutting long ones into recordings of
at most ``sim.chunk_duration`` seconds, and writes::

    DIR/<split>_L<level>_<k>.npz     one Recording per file, k = 000, 001, ... within (split, level)
    DIR/manifest.json                name, protocol, seed, scale, config_hash, version, and per file:
                                     file, name, split, level, duration, events, sha256

=================  =====  ===================================================  ===========
split              level  content                                              duration
=================  =====  ===================================================  ===========
train_collision    4      random collisions, first half link 1, second link 2  240 s
train_free         4      collision-free point-to-point motion                 300 s
test_collision     4,3,2  random collisions, half link 1, half link 2          600 s each
test_free          4,3,2  collision-free point-to-point motion                 900 s each
excitation         4      Fourier excitation (identification), collision-free  180 s
excitation_val     4      a second excitation segment / trajectory             60 s
=================  =====  ===================================================  ===========

The excitation splits use the optimised trajectory shipped as
``vsadyn/data/excitation.json`` when it exists (its ``val`` entry, if present,
for ``excitation_val``; otherwise the segment of the same series that follows
the ``excitation`` split). Without that file a seeded random Fourier series
inside the constraints is used, and a second one for ``excitation_val``.

Every recording draws from ``SeedSequence((seed, split index, level, k))``, so a
file does not depend on which other files are generated with it, nor on the
number of worker processes (tested). Files are written atomically, with fixed zip
timestamps so that the same seed gives bit-identical files. A second call with
the same protocol, seed, scale and configuration verifies the sha256 of every
file and reuses them; a missing or mismatching file is simulated again (alone:
a run's numbers do not depend on which other runs share its batch).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .config import config_hash, default_config, merge_config
from .errors import ConfigError, DataFileError
from .fileio import atomic_write, atomic_write_json
from .model import ArmModel
from .motion import Reference, excitation_path, fourier_reference, load_excitation, random_fourier_coefficients
from .recording import Recording
from .sim import VERSION, Scenario, simulate
from .twolink import TwoLinkParams

__all__ = ["SPLITS", "PROTOCOLS", "Dataset", "generate_dataset", "load_dataset", "protocol_scenarios",
           "recording_bytes", "MANIFEST_FORMAT"]

MANIFEST_FORMAT = "vsadyn.Dataset"
SPLITS = ("train_collision", "train_free", "test_collision", "test_free", "excitation", "excitation_val")

#: split -> list of (level, [(duration [s], collision links or None for collision-free), ...], kind)
PROTOCOLS: dict[str, list[tuple[str, int, list[tuple[float, tuple | None]], str]]] = {
    "paper": (
        [("train_collision", 4, [(120.0, (0,)), (120.0, (1,))], "p2p"), ("train_free", 4, [(300.0, None)], "p2p")]
        + [("test_collision", lv, [(300.0, (0,)), (300.0, (1,))], "p2p") for lv in (4, 3, 2)]
        + [("test_free", lv, [(900.0, None)], "p2p") for lv in (4, 3, 2)]
        + [("excitation", 4, [(180.0, None)], "excitation"), ("excitation_val", 4, [(60.0, None)], "excitation")]
    ),
}


def _excitation_coeffs(seed: int, cfg: Mapping[str, Any], l1: float, l2: float) -> dict[str, Any]:
    """The excitation trajectories: ``{"train": coeffs, "val": coeffs or None, "source": ...}``."""
    shipped = load_excitation(excitation_path(cfg["excitation"]["file"]))
    if shipped is not None:
        return {"train": shipped, "val": shipped.get("val"), "source": shipped["source"]}
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), len(SPLITS), 0, 0]))
    tr = random_fourier_coefficients(rng, l1, l2, cfg["motion"], cfg["excitation"])
    va = random_fourier_coefficients(rng, l1, l2, cfg["motion"], cfg["excitation"])
    return {"train": tr, "val": va, "source": "random"}


def protocol_scenarios(
    protocol: str = "paper", seed: int = 0, scale: float = 1.0, config: Mapping[str, Any] | None = None
) -> list[Scenario]:
    """The scenarios of a protocol, in file order (see the module docstring)."""
    if protocol not in PROTOCOLS:
        raise ConfigError(f"protocol: expected one of {sorted(PROTOCOLS)}, got {protocol!r}")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise ConfigError(f"scale: expected a positive number, got {scale!r}")
    cfg = default_config() if config is None else merge_config(default_config(), config)
    chunk = float(cfg["sim"]["chunk_duration"])
    fs = float(cfg["controller"]["rate"])
    warm = float(cfg["sim"]["warmup"])
    if chunk <= 0:
        raise ConfigError(f"sim.chunk_duration: expected > 0, got {chunk}")
    nominal = ArmModel.nominal(cfg)
    l1, l2 = TwoLinkParams.from_model(nominal).link_lengths
    exc = None
    out: list[Scenario] = []
    for split, level, parts, kind in PROTOCOLS[protocol]:
        k = 0
        offset = 0.0
        for dur, links in parts:
            d = dur * scale
            n_chunks = max(1, math.ceil(d / chunk - 1e-9))
            d_chunk = round(d / n_chunks * fs) / fs
            if d_chunk <= 0:
                raise ConfigError(f"scale {scale}: split {split} would have empty recordings")
            for _ in range(n_chunks):
                name = f"{split}_L{level}_{k:03d}"
                sseed = (int(seed), SPLITS.index(split), int(level), k)
                meta = {"split": split, "level": int(level), "protocol": protocol, "index": k,
                        "collision_links": [] if links is None else list(links)}
                ref = None
                if kind == "excitation":
                    if exc is None:
                        exc = _excitation_coeffs(seed, cfg, l1, l2)
                    coeffs = exc["train"]
                    start = offset
                    if split == "excitation_val":
                        if exc["val"] is not None:
                            coeffs = exc["val"]
                        else:
                            start = offset + 180.0 * scale
                    n = int(round((d_chunk + warm) * fs)) + 2
                    r = fourier_reference(coeffs, coeffs["base_freq"], n / fs, fs, coeffs["q0"], t0=start - warm)
                    ref = Reference(r.t - start, r.q, r.dq, r.ddq)
                    meta["excitation"] = {"source": exc["source"], "start": start,
                                          "base_freq": coeffs["base_freq"]}
                out.append(Scenario(
                    name=name, duration=d_chunk, seed=sseed, levels=(level, level), reference=ref,
                    collisions="random" if links is not None else [],
                    collision_links=tuple(links) if links is not None else (0, 1), meta=meta,
                ))
                k += 1
                offset += d_chunk
    return out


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


class _Saver:
    """Sink of `simulate`: writes a recording into ``root`` and returns its manifest entry."""

    def __init__(self, root: str) -> None:
        self.root = root

    def __call__(self, rec: Recording) -> dict[str, Any]:
        data = recording_bytes(rec)
        fname = f"{rec.meta['name']}.npz"
        atomic_write(Path(self.root) / fname, lambda fh: fh.write(data))
        return {
            "file": fname,
            "name": rec.meta["name"],
            "split": rec.meta["split"],
            "level": int(rec.meta["level"]),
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
        if level is not None and int(level) not in (1, 2, 3, 4):
            from .errors import StiffnessLevelError

            raise StiffnessLevelError(f"level: expected 1..4, got {level!r}")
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


def _dataset_key(protocol: str, seed: int, scale: float, cfg: Mapping[str, Any]) -> str:
    exc = load_excitation(excitation_path(cfg["excitation"]["file"]))
    return config_hash({"protocol": protocol, "seed": int(seed), "scale": float(scale), "config": cfg,
                        "version": VERSION, "excitation": exc})


def _file_ok(root: Path, entry: Mapping[str, Any]) -> bool:
    p = root / entry["file"]
    return p.is_file() and _sha256(p) == entry["sha256"]


def _verify(root: Path, manifest: Mapping[str, Any]) -> None:
    for e in manifest["files"]:
        p = root / e["file"]
        if not p.is_file():
            raise DataFileError(f"{p}: listed in the manifest but missing")
        if _sha256(p) != e["sha256"]:
            raise DataFileError(f"{p}: sha256 does not match the manifest (truncated or corrupted)")


def _read_manifest(root: Path) -> dict[str, Any]:
    mp = root / "manifest.json"
    if not mp.is_file():
        raise DataFileError(f"{mp}: no dataset manifest")
    try:
        m = json.loads(mp.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataFileError(f"{mp}: corrupted manifest (not JSON): {exc}") from exc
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
    """
    root = Path(root)
    m = _read_manifest(root)
    if verify:
        _verify(root, m)
    return Dataset(root=root, manifest=m)


def generate_dataset(
    protocol: str = "paper",
    out: str | Path = "runs/data",
    seed: int = 0,
    scale: float = 1.0,
    config: Mapping[str, Any] | None = None,
    n_workers: int | None = None,
    progress: bool = False,
    force: bool = False,
) -> Dataset:
    """Simulate a protocol's splits into ``out`` (or reuse the files of an identical earlier run).

    Parameters
    ----------
    protocol : str
        ``"paper"`` (see the module docstring).
    out : path
        Dataset folder (created).
    seed : int
    scale : float
        Multiplies every duration (0.05 gives a quick dataset).
    config : mapping, optional
        Overrides of the default configuration.
    n_workers : int, optional
        Worker processes (never changes the files).
    progress : bool
        tqdm progress bars.
    force : bool
        Regenerate even if an identical dataset is present.
    """
    cfg = default_config() if config is None else merge_config(default_config(), config)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
    scenarios = protocol_scenarios(protocol, seed, scale, cfg)
    root = Path(out)
    key = _dataset_key(protocol, seed, scale, cfg)
    previous: dict[str, dict[str, Any]] = {}
    if not force and (root / "manifest.json").is_file():
        try:
            m = _read_manifest(root)
        except DataFileError:
            m = None
        if m is not None and m["config_hash"] == key:
            previous = {e["name"]: e for e in m["files"] if _file_ok(root, e)}
            if len(previous) == len(m["files"]) == len(scenarios):
                return Dataset(root=root, manifest=m)
    root.mkdir(parents=True, exist_ok=True)
    for sc in scenarios:
        sc.meta["config_hash"] = key
        sc.meta["dataset_seed"] = int(seed)
    todo = [sc for sc in scenarios if sc.name not in previous]
    made = simulate(todo, ArmModel.true_plant(cfg), cfg, progress=progress, n_workers=n_workers,
                    nominal=ArmModel.nominal(cfg), sink=_Saver(str(root)))
    by_name = dict(previous)
    by_name.update({e["name"]: e for e in made})
    entries = [by_name[sc.name] for sc in scenarios]
    manifest = {
        "format": MANIFEST_FORMAT,
        "name": f"{protocol}-seed{seed}-scale{scale:g}",
        "protocol": protocol,
        "seed": int(seed),
        "scale": float(scale),
        "config_hash": key,
        "version": VERSION,
        "fs": float(cfg["controller"]["rate"]),
        "assumptions": "simulated DVSA arm; every number in 'config' is a stated assumption (vsadyn.config)",
        "config": cfg,
        "files": entries,
    }
    atomic_write_json(root / "manifest.json", manifest)
    return Dataset(root=root, manifest=manifest)
