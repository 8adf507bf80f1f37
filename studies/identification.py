"""How close the identified model comes to the noise floor in a world, with every identification block and without each.

Usage::

    python -m studies.identification --out runs/identification [--scenario realistic] [--scale 1.0]
        [--seed 0] [--data DIR] [--quick] [--no-progress]

The calibration session of the scenario's world (`vsadyn.sim.load_worlds`) is
simulated (or reused from ``--data``): the protocol's ``train_free``,
``excitation`` and ``excitation_val`` at level 4 and ``test_free`` at levels
4, 3 and 2 (free motion at every level the protocol tests, recorded in the
calibration session as a lab records what it identifies from). Identification
(`identification.identify`) reads ``train_free`` + ``excitation`` at level 4
(their level-4 stretches) and, for the other levels, the first half of each
level's ``test_free`` recordings and the stretches of the level-4 recordings at
that level (the logged switches). Held out: ``excitation_val`` (level 4, the
protocol's validation) and the second half of each level's ``test_free``.

Rows (configurations): ``none`` (the plain procedure, level 4 only: what the
registry did before the blocks), ``all`` (every block of
`identification.blocks.BLOCKS`, every level), and ``all - <block>`` for each
block (the effect that block absorbs comes back). Each row gives the held-out
joint-torque RMSE per joint over the sensor's white-noise floor (the world's
``sensors.tau_J_noise``) at every level; the goal is at most 1.5. Each block's
excitation report (condition number, the share of each column's variance the
rest leaves, what was not fitted) is in the JSON.

Beside it, what a detector sees: the link-side momentum observer's residual
(`observers.MomentumObserver`, K_O = 50/s, reading the reported torque with the
robot's table) on the same held-out free motion, per level, its standard
deviation about its mean and the 99.9 % quantile of its distance from the mean
[N m] (``observer`` in the JSON and the second table).

Writes ``identification.md`` and ``identification.json`` to ``--out``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from identification import identify, level_stretches
from identification.blocks import BLOCKS
from vsadyn import Recording
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.sim import generate_dataset, nominal_arm, true_arm
from vsadyn.sim.config import config_hash
from vsadyn.sim.config import load_worlds

from . import protocol
from .markdown import fmt, table
from .methods import other_level_stretches

__all__ = ["run", "main", "configurations", "split_halves", "GOAL"]

#: the goal: held-out RMSE at most this many noise floors
GOAL = 1.5
#: the levels the protocol tests
LEVELS = (4, 3, 2)
#: the observer's residual is read from this long after each recording's start [s]
OBSERVER_START_S = 0.5
#: ``--quick``'s scale of the protocol's durations
QUICK_SCALE = 0.2


def configurations() -> dict[str, dict[str, Any]]:
    """Row name -> identify options: none, all, and all but one block at a time."""
    out = {"none": {"blocks": (), "levels": False}, "all": {"blocks": BLOCKS, "levels": True}}
    for b in BLOCKS:
        out[f"all - {b}"] = {"blocks": tuple(x for x in BLOCKS if x != b), "levels": True}
    return out


def split_halves(recs: Sequence[Recording]) -> tuple[list[Recording], list[Recording]]:
    """Each recording cut in two halves in time: (first halves, second halves)."""
    first, second = [], []
    for r in recs:
        h = r.n_samples // 2
        first.append(r.slice(0, h))
        second.append(r.slice(h, r.n_samples))
    return first, second


def _at(recs: Sequence[Recording], level: int) -> list[Recording]:
    """The stretches of ``recs`` at ``level`` on every sample."""
    return [r for r in level_stretches(list(recs), level=level)
            if r.stiffness_level is not None and np.all(r.stiffness_level == level)]


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, simulate (or reuse) the calibration session, identify, validate, write ``--out``."""
    p = build_parser()
    a = p.parse_args(argv)
    if a.scale is not None and not (math.isfinite(a.scale) and a.scale > 0):
        p.error(f"--scale: expected a positive factor, got {a.scale}")
    if a.seed < 0:
        p.error(f"--seed: expected a non-negative integer, got {a.seed}")
    scenario = protocol.world_file(a.scenario)
    cal, _ = load_worlds(scenario)  # a bad scenario fails here, before anything is written
    scale = a.scale if a.scale is not None else (QUICK_SCALE if a.quick else 1.0)
    out = Path(a.out)
    data = out / "data" / f"calibration-seed{a.seed}-scale{scale:g}-{config_hash(cal)}" if a.data is None \
        else Path(a.data)
    t0 = time.perf_counter()
    ds = generate_dataset(protocol="paper", out=data,
                          seed=a.seed, scale=scale, config=cal, progress=a.progress,
                          splits=["train_free", "excitation", "excitation_val", "test_free"])
    nominal, true = nominal_arm(cal), true_arm(cal)
    floor = np.asarray(cal["sensors"]["tau_J_noise"], dtype=np.float64)
    train4 = ds.select(split="train_free", level=4) + ds.select(split="excitation", level=4)
    free = {lv: split_halves(ds.select(split="test_free", level=lv)) for lv in LEVELS}
    held = {4: {"excitation_val": _at(ds.select(split="excitation_val", level=4), 4),
                "test_free": _at(free[4][1], 4)}}
    for lv in LEVELS[1:]:
        held[lv] = {"test_free": _at(free[lv][1], lv)}
    others = other_level_stretches(train4, 4, nominal.n_levels)
    for lv in LEVELS[1:]:
        others[lv] = others.get(lv, []) + _at(free[lv][0], lv)
    rows: list[dict[str, Any]] = []
    reports: dict[str, Any] = {}
    for name, cfg in configurations().items():
        t1 = time.perf_counter()
        res = identify(level_stretches(train4), nominal, blocks=cfg["blocks"],
                       other_levels=others if cfg["levels"] else None)
        row: dict[str, Any] = {"config": name, "blocks": list(cfg["blocks"]), "levels_fitted": bool(cfg["levels"])}
        for lv, sets in held.items():
            for which, recs in sets.items():
                if not recs:
                    continue
                v = res.validate(recs, noise_floor=floor, level=lv)
                row[f"L{lv} {which}"] = v["tau_J"]["rmse_over_noise"]
                row[f"L{lv} {which} centred"] = v["tau_J"]["rmse_centred_over_noise"]
                row[f"L{lv} {which} mean error"] = v["tau_J"]["mean_error"]
        from observers import MomentumObserver

        obs = {}
        for lv, sets in held.items():
            recs = sets["test_free"]
            if not recs:
                continue
            k0 = int(OBSERVER_START_S * recs[0].fs)
            r = np.concatenate([MomentumObserver(res.model, reported_stiffness=cal["actuator"]["stiffness"])
                                .residual(x)[k0:] for x in recs])
            dev = np.abs(r - r.mean(axis=0))
            obs[f"L{lv}"] = {"std": r.std(axis=0).tolist(), "q99.9": np.quantile(dev, 0.999, axis=0).tolist()}
        row["observer"] = obs
        row["seconds"] = round(time.perf_counter() - t1, 1)
        rows.append(row)
        reports[name] = {"blocks": res.report.get("blocks"), "stiffness_measured": res.report["stiffness_measured"],
                         "stiffness_note": res.report["stiffness_note"],
                         "validation_parameter_errors": res.validate(held[4]["excitation_val"], true_model=true,
                                                                     noise_floor=floor)["parameter_errors"]
                         if held[4]["excitation_val"] else None}
        if a.progress:
            print(f"{name}: " + ", ".join(f"{k} {np.round(v, 3).tolist()}" for k, v in row.items()
                                          if k.startswith("L")), flush=True)
    cols = [k for k in rows[0] if k.startswith("L") and not k.endswith("mean error")]
    best = next(r for r in rows if r["config"] == "all")
    results = {
        "scenario": str(a.scenario), "seed": a.seed, "scale": scale, "dataset": str(ds.root),
        "noise_floor": floor.tolist(), "noise_floor_source": "the world's sensors.tau_J_noise (white noise)",
        "goal": GOAL, "columns": cols, "rows": rows, "reports": reports,
        "within_goal": {c: bool(np.all(np.asarray(best[c]) <= GOAL)) for c in cols},
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "identification.json", results)
    atomic_write_text(out / "identification.md", markdown(results))
    print(f"wrote {out / 'identification.md'} and identification.json ({results['wall_s']} s)")
    return results


def markdown(results: dict[str, Any]) -> str:
    """The report: one row per configuration, RMSE / noise floor per joint at each level and held-out set."""
    cols = results["columns"]
    lines = [f"# Identification against the noise floor ({results['scenario']}, seed {results['seed']}, "
             f"scale {results['scale']:g})", "",
             f"Held-out joint-torque RMSE over the white-noise floor {results['noise_floor']} N m, per joint "
             f"(joint 1 / joint 2); goal <= {results['goal']:g}. `none`: the plain procedure (level 4 only); "
             "`all`: every block, every level; `all - X`: every block but X. A `centred` column takes each held-out "
             "recording's own mean error off (a drifting offset of the reported torque, which no model of the arm "
             "holds; the mean errors are in the JSON).", ""]
    body = [[r["config"]] + [" / ".join(fmt(x, 2) for x in r[c]) if c in r else "-" for c in cols]
            for r in results["rows"]]
    lines += table(["configuration"] + cols, body)
    lines += ["Within the goal with every block: " + ", ".join(f"{c}: {'yes' if v else 'no'}"
                                                            for c, v in results["within_goal"].items()), ""]
    lv_keys = list(results["rows"][0].get("observer", {}))
    if lv_keys:
        lines += ["## The momentum observer's residual on the held-out free motion [N m]", "",
                  "Standard deviation about its mean and 99.9 % quantile of the distance from it, joint 1 / joint 2.",
                  ""]
        body = [[r["config"]] + [" / ".join(fmt(x, 3) for x in r["observer"][k][w]) for k in lv_keys
                                 for w in ("std", "q99.9")] for r in results["rows"]]
        lines += table(["configuration"] + [f"{k} {w}" for k in lv_keys for w in ("std", "q99.9")], body)
    rep = results["reports"].get("all", {}).get("blocks") or {}
    exc = rep.get("excitation", {})
    if exc:
        lines += ["## Excitation of the link-side blocks (every block)", ""]
        body = [[b, fmt(e["condition"], 1), ", ".join(e["fitted"]) or "-", ", ".join(e["dropped"]) or "-",
                 ", ".join(fmt(s, 3) for s in e["share"])] for b, e in exc.items()]
        lines += table(["block", "condition", "fitted", "not fitted", "share of variance"], body)
    return "\n".join(lines) + "\n"


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.identification", __doc__)
    p.add_argument("--out", default="runs/identification", help="output folder")
    p.add_argument("--scenario", default="realistic", help="a shipped world's name or a scenario file")
    p.add_argument("--scale", type=float, default=None, help="the protocol's durations times this (default 1, "
                   f"or {QUICK_SCALE} with --quick)")
    p.add_argument("--seed", type=int, default=0, help="the simulation's seed")
    p.add_argument("--data", default=None, help="the dataset folder (reused when it holds this very dataset; "
                   "default: OUT/data/calibration-seed<S>-scale<X>-<config hash>)")
    p.add_argument("--quick", action="store_true", help=f"the protocol at scale {QUICK_SCALE}")
    add_progress(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
