"""The paper protocol on a small scale: layout, manifest, caching, reproducibility, CLI."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pathlib import Path

from vsadyn import ConfigError, DataFileError, Recording
from vsadyn.dataset import load_dataset
from vsadyn.sim import generate_dataset, protocol_scenarios
from vsadyn.twolink import satisfies_constraints

SCALE = 0.005
#: denser collisions so that the seconds-long recordings of this small scale still hold events
CONFIG = {"collision": {"first_onset": [0.2, 0.4], "gap": [0.3, 0.6]}}


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return generate_dataset("paper", tmp_path_factory.mktemp("ds") / "a", seed=3, scale=SCALE, config=CONFIG,
                            n_workers=2)


def test_layout_and_summary(ds):
    names = sorted(p.name for p in ds.root.iterdir())
    assert "manifest.json" in names
    assert all(n == "manifest.json" or n.endswith(".npz") for n in names)
    rows = {(r["split"], r["level"]): r for r in ds.summary()}
    expect = {("train_collision", 4): 4, ("train_free", 4): 5, ("excitation", 4): 3, ("excitation_val", 4): 1}
    expect.update({("test_collision", lv): 10 for lv in (4, 3, 2)})
    expect.update({("test_free", lv): 15 for lv in (4, 3, 2)})
    assert set(rows) == set(expect)
    for key, minutes in expect.items():
        assert rows[key]["minutes"] == pytest.approx(minutes * SCALE, abs=1e-6)
    assert rows[("test_collision", 4)]["events"] > 0
    for split in ("train_free", "test_free", "excitation", "excitation_val"):
        assert all(r["events"] == 0 for k, r in rows.items() if k[0] == split)
    assert "total" in ds.summary_table()


def test_recordings_and_meta(ds):
    recs = ds.select("test_collision", level=3)
    assert recs and all(isinstance(r, Recording) for r in recs)
    for r in recs:
        for key in ("name", "split", "level", "seed", "config_hash", "version", "plant_deviation"):
            assert key in r.meta
        assert r.meta["split"] == "test_collision" and r.meta["level"] == 3
        assert r.meta["config_hash"] == ds.config_hash
        assert np.all(r.stiffness_level == 3)
        assert np.all(satisfies_constraints(r.q_ref, 0.30, 0.25, 0.20))
    links = [set(np.unique(r.contact_link)) - {-1} for r in recs]
    assert {0} in links and {1} in links  # half of the split on link 1, half on link 2
    exc = ds.select("excitation")
    assert exc and exc[0].meta["excitation"]["source"] in ("random", "excitation.json")


def test_second_call_reuses_and_same_seed_is_bit_identical(ds, tmp_path):
    mtimes = {p.name: p.stat().st_mtime_ns for p in ds.root.iterdir()}
    again = generate_dataset("paper", ds.root, seed=3, scale=SCALE, config=CONFIG)
    assert {p.name: p.stat().st_mtime_ns for p in ds.root.iterdir()} == mtimes
    assert again.manifest == ds.manifest
    other = generate_dataset("paper", tmp_path / "b", seed=3, scale=SCALE, config=CONFIG, n_workers=1)
    assert [e["sha256"] for e in other.files] == [e["sha256"] for e in ds.files]
    for e in ds.files:
        assert hashlib.sha256((ds.root / e["file"]).read_bytes()).hexdigest() == e["sha256"]


def test_two_processes_asking_for_one_folder_take_turns(ds, tmp_path):
    """A second writer of the same dataset waits for the first and reuses its files (no file is written twice)."""
    import threading

    from vsadyn.fileio import folder_lock

    root = tmp_path / "shared"
    order: list[str] = []
    with folder_lock(root):  # a first process holds the folder ...
        worker = threading.Thread(target=lambda: order.append(
            generate_dataset("paper", root, seed=3, scale=SCALE, config=CONFIG, n_workers=1).manifest["name"]))
        worker.start()
        worker.join(timeout=0.5)
        assert worker.is_alive() and not (root / "manifest.json").exists()  # ... and the second waits
        shutil.copytree(ds.root, root, dirs_exist_ok=True)  # the first finishes (the same content)
        written = {p.name: p.stat().st_mtime_ns for p in root.iterdir()}
        order.append("first")
    worker.join(timeout=120)
    assert order == ["first", ds.manifest["name"]]
    assert {p.name: p.stat().st_mtime_ns for p in root.iterdir()} == written  # reused, nothing rewritten


def test_different_seed_differs():
    a = protocol_scenarios("paper", seed=0, scale=SCALE)
    b = protocol_scenarios("paper", seed=1, scale=SCALE)
    assert [s.name for s in a] == [s.name for s in b]
    assert a[0].seed != b[0].seed


def test_corruption_is_detected_and_regenerated(ds, tmp_path):
    root = tmp_path / "c"
    shutil.copytree(ds.root, root)
    victim = ds.files[0]["file"]
    data = bytearray((root / victim).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (root / victim).write_bytes(bytes(data))
    with pytest.raises(DataFileError, match=victim):
        load_dataset(root)
    others = {e["file"]: (root / e["file"]).stat().st_mtime_ns for e in ds.files[1:]}
    fixed = generate_dataset("paper", root, seed=3, scale=SCALE, config=CONFIG)
    assert fixed.files[0]["sha256"] == ds.files[0]["sha256"]  # only the bad file is simulated again
    assert {f: (root / f).stat().st_mtime_ns for f in others} == others
    (root / ds.files[1]["file"]).unlink()
    generate_dataset("paper", root, seed=3, scale=SCALE, config=CONFIG)
    load_dataset(root)


def test_cli_generate_and_figure(ds, tmp_path):
    out = tmp_path / "cli"
    shutil.copytree(ds.root, out)  # cached: the CLI reuses it
    fig = tmp_path / "fig.png"
    scen = tmp_path / "scenario.json"
    scen.write_text(json.dumps(CONFIG))
    res = subprocess.run(
        [sys.executable, "-m", "vsadyn.generate", "--protocol", "paper", "--out", str(out), "--seed", "3",
         "--scale", str(SCALE), "--scenario", str(scen), "--figure", str(fig), "--no-progress"],
        capture_output=True, text=True, timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "ready in" in res.stdout and {p.name for p in out.iterdir()} == {p.name for p in ds.root.iterdir()}
    assert "test_collision" in res.stdout and "total" in res.stdout
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"sim": {"rate_hz": 1}}))
    res = subprocess.run([sys.executable, "-m", "vsadyn.generate", "--out", str(tmp_path / "x"), "--scenario", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "unknown config key 'sim.rate_hz'" in res.stderr


@pytest.mark.slow
def test_paper_protocol_at_full_scale(tmp_path):
    """The whole paper protocol: about 516 test collisions, generated in at most 60 s on 2 cores."""
    import time

    t0 = time.perf_counter()
    ds = generate_dataset("paper", tmp_path / "paper", seed=0, scale=1.0)
    wall = time.perf_counter() - t0
    rows = {(r["split"], r["level"]): r for r in ds.summary()}
    for lv in (4, 3, 2):
        assert rows[("test_collision", lv)]["minutes"] == pytest.approx(10.0)
        assert rows[("test_free", lv)]["minutes"] == pytest.approx(15.0)
        assert 150 <= rows[("test_collision", lv)]["events"] <= 195
    assert 480 <= sum(rows[("test_collision", lv)]["events"] for lv in (4, 3, 2)) <= 560
    assert wall <= 60.0, f"paper protocol took {wall:.1f} s"


# --------------------------------------------------------------------------- the calibration plan
def test_calibration_plan_adds_excitation_at_each_level_and_a_load_identification():
    """The realistic plan adds the excitation at levels 3 and 2 and a known test mass at each level, after the
    protocol's own scenarios, which stay exactly as the paper's plan makes them."""
    from vsadyn.sim.effects import load_worlds
    from vsadyn.sim.protocol import protocol_scenarios

    scen = Path(__file__).resolve().parents[1] / "studies" / "scenarios"
    cal, _ = load_worlds(scen / "realistic.json")
    paper = {**cal, "calibration_plan": {**cal["calibration_plan"], "levels": "4", "test_mass": 0.0}}
    a = protocol_scenarios("paper", 3, 0.05, paper, operation=True)
    b = protocol_scenarios("paper", 3, 0.05, cal, operation=True)
    assert [s.name for s in b[: len(a)]] == [s.name for s in a]
    for x, y in zip(a, b):
        assert (x.seed, x.session_time, x.levels, x.duration) == (y.seed, y.session_time, y.levels, y.duration)
    extra = b[len(a):]
    assert [(s.meta["split"], s.meta["level"]) for s in extra] == [
        ("excitation", 3), ("excitation", 2), ("excitation_payload", 4), ("excitation_payload", 3),
        ("excitation_payload", 2)]
    for s in extra:
        assert s.reference is not None and s.collisions == [] and s.meta["session"] == "calibration"
        if s.meta["split"] == "excitation_payload":
            assert s.payload is not None and s.payload == s.declared_payload and s.payload.mass == 1.5
    assert len({s.seed for s in b}) == len(b)


@pytest.mark.parametrize("plan, match", [
    ({"levels": "3,2"}, "including 4"), ({"levels": "4,4"}, "distinct"), ({"levels": "4,x"}, "levels"),
    ({"test_mass": -1.0}, "test_mass"), ({"uncalibrated": "guess"}, "uncalibrated"), ({"payload_s": 0.0}, "payload_s"),
])
def test_bad_calibration_plan(plan, match):
    from vsadyn.sim.protocol import protocol_scenarios

    with pytest.raises(ConfigError, match=match):
        protocol_scenarios("paper", 0, 0.05, {"calibration_plan": plan})


# --------------------------------------------------------------------------- the output path
def _zipfile_npz(rec: Recording) -> bytes:
    """The ``.npz`` as `zipfile` and `np.lib.format.write_array` write it (the writer before `recording_pieces`)."""
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, arr in rec.to_arrays().items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def test_recording_file_is_written_from_the_arrays_own_buffers_byte_for_byte(ds):
    """`write_recording` lays the file out without copying the arrays: the same bytes as `zipfile` and
    `np.lib.format.write_array` give (and so the same sha256 as files written before), whatever the layout."""
    from vsadyn.dataset import recording_bytes

    for e in ds.files[:3]:
        rec = Recording.load(ds.root / e["file"])
        assert recording_bytes(rec) == _zipfile_npz(rec) == (ds.root / e["file"]).read_bytes()
    n = rec.n_samples
    rec.extras["fortran"] = np.asfortranarray(np.arange(2.0 * n).reshape(n, 2))
    rec.extras["strided"] = np.arange(4.0 * n).reshape(n, 4)[:, ::2]
    rec.extras["flag"] = np.ones(n, dtype=bool)
    assert recording_bytes(rec) == _zipfile_npz(rec)


def test_files_flushed_in_the_background_are_durable_before_the_manifest(ds, tmp_path, monkeypatch):
    """``durable=False``: the file is renamed into place at once (never partial) and flushed by a background
    thread; `write_dataset` flushes every listed file before the manifest."""
    import os

    from vsadyn import fileio
    from vsadyn.dataset import write_dataset, write_recording

    synced: list[str] = []
    real = fileio._fsync_path
    monkeypatch.setattr(fileio, "_fsync_path", lambda p: (synced.append(p.name), real(p)))
    recs = [Recording.load(ds.root / e["file"]) for e in ds.files[:2]]
    entries = [write_recording(r, tmp_path / "d", durable=False) for r in recs]
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == sorted(e["file"] for e in entries)
    out = write_dataset(tmp_path / "d", entries, **{k: ds.manifest[k] for k in
                                                    ("name", "protocol", "seed", "scale", "config_hash", "version")})
    assert synced.count(entries[0]["file"]) >= 2  # in the background, then before the manifest
    assert [e["sha256"] for e in load_dataset(out.root).files] == [e["sha256"] for e in ds.files[:2]]
    assert not [p for p in os.listdir(tmp_path / "d") if p.endswith(".tmp")]


def test_compressed_recordings_of_older_datasets_still_load(ds, tmp_path):
    """A dataset whose files are compressed ``.npz`` (`Recording.save`, and datasets written before) loads."""
    from vsadyn.dataset import write_dataset

    root = tmp_path / "old"
    entries = []
    for e in ds.files[:2]:
        rec = Recording.load(ds.root / e["file"])
        rec.save(root / e["file"])
        entries.append(dict(e, sha256=hashlib.sha256((root / e["file"]).read_bytes()).hexdigest()))
    write_dataset(root, entries, **{k: ds.manifest[k] for k in
                                    ("name", "protocol", "seed", "scale", "config_hash", "version")})
    old = load_dataset(root)
    for e, rec in zip(ds.files[:2], old.select()):
        new = Recording.load(ds.root / e["file"])
        for k, a in new.to_arrays().items():
            np.testing.assert_array_equal(rec.to_arrays()[k], a)


def test_bench_reports_the_integration_and_the_whole_path(capsys):
    """``python -m vsadyn.bench``: the integration alone and the whole path (simulate and write), with the
    seconds of each phase."""
    from vsadyn.sim import bench

    res = bench.run(["--scale", "0.002", "--workers", "1", "--no-progress"])
    assert res["integration_realtime_factor"] > 0 and res["realtime_factor"] > 0
    assert set(res["phase_seconds"]) == {"start", "prepare", "integrate", "record", "sink"}
    assert res["phase_seconds"]["integrate"] > 0 and res["phase_seconds"]["sink"] > 0
    assert '"integration_realtime_factor"' in capsys.readouterr().out.splitlines()[-1]
    assert "integration_realtime_factor" not in bench.run(["--scale", "0.002", "--workers", "1", "--no-progress",
                                                           "--no-integration"])
