"""The hindsight bound (vsadyn.metrics.hindsight) against cases worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn import ConfigError, DimensionError, NonFiniteError
from vsadyn.metrics import centred_mean, dd_against_bound, hindsight_bound, hindsight_threshold


def test_centred_mean_by_hand():
    x = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 6.0])
    # k = 0: (0 + 0) / 2; 1: (0 + 0 + 3) / 3; 2: 1; 3: 1; 4: (0 + 0 + 6) / 3; 5: (0 + 6) / 2
    np.testing.assert_allclose(centred_mean(x, 3), [0.0, 1.0, 1.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(centred_mean(x, 1), x)
    two = centred_mean(np.column_stack([x, -x]), 3)
    np.testing.assert_allclose(two[:, 1], -two[:, 0])
    # acausal by design: sample 1 already sees the 3 at sample 2
    assert centred_mean(x, 3)[1] > 0


def test_threshold_by_hand():
    # |smoothed| of each stretch on its own: [1, 1, 1] and [2, 2]; the 0.5 quantile of the five values is 1
    thr = hindsight_threshold([np.ones((3, 1)), np.full((2, 1), -2.0)], smooth=3, quantile=0.5)
    np.testing.assert_allclose(thr, [1.0])
    thr2 = hindsight_threshold([np.column_stack([np.arange(101.0), np.zeros(101)])], smooth=1, quantile=0.9)
    np.testing.assert_allclose(thr2, [90.0, 0.0])


def _case():
    n, fs = 100, 100.0
    label = np.zeros(n, np.int8)
    label[10:20] = 1  # event 1: onset 10
    label[40:50] = 1  # event 2: onset 40
    label[70:80] = 1  # event 3: onset 70, nothing shows
    r = np.zeros((n, 2))
    r[12, 0] = 3.0    # smoothed (3 samples): 1 at 11..13 -> event 1's bound at 11, +10 ms
    r[37, 1] = -3.0   # inside event 2's window (it opens 50 ms = 5 samples early, at 35): bound at 36, -40 ms
    r[60, 0] = 9.0    # outside every window: counts for no event
    return r, label, fs


def test_bound_by_hand():
    r, label, fs = _case()
    b = hindsight_bound(r, label, fs, threshold=[0.5, 0.5], smooth=3, pre_onset_ms=50.0)
    np.testing.assert_allclose(b, [10.0, -40.0, np.nan])
    # a higher threshold on joint 2 hides event 2; a window that opens at the onset starts event 2 at 40 (none)
    np.testing.assert_allclose(hindsight_bound(r, label, fs, [0.5, 2.0], 3, 50.0), [10.0, np.nan, np.nan])
    np.testing.assert_allclose(hindsight_bound(r, label, fs, [0.5, 0.5], 3, 0.0), [10.0, np.nan, np.nan])
    # a left-out sample never exceeds: event 1 starts one sample later
    valid = np.ones(label.size, bool)
    valid[11] = False
    np.testing.assert_allclose(hindsight_bound(r, label, fs, [0.5, 0.5], 3, 50.0, valid=valid), [20.0, -40.0, np.nan])


def test_delays_against_the_bound_by_hand():
    dd = np.array([30.0, np.nan, 50.0, 5.0])
    bound = np.array([10.0, -40.0, np.nan, 20.0])
    out = dd_against_bound(dd, bound, within_ms=20.0)
    # detected with a bound: events 1 (30 - 10 = 20, within) and 4 (5 - 20 = -15, earlier, within)
    assert out["detected_with_bound"] == 2 and out["median_dd_minus_bound_ms"] == pytest.approx(2.5)
    assert out["share_within"] == 1.0 and out["share_within_of_bounded"] == pytest.approx(2 / 3)
    assert out["no_bound"] == 1 and out["detected_no_bound"] == 1 and out["before_bound"] == 1
    assert dd_against_bound(dd, bound, within_ms=10.0)["share_within"] == 0.5
    none = dd_against_bound(np.full(2, np.nan), np.array([0.0, np.nan]))
    assert none["median_dd_minus_bound_ms"] is None and none["share_within"] is None


@pytest.mark.parametrize("call, exc, match", [
    (lambda r, l: centred_mean(r, 4), ConfigError, "odd number of samples"),
    (lambda r, l: hindsight_threshold([r], 3, 1.0), ConfigError, r"quantile: expected a number in \(0, 1\)"),
    (lambda r, l: hindsight_threshold([], 3), ConfigError, "at least one collision-free stretch"),
    (lambda r, l: hindsight_bound(r, l, 100.0, [0.5, -1.0]), ConfigError, "threshold: expected 2 finite values > 0"),
    (lambda r, l: hindsight_bound(r, l[:-1], 100.0, [0.5, 0.5]), DimensionError, r"label: expected shape \(100,\)"),
    (lambda r, l: hindsight_bound(np.full_like(r, np.nan), l, 100.0, [0.5, 0.5]), NonFiniteError, "finite"),
    (lambda r, l: dd_against_bound([1.0], [1.0, 2.0]), DimensionError, "equal shapes"),
])
def test_bad_input(call, exc, match):
    r, label, _ = _case()
    with pytest.raises(exc, match=match):
        call(r, label)
