"""Export of the learned detectors: torch.export programs and ONNX (onnxruntime) against PyTorch, old TorchScript
files (export removed, loading deprecated), the program and ONNX streams, bad inputs.

Every test name contains ``onnx`` or ``program`` (``pytest -k "onnx or program"``
selects them); the ONNX tests need the optional extra ``export``, the program
tests only torch. The networks are small: one epoch on a few seconds of
synthetic data.
"""

from __future__ import annotations

import copy
import io
import json
import sys
import warnings
import zipfile

import numpy as np
import pytest
import torch

from learned import HybridDetector, LearnedDetector, TorqueEstimator
from learned.export import (
    METADATA_KEY,
    OnnxStream,
    ProgramStream,
    ExportRemovedError,
    export_metadata,
    export_module,
    export_onnx,
    export_program,
    export_torchscript,
    load_program,
    load_torchscript,
    onnx_session,
    program_metadata,
    raw_windows,
)
from learned.models import MODEL_NAMES
from learned.synthetic import synthetic_recording
from observers import MomentumObserverDetector
from vsadyn import CheckpointError, ConfigError, NotFittedError, Sample
from vsadyn.sim import nominal_arm

try:
    import onnx
    import onnxruntime  # noqa: F401
except ImportError:
    onnx = None
#: the ONNX tests need onnx and onnxruntime (the optional extra ``export``)
needs_onnx = pytest.mark.skipif(onnx is None, reason="needs onnx and onnxruntime: pip install 'vsa-collision[export]'")

torch.set_num_threads(1)

LEARNED = dict(epochs=1, threads=1, seed=0)
#: ONNX and old TorchScript files against the detector's own PyTorch scores (float32 networks)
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


def _old_torchscript(obj, windows, path):
    """A TorchScript file as the removed ``export_torchscript`` wrote it: the traced graph, its layout description."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit.trace and save are deprecated; the trace keeps static checks
        traced = torch.jit.trace(export_module(obj), (torch.from_numpy(windows[:3]),), check_trace=False)
        torch.jit.save(traced, str(path), _extra_files={"vsadyn_export.json": json.dumps(export_metadata(obj))})
    return path


def _load_old(path, detector=None):
    with pytest.warns(DeprecationWarning, match="export_program"):
        return load_torchscript(path, detector)


@pytest.fixture(scope="module")
def program_files(fitted, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pt2")
    return {n: export_program(det, tmp / f"{n}.pt2") for n, det in fitted.items()}


@pytest.fixture(scope="module")
def onnx_files(fitted, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("onnx")
    return {n: export_onnx(det, tmp / f"{n}.onnx") for n, det in fitted.items()}


@needs_onnx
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
    ts = _load_old(_old_torchscript(det, windows, tmp_path / "det.ts"), det)
    with torch.no_grad():
        np.testing.assert_allclose(ts(torch.from_numpy(windows)).numpy(), ref, atol=TOL, rtol=0)


@needs_onnx
def test_onnx_fixed_batch_and_opset(fitted, tmp_path):
    det = fitted["MNN"]
    session = onnx_session(export_onnx(det, tmp_path / "mnn.onnx", batch=4, opset=18))
    assert session.get_inputs()[0].shape == [4, 4, 11]
    assert {o.domain: o.version for o in onnx.load(str(tmp_path / "mnn.onnx")).opset_import}[""] == 18


@needs_onnx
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
    ts = _load_old(_old_torchscript(est, windows, tmp_path / "est.ts"), est)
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


@needs_onnx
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


@needs_onnx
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
    (lambda f, d, t: export_torchscript(LearnedDetector("MNN"), t / "m.pt"), ExportRemovedError,
     "export_program"),
    (lambda f, d, t: export_onnx(LearnedDetector("MNN", paper_faithful=True, **LEARNED).fit(d["train"]),
                                 t / "m.onnx"), ConfigError, "paper_faithful=True .* no fixed normalisation"),
    (lambda f, d, t: export_onnx(MomentumObserverDetector(nominal_arm()), t / "m.onnx"), TypeError,
     "expected a fitted learned.LearnedDetector, HybridDetector or TorqueEstimator, got MomentumObserverDetector"),
    (lambda f, d, t: export_onnx(f["MNN"], t), ConfigError, "is a folder"),
    (lambda f, d, t: export_torchscript(f["MNN"], t), ExportRemovedError, "export_onnx"),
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
@needs_onnx
def test_onnx_bad_inputs(call, exc, match, fitted, data, tmp_path):
    with pytest.raises(exc, match=match):
        call(fitted, data, tmp_path)


def test_program_replaces_the_removed_torchscript_export(fitted, tmp_path):
    with pytest.raises(ExportRemovedError, match=r"export_program\(.*\bONNX\b") as info:
        export_torchscript(fitted["MNN"], tmp_path / "m.ts")
    assert isinstance(info.value, NotImplementedError)
    assert not (tmp_path / "m.ts").exists()


def test_old_torchscript_file_loads_with_a_deprecation_warning_beside_program(fitted, data, tmp_path):
    det, rec = fitted["MNN"], data["test"]
    windows = raw_windows(det, rec)
    path = _old_torchscript(det, windows, tmp_path / "old.ts")
    ts = _load_old(path)
    assert ts.vsadyn_metadata == export_metadata(det)
    with torch.no_grad():
        np.testing.assert_allclose(ts(torch.from_numpy(windows)).numpy(), det.score(rec), atol=TOL, rtol=0)
    with pytest.raises(CheckpointError, match="exported from another detector: architecture 'MNN'"):
        _load_old(path, fitted["1D-CNN"])
    # a scripted module without the layout description (torch.jit.script, not traced) loads too
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.jit.save(torch.jit.script(torch.nn.Linear(3, 1)), str(tmp_path / "plain.ts"))
    assert not hasattr(_load_old(tmp_path / "plain.ts"), "vsadyn_metadata")
    with pytest.raises(CheckpointError, match="without the layout description"):
        _load_old(tmp_path / "plain.ts", det)
    with pytest.raises(CheckpointError, match="not a TorchScript file"):
        _load_old(_file(tmp_path, "junk.ts", b"not a module"))
    with pytest.raises(CheckpointError, match="no such TorchScript file"):
        _load_old(tmp_path / "missing.ts")


def test_onnx_missing_extra_names_the_install(fitted, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'vsa-collision\[export\]'"):
        export_onnx(fitted["MNN"], tmp_path / "m.onnx")


# ------------------------------------------------------------- torch.export programs


@pytest.mark.parametrize("arch", ARCHITECTURES)
def test_program_equals_pytorch(arch, fitted, program_files, data):
    det, rec = fitted[arch], data["test"]
    windows = raw_windows(det, rec)
    ref = det.score(rec)
    meta = program_metadata(program_files[arch])
    assert meta == json.loads(json.dumps(export_metadata(det)))
    assert meta["architecture"] == det.model and meta["channels"] == list(det.input_channels)
    assert (meta["n_points"], meta["spacing"], meta["threshold"]) == (11, 10, 0.5)
    program = load_program(program_files[arch], det)
    assert isinstance(program, torch.export.ExportedProgram)
    module = program.module()
    with torch.no_grad():
        p = module(torch.from_numpy(windows))
        assert p.dtype == torch.float32 and tuple(p.shape) == (rec.n_samples,)
        np.testing.assert_allclose(p.numpy(), ref, atol=TOL, rtol=0)
        np.testing.assert_allclose(module(torch.from_numpy(windows[7:8])).numpy(), ref[7:8], atol=TOL, rtol=0)
        # loading without a detector to check against gives the same program
        again = load_program(program_files[arch]).module()
        np.testing.assert_array_equal(again(torch.from_numpy(windows)).numpy(), p.numpy())


def test_program_estimator_equals_predict(data, tmp_path):
    free = data["free"]
    est = TorqueEstimator(channels=("q", "dq"), n_points=4, spacing=5, hidden=(16, 8), epochs=1, threads=1)
    est.fit([free], [free.tau_J])
    rec = data["test"]
    windows = raw_windows(est, rec)
    ref = est.predict(rec)
    path = export_program(est, tmp_path / "est.pt2")
    assert program_metadata(path)["output"]["name"] == "prediction"
    with torch.no_grad():
        got = load_program(path, est).module()(torch.from_numpy(windows))
    assert got.dtype == torch.float64 and tuple(got.shape) == ref.shape
    np.testing.assert_allclose(got.numpy(), ref, atol=ESTIMATOR_TOL, rtol=0)


@pytest.mark.parametrize("arch", ["MAD-CNN", "MNN", "Hybrid"])
def test_program_stream_decides_as_predict(arch, fitted, program_files, data):
    rec = data["test"]
    det = _split_threshold(fitted[arch], rec)
    st = ProgramStream(det, program_files[arch])
    got = np.array([st.step(s) for s in rec.samples()])
    expected = det.predict(rec)
    assert expected.any() and not expected.all()  # the comparison sees both decisions
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_allclose(st.last_score(), det.score(rec)[-1], atol=TOL)
    assert st.metadata["architecture"] == det.model


def test_program_stream_treats_a_dropped_sample_as_the_detector_does(fitted, program_files, data):
    det, rec = fitted["MAD-CNN"], data["test"].slice(0, 400)
    samples = list(rec.samples())
    samples[200] = Sample(**{**vars(samples[200]), "valid": False})
    mine, program_st = det.stream(), ProgramStream(det, program_files["MAD-CNN"])
    for k, s in enumerate(samples):
        assert mine.step(s) == program_st.step(s), k
        assert mine.fault == program_st.fault, k
        assert abs(mine.last_score() - program_st.last_score()) <= TOL, k


def _rewritten(src, dst, change):
    """A copy of the zip archive ``src`` at ``dst`` whose entries pass through ``change(name, bytes) -> bytes``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, change(info.filename, zin.read(info.filename)))
    return dst


def _pickled_weight(name, raw):
    """The first weight's payload description marked as a pickle (what torch.export.load would unpickle)."""
    if not name.endswith("_weights_config.json"):
        return raw
    config = json.loads(raw)
    first = next(iter(config["config"]))
    config["config"][first]["use_pickle"] = True
    return json.dumps(config).encode()


def _bare_program(det, tmp):
    """A .pt2 of the detector's graph written by torch.export.save itself, without the layout description."""
    module = export_module(det)
    x = torch.from_numpy(raw_windows(det, synthetic_recording(0.2, seed=1)))
    with torch.enable_grad():
        program = torch.export.export(module, (x,))
    torch.export.save(program, tmp / "bare.pt2")
    return tmp / "bare.pt2"


def _zip(tmp, name):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("notes/readme.txt", "not a program")
    return _file(tmp, name, buf.getvalue())


@pytest.mark.parametrize("call, exc, match", [
    (lambda f, p, d, t: export_program(LearnedDetector("MNN"), t / "m.pt2"), NotFittedError, "call fit"),
    (lambda f, p, d, t: export_program(LearnedDetector("MNN", paper_faithful=True, **LEARNED).fit(d["train"]),
                                       t / "m.pt2"), ConfigError, "paper_faithful=True .* no fixed normalisation"),
    (lambda f, p, d, t: export_program(MomentumObserverDetector(nominal_arm()), t / "m.pt2"), TypeError,
     "expected a fitted learned.LearnedDetector, HybridDetector or TorqueEstimator, got MomentumObserverDetector"),
    (lambda f, p, d, t: export_program(f["MNN"], t), ConfigError, "is a folder"),
    (lambda f, p, d, t: load_program(t / "missing.pt2"), CheckpointError, "no such .pt2 file"),
    (lambda f, p, d, t: load_program(_file(t, "junk.pt2", b"not a program")), CheckpointError,
     r"not a torch.export program archive \(.pt2\): BadZipFile"),
    (lambda f, p, d, t: load_program(_zip(t, "other.pt2")), CheckpointError, "not a torch.export program archive"),
    (lambda f, p, d, t: load_program(_bare_program(f["MNN"], t)), CheckpointError,
     r"bare\.pt2: a \.pt2 archive \(extra file 'vsadyn_export\.json'\) without the layout description"),
    (lambda f, p, d, t: load_program(_file(t, "cut.pt2", p["MNN"].read_bytes()[:5000])), CheckpointError,
     r"cut\.pt2: not a torch.export program archive \(.pt2\)"),
    (lambda f, p, d, t: load_program(p["1D-CNN"], f["MNN"]), CheckpointError,
     r"exported from another detector: architecture '1D-CNN' \(this detector: 'MNN'\)"),
    (lambda f, p, d, t: ProgramStream(f["MNN"], p["1D-CNN"]), CheckpointError,
     r"exported from another detector: architecture '1D-CNN' \(this detector: 'MNN'\)"),
    (lambda f, p, d, t: ProgramStream(f["MAD-CNN"], p["Hybrid"]), CheckpointError,
     r"detector 'HybridDetector' \(this detector: 'LearnedDetector'\), architecture 'Hybrid' .*channels"),
    (lambda f, p, d, t: load_program(_rewritten(p["MNN"], t / "pickled.pt2", _pickled_weight), f["MNN"]),
     CheckpointError, "expected a program of plain tensors .* got pickled objects"),
    (lambda f, p, d, t: ProgramStream(HybridDetector(residual=lambda r: np.zeros((r.n_samples, 2)), **LEARNED).fit(
        d["train"]), t / "h.pt2"), ConfigError, "batch-only callable"),
    (lambda f, p, d, t: ProgramStream(export_module(f["MNN"]), p["MNN"]), TypeError, "got DetectorGraph"),
], ids=["unfitted", "paper-faithful", "not learned", "a folder", "missing file", "not an archive",
        "another archive", "no layout description", "a truncated archive", "another architecture", "another architecture, stream",
        "another detector class", "a pickled payload", "batch-only hybrid", "not a detector"])
def test_program_bad_inputs(call, exc, match, fitted, program_files, data, tmp_path):
    with pytest.raises(exc, match=match):
        call(fitted, program_files, data, tmp_path)
