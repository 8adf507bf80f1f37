"""``results.md``: the Markdown report of a results object, opening with the verdict.

A study collects each detector's evaluation with `vsadyn.metrics`
(`vsadyn.metrics.evaluate_detector`, or `evaluate_grid` and `rows_from_grid`),
builds the results object (`vsadyn.metrics.build_results`, the schema is in
`vsadyn.metrics.results`), writes it (`vsadyn.metrics.write_results`) and
renders it here (`write_markdown`). Any method name and any level key is
reported; a method's family comes from its ``kind`` in the results.

``results.md`` opens with the verdict: each family's best detector at its
operating point, with intervals, the operating point of every detector and the
figure that says most (the trade-off curves), and each detector's detection at
the false-alarm budget (a ceiling: its threshold chosen on the test free
motion); then the set-up, the ranking's significance, the goals, and the
details (per-level tables, the paper's evaluation beside the robot's, delay
distributions, collision strength, the oracle, the winners of each column,
timing).

This module also forwards the evaluation's names (``trace``,
``evaluate_grid``, ``build_results``, ...) to `vsadyn.metrics` for one release,
and the method registry's (``METHOD_NAMES``, ``METHOD_KINDS``) to
`studies.methods`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import vsadyn.metrics as _metrics
from vsadyn.fileio import atomic_write_text
from vsadyn.metrics import (
    RELEASE_MS,
    RESET_S,
    TOTAL,
    WITHIN_MS,
    index_rows,
    level_order,
    rank,
    validate_results,
    winners,
)

from . import methods as _registry
from .markdown import defined, fmt, num, pct, table

__all__ = ["GOALS", "PAPER_MAD_CNN", "level_title", "render_markdown", "write_markdown"]

#: the project's goals for the best detector (simulated protocol, causal filter included in DD)
GOALS = {"DFn": 0, "FPn_free": 10, "DD_mean_ms": 15.0}

#: MAD-CNN's published totals (paper, ablation table: 516 events, 45 free minutes, no filter)
PAPER_MAD_CNN = {"events": 516, "DFn": 0, "DD_mean_ms": 12.0502, "FPn": 581, "cf_ms": 0.0}

#: names forwarded for one release: the evaluation moved to `vsadyn.metrics`, the method names to `studies.methods`
_MOVED_TO_METRICS = (
    "SCHEMA", "KINDS", "ALARM_FIELDS", "MAX_FA_PER_HOUR_FREE", "MAX_FA_PER_HOUR_STREAM", "ROW_FIELDS",
    "OPTIONAL_ROW_FIELDS", "REFERENCE_METHODS", "CF_MODES", "STAT_FIELDS", "trace", "event_peaks_by_level",
    "evaluate_grid", "row_from_evaluation", "rows_from_grid", "evaluate_method", "mean_over_seeds",
    "results_statistics", "operating_points", "winners", "build_results", "jsonable", "validate_results",
    "write_results", "load_results",
)
_MOVED_TO_REGISTRY = {"METHOD_NAMES": "NAMES", "METHOD_KINDS": "KINDS_OF"}


def __getattr__(name: str) -> Any:
    if name in _MOVED_TO_METRICS:
        return getattr(_metrics, name)
    if name in _MOVED_TO_REGISTRY:
        return getattr(_registry, _MOVED_TO_REGISTRY[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_FP_TITLES = {"FPn_free": "FPn (free)", "FPn_collision": "FPn (in collision rec.)",
              "FP_per_hour_collision": "FP per hour", "FP_per_hour_free": "FP per hour (free)",
              "FA_per_hour_free": "FA per hour (free)", "FA_per_hour_collision": "FA per hour (stream)"}
_COLUMN_TITLES = {"DFn": "DFn", "DD_mean_ms": "DD mean (ms)", "FPn_free": "FPn (free)",
                  "FPn_collision": "FPn (in collision rec.)", "FP_per_hour_collision": "FP per hour",
                  "FA_per_hour_free": "FA per hour (free)", "FA_per_hour_collision": "FA per hour (collision rec.)"}
_FAMILIES = ("model-based", "learned", "hybrid", "other")


def level_title(level: str, levels: Sequence[str] = ()) -> str:
    """A level key as a table's title: ``"Total"``, ``"Real robot"``, ``"Level 3"`` (the highest of several
    numbered levels marked so), or the key itself."""
    lv = str(level)
    if lv == TOTAL:
        return "Total"
    if lv == "real":
        return "Real robot"
    if lv.isdigit():
        numbered = [int(x) for x in levels if str(x).isdigit()]
        top = len(numbered) > 1 and int(lv) == max(numbered)
        return f"Level {lv}" + (" (highest)" if top else "")
    return lv


def _with_cf(cf: float) -> str:
    return "without a filter" if float(cf) == 0 else f"with a {num(cf)} ms causal filter"


def _cf_title(cf: float, mode: str) -> str:
    who = "the robot's evaluation (alarms)" if mode == "causal" else "the paper's evaluation (rising edges)"
    if cf == 0:
        return f"no continuous filter, {who}"
    kind = "causal" if mode == "causal" else "after-the-fact (acausal)"
    return f"{fmt(cf, 0 if float(cf).is_integer() else 1)} ms {kind} filter, {who}"


def _band_title(b: Mapping[str, Any]) -> str:
    lo = num(b["lo"])
    return f">= {lo} N m (n={b['events']})" if b["hi"] is None else f"{lo}-{num(b['hi'])} N m (n={b['events']})"


def _share(b: Mapping[str, Any]) -> str:
    if not b["events"]:
        return "-"
    return f"{100.0 * b['detected'] / b['events']:.1f} % ({b['detected']}/{b['events']})"


def _dfn(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return "-"
    return f"{num(r['DFn'])}/{num(r['events'])}"


def _miss(r: Mapping[str, Any] | None, key: str) -> str:
    """A delay quantile with misses counted as infinite: 'miss' where it falls on one."""
    if r is None:
        return "-"
    if r.get(key) is None:
        return "miss" if r.get("events") else "-"
    return fmt(r[key])


class _Report:
    """What every section of a report reads: the results and their index, methods, levels and intervals."""

    def __init__(self, results: Mapping[str, Any], main_cf: Sequence[float]) -> None:
        self.results = results
        self.rows = results["rows"]
        self.idx = index_rows(self.rows)
        self.methods = results["methods"]
        self.present = list(self.methods)
        self.kind = {m: self.methods[m].get("kind", "other") for m in self.present}
        self.levels = level_order(str(r["level"]) for r in self.rows)
        self.top = TOTAL if TOTAL in self.levels else (self.levels[-1] if self.levels else TOTAL)
        cfs = sorted({float(r["cf_ms"]) for r in self.rows})
        self.main = [float(c) for c in main_cf if float(c) in cfs] or cfs[:1]
        self.has_free = any(r["free_minutes"] for r in self.rows)
        self.ops = list(results.get("operating_points", []))
        self.stats = results.get("statistics")
        self.ivx = {(e["method"], e["level"], float(e["cf_ms"]), e["cf_mode"], e["field"]): (e["ci_low"], e["ci_high"])
                    for e in (self.stats or {}).get("intervals", [])}
        self.references = [m for m in self.present if self.kind[m] == "reference"]

    def title(self, level: str) -> str:
        return level_title(level, self.levels)

    def get(self, m: str, lv: str, cf: float, mode: str) -> Mapping[str, Any] | None:
        return self.idx.get((m, lv, float(cf), mode))

    def ci(self, r: Mapping[str, Any] | None, field: str, text: str) -> str:
        """``text [low, high]`` where the row, or the statistics, give ``field`` an interval."""
        if r is None:
            return text
        lo, hi = r.get(field + "_ci_low"), r.get(field + "_ci_high")
        if lo is None or hi is None:
            lo, hi = self.ivx.get((r["method"], str(r["level"]), float(r["cf_ms"]), r["cf_mode"], field),
                                  (None, None))
        if lo is None or hi is None:
            return text
        f = num if field == "DFn" else fmt
        return f"{text} [{f(lo)}, {f(hi)}]"

    def criterion(self) -> str:
        """The operating point's budget in words."""
        if not self.ops:
            return ""
        o = self.ops[0]
        fk = o["fp_key"]
        return {"FA_per_hour_free": f"at most {fmt(o['max_fp'] * 0.75, 0)} false alarms per 45 min of free motion",
                "FA_per_hour_collision": f"at most {fmt(o['max_fp'], 0)} false alarms per hour of motion",
                "FPn_free": f"at most {num(o['max_fp'])} free-motion false positives (rising edges)",
                "FP_per_hour_collision": f"at most {num(o['max_fp'])} false positives per hour of motion",
                }.get(fk, f"at most {num(o['max_fp'])} {fk}")


# --------------------------------------------------------------------------- the verdict
def _best_of_family(rep: _Report, kind: str) -> Mapping[str, Any] | None:
    """The operating point of the family's detector with the fewest DFn, then the lowest mean DD."""
    sel = [o for o in rep.ops if o["reached"] and rep.kind.get(o["method"]) == kind]
    if not sel:
        return None
    return min(sel, key=lambda o: (float(o["DFn"]), math.inf if o["DD_mean_ms"] is None else float(o["DD_mean_ms"])))


def _op_cells(rep: _Report, op: Mapping[str, Any]) -> list[str]:
    """An operating point's CF, DFn, DD mean, DD p95 with misses, within 20 ms and false alarms, with intervals."""
    if not op["reached"]:
        return ["not reached", "-", "-", "-", "-", "-"]
    fk = op["fp_key"]
    r_op = rep.get(op["method"], op["level"], op["cf_ms"], "causal")
    return [fmt(op["cf_ms"], 0), rep.ci(r_op, "DFn", _dfn(op)), rep.ci(r_op, "DD_mean_ms", fmt(op["DD_mean_ms"])),
            _miss(op, "DD_p95_all_ms") if "DD_p95_all_ms" in op else fmt(op.get("DD_p95_ms")),
            pct(op.get("within_20ms")), rep.ci(r_op, fk, fmt(op.get(fk), 1))]


def _verdict(rep: _Report, figure: str | None) -> list[str]:
    """Each family's best detector at its operating point (with intervals), the reference rows, the figure."""
    if not rep.ops:
        return []
    fk = rep.ops[0]["fp_key"]
    cf_max = rep.ops[0].get("cf_max_ms", 20.0)
    out = ["## Verdict", "",
           (f"Each detector at its operating point: the shortest causal filter (0-{fmt(cf_max, 0)} ms) with "
           f"{rep.criterion()} ({rep.title(rep.ops[0]['level']).lower()}). DFn and DD are counted there, the "
           "filter's delay included; a number followed by [low, high] carries its 95 % interval (see Intervals)."),
           ""]
    body, lines = [], []
    for kind in _FAMILIES:
        op = _best_of_family(rep, kind)
        if op is None:
            if any(rep.kind.get(m) == kind for m in rep.present):
                lines.append(f"- no {kind} detector reaches the budget with a filter up to {fmt(cf_max, 0)} ms.")
            continue
        body.append([kind, f"**{op['method']}**"] + _op_cells(rep, op))
    for op in rep.ops:
        if op["method"] in rep.references:
            body.append(["reference", op["method"]] + _op_cells(rep, op))
    out += table(["Family", "Best detector", "CF (ms)", "DFn", "DD mean (ms)", "DD p95, misses in (ms)",
                  "within 20 ms", _FP_TITLES.get(fk, fk)], body)
    out += lines + ([""] if lines else [])
    if figure:
        out += [(f"![Detected share against false alarms, each detector's threshold scaled around its tuned value]"
                f"({figure})"), "",
                ("The trade-off figure: each detector's detected share against its false alarms per hour as its "
                "threshold is scaled 0.5-3x at its operating filter; up and to the left is better at every "
                "false-alarm rate."), ""]
    return out + _operating_points(rep)


def _operating_points(rep: _Report) -> list[str]:
    fk = rep.ops[0]["fp_key"]
    cf_max = rep.ops[0].get("cf_max_ms", 20.0)
    out = ["## Operating points (causal filter)", "",
           (f"The shortest causal filter (0-{fmt(cf_max, 0)} ms) with {rep.criterion()}, and the detector's DFn and "
           "DD there (the filter's delay included). This is the fair head-to-head; an always-on detector raises "
           "one alarm per reset time and can never reach it."), ""]
    body = [[op["method"], rep.kind.get(op["method"], "other")] + _op_cells(rep, op) for op in rep.ops]
    return out + table(["Method", "Family", "CF (ms)", "DFn", "DD mean (ms)", "DD p95, misses in (ms)",
                        "within 20 ms", _FP_TITLES.get(fk, fk)], body)


_BUDGET_TITLE = "Detection at the false-alarm budget (a ceiling: threshold chosen on the test free motion)"


def _at_budget(rep: _Report) -> list[str]:
    """Each detector's detection at the false-alarm budget (``results["detection_at_budget"]``,
    `vsadyn.metrics.detection_at_budget`), all levels, at each of its filters: a ceiling, "n/a" without a score."""
    ab = rep.results.get("detection_at_budget")
    if not isinstance(ab, Mapping) or not isinstance(ab.get("methods"), Mapping):
        return []
    per = ab["methods"]
    budget = ab.get("max_fa_per_hour")
    words = f"within the budget (at most {fmt(budget * 0.75, 0)} per 45 min of free motion)" if defined(budget) \
        else "within the budget"
    seed = f" Seed {ab['seed']}." if ab.get("seed") is not None else ""
    out = [f"## {_BUDGET_TITLE}", "",
           (f"Each detector's score thresholded at the lowest of its own values on the test free motion (all levels "
            f"together) that keeps its false alarms {words}, at each causal filter: the events detected there "
            "(DFn, the mean DD with the filter's delay, the false alarms per hour of free motion), all levels. "
            "**A ceiling, not a result**: the threshold is chosen in hindsight, on the very free motion it is "
            "judged on, not in calibration like the operating points above. It ranks any score, probabilities "
            "included, where no detector reaches its operating point. The quantile is the share of free-motion "
            f"samples at or below the threshold; n/a: no threshold on a score (the reference rows).{seed}"), ""]
    body = []
    for m in rep.present:
        entries = per.get(m)
        if not entries:
            body.append([m, rep.kind.get(m, "other")] + ["n/a"] * 7)
            continue
        for e in entries:
            tot = e["levels"][TOTAL]
            share = pct(tot["detected_share"], 1) + (" (never fires)" if e.get("never") else "")
            thr = "inf" if e["threshold"] is None else f"{float(e['threshold']):.4g}"
            body.append([m, rep.kind.get(m, "other"), fmt(e["cf_ms"], 0), share, _dfn(tot), fmt(tot["DD_mean_ms"]),
                         fmt(tot["FA_per_hour_free"], 1), thr, f"{100.0 * float(e['quantile']):.4f} %"])
    return out + table(["Method", "Family", "CF (ms)", "Detected", "DFn", "DD mean (ms)", "FA per hour (free)",
                        "Threshold", "Free-motion quantile"], body)


# --------------------------------------------------------------------------- set-up and goals
def _setup(rep: _Report, notes: Sequence[str]) -> list[str]:
    cfg = rep.results.get("config", {})
    out: list[str] = []
    if cfg:
        out += ["## Set-up", ""]
        for k, v in cfg.items():
            if isinstance(v, (str, int, float, bool)) or v is None:
                out.append(f"- {k}: {v}")
            elif isinstance(v, (list, tuple)) and len(v) <= 12 and all(not isinstance(x, (dict, list)) for x in v):
                out.append(f"- {k}: {', '.join(map(str, v))}")
        r0 = next((r for r in rep.rows if str(r["level"]) == rep.top), None)
        if r0 is not None and rep.has_free:
            out.append(f"- {rep.top} test set: {num(r0['events'])} collision events, "
                       f"{fmt(r0.get('collision_minutes'), 1)} min of collision recordings, "
                       f"{fmt(r0['free_minutes'], 1)} min of collision-free motion")
        elif r0 is not None:
            out.append(f"- {rep.top} evaluation stream: {num(r0['events'])} collision events in "
                       f"{fmt(r0.get('collision_minutes'), 1)} min")
        ev = cfg.get("evaluation") if isinstance(cfg.get("evaluation"), Mapping) else {}
        out.append(f"- the robot's evaluation (causal rows): a filtered positive raises an alarm that holds "
                   f"{num(ev.get('reset_s', RESET_S))} s; an alarm detects an event when it starts inside the "
                   f"event's window, which opens {ev.get('window', 'at the true contact start')} and closes at the "
                   f"event's end; DD is measured from the label onset (DD <= 0: an early detection); alarms within "
                   f"{num(ev.get('release_ms', RELEASE_MS))} ms after an event are release alarms; every other "
                   "alarm is a false alarm (FA), given per hour of motion")
        out.append("- the causal filter delays each detection by (N - 1) samples and that delay is in DD; "
                   "the paper mode removes short positive runs after the fact (acausal), hides that delay, and "
                   "counts false positives as rising edges (FPn), as the paper does")
        out.append("")
    for n in notes:
        out += [n, ""]
    return out


def _identification(results: Mapping[str, Any]) -> list[str]:
    """The identified model: its validation (RMSE), its stiffness against the table, the operation data's share
    outside its domain, its residual against the true model's, and its identification card."""
    ident = results.get("identification")
    if not isinstance(ident, Mapping) or "card" not in ident:
        return []
    from identification.card import card_markdown

    out = ["## Identification", "",
           "The model every model-based detector and hybrid reads, identified on the calibration session's "
           "collision-free motion (`identification.identify`). A term the data cannot determine, or one that "
           "leaves its admissible band, falls back to its prior (the card's status and reason).", ""]
    tj = ident.get("tau_J") or {}
    if tj.get("rmse") is not None:
        body = [[f"joint {j + 1}", fmt(tj["rmse"][j], 4), fmt(tj["rmse_over_noise"][j], 2),
                 fmt((tj.get("rmse_centred_over_noise") or [None] * 9)[j], 2), fmt(tj["r2"][j], 4)]
                for j in range(len(tj["rmse"]))]
        out += ["Held-out joint-torque prediction (the calibration session's `excitation_val`):", ""]
        out += table(["Joint", "RMSE (N m)", "RMSE / noise floor", "centred / noise floor", "R^2"], body)
    check = ident.get("check") or {}
    if check.get("stiffness"):
        body = [[str(r["level"]), str(r["joint"]), fmt(r["identified"], 1), fmt(r["design"], 1),
                 fmt(r["true"], 1) if r["true"] is not None else "-",
                 pct(r["identified"] / r["true"] - 1, 1) if r["true"] else "-", r["status"] or "-",
                 r["reason"] or ""] for r in check["stiffness"]]
        out += ["Stiffness per level and joint (N m/rad), identified against the design table and the truth:", ""]
        out += table(["Level", "Joint", "Identified", "Table", "True", "Error", "Status", "Why"], body)
    dom = check.get("domain")
    if dom:
        qs = list((dom.get("quantities") or {}).keys())
        body = [[k, num(v["n_samples"]), pct(v["share"], 2)] + [pct(v["quantities"][q], 2) for q in qs]
                for k, v in (dom.get("levels") or {}).items()]
        body.append(["all", num(dom["n_samples"]), pct(dom["share"], 2)] + [pct(dom["quantities"][q], 2) for q in qs])
        out += ["Operation samples outside the model's validity domain (the range of its calibration data, "
                "`vsadyn.ValidityDomain`), per level; a level the calibration never held is outside whole:", ""]
        out += table(["Level", "Samples", "Outside"] + [f"by {q}" for q in qs], body)
    res = check.get("residuals")
    if res:
        goal = check.get("residual_goal")
        nj = len(res[0]["identified"])
        head = ["Level", "Payload", "Samples"]
        for j in range(nj):
            head += [f"J{j + 1} identified", f"J{j + 1} identified, true payload", f"J{j + 1} true",
                     f"J{j + 1} ratio"]
        body = []
        for r in res:
            row = [str(r["level"]), r["payload"], num(r["n_samples"])]
            for j in range(nj):
                ratio = (r.get("ratio") or [None] * nj)[j]
                mark = "" if ratio is None or goal is None or ratio <= goal else " (over)"
                row += [fmt(r["identified"][j], 3), fmt((r.get("identified_true_payload") or [None] * nj)[j], 3),
                        fmt((r.get("true") or [None] * nj)[j], 3), (fmt(ratio, 2) + mark) if ratio else "-"]
            body.append(row)
        out += [f"The link-side momentum observer's residual std (N m) on the operation free motion: the "
                f"identified model with the declared payload (what MOB-const reads), the same model with the true "
                f"payload, and the world's true model with the true payload (MOB-true's); the ratio is identified / "
                f"true, goal at most {fmt(goal, 1)} in every cell. Bins by the true payload mass (kg):", ""]
        out += table(head, body)
    out += ["Identification card (every term: value, 95 % interval, the share of its column's variance the other "
            "columns leave, its band, whether it was kept, and the range of data it was fitted on):", ""]
    out += [card_markdown(ident["card"]).rstrip(), ""]
    return out


def _goals(rep: _Report) -> list[str]:
    if not rep.ops or not rep.has_free:
        return []
    fk = rep.ops[0]["fp_key"]
    out = ["## Goals", "",
           (f"Goals for the best detector: DFn {GOALS['DFn']}, at most {GOALS['FPn_free']} false alarms per 45 min of "
           f"free motion, mean DD at most {GOALS['DD_mean_ms']:g} ms including the filter's delay (checked at each "
           f"detector's operating point). Published MAD-CNN (paper, no filter): {PAPER_MAD_CNN['DFn']}/"
           f"{PAPER_MAD_CNN['events']}, DD {PAPER_MAD_CNN['DD_mean_ms']:.2f} ms, {PAPER_MAD_CNN['FPn']} FP."), ""]
    body, scored = [], []
    for op in rep.ops:
        if op["method"] in rep.references:
            continue
        if not op["reached"]:
            body.append([op["method"], "not reached", "-", "-", "no", "-", "-", "no"])
            continue
        g1 = op["DFn"] == GOALS["DFn"]
        g3 = op["DD_mean_ms"] is not None and op["DD_mean_ms"] <= GOALS["DD_mean_ms"]
        body.append([op["method"], fmt(op["cf_ms"], 0), _dfn(op), fmt(op["DD_mean_ms"]), "yes",
                     "yes" if g1 else "no", "yes" if g3 else "no", "yes" if g1 and g3 else "no"])
        dd = op["DD_mean_ms"] if op["DD_mean_ms"] is not None else math.inf
        scored.append((-(1 + g1 + g3), op["DFn"], dd, rep.present.index(op["method"]), op["method"]))
    out += table(["Method", "CF (ms)", "DFn", "DD mean (ms)", "FA goal", "DFn goal", "DD goal", "all goals"], body)
    if scored:
        best = min(scored)
        bop = next(op for op in rep.ops if op["method"] == best[-1])
        line = (f"Best detector at its operating point: **{best[-1]}** ({_dfn(bop)} failures, mean DD "
                f"{fmt(bop['DD_mean_ms'])} ms {_with_cf(bop['cf_ms'])}, {fmt(bop.get(fk))} {_FP_TITLES.get(fk, fk)}); "
                f"{'meets' if -best[0] == 3 else 'does not meet'} all goals.")
        mad = next((op for op in rep.ops if op["method"] == "MAD-CNN"), None)
        if mad is not None and best[-1] != "MAD-CNN":
            line += (" MAD-CNN: " + ("no filter up to 20 ms reaches the FA budget." if not mad["reached"] else
                     f"{_dfn(mad)} failures, mean DD {fmt(mad['DD_mean_ms'])} ms {_with_cf(mad['cf_ms'])}."))
        out += [line, ""]
    return out


# --------------------------------------------------------------------------- the details
def _switch_guard(rep: _Report, cf_fixed: float = 20.0) -> list[str]:
    """Each guarded method beside its base (`studies.compare --switch-guard`), at each one's operating point and
    at a fixed ``cf_fixed`` ms causal filter: missed events, those missed among the events a guard window
    touches, mean DD and false alarms per hour of free motion."""
    guarded = {m: v["guard"] for m, v in rep.methods.items() if isinstance(v.get("guard"), Mapping)}
    if not guarded:
        return []
    ops = {o["method"]: o for o in rep.ops}
    fk = rep.ops[0]["fp_key"] if rep.ops else "FA_per_hour_free"

    def cells(m: str, cf: float | None, g: Mapping[str, Any], plain: bool) -> list[str]:
        r = None if cf is None else rep.get(m, rep.top, cf, "causal")
        if r is None:
            return ["not reached", "-", "-", "-", "-"]
        cfs = [float(c) for c in g["cf_ms"]]
        missed = g["missed_in_window_plain" if plain else "missed_in_window"]
        inside = f"{missed[cfs.index(float(cf))]}/{g['events_in_window']}" if float(cf) in cfs else "-"
        return [fmt(cf, 0), _dfn(r), inside, fmt(r.get("DD_mean_ms")), fmt(r.get(fk), 1)]

    def op_cf(m: str) -> float | None:
        o = ops.get(m)
        return float(o["cf_ms"]) if o is not None and o["reached"] else None

    body_op, body_fixed = [], []
    for m, g in guarded.items():
        base = g["base"]
        what = ("blanked" if g.get("blank", g.get("factor") is None) else f"threshold x{g['factor']:g}") + f" {1000.0 * g['window_s']:g} ms"
        share = "-" if g.get("free_share") is None else pct(g["free_share"], 1)
        if base in rep.methods:
            body_op.append([base, "none", "-"] + cells(base, op_cf(base), g, True))
            body_fixed.append([base, "none", "-"] + cells(base, cf_fixed, g, True))
        body_op.append([m, what, share] + cells(m, op_cf(m), g, False))
        body_fixed.append([m, what, share] + cells(m, cf_fixed, g, False))
    head = ["Method", "Guard", "free motion guarded", "CF (ms)", "DFn", "missed in guard windows", "DD mean (ms)",
            _FP_TITLES.get(fk, fk)]
    out = ["## The switch guard", "",
           ("Each guarded detector (`vsadyn.SwitchGuard`, the same fit as its base) beside its base "
           f"({rep.title(rep.top).lower()}, causal): collisions inside a guard window still count as events. "
           "'missed in guard windows' counts the misses among the events whose window a guard window touches; "
           "'free motion guarded' is the share of the free motion inside guard windows. A plain row counts its "
           "misses in the windows of the guarded row after it."), "",
           "At each detector's operating point:", ""]
    out += table(head, body_op)
    out += [f"At a fixed {fmt(cf_fixed, 0)} ms causal filter:", ""]
    return out + table(head, body_fixed)


def _per_level(rep: _Report, cf: float, mode: str) -> list[str]:
    """One filter's table per level: DFn, DD and the false alarms (causal) or the paper's FPn."""
    body = []
    for lv in rep.levels:
        def get(m: str, lv: str = lv) -> Mapping[str, Any] | None:
            return rep.get(m, lv, cf, mode)

        def col(field: str, f: Any = fmt, with_ci: bool = True) -> list[str]:
            cells = []
            for m in rep.present:
                r = get(m)
                text = f(r.get(field)) if r is not None else "-"
                cells.append(rep.ci(r, field, text) if with_ci else text)
            return cells

        body.append([rep.title(lv), "DFn"] + [rep.ci(get(m), "DFn", _dfn(get(m))) for m in rep.present])
        body.append(["", "DD mean (ms)"] + col("DD_mean_ms"))
        if mode == "causal":
            body.append(["", "DD p95, misses in (ms)"] + [_miss(get(m), "DD_p95_all_ms") for m in rep.present])
            if rep.has_free:
                body.append(["", "FA per hour (free)"] + col("FA_per_hour_free"))
            body.append(["", "FA per hour (collision rec.)"] + col("FA_per_hour_collision"))
            body.append(["", "release alarms"] + col("release_alarms", num, False))
        else:
            if rep.has_free:
                body.append(["", "FPn (free)"] + col("FPn_free", num, False))
            body.append(["", "FPn (in collision rec.)"] + col("FPn_collision", num, False))
            if not rep.has_free:
                body.append(["", "FP per hour"] + col("FP_per_hour_collision", fmt, False))
    return [f"## Per level, {_cf_title(cf, mode)}", ""] + table(["Level", "Metric"] + rep.present, body)


def _comparison(rep: _Report) -> list[str]:
    """The paper's comparison figure as a table: without and with the main filter, causal and paper."""
    fcf = [c for c in rep.main if c > 0]
    if not fcf:
        return []
    c, top = fcf[-1], rep.top
    fa_col = "FA_per_hour_free" if rep.has_free else "FA_per_hour_collision"
    fp_col = "FPn_free" if rep.has_free else "FPn_collision"
    hdr = ["Method", "DFn w/o CF", "DFn causal", "DFn paper", "DD w/o CF", "DD causal", "DD paper",
           "FA/h w/o CF", "FA/h causal", f"{'FPn' if rep.has_free else 'FPn (stream)'} paper"]
    body = []
    for m in rep.present:
        a_, b_, p_ = rep.get(m, top, 0.0, "causal"), rep.get(m, top, c, "causal"), rep.get(m, top, c, "paper")
        body.append([m, _dfn(a_), _dfn(b_), _dfn(p_), fmt(a_ and a_["DD_mean_ms"]), fmt(b_ and b_["DD_mean_ms"]),
                     fmt(p_ and p_["DD_mean_ms"]), fmt(a_ and a_.get(fa_col)), fmt(b_ and b_.get(fa_col)),
                     num(p_ and p_[fp_col])])
    return [f"## Comparison ({rep.title(top).lower()}), without and with a {fmt(c, 0)} ms filter", ""] \
        + table(hdr, body)


def _causal_vs_paper(rep: _Report) -> list[str]:
    pairs = sorted({k[2] for k in rep.idx if k[3] == "paper" and k[2] > 0 and k[2] in rep.main
                    and (k[0], k[1], k[2], "causal") in rep.idx})
    if not pairs:
        return []
    out = [f"## The robot's evaluation versus the paper's ({rep.title(rep.top).lower()})", "",
           ("The same filter length, evaluated as a robot reacts (causal filter, alarms, windows) and as the paper "
           "counts (after-the-fact filter, detection at the run's start, rising edges). The difference in DD is the "
           "filter's delay the paper's protocol does not count; the false alarms and the paper's FPn count "
           "different things (an alarm holds for the reset time; an alarm in an event's window or release is not "
           "false)."), ""]
    body = []
    for m in rep.present:
        for c in pairs:
            a_, p_ = rep.get(m, rep.top, c, "causal"), rep.get(m, rep.top, c, "paper")
            if a_ is None or p_ is None:
                continue
            diff = (None if a_["DD_mean_ms"] is None or p_["DD_mean_ms"] is None
                    else a_["DD_mean_ms"] - p_["DD_mean_ms"])
            body.append([m, fmt(c, 0), _dfn(a_), _dfn(p_), fmt(a_["DD_mean_ms"]), fmt(p_["DD_mean_ms"]),
                         fmt(diff), num(a_.get("FA_collision")), num(p_["FPn_collision"])])
    return out + table(["Method", "CF (ms)", "DFn robot", "DFn paper", "DD robot", "DD paper",
                        "DD difference (ms)", "FA in coll. rec.", "FPn in coll. rec. (paper)"], body)


def _dd_distributions(rep: _Report) -> list[str]:
    out: list[str] = []
    for cf in rep.main:
        out += [f"## Detection delay distribution ({rep.title(rep.top).lower()}, {_cf_title(cf, 'causal')})", "",
                ("Detected within x ms: the share of all events whose first alarm came at most x ms after the label "
                "onset (early detections included). The quantiles with misses count a missed event as infinitely "
                "late ('miss' where the quantile falls on one); mean, p95 and max are over the detected events."), ""]
        body = []
        for m in rep.present:
            r = rep.get(m, rep.top, cf, "causal")
            if r is None:
                continue
            body.append([m, _dfn(r), num(r.get("early"))] + [pct(r.get(f"within_{ms:g}ms")) for ms in WITHIN_MS]
                        + [_miss(r, "DD_p50_all_ms"), _miss(r, "DD_p95_all_ms"), fmt(r["DD_mean_ms"]),
                           fmt(r["DD_p95_ms"]), fmt(r["DD_max_ms"])])
        out += table(["Method", "DFn", "early"] + [f"within {ms:g} ms" for ms in WITHIN_MS]
                     + ["p50, misses in", "p95, misses in", "mean (ms)", "p95 (ms)", "max (ms)"], body)
    return out


def _strength(rep: _Report) -> list[str]:
    bs = rep.results.get("by_strength")
    if not bs:
        return []
    meths = [m for m in rep.present if m in bs["methods"]]
    if not meths:
        return []
    bands = bs["methods"][meths[0]]
    out = [(f"## Detected share by collision strength ({rep.title(bs['level']).lower()}, "
           f"{_cf_title(bs['cf_ms'], bs['cf_mode'])})"), "",
           (f"Events grouped by their {bs['signal']}; each cell is the share of the band's events detected "
           "(detected/events)."), ""]
    return out + table(["Method"] + [_band_title(b) for b in bands],
                       [[m] + [_share(b) for b in bs["methods"][m]] for m in meths])


def _oracle(rep: _Report) -> list[str]:
    if "Oracle" not in rep.present:
        return []
    out = [f"## Delay over the oracle's ({rep.title(rep.top).lower()}, causal)", "",
           ("Ratio of mean DDs: each detector's mean DD over the oracle's (true external torque above the joint "
           "torque noise floor)."), ""]
    body = []
    for m in rep.present:
        if m in rep.references:
            continue
        vals = []
        for cf in rep.main:
            r, o = rep.get(m, rep.top, cf, "causal"), rep.get("Oracle", rep.top, cf, "causal")
            ok = r and o and r["DD_mean_ms"] is not None and o["DD_mean_ms"]
            vals.append(fmt(r["DD_mean_ms"] / o["DD_mean_ms"], 2) if ok else "-")
        body.append([m] + vals)
    o0 = [fmt((rep.get("Oracle", rep.top, cf, "causal") or {}).get("DD_mean_ms")) for cf in rep.main]
    return out + table(["Method"] + [f"DD / oracle DD, {_cf_title(cf, 'causal')}" for cf in rep.main],
                       body + [["(Oracle mean DD, ms)"] + o0])


def _by(w: Mapping[str, Any]) -> str:
    if w["runner_up"] is None:
        return "-"
    return (f"{num(w['margin'])} less than {w['runner_up']} ({num(w['runner_up_value'])})"
            + ("" if w["ratio"] is None else f", {w['ratio']:.2f}x"))


def _winners(rep: _Report) -> list[str]:
    settings = [(cf, "causal") for cf in rep.main] + [(cf, "paper") for cf in rep.main if cf > 0
                                                      and any(k[2] == cf and k[3] == "paper" for k in rep.idx)]
    body = []
    for cf, mode in settings:
        for w in winners(rep.rows, rep.top, cf, mode, exclude=rep.references):
            body.append([_cf_title(cf, mode), _COLUMN_TITLES[w["column"]], ", ".join(w["winners"]), num(w["value"]),
                         _by(w)])
    if rep.ops:
        reached = [op for op in rep.ops if op["reached"] and op["method"] not in rep.references]
        for w in rank(reached, ("DFn", "DD_mean_ms")):
            body.append(["operating point", _COLUMN_TITLES[w["column"]], ", ".join(w["winners"]), num(w["value"]),
                         _by(w)])
    out = ["## Winner per column", ""] + table(["Setting", "Column", "Winner", "Value", "By"], body)
    if body:
        out += [(f"The reference rows ({', '.join(rep.references) or 'none'}) are excluded: they bound the "
                "detectors. Lower is better in every column."), ""]
    return out


def _timing(rep: _Report, hidden: Mapping[str, Mapping[str, Any]]) -> list[str]:
    meth = rep.methods

    def own(m: str) -> str:
        n = meth[m].get("train_events")
        return "-" if n is None else f"{meth[m]['train_detected']}/{n}"

    out = ["## Training time and streaming step time", ""]
    out += table(["Method", "Kind", "train (s)", "fit", "step (us)", "own training collisions detected"],
                 [[m, rep.kind[m], fmt(meth[m].get("train_s"), 1),
                   "read from the fit cache" if meth[m].get("from_cache") else "fitted in this run",
                   fmt(meth[m].get("step_us"), 1), own(m)] for m in rep.present])
    if hidden:
        out += ["## Not reported: learned nothing at this scale", "",
                ("These learned detectors detect fewer than half of the collisions they were trained on, so their "
                "numbers here say nothing about them (their rows stay in results.json, marked `learned: false`). "
                "Run without --quick for results."), ""]
        out += table(["Method", "own training collisions detected"],
                     [[m, f"{v.get('train_detected')}/{v.get('train_events')}"] for m, v in hidden.items()])
    return out


# --------------------------------------------------------------------------- intervals
def _diff_cell(r: Mapping[str, Any], who: str) -> str:
    """One paired difference of the significance table: ``+3 DFn [1, 5] vs X: **significant**``."""
    other = r.get(who)
    if other is None:
        return "-"
    field = r[f"{who}_field"]
    unit, f = ("DFn", num) if field == "DFn" else ("ms DD", fmt)
    if r[f"{who}_diff"] is None or r[f"{who}_low"] is None:
        return f"vs {other}: {unit} not compared"
    d = float(r[f"{who}_diff"])
    verdict = "**significant**" if r[f"{who}_significant"] else "not significant"
    return (f"{'+' if d >= 0 else ''}{f(d)} {unit} [{f(r[f'{who}_low'])}, {f(r[f'{who}_high'])}] vs {other}: "
            f"{verdict}")


def _statistics_markdown(results: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The sections on the intervals, the ranking's significance and the learned detectors' seed spread."""
    st = results.get("statistics")
    levels = level_order(str(r["level"]) for r in rows)
    n_seeds = max([int(r.get("n_seeds") or 1) for r in rows] or [1])
    with_ci = any(k.endswith("_ci_low") for r in rows for k in r)
    out = ["## Intervals", ""]
    cover = "95 %" if st is None else f"{100.0 * st['level']:g} %"
    if st is not None and st["over"] == "seeds":
        out.append(f"A number followed by [low, high] is the mean over {st['n_seeds']} seeds "
                   f"({', '.join(map(str, st['seeds']))}) and the {cover} percentile-bootstrap interval of that mean over the seeds ({st['n_boot']} "
                   "resamples). With a handful of seeds the interval is close to the range of the seed means and "
                   "optimistic; read it as how far the seeds agree.")
    elif n_seeds > 1 and with_ci:
        out.append(f"A number followed by [low, high] is the mean over {n_seeds} seeds and the {cover} "
                   "percentile-bootstrap interval of that mean over the seeds. Each seed's rows were not kept, so "
                   "there is no significance table and no seed spread.")
    elif st is not None:
        n_ev = max([e["n"] for e in st["intervals"] if e["field"] == "DFn"] or [0])
        out.append(f"One seed: DFn, the detected share and the mean DD carry the {cover} percentile-bootstrap "
                   f"interval over the seed's events (up to {n_ev} at a level, {st['n_boot']} resamples); the false "
                   "alarms have none (they belong to the motion, not to the events). Intervals across seeds need "
                   "several seeds (--seeds).")
    else:
        out.append("One seed, without its per-event outcomes: no intervals. Intervals need several seeds (--seeds), "
                   "or the evaluation grids of one seed (over its events).")
    out.append("")
    if st is None:
        return out

    sig = st["significance"]
    out += ["## Significance", ""]
    if not sig:
        out += ["No detector (the reference rows aside) reaches its operating point: nothing to rank.", ""]
    else:
        unit = "seeds" if st["over"] == "seeds" else "events"
        out.append("Each detector at its operating filter (the operating points above), ranked at each level by DFn, "
                   "ties broken by the mean DD. Each is compared with the detector ranked just above it and with "
                   f"the best: the paired difference (this detector minus the other) over the same {unit}, and its "
                   f"{cover} interval; **significant** where the interval excludes 0. Where the two DFn are equal, the "
                   "mean DD decides" + (" (over the events both detect)." if unit == "events" else "."))
        out.append("")
        body = []
        for r in sig:
            dfn = f"{num(r['DFn'])} [{num(r['DFn_ci_low'])}, {num(r['DFn_ci_high'])}]"
            dd = "-" if r["DD_mean_ms"] is None else \
                f"{fmt(r['DD_mean_ms'])} [{fmt(r['DD_mean_ms_ci_low'])}, {fmt(r['DD_mean_ms_ci_high'])}]"
            body.append([level_title(r["level"], levels), str(r["rank"]), r["method"], fmt(r["cf_ms"], 0), dfn, dd,
                         _diff_cell(r, "previous"), _diff_cell(r, "best")])
        out.extend(table(["Level", "Rank", "Method", "CF (ms)", "DFn", "DD mean (ms)", "vs the one above",
                           "vs the best"], body))

    if st["over"] == "seeds":
        out += ["## Seed spread of the learned detectors", ""]
        spread = st["seed_spread"]
        if not spread:
            out += ["No learned or hybrid detector in this comparison.", ""]
            return out
        fk = spread[0]["fa_key"]
        out.append(f"Each learned and hybrid detector seed by seed ({level_title(spread[0]['level'], levels).lower()}, "
                   "causal, at its operating filter; without a filter where it has none): DFn, mean DD and "
                   f"{_FP_TITLES.get(fk, fk)} per seed (seeds {', '.join(map(str, spread[0]['seeds']))}), their "
                   "range and sample standard deviation.")
        out.append("")

        def vals(v: Sequence[Any], f: Any) -> str:
            return ", ".join(f(x) for x in v)

        body = []
        for r in spread:
            cf = fmt(r["cf_ms"], 0) + ("" if r["at_operating_point"] else " (budget not reached)")
            body.append([r["method"], r["kind"], cf,
                         vals(r["DFn"], num), f"{num(r['DFn_min'])}-{num(r['DFn_max'])}", fmt(r["DFn_std"]),
                         vals(r["DD_mean_ms"], fmt), vals(r["FA"], fmt),
                         f"{fmt(r['FA_min'])}-{fmt(r['FA_max'])}", fmt(r["FA_std"])])
        out.extend(table(["Method", "Kind", "CF (ms)", "DFn per seed", "DFn min-max", "DFn sd",
                           "DD mean per seed (ms)", "FA/h per seed", "FA/h min-max", "FA/h sd"], body))
    return out


def _without_methods(results: Mapping[str, Any], drop: set[str]) -> dict[str, Any]:
    """A copy of a results object without the methods in ``drop`` (rows, operating points, strength bands)."""
    out = dict(results)
    out["methods"] = {m: v for m, v in results["methods"].items() if m not in drop}
    out["rows"] = [r for r in results["rows"] if r["method"] not in drop]
    out["operating_points"] = [o for o in results.get("operating_points", []) if o["method"] not in drop]
    if isinstance(results.get("rows_per_seed"), list):
        out["rows_per_seed"] = [dict(e, rows=[r for r in e["rows"] if r["method"] not in drop])
                                for e in results["rows_per_seed"]]
    if isinstance(results.get("statistics"), Mapping):
        out["statistics"] = dict(results["statistics"], **{
            k: [e for e in results["statistics"][k] if e["method"] not in drop]
            for k in ("intervals", "significance", "seed_spread")})
    if isinstance(results.get("by_strength"), Mapping) and "methods" in results["by_strength"]:
        bs = dict(results["by_strength"])
        bs["methods"] = {m: v for m, v in bs["methods"].items() if m not in drop}
        out["by_strength"] = bs
    return out



# --------------------------------------------------------------------------- the report
def render_markdown(
    results: Mapping[str, Any],
    title: str = "Collision detection comparison",
    main_cf: Sequence[float] = (0.0, 15.0),
    notes: Sequence[str] = (),
    figure: str | None = None,
) -> str:
    """The human-readable report of a results object, opening with the verdict.

    Sections: the verdict (each family's best detector at its operating point,
    the reference rows, ``figure`` if given, every detector's operating point);
    where the results hold ``detection_at_budget``, each detector's detection at
    the false-alarm budget (a ceiling: the threshold chosen on the test free
    motion; "n/a" for a method without a score);
    the set-up; the intervals, the ranking's significance and the learned
    detectors' seed spread (`vsadyn.metrics.results_statistics`); the goals;
    the switch guard's rows beside their bases where the methods carry a
    ``guard`` entry (`studies.compare --switch-guard`); then the details: for each filter in ``main_cf`` the robot's evaluation per
    level, the paper's tables (after-the-fact filter, rising edges) for filters
    > 0, the comparison laid out like the paper's comparison figure, the causal
    versus paper difference, DD distributions, detection by collision strength,
    delay over the oracle's, the winner of each column, train and streaming
    step time.

    Parameters
    ----------
    results : mapping
        A valid results object (`vsadyn.metrics.build_results`); any method names and level keys.
    title : str
        The report's title.
    main_cf : sequence of float
        The filters [ms] of the per-level tables.
    notes : sequence of str
        Paragraphs after the set-up.
    figure : str, optional
        A figure's path relative to the report (the trade-off curves), shown with the verdict.

    Returns
    -------
    str

    DFn, the mean DD and the false alarms per hour are written ``mean [low,
    high]`` where the rows (several seeds) or the statistics (one seed's
    events) give an interval. A learned detector marked ``learned: false``
    (learned nothing, ``--quick``) is left out of every table.
    """
    validate_results(results)
    hidden = {m: v for m, v in results["methods"].items() if v.get("learned") is False}
    if hidden:
        results = _without_methods(results, set(hidden))
    rep = _Report(results, main_cf)
    out: list[str] = [f"# {title}", ""]
    out += _verdict(rep, figure)
    out += _at_budget(rep)
    out += _setup(rep, notes)
    out += _identification(results)
    out += _statistics_markdown(results, rep.rows)
    out += _goals(rep)
    out += _switch_guard(rep)
    out += ["## Details", "",
            ("Per level and filter, the paper's evaluation beside the robot's, the delays' distribution, the "
            "collision strength, the oracle, the winner of each column and the time each detector takes."), ""]
    for cf in rep.main:
        out += _per_level(rep, cf, "causal")
    for cf in rep.main:
        if cf > 0 and any(k[2] == float(cf) and k[3] == "paper" for k in rep.idx):
            out += _per_level(rep, cf, "paper")
    for section in (_comparison, _causal_vs_paper, _dd_distributions, _strength, _oracle, _winners):
        out += section(rep)
    out += _timing(rep, hidden)
    return "\n".join(out).rstrip() + "\n"


def write_markdown(path: str | Path, results: Mapping[str, Any], **kwargs: Any) -> Path:
    """Render `render_markdown` and write it atomically."""
    return atomic_write_text(path, render_markdown(results, **kwargs))
