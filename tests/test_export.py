"""Export of the learned detectors: ONNX (onnxruntime) and TorchScript against PyTorch, the ONNX stream, bad inputs.

Every test name contains ``onnx`` (``pytest -k onnx`` selects them). The
networks are small: one epoch on a few seconds of synthetic data.
"""

from __future__ import annotations

import copy
import json
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

from learned import HybridDetector, LearnedDetector, TorqueEstimator  # noqa: E402
from learned.export import (  # noqa: E402
    METADATA_KEY,
    OnnxStream,
    export_module,
    export_onnx,
    export_torchscript,
    onnx_session,
    raw_windows,
)
from learned.models import MODEL_NAMES  # noqa: E402
from learned.synthetic import synthetic_recording  # noqa: E402
from observers import MomentumObserverDetector  # noqa: E402
from vsadyn import CheckpointError, ConfigError, NotFittedError, Sample  # noqa: E402
from vsadyn.sim import nominal_arm  # noqa: E402

torch.set_num_threads(1)

LEARNED = dict(epochs=1, threads=1, seed=0)
#: ONNX and TorchScript against the detector's own PyTorch scores (float32 networks)
TOL = 1e-5
#: distance of every score from a test's decision threshold (float32's spacing at 0.5 is 6e-8)
DECISION_MARGIN = 5e-7
#: the estimator's exported float64 fixed-point inference against its predict [N m]
ESTIMATOR_TOL = 1e-9
ARCHITECTURES = [n for n in MODEL_NAMES if n != "Hybrid"] + ["Hybrid"]


@pytest.fixture(scope="module")
def data():
    return {"train": [synthetic_recording(2.0, seed=11, name="tr")],
            "test": synthetic_recording(1.5, seed=13, event_rate=2.0, name="te"),
            "free": synthetic_recording(3.0, seed=5, event_rate=0.0, name="free")}


@pytest.fixture(scope="module")
def fitted(data):
    """One fitted detector per architecture (the Hybrid with the momentum observer of the nominal arm)."""
    out = {n: LearnedDetector(n, **LEARNED).fit(data["train"]) for n in ARCHITECTURES if n != "Hybrid"}
    out["Hybrid"] = HybridDetector(arm_model=nominal_arm(), **LEARNED).fit(data["train"])
    return out


@pytest.fixture(scope="module")
def onnx_files(fitted, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("onnx")
    return {n: export_onnx(det, tmp / f"{n}.onnx") for n, det in fitted.items()}


@pytest.mark.parametrize("arch", ARCHITECTURES)
def test_onnx_and_torchscript_equal_pytorch(arch, fitted, onnx_files, data, tmp_path):
    det, rec = fitted[arch], data["test"]
    windows = raw_windows(det, rec)
    assert windows.shape == (rec.n_samples, det.n_joints_ * len(det.input_channels), det.window_.n_points)
    ref = det.score(rec)  # PyTorch (the folded eval-mode network) on the normalised windows
    session = onnx_session(onnx_files[arch])
    (inp,), (out,) = session.get_inputs(), session.get_outputs()
    assert (inp.name, inp.type, out.name) == ("windows", "tensor(double)", "probability")
    assert isinstance(inp.shape[0], str)  # a dynamic batch
    p = session.run(None, {"windows": windows})[0]
    assert p.shape == (rec.n_samples,)
    np.testing.assert_allclose(p, ref, atol=TOL, rtol=0)
    np.testing.assert_allclose(session.run(None, {"windows": windows[7:8]})[0], ref[7:8], atol=TOL, rtol=0)
    with torch.no_grad():
        np.testing.assert_allclose(export_module(det)(torch.from_numpy(windows)).numpy(), ref, atol=TOL, rtol=0)
    meta = json.loads(session.get_modelmeta().custom_metadata_map[METADATA_KEY])
    assert meta["architecture"] == det.model and meta["channels"] == list(det.input_channels)
    assert (meta["n_points"], meta["spacing"], meta["threshold"]) == (11, 10, 0.5)
    ts = torch.jit.load(str(export_torchscript(det, tmp_path / "det.pt")))
    with torch.no_grad():
        np.testing.assert_allclose(ts(torch.from_numpy(windows)).numpy(), ref, atol=TOL, rtol=0)


def test_onnx_fixed_batch_and_opset(fitted, tmp_path):
    det = fitted["MNN"]
    session = onnx_session(export_onnx(det, tmp_path / "mnn.onnx", batch=4, opset=18))
    assert session.get_inputs()[0].shape == [4, 4, 11]
    assert {o.domain: o.version for o in onnx.load(str(tmp_path / "mnn.onnx")).opset_import}[""] == 18


def test_onnx_estimator_equals_predict(data, tmp_path):
    free = data["free"]
    est = TorqueEstimator(channels=("q", "dq"), n_points=4, spacing=5, hidden=(16, 8), epochs=1, threads=1)
    est.fit([free], [free.tau_J])
    rec = data["test"]
    windows = raw_windows(est, rec)
    ref = est.predict(rec)
    session = onnx_session(export_onnx(est, tmp_path / "est.onnx"))
    assert session.get_outputs()[0].name == "prediction"
    np.testing.assert_allclose(session.run(None, {"windows": windows})[0], ref, atol=ESTIMATOR_TOL, rtol=0)
    ts = torch.jit.load(str(export_torchscript(est, tmp_path / "est.pt")))
    np.testing.assert_allclose(ts(torch.from_numpy(windows)).numpy(), ref, atol=ESTIMATOR_TOL, rtol=0)


def _split_threshold(det, rec):
    """A copy of ``det`` whose threshold lies in the widest gap between its scores on ``rec`` (10 % to 90 %).

    One epoch of training leaves the networks undecided (every score close to one value): at 0.5 their
    decisions may all be equal. The gap keeps every score `DECISION_MARGIN` away from the threshold, so
    that the float32 rounding in which ONNX and PyTorch differ cannot decide a sample.
    """
    p = np.sort(det.score(rec))
    mid = p[len(p) // 10: 9 * len(p) // 10]
    k = int(np.argmax(np.diff(mid)))
    assert mid[k + 1] - mid[k] > 2 * DECISION_MARGIN
    out = copy.deepcopy(det)
    out.threshold = float(0.5 * (mid[k] + mid[k + 1]))
    return out


@pytest.mark.parametrize("arch", ["MAD-CNN", "MNN", "Hybrid"])
def test_onnx_stream_decides_as_predict(arch, fitted, onnx_files, data):
    rec = data["test"]
    det = _split_threshold(fitted[arch], rec)
    st = OnnxStream(det, onnx_files[arch])
    got = np.array([st.step(s) for s in rec.samples()])
    expected = det.predict(rec)
    assert expected.any() and not expected.all()  # the comparison sees both decisions
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_allclose(st.last_score(), det.score(rec)[-1], atol=TOL)


def test_onnx_stream_treats_a_dropped_sample_as_the_detector_does(fitted, onnx_files, data):
    det, rec = fitted["MAD-CNN"], data["test"].slice(0, 400)
    samples = list(rec.samples())
    samples[200] = Sample(**{**vars(samples[200]), "valid": False})
    mine, onnx_st = det.stream(), OnnxStream(det, onnx_files["MAD-CNN"])
    for k, s in enumerate(samples):
        assert mine.step(s) == onnx_st.step(s), k
        assert mine.fault == onnx_st.fault, k
        assert abs(mine.last_score() - onnx_st.last_score()) <= TOL, k


def _file(tmp, name, data):
    (tmp / name).write_bytes(data)
    return tmp / name


@pytest.mark.parametrize("call, exc, match", [
    (lambda f, d, t: export_onnx(LearnedDetector("MNN"), t / "m.onnx"), NotFittedError, "not fitted yet; call fit"),
    (lambda f, d, t: export_torchscript(LearnedDetector("MNN"), t / "m.pt"), NotFittedError, "call fit"),
    (lambda f, d, t: export_onnx(LearnedDetector("MNN", paper_faithful=True, **LEARNED).fit(d["train"]),
                                 t / "m.onnx"), ConfigError, "paper_faithful=True .* no fixed normalisation"),
    (lambda f, d, t: export_onnx(MomentumObserverDetector(nominal_arm()), t / "m.onnx"), TypeError,
     "expected a fitted learned.LearnedDetector, HybridDetector or TorqueEstimator, got MomentumObserverDetector"),
    (lambda f, d, t: export_onnx(f["MNN"], t), ConfigError, "is a folder"),
    (lambda f, d, t: export_torchscript(f["MNN"], t), ConfigError, "is a folder"),
    (lambda f, d, t: export_onnx(f["MNN"], t / "m.onnx", batch=0), ConfigError, "batch: expected None"),
    (lambda f, d, t: OnnxStream(f["MNN"], t / "missing.onnx"), CheckpointError, "no such ONNX file"),
    (lambda f, d, t: OnnxStream(f["MNN"], _file(t, "junk.onnx", b"not a model")), CheckpointError,
     "not an ONNX model"),
    (lambda f, d, t: OnnxStream(f["MNN"], export_onnx(f["1D-CNN"], t / "cnn.onnx")), CheckpointError,
     "exported from another detector: architecture '1D-CNN' .this detector: 'MNN'"),
    (lambda f, d, t: OnnxStream(HybridDetector(residual=lambda r: np.zeros((r.n_samples, 2)), **LEARNED).fit(
        d["train"]), t / "h.onnx"), ConfigError, "batch-only callable"),
    (lambda f, d, t: OnnxStream(export_module(f["MNN"]), t / "m.onnx"), TypeError, "got DetectorGraph"),
], ids=["unfitted", "unfitted, TorchScript", "paper-faithful", "not learned", "a folder", "a folder, TorchScript",
        "batch 0", "missing file", "not an ONNX file", "another architecture", "batch-only hybrid", "not a detector"])
def test_onnx_bad_inputs(call, exc, match, fitted, data, tmp_path):
    with pytest.raises(exc, match=match):
        call(fitted, data, tmp_path)


def test_onnx_missing_extra_names_the_install(fitted, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'vsa-collision\[export\]'"):
        export_onnx(fitted["MNN"], tmp_path / "m.onnx")
