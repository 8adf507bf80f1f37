"""identification.rigid: base parameters and joint friction of a rigid arm (Pinocchio's sample manipulator).

The data are independent of the simulator: ``q(t)`` a sum of sines per joint,
``tau_J = RNEA(q, q', q'') + tau_f(q')`` of a "true" model (the library's
friction law), optionally with seeded sensor noise.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from identification import FilterSpec, identify_rigid
from identification.regressor import BaseParameters, base_parameters, stacked_regressor
from identification.rigid import identify_rigid_signals
from identification.signals import ProcessedSignals
from vsadyn import ArmModel, Recording
from vsadyn.errors import (
    ConfigError,
    DimensionError,
    NonFiniteError,
    RankDeficientError,
    SignalError,
    TrainingDataError,
)
from vsadyn.model import Friction

FS = 1000.0
#: relative tolerance of the base parameters recovered from exact signals
EXACT_RTOL = 1e-8
#: relative tolerance of the base parameters from a noise-free recording (filter and central differences)
PROCESSED_RTOL = 1e-3
V_SMOOTH = 0.02
TAU_NOISE = 0.05  # N m
Q_NOISE = 2e-5  # rad


def _truth() -> ArmModel:
    pm = pin.buildSampleModelManipulator()
    nj = pm.nv
    fr = Friction(coulomb=np.linspace(0.8, 0.3, nj), viscous=np.linspace(0.5, 0.1, nj), stribeck=np.zeros(nj),
                  v_stribeck=np.full(nj, 0.1), v_smooth=np.full(nj, V_SMOOTH))
    return ArmModel.from_pinocchio(pm, name="true", link_friction=fr)


@pytest.fixture(scope="module")
def truth() -> ArmModel:
    return _truth()


@pytest.fixture(scope="module")
def nominal(truth) -> pin.Model:
    """The plain Pinocchio model with every inertial parameter off by up to 30 % (seeded)."""
    rng = np.random.default_rng(7)
    pi = truth.inertial_parameters() * (1.0 + rng.uniform(-0.3, 0.3, 10 * truth.n_joints))
    return truth.with_inertial_parameters(pi, name="nominal", check=False).pin_model


@pytest.fixture(scope="module")
def base(truth):
    return base_parameters(truth)


def _trajectory(nj: int, t: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum of three sines per joint (0.2 to 0.9 Hz), amplitude about 0.8 rad: ``(q, dq, ddq)``, shape (N, nj)."""
    rng = np.random.default_rng(seed)
    w = 2 * np.pi * rng.uniform(0.2, 0.9, (3, nj))
    a = rng.uniform(0.15, 0.35, (3, nj))
    ph = rng.uniform(0, 2 * np.pi, (3, nj))
    q0 = rng.uniform(-0.5, 0.5, nj)
    arg = w[:, None, :] * t[None, :, None] + ph[:, None, :]
    q = q0 + np.sum(a[:, None, :] * np.sin(arg), axis=0)
    dq = np.sum((a * w)[:, None, :] * np.cos(arg), axis=0)
    ddq = -np.sum((a * w**2)[:, None, :] * np.sin(arg), axis=0)
    return q, dq, ddq


def _torque(model: ArmModel, q, dq, ddq) -> np.ndarray:
    tau = np.array([model.rnea(a, b, c) for a, b, c in zip(q, dq, ddq)])
    return tau + model.link_friction.torque(dq)


def _recording(model: ArmModel, duration: float, seed: int, noise: bool) -> Recording:
    t = np.arange(int(round(duration * FS))) / FS
    q, dq, ddq = _trajectory(model.n_joints, t, seed)
    tau = _torque(model, q, dq, ddq)
    if noise:
        rng = np.random.default_rng(seed + 1000)
        tau = tau + TAU_NOISE * rng.standard_normal(tau.shape)
        q = q + Q_NOISE * rng.standard_normal(q.shape)
    return Recording(t=t, q=q, dq=dq, tau_J=tau, label=np.zeros(t.size, np.int8),
                     meta={"name": f"excitation-{seed}"}, fs=FS)


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def clean(truth):
    return _recording(truth, 12.0, seed=1, noise=False)


def test_exact_signals_recover_base_parameters_and_friction(truth, nominal, base):
    t = np.arange(0, 8.0, 0.01)
    q, dq, ddq = _trajectory(truth.n_joints, t, seed=3)
    sig = ProcessedSignals(t=t, q=q, dq=dq, ddq=ddq, theta=None, dtheta=None, ddtheta=None, deflection=None,
                           tau_J=_torque(truth, q, dq, ddq), tau_m=None, level=None,
                           segment=np.zeros(t.size, int), index=np.arange(t.size))
    res = identify_rigid_signals(sig, nominal, base=base, v_smooth=V_SMOOTH)
    beta_true = base.beta(truth.inertial_parameters())
    assert _rel(res.beta, beta_true) < EXACT_RTOL
    assert _rel(res.friction.coulomb, truth.link_friction.coulomb) < EXACT_RTOL
    assert _rel(res.friction.viscous, truth.link_friction.viscous) < EXACT_RTOL
    # the identified model differs from the truth where the data are blind, and agrees where they see
    assert _rel(res.model.inertial_parameters(), truth.inertial_parameters()) > 1e-3
    assert _rel(base.beta(res.model.inertial_parameters()), beta_true) < EXACT_RTOL


def test_regressor_times_parameters_is_rnea_of_identified_model(truth, nominal, base, clean):
    res = identify_rigid(clean, nominal, base=base, v_smooth=V_SMOOTH)
    assert res.model.name == "identified"
    rng = np.random.default_rng(11)
    nj = truth.n_joints
    q, dq, ddq = (rng.uniform(-2, 2, (20, nj)) for _ in range(3))
    Yb = base.reduce(stacked_regressor(res.model, q, dq, ddq))
    tau_reg = Yb @ res.beta
    tau_rnea = np.array([res.model.rnea(a, b, c) for a, b, c in zip(q, dq, ddq)])
    np.testing.assert_allclose(tau_reg, tau_rnea, rtol=0, atol=1e-10 * np.abs(tau_rnea).max())


def test_noise_free_recording_is_identified_through_the_offline_processing(truth, nominal, base, clean):
    res = identify_rigid(clean, nominal, base=base, v_smooth=V_SMOOTH)
    assert _rel(res.beta, base.beta(truth.inertial_parameters())) < PROCESSED_RTOL
    assert _rel(res.friction.coulomb, truth.link_friction.coulomb) < PROCESSED_RTOL
    assert res.info["condition_number"] == pytest.approx(res.lsq.condition_number)
    assert min(res.info["r2"]) > 1 - 1e-6
    assert res.info["recordings"] == ["excitation-1"]
    assert res.model.info["identification"]["n_base"] == base.n_base


@pytest.mark.parametrize("method", ["ols", "wls", "irls"])
def test_noisy_recording_predicts_held_out_torque(truth, nominal, base, method):
    train = _recording(truth, 15.0, seed=4, noise=True)
    held_out = _recording(truth, 6.0, seed=5, noise=True)
    # 5 Hz: the excitation's content ends below 1 Hz, and the position noise differentiated twice must be cut
    res = identify_rigid(train, nominal, base=base, v_smooth=V_SMOOTH, method=method,
                         filter_spec=FilterSpec(cutoff=5.0))
    val = res.validate(held_out)
    # the measured torque carries TAU_NOISE of white noise: a good model leaves little more than that
    assert max(val["rmse"]) < 1.6 * TAU_NOISE
    assert min(val["r2"]) > 0.995
    # and much better than the nominal inertias, even given the true friction
    t = held_out.t
    q, dq, ddq = _trajectory(truth.n_joints, t, seed=5)
    nom = ArmModel.from_pinocchio(nominal, link_friction=truth.link_friction)
    e_nom = np.sqrt(np.mean((_torque(nom, q, dq, ddq) - held_out.tau_J) ** 2, axis=0))
    assert np.all(np.asarray(val["rmse"]) < 0.5 * e_nom)


def test_nominal_friction_gives_the_smoothing_velocity(truth, clean, base):
    res = identify_rigid(clean, truth, base=base)
    np.testing.assert_array_equal(res.model.link_friction.v_smooth, truth.link_friction.v_smooth)


def test_without_friction_the_fit_is_worse_and_the_model_frictionless(truth, nominal, base, clean):
    with_f = identify_rigid(clean, nominal, base=base, v_smooth=V_SMOOTH)
    without = identify_rigid(clean, nominal, base=base, friction=False)
    assert without.friction is None
    assert not np.any(without.model.link_friction.coulomb)
    assert min(without.info["rmse"]) > 10 * max(with_f.info["rmse"])


def test_stribeck_term_is_recovered(nominal, base):
    nj = 6
    true = _truth().replace(link_friction=Friction(
        coulomb=np.full(nj, 0.5), viscous=np.full(nj, 0.2), stribeck=np.full(nj, 0.3), v_stribeck=np.full(nj, 0.15),
        v_smooth=np.full(nj, V_SMOOTH)))
    t = np.arange(0, 10.0, 0.005)
    q, dq, ddq = _trajectory(nj, t, seed=8)
    sig = ProcessedSignals(t=t, q=q, dq=dq, ddq=ddq, theta=None, dtheta=None, ddtheta=None, deflection=None,
                           tau_J=_torque(true, q, dq, ddq), tau_m=None, level=None,
                           segment=np.zeros(t.size, int), index=np.arange(t.size))
    res = identify_rigid_signals(sig, nominal, base=base, v_smooth=V_SMOOTH, stribeck=True, method="ols")
    np.testing.assert_allclose(res.friction.stribeck, 0.3, rtol=1e-4)
    np.testing.assert_allclose(res.friction.v_stribeck, 0.15, rtol=1e-4)


def _bad(kind: str, truth: ArmModel):
    """``(recordings, nominal, kwargs)`` of one bad case."""
    rec = _recording(truth, 3.0, seed=2, noise=False)
    pm = truth.pin_model
    kw = {"v_smooth": V_SMOOTH}
    if kind == "joints":
        r = Recording(t=rec.t, q=rec.q[:, :5], dq=rec.dq[:, :5], tau_J=rec.tau_J[:, :5], fs=FS)
        return r, pm, kw
    if kind == "no_tau_J":
        return Recording(t=rec.t, q=rec.q, dq=rec.dq, tau_m=rec.tau_J, fs=FS), pm, kw
    if kind == "nan_tau":
        rec.tau_J[100, 2] = np.nan
        return rec, pm, kw
    if kind == "nan_q":
        rec.q[200, 0] = np.inf
        return rec, pm, kw
    if kind == "collision":
        lab = np.zeros(rec.n_samples, np.int8)
        lab[1000:1100] = 1
        return Recording(t=rec.t, q=rec.q, dq=rec.dq, tau_J=rec.tau_J, label=lab, fs=FS), pm, kw
    if kind == "still_joint":
        q = rec.q.copy()
        q[:, 3] = 0.4
        tau = _torque(truth, q, np.gradient(q, 1 / FS, axis=0), np.zeros_like(q))
        return Recording(t=rec.t, q=q, dq=rec.dq, tau_J=tau, fs=FS), pm, kw
    if kind == "short":
        return rec.slice(0, 500), pm, kw
    if kind == "empty":
        return [], pm, kw
    if kind == "method":
        return rec, pm, {**kw, "method": "lasso"}
    if kind == "no_v_smooth":
        return rec, pm, {}
    if kind == "bad_v_smooth":
        return rec, pm, {"v_smooth": [0.01, 0.02]}
    if kind == "v_exclude":
        return rec, pm, {**kw, "v_exclude": -1.0}
    if kind == "stribeck_without_friction":
        return rec, pm, {"friction": False, "stribeck": True}
    if kind == "nominal_type":
        return rec, "panda.urdf", kw
    if kind == "filter_spec":
        return rec, pm, {**kw, "filter_spec": {"cutoff": 10}}
    raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind, exc, match",
    [
        ("joints", DimensionError, r"expected 6 joints like the model, got 5"),
        ("no_tau_J", SignalError, r"no signal 'tau_J'"),
        ("nan_tau", NonFiniteError, r"tau_J: expected finite values"),
        ("nan_q", NonFiniteError, r"q: expected finite values"),
        ("collision", TrainingDataError, r"expected collision-free motion, got 1 collision events"),
        ("still_joint", RankDeficientError, r"rank deficient"),
        ("short", DimensionError, r"too short"),
        ("empty", TrainingDataError, r"at least one"),
        ("method", ConfigError, r"method: expected one of \['ols', 'wls', 'irls'\], got 'lasso'"),
        ("no_v_smooth", ConfigError, r"has no joint friction .* pass v_smooth"),
        ("bad_v_smooth", DimensionError, r"v_smooth: expected a scalar or 6 values"),
        ("v_exclude", ConfigError, r"v_exclude: expected a velocity >= 0"),
        ("stribeck_without_friction", ConfigError, r"stribeck=True needs friction=True"),
        ("nominal_type", TypeError, r"expected a vsadyn.ArmModel or a pinocchio.Model, got str"),
        ("filter_spec", TypeError, r"filter_spec: expected an identification.FilterSpec"),
    ],
)
def test_bad_inputs(truth, base, kind, exc, match):
    recs, nom, kw = _bad(kind, truth)
    with pytest.raises(exc, match=match):
        identify_rigid(recs, nom, base=base, **kw)


def test_base_of_another_arm_is_refused(truth, clean):
    small = BaseParameters(independent=np.arange(3), dependent=np.arange(3, 20), Kd=np.zeros((3, 17)),
                           names=["a", "b", "c"], tol=1e-8)
    with pytest.raises(DimensionError, match=r"base: expected BaseParameters of 60 standard parameters"):
        identify_rigid(clean, truth, base=small)


def test_filter_spec_is_used_and_kept(truth, nominal, base, clean):
    spec = FilterSpec(cutoff=10.0, decimate=10)
    res = identify_rigid(clean, nominal, base=base, v_smooth=V_SMOOTH, filter_spec=spec)
    assert res.filter_spec is spec
    assert res.info["filter"]["cutoff"] == 10.0
    n_default = identify_rigid(clean, nominal, base=base, v_smooth=V_SMOOTH).info["n_samples"]
    assert res.info["n_samples"] < n_default
