"""The torque map's opt-in position block (identification.fit_torque_map, vsadyn.TorqueMap) on synthetic streams.

The streams are written here, not simulated: a rigid 3-joint robot that logs a model torque of its own, with
multi-sine motion wide enough to tell the harmonics apart, friction of the library's law, white noise and,
where a test plants one, a position-dependent torque in each joint's own angle.
"""

from __future__ import annotations

import numpy as np
import pytest

from identification import fit_torque_map
from observers import AdaptiveResidualDetector, TorqueMapResidual, TorqueMapResidualDetector
from vsadyn import CHECKS, ConfigError, DataFileError, DimensionError, Recording, SignalError, TorqueMap, check_detector
from vsadyn.checks import SKIPPED_NO_SAVE
from vsadyn.detector_io import from_jsonable, to_jsonable
from vsadyn.model import position_torque

FS = 100.0
NOISE = 0.02
#: the planted term [c0, a1, b1, a2, b2] per joint [N m]; joint 3 has none
PLANTED = np.array([[0.0, 0.4, 0.0, 0.0, 0.2], [0.0, 0.0, -0.3, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]])


def rigid_stream(n: int = 4000, seed: int = 0, position: np.ndarray | None = None, still: int | None = None,
                 events=()) -> Recording:
    """``tau_m = 0.8 tau_dyn + 0.1 + 0.3 tanh(q' / 0.02) + 0.5 q' [+ tau_pos(q)] + noise`` (joint ``still``: q fixed)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    w = np.array([[0.31, 0.53, 0.87], [0.23, 0.61, 1.13], [0.41, 0.71, 0.97]])
    ph = rng.uniform(0.0, 2.0 * np.pi, (3, 3))
    amp = np.array([1.2, 0.6, 0.3])
    arg = w[:, None, :] * t[None, :, None] + ph[:, None, :]  # (joint, sample, component)
    q = (amp * np.sin(arg)).sum(-1).T
    dq = (amp * w[:, None, :] * np.cos(arg)).sum(-1).T
    ddq = (-amp * w[:, None, :] ** 2 * np.sin(arg)).sum(-1).T
    if still is not None:
        q[:, still], dq[:, still], ddq[:, still] = 0.7, 0.0, 0.0
    # the controller's model torque: inertia and a coupling to the next joint, not a function of q_j alone
    tau_dyn = 4.0 * ddq + 2.0 * np.cos(q[:, [1, 2, 0]] + q) + 1.0
    tau_m = 0.8 * tau_dyn + 0.1 + 0.3 * np.tanh(dq / 0.02) + 0.5 * dq + NOISE * rng.normal(size=q.shape)
    if still is not None:  # a joint whose angle stays put while its velocity signal swings (friction is fitted)
        dq[:, still] = 0.1 * np.sin(0.5 * t) + 0.05 * np.sin(1.3 * t)
        tau_m[:, still] = 0.8 * tau_dyn[:, still] + 0.1 + 0.3 * np.tanh(dq[:, still] / 0.02) + 0.5 * dq[:, still] \
            + NOISE * rng.normal(size=n)
    if position is not None:
        tau_m = tau_m + position_torque(position, q)
    label = np.zeros(n, np.int8)
    for a, b in events:
        label[a:b] = 1
        tau_m[a:b, 1] += 1.0
    return Recording(t=t, q=q, dq=dq, tau_m=tau_m, q_ref=q, dq_ref=dq, label=label, extras={"tau_dyn": tau_dyn},
                     meta={"name": f"rigid-{seed}", "split": "train"}, fs=FS)


@pytest.fixture(scope="module")
def planted():
    return rigid_stream(seed=1, position=PLANTED)


@pytest.fixture(scope="module")
def plain_stream():
    return rigid_stream(seed=2)


@pytest.fixture(scope="module")
def planted_map(planted):
    """The map with the position block, fitted once on the stream with the planted term."""
    return fit_torque_map(planted, blocks=["position"])


@pytest.fixture(scope="module")
def plain_maps(plain_stream):
    """The plain map and the map with the position block on the stream without a position term."""
    return fit_torque_map(plain_stream), fit_torque_map(plain_stream, blocks=["position"])


def _std(m: TorqueMap, j: int, key: str) -> float:
    e = m.info["joints"][j]
    return abs(e[key]) * e[f"rel_std_{key}"] / 100.0


def test_position_block_recovers_a_planted_term(planted, planted_map):
    m = planted_map
    fitted = np.array([[m.info["joints"][j].get(f"pos{j + 1}_{c}", 0.0) for c in ("c0", "cos1", "sin1", "cos2", "sin2")]
                       for j in range(3)])
    np.testing.assert_array_equal(fitted, m.position)
    # the offset b spans the constant column: reported, never fitted
    assert all(rep["dropped"] == [f"pos{rep['joint']}_c0"] and rep["share"][0] < 1e-9 for rep in
               m.info["blocks"]["position"])
    for j in range(3):
        for i, c in enumerate(("cos1", "sin1", "cos2", "sin2"), start=1):
            err = m.position[j, i] - PLANTED[j, i]
            assert abs(err) < 4.0 * _std(m, j, f"pos{j + 1}_{c}") + 1e-12 and abs(err) < 0.01, (j, c, err)
    np.testing.assert_allclose(m.gain, 0.8, rtol=1e-3)
    np.testing.assert_allclose(m.offset, 0.1, atol=0.01)
    # the map explains the data down to the noise; without the block the planted term stays in the residual
    r = TorqueMapResidual(m).residual(planted)
    np.testing.assert_allclose(np.sqrt(np.mean(r**2, axis=0)), NOISE, rtol=0.05)
    r0 = TorqueMapResidual(fit_torque_map(planted)).residual(planted)
    assert np.sqrt(np.mean(r0[:, 0] ** 2)) > 5 * NOISE


def test_position_block_leaves_a_map_without_the_effect_alone(plain_maps):
    m0, m = plain_maps
    for j in range(3):
        for key in ("a", "b", "fc", "fv"):
            lim = 3.0 * max(_std(m0, j, key), _std(m, j, key))
            assert abs(m.info["joints"][j][key] - m0.info["joints"][j][key]) < lim, (j, key)
        for c in ("cos1", "sin1", "cos2", "sin2"):
            name = f"pos{j + 1}_{c}"
            assert abs(m.info["joints"][j][name]) < 4.0 * _std(m, j, name) + 1e-12, name


def test_without_blocks_the_map_is_the_plain_one_number_for_number(plain_stream, plain_maps):
    m0 = plain_maps[0]
    for blocks in (None, [], ()):
        m = fit_torque_map(plain_stream, blocks=blocks)
        assert m.to_dict() == m0.to_dict() and m.position is None
    d = m0.to_dict()
    assert d["version"] == 1 and "position" not in d and m0.signals == ("tau_m", "tau_dyn", "dq")


def test_a_joint_the_data_cannot_excite_is_reported_not_fitted():
    rec = rigid_stream(seed=3, position=PLANTED, still=2)
    m = fit_torque_map(rec, blocks=["position"])
    rep = m.info["blocks"]["position"][2]
    assert not rep["excited"] and rep["fitted"] == [] and max(rep["share"]) < 1e-3
    np.testing.assert_array_equal(m.position[2], 0.0)
    assert "pos3_cos1" not in m.info["joints"][2]
    assert m.info["blocks"]["position"][0]["excited"]
    # nothing excited anywhere: no position term at all, the plain map
    flat = Recording(t=rec.t, q=np.full_like(rec.q, 0.7), dq=rec.dq, tau_m=rec.tau_m, label=rec.label,
                     extras={"tau_dyn": rec.signal("tau_dyn")}, fs=FS)
    mf = fit_torque_map(flat, blocks=["position"])
    assert mf.position is None and not any(r["excited"] for r in mf.info["blocks"]["position"])
    assert {k: v for k, v in mf.to_dict().items() if k != "info"} == \
        {k: v for k, v in fit_torque_map(flat).to_dict().items() if k != "info"}


def test_a_model_torque_that_spans_a_column_drops_it(doosan_like):
    # doosan_like's model torque is 3 sin q + 0.2 q': with the viscous column it spans sin q exactly
    m = fit_torque_map(doosan_like(n=3000, nj=2, seed=1, events=()), blocks=["position"])
    from identification.blocks import MIN_SHARE

    for rep in m.info["blocks"]["position"]:
        j = rep["joint"]
        assert f"pos{j}_sin1" in rep["dropped"] and f"pos{j}_cos2" in rep["fitted"]
        share = dict(zip(rep["columns"], rep["share"]))
        assert share[f"pos{j}_sin1"] < 1e-9  # spanned exactly
        # every column under the excitation floor is dropped, every one above it fitted
        assert all((c in rep["dropped"]) == (share[c] < MIN_SHARE) for c in rep["columns"] if c != f"pos{j}_c0")


def test_round_trip_and_the_detector_reads_the_angle(planted, planted_map):
    m = planted_map
    back = TorqueMap.from_dict(m.to_dict())
    assert back.to_dict() == m.to_dict() and back.to_dict()["version"] == 2 and back.signals[-1] == "q"
    ref, v, q = planted.signal("tau_dyn"), planted.dq, planted.q
    np.testing.assert_array_equal(back.predict(ref, v, q), m.predict(ref, v, q))
    test = rigid_stream(seed=4, position=PLANTED, events=((2000, 2050), (3000, 3030)))
    det = TorqueMapResidualDetector(m, threshold="constant").fit([planted])
    dec = det.predict(test)
    assert dec[2000:2050].any() and dec[3000:3030].any() and dec[:1900].mean() < 0.01
    loaded = from_jsonable(to_jsonable(det, "detector"))
    np.testing.assert_array_equal(loaded.score(test), det.score(test))
    no_q = Recording(t=test.t, q=test.q, dq=test.dq, tau_m=test.tau_m, extras={"tau_dyn": ref}, fs=FS)
    assert np.all(np.isfinite(det.score(no_q)))


@pytest.mark.parametrize("build", [
    lambda m: TorqueMapResidualDetector(m, threshold="constant"),
    lambda m: AdaptiveResidualDetector(m, adapt=("offset", "coulomb", "viscous"), threshold="constant"),
], ids=["Res-const", "Adaptive"])
def test_the_detectors_with_a_position_term_conform(planted, planted_map, build):
    test = rigid_stream(n=3000, seed=5, position=PLANTED, events=((1200, 1250), (2300, 2330)))
    det = build(planted_map)
    report = check_detector(det, [planted], [test])
    expected = {c: "passed" for c in CHECKS}
    if not hasattr(det, "save"):
        expected["save_load"] = SKIPPED_NO_SAVE
    assert report == expected


@pytest.mark.parametrize("kw, exc, match", [
    ({"blocks": ["spring"]}, ConfigError, r"a torque map takes blocks among \['position'\]"),
    ({"blocks": ["hysteresis", "position"]}, ConfigError, r"got \['hysteresis'\]"),
    ({"blocks": ["cable"]}, ConfigError, r"blocks: expected names among"),
    ({"blocks": ["position"], "harmonics": -1}, ConfigError, r"harmonics: expected an integer >= 0"),
    ({"blocks": ["position"], "harmonics": 1.5}, ConfigError, r"harmonics: expected an integer >= 0"),
    ({"blocks": ["position"], "position_signal": "theta"}, SignalError, r"no signal 'theta'"),
])
def test_bad_options(plain_stream, kw, exc, match):
    with pytest.raises(exc, match=match):
        fit_torque_map(plain_stream, **kw)


def test_bad_maps_and_calls(planted, planted_map):
    m = planted_map
    with pytest.raises(ConfigError, match="position term needs the angle"):
        m.predict(planted.signal("tau_dyn"), planted.dq)
    with pytest.raises(DimensionError, match=r"position: expected shape \(3, 1 \+ 2 n_harm\)"):
        TorqueMap(gain=m.gain, offset=m.offset, friction=m.friction, position=np.zeros((3, 4)))
    with pytest.raises(DataFileError, match="version 1 or 2"):
        TorqueMap.from_dict({**m.to_dict(), "version": 3})
    with pytest.raises(DataFileError, match="invalid"):
        TorqueMap.from_dict({k: v for k, v in m.to_dict().items() if k != "position"})
