"""Every ``python -m`` entry point speaks the same way (`vsadyn.cli`).

A user's mistake prints one line ``error: ...`` on stderr and exits 2, and
nothing is half-written under ``--out``; ``--debug`` shows the traceback;
``--help`` shows the defaults. The guide's table of mistakes (docs/guide/install.md) is this table.
"""

from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys

import pytest

#: every command of the library (module run by ``python -m``)
COMMANDS = (
    "vsadyn.generate", "vsadyn.bench", "identification.fit", "observers.bench", "learned.train", "learned.bench",
    "studies.compare", "studies.learning", "studies.real", "studies.evaluate", "studies.excitation",
    "studies.robustness", "studies.safety", "studies.paper", "studies.realism",
)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The mistakes: a typo'd scenario key, a ragged scenario table, a missing folder, wrong checkpoints."""
    d = tmp_path_factory.mktemp("cli-inputs")
    typo = d / "typo.json"
    typo.write_text(json.dumps({"sensors": {"tau_J_nosie": [0.05, 0.04]}}))
    ragged = d / "ragged.json"
    ragged.write_text(json.dumps({"actuator": {"stiffness": [[60, 140, 300, 600], [40, 95, 200]]}}))
    garbage = d / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    # a real checkpoint of the hybrid (which needs the identified model to be loaded), and a cut copy of it
    from learned import HybridDetector
    from learned.synthetic import synthetic_recording

    class _Residual:  # any residual source will do for training a checkpoint
        def residual(self, rec):
            return rec.tau_J * 0.0

        def reset(self):
            pass

        def step(self, sample):
            return sample.tau_J * 0.0

    hyb = HybridDetector(residual=_Residual(), epochs=1, threads=1).fit([synthetic_recording(2.0, seed=1)])
    hybrid = hyb.save(d / "hybrid.pt")
    cut = d / "cut.pt"
    cut.write_bytes(hybrid.read_bytes()[:1000])
    # a user's own labelled recording (joint angles and torques of two joints; dq derived)
    import numpy as np

    from vsadyn import Recording

    t = np.arange(500) / 1000.0
    q = np.c_[np.sin(t), np.cos(t)]
    rec = Recording.from_arrays(q, t=t, fs=1000.0, tau_J=0.5 * q, label=(t > 0.25)).save(d / "a.npz")
    return {"typo": typo, "ragged": ragged, "garbage": garbage, "hybrid": hybrid, "cut": cut, "missing": d / "nothing",
            "rec": rec}


#: (command, arguments with {name} from `inputs` and {out} the output path, regex of the one line after "error: ")
MISTAKES = [
    ("vsadyn.generate", ["--out", "{out}", "--scenario", "{typo}"],
     r"unknown config key 'sensors\.tau_J_nosie'; expected one of"),
    ("vsadyn.generate", ["--out", "{out}", "--scenario", "{ragged}"],
     r"config key 'actuator\.stiffness': expected a table of numbers of shape \[2, 4\], got a ragged"),
    ("vsadyn.generate", ["--out", "{out}", "--scenario", "{missing}"], r"nothing: no such scenario file"),
    ("vsadyn.generate", ["--scenario", "{typo}"], r"the following arguments are required: --out"),
    ("vsadyn.bench", ["--scale", "-1"], r"--scale: expected a positive factor, got -1\.0"),
    ("vsadyn.bench", ["--impacts", "0"], r"--impacts: expected a positive number of impacts, got 0"),
    ("vsadyn.bench", ["--reference"], r"--reference: only with --impacts"),
    ("identification.fit", ["--data", "{missing}", "--out", "{out}/model.json"], r"nothing/manifest\.json: no dataset manifest"),
    ("identification.fit", ["--data", "{missing}", "--out", "{out}/model.json", "--nominal", "{garbage}"],
     r"garbage\.pt: not a complete JSON model file"),
    ("observers.bench", ["--steps", "0"], r"--steps and --repeats: expected positive integers"),
    ("learned.train", ["--data", "{missing}", "--out", "{out}/m.pt"], r"nothing/manifest\.json: no dataset manifest"),
    ("learned.train", ["--data", "{missing}", "--out", "{out}/m.pt", "--model", "Hybrid"],
     r"--model Hybrid needs --arm-model"),
    ("learned.train", ["--recordings", "{missing}.npz", "--out", "{out}/m.pt"],
     r"nothing\.npz: no such recording file"),
    ("learned.train", ["--recordings", "{missing}", "--out", "{out}/m.pt"],
     r"nothing: expected a recording file \(\.npz, written by vsadyn\.Recording\.save\) or a table"),
    ("learned.train", ["--recordings", "{rec}", "--channels", "tau_j", "dq", "--out", "{out}/m.pt"],
     r"--channels: recording 'a' has no signal 'tau_j'; it has \['q', 'dq', 'tau_J'\]"),
    ("learned.train", ["--data", "{missing}", "--out", "{out}/m.pt", "--spacing-s", "0"],
     r"--spacing-s: expected a positive duration \[s\], got 0\.0"),
    ("learned.bench", ["--data", "{missing}"], r"nothing/manifest\.json: no dataset manifest"),
    ("studies.compare", ["--quick", "--out", "{out}", "--scenario", "{typo}"], r"unknown config key 'sensors\.tau_J_nosie'"),
    ("studies.compare", ["--quick", "--out", "{out}", "--scenario", "{ragged}"],
     r"config key 'actuator\.stiffness': expected a table of numbers"),
    ("studies.compare", ["--quick", "--out", "{out}", "--methods", "MAD-CNNN"], r"unknown methods \['MAD-CNNN'\]"),
    ("studies.compare", ["--quick", "--out", "{out}", "--reset-s", "0"], r"--reset-s, --release-ms: expected a positive"),
    ("studies.compare", ["--quick", "--out", "{out}", "--epochs", "0"], r"--epochs: expected a positive number of epochs"),
    ("studies.compare", ["--quick", "--out", "{out}", "--fit-cache", "{typo}"], r"--fit-cache .*: is a file"),
    ("studies.compare", ["--quick", "--out", "{out}", "--no-fit-cache", "--clear-fit-cache"],
     r"--no-fit-cache: not with"),
    ("studies.real", ["--data", "{missing}", "--out", "{out}", "--release-ms", "-5"],
     r"--reset-s, --release-ms, --pre-onset-ms: expected"),
    ("studies.learning", ["--quick", "--out", "{out}", "--scenario", "{ragged}"],
     r"config key 'actuator\.stiffness': expected a table of numbers"),
    ("studies.learning", ["--quick", "--out", "{out}", "--model", "NoSuchNet"], r"--model: expected one of"),
    ("studies.real", ["--data", "{missing}", "--out", "{out}"], r"nothing: no such file; expected the Doosan stream"),
    ("studies.real", ["--data", "{missing}", "--out", "{out}", "--methods", "KF-bias"],
     r"methods \['KF-bias'\] cannot run on the real stream"),
    ("studies.realism", ["--data", "{missing}", "--out", "{out}"], r"nothing: no such file; expected the Doosan stream"),
    ("studies.realism", ["--data", "{missing}", "--out", "{out}", "--scenario", "{ragged}"],
     r"config key 'actuator\.stiffness': expected a table of numbers"),
    ("studies.realism", ["--data", "{missing}", "--out", "{out}", "--scenario", "realistc"],
     r"world 'realistc': expected a scenario file or one of"),
    ("studies.realism", ["--data", "{missing}", "--out", "{out}", "--margin-s", "-1"], r"--margin-s, --min-s: expected"),
    ("studies.evaluate", ["--checkpoint", "{garbage}", "--data", "{missing}", "--out", "{out}"],
     r"garbage\.pt: not a readable checkpoint \(truncated, corrupted or unsafe\)"),
    ("studies.evaluate", ["--checkpoint", "{cut}", "--data", "{missing}", "--out", "{out}"],
     r"cut\.pt: not a readable checkpoint"),
    ("studies.evaluate", ["--checkpoint", "{hybrid}", "--data", "{missing}", "--out", "{out}"],
     r"hybrid\.pt: a HybridDetector checkpoint; pass --arm-model"),
    ("studies.evaluate", ["--checkpoint", "{missing}", "--data", "{missing}", "--out", "{out}"],
     r"nothing: no such checkpoint file"),
    ("studies.excitation", ["--out", "{out}/e.json", "--harmonics", "0"], r"--base-freq, --harmonics, --duration"),
    ("studies.compare", ["--quick", "--out", "{out}", "--worlds", "ideal", "realistc"],
     r"world 'realistc': expected a scenario file or one of \['cable_torque'"),
    ("studies.compare", ["--quick", "--out", "{out}", "--worlds", "ideal", "{ragged}"],
     r"config key 'actuator\.stiffness': expected a table of numbers"),
    ("studies.robustness", ["--quick", "--out", "{out}", "--effects", "gear_rippel"],
     r"unknown effects \['gear_rippel'\]; expected some of"),
    ("studies.robustness", ["--quick", "--out", "{out}", "--magnitudes", "0", "-1"],
     r"--magnitudes: expected finite numbers >= 0"),
    ("studies.robustness", ["--quick", "--out", "{out}", "--methods", "MAD-CNNN"], r"unknown methods \['MAD-CNNN'\]"),
    ("studies.robustness", ["--quick", "--out", "{out}", "--scenario", "{ragged}"],
     r"config key 'actuator\.stiffness': expected a table of numbers"),
    ("studies.safety", ["--quick", "--out", "{out}", "--reactions", "stop+reflex"],
     r"--reactions: reaction 'stop\+reflex': at most one of stop, reflex, zero_g"),
    ("studies.safety", ["--quick", "--out", "{out}", "--regions", "elbow"], r"--regions: unknown body regions"),
    ("studies.safety", ["--quick", "--out", "{out}", "--workers", "0"], r"--workers: expected a positive number"),
]


@pytest.mark.parametrize("command, args, message", MISTAKES, ids=[f"{c} {' '.join(a)}" for c, a, _ in MISTAKES])
def test_a_mistake_prints_one_line_and_exits_2(command, args, message, inputs, tmp_path, capsys):
    out = tmp_path / "out"
    argv = [a.format(out=out, **inputs) for a in args]
    code = importlib.import_module(command).main(argv)
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert code == 2, captured
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert re.search(message, err[0]), err[0]
    assert "Traceback" not in captured.out + captured.err
    assert not out.exists(), f"{command} wrote {sorted(p.name for p in out.rglob('*'))} before failing"


def test_debug_shows_the_traceback(inputs, tmp_path):
    from vsadyn import ConfigError
    from vsadyn.sim import generate

    with pytest.raises(ConfigError, match="unknown config key"):
        generate.main(["--out", str(tmp_path / "o"), "--scenario", str(inputs["typo"]), "--debug"])


@pytest.mark.parametrize("command", COMMANDS)
def test_help_shows_defaults_and_the_progress_switch(command, capsys):
    mod = importlib.import_module(command)
    assert mod.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: python -m {command}")
    assert "(default:" in text and "--debug" in text
    parser = mod.build_parser() if hasattr(mod, "build_parser") else importlib.import_module(
        {"vsadyn.generate": "vsadyn.sim.generate", "vsadyn.bench": "vsadyn.sim.bench"}[command]).build_parser()
    flags = {s for a in parser._actions for s in a.option_strings}
    assert "--progress" not in flags  # progress bars are on by default; only --no-progress exists
    if command not in ("observers.bench", "studies.excitation", "identification.fit"):
        assert "--no-progress" in flags


def test_python_dash_m_exits_2_with_one_line(inputs, tmp_path):
    """The real entry point, as a user runs it."""
    for command in ("vsadyn.generate", "studies.compare"):
        res = subprocess.run([sys.executable, "-m", command, "--out", str(tmp_path / "x"), "--scenario",
                              str(inputs["ragged"])], check=False, capture_output=True, text=True, timeout=300)
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: config key 'actuator.stiffness'"), lines
        assert not (tmp_path / "x").exists()
