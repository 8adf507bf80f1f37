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
