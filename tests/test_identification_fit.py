"""`python -m identification.fit` end to end on generated data (small scale; paper scale marked slow)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from identification.fit import main, run_dataset
from vsadyn import ArmModel
from vsadyn.sim import default_config, generate_dataset, nominal_arm, true_arm
from vsadyn.errors import DataFileError

RMSE_TARGET = 1.3  # held-out joint-torque RMSE over the sensor noise floor, per joint
REPORTED = default_config()["actuator"]["stiffness"]  # the data-sheet table the simulated robot reports tau_J with


@pytest.fixture(scope="module")
def small_data(tmp_path_factory):
    root = tmp_path_factory.getbasetemp() / "ident_dataset_scale0.05"
    generate_dataset(protocol="paper", out=root, seed=0, scale=0.05)
    return root


def test_cli_writes_a_loadable_model_with_metrics(small_data, tmp_path, capsys):
    out = tmp_path / "model.json"
    assert main(["--data", str(small_data), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "parameter" in text and "noise floor" in text and "K41" in text
    m = ArmModel.load_json(out)
    assert m.name == "identified"
    info = m.info["identification"]
    assert info["recordings"] and all(n.startswith(("train_free", "excitation_L4")) for n in info["recordings"])
    v = info["validation"]
    assert all(n.startswith("excitation_val") for n in v["recordings"])
    assert len(v["tau_J"]["rmse_over_noise"]) == 2
    # even 24 s of data give a model far better than the nominal one
    assert v["parameter_errors"]["median_identified"] < 0.2 * v["parameter_errors"]["median_nominal"]
    assert max(v["tau_J"]["rmse_over_noise"]) < 2.0
    json.dumps(info)  # serialisable


def test_cli_refuses_a_folder_without_a_dataset(tmp_path, capsys):
    with pytest.raises(DataFileError, match="no dataset manifest"):
        run_dataset(tmp_path, None, verbose=False)
    assert main(["--data", str(tmp_path), "--out", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "manifest" in err[0]
    assert not (tmp_path / "m.json").exists()


@pytest.mark.slow
def test_paper_scale_targets(tmp_path_factory):
    root = tmp_path_factory.getbasetemp() / "ident_dataset_scale1"
    generate_dataset(protocol="paper", out=root, seed=0, scale=1.0)
    s = run_dataset(root, None, verbose=False)
    v = s["validation"]
    assert np.all(np.asarray(v["tau_J"]["rmse_over_noise"]) <= RMSE_TARGET), v["tau_J"]
    assert v["parameter_errors"]["median_identified"] < 0.01


def test_identified_model_keeps_the_observer_residual_near_the_true_models(small_data, tmp_path):
    observers = pytest.importorskip("observers")
    from vsadyn.dataset import load_dataset

    out = tmp_path / "model.json"
    run_dataset(small_data, out, verbose=False)
    ident = ArmModel.load_json(out)
    ds = load_dataset(small_data)
    for level in (4, 2):
        recs = ds.select(split="test_free", level=level)
        rms = {}
        for name, m in (("true", true_arm()), ("identified", ident), ("nominal", nominal_arm())):
            obs = observers.MomentumObserver(m, gains=50.0, reported_stiffness=REPORTED)
            r = np.concatenate([obs.residual(x)[500:] for x in recs])
            rms[name] = np.sqrt(np.mean(r**2, axis=0))
        assert np.all(rms["identified"] <= 2.0 * rms["true"]), rms  # the downstream target
        assert np.all(rms["nominal"] > 2.0 * rms["true"])  # and the nominal model would fail it
