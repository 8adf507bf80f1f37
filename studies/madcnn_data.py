"""The comparison on the MAD-CNN authors' own DVSA recordings: ``python -m studies.compare --data-mat DIR``.

What it shows
-------------
The paper's protocol on the paper's data: every detector of `studies.compare`
that can run on what the files hold, trained and tuned at stiffness level 4
only and tested on 10 min of collisions and 15 min of free motion at each of
the levels 4, 3 and 2 (the paper counts 516 events and 45 min of free
motion in them), scored with the same evaluation
(`vsadyn.metrics`: alarms that hold 1 s, detection delay from the label
onset, false alarms per hour of free motion, a 0-20 ms causal filter sweep,
the paper's after-the-fact counts beside them, the operating points).

Data
----
`vsadyn.io.madcnn.madcnn_protocol` matches the folder's files to the splits:
``train_collision`` (the first 2 min of the link-1 and of the link-2 training
collision files), ``train_free`` (the level-4 free-motion file),
``test_collision`` and ``test_free`` per level. The authors' extra
``Collision_1st_link...`` file is in neither the paper's table nor their code
and is not used. ``dq`` is the causal velocity estimate the simulated robot
reports (`vsadyn.recording.causal_velocity`: the backward difference
low-passed at the simulator's ``sensors.velocity_cutoff``, 200 Hz), so that
the learned detectors read the same kind of signal as in the simulated
comparison; the positions are taken in radians (`vsadyn.io.madcnn`, units).

Detectors
---------
- Model-based (``MOB-const``, ``MOB-dyn``, ``KF``, ``Adaptive``,
  ``Adaptive-state``, ``KF-bias``; and the model in ``Hybrid`` and
  ``PI-Hybrid``): the files hold no motor side and no model torque, so a
  **rigid** link model ``tau_J = M(q) q'' + C(q, q') q' + g(q) + tau_f(q')``
  is identified on the level-4 free-motion file (`identification.identify_rigid`,
  weighted least squares, Coulomb + viscous joint friction): its first 80 %
  identify, its last 20 % validate (held-out torque RMSE in ``results.json``
  under ``identification``); the thresholds are tuned on the whole file. The
  observers read ``tau_J`` as the joint torque, measured directly (no
  stiffness rescaling). The kinematic structure is the simulated arm's nominal
  model (`vsadyn.sim.nominal_arm`: links of 0.30 m and 0.25 m in a vertical
  plane, ``q = 0`` along the horizontal). Those lengths are **this project's
  assumption** about the authors' arm, not published numbers. The identified
  base parameters absorb the masses, centres of mass, inertias and a constant
  offset of either joint's zero; they do not absorb a wrong length of link 1
  (it scales the links' inertial coupling against link 2's gravity torque),
  and whatever is not absorbed stays in the residual.
- Learned (``MAD-CNN``, its ablations, ``MNN``, ``1D-CNN``): trained on
  ``train_collision`` with the published recipe (30 epochs, Adam 1e-3, batch
  1000), channels ``[tau_J, q']`` per joint, 11 points at 10 ms; ``Hybrid``
  adds the identified observer's residual and the free motion; ``FM-Net``
  learns ``tau_J`` from the free motion only.
- Not run: ``Oracle`` (the files hold no true external torque, only the
  switch's label), ``MOB-true`` (no true model, no true payload: what only a
  simulation knows) and ``MOB-motor`` (no motor position or torque).
  ``Always-on`` and ``Never`` are the reference rows.

Without a contact signal each event's window opens `vsadyn.metrics.PRE_ONSET_MS`
(50 ms) before the label's onset, as on the other real robot (`studies.real`).

``--quick`` is a first look in minutes: the first `QUICK_TRAIN_S` of each
training collision file, `QUICK_FREE_S` of the free-motion file and
`QUICK_TEST_S` of each test file (cut where no event is on), and
`studies.protocol.QUICK_EPOCHS` epochs; a learned row that detects fewer than
half of its own training collisions learned nothing at that scale and is
marked, not reported (`studies.compare`'s rule).

Run
---
``python -m studies.compare --data-mat DIR --out OUT [--quick] [--seed N] [--methods ...]``.
Outputs in ``OUT``: ``results.json`` (schema 2, levels ``"4"``, ``"3"``,
``"2"``, ``"total"``), ``results.md``, ``identified_model.json``,
``figures/*.png``, ``figures.json``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from tqdm.auto import tqdm

from learned.training import torch_threads
from vsadyn import ArmModel, ConfigError, Recording, __version__, event_runs
from vsadyn.io.madcnn import MADCNN_FS, madcnn_protocol
from vsadyn.metrics import MAX_FA_PER_HOUR_FREE, PRE_ONSET_MS, SCALES, build_results, write_results
from vsadyn.sim import DEFAULT_CONFIG, nominal_arm

from . import report, protocol
from . import methods as registry

__all__ = ["METHODS", "NOT_RUN", "QUICK_TRAIN_S", "QUICK_FREE_S", "QUICK_TEST_S", "IDENTIFY_SHARE",
           "load_splits", "identify_arm", "build_detector", "check_args", "run"]

#: what cannot run on the authors' files, and why
NOT_RUN = {
    "MOB-motor": "the files hold no motor side (no motor position, no motor torque)",
    "Oracle": "the files hold no true external torque (only the collision switch's label)",
    # every other method that reads a simulation's truth (`studies.methods.needs_truth`): MOB-true
    **{m: "the files come with no true model of the robot and no true payload (what only a simulation knows)"
       for m in registry.needs_truth(protocol.METHODS) if m != "Oracle"},
    **{m: "the files log no stiffness level (the switch conditioning's input)" for m in protocol.OPT_IN},
}
#: the methods of `studies.compare` that run on the authors' files, in report order (the conditioned ones of
#: `studies.protocol.OPT_IN` need logged stiffness levels, which the files do not hold)
METHODS = tuple(m for m in protocol.METHODS if m not in NOT_RUN)
#: --quick: seconds kept from the start of each training collision file, the free-motion file, each test file
QUICK_TRAIN_S = 30.0
QUICK_FREE_S = 60.0
QUICK_TEST_S = 60.0
#: share of the free-motion file that identifies the rigid model (the rest validates it)
IDENTIFY_SHARE = 0.8
#: the simulated robot's velocity estimate cut-off [Hz] (its sensors' ``velocity_cutoff``)
VELOCITY_CUTOFF = float(DEFAULT_CONFIG["sensors"]["velocity_cutoff"])
#: the simulation-only options of `studies.compare`, refused with --data-mat
_SIM_OPTIONS = (("scenario", "--scenario"), ("worlds", "--worlds"), ("data", "--data"), ("scale", "--scale"),
                ("seeds", "--seeds"))


def check_args(p: Any, a: Any) -> None:
    """Refuse what ``--data-mat`` cannot do (one line ``error: ...``, exit 2): the simulation's options, and
    the methods in `NOT_RUN`."""
    given = [flag for attr, flag in _SIM_OPTIONS if getattr(a, attr, None) is not None]
    if given:
        p.error(f"--data-mat: runs on the authors' recordings; {', '.join(given)} belong to the simulated data "
                "(use --seed for the training seed)")
    if (a.backend, a.workers, a.address, a.threads) != ("local", 1, None, 1):
        p.error("--data-mat: runs its methods one after the other in this process; --backend, --workers, --address "
                "and --threads apply to the simulated comparison")
    if a.methods:
        bad = [m for m in a.methods if m in NOT_RUN]
        if bad:
            p.error(f"--data-mat: {bad} cannot run on the authors' recordings ("
                    + "; ".join(f"{m}: {NOT_RUN[m]}" for m in bad) + f"); choose from {list(METHODS)}")


def _head(rec: Recording, seconds: float) -> Recording:
    """The first ``seconds`` of ``rec``, cut where no event is on (before the event the cut would split)."""
    stop = min(rec.n_samples, int(round(seconds * rec.fs)))
    if stop < rec.n_samples and rec.label is not None and rec.label[stop - 1]:
        on, off = event_runs(rec.label)
        i = int(np.searchsorted(on, stop, side="right") - 1)
        stop = int(on[i]) if on[i] > 0 else int(off[i])
    if stop >= rec.n_samples:
        return rec
    out = rec.slice(0, stop)
    out.meta["n_events"] = out.n_events
    return out


def load_splits(root: str | Path, quick: bool) -> tuple[dict[str, Any], Any]:
    """The protocol's recordings: ``train_collision``, ``train_free`` and ``test[level]`` (collision + free).

    Every file is read (and checked) here, before anything is fitted or written.
    Returns ``(splits, data)`` with ``data`` the `vsadyn.io.madcnn.MadcnnData`.
    """
    data = madcnn_protocol(root, velocity_cutoff=VELOCITY_CUTOFF)
    train_c = data.select("train_collision")
    train_f = data.select("train_free")
    test = {lv: data.select("test_collision", lv) + data.select("test_free", lv) for lv in protocol.LEVELS}
    if quick:
        train_c = [_head(r, QUICK_TRAIN_S) for r in train_c]
        train_f = [_head(r, QUICK_FREE_S) for r in train_f]
        test = {lv: [_head(r, QUICK_TEST_S) for r in recs] for lv, recs in test.items()}
    if not any(r.n_events for r in train_c):
        raise ConfigError(f"{data.root}: the training collision files hold no collision event (label all 0)")
    return {"train_collision": train_c, "train_free": train_f, "test": test}, data


def identify_arm(train_free: Sequence[Recording], out: Path) -> tuple[ArmModel, dict[str, Any]]:
    """The rigid link model identified on the first `IDENTIFY_SHARE` of the free motion, validated on the rest.

    The nominal model (`vsadyn.sim.nominal_arm`) gives the kinematic structure
    only (`studies.methods.identify_arm` with ``rigid=True``). Saves
    ``out/identified_model.json``; returns (model, identification info).
    """
    fit, val = [], []
    for r in train_free:
        k = int(round(IDENTIFY_SHARE * r.n_samples))
        fit.append(r.slice(0, k))
        val.append(r.slice(k, r.n_samples))
    model, info = registry.identify_arm(fit, nominal_arm(DEFAULT_CONFIG), out, rigid=True, validation=val)
    info.update(kinematics="the simulated arm's nominal URDF (links 0.30 m and 0.25 m): an assumption about the "
                           "authors' arm", fit_share=IDENTIFY_SHARE)
    return model, info


def context(model: ArmModel | None, seed: int, quick: bool, progress: bool = False,
            epochs: int | None = None) -> registry.Context:
    """What the methods need of the authors' arm (`studies.methods.Context`): the identified rigid model, its
    measured joint torque as it is (no stiffness rescaling), the simulated protocol's training settings
    (``epochs`` when given, else `studies.protocol.QUICK_EPOCHS` with ``quick``, else the published 30)."""
    if epochs is None and quick:
        epochs = protocol.QUICK_EPOCHS
    return registry.Context(model=model, seed=seed, epochs=epochs,
                            estimator_epochs=registry.ESTIMATOR_EPOCHS if epochs is None else epochs,
                            estimator_options={"spacing_s": 0.005}, learned_options={"channels": ("tau_J", "dq")},
                            progress=progress)


def build_detector(name: str, model: ArmModel | None, seed: int, quick: bool, progress: bool = False,
                   epochs: int | None = None) -> Any:
    """A fresh detector for ``name`` (see `METHODS`) on the identified rigid model; ``tau_J`` read as measured."""
    if name in NOT_RUN:
        raise ConfigError(f"{name}: cannot run on the authors' recordings: {NOT_RUN[name]}")
    return registry.build(name, context(model, seed, quick, progress, epochs), among=METHODS)


def _summary(splits: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Rows ``split, level, minutes, events, files`` of the recordings used."""
    groups = [("train_collision", 4, splits["train_collision"]), ("train_free", 4, splits["train_free"])]
    for lv in protocol.LEVELS:
        for s in ("test_collision", "test_free"):
            groups.append((s, lv, [r for r in splits["test"][lv] if r.meta["split"] == s]))
    return [{"split": s, "level": lv, "minutes": round(sum(r.duration for r in recs) / 60.0, 3),
             "events": int(sum(r.n_events for r in recs)), "files": [r.meta["file"] for r in recs]}
            for s, lv, recs in groups]


def run(a: Any) -> dict[str, Any]:
    """The study on the parsed arguments of `studies.compare` (``a.data_mat`` set); returns the results object."""
    t_start = time.perf_counter()
    methods = [m for m in METHODS if a.methods is None or m in a.methods]
    seed = 0 if a.seed is None else int(a.seed)
    windows = {"reset_s": a.reset_s, "release_ms": a.release_ms, "pre_onset_ms": PRE_ONSET_MS}
    splits, data = load_splits(a.data_mat, a.quick)  # a missing or damaged file fails before anything is written
    out = Path(a.out)
    need_model = registry.needs_model(methods)
    model, ident = identify_arm(splits["train_free"], out) if need_model else (None, None)
    test = splits["test"]
    fs = MADCNN_FS
    ex_i = next((i for i, r in enumerate(test[4]) if r.n_events > 0), None)
    if ex_i is None:
        raise ConfigError(f"{data.root}: the level-4 test collision files hold no collision event")
    example = test[4][ex_i]
    rows: list[dict] = []
    info: dict[str, dict] = {}
    evals: dict[str, Any] = {}
    traces: dict[str, Any] = {}
    curves: dict[str, list] = {}
    points: dict[str, dict] = {}
    bar = tqdm(methods, desc="authors' recordings: methods", disable=not a.progress, unit="method")
    # the learned detectors train on up to two threads here, restored afterwards (one study, no cells)
    with torch_threads(max(1, min(2, os.cpu_count() or 1))):
        for name in bar:
            bar.set_postfix_str(name)
            spec = registry.method(name)
            det = build_detector(name, model, seed, a.quick, progress=a.progress, epochs=a.epochs)
            res = protocol.fit_and_evaluate(name, det, [r for s in spec.train for r in splits[s]], test, ex_i,
                                           a.quick or a.epochs is not None, windows)
            info[name], evals[name], traces[name] = res["info"], res["grid"], res["trace"]
            rows += res["rows"]
            if res["curve"] is None:
                points[name] = res["point"]
            else:
                curves[name] = res["curve"]
    wall = time.perf_counter() - t_start
    config = {
        "protocol": "paper",
        "data": "the MAD-CNN authors' DVSA recordings (.mat, 1 kHz, two joints, joint torque sensing)",
        "data_dir": str(data.root),
        "ignored_files": list(data.ignored),
        "seed": seed,
        "quick": bool(a.quick),
        "quick_seconds": {"train_collision": QUICK_TRAIN_S, "train_free": QUICK_FREE_S, "test": QUICK_TEST_S}
        if a.quick else None,
        "train_minutes": data.train_minutes,
        "units": "positions read as radians (vsadyn.io.madcnn)",
        "velocity": f"causal: backward difference low-passed at {VELOCITY_CUTOFF:g} Hz (vsadyn.recording.causal_velocity)",
        "library_version": __version__,
        "fs": fs,
        "levels": [str(lv) for lv in protocol.LEVELS],
        "cf_ms_sweep": list(protocol.SWEEP_MS),
        "wall_s": round(wall, 1),
        "data_summary": _summary(splits),
        "not_run": dict(NOT_RUN),
        "assumptions": "rigid link model identified on the level-4 free motion; kinematics (link lengths 0.30 m, "
                       "0.25 m) are this project's assumption about the authors' arm",
        "evaluation": {"reset_s": a.reset_s, "release_ms": a.release_ms, "pre_onset_ms": PRE_ONSET_MS,
                       "window": f"{PRE_ONSET_MS:g} ms before the label onset (the files hold no contact signal)",
                       "operating_point": "shortest causal filter with at most 10 false alarms per 45 min of free "
                                          "motion"},
        "preprocessing": "causal everywhere (causal velocity, training-set normalisation); paper-mode filter "
                         "reported beside causal",
    }
    extra: dict[str, Any] = {"tradeoff": {"fa_key": "FA_per_hour_free", "budget": MAX_FA_PER_HOUR_FREE,
                                          "scales": list(SCALES), "seed": seed, "curves": curves,
                                          "points": points}}
    if ident is not None:
        extra["identification"] = ident
    results = build_results(config, info, rows, **extra)
    notes = ["Not run on these recordings: " + "; ".join(f"{m} ({why})" for m, why in NOT_RUN.items()) + "."]
    write_results(out / "results.json", results)
    report.write_markdown(out / "results.md", results, main_cf=protocol.MAIN_CF,
                          title="Collision detection comparison on the MAD-CNN authors' recordings", notes=notes)
    res0 = {"tradeoff": {"curves": curves, "points": points}, "evals": evals, "example": example, "traces": traces}
    protocol.publish(out, results, rows, info, res0, wall)
    return results
