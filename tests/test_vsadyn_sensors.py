"""Sensor models: encoder quantisation and the causal velocity estimate."""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn.sim.sensors import VelocityEstimator, encoder_resolution, quantise, velocity_alpha, velocity_estimate


def test_quantisation_step_and_error():
    res = encoder_resolution(2**18)
    assert res == pytest.approx(2 * np.pi / 262144)
    x = np.random.default_rng(0).uniform(-3, 3, 10000)
    qx = quantise(x, res)
    assert np.abs(qx - x).max() <= res / 2 + 1e-15
    np.testing.assert_allclose(np.round(qx / res), qx / res, atol=1e-6)


def test_online_equals_offline_and_is_causal():
    rng = np.random.default_rng(1)
    fs, fc = 1000.0, 200.0
    x = np.cumsum(rng.standard_normal((500, 2)), 0) * 1e-3
    est = VelocityEstimator(x[0], fs, fc)
    online = np.stack([est.v.copy()] + [est.step(xi).copy() for xi in x[1:]])
    offline = velocity_estimate(x, fs, fc)
    np.testing.assert_allclose(online, offline, atol=1e-12)
    y = x.copy()
    y[300:] += 1.0  # change the future
    np.testing.assert_array_equal(velocity_estimate(y, fs, fc)[:300], offline[:300])


def test_low_pass_cut_off():
    fs, fc = 1000.0, 200.0
    a = velocity_alpha(fc, fs)
    # a ramp of slope 2 rad/s is estimated without bias after the transient
    x = 2.0 * np.arange(200) / fs
    v = velocity_estimate(x, fs, fc)
    assert v[-1] == pytest.approx(2.0, rel=1e-9)
    # a velocity step (ramp from k = 50) rises as 1 - (1 - alpha)^n: time constant fs / (2 pi fc) samples
    x = np.maximum(np.arange(300) - 50, 0) / fs
    v = velocity_estimate(x, fs, fc)
    n = np.arange(1, 40)
    np.testing.assert_allclose(v[50 + n], 1 - (1 - a) ** n, rtol=1e-9)
    tau = fs / (2 * np.pi * fc)
    assert v[50 + int(round(3 * tau))] == pytest.approx(1 - np.exp(-round(3 * tau) / tau), rel=1e-9)
    assert np.all(v[:51] == 0)
