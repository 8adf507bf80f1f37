"""Realism: how far the simulated realistic world is from a real cobot, with one residual pipeline on both.

What it shows
-------------
The free-motion residual of a model-based detector, measured the same way on
the real Doosan 6-DoF stream (`vsadyn.io.load_doosan_split`) and on the
operation session of a simulated world (``--scenario``, by default the
shipped ``studies/scenarios/realistic.json``), side by side per joint, and
how many of the statistics of the simulated arm fall within a factor 1.5 of
the range the Doosan's six joints span. A world a real cobot would recognise
has them all within. The ideal world (``--scenario ideal``: the plant has the
identified model's structure) shows the pipeline's own floor on the simulated
arm. With ``--acceleration reference`` a rigid model torque at the
controller's reference acceleration leaves the link's oscillation on its
springs in the residual, which a stiff cobot's has little of (its 1-10 Hz band).

The pipeline (the same code on both robots, at 100 Hz)
------------------------------------------------------
1. **The two streams.**

   - Doosan: the logged stream as it is (100 Hz, motor-current torque
     ``tau_cmd`` as ``tau_m``, the controller's model torque ``tau_dyn``), the
     README's split: the first 30 % of the rows to fit, the last 70 % to
     evaluate (`vsadyn.io.split_doosan`: an event that straddles the boundary
     belongs to neither part).
   - Simulator: the world's calibration session (``train_free``,
     ``excitation``, ``excitation_val``) identifies the arm as the comparison
     does (`studies.protocol.prepare_seed`, `studies.protocol.identify_arm`);
     the operation session's recordings (``test_collision`` and ``test_free``
     at levels 4, 3 and 2) are the stream. The robot's **model torque**
     ``tau_dyn`` is what a controller logs: the identified model's
     inverse-dynamics motor torque along the recorded state, `model_torque`,
     ``M(q) a_q + C(q, q') q' + g(q) + B a_theta`` with the payload the
     recordings declare (as the Doosan's ``tau_dyn`` includes its configured
     payload), no friction and no springs (the map below identifies the
     friction, and a rigid model's torque is what the springs transmit in
     steady state). By default (``--acceleration measured``) the
     accelerations are the recorded link and motor velocities' causal
     differences over one 100 Hz period: the link's oscillation on its series
     springs, which a stiff cobot does not have, is then in the model torque,
     as the elastic model of a variable-stiffness arm's controller has it.
     ``--acceleration reference`` takes the controller's reference
     acceleration ``q''_ref`` for both, as the Doosan's log suggests its own
     controller does (its ``tau_dyn`` is smooth: its first difference's spread
     is 0.5-4 % of its own on joints 1-5, and on those joints its changes
     follow the desired acceleration's, correlation 0.12-0.50 in magnitude,
     more than the measured one's, 0.00-0.35); on a stiff robot the two
     agree, on the simulated arm's springs the link's oscillation about the
     reference is then left in the residual (its 1-10 Hz band). The
     torque is the **motor-current channel** ``tau_m`` (the Doosan has no
     joint torque sensor). Every signal is brought from 1 kHz to 100 Hz by
     `decimate`: by default the causal mean of each block of 10 samples, time
     stamped at the block's last sample (a boxcar anti-alias filter, 4.5 ms
     of delay, that keeps white noise white); ``--decimation pick`` keeps every
     10th sample instead (a logger that reads the controller's values,
     aliasing included). A 100 Hz sample is labelled where any of its 10 was;
     the ground truth (contact force, true external torque) is left out, so
     the event windows open 50 ms before the label onset as on the Doosan.
     Each group of recordings of one split and level, in the order of the
     session clock, is one stream: its first 30 % (by time, the straddling
     recording cut by `vsadyn.io.split_doosan`) fits, the rest evaluates.

2. **One residual.** ``r = tau_m - (a tau_dyn + b + tau_f(q'))`` per joint,
   the torque map (`vsadyn.TorqueMap`) identified by least squares
   (`identification.fit_torque_map`) on the collision-free stretches of the
   fitting part, exactly as `studies.real.fit_map` does on the Doosan.
3. **Collision-free motion of the evaluation part**: the stretches at least
   ``--margin-s`` (0.5 s) from every event and at least ``--min-s`` (2 s)
   long, without dropped samples or drives-off time
   (`vsadyn.collision_free_segments`). Every statistic below is computed on
   those samples only ("free samples"), pooled over the stretches.
4. **Noise floor** per joint: ``sigma = std(diff r) / sqrt 2``, the first
   differences taken inside each stretch at 100 Hz (`noise_floor`); for
   white noise it is the noise's standard deviation.

The statistics, per joint (`residual_statistics`)
--------------------------------------------------
- ``q50`` ... ``q99.99``: the 50, 90, 99, 99.9 and 99.99 % quantiles of
  ``|r| / sigma`` over the free samples (``r`` as it is, not centred: an
  offset the map did not remove counts).
- ``kurtosis``: Pearson's kurtosis ``E[(r - mean)^4] / var^2`` of the free
  samples (3 for a Gaussian).
- ``std_over_floor``: ``std(r) / sigma`` (1 for white noise).
- ``band <0.1 Hz``, ``band 0.1-1 Hz``, ``band 1-10 Hz``, ``band >10 Hz``: the
  shares of the residual's variance in these bands (`band_shares`): each
  evaluation stream's residual, centred on the free samples' mean, its other
  samples bridged by straight lines between the means of the 0.25 s of free
  samples on either side (so a bridge adds almost no power of its own), split
  into the four bands exactly by its discrete cosine transform (type II, the
  even-extended periodogram, so no wrap-around edge; bin ``k`` is at ``k fs /
  (2 N)``); each band's power is summed over the free samples and the shares
  normalised to sum to 1. On a stream without events this is Parseval's
  decomposition of its variance; a stream's mean offset from the others is in
  the lowest band. (The Doosan's collision-free stretches last 2-16 s,
  median 4 s, too short for a Welch estimate below 0.1 Hz.)
- ``acf_1e_s``: the autocorrelation's 1/e time [s] (`acf_time`): the
  autocorrelation of ``r`` minus the free samples' mean, the lagged products
  taken inside each stretch and pooled, and the first lag where it falls
  below 1/e, interpolated linearly between lags (white noise: 6.3 ms); where
  it stays above up to `ACF_MAX_LAG_S` (5 s) it is reported as 5 s, marked
  censored.
- ``r2_state``: the share of the residual's variance that the joint's own
  state explains (`state_r2`): the in-sample ``R^2`` of a least-squares fit
  of ``r`` on ``1, sgn q', q', |q''_ref|, sin q, cos q, |tau_m|`` over the free
  samples (``q''_ref`` the causal backward difference of ``q'_ref``, as the
  thresholds read it, `observers.with_reference_acceleration`).

And per robot, the **operating point** of the constant-threshold residual:
``Res-const`` of the method registry (`observers.TorqueMapResidualDetector`,
``threshold="constant"``, built by `studies.real.build_detector` on the same
map), its threshold tuned on the fitting part, evaluated on the whole
evaluation part with `vsadyn.metrics.evaluate_detector` (alarms that hold
1 s, windows that open 50 ms before the onset, releases within 300 ms, causal
filters of 0-100 ms): the shortest filter with at most 10 false alarms per
hour of motion (``FA_per_hour``, collisions and free motion together), its
false alarms per hour and its share of missed events (where no filter reaches
the budget: the 100 ms filter, marked). On the Doosan this is `studies.real`'s
Res-const row: 14 of 217 missed at 3.4 false alarms per hour.

Within
------
A statistic is **within** when every simulated joint's value lies within a
factor 1.5 of the range the Doosan's joints span (`is_within`): ``[min / 1.5,
max * 1.5]``. For a share ``p`` (the band shares, ``r2_state``, the missed
share) the factor applies to the odds ``p / (1 - p)``, which is the factor
on ``p`` for small shares and on ``1 - p`` for large ones (a 95 % share is
not within 1.5 of 70 %), and a share within 0.01 of the range is within
(`SHARE_SLACK`: differences below a percentage point are below what these
estimates resolve). The operating point's two numbers are single values on
the Doosan: their range is that value. The command's last line on stdout is
``{"within": N, "total": 15}``.

Run
---
::

    python -m studies.realism --data PATH/TO/doosan-6dof --out runs/realism [--quick] [--scenario FILE]
        [--seed N] [--scale F] [--decimation mean|pick] [--acceleration measured|reference]
        [--sim-data DIR] [--cache DIR] [--workers 2]

``--quick`` simulates the protocol at the comparison's quick scale (0.04:
3 min of operation session) and reads the whole Doosan stream; a full run
simulates 75 min of operation session and 13 min of calibration session.
Outputs in ``--out``: ``results.md`` (the side-by-side table), ``results.json``, ``figures/realism.png`` (the
quantile curves and the band shares of every joint of both robots) and
``identified_model.json`` (the simulated arm identified in the calibration
session). Generated datasets are cached under ``OUT/data`` unless
``--sim-data`` says otherwise (a ``studies.compare`` cache of the same world,
seed and scale is reused).
"""

from __future__ import annotations

import functools
import io
import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.fft import dct, idct

from identification import fit_torque_map
from observers import TorqueMapResidual, with_reference_acceleration
from vsadyn import (ArmModel, ConfigError, DimensionError, Recording, SignalError, __version__, collision_free_segments,
                    payload_runs)
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.dataset import load_dataset
from vsadyn.detector_io import from_jsonable
from vsadyn.events import runs
from vsadyn.fileio import atomic_write, atomic_write_json, atomic_write_text
from vsadyn.io import load_doosan_split, split_doosan
from vsadyn.io.doosan import TRAIN_FRACTION
from vsadyn.metrics import (
    MAX_FA_PER_HOUR_STREAM,
    PRE_ONSET_MS,
    RELEASE_MS,
    RESET_S,
    evaluate_detector,
    jsonable,
    operating_point,
)
from vsadyn.sim import load_worlds

from . import real, protocol
from .cells import add_backend_options, backend_options, check_backend_args, run_cells
from .markdown import fmt, table

__all__ = ["FORMAT", "FS", "QUANTILES", "BAND_EDGES_HZ", "ACF_MAX_LAG_S", "WITHIN_FACTOR", "SHARE_SLACK",
           "DECIMATIONS", "ACCELERATIONS", "STATISTICS", "BAND_NAMES", "BRIDGE_S", "MARGIN_S", "MIN_S",
           "backward_difference", "model_torque", "decimate", "split_streams", "free_mask", "noise_floor",
           "band_shares", "acf_time", "state_r2", "residual_statistics", "res_const_point", "robot_statistics",
           "is_within", "compare_robots", "render_markdown", "doosan_cell", "sim_cell", "run", "main"]

FORMAT = "studies.realism"
#: the rate both robots are compared at [Hz] (the Doosan's)
FS = 100.0
#: the quantiles of |r| / sigma
QUANTILES = (0.5, 0.9, 0.99, 0.999, 0.9999)
#: the band edges of the variance shares [Hz]: < 0.1, 0.1-1, 1-10, > 10
BAND_EDGES_HZ = (0.1, 1.0, 10.0)
#: a gap in the free samples is bridged between the means of this long a stretch on either side [s] (`band_shares`)
BRIDGE_S = 0.25
#: the longest lag of the autocorrelation [s]; a residual still correlated there reads this value (censored)
ACF_MAX_LAG_S = 5.0
#: a statistic is within when the simulated value lies within this factor of the Doosan's range
WITHIN_FACTOR = 1.5
#: a share (0-1) this close to the Doosan's range is within whatever its odds
SHARE_SLACK = 0.01
#: how 1 kHz signals become 100 Hz ones (`decimate`)
DECIMATIONS = ("mean", "pick")
#: the collision-free stretches of the statistics: this far from every event [s], at least this long [s]
MARGIN_S, MIN_S = real.FREE_MARGIN_S, real.FREE_MIN_S
#: the splits of the simulated operation session that form its stream
SIM_SPLITS = ("test_collision", "test_free")


def _qname(q: float) -> str:
    return f"q{100 * q:g}"


BAND_NAMES = ("band <0.1 Hz", "band 0.1-1 Hz", "band 1-10 Hz", "band >10 Hz")
#: every statistic of the table, in order: (key, what it is, kind: "value" or "share", per joint)
STATISTICS: tuple[tuple[str, str, str, bool], ...] = (
    *[(_qname(q), f"{100 * q:g} % quantile of abs(r) / sigma", "value", True) for q in QUANTILES],
    ("kurtosis", "kurtosis (Pearson, 3 for a Gaussian)", "value", True),
    ("std_over_floor", "std(r) / sigma", "value", True),
    *[(b, f"variance share, {b[5:]}", "share", True) for b in BAND_NAMES],
    ("acf_1e_s", "autocorrelation's 1/e time [s]", "value", True),
    ("r2_state", "R^2 of r on the joint's state", "share", True),
    ("FA_per_hour", "Res-const: false alarms per hour of motion", "value", False),
    ("missed_share", "Res-const: share of the events missed", "share", False),
)


# --------------------------------------------------------------------------- the simulated robot's logs
def backward_difference(v: np.ndarray, fs: float, window: int) -> np.ndarray:
    """The causal derivative of ``v`` (N, nj) over ``window`` samples: ``(v[k] - v[k - w]) fs / w``, shape (N, nj).

    The first samples use the stretch available (``(v[k] - v[0]) fs / k``), and 0 at ``k = 0``.
    """
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ConfigError(f"window: expected a positive number of samples, got {window!r}")
    v = np.asarray(v, dtype=np.float64)
    w = int(window)
    out = np.zeros_like(v)
    if v.shape[0] > w:
        out[w:] = (v[w:] - v[:-w]) * fs / w
    k = np.arange(1, min(w, v.shape[0]))
    out[k] = (v[k] - v[0]) * fs / k[:, None]
    return out


#: the accelerations the model torque is computed with (`model_torque`)
ACCELERATIONS = ("reference", "measured")


def model_torque(model: ArmModel, rec: Recording, acceleration: str = "reference", window: int = 1,
                 declared_payload: bool = True) -> np.ndarray:
    """A model's inverse-dynamics motor torque along a recording's state, what a controller logs as its model torque.

    ``tau_dyn = M(q) a_q + C(q, q') q' + g(q) + B a_theta``: the link dynamics
    (`vsadyn.ArmModel.inverse_dynamics`) plus the rotor inertia ``B`` (``model.rotor_inertia``),
    at the measured link position and velocity. With ``acceleration=
    "reference"`` (what the Doosan's log shows its controller does),
    ``a_q = a_theta = q''_ref``, the controller's reference acceleration; with
    ``"measured"``, the causal derivatives over ``window`` samples
    (`backward_difference`) of the recorded link velocity ``dq`` and motor
    velocity ``dtheta`` (``dq`` where the motor side is not recorded). No
    friction and no spring torque: the torque map fitted on it
    (`vsadyn.TorqueMap`) identifies the friction.

    Parameters
    ----------
    model : ArmModel
        The robot's model (e.g. the identified one).
    rec : Recording
        With ``q``, ``dq`` [rad, rad/s] and ``ddq_ref`` [rad/s^2] (``"reference"``), shape (N, nj).
    acceleration : {"reference", "measured"}
    window : int
        The derivative's span in samples (``"measured"``).
    declared_payload : bool
        Include the payload the recording declares (`vsadyn.payload_runs`),
        per stretch of one declaration, as a robot's controller includes its
        configured payload in its model torque (the Doosan's ``tau_dyn``); a
        recording without a declaration is the model as it is.

    Returns
    -------
    ndarray, shape (N, nj)
        The model torque [N m], link-referred.

    Raises
    ------
    SignalError
        The recording has no ``ddq_ref`` (``"reference"``).
    DimensionError
        Its joints are not the model's.
    """
    if acceleration not in ACCELERATIONS:
        raise ConfigError(f"acceleration: expected one of {list(ACCELERATIONS)}, got {acceleration!r}")
    if rec.n_joints != model.n_joints:
        raise DimensionError(f"recording {rec.meta.get('name', '?')!r}: expected {model.n_joints} joints (the "
                             f"model's), got {rec.n_joints}")
    if acceleration == "reference":
        if rec.ddq_ref is None:
            raise SignalError(f"recording {rec.meta.get('name', '?')!r}: expected the reference acceleration ddq_ref "
                              "to compute the model torque")
        ddq = ddtheta = np.asarray(rec.ddq_ref, dtype=np.float64)
    else:
        ddq = backward_difference(rec.dq, rec.fs, window)
        ddtheta = ddq if rec.dtheta is None else backward_difference(rec.dtheta, rec.fs, window)
    q, dq, ddq = (np.ascontiguousarray(a, dtype=np.float64) for a in (rec.q, rec.dq, ddq))
    out = np.empty_like(q)
    runs = payload_runs(rec) if declared_payload else None
    for a, b, payload in runs or [(0, q.shape[0], None)]:
        out[a:b] = model.inverse_dynamics(q[a:b], dq[a:b], ddq[a:b], payload=payload)
    return out + model.rotor_inertia * ddtheta


def decimate(rec: Recording, factor: int, method: str = "mean", signals: Sequence[str] = ("q", "dq", "q_ref",
             "dq_ref", "tau_m"), extras: Sequence[str] = ("tau_dyn",)) -> Recording:
    """A recording at ``fs / factor``: each block of ``factor`` samples becomes one, stamped at its last sample.

    Parameters
    ----------
    rec : Recording
        At ``fs`` [Hz]; ``signals`` and ``extras`` are carried (the others,
        ground truth included, are left out).
    factor : int
        Samples per block (10: 1 kHz to 100 Hz); a last incomplete block is dropped.
    method : {"mean", "pick"}
        ``"mean"``: each block's mean (a causal boxcar anti-alias filter, delay
        ``(factor - 1) / 2`` samples; white noise stays white, its std divided
        by ``sqrt(factor)``). ``"pick"``: the block's last sample (no filter).
    signals, extras : sequence of str
        The per-joint fields and the extras carried.

    Returns
    -------
    Recording
        ``label`` 1 where any sample of the block was labelled; ``valid``
        False where the kept sample (``"pick"``) or every sample of the block
        (``"mean"``) was invalid; ``meta`` with ``decimation`` added.
    """
    if method not in DECIMATIONS:
        raise ConfigError(f"decimation: expected one of {list(DECIMATIONS)}, got {method!r}")
    if isinstance(factor, bool) or not isinstance(factor, (int, np.integer)) or factor < 1:
        raise ConfigError(f"factor: expected a positive integer, got {factor!r}")
    n = rec.n_samples // int(factor)
    if n < 2:
        raise DimensionError(f"recording {rec.meta.get('name', '?')!r}: expected at least {2 * factor} samples to "
                             f"decimate by {factor}, got {rec.n_samples}")
    m = n * int(factor)
    last = np.arange(int(factor) - 1, m, int(factor))

    def block(a: np.ndarray) -> np.ndarray:
        if method == "pick":
            return np.array(a[last], dtype=np.float64)
        return a[:m].reshape(n, int(factor), *a.shape[1:]).mean(axis=1)

    kw: dict[str, Any] = {name: block(getattr(rec, name)) for name in signals if getattr(rec, name) is not None}
    ex = {name: block(rec.extras[name]) for name in extras if name in rec.extras}
    label = None if rec.label is None else rec.label[:m].reshape(n, int(factor)).max(axis=1).astype(np.int8)
    valid = None
    if rec.valid is not None:
        v = np.asarray(rec.valid[:m], dtype=bool).reshape(n, int(factor))
        valid = v[:, -1] if method == "pick" else v.any(axis=1)
        valid = None if valid.all() else valid
    meta = dict(rec.meta, decimation={"factor": int(factor), "method": method, "fs_in": float(rec.fs)})
    return Recording(t=np.array(rec.t[last], dtype=np.float64), label=label, valid=valid, extras=ex, meta=meta,
                     fs=float(rec.fs) / int(factor), **kw)


def split_streams(streams: Sequence[Sequence[Recording]], fraction: float = TRAIN_FRACTION
                  ) -> tuple[list[Recording], list[Recording]]:
    """The fitting and the evaluation parts of streams that are each a sequence of consecutive recordings.

    Each stream (e.g. one split and level of the operation session, in the
    order of its session clock) is cut at ``fraction`` of its duration: the
    recordings before the cut fit, those after it evaluate, and the one the
    cut falls in is split by `vsadyn.io.split_doosan` (an event across the cut
    belongs to neither part). Returns ``(fit, evaluate)``, lists of recordings
    (their ``meta["split"]`` kept).
    """
    if not (isinstance(fraction, (int, float)) and 0.0 < float(fraction) < 1.0):
        raise ConfigError(f"fraction: expected a number in (0, 1), got {fraction!r}")
    fit: list[Recording] = []
    evaluate: list[Recording] = []
    for stream in streams:
        total = sum(r.n_samples for r in stream)
        cut = float(fraction) * total
        start = 0
        for r in stream:
            stop = start + r.n_samples
            if stop <= cut:
                fit.append(r)
            elif start >= cut:
                evaluate.append(r)
            else:
                f = (cut - start) / r.n_samples
                k = int(np.floor(f * r.n_samples))
                if k <= 0:
                    evaluate.append(r)
                elif k >= r.n_samples:
                    fit.append(r)
                else:
                    try:
                        parts = split_doosan(r, f)
                    except ConfigError:  # an event across the cut fills one side: the recording evaluates
                        evaluate.append(r)
                        start = stop
                        continue
                    for part in (parts.train, parts.eval):
                        part.meta["split"] = r.meta.get("split")
                    fit.append(parts.train)
                    evaluate.append(parts.eval)
            start = stop
    return fit, evaluate


# --------------------------------------------------------------------------- the statistics
def free_mask(rec: Recording, margin_s: float = MARGIN_S, min_s: float = MIN_S) -> np.ndarray:
    """True at the samples of the collision-free stretches of a recording (`vsadyn.collision_free_segments`), (N,)."""
    mask = np.zeros(rec.n_samples, dtype=bool)
    for seg in collision_free_segments(rec, margin_s=margin_s, min_s=min_s):
        a, b = seg.meta["slice"]
        mask[a:b] = True
    return mask


def _check_pieces(residuals: Sequence[np.ndarray], masks: Sequence[np.ndarray]) -> tuple[list, list, int]:
    if len(residuals) != len(masks) or not residuals:
        raise DimensionError(f"expected as many masks as residuals (at least one), got {len(masks)} and "
                             f"{len(residuals)}")
    rs, ms = [], []
    nj = None
    for r, m in zip(residuals, masks):
        r = np.asarray(r, dtype=np.float64)
        r = r[:, None] if r.ndim == 1 else r
        m = np.asarray(m, dtype=bool)
        if r.ndim != 2 or m.shape != (r.shape[0],):
            raise DimensionError(f"residual of shape {r.shape} and mask of shape {m.shape}: expected (N, nj) and (N,)")
        if nj is not None and r.shape[1] != nj:
            raise DimensionError(f"expected residuals of {nj} joints, got {r.shape[1]}")
        nj = r.shape[1]
        rs.append(r)
        ms.append(m)
    if not any(m.sum() >= 3 for m in ms):
        raise SignalError("expected collision-free samples to compute the residual's statistics on; there are none")
    return rs, ms, int(nj)


def _stretches(masks: Sequence[np.ndarray]) -> list[tuple[int, int, int]]:
    """(piece, start, stop) of every run of the masks."""
    return [(i, int(a), int(b)) for i, m in enumerate(masks) for a, b in zip(*runs(m))]


def noise_floor(residuals: Sequence[np.ndarray], masks: Sequence[np.ndarray]) -> np.ndarray:
    """The high-frequency noise floor of a residual: ``std(diff r) / sqrt 2`` per joint, shape (nj,).

    Parameters
    ----------
    residuals : sequence of ndarray, shape (N_i, nj)
        The residual of each stream [its units].
    masks : sequence of ndarray of bool, shape (N_i,)
        Its free samples: the first differences are taken inside each run of them.
    """
    rs, ms, _ = _check_pieces(residuals, masks)
    d = [np.diff(rs[i][a:b], axis=0) for i, a, b in _stretches(ms) if b - a >= 2]
    if not d:
        raise SignalError("noise_floor: expected a run of at least two collision-free samples")
    return np.std(np.concatenate(d), axis=0) / math.sqrt(2.0)


def _bridge(x: np.ndarray, mask: np.ndarray, w: int) -> np.ndarray:
    """``x`` (N, nj) with every run of unmasked samples replaced by the straight line between the means of the
    up to ``w`` masked samples on either side (held constant before the first and after the last masked run)."""
    out = np.array(x, dtype=np.float64)
    n = out.shape[0]
    starts, ends = runs(~mask)
    for a, b in zip(starts, ends):
        left = out[max(0, a - w):a][mask[max(0, a - w):a]] if a > 0 else out[:0]
        right = out[b:b + w][mask[b:b + w]] if b < n else out[:0]
        lo = left.mean(axis=0) if left.shape[0] else None
        hi = right.mean(axis=0) if right.shape[0] else None
        if lo is None and hi is None:
            continue
        lo = hi if lo is None else lo
        hi = lo if hi is None else hi
        s = (np.arange(a, b) - (a - 1)) / float(b - a + 1)
        out[a:b] = lo + s[:, None] * (hi - lo)
    return out


def band_shares(residuals: Sequence[np.ndarray], masks: Sequence[np.ndarray], fs: float,
                edges_hz: Sequence[float] = BAND_EDGES_HZ) -> np.ndarray:
    """The shares of a residual's variance in frequency bands, on its free samples, shape (nj, len(edges) + 1).

    Each stream's residual, centred on the pooled mean of the free samples,
    has its other samples bridged by straight lines between the means of the
    `BRIDGE_S` (0.25 s) of free samples on either side and is split into the bands ``[0, e_0), [e_0, e_1), ...,
    [e_last, fs/2]`` exactly by its orthonormal DCT-II (bin ``k`` at ``k fs /
    (2 N)``); each band's power is summed over the free samples of every
    stream, and the shares normalised to sum to 1. On a stream that is all
    free, this is Parseval's decomposition of its variance.

    Parameters
    ----------
    residuals, masks
        As for `noise_floor`.
    fs : float
        Sampling rate [Hz].
    edges_hz : increasing sequence of float
        The band edges [Hz].
    """
    rs, ms, nj = _check_pieces(residuals, masks)
    e = np.asarray(edges_hz, dtype=np.float64)
    if e.ndim != 1 or np.any(np.diff(e) <= 0) or np.any(e <= 0):
        raise ConfigError(f"edges_hz: expected increasing positive edges, got {list(edges_hz)}")
    mu = np.concatenate([r[m] for r, m in zip(rs, ms)]).mean(axis=0)
    power = np.zeros((nj, e.size + 1))
    for r, m in zip(rs, ms):
        if not m.any():
            continue
        n = r.shape[0]
        x = _bridge(r - mu, m, max(1, round(BRIDGE_S * fs)))
        c = dct(x, type=2, norm="ortho", axis=0)
        band = np.searchsorted(e, np.arange(n) * fs / (2.0 * n), side="right")
        for b in range(e.size + 1):
            sel = band == b
            if sel.any():
                comp = idct(np.where(sel[:, None], c, 0.0), type=2, norm="ortho", axis=0)
                power[:, b] += np.sum(comp[m] ** 2, axis=0)
    tot = power.sum(axis=1, keepdims=True)
    return np.divide(power, tot, out=np.full_like(power, np.nan), where=tot > 0)


def acf_time(residuals: Sequence[np.ndarray], masks: Sequence[np.ndarray], fs: float,
             max_lag_s: float = ACF_MAX_LAG_S) -> tuple[np.ndarray, np.ndarray]:
    """The autocorrelation's 1/e time of a residual on its free samples [s], and whether it is censored, (nj,) each.

    The lagged products of ``r`` minus the free samples' pooled mean are
    summed inside each run of free samples and divided by their number of
    pairs; the autocorrelation is that over its lag-0 value. The time is the
    first lag where it falls below 1/e, interpolated linearly between the
    lags around it; where it never does up to ``max_lag_s``, ``max_lag_s``
    (censored True).
    """
    rs, ms, nj = _check_pieces(residuals, masks)
    mu = np.concatenate([r[m] for r, m in zip(rs, ms)]).mean(axis=0)
    lmax = max(1, round(max_lag_s * fs))
    s = np.zeros((lmax + 1, nj))
    cnt = np.zeros(lmax + 1)
    for i, a, b in _stretches(ms):
        x = rs[i][a:b] - mu
        n = x.shape[0]
        L = min(lmax, n - 1)
        nfft = 1 << int(np.ceil(np.log2(2 * n)))
        f = np.fft.rfft(x, nfft, axis=0)
        ac = np.fft.irfft(np.abs(f) ** 2, nfft, axis=0)[:L + 1]
        s[:L + 1] += ac
        cnt[:L + 1] += n - np.arange(L + 1)
    ok = cnt > 0
    rho = np.full((lmax + 1, nj), np.nan)
    rho[ok] = (s[ok] / cnt[ok, None]) / (s[0] / cnt[0])
    out = np.full(nj, float(max_lag_s))
    censored = np.ones(nj, dtype=bool)
    level = math.exp(-1.0)
    for j in range(nj):
        below = np.flatnonzero(ok & (rho[:, j] < level))
        if below.size:
            k = int(below[0])
            r0, r1 = rho[k - 1, j], rho[k, j]
            out[j] = ((k - 1) + (r0 - level) / (r0 - r1)) / fs
            censored[j] = False
    return out, censored


def state_r2(residuals: Sequence[np.ndarray], masks: Sequence[np.ndarray], recordings: Sequence[Recording],
             torque_signal: str = "tau_m") -> np.ndarray:
    """The share of a residual that the joint's own state explains: in-sample R^2 per joint, shape (nj,).

    A least-squares fit of ``r_j`` on ``1, sgn q'_j, q'_j, |q''_ref,j|, sin q_j,
    cos q_j, |tau_j|`` (``tau`` the ``torque_signal``) over the free samples of
    every stream; the recordings carry ``q``, ``dq``, ``ddq_ref`` and the torque.
    """
    rs, ms, nj = _check_pieces(residuals, masks)
    if len(recordings) != len(rs):
        raise DimensionError(f"expected one recording per residual, got {len(recordings)} and {len(rs)}")
    feats = []
    for rec, m in zip(recordings, ms):
        if rec.ddq_ref is None:
            raise SignalError(f"recording {rec.meta.get('name', '?')!r}: expected ddq_ref "
                              "(observers.with_reference_acceleration)")
        tau = rec.signal(torque_signal)
        feats.append(np.stack([np.ones_like(rec.dq), np.sign(rec.dq), rec.dq, np.abs(rec.ddq_ref), np.sin(rec.q),
                               np.cos(rec.q), np.abs(tau)], axis=-1)[m])
    X = np.concatenate(feats)  # (n, nj, 7)
    y = np.concatenate([r[m] for r, m in zip(rs, ms)])
    out = np.zeros(nj)
    for j in range(nj):
        coef, *_ = np.linalg.lstsq(X[:, j, :], y[:, j], rcond=None)
        res = y[:, j] - X[:, j, :] @ coef
        ss = float(np.sum((y[:, j] - y[:, j].mean()) ** 2))
        out[j] = 1.0 - float(np.sum(res ** 2)) / ss if ss > 0 else 0.0
    return out


def residual_statistics(residuals: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                        recordings: Sequence[Recording], fs: float) -> dict[str, Any]:
    """Every per-joint statistic of the module docstring, from a residual's streams and their free samples.

    Returns
    -------
    dict
        Per joint (lists of length nj): ``sigma`` (the noise floor, units of
        the residual), the quantiles ``q50`` ... ``q99.99``, ``kurtosis``,
        ``std_over_floor``, the four band shares, ``acf_1e_s`` and
        ``acf_censored``, ``r2_state``; and ``free_samples``, ``free_minutes``,
        ``stretches``.
    """
    rs, ms, _ = _check_pieces(residuals, masks)
    sigma = noise_floor(rs, ms)
    if not np.all(sigma > 0):
        raise SignalError(f"noise floor: expected a residual that varies from sample to sample, got {sigma.tolist()}")
    free = np.concatenate([r[m] for r, m in zip(rs, ms)])
    z = np.abs(free) / sigma
    c = free - free.mean(axis=0)
    var = np.mean(c ** 2, axis=0)
    out: dict[str, Any] = {"sigma": sigma.tolist()}
    qs = np.quantile(z, QUANTILES, axis=0)
    for q, v in zip(QUANTILES, qs):
        out[_qname(q)] = v.tolist()
    out["kurtosis"] = (np.mean(c ** 4, axis=0) / var ** 2).tolist()
    out["std_over_floor"] = (np.sqrt(var) / sigma).tolist()
    shares = band_shares(rs, ms, fs)
    for b, name in enumerate(BAND_NAMES):
        out[name] = shares[:, b].tolist()
    t, cens = acf_time(rs, ms, fs)
    out["acf_1e_s"], out["acf_censored"] = t.tolist(), cens.tolist()
    out["r2_state"] = state_r2(rs, ms, recordings).tolist()
    out["free_samples"] = int(free.shape[0])
    out["free_minutes"] = float(free.shape[0] / fs / 60.0)
    out["stretches"] = len(_stretches(ms))
    out["quantile_curve"] = _quantile_curve(z)
    return out


#: the exceedance probabilities of the figure's quantile curves
_CURVE_P = tuple(float(p) for p in np.logspace(math.log10(0.5), -4.0, 41))


def _quantile_curve(z: np.ndarray) -> dict[str, Any]:
    p = np.array([x for x in _CURVE_P if x * z.shape[0] >= 1.0])
    return {"exceedance": p.tolist(), "values": np.quantile(z, 1.0 - p, axis=0).T.tolist()}


def res_const_point(torque_map: Any, fit: Sequence[Recording], evaluate: Sequence[Recording], seed: int,
                    windows: Mapping[str, float]) -> dict[str, Any]:
    """The constant-threshold residual's operating point on a robot (see the module docstring).

    ``Res-const`` (`studies.real.build_detector`, the registry's method) on
    ``torque_map``, tuned on ``fit`` and evaluated on ``evaluate`` (level
    ``"eval"``) by `vsadyn.metrics.evaluate_detector` with `studies.real`'s
    filter sweep (0-100 ms, causal) and ``windows`` (``reset_s``,
    ``release_ms``, ``pre_onset_ms``); the operating point is the shortest
    filter with at most `vsadyn.metrics.MAX_FA_PER_HOUR_STREAM` false alarms
    per hour of motion (``FA_per_hour``), else the longest filter (``reached``
    False). Returns the point's ``cf_ms``, ``reached``, ``events``, ``DFn``,
    ``missed_share``, ``FA_per_hour``, ``DD_mean_ms``, ``threshold`` (the
    per-joint envelope) and the unfiltered row's ``FA_per_hour_cf0``.
    """
    det = real.build_detector("Res-const", seed, None, torque_map).fit(list(fit))
    ev = evaluate_detector(det, {"eval": list(evaluate)}, name="Res-const", cf_ms=real.SWEEP_MS, modes=("causal",),
                           **windows)
    op = operating_point(ev.rows, "Res-const", MAX_FA_PER_HOUR_STREAM, "FA_per_hour", "eval", "causal",
                         real.SWEEP_MS[-1])
    rows = {float(r["cf_ms"]): r for r in ev.rows if r["level"] == "eval" and r["cf_mode"] == "causal"}
    row = rows[float(op["cf_ms"])] if op["reached"] else rows[real.SWEEP_MS[-1]]
    events = int(row["events"])
    return {"cf_ms": float(row["cf_ms"]), "reached": bool(op["reached"]), "events": events, "DFn": int(row["DFn"]),
            "missed_share": row["DFn"] / events if events else None, "FA_per_hour": row["FA_per_hour"],
            "DD_mean_ms": row["DD_mean_ms"], "FA_per_hour_cf0": rows[0.0]["FA_per_hour"],
            "budget_FA_per_hour": MAX_FA_PER_HOUR_STREAM,
            "threshold": np.asarray(det.threshold_.eps_, dtype=np.float64).tolist()}


def robot_statistics(name: str, fit: Sequence[Recording], evaluate: Sequence[Recording], seed: int = 0,
                     margin_s: float = MARGIN_S, min_s: float = MIN_S,
                     windows: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The whole pipeline on one robot's 100 Hz recordings: map, residual, statistics, operating point.

    Parameters
    ----------
    name : str
        The robot's name in the outputs.
    fit, evaluate : sequence of Recording
        The fitting (first 30 %) and the evaluation parts, with ``tau_m``,
        ``extras["tau_dyn"]``, ``q``, ``dq``, ``dq_ref`` and ``label``; all at one rate.
    seed : int
        The detector's seed (Res-const draws nothing; kept for the registry's factory).
    margin_s, min_s : float
        The collision-free stretches (`vsadyn.collision_free_segments`) of the
        map's fit and of the statistics (the threshold of Res-const is tuned on
        the registry's, `studies.real`'s 0.5 s and 2 s).
    windows : mapping, optional
        The evaluation's ``reset_s``, ``release_ms``, ``pre_onset_ms``.

    Returns
    -------
    dict
        ``name``, ``fs``, ``joints``, ``statistics`` (`residual_statistics`),
        ``operating_point`` (`res_const_point`), ``torque_map`` (its per-joint
        fit), ``fit_minutes``, ``eval_minutes``, ``eval_events``.
    """
    fit = [with_reference_acceleration(r) for r in fit]
    evaluate = [with_reference_acceleration(r) for r in evaluate]
    fss = {float(r.fs) for r in list(fit) + list(evaluate)}
    if len(fss) != 1:
        raise ConfigError(f"{name}: expected recordings at one sampling rate, got {sorted(fss)} Hz")
    fs = fss.pop()
    free = [s for r in fit for s in collision_free_segments(r, margin_s=margin_s, min_s=min_s)]
    if not free:
        raise ConfigError(f"{name}: the fitting part has no collision-free stretch of at least {min_s} s to identify "
                          "the torque map on")
    tmap = fit_torque_map(free)  # as `studies.real.fit_map` on the Doosan, at this study's margins
    res = TorqueMapResidual(tmap)
    residuals = [res.residual(r) for r in evaluate]
    masks = [free_mask(r, margin_s, min_s) for r in evaluate]
    stats = residual_statistics(residuals, masks, evaluate, fs)
    win = {"reset_s": RESET_S, "release_ms": RELEASE_MS, "pre_onset_ms": PRE_ONSET_MS, **dict(windows or {})}
    point = res_const_point(tmap, fit, evaluate, seed, win)
    return {"name": name, "fs": fs, "joints": int(residuals[0].shape[1]), "statistics": stats,
            "operating_point": point, "torque_map": tmap.info["joints"],
            "fit_minutes": sum(r.duration for r in fit) / 60.0,
            "eval_minutes": sum(r.duration for r in evaluate) / 60.0,
            "eval_events": int(sum(r.n_events for r in evaluate))}


# --------------------------------------------------------------------------- within
def is_within(kind: str, doosan: Sequence[float], sim: Sequence[float], factor: float = WITHIN_FACTOR,
              slack: float = SHARE_SLACK) -> bool:
    """Whether every simulated value lies within ``factor`` of the range of the Doosan's values.

    ``kind="value"``: ``[min / factor, max * factor]``. ``kind="share"`` (0-1):
    the same on the odds ``p / (1 - p)``, or within ``slack`` of ``[min, max]``.
    A missing value (None or NaN) is never within.
    """
    d = np.asarray([np.nan if v is None else v for v in doosan], dtype=np.float64)
    s = np.asarray([np.nan if v is None else v for v in sim], dtype=np.float64)
    if d.size == 0 or s.size == 0 or not (np.all(np.isfinite(d)) and np.all(np.isfinite(s))):
        return False
    lo, hi = float(d.min()), float(d.max())
    if kind == "value":
        return bool(np.all((s >= lo / factor) & (s <= hi * factor)))
    if kind != "share":
        raise ConfigError(f"kind: expected 'value' or 'share', got {kind!r}")
    eps = 1e-12
    odds = lambda p: np.clip(p, eps, 1.0 - eps) / (1.0 - np.clip(p, eps, 1.0 - eps))
    by_odds = (odds(s) >= odds(lo) / factor) & (odds(s) <= odds(hi) * factor)
    by_slack = (s >= lo - slack) & (s <= hi + slack)
    return bool(np.all(by_odds | by_slack))


def _values(side: Mapping[str, Any], key: str, per_joint: bool) -> list[float]:
    v = side["statistics"][key] if per_joint else side["operating_point"][key]
    return list(v) if per_joint else [v]


def compare_robots(doosan: Mapping[str, Any], sim: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per statistic of `STATISTICS`: the Doosan's and the simulator's values, the accepted band, within."""
    out = []
    for key, what, kind, per_joint in STATISTICS:
        d, s = _values(doosan, key, per_joint), _values(sim, key, per_joint)
        dd = [x for x in d if x is not None and math.isfinite(x)]
        band = None
        if dd:
            lo, hi = min(dd), max(dd)
            if kind == "value":
                band = [lo / WITHIN_FACTOR, hi * WITHIN_FACTOR]
            else:
                inv = lambda o: o / (1.0 + o)
                odds = lambda p: min(max(p, 1e-12), 1 - 1e-12) / (1 - min(max(p, 1e-12), 1 - 1e-12))
                band = [max(0.0, min(inv(odds(lo) / WITHIN_FACTOR), lo - SHARE_SLACK)),
                        min(1.0, max(inv(odds(hi) * WITHIN_FACTOR), hi + SHARE_SLACK))]
        row = {"statistic": key, "what": what, "kind": kind, "doosan": d, "sim": s, "accepted": band,
               "within": is_within(kind, d, s)}
        if key == "acf_1e_s":
            row["censored"] = {"doosan": doosan["statistics"]["acf_censored"], "sim": sim["statistics"]["acf_censored"]}
        out.append(row)
    return out


# --------------------------------------------------------------------------- the two cells
@functools.lru_cache(maxsize=1)
def _doosan(data: str, cache: str | None) -> Any:
    return load_doosan_split(data, TRAIN_FRACTION, cache_dir=cache)


def doosan_cell(data: str, cache: str | None, seed: int, margin_s: float, min_s: float,
                windows: Mapping[str, float]) -> dict[str, Any]:
    """The pipeline on the Doosan stream: its README's split, `robot_statistics`. Depends on its arguments only."""
    split = _doosan(data, cache)
    out = robot_statistics("Doosan 6-DoF (real)", [split.train], [split.eval], seed, margin_s, min_s, windows)
    out["split"] = {"train_rows": [0, int(split.train_stop)],
                    "eval_rows": [int(split.eval_start), int(split.eval_start + split.eval.n_samples)],
                    "dropped_events": [list(map(int, e)) for e in split.dropped_events]}
    return out


def _sim_streams(dataset: str, model: ArmModel, method: str, factor: int, acceleration: str = "reference"
                 ) -> list[list[Recording]]:
    """The operation session's recordings as 100 Hz streams, one per split and level, in session-clock order."""
    ds = load_dataset(dataset, verify=False)
    streams = []
    for split in SIM_SPLITS:
        for lv in protocol.LEVELS:
            entries = sorted(ds.entries(split, lv), key=lambda e: e["name"])
            recs = []
            for e in entries:
                r = Recording.load(ds.root / e["file"])
                r.extras = dict(r.extras, tau_dyn=model_torque(model, r, acceleration, factor))
                recs.append(decimate(r, factor, method))
            recs.sort(key=lambda r: float(r.meta.get("scenario", {}).get("session_time", 0.0)))
            if recs:
                streams.append(recs)
    if not streams:
        raise ConfigError(f"dataset {dataset}: expected recordings of the splits {list(SIM_SPLITS)}")
    return streams


def sim_cell(dataset: str, model_json: Mapping[str, Any], decimation: str, acceleration: str, seed: int,
             margin_s: float, min_s: float, windows: Mapping[str, float]) -> dict[str, Any]:
    """The pipeline on the simulated operation session (the dataset of `studies.protocol.prepare_seed` and its
    identified model): model torque, 100 Hz, the 30/70 split of each stream, `robot_statistics`."""
    model = from_jsonable(model_json)
    fs_in = float(load_dataset(dataset, verify=False).manifest.get("fs", 1000.0))
    factor = round(fs_in / FS)
    if abs(factor * FS - fs_in) > 1e-6:
        raise ConfigError(f"dataset {dataset}: expected a rate that is a whole multiple of {FS:g} Hz, got {fs_in:g} Hz")
    streams = _sim_streams(dataset, model, decimation, factor, acceleration)
    fit, evaluate = split_streams(streams, TRAIN_FRACTION)
    out = robot_statistics("simulated arm", fit, evaluate, seed, margin_s, min_s, windows)
    out["streams"] = [{"split": s[0].meta.get("split"), "level": s[0].meta.get("level"), "recordings": len(s),
                       "minutes": sum(r.duration for r in s) / 60.0} for s in streams]
    return out


# --------------------------------------------------------------------------- report
def _cell(v: Any, key: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if key in BAND_NAMES or key in ("r2_state", "missed_share"):
        return fmt(v, 3)
    if key == "acf_1e_s":
        return fmt(v, 3)
    if key == "FA_per_hour":
        return fmt(v, 1)
    return fmt(v, 2)


def _pct(v: Any) -> str:
    return "-" if v is None else f"{fmt(100 * float(v), 1)} %"


def render_markdown(results: Mapping[str, Any]) -> str:
    """``results.md``: the side-by-side table, the operating points and how each number was made."""
    d, s, cfg = results["doosan"], results["sim"], results["config"]
    nd, ns = d["joints"], s["joints"]
    lines = ["# Realism: the simulated world beside a real cobot", "",
             f"Scenario `{cfg['scenario']}` (operation session, seed {cfg['seed']}, scale {cfg['scale']:g}, "
             f"decimation `{cfg['decimation']}`, model torque with the {cfg['acceleration']} acceleration) beside the "
             f"Doosan 6-DoF stream, one residual pipeline at "
             f"{FS:g} Hz: motor-current torque minus a torque map of the robot's model torque identified on the first "
             f"{100 * TRAIN_FRACTION:g} %, evaluated on the collision-free motion of the last "
             f"{100 * (1 - TRAIN_FRACTION):g} % (at least {cfg['margin_s']:g} s from every event, stretches of at "
             f"least {cfg['min_s']:g} s), each joint normalised by its noise floor sigma = std(diff r) / sqrt 2.", "",
             f"**{results['within']} of {results['total']} statistics within** a factor {WITHIN_FACTOR:g} of the "
             "Doosan's range across its joints (shares: the factor on the odds p / (1 - p), or within "
             f"{SHARE_SLACK:g} of the range).", ""]
    head = (["statistic"] + [f"Doosan j{j + 1}" for j in range(nd)] + ["accepted"]
            + [f"sim j{j + 1}" for j in range(ns)] + ["within"])
    body = []
    for row in results["comparison"]:
        k = row["statistic"]
        dv = row["doosan"] + [None] * (nd - len(row["doosan"])) if len(row["doosan"]) < nd else row["doosan"]
        sv = row["sim"] + [None] * (ns - len(row["sim"])) if len(row["sim"]) < ns else row["sim"]
        if k == "acf_1e_s":
            dv = [">" + _cell(v, k) if c else _cell(v, k) for v, c in zip(dv, row["censored"]["doosan"])]
            sv = [">" + _cell(v, k) if c else _cell(v, k) for v, c in zip(sv, row["censored"]["sim"])]
        else:
            dv, sv = [_cell(v, k) for v in dv], [_cell(v, k) for v in sv]
        acc = "-" if row["accepted"] is None else f"{_cell(row['accepted'][0], k)}-{_cell(row['accepted'][1], k)}"
        body.append([row["what"]] + dv + [acc] + sv + ["yes" if row["within"] else "**no**"])
    lines += table(head, body)
    lines += ["The operating-point rows have one value per robot (joint 1's column). The 1/e time is censored "
              f"(`>`) where the autocorrelation stays above 1/e up to {ACF_MAX_LAG_S:g} s.", ""]
    lines += ["## The constant-threshold residual (Res-const) on both", ""]
    ph = ["robot", "filter (ms)", "budget reached", "missed", "FA per hour", "FA per hour, no filter", "DD mean (ms)",
          "evaluated (min)"]
    pb = []
    for side in (d, s):
        p = side["operating_point"]
        pb.append([side["name"], fmt(p["cf_ms"], 0), "yes" if p["reached"] else "no",
                   f"{p['DFn']}/{p['events']} ({_pct(p['missed_share'])})",
                   fmt(p["FA_per_hour"], 1), fmt(p["FA_per_hour_cf0"], 1), fmt(p["DD_mean_ms"], 1),
                   fmt(side["eval_minutes"], 1)])
    lines += table(ph, pb)
    lines += [f"The shortest causal filter (0-100 ms) with at most {MAX_FA_PER_HOUR_STREAM:g} false alarms per hour "
              "of motion (collisions and free motion together); where none reaches it, the 100 ms filter. Alarms hold "
              f"{cfg['windows']['reset_s']:g} s; windows open {cfg['windows']['pre_onset_ms']:g} ms before the label "
              f"onset; alarms within {cfg['windows']['release_ms']:g} ms after an event are release alarms.", ""]
    lines += ["## The data", ""]
    for side in (d, s):
        st = side["statistics"]
        lines.append(f"- {side['name']}: fit on {fmt(side['fit_minutes'], 1)} min, evaluated on "
                     f"{fmt(side['eval_minutes'], 1)} min with {side['eval_events']} events; "
                     f"{fmt(st['free_minutes'], 1)} min of collision-free motion in {st['stretches']} stretches; noise "
                     "floor sigma " + ", ".join(fmt(v, 4) for v in st["sigma"]) + " (units of its torque).")
    lines += ["", "Definitions: `python -m studies.realism --help` and the docstring of `studies/realism.py`. "
              "Figure: `figures/realism.png`.", ""]
    return "\n".join(lines)


def _figure(path: Path, doosan: Mapping[str, Any], sim: Mapping[str, Any]) -> Path:
    """The quantile curves of |r| / sigma and the band shares of every joint of both robots (one PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import norm

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [1.1, 1.0]})
    blues = plt.cm.Blues(np.linspace(0.45, 0.95, doosan["joints"]))
    reds = plt.cm.Reds(np.linspace(0.55, 0.9, sim["joints"]))
    for side, colours, style in ((doosan, blues, "-"), (sim, reds, "-")):
        c = side["statistics"]["quantile_curve"]
        short = "Doosan" if side is doosan else "sim"
        for j, vals in enumerate(c["values"]):
            ax.plot(c["exceedance"], vals, style, color=colours[j], lw=1.2 if side is doosan else 2.2,
                    label=f"{short} j{j + 1}")
    p = np.asarray(_CURVE_P)
    ax.plot(p, norm.ppf(1.0 - p / 2.0), "k--", lw=1.0, label="|N(0, 1)|")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.invert_xaxis()
    ax.set_xlabel("exceedance probability P(|r| / sigma > y)")
    ax.set_ylabel("|r| / sigma")
    ax.set_title("Quantiles of the normalised free-motion residual")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    labels = [f"D j{j + 1}" for j in range(doosan["joints"])] + [f"sim j{j + 1}" for j in range(sim["joints"])]
    shares = np.array([[doosan["statistics"][b][j] for b in BAND_NAMES] for j in range(doosan["joints"])]
                      + [[sim["statistics"][b][j] for b in BAND_NAMES] for j in range(sim["joints"])])
    bottom = np.zeros(len(labels))
    greys = plt.cm.viridis(np.linspace(0.1, 0.9, len(BAND_NAMES)))
    for b, name in enumerate(BAND_NAMES):
        bx.bar(labels, shares[:, b], bottom=bottom, color=greys[b], label=name[5:])
        bottom += shares[:, b]
    bx.axvline(doosan["joints"] - 0.5, color="k", lw=0.8)
    bx.set_ylim(0, 1)
    bx.set_ylabel("share of the residual's variance")
    bx.set_title("Variance share per band")
    bx.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, lambda fh: fh.write(buf.getvalue()))


# --------------------------------------------------------------------------- the command
def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.realism", __doc__)
    p.add_argument("--data", required=True, help="the Doosan dataset folder holding test_stream.csv.gz (or the file)")
    p.add_argument("--out", default="runs/realism", help="output folder")
    p.add_argument("--scenario", default="realistic",
                   help="the simulated world: a shipped scenario name (studies/scenarios/<name>.json) or a file")
    p.add_argument("--quick", action="store_true",
                   help=f"simulate at the comparison's quick scale ({protocol.QUICK_SCALE:g}: 3 min of operation "
                        "session); the Doosan stream is always read whole")
    p.add_argument("--scale", type=float, default=None,
                   help=f"shrink every duration of the simulated protocol (1, or {protocol.QUICK_SCALE:g} with --quick)")
    p.add_argument("--seed", type=int, default=0, help="the simulation's seed")
    p.add_argument("--decimation", choices=DECIMATIONS, default="mean",
                   help="1 kHz to 100 Hz: the causal mean of each 10-sample block, or every 10th sample")
    p.add_argument("--acceleration", choices=ACCELERATIONS, default="measured",
                   help="the simulated model torque's accelerations: the recorded link and motor velocities' causal "
                        "difference over one 100 Hz period (the springs' oscillation in the model torque), or the "
                        "controller's reference (as the Doosan's tau_dyn; on the springs its oscillation stays in "
                        "the residual)")
    p.add_argument("--margin-s", type=float, default=MARGIN_S,
                   help="collision-free motion keeps this far from every event [s]")
    p.add_argument("--min-s", type=float, default=MIN_S, help="shortest collision-free stretch kept [s]")
    p.add_argument("--sim-data", default=None,
                   help="where generated datasets are cached, by content hash (OUT/data if not given)")
    p.add_argument("--cache", default=None,
                   help="folder for a binary cache of the parsed Doosan CSV (outside the repository)")
    protocol.add_evaluation_options(p, pre_onset=True)
    add_backend_options(p)
    add_progress(p)
    return p


def _check_args(p: ArgumentParser, a: Any) -> None:
    if a.scale is not None and not (math.isfinite(a.scale) and a.scale > 0):
        p.error(f"--scale: expected a positive factor, got {a.scale}")
    if a.seed < 0:
        p.error(f"--seed: expected a non-negative integer, got {a.seed}")
    if not (math.isfinite(a.margin_s) and a.margin_s >= 0 and math.isfinite(a.min_s) and a.min_s > 0):
        p.error(f"--margin-s, --min-s: expected a margin >= 0 and a positive length, got {a.margin_s}, {a.min_s}")
    if not (a.reset_s > 0 and a.release_ms >= 0 and a.pre_onset_ms >= 0):
        p.error("--reset-s, --release-ms, --pre-onset-ms: expected a positive reset and tolerances >= 0, got "
                f"{a.reset_s}, {a.release_ms}, {a.pre_onset_ms}")
    check_backend_args(p, a)


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, simulate (or reuse) the world, run the pipeline on both robots, write ``--out``.

    Returns the results object of ``results.json``; the last line printed is
    ``{"within": N, "total": M}``.
    """
    p = build_parser()
    a = p.parse_args(argv)
    _check_args(p, a)
    t0 = time.perf_counter()
    scenario = protocol.world_file(a.scenario)
    label = f"studies/scenarios/{scenario.name}" if scenario.parent == protocol.SCENARIOS_DIR else str(a.scenario)
    cfg, operation = load_worlds(scenario)  # a bad scenario fails here, before anything is written
    if abs(float(cfg["controller"]["rate"]) / FS - round(float(cfg["controller"]["rate"]) / FS)) > 1e-9:
        raise ConfigError(f"controller.rate: expected a whole multiple of {FS:g} Hz, got {cfg['controller']['rate']}")
    cache = a.cache
    _doosan(a.data, cache)  # a missing or damaged Doosan file fails here, before anything is written
    scale = a.scale if a.scale is not None else (protocol.QUICK_SCALE if a.quick else 1.0)
    out = Path(a.out)
    data_root = out / "data" if a.sim_data is None else Path(a.sim_data)
    prep = protocol.prepare_seed(a.seed, cfg, ["Res-const"], scale, False, out, data_root, progress=a.progress,
                                operation=operation)
    windows = {"reset_s": a.reset_s, "release_ms": a.release_ms, "pre_onset_ms": a.pre_onset_ms}
    cells = [(doosan_cell, (a.data, cache, a.seed, a.margin_s, a.min_s, windows)),
             (sim_cell, (prep["dataset"], prep["model"], a.decimation, a.acceleration, a.seed, a.margin_s, a.min_s,
                         windows))]
    opts = backend_options(a)
    done = run_cells(_run_cell, [(fn.__name__, args) for fn, args in cells], progress=a.progress,
                     desc="realism: robots", **opts)
    _doosan.cache_clear()
    doosan, sim = done
    rows = compare_robots(doosan, sim)
    within = sum(1 for r in rows if r["within"])
    wall = time.perf_counter() - t0
    config = {"scenario": label, "seed": a.seed, "scale": scale, "quick": bool(a.quick), "decimation": a.decimation,
              "acceleration": a.acceleration,
              "fs": FS, "train_fraction": TRAIN_FRACTION, "margin_s": a.margin_s, "min_s": a.min_s,
              "windows": windows, "quantiles": list(QUANTILES), "band_edges_hz": list(BAND_EDGES_HZ),
              "acf_max_lag_s": ACF_MAX_LAG_S, "within_factor": WITHIN_FACTOR, "share_slack": SHARE_SLACK,
              "dataset": prep["dataset"], "identification": prep["identification"], "library_version": __version__,
              "wall_s": round(wall, 1)}
    results = jsonable({"format": FORMAT, "version": 1, "config": config, "doosan": doosan, "sim": sim,
                        "comparison": rows, "within": within, "total": len(rows)})
    atomic_write_json(out / "results.json", results)
    text = render_markdown(results)
    atomic_write_text(out / "results.md", text)
    _figure(out / "figures" / "realism.png", results["doosan"], results["sim"])
    print(text)
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {out / 'figures' / 'realism.png'}; "
          f"wall time {wall:.0f} s")
    print(json.dumps({"within": within, "total": len(rows)}))
    return results


_CELLS = {"doosan_cell": doosan_cell, "sim_cell": sim_cell}


def _run_cell(name: str, args: tuple) -> dict[str, Any]:
    """Run the cell ``name`` (`doosan_cell` or `sim_cell`) on its arguments (a cell of `studies.cells`)."""
    return _CELLS[name](*args)


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
