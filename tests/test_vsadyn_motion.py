"""Reference motions: the paper's joint-space constraint, point-to-point moves, Fourier excitation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vsadyn import ConfigError, DataFileError, DimensionError, NonFiniteError, TimeAxisError
from vsadyn.excitation import load_excitation
from vsadyn.sim import default_config
from vsadyn.sim.motion import (
    Reference,
    fourier_reference,
    point_to_point_reference,
    random_fourier_coefficients,
    sample_target,
)
from vsadyn.twolink import end_effector, satisfies_constraints, theta2_range

L1, L2 = 0.30, 0.25
CFG = default_config()
TM = CFG["motion"]["theta_m"]


def _paper_bounds(th1):
    """The paper's equation written out once more, case by case, for the check."""
    s = np.arcsin(L2 / L1)
    if TM <= th1 <= s:
        return np.arcsin(L1 * np.sin(th1) / L2) + TM, np.pi + th1 - TM
    if np.pi - s <= th1 <= np.pi - TM:
        return TM - (np.pi - th1), np.pi + np.arcsin(L1 * np.sin(np.pi - th1) / L2)
    if s < th1 < np.pi - s:
        return TM - (np.pi - th1), np.pi + th1 - TM
    return np.nan, np.nan


def test_theta2_range_is_the_paper_equation():
    th1 = np.linspace(-0.2, np.pi + 0.2, 997)
    lo, hi = theta2_range(th1, L1, L2, TM)
    for a, b, t in zip(lo, hi, th1):
        ea, eb = _paper_bounds(t)
        if np.isnan(ea):
            assert np.isnan(a) and np.isnan(b)
        else:
            assert a == pytest.approx(ea, abs=1e-12) and b == pytest.approx(eb, abs=1e-12)


def _above_table(q):
    """Elbow and end effector above the table (y >= 0), link 2 not folded onto link 1."""
    elbow_y = L1 * np.sin(q[..., 0])
    ee_y = end_effector(q, L1, L2)[..., 1]
    return (elbow_y >= 0) & (ee_y >= 0) & (np.abs(q[..., 1]) <= np.pi - TM + 1e-12)


def test_every_sampled_target_satisfies_the_constraint_and_alternates_sides():
    rng = np.random.default_rng(5)
    q_prev = None
    side = 1
    for _ in range(300):
        q = sample_target(rng, side, L1, L2, CFG["motion"], q_from=q_prev)
        assert satisfies_constraints(q, L1, L2, TM)
        assert _above_table(q)
        assert side * end_effector(q, L1, L2)[0] > CFG["motion"]["ee_x_min"]
        q_prev, side = q, -side


def test_point_to_point_reference_stays_inside_and_within_limits():
    rng = np.random.default_rng(9)
    fs = 1000.0
    ref = point_to_point_reference(rng, 60.0, fs, L1, L2, CFG["motion"])
    assert ref.t.shape == (60000,)
    assert np.all(satisfies_constraints(ref.q, L1, L2, TM))
    assert np.all(_above_table(ref.q))
    vmax = np.asarray(CFG["motion"]["v_max"])
    amax = np.asarray(CFG["motion"]["a_max"])
    assert np.all(np.abs(ref.dq) <= vmax + 1e-9)
    assert np.all(np.abs(ref.ddq) <= amax + 1e-9)
    # rest-to-rest: the velocity returns to zero and the end effector crosses x = 0 many times
    x = end_effector(ref.q, L1, L2)[:, 0]
    assert np.count_nonzero(np.diff(np.sign(x)) != 0) >= 10
    assert np.count_nonzero(np.all(ref.dq == 0, axis=1)) > 1000
    # the velocity is the derivative of the position
    np.testing.assert_allclose(np.gradient(ref.q, 1 / fs, axis=0)[1:-1], ref.dq[1:-1], atol=0.02)


def test_same_seed_same_motion():
    a = point_to_point_reference(np.random.default_rng(1), 10.0, 1000.0, L1, L2, CFG["motion"])
    b = point_to_point_reference(np.random.default_rng(1), 10.0, 1000.0, L1, L2, CFG["motion"])
    np.testing.assert_array_equal(a.q, b.q)


def test_fourier_reference_derivatives_are_exact():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((2, 2, 4)) * 0.3
    ref = fourier_reference((a, b), 0.2, 5.0, 1000.0, [1.5, 0.0])
    np.testing.assert_allclose(np.gradient(ref.q, 1e-3, axis=0)[1:-1], ref.dq[1:-1], atol=1e-4)
    np.testing.assert_allclose(np.gradient(ref.dq, 1e-3, axis=0)[1:-1], ref.ddq[1:-1], atol=1e-3)
    # periodic with period 1 / base_freq
    r2 = fourier_reference((a, b), 0.2, 0.01, 1000.0, [1.5, 0.0], t0=5.0)
    np.testing.assert_allclose(r2.q[0], ref.q[0], atol=1e-12)


def test_random_fourier_fallback_respects_constraint_and_limits():
    c = random_fourier_coefficients(np.random.default_rng(4), L1, L2, CFG["motion"], CFG["excitation"])
    ref = fourier_reference(c, c["base_freq"], 1 / c["base_freq"], 1000.0, c["q0"])
    assert np.all(satisfies_constraints(ref.q, L1, L2, TM))
    assert np.all(np.abs(ref.dq) <= np.asarray(CFG["motion"]["v_max"]) + 1e-9)
    assert np.all(np.abs(ref.ddq) <= np.asarray(CFG["motion"]["a_max"]) + 1e-9)


def test_load_excitation(tmp_path):
    assert load_excitation(tmp_path / "none.json") is None
    good = {"base_freq": 0.1, "n_harmonics": 2, "a": [[0.1, 0.2], [0.0, 0.1]], "b": [[0.0, 0.1], [0.2, 0.0]],
            "q0": [1.5, 0.0], "duration": 10.0}
    p = tmp_path / "exc.json"
    p.write_text(json.dumps(good))
    e = load_excitation(p)
    assert e["n_harmonics"] == 2 and "val" not in e
    p.write_text(json.dumps({**good, "a": [[0.1], [0.2]]}))
    with pytest.raises(DataFileError, match="shape"):
        load_excitation(p)
    p.write_text('{"base_freq": ')
    with pytest.raises(DataFileError, match="not a complete JSON excitation file"):
        load_excitation(p)


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(q=np.zeros((5, 3))), DimensionError, r"reference q: expected shape \(5, 2\), got \(5, 3\)"),
        (dict(dq=np.full((5, 2), np.nan)), NonFiniteError, "reference dq: expected finite"),
        (dict(t=np.array([0.0, 1, 1, 2, 3])), TimeAxisError, "strictly increasing"),
    ],
)
def test_reference_bad_inputs(kw, exc, match):
    base = dict(t=np.arange(5.0), q=np.zeros((5, 2)), dq=np.zeros((5, 2)), ddq=np.zeros((5, 2)))
    base.update(kw)
    with pytest.raises(exc, match=match):
        Reference(**base)


def test_impossible_targets_raise():
    motion = dict(CFG["motion"], ee_x_min=10.0, max_tries=50)
    with pytest.raises(ConfigError, match="no admissible target"):
        sample_target(np.random.default_rng(0), 1, L1, L2, motion)
