"""The real-robot study runs on the real file (its detectors are tested in test_observers_torque_map and check_detector)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from studies import real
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
