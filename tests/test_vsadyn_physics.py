"""The simulated plant against physics: energy, static deflection, oscillation frequency."""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn import Friction
from vsadyn import twolink as tl
from vsadyn.sim import default_config, integrate, merge_config, true_arm

ENERGY_DRIFT = 1e-6  # relative, over 10 s
FREQ_RTOL = 0.01
DEFLECTION_TOL = 1e-7  # [rad]


def _no_gravity_plant():
    cfg = merge_config(default_config(), {"arm": {"gravity": [0.0, 0.0, 0.0]}})
    return true_arm(cfg)


def test_energy_is_conserved_without_friction_and_control():
    plant = true_arm()
    rng = np.random.default_rng(11)
    B = 3
    q = np.column_stack([rng.uniform(0.5, 2.5, B), rng.uniform(-1.5, 1.5, B)])
    x0 = np.column_stack([q, rng.uniform(-1, 1, (B, 2)), q + rng.uniform(-0.05, 0.05, (B, 2)),
                          rng.uniform(-1, 1, (B, 2))])
    tr = integrate(plant, x0, duration=10.0, rate=4000.0, levels=(1, 1), friction=False, out_every=40)
    E = tr.energy
    p = tl.TwoLinkParams.from_model(plant)
    # energy above the lowest possible potential, so the ratio is meaningful
    v_min = -np.linalg.norm(p.u1) * 9.81 - np.linalg.norm(p.h[1]) * 9.81
    drift = np.abs(E - E[0]).max(0) / (E[0] - v_min)
    assert np.all(drift < ENERGY_DRIFT), drift
    # and it did move: not a trivially constant state
    assert np.ptp(tr.q[:, :, 1]) > 0.1


def test_energy_decreases_with_friction():
    plant = true_arm()
    x0 = np.array([[1.0, 0.5, 1.0, -1.0, 1.02, 0.48, 0.5, -0.5]])
    tr = integrate(plant, x0, duration=2.0, rate=2000.0, levels=(4, 4), friction=True, out_every=10)
    assert np.all(np.diff(tr.energy[:, 0]) <= 1e-9)
    assert tr.energy[-1, 0] < tr.energy[0, 0] - 0.1


@pytest.mark.parametrize("level", [1, 4])
def test_static_deflection_equals_torque_over_stiffness(level):
    base = true_arm()
    damped = Friction(np.zeros(2), np.array([0.8, 0.4]), np.zeros(2), np.full(2, 0.1), np.full(2, 0.01))
    plant = base.replace(link_friction=damped, motor_friction=Friction.zero(2))
    theta = np.array([1.1, -0.6])
    tau_ext = np.array([[0.0, 0.0], [1.5, -0.7]])
    x0 = np.tile(np.r_[theta, 0, 0, theta, 0, 0], (2, 1))
    tr = integrate(plant, x0, duration=12.0, rate=2000.0, tau_ext=tau_ext, levels=(level, level),
                   hold=(False, False, True, True), out_every=100)
    q = tr.q[-1]
    p = tl.TwoLinkParams.from_model(plant)
    K = plant.stiffness(np.array([level, level]))
    expect = (tl.gravity(p, q) - tau_ext) / K
    np.testing.assert_allclose(theta - q, expect, atol=DEFLECTION_TOL)
    assert np.abs(tr.dq[-1]).max() < 1e-6


@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("level", [1, 4])
def test_oscillation_frequency_with_motor_held(joint, level):
    plant = _no_gravity_plant()
    p = tl.TwoLinkParams.from_model(plant)
    q2 = 0.4
    amp = 1e-3
    x0 = np.array([[0.0, q2, 0, 0, 0.0, q2, 0, 0]])
    x0[0, joint] += amp
    hold = (joint == 1, joint == 0, True, True)  # lock the other link; both motors held
    tr = integrate(plant, x0, duration=3.0, rate=4000.0, levels=(level, level), friction=False, hold=hold)
    K = plant.stiffness(np.array([level, level]))[joint]
    inertia = tl.mass_matrix(p, np.array([0.0, q2]))[joint, joint]
    f_expect = np.sqrt(K / inertia) / (2 * np.pi)
    y = tr.q[:, 0, joint] - x0[0, 4 + joint]
    # upward zero crossings, linearly interpolated
    k = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    tc = tr.t[k] - y[k] * (tr.t[k + 1] - tr.t[k]) / (y[k + 1] - y[k])
    f_meas = (len(tc) - 1) / (tc[-1] - tc[0])
    assert f_meas == pytest.approx(f_expect, rel=FREQ_RTOL)
