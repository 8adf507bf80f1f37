"""The realism study: its statistics against independent computations, and the command end to end.

The statistics are checked on signals whose answer is known: the noise-floor
normalisation of white noise gives the quantiles of |N(0, 1)|, a kurtosis of 3
and a ratio of 1; white noise spreads its variance in proportion to the bands'
widths and a sinusoid puts it all in its own band; an AR(1) sequence's
autocorrelation falls to 1/e at its correlation time; a residual that is a
function of the state is explained by it. The model torque is checked against
the closed-form two-link dynamics. The command runs on a small simulated world
beside a synthetic stream written in the Doosan's CSV layout, whose residual
is white noise, and on the real file where it is present.
"""

from __future__ import annotations

import gzip
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

from studies import realism
from vsadyn import Recording
from vsadyn.io.doosan import DOOSAN_JOINTS, REQUIRED_COLUMNS
from vsadyn.twolink import TwoLinkParams
from vsadyn.twolink import rnea as twolink_rnea

FS = 100.0
#: tolerances of the statistical checks (seeded draws of the sizes below)
QUANTILE_RTOL = 0.04
SHARE_ATOL = 0.01


def _white(n=200_000, nj=2, seed=0, scale=(0.3, 0.05)):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, nj)) * np.asarray(scale)


def _gapped_mask(n, seed=1, every=3000, gap=400):
    """Free samples with a gap of ``gap`` samples every ``every`` (as events with their margins cut a stream)."""
    m = np.ones(n, dtype=bool)
    rng = np.random.default_rng(seed)
    for a in range(every, n - gap, every):
        s = a + int(rng.integers(-200, 200))
        m[s:s + gap] = False
    return m


# --------------------------------------------------------------------------- the statistics
def test_white_noise_normalised_by_its_floor_gives_the_quantiles_of_a_half_normal():
    r = _white()
    m = _gapped_mask(r.shape[0])
    sigma = realism.noise_floor([r], [m])
    np.testing.assert_allclose(sigma, [0.3, 0.05], rtol=0.01)
    recs = [_state_recording(r.shape[0], seed=3)]
    st = realism.residual_statistics([r], [m], recs, FS)
    for q in (0.5, 0.9, 0.99, 0.999):
        np.testing.assert_allclose(st[f"q{100 * q:g}"], norm.ppf(0.5 + q / 2), rtol=QUANTILE_RTOL)
    np.testing.assert_allclose(st["kurtosis"], 3.0, atol=0.05)
    np.testing.assert_allclose(st["std_over_floor"], 1.0, atol=0.01)
    # white noise: each band holds its width's share of 0-50 Hz
    widths = np.array([0.1, 0.9, 9.0, 40.0]) / 50.0
    got = np.array([st[b] for b in realism.BAND_NAMES]).T
    np.testing.assert_allclose(got, np.broadcast_to(widths, got.shape), atol=SHARE_ATOL)
    # white noise: the autocorrelation is 0 from lag 1, so 1/e is crossed at (1 - 1/e) of a sample
    np.testing.assert_allclose(st["acf_1e_s"], (1 - math.exp(-1)) / FS, atol=0.001)
    assert st["acf_censored"] == [False, False]
    assert max(st["r2_state"]) < 0.002  # noise is not explained by the state


@pytest.mark.parametrize("freq, band", [(0.05, 0), (0.5, 1), (3.0, 2), (23.0, 3)])
def test_a_sinusoid_puts_its_variance_in_its_own_band(freq, band):
    n = 60_000
    t = np.arange(n) / FS
    r = (np.sin(2 * np.pi * freq * t + 0.3) + 0.01 * _white(n, 1, seed=4)[:, 0])[:, None]
    m = _gapped_mask(n, every=5000, gap=150)
    shares = realism.band_shares([r], [m], FS)[0]
    assert shares[band] > 0.97, shares
    np.testing.assert_allclose(shares.sum(), 1.0)


def test_band_shares_are_parsevals_decomposition_of_a_gapless_stream():
    rng = np.random.default_rng(5)
    n = 8000
    x = np.cumsum(rng.standard_normal((n, 1)), axis=0) * 0.01 + rng.standard_normal((n, 1))
    shares = realism.band_shares([x], [np.ones(n, bool)], FS)[0]
    # the same split by the FFT of the even extension (the DCT-II's implicit signal), bin by bin
    c = x[:, 0] - x[:, 0].mean()
    ext = np.concatenate([c, c[::-1]])
    p = np.abs(np.fft.fft(ext)) ** 2
    f = np.abs(np.fft.fftfreq(2 * n, 1 / FS))
    edges = np.searchsorted(realism.BAND_EDGES_HZ, f, side="right")
    ref = np.array([p[edges == b].sum() for b in range(4)])
    np.testing.assert_allclose(shares, ref / ref.sum(), atol=0.02)


def test_the_autocorrelation_time_of_an_ar1_sequence_is_its_correlation_time():
    tau_samples = 20.0
    phi = math.exp(-1.0 / tau_samples)
    rng = np.random.default_rng(6)
    n = 300_000
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0]
    for k in range(1, n):
        x[k] = phi * x[k - 1] + math.sqrt(1 - phi ** 2) * e[k]
    t, cens = realism.acf_time([x[:, None]], [_gapped_mask(n)], FS)
    np.testing.assert_allclose(t, tau_samples / FS, rtol=0.05)
    assert not cens[0]
    # a random walk stays correlated beyond the longest lag: censored at ACF_MAX_LAG_S
    t, cens = realism.acf_time([np.cumsum(e)[:20_000, None]], [np.ones(20_000, bool)], FS)
    assert cens[0] and t[0] == realism.ACF_MAX_LAG_S


def _state_recording(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    q = np.c_[0.8 * np.sin(0.3 * t), 0.6 * np.sin(0.45 * t + 1.0)]
    dq = np.gradient(q, 1 / FS, axis=0)
    tau = 2.0 + np.sin(q) + 0.1 * rng.standard_normal(q.shape)
    return Recording(t=t, q=q, dq=dq, tau_m=tau, dq_ref=dq, ddq_ref=np.gradient(dq, 1 / FS, axis=0), fs=FS,
                     meta={"name": "state"})


def test_state_r2_is_the_share_of_the_variance_a_state_function_explains():
    n = 50_000
    rec = _state_recording(n, seed=7)
    noise = _white(n, 2, seed=8, scale=(0.5, 0.5))
    signal = np.c_[2.0 * np.sin(rec.q[:, 0]), 1.5 * np.cos(rec.q[:, 1])]
    m = np.ones(n, bool)
    r2 = realism.state_r2([signal + noise], [m], [rec])
    expect = signal.var(axis=0) / (signal.var(axis=0) + 0.25)
    np.testing.assert_allclose(r2, expect, atol=0.01)


@pytest.mark.parametrize("kind, doosan, sim, within", [
    ("value", [6.5, 15.5], [4.4, 23.0], True),
    ("value", [6.5, 15.5], [4.2], False),       # below 6.5 / 1.5
    ("value", [6.5, 15.5], [10.0, 24.0], False),  # one joint above 15.5 * 1.5
    ("share", [0.7, 0.8], [0.95], False),       # odds 19 against at most 6
    ("share", [0.7, 0.8], [0.85], True),
    ("share", [0.05, 0.1], [0.036], True),      # odds 0.037 >= 0.053 / 1.5
    ("share", [0.05, 0.1], [0.03], False),      # odds 0.031 < 0.035, and more than 0.01 below the range
    ("share", [0.001, 0.004], [0.012], True),    # within SHARE_SLACK of the range
    ("value", [3.4], [371.0], False),
    ("value", [3.4], [None], False),
])
def test_within_is_a_factor_on_values_and_on_the_odds_of_shares(kind, doosan, sim, within):
    assert realism.is_within(kind, doosan, sim) is within


def test_decimate_keeps_block_means_or_the_last_sample_and_any_label():
    n = 95
    t = np.arange(n) / 1000.0
    q = np.c_[np.arange(n), -np.arange(n)] * 1.0
    label = np.zeros(n, np.int8)
    label[13] = 1
    valid = np.ones(n, bool)
    valid[29] = False
    rec = Recording(t=t, q=q, dq=q, tau_m=q, label=label, valid=valid, extras={"tau_dyn": 2 * q}, fs=1000.0,
                    contact_force=label * 5.0)
    m = realism.decimate(rec, 10, "mean")
    assert m.fs == 100.0 and m.n_samples == 9
    np.testing.assert_allclose(m.q[:, 0], np.arange(9) * 10 + 4.5)
    np.testing.assert_allclose(m.extras["tau_dyn"][:, 1], -2 * (np.arange(9) * 10 + 4.5))
    np.testing.assert_allclose(m.t, t[9:90:10])
    assert m.label.tolist() == [0, 1, 0, 0, 0, 0, 0, 0, 0]
    assert m.valid is None  # a block with one dropped sample still carries nine
    assert m.contact_force is None  # no ground truth: windows open before the label, as on a real robot
    p = realism.decimate(rec, 10, "pick")
    np.testing.assert_allclose(p.q[:, 0], np.arange(9) * 10 + 9)
    assert p.valid.tolist() == [True, True, False] + [True] * 6


def test_model_torque_is_the_closed_form_two_link_dynamics_plus_the_rotor_inertia():
    from vsadyn.sim import nominal_arm

    model = nominal_arm()
    rng = np.random.default_rng(9)
    n = 50
    q, dq, ddq = rng.uniform(-1, 1, (3, n, 2))
    rec = Recording(t=np.arange(n) / 1000.0, q=q, dq=dq, tau_m=q, ddq_ref=ddq, fs=1000.0)
    got = realism.model_torque(model, rec)
    p = TwoLinkParams.from_model(model)
    ref = np.array([twolink_rnea(p, q[k], dq[k], ddq[k]) for k in range(n)]) + model.rotor_inertia * ddq
    np.testing.assert_allclose(got, ref, atol=1e-10)


def test_the_measured_model_torque_differentiates_the_recorded_velocities():
    from vsadyn.sim import nominal_arm

    model = nominal_arm()
    n, fs = 400, 1000.0
    t = np.arange(n) / fs
    q = np.c_[0.5 * np.sin(3 * t), 0.2 + 0.3 * np.cos(2 * t)]
    dq = np.c_[1.5 * np.cos(3 * t), -0.6 * np.sin(2 * t)]
    rec = Recording(t=t, q=q, dq=dq, dtheta=2 * dq, tau_m=q, fs=fs)
    w = 10
    got = realism.model_torque(model, rec, "measured", w)
    a = np.zeros_like(dq)
    a[w:] = (dq[w:] - dq[:-w]) * fs / w
    a[1:w] = (dq[1:w] - dq[0]) * fs / np.arange(1, w)[:, None]
    p = TwoLinkParams.from_model(model)
    ref = np.array([twolink_rnea(p, q[k], dq[k], a[k]) for k in range(n)]) + model.rotor_inertia * 2 * a
    np.testing.assert_allclose(got, ref, atol=1e-10)


def test_the_model_torque_carries_the_declared_payload_per_stretch():
    """At rest, a declared point mass m at c on link 2 adds m g times its lever arms (the planar arm's closed
    form, gravity along -y) where it is declared, and nothing before; ``declared_payload=False`` ignores it."""
    from vsadyn.sim import nominal_arm

    model = nominal_arm()
    n, m, c, g, l1 = 40, 1.2, (0.2, 0.01, 0.0), 9.81, 0.30
    q = np.tile([0.4, -0.7], (n, 1))
    zeros = np.zeros_like(q)
    mass = np.r_[np.zeros(n // 2), np.full(n - n // 2, m)]
    com = np.tile(c, (n, 1))
    rec = Recording(t=np.arange(n) / 1000.0, q=q, dq=zeros, tau_m=q, ddq_ref=zeros, fs=1000.0, payload_mass=mass,
                    payload_com=com)
    got = realism.model_torque(model, rec)
    bare = realism.model_torque(model, rec, declared_payload=False)
    np.testing.assert_array_equal(got[: n // 2], bare[: n // 2])
    q12 = q[0, 0] + q[0, 1]
    lever2 = c[0] * np.cos(q12) - c[1] * np.sin(q12)
    want = [m * g * (l1 * np.cos(q[0, 0]) + lever2), m * g * lever2]
    np.testing.assert_allclose(got[n // 2:] - bare[n // 2:], np.tile(want, (n - n // 2, 1)), atol=1e-9)


def test_split_streams_cuts_each_stream_at_30_percent_of_its_time(doosan_like):
    recs = [doosan_like(n=1000, nj=2, seed=s, events=((700, 760),)) for s in range(3)]
    fit, ev = realism.split_streams([recs, recs[:1]], 0.3)
    assert [r.n_samples for r in fit] == [900, 300]  # 900 of 3000 in the first stream; 300 of 1000 in the second
    assert sum(r.n_samples for r in ev) == 2100 + 700
    assert all(r.meta["split"] == "train" for r in fit + ev)  # each recording's own split kept


# --------------------------------------------------------------------------- the command
def write_doosan_csv(path: Path, rec: Recording) -> Path:
    """A recording written in the Doosan stream's CSV layout (degrees, gzip), as `vsadyn.io.load_doosan` reads it."""
    deg = 180.0 / np.pi
    cols = {}
    for j in range(DOOSAN_JOINTS):
        cols[f"tau_cmd{j + 1}"] = rec.tau_m[:, j]
        cols[f"q{j + 1}"] = rec.q[:, j] * deg
        cols[f"qdot{j + 1}"] = rec.dq[:, j] * deg
        cols[f"qdes{j + 1}"] = rec.q_ref[:, j] * deg
        cols[f"qdotdes{j + 1}"] = rec.dq_ref[:, j] * deg
        cols[f"tau_dyn{j + 1}"] = rec.extras["tau_dyn"][:, j]
    cols["label_collision"] = rec.label.astype(float)
    cols["label_free"] = 1.0 - rec.label
    assert set(cols) == set(REQUIRED_COLUMNS)
    head = ",".join(cols)
    body = np.column_stack(list(cols.values()))
    lines = [head] + [",".join(f"{v:.10g}" for v in row) for row in body]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))
    return path


@pytest.fixture(scope="module")
def doosan_folder(tmp_path_factory, doosan_like):
    """A synthetic Doosan-like stream (white residual noise of 0.01, 16 events) in the Doosan layout."""
    events = tuple((a, a + 50) for a in range(1500, 24_000, 1400))
    rec = doosan_like(n=25_000, nj=DOOSAN_JOINTS, seed=11, events=events)
    d = tmp_path_factory.mktemp("doosan")
    write_doosan_csv(d / "test_stream.csv.gz", rec)
    return d


def test_the_study_runs_end_to_end_at_quick_scale(doosan_folder, tmp_path, capsys):
    out = tmp_path / "out"
    res = realism.run(["--data", str(doosan_folder), "--out", str(out), "--quick", "--no-progress"])
    printed = capsys.readouterr().out.strip().splitlines()
    last = json.loads(printed[-1])
    total = len(realism.STATISTICS)
    assert last == {"within": sum(r["within"] for r in res["comparison"]), "total": total}
    assert last["total"] == 15
    # the table: one row per statistic, six Doosan joints, the accepted band, two simulated joints, the verdict
    md = (out / "results.md").read_text()
    table = ("| statistic |" + md.split("| statistic |")[1].split("\n\n")[0]).strip().splitlines()
    assert len(table) == 2 + total
    assert sum("quantile of abs(r) / sigma" in ln for ln in table) == 5
    assert all(ln.count("|") == 1 + 6 + 1 + 2 + 1 + 1 for ln in table)
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["format"] == "studies.realism" and on_disk["total"] == total
    assert [r["statistic"] for r in on_disk["comparison"]] == [s[0] for s in realism.STATISTICS]
    assert len(on_disk["doosan"]["statistics"]["q99.9"]) == 6 and len(on_disk["sim"]["statistics"]["q99.9"]) == 2
    assert (out / "figures" / "realism.png").stat().st_size > 10_000
    assert (out / "identified_model.json").is_file()
    # the synthetic stream's residual is its white noise: sigma = 0.01 and the quantiles of |N(0, 1)|
    d = on_disk["doosan"]["statistics"]
    np.testing.assert_allclose(d["sigma"], 0.01, rtol=0.05)
    np.testing.assert_allclose(d["q50"], norm.ppf(0.75), rtol=0.06)
    np.testing.assert_allclose(d["q90"], norm.ppf(0.95), rtol=0.06)
    # every event of the stream adds 0.8 (80 sigma) on joint 2: the constant threshold misses none of those evaluated
    p = on_disk["doosan"]["operating_point"]
    assert p["reached"] and p["DFn"] == 0 and p["events"] >= 10
    assert on_disk["sim"]["eval_events"] > 0 and on_disk["sim"]["fs"] == 100.0


def _real_path() -> Path | None:
    default = Path(__file__).resolve().parents[1] / ".." / "shared" / "datasets" / "doosan-6dof"
    p = Path(os.environ.get("DOOSAN_DATA", default))
    return p if (p / "test_stream.csv.gz").is_file() or p.is_file() else None


@pytest.mark.realdata
@pytest.mark.skipif(_real_path() is None,
                    reason="the real Doosan recording (shared/datasets/doosan-6dof) is not present")
def test_on_the_real_stream_the_doosan_side_is_the_real_study_s_res_const():
    windows = {"reset_s": 1.0, "release_ms": 300.0, "pre_onset_ms": 50.0}
    d = realism.doosan_cell(str(_real_path()), None, 0, realism.MARGIN_S, realism.MIN_S, windows)
    p = d["operating_point"]
    assert (p["DFn"], p["events"], p["cf_ms"]) == (14, 217, 20.0)
    assert p["FA_per_hour"] == pytest.approx(3.41, abs=0.01)
    q = d["statistics"]["q99.9"]
    assert 6.0 < min(q) and max(q) < 16.0  # the 6.5-15.5 on the six joints
