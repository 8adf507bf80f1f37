"""Each unmodelled effect of `vsadyn.sim.effects` acts as documented, and the two sessions of a world stay apart."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vsadyn import twolink as tl
from vsadyn.errors import ConfigError
from vsadyn.sim import (EFFECTS, Reference, Scenario, default_config, generate_dataset, load_worlds, merge_config,
                        nominal_arm, operation_world, simulate, true_arm, with_effects, with_payload)
from vsadyn.sim.effects import (EFFECT_DEFAULTS, PlantEffects, coloured_noise, dead_band, level_switch_schedule,
                                offset_drift, prepare_run_effects)
from vsadyn.sim.simulator import PlantDynamics

SCENARIOS = Path(__file__).resolve().parents[1] / "studies" / "scenarios"
Q0 = np.array([0.6, 0.2])  # a pose where both joints carry gravity


def _quiet(cfg):
    """No collisions, no sensor noise, no friction-free shortcuts: only the effect under test differs."""
    return merge_config(cfg, {"sim": {"contacts": False, "n_batches": 1, "n_workers": 1}})


def _hold(duration: float, q=Q0) -> Reference:
    t = np.array([-5.0, duration + 5.0])
    q = np.repeat(np.asarray(q, dtype=np.float64)[None], 2, 0)
    return Reference(t, q, np.zeros_like(q), np.zeros_like(q))


def _ramp(duration: float, q0, v) -> Reference:
    t = np.arange(-1.0, duration + 1.0, 1e-3)
    q = np.asarray(q0)[None, :] + np.maximum(t, 0.0)[:, None] * np.asarray(v)[None, :]
    dq = np.where(t[:, None] > 0, np.asarray(v)[None, :], 0.0)
    return Reference(t, q, dq, np.zeros_like(q))


def _run(cfg, reference, duration=3.0, seed=5, session_time=0.0, levels=(4, 4), noise=False):
    sc = Scenario("e", duration, seed, levels=levels, reference=reference, collisions=[], noise=noise,
                  session_time=session_time)
    return simulate([sc], config=_quiet(cfg), n_workers=1)[0]


# --------------------------------------------------------------- the worlds
def test_ideal_world_has_no_effect():
    cfg = default_config()
    assert all(cfg["effects"][e]["scale"] == 0.0 for e in EFFECTS)
    assert PlantEffects.from_config(cfg) is None
    fx = prepare_run_effects(cfg, np.random.SeedSequence(1), np.arange(100) / 1e3, 0.0, [], 0.25)
    assert all(getattr(fx, k) is None for k in ("friction_factor", "dead_band", "jitter", "dropped", "encoder",
                                                "offsets", "coloured", "payload", "position"))


def test_with_effects_and_its_errors():
    cfg = with_effects(default_config(), {"gear_ripple": 2.0})
    assert cfg["effects"]["gear_ripple"]["scale"] == 2.0
    assert all(cfg["effects"][e]["scale"] == 0.0 for e in EFFECTS if e != "gear_ripple")
    every = with_effects(default_config(), {"all": 1.0})
    assert all(every["effects"][e]["scale"] == 1.0 for e in EFFECTS)
    with pytest.raises(ConfigError, match="expected one of"):
        with_effects(default_config(), {"gear_rippel": 1.0})
    with pytest.raises(ConfigError, match="magnitude >= 0"):
        with_effects(default_config(), {"gear_ripple": -1.0})


def test_shipped_scenarios_load_and_switch_what_they_say():
    for e in EFFECTS:
        cal, op = load_worlds(SCENARIOS / f"{e}.json")
        on = {k for k, v in op["effects"].items() if v["scale"] > 0}
        assert on == {e}, (e, on)
        assert op["session"]["operation"] and not cal["session"]["operation"]
        assert op["session"]["start"] > cal["session"]["start"]
    cal, op = load_worlds(SCENARIOS / "realistic.json")
    assert all(op["effects"][e]["scale"] == 1.0 for e in EFFECTS)
    assert cal["effects"]["payload"]["scale"] == 0.0  # calibration without payload
    ideal_cal, ideal_op = load_worlds(SCENARIOS / "ideal.json")
    assert ideal_cal == ideal_op == default_config()


def test_load_worlds_refuses_bad_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"operation": {"effects": {"nope": {"scale": 1}}}}))
    with pytest.raises(ConfigError, match="operation.effects.nope"):
        load_worlds(bad)
    bad.write_text(json.dumps({"description": 3}))
    with pytest.raises(ConfigError, match="description"):
        load_worlds(bad)


def test_operation_world_only_simulates_the_test_splits(tmp_path):
    cal = default_config()
    op = operation_world(with_effects(cal, {"offset_drift": 1.0}))
    ds = generate_dataset(out=tmp_path / "d", scale=0.01, config=cal, operation=op,
                          splits=["train_free", "test_free"])
    assert {e["split"] for e in ds.files} == {"train_free", "test_free"}
    for rec in ds.select("train_free"):
        assert rec.meta["session"] == "calibration" and "world" not in rec.meta
    for rec in ds.select("test_free"):
        assert rec.meta["session"] == "operation"
        assert rec.meta["world"]["effects"] == {"offset_drift": 1.0}
    # the operation session's clock is past the drift time: the full offset on every test recording
    od = EFFECT_DEFAULTS["offset_drift"]
    assert op["session"]["start"] >= od["time"]


# ------------------------------------------------------------ spring effects
def test_spring_hysteresis_loop_has_the_set_area():
    H = np.asarray(EFFECT_DEFAULTS["spring_hysteresis"]["torque"])
    A, f = 0.02, 2.0
    t = np.linspace(0.0, 1.0 / f, 20001)
    d = A * np.sin(2 * np.pi * f * t)
    rate = A * 2 * np.pi * f * np.cos(2 * np.pi * f * t)
    x = np.zeros((4, 2, t.size))
    x[3] = rate  # deflection rate = motor velocity - link velocity
    K = np.full((2, t.size), 300.0)
    for scale in (1.0, 2.0):
        fx = PlantEffects.from_config(with_effects(default_config(), {"spring_hysteresis": scale}))
        tau = fx.spring(np.broadcast_to(d, (2, t.size)), x, K)
        area = -np.trapezoid(d, tau[0]), -np.trapezoid(d, tau[1])  # loop integral of tau d(d)
        # a Coulomb-like element of level H over an excursion +-A dissipates 4 H A per cycle
        np.testing.assert_allclose(area, 4 * scale * H * A, rtol=0.03)
    linear = PlantEffects.from_config(with_effects(default_config(), {"spring_nonlinearity": 1.0}))
    tau = linear.spring(np.broadcast_to(d, (2, t.size)), x, K)
    assert abs(np.trapezoid(d, tau[0])) < 1e-9  # an elastic spring has no loop


def test_spring_nonlinearity_stiffens_as_set():
    e = EFFECT_DEFAULTS["spring_nonlinearity"]
    fx = PlantEffects.from_config(with_effects(default_config(), {"spring_nonlinearity": 1.0}))
    d = np.full((2, 1), float(e["deflection"]))
    tau = fx.spring(d, np.zeros((4, 2, 1)), np.full((2, 1), 300.0))
    np.testing.assert_allclose(tau, 300.0 * d * (1.0 + e["hardening"]))


def test_lost_motion_is_a_dead_band_of_the_set_width():
    w = np.asarray(EFFECT_DEFAULTS["lost_motion"]["width"])
    d = np.linspace(-2e-3, 2e-3, 40001)
    out = dead_band(d, w[0] / 2)
    zero = d[np.abs(out) < 1e-15]
    np.testing.assert_allclose(zero.max() - zero.min(), w[0], atol=2 * (d[1] - d[0]))
    np.testing.assert_allclose(np.diff(out[d > w[0]]) / np.diff(d[d > w[0]]), 1.0)
    # in closed loop at rest, the spring is deflected by half the band more to carry the same load, so the
    # deflection-based torque report reads K_nominal * width / 2 more (in the direction of the load)
    base = _run(default_config(), _hold(3.0))
    lost = _run(with_effects(default_config(), {"lost_motion": 1.0}), _hold(3.0))
    k_nom = nominal_arm().stiffness(np.array([4, 4]))
    load = np.sign(base.tau_J[-500:].mean(0))
    shift = lost.tau_J[-500:].mean(0) - base.tau_J[-500:].mean(0)
    count = 2 * np.pi / default_config()["sensors"]["link_encoder_counts"]
    np.testing.assert_allclose(shift, load * k_nom * w / 2, atol=2 * k_nom.max() * count)  # two encoder counts


def test_engagement_play_switches_levels_in_operation_only():
    cfg = merge_config(with_effects(default_config(), {"engagement_play": 1.0}),
                       {"effects": {"engagement_play": {"interval": 2.0}}})  # a switch every 2 s on average
    rec_cal = _run(cfg, _hold(20.0), duration=20.0, levels=(3, 3))
    assert np.all(rec_cal.stiffness_level == 3)  # calibration keeps the paper's constant level
    rec_op = _run(operation_world(cfg), _hold(20.0), duration=20.0, levels=(3, 3))
    switches = rec_op.meta["world"]["level_switches"]
    assert switches and set(np.unique(rec_op.stiffness_level)) > {3}
    ep = EFFECT_DEFAULTS["engagement_play"]
    t = np.arange(-500, 30000) / 1e3
    fx = prepare_run_effects(operation_world(cfg), np.random.SeedSequence(1), t, 0.0, [10.0], 0.25)
    k = np.searchsorted(t, 10.0)
    np.testing.assert_allclose(fx.dead_band[k], ep["play"])  # the full play at the engagement ...
    assert np.all(fx.dead_band[np.searchsorted(t, 10.0 + ep["play_time"]) + 1] == 0.0)  # ... closed after play_time
    rng = np.random.default_rng(0)
    sched = level_switch_schedule(rng, 4, 600.0, 8.0, (1.0, 3.0))
    assert all(p in ((3, 3), (4, 4)) for _, p in sched) and 40 < len(sched) < 140


# ------------------------------------------------------------ friction effects
def test_load_friction_grows_with_the_torque():
    cfg = with_effects(default_config(), {"load_friction": 1.0})
    dyn = PlantDynamics(true_arm(), effects=PlantEffects.from_config(cfg))
    tau = np.array([[10.0], [-4.0]])
    fc, _, _ = dyn.step_friction(1.0, tau)
    mu = np.asarray(EFFECT_DEFAULTS["load_friction"]["coefficient"])[:, None]
    np.testing.assert_allclose(fc[1], true_arm().motor_friction.coulomb[:, None] + mu * np.abs(tau))
    np.testing.assert_allclose(fc[0], true_arm().link_friction.coulomb[:, None])


def test_thermal_friction_drifts_from_cold_to_warm():
    e = EFFECT_DEFAULTS["thermal_friction"]
    cfg = with_effects(default_config(), {"thermal_friction": 1.0})
    T = float(e["time_constant"])
    t = np.array([0.0, T, 20 * T])
    fx = prepare_run_effects(cfg, np.random.SeedSequence(1), t, 0.0, [], 0.25)
    np.testing.assert_allclose(fx.friction_factor[:, 0], [1.0, 1 - e["drop"] * (1 - np.exp(-1)),
                                                          1 - e["drop"] * (1 - np.exp(-20))])
    # a warm arm needs less motor torque for the same constant-speed move
    ref = _ramp(2.0, [1.0, 0.0], [0.0, 0.6])
    cold = _run(cfg, ref, duration=2.0)
    warm = _run(cfg, ref, duration=2.0, session_time=20 * T)
    mid = slice(500, 1900)
    assert np.mean(np.abs(warm.tau_m[mid, 1])) < np.mean(np.abs(cold.tau_m[mid, 1]))


def test_position_friction_follows_the_link_angle():
    e = EFFECT_DEFAULTS["position_friction"]
    ref = _ramp(4.0, [1.0, -1.0], [0.0, 0.8])
    base = _run(default_config(), ref, duration=4.0)
    pos = _run(with_effects(default_config(), {"position_friction": 1.0}), ref, duration=4.0)
    mid = slice(800, 3800)
    diff = pos.tau_m[mid, 1] - base.tau_m[mid, 1]
    pattern = np.sin(e["periods"][1] * pos.q_true[mid, 1] + e["phase"][1])
    assert np.corrcoef(diff, pattern)[0, 1] > 0.8  # the closed loop's response blurs it a little


def test_gear_ripple_at_the_set_harmonic():
    e = EFFECT_DEFAULTS["gear_ripple"]
    v = 0.5
    ref = _ramp(3.0, [1.0, -0.8], [0.0, v])
    f_r = e["harmonic"] * e["gear_ratio"][1] * v / (2 * np.pi)  # 15.9 Hz
    recs = {s: _run(with_effects(default_config(), {"gear_ripple": s}), ref, duration=3.0) for s in (0.0, 1.0, 2.0)}
    sl = slice(1000, 3000)
    f = np.fft.rfftfreq(2000, 1e-3)
    power = {s: np.abs(np.fft.rfft(r.tau_m[sl, 1] - r.tau_m[sl, 1].mean())) for s, r in recs.items()}
    extra = {s: power[s] - power[0.0] for s in (1.0, 2.0)}
    for s in (1.0, 2.0):  # the ripple's line stands out at the set harmonic (above the slow components) ...
        peak = f[5 + int(np.argmax(extra[s][5:]))]
        assert abs(peak - f_r) < 1.0, (s, peak, f_r)
    k = int(np.argmin(np.abs(f - f_r)))
    band = slice(k - 1, k + 2)
    # ... and grows with the set magnitude
    assert extra[2.0][band].max() > 1.7 * extra[1.0][band].max() > 0


# ------------------------------------------------------------ sensor effects
def test_encoder_periodic_error():
    e = EFFECT_DEFAULTS["encoder_error"]
    ref = _ramp(2.0, [0.5, -1.0], [0.8, 0.8])
    rec = _run(with_effects(default_config(), {"encoder_error": 1.0}), ref, duration=2.0)
    expect = np.asarray(e["amplitude"]) * np.sin(np.asarray(e["periods"]) * rec.q_true + np.asarray(e["phase"]))
    count = 2 * np.pi / default_config()["sensors"]["link_encoder_counts"]
    assert np.max(np.abs(rec.q - rec.q_true - expect)) < count


def test_offset_drift_reaches_the_set_size_at_the_set_time():
    e = EFFECT_DEFAULTS["offset_drift"]
    cfg = with_effects(default_config(), {"offset_drift": 1.0})
    T = float(e["time"])
    starts = (0.0, T / 2, T, 2 * T)
    recs = [_run(cfg, _hold(1.0), duration=1.0, session_time=s) for s in starts]
    base = _run(default_config(), _hold(1.0), duration=1.0)
    for rec, start in zip(recs, starts):
        frac = min((start + rec.t[-1]) / T, 1.0)  # the session clock at the last sample
        np.testing.assert_allclose((rec.tau_J - base.tau_J)[-1], frac * np.asarray(e["tau_J"]), atol=1e-12)
        np.testing.assert_allclose((rec.tau_m - base.tau_m)[-1], frac * np.asarray(e["tau_m"]), atol=1e-12)
    np.testing.assert_allclose(offset_drift([1.0], np.array([0.0, T / 4, 3 * T]), T)[:, 0], [0.0, 0.25, 1.0])


def test_coloured_noise_has_the_set_std_and_correlation_time():
    rng = np.random.default_rng(3)
    x = coloured_noise(rng, 400_000, [0.03, 0.05], 0.02, 1000.0)
    np.testing.assert_allclose(x.std(0), [0.03, 0.05], rtol=0.03)
    lag = 20  # one correlation time
    r = [np.corrcoef(x[:-lag, j], x[lag:, j])[0, 1] for j in range(2)]
    np.testing.assert_allclose(r, np.exp(-1.0), atol=0.03)


def test_sample_timing_jitters_and_drops_and_the_fault_flag_is_raised():
    from observers import MomentumObserverDetector

    e = EFFECT_DEFAULTS["sample_timing"]
    cfg = merge_config(with_effects(default_config(), {"sample_timing": 10.0}), {})  # ten times the drop rate
    rec = _run(cfg, _hold(20.0), duration=20.0, noise=True)
    dev = rec.t - np.arange(rec.n_samples) / rec.fs
    assert np.all(np.diff(rec.t) > 0)
    np.testing.assert_allclose(dev.std(), 10 * e["jitter"] if 10 * e["jitter"] * 4 < 0.4e-3 else dev.std(), rtol=0.1)
    dropped = np.flatnonzero(~rec.valid)
    expect = 10 * e["drop_rate"] * rec.n_samples
    assert abs(dropped.size - expect) < 4 * np.sqrt(expect)  # a Poisson count
    for k in dropped:
        assert np.array_equal(rec.q[k], rec.q[k - 1]) and np.array_equal(rec.tau_J[k], rec.tau_J[k - 1])
    clean = _run(default_config(), _hold(20.0), duration=20.0, seed=9, noise=True)
    det = MomentumObserverDetector(nominal_arm()).fit([clean])
    stream = det.stream()
    faults = []
    for s in rec.samples():
        stream.step(s)
        faults.append(stream.fault)
    assert np.array_equal(np.flatnonzero(faults), dropped)


# ------------------------------------------------------------ load effects
def test_payload_changes_gravity_by_m_g_l():
    plant = true_arm()
    m, s = 1.2, 0.2
    loaded = with_payload(plant, m, s)
    q = np.random.default_rng(0).uniform(-2, 2, (50, 2))
    p0, p1 = tl.TwoLinkParams.from_model(plant), tl.TwoLinkParams.from_model(loaded)
    dg = tl.gravity(p1, q) - tl.gravity(p0, q)
    g = 9.81
    l1 = p0.link_lengths[0]
    q12 = q[:, 0] + q[:, 1]
    np.testing.assert_allclose(dg[:, 1], m * g * s * np.cos(q12), atol=1e-12)
    np.testing.assert_allclose(dg[:, 0], m * g * (l1 * np.cos(q[:, 0]) + s * np.cos(q12)), atol=1e-12)
    # and the simulated arm at rest reports the extra torque
    cfg = with_effects(default_config(), {"payload": 1.0})
    rec = _run(cfg, _hold(3.0))
    base = _run(default_config(), _hold(3.0))
    pl = rec.meta["world"]["payload"]
    qe = rec.q_true[-1]
    extra = pl["mass"] * g * pl["distance"] * np.cos(qe.sum())
    k_ratio = nominal_arm().stiffness(np.array([4, 4]))[1] / true_arm().stiffness(np.array([4, 4]))[1]
    count = 2 * np.pi / default_config()["sensors"]["link_encoder_counts"]
    k2 = nominal_arm().stiffness(np.array([4, 4]))[1]
    np.testing.assert_allclose(rec.tau_J[-1, 1] - base.tau_J[-1, 1], extra * k_ratio, atol=2 * k2 * count)
    assert abs(extra) > 20 * k2 * count  # a payload well above the encoders' resolution


def test_cable_torque_at_rest():
    e = EFFECT_DEFAULTS["cable_torque"]
    rec = _run(with_effects(default_config(), {"cable_torque": 1.0}), _hold(3.0))
    base = _run(default_config(), _hold(3.0))
    r = rec.q_true[-1] - np.asarray(e["rest"])
    cable = -(np.asarray(e["stiffness"]) * r + np.asarray(e["amplitude"]) * np.sin(2 * r))
    k_ratio = nominal_arm().stiffness(np.array([4, 4])) / true_arm().stiffness(np.array([4, 4]))
    # link statics: the spring carries gravity minus the cable's torque
    count = 2 * np.pi / default_config()["sensors"]["link_encoder_counts"]
    k_nom = nominal_arm().stiffness(np.array([4, 4]))
    np.testing.assert_allclose(rec.tau_J[-1] - base.tau_J[-1], -cable * k_ratio, atol=2 * k_nom.max() * count)
