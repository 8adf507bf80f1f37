"""The common evaluation on hand-made label/decision sequences and against naive loops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsadyn.reference import oracle_decision
from vsadyn.metrics import (
    CF_MODES,
    STRENGTH_EDGES,
    Evaluation,
    detection_by_strength,
    event_peaks,
    cf_samples,
    continuous_filter,
    dd_vs_oracle,
    estimate_noise_std,
    evaluate,
    events_from_labels,
    fp_per_hour,
    operating_point,
    oracle_detection_times,
)
from vsadyn.metrics.evaluation import evaluate_many, evaluate_sweep
from vsadyn.errors import ConfigError, DimensionError, NonFiniteError, SignalError, TimeAxisError

FS = 1000.0  # 1 sample = 1 ms


def seq(s: str) -> np.ndarray:
    """'0011100' -> bool array (spaces ignored)."""
    return np.array([c == "1" for c in s.replace(" ", "")], dtype=bool)


# ----------------------------------------------------------------------------- naive references
def naive_causal(x: np.ndarray, n: int) -> np.ndarray:
    y = np.zeros_like(x)
    for k in range(len(x)):
        y[k] = x[k] if n <= 1 else (k >= n - 1 and all(x[k - n + 1:k + 1]))
    return y


def naive_paper(x: np.ndarray, n: int) -> np.ndarray:
    y = x.copy()
    k = 0
    while k < len(x):
        if x[k]:
            j = k
            while j < len(x) and x[j]:
                j += 1
            if j - k < n:
                y[k:j] = False
            k = j
        else:
            k += 1
    return y


def naive_eval(label: np.ndarray, y: np.ndarray, free: bool) -> tuple[list, int]:
    """Per-event DD in samples (None = DF) and FP count by a sample loop over a filtered decision."""
    dds, fps = [], 0
    k = 0
    while k < len(label):
        if label[k] and (k == 0 or not label[k - 1]):
            j = k
            dd = None
            while j < len(label) and label[j]:
                if dd is None and y[j]:
                    dd = j - k
                j += 1
            dds.append(dd)
            k = j
        else:
            k += 1
    for k in range(len(y)):
        if y[k] and (k == 0 or not y[k - 1]) and (free or not label[k]):
            fps += 1
    return dds, fps


def naive_alarms(label: np.ndarray, y: np.ndarray, free: bool, reset: int, pre: int, release: int,
                 contact: np.ndarray | None = None) -> tuple[list, int, int, int]:
    """Alarms by a sample loop over a filtered decision: per-event DD from the onset (None = DF), alarms,
    false alarms and release alarms. Windows open at the contact start (or ``pre`` samples early)."""
    alarms, allowed = [], -10**9
    for k in range(len(y)):
        if y[k] and k >= allowed:
            alarms.append(k)
            allowed = k + reset
    events = []
    k = 0
    while k < len(label):
        if label[k] and (k == 0 or not label[k - 1]):
            j = k
            while j < len(label) and label[j]:
                j += 1
            events.append([k, j])
            k = j
        else:
            k += 1
    prev_end = 0
    for ev in events:
        on = ev[0]
        w = on - pre
        if contact is not None and contact[on]:
            w = on
            while w > 0 and contact[w - 1]:
                w -= 1
        ev.append(min(max(w, prev_end), on))
        prev_end = ev[1]
    dds = []
    for on, off, w in events:
        first = next((a for a in alarms if w <= a < off), None)
        dds.append(None if first is None else first - on)
    fa = rel = 0
    for a in alarms:
        if free:
            fa += 1
            continue
        if any(w <= a < off for on, off, w in events):
            continue
        # a release alarm: after the end of the last event whose window opened before it, within the tolerance
        last = [ev for ev in events if ev[2] <= a]
        if last and a < last[-1][1] + release:
            rel += 1
        else:
            fa += 1
    return dds, len(alarms), fa, rel


# ----------------------------------------------------------------------------- events
def test_events_from_labels_runs_with_exclusive_end():
    on, off = events_from_labels(seq("0110 0011 1"))
    assert on.tolist() == [1, 6] and off.tolist() == [3, 9]
    on, off = events_from_labels(seq("1"))
    assert on.tolist() == [0] and off.tolist() == [1]
    on, off = events_from_labels(np.zeros(0))
    assert on.size == 0 and off.size == 0


# ----------------------------------------------------------------------------- filter
def test_cf_samples_rounds_up_to_cover_the_duration():
    assert cf_samples(0, 1000) == 0
    assert cf_samples(15, 1000) == 15
    assert cf_samples(15, 100) == 2  # 1.5 samples -> at least 15 ms of positives
    assert cf_samples(20, 100) == 2
    assert cf_samples(3.0000000001, 1000) == 3


def test_continuous_filter_hand_made():
    x = seq("0111 0110 1111 1")
    assert continuous_filter(x, 0).tolist() == x.tolist()
    assert continuous_filter(x, 1, "paper").tolist() == x.tolist()
    assert continuous_filter(x, 3).astype(int).tolist() == seq("0001 0000 0011 1").astype(int).tolist()
    assert continuous_filter(x, 3, "paper").astype(int).tolist() == seq("0111 0000 1111 1").astype(int).tolist()


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n", [0, 1, 2, 5, 15])
def test_continuous_filter_matches_naive_loops(seed, n):
    rng = np.random.default_rng(seed)
    x = rng.random(600) < rng.uniform(0.3, 0.9)
    assert np.array_equal(continuous_filter(x, n, "causal"), naive_causal(x, n))
    assert np.array_equal(continuous_filter(x, n, "paper"), naive_paper(x, n))


def test_causal_filter_is_causal_and_paper_mode_is_not():
    rng = np.random.default_rng(3)
    x = rng.random(400) < 0.7
    k = 200
    x2 = x.copy()
    x2[k + 1:] = ~x2[k + 1:]
    n = 6
    assert np.array_equal(continuous_filter(x, n)[:k + 1], continuous_filter(x2, n)[:k + 1])
    # the paper mode's decision at k depends on later samples: a run that reaches past k
    x3 = np.zeros(50, bool)
    x3[10:13] = True
    x4 = x3.copy()
    x4[13:20] = True
    assert not continuous_filter(x3, 5, "paper")[10] and continuous_filter(x4, 5, "paper")[10]


# ----------------------------------------------------------------------------- DD and DF
def test_detection_at_onset_has_zero_delay():
    label = seq("0000 1111 1000")
    dec = seq("0000 1000 0000")
    ev = evaluate(label, dec, FS)
    assert ev.events == 1 and ev.DFn == 0 and ev.dd_ms.tolist() == [0.0]
    assert ev.fp_collision == 0


def test_causal_filter_adds_n_minus_one_samples_of_delay():
    label = np.zeros(100, bool)
    label[20:80] = True
    dec = np.zeros(100, bool)
    dec[23:70] = True
    for cf in (0, 1, 5, 15):
        ev = evaluate(label, dec, FS, cf_ms=cf)
        assert ev.dd_ms.tolist() == [3.0 + max(cf - 1, 0)]
        assert evaluate(label, dec, FS, cf_ms=cf, cf_mode="paper").dd_ms.tolist() == [3.0]
    # at 100 Hz a sample is 10 ms
    assert evaluate(label, dec, 100.0, cf_ms=15).dd_ms.tolist() == [40.0]


def test_positive_run_that_began_before_onset():
    label = seq("0000 0111 1100 00")
    dec = seq("0011 1111 0000 00")
    # the paper: detected at the onset (DD 0), and the run that started outside the event is a false positive
    ev = evaluate(label, dec, FS, cf_mode="paper")
    assert ev.DFn == 0 and ev.dd_ms.tolist() == [0.0]
    assert ev.fp_collision == 1
    # the robot: the alarm at sample 2 lies in the window that opens 50 ms before the onset: an early detection
    rob = evaluate(label, dec, FS)
    assert rob.DFn == 0 and rob.dd_ms.tolist() == [-3.0] and rob.early == 1
    assert rob.fa_collision == 0 and rob.alarms_collision == 1
    assert rob.fp_collision == 1  # the paper's rising-edge count stays beside the alarms
    # with the physical contact start at sample 4 the alarm at 2 came before any contact: a false alarm that
    # holds for the reset time, so the event is missed
    contact = seq("0000 1111 1110 00")
    phys = evaluate(label, dec, FS, contact=contact)
    assert phys.DFn == 1 and phys.fa_collision == 1
    # with a causal 3-sample filter the first positive is sample 4: the contact's start, 1 ms early
    ev3 = evaluate(label, dec, FS, cf_ms=3, contact=contact)
    assert ev3.dd_ms.tolist() == [-1.0] and ev3.fa_collision == 0


def test_event_at_the_end_of_the_file():
    label = seq("0000 0001 111")
    det = evaluate(label, seq("0000 0000 011"), FS)
    assert det.events == 1 and det.DFn == 0 and det.dd_ms.tolist() == [2.0]
    miss = evaluate(label, seq("0000 0000 000"), FS)
    assert miss.DFn == 1 and miss.DD_mean_ms is None and math.isnan(miss.dd_all_ms[0])
    # a causal filter longer than what is left of the file fails it
    assert evaluate(label, seq("0000 0001 111"), FS, cf_ms=5).DFn == 1


def test_filter_longer_than_an_event():
    label = np.zeros(60, bool)
    label[10:15] = True  # a 5 ms event
    inside = label.copy()  # positive exactly during the event
    assert evaluate(label, inside, FS, cf_ms=10).DFn == 1
    assert evaluate(label, inside, FS, cf_ms=10, cf_mode="paper").DFn == 1
    longer = np.zeros(60, bool)
    longer[10:25] = True  # positive from the onset for 15 ms, past the event's end
    causal = evaluate(label, longer, FS, cf_ms=10)
    paper = evaluate(label, longer, FS, cf_ms=10, cf_mode="paper")
    assert causal.DFn == 1  # the causal filter rises at sample 19, after the event
    assert causal.fp_collision == 1  # ... and that rise is outside every event
    assert paper.DFn == 0 and paper.dd_ms.tolist() == [0.0] and paper.fp_collision == 0


def test_causal_and_paper_mode_on_the_same_input():
    label = np.zeros(200, bool)
    label[50:120] = True
    dec = np.zeros(200, bool)
    dec[55:58] = True  # short blip: removed by both at 5 ms
    dec[60:100] = True  # long run from 10 ms after onset
    dec[150:152] = True  # short FP, removed by both
    dec[160:170] = True  # long FP, kept by both
    c = evaluate(label, dec, FS, cf_ms=5)
    p = evaluate(label, dec, FS, cf_ms=5, cf_mode="paper")
    assert c.dd_ms.tolist() == [14.0] and p.dd_ms.tolist() == [10.0]
    assert c.fp_collision == p.fp_collision == 1
    raw = evaluate(label, dec, FS)
    assert raw.dd_ms.tolist() == [5.0] and raw.fp_collision == 2


def test_false_positive_runs_count_once_and_merge_gap():
    label = np.zeros(100, bool)
    dec = np.zeros(100, bool)
    dec[10:30] = True  # one long run: one FP
    dec[40:42] = True
    dec[44:46] = True  # two runs 2 samples apart
    ev = evaluate(label, dec, FS, free=True)
    assert ev.fp_free == 3 and ev.fp_collision == 0 and ev.events == 0
    assert evaluate(label, dec, FS, free=True, merge_ms=3).fp_free == 2
    assert evaluate(label, dec, FS, free=True, merge_ms=2).fp_free == 3  # a gap of 2 is not < 2
    assert evaluate(None, dec, FS, free=True).fp_free == 3
    # the same decision in a collision recording counts FPs apart from the free count
    assert evaluate(label, dec, FS).fp_collision == 3 and evaluate(label, dec, FS).fp_free == 0


def test_run_that_starts_in_an_event_and_outlasts_it_is_not_a_false_positive():
    label = seq("0011 1000 0000")
    dec = seq("0001 1111 1100")
    ev = evaluate(label, dec, FS)
    assert ev.fp_collision == 0 and ev.dd_ms.tolist() == [1.0]


def test_positive_at_sample_zero_is_a_rising_edge():
    assert evaluate(None, seq("1100 0100"), FS, free=True).fp_free == 2


def test_empty_inputs():
    ev = evaluate(np.zeros(0), np.zeros(0, bool), FS)
    assert (ev.events, ev.DFn, ev.fp_free, ev.fp_collision) == (0, 0, 0, 0)
    assert ev.DD_mean_ms is None and ev.DD_p95_ms is None and ev.collision_s == 0.0
    assert ev.FP_per_hour_collision is None and ev.FP_per_hour_free is None
    assert continuous_filter(np.zeros(0, bool), 5).shape == (0,)
    m = Evaluation.merge([])
    assert m.events == 0 and m.DD_mean_ms is None
    assert evaluate_many([], FS, cf_ms=15).cf_ms == 15.0
    d = ev.as_dict()
    assert d["DD_mean_ms"] is None and d["events"] == 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("cf_ms", [0, 3, 15])
@pytest.mark.parametrize("mode", CF_MODES)
def test_evaluate_matches_a_sample_loop(seed, cf_ms, mode):
    rng = np.random.default_rng(seed)
    n = 3000
    label = np.zeros(n, bool)
    for o in rng.integers(0, n - 10, 12):
        label[o:o + rng.integers(3, 80)] = True
    dec = (rng.random(n) < 0.08) | (label & (rng.random(n) < 0.6))
    dec = naive_paper(dec, 2) | (rng.random(n) < 0.02)
    y = naive_causal(dec, cf_ms) if mode == "causal" else naive_paper(dec, cf_ms)
    _, fps = naive_eval(label, y, free=False)
    if mode == "paper":
        dds, _ = naive_eval(label, y, free=False)
    else:  # alarms with a 40-sample reset, windows 20 samples before the onset (or from the contact), release 30
        contact = label.copy()
        for o in np.flatnonzero(np.diff(np.r_[0, label.astype(int)]) == 1):
            contact[max(0, o - int(rng.integers(0, 15))):o] = True
        use = contact if seed % 2 else None
        dds, n_alarms, fa, rel = naive_alarms(label, y, False, 40, 20, 30, use)
        ev = evaluate(label, dec, FS, cf_ms, mode, contact=use, reset_s=0.04, pre_onset_ms=20, release_ms=30)
        assert (ev.alarms_collision, ev.fa_collision, ev.release_alarms) == (n_alarms, fa, rel)
    ev = evaluate(label, dec, FS, cf_ms, mode, contact=use, reset_s=0.04, pre_onset_ms=20, release_ms=30) \
        if mode == "causal" else evaluate(label, dec, FS, cf_ms, mode)
    assert ev.events == len(dds)
    assert ev.DFn == sum(d is None for d in dds)
    assert ev.dd_ms.tolist() == [float(d) for d in dds if d is not None]
    assert ev.fp_collision == fps
    free_dec = dec & ~label
    _, fps_free = naive_eval(np.zeros(n, bool), naive_causal(free_dec, cf_ms) if mode == "causal"
                             else naive_paper(free_dec, cf_ms), free=True)
    assert evaluate(None, free_dec, FS, cf_ms, mode, free=True).fp_free == fps_free


def test_sweep_equals_single_evaluations():
    rng = np.random.default_rng(7)
    label = np.zeros(2000, bool)
    label[300:400] = label[900:950] = label[1500:1700] = True
    dec = rng.random(2000) < 0.3
    sw = evaluate_sweep(label, dec, FS, range(0, 21), CF_MODES)
    assert len(sw) == 42
    for (cf, mode), ev in sw.items():
        one = evaluate(label, dec, FS, cf, mode)
        assert one.as_dict() == ev.as_dict()
        assert np.array_equal(one.dd_all_ms, ev.dd_all_ms, equal_nan=True)


def test_statistics_and_merge():
    label = np.zeros(1000, bool)
    onsets = [100, 300, 500, 700]
    for o in onsets:
        label[o:o + 50] = True
    dec = np.zeros(1000, bool)
    for o, d in zip(onsets, [2, 4, 10]):  # the fourth event is missed
        dec[o + d:o + 30] = True
    ev = evaluate(label, dec, FS, reset_s=0.05)
    assert ev.DFn == 1 and ev.DD_mean_ms == pytest.approx(16 / 3)
    assert ev.DD_median_ms == 4.0 and ev.DD_max_ms == 10.0
    assert ev.DD_p95_ms == pytest.approx(np.percentile([2, 4, 10], 95))
    free = evaluate(None, seq("0110 0000 1"), FS, free=True, reset_s=0.05)
    both = Evaluation.merge([ev, free])
    assert both.events == 4 and both.DFn == 1 and both.fp_free == 2 and both.fp_collision == 0
    assert both.free_s == pytest.approx(0.009) and both.collision_s == pytest.approx(1.0)
    assert both.dd_all_ms.shape == (4,)
    with pytest.raises(ConfigError, match="one filter setting"):
        Evaluation.merge([ev, evaluate(label, dec, FS, cf_ms=5)])
    many = evaluate_many([(label, dec, False), (None, seq("0110 0000 1"), True)], FS, reset_s=0.05)
    assert many.as_dict() == both.as_dict()
    # the delays with the miss in them: 3 of 4 within 10 ms, the median is the second delay, p95 is the miss
    assert ev.within(1.0) == 0.0 and ev.within(2.0) == 0.25 and ev.within(10.0) == 0.75
    assert ev.dd_quantile_all(50) == 4.0 and ev.dd_quantile_all(95) is None


def test_fp_per_hour():
    assert fp_per_hour(10, 45 * 60) == pytest.approx(10 / 0.75)
    assert fp_per_hour(3, 0) is None
    ev = evaluate(None, seq("1010"), 1.0, free=True)  # 4 s, 2 FPs
    assert ev.FP_per_hour_free == pytest.approx(1800.0)
    with pytest.raises(TimeAxisError):
        fp_per_hour(1, -1.0)


# ----------------------------------------------------------------------------- bad input
BAD = [
    (dict(label=np.zeros(5), decision=np.zeros(4)), DimensionError, r"decision|label: expected shape \(4,\)"),
    (dict(label=np.zeros((5, 1)), decision=np.zeros(5)), DimensionError, r"label: expected shape \(5,\)"),
    (dict(label=np.zeros(5), decision=np.zeros((5, 2))), DimensionError, r"decision: expected shape \(N,\)"),
    (dict(label=np.zeros(3), decision=np.array([0, np.nan, 1])), NonFiniteError, "decision: expected finite"),
    (dict(label=np.array([0, 2, 0]), decision=np.zeros(3)), SignalError, "label: expected values 0 or 1"),
    (dict(label=np.zeros(3), decision=np.array([0.0, 0.5, 1.0])), SignalError, "decision: expected values 0 or 1"),
    (dict(label=np.zeros(3), decision=np.array(["a", "b", "c"])), SignalError, "boolean or 0/1"),
    (dict(label=np.zeros(3), decision=np.zeros(3), fs=0.0), TimeAxisError, "fs: expected a positive"),
    (dict(label=np.zeros(3), decision=np.zeros(3), fs=float("nan")), TimeAxisError, "fs: expected a positive"),
    (dict(label=np.zeros(3), decision=np.zeros(3), cf_ms=-1), ConfigError, r"cf_ms: expected a duration >= 0"),
    (dict(label=np.zeros(3), decision=np.zeros(3), cf_mode="acausal"), ConfigError, "cf_mode: expected one of"),
    (dict(label=np.zeros(3), decision=np.zeros(3), merge_ms=float("inf")), ConfigError, "merge_ms"),
    (dict(label=np.array([0, 1, 0]), decision=np.zeros(3), free=True), SignalError, "no collision event"),
    (dict(label=None, decision=np.zeros(3)), SignalError, "label: expected a 0/1 array"),
]


@pytest.mark.parametrize("kwargs, exc, match", BAD)
def test_bad_input_is_rejected_with_a_clear_message(kwargs, exc, match):
    kw = dict(fs=FS)
    kw.update(kwargs)
    with pytest.raises(exc, match=match):
        evaluate(**kw)


def test_continuous_filter_bad_input():
    with pytest.raises(ConfigError, match="n_samples: expected an integer"):
        continuous_filter(np.zeros(3, bool), 2.5)
    with pytest.raises(ConfigError, match="cf_mode"):
        continuous_filter(np.zeros(3, bool), 2, "both")


# ----------------------------------------------------------------------------- oracle
def test_oracle_three_sigma_on_any_joint():
    tau_ext = np.zeros((10, 2))
    tau_ext[3, 0] = 0.31  # > 3 * 0.1
    tau_ext[5, 1] = -0.61  # > 3 * 0.2 in magnitude
    tau_ext[7, 1] = 0.59  # below
    dec = oracle_decision(tau_ext, [0.1, 0.2])
    assert np.flatnonzero(dec).tolist() == [3, 5]
    assert np.flatnonzero(oracle_decision(tau_ext, 0.1, k=2.0)).tolist() == [3, 5, 7]
    label = np.zeros(10, bool)
    label[2:6] = True
    assert oracle_detection_times(label, tau_ext, [0.1, 0.2], FS).tolist() == [1.0]
    with pytest.raises(DimensionError, match=r"noise_std: expected shape \(2,\)"):
        oracle_decision(tau_ext, [0.1, 0.2, 0.3])
    with pytest.raises(NonFiniteError, match="noise_std"):
        oracle_decision(tau_ext, [0.1, 0.0])


def test_noise_std_from_differences_recovers_white_noise_on_a_slow_signal():
    rng = np.random.default_rng(11)
    t = np.arange(20000) / FS
    sigma = np.array([0.05, 0.2])
    slow = np.column_stack([2 * np.sin(2 * np.pi * 0.5 * t), np.cos(2 * np.pi * 0.3 * t)])
    x = slow + rng.normal(0, sigma, (t.size, 2))
    assert estimate_noise_std(x) == pytest.approx(sigma, rel=0.05)


def test_dd_versus_oracle():
    label = np.zeros(300, bool)
    label[10:60] = label[100:160] = label[200:260] = True
    oracle = np.zeros(300, bool)
    oracle[12:60] = oracle[102:160] = oracle[204:260] = True
    det = np.zeros(300, bool)
    det[20:40] = det[110:130] = True  # third event missed
    o, m = evaluate(label, oracle, FS, reset_s=0.02), evaluate(label, det, FS, reset_s=0.02)
    cmp = dd_vs_oracle(m, o)
    assert cmp["shared"] == 2 and cmp["ratio"] == pytest.approx(10 / 2)
    assert cmp["excess_mean_ms"] == pytest.approx(8.0)
    with pytest.raises(DimensionError, match="same events"):
        dd_vs_oracle(m, evaluate(label[:100], oracle[:100], FS))


# ----------------------------------------------------------------------------- operating point
def _rows(method, fps, dfn=0, level="total"):
    return [{"method": method, "level": level, "cf_ms": float(c), "cf_mode": "causal", "events": 516,
             "DFn": dfn + c // 10, "DD_mean_ms": 5.0 + c, "DD_median_ms": 4.0 + c, "DD_p95_ms": 9.0 + c,
             "DD_max_ms": 20.0 + c, "FPn_free": f} for c, f in enumerate(fps)]


def test_operating_point_is_the_shortest_filter_meeting_the_fp_budget():
    rows = _rows("MAD-CNN", [300, 100, 40, 12, 10, 8, 3] + [0] * 14) + _rows("MNN", [900] * 21)
    rows += [dict(r, cf_mode="paper", FPn_free=0) for r in _rows("MNN", [0] * 21)]  # never used
    paper = {"max_fp": 10, "fp_key": "FPn_free"}  # the paper's count as the budget
    op = operating_point(rows, "MAD-CNN", **paper)
    assert op["reached"] and op["cf_ms"] == 4.0 and op["FPn_free"] == 10 and op["DD_mean_ms"] == 9.0
    assert op["DFn"] == 0 and op["events"] == 516
    op = operating_point(rows, "MAD-CNN", max_fp=2, fp_key="FPn_free")
    assert op["cf_ms"] == 7.0
    nr = operating_point(rows, "MNN", **paper)
    assert not nr["reached"] and nr["cf_ms"] is None and nr["DD_mean_ms"] is None
    assert not operating_point(rows, "MAD-CNN", max_fp=0, fp_key="FPn_free", cf_max_ms=6)["reached"]
    with pytest.raises(ConfigError, match="lack the field"):
        operating_point(rows, "MAD-CNN", fp_key="FP_per_hour_collision")


# ----------------------------------------------------------------------------- collision strength
def test_event_peaks_take_the_largest_magnitude_inside_each_event_only():
    lab = np.zeros(40, int)
    lab[5:10] = 1
    lab[20:23] = 1
    lab[38:] = 1  # an event still running at the end
    sig = np.zeros((40, 2))
    sig[7, 0] = -3.0  # negative: magnitude counts
    sig[8, 1] = 2.0
    sig[15, :] = 99.0  # between events: never counts
    sig[21, 1] = 0.5
    sig[39, 0] = 1.25
    sig[0, 0] = np.nan  # outside every event: ignored
    assert event_peaks(lab, sig).tolist() == [3.0, 0.5, 1.25]
    assert event_peaks(lab, np.abs(sig[:, 1])).tolist() == [2.0, 0.5, 0.0]
    assert event_peaks(np.zeros(5), np.ones((5, 2))).shape == (0,)


def test_event_peaks_bad_input():
    with pytest.raises(DimensionError, match=r"signal: expected shape \(4,\)"):
        event_peaks(np.ones(4), np.ones((5, 2)))
    sig = np.ones(4)
    sig[1] = np.inf
    with pytest.raises(NonFiniteError, match="inside the events"):
        event_peaks(np.ones(4), sig)


def test_detection_by_strength_counts_agree_with_a_loop():
    rng = np.random.default_rng(3)
    peaks = rng.uniform(0.0, 6.0, 300)
    det = rng.random(300) < peaks / 6.0
    bands = detection_by_strength(det, peaks)
    assert [b["lo"] for b in bands] == list(STRENGTH_EDGES[:-1])
    assert bands[-1]["hi"] is None
    assert sum(b["events"] for b in bands) == 300
    assert sum(b["detected"] for b in bands) == int(det.sum())
    for b in bands:
        hi = math.inf if b["hi"] is None else b["hi"]
        n = sum(1 for p in peaks if b["lo"] <= p < hi)
        k = sum(1 for p, d in zip(peaks, det) if d and b["lo"] <= p < hi)
        assert (b["events"], b["detected"]) == (n, k)
    # a band edge belongs to the band above it
    assert [b["events"] for b in detection_by_strength([True, False], [1.0, 2.0], (0.0, 1.0, 2.0, 3.0))] == [0, 1, 1]


def test_detection_by_strength_bad_input():
    with pytest.raises(DimensionError, match="one per event"):
        detection_by_strength([True, False], [1.0])
    with pytest.raises(NonFiniteError):
        detection_by_strength([True], [np.nan])
    with pytest.raises(ConfigError, match="increasing"):
        detection_by_strength([True], [1.0], (0.0, 0.0, 1.0))
