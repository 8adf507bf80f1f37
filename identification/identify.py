"""Identify an `ArmModel` from collision-free recordings at one stiffness level.

The procedure, as a lab would run it on the robot:

1. **Offline signal processing** (`identification.signals`): zero-phase
   low-pass filtering of ``q``, ``theta``, ``tau_J``, ``tau_m``, central
   differences for velocities and accelerations, ends trimmed, decimated.
2. **Motor side, per joint** (`identification.friction.fit_motor_side`)::

       tau_m = B theta'' + K (theta - q) + tau_f,motor(theta')

   gives the rotor inertia ``B``, the spring stiffness ``K`` at the
   recordings' level and the motor friction (Coulomb, viscous, Stribeck; the
   Stribeck velocity by separable non-linear least squares).
3. **Link side** (`identification.regressor`, `identification.lsq`)::

       K_id (theta - q) = Y_b(q, q', q'') beta + F(q') phi_link

   with ``Y_b`` the base columns of Pinocchio's joint torque regressor and
   ``F`` the link Coulomb/viscous columns, solved by OLS, WLS or IRLS. The
   left-hand side uses the *identified* spring torque ``K_id (theta - q)``,
   not the reported ``tau_J = K_nominal (theta - q)``: the reported torque
   carries the spring's stiffness error (a few per cent at every level), and
   the link dynamics alone cannot reveal a common scale of all torques
   (``Y beta`` is homogeneous in the inertial parameters). ``torque="reported"``
   regresses on the (filtered) reported ``tau_J`` instead, for comparison.
4. **Springs, level by level** (`identification.springs`): at every other
   level the recordings hold, the stiffness (and with the ``"spring"`` block a
   bounded hardening) from the motor side with ``B`` and the motor friction of
   step 2.
5. **Checks and model**: the base parameters are mapped to a full standard
   parameter vector (minimum-norm change of the nominal CAD values, see
   `BaseParameters.full_parameters`) and refused when no rigid body has them
   (`vsadyn.model.inertial_consistency`; the nominal's then, the rest
   refitted); friction terms are >= 0. A level the recordings do not hold, or
   cannot determine, keeps the design table's stiffness (``uncalibrated``).

**No silent fallback.** Every term has a row in the identification card
(``report["card"]``, `identification.card`): value, interval, excitation
share, band, whether it was kept or fell back, and the data range it was
fitted on. A term that fell back raises one `vsadyn.IdentificationWarning`.
The model records the range of its calibration data, ``model.info["domain"]``
(`vsadyn.ValidityDomain`), so that a caller can ask, per sample, whether a
recording lies outside.

**Opt-in blocks** (`identification.blocks`, ``blocks=...``): a
position-dependent torque per joint (``"position"``, Fourier in ``q`` up to
``harmonics``), per-level stiffness with a bounded hardening at every level the
recordings hold (``"spring"``), a deflection-side hysteresis and lost motion
(``"hysteresis"``) and the payload's known torque (``"payload"``: the
recordings' declaration or a given `vsadyn.Payload`). The identified terms go
to the model's ``joint_terms`` (`vsadyn.JointTerms`); a block the data cannot
excite is reported in ``report["blocks"]`` and not fitted. Without blocks the
procedure is the one above, number for number.

`IdentificationResult.validate` predicts the reported joint torque on held-out
recordings and compares it with the measurement (RMSE per joint, absolute and
relative to the joint-torque noise floor, R^2), and, given the true plant
(a simulation knows it), the symmetric relative error of every parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import scipy.signal

from vsadyn.detector import as_recording_list, require_signals
from vsadyn.domain import ValidityDomain
from vsadyn.recording import check_levels
from vsadyn.errors import ConfigError, DimensionError, RankDeficientError, StiffnessLevelError, TrainingDataError
from vsadyn.model import ArmModel, Friction, JointTerms, inertial_consistency, spring_hardening
from vsadyn.payload import Payload
from vsadyn.recording import Recording

from . import blocks as _blocks
from . import card as _card
from . import springs as _springs

from .friction import FrictionFit, fit_motor_side
from .springs import SpringFit
from .lsq import LSQResult, irls, ols, wls
from .metrics import r2, rmse, symmetric_relative_error
from .regressor import BaseParameters, base_parameters, friction_regressor, stacked_regressor
from .signals import FilterSpec, ProcessedSignals, process_recording

__all__ = ["identify", "IdentificationResult", "estimate_noise_floor", "process_recordings", "link_design",
           "parameter_table", "parameter_errors", "level_stretches"]

_METHODS = {"ols", "wls", "irls"}
#: the spring block alternates the motor side's fit and the level's hardening fit this many times
SPRING_ITERATIONS = 3
_TORQUES = {"identified", "reported"}


def _check_recording(rec: Recording, level: int | None, nj: int, need: Sequence[str]) -> None:
    name = rec.meta.get("name", "?")
    if rec.n_joints != nj:
        raise DimensionError(f"recording {name!r}: expected {nj} joints like the model, got {rec.n_joints}")
    require_signals(rec, need, "identification")
    if level is not None:
        if rec.stiffness_level is None:
            raise StiffnessLevelError(f"recording {name!r}: no stiffness_level; expected level {level}")
        bad = np.unique(rec.stiffness_level[rec.stiffness_level != level])
        if bad.size:
            raise StiffnessLevelError(
                f"recording {name!r}: expected stiffness level {level} on every sample, got levels {bad.tolist()} too"
            )
    if rec.label is not None and np.any(rec.label):
        raise TrainingDataError(
            f"recording {name!r}: expected collision-free motion, got {rec.n_events} collision events"
        )


def level_stretches(recordings: Recording | Sequence[Recording], level: int = 4, margin_s: float = 0.5,
                    min_s: float = 2.0) -> list[Recording]:
    """The stretches of recordings at one stiffness level: what `identify` takes of logs with level switches.

    A robot that switches its stiffness during a task logs it in
    ``stiffness_level``; `identify` needs one level on every sample. Each
    recording is cut at its switches: a stretch of ``level`` on every joint
    starts ``margin_s`` after the switch into it (the spring's engagement and
    its play) and ends at the next switch; stretches shorter than ``min_s``
    are left out. A recording at ``level`` throughout is returned as it is
    (the same object), one without any ``level`` sample too (so that
    `identify` names its levels).

    Parameters
    ----------
    recordings : Recording or sequence of Recording
    level : int
        The stiffness level (1..4).
    margin_s, min_s : float
        [s], see above.

    Returns
    -------
    list of Recording
        In order; the cut ones are `Recording.slice` copies (``meta["slice"]`` says where).
    """
    if not (np.isfinite(margin_s) and margin_s >= 0 and np.isfinite(min_s) and min_s > 0):
        raise ConfigError(f"margin_s, min_s: expected >= 0 and > 0 [s], got {margin_s!r}, {min_s!r}")
    out: list[Recording] = []
    for rec in as_recording_list(recordings):
        lv = rec.stiffness_level
        if lv is None:
            out.append(rec)
            continue
        at = np.all(lv == level, axis=1)
        if at.all() or not at.any():
            out.append(rec)
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], at.astype(np.int8), [0]])))
        margin, shortest = int(round(margin_s * rec.fs)), int(round(min_s * rec.fs))
        for a, b in zip(edges[::2], edges[1::2]):
            a = a + (margin if a > 0 else 0)
            if b - a >= shortest:
                out.append(rec.slice(int(a), int(b)))
    return out


def process_recordings(recordings: Sequence[Recording], spec: FilterSpec) -> ProcessedSignals:
    """`process_recording` on each recording, concatenated."""
    return ProcessedSignals.concatenate([process_recording(r, spec) for r in recordings])


def link_design(model: ArmModel, bp: BaseParameters, sig: ProcessedSignals) -> np.ndarray:
    """Link-side design tensor ``[Y_b, F]``, shape (N, nj, nb + 2 nj)."""
    Yb = bp.reduce(stacked_regressor(model, sig.q, sig.dq, sig.ddq))
    F = friction_regressor(sig.dq, model.link_friction.v_smooth)
    return np.concatenate([Yb, F], axis=2)


def estimate_noise_floor(rec: Recording, signal: str = "tau_J", cutoff: float = 20.0, order: int = 4) -> np.ndarray:
    """Standard deviation of a signal's white noise [N m], per joint, estimated from the data.

    The signal minus its zero-phase low-pass version (``cutoff`` [Hz]) is
    noise above the cut-off; its variance is divided by the share of white
    noise that the complementary filter ``1 - |H|^2`` passes. Motion content
    above the cut-off biases the estimate upwards.

    Parameters
    ----------
    rec : Recording
        Collision-free motion.
    signal : str
        The signal (`Recording.signal`), e.g. ``"tau_J"``.
    cutoff : float
        Low-pass cut-off [Hz].
    order : int
        Butterworth order of one pass.

    Returns
    -------
    ndarray, shape (nj,)
    """
    x = rec.signal(signal)
    fs = rec.fs
    sos = scipy.signal.butter(order, cutoff, fs=fs, output="sos")
    hp = x - scipy.signal.sosfiltfilt(sos, x, axis=0)
    k = int(round(0.5 * fs))
    hp = hp[k:-k] if hp.shape[0] > 4 * k else hp
    _, h = scipy.signal.sosfreqz(sos, worN=8192, fs=fs)
    share = float(np.mean((1.0 - np.abs(h) ** 2) ** 2))
    return np.sqrt(np.mean(hp**2, axis=0) / share)


@dataclass
class IdentificationResult:
    """What `identify` found.

    Parameters
    ----------
    model : ArmModel
        The identified model (name ``"identified"``), metrics in ``model.info``.
    report : dict
        Parameter table and fit diagnostics (JSON-serialisable).
    base : BaseParameters
        The base-parameter reduction used.
    link_fit : LSQResult
        The link-side least-squares result (base parameters then link friction).
    motor_fits : list of FrictionFit
        Motor-side fit of each joint.
    nominal : ArmModel
        The model identification started from.
    filter_spec : FilterSpec
        The offline processing used.
    level : int
        The stiffness level of the recordings (1..4).
    torque : {"identified", "reported"}
        Left-hand side of the link regression (`identify`).
    """

    model: ArmModel
    report: dict
    base: BaseParameters
    link_fit: LSQResult
    motor_fits: list
    nominal: ArmModel
    filter_spec: FilterSpec = field(default_factory=FilterSpec)
    level: int = 4
    torque: str = "identified"

    def predict_joint_torque(self, sig: ProcessedSignals, reported: bool = True,
                             payload_torque: np.ndarray | None = None) -> np.ndarray:
        """Joint torque predicted by the identified link model, shape (N, nj) [N m].

        ``reported=True`` converts the spring torque to what the robot reports,
        ``tau_J = K_nominal (theta - q)``, i.e. multiplies by ``K_nominal / K_id``
        (a link model fitted with ``torque="reported"`` already predicts the
        reported torque and is not converted). With identified spring terms
        (``model.joint_terms``: hardening, hysteresis, lost motion) the spring torque
        beyond ``K_id d`` is evaluated at the measured deflection and its rate and
        taken off first, as an observer does. ``payload_torque`` (N, nj) [N m]
        is added to the link model's (a declared payload, `blocks.payload_torque`).
        """
        m = self.model
        tau = m.inverse_dynamics(sig.q, sig.dq, sig.ddq)
        tau = tau + m.link_friction.torque(sig.dq)
        jt = m.joint_terms
        if jt is not None:
            tau = tau + jt.position_torque(sig.q)
        if payload_torque is not None:
            tau = tau + payload_torque
        if reported and self.torque == "identified":
            lv = self.level if sig.level is None else sig.level
            lv = np.broadcast_to(lv, tau.shape)
            K = m.stiffness(lv)
            if jt is not None and jt.spring_terms:
                tau = tau - jt.spring_extra(sig.deflection, K, lv, sig.dtheta - sig.dq)
            tau = tau * self.nominal.stiffness(lv) / K
        return tau

    def predict_motor_torque(self, sig: ProcessedSignals) -> np.ndarray:
        """Motor torque predicted by the identified motor side, shape (N, nj) [N m]."""
        m = self.model
        lv = np.broadcast_to(self.level if sig.level is None else sig.level, sig.q.shape)
        K = m.stiffness(lv)
        spring = K * sig.deflection
        if m.joint_terms is not None and m.joint_terms.spring_terms:
            spring = spring + m.joint_terms.spring_extra(sig.deflection, K, lv, sig.dtheta - sig.dq)
        return m.rotor_inertia * sig.ddtheta + spring + m.motor_friction.torque(sig.dtheta)

    def validate(
        self,
        recordings: Sequence[Recording] | Recording,
        true_model: ArmModel | None = None,
        noise_floor: Any = None,
        level: int | None = None,
    ) -> dict:
        """Prediction quality on (held-out) recordings, and parameter errors against a known truth.

        A recording that declares a payload is predicted with it (the declared
        payload's torque added, as every model-based detector does).

        Parameters
        ----------
        recordings : Recording or list of Recording
            Collision-free recordings at the identified level (or at ``level``).
        true_model : ArmModel, optional
            The true plant (simulation only): adds ``parameter_errors``.
        noise_floor : array_like, shape (nj,), optional
            Standard deviation of the reported joint torque's noise [N m]; estimated
            from the recordings (`estimate_noise_floor`) when omitted.

        Returns
        -------
        dict
            ``tau_J``: ``rmse`` [N m], ``rmse_over_noise``, ``r2`` per joint, against the
            raw (unfiltered) reported torque at the kept samples; ``tau_m``: the same
            for the motor torque; ``noise_floor`` and its ``noise_floor_source``;
            ``parameter_errors`` (symmetric relative errors) when ``true_model`` is given.
        level : int, optional
            The recordings' stiffness level (default: the identified one).
        """
        recs = as_recording_list(recordings)
        nj = self.model.n_joints
        level = self.level if level is None else int(check_levels(level, self.model.n_levels, "level"))
        meas_J, pred_J, meas_m, pred_m = [], [], [], []
        for rec in recs:
            _check_recording(rec, level, nj, ("theta", "tau_J", "tau_m"))
            sig = process_recording(rec, self.filter_spec)
            meas_J.append(rec.tau_J[sig.index])
            pt = None
            if rec.payload_mass is not None and np.any(rec.payload_mass > 0):
                pt = _blocks.payload_torque(self.nominal, rec, sig.index, sig.q, sig.dq, sig.ddq, "declared")
            pred_J.append(self.predict_joint_torque(sig, reported=True, payload_torque=pt))
            meas_m.append(rec.tau_m[sig.index])
            pred_m.append(self.predict_motor_torque(sig))
        mJ, pJ = np.concatenate(meas_J), np.concatenate(pred_J)
        mm, pm = np.concatenate(meas_m), np.concatenate(pred_m)
        if noise_floor is None:
            w = np.array([r.n_samples for r in recs], dtype=np.float64)
            est = np.array([estimate_noise_floor(r, "tau_J", self.filter_spec.cutoff) ** 2 for r in recs])
            floor = np.sqrt(w @ est / w.sum())
            source = f"estimated from the data above {self.filter_spec.cutoff} Hz"
        else:
            floor = np.broadcast_to(np.asarray(noise_floor, dtype=np.float64), (nj,)).copy()
            source = "given"
        e_J = rmse(mJ, pJ)
        # each recording's own mean error taken off: what is left once a drifting offset of the reported torque
        # (which no model of the arm holds) is set aside
        ends = np.cumsum([0] + [len(m) for m in meas_J])
        err = mJ - pJ
        centred = np.concatenate([err[a:b] - err[a:b].mean(axis=0) for a, b in zip(ends[:-1], ends[1:])])
        e_c = np.sqrt(np.mean(centred**2, axis=0))
        out = {
            "n_samples": int(mJ.shape[0]),
            "level": int(level),
            "recordings": [r.meta.get("name", "?") for r in recs],
            "noise_floor": floor.tolist(),
            "noise_floor_source": source,
            "tau_J": {"rmse": e_J.tolist(), "rmse_over_noise": (e_J / floor).tolist(), "r2": r2(mJ, pJ).tolist(),
                      "mean_error": err.mean(axis=0).tolist(), "rmse_centred_over_noise": (e_c / floor).tolist()},
            "tau_m": {"rmse": rmse(mm, pm).tolist(), "r2": r2(mm, pm).tolist()},
        }
        if true_model is not None:
            out["parameter_errors"] = parameter_errors(self, true_model)
        return out


def _friction_from_fits(fits: Sequence[FrictionFit], v_smooth: np.ndarray) -> Friction:
    return Friction(
        coulomb=np.array([f.params["fc"] for f in fits]),
        viscous=np.array([f.params["fv"] for f in fits]),
        stribeck=np.array([f.params["fs"] for f in fits]),
        v_stribeck=np.array([f.params["vs"] for f in fits]),
        v_smooth=np.asarray(v_smooth, dtype=np.float64).copy(),
    )


def parameter_table(result: IdentificationResult, true_model: ArmModel | None = None) -> list[dict]:
    """One row per identified parameter: name, unit, identified, nominal, true (if known), rel. std [%].

    Parameters
    ----------
    result : IdentificationResult
    true_model : ArmModel, optional
        The true plant (a simulation's), for the ``true`` column.

    Returns
    -------
    list of dict
    """
    m, nom, bp = result.model, result.nominal, result.base
    nj = m.n_joints
    lvl = result.level
    rows = []
    beta_id = result.link_fit.x[: bp.n_base]
    beta_nom = bp.beta(nom.inertial_parameters())
    beta_true = None if true_model is None else bp.beta(true_model.inertial_parameters())
    for i, name in enumerate(bp.names):
        rows.append({"name": name, "group": "base", "unit": "SI", "identified": float(beta_id[i]),
                     "nominal": float(beta_nom[i]),
                     "true": None if beta_true is None else float(beta_true[i]),
                     "rel_std": float(result.link_fit.rel_std[i])})
    for j in range(nj):
        for k, (key, unit) in enumerate((("coulomb", "N m"), ("viscous", "N m s/rad"))):
            col = bp.n_base + 2 * j + k
            rows.append({"name": f"link_{key}{j + 1}", "group": "link friction", "unit": unit,
                         "identified": float(getattr(m.link_friction, key)[j]),
                         "nominal": float(getattr(nom.link_friction, key)[j]),
                         "true": None if true_model is None else float(getattr(true_model.link_friction, key)[j]),
                         "rel_std": float(result.link_fit.rel_std[col])})
    keys = (("B", "rotor_inertia", "kg m^2"), ("K", f"K{lvl}", "N m/rad"), ("fc", "motor_coulomb", "N m"),
            ("fv", "motor_viscous", "N m s/rad"), ("fs", "motor_stribeck", "N m"), ("vs", "motor_v_stribeck", "rad/s"))
    for j in range(nj):
        fit = result.motor_fits[j]

        def val(model, key, j=j):
            if model is None:
                return None
            return float({
                "B": model.rotor_inertia[j], "K": model.stiffness_table[j, lvl - 1],
                "fc": model.motor_friction.coulomb[j], "fv": model.motor_friction.viscous[j],
                "fs": model.motor_friction.stribeck[j], "vs": model.motor_friction.v_stribeck[j],
            }[key])

        for key, label, unit in keys:
            if key in ("fs", "vs") and not fit.stribeck:
                continue
            rows.append({"name": f"{label}{j + 1}", "group": "motor side", "unit": unit,
                         "identified": val(m, key), "nominal": val(nom, key), "true": val(true_model, key),
                         "rel_std": float(fit.rel_std[key])})
    return rows


def parameter_errors(result: IdentificationResult, true_model: ArmModel) -> dict:
    """Symmetric relative error of each identified parameter against the true plant (and the nominal's).

    Parameters
    ----------
    result : IdentificationResult
    true_model : ArmModel
        The true plant.

    Returns
    -------
    dict
        Per parameter the identified and the nominal error (`symmetric_relative_error`), and their medians.
    """
    rows = parameter_table(result, true_model)
    out = {}
    for r in rows:
        if r["true"] == 0.0:
            # a relative error means nothing for a parameter that is zero (e.g. mcy of a link whose centre of
            # mass lies on its axis): report the absolute error, leave it out of the summary
            out[r["name"]] = {"identified": None, "nominal": None,
                              "absolute_identified": abs(r["identified"]), "absolute_nominal": abs(r["nominal"])}
            continue
        out[r["name"]] = {
            "identified": float(symmetric_relative_error(r["identified"], r["true"])),
            "nominal": float(symmetric_relative_error(r["nominal"], r["true"])),
        }
    vals = np.array([v["identified"] for v in out.values() if v["identified"] is not None])
    noms = np.array([v["nominal"] for v in out.values() if v["nominal"] is not None])
    worst = max((k for k in out if out[k]["identified"] is not None), key=lambda k: out[k]["identified"])
    return {"per_parameter": out, "median_identified": float(np.median(vals)), "max_identified": float(np.max(vals)),
            "worst_identified": worst, "median_nominal": float(np.median(noms)), "max_nominal": float(np.max(noms)),
            "n_compared": int(vals.size)}


def identify(
    recordings: Sequence[Recording] | Recording,
    nominal: ArmModel,
    *,
    level: int = 4,
    method: str = "wls",
    torque: str = "identified",
    stribeck: bool = True,
    filter_spec: FilterSpec | None = None,
    base: BaseParameters | None = None,
    v_exclude: float = 0.05,
    other_levels: Mapping[int, Sequence[Recording]] | None = None,
    blocks: Sequence[str] | None = None,
    payload: Payload | None = None,
    harmonics: int = 2,
    hysteresis_rate: float = 0.01,
    lost_motion_scale: float = 1e-4,
    min_share: float = _blocks.MIN_SHARE,
    max_condition: float = _blocks.MAX_CONDITION,
    uncalibrated: str = "table",
    stiffness_band: float = _springs.STIFFNESS_BAND,
) -> IdentificationResult:
    """Identify link dynamics, friction, rotor inertia and spring stiffness from collision-free recordings.

    A pipeline of stages, each returning its rows of the identification card
    (``report["card"]``, `identification.card`): the motor side at ``level``;
    the springs, level by level (`identification.springs`); the link side with
    its blocks; the checks (friction signs, the inertia's physical consistency).
    A term the data cannot determine, or one that leaves its admissible band,
    falls back to its prior with an `vsadyn.IdentificationWarning`, and the card
    says why. The model records the range of its calibration data
    (`vsadyn.ValidityDomain`, ``model.info["domain"]``).

    Parameters
    ----------
    recordings : Recording or list of Recording
        Collision-free motion at stiffness level ``level`` on every joint, with
        ``q``, ``theta``, ``tau_J`` and ``tau_m`` (e.g. the ``train_free`` and
        ``excitation`` splits of the paper protocol).
    nominal : ArmModel
        The CAD model: kinematics, gravity, friction smoothing velocities, the
        nominal stiffness table (which defines the reported ``tau_J``, and is the
        springs' prior) and the reference for parameters the data cannot reveal.
    level : int
        Stiffness level of the recordings (1..4).
    method : {"ols", "wls", "irls"}
        Link-side least squares: ordinary, weighted per joint, or iteratively
        reweighted (Huber) per joint.
    torque : {"identified", "reported"}
        Left-hand side of the link regression: ``K_id (theta - q)`` (default) or the reported ``tau_J``.
    stribeck : bool
        Fit the motor friction's Stribeck term.
    filter_spec : FilterSpec, optional
        Offline filtering (defaults of `identification.signals`).
    base : BaseParameters, optional
        Base-parameter reduction (computed from ``nominal`` if omitted).
    v_exclude : float
        Samples of a joint whose velocity magnitude is below this [rad/s] are left
        out of that joint's fits (motor side: ``|theta'|``, link side: ``|q'|``).
        Around a velocity reversal the friction torque changes within a few
        milliseconds, faster than the low-pass filtered signals can follow, so
        those samples bias the fit; 0.05 rad/s keeps the Stribeck regime
        (``v_stribeck`` about 0.1 rad/s) in view.
    other_levels : mapping level -> recordings, optional
        Collision-free recordings at other stiffness levels. For each, the
        spring of that level is fitted from the motor side with the rotor
        inertia and motor friction identified at ``level`` held fixed
        (`identification.springs.fit_spring`).
    blocks : sequence of str, optional
        Opt-in regressor blocks (`identification.blocks.BLOCKS`): ``"position"``,
        ``"spring"`` (the bounded hardening `vsadyn.model.spring_hardening` at
        ``level`` and every level of ``other_levels``), ``"hysteresis"``,
        ``"payload"``. None or empty: none.
    payload : vsadyn.Payload, optional
        With the ``"payload"`` block: the payload every recording carries (e.g.
        `identify_payload`'s); None: each recording's declaration.
    harmonics : int
        Highest harmonic of the ``"position"`` block.
    hysteresis_rate, lost_motion_scale : float
        The ``"hysteresis"`` block's smoothing rate ``v_h`` [rad/s] and deflection ``d_w`` [rad].
    min_share, max_condition : float
        The excitation rule: a column whose share of variance the other
        columns leave is below ``min_share`` (0.5 %), or a block whose condition
        number exceeds ``max_condition``, is not fitted
        (`identification.blocks.excitation_report`); the springs' terms too.
    uncalibrated : {"table", "scaled"}
        The prior of a level the recordings do not hold (or cannot determine):
        the design table's value (``"table"``), or the table scaled by the ratio
        identified / table at ``level`` (``"scaled"``: springs that share one
        tolerance, the paper's calibration at one level).
    stiffness_band : float
        An identified stiffness within this share of the design table is
        admissible (`identification.springs.STIFFNESS_BAND`).

    Returns
    -------
    IdentificationResult

    Raises
    ------
    RankDeficientError
        The recordings do not excite every base parameter (message: rank,
        condition number, least excited parameter), or are too short.
    DimensionError, NonFiniteError, StiffnessLevelError, SignalError, TrainingDataError
        Bad recordings (too short to filter, NaN samples, wrong level, missing signals, collisions).
    """
    if method not in _METHODS:
        raise ConfigError(f"method: expected one of {sorted(_METHODS)}, got {method!r}")
    if torque not in _TORQUES:
        raise ConfigError(f"torque: expected one of {sorted(_TORQUES)}, got {torque!r}")
    if uncalibrated not in _UNCALIBRATED:
        raise ConfigError(f"uncalibrated: expected one of {sorted(_UNCALIBRATED)}, got {uncalibrated!r}")
    if not (np.isfinite(stiffness_band) and stiffness_band > 0):
        raise ConfigError(f"stiffness_band: expected a share > 0, got {stiffness_band!r}")
    if not isinstance(nominal, ArmModel):
        raise TypeError(f"nominal: expected a vsadyn.ArmModel, got {type(nominal).__name__}")
    if nominal.stiffness_table is None:
        raise ConfigError(f"nominal: model {nominal.name!r} has rigid joints (no stiffness table); this procedure "
                          "identifies series-elastic joints (link side, motor side and spring stiffness)")
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)):
        raise StiffnessLevelError(f"level: expected an integer 1..{nominal.n_levels}, got {level!r}")
    level = int(check_levels(level, nominal.n_levels, "level"))
    use = _blocks.check_blocks(blocks)
    if payload is not None and not isinstance(payload, Payload):
        raise TypeError(f"payload: expected a vsadyn.Payload, got {type(payload).__name__}")
    if payload is not None and "payload" not in use:
        raise ConfigError("payload: given, but the 'payload' block is not among blocks")
    if "position" in use:
        _blocks.position_columns(np.zeros((1, nominal.n_joints)), harmonics)  # checks harmonics
    for key, v in (("hysteresis_rate", hysteresis_rate), ("lost_motion_scale", lost_motion_scale)):
        if not (np.isfinite(v) and v > 0):
            raise ConfigError(f"{key}: expected > 0, got {v!r}")
    if not (np.isfinite(v_exclude) and v_exclude >= 0):
        raise ConfigError(f"v_exclude: expected a velocity >= 0 [rad/s], got {v_exclude!r}")
    spec = FilterSpec() if filter_spec is None else filter_spec
    recs = as_recording_list(recordings)
    nj = nominal.n_joints
    for r in recs:
        _check_recording(r, level, nj, ("theta", "tau_m") + (("tau_J",) if torque == "reported" else ()))
    parts = [process_recording(r, spec) for r in recs]
    sig = ProcessedSignals.concatenate(parts)
    bp = base_parameters(nominal) if base is None else base
    level_sigs, level_recs = {level: sig}, {level: recs}
    for lv, lrecs in sorted((other_levels or {}).items()):
        if not (isinstance(lv, (int, np.integer)) and 1 <= lv <= nominal.n_levels) or lv == level:
            raise StiffnessLevelError(
                f"other_levels: expected levels 1..{nominal.n_levels} other than {level}, got {lv!r}"
            )
        lrecs = as_recording_list(lrecs)
        for r in lrecs:
            _check_recording(r, int(lv), nj, ("theta", "tau_m"))
        level_sigs[int(lv)], level_recs[int(lv)] = process_recordings(lrecs, spec), lrecs
    opts = _Options(v_exclude=float(v_exclude), stribeck=bool(stribeck), use=use, min_share=float(min_share),
                    stiffness_band=float(stiffness_band), hysteresis_rate=float(hysteresis_rate),
                    lost_motion_scale=float(lost_motion_scale), uncalibrated=uncalibrated)

    # ---- stages: motor side, springs per level (the calibration level's again with its hardening known), link side
    fits = _stage_motor(sig, nominal, opts)
    if "spring" in use:
        springs = _stage_springs(level_sigs, fits, nominal, level, opts, levels=[level])
        for _ in range(SPRING_ITERATIONS):  # the motor side again, with the hardening known
            fits = _stage_motor(sig, nominal, opts, extra=springs.extra(level, sig))
            springs = _stage_springs(level_sigs, fits, nominal, level, opts, levels=[level], previous=springs)
        # the other levels with the final rotor inertia and motor friction
        springs = _stage_springs(level_sigs, fits, nominal, level, opts,
                                 levels=[lv for lv in level_sigs if lv != level], previous=springs)
    else:
        springs = _stage_springs(level_sigs, fits, nominal, level, opts)
    link = _stage_link(sig, parts, recs, nominal, bp, springs, level, torque, method, payload, harmonics,
                       max_condition, opts)
    inertia, pi_full = _stage_inertia(link, bp, nominal)
    if inertia["status"] != "fitted":  # refused: the nominal's inertia, friction and blocks refitted beside it
        link = _stage_link(sig, parts, recs, nominal, bp, springs, level, torque, method, payload, harmonics,
                           max_condition, opts, fixed_beta=bp.beta(nominal.inertial_parameters()))
    motor_friction, motor_rows = _stage_motor_friction(fits, nominal)

    # ---- the model, its card and its domain
    terms = link.joint_terms(springs, opts)
    model = nominal.with_inertial_parameters(pi_full, name="identified", check=False).replace(
        rotor_inertia=np.array([f.params["B"] for f in fits]), stiffness_table=springs.table,
        motor_friction=motor_friction, link_friction=link.friction(nominal), info={}, joint_terms=terms,
    )
    result = IdentificationResult(model=model, report={}, base=bp, link_fit=link.full_fit, motor_fits=fits,
                                  nominal=nominal, filter_spec=spec, level=int(level), torque=torque)
    card = _card.finite(springs.card(opts) + link.card + [inertia] + motor_rows)
    domain = _domain(level_sigs, level_recs, nominal)
    measured = springs.measured()
    report = {
        "method": method,
        "torque": torque,
        "level": int(level),
        "filter": spec.to_dict(),
        "v_exclude": float(v_exclude),
        "recordings": [r.meta.get("name", "?") for r in recs],
        "n_samples": sig.n_samples,
        "link_condition_number": float(link.fit.condition_number),
        "link_residual_std": float(np.sqrt(link.fit.sigma2)) if method == "ols" else None,
        "motor_rmse": [f.rmse for f in fits],
        "stiffness_note": springs.note(level, opts),
        "stiffness_measured": {str(k): v for k, v in measured.items()},
        "parameters": parameter_table(result),
        "card": card,
        "rules": _card.rules(opts.min_share, max_condition, opts.stiffness_band),
    }
    if use:
        report["blocks"] = {"used": list(use), "excitation": link.excitation,
                            **({"spring": _card.finite(springs.block_report())} if "spring" in use else {}),
                            **({"payload": link.payload_note} if link.payload_note is not None else {})}
    result.report = report = _card.finite(report)
    model.info = {"identification": report, "domain": domain.to_dict()}
    _card.warn_fallbacks(card, "identification")
    return result


# --------------------------------------------------------------------------- the stages
_UNCALIBRATED = {"table", "scaled"}


@dataclass(frozen=True)
class _Options:
    v_exclude: float
    stribeck: bool
    use: tuple
    min_share: float
    stiffness_band: float
    hysteresis_rate: float
    lost_motion_scale: float
    uncalibrated: str


def _moving(x: np.ndarray, v_exclude: float) -> np.ndarray:
    return np.abs(x) >= v_exclude


def _stage_motor(sig: ProcessedSignals, nominal: ArmModel, opts: _Options,
                 extra: np.ndarray | None = None) -> list[FrictionFit]:
    """The motor side of each joint: ``B``, ``K`` at the calibration level, the motor friction."""
    out = []
    for j in range(nominal.n_joints):
        m = _moving(sig.dtheta[:, j], opts.v_exclude)
        if np.count_nonzero(m) < 50:
            raise RankDeficientError(
                f"motor side: rank deficient, joint {j} moves faster than {opts.v_exclude:g} rad/s in only "
                f"{int(np.count_nonzero(m))} of {sig.n_samples} samples; the recordings do not excite it"
            )
        tm = sig.tau_m[m, j] if extra is None else sig.tau_m[m, j] - extra[m, j]
        out.append(fit_motor_side(sig.ddtheta[m, j], sig.deflection[m, j], sig.dtheta[m, j], tm,
                                  float(nominal.motor_friction.v_smooth[j]), stribeck=opts.stribeck))
    return out


@dataclass
class _Springs:
    """The springs stage's result: one `SpringFit` per (level, joint) the recordings hold, and the table."""

    fits: dict  # (level, joint 0-based) -> SpringFit
    table: np.ndarray
    hardening: np.ndarray
    torque_scale: np.ndarray
    levels: tuple
    nominal_table: np.ndarray

    def extra(self, lv: int, s: ProcessedSignals) -> np.ndarray:
        """The hardening's torque at level ``lv`` along ``s`` (N, nj)."""
        k = lv - 1
        return spring_hardening(s.deflection, self.table[:, k], self.hardening[:, k], self.torque_scale[:, k])

    def at_samples(self, s: ProcessedSignals, level: int) -> tuple[np.ndarray, np.ndarray]:
        """Each sample's stiffness and hardening torque (N, nj)."""
        lv = np.broadcast_to(level if s.level is None else s.level, s.q.shape).astype(np.int64) - 1
        pick = lambda a: np.take_along_axis(np.broadcast_to(a, (s.n_samples,) + a.shape), lv[..., None], axis=2)[..., 0]
        K = pick(self.table)
        return K, spring_hardening(s.deflection, K, pick(self.hardening), pick(self.torque_scale))

    def measured(self) -> dict[int, list[float]]:
        return {lv: self.table[:, lv - 1].tolist() for lv in self.levels}

    def card(self, opts: _Options) -> list[dict[str, Any]]:
        rows = []
        nj, nl = self.table.shape
        for lv in range(1, nl + 1):
            for j in range(nj):
                f = self.fits.get((lv, j))
                if f is None:
                    rows.append(_card.prior_row(f"K{lv}_{j + 1}", "spring", "N m/rad", float(self.table[j, lv - 1]),
                                                float(self.nominal_table[j, lv - 1]), opts.stiffness_band,
                                                "not in the calibration"))
                else:
                    rows += f.card(opts.stiffness_band)
        return rows

    def note(self, level: int, opts: _Options) -> str:
        nj, nl = self.table.shape
        ok = lambda lv: all(self.fits.get((lv, j)) is not None and self.fits[(lv, j)].K_status == "fitted"
                            for j in range(nj))
        others = [lv for lv in range(1, nl + 1) if lv != level and ok(lv)]
        rest = [lv for lv in range(1, nl + 1) if not ok(lv)]
        prior = ("the nominal table scaled by the identified/nominal ratio at level "
                 f"{level}" if opts.uncalibrated == "scaled" else "the design (nominal) table")
        return (f"level {level} identified from the motor side"
                + (f"; levels {others} fitted from the motor side with B and motor friction of level {level}"
                   if others else "")
                + (f"; levels {rest} are {prior} on some joint or every joint: not in the calibration, not "
                   "determined or out of band (the card says which)" if rest else ""))

    def block_report(self) -> dict[str, Any]:
        return {f"level{lv}_joint{j + 1}": f.to_dict() for (lv, j), f in sorted(self.fits.items())}


def _stage_springs(level_sigs: Mapping[int, ProcessedSignals], fits: Sequence[FrictionFit], nominal: ArmModel,
                   level: int, opts: _Options, levels: Sequence[int] | None = None,
                   previous: _Springs | None = None) -> _Springs:
    """Each level's spring from the motor side with ``B`` and the motor friction of ``fits`` held fixed.

    At the calibration level without the ``"spring"`` block the stiffness is the motor side's own joint fit
    (with ``B`` and friction); the rules (`identification.springs`) apply to every level alike. ``levels``:
    only these are fitted (default: all of ``level_sigs``), the others kept from ``previous``.
    """
    nj, nl = nominal.stiffness_table.shape
    nom = nominal.stiffness_table
    B = np.array([f.params["B"] for f in fits])
    mf = _friction_from_fits(fits, nominal.motor_friction.v_smooth)
    hard = "spring" in opts.use
    fdict = dict(previous.fits) if previous is not None else {}
    for lv in sorted(level_sigs):
        if levels is not None and lv not in levels:
            continue
        ls = level_sigs[lv]
        spring = ls.tau_m - B * ls.ddtheta - mf.torque(ls.dtheta)
        for j in range(nj):
            m = _moving(ls.dtheta[:, j], opts.v_exclude)
            d = ls.deflection[m, j]
            if lv == level and not hard:
                fdict[(lv, j)] = _motor_spring(fits[j], float(nom[j, lv - 1]), j, lv, d, opts)
                continue
            nuis, names = None, ()
            if hard and "hysteresis" in opts.use:  # the spring's hysteresis and lost motion act on the motor side too
                K0 = float(previous.table[j, lv - 1]) if previous is not None else float(nom[j, lv - 1])
                nuis = _blocks.hysteresis_columns(d[:, None], (ls.dtheta - ls.dq)[m, j][:, None],
                                                  np.full((d.size, 1), K0), opts.hysteresis_rate,
                                                  opts.lost_motion_scale)[:, 0, :]
                names = (f"hyst{j + 1}", f"lost{j + 1}")
            fdict[(lv, j)] = _springs.fit_spring(spring[m, j], d, float(nom[j, lv - 1]), joint=j + 1, level=lv,
                                                 hardening=hard, nuisance=nuis, nuisance_names=names,
                                                 min_share=opts.min_share, stiffness_band=opts.stiffness_band)
    # the table: fitted levels, the prior elsewhere
    cal = [fdict.get((level, j)) for j in range(nj)]
    if opts.uncalibrated == "scaled":
        ratio = np.array([f.K / nom[j, level - 1] if f is not None and f.K_status == "fitted" else 1.0
                          for j, f in enumerate(cal)])
        table = nom * ratio[:, None]
    else:
        table = nom.copy()
    c = np.zeros((nj, nl))
    T = np.ones((nj, nl))
    for (lv, j), f in fdict.items():
        if f.K_status == "fitted" and not (lv == level and not hard and opts.uncalibrated == "scaled"):
            table[j, lv - 1] = f.K
        if f.c_status in ("fitted", "bound"):
            c[j, lv - 1], T[j, lv - 1] = f.c, f.T
    return _Springs(fits=fdict, table=table, hardening=c, torque_scale=T, levels=tuple(sorted(level_sigs)),
                    nominal_table=nom)


def _motor_spring(fit: FrictionFit, prior: float, j: int, lv: int, d: np.ndarray, opts: _Options) -> SpringFit:
    """The calibration level's spring as the motor side's joint fit found it, with the stiffness rules."""
    K, K_std = float(fit.params["K"]), float(fit.std["K"])
    f = SpringFit(joint=j + 1, level=lv, K=prior, K_prior=prior, K_status="prior", K_fitted=K, c_status="off",
                  n_samples=int(d.size), deflection=[float(d.min()), float(d.max())] if d.size else None,
                  torque=[float((K * d).min()), float((K * d).max())] if d.size else None)
    why = _springs.stiffness_rule(K, K_std, prior, stiffness_band=opts.stiffness_band)
    if why is not None:
        f.reasons.append(why)
    else:
        f.K, f.K_std, f.K_status = K, K_std, "fitted"
    return f


_SIGNED = ("link_coulomb", "link_viscous", "hyst", "lost")  # columns that are >= 0 (name prefixes)


@dataclass
class _Link:
    """The link stage's result."""

    fit: LSQResult
    full_fit: LSQResult
    x: np.ndarray
    std: np.ndarray
    names: list
    block_cols: dict
    excitation: dict
    payload_note: dict | None
    card: list
    n_base: int
    nj: int

    def friction(self, nominal: ArmModel) -> Friction:
        phi = self.x[self.n_base: self.n_base + 2 * self.nj].reshape(self.nj, 2)
        return Friction(coulomb=phi[:, 0].copy(), viscous=phi[:, 1].copy(), stribeck=np.zeros(self.nj),
                        v_stribeck=nominal.link_friction.v_stribeck.copy(),
                        v_smooth=nominal.link_friction.v_smooth.copy())

    def joint_terms(self, springs: _Springs, opts: _Options) -> JointTerms | None:
        if not opts.use:
            return None
        kw: dict[str, Any] = {}
        if "position" in self.block_cols:
            kw["position"] = self.x[self.block_cols["position"]].reshape(self.nj, -1)
        if "hysteresis" in self.block_cols:
            hv = self.x[self.block_cols["hysteresis"]].reshape(self.nj, 2)
            kw.update(hysteresis=hv[:, 0].copy(), lost_motion=hv[:, 1].copy(), hysteresis_rate=opts.hysteresis_rate,
                      lost_motion_scale=opts.lost_motion_scale)
        if "spring" in opts.use and np.any(springs.hardening != 0.0):
            kw.update(hardening=springs.hardening.copy(), hardening_torque=springs.torque_scale.copy())
        return JointTerms(self.nj, **kw) if kw else None


def _gram_shares(W: np.ndarray) -> np.ndarray:
    """Each column's share of variance that the others leave: ``1 / [(Wn^T Wn)^-1]_ii`` of the unit columns."""
    n = np.linalg.norm(W, axis=0)
    Wn = W / np.where(n > 0, n, 1.0)
    G = Wn.T @ Wn
    try:
        inv = np.linalg.inv(G)
        return np.where(n > 0, 1.0 / np.maximum(np.diag(inv), 1.0), 0.0)
    except np.linalg.LinAlgError:
        return np.zeros(W.shape[1])


def _stage_link(sig: ProcessedSignals, parts: Sequence[ProcessedSignals], recs: Sequence[Recording],
                nominal: ArmModel, bp: BaseParameters, springs: _Springs, level: int, torque: str, method: str,
                payload: Payload | None, harmonics: int, max_condition: float, opts: _Options,
                fixed_beta: np.ndarray | None = None) -> _Link:
    """The link side: base parameters, link friction and the blocks by least squares, with the sign rules.

    ``fixed_beta``: the base parameters held at these values (a refused inertia's prior), the rest refitted.
    """
    use, nj = opts.use, nominal.n_joints
    D = link_design(nominal, bp, sig)  # (N, nj, p)
    names = bp.names + [f"link_{k}{j + 1}" for j in range(nj) for k in ("coulomb", "viscous")]
    block_cols: dict[str, np.ndarray] = {}
    K_s, extra = springs.at_samples(sig, level)
    extra_d: list[np.ndarray] = []
    if "position" in use:
        P = _blocks.position_columns(sig.q, harmonics)
        block_cols["position"] = np.arange(P.shape[2]) + D.shape[2] + sum(e.shape[2] for e in extra_d)
        extra_d.append(P)
        names += _blocks.position_names(nj, harmonics)
    if "hysteresis" in use:
        H = _blocks.hysteresis_columns(sig.deflection, sig.dtheta - sig.dq, K_s, opts.hysteresis_rate,
                                       opts.lost_motion_scale)
        block_cols["hysteresis"] = np.arange(H.shape[2]) + D.shape[2] + sum(e.shape[2] for e in extra_d)
        extra_d.append(H)
        names += _blocks.hysteresis_names(nj)
    if extra_d:
        D = np.concatenate([D] + extra_d, axis=2)
    if torque == "identified" and "spring" not in use:
        y = np.array([springs.fits[(level, j)].K for j in range(nj)]) * sig.deflection
    elif torque == "identified":
        y = K_s * sig.deflection + extra
    else:
        y = sig.tau_J
    payload_note = None
    if "payload" in use:
        pt = np.concatenate([_blocks.payload_torque(nominal, r, p.index, p.q, p.dq, p.ddq,
                                                    "declared" if payload is None else payload)
                             for r, p in zip(recs, parts)])
        y = y - pt
        payload_note = {"source": "declared" if payload is None else "given", "max_torque": np.abs(pt).max(0).tolist()}
    keep = (np.abs(sig.dq) >= opts.v_exclude).reshape(-1)
    W = D.reshape(-1, D.shape[2])[keep]
    yv = y.reshape(-1)[keep]
    groups = np.tile(np.arange(nj), sig.n_samples)[keep]
    excitation = _blocks.excitation_report(W, block_cols, names, opts.min_share, max_condition) if block_cols else {}
    drop = sorted(i for b in excitation.values() for i in b.pop("drop"))
    fixed: dict[int, float] = {}
    reasons: dict[int, str] = {}
    if fixed_beta is not None:
        for i in range(bp.n_base):
            fixed[i] = float(fixed_beta[i])
            reasons[i] = "the identified inertia was refused (physically inconsistent); the nominal's"
    prior_of = {bp.n_base + 2 * j + k: float(getattr(nominal.link_friction, key)[j])
                for j in range(nj) for k, key in enumerate(("coulomb", "viscous"))}
    signed = [i for i, n in enumerate(names) if n.startswith(_SIGNED)]
    while True:  # a signed term that comes out negative is held at its prior and the rest refitted
        fitted = np.setdiff1d(np.arange(W.shape[1]), drop + sorted(fixed))
        yf = yv - (W[:, sorted(fixed)] @ np.array([fixed[i] for i in sorted(fixed)]) if fixed else 0.0)
        Wf, names_f = W[:, fitted], [names[i] for i in fitted]
        fit = ols(Wf, yf, names_f) if method == "ols" else \
            (wls(Wf, yf, groups, names_f) if method == "wls" else irls(Wf, yf, groups, names_f))
        neg = [int(fitted[k]) for k in range(fitted.size) if fitted[k] in signed and fit.x[k] < 0.0]
        if not neg:
            break
        for i in neg:
            fixed[i] = prior_of.get(i, 0.0)
            reasons[i] = f"{fit.x[list(fitted).index(i)]:.3g} < 0: a friction or hysteresis term is >= 0; its prior"
    x_all = np.zeros(W.shape[1])
    x_all[fitted] = fit.x
    for i, v in fixed.items():
        x_all[i] = v
    std_all = np.full(W.shape[1], np.nan)
    std_all[fitted] = fit.std
    full_fit = fit
    if drop or fixed:  # the full vector, a dropped or held column's spread infinite
        cov = np.zeros((W.shape[1], W.shape[1]))
        cov[np.ix_(fitted, fitted)] = fit.cov
        rs = np.full(W.shape[1], np.inf)
        rs[fitted] = fit.rel_std
        full_fit = LSQResult(x_all, cov, std_all, rs, fit.residual, fit.sigma2, fit.weights, fit.condition_number,
                             fit.n_iter)
    shares = np.zeros(W.shape[1])  # the excitation: the rigid columns' among the kept ones, the blocks' as reported
    kept = np.setdiff1d(np.arange(W.shape[1]), drop)
    shares[kept] = _gram_shares(W[:, kept])
    for b, cols in block_cols.items():
        shares[np.asarray(cols)] = excitation[b]["share"]
    for b, cols in block_cols.items():
        excitation[b]["values"] = {names[c]: {"value": float(x_all[c]),
                                              "std": float(std_all[c]) if np.isfinite(std_all[c]) else None}
                                   for c in cols}
    group_of = {}
    for b, cols in block_cols.items():
        for c in cols:
            group_of[int(c)] = b
    card = []
    for i, n in enumerate(names):
        group = "base" if i < bp.n_base else group_of.get(i, "link friction")
        if i in fixed:
            status, reason = "prior", reasons[i]
        elif i in drop:
            status, reason = "prior", (f"share of variance {100 * shares[i]:.2g} % (floor {100 * opts.min_share:g} %)"
                                       f" or its block's condition number over {max_condition:g}: not excited; 0")
        else:
            status, reason = "fitted", None
        iv = None if status != "fitted" else [float(x_all[i] - 1.96 * std_all[i]), float(x_all[i] + 1.96 * std_all[i])]
        card.append({"term": n, "group": group, "unit": "SI", "value": float(x_all[i]), "interval": iv,
                     "share": float(shares[i]), "band": [0.0, None] if i in signed else None,
                     "prior": prior_of.get(i, 0.0) if i >= bp.n_base else None, "status": status,
                     "reason": reason, "domain": None})
    return _Link(fit=fit, full_fit=full_fit, x=x_all, std=std_all, names=names, block_cols=block_cols,
                 excitation=excitation, payload_note=payload_note, card=card, n_base=bp.n_base, nj=nj)


def _stage_inertia(link: _Link, bp: BaseParameters, nominal: ArmModel) -> tuple[dict[str, Any], np.ndarray]:
    """The full inertial parameters of the identified base parameters, refused when no rigid body has them."""
    pi_nom = nominal.inertial_parameters()
    beta = link.x[: bp.n_base]
    pi_mn = bp.full_parameters(beta, pi_nom)
    pi_full = bp.consistent_parameters(beta, pi_nom)
    bad = inertial_consistency(pi_mn)
    note = None
    if bad and pi_full is not None:
        note = ("the minimum-norm completion of the nominal broke " + "; ".join(bad)
                + "; the nearest consistent completion of the same base parameters is used")
    row = {"term": "inertial parameters", "group": "inertia", "unit": "SI", "value": None, "interval": None,
           "share": None, "band": "physically consistent: m > 0, I_c > 0, triangle inequalities", "prior": "nominal",
           "status": "fitted" if pi_full is not None else "prior",
           "reason": note if pi_full is not None else "refused: no consistent body has these base parameters ("
           + "; ".join(bad) + ")", "domain": None}
    if pi_full is None:
        return row, pi_nom
    return row, pi_full


def _stage_motor_friction(fits: Sequence[FrictionFit], nominal: ArmModel) -> tuple[Friction, list[dict[str, Any]]]:
    """The motor friction with its sign rules (a negative term takes the nominal's value), and its card rows."""
    nf = nominal.motor_friction
    out = _friction_from_fits(fits, nominal.motor_friction.v_smooth)
    vals = {"coulomb": out.coulomb.copy(), "viscous": out.viscous.copy(), "stribeck": out.stribeck.copy()}
    rows = []
    for j, f in enumerate(fits):
        B = float(f.params["B"])
        rows.append({"term": f"B{j + 1}", "group": "motor side", "unit": "kg m^2", "value": B,
                     "interval": [B - 1.96 * f.std["B"], B + 1.96 * f.std["B"]], "share": None, "band": [0.0, None],
                     "prior": float(nominal.rotor_inertia[j]), "status": "fitted" if B > 0 else "bound",
                     "reason": None if B > 0 else "a rotor inertia <= 0", "domain": None})
        for key, p in (("coulomb", "fc"), ("viscous", "fv"), ("stribeck", "fs")):
            if key == "stribeck" and not f.stribeck:
                continue
            v = float(f.params[p])
            status, reason = "fitted", None
            if v < 0.0:
                status, reason = "prior", f"{v:.3g} < 0: friction is >= 0; the nominal's (the rest not refitted)"
                vals[key][j] = float(getattr(nf, key)[j])
            rows.append({"term": f"motor_{key}{j + 1}", "group": "motor side", "unit": "SI", "value": float(vals[key][j]),
                         "interval": None if status != "fitted" else [v - 1.96 * f.std[p], v + 1.96 * f.std[p]],
                         "share": None, "band": [0.0, None], "prior": float(getattr(nf, key)[j]), "status": status,
                         "reason": reason, "domain": None})
    fr = Friction(coulomb=vals["coulomb"], viscous=vals["viscous"], stribeck=vals["stribeck"],
                  v_stribeck=out.v_stribeck, v_smooth=out.v_smooth)
    return fr, rows


def _domain(level_sigs: Mapping[int, ProcessedSignals], level_recs: Mapping[int, Sequence[Recording]],
            nominal: ArmModel) -> ValidityDomain:
    """The range of the calibration data (`vsadyn.ValidityDomain`)."""
    defl, tq = {}, {}
    rng = lambda x: np.stack([x.min(axis=0), x.max(axis=0)], axis=1)
    for lv, s in level_sigs.items():
        defl[lv] = rng(s.deflection)
        tq[lv] = rng(s.tau_J if s.tau_J is not None else nominal.stiffness_table[:, lv - 1] * s.deflection)
    vel = rng(np.concatenate([s.dq for s in level_sigs.values()]))
    masses = [np.asarray(r.payload_mass, dtype=np.float64) for recs in level_recs.values() for r in recs
              if r.payload_mass is not None]
    mm = np.concatenate(masses) if masses else np.zeros(1)
    mm = mm[np.isfinite(mm)] if np.isfinite(mm).any() else np.zeros(1)
    if len(masses) < sum(len(v) for v in level_recs.values()):
        mm = np.concatenate([mm, [0.0]])  # a recording without a declaration carries none
    return ValidityDomain(deflection=defl, torque=tq, velocity=vel, payload_mass=[float(mm.min()), float(mm.max())])
