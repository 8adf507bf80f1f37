"""The observer library on a plain ``pinocchio.Model``: no simulator, no stiffness table, tau_J used as it is.

A model loaded by ``pinocchio.buildModelFromUrdf`` knows nothing of this library:
its gravity is Pinocchio's default (0, 0, -9.81) until the caller sets it, and a
plain model means "tau_J is the joint torque" (no rescaling by anyone's
stiffness table). The shipped URDF of the simulated arm and Pinocchio's 6-DoF
sample manipulator are checked against the momentum observer's exact response.
"""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin
import pytest

from observers import KalmanObserverDetector, MomentumObserver, MomentumObserverDetector
from vsadyn import Recording

FS = 1000.0
STATIC_TOL = 1e-9  # residual at rest with tau_J = g(q) [N m]
GAIN = 40.0  # observer gain K_O [rad/s]


def shipped_urdf_model() -> pin.Model:
    from vsadyn.sim import builtin_urdf_path  # the file only; the observer never sees the simulator

    model = pin.buildModelFromUrdf(str(builtin_urdf_path()))
    model.gravity.linear = np.array([0.0, -9.81, 0.0])  # the arm moves in a vertical x-y plane
    return model


def at_rest(model: pin.Model, q: np.ndarray, tau_ext: np.ndarray, n: int = 1000, k0: int = 200) -> Recording:
    """The arm held still at ``q``; from sample ``k0`` a constant external torque acts, so tau_J = g(q) - tau_ext."""
    data = model.createData()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    tau = np.tile(g, (n, 1))
    tau[k0:] -= tau_ext
    return Recording(t=np.arange(n) / FS, q=np.tile(q, (n, 1)), dq=np.zeros((n, model.nv)), tau_J=tau, fs=FS)


def models():
    return {"shipped URDF (2 DoF)": shipped_urdf_model(), "sample manipulator (6 DoF)": pin.buildSampleModelManipulator()}


@pytest.mark.parametrize("name", sorted(models()))
def test_static_residual_vanishes_and_a_constant_torque_is_recovered(name):
    model = models()[name]
    rng = np.random.default_rng(4)
    q = rng.uniform(-1.0, 1.0, model.nq)
    tau_ext = rng.uniform(-2.0, 2.0, model.nv)
    k0 = 200
    rec = at_rest(model, q, tau_ext, k0=k0)
    obs = MomentumObserver(model, gains=GAIN, fs=FS)
    r = obs.residual(rec)
    assert np.abs(r[:k0]).max() < STATIC_TOL
    # after the step, the exact discrete form: the torque steps between samples k0 - 1 and k0, so the
    # trapezoid sees half of it over that interval and r_k = (1 - a^(k - k0) (1 + a) / 2) tau_ext, a = exp(-K_O dt)
    a = np.exp(-GAIN / FS)
    m = np.arange(rec.n_samples - k0)
    expect = (1.0 - a**m * (1.0 + a) / 2.0)[:, None] * tau_ext
    np.testing.assert_allclose(r[k0:], expect, atol=1e-9)
    np.testing.assert_allclose(r[-1], tau_ext, rtol=1e-6)  # recovered after 20 time constants
    # the stream gives the same and drops nothing, although the recording has no stiffness level
    obs.reset()
    rs = np.array([obs.step(s) for s in rec.samples()])
    np.testing.assert_allclose(rs, r, atol=1e-12)
    assert obs.n_dropped == 0 and not obs.fault


def test_the_observer_does_not_borrow_the_simulators_stiffness():
    """Regression: a plain 2-joint model used to be rescaled by the simulated arm's data-sheet table."""
    model = shipped_urdf_model()
    rec = at_rest(model, np.array([1.2, 0.4]), np.zeros(2))
    free = rec.slice(0, 600)
    for det in (MomentumObserverDetector(model), KalmanObserverDetector(model)):
        det.fit([free])
        assert det.observer_.inputs.tau_J_scale is None
        assert np.abs(det.residual(rec)).max() < STATIC_TOL
        stream = det.stream()
        for s in rec.samples():
            stream.step(s)
        assert stream.n_dropped == 0


def test_gravity_must_be_set_on_a_urdf_model():
    """A URDF carries no gravity: Pinocchio's default points along -z, which this planar arm's joints never feel."""
    from vsadyn.sim import builtin_urdf_path

    default = pin.buildModelFromUrdf(str(builtin_urdf_path()))
    np.testing.assert_array_equal(default.gravity.linear, [0.0, 0.0, -9.81])
    q = np.array([0.3, 0.2])
    rec = at_rest(shipped_urdf_model(), q, np.zeros(2))  # tau_J balances gravity along -y
    r = MomentumObserver(default, gains=GAIN).residual(rec)
    assert np.abs(r[-1]).max() > 1.0  # the wrong gravity shows up as a large residual


def test_observers_import_without_the_simulator():
    import subprocess

    for pkg in ("vsadyn", "observers", "learned", "identification"):
        code = (f"import sys, {pkg}; bad = sorted(m for m in sys.modules if m.startswith('vsadyn.sim')); "
                f"print(','.join(bad))")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        assert out.stdout.strip() == "", f"import {pkg} loaded {out.stdout.strip()}"
