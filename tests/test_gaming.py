"""No trivial detector can game the evaluation: at the operating point the best shipped detector dominates
Always-on, Never, a latching version of each shipped detector and random detectors at several rates.

Computed on small generated data (the paper's protocol at 5 % of its durations), with the same
evaluation, sweep and operating-point rule as `studies.compare`.
"""

from __future__ import annotations

import numpy as np
import pytest

from studies import compare, methods
from vsadyn import AlwaysOn, Never, metrics
from vsadyn.sim import default_config, generate_dataset

SCALE, SEED = 0.05, 11
SHIPPED = ("MOB-const", "MOB-dyn", "KF", "MAD-CNN", "Oracle")


class Latched:
    """A shipped detector made to stay on after its first positive (in each recording); batch only."""

    def __init__(self, inner):
        self.inner = inner

    def predict(self, recording):
        return np.maximum.accumulate(self.inner.predict(recording))


class RandomAt:
    """Positive at each sample with probability ``rate`` (seeded per recording); batch only."""

    def __init__(self, rate: float, seed: int = 0):
        self.rate, self.seed = rate, seed

    def predict(self, recording):
        rng = np.random.default_rng([self.seed, recording.n_samples, int(1e6 * self.rate)])
        return rng.random(recording.n_samples) < self.rate


@pytest.fixture(scope="module")
def setting(tmp_path_factory):
    out = tmp_path_factory.mktemp("gaming")
    cfg = default_config()
    ds = generate_dataset("paper", out / "data", seed=SEED, scale=SCALE, config=cfg)
    model, _ = compare.identify_arm(lambda s: ds.select(s), cfg, out)
    test = {str(lv): ds.select("test_collision", lv) + ds.select("test_free", lv) for lv in compare.LEVELS}
    train = {s: ds.select(s) for s in ("train_free", "train_collision")}
    train["train_collision"] = compare.quick_training_collisions(SEED, cfg)  # enough events to learn from
    return cfg, model, test, train


def _op(det, test) -> dict:
    dec = {lv: [metrics.trace(r, det.predict(r)) for r in recs] for lv, recs in test.items()}
    fs = test["4"][0].fs
    rows = metrics.rows_from_grid("MOB-const", metrics.grid.evaluate_grid(dec, fs, compare.SWEEP_MS, ("causal",)))
    return metrics.operating_points(rows)[0]


def _dominates(best: dict, other: dict) -> bool:
    if not other["reached"]:
        return True
    if best["DFn"] != other["DFn"]:
        return best["DFn"] < other["DFn"]
    return (best["DD_mean_ms"] or 0.0) <= (other["DD_mean_ms"] or np.inf) and \
        best["FA_per_hour_free"] <= other["FA_per_hour_free"]


@pytest.fixture(scope="module")
def shipped(setting):
    cfg, model, test, train = setting
    ops, dets = {}, {}
    for name in SHIPPED:
        det = compare.build_detector(name, model, cfg, SEED, quick=True)
        det.fit([r for s in methods.method(name).train for r in train[s]])
        dets[name] = det
        ops[name] = _op(det, test)
    best = min((n for n in ops if n != "Oracle" and ops[n]["reached"]),
               key=lambda n: (ops[n]["DFn"], ops[n]["DD_mean_ms"]))
    return ops, dets, best


def test_the_best_shipped_detector_reaches_the_operating_point(shipped, setting):
    ops, _, best = shipped
    events = ops[best]["events"]
    assert events >= 15 and ops[best]["DFn"] <= 0.2 * events
    assert ops[best]["FA_per_hour_free"] <= metrics.MAX_FA_PER_HOUR_FREE


@pytest.mark.parametrize("gamer", ["Always-on", "Never"] + [f"latched {n}" for n in SHIPPED]
                         + [f"random {r:g}" for r in (1e-5, 1e-4, 1e-3, 1e-2, 0.1)])
def test_a_trivial_detector_is_dominated_at_the_operating_point(gamer, shipped, setting):
    cfg, model, test, train = setting
    ops, dets, best = shipped
    if gamer == "Always-on":
        det = AlwaysOn().fit(train["train_free"])
    elif gamer == "Never":
        det = Never().fit(train["train_free"])
    elif gamer.startswith("latched"):
        det = Latched(dets[gamer.split()[1]])
    else:
        det = RandomAt(float(gamer.split()[1]))
    op = _op(det, test)
    assert _dominates(ops[best], op), (best, ops[best], gamer, op)
    if gamer == "Always-on":
        assert not op["reached"]  # one alarm per reset time: never within the budget
    if gamer.startswith("latched") and op["reached"]:
        # it never fired in free motion, so it meets the free-motion budget; but on for good after the first
        # event of a recording, it raises an alarm per reset time there and misses the events that follow
        assert op["DFn"] > ops[best]["DFn"]
