"""Bad inputs, as a table: each gets its specific exception and a message that says what was expected."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vsadyn import (
    ConfigError,
    DataFileError,
    DimensionError,
    NonFiniteError,
    Recording,
    StiffnessLevelError,
    TimeAxisError,
)
from vsadyn.dataset import Dataset, load_dataset, recording_bytes
from vsadyn.sim import generate_dataset, nominal_arm, protocol_scenarios, true_arm
from vsadyn.sim.motion import Reference
from vsadyn.sim.simulator import Scenario, integrate, simulate


def _rec(n=100):
    rng = np.random.default_rng(0)
    return Recording(t=np.arange(n) / 1000.0, q=rng.standard_normal((n, 2)), dq=rng.standard_normal((n, 2)),
                     stiffness_level=np.full((n, 2), 4), label=np.zeros(n), meta={"name": "r"})


def _truncated(tmp):
    p = tmp / "r.npz"
    p.write_bytes(recording_bytes(_rec())[:-500])
    return lambda: Recording.load(p)


def _manifest(tmp, text):
    (tmp / "manifest.json").write_text(text)
    return lambda: load_dataset(tmp)


def _missing_file(tmp):
    m = {"format": "vsadyn.Dataset", "name": "x", "protocol": "paper", "seed": 0, "scale": 1.0, "config_hash": "h",
         "version": "0.1.0", "files": [{"file": "gone.npz", "name": "gone", "split": "train_free", "level": 4,
                                        "duration": 1.0, "events": 0, "sha256": "0" * 64}]}
    (tmp / "manifest.json").write_text(json.dumps(m))
    return lambda: load_dataset(tmp)


REF = dict(t=np.arange(10) / 1000.0, q=np.zeros((10, 2)), dq=np.zeros((10, 2)), ddq=np.zeros((10, 2)))

CASES = [
    ("unknown level", lambda tmp: lambda: Scenario("s", 1.0, 0, levels=(5, 4)), StiffnessLevelError,
     r"expected integer levels 1\.\.4, got \[5\]"),
    ("level zero in schedule", lambda tmp: lambda: Scenario("s", 1.0, 0, levels=[(0.0, (4, 4)), (0.5, (0, 4))]),
     StiffnessLevelError, r"levels\[1\]: expected integer levels 1\.\.4"),
    ("non-integer level", lambda tmp: lambda: Scenario("s", 1.0, 0, levels=(3.5, 4)), StiffnessLevelError,
     "expected integer levels 1..4"),
    ("model stiffness level", lambda tmp: lambda: nominal_arm().stiffness(np.array([4, 7])),
     StiffnessLevelError, r"expected integer levels 1\.\.4, got \[7\]"),
    ("levels wrong shape", lambda tmp: lambda: Scenario("s", 1.0, 0, levels=(4, 4, 4)), DimensionError,
     r"expected a pair of levels"),
    ("reference wrong shape", lambda tmp: lambda: Reference(**{**REF, "q": np.zeros((10, 3))}), DimensionError,
     r"reference q: expected shape \(10, 2\), got \(10, 3\)"),
    ("initial state wrong shape", lambda tmp: lambda: integrate(true_arm(), np.zeros((2, 6)), 0.01),
     DimensionError, r"x0: expected shape \(B, 8\), got \(2, 6\)"),
    ("recording wrong shape", lambda tmp: lambda: Recording(t=np.arange(5.0), q=np.zeros((5, 2)),
                                                            dq=np.zeros((4, 2))),
     DimensionError, r"dq: expected shape \(5, 2\), got \(4, 2\)"),
    ("NaN in reference", lambda tmp: lambda: Reference(**{**REF, "ddq": np.full((10, 2), np.nan)}),
     NonFiniteError, "reference ddq: expected finite values"),
    ("NaN in recording", lambda tmp: lambda: Recording(t=np.arange(3.0), q=np.array([[0, 0], [np.nan, 0], [0, 0]]),
                                                       dq=np.zeros((3, 2))),
     NonFiniteError, "q: expected finite values, got nan at sample 1"),
    ("non-monotonic time", lambda tmp: lambda: Reference(**{**REF, "t": np.r_[0.0, 2.0, 1.0, np.arange(3, 10.0)]}),
     TimeAxisError, "expected strictly increasing time"),
    ("truncated file", _truncated, DataFileError, "truncated or corrupted"),
    ("corrupted manifest", lambda tmp: _manifest(tmp, '{"format": "vsadyn.Dataset", "fi'), DataFileError,
     "not a complete JSON dataset manifest"),
    ("foreign manifest", lambda tmp: _manifest(tmp, '{"format": "other"}'), DataFileError,
     "expected a vsadyn.Dataset manifest"),
    ("no manifest", lambda tmp: lambda: load_dataset(tmp / "nowhere"), DataFileError, "no dataset manifest"),
    ("file missing", _missing_file, DataFileError, "gone.npz: listed in the manifest but missing"),
    ("unknown config key", lambda tmp: lambda: simulate([Scenario("s", 1.0, 0)], config={"sim": {"rte": 1}}),
     ConfigError, r"unknown config key 'sim\.rte'"),
    ("unknown config section", lambda tmp: lambda: generate_dataset(out=tmp, config={"motor": {}}), ConfigError,
     "unknown config key 'motor'"),
    ("internal rate too low", lambda tmp: lambda: simulate([Scenario("s", 0.1, 0)], config={"sim": {"rate": 1000.0}},
                                                           n_workers=1),
     ConfigError, "sim.rate: expected at least 2000 Hz"),
    ("unknown protocol", lambda tmp: lambda: protocol_scenarios("papr"), ConfigError, "protocol: expected one of"),
    ("bad scale", lambda tmp: lambda: protocol_scenarios("paper", scale=0.0), ConfigError,
     "scale: expected a positive number"),
    ("unknown split", lambda tmp: lambda: Dataset(tmp, {"files": []}).select("test"), ConfigError,
     "split: expected one of"),
    ("select unknown level", lambda tmp: lambda: Dataset(tmp, {"files": []}).select("test_free", level=5),
     StiffnessLevelError, "level: expected integer levels 1..4"),
    ("negative duration", lambda tmp: lambda: Scenario("s", -1.0, 0), ConfigError, "duration expected > 0 s"),
    ("bad collisions", lambda tmp: lambda: Scenario("s", 1.0, 0, collisions="many"), ConfigError,
     "collisions expected 'random' or a list"),
]


@pytest.mark.parametrize("name, make, exc, match", CASES, ids=[c[0] for c in CASES])
def test_bad_input(tmp_path, name, make, exc, match):
    call = make(tmp_path)
    with pytest.raises(exc, match=match):
        call()
