"""The closed-form two-link model equals Pinocchio at seeded random states."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from vsadyn import ConfigError
from vsadyn import twolink as tl
from vsadyn.sim import nominal_arm, true_arm

TOL = 1e-10
N_STATES = 25


def _models():
    nom = nominal_arm()
    rng = np.random.default_rng(7)
    # a physically inconsistent parameter vector, as identification may return
    pi = nom.inertial_parameters() * (1 + 0.3 * rng.standard_normal(20))
    pi[[2, 12]] = [0.05, -0.03]  # first moments off the link axis
    return [nom, true_arm(), nom.with_inertial_parameters(pi, name="perturbed", check=False)]


@pytest.mark.parametrize("arm", _models(), ids=lambda a: a.name)
def test_closed_form_equals_pinocchio(arm):
    p = tl.TwoLinkParams.from_model(arm)
    rng = np.random.default_rng(2024)
    data = arm.create_data()
    for _ in range(N_STATES):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, (3, 2)) * [[1, 1], [2, 2], [10, 10]]
        M = pin.crba(arm.pin_model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(arm.pin_model, data, q, dq)
        g = pin.computeGeneralizedGravity(arm.pin_model, data, q)
        tau = pin.rnea(arm.pin_model, data, q, dq, ddq)
        np.testing.assert_allclose(tl.mass_matrix(p, q), M, rtol=0, atol=TOL)
        np.testing.assert_allclose(tl.coriolis_matrix(p, q, dq), C, rtol=0, atol=TOL)
        np.testing.assert_allclose(tl.gravity(p, q), g, rtol=0, atol=TOL)
        np.testing.assert_allclose(tl.rnea(p, q, dq, ddq), tau, rtol=0, atol=TOL)
        np.testing.assert_allclose(tl.nle(p, q, dq), pin.nonLinearEffects(arm.pin_model, data, q, dq), atol=TOL)
        np.testing.assert_allclose(tl.forward_dynamics(p, q, dq, tau), ddq, rtol=1e-9, atol=1e-9)


def test_batched_equals_single():
    p = tl.TwoLinkParams.from_model(true_arm())
    rng = np.random.default_rng(3)
    q, dq, ddq = rng.standard_normal((3, 4, 5, 2))
    tau = tl.rnea(p, q, dq, ddq)
    assert tau.shape == (4, 5, 2)
    np.testing.assert_array_equal(tau[2, 3], tl.rnea(p, q[2, 3], dq[2, 3], ddq[2, 3]))


def test_gravity_is_gradient_of_potential():
    p = tl.TwoLinkParams.from_model(true_arm())
    q = np.array([0.7, -0.4])
    eps = 1e-6
    num = [(tl.potential_energy(p, q + eps * e) - tl.potential_energy(p, q - eps * e)) / (2 * eps) for e in np.eye(2)]
    np.testing.assert_allclose(tl.gravity(p, q), num, atol=1e-8)


def test_link_lengths_from_urdf():
    assert tl.TwoLinkParams.from_model(nominal_arm()).link_lengths == pytest.approx((0.30, 0.25))


def test_non_planar_model_is_refused():
    arm = nominal_arm()
    m = arm.pin_model.copy()
    m.jointPlacements[2] = pin.SE3(pin.utils.rpyToMatrix(0.3, 0, 0), np.array([0.3, 0, 0]))
    with pytest.raises(ConfigError, match="rotate only about z"):
        tl.TwoLinkParams.from_model(m)
    with pytest.raises(ConfigError, match="rotate only about z"):
        tl.planar_parameters(m)


def test_rotated_placements_fold_into_planar_parameters():
    """Placements rotated about z and a moved base joint: the simulator refuses them, the dynamics form
    folds them in and matches Pinocchio's RNEA on the rotated model."""
    m = true_arm().pin_model.copy()
    m.jointPlacements[1] = pin.SE3(pin.utils.rpyToMatrix(0, 0, 0.7), np.array([0.1, -0.2, 0.05]))
    m.jointPlacements[2] = pin.SE3(pin.utils.rpyToMatrix(0, 0, -1.1), np.array([0.3, 0.02, 0.01]))
    with pytest.raises(ConfigError, match="must not rotate"):
        tl.TwoLinkParams.from_model(m)
    p = tl.planar_parameters(m)
    data = m.createData()
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, dq, ddq = rng.uniform(-2, 2, (3, 2))
        np.testing.assert_allclose(tl.rnea(p, q, dq, ddq), pin.rnea(m, data, q, dq, ddq), rtol=0, atol=1e-10)


def test_non_revolute_z_model_is_refused():
    m = pin.Model()
    j1 = m.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "j1")
    m.addJoint(j1, pin.JointModelRZ(), pin.SE3.Identity(), "j2")
    with pytest.raises(ConfigError, match="joint 1 must be revolute about z, got JointModelRX"):
        tl.planar_parameters(m)
