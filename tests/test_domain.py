"""The validity domain of an identified model: checked against a recording built by hand, and as identify records it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from vsadyn import Recording, ValidityDomain
from vsadyn.errors import ConfigError, DataFileError, DimensionError, IdentificationWarning

FS = 1000.0


def _domain() -> ValidityDomain:
    # levels 4 and 3 calibrated; no margin, so every boundary below is exact
    return ValidityDomain(deflection={4: [[-0.01, 0.01], [-0.02, 0.02]], 3: [[-0.03, 0.03], [-0.04, 0.04]]},
                          torque={4: [[-6.0, 6.0], [-3.0, 3.0]], 3: [[-9.0, 9.0], [-5.0, 5.0]]},
                          velocity=[[-1.0, 1.0], [-2.0, 2.0]], payload_mass=[0.0, 1.5], margin=0.0)


def _recording() -> Recording:
    """Ten samples, each outside in one known way (or inside), written out by hand."""
    n = 10
    q = np.zeros((n, 2))
    dq = np.zeros((n, 2))
    d = np.zeros((n, 2))
    tau = np.zeros((n, 2))
    lv = np.full((n, 2), 4, dtype=np.int8)
    mass = np.zeros(n)
    d[1, 0] = 0.011           # 1: joint 1's deflection past level 4's range
    tau[2, 1] = -3.5          # 2: joint 2's torque below level 4's range
    dq[3, 1] = 2.5            # 3: joint 2's velocity
    mass[4] = 1.6             # 4: a payload heavier than the calibration's test mass
    lv[5] = 2                 # 5: a level the calibration never held
    lv[6] = 3                 # 6: level 3, a deflection inside its (wider) range though outside level 4's
    d[6, 0] = 0.02
    lv[7] = 3                 # 7: level 3, the torque past its range
    tau[7, 0] = 9.5
    d[8, 1] = 0.02            # 8: exactly on level 4's boundary: inside
    mass[9] = 1.5             # 9: exactly the test mass: inside
    return Recording.from_arrays(q, dq=dq, theta=q + d, tau_J=tau, stiffness_level=lv, payload_mass=mass,
                                 payload_com=np.zeros((n, 3)), fs=FS)


def test_outside_flags_exactly_the_samples_built_outside():
    rec = _recording()
    dom = _domain()
    np.testing.assert_array_equal(np.flatnonzero(dom.outside(rec)), [1, 2, 3, 4, 5, 7])
    det = dom.outside(rec, detail=True)
    expect = {"deflection": [1], "torque": [2, 7], "velocity": [3], "payload_mass": [4], "level": [5]}
    for q, idx in expect.items():
        np.testing.assert_array_equal(np.flatnonzero(det[q]), idx, err_msg=q)


def test_share_outside_counts_by_level_and_quantity():
    share = _domain().share_outside(_recording())
    assert share["n_samples"] == 10 and share["share"] == pytest.approx(0.6)
    assert share["levels"]["4"]["n_samples"] == 7 and share["levels"]["4"]["share"] == pytest.approx(4 / 7)
    assert share["levels"]["3"]["share"] == pytest.approx(0.5)  # sample 7 of samples 6, 7
    assert share["levels"]["2"]["quantities"]["level"] == 1.0
    assert share["quantities"]["torque"] == pytest.approx(0.2)


def test_margin_widens_every_range():
    dom = _domain()
    wide = ValidityDomain(**{**dom.to_dict(), "deflection": dom.to_dict()["deflection"], "margin": 0.1})
    # 10 % of a span of 0.02 rad is 0.002 rad: 0.011 is now inside; the level 2 sample stays outside
    np.testing.assert_array_equal(np.flatnonzero(wide.outside(_recording(), detail=True)["deflection"]), [])
    assert wide.outside(_recording())[5]


def test_round_trip_and_bad_input():
    dom = _domain()
    back = ValidityDomain.from_dict(dom.to_dict())
    np.testing.assert_array_equal(back.outside(_recording()), dom.outside(_recording()))
    with pytest.raises(DimensionError, match=r"deflection\[4\]: expected shape \(nj, 2\)"):
        ValidityDomain(deflection={4: [0.0, 1.0]}, torque={4: [0.0, 1.0]})
    with pytest.raises(ConfigError, match="the same levels"):
        ValidityDomain(deflection={4: [[0, 1]]}, torque={3: [[0, 1]]})
    with pytest.raises(ConfigError, match=r"\[min, max\]"):
        ValidityDomain(deflection={4: [[1, 0]]}, torque={4: [[0, 1]]})
    with pytest.raises(DataFileError, match="unknown entries"):
        ValidityDomain.from_dict({"deflections": {}})
    with pytest.raises(DimensionError, match="expected 2 joints"):
        dom.outside(Recording.from_arrays(np.zeros((5, 3)), fs=FS))


def test_identify_records_the_range_of_its_calibration():
    """The domain identify stores is the min/max of its processed calibration data, per level; a level never
    calibrated, or a payload heavier than any in calibration, lies outside; a model without one answers None."""
    import dataclasses

    from identification import identify
    from identification.excitation import FourierTrajectory
    from identification.signals import process_recording
    from identification.synthetic import noise_free_recording
    from vsadyn.sim import nominal_arm, true_arm

    traj = FourierTrajectory(0.1, [1.57, 0.0], [[0.3, -0.2, 0.1, 0.05, -0.25], [0.4, -0.3, 0.2, -0.1, -0.2]],
                             [[0.2, 0.1, -0.1, 0.05, -0.02], [-0.3, 0.2, 0.1, -0.05, 0.0]], 20.0)
    nominal, true = nominal_arm(), true_arm()
    recs = [noise_free_recording(true, traj, nominal=nominal, name="l4")]
    l3 = [noise_free_recording(true, traj, level=3, nominal=nominal, name="l3")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentificationWarning)
        res = identify(recs, nominal, other_levels={3: l3})
    dom = ValidityDomain.of(res.model)
    assert dom.levels == [3, 4]
    d4 = process_recording(recs[0]).deflection
    np.testing.assert_allclose(dom.deflection[4][:, 0], d4.min(axis=0))
    np.testing.assert_allclose(dom.deflection[4][:, 1], d4.max(axis=0))
    np.testing.assert_array_equal(dom.payload_mass, [0.0, 0.0])
    assert dom.outside(noise_free_recording(true, traj, level=2, nominal=nominal)).all()  # never calibrated
    assert dom.outside(recs[0]).mean() < 0.01  # the calibration's own raw samples: inside but for the filter
    n = recs[0].n_samples
    heavy = dataclasses.replace(recs[0], payload_mass=np.full(n, 1.0), payload_com=np.tile([0.25, 0.0, 0.0], (n, 1)))
    assert dom.outside(heavy, detail=True)["payload_mass"].all()
    assert ValidityDomain.of(nominal) is None
