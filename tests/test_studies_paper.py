"""The paper's claims: the verdict rule on hand-made numbers, the claims table, and `--quick` end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from studies import claims as C
from studies import compare, paper
from vsadyn import ConfigError, Recording
from vsadyn.dataset import load_dataset

RESULT_KEYS = {"claim", "paper", "ours", "ci_low", "ci_high", "verdict", "mode", "world"}


def _claim(paper_value, better="lower", rule="point", untestable=None):
    return C.Claim("t", "test", "a hand-made claim", paper_value, "value", (C.Read("MAD-CNN", "DD"),), "ms", "here",
                   better=better, rule=rule, untestable=untestable)


# --------------------------------------------------------------------------- the rule
@pytest.mark.parametrize("paper_value, better, ours, lo, hi, outcome, gap", [
    (12.0, "lower", 13.0, 11.0, 15.0, "reproduced", 1.0),       # the paper's value inside our interval
    (12.0, "lower", 9.0, 8.0, 10.0, "reproduced", -3.0),        # better (lower) than the paper's
    (12.0, "lower", 20.0, 18.0, 22.0, "not reproduced", 8.0),   # worse: the gap
    (12.0, "higher", 20.0, 18.0, 22.0, "reproduced", 8.0),      # better where higher is better
    (12.0, "higher", 9.0, 8.0, 10.0, "not reproduced", -3.0),
    (0.0, "lower", 0.0, 0.0, 0.0, "reproduced", 0.0),           # an exact zero, a zero-width interval
    (0.0, "lower", 57.0, 49.0, 64.0, "not reproduced", 57.0),   # 57 [49, 64] of 516 missed against 0
    (12.0, "lower", 13.0, None, None, "not reproduced", 1.0),   # no interval: the value alone decides
])
def test_point_rule(paper_value, better, ours, lo, hi, outcome, gap):
    got, g, detail = C.judge(_claim(paper_value, better), ours, lo, hi)
    assert got == outcome and g == pytest.approx(gap) and detail


@pytest.mark.parametrize("lo, hi, outcome, why", [
    (1.0, 5.0, "reproduced", "same ordering"),
    (-2.0, 5.0, "not reproduced", "not resolved"),
    (-6.0, -1.0, "not reproduced", "opposite ordering"),
])
def test_sign_rule_judges_an_ordering(lo, hi, outcome, why):
    got, gap, detail = C.judge(_claim(2.0, better="higher", rule="sign"), (lo + hi) / 2, lo, hi)
    assert got == outcome and why in detail
    assert gap == pytest.approx((lo + hi) / 2 - 2.0)


def test_untestable_and_unmeasured_claims_get_no_gap():
    assert C.judge(_claim(None, untestable="only in a figure"), 3.0, 1.0, 4.0)[:2] == ("not testable here", None)
    assert C.judge(_claim(12.0), None)[:2] == ("not testable here", None)
    with pytest.raises(ConfigError, match="expected an interval low <= high"):
        C.judge(_claim(12.0), 5.0, 6.0, 4.0)


# --------------------------------------------------------------------------- the claims table
def test_the_claims_table_holds_what_the_issue_lists():
    C.check_claims()
    ids = {c.id for c in C.CLAIMS}
    for m in C.ABLATION:  # the ablation table per level and in total: DFn, DD and FPn of five architectures
        for fld in C.FIELDS:
            assert {f"ablation:{m}:{fld}:{lv}" for lv in ("4", "3", "2", "total")} <= ids
    assert {"ranking:MD-CNN-MAD-CNN:DFn", "ranking:MA-CNN-M-CNN:DFn", "filter:DFn_upto_15ms", "filter:DFn_20ms",
            "filter:DD_max_increase", "robustness:DFn_level2-level4", "data:DFn_gain_of_more_data"} <= ids
    for m in C.BASELINES:  # the comparison, without and with the filter
        assert {f"comparison:{m}:{f}:{cf}ms" for f in C.FIELDS for cf in ("0", "15")} <= ids
    assert C.claim_by_id("ablation:MAD-CNN:FPn:total").paper == 581
    assert C.claim_by_id("filter:DFn_20ms").reads[0].per_events == 512
    # the transcribed table adds up: the totals are the sums of the levels
    for m, t in C.PAPER_ABLATION.items():
        for fld in ("DFn", "FPn"):
            assert sum(t[fld][:3]) == t[fld][3], (m, fld)
    with pytest.raises(ConfigError, match="unknown factors"):
        C.check_claims([C.Claim("x", "g", "x", 0.0, "value", (C.Read("MAD-CNN", "DFn"),), "u", "s",
                                explain=("luck",))])
    with pytest.raises(ConfigError, match="number of reads"):
        C.check_claims([C.Claim("x", "g", "x", 0.0, "diff", (C.Read("MAD-CNN", "DFn"),), "u", "s")])


def _rows(events=100, dfn=10, dd=8.0, fp=20, fa=5, free=30.0, cf=(0.0,)):
    """A method's rows by (level, cf, mode): ``dfn`` of ``events`` missed, DD ``dd + cf``, ``fp`` rising edges and
    ``fa`` false alarms in ``free`` minutes of free motion."""
    return {(lv, c, mode): {"events": events, "DFn": dfn, "DD_mean_ms": dd + c, "FPn_free": fp, "FA_free": fa,
                            "free_minutes": free}
            for lv in ("4", "total") for c in cf for mode in ("paper", "causal")}


def test_measures_normalise_to_the_paper_scale():
    rows = {"A": _rows(), "B": _rows(dfn=30, fp=60), "C": _rows(cf=(0.0, 5.0, 10.0))}

    def get(read):
        return rows.get

    r = C.read_value(rows.get, C.Read("A", "DFn"), "paper")
    assert r == pytest.approx(10 * 516 / 100)  # per the paper's 516 events
    assert C.read_value(rows.get, C.Read("A", "DFn", "4"), "paper") == pytest.approx(10 * 172 / 100)
    assert C.read_value(rows.get, C.Read("A", "FPn"), "paper") == pytest.approx(20 * 45 / 30)  # rising edges
    assert C.read_value(rows.get, C.Read("A", "FPn"), "causal") == pytest.approx(5 * 45 / 30)  # false alarms
    assert C.read_value(rows.get, C.Read(("A", "B"), "FPn"), "paper") == pytest.approx((30 + 90) / 2)
    assert C.read_value(rows.get, C.Read("C", "DD", cf_ms=(0.0, 5.0, 10.0)), "paper") == 18.0  # the largest
    assert C.read_value(rows.get, C.Read("Z", "DD"), "paper") is None  # not run
    rel = C.Claim("r", "g", "r", 6.5, "rel_change", (C.Read("C", "DD", cf_ms=(5.0, 10.0)), C.Read("C", "DD")), "%", "s")
    assert C.measure_value(rel, get, "paper") == pytest.approx(100 * (18 / 8 - 1))
    diff = C.Claim("d", "g", "d", 2.0, "diff", (C.Read("B", "DFn"), C.Read("A", "DFn")), "u", "s")
    assert C.measure_value(diff, get, "paper") == pytest.approx(20 * 516 / 100)
    assert C.gap_share(diff, 10.0, 6.0) == pytest.approx(0.5)  # closes half of the gap 10 - 2


def _cells(dfn_by_variant, reps, world="firm_hits", events=100):
    """Hand-made cells of MAD-CNN: per variant, the failures of each replicate (in the order of ``reps``)."""
    out = {}
    for v, dfns in dfn_by_variant.items():
        for (d, t), dfn in zip(reps, dfns):
            out[(world, d, t, "MAD-CNN", v)] = {"index": _rows(events=events, dfn=dfn), "events": {}, "info": {}}
    return out


def test_a_full_run_judges_over_replicates_and_explains_the_gap():
    reps = [(0, 0), (1, 1), (2, 2)]
    claim = C.claim_by_id("ablation:MAD-CNN:DFn:total")
    cells = _cells({"base": [8, 10, 12], "paper_faithful": [0, 0, 0], "label": [8, 10, 12]}, reps)
    inst = paper.claim_instances(cells, reps, ["MAD-CNN"], ["firm_hits"], True, "", 4.0, claims=[claim])
    assert [i["mode"] for i in inst] == ["paper", "causal"]
    i = inst[0]
    assert i["interval"] == "replicates" and i["n"] == 3
    assert i["ours"] == pytest.approx(10 * 516 / 100)
    assert i["ci_low"] <= i["ours"] <= i["ci_high"] and i["ci_low"] >= 8 * 516 / 100
    assert i["verdict"] == "not reproduced" and i["gap"] == pytest.approx(51.6)
    done = paper.explain_instances(inst, cells, reps, reps, [0, 1, 2], {"MAD-CNN": {"changed": False}},
                                   ["firm_hits"], "failed", 4.0)
    eff = {e["factor"]: e for e in done[0]["explanations"]}
    assert set(eff) == set(claim.explain) - {"light_touches"}  # one world here: no world to compare with
    pf = eff["preprocessing"]
    assert pf["effect"] == pytest.approx(-51.6) and pf["closes_gap"] and pf["gap_share"] == pytest.approx(1.0)
    assert eff["label"]["effect"] == pytest.approx(0.0) and not eff["label"]["closes_gap"]
    assert eff["training_length"]["effect"] is None  # no cells of that variant: not measured, said so
    assert eff["seed"]["sd"] == pytest.approx(0.0) or eff["seed"]["n"] < 2
    assert done[0]["moved_most_by"] == "preprocessing" and done[0]["closed_by"] == ["preprocessing"]
    # a claim whose paper value lies in the interval is reproduced, and not explained
    ok = paper.claim_instances(_cells({"base": [0, 1, 0]}, reps), reps, ["MAD-CNN"], ["firm_hits"], True, "",
                               4.0, claims=[claim])
    assert ok[0]["verdict"] == "reproduced" and ok[0]["ci_low"] == 0.0
    assert paper.explain_instances(ok, cells, reps, reps, [0], {}, ["firm_hits"], "failed", 4.0) == []
    # the same numbers in a run too small to decide: no verdict
    small = paper.claim_instances(cells, reps, ["MAD-CNN"], ["firm_hits"], False, "--quick", 4.0, claims=[claim])
    assert small[0]["verdict"] == "needs a full run" and small[0]["gap"] is None


def test_a_claim_of_a_method_not_run_is_not_testable():
    reps = [(0, 0)]
    claim = C.claim_by_id("ranking:MD-CNN-MAD-CNN:DFn")
    inst = paper.claim_instances(_cells({"base": [3]}, reps), reps, ["MAD-CNN"], ["firm_hits"], True, "", 4.0,
                                 claims=[claim])
    assert inst[0]["verdict"] == "not testable here" and "MD-CNN" in inst[0]["detail"]
    with pytest.raises(ConfigError, match="cell kind"):
        paper.paper_cell("train")


def test_without_a_learning_curve_the_data_claim_is_not_testable():
    reps = [(0, 0), (1, 1)]
    claim = C.claim_by_id("data:DFn_gain_of_more_data")
    cells = _cells({"base": [3, 5]}, reps)
    # the 4 min cells alone: reading them as the "longest" would compare a run with itself (a gain of 0)
    inst = paper.claim_instances(cells, reps, ["MAD-CNN"], ["firm_hits"], True, "", 4.0, claims=[claim])
    assert all(i["verdict"] == "not testable here" and "--minutes" in i["detail"] for i in inst)
    assert all(i["ours"] is None for i in inst)
    # with a curve point at 16 min the claim is measured: 4 min minus 16 min, per replicate
    cells.update(_cells({"minutes=16": [1, 1]}, reps))
    got = paper.claim_instances(cells, reps, ["MAD-CNN"], ["firm_hits"], True, "", 16.0, claims=[claim])
    assert got[0]["ours"] == pytest.approx((2 + 4) / 2 * 516 / 100)
    assert paper.parse_args(["--minutes"]).minutes == []


def test_a_cell_shows_a_provisional_outcome_only_as_such():
    base = {"ours": 40.0, "ci_low": 30.0, "ci_high": 50.0, "verdict": "needs a full run", "gap": None}
    assert paper._cell(base) == "40.0 [30.0, 50.0] needs a full run"
    prov = {**base, "provisional_outcome": "not reproduced", "provisional_gap": 40.0}
    assert paper._cell(prov) == "40.0 [30.0, 50.0] needs a full run (provisional: not reproduced, gap +40.0)"
    assert "gap" not in paper._cell({**prov, "provisional_outcome": "reproduced"})
    done = {**base, "verdict": "not reproduced", "gap": 40.0}
    assert paper._cell(done) == "40.0 [30.0, 50.0] **not reproduced** (gap +40.0)"


def test_replicates_pair_every_training_seed_with_a_data_seed():
    assert paper.replicates([0, 1, 2, 3, 4], [0, 1, 2]) == [(0, 0), (1, 1), (2, 2), (0, 3), (1, 4)]
    assert paper.replicates([7], [0, 1]) == [(0, 7), (1, 7)]
    ok, why = paper.full_run(False, 1.0, None, [0, 1, 2, 3, 4], [0, 1, 2])
    assert ok and why == ""
    ok, why = paper.full_run(True, 0.04, 3, [0], [0])
    assert not ok and "--quick" in why and "fewer than 5" in why and "fewer than 3" in why


def test_relabelling_is_the_switch_law_on_the_recorded_force():
    n = 400
    force = np.zeros(n)
    force[100:200] = np.sin(np.linspace(0, np.pi, 100)) * 10.0  # a 10 N hit
    force[300:350] = np.sin(np.linspace(0, np.pi, 50)) * 3.0    # a 3 N touch
    t = np.arange(n) / 1000.0
    rec = Recording(t=t, q=np.zeros((n, 2)), dq=np.zeros((n, 2)), label=(force > 1.0).astype(np.int8),
                    contact_force=force)
    assert rec.n_events == 2
    firm = compare.relabelled(rec, 5.0)
    assert firm.n_events == 1 and np.array_equal(firm.label, (force > 5.0).astype(np.int8))
    assert np.array_equal(compare.relabelled(rec, 1.0).label, rec.label)


# --------------------------------------------------------------------------- --quick end to end
QUICK = ["--quick", "--scale", "0.01", "--train-scale", "0.05", "--epochs", "1", "--methods", "MAD-CNN", "MNN",
         "--minutes", "8", "--explain", "all", "--explain-replicates", "1", "--no-progress"]


@pytest.fixture(scope="module")
def quick(tmp_path_factory, sim_data):
    out = tmp_path_factory.mktemp("paper")
    res = paper.run(QUICK + ["--out", str(out), "--data", str(sim_data)])
    return out, res


def test_quick_writes_one_object_per_claim_world_and_mode(quick):
    out, res = quick
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk == res
    assert len(res["claims"]) == len(C.CLAIMS) * len(paper.WORLDS) * len(paper.MODES)
    seen = {(c["id"], c["world"], c["mode"]) for c in res["claims"]}
    assert len(seen) == len(res["claims"])
    assert {c["world"] for c in res["claims"]} == {"firm_hits", "default"}
    assert {c["mode"] for c in res["claims"]} == {"paper", "causal"}
    for c in res["claims"]:
        assert RESULT_KEYS <= set(c), c["id"]
        assert isinstance(c["claim"], str) and c["claim"]
        assert c["paper"] is None or isinstance(c["paper"], (int, float))
        for k in ("ours", "ci_low", "ci_high"):
            assert c[k] is None or isinstance(c[k], (int, float)), (c["id"], k)
        if c["ci_low"] is not None:
            assert c["ci_low"] <= c["ours"] <= c["ci_high"], c["id"]
        assert c["verdict"] in C.VERDICTS


def test_quick_gives_no_verdict_only_its_shape(quick):
    _, res = quick
    assert res["config"]["full_run"] is False and "--quick" in res["config"]["why_not_full"]
    assert res["config"]["interim"] is False  # the final results replaced the interim ones
    assert res["verdicts"] == list(C.VERDICTS)
    run = set(res["config"]["methods"])
    for c in res["claims"]:
        claim = C.claim_by_id(c["id"])
        assert c["verdict"] not in ("reproduced", "not reproduced") and c["gap"] is None
        assert "rule_outcome" not in c
        if claim.untestable is not None or not set(claim.methods) <= run:
            assert c["verdict"] == "not testable here"
        else:
            assert c["verdict"] == "needs a full run", c["id"]
    # ours is measured where the methods ran: MAD-CNN's failures in total, every world and mode
    mad = [c for c in res["claims"] if c["id"] == "ablation:MAD-CNN:DFn:total"]
    assert len(mad) == 4 and all(c["ours"] is not None for c in mad)


def test_training_summary_counts_each_replicates_own_training_collisions():
    cfg = {"worlds": {"firm_hits": "f.json"}, "methods": ["MNN", "MAD-CNN"], "replicates": [[0, 0], [1, 1], [0, 3]]}

    def cell(m, d, t, detected, events, variant="base"):
        return {"world": "firm_hits", "method": m, "data_seed": d, "train_seed": t, "variant": variant,
                "train_detected": detected, "train_events": events}

    cells = [cell("MNN", 0, 3, 0, 72), cell("MNN", 1, 1, 49, 68), cell("MNN", 0, 0, 43, 72),
             cell("MNN", 0, 0, 70, 72, variant="label"),            # an explanation's cell is not the grid's
             cell("MAD-CNN", 1, 1, 34, 68), cell("MAD-CNN", 0, 0, 71, 72), cell("MAD-CNN", 0, 3, 35, 72)]
    got = paper.training_summary({"config": cfg, "cells": cells})
    assert [s["method"] for s in got] == ["MNN", "MAD-CNN"]
    mnn, mad = got
    assert mnn["replicates"] == [[0, 0], [1, 1], [0, 3]]  # the run's order, not the cells'
    assert mnn["detected"] == [43, 49, 0] and mnn["events"] == [72, 68, 72]
    assert mnn["under_half"] == 1                           # 0 of 72; 43 of 72 and 49 of 68 are more than half
    assert mad["detected"] == [71, 34, 35] and mad["under_half"] == 1  # 34 of 68 is half, 35 of 72 is under
    md = paper._training_md({"config": cfg, "cells": cells})
    assert "| firm hits | MNN | 43/72, 49/68, 0/72 | 1 of 3 |" in md


def test_quick_reports_each_trained_detectors_training_collisions(quick):
    out, res = quick
    grid = {(c["method"], c["data_seed"], c["train_seed"]) for c in res["cells"] if c["variant"] == "base"}
    rows = {(s["world"], s["method"]): s for s in res["training"]}
    assert {m for _, m in rows} == set(res["config"]["methods"])
    for s in rows.values():
        assert len(s["detected"]) == len(s["events"]) == len(s["replicates"])
        assert all(0 <= d <= e for d, e in zip(s["detected"], s["events"]))
        assert all((s["method"], d, t) in grid for d, t in s["replicates"])
    assert "## The trained detectors" in (out / "results.md").read_text()


def test_results_md_opens_with_the_claims_table(quick):
    out, _ = quick
    lines = (out / "results.md").read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    assert lines[0].startswith("# ") and first <= 4  # the title, a line of legend, then the table
    header = [h.strip() for h in lines[first].strip("|").split("|")]
    assert header[:3] == ["part", "claim", "paper"] and len(header) == 4 + 4
    body = [ln for ln in lines[first + 2:] if ln.startswith("|")][:len(C.CLAIMS)]
    assert len(body) == len(C.CLAIMS)
    assert all(len(ln.strip("|").split("|")) == len(header) for ln in body)
    text = "\n".join(lines)
    assert "needs a full run" in text and "**not reproduced**" not in text
    for section in ("## What explains the gaps", "## A fair chance for the learned detectors", "### The search",
                    "## Data efficiency"):
        assert section in text


def test_quick_runs_the_declared_explanations(quick):
    _, res = quick
    explained = [c for c in res["claims"] if "explanations" in c]
    assert explained
    names = {f.name for f in C.FACTORS}
    for c in explained:
        claim = C.claim_by_id(c["id"])
        got = [e["factor"] for e in c["explanations"]]
        assert set(got) <= set(claim.explain) <= names
        if c["world"] == paper.EXPLAIN_WORLD:  # every declared factor is measured in the explanations' world
            assert set(got) == set(claim.explain), c["id"]
        else:  # the other world's claims are explained by the light touches
            assert got == ["light_touches"]
    variants = {cell["variant"] for cell in res["cells"]}
    assert {"base", "minutes=8", "paper_faithful", "label"} <= variants
    assert all(cell["world"] == paper.EXPLAIN_WORLD for cell in res["cells"] if cell["variant"] in
               ("paper_faithful", "label", "recipe"))


def test_the_search_is_pre_declared_and_reads_validation_data_only(quick, sim_data):
    _, res = quick
    s = res["search"]
    assert [(g["lr"], g["epochs"]) for g in s["grid"]][0] == (1e-3, 1)  # the published recipe first
    assert {(g["lr"], g["epochs"]) for g in s["grid"]} == {(lr, ep) for lr in paper.SEARCH_LR for ep in (1, 2)}
    assert len(s["points"]) == len(s["grid"]) * len(res["config"]["methods"])
    val = load_dataset(res["config"]["validation_dataset"])
    assert {e["split"] for e in val.entries()} == {"train_collision", "train_free"}
    minutes = sum(e["duration"] for e in val.entries()) / 60.0
    for p in s["points"]:  # every point scored on exactly that dataset
        assert p["validation_minutes"] == pytest.approx(minutes, abs=1e-3)
        assert p["score"] == p["DFn"] + p["FPn_free"]
    for m, ch in s["choice"].items():
        best = min(p["score"] for p in s["points"] if p["method"] == m)
        assert ch["score"] == best
    assert [r["item"] for r in res["recipe_check"]] == [r[0] for r in paper.RECIPE]


def test_quick_writes_its_figures(quick):
    out, res = quick
    assert {Path(f).name for f in res["figures"]} >= {"filter_sweep.png", "learning_curve.png",
                                                       "claims_ablation.png", "explanations.png"}
    for f in res["figures"]:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_subset_without_search_curve_or_second_world(quick, tmp_path, sim_data):
    """The smallest declared subset: one world, no learning curve, no search; what it did not run is said."""
    out = tmp_path / "subset"
    argv = [a for a in QUICK if a not in ("--minutes", "8")]
    argv[argv.index("--explain") + 1] = "none"
    res = paper.run(argv + ["--minutes", "--no-search", "--worlds", "firm_hits", "--out", str(out),
                            "--data", str(sim_data)])
    assert {c["world"] for c in res["claims"]} == {"firm_hits"}
    assert len(res["claims"]) == len(C.CLAIMS) * len(paper.MODES)
    assert res["search"]["points"] == [] and res["config"]["validation_dataset"] is None
    assert len(res["search"]["grid"]) == 6 and res["config"]["search_run"] is False  # declared, not run
    assert all(ch["not_run"] and not ch["changed"] for ch in res["search"]["choice"].values())
    data = [c for c in res["claims"] if c["id"] == "data:DFn_gain_of_more_data"]
    assert all(c["verdict"] == "not testable here" and "--minutes" in c["detail"] for c in data)
    assert {cell["variant"] for cell in res["cells"]} == {"base"}
    # the same cells as the quick run's: MAD-CNN's failures in the firm-hits world are the same numbers
    same = {(c["mode"]): c["ours"] for c in quick[1]["claims"]
            if c["id"] == "ablation:MAD-CNN:DFn:total" and c["world"] == "firm_hits"}
    assert {c["mode"]: c["ours"] for c in res["claims"] if c["id"] == "ablation:MAD-CNN:DFn:total"} == same
    assert "The search was not run (--no-search)" in (out / "results.md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--methods", "MAD-CNNN"], "error: unknown methods ['MAD-CNNN']; expected some of"),
    (["--minutes", "6"], "error: --minutes: expected multiples of 4 above it"),
    (["--seeds", "0", "0"], "error: --seeds: expected distinct non-negative integers"),
    (["--epochs", "0"], "error: --epochs: expected a positive number of epochs, got 0"),
    (["--explain-replicates", "0"], "error: --explain-replicates: expected a positive number"),
    (["--train-scale", "0.1"], "error: --train-scale: only with --quick"),
    (["--worlds", "default"], "error: --worlds: expected firm_hits among them"),
])
def test_command_mistakes_are_one_line_and_write_nothing(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    assert paper.main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(message)
    assert not out.exists()
