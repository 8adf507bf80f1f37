"""The robustness study runs end to end at a tiny scale, keeps its promises, and refuses mistakes up front."""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest

from studies import compare, methods, robustness
from vsadyn import ArmModel, Recording, metrics
from vsadyn.dataset import load_dataset
from vsadyn.sim import default_config, merge_config

METHODS = ("MOB-const", "Oracle", "Never")
EXTRA = {"effect", "magnitude", "column", "threshold_scale", "retune_reached"}


@pytest.fixture(scope="module")
def tiny_args(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    # one batch in this process: the same recordings (batches and workers change no number), no worker start-up
    serial = tmp_path_factory.mktemp("scenario") / "serial.json"
    serial.write_text(json.dumps({"sim": {"n_batches": 1, "n_workers": 1}}))
    # a named scenario that is the gear_ripple x1 world written as a file: simulated once, its rows those of x1
    named = serial.parent / "ripple.json"
    named.write_text(json.dumps({"sim": {"n_batches": 1, "n_workers": 1}, "effects": {"gear_ripple": {"scale": 1.0}}}))
    return ["--quick", "--effects", "gear_ripple", "--magnitudes", "0", "1", "--methods", *METHODS,
            "--data", str(data), "--scenario", str(serial), "--scenarios", str(named), "--no-progress",
            "--no-identification"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, tiny_args):
    out = tmp_path_factory.mktemp("robustness")
    res = robustness.run(tiny_args + ["--out", str(out)])
    return out, res


def test_the_cells_give_the_same_rows_in_two_processes(tiny, tiny_args, tmp_path):
    """The calibration (a cell per method) and the operation worlds (a cell per world and method) in two
    local processes: the same rows, bit for bit, as one after the other in this process."""
    _, res = tiny
    two = robustness.run(tiny_args + ["--out", str(tmp_path / "two"), "--workers", "2"])
    assert two["rows"] == res["rows"]
    assert two["retune"] == res["retune"]
    assert two["calibration"]["rows"] == res["calibration"]["rows"]


def _plain(row):
    return {k: v for k, v in row.items() if k not in EXTRA}


def test_writes_results_with_the_documented_keys(tiny):
    out, res = tiny
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk == res
    assert res["format"] == robustness.FORMAT and res["version"] == 1
    cfg = res["config"]
    for key in ("seed", "scale", "quick", "effects", "magnitudes", "operating_filters", "wall_s", "retune_scales"):
        assert key in cfg, key
    assert cfg["effects"] == ["gear_ripple"] and cfg["magnitudes"] == [0.0, 1.0]
    assert cfg["scale"] == compare.QUICK_SCALE and cfg["quick"] is True
    assert set(cfg["operating_filters"]) == set(METHODS)
    assert res["identification"] is None
    rows = res["rows"]
    groups = {}
    for r in rows:
        assert set(metrics.ROW_FIELDS) | {"effect", "magnitude", "column"} <= set(r)
        assert r["cf_mode"] == "causal" and r["cf_ms"] == cfg["operating_filters"][r["method"]]["cf_ms"]
        groups.setdefault((r["effect"], r["magnitude"], r["column"]), []).append(r)
    # one row per detector x world x column x level; reference rows have no retuned column
    named = {robustness.scenario_key(n) for n in ("ripple", robustness.AS_CALIBRATED)}
    assert cfg["scenarios"] == [robustness.AS_CALIBRATED, "ripple"]
    assert set(groups) == ({("gear_ripple", m, c) for m in (0.0, 1.0) for c in ("tuned", "retuned")}
                           | {(k, 1.0, c) for k in named for c in ("tuned", "retuned")})
    for (e, m, c), rs in groups.items():
        want = set(METHODS) if c == "tuned" else {"MOB-const"}
        assert {r["method"] for r in rs} == want
        assert sorted((r["method"], r["level"]) for r in rs) == sorted((x, lv) for x in want
                                                                        for lv in ("4", "3", "2", "total"))
        # each world's rows are valid rows of the comparison's schema
        metrics.validate_results({"schema": metrics.SCHEMA, "config": {},
                                 "methods": {x: {"kind": methods.KINDS_OF[x], "train_s": 0.0, "step_us": None}
                                             for x in want},
                                 "rows": [_plain(r) for r in rs]})
        if c == "retuned":
            ratios = {t["scale_operation"] / t["scale_calibration"] for t in res["retune"]
                      if t["effect"] == e and t["magnitude"] == m and t["method"] == rs[0]["method"]}
            assert all(t["scale_operation"] in robustness.RETUNE_SCALES for t in res["retune"])
            assert all(r["threshold_scale"] in ratios for r in rs if r["method"] == rs[0]["method"])
    md = (out / "results.md").read_text()
    for needle in ("## Tuned", "## Retuned", "gear_ripple x1", "FA/h · DFn", "Which family degrades most",
                   "MOB-const"):
        assert needle in md, needle
    assert (out / "figures" / "robustness_heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "identified_model.json").is_file()


def test_magnitude_zero_is_the_calibration_world(tiny):
    """With the effect off, the operation world's test data are the calibration's: the same rows."""
    _, res = tiny
    cal = {(r["method"], r["level"]): _plain(r) for r in res["calibration"]["rows"]}
    zero = [r for r in res["rows"] if r["magnitude"] == 0.0 and r["column"] == "tuned"]
    assert len(zero) == len(cal) == 4 * len(METHODS)
    for r in zero:
        assert _plain(r) == cal[(r["method"], r["level"])], (r["method"], r["level"])


def test_a_named_scenario_is_its_world_against_the_world_as_calibrated(tiny):
    """The named scenario (the gear_ripple x1 world as a file) gives x1's rows, and the world as calibrated
    (the operation world of --scenario, no effect added) x0's; its degradation is measured against the latter."""
    out, res = tiny

    def rows(effect, magnitude):
        return sorted((json.dumps(_plain(r), sort_keys=True) for r in res["rows"]
                       if r["effect"] == effect and r["magnitude"] == magnitude), key=str)

    assert rows(robustness.scenario_key("ripple"), 1.0) == rows("gear_ripple", 1.0)
    assert rows(robustness.scenario_key(robustness.AS_CALIBRATED), 1.0) == rows("gear_ripple", 0.0)
    assert res["config"]["datasets"]["ripple"] == res["config"]["datasets"]["gear_ripple x1"]
    deg = {d["effect"]: d for d in robustness.degradation(res)}
    d = deg[robustness.scenario_key("ripple")]
    assert d["against"] == robustness.AS_CALIBRATED
    assert d["families"] == deg["gear_ripple"]["families"]  # the same worlds on both sides
    md = (out / "results.md").read_text()
    assert re.search(r"\| gear_ripple x1 \| as calibrated \| ripple \|", md), md
    assert f"ripple (against {robustness.AS_CALIBRATED})" in md


def test_the_retuned_threshold_meets_the_budget_on_the_operation_free_motion(tiny):
    """Recomputed from the files: the detector refitted, scored on the world's train_free, evaluated by metrics."""
    out, res = tiny
    cal_ds = load_dataset(res["config"]["datasets"]["calibration"])
    model = ArmModel.load_json(out / "identified_model.json")
    det = compare.build_detector("MOB-const", model, default_config(), 0, True).fit(cal_ds.select("train_free"))
    cf = res["config"]["operating_filters"]["MOB-const"]["cf_ms"]
    budget = metrics.MAX_FA_PER_HOUR_FREE
    for t in [t for t in res["retune"] if t["method"] == "MOB-const"]:
        ds = load_dataset(res["config"]["datasets"][robustness.world_name(t["effect"], t["magnitude"])])
        free = ds.select("train_free")
        assert free and all(r.meta["split"] == "train_free" for r in free)
        scores = [det.score(r) for r in free]

        def fa_per_hour(scale, scores=scores, fs=free[0].fs):
            ev = metrics.evaluation.evaluate_many([(None, sc > scale, True) for sc in scores], fs, cf, "causal")
            return ev.FA_per_hour_free

        s_op = t["scale_operation"]
        assert t["retune_reached"] and fa_per_hour(s_op) <= budget
        smaller = [x for x in robustness.RETUNE_SCALES if x < s_op]
        if smaller:  # the smallest factor that meets the budget
            assert fa_per_hour(smaller[-1]) > budget
        # the same rule on the calibration world's own free motion gives the reference factor
        cal_scores = [det.score(r) for r in cal_ds.select("train_free")]
        ok = [x for x in robustness.RETUNE_SCALES
              if metrics.evaluation.evaluate_many([(None, sc > x, True) for sc in cal_scores], free[0].fs, cf,
                                       "causal").FA_per_hour_free <= budget]
        assert t["scale_calibration"] == ok[0]
        s = s_op / t["scale_calibration"]
        if t["magnitude"] == 0:  # no change of world: the retuned threshold is the calibrated one
            assert s == 1.0
        # the retuned test rows are that threshold's evaluation of the world's test data
        test = [r for lv in (4, 3, 2) for r in ds.select("test_collision", lv) + ds.select("test_free", lv)]
        ev = metrics.evaluation.evaluate_many([metrics.trace(r, det.score(r) > s) for r in test], test[0].fs, cf, "causal")
        row = next(r for r in res["rows"] if r["method"] == "MOB-const" and r["effect"] == t["effect"]
                   and r["magnitude"] == t["magnitude"] and r["column"] == "retuned" and r["level"] == "total")
        assert (row["DFn"], row["FA_free"], row["FA_collision"]) == (ev.DFn, ev.fa_free, ev.fa_collision)
        assert row["threshold_scale"] == s


def test_the_retune_picks_the_smallest_scale_within_the_budget():
    fs = 1000.0
    score = np.zeros(60000)
    score[[10000, 30000, 50000]] = [2.0, 1.5, 1.2]  # three spikes: the scale must clear the highest

    rec = Recording.from_arrays(np.zeros((score.size, 2)), fs=fs, meta={"split": "train_free"})

    t = robustness.retune([(rec, score)], 1.0, fs, 0.0)
    assert t["retune_reached"] and t["threshold_scale"] == 2.0 and t["FA_per_hour_free_train"] == 0.0
    t = robustness.retune([(rec, score * 100)], 1.0, fs, 0.0)
    assert not t["retune_reached"] and t["threshold_scale"] == max(robustness.RETUNE_SCALES)


def test_a_learned_detector_that_learned_nothing_is_marked_not_shown(tiny, tmp_path):
    _, res = tiny
    fake = copy.deepcopy(res)
    fake["config"]["methods"].insert(1, "MAD-CNN")
    fake["methods"]["MAD-CNN"] = dict(fake["methods"]["MOB-const"], kind="learned", learned=False, threshold=0.5,
                                      train_events=10, train_detected=1)
    for key in ("rows",):
        fake[key] += [dict(r, method="MAD-CNN") for r in res[key] if r["method"] == "MOB-const"]
    fake["calibration"]["rows"] += [dict(r, method="MAD-CNN") for r in res["calibration"]["rows"]
                                    if r["method"] == "MOB-const"]
    md = robustness.render_markdown(fake)
    tables, _, hidden = md.partition("## Not reported: learned nothing at this scale")
    assert re.search(r"\| MAD-CNN \| 1/10 \|", hidden)
    assert not re.search(r"\| MAD-CNN \|", tables)
    (tmp_path / "figures").mkdir()
    assert robustness._figure(fake, tmp_path).is_file()


@pytest.mark.parametrize("args, message", [
    (["--effects", "gear_rippel"], r"unknown effects \['gear_rippel'\]; expected some of \["),
    (["--magnitudes", "0", "-1"], r"--magnitudes: expected finite numbers >= 0"),
    (["--magnitudes", "nan"], r"--magnitudes: expected finite numbers >= 0"),
    (["--methods", "MOB-cnst"], r"unknown methods \['MOB-cnst'\]"),
    (["--scale", "0"], r"--scale: expected a positive factor"),
    (["--scenarios", "no_such_world"], r"world 'no_such_world': expected a scenario file or one of \["),
])
def test_a_mistake_prints_one_line_exits_2_and_writes_nothing(args, message, tmp_path, capsys):
    out = tmp_path / "o"
    assert robustness.main(["--quick", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and re.search(message, err[0]), err
    assert not out.exists()


def test_a_bad_worlds_file_fails_before_anything_is_written(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"operation": {"effects": {"gear_ripple": {"scael": 1.0}}}}))
    out = tmp_path / "o"
    assert robustness.main(["--quick", "--out", str(out), "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scael" in err[0], err
    assert not out.exists()


def test_the_identification_table_is_made_once_and_read_from_the_fit_cache(tmp_path):
    """Each effect identified as a cell; the same data and code again: the same rows, read from the cache."""
    cal = merge_config(default_config(), {"sim": {"n_batches": 1, "n_workers": 1}})
    kw = dict(seed=0, scale=compare.QUICK_SCALE, out=tmp_path / "out", data_root=tmp_path / "data", progress=False,
              fit_cache=tmp_path / "fitted")
    first = robustness.identification_table(cal, ["gear_ripple"], **kw)
    entries = sorted((tmp_path / "fitted" / "identification-validation").glob("*.json"))
    assert len(entries) == 1
    again = robustness.identification_table(cal, ["gear_ripple"], **kw)
    assert again == first
    (row,) = first
    assert row["effect"] == "gear_ripple" and row["n_samples"] > 0
    assert row["worst_over_noise"] == max(row["rmse_over_noise"]) and len(row["rmse"]) == 2
    # no cache: identified again, the same numbers
    assert robustness.identification_table(cal, ["gear_ripple"], **dict(kw, fit_cache=None)) == first
