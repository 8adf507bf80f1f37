"""examples.panda: the Franka Panda example runs at a small scale and meets its goal without the URDF's inertias."""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from examples import panda
from vsadyn import ArmModel

ROOT = Path(__file__).resolve().parents[1]
#: the example's goal: the mean external torque estimate within 2 % of the truth
GOAL = 0.02


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("panda")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = panda.main(["--quick", "--seed", "0", "--no-progress", "--out", str(out)])
    lines = buf.getvalue().strip().splitlines()
    return rc, lines, out


def test_quick_run_meets_the_goal(quick_run):
    rc, lines, _ = quick_run
    assert rc == 0
    summary = json.loads(lines[-1])
    assert summary["n_joints"] == 7
    assert summary["quick"] is True
    assert 0.0 <= summary["ext_torque_rel_error"] < GOAL
    # identification is what buys it: the observer on the nominal (perturbed) model is much worse
    assert summary["ext_torque_rel_error_nominal_model"] > 3 * summary["ext_torque_rel_error"]
    assert summary["settling_s"] == pytest.approx(5.0 / summary["gain"])
    assert summary["identification_rmse"] > 0
    # the human-readable table comes before: one row per joint
    assert any(line.strip().startswith("7 ") for line in lines[:-1])


def test_identified_model_is_not_the_urdf(quick_run):
    _, _, out = quick_run
    full = json.loads((out / "panda_summary.json").read_text())
    urdf = ArmModel.from_pinocchio(panda.load_panda()).inertial_parameters()
    ident = np.asarray(full["identified_inertial_parameters"])
    nominal = np.asarray(full["nominal_inertial_parameters"])
    assert ident.shape == urdf.shape == (70,)
    # neither the URDF's inertias nor the nominal ones: the base parameters were fitted to the data
    assert np.linalg.norm(ident - urdf) / np.linalg.norm(urdf) > 1e-2
    assert np.linalg.norm(ident - nominal) / np.linalg.norm(nominal) > 1e-4
    assert full["base_parameter_rel_error"] < full["nominal_base_parameter_rel_error"]
    assert (out / "panda_observer.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_example_does_not_import_the_simulator():
    code = (
        "import sys\n"
        "import examples.panda as p\n"
        "rc = p.main(['--quick', '--no-progress'])\n"
        "sim = sorted(m for m in sys.modules if m == 'vsadyn.sim' or m.startswith('vsadyn.sim.'))\n"
        "print('SIM', sim, 'RC', rc, file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    assert "SIM [] RC 0" in proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["ext_torque_rel_error"] < GOAL


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--duration", "-1"], r"^error: duration: expected a positive length"),
        (["--gain", "0"], r"^error: gain: expected a positive observer gain"),
        (["--duration", "abc"], r"^error: argument --duration: invalid float value"),
        (["--wrench-s", "0.05", "--quick"], r"^error: wrench_s: 0.05 s leaves no window"),
    ],
)
def test_user_errors_are_one_line_and_exit_2(argv, match, capsys):
    assert panda.main(argv + ["--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert re.match(match, err[0]), err[0]


def test_help_shows_defaults(capsys):
    assert panda.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "(default: 30.0)" in out and "--no-progress" in out


def test_external_torque_is_the_rnea_difference_with_fext():
    model = panda.load_panda()
    data = model.createData()
    rng = np.random.default_rng(3)
    fid = model.getFrameId(panda.WRENCH_FRAME)
    force = np.array([4.0, -2.0, 7.0])
    for _ in range(5):
        q, v, a = rng.uniform(-1, 1, 7), rng.standard_normal(7), rng.standard_normal(7)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        fext = panda._joint_forces(model, data, fid, force)
        diff = pin.rnea(model, data, q, v, a).copy() - pin.rnea(model, data, q, v, a, fext).copy()
        np.testing.assert_allclose(panda.external_torque(model, data, q, fid, force), diff, atol=1e-10)


def test_excitation_stays_inside_the_limits():
    model = panda.load_panda()
    ex = panda.random_excitation(model, seed=5, duration=20.0, amplitude=0.8, v_max=1.0, margin=0.2)
    q, dq, _ = ex.evaluate(np.linspace(0, 20, 20001))
    tol = 1e-4  # the scaling samples one period at 25 ms (2 % below the limits), the check at 1 ms
    assert np.all(q >= model.lowerPositionLimit + 0.2 - tol)
    assert np.all(q <= model.upperPositionLimit - 0.2 + tol)
    assert np.max(np.abs(dq)) <= 1.0 + tol
    # every joint moves
    assert np.all(np.ptp(q, axis=0) > 0.2)
