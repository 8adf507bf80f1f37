"""Identification blocks: each recovers its effect from data that has it, and leaves the fit alone on data without.

The data are exact recordings of the simulated arm's true model along a Fourier
excitation (`identification.synthetic`), with each effect written in closed form
on top and a small white noise on the torques, so the truth is known exactly
and independently of the blocks' own code.
"""

from __future__ import annotations

import numpy as np
import pytest

from identification.blocks import (BLOCKS, MIN_SHARE, check_blocks, excitation_report, hysteresis_columns,
                                   position_columns)
from identification.excitation import FourierTrajectory
from identification.identify import identify
from identification.regressor import base_parameters
from identification.signals import process_recording
from identification.synthetic import link_torque
from vsadyn import ArmModel, JointTerms, Payload
from vsadyn.errors import ConfigError, DataFileError, DimensionError
from vsadyn.recording import Recording
from vsadyn.sim import nominal_arm, true_arm

FS = 1000.0
NOISE = (0.01, 0.01)  # white noise on tau_J and tau_m [N m]
POS_TOL = 0.01  # a position coefficient [N m]
HYST_TOL = 0.30  # a hysteresis torque and a lost-motion width (relative)
# "unchanged within its interval": each rigid parameter within 3 std of the blocks-off fit plus 2 % of its value
# plus 2e-4 (SI; the data's own model error, the filter and the differentiation, which the std does not count),
# and the held-out joint-torque prediction within a tenth of the noise floor
UNCHANGED_SIGMAS = 3.0
UNCHANGED_REL = 0.02
UNCHANGED_ABS = 2e-4
UNCHANGED_PREDICTION = 0.1

TRAJ = FourierTrajectory(
    0.1,
    [1.57, 0.0],
    [[0.3, -0.2, 0.1, 0.05, -0.25], [0.4, -0.3, 0.2, -0.1, -0.2]],
    [[0.2, 0.1, -0.1, 0.05, -0.02], [-0.3, 0.2, 0.1, -0.05, 0.0]],
    40.0,
)
#: the second excitation, held out (another phase of the same series)
TRAJ_VAL = FourierTrajectory(0.1, [1.4, 0.3], TRAJ.a[:, ::-1] * 0.9, TRAJ.b[:, ::-1] * 0.9, 20.0)

POSITION = np.array([[0.03, 0.05, -0.02, 0.04, 0.03], [-0.02, 0.05, 0.03, -0.03, 0.04]])  # [c0, a1, b1, a2, b2]


@pytest.fixture(scope="module")
def nominal():
    return nominal_arm()


@pytest.fixture(scope="module")
def true():
    return true_arm()


@pytest.fixture(scope="module")
def bp(nominal):
    return base_parameters(nominal)


def _grad(x: np.ndarray) -> np.ndarray:
    return np.gradient(x, 1.0 / FS, axis=0)


_MEMO: dict = {}


def recording(plant: ArmModel, nominal: ArmModel, traj=TRAJ, **kw) -> Recording:
    """`_recording`, each distinct one built once per module (the recordings are read only)."""
    key = (plant.name, nominal.name, id(traj), repr(sorted(kw.items())))
    if key not in _MEMO:
        _MEMO[key] = _recording(plant, nominal, traj, **kw)
    return _MEMO[key]


def _identify(recs, nominal, **kw):
    key = (tuple(id(r) for r in recs), repr(sorted((k, v if k != "other_levels" else
                                                     {a: tuple(id(r) for r in b) for a, b in v.items()})
                                                    for k, v in kw.items() if k != "base")))
    if key not in _MEMO:
        _MEMO[key] = identify(recs, nominal, **kw)
    return _MEMO[key]


def _recording(plant: ArmModel, nominal: ArmModel, traj=TRAJ, level: int = 4, position=None, spring=None,
              hysteresis=None, lost=None, payload: Payload | None = None, declared: Payload | None = None,
              seed: int = 0, rate: float = 0.01, scale: float = 1e-4) -> Recording:
    """An exact recording with the effects in closed form (see `vsadyn.JointTerms`), plus white noise."""
    t = np.arange(int(round(traj.duration * FS))) / FS
    q, dq, ddq = traj.evaluate(t)
    carried = plant if payload is None else plant.with_payload(payload)
    T = link_torque(carried, q, dq, ddq)  # what the spring transmits
    if position is not None:
        T = T + JointTerms(2, position=position).position_torque(q)
    K = plant.stiffness_table[:, level - 1]
    d = T / K  # the spring's own deflection; the measured one adds what the effects add
    c, Ts = spring if spring is not None else (0.0, 1.0)

    def hard(x):  # the hardening spring's extra torque c x u^2 / (1 + u^2), u = K x / T_s, and its slope (by hand)
        u2 = (K * x / Ts) ** 2
        return c * x * u2 / (1 + u2), c * (u2 / (1 + u2) + 2 * u2 / (1 + u2) ** 2)

    if spring is not None:  # K d + hard(d) = T (Newton)
        for _ in range(40):
            h, dh = hard(d)
            d = d - (K * d + h - T) / (K + dh)
    if hysteresis is not None:  # K d + hard(d) + H tanh(d' / rate) = T, sample by sample (implicit Euler, Newton)
        d = d.copy()
        for k in range(1, d.shape[0]):
            x = d[k - 1].copy()
            for _ in range(30):
                th = np.tanh((x - d[k - 1]) * FS / rate)
                h, dh = hard(x)
                step = (K * x + h + hysteresis * th - T[k]) / (K + dh + hysteresis * (1 - th**2) * FS / rate)
                x = x - step
                if abs(step[0]) + abs(step[1]) < 1e-15:
                    break
            d[k] = x
    if lost is not None:
        d = d + lost * np.tanh(d / scale)
    theta = q + d
    dtheta, ddtheta = _grad(theta), _grad(_grad(theta))
    tau_m = plant.rotor_inertia * ddtheta + T + plant.motor_friction.torque(dtheta)
    rng = np.random.default_rng(seed)
    n = t.size
    kw = {}
    if declared is not None:
        kw = {"payload_mass": np.full(n, declared.mass), "payload_com": np.tile(np.asarray(declared.com), (n, 1))}
    return Recording(
        t=t, q=q, dq=dq, theta=theta, dtheta=dtheta,
        tau_J=nominal.stiffness_table[:, level - 1] * d + NOISE[0] * rng.standard_normal((n, 2)),
        tau_m=tau_m + NOISE[1] * rng.standard_normal((n, 2)), q_ref=q, dq_ref=dq, ddq_ref=ddq,
        stiffness_level=np.full((n, 2), level, dtype=np.int8), label=np.zeros(n, dtype=np.int8),
        meta={"name": f"synthetic_L{level}_{seed}", "split": "synthetic", "level": level}, fs=FS, **kw)


def _unchanged(off, on, n: int, val: Recording) -> None:
    """The first ``n`` parameters of two fits, and their predictions on ``val``, agree within the interval."""
    x0, x1, s0 = off.link_fit.x[:n], on.link_fit.x[:n], off.link_fit.std[:n]
    tol = UNCHANGED_SIGMAS * s0 + UNCHANGED_REL * np.abs(x0) + UNCHANGED_ABS
    assert np.all(np.abs(x1 - x0) <= tol), (x0, x1, tol)
    sig = process_recording(val)
    d = on.predict_joint_torque(sig) - off.predict_joint_torque(sig)
    assert np.all(np.sqrt(np.mean(d**2, axis=0)) <= UNCHANGED_PREDICTION * np.asarray(NOISE[0]))


# --------------------------------------------------------------------------- the columns themselves
def test_position_columns_are_the_fourier_series():
    q = np.array([[0.3, -1.2], [2.0, 0.5]])
    P = position_columns(q, 2)
    c = POSITION.reshape(-1)
    expect = POSITION[:, 0] + POSITION[:, 1] * np.cos(q) + POSITION[:, 2] * np.sin(q) + POSITION[:, 3] * np.cos(
        2 * q) + POSITION[:, 4] * np.sin(2 * q)
    np.testing.assert_allclose(P @ c, expect, atol=1e-14)
    np.testing.assert_allclose(JointTerms(2, position=POSITION).position_torque(q), expect, atol=1e-14)
    assert P[0, 0, 5:].tolist() == [0.0] * 5  # joint 1's row has no joint-2 column


def test_hysteresis_columns_and_joint_terms_agree():
    rng = np.random.default_rng(1)
    d, dd = 1e-3 * rng.standard_normal((50, 2)), rng.standard_normal((50, 2))
    K = np.full((50, 2), 600.0)
    H = hysteresis_columns(d, dd, K, 0.01, 1e-4)
    coef = np.array([0.2, 3e-4, 0.1, 2e-4])  # hyst1, lost1, hyst2, lost2
    jt = JointTerms(2, hysteresis=coef[::2], lost_motion=coef[1::2])
    # the columns are the link side's right-hand side: minus the spring's extra torque
    np.testing.assert_allclose(H @ coef, -jt.spring_extra(d, K, dd=dd), atol=1e-12)


def test_excitation_report_drops_a_column_the_rest_spans():
    rng = np.random.default_rng(2)
    W = rng.standard_normal((400, 3))
    W = np.column_stack([W, W[:, 0] - 2 * W[:, 1], rng.standard_normal(400)])
    rep = excitation_report(W, {"b": np.array([3, 4])}, ["a", "b", "c", "dep", "new"])["b"]
    assert rep["dropped"] == ["dep"] and rep["fitted"] == ["new"]
    assert rep["share"][0] < 1e-20 < MIN_SHARE < rep["share"][1]
    assert rep["condition"] == pytest.approx(1.0)


@pytest.mark.parametrize("blocks, exc, match", [
    (("gravity",), ConfigError, "blocks: expected names among"),
    ("bogus", ConfigError, "blocks: expected names among"),
])
def test_bad_block_names(blocks, exc, match):
    with pytest.raises(exc, match=match):
        check_blocks(blocks)


def test_joint_terms_round_trip_and_bad_shapes(nominal):
    jt = JointTerms(2, position=POSITION, cubic=np.ones((2, 4)), hysteresis=[0.1, 0.2], lost_motion=[1e-4, 2e-4])
    m = nominal.replace(joint_terms=jt)
    back = ArmModel.from_dict(m.to_dict())
    np.testing.assert_array_equal(back.joint_terms.position, POSITION)
    np.testing.assert_array_equal(back.joint_terms.cubic, np.ones((2, 4)))
    hj = JointTerms(2, hardening=np.full((2, 4), 30.0), hardening_torque=np.full((2, 4), 2.0))
    back = ArmModel.from_dict(nominal.replace(joint_terms=hj).to_dict())
    np.testing.assert_array_equal(back.joint_terms.hardening_torque, np.full((2, 4), 2.0))
    with pytest.raises(ConfigError, match="both or neither"):
        JointTerms(2, hardening=np.ones((2, 4)))
    with pytest.raises(ConfigError, match="hardening_torque: expected > 0"):
        JointTerms(2, hardening=np.ones((2, 4)), hardening_torque=np.zeros((2, 4)))
    assert "joint_terms" not in nominal.to_dict()  # a model without terms is written as before
    with pytest.raises(DimensionError, match="cubic: expected the stiffness table's shape"):
        nominal.replace(joint_terms=JointTerms(2, cubic=np.ones((2, 3))))
    with pytest.raises(DimensionError, match="position: expected shape"):
        JointTerms(2, position=np.ones((2, 4)))
    with pytest.raises(DataFileError, match="joint_terms: unknown entries"):
        JointTerms.from_dict({"cable": 1}, 2)
    assert BLOCKS == ("position", "spring", "hysteresis", "payload")


# --------------------------------------------------------------------------- (a) position-dependent torque
def test_position_block_recovers_a_cable_torque(true, nominal, bp):
    recs = [recording(true, nominal, position=POSITION, seed=s) for s in (0, 1)]
    val = recording(true, nominal, TRAJ_VAL, position=POSITION, seed=5)
    off = _identify(recs, nominal, base=bp)
    on = _identify(recs, nominal, base=bp, blocks=["position"])
    got = on.model.joint_terms.position
    ex = on.report["blocks"]["excitation"]["position"]
    # joint 1's first harmonic is link 1's gravity (the same columns): reported, not fitted
    assert set(ex["dropped"]) == {"pos1_cos1", "pos1_sin1"}
    np.testing.assert_allclose(got[1], POSITION[1], atol=POS_TOL)
    np.testing.assert_allclose(got[0, [0, 3, 4]], POSITION[0, [0, 3, 4]], atol=POS_TOL)
    e_off = np.array(off.validate(val, noise_floor=NOISE[0])["tau_J"]["rmse_over_noise"])
    e_on = np.array(on.validate(val, noise_floor=NOISE[0])["tau_J"]["rmse_over_noise"])
    assert np.all(e_on < 1.5) and np.all(e_off > 2.0), (e_off, e_on)


def test_position_block_leaves_a_fit_without_the_effect_alone(true, nominal, bp):
    recs = [recording(true, nominal, seed=s) for s in (0, 1)]
    off = _identify(recs, nominal, base=bp)
    on = _identify(recs, nominal, base=bp, blocks=["position"])
    _unchanged(off, on, bp.n_base + 4, recording(true, nominal, TRAJ_VAL, seed=5))
    vals = on.report["blocks"]["excitation"]["position"]["values"]
    for v in vals.values():
        assert abs(v["value"]) <= POS_TOL / 5  # a tiny fraction of the effect the block recovers


# --------------------------------------------------------------------------- (b) per-level bounded spring
#: a planted hardening (c [N m/rad], T [N m]) per level: 10 % stiffer at full hardening, saturating at T
SPRING = {4: (np.array([62.0, 39.0]), np.array([3.0, 1.0])), 3: (np.array([31.0, 20.0]), np.array([3.0, 1.0]))}
SPRING_TOL = 0.2  # the spring torque over the data's deflections, against the planted hardening's largest torque


def test_spring_block_recovers_a_planted_hardening_at_every_level(true, nominal, bp):
    recs = [recording(true, nominal, spring=SPRING[4], seed=s) for s in (0, 1)]
    l3 = [recording(true, nominal, level=3, spring=SPRING[3], seed=s) for s in (3, 4)]
    on = _identify(recs, nominal, base=bp, blocks=["spring"], other_levels={3: l3})
    from vsadyn.model import spring_hardening

    jt = on.model.joint_terms
    for lv in (4, 3):
        np.testing.assert_allclose(on.model.stiffness_table[:, lv - 1], true.stiffness_table[:, lv - 1], rtol=0.01)
        fitted = on.report["blocks"]["spring"]
        for j in range(2):
            # the law over the data's deflections: c and T trade off inside them, the torque they add does not
            d = np.linspace(*fitted[f"level{lv}_joint{j + 1}"]["deflection"], 201)
            K = true.stiffness_table[j, lv - 1]
            planted = spring_hardening(d, K, SPRING[lv][0][j], SPRING[lv][1][j])
            got = spring_hardening(d, on.model.stiffness_table[j, lv - 1], jt.hardening[j, lv - 1],
                                   jt.hardening_torque[j, lv - 1])
            total = K * d + planted
            assert np.max(np.abs(got + on.model.stiffness_table[j, lv - 1] * d - total)) <= \
                SPRING_TOL * np.max(np.abs(planted)), (lv, j)
            assert jt.hardening[j, lv - 1] > 0  # a hardening, recognised as such
    assert np.all(jt.hardening[:, :2] == 0.0)  # levels without data get no hardening, and the table's stiffness
    np.testing.assert_array_equal(on.model.stiffness_table[:, :2], nominal.stiffness_table[:, :2])
    val = {4: recording(true, nominal, TRAJ_VAL, spring=SPRING[4], seed=6),
           3: recording(true, nominal, TRAJ_VAL, level=3, spring=SPRING[3], seed=7)}
    off = _identify(recs, nominal, base=bp, other_levels={3: l3})
    for lv, rec in val.items():
        e_on = np.array(on.validate(rec, noise_floor=NOISE[0], level=lv)["tau_J"]["rmse_over_noise"])
        e_off = np.array(off.validate(rec, noise_floor=NOISE[0], level=lv)["tau_J"]["rmse_over_noise"])
        assert np.all(e_on < 1.5) and np.all(e_on < e_off), (lv, e_off, e_on)


def test_identified_spring_law_stays_within_its_bound_past_the_data(true, nominal, bp):
    """Far past the fitted deflections the law's incremental stiffness stays in [K, K + 1.125 c]: no explosion."""
    from vsadyn.model import HARDENING_PEAK, spring_hardening_stiffness

    recs = [recording(true, nominal, spring=SPRING[4], seed=s) for s in (0, 1)]
    on = _identify(recs, nominal, base=bp, blocks=["spring"])
    jt, K = on.model.joint_terms, on.model.stiffness_table[:, 3]
    fitted = on.report["blocks"]["spring"]
    for j in range(2):
        lo, hi = fitted[f"level4_joint{j + 1}"]["deflection"]
        d = np.linspace(-50 * max(abs(lo), hi), 50 * max(abs(lo), hi), 2001)  # 50 times the data's range
        k = spring_hardening_stiffness(d, K[j], jt.hardening[j, 3], jt.hardening_torque[j, 3])
        c = jt.hardening[j, 3]
        assert np.all(k >= K[j] + min(0.0, HARDENING_PEAK * c) - 1e-9)
        assert np.all(k <= K[j] + max(0.0, HARDENING_PEAK * c) + 1e-9)
        tau = K[j] * d + jt.spring_extra(np.c_[d, d], np.c_[np.full_like(d, K[0]), np.full_like(d, K[1])],
                                         np.full((d.size, 2), 4))[:, j]
        assert np.all(np.diff(tau) > 0)  # monotonic
        assert np.max(np.abs(tau)) <= (K[j] + abs(c)) * np.max(np.abs(d)) * (1 + 1e-12)  # grows at most linearly


def test_a_calibration_without_a_level_keeps_the_table_and_warns(true, nominal, bp):
    """Level 3 absent from the calibration: its stiffness is the design table's, the card says why, a warning."""
    from vsadyn.errors import IdentificationWarning

    recs = [recording(true, nominal, seed=s) for s in (0, 1)]
    l2 = [recording(true, nominal, level=2, seed=s) for s in (3, 4)]
    with pytest.warns(IdentificationWarning, match=r"K3_1, K3_2.*not in the calibration"):
        res = identify(recs, nominal, base=bp, blocks=["spring"], other_levels={2: l2})
    np.testing.assert_array_equal(res.model.stiffness_table[:, 2], nominal.stiffness_table[:, 2])
    np.testing.assert_allclose(res.model.stiffness_table[:, 1], true.stiffness_table[:, 1], rtol=0.01)
    card = {r["term"]: r for r in res.report["card"]}
    for j in (1, 2):
        assert card[f"K3_{j}"]["status"] == "prior" and card[f"K3_{j}"]["reason"] == "not in the calibration"
        assert card[f"K2_{j}"]["status"] == "fitted" and card[f"K2_{j}"]["share"] > 0.1
    # a level the recordings visit only briefly (a switch hold of a second) is not determined either
    short = [recording(true, nominal, level=3, seed=9).slice(0, 1500)]
    with pytest.warns(IdentificationWarning, match="K3_1"):
        res = identify(recs, nominal, base=bp, blocks=["spring"], other_levels={2: l2, 3: short})
    np.testing.assert_array_equal(res.model.stiffness_table[:, 2], nominal.stiffness_table[:, 2])
    assert "moving samples" in {r["term"]: r for r in res.report["card"]}["K3_1"]["reason"]


def test_a_stiffness_out_of_its_band_falls_back(true, nominal, bp):
    """Data of a spring twice as stiff as the table at level 2: outside the +-50 % band, the table is kept."""
    from vsadyn.errors import IdentificationWarning

    stiff = true.replace(stiffness_table=true.stiffness_table * np.array([1.0, 2.0, 1.0, 1.0]), name="stiff")
    recs = [recording(true, nominal, seed=s) for s in (0, 1)]
    l2 = [recording(stiff, nominal, level=2, seed=s) for s in (3, 4)]
    with pytest.warns(IdentificationWarning, match="outside the band"):
        res = identify(recs, nominal, base=bp, other_levels={2: l2})
    np.testing.assert_array_equal(res.model.stiffness_table[:, 1], nominal.stiffness_table[:, 1])
    row = {r["term"]: r for r in res.report["card"]}["K2_1"]
    assert row["status"] == "prior" and row["fitted_value"] == pytest.approx(2 * true.stiffness_table[0, 1], rel=0.02)


def test_spring_block_leaves_a_linear_spring_alone(true, nominal, bp):
    recs = [recording(true, nominal, seed=s) for s in (0, 1)]
    off = _identify(recs, nominal, base=bp)
    on = _identify(recs, nominal, base=bp, blocks=["spring"])
    _unchanged(off, on, bp.n_base + 4, recording(true, nominal, TRAJ_VAL, seed=5))
    for j in range(2):
        s = on.report["blocks"]["spring"][f"level4_joint{j + 1}"]
        # the hardening of a linear spring is not determined (0), or negligible: under 1 % of K at full hardening
        assert s["c_status"] == "prior" or abs(s["c"]) <= 0.01 * s["K"], s
        assert on.model.stiffness_table[j, 3] == pytest.approx(off.model.stiffness_table[j, 3], rel=1e-3)


# --------------------------------------------------------------------------- (c) hysteresis and lost motion
HYST = np.array([0.25, 0.15])  # [N m]
LOST = np.array([3e-4, 3e-4])  # half-width [rad]


@pytest.mark.parametrize("effect", ["hysteresis", "lost"])
def test_hysteresis_block_recovers_a_deflection_hysteresis_or_lost_motion(true, nominal, bp, effect):
    kw = {"hysteresis": HYST} if effect == "hysteresis" else {"lost": LOST}
    recs = [recording(true, nominal, seed=s, **kw) for s in (0, 1)]
    on = _identify(recs, nominal, base=bp, blocks=["hysteresis"])
    jt = on.model.joint_terms
    if effect == "hysteresis":
        np.testing.assert_allclose(jt.hysteresis, HYST, rtol=HYST_TOL)
    else:
        np.testing.assert_allclose(jt.lost_motion, LOST, rtol=HYST_TOL)
    val = recording(true, nominal, TRAJ_VAL, seed=8, **kw)
    off = _identify(recs, nominal, base=bp)
    e_on = np.array(on.validate(val, noise_floor=NOISE[0])["tau_J"]["rmse_over_noise"])
    e_off = np.array(off.validate(val, noise_floor=NOISE[0])["tau_J"]["rmse_over_noise"])
    assert np.all(e_on < 0.7 * e_off), (e_off, e_on)


def test_hysteresis_block_leaves_a_fit_without_the_effect_alone(true, nominal, bp):
    recs = [recording(true, nominal, seed=s) for s in (0, 1)]
    off = _identify(recs, nominal, base=bp)
    on = _identify(recs, nominal, base=bp, blocks=["hysteresis"])
    _unchanged(off, on, bp.n_base + 4, recording(true, nominal, TRAJ_VAL, seed=5))
    jt = on.model.joint_terms
    assert np.all(np.abs(jt.hysteresis) <= HYST_TOL * HYST / 5)
    assert np.all(np.abs(jt.lost_motion) <= HYST_TOL * LOST / 5)


# --------------------------------------------------------------------------- (d) payload
PAYLOAD = Payload(0.8, (0.25, 0.01, 0.0))


def test_payload_block_takes_the_declared_payload_off(true, nominal, bp):
    plain = _identify([recording(true, nominal, seed=s) for s in (0, 1)], nominal, base=bp)
    recs = [recording(true, nominal, payload=PAYLOAD, declared=PAYLOAD, seed=s) for s in (0, 1)]
    off = _identify(recs, nominal, base=bp)
    on = _identify(recs, nominal, base=bp, blocks=["payload"])
    given = _identify(recs, nominal, base=bp, blocks=["payload"], payload=PAYLOAD)
    # with the block the arm is the arm without its payload; without, link 2's parameters carry it
    _unchanged(plain, on, bp.n_base + 4, recording(true, nominal, TRAJ_VAL, seed=5))
    np.testing.assert_allclose(given.link_fit.x, on.link_fit.x, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(off.link_fit.x[:bp.n_base] - plain.link_fit.x[:bp.n_base])
                  / (plain.link_fit.std[:bp.n_base] + 1e-12)) > 100.0
    # held out with the declaration: predicted with it
    val = recording(true, nominal, TRAJ_VAL, payload=PAYLOAD, declared=PAYLOAD, seed=9)
    assert np.all(np.array(on.validate(val, noise_floor=NOISE[0])["tau_J"]["rmse_over_noise"]) < 1.5)


def test_payload_block_without_a_payload_changes_nothing(true, nominal, bp):
    recs = [recording(true, nominal, seed=s) for s in (0, 1)]
    off = _identify(recs, nominal, base=bp)
    on = _identify(recs, nominal, base=bp, blocks=["payload"])
    np.testing.assert_array_equal(on.link_fit.x, off.link_fit.x)
    assert on.model.joint_terms is None


def test_no_blocks_is_the_plain_procedure_number_for_number(true, nominal, bp):
    recs = [recording(true, nominal, seed=0)]
    a = _identify(recs, nominal, base=bp)
    b = _identify(recs, nominal, base=bp, blocks=())
    np.testing.assert_array_equal(a.link_fit.x, b.link_fit.x)
    np.testing.assert_array_equal(a.model.stiffness_table, b.model.stiffness_table)
    assert "blocks" not in b.report and b.model.joint_terms is None


@pytest.mark.parametrize("kw, exc, match", [
    ({"blocks": ["cable"]}, ConfigError, "blocks: expected names among"),
    ({"payload": PAYLOAD}, ConfigError, "the 'payload' block is not among blocks"),
    ({"blocks": ["payload"], "payload": 1.0}, TypeError, "payload: expected a vsadyn.Payload"),
    ({"blocks": ["position"], "harmonics": -1}, ConfigError, "harmonics: expected an integer >= 0"),
    ({"blocks": ["hysteresis"], "hysteresis_rate": 0.0}, ConfigError, "hysteresis_rate: expected > 0"),
])
def test_bad_block_options(true, nominal, bp, kw, exc, match):
    with pytest.raises(exc, match=match):
        identify([recording(true, nominal, seed=0)], nominal, base=bp, **kw)


# --------------------------------------------------------------------------- the terms reach the observers
def test_observer_reads_the_models_joint_terms(true, nominal):
    """With the plant's own terms, the momentum observer's residual of a recording with every effect is noise."""
    from observers import MomentumObserver

    jt = JointTerms(2, position=POSITION, hardening=np.tile(SPRING[4][0][:, None], (1, 4)),
                    hardening_torque=np.tile(SPRING[4][1][:, None], (1, 4)), hysteresis=HYST)
    rec = recording(true, nominal, TRAJ_VAL, position=POSITION, spring=SPRING[4], hysteresis=HYST, seed=11)
    rep = {"reported_stiffness": nominal.stiffness_table}
    plain = MomentumObserver(true, **rep).residual(rec)
    obs = MomentumObserver(true.replace(joint_terms=jt), **rep)
    r = obs.residual(rec)
    k = int(0.5 * FS)  # after the observer's start
    assert np.all(np.abs(r[k:]).max(axis=0) < 0.25 * np.abs(plain[k:]).max(axis=0))
    obs.reset()
    r_stream = np.array([obs.step(x) for x in rec.samples()])
    np.testing.assert_allclose(r_stream, r, atol=1e-9)


# --------------------------------------------------------------------------- the registry
def test_registry_uses_the_blocks_only_where_the_world_has_effects(true, nominal, bp):
    from studies.compare import world_blocks
    from studies.methods import REALISTIC_BLOCKS, identify_arm, other_level_stretches
    from vsadyn.sim import default_config, load_worlds

    assert world_blocks(default_config()) == ()  # the ideal world: the plain procedure
    assert world_blocks(load_worlds("studies/scenarios/realistic.json")[0]) == REALISTIC_BLOCKS
    recs = [recording(true, nominal, seed=0)]
    m0, _ = identify_arm(recs, nominal, validation=recs)
    plain = identify(recs, nominal)
    np.testing.assert_array_equal(m0.inertial_parameters(), plain.model.inertial_parameters())
    assert m0.joint_terms is None
    # a recording with a logged switch to level 3 for 3 s: its level-3 stretch, after the engagement margin
    r = recording(true, nominal, seed=0)
    lv = r.stiffness_level.copy()
    lv[10000:13000] = 3
    sw = Recording(**{**{k: getattr(r, k) for k in ("t", "q", "dq", "theta", "dtheta", "tau_J", "tau_m", "label")},
                      "stiffness_level": lv, "fs": FS, "meta": {"name": "switch"}})
    got = other_level_stretches([sw])
    assert list(got) == [3] and got[3][0].n_samples == 3000 - int(0.5 * FS)


# --------------------------------------------------------------------------- the inertia's physical consistency
def test_an_inconsistent_inertia_is_refused(true, nominal, bp):
    """Data of a link with a negative mass (no body has it): the identified inertia is refused, with the warning;
    the model keeps the nominal's inertia and the card says why."""
    from vsadyn.errors import IdentificationWarning

    pi = true.inertial_parameters().copy()
    pi[10:20] *= -1.0
    bad = true.with_inertial_parameters(pi, name="negative mass", check=False)
    recs = [recording(bad, nominal, seed=s) for s in (0, 1)]
    with pytest.warns(IdentificationWarning, match="inertia was refused"):
        res = identify(recs, nominal, base=bp)
    row = next(r for r in res.report["card"] if r["group"] == "inertia")
    assert row["status"] == "prior" and "refused" in row["reason"] and "not positive definite" in row["reason"]
    np.testing.assert_array_equal(res.model.inertial_parameters(), nominal.inertial_parameters())
    # a consistent plant's identified inertia is kept (the consistent completion of its base parameters)
    ok = _identify([recording(true, nominal, seed=s) for s in (0, 1)], nominal, base=bp)
    assert next(r for r in ok.report["card"] if r["group"] == "inertia")["status"] == "fitted"
    from vsadyn.model import inertial_consistency
    assert inertial_consistency(ok.model.inertial_parameters()) == []
