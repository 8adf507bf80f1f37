"""Detectors that adapt to what the identified model misses, and thresholds that follow the operating state.

Two detectors follow the protocol of `vsadyn.detector`:

**`AdaptiveResidualDetector`**: a residual ``r`` (the momentum observer's
external torque estimate with the identified model, the residual of a
robot's identified torque map, or the measured torque itself for a model-free
estimator), optionally minus a learned **correction** (a causal predictor of
``r`` from the state history, trained on free motion; `learned.TorqueEstimator`),
minus an **online compensation** of slowly varying model errors::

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

**Thresholds that follow the state** (``threshold="state"``):
``eps_j = sum_f c_jf phi_f,j`` with non-negative coefficients tuned by the
CasADi linear programme of `observers.thresholds` on the compensated
calibration residual, to the false-alarm ``budget``; features from
``"1"``, ``"dq"`` (``|q'|``), ``"ddq_ref"`` (``|q''_ref|``), ``"tau"`` (the
measured torque's magnitude) and ``"reversal"`` (``exp(-|q'| / v_rev)``, large
where the velocity changes sign and friction switches). ``v_rev`` per joint is
5 % of the 90 % quantile of ``|q'|`` in the calibration data (the robot's own
scale; pass ``v_rev`` to fix it). ``threshold="constant"`` is the envelope.

**`BiasKalmanDetector`**: the textbook variant, a Kalman filter on the
momentum with an augmented bias state per joint::

    p' = u + d + b,   d' = -d / tau_d + w_d,   b' = w_b,   z = p + v

the external torque ``d`` a first-order Gauss-Markov process (collisions are
transient), the model error ``b`` a slow random walk. Both modes use
stationary gains; while frozen (an alarm, as above) the bias gain is zero and
``d`` is a random walk, so a held contact stays in ``d``. The score is
``|d| / eps``.

Both are causal: batch and stream run the same compiled recursion
(`observers._kernels`) and give the same decisions bit for bit. The stream
treats a dropped or non-finite sample as every observer here does: ``fault``,
the state held, the previous decision returned; the batch skips the
recording's dropped samples (``Recording.valid``) the same way.

**Files.** Both save a fitted detector as JSON (`vsadyn.detector_io`, formats
``observers.AdaptiveResidualDetector`` and ``observers.BiasKalmanDetector``,
version 1): the constructor's parameters (the source as its model, torque map
or signal name) and the learned attributes (the calibration fit ``theta0_``,
``p0_``, the velocity and torque scales, the regressors in use, the
threshold's coefficients, the gains and the bias start); the observer, the
regressor columns and the streams are rebuilt from them, bit for bit. A
learned correction (`learned.TorqueEstimator`) is written next to the JSON
file as its own checkpoint: ``save("det.json")`` writes ``det.estimator.pt``
too and records its file name, format and SHA-256 in ``det.json`` under
``"correction_file"``; `load` refuses a missing or altered estimator file.
"""

from __future__ import annotations

import abc
import copy
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pinocchio as pin
import scipy.linalg

from vsadyn.detector import Detector, StreamingDetector, as_recording_list, check_is_fitted, require_signals
from vsadyn.detector_io import JsonDetectorIO, file_sha256, resolve_format
from vsadyn.errors import CheckpointError, ConfigError, DimensionError, SignalError, TrainingDataError
from vsadyn.events import collision_free_segments
from vsadyn.model import TorqueMap
from vsadyn.recording import Recording, Sample, causal_velocity

from . import _kernels
from .base import per_joint
from .inputs import ObserverInputs
from .momentum import MomentumObserver
from .thresholds import ConstantThreshold, DynamicThreshold
from .torque_map import TorqueMapResidual

__all__ = ["AdaptiveResidualDetector", "BiasKalmanDetector", "STATE_FEATURES", "ADAPT_TERMS", "THRESHOLDS"]

#: the state-dependent threshold's default features
STATE_FEATURES = ("1", "dq", "ddq_ref", "tau", "reversal")
#: the compensation's regressors
ADAPT_TERMS = ("offset", "coulomb", "viscous", "spring", "payload", "gravity", "rigid")
_MODEL_TERMS = ("payload", "gravity", "rigid")
THRESHOLDS = ("constant", "state")
#: v_rev = this share of the 90 % quantile of |q'| on the calibration data
V_REV_SHARE = 0.05
P_CAP = _kernels.P_CAP
_SAMPLE_FIELDS = frozenset(Sample.__dataclass_fields__) - {"t", "extras", "valid", "stiffness_level"}


def _read(sample: Sample, name: str) -> Any:
    return getattr(sample, name, None) if name in _SAMPLE_FIELDS else sample.extras.get(name)


def _free_parts(recordings: Sequence[Recording], margin_s: float, min_s: float) -> list[Recording]:
    """Collision-free training data: whole free recordings, or the free stretches of labelled ones."""
    out: list[Recording] = []
    for r in recordings:
        if r.label is None or not np.any(r.label):
            out.append(r)
        else:
            out += collision_free_segments(r, margin_s=margin_s, min_s=min_s)
    if not out:
        raise TrainingDataError(f"fit: expected collision-free training data (a recording without collisions, or "
                                f"stretches of at least {min_s} s, {margin_s} s away from every event), got none")
    return out


# --------------------------------------------------------------------- sources
class _Source(abc.ABC):
    """The residual ``r`` before compensation; ``a_f`` is its first-order filter's pole per joint (0: none)."""

    nj: int
    a_f: np.ndarray
    torque_signal: str
    needed: tuple
    model: Any = None

    @abc.abstractmethod
    def residual(self, rec: Recording) -> np.ndarray:
        """The residual of a whole recording, shape (N, nj)."""

    @abc.abstractmethod
    def stream(self) -> Any:
        """An object whose ``step(sample)`` gives the residual of one sample, or None for a dropped one."""


class _ObjectStep:
    """A private, reset copy of a residual object; ``step`` is None where the object raised its ``fault``."""

    def __init__(self, obj: Any, method: str) -> None:
        self.obj = copy.deepcopy(obj)
        self.obj.reset()
        self._step = getattr(self.obj, method)

    def step(self, s: Sample) -> Any:
        r = self._step(s)
        return None if self.obj.fault or r is None else r


class _ObjectSource(_Source):
    """A source backed by an observer or a torque-map residual (``residual``, ``reset``, a step method)."""

    def __init__(self, obj: Any, step_method: str) -> None:
        self.obj, self._method = obj, step_method

    def residual(self, rec: Recording) -> np.ndarray:
        return self.obj.residual(rec)

    def stream(self) -> _ObjectStep:
        return _ObjectStep(self.obj, self._method)


class _MomentumSource(_ObjectSource):
    def __init__(self, model: Any, gains: Any, fs: float, reported_stiffness: Any, friction: bool) -> None:
        obs = MomentumObserver(model, gains=gains, fs=fs, reported_stiffness=reported_stiffness, friction=friction)
        super().__init__(obs, "step_fast")
        self.nj = obs.nj
        self.a_f = np.exp(-obs.K / fs)
        self.torque_signal = obs.inputs.torque_signal
        self.model = obs.model
        self.needed = obs.inputs.needed


class _MapSource(_ObjectSource):
    def __init__(self, torque_map: TorqueMap) -> None:
        res = TorqueMapResidual(torque_map)
        super().__init__(res, "step")
        self.nj = res.nj
        self.a_f = np.zeros(self.nj)
        self.torque_signal = torque_map.torque_signal
        self.needed = res.signals


class _SignalSource(_Source):
    """The measured torque itself: a model-free residual for a learned estimator to explain."""

    def __init__(self, name: str, nj: int) -> None:
        self.name = name
        self.nj = nj
        self.a_f = np.zeros(nj)
        self.torque_signal = name
        self.needed = (name,)

    def residual(self, rec: Recording) -> np.ndarray:
        return np.array(rec.signal(self.name), dtype=np.float64)

    def stream(self) -> "_SignalStep":
        return _SignalStep(self.name, self.nj)


class _SignalStep:
    def __init__(self, name: str, nj: int) -> None:
        self.name, self.nj = name, nj

    def step(self, s: Sample) -> Any:
        v = _read(s, self.name)
        if v is None or np.shape(v) != (self.nj,):
            return None
        return np.asarray(v, dtype=np.float64)


def _make_source(source: Any, fs: float, nj: int, gains: Any, reported_stiffness: Any, friction: bool) -> _Source:
    if isinstance(source, TorqueMap):
        return _MapSource(source)
    if isinstance(source, str):
        return _SignalSource(source, nj)
    return _MomentumSource(source, gains, fs, reported_stiffness, friction)


# -------------------------------------------------------------------- features
def _ddq_ref(rec: Recording) -> np.ndarray:
    if rec.ddq_ref is not None:
        return rec.ddq_ref
    if rec.dq_ref is None:
        raise SignalError(f"recording {rec.meta.get('name', '?')!r} has neither ddq_ref nor dq_ref, which the "
                          "state-dependent threshold needs (feature 'ddq_ref')")
    return causal_velocity(rec.dq_ref, rec.fs)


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
        return np.array(Y[:, self.cols])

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


def _numpy_features(names: Sequence[str], dq: np.ndarray, ddq: np.ndarray, tau: np.ndarray,
                    v_rev: np.ndarray) -> np.ndarray:
    """The threshold features of the module docstring, shape (N, nj, nf) (for tuning only)."""
    cols = []
    for n in names:
        if n == "1":
            cols.append(np.ones_like(dq))
        elif n == "dq":
            cols.append(np.abs(dq))
        elif n == "ddq_ref":
            cols.append(np.abs(ddq))
        elif n == "tau":
            cols.append(np.abs(tau))
        else:
            cols.append(np.exp(-np.abs(dq) / v_rev))
    return np.stack(cols, axis=2)


def _velocity_scale(v_rev: Any, free: Sequence[Recording], nj: int) -> np.ndarray:
    """``v_rev`` per joint: the caller's, or `V_REV_SHARE` of the 90 % quantile of ``|q'|`` on ``free``."""
    if v_rev is not None:
        return per_joint("v_rev", v_rev, nj)
    dq_all = np.concatenate([np.abs(f.dq) for f in free])
    return np.maximum(V_REV_SHARE * np.quantile(dq_all, 0.9, axis=0), 1e-9)


def _check_features(features: Sequence[str]) -> tuple[str, ...]:
    f = tuple(features)
    bad = [x for x in f if x not in _kernels.FEATURE_CODES]
    if bad or "1" not in f or len(set(f)) != len(f):
        raise ConfigError(f"features: expected distinct names from {list(_kernels.FEATURE_CODES)} including '1', "
                          f"got {list(f)}")
    return f


def _check_time(name: str, value: float, allow_zero: bool = True) -> float:
    v = float(value)
    if not (math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
        raise ConfigError(f"{name}: expected a {'non-negative' if allow_zero else 'positive'} time [s], got {value!r}")
    return v


class _ThresholdFit:
    """Coefficients ``(feat codes, coef (nj, nf))`` of a constant or state-dependent threshold."""

    @staticmethod
    def fit(kind: str, names: tuple[str, ...], budget: float, margin: float, res: list[np.ndarray],
            feats: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, Any]:
        if kind == "constant":
            th = ConstantThreshold(margin=margin).fit([np.abs(r) for r in res])
            return np.array([0], dtype=np.int64), th.eps_[:, None].copy(), th
        th = DynamicThreshold(budget=budget, margin=margin, features=names).fit([np.abs(r) for r in res], feats)
        codes = np.array([_kernels.FEATURE_CODES[n] for n in names], dtype=np.int64)
        return codes, th.coef_.copy(), th


def _valid_rows(rec: Recording) -> np.ndarray | None:
    """Indices of the samples a stream would use (None: all of them)."""
    if rec.valid is None:
        return None
    keep = np.asarray(rec.valid, dtype=bool)
    return None if keep.all() else np.flatnonzero(keep)


def _held(values: np.ndarray, idx: np.ndarray, n: int, before: float) -> np.ndarray:
    """Rows ``values`` at ``idx`` spread over ``n`` samples, each dropped sample holding the last good row."""
    out = np.full((n,) + values.shape[1:], before)
    if idx.size:
        pos = np.searchsorted(idx, np.arange(n), side="right") - 1
        ok = pos >= 0
        out[ok] = values[pos[ok]]
    return out


class _RecursionDetector(JsonDetectorIO, Detector):
    """What both detectors share: one compiled recursion over a recording's good samples, its score and stream.

    Subclasses give `_inputs(rec)` (the kernel's arrays), `_run(inputs)` (score, per-joint signal, ...),
    `_check_rec`, `_new_stream` and, where the kernel reads time steps, `_subset`; for their files
    (`vsadyn.detector_io.JsonDetectorIO`) ``FORMAT``, ``_SAVED`` and ``_rebuild``.
    """

    _FITTED_ATTR = "threshold_"

    @property
    def threshold_features(self) -> tuple[str, ...]:
        """The features the threshold reads: ``features`` for ``threshold="state"``, ``("1",)`` for a constant one
        (which therefore needs no reference or torque signal)."""
        return self.features if self.threshold == "state" else ("1",)

    @abc.abstractmethod
    def _new_stream(self) -> StreamingDetector:
        """A fresh stream of this fitted detector."""

    def _subset(self, ins: tuple[np.ndarray, ...], idx: np.ndarray, recording: Recording) -> tuple[np.ndarray, ...]:
        return tuple(np.ascontiguousarray(a[idx]) for a in ins)

    def _run_recording(self, recording: Recording) -> tuple[np.ndarray, np.ndarray]:
        """Score and per-joint signal; dropped samples are skipped and hold the last values, as in the stream."""
        ins = self._inputs(recording)
        idx = _valid_rows(recording)
        if idx is None:
            return self._run(ins)[:2]
        score, sig = self._run(self._subset(ins, idx, recording))[:2]
        n = recording.n_samples
        return _held(score, idx, n, 0.0), _held(sig, idx, n, np.nan)

    def _signal(self, recording: Recording) -> np.ndarray:
        check_is_fitted(self, "threshold_")
        self._check_rec(recording)
        return self._run_recording(recording)[1]

    def score(self, recording: Recording) -> np.ndarray:
        """``max_j |e_j| / eps_j`` per sample, shape (N,); above 1 means collision."""
        check_is_fitted(self, "threshold_")
        self._check_rec(recording)
        if recording.n_samples == 0:
            return np.zeros(0)
        return self._run_recording(recording)[0]

    def stream(self) -> StreamingDetector:
        """A fresh streaming form of this fitted detector."""
        check_is_fitted(self, "threshold_")
        return self._new_stream()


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
    threshold : {"state", "constant"}
    features : sequence of str
        Features of the state-dependent threshold (`STATE_FEATURES`).
    budget, margin : float
        False-alarm budget (fraction of calibration samples over the
        threshold) and the multiplier after tuning (`observers.DynamicThreshold`).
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
    margin_s, min_s : float
        Collision-free stretches of labelled training recordings keep
        ``margin_s`` from every event and last ``min_s`` [s].
    kind : str
        ``"model-based"``, ``"learned"`` or ``"hybrid"`` (what the study reports).

    Attributes (after `fit`)
    ------------------------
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
    _SAVED = ("fs_", "v_rev_", "tau_scale_", "terms_", "_term_col", "theta0_", "p0_", "threshold_", "_feat", "_coef",
              "n_free_samples_", "_lam", "_hold_n", "_max_freeze_n", "_warm_n")

    def __init__(self, source: Any, correction: Any = None, adapt: Sequence[str] = ("offset", "coulomb", "viscous"),
                 threshold: str = "state", features: Sequence[str] = STATE_FEATURES, budget: float = 1e-4,
                 margin: float = 1.0, time_constant_s: float = 20.0, hold_s: float = 1.0, max_freeze_s: float = 3.0,
                 warmup_s: float = 0.0, v_rev: Any = None, gains: Any = 50.0, reported_stiffness: Any = None, friction: bool = True,
                 holdout: float = 0.3, margin_s: float = 0.5, min_s: float = 2.0, kind: str = "model-based") -> None:
        self.source = source
        self.correction = correction
        self.adapt = tuple(adapt)
        self.threshold = threshold
        self.features = tuple(features)
        self.budget = budget
        self.margin = margin
        self.time_constant_s = time_constant_s
        self.hold_s = hold_s
        self.max_freeze_s = max_freeze_s
        self.warmup_s = warmup_s
        self.v_rev = v_rev
        self.gains = gains
        self.reported_stiffness = reported_stiffness
        self.friction = friction
        self.holdout = holdout
        self.margin_s = margin_s
        self.min_s = min_s
        self.kind = kind

    # ---------------------------------------------------------------- checks
    def _check_params(self) -> None:
        if self.threshold not in THRESHOLDS:
            raise ConfigError(f"threshold: expected one of {THRESHOLDS}, got {self.threshold!r}")
        _check_features(self.features)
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
        _check_time("time_constant_s", self.time_constant_s, allow_zero=False)
        _check_time("hold_s", self.hold_s)
        _check_time("max_freeze_s", self.max_freeze_s)
        _check_time("warmup_s", self.warmup_s)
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
        dq = np.ascontiguousarray(rec.dq, dtype=np.float64)
        ddq = np.ascontiguousarray(_ddq_ref(rec) if "ddq_ref" in self.threshold_features else np.zeros_like(dq))
        tau = np.ascontiguousarray(rec.signal(src.torque_signal) if self._needs_tau() else np.zeros_like(dq),
                                   dtype=np.float64)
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
        self.source_ = _make_source(self.source, fs, nj, self.gains, self.reported_stiffness, self.friction)
        self.correction_ = None
        self._payload = _model_columns(self.adapt, self.source_.model)
        for r in recs:
            self._check_rec(r)
        free = _free_parts(recs, self.margin_s, self.min_s)
        self.v_rev_ = _velocity_scale(self.v_rev, free, nj)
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
        feats = [_numpy_features(self.threshold_features, x[1], x[2], x[3], self.v_rev_) for x in ins]
        self._feat, self._coef, self.threshold_ = _ThresholdFit.fit(self.threshold, self.threshold_features, self.budget,
                                                                    self.margin, es, feats)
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
        self.source_ = _make_source(self.source, self.fs_, nj, self.gains, self.reported_stiffness, self.friction)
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


class _SampleInputs:
    """One sample's ``(dq, ddq, tau, G)`` rows for the kernels, or None when something is missing."""

    def __init__(self, det: Any, nj: int, tau_name: str) -> None:
        self.nj = nj
        self.fs = det.fs_
        self.need_dd = "ddq_ref" in det.threshold_features
        self.need_tau = "tau" in det.threshold_features or "spring" in getattr(det, "adapt", ())
        self.tau_name = tau_name
        self.payload = getattr(det, "_payload", None)
        self.prev_dq_ref: np.ndarray | None = None
        self.prev_qdq: tuple | None = None
        self._pending: tuple = (None, None)

    def commit(self) -> None:
        """Keep this sample's history (call once the whole step has succeeded)."""
        ref, qdq = self._pending
        if ref is not None:
            self.prev_dq_ref = ref
        if qdq is not None:
            self.prev_qdq = qdq

    def row(self, s: Sample, name: str) -> np.ndarray | None:
        v = _read(s, name)
        if v is None:
            return None
        a = np.asarray(v, dtype=np.float64)
        return a if a.shape == (self.nj,) and np.all(np.isfinite(a)) else None

    def read(self, s: Sample) -> tuple[np.ndarray, ...] | None:
        dq = self.row(s, "dq")
        if dq is None:
            return None
        zeros = np.zeros(self.nj)
        ddq = zeros
        if self.need_dd:
            if s.ddq_ref is not None:
                ddq = self.row(s, "ddq_ref")
            else:
                ref = self.row(s, "dq_ref")
                if ref is None:
                    return None
                ddq = zeros if self.prev_dq_ref is None else (ref - self.prev_dq_ref) * self.fs
            if ddq is None:
                return None
        tau = self.row(s, self.tau_name) if self.need_tau else zeros
        if tau is None:
            return None
        qdq = None
        if self.payload is not None:
            q = self.row(s, "q")
            if q is None:
                return None
            if isinstance(self.payload, _RigidColumns):
                dt = 1.0 / self.fs if self.prev_qdq is None else s.t - self.prev_qdq[2]
                if not dt > 0:
                    return None
                G = self.payload.step(self.prev_qdq, q, dq, dt)[None]
                qdq = (q, dq, s.t)
            else:
                G = self.payload.one(q)[None]
        else:
            G = np.zeros((1, self.nj, 1))
        ref = self.row(s, "dq_ref") if self.need_dd and s.ddq_ref is None else None
        self._pending = (ref, qdq)
        return dq[None], ddq[None], tau[None], G


class AdaptiveStream(StreamingDetector):
    """Streaming form of `AdaptiveResidualDetector` (the same kernel on one sample at a time)."""

    def __init__(self, det: AdaptiveResidualDetector) -> None:
        self.det = det
        self.src = det.source_.stream()
        self.corr = det.correction_.stream() if det.correction_ is not None else None
        self.state = det._state()
        self.inputs = _SampleInputs(det, det.source_.nj, det.source_.torque_signal)
        self._codes = np.array([_kernels.TERM_CODES[t] for t in det.terms_], dtype=np.int64)
        self._score = np.empty(1)
        self._e = np.empty((1, det.source_.nj))
        self._decision = False
        self._last = float("nan")
        self.fault = False
        self.n_dropped = 0

    def last_score(self) -> float:
        return self._last

    def _drop(self) -> bool:
        self.fault = True
        self.n_dropped += 1
        return self._decision

    def step(self, sample: Sample) -> bool:
        if not sample.valid:
            return self._drop()
        feats = self.inputs.read(sample)
        if feats is None:
            return self._drop()
        r = self.src.step(sample)
        if r is None:
            return self._drop()
        r = np.asarray(r, dtype=np.float64)
        if self.corr is not None:
            c = self.corr.step(sample)
            if c is None or getattr(self.corr, "fault", False):
                return self._drop()
            r = r - np.asarray(c, dtype=np.float64)
        d = self.det
        theta, P, psif, counters = self.state
        _kernels.adaptive_run(r[None], *feats, d._feat, d._coef, d.v_rev_, d.tau_scale_, self._codes, d._term_col,
                              d.source_.a_f, d._lam, d.p0_, d._hold_n, d._max_freeze_n, d._warm_n, theta, P,
                              psif, counters, len(d.terms_) > 0, self._score, self._e)
        self.inputs.commit()
        self.fault = False
        self._last = float(self._score[0])
        self._decision = self._last > 1.0
        return self._decision


# ---------------------------------------------------------------- bias Kalman
def _bias_gains(dt: float, q_d: float, q_b: float, r_p: float, tau_d: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Stationary gains ``[K_p, K_d, K_b]`` of the free (bias adapting) and the frozen mode, and the free pole of d."""
    a_d = math.exp(-dt / tau_d)
    F = np.array([[1.0, dt, dt], [0.0, a_d, 0.0], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    Q = np.diag([1e-12 * r_p, q_d * dt, q_b * dt])
    R = np.array([[r_p]])
    P = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
    K_free = (P @ H.T / (H @ P @ H.T + R)).ravel()
    F2 = np.array([[1.0, dt], [0.0, 1.0]])
    P2 = scipy.linalg.solve_discrete_are(F2.T, H[:, :2].T, np.diag([1e-12 * r_p, q_d * dt]), R)
    K2 = (P2 @ H[:, :2].T / (H[:, :2] @ P2 @ H[:, :2].T + R)).ravel()
    return K_free, np.array([K2[0], K2[1], 0.0]), a_d


class BiasKalmanDetector(_RecursionDetector):
    """Kalman filter with an augmented bias state per joint, frozen around alarms (see the module docstring).

    Parameters
    ----------
    model : vsadyn.ArmModel or pinocchio.Model
        The identified model (link side: q, q', tau_J).
    q_d : float or array_like
        Intensity of the external torque's noise [N^2 m^2 / s].
    q_b : float or array_like
        Intensity of the bias random walk [N^2 m^2 / s] (slow: a small share of ``q_d``).
    r_p : float or array_like
        Variance of the measured momentum [N^2 m^2 s^2].
    tau_d : float
        Correlation time of the external torque [s].
    threshold, features, budget, margin, hold_s, max_freeze_s, v_rev, reported_stiffness, friction,
    margin_s, min_s
        As for `AdaptiveResidualDetector`.

    Attributes (after `fit`)
    ------------------------
    b0_ : ndarray, shape (nj,)
        Bias at the end of the calibration data (every recording starts there).
    K_free_, K_frozen_ : ndarray, shape (nj, 3)
    threshold_ : ConstantThreshold or DynamicThreshold
    """

    kind = "model-based"

    FORMAT = "observers.BiasKalmanDetector"
    _SAVED = ("K_free_", "K_frozen_", "_a_free", "fs_", "_hold_n", "_max_freeze_n", "v_rev_", "_feat", "_coef", "b0_",
              "threshold_")

    def __init__(self, model: Any, q_d: Any = 6.0e-3, q_b: Any = 6.0e-9, r_p: Any = 1.0e-6, tau_d: float = 0.5,
                 threshold: str = "state", features: Sequence[str] = STATE_FEATURES, budget: float = 1e-4,
                 margin: float = 1.0, hold_s: float = 1.0, max_freeze_s: float = 3.0, v_rev: Any = None,
                 reported_stiffness: Any = None, friction: bool = True, margin_s: float = 0.5,
                 min_s: float = 2.0) -> None:
        self.model = model
        self.q_d = q_d
        self.q_b = q_b
        self.r_p = r_p
        self.tau_d = tau_d
        self.threshold = threshold
        self.features = tuple(features)
        self.budget = budget
        self.margin = margin
        self.hold_s = hold_s
        self.max_freeze_s = max_freeze_s
        self.v_rev = v_rev
        self.reported_stiffness = reported_stiffness
        self.friction = friction
        self.margin_s = margin_s
        self.min_s = min_s

    def _check_rec(self, rec: Recording) -> None:
        if not isinstance(rec, Recording):
            raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
        if rec.n_joints != self.inputs_.nj:
            raise DimensionError(f"recording {rec.meta.get('name', '?')!r}: expected {self.inputs_.nj} joints, "
                                 f"got {rec.n_joints}")
        require_signals(rec, self.inputs_.needed, type(self).__name__)

    def fit(self, recordings: Recording | Sequence[Recording]) -> "BiasKalmanDetector":
        """Gains from the noise model; bias start and threshold from the collision-free training data."""
        if self.threshold not in THRESHOLDS:
            raise ConfigError(f"threshold: expected one of {THRESHOLDS}, got {self.threshold!r}")
        _check_features(self.features)
        _check_time("hold_s", self.hold_s)
        _check_time("max_freeze_s", self.max_freeze_s)
        _check_time("tau_d", self.tau_d, allow_zero=False)
        recs = as_recording_list(recordings)
        fss = sorted({float(r.fs) for r in recs})
        if len(fss) != 1:
            raise TrainingDataError(f"fit: expected training recordings at one sampling rate, got {fss} Hz")
        fs = fss[0]
        self.inputs_ = ObserverInputs(self.model, "link", self.friction, self.reported_stiffness)
        nj = self.inputs_.nj
        for r in recs:
            self._check_rec(r)
        q_d, q_b, r_p = (per_joint(n, v, nj) for n, v in (("q_d", self.q_d), ("q_b", self.q_b), ("r_p", self.r_p)))
        dt = 1.0 / fs
        Kf, Kz, a = np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros(nj)
        for j in range(nj):
            Kf[j], Kz[j], a[j] = _bias_gains(dt, q_d[j], q_b[j], r_p[j], float(self.tau_d))
        self.K_free_, self.K_frozen_, self._a_free = Kf, Kz, a
        self.fs_ = fs
        self._hold_n = int(round(self.hold_s * fs))
        self._max_freeze_n = int(round(self.max_freeze_s * fs))
        free = _free_parts(recs, self.margin_s, self.min_s)
        self.v_rev_ = _velocity_scale(self.v_rev, free, nj)
        self._feat = np.array([0], dtype=np.int64)
        self._coef = np.full((nj, 1), np.inf)
        self.b0_ = np.zeros(nj)
        ins = [self._inputs(f) for f in free]
        outs = [self._run(x) for x in ins]
        # the bias the calibration data end with: the model's standing error, where every recording starts
        self.b0_ = outs[-1][2]
        ds = [o[1] for o in outs]
        feats = [_numpy_features(self.threshold_features, x[2], x[3], x[4], self.v_rev_) for x in ins]
        self._feat, self._coef, self.threshold_ = _ThresholdFit.fit(self.threshold, self.threshold_features, self.budget,
                                                                    self.margin, ds, feats)
        return self

    def _inputs(self, rec: Recording) -> tuple[np.ndarray, ...]:
        z, u = self.inputs_.batch(rec)
        dq = np.ascontiguousarray(rec.dq, dtype=np.float64)
        ddq = np.ascontiguousarray(_ddq_ref(rec) if "ddq_ref" in self.threshold_features else np.zeros_like(dq))
        tau = np.ascontiguousarray(rec.signal(self.inputs_.torque_signal) if "tau" in self.threshold_features
                                   else np.zeros_like(dq), dtype=np.float64)
        dt = np.zeros(rec.n_samples)
        dt[1:] = np.diff(rec.t)
        return np.ascontiguousarray(z), np.ascontiguousarray(u), dq, ddq, tau, dt

    def _state(self) -> tuple[np.ndarray, ...]:
        nj = self.inputs_.nj
        x = np.zeros((nj, 3))
        x[:, 2] = self.b0_
        return x, np.zeros(nj), np.array([0, self._hold_n + 1, 0, 1], dtype=np.int64), np.zeros(1, dtype=np.int64)

    def _run(self, ins: tuple[np.ndarray, ...], state: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z, u, dq, ddq, tau, dt = ins
        x, u_prev, counters, started = self._state() if state is None else state
        n = z.shape[0]
        score, d = np.empty(n), np.empty_like(z)
        _kernels.bias_kalman_run(z, u, dq, ddq, tau, self._feat, self._coef, self.v_rev_, self.K_free_,
                                 self.K_frozen_, self._a_free, np.ones_like(self._a_free), dt, self._hold_n,
                                 self._max_freeze_n, x, u_prev, counters, started, score, d)
        return score, d, x[:, 2].copy()

    def _subset(self, ins: tuple[np.ndarray, ...], idx: np.ndarray, recording: Recording) -> tuple[np.ndarray, ...]:
        sub = list(super()._subset(ins, idx, recording))
        sub[5] = np.concatenate([[0.0], np.diff(recording.t[idx])])  # a gap is one longer interval
        return tuple(sub)

    def residual(self, recording: Recording) -> np.ndarray:
        """The external torque estimate ``d``, shape (N, nj) [N m]."""
        return self._signal(recording)

    def _new_stream(self) -> "BiasKalmanStream":
        return BiasKalmanStream(self)

    def _rebuild(self, state: Any, path: Path | None) -> None:
        self.inputs_ = ObserverInputs(self.model, "link", self.friction, self.reported_stiffness)

    def __repr__(self) -> str:
        return f"BiasKalmanDetector(q_d={self.q_d}, q_b={self.q_b}, tau_d={self.tau_d}, threshold={self.threshold!r})"


class BiasKalmanStream(StreamingDetector):
    """Streaming form of `BiasKalmanDetector`; a gap is predicted over its whole length with the same gains."""

    def __init__(self, det: BiasKalmanDetector) -> None:
        self.det = det
        self.state = det._state()
        self.inputs = _SampleInputs(det, det.inputs_.nj, det.inputs_.torque_signal)
        self._score = np.empty(1)
        self._d = np.empty((1, det.inputs_.nj))
        self._t: float | None = None
        self._decision = False
        self._last = float("nan")
        self.fault = False
        self.n_dropped = 0

    def last_score(self) -> float:
        return self._last

    def step(self, sample: Sample) -> bool:
        zu = self.det.inputs_.step(sample)
        feats = self.inputs.read(sample) if zu is not None else None
        t = sample.t
        if feats is None or not math.isfinite(t) or (self._t is not None and t <= self._t):
            self.fault = True
            self.n_dropped += 1
            return self._decision
        z, u = (np.asarray(v, dtype=np.float64)[None] for v in zu)
        dt = np.array([0.0 if self._t is None else t - self._t])
        d = self.det
        x, u_prev, counters, started = self.state
        _kernels.bias_kalman_run(z, u, feats[0], feats[1], feats[2], d._feat, d._coef, d.v_rev_, d.K_free_,
                                 d.K_frozen_, d._a_free, np.ones_like(d._a_free), dt, d._hold_n, d._max_freeze_n,
                                 x, u_prev, counters, started, self._score, self._d)
        self.inputs.commit()
        self._t = t
        self.fault = False
        self._last = float(self._score[0])
        self._decision = self._last > 1.0
        return self._decision

