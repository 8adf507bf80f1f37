"""The README's and the guide's headline tables are rendered from the shipped summary (`studies.summary`), never typed.

A page whose marked block differs from the renderer's output fails here (and in the documentation's build,
``docs/conf.py``); a hand-edited table is caught. The summary keeps each family's best detector per world from
results files, and the own-detector guide shows the class its gallery example runs.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import pytest

from studies import summary as S

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs" / "_data" / "summary.json"


def test_every_marked_block_of_the_readme_and_the_pages_is_the_summarys():
    stale = S.render_files(S.load_summary(SHIPPED), ROOT, check=True)
    assert stale == [], f"{stale}: run python -m studies.summary render"
    # the headline is on the README and the site's front page, and it is not empty
    for page, fmt in (("README.md", "md"), ("docs/index.rst", "rst"), ("docs/guide/results.md", "md")):
        blocks = S.blocks_of((ROOT / page).read_text(), fmt)
        assert "headline" in blocks and "model-based" in blocks["headline"], page
    assert "walltimes" in S.blocks_of((ROOT / "docs/guide/studies.md").read_text())


def _copy(tmp_path: Path) -> Path:
    root = tmp_path / "repo"
    for page in ("README.md", "docs/index.rst", "docs/guide/results.md", "docs/_data/summary.json"):
        (root / page).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / page, root / page)
    return root


def test_a_hand_edited_table_is_caught_and_rendered_back(tmp_path, capsys):
    root = _copy(tmp_path)
    readme = root / "README.md"
    text = readme.read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| model-based |"))
    edited = re.sub(r"(\d+)/(\d+) missed", lambda m: f"{int(m[1]) + 1}/{m[2]} missed", row, count=1)
    assert edited != row
    readme.write_text(text.replace(row, edited))
    rst = root / "docs" / "index.rst"
    rst.write_text(rst.read_text().replace("   * - learned", "   * - learnt"))
    assert S.render_files(S.load_summary(root / "docs/_data/summary.json"), root, check=True) == [
        "README.md: headline", "docs/index.rst: headline"]
    # the command says so and exits 1; render rewrites them; then they match
    assert S.main(["render", "--check", "--root", str(root)]) == 1
    assert "differs from the summary: README.md: headline" in capsys.readouterr().out
    assert S.main(["render", "--root", str(root)]) == 0
    assert readme.read_text() == text
    assert S.main(["render", "--check", "--root", str(root)]) == 0


def test_an_unclosed_block_is_a_users_mistake(tmp_path, capsys):
    root = _copy(tmp_path)
    (root / "docs" / "guide" / "broken.md").write_text("# x\n\n<!-- headline:start -->\n| a |\n")
    assert S.main(["render", "--check", "--root", str(root)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: block 'headline': a start marker without its end marker"]


def test_the_shipped_summary_is_small_and_names_its_runs():
    text = SHIPPED.read_text()
    assert len(text) < 20_000
    assert not re.search(r"/(tmp|work|home|root)/", text)  # no path of the machine it was built on
    s = json.loads(text)
    for run in s["runs"].values():
        assert run["commit"] and re.fullmatch(r"\d{4}-\d{2}-\d{2}", run["date"])
    assert s["runs"]["compare"]["command"] == "make compare"
    assert set(s["worlds"]) == {"ideal", "realistic", "real"}


# ----------------------------------------------------------------------------- the summary from results files
def _op(method, reached, dfn=None, dd=None, fa=None, cf=0.0, level="total", fa_key="FA_per_hour_free", n=100):
    return {"method": method, "level": level, "cf_mode": "causal", "max_fp": 13.3, "fp_key": fa_key,
            "cf_max_ms": 20.0, "reached": reached, "cf_ms": cf if reached else None, "events": n if reached else None,
            "DFn": dfn, "DD_mean_ms": dd, fa_key: fa}


def _budget(dfn, dd, level="total", cf=0.0, fa_key="FA_per_hour_free"):
    return {"cf_ms": cf, "levels": {level: {"events": 100, "DFn": dfn, "DD_mean_ms": dd, fa_key: 13.3}}}


def _compare_results(scenario):
    ops = [_op("MOB-const", True, 2, 9.0, 0.0), _op("MOB-dyn", True, 2, 8.0, 1.0, cf=2.0), _op("KF", False),
           _op("MAD-CNN", False), _op("M-CNN", True, 30, 20.0, 10.0, cf=10.0), _op("PI-Hybrid", True, 5, 9.0, 0.0),
           _op("Oracle", True, 0, -0.5, 0.0), _op("MOB-true", False), _op("Never", True, 100, None, 0.0),
           _op("mymodule:Mine", True, 1, 30.0, 0.0)]
    kinds = {"MOB-const": "model-based", "MOB-dyn": "model-based", "KF": "model-based", "MAD-CNN": "learned",
             "M-CNN": "learned", "PI-Hybrid": "hybrid", "Oracle": "reference", "MOB-true": "reference",
             "Never": "reference", "mymodule:Mine": "other"}
    return {"schema": 2, "config": {"scenario": scenario, "wall_s": 12.5, "seeds": [0], "scale": 1.0,
                                    "effects": {"operation": {}}, "fits_from_cache": ["KF"],
                                    "data_summary": [{"split": "test_free", "minutes": 45.0},
                                                     {"split": "test_collision", "minutes": 30.0}]},
            "methods": {m: {"kind": k} for m, k in kinds.items()}, "operating_points": ops,
            "detection_at_budget": {"fa_key": "FA_per_hour_free",
                                    "methods": {"KF": [_budget(7, 5.0), _budget(3, 25.0, cf=20.0)],
                                                "MOB-const": [_budget(4, 9.0)], "MAD-CNN": [_budget(90, 40.0)]}}}


def _real_results():
    key = "FA_per_hour_collision"
    ops = [_op("Res-const", True, 14, 116.5, 3.4, cf=20.0, level="real", fa_key=key, n=217),
           _op("MAD-CNN", False, level="real", fa_key=key), _op("Never", True, 217, None, 0.0, level="real", fa_key=key)]
    return {"config": {"dataset": "a stream", "fs": 100.0, "eval_minutes": 17.6, "train_fraction": 0.3,
                       "train_events": 102, "wall_s": 60.0},
            "methods": {"Res-const": {"kind": "model-based"}, "MAD-CNN": {"kind": "learned"}, "Never": {"kind": "reference"}},
            "operating_points": ops,
            "detection_at_budget_stream": {"fa_key": "FA_per_hour",
                                           "methods": {"Res-const": [_budget(11, 95.0, "real", fa_key="FA_per_hour")]}}}


@pytest.fixture()
def results_dirs(tmp_path):
    dirs = {}
    for name, res in (("ideal", _compare_results("studies/scenarios/ideal.json")),
                      ("realistic", _compare_results("studies/scenarios/realistic.json")), ("real", _real_results())):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(res))
        dirs[name] = tmp_path / name
    return dirs


def test_the_summary_keeps_each_familys_best_detector_and_the_references(results_dirs):
    s = S.build_summary(results_dirs["ideal"], results_dirs["realistic"], results_dirs["real"], commit="abc1234",
                        date="2026-01-02")
    w = s["worlds"]["ideal"]
    # fewest misses, then the shortest delay; an unreached detector never wins
    assert w["families"]["model-based"]["best"]["method"] == "MOB-dyn"
    assert w["families"]["learned"]["best"]["method"] == "M-CNN" and w["families"]["hybrid"]["best"]["DFn"] == 5
    assert w["families"]["other"]["best"]["method"] == "mymodule:Mine"  # a class of your own: its own family
    assert w["references"] == {"Oracle": {"method": "Oracle", "cf_ms": 0.0, "DFn": 0, "events": 100,
                                          "DD_mean_ms": -0.5, "FA_per_hour": 0.0}, "MOB-true": None}
    assert w["ceiling"]["model-based"]["method"] == "KF" and w["ceiling"]["model-based"]["DFn"] == 3
    assert w["ceiling"]["model-based"]["cf_ms"] == 20.0 and w["ceiling"]["learned"]["DFn"] == 90
    assert (w["events"], w["wall_s"], w["fits_from_cache"], w["free_minutes"]) == (100, 12.5, 1, 45.0)
    r = s["worlds"]["real"]
    assert r["level"] == "real" and r["families"]["model-based"]["best"]["method"] == "Res-const"
    assert r["families"]["learned"]["best"] is None and r["references"] == {}
    assert r["budget"]["fa_key"] == "FA_per_hour_collision" and r["ceiling"]["model-based"]["DFn"] == 11
    assert s["runs"]["compare"] == {"command": "make compare", "commit": "abc1234", "date": "2026-01-02",
                                    "library_version": None}
    assert s["runs"]["real"]["commit"] == "abc1234"
    md = S.render_block("headline", s)
    assert "| model-based | **MOB-dyn**: 2/100 missed, 8.0 ms, 1.0 FA/h (2 ms filter) |" in md
    assert "| learned | **M-CNN**: 30/100 missed" in md and "none within the budget" in md
    assert "- Real cobot: the model-based family misses fewest within the budget (Res-const)." in md
    assert "at commit abc1234 (2026-01-02)" in md
    rst = S.render_block("headline", s, "rst")
    assert rst.startswith(".. list-table::") and "``make compare``" in rst


def test_the_build_command(results_dirs, tmp_path, capsys):
    out = tmp_path / "s.json"
    args = ["build", "--ideal", str(results_dirs["ideal"]), "--realistic", str(results_dirs["realistic"]),
            "--real", str(results_dirs["real"]), "--out", str(out), "--commit", "abc1234"]
    assert S.main(args) == 0 and S.load_summary(out)["runs"]["compare"]["commit"] == "abc1234"
    for extra, message in ((["--date", "yesterday"], "--date: expected a date YYYY-MM-DD, got 'yesterday'"),
                           (["--command", "/usr/bin/make compare"], "--command: expected a user-facing command")):
        assert S.main(args + extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"error: {message}"), err
    missing = ["build", "--ideal", str(tmp_path / "nothing"), "--realistic", "x", "--real", "y", "--out", str(out)]
    assert S.main(missing) == 2
    assert "nothing: no results.json; expected the output folder of python -m studies.compare" in capsys.readouterr().err
    assert S.main(["--help"]) == 0 and "usage: python -m studies.summary" in capsys.readouterr().out


# ----------------------------------------------------------------------------- the own-detector guide
def test_the_guide_shows_the_class_its_gallery_example_runs():
    page = (ROOT / "docs" / "guide" / "own-detector.md").read_text()
    section = page.split("## A detector class of your own", 1)[1].split("\n## ", 1)[0]
    block = re.findall(r"^```python\n(.*?)^```", section, flags=re.DOTALL | re.MULTILINE)
    src = (ROOT / "docs" / "examples" / "mydetectors.py").read_text()
    assert block == [src[src.index('"""', 3) + 3:].lstrip("\n")]


def test_the_guides_own_detector_passes_the_conformance_suite(monkeypatch):
    import numpy as np

    from vsadyn import Recording, check_detector

    monkeypatch.syspath_prepend(str(ROOT / "docs" / "examples"))
    sys.modules.pop("mydetectors", None)
    from mydetectors import TorqueStep

    t = np.arange(3000) / 1000.0
    q = np.c_[np.sin(t), np.cos(t)]
    tau = 0.2 * np.c_[np.cos(t), -np.sin(t)] + 0.01 * np.random.default_rng(0).standard_normal(q.shape)
    free = Recording.from_arrays(q, t=t, tau_J=tau)
    hit = (t > 1.5) & (t < 1.8)
    test = Recording.from_arrays(q, t=t, tau_J=tau + 0.5 * hit[:, None], label=hit)
    assert set(check_detector(TorqueStep(), [free], [test]).values()) <= {"passed", "skipped: no save/load"}
    assert TorqueStep().fit([free]).predict(test)[hit].any()
