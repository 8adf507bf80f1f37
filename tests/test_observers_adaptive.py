"""The adaptive detectors of `observers.adaptive` on Pinocchio's sample manipulator (no simulator involved).

The arm follows smooth joint trajectories; tau_J is computed from the true
inverse dynamics with Pinocchio's RNEA plus a model error the detector does
not know (an offset and its slow drift), and, where a test says so, minus a
constant external torque. The physics each test checks:

- the compensation absorbs a drift (next to no alarm in free motion where
  the plain momentum observer alarms all the time);
- it does **not** learn a collision away: a 2 s constant external torque is
  detected at its onset and the alarm holds until the torque ends;
- the RLS recovers a known offset (an independent least-squares value);
- the bias Kalman filter's free-mode bias converges to a constant model error.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from learned import TorqueEstimator
from observers import AdaptiveResidualDetector, BiasKalmanDetector, MomentumObserverDetector, _kernels
from observers.adaptive import _RigidColumns
from observers.features import SampleFeatures
from vsadyn import ConfigError, DimensionError, Recording, check_detector

FS = 1000.0
NOISE = 0.05  # joint-torque noise [N m]


def arm() -> pin.Model:
    return pin.buildSampleModelManipulator()


def run(model: pin.Model, seconds: float, seed: int, offset=None, drift_per_s=0.0, payload_kg=0.0,
        tau_ext=None, ext_window=None) -> Recording:
    """A smooth motion; tau_J = RNEA(q, q', q'') + payload gravity + offset(t) - tau_ext (model error and contact)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    t = np.arange(n) / FS
    nv = model.nv
    amp = rng.uniform(0.2, 0.6, nv)
    w = rng.uniform(0.3, 0.8, nv)
    ph = rng.uniform(0, 2 * np.pi, nv)
    q = amp * np.sin(w * t[:, None] + ph)
    dq = amp * w * np.cos(w * t[:, None] + ph)
    ddq = -amp * w ** 2 * np.sin(w * t[:, None] + ph)
    data = model.createData()
    heavy = model.copy()
    if payload_kg:
        last = heavy.inertias[nv]
        heavy.inertias[nv] = last + pin.Inertia(payload_kg, np.array([0.0, 0.0, 0.05]), np.eye(3) * 1e-5)
    hdata = heavy.createData()
    tau = np.empty((n, nv))
    for k in range(n):
        tau[k] = pin.rnea(heavy, hdata, q[k], dq[k], ddq[k])
    if offset is not None:
        tau += np.asarray(offset) + drift_per_s * t[:, None]
    label = np.zeros(n, dtype=np.int8)
    if tau_ext is not None:
        a, b = (int(x * FS) for x in ext_window)
        tau[a:b] -= tau_ext
        label[a:b] = 1
    del data
    noise = np.random.default_rng(seed + 1).normal(0.0, NOISE, (n, nv))
    return Recording(t=t, q=q, dq=dq, tau_J=tau + noise, ddq_ref=ddq, label=label, fs=FS)


@pytest.fixture(scope="module")
def data():
    model = arm()
    calib = run(model, 20.0, seed=1)
    # operation: an offset and its drift that the calibration never saw
    drift = run(model, 20.0, seed=2, offset=np.full(model.nv, 0.05), drift_per_s=0.002)
    ext = np.zeros(model.nv)
    ext[1] = 3.0
    hit = run(model, 12.0, seed=3, offset=np.full(model.nv, 0.05), drift_per_s=0.002, tau_ext=ext,
              ext_window=(6.0, 8.0))
    return {"model": model, "calib": calib, "drift": drift, "hit": hit}


def adaptive(model, adapt=("offset",), **kw):
    """A short memory (2 s) so that the tests' drift settles within seconds (the studies use 20 s)."""
    return AdaptiveResidualDetector(model, adapt=adapt, time_constant_s=2.0, **kw)


def test_compensation_absorbs_a_drift(data):
    plain = MomentumObserverDetector(data["model"], threshold="constant").fit([data["calib"]])
    det = adaptive(data["model"], threshold="constant").fit([data["calib"]])
    settle = int(6.0 * FS)  # frozen for max_freeze_s = 3 s at the start, then a few RLS memories (2 s)
    assert plain.predict(data["drift"])[settle:].mean() > 0.9  # the fixed model alarms nearly all the time
    assert det.predict(data["drift"])[settle:].mean() < 0.05  # the envelope of 20 s of calibration, margin 1
    e = det.compensated_residual(data["drift"])[settle:]
    assert np.sqrt(np.mean(e ** 2)) < 0.2 * np.sqrt(np.mean(plain.residual(data["drift"])[settle:] ** 2))


@pytest.mark.parametrize("make", [
    lambda m: adaptive(m, threshold="constant"),
    lambda m: adaptive(m, threshold="dynamic"),
    lambda m: BiasKalmanDetector(m, threshold="constant", q_b=6e-5),
], ids=["adaptive-constant", "adaptive-dynamic", "bias-kalman"])
def test_a_held_contact_is_not_learned_away(data, make):
    """A 2 s constant external torque: detected at its onset, the alarm not cleared before it ends."""
    det = make(data["model"]).fit([data["calib"]])
    dec = det.predict(data["hit"])
    a, b = int(6.0 * FS), int(8.0 * FS)
    onset = a + np.argmax(dec[a:b])
    assert dec[a:b].any() and onset - a <= 30, f"detected {onset - a} samples after the onset"
    assert dec[onset:b].all(), f"the alarm dropped {np.count_nonzero(~dec[onset:b])} times during the contact"


def test_rls_recovers_a_known_offset():
    """An offset step of 0.2 N m on every joint at rest: the compensation converges to it (nothing else moves)."""
    model = arm()
    q0 = np.full(model.nv, 0.3)
    n = int(10 * FS)
    g = pin.computeGeneralizedGravity(model, model.createData(), q0)
    rng = np.random.default_rng(0)
    calib = Recording(t=np.arange(n) / FS, q=np.tile(q0, (n, 1)), dq=np.zeros((n, model.nv)),
                      tau_J=g + rng.normal(0, 0.01, (n, model.nv)), ddq_ref=np.zeros((n, model.nv)), fs=FS)
    det = AdaptiveResidualDetector(model, adapt=("offset",), threshold="constant", time_constant_s=1.0,
                                   features=("1",)).fit([calib])
    shifted = Recording(t=calib.t, q=calib.q, dq=calib.dq, tau_J=calib.tau_J + 0.2, ddq_ref=calib.ddq_ref, fs=FS)
    e = det.compensated_residual(shifted)
    # the residual of the shifted data is 0.2 (observer response) minus the adapted offset: it returns to zero
    assert abs(e[-1000:].mean()) < 0.01
    assert det.theta0_.shape == (model.nv, 1)


def test_bias_kalman_free_mode_absorbs_a_constant_error(data):
    det = BiasKalmanDetector(data["model"], threshold="constant", q_b=6e-5).fit([data["calib"]])
    rec = data["calib"]
    shifted = Recording(t=rec.t, q=rec.q, dq=rec.dq, tau_J=rec.tau_J + 0.5, ddq_ref=rec.ddq_ref, fs=FS)
    d = det.residual(shifted)
    assert np.abs(d[-2000:]).max() < 0.1 * 0.5 + np.abs(det.residual(rec)[-2000:]).max()


@pytest.mark.parametrize("make", [
    lambda m: adaptive(m, adapt=("offset", "coulomb", "viscous", "payload")),
    lambda m: adaptive(m, adapt=("offset", "spring", "rigid")),
    lambda m: BiasKalmanDetector(m),
], ids=["adaptive", "adaptive-rigid", "bias-kalman"])
def test_conformance_on_a_plain_pinocchio_model(data, make):
    det = make(data["model"])
    rep = check_detector(det, [data["calib"].slice(0, 6000)],
                         [data["hit"].slice(5000, 9000), data["drift"].slice(0, 3000)])
    assert set(rep.values()) == {"passed"}
    if isinstance(det, AdaptiveResidualDetector) and "payload" in det.adapt:  # each payload column moves a joint
        assert det.fit([data["calib"].slice(0, 6000)]).terms_ == ("offset", "coulomb", "viscous") + ("payload",) * 4


def test_rigid_columns_are_the_inverse_dynamics_regressor(data):
    """The 'rigid' columns times the model's own parameters give its inverse dynamics at each interval's midpoint."""
    from observers.adaptive import _RigidColumns
    from observers.dynamics import as_arm_model

    model = data["model"]
    rec = data["calib"].slice(0, 400)
    cols = _RigidColumns(as_arm_model(model)).batch(rec.q, rec.dq, FS)
    pi = np.concatenate([model.inertias[j + 1].toDynamicParameters() for j in range(model.nv)])
    data_ = model.createData()
    k = 200
    qm, dqm = 0.5 * (rec.q[k - 1] + rec.q[k]), 0.5 * (rec.dq[k - 1] + rec.dq[k])
    tau = pin.rnea(model, data_, qm, dqm, (rec.dq[k] - rec.dq[k - 1]) * FS)
    np.testing.assert_allclose(cols[k] @ pi, tau, rtol=1e-9, atol=1e-9)
    assert not cols[0].any()  # the first sample's input is zero, as the observer's


def test_bad_parameters_raise(data):
    m = data["model"]
    cal = [data["calib"].slice(0, 3000)]
    with pytest.raises(ConfigError, match="adapt"):
        AdaptiveResidualDetector(m, adapt=("wobble",)).fit(cal)
    with pytest.raises(ConfigError, match="threshold"):
        AdaptiveResidualDetector(m, threshold="magic").fit(cal)
    with pytest.raises(ConfigError, match="features"):
        AdaptiveResidualDetector(m, features=("dq",)).fit(cal)
    with pytest.raises(ConfigError, match="time_constant_s"):
        AdaptiveResidualDetector(m, time_constant_s=0.0).fit(cal)
    with pytest.raises(ConfigError, match="payload"):
        AdaptiveResidualDetector("tau_J", adapt=("payload",)).fit(cal)
    with pytest.raises(ConfigError, match="overlap"):
        AdaptiveResidualDetector(m, adapt=("gravity", "rigid")).fit(cal)
    with pytest.raises(ConfigError, match="correction"):
        AdaptiveResidualDetector("tau_J", adapt=()).fit(cal)


@pytest.mark.parametrize("make", [
    lambda m: MomentumObserverDetector(m, threshold="constant"),
    lambda m: adaptive(m, adapt=("offset", "coulomb", "viscous", "gravity"), threshold="dynamic"),
    lambda m: BiasKalmanDetector(m, threshold="constant", q_b=6e-5),
], ids=["mob", "adaptive", "bias-kalman"])
def test_batch_skips_dropped_samples_as_the_stream_does(data, make):
    """Dropped samples (valid False, values held): the batch decisions equal the stream's, sample for sample."""
    det = make(data["model"]).fit([data["calib"]])
    rec = data["hit"].slice(4000, 9000)
    valid = np.ones(rec.n_samples, dtype=bool)
    valid[[100, 101, 102, 2050, 3999]] = False
    held = Recording(t=rec.t.copy(), q=rec.q.copy(), dq=rec.dq.copy(), tau_J=rec.tau_J.copy(),
                     ddq_ref=rec.ddq_ref.copy(), label=rec.label.copy(), valid=valid, fs=FS)
    for k in np.flatnonzero(~valid):  # a dropped sample repeats the last received values
        for name in ("q", "dq", "tau_J", "ddq_ref"):
            getattr(held, name)[k] = getattr(held, name)[k - 1]
    batch = det.predict(held)
    assert batch[2000:2100].any() or batch[2100:].any()  # the contact (at 2 s into the slice) is seen
    np.testing.assert_array_equal(batch, det.predict_stream(held))


def test_warm_up_learns_a_power_up_offset_faster(data):
    """With warmup_s, the offset present from the first sample is learned in the first second, not after a freeze."""
    rec = data["drift"]
    cold = adaptive(data["model"], threshold="constant").fit([data["calib"]])
    warm = adaptive(data["model"], threshold="constant", warmup_s=1.0).fit([data["calib"]])
    part = slice(int(1.5 * FS), int(4.0 * FS))
    assert cold.predict(rec)[part].mean() > 0.95 and warm.predict(rec)[part].mean() < 0.85
    assert check_detector(adaptive(data["model"], warmup_s=0.5), [data["calib"].slice(0, 6000)],
                          [data["hit"].slice(5000, 9000)])["stream"] == "passed"


# ------------------------------------------------------------------ the stream's compiled step


class _OffsetCorrection:
    """A correction of the caller's own, stepped in Python: a constant per joint (``bad``: a prediction of the
    wrong length)."""

    def __init__(self, bad: bool = False) -> None:
        self.bad = bad
        self.fault = False

    def fit(self, recordings, targets):
        self.c_ = np.mean(np.concatenate(targets), axis=0)
        return self

    def predict(self, rec):
        return np.tile(self.c_, (rec.n_samples, 1))

    def stream(self):
        return self

    def step(self, sample):
        return tuple(self.c_.tolist()) + ((0.0,) if self.bad else ())


def _reference_stream(det: AdaptiveResidualDetector, samples) -> tuple[np.ndarray, np.ndarray]:
    """Decisions and scores of a straightforward stream: the threshold's signals (`SampleFeatures`), then the
    model columns, the source, the correction (its own stream) and `_kernels.adaptive_run` on the one row, each
    a call of its own, in the order in which a dropped sample leaves their states."""
    nj = det.source_.nj
    feats = SampleFeatures(det.threshold_features, nj, det.fs_, det.source_.torque_signal, need_dq=True,
                           need_tau=det._needs_tau())
    src = det.source_.stream()
    corr = det.correction_.stream() if det.correction_ is not None else None
    theta, P, psif, counters = det._state()
    codes = np.array([_kernels.TERM_CODES[t] for t in det.terms_], dtype=np.int64)
    prev = None
    dec, last = False, np.nan
    out_d, out_s = [], []
    for s in samples:
        sig = feats.read(s) if s.valid else None
        G, pending = np.zeros((1, nj, 1)), None
        if sig is not None and det._payload is not None:
            q = feats.value(s, "q")
            if q is None:
                sig = None
            elif isinstance(det._payload, _RigidColumns):
                dt = 1.0 / det.fs_ if prev is None else s.t - prev[2]
                pending = (np.array(q), sig[0].copy(), s.t)
                G = det._payload.step(prev, np.array(q), sig[0], dt)[None]
            else:
                G = det._payload.one(np.array(q))[None]
        r = src.step(s) if sig is not None else None
        c = corr.step(s) if r is not None and corr is not None else None
        if r is not None and (corr is None or (c is not None and not getattr(corr, "fault", False))):
            dq, ddq, tau, _ = sig
            rr = np.asarray(r, dtype=np.float64) - (np.asarray(c, dtype=np.float64) if corr is not None else 0.0)
            score, e = np.empty(1), np.empty((1, nj))
            _kernels.adaptive_run(rr[None], dq[None], ddq[None], tau[None], G, det._feat, det._coef, det.v_rev_,
                                  det.tau_scale_, codes, det._term_col, det.source_.a_f, det._lam, det.p0_,
                                  det._hold_n, det._max_freeze_n, det._warm_n, theta, P, psif, counters,
                                  len(det.terms_) > 0, score, e)
            feats.commit()
            prev = pending if pending is not None else prev
            last = float(score[0])
            dec = last > 1.0
        out_d.append(dec)
        out_s.append(last)
    return np.array(out_d), np.array(out_s)


def _with_bad_samples(rec: Recording) -> list:
    """The recording's samples with some dropped or damaged: each kind of bad input the step meets."""
    samples = list(rec.samples())
    nan = np.full(rec.n_joints, np.nan)
    bad = {
        30: lambda x: dataclasses.replace(x, valid=False),
        31: lambda x: dataclasses.replace(x, dq=nan),
        200: lambda x: dataclasses.replace(x, ddq_ref=nan, dq_ref=nan),  # a reference: the source still could
        201: lambda x: dataclasses.replace(x, q=np.zeros(rec.n_joints + 1)),
        420: lambda x: dataclasses.replace(x, tau_J=None),
        700: lambda x: dataclasses.replace(x, dq_ref=nan),  # read by the estimator only (if at all)
        701: lambda x: dataclasses.replace(x, ddq_ref=None),  # the difference of dq_ref instead, if it has one
        702: lambda x: dataclasses.replace(x, q=[float(v) for v in x.q]),  # a list: converted
        703: lambda x: dataclasses.replace(x, dq=np.repeat(x.dq, 2)[::2]),  # a strided view
    }
    for k, f in bad.items():
        samples[k] = f(samples[k])
    assert not samples[703].dq.flags.c_contiguous
    return samples


def _small_estimator(channels=("q", "dq", "dq_ref", "ddq_ref")) -> TorqueEstimator:
    return TorqueEstimator(channels=channels, n_points=3, spacing=4, hidden=(8,), epochs=1, threads=1, seed=0,
                           max_train_samples=3000)


@pytest.mark.parametrize("make, refs", [
    (lambda m: AdaptiveResidualDetector(m, correction=_small_estimator(), time_constant_s=2.0,
                                        adapt=("offset", "coulomb", "viscous", "spring", "gravity")), False),
    (lambda m: AdaptiveResidualDetector("tau_J", correction=_small_estimator(), adapt=(), kind="learned"), False),
    (lambda m: AdaptiveResidualDetector("tau_J", correction=_small_estimator(("q", "dq", "dq_ref")),
                                        adapt=("offset", "coulomb"), time_constant_s=2.0), True),
    (lambda m: AdaptiveResidualDetector(m, correction=_OffsetCorrection(), adapt=("offset", "rigid"),
                                        time_constant_s=2.0), False),
    (lambda m: AdaptiveResidualDetector("tau_J", correction=_OffsetCorrection(), adapt=("offset",)), True),
    (lambda m: adaptive(m, adapt=("offset", "payload"), threshold="constant"), True),
], ids=["PI-Hybrid", "FM-Net", "FM-Net-adapting", "rigid+object", "signal+object", "no-correction"])
def test_stream_equals_a_straightforward_reference(data, make, refs):
    """The stream's compiled step (one call for a measured residual, two around a model's) equals a reference
    made of the parts one call each, decision and score bit for bit, through every kind of bad sample; ``refs``:
    the recordings carry ``dq_ref`` and no ``ddq_ref`` (the threshold differences ``dq_ref``)."""
    def prep(rec: Recording) -> Recording:
        kw = {f.name: getattr(rec, f.name) for f in dataclasses.fields(rec)}
        if refs:
            kw["dq_ref"], kw["ddq_ref"] = rec.dq, None
        else:
            kw["dq_ref"] = rec.dq + 0.01
        return Recording(**kw)

    det = make(data["model"]).fit([prep(data["calib"].slice(0, 6000))])
    rec = prep(data["hit"].slice(5000, 6500))
    samples = _with_bad_samples(rec)
    ref_d, ref_s = _reference_stream(det, samples)
    st = det.stream()
    got_d, got_s = [], []
    for x in samples:
        got_d.append(st.step(x))
        got_s.append(st.last_score())
    got_s = np.array(got_s)
    assert np.array_equal(np.array(got_d), ref_d)
    assert np.array_equal(got_s.view(np.uint64), ref_s.view(np.uint64))
    assert np.isfinite(got_s[1:]).all() and np.unique(got_s).size > 1000 and st.n_dropped >= 4
    if not refs and "rigid" not in det.adapt:  # the batch agrees on the good samples before the first bad one (the
        np.testing.assert_array_equal(det.score(rec.slice(0, 30)), got_s[:30])  # rigid columns' stream divides
        # by the time stamps' own interval, the batch by the rate: their last bits differ)


def test_a_bad_correction_raises_a_dimension_error(data):
    det = AdaptiveResidualDetector("tau_J", correction=_OffsetCorrection(bad=True), adapt=()).fit(
        [data["calib"].slice(0, 3000)])
    with pytest.raises(DimensionError, match=r"correction's prediction: expected 6 values \(one per joint\), got 7"):
        det.stream().step(data["hit"].sample(0))
