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
from vsadyn.model import ArmModel, Friction
from vsadyn.recording import Recording

from .friction import FrictionFit, fit_motor_side, fit_stiffness
from .lsq import LSQResult, irls, ols, wls
from .metrics import r2, rmse, symmetric_relative_error
from .regressor import BaseParameters, base_parameters, friction_regressor, stacked_regressor
from .signals import FilterSpec, ProcessedSignals, process_recording

__all__ = ["identify", "IdentificationResult", "estimate_noise_floor", "process_recordings", "link_design",
           "parameter_table", "parameter_errors", "level_stretches"]

_METHODS = {"ols", "wls", "irls"}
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

    Attributes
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

    def predict_joint_torque(self, sig: ProcessedSignals, reported: bool = True) -> np.ndarray:
        """Joint torque predicted by the identified link model, shape (N, nj) [N m].

        ``reported=True`` converts the spring torque to what the robot reports,
        ``tau_J = K_nominal (theta - q)``, i.e. multiplies by ``K_nominal / K_id``
        (a link model fitted with ``torque="reported"`` already predicts the
        reported torque and is not converted).
        """
        m = self.model
        tau = np.array([m.rnea(q, v, a) for q, v, a in zip(sig.q, sig.dq, sig.ddq)])
        tau = tau + m.link_friction.torque(sig.dq)
        if reported and self.torque == "identified":
            lv = self.level if sig.level is None else sig.level
            lv = np.broadcast_to(lv, tau.shape)
            tau = tau * self.nominal.stiffness(lv) / m.stiffness(lv)
        return tau

    def predict_motor_torque(self, sig: ProcessedSignals) -> np.ndarray:
        """Motor torque predicted by the identified motor side, shape (N, nj) [N m]."""
        m = self.model
        lv = np.broadcast_to(self.level if sig.level is None else sig.level, sig.q.shape)
        return m.rotor_inertia * sig.ddtheta + m.stiffness(lv) * sig.deflection + m.motor_friction.torque(sig.dtheta)

    def validate(
        self,
        recordings: Sequence[Recording] | Recording,
        true_model: ArmModel | None = None,
        noise_floor: Any = None,
    ) -> dict:
        """Prediction quality on (held-out) recordings, and parameter errors against a known truth.

        Parameters
        ----------
        recordings : Recording or list of Recording
            Collision-free recordings at the identified level.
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
        """
        recs = as_recording_list(recordings)
        nj = self.model.n_joints
        meas_J, pred_J, meas_m, pred_m = [], [], [], []
        for rec in recs:
            _check_recording(rec, self.level, nj, ("theta", "tau_J", "tau_m"))
            sig = process_recording(rec, self.filter_spec)
            meas_J.append(rec.tau_J[sig.index])
            pred_J.append(self.predict_joint_torque(sig, reported=True))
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
        out = {
            "n_samples": int(mJ.shape[0]),
            "recordings": [r.meta.get("name", "?") for r in recs],
            "noise_floor": floor.tolist(),
            "noise_floor_source": source,
            "tau_J": {"rmse": e_J.tolist(), "rmse_over_noise": (e_J / floor).tolist(), "r2": r2(mJ, pJ).tolist()},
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
    """One row per identified parameter: name, unit, identified, nominal, true (if known), rel. std [%]."""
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
    """Symmetric relative error of each identified parameter against the true plant (and the nominal's)."""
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
    spec = FilterSpec() if filter_spec is None else filter_spec
    recs = as_recording_list(recordings)
    nj = nominal.n_joints
    for r in recs:
        _check_recording(r, level, nj, ("theta", "tau_m") + (("tau_J",) if torque == "reported" else ()))
    sig = process_recordings(recs, spec)
    bp = base_parameters(nominal) if base is None else base

    # ---- motor side: B, K_level, motor friction, per joint
    if not (np.isfinite(v_exclude) and v_exclude >= 0):
        raise ConfigError(f"v_exclude: expected a velocity >= 0 [rad/s], got {v_exclude!r}")
    fits = []
    for j in range(nj):
        m = np.abs(sig.dtheta[:, j]) >= v_exclude
        if np.count_nonzero(m) < 50:
            raise RankDeficientError(
                f"motor side: rank deficient, joint {j} moves faster than {v_exclude:g} rad/s in only "
                f"{int(np.count_nonzero(m))} of {sig.n_samples} samples; the recordings do not excite it"
            )
        fits.append(
            fit_motor_side(sig.ddtheta[m, j], sig.deflection[m, j], sig.dtheta[m, j], sig.tau_m[m, j],
                           float(nominal.motor_friction.v_smooth[j]), stribeck=stribeck)
        )
    K_id = np.array([f.params["K"] for f in fits])
    B_id = np.array([f.params["B"] for f in fits])

    # ---- link side
    D = link_design(nominal, bp, sig)  # (N, nj, p)
    y = K_id * sig.deflection if torque == "identified" else sig.tau_J
    keep = (np.abs(sig.dq) >= v_exclude).reshape(-1)
    W = D.reshape(-1, D.shape[2])[keep]
    yv = y.reshape(-1)[keep]
    groups = np.tile(np.arange(nj), sig.n_samples)[keep]
    names = bp.names + [f"link_{k}{j + 1}" for j in range(nj) for k in ("coulomb", "viscous")]
    if method == "ols":
        fit = ols(W, yv, names)
    elif method == "wls":
        fit = wls(W, yv, groups, names)
    else:
        fit = irls(W, yv, groups, names)
    beta = fit.x[: bp.n_base]
    phi = fit.x[bp.n_base :].reshape(nj, 2)
    pi_full = bp.full_parameters(beta, nominal.inertial_parameters())
    link_friction = Friction(
        coulomb=phi[:, 0].copy(), viscous=phi[:, 1].copy(), stribeck=np.zeros(nj),
        v_stribeck=nominal.link_friction.v_stribeck.copy(), v_smooth=nominal.link_friction.v_smooth.copy(),
    )
    motor_friction = _friction_from_fits(fits, nominal.motor_friction.v_smooth)
    ratio = K_id / nominal.stiffness_table[:, level - 1]
    table = nominal.stiffness_table * ratio[:, None]
    measured = {int(level): K_id.tolist()}
    mf_id = _friction_from_fits(fits, nominal.motor_friction.v_smooth)
    for lv, lrecs in sorted((other_levels or {}).items()):
        if not (isinstance(lv, (int, np.integer)) and 1 <= lv <= table.shape[1]) or lv == level:
            raise StiffnessLevelError(
                f"other_levels: expected levels 1..{table.shape[1]} other than {level}, got {lv!r}"
            )
        lrecs = as_recording_list(lrecs)
        for r in lrecs:
            _check_recording(r, int(lv), nj, ("theta", "tau_m"))
        ls = process_recordings(lrecs, spec)
        spring = ls.tau_m - B_id * ls.ddtheta - mf_id.torque(ls.dtheta)
        for j in range(nj):
            m = np.abs(ls.dtheta[:, j]) >= v_exclude
            table[j, lv - 1] = fit_stiffness(spring[m, j], ls.deflection[m, j]).K
        measured[int(lv)] = table[:, lv - 1].tolist()
    model = nominal.with_inertial_parameters(pi_full, name="identified").replace(
        rotor_inertia=B_id, stiffness_table=table, motor_friction=motor_friction, link_friction=link_friction,
        info={},
    )
    result = IdentificationResult(model=model, report={}, base=bp, link_fit=fit, motor_fits=fits, nominal=nominal,
                                  filter_spec=spec, level=int(level), torque=torque)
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
    result.report = report
    model.info = {"identification": report}
    return result
