"""The incremental networks of `learned.incremental`: each window's columns computed once, batch equal to stream.

Every architecture (and the options that change its structure: unshared
branches, attention over the joints, the extra layer) is compiled from a module
with non-trivial BatchNorm statistics and checked against an independent
computation, the module itself in float64 on windows built by
`learned.windows`; the stream is checked against the batch form bit for bit on
recordings long enough to wrap every ring several times and to cross the batch
form's chunks, at window geometries whose edge columns and pooling pairs differ
(odd and even point counts, spacings 1 to 10, dilations larger than the pooled
map). A detector's stream equals ``score(precision="float64")`` bit for bit; the
default float32 ``score`` is checked against it in tests/test_learned_batch.py.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from learned import LearnedDetector, WindowSpec
from learned.incremental import _CHUNK, FLOAT32_BOUND, IncrementalNetwork, build_incremental
from learned.models import MODEL_NAMES, build_model
from learned.synthetic import synthetic_recording
from learned.training import seeded_model
from vsadyn import ConfigError, DimensionError

torch.set_num_threads(1)

#: the compiled float64 step against the module evaluated in float64 (different summation order only)
F64_TOL = 1e-10
#: against the float32 module
F32_TOL = 1e-5

CASES = [(name, {}, 11, 10) for name in MODEL_NAMES] + [
    ("MD-CNN", {"shared": False}, 11, 10),
    ("MAD-CNN", {"attention": "joints"}, 11, 10),
    ("MAD-CNN", {"extra_fc": True}, 11, 10),
    ("M-CNN", {}, 12, 3),
    ("MAD-CNN", {}, 13, 1),
    ("MA-CNN", {}, 9, 7),
    ("AD-CNN", {}, 11, 1),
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


def _windows64(feats: np.ndarray, spec: WindowSpec) -> torch.Tensor:
    """Float64 windows (N, C, T) of features (N, C) with edge padding, as `make_windows` builds them."""
    flat = feats.reshape(len(feats), -1)
    src = np.concatenate([np.repeat(flat[:1], spec.span - 1, axis=0), flat])
    view = np.lib.stride_tricks.sliding_window_view(src, spec.span, axis=0)[:, :, ::spec.spacing]
    return torch.from_numpy(np.ascontiguousarray(view))


@pytest.mark.parametrize("name, opts, n_points, spacing", CASES,
                         ids=[f"{n}-{o}-{t}x{s}" for n, o, t, s in CASES])
def test_batch_equals_the_module_and_stream_equals_batch(name, opts, n_points, spacing):
    nc = 3 if name == "Hybrid" else 2
    m = _net(name, opts, n_points, nc)
    spec = WindowSpec(n_points, spacing)
    rng = np.random.default_rng(1)
    n = max(4 * spec.span, 2 * _CHUNK) + 37  # every ring wraps several times; the batch crosses chunks
    feats = rng.random((n, 2, nc)) * 2.0 - 0.5
    feats[40:40 + 2 * spec.span] = feats[40]  # a constant stretch: pooled pairs tie
    lo, scale = rng.random((2, nc)), rng.random((2, nc)) + 0.5
    raw = feats * scale + lo
    inc = build_incremental(m, spacing, lo, scale)
    z = (raw - lo) / scale
    batch = inc.probability_batch(z)
    with torch.no_grad():
        ref64 = torch.softmax(copy.deepcopy(m).double()(_windows64(z, spec)), 1)[:, 1].numpy()
        ref32 = torch.softmax(m(_windows64(z, spec).float()), 1)[:, 1].numpy()
    np.testing.assert_allclose(batch, ref64, atol=F64_TOL, rtol=0)
    np.testing.assert_allclose(batch, ref32, atol=F32_TOL, rtol=0)
    st = inc.new_state()
    stream = np.array([inc.step(st, tuple(np.ascontiguousarray(raw[k].T))) for k in range(n)])
    assert np.array_equal(stream, batch)  # bit for bit, the padded start included
    assert inc.counts["classes"] >= 1


def test_each_step_computes_one_value_per_class():
    """MAD-CNN per joint: 3 first-layer columns (taps 1-2, all three, 0-1), 3 pooled pairs (the fourth, of two
    right-edge columns, feeds only the second layer's last column, which the second pool drops), 3 second-layer
    columns, 2 pooled maps and the fc; then the concatenation, the folded attention and the output layer."""
    inc = build_incremental(_net("MAD-CNN", {}, 11, 2), 10, np.zeros((2, 2)), np.ones((2, 2)))
    assert inc.counts["classes"] == 2 * (3 + 3 + 3 + 2 + 1) + 3
    assert inc.counts["ops"] == inc.counts["classes"]


def test_a_bad_row_leaves_the_stream_as_it_was():
    inc = build_incremental(_net("MAD-CNN", {}, 11, 2), 10, np.zeros((2, 2)), np.ones((2, 2)))
    rng = np.random.default_rng(2)
    rows = rng.random((300, 2, 2))
    a, b = inc.new_state(), inc.new_state()
    pa, pb = [], []
    for k, r in enumerate(rows):
        cols = tuple(np.ascontiguousarray(r.T))
        if k == 150:
            bad = (np.array([np.nan, 0.0]), cols[1])
            assert inc.step(a, bad) == -1.0
        pa.append(inc.step(a, cols))
        pb.append(inc.step(b, cols))
    assert pa == pb


@pytest.mark.parametrize("make, exc, msg", [
    (lambda: build_incremental(torch.nn.Linear(2, 2), 10, np.zeros((2, 2)), np.ones((2, 2))), ConfigError,
     "expected a learned.models architecture"),
    (lambda: build_incremental(build_model("MNN"), 10, np.zeros((2, 3)), np.ones((2, 3))), DimensionError,
     r"lo, scale: expected shape \(2, 2\)"),
])
def test_bad_networks_and_normalisations(make, exc, msg):
    with pytest.raises(exc, match=msg):
        make()


def test_batch_refuses_another_channel_count():
    inc = build_incremental(build_model("MNN").eval(), 10, np.zeros((2, 2)), np.ones((2, 2)))
    assert isinstance(inc, IncrementalNetwork)
    with pytest.raises(DimensionError, match="expected 4 values per sample"):
        inc.probability_batch(np.zeros((50, 6)))


@pytest.mark.parametrize("name", [n for n in MODEL_NAMES if n != "Hybrid"])
def test_detector_stream_equals_the_exact_score_bit_for_bit(name):
    det = LearnedDetector(name, epochs=1, threads=1, seed=0).fit([synthetic_recording(3.0, seed=31, event_rate=2.0)])
    rec = synthetic_recording(2.0, seed=32, event_rate=2.0)
    s = det.stream()
    steps, ps = [], []
    for x in rec.samples():
        steps.append(s.step(x))
        ps.append(s.last_score())
    assert np.array_equal(np.array(ps), det.score(rec, precision="float64"))
    assert np.array_equal(np.array(steps), det.predict(rec, precision="float64"))
    # the default float32 batch: within float32 rounding, the same decisions (tests/test_learned_batch.py)
    np.testing.assert_allclose(det.score(rec), np.array(ps), atol=FLOAT32_BOUND, rtol=0)
    assert np.array_equal(np.array(steps), det.predict(rec))


def test_a_dropped_sample_is_skipped_as_if_it_had_not_come():
    """The stream after a dropped sample equals the stream of the recording without it, bit for bit."""
    det = LearnedDetector("MAD-CNN", epochs=1, threads=1, seed=0).fit([synthetic_recording(3.0, seed=33)])
    rec = synthetic_recording(1.0, seed=34, event_rate=2.0)
    samples = list(rec.samples())
    k = 420
    with_drop, without = det.stream(), det.stream()
    for i, x in enumerate(samples):
        if i == k:
            dropped = copy.copy(x)
            dropped.valid = False
            with_drop.step(dropped)
            assert with_drop.fault
            continue
        with_drop.step(x)
        without.step(x)
        assert with_drop.last_score() == without.last_score(), i
    assert not with_drop.fault  # span valid samples have followed the gap
