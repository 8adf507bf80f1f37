"""The Doosan real-stream loader: conversions, the split, bad files, and the real file where present."""

from __future__ import annotations

import gzip
import os
from pathlib import Path

import numpy as np
import pytest

from vsadyn.io.doosan import (
    DOOSAN_FS,
    REQUIRED_COLUMNS,
    drives_off,
    load_doosan,
    load_doosan_split,
    split_doosan,
)
from vsadyn.errors import ConfigError, DataFileError
from vsadyn.events import collision_free_segments

REAL = Path(os.environ.get("DOOSAN_DATA", Path(__file__).resolve().parents[1].parent / "shared/datasets/doosan-6dof"))
REAL_FILE = REAL / "test_stream.csv.gz" if REAL.is_dir() else REAL

N = 200
EVENTS = [(20, 30), (55, 65), (120, 130), (195, 200)]  # (55, 65) straddles row 60 = 0.3 * 200


def _table(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    data = np.round(rng.normal(0, 30, (N, len(REQUIRED_COLUMNS))), 4)
    lab = np.zeros(N)
    for s, e in EVENTS:
        lab[s:e] = 1
    data[:, -2] = lab
    data[:, -1] = 1 - lab
    return data


def _write(path: Path, data: np.ndarray, header=REQUIRED_COLUMNS, raw_rows: list[str] | None = None) -> Path:
    lines = [",".join(header)] + [",".join(f"{v:.10g}" for v in row) for row in data]
    if raw_rows is not None:
        lines += raw_rows
    with gzip.open(path, "wt") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


@pytest.fixture
def synthetic(tmp_path):
    data = _table()
    return _write(tmp_path / "test_stream.csv.gz", data), data


def test_conversions_and_fields(synthetic):
    path, data = synthetic
    rec = load_doosan(path.parent)  # the folder works as well as the file
    col = {c: i for i, c in enumerate(REQUIRED_COLUMNS)}
    assert rec.fs == DOOSAN_FS and rec.n_joints == 6 and rec.n_samples == N
    np.testing.assert_allclose(rec.t[:3], [0.0, 0.01, 0.02])
    for j in range(6):
        np.testing.assert_allclose(rec.q[:, j], np.deg2rad(data[:, col[f"q{j + 1}"]]), rtol=1e-15)
        np.testing.assert_allclose(rec.dq[:, j], np.deg2rad(data[:, col[f"qdot{j + 1}"]]), rtol=1e-15)
        np.testing.assert_allclose(rec.q_ref[:, j], np.deg2rad(data[:, col[f"qdes{j + 1}"]]), rtol=1e-15)
        np.testing.assert_allclose(rec.dq_ref[:, j], np.deg2rad(data[:, col[f"qdotdes{j + 1}"]]), rtol=1e-15)
        np.testing.assert_array_equal(rec.tau_m[:, j], data[:, col[f"tau_cmd{j + 1}"]])
        np.testing.assert_array_equal(rec.signal("tau_dyn")[:, j], data[:, col[f"tau_dyn{j + 1}"]])
    assert rec.tau_J is None and rec.theta is None and rec.stiffness_level is None
    assert rec.label.tolist() == data[:, -2].astype(int).tolist()
    assert rec.meta["n_events"] == 4 and rec.meta["level"] is None and len(rec.meta["source_sha256"]) == 64


def test_columns_in_another_order_and_extra_columns(tmp_path):
    data = _table()
    perm = np.random.default_rng(1).permutation(len(REQUIRED_COLUMNS))
    header = [REQUIRED_COLUMNS[i] for i in perm] + ["comment"]
    shuffled = np.column_stack([data[:, perm], np.zeros(N)])
    a = load_doosan(_write(tmp_path / "a.csv.gz", shuffled, header))
    b = load_doosan(_write(tmp_path / "b.csv.gz", data))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.signal("tau_dyn"), b.signal("tau_dyn"))


def test_split_drops_the_straddling_event_from_both_parts(synthetic):
    path, _ = synthetic
    sp = load_doosan_split(path)
    assert sp.boundary == 60 and sp.dropped_events == [(55, 65)]
    assert sp.train_stop == 55 and sp.eval_start == 65
    assert sp.train.n_samples == 55 and sp.eval.n_samples == N - 65
    assert sp.n_train_events == 1 and sp.n_eval_events == 2  # (20, 30); (120, 130), (195, 200)
    assert sp.train.label.sum() == 10 and sp.eval.label.sum() == 15  # no row of the dropped event anywhere
    assert sp.eval.meta["split"] == "eval" and sp.eval.meta["slice"] == [65, N]
    # the evaluation part's time keeps the stream's clock
    assert sp.eval.t[0] == pytest.approx(0.65)


def test_split_without_a_straddling_event(synthetic):
    path, _ = synthetic
    rec = load_doosan(path)
    sp = split_doosan(rec, 0.5)  # row 100: between events
    assert sp.dropped_events == [] and sp.train_stop == sp.eval_start == 100
    assert sp.n_train_events + sp.n_eval_events == rec.n_events
    sp = split_doosan(rec, 0.6)  # row 120 = an onset: the event belongs to the evaluation part
    assert sp.dropped_events == [] and sp.eval.label[0] == 1 and sp.n_eval_events == 2
    sp = split_doosan(rec, 0.65)  # row 130 = an event's end: it belongs to the training part
    assert sp.dropped_events == [] and sp.n_train_events == 3 and sp.train.label[-1] == 1
    for bad in (0.0, 1.0, -0.3, "0.3"):
        with pytest.raises(ConfigError, match="train_fraction"):
            split_doosan(rec, bad)


def test_collision_free_segments_keep_away_from_events(synthetic):
    path, _ = synthetic
    rec = load_doosan(path)
    segs = collision_free_segments(rec, margin_s=0.05, min_s=0.1)
    rows = [tuple(s.meta["slice"]) for s in segs]
    assert rows == [(0, 15), (35, 50), (70, 115), (135, 190)]
    for s in segs:
        assert s.label.sum() == 0
    assert collision_free_segments(rec, margin_s=0.0, min_s=0.5)[0].meta["slice"] == [65, 120]


def test_cache_gives_the_same_recording(synthetic, tmp_path):
    path, _ = synthetic
    cache = tmp_path / "cache"
    a = load_doosan(path, cache_dir=cache)
    assert len(list(cache.glob("doosan-*.npz"))) == 1
    b = load_doosan(path, cache_dir=cache)
    for f in ("q", "dq", "q_ref", "dq_ref", "tau_m", "label"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    # a corrupted cache is rebuilt, not trusted
    next(cache.glob("doosan-*.npz")).write_bytes(b"garbage")
    c = load_doosan(path, cache_dir=cache)
    np.testing.assert_array_equal(a.q, c.q)


def _truncated(tmp_path):
    p = _write(tmp_path / "t.csv.gz", _table())
    raw = p.read_bytes()
    p.write_bytes(raw[: len(raw) // 2])
    return p


def _not_gzip(tmp_path):
    p = tmp_path / "plain.csv.gz"
    p.write_text(",".join(REQUIRED_COLUMNS) + "\n")
    return p


def _missing_col(tmp_path):
    return _write(tmp_path / "m.csv.gz", _table()[:, 1:], REQUIRED_COLUMNS[1:])


def _nan(tmp_path):
    d = _table()
    d[7, 3] = np.nan
    return _write(tmp_path / "n.csv.gz", d)


def _bad_label(tmp_path):
    d = _table()
    d[4, -2], d[4, -1] = 2, -1
    return _write(tmp_path / "l.csv.gz", d)


def _label_mismatch(tmp_path):
    d = _table()
    d[4, -1] = d[4, -2]
    return _write(tmp_path / "x.csv.gz", d)


def _short_row(tmp_path):
    return _write(tmp_path / "s.csv.gz", _table(), raw_rows=["1,2,3"])


def _text_value(tmp_path):
    return _write(tmp_path / "v.csv.gz", _table(), raw_rows=[",".join(["abc"] * len(REQUIRED_COLUMNS))])


def _header_only(tmp_path):
    return _write(tmp_path / "h.csv.gz", np.zeros((0, len(REQUIRED_COLUMNS))))


BAD = [
    (lambda tmp: tmp / "absent.csv.gz", "no such file"),
    (_truncated, "truncated or corrupted"),
    (_not_gzip, "expected a gzip-compressed CSV"),
    (_missing_col, r"missing \['tau_cmd1'\]"),
    (_nan, r"expected finite values, got nan in column 'qdes1' at data row 8"),
    (_bad_label, r"'label_collision': expected 0 or 1, got 2.0 at data row 5"),
    (_label_mismatch, "expected label_free = 1 - label_collision"),
    (_short_row, "malformed data row"),
    (_text_value, "malformed data row"),
    (_header_only, "no data rows"),
]


@pytest.mark.parametrize("make, match", BAD)
def test_bad_files_raise_data_file_error(tmp_path, make, match):
    with pytest.raises(DataFileError, match=match):
        load_doosan(make(tmp_path))


# ----------------------------------------------------------------------------- the real recording
real = pytest.mark.skipif(
    not REAL_FILE.is_file(),
    reason=f"the real Doosan recording is not at {REAL_FILE} (set DOOSAN_DATA to its folder or file)",
)


@pytest.mark.realdata
@real
def test_real_stream_split_holds_about_220_evaluation_events():
    sp = load_doosan_split(REAL_FILE)
    whole = sp.train.n_samples + sp.eval.n_samples + (sp.eval_start - sp.train_stop)
    assert whole == 151_001
    assert sp.train.n_events + sp.eval.n_events + len(sp.dropped_events) == 320
    assert sp.eval.n_events == 217  # about 220, as the README's 30/70 split implies
    assert sp.dropped_events == [(45293, 45370)]
    assert sp.train.n_events == 102
    rec = sp.eval
    assert rec.n_joints == 6 and rec.fs == 100.0
    # positions in radians: a degree-valued column would exceed 2 pi
    assert np.all(np.abs(rec.q) < 2 * np.pi) and np.abs(rec.q).max() > 1.0
    assert 0.15 < rec.label.mean() < 0.25  # README: 20.2 % of samples labelled collision overall
    # the recorded velocity agrees with the derivative of the position
    dq_fd = np.gradient(rec.q[:2000], 1.0 / rec.fs, axis=0)
    assert np.corrcoef(dq_fd[:, 0], rec.dq[:2000, 0])[0, 1] > 0.95


def test_drives_off_stretches_are_invalid_and_left_out_of_free_segments(tmp_path):
    """All six logged torques exactly zero for >= 0.5 s: the drives are off, no motion there."""
    data = _table()
    col = {c: i for i, c in enumerate(REQUIRED_COLUMNS)}
    tau = [col[f"tau_cmd{j}"] for j in range(1, 7)]
    data[140:200, tau] = 0.0  # 0.6 s: drives off
    data[120:130, tau] = 0.0  # 0.1 s: too short to count
    data[60, tau] = 0.0
    rec = load_doosan(_write(tmp_path / "test_stream.csv.gz", data))
    assert rec.meta["drives_off_samples"] == 60
    np.testing.assert_array_equal(np.flatnonzero(~rec.valid), np.arange(140, 200))
    assert not rec.sample(150).valid and rec.sample(125).valid
    np.testing.assert_array_equal(drives_off(rec.tau_m, rec.fs), ~rec.valid)
    rows = [tuple(s.meta["slice"]) for s in collision_free_segments(rec, margin_s=0.05, min_s=0.1)]
    assert all(b <= 140 or a >= 200 for a, b in rows) and (70, 115) in rows
    # without such a stretch every sample is valid
    assert load_doosan(_write(tmp_path / "clean.csv.gz", _table())).valid is None
