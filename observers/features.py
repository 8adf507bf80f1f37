"""The state features of a threshold, built in one place for every detector of the package, and their fit.

A state-dependent threshold (`observers.DynamicThreshold`, and the compiled
recursions of `observers.adaptive` and `observers.bias_kalman`) is linear in
non-negative features of the operating state, per joint ``j``:

==================  ===============================================================
name                feature of joint ``j``
==================  ===============================================================
``"1"``             1, the constant term (always included)
``"dq"``            ``|q'_j|`` [rad/s]
``"ddq_ref"``       ``|q''_ref,j|`` [rad/s^2]: the recording's ``ddq_ref``, else the
                    backward difference of ``dq_ref`` (`reference_acceleration`;
                    causal, 0 at the first sample); ``ddq_fallback=False``: the
                    recording's ``ddq_ref`` only (the observer detectors')
``"tau"``           ``|tau_j|``: the torque the residual reads (``tau_J``, ``tau_m``)
                    [N m]
``"reversal"``      ``exp(-|q'_j| / v_rev,j)``: near 1 where the velocity changes
                    sign and friction switches; ``v_rev`` per joint from the
                    calibration data (`velocity_scale`) or the caller
any other name      ``|s_j|`` of that per-joint signal of the recording (a field or
                    one of its extras)
==================  ===============================================================

- `feature_matrix`: the features of a whole recording, shape (N, nj, nf),
  for tuning a threshold and for the batch scores;
- `SampleFeatures`: the same features of one streaming sample, shape
  (nj, nf), with the history the reference acceleration needs; a sample
  whose features are missing or non-finite gives None and leaves that
  history as it was; it works in Python floats (the robot's rate), with the
  operations of `feature_values` on the same values;
- `feature_values`: the columns from the state signals of a recording
  (N, nj) or of a sample (nj,), as arrays.

The compiled recursions evaluate the same features from ``(q', q''_ref,
tau)`` themselves (`observers._kernels`, feature codes `FEATURE_CODES`), so
that batch and stream agree bit for bit; they read those signals through
`state_signals` (a recording) and, for a sample, the adaptive stream's own
compiled step (`observers._kernels.adaptive_stream_step`) or
`SampleFeatures.read` (the bias-augmented Kalman stream), and
`tune_threshold` fits their constant or CasADi-tuned threshold on
`feature_values`.
"""

from __future__ import annotations

import copy
import math
from typing import Any, Mapping, Sequence

import numpy as np

from vsadyn.errors import ConfigError, SignalError
from vsadyn.recording import Recording, Sample, causal_velocity

from . import _kernels
from .base import per_joint, sample_signal
from .thresholds import ConstantThreshold, DynamicThreshold

__all__ = [
    "feature_matrix",
    "feature_values",
    "state_signals",
    "SampleFeatures",
    "reference_acceleration",
    "with_reference_acceleration",
    "velocity_scale",
    "check_features",
    "tune_threshold",
    "STATE_FEATURES",
    "FEATURE_CODES",
    "V_REV_SHARE",
]

#: the features the compiled recursions know, and their threshold's default
STATE_FEATURES = ("1", "dq", "ddq_ref", "tau", "reversal")
#: feature name -> the compiled recursions' code (`observers._kernels`)
FEATURE_CODES = _kernels.FEATURE_CODES
#: v_rev = this share of the 90 % quantile of |q'| on the calibration data
V_REV_SHARE = 0.05
#: the features read from the state signals (q', q''_ref, tau); any other name is a signal of its own
_STATE_NAMES = frozenset(STATE_FEATURES)
_isfinite = math.isfinite


# ------------------------------------------------------------------- recordings
def reference_acceleration(rec: Recording, fallback: bool = True) -> np.ndarray:
    """``q''_ref`` of a recording: its ``ddq_ref``, else the backward difference of ``dq_ref`` (0 at the first sample).

    Parameters
    ----------
    rec : vsadyn.Recording
    fallback : bool
        Differentiate ``dq_ref`` where the recording has no ``ddq_ref`` (False: its ``ddq_ref`` or an error).

    Returns
    -------
    ndarray, shape (N, nj)
        Reference acceleration [rad/s^2] (the recording's own array where it has one).

    Raises
    ------
    SignalError
        The recording has neither ``ddq_ref`` nor ``dq_ref`` (no ``ddq_ref`` with ``fallback=False``).
    """
    if rec.ddq_ref is not None:
        return rec.ddq_ref
    if not fallback:
        return rec.signal("ddq_ref")  # raises, naming the signals it has
    if rec.dq_ref is None:
        raise SignalError(f"recording {rec.meta.get('name', '?')!r} has neither ddq_ref nor dq_ref, which the "
                          "state-dependent threshold needs (feature 'ddq_ref')")
    return causal_velocity(rec.dq_ref, rec.fs)


def with_reference_acceleration(rec: Recording) -> Recording:
    """A copy with ``ddq_ref`` = backward difference of ``dq_ref`` (causal; 0 at the first sample).

    Parameters
    ----------
    rec : vsadyn.Recording
        A recording with ``dq_ref`` [rad/s] (its own ``ddq_ref``, if any, is replaced).

    Returns
    -------
    vsadyn.Recording
        A shallow copy whose ``ddq_ref`` has shape (N, nj) [rad/s^2].

    Raises
    ------
    SignalError
        The recording has no ``dq_ref``.
    """
    if rec.dq_ref is None:
        raise SignalError(f"recording {rec.meta.get('name', '?')!r} has no dq_ref to differentiate")
    out = copy.copy(rec)
    out.ddq_ref = causal_velocity(rec.dq_ref, rec.fs)
    return out


def state_signals(rec: Recording, names: Sequence[str], torque_signal: str, need_tau: bool = False,
                  ddq_fallback: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The state signals the features ``names`` are formed from, as contiguous float64 arrays.

    Parameters
    ----------
    rec : vsadyn.Recording
    names : sequence of str
        Feature names (see the module docstring).
    torque_signal : str
        The torque the residual reads (``"tau_J"``, ``"tau_m"``): the ``"tau"`` feature.
    need_tau : bool
        Read the torque even when no feature needs it (an adaptation term does).
    ddq_fallback : bool
        Without ``ddq_ref``, ``q''_ref`` is the backward difference of ``dq_ref`` (`reference_acceleration`).

    Returns
    -------
    dq : ndarray, shape (N, nj)
        Link velocity [rad/s].
    ddq : ndarray, shape (N, nj)
        Reference acceleration [rad/s^2] (`reference_acceleration`); zeros when ``"ddq_ref"`` is not a feature.
    tau : ndarray, shape (N, nj)
        The torque signal [N m]; zeros when neither a feature nor ``need_tau`` asks for it.

    Raises
    ------
    SignalError
        A signal that a feature needs is missing.
    """
    dq = np.ascontiguousarray(rec.dq, dtype=np.float64)
    ddq = np.ascontiguousarray(reference_acceleration(rec, ddq_fallback) if "ddq_ref" in names
                               else np.zeros_like(dq))
    tau = np.ascontiguousarray(rec.signal(torque_signal) if ("tau" in names or need_tau) else np.zeros_like(dq),
                               dtype=np.float64)
    return dq, ddq, tau


def feature_values(names: Sequence[str], dq: np.ndarray, ddq: np.ndarray, tau: np.ndarray,
                   v_rev: np.ndarray | None = None, signals: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
    """The features ``names`` of the state signals, one column each (see the module docstring).

    Parameters
    ----------
    names : sequence of str
        Feature names.
    dq, ddq, tau : ndarray, shape (N, nj) or (nj,)
        Link velocity [rad/s], reference acceleration [rad/s^2] and torque [N m] (`state_signals`,
        `SampleFeatures.read`); a signal no feature uses may be zeros.
    v_rev : ndarray, shape (nj,), optional
        Velocity scale of ``"reversal"`` [rad/s]; needed only for that feature.
    signals : mapping of str to ndarray, optional
        The other per-joint signals among ``names``, of the shape of ``dq``.

    Returns
    -------
    ndarray, shape dq.shape + (nf,)
        Non-negative features, in the order of ``names``.

    Raises
    ------
    ConfigError
        ``"reversal"`` without ``v_rev``, or a name that is neither a state feature nor in ``signals``.
    """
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
        elif n == "reversal":
            if v_rev is None:
                raise ConfigError("features: 'reversal' needs the velocity scale v_rev [rad/s] per joint; this "
                                  "detector has none (use the features of observers.STATE_FEATURES with an "
                                  "adaptive detector, or drop 'reversal')")
            cols.append(np.exp(-np.abs(dq) / v_rev))
        elif signals is not None and n in signals:
            cols.append(np.abs(signals[n]))
        else:
            raise ConfigError(f"features: expected {list(STATE_FEATURES)} or a signal of the recording, got {n!r}")
    return np.stack(cols, axis=-1)


def feature_matrix(rec: Recording, names: Sequence[str], torque_signal: str, v_rev: np.ndarray | None = None,
                   ddq_fallback: bool = True) -> np.ndarray:
    """The features ``names`` at every sample of a recording.

    Parameters
    ----------
    rec : vsadyn.Recording
    names : sequence of str
        Feature names (see the module docstring).
    torque_signal : str
        The torque the residual reads: the ``"tau"`` feature.
    v_rev : ndarray, shape (nj,), optional
        Velocity scale of ``"reversal"`` [rad/s].
    ddq_fallback : bool
        Without ``ddq_ref``, ``q''_ref`` is the backward difference of ``dq_ref`` (False: an error).

    Returns
    -------
    ndarray, shape (N, nj, nf)
        Non-negative features, in the order of ``names``.

    Raises
    ------
    SignalError
        A signal that a feature needs is missing.
    ConfigError
        ``"reversal"`` without ``v_rev``.
    """
    dq, ddq, tau = state_signals(rec, names, torque_signal, ddq_fallback=ddq_fallback)
    signals = {n: rec.signal(n) for n in names if n not in _STATE_NAMES}
    return feature_values(names, dq, ddq, tau, v_rev, signals)


# ---------------------------------------------------------------------- samples
class SampleFeatures:
    """The features of one streaming sample, as `feature_matrix` forms them for a recording.

    ``q''_ref`` is the sample's ``ddq_ref`` or, without one, ``(dq_ref - dq_ref
    of the last committed sample) fs`` (0 at the first): the backward
    difference of `reference_acceleration` over the samples the stream used
    (``ddq_fallback=False``: the sample's ``ddq_ref`` or a dropped sample).
    `read`, `columns` and `row` stage the sample's ``dq_ref``; `commit` (once the whole
    step has succeeded) makes it the history, so a dropped sample leaves it as
    it was.

    A stream runs at the robot's rate, so one sample is worked in Python
    floats (a few joints; NumPy's per-call cost would dominate): `columns`
    forms the columns of `feature_values` with the same operations (``abs``,
    ``exp``) on the same values, `row` the same as an (nj, nf) array; `read`
    gives the state signals as rows for a compiled recursion, which forms the
    features itself.

    Parameters
    ----------
    names : sequence of str
        Feature names (see the module docstring).
    nj : int
        Number of joints.
    fs : float
        Sampling rate of the training data [Hz] (the reference acceleration's difference).
    torque_signal : str
        The torque the residual reads: the ``"tau"`` feature.
    need_dq, need_tau : bool
        Read ``q'`` and the torque even when no feature needs them (a compiled recursion does).
    v_rev : ndarray, shape (nj,), optional
        Velocity scale of ``"reversal"`` [rad/s] (`row` only).
    ddq_fallback : bool
        Without ``ddq_ref``, difference ``dq_ref`` (False: the sample is dropped).
    """

    def __init__(self, names: Sequence[str], nj: int, fs: float, torque_signal: str, need_dq: bool = False,
                 need_tau: bool = False, v_rev: np.ndarray | None = None, ddq_fallback: bool = True) -> None:
        self.names = tuple(names)
        self.nj = nj
        self.fs = float(fs)
        self.torque_signal = torque_signal
        self.v_rev = None if v_rev is None else [float(v) for v in v_rev]
        self.ddq_fallback = ddq_fallback
        self.need_dq = need_dq or "dq" in self.names or "reversal" in self.names
        self.need_dd = "ddq_ref" in self.names
        self.need_tau = need_tau or "tau" in self.names
        self.others = tuple(n for n in self.names if n not in _STATE_NAMES)
        self.prev_dq_ref: list[float] | None = None
        self._pending: list[float] | None = None
        self._shape = (nj,)
        self._zeros = [0.0] * nj
        self._ones = [1.0] * nj

    def value(self, s: Sample, name: str) -> list[float] | None:
        """The signal ``name`` of the sample as nj Python numbers; None when missing, misshapen or non-finite."""
        v = sample_signal(s, name)
        if v is None:
            return None
        if type(v) is not np.ndarray or v.shape != self._shape:
            try:
                v = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                return None
            if v.shape != self._shape:
                return None
        x = v.tolist()
        for e in x:
            if not _isfinite(e):
                return None
        return x

    def _signals(self, s: Sample) -> tuple[list, list, list, dict] | None:
        """``(dq, ddq, tau, others)`` as lists of nj numbers (zeros where not needed), or None; stages dq_ref."""
        zeros = self._zeros
        dq = zeros
        if self.need_dq:
            dq = self.value(s, "dq")
            if dq is None:
                return None
        ddq = zeros
        ref = None
        if self.need_dd:
            if s.ddq_ref is not None or not self.ddq_fallback:
                ddq = self.value(s, "ddq_ref")
            else:
                ref = self.value(s, "dq_ref")
                if ref is None:
                    return None
                prev, fs = self.prev_dq_ref, self.fs
                ddq = zeros if prev is None else [(r - p) * fs for r, p in zip(ref, prev)]
            if ddq is None:
                return None
        tau = self.value(s, self.torque_signal) if self.need_tau else zeros
        if tau is None:
            return None
        others = {}
        for n in self.others:
            v = self.value(s, n)
            if v is None:
                return None
            others[n] = v
        self._pending = ref
        return dq, ddq, tau, others

    def read(self, s: Sample) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]] | None:
        """The sample's state signals, or None when one that is needed is missing or non-finite.

        Returns
        -------
        dq, ddq, tau : ndarray, shape (nj,)
            Link velocity [rad/s], reference acceleration [rad/s^2], torque [N m] (float64); zeros where not
            needed.
        signals : dict of str to ndarray, shape (nj,)
            The other per-joint signals among the features.
        """
        sig = self._signals(s)
        if sig is None:
            return None
        dq, ddq, tau, others = sig
        return (np.array(dq, dtype=np.float64), np.array(ddq, dtype=np.float64), np.array(tau, dtype=np.float64),
                {n: np.array(v, dtype=np.float64) for n, v in others.items()})

    def columns(self, s: Sample) -> list[list[float]] | None:
        """The features of the sample, ``columns[f][j]`` for feature ``f`` and joint ``j`` (nf lists of nj numbers,
        the columns `feature_values` forms); None as for `read`."""
        sig = self._signals(s)
        if sig is None:
            return None
        dq, ddq, tau, others = sig
        cols = []
        for n in self.names:
            if n == "1":
                cols.append(self._ones)
            elif n == "dq":
                cols.append([abs(x) for x in dq])
            elif n == "ddq_ref":
                cols.append([abs(x) for x in ddq])
            elif n == "tau":
                cols.append([abs(x) for x in tau])
            elif n == "reversal":
                if self.v_rev is None:
                    raise ConfigError("features: 'reversal' needs the velocity scale v_rev [rad/s] per joint")
                cols.append([math.exp(-abs(x) / v) for x, v in zip(dq, self.v_rev)])
            else:
                cols.append([abs(x) for x in others[n]])
        return cols

    def row(self, s: Sample) -> np.ndarray | None:
        """The features of the sample as an array, shape (nj, nf) (`feature_values` of its state); None as for
        `read`."""
        cols = self.columns(s)
        return None if cols is None else np.array(list(zip(*cols)), dtype=np.float64).reshape(self.nj, len(cols))

    def commit(self) -> None:
        """Keep the last read sample's ``dq_ref`` as the history (call once the whole step has succeeded)."""
        if self._pending is not None:
            self.prev_dq_ref = self._pending


# -------------------------------------------------------------------------- fit
def velocity_scale(v_rev: Any, free: Sequence[Recording], nj: int) -> np.ndarray:
    """``v_rev`` per joint: the caller's, or `V_REV_SHARE` of the 90 % quantile of ``|q'|`` on ``free``.

    Parameters
    ----------
    v_rev : float, array_like of shape (nj,), or None
        The caller's scale [rad/s]; None: from the data.
    free : sequence of vsadyn.Recording
        Collision-free calibration data.
    nj : int

    Returns
    -------
    ndarray, shape (nj,)
        Velocity scale [rad/s], at least 1e-9.
    """
    if v_rev is not None:
        return per_joint("v_rev", v_rev, nj)
    dq_all = np.concatenate([np.abs(f.dq) for f in free])
    return np.maximum(V_REV_SHARE * np.quantile(dq_all, 0.9, axis=0), 1e-9)


def check_features(features: Sequence[str]) -> tuple[str, ...]:
    """``features`` as a tuple, checked for a compiled recursion: distinct names of `STATE_FEATURES` with ``"1"``.

    Raises
    ------
    ConfigError
        An unknown or repeated name, or no constant term.
    """
    f = tuple(features)
    bad = [x for x in f if x not in FEATURE_CODES]
    if bad or "1" not in f or len(set(f)) != len(f):
        raise ConfigError(f"features: expected distinct names from {list(FEATURE_CODES)} including '1', "
                          f"got {list(f)}")
    return f


def tune_threshold(kind: str, names: tuple[str, ...], fp_share: float, margin: float, residuals: list[np.ndarray],
                   features: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, ConstantThreshold | DynamicThreshold]:
    """A compiled recursion's threshold: the constant envelope or the CasADi-tuned dynamic threshold.

    Parameters
    ----------
    kind : {"constant", "dynamic"}
    names : tuple of str
        The features (``("1",)`` for a constant threshold).
    fp_share : float in [0, 1)
        Share of false-positive samples allowed on the training data (``"dynamic"``).
    margin : float
        The threshold's multiplier after tuning.
    residuals : list of ndarray, shape (N_i, nj)
        Collision-free training residuals [N m].
    features : list of ndarray, shape (N_i, nj, nf)
        Their features (`feature_values`; ``"dynamic"`` only).

    Returns
    -------
    feat : ndarray of int64, shape (nf,)
        The features' kernel codes (`FEATURE_CODES`; ``[0]`` for a constant threshold).
    coef : ndarray, shape (nj, nf)
        The coefficients [N m per unit of each feature], margin included.
    threshold : ConstantThreshold or DynamicThreshold
        The fitted threshold object.
    """
    if kind == "constant":
        th = ConstantThreshold(margin=margin).fit([np.abs(r) for r in residuals])
        return np.array([0], dtype=np.int64), th.eps_[:, None].copy(), th
    th = DynamicThreshold(fp_share=fp_share, margin=margin, features=names).fit([np.abs(r) for r in residuals],
                                                                                 features)
    codes = np.array([FEATURE_CODES[n] for n in names], dtype=np.int64)
    return codes, th.coef_.copy(), th
