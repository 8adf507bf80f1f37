"""The float32 batch form of the learned detectors (`learned.incremental`) against the exact float64 stream.

``LearnedDetector.score`` runs the float32 batch form by default: its probabilities are within
`FLOAT32_BOUND` of the stream's, its raw decisions are the stream's on every sample that is not a tie (an
exact probability within `TIE_TOL` of the threshold), and ``score`` gives the ties their exact value, so that
``predict`` decides as the stream on every sample. The float32 forms are deterministic: a sample's value does
not depend on the recording's length, on where its chunk starts, on the number of threads, or on whether the
window came from a recording or was given ready-made.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from learned import LearnedDetector, WindowSpec, make_windows
from learned.incremental import _CHUNK32, FLOAT32_BOUND, TIE_TOL, _act32, build_incremental
from learned.models import MODEL_NAMES, build_model
from learned.synthetic import synthetic_recording
from learned.training import seeded_model
from vsadyn import ConfigError, DimensionError

torch.set_num_threads(1)

CASES = [(name, {}, 11, 10) for name in MODEL_NAMES] + [
    ("MD-CNN", {"shared": False}, 11, 10),
    ("MAD-CNN", {"attention": "joints"}, 11, 10),
    ("MAD-CNN", {"extra_fc": True}, 11, 10),
    ("MAD-CNN", {}, 13, 1),
    ("MA-CNN", {}, 9, 7),
    ("1D-CNN", {}, 8, 2),
    ("MNN", {}, 5, 4),
]


def _net(name: str, opts: dict, n_points: int, nc: int) -> torch.nn.Module:
    m = seeded_model(lambda: build_model(name, n_channels=nc, n_points=n_points, **opts), 3)
    m.train()
    with torch.no_grad():  # non-trivial BatchNorm running statistics
        for _ in range(3):
            m(torch.rand(256, m.n_joints * nc, n_points) * 3 - 1)
    return m.eval()


def _windows64(feats: np.ndarray, spec: WindowSpec) -> np.ndarray:
    """Float64 windows (N, C, T) of features (N, nj, nc) with edge padding, as `make_windows` builds them."""
    flat = feats.reshape(len(feats), -1)
    src = np.concatenate([np.repeat(flat[:1], spec.span - 1, axis=0), flat])
    view = np.lib.stride_tricks.sliding_window_view(src, spec.span, axis=0)[:, :, ::spec.spacing]
    return np.ascontiguousarray(view)


def _decisions_outside_ties(p32: np.ndarray, p64: np.ndarray, thr: float) -> int:
    """Samples that are not ties where the float32 decision differs from the exact one."""
    tie = np.abs(p64 - thr) < TIE_TOL
    return int(((p32 > thr) != (p64 > thr))[~tie].sum())


@pytest.mark.parametrize("name, opts, n_points, spacing", CASES, ids=[f"{n}-{o}-{t}x{s}" for n, o, t, s in CASES])
def test_float32_batch_within_the_bound_and_its_forms_agree(name, opts, n_points, spacing):
    nc = 3 if name == "Hybrid" else 2
    m = _net(name, opts, n_points, nc)
    spec = WindowSpec(n_points, spacing)
    rng = np.random.default_rng(1)
    n = 3 * _CHUNK32 + 37  # chunks, and a shorter last one
    feats = rng.random((n, 2, nc)) * 2.0 - 0.5
    feats[40:40 + 2 * spec.span] = feats[40]  # a constant stretch: pooled pairs tie
    inc = build_incremental(m, spacing, np.zeros((2, nc)), np.ones((2, nc)))
    p64 = inc.probability_batch(feats)
    p32 = inc.probability_batch32(feats)
    assert p32.dtype == np.float64 and p32.shape == (n,)
    assert 0.0 < np.abs(p32 - p64).max() < FLOAT32_BOUND  # float32 rounding, not the float64 form
    thr = float(np.median(p64))  # a threshold that splits the samples
    assert _decisions_outside_ties(p32, p64, thr) == 0
    # the window form on the recording's windows: the same values, bit for bit
    assert np.array_equal(inc.window_probability32(_windows64(feats, spec)), p32)
    # a prefix (its last chunk shorter, cut inside a chunk): the same values, bit for bit (causal)
    k = _CHUNK32 + 211
    assert np.array_equal(inc.probability_batch32(feats[:k]), p32[:k])
    # exact values of chosen samples, each from its own window
    idx = np.array([n - 1, 0, 3, 40 + spec.span, 41 + spec.span, 700, 3])
    assert np.array_equal(inc.probability_at(feats, idx), p64[idx])


def test_float32_batch_does_not_depend_on_the_threads():
    m = _net("MAD-CNN", {}, 11, 2)
    inc = build_incremental(m, 10, np.zeros((2, 2)), np.ones((2, 2)))
    rng = np.random.default_rng(4)
    feats = rng.random((9 * _CHUNK32 + 5, 2, 2))  # enough chunks for two threads (four each at least)
    one = inc.probability_batch32(feats, threads=1)
    assert np.array_equal(inc.probability_batch32(feats, threads=2), one)
    assert np.array_equal(inc.probability_batch32(feats, threads=3), one)
    assert np.array_equal(inc.probability_batch32(feats), one)  # and again: deterministic
    win = _windows64(feats, WindowSpec(11, 10))
    assert np.array_equal(inc.window_probability32(win, threads=2), one)


def test_the_float32_gelu_is_within_its_stated_error():
    x = np.linspace(-12.0, 12.0, 240_001).astype(np.float32)
    y = x.copy().reshape(1, -1)
    _act32(y, 1, y.shape[1], 2)
    x64 = x.astype(np.float64)
    exact = np.array([0.5 * v * (1.0 + math.erf(v / math.sqrt(2.0))) for v in x64])
    assert np.abs(y[0] - exact).max() < 1e-6  # 9.3e-7 near -5.6: 1 + erf cancels in float32
    r = x.copy().reshape(1, -1)
    _act32(r, 1, r.shape[1], 1)
    assert np.array_equal(r[0], np.maximum(x, 0.0))


# ---------------------------------------------------------------- a trained detector on a realistic recording


@pytest.fixture(scope="module")
def trained():
    train = [synthetic_recording(20.0, seed=41, event_rate=1.0, name="tr1"),
             synthetic_recording(20.0, seed=42, event_rate=1.0, name="tr2")]
    det = LearnedDetector("MAD-CNN", epochs=3, seed=0, threads=1).fit(train)
    rec = synthetic_recording(8.0, seed=43, event_rate=2.0, name="te")
    assert rec.n_events >= 5
    return det, rec


def _stream(det: LearnedDetector, rec) -> tuple[np.ndarray, np.ndarray]:
    s = det.stream()
    steps, ps = [], []
    for x in rec.samples():
        steps.append(s.step(x))
        ps.append(s.last_score())
    return np.array(steps), np.array(ps)


def test_score_decides_as_the_stream_on_every_sample(trained):
    det, rec = trained
    steps, ps = _stream(det, rec)
    assert 0.05 < steps.mean() < 0.95  # the network decides both ways
    # the exact form: the stream's probabilities bit for bit
    assert np.array_equal(det.score(rec, precision="float64"), ps)
    assert np.array_equal(det.predict(rec, precision="float64"), steps)
    # the default float32 form: within the bound, and the stream's decisions
    p = det.score(rec)
    assert p.dtype == np.float64 and np.all((p >= 0.0) & (p <= 1.0))
    diff = np.abs(p - ps)
    assert 0.0 < diff.max() < FLOAT32_BOUND
    assert np.array_equal(det.predict(rec), steps)
    assert np.array_equal(p > det.threshold, steps)
    # its raw float32 decisions: the stream's outside ties
    feats = det._normalised(rec, det._checked_raw(rec, det.window_))
    p32 = det._incremental.probability_batch32(feats)
    assert _decisions_outside_ties(p32, ps, det.threshold) == 0
    band = np.abs(p32 - det.threshold) < TIE_TOL
    assert np.array_equal(p[band], ps[band]) and np.array_equal(p[~band], p32[~band])
    # the ready-made windows' form: the float32 values, bit for bit (to the windows' rounding in float32)
    assert np.array_equal(det.score_windows(_windows64(feats, det.window_)), p32)
    np.testing.assert_allclose(det.score_windows(make_windows(feats, det.window_)), p32, atol=FLOAT32_BOUND, rtol=0)
    assert np.array_equal(det.score(rec), p)  # deterministic
    assert np.array_equal(det.score(rec.slice(0, 3001)), p[:3001])  # causal, value for value


def test_ties_get_the_exact_value(trained):
    """Thresholds at an exact probability of the stream: the sample is a tie (|p - threshold| = 0)."""
    det, rec = trained
    _, ps = _stream(det, rec)
    mid = np.flatnonzero((ps > 0.2) & (ps < 0.8))
    assert mid.size >= 3
    for k in mid[[0, mid.size // 2, -1]]:
        tied = copy.deepcopy(det)
        tied.threshold = float(ps[k])
        steps, again = _stream(tied, rec)
        assert np.array_equal(again, ps)
        p = tied.score(rec)
        assert p[k] == ps[k] and not steps[k]  # exact, and not above the threshold it equals
        assert np.array_equal(tied.predict(rec), steps)


def test_bad_precision_and_indices(trained):
    det, rec = trained
    with pytest.raises(ConfigError, match=r"precision: expected one of \['float32', 'float64'\], got 'float16'"):
        det.score(rec, precision="float16")
    with pytest.raises(ConfigError, match="precision"):
        det.predict(rec, precision=None)
    feats = det._normalised(rec, det._checked_raw(rec, det.window_))
    with pytest.raises(DimensionError, match=r"index: expected samples in \[0, 8000\), got -1 to 3"):
        det._incremental.probability_at(feats, [3, -1])
    with pytest.raises(DimensionError, match="feats: expected 4 values per sample"):
        det._incremental.probability_batch32(np.zeros((10, 3)))
    with pytest.raises(DimensionError, match=r"windows: expected shape \(B, 4, 11\)"):
        det._incremental.window_probability32(np.zeros((10, 4, 10)))
