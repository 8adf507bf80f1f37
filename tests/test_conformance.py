"""Every detector the library ships passes `vsadyn.check_detector`, the one conformance suite.

A new detector joins `DETECTORS` in the same commit. The suite itself is tested
on detectors that break the protocol on purpose: each must be caught by the
check that names its fault.
"""

from __future__ import annotations

import numpy as np
import pytest

from identification import fit_torque_map
from learned import HybridDetector, LearnedDetector, TorqueEstimator
from learned.models import MODEL_NAMES
from observers import (
    AdaptiveResidualDetector,
    BiasKalmanDetector,
    KalmanObserverDetector,
    MomentumObserverDetector,
    TorqueMapResidual,
    TorqueMapResidualDetector,
)
from studies import methods as registry
from vsadyn import (
    CHECKS,
    AlwaysOn,
    ConformanceError,
    Detector,
    Never,
    OracleDetector,
    Recording,
    StreamingDetector,
    SwitchGuard,
    check_detector,
    check_is_fitted,
    collision_free_segments,
    register_format,
)
from vsadyn.checks import SKIPPED_NO_SAVE
from vsadyn.detector_io import JsonDetectorIO
from vsadyn.sim import Scenario, default_config, merge_config, nominal_arm, operation_world, simulate, true_arm, \
    with_effects

CFG = default_config()
REPORTED = {"reported_stiffness": CFG["actuator"]["stiffness"]}
LEARNED = {"epochs": 1, "threads": 1, "seed": 0}
ADAPT = ("offset", "coulomb", "viscous", "spring", "gravity")


def _estimator(spacing: int = 5, channels=("q", "dq", "dq_ref", "ddq_ref")) -> TorqueEstimator:
    return TorqueEstimator(channels=channels, n_points=4, spacing=spacing, hidden=(16,), epochs=1, threads=1, seed=0)


@pytest.fixture(scope="module")
def arm():
    """A short simulated DVSA run: free motion and collisions (level 4), and the nominal model."""
    recs = simulate([Scenario("free", 6.0, seed=201, collisions=[]),
                     Scenario("collision", 8.0, seed=202),
                     Scenario("test", 5.0, seed=203)], n_workers=1)
    free, coll, test = recs
    assert coll.n_events >= 1
    # the same motion with logged level switches (4 -> 3 -> 4), for the switch guard
    sw = simulate([Scenario("test-switch", 5.0, seed=203, levels=[(0.0, (4, 4)), (1.5, (3, 4)), (3.0, (4, 4))])],
                  n_workers=1)[0]
    return {"free": free, "collision": coll, "test": test, "switch": sw, "model": nominal_arm()}


@pytest.fixture(scope="module")
def payload_arm():
    """Short runs of the operation world with payloads grasped and released every 1.5-2.5 s: each recording
    carries the declared and the true payload (they differ by the declaration's error), and the true model."""
    cfg = merge_config(operation_world(with_effects(CFG, {"payload": 1.0})),
                       {"sim": {"n_batches": 1, "n_workers": 1},
                        "effects": {"payload": {"interval": [1.5, 2.5], "held": 1.0}}})
    free, coll = simulate([Scenario("free", 8.0, seed=301, collisions=[]), Scenario("coll", 6.0, seed=302)],
                          config=cfg, n_workers=1)
    assert coll.n_events >= 1 and free.payload_mass_true is not None
    assert np.any(free.payload_mass_true != free.payload_mass)
    return {"free": free, "collision": coll, "true": true_arm(cfg)}


@pytest.fixture(scope="module")
def stream(doosan_like):
    """A 3-joint 100 Hz robot that logs its own model torque, with two labelled pushes per recording."""
    train = doosan_like(n=3000, nj=3, seed=1, events=((1200, 1260), (2300, 2330)))
    test = doosan_like(n=3000, nj=3, seed=2, events=((1200, 1260), (2300, 2330)))
    return {"train": train, "test": test, "map": fit_torque_map(collision_free_segments(train, 0.5, 2.0))}


def _registry_case(name, train):
    """A registry method as the comparison builds it (a guarded name: its base behind `vsadyn.SwitchGuard`), on
    the recordings with logged level switches."""
    def build(d):
        ctx = registry.Context(model=d["model"], observer_options=REPORTED, noise_std=CFG["sensors"]["tau_J_noise"],
                               epochs=1, threads=1, seed=0)
        return registry.build(name, ctx), [d[k] for k in train], [d["switch"], d["collision"]]
    return "arm", build


def _arm_case(make, train):
    return lambda d: (make(d["model"]), [d[k] for k in train], [d["test"], d["collision"]])


#: name -> (fixture, build(data) -> (unfitted detector, train recordings, test recordings))
DETECTORS = {
    "MOB link, constant": ("arm", _arm_case(lambda m: MomentumObserverDetector(m, **REPORTED), ["free"])),
    # MOB-true: MOB-const on the world's true model, reading the true payload (a reference row)
    "MOB-true": ("payload_arm", lambda d: (MomentumObserverDetector(d["true"], payload="true", **REPORTED),
                                           [d["free"]], [d["collision"], d["free"]])),
    "MOB-true (registry)": ("payload_arm", lambda d: (
        registry.build("MOB-true", registry.Context(true_model=d["true"], observer_options=REPORTED)), [d["free"]],
        [d["collision"]])),
    "MOB link, dynamic": ("arm", _arm_case(lambda m: MomentumObserverDetector(m, threshold="dynamic", **REPORTED),
                                           ["free"])),
    "MOB motor, dynamic": ("arm", _arm_case(lambda m: MomentumObserverDetector(m, threshold="dynamic", side="motor"),
                                            ["free"])),
    "KF link, dynamic": ("arm", _arm_case(lambda m: KalmanObserverDetector(m, threshold="dynamic", **REPORTED),
                                          ["free"])),
    "KF motor, constant": ("arm", _arm_case(lambda m: KalmanObserverDetector(m, side="motor"), ["free"])),
    "KF filterpy": ("arm", _arm_case(lambda m: KalmanObserverDetector(m, implementation="filterpy", **REPORTED),
                                     ["free"])),
    "Oracle": ("arm", _arm_case(lambda m: OracleDetector(CFG["sensors"]["tau_J_noise"]), ["free"])),
    "Always-on": ("arm", _arm_case(lambda m: AlwaysOn(), ["free"])),
    "Never": ("arm", _arm_case(lambda m: Never(), ["free"])),
    **{name: ("arm", _arm_case(lambda m, name=name: LearnedDetector(name, **LEARNED), ["collision"]))
       for name in MODEL_NAMES if name != "Hybrid"},
    "Hybrid (momentum observer)": ("arm", _arm_case(
        lambda m: HybridDetector(arm_model=m, observer_options=REPORTED, **LEARNED), ["collision", "free"])),
    "Res-const (torque map)": ("stream", lambda d: (TorqueMapResidualDetector(d["map"], threshold="constant"),
                                                    [d["train"]], [d["test"]])),
    "Res-dyn (torque map)": ("stream", lambda d: (TorqueMapResidualDetector(d["map"], threshold="dynamic"),
                                                  [d["train"]], [d["test"]])),
    "Adaptive (momentum observer)": ("arm", _arm_case(
        lambda m: AdaptiveResidualDetector(m, adapt=ADAPT, **REPORTED), ["free"])),
    "Adaptive-state (momentum observer)": ("arm", _arm_case(
        lambda m: AdaptiveResidualDetector(m, adapt=ADAPT, threshold="dynamic", **REPORTED), ["free"])),
    "KF-bias": ("arm", _arm_case(lambda m: BiasKalmanDetector(m, **REPORTED), ["free"])),
    "FM-Net": ("arm", _arm_case(lambda m: AdaptiveResidualDetector(
        "tau_J", correction=_estimator(), adapt=(), kind="learned"), ["free"])),
    "PI-Hybrid": ("arm", _arm_case(lambda m: AdaptiveResidualDetector(
        m, correction=_estimator(), adapt=ADAPT, kind="hybrid", **REPORTED), ["free"])),
    "SwitchGuard (MOB link, raise)": ("arm", lambda d: (
        SwitchGuard(MomentumObserverDetector(d["model"], **REPORTED), window_s=0.15, factor=3.0), [d["free"]],
        [d["switch"], d["collision"]])),
    "SwitchGuard (MAD-CNN, blank)": ("arm", lambda d: (
        SwitchGuard(LearnedDetector("MAD-CNN", **LEARNED), window_s=0.1), [d["collision"]],
        [d["switch"], d["collision"]])),
    # the comparison's guarded rows (`studies.methods.guard_name`), one per family
    **{f"{name} (registry)": _registry_case(name, train) for name, train in (
        ("MOB-motor+raise1.5x150ms", ["free"]), ("MOB-const+blank100ms", ["free"]),
        ("M-CNN+raise1.5x150ms", ["collision"]), ("Hybrid+blank150ms", ["collision", "free"]),
        ("Oracle+blank150ms", ["free"]))},
    "Adaptive (torque map)": ("stream", lambda d: (AdaptiveResidualDetector(d["map"]), [d["train"]], [d["test"]])),
    "PI-Hybrid (torque map)": ("stream", lambda d: (
        AdaptiveResidualDetector(d["map"], correction=_estimator(1, ("q", "dq", "dq_ref", "tau_dyn")), kind="hybrid",
                                 adapt=("offset", "coulomb", "viscous")), [d["train"]], [d["test"]])),
    "M-CNN+cond": ("arm", lambda d: (
        LearnedDetector("M-CNN", condition=("switch",), payload_compensation=True, payload_model=d["model"], **LEARNED),
        [d["collision"]], [d["switch"], d["collision"]])),
    "MAD-CNN+cond (every channel)": ("arm", lambda d: (
        LearnedDetector("MAD-CNN", condition=("switch", "payload_mass", "payload_gravity"), payload_compensation=True,
                        payload_model=d["model"], **LEARNED), [d["collision"]], [d["switch"], d["collision"]])),
    "Hybrid+cond": ("arm", lambda d: (
        HybridDetector(arm_model=d["model"], observer_options=REPORTED, condition=("switch",), payload_compensation=True,
                       payload_model=d["model"], **LEARNED), [d["collision"], d["free"]], [d["switch"], d["collision"]])),
    "Hybrid (torque map)": ("stream", lambda d: (
        HybridDetector(residual=TorqueMapResidual(d["map"]), channels=("tau_m", "dq"), spacing=1, **LEARNED),
        [d["train"]], [d["test"]])),
}


def _all_passed(det) -> dict[str, str]:
    """What `check_detector` reports for a conforming detector (``save_load`` skipped without save/load)."""
    out = {c: "passed" for c in CHECKS}
    if not hasattr(det, "save"):
        out["save_load"] = SKIPPED_NO_SAVE
    return out


def test_every_architecture_is_covered():
    assert {n for n in MODEL_NAMES if n != "Hybrid"} <= set(DETECTORS)


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_detector_conforms(name, request):
    fixture, build = DETECTORS[name]
    det, train, test = build(request.getfixturevalue(fixture))
    report = check_detector(det, train, test)  # every stream on the whole test recordings
    assert report == _all_passed(det)
    if det.kind != "reference":  # only the reference rows (ground truth or nothing) have no file format
        assert report["save_load"] == "passed"


# --------------------------------------------------------------- the suite catches what it should
class _Base(Detector):
    """A minimal conforming detector (the torque's magnitude above a fitted level); faulty variants below."""

    kind = "model-based"

    def __init__(self, k: float = 3.0) -> None:
        self.k = k

    def fit(self, recordings):
        from vsadyn.detector import as_recording_list

        recs = as_recording_list(recordings)
        self.level_ = self.k * float(np.concatenate([np.abs(r.signal("tau_J")) for r in recs]).std())
        self.n_joints_ = recs[0].n_joints
        return self

    def _tau(self, rec):
        check_is_fitted(self, "level_")
        if not isinstance(rec, Recording):
            raise TypeError("expected a vsadyn.Recording")
        if rec.n_joints != self.n_joints_:
            from vsadyn import DimensionError

            raise DimensionError("wrong joint count")
        return rec.signal("tau_J")

    def score(self, rec):
        return np.abs(self._tau(rec)).max(axis=1) / self.level_

    def stream(self):
        check_is_fitted(self, "level_")
        return _BaseStream(self)


class _BaseStream(StreamingDetector):
    def __init__(self, det):
        self.det, self.fault, self.last = det, False, False

    def step(self, sample):
        if not sample.valid or sample.tau_J is None or not np.all(np.isfinite(sample.tau_J)):
            self.fault = True
            return self.last
        self.fault = False
        self.last = bool(np.abs(sample.tau_J).max() / self.det.level_ > 1.0)
        return self.last


class _LooksAhead(_Base):
    def score(self, rec):
        s = super().score(rec)
        return np.maximum(s, np.r_[s[1:], s[-1:]])  # the next sample leaks in


class _StreamDisagrees(_Base):
    def stream(self):
        check_is_fitted(self, "level_")
        st = _BaseStream(self)
        st.step = lambda sample: False
        return st


class _Unseeded(_Base):
    def fit(self, recordings):
        super().fit(recordings)
        self.level_ *= 1.0 + 0.01 * np.random.default_rng().random()
        return self


class _CrashesOnDrop(_Base):
    def stream(self):
        check_is_fitted(self, "level_")
        st = _BaseStream(self)

        def step(sample):
            return bool(np.abs(sample.tau_J).max() / self.level_ > 1.0) if sample.valid else 1 / 0

        st.step = step
        return st


class _NoNotFitted(_Base):
    def score(self, rec):
        return np.abs(rec.signal("tau_J")).max(axis=1) / getattr(self, "level_", 1.0)


class _WrongError(_Base):
    def _tau(self, rec):
        if not isinstance(rec, Recording):
            raise TypeError("expected a vsadyn.Recording")
        check_is_fitted(self, "level_")
        return rec.tau_J  # no joint-count check, None when missing


class _Saves(JsonDetectorIO, _Base):
    """The minimal detector with a JSON file of its own (`vsadyn.detector_io.JsonDetectorIO`)."""

    FORMAT = "tests.conformance.Saves"
    _FITTED_ATTR = "level_"
    _SAVED = ("level_", "n_joints_")


class _SavesRounded(_Saves):
    FORMAT = "tests.conformance.SavesRounded"

    def _json_state(self, path):
        state = super()._json_state(path)
        state["fitted"]["level_"] = round(self.level_, 3)  # precision lost on the way to the file
        return state


register_format(_Saves.FORMAT, _Saves)
register_format(_SavesRounded.FORMAT, _SavesRounded)


def test_a_detector_of_ones_own_saves_through_the_registry(arm):
    assert check_detector(_Saves(), [arm["free"]], [arm["collision"]]) == {c: "passed" for c in CHECKS}


@pytest.mark.parametrize("cls, check", [
    (_SavesRounded, "save_load"),
    (_LooksAhead, "causality"),
    (_StreamDisagrees, "stream"),
    (_Unseeded, "refit"),
    (_CrashesOnDrop, "dropped_samples"),
    (_NoNotFitted, "not_fitted"),
    (_WrongError, "bad_input"),
])
def test_the_suite_catches_a_broken_detector(cls, check, arm):
    assert check_detector(_Base(), [arm["free"]], [arm["collision"]]) == _all_passed(_Base())
    with pytest.raises(ConformanceError, match=rf"check_detector\({cls.__name__}\): {check}: "):
        check_detector(cls(), [arm["free"]], [arm["collision"]], checks=(check,))
    with pytest.raises(ConformanceError):  # and the whole suite fails too
        check_detector(cls(), [arm["free"]], [arm["collision"]])
