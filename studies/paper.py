"""Every claim of the MAD-CNN paper, reproduced or not, with intervals: the claims table.

What it shows
-------------
Each claim of the paper (`studies.claims.CLAIMS`: the ablation table per
level and in total for MAD-CNN, M-CNN, MD-CNN, MA-CNN and AD-CNN, the
ablation's orderings, the continuous-filter study of 0-20 ms, the comparison
with MNN and 1D-CNN without and with the 15 ms filter, robustness across
stiffness when trained on 4 min at level 4, data efficiency, the false-positive
counts), its figure in the paper, ours with a 95 % interval and a verdict:
``reproduced`` (the paper's value inside our interval, or better), ``not
reproduced`` (with the gap) or ``not testable here`` (why). Every claim is
measured in the paper's evaluation (``cf_mode="paper"``: after-the-fact
filter, rising-edge false positives) and in the robot's (``"causal"``), in
the world closest to the paper's collision tool (``firm_hits``: every
collision a hit of 8-40 N) and in the default world (20 % light touches of
3-8 N, an assumption).

The grid: the learned detectors of the paper on the paper's protocol (train
on 4 min of level-4 collisions, test on 10 min of collisions and 15 min of
free motion at the levels 4, 3, 2), one cell per world, replicate and method
(`studies.cells`, on ``--backend local`` or ``ray``). A replicate is a
(data seed, training seed) pair: the training seeds are paired with the data
seeds in turn (``--seeds 0 1 2 3 4 --data-seeds 0 1 2``: (0, 0), (1, 1),
(2, 2), (0, 3), (1, 4)), so every replicate draws both the data and the
training anew, and the interval is the percentile bootstrap of the mean over
replicates (`vsadyn.metrics.stats.bootstrap_mean_ci`); with one replicate it
is over the events (`bootstrap_events_ci`). The learning curve trains
MAD-CNN on 8 and 16 min too (`studies.learning.extra_datasets`).

For every claim that is not reproduced the study runs the experiments its
definition declares (`studies.claims.FACTORS`), each varying one factor with
all else held, and gives each factor's effect with an interval (paired over
replicates, `paired_difference`): the light touches (firm hits against the
default world), the training length, the training seed (its spread on fixed
data), the preprocessing (the authors' ``paper_faithful=True``), the label's
definition (the switch closing at `LABEL_FORCE_N`) and the training recipe
(the validation search's choice). They run in the firm-hits world on the first
`EXPLAIN_REPLICATES` replicates; a default-world claim is explained by the
light touches.

A fair chance for the learned detectors: the training recipe is checked
against the paper and the authors' code (`RECIPE`), and a pre-declared search
(learning rate `SEARCH_LR` x epochs: the published and twice that) runs on a
validation split simulated with its own data seed (``VALIDATION_SEED`` + the
data seed: level-4 collisions and free motion, never a test split), scored by
the errors the paper counts (DFn + FPn, no filter).

A verdict needs a full run (scale 1, the published epochs, at least
`MIN_TRAIN_SEEDS` training seeds and `MIN_DATA_SEEDS` data seeds); a smaller
run (``--quick``) shows the table's shape and marks every testable claim
``needs a full run``.

Run
---
``python -m studies.paper --out runs/paper --workers 2`` (paper scale: 5
training seeds, 3 data seeds, both worlds, both modes; hours on 2 cores), or
``python -m studies.paper --out runs/paper-quick --quick`` (a first look)::

    python -m studies.paper --out DIR [--quick] [--seeds 0 1 2 3 4] [--data-seeds 0 1 2] [--scale F]
        [--epochs N] [--methods MAD-CNN ...] [--minutes 8 16] [--worlds firm_hits default] [--no-search]
        [--explain failed|all|none] [--explain-replicates 3] [--data DIR] [--workers N | --backend ray [--address A]]

A subset for a machine that cannot run it all: fewer ``--methods``, one
world (``--worlds firm_hits``), no learning curve (``--minutes`` with no
value), no search (``--no-search``); each claim it cannot read is ``not
testable here`` with what was left out. At the paper's scale with fewer seeds
than a verdict needs, the rule's outcome is shown as provisional. Before the
explanations run, an interim ``results.md`` and ``results.json`` (``interim``
true) hold the claims table, so a run stopped there keeps it.

Outputs in ``--out``: ``results.md`` (opens with the claims table),
``results.json`` (one object per claim, world and mode: ``claim``, ``paper``,
``ours``, ``ci_low``, ``ci_high``, ``verdict``, ``mode``, ``world``, with the
explanations, the recipe check, the search, how many of its own training
collisions each trained detector detects per replicate (``training``: a
training that detects fewer than half learned little, and its rows stay in the
claims) and the supporting rows) and ``figures/*.png``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from vsadyn import ConfigError, __version__
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.dataset import load_dataset
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.metrics import (
    bootstrap_events_ci,
    bootstrap_mean_ci,
    evaluate_detector,
    jsonable,
    paired_difference,
    paired_events_difference,
)
from vsadyn.sim import config_hash, generate_dataset, load_worlds

from . import learning, protocol
from . import methods as registry
from .cells import add_backend_options, backend_options, check_backend_args, run_cells
from .fitcache import add_fit_cache_options, check_fit_cache_args, clear_if_asked, fit_cache_root
from .claims import (
    CLAIMS,
    FACTORS,
    PAPER_EVENTS,
    PAPER_MINUTES,
    VERDICTS,
    Claim,
    Read,
    claim_by_id,
    gap_share,
    judge,
    measure_value,
)
from .markdown import fmt, table

__all__ = ["WORLDS", "MODES", "METHODS", "EXPLAIN_WORLD", "EXPLAIN_REPLICATES", "LABEL_FORCE_N", "SEARCH_LR",
           "VALIDATION_SEED", "MIN_TRAIN_SEEDS", "MIN_DATA_SEEDS", "RECIPE", "FORMAT", "replicates", "full_run",
           "HEADLINE", "recipe_check", "training_summary", "paper_cell", "claim_instances", "explain_instances",
           "study", "render_markdown", "build_parser", "parse_args", "run", "main"]

FORMAT = "studies.paper"
#: the study's worlds: key -> shipped scenario (`studies/scenarios/<name>.json`)
WORLDS = {"firm_hits": "firm_hits", "default": "ideal"}
_WORLD_TITLES = {"firm_hits": "firm hits", "default": "default"}
#: the evaluation modes: the paper's (after-the-fact filter, rising edges) and the robot's
MODES = ("paper", "causal")
#: the learned detectors of the paper (its ablation and its baselines)
METHODS = registry.LEARNED_ARCHITECTURES
#: the world the explanations vary their factors in (the one closest to the paper's collision tool)
EXPLAIN_WORLD = "firm_hits"
#: the replicates (first ones) the explanations run on
EXPLAIN_REPLICATES = 3
#: the label factor's switch force [N] (an assumption: a switch that needs a firmer press than the default 1 N)
LABEL_FORCE_N = 5.0
#: the search's learning rates; its epochs are the published ones and twice that
SEARCH_LR = (3e-4, 1e-3, 3e-3)
#: the validation split's data seed is this plus the replicate's data seed
VALIDATION_SEED = 1000
#: a full run (the only one that gives verdicts): at least this many training seeds and data seeds
MIN_TRAIN_SEEDS = 5
MIN_DATA_SEEDS = 3
#: the learning curve's training lengths beyond the paper's 4 min [min at paper scale]
CURVE_MINUTES = (8.0, 16.0)
#: the claims the report singles out (MAD-CNN in total)
HEADLINE = ("ablation:MAD-CNN:DFn:total", "ablation:MAD-CNN:DD:total", "ablation:MAD-CNN:FPn:total",
            "filter:DFn_upto_15ms", "filter:DD_max_increase", "comparison:MAD-CNN:DD_increase_15ms")
#: the bootstrap's seed (every interval of the study)
BOOT_SEED = 0
_ROW_KEEP = ("method", "level", "cf_ms", "cf_mode", "events", "DFn", "DD_mean_ms", "FPn_free", "FA_free",
             "free_minutes", "FA_per_hour_free")
#: the rows kept in results.json (every level and mode at these filters)
_ROW_CF = (0.0, 15.0, 20.0)


# --------------------------------------------------------------------------- the recipe check
def _ours_recipe() -> dict[str, str]:
    """The learned detectors' training recipe as this library runs it, read from its code."""
    from learned import LearnedDetector
    from learned.training import ADAM_EPS

    d = LearnedDetector()
    return {
        "optimiser": f"Adam (betas 0.9, 0.999; eps {ADAM_EPS:g})",
        "learning rate": f"{d.lr:g}",
        "epochs": f"{d.epochs}",
        "batch": f"{d.batch_size}",
        "loss": f"cross-entropy on two logits + {d.l2:g} x the sum of the parameters' L2 norms",
        "class balance": "none: every window with its label, shuffled (the positive share is measured below)",
        "window sampling": f"every sample with a complete window (stride 1), {d.n_points} points at a spacing of "
                           f"{d.spacing} samples",
        "shuffling": "a seeded permutation of the windows every epoch",
        "preprocessing": "causal velocity, min-max over the training recordings" if not d.paper_faithful else
                         "the authors' (centred velocity, per-file min-max)",
        "decision": f"p > {d.threshold:g}",
    }


#: the recipe as the paper and the authors' code describe it (item, paper, authors' code; ``ours`` is read
#: from the library when the study runs)
RECIPE = (
    ("optimiser", "Adam, beta 0.9 / 0.999, eps 1e-7", "Adam"),
    ("learning rate", "1e-3", "1e-3"),
    ("epochs", "30", "30"),
    ("batch", "1000", "1000"),
    ("loss", "binary cross-entropy", "cross-entropy + 1e-3 x the sum of the parameters' L2 norms"),
    ("class balance", "none stated (the data are called imbalanced)", "none"),
    ("window sampling", "a shifting window of the current and 10 past points at 0.01 s (the figure's caption "
                        "says non-overlapping windows of 101 samples)", "the current sample and the 10 before it "
                                                                          "at a spacing of 10 samples"),
    ("shuffling", "training data randomly shuffled", "shuffled"),
    ("preprocessing", "normalised to [0, 1]", "centred Savitzky-Golay velocity (21, order 3) and min-max per file, "
                                               "test files included"),
    ("decision", "output threshold 0.5", "p > 0.5"),
)


def recipe_check(positive_share: float | None) -> list[dict[str, str]]:
    """The recipe table: each item as the paper, the authors' code and this library have it, and whether they agree."""
    ours = _ours_recipe()
    out = []
    for item, paper, code in RECIPE:
        o = ours[item]
        if item == "class balance" and positive_share is not None:
            o = f"{o}: {100.0 * positive_share:.1f} % of the training windows are collisions"
        same = _same(item, paper, code, o)
        out.append({"item": item, "paper": paper, "authors_code": code, "ours": o, "agrees": same})
    return out


def _same(item: str, paper: str, code: str, ours: str) -> str:
    """Whether ours agrees with the authors' code (the reference where the paper is ambiguous), in words."""
    if item in ("learning rate", "epochs", "batch"):
        return "yes" if float(ours) == float(code) else f"no: {ours} instead of {code}"
    if item == "optimiser":
        return "yes" if "Adam" in ours and "eps 1e-07" in ours else "no"
    if item == "loss":
        return "yes (two-logit cross-entropy equals the binary one on p)" if "cross-entropy" in ours else "no"
    if item == "preprocessing":
        return ("no, on purpose: the authors' looks into the future and the test files; it is the preprocessing "
                "factor of the explanations") if "causal" in ours else "yes"
    if item == "window sampling":
        return "yes (the code's reading; the caption's non-overlapping windows would decide every 101 samples)"
    return "yes"


# --------------------------------------------------------------------------- replicates and cells
def replicates(seeds: Sequence[int], data_seeds: Sequence[int]) -> list[tuple[int, int]]:
    """The (data seed, training seed) pairs: the longer list in order, the shorter one repeated in turn."""
    seeds, data_seeds = [int(s) for s in seeds], [int(d) for d in data_seeds]
    if not seeds or not data_seeds:
        raise ConfigError("replicates: expected at least one training seed and one data seed")
    n = max(len(seeds), len(data_seeds))
    return [(data_seeds[i % len(data_seeds)], seeds[i % len(seeds)]) for i in range(n)]


def full_run(quick: bool, scale: float, epochs: int | None, seeds: Sequence[int],
             data_seeds: Sequence[int]) -> tuple[bool, str]:
    """Whether a run can give verdicts, and why not."""
    why = []
    if quick:
        why.append("--quick")
    if scale != 1.0:
        why.append(f"scale {scale:g} (not 1)")
    if epochs is not None:
        why.append(f"{epochs} epochs (not the published ones)")
    if len(set(seeds)) < MIN_TRAIN_SEEDS:
        why.append(f"{len(set(seeds))} training seeds (fewer than {MIN_TRAIN_SEEDS})")
    if len(set(data_seeds)) < MIN_DATA_SEEDS:
        why.append(f"{len(set(data_seeds))} data seeds (fewer than {MIN_DATA_SEEDS})")
    return not why, "; ".join(why)


def _compact(res: Mapping[str, Any]) -> dict[str, Any]:
    """What the claims need of a comparison cell: its info, its rows by (level, cf, mode) and its events."""
    info = {k: res["info"].get(k) for k in ("kind", "train_s", "train_events", "train_detected", "learned", "note")}
    rows = {(r["level"], float(r["cf_ms"]), r["cf_mode"]): {k: r.get(k) for k in _ROW_KEEP} for r in res["rows"]}
    events = {k: (np.asarray(ev.detected, dtype=bool), np.asarray(ev.dd_all_ms, dtype=np.float64))
              for k, ev in res["grid"].items()}
    return {"info": info, "index": rows, "events": events}


def _claim_cell(prep: Mapping[str, Any], name: str, cfg: Mapping[str, Any], quick: bool,
                windows: Mapping[str, float], threads: int, epochs: int | None, train_seed: int,
                options: Mapping[str, Any]) -> dict[str, Any]:
    """One comparison cell (`studies.protocol.method_cell`) with the variant's ``options``, reduced (`_compact`)."""
    res = protocol.method_cell(prep, name, cfg, quick, windows, threads, epochs, train_seed=train_seed,
                              learned_options=options.get("learned_options"),
                              extra_train=tuple(options.get("extra_train", ())), label_force=options.get("label_force"))
    return _compact(res)


def _search_cell(prep: Mapping[str, Any], validation: str, name: str, cfg: Mapping[str, Any], quick: bool,
                 windows: Mapping[str, float], threads: int, epochs: int, train_seed: int, lr: float) -> dict[str, Any]:
    """One point of the search: ``name`` trained on the replicate's training collisions with ``lr`` and ``epochs``,
    scored on the validation dataset only (its level-4 collisions and free motion; never a test split)."""
    train = load_dataset(prep["quick_train"] or prep["dataset"], verify=False).select("train_collision")
    vds = load_dataset(validation, verify=False)
    val = vds.select("train_collision") + vds.select("train_free")
    ctx = protocol.simulated_context(None, cfg, train_seed, quick, threads=threads, epochs=epochs)
    det = registry.build(name, ctx.with_(learned_options={"lr": float(lr)}), among=protocol.METHODS)
    t0 = time.perf_counter()
    det.fit(train)
    train_s = time.perf_counter() - t0
    ev = evaluate_detector(det, {"validation": val}, name=name, cf_ms=(0.0,), modes=("paper", "causal"), **windows)
    row = next(r for r in ev.rows if r["level"] == "validation" and r["cf_mode"] == "paper")
    return {"method": name, "lr": float(lr), "epochs": int(epochs), "events": int(row["events"]),
            "DFn": int(row["DFn"]), "FPn_free": int(row["FPn_free"]), "DD_mean_ms": row["DD_mean_ms"],
            "score": int(row["DFn"]) + int(row["FPn_free"]), "train_s": round(train_s, 2),
            "validation_minutes": round(sum(r.duration for r in val) / 60.0, 3)}


def paper_cell(kind: str, *args: Any) -> dict[str, Any]:
    """One cell of the study (``kind`` ``"claim"``: a comparison cell, `studies.protocol.method_cell`, reduced to
    what the claims read; ``"search"``: one point of the recipe search). Depends on its arguments only."""
    if kind == "claim":
        return _claim_cell(*args)
    if kind == "search":
        return _search_cell(*args)
    raise ConfigError(f"cell kind: expected 'claim' or 'search', got {kind!r}")


# --------------------------------------------------------------------------- measures over replicates
Key = tuple  # (world, data seed, training seed, method, variant)


def _read_variant(read: Read, variant: str, longest: float) -> str | None:
    """The cells' variant a read takes under ``variant`` (None: no such cells)."""
    if read.minutes == "longest" and longest == PAPER_MINUTES:
        return None  # no learning curve in this run: nothing longer than the paper's 4 min to read
    minutes = longest if read.minutes == "longest" else float(read.minutes)
    if minutes != PAPER_MINUTES:
        return f"minutes={minutes:g}" if variant == "base" else None
    if variant == "minutes=longest":
        return f"minutes={longest:g}"
    return variant


def _measure(claim: Claim, cells: Mapping[Key, Any], world: str, mode: str, rep: tuple[int, int], variant: str,
             longest: float) -> float | None:
    """The claim's measure on one replicate's cells of ``variant`` in ``world`` and ``mode`` (None: undefined)."""
    d, t = rep

    def rows_of(read: Read):
        v = _read_variant(read, variant, longest)

        def rows(m: str):
            c = None if v is None else cells.get((world, d, t, m, v))
            return None if c is None else c["index"]
        return rows
    return measure_value(claim, rows_of, mode)


def _events_interval(claim: Claim, cells: Mapping[Key, Any], world: str, mode: str, rep: tuple[int, int],
                     variant: str, longest: float) -> tuple[float, float] | None:
    """One replicate's interval over its events, where the claim is one detector's DFn or DD at one filter, or
    the difference in DFn of two detectors on the same events; None otherwise."""
    d, t = rep
    r0 = claim.reads[0]
    if not all(r.simple and r.field in ("DFn", "DD") for r in claim.reads):
        return None

    def ev(read: Read):
        v = _read_variant(read, variant, longest)
        c = None if v is None else cells.get((world, d, t, read.methods[0], v))
        return None if c is None else c["events"].get((read.level, read.cfs[0], mode))
    per = r0.per_events or PAPER_EVENTS[r0.level]
    if claim.measure == "value":
        e = ev(r0)
        if e is None or e[0].size == 0:
            return None
        b = bootstrap_events_ci(e[0], e[1], seed=BOOT_SEED)
        if r0.field == "DFn":
            return b["DFn_ci_low"] * per / b["events"], b["DFn_ci_high"] * per / b["events"]
        return None if b["DD_mean_ms"] is None else (b["DD_mean_ms_ci_low"], b["DD_mean_ms_ci_high"])
    r1 = claim.reads[1]
    if claim.measure == "diff" and r0.field == r1.field == "DFn" and r0.level == r1.level and r0.cfs == r1.cfs:
        a, b = ev(r0), ev(r1)
        if a is None or b is None or a[0].size == 0 or a[0].shape != b[0].shape:
            return None
        p = paired_events_difference(a[0], b[0], seed=BOOT_SEED)
        return p["low"] * per / p["n"], p["high"] * per / p["n"]
    return None


def _interval(claim: Claim, cells: Mapping[Key, Any], world: str, mode: str, reps: Sequence[tuple[int, int]],
              variant: str, longest: float) -> dict[str, Any]:
    """Our value of a claim over replicates: mean, 95 % interval (over replicates, or over one's events), n."""
    vals = [_measure(claim, cells, world, mode, r, variant, longest) for r in reps]
    ok = [v for v in vals if v is not None]
    out: dict[str, Any] = {"ours": None, "ci_low": None, "ci_high": None, "n": len(ok), "interval": None,
                           "per_replicate": vals}
    if not ok:
        return out
    if len(ok) >= 2:
        m, lo, hi = bootstrap_mean_ci([np.nan if v is None else v for v in vals], seed=BOOT_SEED)
        out.update(ours=m, ci_low=lo, ci_high=hi, interval="replicates")
        return out
    out["ours"] = ok[0]
    rep = reps[vals.index(ok[0])]
    e = _events_interval(claim, cells, world, mode, rep, variant, longest)
    if e is not None:
        out.update(ci_low=min(e[0], ok[0]), ci_high=max(e[1], ok[0]), interval="events")
    return out


def claim_instances(cells: Mapping[Key, Any], reps: Sequence[tuple[int, int]], methods: Sequence[str],
                    worlds: Sequence[str], decisive: bool, why_not: str, longest: float,
                    claims: Sequence[Claim] = CLAIMS) -> list[dict[str, Any]]:
    """Every claim in every world and mode: the paper's figure, ours with its interval, the rule's outcome and
    the verdict (the outcome in a full run, else ``needs a full run`` for every testable claim)."""
    out = []
    for c in claims:
        missing = [f"{m} (--methods)" for m in c.methods if m not in methods]
        if longest == PAPER_MINUTES and any(r.minutes == "longest" for r in c.reads):
            missing.append("the learning curve (--minutes)")
        for w in worlds:
            for mode in MODES:
                iv = _interval(c, cells, w, mode, reps, "base", longest)
                outcome, gap, detail = judge(c, iv["ours"], iv["ci_low"], iv["ci_high"])
                if missing and c.untestable is None:
                    outcome, gap, detail = "not testable here", None, f"not run here: {', '.join(missing)}"
                    verdict = outcome
                elif c.untestable is not None or decisive:
                    verdict = outcome
                    if outcome == "not testable here" and c.untestable is None:
                        detail = "undefined in this run (e.g. no event detected, so no delay)"
                else:
                    verdict, detail = "needs a full run", f"this run cannot decide: {why_not}"
                out.append({"id": c.id, "claim": c.text, "group": c.group, "paper": c.paper,
                            "paper_text": c.paper_text, "unit": c.unit, "world": w, "mode": mode, **iv,
                            "verdict": verdict, "gap": gap if verdict in ("reproduced", "not reproduced") else None,
                            "detail": detail, "rule": c.rule, "better": c.better, "source": c.source,
                            "_outcome": outcome, "_gap": gap})
    return out


# --------------------------------------------------------------------------- explanations
def _explained(instances: Sequence[Mapping[str, Any]], explain: str) -> list[Mapping[str, Any]]:
    """The claim instances whose gap the study explains."""
    if explain == "none":
        return []
    want = ("not reproduced",) if explain == "failed" else ("not reproduced", "reproduced")
    return [i for i in instances if i["_outcome"] in want]


def _factor(name: str):
    """The factor of `studies.claims.FACTORS` named ``name``."""
    return next(f for f in FACTORS if f.name == name)


def _needed(instances: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, list[str]]:
    """Per factor with cells of its own, the methods whose cells the explanations need."""
    need: dict[str, list[str]] = {}
    for inst in instances:
        if inst["world"] != EXPLAIN_WORLD:
            continue
        c = next(x for x in CLAIMS if x.id == inst["id"])
        for f in c.explain:
            if _factor(f).kind in ("variant", "spread"):
                lst = need.setdefault(f, [])
                lst += [m for m in c.methods if m in methods and m not in lst]
    return need


def _effect(claim: Claim, cells: Mapping[Key, Any], inst: Mapping[str, Any], reps: Sequence[tuple[int, int]],
            factor: str, variant: str | None, world_to: str | None, longest: float) -> dict[str, Any]:
    """One factor's effect on one claim instance: our value with the factor changed, paired with the base."""
    w, mode = inst["world"], inst["mode"]
    base = [_measure(claim, cells, w, mode, r, "base", longest) for r in reps]
    var = [_measure(claim, cells, world_to or w, mode, r, variant or "base", longest) for r in reps]
    out: dict[str, Any] = {"factor": factor, "replicates": [list(r) for r in reps], "base": None, "variant": None,
                           "variant_ci_low": None, "variant_ci_high": None, "effect": None, "effect_ci_low": None,
                           "effect_ci_high": None, "n": 0, "closes_gap": None, "gap_share": None}
    pairs = [(a, b) for a, b in zip(var, base) if a is not None and b is not None]
    if not pairs:
        out["note"] = "not measured (no cells of this variant for the claim's reads)"
        return out
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    pd = paired_difference(a, b, seed=BOOT_SEED)
    vm, vlo, vhi = bootstrap_mean_ci(a, seed=BOOT_SEED)
    outcome = judge(claim, vm, vlo, vhi)[0]
    out.update(base=float(b.mean()), variant=vm, variant_ci_low=vlo, variant_ci_high=vhi, effect=pd["mean_diff"],
               effect_ci_low=pd["low"], effect_ci_high=pd["high"], n=pd["n"], significant=pd["significant"],
               closes_gap=outcome == "reproduced", gap_share=gap_share(claim, float(b.mean()), vm))
    return out


def _spread(claim: Claim, cells: Mapping[Key, Any], inst: Mapping[str, Any], d0: int, seeds: Sequence[int],
            longest: float) -> dict[str, Any]:
    """The training seed's spread of a claim instance on the data of one data seed: its standard deviation (an
    interval from the bootstrap of the variance with the mean held), range, and where the paper's value falls."""
    vals = [_measure(claim, cells, inst["world"], inst["mode"], (d0, t), "base", longest) for t in seeds]
    v = np.array([x for x in vals if x is not None], dtype=np.float64)
    out: dict[str, Any] = {"factor": "seed", "data_seed": d0, "training_seeds": [int(t) for t in seeds],
                           "n": int(v.size), "values": [None if x is None else float(x) for x in vals], "sd": None,
                           "sd_ci_low": None, "sd_ci_high": None, "min": None, "max": None, "paper_within_range": None,
                           "gap_in_sd": None, "closes_gap": None}
    if v.size < 2:
        out["note"] = "not measured (fewer than two training seeds with a value)"
        return out
    sq = (v - v.mean()) ** 2 * v.size / (v.size - 1)
    var, lo, hi = bootstrap_mean_ci(sq, seed=BOOT_SEED)
    sd = math.sqrt(var)
    target = claim.target
    within = bool(v.min() <= target <= v.max())
    if claim.rule == "sign":
        within = bool(v.max() > 0.0) if claim.better == "higher" else bool(v.min() < 0.0)
    gap = inst["ours"] - target if inst["ours"] is not None else None
    out.update(sd=sd, sd_ci_low=math.sqrt(lo), sd_ci_high=math.sqrt(hi), min=float(v.min()), max=float(v.max()),
               paper_within_range=within, closes_gap=within,
               gap_in_sd=None if gap is None or sd == 0.0 else abs(gap) / sd)
    return out


def explain_instances(instances: Sequence[dict[str, Any]], cells: Mapping[Key, Any], reps: Sequence[tuple[int, int]],
                      explain_reps: Sequence[tuple[int, int]], seed_seeds: Sequence[int], choice: Mapping[str, Any],
                      worlds: Sequence[str], explain: str, longest: float) -> list[dict[str, Any]]:
    """Attach to each explained claim instance the effect of every factor its claim declares; returns them."""
    done = []
    for inst in _explained(instances, explain):
        c = next(x for x in CLAIMS if x.id == inst["id"])
        effects = []
        for f in c.explain:
            fac = _factor(f)
            if fac.kind == "world":
                other = [w for w in worlds if w != inst["world"]]
                if other:
                    e = _effect(c, cells, inst, reps, f, None, other[0], longest)
                    e["to_world"] = other[0]
                    effects.append(e)
                continue
            if inst["world"] != EXPLAIN_WORLD:
                continue
            if fac.kind == "spread":
                effects.append(_spread(c, cells, inst, explain_reps[0][0], seed_seeds, longest))
                continue
            if f == "recipe" and any(choice.get(m, {}).get("not_run") for m in c.methods):
                effects.append({"factor": f, "note": "not measured: the search was not run (--no-search)",
                                "effect": None, "closes_gap": None})
                continue
            if f == "recipe" and not any(choice.get(m, {}).get("changed") for m in c.methods):
                effects.append({"factor": f, "note": "the search kept the published recipe for "
                                + ", ".join(c.methods), "effect": 0.0, "closes_gap": inst["_outcome"] == "reproduced"})
                continue
            effects.append(_effect(c, cells, inst, explain_reps, f, fac.variant, None, longest))
        shares = [(e["gap_share"], e["factor"]) for e in effects if (e.get("gap_share") or 0.0) > 0.0]
        inst["explanations"] = effects
        inst["moved_most_by"] = max(shares)[1] if shares else None
        inst["closed_by"] = [e["factor"] for e in effects if e.get("closes_gap")]
        done.append(inst)
    return done


# --------------------------------------------------------------------------- the study
def _search_grid(epochs: int) -> list[tuple[float, int]]:
    """The pre-declared search: the published recipe first (it wins ties), then every other lr x epochs."""
    grid = [(1e-3, epochs)] + [(lr, ep) for ep in (epochs, 2 * epochs) for lr in SEARCH_LR]
    return list(dict.fromkeys(grid))


def _choose(points: Sequence[Mapping[str, Any]], published: tuple[float, int]) -> dict[str, Any]:
    """The search's choice for one method: the lowest validation score, the earliest in the grid on a tie."""
    best = min(points, key=lambda p: p["score"])  # min keeps the first of equal scores: the published recipe
    return {"lr": best["lr"], "epochs": best["epochs"], "score": best["score"],
            "changed": (best["lr"], best["epochs"]) != published}


def _positive_share(dataset: str) -> float | None:
    """The collision share of a training split's windows (samples with a complete MAD-CNN window)."""
    from learned import LearnedDetector

    d = LearnedDetector()
    first = (d.n_points - 1) * d.spacing
    labels = [r.label[first:] for r in load_dataset(dataset, verify=False).select("train_collision")
              if r.label is not None and r.n_samples > first]
    if not labels:
        return None
    y = np.concatenate(labels)
    return float(y.mean()) if y.size else None


def study(out: Path, *, seeds: Sequence[int], data_seeds: Sequence[int], scale: float, quick: bool,
          epochs: int | None, methods: Sequence[str], minutes: Sequence[float], explain: str,
          train_scale: float | None = None, worlds: Sequence[str] | None = None, search: bool = True,
          explain_replicates: int, data_root: Path, windows: Mapping[str, float],
          backend: Mapping[str, Any] | None = None, progress: bool = True,
          command: str | None = None, fit_cache: str | Path | None = None) -> dict[str, Any]:
    """Run the grid, judge every claim, explain the gaps, write ``results.json``, ``results.md`` and the figures.

    Parameters
    ----------
    out : Path
        The output folder.
    seeds, data_seeds : sequence of int
        Training seeds and data seeds, paired into replicates (`replicates`).
    scale : float
        Every duration of the protocol times this (1: the paper's).
    quick : bool
        `studies.compare`'s quick mode: the training collisions at ``train_scale``, its epochs.
    train_scale : float, optional
        With ``quick``: the scale of the training collisions and the learning curve's extra blocks (default
        `studies.protocol.QUICK_TRAIN_SCALE`); without, they have the protocol's ``scale``.
    epochs : int or None
        The learned detectors' epochs (None: the published 30, or the quick mode's).
    methods : sequence of str
        The learned detectors run (some of `METHODS`).
    minutes : sequence of float
        The learning curve's lengths beyond 4 min (multiples of 4) [min at paper scale].
    explain : {"failed", "all", "none"}
        Which claims get their explaining experiments: those the rule finds not reproduced (in a run too small
        for a verdict: by its own numbers), every testable one, or none.
    explain_replicates : int
        How many replicates (the first ones) the explanations run on.
    worlds : sequence of str, optional
        Some of `WORLDS` (all of them), `EXPLAIN_WORLD` among them (the explanations and the search run there).
    search : bool
        Run the recipe search (False: the published recipe for every method, the recipe factor not measured).
    data_root : Path
        The datasets' cache (content-named folders, shared with `studies.compare` and `studies.learning`).
    windows : mapping
        The evaluation's ``reset_s`` and ``release_ms``.
    backend : mapping, optional
        `studies.cells.run_cells` options (backend, workers, address, threads).
    progress : bool
        Progress bars.
    command : str, optional
        The command line, for the report.
    fit_cache : path-like, optional
        The folder of `studies.fitcache.FitCache`: the identification and every cell's fit read where the same
        data and code made them before (None: no cache).

    Returns
    -------
    dict
        The results (as written to ``results.json``).
    """
    t_start = time.perf_counter()
    opts = {"backend": "local", "workers": 1, "address": None, "threads": 1, **dict(backend or {})}
    reps = replicates(seeds, data_seeds)
    decisive, why_not = full_run(quick, scale, epochs, seeds, data_seeds)
    paper_scale = not quick and scale == 1.0 and epochs is None
    if worlds is not None and (EXPLAIN_WORLD not in worlds or any(w not in WORLDS for w in worlds)):
        raise ConfigError(f"worlds: expected some of {list(WORLDS)} with {EXPLAIN_WORLD!r} among them (the "
                          f"explanations and the search run there), got {list(worlds)}")
    worlds = [w for w in WORLDS if worlds is None or w in worlds]
    cfgs = {w: load_worlds(protocol.world_file(WORLDS[w])) for w in worlds}
    if train_scale is not None and not quick:
        raise ConfigError("train_scale: only with quick (otherwise the training data have the protocol's scale)")
    train_scale = (protocol.QUICK_TRAIN_SCALE if train_scale is None else float(train_scale)) if quick else scale
    eff_epochs = epochs if epochs is not None else (protocol.QUICK_EPOCHS if quick else 30)
    longest = max([PAPER_MINUTES] + [float(m) for m in minutes])
    n_blocks = int(round(longest / PAPER_MINUTES)) - 1
    explain_reps = reps[:max(1, int(explain_replicates))]
    d0 = explain_reps[0][0]
    seed_seeds = sorted({int(s) for s in seeds}) if len(set(seeds)) >= 2 else [int(seeds[0]), int(seeds[0]) + 1]

    # ---- data: every world's datasets per data seed, the learning curve's blocks, the validation split
    preps: dict[tuple[str, int], dict] = {}
    for w in worlds:
        cfg, op = cfgs[w]
        for d in sorted({d for d, _ in reps}):
            preps[(w, d)] = protocol.prepare_seed(d, cfg, list(methods), scale, quick, out, data_root,
                                                 progress=progress, operation=op, train_scale=train_scale,
                                                 fit_cache=fit_cache)
    blocks: dict[tuple[str, int], list[str]] = {}

    def blocks_of(w: str, d: int) -> list[str]:
        if (w, d) not in blocks:
            blocks[(w, d)] = learning.extra_datasets(n_blocks, d, train_scale, cfgs[w][0], data_root, progress) \
                if n_blocks > 0 else []
        return blocks[(w, d)]

    fcfg = cfgs[EXPLAIN_WORLD][0]
    val_ds = None if not search else generate_dataset(
        protocol="paper", seed=VALIDATION_SEED + d0, scale=train_scale, config=fcfg,
        splits=["train_collision", "train_free"], progress=progress,
        out=data_root / f"paper-seed{VALIDATION_SEED + d0}-scale{train_scale:g}-{config_hash(fcfg)}-validation")
    t_data = time.perf_counter() - t_start

    def options(w: str, d: int, m: str, variant: str, choice: Mapping[str, Any] | None = None
                ) -> tuple[dict[str, Any], int | None]:
        if variant == "base":
            return {}, epochs
        if variant.startswith("minutes="):
            k = int(round(float(variant.split("=")[1]) / PAPER_MINUTES))
            return {"extra_train": blocks_of(w, d)[:k - 1]}, epochs
        if variant == "paper_faithful":
            return {"learned_options": {"paper_faithful": True}}, epochs
        if variant == "label":
            return {"label_force": LABEL_FORCE_N}, epochs
        if variant == "recipe":
            ch = (choice or {})[m]
            return {"learned_options": {"lr": ch["lr"]}}, int(ch["epochs"])
        raise ConfigError(f"variant: expected base, minutes=M, paper_faithful, label or recipe, got {variant!r}")

    cells: dict[Key, Any] = {}

    def claim_jobs(keys: Iterable[Key], choice: Mapping[str, Any] | None = None) -> list[tuple]:
        jobs = []
        for k in keys:
            if k in cells:
                continue
            w, d, t, m, v = k
            o, ep = options(w, d, m, v, choice)
            jobs.append((k, ("claim", preps[(w, d)], m, dict(cfgs[w][0]), quick, dict(windows), opts["threads"], ep,
                             int(t), o)))
        return list(dict((k, j) for k, j in jobs).items())

    # ---- phase 1: the grid, the learning curve, the search
    keys = [(w, d, t, m, "base") for w in worlds for d, t in reps for m in methods]
    if "MAD-CNN" in methods:
        keys += [(w, d, t, "MAD-CNN", f"minutes={float(mm):g}") for w in worlds for d, t in reps for mm in minutes]
    jobs = claim_jobs(keys)
    grid = _search_grid(eff_epochs)  # declared in every run; run only with ``search``
    search_jobs = [] if not search else [
        ("search", preps[(EXPLAIN_WORLD, d0)], str(val_ds.root), m, dict(fcfg), quick, dict(windows), opts["threads"],
         ep, int(explain_reps[0][1]), lr) for m in methods for lr, ep in grid]
    results = run_cells(paper_cell, [j for _, j in jobs] + search_jobs, progress=progress,
                        desc="paper: grid, learning curve, search", **opts)
    for (k, _), r in zip(jobs, results[:len(jobs)]):
        cells[k] = r
    points = results[len(jobs):]
    choice = {m: _choose([p for p in points if p["method"] == m], (1e-3, eff_epochs)) if search else
              {"lr": 1e-3, "epochs": eff_epochs, "score": None, "changed": False, "not_run": True} for m in methods}

    # ---- the claims, then the experiments that explain the gaps
    instances = claim_instances(cells, reps, methods, worlds, decisive, why_not, longest)
    need = _needed(_explained(instances, explain), methods)
    keys = []
    for f, ms in need.items():
        fac = _factor(f)
        for m in ms:
            if fac.kind == "spread":
                keys += [(EXPLAIN_WORLD, d0, t, m, "base") for t in seed_seeds]
            elif f == "recipe":
                if choice[m]["changed"]:
                    keys += [(EXPLAIN_WORLD, d, t, m, "recipe") for d, t in explain_reps]
            else:
                v = f"minutes={longest:g}" if fac.variant == "minutes=longest" else fac.variant
                if v == f"minutes={PAPER_MINUTES:g}":
                    continue
                keys += [(EXPLAIN_WORLD, d, t, m, v) for d, t in explain_reps]
    jobs = claim_jobs(keys, choice)

    def finish(explained: Sequence[Mapping[str, Any]], interim: bool) -> dict[str, Any]:
        """Build the results, write results.json, results.md and the figures; an interim set before the
        explanations run (a run stopped there keeps its claims table)."""
        wall = time.perf_counter() - t_start
        claims_out = []
        for i in instances:
            o = {k: v for k, v in i.items() if not k.startswith("_")}
            if decisive:
                o["rule_outcome"] = i["_outcome"]
            elif paper_scale and i["verdict"] == "needs a full run":
                # a run at the paper's scale with fewer seeds: what the rule says of its numbers, marked as such
                o["provisional_outcome"], o["provisional_gap"] = i["_outcome"], i["_gap"]
            claims_out.append(o)
        rows = []
        for (w, d, t, m, v), c in sorted(cells.items(), key=lambda kv: tuple(str(x) for x in kv[0])):
            for (lv, cf, mode), r in c["index"].items():
                if cf in _ROW_CF or (m == "MAD-CNN" and v == "base"):
                    rows.append({"world": w, "data_seed": d, "train_seed": t, "variant": v, **r})
        cell_info = [{"world": w, "data_seed": d, "train_seed": t, "method": m, "variant": v, **c["info"]}
                     for (w, d, t, m, v), c in sorted(cells.items(), key=lambda kv: tuple(str(x) for x in kv[0]))]
        res = {
            "format": FORMAT, "version": 1,
            "config": {
                "command": command, "library_version": __version__, "quick": bool(quick), "scale": scale,
                "train_scale": train_scale, "epochs": eff_epochs, "epochs_given": epochs,
                "seeds": [int(x) for x in seeds],
                "data_seeds": [int(d) for d in data_seeds], "replicates": [list(r) for r in reps],
                "methods": list(methods), "worlds": {w: f"studies/scenarios/{WORLDS[w]}.json" for w in worlds},
                "modes": list(MODES), "learning_curve_minutes": [PAPER_MINUTES] + [float(m) for m in minutes],
                "explain": explain, "explain_world": EXPLAIN_WORLD,
                "explain_replicates": [list(r) for r in explain_reps],
                "seed_factor": {"data_seed": d0, "training_seeds": seed_seeds}, "label_force_N": LABEL_FORCE_N,
                "default_switch_N": float(cfgs[EXPLAIN_WORLD][0]["collision"]["switch_threshold"]),
                "full_run": decisive, "why_not_full": why_not or None, "interim": interim, "backend": opts,
                "evaluation": dict(windows),
                "wall_s": round(wall, 1), "data_s": round(t_data, 1), "cells": len(cells) + len(points),
                "datasets": {f"{w}/{d}": p["dataset"] for (w, d), p in preps.items()},
                "validation_dataset": None if val_ds is None else str(val_ds.root), "search_run": val_ds is not None,
                "interval": "95 % percentile bootstrap of the mean over replicates (over the events with one "
                            "replicate)",
            },
            "verdicts": list(VERDICTS),
            "claims": claims_out,
            "explained": [{"id": i["id"], "world": i["world"], "mode": i["mode"], "moved_most_by": i["moved_most_by"],
                           "closed_by": i["closed_by"]} for i in explained],
            "factors": [{"name": f.name, "title": f.title, "varied": f.varied, "kind": f.kind} for f in FACTORS],
            "recipe_check": recipe_check(_positive_share(preps[(EXPLAIN_WORLD, d0)]["quick_train"]
                                                         or preps[(EXPLAIN_WORLD, d0)]["dataset"])),
            "search": {"grid": [{"lr": lr, "epochs": ep} for lr, ep in grid], "published": {"lr": 1e-3,
                                                                                            "epochs": eff_epochs},
                       "world": EXPLAIN_WORLD, "replicate": list(explain_reps[0]),
                       "validation": f"data seed {VALIDATION_SEED + d0}: train_collision and train_free splits "
                                     "(level 4)",
                       "score": "validation DFn + FPn (the paper's counts, no filter)", "points": points,
                       "choice": choice},
            "learning_curve": _curve(cells, reps, worlds, [PAPER_MINUTES] + [float(m) for m in minutes]),
            "cells": cell_info,
            "rows": rows,
        }
        res = jsonable(res)
        res["training"] = training_summary(res)
        out.mkdir(parents=True, exist_ok=True)
        (out / "figures").mkdir(exist_ok=True)
        res["figures"] = _figures(out / "figures", res)
        atomic_write_json(out / "results.json", res)
        atomic_write_text(out / "results.md", render_markdown(res))
        return res

    if jobs:
        finish([], True)
        for (k, _), r in zip(jobs, run_cells(paper_cell, [j for _, j in jobs], progress=progress,
                                             desc="paper: explanations", **opts)):
            cells[k] = r
    explained = explain_instances(instances, cells, reps, explain_reps, seed_seeds, choice, worlds, explain, longest)
    return finish(explained, False)


def _curve(cells: Mapping[Key, Any], reps: Sequence[tuple[int, int]], worlds: Sequence[str],
           minutes: Sequence[float]) -> list[dict[str, Any]]:
    """MAD-CNN's learning curve: DFn (per 516 events), DD and FPn in total without a filter, per world, mode and
    training length, over the replicates."""
    out = []
    for w in worlds:
        for mode in MODES:
            for mm in minutes:
                v = "base" if mm == PAPER_MINUTES else f"minutes={mm:g}"
                row = {"world": w, "mode": mode, "minutes": mm}
                for fld in ("DFn", "DD", "FPn"):
                    c = Claim("curve", "data", "", 0.0, "value", (Read("MAD-CNN", fld),), "", "")
                    iv = _interval(c, cells, w, mode, reps, v, max(minutes))
                    row.update({fld: iv["ours"], f"{fld}_ci_low": iv["ci_low"], f"{fld}_ci_high": iv["ci_high"],
                                f"{fld}_n": iv["n"]})
                out.append(row)
    return out


# --------------------------------------------------------------------------- the report
def _value(v: Any, lo: Any = None, hi: Any = None) -> str:
    """A value with its interval, ``v [lo, hi]``."""
    s = fmt(v)
    if lo is not None and hi is not None:
        s += f" [{fmt(lo)}, {fmt(hi)}]"
    return s


def _cell(i: Mapping[str, Any]) -> str:
    """A claims-table cell: ours [interval] and the verdict (with the gap where not reproduced)."""
    s = _value(i["ours"], i["ci_low"], i["ci_high"])
    if i["verdict"] == "not reproduced":
        g = i.get("gap")
        return f"{s} **not reproduced**" + ("" if g is None else f" (gap {g:+.1f})")
    if i["verdict"] == "reproduced":
        return f"{s} reproduced"
    if i.get("provisional_outcome") in ("reproduced", "not reproduced"):
        g = i.get("provisional_gap")
        gap = "" if g is None or i["provisional_outcome"] == "reproduced" else f", gap {g:+.1f}"
        return f"{s} needs a full run (provisional: {i['provisional_outcome']}{gap})"
    return f"{s} {i['verdict']}" if i["ours"] is not None else i["verdict"]


def _paper(i: Mapping[str, Any]) -> str:
    """The paper's figure, or how it puts the claim where it gives none."""
    if i["paper"] is None:
        return i.get("paper_text") or "(no number)"
    return f"{float(i['paper']):g}"


def render_markdown(res: Mapping[str, Any]) -> str:
    """``results.md``: the claims table first, then the run, the explanations, the recipe check and search, the
    learning curve and the definitions."""
    cfg = res["config"]
    combos = [(w, m) for w in cfg["worlds"] for m in cfg["modes"]]
    by = {(i["id"], i["world"], i["mode"]): i for i in res["claims"]}
    ids = list(dict.fromkeys(i["id"] for i in res["claims"]))
    head = ["part", "claim", "paper", "unit"] + [f"{_WORLD_TITLES[w]}, {m} mode" for w, m in combos]
    body = []
    for cid in ids:
        first = by[(cid, *combos[0])]
        body.append([first["group"], first["claim"], _paper(first), first["unit"]]
                    + [_cell(by[(cid, w, m)]) for w, m in combos])
    counts = {v: sum(1 for i in res["claims"] if i["verdict"] == v) for v in res["verdicts"]}
    lines = ["# The MAD-CNN paper's claims, reproduced or not", "",
             "Ours: mean [95 % interval]; counts on the paper's scale (failures per its events, false positives per "
             "its minutes of free motion). Verdicts: " + ", ".join(f"{v} {n}" for v, n in counts.items()) + ".", ""]
    lines += table(head, body)
    if cfg.get("interim"):
        lines += ["**Interim**: written before the experiments that explain the gaps ran; the run goes on and "
                  "replaces this file when they are done.", ""]
    if not cfg["full_run"]:
        lines += [f"**No verdict in this run**: {cfg['why_not_full']}. A full run (scale 1, the published epochs, at "
                  f"least {MIN_TRAIN_SEEDS} training seeds and {MIN_DATA_SEEDS} data seeds) decides; here every "
                  "testable claim is marked `needs a full run`"
                  + ("; at the paper's scale, the rule's outcome on this run's numbers is shown as provisional."
                     if any("provisional_outcome" in i for i in res["claims"]) else "."), ""]
    lines += ["## How this was run", "",
              f"- command: `{cfg['command']}`" if cfg.get("command") else "- command: (called from Python)",
              f"- wall time {cfg['wall_s']:.0f} s ({cfg['data_s']:.0f} s of it data), {cfg['cells']} cells on "
              f"{cfg['backend']['backend']} with {cfg['backend']['workers']} worker(s), {cfg['backend']['threads']} "
              f"thread(s) each",
              f"- scale {cfg['scale']:g} (training collisions at {cfg['train_scale']:g}), epochs: {cfg['epochs']}; "
              f"replicates (data seed, training seed): {', '.join(str(tuple(r)) for r in cfg['replicates'])}",
              "- worlds: " + ", ".join(f"{_WORLD_TITLES[w]} (`{f}`)" for w, f in cfg["worlds"].items())
              + "; modes: paper (after-the-fact filter, rising-edge false positives), causal (the robot's alarms)",
              f"- methods: {', '.join(cfg['methods'])}; learning curve of MAD-CNN at "
              f"{', '.join(f'{m:g}' for m in cfg['learning_curve_minutes'])} min"]
    nothing = [c for c in res["cells"] if c.get("learned") is False]
    if nothing:
        lines.append(f"- {len(nothing)} of {len(res['cells'])} trained detectors learned nothing at this scale "
                     "(they detect fewer than half of their own training collisions): "
                     + ", ".join(sorted({f"{c['method']} ({c['variant']})" for c in nothing})))
    lines.append("")
    lines += _training_md(res)
    lines += _explanations_md(res)
    lines += _search_md(res)
    lines += _curve_md(res)
    lines += ["## Definitions", "",
              "- interval: " + cfg["interval"] + f" (seed {BOOT_SEED}); a replicate is a (data seed, training seed) "
              "pair, so each draws the data and the training anew.",
              "- rule: a point claim is reproduced when the paper's value lies inside our interval or the whole "
              "interval is better; an ordering (\"A misses fewer than B\") when the whole interval is on the paper's "
              "side of zero; gap = ours - paper.",
              "- FPn: paper mode, rising edges of the filtered decision in the free-motion recordings; causal mode, "
              "the robot's false alarms there (each holds 1 s).",
              f"- explanations: each factor varied alone in the {_WORLD_TITLES[cfg['explain_world']]} world on the "
              f"replicates {', '.join(str(tuple(r)) for r in cfg['explain_replicates'])}; effect = variant - base, "
              "paired over replicates; the label factor closes the switch at "
              f"{cfg['label_force_N']:g} N instead of {cfg['default_switch_N']:g} N.", ""]
    lines += ["Figures: " + ", ".join(f"`figures/{Path(f).name}`" for f in res.get("figures", [])) + ".", ""]
    return "\n".join(lines)


def training_summary(res: Mapping[str, Any]) -> list[dict[str, Any]]:
    """How many of its own training collisions each trained detector detects, per world and method.

    Over the grid's cells (variant ``"base"``), in the order of the run's replicates: ``detected`` and ``events``
    per replicate, and ``under_half``, the replicates that detect fewer than half of their training collisions
    (such a training learned little; its test rows stay in the claims, as the published recipe's outcome).
    """
    cfg = res["config"]
    order = {tuple(r): i for i, r in enumerate(cfg["replicates"])}
    out = []
    for w in cfg["worlds"]:
        for m in cfg["methods"]:
            cs = sorted((c for c in res["cells"] if c["world"] == w and c["method"] == m and c["variant"] == "base"
                         and (c["data_seed"], c["train_seed"]) in order and c.get("train_events")),
                        key=lambda c: order[(c["data_seed"], c["train_seed"])])
            if not cs:
                continue
            out.append({"world": w, "method": m, "replicates": [[c["data_seed"], c["train_seed"]] for c in cs],
                        "detected": [int(c["train_detected"]) for c in cs],
                        "events": [int(c["train_events"]) for c in cs],
                        "under_half": sum(1 for c in cs if 2 * int(c["train_detected"]) < int(c["train_events"]))})
    return out


def _training_md(res: Mapping[str, Any]) -> list[str]:
    """The trained detectors' detection of their own training collisions, per replicate."""
    summary = training_summary(res)
    if not summary:
        return []
    lines = ["## The trained detectors", "",
             "How many of its own training collisions each detector detects after training (no filter), per "
             "replicate in the run's order. A training that detects fewer than half of them learned little; its "
             "test rows stay in the claims: they are the published recipe's outcome on that seed.", ""]
    body = [[_WORLD_TITLES[s["world"]], s["method"], ", ".join(f"{d}/{e}" for d, e in zip(s["detected"], s["events"])),
             f"{s['under_half']} of {len(s['detected'])}"] for s in summary]
    lines += table(["world", "method", "training collisions detected", "under half"], body)
    return lines


def _effect_cell(e: Mapping[str, Any] | None) -> str:
    """An explanations-table cell: a factor's effect [interval] and our value with it, or the seed's spread."""
    if e is None:
        return "-"
    if e["factor"] == "seed":
        if e.get("sd") is None:
            return "-"
        return (f"sd {fmt(e['sd'])} [{fmt(e['sd_ci_low'])}, {fmt(e['sd_ci_high'])}], range {fmt(e['min'])}-"
                f"{fmt(e['max'])}" + (" (holds the paper's)" if e["paper_within_range"] else ""))
    if e.get("effect") is None:
        return "-"
    if e.get("effect_ci_low") is None:
        return f"{e['effect']:+.1f} ({e.get('note', '')})"
    if e.get("n", 0) < 2:
        return f"{e['effect']:+.1f} -> {fmt(e['variant'])} (one replicate, no interval)" \
            + (" closes it" if e.get("closes_gap") else "")
    s = f"{e['effect']:+.1f} [{e['effect_ci_low']:+.1f}, {e['effect_ci_high']:+.1f}] -> {fmt(e['variant'])}"
    return s + (" closes it" if e.get("closes_gap") else "")


def _explanations_md(res: Mapping[str, Any]) -> list[str]:
    """The explanations: one row per explained claim, world and mode, one column per factor."""
    cfg = res["config"]
    shown = [i for i in res["claims"] if "explanations" in i]
    lines = ["## What explains the gaps", ""]
    if not shown:
        if cfg.get("interim"):
            return lines + ["The experiments that explain the gaps are running (an interim file).", ""]
        return lines + ["No claim was explained in this run (--explain " + cfg["explain"] + ").", ""]
    if not cfg["full_run"]:
        lines += ["This run is too small for verdicts: the explanations below ran for the claims that its own "
                  "numbers miss, to show their shape; they are no result.", ""]
    facs = [f for f in res["factors"]]
    head = ["claim", "world, mode", "ours", "paper"] + [f["title"] for f in facs] + ["moves it most"]
    body = []
    for i in shown:
        eff = {e["factor"]: e for e in i["explanations"]}
        body.append([i["claim"], f"{_WORLD_TITLES[i['world']]}, {i['mode']}",
                     _value(i["ours"], i["ci_low"], i["ci_high"]), _paper(i)]
                    + [_effect_cell(eff.get(f["name"])) for f in facs]
                    + [next((f["title"] for f in facs if f["name"] == i.get("moved_most_by")), "-")])
    lines += ["Each factor varied alone: effect on our value (variant - base) [95 % interval] -> our value with "
              "it; `closes it` where the variant reproduces the paper's figure. The seed column is the training "
              "seed's spread on fixed data.", ""]
    lines += table(head, body)
    lines += ["Factors: " + "; ".join(f"**{f['title']}**: {f['varied']}" for f in facs) + ".", ""]
    return lines


def _search_md(res: Mapping[str, Any]) -> list[str]:
    """The recipe check, the search and whether the paper's numbers come within reach with its choice."""
    s = res["search"]
    lines = ["## A fair chance for the learned detectors", "", "### The training recipe", ""]
    lines += table(["item", "paper", "authors' code", "ours", "agrees with the code"],
                   [[r["item"], r["paper"], r["authors_code"], r["ours"], r["agrees"]] for r in res["recipe_check"]])
    grid = ", ".join(f"lr {g['lr']:g} x {g['epochs']} epochs" for g in s["grid"])
    lines += ["### The search (validation data only)", "",
              f"Pre-declared grid: {grid} (the published recipe, lr {s['published']['lr']:g} and "
              f"{s['published']['epochs']} epochs, first: it wins ties). Trained on the replicate "
              f"{tuple(s['replicate'])}'s training collisions in the {_WORLD_TITLES[s['world']]} world, scored on "
              f"{s['validation']} by {s['score']}; never on a test split.", ""]
    body = []
    for p in s["points"]:
        ch = s["choice"][p["method"]]
        mark = "chosen" if (p["lr"], p["epochs"]) == (ch["lr"], ch["epochs"]) else ""
        body.append([p["method"], f"{p['lr']:g}", str(p["epochs"]), f"{p['DFn']}/{p['events']}", str(p["FPn_free"]),
                     str(p["score"]), mark])
    lines += table(["method", "lr", "epochs", "validation DFn", "validation FPn", "score", ""], body)
    changed = [m for m, c in s["choice"].items() if c["changed"]]
    if not s["points"]:
        lines += ["The search was not run (--no-search): every method trained with the published recipe.", ""]
    else:
        lines += [("The search changed the recipe of " + ", ".join(changed) + "." if changed
                   else "The search kept the published recipe for every method."), ""]
    tried = [(i, e) for i in res["claims"] if i["mode"] == "paper" for e in i.get("explanations", [])
             if e["factor"] == "recipe" and e.get("variant") is not None]
    if tried:
        n_in = sum(1 for _, e in tried if e["closes_gap"])
        lines += [f"Within reach with the chosen recipe (the paper's evaluation, {_WORLD_TITLES[EXPLAIN_WORLD]}): "
                  f"{n_in} of the {len(tried)} explained claims it was tried on.", ""]
        body = [[i["claim"], _paper(i), _value(i["ours"], i["ci_low"], i["ci_high"]),
                 _value(e["variant"], e["variant_ci_low"], e["variant_ci_high"]), "yes" if e["closes_gap"] else "no"]
                for i, e in tried if i["id"] in HEADLINE]
        if body:
            lines += table(["claim", "paper", "published recipe", "chosen recipe", "within reach"], body)
    return lines


def _curve_md(res: Mapping[str, Any]) -> list[str]:
    """MAD-CNN's learning curve as a table."""
    lines = ["## Data efficiency: MAD-CNN's learning curve", "",
             "Trained on the paper's 4 min of level-4 collisions and on more (the extra minutes are the training split "
             "simulated with the next data seeds, never a test recording); all levels, no filter.", ""]
    body = [[_WORLD_TITLES[r["world"]], r["mode"], f"{r['minutes']:g}",
             _value(r["DFn"], r["DFn_ci_low"], r["DFn_ci_high"]), _value(r["DD"], r["DD_ci_low"], r["DD_ci_high"]),
             _value(r["FPn"], r["FPn_ci_low"], r["FPn_ci_high"])] for r in res["learning_curve"]]
    lines += table(["world", "mode", "training minutes", "DFn per 516 events", "DD (ms)", "FPn per 45 min"], body)
    return lines


# --------------------------------------------------------------------------- figures
_OUTCOME_COLOR = {"reproduced": "tab:green", "not reproduced": "tab:red", "not testable here": "0.6",
                  "needs a full run": "tab:blue"}


def _figures(folder: Path, res: Mapping[str, Any]) -> list[str]:
    """Every figure of the study, written under ``folder``; their paths."""
    out = [str(_claims_figure(folder / f"claims_{g}.png", res, g))
           for g in dict.fromkeys(i["group"] for i in res["claims"])
           if any(i["ours"] is not None for i in res["claims"] if i["group"] == g)]
    out.append(str(_sweep_figure(folder / "filter_sweep.png", res)))
    out.append(str(_curve_figure(folder / "learning_curve.png", res)))
    if any("explanations" in i for i in res["claims"]):
        out.append(str(_explain_figure(folder / "explanations.png", res)))
    return out


def _claims_figure(path: Path, res: Mapping[str, Any], group: str) -> Path:
    """Each claim of a group: our interval per world and mode against the paper's value (one panel per unit)."""
    from .figures import _save, plt

    inst = [i for i in res["claims"] if i["group"] == group]
    units = list(dict.fromkeys(i["unit"] for i in inst))
    ids = {u: list(dict.fromkeys(i["id"] for i in inst if i["unit"] == u)) for u in units}
    combos = [(w, m) for w in res["config"]["worlds"] for m in res["config"]["modes"]]
    heights = [max(1.5, 0.32 * len(ids[u]) * 1.2) for u in units]
    fig, axes = plt.subplots(len(units), 1, figsize=(9, sum(heights) + 1.0), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    marks = {"paper": "o", "causal": "s"}
    for ax, u in zip(axes[:, 0], units):
        names = []
        for y, cid in enumerate(ids[u]):
            rows = {(i["world"], i["mode"]): i for i in inst if i["id"] == cid}
            first = next(iter(rows.values()))
            names.append(first["claim"][:70])
            if first["paper"] is not None:
                ax.plot([first["paper"]], [y], marker="|", color="k", ms=16, mew=2)
            for k, (w, m) in enumerate(combos):
                i = rows.get((w, m))
                if i is None or i["ours"] is None:
                    continue
                yy = y + (k - (len(combos) - 1) / 2) * 0.17
                col = _OUTCOME_COLOR[i["verdict"]]
                lo = i["ci_low"] if i["ci_low"] is not None else i["ours"]
                hi = i["ci_high"] if i["ci_high"] is not None else i["ours"]
                ax.plot([lo, hi], [yy, yy], color=col, lw=1.5)
                ax.plot([i["ours"]], [yy], marker=marks[m], color=col, ms=5,
                        mfc=col if w == EXPLAIN_WORLD else "white")
        ax.set_yticks(range(len(names)))
        ax.set_yticklabels(names, fontsize=7)
        ax.set_ylim(len(names) - 0.5, -0.5)
        ax.set_xlabel(u)
        ax.grid(alpha=0.3, axis="x")
    handles = [plt.Line2D([], [], color="k", marker="|", ls="", ms=12, mew=2, label="paper")]
    handles += [plt.Line2D([], [], color=c, lw=2, label=v) for v, c in _OUTCOME_COLOR.items()]
    handles += [plt.Line2D([], [], color="k", marker=marks[m], ls="", mfc=f, label=f"{_WORLD_TITLES[w]}, {m}")
                for w, f in (("firm_hits", "k"), ("default", "white")) for m in marks]
    fig.legend(handles=handles, loc="upper center", ncol=4, fontsize=7, bbox_to_anchor=(0.5, 1.0))
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return _save(fig, path)


def _sweep_figure(path: Path, res: Mapping[str, Any]) -> Path:
    """MAD-CNN's failures and delay against the filter (0-20 ms), per world and mode, with the paper's figures."""
    from .figures import _save, plt

    rows = [r for r in res["rows"] if r["method"] == "MAD-CNN" and r["variant"] == "base" and r["level"] == "total"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for (w, m), ls in zip([(w, m) for w in res["config"]["worlds"] for m in res["config"]["modes"]],
                          ("-", "--", ":", "-.")):
        cf = sorted({r["cf_ms"] for r in rows if r["world"] == w and r["cf_mode"] == m})
        dfn, dd = [], []
        for c in cf:
            sel = [r for r in rows if r["world"] == w and r["cf_mode"] == m and r["cf_ms"] == c and r["events"]]
            dfn.append(np.mean([516.0 * r["DFn"] / r["events"] for r in sel]) if sel else np.nan)
            d = [r["DD_mean_ms"] for r in sel if r["DD_mean_ms"] is not None]
            dd.append(np.mean(d) if d else np.nan)
        a1.plot(cf, dfn, ls=ls, label=f"{_WORLD_TITLES[w]}, {m}")
        a2.plot(cf, dd, ls=ls, label=f"{_WORLD_TITLES[w]}, {m}")
    upto = claim_by_id("filter:DFn_upto_15ms")
    at20 = claim_by_id("filter:DFn_20ms")
    a1.plot(upto.reads[0].cfs, [upto.paper] * len(upto.reads[0].cfs), "kx", label="paper")
    a1.plot([20.0], [at20.paper * PAPER_EVENTS["total"] / at20.reads[0].per_events], "kx")
    dd0 = claim_by_id("ablation:MAD-CNN:DD:total").paper
    a2.plot([0.0, 20.0], [dd0, claim_by_id("filter:DD_20ms").paper], "kx", label="paper")
    a2.axhline(dd0 * (1.0 + claim_by_id("filter:DD_max_increase").paper / 100.0), color="k", ls=":", lw=1,
               label="paper: at most +6.5 %")
    a1.set_xlabel("continuous filter (ms)")
    a1.set_ylabel("MAD-CNN detection failures per 516 events")
    a2.set_xlabel("continuous filter (ms)")
    a2.set_ylabel("MAD-CNN mean detection delay (ms)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle("MAD-CNN and the continuous filter (all levels; mean over replicates)")
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return _save(fig, path)


def _curve_figure(path: Path, res: Mapping[str, Any]) -> Path:
    """MAD-CNN's failures against its training minutes, per world and mode, with intervals and the paper's 0 at 4."""
    from .figures import _save, plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for (w, m), mk in zip([(w, m) for w in res["config"]["worlds"] for m in res["config"]["modes"]], "osD^"):
        pts = [r for r in res["learning_curve"] if r["world"] == w and r["mode"] == m and r["DFn"] is not None]
        if not pts:
            continue
        x = np.array([r["minutes"] for r in pts])
        y = np.array([r["DFn"] for r in pts])
        lo = np.array([r["DFn_ci_low"] if r["DFn_ci_low"] is not None else r["DFn"] for r in pts])
        hi = np.array([r["DFn_ci_high"] if r["DFn_ci_high"] is not None else r["DFn"] for r in pts])
        ax.errorbar(x, y, yerr=[y - lo, hi - y], marker=mk, capsize=3, label=f"{_WORLD_TITLES[w]}, {m}")
    ax.plot([PAPER_MINUTES], [0.0], "kx", ms=10, mew=2, label="paper (4 min)")
    ax.set_xlabel("training collisions (min, level 4)")
    ax.set_ylabel("MAD-CNN detection failures per 516 events")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def _explain_figure(path: Path, res: Mapping[str, Any]) -> Path:
    """For the explained headline claims (`HEADLINE`, the paper's evaluation in the explanations' world, or else
    the first explained ones): our value under each factor, with its interval, against the base and the paper's."""
    from .figures import _save, plt

    shown = [i for i in res["claims"] if "explanations" in i and i["id"] in HEADLINE
             and i["world"] == EXPLAIN_WORLD and i["mode"] == "paper"]
    shown = shown or [i for i in res["claims"] if "explanations" in i][:6]
    fig, axes = plt.subplots(len(shown), 1, figsize=(8, 1.6 * len(shown) + 0.8), squeeze=False)
    for ax, i in zip(axes[:, 0], shown):
        labels, vals, lows, highs = ["base"], [i["ours"]], [i["ci_low"]], [i["ci_high"]]
        for e in i["explanations"]:
            if e.get("variant") is not None:
                labels.append(e["factor"])
                vals.append(e["variant"])
                lows.append(e["variant_ci_low"])
                highs.append(e["variant_ci_high"])
        y = np.arange(len(labels))
        v = np.array(vals, dtype=float)
        lo = np.array([a if a is not None else b for a, b in zip(lows, vals)], dtype=float)
        hi = np.array([a if a is not None else b for a, b in zip(highs, vals)], dtype=float)
        ax.errorbar(v, y, xerr=[v - lo, hi - v], fmt="o", color="tab:blue", capsize=3)
        if i["paper"] is not None:
            ax.axvline(i["paper"], color="k", ls=":", lw=1)
        ax.set_yticks(y)
        ax.set_yticklabels(labels, fontsize=7)
        ax.invert_yaxis()
        ax.set_title(f"{i['claim'][:80]} ({_WORLD_TITLES[i['world']]}, {i['mode']})", fontsize=8)
        ax.set_xlabel(i["unit"], fontsize=7)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("Each factor varied alone: our value [95 % interval]; dotted: the paper's value", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return _save(fig, path)


# --------------------------------------------------------------------------- the command
def build_parser() -> ArgumentParser:
    """The command's options (`vsadyn.cli` convention: defaults in the help, one-line errors, ``--debug``)."""
    p = ArgumentParser("python -m studies.paper", __doc__)
    p.add_argument("--out", default="runs/paper", help="output folder")
    p.add_argument("--quick", action="store_true",
                   help=f"a first look: test data at scale {protocol.QUICK_SCALE}, training collisions at "
                        f"{protocol.QUICK_TRAIN_SCALE}, {protocol.QUICK_EPOCHS} epochs, one replicate; no verdicts")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="training seeds (0 1 2 3 4; 0 with --quick)")
    p.add_argument("--data-seeds", type=int, nargs="+", default=None, help="data seeds (0 1 2; 0 with --quick)")
    p.add_argument("--scale", type=float, default=None,
                   help=f"shrink every duration of the protocol (1, or {protocol.QUICK_SCALE} with --quick)")
    p.add_argument("--train-scale", type=float, default=None,
                   help=f"with --quick: the scale of the training collisions and the learning curve's extra data "
                        f"({protocol.QUICK_TRAIN_SCALE}); without --quick they have the protocol's --scale")
    p.add_argument("--epochs", type=int, default=None,
                   help="the learned detectors' epochs (the published 30, or the quick mode's); the search tries "
                        "these and twice these")
    p.add_argument("--methods", nargs="+", default=None, help=f"some of {' '.join(METHODS)} (all of them)")
    p.add_argument("--minutes", type=float, nargs="*", default=None,
                   help="the learning curve's training lengths beyond 4 min, multiples of 4 "
                        f"({' '.join(f'{m:g}' for m in CURVE_MINUTES)}); none given: no learning curve (its claim is "
                        "then not testable here)")
    p.add_argument("--worlds", nargs="+", choices=tuple(WORLDS), default=None,
                   help=f"the worlds ({' '.join(WORLDS)}); {EXPLAIN_WORLD} among them")
    p.add_argument("--no-search", dest="search", action="store_false",
                   help="skip the recipe search: the published recipe for every method (the search runs without "
                        "this flag: %(default)s)")
    p.add_argument("--explain", choices=("failed", "all", "none"), default="failed",
                   help="the claims whose explaining experiments run: those not reproduced, every testable one, none")
    p.add_argument("--explain-replicates", type=int, default=EXPLAIN_REPLICATES,
                   help="how many replicates (the first ones) the explanations run on")
    p.add_argument("--data", "--cache", dest="data", default=None,
                   help="where generated datasets are cached, by content hash (OUT/data if not given)")
    protocol.add_evaluation_options(p)
    add_fit_cache_options(p)
    add_backend_options(p)
    add_progress(p)
    return p


def parse_args(argv: Sequence[str] | None = None) -> Any:
    """Parse and check ``argv``; fills in the defaults that depend on ``--quick``. A mistake is a `UsageError`."""
    p = build_parser()
    a = p.parse_args(argv)
    check_backend_args(p, a)
    check_fit_cache_args(p, a)
    a.seeds = a.seeds if a.seeds is not None else ([0] if a.quick else [0, 1, 2, 3, 4])
    a.data_seeds = a.data_seeds if a.data_seeds is not None else ([0] if a.quick else [0, 1, 2])
    for name, v in (("--seeds", a.seeds), ("--data-seeds", a.data_seeds)):
        if any(s < 0 for s in v) or len(set(v)) != len(v):
            p.error(f"{name}: expected distinct non-negative integers, got {v}")
    if a.scale is not None and not (math.isfinite(a.scale) and a.scale > 0):
        p.error(f"--scale: expected a positive factor, got {a.scale}")
    if a.epochs is not None and a.epochs < 1:
        p.error(f"--epochs: expected a positive number of epochs, got {a.epochs}")
    if a.train_scale is not None and not a.quick:
        p.error("--train-scale: only with --quick (without it the training data have the protocol's --scale)")
    if a.train_scale is not None and not (math.isfinite(a.train_scale) and a.train_scale > 0):
        p.error(f"--train-scale: expected a positive factor, got {a.train_scale}")
    if a.methods is not None:
        bad = [m for m in a.methods if m not in METHODS]
        if bad:
            p.error(f"unknown methods {bad}; expected some of {list(METHODS)}")
    a.methods = [m for m in METHODS if a.methods is None or m in a.methods]
    a.minutes = a.minutes if a.minutes is not None else list(CURVE_MINUTES)
    for m in a.minutes:
        k = m / PAPER_MINUTES
        if not (math.isfinite(k) and k >= 2 and abs(k - round(k)) < 1e-9):
            p.error(f"--minutes: expected multiples of {PAPER_MINUTES:g} above it (the paper's 4 min), got {m:g}")
    if a.worlds is not None and EXPLAIN_WORLD not in a.worlds:
        p.error(f"--worlds: expected {EXPLAIN_WORLD} among them (the explanations and the search run there), "
                f"got {a.worlds}")
    if a.explain_replicates < 1:
        p.error(f"--explain-replicates: expected a positive number, got {a.explain_replicates}")
    blocks = int(round(max([PAPER_MINUTES] + a.minutes) / PAPER_MINUTES)) - 1
    if max(a.data_seeds) + blocks >= VALIDATION_SEED:
        p.error(f"--data-seeds: expected seeds below {VALIDATION_SEED - blocks} (the learning curve's extra training "
                f"data take the next {blocks} and the validation split {VALIDATION_SEED} + the data seed)")
    if not (a.reset_s > 0 and a.release_ms >= 0):
        p.error(f"--reset-s, --release-ms: expected a positive reset and a release tolerance >= 0, got "
                f"{a.reset_s}, {a.release_ms}")
    return a


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The command: parse ``argv``, run `study`, print the claims table; returns the results."""
    a = parse_args(argv)
    out = Path(a.out)
    scale = a.scale if a.scale is not None else (protocol.QUICK_SCALE if a.quick else 1.0)
    args = list(sys.argv[1:] if argv is None else argv)
    data_root = out / "data" if a.data is None else Path(a.data)
    clear_if_asked(a, data_root)
    res = study(out, seeds=a.seeds, data_seeds=a.data_seeds, scale=scale, quick=a.quick, epochs=a.epochs,
                methods=a.methods, minutes=a.minutes, explain=a.explain, explain_replicates=a.explain_replicates,
                train_scale=a.train_scale, worlds=a.worlds, search=a.search,
                data_root=data_root, fit_cache=fit_cache_root(a, data_root),
                windows={"reset_s": a.reset_s, "release_ms": a.release_ms}, backend=backend_options(a),
                progress=a.progress, command="python -m studies.paper " + " ".join(args))
    md = (out / "results.md").read_text()
    print(md.split("\n## ", 1)[0])
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {len(res['figures'])} figures in "
          f"{out / 'figures'}; wall time {res['config']['wall_s']:.0f} s")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """`run` under the command-line convention; returns the exit status."""
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
