"""Property-based tests of `Recording` validation and files (hypothesis).

Random recordings (sizes, joints, optional signals, values), then one defect at
a random place: each defect gets its own error type and a message naming the
field; a valid recording survives ``save``/``load`` bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsadyn import (
    DataFileError,
    DimensionError,
    NonFiniteError,
    Recording,
    SignalError,
    StiffnessLevelError,
    TimeAxisError,
)
from vsadyn.recording import MEASURED_JOINT_FIELDS, TRUTH_JOINT_FIELDS

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,  # the same examples on every run
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
JOINT_FIELDS = MEASURED_JOINT_FIELDS + TRUTH_JOINT_FIELDS
OPTIONAL = tuple(f for f in JOINT_FIELDS if f not in ("q", "dq"))


@st.composite
def recordings(draw) -> dict:
    """Keyword arguments of a valid recording: 1..60 samples, 1..7 joints, a random subset of signals."""
    n = draw(st.integers(1, 60))
    nj = draw(st.integers(1, 7))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    fs = draw(st.sampled_from([100.0, 500.0, 1000.0, 1234.5]))
    # strictly increasing time with jitter (not a perfect grid)
    t = np.cumsum(rng.uniform(0.5, 1.5, n)) / fs
    kw: dict = {"t": t, "q": rng.normal(size=(n, nj)), "dq": rng.normal(size=(n, nj)), "fs": fs}
    for f in draw(st.lists(st.sampled_from(OPTIONAL), unique=True, max_size=len(OPTIONAL))):
        kw[f] = rng.normal(size=(n, nj)) * 10.0 ** rng.integers(-3, 4)
    if draw(st.booleans()):
        kw["stiffness_level"] = rng.integers(1, 5, size=(n, nj)).astype(np.int8)
    if draw(st.booleans()):
        kw["label"] = rng.integers(0, 2, n).astype(np.int8)
        kw["contact_force"] = np.abs(rng.normal(size=n))
        kw["contact_link"] = rng.integers(-1, nj, n).astype(np.int8)
    if draw(st.booleans()):
        kw["extras"] = {"tau_dyn": rng.normal(size=(n, nj)), "flag": rng.integers(0, 3, n)}
    kw["meta"] = {"name": f"r{seed}", "seed": seed, "nested": {"levels": [1, 2], "note": "x"}}
    return kw


def _arrays_equal(a: Recording, b: Recording) -> None:
    for f in JOINT_FIELDS + ("t", "stiffness_level", "label", "contact_link", "contact_force", "contact_point"):
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None), f
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), f
    assert sorted(a.extras) == sorted(b.extras)
    for k in a.extras:
        assert a.extras[k].dtype == b.extras[k].dtype and a.extras[k].tobytes() == b.extras[k].tobytes()
    assert a.meta == b.meta and a.fs == b.fs


@SETTINGS
@given(kw=recordings())
def test_a_valid_recording_survives_save_and_load_bit_for_bit(kw, tmp_path):
    rec = Recording(**kw)
    path = rec.save(tmp_path / "r.npz")
    back = Recording.load(path)
    _arrays_equal(rec, back)
    assert back.save_bytes() == rec.save_bytes()


@SETTINGS
@given(kw=recordings(), data=st.data())
def test_nan_or_inf_anywhere_is_named(kw, data):
    fields = [f for f in JOINT_FIELDS if f in kw]
    f = data.draw(st.sampled_from(fields))
    a = kw[f].copy()
    k = data.draw(st.integers(0, a.shape[0] - 1))
    j = data.draw(st.integers(0, a.shape[1] - 1))
    a[k, j] = data.draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    kw[f] = a
    with pytest.raises(NonFiniteError, match=rf"^{f}: expected finite values, got .* at sample {k}, joint {j}$"):
        Recording(**kw)


@SETTINGS
@given(kw=recordings(), data=st.data())
def test_a_time_axis_that_does_not_increase_is_refused(kw, data):
    t = kw["t"].copy()
    if t.size < 2:
        t = np.r_[t, t[0]]  # a duplicated time
        kw = {**kw, "t": t, **{f: np.r_[kw[f], kw[f][-1:]] for f in JOINT_FIELDS if f in kw}}
        for f in ("stiffness_level", "label", "contact_force", "contact_link"):
            if f in kw:
                kw[f] = np.r_[kw[f], kw[f][-1:]]
        kw["extras"] = {k: np.r_[v, v[-1:]] for k, v in kw.get("extras", {}).items()}
    else:
        k = data.draw(st.integers(1, t.size - 1))
        t[k] = t[k - 1] - data.draw(st.sampled_from([0.0, 1e-9, 1.0]))  # duplicated or going back
        kw["t"] = t
    with pytest.raises(TimeAxisError, match="t: expected strictly increasing time"):
        Recording(**kw)


@SETTINGS
@given(kw=recordings(), data=st.data())
def test_a_wrong_shape_is_named(kw, data):
    n, nj = kw["q"].shape
    fields = [f for f in JOINT_FIELDS if f in kw and f != "q"]
    f = data.draw(st.sampled_from(fields))
    bad = data.draw(st.sampled_from([(n + 1, nj), (n, nj + 1), (n,), (n, nj, 1)]))
    kw[f] = np.zeros(bad)
    with pytest.raises(DimensionError, match=rf"^{f}: expected shape"):
        Recording(**kw)


@SETTINGS
@given(kw=recordings(), data=st.data())
def test_labels_and_levels_outside_their_domain(kw, data):
    n, nj = kw["q"].shape
    if data.draw(st.booleans()):
        lab = np.zeros(n, np.int8)
        lab[data.draw(st.integers(0, n - 1))] = data.draw(st.sampled_from([2, -1, 7]))
        with pytest.raises(SignalError, match="label: expected values 0 or 1"):
            Recording(**{**kw, "label": lab})
    else:
        lv = np.full((n, nj), 4, np.int8)
        bad = data.draw(st.sampled_from([0, 5, -3]))
        lv[data.draw(st.integers(0, n - 1)), data.draw(st.integers(0, nj - 1))] = bad
        with pytest.raises(StiffnessLevelError, match=rf"expected integer levels 1\.\.4, got \[{bad}\]"):
            Recording(**{**kw, "stiffness_level": lv})


@SETTINGS
@given(kw=recordings(), data=st.data())
def test_truncated_or_corrupted_bytes_are_a_data_file_error(kw, data, tmp_path):
    blob = Recording(**kw).save_bytes()
    cut = data.draw(st.integers(0, len(blob) - 1))
    p = tmp_path / "cut.npz"
    if data.draw(st.booleans()):
        p.write_bytes(blob[:cut])  # truncated
    else:
        b = bytearray(blob)
        b[cut] ^= 0xFF  # one corrupted byte
        p.write_bytes(bytes(b))
    try:
        back = Recording.load(p)
    except DataFileError:
        return
    except (DimensionError, NonFiniteError, TimeAxisError, SignalError, StiffnessLevelError):
        return  # the flipped byte landed in a value: validation names it
    # a byte no checksum covers (a zip timestamp, say) may leave a readable file: it is then a valid recording
    assert isinstance(back, Recording) and back.n_samples == kw["t"].size
