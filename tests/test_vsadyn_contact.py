"""Collisions: force profile, label, and the external torque against Pinocchio's contact Jacobian."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from vsadyn import ConfigError
from vsadyn.sim import default_config, true_arm
from vsadyn.sim.contact import Collision, collision_tracks, contact_torque, force_profile, sample_collisions
from vsadyn import twolink as tl

CFG = default_config()["collision"]


def test_force_profile_peak_rise_and_duration():
    c = Collision(onset=1.0, link=1, point=0.1, peak=12.0, rise=0.03, duration=0.2)
    t = np.arange(0, 2, 1e-4)
    f = force_profile(c, t)
    assert f.max() == pytest.approx(12.0, rel=1e-6)
    assert t[np.argmax(f)] == pytest.approx(1.03, abs=1e-4)
    on = t[f > 0]
    assert on[0] == pytest.approx(1.0, abs=2e-4) and on[-1] == pytest.approx(1.2, abs=2e-4)


def test_contact_torque_is_jacobian_transpose_times_force():
    arm = true_arm()
    p = tl.TwoLinkParams.from_model(arm)
    model = arm.pin_model.copy()
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        link = int(rng.integers(2))
        s = rng.uniform(0.0, 0.25)
        F = rng.uniform(-30, 30)
        data = model.createData()
        pin.forwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        jid = link + 1
        # point on the link at distance s along its x axis, in the joint frame
        J = pin.getJointJacobian(model, data, jid, pin.LOCAL)
        # velocity of the point s e_x of the joint frame, in local coordinates: v + w x r
        r = np.array([s, 0.0, 0.0])
        Jp = J[:3] - pin.skew(r) @ J[3:]
        n_local = np.array([0.0, 1.0, 0.0])  # left normal of the link
        tau_expect = Jp.T @ (F * n_local)
        tau = contact_torque(q, np.array(F), np.array(s), np.array(link), p.a)
        np.testing.assert_allclose(tau, tau_expect, atol=1e-12)


def test_sampled_collisions_follow_the_config():
    rng = np.random.default_rng(3)
    cols = sample_collisions(rng, 3600.0, (0, 1), (0.3, 0.25), CFG)
    n = len(cols)
    assert 3600 / 3.8 < n < 3600 / 3.2  # about one every 3.5 s
    peaks = np.array([c.peak for c in cols])
    light = peaks < CFG["force"][0]
    assert abs(light.mean() - CFG["light_fraction"]) < 0.04
    assert peaks.min() >= CFG["light_force"][0] and peaks.max() <= CFG["force"][1]
    for c in cols:
        L = (0.3, 0.25)[c.link]
        assert CFG["point"][0] * L <= c.point <= CFG["point"][1] * L
        assert CFG["rise"][0] <= c.rise <= CFG["rise"][1] and CFG["duration"][0] <= c.duration <= CFG["duration"][1]
    assert {c.link for c in cols} == {0, 1}
    assert all(b.onset - a.end >= CFG["gap"][0] for a, b in zip(cols, cols[1:]))


def test_tracks_and_label_threshold():
    c = Collision(onset=0.5, link=0, point=0.2, peak=5.0, rise=0.02, duration=0.1, direction=-1)
    t = np.arange(0, 1, 1e-3)
    tr = collision_tracks([c], t)
    assert tr["signed"].min() == pytest.approx(-tr["force"].max())
    assert set(np.unique(tr["link"])) == {-1, 0}
    label = tr["force"] > CFG["switch_threshold"]
    assert label.sum() < np.count_nonzero(tr["force"] > 0)  # switch closes above 1 N, not at first touch
    with pytest.raises(ConfigError, match="overlap"):
        collision_tracks([c, Collision(0.55, 1, 0.1, 5.0, 0.02, 0.1)], t)


@pytest.mark.parametrize(
    "kw, match",
    [(dict(link=2), "link: expected 0 or 1"), (dict(rise=0.2), "rise < duration"), (dict(direction=0), "direction")],
)
def test_bad_collisions(kw, match):
    base = dict(onset=0.0, link=0, point=0.1, peak=5.0, rise=0.02, duration=0.1)
    base.update(kw)
    with pytest.raises(ConfigError, match=match):
        Collision(**base)
