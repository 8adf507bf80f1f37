"""The main comparison: model-based, learned and hybrid collision detectors on the same DVSA data.

What it shows
-------------
On the paper's protocol (train on 4 min of level-4 collisions, or on 5 min of
level-4 free motion for the model-based detectors; test on 10 min of
collisions and 15 min of free motion at each of the levels 4, 3, 2), every
detector is scored with one evaluation, the robot's (`vsadyn.metrics`): a
filtered positive raises an alarm that holds for 1 s; an alarm that starts in
an event's window (from the true contact start to the event's end) detects
it, with the delay (DD) from the label onset; every other alarm, but those
within 300 ms after an event (release alarms), is a false alarm, counted per
hour of motion. Detection failures (DFn), DD (with and without the misses in
it) and false alarms per level and in total, with no continuous filter and
with a 15 ms causal filter; the paper's own evaluation (after-the-fact filter,
rising edges) beside it; a 0-20 ms filter sweep for every detector; each
detector's operating point (shortest causal filter with at most 10 false
alarms per 45 min of free motion); and each detector's trade-off curve
(detected share against false alarms, its threshold scaled 0.5-3x at its
operating filter); and, beside each operating point, the detection at the
false-alarm budget at 0 and 20 ms (`vsadyn.metrics.detection_at_budget`: the
lowest of the score's own free-motion values within the budget, a ceiling since
it is chosen on the test free motion; it ranks probabilities too). Always-on
and Never are reference rows beside the oracle.

The model-based detectors run on the model **identified** from the level-4
free-motion and excitation recordings, never on the simulator's truth. The
reference row ``MOB-true`` beside the oracle is MOB-const (the same gain,
constant threshold, tuned on the same free motion) on the world's **true**
model (`vsadyn.sim.true_arm`) reading each recording's true payload: what
exact rigid-body, actuator and payload parameters buy, and no ceiling (the
true model holds none of the unmodelled effects' terms). Its truth is the
operation world's true arm, the one the test data come from (`prepare_seed`
stores it); in every shipped scenario that is the calibration world's, as the
two worlds differ only in their session and effects, which the true arm does
not hold.
Beside the paper's detectors, those built to survive a world that differs
from the model (`studies.methods.ROBUST`: ``Adaptive``, ``Adaptive-state``, ``KF-bias``,
``FM-Net``, ``PI-Hybrid``; `observers.adaptive`, `learned.estimator`) train
on the same level-4 free motion only, no collision data.

Run
---
``make compare`` (full paper scale, one seed, the ideal and the realistic world), or::

    python -m studies.compare --out runs/compare [--seed N | --seeds 0 1 2] [--scale F]
        [--quick] [--methods MOB-dyn MAD-CNN ...] [--scenario FILE | --worlds ideal realistic] [--data DIR]

The switch guard (`vsadyn.SwitchGuard`) beside the plain rows: ``--switch-guard
WINDOW_S [FACTOR]`` (repeatable) adds, for each selected method but
``Always-on`` and ``Never``, a row of its detector behind the guard, on the
same fit: for ``WINDOW_S`` seconds (at most 0.15) after each logged level
switch its alarm is blanked (row ``NAME+blankWms``, ``W`` in ms) or, with
``FACTOR``, its threshold raised that many times (``NAME+raiseFxWms``; the
oracle is blanked only). A guarded name may also be given in ``--methods``.
A guarded row is of its base's family; collisions inside a guard window still
count as events, and each guarded method's entry in ``results.json`` says how
many events the windows touch and how many of them the plain and the guarded
detector miss (``guard``). Without the option the rows are the plain ones::

    python -m studies.compare --worlds realistic --scale 0.5 --methods MOB-motor Hybrid Oracle
        --switch-guard 0.15 --switch-guard 0.15 1.5 --out runs/guard

or, on the MAD-CNN authors' own recordings instead of simulated data (`studies.madcnn_data`)::

    python -m studies.compare --data-mat DIR --out runs/compare-mat [--quick] [--seed N] [--methods ...]

Outputs in ``--out``: ``results.json`` (schema 2), ``results.md``,
``identified_model.json``, ``figures/*.png``. A scenario file may describe a
calibration and an operation world (`vsadyn.sim.load_worlds`): everything is
identified, trained and tuned in the first, tested in the second. With
``--worlds`` each world's outputs go to ``OUT/<world>/`` and the worlds are
reported side by side in ``OUT/worlds.md``, ``OUT/worlds.json`` and
``OUT/figures/worlds.png``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vsadyn import ConfigError, __version__
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.metrics import (
    CEILING_NOTE,
    MAX_FA_PER_HOUR_FREE,
    SCALES,
    build_results,
    mean_over_seeds,
    write_results,
)
from vsadyn.sim import (
    config_hash,
    load_worlds,
)

from . import methods as registry
from . import report
from .fitcache import (add_fit_cache_options, clear_if_asked, fit_cache_root)
from .cells import add_backend_options, backend_options, check_backend_args
# the protocol's names, here too for the callers of the comparison's module
from .protocol import (  # noqa: F401
    ALL_METHODS,
    BUDGET_CF,
    ESTIMATOR_MIN_GAIN,
    LEARNED_MIN_TRAIN_SHARE,
    LEVELS,
    MAIN_CF,
    METHODS,
    OPT_IN,
    QUICK_EPOCHS,
    QUICK_SCALE,
    QUICK_TRAIN_SCALE,
    SCENARIOS_DIR,
    SWEEP_MS,
    effects_on,
    pool_strength,
    add_evaluation_options,
    build_detector,
    check_common_args,
    fit_and_evaluate,
    identify_arm,
    learned_something,
    method_cell,
    parse_switch_guard,
    prepare_seed,
    quick_training_collisions,
    relabelled,
    run_grid,
    run_seed,
    publish,
    seed_data,
    selected_methods,
    simulated_context,
    world_blocks,
    world_file,
)

#: the comparison's own names; the protocol's (`studies.protocol`) are importable from here too, as before
__all__ = ["build_parser", "main", "parse_args", "run", "worlds_report"]


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.compare", __doc__)
    p.add_argument("--out", default="runs/compare", help="output folder")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--seed", type=int, default=None, help="one seed (data and training); 0 if neither is given")
    g.add_argument("--seeds", type=int, nargs="+", help="several seeds: results are their mean and spread")
    p.add_argument("--scale", type=float, default=None,
                   help="shrink every duration of the protocol (1, or 0.04 with --quick, if not given)")
    p.add_argument("--quick", action="store_true",
                   help=f"a first look in minutes: test data at scale {QUICK_SCALE}, the learned detectors' training "
                        f"collisions at {QUICK_TRAIN_SCALE}, {QUICK_EPOCHS} epochs; learned rows that learned nothing "
                        "are marked, not reported")
    p.add_argument("--methods", "--method", dest="methods", nargs="+", default=None,
                   help=f"subset of {' '.join(METHODS)} (all of them by default), or of these, run only when named: "
                        f"{' '.join(OPT_IN)}; a guarded name such as MOB-motor+blank100ms or MOB-motor+raise3x100ms "
                        "(see --switch-guard) runs that method behind a switch guard; a detector class of your own "
                        "as module:Class (importable from where you run; studies.methods.external_method)")
    p.add_argument("--switch-guard", nargs="+", action="append", default=None, metavar=("WINDOW_S", "FACTOR"),
                   help="beside each selected method (not Always-on and Never; the Oracle blanked only) a guarded "
                        "row, its detector behind "
                        "vsadyn.SwitchGuard on the same fit: for WINDOW_S seconds (at most 0.15) after each logged "
                        "level switch its alarm is blanked, or with FACTOR (> 1) its threshold raised FACTOR times; "
                        "rows NAME+blankWms or NAME+raiseFxWms (W in ms), of NAME's family; repeat the option for "
                        "several guards (none if not given: the plain rows only)")
    p.add_argument("--epochs", type=int, default=None,
                   help=f"the learned detectors' training epochs (the published 30, {QUICK_EPOCHS} with --quick, if "
                        "not given); fewer than published mark a learned row that learned nothing, as --quick does")
    w = p.add_mutually_exclusive_group()
    w.add_argument("--scenario", default=None,
                   help="a scenario file: overrides of the simulated world, or a calibration and an operation world")
    w.add_argument("--worlds", nargs="+", default=None,
                   help="run the comparison in each of these worlds (names of studies/scenarios/*.json, e.g. "
                        "'ideal realistic', or scenario files) and report them side by side")
    p.add_argument("--data", "--cache", dest="data", default=None,
                   help="where generated datasets are cached, by content hash (OUT/data if not given); with "
                        "--backend ray on a cluster, a folder every node sees")
    add_fit_cache_options(p)
    p.add_argument("--data-mat", default=None, metavar="DIR",
                   help="run on the MAD-CNN authors' .mat recordings in DIR instead of simulated data "
                        "(studies.madcnn_data; not with --scenario, --worlds, --data, --scale, --seeds)")
    add_evaluation_options(p)
    add_backend_options(p)
    add_progress(p)
    return p


def parse_args(argv: Sequence[str] | None = None):
    p = build_parser()
    a = p.parse_args(argv)
    check_common_args(p, a)
    check_backend_args(p, a)
    if a.seeds is not None and any(s < 0 for s in a.seeds) or a.seed is not None and a.seed < 0:
        p.error("--seed/--seeds: expected non-negative integers")
    if a.epochs is not None and a.epochs < 1:
        p.error(f"--epochs: expected a positive number of epochs, got {a.epochs}")
    if a.data_mat is not None and (a.switch_guard or any(registry.parse_guarded(m) for m in a.methods or [])):
        p.error("--switch-guard: not with --data-mat (the authors' recordings log no level switch)")
    if a.data_mat is not None and any(registry.is_external(m) for m in a.methods or []):
        p.error("--methods module:Class: not with --data-mat (the authors' recordings run the registry's methods)")
    if a.data_mat is not None:
        from .madcnn_data import check_args

        check_args(p, a)
    return a


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, generate or reuse the data, fit, evaluate, write ``--out``; returns the results.

    With ``--worlds`` the study runs once per world into ``OUT/<world>/`` and
    writes the side-by-side report (``OUT/worlds.md``, ``OUT/worlds.json``,
    ``OUT/figures/worlds.png``); it returns ``{"worlds": {name: results}}``.
    """
    a = parse_args(argv)
    if a.data_mat is not None:
        from . import madcnn_data

        return madcnn_data.run(a)
    clear_if_asked(a, Path(a.out) / "data" if a.data is None else Path(a.data))
    if not a.worlds:
        return _run_world(a, a.scenario, Path(a.out))
    files = {w: world_file(w) for w in a.worlds}
    if len({Path(w).stem for w in files}) != len(files):
        raise ConfigError(f"--worlds: expected distinct world names, got {a.worlds}")
    for f in files.values():  # every bad file fails before anything is written
        load_worlds(f)
    out = Path(a.out)
    data = out / "data" if a.data is None else Path(a.data)
    labels = {w: f"studies/scenarios/{f.name}" if f.parent == SCENARIOS_DIR else w for w, f in files.items()}
    results = {Path(w).stem: _run_world(a, str(f), out / Path(w).stem, data_root=data, label=labels[w])
               for w, f in files.items()}
    worlds_report(out, results, {Path(w).stem: labels[w] for w in files})
    return {"worlds": results}


def _run_world(a: Any, scenario: str | None, out: Path, data_root: Path | None = None,
               label: str | None = None) -> dict[str, Any]:
    """The comparison in the world of ``scenario`` (None: the ideal world), written to ``out``.

    ``label`` names the scenario in the outputs (default: the path as given)."""
    seeds = a.seeds if a.seeds else [0 if a.seed is None else a.seed]
    scale = a.scale if a.scale is not None else (QUICK_SCALE if a.quick else 1.0)
    methods = selected_methods(a.methods, a.switch_guard)
    cfg, operation = load_worlds(scenario)  # a bad scenario fails here, before anything is written
    if data_root is None:
        data_root = out / "data" if a.data is None else Path(a.data)
    t0 = time.perf_counter()
    per_seed = run_grid(seeds, cfg, methods, scale, a.quick, out, data_root, progress=a.progress,
                        windows={"reset_s": a.reset_s, "release_ms": a.release_ms}, operation=operation,
                        backend=backend_options(a), epochs=a.epochs, fit_cache=fit_cache_root(a, data_root))
    wall = time.perf_counter() - t0
    rows = per_seed[0]["rows"] if len(seeds) == 1 else mean_over_seeds([r["rows"] for r in per_seed])
    minfo = {}
    for name in methods:
        ts = [r["methods"][name]["train_s"] for r in per_seed]
        st = [r["methods"][name]["step_us"] for r in per_seed if r["methods"][name]["step_us"] is not None]
        minfo[name] = dict(per_seed[0]["methods"][name])
        minfo[name]["train_s"] = float(np.mean(ts))
        minfo[name]["step_us"] = float(np.mean(st)) if st else None
        minfo[name]["from_cache"] = all(r["methods"][name].get("from_cache", False) for r in per_seed)
        if "train_events" in minfo[name]:
            for key in ("train_events", "train_detected"):
                minfo[name][key] = int(sum(r["methods"][name][key] for r in per_seed))
            flagged = [r["methods"][name] for r in per_seed if r["methods"][name].get("learned") is False]
            if flagged:
                minfo[name].update(learned=False, note=flagged[0]["note"])
    config = {
        "protocol": "paper",
        "seeds": seeds,
        "scale": scale,
        "quick": bool(a.quick),
        "epochs": a.epochs,
        "scenario": scenario if label is None else label,
        "config_hash": config_hash(cfg),
        "operation_config_hash": config_hash(operation),
        "effects": {"calibration": effects_on(cfg), "operation": effects_on(operation)},
        "library_version": __version__,
        "fs": 1000.0,
        "levels": [str(lv) for lv in LEVELS],
        "cf_ms_sweep": list(SWEEP_MS),
        "wall_s": round(wall, 1),
        "fit_cache": None if fit_cache_root(a, data_root) is None else str(fit_cache_root(a, data_root)),
        "fits_from_cache": sorted(m for m in methods if minfo[m].get("from_cache")),
        "identification_from_cache": bool((per_seed[0]["identification"] or {}).get("from_cache", False)),
        "backend": backend_options(a),
        "datasets": [r["dataset"] for r in per_seed],
        "data_summary": per_seed[0]["summary"],
        "assumptions": "simulated DVSA arm; all arm, sensor and collision numbers are assumptions (vsadyn/sim/config.py)",
        "evaluation": {"reset_s": a.reset_s, "release_ms": a.release_ms,
                       "window": "at the true contact start (contact_force > 0, ground truth)",
                       "operating_point": "shortest causal filter with at most 10 false alarms per 45 min of free motion"},
        "preprocessing": "causal everywhere (causal velocity, training-set normalisation); paper-mode filter reported beside causal",
    }
    if a.switch_guard:
        config["switch_guards"] = [{"window_s": w, "factor": None if math.isinf(f) else f}
                                   for w, f in (parse_switch_guard(g) for g in a.switch_guard)]
    results = build_results(config, minfo, rows, identification=per_seed[0]["identification"],
                                   rows_per_seed=[r["rows"] for r in per_seed], seeds=seeds,
                                   grids=per_seed[0]["evals"], stats_cf_ms=MAIN_CF,
                                   by_strength=pool_strength(per_seed, methods),
                                   tradeoff={"fa_key": "FA_per_hour_free", "budget": MAX_FA_PER_HOUR_FREE,
                                             "scales": list(SCALES), "seed": seeds[0],
                                             **per_seed[0]["tradeoff"]},
                                   detection_at_budget={"ceiling": True, "note": CEILING_NOTE,
                                                        "fa_key": "FA_per_hour_free",
                                                        "max_fa_per_hour": MAX_FA_PER_HOUR_FREE,
                                                        "cf_ms": list(BUDGET_CF), "seed": seeds[0],
                                                        "methods": per_seed[0]["budget"]})
    write_results(out / "results.json", results)
    report.write_markdown(out / "results.md", results, main_cf=MAIN_CF, figure="figures/tradeoff.png")
    publish(out, results, rows, minfo, per_seed[0], wall, by_strength=results["by_strength"])
    return results


def worlds_report(out: Path, results: Mapping[str, Mapping[str, Any]], files: Mapping[str, str]) -> dict[str, Any]:
    """The side-by-side report of one comparison per world: ``worlds.md``, ``worlds.json``, ``figures/worlds.png``."""
    from . import figures

    worlds = list(results)
    shown: dict[str, set] = {w: {m for m, i in r["methods"].items() if i.get("learned") is not False}
                             for w, r in results.items()}
    points = {w: {o["method"]: o for o in r["operating_points"] if o["method"] in shown[w]} for w, r in results.items()}
    methods = [m for m in dict.fromkeys(m for r in results.values() for m in r["methods"])
               if any(m in points[w] for w in worlds)]
    ident = {}
    for w, r in results.items():
        tj = (r.get("identification") or {}).get("tau_J") or {}
        ident[w] = {"rmse_over_noise": tj.get("rmse_over_noise"), "rmse": tj.get("rmse")}
    summary = {"worlds": {w: {"scenario": files[w], "results": str(out / w / "results.json"),
                              "effects": r["config"].get("effects"), "identification": ident[w],
                              "operating_points": points[w]} for w, r in results.items()},
               "budget_FA_per_hour_free": MAX_FA_PER_HOUR_FREE}
    atomic_write_json(out / "worlds.json", summary)

    def cell(p: Mapping[str, Any] | None) -> str:
        if p is None:
            return "-"
        if not p["reached"]:
            return "not reached"
        f = lambda v, spec: "n/a" if v is None else format(float(v), spec)
        return (f"{f(p['cf_ms'], 'g')} ms · {p['DFn']}/{p['events']} missed · DD {f(p['DD_mean_ms'], '.1f')} ms · "
                f"{f(p['FA_per_hour_free'], '.1f')} FA/h")

    lines = ["# The comparison in several worlds", "",
             ("Each detector's operating point (the shortest causal filter with at most "
              f"{MAX_FA_PER_HOUR_FREE:.1f} false alarms per hour of free motion (10 per 45 min), all levels), "
              "the paper's protocol in every world. Identification, training and tuning saw only each world's "
              "calibration session; the test data come from its operation session."), "",
             "| detector | " + " | ".join(worlds) + " |", "|---|" + "---|" * len(worlds)]
    for m in methods:
        lines.append(f"| {m} | " + " | ".join(cell(points[w].get(m)) for w in worlds) + " |")
    lines += ["", "Identified model, held-out free-motion torque RMSE over the noise floor (joint 1, joint 2):", ""]
    for w in worlds:
        v = ident[w]["rmse_over_noise"]
        lines.append(f"- {w}: " + ("n/a" if v is None else " / ".join(f"{x:.2f}" for x in v))
                     + f" (scenario `{files[w]}`; effects in operation: "
                     + (", ".join(results[w]["config"]["effects"]["operation"]) or "none") + ")")
    hidden = sorted({m for w, r in results.items() for m, i in r["methods"].items() if i.get("learned") is False})
    if hidden:
        lines += ["", f"Not shown (learned nothing in this --quick run): {', '.join(hidden)}."]
    lines += ["", "Per-world tables: " + ", ".join(f"`{w}/results.md`" for w in worlds) + "."]
    text = "\n".join(lines) + "\n"
    atomic_write_text(out / "worlds.md", text)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    figures.worlds_operating_points(points, out / "figures" / "worlds.png", budget=MAX_FA_PER_HOUR_FREE)
    print(text)
    print(f"wrote {out / 'worlds.md'}, {out / 'worlds.json'} and {out / 'figures' / 'worlds.png'}")
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
