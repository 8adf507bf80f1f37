"""The compiled plant (`vsadyn.sim.compiled`) against the NumPy loop of the same laws (``reference=True``)."""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn.sim import compiled, default_config, true_arm
from vsadyn.sim.contact import Collision
from vsadyn.sim.effects import EFFECTS, PlantEffects, with_effects
from vsadyn.sim.simulator import PlantDynamics, Scenario, integrate, simulate

#: every effect at scale 1, with events frequent enough for a few seconds: level switches (engagement
#: play), grasps and releases of declared payloads, dropped samples; the operation session (warm, offsets)
EVERY_EFFECT = {
    "effects": {
        **{name: {"scale": 1.0} for name in EFFECTS},
        "engagement_play": {"scale": 1.0, "interval": [1.0, 1.5], "hold": [0.3, 0.5]},
        "payload": {"scale": 1.0, "interval": [0.8, 1.2], "held": 1.0},
        "sample_timing": {"scale": 1.0, "drop_rate": 0.01},
    },
    "session": {"operation": True, "start": 3600.0},
}


def _scenarios() -> list[Scenario]:
    hit = [Collision(onset=1.2, duration=0.2, peak=25.0, rise=0.03, link=1, point=0.2)]
    return [Scenario("a", 3.0, seed=11, levels=(4, 4)),
            Scenario("b", 4.0, seed=12, levels=(3, 3), collisions=hit),
            Scenario("c", 3.5, seed=13, levels=[(0.0, (2, 2)), (1.5, (3, 2))])]


def _assert_same_recordings(fast, ref) -> None:
    for a, b in zip(fast, ref):
        arr_a, arr_b = a.to_arrays(), b.to_arrays()
        assert arr_a.keys() == arr_b.keys()
        for key, va in arr_a.items():
            vb = arr_b[key]
            if va.dtype.kind == "f":
                np.testing.assert_allclose(va, vb, rtol=compiled.RECORDING_RTOL, atol=compiled.RECORDING_ATOL,
                                           err_msg=f"{a.meta['name']}: {key}")
            else:
                np.testing.assert_array_equal(va, vb, err_msg=f"{a.meta['name']}: {key}")
        assert a.meta == b.meta


def test_compiled_plant_equals_the_numpy_loop_in_the_ideal_world():
    scs = _scenarios()
    fast = simulate(scs, n_workers=1)
    ref = simulate(scs, n_workers=1, reference=True)
    _assert_same_recordings(fast, ref)
    assert fast[1].label.sum() > 0 and np.any(fast[1].contact_force > 20.0)  # the push happened
    assert np.any(fast[0].label)  # a random collision too
    # where the operations are the same, bit for bit: the encoders' readings and the commands
    for a, b in zip(fast, ref):
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.theta, b.theta)
        np.testing.assert_array_equal(a.tau_m, b.tau_m)


def test_compiled_plant_equals_the_numpy_loop_with_every_effect_on():
    cfg = default_config()
    real = with_effects(default_config(), {})
    for key, val in EVERY_EFFECT.items():
        for name, sub in val.items():
            real[key][name] = dict(real[key][name], **sub) if isinstance(sub, dict) else sub
    scs = _scenarios()
    worlds = [real, cfg, real]  # a batch of both worlds: the ideal run's effects are zero, not absent
    fast = simulate(scs, n_workers=1, run_configs=worlds)
    ref = simulate(scs, n_workers=1, run_configs=worlds, reference=True)
    _assert_same_recordings(fast, ref)
    # every effect is exercised: switches with play, payload events, dropped samples
    w = fast[0].meta["world"]
    assert len(w["payload_events"]) > 1 and w["dropped_samples"] > 0
    assert "level_switches" in w
    assert not np.array_equal(fast[0].q_true, simulate(scs[:1], n_workers=1)[0].q_true)


def test_batched_right_hand_side_equals_the_numpy_one():
    """`PlantDynamics.derivative` (compiled) against its NumPy reference at seeded random states."""
    cfg = with_effects(default_config(), {"all": 1.0})
    rng = np.random.default_rng(3)
    B = 7
    dyn = PlantDynamics(true_arm(), effects=PlantEffects.stack([PlantEffects.from_config(cfg)] * B))
    x = rng.normal(size=(4, 2, B)) * np.array([1.0, 1.0, 2.0, 2.0])[:, None, None]
    x[1] = x[0] + 0.01 * rng.normal(size=(2, B))
    tau, K = rng.normal(size=(2, B)), rng.uniform(50, 600, size=(2, B))
    F, s, on2 = rng.normal(size=B) * 10, rng.uniform(0.05, 0.3, size=B), (rng.uniform(size=B) < 0.5) * 1.0
    te = rng.normal(size=(2, B))
    dyn.band = np.full((2, B), 2e-4)
    dyn.link_extra = rng.normal(size=(2, B)) * 0.1
    dyn.factor = dyn.step_friction(rng.uniform(0.7, 1.2, size=(2, B)), rng.normal(size=(2, B)))
    got = dyn.derivative(x, tau, K, F, s, on2, tau_e=te)
    want = dyn.derivative(x, tau, K, F, s, on2, tau_e=te, reference=True)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert np.all(np.abs(want[3]) > 0)


@pytest.mark.parametrize("hold", [None, (False, False, True, True), (True, False, False, False)])
def test_open_loop_integration_equals_the_numpy_steps(hold):
    """`integrate` (compiled, `compiled.open_loop`) against `rk4_step` on the NumPy right-hand side."""
    rng = np.random.default_rng(5)
    x0 = np.zeros((3, 8))
    x0[:, :2] = rng.uniform(-1.0, 1.0, size=(3, 2))
    x0[:, 4:6] = x0[:, :2] + 0.01
    x0[:, 2:4] = rng.normal(size=(3, 2))
    kw = {"tau_m": rng.normal(size=(3, 2)), "tau_ext": rng.normal(size=(3, 2)), "levels": (2, 3), "hold": hold,
          "out_every": 3}
    got = integrate(true_arm(), x0, 0.2, **kw)
    want = integrate(true_arm(), x0, 0.2, reference=True, **kw)
    for key in ("q", "theta", "dq", "dtheta", "energy"):
        np.testing.assert_allclose(getattr(got, key), getattr(want, key), rtol=compiled.RECORDING_RTOL,
                                   atol=compiled.RECORDING_ATOL, err_msg=key)
    assert got.q.shape == (400 // 3 + 1, 3, 2) and np.ptp(got.q[:, :, 1]) > 1e-3  # it moved


def test_saturated_tanh_and_friction_without_stribeck_are_the_same_numbers():
    """The compiled loop answers ``tanh`` of ``|a| >= 22`` without the call (the platform's returns exactly
    +-1 there) and skips the exponential of a friction law without a Stribeck term: bit for bit the full
    expressions."""
    from numba import njit

    full_tanh = njit(lambda a: np.tanh(a))
    short_tanh = njit(lambda a: compiled._tanh(a))
    full_friction = njit(lambda v, fc, fs, fv, ivs, ivsm: (fc + fs * np.exp(-((v * ivs) * (v * ivs)))) * np.tanh(
        v * ivsm) + fv * v)
    short_friction = njit(lambda v, fc, fs, fv, ivs, ivsm: compiled._friction(v, fc, fs, fv, ivs, ivsm))
    a = np.concatenate([[0.0, -0.0, 1e-300, 22.0, -22.0, np.nextafter(22.0, 0.0), np.nextafter(-22.0, 0.0), 1e300,
                         np.inf, -np.inf], np.linspace(-40.0, 40.0, 20001), np.random.default_rng(0).normal(0, 30, 5000)])
    for x in a:
        assert np.float64(short_tanh(x)).tobytes() == np.float64(full_tanh(x)).tobytes(), x
    assert np.isnan(short_tanh(np.nan))
    for v in np.concatenate([a[np.isfinite(a)] / 50.0, [0.0, -0.0]]):
        for fs in (0.0, -0.0, 0.12):
            args = (v, 0.03, fs, 0.01, 10.0, 100.0)
            assert np.float64(short_friction(*args)).tobytes() == np.float64(full_friction(*args)).tobytes(), args
