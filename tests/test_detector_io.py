"""Detector files: every detector saves and loads bit for bit, and every bad file is refused clearly.

`vsadyn.check_detector`'s ``save_load`` check (tests/test_conformance.py) covers
the scores and decisions of every detector of the library; this file adds the
whole fitted state (every attribute ``fit`` sets), the streams' scores, the
file formats themselves, the registry, and a table of bad files.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from identification import fit_torque_map
from learned import HybridDetector, LearnedDetector, TorqueEstimator
from learned.detector import CHECKPOINT_FORMAT
from learned.hybrid import RESIDUAL_FORMAT
from learned.synthetic import synthetic_recording
from observers import (
    AdaptiveResidualDetector,
    BiasKalmanDetector,
    ConstantThreshold,
    DynamicThreshold,
    KalmanObserverDetector,
    MomentumObserverDetector,
    TorqueMapResidual,
    TorqueMapResidualDetector,
)
from vsadyn import ArmModel, CheckpointError, ConfigError, NotFittedError, collision_free_segments, load_detector
from vsadyn.detector_io import FORMATS, from_jsonable, read_header, resolve_format, to_jsonable
from vsadyn.sim import Scenario, default_config, nominal_arm, simulate

torch.set_num_threads(1)

CFG = default_config()
REPORTED = {"reported_stiffness": CFG["actuator"]["stiffness"]}
LEARNED = dict(epochs=1, threads=1, seed=0)
#: samples of a recording on which the streams of the saved and the loaded detector are compared
STREAM_SAMPLES = 1500


def _estimator(spacing: int = 5, channels=("q", "dq", "dq_ref", "ddq_ref")) -> TorqueEstimator:
    return TorqueEstimator(channels=channels, n_points=4, spacing=spacing, hidden=(16,), epochs=1, threads=1, seed=0)


@pytest.fixture(scope="module")
def arm():
    """A short simulated run of free motion and one with collisions (level 4), and the nominal model."""
    free, coll = simulate([Scenario("free", 4.0, seed=301, collisions=[]), Scenario("collision", 4.0, seed=302)],
                          n_workers=1)
    return {"free": free, "collision": coll, "model": nominal_arm()}


@pytest.fixture(scope="module")
def stream(doosan_like):
    """A 3-joint 100 Hz robot that logs its own model torque, with its identified torque map."""
    train = doosan_like(n=2000, nj=3, seed=1, events=((1200, 1260),))
    test = doosan_like(n=1500, nj=3, seed=2, events=((800, 840),))
    return {"train": train, "test": test, "map": fit_torque_map(collision_free_segments(train, 0.5, 2.0))}


def _no_urdf(model: ArmModel) -> ArmModel:
    """The model's link dynamics and friction without URDF text (as built from a Pinocchio model)."""
    return ArmModel(pin_model=model.pin_model.copy(), link_friction=model.link_friction, name="from-pinocchio")


#: name -> (fixture, build(data) -> (unfitted detector, train, test))
MODEL_BASED = {
    "MOB link, dynamic": ("arm", lambda d: MomentumObserverDetector(d["model"], threshold="dynamic", **REPORTED)),
    "MOB motor, threshold object": ("arm", lambda d: MomentumObserverDetector(
        d["model"], threshold=ConstantThreshold(quantile=0.999, margin=1.5), side="motor")),
    "MOB, plain pinocchio.Model": ("arm", lambda d: MomentumObserverDetector(d["model"].pin_model.copy(), gains=30.0)),
    "KF filterpy": ("arm", lambda d: KalmanObserverDetector(d["model"], implementation="filterpy", **REPORTED)),
    "Adaptive rigid, state threshold": ("arm", lambda d: AdaptiveResidualDetector(
        d["model"], adapt=("offset", "coulomb", "rigid"), **REPORTED)),
    "Adaptive, ArmModel without URDF": ("arm", lambda d: AdaptiveResidualDetector(
        _no_urdf(d["model"]), adapt=("offset", "gravity"), threshold="constant")),
    "KF-bias": ("arm", lambda d: BiasKalmanDetector(d["model"], **REPORTED)),
    "FM-Net (learned correction)": ("arm", lambda d: AdaptiveResidualDetector(
        "tau_J", correction=_estimator(), adapt=(), kind="learned")),
    "PI-Hybrid (torque map)": ("stream", lambda d: AdaptiveResidualDetector(
        d["map"], correction=_estimator(1, ("q", "dq", "dq_ref", "tau_dyn")), kind="hybrid",
        adapt=("offset", "coulomb", "viscous"))),
    "Res-dyn (torque map)": ("stream", lambda d: TorqueMapResidualDetector(d["map"], threshold="dynamic")),
    "Res-const (torque map)": ("stream", lambda d: TorqueMapResidualDetector(d["map"], threshold="constant")),
}


def _data(fixture: str, d: dict) -> tuple[list, object]:
    return ([d["free"]], d["collision"]) if fixture == "arm" else ([d["train"]], d["test"])


def _assert_same_fit(a, b) -> None:
    """Every attribute of ``a`` is in ``b``, of the same type; every saveable one has the same JSON form (bit for bit)."""
    assert type(a) is type(b)
    assert set(vars(a)) == set(vars(b))
    for k, v in vars(a).items():
        w = getattr(b, k)
        assert type(v) is type(w), k
        try:
            ja = to_jsonable(v)
        except ConfigError:  # an object rebuilt from the parameters (observer, source): compared by its outputs
            continue
        assert ja == to_jsonable(w), k


def _assert_same_stream(a, b, rec) -> None:
    sa, sb = a.stream(), b.stream()
    for k, smp in enumerate(rec.slice(0, min(rec.n_samples, STREAM_SAMPLES)).samples(a.needs_truth)):
        assert sa.step(smp) == sb.step(smp), k
        assert np.array_equal(sa.last_score(), sb.last_score(), equal_nan=True), k


@pytest.mark.parametrize("name", sorted(MODEL_BASED))
def test_model_based_detector_round_trip_bit_for_bit(name, request, tmp_path):
    fixture, build = MODEL_BASED[name]
    d = request.getfixturevalue(fixture)
    train, test = _data(fixture, d)
    det = build(d).fit(train)
    path = det.save(tmp_path / "det.json")
    head = json.loads(path.read_text())
    assert (head["format"], head["version"]) == (det.FORMAT, det.FORMAT_VERSION) and read_header(path)["container"] == "json"
    for back in (load_detector(path), type(det).load(path)):
        _assert_same_fit(det, back)
        np.testing.assert_array_equal(back.score(test), det.score(test))
        np.testing.assert_array_equal(back.predict(test), det.predict(test))
        _assert_same_stream(det, back, test)


# ----------------------------------------------------------------- files of the first version
#: what version 1 called the parameters that were renamed since, per format (spelt out here, apart from the library's
#: own mapping): current name -> version-1 name
V1_PARAMS = {
    "observers.KalmanObserverDetector": {"q_tau_ext": "q_tau"},
    "observers.TorqueMapResidualDetector": {"free_margin_s": "margin_s", "free_min_s": "min_s"},
    "observers.AdaptiveResidualDetector": {"fp_share": "budget", "threshold_margin": "margin",
                                           "free_margin_s": "margin_s", "free_min_s": "min_s"},
    "observers.BiasKalmanDetector": {"q_tau_ext": "q_d", "fp_share": "budget", "threshold_margin": "margin",
                                     "free_margin_s": "margin_s", "free_min_s": "min_s"},
    "observers.DynamicThreshold": {"fp_share": "budget"},
}
#: the formats whose threshold word "dynamic" was "state" in version 1
V1_STATE_WORD = ("observers.AdaptiveResidualDetector", "observers.BiasKalmanDetector")
#: the formats whose name was another in version 1
V1_FORMAT = {"observers.TorqueMapResidualDetector": "observers.ResidualDetector"}


def _as_version_1(value):
    """A saved file (or a part of it) rewritten into the layout of version 1."""
    if isinstance(value, list):
        return [_as_version_1(v) for v in value]
    if not isinstance(value, dict):
        return value
    out = {k: _as_version_1(v) for k, v in value.items()}
    if out.get("__object__") == "observers.DynamicThreshold":  # a threshold nested in a detector file
        out["version"] = 1
        state = out["state"]
        state["params"] = {V1_PARAMS["observers.DynamicThreshold"].get(k, k): v for k, v in state["params"].items()}
        state["fitted"] = {("train_false_alarm_rate_" if k == "train_fp_share_" else k): v
                           for k, v in state["fitted"].items()}
    fmt = out.get("format")
    if fmt in V1_PARAMS:  # a detector file's header
        out["version"] = 1
        out["format"] = V1_FORMAT.get(fmt, fmt)
        params = {V1_PARAMS[fmt].get(k, k): v for k, v in out["params"].items()}
        if fmt in V1_STATE_WORD and params["threshold"] == "dynamic":
            params["threshold"] = "state"
        out["params"] = params
    return out


#: name -> (fixture, build(data) -> unfitted detector whose renamed parameters are not their defaults)
RENAMED = {
    "MOB, dynamic threshold object": ("arm", lambda d: MomentumObserverDetector(
        d["model"], threshold=DynamicThreshold(fp_share=1e-3, margin=1.1), **REPORTED)),
    "KF, q_tau_ext": ("arm", lambda d: KalmanObserverDetector(d["model"], q_tau_ext=1e-2, threshold="dynamic",
                                                              **REPORTED)),
    "Res-dyn (torque map), free stretches": ("stream", lambda d: TorqueMapResidualDetector(
        d["map"], threshold="dynamic", free_margin_s=0.3, free_min_s=1.5)),
    "Adaptive, dynamic threshold": ("arm", lambda d: AdaptiveResidualDetector(
        d["model"], adapt=("offset", "coulomb"), threshold="dynamic", fp_share=1e-3, threshold_margin=1.1,
        free_margin_s=0.3, free_min_s=1.5, **REPORTED)),
    "KF-bias, dynamic threshold": ("arm", lambda d: BiasKalmanDetector(
        d["model"], q_tau_ext=1e-2, threshold="dynamic", fp_share=1e-3, threshold_margin=1.1, free_margin_s=0.3,
        free_min_s=1.5, **REPORTED)),
}


@pytest.mark.parametrize("name", sorted(RENAMED))
def test_a_file_of_the_first_version_loads_and_scores_bit_for_bit(name, request, tmp_path):
    """A file in the layout of version 1 (the older parameter names, the word "state", the format
    observers.ResidualDetector, a version-1 threshold) loads into today's detector and scores as the new file does."""
    fixture, build = RENAMED[name]
    d = request.getfixturevalue(fixture)
    train, test = _data(fixture, d)
    if fixture == "arm":
        train = train + [d["collision"]]  # labelled: the free stretches' margin and length matter
    det = build(d).fit(train)
    new = det.save(tmp_path / "new.json")
    old = _as_version_1(json.loads(new.read_text()))
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    head = read_header(path)
    assert head["version"] == 1 and head["format"] == V1_FORMAT.get(det.FORMAT, det.FORMAT)
    if det.FORMAT in V1_PARAMS:
        assert set(V1_PARAMS[det.FORMAT].values()) <= set(old["params"])
        assert not set(V1_PARAMS[det.FORMAT]) & set(old["params"])
    assert json.loads(new.read_text())["version"] == det.FORMAT_VERSION
    for back in (load_detector(path), type(det).load(path)):
        _assert_same_fit(det, back)
        np.testing.assert_array_equal(back.score(test), det.score(test))
        np.testing.assert_array_equal(back.predict(test), det.predict(test))
        _assert_same_stream(det, back, test)
    # and the loaded detector saves in today's layout again, bit for bit the new file
    again = type(det).load(path).save(tmp_path / "again.json")
    assert json.loads(again.read_text())["params"] == json.loads(new.read_text())["params"]
    assert json.loads(again.read_text())["fitted"] == json.loads(new.read_text())["fitted"]


def test_learned_correction_is_a_checkpoint_beside_the_json_file(arm, tmp_path):
    det = AdaptiveResidualDetector("tau_J", correction=_estimator(), adapt=(), kind="learned").fit([arm["free"]])
    path = det.save(tmp_path / "fm.json")
    est = tmp_path / "fm.estimator.pt"
    entry = json.loads(path.read_text())["correction_file"]
    assert est.is_file() and entry["file"] == est.name and entry["format"] == "learned.estimator"
    assert read_header(est)["format"] == "learned.estimator"
    back = load_detector(path)
    np.testing.assert_array_equal(back.correction_.predict(arm["collision"]), det.correction_.predict(arm["collision"]))
    assert back.correction is not None and back.correction.net_ is None  # the template stays unfitted


# ----------------------------------------------------------------- learned
@pytest.fixture(scope="module")
def learned_data():
    return {"train": [synthetic_recording(2.0, seed=11, name="tr")],
            "test": synthetic_recording(1.5, seed=13, event_rate=2.0, name="te")}


@pytest.mark.parametrize("arch", ["MAD-CNN", "MNN"])
def test_learned_detector_round_trip_bit_for_bit(arch, learned_data, tmp_path):
    det = LearnedDetector(arch, **LEARNED).fit(learned_data["train"])
    path = det.save(tmp_path / "det.pt")
    assert read_header(path) == {"format": CHECKPOINT_FORMAT, "version": 1, "container": "torch"}
    back = load_detector(path)
    assert type(back) is LearnedDetector and back.get_params() == det.get_params()
    for k, v in det.net_.state_dict().items():
        assert torch.equal(back.net_.state_dict()[k], v), k
    np.testing.assert_array_equal(back.scaler_.lo_, det.scaler_.lo_)
    np.testing.assert_array_equal(back.score(learned_data["test"]), det.score(learned_data["test"]))
    _assert_same_stream(det, back, learned_data["test"])


def test_hybrid_checkpoint_describes_its_momentum_observer(learned_data, tmp_path):
    det = HybridDetector(arm_model=nominal_arm(), observer_options={"gains": 40.0}, **LEARNED)
    det.fit(learned_data["train"])
    path = det.save(tmp_path / "hybrid.pt")
    desc = torch.load(path, weights_only=True)["residual"]
    assert json.loads(json.dumps(desc)) == desc  # a JSON-able dict
    assert (desc["format"], desc["version"], desc["source"]) == (RESIDUAL_FORMAT, 1, "momentum_observer")
    back = load_detector(path)
    assert type(back) is HybridDetector and back.observer_options == {"gains": 40.0}
    assert to_jsonable(back.residual_.model) == to_jsonable(det.residual_.model)
    np.testing.assert_array_equal(back.residual_.K, det.residual_.K)
    np.testing.assert_array_equal(back.score(learned_data["test"]), det.score(learned_data["test"]))
    _assert_same_stream(det, back, learned_data["test"])


def test_hybrid_checkpoint_describes_its_torque_map(stream, tmp_path):
    det = HybridDetector(residual=TorqueMapResidual(stream["map"]), channels=("tau_m", "dq"), spacing=1, **LEARNED)
    path = det.fit([stream["train"]]).save(tmp_path / "hybrid.pt")
    assert torch.load(path, weights_only=True)["residual"]["source"] == "torque_map"
    back = load_detector(path)
    assert back.residual_.map.to_dict() == stream["map"].to_dict()
    np.testing.assert_array_equal(back.score(stream["test"]), det.score(stream["test"]))


# ----------------------------------------------------------------- registry and values
def test_the_registry_names_each_class_by_its_format():
    for name, (target, is_detector) in FORMATS.items():
        obj = resolve_format(name)
        if isinstance(obj, type):
            assert obj.FORMAT == name, target
        else:  # the learned checkpoint's loader picks the class the checkpoint names
            assert name == LearnedDetector.FORMAT == HybridDetector.FORMAT


def test_importing_vsadyn_imports_neither_torch_nor_the_detector_packages():
    code = ("import sys, vsadyn; bad = sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'observers', "
            "'learned'}); print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.parametrize("value", [
    {"a": np.arange(6, dtype=np.int64).reshape(2, 3), "b": np.zeros((2, 0)), "c": np.array([1.5, np.nan, -np.inf])},
    ("tau_J", 1, 2.5, None, True, [float("nan"), (1, 2)]),
    np.float32([0.1, 1e-30]),
], ids=["arrays", "tuple", "float32"])
def test_values_survive_the_json_codec(value):
    back = from_jsonable(json.loads(json.dumps(to_jsonable(value), allow_nan=False)))
    assert to_jsonable(back) == to_jsonable(value)
    if isinstance(value, dict):
        assert back["a"].dtype == np.int64 and back["b"].shape == (2, 0) and np.isnan(back["c"][1])


# ----------------------------------------------------------------- bad files and bad saves
@pytest.fixture(scope="module")
def files(arm, learned_data, tmp_path_factory):
    """Saved detector files to damage: a momentum observer, a Kalman observer, FM-Net (JSON + estimator), MAD-CNN."""
    tmp = tmp_path_factory.mktemp("files")
    mob = MomentumObserverDetector(arm["model"], threshold="dynamic", **REPORTED).fit([arm["free"]])
    fm = AdaptiveResidualDetector("tau_J", correction=_estimator(), adapt=(), kind="learned").fit([arm["free"]])
    other = _estimator(spacing=2).fit([arm["free"]], [arm["free"].tau_J])
    return {"mob": mob.save(tmp / "mob.json"),
            "kf": KalmanObserverDetector(arm["model"]).fit([arm["free"]]).save(tmp / "kf.json"),
            "fm": fm.save(tmp / "fm.json"), "other_estimator": other.save(tmp / "other.estimator.pt"),
            "mad": LearnedDetector("MAD-CNN", **LEARNED).fit(learned_data["train"]).save(tmp / "mad.pt"),
            "model": arm["model"].save_json(tmp / "model.json"), "train": learned_data["train"]}


def _write(path, data):
    """``path`` holding ``data`` (bytes or text)."""
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data)
    return path


def _edit_json(src, dst, edit):
    d = json.loads(src.read_text())
    edit(d)
    dst.write_text(json.dumps(d))
    return dst


def _copy_fm(f, tmp, estimator_bytes=None):
    """FM-Net's JSON file in ``tmp`` and its estimator checkpoint (its own bytes, or others)."""
    (tmp / "fm.json").write_text(f["fm"].read_text())
    est = f["fm"].with_suffix(".estimator.pt")
    if estimator_bytes is not False:
        (tmp / "fm.estimator.pt").write_bytes(est.read_bytes() if estimator_bytes is None else estimator_bytes)
    return tmp / "fm.json"


def _torch_edit(src, dst, edit):
    ck = torch.load(src, weights_only=True)
    edit(ck)
    torch.save(ck, dst)
    return dst


def _custom_residual_hybrid(f, tmp):
    det = HybridDetector(residual=lambda r: np.zeros((r.n_samples, r.n_joints)), **LEARNED).fit(f["train"])
    return det.save(tmp / "hybrid.pt")


BAD_FILES = [
    ("missing file", lambda f, t: t / "none.json", CheckpointError, "no such detector file"),
    ("empty file", lambda f, t: _write(t / "e.json", b""), CheckpointError,
     "not a detector file"),
    ("random bytes", lambda f, t: _write(t / "r.bin", b"\x00\x01binary"), CheckpointError,
     "not a detector file"),
    ("truncated JSON", lambda f, t: _write(t / "tr.json", f["mob"].read_text()[:500]),
     CheckpointError, "truncated"),
    ("JSON without a format", lambda f, t: _write(t / "nf.json", '{"a": 1}'),
     CheckpointError, "'format' entry"),
    ("another format (a model file)", lambda f, t: f["model"], CheckpointError,
     r"unknown detector format 'vsadyn.ArmModel'; known formats: \[.*'observers.MomentumObserverDetector'"),
    ("a newer version", lambda f, t: _edit_json(f["mob"], t / "v2.json", lambda d: d.update(version=2)),
     CheckpointError, "expected observers.MomentumObserverDetector version 1, got version 2"),
    ("a version older than the class reads", lambda f, t: _edit_json(
        f["kf"], t / "v0.json", lambda d: d.update(version=0)),
     CheckpointError, r"expected observers.KalmanObserverDetector version 2 \(or 1, read through its renames\), "
                      "got version 0"),
    ("a nested threshold of another version", lambda f, t: _edit_json(
        f["mob"], t / "th.json", lambda d: d["fitted"]["threshold_"].update(version=7)),
     CheckpointError, r"expected observers.DynamicThreshold version 2 \(or 1, read through its renames\), got version 7"),
    ("a nested object of an unknown format", lambda f, t: _edit_json(
        f["mob"], t / "obj.json", lambda d: d["fitted"]["threshold_"].update(__object__="nowhere.Thing")),
     CheckpointError, "unknown format 'nowhere.Thing'"),
    ("a fitted state that lacks an entry", lambda f, t: _edit_json(
        f["mob"], t / "lack.json", lambda d: d["fitted"].pop("fs_")), CheckpointError, r"lacks \['fs_'\]"),
    ("an unknown parameter", lambda f, t: _edit_json(
        f["mob"], t / "param.json", lambda d: d["params"].update(colour="red")), CheckpointError,
     "parameters do not fit MomentumObserverDetector"),
    ("a component, not a detector", lambda f, t: f["other_estimator"], CheckpointError,
     "holds a 'learned.estimator'.*not a detector"),
    ("the correction's checkpoint missing", lambda f, t: _copy_fm(f, t, False), CheckpointError,
     "correction's checkpoint .*fm.estimator.pt is missing"),
    ("the correction's checkpoint replaced", lambda f, t: _copy_fm(f, t, f["other_estimator"].read_bytes()),
     CheckpointError, "does not match its checksum"),
    ("the correction's checkpoint truncated", lambda f, t: _copy_fm(
        f, t, f["fm"].with_suffix(".estimator.pt").read_bytes()[:300]), CheckpointError,
     "does not match its checksum"),
    ("a truncated torch checkpoint", lambda f, t: _write(t / "tr.pt", f["mad"].read_bytes()[:400]),
     CheckpointError, "not a readable checkpoint"),
    ("a torch file of another format", lambda f, t: _torch_edit(f["mad"], t / "o.pt", lambda c: c.update(
        format="somebody.else")), CheckpointError, "unknown detector format 'somebody.else'"),
    ("a torch checkpoint of another version", lambda f, t: _torch_edit(f["mad"], t / "v.pt", lambda c: c.update(
        version=9)), CheckpointError, "expected learned.checkpoint version 1, got 9"),
    ("a hybrid whose residual description is of another version", lambda f, t: _torch_edit(
        _custom_residual_hybrid(f, t), t / "hv.pt", lambda c: c.update(
            residual={"format": RESIDUAL_FORMAT, "version": 5, "source": "momentum_observer"})),
     CheckpointError, "expected learned.hybrid.residual version 1, got version 5"),
    ("a hybrid with a residual source of the caller's own", _custom_residual_hybrid, ConfigError,
     "describes no residual source .*pass arm_model=.* or residual="),
]


@pytest.mark.parametrize("make, exc, match", [row[1:] for row in BAD_FILES], ids=[row[0] for row in BAD_FILES])
def test_bad_detector_files_are_refused(make, exc, match, files, tmp_path):
    path = make(files, tmp_path)
    with pytest.raises(exc, match=match):
        load_detector(path)


def test_a_class_refuses_another_format(files):
    with pytest.raises(CheckpointError, match="expected format 'observers.MomentumObserverDetector', got format "
                                              "'observers.KalmanObserverDetector'"):
        MomentumObserverDetector.load(files["kf"])


class _MyMOB(MomentumObserverDetector):
    """A subclass that has not registered a format of its own."""


class _ZeroCorrection:
    """A correction of the caller's own (``fit``, ``predict``, ``stream``) without a checkpoint format."""

    def fit(self, recordings, targets):
        self.nj_ = targets[0].shape[1]
        return self

    def predict(self, rec):
        return np.zeros((rec.n_samples, self.nj_))

    def stream(self):
        return self

    def step(self, sample):
        return np.zeros(self.nj_)


@pytest.mark.parametrize("make, path, exc, match", [
    (lambda d: MomentumObserverDetector(d["model"]), "det.json", NotFittedError, "call fit"),
    (lambda d: MomentumObserverDetector(d["model"]).fit([d["free"]]), ".", ConfigError, "is a folder"),
    (lambda d: _MyMOB(d["model"]).fit([d["free"]]), "det.json", ConfigError,
     "_MyMOB: no file format of its own.*register_format"),
    (lambda d: AdaptiveResidualDetector("tau_J", correction=_ZeroCorrection(), adapt=()).fit([d["free"]]),
     "det.json", ConfigError, "_ZeroCorrection has no checkpoint format of its own"),
], ids=["unfitted", "a folder", "an unregistered subclass", "a correction without a format"])
def test_bad_saves_are_refused(make, path, exc, match, arm, tmp_path):
    with pytest.raises(exc, match=match):
        make(arm).save(tmp_path / path)
