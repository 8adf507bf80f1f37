"""The safety loop: body contact, reactions in the loop, branching, and the safety study's command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vsadyn import ConfigError, DimensionError
from vsadyn.metrics import (
    RESET_S,
    alarm_starts,
    cf_samples,
    filtered_runs,
    reset_samples,
    runs_from_decision,
)
from vsadyn.sim import nominal_arm
from vsadyn.sim.body import ISO_TS_15066, BodyRegion, body_region
from vsadyn.sim.impact import ImpactSimulator, safety_config, sample_impacts
from vsadyn.sim.reactions import REACTIONS, parse_reaction

#: short impacts for the physics checks (the study's are longer)
SHORT = {"impact": {"approach": 0.3, "after": 0.25, "motion": 6.0}}
SHORT_CFG = {"sim": {"warmup": 0.2}}


@pytest.fixture(scope="module")
def impacts():
    return sample_impacts(5, 3, SHORT_CFG, SHORT)


@pytest.fixture(scope="module")
def detector(impacts):
    """A momentum observer with a constant threshold fitted on the impacts' motion without a body."""
    from observers import MomentumObserverDetector

    free = ImpactSimulator(impacts, 4, None, config=SHORT_CFG, safety=SHORT)
    return MomentumObserverDetector(nominal_arm(), threshold="constant").fit(free.recordings(free.run()))


@pytest.fixture(scope="module")
def clamped(impacts):
    sim = ImpactSimulator(impacts, 4, body_region("hand", "clamped"), config=SHORT_CFG, safety=SHORT)
    return sim, sim.run(save_states=True)


def test_body_alone_has_its_natural_frequency():
    for name in ("hand", "chest"):
        reg = body_region(name, alpha=0.0)
        w = np.sqrt(ISO_TS_15066[name]["stiffness"] / ISO_TS_15066[name]["mass"])
        assert reg.natural_frequency == pytest.approx(w)
        t, x = reg.free_vibration(1e-3, 0.0, duration=6 * np.pi / w, rate=200 * w / (2 * np.pi))
        assert np.max(np.abs(x - 1e-3 * np.cos(w * t))) < 1e-8  # the analytic solution
        up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))  # upward zero crossings, interpolated
        tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
        assert np.diff(tc).mean() == pytest.approx(2 * np.pi / w, rel=1e-6)
    # Hunt-Crossley damping: no force at first touch whatever the speed, and it dissipates
    reg = body_region("lower_arm", alpha=0.3)
    assert reg.force(0.0, 2.0) == 0.0 and reg.force(-1e-3, 2.0) == 0.0
    assert reg.force(1e-3, 0.5) == pytest.approx(40_000.0 * 1e-3 * (1 + 1.5 * 0.3 * 0.5))
    assert reg.force(1e-3, -10.0) == 0.0  # the skin never pulls
    w, v0 = reg.natural_frequency, 0.5
    t, x = reg.free_vibration(0.0, v0, duration=2 * np.pi / w, rate=400 * w / (2 * np.pi), bilateral=False)
    out = x[t > 1.5 * np.pi / w]  # off the surface: moving away at the rebound speed
    v_out = -np.diff(out).mean() * (t[1] - t[0]) ** -1
    assert out.max() < 0 and v_out == pytest.approx((1 - reg.alpha * v0) * v0, rel=0.03)  # Hunt-Crossley's e


def test_body_regions_and_reactions_refuse_bad_input():
    with pytest.raises(ConfigError, match="expected one of"):
        body_region("elbow")
    with pytest.raises(ConfigError, match="contact"):
        body_region("hand", "glancing")
    with pytest.raises(ConfigError, match="alpha"):
        BodyRegion("x", 1.0, 1.0, -0.1, 1.0)
    assert body_region("hand", "clamped").permissible_N == 140.0
    assert body_region("hand", "transient").permissible_N == 280.0
    for name in REACTIONS:
        assert parse_reaction(name).name == name
    for bad in ("none+stop", "stop+reflex", "halt", "", "stop+stop"):
        with pytest.raises(ConfigError, match="reaction"):
            parse_reaction(bad)
    with pytest.raises(ConfigError, match="unknown config key"):
        safety_config({"impact": {"speed": 1.0}})
    with pytest.raises(ConfigError, match="level"):
        ImpactSimulator(sample_impacts(0, 1, SHORT_CFG, SHORT), 5, None, config=SHORT_CFG, safety=SHORT)


def test_impacts_are_seeded_and_hit_at_their_instant(impacts, clamped):
    again = sample_impacts(5, 3, SHORT_CFG, SHORT)
    assert [s.describe() for s in again] == [s.describe() for s in impacts]
    assert all(np.array_equal(a.q_r, b.q_r) for a, b in zip(again, impacts))
    assert [s.describe() for s in sample_impacts(6, 3, SHORT_CFG, SHORT)] != [s.describe() for s in impacts]
    assert all(s.speed >= safety_config(SHORT)["impact"]["min_speed"] for s in impacts)
    sim, ol = clamped
    k_c = np.array([s.k_contact for s in impacts])
    # the body stands where the reference puts the point at the contact instant: the arm, tracking it at
    # level 4, touches within a few milliseconds of it, and nothing touches before
    assert np.all(np.abs(ol.contact_start - k_c) <= 10)
    assert all(np.all(ol.force[:k, j] == 0) for j, k in enumerate(ol.contact_start))
    assert np.all(ol.force_peak.max(axis=0) > 5.0)
    rec = sim.recordings(ol)[0]
    assert rec.n_samples == sim.N - sim.n_w and rec.n_events >= 1
    # the true external torque is the body's force through the contact Jacobian (nonzero only in contact)
    on = rec.contact_force > 0
    assert np.all(rec.tau_ext[~on] == 0) and np.all(np.abs(rec.tau_ext[on]).max(axis=1) > 0)


def test_reaction_none_in_the_loop_equals_the_open_loop(impacts, detector, clamped):
    sim, ol = clamped
    inl = sim.run(reactions="none", streams=[detector.stream() for _ in impacts])
    assert np.all(inl.alarm >= 0)  # the detector did raise its alarm ...
    for name in ("force", "force_peak", "tau_m", "q", "theta", "dq", "body_energy"):
        assert np.array_equal(getattr(inl, name), getattr(ol, name)), name  # ... and nothing changed, bit for bit


def _evaluation_alarm(decision, fs, cf_ms, reset_s, armed_from):
    """The first alarm of the evaluation (`vsadyn.metrics.alarm_starts`) that starts at ``armed_from`` or later."""
    starts = alarm_starts(*filtered_runs(*runs_from_decision(decision), cf_samples(cf_ms, fs), "causal"),
                          reset_samples(reset_s, fs))
    after = starts[starts >= armed_from]
    return int(after[0]) if after.size else -1


def test_branching_from_the_saved_state_equals_the_in_loop_run(impacts, detector, clamped):
    sim, ol = clamped
    recs = sim.recordings(ol)
    alarms = []
    for j, rec in enumerate(recs):  # the detector's batch decisions on the open-loop recording
        k = _evaluation_alarm(detector.predict(rec), sim.fs, 0.0, RESET_S, ol.contact_start[j] - sim.n_w)
        alarms.append(k + sim.n_w)
    alarms = np.asarray(alarms)
    got, _ = sim.first_alarms(ol, [detector.predict(rec) for rec in recs])
    assert np.array_equal(got, alarms)
    for reaction in ("stop", "soften+stop", "zero_g"):
        inl = sim.run(reactions=reaction, streams=[detector.stream() for _ in impacts])
        assert np.array_equal(inl.alarm, alarms)
        br = sim.run(src=range(len(impacts)), reactions=reaction, react_at=alarms + sim.latency_n, branch=ol)
        for name in ("force", "force_peak", "tau_m", "q", "theta", "body_energy"):
            assert np.array_equal(getattr(br, name), getattr(inl, name)), (reaction, name)
        assert not np.array_equal(inl.tau_m, ol.tau_m)  # the reaction did act


def test_the_in_loop_alarm_is_the_evaluations_first_alarm_start_after_the_contact(replay, impacts, detector, clamped):
    """A false alarm just before the contact, still held, does not detect it: the first alarm that starts at
    or after the contact does (the evaluation's rule), in the loop, in `first_alarms` and in the branch."""
    sim, ol = clamped
    cf_ms, reset_s = 3.0, 0.1
    recs = sim.recordings(ol)
    decisions = []
    for j, rec in enumerate(recs):
        dec = np.asarray(detector.predict(rec), dtype=bool).copy()
        c = int(ol.contact_start[j]) - sim.n_w
        dec[:c] = False
        dec[c - 60:c - 30] = True  # a false alarm 60 ms before the contact, held 100 ms
        dec[c + 5:c + 150] = True  # and a detector that is on from 5 ms after the contact
        decisions.append(dec)
    want = np.array([_evaluation_alarm(d, sim.fs, cf_ms, reset_s, int(ol.contact_start[j]) - sim.n_w) + sim.n_w
                     for j, d in enumerate(decisions)])
    n = cf_samples(cf_ms, sim.fs)
    hold_end = ol.contact_start - 60 + (n - 1) + reset_samples(reset_s, sim.fs)
    assert np.array_equal(want, hold_end)  # the first alarm after the false one's hold, not the first positive
    got, before = sim.first_alarms(ol, decisions, cf_ms=cf_ms, reset_s=reset_s)
    assert np.array_equal(got, want) and np.all(before)
    inl = sim.run(reactions="stop", streams=[replay(d) for d in decisions], cf_ms=cf_ms, reset_s=reset_s)
    assert np.array_equal(inl.alarm, want) and np.array_equal(inl.react_at, want + sim.latency_n)
    br = sim.run(src=range(len(impacts)), reactions="stop", react_at=want + sim.latency_n, branch=ol)
    for name in ("force", "force_peak", "tau_m", "q", "theta", "body_energy"):
        assert np.array_equal(getattr(br, name), getattr(inl, name)), name
    with pytest.raises(ConfigError, match="reset_s: expected a positive duration"):
        sim.run(streams=[replay(d) for d in decisions], reset_s=0.0)
    with pytest.raises(DimensionError, match=r"decisions: expected one per run \(3\), got 1"):
        sim.first_alarms(ol, decisions[:1])
    with pytest.raises(DimensionError, match=r"decisions\[0\]: expected shape"):
        sim.first_alarms(ol, [d[:-1] for d in decisions])


def test_no_reaction_acts_before_the_alarm_plus_latency(impacts, detector, clamped):
    sim, ol = clamped
    assert sim.latency_n == 2  # 2 ms at 1 kHz
    for reaction in ("stop", "soften", "reflex", "zero_g", "soften+stop"):
        dirs = np.ones((len(impacts), 2))
        inl = sim.run(reactions=reaction, streams=[detector.stream() for _ in impacts],
                      directions=dirs) if reaction != "reflex" else None
        k_r = inl.react_at if inl is not None else ol.contact_start + 3
        run = inl if inl is not None else sim.run(reactions=reaction, react_at=k_r, directions=dirs)
        for j in range(len(impacts)):
            k = int(k_r[j])
            if inl is not None:
                assert k == inl.alarm[j] + sim.latency_n
            assert np.array_equal(run.tau_m[:k, :, j], ol.tau_m[:k, :, j]), reaction
            assert np.array_equal(run.levels[:k, :, j], ol.levels[:k, :, j])
            if parse_reaction(reaction).soften:
                assert np.all(run.levels[k:, :, j] == 1)
            assert not np.array_equal(run.tau_m[k:k + 5, :, j], ol.tau_m[k:k + 5, :, j]), reaction


@pytest.mark.parametrize("contact", ["transient", "clamped"])
def test_energy_of_robot_and_body_closes_without_damping(contact):
    """Friction off, the body undamped: robot + body energy changes only by the motor's work."""
    safety = {"impact": {"approach": 0.04, "after": 0.06, "motion": 6.0, "rate": 80000.0}}
    cfg = {"sim": {"warmup": 0.05}}
    imp = sample_impacts(2, 2, cfg, safety)
    sim = ImpactSimulator(imp, 4, body_region("hand", contact, alpha=0.0), config=cfg, safety=safety,
                          friction=False)
    r = sim.run(energy=True)
    balance = r.energy - r.motor_work
    exchanged = r.body_energy.max(axis=0)
    assert np.all(exchanged > 1e-3)  # a real impact: millijoules into the body
    drift = np.abs(balance - balance[0]).max(axis=0)
    assert np.all(drift <= 1e-6 * exchanged), drift / exchanged


def test_switching_to_level_1_during_contact_is_stable(impacts):
    sim = ImpactSimulator(impacts, 4, body_region("chest", "clamped"), config=SHORT_CFG, safety=SHORT)
    ol = sim.run()
    k_r = ol.contact_start + 5
    for reaction in ("soften", "soften+stop"):
        soft = sim.run(reactions=reaction, react_at=k_r)
        assert np.all(np.isfinite(soft.q)) and np.all(np.isfinite(soft.theta)) and np.all(np.isfinite(soft.force))
        for j in range(len(impacts)):
            k = int(k_r[j])
            assert np.all(soft.levels[k:, :, j] == 1)
            # the spring's stiffness blends in 20 ms; the deflection stays bounded
            assert np.abs(soft.theta[k:, :, j] - soft.q[k:, :, j]).max() < 0.2
            late = slice(k + 100, None)
            if reaction == "soften":  # the motion goes on against the body: nothing blows up
                assert np.abs(soft.dq[late, :, j]).max() < 10.0 and soft.force[late, j].max() < 500.0
            else:  # held on the soft spring: the body is pushed less and the oscillation decays
                assert soft.force[late, j].max() <= ol.force[late, j].max()
                assert np.abs(soft.dq[-50:, :, j]).max() < np.abs(soft.dq[k + 20:k + 70, :, j]).max()
    # free motion at level 1: the level-1 gains track the reference
    free = ImpactSimulator(impacts, 1, None, config=SHORT_CFG, safety=SHORT).run()
    err = np.abs(free.q - np.stack([s.q_r[:-1] for s in impacts], -1))
    assert err[sim.n_w:].max() < 0.1


def test_safety_study_quick_command(tmp_path, capsys, sim_data):
    from studies import safety

    out = tmp_path / "s"
    res = safety.run(["--quick", "--out", str(out), "--impacts", "2", "--levels", "4", "1", "--regions", "hand",
                      "--contacts", "clamped", "--detectors", "MOB-dyn", "--reactions", "stop", "soften",
                      "--no-progress", "--data", str(sim_data)])
    js = json.loads((out / "results.json").read_text())
    assert js["rows"] == json.loads(json.dumps(res["rows"]))
    need = {"detector", "reaction", "level", "region", "peak_force_N", "exceeded_share"}
    assert all(need <= set(r) for r in js["rows"])
    keys = {(r["detector"], r["reaction"], r["level"], r["region"], r["contact"]) for r in js["rows"]}
    assert keys == {(d, rx, lv, "hand", "clamped") for d in ("Oracle", "MOB-dyn")
                    for rx in ("none", "stop", "soften") for lv in (1, 4)}
    rows = {(r["detector"], r["reaction"], r["level"]): r for r in js["rows"]}
    for lv in (1, 4):  # without a reaction every detector's row is the open loop's
        assert rows[("Oracle", "none", lv)]["peak_force_N"] == rows[("MOB-dyn", "none", lv)]["peak_force_N"]
        assert rows[("Oracle", "stop", lv)]["DD_mean_ms"] == 0.0
    assert {s["level"] for s in js["sensitivity"]} == {1, 4}
    md = (out / "results.md").read_text()
    assert "a millisecond of detection delay costs" in md and "Share of impacts below the permissible force" in md
    assert (out / "figures" / "peak_vs_delay.png").stat().st_size > 10_000
    assert (out / "figures" / "force_traces.png").stat().st_size > 10_000
    # cells (a fit per detector, the impacts per level): two local processes give the same rows
    two = safety.run(["--quick", "--out", str(tmp_path / "two"), "--impacts", "2", "--levels", "4", "1",
                      "--regions", "hand", "--contacts", "clamped", "--detectors", "MOB-dyn", "--reactions", "stop",
                      "soften", "--no-progress", "--data", str(sim_data), "--workers", "2"])
    assert two["rows"] == res["rows"] and two["sensitivity"] == res["sensitivity"]
    # the second run read its fits from the fit cache (DATA/fitted), and its report says so
    assert two["detectors"]["MOB-dyn"]["from_cache"]
    assert "fit cache (studies.fitcache): MOB-dyn" in (tmp_path / "two" / "results.md").read_text()


@pytest.mark.parametrize("argv, msg", [
    (["--regions", "elbow"], "--regions"),
    (["--reactions", "stop+reflex"], "--reactions"),
    (["--detectors", "Oracle"], "--detectors"),
    (["--levels", "5"], "--levels"),
    (["--latency-ms", "0.5"], "--latency-ms"),
    (["--reset-s", "0"], "--reset-s: expected a positive reset time"),
])
def test_safety_study_refuses_bad_options(argv, msg, capsys, tmp_path):
    from studies import safety

    assert safety.main(argv + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error:") and msg in err[-1]
