"""The cache of fitted detectors: a hit is the same detector, a changed input is a miss, a broken entry is refitted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from observers import AdaptiveResidualDetector
from studies.fitcache import ENTRY_FILE, FitCache, manifest_hash
from vsadyn import Recording

FS = 1000.0


def _recording(seed: int, n: int = 6000) -> Recording:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    q = np.c_[0.5 * np.sin(t), 0.4 * np.sin(1.3 * t)]
    tau = 0.2 * np.tanh(30 * np.gradient(q, 1 / FS, axis=0)) + 0.02 * rng.standard_normal(q.shape)
    return Recording.from_arrays(q, t=t, tau_J=tau, label=np.zeros(n, dtype=np.int8))


def _dataset(tmp_path, name: str, text: str):
    d = tmp_path / name
    d.mkdir()
    (d / "manifest.json").write_text(json.dumps({"files": text}))
    manifest_hash.cache_clear()
    return str(d)


def _detector(**kw):
    return AdaptiveResidualDetector(source="tau_J", threshold="constant", **kw)


def test_a_second_fit_is_read_from_the_cache_and_scores_the_same(tmp_path):
    data = _dataset(tmp_path, "data", "a")
    cache = FitCache(tmp_path / "cache")
    train, test = [_recording(0)], _recording(1)
    det, t_fit, hit = cache.fit("Adaptive", _detector(), train, [data])
    assert not hit and t_fit > 0
    again, t_again, hit = cache.fit("Adaptive", _detector(), train, [data])
    assert hit and t_again == pytest.approx(t_fit) and again is not det
    np.testing.assert_array_equal(again.score(test), det.score(test))
    assert len(list((tmp_path / "cache").glob("*/*/" + ENTRY_FILE))) == 1


def test_other_data_other_parameters_or_another_method_miss(tmp_path):
    cache = FitCache(tmp_path / "cache")
    a, b = _dataset(tmp_path, "a", "a"), _dataset(tmp_path, "b", "b")
    k = FitCache.key("Adaptive", _detector(), [a])["hash"]
    assert FitCache.key("Adaptive", _detector(), [a])["hash"] == k
    assert FitCache.key("Adaptive", _detector(), [b])["hash"] != k
    assert FitCache.key("Adaptive", _detector(threshold_margin=4.0), [a])["hash"] != k
    assert FitCache.key("Adaptive2", _detector(), [a])["hash"] != k
    assert FitCache.key("Adaptive", _detector(), [a], {"label_force": 5.0})["hash"] != k
    cache.fit("Adaptive", _detector(), [_recording(0)], [a])
    assert not cache.fit("Adaptive", _detector(), [_recording(0)], [b])[2]


def test_a_broken_entry_is_removed_and_refitted(tmp_path):
    data = _dataset(tmp_path, "data", "a")
    cache = FitCache(tmp_path / "cache")
    cache.fit("Adaptive", _detector(), [_recording(0)], [data])
    entry = next((tmp_path / "cache").glob("*/*/" + ENTRY_FILE)).parent
    (entry / json.loads((entry / ENTRY_FILE).read_text())["file"]).write_text("{ truncated")
    with pytest.warns(RuntimeWarning, match="unreadable"):
        _, _, hit = cache.fit("Adaptive", _detector(), [_recording(0)], [data])
    assert not hit and (entry / ENTRY_FILE).is_file()  # refitted and written again


def test_no_cache_and_clear(tmp_path):
    data = _dataset(tmp_path, "data", "a")
    off = FitCache(None)
    assert not off.fit("Adaptive", _detector(), [_recording(0)], [data])[2]
    assert not off.fit("Adaptive", _detector(), [_recording(0)], [data])[2]
    cache = FitCache(tmp_path / "cache")
    cache.fit("Adaptive", _detector(), [_recording(0)], [data])
    assert cache.clear() == 1 and not (tmp_path / "cache").exists()
    assert not cache.fit("Adaptive", _detector(), [_recording(0)], [data])[2]


def test_recordings_without_a_dataset_are_keyed_by_their_contents(tmp_path):
    cache = FitCache(tmp_path / "cache")
    train = [_recording(0)]
    _, _, hit = cache.fit("Adaptive", _detector(), train, [train])
    assert not hit
    same = [_recording(0)]  # equal contents, another object
    assert cache.fit("Adaptive", _detector(), same, [same])[2]
    other = _recording(0)
    other.tau_J[100, 1] += 1e-9  # one sample changed
    assert not cache.fit("Adaptive", _detector(), [other], [[other]])[2]
    relabelled = _recording(0)
    relabelled.meta = dict(relabelled.meta, onset="shifted")
    assert FitCache.key("Adaptive", _detector(), [[relabelled]])["hash"] != FitCache.key(
        "Adaptive", _detector(), [train])["hash"]


def test_a_recipe_no_file_describes_is_fitted_and_not_cached(tmp_path):
    """A detector whose parameters hold a live object (no file format describes it) is fitted every time and
    never cached (the real stream's Hybrid holds its torque map's residual source)."""
    from vsadyn.errors import ConfigError as _ConfigError

    data = _dataset(tmp_path, "data", "a")
    cache = FitCache(tmp_path / "cache")
    live = object()

    def make():
        det = _detector()
        det.correction = live  # a parameter no detector file can describe
        return det

    with pytest.raises(_ConfigError):
        FitCache.key("Adaptive", make(), [data])
    fits = []
    for _ in range(2):
        det = make()
        det.fit = lambda recs, det=det: fits.append(det) or det  # noqa: E731  (no real fit needed here)
        got, _, hit = cache.fit("Adaptive", det, [_recording(0)], [data])
        assert got is det and not hit
    assert len(fits) == 2 and not list((tmp_path / "cache").glob("*/*/" + ENTRY_FILE))
