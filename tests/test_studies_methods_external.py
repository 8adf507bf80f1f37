"""A detector class of your own runs in `studies.compare` by name, ``--methods module:Class``, without editing the
library (`studies.methods.external_method`): its rows, its family and its note are the registry's as for any method."""

from __future__ import annotations

import json
from collections import deque

import numpy as np
import pytest

from studies import compare, methods
from vsadyn import ConfigError, Detector, DimensionError, StreamingDetector, check_is_fitted
from vsadyn.detector import as_recording_list, require_signals

#: this module's tiny detector, as a user names it on the command line
NAME = f"{__name__}:TinyStep"


class TinyStep(Detector):
    """Joint-torque step over 20 samples above 1.5 times the largest one of the free motion."""

    kind = "learned"  # a family the registry knows (read from the class), though it learns only a threshold
    train_splits = ("train_free",)

    def __init__(self, lag=20, margin=1.5):
        self.lag = lag
        self.margin = margin

    def _steps(self, rec):
        require_signals(rec, ["tau_J"], "TinyStep")
        if rec.n_joints != self.n_joints_:
            raise DimensionError(f"expected {self.n_joints_} joints, got {rec.n_joints}")
        return np.abs(rec.tau_J - rec.tau_J[np.maximum(np.arange(rec.n_samples) - self.lag, 0)])

    def fit(self, recordings):
        recs = as_recording_list(recordings)
        self.n_joints_ = recs[0].n_joints
        self.threshold_ = self.margin * np.max([self._steps(r).max(axis=0) for r in recs], axis=0)
        return self

    def score(self, recording):
        check_is_fitted(self, "threshold_")
        return (self._steps(recording) / self.threshold_).max(axis=1)

    def stream(self):
        check_is_fitted(self, "threshold_")
        return TinyStepStream(self)


class TinyStepStream(StreamingDetector):
    def __init__(self, det):
        self.det, self.past, self.fault = det, deque(maxlen=det.lag + 1), False

    def step(self, sample):
        if not sample.valid or sample.tau_J is None or not np.all(np.isfinite(sample.tau_J)):
            self.fault = True
            return False
        self.fault = False
        self.past.append(np.asarray(sample.tau_J, dtype=np.float64))
        return bool((np.abs(self.past[-1] - self.past[0]) / self.det.threshold_).max() > 1.0)


class NotADetector:
    """Has no detector protocol."""


class WrongSplits(TinyStep):
    train_splits = ("train_everything",)


def test_a_class_of_your_own_is_a_registry_entry():
    assert methods.is_external(NAME) and not methods.is_external("MOB-const")
    assert not methods.is_external("MOB-motor+blank100ms") and not methods.is_external("a:b:c")
    entry = methods.method(NAME, among=compare.ALL_METHODS)  # whatever `among` says
    assert (entry.name, entry.kind, entry.train) == (NAME, "learned", ("train_free",))
    assert entry.note == "Joint-torque step over 20 samples above 1.5 times the largest one of the free motion."
    assert isinstance(entry.build(methods.Context()), TinyStep)
    assert methods.kinds([NAME, "MOB-const"]) == {NAME: "learned", "MOB-const": "model-based"}
    assert not methods.needs_model([NAME])


@pytest.mark.parametrize("name, message", [
    ("no_such_module_here:Det", r"cannot import module 'no_such_module_here'"),
    (f"{__name__}:Missing", r"has no 'Missing'"),
    (f"{__name__}:NotADetector", r"expected a detector class .* got class NotADetector without \['fit'"),
    (f"{__name__}:NAME", r"expected a detector class .* got a str"),
    (f"{__name__}:WrongSplits", r"train_splits: expected some of \['train_free', 'train_collision'\]"),
])
def test_a_bad_class_name_is_one_line_and_exit_2(name, message, capsys, tmp_path):
    with pytest.raises(ConfigError, match=message):
        methods.external_method(name)
    out = tmp_path / "o"
    assert compare.main(["--quick", "--out", str(out), "--methods", name]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --methods: method ") and "Traceback" not in err[0], err
    assert not out.exists()


def test_the_comparison_parses_a_class_of_your_own_after_the_registrys():
    a = compare.parse_args(["--method", NAME, "Never", "MOB-const", "--out", "o"])  # --method: --methods' alias
    assert a.methods == [NAME, "Never", "MOB-const"]
    assert compare.selected_methods(a.methods) == ["MOB-const", "Never", NAME]
    with pytest.raises(Exception, match="not with --data-mat"):
        compare.parse_args(["--methods", NAME, "--data-mat", "somewhere", "--out", "o"])


def test_the_comparison_runs_a_class_of_your_own(tmp_path, sim_data):
    out = tmp_path / "compare"
    res = compare.run(["--quick", "--out", str(out), "--data", str(sim_data), "--methods", NAME, "Never",
                       "--workers", "1", "--no-progress", "--no-fit-cache"])
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["methods"][NAME]["kind"] == "learned" and on_disk["methods"][NAME]["train_splits"] == ["train_free"]
    assert on_disk["methods"][NAME]["note"].startswith("Joint-torque step")
    rows = [r for r in res["rows"] if r["method"] == NAME and r["level"] == "total" and r["cf_mode"] == "causal"]
    assert sorted(r["cf_ms"] for r in rows) == [float(c) for c in range(21)]
    never = next(r for r in res["rows"] if r["method"] == "Never" and r["level"] == "total" and r["cf_ms"] == 0.0
                 and r["cf_mode"] == "causal")
    mine = next(r for r in rows if r["cf_ms"] == 0.0)
    assert mine["events"] == never["events"] > 0 and mine["DFn"] < mine["events"]  # it detects something
    assert NAME in (out / "results.md").read_text()
