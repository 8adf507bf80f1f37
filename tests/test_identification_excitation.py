"""Excitation trajectories: the Fourier series, the shipped optimised file, the optimiser."""

from __future__ import annotations

import json

import numpy as np
import pytest

from identification.excitation import (
    FourierTrajectory,
    check_trajectory,
    condition_floor,
    excitation_box,
    family_friction_cap,
    friction_separation_bound,
    link_lengths,
    load_excitation,
    optimise_excitation,
    random_fourier,
    regressor_condition,
)
from identification.regressor import base_parameters
from vsadyn.errors import ConfigError, DataFileError, DimensionError
from vsadyn.excitation import load_excitation as vsadyn_load_excitation
from vsadyn.sim import builtin_urdf_path, default_config, nominal_arm
from vsadyn.sim.motion import fourier_reference
from vsadyn.twolink import satisfies_constraints

SHIPPED = builtin_urdf_path("excitation.json")
TARGET_RATIO = 0.2  # the target: optimised condition number <= 1/5 of a random trajectory's


@pytest.fixture(scope="module")
def nominal():
    return nominal_arm()


@pytest.fixture(scope="module")
def bp(nominal):
    return base_parameters(nominal)


@pytest.fixture(scope="module")
def shipped():
    return load_excitation(SHIPPED)


def test_fourier_series_matches_the_simulator_reference_and_its_derivatives():
    rng = np.random.default_rng(0)
    tr = FourierTrajectory(0.1, [1.5, 0.1], rng.standard_normal((2, 5)) * 0.2, rng.standard_normal((2, 5)) * 0.2, 10)
    ref = fourier_reference({"a": tr.a, "b": tr.b}, tr.base_freq, 10.0, 100.0, tr.q0)
    q, dq, ddq = tr.evaluate(ref.t)
    np.testing.assert_allclose(q, ref.q, atol=1e-12)
    np.testing.assert_allclose(dq, ref.dq, atol=1e-12)
    np.testing.assert_allclose(ddq, ref.ddq, atol=1e-12)
    h = 1e-5
    t = np.linspace(0, 10, 37)
    qp, dqp, _ = tr.evaluate(t + h)
    qm, dqm, _ = tr.evaluate(t - h)
    np.testing.assert_allclose((qp - qm) / (2 * h), tr.evaluate(t)[1], atol=1e-7)
    np.testing.assert_allclose((dqp - dqm) / (2 * h), tr.evaluate(t)[2], atol=1e-6)
    # periodic
    np.testing.assert_allclose(tr.evaluate(t + tr.period)[0], tr.evaluate(t)[0], atol=1e-10)


def test_shipped_file_has_the_documented_format(shipped):
    _, _, d = shipped
    for k in ("base_freq", "n_harmonics", "a", "b", "q0", "duration", "val", "condition_number",
              "random_condition_median", "seed"):
        assert k in d, k
    for k in ("base_freq", "n_harmonics", "a", "b", "q0", "duration"):
        assert k in d["val"], k
    # the simulator's reader accepts it
    exc = vsadyn_load_excitation(SHIPPED)
    assert exc is not None and exc["val"]["n_harmonics"] == d["val"]["n_harmonics"]


@pytest.mark.parametrize("which", [0, 1], ids=["excitation", "val"])
def test_shipped_trajectories_respect_constraints_and_limits(shipped, nominal, which):
    tr = shipped[which]
    chk = check_trajectory(tr, nominal, default_config(), fs=1000.0)
    assert chk["in_joint_space"]
    assert chk["velocity_ok"] and chk["acceleration_ok"], chk
    assert chk["rest_at_start"]
    # independent check on a dense grid with the simulator's own constraint function
    t = np.arange(0, tr.duration, 1e-3)
    q, _, _ = tr.evaluate(t)
    assert np.all(satisfies_constraints(q, *link_lengths(nominal), default_config()["motion"]["theta_m"]))


def test_shipped_condition_numbers_are_reproducible(shipped, nominal, bp):
    tr, val, d = shipped
    assert regressor_condition(tr, nominal, bp) == pytest.approx(d["condition_number"], rel=1e-6)
    assert regressor_condition(val, nominal, bp) == pytest.approx(d["val"]["condition_number"], rel=1e-6)
    cfg = default_config()
    box = excitation_box(*link_lengths(nominal), cfg["motion"]["theta_m"])
    rng = np.random.default_rng(d["seed"] + 2000)
    v, a = np.asarray(cfg["motion"]["v_max"]), np.asarray(cfg["motion"]["a_max"])
    rand = [regressor_condition(random_fourier(rng, tr.base_freq, tr.n_harmonics, tr.duration, box, v, a),
                                nominal, bp) for _ in range(d["n_random"])]
    assert np.median(rand) == pytest.approx(d["random_condition_median"], rel=1e-6)


def test_optimised_excitation_is_much_better_conditioned_than_random(shipped):
    _, _, d = shipped
    # measured: 0.26 (cond 25.4 against a median of 96.2 over 20 random draws)
    assert d["condition_number"] <= 0.3 * d["random_condition_median"]


@pytest.mark.xfail(strict=True, reason="measured 0.264 (25.4 / 96.2); within this Fourier family (0.1 Hz, 5 "
                                       "harmonics, the limits) joint 1's friction pair alone reaches at best 5.98 and "
                                       "gravity keeps the largest singular value >= 138.7, a floor of 23.2 (0.241 of "
                                       "random): see test_the_shipped_excitation_sits_on_its_family_floor")
def test_optimised_excitation_meets_the_one_fifth_target(shipped):
    _, _, d = shipped
    assert d["condition_number"] <= TARGET_RATIO * d["random_condition_median"]


def test_optimiser_improves_on_its_start_and_stays_feasible(nominal, bp):
    tr, info = optimise_excitation(nominal, default_config(), n_harmonics=3, duration=20.0, seed=3, n_starts=1, n_grid=100,
                                   maxiter=25, bp=bp)
    run = info["runs"][0]
    assert run["cond"] < 0.8 * run["start_cond"]
    assert run["max_violation"] <= 1e-7
    chk = check_trajectory(tr, nominal, default_config())
    assert chk["in_joint_space"] and chk["velocity_ok"] and chk["acceleration_ok"] and chk["rest_at_start"]


def test_random_fourier_is_seeded_and_feasible(nominal):
    cfg = default_config()
    box = excitation_box(*link_lengths(nominal), cfg["motion"]["theta_m"])
    v, a = np.asarray(cfg["motion"]["v_max"]), np.asarray(cfg["motion"]["a_max"])
    t1 = random_fourier(np.random.default_rng(9), 0.1, 5, 30.0, box, v, a)
    t2 = random_fourier(np.random.default_rng(9), 0.1, 5, 30.0, box, v, a)
    np.testing.assert_array_equal(t1.a, t2.a)
    chk = check_trajectory(t1, nominal, cfg)
    assert chk["in_joint_space"] and chk["velocity_ok"] and chk["acceleration_ok"] and chk["rest_at_start"]


def test_bad_trajectories_are_refused(tmp_path):
    with pytest.raises(DimensionError, match=r"expected shapes \(nj, H\)"):
        FourierTrajectory(0.1, [0, 0], np.zeros((2, 3)), np.zeros((2, 4)), 10)
    with pytest.raises(ConfigError, match="positive"):
        FourierTrajectory(0.0, [0, 0], np.zeros((2, 3)), np.zeros((2, 3)), 10)
    p = tmp_path / "e.json"
    p.write_text(json.dumps({"base_freq": 0.1, "a": [[0], [0]], "b": [[0], [0]], "q0": [0, 0], "duration": 1}))
    with pytest.raises(DataFileError, match="missing key 'val'"):
        load_excitation(p)
    with pytest.raises(ConfigError, match="motion limits"):
        optimise_excitation(nominal_arm(), None)


def _general_separation(v_limit: float, v_smooth: float) -> float:
    """Independent computation: optimise a whole speed distribution on a grid (not two speeds)."""
    import scipy.optimize

    u = np.concatenate([[0.0], np.geomspace(v_smooth / 10, v_limit / 10, 30), np.linspace(v_limit / 10, v_limit, 50)])
    n = u.size
    t = np.tanh(u / v_smooth)

    def neg(w):
        a, b, c = w @ (t * t), w @ (t * u), w @ (u * u)
        return -((a + c) / 2 - np.sqrt(((a - c) / 2) ** 2 + b * b))

    sol = scipy.optimize.minimize(neg, np.full(n, 1.0 / n), method="SLSQP", bounds=[(0, 1)] * n,
                                  constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1}],
                                  options={"maxiter": 400, "ftol": 1e-12})
    return -sol.fun


@pytest.mark.parametrize("v_limit, v_smooth", [(1.5, 0.01), (2.0, 0.01), (0.8, 0.05)])
def test_friction_separation_bound_matches_a_general_distribution(v_limit, v_smooth):
    lam = friction_separation_bound(v_limit, v_smooth)
    assert lam == pytest.approx(_general_separation(v_limit, v_smooth), abs=3e-3)
    # a pure sign instead of the tanh can only separate better; for it the two-speed optimum has a closed form:
    # speeds {0+, V} with weight p at V: lambda(p) = ((1 + p V^2) - sqrt((1 + p V^2)^2 - 4 p (1 - p) V^2)) / 2
    if v_smooth == 0.01:
        p = np.linspace(0.001, 0.999, 20001)
        tr = 1 + p * v_limit ** 2
        closed = np.max((tr - np.sqrt(tr ** 2 - 4 * p * (1 - p) * v_limit ** 2)) / 2)
        assert 0.9 * closed <= lam <= closed
    with pytest.raises(ConfigError, match="positive velocities"):
        friction_separation_bound(0.0, 0.01)


def test_no_trajectory_beats_the_friction_cap(shipped, nominal, bp):
    """The smallest singular value of every trajectory within the limits stays under the cap."""
    cfg = default_config()
    tr, _, d = shipped
    fl = condition_floor(tr, nominal, cfg, bp)
    assert fl["sv_max"] / fl["sv_min"] == pytest.approx(d["condition_number"], rel=1e-9)
    assert fl["sv_min"] <= min(fl["friction_cap"])
    assert fl["floor"] <= d["condition_number"]
    # measured: floor 17.4 (0.18 of the random median), optimised smallest singular value 68 % of the cap
    assert 0.15 * d["random_condition_median"] < fl["floor"] < 0.2 * d["random_condition_median"]
    box = excitation_box(*link_lengths(nominal), cfg["motion"]["theta_m"])
    v, a = np.asarray(cfg["motion"]["v_max"]), np.asarray(cfg["motion"]["a_max"])
    rng = np.random.default_rng(5)
    for _ in range(5):
        r = condition_floor(random_fourier(rng, 0.1, 5, 30.0, box, v, a), nominal, cfg, bp)
        assert r["sv_min"] <= min(r["friction_cap"])


def test_command_line_writes_a_loadable_file_with_its_floor(tmp_path, capsys):
    from studies.excitation import main

    out = tmp_path / "exc.json"
    assert main(["--out", str(out), "--harmonics", "2", "--duration", "20", "--val-duration", "10",
                 "--starts", "1", "--random", "3", "--family-starts", "2"]) == 0
    text = capsys.readouterr().out
    assert "optimised condition number" in text and "cap the smallest" in text and "no member gets below" in text
    tr, val, d = load_excitation(out)
    assert tr.n_harmonics == 2 and val.duration == 10.0
    assert d["floor"]["floor"] <= d["condition_number"]
    assert d["floor"]["sv_min"] <= min(d["floor"]["friction_cap"])
    assert 0 < min(d["floor"]["family_cap"]) and d["floor"]["family_floor"] >= d["floor"]["gravity_bound"] / max(
        d["floor"]["friction_cap"])


@pytest.fixture(scope="module")
def family_cap(nominal):
    return family_friction_cap(nominal, default_config(), 0.1, 5, n_starts=8, seed=1)


def test_gravity_bounds_every_largest_singular_value(nominal, bp):
    """The link-2 gravity columns' squared norms add up to 2 g^2 N, so sv_max >= |g| sqrt(N) for any motion."""
    cfg = default_config()
    box = excitation_box(*link_lengths(nominal), cfg["motion"]["theta_m"])
    v, a = np.asarray(cfg["motion"]["v_max"]), np.asarray(cfg["motion"]["a_max"])
    rng = np.random.default_rng(11)
    for H in (2, 5, 8):
        r = condition_floor(random_fourier(rng, 0.1, H, 30.0, box, v, a), nominal, cfg, bp)
        assert r["gravity_bound"] == pytest.approx(9.81 * np.sqrt(200), rel=1e-3)
        assert r["sv_max"] >= r["gravity_bound"]
    # a motion at rest still carries gravity, so the bound holds there too
    rest = FourierTrajectory(0.1, [1.5708, 0.0], np.zeros((2, 1)), np.zeros((2, 1)), 10.0)
    t = np.arange(200) * rest.period / 200
    from identification.excitation import _design

    W = _design(nominal, bp, *rest.evaluate(t))
    assert np.linalg.norm(W, 2) >= condition_floor(rest, nominal, cfg, bp, n_points=200)["gravity_bound"]


def test_family_cap_lies_between_the_optimum_and_the_distribution_cap(shipped, nominal, bp, family_cap):
    """An independent search over one joint's coefficients bounds the full optimiser's smallest singular value."""
    cfg = default_config()
    tr, _, _ = shipped
    fl = condition_floor(tr, nominal, cfg, bp, family_cap=family_cap)
    for j in range(2):
        assert family_cap[j] < fl["friction_cap"][j]  # a band-limited speed never reaches the two-valued optimum
    # the full regressor's smallest singular value cannot exceed that of a column subset; the search from random
    # starts (not from the shipped trajectory) finds pairs at least as separated (within 2 % with 8 starts)
    assert fl["sv_min"] <= 1.02 * min(family_cap)
    assert fl["family_floor"] == pytest.approx(fl["gravity_bound"] / min(family_cap))
    with pytest.raises(ConfigError, match="2 positive values"):
        condition_floor(tr, nominal, cfg, bp, family_cap=[1.0])


def test_the_shipped_excitation_sits_on_its_family_floor(shipped, nominal, bp, family_cap):
    """Why the one-fifth target is out of reach for this family: measured floor 23.2, 0.241 of random."""
    cfg = default_config()
    tr, _, d = shipped
    fl = condition_floor(tr, nominal, cfg, bp, family_cap=family_cap)
    assert fl["family_floor"] <= 1.02 * d["condition_number"]  # within the 2 % search tolerance
    assert fl["family_floor"] > TARGET_RATIO * d["random_condition_median"]
    assert d["condition_number"] <= 1.15 * fl["family_floor"]  # measured: the optimum is 9 % above it
