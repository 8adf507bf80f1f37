"""The torque-map residual detector (observers) and the map's fit (identification) on a synthetic 6-joint stream."""

from __future__ import annotations

import numpy as np
import pytest

from identification import fit_torque_map
from observers import TorqueMapResidual, TorqueMapResidualDetector
from vsadyn import DimensionError, NotFittedError, Recording, SignalError, TorqueMap, collision_free_segments

FS = 100.0


@pytest.fixture(scope="module")
def stream(doosan_like):
    return doosan_like


def fitted_map(rec: Recording) -> TorqueMap:
    return fit_torque_map(collision_free_segments(rec, margin_s=0.5, min_s=2.0))


def test_fit_recovers_the_map(stream):
    m = fitted_map(stream(seed=1))
    np.testing.assert_allclose(m.gain, 0.5, rtol=0.02)
    np.testing.assert_allclose(m.friction.coulomb, 0.3, rtol=0.05)
    np.testing.assert_allclose(m.friction.viscous, 0.4, rtol=0.05)
    assert len(m.info["joints"]) == 6 and m.info["joints"][0]["rmse"] < 0.02
    assert TorqueMap.from_dict(m.to_dict()).to_dict() == m.to_dict()


@pytest.mark.parametrize("threshold", ["constant", "dynamic"])
def test_detects_the_pushes(threshold, stream):
    train, test = stream(seed=1), stream(seed=2)
    det = TorqueMapResidualDetector(fitted_map(train), threshold=threshold).fit([train])
    dec = det.predict(test)
    assert dec[2500:2560].any() and dec[4200:4230].any()
    assert dec[:2400].mean() < 0.01


def test_before_fit_dropped_samples_and_bad_recordings(stream):
    train = stream(seed=1)
    det = TorqueMapResidualDetector(fitted_map(train))
    with pytest.raises(NotFittedError, match="call fit"):
        det.score(stream())
    det.fit([train])
    s = det.stream()
    rec = stream(seed=2)
    first = s.step(rec.sample(0))
    bad = rec.sample(1)
    bad.tau_m = np.full(6, np.nan)
    assert s.step(bad) == first and s.fault
    s.step(rec.sample(2))
    assert not s.fault
    no_ref = Recording(t=rec.t, q=rec.q, dq=rec.dq, tau_m=rec.tau_m, fs=FS)
    with pytest.raises(SignalError, match="no signal 'tau_dyn', which the torque map needs"):
        det.score(no_ref)
    with pytest.raises(DimensionError, match="expected 6 joints"):
        TorqueMapResidual(det.torque_map).residual(stream(nj=5))
    with pytest.raises(TypeError, match="vsadyn.TorqueMap"):
        TorqueMapResidual({"gain": [1.0]})
