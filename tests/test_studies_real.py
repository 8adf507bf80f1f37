"""The real-robot study: its model-based detector follows the protocol, and the study runs on the real file."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from studies import real
from studies.report import validate_results
from vsadyn import NotFittedError, Recording

FS = 100.0


def _stream(n=6000, nj=6, seed=0, events=((2500, 2560), (4200, 4230))):
    """A synthetic 6-joint stream: tau_m = 0.5 tau_dyn + friction + noise, plus contact torque during events."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    phase = rng.uniform(0, 2 * np.pi, nj)
    q = 0.5 * np.sin(0.7 * t[:, None] + phase)
    dq = 0.35 * np.cos(0.7 * t[:, None] + phase)
    tau_dyn = 3.0 * np.sin(q) + 0.2 * dq
    tau_m = 0.5 * tau_dyn + 0.3 * np.tanh(dq / 0.02) + 0.4 * dq + 0.01 * rng.normal(size=(n, nj))
    label = np.zeros(n, np.int8)
    for a, b in events:
        label[a:b] = 1
        tau_m[a:b, 1] += 0.8
    return Recording(t=t, q=q, dq=dq, tau_m=tau_m, q_ref=q, dq_ref=dq, label=label, extras={"tau_dyn": tau_dyn},
                     meta={"name": "synthetic", "split": "train"}, fs=FS)


@pytest.mark.parametrize("threshold", ["constant", "dynamic"])
def test_residual_detector_detects_and_streams_like_predict(threshold):
    train, test = _stream(seed=1), _stream(seed=2)
    det = real.ResidualDetector(threshold=threshold).fit([train])
    fits = det.map_.fits_
    assert fits[0].params["a"] == pytest.approx(0.5, rel=0.02)
    dec = det.predict(test)
    assert dec[2500:2560].any() and dec[4200:4230].any()
    assert dec[:2400].mean() < 0.01
    np.testing.assert_array_equal(det.predict_stream(test), dec)


def test_residual_detector_is_causal():
    train, test = _stream(seed=1), _stream(seed=2)
    det = real.ResidualDetector().fit([train])
    base = det.score(test)
    k = 3000
    bumped = test.slice(0, test.n_samples)
    bumped.tau_m = bumped.tau_m.copy()
    bumped.tau_m[k + 1:] += 5.0
    bumped.dq_ref = bumped.dq_ref.copy()
    bumped.dq_ref[k + 1:] *= -1
    np.testing.assert_array_equal(det.score(bumped)[: k + 1], base[: k + 1])


def test_residual_detector_before_fit_and_dropped_samples():
    det = real.ResidualDetector()
    with pytest.raises(NotFittedError, match="call fit"):
        det.score(_stream())
    det.fit([_stream(seed=1)])
    s = det.stream()
    rec = _stream(seed=2)
    first = s.step(rec.sample(0))
    bad = rec.sample(1)
    bad.tau_m = np.full(6, np.nan)
    assert s.step(bad) == first and s.fault
    s.step(rec.sample(2))
    assert not s.fault


def _real_path() -> Path | None:
    p = Path(os.environ.get("DOOSAN_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "datasets" / "doosan-6dof"))
    return p if (p / "test_stream.csv.gz").is_file() or p.is_file() else None


@pytest.mark.realdata
@pytest.mark.skipif(_real_path() is None, reason="the real Doosan recording (shared/datasets/doosan-6dof) is not present")
def test_real_study_runs_on_the_recording(tmp_path):
    res = real.main(["--data", str(_real_path()), "--out", str(tmp_path), "--methods", "Res-dyn", "MAD-CNN",
                     "--epochs", "1", "--no-progress"])
    on_disk = json.loads((tmp_path / "results.json").read_text())
    validate_results(on_disk)
    assert on_disk["config"]["eval_events"] == 217
    assert {r["level"] for r in on_disk["rows"]} == {"real"}
    r0 = next(r for r in on_disk["rows"] if r["method"] == "Res-dyn" and r["cf_ms"] == 0.0 and r["cf_mode"] == "causal")
    assert r0["events"] == 217
    assert r0["DFn"] < 217 // 4  # the identified residual detects most real collisions
    assert (tmp_path / "results.md").read_text().count("Res-dyn") >= 2
    assert res["operating_points"]
