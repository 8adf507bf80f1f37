"""The payload description, the model that carries it, the recordings that declare it, and its identification.

- `vsadyn.Payload`: validated, JSON round trip;
- `ArmModel.with_payload`: the gravity torque grows by ``m g`` times the lever arm computed by hand (the planar
  DVSA arm, and a plain Pinocchio manipulator through its kinematics), the inertia by ``m |c|^2``;
- recordings carry the declared and the true payload (validation, files, slices, streams);
- the observers read the declared payload: their model's gravity changes by the declared ``m g l`` at the logged
  events, batch and stream alike, and `check_detector` passes on recordings that declare payloads;
- `identification.identify_payload` recovers the simulator's true payload from the static routine, and a plain
  Pinocchio arm's from static torques with noise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from identification import fit_payload, identify_payload, static_poses
from observers import (AdaptiveResidualDetector, BiasKalmanDetector, KalmanObserverDetector, MomentumObserver,
                       MomentumObserverDetector, ObserverInputs)
from vsadyn import ArmModel, Payload, Recording, check_detector, payload_runs
from vsadyn.checks import SKIPPED_NO_SAVE
from vsadyn.errors import ConfigError, DataFileError, DimensionError, NonFiniteError, SignalError, TrainingDataError
from vsadyn.sim import (Scenario, default_config, merge_config, nominal_arm, operation_world, payload_routine,
                        simulate, true_arm, with_effects)

G = 9.81
#: agreement of two computations of the same torque [N m]
TOL = 1e-9
#: identify_payload's goal (issue 28): 5 % of the mass, 1 cm of the centre of mass
GOAL_MASS, GOAL_COM = 0.05, 0.01


# ----------------------------------------------------------------- the description
def test_payload_round_trips_through_json(tmp_path):
    p = Payload(0.75, (0.2, -0.01, 0.003), link=1)
    assert Payload.from_dict(p.to_dict()) == p
    path = p.save_json(tmp_path / "payload.json")
    assert Payload.load_json(path) == p and hash(Payload.load_json(path)) == hash(p)
    assert p.com == (0.2, -0.01, 0.003) and isinstance(p.com[0], float)
    np.testing.assert_allclose(p.first_moment, 0.75 * np.array([0.2, -0.01, 0.003]))
    with pytest.raises(DataFileError, match="vsadyn.Payload"):
        Payload.from_dict({"format": "other", "version": 1, "mass": 1.0, "com": [0, 0, 0]})
    with pytest.raises(DataFileError, match="invalid"):
        Payload.from_dict({"format": "vsadyn.Payload", "version": 1, "mass": -1.0, "com": [0, 0, 0]})
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(DataFileError):
        Payload.load_json(tmp_path / "bad.json")


@pytest.mark.parametrize("kw, exc, msg", [
    ({"mass": -0.1}, ConfigError, "mass >= 0"),
    ({"mass": float("nan")}, ConfigError, "finite mass"),
    ({"mass": "heavy"}, ConfigError, "a number"),
    ({"mass": 1.0, "com": (0.1, 0.0)}, DimensionError, r"shape \(3,\)"),
    ({"mass": 1.0, "com": (0.1, np.inf, 0.0)}, ConfigError, "finite values"),
    ({"mass": 1.0, "link": 1.5}, ConfigError, "integer link"),
    ({"mass": 1.0, "link": True}, ConfigError, "integer link"),
])
def test_payload_refuses_bad_values(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        Payload(**kw)


# ----------------------------------------------------------------- the model that carries it
def test_a_payload_changes_the_planar_arm_by_m_g_l():
    arm = true_arm()
    l1 = 0.30
    rng = np.random.default_rng(0)
    for m, c in ((1.2, (0.2, 0.0, 0.0)), (0.4, (0.15, 0.03, -0.02))):
        loaded = arm.with_payload(Payload(m, c))
        assert loaded.name == "true+payload"
        for q in rng.uniform(-np.pi, np.pi, (20, 2)):
            q12 = q[0] + q[1]
            # the payload's height above joint 1 is l1 sin q1 + c_x sin q12 + c_y cos q12 (gravity -y)
            lever2 = c[0] * np.cos(q12) - c[1] * np.sin(q12)
            dg = loaded.gravity(q) - arm.gravity(q)
            np.testing.assert_allclose(dg, [m * G * (l1 * np.cos(q[0]) + lever2), m * G * lever2], atol=TOL)
            # the inertia about joint 2 grows by m (c_x^2 + c_y^2) (a point mass; c_z is along the axis)
            dM = loaded.mass_matrix(q) - arm.mass_matrix(q)
            np.testing.assert_allclose(dM[1, 1], m * (c[0] ** 2 + c[1] ** 2), atol=TOL)
    # a massless payload leaves the model as it is; a link the arm does not have is refused
    same = arm.with_payload(Payload(0.0, (0.3, 0.0, 0.0)))
    np.testing.assert_array_equal(same.inertial_parameters(), arm.inertial_parameters())
    with pytest.raises(ConfigError, match="link of this arm"):
        arm.with_payload(Payload(1.0, link=2))
    with pytest.raises(TypeError, match="vsadyn.Payload"):
        arm.with_payload(1.0)
    # the description with a payload can be saved and read back (its inertial parameters carry it)
    back = ArmModel.from_dict(arm.with_payload(Payload(1.2, (0.2, 0.0, 0.0))).to_dict())
    q = np.array([0.4, -0.3])
    np.testing.assert_allclose(back.gravity(q), arm.with_payload(Payload(1.2, (0.2, 0.0, 0.0))).gravity(q), atol=TOL)


def _axis(model, jid: int) -> np.ndarray:
    name = model.joints[jid].shortname()
    assert name in ("JointModelRX", "JointModelRY", "JointModelRZ"), name
    return np.eye(3)["XYZ".index(name[-1])]


def test_a_payload_on_a_plain_pinocchio_manipulator():
    """The gravity torque of a point mass by hand: ``dg_i = -m g0 . (a_i x (p - o_i))`` from the kinematics."""
    arm = ArmModel.from_pinocchio(pin.buildSampleModelManipulator())
    pm = arm.pin_model
    data = pm.createData()
    rng = np.random.default_rng(1)
    g0 = np.asarray(pm.gravity.linear)
    for link, m, c in ((-1, 0.7, (0.02, -0.03, 0.05)), (2, 1.3, (0.1, 0.0, -0.04))):
        pl = Payload(m, c, link=link)
        loaded = arm.with_payload(pl)
        jid = pl.joint_index(pm.njoints - 1) + 1
        for q in rng.uniform(-np.pi, np.pi, (10, pm.nq)):
            pin.forwardKinematics(pm, data, q)
            p = data.oMi[jid].act(np.asarray(c))  # the payload in the base frame
            expect = np.zeros(pm.nv)
            j = jid
            while j > 0:  # every joint up the chain carries it
                o, R = data.oMi[j].translation, data.oMi[j].rotation
                expect[pm.joints[j].idx_v] = -m * g0 @ np.cross(R @ _axis(pm, j), p - o)
                j = pm.parents[j]
            np.testing.assert_allclose(loaded.gravity(q) - arm.gravity(q), expect, atol=TOL)


# ----------------------------------------------------------------- recordings that declare it
def _still(n: int = 400, nj: int = 2, **kw) -> Recording:
    return Recording(t=np.arange(n) / 1e3, q=np.tile([0.6, 0.3], (n, 1))[:, :nj], dq=np.zeros((n, nj)),
                     tau_J=np.zeros((n, nj)), **kw)


@pytest.mark.parametrize("kw, exc, msg", [
    ({"payload_mass": np.ones(10)}, SignalError, "payload_com: expected with payload_mass"),
    ({"payload_com": np.zeros((10, 3))}, SignalError, "payload_mass: expected with payload_com"),
    ({"payload_mass": np.ones(9), "payload_com": np.zeros((10, 3))}, DimensionError, r"payload_mass: expected shape \(10,\)"),
    ({"payload_mass": np.ones(10), "payload_com": np.zeros((10, 2))}, DimensionError, r"payload_com: expected shape \(10, 3\)"),
    ({"payload_mass": np.r_[np.ones(9), np.nan], "payload_com": np.zeros((10, 3))}, NonFiniteError, "sample 9"),
    ({"payload_mass": np.ones(10), "payload_com": np.full((10, 3), np.inf)}, NonFiniteError, "payload_com"),
    ({"payload_mass": -np.ones(10), "payload_com": np.zeros((10, 3))}, SignalError, "masses >= 0"),
    ({"payload_mass_true": np.ones(10)}, SignalError, "payload_com_true"),
])
def test_recording_refuses_bad_payloads(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        _still(10, **kw)


def test_recording_payload_survives_files_slices_and_streams(tmp_path):
    n = 300
    mass = np.r_[np.zeros(100), np.full(200, 0.8)]
    com = np.zeros((n, 3))
    com[100:, 0] = 0.2
    rec = _still(n, payload_mass=mass, payload_com=com, payload_mass_true=mass * 1.05, payload_com_true=com)
    back = Recording.load(rec.save(tmp_path / "r.npz"))
    for name in ("payload_mass", "payload_com", "payload_mass_true", "payload_com_true"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name))
    part = rec.slice(50, 150)
    np.testing.assert_array_equal(part.payload_mass, mass[50:150])
    assert part.payload_com.shape == (100, 3)
    runs = payload_runs(rec)
    assert [(a, b) for a, b, _ in runs] == [(0, 100), (100, 300)]
    assert runs[1][2] == Payload(0.8, (0.2, 0.0, 0.0)) and payload_runs(rec, truth=True)[1][2].mass == 0.8 * 1.05
    s = rec.sample(150)
    assert s.payload_mass == 0.8 and np.array_equal(s.payload_com, [0.2, 0.0, 0.0])
    # a recording without a payload (every file written before the fields existed) still loads, without one
    old = _still(n)
    loaded = Recording.load(old.save(tmp_path / "old.npz"))
    assert loaded.payload_mass is None and payload_runs(loaded) is None and loaded.sample(0).payload_mass is None
    # from a robot's own log: one declaration for the whole log
    arr = Recording.from_arrays(np.zeros((n, 2)), fs=1000.0, payload_mass=0.5, payload_com=[0.1, 0.0, 0.0])
    assert np.all(arr.payload_mass == 0.5) and arr.payload_com.shape == (n, 3)
    with pytest.raises(SignalError, match="both"):
        Recording.from_arrays(np.zeros((n, 2)), fs=1000.0, payload_mass=0.5)


# ----------------------------------------------------------------- observers that read it
def test_the_observers_model_changes_by_the_declared_m_g_l_at_the_logged_events():
    model = nominal_arm()
    n = 400
    q = np.tile([0.6, 0.3], (n, 1))
    mass = np.r_[np.zeros(150), np.full(150, 1.1), np.full(100, 0.4)]
    com = np.zeros((n, 3))
    com[150:300] = [0.21, 0.0, 0.0]
    com[300:] = [0.12, 0.02, 0.0]
    rec = _still(n, payload_mass=mass, payload_com=com)
    bare = _still(n)
    for side in ("link", "motor"):
        inp = ObserverInputs(model, side=side)
        if side == "motor":
            rec_s = _still(n, payload_mass=mass, payload_com=com, tau_m=np.zeros((n, 2)), dtheta=np.zeros((n, 2)))
            bare_s = _still(n, tau_m=np.zeros((n, 2)), dtheta=np.zeros((n, 2)))
        else:
            rec_s, bare_s = rec, bare
        _, u = inp.batch(rec_s)
        _, u0 = inp.batch(bare_s)
        q12 = q[:, 0] + q[:, 1]
        lever2 = com[:, 0] * np.cos(q12) - com[:, 1] * np.sin(q12)
        mgl = np.stack([mass * G * (0.30 * np.cos(q[:, 0]) + lever2), mass * G * lever2], axis=1)
        np.testing.assert_allclose(u0 - u, mgl, atol=TOL)  # u holds -g(q): the declared payload's m g l more
        stream = ObserverInputs(model, side=side)
        u_s = np.array([stream.step(rec_s.sample(k))[1] for k in range(n)])
        np.testing.assert_allclose(u_s, u, atol=TOL)
        ignore = ObserverInputs(model, side=side, declared_payload=False)
        np.testing.assert_array_equal(ignore.batch(rec_s)[1], u0)
    # a declaration the observer cannot use is a dropped sample, as a non-finite value is
    s = rec.sample(200)
    s.payload_mass = -1.0
    assert ObserverInputs(model).step(s) is None
    # and the same on a plain Pinocchio model (the closed form does not apply)
    plain = ObserverInputs(pin.buildSampleModelManipulator())
    n6 = 50
    q6 = np.tile(np.linspace(-0.5, 0.7, 6), (n6, 1))
    r6 = Recording(t=np.arange(n6) / 1e3, q=q6, dq=np.zeros((n6, 6)), tau_J=np.zeros((n6, 6)),
                   payload_mass=np.full(n6, 0.6), payload_com=np.tile([0.01, 0.02, 0.03], (n6, 1)))
    arm6 = ArmModel.from_pinocchio(pin.buildSampleModelManipulator())
    dg = arm6.with_payload(Payload(0.6, (0.01, 0.02, 0.03))).gravity(q6[0]) - arm6.gravity(q6[0])
    np.testing.assert_allclose(plain.batch(Recording(t=r6.t, q=q6, dq=r6.dq, tau_J=r6.tau_J))[1] - plain.batch(r6)[1],
                               np.tile(dg, (n6, 1)), atol=TOL)


@pytest.fixture(scope="module")
def declared():
    """Short simulated runs of the operation world with declared payloads grasped and released every 1.5-2.5 s."""
    cfg = merge_config(operation_world(with_effects(default_config(), {"payload": 1.0})),
                       {"sim": {"n_batches": 1, "n_workers": 1},
                        "effects": {"payload": {"interval": [1.5, 2.5], "held": 1.0}}})
    free, coll = simulate([Scenario("free", 8.0, seed=301, collisions=[]), Scenario("coll", 6.0, seed=302)],
                          config=cfg, n_workers=1)
    assert len(free.meta["world"]["payload_events"]) >= 3 and coll.n_events >= 1
    return {"free": free, "coll": coll}


def test_a_declared_payload_keeps_the_momentum_observer_quiet(declared):
    rec = declared["free"]
    model = true_arm()
    obs = MomentumObserver(model, reported_stiffness=nominal_arm().stiffness_table)
    r = obs.residual(rec)
    r_blind = obs.residual(dataclasses.replace(rec, payload_mass=None, payload_com=None))  # nothing declared
    held = rec.payload_mass_true > 0.3
    assert held.sum() > 1000
    q12 = rec.q_true[:, 0] + rec.q_true[:, 1]
    mgl = rec.payload_mass_true * G * rec.payload_com_true[:, 0] * np.cos(q12)
    # undeclared, the payload is an error of its m g l on joint 2 (and of its inertia while the arm moves);
    # declared, what is left is the declaration's 5-10 % error (and the ideal world's noise)
    blind = np.median(r_blind[held, 1] / mgl[held])
    assert -1.3 < blind < -0.9, blind
    assert np.median(np.abs(r[held, 1])) < 0.2 * np.median(np.abs(r_blind[held, 1]))


@pytest.mark.parametrize("make", [
    lambda m, o: MomentumObserverDetector(m, **o),
    lambda m, o: MomentumObserverDetector(m, threshold="dynamic", side="motor"),
    lambda m, o: KalmanObserverDetector(m, threshold="dynamic", **o),
    lambda m, o: BiasKalmanDetector(m, **o),
    lambda m, o: AdaptiveResidualDetector(m, adapt=("offset", "coulomb", "viscous", "spring", "gravity"), **o),
], ids=["MOB link", "MOB motor", "KF", "KF-bias", "Adaptive"])
def test_the_observer_detectors_pass_the_conformance_suite_on_declared_payloads(declared, make):
    det = make(nominal_arm(), {"reported_stiffness": default_config()["actuator"]["stiffness"]})
    report = check_detector(det, [declared["free"]], [declared["coll"]], stream_samples=1500)
    assert all(v in ("passed", SKIPPED_NO_SAVE) for v in report.values()), report


# ----------------------------------------------------------------- identified instead of declared
def test_identify_payload_recovers_the_simulators_true_payload():
    true = Payload(0.8, (0.19, 0.012, 0.0))
    poses = np.array([[1.2, -1.3], [1.57, 1.0], [2.0, -1.5], [2.0, 0.3]])
    ideal = merge_config(default_config(), {"sim": {"n_batches": 1, "n_workers": 1}})
    cable = with_effects(ideal, {"cable_torque": 1.0})  # a static torque the arm's model does not have
    kw = dict(poses=poses, move_s=0.6, hold_s=1.6)
    rec, rec_c, tare_c = simulate([payload_routine(true, seed=4, **kw), payload_routine(true, seed=5, **kw),
                                   payload_routine(Payload(0.0), seed=6, name="tare", **kw)],
                                  config=ideal, run_configs=[ideal, cable, cable], n_workers=1)
    assert np.all(rec.payload_mass == 0.0) and np.all(rec.payload_mass_true == 0.8)  # nothing declared meanwhile
    nominal = nominal_arm()
    plant = true_arm()
    opts = {"reported_stiffness": nominal.stiffness_table}
    fit = fit_payload(rec, plant, **opts)
    assert fit.poses.n_poses == 4 and np.all(fit.poses.n_windows == 2)  # every pose reached from both sides
    assert fit.unidentified == ("m c_z",)  # gravity never acts along a planar arm's joint axes

    def errors(p: Payload) -> tuple[float, float]:
        return abs(p.mass - true.mass) / true.mass, float(np.linalg.norm(np.subtract(p.com, true.com)))

    p = identify_payload(rec, plant, **opts)
    assert p == fit.payload and p.link == -1
    mass_err, com_err = errors(p)
    assert mass_err < GOAL_MASS / 5 and com_err < GOAL_COM / 5, (mass_err, com_err)
    # a cable's pull that the model lacks enters the estimate (its stiffness about the rest pose mimics a mass
    # on joint 1's lever) ...
    m_c, c_c = errors(identify_payload(rec_c, plant, **opts))
    assert m_c > GOAL_MASS
    # ... and a tare, the same routine without the payload, cancels its pull (what is left is its hysteresis,
    # which damps the arm's settling at a rate that the payload changes)
    m_t, c_t = errors(identify_payload(rec_c, plant, tare=tare_c, **opts))
    assert m_t < GOAL_MASS / 2 and m_t < m_c / 10 and c_t < c_c / 3, (m_t, c_t, m_c, c_c)
    with pytest.raises(TrainingDataError, match="tare has no pose"):
        fit_payload(rec, plant, tare=tare_c.slice(0, 8000), **opts)


def test_identify_payload_on_a_plain_pinocchio_arm():
    """Static torques of a rigid manipulator with noise, each pose reached from both sides (a friction of +-b)."""
    arm = ArmModel.from_pinocchio(pin.buildSampleModelManipulator())
    true = Payload(1.3, (0.03, -0.02, 0.06))
    loaded = arm.with_payload(true)
    rng = np.random.default_rng(7)
    recs = []
    friction = 0.05 * np.sign(rng.standard_normal(arm.nv))
    for q in rng.uniform(-1.5, 1.5, (8, arm.nq)):
        for side in (1.0, -1.0):
            n = 1000
            tau = loaded.gravity(q) + side * friction + 0.01 * rng.standard_normal((n, arm.nv))
            recs.append(Recording(t=np.arange(n) / 1e3, q=np.tile(q, (n, 1)), dq=np.zeros((n, arm.nv)), tau_J=tau))
    fit = fit_payload(recs, arm.pin_model, settle_s=0.0, average_s=1.0)
    assert fit.unidentified == () and np.all(fit.poses.n_windows == 2)
    np.testing.assert_allclose(fit.poses.spread, np.tile(np.abs(friction), (8, 1)), atol=0.002)
    p = fit.payload
    assert abs(p.mass - true.mass) / true.mass < 1e-3
    np.testing.assert_allclose(p.com, true.com, atol=1e-3)
    with pytest.raises(Exception, match="rest"):
        static_poses([Recording(t=np.arange(100) / 1e3, q=np.zeros((100, 6)), dq=np.ones((100, 6)),
                                tau_J=np.zeros((100, 6)))])


def test_the_tare_is_carried_to_the_sagged_rest_by_the_models_gravity():
    """The loaded link sags on its springs, so the tare's rests lie a little off the loaded ones: the tare's
    torque plus the model's gravity step between the two rests recovers the payload exactly, where the tare's
    torque alone would not; an unmodelled constant torque (a cable's pull) still cancels."""
    arm = ArmModel.from_pinocchio(pin.buildSampleModelManipulator())
    true = Payload(1.1, (0.02, 0.03, -0.05))
    loaded = arm.with_payload(true)
    pull = np.linspace(0.2, -0.3, arm.nv)  # what the model lacks, the same in both runs
    rng = np.random.default_rng(3)
    n = 1000

    def hold(q, tau):
        return Recording(t=np.arange(n) / 1e3, q=np.tile(q, (n, 1)), dq=np.zeros((n, arm.nv)),
                         tau_J=np.tile(tau, (n, 1)))

    poses = rng.uniform(-1.5, 1.5, (8, arm.nq))
    sag = 0.004 * rng.standard_normal(poses.shape)  # the loaded rests, a few mrad off the tare's
    recs = [hold(q + s, loaded.gravity(q + s) + pull) for q, s in zip(poses, sag)]
    tare = [hold(q, arm.gravity(q) + pull) for q in poses]
    fit = fit_payload(recs, arm.pin_model, settle_s=0.0, average_s=1.0, tare=tare)
    assert fit.unidentified == ()
    assert abs(fit.payload.mass - true.mass) < 1e-9 * true.mass
    np.testing.assert_allclose(fit.payload.com, true.com, atol=1e-9)
    # the tare's own torque at its own rest would leave the gravity step in the fit
    W = [pin.computeJointTorqueRegressor(arm.pin_model, arm.create_data(), q + s, np.zeros(arm.nv),
                                         np.zeros(arm.nv))[:, -10:-6] for q, s in zip(poses, sag)]
    y = [loaded.gravity(q + s) - arm.gravity(q) for q, s in zip(poses, sag)]
    phi = np.linalg.lstsq(np.concatenate(W), np.concatenate(y), rcond=None)[0]
    assert abs(phi[0] - true.mass) > 1e3 * abs(fit.payload.mass - true.mass)
