"""The seed-spread and data-efficiency study runs end to end at a small scale and counts consistently."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studies import learning
from vsadyn import ConfigError
from vsadyn.sim import default_config
from vsadyn.dataset import recording_bytes


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("learning")
    data = tmp_path_factory.mktemp("data")
    res = learning.run(["--quick", "--out", str(out), "--data", str(data), "--no-progress"])
    return out, data, res


def test_quick_study_writes_json_markdown_and_figure(quick):
    out, _, res = quick
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk == res
    assert [(r["kind"], r["train_seed"], r["blocks"]) for r in res["runs"]] == [("seed", 0, 1), ("seed", 1, 1),
                                                                                ("minutes", 0, 2)]
    md = (out / "results.md").read_text()
    assert "## Training seeds" in md and "## Training minutes (seed 0)" in md and "mean +- sd" in md
    assert open(res["figures"][0], "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_quick_study_counts_are_consistent(quick):
    _, _, res = quick
    one, two = res["runs"][0], res["runs"][2]
    # twice the training minutes: the paper's recordings plus one block as long, with its own events
    assert two["train_recordings"] == 2 * one["train_recordings"]
    assert two["train_minutes"] == pytest.approx(2 * one["train_minutes"])
    assert two["train_events"] > one["train_events"]
    for r in res["runs"]:
        lv = r["levels"]
        assert lv["total"]["events"] == sum(lv[x]["events"] for x in learning.LEVELS)
        assert lv["total"]["DFn"] == sum(lv[x]["DFn"] for x in learning.LEVELS)
        assert lv["total"]["FPn_free"] == sum(lv[x]["FPn_free"] for x in learning.LEVELS)
        for x in list(learning.LEVELS) + ["total"]:
            assert lv[x]["hits"] + lv[x]["light"] == lv[x]["events"]
            detected = lv[x]["events"] - lv[x]["DFn"]
            got = (lv[x]["hits_pct"] or 0.0) * lv[x]["hits"] / 100 + (lv[x]["light_pct"] or 0.0) * lv[x]["light"] / 100
            assert got == pytest.approx(detected)


def test_extra_blocks_are_new_recordings_not_test_data(quick):
    _, data, _ = quick
    from vsadyn.dataset import load_dataset

    ds = load_dataset(next(p for p in data.iterdir() if p.name.startswith("paper-") and not p.name.endswith("-train")))
    blk = learning.extra_training(1, 0, 0.04, default_config(), n_workers=1)[0]
    # the block the study trained on, from its dataset on disk, has this block's signals bit for bit
    on_disk = load_dataset(next(p for p in data.iterdir() if p.name.endswith("-train"))).select("train_collision")
    assert len(on_disk) == len(blk)
    for a, b in zip(on_disk, blk):
        for name in a.__dataclass_fields__:
            if isinstance(getattr(a, name), np.ndarray):
                assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert len(blk) == len(ds.select("train_collision", 4))
    known = {recording_bytes(r) for r in ds.select()}
    assert all(recording_bytes(r) not in known for r in blk)
    assert all(np.all(r.stiffness_level == 4) and r.meta["split"] == "train_collision" for r in blk)
    assert sum(r.n_events for r in blk) > 0
    # seeded: the same block again is bit-identical
    again = learning.extra_training(1, 0, 0.04, default_config(), n_workers=1)[0]
    assert [recording_bytes(r) for r in again] == [recording_bytes(r) for r in blk]


def test_the_runs_are_cells_with_the_same_results_in_two_processes(quick, tmp_path):
    _, data, res = quick
    two = learning.run(["--quick", "--out", str(tmp_path / "two"), "--data", str(data), "--no-progress",
                        "--workers", "2", "--no-fit-cache"])
    strip = lambda runs: [{k: v for k, v in r.items() if k not in ("train_s", "from_cache")} for r in runs]  # noqa: E731
    assert strip(two["runs"]) == strip(res["runs"])
    assert not any(r["from_cache"] for r in two["runs"] + res["runs"])
    # the same data again: every training run is read from the fit cache (DATA/fitted), with the same results
    again = learning.run(["--quick", "--out", str(tmp_path / "again"), "--data", str(data), "--no-progress"])
    assert all(r["from_cache"] for r in again["runs"])
    assert [{k: v for k, v in r.items()} for r in again["runs"]] == [
        dict(r, from_cache=True) for r in res["runs"]]
    assert f"{len(res['runs'])} of {len(res['runs'])}" in (tmp_path / "again" / "results.md").read_text()


def test_bad_arguments_are_refused(tmp_path, capsys):
    with pytest.raises(ConfigError, match="multiples of 4"):
        learning.study(tmp_path, minutes=[6.0], scale=0.04, quick=True, data_root=tmp_path / "d", progress=False)
    with pytest.raises(ConfigError, match="at least one training seed"):
        learning.study(tmp_path, seeds=[], scale=0.04, quick=True, data_root=tmp_path / "d", progress=False)
    assert learning.main(["--model", "NoSuchNet", "--quick", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --model: expected one of")
    assert not (tmp_path / "x").exists()


def test_hybrid_trains_on_the_identified_residual_and_the_free_motion(quick, tmp_path):
    _, data, base = quick
    out = tmp_path / "hyb"
    res = learning.run(["--quick", "--model", "Hybrid", "--seeds", "0", "--minutes", "4", "--out", str(out),
                         "--data", str(data), "--no-progress"])
    from vsadyn import ArmModel

    arm = ArmModel.load_json(out / "identified_model.json")  # the residual's model, saved beside the results
    assert arm.n_joints == 2
    (run,) = res["runs"]
    ref = base["runs"][0]  # MAD-CNN, same data seed and training seed, collision recordings only
    assert run["train_recordings"] > ref["train_recordings"]  # plus the level-4 free motion
    assert run["train_events"] == ref["train_events"]  # free motion adds no event
    assert "free motion" in res["config"]["hybrid"]["also_trained_on"]
    assert "Hybrid: residual of the" in (out / "results.md").read_text()
    assert base["config"]["hybrid"] is None


def test_architecture_options_reach_the_model_and_the_report(quick, tmp_path, capsys):
    _, data, _ = quick
    res = learning.study(tmp_path / "o", seeds=[0], minutes=[4.0], scale=0.04, quick=True, data_root=data,
                       progress=False, model_options={"attention": "joints"})
    assert res["model_options"] == {"attention": "joints"}
    assert (tmp_path / "o" / "results.md").read_text().startswith('# MAD-CNN {"attention": "joints"}')
    with pytest.raises(ConfigError, match="unknown option"):
        learning.study(tmp_path / "p", seeds=[0], minutes=[4.0], scale=0.04, quick=True, data_root=data,
                     progress=False, model_options={"heads": 4})
    assert learning.main(["--quick", "--options", "{not json"]) == 2
    assert "--options: expected a JSON object" in capsys.readouterr().err
