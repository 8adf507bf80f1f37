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
4. **Model**: the base parameters are mapped to a full standard parameter
   vector (minimum-norm change of the nominal CAD values, see
   `BaseParameters.full_parameters`); the stiffness table's identified level
   comes from step 2, and the other levels are the nominal ones scaled by the
   same ratio identified / nominal (noted in ``model.info``).

**Opt-in blocks** (`identification.blocks`, ``blocks=...``): a
position-dependent torque per joint (``"position"``, Fourier in ``q`` up to
``harmonics``), per-level stiffness with a cubic term at every level the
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
from vsadyn.recording import check_levels
from vsadyn.errors import ConfigError, DimensionError, RankDeficientError, StiffnessLevelError, TrainingDataError
from vsadyn.model import ArmModel, Friction, JointTerms
from vsadyn.payload import Payload
from vsadyn.recording import Recording

from . import blocks as _blocks

from .friction import FrictionFit, fit_motor_side, fit_stiffness
from .lsq import LSQResult, irls, ols, wls
from .metrics import r2, rmse, symmetric_relative_error
from .regressor import BaseParameters, base_parameters, friction_regressor, stacked_regressor
from .signals import FilterSpec, ProcessedSignals, process_recording

__all__ = ["identify", "IdentificationResult", "estimate_noise_floor", "process_recordings", "link_design",
           "parameter_table", "parameter_errors", "level_stretches"]

_METHODS = {"ols", "wls", "irls"}
#: the spring block alternates the motor side's fit and the level's cubic fit this many times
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
        (``model.joint_terms``: cubic, hysteresis, lost motion) the spring torque
        beyond ``K_id d`` is evaluated at the measured deflection and its rate and
        taken off first, as an observer does. ``payload_torque`` (N, nj) [N m]
        is added to the link model's (a declared payload, `blocks.payload_torque`).
        """
        m = self.model
        tau = np.array([m.rnea(q, v, a) for q, v, a in zip(sig.q, sig.dq, sig.ddq)])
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
) -> IdentificationResult:
    """Identify link dynamics, friction, rotor inertia and spring stiffness from collision-free recordings.

    Parameters
    ----------
    recordings : Recording or list of Recording
        Collision-free motion at stiffness level ``level`` on every joint, with
        ``q``, ``theta``, ``tau_J`` and ``tau_m`` (e.g. the ``train_free`` and
        ``excitation`` splits of the paper protocol).
    nominal : ArmModel
        The CAD model: kinematics, gravity, friction smoothing velocities, the
        nominal stiffness table (which defines the reported ``tau_J``) and the
        reference for parameters the data cannot reveal.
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
        spring stiffness of that level is fitted from the motor side with the
        rotor inertia and motor friction identified at ``level`` held fixed
        (`fit_stiffness` of ``tau_m - B theta'' - tau_f,motor(theta')`` against
        ``theta - q``). Levels without data keep the nominal table scaled by the
        identified/nominal ratio at ``level``; ``model.info`` says which is which.
    blocks : sequence of str, optional
        Opt-in regressor blocks (`identification.blocks.BLOCKS`): ``"position"``,
        ``"spring"`` (applies to ``level`` and every level of ``other_levels``),
        ``"hysteresis"``, ``"payload"``. None or empty: none.
    payload : vsadyn.Payload, optional
        With the ``"payload"`` block: the payload every recording carries (e.g.
        `identify_payload`'s); None: each recording's declaration.
    harmonics : int
        Highest harmonic of the ``"position"`` block.
    hysteresis_rate, lost_motion_scale : float
        The ``"hysteresis"`` block's smoothing rate ``v_h`` [rad/s] and deflection ``d_w`` [rad].
    min_share, max_condition : float
        A block column is fitted only where the excitation reveals it (`identification.blocks.excitation_report`).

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
    spec = FilterSpec() if filter_spec is None else filter_spec
    recs = as_recording_list(recordings)
    nj = nominal.n_joints
    for r in recs:
        _check_recording(r, level, nj, ("theta", "tau_m") + (("tau_J",) if torque == "reported" else ()))
    parts = [process_recording(r, spec) for r in recs]
    sig = ProcessedSignals.concatenate(parts)
    bp = base_parameters(nominal) if base is None else base

    # ---- motor side: B, K_level, motor friction, per joint
    if not (np.isfinite(v_exclude) and v_exclude >= 0):
        raise ConfigError(f"v_exclude: expected a velocity >= 0 [rad/s], got {v_exclude!r}")

    def motor_fits(extra: np.ndarray | None) -> list:
        out = []
        for j in range(nj):
            m = np.abs(sig.dtheta[:, j]) >= v_exclude
            if np.count_nonzero(m) < 50:
                raise RankDeficientError(
                    f"motor side: rank deficient, joint {j} moves faster than {v_exclude:g} rad/s in only "
                    f"{int(np.count_nonzero(m))} of {sig.n_samples} samples; the recordings do not excite it"
                )
            tm = sig.tau_m[m, j] if extra is None else sig.tau_m[m, j] - extra[m, j]
            out.append(fit_motor_side(sig.ddtheta[m, j], sig.deflection[m, j], sig.dtheta[m, j], tm,
                                      float(nominal.motor_friction.v_smooth[j]), stribeck=stribeck))
        return out

    fits = motor_fits(None)
    K_id = np.array([f.params["K"] for f in fits])
    B_id = np.array([f.params["B"] for f in fits])
    ratio = K_id / nominal.stiffness_table[:, level - 1]
    table = nominal.stiffness_table * ratio[:, None]
    cubic = np.zeros_like(table)
    measured = {int(level): K_id.tolist()}
    spring_report: dict[str, Any] = {}
    level_sigs = {level: sig}
    for lv, lrecs in sorted((other_levels or {}).items()):
        if not (isinstance(lv, (int, np.integer)) and 1 <= lv <= table.shape[1]) or lv == level:
            raise StiffnessLevelError(
                f"other_levels: expected levels 1..{table.shape[1]} other than {level}, got {lv!r}"
            )
        lrecs = as_recording_list(lrecs)
        for r in lrecs:
            _check_recording(r, int(lv), nj, ("theta", "tau_m"))
        level_sigs[int(lv)] = process_recordings(lrecs, spec)

    def spring_level(ls: ProcessedSignals, mf: Friction, lv: int) -> None:
        # K_l (and K3_l with the spring block) of one level, B and motor friction held fixed
        spring = ls.tau_m - B_id * ls.ddtheta - mf.torque(ls.dtheta)
        for j in range(nj):
            m = np.abs(ls.dtheta[:, j]) >= v_exclude
            if "spring" not in use:
                table[j, lv - 1] = fit_stiffness(spring[m, j], ls.deflection[m, j]).K
                continue
            d = ls.deflection[m, j]
            cols = [_blocks.spring_columns(d)]
            nuis = []
            if "hysteresis" in use:  # the spring's hysteresis and lost motion act on the motor side too
                Kd = np.full(d.shape, table[j, lv - 1])
                h = _blocks.hysteresis_columns(d[:, None], (ls.dtheta - ls.dq)[m, j][:, None], Kd[:, None],
                                               hysteresis_rate, lost_motion_scale)[:, 0, :]
                nuis = [f"hyst{j + 1}", f"lost{j + 1}"]
                cols.append(h)
            Wm = np.concatenate(cols, axis=1)
            cnames = [f"K{lv}_{j + 1}", f"K3_{lv}_{j + 1}"] + nuis
            rep_ = _blocks.excitation_report(Wm, {"spring": np.array([1])}, cnames, min_share, max_condition)["spring"]
            keep = [0] + ([1] if rep_["excited"] else []) + list(range(2, Wm.shape[1]))
            sc = np.linalg.norm(Wm[:, keep], axis=0)  # unit columns: d^3 is orders of magnitude below d
            res = ols(Wm[:, keep] / sc, spring[m, j], [cnames[i] for i in keep])
            x, xs = res.x / sc, res.std / sc
            table[j, lv - 1] = x[0]
            cubic[j, lv - 1] = x[1] if rep_["excited"] else 0.0
            rep_.pop("drop")
            spring_report[f"level{lv}_joint{j + 1}"] = {
                **rep_, "K": float(x[0]), "K3": float(cubic[j, lv - 1]),
                "K3_std": float(xs[1]) if rep_["excited"] else None, "n_samples": int(np.count_nonzero(m))}
        measured[int(lv)] = table[:, lv - 1].tolist()

    mf_id = _friction_from_fits(fits, nominal.motor_friction.v_smooth)
    if "spring" in use:
        spring_level(sig, mf_id, level)
        for _ in range(SPRING_ITERATIONS):  # the motor side again, with the cubic term known
            fits = motor_fits(cubic[:, level - 1] * sig.deflection**3)
            B_id = np.array([f.params["B"] for f in fits])
            mf_id = _friction_from_fits(fits, nominal.motor_friction.v_smooth)
            spring_level(sig, mf_id, level)
        K_id = table[:, level - 1].copy()
        ratio = K_id / nominal.stiffness_table[:, level - 1]
        unmeasured = [k for k in range(table.shape[1]) if k + 1 not in level_sigs]
        table[:, unmeasured] = nominal.stiffness_table[:, unmeasured] * ratio[:, None]
    for lv in sorted(level_sigs):
        if lv != level:
            spring_level(level_sigs[lv], mf_id, lv)

    # ---- link side
    D = link_design(nominal, bp, sig)  # (N, nj, p)
    names = bp.names + [f"link_{k}{j + 1}" for j in range(nj) for k in ("coulomb", "viscous")]
    block_cols: dict[str, np.ndarray] = {}
    lv_s = np.broadcast_to(level if sig.level is None else sig.level, sig.q.shape)
    K_s = np.take_along_axis(table[None].repeat(1, 0).repeat(sig.n_samples, 0), (lv_s - 1)[..., None].astype(np.int64),
                             axis=2)[..., 0]
    extra_d: list[np.ndarray] = []
    if "position" in use:
        P = _blocks.position_columns(sig.q, harmonics)
        block_cols["position"] = np.arange(P.shape[2]) + D.shape[2] + sum(e.shape[2] for e in extra_d)
        extra_d.append(P)
        names += _blocks.position_names(nj, harmonics)
    if "hysteresis" in use:
        H = _blocks.hysteresis_columns(sig.deflection, sig.dtheta - sig.dq, K_s, hysteresis_rate, lost_motion_scale)
        block_cols["hysteresis"] = np.arange(H.shape[2]) + D.shape[2] + sum(e.shape[2] for e in extra_d)
        extra_d.append(H)
        names += _blocks.hysteresis_names(nj)
    if extra_d:
        D = np.concatenate([D] + extra_d, axis=2)
    if torque == "identified" and "spring" not in use:
        y = K_id * sig.deflection
    elif torque == "identified":
        y = K_s * sig.deflection
        if "spring" in use:
            y = y + np.take_along_axis(cubic[None].repeat(sig.n_samples, 0), (lv_s - 1)[..., None].astype(np.int64),
                                       axis=2)[..., 0] * sig.deflection**3
    else:
        y = sig.tau_J
    payload_note = None
    if "payload" in use:
        pt = np.concatenate([_blocks.payload_torque(nominal, r, p.index, p.q, p.dq, p.ddq,
                                                    "declared" if payload is None else payload)
                             for r, p in zip(recs, parts)])
        y = y - pt
        payload_note = {"source": "declared" if payload is None else "given", "max_torque": np.abs(pt).max(0).tolist()}
    keep = (np.abs(sig.dq) >= v_exclude).reshape(-1)
    W = D.reshape(-1, D.shape[2])[keep]
    yv = y.reshape(-1)[keep]
    groups = np.tile(np.arange(nj), sig.n_samples)[keep]
    excitation = _blocks.excitation_report(W, block_cols, names, min_share, max_condition) if block_cols else {}
    drop = sorted(i for b in excitation.values() for i in b.pop("drop"))
    fitted = np.setdiff1d(np.arange(W.shape[1]), drop)
    Wf, names_f = W[:, fitted], [names[i] for i in fitted]
    if method == "ols":
        fit = ols(Wf, yv, names_f)
    elif method == "wls":
        fit = wls(Wf, yv, groups, names_f)
    else:
        fit = irls(Wf, yv, groups, names_f)
    x_all = np.zeros(W.shape[1])
    x_all[fitted] = fit.x
    std_all = np.full(W.shape[1], np.nan)
    std_all[fitted] = fit.std
    n_rigid = bp.n_base + 2 * nj
    beta = x_all[: bp.n_base]
    phi = x_all[bp.n_base : n_rigid].reshape(nj, 2)
    pi_full = bp.full_parameters(beta, nominal.inertial_parameters())
    link_friction = Friction(
        coulomb=phi[:, 0].copy(), viscous=phi[:, 1].copy(), stribeck=np.zeros(nj),
        v_stribeck=nominal.link_friction.v_stribeck.copy(), v_smooth=nominal.link_friction.v_smooth.copy(),
    )
    motor_friction = _friction_from_fits(fits, nominal.motor_friction.v_smooth)
    terms = None
    block_values: dict[str, Any] = {}
    if use:
        kw: dict[str, Any] = {}
        for b, cols in block_cols.items():
            block_values[b] = {names[c]: {"value": float(x_all[c]),
                                          "std": float(std_all[c]) if np.isfinite(std_all[c]) else None}
                               for c in cols}
            excitation[b]["values"] = block_values[b]
        if "position" in block_cols:
            kw["position"] = x_all[block_cols["position"]].reshape(nj, -1)
        if "hysteresis" in block_cols:
            hv = x_all[block_cols["hysteresis"]].reshape(nj, 2)
            kw.update(hysteresis=hv[:, 0].copy(), lost_motion=hv[:, 1].copy(), hysteresis_rate=hysteresis_rate,
                      lost_motion_scale=lost_motion_scale)
        if "spring" in use:
            kw["cubic"] = cubic.copy()
        terms = JointTerms(nj, **kw) if kw else None
    model = nominal.with_inertial_parameters(pi_full, name="identified").replace(
        rotor_inertia=B_id, stiffness_table=table, motor_friction=motor_friction, link_friction=link_friction,
        info={}, joint_terms=terms,
    )
    link_fit = fit
    if drop:  # the full vector, a dropped column's value 0 and its spread infinite
        cov = np.zeros((W.shape[1], W.shape[1]))
        cov[np.ix_(fitted, fitted)] = fit.cov
        rs = np.full(W.shape[1], np.inf)
        rs[fitted] = fit.rel_std
        link_fit = LSQResult(x_all, cov, std_all, rs, fit.residual, fit.sigma2, fit.weights, fit.condition_number,
                             fit.n_iter)
    result = IdentificationResult(model=model, report={}, base=bp, link_fit=link_fit, motor_fits=fits,
                                  nominal=nominal, filter_spec=spec, level=int(level), torque=torque)
    report = {
        "method": method,
        "torque": torque,
        "level": int(level),
        "filter": spec.to_dict(),
        "v_exclude": float(v_exclude),
        "recordings": [r.meta.get("name", "?") for r in recs],
        "n_samples": sig.n_samples,
        "link_condition_number": float(fit.condition_number),
        "link_residual_std": float(np.sqrt(fit.sigma2)) if method == "ols" else None,
        "motor_rmse": [f.rmse for f in fits],
        "stiffness_note": (
            f"level {level} identified from the motor side"
            + (f"; levels {sorted(k for k in measured if k != level)} fitted from the motor side with B and motor "
               f"friction of level {level}" if len(measured) > 1 else "")
            + (f"; levels {[k + 1 for k in range(table.shape[1]) if k + 1 not in measured]} are the nominal table "
               f"scaled by the identified/nominal ratio at level {level} ({[round(float(x), 5) for x in ratio]}), "
               f"not measured" if len(measured) < table.shape[1] else "")
        ),
        "stiffness_measured": {str(k): v for k, v in measured.items()},
        "parameters": parameter_table(result),
    }
    if use:
        report["blocks"] = {"used": list(use), "excitation": excitation,
                            **({"spring": spring_report} if "spring" in use else {}),
                            **({"payload": payload_note} if payload_note is not None else {})}
    result.report = report
    model.info = {"identification": report}
    return result
