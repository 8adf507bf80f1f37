"""The real-robot study runs on the real file (its detectors are tested in test_observers_torque_map and check_detector)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from studies import real
from vsadyn import IdentificationWarning
from vsadyn.metrics import validate_results


def _real_path() -> Path | None:
    p = Path(os.environ.get("DOOSAN_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "datasets" / "doosan-6dof"))
    return p if (p / "test_stream.csv.gz").is_file() or p.is_file() else None


@pytest.mark.realdata
@pytest.mark.skipif(_real_path() is None, reason="the real Doosan recording (shared/datasets/doosan-6dof) is not present")
def test_real_study_runs_on_the_recording(tmp_path):
    res = real.run(["--data", str(_real_path()), "--out", str(tmp_path), "--methods", "Res-dyn", "MAD-CNN",
                     "Adaptive", "PI-Hybrid", "--epochs", "1", "--no-progress"])
    on_disk = json.loads((tmp_path / "results.json").read_text())
    validate_results(on_disk)
    assert on_disk["config"]["eval_events"] == 217
    assert {r["level"] for r in on_disk["rows"]} == {"real"}
    r0 = next(r for r in on_disk["rows"] if r["method"] == "Res-dyn" and r["cf_ms"] == 0.0 and r["cf_mode"] == "causal")
    assert r0["events"] == 217
    assert r0["DFn"] < 217 // 4  # the identified residual detects most real collisions
    assert (tmp_path / "results.md").read_text().count("Res-dyn") >= 2
    assert res["operating_points"]
    # the drives are off for 10.7 s of the evaluation part: no alarm there, for every detector
    assert on_disk["config"]["drives_off_s"]["eval"] > 10.0
    assert (tmp_path / "figures" / "delay_tradeoff.png").is_file()
    assert set(on_disk["tradeoff"]["curves"]) == {"Res-dyn", "MAD-CNN", "Adaptive", "PI-Hybrid"}
    assert all("DD_mean_ms" in p for c in on_disk["tradeoff"]["curves"].values() for p in c)
    # a cell per method: two local processes give the same rows
    two = real.run(["--data", str(_real_path()), "--out", str(tmp_path / "two"), "--methods", "Res-dyn", "MAD-CNN",
                    "Adaptive", "PI-Hybrid", "--epochs", "1", "--no-progress", "--workers", "2"])
    assert two["rows"] == res["rows"]
    assert not any(v["from_cache"] for v in res["methods"].values())
    # the same output folder again: every fit is read from its fit cache (OUT/fitted), the rows are the same
    again = real.run(["--data", str(_real_path()), "--out", str(tmp_path), "--methods", "Res-dyn", "MAD-CNN",
                      "Adaptive", "PI-Hybrid", "--epochs", "1", "--no-progress"])
    assert all(v["from_cache"] for v in again["methods"].values())
    assert again["rows"] == res["rows"]
    assert "read from the fit cache" in (tmp_path / "results.md").read_text()


@pytest.mark.realdata
@pytest.mark.skipif(_real_path() is None, reason="the real Doosan recording (shared/datasets/doosan-6dof) is not present")
def test_real_study_with_the_position_block_and_the_hindsight_bound(tmp_path):
    res = real.run(["--data", str(_real_path()), "--out", str(tmp_path), "--methods", "Res-const", "Never",
                    "--blocks", "position", "--no-progress"])
    on_disk = json.loads((tmp_path / "results.json").read_text())
    validate_results(on_disk)
    assert on_disk["config"]["torque_map_blocks"] == ["position"] and on_disk["config"]["torque_map_harmonics"] == 2
    assert [r["joint"] for r in on_disk["torque_map_blocks"]["position"]] == [1, 2, 3, 4, 5, 6]
    rmse = on_disk["map_rmse"]
    assert set(rmse) == {"plain", "blocks"} and all(len(rmse[k]["held_out"]) == 6 for k in rmse)
    # the block's columns can only lower the fitted part's least-squares residual
    assert all(b <= p + 1e-12 for b, p in zip(rmse["blocks"]["train"], rmse["plain"]["train"]))
    hb = on_disk["hindsight"]
    assert hb["acausal"] and len(hb["bound_ms"]) == 217 and hb["no_bound"] == sum(b is None for b in hb["bound_ms"])
    m = hb["methods"]["Res-const"]
    op = next(o for o in res["operating_points"] if o["method"] == "Res-const")
    assert m["cf_ms"] == op["cf_ms"] and m["DFn"] == op["DFn"]
    assert m["detected_with_bound"] + m["detected_no_bound"] == 217 - op["DFn"]
    assert hb["methods"]["Never"]["detected_with_bound"] == 0
    md = (tmp_path / "results.md").read_text()
    assert "## Hindsight bound (acausal" in md and "blocks: position, held out" in md
    card = on_disk["torque_map_identification"]["card"]
    assert {r["group"] for r in card} == {"gain", "offset", "friction", "position"}
    assert not any(r["term"].endswith("_c0") for r in card)  # the offset b is that column


@pytest.mark.realdata
@pytest.mark.skipif(_real_path() is None, reason="the real Doosan recording (shared/datasets/doosan-6dof) is not present")
def test_real_study_writes_the_maps_card_and_the_detection_at_the_budget(tmp_path):
    with pytest.warns(IdentificationWarning, match="torque map: .*vs1"):  # three Stribeck velocities at the bound
        res = real.run(["--data", str(_real_path()), "--out", str(tmp_path), "--methods", "Res-const", "Never",
                        "--no-progress"])
    on_disk = json.loads((tmp_path / "results.json").read_text())
    validate_results(on_disk)
    ident = on_disk["torque_map_identification"]
    card = {r["term"]: r for r in ident["card"]}
    for j, joint in enumerate(on_disk["torque_map"]):  # the card holds the map's values
        for t in ("a", "b", "fc", "fv", "fs", "vs"):
            assert card[f"{t}{j + 1}"]["value"] == joint[t]
    # tau_cmd counts against q' on joints 1, 2, 4, 6: an all-negative friction there is a sign, not a fallback
    assert ident["torque_sign"] == [-1.0, -1.0, 1.0, -1.0, 1.0, -1.0]
    assert {r["term"] for r in ident["card"] if r["status"] != "fitted"} == {"vs1", "vs3", "vs6"}
    assert 0.0 < ident["outside_eval"]["share"] < 0.5 and ident["outside_eval"]["n_samples"] > 100000
    ab = on_disk["detection_at_budget_stream"]
    assert ab["ceiling"] and ab["max_fa_per_hour"] == 10.0 and ab["methods"]["Never"] is None
    r0, r20 = ab["methods"]["Res-const"]
    assert (r0["cf_ms"], r20["cf_ms"]) == (0.0, 20.0)
    for r in (r0, r20):
        lv = r["levels"]["real"]
        assert r["ceiling"] and lv["events"] == 217 and lv["FA_per_hour"] <= 10.0
    assert any(o["method"] == "Res-const" for o in res["operating_points"])
    md = (tmp_path / "results.md").read_text()
    assert "## The torque map's identification card" in md and "| fc1 | friction |" in md
    assert md.index("## The torque map's RMSE per joint") < md.index("## The torque map's identification card")
    assert "## Detection at the false-alarm budget (a ceiling" in md and "outside the map's validity domain" in md


@pytest.mark.parametrize("args, match", [
    (["--blocks", "spring"], "invalid choice: 'spring'"),
    (["--bound-smooth", "4"], "--bound-smooth: expected an odd number"),
    (["--harmonics", "-1"], "--harmonics: expected an integer >= 0"),
])
def test_real_study_bad_options(tmp_path, capsys, args, match):
    code = real.main(["--data", str(tmp_path / "none"), "--out", str(tmp_path / "out"), *args])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and match in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
