"""The torque-map residual detector (observers) and the map's fit (identification) on a synthetic 6-joint stream."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from identification import fit_torque_map
from identification.torque_map import GAIN_BAND
from observers import TorqueMapResidual, TorqueMapResidualDetector
from vsadyn import (DimensionError, IdentificationWarning, NotFittedError, Recording, SignalError, TorqueMap,
                    ValidityDomain, collision_free_segments, friction_law)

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


# ------------------------------------------------------------------------------------------------ the map's card
def logged(n: int = 6000, seed: int = 0, gain=(0.8, 1.2), offset=(0.1, -0.2), fc=(0.3, 0.5), fv=(0.5, 0.2),
           fs=(0.4, 0.3), vs=(0.1, 0.15), noise: float = 0.01) -> Recording:
    """A hand-built log of a 2-joint robot (`Recording.from_arrays`, no simulator): multi-sine motion, a model torque
    of its own, ``tau_m = gain tau_dyn + offset + friction_law(q'; fc, fv, fs, vs, 0.02) + noise``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    w = np.array([[0.31, 0.53, 0.87], [0.23, 0.61, 1.13]])
    amp = np.array([[0.8, 0.4, 0.2], [0.6, 0.5, 0.3]])
    arg = w[:, None, :] * t[None, :, None] + rng.uniform(0.0, 2.0 * np.pi, (2, 1, 3))
    q = (amp[:, None, :] * np.sin(arg)).sum(-1).T
    dq = (amp[:, None, :] * w[:, None, :] * np.cos(arg)).sum(-1).T
    ddq = (-amp[:, None, :] * w[:, None, :] ** 2 * np.sin(arg)).sum(-1).T
    tau_dyn = 2.0 * np.sin(q) + 0.3 * ddq + 0.5 * q[:, ::-1]
    tau_m = (np.asarray(gain) * tau_dyn + np.asarray(offset) + noise * rng.normal(size=q.shape)
             + friction_law(dq, np.asarray(fc), np.asarray(fv), np.asarray(fs), np.asarray(vs), 0.02))
    return Recording.from_arrays(q, fs=FS, dq=dq, tau_m=tau_m, extras={"tau_dyn": tau_dyn})


def _row(m: TorqueMap, term: str) -> dict:
    return next(r for r in m.info["card"] if r["term"] == term)


def test_the_maps_card_holds_the_fitted_values_and_its_domain():
    rec = logged()
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentificationWarning)  # every term in band: no warning
        m = fit_torque_map(rec)
    fr = m.friction
    for j in range(2):
        for term, value in (("a", m.gain), ("b", m.offset), ("fc", fr.coulomb), ("fv", fr.viscous),
                            ("fs", fr.stribeck), ("vs", fr.v_stribeck)):
            r = _row(m, f"{term}{j + 1}")
            assert r["value"] == value[j] and r["status"] == "fitted" and r["reason"] is None, r
            assert r["interval"][0] < r["value"] < r["interval"][1]
            assert set(r) >= {"group", "unit", "band", "prior", "share", "domain"}
        assert 0.05 < _row(m, f"fc{j + 1}")["share"] <= 1.0 and _row(m, f"a{j + 1}")["prior"] == 1.0
        assert _row(m, f"fv{j + 1}")["band"] == [0.0, None] and _row(m, f"fc{j + 1}")["prior"] == 0.0
    np.testing.assert_allclose(m.gain, [0.8, 1.2], rtol=1e-3)
    np.testing.assert_allclose(fr.coulomb, [0.3, 0.5], rtol=1e-2)
    assert m.info["torque_sign"] == [1.0, 1.0]
    assert TorqueMap.from_dict(json.loads(json.dumps(m.to_dict()))).info["card"] == m.info["card"]
    # the domain: the fitting data lie inside it, a sample past its velocity or its reference does not
    dom = ValidityDomain.of(m)
    assert set(dom.signals) == {"tau_dyn", "q"} and dom.velocity.shape == (2, 2)
    assert not dom.outside(rec).any()
    far = rec.extras["tau_dyn"].copy()
    far[100, 1] = 10.0 * np.abs(far).max()
    dq = rec.dq.copy()
    dq[200, 0] = 3.0 * np.abs(dq).max()
    other = Recording.from_arrays(rec.q, fs=FS, dq=dq, tau_m=rec.tau_m, extras={"tau_dyn": far})
    detail = dom.outside(other, detail=True)
    assert np.flatnonzero(detail["tau_dyn"]).tolist() == [100] and np.flatnonzero(detail["velocity"]).tolist() == [200]
    assert dom.share_outside(other, by_level=False)["share"] == pytest.approx(2 / rec.n_samples)


@pytest.mark.parametrize("planted, kwargs, term, prior, match", [
    ({"fv": (-0.3, 0.2)}, {}, "fv1", 0.0, r"fv1 \(prior: -0\.3\d*: friction is dissipative"),
    ({"fc": (-0.3, -0.5), "fv": (-0.5, -0.2), "fs": (-0.4, -0.3)}, {"torque_sign": 1}, "fs2", 0.0,
     r"friction is dissipative \(>= 0 with the torque sign \+1\)"),
    ({"gain": (2.0, 1.2)}, {"gain_band": GAIN_BAND}, "a1", 1.0, r"a1 \(prior: 2 outside the gain band \[0\.5, 1\.5\]"),
])
def test_a_term_out_of_its_band_falls_back_to_its_prior(planted, kwargs, term, prior, match):
    with pytest.warns(IdentificationWarning, match=match):
        m = fit_torque_map(logged(**planted), **kwargs)
    r = _row(m, term)
    assert r["status"] == "prior" and r["value"] == prior and r["interval"] is None and r["reason"]
    j = int(term[-1]) - 1
    used = {"a": m.gain, "fv": m.friction.viscous, "fs": m.friction.stribeck}[term[:-1]]
    assert used[j] == prior  # the map uses the prior, the rest refitted
    assert _row(m, "a2")["status"] == "fitted" or term == "fs2"


def test_an_all_negative_friction_is_a_sign_convention_not_a_fallback():
    """A motor current that counts against the velocity: the inferred sign is -1 and every term keeps its fit."""
    m = fit_torque_map(logged(gain=(-0.8, -1.2), fc=(-0.3, -0.5), fv=(-0.5, -0.2), fs=(-0.4, -0.3)))
    assert m.info["torque_sign"] == [-1.0, -1.0]
    assert all(r["status"] == "fitted" for r in m.info["card"]), [r for r in m.info["card"] if r["status"] != "fitted"]
    np.testing.assert_allclose(m.friction.coulomb, [-0.3, -0.5], rtol=1e-2)
