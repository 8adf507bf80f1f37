"""Observer detectors: one conformance suite over every variant, and checks on simulated data."""

from __future__ import annotations


import numpy as np
import pytest

from observers import (
    ConstantThreshold,
    DynamicThreshold,
    KalmanObserverDetector,
    MomentumObserver,
    MomentumObserverDetector,
)
from vsadyn import ConfigError, Recording, SignalError, TrainingDataError
from vsadyn.sim import Scenario, default_config, nominal_arm, simulate, true_arm

SCORE_TOL = 1e-9


@pytest.fixture(scope="module")
def sim():
    """Short simulated runs of the true plant (level 4): free motion for training, held-out free, collisions."""
    recs = simulate(
        [
            Scenario("train_free", 16.0, seed=101, collisions=[]),
            Scenario("test_free", 8.0, seed=102, collisions=[]),
            Scenario("test_collision", 12.0, seed=103),
        ],
        n_workers=1,
    )
    return dict(zip(("train_free", "test_free", "test_collision"), recs))


@pytest.fixture(scope="module")
def models():
    return {"true": true_arm(), "nominal": nominal_arm()}


#: the data-sheet stiffness table the simulated robot reports tau_J with (the link side rescales by it)
REPORTED = {"reported_stiffness": default_config()["actuator"]["stiffness"]}

VARIANTS = {
    "mob_link_constant": lambda m: MomentumObserverDetector(m, **REPORTED),
    "mob_link_dynamic": lambda m: MomentumObserverDetector(m, threshold="dynamic", **REPORTED),
    "mob_motor_constant": lambda m: MomentumObserverDetector(m, side="motor", gains=[40.0, 60.0]),
    "kf_link_constant": lambda m: KalmanObserverDetector(m, **REPORTED),
    "kf_motor_dynamic": lambda m: KalmanObserverDetector(m, side="motor", threshold="dynamic"),
    "kf_filterpy": lambda m: KalmanObserverDetector(m, implementation="filterpy", **REPORTED),
}


def _short(rec: Recording, n: int) -> Recording:
    return rec.slice(0, min(n, rec.n_samples))


@pytest.fixture(scope="module")
def fitted(sim, models):
    out = {}
    for name, make in VARIANTS.items():
        train = [_short(sim["train_free"], 4000)] if "filterpy" in name else [sim["train_free"]]
        out[name] = make(models["true"]).fit(train)
    return out


# ------------------------------------------------- streaming scores and isolation
# (the protocol itself: tests/test_conformance.py runs check_detector on every observer detector)
@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_stream_scores_and_isolation_equal_batch(name, fitted, sim):
    det = fitted[name]
    rec = _short(sim["test_collision"], 2500 if "filterpy" in name else 12000)
    score = det.score(rec)
    pred = det.predict(rec)
    np.testing.assert_array_equal(pred, score > 1.0)
    assert pred.any() and not pred.all()
    s = det.stream()
    decisions = np.empty(rec.n_samples, dtype=bool)
    scores = np.empty(rec.n_samples)
    links = np.empty(rec.n_samples, dtype=np.int8)
    for k, x in enumerate(rec.samples()):
        decisions[k] = s.step(x)
        scores[k] = s.last_score()
        links[k] = s.link
        assert not s.fault
    np.testing.assert_allclose(scores, score, rtol=SCORE_TOL, atol=SCORE_TOL)
    np.testing.assert_array_equal(decisions, pred)
    np.testing.assert_array_equal(links, det.isolate(rec).link)


@pytest.mark.parametrize("name", ["mob_link_dynamic", "kf_link_constant"])
def test_dropped_samples_raise_fault_and_hold(name, fitted, sim):
    det = fitted[name]
    rec = _short(sim["test_collision"], 3000)
    pred = det.predict(rec)
    s = det.stream()
    prev = False
    for k, x in enumerate(rec.samples()):
        if k in (1000, 2000):
            x.valid = False
        elif k == 1500:
            x.tau_J = np.array([np.nan, 1.0])
        elif k == 2500:
            x.ddq_ref = None  # a threshold feature missing (dynamic) / not needed (constant)
        d = s.step(x)
        if k in (1000, 1500, 2000) or (k == 2500 and "dynamic" in name):
            assert s.fault and d == prev
        else:
            assert not s.fault
        prev = d
    assert s.n_dropped == (4 if "dynamic" in name else 3)
    # the decisions recover: identical to predict again a while after the last gap (filter memory)
    s2 = det.stream()
    got = []
    for k, x in enumerate(rec.samples()):
        if k == 1000:
            x.valid = False
        got.append(s2.step(x))
    np.testing.assert_array_equal(np.array(got)[:1000], pred[:1000])
    assert np.mean(np.array(got)[1500:] == pred[1500:]) > 0.99


def test_stream_before_first_good_sample(fitted, sim):
    s = fitted["mob_link_constant"].stream()
    x = sim["test_free"].sample(0)
    x.valid = False
    assert s.step(x) is False and s.fault and np.isnan(s.last_score()) and np.all(np.isnan(s.tau_ext))


@pytest.mark.parametrize("make, recs, exc, msg", [
    (lambda m: MomentumObserverDetector(m, threshold="adaptive"), "free", ConfigError, "threshold: expected 'constant'"),
    (lambda m: MomentumObserverDetector(m), "collision_only", TrainingDataError, "at least one collision-free"),
    (lambda m: MomentumObserverDetector(m), "empty", TrainingDataError, "at least one training recording"),
    (lambda m: MomentumObserverDetector(m), "two_rates", TrainingDataError, "one sampling rate"),
    (lambda m: MomentumObserverDetector(m, threshold=DynamicThreshold(features=("1", "jerk"))), "free",
     SignalError, "has no signal 'jerk'"),
    (lambda m: MomentumObserverDetector(m, gains=0.0), "free", ConfigError, "gains: expected positive"),
    (lambda m: KalmanObserverDetector(m, r_p=-1.0), "free", ConfigError, "r_p: expected positive"),
])
def test_bad_input(make, recs, exc, msg, sim, models):
    free = _short(sim["train_free"], 2000)
    data = {
        "free": [free],
        "collision_only": [sim["test_collision"]],
        "empty": [],
        "two_rates": [free, Recording(t=free.t * 2, q=free.q, dq=free.dq, tau_J=free.tau_J,
                                      stiffness_level=free.stiffness_level, fs=500.0)],
    }[recs]
    with pytest.raises(exc, match=msg):
        make(models["true"]).fit(data)


def test_fit_uses_only_collision_free_recordings(sim, models):
    free = _short(sim["train_free"], 5000)
    a = MomentumObserverDetector(models["true"], **REPORTED).fit([free])
    b = MomentumObserverDetector(models["true"], **REPORTED).fit([free, sim["test_collision"]])
    np.testing.assert_array_equal(a.threshold_.eps_, b.threshold_.eps_)


# ------------------------------------------------------------- simulated data
def test_free_residual_at_sensor_noise_level(sim, models):
    """True model: free-motion residual at the level of the joint-torque sensor noise; nominal is worse."""
    from vsadyn.sim.config import DEFAULT_CONFIG

    noise = np.asarray(DEFAULT_CONFIG["sensors"]["tau_J_noise"])
    rec = sim["test_free"]
    rms = {}
    for name, m in models.items():
        r = MomentumObserver(m, **REPORTED).residual(rec)[200:]
        rms[name] = np.sqrt(np.mean(r**2, axis=0))
        if name == "true":
            assert np.all(np.abs(r.mean(axis=0)) < 0.2 * noise)  # no bias beyond a fraction of the noise
    assert np.all(rms["true"] < 2.0 * noise), rms["true"]
    assert np.all(rms["nominal"] > 1.5 * rms["true"]), (rms["nominal"], rms["true"])
    # with the exact link state the floor is the filtered torque noise itself
    exact = Recording(t=rec.t, q=rec.q_true, dq=rec.dq_true, tau_J=rec.tau_J,
                      stiffness_level=rec.stiffness_level, fs=rec.fs)
    obs = MomentumObserver(models["true"], **REPORTED)
    r = obs.residual(exact)[200:]
    a = float(np.exp(-obs.K[0] / rec.fs))
    filtered_noise = noise * np.sqrt((1 - a) / (1 + a))  # white noise through (1-a)/(1 - a z^-1)
    assert np.all(np.sqrt(np.mean(r**2, axis=0)) < 2.0 * filtered_noise)


def test_dynamic_threshold_fp_share_and_lower_than_constant(sim, models):
    train = sim["train_free"]
    for m in models.values():
        for cls in (MomentumObserverDetector, KalmanObserverDetector):
            fp_share = 1e-3
            dyn = cls(m, threshold=DynamicThreshold(fp_share=fp_share), **REPORTED).fit([train])
            fa = np.mean(dyn.predict(train))
            assert fa <= fp_share
            assert dyn.threshold_.train_fp_share_ == pytest.approx(fa)
            const = cls(m, threshold=ConstantThreshold(), **REPORTED).fit([train])  # the default constant threshold
            assert dyn.thresholds(train).mean() < const.thresholds(train).mean()
    # against the bare envelope (margin 1) the dynamic threshold is lower when the model is off
    env = MomentumObserverDetector(models["nominal"], threshold=ConstantThreshold(margin=1.0)).fit([train])
    dyn = MomentumObserverDetector(models["nominal"], threshold=DynamicThreshold(fp_share=1e-3)).fit([train])
    assert dyn.thresholds(train).mean() < env.thresholds(train).mean()


def test_detects_and_isolates_collisions(fitted, sim):
    rec = sim["test_collision"]
    assert rec.n_events >= 2
    for name in ("mob_link_constant", "kf_link_constant"):
        det = fitted[name]
        iso = det.isolate(rec)
        lab = rec.label.astype(bool)
        hit = lab & (iso.link >= 0)
        assert hit.mean() / lab.mean() > 0.8  # most contact samples are detected
        assert np.mean(iso.link[hit] == rec.contact_link[hit]) > 0.95  # and the right link is named
        # the external torque estimate tracks the true one during contact
        # (relative error over all contact samples; the estimate lags by about 1 / bandwidth)
        rel = np.linalg.norm(iso.tau_ext[lab] - rec.tau_ext[lab]) / np.linalg.norm(rec.tau_ext[lab])
        assert rel < 0.6
        np.testing.assert_array_equal(iso.tau_ext, det.residual(rec))
        # few alarms outside contact on a held-out free recording
        assert det.predict(sim["test_free"]).mean() < 0.01


def test_identified_model_within_twice_the_true_model(sim, models):
    identify = pytest.importorskip("identification.identify").identify
    res = identify([sim["train_free"]], models["nominal"])
    rec = sim["test_free"]
    for side in ("link", "motor"):
        rms = {}
        for name, m in (("true", models["true"]), ("identified", res.model)):
            r = MomentumObserver(m, side=side, **REPORTED).residual(rec)[200:]
            rms[name] = np.sqrt(np.mean(r**2, axis=0))
        assert np.all(rms["identified"] <= 2.0 * rms["true"]), (side, rms)


def test_detector_on_any_pinocchio_model():
    """The detector protocol on the 6-joint sample manipulator (Pinocchio path, no closed form)."""
    import pinocchio as pin

    model = pin.buildSampleModelManipulator()
    data = model.createData()
    rng = np.random.default_rng(9)
    n, nv = 1500, model.nv
    t = np.arange(n) / 1000.0
    w = rng.uniform(0.5, 2.0, nv)
    q = 0.4 * np.sin(np.outer(t, w))
    dq = 0.4 * w * np.cos(np.outer(t, w))
    ddq = -0.4 * w**2 * np.sin(np.outer(t, w))
    tau = np.array([pin.rnea(model, data, q[k], dq[k], ddq[k]) for k in range(n)])
    tau_J = tau + 0.02 * rng.standard_normal((n, nv))
    tau_J[1000:] += 1.0  # an external torque of -1 N m on every joint from sample 1000
    rec = Recording(t=t, q=q, dq=dq, tau_J=tau_J, ddq_ref=ddq, fs=1000.0)
    for det in (MomentumObserverDetector(model), KalmanObserverDetector(model, threshold="dynamic")):
        det.fit([rec.slice(0, 900)])
        pred = det.predict(rec)
        assert not pred[:900].any() and pred[1100:].all()
        np.testing.assert_array_equal(det.predict_stream(rec), pred)
        iso = det.isolate(rec)
        assert np.all(iso.link[1100:] == nv - 1)  # every joint loaded: the most distal one is named
        np.testing.assert_allclose(iso.tau_ext[-1], -1.0, atol=0.05)
