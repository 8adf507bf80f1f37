"""Observers against physics and independent computations.

Noise-free reference data come from scipy's ``solve_ivp`` on the elastic-joint
equations (link + motor + spring), independent of the library's simulator.
"""

from __future__ import annotations

import sys
import subprocess

import control
import numpy as np
import pinocchio as pin
import pytest
from filterpy.kalman import KalmanFilter
from scipy.integrate import solve_ivp

from observers import (
    KalmanDisturbanceObserver,
    MomentumObserver,
    MomentumObserverDetector,
    PinocchioDynamics,
    PlanarTwoLinkDynamics,
    bandwidth,
    link_dynamics,
    observer_summary,
    transfer_function,
)
from observers.inputs import ObserverInputs
from vsadyn import ArmModel, ConfigError, DimensionError, Recording, Sample, SignalError
from vsadyn.sim import nominal_arm, true_arm

FS = 1000.0
STEP_RTOL = 1e-3  # the tolerance on the step response
CLOSED_FORM_TOL = 1e-10
FILTERPY_TOL = 1e-9
T_STEP = 0.3  # s, external torque step (a sample instant)
TAU_STEP = np.array([1.0, -0.5])  # N m


# ------------------------------------------------------------------ reference data
def _elastic_run(model: ArmModel, duration: float = 1.0, t_step: float = T_STEP, tau_step=TAU_STEP):
    """Noise-free elastic-joint arm under state feedback, external torque step at ``t_step``.

    Returns a `Recording` with exact q, q', theta, theta', tau_J = K4 (theta - q), tau_m.
    """
    K = model.stiffness_table[:, -1]
    B = model.rotor_inertia
    q0 = np.array([0.3, 0.6])

    def qd(t):
        return q0 + np.array([0.8, 1.0]) * t + 0.1 * np.sin(3 * t), np.array([0.8, 1.0]) + 0.3 * np.cos(3 * t)

    def tau_m_of(t, x):
        q, th, dq, dth = x[0:2], x[2:4], x[4:6], x[6:8]
        qr, dqr = qd(t)
        return model.gravity(q) + 40.0 * (qr - th) + 4.0 * (dqr - dth) + model.motor_friction.torque(dth)

    def rhs(t, x, tau_ext):
        q, th, dq, dth = x[0:2], x[2:4], x[4:6], x[6:8]
        tau_J = K * (th - q)
        M = model.mass_matrix(q)
        ddq = np.linalg.solve(M, tau_J + tau_ext - model.nle(q, dq) - model.link_friction.torque(dq))
        ddth = (tau_m_of(t, x) - tau_J - model.motor_friction.torque(dth)) / B
        return np.concatenate([dq, dth, ddq, ddth])

    qr0, dqr0 = qd(0.0)
    x0 = np.concatenate([q0, q0 + model.gravity(q0) / K, dqr0, dqr0])
    n = int(round(duration * FS)) + 1
    t = np.arange(n) / FS
    k_step = int(round(t_step * FS))
    xs = []
    for lo, hi, te in ((0, k_step, np.zeros(2)), (k_step, n - 1, np.asarray(tau_step, dtype=float))):
        sol = solve_ivp(rhs, (t[lo], t[hi]), x0, t_eval=t[lo : hi + 1], args=(te,), method="DOP853",
                        rtol=1e-11, atol=1e-12)
        assert sol.success
        xs.append(sol.y.T if not xs else sol.y.T[1:])
        x0 = sol.y[:, -1]
    X = np.concatenate(xs)
    q, th, dq, dth = X[:, 0:2], X[:, 2:4], X[:, 4:6], X[:, 6:8]
    tau_m = np.array([tau_m_of(tk, xk) for tk, xk in zip(t, X)])
    tau_ext = np.where(t[:, None] >= t_step, tau_step, 0.0) * np.ones((1, 2))
    return Recording(t=t, q=q, dq=dq, theta=th, dtheta=dth, tau_J=K * (th - q), tau_m=tau_m,
                     stiffness_level=np.full((n, 2), 4, dtype=np.int8), tau_ext=tau_ext,
                     meta={"name": "elastic_step"}, fs=FS)


@pytest.fixture(scope="module")
def true_model():
    return true_arm()


@pytest.fixture(scope="module")
def step_rec(true_model):
    return _elastic_run(true_model)


def _step_expectation(t, K, tau):
    tt = np.clip(t - T_STEP, 0.0, None)
    return (1.0 - np.exp(-np.outer(tt, K))) * tau


# ----------------------------------------------------------------------- dynamics
@pytest.mark.parametrize("which", ["nominal", "true", "random_params"])
def test_closed_form_equals_pinocchio(which):
    model = nominal_arm() if which == "nominal" else true_arm()
    rng = np.random.default_rng(3)
    if which == "random_params":
        model = model.with_inertial_parameters(model.inertial_parameters() * rng.uniform(0.5, 1.5, 20), check=False)
    cf = link_dynamics(model)
    assert isinstance(cf, PlanarTwoLinkDynamics)
    ref = PinocchioDynamics(model.pin_model)
    q, dq = rng.uniform(-3, 3, (50, 2)), rng.uniform(-4, 4, (50, 2))
    p, beta = cf.momentum_batch(q, dq)
    p_ref, beta_ref = ref.momentum_batch(q, dq)
    np.testing.assert_allclose(p, p_ref, atol=CLOSED_FORM_TOL, rtol=0)
    np.testing.assert_allclose(beta, beta_ref, atol=CLOSED_FORM_TOL, rtol=0)
    for k in range(5):
        ps, bs = cf.momentum_step(q[k].tolist(), dq[k].tolist())
        np.testing.assert_allclose(ps, p_ref[k], atol=CLOSED_FORM_TOL, rtol=0)
        np.testing.assert_allclose(bs, beta_ref[k], atol=CLOSED_FORM_TOL, rtol=0)
        np.testing.assert_allclose(cf.mass_matrix(q[k]), model.mass_matrix(q[k]), atol=CLOSED_FORM_TOL, rtol=0)
        # C^T q' - g from the library's model methods (M' = C + C^T)
        C = model.coriolis_matrix(q[k], dq[k])
        np.testing.assert_allclose(bs, C.T @ dq[k] - model.gravity(q[k]), atol=CLOSED_FORM_TOL, rtol=0)


def test_closed_form_not_used_for_other_models():
    pm = pin.buildSampleModelManipulator()
    assert isinstance(link_dynamics(pm), PinocchioDynamics)
    with pytest.raises(DimensionError, match="closed_form=True: expected a planar arm"):
        link_dynamics(pm, closed_form=True)


def test_friction_scalar_equals_vectorised(true_model):
    inp = ObserverInputs(true_model, side="motor")
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, dq, dth, tau = (rng.uniform(-2, 2, 2) for _ in range(4))
        s = Sample(t=0.0, q=q, dq=dq, dtheta=dth, tau_m=tau, stiffness_level=np.array([4, 4], dtype=np.int8))
        z, u = inp.step(s)
        zg, ug = inp._step_generic(q, dq, tau, dth, s.stiffness_level)
        np.testing.assert_allclose(z, zg, atol=1e-12, rtol=0)
        np.testing.assert_allclose(u, ug, atol=1e-12, rtol=0)


# ------------------------------------------------------------------- step response
@pytest.mark.parametrize("side", ["link", "motor"])
@pytest.mark.parametrize("gains", [50.0, (80.0, 30.0)])
def test_mob_step_response_follows_first_order(step_rec, true_model, side, gains):
    """r(t) = (1 - exp(-K_O t)) tau_ext within 1e-3 relative (noise-free, true model)."""
    obs = MomentumObserver(true_model, gains=gains, side=side, reported_stiffness=true_model.stiffness_table)
    r = obs.residual(step_rec)
    expect = _step_expectation(step_rec.t, obs.K, TAU_STEP)
    err = np.abs(r - expect) / np.abs(TAU_STEP)
    assert err.max() < STEP_RTOL, f"max relative error {err.max():.2e}"
    # the streaming form gives the same
    obs.reset()
    rs = np.array([obs.step(s) for s in step_rec.samples()])
    np.testing.assert_allclose(rs, r, atol=1e-12, rtol=0)


def test_stiffness_rescaling_restores_the_true_torque(step_rec, true_model):
    """The robot reports tau_J with the data-sheet table; rescaling to the model's table undoes it."""
    nominal_K = nominal_arm().stiffness_table
    reported = step_rec.tau_J * nominal_K[:, -1] / true_model.stiffness_table[:, -1]
    rec = Recording(t=step_rec.t, q=step_rec.q, dq=step_rec.dq, tau_J=reported,
                    stiffness_level=step_rec.stiffness_level, fs=FS)
    r_rescaled = MomentumObserver(true_model, reported_stiffness=nominal_K).residual(rec)
    r_exact = MomentumObserver(true_model, reported_stiffness=true_model.stiffness_table).residual(step_rec)
    np.testing.assert_allclose(r_rescaled, r_exact, atol=1e-9, rtol=0)
    r_off = MomentumObserver(true_model).residual(rec)  # no table given: tau_J is used as it is
    assert np.abs(r_off - r_exact).max() > 1e-3


def test_mob_step_on_sample_manipulator():
    """Any Pinocchio model: a known external torque on the 6-joint sample manipulator is recovered."""
    model = pin.buildSampleModelManipulator()
    data = model.createData()
    nv = model.nv
    rng = np.random.default_rng(7)
    tau_ext = rng.uniform(-2.0, 2.0, nv)
    q0 = rng.uniform(-0.5, 0.5, nv)

    def tau_of(t, q, dq):
        qr = q0 + 0.3 * np.sin(2 * t + np.arange(nv))
        return pin.computeGeneralizedGravity(model, data, q) + 20.0 * (qr - q) - 3.0 * dq

    def rhs(t, x, te):
        q, dq = x[:nv], x[nv:]
        return np.concatenate([dq, pin.aba(model, data, q, dq, tau_of(t, q, dq) + te)])

    n = 601
    t = np.arange(n) / FS
    k0 = 100
    xs, x0 = [], np.concatenate([q0, np.zeros(nv)])
    for lo, hi, te in ((0, k0, np.zeros(nv)), (k0, n - 1, tau_ext)):
        sol = solve_ivp(rhs, (t[lo], t[hi]), x0, t_eval=t[lo : hi + 1], args=(te,), method="DOP853",
                        rtol=1e-11, atol=1e-12)
        xs.append(sol.y.T if not xs else sol.y.T[1:])
        x0 = sol.y[:, -1]
    X = np.concatenate(xs)
    q, dq = X[:, :nv], X[:, nv:]
    tau = np.array([tau_of(tk, a, b) for tk, a, b in zip(t, q, dq)])
    rec = Recording(t=t, q=q, dq=dq, tau_J=tau, fs=FS)
    obs = MomentumObserver(model, gains=60.0)
    r = obs.residual(rec)
    tt = np.clip(t - t[k0], 0, None)
    expect = (1 - np.exp(-60.0 * tt))[:, None] * tau_ext
    assert np.abs(r - expect).max() < STEP_RTOL * np.abs(tau_ext).max()
    np.testing.assert_allclose(r[-1], tau_ext, rtol=STEP_RTOL)
    obs.reset()
    rs = np.array([obs.step(s) for s in rec.samples()])
    np.testing.assert_allclose(rs, r, atol=1e-12, rtol=0)


# ------------------------------------------------------------------------- Kalman
def test_kalman_fast_equals_filterpy(step_rec, true_model):
    kw = dict(q_tau_ext=0.02, q_p=1e-6, r_p=2e-6, reported_stiffness=true_model.stiffness_table)
    fast = KalmanDisturbanceObserver(true_model, **kw).residual(step_rec)
    ref = KalmanDisturbanceObserver(true_model, implementation="filterpy", **kw).residual(step_rec)
    np.testing.assert_allclose(fast, ref, atol=FILTERPY_TOL, rtol=0)
    # and converges to the step (unit DC gain)
    late = step_rec.t > T_STEP + 0.4
    np.testing.assert_allclose(fast[late], np.broadcast_to(TAU_STEP, fast[late].shape), atol=STEP_RTOL)


def test_kalman_gain_matches_dlqe_and_filterpy_convergence(true_model):
    kdo = KalmanDisturbanceObserver(true_model, q_tau_ext=[0.01, 0.003], q_p=[1e-6, 0.0], r_p=[1e-6, 4e-6])
    L, P, _ = control.dlqe(kdo.F, np.eye(4), kdo.H, kdo.Q, kdo.R)
    # python-control's gain is the predictor form: L = F K
    np.testing.assert_allclose(np.asarray(L), kdo.F @ kdo.K, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(np.asarray(P), kdo.P_prior, rtol=1e-8, atol=1e-16)
    # filterpy started from an arbitrary covariance converges to the same gain
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.H, kf.Q, kf.R, kf.P = kdo.F, kdo.H, kdo.Q, kdo.R, np.eye(4)
    for _ in range(5000):
        kf.predict()
        kf.update(np.zeros((2, 1)))
    np.testing.assert_allclose(kf.K, kdo.K, rtol=1e-6, atol=1e-12)


def test_kalman_limiting_case_equals_momentum_observer(step_rec, true_model):
    """With an exact momentum measurement (r_p -> 0) the Kalman observer is the discrete MOB."""
    common = dict(reported_stiffness=true_model.stiffness_table)
    kdo = KalmanDisturbanceObserver(true_model, q_tau_ext=1.0, q_p=1e-4, r_p=1e-14, **common)
    K_O = kdo.equivalent_mob_gain()
    assert np.all(K_O > 10) and np.all(K_O < 500)
    r_kf = kdo.residual(step_rec)
    r_mob = MomentumObserver(true_model, gains=K_O, **common).residual(step_rec)
    np.testing.assert_allclose(r_kf, r_mob, atol=1e-6 * np.abs(TAU_STEP).max(), rtol=0)


@pytest.mark.parametrize("bad, exc, msg", [
    (dict(r_p=0.0), ConfigError, "r_p: expected positive"),
    (dict(q_tau_ext=-1.0), ConfigError, "q_tau_ext: expected positive"),
    (dict(q_p=[1e-6, 1e-6, 1e-6]), DimensionError, "q_p: expected a scalar or 2 values"),
    (dict(implementation="numba"), ConfigError, "implementation: expected one of"),
])
def test_kalman_bad_parameters(bad, exc, msg):
    with pytest.raises(exc, match=msg):
        KalmanDisturbanceObserver(nominal_arm(), **bad)


# ------------------------------------------------------------------ linear analysis
def test_transfer_functions_and_bandwidth():
    model = nominal_arm()
    mob = MomentumObserver(model, gains=[50.0, 20.0])
    G = transfer_function(mob, 0)
    assert G.dt == pytest.approx(1e-3)
    assert float(np.real(control.dcgain(G))) == pytest.approx(1.0, abs=1e-12)
    # the discretised K/(s+K): -3 dB at about K (within 1 % at K dt = 0.05)
    assert bandwidth(mob, 0) == pytest.approx(50.0, rel=0.01)
    assert bandwidth(mob, 1) == pytest.approx(20.0, rel=0.01)
    # independent check of the response at the bandwidth
    w = bandwidth(mob, 0)
    a = np.exp(-50.0 * 1e-3)
    z = np.exp(1j * w * 1e-3)
    assert abs((1 - a) * z / (z - a)) == pytest.approx(10 ** (-3 / 20), rel=1e-9)
    kdo = KalmanDisturbanceObserver(model)
    s = observer_summary(kdo)
    assert s["joints"][0]["dc_gain"] == pytest.approx(1.0, abs=1e-9)
    assert all(abs(p) < 1 for p in s["joints"][0]["poles"])  # stable
    # q_tau_ext / (r_p dt) = 50^4: a second-order filter of bandwidth near 50 rad/s
    assert 35.0 < s["joints"][0]["bandwidth_rad_s"] < 60.0
    # a faster random walk gives a faster observer
    assert bandwidth(KalmanDisturbanceObserver(model, q_tau_ext=1.0)) > 2 * bandwidth(kdo)
    with pytest.raises(DimensionError, match="joint: expected 0..1"):
        transfer_function(mob, 2)


# ------------------------------------------------------------ streaming and gaps
def test_gap_in_stream_equals_batch_on_nonuniform_time(step_rec, true_model):
    """A dropped sample raises fault, holds the state, and the next one spans the gap exactly."""
    for cls in (MomentumObserver, KalmanDisturbanceObserver):
        obs = cls(true_model, reported_stiffness=true_model.stiffness_table)
        drop = {200, 450, 451, 452}
        out = []
        for k, s in enumerate(step_rec.samples()):
            if k == 200:
                s.valid = False
            elif k == 450:
                s.tau_J = np.array([np.nan, 0.0])
            elif k == 451:
                s.dq = None
            elif k == 452:
                s.q = np.array([0.0, np.inf])
            r = obs.step(s)
            if k in drop:
                assert obs.fault
                np.testing.assert_array_equal(r, out[-1])  # held, never zeroed
            else:
                assert not obs.fault
                out.append(r)
        assert obs.n_dropped == len(drop)
        keep = np.array([k for k in range(step_rec.n_samples) if k not in drop])
        sub = Recording(t=step_rec.t[keep], q=step_rec.q[keep], dq=step_rec.dq[keep], tau_J=step_rec.tau_J[keep],
                        stiffness_level=step_rec.stiffness_level[keep], fs=FS)
        np.testing.assert_allclose(np.array(out), obs.residual(sub), atol=1e-9, rtol=0)
        if cls is MomentumObserver:
            # the exact discrete form holds for any step; only the trapezoid on u loses accuracy
            # over the 4-sample gap (error ~ gap^2), so the step response still holds to a few 1e-3
            expect = _step_expectation(sub.t, obs.K, TAU_STEP)
            assert (np.abs(np.array(out) - expect) / np.abs(TAU_STEP)).max() < 5 * STEP_RTOL


def test_stream_before_first_sample_is_nan_not_zero():
    obs = MomentumObserver(nominal_arm())
    r = obs.step(Sample(t=0.0, valid=False))
    assert obs.fault and np.all(np.isnan(r))


def test_time_must_increase_in_stream(step_rec, true_model):
    obs = MomentumObserver(true_model)
    obs.step(step_rec.sample(0))
    obs.step(step_rec.sample(1))
    obs.step(step_rec.sample(1))  # repeated time stamp
    assert obs.fault and obs.n_dropped == 1


@pytest.mark.parametrize("kw, exc, msg", [
    (dict(gains=-1.0), ConfigError, "gains: expected positive"),
    (dict(gains=[1.0, 2.0, 3.0]), DimensionError, "gains: expected a scalar or 2 values"),
    (dict(side="joint"), ConfigError, "side: expected one of"),
    (dict(fs=0.0), ConfigError, "fs: expected a positive sampling rate"),
    (dict(reported_stiffness=np.ones((2, 3))), DimensionError, r"reported_stiffness: expected shape \(2, 4\)"),
    (dict(payload="measured"), ConfigError, "payload: expected one of"),
])
def test_mob_bad_parameters(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        MomentumObserver(nominal_arm(), **kw)


def test_mob_bad_recordings(step_rec):
    obs = MomentumObserver(nominal_arm())
    no_tau = Recording(t=step_rec.t, q=step_rec.q, dq=step_rec.dq, fs=FS)
    with pytest.raises(SignalError, match="has no signal 'tau_J'"):
        obs.residual(no_tau)
    three = Recording(t=step_rec.t, q=np.zeros((step_rec.n_samples, 3)), dq=np.zeros((step_rec.n_samples, 3)), fs=FS)
    with pytest.raises(DimensionError, match=r"q: expected shape \(N, 2\), got \(1001, 3\)"):
        obs.residual(three)
    with pytest.raises(SignalError, match="has no signal 'dtheta'"):
        MomentumObserver(nominal_arm(), side="motor").residual(no_tau)
    with pytest.raises(TypeError, match="expected a vsadyn.ArmModel or a pinocchio.Model"):
        MomentumObserver("arm.urdf")


def test_the_true_payload_option_reads_the_true_payload_as_a_declaration_of_it(step_rec, true_model):
    """``payload="true"`` gives, batch and stream, the residual of the same observer on a recording that declares
    the true payload; the declared one (here another mass and centre of mass) is not read."""
    n = step_rec.n_samples
    mass, com = np.r_[np.zeros(300), np.full(n - 300, 1.2)], np.tile([0.22, 0.01, 0.0], (n, 1))
    mass_t, com_t = np.r_[np.zeros(300), np.full(400, 0.9), np.full(n - 700, 0.5)], np.tile([0.15, -0.02, 0.0], (n, 1))
    sig = dict(t=step_rec.t, dq=step_rec.dq, tau_J=step_rec.tau_J, stiffness_level=4)
    both = Recording.from_arrays(step_rec.q, **sig, payload_mass=mass, payload_com=com, payload_mass_true=mass_t,
                                 payload_com_true=com_t)
    as_declared = Recording.from_arrays(step_rec.q, **sig, payload_mass=mass_t, payload_com=com_t)
    ref = MomentumObserver(true_model).residual(as_declared)
    obs = MomentumObserver(true_model, payload="true")
    assert obs.needs_truth and not MomentumObserver(true_model).needs_truth
    np.testing.assert_array_equal(obs.residual(both), ref)
    assert np.abs(MomentumObserver(true_model).residual(both) - ref).max() > 0.1  # the declaration differs
    r_s = np.array([obs.step(both.sample(k, truth=True)) for k in range(n)])
    np.testing.assert_allclose(r_s, ref, atol=CLOSED_FORM_TOL)
    # the detector: the same residual, a reference that streams on the truth
    det = MomentumObserverDetector(true_model, payload="true").fit([both])
    assert det.kind == "reference" and det.needs_truth
    np.testing.assert_array_equal(det.residual(both), ref)
    np.testing.assert_array_equal(det.predict_stream(both), det.predict(both))
    # "none" ignores every payload, as declared_payload=False; a declaration without a true payload is refused
    np.testing.assert_array_equal(MomentumObserver(true_model, payload="none").residual(both),
                                  MomentumObserver(true_model).residual(Recording.from_arrays(step_rec.q, **sig)))
    assert ObserverInputs(true_model, declared_payload=False).payload == "none"
    with pytest.raises(SignalError, match="carries no true one"):
        obs.residual(as_declared)
    assert obs.inputs.step(as_declared.sample(500, truth=True)) is None  # a dropped sample in the stream


def test_import_observers_does_not_import_casadi():
    code = "import sys, observers; from observers import MomentumObserver; print('casadi' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
