"""What a detection is worth: the detector and the reaction in the loop, and the force a person feels.

What it shows
-------------
The same seeded impacts (`vsadyn.sim.impact.sample_impacts`: a link point
moving at the speed of the paper's point-to-point motions meets a body region
of ISO/TS 15066, `vsadyn.sim.body`) are replayed at every stiffness level
(1-4), body region (free: transient; backed by a wall: clamped), detector and
reaction (`vsadyn.sim.reactions`). Each detector is fitted as in
`studies.compare` (the model-based ones on the identified model) and armed at
the true contact start; its alarm starts the reaction ``latency`` later. The
alarms are the comparison's (`vsadyn.metrics`: the causal continuous filter at
the detector's operating filter or ``--cf-ms``, each alarm held ``--reset-s``),
and the detection is the first alarm that starts at or after the contact (a
false alarm raised before it and still held does not count). As every detector is
causal, each impact is simulated open loop once, the detectors run on its
recording (their batch ``predict``), and the simulation branches from the
saved state at each alarm plus latency (`vsadyn.sim.impact`; a test checks
that this equals a true in-loop run). The reflex retracts along the identified
momentum observer's residual at the alarm (the oracle's along the true
external torque).

Reference rows: ``Oracle`` (alarm at the true contact start) and the reaction
``none`` (nothing happens: the open loop). A delay sweep replays the oracle's
alarm 0-40 ms late: the peak force against the detection delay, and its slope
d(peak)/d(DD) in N per ms.

Per event: detection delay (DD), peak force, force-time integral (FTI), the
largest energy stored in the body, the time above the region's permissible
force (ISO/TS 15066: quasi-static when clamped, twice that when transient) and
whether it was exceeded.

Run
---
::

    python -m studies.safety --out runs/safety [--quick] [--detectors MOB-dyn MAD-CNN ...]
        [--reactions none stop soften ...] [--regions hand chest ...] [--contacts transient clamped]
        [--levels 1 2 3 4] [--impacts N] [--seed N] [--cf-ms 0] [--reset-s 1] [--latency-ms 2] [--data DIR]
        [--backend local|ray --workers N]

Outputs in ``--out``: ``results.json`` (``rows``: one per detector x reaction
x level x region x contact), ``results.md``, ``figures/peak_vs_delay.png``,
``figures/force_traces.png``, and the fitted detectors under ``detectors/``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from vsadyn import ConfigError, __version__
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.detector_io import from_jsonable, load_detector
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.metrics import RESET_S, operating_points
from vsadyn.sim import config_hash, default_config
from vsadyn.sim.body import CONTACTS, ISO_TS_15066, body_region
from vsadyn.sim.impact import ImpactSimulator, safety_config, sample_impacts
from vsadyn.sim.reactions import REACTIONS, parse_reaction

from . import protocol
from . import methods as registry
from .cells import add_backend_options, backend_options, check_backend_args, run_cells
from .fitcache import FitCache, add_fit_cache_options, check_fit_cache_args, clear_if_asked, fit_cache_root
from .markdown import fmt

__all__ = ["DETECTORS", "REFERENCE", "run", "main", "fit_cell", "impact_cell", "summarise", "sensitivity"]

#: the detectors of the full study (any method of `studies.compare` but its reference rows may be named)
DETECTORS = registry.default_methods("safety", by_family=True)
QUICK_DETECTORS = ("MOB-dyn", "MAD-CNN")
#: the alarm at the true contact start (the reference row)
REFERENCE = "Oracle"
#: the observer whose residual gives the reflex its direction
ISOLATION = "MOB-dyn"
REGIONS = ("hand", "lower_arm", "chest", "abdomen")
QUICK_REGIONS = ("hand", "chest")
LEVELS = (1, 2, 3, 4)
DELAYS_MS = (0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0)
QUICK_DELAYS_MS = (0.0, 5.0, 10.0, 20.0)
#: the slope d(peak)/d(DD) is fitted over the delays up to this one [ms]
SLOPE_MAX_MS = 20.0
IMPACTS, QUICK_IMPACTS = 24, 6
#: the detectors' training data: the paper's protocol at this scale (--quick: `studies.compare`'s quick scales)
SCALE = 0.25


# ------------------------------------------------------------------ cells
def fit_cell(prep: Mapping[str, Any], name: str, cfg: Mapping[str, Any], quick: bool, folder: str,
             threads: int, reset_s: float = RESET_S) -> dict[str, Any]:
    """Fit method ``name`` of `studies.compare` on its training splits of the seed ``prep`` describes, find its
    operating filter as the comparison does, and save it.

    The operating filter is the shortest causal filter with at most 10 false alarms per 45 min of free
    motion on the seed's test data (`vsadyn.metrics.operating_points`, every level, alarms held ``reset_s``
    seconds; the longest of the sweep, ``reached: false``, where none has). Returns ``name``, the saved file's
    ``path`` and ``info`` (kind, training time, the operating filter and, for a learned detector, whether it
    learned anything).
    """
    data = protocol.seed_data(prep["dataset"], prep["quick_train"])
    model = None if prep["model"] is None else from_jsonable(prep["model"])
    spec = registry.method(name)
    det = protocol.build_detector(name, model, cfg, prep["seed"], quick, threads=threads)
    train = [r for s in spec.train for r in data["split"](s)]
    test = data["test"]
    ex_i = next(i for i, r in enumerate(test[4]) if r.n_events > 0)
    folders = [prep["dataset"]] + ([prep["quick_train"]] if prep.get("quick_train") else [])
    res = protocol.fit_and_evaluate(name, det, train, test, ex_i, quick, {"reset_s": float(reset_s)},
                                   cache=FitCache(prep.get("fit_cache")), cache_data=folders,
                                   cache_extra={"splits": list(spec.train), "label_force": None}, keep_detector=True)
    det = res.pop("detector")  # fitted here, or read from the fit cache
    op = operating_points(res["rows"])[0]
    info = {k: v for k, v in res["info"].items() if k != "step_us"}
    info.update({"operating_filter_ms": float(op["cf_ms"]) if op["reached"] else float(protocol.SWEEP_MS[-1]),
                 "reached": bool(op["reached"]), "FA_per_hour_free": op.get("FA_per_hour_free")})
    path = Path(folder) / f"{name}-seed{prep['seed']}-{'quick' if quick else 'full'}.det"
    path.parent.mkdir(parents=True, exist_ok=True)
    det.save(path)
    return {"name": name, "path": str(path), "info": info}


def _event_metrics(force: np.ndarray, peak: np.ndarray, energy: np.ndarray, fs: float, limit: float,
                   start: np.ndarray) -> dict[str, np.ndarray]:
    """Per run (columns): peak force, when it comes after the contact start ``start`` (a sample per run),
    force-time integral, largest body energy, time above ``limit``."""
    return {"peak_N": peak.max(axis=0), "peak_ms": (np.argmax(peak, axis=0) - start) * (1000.0 / fs),
            "fti_Ns": force.sum(axis=0) / fs, "energy_J": energy.max(axis=0),
            "above_ms": (force > limit).sum(axis=0) * (1000.0 / fs)}


def impact_cell(seed: int, n_impacts: int, level: int, regions: Sequence[str], contacts: Sequence[str],
                detectors: Sequence[tuple[str, str, float]], isolation: str, reactions: Sequence[str],
                delays_ms: Sequence[float], cfg: Mapping[str, Any], safety: Mapping[str, Any],
                traces_for: str | None, reset_s: float = RESET_S) -> dict[str, Any]:
    """Every region x contact of one stiffness level: the open loop, the detectors' alarms, the branches.

    ``detectors`` are (name, saved file, causal filter [ms]) triples; ``isolation`` the saved
    observer whose residual directs the reflex; a detector's alarm is the first that starts at or
    after the contact (`vsadyn.sim.impact.ImpactSimulator.first_alarms`, alarms held ``reset_s``
    seconds: what the detector in the loop raises). Returns per ``region/contact``
    the per-impact values of every (source, reaction), ``source`` a detector,
    `REFERENCE` or ``Oracle+<d>ms`` of the delay sweep; and, for the region key
    ``traces_for``, the force traces of impact 0 under each reaction.
    """
    setups = sample_impacts(seed, n_impacts, cfg, safety)
    dets = {name: load_detector(path) for name, path, _ in detectors}
    cf_ms = {name: float(cf) for name, _, cf in detectors}
    iso = load_detector(isolation)
    acting = [r for r in reactions if parse_reaction(r).acts]
    out: dict[str, Any] = {}
    for region in regions:
        for contact in contacts:
            reg = body_region(region, contact, alpha=float(safety["body"]["alpha"]))
            sim = ImpactSimulator(setups, level, reg, config=cfg, safety=safety)
            fs, nw, S = sim.fs, sim.n_w, len(setups)
            ol = sim.run(save_states=True)
            recs = sim.recordings(ol)
            start = ol.contact_start.copy()
            resid = [iso.residual(r) for r in recs]
            # alarms per source, in the run's samples (warm-up included); -1: none in the recording
            alarms: dict[str, np.ndarray] = {}
            pre: dict[str, np.ndarray] = {}
            for name, det in dets.items():
                alarms[name], pre[name] = sim.first_alarms(ol, [det.predict(rec) for rec in recs],
                                                           cf_ms=cf_ms[name], reset_s=reset_s)
            for d in delays_ms:
                key = REFERENCE if d == 0 else f"{REFERENCE}+{d:g}ms"
                alarms[key] = start + int(round(d * fs / 1000.0))
                pre[key] = np.zeros(S, dtype=bool)
            # the reflex's direction: the isolation observer's residual at the alarm (the oracle: the truth's)
            def direction(name: str, j: int) -> np.ndarray:
                k = int(alarms[name][j])
                if name.startswith(REFERENCE):
                    return ol.tau_ext[k, :, j]
                return resid[j][min(k - nw, recs[j].n_samples - 1)]

            runs = [(name, j, r) for r in acting for name in alarms for j in range(S)
                    if 0 <= alarms[name][j] and alarms[name][j] + sim.latency_n < sim.N]
            base = _event_metrics(ol.force, ol.force_peak, ol.body_energy, fs, reg.permissible_N, start)
            values: dict[str, dict[str, Any]] = {}
            for name in alarms:
                for r in reactions:
                    values[f"{name}|{r}"] = {k: v.copy() for k, v in base.items()}
            traces = {}
            if runs:
                br = sim.run(src=[j for _, j, _ in runs], reactions=[r for _, _, r in runs],
                             react_at=[int(alarms[n][j]) + sim.latency_n for n, j, _ in runs],
                             directions=np.stack([direction(n, j) for n, j, _ in runs]), branch=ol)
                m = _event_metrics(br.force, br.force_peak, br.body_energy, fs, reg.permissible_N,
                                   start[[j for _, j, _ in runs]])
                for i, (name, j, r) in enumerate(runs):
                    for k in m:
                        values[f"{name}|{r}"][k][j] = m[k][i]
                if traces_for == reg.key:
                    first = detectors[0][0] if detectors else REFERENCE
                    for i, (name, j, r) in enumerate(runs):
                        if name == first and j == 0:
                            traces[r] = br.force[nw:, i].tolist()
            if traces_for == reg.key:
                traces["none"] = ol.force[nw:, 0].tolist()
            for key, v in values.items():
                name = key.split("|")[0]
                a = alarms[name]
                v["detected"] = a >= 0
                v["dd_ms"] = np.where(a >= 0, (a - start) * (1000.0 / fs), np.nan)
                v["pre_alarm"] = pre[name]
            out[reg.key] = {
                "region": region, "contact": contact, "permissible_N": reg.permissible_N, "fs": fs,
                "values": {k: {f: np.asarray(a).tolist() for f, a in v.items()} for k, v in values.items()},
                "speed": [s.speed for s in setups], "traces": traces,
                "trace_alarm_ms": None if not traces else _trace_alarm(alarms, detectors, start, nw, fs),
            }
    return out


def _trace_alarm(alarms: Mapping[str, np.ndarray], detectors: Sequence[tuple[str, str, float]], start: np.ndarray,
                 nw: int, fs: float) -> dict[str, Any]:
    first = detectors[0][0] if detectors else REFERENCE
    a = int(alarms[first][0])
    return {"detector": first, "contact_ms": float((start[0] - nw) * 1000.0 / fs),
            "alarm_ms": None if a < 0 else float((a - nw) * 1000.0 / fs)}


# ------------------------------------------------------------ aggregation
def _mean(a: Sequence[float]) -> float | None:
    x = np.asarray(a, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


def summarise(cells: Mapping[int, Mapping[str, Any]], detectors: Sequence[str], reactions: Sequence[str]
              ) -> list[dict[str, Any]]:
    """One row per detector (and `REFERENCE`) x reaction x level x region x contact."""
    rows = []
    for level, by_region in sorted(cells.items()):
        for key, cell in by_region.items():
            for name in (REFERENCE, *detectors):
                for r in reactions:
                    v = cell["values"][f"{name}|{r}"]
                    peak = np.asarray(v["peak_N"])
                    exceeded = peak > cell["permissible_N"]
                    rows.append({
                        "detector": name, "reaction": r, "level": int(level), "region": cell["region"],
                        "contact": cell["contact"], "permissible_N": cell["permissible_N"], "n": int(peak.size),
                        "detected_share": float(np.mean(v["detected"])), "DD_mean_ms": _mean(v["dd_ms"]),
                        "peak_force_N": float(peak.mean()), "peak_force_max_N": float(peak.max()),
                        "peak_time_median_ms": float(np.median(v["peak_ms"])),
                        "fti_Ns": float(np.mean(v["fti_Ns"])), "energy_J": float(np.mean(v["energy_J"])),
                        "time_above_ms": float(np.mean(v["above_ms"])), "exceeded_share": float(exceeded.mean()),
                        "pre_contact_alarm_share": float(np.mean(v["pre_alarm"])),
                    })
    return rows


def sensitivity(cells: Mapping[int, Mapping[str, Any]], reactions: Sequence[str], delays_ms: Sequence[float]
                ) -> list[dict[str, Any]]:
    """Per level x acting reaction x contact (and ``all`` contacts): the oracle's mean peak force at each delay
    (over the regions and impacts) and the least-squares slope d(peak)/d(DD) [N/ms] over the delays up to
    `SLOPE_MAX_MS`."""
    out = []
    for level, by_region in sorted(cells.items()):
        contacts = list(dict.fromkeys(c["contact"] for c in by_region.values()))
        for contact in ["all", *contacts]:
            sel_cells = [c for c in by_region.values() if contact == "all" or c["contact"] == contact]
            for r in reactions:
                if not parse_reaction(r).acts:
                    continue
                means = []
                for d in delays_ms:
                    key = REFERENCE if d == 0 else f"{REFERENCE}+{d:g}ms"
                    means.append(float(np.mean([np.mean(c["values"][f"{key}|{r}"]["peak_N"]) for c in sel_cells])))
                sel = [i for i, d in enumerate(delays_ms) if d <= SLOPE_MAX_MS]
                x, y = np.asarray(delays_ms)[sel], np.asarray(means)[sel]
                slope = float(np.polyfit(x, y, 1)[0]) if len(sel) >= 2 else None
                out.append({"level": int(level), "reaction": r, "contact": contact,
                            "delays_ms": list(map(float, delays_ms)), "peak_force_N": means,
                            "slope_N_per_ms": slope})
    return out


def below_limit(rows: Sequence[Mapping[str, Any]], detectors: Sequence[str], reactions: Sequence[str]
                ) -> list[dict[str, Any]]:
    """For each detector and level: the share of impacts below the permissible force with no reaction and
    with its best reaction (pooled over regions and contacts; ties go to the lower mean peak)."""
    out = []
    levels = sorted({r["level"] for r in rows})
    for name in (REFERENCE, *detectors):
        for lv in levels:
            per = {}
            for rx in reactions:
                sel = [r for r in rows if r["detector"] == name and r["level"] == lv and r["reaction"] == rx]
                n = sum(r["n"] for r in sel)
                below = sum(r["n"] * (1.0 - r["exceeded_share"]) for r in sel) / n
                peak = sum(r["n"] * r["peak_force_N"] for r in sel) / n
                per[rx] = (below, peak)
            best = max((rx for rx in reactions if parse_reaction(rx).acts), key=lambda rx: (per[rx][0], -per[rx][1]),
                       default="none")
            dd = [r["DD_mean_ms"] for r in rows if r["detector"] == name and r["level"] == lv
                  and r["reaction"] == "none" and r["DD_mean_ms"] is not None]
            det = [r["detected_share"] for r in rows if r["detector"] == name and r["level"] == lv
                   and r["reaction"] == "none"]
            out.append({"detector": name, "level": lv, "below_none": per.get("none", (None,))[0],
                        "best_reaction": best, "below_best": per[best][0], "peak_best_N": per[best][1],
                        "DD_mean_ms": _mean(dd), "detected_share": _mean(det)})
    return out


# ---------------------------------------------------------------- report
def _verdicts(rows: Sequence[Mapping[str, Any]], sens: Sequence[Mapping[str, Any]], reactions: Sequence[str]
              ) -> list[str]:
    """What a millisecond costs and whether a stiffness switch beats a stop, from the measured numbers."""
    lines = []
    for contact in dict.fromkeys(r["contact"] for r in rows):
        sel = [r for r in rows if r["detector"] == REFERENCE and r["reaction"] == "none" and r["contact"] == contact]
        if sel:
            t = np.median([r["peak_time_median_ms"] for r in sel])
            lines.append(f"- Without a reaction, in {contact} contact, the peak force comes {t:.0f} ms after the "
                         "contact starts (median over the levels' and regions' medians).")
    for rx in ("stop", "soften+stop", "soften"):
        for contact in dict.fromkeys(x["contact"] for x in sens if x["contact"] != "all"):
            s = [x for x in sens if x["reaction"] == rx and x["contact"] == contact and x["slope_N_per_ms"] is not None]
            if s:
                lines.append(f"- With `{rx}`, in {contact} contact, a millisecond of detection delay costs "
                             + ", ".join(f"{x['slope_N_per_ms']:.2f} N at level {x['level']}" for x in s)
                             + f" of mean peak force (the oracle's alarm delayed 0-{SLOPE_MAX_MS:g} ms, every region).")
    pairs = [("soften", "stop"), ("soften+stop", "stop")]
    for a, b in pairs:
        if a not in reactions or b not in reactions:
            continue
        parts = []
        for lv in sorted({r["level"] for r in rows}):
            def pooled(rx: str) -> tuple[float, float]:
                sel = [r for r in rows if r["detector"] == REFERENCE and r["level"] == lv and r["reaction"] == rx]
                n = sum(r["n"] for r in sel)
                return (sum(r["n"] * r["peak_force_N"] for r in sel) / n,
                        sum(r["n"] * r["exceeded_share"] for r in sel) / n)
            pa, pb = pooled(a), pooled(b)
            verdict = "beats" if (pa[1] < pb[1] or (pa[1] == pb[1] and pa[0] < pb[0])) else "does not beat"
            parts.append(f"level {lv}: {verdict} ({pa[0]:.1f} N vs {pb[0]:.1f} N mean peak, "
                         f"{100 * pa[1]:.0f} % vs {100 * pb[1]:.0f} % exceeded)")
        lines.append(f"- `{a}` against `{b}` (oracle alarm): " + "; ".join(parts) + ".")
    return lines


def write_markdown(path: Path, results: Mapping[str, Any]) -> None:
    rows, sens, below = results["rows"], results["sensitivity"], results["below_limit"]
    a = results["arguments"]
    filt = (f"one causal filter of {a['cf_ms']:g} ms" if a["cf_ms"] is not None else
            "each detector's operating filter (shortest causal filter with at most 10 false alarms per 45 min of "
            "free motion on its seed's test data, as in studies.compare): "
            + ", ".join(f"{n} {v:g} ms" + ("" if results["detectors"][n].get("reached", True) else " (budget not met)")
                        for n, v in a["cf_ms_per_detector"].items()))
    L = [f"# Safety study: the force a person feels (seed {a['seed']}{', --quick' if a['quick'] else ''})", "",
         f"{a['impacts']} seeded impacts per level and region; detectors armed at the contact start (the first "
         f"alarm that starts there or later, alarms held {a.get('reset_s', RESET_S):g} s), {filt}; "
         f"actuation latency {a['latency_ms']:g} ms; simulated DVSA arm (the ideal world), ISO/TS 15066 Annex A "
         "body regions (transient: twice the quasi-static permissible force); the detectors trained on the paper's "
         f"protocol at scale {a['scale']:g}. Every number is measured by this run.", ""]
    unlearned = [n for n, i in results["detectors"].items() if i.get("learned") is False]
    if unlearned:
        L += [f"**Not results:** {', '.join(unlearned)} learned nothing at this scale (--quick); their rows are "
              "kept in results.json, marked `learned: false`, and left out of the tables below.", ""]
    L += ["## What a millisecond of delay costs, and whether a stiffness switch beats a stop", ""]
    L += _verdicts(rows, sens, a["reactions"]) + [""]
    L += ["## Share of impacts below the permissible force, per detector and level", "",
          "Pooled over every region and contact; `best` is the reaction with the largest share (ties: the "
          "lower mean peak).", "",
          "| detector | level | detected | DD mean [ms] | below, no reaction | best reaction | below, best | "
          "mean peak, best [N] |", "|---|---|---|---|---|---|---|---|"]
    for b in below:
        if b["detector"] in unlearned:
            continue
        L.append(f"| {b['detector']} | {b['level']} | {100 * b['detected_share']:.0f} % | {fmt(b['DD_mean_ms'])} | "
                 f"{fmt(None if b['below_none'] is None else 100 * b['below_none'], 0)} % | {b['best_reaction']} | "
                 f"{100 * b['below_best']:.0f} % | {b['peak_best_N']:.1f} |")
    L += ["", "## Sensitivity d(peak force)/d(DD) [N per ms], the oracle's alarm delayed", "",
          f"Least-squares slope of the mean peak force over the delays 0-{SLOPE_MAX_MS:g} ms.", "",
          "| reaction | contact | " + " | ".join(f"level {lv}" for lv in sorted({s['level'] for s in sens})) + " |",
          "|---|---|" + "---|" * len({s["level"] for s in sens})]
    for rx in dict.fromkeys(s["reaction"] for s in sens):
        for contact in dict.fromkeys(s["contact"] for s in sens):
            L.append(f"| {rx} | {contact} | " + " | ".join(
                fmt(s["slope_N_per_ms"], 2) for s in sens if s["reaction"] == rx and s["contact"] == contact) + " |")
    L += ["", "## Every row", "",
          "| detector | reaction | level | region | contact | limit [N] | detected | DD [ms] | peak mean [N] | "
          "peak max [N] | peak at [ms] | FTI [N s] | energy [mJ] | above [ms] | exceeded | pre-contact alarm |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["detector"] in unlearned:
            continue
        L.append(f"| {r['detector']} | {r['reaction']} | {r['level']} | {r['region']} | {r['contact']} | "
                 f"{r['permissible_N']:.0f} | {100 * r['detected_share']:.0f} % | {fmt(r['DD_mean_ms'])} | "
                 f"{r['peak_force_N']:.1f} | {r['peak_force_max_N']:.1f} | {r['peak_time_median_ms']:.0f} | "
                 f"{r['fti_Ns']:.2f} | "
                 f"{1000 * r['energy_J']:.0f} | {r['time_above_ms']:.0f} | {100 * r['exceeded_share']:.0f} % | "
                 f"{100 * r['pre_contact_alarm_share']:.0f} % |")
    cached = [n for n, i in results["detectors"].items() if i.get("from_cache")]
    L += ["", f"Wall time {results['timing']['total_s']:.0f} s; library version {__version__}; fits read from the "
          f"fit cache (studies.fitcache): {', '.join(cached) or 'none'}.", ""]
    atomic_write_text(path, "\n".join(L))


def figures(out: Path, results: Mapping[str, Any], cells: Mapping[int, Mapping[str, Any]], trace_key: str) -> list[str]:
    """``peak_vs_delay.png`` (per reaction, one curve per level, the limit drawn) and ``force_traces.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    files = []
    sens = results["sensitivity"]
    acting = list(dict.fromkeys(s["reaction"] for s in sens))
    rows = results["rows"]
    if acting:
        n = len(acting)
        cols = min(3, n)
        fig, axes = plt.subplots(int(math.ceil(n / cols)), cols, figsize=(4.2 * cols, 3.4 * math.ceil(n / cols)),
                                 squeeze=False, sharey=True)
        region, contact = trace_key.split("/")
        for ax, rx in zip(axes.ravel(), acting):
            for lv, cell in sorted(cells.items()):
                c = cell[trace_key]
                d = results["arguments"]["delays_ms"]
                y = [np.mean(c["values"][f"{REFERENCE if x == 0 else f'{REFERENCE}+{x:g}ms'}|{rx}"]["peak_N"]) for x in d]
                line, = ax.plot(d, y, "o-", ms=3, label=f"level {lv}")
                for r in rows:
                    if (r["level"] == lv and r["reaction"] == rx and r["region"] == region and r["contact"] == contact
                            and r["detector"] != REFERENCE and r["DD_mean_ms"] is not None):
                        ax.plot(r["DD_mean_ms"], r["peak_force_N"], "x", color=line.get_color())
            ax.axhline(c["permissible_N"], color="k", ls="--", lw=1, label="permissible (ISO/TS 15066)")
            ax.set_title(f"{rx}  ({trace_key})", fontsize=9)
            ax.set_xlabel("detection delay [ms]")
            ax.set_ylabel("mean peak force [N]")
            ax.grid(alpha=0.3)
        for ax in axes.ravel()[n:]:
            ax.axis("off")
        axes.ravel()[0].legend(fontsize=7)
        fig.suptitle("Peak force against detection delay (lines: oracle delayed; x: detectors)", fontsize=10)
        fig.tight_layout()
        fig.savefig(fig_dir / "peak_vs_delay.png", dpi=120)
        plt.close(fig)
        files.append("figures/peak_vs_delay.png")
    lv = max(cells)
    c = cells[lv][trace_key]
    if c["traces"]:
        fig, ax = plt.subplots(figsize=(7.5, 3.8))
        fs = c["fs"]
        t0 = c["trace_alarm_ms"]["contact_ms"]
        for rx, f in c["traces"].items():
            t = np.arange(len(f)) * (1000.0 / fs) - t0
            sel = (t >= -20) & (t <= 400)
            ax.plot(t[sel], np.asarray(f)[sel], lw=1.2, label=rx)
        ax.axhline(c["permissible_N"], color="k", ls="--", lw=1, label="permissible")
        al = c["trace_alarm_ms"]
        if al["alarm_ms"] is not None:
            ax.axvline(al["alarm_ms"] - t0, color="r", ls=":", lw=1, label=f"{al['detector']} alarm")
        ax.set_xlabel("time from contact [ms]")
        ax.set_ylabel("force on the body [N]")
        ax.set_title(f"One impact at level {lv}, {trace_key}, under each reaction", fontsize=10)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(fig_dir / "force_traces.png", dpi=120)
        plt.close(fig)
        files.append("figures/force_traces.png")
    return files


# ------------------------------------------------------------------- CLI
def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.safety", __doc__)
    p.add_argument("--out", default="runs/safety", help="output folder")
    p.add_argument("--quick", action="store_true",
                   help=f"a first look: {QUICK_IMPACTS} impacts, regions {' '.join(QUICK_REGIONS)}, detectors "
                        f"{' '.join(QUICK_DETECTORS)}, delays {QUICK_DELAYS_MS}, the detectors trained as "
                        "studies.compare --quick (learned ones that learned nothing are marked, not reported)")
    p.add_argument("--detectors", nargs="+", default=None,
                   help=f"methods of studies.compare (default {' '.join(DETECTORS)}); the oracle row is always there")
    p.add_argument("--reactions", nargs="+", default=None,
                   help=f"some of {' '.join(REACTIONS)} (default: none stop soften soften+stop reflex zero_g)")
    p.add_argument("--regions", nargs="+", default=None,
                   help=f"ISO/TS 15066 body regions, some of {' '.join(ISO_TS_15066)} (default {' '.join(REGIONS)})")
    p.add_argument("--contacts", nargs="+", default=list(CONTACTS), choices=CONTACTS, help="kinds of contact")
    p.add_argument("--levels", nargs="+", type=int, default=list(LEVELS), help="stiffness levels (1-4)")
    p.add_argument("--impacts", type=int, default=None, help=f"impacts per level and region ({IMPACTS}, "
                                                               f"{QUICK_IMPACTS} with --quick)")
    p.add_argument("--seed", type=int, default=0, help="seed of the impacts, the data and the training")
    p.add_argument("--scale", type=float, default=None,
                   help=f"scale of the detectors' training data ({SCALE}; --quick: studies.compare's quick scales)")
    p.add_argument("--cf-ms", type=float, default=None,
                   help="one causal continuous filter for every detector [ms] (default: each detector's operating "
                        "filter, found as in studies.compare)")
    p.add_argument("--reset-s", type=float, default=RESET_S,
                   help="how long an alarm holds [s] (the comparison's, for the operating filters and the alarms)")
    p.add_argument("--latency-ms", type=float, default=None,
                   help="actuation latency from the alarm to the reaction [ms] (the safety config's, 2 ms)")
    p.add_argument("--data", "--cache", dest="data", default=None,
                   help="where the detectors' training datasets are cached (OUT/data if not given)")
    add_backend_options(p)
    add_fit_cache_options(p)
    add_progress(p)
    return p


DEFAULT_REACTIONS = ("none", "stop", "soften", "soften+stop", "reflex", "zero_g")


def parse_args(argv: Sequence[str] | None = None) -> Any:
    p = build_parser()
    a = p.parse_args(argv)
    check_backend_args(p, a)
    check_fit_cache_args(p, a)
    dets = a.detectors or list(QUICK_DETECTORS if a.quick else DETECTORS)
    bad = [d for d in dets if d not in protocol.METHODS or registry.method(d).kind == "reference"]
    if bad:
        p.error(f"--detectors: unknown or reference methods {bad}; expected some of "
                f"{[m for m in protocol.METHODS if registry.method(m).kind != 'reference']}")
    a.detectors = list(dict.fromkeys(dets))
    rx = a.reactions or list(DEFAULT_REACTIONS)
    for r in rx:
        try:
            parse_reaction(r)
        except ConfigError as exc:
            p.error(f"--reactions: {exc}")
    a.reactions = [parse_reaction(r).name for r in dict.fromkeys(rx)]
    if "none" not in a.reactions:
        a.reactions.insert(0, "none")
    regions = a.regions or list(QUICK_REGIONS if a.quick else REGIONS)
    bad = [r for r in regions if r not in ISO_TS_15066]
    if bad:
        p.error(f"--regions: unknown body regions {bad}; expected some of {list(ISO_TS_15066)}")
    a.regions = list(dict.fromkeys(regions))
    a.contacts = list(dict.fromkeys(a.contacts))
    if any(lv not in LEVELS for lv in a.levels):
        p.error(f"--levels: expected some of {list(LEVELS)}, got {a.levels}")
    a.levels = sorted(set(a.levels))
    a.impacts = a.impacts if a.impacts is not None else (QUICK_IMPACTS if a.quick else IMPACTS)
    if a.impacts < 1:
        p.error(f"--impacts: expected a positive number, got {a.impacts}")
    if a.seed < 0:
        p.error("--seed: expected a non-negative integer")
    if a.scale is not None and not (math.isfinite(a.scale) and a.scale > 0):
        p.error(f"--scale: expected a positive factor, got {a.scale}")
    if a.cf_ms is not None and not (math.isfinite(a.cf_ms) and a.cf_ms >= 0):
        p.error(f"--cf-ms: expected a filter length >= 0 ms, got {a.cf_ms}")
    if not (math.isfinite(a.reset_s) and a.reset_s > 0):
        p.error(f"--reset-s: expected a positive reset time [s], got {a.reset_s}")
    if a.latency_ms is not None and not (math.isfinite(a.latency_ms) and a.latency_ms >= 1.0):
        p.error(f"--latency-ms: expected at least one control period (1 ms), got {a.latency_ms}")
    return a


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, fit the detectors, replay the impacts, write ``--out``; returns the results."""
    a = parse_args(argv)
    t_start = time.perf_counter()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = default_config()
    safety = safety_config(None if a.latency_ms is None else {"reaction": {"latency": a.latency_ms / 1000.0}})
    latency_ms = 1000.0 * float(safety["reaction"]["latency"])
    scale = a.scale if a.scale is not None else (protocol.QUICK_SCALE if a.quick else SCALE)
    data_root = out / "data" if a.data is None else Path(a.data)
    opts = backend_options(a)
    progress = a.progress
    fit_names = list(dict.fromkeys([*a.detectors, ISOLATION]))
    clear_if_asked(a, data_root)
    prep = protocol.prepare_seed(a.seed, cfg, fit_names, scale, a.quick, out, data_root, progress=progress,
                                fit_cache=fit_cache_root(a, data_root))
    fitted = run_cells(fit_cell, [(prep, n, cfg, a.quick, str(out / "detectors"), opts["threads"], a.reset_s)
                                  for n in fit_names], progress=progress, desc="fitting detectors", **opts)
    protocol.seed_data.cache_clear()
    by_name = {f["name"]: f for f in fitted}
    t_fit = time.perf_counter() - t_start
    delays = list(QUICK_DELAYS_MS if a.quick else DELAYS_MS)
    trace_key = f"{a.regions[0]}/{'clamped' if 'clamped' in a.contacts else a.contacts[0]}"
    cf = {n: by_name[n]["info"]["operating_filter_ms"] if a.cf_ms is None else a.cf_ms for n in a.detectors}
    for n in a.detectors:
        by_name[n]["info"]["cf_ms"] = cf[n]
    cells_in = [(a.seed, a.impacts, lv, a.regions, a.contacts, [(n, by_name[n]["path"], cf[n]) for n in a.detectors],
                 by_name[ISOLATION]["path"], a.reactions, delays, cfg, safety, trace_key, a.reset_s)
                for lv in a.levels]
    res = run_cells(impact_cell, cells_in, progress=progress, desc="impacts per level", **opts)
    cells = dict(zip(a.levels, res))
    rows = summarise(cells, a.detectors, a.reactions)
    for r in rows:
        info = by_name.get(r["detector"], {}).get("info", {})
        if info.get("learned") is False:
            r["learned"] = False
    sens = sensitivity(cells, a.reactions, delays)
    results = {
        "schema": 1, "study": "safety", "version": __version__,
        "arguments": {"seed": a.seed, "quick": a.quick, "impacts": a.impacts, "detectors": a.detectors,
                      "reactions": a.reactions, "regions": a.regions, "contacts": a.contacts, "levels": a.levels,
                      "cf_ms": a.cf_ms, "cf_ms_per_detector": cf, "reset_s": a.reset_s, "latency_ms": latency_ms,
                      "delays_ms": delays, "scale": scale},
        "config_hash": config_hash(cfg), "safety_config": safety,
        "regions": {r: dict(ISO_TS_15066[r]) for r in a.regions},
        "detectors": {n: by_name[n]["info"] for n in a.detectors},
        "rows": rows, "sensitivity": sens, "below_limit": below_limit(rows, a.detectors, a.reactions),
        "speeds_m_s": cells[a.levels[0]][trace_key]["speed"],
        "timing": {"fit_s": t_fit},
    }
    results["timing"]["total_s"] = time.perf_counter() - t_start
    results["figures"] = figures(out, results, cells, trace_key)
    results["timing"]["total_s"] = time.perf_counter() - t_start
    atomic_write_json(out / "results.json", results)
    write_markdown(out / "results.md", results)
    if progress:
        print((out / "results.md").read_text().split("## Every row")[0])
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} ({results['timing']['total_s']:.0f} s)")
    return results


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
