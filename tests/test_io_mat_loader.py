"""The loader of the MAD-CNN authors' ``.mat`` recordings (`vsadyn.io.madcnn`) and the study on them
(``studies.compare --data-mat``).

The authors' files cannot be reached from the tests: each test writes small files in exactly their layout
(`scipy.io.savemat`, variable ``Expri_Data``, one row per sample at 1 kHz; columns: joint torques 0-1, link
positions 2-3, two undocumented columns 4-5, link references 6-7, collision label 8). The motion is a smooth
multi-sine of the simulated arm's nominal model; the torques are its inverse dynamics plus joint friction,
noise and, in the collision files, raised-cosine external torques whose label is 1 while they exceed a switch
threshold.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from studies import compare, madcnn_data
from vsadyn.metrics import validate_results
from vsadyn.errors import (
    ConfigError,
    DataFileError,
    DimensionError,
    NonFiniteError,
    SignalError,
    StiffnessLevelError,
)
from vsadyn.events import event_runs
from vsadyn.io.madcnn import (
    MADCNN_FILES,
    MADCNN_FS,
    MADCNN_OPTIONAL_FILES,
    load_madcnn_file,
    madcnn_protocol,
    parse_madcnn_name,
)
from vsadyn.sim import nominal_arm
from vsadyn.twolink import TwoLinkParams, rnea

FS = MADCNN_FS
DUR_S = 20.0
N = int(DUR_S * FS)
ARM = nominal_arm()
PARAMS = TwoLinkParams.from_model(ARM)
#: events in a collision file: onsets [s], raised-cosine external torque [N m] of this length [s]
ONSETS_S = (2.0, 5.0, 8.0, 11.0, 14.0, 17.0)
BUMP_S, BUMP_NM, SWITCH_NM = 0.2, 5.0, 0.5
TAU_NOISE = 0.02  # [N m]
ENCODER = 2.0 * math.pi / 2**18  # [rad]


def _trajectory(seed: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A multi-sine inside the paper's joint space: q, q', q'' of shape (len(t), 2) [rad, rad/s, rad/s^2]."""
    rng = np.random.default_rng(seed)
    centre = np.array([math.pi / 2, 0.3])
    amp = np.array([[0.45, 0.2, 0.08], [0.6, 0.25, 0.1]])
    freq = np.array([[0.13, 0.31, 0.71], [0.17, 0.41, 0.83]])
    ph = rng.uniform(0, 2 * math.pi, size=(2, 3))
    w = 2 * math.pi * freq
    arg = w[None] * t[:, None, None] + ph[None]
    q = centre + np.sum(amp * np.sin(arg), axis=2)
    dq = np.sum(amp * w * np.cos(arg), axis=2)
    ddq = -np.sum(amp * w**2 * np.sin(arg), axis=2)
    return q, dq, ddq


def _columns(seed: int, link: int | None, n: int = N, deg: bool = False) -> np.ndarray:
    """``Expri_Data`` of one file: (n, 9), the authors' columns."""
    t = np.arange(n) / FS
    q, dq, ddq = _trajectory(seed, t)
    q_ref, _, _ = _trajectory(seed, t + 0.01)  # the reference leads the link by 10 ms
    rng = np.random.default_rng(1000 + seed)
    tau = rnea(PARAMS, q, dq, ddq) + ARM.link_friction.torque(dq) + rng.normal(0.0, TAU_NOISE, (n, 2))
    label = np.zeros(n)
    if link is not None:
        ext = np.zeros(n)
        for on in ONSETS_S:
            k0, k1 = int(on * FS), int((on + BUMP_S) * FS)
            if k1 < n:
                ext[k0:k1] = BUMP_NM * 0.5 * (1 - np.cos(2 * math.pi * np.arange(k1 - k0) / (k1 - k0)))
        tau[:, 0] += ext  # a hit on link 1 loads joint 1; on link 2, both joints
        if link == 1:
            tau[:, 1] += 0.6 * ext
        label = (ext > SWITCH_NM).astype(np.float64)
    q_meas = ENCODER * np.round(q / ENCODER)
    scale = 180.0 / math.pi if deg else 1.0
    cols = np.zeros((n, 9))
    cols[:, 0:2] = tau
    cols[:, 2:4] = q_meas * scale
    cols[:, 4] = 0.1 * tau[:, 0] + 3.0  # undocumented columns: any values
    cols[:, 5] = -q_meas[:, 1]
    cols[:, 6:8] = q_ref * scale
    cols[:, 8] = label
    return cols


def _write(path: Path, cols: np.ndarray, **kw) -> Path:
    scipy.io.savemat(str(path), {"Expri_Data": cols}, **kw)
    return path


@pytest.fixture(scope="module")
def mat_dir(tmp_path_factory) -> Path:
    """The authors' folder in miniature: every protocol file (20 s each), the extra file, and two strangers."""
    d = tmp_path_factory.mktemp("madcnn")
    for i, (stem, split, level, link) in enumerate(MADCNN_FILES + MADCNN_OPTIONAL_FILES):
        _write(d / f"{stem}.mat", _columns(i, link))
    _write(d / "Testing_5mins_C1_with_load_highest_stiff.mat", _columns(99, 0))
    (d / "README.txt").write_text("not a recording")
    return d


NAME = "Testing_5mins_C2_no_load_3rd_stiff_clear_label"


def test_mat_loader_fields_equal_the_columns_written(tmp_path):
    cols = _columns(3, 1)
    rec = load_madcnn_file(_write(tmp_path / f"{NAME}.mat", cols))
    assert rec.fs == 1000.0 and rec.n_samples == N and rec.n_joints == 2
    np.testing.assert_array_equal(rec.t, np.arange(N) / 1000.0)
    np.testing.assert_array_equal(rec.tau_J, cols[:, 0:2])
    np.testing.assert_array_equal(rec.q, cols[:, 2:4])
    np.testing.assert_array_equal(rec.q_ref, cols[:, 6:8])
    np.testing.assert_array_equal(rec.label, cols[:, 8].astype(np.int8))
    np.testing.assert_array_equal(rec.extras["col4"], cols[:, 4])
    np.testing.assert_array_equal(rec.extras["col5"], cols[:, 5])
    # causal backward differences: dq of q (the default), dq_ref of q_ref, ddq_ref of dq_ref; 0 at sample 0
    np.testing.assert_allclose(rec.dq[1:], np.diff(cols[:, 2:4], axis=0) * 1000.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.dq_ref[1:], np.diff(cols[:, 6:8], axis=0) * 1000.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.ddq_ref[1:], np.diff(rec.dq_ref, axis=0) * 1000.0, rtol=0, atol=1e-6)
    assert not rec.dq[0].any() and not rec.dq_ref[0].any() and not rec.ddq_ref[0].any()
    assert rec.stiffness_level.shape == (N, 2) and np.all(rec.stiffness_level == 3)
    assert rec.theta is None and rec.tau_m is None and rec.tau_ext is None
    assert rec.n_events == len(ONSETS_S)
    m = rec.meta
    assert (m["name"], m["file"], m["split"], m["level"], m["link"], m["free"]) == (
        NAME, f"{NAME}.mat", "test_collision", 3, 1, False)
    assert m["n_events"] == len(ONSETS_S) and m["n_columns"] == 9 and len(m["source_sha256"]) == 64
    json.dumps(m)  # the meta is JSON


def test_mat_loader_converts_degrees_and_refuses_them_as_radians(tmp_path):
    rad = _columns(5, 0)
    path = _write(tmp_path / f"{NAME}.mat", _columns(5, 0, deg=True))
    rec = load_madcnn_file(path, units="deg")
    np.testing.assert_allclose(rec.q, rad[:, 2:4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.q_ref, rad[:, 6:8], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rec.tau_J, rad[:, 0:2])  # torques are never converted
    assert rec.meta["units"]["file_positions"] == "deg"
    with pytest.raises(SignalError, match=r"beyond one turn .* are they in degrees\? pass units='deg'"):
        load_madcnn_file(path)


@pytest.mark.parametrize("fmt", [{"format": "5"}, {"format": "5", "do_compression": True}, {"format": "4"}])
def test_mat_loader_reads_what_loadmat_reads(tmp_path, fmt):
    cols = _columns(1, 0, n=3000)
    rec = load_madcnn_file(_write(tmp_path / f"{NAME}.mat", cols, **fmt))
    np.testing.assert_array_equal(rec.q, cols[:, 2:4])


def test_mat_loader_keeps_more_columns_unread(tmp_path):
    cols = np.hstack([_columns(1, 0, n=3000), np.full((3000, 2), np.nan)])  # columns 9-10: not documented, not read
    rec = load_madcnn_file(_write(tmp_path / f"{NAME}.mat", cols))
    assert rec.meta["n_columns"] == 11 and set(rec.extras) == {"col4", "col5"}


@pytest.mark.parametrize("name, split, level, link, free", [
    ("Training_collision_1st_link_highest_stiff_no_load_5mins.mat", "train_collision", 4, 0, False),
    ("Training_collision_2nd_link_highest_stiff_no_load_2mins", "train_collision", 4, 1, False),
    ("training_free_motion_highest_stiff_no_load_5mins.MAT", "train_free", 4, None, True),
    ("Collision_1st_link_highest_stiff_no_load_5mins.mat", "extra_collision", 4, 0, False),
    ("Testing_5mins_C1_no_load_highest_stiff_clear_label.mat", "test_collision", 4, 0, False),
    ("TESTING_5MINS_C2_NO_LOAD_2ND_STIFF_CLEAR_LABEL", "test_collision", 2, 1, False),
    ("Testing_freemotion_3rd_stiff_no_load_15mins.mat", "test_free", 3, None, True),
    ("Testing_freemotion_lowest_stiff_no_load_15mins.mat", "test_free", 1, None, True),
    ("some_other_run.mat", None, None, None, False),
])
def test_mat_loader_levels_and_splits_from_names(name, split, level, link, free):
    info = parse_madcnn_name(name)
    assert (info["split"], info["level"], info["link"], info["free"]) == (split, level, link, free)
    assert not info["name"].lower().endswith(".mat")


def test_mat_loader_protocol_maps_the_files_to_the_splits(mat_dir):
    data = madcnn_protocol(mat_dir)
    count = {(s, lv): len(data.entries(s, lv)) for s in ("train_collision", "train_free", "test_collision",
                                                          "test_free", "extra_collision") for lv in (4, 3, 2)}
    assert count == {("train_collision", 4): 2, ("train_collision", 3): 0, ("train_collision", 2): 0,
                     ("train_free", 4): 1, ("train_free", 3): 0, ("train_free", 2): 0,
                     ("test_collision", 4): 2, ("test_collision", 3): 2, ("test_collision", 2): 2,
                     ("test_free", 4): 1, ("test_free", 3): 1, ("test_free", 2): 1,
                     ("extra_collision", 4): 1, ("extra_collision", 3): 0, ("extra_collision", 2): 0}
    assert data.ignored == ["Testing_5mins_C1_with_load_highest_stiff.mat"]  # a stranger is listed, not read
    free3 = data.select("test_free", 3)
    assert len(free3) == 1 and free3[0].meta["split"] == "test_free" and free3[0].meta["level"] == 3
    assert free3[0].meta["file"] == "Testing_freemotion_3rd_stiff_no_load_15mins.mat" and free3[0].n_events == 0
    coll2 = data.select("test_collision", 2)
    assert [r.meta["link"] for r in coll2] == [0, 1] and all(np.all(r.stiffness_level == 2) for r in coll2)
    with pytest.raises(ConfigError, match="split: expected one of"):
        data.select("validation")


def test_mat_loader_keeps_the_first_minutes_of_the_training_collisions(mat_dir):
    whole = {r.meta["file"]: r for r in madcnn_protocol(mat_dir).select("train_collision")}
    assert all(r.n_samples == N for r in whole.values())  # 20 s files are shorter than the default 2 min
    assert all(r.meta["train_minutes"] == 2.0 for r in whole.values())
    cut = madcnn_protocol(mat_dir, train_minutes=0.1).select("train_collision")
    assert [r.meta["link"] for r in cut] == [0, 1]
    for r in cut:
        assert r.n_samples == 6000 and r.meta["slice"] == [0, 6000] and r.meta["train_minutes"] == 0.1
        np.testing.assert_array_equal(r.tau_J, whole[r.meta["file"]].tau_J[:6000])
        assert r.n_events == r.meta["n_events"] == sum(on + BUMP_S <= 6.0 for on in ONSETS_S)
    # the test files are never cut
    assert all(r.n_samples == N for r in madcnn_protocol(mat_dir, train_minutes=0.1).select("test_collision"))


@pytest.mark.parametrize("cutoff", [None, madcnn_data.VELOCITY_CUTOFF], ids=["backward-difference", "study"])
def test_mat_loader_dq_is_causal(tmp_path, cutoff):
    cols = _columns(2, None)
    k = 7000
    other = cols.copy()
    other[k + 1:, 2:4] += np.random.default_rng(0).normal(0.0, 0.05, (N - k - 1, 2))  # positions after k change
    a = load_madcnn_file(_write(tmp_path / "a_highest_stiff.mat", cols), velocity_cutoff=cutoff)
    b = load_madcnn_file(_write(tmp_path / "b_highest_stiff.mat", other), velocity_cutoff=cutoff)
    np.testing.assert_array_equal(a.dq[:k + 1], b.dq[:k + 1])
    assert np.any(a.dq[k + 1:] != b.dq[k + 1:])


def test_mat_loader_finds_the_signal_subfolder_in_any_case(tmp_path):
    sub = tmp_path / "signal"
    sub.mkdir()
    cols = _columns(0, 0, n=2000)
    for stem, *_ in MADCNN_FILES:
        _write(sub / f"{stem.upper()}", cols)  # no .mat suffix, upper case
    data = madcnn_protocol(tmp_path)
    assert data.root == sub and len(data.entries()) == len(MADCNN_FILES) and data.files["extra_collision"] == []


def test_mat_loader_lists_missing_and_found_files(tmp_path):
    for stem, *_ in MADCNN_FILES[:3]:
        _write(tmp_path / f"{stem}.mat", _columns(0, 0, n=2000))
    with pytest.raises(DataFileError, match=r"missing 9 of the 12 protocol files: \['Testing_5mins_C1_no_load_"
                                            r"highest_stiff_clear_label.mat'.*found .mat files: \['Training_Free"):
        madcnn_protocol(tmp_path)


def _v73(path: Path) -> Path:
    """The 128-byte header of a MATLAB v7.3 (HDF5) file, then an HDF5 signature: what MATLAB's -v7.3 writes."""
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
    head = text.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM"
    path.write_bytes(head.ljust(512, b"\x00") + b"\x89HDF\r\n\x1a\n" + b"\x00" * 512)
    return path


def _truncated(path: Path) -> Path:
    _write(path, _columns(0, 0, n=2000))
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    return path


def _edit(fn):
    def make(path: Path) -> Path:
        cols = _columns(0, 0, n=2000)
        fn(cols)
        return _write(path, cols)
    return make


def _nan(c):
    c[1234, 3] = np.nan


def _inf(c):
    c[10, 0] = np.inf


def _label2(c):
    c[500:510, 8] = 2.0


def _label_half(c):
    c[500, 8] = 0.5


BAD_FILES = [
    ("missing variable", lambda p: scipy.io.savemat(str(p), {"Other": np.zeros((100, 9))}) or p, {},
     DataFileError, r"expected the variable 'Expri_Data', found \['Other'\]"),
    ("too few columns", lambda p: _write(p, _columns(0, 0, n=2000)[:, :7]), {},
     DimensionError, r"expected at least 9 columns .* got shape \(2000, 7\)"),
    ("transposed", lambda p: _write(p, _columns(0, 0, n=2000).T), {},
     DimensionError, r"one row per sample.* got \(9, 2000\); if the file is transposed"),
    ("NaN", _edit(_nan), {}, NonFiniteError, r"got nan in column 3 \(q joint 2\) at sample 1234 \(MATLAB row 1235\)"),
    ("inf", _edit(_inf), {}, NonFiniteError, r"got inf in column 0 \(tau_J joint 1\) at sample 10"),
    ("label 2", _edit(_label2), {}, SignalError, r"column 8 \(collision label\): expected 0 or 1, got \[2.0\] "
                                                  r"\(10 samples, first at sample 500"),
    ("label 0.5", _edit(_label_half), {}, SignalError, r"expected 0 or 1, got \[0.5\]"),
    ("truncated", _truncated, {}, DataFileError, r"not a readable MATLAB .mat file \(truncated or corrupted\?\)"),
    ("garbage", lambda p: p.write_bytes(np.random.default_rng(0).bytes(4000)) and p, {},
     DataFileError, r"not a readable MATLAB .mat file"),
    ("empty file", lambda p: p.write_bytes(b"") or p, {}, DataFileError, r"empty file \(0 bytes\)"),
    ("no samples", lambda p: _write(p, np.zeros((0, 9))), {}, DataFileError, r"holds no samples"),
    ("v7.3", _v73, {}, DataFileError, r"MATLAB v7.3 \(HDF5\) file.*save\('.*', 'Expri_Data', '-v7'\)"),
    ("a cell", lambda p: scipy.io.savemat(str(p), {"Expri_Data": np.array([[1, "a"]], dtype=object)}) or p, {},
     DataFileError, r"expected a real numeric matrix"),
    ("complex", lambda p: _write(p, _columns(0, 0, n=2000) * (1 + 1j)), {}, DataFileError,
     r"expected a real numeric matrix, got an array of dtype complex128"),
    ("degrees read as radians", lambda p: _write(p, _columns(0, 0, n=2000, deg=True)), {},
     SignalError, r"q joint 1 reaches .* beyond one turn"),
    ("no such file", lambda p: p, {}, DataFileError, r"no such file"),
    ("level outside 1..4", lambda p: _write(p, _columns(0, 0, n=2000)), {"level": 7},
     StiffnessLevelError, r"level: expected integer levels 1..4, got \[7\]"),
    ("level against the name", lambda p: _write(p, _columns(0, 0, n=2000)), {"level": 2},
     StiffnessLevelError, r"level=2 but the name says level 3"),
    ("unknown units", lambda p: _write(p, _columns(0, 0, n=2000)), {"units": "grad"},
     ConfigError, r"units: expected one of \['rad', 'deg'\], got 'grad'"),
    ("velocity cut-off not positive", lambda p: _write(p, _columns(0, 0, n=2000)), {"velocity_cutoff": -5.0},
     ConfigError, r"velocity_cutoff: expected a positive cut-off \[Hz\] or None, got -5.0"),
]


@pytest.mark.parametrize("make, kwargs, exc, msg", [b[1:] for b in BAD_FILES], ids=[b[0] for b in BAD_FILES])
def test_mat_loader_refuses_bad_files(tmp_path, make, kwargs, exc, msg):
    path = make(tmp_path / f"{NAME}.mat")
    with pytest.raises(exc, match=msg):
        load_madcnn_file(path, **kwargs)


BAD_NAMES = [
    ("Testing_5mins_C1_no_load_5th_stiff_clear_label.mat", StiffnessLevelError,
     r"unknown stiffness level '5th' in the name; expected one of \['highest'"),
    ("my_run.mat", StiffnessLevelError, r"my_run.mat: cannot tell the stiffness level from the name.*pass level="),
    ("Testing_highest_stiff_2nd_stiff.mat", StiffnessLevelError, r"several stiffness levels \[2, 4\]"),
    ("Testing_freemotion_2nd_stiff_no_load_15mins.mat", SignalError,
     r"a free-motion file, expected no collision label, got 6 events \(first at sample 2"),
]


@pytest.mark.parametrize("name, exc, msg", BAD_NAMES, ids=[b[0] for b in BAD_NAMES])
def test_mat_loader_refuses_bad_names(tmp_path, name, exc, msg):
    path = _write(tmp_path / name, _columns(0, 0))  # a collision-labelled file
    with pytest.raises(exc, match=msg):
        load_madcnn_file(path)


def test_mat_loader_level_argument_stands_for_an_unreadable_name(tmp_path):
    for name in ("my_run.mat", "Testing_5mins_C1_no_load_5th_stiff_clear_label.mat"):
        rec = load_madcnn_file(_write(tmp_path / name, _columns(0, 0, n=2000)), level=3)
        assert np.all(rec.stiffness_level == 3) and rec.meta["level"] == 3


def test_mat_loader_quick_cut_keeps_events_whole(tmp_path):
    rec = load_madcnn_file(_write(tmp_path / f"{NAME}.mat", _columns(0, 0)))
    on, _ = event_runs(rec.label)
    inside = madcnn_data._head(rec, ONSETS_S[1] + 0.1)  # the cut would split the second event: it ends before it
    assert inside.n_samples == on[1] and inside.n_events == inside.meta["n_events"] == 1
    between = madcnn_data._head(rec, ONSETS_S[1] + 1.0)
    assert between.n_samples == int((ONSETS_S[1] + 1.0) * FS) and between.n_events == 2
    assert madcnn_data._head(rec, 2 * DUR_S) is rec


def test_mat_loader_refuses_bad_protocol_arguments(tmp_path, mat_dir):
    with pytest.raises(DataFileError, match="no such folder"):
        madcnn_protocol(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match="train_minutes: expected a positive number"):
        madcnn_protocol(mat_dir, train_minutes=0)
    with pytest.raises(ConfigError, match="units: expected one of"):
        madcnn_protocol(mat_dir, units="turns")
    stem = MADCNN_FILES[0][0]
    for name in (f"{stem}.mat", f"{stem.lower()}.MAT"):
        _write(tmp_path / name, _columns(0, 0, n=2000))
    with pytest.raises(DataFileError, match=r"several files match Training_collision_1st_link"):
        madcnn_protocol(tmp_path)


def test_mat_loader_study_end_to_end(mat_dir, tmp_path):
    out = tmp_path / "out"
    res = compare.run(["--data-mat", str(mat_dir), "--quick", "--methods", "MOB-dyn", "MAD-CNN", "Always-on",
                       "--out", str(out), "--no-progress"])
    on_disk = json.loads((out / "results.json").read_text())
    validate_results(on_disk)
    assert on_disk["rows"] == res["rows"]
    assert set(on_disk["methods"]) == {"MOB-dyn", "MAD-CNN", "Always-on"}
    assert {r["level"] for r in on_disk["rows"]} == {"4", "3", "2", "total"}
    for lv in ("4", "3", "2"):  # two collision files of six events and one free-motion file per level
        r = next(r for r in on_disk["rows"] if r["method"] == "MOB-dyn" and r["level"] == lv
                 and r["cf_ms"] == 0.0 and r["cf_mode"] == "causal")
        assert r["events"] == 2 * len(ONSETS_S)
        assert r["free_minutes"] == pytest.approx(DUR_S / 60.0)
        assert r["DFn"] < r["events"]  # the identified rigid model's residual sees the bumps
    cfg = on_disk["config"]
    assert cfg["quick"] is True and cfg["levels"] == ["4", "3", "2"] and set(cfg["not_run"]) == {"Oracle", "MOB-true", "MOB-motor",
                                                                                              *compare.OPT_IN}
    assert cfg["ignored_files"] == ["Testing_5mins_C1_with_load_highest_stiff.mat"]
    assert on_disk["identification"]["held_out"]["rmse"]
    assert (out / "identified_model.json").is_file() and (out / "results.md").is_file()
    assert "Oracle (the files hold no true external torque" in (out / "results.md").read_text()
    assert (out / "figures" / "example_trace.png").is_file()


@pytest.mark.parametrize("extra, msg", [
    ([], r"^error: .*missing 12 of the 12 protocol files"),
    (["--scenario", "x.json"], r"^error: --data-mat: runs on the authors' recordings; --scenario belong"),
    (["--seeds", "0", "1"], r"^error: --data-mat: .*--seeds belong to the simulated data"),
    (["--methods", "Oracle", "MAD-CNN"], r"^error: --data-mat: \['Oracle'\] cannot run on the authors' recordings"),
])
def test_mat_loader_cli_errors(tmp_path, capsys, extra, msg):
    empty = tmp_path / "empty"
    empty.mkdir()
    rc = compare.main(["--data-mat", str(empty), "--out", str(tmp_path / "out"), "--no-progress"] + extra)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert re.search(msg, err), err
    assert not (tmp_path / "out").exists()  # nothing written
