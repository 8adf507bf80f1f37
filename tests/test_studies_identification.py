"""`python -m studies.identification`: the identification study runs end to end on a small realistic world."""

from __future__ import annotations

import json

import numpy as np
import pytest

from identification.blocks import BLOCKS
from studies import identification as study


def test_configurations_switch_each_block_off_in_turn():
    cfgs = study.configurations()
    assert list(cfgs) == ["none", "all"] + [f"all - {b}" for b in BLOCKS]
    assert cfgs["none"] == {"blocks": (), "levels": False}
    for b in BLOCKS:
        assert b not in cfgs[f"all - {b}"]["blocks"] and len(cfgs[f"all - {b}"]["blocks"]) == len(BLOCKS) - 1


@pytest.mark.parametrize("argv, msg", [
    (["--scale", "-1"], "--scale: expected a positive factor"),
    (["--seed", "-2"], "--seed: expected a non-negative integer"),
    (["--scenario", "nowhere"], "world 'nowhere': expected a scenario file or one of"),
])
def test_bad_arguments_print_one_line_and_exit_2(argv, msg, tmp_path, capsys):
    assert study.main(argv + ["--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and msg in err[0]


def test_the_study_runs_end_to_end_at_small_scale(sim_data, tmp_path):
    out = tmp_path / "out"
    res = study.run(["--out", str(out), "--scale", "0.05", "--no-progress",
                     "--data", str(sim_data / "identification-realistic-0.05")])
    on_disk = json.loads((out / "identification.json").read_text())
    assert [r["config"] for r in on_disk["rows"]] == list(study.configurations())
    cols = on_disk["columns"]
    assert "L4 excitation_val" in cols and "L2 test_free" in cols
    for r in on_disk["rows"]:
        for c in cols:
            assert len(r[c]) == 2 and all(np.isfinite(r[c]))
            if not c.endswith("centred"):
                # centring takes a recording's mean error off, which can only lower the RMSE
                assert np.all(np.asarray(r[f"{c} centred"]) <= np.asarray(r[c]) + 1e-12)
    # the plain procedure fits no block; every block's excitation is reported with every block on
    assert on_disk["reports"]["none"]["blocks"] is None
    exc = on_disk["reports"]["all"]["blocks"]["excitation"]
    assert set(exc) == {"position", "hysteresis"}
    assert all(0.0 <= s <= 1.0 + 1e-9 for e in exc.values() for s in e["share"])
    md = (out / "identification.md").read_text()
    assert md.count("\n| all") == 2 * (len(BLOCKS) + 1) and md.count("| none |") == 2  # RMSE and observer tables
    assert res["noise_floor"] == on_disk["noise_floor"]
    for r in on_disk["rows"]:
        assert set(r["observer"]) == {"L4", "L3", "L2"}
        assert all(0 < s < q for s, q in zip(r["observer"]["L4"]["std"], r["observer"]["L4"]["q99.9"]))
    assert "## The momentum observer's residual" in md
