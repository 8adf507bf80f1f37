"""A learned detector's seed spread and data efficiency on the simulated DVSA arm.

What it shows
-------------
How much of a learned detector's result on the paper's protocol is the luck of
its training seed and how much is the 4 minutes of training data:

- **seed spread**: the published recipe trained on the paper's 4 minutes of
  level-4 collisions with several training seeds (the same data every time);
- **learning curve**: trained on 4, 8, 16 ... minutes of level-4 collision
  recordings with the first training seed. The first 4 minutes are the
  paper's; each further 4 minutes is the ``train_collision`` split of the
  protocol simulated with the next data seed (``data_seed + 1``, ``+ 2``,
  ...), so it never repeats a test recording.

Each trained detector is scored on the paper's test sets (levels 4, 3, 2) with
the common evaluation (the robot's: alarms and event windows, no continuous
filter): DFn, mean DD, false alarms per hour of free motion, and the detected
share of the hits and of the light touches (events whose peak contact force is
below the upper end of ``collision.light_force``).

``--model Hybrid`` runs the residual + MAD-CNN hybrid as the main comparison
does: the residual comes from the model identified on the data seed's
collision-free splits, and every run also trains on the level-4 free-motion
recording (the learning curve's extra blocks add collision recordings only).

Run
---
``python -m studies.learning --out runs/learning [--model MAD-CNN | Hybrid | ...] [--seeds 0 1 2 3 4]
[--minutes 4 8 16] [--scale F] [--quick]`` (about 15 min at paper scale on 2 cores).
Outputs in ``--out``: ``results.json``, ``results.md`` and
``figures/learning.png``.
"""

from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from vsadyn import ConfigError, Recording, __version__
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.dataset import load_dataset
from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.metrics import MAX_FA_PER_HOUR_FREE, evaluate_detector, event_peaks_by_level
from vsadyn.sim import config_hash, generate_dataset, load_scenario, protocol_scenarios, simulate

from .cells import add_backend_options, backend_options, check_backend_args, run_cells
from .fitcache import FitCache, add_fit_cache_options, check_fit_cache_args, clear_if_asked, fit_cache_root
from .markdown import fmt

__all__ = ["extra_training", "extra_datasets", "learning_cell", "score", "study", "run", "render_markdown", "main"]

LEVELS = ("4", "3", "2")
#: training minutes of the paper's protocol (level-4 collisions)
PAPER_MINUTES = 4.0
#: training epochs in --quick mode
QUICK_EPOCHS = 3
FORMAT = "studies.learning"


def extra_training(n_blocks: int, data_seed: int, scale: float, config: Mapping[str, Any],
                   n_workers: int | None = None) -> list[list[Recording]]:
    """``n_blocks`` further blocks of level-4 collision training recordings.

    Block ``i`` (1-based, ``out[i - 1]``) is the protocol's ``train_collision``
    split simulated with data seed ``data_seed + i``: the same kind and length
    of recordings as the paper's training minutes, drawn independently of
    every test file. (`extra_datasets` writes the same recordings to disk.)
    """
    out: list[list[Recording]] = []
    for i in range(1, int(n_blocks) + 1):
        sc = [s for s in protocol_scenarios("paper", seed=data_seed + i, scale=scale, config=config)
              if s.meta["split"] == "train_collision"]
        out.append(list(simulate(sc, config=config, n_workers=n_workers)))
    return out


def extra_datasets(n_blocks: int, data_seed: int, scale: float, config: Mapping[str, Any], data_root: Path,
                   progress: bool = False) -> list[str]:
    """The blocks of `extra_training` as datasets under ``data_root`` (named by seed, scale and the
    configuration's hash; an identical earlier one is reused): their folders."""
    return [str(generate_dataset(protocol="paper", seed=data_seed + i, scale=scale, config=config,
                                 out=data_root / f"paper-seed{data_seed + i}-scale{scale:g}-{config_hash(config)}-train",
                                 splits=["train_collision"], progress=progress).root)
            for i in range(1, int(n_blocks) + 1)]


def score(det: Any, test: Mapping[str, Sequence[Recording]], forces: Mapping[str, np.ndarray],
          light_below: float) -> dict[str, dict[str, Any]]:
    """Per level and in total: events, DFn, detected share [%], mean DD [ms], free-motion FPn (rising edges)
    and false alarms per hour (the robot's evaluation, `vsadyn.metrics`),
    and the detected share of the hits and of the light touches (peak force below ``light_below`` [N]).

    ``out["tradeoff"]`` is the detector's trade-off curve without a filter (`vsadyn.metrics.tradeoff`); `study`
    keeps it beside the levels."""
    res = evaluate_detector(det, test, cf_ms=(0.0,), modes=("causal",), cf_max_ms=0.0)
    out: dict[str, Any] = {"tradeoff": res.curve}
    for lv in list(test) + ["total"]:
        ev = res.grid[(lv, 0.0, "causal")]
        f = np.concatenate([forces[x] for x in test]) if lv == "total" else forces[lv]
        if f.shape != ev.detected.shape:  # both come from the same labels; a mismatch is a bug
            raise RuntimeError(f"level {lv}: {f.size} event forces for {ev.detected.size} evaluated events")
        light = f < light_below

        def share(mask: np.ndarray) -> float | None:
            return float(100.0 * ev.detected[mask].mean()) if mask.any() else None

        out[lv] = {"events": ev.events, "DFn": ev.DFn, "detected_pct": share(np.ones_like(light)),
                   "DD_mean_ms": ev.DD_mean_ms, "FPn_free": ev.fp_free, "FA_per_hour_free": ev.FA_per_hour_free,
                   "hits": int((~light).sum()),
                   "hits_pct": share(~light), "light": int(light.sum()), "light_pct": share(light)}
    return out


def _fit(model: str, seed: int, train: list[Recording], quick: bool, progress: bool,
         options: Mapping[str, Any] | None = None, arm_model: Any = None,
         reported_stiffness: Any = None, threads: int | None = None, fit_cache: str | None = None,
         data: Sequence[str] = (), splits: Sequence[str] = ()) -> tuple[Any, float, bool]:
    """Fit ``model`` on ``train`` (or read its fit from ``fit_cache``, keyed by the dataset folders ``data`` the
    recordings come from and their ``splits``): (detector, fit wall time [s], from the cache)."""
    from learned import HybridDetector, LearnedDetector

    kw: dict[str, Any] = {"epochs": QUICK_EPOCHS} if quick else {}
    if model == "Hybrid":
        kw["arm_model"] = arm_model
        kw["observer_options"] = {"reported_stiffness": reported_stiffness}
        cls: type = HybridDetector
    else:
        kw["model"] = model
        cls = LearnedDetector
    det = cls(seed=seed, progress=progress, model_options=dict(options or {}), threads=threads, **kw)
    return FitCache(fit_cache).fit(model, det, train, list(data), {"splits": list(splits), "level": 4})


@functools.lru_cache(maxsize=1)
def _test_data(dataset: str) -> tuple[dict[str, list[Recording]], dict[str, np.ndarray]]:
    """A dataset's test recordings per level and their events' peak contact forces, read once per process."""
    ds = load_dataset(dataset, verify=False)
    test = {lv: ds.select("test_collision", int(lv)) + ds.select("test_free", int(lv)) for lv in LEVELS}
    return test, event_peaks_by_level(test, "contact_force")


def learning_cell(kind: str, seed: int, blocks: int, dataset: str, extra: Sequence[str], model: str, quick: bool,
                  options: Mapping[str, Any], arm_model: Any, reported_stiffness: Any, light_below: float,
                  threads: int, fit_cache: str | None = None) -> dict[str, Any]:
    """One training run: ``model`` with training seed ``seed`` on the dataset's level-4 training collisions
    (and, for the Hybrid, its level-4 free motion) plus the ``extra`` blocks' datasets, scored on the test
    sets (`score`). Depends on its arguments only (`studies.cells`)."""
    ds = load_dataset(dataset, verify=False)
    train = list(ds.select("train_collision", 4))
    if model == "Hybrid":
        train += list(ds.select("train_free", 4))
    for folder in extra:
        train += load_dataset(folder, verify=False).select("train_collision")
    test, forces = _test_data(dataset)
    splits = ["train_collision"] + (["train_free"] if model == "Hybrid" else [])
    det, train_s, from_cache = _fit(model, seed, train, quick, progress=False, options=options,
                                    arm_model=None if arm_model is None else from_jsonable(arm_model),
                                    reported_stiffness=reported_stiffness, threads=threads, fit_cache=fit_cache,
                                    data=[dataset, *extra], splits=splits)
    levels = score(det, test, forces, light_below)
    curve = levels.pop("tradeoff")
    return {"kind": kind, "train_seed": int(seed), "blocks": int(blocks), "train_recordings": len(train),
            "train_events": int(sum(r.n_events for r in train)), "train_s": round(train_s, 2),
            "from_cache": bool(from_cache), "levels": levels,
            "tradeoff": curve}


def study(out: Path, model: str = "MAD-CNN", seeds: Sequence[int] = (0, 1, 2, 3, 4),
        minutes: Sequence[float] = (4.0, 8.0, 16.0), scale: float = 1.0, quick: bool = False,
        data_seed: int = 0, data_root: Path | None = None, scenario: str | None = None,
        progress: bool = True, model_options: Mapping[str, Any] | None = None,
        backend: Mapping[str, Any] | None = None, fit_cache: str | Path | None = None) -> dict[str, Any]:
    """Train and score every seed (at 4 min) and every training length (with ``seeds[0]``).

    ``fit_cache``: the folder of `studies.fitcache.FitCache` (a training run on the same data with the same
    recipe and code is read, not repeated; each run's ``from_cache`` says which); None: none.

    Each training run is a cell (`learning_cell`, run where ``backend`` says: `studies.cells.run_cells`
    options); the data, the extra blocks and the Hybrid's identification are made here first.

    ``model_options`` go to the architecture (`learned.models.build_model`),
    e.g. ``{"attention": "joints"}`` or ``{"extra_fc": True}`` for the paper's
    variants of MAD-CNN.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("seeds: expected at least one training seed")
    unit = PAPER_MINUTES * scale
    blocks = []
    for m in minutes:
        k = float(m) * scale / unit
        if not (math.isfinite(k) and k >= 1 and abs(k - round(k)) < 1e-9):
            raise ConfigError(f"minutes: expected multiples of {PAPER_MINUTES:g} (the paper's training minutes), "
                              f"got {m!r}")
        blocks.append(int(round(k)))
    cfg = load_scenario(scenario)
    data_root = Path(out) / "data" if data_root is None else Path(data_root)
    t_start = time.perf_counter()
    ds = generate_dataset(protocol="paper", out=data_root / f"paper-seed{data_seed}-scale{scale:g}-{config_hash(cfg)}",
                          seed=data_seed, scale=scale, config=cfg, progress=progress)
    arm_model, hybrid = None, None
    if model == "Hybrid":  # as in the main comparison: identified model, plus the level-4 free motion
        from .protocol import identify_arm

        out.mkdir(parents=True, exist_ok=True)
        arm_model, _ = identify_arm(ds.select, cfg, out)
        free = ds.select("train_free", 4)
        hybrid = {"residual": "link-side momentum observer on the model identified from this data seed's "
                              "train_free + excitation splits (identified_model.json)",
                  "also_trained_on": f"level-4 free motion ({len(free)} recordings) in every run; the extra "
                                     f"blocks add collision recordings only"}
    light_below = float(cfg["collision"]["light_force"][1])
    extra = extra_datasets(max(blocks) - 1, data_seed, scale, cfg, data_root, progress) if max(blocks) > 1 else []
    model_json = None if arm_model is None else to_jsonable(arm_model, "identified model")
    jobs = [("seed", s, 1) for s in seeds] + [("minutes", seeds[0], b) for b in sorted(set(blocks)) if b > 1]
    opts = {"backend": "local", "workers": 1, "address": None, "threads": 1, **dict(backend or {})}
    cells = [(kind, s, b, str(ds.root), extra[: b - 1], model, quick, dict(model_options or {}), model_json,
              cfg["actuator"]["stiffness"], light_below, opts["threads"],
              None if fit_cache is None else str(fit_cache)) for kind, s, b in jobs]
    runs = run_cells(learning_cell, cells, progress=progress, desc=f"{model}: seeds and training lengths", **opts)
    _test_data.cache_clear()
    for r in runs:
        r["train_minutes"] = round(r["blocks"] * unit, 6)
    res = {
        "format": FORMAT,
        "version": 1,
        "model": model,
        "model_options": dict(model_options or {}),
        "config": {"protocol": "paper", "data_seed": data_seed, "scale": scale, "quick": bool(quick),
                   "scenario": scenario, "config_hash": config_hash(cfg), "library_version": __version__,
                   "light_below_N": light_below, "block_minutes": unit,
                   "evaluation": "the robot's evaluation (alarms, windows from the contact start), no continuous filter",
                   "extra_data": "train_collision split of data seeds data_seed + 1, + 2, ... (level 4)",
                   "hybrid": hybrid, "wall_s": round(time.perf_counter() - t_start, 1)},
        "runs": runs,
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "results.json", res)
    atomic_write_text(out / "results.md", render_markdown(res))
    (out / "figures").mkdir(exist_ok=True)
    res["figures"] = [str(_figure(res, out / "figures" / "learning.png")), str(_tradeoff_figure(res, out / "figures"
                                                                                                 / "tradeoff.png"))]
    atomic_write_json(out / "results.json", res)
    return res


def _mean_sd(vals: Sequence[float | None]) -> str:
    v = np.array([x for x in vals if x is not None], dtype=np.float64)
    if v.size == 0:
        return "-"
    return f"{v.mean():.1f} +- {v.std(ddof=1):.1f}" if v.size > 1 else f"{v[0]:.1f}"


def render_markdown(res: Mapping[str, Any]) -> str:
    """The study's tables: seed spread (with mean and standard deviation) and learning curve."""
    m = res["model"]
    cfg = res["config"]
    opts = res.get("model_options") or {}
    if opts:
        m = f"{m} {json.dumps(opts, sort_keys=True)}"
    lines = [f"# {m}: seed spread and data efficiency", "",
             f"Paper protocol (data seed {cfg['data_seed']}, scale {cfg['scale']:g}); each detector scored on "
             f"the test sets of levels 4, 3, 2, {cfg['evaluation']}. Hits: peak contact force >= "
             f"{cfg['light_below_N']:g} N; light touches: below.", ""]
    if cfg.get("hybrid"):
        lines += [f"Hybrid: residual of the {cfg['hybrid']['residual']}; also trained on the "
                  f"{cfg['hybrid']['also_trained_on']}.", ""]
    hdr = ["Training", "train events", "L4 detected %", "L3 detected %", "L2 detected %", "total DFn",
           "hits detected %", "light detected %", "DD mean (ms)", "FA/h free (total)", "train (s)"]

    def row(name: str, r: Mapping[str, Any]) -> list[str]:
        lv = r["levels"]
        t = lv["total"]
        return [name, str(r["train_events"])] + [fmt(lv[x]["detected_pct"]) for x in LEVELS] + [
            f"{t['DFn']}/{t['events']}", fmt(t["hits_pct"]), fmt(t["light_pct"]), fmt(t["DD_mean_ms"]),
            fmt(t.get("FA_per_hour_free"), 0), fmt(r["train_s"], 0)]

    seeds = [r for r in res["runs"] if r["kind"] == "seed"]
    if seeds:
        lines += [f"## Training seeds ({cfg['block_minutes']:g} min of level-4 collisions)", ""]
        body = [row(f"seed {r['train_seed']}", r) for r in seeds]
        if len(seeds) > 1:
            tot = [r["levels"]["total"] for r in seeds]
            body.append(["mean +- sd", "-"] + [_mean_sd([r["levels"][x]["detected_pct"] for r in seeds])
                                               for x in LEVELS]
                        + [_mean_sd([t["DFn"] for t in tot]), _mean_sd([t["hits_pct"] for t in tot]),
                           _mean_sd([t["light_pct"] for t in tot]), _mean_sd([t["DD_mean_ms"] for t in tot]),
                           _mean_sd([t.get("FA_per_hour_free") for t in tot]), "-"])
        lines += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
        lines += ["| " + " | ".join(b) + " |" for b in body] + [""]
    curve = sorted([r for r in res["runs"] if r["kind"] == "minutes"]
                   + [r for r in seeds if r["train_seed"] == (seeds[0]["train_seed"] if seeds else None)],
                   key=lambda r: r["train_minutes"])
    if len(curve) > 1:
        lines += [f"## Training minutes (seed {curve[0]['train_seed']})", ""]
        lines += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
        lines += ["| " + " | ".join(row(f"{r['train_minutes']:g} min", r)) + " |" for r in curve] + [""]
    cached = sum(1 for r in res["runs"] if r.get("from_cache"))
    lines += [f"Training runs read from the fit cache (studies.fitcache; `train (s)` is the original fit's): "
              f"{cached} of {len(res['runs'])}.", ""]
    return "\n".join(lines)


def _tradeoff_figure(res: Mapping[str, Any], path: Path) -> Path:
    """Each run's detected share against false alarms per hour, its threshold scaled, no filter."""
    from .figures import tradeoff as draw

    curves = {}
    for r in res["runs"]:
        name = f"seed {r['train_seed']}" if r["kind"] == "seed" else f"{r['train_minutes']:g} min"
        curves[name] = r["tradeoff"]
    return draw(curves, path, budget=MAX_FA_PER_HOUR_FREE,
                title=f"{res['model']}: detected share against false alarms, per training seed and length")


def _figure(res: Mapping[str, Any], path: Path) -> Path:
    from .figures import _save, plt

    seeds = [r for r in res["runs"] if r["kind"] == "seed"]
    curve = sorted([r for r in res["runs"] if r["kind"] == "minutes"]
                   + [r for r in seeds if seeds and r["train_seed"] == seeds[0]["train_seed"]],
                   key=lambda r: r["train_minutes"])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for key, name, c in (("detected_pct", "all collisions", "k"), ("hits_pct", "hits", "tab:blue"),
                         ("light_pct", "light touches", "tab:orange")):
        x = [r["train_minutes"] for r in curve]
        y = [np.nan if r["levels"]["total"][key] is None else r["levels"]["total"][key] for r in curve]
        a1.plot(x, y, "o-", color=c, label=name)
        ys = [r["levels"]["total"][key] for r in seeds if r["levels"]["total"][key] is not None]
        a1.plot(np.full(len(ys), res["config"]["block_minutes"]), ys, "x", color=c, alpha=0.6)
    a1.axhline(95.0, color="grey", ls=":", lw=1)
    a1.set_xlabel("training minutes (level-4 collisions)")
    a1.set_ylabel("test events detected, all levels (%)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    fa = lambda r: r["levels"]["total"].get("FA_per_hour_free") or 0.0  # noqa: E731
    a2.plot([r["train_minutes"] for r in curve], [fa(r) for r in curve], "o-", color="k")
    a2.plot(np.full(len(seeds), res["config"]["block_minutes"]), [fa(r) for r in seeds], "x", color="k", alpha=0.6)
    a2.set_xlabel("training minutes (level-4 collisions)")
    a2.set_ylabel("false alarms per hour of free motion, all levels")
    if any(fa(r) > 0 for r in curve + seeds):
        a2.set_yscale("log")
    a2.grid(alpha=0.3, which="both")
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.suptitle(f"{res['model']}: training seeds (x) and training length (lines); causal, no filter")
    return _save(fig, path)


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.learning", __doc__)
    p.add_argument("--out", default="runs/learning", help="output folder")
    p.add_argument("--model", default="MAD-CNN", help="learned architecture or Hybrid (learned.MODEL_NAMES)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds (0 1 2 3 4; 0 1 with --quick)")
    p.add_argument("--minutes", type=float, nargs="+", default=None,
                   help="training lengths, multiples of 4 min, scaled by --scale like every duration "
                        "(4 8 16; 4 8 with --quick)")
    p.add_argument("--scale", type=float, default=None, help="shrink every duration (1; 0.04 with --quick)")
    p.add_argument("--data-seed", type=int, default=0, help="seed of the simulated data")
    p.add_argument("--data", default=None, help="where generated datasets are cached (OUT/data if not given)")
    p.add_argument("--scenario", default=None, help="JSON overrides of the configuration")
    p.add_argument("--options", default=None,
                   help='architecture options as JSON, e.g. \'{"attention": "joints"}\' (paper variants of MAD-CNN)')
    p.add_argument("--quick", action="store_true", help=f"scale 0.04, {QUICK_EPOCHS} epochs, seeds 0 1, minutes 4 8")
    add_backend_options(p)
    add_fit_cache_options(p)
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The command: parse ``argv``, run `study`, print its table; returns the study's results."""
    p = build_parser()
    a = p.parse_args(argv)
    from learned.models import MODEL_NAMES

    if a.model not in MODEL_NAMES:
        p.error(f"--model: expected one of {list(MODEL_NAMES)}, got {a.model!r}")
    try:
        options = json.loads(a.options) if a.options else {}
    except json.JSONDecodeError as exc:
        p.error(f"--options: expected a JSON object, got {a.options!r} ({exc})")
    if not isinstance(options, dict):
        p.error(f"--options: expected a JSON object, got {a.options!r}")
    if a.scale is not None and not a.scale > 0:
        p.error(f"--scale: expected a positive factor, got {a.scale}")
    check_backend_args(p, a)
    check_fit_cache_args(p, a)
    data_root = Path(a.out) / "data" if a.data is None else Path(a.data)
    clear_if_asked(a, data_root)
    seeds = a.seeds or ([0, 1] if a.quick else [0, 1, 2, 3, 4])
    minutes = a.minutes or ([4.0, 8.0] if a.quick else [4.0, 8.0, 16.0])
    scale = a.scale if a.scale is not None else (0.04 if a.quick else 1.0)
    res = study(Path(a.out), a.model, seeds, minutes, scale, a.quick, a.data_seed,
                data_root, a.scenario, progress=a.progress, model_options=options,
                backend=backend_options(a), fit_cache=fit_cache_root(a, data_root))
    print(render_markdown(res))
    print(f"wrote {Path(a.out) / 'results.json'}, {Path(a.out) / 'results.md'} and {res['figures'][0]}")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
