"""`vsadyn.model.inverse_dynamics` and `ArmModel.inverse_dynamics`: batched, payload-aware inverse dynamics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from vsadyn import ArmModel, DimensionError, Payload
from vsadyn.model import inverse_dynamics
from vsadyn.sim import true_arm

LAGRANGE_TOL = 1e-5  # [N m], nested central differences of the energies
ALGEBRA_TOL = 1e-10  # [N m], M ddq + C dq + g from other Pinocchio algorithms


def _trajectory(nv: int, n: int = 40, seed: int = 3):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, (n, nv)), rng.uniform(-2.0, 2.0, (n, nv)), rng.uniform(-5.0, 5.0, (n, nv))


def _lagrange_torque(model: pin.Model, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """``d/dt dL/dq' - dL/dq`` from the kinetic and potential energies alone, by central differences.

    With ``p(q, v) = dT/dv``: ``tau = dp/dq q' + dp/dv q'' - dT/dq + dV/dq``. No RNEA, no mass matrix.
    """
    data = model.createData()
    nv = model.nv

    def T(x, v):
        return pin.computeKineticEnergy(model, data, x, v)

    def V(x):
        return pin.computePotentialEnergy(model, data, x)

    def p(x, v, h=1e-4):  # T is quadratic in v: the central difference is exact up to rounding
        return np.array([(T(x, v + h * e) - T(x, v - h * e)) / (2 * h) for e in np.eye(nv)])

    h = 1e-5
    tau = np.zeros(nv)
    for j, e in enumerate(np.eye(nv)):
        tau += (p(q + h * e, dq) - p(q - h * e, dq)) / (2 * h) * dq[j]
        tau += (p(q, dq + h * e) - p(q, dq - h * e)) / (2 * h) * ddq[j]
    tau -= np.array([(T(q + h * e, dq) - T(q - h * e, dq)) / (2 * h) for e in np.eye(nv)])
    tau += np.array([(V(q + h * e) - V(q - h * e)) / (2 * h) for e in np.eye(nv)])
    return tau


@pytest.mark.parametrize("payload", [None, Payload(1.2, (0.15, 0.03, 0.0))])
def test_two_link_arm_matches_the_lagrangian(payload):
    arm = true_arm()
    q, dq, ddq = _trajectory(arm.n_joints, n=6)
    tau = arm.inverse_dynamics(q, dq, ddq, payload=payload)
    loaded = arm if payload is None else arm.with_payload(payload)
    ref = np.array([_lagrange_torque(loaded.pin_model, q[k], dq[k], ddq[k]) for k in range(q.shape[0])])
    np.testing.assert_allclose(tau, ref, rtol=0, atol=LAGRANGE_TOL)


def test_payload_changes_the_torque_and_massless_is_none():
    arm = true_arm()
    q, dq, ddq = _trajectory(arm.n_joints)
    bare = arm.inverse_dynamics(q, dq, ddq)
    assert np.abs(arm.inverse_dynamics(q, dq, ddq, payload=Payload(1.0, (0.2, 0.0, 0.0))) - bare).max() > 0.1
    np.testing.assert_array_equal(arm.inverse_dynamics(q, dq, ddq, payload=Payload(0.0)), bare)


def test_plain_pinocchio_model_matches_mass_matrix_and_nonlinear_effects():
    model = pin.buildSampleModelManipulator()
    q, dq, ddq = _trajectory(model.nv)
    tau = inverse_dynamics(model, q, dq, ddq)
    data = model.createData()
    for k in range(q.shape[0]):
        M = pin.crba(model, data, q[k])
        M = np.triu(M) + np.triu(M, 1).T
        ref = M @ ddq[k] + pin.nonLinearEffects(model, data, q[k], dq[k])
        np.testing.assert_allclose(tau[k], ref, rtol=0, atol=ALGEBRA_TOL)


def test_each_sample_is_the_model_rnea_bit_for_bit():
    arm = true_arm()
    q, dq, ddq = _trajectory(arm.n_joints)
    tau = arm.inverse_dynamics(q, dq, ddq)
    assert tau.shape == q.shape
    np.testing.assert_array_equal(tau, np.array([arm.rnea(q[k], dq[k], ddq[k]) for k in range(q.shape[0])]))
    wrapped = ArmModel.from_pinocchio(pin.buildSampleModelManipulator())
    q, dq, ddq = _trajectory(wrapped.n_joints)
    np.testing.assert_array_equal(wrapped.inverse_dynamics(q, dq, ddq),
                                  inverse_dynamics(wrapped.pin_model, q, dq, ddq))


def test_shapes_and_errors():
    arm = true_arm()
    q, dq, ddq = _trajectory(arm.n_joints, n=4)
    assert arm.inverse_dynamics(q[:0], dq[:0], ddq[:0]).shape == (0, arm.n_joints)
    np.testing.assert_array_equal(arm.inverse_dynamics(q[1], dq[1], ddq[1]), arm.rnea(q[1], dq[1], ddq[1]))
    assert arm.inverse_dynamics(q.reshape(2, 2, -1), dq.reshape(2, 2, -1), ddq.reshape(2, 2, -1)).shape == (2, 2, 2)
    with pytest.raises(DimensionError, match="dq"):
        arm.inverse_dynamics(q, dq[:, :1], ddq)
    with pytest.raises(DimensionError, match="ddq"):
        arm.inverse_dynamics(q, dq, ddq[:3])
    with pytest.raises(TypeError, match="Payload"):
        arm.inverse_dynamics(q, dq, ddq, payload=1.0)
    with pytest.raises(TypeError, match="pinocchio.Model"):
        inverse_dynamics(arm, q, dq, ddq)
