"""The payload study: the routine simulated, the payload identified per variant, the files written."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studies import payload


def test_draw_payloads_is_seeded_and_within_the_ranges():
    a = payload.draw_payloads(50, 3, (0.2, 1.5))
    assert a == payload.draw_payloads(50, 3, (0.2, 1.5)) and a != payload.draw_payloads(50, 4, (0.2, 1.5))
    m = np.array([p.mass for p in a])
    c = np.array([p.com for p in a])
    assert m.min() >= 0.2 and m.max() <= 1.5
    assert np.all(c[:, 0] >= payload.POINT[0] * payload.LINK2_M) and np.all(c[:, 0] <= payload.LINK2_M)
    assert np.all(np.abs(c[:, 1]) <= payload.ACROSS_M) and np.all(c[:, 2] == 0.0)


def test_the_study_in_the_ideal_world_recovers_the_payload_on_the_plant_model(tmp_path):
    """Without unmodelled effects the plant's own model and a tare meet the goal (5 %, 1 cm); the rows are
    consistent with their estimates; the files hold what the run returned."""
    out = tmp_path / "p"
    res = payload.run(["--scenario", "ideal", "--payloads", "1", "--move-s", "0.6", "--hold-s", "1.6", "--out",
                       str(out), "--no-progress"])
    assert json.loads((out / "results.json").read_text()) == json.loads(json.dumps(res))
    assert {r["variant"] for r in res["rows"]} == {v[0] for v in payload.VARIANTS}
    ref = next(r for r in res["rows"] if r["variant"].startswith("plant model"))
    assert abs(ref["mass_err_pct"]) <= 100 * payload.GOAL_MASS and ref["com_err_cm"] <= 100 * payload.GOAL_COM_M, ref
    for r in res["rows"]:
        assert r["mass_err_pct"] == pytest.approx(100 * (r["mass_est"] - r["mass"]) / r["mass"])
        d = np.subtract(r["com_est"], r["com"])[:2]
        assert r["com_err_cm"] == pytest.approx(100 * np.hypot(*d))
    s = res["summary"]["tau_J, tare"]
    assert s["n"] == 1 and s["mass_err_pct_max"] == pytest.approx(abs(res["rows"][0]["mass_err_pct"]))
    md = (out / "results.md").read_text()
    assert "within the goal" in md and "tau_J, tare" in md
    assert (out / "figures" / "payload_errors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, message", [
    (["--payloads", "0"], r"--payloads: expected at least 1"),
    (["--mass", "1.0", "0.5"], r"--mass: expected 0 < low <= high"),
    (["--hold-s", "1.0"], r"--hold-s >= 1.5 expected"),
    (["--scenario", "no_such_world"], r"world 'no_such_world': expected a scenario file or one of"),
])
def test_a_mistake_prints_one_line_and_exits_2(args, message, tmp_path, capsys):
    out = tmp_path / "o"
    assert payload.main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and __import__("re").search(message, err[0]), err
    assert not out.exists()
