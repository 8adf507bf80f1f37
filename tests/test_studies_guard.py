"""The switch guard in the comparison: guarded registry names, rows beside the plain ones, the guard's cost."""

from __future__ import annotations

import math

import numpy as np
import pytest

from studies import compare, methods, protocol
from vsadyn import ConfigError, OracleDetector, Recording, SwitchGuard
from vsadyn.guard import guarded_events

FS = 1000.0
SD = 0.1  # the oracle's noise floor [N m]: it fires above 0.3 N m


def _rec(n: int, switches: tuple[int, ...], contacts: tuple[tuple[int, int], ...], free: bool) -> Recording:
    """A two-joint recording at 1 kHz: the level of joint 1 toggles 4 <-> 3 at ``switches``, and the true
    external torque is 1 N m on joint 1 over each ``contacts`` run (a collision event there unless ``free``:
    then a spurious torque with no label)."""
    t = np.arange(n) / FS
    lv = np.full((n, 2), 4, dtype=np.int8)
    for k, s in enumerate(switches):
        lv[s:, 0] = 3 if k % 2 == 0 else 4
    tau_ext = np.zeros((n, 2))
    label = np.zeros(n, dtype=np.int8)
    force = np.zeros(n)
    for a, b in contacts:
        tau_ext[a:b, 0] = 1.0
        if not free:
            label[a:b] = 1
            force[a:b] = 5.0
    z = np.zeros((n, 2))
    return Recording(t=t, q=z, dq=z, tau_J=tau_ext.copy(), tau_ext=tau_ext, stiffness_level=lv, label=label,
                     contact_force=force, fs=FS, meta={"name": "free" if free else "collision",
                                                       "split": "test_free" if free else "test_collision"})


@pytest.fixture(scope="module")
def by_hand():
    # collisions: A inside the window after the switch at 1000, B starting in the one after 2000 and ending past
    # it, C far from any switch; free motion: a spurious torque inside the window after 1000 and one outside
    coll = _rec(4500, (1000, 2000), ((1020, 1070), (2080, 2180), (3500, 3600)), free=False)
    free = _rec(3000, (1000,), ((1010, 1040), (2500, 2530)), free=True)
    test = {lv: [coll, free] for lv in compare.LEVELS}
    windows = {"reset_s": 1.0, "release_ms": 300.0}
    res = compare.fit_and_evaluate("Oracle", OracleDetector(SD), [free], test, 0, True, windows,
                                   guards=("Oracle+blank100ms",))
    plain = compare.fit_and_evaluate("Oracle", OracleDetector(SD), [free], test, 0, True, windows)
    return coll, free, res, plain


def _row(rows, name, cf):
    return next(r for r in rows if r["method"] == name and r["level"] == "total" and r["cf_ms"] == cf
                and r["cf_mode"] == "causal")


def test_guarded_events_by_hand(by_hand):
    coll, free, _, _ = by_hand
    assert guarded_events(coll, 0.1).tolist() == [True, True, False]
    assert guarded_events(coll, 0.01).tolist() == [False, False, False]  # the windows end at 1010 and 2010
    assert guarded_events(free, 0.1).size == 0  # free motion holds no event


def test_the_guard_costs_the_collisions_in_its_window(by_hand):
    _, _, res, plain = by_hand
    g = res["guarded"]["Oracle+blank100ms"]
    assert res["rows"] == plain["rows"]  # the plain rows do not change beside a guarded one
    # the oracle fires at each contact start: no filter, every event at DD 0, and both spurious torques alarm
    p0, g0 = _row(res["rows"], "Oracle", 0.0), _row(g["rows"], "Oracle+blank100ms", 0.0)
    assert (p0["DFn"], p0["DD_mean_ms"], p0["FA_free"]) == (0, 0.0, 2 * 3)
    # blanked 100 ms: A (inside the window) is missed, B detected when the window closes (2100, 20 ms late),
    # C as before; the spurious torque inside the window raises no alarm
    assert g0["DFn"] == 3 and g0["events"] == 9 and g0["DD_mean_ms"] == pytest.approx(10.0)
    assert g0["FA_free"] == 3
    # a 20 ms causal filter delays every detection by 19 samples
    p20, g20 = _row(res["rows"], "Oracle", 20.0), _row(g["rows"], "Oracle+blank100ms", 20.0)
    assert p20["DD_mean_ms"] == pytest.approx(19.0) and g20["DD_mean_ms"] == pytest.approx((39.0 + 19.0) / 2)
    info = g["info"]["guard"]
    assert (info["base"], info["window_s"], info["blank"], info["factor"]) == ("Oracle", 0.1, True, None)
    assert info["events"] == 9 and info["events_in_window"] == 6
    i0, i20 = info["cf_ms"].index(0.0), info["cf_ms"].index(20.0)
    assert info["missed_in_window_plain"][i0] == 0 and info["missed_in_window"][i0] == 3
    assert info["missed_in_window"][i20] == 3
    assert info["free_share"] == pytest.approx(100 / 3000)
    assert g["info"]["kind"] == "reference" and g["info"]["train_s"] == res["info"]["train_s"]


def test_guarded_names_round_trip_and_take_their_base_family():
    for base, w, f, name in (("MOB-motor", 0.1, math.inf, "MOB-motor+blank100ms"),
                             ("Hybrid", 0.15, 1.5, "Hybrid+raise1.5x150ms"),
                             ("M-CNN", 0.05, 3.0, "M-CNN+raise3x50ms")):
        assert methods.guard_name(base, w, f) == name
        assert methods.parse_guarded(name) == (base, w, f)
        spec = methods.method(name)
        assert (spec.name, spec.kind, spec.train) == (name, methods.KINDS_OF[base], methods.REGISTRY[base].train)
        assert methods.kinds([name]) == {name: methods.KINDS_OF[base]}
    assert methods.parse_guarded("MOB-motor") is None
    det = methods.build("Oracle+blank100ms", methods.Context(noise_std=SD))
    assert isinstance(det, SwitchGuard) and isinstance(det.detector, OracleDetector) and det.window_s == 0.1


@pytest.mark.parametrize("name, match", [
    ("Never+blank100ms", "Never decides by a constant rule"),
    ("Always-on+blank100ms", "Always-on decides by a constant rule"),
    ("Oracle+raise3x100ms", r"Oracle decides by its own rule.*only be blanked \(Oracle\+blank100ms\)"),
    ("MOB-motor+blank200ms", r"switch guard window: expected 0 < window <= 0.15"),
    ("MOB-motor+raise1x100ms", "switch guard factor: expected a raise > 1"),
    ("MOB-motr+blank100ms", "expected a guarded method of one of"),
])
def test_bad_guarded_names(name, match):
    with pytest.raises(ConfigError, match=match):
        methods.method(name)


def test_default_method_list_unchanged_and_guarded_rows_beside_the_plain_ones():
    assert compare.METHODS == (
        "MOB-const", "MOB-dyn", "MOB-motor", "KF", "MAD-CNN", "M-CNN", "MD-CNN", "MA-CNN", "AD-CNN", "MNN", "1D-CNN",
        "Hybrid", "Adaptive", "Adaptive-state", "KF-bias", "FM-Net", "PI-Hybrid", "Oracle", "MOB-true", "Always-on",
        "Never")
    assert compare.selected_methods(None) == list(compare.METHODS)
    assert compare.selected_methods(None, []) == list(compare.METHODS)
    got = compare.selected_methods(["Oracle", "Never", "MOB-const", "M-CNN+blank50ms"], [["0.1"], ["0.1", "3"]])
    assert got == ["MOB-const", "MOB-const+blank100ms", "MOB-const+raise3x100ms", "M-CNN+blank50ms", "Oracle",
                   "Oracle+blank100ms", "Never"]
    assert protocol._cell_bases(got) == {"MOB-const": ("MOB-const+blank100ms", "MOB-const+raise3x100ms"),
                                        "M-CNN": ("M-CNN+blank50ms",), "Oracle": ("Oracle+blank100ms",),
                                        "Never": ()}


@pytest.mark.parametrize("args, match", [
    (["--switch-guard", "0.2"], r"^error: --switch-guard: switch guard window: expected 0 < window <= 0.15"),
    (["--switch-guard", "0.1", "1"], r"^error: --switch-guard: switch guard factor: expected a raise > 1"),
    (["--switch-guard", "0.1", "2", "3"], r"^error: --switch-guard: expected WINDOW_S \[FACTOR\], got '0.1 2 3'"),
    (["--switch-guard", "soon"], r"^error: --switch-guard: expected numbers WINDOW_S \[FACTOR\]"),
    (["--methods", "Never+blank100ms"], r"^error: unknown methods \['Never\+blank100ms'\]"),
    (["--data-mat", "nowhere", "--switch-guard", "0.1"], r"^error: --switch-guard: not with --data-mat"),
])
def test_bad_switch_guard_options(args, match, capsys, tmp_path):
    assert compare.main(["--quick", "--out", str(tmp_path / "o")] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re_match(match, err[0])
    assert not (tmp_path / "o").exists()


def re_match(pattern: str, text: str) -> bool:
    import re

    return re.search(pattern, text) is not None


def test_a_study_without_the_option_refuses_a_guarded_name(capsys, tmp_path):
    from studies import robustness

    assert robustness.main(["--quick", "--out", str(tmp_path / "o"), "--methods", "MOB-const+blank100ms"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: unknown methods ['MOB-const+blank100ms']; expected some of " + str(list(compare.ALL_METHODS))


def test_help_documents_the_switch_guard(capsys):
    assert compare.main(["--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "--switch-guard WINDOW_S [FACTOR ...]" in out and "NAME+blankWms or NAME+raiseFxWms" in out


def test_ideal_world_rows_unchanged_by_a_guard(tmp_path, sim_data):
    """The ideal world logs no level switch inside a recording: the guarded rows are the plain ones, renamed,
    and the plain rows are those of a run without the guard."""
    args = ["--quick", "--methods", "MOB-const", "Oracle", "--data", str(sim_data), "--no-progress"]
    plain = compare.run(args + ["--out", str(tmp_path / "a")])
    guarded = compare.run(args + ["--out", str(tmp_path / "b"), "--switch-guard", "0.15", "--switch-guard",
                                  "0.1", "3"])
    names = ["MOB-const", "MOB-const+blank150ms", "MOB-const+raise3x100ms", "Oracle", "Oracle+blank150ms"]
    md = (tmp_path / "b" / "results.md").read_text()
    assert "## The switch guard" in md and "| MOB-const+raise3x100ms | threshold x3 100 ms | 0.0 % |" in md
    assert "switch guard" not in (tmp_path / "a" / "results.md").read_text()
    assert guarded["config"]["switch_guards"] == [{"window_s": 0.15, "factor": None}, {"window_s": 0.1, "factor": 3.0}]
    assert "switch_guards" not in plain["config"]
    assert list(guarded["methods"]) == names and list(plain["methods"]) == ["MOB-const", "Oracle"]
    assert [r for r in guarded["rows"] if r["method"] in plain["methods"]] == plain["rows"]
    for g in names:
        base = methods.parse_guarded(g)
        if base is None:
            continue
        info = guarded["methods"][g]
        assert info["kind"] == plain["methods"][base[0]]["kind"]
        assert info["guard"]["events_in_window"] == 0 and info["guard"]["free_share"] == 0.0
        mine = [{**r, "method": base[0]} for r in guarded["rows"] if r["method"] == g]
        assert mine == [r for r in plain["rows"] if r["method"] == base[0]]


def test_the_report_sets_each_guarded_row_beside_its_base(by_hand):
    from studies import report
    from vsadyn.metrics import build_results

    _, _, res, _ = by_hand
    g = res["guarded"]["Oracle+blank100ms"]
    results = build_results({"seed": 0}, {"Oracle": res["info"], "Oracle+blank100ms": g["info"]},
                            res["rows"] + g["rows"])
    md = report.render_markdown(results)
    fixed = md[md.index("At a fixed 20 ms causal filter:"):]
    # 9 s of free motion: the plain oracle's 6 spurious alarms are 2400 per hour, the guarded one's 3 are 1200;
    # 100 of every 3000 free samples lie in a window
    assert "| Oracle | none | - | 20 | 0/9 | 0/6 | 19.0 | 2400.0 |" in fixed
    assert "| Oracle+blank100ms | blanked 100 ms | 3.3 % | 20 | 3/9 | 3/6 | 29.0 | 1200.0 |" in fixed
    at_op = md[md.index("At each detector's operating point:"):md.index("At a fixed 20 ms")]
    assert "| Oracle+blank100ms | blanked 100 ms | 3.3 % | not reached |" in at_op  # 1200 FA/h > 10 per 45 min
