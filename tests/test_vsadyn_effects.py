"""Each unmodelled effect of `vsadyn.sim.effects` acts as documented, and the two sessions of a world stay apart."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from identification import level_stretches
from vsadyn import Payload
from vsadyn import twolink as tl
from vsadyn.errors import ConfigError
from vsadyn.sim import (EFFECTS, Reference, Scenario, default_config, generate_dataset, load_worlds, merge_config,
                        nominal_arm, operation_world, simulate, true_arm, with_effects)
from vsadyn.sim.effects import (EFFECT_DEFAULTS, PlantEffects, coloured_noise, dead_band, level_switch_schedule,
                                offset_drift, payload_schedule, prepare_run_effects, rest_runs, thermal_state)
from vsadyn.sim.simulator import PlantDynamics, stiffness_track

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


#: the harsh scenarios: each is the realistic world with one of its former harsh choices (effect, key, value)
HARSH = {"undeclared_payload": ("payload", "declared", False),
         "nonrealtime_timing": ("sample_timing", "jitter", 2.0e-5),
         "frequent_switches": ("engagement_play", "play", [0.004, 0.004])}


def test_realistic_world_is_operated_as_a_cobot_and_the_harsh_choices_are_named_scenarios():
    cal, op = load_worlds(SCENARIOS / "realistic.json")
    for w in (cal, op):
        e = w["effects"]
        assert e["payload"]["declared"] and 0.05 <= e["payload"]["mass_error"][0] <= e["payload"]["mass_error"][1] <= 0.10
        assert 0.01 <= e["payload"]["com_error"][0] <= e["payload"]["com_error"][1] <= 0.02
        assert e["payload"]["interval"][0] >= 15.0  # at most a few grasps and releases per minute
        assert 2.0e-6 <= e["sample_timing"]["jitter"] <= 5.0e-6
        assert 30.0 <= e["engagement_play"]["interval"][0] <= e["engagement_play"]["interval"][1] <= 120.0
        assert e["engagement_play"]["calibration"] and 2 * max(e["engagement_play"]["play"]) <= 1.0e-3
    for name, (effect, key, value) in HARSH.items():
        h_cal, h_op = load_worlds(SCENARIOS / f"{name}.json")
        assert h_op["effects"][effect][key] == value != op["effects"][effect][key]
        # everything else is the realistic world's
        for a, b in ((h_cal, cal), (h_op, op)):
            a = json.loads(json.dumps(a))
            a["effects"][effect] = b["effects"][effect]
            assert a == b, name
    f_cal, f_op = load_worlds(SCENARIOS / "frequent_switches.json")
    assert not f_op["effects"]["engagement_play"]["calibration"] and f_op["effects"]["engagement_play"]["interval"] == [4.0, 12.0]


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
    residuals = []
    for rec in ds.select("test_free"):
        assert rec.meta["session"] == "operation"
        assert rec.meta["world"]["effects"] == {"offset_drift": 1.0}
        residuals.append(rec.meta["world"]["zero_residual"])
    # the operation session was zeroed once, at its start: every test recording has the same residual offset
    assert residuals and all(r == residuals[0] for r in residuals)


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


def test_spring_nonlinearity_is_the_harmonic_drive_in_series():
    e = EFFECT_DEFAULTS["spring_nonlinearity"]
    assert 0.02 <= e["hardening"] <= 0.06
    fx = PlantEffects.from_config(with_effects(default_config(), {"spring_nonlinearity": 1.0}))
    table = np.asarray(default_config()["actuator"]["stiffness"])
    T = np.asarray(e["torque"])
    for level in range(4):
        K = table[:, level][:, None]
        for load, share in ((1e6, 1.0), (1.0, 0.5)):  # far beyond T: all of it; at T: half of it
            d = load * T[:, None] / K
            tau = fx.spring(d, np.zeros((4, 2, 1)), K)
            stiffening = tau / (K * d) - 1.0
            # the stiffest level stiffens by h, a softer one in proportion to its stiffness (a series pair)
            np.testing.assert_allclose(stiffening[:, 0], share * e["hardening"] * table[:, level] / table[:, -1],
                                       rtol=1e-9)
    # independently: the compliance of a spring K in series with a drive K_hd(tau) = 1 / (1/K1 - c(tau)) at the
    # stiffest level's large load, to first order in K / K_hd
    K = table[0, -1]
    k1 = K / e["hardening"]  # the drive whose K1-to-K3 change gives h
    d = 10 * T[0] / K
    tau = fx.spring(np.full((2, 1), d), np.zeros((4, 2, 1)), np.full((2, 1), K))[0, 0]
    u2 = (K * d / T[0]) ** 2
    series = 1.0 / (1.0 / K - u2 / (1 + u2) / k1)
    np.testing.assert_allclose(tau / d, series, rtol=3 * e["hardening"] ** 2)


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


def test_engagement_play_switches_levels_in_both_sessions():
    cfg = merge_config(with_effects(default_config(), {"engagement_play": 1.0}),
                       {"effects": {"engagement_play": {"interval": [2.0, 4.0]}}})  # a switch every 2-4 s
    for world in (cfg, operation_world(cfg)):  # calibration switches levels as operation does
        rec = _run(world, _hold(12.0), duration=12.0, levels=(3, 3))
        assert rec.meta["world"]["level_switches"] and set(np.unique(rec.stiffness_level)) > {3}
    # identification takes the calibration's stretches at its level, a margin after each switch back
    parts = level_stretches(rec, 3, margin_s=0.5, min_s=1.0)
    back = [int(round(t * 1e3)) for t, p in rec.meta["world"]["level_switches"] if p == [3, 3]]
    assert parts and all(np.all(p.stiffness_level == 3) for p in parts)
    starts = [p.meta["slice"][0] for p in parts if p.meta["slice"][0] > 0]
    assert starts and all(any(abs(s - b - 500) <= 1 for b in back) for s in starts)
    only_op = merge_config(cfg, {"effects": {"engagement_play": {"calibration": False}}})
    rec_cal = _run(only_op, _hold(12.0), duration=12.0, levels=(3, 3))
    assert np.all(rec_cal.stiffness_level == 3)  # the harsh scenario's calibration keeps the paper's constant level
    ep = EFFECT_DEFAULTS["engagement_play"]
    assert 2 * max(ep["play"]) <= 1.0e-3  # at most 1 mrad of play in all
    t = np.arange(-500, 30000) / 1e3
    fx = prepare_run_effects(operation_world(cfg), np.random.SeedSequence(1), t, 0.0, [10.0], 0.25)
    k = np.searchsorted(t, 10.0)
    np.testing.assert_allclose(fx.dead_band[k], ep["play"])  # the full play at the engagement ...
    assert np.all(fx.dead_band[np.searchsorted(t, 10.0 + ep["play_time"]) + 1] == 0.0)  # ... closed after play_time
    # the schedule: a switch away once per 30-120 s (uniform), each held 1-3 s and undone
    sched = level_switch_schedule(np.random.default_rng(0), 4, 36000.0, ep["interval"], ep["hold"])
    away = np.array([t for t, p in sched[1:] if p == (3, 3)])
    back = np.array([t for t, p in sched[1:] if p == (4, 4)])
    assert all(p in ((3, 3), (4, 4)) for _, p in sched) and away.size == back.size
    gaps = np.diff(away)
    assert gaps.min() >= 30.0 - 1e-3 and gaps.max() <= 120.0 + 1e-3
    np.testing.assert_allclose(gaps.mean(), 75.0, rtol=0.05)
    held = back - away
    assert held.min() >= 1.0 - 1e-3 and held.max() <= 3.0 + 1e-3


def test_the_reported_torque_follows_the_engaging_spring_through_a_switch():
    """At a level switch the torque report carries the spring's blended stiffness: no spike.

    Without contact and with the plant's springs at the data sheet's stiffness, the joint torque the spring
    transmits is what moves the link: ``M(q) q'' + C q' + g + tau_f,link`` of the true link state. The old
    report (the new level's stiffness at once) spiked by several N m at the switch; the report now stays
    within a few noise sigma of that torque.
    """
    nominal = nominal_arm()
    plant = true_arm().replace(stiffness_table=nominal.stiffness_table)  # a stiffness error is no spike
    cfg = _quiet(default_config())
    sched = [(0.0, (4, 4)), (1.0, (3, 3)), (2.0, (4, 4))]
    sc = Scenario("switch", 3.0, 5, levels=sched, reference=_hold(3.0), collisions=[], noise=False)
    rec = simulate([sc], plant=plant, nominal=nominal, config=cfg, n_workers=1)[0]
    fs = rec.fs
    q, dq = rec.q_true, rec.dq_true
    ddq = np.gradient(dq, 1.0 / fs, axis=0)
    link = np.array([plant.rnea(q[k], dq[k], ddq[k]) for k in range(rec.n_samples)]) + plant.link_friction.torque(dq)
    sigma = np.asarray(default_config()["sensors"]["tau_J_noise"])
    count = 2 * np.pi / default_config()["sensors"]["link_encoder_counts"]
    for t_s in (1.0, 2.0):
        win = slice(int((t_s - 0.05) * fs), int((t_s + 0.1) * fs))
        err = np.abs(rec.tau_J[win] - link[win]).max(axis=0)
        assert np.all(err < 3 * sigma + 2 * nominal.stiffness_table[:, -1] * count), (t_s, err)
        # what the report did when it took the new level's stiffness at once
        old = nominal.stiffness(rec.stiffness_level[win]) * (rec.theta[win] - rec.q[win])
        assert np.abs(old - link[win]).max(axis=0)[0] > 1.0
    # the report's stiffness is the data sheet's, blended as the spring's
    _, k_rep = stiffness_track(sched, nominal.stiffness_table, rec.t, nominal.switch_time)
    np.testing.assert_allclose(rec.tau_J, k_rep * (rec.theta - rec.q), atol=1e-12)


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


def test_offsets_are_rezeroed_at_the_session_start_and_drift_on_the_thermal_clock():
    e = EFFECT_DEFAULTS["offset_drift"]
    T = float(EFFECT_DEFAULTS["thermal_friction"]["time_constant"])
    base = _run(default_config(), _hold(1.0), duration=1.0)
    for start in (0.0, 3600.0):  # a cold session and a warm one, each zeroed at its own start
        cfg = merge_config(with_effects(default_config(), {"offset_drift": 1.0}), {"session": {"start": start}})
        for later in (0.0, T / 2, 2 * T):
            sc = Scenario("o", 1.0, 5, reference=_hold(1.0), collisions=[], noise=False, session_time=later,
                          session_seed=(7, 0))
            rec = simulate([sc], config=_quiet(cfg), n_workers=1)[0]
            res = np.asarray([rec.meta["world"]["zero_residual"][k] for k in ("tau_J", "tau_m")])
            w = thermal_state(start + later + rec.t[-1], T) - thermal_state(start, T)
            np.testing.assert_allclose((rec.tau_J - base.tau_J)[-1], res[0] + w * np.asarray(e["tau_J"]), atol=1e-12)
            np.testing.assert_allclose((rec.tau_m - base.tau_m)[-1], res[1] + w * np.asarray(e["tau_m"]), atol=1e-12)
            if later == 0.0:  # right after the zeroing only what the zeroing left: about 0.02 N m
                assert np.all(np.abs((rec.tau_J - base.tau_J)[0]) < 4 * e["zero_residual"])
    # one session, one zeroing: the same residual for every run of the session, another for another session
    t = np.arange(10) / 1e3
    cfg = with_effects(default_config(), {"offset_drift": 1.0})
    fx = [prepare_run_effects(cfg, np.random.SeedSequence(r), t, 0.0, [], 0.25, session_seed=np.random.SeedSequence(s))
          for r, s in ((1, 5), (2, 5), (1, 6))]
    assert np.array_equal(fx[0].zero_residual, fx[1].zero_residual)
    assert not np.array_equal(fx[0].zero_residual, fx[2].zero_residual)
    big = np.concatenate([prepare_run_effects(cfg, np.random.SeedSequence(1), t, 0.0, [], 0.25,
                                              session_seed=np.random.SeedSequence(s)).zero_residual.ravel()
                          for s in range(400)])
    np.testing.assert_allclose(big.std(), e["zero_residual"], rtol=0.1)
    # the offsets and the friction follow one thermal state
    both = with_effects(default_config(), {"offset_drift": 1.0, "thermal_friction": 1.0})
    ts = np.array([0.0, 300.0, 900.0, 5000.0])
    fx = prepare_run_effects(both, np.random.SeedSequence(1), ts, 0.0, [], 0.25)
    w_friction = (1.0 - fx.friction_factor[:, 0]) / EFFECT_DEFAULTS["thermal_friction"]["drop"]
    w_offset = (fx.offsets[0][:, 0] - fx.zero_residual[0, 0]) / e["tau_J"][0]
    np.testing.assert_allclose(w_offset, w_friction, atol=1e-12)
    np.testing.assert_allclose(offset_drift([1.0], np.array([0.0, T, 3 * T]), T)[:, 0],
                               [0.0, 1 - np.exp(-1), 1 - np.exp(-3)])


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
    loaded = plant.with_payload(Payload(m, (s, 0.0, 0.0)))
    q = np.random.default_rng(0).uniform(-2, 2, (50, 2))
    p0, p1 = tl.TwoLinkParams.from_model(plant), tl.TwoLinkParams.from_model(loaded)
    dg = tl.gravity(p1, q) - tl.gravity(p0, q)
    g = 9.81
    l1 = p0.link_lengths[0]
    q12 = q[:, 0] + q[:, 1]
    np.testing.assert_allclose(dg[:, 1], m * g * s * np.cos(q12), atol=1e-12)
    np.testing.assert_allclose(dg[:, 0], m * g * (l1 * np.cos(q[:, 0]) + s * np.cos(q12)), atol=1e-12)
    # and the simulated arm at rest, holding an undeclared payload, reports the extra torque
    cfg = merge_config(with_effects(default_config(), {"payload": 1.0}), {"effects": {"payload": {"declared": False}}})
    rec = _run(cfg, _hold(3.0))
    base = _run(default_config(), _hold(3.0))
    (ev,) = rec.meta["world"]["payload_events"]  # one mass from the start, declared as none
    assert ev["event"] == "start" and ev["declared"]["mass"] == 0.0 and np.all(rec.payload_mass == 0.0)
    mass, d = ev["true"]["mass"], ev["true"]["com"][0]
    assert np.all(rec.payload_mass_true == mass) and np.all(rec.payload_com_true[:, 0] == d)
    qe = rec.q_true[-1]
    extra = mass * g * d * np.cos(qe.sum())
    k_ratio = nominal_arm().stiffness(np.array([4, 4]))[1] / true_arm().stiffness(np.array([4, 4]))[1]
    count = 2 * np.pi / default_config()["sensors"]["link_encoder_counts"]
    k2 = nominal_arm().stiffness(np.array([4, 4]))[1]
    np.testing.assert_allclose(rec.tau_J[-1, 1] - base.tau_J[-1, 1], extra * k_ratio, atol=2 * k2 * count)
    assert abs(extra) > 20 * k2 * count  # a payload well above the encoders' resolution


def test_declared_payloads_change_only_at_grasps_and_releases_at_rest():
    cfg = with_effects(default_config(), {"payload": 1.0})
    pl = EFFECT_DEFAULTS["payload"]
    fs = 1000.0
    t = np.arange(-500, 600_001) / fs
    rest = (np.arange(t.size) % 4000) >= 3700  # the reference rests 0.3 s every 4 s
    errs, gaps, n_events = [], [], 0
    for seed in range(20):
        sched = payload_schedule(np.random.default_rng(seed), cfg, t, 600.0, 0.25, rest)
        times = np.asarray(sched.times[1:])
        n_events += times.size
        gaps += np.diff(times).tolist()
        k = np.searchsorted(t, times)
        assert np.all(rest[k]) and np.all(times < 600.0 - 0.5)  # at the motion's rests, in the recording
        runs = rest_runs(rest, 20)
        mids = {t[(a + b - 1) // 2] for a, b in runs}
        assert set(times.tolist()) <= mids  # in the middle of a rest
        for kind, true, decl in zip(sched.kinds, sched.true, sched.declared):
            if kind == "release" or true.mass == 0.0:
                assert decl == Payload(0.0) and true == Payload(0.0)
                continue
            assert 0.0 <= true.mass <= pl["mass"][1] and 0.5 * 0.25 <= true.com[0] <= 0.25
            errs.append((abs(decl.mass / true.mass - 1.0), np.linalg.norm(np.subtract(decl.com, true.com))))
        assert all(a != b for a, b in zip(sched.kinds[1:], sched.kinds[2:]))  # grasp and release alternate
        m, c, mt, ct = sched.arrays(t)
        changes = np.flatnonzero((m[1:] != m[:-1]) | (mt[1:] != mt[:-1])) + 1
        assert set(changes.tolist()) <= set(k.tolist())  # piecewise constant between the logged events
    errs = np.array(errs)
    assert errs[:, 0].min() >= 0.05 - 1e-12 and errs[:, 0].max() <= 0.10 + 1e-12
    assert errs[:, 1].min() >= 0.01 - 1e-12 and errs[:, 1].max() <= 0.02 + 1e-12
    # about one event per 20-60 s: at most a few per minute (an event waits for the next rest, up to 4 s)
    assert min(gaps) >= 20.0 - 1e-9 and 36.0 < np.mean(gaps) < 48.0
    assert n_events > 200


def test_a_simulated_recording_carries_its_declared_and_true_payload():
    cfg = merge_config(operation_world(with_effects(default_config(), {"payload": 1.0})),
                       {"effects": {"payload": {"interval": [2.0, 3.0], "held": 1.0}}})
    sc = Scenario("p", 8.0, 11, collisions=[], noise=False)
    rec = simulate([sc], config=_quiet(cfg), n_workers=1)[0]
    ev = rec.meta["world"]["payload_events"]
    assert len(ev) >= 3 and ev[1]["event"] == "release"
    for e0, e1 in zip(ev, ev[1:] + [None]):
        a = 0 if e0["t"] is None else int(np.searchsorted(rec.t, e0["t"]))
        b = rec.n_samples if e1 is None else int(np.searchsorted(rec.t, e1["t"]))
        assert np.all(rec.payload_mass[a:b] == e0["declared"]["mass"])
        assert np.all(rec.payload_com[a:b] == e0["declared"]["com"])
        assert np.all(rec.payload_mass_true[a:b] == e0["true"]["mass"])
        assert np.all(rec.payload_com_true[a:b] == e0["true"]["com"])
        if e0["t"] is not None:
            assert np.all(rec.dq_ref[a] == 0.0) and np.all(rec.dq_ref[a - 1] == 0.0)  # grasped and released at rest


def test_cable_torque_at_rest_and_its_hysteresis():
    e = EFFECT_DEFAULTS["cable_torque"]
    rec = _run(with_effects(default_config(), {"cable_torque": 1.0}), _hold(3.0))
    base = _run(default_config(), _hold(3.0))
    r = rec.q_true[-1] - np.asarray(e["rest"])
    cable = -(np.asarray(e["stiffness"]) * r + np.asarray(e["amplitude"]) * np.sin(2 * r))
    k_ratio = nominal_arm().stiffness(np.array([4, 4])) / true_arm().stiffness(np.array([4, 4]))
    # link statics: the spring carries gravity minus the cable's torque (at rest its hysteresis holds nothing)
    count = 2 * np.pi / default_config()["sensors"]["link_encoder_counts"]
    k_nom = nominal_arm().stiffness(np.array([4, 4]))
    np.testing.assert_allclose(rec.tau_J[-1] - base.tau_J[-1], -cable * k_ratio, atol=2 * k_nom.max() * count)
    # over joint 2's whole range, moving either way: at most 0.2 N m, about 20 % of it hysteretic
    fx = PlantEffects.from_config(with_effects(default_config(), {"cable_torque": 1.0}))
    q = np.linspace(-np.pi, np.pi, 2001)
    Q = np.stack([np.full_like(q, 1.5708), q])
    up, down = fx.link_torque(Q, np.full_like(Q, 1.0)), fx.link_torque(Q, np.full_like(Q, -1.0))
    peak = max(np.abs(up[1]).max(), np.abs(down[1]).max())
    assert peak <= 0.2 + 1e-9
    np.testing.assert_allclose(0.5 * (down[1] - up[1]), e["friction"][1], rtol=1e-6)  # the loop's half-height
    np.testing.assert_allclose(e["friction"][1] / peak, 0.2, atol=0.03)
