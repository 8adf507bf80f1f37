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

A world's ``calibration_plan`` (`vsadyn.sim.config`) may add the calibration an
integrator runs (`calibration_entries`): the excitation at further levels
(split ``excitation`` at those levels) and a load identification with a known
test mass at the tool (split ``excitation_payload``). The paper's plan adds
nothing.

The excitation splits use the optimised trajectory shipped as
``vsadyn/sim/data/excitation.json`` when it exists (its ``val`` entry, if present,
for ``excitation_val``; otherwise the segment of the same series that follows
the ``excitation`` split). Without that file a seeded random Fourier series
inside the constraints is used, and a second one for ``excitation_val``.

Calibration and operation (`vsadyn.sim.effects`): given an ``operation``
configuration, the test splits are simulated in that world and every other
split in ``config`` (the calibration world), so identification, training and
tuning never see the operation world. Each world's recordings follow one
another on its session clock (``Scenario.session_time``), in file order, and
share the session's own draws (``Scenario.session_seed``, e.g. what the
offsets' zeroing at the session's start leaves).

Every recording draws from ``SeedSequence((seed, split index, level, k))``, so a
file does not depend on which other files are generated with it, nor on the
number of worker processes (tested). Files are written atomically, with fixed zip
timestamps so that the same seed gives bit-identical files. A second call with
the same protocol, seed, scale and configuration verifies the sha256 of every
file and reuses them; a missing or mismatching file is simulated again (alone:
a run's numbers do not depend on which other runs share its batch).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .. import __version__
from ..dataset import SPLITS, Dataset, file_ok, read_manifest, write_dataset, write_recording
from ..errors import ConfigError, DataFileError
from ..payload import Payload
from ..fileio import folder_lock
from ..recording import Recording
from ..twolink import TwoLinkParams
from .arm import nominal_arm, true_arm
from .config import config_hash, full_config
from ..excitation import load_excitation
from .motion import Reference, excitation_path, fourier_reference, random_fourier_coefficients
from .simulator import Scenario, simulate

__all__ = ["PROTOCOLS", "TEST_SPLITS", "PLAN_SPLITS", "calibration_entries", "generate_dataset", "protocol_scenarios"]

#: the splits simulated in the operation world when one is given
TEST_SPLITS = ("test_collision", "test_free")
#: the sessions of a protocol; each draws its own (``Scenario.session_seed``: the dataset seed and its index here)
SESSIONS = ("calibration", "operation")

#: split -> list of (level, [(duration [s], collision links or None for collision-free), ...], kind)
PROTOCOLS: dict[str, list[tuple[str, int, list[tuple[float, tuple | None]], str]]] = {
    "paper": (
        [("train_collision", 4, [(120.0, (0,)), (120.0, (1,))], "p2p"), ("train_free", 4, [(300.0, None)], "p2p")]
        + [("test_collision", lv, [(300.0, (0,)), (300.0, (1,))], "p2p") for lv in (4, 3, 2)]
        + [("test_free", lv, [(900.0, None)], "p2p") for lv in (4, 3, 2)]
        + [("excitation", 4, [(180.0, None)], "excitation"), ("excitation_val", 4, [(60.0, None)], "excitation")]
    ),
}


#: the random excitation's stream: after every split's (the paper's six; fixed, so that adding a split changes no file)
_FALLBACK_STREAM = 6
#: the splits a world's calibration plan adds (``calibration_plan``): the load identification
PLAN_SPLITS = ("excitation_payload",)


def plan_levels(plan: Mapping[str, Any]) -> list[int]:
    """The levels of a calibration plan's ``levels`` (``"4,3,2"``), checked: distinct, 1..4, 4 among them."""
    text = plan["levels"]
    try:
        levels = [int(x) for x in str(text).replace(" ", "").split(",") if x]
    except ValueError:
        levels = []
    if not levels or 4 not in levels or any(not 1 <= v <= 4 for v in levels) or len(set(levels)) != len(levels):
        raise ConfigError(f"calibration_plan.levels: expected distinct levels 1..4 including 4, e.g. '4,3,2', got "
                          f"{text!r}")
    return levels


def calibration_entries(cfg: Mapping[str, Any]) -> list[tuple[str, int, list[tuple[float, tuple | None]], str]]:
    """The calibration a world's ``calibration_plan`` adds to the protocol, as protocol entries.

    The excitation trajectory at each listed level other than 4 (split
    ``excitation``, ``excitation_s`` each; level 4's is the protocol's own),
    and with a test mass the same trajectory carrying it at each listed level
    (split ``excitation_payload``, ``payload_s`` each). They follow the
    protocol's splits on the calibration session's clock, so that the
    protocol's own files do not change.
    """
    plan = cfg["calibration_plan"]
    levels = plan_levels(plan)
    for key in ("excitation_s", "payload_s"):
        if not (isinstance(plan[key], (int, float)) and math.isfinite(plan[key]) and plan[key] > 0):
            raise ConfigError(f"calibration_plan.{key}: expected a duration > 0 [s], got {plan[key]!r}")
    if not (isinstance(plan["test_mass"], (int, float)) and math.isfinite(plan["test_mass"]) and plan["test_mass"] >= 0):
        raise ConfigError(f"calibration_plan.test_mass: expected a mass >= 0 [kg], got {plan['test_mass']!r}")
    if not (isinstance(plan["test_mass_point"], (int, float)) and 0 <= plan["test_mass_point"] <= 1.5):
        raise ConfigError(f"calibration_plan.test_mass_point: expected a share of link 2's length in [0, 1.5], got "
                          f"{plan['test_mass_point']!r}")
    if plan["uncalibrated"] not in ("table", "scaled"):
        raise ConfigError(f"calibration_plan.uncalibrated: expected 'table' or 'scaled', got {plan['uncalibrated']!r}")
    order = sorted(levels, reverse=True)
    out = [("excitation", lv, [(float(plan["excitation_s"]), None)], "excitation") for lv in order if lv != 4]
    if plan["test_mass"] > 0:
        out += [("excitation_payload", lv, [(float(plan["payload_s"]), None)], "excitation") for lv in order]
    return out


def _excitation_coeffs(seed: int, cfg: Mapping[str, Any], l1: float, l2: float) -> dict[str, Any]:
    """The excitation trajectories: ``{"train": coeffs, "val": coeffs or None, "source": ...}``."""
    shipped = load_excitation(excitation_path(cfg["excitation"]["file"]))
    if shipped is not None:
        return {"train": shipped, "val": shipped.get("val"), "source": shipped["source"]}
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _FALLBACK_STREAM, 0, 0]))
    tr = random_fourier_coefficients(rng, l1, l2, cfg["motion"], cfg["excitation"])
    va = random_fourier_coefficients(rng, l1, l2, cfg["motion"], cfg["excitation"])
    return {"train": tr, "val": va, "source": "random"}


def protocol_scenarios(
    protocol: str = "paper", seed: int = 0, scale: float = 1.0, config: Mapping[str, Any] | None = None,
    operation: bool = False, splits: Sequence[str] | None = None,
) -> list[Scenario]:
    """The scenarios of a protocol, in file order (see the module docstring).

    With ``operation`` the test splits form a session of their own (their
    ``meta["session"]`` is ``"operation"``, the others' ``"calibration"``);
    ``splits`` keeps only the named splits (their session clocks unchanged).

    Parameters
    ----------
    protocol : str
        One of `PROTOCOLS`.
    seed : int
        Entropy of every scenario.
    scale : float
        Factor on every duration of the protocol.
    config : mapping, optional
        Overrides of the default configuration.
    operation : bool
        The test splits form the operation session.
    splits : sequence of str, optional
        Keep only these splits.

    Returns
    -------
    list of Scenario
    """
    if protocol not in PROTOCOLS:
        raise ConfigError(f"protocol: expected one of {sorted(PROTOCOLS)}, got {protocol!r}")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise ConfigError(f"scale: expected a positive number, got {scale!r}")
    cfg = full_config(config)
    chunk = float(cfg["sim"]["chunk_duration"])
    fs = float(cfg["controller"]["rate"])
    warm = float(cfg["sim"]["warmup"])
    if chunk <= 0:
        raise ConfigError(f"sim.chunk_duration: expected > 0, got {chunk}")
    nominal = nominal_arm(cfg)
    l1, l2 = TwoLinkParams.from_model(nominal).link_lengths
    exc = None
    out: list[Scenario] = []
    clock = {"calibration": 0.0, "operation": 0.0}
    entries = list(PROTOCOLS[protocol]) + calibration_entries(cfg)
    known = {sp for sp, *_ in PROTOCOLS[protocol]} | set(PLAN_SPLITS)
    if splits is not None and not set(splits) <= known:
        raise ConfigError(f"splits: expected some of {sorted(known)}, got {sorted(set(splits) - known)}")
    plan = cfg["calibration_plan"]
    test_mass = Payload(float(plan["test_mass"]), (float(plan["test_mass_point"]) * l2, 0.0, 0.0)) \
        if float(plan["test_mass"]) > 0 else None
    for split, level, parts, kind in entries:
        session = "operation" if operation and split in TEST_SPLITS else "calibration"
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
                meta["session"] = session
                load = {}
                if split == "excitation_payload":  # the load identification: a known test mass, declared exactly
                    load = {"payload": test_mass, "declared_payload": test_mass}
                    meta["test_mass"] = test_mass.to_dict()
                sc = Scenario(
                    name=name, duration=d_chunk, seed=sseed, levels=(level, level), reference=ref,
                    collisions="random" if links is not None else [],
                    collision_links=tuple(links) if links is not None else (0, 1), meta=meta,
                    session_time=clock[session], session_seed=(int(seed), SESSIONS.index(session)), **load,
                )
                clock[session] += d_chunk
                if splits is None or split in splits:
                    out.append(sc)
                k += 1
                offset += d_chunk
    return out


class _Saver:
    """Sink of `simulate`: writes a recording into ``root`` and returns its manifest entry."""

    def __init__(self, root: str) -> None:
        self.root = root

    def __call__(self, rec: Recording) -> dict[str, Any]:
        return write_recording(rec, self.root, durable=False)  # durable before the manifest (write_dataset)


def _dataset_key(protocol: str, seed: int, scale: float, cfg: Mapping[str, Any],
                 operation: Mapping[str, Any] | None = None, splits: Sequence[str] | None = None) -> str:
    exc = load_excitation(excitation_path(cfg["excitation"]["file"]))
    key = {"protocol": protocol, "seed": int(seed), "scale": float(scale), "config": cfg,
           "version": __version__, "excitation": exc}
    if operation is not None:
        key["operation"] = operation
    if splits is not None:
        key["splits"] = sorted(splits)
    return config_hash(key)


def generate_dataset(
    protocol: str = "paper",
    out: str | Path = "runs/data",
    seed: int = 0,
    scale: float = 1.0,
    config: Mapping[str, Any] | None = None,
    n_workers: int | None = None,
    progress: bool = False,
    force: bool = False,
    operation: Mapping[str, Any] | None = None,
    splits: Sequence[str] | None = None,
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

    Processes that ask for the same folder at once take turns (`vsadyn.fileio.folder_lock`): the first
    simulates, the others reuse its files.
    operation : mapping, optional
        The operation world (a configuration, e.g. `vsadyn.sim.operation_world`):
        the test splits are simulated in it, every other split in ``config``.
    splits : sequence of str, optional
        Simulate and write only these splits.
    """
    cfg = full_config(config)
    op = None if operation is None else full_config(operation)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
    scenarios = protocol_scenarios(protocol, seed, scale, cfg, operation=op is not None, splits=splits)
    if not scenarios:
        raise ConfigError(f"splits {list(splits or [])}: no recordings to simulate")
    root = Path(out)
    key = _dataset_key(protocol, seed, scale, cfg, op, splits)
    with folder_lock(root):  # another process making the same folder finishes first; then its files are reused
        return _generate(protocol, root, key, seed, scale, cfg, op, scenarios, splits, n_workers, progress, force)


def _generate(protocol: str, root: Path, key: str, seed: int, scale: float, cfg: Mapping[str, Any],
              op: Mapping[str, Any] | None, scenarios: list, splits: Sequence[str] | None, n_workers: int | None,
              progress: bool, force: bool) -> Dataset:
    """`generate_dataset`'s work, under the folder's lock."""
    previous: dict[str, dict[str, Any]] = {}
    if not force and (root / "manifest.json").is_file():
        try:
            m = read_manifest(root)
        except DataFileError:
            m = None
        if m is not None and m["config_hash"] == key:
            previous = {e["name"]: e for e in m["files"] if file_ok(root, e)}
            if len(previous) == len(m["files"]) == len(scenarios):
                return Dataset(root=root, manifest=m)
    root.mkdir(parents=True, exist_ok=True)
    for sc in scenarios:
        sc.meta["config_hash"] = key
        sc.meta["dataset_seed"] = int(seed)
    todo = [sc for sc in scenarios if sc.name not in previous]
    nominal, true = nominal_arm(cfg), true_arm(cfg)
    worlds = None if op is None else [op if sc.meta["session"] == "operation" else cfg for sc in todo]
    made = simulate(todo, true, cfg, progress=progress, n_workers=n_workers, nominal=nominal,
                    sink=_Saver(str(root)), run_configs=worlds)
    by_name = dict(previous)
    by_name.update({e["name"]: e for e in made})
    entries = [by_name[sc.name] for sc in scenarios]
    return write_dataset(
        root, entries,
        name=f"{protocol}-seed{seed}-scale{scale:g}",
        protocol=protocol,
        seed=int(seed),
        scale=float(scale),
        config_hash=key,
        version=__version__,
        fs=float(cfg["controller"]["rate"]),
        assumptions="simulated DVSA arm; every number in 'config' is a stated assumption (vsadyn.sim.config)",
        config=cfg,
        # the robot as a lab knows it (nominal CAD model, the data sheet's stiffness table) and the simulated truth,
        # so that identification and validation need nothing but the dataset
        models={"nominal": nominal.to_dict(), "true": true.to_dict()},
        **({} if op is None else {"operation_config": op}),
        **({} if splits is None else {"splits": sorted(splits)}),
    )
