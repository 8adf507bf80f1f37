"""`vsadyn.SwitchGuard`: the window after a logged level switch, against hand-computed masks and a plain detector."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsadyn import ConfigError, Detector, Recording, StreamingDetector, SwitchGuard, check_is_fitted
from vsadyn.guard import MAX_WINDOW_S, switch_mask

FS = 1000.0


class _Abs(Detector):
    """|tau_J| of joint 1 over a fixed level: a plain detector with a score (its stream holds at a dropped sample)."""

    def __init__(self, level: float = 1.0) -> None:
        self.level = level

    def fit(self, recordings):
        self.level_ = float(self.level)
        return self

    def score(self, rec):
        check_is_fitted(self, "level_")
        return np.abs(rec.tau_J[:, 0]) / self.level_

    def stream(self):
        check_is_fitted(self, "level_")
        return _AbsStream(self.level_)


class _AbsStream(StreamingDetector):
    def __init__(self, level):
        self.level, self.s = level, float("nan")

    def step(self, sample):
        self.s = abs(float(sample.tau_J[0])) / self.level
        return self.s > 1.0

    def last_score(self):
        return self.s


def _rec(n=1000, switches=(200, 600), valid=None) -> Recording:
    t = np.arange(n) / FS
    lv = np.full((n, 2), 4, dtype=np.int8)
    for k, s in enumerate(switches):
        lv[s:, 0] = 3 if k % 2 == 0 else 4
    tau = np.zeros((n, 2))
    tau[::7, 0] = 2.0  # an alarm every 7 samples, everywhere
    label = np.zeros(n, dtype=np.int8)
    label[250:300] = 1  # a collision that starts inside the first window
    q = np.zeros((n, 2))
    return Recording(t=t, q=q, dq=q, tau_J=tau, stiffness_level=lv, label=label, fs=FS, valid=valid,
                     meta={"name": "guard"})


def test_switch_mask_by_hand():
    t = np.arange(10) * 0.01
    lv = np.array([[4, 4]] * 3 + [[3, 4]] * 4 + [[3, 3]] * 3)
    m = switch_mask(t, lv, 0.025)
    assert m.tolist() == [False, False, False, True, True, True, False, True, True, True]
    assert not switch_mask(t, None, 0.1).any()


@pytest.mark.parametrize("factor", [math.inf, 3.0])
def test_guard_withholds_alarms_in_the_window_only(factor):
    rec = _rec()
    inner = _Abs().fit([rec])
    g = SwitchGuard(_Abs(), window_s=0.1, factor=factor).fit([rec])
    m = switch_mask(rec.t, rec.stiffness_level, 0.1)
    assert m.sum() == 200 and m[200:300].all() and m[600:700].all()
    p_in, p_g = inner.predict(rec), g.predict(rec)
    assert np.array_equal(p_g[~m], p_in[~m])
    assert p_in[m].any() and not p_g[m].any()  # 2 / 3 < 1: the raised threshold withholds them too
    np.testing.assert_array_equal(g.predict_stream(rec), p_g)
    assert np.array_equal(rec.label[250:300], np.ones(50))  # the collision in the window is still an event


def test_guard_raise_lets_a_large_score_through():
    rec = _rec()
    g = SwitchGuard(_Abs(level=0.5), window_s=0.1, factor=3.0).fit([rec])  # score 4 inside, 4 / 3 > 1
    m = switch_mask(rec.t, rec.stiffness_level, 0.1)
    assert g.predict(rec)[m].sum() == _Abs(level=0.5).fit([rec]).predict(rec)[m].sum()
    np.testing.assert_allclose(g.score(rec)[m], 4.0 * (rec.tau_J[m, 0] > 0) / 3.0)


def test_dropped_samples_are_faults_never_alarms():
    valid = np.ones(1000, dtype=bool)
    valid[[7, 14, 700]] = False  # two would alarm
    rec = _rec(valid=valid)
    g = SwitchGuard(_Abs(), window_s=0.1).fit([rec])
    assert not g.predict(rec)[[7, 14, 700]].any() and g.score(rec)[7] == 0.0
    s = g.stream()
    faults = []
    for x in rec.samples():
        s.step(x)
        faults.append(s.fault)
    assert np.flatnonzero(faults).tolist() == [7, 14, 700]


@pytest.mark.parametrize("kw, exc, match", [
    ({"window_s": 0.2}, ConfigError, f"window_s: expected 0 < window_s <= {MAX_WINDOW_S}"),
    ({"window_s": 0.0}, ConfigError, "window_s: expected 0 < window_s"),
    ({"factor": 1.0}, ConfigError, "factor: expected a raise > 1"),
    ({"factor": float("nan")}, ConfigError, "factor: expected a raise > 1"),
])
def test_bad_guard_options(kw, exc, match):
    with pytest.raises(exc, match=match):
        SwitchGuard(_Abs(), **kw).fit([_rec()])


class _Rule(_Abs):
    """A detector that decides by its own rule (no decision threshold on its score), as the oracle does."""

    decision_threshold = None

    def predict(self, rec):
        return self.score(rec) > 1.0


def test_guard_refuses_a_non_detector_and_raises_no_threshold_it_lacks():
    with pytest.raises(TypeError, match="detector: expected a vsadyn.Detector"):
        SwitchGuard(object()).fit([_rec()])
    with pytest.raises(ConfigError, match="expected a decision threshold > 0 .* can only be blanked"):
        SwitchGuard(_Rule(), factor=3.0).fit([_rec()])
    d = _Abs()
    d.decision_threshold = 0.0
    with pytest.raises(ConfigError, match="expected a decision threshold > 0"):
        SwitchGuard(d).fit([_rec()])


def test_a_rule_without_threshold_is_blanked_in_the_window():
    rec = _rec()
    g = SwitchGuard(_Rule(), window_s=0.1).fit([rec])
    m = switch_mask(rec.t, rec.stiffness_level, 0.1)
    own = _Rule().fit([rec]).predict(rec)
    assert own[m].any()
    np.testing.assert_array_equal(g.predict(rec), own & ~m)
    np.testing.assert_array_equal(g.predict_stream(rec), own & ~m)


def test_around_shares_the_fit_and_decides_as_a_guard_fitted_from_scratch():
    rec = _rec()
    inner = _Abs(level=0.5).fit([rec])
    g = SwitchGuard.around(inner, window_s=0.1, factor=3.0)
    assert g.detector_ is inner  # one fit, no copy: plain and guarded rows differ in the guard only
    ref = SwitchGuard(_Abs(level=0.5), window_s=0.1, factor=3.0).fit([rec])
    np.testing.assert_array_equal(g.score(rec), ref.score(rec))
    np.testing.assert_array_equal(g.predict_stream(rec), ref.predict(rec))
    with pytest.raises(ConfigError, match="window_s: expected 0 < window_s"):
        SwitchGuard.around(inner, window_s=0.5)
    from vsadyn import NotFittedError

    with pytest.raises(NotFittedError):
        SwitchGuard.around(_Abs(), window_s=0.1).score(rec)
