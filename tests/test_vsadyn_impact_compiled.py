"""The compiled impact loop (`vsadyn.sim.compiled.impact_loop`) against the Python loop (``reference=True``)."""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn.sim.body import body_region
from vsadyn.sim.impact import ImpactSimulator, sample_impacts
from vsadyn.sim.reactions import REACTIONS, parse_reaction

#: short impacts (the study's are longer)
SHORT = {"impact": {"approach": 0.3, "after": 0.25, "motion": 6.0}}
SHORT_CFG = {"sim": {"warmup": 0.2}}
#: the per-sample traces of a run
TRACES = ("force", "force_peak", "body_energy", "tau_ext", "contact_point", "tau_m", "q", "theta", "dq", "levels")
#: where the reaction's command holds the nominal model's gravity, the Python loop takes it through NumPy's
#: matrix-vector product (BLAS, a fused multiply-add), the compiled loop through a product and a sum: their
#: gravity differs by an ulp and the runs by the rounding it grows to (relative to each trace's range)
GRAVITY_RTOL = 1e-9
#: the same operations, compiled or not: equal to this share of the trace's range (a few ulps: an FMA's rounding)
ULPS = 1e-14


@pytest.fixture(scope="module")
def impacts():
    return sample_impacts(5, 3, SHORT_CFG, SHORT)


def _sim(impacts, region, contact, level=4, **kw):
    reg = None if region is None else body_region(region, contact)
    return ImpactSimulator(impacts, level, reg, config=SHORT_CFG, safety=SHORT, **kw)


def _traces(run):
    out = {name: getattr(run, name) for name in TRACES}
    out.update({f"readings.{k}": v for k, v in run.readings.items()})
    return out


def _largest_difference(a, b):
    """Per trace: the largest absolute difference and the trace's range."""
    ta, tb = _traces(a), _traces(b)
    return {k: (float(np.max(np.abs(ta[k].astype(float) - tb[k].astype(float)))),
                float(np.ptp(tb[k].astype(float)))) for k in ta}


def _assert_same(a, b, what):
    for name, va in _traces(a).items():
        np.testing.assert_array_equal(va, _traces(b)[name], err_msg=f"{what}: {name}")
    for name in ("alarm", "react_at", "contact_start"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{what}: {name}")


@pytest.mark.parametrize("region, contact", [("hand", "clamped"), ("chest", "transient"), (None, None)])
def test_open_loop_and_states_equal_the_python_loop_bit_for_bit(impacts, region, contact):
    sim = _sim(impacts, region, contact)
    fast, ref = sim.run(save_states=True), sim.run(save_states=True, reference=True)
    _assert_same(fast, ref, f"{region}/{contact}")
    for key in ref.states:
        np.testing.assert_array_equal(fast.states[key], ref.states[key], err_msg=key)
    if region is not None:
        assert np.all(fast.contact_start >= 0) and np.all(fast.force_peak.max(axis=0) > 5.0)  # it did hit
    else:
        assert np.all(fast.force == 0) and np.all(fast.contact_start == -1)


@pytest.mark.parametrize("region, contact", [("hand", "clamped"), ("chest", "transient")])
def test_every_reaction_branched_equals_the_python_loop(impacts, region, contact):
    """Every reaction of the safety study, branched from the open loop's saved state at its sample: to a few ulps
    where the operations are the same (the PID's reactions), within the gravity's rounding elsewhere."""
    sim = _sim(impacts, region, contact)
    ol = sim.run(save_states=True)
    S = len(impacts)
    src = np.tile(np.arange(S), len(REACTIONS))
    rx = [r for r in REACTIONS for _ in range(S)]
    k_r = ol.contact_start[src] + np.tile(np.arange(S), len(REACTIONS)) + 2
    dirs = np.tile([[1.0, -0.5], [-0.3, 1.0], [0.7, 0.7]], (len(REACTIONS), 1))
    fast = sim.run(src=src, reactions=rx, react_at=k_r, directions=dirs, branch=ol)
    ref = sim.run(src=src, reactions=rx, react_at=k_r, directions=dirs, branch=ol, reference=True)
    np.testing.assert_array_equal(fast.react_at, ref.react_at)
    gravity = np.array([parse_reaction(r).mode != "track" for r in rx])
    for name, va in _traces(fast).items():
        vb = _traces(ref)[name]
        scale = max(float(np.ptp(vb)), 1e-300)
        # the PID's reactions run the same operations; the compiled loop may still contract a multiply and an add
        # into one rounding (an FMA) where the CPU has one, so they agree to a few ulps of the trace's range
        np.testing.assert_allclose(va[..., ~gravity], vb[..., ~gravity], rtol=0, atol=ULPS * scale, err_msg=name)
        np.testing.assert_allclose(va[..., gravity], vb[..., gravity], rtol=0, atol=GRAVITY_RTOL * scale,
                                   err_msg=name)
    for j, r in enumerate(rx):  # the reaction acted from its sample on
        k = int(k_r[j])
        assert np.array_equal(fast.tau_m[:k, :, j], ol.tau_m[:k, :, src[j]])
        if parse_reaction(r).acts:
            assert not np.array_equal(fast.tau_m[k:k + 5, :, j], ol.tau_m[k:k + 5, :, src[j]]), r


def test_detector_in_the_loop_equals_the_python_loop(replay, impacts):
    sim = _sim(impacts, "hand", "clamped")
    ol = sim.run()
    n = sim.N - sim.n_w
    decisions = []
    for j in range(len(impacts)):
        d = np.zeros(n, dtype=bool)
        d[int(ol.contact_start[j]) - sim.n_w + 4 + j:] = True
        decisions.append(d)
    for reaction in ("soften+stop",):
        fast = sim.run(reactions=reaction, streams=[replay(d) for d in decisions], cf_ms=2.0)
        ref = sim.run(reactions=reaction, streams=[replay(d) for d in decisions], cf_ms=2.0, reference=True)
        np.testing.assert_array_equal(fast.alarm, ref.alarm)
        np.testing.assert_array_equal(fast.alarm, ol.contact_start + 5 + np.arange(len(impacts)))
        for name, va in _traces(fast).items():
            vb = _traces(ref)[name]
            np.testing.assert_allclose(va, vb, rtol=0, atol=GRAVITY_RTOL * max(float(np.ptp(vb)), 1e-300),
                                       err_msg=f"{reaction}: {name}")


def test_energy_equals_the_python_loop():
    safety = {"impact": {"approach": 0.04, "after": 0.06, "motion": 6.0}}
    cfg = {"sim": {"warmup": 0.05}}
    sim = ImpactSimulator(sample_impacts(2, 2, cfg, safety), 4, body_region("lower_arm", "transient"), config=cfg,
                          safety=safety, friction=False)
    fast, ref = sim.run(energy=True), sim.run(energy=True, reference=True)
    assert np.all(fast.body_energy.max(axis=0) > 1e-3)  # a real impact
    _assert_same(fast, ref, "energy")
    np.testing.assert_array_equal(fast.motor_work, ref.motor_work)
    np.testing.assert_allclose(fast.energy, ref.energy, rtol=1e-12, atol=1e-12)


def test_impact_bench_command(capsys):
    """``python -m vsadyn.bench --impacts N`` (``--reference``, the Python loop's time too, takes seconds per
    impact and is left to the command)."""
    from vsadyn.sim import bench

    res = bench.run(["--impacts", "1"])
    assert res["runs"] == 1 + len([r for r in REACTIONS if parse_reaction(r).acts])
    assert res["impact_seconds"] > 0 and res["per_impact_ms"] == pytest.approx(1000 * res["impact_seconds"], rel=1e-2)
    assert "reference_seconds" not in res
    assert '"per_impact_ms"' in capsys.readouterr().out.splitlines()[-1]
