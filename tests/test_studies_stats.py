"""Bootstrap intervals and paired differences (vsadyn.metrics.stats) and their place in results.json and results.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from studies.report import render_markdown, write_markdown
from vsadyn.errors import ConfigError, DimensionError, NonFiniteError
from vsadyn.metrics.grid import evaluate_grid
from vsadyn.metrics import build_results, load_results, mean_over_seeds, rows_from_grid, write_results
from vsadyn.metrics.stats import (
    bootstrap_columns_ci,
    bootstrap_events_ci,
    bootstrap_mean_ci,
    paired_difference,
    paired_events_difference,
)

#: repetitions of the coverage experiment, and the band its coverage must fall in
COVERAGE_REPS = 200
COVERAGE_BAND = (0.90, 0.99)
FS = 1000.0


# ----------------------------------------------------------------------------- intervals over seeds
def test_the_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(7)
    mu, sd, n = 3.0, 2.0, 200  # the percentile bootstrap covers less than 95 % for small samples (n = 30: 92 %)
    hits = 0
    for rep in range(COVERAGE_REPS):
        m, lo, hi = bootstrap_mean_ci(rng.normal(mu, sd, n), seed=rep)
        assert lo <= m <= hi
        hits += lo <= mu <= hi
    assert COVERAGE_BAND[0] <= hits / COVERAGE_REPS <= COVERAGE_BAND[1]


def test_the_interval_is_the_percentile_of_resampled_means():
    x = np.random.default_rng(1).normal(0.0, 1.0, 25)
    idx = np.random.default_rng(4).integers(0, x.size, size=(500, x.size))  # the same draws, as indices
    ref = np.percentile(x[idx].mean(axis=1), [5.0, 95.0])
    m, lo, hi = bootstrap_mean_ci(x, level=0.9, n_boot=500, seed=4)
    assert m == pytest.approx(x.mean(), abs=1e-12)
    assert (lo, hi) == pytest.approx(tuple(ref), abs=1e-12)


def test_a_constant_sample_and_a_single_value_give_a_zero_width_interval():
    assert bootstrap_mean_ci([0.1] * 5) == (pytest.approx(0.1, abs=1e-15),) * 3
    m, lo, hi = bootstrap_mean_ci([0.1] * 5)
    assert lo == m == hi
    assert bootstrap_mean_ci([7.25]) == (7.25, 7.25, 7.25)


def test_the_same_seed_gives_the_same_numbers():
    x = np.random.default_rng(2).exponential(1.0, 12)
    assert bootstrap_mean_ci(x, seed=3) == bootstrap_mean_ci(x, seed=3)
    assert bootstrap_mean_ci(x, seed=3) != bootstrap_mean_ci(x, seed=4)
    a, b = x, x + np.random.default_rng(5).normal(0.5, 1.0, 12)
    assert paired_difference(a, b, seed=9) == paired_difference(a, b, seed=9)


def test_missing_values_are_skipped():
    assert bootstrap_mean_ci([1.0, None, 3.0, np.nan, 8.0]) == bootstrap_mean_ci([1.0, 3.0, 8.0])
    assert all(math.isnan(v) for v in bootstrap_mean_ci([None, np.nan]))
    a, b = [1.0, 2.0, None, 4.0, 3.0], [0.5, np.nan, 1.0, 2.0, 2.5]
    assert paired_difference(a, b) == paired_difference([1.0, 4.0, 3.0], [0.5, 2.0, 2.5])
    assert paired_difference(a, b)["n"] == 3


def test_columns_get_the_intervals_each_column_gets_alone():
    t = np.random.default_rng(3).normal(5.0, 1.0, (4, 3))
    t[1, 2] = np.nan
    mean, low, high = bootstrap_columns_ci(t, seed=2)
    for j in range(3):
        assert (mean[j], low[j], high[j]) == pytest.approx(bootstrap_mean_ci(t[:, j], seed=2), abs=1e-12)


# ----------------------------------------------------------------------------- paired differences
def test_identical_methods_differ_insignificantly_and_separated_ones_significantly():
    seeds = np.random.default_rng(0).normal(10.0, 1.0, 5)
    same = paired_difference(seeds, seeds.copy())
    assert same["mean_diff"] == 0.0 and same["low"] == same["high"] == 0.0 and not same["significant"]
    far = paired_difference(seeds + 5.0 + np.random.default_rng(1).normal(0, 0.2, 5), seeds)
    assert far["significant"] and far["low"] > 4.0 and far["high"] < 6.0


def test_pairing_cancels_what_the_seeds_share():
    # the seeds differ a lot, the methods by a constant 1: apart, their intervals overlap; paired, they differ
    seed_effect = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
    a, b = seed_effect + 1.0 + np.array([0.1, -0.1, 0.0, 0.05, -0.05]), seed_effect
    _, lo_a, _ = bootstrap_mean_ci(a)
    _, _, hi_b = bootstrap_mean_ci(b)
    assert lo_a < hi_b
    d = paired_difference(a, b)
    assert d["significant"] and d["mean_diff"] == pytest.approx(1.0)


def test_one_seed_judges_no_difference():
    d = paired_difference([3.0], [1.0])
    assert d["mean_diff"] == 2.0 and d["n"] == 1 and not d["significant"]


# ----------------------------------------------------------------------------- intervals over events
def _events(n: int, p_miss: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    det = rng.random(n) >= p_miss
    return det, np.where(det, rng.gamma(4.0, 3.0, n), np.nan)


def test_event_intervals_are_those_of_resampled_events():
    det, dd = _events(300, 0.2, 0)
    b = bootstrap_events_ci(det, dd, n_boot=400, seed=6)
    idx = np.random.default_rng(6).integers(0, det.size, size=(400, det.size))  # the same draws, as indices
    dfn = (~det[idx]).sum(axis=1)
    dd_means = np.nansum(np.where(det[idx], dd[idx], np.nan), axis=1) / det[idx].sum(axis=1)
    assert b["events"] == 300 and b["DFn"] == int((~det).sum())
    assert (b["DFn_ci_low"], b["DFn_ci_high"]) == pytest.approx(tuple(np.percentile(dfn, [2.5, 97.5])))
    assert b["detected_share"] == pytest.approx(det.mean())
    assert b["detected_share_ci_low"] == pytest.approx(1.0 - b["DFn_ci_high"] / 300)
    assert b["DD_mean_ms"] == pytest.approx(np.nanmean(dd))
    assert (b["DD_mean_ms_ci_low"], b["DD_mean_ms_ci_high"]) == pytest.approx(
        tuple(np.percentile(dd_means, [2.5, 97.5])))


def test_the_dfn_interval_has_the_binomial_width():
    n, p = 1000, 0.1
    det, dd = _events(n, p, 1)
    b = bootstrap_events_ci(det, dd)
    half = 1.96 * math.sqrt(n * p * (1 - p))  # normal approximation of the binomial
    assert (b["DFn_ci_high"] - b["DFn_ci_low"]) / 2 == pytest.approx(half, rel=0.2)


def test_no_detection_has_no_delay():
    b = bootstrap_events_ci(np.zeros(5, bool), np.full(5, np.nan))
    assert b["DFn"] == 5 and b["DFn_ci_low"] == b["DFn_ci_high"] == 5
    assert b["DD_mean_ms"] is None and b["DD_mean_ms_ci_low"] is None


def test_paired_events_difference():
    det, _ = _events(500, 0.05, 2)
    same = paired_events_difference(det, det.copy())
    assert same["mean_diff"] == 0 and same["low"] == same["high"] == 0 and not same["significant"]
    worse = det.copy()
    worse[np.flatnonzero(det)[:30]] = False  # misses 30 events more
    d = paired_events_difference(worse, det)
    assert d["mean_diff"] == 30 and d["significant"] and d["n"] == 500
    # the paired interval counts only the events where the two differ: 30 -> [20, 40] or so
    assert 15 <= d["low"] < 30 < d["high"] <= 45
    # as many misses each, on different events: no difference
    a, b = np.ones(200, bool), np.ones(200, bool)
    a[:10], b[10:20] = False, False
    assert not paired_events_difference(a, b)["significant"]


# ----------------------------------------------------------------------------- bad input
BAD = [
    (lambda: bootstrap_mean_ci([]), DimensionError, r"values: expected at least one value"),
    (lambda: bootstrap_mean_ci([[1.0, 2.0], [3.0, 4.0]]), DimensionError, r"values: expected shape \(n,\)"),
    (lambda: bootstrap_mean_ci(3.0), DimensionError, r"values: expected shape \(n,\), got \(\)"),
    (lambda: bootstrap_mean_ci(["a", "b"]), ConfigError, "values: expected numbers"),
    (lambda: bootstrap_mean_ci([1.0, np.inf]), NonFiniteError, "values: expected finite values"),
    (lambda: bootstrap_mean_ci([1.0, 2.0], level=0.0), ConfigError, "level: expected a coverage strictly between"),
    (lambda: bootstrap_mean_ci([1.0, 2.0], level=1.0), ConfigError, "level: expected a coverage"),
    (lambda: bootstrap_mean_ci([1.0, 2.0], level=95), ConfigError, "level: expected a coverage"),
    (lambda: bootstrap_mean_ci([1.0, 2.0], level=-0.1), ConfigError, "level: expected a coverage"),
    (lambda: bootstrap_mean_ci([1.0, 2.0], n_boot=0), ConfigError, "n_boot: expected a positive integer"),
    (lambda: bootstrap_mean_ci([1.0, 2.0], n_boot=2.5), ConfigError, "n_boot: expected a positive integer"),
    (lambda: bootstrap_mean_ci([1.0, 2.0], seed=-1), ConfigError, "seed: expected a non-negative integer"),
    (lambda: bootstrap_columns_ci([1.0, 2.0]), DimensionError, r"values: expected shape \(n, k\)"),
    (lambda: paired_difference([1.0, 2.0], [1.0, 2.0, 3.0]), DimensionError, r"b_per_seed: expected shape \(2,\)"),
    (lambda: paired_difference([], []), DimensionError, "a_per_seed: expected at least one value"),
    (lambda: paired_difference([1.0, 2.0], [1.0, 2.0], level=1.5), ConfigError, "level: expected a coverage"),
    (lambda: bootstrap_events_ci([], []), DimensionError, "detected: expected at least one event"),
    (lambda: bootstrap_events_ci(np.ones((2, 2), bool), np.ones((2, 2))), DimensionError,
     r"detected: expected shape \(events,\)"),
    (lambda: bootstrap_events_ci([True, False], [1.0]), DimensionError, r"dd_all_ms: expected shape \(2,\)"),
    (lambda: bootstrap_events_ci([1, 2], [1.0, 1.0]), ConfigError, "detected: expected a boolean"),
    (lambda: bootstrap_events_ci([True, True], [1.0, np.nan]), NonFiniteError, "finite delay for every detected"),
    (lambda: bootstrap_events_ci([True], [1.0], level=0), ConfigError, "level: expected a coverage"),
    (lambda: paired_events_difference([True, False], [True]), DimensionError, r"detected_b: expected shape \(2,\)"),
]


@pytest.mark.parametrize("call, exc, match", BAD)
def test_bad_input_is_refused_with_a_clear_error(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


# ----------------------------------------------------------------------------- in the reports
def _row(method, level, cf, dfn, dd, fa, events=100):
    return {"method": method, "level": level, "cf_ms": cf, "cf_mode": "causal", "events": events, "DFn": dfn,
            "DD_mean_ms": dd, "DD_median_ms": dd, "DD_p95_ms": dd, "DD_max_ms": dd, "FPn_free": 0,
            "FPn_collision": 0, "free_minutes": 45.0, "collision_minutes": 30.0, "FA_per_hour_free": fa,
            "FA_per_hour_collision": fa}


#: per method: DFn per seed at the 15 ms filter (the operating filter: 20 FA/h without it, 5-8 with it)
SEED_DFN = {"MOB-dyn": [1, 2, 1], "Hybrid": [2, 1, 2], "MNN": [3, 8, 20], "KF": [30, 31, 29]}
SEED_FA = {"MOB-dyn": [5.0, 5.0, 5.0], "Hybrid": [6.0, 4.0, 5.0], "MNN": [4.0, 8.0, 12.0], "KF": [1.0, 2.0, 3.0]}
METHODS = {"MOB-dyn": {"kind": "model-based", "train_s": 1.0, "step_us": 5.0},
           "Hybrid": {"kind": "hybrid", "train_s": 9.0, "step_us": 50.0},
           "MNN": {"kind": "learned", "train_s": 3.0, "step_us": 20.0},
           "KF": {"kind": "model-based", "train_s": 1.0, "step_us": 8.0}}


def _per_seed_rows():
    out = []
    for s in range(3):
        rows = []
        for m in SEED_DFN:
            for lv in ("4", "total"):
                rows.append(_row(m, lv, 0.0, SEED_DFN[m][s], 10.0 + s, 20.0))
                rows.append(_row(m, lv, 15.0, SEED_DFN[m][s], 24.0 + s + (m == "KF"), SEED_FA[m][s]))
        out.append(rows)
    return out


@pytest.fixture(scope="module")
def multi():
    per_seed = _per_seed_rows()
    return build_results({"seeds": [4, 5, 6]}, METHODS, mean_over_seeds(per_seed), rows_per_seed=per_seed)


def test_mean_over_seeds_rows_carry_the_interval_beside_the_spread():
    rows = {(r["method"], r["level"], r["cf_ms"]): r for r in mean_over_seeds(_per_seed_rows())}
    r = rows[("MNN", "total", 15.0)]
    assert r["DFn"] == pytest.approx(31 / 3) and r["DFn_std"] == pytest.approx(np.std([3, 8, 20], ddof=1))
    assert r["n_seeds"] == 3
    assert (r["DFn"], r["DFn_ci_low"], r["DFn_ci_high"]) == pytest.approx(bootstrap_mean_ci([3, 8, 20]))
    assert r["FA_per_hour_free_ci_low"] <= r["FA_per_hour_free"] <= r["FA_per_hour_free_ci_high"]
    assert r["events_ci_low"] == r["events_ci_high"] == 100.0  # the same events in every seed


def test_several_seeds_keep_their_rows_and_the_statistics(multi, tmp_path):
    assert [e["seed"] for e in multi["rows_per_seed"]] == [4, 5, 6]
    assert multi["rows_per_seed"][1]["rows"] == _per_seed_rows()[1]
    st = multi["statistics"]
    assert st["over"] == "seeds" and st["n_seeds"] == 3 and st["seeds"] == [4, 5, 6] and st["level"] == 0.95
    # the statistics' intervals are the rows'
    rows = {(r["method"], r["level"], r["cf_ms"]): r for r in multi["rows"]}
    for e in st["intervals"]:
        if e["field"] in ("DFn", "DD_mean_ms", "FA_per_hour_free"):
            r = rows[(e["method"], e["level"], e["cf_ms"])]
            assert (e["mean"], e["ci_low"], e["ci_high"]) == pytest.approx(
                (r[e["field"]], r[e["field"] + "_ci_low"], r[e["field"] + "_ci_high"]))
    share = next(e for e in st["intervals"] if e["method"] == "KF" and e["level"] == "total"
                 and e["cf_ms"] == 15.0 and e["field"] == "detected_share")
    assert share["mean"] == pytest.approx(0.7) and share["at_operating_point"]
    assert load_results(write_results(tmp_path / "results.json", multi)) == multi


def test_the_ranking_says_which_differences_are_significant(multi):
    sig = [r for r in multi["statistics"]["significance"] if r["level"] == "total"]
    assert [r["method"] for r in sig] == ["MOB-dyn", "Hybrid", "MNN", "KF"]
    by = {r["method"]: r for r in sig}
    assert by["MOB-dyn"]["rank"] == 1 and by["MOB-dyn"]["previous"] is None
    # Hybrid - MOB-dyn per seed: +1, -1, +1: not significant
    assert by["Hybrid"]["previous"] == "MOB-dyn" and by["Hybrid"]["previous_field"] == "DFn"
    assert by["Hybrid"]["previous_diff"] == pytest.approx(1 / 3) and by["Hybrid"]["previous_significant"] is False
    # KF misses 20+ more than MNN in every seed, and far more than the best
    assert by["KF"]["previous"] == "MNN" and by["KF"]["previous_significant"] is True
    assert by["KF"]["best"] == "MOB-dyn" and by["KF"]["best_low"] > 25 and by["KF"]["best_significant"] is True
    assert by["KF"]["cf_ms"] == 15.0


def test_the_markdown_has_intervals_significance_and_the_learned_seed_spread(multi, tmp_path):
    md = write_markdown(tmp_path / "results.md", multi).read_text()
    assert md == render_markdown(multi)
    assert "## Intervals" in md and "mean over 3 seeds (4, 5, 6)" in md
    # the per-level tables: mean [low, high]
    # three seeds: the all-3 and the all-20 resamples (1/27 each) are beyond the 2.5 % tails
    assert bootstrap_mean_ci([3, 8, 20]) == pytest.approx((31 / 3, 3.0, 20.0))
    assert "| 10.3/100 [3, 20] |" in md
    sig = md.split("## Significance")[1].split("## ")[0]
    kf = next(line for line in sig.splitlines() if line.startswith("| Total | 4 | KF"))
    assert "vs MNN: **significant**" in kf
    hyb = next(line for line in sig.splitlines() if line.startswith("| Total | 2 | Hybrid"))
    assert "vs MOB-dyn: not significant" in hyb
    spread = md.split("## Seed spread of the learned detectors")[1].split("## ")[0]
    names = [line.split("|")[1].strip() for line in spread.splitlines() if line.startswith("| ")][1:]
    assert names == ["Hybrid", "MNN"]  # the hybrid and the learned (in the methods' order), not MOB-dyn or KF
    assert "| 3, 8, 20 | 3-20 |" in spread and "4.0, 8.0, 12.0" in spread


def _stream(n_events: int, missed: int, delay: int = 5):
    """A collision recording with ``n_events`` events; the decision detects all but the first ``missed``."""
    n = 1500 * (n_events + 1)
    label = np.zeros(n, bool)
    dec = np.zeros(n, bool)
    for i, o in enumerate(range(1500, n, 1500)):
        label[o:o + 100] = True
        if i >= missed:
            dec[o + delay:o + 90] = True
    return label, dec


def test_one_seed_gets_intervals_and_significance_over_its_events():
    grids = {}
    for m, missed in (("MOB-dyn", 0), ("KF", 12), ("MNN", 1)):
        lab, dec = _stream(60, missed)
        grids[m] = evaluate_grid({"4": [(lab, dec, False)]}, FS, [0.0], ["causal"])
    rows = [r for m, g in grids.items() for r in rows_from_grid(m, g)]
    meth = {m: {"train_s": 1.0, "step_us": 1.0} for m in grids}
    res = build_results({"seed": 0}, meth, rows, grids=grids)
    st = res["statistics"]
    assert st["over"] == "events" and "rows_per_seed" not in res and st["seed_spread"] == []
    e = next(x for x in st["intervals"] if x["method"] == "KF" and x["field"] == "DFn")
    assert e["mean"] == 12 and e["n"] == 60 and e["ci_low"] < 12 < e["ci_high"]
    sig = {r["method"]: r for r in st["significance"]}
    assert [r["method"] for r in st["significance"]] == ["MOB-dyn", "MNN", "KF"]
    assert sig["KF"]["best_diff"] == 12 and sig["KF"]["best_significant"] is True
    assert sig["MNN"]["previous_diff"] == 1 and sig["MNN"]["previous_significant"] is False
    md = render_markdown(res, main_cf=(0.0,))
    assert "over the seed's events" in md and "## Significance" in md
    assert "## Seed spread of the learned detectors" not in md
    assert f"12/60 [{e['ci_low']:g}, {e['ci_high']:g}]" in md
    # without the grids one seed has no intervals, and the report says what they need
    plain = build_results({"seed": 0}, meth, rows)
    assert "statistics" not in plain
    assert "Intervals need several seeds" in render_markdown(plain, main_cf=(0.0,))


def test_a_detector_that_learned_nothing_is_neither_ranked_nor_shown():
    per_seed = _per_seed_rows()
    meth = dict(METHODS, MNN=dict(METHODS["MNN"], learned=False))
    res = build_results({}, meth, mean_over_seeds(per_seed), rows_per_seed=per_seed)
    assert "MNN" not in {r["method"] for r in res["statistics"]["significance"]}
    kf = next(r for r in res["statistics"]["significance"] if r["method"] == "KF" and r["level"] == "total")
    assert kf["previous"] == "Hybrid"
    md = render_markdown(res)
    assert "MNN" not in md.split("## Significance")[1].split("## Winner per column")[0]


def test_equal_failures_leave_the_ranking_to_the_delay():
    per_seed = [[_row("MOB-dyn", "total", 0.0, 0, 10.0 + s, 5.0), _row("KF", "total", 0.0, 0, 13.0 + s, 5.0),
                 _row("MOB-const", "total", 0.0, 0, (16.0, 14.0, 15.0)[s], 5.0)] for s in range(3)]
    meth = {m: {"train_s": 1.0, "step_us": 1.0} for m in ("MOB-dyn", "KF", "MOB-const")}
    res = build_results({}, meth, mean_over_seeds(per_seed), rows_per_seed=per_seed)
    by = {r["method"]: r for r in res["statistics"]["significance"]}
    assert [r["method"] for r in res["statistics"]["significance"]] == ["MOB-dyn", "KF", "MOB-const"]
    assert by["KF"]["previous_field"] == "DD_mean_ms" and by["KF"]["previous_diff"] == pytest.approx(3.0)
    assert by["KF"]["previous_significant"] is True
    # MOB-const - KF per seed: +3, 0, 0 ms: a resample of the last two seeds alone differs by 0
    assert by["MOB-const"]["previous_diff"] == pytest.approx(1.0) and by["MOB-const"]["previous_low"] == 0.0
    assert by["MOB-const"]["previous_significant"] is False
