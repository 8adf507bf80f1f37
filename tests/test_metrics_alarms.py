"""The robot's evaluation: alarms with a reset, event windows, release alarms, delays with misses.

Hand-computed cases at 1 kHz and at 100 Hz, and the invariants of the
definitions on random labels and decisions (hypothesis).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsadyn.metrics import (
    alarm_starts,
    continuous_filter,
    evaluate,
    event_windows,
    filtered_runs,
    runs_from_decision,
)
from vsadyn.errors import ConfigError


def mask(n: int, *runs: tuple[int, int]) -> np.ndarray:
    out = np.zeros(n, bool)
    for a, b in runs:
        out[a:b] = True
    return out


# ----------------------------------------------------------------------------- alarms
def test_alarm_starts_hand_made():
    # reset of 10 samples: a run of 25 raises alarms at 0, 10, 20; a run inside a hold raises none
    s, e = runs_from_decision(mask(60, (0, 25), (27, 29), (35, 36), (44, 46)))
    assert alarm_starts(s, e, 10).tolist() == [0, 10, 20, 35, 45]
    assert alarm_starts(s, e, 1).tolist() == list(range(25)) + [27, 28, 35, 44, 45]
    assert alarm_starts(np.zeros(0), np.zeros(0), 10).size == 0
    with pytest.raises(ConfigError, match="reset"):
        alarm_starts(s, e, 0)


def test_always_on_pays_one_alarm_per_reset_and_latching_buys_nothing():
    n = 3500  # 3.5 s at 1 kHz, collision-free
    on = evaluate(None, np.ones(n, bool), 1000.0, free=True)
    assert on.alarms_free == on.fa_free == 4  # at 0, 1, 2 and 3 s
    assert on.FA_per_hour_free == pytest.approx(4 / 3.5 * 3600)
    latched = evaluate(None, mask(n, (500, n)), 1000.0, free=True)  # on for good after its first positive
    assert latched.alarms_free == 3  # at 0.5, 1.5, 2.5 s
    assert evaluate(None, np.zeros(n, bool), 1000.0, free=True).alarms_free == 0


def test_reset_hold_and_release_alarms_at_1khz():
    n = 4000
    label = mask(n, (1000, 1100))  # one event, 100 ms
    # detected 5 ms after the onset; a blip 150 ms after the end (release); one 1 s later (false)
    dec = mask(n, (1005, 1010), (1250, 1260), (2500, 2510))
    ev = evaluate(label, dec, 1000.0, reset_s=0.2)
    assert ev.DFn == 0 and ev.dd_ms.tolist() == [5.0]
    assert (ev.alarms_collision, ev.release_alarms, ev.fa_collision) == (3, 1, 1)
    # with the default 1 s reset the blip at 1250 falls inside the first alarm's hold: no alarm at all
    ev1 = evaluate(label, dec, 1000.0)
    assert (ev1.alarms_collision, ev1.release_alarms, ev1.fa_collision) == (2, 0, 1)
    # a false alarm just before the event is held through it: the event is missed
    early_fp = mask(n, (700, 705), (1005, 1010))
    miss = evaluate(label, early_fp, 1000.0)
    assert miss.DFn == 1 and miss.fa_collision == 1 and miss.dd_quantile_all(50) is None


def test_early_detection_inside_the_window_at_100hz():
    fs = 100.0  # 1 sample = 10 ms
    label = mask(400, (100, 110))
    # positive at sample 96: 40 ms before the onset, within the default 50 ms pre-onset window
    early = evaluate(label, mask(400, (96, 99)), fs)
    assert early.DFn == 0 and early.dd_ms.tolist() == [-40.0] and early.early == 1
    assert early.fa_collision == 0 and early.within(5.0) == 1.0
    # at sample 94 (60 ms early) it is outside the window: a false alarm, and the hold swallows the event
    late = evaluate(label, mask(400, (94, 99), (102, 104)), fs)
    assert late.DFn == 1 and late.fa_collision == 1
    # release at 100 Hz: the tolerance is 300 ms = 30 samples after the end (sample 110)
    rel = evaluate(label, mask(400, (101, 102), (125, 126), (145, 146)), fs, reset_s=0.1)
    assert rel.dd_ms.tolist() == [10.0] and (rel.release_alarms, rel.fa_collision) == (1, 1)


def test_windows_open_at_the_contact_start_and_never_before_the_previous_event():
    label = mask(300, (100, 120), (150, 170))
    contact = mask(300, (90, 125), (130, 175))
    w0 = event_windows(*runs_from_decision(label), contact, 1000.0)
    assert w0.tolist() == [90, 130]
    # without a contact signal: 50 ms before the onset, clamped at the previous event's end
    assert event_windows(*runs_from_decision(label), None, 1000.0).tolist() == [50, 120]
    # an alarm between the contact start and the label onset is an early detection, not a false alarm
    ev = evaluate(label, mask(300, (95, 97)), 1000.0, contact=contact, reset_s=0.02)
    assert ev.dd_all_ms[0] == -5.0 and ev.fa_collision == 0


def test_delay_quantiles_count_misses_as_infinite():
    fs = 1000.0
    label = np.zeros(20000, bool)
    onsets = [1000 + 3000 * i for i in range(5)]
    for o in onsets:
        label[o:o + 200] = True
    dec = np.zeros(20000, bool)
    for o, d in zip(onsets[:3], (3, 8, 30)):  # two events missed
        dec[o + d:o + d + 20] = True
    ev = evaluate(label, dec, fs)
    assert ev.DFn == 2 and ev.DD_mean_ms == pytest.approx(41 / 3)  # the mean over detected events flatters
    assert ev.dd_quantile_all(50) == 30.0  # the 3rd of 5 sorted delays [3, 8, 30, inf, inf]
    assert ev.dd_quantile_all(95) is None  # falls on a miss
    assert [ev.within(x) for x in (5, 10, 20, 50)] == [0.2, 0.4, 0.4, 0.6]
    d = ev.as_dict()
    assert d["DD_p50_all_ms"] == 30.0 and d["DD_p95_all_ms"] is None and d["within_10ms"] == 0.4
    # the paper's rows carry no alarm fields
    assert evaluate(label, dec, fs, cf_mode="paper").as_dict()["FA_per_hour"] is None


# ----------------------------------------------------------------------------- invariants
@st.composite
def cases(draw):
    """A random label (events with gaps), a raw score, a threshold, a filter, a reset, and a rate."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    fs = draw(st.sampled_from([100.0, 1000.0]))
    n = int(draw(st.integers(200, 3000)))
    label = np.zeros(n, bool)
    k = int(rng.integers(0, 50))
    while k < n:
        k += int(rng.integers(20, 400))
        d = int(rng.integers(1, 80))
        label[k:k + d] = True
        k += d
    score = rng.random(n) + 0.8 * label * rng.random(n)
    return {"label": label, "score": score, "fs": fs, "thr": draw(st.floats(0.3, 1.2)),
            "cf": draw(st.sampled_from([0.0, 2.0, 5.0, 15.0, 30.0])), "reset_s": draw(st.sampled_from([0.01, 0.1, 1.0])),
            "contact": draw(st.booleans())}


SET = settings(max_examples=60, deadline=None, derandomize=True)


def _ev(c, dec, cf=None, mode="causal"):
    contact = c["label"] | np.roll(c["label"], -3) if c["contact"] else None
    return evaluate(c["label"], dec, c["fs"], c["cf"] if cf is None else cf, mode, contact=contact,
                    reset_s=c["reset_s"])


@SET
@given(c=cases())
def test_detected_plus_failed_is_events(c):
    for mode in ("causal", "paper"):
        ev = _ev(c, c["score"] > c["thr"], mode=mode)
        assert np.count_nonzero(ev.detected) + ev.DFn == ev.events == runs_from_decision(c["label"])[0].size


@SET
@given(c=cases())
def test_a_longer_filter_never_adds_alarms(c):
    dec = c["score"] > c["thr"]
    alarms = [_ev(c, dec, cf=cf).alarms_collision for cf in (0.0, 2.0, 5.0, 15.0, 30.0)]
    assert all(a >= b for a, b in zip(alarms, alarms[1:])), alarms


@SET
@given(c=cases(), up=st.floats(1.0, 2.0))
def test_raising_the_threshold_never_adds_alarms(c, up):
    low, high = _ev(c, c["score"] > c["thr"]), _ev(c, c["score"] > c["thr"] * up)
    assert high.alarms_collision <= low.alarms_collision
    assert high.fa_collision + high.release_alarms <= low.alarms_collision


@SET
@given(c=cases())
def test_causal_and_paper_filters_keep_the_same_runs(c):
    s, e = runs_from_decision(c["score"] > c["thr"])
    n = int(np.ceil(c["cf"] * c["fs"] / 1000.0 - 1e-9))
    cs, ce = filtered_runs(s, e, n, "causal")
    ps, pe = filtered_runs(s, e, n, "paper")
    assert np.array_equal(ce, pe) and cs.size == ps.size
    assert np.all(cs - ps == max(n - 1, 0))


@SET
@given(c=cases())
def test_an_alarm_never_precedes_its_raw_positive(c):
    raw = c["score"] > c["thr"]
    n = int(np.ceil(c["cf"] * c["fs"] / 1000.0 - 1e-9))
    filt = continuous_filter(raw, n)
    a = alarm_starts(*runs_from_decision(filt), max(1, int(round(c["reset_s"] * c["fs"]))))
    assert np.all(raw[a]) and np.all(filt[a])
    if a.size > 1:
        assert np.all(np.diff(a) >= max(1, int(round(c["reset_s"] * c["fs"]))))
    ev = _ev(c, raw)
    assert ev.fa_collision + ev.release_alarms <= ev.alarms_collision == a.size
