"""Detection at the false-alarm budget (`vsadyn.metrics.detection_at_budget`): a ceiling, for any score.

Every case is built from plain arrays and `vsadyn.Recording.from_arrays`, and its counts are worked out by hand.
"""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn import Recording
from vsadyn.errors import ConfigError, DimensionError, NonFiniteError, TimeAxisError
from vsadyn.metrics import (
    CEILING_NOTE,
    MAX_FA_PER_HOUR_FREE,
    detection_at_budget,
    detector_at_budget,
    trace,
)
from vsadyn.metrics.evaluation import evaluate_many
from vsadyn.metrics.grid import evaluate_grid

FS = 100.0  # [Hz]: one sample is 10 ms, the 1 s reset is 100 samples
BASE = 0.01  # the probability's floor everywhere


def _rec(n: int, label: np.ndarray | None, split: str) -> Recording:
    return Recording.from_arrays(np.zeros((n, 2)), fs=FS, label=label, meta={"split": split})


def _free(n: int, spikes: list[tuple[int, int, float]]) -> tuple[Recording, np.ndarray]:
    """A collision-free recording of ``n`` samples, its probability at BASE but for (start, length, value) spikes."""
    p = np.full(n, BASE)
    for k, m, v in spikes:
        p[k:k + m] = v
    return _rec(n, np.zeros(n, int), "test_free"), p


def _collision(n: int, events: list[tuple[int, float]], spikes: list[tuple[int, int, float]] = ()
               ) -> tuple[Recording, np.ndarray]:
    """A collision recording: 50-sample events at (onset, peak p); p is BASE until 3 samples after the onset,
    then the peak until the event's end (no contact signal: the window opens 50 ms, 5 samples, before the onset)."""
    lab = np.zeros(n, int)
    p = np.full(n, BASE)
    for on, v in events:
        lab[on:on + 50] = 1
        p[on + 3:on + 50] = v
    for k, m, v in spikes:
        p[k:k + m] = v
    return _rec(n, lab, "test_collision"), p


@pytest.fixture
def probabilities():
    """Two levels of a probability detector whose p never exceeds 0.3 in a collision (its own 0.5 never fires).

    Level "4": 60 s of collisions, events peaking at 0.28 and 0.18 and, outside them, a 2-sample spike of 0.5
    (a false alarm of a collision recording: outside the budget, which counts free motion only); 300 s of free
    motion with spikes of 0.25 (2 samples) and 0.15 (1 sample).
    Level "2": 60 s of collisions, events at 0.21 and 0.12; 300 s of free motion, spikes of 0.22 (1 sample) and
    0.20 (2 samples).
    600 s of free motion in all: the budget (13.33 per hour) allows 13.33 / 6 = 2.2, i.e. 2 false alarms.
    """
    c4 = _collision(6000, [(1000, 0.28), (3000, 0.18)], spikes=[(5000, 2, 0.5)])
    f4 = _free(30000, [(5000, 2, 0.25), (15000, 1, 0.15)])
    c2 = _collision(6000, [(1000, 0.21), (3000, 0.12)])
    f2 = _free(30000, [(5000, 1, 0.22), (15000, 2, 0.20)])
    return {"4": [c4, f4], "2": [c2, f2]}


def test_a_probability_detector_is_ranked_at_the_budget(probabilities):
    res = detection_at_budget(probabilities, cf_ms=[0.0, 20.0])
    assert isinstance(res, list) and len(res) == 2
    r0, r20 = res
    for r in res:
        assert r["ceiling"] is True and r["note"] == CEILING_NOTE and "ceiling" in r["note"]
        assert r["decision"] == "score > threshold" and r["fa_key"] == "FA_per_hour_free"
        assert r["max_fa_per_hour"] == MAX_FA_PER_HOUR_FREE and not r["never"]
        # the distinct free-motion values: 0.01, 0.15, 0.20, 0.22, 0.25
        assert r["candidates"] == 5 and r["free_samples"] == 60000

    # no filter: above 0.01 four spikes (4 false alarms), above 0.15 three, above 0.20 two (0.25 and 0.22):
    # 2 in 600 s = 12 per hour <= 13.33, the lowest candidate that meets the budget is 0.20
    assert r0["threshold"] == pytest.approx(0.20)
    assert r0["quantile"] == pytest.approx((60000 - 3) / 60000)  # 3 free samples above 0.20 (0.25 x 2, 0.22)
    tot = r0["levels"]["total"]
    # events above 0.20: 0.28 (level 4) and 0.21 (level 2); 0.18 and 0.12 are missed; each first alarm 3 samples
    # after the onset, DD = 30 ms
    assert (tot["events"], tot["detected"], tot["DFn"]) == (4, 2, 2) and tot["detected_share"] == 0.5
    assert tot["DD_mean_ms"] == pytest.approx(30.0)
    assert tot["FA_free"] == 2 and tot["FA_per_hour_free"] == pytest.approx(12.0)
    # the 0.5 spike of the level-4 collision recording: one false alarm in 60 s of collisions there
    assert tot["FA_collision"] == 1 and tot["FA_per_hour_collision"] == pytest.approx(30.0)  # 1 in 120 s
    l4, l2 = r0["levels"]["4"], r0["levels"]["2"]
    assert (l4["detected"], l4["FA_free"], l4["FA_collision"]) == (1, 1, 1)  # 0.28; 0.25 in free motion
    assert (l2["detected"], l2["FA_free"], l2["FA_collision"]) == (1, 1, 0)  # 0.21; 0.22 in free motion
    assert l4["FA_per_hour_free"] == pytest.approx(12.0) and l4["FA_per_hour_collision"] == pytest.approx(60.0)

    # a 20 ms causal filter (2 samples): the 1-sample spikes never pass it; above 0.01 the 2-sample spikes of 0.25
    # and 0.20 remain, 2 false alarms: the lowest candidate, 0.01, meets the budget
    assert r20["threshold"] == pytest.approx(BASE) and r20["quantile"] == pytest.approx((60000 - 6) / 60000)
    tot = r20["levels"]["total"]
    # every event is above 0.01 for 47 samples: all 4 detected, the first alarm one sample later (40 ms)
    assert (tot["detected"], tot["DFn"], tot["FA_free"]) == (4, 0, 2)
    assert tot["DD_mean_ms"] == pytest.approx(40.0)


def test_the_detectors_own_probability_threshold_never_fires(probabilities):
    """What the budget's threshold replaces: at p > 0.5 (and any scaling up of it) no event is ever detected."""
    dec = {lv: [trace(r, p > 0.5) for r, p in pairs] for lv, pairs in probabilities.items()}
    ev = evaluate_grid(dec, FS, (0.0,), ("causal",))[("total", 0.0, "causal")]
    assert ev.DFn == ev.events == 4
    one = detection_at_budget(probabilities)  # a single filter gives one result
    assert isinstance(one, dict) and one["cf_ms"] == 0.0 and one["levels"]["total"]["detected"] == 2


def test_the_threshold_is_the_lowest_candidate_within_the_budget():
    """Against an independent count, on a seeded random score: the budget is met at the chosen candidate and not
    at the next lower one, and along the sorted candidates it is never met again once missed (monotone)."""
    rng = np.random.default_rng(7)
    n = 40000
    free = [(_rec(n, None, "test_free"), rng.normal(0.0, 1.0, n)) for _ in range(3)]  # 20 min of free motion
    col = _collision(6000, [(1000, 2.5), (3000, 3.5), (5000, 4.5)])
    scores = {"only": free + [(col[0], col[1] + rng.normal(0.0, 1.0, 6000))]}
    cand = np.unique(np.concatenate([s for _, s in free]))

    def meets(t: float, cf: float) -> bool:
        return evaluate_many([trace(r, s > t) for r, s in free], FS, cf).FA_per_hour_free <= MAX_FA_PER_HOUR_FREE

    for cf in (0.0, 20.0):
        res = detection_at_budget(scores, cf_ms=cf)
        i = int(np.searchsorted(cand, res["threshold"]))
        assert cand[i] == res["threshold"] and res["candidates"] == cand.size
        assert meets(cand[i], cf) and not meets(cand[i - 1], cf)
        assert res["levels"]["total"]["FA_free"] <= 4  # 13.33 per hour of 20 min: at most 4
        ok = [meets(t, cf) for t in cand[np.linspace(0, cand.size - 1, 40).astype(int)]]
        assert ok == sorted(ok)  # False ... False, True ... True


def test_only_never_meets_the_budget():
    """60 s of free motion: 13.33 per hour allows 0.22, i.e. no false alarm. A residual ratio whose free motion
    reaches 5.0 once (3 samples), above every event's 3.0: only the highest candidate, 5.0, meets the budget, and there the
    score raises no alarm anywhere: it ranks like Never."""
    f = _free(6000, [(3000, 3, 5.0)])
    c = _collision(6000, [(1000, 3.0), (3000, 2.0)])
    res = detection_at_budget({"4": [c, f]}, cf_ms=[0.0, 20.0])
    for r in res:
        assert r["threshold"] == 5.0 and r["quantile"] == 1.0 and r["never"]
        tot = r["levels"]["total"]
        assert (tot["detected"], tot["DFn"], tot["FA_free"], tot["FA_collision"]) == (0, 2, 0, 0)
        assert tot["detected_share"] == 0.0 and tot["DD_mean_ms"] is None
    # an infinite free-motion value: the threshold is infinite, and nothing fires
    f_inf = _free(6000, [(3000, 1, np.inf)])
    r = detection_at_budget({"4": [c, f_inf]})
    assert r["threshold"] == np.inf and r["never"]


class _Prob:
    """A detector whose score is a probability stored in the recording's meta (its own decision: p > 0.5)."""

    decision_threshold = 0.5

    def score(self, rec: Recording) -> np.ndarray:
        return rec.meta["p"]


def test_a_detector_and_its_recordings(probabilities):
    recs = {}
    for lv, pairs in probabilities.items():
        recs[lv] = []
        for r, p in pairs:
            r2 = Recording.from_arrays(r.q, fs=FS, label=r.label, meta={**r.meta, "p": p})
            recs[lv].append(r2)
    a = detector_at_budget(_Prob(), recs, cf_ms=[0.0, 20.0])
    b = detection_at_budget(probabilities, cf_ms=[0.0, 20.0])
    assert a == b
    # a sample marked invalid scores -inf: the level-4 free spike of 0.25 is left out, so 0.22 and 0.20 remain:
    # the lowest candidate meeting the budget at no filter is then 0.15 (0.22, 0.20 above: 2 false alarms)
    f4 = recs["4"][1]
    valid = np.ones(f4.n_samples, bool)
    valid[5000:5002] = False
    recs["4"][1] = Recording.from_arrays(f4.q, fs=FS, label=f4.label, valid=valid, meta=f4.meta)
    c = detector_at_budget(_Prob(), recs)
    assert c["threshold"] == pytest.approx(0.15) and c["levels"]["total"]["FA_free"] == 2
    assert c["levels"]["total"]["detected"] == 3  # 0.28, 0.18, 0.21 above 0.15
    with pytest.raises(ConfigError, match="score"):
        detector_at_budget(object(), recs)


def _bad(kind: str):
    c = _collision(600, [(100, 0.3)])
    f = _free(600, [])
    if kind == "nan":
        p = f[1].copy()
        p[7] = np.nan
        return {"4": [c, (f[0], p)]}
    if kind == "shape":
        return {"4": [c, (f[0], f[1][:-1])]}
    if kind == "2d":
        return {"4": [c, (f[0], np.c_[f[1], f[1]])]}
    if kind == "no_free":
        return {"4": [c]}
    if kind == "all_left_out":
        return {"4": [c, (f[0], np.full(600, -np.inf))]}
    if kind == "empty":
        return {}
    if kind == "empty_level":
        return {"4": []}
    if kind == "not_pair":
        return {"4": [c[1]]}
    if kind == "rates":
        r = Recording.from_arrays(np.zeros((600, 2)), fs=200.0, label=np.zeros(600, int), meta={"split": "test_free"})
        return {"4": [c, (r, f[1])]}
    raise AssertionError(kind)


@pytest.mark.parametrize("kind, kwargs, exc, match", [
    ("nan", {}, NonFiniteError, r"NaN at sample 7"),
    ("shape", {}, DimensionError, r"expected a score of shape \(600,\), got \(599,\)"),
    ("2d", {}, DimensionError, r"expected a score of shape \(600,\), got \(600, 2\)"),
    ("no_free", {}, ConfigError, r"at least one collision-free recording"),
    ("all_left_out", {}, ConfigError, r"left out"),
    ("empty", {}, ConfigError, r"at least one level"),
    ("empty_level", {}, ConfigError, r"at least one recording"),
    ("not_pair", {}, ConfigError, r"\(recording, score\) pair"),
    ("rates", {}, TimeAxisError, r"one sampling rate"),
    ("no_free", {"max_fa_per_hour": -1.0}, ConfigError, r"max_fa_per_hour"),
    ("no_free", {"max_fa_per_hour": float("nan")}, ConfigError, r"max_fa_per_hour"),
])
def test_bad_input_raises(kind, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        detection_at_budget(_bad(kind), **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"cf_ms": -5.0}, r"cf_ms: expected a duration >= 0"),
    ({"cf_ms": []}, r"at least one filter"),
    ({"fs": 0.0}, r"fs: expected a positive sampling rate"),
    ({"fs": 1000.0}, r"fs: expected the recordings' rate 100 Hz, got 1000.0"),
])
def test_bad_options_raise(kwargs, match):
    good = {"4": [_collision(600, [(100, 0.3)]), _free(600, [])]}
    exc = TimeAxisError if "fs" in kwargs else ConfigError
    with pytest.raises(exc, match=match):
        detection_at_budget(good, **kwargs)


def test_results_md_shows_the_ceiling_beside_the_operating_points(probabilities):
    """The report's section: per method and filter, detected share, DFn, mean DD, FA per hour and the threshold,
    labelled a ceiling; a method without a score reads n/a; every other section is as without it."""
    from studies.report import render_markdown
    from vsadyn.metrics import build_results
    from vsadyn.metrics.grid import method_rows

    dec = {lv: [trace(r, p > 0.5) for r, p in pairs] for lv, pairs in probabilities.items()}
    never = {lv: [trace(r, np.zeros(r.n_samples, bool)) for r, _ in pairs] for lv, pairs in probabilities.items()}
    rows = method_rows("Mine", dec, FS, [0.0, 20.0]) + method_rows("Never", never, FS, [0.0, 20.0])
    methods = {"Mine": {"kind": "learned"}, "Never": {"kind": "reference"}}
    plain = build_results({"fs": FS}, methods, rows)
    at = detection_at_budget(probabilities, cf_ms=[0.0, 20.0])
    res = build_results({"fs": FS}, methods, rows, detection_at_budget={
        "ceiling": True, "note": CEILING_NOTE, "max_fa_per_hour": MAX_FA_PER_HOUR_FREE, "cf_ms": [0.0, 20.0],
        "seed": 0, "methods": {"Mine": at, "Never": None}})
    md = render_markdown(res, main_cf=(0.0,))
    title = "## Detection at the false-alarm budget (a ceiling: threshold chosen on the test free motion)"
    assert title in md and "A ceiling, not a result" in md
    section = md.split(title)[1].split("\n## ")[0]
    assert md.index("## Operating points (causal filter)") < md.index(title)
    assert "| Mine | learned | 0 | 50.0 % | 2/4 | 30.0 | 12.0 | 0.2 | 99.9950 % |" in section
    assert "| Mine | learned | 20 | 100.0 % | 0/4 | 40.0 | 12.0 | 0.01 | 99.9900 % |" in section
    assert "| Never | reference | n/a | n/a |" in section
    assert md.replace(title + section + "\n", "") == render_markdown(plain, main_cf=(0.0,))


def test_a_stream_chooses_its_threshold_on_its_own_false_alarms():
    """``choose_on="all"``: one 360 s stream (0.1 h) with its free motion between the events, as a real robot logs.

    Events at 0.28, 0.18, 0.12; spikes outside every window of 0.5 (2 samples), 0.22 and 0.15 (1 sample each). The
    budget, 10 per hour of the stream, allows 1 false alarm: above 0.15 two spikes fire (20 per hour), above 0.22
    one (10 per hour): the threshold is 0.22, and only the 0.28 event is detected, 3 samples (30 ms) after its onset.
    """
    rec, p = _collision(36000, [(1000, 0.28), (3000, 0.18), (20000, 0.12)],
                        spikes=[(10000, 2, 0.5), (15000, 1, 0.22), (25000, 1, 0.15)])
    rec.meta["split"] = "eval"
    with pytest.raises(ConfigError, match="collision-free recording"):
        detection_at_budget({"real": [(rec, p)]}, max_fa_per_hour=10.0)
    r0, r20 = detection_at_budget({"real": [(rec, p)]}, cf_ms=[0.0, 20.0], max_fa_per_hour=10.0, choose_on="all")
    # the stream's distinct values: 0.01, 0.12, 0.15, 0.18, 0.22, 0.28, 0.5
    assert r0["candidates"] == 7 and r0["free_samples"] == 36000 and r0["choose_on"] == "all"
    assert r0["fa_key"] == "FA_per_hour" and r0["threshold"] == pytest.approx(0.22) and r0["ceiling"]
    lv = r0["levels"]["real"]
    assert (lv["events"], lv["detected"], lv["DFn"], lv["FA_collision"]) == (3, 1, 2, 1)
    assert lv["FA_per_hour"] == pytest.approx(10.0) and lv["DD_mean_ms"] == pytest.approx(30.0)
    # 20 ms holds 2 samples: the 1-sample spikes never fire, the 2-sample one does: 0.01 keeps 1 false alarm
    assert r20["threshold"] == pytest.approx(BASE) and r20["levels"]["real"]["detected"] == 3
    assert r20["levels"]["real"]["FA_collision"] == 1
    with pytest.raises(ConfigError, match="choose_on"):
        detection_at_budget({"real": [(rec, p)]}, choose_on="stream")
