"""The pipeline of commands: generate a dataset, train a checkpoint, evaluate it (studies.evaluate)."""

from __future__ import annotations

import json

import pytest

from studies import evaluate
from vsadyn import metrics
from vsadyn import ArmModel
from vsadyn.sim import default_config, generate_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval-data")
    ds = generate_dataset("paper", root / "data", seed=5, scale=0.02)
    nominal = root / "nominal.json"
    ArmModel.from_dict(ds.manifest["models"]["nominal"]).save_json(nominal)
    return root, ds, nominal


def _train(args, capsys) -> dict:
    from learned import train

    assert train.main(args + ["--epochs", "1", "--threads", "1", "--no-progress"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_a_trained_checkpoint_is_evaluated_like_the_comparison(tiny, tmp_path, capsys):
    root, ds, _ = tiny
    ck = tmp_path / "mcnn.pt"
    _train(["--data", str(ds.root), "--model", "M-CNN", "--out", str(ck)], capsys)
    res = evaluate.run(["--checkpoint", str(ck), "--data", str(ds.root), "--out", str(tmp_path / "ev"),
                        "--no-progress"])
    on_disk = json.loads((tmp_path / "ev" / "results.json").read_text())
    metrics.validate_results(on_disk)
    assert on_disk == res and set(res["methods"]) == {"M-CNN"}
    total = next(r for r in res["rows"] if r["level"] == "total" and r["cf_ms"] == 0.0 and r["cf_mode"] == "causal")
    events = sum(e["events"] for e in ds.files if e["split"] == "test_collision")
    assert total["events"] == events > 0
    assert "M-CNN" in (tmp_path / "ev" / "results.md").read_text()


def test_a_hybrid_checkpoint_needs_its_model(tiny, tmp_path, capsys):
    root, ds, nominal = tiny
    ck = tmp_path / "hybrid.pt"
    table = json.dumps(default_config()["actuator"]["stiffness"])
    _train(["--data", str(ds.root), "--model", "Hybrid", "--arm-model", str(nominal), "--reported-stiffness", table,
            "--out", str(ck)], capsys)
    assert evaluate.main(["--checkpoint", str(ck), "--data", str(ds.root), "--out", str(tmp_path / "no")]) == 2
    assert "pass --arm-model" in capsys.readouterr().err and not (tmp_path / "no").exists()
    res = evaluate.run(["--checkpoint", str(ck), "--data", str(ds.root), "--arm-model", str(nominal),
                        "--reported-stiffness", table, "--out", str(tmp_path / "ev"), "--no-progress"])
    assert res["methods"]["Hybrid"]["kind"] == "hybrid"
