"""Thresholds: the constant envelope and the CasADi-tuned dynamic threshold with a share of false-positive samples."""

from __future__ import annotations

import numpy as np
import pytest

from observers import ConstantThreshold, DynamicThreshold, tune_dynamic_threshold
from vsadyn import ConfigError, DimensionError, NotFittedError

SEED = 11


def _heteroscedastic(n=6000, seed=SEED):
    """Residuals whose spread grows with |q'| (as model errors do), features [1, |q'|]."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0
    dq = np.c_[1.5 * np.sin(2.1 * t), 2.0 * np.sin(1.3 * t + 1.0)]
    sigma = 0.01 + 0.04 * np.abs(dq)
    r = sigma * rng.standard_normal((n, 2))
    feats = np.stack([np.ones_like(dq), np.abs(dq)], axis=-1)
    return r, feats


def test_constant_threshold_is_the_envelope():
    r, _ = _heteroscedastic()
    th = ConstantThreshold(quantile=1.0, margin=1.0).fit([r[:3000], r[3000:]])
    np.testing.assert_allclose(th.eps_, np.abs(r).max(axis=0), rtol=2e-9)
    assert np.all(np.abs(r) < th.eps_)  # the envelope sample itself is not a false alarm
    th2 = ConstantThreshold(quantile=0.99, margin=1.5).fit([r])
    np.testing.assert_allclose(th2.eps_, 1.5 * np.quantile(np.abs(r), 0.99, axis=0), rtol=2e-9)
    assert th2.value(n=4).shape == (4, 2)


@pytest.mark.parametrize("fp_share", [0.0, 1e-3, 1e-2])
def test_dynamic_threshold_keeps_its_fp_share_and_is_lower(fp_share):
    r, f = _heteroscedastic()
    dyn = DynamicThreshold(fp_share=fp_share, features=("1", "dq"), subsample=3).fit([r], [f])
    eps = dyn.value(f)
    fa = np.mean(np.any(np.abs(r) > eps, axis=1))
    assert fa <= fp_share
    assert dyn.train_fp_share_ == pytest.approx(fa)
    assert np.all(dyn.coef_ >= 0)
    const = ConstantThreshold(quantile=1.0, margin=1.0).fit([r])
    assert eps.mean() < const.value(n=r.shape[0]).mean()
    # the state-dependent part is used: the slope on |q'| is positive
    assert np.all(dyn.coef_[:, 1] > 0)
    if fp_share > 0:
        # quantile regression: the share is used, not wasted (at least a third of it)
        assert fa >= fp_share / 3


def test_lp_optimality_against_brute_force():
    """For one feature (constant only) the LP is the (1 - b) quantile: check against sorting."""
    rng = np.random.default_rng(SEED)
    r = np.abs(rng.standard_normal(2000))
    for b in (0.0, 0.005, 0.05):
        c = tune_dynamic_threshold(r, np.ones((2000, 1)), b)
        allowed = int(np.floor(b * 2000))
        srt = np.sort(r)[::-1]
        # b N integer: the pinball objective is flat between the (allowed+1)-th and the allowed-th
        # largest residual; every optimum lies there and leaves at most `allowed` samples above
        lo = srt[allowed]
        hi = srt[allowed - 1] if allowed > 0 else srt[0]
        assert lo * (1 - 1e-7) <= c[0] <= hi * (1 + 1e-7)
        assert np.count_nonzero(r > c[0] * (1 + 1e-9)) <= allowed


def test_weights_equal_duplicated_rows():
    r, f = _heteroscedastic(n=1500)
    rows = np.arange(0, 1500, 2)
    dup = np.concatenate([rows, rows])
    c_w = tune_dynamic_threshold(np.abs(r[rows, 0]), f[rows, 0], 0.01, weights=np.full(rows.size, 2.0))
    c_d = tune_dynamic_threshold(np.abs(r[dup, 0]), f[dup, 0], 0.01)
    obj = lambda c: (f[dup, 0] @ c).mean()  # noqa: E731
    assert obj(c_w) == pytest.approx(obj(c_d), rel=1e-6)


def test_ipopt_agrees_with_highs():
    r, f = _heteroscedastic(n=1500)
    a = np.abs(r[:, 1])
    c_h = tune_dynamic_threshold(a, f[:, 1], 0.01, solver="highs")
    c_i = tune_dynamic_threshold(a, f[:, 1], 0.01, solver="ipopt")
    cost = lambda c: (f[:, 1] @ c).mean() + np.maximum(a - f[:, 1] @ c, 0).sum() / (0.01 * a.size)  # noqa: E731
    assert cost(c_i) == pytest.approx(cost(c_h), rel=1e-4)


def test_refit_is_reproducible():
    r, f = _heteroscedastic()
    a = DynamicThreshold(fp_share=1e-3, features=("1", "dq")).fit([r], [f]).coef_
    b = DynamicThreshold(fp_share=1e-3, features=("1", "dq")).fit([r], [f]).coef_
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("make, exc, msg", [
    (lambda: DynamicThreshold(features=("dq",)), ConfigError, "constant feature '1'"),
    (lambda: DynamicThreshold(fp_share=1.5, features=("1", "dq")), ConfigError,
     r"fp_share: expected a share of samples in \[0, 1\)"),
    (lambda: DynamicThreshold(subsample=0, features=("1", "dq")), ConfigError, "subsample: expected a positive integer"),
    (lambda: DynamicThreshold(solver="cplex", features=("1", "dq")), ConfigError, "solver: expected one of"),
    (lambda: DynamicThreshold(features=("1", "1")), ConfigError, "distinct names"),
])
def test_dynamic_bad_parameters(make, exc, msg):
    r, f = _heteroscedastic(n=200)
    with pytest.raises(exc, match=msg):
        make().fit([r], [f])


def test_bad_inputs_and_not_fitted():
    r, f = _heteroscedastic(n=200)
    with pytest.raises(NotFittedError, match="call fit"):
        DynamicThreshold().value(f)
    with pytest.raises(NotFittedError, match="call fit"):
        ConstantThreshold().value(n=3)
    with pytest.raises(DimensionError, match=r"features: expected shape \(200, 2, 2\)"):
        DynamicThreshold(features=("1", "dq")).fit([r], [f[:, :, :1].repeat(3, axis=2)])
    with pytest.raises(DimensionError, match="residuals: expected at least one"):
        ConstantThreshold().fit([])
    with pytest.raises(ConfigError, match=r"quantile: expected a value in \(0, 1\]"):
        ConstantThreshold(quantile=0.0).fit([r])
    with pytest.raises(ConfigError, match="non-negative features"):
        tune_dynamic_threshold(np.abs(r[:, 0]), -f[:, 0], 0.01)
