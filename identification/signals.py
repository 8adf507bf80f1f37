"""Offline signal processing for identification (zero-phase: it looks into the future).

Identification runs offline on whole recordings, so zero-phase filtering and
central differences are allowed here; no detector may use these functions on
line. Defaults (documented cut-offs):

- positions, velocities and torques are low-pass filtered with a 4th-order
  Butterworth filter run forwards and backwards (``scipy.signal.sosfiltfilt``,
  8th-order magnitude, no phase lag) at ``cutoff`` = 20 Hz, well above the
  excitation's highest harmonic (0.5 Hz) and the point-to-point motion's
  content, and below the noise-dominated band;
- velocities and accelerations are central differences of the filtered
  positions (the filter bounds the noise gain of the differentiation);
- measured torques (``tau_J``, ``tau_m``) are *not* filtered by default
  (``filter_torque=False``): they are the regression's left-hand side, where
  white noise only adds variance, whereas filtering would smear the friction
  torque's sharp change at velocity reversals while the friction model is
  evaluated on the (filtered) velocity, a bias;
- ``trim`` = 0.5 s at each end of a recording is dropped after filtering, where
  the filter's start-up transient lives;
- the filtered signals are then decimated by ``decimate`` (default 5, i.e.
  200 Hz, still 10 x the cut-off) to shorten the regression.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from vsadyn.errors import DimensionError, NonFiniteError, TimeAxisError

__all__ = ["FilterSpec", "lowpass", "differentiate", "ProcessedSignals", "process_recording"]


@dataclass(frozen=True)
class FilterSpec:
    """How recordings are filtered and differentiated offline.

    Parameters
    ----------
    cutoff : float
        Low-pass cut-off frequency [Hz] (-3 dB of one pass of the Butterworth filter).
    order : int
        Butterworth order of one pass (the zero-phase filter has twice this order).
    trim : float
        Duration dropped at each end after filtering [s].
    decimate : int
        Keep every ``decimate``-th sample after filtering.
    filter_torque : bool
        Low-pass the measured torques too (default: keep them raw).
    """

    cutoff: float = 20.0
    order: int = 4
    trim: float = 0.5
    decimate: int = 5
    filter_torque: bool = False

    def to_dict(self) -> dict:
        return {"cutoff": self.cutoff, "order": self.order, "trim": self.trim, "decimate": self.decimate,
                "filter_torque": self.filter_torque}


def _finite(name: str, x: np.ndarray) -> None:
    bad = ~np.isfinite(x)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise NonFiniteError(f"{name}: expected finite values, got NaN or inf at sample {int(idx[0])}")


def lowpass(x: np.ndarray, fs: float, cutoff: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0.

    Parameters
    ----------
    x : ndarray, shape (N,) or (N, nj)
        Signal sampled at ``fs``.
    fs : float
        Sampling rate [Hz].
    cutoff : float
        Cut-off frequency [Hz], below ``fs / 2``.
    order : int
        Order of one pass.

    Returns
    -------
    ndarray, same shape as ``x``.
    """
    x = np.asarray(x, dtype=np.float64)
    _finite("signal", x)
    if not 0 < cutoff < fs / 2:
        raise DimensionError(f"cutoff: expected 0 < cutoff < fs/2 = {fs / 2} Hz, got {cutoff}")
    sos = scipy.signal.butter(order, cutoff, fs=fs, output="sos")
    padlen = 3 * (2 * len(sos) + 1)
    if x.shape[0] <= padlen:
        raise DimensionError(f"signal: expected more than {padlen} samples to filter, got {x.shape[0]}")
    return scipy.signal.sosfiltfilt(sos, x, axis=0)


def differentiate(x: np.ndarray, fs: float) -> np.ndarray:
    """Central-difference derivative along axis 0 (one-sided at the ends), same shape as ``x``.

    Parameters
    ----------
    x : ndarray, shape (N,) or (N, nj)
    fs : float
        Sampling rate [Hz].
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 3:
        raise DimensionError(f"signal: expected at least 3 samples to differentiate, got {x.shape[0]}")
    return np.gradient(x, 1.0 / fs, axis=0, edge_order=2)


@dataclass
class ProcessedSignals:
    """Filtered, differentiated and decimated signals of one or more recordings.

    All arrays have shape (N, nj) except ``t`` (N,); N counts the kept samples.
    ``q, dq, ddq`` link side [rad, rad/s, rad/s^2]; ``theta, dtheta, ddtheta``
    motor side; ``deflection = theta - q`` [rad]; ``tau_J`` and ``tau_m`` [N m]
    (``None`` when the recording lacks the signal); ``level`` the stiffness level.
    ``segment`` (N,) numbers the source recording and ``index`` (N,) gives each
    kept sample's index in it.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    theta: np.ndarray | None
    dtheta: np.ndarray | None
    ddtheta: np.ndarray | None
    deflection: np.ndarray | None
    tau_J: np.ndarray | None
    tau_m: np.ndarray | None
    level: np.ndarray | None
    segment: np.ndarray
    index: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def concatenate(parts: list["ProcessedSignals"]) -> "ProcessedSignals":
        """Join processed segments (their ``segment`` numbers are renumbered in order)."""
        if not parts:
            raise DimensionError("processed signals: expected at least one segment, got none")
        kw = {}
        for name in ("t", "q", "dq", "ddq", "theta", "dtheta", "ddtheta", "deflection", "tau_J", "tau_m", "level",
                     "index"):
            vals = [getattr(p, name) for p in parts]
            kw[name] = None if any(v is None for v in vals) else np.concatenate(vals, axis=0)
        kw["segment"] = np.concatenate([np.full(p.n_samples, i) for i, p in enumerate(parts)])
        return ProcessedSignals(**kw)


def process_recording(rec, spec: FilterSpec = FilterSpec()) -> ProcessedSignals:
    """Filter, differentiate, trim and decimate one `vsadyn.Recording` for offline identification.

    Velocities and accelerations come from the filtered positions ``q`` and
    ``theta`` (the recording's causal ``dq``/``dtheta`` estimates lag and are
    not used). Torques are kept raw unless ``spec.filter_torque``, in which
    case they get the same (zero-delay) filter.

    Parameters
    ----------
    rec : Recording
        Collision-free motion with ``q`` (and ``theta``, ``tau_J``, ``tau_m`` where present).
    spec : FilterSpec
        The filtering.

    Returns
    -------
    ProcessedSignals
        Time, positions, velocities, accelerations, torques and the spring's deflection, decimated.

    Raises
    ------
    DimensionError
        The recording is shorter than the filter's start-up plus twice ``trim``.
    NonFiniteError
        A signal holds NaN or inf samples.
    """
    fs = float(rec.fs)
    n = rec.n_samples
    k_trim = int(round(spec.trim * fs))
    need = 2 * k_trim + 3 * (2 * spec.order + 1) + 2
    if n <= need:
        raise DimensionError(
            f"recording {rec.meta.get('name', '?')!r}: too short, expected more than {need} samples "
            f"({need / fs:.2f} s) for cut-off {spec.cutoff} Hz and trim {spec.trim} s, got {n}"
        )
    t = np.asarray(rec.t)
    # each sample must sit in its slot of the uniform grid: a loop's jitter of a fraction of a period is
    # accepted (the filters treat the samples as uniform), a gap or a different rate is not
    slot = t - t[0] - np.arange(n) / fs
    if n > 1 and np.max(np.abs(slot - np.median(slot))) >= 0.5 / fs:
        raise TimeAxisError(f"t: expected uniform sampling at fs = {fs} Hz for filtering (each time stamp within "
                            f"half a period of its slot), got a deviation of {np.max(np.abs(slot)) * fs:.2f} periods")

    def filt(name: str, x):
        if x is None:
            return None
        x = np.asarray(x, dtype=np.float64)
        _finite(name, x)
        return lowpass(x, fs, spec.cutoff, spec.order)

    q = filt("q", rec.q)
    dq = differentiate(q, fs)
    ddq = differentiate(dq, fs)
    theta = filt("theta", rec.theta)
    dtheta = ddtheta = defl = None
    if theta is not None:
        dtheta = differentiate(theta, fs)
        ddtheta = differentiate(dtheta, fs)
        defl = theta - q
    if spec.filter_torque:
        tau_J = filt("tau_J", rec.tau_J)
        tau_m = filt("tau_m", rec.tau_m)
    else:
        tau_J = None if rec.tau_J is None else np.asarray(rec.tau_J, dtype=np.float64)
        tau_m = None if rec.tau_m is None else np.asarray(rec.tau_m, dtype=np.float64)
        for name, x in (("tau_J", tau_J), ("tau_m", tau_m)):
            if x is not None:
                _finite(name, x)
    keep = slice(k_trim, n - k_trim, max(int(spec.decimate), 1))
    lv = None if rec.stiffness_level is None else np.asarray(rec.stiffness_level)[keep]

    def cut(x):
        return None if x is None else x[keep]

    return ProcessedSignals(
        t=t[keep],
        q=cut(q),
        dq=cut(dq),
        ddq=cut(ddq),
        theta=cut(theta),
        dtheta=cut(dtheta),
        ddtheta=cut(ddtheta),
        deflection=cut(defl),
        tau_J=cut(tau_J),
        tau_m=cut(tau_m),
        level=lv,
        segment=np.zeros(t[keep].shape[0], dtype=int),
        index=np.arange(n)[keep],
    )
