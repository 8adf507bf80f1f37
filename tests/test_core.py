"""Core types: ArmModel, Friction, Recording files, configuration."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from vsadyn import (
    ArmModel,
    ConfigError,
    DataFileError,
    DimensionError,
    Friction,
    NonFiniteError,
    Recording,
    SignalError,
    StiffnessLevelError,
    TimeAxisError,
)
from vsadyn.sim import default_config, load_scenario, merge_config, nominal_arm, true_arm

RTOL = 1e-12


def _rec(n=50, nj=2, seed=0, **kw):
    rng = np.random.default_rng(seed)
    base = dict(
        t=np.arange(n) / 1000.0,
        q=rng.normal(size=(n, nj)),
        dq=rng.normal(size=(n, nj)),
        tau_J=rng.normal(size=(n, nj)),
        stiffness_level=np.full((n, nj), 4, dtype=np.int8),
        label=(np.arange(n) % 20 > 14).astype(np.int8),
        meta={"name": "unit"},
    )
    base.update(kw)
    return Recording(**base)


def test_true_plant_differs_from_nominal_by_the_stated_amounts():
    cfg = default_config()
    nom, true = nominal_arm(cfg), true_arm(cfg)
    dev = cfg["plant_deviation"]
    for j in range(2):
        assert true.pin_model.inertias[j + 1].mass == pytest.approx(
            nom.pin_model.inertias[j + 1].mass * (1 + dev["mass"][j]), rel=RTOL
        )
    np.testing.assert_allclose(
        true.stiffness_table, nom.stiffness_table * (1 + np.array(dev["stiffness"]))[:, None], rtol=RTOL
    )
    np.testing.assert_allclose(true.motor_friction.coulomb, nom.motor_friction.coulomb * (1 + np.array(dev["motor_coulomb"])))


def test_model_json_round_trip_keeps_dynamics(tmp_path):
    true = true_arm()
    path = true.save_json(tmp_path / "m.json")
    back = ArmModel.load_json(path)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, dq, ddq = rng.normal(size=(3, 2))
        np.testing.assert_allclose(back.rnea(q, dq, ddq), true.rnea(q, dq, ddq), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.stiffness_table, true.stiffness_table)
    assert back.name == "true"


def test_inertial_parameters_round_trip_and_gravity_is_planar():
    m = nominal_arm()
    pi = m.inertial_parameters()
    m2 = m.with_inertial_parameters(pi * 1.1)
    q = np.array([0.3, -0.4])
    np.testing.assert_allclose(m2.gravity(q), 1.1 * m.gravity(q), rtol=1e-12)
    # arm straight out horizontally: gravity torque of joint 0 = g * sum(m_i * x_i)
    g = m.gravity(np.zeros(2))
    ms = [m.pin_model.inertias[j].mass for j in (1, 2)]
    cs = [m.pin_model.inertias[j].lever[0] for j in (1, 2)]
    expected0 = 9.81 * (ms[0] * cs[0] + ms[1] * (0.30 + cs[1]))
    assert g[0] == pytest.approx(expected0, rel=1e-12)


def test_friction_formula_matches_hand_computation():
    f = Friction.from_dict(
        {"coulomb": [0.4, 0.2], "viscous": [0.3, 0.1], "stribeck": [0.2, 0.0], "v_stribeck": [0.1, 0.1], "v_smooth": [0.01, 0.01]},
        2,
    )
    v = np.array([0.05, -1.0])
    expected = np.array(
        [
            (0.4 + 0.2 * np.exp(-(0.05 / 0.1) ** 2)) * np.tanh(0.05 / 0.01) + 0.3 * 0.05,
            0.2 * np.tanh(-1.0 / 0.01) - 0.1,
        ]
    )
    np.testing.assert_allclose(f.torque(v), expected, rtol=1e-14)
    np.testing.assert_allclose(f.torque(-v), -expected, rtol=1e-14)


@pytest.mark.parametrize(
    "levels, exc, match",
    [
        (np.array([0, 4]), StiffnessLevelError, r"expected integer levels 1\.\.4, got \[0\]"),
        (np.array([5, 4]), StiffnessLevelError, r"got \[5\]"),
        (np.array([4, 4, 4]), DimensionError, r"expected shape \(\.\.\., 2\)"),
        (np.array([2.5, 4.0]), StiffnessLevelError, "integer levels"),
    ],
)
def test_stiffness_bad_levels(levels, exc, match):
    with pytest.raises(exc, match=match):
        nominal_arm().stiffness(levels)


def test_stiffness_lookup():
    m = nominal_arm()
    np.testing.assert_array_equal(m.stiffness(np.array([[1, 4], [3, 2]])), [[60.0, 400.0], [300.0, 95.0]])


def test_recording_round_trip_is_exact(tmp_path):
    r = _rec(extras={"tau_dyn": np.ones((50, 2))}, meta={"name": "x", "seed": 1})
    p = r.save(tmp_path / "r.npz")
    back = Recording.load(p)
    for name in ("t", "q", "dq", "tau_J", "stiffness_level", "label"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    np.testing.assert_array_equal(back.extras["tau_dyn"], 1.0)
    assert back.meta == {"name": "x", "seed": 1}
    assert back.n_events == r.n_events == 2
    s = back.sample(7)
    np.testing.assert_array_equal(s.tau_J, r.tau_J[7])
    assert s.theta is None


@pytest.mark.parametrize(
    "change, exc, match",
    [
        ({"q": np.zeros((50, 3)), "dq": np.zeros((50, 3))}, DimensionError, r"tau_J: expected shape \(50, 3\), got \(50, 2\)"),
        ({"dq": np.zeros((49, 2))}, DimensionError, r"dq: expected shape \(50, 2\), got \(49, 2\)"),
        ({"tau_J": np.full((50, 2), np.nan)}, NonFiniteError, r"tau_J: expected finite values, got nan at sample 0"),
        ({"t": np.r_[np.arange(25), np.arange(25)] / 1e3}, TimeAxisError, "strictly increasing"),
        ({"stiffness_level": np.full((50, 2), 7)}, StiffnessLevelError, r"expected integer levels 1\.\.4, got \[7\]"),
        ({"label": np.full(50, 2)}, SignalError, "0 or 1"),
    ],
)
def test_recording_bad_input_table(change, exc, match):
    with pytest.raises(exc, match=match):
        _rec(**change)


def test_truncated_and_foreign_files_are_refused(tmp_path):
    p = _rec().save(tmp_path / "r.npz")
    blob = p.read_bytes()
    (tmp_path / "cut.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(DataFileError, match="truncated or corrupted"):
        Recording.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(DataFileError, match="no header"):
        Recording.load(tmp_path / "foreign.npz")
    with pytest.raises(DataFileError, match="no such recording"):
        Recording.load(tmp_path / "missing.npz")


def test_scenario_overrides_and_unknown_keys(tmp_path):
    p = tmp_path / "s.json"
    p.write_text(json.dumps({"actuator": {"rotor_inertia": [0.1, 0.05]}}))
    cfg = load_scenario(p)
    assert cfg["actuator"]["rotor_inertia"] == [0.1, 0.05]
    assert cfg["actuator"]["stiffness"] == default_config()["actuator"]["stiffness"]
    with pytest.raises(ConfigError, match="unknown config key 'actuator.rotor_inertai'"):
        merge_config(default_config(), {"actuator": {"rotor_inertai": 1}})
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not a complete JSON scenario file"):
        load_scenario(p)


def test_shipped_scenarios_load_and_change_the_data():
    from pathlib import Path

    import vsadyn.sim.contact
    from vsadyn.sim.config import config_hash

    files = sorted((Path(__file__).resolve().parents[1] / "studies" / "scenarios").glob("*.json"))
    assert files, "expected the shipped scenario files under studies/scenarios"
    from vsadyn.sim import load_worlds

    for f in files:  # every file but the ideal world changes a world (one world, or calibration and operation)
        worlds = load_worlds(f)
        changed = {config_hash(w) for w in worlds} != {config_hash(default_config())}
        assert changed == (f.name != "ideal.json"), f.name
    names = [f.name for f in files]
    firm = load_scenario(files[names.index("firm_hits.json")])
    fewer = load_scenario(files[names.index("light_10pct.json")])
    assert firm["collision"]["light_fraction"] == 0.0
    assert fewer["collision"]["light_fraction"] == 0.1
    # the share of light touches among the sampled events is the configured one (binomial, 4 sd), and a
    # firm-hits recording has none: every event peaks within the hit range
    for c in (firm, fewer, default_config()):
        col = c["collision"]
        ev = vsadyn.sim.contact.sample_collisions(np.random.default_rng(3), 3000.0, (0, 1), (0.3, 0.25), col)
        assert len(ev) > 500
        light = np.array([e.peak < col["force"][0] for e in ev])
        share, p = light.mean(), col["light_fraction"]
        assert abs(share - p) <= 4.0 * np.sqrt(p * (1.0 - p) / len(ev)) + 1e-12, (share, p)
        if p > 0:
            assert light.any() and min(e.peak for e in ev) >= col["light_force"][0]


def test_pinocchio_sample_manipulator_wraps_in_armmodel():
    pm = pin.buildSampleModelManipulator()
    nj = pm.nv
    arm = ArmModel(
        pin_model=pm,
        rotor_inertia=np.zeros(nj),
        stiffness_table=np.ones((nj, 4)),
        motor_friction=Friction.zero(nj),
        link_friction=Friction.zero(nj),
        name="sample",
    )
    q = pin.neutral(pm)
    assert arm.mass_matrix(q).shape == (nj, nj)
    np.testing.assert_allclose(arm.mass_matrix(q), arm.mass_matrix(q).T)
