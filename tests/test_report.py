"""The evaluation grid and results.json of `vsadyn.metrics` (any method name, any level), results.md, the figures."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from studies import figures
from studies.methods import NAMES as METHOD_NAMES
from studies.report import render_markdown, write_markdown
from vsadyn.errors import ConfigError, DataFileError
from vsadyn.metrics import (
    ROW_FIELDS,
    build_results,
    evaluate,
    event_peaks_by_level,
    load_results,
    mean_over_seeds,
    operating_points,
    trace,
    validate_results,
    winners,
    write_results,
)
from vsadyn.metrics.grid import evaluate_grid, method_rows
from vsadyn.recording import Recording

FS = 1000.0
PNG = b"\x89PNG\r\n\x1a\n"


def _collision(seed: int, n: int = 20000, n_events: int = 6, delay: int = 8, fp_rate: float = 0.002):
    """A label with ``n_events`` events and a decision that detects each after ``delay`` samples.

    False-positive blips fall in the quiet stretches only (from 0.4 s after an event's end to 1.1 s before
    the next onset), so that no blip's alarm is still held when an event begins.
    """
    rng = np.random.default_rng(seed)
    label = np.zeros(n, bool)
    onsets = np.linspace(1200, n - 600, n_events).astype(int)
    for o in onsets:
        label[o:o + 150] = True
    dec = np.zeros(n, bool)
    for o in onsets:
        dec[o + delay:o + 120] = True
    quiet = np.ones(n, bool)
    for o in onsets:
        quiet[max(0, o - 1100):o + 150 + 400] = False
    blips = rng.choice(np.flatnonzero(quiet), int(fp_rate * n))
    for b in blips:
        dec[b:b + rng.integers(1, 25)] = True
    return label, dec


def _free(seed: int, n: int = 6000, fp_rate: float = 0.002):
    rng = np.random.default_rng(seed)
    dec = np.zeros(n, bool)
    for b in rng.integers(0, n, int(fp_rate * n)):
        dec[b:b + rng.integers(1, 25)] = True
    return None, dec, True


def _decisions(seed: int, delay: int, fp_rate: float):
    out = {}
    for i, lv in enumerate(("4", "3", "2")):
        lab, dec = _collision(seed + i, delay=delay + i, fp_rate=fp_rate)
        out[lv] = [(lab, dec, False), _free(seed + 10 + i, fp_rate=fp_rate)]
    return out


CFS = [0.0, 5.0, 10.0, 15.0, 20.0]


@pytest.fixture(scope="module")
def results():
    rows = []
    rows += method_rows("MAD-CNN", _decisions(0, 5, 0.003), FS, CFS)
    rows += method_rows("MOB-dyn", _decisions(1, 3, 0.0005), FS, CFS)
    rows += method_rows("MNN", _decisions(2, 12, 0.01), FS, CFS)
    methods = {"MAD-CNN": {"kind": "learned", "train_s": 12.5, "step_us": 80.0},
               "MOB-dyn": {"kind": "model-based", "train_s": 1.0, "step_us": 5.0},
               "MNN": {"kind": "learned", "train_s": 3.0, "step_us": 20.0}}
    strength = {"signal": "peak |tau_ext| [N m]", "level": "total", "cf_ms": 0.0, "cf_mode": "causal",
                "methods": {m: [{"lo": 0.0, "hi": 1.0, "events": 10, "detected": d},
                                {"lo": 1.0, "hi": None, "events": 8, "detected": 8}]
                            for m, d in (("MAD-CNN", 6), ("MOB-dyn", 10), ("MNN", 2))}}
    return build_results({"protocol": "test", "seed": 0, "fs": FS}, methods, rows, by_strength=strength)


# ----------------------------------------------------------------------------- grid
def test_grid_rows_have_the_schema_fields_and_total_pools_the_levels():
    dec = _decisions(0, 5, 0.003)
    rows = method_rows("MAD-CNN", dec, FS, [0.0, 15.0])
    assert len(rows) == 4 * 2 * 2  # levels 4, 3, 2, total x 2 filters x 2 modes
    for r in rows:
        assert set(ROW_FIELDS) <= set(r)
    idx = {(r["level"], r["cf_ms"], r["cf_mode"]): r for r in rows}
    for c in (0.0, 15.0):
        tot = idx[("total", c, "causal")]
        for f in ("events", "DFn", "FPn_free", "FPn_collision"):
            assert tot[f] == sum(idx[(lv, c, "causal")][f] for lv in "432")
        assert tot["free_minutes"] == pytest.approx(3 * 6000 / FS / 60)
    # each level's row is the plain evaluation of its recordings
    lab, d, _ = dec["3"][0]
    ev = evaluate(lab, d, FS, 15.0, "paper")
    r = idx[("3", 15.0, "paper")]
    assert r["events"] == ev.events and r["DD_mean_ms"] == pytest.approx(ev.DD_mean_ms)
    assert r["FPn_collision"] == ev.fp_collision


def test_grid_without_total_for_a_single_level_and_bad_levels():
    lab, dec = _collision(0)
    grid = evaluate_grid({"real": [(lab, dec, False)]}, FS, [0.0], ["causal"])
    assert list(grid) == [("real", 0.0, "causal")]
    # any level key and any method name: a user's own
    grid = evaluate_grid({"1": [(lab, dec, False)], "payload-2kg": [(lab, dec, False)]}, FS, [0.0], ["causal"])
    assert [k[0] for k in grid] == ["1", "payload-2kg", "total"]
    rows = method_rows("MAD-CNN-v2", {"5": [(lab, dec, False)]}, FS, [0.0], ["causal"])
    assert [(r["method"], r["level"]) for r in rows] == [("MAD-CNN-v2", "5")]
    for bad, msg in (({"total": [(lab, dec, False)]}, "reserved"), ({"": [(lab, dec, False)]}, "non-empty"),
                     ({4: [(lab, dec, False)], "4": [(lab, dec, False)]}, "name the same level")):
        with pytest.raises(ConfigError, match=msg):
            evaluate_grid(bad, FS)
    with pytest.raises(ConfigError, match="cf_mode"):
        evaluate_grid({"4": [(lab, dec, False)]}, FS, modes=["late"])
    with pytest.raises(ConfigError, match="method: expected a non-empty name"):
        method_rows("", {"4": [(lab, dec, False)]}, FS)


def test_trace_reads_free_from_the_split():
    n = 10
    kw = dict(t=np.arange(n) / FS, q=np.zeros((n, 2)), dq=np.zeros((n, 2)), label=np.zeros(n, np.int8))
    free = Recording(meta={"split": "test_free"}, **kw)
    hit = dict(kw, label=np.r_[np.zeros(4, np.int8), np.ones(3, np.int8), np.zeros(3, np.int8)])
    coll = Recording(meta={"split": "test_collision"}, **hit)
    assert trace(free, np.zeros(n, bool))[2] is True
    assert trace(coll, np.zeros(n, bool))[2] is False
    assert trace(coll, np.zeros(n, bool), free=True)[2] is True


def test_a_recording_whose_label_is_all_zeros_is_collision_free_motion():
    """A collision recording without an event is free motion: its alarms are free-motion false alarms (as the
    observers count it), and its minutes are free-motion minutes."""
    n = 6000
    kw = dict(t=np.arange(n) / FS, q=np.zeros((n, 2)), dq=np.zeros((n, 2)), label=np.zeros(n, np.int8))
    rec = Recording(meta={"split": "test_collision"}, **kw)
    dec = np.zeros(n, bool)
    dec[1000:1010] = True
    lab, _, free, _ = trace(rec, dec)
    assert free is True
    row = method_rows("Mine", {"x": [trace(rec, dec)]}, FS, [0.0], ["causal"])[0]
    assert row["free_minutes"] == pytest.approx(0.1) and row["FA_free"] == 1
    assert row["FA_per_hour_free"] == pytest.approx(600.0)


# ----------------------------------------------------------------------------- results.json
def test_round_trip(results, tmp_path):
    p = write_results(tmp_path / "results.json", results)
    back = load_results(p)
    assert back == results
    assert back["schema"] == 2 and back["methods"]["MAD-CNN"]["kind"] == "learned"
    assert back["methods"]["MOB-dyn"]["kind"] == "model-based"
    assert {o["method"] for o in back["operating_points"]} == {"MAD-CNN", "MOB-dyn", "MNN"}
    json.loads(p.read_text())  # strict JSON


def test_undefined_delay_is_null_not_nan(tmp_path):
    lab, _ = _collision(0)
    rows = method_rows("KF", {"4": [(lab, np.zeros_like(lab), False)]}, FS, [0.0])
    res = build_results({}, {"KF": {"train_s": 0.0, "step_us": 1.0}}, rows, operating_points=[])
    assert res["rows"][0]["DD_mean_ms"] is None and res["rows"][0]["DFn"] == res["rows"][0]["events"]
    text = write_results(tmp_path / "r.json", res).read_text()
    assert "NaN" not in text and "null" in text


def _bad(mutate):
    def f(res):
        res = copy.deepcopy(res)
        mutate(res)
        return res
    return f


BAD = [
    (_bad(lambda r: r.update(schema=1)), "schema: expected 2"),
    (_bad(lambda r: r.pop("rows")), "missing entry 'rows'"),
    (_bad(lambda r: r["methods"].update({"": {"kind": "learned", "train_s": 1, "step_us": 1}})),
     "expected a non-empty method name"),
    (_bad(lambda r: r["methods"]["MNN"].update(kind="neural")), "kind: expected one of"),
    (_bad(lambda r: r["methods"]["MNN"].update(step_us=-1.0)), r"step_us: expected a number >= 0"),
    (_bad(lambda r: r["rows"][0].pop("DFn")), "missing field 'DFn'"),
    (_bad(lambda r: r["rows"][0].update(level=1)), "level: expected a non-empty level name"),
    (_bad(lambda r: r["rows"][0].update(level="")), "level: expected a non-empty level name"),
    (_bad(lambda r: r["rows"][0].update(cf_mode="ideal")), "cf_mode: expected one of"),
    (_bad(lambda r: r["rows"][0].update(DD_mean_ms=float("nan"))), "DD_mean_ms: expected a finite number"),
    (_bad(lambda r: r["rows"][0].update(FPn_free=None)), "FPn_free: expected a number, got null"),
    (_bad(lambda r: r["rows"][0].update(DFn=10 ** 6)), "exceeds events"),
    (_bad(lambda r: r["rows"][0].update(extra_field=1)), "unknown fields"),
    (_bad(lambda r: r["rows"].append(dict(r["rows"][0]))), "duplicate row"),
    (_bad(lambda r: r["rows"][0].update(method="KF")), "not listed in results.methods"),
    (_bad(lambda r: r["operating_points"][0].update(reached="yes")), "reached: expected true or false"),
    (_bad(lambda r: r["by_strength"]["methods"]["MNN"][0].update(detected=99)), "0 <= detected <= events"),
    (_bad(lambda r: r["by_strength"]["methods"].update(KF=[])), "not listed in results.methods"),
    (_bad(lambda r: r["by_strength"].pop("signal")), "by_strength: missing field 'signal'"),
]


@pytest.mark.parametrize("make, match", BAD)
def test_off_schema_results_are_rejected(results, make, match):
    with pytest.raises(DataFileError, match=match):
        validate_results(make(results))


def test_load_results_errors(tmp_path):
    with pytest.raises(DataFileError, match="no such results file"):
        load_results(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DataFileError, match="not a complete JSON results file"):
        load_results(tmp_path / "bad.json")
    (tmp_path / "nan.json").write_text('{"schema": 2, "config": {}, "methods": {}, "rows": [1]}')
    with pytest.raises(DataFileError, match=r"rows\[0\]: expected an object"):
        load_results(tmp_path / "nan.json")


def test_build_results_refuses_to_overwrite_schema_entries(results):
    with pytest.raises(ConfigError, match="overwrite"):
        build_results({}, {}, [], operating_points=[], schema=3)


# ----------------------------------------------------------------------------- seeds, winners, points
def test_mean_over_seeds():
    a = [{"method": "KF", "level": "4", "cf_ms": 0.0, "cf_mode": "causal", "events": 10, "DFn": 1,
          "DD_mean_ms": 10.0, "DD_median_ms": 9.0, "DD_p95_ms": 20.0, "DD_max_ms": 30.0, "FPn_free": 4,
          "FPn_collision": 2, "free_minutes": 15.0}]
    b = [dict(a[0], DFn=3, DD_mean_ms=None, FPn_free=8)]
    m = mean_over_seeds([a, b])[0]
    assert m["DFn"] == 2.0 and m["DFn_std"] == pytest.approx(np.std([1, 3], ddof=1))
    assert m["DD_mean_ms"] == 10.0 and m["DD_mean_ms_std"] == 0.0 and m["FPn_free"] == 6.0
    assert m["n_seeds"] == 2
    res = build_results({}, {"KF": {"train_s": 1.0, "step_us": 1.0}}, [m], operating_points=[])
    assert res["rows"][0]["n_seeds"] == 2


def test_winners_name_the_best_and_the_margin(results):
    ws = {w["column"]: w for w in winners(results["rows"], "total", 0.0, "causal")}
    # MOB-dyn detects 3 samples after onset, MAD-CNN 5, MNN 12 (plus 0, 1, 2 per level)
    assert ws["DD_mean_ms"]["winners"] == ["MOB-dyn"] and ws["DD_mean_ms"]["runner_up"] == "MAD-CNN"
    assert ws["DD_mean_ms"]["margin"] == pytest.approx(2.0)
    assert ws["FA_per_hour_free"]["winners"] == ["MOB-dyn"]
    assert {w["column"] for w in winners(results["rows"], "total", 15.0, "paper")} >= {"FPn_free", "FPn_collision"}
    assert ws["DFn"]["winners"] == ["MAD-CNN", "MOB-dyn", "MNN"] and ws["DFn"]["runner_up"] is None  # rows' order
    # the causal filter delays everyone by cf - 1 samples
    w15 = {w["column"]: w for w in winners(results["rows"], "total", 15.0, "causal")}
    r15 = [r for r in results["rows"] if r["method"] == "MOB-dyn" and r["level"] == "total"
           and r["cf_ms"] == 15.0 and r["cf_mode"] == "causal"][0]
    assert w15["DD_mean_ms"]["value"] == pytest.approx(r15["DD_mean_ms"]) == pytest.approx(4.0 + 14.0)


def test_operating_points_of_every_method(results):
    ops = operating_points(results["rows"], max_fp=10)
    assert [o["method"] for o in ops] == ["MAD-CNN", "MOB-dyn", "MNN"]  # every method of the rows, in their order
    for o in ops:
        if o["reached"]:
            sweep = sorted((r for r in results["rows"] if r["method"] == o["method"] and r["level"] == "total"
                            and r["cf_mode"] == "causal"), key=lambda r: r["cf_ms"])
            first = next(r for r in sweep if r["FA_per_hour_free"] <= 10)
            assert o["cf_ms"] == first["cf_ms"] and o["DD_mean_ms"] == first["DD_mean_ms"]


# ----------------------------------------------------------------------------- results.md
def test_markdown_has_every_section(results, tmp_path):
    md = render_markdown(results)
    for heading in ("## Per level, no continuous filter, the robot's evaluation (alarms)",
                    "## Per level, 15 ms causal filter, the robot's evaluation (alarms)",
                    "## Per level, 15 ms after-the-fact (acausal) filter, the paper's evaluation (rising edges)",
                    "## Comparison (total)", "## The robot's evaluation versus the paper's",
                    "## Detection delay distribution",
                    "## Operating points (causal filter)", "## Goals", "## Winner per column",
                    "## Training time and streaming step time"):
        assert heading in md, heading
    assert "Level 4 (highest)" in md and "| MAD-CNN | MOB-dyn | MNN |" in md.replace("Level | Metric | ", "")
    assert "MOB-dyn" in md.split("## Winner per column")[1]
    p = write_markdown(tmp_path / "results.md", results)
    assert p.read_text() == md


def test_markdown_for_a_real_stream_uses_fp_per_hour():
    lab, dec = _collision(3, n=20000, n_events=20)
    rows = method_rows("MAD-CNN", {"real": [(lab, dec, False)]}, 100.0, [0.0, 10.0, 20.0])
    rows += method_rows("MOB-dyn", {"real": [(lab, np.roll(dec, 1), False)]}, 100.0, [0.0, 10.0, 20.0])
    res = build_results({"data": "real"}, {"MAD-CNN": {"train_s": 1, "step_us": 1},
                                           "MOB-dyn": {"train_s": 1, "step_us": 1}}, rows)
    assert res["operating_points"][0]["fp_key"] == "FA_per_hour_collision"
    assert res["operating_points"][0]["level"] == "real"
    md = render_markdown(res, main_cf=(0.0, 20.0))
    assert "Real robot" in md and "FA per hour (collision rec.)" in md and "## Goals" not in md


# ----------------------------------------------------------------------------- figures
def _is_png(p):
    b = p.read_bytes()
    return b[:8] == PNG and len(b) > 5000


def test_tradeoff_figure(tmp_path):
    curves = {"MOB-dyn": [{"scale": s, "cf_ms": 2.0, "events": 20, "detected": d, "FA_per_hour_free": fa}
                          for s, d, fa in ((0.5, 12, 900.0), (1.0, 20, 4.0), (2.0, 17, 0.0))],
              "MAD-CNN": [{"scale": s, "cf_ms": 20.0, "events": 20, "detected": d, "FA_per_hour_free": fa}
                          for s, d, fa in ((0.5, 14, 300.0), (1.0, 18, 40.0), (3.0, 9, 2.0))]}
    points = {"Oracle": {"events": 20, "detected": 20, "FA_per_hour_free": 0.0},
              "Always-on": {"events": 20, "detected": 5, "FA_per_hour_free": 3600.0}}
    assert _is_png(figures.tradeoff(curves, tmp_path / "t.png", points=points, budget=13.3))
    with pytest.raises(ConfigError, match="at least one curve"):
        figures.tradeoff({}, tmp_path / "none.png")


def test_figures_are_written(results, tmp_path):
    rows = results["rows"]
    assert _is_png(figures.filter_sweep(rows, tmp_path / "sweep.png", methods=["MAD-CNN", "MOB-dyn"]))
    assert _is_png(figures.per_level_bars(rows, tmp_path / "levels.png", cf_ms=15.0))
    lab, dec = _collision(0)
    ev = evaluate(lab, dec, FS)
    assert _is_png(figures.dd_distributions({"MAD-CNN": ev.dd_ms, "MNN": ev.dd_ms + 3, "KF": []},
                                            tmp_path / "dd.png"))
    t = np.arange(lab.size) / FS
    rng = np.random.default_rng(0)
    tau = np.column_stack([np.sin(t), np.cos(t)]) + 0.01 * rng.normal(size=(t.size, 2))
    score = np.convolve(lab.astype(float), np.ones(20) / 20, mode="full")[:t.size]
    p = figures.example_trace(t, lab, tmp_path / "trace.png", torque={"tau_J": tau}, scores={"residual": score},
                              thresholds={"residual": 0.5}, decisions={"MOB-dyn": score > 0.5, "MAD-CNN": dec})
    assert _is_png(p)


def test_figure_bad_input(results, tmp_path):
    with pytest.raises(ConfigError, match="have no rows"):
        figures.filter_sweep(results["rows"], tmp_path / "x.png", methods=["KF"])
    with pytest.raises(ConfigError, match="no rows at level"):
        figures.filter_sweep(results["rows"], tmp_path / "x.png", level="real")
    with pytest.raises(ConfigError, match="no rows with cf_ms"):
        figures.per_level_bars(results["rows"], tmp_path / "x.png", cf_ms=7.0)
    with pytest.raises(ConfigError, match="no collision event"):
        figures.example_trace(np.arange(10) / FS, np.zeros(10), tmp_path / "x.png", torque={})
    assert not (tmp_path / "x.png").exists()
    assert set(METHOD_NAMES) >= {"MAD-CNN", "Oracle"}


def test_strength_table_and_figure(results, tmp_path):
    md = render_markdown(results)
    assert "## Detected share by collision strength (total, no continuous filter, the robot's evaluation" in md
    assert "| MAD-CNN | 60.0 % (6/10) | 100.0 % (8/8) |" in md
    assert "0-1 N m (n=10)" in md and ">= 1 N m (n=8)" in md
    p = figures.detection_by_strength(results["by_strength"], tmp_path / "s.png")
    assert p.read_bytes()[:8] == PNG
    with pytest.raises(ConfigError, match="at least one method"):
        figures.detection_by_strength({"methods": {}}, tmp_path / "t.png")


def test_event_peaks_by_level_follow_the_evaluation_order():
    def rec(name, split, label, tau):
        n = label.size
        t = np.arange(n) / FS
        z = np.zeros((n, 1))
        return Recording(t=t, q=z, dq=z, tau_J=z, label=label, tau_ext=tau.reshape(-1, 1),
                         meta={"split": split, "name": name})

    lab = np.zeros(50, int)
    lab[5:9] = 1
    lab[30:40] = 1
    tau = np.zeros(50)
    tau[6], tau[35], tau[20] = 2.0, -3.0, 9.0
    recs = {"4": [rec("c", "test_collision", lab, tau), rec("f", "test_free", np.zeros(50, int), tau + 5.0)]}
    out = event_peaks_by_level(recs, "tau_ext")
    assert out["4"].tolist() == [2.0, 3.0]
    # the peaks line up with the evaluation's events
    grid = evaluate_grid({"4": [trace(r, r.label.astype(bool)) for r in recs["4"]]}, FS, [0.0], ["causal"])
    assert grid[("4", 0.0, "causal")].events == out["4"].size
    with pytest.raises(ConfigError, match="no field 'contact_force'"):
        event_peaks_by_level(recs, "contact_force")


# ----------------------------------------------------------------------------- intervals and per-seed rows
def test_a_file_written_before_the_intervals_still_loads(tmp_path):
    a = [{"method": "KF", "level": "4", "cf_ms": 0.0, "cf_mode": "causal", "events": 10, "DFn": 1,
          "DD_mean_ms": 10.0, "DD_median_ms": 9.0, "DD_p95_ms": 20.0, "DD_max_ms": 30.0, "FPn_free": 4,
          "FPn_collision": 2, "free_minutes": 15.0, "DFn_std": 1.0, "DD_mean_ms_std": None, "n_seeds": 2}]
    old = {"schema": 2, "config": {"seeds": [0, 1]}, "methods": {"KF": {"kind": "model-based", "train_s": 1.0,
                                                                        "step_us": 1.0}},
           "rows": a, "operating_points": []}
    (tmp_path / "old.json").write_text(json.dumps(old))
    back = load_results(tmp_path / "old.json")
    assert back == old and "statistics" not in back
    assert "## Intervals" in render_markdown(back)


def _seeded(results):
    """The fixture's results as if from two seeds (the second: one more failure everywhere)."""
    one = results["rows"]
    two = [dict(r, DFn=min(r["DFn"] + 1, r["events"])) for r in one]
    return build_results(results["config"], results["methods"], mean_over_seeds([one, two]),
                         rows_per_seed=[one, two], seeds=[3, 8], by_strength=results["by_strength"])


BAD_STATS = [
    (_bad(lambda r: r["rows_per_seed"][0].update(seed="3")), r"rows_per_seed\[0\].seed: expected an integer"),
    (_bad(lambda r: r["rows_per_seed"][1]["rows"][0].pop("DFn")), r"rows_per_seed\[1\].rows\[0\]: missing field"),
    (_bad(lambda r: r["rows"][0].update(DFn_ci_mid=1.0)), "unknown fields"),
    (_bad(lambda r: r["rows"][0].update(DFn_ci_low=-1.0)), r"DFn_ci_low: expected a finite number >= 0"),
    (_bad(lambda r: r["statistics"].update(over="worlds")), "statistics.over: expected 'seeds' or 'events'"),
    (_bad(lambda r: r["statistics"].update(level=95)), "statistics.level: expected a coverage"),
    (_bad(lambda r: r["statistics"]["intervals"][0].update(ci_low=1e9)), "ci_low <= mean <= ci_high"),
    (_bad(lambda r: r["statistics"]["seed_spread"][0].update(method="KF")), "not listed in results.methods"),
]


@pytest.mark.parametrize("make, match", BAD_STATS)
def test_off_schema_statistics_are_rejected(results, make, match):
    res = _seeded(results)
    validate_results(res)
    with pytest.raises(DataFileError, match=match):
        validate_results(make(res))


def test_several_seeds_build_statistics_and_keep_the_seed_rows(results, tmp_path):
    res = _seeded(results)
    assert [e["seed"] for e in res["rows_per_seed"]] == [3, 8]
    assert res["statistics"]["seeds"] == [3, 8] and res["statistics"]["over"] == "seeds"
    assert {s["method"] for s in res["statistics"]["seed_spread"]} == {"MAD-CNN", "MNN"}  # the learned ones
    r = next(r for r in res["rows"] if r["method"] == "MOB-dyn" and r["level"] == "total" and r["cf_ms"] == 0.0
             and r["cf_mode"] == "causal")
    assert r["DFn_ci_low"] == r["DFn"] - 0.5 and r["DFn_ci_high"] == r["DFn"] + 0.5  # the two seeds' values
    assert load_results(write_results(tmp_path / "r.json", res)) == res
    with pytest.raises(ConfigError, match="seeds: expected 2 seed numbers"):
        build_results({}, results["methods"], res["rows"], rows_per_seed=[results["rows"]] * 2, seeds=[1])
