"""`vsadyn.metrics` as a user meets it: a detector of one's own, named anything, on levels named anything.

Nothing here comes from the simulator or the library's detectors: the detector is a class defined in this
file, the recordings are built from arrays.
"""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn import Detector, Recording, Sample, StreamingDetector, check_is_fitted
from vsadyn.errors import ConfigError, TimeAxisError
from vsadyn.metrics import (
    AlarmFilter,
    alarm_starts,
    cf_samples,
    evaluate,
    evaluate_detector,
    filtered_runs,
    load_results,
    operating_points,
    reset_samples,
    runs_from_decision,
    validate_results,
)

FS = 1000.0


class Mine(Detector):
    """A user's detector: the absolute joint torque over a threshold learned as a quantile of free motion."""

    kind = "model-based"

    def __init__(self, quantile: float = 0.9999) -> None:
        self.quantile = quantile

    def fit(self, recordings):
        x = np.concatenate([np.abs(r.tau_J).max(axis=1) for r in recordings])
        self.threshold_ = float(np.quantile(x, self.quantile)) * 1.2
        return self

    def score(self, recording):
        check_is_fitted(self, "threshold_")
        return np.abs(recording.tau_J).max(axis=1) / self.threshold_

    def stream(self):
        return _MineStream(self)


class _MineStream(StreamingDetector):
    def __init__(self, det: Mine) -> None:
        self.det = det

    def step(self, sample: Sample) -> bool:
        return bool(np.max(np.abs(sample.tau_J)) / self.det.threshold_ > 1.0)


def _log(seconds: float, seed: int, hits: int = 0, fs: float = FS, split: str = "") -> Recording:
    """Two joints of noisy torque; ``hits`` collisions of 0.2 s that add 1.5 N m, evenly spaced."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    t = np.arange(n) / fs
    tau = 0.05 * rng.standard_normal((n, 2))
    label = np.zeros(n, np.int8)
    for k in range(hits):
        a = int((k + 0.5) * n / hits)
        label[a:a + int(0.2 * fs)] = 1
    tau += 1.5 * label[:, None]
    q = np.c_[np.sin(t), np.cos(t)]
    return Recording.from_arrays(q, t=t, tau_J=tau, label=label if hits else None, meta={"split": split})


@pytest.fixture(scope="module")
def mine():
    return Mine().fit([_log(60.0, 0)])


def test_a_users_detector_on_levels_1_and_real_gets_rows_a_point_a_curve_and_results(mine, tmp_path):
    recs = {"1": [_log(30.0, 1, hits=12), _log(30.0, 2)], "real": [_log(30.0, 3, hits=10)]}
    ev = evaluate_detector(mine, recs, name="Mine")
    levels = {r["level"] for r in ev.rows}
    assert levels == {"1", "real", "total"}
    assert {r["method"] for r in ev.rows} == {"Mine"}
    total = next(r for r in ev.rows if r["level"] == "total" and r["cf_ms"] == 0.0 and r["cf_mode"] == "causal")
    assert total["events"] == 22 and total["DFn"] == 0 and total["free_minutes"] == pytest.approx(0.5)
    op = ev.operating_point
    assert op["method"] == "Mine" and op["reached"] and op["level"] == "total" and op["fp_key"] == "FA_per_hour_free"
    assert op["DFn"] == 0 and op["cf_ms"] == 0.0
    assert ev.threshold == 1.0 and ev.curve is not None and len(ev.curve) == 7
    at_1 = next(p for p in ev.curve if p["scale"] == 1.0)  # the curve passes through the operating point
    assert at_1["detected"] == op["events"] - op["DFn"] and at_1["FA_per_hour_free"] == op["FA_per_hour_free"]
    low, high = ev.curve[0], ev.curve[-1]  # half and three times the threshold
    assert low["FA_per_hour_free"] > high["FA_per_hour_free"] == 0.0
    res = ev.results({"robot": "mine"})
    assert validate_results(res) is res and res["methods"]["Mine"]["kind"] == "model-based"
    assert res["tradeoff"]["curves"]["Mine"] == ev.curve
    back = load_results(ev.write(tmp_path / "mine"))
    assert back["rows"] == res["rows"] and back["operating_points"][0]["method"] == "Mine"


def test_a_stream_without_free_motion_uses_the_per_hour_budget_and_a_sequence_is_one_level(mine):
    ev = evaluate_detector(mine, [_log(20.0, 4, hits=5)], level="payload-2kg", cf_ms=(0.0, 5.0))
    assert {r["level"] for r in ev.rows} == {"payload-2kg"}
    assert ev.operating_point["fp_key"] == "FA_per_hour_collision" and ev.budget == 10.0
    assert ev.operating_point["level"] == "payload-2kg"


def test_evaluate_detector_refuses_what_it_cannot_evaluate(mine):
    with pytest.raises(ConfigError, match="reserved"):
        evaluate_detector(mine, {"total": [_log(5.0, 1, hits=1)]})
    with pytest.raises(TimeAxisError, match="one sampling rate"):
        evaluate_detector(mine, {"a": [_log(5.0, 1, hits=1)], "b": [_log(5.0, 2, hits=1, fs=100.0)]})
    with pytest.raises(TypeError, match="vsadyn.Recording"):
        evaluate_detector(mine, {"a": [np.zeros(3)]})
    with pytest.raises(ConfigError, match="at least one recording"):
        evaluate_detector(mine, {"a": []})


def test_operating_points_keep_every_method_whatever_its_name():
    lab = np.zeros(5000, bool)
    lab[2000:2200] = True
    dec = np.zeros(5000, bool)
    dec[2010:2100] = True
    from vsadyn.metrics.grid import method_rows

    rows = method_rows("Mine", {"1": [(lab, dec, False)]}, FS, [0.0], ["causal"])
    rows += method_rows("MAD-CNN", {"1": [(lab, dec, False)]}, FS, [0.0], ["causal"])
    ops = operating_points(rows, fp_key="FA_per_hour_collision", level="1")
    assert [o["method"] for o in ops] == ["Mine", "MAD-CNN"] and all(o["reached"] for o in ops)


@pytest.mark.parametrize("mode", ["causal", "paper"])
def test_a_contact_signal_never_on_falls_back_on_the_pre_onset_window(mode):
    ev = evaluate(np.array([1]), np.array([False]), FS, contact=np.array([False]), cf_mode=mode)
    assert ev.events == 1 and ev.DFn == 1
    # a detection 20 ms before the onset counts with the 50 ms tolerance, as without a contact signal
    lab = np.zeros(400, bool)
    lab[200:300] = True
    dec = np.zeros(400, bool)
    dec[180:260] = True
    a = evaluate(lab, dec, FS, contact=np.zeros(400, bool), cf_mode=mode)
    b = evaluate(lab, dec, FS, contact=None, cf_mode=mode)
    assert a.DFn == b.DFn == 0 and a.DD_mean_ms == b.DD_mean_ms


# ----------------------------------------------------------------------------- the streaming alarm
#: the filter lengths of the studies: 0-20 ms at 1 kHz (the simulated comparison), 0-100 ms at 100 Hz (a real stream)
STUDY_FILTERS = [(1000.0, float(c)) for c in range(0, 21)] + [(100.0, float(c)) for c in range(0, 101, 10)]


@pytest.mark.parametrize("fs, cf_ms", STUDY_FILTERS)
def test_alarm_filter_equals_the_evaluations_alarms_sample_for_sample(fs, cf_ms):
    rng = np.random.default_rng(int(fs + cf_ms))
    reset_s = 0.05
    n_f, reset = max(1, cf_samples(cf_ms, fs)), reset_samples(reset_s, fs)
    for density in (0.02, 0.3, 0.9):
        # runs of positives of random lengths, so that some pass the filter and some alarms meet the hold
        raw = np.repeat(rng.random(600) < density, rng.integers(1, 3 * n_f + 3, 600))[:4000]
        expected = alarm_starts(*filtered_runs(*runs_from_decision(raw), n_f, "causal"), reset)
        f = AlarmFilter(fs, cf_ms, reset_s)
        got = np.flatnonzero([f.step(bool(x)) for x in raw])
        np.testing.assert_array_equal(got, expected)
        assert f.alarms == expected.size


def test_alarm_filter_holds_and_refuses_a_non_decision():
    f = AlarmFilter(1000.0, cf_ms=2.0, reset_s=0.003)
    out = [f.step(x) for x in [True, True, True, True, True, True, False]]
    assert out == [False, True, False, False, True, False, False]
    assert f.last_alarm == 4 and f.active is True
    f.step(False)
    f.step(False)
    assert f.active is False
    with pytest.raises(Exception, match="boolean or 0/1"):
        f.step(0.5)
    with pytest.raises(ConfigError, match="reset_s"):
        AlarmFilter(1000.0, 0.0, reset_s=0.0)


def test_the_studies_old_homes_forward_for_one_release():
    import studies.metrics
    import studies.report
    import studies.stats
    import studies.tradeoff
    import vsadyn.metrics as m
    import vsadyn.metrics.stats as ms
    from studies import methods

    assert studies.metrics.evaluate is m.evaluate and studies.metrics.__all__ == m.__all__
    assert studies.report.build_results is m.build_results and studies.report.trace is m.trace
    assert studies.report.METHOD_NAMES == methods.NAMES and studies.report.METHOD_KINDS["KF"] == "model-based"
    assert studies.tradeoff.curve is m.curve and studies.stats.bootstrap_mean_ci is ms.bootstrap_mean_ci
    with pytest.raises(AttributeError):
        studies.report.no_such_name  # noqa: B018


#: the old public names of `vsadyn.metrics` and their new homes (deprecated aliases for one release)
MOVED = {"evaluate_sweep": "vsadyn.metrics.evaluation.evaluate_sweep",
         "evaluate_many": "vsadyn.metrics.evaluation.evaluate_many",
         "evaluate_grid": "vsadyn.metrics.grid.evaluate_grid",
         "evaluate_method": "vsadyn.metrics.grid.method_rows",
         "decide": "vsadyn.metrics.detector.decide"}


def test_two_entry_points_and_the_old_names_warn_naming_their_new_home():
    import importlib

    import vsadyn.metrics as m

    assert m.__all__[:2] == ["evaluate_detector", "evaluate"]
    assert not set(MOVED) & set(m.__all__) and len(set(m.__all__)) == len(m.__all__)
    for old, new in MOVED.items():
        home, name = new.rsplit(".", 1)
        target = getattr(importlib.import_module(home), name)
        with pytest.warns(DeprecationWarning, match=f"vsadyn.metrics.{old} is deprecated: use {new}"):
            assert getattr(m, old) is target
    with pytest.warns(DeprecationWarning, match="use vsadyn.metrics.grid.method_rows"):
        from vsadyn.metrics.grid import evaluate_method
    assert evaluate_method is m.grid.method_rows and "evaluate_method" not in m.grid.__all__
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        m.no_such_name  # noqa: B018
    with pytest.raises(AttributeError):
        m.grid.no_such_name  # noqa: B018


def test_the_library_uses_the_new_homes_of_the_old_metrics_names():
    """No module of the library imports an old name from `vsadyn.metrics` (which would warn at every import)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    found = []
    for package in ("vsadyn", "observers", "learned", "identification", "studies", "examples"):
        for path in sorted((root / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            aliases = {"vsadyn.metrics"}
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and node.module == "vsadyn.metrics":
                    found += [f"{path.relative_to(root)}:{node.lineno}: {a.name}" for a in node.names if a.name in MOVED]
                elif isinstance(node, ast.Import):
                    aliases |= {a.asname for a in node.names if a.name == "vsadyn.metrics" and a.asname}
                elif isinstance(node, ast.ImportFrom) and node.module == "vsadyn":
                    aliases |= {a.asname or a.name for a in node.names if a.name == "metrics"}
            found += [f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)}" for node in ast.walk(tree)
                      if isinstance(node, ast.Attribute) and node.attr in MOVED
                      and ast.unparse(node.value) in aliases]
    assert not found, found
