"""The learned detectors' conditioning on what the robot logs (`learned.condition`).

On recordings that no simulator made (`learned.synthetic` motion with hand-written level logs and payload
declarations): the switch age against a count by hand, the payload's gravity torque against Pinocchio's gravity
of the loaded and the plain model, the stream against the batch form bit for bit for every architecture and the
hybrid, causality, checkpoints, and the compensation against the plain detector on the compensated torque.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from learned import HybridDetector, LearnedDetector, load_learned_detector
from learned.condition import PayloadGravity, switch_age
from learned.models import MODEL_NAMES
from learned.synthetic import synthetic_recording
from vsadyn import CheckpointError, ConfigError, Payload, SignalError
from vsadyn.sim import nominal_arm

#: the closed-form gravity against Pinocchio's (summation order only)
GRAVITY_TOL = 1e-12
FAST = {"epochs": 1, "threads": 1, "seed": 0}
COND = ("switch", "payload_mass", "payload_gravity")


def logged(rec, switches=(), payloads=()):
    """``rec`` with a level log (``(sample, joint, new level)`` switches from level 4) and payload declarations
    (``(start, stop, mass, com)``; none declared elsewhere, a mass of 0)."""
    n, nj = rec.n_samples, rec.n_joints
    lv = np.full((n, nj), 4, np.int8)
    for k, j, level in switches:
        lv[k:, j] = level
    m, c = np.zeros(n), np.zeros((n, 3))
    for a, b, mass, com in payloads:
        m[a:b], c[a:b] = mass, com
    return dataclasses.replace(rec, stiffness_level=lv, payload_mass=m, payload_com=c)


@pytest.fixture(scope="module")
def data():
    model = nominal_arm()
    train = logged(synthetic_recording(3.0, seed=31, event_rate=2.0), [(700, 0, 3), (1900, 1, 2)])
    test = logged(synthetic_recording(2.0, seed=32, event_rate=2.0), [(500, 0, 3), (500, 1, 3), (1200, 1, 4)],
                  [(800, 1600, 0.7, (0.1, 0.02, 0.0))])
    return {"model": model, "train": train, "test": test}


def _stream(det, rec):
    s = det.stream()
    steps, ps = [], []
    for x in rec.samples():
        steps.append(s.step(x))
        ps.append(s.last_score())
    return np.array(steps), np.array(ps)


def test_switch_age_counts_from_each_joints_own_switch():
    t = np.arange(10) * 0.01
    lv = np.array([[4, 4], [4, 4], [3, 4], [3, 4], [3, 4], [3, 2], [3, 2], [4, 2], [4, 2], [4, 2]])
    got = switch_age(t, lv, 0.035)
    # joint 0 switches at samples 2 and 7, joint 1 at 5; the horizon before a joint's first switch
    want0 = [0.035, 0.035, 0.0, 0.01, 0.02, 0.03, 0.035, 0.0, 0.01, 0.02]
    want1 = [0.035] * 5 + [0.0, 0.01, 0.02, 0.03, 0.035]
    np.testing.assert_allclose(got[:, 0], want0, atol=1e-15)
    np.testing.assert_allclose(got[:, 1], want1, atol=1e-15)


def test_payload_gravity_is_the_loaded_models_gravity_less_the_plain_ones(data):
    model = data["model"]
    pg = PayloadGravity(model)
    p = Payload(0.7, (0.1, 0.02, 0.0))
    loaded = model.with_payload(p)
    rng = np.random.default_rng(5)
    q = rng.uniform(-2.0, 2.0, size=(20, 2))
    want = np.array([loaded.gravity(x) - model.gravity(x) for x in q])  # Pinocchio's gravity, per sample
    np.testing.assert_allclose(pg.torque(q, p), want, atol=GRAVITY_TOL)
    assert np.all(pg.torque(q, Payload(0.0)) == 0.0)
    # the payload's torque on the last joint is its weight times its horizontal lever arm about that joint
    assert np.abs(want[:, 1]).max() <= 0.7 * 9.81 * np.hypot(0.1, 0.02) + 1e-9
    rec = data["test"]
    g = pg.batch(rec)
    assert np.all(g[:800] == 0.0) and np.all(g[1600:] == 0.0) and np.abs(g[800:1600]).max() > 0.05


def test_conditioning_channels_are_what_the_recording_logs(data):
    det = LearnedDetector("M-CNN", condition=COND, payload_model=data["model"], **FAST).fit([data["train"]])
    assert det.input_channels == ("tau_J", "dq") + COND
    rec = data["test"]
    raw = det._raw(rec)
    np.testing.assert_array_equal(raw[:, :, 0], rec.tau_J)
    np.testing.assert_array_equal(raw[:, :, 2], switch_age(rec.t, rec.stiffness_level, det.switch_horizon_s))
    np.testing.assert_array_equal(raw[:, 0, 3], rec.payload_mass)
    np.testing.assert_array_equal(raw[:, :, 4], PayloadGravity(data["model"]).batch(rec))
    # off by default: the network sees the signal channels only
    plain = LearnedDetector("M-CNN", **FAST)
    assert plain.input_channels == ("tau_J", "dq")
    assert np.array_equal(plain._raw(rec), np.stack([rec.tau_J, rec.dq], axis=2))


@pytest.mark.parametrize("name", [n for n in MODEL_NAMES if n != "Hybrid"])
def test_stream_equals_score_bit_for_bit_with_every_conditioning(name, data):
    det = LearnedDetector(name, condition=COND, payload_compensation=True, payload_model=data["model"],
                          **FAST).fit([data["train"]])
    steps, ps = _stream(det, data["test"])
    assert np.array_equal(ps, det.score(data["test"], precision="float64"))
    assert np.array_equal(steps, det.predict(data["test"]))


def test_the_hybrids_conditioned_stream_takes_the_decisions_of_predict(data):
    det = HybridDetector(arm_model=data["model"], condition=("switch",), payload_compensation=True,
                         payload_model=data["model"], **FAST).fit([data["train"]])
    assert det.input_channels == ("tau_J", "dq", "residual", "switch")
    steps, ps = _stream(det, data["test"])
    # the observer's streaming residual equals its batch one to rounding (as for the plain hybrid)
    np.testing.assert_allclose(ps, det.score(data["test"], precision="float64"), rtol=0, atol=1e-12)
    assert np.array_equal(steps, det.predict(data["test"]))


def test_conditioning_is_causal(data):
    det = LearnedDetector("MAD-CNN", condition=COND, payload_compensation=True, payload_model=data["model"],
                          **FAST).fit([data["train"]])
    rec = data["test"]
    k = 1000
    later = rec.stiffness_level.copy()
    later[k + 1:, 0] = 2  # a switch after k, and another declaration
    mass = rec.payload_mass.copy()
    mass[k + 1:] = 1.5
    other = dataclasses.replace(rec, stiffness_level=later, payload_mass=mass, tau_J=rec.tau_J.copy())
    other.tau_J[k + 1:] += 3.0
    a, b = det.score(rec), det.score(other)
    assert np.array_equal(a[:k + 1], b[:k + 1])
    assert not np.array_equal(a[k + 1:], b[k + 1:])


def test_compensation_is_the_plain_detector_on_the_compensated_torque(data):
    """Without a declaration in training the compensated detector trains the plain one's network bit for bit;
    on a recording with one it scores what the plain detector scores on tau_J less the payload's gravity."""
    model = data["model"]
    plain = LearnedDetector("M-CNN", **FAST).fit([data["train"]])
    train_free = dataclasses.replace(data["train"], payload_mass=None, payload_com=None)
    comp = LearnedDetector("M-CNN", payload_compensation=True, payload_model=model, **FAST).fit([train_free])
    for k, v in plain.net_.state_dict().items():
        assert np.array_equal(v.numpy(), comp.net_.state_dict()[k].numpy()), k
    rec = data["test"]
    unloaded = dataclasses.replace(rec, tau_J=rec.tau_J - PayloadGravity(model).batch(rec))
    assert np.array_equal(comp.score(rec), plain.score(unloaded))
    assert not np.array_equal(comp.score(rec), plain.score(rec))


def test_a_checkpoint_keeps_the_conditioning(data, tmp_path):
    det = LearnedDetector("MNN", condition=("switch", "payload_gravity"), switch_horizon_s=0.2,
                          payload_compensation=True, payload_model=data["model"], **FAST).fit([data["train"]])
    path = det.save(tmp_path / "cond.pt")
    back = load_learned_detector(path)
    assert back.condition == ("switch", "payload_gravity") and back.switch_horizon_s == 0.2
    assert back.payload_compensation and back.payload_model.to_dict() == data["model"].to_dict()
    assert np.array_equal(back.score(data["test"]), det.score(data["test"]))
    other = LearnedDetector("MNN", condition=("switch", "payload_gravity"), switch_horizon_s=0.3,
                            payload_compensation=True, payload_model=data["model"], **FAST)
    with pytest.raises(CheckpointError, match="switch_horizon_s=0.2"):
        other.load_checkpoint(path)
    with pytest.raises(CheckpointError, match="trained on channels"):
        LearnedDetector("MNN", **FAST).load_checkpoint(path)


@pytest.mark.parametrize("kw, exc, msg", [
    ({"condition": ("level_age",)}, ConfigError, "condition: expected names among"),
    ({"condition": ("switch", "switch")}, ConfigError, "channels: expected distinct names"),
    ({"condition": ("payload_gravity",)}, ConfigError, "expected payload_model"),
    ({"payload_compensation": True}, ConfigError, "expected payload_model"),
    ({"payload_compensation": True, "channels": ("q", "dq")}, ConfigError, "expected a torque channel"),
    ({"condition": ("switch",), "switch_horizon_s": 0.0}, ConfigError, "switch_horizon_s: expected a positive"),
    ({"condition": ("payload_gravity",), "payload_model": "arm.json"}, ConfigError, "expected a vsadyn.ArmModel"),
])
def test_bad_conditioning_is_refused(kw, exc, msg, data):
    with pytest.raises(exc, match=msg):
        LearnedDetector("M-CNN", **{**FAST, **kw}).fit([data["train"]])


def test_a_switch_channel_needs_the_logged_levels(data):
    rec = dataclasses.replace(data["train"], stiffness_level=None)
    with pytest.raises(SignalError, match="stiffness_level"):
        LearnedDetector("M-CNN", condition=("switch",), **FAST).fit([rec])
