"""Identification: regressor against RNEA, base parameters, least squares, friction, noise-free recovery, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from identification.excitation import FourierTrajectory
from identification.friction import fit_friction, fit_motor_side, fit_stiffness
from vsadyn import friction_law
from identification.identify import estimate_noise_floor, identify
from identification.lsq import irls, ols, wls
from identification.metrics import r2, rmse, symmetric_relative_error
from identification.regressor import base_parameters, friction_regressor, joint_torque_regressor, stacked_regressor
from identification.signals import FilterSpec, differentiate, lowpass, process_recording
from identification.synthetic import link_torque, noise_free_recording
from vsadyn import ArmModel
from vsadyn.errors import PhysicalConsistencyError
from vsadyn.model import inertial_consistency
from vsadyn.sim import nominal_arm, true_arm
from vsadyn.errors import (
    ConfigError,
    DimensionError,
    NonFiniteError,
    RankDeficientError,
    SignalError,
    StiffnessLevelError,
    TrainingDataError,
)
from vsadyn.recording import Recording

RNEA_TOL = 1e-10  # regressor x parameters vs Pinocchio's RNEA [N m]
BASE_TOL = 0.005  # base parameters, noise-free data (relative)
FRICTION_TOL = 0.02  # friction parameters, noise-free data (relative)

# a smooth, well-exciting Fourier trajectory inside the constrained joint space
TRAJ = FourierTrajectory(
    0.1,
    [1.57, 0.0],
    [[0.3, -0.2, 0.1, 0.05, -0.25], [0.4, -0.3, 0.2, -0.1, -0.2]],
    [[0.2, 0.1, -0.1, 0.05, -0.02], [-0.3, 0.2, 0.1, -0.05, 0.0]],
    40.0,
)


@pytest.fixture(scope="module")
def nominal():
    return nominal_arm()


@pytest.fixture(scope="module")
def true():
    return true_arm()


@pytest.fixture(scope="module")
def bp(nominal):
    return base_parameters(nominal)


@pytest.fixture(scope="module")
def exact_rec(true, nominal):
    return noise_free_recording(true, TRAJ, nominal=nominal)


@pytest.fixture(scope="module")
def exact_result(exact_rec, nominal, bp):
    return identify([exact_rec], nominal, method="ols", base=bp)


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 2)), rng.standard_normal((n, 2)), rng.standard_normal((n, 2))


# ---------------------------------------------------------------- regressor
def test_regressor_times_parameters_equals_rnea(true):
    q, dq, ddq = _random_states(50, seed=1)
    pi = true.inertial_parameters()
    Y = stacked_regressor(true, q, dq, ddq)
    for k in range(q.shape[0]):
        ref = pin.rnea(true.pin_model, true.create_data(), q[k], dq[k], ddq[k])
        np.testing.assert_allclose(Y[k] @ pi, ref, atol=RNEA_TOL, rtol=0)
    np.testing.assert_allclose(joint_torque_regressor(true, q[0], dq[0], ddq[0]), Y[0], atol=0)


def test_regressor_matches_closed_form_gravity(true):
    # independent: static torque of a planar two-link arm from masses and centres of mass
    q = np.array([0.7, -0.4])
    pi = true.inertial_parameters()
    m1, c1, m2, c2 = pi[0], pi[1:3] / pi[0], pi[10], pi[11:13] / pi[10]
    l1 = 0.30
    g = 9.81

    def xy(angle, v):
        c, s = np.cos(angle), np.sin(angle)
        return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])

    p2 = xy(q[0], [l1, 0]) + xy(q[0] + q[1], c2)
    tau2 = m2 * g * (p2 - xy(q[0], [l1, 0]))[0]
    tau1 = m1 * g * xy(q[0], c1)[0] + m2 * g * p2[0]
    Y = joint_torque_regressor(true, q, np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(Y @ pi, [tau1, tau2], atol=RNEA_TOL)


def test_base_parameters_reproduce_the_dynamics(true, nominal, bp):
    assert bp.n_base == 6  # planar 2R: mcx1 + l1 m2, mcy1, Izz1 + l1^2 m2, mcx2, mcy2, Izz2
    q, dq, ddq = _random_states(40, seed=2)
    Y = stacked_regressor(true, q, dq, ddq)
    pi = true.inertial_parameters()
    beta = bp.beta(pi)
    np.testing.assert_allclose(bp.reduce(Y) @ beta, Y @ pi, atol=RNEA_TOL)
    # a full vector consistent with beta (starting from the nominal CAD values) gives the same RNEA
    full = bp.full_parameters(beta, nominal.inertial_parameters())
    np.testing.assert_allclose(bp.beta(full), beta, atol=1e-12)
    # the minimum-norm completion keeps the nominal's unseen I_xx, I_yy, which breaks a triangle inequality here;
    # the consistent completion moves only those unseen directions
    assert inertial_consistency(full)
    consistent = bp.consistent_parameters(beta, nominal.inertial_parameters())
    assert consistent is not None and not inertial_consistency(consistent)
    np.testing.assert_allclose(bp.beta(consistent), beta, atol=1e-10)
    for pi in (full, consistent):
        m = nominal.with_inertial_parameters(pi, check=False)
        for k in range(5):
            np.testing.assert_allclose(m.rnea(q[k], dq[k], ddq[k]), true.rnea(q[k], dq[k], ddq[k]), atol=RNEA_TOL)
    with pytest.raises(PhysicalConsistencyError, match="triangle inequality"):
        nominal.with_inertial_parameters(full)


def test_friction_regressor_columns():
    v = np.array([[0.5, -0.2], [-1.0, 0.0]])
    F = friction_regressor(v, np.array([0.01, 0.02]))
    assert F.shape == (2, 2, 4)
    np.testing.assert_allclose(F[0, 0], [np.tanh(50.0), 0.5, 0, 0])
    np.testing.assert_allclose(F[0, 1], [0, 0, np.tanh(-10.0), -0.2])


# ----------------------------------------------------------- least squares
def _linear_problem(seed=0, n=2000, sigma=0.1):
    rng = np.random.default_rng(seed)
    W = rng.standard_normal((n, 3)) * [1.0, 3.0, 0.5]
    x = np.array([1.5, -0.7, 2.0])
    return W, x, W @ x + sigma * rng.standard_normal(n)


def test_ols_and_relative_std_against_textbook_formula():
    W, x, y = _linear_problem()
    res = ols(W, y, ["a", "b", "c"])
    xs = np.linalg.solve(W.T @ W, W.T @ y)  # normal equations
    np.testing.assert_allclose(res.x, xs, rtol=1e-10)
    r = y - W @ xs
    s2 = r @ r / (W.shape[0] - 3)
    std = np.sqrt(np.diag(s2 * np.linalg.inv(W.T @ W)))
    np.testing.assert_allclose(res.rel_std, 100 * std / np.abs(xs), rtol=1e-8)
    assert np.all(np.abs(res.x - x) < 4 * res.std)


def test_wls_weights_the_noisier_group_down():
    rng = np.random.default_rng(3)
    W, x, _ = _linear_problem(n=2000)
    groups = np.repeat([0, 1], 1000)
    sig = np.where(groups == 0, 0.01, 1.0)
    y = W @ x + sig * rng.standard_normal(2000)
    e_ols = np.linalg.norm(ols(W, y).x - x)
    res = wls(W, y, groups)
    assert np.linalg.norm(res.x - x) < 0.5 * e_ols
    np.testing.assert_allclose(res.weights[groups == 0][0] / res.weights[groups == 1][0], 1e4, rtol=0.2)


def test_irls_resists_outliers():
    W, x, y = _linear_problem(seed=4, sigma=0.05)
    y = y.copy()
    y[::50] += 20.0  # 2 % gross outliers
    e_ols = np.linalg.norm(ols(W, y).x - x)
    res = irls(W, y)
    assert np.linalg.norm(res.x - x) < 0.1 * e_ols
    assert np.linalg.norm(res.x - x) < 0.01


# ---------------------------------------------------------------- friction
def test_stribeck_fit_recovers_a_noisy_curve():
    rng = np.random.default_rng(5)
    v = rng.uniform(-1.5, 1.5, 4000)
    p = dict(fc=0.4, fv=0.3, fs=0.18, vs=0.1)
    y = friction_law(v, p["fc"], p["fv"], p["fs"], p["vs"], 0.01) + 0.005 * rng.standard_normal(v.size)
    fit = fit_friction(v, y, 0.01)
    for k, val in p.items():
        assert fit.params[k] == pytest.approx(val, rel=0.03), k
        assert abs(fit.params[k] - val) < 5 * fit.std[k] + 1e-12, k


def test_motor_side_separates_inertia_stiffness_friction():
    rng = np.random.default_rng(6)
    n = 3000
    dd, de, v = rng.standard_normal(n) * 5, rng.standard_normal(n) * 0.01, rng.uniform(-2, 2, n)
    tau = 0.06 * dd + 600.0 * de + friction_law(v, 0.4, 0.3, 0.2, 0.12, 0.01)
    fit = fit_motor_side(dd, de, v, tau, 0.01)
    assert fit.params["B"] == pytest.approx(0.06, rel=1e-6)
    assert fit.params["K"] == pytest.approx(600.0, rel=1e-6)
    assert fit.params["vs"] == pytest.approx(0.12, rel=1e-5)


def test_stiffness_from_torque_against_deflection():
    d = np.linspace(-0.01, 0.02, 50)
    fit = fit_stiffness(412.0 * d, d)
    assert fit.K == pytest.approx(412.0, rel=1e-12)
    assert fit.rmse < 1e-10


# ------------------------------------------------------------------- metrics
def test_metrics_on_known_values():
    a = np.array([[1.0, 2.0], [3.0, 4.0]])
    b = np.array([[1.0, 1.0], [3.0, 6.0]])
    np.testing.assert_allclose(rmse(a, b), [0.0, np.sqrt(2.5)])
    np.testing.assert_allclose(r2(a, b), [1.0, 1 - 5.0 / 2.0])
    np.testing.assert_allclose(symmetric_relative_error([1.1, 0.0, -1.0], [1.0, 0.0, 1.0]), [0.2 / 2.1, 0.0, 2.0])
    assert symmetric_relative_error(3.0, 2.0) == symmetric_relative_error(2.0, 3.0)


# ----------------------------------------------------------- signals
def test_zero_phase_lowpass_and_differentiation():
    fs = 1000.0
    t = np.arange(5000) / fs
    x = np.sin(2 * np.pi * 1.0 * t)
    y = lowpass(x, fs, 20.0)
    inner = slice(500, -500)
    np.testing.assert_allclose(y[inner], x[inner], atol=1e-6)  # no delay, no attenuation at 1 Hz
    dx = differentiate(x, fs)
    np.testing.assert_allclose(dx[inner], 2 * np.pi * np.cos(2 * np.pi * t[inner]), rtol=0, atol=1e-4)


def test_noise_floor_estimate_of_white_noise():
    rng = np.random.default_rng(7)
    n = 20000
    t = np.arange(n) / 1000.0
    q = np.column_stack([np.sin(t), np.cos(t)])
    tau = np.column_stack([3 * np.sin(0.5 * t), np.cos(t)]) + rng.standard_normal((n, 2)) * [0.05, 0.02]
    rec = Recording(t=t, q=q, dq=q, tau_J=tau)
    np.testing.assert_allclose(estimate_noise_floor(rec), [0.05, 0.02], rtol=0.03)


# -------------------------------------------------- noise-free identification
def test_noise_free_recovery_of_base_and_friction(exact_result, true, bp):
    res = exact_result
    beta_true = bp.beta(true.inertial_parameters())
    beta = res.link_fit.x[: bp.n_base]
    scale = np.maximum(np.abs(beta_true), 0.01)  # zero-valued base parameters: 0.5 % of 0.01 SI units
    assert np.all(np.abs(beta - beta_true) <= BASE_TOL * scale), (beta, beta_true)
    m = res.model
    for fr, tr in ((m.link_friction, true.link_friction), (m.motor_friction, true.motor_friction)):
        for k in ("coulomb", "viscous", "stribeck", "v_stribeck"):
            t_ = getattr(tr, k)
            if np.all(t_ == 0):
                np.testing.assert_allclose(getattr(fr, k), 0.0, atol=1e-12)
                continue
            np.testing.assert_allclose(getattr(fr, k), t_, rtol=FRICTION_TOL, err_msg=k)
    np.testing.assert_allclose(m.rotor_inertia, true.rotor_inertia, rtol=FRICTION_TOL)
    # the calibration holds level 4 alone: the other levels keep the design table (the prior), or with
    # uncalibrated="scaled" the table times level 4's identified ratio (the simulated springs share one tolerance)
    np.testing.assert_allclose(m.stiffness_table[:, 3], true.stiffness_table[:, 3], rtol=1e-4)
    np.testing.assert_array_equal(m.stiffness_table[:, :3], res.nominal.stiffness_table[:, :3])


def test_identified_model_reproduces_the_link_torque(exact_result, true, exact_rec):
    sig = process_recording(exact_rec)
    ref = link_torque(true, sig.q, sig.dq, sig.ddq)
    pred = exact_result.predict_joint_torque(sig, reported=False)
    assert np.max(rmse(ref, pred)) < 1e-3  # [N m], against torques of several N m
    v = exact_result.validate(exact_rec, true_model=true, noise_floor=[0.05, 0.04])
    assert max(v["tau_J"]["rmse_over_noise"]) < 0.05
    assert min(v["tau_J"]["r2"]) > 0.99999
    assert v["parameter_errors"]["median_identified"] < 0.005
    assert v["parameter_errors"]["median_nominal"] > 0.05


def test_identified_model_round_trips_through_json(exact_result, tmp_path):
    m = exact_result.model
    assert m.name == "identified"
    assert "stiffness_note" in m.info["identification"]
    p = m.save_json(tmp_path / "model.json")
    back = ArmModel.load_json(p)
    q, dq, ddq = _random_states(3, seed=8)
    for k in range(3):
        np.testing.assert_allclose(back.rnea(q[k], dq[k], ddq[k]), m.rnea(q[k], dq[k], ddq[k]), atol=1e-12)
    np.testing.assert_allclose(back.stiffness_table, m.stiffness_table)
    assert back.info["identification"]["method"] == "ols"


def test_reported_torque_carries_the_stiffness_error(exact_rec, exact_result, nominal, true, bp):
    # regressing on tau_J = K_nominal (theta - q) scales the torques by K_nominal / K_true (per joint)
    res = identify([exact_rec], nominal, method="ols", torque="reported", base=bp)
    beta = res.link_fit.x[: bp.n_base]
    beta_true = bp.beta(true.inertial_parameters())
    i = 0  # mcx1 + l1 m2, the gravity of joint 1; K_nominal / K_true is 0.971 (joint 0) and 1.026 (joint 1)
    assert abs(beta[i] / beta_true[i] - 1) > 0.02
    good = exact_result.link_fit.x[i] / beta_true[i]
    assert abs(good - 1) < 1e-3


@pytest.mark.parametrize("method", ["wls", "irls"])
def test_weighted_methods_agree_on_exact_data(exact_rec, nominal, true, bp, method):
    res = identify([exact_rec], nominal, method=method, base=bp)
    beta_true = bp.beta(true.inertial_parameters())
    scale = np.maximum(np.abs(beta_true), 0.01)
    assert np.all(np.abs(res.link_fit.x[: bp.n_base] - beta_true) <= BASE_TOL * scale)


# --------------------------------------------------------------- bad input
def _short(rec, n):
    return rec.slice(0, n)


def _static(true, nominal):
    still = FourierTrajectory(0.1, [1.57, 0.0], np.zeros((2, 5)), np.zeros((2, 5)), 5.0)
    return noise_free_recording(true, still, nominal=nominal)


def _joint1_only(true, nominal):
    a = np.array([[0.3, -0.2, 0.1, 0.05, -0.25], [0, 0, 0, 0, 0]])
    b = np.array([[0.2, 0.1, -0.1, 0.05, -0.02], [0, 0, 0, 0, 0]])
    return noise_free_recording(true, FourierTrajectory(0.1, [1.57, 0.3], a, b, 20.0), nominal=nominal)


def _with_nan(rec):
    r = rec.slice(0, 5000)
    r.q = r.q.copy()  # a slice shares the fixture's arrays
    r.q[1234, 1] = np.nan
    return r


def _level3(rec):
    r = rec.slice(0, 5000)
    r.stiffness_level = r.stiffness_level.copy()
    r.stiffness_level[100:200] = 3
    return r


def _collision(rec):
    r = rec.slice(0, 5000)
    lab = np.zeros(r.n_samples, dtype=np.int8)
    lab[1000:1100] = 1
    r.label = lab
    return r


def _no_motor(rec):
    r = rec.slice(0, 5000)
    r.tau_m = None
    return r


BAD = [
    ("too short", lambda rec, t, n: [_short(rec, 900)], {}, DimensionError, r"too short, expected more than"),
    ("static", lambda rec, t, n: [_static(t, n)], {}, RankDeficientError, r"rank deficient"),
    ("one joint", lambda rec, t, n: [_joint1_only(t, n)], {}, RankDeficientError,
     r"rank deficient.*joint 1 moves faster than"),
    ("nan", lambda rec, t, n: [_with_nan(rec)], {}, NonFiniteError, r"q: expected finite values.*sample 1234"),
    ("level", lambda rec, t, n: [_level3(rec)], {}, StiffnessLevelError, r"expected stiffness level 4.*\[3\]"),
    ("collision", lambda rec, t, n: [_collision(rec)], {}, TrainingDataError, r"expected collision-free.*1 collision"),
    ("no tau_m", lambda rec, t, n: [_no_motor(rec)], {}, SignalError, r"no signal 'tau_m', which identification needs"),
    ("empty", lambda rec, t, n: [], {}, TrainingDataError, r"at least one training recording"),
    ("method", lambda rec, t, n: [rec], {"method": "lasso"}, ConfigError, r"method: expected one of"),
    ("level arg", lambda rec, t, n: [rec], {"level": 5}, StiffnessLevelError, r"level: expected integer levels 1..4, got \[5\]"),
]


@pytest.mark.parametrize("case,make,kw,exc,match", BAD, ids=[b[0] for b in BAD])
def test_bad_input_gives_a_clear_error(exact_rec, true, nominal, bp, case, make, kw, exc, match):
    with pytest.raises(exc, match=match):
        identify(make(exact_rec, true, nominal), nominal, base=bp, **kw)


def test_rank_deficient_message_gives_the_numbers():
    W = np.column_stack([np.ones(100), 2 * np.ones(100), np.arange(100.0)])
    with pytest.raises(RankDeficientError, match=r"numerical rank 2 of 3 parameters, condition number"):
        ols(W, np.ones(100), ["a", "b", "c"])
    with pytest.raises(RankDeficientError, match=r"2 rows for 3 parameters"):
        ols(W[:2], np.ones(2))
    with pytest.raises(NonFiniteError, match="row 3"):
        ols(W[:, [0, 2]], np.where(np.arange(100) == 3, np.nan, 1.0))


def test_regressor_input_errors(true):
    with pytest.raises(DimensionError, match=r"q: expected shape \(N, 2\), got \(4, 3\)"):
        stacked_regressor(true, np.zeros((4, 3)), np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(NonFiniteError, match="dq: expected finite values"):
        stacked_regressor(true, np.zeros((4, 2)), np.full((4, 2), np.nan), np.zeros((4, 2)))
    with pytest.raises(DimensionError, match="cutoff"):
        lowpass(np.zeros(1000), 1000.0, 600.0)
    with pytest.raises(DimensionError, match="too short"):
        process_recording(Recording(t=np.arange(50) / 1000.0, q=np.zeros((50, 2)), dq=np.zeros((50, 2))),
                          FilterSpec())


def test_other_levels_are_fitted_when_data_is_given(exact_rec, true, nominal, bp):
    rec2 = noise_free_recording(true, TRAJ, level=2, nominal=nominal, duration=20.0, name="level2")
    res = identify([exact_rec], nominal, method="ols", base=bp, other_levels={2: [rec2]})
    np.testing.assert_allclose(res.model.stiffness_table[:, 1], true.stiffness_table[:, 1], rtol=1e-3)
    note = res.model.info["identification"]["stiffness_note"]
    assert "levels [2] fitted" in note and "levels [1, 3] are the design (nominal) table" in note
    np.testing.assert_array_equal(res.model.stiffness_table[:, [0, 2]], nominal.stiffness_table[:, [0, 2]])
    with pytest.raises(StiffnessLevelError, match="other than 4"):
        identify([exact_rec], nominal, base=bp, other_levels={4: [exact_rec]})
    with pytest.raises(StiffnessLevelError, match="expected stiffness level 3"):
        identify([exact_rec], nominal, base=bp, other_levels={3: [rec2]})
