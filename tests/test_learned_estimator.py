"""`learned.estimator`: the causal torque estimator trained on collision-free data.

The recordings here are built in the test from closed-form signals (no
simulator): a 1-joint pendulum-like arm whose target is an exactly known
function of the inputs, and a 2-joint arm for the stream, causality, seed,
checkpoint and bad-input checks.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from learned import EstimatorStream, TorqueEstimator
from learned.estimator import _PREDICT_CHUNK, ESTIMATOR_FORMAT, INPUT_CLIP, _build_net, checkpoint_digest
from vsadyn import (
    CheckpointError,
    ConfigError,
    DimensionError,
    NonFiniteError,
    NotFittedError,
    Recording,
    SignalError,
    TimeAxisError,
    TrainingDataError,
)

torch.set_num_threads(1)

#: the pendulum-like target: a * ddq_ref + b * sin(q) + c * tanh(dq / 0.01) [N m]
A, B, C = 0.4, 3.0, 0.6
#: the estimator must predict the held-out target to this fraction of its standard deviation
PHYSICS_RMSE_FRACTION = 0.10


def _multisine(t: np.ndarray, rng: np.random.Generator, nj: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration of a sum of three sines per joint (exact derivatives)."""
    f = rng.uniform(0.15, 0.8, (3, nj))
    a = rng.uniform(0.2, 0.6, (3, nj))
    ph = rng.uniform(0.0, 2 * np.pi, (3, nj))
    w = 2 * np.pi * f
    arg = w[None] * t[:, None, None] + ph[None]
    q = (a[None] * np.sin(arg)).sum(axis=1)
    dq = (a[None] * w[None] * np.cos(arg)).sum(axis=1)
    ddq = -(a[None] * w[None] ** 2 * np.sin(arg)).sum(axis=1)
    return q, dq, ddq


def pendulum(duration: float, seed: int, fs: float = 200.0, noise: float = 0.02) -> tuple[Recording, np.ndarray]:
    """A 1-joint recording and its clean target ``A ddq_ref + B sin(q) + C tanh(dq / 0.01)``.

    ``tau_J`` is the clean target plus Gaussian noise of ``noise`` N m.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration * fs))) / fs
    q_ref, dq_ref, ddq_ref = _multisine(t, rng, 1)
    q = q_ref + rng.normal(0.0, 1e-4, q_ref.shape)
    dq = dq_ref + rng.normal(0.0, 5e-3, dq_ref.shape)
    clean = A * ddq_ref + B * np.sin(q) + C * np.tanh(dq / 0.01)
    tau_J = clean + rng.normal(0.0, noise, clean.shape)
    rec = Recording(t=t, q=q, dq=dq, tau_J=tau_J, q_ref=q_ref, dq_ref=dq_ref, ddq_ref=ddq_ref, fs=fs,
                    meta={"name": f"pendulum-{seed}"})
    return rec, clean


def arm2(n: int, seed: int, fs: float = 200.0, levels: bool = True) -> Recording:
    """A 2-joint recording with references, stiffness levels and an extra ``tau_model``; target ``tau_J``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    q_ref, dq_ref, ddq_ref = _multisine(t, rng, 2)
    q = q_ref + rng.normal(0.0, 1e-3, q_ref.shape)
    dq = dq_ref + rng.normal(0.0, 1e-2, q_ref.shape)
    tau_model = 0.3 * ddq_ref + 2.0 * np.cos(q)
    tau_J = tau_model + 0.2 * np.tanh(dq / 0.05) + 0.1 * ddq_ref[:, ::-1] + rng.normal(0.0, 0.02, q.shape)
    lv = np.where(t[:, None] < t[-1] / 2, 4, 2) * np.ones((1, 2), dtype=np.int8) if levels else None
    return Recording(t=t, q=q, dq=dq, tau_J=tau_J, q_ref=q_ref, dq_ref=dq_ref, ddq_ref=ddq_ref,
                     stiffness_level=lv, extras={"tau_model": tau_model}, fs=fs, meta={"name": f"arm2-{seed}"})


def _replace(rec: Recording, **arrays) -> Recording:
    """A copy of ``rec`` with some arrays replaced (``extras`` copied)."""
    kw = {f.name: getattr(rec, f.name) for f in dataclasses.fields(rec)}
    kw["extras"] = dict(rec.extras)
    kw.update(arrays)
    return Recording(**kw)


def _stream_all(est: TorqueEstimator, samples) -> np.ndarray:
    s = est.stream()
    return np.array([s.step(x) for x in samples], dtype=np.float64)


INPUTS5 = ("q", "dq", "ddq_ref", "level", "tau_model")


@pytest.fixture(scope="module")
def train2() -> list[Recording]:
    return [arm2(3000, seed=1), arm2(2000, seed=2)]


@pytest.fixture(scope="module")
def est5(train2) -> TorqueEstimator:
    """Five inputs (a field, a reference, the level, an extra), 5 points spaced 3 samples apart."""
    return TorqueEstimator(channels=INPUTS5, n_points=5, spacing=3, hidden=(32, 16), epochs=3, batch_size=256,
                           seed=0, threads=1).fit(train2, [r.tau_J for r in train2])


@pytest.fixture(scope="module")
def est_default(train2) -> TorqueEstimator:
    """The default layout (q, dq, dq_ref, ddq_ref; 8 points, spacing 1; (64, 64))."""
    return TorqueEstimator(epochs=2, seed=3, threads=1).fit(train2, [r.tau_J for r in train2])


@pytest.fixture(scope="module")
def test2() -> Recording:
    return arm2(_PREDICT_CHUNK + 904, seed=9)  # 5000 samples: crosses a chunk boundary of `predict`


# ------------------------------------------------------------------ physics


def test_learns_a_known_function_of_its_inputs():
    train = [pendulum(40.0, seed=s) for s in (1, 2, 3)]
    held_out, clean = pendulum(20.0, seed=4)
    est = TorqueEstimator(epochs=30, batch_size=256, seed=0, threads=1)
    est.fit([r for r, _ in train], [r.tau_J for r, _ in train])
    pred = est.predict(held_out)
    assert pred.shape == (held_out.n_samples, 1) and pred.dtype == np.float64
    rmse = float(np.sqrt(np.mean((pred - clean) ** 2)))
    assert rmse < PHYSICS_RMSE_FRACTION * float(np.std(clean)), (rmse, float(np.std(clean)))
    # the validation figures are in target units and consistent with the held-out error's order
    assert est.val_rmse_.shape == (1,) and 0 < est.val_rmse_[0] < 2 * PHYSICS_RMSE_FRACTION * np.std(clean)
    assert len(est.history_["train"]) == len(est.history_["val"]) == 30
    assert est.best_epoch_ == int(np.argmin(est.history_["val"]))


def test_numpy_inference_follows_the_trained_network(est_default, test2):
    """The exact fixed-point inference stays within 1e-4 target standard deviations of the float64 network."""
    est = est_default
    z = np.clip((est._raw(test2) - est.in_mean_) / est.in_std_, -INPUT_CLIP, INPUT_CLIP).reshape(test2.n_samples, -1)
    idx = np.maximum(np.arange(test2.n_samples)[:, None] + est.window_.offsets[None, :], 0)
    net = _build_net(z.shape[1] * est.window_.n_points, est.hidden, 2).double()
    net.load_state_dict({k: v.double() for k, v in est.net_.state_dict().items()})
    with torch.no_grad():
        ref = net(torch.from_numpy(z[idx].reshape(test2.n_samples, -1))).numpy() * est.out_std_ + est.out_mean_
    err = np.abs(est.predict(test2) - ref).max(axis=0) / est.out_std_
    assert np.all(err < 1e-4), err


# ------------------------------------------------------------------- stream


@pytest.mark.parametrize("which", ["est5", "est_default"])
def test_stream_equals_predict_bit_for_bit(which, request, test2):
    est = request.getfixturevalue(which)
    batch = est.predict(test2)
    samples = list(test2.samples())
    stream = _stream_all(est, samples)
    assert stream.shape == batch.shape == (5000, 2)
    assert np.array_equal(stream, batch)  # every sample, the padded start and the chunk boundary included
    assert est.window_.span > 1 and not np.array_equal(batch[0], batch[est.window_.span])
    # a reset stream starts over with a padded window
    s = est.stream()
    for x in samples[:50]:
        s.step(x)
    s.reset()
    assert s.prediction is None and not s.fault
    assert np.array_equal(np.array([s.step(x) for x in samples[100:400]]), est.predict(test2.slice(100, 400)))


def _reference_stream(est: TorqueEstimator, rec: Recording, n: int) -> np.ndarray:
    """The first ``n`` predictions of the exact inference, written out in Python floats: each sample's window
    (edge padded), normalised, clipped and rounded to the first grid; each layer's sum by ``math.fsum`` (its
    exact value, which the grids make a float64) and ``rint(math.tanh(s) * scale) * unit`` between layers."""
    raw = est._raw(rec)  # (N, nj, nc)
    nj, nc = raw.shape[1:]
    layers = est._infer.layers
    g0 = layers[0]
    out = np.empty((n, nj))
    for k in range(n):
        x = []
        for off in est.window_.offsets:  # oldest first, time-major: (point, joint, channel)
            for j in range(nj):
                for c in range(nc):
                    z = (float(raw[max(k + int(off), 0), j, c]) - float(est.in_mean_[j, c])) / float(est.in_std_[j, c])
                    z = min(max(z, -INPUT_CLIP), INPUT_CLIP)
                    x.append(float(np.rint(z * g0.x_scale)) * g0.x_unit)
        for i, layer in enumerate(layers):
            s = [math.fsum([float(layer.b[o])] + [xi * float(layer.w[m, o]) for m, xi in enumerate(x)])
                 for o in range(layer.w.shape[1])]
            if i < len(layers) - 1:
                nxt = layers[i + 1]
                x = [float(np.rint(math.tanh(v) * nxt.x_scale)) * nxt.x_unit for v in s]
            else:
                x = s
        out[k] = [x[j] * float(est.out_std_[j]) + float(est.out_mean_[j]) for j in range(nj)]
    return out


@pytest.mark.parametrize("which", ["est5", "est_default"])
def test_stream_equals_a_straightforward_reference(which, request, test2):
    """The compiled step (one call: checks, normalisation, ring, the exact layers, the fast tanh) gives the
    Python-float reference's predictions bit for bit, the padded start included."""
    est = request.getfixturevalue(which)
    n = 60 if which == "est_default" else 200
    ref = _reference_stream(est, test2, n)
    got = _stream_all(est, list(test2.samples())[:n])
    assert np.array_equal(got.view(np.uint64), ref.view(np.uint64))
    assert np.unique(ref[:, 0]).size > n // 2  # the predictions move


def test_tanh_on_grid_is_the_library_tanh_rounded():
    """The fast ``rint(tanh(s) * scale) * unit`` equals the one through ``math.tanh`` bit for bit (sign of zero
    included), value by value: on the values a network forms (where the fast form stands), on values whose tanh
    lies next to a rounding boundary of the grid (where it must hand over to ``math.tanh``), at the extremes and
    for several grids; and its error is far inside the margin that decides."""
    from observers._kernels import TANH_MARGIN, _tanh_fast, tanh_on_grid

    def ref(x, scale, unit):
        return np.array([float(np.rint(math.tanh(float(v)) * scale)) * unit for v in x])

    rng = np.random.default_rng(11)
    for e in (23, 10, 30, 44):
        scale, unit = 2.0 ** e, 2.0 ** -e
        typical = np.concatenate([rng.normal(0.0, 0.7, 40000), rng.normal(0.0, 4.0, 4000), rng.normal(0.0, 1e-6, 500),
                                  [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 19.0, -19.0, 42.0, 400.0, -400.0,
                                   1e300, np.inf, -np.inf]])
        for a in range(0, typical.size, 64):  # the network's layer widths
            x = typical[a:a + 64]
            got = np.empty_like(x)
            near = tanh_on_grid(x, got, scale, unit)
            assert np.array_equal(got.view(np.uint64), ref(x, scale, unit).view(np.uint64)), (e, a)
            assert near == x.size if e == 44 else near < 4  # a grid finer than 2**-38: the library decides
        k = rng.integers(-2 ** min(e, 40) + 1, 2 ** min(e, 40) - 1, 400).astype(np.float64)
        edge = np.arctanh((k + 0.5) * unit)  # tanh(edge) * scale is within a few ulp of k + 1/2
        for x in np.concatenate([edge, np.nextafter(edge, np.inf), np.nextafter(edge, -np.inf)]):
            got = np.empty(1)
            assert tanh_on_grid(np.array([x]), got, scale, unit) == 1
            assert got.view(np.uint64)[0] == ref([x], scale, unit).view(np.uint64)[0], (e, x)
    # the fast form's own error: far inside the margin (5e-15 in the worst case of its rounding errors)
    x = np.abs(np.concatenate([rng.normal(0.0, 2.0, 20000), rng.uniform(0.0, 1e-3, 2000), [0.0, 41.0, 42.0, 1e9]]))
    err = max(abs(_tanh_fast(float(v)) - math.tanh(float(v))) for v in x)
    assert err < 1e-15 < TANH_MARGIN / 100


def test_compiled_form_for_a_host(est5, test2):
    """`compiled_network` hands a host its own copy of the constants and says how to read each channel."""
    s = est5.stream()
    wts, lay, readers = s.compiled_network()
    assert readers == (("field", "q"), ("field", "dq"), ("field", "ddq_ref"), ("level", ""), ("extra", "tau_model"))
    assert wts.dtype == np.float64 and lay.dtype == np.int64 and int(lay[11]) == wts.size
    wts[:] = 0.0  # a copy: the stream is unchanged
    assert s.step(test2.sample(0)) == tuple(est5.predict(test2.slice(0, 1))[0].tolist())


def test_spacing_in_seconds_is_converted_at_the_training_rate(train2):
    est = TorqueEstimator(channels=("q", "dq"), n_points=3, spacing_s=0.0149, hidden=(8,), epochs=1,
                          threads=1).fit(train2[:1], [train2[0].tau_J])
    assert est.window_.spacing == 3  # 0.0149 s at 200 Hz = 2.98 samples
    assert np.array_equal(est.predict_stream(train2[1]), est.predict(train2[1]))


def test_stream_step_returns_nj_floats(est5, test2):
    s = est5.stream()
    assert isinstance(s, EstimatorStream)
    y = s.step(test2.sample(0))
    assert isinstance(y, tuple) and len(y) == 2 and all(type(v) is float for v in y)


def test_stream_takes_channels_that_are_views_of_any_layout(est5, test2):
    """A robot's sample may hand a channel as a strided view (a column of a wider log, a Fortran-ordered
    array): the stream reads it as the contiguous copy, the same prediction bit for bit."""
    a, b = est5.stream(), est5.stream()
    wide = np.asfortranarray(np.c_[test2.q, test2.dq, test2.q])  # q and dq as non-contiguous row views
    for k in range(0, 600, 7):
        x = test2.sample(k)
        v = dataclasses.replace(x, q=wide[k, 0:2], dq=wide[k, 2:4])
        assert not v.q.flags.c_contiguous or not v.dq.flags.c_contiguous
        assert a.step(x) == b.step(v) and not b.fault


# ---------------------------------------------------------------- causality


def test_changing_the_future_does_not_change_the_past(est5, test2):
    k = 1234
    rng = np.random.default_rng(5)
    later = _replace(test2, q=np.where(np.arange(test2.n_samples)[:, None] > k, test2.q + 0.3, test2.q),
                     dq=np.concatenate([test2.dq[:k + 1], rng.normal(size=(test2.n_samples - k - 1, 2))]),
                     extras={"tau_model": np.concatenate([test2.extras["tau_model"][:k + 1],
                                                          np.zeros((test2.n_samples - k - 1, 2))])})
    a, b = est5.predict(test2), est5.predict(later)
    assert np.array_equal(a[:k + 1], b[:k + 1])
    assert not np.array_equal(a[k + 1:], b[k + 1:])
    # a recording cut after k predicts the same up to k
    assert np.array_equal(est5.predict(test2.slice(0, k + 1)), a[:k + 1])


# ------------------------------------------------------------------- seeds


def test_same_seed_same_weights_other_seed_other_weights(train2, est5, test2):
    again = TorqueEstimator(channels=INPUTS5, n_points=5, spacing=3, hidden=(32, 16), epochs=3, batch_size=256,
                            seed=0, threads=1).fit(train2, [r.tau_J for r in train2])
    for k, v in est5.net_.state_dict().items():
        assert torch.equal(v, again.net_.state_dict()[k]), k
    assert np.array_equal(est5.predict(test2), again.predict(test2))
    assert est5.history_ == again.history_
    other = TorqueEstimator(channels=INPUTS5, n_points=5, spacing=3, hidden=(32, 16), epochs=3, batch_size=256,
                            seed=1, threads=1).fit(train2, [r.tau_J for r in train2])
    assert not torch.equal(est5.net_[0].weight, other.net_[0].weight)
    assert not np.array_equal(est5.predict(test2), other.predict(test2))


def test_max_train_samples_takes_an_even_subset(train2):
    est = TorqueEstimator(channels=("q",), n_points=4, hidden=(4,), epochs=1, max_train_samples=500,
                          threads=1).fit(train2, [r.tau_J for r in train2])
    assert est.n_train_windows_ + est.n_val_windows_ == 500 and est.n_val_windows_ == 50
    full = TorqueEstimator(channels=("q",), n_points=4, hidden=(4,), epochs=1, threads=1).fit(
        train2, [r.tau_J for r in train2])
    assert full.n_train_windows_ + full.n_val_windows_ == (3000 - 3) + (2000 - 3)


# ------------------------------------------------------------- checkpoints


def test_save_load_round_trip(est5, test2, tmp_path):
    path = est5.save(tmp_path / "sub" / "est.pt")
    assert path.is_file() and not list(path.parent.glob(".*.tmp"))
    back = TorqueEstimator.load(path)
    assert back.get_params() == est5.get_params()
    assert back.window_ == est5.window_ and back.n_joints_ == 2 and back.fs_ == est5.fs_
    assert back.history_ == est5.history_ and back.best_epoch_ == est5.best_epoch_
    np.testing.assert_array_equal(back.val_rmse_, est5.val_rmse_)
    # the validation target's RMS too: a loaded (or cached) fit reports the same held-out share as the fit
    np.testing.assert_array_equal(back.val_target_rms_, est5.val_target_rms_)
    assert np.all(back.val_target_rms_ > 0)
    pred = est5.predict(test2)
    assert np.array_equal(back.predict(test2), pred)
    assert np.array_equal(_stream_all(back, list(test2.samples())[:600]), pred[:600])
    ck = torch.load(path, weights_only=True)
    assert ck["format"] == ESTIMATOR_FORMAT and ck["version"] == 1


def _old_names(params: dict) -> dict:
    """Settings as a checkpoint written before the renames stores them (``inputs``, ``n_threads``)."""
    old = dict(params)
    old["inputs"], old["n_threads"] = old.pop("channels"), old.pop("threads")
    return old


def test_a_checkpoint_written_before_the_renames_loads(est5, test2, tmp_path):
    ck = torch.load(est5.save(tmp_path / "new.pt"), weights_only=True)
    assert "channels" in ck["params"] and "inputs" not in ck["params"]
    old = tmp_path / "old.pt"
    torch.save({**ck, "params": _old_names(ck["params"])}, old)  # the digest covers the tensors only
    back = TorqueEstimator.load(old)
    assert back.channels == est5.channels and back.threads == est5.threads
    assert back.get_params() == est5.get_params()
    pred = est5.predict(test2)
    assert np.array_equal(back.predict(test2), pred)
    assert np.array_equal(_stream_all(back, list(test2.samples())[:600]), pred[:600])
    # an unfitted template nested in a detector's JSON file, as written before the renames
    template = TorqueEstimator._from_json_state({"params": _old_names(est5.get_params())}, "det.json")
    assert template.get_params() == est5.get_params()
    both = tmp_path / "both.pt"
    torch.save({**ck, "params": {**ck["params"], "inputs": list(est5.channels)}}, both)
    with pytest.raises(CheckpointError, match="hold both 'inputs' .the old name. and 'channels'"):
        TorqueEstimator.load(both)

def test_bad_checkpoints_raise_checkpoint_error(est5, tmp_path):
    good = est5.save(tmp_path / "good.pt")
    data = good.read_bytes()
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        TorqueEstimator.load(tmp_path / "missing.pt")
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated, corrupted"):
        TorqueEstimator.load(cut)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(np.random.default_rng(0).bytes(4000))
    with pytest.raises(CheckpointError, match="truncated, corrupted"):
        TorqueEstimator.load(junk)
    flipped = bytearray(data)
    at = data.find(est5.net_[0].weight.detach().numpy().tobytes()[:64])  # inside the first layer's weights
    assert at > 0
    flipped[at:at + 64] = bytes(64)
    bad = tmp_path / "flipped.pt"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match="checksum does not match"):
        TorqueEstimator.load(bad)

    ck = torch.load(good, weights_only=True)

    def variant(name, **changes):  # a consistent file (checksum updated) with other contents
        p = tmp_path / f"{name}.pt"
        new = {**ck, **changes}
        new["sha256"] = checkpoint_digest(new)
        torch.save(new, p)
        return p

    with pytest.raises(CheckpointError, match="expected a learned.estimator checkpoint, got 'learned.checkpoint'"):
        TorqueEstimator.load(variant("other", format="learned.checkpoint"))
    with pytest.raises(CheckpointError, match="expected learned.estimator version 1, got 2"):
        TorqueEstimator.load(variant("v2", version=2))
    sd = dict(ck["state_dict"])
    sd["0.weight"] = torch.zeros(32, 7)
    with pytest.raises(CheckpointError, match="weights do not match the stored architecture"):
        TorqueEstimator.load(variant("shape", state_dict=sd))
    with pytest.raises(CheckpointError, match="weights do not match the stored architecture"):
        TorqueEstimator.load(variant("hidden", params={**ck["params"], "hidden": [32, 32]}))
    with pytest.raises(CheckpointError, match=r"in_std: expected shape \(2, 5\)"):
        TorqueEstimator.load(variant("norm", in_std=torch.ones(2, 4, dtype=torch.float64)))
    with pytest.raises(CheckpointError, match="lacks"):
        TorqueEstimator.load(_without(tmp_path, ck, "state_dict"))
    plain = tmp_path / "plain.pt"
    torch.save([1, 2, 3], plain)
    with pytest.raises(CheckpointError, match="expected a learned.estimator checkpoint"):
        TorqueEstimator.load(plain)


def _without(tmp_path, ck: dict, key: str):
    p = tmp_path / f"without-{key}.pt"
    torch.save({k: v for k, v in ck.items() if k != key}, p)
    return p


# --------------------------------------------------------------- bad inputs


def test_bad_inputs_raise_specific_errors(train2, est5):
    rec = train2[0]
    small = dict(channels=("q", "dq"), n_points=3, hidden=(4,), epochs=1, threads=1)
    nan = rec.tau_J.copy()
    nan[17, 1] = np.nan
    with pytest.raises(NonFiniteError, match=r"targets\[0\]: expected finite values, got nan at sample 17, joint 1"):
        TorqueEstimator(**small).fit([rec], [nan])
    with pytest.raises(DimensionError, match=r"targets\[0\]: expected shape \(3000, 2\), got \(3000, 1\)"):
        TorqueEstimator(**small).fit([rec], [rec.tau_J[:, :1]])
    with pytest.raises(DimensionError, match=r"targets\[0\]: expected shape \(3000, 2\), got \(2999, 2\)"):
        TorqueEstimator(**small).fit([rec], [rec.tau_J[1:]])
    with pytest.raises(TrainingDataError, match="expected at least one training recording"):
        TorqueEstimator(**small).fit([], [])
    with pytest.raises(TrainingDataError, match=r"expected one array per recording \(2\), got 1"):
        TorqueEstimator(**small).fit(train2, [rec.tau_J])
    other_rate = _replace(train2[1], t=train2[1].t / 2, fs=400.0)
    with pytest.raises(TrainingDataError, match="expected fs=200.0 Hz like the first, got 400.0"):
        TorqueEstimator(**small).fit([rec, other_rate], [rec.tau_J, other_rate.tau_J])
    hit = _replace(rec, label=(np.arange(rec.n_samples) // 100 == 7).astype(np.int8))
    with pytest.raises(TrainingDataError, match="expected collision-free training data, got 1 labelled"):
        TorqueEstimator(**small).fit([hit], [rec.tau_J])
    with pytest.raises(SignalError, match="no signal 'theta'"):
        TorqueEstimator(channels=("q", "theta"), epochs=1).fit([rec], [rec.tau_J])
    nolevel = _replace(rec, stiffness_level=None)
    with pytest.raises(SignalError, match="no signal 'level'"):
        TorqueEstimator(channels=("q", "level"), epochs=1).fit([nolevel], [rec.tau_J])
    with pytest.raises(SignalError, match="no signal 'level'"):
        est5.predict(nolevel)
    with pytest.raises(ConfigError, match="ground truth"):
        TorqueEstimator(channels=("q", "tau_ext"), epochs=1).fit([rec], [rec.tau_J])
    with pytest.raises(ConfigError, match="hidden: expected"):
        TorqueEstimator(hidden=(0,), epochs=1).fit([rec], [rec.tau_J])
    with pytest.raises(TrainingDataError, match="at least 2 complete windows"):
        TorqueEstimator(**small).fit([rec.slice(0, 3)], [rec.tau_J[:3]])
    # prediction: another joint count, another rate, not fitted
    q3 = np.zeros((50, 3))
    three = Recording(t=np.arange(50) / 200.0, q=q3, dq=q3, fs=200.0, meta={"name": "three"})
    with pytest.raises(DimensionError, match="recording 'three': expected 2 joints as in training, got 3"):
        est5.predict(three)
    with pytest.raises(TimeAxisError, match="expected fs=200.0 Hz as in training"):
        est5.predict(other_rate)
    fresh = TorqueEstimator()
    with pytest.raises(NotFittedError, match="not fitted yet"):
        fresh.predict(rec)
    with pytest.raises(NotFittedError, match="not fitted yet"):
        fresh.stream()
    with pytest.raises(NotFittedError):
        fresh.save("never.pt")


# ---------------------------------------------------------- dropped samples


def test_stream_faults_on_a_bad_sample_and_recovers(est5, test2):
    samples = list(test2.samples())
    s = est5.stream()
    dropped = dataclasses.replace(samples[0], valid=False)
    assert s.step(dropped) is None and s.fault  # nothing to hold before the first good sample
    out = [s.step(x) for x in samples[:300]]
    assert not s.fault
    k = 300
    prev = out[-1]
    bad = [dataclasses.replace(samples[k], valid=False),
           dataclasses.replace(samples[k], q=np.array([np.nan, 0.0])),
           dataclasses.replace(samples[k], dq=np.zeros(3)),
           dataclasses.replace(samples[k], extras={}),
           dataclasses.replace(samples[k], stiffness_level=None)]
    for x in bad:
        assert s.step(x) == prev and s.fault  # the previous prediction, held
    y = s.step(samples[k + 1])
    assert not s.fault and y is not None and y != prev
    rest = [y] + [s.step(x) for x in samples[k + 2:600]]
    # the bad samples did not enter the buffer: the stream equals predict on the recording without sample k
    keep = np.r_[0:k, k + 1:600]
    cut = Recording(t=test2.t[keep], q=test2.q[keep], dq=test2.dq[keep], ddq_ref=test2.ddq_ref[keep],
                    stiffness_level=test2.stiffness_level[keep], extras={"tau_model": test2.extras["tau_model"][keep]},
                    fs=test2.fs)
    ref = est5.predict(cut)
    assert np.array_equal(np.array(out), ref[:k])
    assert np.array_equal(np.array(rest), ref[k:])
