"""The closed-loop simulator: tracking, sensors, stiffness switching, reproducibility."""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn import twolink as tl
from vsadyn.sim import default_config, nominal_arm, true_arm
from vsadyn.sim.contact import Collision
from vsadyn.sim.motion import Reference
from vsadyn.sim.sensors import encoder_resolution, quantise, velocity_estimate
from vsadyn.sim.simulator import Scenario, simulate, stiffness_track

CFG = default_config()
FS = 1000.0


@pytest.fixture(scope="module")
def free_runs():
    """Collision-free runs at levels 4 and 2, with and without noise (same seed)."""
    sc = [
        Scenario("l4", 8.0, seed=1, levels=(4, 4), collisions=[]),
        Scenario("l2", 8.0, seed=2, levels=(2, 2), collisions=[]),
        Scenario("l4-quiet", 8.0, seed=1, levels=(4, 4), collisions=[], noise=False),
    ]
    return simulate(sc, n_workers=1)


def test_tracking_error_is_small(free_runs):
    for rec in free_runs[:2]:
        e = rec.q_true - rec.q_ref
        rms = np.sqrt(np.mean(e**2, axis=0))
        assert np.all(rms < 0.05), (rec.meta["name"], rms)
        assert np.abs(rec.dq_ref).max() > 0.5  # it moved


def test_measured_torque_uses_nominal_stiffness(free_runs):
    rec = free_runs[2]
    nominal = nominal_arm()
    K_nom = nominal.stiffness(rec.stiffness_level)
    np.testing.assert_allclose(rec.tau_J, K_nom * (rec.theta - rec.q), rtol=0, atol=1e-12)
    res = encoder_resolution(CFG["sensors"]["link_encoder_counts"])
    np.testing.assert_allclose(rec.q, quantise(rec.q_true, res), atol=0)
    assert np.abs(rec.q - rec.q_true).max() <= res / 2 + 1e-15


def test_noise_levels_match_the_config(free_runs):
    noisy, quiet = free_runs[0], free_runs[2]
    np.testing.assert_array_equal(noisy.q_true, quiet.q_true)  # noise is a separate stream
    d_J = noisy.tau_J - quiet.tau_J
    d_m = noisy.tau_m - quiet.tau_m
    np.testing.assert_allclose(d_J.std(0), CFG["sensors"]["tau_J_noise"], rtol=0.05)
    np.testing.assert_allclose(d_m.std(0), CFG["sensors"]["tau_m_noise"], rtol=0.05)


def test_velocity_estimate_is_the_documented_causal_filter(free_runs):
    rec = free_runs[0]
    est = velocity_estimate(rec.q, FS, CFG["sensors"]["velocity_cutoff"], v0=rec.dq[0])
    np.testing.assert_allclose(est, rec.dq, atol=1e-9)
    assert np.sqrt(np.mean((rec.dq - rec.dq_true) ** 2)) < 0.05


def test_stiffness_error_appears_as_torque_error():
    cfg = {"sim": {"friction": False}}
    plant = true_arm()
    nominal = nominal_arm()
    q0 = np.array([[1.2, -1.2]])  # link 2 horizontal: both joints carry gravity
    ref = Reference(np.array([0.0]), q0, np.zeros((1, 2)), np.zeros((1, 2)))
    rec = simulate([Scenario("hold", 3.0, seed=0, levels=(3, 3), reference=ref, collisions=[], noise=False)],
                   plant=plant, config=cfg, n_workers=1)[0]
    last = slice(-1000, None)  # the last second: at rest up to encoder-quantisation dither
    assert np.abs(rec.dq_true[last]).max() < 1e-3
    g = tl.gravity(tl.TwoLinkParams.from_model(plant), rec.q_true[last]).mean(0)
    tau_J = rec.tau_J[last].mean(0)
    K_nom = nominal.stiffness(np.array([3, 3]))
    ratio = K_nom / plant.stiffness(np.array([3, 3]))
    quant = K_nom * encoder_resolution(CFG["sensors"]["link_encoder_counts"])  # one count of deflection
    # at rest the true spring torque holds gravity; the robot reports it scaled by K_nom / K_true
    assert np.all(np.abs(tau_J - ratio * g) <= quant), (tau_J, ratio * g, quant)
    assert np.all(np.abs(tau_J - g) > 3 * quant)


def test_stiffness_schedule_and_transient():
    table = true_arm().stiffness_table
    t = np.arange(0, 3, 1e-3)
    sched = [(0.0, (4, 4)), (1.0, (2, 3))]
    lv, K = stiffness_track(sched, table, t, 0.02)
    assert np.all(lv[t < 1.0] == 4) and np.all(lv[t >= 1.0] == [2, 3])
    k_mid = K[np.searchsorted(t, 1.01)]
    np.testing.assert_allclose(k_mid, 0.5 * (table[:, 3] + table[:, [1, 2]].diagonal()), rtol=1e-9)
    np.testing.assert_allclose(K[t >= 1.02], np.broadcast_to(table[[0, 1], [1, 2]], (np.sum(t >= 1.02), 2)))
    rec = simulate([Scenario("switch", 3.0, seed=4, levels=sched, collisions=[])], n_workers=1)[0]
    assert rec.stiffness_level[500].tolist() == [4, 4] and rec.stiffness_level[2500].tolist() == [2, 3]


def test_collisions_labels_and_external_torque():
    cols = [Collision(onset=1.0, link=1, point=0.15, peak=10.0, rise=0.03, duration=0.2, direction=1)]
    sc = [Scenario("given", 3.0, seed=3, levels=(4, 4), collisions=cols),
          Scenario("random-link2", 8.0, seed=5, levels=(3, 3), collision_links=(1,))]
    rec, rnd = simulate(sc, n_workers=1)
    assert rec.n_events == 1
    np.testing.assert_array_equal(rec.label, (rec.contact_force > CFG["collision"]["switch_threshold"]))
    on = rec.contact_link >= 0
    assert np.all(rec.tau_ext[~on] == 0) and np.abs(rec.tau_ext[on]).max() > 1.0
    # 10 N on link 2 is far above the torque noise: the measured torque moves by much more than its noise
    k = int(np.argmax(rec.contact_force))
    before = rec.tau_J[900:990]
    assert np.abs(rec.tau_J[k + 20] - before.mean(0)).max() > 10 * CFG["sensors"]["tau_J_noise"][1]
    assert set(np.unique(rnd.contact_link)) <= {-1, 1} and rnd.n_events >= 2
    assert rnd.meta["n_collisions"] == rnd.n_events


def test_same_seed_bit_identical_whatever_the_workers():
    sc = [Scenario(f"r{i}", 1.0, seed=(7, i), levels=(4 - i % 3,) * 2) for i in range(4)]
    a = simulate(sc, n_workers=1)
    b = simulate(sc, n_workers=2)
    for ra, rb in zip(a, b):
        for name in ("q", "dq", "tau_J", "tau_m", "label", "tau_ext", "q_true"):
            np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name))
    c = simulate([Scenario("r0", 1.0, seed=(7, 1), levels=(4, 4))], n_workers=1)[0]
    assert not np.array_equal(c.q_true, a[0].q_true)


def test_a_run_does_not_depend_on_its_batch():
    sc = [Scenario(f"r{i}", 1.5 + 0.5 * i, seed=(8, i), levels=(4 - i % 3,) * 2) for i in range(3)]
    together = simulate(sc, n_workers=1, config={"sim": {"n_batches": 1}})
    alone = simulate(sc[1:2], n_workers=1)[0]
    for name in ("q", "dq", "tau_J", "tau_m", "tau_ext", "q_true"):
        np.testing.assert_array_equal(getattr(together[1], name), getattr(alone, name))


def test_runs_handed_out_to_this_process_and_a_worker_with_their_phases():
    """With two processes this one simulates too (the runs handed out one at a time, the longest first), the
    recordings those of one process, in the scenarios' order; `simulator.PHASES` adds up each phase's seconds."""
    from vsadyn.sim import simulator

    sc = [Scenario(f"r{i}", 0.5 + 0.25 * i, seed=(9, i), levels=(4, 4)) for i in range(5)]
    one = simulate(sc, n_workers=1)
    assert simulator.PHASES["integrate"] > 0 and simulator.PHASES["prepare"] > 0 and simulator.PHASES["sink"] == 0
    two = simulate(sc, n_workers=2)
    assert [r.meta["name"] for r in two] == [s.name for s in sc]
    for a, b in zip(one, two):
        for k, v in a.to_arrays().items():
            np.testing.assert_array_equal(v, b.to_arrays()[k], err_msg=k)
    assert simulator.PHASES["start"] > 0 and sum(simulator.PHASES.values()) > simulator.PHASES["start"]
