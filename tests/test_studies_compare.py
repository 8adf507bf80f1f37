"""The main comparison runs end to end at a small scale and writes what it promises."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from studies import compare, methods
from vsadyn import ConfigError, metrics
from vsadyn.sim import default_config, nominal_arm


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory, sim_data):
    out = tmp_path_factory.mktemp("compare")
    res = compare.run(["--quick", "--out", str(out), "--data", str(sim_data), "--no-progress"])
    return out, res


def test_quick_comparison_writes_valid_results(quick_results):
    out, res = quick_results
    on_disk = json.loads((out / "results.json").read_text())
    metrics.validate_results(on_disk)
    assert on_disk == res
    assert set(on_disk["methods"]) == set(compare.METHODS)
    for name, m in on_disk["methods"].items():
        assert m["kind"] == methods.KINDS_OF[name]
        assert m["train_s"] >= 0
    levels = {r["level"] for r in on_disk["rows"]}
    assert levels == {"4", "3", "2", "total"}
    # every method, level and mode has the no-filter and the 15 ms rows, and the sweep has 21 lengths
    for name in compare.METHODS:
        for lv in levels:
            for mode in ("causal", "paper"):
                cfs = sorted(r["cf_ms"] for r in on_disk["rows"]
                             if r["method"] == name and r["level"] == lv and r["cf_mode"] == mode)
                assert cfs == [float(c) for c in range(21)]
    assert {o["method"] for o in on_disk["operating_points"]} >= set(compare.METHODS) - {"Oracle"}


def test_quick_comparison_counts_are_consistent(quick_results):
    out, res = quick_results
    rows = res["rows"]
    by = {(r["method"], r["level"], r["cf_ms"], r["cf_mode"]): r for r in rows}
    for name in compare.METHODS:
        tot = by[(name, "total", 0.0, "causal")]
        assert tot["events"] == sum(by[(name, lv, 0.0, "causal")]["events"] for lv in ("4", "3", "2"))
        assert tot["FPn_free"] == sum(by[(name, lv, 0.0, "causal")]["FPn_free"] for lv in ("4", "3", "2"))
        # a causal filter can only remove positives: never more alarms nor rising edges (it may detect more
        # events: fewer false alarms hold the reaction when a collision begins)
        f15 = by[(name, "total", 15.0, "causal")]
        assert f15["alarms_free"] <= tot["alarms_free"] and f15["alarms_collision"] <= tot["alarms_collision"]
        assert f15["FPn_free"] <= tot["FPn_free"]
        assert f15["FA_free"] + f15["FA_collision"] + f15["release_alarms"] <= f15["alarms_free"] + f15["alarms_collision"]
        # both filter modes keep the same runs, so free-motion false positives agree
        assert by[(name, "total", 15.0, "paper")]["FPn_free"] == f15["FPn_free"]
    # the strength bands split exactly the evaluated events and detections of each method
    bs = res["by_strength"]
    assert set(bs["methods"]) == set(compare.METHODS)
    for name, bands in bs["methods"].items():
        tot = by[(name, "total", 0.0, "causal")]
        assert sum(b["events"] for b in bands) == tot["events"]
        assert sum(b["detected"] for b in bands) == tot["events"] - tot["DFn"]
    assert all(b["detected"] == b["events"] for b in bs["methods"]["Oracle"])
    # the oracle reads the true external torque: it misses nothing and fires within a few ms of the switch,
    # often before it (the contact starts before the force reaches the switch's 1 N)
    orc = by[("Oracle", "total", 0.0, "causal")]
    assert orc["DFn"] == 0 and orc["FA_free"] == 0
    assert orc["DD_mean_ms"] < 5.0 and orc["early"] > 0
    # the trivial detectors: Always-on pays one alarm per second of free motion, Never detects nothing
    on = by[("Always-on", "total", 0.0, "causal")]
    assert on["FA_per_hour_free"] == pytest.approx(3600.0, rel=0.05) and on["DFn"] > 0
    assert by[("Never", "total", 0.0, "causal")]["DFn"] == by[("Never", "total", 0.0, "causal")]["events"]
    ops = {o["method"]: o for o in res["operating_points"]}
    assert not ops["Always-on"]["reached"]


def test_quick_comparison_writes_tables_and_figures(quick_results):
    out, _ = quick_results
    md = (out / "results.md").read_text()
    for needle in ("MAD-CNN", "MOB-dyn", "Hybrid", "Operating points", "paper"):
        assert needle in md
    figs = json.loads((out / "figures.json").read_text())["figures"]
    assert len(figs) >= 4
    for f in figs:
        blob = open(f, "rb").read(8)
        assert blob == b"\x89PNG\r\n\x1a\n"
    model = json.loads((out / "identified_model.json").read_text())
    assert model["name"] == "identified"


def test_quick_mode_trains_enough_and_marks_what_learned_nothing(quick_results):
    out, res = quick_results
    by = {(r["method"], r["level"], r["cf_ms"], r["cf_mode"]): r for r in res["rows"]}
    mad = by[("MAD-CNN", "total", 0.0, "causal")]
    assert mad["events"] - mad["DFn"] >= mad["events"] / 2  # MAD-CNN detects at least half of the quick test set
    md = (out / "results.md").read_text()
    tables, _, hidden_section = md.partition("## Not reported: learned nothing at this scale")
    for name, m in res["methods"].items():
        if m["kind"] in ("learned", "hybrid"):
            if "val_rmse_share" in m:  # trained on free motion only: judged by its held-out prediction error
                assert name in ("FM-Net", "PI-Hybrid") and len(m["val_rmse"]) == 2
                nothing = m["val_rmse_share"] >= compare.ESTIMATOR_MIN_GAIN
            else:
                assert 0 <= m["train_detected"] <= m["train_events"] and m["train_events"] > 0
                nothing = m["train_detected"] < compare.LEARNED_MIN_TRAIN_SHARE * m["train_events"]
            assert (m.get("learned") is False) == nothing, name
            cell = re.compile(rf"\| {re.escape(name)} \|")
            if nothing:  # marked, and never shown as a result
                assert cell.search(hidden_section) and not cell.search(tables), name
            else:
                assert cell.search(tables), name
        else:
            assert "learned" not in m


def test_unknown_method_is_refused(capsys, tmp_path):
    assert compare.main(["--quick", "--methods", "MAD-CNNN", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: unknown methods ['MAD-CNNN']")
    assert not (tmp_path / "o").exists()


def test_the_conditioned_methods_run_only_when_named():
    """The "+cond" rows are opt-in: the default method list stays the plain comparison's, --methods may name them,
    and they need the identified model (the declared payload's gravity torque) though they are learned."""
    assert set(compare.OPT_IN) == set(methods.CONDITIONED) and not set(compare.OPT_IN) & set(compare.METHODS)
    assert compare.ALL_METHODS.index("Hybrid") < compare.ALL_METHODS.index("M-CNN+cond")
    a = compare.parse_args(["--methods", "M-CNN", "M-CNN+cond", "--out", "o"])
    assert a.methods == ["M-CNN", "M-CNN+cond"]
    assert methods.needs_model(["M-CNN+cond"]) and not methods.needs_model(["M-CNN", "MAD-CNN"])
    ctx = compare.simulated_context(None, default_config(), 0, True)
    with pytest.raises(ConfigError, match="M-CNN\\+cond: needs the identified dynamic model"):
        methods.build("M-CNN+cond", ctx)
    det = methods.build("MAD-CNN+cond", ctx.with_(model=nominal_arm()))
    assert det.condition == ("switch",) and det.payload_compensation and det.input_channels[-1] == "switch"


def test_mob_true_is_mob_const_on_the_truth_and_runs_only_where_a_simulation_knows_it(capsys):
    """MOB-true: a reference row beside the oracle in every simulated world, MOB-const's observer and threshold on
    the world's true model reading the true payload; it needs the truth, so the studies of real recordings leave it
    out."""
    from studies import madcnn_data, real
    from vsadyn.sim import true_arm

    spec = methods.method("MOB-true")
    assert spec.kind == "reference" and spec.needs_truth and spec.train == methods.method("MOB-const").train
    assert compare.METHODS.index("MOB-true") == compare.METHODS.index("Oracle") + 1
    assert methods.needs_truth(["MOB-const", "Oracle", "MOB-true", "MOB-true+blank100ms"]) == \
        ["Oracle", "MOB-true", "MOB-true+blank100ms"]
    assert not methods.needs_model(["MOB-true"])
    with pytest.raises(ConfigError, match="MOB-true: needs the world's true model \\(a simulation knows it\\)"):
        methods.build("MOB-true", methods.Context())
    cfg = default_config()
    ctx = compare.simulated_context(nominal_arm(), cfg, 0, True)
    det, const = methods.build("MOB-true", ctx), methods.build("MOB-const", ctx)
    assert det.model.name == true_arm(cfg).name == "true" and det.payload == "true" and det.needs_truth
    assert {k: v for k, v in vars(det).items() if k not in ("model", "payload")} == \
        {k: v for k, v in vars(const).items() if k not in ("model", "payload")}
    assert const.payload == "declared" and not const.needs_truth
    assert "MOB-true" in madcnn_data.NOT_RUN and "MOB-true" not in madcnn_data.METHODS
    assert "MOB-true" not in real.RUNNABLE and not methods.needs_truth(real.RUNNABLE)
    assert compare.main(["--data-mat", "d", "--methods", "MOB-true", "--out", "o"]) == 2
    assert "MOB-true" in capsys.readouterr().err


def test_the_reset_time_is_the_always_on_detectors_price(tmp_path, sim_data):
    res = compare.run(["--quick", "--methods", "Always-on", "--reset-s", "0.5", "--out", str(tmp_path / "o"),
                       "--data", str(sim_data), "--no-progress"])
    row = next(r for r in res["rows"] if r["method"] == "Always-on" and r["level"] == "total"
               and r["cf_ms"] == 0.0 and r["cf_mode"] == "causal")
    assert row["FA_per_hour_free"] == pytest.approx(7200.0, rel=0.05)  # two alarms per second of free motion
    assert res["config"]["evaluation"]["reset_s"] == 0.5


def test_several_seeds_give_mean_and_spread(tmp_path, sim_data):
    res = compare.run(["--quick", "--seeds", "0", "1", "--methods", "MOB-const", "Oracle", "--out", str(tmp_path / "o"),
                        "--data", str(sim_data), "--no-progress"])
    assert res["config"]["seeds"] == [0, 1]
    row = next(r for r in res["rows"] if r["method"] == "Oracle" and r["level"] == "total"
               and r["cf_ms"] == 0.0 and r["cf_mode"] == "causal")
    assert row["n_seeds"] == 2
    assert row["events_std"] >= 0.0
    # the two seeds simulate different data, so the event counts differ
    per_seed = [json.loads((Path(p) / "manifest.json").read_text()) for p in res["config"]["datasets"]]
    assert len(per_seed) == 2 and [m["seed"] for m in per_seed] == [0, 1]
    assert [f["sha256"] for f in per_seed[0]["files"]] != [f["sha256"] for f in per_seed[1]["files"]]


def test_scenario_file_changes_the_simulated_robot(tmp_path, sim_data):
    """A scenario with heavier rotors: the pipeline simulates that robot and identifies its rotor inertia."""
    scen = tmp_path / "heavy_rotors.json"
    scen.write_text(json.dumps({"plant_deviation": {"rotor_inertia": [0.30, 0.25]}}))
    args = ["--quick", "--methods", "MOB-const", "Oracle", "--data", str(sim_data), "--no-progress"]
    base = compare.run(args + ["--out", str(tmp_path / "a")])
    heavy = compare.run(args + ["--out", str(tmp_path / "b"), "--scenario", str(scen)])
    assert heavy["config"]["config_hash"] != base["config"]["config_hash"]
    assert heavy["config"]["scenario"] == str(scen)
    nominal_B = np.array(default_config()["actuator"]["rotor_inertia"])
    for out, dev in (("a", default_config()["plant_deviation"]["rotor_inertia"]), ("b", [0.30, 0.25])):
        B = np.array(json.loads((tmp_path / out / "identified_model.json").read_text())["rotor_inertia"])
        # quick data (about 20 s) identifies B within a few percent; the two robots differ by 25-30 %
        np.testing.assert_allclose(B, nominal_B * (1 + np.array(dev)), rtol=0.08)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"sensors": {"tau_J_nosie": [0.1, 0.1]}}))
    with pytest.raises(ConfigError, match="unknown config key 'sensors.tau_J_nosie'"):
        compare.run(args + ["--out", str(tmp_path / "c"), "--scenario", str(bad)])
    assert not (tmp_path / "c").exists()


def test_worlds_side_by_side(tmp_path, quick_results, sim_data):
    """--worlds runs the comparison per world; the ideal world's rows are those of the plain run."""
    out0, res0 = quick_results
    args = ["--quick", "--methods", "MOB-const", "Oracle", "Never", "--data", str(sim_data), "--no-progress",
            "--worlds", "ideal", "offset_drift", "--out", str(tmp_path / "w")]
    res = compare.run(args)
    assert set(res["worlds"]) == {"ideal", "offset_drift"}
    plain = {(r["method"], r["level"], r["cf_ms"], r["cf_mode"]): r for r in res0["rows"]
             if r["method"] in ("MOB-const", "Oracle", "Never")}
    ideal = {(r["method"], r["level"], r["cf_ms"], r["cf_mode"]): r for r in res["worlds"]["ideal"]["rows"]}
    assert ideal.keys() == plain.keys()
    assert all(ideal[k]["DFn"] == plain[k]["DFn"] and ideal[k]["FA_free"] == plain[k]["FA_free"] for k in ideal)
    drift = res["worlds"]["offset_drift"]["config"]
    assert drift["effects"] == {"calibration": {"offset_drift": 1.0}, "operation": {"offset_drift": 1.0}}
    assert drift["scenario"] == "studies/scenarios/offset_drift.json"
    summary = json.loads((tmp_path / "w" / "worlds.json").read_text())
    assert set(summary["worlds"]) == {"ideal", "offset_drift"}
    for w in ("ideal", "offset_drift"):
        assert (tmp_path / "w" / w / "results.json").is_file()
        assert summary["worlds"][w]["operating_points"]["MOB-const"]["method"] == "MOB-const"
    md = (tmp_path / "w" / "worlds.md").read_text()
    assert "| MOB-const |" in md and "offset_drift" in md and "RMSE over the noise floor" in md
    assert (tmp_path / "w" / "figures" / "worlds.png").stat().st_size > 10_000
    # the drifted offsets move the model-based detector's false alarms, not the reference rows'
    never = [r for r in res["worlds"]["offset_drift"]["rows"] if r["method"] == "Never" and r["level"] == "total"]
    assert all(r["DFn"] == r["events"] for r in never)
