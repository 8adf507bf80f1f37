"""An adaptive residual detector: it follows what the identified model misses, against a threshold of the state.

**`AdaptiveResidualDetector`** follows the protocol of `vsadyn.detector`: a
residual ``r`` (`observers.sources`: the momentum observer's external torque
estimate with the identified model, the residual of a robot's identified
torque map, or the measured torque itself for a model-free estimator),
optionally minus a learned **correction** (a causal predictor of ``r`` from
the state history, trained on free motion; `learned.TorqueEstimator`), minus
an **online compensation** of slowly varying model errors::

    e_j = r_j - c_j(state history) - theta_j . psi_j

per joint ``j``, with regressors ``psi_j`` chosen from ``"offset"`` (1: a
torque or current offset drift), ``"coulomb"`` (``tanh(q'_j / v_rev,j)``: a
friction level drift), ``"viscous"`` (``q'_j``), ``"spring"`` (``tau_j^3 /
tau_scale,j^2``: a spring that hardens or softens, read through a linear
one), ``"payload"`` (the gravity columns of a payload on the last link, ``d
g(q) / d (m, m c)``, from Pinocchio's joint-torque regressor) and
``"gravity"`` (those columns for every link: payload, gravity errors of the
identification, position-dependent torques such as a cable's, to first
order) and ``"rigid"`` (every link's ten inertial parameters through the
whole rigid-body dynamics, ``Y(q, q', q'') pi`` with the regressor evaluated
at the midpoint of each sample interval and ``q''`` the difference of ``q'``:
the momentum observer's own discrete input for a unit parameter, so that
after its filter the column is what that parameter's error does to the
residual; a payload's inertia included); the last three need a model source
and one of them is used. For the momentum
observer the regressors pass through the observer's own first-order filter,
so ``theta . psi`` is exactly what a model error ``theta . psi`` does to the
residual. ``theta`` is estimated by recursive least squares with exponential
forgetting (memory ``time_constant_s``) and starts every recording from the
least-squares fit on the calibration free motion.

**It does not learn a collision away.** The update runs only while no alarm
is raised and ``hold_s`` has passed since the last one; during an alarm and
its hold the parameters are frozen. A frozen stretch longer than
``max_freeze_s`` (alarms that flicker count as one stretch) is taken as a
change of the robot (a payload picked up, a drift that outran the threshold)
and adaptation resumes inside it until a quiet ``hold_s``; a contact pressed
longer than ``max_freeze_s`` is absorbed, by design (state it with the
results). Each recording (each stream) starts from the calibration's
parameters. With ``warmup_s > 0`` it starts with the uncertainty of that
much data and adapts freely for that long (the power-up offsets of a
session); off by default: on the ideal simulated arm one second of free
adaptation over-fits the regressors and cost 10 of 166 level-4 collisions. `tests/test_observers_adaptive.py` checks that a 2 s constant
external torque is detected at its onset and held until it ends.

**Thresholds that follow the state** (``threshold="dynamic"``, the words of
every detector here, `observers.THRESHOLDS`): ``eps_j = sum_f c_jf
phi_f,j`` with non-negative coefficients tuned by the CasADi linear
programme of `observers.thresholds` on the compensated calibration residual,
to the share of false-positive samples ``fp_share``, times
``threshold_margin``; features (`observers.features`) from ``"1"``, ``"dq"``
(``|q'|``), ``"ddq_ref"`` (``|q''_ref|``), ``"tau"`` (the measured torque's
magnitude) and ``"reversal"`` (``exp(-|q'| / v_rev)``, large where the
velocity changes sign and friction switches). ``v_rev`` per joint is 5 % of
the 90 % quantile of ``|q'|`` in the calibration data (the robot's own scale;
pass ``v_rev`` to fix it). ``threshold="constant"`` is the envelope.

It is causal: batch and stream run the same compiled recursion
(`observers._kernels`) and give the same decisions bit for bit. A stream
step is one compiled call where the residual is a measured signal and the
correction a `learned.TorqueEstimator` or none (FM-Net: the estimator's
network runs inside it), two around a model's residual or a correction
object in Python (PI-Hybrid: the momentum observer and the model columns);
see `AdaptiveStream`. The stream
treats a dropped or non-finite sample as every observer here does: ``fault``,
the state held, the previous decision returned; the batch skips the
recording's dropped samples (``Recording.valid``) the same way
(`observers.recursion`). `observers.BiasKalmanDetector` is the textbook
variant of the same idea, a Kalman filter with a bias state.

**Files.** It saves a fitted detector as JSON (`vsadyn.detector_io`, format
``observers.AdaptiveResidualDetector``, version 2): the constructor's
parameters (the source as its model, torque map or signal name) and the
learned attributes (the calibration fit ``theta0_``, ``p0_``, the velocity
and torque scales, the regressors in use, the threshold's coefficients); the
observer, the regressor columns and the streams are rebuilt from them, bit
for bit. A learned correction (`learned.TorqueEstimator`) is written next to
the JSON file as its own checkpoint: ``save("det.json")`` writes
``det.estimator.pt`` too and records its file name, format and SHA-256 in
``det.json`` under ``"correction_file"``; `load` refuses a missing or
altered estimator file. A version-1 file is read through ``FORMAT_HISTORY``:
its ``budget``, ``margin``, ``margin_s`` and ``min_s`` are ``fp_share``,
``threshold_margin``, ``free_margin_s`` and ``free_min_s``, and its
``threshold="state"`` is ``"dynamic"``.
"""

from __future__ import annotations

import copy
import math
import operator
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from vsadyn.detector import StreamingDetector, as_recording_list, require_signals
from vsadyn.detector_io import Renamed, file_sha256, resolve_format
from vsadyn.errors import CheckpointError, ConfigError, DimensionError, TrainingDataError
from vsadyn.model import TorqueMap
from vsadyn.recording import Recording, Sample

from . import _kernels
from .base import _SAMPLE_JOINT_FIELDS
from .features import STATE_FEATURES, check_features, feature_values, state_signals, tune_threshold, velocity_scale
from .recursion import _RecursionDetector, check_time, free_parts
from .sources import _SignalSource, make_source
from .thresholds import THRESHOLDS

__all__ = ["AdaptiveResidualDetector", "AdaptiveStream", "ADAPT_TERMS", "STATE_FEATURES", "THRESHOLDS"]

#: the compensation's regressors
ADAPT_TERMS = ("offset", "coulomb", "viscous", "spring", "payload", "gravity", "rigid")
_MODEL_TERMS = ("payload", "gravity", "rigid")
P_CAP = _kernels.P_CAP


# ----------------------------------------------------------- model regressors
class _GravityColumns:
    """Gravity columns ``d g / d (m, m c_x, m c_y, m c_z)`` of the last link (``every=False``) or of every link.

    Shape (nj, 4) or (nj, 4 nj), from Pinocchio's joint-torque regressor at zero velocity and acceleration.
    """

    def __init__(self, model: Any, every: bool) -> None:
        self.model = model.pin_model
        self.data = self.model.createData()
        self.nv = self.model.nv
        self.zero = np.zeros(self.nv)
        links = range(self.nv) if every else [self.nv - 1]
        self.cols = np.array([10 * j + c for j in links for c in range(4)])
        self.width = self.cols.size

    def one(self, q: np.ndarray) -> np.ndarray:
        Y = pin.computeJointTorqueRegressor(self.model, self.data, q, self.zero, self.zero)
        return Y.take(self.cols, axis=1)  # a copy; several times cheaper than Y[:, cols] on a small matrix

    def batch(self, q: np.ndarray) -> np.ndarray:
        out = np.empty((q.shape[0], self.nv, self.width))
        for k in range(q.shape[0]):
            out[k] = self.one(q[k])
        return out


class _RigidColumns:
    """Every link's inertial-parameter columns of the observer's discrete input, ``Y(q_mid, q'_mid, dq' fs)``.

    ``batch(q, dq, fs)`` gives shape (N, nj, 10 nj) (the first sample's row is zero, as the observer's input);
    `step` the row of one sample from the previous one (state in ``prev``).
    """

    def __init__(self, model: Any) -> None:
        self.model = model.pin_model
        self.data = self.model.createData()
        self.nv = self.model.nv
        self.width = 10 * self.nv

    def _row(self, q0, dq0, q1, dq1, inv_dt) -> np.ndarray:
        Y = pin.computeJointTorqueRegressor(self.model, self.data, 0.5 * (q0 + q1), 0.5 * (dq0 + dq1),
                                            (dq1 - dq0) * inv_dt)
        return np.array(Y)

    def batch(self, q: np.ndarray, dq: np.ndarray, fs: float) -> np.ndarray:
        out = np.zeros((q.shape[0], self.nv, self.width))
        for k in range(1, q.shape[0]):
            out[k] = self._row(q[k - 1], dq[k - 1], q[k], dq[k], fs)
        return out

    def step(self, prev: tuple | None, q: np.ndarray, dq: np.ndarray, dt: float) -> np.ndarray:
        if prev is None:
            return np.zeros((self.nv, self.width))
        return self._row(prev[0], prev[1], q, dq, 1.0 / dt)


def _model_columns(adapt: Sequence[str], model: Any) -> "_GravityColumns | _RigidColumns | None":
    """The model's regressor columns that the adaptation terms ``adapt`` need (None: no model term)."""
    grav = set(_MODEL_TERMS) & set(adapt)
    if "rigid" in grav:
        return _RigidColumns(model)
    return _GravityColumns(model, every="gravity" in grav) if grav else None


class _ColumnStep:
    """One sample's model columns for the stream's compiled step, shape (nj, width), with the rigid columns' history.

    `columns` stages the sample's ``(q, q', t)``; `commit` (once the whole step has succeeded) keeps it.
    """

    def __init__(self, payload: "_GravityColumns | _RigidColumns", nj: int, fs: float) -> None:
        self.payload = payload
        self.rigid = isinstance(payload, _RigidColumns)
        self.nj = nj
        self.fs = fs
        self.prev_qdq: tuple | None = None
        self._pending: tuple | None = None

    def index(self, c: int) -> int:
        """Where column ``c`` of the batch's columns is in those of `columns`."""
        return c if self.rigid else int(self.payload.cols[c])

    def columns(self, q: np.ndarray, dq: np.ndarray, t: float) -> np.ndarray | None:
        """The columns at a sample of finite ``q`` and ``q'`` (nj float64 values each), shape (nj, width); None
        where the interval since the last committed sample is not positive (the rigid columns difference
        ``q'``). The gravity columns come as the whole joint-torque regressor (see `index`): taking them would
        copy it."""
        if not self.rigid:
            g = self.payload
            return pin.computeJointTorqueRegressor(g.model, g.data, q, g.zero, g.zero)
        dt = 1.0 / self.fs if self.prev_qdq is None else t - self.prev_qdq[2]
        if not dt > 0:
            return None
        G = self.payload.step(self.prev_qdq, q, dq, dt)
        # copies: the caller may reuse its arrays
        self._pending = (np.array(q, dtype=np.float64), np.array(dq, dtype=np.float64), t)
        return G

    def commit(self) -> None:
        """Keep this sample's ``(q, q', t)`` (call once the whole step has succeeded)."""
        if self._pending is not None:
            self.prev_qdq = self._pending


# -------------------------------------------------------------------- detector
class AdaptiveResidualDetector(_RecursionDetector):
    """Residual - learned correction - online compensation, against a state-dependent threshold.

    Parameters
    ----------
    source : vsadyn.ArmModel, pinocchio.Model, vsadyn.TorqueMap or str
        A model: the link-side momentum observer with it (``gains``,
        ``reported_stiffness``, ``friction``); a torque map: its residual
        (`observers.TorqueMapResidual`); a signal name (e.g. ``"tau_J"``): the
        measured torque itself (model-free: give a ``correction``).
    correction : object, optional
        A causal predictor of the residual from the state history with
        ``fit(recordings, targets)``, ``predict(recording) -> (N, nj)`` and
        ``stream()`` whose ``step(sample)`` returns nj floats or None for a
        dropped sample (`learned.TorqueEstimator`). Fitted on the first
        ``1 - holdout`` of each collision-free training stretch; the
        threshold is then tuned on the rest (out of sample).
    adapt : sequence of str
        Regressors of the online compensation (`ADAPT_TERMS`); empty: none.
    threshold : {"dynamic", "constant"}
        The CasADi-tuned threshold of the state (`observers.DynamicThreshold`) or the constant envelope.
    features : sequence of str
        Features of the dynamic threshold (`observers.features.STATE_FEATURES`).
    fp_share : float in [0, 1)
        Share of false-positive samples: the share of calibration samples allowed over the dynamic threshold.
    threshold_margin : float
        The threshold's multiplier after tuning (the ``margin`` of `observers.ConstantThreshold` and
        `observers.DynamicThreshold`).
    time_constant_s : float
        Memory of the recursive least squares [s] (forgetting ``exp(-dt / T)``).
    hold_s, max_freeze_s : float
        Adaptation waits ``hold_s`` after an alarm; resumes within an alarm
        longer than ``max_freeze_s`` [s].
    warmup_s : float
        Free adaptation at the start of each recording, from a prior worth
        this much data [s] (0, the default: the prior is worth ``time_constant_s``, no warm-up).
    v_rev : float or array_like, optional
        Velocity scale of the friction reversal [rad/s] (default from data).
    gains, reported_stiffness, friction
        The momentum observer's (model sources only).
    holdout : float in (0, 1)
        Share of each training stretch kept out of the correction's fit.
    free_margin_s, free_min_s : float
        Collision-free stretches of labelled training recordings keep
        ``free_margin_s`` [s] from every event and last at least ``free_min_s`` [s].
    kind : str
        ``"model-based"``, ``"learned"`` or ``"hybrid"`` (what the study reports).

    Attributes
    ----------
    theta0_ : ndarray, shape (nj, p)
        Compensation parameters fitted on the calibration data (every recording starts there).
    threshold_ : ConstantThreshold or DynamicThreshold
    v_rev_ : ndarray, shape (nj,)
    terms_ : tuple of str
        The regressors in use (gravity columns that are zero on this robot are dropped).
    tau_scale_ : ndarray, shape (nj,)
        RMS of the measured torque on the calibration data (the spring term's scale).
    fs_ : float
    """

    FORMAT = "observers.AdaptiveResidualDetector"
    FORMAT_VERSION = 2
    #: how version 1 named the parameters and the threshold's words
    FORMAT_HISTORY = {1: Renamed(params={"budget": "fp_share", "margin": "threshold_margin",
                                         "margin_s": "free_margin_s", "min_s": "free_min_s"},
                                 values={"threshold": {"state": "dynamic"}})}
    _SAVED = ("fs_", "v_rev_", "tau_scale_", "terms_", "_term_col", "theta0_", "p0_", "threshold_", "_feat", "_coef",
              "n_free_samples_", "_lam", "_hold_n", "_max_freeze_n", "_warm_n")

    def __init__(self, source: Any, correction: Any = None, adapt: Sequence[str] = ("offset", "coulomb", "viscous"),
                 threshold: str = "dynamic", features: Sequence[str] = STATE_FEATURES, fp_share: float = 1e-4,
                 threshold_margin: float = 1.0, time_constant_s: float = 20.0, hold_s: float = 1.0,
                 max_freeze_s: float = 3.0, warmup_s: float = 0.0, v_rev: Any = None, gains: Any = 50.0,
                 reported_stiffness: Any = None, friction: bool = True, holdout: float = 0.3,
                 free_margin_s: float = 0.5, free_min_s: float = 2.0, kind: str = "model-based") -> None:
        self.source = source
        self.correction = correction
        self.adapt = tuple(adapt)
        self.threshold = threshold
        self.features = tuple(features)
        self.fp_share = fp_share
        self.threshold_margin = threshold_margin
        self.time_constant_s = time_constant_s
        self.hold_s = hold_s
        self.max_freeze_s = max_freeze_s
        self.warmup_s = warmup_s
        self.v_rev = v_rev
        self.gains = gains
        self.reported_stiffness = reported_stiffness
        self.friction = friction
        self.holdout = holdout
        self.free_margin_s = free_margin_s
        self.free_min_s = free_min_s
        self.kind = kind

    # ---------------------------------------------------------------- checks
    def _check_params(self) -> None:
        if self.threshold not in THRESHOLDS:
            raise ConfigError(f"threshold: expected one of {THRESHOLDS}, got {self.threshold!r}")
        check_features(self.features)
        bad = [t for t in self.adapt if t not in ADAPT_TERMS]
        if bad or len(set(self.adapt)) != len(self.adapt):
            raise ConfigError(f"adapt: expected distinct terms from {list(ADAPT_TERMS)}, got {list(self.adapt)}")
        model_terms = [t for t in self.adapt if t in _MODEL_TERMS]
        if model_terms and isinstance(self.source, (str, TorqueMap)):
            raise ConfigError(f"adapt: {model_terms} need a dynamic model as the source (its regressor); a torque "
                              "map or a measured signal has none")
        if len(model_terms) > 1:
            raise ConfigError(f"adapt: {model_terms} overlap ('rigid' holds 'gravity', which holds 'payload'); "
                              "give one of them")
        check_time("time_constant_s", self.time_constant_s, allow_zero=False)
        check_time("hold_s", self.hold_s)
        check_time("max_freeze_s", self.max_freeze_s)
        check_time("warmup_s", self.warmup_s)
        if not (0.0 < float(self.holdout) < 1.0):
            raise ConfigError(f"holdout: expected a share in (0, 1), got {self.holdout!r}")
        if self.kind not in ("model-based", "learned", "hybrid"):
            raise ConfigError(f"kind: expected 'model-based', 'learned' or 'hybrid', got {self.kind!r}")
        if isinstance(self.source, str) and self.correction is None and not self.adapt:
            raise ConfigError("source: a measured signal as the residual needs a correction (a learned estimator) "
                              "or an adaptation; alone it would threshold the raw torque")

    def _check_rec(self, rec: Recording) -> None:
        if not isinstance(rec, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
        if rec.n_joints != self.source_.nj:
            raise DimensionError(f"recording {rec.meta.get('name', '?')!r}: expected {self.source_.nj} joints, "
                                 f"got {rec.n_joints}")
        require_signals(rec, ("dq",) + tuple(self.source_.needed), type(self).__name__)
        if "tau" in self.threshold_features:
            require_signals(rec, (self.source_.torque_signal,), type(self).__name__)

    # ----------------------------------------------------------------- inputs
    def _inputs(self, rec: Recording, r: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """``(r, dq, ddq, tau, G)`` of the kernel for a whole recording (``r`` after the correction)."""
        src = self.source_
        if r is None:
            r = src.residual(rec)
            if self.correction_ is not None:
                r = r - self.correction_.predict(rec)
        dq, ddq, tau = state_signals(rec, self.threshold_features, src.torque_signal, need_tau=self._needs_tau())
        if isinstance(self._payload, _RigidColumns):
            G = self._payload.batch(rec.q, rec.dq, rec.fs)
        elif self._payload is not None:
            G = self._payload.batch(rec.q)
        else:
            G = np.zeros((rec.n_samples, src.nj, 1))
        return np.ascontiguousarray(r, dtype=np.float64), dq, ddq, tau, G

    def _needs_tau(self) -> bool:
        return "tau" in self.threshold_features or "spring" in self.adapt

    def _regressors(self, dq: np.ndarray, G: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The filtered regressors psi_f per sample, shape (N, nj, p) (NumPy, for the calibration fit)."""
        cols = []
        for t, c in zip(self.terms_, self._term_col):
            if t == "offset":
                cols.append(np.ones_like(dq))
            elif t == "coulomb":
                cols.append(np.tanh(dq / self.v_rev_))
            elif t == "viscous":
                cols.append(dq)
            elif t == "spring":
                cols.append(tau ** 3 / self.tau_scale_ ** 2)
            else:
                cols.append(G[:, :, c])
        psi = np.stack(cols, axis=2)
        out = np.empty_like(psi)
        acc = np.zeros(psi.shape[1:])
        a = self.source_.a_f[:, None]
        for k in range(psi.shape[0]):  # the observer's own filter, from zero like the residual
            acc = a * acc + (1.0 - a) * psi[k]
            out[k] = acc
        return out

    # -------------------------------------------------------------------- fit
    def fit(self, recordings: Recording | Sequence[Recording]) -> "AdaptiveResidualDetector":
        """Fit the correction, the compensation's starting point and the threshold on collision-free data."""
        self._check_params()
        recs = as_recording_list(recordings)
        fss = sorted({float(r.fs) for r in recs})
        njs = sorted({r.n_joints for r in recs})
        if len(fss) != 1 or len(njs) != 1:
            raise TrainingDataError(f"fit: expected training recordings of one rate and joint count, got {fss} Hz, "
                                    f"{njs} joints")
        fs, nj = fss[0], njs[0]
        self.source_ = make_source(self.source, fs, nj, self.gains, self.reported_stiffness, self.friction)
        self.correction_ = None
        self._payload = _model_columns(self.adapt, self.source_.model)
        for r in recs:
            self._check_rec(r)
        free = free_parts(recs, self.free_margin_s, self.free_min_s)
        self.v_rev_ = velocity_scale(self.v_rev, free, nj)
        base = [self.source_.residual(f) for f in free]
        if self.correction is not None:
            cut = [max(1, int(round((1.0 - float(self.holdout)) * f.n_samples))) for f in free]
            fit_parts = [f.slice(0, c) for f, c in zip(free, cut) if c >= 2]
            if not fit_parts:
                raise TrainingDataError("fit: the collision-free training data are too short to fit the correction")
            corr = copy.deepcopy(self.correction)
            corr.fit(fit_parts, [b[:c] for b, c in zip(base, cut) if c >= 2])
            self.correction_ = corr
            tune = [(f.slice(c, f.n_samples), b, c) for f, b, c in zip(free, base, cut) if f.n_samples - c >= 2]
            if not tune:
                raise TrainingDataError("fit: nothing is left out of the correction's fit to tune the threshold on")
            # the correction is causal: predicting the whole stretch and keeping its tail is the same as running on
            r_all = [b - corr.predict(f) for f, b in zip(free, base)]
        else:
            r_all = base
            tune = None
        ins = [self._inputs(f, r) for f, r in zip(free, r_all)]
        tau_all = np.concatenate([x[3] for x in ins])
        self.tau_scale_ = np.maximum(np.sqrt(np.mean(tau_all ** 2, axis=0)), 1e-12) if self._needs_tau() else np.ones(nj)
        # the compensation's regressors and its starting point: least squares on the calibration data
        self.terms_, self._term_col = self._active_terms(ins)
        p = len(self.terms_)
        n_mem = self.time_constant_s * fs
        if p:
            Psi = [self._regressors(x[1], x[4], x[3]) for x in ins]
            theta0 = np.zeros((nj, p))
            p0 = np.zeros((nj, p))
            for j in range(nj):
                A = np.concatenate([ps[:, j, :] for ps in Psi])
                y = np.concatenate([x[0][:, j] for x in ins])
                scale = np.sqrt(np.mean(A * A, axis=0))
                seen = scale > 1e-12 * max(scale.max(), 1e-300)  # a column this joint never sees stays at 0
                As = A[:, seen] / scale[seen]
                # ridge with the RLS prior (a memory's worth of samples at theta = 0): collinear regressors of
                # the calibration motion must not produce large cancelling coefficients
                sol = np.linalg.solve(As.T @ As + n_mem * np.eye(As.shape[1]), As.T @ y)
                theta0[j, seen] = sol / scale[seen]
                scale = np.where(seen, scale, np.inf)
                p0[j] = 1.0 / (n_mem * scale ** 2)  # a prior worth one memory of data; 0 for an unseen column
        else:
            theta0, p0 = np.zeros((nj, 0)), np.zeros((nj, 0))
        self.theta0_, self.p0_ = theta0, p0
        self.fs_ = fs
        self._lam = math.exp(-1.0 / n_mem)
        self._hold_n = int(round(self.hold_s * fs))
        self._max_freeze_n = int(round(self.max_freeze_s * fs))
        self._warm_n = int(round(self.warmup_s * fs))
        # the compensated calibration residual, with the adaptation running and no alarm
        self._feat = np.array([0], dtype=np.int64)
        self._coef = np.full((nj, 1), np.inf)
        es = [self._run(x)[1] for x in ins]
        if tune is not None:
            es = [e[c:] for e, (_, _, c) in zip(es, tune)]
            ins = [tuple(a[c:] for a in x) for x, (_, _, c) in zip(ins, tune)]
        feats = [feature_values(self.threshold_features, x[1], x[2], x[3], self.v_rev_) for x in ins]
        self._feat, self._coef, self.threshold_ = tune_threshold(self.threshold, self.threshold_features,
                                                                 self.fp_share, self.threshold_margin, es, feats)
        self.n_free_samples_ = int(sum(f.n_samples for f in free))
        return self

    def _active_terms(self, ins: list[tuple]) -> tuple[tuple[str, ...], np.ndarray]:
        terms, cols = [], []
        for t in self.adapt:
            if t not in _MODEL_TERMS:
                terms.append(t)
                cols.append(0)
                continue
            G = np.concatenate([x[4] for x in ins])
            rms = np.sqrt(np.mean(G * G, axis=(0, 1)))
            for c in range(G.shape[2]):
                if rms[c] > 1e-6 * max(rms.max(), 1e-300):  # a column that moves no joint of this robot is dropped
                    terms.append(t)
                    cols.append(c)
        return tuple(terms), np.array(cols, dtype=np.int64)

    def _state(self) -> tuple[np.ndarray, ...]:
        nj, p = self.theta0_.shape
        P = np.zeros((nj, p, p))
        # the start's uncertainty: a prior worth warmup_s of data (at most the memory)
        widen = self.time_constant_s / self.warmup_s if self.warmup_s > 0 else 1.0
        widen = min(max(widen, 1.0), P_CAP)
        for j in range(nj):
            P[j] = np.diag(self.p0_[j] * widen)
        counters = np.array([0, self._hold_n + 1, 0, 1, 0], dtype=np.int64)
        return self.theta0_.copy(), P, np.zeros((nj, p)), counters

    def _run(self, ins: tuple[np.ndarray, ...], state: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
        r, dq, ddq, tau, G = ins
        theta, P, psif, counters = self._state() if state is None else state
        n = r.shape[0]
        score, e = np.empty(n), np.empty_like(r)
        codes = np.array([_kernels.TERM_CODES[t] for t in self.terms_], dtype=np.int64)
        _kernels.adaptive_run(r, dq, ddq, tau, G, self._feat, self._coef, self.v_rev_, self.tau_scale_, codes,
                              self._term_col,
                              self.source_.a_f, self._lam, self.p0_, self._hold_n,
                              self._max_freeze_n, self._warm_n, theta, P, psif, counters, len(self.terms_) > 0,
                              score, e)
        return score, e

    # ---------------------------------------------------------------- batched
    def compensated_residual(self, recording: Recording) -> np.ndarray:
        """The residual after the correction and the compensation, shape (N, nj)."""
        return self._signal(recording)

    def _new_stream(self) -> "AdaptiveStream":
        return AdaptiveStream(self)

    # ------------------------------------------------------------------ files
    @staticmethod
    def correction_path(path: str | Path) -> Path:
        """Where `save` writes the learned correction's checkpoint: ``det.json`` -> ``det.estimator.pt``."""
        return Path(path).with_suffix(".estimator.pt")

    def _json_state(self, path: Path | None) -> dict[str, Any]:
        state = super()._json_state(path)
        if self.correction_ is not None:
            corr = self.correction_
            fmt = getattr(type(corr), "FORMAT", None)
            if not isinstance(fmt, str) or not callable(getattr(corr, "save", None)) or path is None:
                raise ConfigError(f"correction: a {type(corr).__name__} has no checkpoint format of its own "
                                  "(FORMAT, save, load), so this detector cannot be saved")
            est = corr.save(self.correction_path(path))
            state["correction_file"] = {"format": fmt, "file": est.name, "sha256": file_sha256(est)}
        return state

    def _rebuild(self, state: Any, path: Path | None) -> None:
        nj = int(self.theta0_.shape[0])
        self.source_ = make_source(self.source, self.fs_, nj, self.gains, self.reported_stiffness, self.friction)
        self._payload = _model_columns(self.adapt, self.source_.model)
        cf = state.get("correction_file")
        if (cf is None) != (self.correction is None):
            raise CheckpointError(f"{path}: the correction and its checkpoint entry disagree "
                                  f"(correction {'given' if self.correction is not None else 'none'}, "
                                  f"correction_file {'none' if cf is None else 'given'})")
        self.correction_ = None
        if cf is not None:
            try:
                est = Path(path).parent / cf["file"]
                fmt, digest = cf["format"], cf["sha256"]
            except (KeyError, TypeError) as exc:
                raise CheckpointError(f"{path}: correction_file: expected 'format', 'file' and 'sha256': "
                                      f"{exc}") from exc
            if not est.is_file():
                raise CheckpointError(f"{path}: the correction's checkpoint {est} is missing (save writes it next "
                                      "to the detector file)")
            found = file_sha256(est)
            if found != digest:
                raise CheckpointError(f"{path}: the correction's checkpoint {est.name} does not match its "
                                      f"checksum (expected sha256 {digest[:12]}..., got {found[:12]}...): "
                                      "altered or from another save")
            self.correction_ = resolve_format(fmt).load(est)

    def __repr__(self) -> str:
        src = type(self.source).__name__ if not isinstance(self.source, str) else repr(self.source)
        return (f"AdaptiveResidualDetector(source={src}, correction={type(self.correction).__name__ if self.correction else None}, "
                f"adapt={list(self.adapt)}, threshold={self.threshold!r})")


_NDARRAY = np.ndarray
_FLOAT64 = np.dtype(np.float64)
_EMPTY = np.zeros(0)
_stream_step = _kernels.adaptive_stream_step
_stream_stage = _kernels.adaptive_stream_stage
_stream_finish = _kernels.adaptive_stream_finish


def _signal_key(name: str) -> tuple[str, str]:
    """How a step reads the per-joint signal ``name`` (`observers.base.sample_signal`: a field or an extra)."""
    return ("field", name) if name in _SAMPLE_JOINT_FIELDS else ("extra", name)


def _slot_getter(keys: Sequence[tuple[str, str]]) -> Any:
    """``sample -> tuple`` of the signals ``keys`` (``("field", name)``, ``("extra", name)`` or ``("level", "")``,
    the stiffness level): one C-level call (``operator.attrgetter``) where all are `Sample` fields."""
    if all(kind == "field" for kind, _ in keys):
        get = operator.attrgetter(*(name for _, name in keys))
        return get if len(keys) > 1 else (lambda s: (get(s),))

    def one(kind: str, name: str) -> Any:
        if kind == "level":
            return lambda s: s.stiffness_level
        if kind == "field":
            return lambda s: getattr(s, name)
        return lambda s: s.extras.get(name)

    gets = tuple(one(kind, name) for kind, name in keys)
    return lambda s: tuple(g(s) for g in gets)


def _as_values(v: Any, what: str) -> Any:
    """A source's or correction's nj values as the compiled step takes them (a tuple of floats or a 1-D float64
    array); `DimensionError` for anything else."""
    if type(v) is tuple or (type(v) is _NDARRAY and v.dtype is _FLOAT64 and v.ndim == 1):
        return v
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise DimensionError(f"{what}: expected one number per joint, got {type(v).__name__}") from None
    if a.ndim != 1:
        raise DimensionError(f"{what}: expected one number per joint, got shape {a.shape}")
    return a


class AdaptiveStream(StreamingDetector):
    """Streaming form of `AdaptiveResidualDetector`: the same recursion on one sample at a time.

    A step reads the sample's signals (the threshold's state signals, the
    model columns' position, a measured residual and a compiled correction's
    channels; one ``operator.attrgetter`` call where all are `Sample` fields)
    and runs compiled code on the detector's state, packed once per stream
    into one float64 and one int64 array (`observers._kernels`,
    `adaptive_stream_state`). With a measured signal as the residual and a
    `learned.TorqueEstimator` as the correction (FM-Net) or none, that is
    **one** compiled call (`adaptive_stream_step`): the input checks, the
    reference acceleration, the estimator's exact network on its window, the
    compensation and the threshold. A model's residual (the momentum
    observer) or a correction object in Python run between two calls
    (`adaptive_stream_stage`, `adaptive_stream_finish`), in the order in
    which a dropped sample leaves each part's state: the state signals and
    ``q`` first (nothing moves when one is bad), the model columns, the
    source (which moves on whatever follows), then the correction, and the
    compensation (`_kernels._adaptive_sample`, the batch's own sample) last.

    Parameters
    ----------
    det : AdaptiveResidualDetector
        A fitted detector.
    """

    def __init__(self, det: AdaptiveResidualDetector) -> None:
        self.det = det
        src = det.source_
        nj = src.nj
        signal = isinstance(src, _SignalSource)
        self.src = None if signal else src.stream()
        corr = det.correction_.stream() if det.correction_ is not None else None
        compiled = getattr(corr, "compiled_network", None)
        est = compiled() if callable(compiled) else None  # (wts, lay, readers) of a network run inside the step
        self.corr = corr if est is None else None  # a correction stepped in Python
        self.columns = _ColumnStep(det._payload, nj, det.fs_) if det._payload is not None else None
        keys: list[tuple[str, str]] = []

        def slot(key: tuple[str, str]) -> int:
            if key not in keys:
                keys.append(key)
            return keys.index(key)

        roles = {"dq": slot(_signal_key("dq"))}
        if "ddq_ref" in det.threshold_features:  # the sample's own, else the difference of dq_ref
            roles["ddq_ref"] = slot(_signal_key("ddq_ref"))
            roles["dq_ref"] = slot(_signal_key("dq_ref"))
        if det._needs_tau():
            roles["tau"] = slot(_signal_key(src.torque_signal))
        if signal:
            roles["r"] = slot(_signal_key(src.name))
        if self.columns is not None:
            roles["q"] = slot(_signal_key("q"))
        eslots = [slot(tuple(k)) for k in est[2]] if est is not None else []
        self._keys = tuple(keys)
        self._get = _slot_getter(keys)
        self._q, self._dq = roles.get("q", -1), roles["dq"]
        self._F, self._I = self._packed(det, roles, len(keys), est, eslots, signal)
        self._miss = int(self._I[_kernels._I_MISS])
        self._score_at = int(self._I[_kernels._F_SCORE])
        self._one_call = signal and self.corr is None and self.columns is None
        self._G0 = np.zeros((nj, 1))
        self._none = np.zeros(nj)  # the values a step passes for a source or a correction run inside it
        self._decision = False
        self.fault = False
        self.n_dropped = 0

    def _packed(self, d: AdaptiveResidualDetector, roles: dict[str, int], n_slots: int, est: tuple | None,
                eslots: list[int], signal: bool) -> tuple[np.ndarray, np.ndarray]:
        """The state and constants of the compiled step: floats ``F`` and integers ``I``."""
        nj, p = d.theta0_.shape
        feat = np.asarray(d._feat, dtype=np.int64).reshape(-1)
        if np.asarray(d._coef).shape != (nj, feat.size):
            raise DimensionError(f"threshold coefficients: expected shape ({nj}, {feat.size}), got "
                                 f"{np.asarray(d._coef).shape}")
        theta, P, _, counters = d._state()
        codes = np.array([_kernels.TERM_CODES[t] for t in d.terms_], dtype=np.int64)
        cols = np.array([self.columns.index(int(c)) if t == _kernels.TERM_CODES["gravity"] else int(c)
                         for t, c in zip(codes, d._term_col)], dtype=np.int64)
        corr = (_kernels.CORR_MLP if est is not None else
                _kernels.CORR_OBJECT if self.corr is not None else _kernels.CORR_NONE)
        return _kernels.adaptive_stream_state(
            nj=nj, lam=float(d._lam), fs=float(d.fs_), coef=d._coef, v_rev=d.v_rev_, tau_scale=d.tau_scale_,
            a_f=d.source_.a_f, p0=d.p0_, theta=theta, P=P, counters=counters, feat=feat,
            terms=codes, term_col=cols,
            hold_n=int(d._hold_n), max_freeze_n=int(d._max_freeze_n), warm_n=int(d._warm_n), adapt=p > 0,
            roles=roles, n_slots=n_slots, corr=corr, src=_kernels.SRC_SIGNAL if signal else _kernels.SRC_OBJECT,
            est=None if est is None else (est[0], est[1], eslots))

    def last_score(self) -> float:
        return float(self._F[self._score_at])

    def _drop(self) -> bool:
        self.fault = True
        self.n_dropped += 1
        return self._decision

    def step(self, sample: Sample) -> bool:
        """Advance by one sample; return the raw collision decision (the previous one for a dropped sample)."""
        if not sample.valid:
            return self._drop()
        vals = self._get(sample)
        for v in vals:
            if type(v) is not _NDARRAY or v.dtype is not _FLOAT64 or v.ndim != 1:
                return self._step_converted(sample, vals)
        if not self._one_call:
            return self._step_parts(sample, vals)
        d = _stream_step(self._F, self._I, *vals)
        if d < 0:
            return self._drop()
        self.fault = False
        self._decision = d == 1
        return self._decision

    def _step_converted(self, sample: Sample, vals: tuple) -> bool:
        """A step whose signals are not all float64 rows: the missing ones flagged, the others converted."""
        out, miss = [], []
        for v in vals:
            if v is None:
                out.append(_EMPTY)
                miss.append(1)
                continue
            if not (type(v) is _NDARRAY and v.dtype is _FLOAT64 and v.ndim == 1):
                try:
                    v = np.asarray(v, dtype=np.float64)
                except (TypeError, ValueError):
                    v = _EMPTY  # not numbers: of the wrong size, so that the step drops the sample
                if v.ndim != 1:
                    v = _EMPTY
            out.append(v)
            miss.append(0)
        flags = self._I[self._miss:self._miss + len(out)]
        flags[:] = miss
        try:
            if not self._one_call:
                return self._step_parts(sample, tuple(out))
            d = _stream_step(self._F, self._I, *out)
            if d < 0:
                return self._drop()
            self.fault = False
            self._decision = d == 1
            return self._decision
        finally:
            flags[:] = 0

    def _step_parts(self, sample: Sample, vals: tuple) -> bool:
        """A step with a model's residual, model columns or a correction in Python (see the class docstring)."""
        F, I = self._F, self._I
        code = _stream_stage(F, I, *vals)
        if code == 1:
            return self._drop()
        G = self._G0
        if self.columns is not None:
            G = self.columns.columns(vals[self._q], vals[self._dq], sample.t)
            if G is None:
                return self._drop()
        r = self._none
        if self.src is not None:
            r = self.src.step(sample)
            if r is None:
                return self._drop()
            r = _as_values(r, "the residual source's value")
        if code == 2:  # the compiled correction's inputs are missing or not finite
            return self._drop()
        c = self._none
        if self.corr is not None:
            c = self.corr.step(sample)
            if c is None or getattr(self.corr, "fault", False):
                return self._drop()
            c = _as_values(c, "the correction's prediction")
        d = _stream_finish(F, I, G, r, c)
        if d < 0:
            what = {-1: "the residual source's value", -2: "the correction's prediction", -3: "the model columns"}[d]
            raise DimensionError(f"{what}: expected {self.det.source_.nj} values (one per joint), got "
                                 f"{len(r) if d == -1 else len(c) if d == -2 else G.shape[0]}")
        if self.columns is not None:
            self.columns.commit()
        self.fault = False
        self._decision = d == 1
        return self._decision
