"""A user's own data: `Recording.from_arrays`, the tabular reader and writer, the guide's and the README's examples."""

from __future__ import annotations

import ast
import gzip
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vsadyn import (
    ConfigError,
    DataFileError,
    DimensionError,
    NonFiniteError,
    Recording,
    SignalError,
    StiffnessLevelError,
    TimeAxisError,
)
from vsadyn.recording import FS_RTOL, causal_velocity
from vsadyn.sim.sensors import VelocityEstimator

ROOT = Path(__file__).resolve().parents[1]
FS = 500.0
N = 400
#: float64 round trip through text and through a unit conversion
RTOL = 1e-12


def _arrays(seed: int = 0, n: int = N) -> dict[str, np.ndarray]:
    """A 2-joint log in degrees: angles, reference, motor angle, torques, levels and a label."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    q = np.c_[30 * np.sin(2 * t), 20 * np.cos(3 * t)] + 0.01 * rng.standard_normal((n, 2))
    label = np.zeros(n, dtype=np.int8)
    label[150:180] = 1
    return {
        "q": q,
        "q_ref": q + 0.1,
        "theta": q + 0.5 * rng.standard_normal((n, 2)),
        "tau_J": rng.standard_normal((n, 2)),
        "tau_m": rng.standard_normal((n, 2)),
        "label": label,
    }


def _deg(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: (np.deg2rad(v) if k in ("q", "q_ref", "theta") else v) for k, v in a.items()}


# ----------------------------------------------------------------------------- from_arrays
def test_from_arrays_degrees_equal_radians():
    a = _arrays()
    deg = Recording.from_arrays(fs=FS, units="deg", **a)
    rad = Recording.from_arrays(fs=FS, units="rad", **_deg(a))
    for name in ("q", "dq", "q_ref", "theta", "tau_J", "tau_m"):
        np.testing.assert_allclose(getattr(deg, name), getattr(rad, name), rtol=RTOL, atol=1e-15, err_msg=name)
    np.testing.assert_array_equal(deg.label, rad.label)
    np.testing.assert_array_equal(deg.tau_J, a["tau_J"])  # torques are not angles
    # a given dq is converted like q
    dq_deg = np.gradient(a["q"], axis=0) * FS
    with_dq = Recording.from_arrays(a["q"], dq=dq_deg, fs=FS, units="deg")
    np.testing.assert_allclose(with_dq.dq, np.deg2rad(dq_deg), rtol=RTOL)
    assert deg.meta["source_units"] == "deg" and rad.meta["source_units"] == "rad"


def test_from_arrays_velocity_is_a_causal_backward_difference():
    q = np.deg2rad(_arrays()["q"])
    rec = Recording.from_arrays(q, fs=FS)
    expected = np.zeros_like(q)
    for k in range(1, N):  # the independent computation: one difference per sample
        expected[k] = (q[k] - q[k - 1]) * FS
    np.testing.assert_allclose(rec.dq, expected, rtol=1e-12, atol=1e-12)
    assert rec.meta["dq_source"] == "backward difference"
    for k in (1, 57, 200, N - 1):
        changed = q.copy()
        changed[k:] += np.random.default_rng(k).standard_normal(changed[k:].shape)
        other = Recording.from_arrays(changed, fs=FS)
        np.testing.assert_array_equal(other.dq[:k], rec.dq[:k])
        assert not np.array_equal(other.dq[k], rec.dq[k])


def test_from_arrays_low_passed_velocity_equals_the_sensor_stepped_online():
    q = np.deg2rad(_arrays()["q"])
    fc = 40.0
    rec = Recording.from_arrays(q, fs=FS, velocity_cutoff=fc)
    est = VelocityEstimator(q[0], FS, fc)
    online = np.stack([est.v.copy()] + [est.step(x).copy() for x in q[1:]])
    np.testing.assert_allclose(rec.dq, online, rtol=1e-12, atol=1e-12)
    assert "low-pass 40 Hz" in rec.meta["dq_source"]


def test_from_arrays_velocity_over_dropped_samples_equals_the_sensor():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.standard_normal((N, 2)), axis=0) * 1e-3
    valid = rng.random(N) > 0.2
    valid[0] = True
    q = x.copy()
    for k in range(1, N):  # a dropped sample repeats the last received reading
        if not valid[k]:
            q[k] = q[k - 1]
    fc = 100.0
    rec = Recording.from_arrays(q, fs=FS, valid=valid, velocity_cutoff=fc)
    est = VelocityEstimator(q[0], FS, fc)
    out, last = [est.v.copy()], 0
    for k in range(1, N):
        out.append(est.step_over(q[k], np.full(2, float(k - last)), np.full(2, bool(valid[k]))).copy())
        last = k if valid[k] else last
    np.testing.assert_allclose(rec.dq, np.stack(out), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(rec.valid, valid)
    # no low-pass: the difference over the gap, held while samples are missing
    plain = causal_velocity(q, FS, valid=valid)
    k = int(np.flatnonzero(~valid[1:])[0]) + 1
    nxt = k + int(np.argmax(valid[k:]))
    assert plain[k] == pytest.approx(plain[k - 1])
    np.testing.assert_allclose(plain[nxt], (q[nxt] - q[k - 1]) * FS / (nxt - (k - 1)), rtol=1e-12)


def test_from_arrays_time_from_fs_from_t_or_both():
    q = _arrays()["q"]
    by_fs = Recording.from_arrays(q, fs=FS)
    np.testing.assert_allclose(by_fs.t, np.arange(N) / FS, rtol=0, atol=0)
    by_t = Recording.from_arrays(q, t=0.25 + np.arange(N) / FS)
    assert by_t.fs == pytest.approx(FS, rel=1e-12)
    assert by_t.t[0] == 0.25
    both = Recording.from_arrays(q, t=np.arange(N) / FS, fs=FS * (1 + 0.5 * FS_RTOL))
    assert both.fs == FS * (1 + 0.5 * FS_RTOL)
    with pytest.raises(TimeAxisError, match=r"fs=1000 Hz and t disagree: t's median step is 0\.002 s \(500 Hz\)"):
        Recording.from_arrays(q, t=np.arange(N) / FS, fs=2 * FS)
    # sampling jitter is kept in t; a gap is refused and the message says what to do
    jitter = np.arange(N) / FS + np.random.default_rng(0).uniform(-0.2, 0.2, N) / FS
    assert np.array_equal(Recording.from_arrays(q, t=jitter).t, jitter)
    gap = np.arange(N) / FS
    gap[100:] += 1.0 / FS
    with pytest.raises(TimeAxisError, match=r"uniform rate of 500 Hz.*t\[99\].*t\[100\].*valid=False"):
        Recording.from_arrays(q, t=gap)
    assert Recording.from_arrays(q, t=gap, step_tolerance=1.5).n_samples == N
    with pytest.raises(TimeAxisError, match="expected t .* or fs"):
        Recording.from_arrays(q)


def test_a_rate_in_whole_hz_survives_times_written_with_a_few_decimals(tmp_path, pd):
    """A 1 kHz log whose times were printed to 6 decimals reads as exactly 1000 Hz (not 999.9999999999991),
    so a detector fitted on it accepts recordings at 1000.0 Hz; a rate that is not whole is kept as it is."""
    from vsadyn.io import read_table

    q = np.zeros((3000, 2))
    t = np.round(np.arange(3000) * 1e-3, 6)
    assert 1.0 / float(np.median(np.diff(t))) != 1000.0
    assert Recording.from_arrays(q, t=t).fs == 1000.0
    pd.DataFrame({"time": [f"{x:.6f}" for x in t], "q1": q[:, 0], "q2": q[:, 1]}).to_csv(tmp_path / "log.csv",
                                                                                          index=False)
    assert read_table(tmp_path / "log.csv", {"t": "time", "q": ["q1", "q2"]}).fs == 1000.0
    assert Recording.from_arrays(q, t=np.arange(3000) / 333.5).fs == pytest.approx(333.5, rel=1e-12)


def test_from_arrays_level_forms():
    q = _arrays()["q"]
    one = Recording.from_arrays(q, fs=FS, stiffness_level=3).stiffness_level
    per_joint = Recording.from_arrays(q, fs=FS, stiffness_level=[3, 3]).stiffness_level
    full = Recording.from_arrays(q, fs=FS, stiffness_level=np.full((N, 2), 3.0)).stiffness_level
    assert one.dtype == np.int8 and one.shape == (N, 2)
    np.testing.assert_array_equal(one, per_joint)
    np.testing.assert_array_equal(one, full)
    mixed = Recording.from_arrays(q, fs=FS, stiffness_level=(4, 2)).stiffness_level
    np.testing.assert_array_equal(mixed, np.tile([4, 2], (N, 1)))
    # a single-joint robot: per-sample levels of shape (N,)
    lv = np.where(np.arange(N) < N // 2, 4, 2)
    single = Recording.from_arrays(q[:, 0], fs=FS, stiffness_level=lv)
    np.testing.assert_array_equal(single.stiffness_level[:, 0], lv)
    with pytest.raises(DimensionError, match=r"an int .*, 2 per-joint values, or shape \(400, 2\); got shape \(3,\)"):
        Recording.from_arrays(q, fs=FS, stiffness_level=[1, 2, 3])
    with pytest.raises(StiffnessLevelError, match=r"got \[5\]"):
        Recording.from_arrays(q, fs=FS, stiffness_level=[4, 5])


def test_from_arrays_lists_and_single_joint_shapes(tmp_path):
    q = [0.0, 0.1, 0.3, 0.6]
    rec = Recording.from_arrays(q, fs=10.0, tau_J=[1.0, 2.0, 3.0, 4.0], label=[False, True, True, False])
    assert rec.q.shape == (4, 1) and rec.tau_J.shape == (4, 1)
    np.testing.assert_allclose(rec.dq[:, 0], [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(rec.label, [0, 1, 1, 0])
    assert rec.label.dtype == np.int8
    back = Recording.load(rec.save(tmp_path / "r.npz"))  # meta stays JSON
    np.testing.assert_array_equal(back.q, rec.q)
    assert back.meta == rec.meta


_Q2 = np.zeros((100, 2))


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"q": _Q2, "fs": FS, "units": "grad"}, ConfigError, r"units: expected one of \['rad', 'deg'\].*got 'grad'"),
        ({"q": _Q2, "fs": FS, "units": None}, ConfigError, r"units: expected one of \['rad', 'deg'\]"),
        ({"q": np.zeros((10, 2, 2)), "fs": FS}, DimensionError,
         r"q: expected shape \(N, nj\), or \(N,\) for one joint"),
        ({"q": np.zeros((0, 2)), "fs": FS}, DimensionError, r"q: expected at least one sample"),
        ({"q": [[0.0, 1.0], [2.0]], "fs": FS}, DimensionError, r"q: expected a rectangular array, got a ragged"),
        ({"q": [["a", "b"], ["c", "d"]], "fs": FS}, SignalError, r"q: expected numbers, got an array of dtype <U1"),
        ({"q": _Q2, "fs": FS, "tau_J": np.zeros((100, 3))}, DimensionError,
         r"tau_J: expected shape \(100, 2\) like q, got \(100, 3\)"),
        ({"q": _Q2, "fs": FS, "tau_m": np.zeros(100)}, DimensionError,
         r"tau_m: expected shape \(100, 2\) like q, got \(100,\)"),
        ({"q": np.where(np.arange(200).reshape(100, 2) == 11, np.nan, 0.0), "fs": FS}, NonFiniteError,
         r"q: expected finite values, got nan at sample 5, joint 1"),
        ({"q": _Q2, "fs": FS, "label": np.r_[np.zeros(98), 2, -1]}, SignalError,
         r"label: expected 0 or 1 \(or booleans\), got values \[-1\.0, 2\.0\] \(first at sample 98\)"),
        ({"q": _Q2, "fs": FS, "label": np.zeros(99)}, DimensionError, r"label: expected shape \(100,\), got \(99,\)"),
        ({"q": _Q2, "fs": FS, "valid": np.full(100, 3)}, SignalError, r"valid: expected booleans.*got values \[3\]"),
        ({"q": _Q2, "fs": -1.0}, TimeAxisError, r"fs: expected a positive sampling rate"),
        ({"q": _Q2, "t": np.r_[np.arange(50), np.arange(50)] / FS}, TimeAxisError,
         r"t: expected strictly increasing time, got t\[50\]=0\.0 <= t\[49\]=0\.098"),
        ({"q": _Q2, "t": np.arange(99) / FS}, DimensionError, r"t: expected shape \(100,\) like q's samples"),
        ({"q": _Q2, "t": np.r_[np.arange(99) / FS, np.inf]}, NonFiniteError,
         r"t: expected finite times, got inf at sample 99"),
        ({"q": _Q2[:1], "t": [0.0]}, TimeAxisError, r"one sample gives no rate; pass fs"),
        ({"q": _Q2, "fs": FS, "dq": _Q2, "velocity_cutoff": 50.0}, ConfigError,
         r"velocity_cutoff: applies to the derived dq only"),
        ({"q": _Q2, "fs": FS, "velocity_cutoff": 0.0}, ConfigError, r"velocity_cutoff: expected a positive cut-off"),
        ({"q": _Q2, "fs": FS, "step_tolerance": 0.0}, ConfigError, r"step_tolerance: expected a positive share"),
        ({"q": _Q2, "fs": FS, "meta": ["x"]}, ConfigError, r"meta: expected a dict, got list"),
        ({"q": _Q2, "fs": FS, "extras": [1.0]}, ConfigError, r"extras: expected a dict of named arrays"),
        ({"q": _Q2, "fs": FS, "extras": {"x": np.zeros(7)}}, DimensionError,
         r"extras\['x'\]: expected shape \(N,\) or \(N, nj\)"),
    ],
    ids=[
        'unknown units', 'units None', 'q 3-D', 'no samples', 'ragged q', 'q of strings', 'tau_J joints',
        'tau_m 1-D for 2 joints', 'NaN in q', 'label not 0/1', 'label length', 'valid not 0/1', 'negative fs',
        'time going back', 't length', 'infinite time', 'one sample without fs', 'cut-off with dq',
        'zero cut-off', 'zero step tolerance', 'meta a list', 'extras a list', 'extra of the wrong length',
    ],
)
def test_from_arrays_bad_input(kwargs, exc, match):
    kw = dict(kwargs)
    with pytest.raises(exc, match=match):
        Recording.from_arrays(kw.pop("q"), **kw)


# ----------------------------------------------------------------------------- tables
@pytest.fixture
def pd():
    return pytest.importorskip("pandas")


def _recording() -> Recording:
    a = _arrays(1)
    rng = np.random.default_rng(2)
    valid = np.ones(N, dtype=bool)
    valid[[40, 41, 300]] = False
    return Recording.from_arrays(
        t=0.5 + np.arange(N) / FS + rng.uniform(-0.1, 0.1, N) / FS, units="deg", stiffness_level=(4, 2), valid=valid,
        tau_ext=rng.standard_normal((N, 2)), extras={"tau_dyn": rng.standard_normal((N, 2)), "temp": rng.random(N)},
        meta={"name": "original"}, **a,
    )


def _assert_same(back: Recording, rec: Recording, rtol: float = 0.0) -> None:
    for name in ("t", "q", "dq", "theta", "tau_J", "tau_m", "q_ref", "tau_ext"):
        np.testing.assert_allclose(getattr(back, name), getattr(rec, name), rtol=rtol, atol=0, err_msg=name)
    for name in ("label", "valid", "stiffness_level"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name), err_msg=name)
    assert sorted(back.extras) == sorted(rec.extras)
    for k, v in rec.extras.items():
        np.testing.assert_allclose(back.extras[k], v, rtol=rtol, atol=0, err_msg=k)
    assert back.fs == pytest.approx(rec.fs, rel=1e-9)


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz", ".parquet"])
def test_table_round_trip_default_layout(tmp_path, pd, suffix):
    from vsadyn.io import default_columns, read_table, write_table

    rec = _recording()
    path = write_table(rec, tmp_path / f"log{suffix}")
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"log{suffix}"]  # no temporary file left
    back = read_table(path)
    _assert_same(back, rec)  # the numbers survive text exactly
    assert back.meta["name"] == "log" and back.meta["source"] == f"log{suffix}"
    assert back.meta["columns"] == default_columns(rec)
    assert back.meta["dq_source"] == "given"


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_table_round_trip_own_columns_in_degrees(tmp_path, pd, suffix):
    from vsadyn.io import read_table, write_table

    rec = _recording()
    cols = {"t": "time", "q": ["q1", "q2"], "dq": ["qd1", "qd2"], "theta": ["m1", "m2"], "tau_J": ["tau1", "tau2"],
            "tau_m": ["cur1", "cur2"], "q_ref": ["qr1", "qr2"], "tau_ext": ["te1", "te2"], "label": "contact",
            "valid": "ok", "stiffness_level": ["k1", "k2"], "extras": {"tau_dyn": ["dyn1", "dyn2"], "temp": "T"}}
    path = write_table(rec, tmp_path / f"own{suffix}", cols, units="deg")
    frame = pd.read_csv(path) if suffix == ".csv" else pd.read_parquet(path)
    np.testing.assert_allclose(frame["q2"].to_numpy(), np.rad2deg(rec.q[:, 1]), rtol=RTOL)
    back = read_table(path, cols, units="deg")
    _assert_same(back, rec, rtol=RTOL)
    # time in ms, a constant label and constant levels for a file without those columns
    frame = frame.assign(time=frame["time"] * 1000.0)
    frame.to_csv(tmp_path / "ms.csv", index=False)
    ms = read_table(tmp_path / "ms.csv", {"t": "time", "q": ["q1", "q2"]}, units="deg", time_unit="ms", label=0,
                    stiffness_level=[4, 2])
    np.testing.assert_allclose(ms.t, rec.t, rtol=RTOL)
    assert ms.n_events == 0 and ms.label.shape == (N,)
    np.testing.assert_array_equal(ms.stiffness_level, rec.stiffness_level)


def test_table_without_time_column_needs_fs_and_derives_dq(tmp_path, pd):
    from vsadyn.io import read_table

    q = np.deg2rad(_arrays()["q"])
    pd.DataFrame({"a": q[:, 0], "b": q[:, 1]}).to_csv(tmp_path / "q.csv", index=False)
    rec = read_table(tmp_path / "q.csv", {"q": ["a", "b"]}, fs=FS)
    np.testing.assert_allclose(rec.dq, Recording.from_arrays(q, fs=FS).dq, rtol=RTOL)
    np.testing.assert_allclose(rec.t, np.arange(N) / FS)


def _user_frame(pd):
    a = _arrays(4, n=60)
    return pd.DataFrame({"time": np.arange(60) / FS, "q1": a["q"][:, 0], "q2": a["q"][:, 1], "tau1": a["tau_J"][:, 0],
                         "tau2": a["tau_J"][:, 1], "contact": a["label"]})


COLUMNS = {"t": "time", "q": ["q1", "q2"], "tau_J": ["tau1", "tau2"], "label": "contact"}


def _csv(frame, path):
    frame.to_csv(path, index=False)
    return path


def _set(frame, column, row, value):
    out = frame.astype({column: object})
    out.loc[row, column] = value
    return out


def _swap_times(frame):
    out = frame.copy()
    out.loc[[9, 10], "time"] = out.loc[[10, 9], "time"].to_numpy()
    return out


def _truncated(data: bytes) -> bytes:
    return data[: len(data) // 2]


# mutation: (frame, folder) -> (path, keyword overrides)
BAD_TABLES = [
    ("missing column", lambda f, d: (_csv(f.drop(columns="q2"), d / "t.csv"), {}), DataFileError,
     r"t\.csv: missing columns \['q2'\]; the file has columns \['time', 'q1', 'tau1', 'tau2', 'contact'\]"),
    ("pattern is not expanded", lambda f, d: (_csv(f, d / "t.csv"), {"columns": {"q": ["q{j}"]}}), DataFileError,
     r"missing columns \['q\{j\}'\] \(a name with '\{j\}' is not a pattern"),
    ("wrong units flag", lambda f, d: (_csv(f, d / "t.csv"), {"units": "degrees"}), ConfigError,
     r"t\.csv: units: expected one of \['rad', 'deg'\].*got 'degrees'"),
    ("wrong time unit", lambda f, d: (_csv(f, d / "t.csv"), {"time_unit": "min"}), ConfigError,
     r"time_unit: expected one of \['s', 'ms', 'us', 'ns'\]"),
    ("non-monotonic time", lambda f, d: (_csv(_swap_times(f), d / "t.csv"), {}), TimeAxisError,
     r"t\.csv: column 'time': expected strictly increasing time, got 0\.018 at data row 11 after 0\.02 at data row 10"),
    ("label not 0/1", lambda f, d: (_csv(_set(_set(f, "contact", 5, 2), "contact", 7, -1), d / "t.csv"), {}),
     SignalError,
     r"t\.csv: column 'contact': expected label values 0 or 1, got \[-1\.0, 2\.0\] \(first at data row 6\)"),
    ("constant label not 0/1", lambda f, d: (_csv(f, d / "t.csv"), {"columns": {"q": ["q1", "q2"]}, "label": 3}),
     ConfigError, r"label: expected 0 or 1"),
    ("label twice", lambda f, d: (_csv(f, d / "t.csv"), {"label": 0}), ConfigError,
     r"label: given both as a column \('contact'\) and as a constant"),
    ("non-numeric cell", lambda f, d: (_csv(_set(f, "q1", 2, "abc"), d / "t.csv"), {}), DataFileError,
     r"t\.csv: column 'q1': expected numbers, got 'abc' at data row 3"),
    ("missing cell", lambda f, d: (_csv(_set(f, "tau2", 4, None), d / "t.csv"), {}), NonFiniteError,
     r"t\.csv: column 'tau2': expected finite values, got nan at data row 5"),
    ("row longer than the header", lambda f, d: (_write(d / "t.csv", _csv(f, d / "x.csv").read_text()
                                                        + "1,2,3,4,5,6,7\n"), {}), DataFileError,
     r"t\.csv: not a readable csv table"),
    ("duplicate column", lambda f, d: (_write(d / "t.csv", "time,q1,q1\n0,1,2\n"), {}), DataFileError,
     r"t\.csv: duplicate columns \['q1'\]"),
    ("empty file", lambda f, d: (_write(d / "t.csv", ""), {}), DataFileError, r"t\.csv: empty file"),
    ("blank file", lambda f, d: (_write(d / "t.csv", "\n\n"), {}), DataFileError,
     r"t\.csv: empty file \(no header row\)"),
    ("header only", lambda f, d: (_write(d / "t.csv", "time,q1,q2,tau1,tau2,contact\n"), {}), DataFileError,
     r"t\.csv: header present but no data rows"),
    ("empty parquet", lambda f, d: (_write(d / "t.parquet", ""), {}), DataFileError, r"t\.parquet: empty file"),
    ("corrupted parquet", lambda f, d: (_corrupt(f, d / "t.parquet"), {}), DataFileError,
     r"t\.parquet: not a readable parquet table \(truncated or corrupted\?\)"),
    ("corrupted csv.gz", lambda f, d: (_write_bytes(d / "t.csv.gz", _truncated(gzip.compress(f.to_csv().encode()))),
                                       {}), DataFileError, r"t\.csv\.gz: not a readable csv table"),
    ("not a file", lambda f, d: (d / "absent.csv", {}), DataFileError, r"absent\.csv: no such file"),
    ("unknown suffix", lambda f, d: (_csv(f, d / "t.txt"), {}), ConfigError,
     r"t\.txt: cannot tell the format.*pass fmt="),
    ("typo in a field", lambda f, d: (_csv(f, d / "t.csv"), {"columns": {**COLUMNS, "tau_j": ["tau1", "tau2"]}}),
     ConfigError, r"t\.csv: columns: unknown fields \['tau_j'\]"),
    ("one name too few", lambda f, d: (_csv(f, d / "t.csv"), {"columns": {**COLUMNS, "tau_J": ["tau1"]}}),
     ConfigError, r"columns\['tau_J'\]: expected 2 column names \(one per joint, as for q\), got 1"),
    ("no q", lambda f, d: (_csv(f, d / "t.csv"), {"columns": {"t": "time"}}), ConfigError, r"expected a 'q' entry"),
    ("no time and no fs", lambda f, d: (_csv(f, d / "t.csv"), {"columns": {"q": ["q1", "q2"]}}), TimeAxisError,
     r"t\.csv: expected t .* or fs"),
    ("level outside 1..4", lambda f, d: (_csv(f, d / "t.csv"), {"stiffness_level": 7}), StiffnessLevelError,
     r"t\.csv: stiffness_level: expected integer levels 1\.\.4, got \[7\]"),
    ("no layout without columns", lambda f, d: (_csv(f, d / "t.csv"), {"columns": None}), DataFileError,
     r"no columns= given and no column 'q\[0\]'"),
]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _write_bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _corrupt(frame, path: Path) -> Path:
    frame.to_parquet(path, index=False)
    return _write_bytes(path, _truncated(path.read_bytes()))


@pytest.mark.parametrize("mutation, exc, match", [c[1:] for c in BAD_TABLES], ids=[c[0] for c in BAD_TABLES])
def test_read_table_bad_input(tmp_path, pd, mutation, exc, match):
    from vsadyn.io import read_table

    path, over = mutation(_user_frame(pd), tmp_path)
    kw = {"columns": COLUMNS, **over}
    with pytest.raises(exc, match=match) as info:
        read_table(path, kw.pop("columns"), **kw)
    assert path.name in str(info.value)


def test_write_table_bad_input(tmp_path, pd):
    from vsadyn.io import write_table

    rec = Recording.from_arrays(np.zeros((10, 2)), fs=FS)
    with pytest.raises(SignalError, match=r"columns\['tau_J'\]: the recording has no tau_J"):
        write_table(rec, tmp_path / "w.csv", {"q": ["a", "b"], "tau_J": ["c", "d"]})
    with pytest.raises(ConfigError, match=r"columns: each column may feed one field, got \['a'\] more than once"):
        write_table(rec, tmp_path / "w.csv", {"q": ["a", "b"], "dq": ["a", "c"]})
    with pytest.raises(ConfigError, match=r"units: expected one of"):
        write_table(rec, tmp_path / "w.csv", units="turns")
    with pytest.raises(ConfigError, match=r"fmt: expected one of \['csv', 'parquet'\]"):
        write_table(rec, tmp_path / "w.csv", fmt="xlsx")
    assert list(tmp_path.iterdir()) == []


def test_tabular_names_the_optional_extra_without_pandas(tmp_path, monkeypatch):
    from vsadyn.io import read_table, write_table

    (tmp_path / "t.csv").write_text("q\n0\n")
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match=r"pip install 'vsa-collision\[io\]'"):
        read_table(tmp_path / "t.csv", {"q": "q"}, fs=FS)
    with pytest.raises(ImportError, match=r"pip install 'vsa-collision\[io\]'"):
        write_table(Recording.from_arrays([0.0], fs=FS), tmp_path / "w.csv")


def test_import_vsadyn_and_vsadyn_io_stay_light():
    code = "import sys, vsadyn, vsadyn.io; print(sorted({'pandas', 'pyarrow', 'vsadyn.sim'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


# ----------------------------------------------------------------------------- the README and the guide
def _python_blocks(path: Path, heading: str) -> list[str]:
    """The ``python`` code blocks of the section ``heading`` of a Markdown file (up to the next heading)."""
    text = path.read_text()
    m = re.search(rf"^#+ {re.escape(heading)}\n(.*?)(?=^#+ |\Z)", text, flags=re.S | re.M)
    assert m, f"{path.name}: no section {heading!r}"
    return re.findall(r"^```python\n(.*?)^```", m.group(1), flags=re.S | re.M)


def _run_block(code: str, where: str, tmp_path, monkeypatch, capsys) -> list[str]:
    imported = set(re.findall(r"^(?:from|import) ([\w.]+)", code, flags=re.M))
    assert imported <= {"numpy", "vsadyn", "vsadyn.metrics", "observers", "learned"}, imported  # not the studies
    monkeypatch.chdir(tmp_path)
    exec(compile(code, where, "exec"), {"__name__": "__example__"})
    return capsys.readouterr().out.strip().splitlines()


def test_guide_own_data_example_runs(tmp_path, monkeypatch, capsys):
    blocks = _python_blocks(ROOT / "docs" / "guide" / "own-robot.md", "Your own robot and data")
    assert len(blocks) == 1, f"expected one python block under 'Your own robot and data', got {len(blocks)}"
    assert len([ln for ln in blocks[0].splitlines() if ln.strip()]) <= 20
    lines = _run_block(blocks[0], "docs/guide/own-robot.md", tmp_path, monkeypatch, capsys)
    assert lines[0].split("\t") == ["cf_ms", "events", "DFn", "DD_mean_ms", "FA_per_hour_free"]
    rows = [ln.split("\t") for ln in lines[1:]]
    assert [r[0] for r in rows] == ["0.0", "10.0"]
    assert all(r[1] == "20" for r in rows)  # the example's 20 collisions
    assert int(rows[1][2]) < 10  # with a 10 ms filter it detects most of them


def test_readme_first_example_runs(tmp_path, monkeypatch, capsys):
    blocks = _python_blocks(ROOT / "README.md", "A first example")
    assert len(blocks) == 1, f"expected one python block under 'A first example', got {len(blocks)}"
    assert len([ln for ln in blocks[0].splitlines() if ln.strip()]) <= 14
    lines = _run_block(blocks[0], "README.md: A first example", tmp_path, monkeypatch, capsys)
    point = ast.literal_eval(lines[-1])
    assert point["events"] == 20  # a collision every 3 s in the second minute
    assert point["DFn"] < 5 and point["FA_per_hour"] < 10.0  # within the budget, most collisions detected
